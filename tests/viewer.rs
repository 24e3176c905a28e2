//! The viewer, driven through egui_kittest with the real worker on a tiny scene.
#![cfg(feature = "viewer")]

use bdpm::viewer::views::ViewMode;
use bdpm::viewer::worker::Command;
use bdpm::viewer::App;
use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;
use std::path::Path;
use std::time::Duration;

#[path = "common/viewer.rs"]
mod viewer_common;
use viewer_common::{harness, iteration, wait, TINY};

/// The EXR a save writes into `dir`, once the status says it is saved.
fn saved_exr(h: &mut Harness<'static, App>, dir: &Path) -> std::path::PathBuf {
    wait(h, "the saved message", |a| a.status.starts_with("saved"));
    std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|x| x == "exr"))
        .expect("an EXR")
}

#[test]
fn starts_and_an_image_appears() {
    let mut h = harness();
    wait(&mut h, "the first snapshot", |a| {
        iteration(a) >= 2 && !a.rgba.is_empty()
    });
    let a = h.state();
    let s = a.snapshot.as_ref().unwrap();
    assert_eq!((s.width, s.height), (32, 32));
    let lit = s.image.iter().filter(|c| c[1] > 0.0).count();
    assert!(lit > 500, "only {lit} pixels lit");
    assert!(a.error.is_none(), "{:?}", a.error);
}

