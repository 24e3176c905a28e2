//! The viewer's UI frame time while the worker renders (egui pass, CPU side, offscreen
//! through egui_kittest), and the latency from a change of NB to the first snapshot rendered
//! with it: `cargo bench --bench ui`.

use bdpm::viewer::worker::Command;
use bdpm::viewer::App;
use egui_kittest::Harness;
use std::time::{Duration, Instant};

#[path = "../tests/common/viewer.rs"]
mod viewer_common;
use viewer_common::wait;

fn main() {
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/default.toml");
    let mut h = Harness::builder()
        .with_size(egui::Vec2::new(1500.0, 950.0))
        .build_eframe(|cc| App::new(&cc.egui_ctx, Some(scene.to_string())));
    wait(&mut h, "a suggestion", |a| {
        a.snapshot.as_ref().is_some_and(|s| s.suggestion.is_some())
    });
    let mut frames = Vec::new();
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(10) {
        let t = Instant::now();
        h.step();
        frames.push(t.elapsed().as_secs_f64() * 1e3);
        std::thread::sleep(Duration::from_millis(5));
    }
    frames.sort_by(|a, b| a.total_cmp(b));
    let q = |f: f64| frames[((frames.len() - 1) as f64 * f) as usize];
    println!("UI frame (CPU side, egui pass) while rendering: median {:.2} ms, p95 {:.2} ms over {} frames", q(0.5), q(0.95), frames.len());
    let mut lat = Vec::new();
    for nb in [5u32, 6, 5, 6, 5, 6, 5] {
        let mut s = h.state().snapshot.as_ref().unwrap().settings.clone();
        s.nb = nb;
        let t = Instant::now();
        h.state_mut().push(Command::Settings(s));
        wait(&mut h, "the new NB", |a| {
            a.snapshot.as_ref().is_some_and(|s| {
                s.settings.nb == nb
                    && s.iteration > 0
                    && s.history
                        .last()
                        .is_some_and(|x| x.counts.camera_paths == nb as u64 * 160 * 160)
            })
        });
        lat.push(t.elapsed().as_secs_f64() * 1e3);
    }
    lat.sort_by(|a, b| a.total_cmp(b));
    println!("NB change -> first snapshot rendered with it: median {:.0} ms (min {:.0}, max {:.0}) over {} changes", lat[lat.len() / 2], lat[0], lat[lat.len() - 1], lat.len());
}
