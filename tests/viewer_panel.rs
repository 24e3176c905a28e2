//! The viewer against image A (a pin, a reference EXR, the error chart) and its side
//! panel's fields, driven through egui_kittest with the real worker on a tiny scene.
#![cfg(feature = "viewer")]

use bdpm::viewer::views::ViewMode;
use bdpm::viewer::worker::Command;
use bdpm::viewer::App;
use egui_kittest::kittest::Queryable;

#[path = "common/viewer.rs"]
mod viewer_common;
use viewer_common::{harness, iteration, wait, TINY};

/// Image A pinned from the render: the error against it is charted, the difference views
/// draw, A flips with the key A and sits beside B with the key B.
#[test]
fn a_pinned_image_is_compared_with_the_live_render() {
    let mut h = harness();
    wait(&mut h, "a few iterations", |a| iteration(a) >= 4);
    h.state_mut().push(Command::PinReference);
    wait(&mut h, "image A", |a| {
        a.snapshot
            .as_ref()
            .is_some_and(|s| s.reference.is_some() && s.reference_error.is_some())
    });
    let name = h
        .state()
        .snapshot
        .as_ref()
        .unwrap()
        .reference
        .as_ref()
        .unwrap()
        .name
        .clone();
    assert!(name.starts_with("pinned at iteration"), "{name}");
    // A new, independent run (another seed) against the pinned one: the error track grows,
    // and the error splits.
    let mut st = h.state().snapshot.as_ref().unwrap().settings.clone();
    st.seed += 1;
    h.state_mut().push(Command::Settings(st));
    wait(&mut h, "two points of the error against A", |a| {
        a.snapshot
            .as_ref()
            .is_some_and(|s| s.error_track.len() >= 2 && s.iteration >= 8 && s.settings.seed > 1)
    });
    let s = h.state().snapshot.clone().unwrap();
    let e = s.reference_error.unwrap();
    let (m, v, b) = (
        e.rel_mse.value.unwrap(),
        e.variance.value.unwrap(),
        e.bias2.value.unwrap(),
    );
    assert!(m > 0.0 && v > 0.0);
    assert!((m - v - b - e.reference_variance.unwrap()).abs() <= 1e-9 * m);
    // The difference views: finite values where A has signal, their colour bars named.
    for mode in [ViewMode::Difference, ViewMode::BiasZ] {
        let vals: Vec<f32> = (0..s.noise.len())
            .map(|p| bdpm::viewer::views::scalar(&s, mode, p))
            .collect();
        assert!(
            vals.iter().filter(|x| x.is_finite()).count() > 500,
            "{mode:?}"
        );
        let (_, bar, _) =
            bdpm::viewer::views::render(&s, mode, 0.0, bdpm::viewer::views::ToneMap::Filmic);
        assert!(bar.unwrap().unit.contains("B - A"), "{mode:?}");
    }
    // Same scene, same radius, independent runs: B - A is noise alone, and (B - A) / its
    // estimated noise is about t-distributed with at least 7 degrees of freedom, within +-3
    // for 98% of pixels; 90% leaves room for the non-normal tails of a few iterations.
    let z: Vec<f32> = (0..s.noise.len())
        .map(|p| bdpm::viewer::views::scalar(&s, ViewMode::BiasZ, p))
        .filter(|x| x.is_finite())
        .collect();
    let inside = z.iter().filter(|x| x.abs() <= 3.0).count() as f64 / z.len() as f64;
    assert!(inside > 0.9, "{inside}");
    // Key A: the image view shows A's pixels; key A again: B's.
    h.key_press(egui::Key::A);
    h.step();
    h.step();
    let a = h.state();
    assert!(a.showing_a());
    let want = bdpm::viewer::views::image_rgba(
        &a.snapshot
            .as_ref()
            .unwrap()
            .reference
            .as_ref()
            .unwrap()
            .data
            .rgb,
        a.exposure,
        a.tone,
    );
    assert_eq!(a.rgba, want, "the texture is image A's");
    h.key_press(egui::Key::A);
    h.step();
    assert!(!h.state().showing_a());
    // Key B: side by side, B (where the region is dragged) in the right half.
    let full = h.state().image_rect.unwrap();
    h.key_press(egui::Key::B);
    h.step();
    h.step();
    let a = h.state();
    assert!(a.side_by_side && a.texture_a.is_some());
    let r = a.image_rect.unwrap();
    assert!(r.center().x > full.center().x + 10.0, "{r:?} vs {full:?}");
}

