//! The signals that ask a run to stop (SIGINT, SIGTERM, SIGHUP), as one flag every stage may
//! read: the render between iterations, the command line and the viewer's worker.

use std::sync::atomic::{AtomicI32, Ordering};

/// The signal that asked the run to stop (0: none); a second one ends it at once.
static STOP: AtomicI32 = AtomicI32::new(0);

/// SIGINT, SIGTERM and SIGHUP: the first finishes the iteration, writes the outputs and exits
/// with 128 + the signal's number (130, 143, 129); a second exits at once with that code.
pub fn install_signal_handlers() {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    for sig in [SIGINT, SIGTERM, SIGHUP] {
        // SAFETY: the handler only reads and writes an atomic and may call _exit, both
        // async-signal-safe.
        let _ = unsafe {
            signal_hook::low_level::register(sig, move || {
                if STOP.swap(sig, Ordering::SeqCst) != 0 {
                    signal_hook::low_level::exit(128 + sig);
                }
            })
        };
    }
}

/// The signal that interrupted the run, if one did.
pub fn interrupted() -> Option<i32> {
    match STOP.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s),
    }
}

/// The name of a signal for messages.
pub fn signal_name(s: i32) -> &'static str {
    match s {
        signal_hook::consts::SIGINT => "SIGINT",
        signal_hook::consts::SIGTERM => "SIGTERM",
        signal_hook::consts::SIGHUP => "SIGHUP",
        _ => "a signal",
    }
}
