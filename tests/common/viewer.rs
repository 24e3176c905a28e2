//! What the viewer's tests and its benchmark share.
use bdpm::viewer::App;
use egui_kittest::Harness;
use std::time::{Duration, Instant};

/// Step the UI until `cond` holds (the worker runs on its own thread meanwhile).
pub fn wait(h: &mut Harness<'static, App>, what: &str, cond: impl Fn(&App) -> bool) {
    let start = Instant::now();
    while !cond(h.state()) {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "timed out waiting for {what}"
        );
        h.step();
        std::thread::sleep(Duration::from_millis(10));
    }
}