#[test]
fn changing_nb_reaches_the_worker_and_components_keep_accumulating() {
    let mut h = harness();
    wait(&mut h, "a few iterations", |a| iteration(a) >= 3);
    let p = 16 * 32 + 16;
    let before = h.state().snapshot.as_ref().unwrap().noise.get(p).iterations;
    let mut s = h.state().snapshot.as_ref().unwrap().settings.clone();
    s.nb = 6;
    h.state_mut().push(Command::Settings(s));
    wait(&mut h, "NB = 6 in a snapshot", |a| {
        a.snapshot
            .as_ref()
            .is_some_and(|s| s.settings.nb == 6 && s.nb[p] == 6)
    });
    wait(&mut h, "more iterations", |a| {
        a.snapshot.as_ref().unwrap().noise.get(p).iterations > before + 2.0
    });
    // The terms shown are the kept moments evaluated at the new counts. Paused, the snapshot
    // and a saved EXR hold the same iterations: each pixel's terms in the snapshot are its
    // saved moments' at NB = 6, to f32 rounding (the moments by at most 2^-24 of each, the
    // snapshot's term by 2^-24 of itself).
    h.state_mut().push(Command::Pause);
    h.step();
    wait(&mut h, "the pause", |a| {
        a.snapshot.as_ref().is_some_and(|s| s.paused)
    });
    let dir = std::env::temp_dir().join(format!("bdpm-kept-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    h.state_mut().push(Command::SaveExr(dir.clone()));
    let file = saved_exr(&mut h, &dir);
    let e = bdpm::output::exr::read_exr(&file).unwrap();
    let s = h.state().snapshot.as_ref().unwrap().clone();
    let c = |k: &str| e.channel(k).unwrap();
    assert_eq!(c("count.nb")[p], 6.0);
    assert_eq!(c("count.iterations")[p] as f64, s.noise.get(p).iterations);
    let (cm, b, f, l2) = (c("raw.Cm"), c("raw.B"), c("raw.F"), c("raw.L2"));
    let (nf, n) = (s.settings.nf as f64, 6.0);
    let coef = [1.0 / (nf * n), (1.0 - 1.0 / nf) / n, (1.0 - 1.0 / n) / nf];
    let mut nonzero = 0;
    for q in 0..cm.len() {
        let shown = s.noise.get(q).terms;
        if s.nb[q] != 6 || !b[q].is_finite() || !f[q].is_finite() || shown.is_none() {
            continue;
        }
        let shown = shown.unwrap();
        let m = [cm[q] as f64, b[q] as f64, f[q] as f64];
        for k in 0..3 {
            let (x, y) = (m[k], l2[q] as f64);
            let want = coef[k] * (x - y);
            let tol = 2f64.powi(-23) * (coef[k] * (x.abs() + y.abs()) + shown[k].abs());
            assert!(
                (shown[k] - want).abs() <= tol,
                "pixel {q}, term {k}: shown {:e}, moments at NB = 6 give {want:e} (within {tol:e})",
                shown[k]
            );
        }
        nonzero += (shown[1] != 0.0) as usize;
    }
    assert!(nonzero > 500, "{nonzero} pixels with a camera term checked");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_dragged_region_updates_the_statistics() {
    let mut h = harness();
    wait(&mut h, "the image", |a| {
        iteration(a) >= 2 && a.image_rect.is_some()
    });
    let r = h.state().image_rect.unwrap();
    let at =
        |fx: f32, fy: f32| egui::Pos2::new(r.min.x + r.width() * fx, r.min.y + r.height() * fy);
    h.hover_at(at(0.25, 0.25));
    h.step();
    h.drag_at(at(0.25, 0.25));
    h.step();
    for k in 1..=10 {
        let t = 0.25 + 0.025 * k as f32;
        h.hover_at(at(t, t));
        h.step();
    }
    h.drop_at(at(0.5, 0.5));
    h.step();
    wait(&mut h, "the region in a snapshot", |a| {
        a.snapshot
            .as_ref()
            .is_some_and(|s| s.region != [0, 0, 32, 32])
    });
    let s = h.state().snapshot.as_ref().unwrap();
    let g = s.region;
    assert!(
        g[0] >= 7 && g[0] <= 9 && g[2] >= 15 && g[2] <= 17,
        "region {g:?}"
    );
    // The statistics cover exactly the lit pixels of the region (they are recomputed about
    // once a second, so wait for a snapshot whose statistics and image are of one moment).
    let lit_in = |s: &bdpm::viewer::worker::Snapshot| {
        (g[1]..g[3])
            .flat_map(|y| (g[0]..g[2]).map(move |x| (y * s.width + x) as usize))
            .filter(|&q| s.noise.get(q).l > 0.0)
            .count()
    };
    assert!(lit_in(s) > 0);
    wait(&mut h, "statistics over the region's lit pixels", |a| {
        let s = a.snapshot.as_ref().unwrap();
        s.region == g && s.region_stats.pixels == lit_in(s)
    });
}

#[test]
fn save_exr_writes_a_file_with_its_layers() {
    let mut h = harness();
    let dir = std::env::temp_dir().join(format!("bdpm-viewer-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    h.state_mut().exr_dir = dir.clone();
    wait(&mut h, "a few iterations", |a| iteration(a) >= 2);
    h.get_by_label("Save EXR (Ctrl+S)").click();
    h.step();
    let file = saved_exr(&mut h, &dir);
    let e = bdpm::output::exr::read_exr(&file).unwrap();
    // Named by the iterations it holds, and naming its scene by an absolute path.
    let attr = |k: &str| e.attributes.iter().find(|a| a.0 == k).unwrap().1.clone();
    let name = file.file_name().unwrap().to_string_lossy().to_string();
    assert_eq!(
        name,
        format!(
            "bdpm-snapshot-{:05}.exr",
            attr("iterations").parse::<u64>().unwrap()
        )
    );
    assert!(Path::new(&attr("scene")).is_absolute(), "{}", attr("scene"));
    let (w, hh, chans) = (e.width, e.height, e.channels);
    assert_eq!((w, hh), (32, 32));
    for name in ["R", "G", "B", "terms.camera", "sigma.predicted", "raw.F"] {
        assert!(chans.iter().any(|c| c.0 == name), "{name} missing");
    }
}

#[test]
fn apply_sets_the_suggested_counts() {
    let mut h = harness();
    wait(&mut h, "a suggestion", |a| {
        a.snapshot.as_ref().is_some_and(|s| s.suggestion.is_some())
    });
    // Paused, the suggestion shown is the one Apply applies (no newer plan is made, and
    // Apply's next steps wait for iterations).
    h.state_mut().push(Command::Pause);
    h.step();
    wait(&mut h, "the pause", |a| {
        a.snapshot.as_ref().is_some_and(|s| s.paused)
    });
    h.run_steps(3);
    let g = h
        .state()
        .snapshot
        .as_ref()
        .unwrap()
        .suggestion
        .clone()
        .unwrap();
    let cur = h.state().snapshot.as_ref().unwrap().settings.clone();
    assert!(
        (g.nf, g.nb) != (cur.nf, cur.nb),
        "the suggestion must differ from the current counts for Apply to be tested"
    );
    // By its accessibility action: the button may lie below the panel's visible part.
    h.get_by_label("Apply").click_accesskit();
    h.step();
    wait(&mut h, "the suggested counts", |a| {
        a.snapshot
            .as_ref()
            .is_some_and(|s| s.settings.nf == g.nf && s.settings.nb == g.nb)
    });
}

#[test]
fn a_bad_scene_shows_an_error_and_the_app_survives() {
    let mut h = harness();
    wait(&mut h, "a few iterations", |a| iteration(a) >= 2);
    h.state_mut().scene_path = "/nonexistent/scene.toml".into();
    h.get_by_label("Load").click();
    h.step();
    wait(&mut h, "the error", |a| {
        a.error
            .as_deref()
            .is_some_and(|e| e.contains("/nonexistent/scene.toml"))
    });
    let it = iteration(h.state());
    wait(&mut h, "rendering to go on", |a| iteration(a) > it + 1);
    // And another scene still loads.
    h.state_mut().push(Command::LoadScene(TINY.into()));
    wait(&mut h, "the error cleared", |a| a.error.is_none());
}

#[test]
fn offscreen_snapshots_of_the_main_views() {
    let mut h = harness();
    wait(&mut h, "a suggestion", |a| {
        a.snapshot
            .as_ref()
            .is_some_and(|s| s.suggestion.is_some() && s.iteration >= 40)
    });
    h.state_mut().push(Command::Pause);
    // The error without a reference is in the snapshot, its map has values, and the panel
    // shows it.
    {
        let s = h.state().snapshot.clone().unwrap();
        let e = s
            .error_estimate
            .expect("an error estimate after 40 iterations");
        assert!(e.variance.value.is_some_and(|v| v > 0.0), "{}", e.line());
        let map = s.bias_map.clone().expect("a bias map");
        assert!(map.iter().filter(|v| v.is_finite()).count() > map.len() / 2);
        h.run_steps(3);
        let shown = h.query_by_label_contains("Without a reference").is_some();
        assert!(shown, "the panel shows the error estimate");
    }
    let out = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("viewer-snapshots");
    std::fs::create_dir_all(&out).unwrap();
    for mode in [
        ViewMode::Image,
        ViewMode::Components,
        ViewMode::SigmaPredicted,
        ViewMode::Starvation,
        ViewMode::BiasRatio,
    ] {
        h.state_mut().mode = mode;
        h.run_steps(3);
        let img = h
            .render()
            .expect("offscreen render (a wgpu adapter, e.g. Mesa's lavapipe)");
        img.save(out.join(format!("{:?}.png", mode))).unwrap();
        // The view area holds more than one colour.
        let r = h.state().image_rect.unwrap();
        let px = |fx: f32, fy: f32| {
            *img.get_pixel(
                (r.min.x + r.width() * fx) as u32,
                (r.min.y + r.height() * fy) as u32,
            )
        };
        let mut colours: Vec<_> = (0..16)
            .flat_map(|i| (0..16).map(move |j| ((i as f32 + 0.5) / 16.0, (j as f32 + 0.5) / 16.0)))
            .map(|(x, y)| px(x, y))
            .collect();
        colours.sort_by_key(|p| p.0);
        colours.dedup();
        assert!(colours.len() >= 2, "{mode:?} view is uniform");
    }
}

#[test]
fn the_file_browser_opens_a_scene() {
    let mut h = harness();
    wait(&mut h, "a few iterations", |a| iteration(a) >= 1);
    h.get_by_label("Open…").click();
    h.step();
    assert!(h.state().browser.is_some(), "the browser opened");
    h.state_mut().browser = Some(std::path::PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets"
    )));
    h.run_steps(2);
    h.get_by_label("cornell_color.toml").click();
    h.step();
    wait(&mut h, "the coloured box", |a| {
        a.snapshot
            .as_ref()
            .is_some_and(|s| s.scene.ends_with("cornell_color.toml"))
    });
    assert!(h.state().browser.is_none(), "the browser closed");
}

/// The efficiency landscape comes from exactly the suggestion's sums and timing model, its
/// marker is the best cell inside the suggestion's search box, and that cell is no worse
/// than the cell of the current counts.
#[test]
fn the_landscape_marker_is_its_minimum_inside_the_search_box() {
    let mut h = harness();
    wait(&mut h, "a suggestion", |a| {
        a.snapshot
            .as_ref()
            .is_some_and(|s| s.suggestion.is_some() && s.model.is_some())
    });
    let s = h.state().snapshot.clone().unwrap();
    let (m, g) = (s.model.unwrap(), s.suggestion.clone().unwrap());
    let (nf0, nb0) = (s.settings.nf as f64, s.settings.nb as f64);
    let ls = bdpm::viewer::charts::landscape_grid(&m, &g, nf0, nb0, s.image.len());
    let centre = |c: usize, r: usize| {
        [
            ls.lf[0] + (ls.lf[1] - ls.lf[0]) * (c as f64 + 0.5) / ls.cols as f64,
            ls.lb[0] + (ls.lb[1] - ls.lb[0]) * (r as f64 + 0.5) / ls.rows as f64,
        ]
    };
    let (mut best, mut inside) = (f64::INFINITY, 0);
    let mut at_marker = None;
    for r in 0..ls.rows {
        for c in 0..ls.cols {
            let [x, y] = centre(c, r);
            let v = ls.vals[r * ls.cols + c];
            // The map is J of the suggestion's own sums.
            let j = bdpm::analysis::optimise::j_uniform(
                &m,
                &g.sums,
                s.image.len(),
                10f64.powf(x),
                10f64.powf(y),
            );
            assert!((v - j.max(1e-300).log10()).abs() < 1e-9);
            if x >= ls.bbox[0] && x <= ls.bbox[1] && y >= ls.bbox[2] && y <= ls.bbox[3] {
                inside += 1;
                best = best.min(v);
            }
            if [x, y] == ls.marker {
                at_marker = Some(v);
            }
        }
    }
    assert!(inside > 0, "the box holds grid cells");
    assert_eq!(at_marker, Some(best), "the marker is the box's best cell");
}

/// Shortcuts from key events: Ctrl+S tapped within one frame still saves (the modifier is
/// the event's, not the frame's), and Shift+1 arrives from X11 as `!`.
#[test]
fn shortcuts_follow_the_key_events() {
    let mut h = harness();
    let dir = std::env::temp_dir().join(format!("bdpm-keys-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    h.state_mut().exr_dir = dir.clone();
    wait(&mut h, "a few iterations", |a| iteration(a) >= 2);
    // Press and release within the same frame: the frame-time modifier state is already up.
    h.event_modifiers(
        egui::Event::Key {
            key: egui::Key::S,
            physical_key: None,
            pressed: true,
            repeat: false,
            modifiers: egui::Modifiers::COMMAND,
        },
        egui::Modifiers::COMMAND,
    );
    h.event(egui::Event::Key {
        key: egui::Key::S,
        physical_key: None,
        pressed: false,
        repeat: false,
        modifiers: egui::Modifiers::NONE,
    });
    h.step();
    wait(&mut h, "the saved message", |a| {
        a.status.starts_with("saved")
    });
    assert_eq!(h.state().zoom, None);
    h.key_press(egui::Key::Exclamationmark);
    h.step();
    assert_eq!(h.state().zoom, Some(1.0), "Shift+1 as `!` sets 1:1");
}

/// Pixels with no signal are drawn in the no-data colour in the component map, not at full
/// intensity.
#[test]
fn pixels_without_signal_are_drawn_as_no_data() {
    // The tiny scene with a field of view wide enough to see past the box: those pixels
    // meet no surface and stay without signal however long the render runs.
    let dir = std::env::temp_dir().join(format!("bdpm-no-data-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let obj = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/cornell_gray.obj");
    let scene = std::fs::read_to_string(TINY)
        .unwrap()
        .replace("vfov_deg = 39.3", "vfov_deg = 90")
        .replace("../../assets/cornell_gray.obj", obj);
    let path = dir.join("wide.toml");
    std::fs::write(&path, scene).unwrap();
    let path = path.to_str().unwrap().to_string();
    let mut h = Harness::builder()
        .with_size(egui::Vec2::new(1400.0, 900.0))
        .wgpu()
        .build_eframe(|cc| App::new(&cc.egui_ctx, Some(path)));
    wait(&mut h, "a few iterations", |a| iteration(a) >= 3);
    h.state_mut().mode = ViewMode::Components;
    h.run_steps(3);
    let a = h.state();
    let s = a.snapshot.as_ref().unwrap();
    let dark: Vec<usize> = (0..s.noise.len())
        .filter(|&p| s.noise.get(p).l <= 0.0)
        .collect();
    assert!(!dark.is_empty(), "the wide view has pixels past the box");
    for &p in &dark {
        assert_eq!(&a.rgba[4 * p..4 * p + 3], &bdpm::viewer::views::NO_DATA);
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Enter in the scene field loads what it names (here a file that does not exist: the error
/// line says so and the viewer keeps running).
#[test]
fn enter_in_the_scene_field_loads_it() {
    let mut h = harness();
    wait(&mut h, "the first snapshot", |a| iteration(a) >= 1);
    h.state_mut().scene_path = "/nonexistent/scene.toml".into();
    h.get_by_label("file").click();
    h.run_steps(2);
    h.key_press(egui::Key::Enter);
    h.run_steps(2);
    wait(&mut h, "the error line", |a| {
        a.error
            .as_deref()
            .is_some_and(|e| e.contains("nonexistent"))
    });
}

/// A goal of iterations pauses the render there and says so; the count stops moving.
#[test]
fn a_goal_of_iterations_pauses_there() {
    let mut h = harness();
    wait(&mut h, "the first snapshot", |a| iteration(a) >= 1);
    let start = iteration(h.state());
    h.state_mut()
        .push(Command::Goal(bdpm::viewer::worker::Goal::Iterations(5)));
    wait(&mut h, "the goal", |a| {
        a.snapshot
            .as_ref()
            .is_some_and(|s| s.goal.reached.is_some() && s.paused)
    });
    let at = iteration(h.state());
    let from = h.state().snapshot.as_ref().unwrap().goal.from_iteration;
    assert!(from >= start);
    assert_eq!(at, from + 5, "paused exactly at the goal");
    std::thread::sleep(Duration::from_millis(300));
    h.run_steps(3);
    assert_eq!(iteration(h.state()), at, "paused at the goal");
    assert!(h.state().snapshot.as_ref().unwrap().goal.reached.as_deref() == Some("5 iterations"));
}

/// What the viewer remembers survives a round trip through its stored form and is taken back
/// by a new viewer.
#[test]
fn preferences_round_trip() {
    use bdpm::viewer::app::Prefs;
    let mut h = harness();
    wait(&mut h, "the first snapshot", |a| iteration(a) >= 1);
    {
        let a = h.state_mut();
        a.mode = ViewMode::Camera;
        a.exposure = 1.5;
        a.tone = bdpm::viewer::views::ToneMap::Reinhard;
        a.show_charts = false;
        a.target_rms = 0.02;
    }
    let stored = h.state().prefs().to_json();
    let p = Prefs::from_json(&stored).expect("parses back");
    assert_eq!(p, h.state().prefs());
    let mut h2 = harness();
    h2.state_mut().apply_prefs(&p);
    let b = h2.state();
    assert_eq!(b.mode, ViewMode::Camera);
    assert_eq!(b.exposure, 1.5);
    assert_eq!(b.tone, bdpm::viewer::views::ToneMap::Reinhard);
    assert!(!b.show_charts);
    assert_eq!(b.target_rms, 0.02);
    assert!(Prefs::from_json("garbage").is_none());
}

/// Escape cancels an edit of the scene field: it holds what it held before.
#[test]
fn escape_cancels_the_scene_field_edit() {
    let mut h = harness();
    wait(&mut h, "the first snapshot", |a| iteration(a) >= 1);
    let before = h.state().scene_path.clone();
    h.get_by_label("file").click();
    h.run_steps(2);
    h.get_by_label("file").type_text("/elsewhere.toml");
    h.run_steps(2);
    assert_ne!(h.state().scene_path, before, "the text was typed");
    h.key_press(egui::Key::Escape);
    h.run_steps(2);
    assert_eq!(h.state().scene_path, before);
    assert!(h.state().error.is_none(), "nothing was loaded");
}

/// An idle window draws less and less often, within its bounds, and any input brings the
/// quick frames back (the render beside an idle window: benches/ui_throughput.py).
#[test]
fn an_idle_window_slows_its_frames_within_bounds() {
    use bdpm::viewer::app::{frame_wait, IDLE_AFTER, IDLE_FRAME, IDLE_FRAME_MAX, SNAPSHOT_FRAME};
    let s = Duration::from_secs_f64;
    assert_eq!(frame_wait(s(0.0)), SNAPSHOT_FRAME);
    assert_eq!(frame_wait(IDLE_AFTER), SNAPSHOT_FRAME);
    assert_eq!(frame_wait(s(3.0)), IDLE_FRAME);
    assert_eq!(frame_wait(s(16.0)), s(2.0));
    assert_eq!(frame_wait(s(3600.0)), IDLE_FRAME_MAX);
    let mut last = Duration::ZERO;
    for k in 0..600 {
        let w = frame_wait(s(k as f64 * 0.1));
        assert!(w >= last && w <= IDLE_FRAME_MAX, "at {k}: {w:?}");
        last = w;
    }
}

/// After a change of counts the image keeps the iterations before it, combined with those
/// after it by the law's weights (as `suggest --then-render` does): shown in the status
/// bar, consistent from one snapshot to the next (the earlier part's sums stay fixed), and
/// gone when the render restarts.
#[test]
fn a_change_of_counts_keeps_the_earlier_iterations_in_the_image() {
    let mut h = harness();
    wait(&mut h, "iterations and a suggestion", |a| {
        iteration(a) >= 4 && a.snapshot.as_ref().is_some_and(|s| s.suggestion.is_some())
    });
    let before = iteration(h.state());
    let mut s = h.state().snapshot.as_ref().unwrap().settings.clone();
    s.nb *= 2;
    h.state_mut().push(Command::Settings(s.clone()));
    wait(&mut h, "the earlier iterations kept", |a| {
        a.snapshot
            .as_ref()
            .is_some_and(|s| s.kept.is_some_and(|(n, _)| s.iteration >= n + 2))
    });
    let lum = |c: [f32; 3]| 0.2126 * c[0] as f64 + 0.7152 * c[1] as f64 + 0.0722 * c[2] as f64;
    // Per pixel: image = w P/np + (1 - w)(T - P)/nf, T = N L the plain sum, P the sum of
    // the kept part. One snapshot gives P; the next must agree with it.
    let take = |a: &App| {
        let s = a.snapshot.as_ref().unwrap();
        let (np, w) = s.kept.unwrap();
        let n = s.iteration as f64;
        let nf = n - np as f64;
        let px: Vec<(f64, f64)> = (0..s.image.len())
            .map(|p| (lum(s.image[p]), s.noise.get(p).l * n))
            .collect();
        (np as f64, w, nf, px, s.iteration)
    };
    let (np, w1, nf1, px1, it1) = take(h.state());
    assert!(np >= before as f64, "{np} kept, {before} before the change");
    assert!(w1 > 0.0 && w1 < 1.0, "weight {w1}");
    wait(&mut h, "a later snapshot", |a| iteration(a) >= it1 + 3);
    let (np2, w2, nf2, px2, _) = take(h.state());
    assert_eq!(np, np2);
    let mut checked = 0;
    // (the image is f32: P carries its rounding, amplified by c2 / c1)
    let (c1, c2) = (w1 / np - (1.0 - w1) / nf1, w2 / np - (1.0 - w2) / nf2);
    assert!(
        c1.abs() > 1e-3 / np,
        "the weights are the plain mean's: {w1}"
    );
    for ((i1, t1), (i2, t2)) in px1.iter().zip(&px2) {
        if *t1 <= 0.0 {
            continue;
        }
        let p = (i1 - (1.0 - w1) * t1 / nf1) / c1;
        let want = w2 * p / np + (1.0 - w2) * (t2 - p) / nf2;
        let tol = 1e-5 * (i2.abs() + i1.abs() * (c2 / c1).abs()) + 1e-9;
        assert!((i2 - want).abs() <= tol, "{i2} vs {want} (tolerance {tol})");
        checked += 1;
    }
    assert!(checked > 100, "{checked} pixels checked");
    // A restart (another seed) drops the kept part.
    s.seed += 1;
    h.state_mut().push(Command::Settings(s));
    wait(&mut h, "a restarted image", |a| {
        a.snapshot
            .as_ref()
            .is_some_and(|s| s.kept.is_none() && s.iteration >= 1 && s.iteration < it1)
    });
}
