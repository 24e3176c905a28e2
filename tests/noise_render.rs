//! The noise law on real renders of the paper's box (small image, fixed seed), with the light
//! lowered as `tests/data/paper_low_light.toml` explains.

mod common;
use bdpm::noise::{count, sum, Est, RegionStats};
use bdpm::render::{Integrator, Renderer};
use common::*;

const RES: u32 = 40;
/// The back wall and blocks, as the paper's red rectangle.
const ROI: [u32; 4] = [10, 12, 30, 34];

fn run(nf: u64, nb: u32, iters: usize) -> (Renderer, RegionStats) {
    let mut scene = bdpm::scene::load_scene(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/paper_low_light.toml"
    )))
    .unwrap();
    scene.camera = scene.camera.with_resolution(RES, RES);
    let scene = std::sync::Arc::new(scene);
    let radius = 0.008333 * scene.size();
    let mut r = Renderer::new(scene, settings(nf, nb, radius, Integrator::Bdpm)).unwrap();
    for _ in 0..iters {
        r.iterate();
    }
    let stats = r.region(ROI);
    (r, stats)
}

fn v(e: &Est) -> (f64, f64) {
    (e.value.expect("estimable"), e.se.expect("standard error"))
}

#[test]
fn predicted_and_measured_sigma_agree_over_a_region() {
    let (_, s) = run(20_000, 4, 120);
    let (p, sp) = v(&s.sigma_predicted);
    let (m, sm) = v(&s.sigma_measured);
    assert!(
        (p - m).abs() < 4.0 * (sp * sp + sm * sm).sqrt(),
        "predicted {p} ± {sp} vs measured {m} ± {sm}"
    );
}

#[test]
fn tripling_nb_cuts_interaction_and_camera_terms_by_sqrt3_but_not_the_light_term() {
    // The paper's Fig. 3 relation, measured by rendering at both counts.
    let (_, a) = run(20_000, 2, 100);
    let (_, b) = run(20_000, 6, 100);
    let ratio = |x: &Est, y: &Est| {
        let ((x, sx), (y, sy)) = (v(x), v(y));
        (
            x / y,
            (x / y) * ((sx / x).powi(2) + (sy / y).powi(2)).sqrt(),
        )
    };
    let (ri, si) = ratio(&a.term_interaction, &b.term_interaction);
    let (rc, sc) = ratio(&a.term_camera, &b.term_camera);
    let (rl, sl) = ratio(&a.term_light, &b.term_light);
    let s3 = 3f64.sqrt();
    assert!(
        (ri - s3).abs() < 4.0 * si,
        "interaction fell by {ri} ± {si}, expected sqrt 3"
    );
    assert!(
        (rc - s3).abs() < 4.0 * sc,
        "camera fell by {rc} ± {sc}, expected sqrt 3"
    );
    // Light term: only its factor (1 - 1/NB) changes: sqrt((1 - 1/2) / (1 - 1/6)).
    let want = ((1.0 - 0.5) / (1.0 - 1.0 / 6.0f64)).sqrt();
    assert!(
        (rl - want).abs() < 4.0 * sl,
        "light term ratio {rl} ± {sl}, expected {want}"
    );
}

#[test]
fn moments_measured_at_one_count_predict_the_noise_at_another() {
    let (a, _) = run(10_000, 2, 120);
    // What-if: predict the region's relative rms at (NF, NB) = (40000, 6) from the moments
    // of the (10000, 2) render, then measure it there.
    let predicted = a.region_at(ROI, 40_000, |_| 6);
    let (_, b) = run(40_000, 6, 120);
    let (p, sp) = v(&predicted.sigma_predicted);
    let (m, sm) = v(&b.sigma_measured);
    assert!(
        (p - m).abs() < 4.0 * (sp * sp + sm * sm).sqrt(),
        "what-if {p} ± {sp} vs measured {m} ± {sm}"
    );
}

#[test]
fn changing_counts_keeps_components_and_restarts_the_measured_variance() {
    let (mut r, _) = run(10_000, 2, 10);
    let before = r.accum[(20 * RES + 20) as usize];
    let mut s = r.settings.clone();
    s.nb = 4;
    r.update(s.clone()).unwrap();
    let after = r.accum[(20 * RES + 20) as usize];
    let (tb, ta) = (before.totals(), after.totals());
    assert_eq!(ta.x[sum::CM], tb.x[sum::CM], "components kept");
    assert_eq!(ta.n[count::EST], tb.n[count::EST], "components kept");
    assert_eq!(ta.n[count::MEAS], 0.0, "measured variance restarted");
    assert_eq!(after.tails, before.tails, "tails kept");
    r.iterate();
    assert_eq!(
        r.accum[(20 * RES + 20) as usize].totals().n[count::EST],
        tb.n[count::EST] + 1.0,
        "components keep accumulating"
    );
    s.radius *= 0.5;
    r.update(s).unwrap();
    assert_eq!(
        r.accum[(20 * RES + 20) as usize].totals().n[count::EST],
        0.0,
        "a radius change resets everything"
    );
}

#[test]
fn the_components_do_not_change_the_image() {
    let scene = paper_scene(24, 24);
    let radius = 0.008333 * scene.size();
    let mut s = settings(20_000, 8, radius, Integrator::Bdpm);
    let mut with = Renderer::new(scene.clone(), s.clone()).unwrap();
    s.stats = false;
    let mut without = Renderer::new(scene, s).unwrap();
    for _ in 0..2 {
        with.iterate();
        without.iterate();
    }
    // The image bit for bit (its luminance S agrees only to f32 rounding: with the components
    // it is summed from each merge's luminance).
    for (a, b) in with.accum.iter().zip(without.accum.iter()) {
        assert_eq!(a.mean_rgb(), b.mean_rgb());
    }
    let est = |a: bdpm::noise::Pixel| a.totals().n[count::EST];
    assert!(with.accum.iter().any(|a| est(a) > 0.0) && without.accum.iter().all(|a| est(a) == 0.0));
}

/// A restart of the thinned schedule (the viewer's, on a region change or a newly flagged
/// term) gathers the components on every following iteration again, where the thinned
/// schedule would gather none (iterations 40..48); the image is the same either way.
#[test]
fn a_restarted_schedule_gathers_every_iteration_again() {
    let scene = plane_scene(1.0, 8);
    let mut s = settings(2000, 2, 0.05, Integrator::Bdpm);
    s.schedule = bdpm::render::Schedule::Thinned;
    let mut a = Renderer::new(scene.clone(), s.clone()).unwrap();
    let mut b = Renderer::new(scene, s).unwrap();
    for _ in 0..40 {
        a.iterate();
        b.iterate();
    }
    let p = 4 * 8 + 4;
    let gathered = |r: &Renderer| r.accum[p].totals().n[count::EST];
    let (a0, b0) = (gathered(&a), gathered(&b));
    assert_eq!(a0, 32.0, "the first 32 iterations gather");
    a.restart_schedule();
    for _ in 0..8 {
        a.iterate();
        b.iterate();
    }
    assert_eq!(gathered(&a) - a0, 8.0, "restarted: every iteration");
    assert_eq!(gathered(&b) - b0, 0.0, "thinned: none in 40..48");
    assert_eq!(a.mean_image(), b.mean_image());
}
