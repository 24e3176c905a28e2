//! The viewer while its worker renders at full speed, offscreen through egui_kittest (the
//! egui pass on the processor; drawing is the GPU's): the UI frame time, the latency from a key that
//! switches the view to the end of the frame that shows it, the latency from a change of NB to
//! the first snapshot rendered with it, and the render's seconds per iteration beside the UI
//! against the same render alone: `cargo bench --bench ui`. (`benches/ui_latency.py` measures
//! key to screen from outside, on a real window.)

use bdpm::render::Renderer;
use bdpm::viewer::views::ViewMode;
use bdpm::viewer::worker::Command;
use bdpm::viewer::App;
use egui_kittest::Harness;
use std::time::{Duration, Instant};

#[path = "../tests/common/viewer.rs"]
#[allow(dead_code)]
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
    println!(
        "UI frame (egui pass) while rendering: median {:.2} ms, p95 {:.2} ms over {} frames",
        q(0.5),
        q(0.95),
        frames.len()
    );
    // A view key: from the event to the end of the frame whose texture shows the view.
    let mut keys = Vec::new();
    for k in 0..21 {
        let (key, mode) = if k % 2 == 0 {
            (egui::Key::Num2, ViewMode::SigmaMeasured)
        } else {
            (egui::Key::Num0, ViewMode::Image)
        };
        let t = Instant::now();
        h.key_press(key);
        while !(h.state().mode == mode && h.state().rgba_mode() == Some(mode)) {
            h.step();
        }
        if k > 0 {
            keys.push(t.elapsed().as_secs_f64() * 1e3);
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    keys.sort_by(|a, b| a.total_cmp(b));
    let q = |f: f64| keys[((keys.len() - 1) as f64 * f).round() as usize];
    println!("view key -> end of the frame showing it, while rendering: median {:.1} ms, p95 {:.1} ms over {} keys", q(0.5), q(0.95), keys.len());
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
    // The render's throughput (iterations per second of wall time: the worker's snapshots
    // included) beside the UI, against the same render alone (same scene, settings and thread
    // count, as `bdpm render` runs it), each for 10 s, twice in turn.
    let beside = |h: &mut Harness<'static, App>| {
        let first = h.state().snapshot.as_ref().map_or(0, |s| s.iteration);
        let t = Instant::now();
        // Frames at the rate the app asks for them without input (a snapshot's frame).
        while t.elapsed() < Duration::from_secs(10) {
            h.step();
            std::thread::sleep(bdpm::viewer::app::SNAPSHOT_FRAME);
        }
        let last = h.state().snapshot.as_ref().map_or(0, |s| s.iteration);
        (last - first) as f64 / t.elapsed().as_secs_f64()
    };
    let settings = h.state().snapshot.as_ref().unwrap().settings.clone();
    let alone = || {
        let scene = std::sync::Arc::new(bdpm::scene::open_scene(scene, None, None).unwrap());
        let pool = bdpm::render::thread_pool(None, |_| {}).unwrap();
        pool.install(|| {
            let mut r = Renderer::new(scene, settings.clone()).unwrap();
            let t = Instant::now();
            while t.elapsed() < Duration::from_secs(10) {
                r.iterate();
            }
            r.iteration as f64 / t.elapsed().as_secs_f64()
        })
    };
    let mut with_ui = Vec::new();
    let mut without = Vec::new();
    let rounds: usize = std::env::var("BDPM_ROUNDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2);
    for _ in 0..rounds {
        with_ui.push(beside(&mut h));
        h.state_mut().push(Command::Pause);
        h.step();
        without.push(alone());
        h.state_mut().push(Command::Resume);
        h.step();
    }
    // Each pair is measured back to back: their median is robust to the machine's drift
    // between rounds, which the ratio of the two medians is not.
    let ratios: Vec<f64> = with_ui
        .iter()
        .zip(&without)
        .map(|(a, b)| 100.0 * (a / b - 1.0))
        .collect();
    let pairs: Vec<String> = ratios.iter().map(|r| format!("{r:+.1}%")).collect();
    println!(
        "iterations per second beside the UI {:?}, alone {:?}, in turn: median of the pairs {:+.1}% beside the UI (pairs {}; ratio of the medians {:+.1}%)",
        with_ui.iter().map(|x| (x * 10.0).round() / 10.0).collect::<Vec<_>>(),
        without.iter().map(|x| (x * 10.0).round() / 10.0).collect::<Vec<_>>(),
        median(ratios.clone()),
        pairs.join(", "),
        100.0 * (median(with_ui.clone()) / median(without.clone()) - 1.0),
    );
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    if v.is_empty() {
        return f64::NAN;
    }
    v[v.len() / 2]
}