/// A reference EXR loads as image A; one of the wrong size is refused with its reason.
#[test]
fn a_reference_exr_loads_as_image_a() {
    let dir = std::env::temp_dir().join(format!("bdpm-viewer-ref-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scene = std::sync::Arc::new(bdpm::scene::open_scene(TINY, None, None).unwrap());
    let mut r =
        bdpm::render::Renderer::new(scene.clone(), bdpm::render::Settings::from_scene(&scene))
            .unwrap();
    for _ in 0..6 {
        r.iterate();
    }
    let good = dir.join("ref.exr");
    bdpm::output::exr::write_exr(&r, &good, 1.0).unwrap();
    let small = dir.join("small.exr");
    let small_scene = std::sync::Arc::new(bdpm::scene::open_scene(TINY, Some(8), Some(8)).unwrap());
    let mut r8 = bdpm::render::Renderer::new(
        small_scene.clone(),
        bdpm::render::Settings::from_scene(&small_scene),
    )
    .unwrap();
    r8.iterate();
    bdpm::output::exr::write_exr(&r8, &small, 1.0).unwrap();
    let mut h = harness();
    wait(&mut h, "a few iterations", |a| iteration(a) >= 2);
    h.state_mut().push(Command::LoadReference(small.clone()));
    wait(&mut h, "the size error", |a| {
        a.error
            .as_deref()
            .is_some_and(|e| e.contains("the reference is 8x8"))
    });
    h.state_mut().push(Command::LoadReference(good.clone()));
    wait(&mut h, "image A from the EXR", |a| {
        a.snapshot.as_ref().is_some_and(|s| {
            s.reference
                .as_ref()
                .is_some_and(|x| x.name == good.display().to_string())
                && s.reference_error.is_some()
        })
    });
    let s = h.state().snapshot.clone().unwrap();
    let a = s.reference.as_ref().unwrap();
    // A holds the EXR's pixels and, from a bdpm EXR, the variance of its mean.
    let img = r.mean_image();
    assert_eq!(a.data.rgb, img);
    assert!(a.data.var.is_some());
    assert!(s.reference_error.unwrap().reference_variance.is_some());
}

#[test]
fn the_crossover_is_where_bias_stays_above_the_variance() {
    use bdpm::viewer::worker::ErrorPoint;
    let pt = |t: f64, v: f64, b: f64| ErrorPoint {
        seconds: t,
        rel_mse: v + b,
        variance: v,
        bias2: b,
        bias2_se: 0.0,
        predicted_variance: v,
        reference_variance: None,
    };
    let c = bdpm::viewer::charts::crossover;
    assert_eq!(c(&[]), None);
    assert_eq!(c(&[pt(1.0, 1.0, 0.1), pt(2.0, 0.5, 0.1)]), None);
    // Above once, then below again, then above for good from t = 8.
    let t = [
        pt(1.0, 1.0, 0.1),
        pt(2.0, 0.1, 0.5),
        pt(4.0, 0.3, 0.2),
        pt(8.0, 0.1, 0.2),
        pt(16.0, 0.05, 0.2),
    ];
    assert_eq!(c(&t), Some(8.0));
    assert_eq!(c(&t[3..]), Some(8.0));
    // Above by less than twice its standard error: not yet.
    let mut u = t;
    u[4].bias2_se = 0.1;
    assert_eq!(c(&u), None);
    // Above, but a reference whose own variance could explain it: not called bias.
    let mut u = t;
    u[4].reference_variance = Some(0.1);
    assert_eq!(c(&u), None);
}

/// A middle-button pan follows the pointer from the press on, also when the press, a fast
/// 120-pixel move and the release all fall within one frame (a slow frame under load).
#[test]
fn a_fast_middle_drag_pans_from_the_press() {
    let mut h = harness();
    wait(&mut h, "the image", |a| {
        iteration(a) >= 2 && a.image_rect.is_some()
    });
    let c = h.state().image_rect.unwrap().center();
    h.hover_at(c);
    h.step();
    let before = h.state().image_rect.unwrap();
    h.event(egui::Event::PointerButton {
        pos: c,
        button: egui::PointerButton::Middle,
        pressed: true,
        modifiers: egui::Modifiers::NONE,
    });
    h.event(egui::Event::PointerMoved(c + egui::Vec2::new(120.0, 40.0)));
    h.event(egui::Event::PointerButton {
        pos: c + egui::Vec2::new(120.0, 40.0),
        button: egui::PointerButton::Middle,
        pressed: false,
        modifiers: egui::Modifiers::NONE,
    });
    h.step();
    h.step();
    let after = h.state().image_rect.unwrap();
    let moved = after.center() - before.center();
    assert!(
        (moved - egui::Vec2::new(120.0, 40.0)).length() < 1.0,
        "the image moved by {moved:?}"
    );
}

#[test]
fn the_tail_map_is_kept_only_while_it_is_shown() {
    let mut h = harness();
    wait(&mut h, "statistics", |a| {
        a.snapshot
            .as_ref()
            .is_some_and(|s| s.suggestion.is_some() && s.iteration >= 4)
    });
    let before = h.state().snapshot.clone().unwrap();
    assert!(before.tail_map.is_none());
    // Until it comes, the view says so rather than drawing every tile as undiagnosable.
    let bar = |s: &bdpm::viewer::worker::Snapshot| {
        bdpm::viewer::views::render(
            s,
            ViewMode::Tails,
            0.0,
            bdpm::viewer::views::ToneMap::Filmic,
        )
        .1
        .unwrap()
        .unit
    };
    assert!(bar(&before).starts_with("computing"), "{}", bar(&before));
    // Switching to the view asks the worker for it: it comes at once, for every pixel.
    h.state_mut().mode = ViewMode::Tails;
    wait(&mut h, "the tail map", |a| {
        a.snapshot.as_ref().is_some_and(|s| s.tail_map.is_some())
    });
    let s = h.state().snapshot.clone().unwrap();
    assert_eq!(s.tail_map.as_ref().unwrap().len(), s.image.len());
    assert!(bar(&s).starts_with("tail shape"), "{}", bar(&s));
    // Leaving the view drops it.
    h.state_mut().mode = ViewMode::Image;
    wait(&mut h, "no tail map", |a| {
        a.snapshot.as_ref().is_some_and(|s| s.tail_map.is_none())
    });
}

/// A value typed into a settings field applies on Enter, as typed: "0.009" for the radius is
/// 0.009 (the "0" typed on the way never applies), and "0" alone is refused in red with the
/// reason while the render goes on at the radius it had.
#[test]
fn typed_values_apply_on_enter_as_typed() {
    let mut h = harness();
    wait(&mut h, "the first snapshot", |a| iteration(a) >= 1);
    let radius = |a: &App| a.snapshot.as_ref().unwrap().settings.radius;
    let before = radius(h.state());
    for (text, accepted) in [("0", false), ("0.009", true)] {
        h.get_by_label("radius").click();
        h.run_steps(2);
        h.event(egui::Event::Key {
            key: egui::Key::A,
            physical_key: None,
            pressed: true,
            repeat: false,
            modifiers: egui::Modifiers::COMMAND,
        });
        h.get_by_label("radius").type_text(text);
        h.run_steps(3);
        assert_eq!(radius(h.state()), before, "nothing applies while typing");
        h.key_press(egui::Key::Enter);
        h.run_steps(3);
        if accepted {
            wait(&mut h, "the typed radius", |a| {
                a.snapshot.as_ref().unwrap().settings.radius == 0.009
            });
            assert_eq!(h.state().edit_error, None);
        } else {
            let e = h.state().edit_error.clone().unwrap_or_default();
            assert!(e.contains("radius 0 refused"), "{e:?}");
            h.run_steps(5);
            assert_eq!(radius(h.state()), before, "a refused value never applies");
        }
    }
}

/// Samples per pixel count the camera paths that were traced: 5 iterations at NB 4, then 3
/// at NB 8, are 44 per pixel (not 8 x 8 = 64, the iterations times the current NB).
#[test]
fn samples_per_pixel_count_what_was_traced() {
    use bdpm::viewer::worker::Goal;
    let mut h = harness();
    wait(&mut h, "the first snapshot", |a| iteration(a) >= 1);
    // Start again from nothing, pause after 5 iterations at the scene's NB 4.
    h.state_mut().push(Command::Reset);
    h.state_mut().push(Command::Goal(Goal::Iterations(5)));
    let paused = |a: &App| {
        a.snapshot
            .as_ref()
            .is_some_and(|s| s.goal.reached.is_some() && s.paused)
    };
    wait(&mut h, "5 iterations", paused);
    let s = h.state().snapshot.clone().unwrap();
    assert_eq!((s.iteration, s.settings.nb), (5, 4));
    let mut more = s.settings.clone();
    more.nb = 8;
    h.state_mut().push(Command::Settings(more));
    h.state_mut().push(Command::Goal(Goal::Iterations(3)));
    // (A snapshot published after the new counts but before the new goal is still paused
    // at 5: the wait asks for the iterations too, and the goal must stop them at 8.)
    wait(&mut h, "3 more at NB 8", |a| {
        paused(a) && iteration(a) >= 8 && a.snapshot.as_ref().is_some_and(|s| s.settings.nb == 8)
    });
    let s = h.state().snapshot.clone().unwrap();
    assert_eq!(s.iteration, 8);
    assert_eq!(s.samples_per_pixel, 5.0 * 4.0 + 3.0 * 8.0);
}

/// A remembered exposure that makes the image unreadable is shown beside it and undone in
/// one step: the "0 EV" button beside the slider.
#[test]
fn the_exposure_resets_in_one_step() {
    let mut h = harness();
    wait(&mut h, "the first snapshot", |a| iteration(a) >= 1);
    h.state_mut().exposure = 7.5;
    h.run_steps(2);
    let _ = h.get_by_label("exposure +7.5 EV");
    h.get_by_label("0 EV").click();
    h.run_steps(2);
    assert_eq!(h.state().exposure, 0.0);
    assert!(h.query_by_label("0 EV").is_none(), "no reset at 0 EV");
}

/// Right after a reset, a time-series chart has nothing to draw a line through: it says so
/// instead of drawing one point on axes of no range.
#[test]
fn a_chart_without_two_points_says_so() {
    let mut h = harness();
    wait(&mut h, "the first snapshot", |a| iteration(a) >= 1);
    h.state_mut().show_charts = true;
    h.state_mut().push(Command::Pause);
    h.state_mut().push(Command::Reset);
    wait(&mut h, "the reset", |a| {
        a.snapshot
            .as_ref()
            .is_some_and(|s| s.iteration == 0 && s.sigma_track.len() < 2)
    });
    h.run_steps(2);
    assert_eq!(
        h.query_all_by_label(bdpm::viewer::charts::WAITING).count(),
        2,
        "the rms and the sigma chart"
    );
}

/// Apply goes on by itself, as `suggest --rounds` does: after iterations at the applied
/// counts it either takes the next step (saying so, the counts the step names then running)
/// or says where the steps end; a change of settings by hand ends them.
#[test]
fn apply_steps_toward_the_optimum_and_says_where_it_ends() {
    let mut h = harness();
    wait(&mut h, "a suggestion", |a| {
        a.snapshot.as_ref().is_some_and(|s| s.suggestion.is_some())
    });
    h.state_mut().push(Command::ApplySuggestion {
        per_pixel: false,
        radius: None,
    });
    h.step();
    wait(&mut h, "Apply's next step or its end", |a| {
        a.status.starts_with("Apply")
    });
    let status = h.state().status.clone();
    eprintln!("{status}");
    if let Some(rest) = status.strip_prefix("Apply, step ") {
        // "Apply, step 2: NF 1234, NB 5 (...)": those counts run next.
        let nums: Vec<u64> = rest
            .split(|c: char| !c.is_ascii_digit())
            .filter(|t| !t.is_empty())
            .take(3)
            .map(|t| t.parse().unwrap())
            .collect();
        wait(&mut h, "the step's counts", |a| {
            a.snapshot
                .as_ref()
                .is_some_and(|s| s.settings.nf == nums[1] && s.settings.nb as u64 == nums[2])
        });
    } else {
        assert!(status.starts_with("Apply: the steps end at NF"), "{status}");
    }
}

/// The side panel says how old its analysis is, and the worker never lets it grow older
/// than its cap, whatever the statistics cost.
#[test]
fn the_analysis_shows_its_age_and_keeps_its_cadence() {
    let mut h = harness();
    wait(&mut h, "a suggestion", |a| {
        a.snapshot.as_ref().is_some_and(|s| s.suggestion.is_some())
    });
    h.run_steps(2);
    let age = h.state().snapshot.as_ref().unwrap().analysis_age;
    assert!(
        age <= bdpm::viewer::worker::ANALYSIS_AGE_MAX.as_secs_f64() + 1.0,
        "{age} s"
    );
    let label = format!("(updated {age:.0} s ago)");
    assert!(
        h.query_by_label(&label).is_some() || h.query_by_label_contains("(updated ").is_some(),
        "no age label"
    );
}

/// The exposure slider's double-click resets it to 0 EV: a single click off its centre sets
/// the value under the pointer, a second pair of clicks in quick succession at the same
/// place resets it (the slider's own click sets the value first, the double-click then 0).
#[test]
fn a_double_click_on_the_exposure_slider_resets_it() {
    let mut h = harness();
    wait(&mut h, "the first snapshot", |a| iteration(a) >= 1);
    h.state_mut().exposure = 7.5;
    h.run_steps(2);
    let r = h.get_by_label("exposure +7.5 EV").rect();
    let pos = egui::pos2(r.left() + 0.75 * r.width(), r.center().y);
    let click = |h: &egui_kittest::Harness<'_, App>| {
        for pressed in [true, false] {
            h.event(egui::Event::PointerButton {
                pos,
                button: egui::PointerButton::Primary,
                pressed,
                modifiers: egui::Modifiers::default(),
            });
        }
    };
    h.event(egui::Event::PointerMoved(pos));
    click(&h);
    h.run_steps(2);
    let single = h.state().exposure;
    assert!(
        single > 1.0 && single < 7.0,
        "a click at 3/4 of the slider sets about +4 EV, got {single}"
    );
    // Two clicks in one frame (the harness gives each queued event a frame of its own, 0.25 s
    // apart, and egui's double-click delay is 0.3 s: the events go into one frame's input).
    for _ in 0..2 {
        for pressed in [true, false] {
            h.input_mut().events.push(egui::Event::PointerButton {
                pos,
                button: egui::PointerButton::Primary,
                pressed,
                modifiers: egui::Modifiers::default(),
            });
        }
    }
    h.step();
    h.run_steps(2);
    assert_eq!(h.state().exposure, 0.0, "after {single}");
}

/// "Choose the radius" runs a pilot at each radius for the budget, as `suggest --budget`
/// does. At six times the scene's radius the bias stands far above the noise after 20 s
/// (`suggest tests/data/tiny.toml --radius-rel 0.05 --budget 30` chooses x0.71, at least
/// 1.8x lower error): a smaller radius is chosen, and Apply renders at it and its counts.
#[test]
fn the_radius_chosen_for_a_budget_is_applied_with_its_counts() {
    let mut h = harness();
    wait(&mut h, "the first snapshot", |a| iteration(a) >= 1);
    let mut s = h.state().snapshot.as_ref().unwrap().settings.clone();
    s.radius *= 6.0;
    let big = s.radius;
    h.state_mut().push(Command::Settings(s));
    h.step();
    wait(&mut h, "iterations at the large radius", |a| {
        a.snapshot
            .as_ref()
            .is_some_and(|s| s.settings.radius == big && s.iteration >= 4)
    });
    h.state_mut().radius_budget = 20.0;
    h.get_by_label("Choose the radius").click_accesskit();
    h.step();
    wait(&mut h, "the radius choice", |a| {
        a.snapshot
            .as_ref()
            .is_some_and(|s| s.radius_choice.is_some())
    });
    h.run_steps(2);
    let d = h
        .state()
        .snapshot
        .as_ref()
        .unwrap()
        .radius_choice
        .clone()
        .unwrap();
    let factors: Vec<f64> = d.points.iter().map(|p| p.factor).collect();
    assert_eq!(factors, [0.5, 0.71, 1.0, 1.41, 2.0]);
    assert!(d.recommended && d.factor < 1.0, "{}", d.decided_by);
    assert!(
        h.query_by_label(&bdpm::viewer::worker::choice_line(&d))
            .is_some(),
        "the panel does not show the choice"
    );
    let p = d.points[d.chosen].clone();
    h.get_by_label("Apply").click_accesskit();
    h.step();
    wait(&mut h, "the chosen radius and its counts", |a| {
        a.snapshot.as_ref().is_some_and(|s| {
            (s.settings.radius as f64 - p.radius).abs() <= 1e-6 * p.radius
                && (s.settings.nf, s.settings.nb) == (p.nf, p.nb)
                && s.radius_choice.is_none()
        })
    });
}
