//! The signals that ask a run to stop (SIGINT, SIGTERM, SIGHUP), as one flag every stage may
//! read: the render between iterations, the command line and the viewer's worker.

use std::sync::atomic::{AtomicI32, AtomicPtr, Ordering};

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
                    remove_registered_temps();
                    signal_hook::low_level::exit(128 + sig);
                }
            })
        };
    }
}

/// Temporary output files being written (`output::atomic`), as NUL-terminated paths: a
/// second signal removes them before it ends the process, so that an output killed while
/// it was written leaves nothing behind. A slot holds a path leaked for the process's life
/// (a few dozen bytes an output): the handler may read it at any moment, so it is never freed.
const TEMP_SLOTS: usize = 64;
#[allow(clippy::declare_interior_mutable_const)]
const EMPTY: AtomicPtr<u8> = AtomicPtr::new(std::ptr::null_mut());
static TEMPS: [AtomicPtr<u8>; TEMP_SLOTS] = [EMPTY; TEMP_SLOTS];

/// A registered temporary file; dropped, it is no longer removed by a second signal.
pub struct TempRegistration(Option<usize>);

impl Drop for TempRegistration {
    fn drop(&mut self) {
        if let Some(k) = self.0 {
            TEMPS[k].store(std::ptr::null_mut(), Ordering::SeqCst);
        }
    }
}

/// Register `path` for removal by a second signal (all slots taken: not registered, and the
/// file is then left as before, to the next run's cleaning of stale temporaries).
pub fn register_temp(path: &std::path::Path) -> TempRegistration {
    #[cfg(unix)]
    let bytes = {
        use std::os::unix::ffi::OsStrExt;
        path.as_os_str().as_bytes().to_vec()
    };
    #[cfg(not(unix))]
    let bytes = path.to_string_lossy().as_bytes().to_vec();
    let Ok(c) = std::ffi::CString::new(bytes) else {
        return TempRegistration(None);
    };
    let p = c.into_raw() as *mut u8;
    for (k, slot) in TEMPS.iter().enumerate() {
        if slot
            .compare_exchange(std::ptr::null_mut(), p, Ordering::SeqCst, Ordering::SeqCst)
            .is_ok()
        {
            return TempRegistration(Some(k));
        }
    }
    TempRegistration(None)
}

/// Remove every registered temporary file: what the second signal's handler does (unlink is
/// async-signal-safe; the paths are only read).
pub fn remove_registered_temps() {
    for slot in &TEMPS {
        let p = slot.load(Ordering::SeqCst);
        if !p.is_null() {
            #[cfg(target_os = "linux")]
            // SAFETY: p is a NUL-terminated path that is never freed.
            unsafe {
                libc::unlink(p as *const libc::c_char);
            }
        }
    }
}

/// The signal that interrupted the run, if one did.
#[inline]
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
