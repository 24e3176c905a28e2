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

/// The tiny test scene (tests/data/tiny.toml).
pub const TINY: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/tiny.toml");

/// A viewer on the tiny scene, drawn offscreen.
pub fn harness() -> Harness<'static, App> {
    Harness::builder()
        .with_size(egui::Vec2::new(1400.0, 900.0))
        .wgpu()
        .build_eframe(|cc| App::new(&cc.egui_ctx, Some(TINY.to_string())))
}

/// The iteration of the viewer's latest snapshot (0 before the first).
pub fn iteration(a: &App) -> u64 {
    a.snapshot.as_ref().map_or(0, |s| s.iteration)
}
