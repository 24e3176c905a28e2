//! The bias estimated without a reference (the nested radii, analysis/bias.rs) against the
//! bias measured with one, on scenes whose truth is known.

mod common;
use bdpm::analysis::bias::{error_estimate, ErrorEstimate};
use bdpm::analysis::reference::{reference_error, Reference, ReferenceError};
use bdpm::render::{Integrator, Renderer};
use common::*;
use std::sync::Arc;

/// The analytic plane as a clean reference (its radiance in closed form, noise-free), cut
/// off at world x = `edge` (`plane_scene_to`; infinite: the whole plane).
fn analytic_reference(h: f64, res: u32, edge: f64) -> Reference {
    let y: Vec<f64> = (0..res * res)
        .map(|p| analytic_pixel_to(h, res, p % res, p / res, 16, edge))
        .collect();
    Reference {
        width: res,
        height: res,
        rgb: y.iter().map(|&v| [v as f32; 3]).collect(),
        y,
        var: None,
        iters: None,
        var_unknown: None,
        origin: Vec::new(),
    }
}

/// `iters` iterations of `scene` at `radius` (NF 100000, NB 4): the error over `roi`
/// estimated without a reference, and measured against `truth`.
fn estimated_and_measured(
    scene: &Arc<bdpm::scene::Scene>,
    radius: f32,
    iters: u32,
    roi: [u32; 4],
    truth: &Reference,
) -> (ErrorEstimate, ReferenceError) {
    let mut r = Renderer::new(
        scene.clone(),
        settings(100_000, 4, radius, Integrator::Bdpm),
    )
    .unwrap();
    for _ in 0..iters {
        r.iterate();
    }
    let (w, h) = (r.width, r.height);
    let e = error_estimate(&r.accum, w, h, r.roi_pixels(roi)).unwrap();
    let m = reference_error(&r.accum, r.roi_pixels(roi), truth, false).unwrap();
    (e, m)
}

#[test]
fn the_plane_under_a_point_light_has_a_bias_of_order_r_squared() {
    // A smooth irradiance: the kernel's bias is (r^2 / 8) times its Laplacian, p = 2 as r
    // goes to 0 (the next term, of order r^4, lowers the exponent seen at larger radii).
    // With radii of a quarter and 0.4 of the light's height the bias stands far above the
    // noise, and the estimate made without the reference must agree with the error
    // measured against the closed form: the bias (the root of bias^2) within [0.6, 1.6] of
    // the measured one, and at the smaller radius p within 2 se of 2.
    let (h, res) = (1.0, 24);
    let scene = plane_scene(h as f32, res);
    let truth = analytic_reference(h, res, f64::INFINITY);
    for radius in [0.25f32, 0.4] {
        let (e, m) = estimated_and_measured(&scene, radius, 160, [4, 4, 20, 20], &truth);
        let (b, mb) = (e.bias2.value.unwrap(), m.bias2.value.unwrap());
        let ratio = (b / mb).sqrt();
        let say = format!(
            "radius {radius}: {}; measured bias^2 {mb:.3e} ± {:.1e}; ratio {ratio:.2}",
            e.line(),
            m.bias2.se.unwrap()
        );
        eprintln!("{say}");
        assert!(e.resolved && e.reliable, "{say}");
        let (p, ps) = (e.p.value.unwrap(), e.p.se.unwrap());
        if radius == 0.25 {
            // Where the r^2 term is all of the bias, the two agree within their sampling
            // errors (3 se of the difference): a wrong factor (2 where 4 is due, say) would
            // be 0.7x.
            assert!((p - 2.0).abs() <= 2.0 * ps, "{say}");
            let se = (e.bias2.se.unwrap().powi(2) + m.bias2.se.unwrap().powi(2)).sqrt();
            assert!((b - mb).abs() <= 3.0 * se, "{say}");
        }
        assert!((0.6..=1.6).contains(&ratio), "{say}");
    }
}

/// The radius decision on the plane, where the bias is large, smooth (p = 2) and reliably
/// estimated: each radius's own pilot, plan and bias (as `suggest --budget` makes them).
/// With a budget so long that the variance is negligible the decision goes to the smaller
/// radius, whose bias^2 is a quarter; with one so short that the bias is negligible it never
/// goes smaller (the variance grows as the radius shrinks). The exponents measured across
/// the radii are the law's: bias^2 as r^4 within its noise, the interaction term falling
/// with r. (The radii of the first test, where the bias stands far above the noise.)
#[test]
fn the_radius_decision_follows_the_bias_and_the_noise() {
    use bdpm::analysis::plan::PlanOptions;
    use bdpm::analysis::radius::{decide, RadiusPoint};
    let (h, res) = (1.0f32, 24);
    let scene = plane_scene(h, res);
    let roi = [4, 4, 20, 20];
    let opts = PlanOptions {
        roi,
        absolute: false,
        target_rms: 0.01,
        per_pixel: false,
    };
    let base = settings(100_000, 4, 0.3, Integrator::Bdpm);
    let points: Vec<RadiusPoint> = [1.0f64, 0.71, 1.41]
        .iter()
        .map(|&f| {
            let mut s = base.clone();
            s.radius = (0.3 * f) as f32;
            let (r, m, plan) = bdpm::analysis::pilot::pilot_plan(&scene, &s, 160, &opts).unwrap();
            RadiusPoint::of(&r, &plan, &m, f, (100_000, 4), None, None)
        })
        .collect();
    let long = decide(points.clone(), 1e9, None);
    let say = format!("{long:#?}");
    assert!(long.recommended && long.factor == 0.71, "{say}");
    let b = |f: f64| {
        let p = long.points.iter().find(|p| p.factor == f).unwrap();
        (p.bias2.value.unwrap(), p.bias2.se.unwrap(), p.bias_reliable)
    };
    for f in [0.71, 1.0, 1.41] {
        assert!(b(f).2, "bias at x{f} unreliable: {say}");
    }
    // bias^2 as r^4: x4 per step of sqrt 2 (x3.9 and x4.0 from the factors' rounding),
    // within 3 se of the ratio (the r^4 term's share lowers it at the larger radii: 20% more).
    for (lo, hi) in [(0.71f64, 1.0f64), (1.0, 1.41)] {
        let (x, sx, _) = b(lo);
        let (y, sy, _) = b(hi);
        let ratio = y / x;
        let se = ratio * ((sx / x).powi(2) + (sy / y).powi(2)).sqrt();
        eprintln!("bias^2 x{lo} -> x{hi}: {ratio:.2} ± {se:.2}");
        assert!(
            (ratio - (hi / lo).powi(4)).abs() <= 3.0 * se + 0.2 * (hi / lo).powi(4),
            "x{lo} -> x{hi}: {ratio:.2} ± {se:.2}: {say}"
        );
    }
    let e = long.exponents;
    assert!(e.interaction.unwrap() < -0.5, "{say}");
    eprintln!("{}\n{:?}", long.decided_by, e);
    let short = decide(points, 1e-3, None);
    eprintln!("{}", short.decided_by);
    assert!(short.factor >= 1.0, "{short:#?}");
}

/// A step in the photons' density: the plane ends at an edge inside the view, so a pixel whose
/// kernel disc reaches past the edge finds fewer photons. Where the disc is smaller than the
/// pixel and the edge runs through the pixel's middle, the pixel's bias is the disc's missing
/// part averaged over the pixel: of order r exactly (p = 1; noise-model §8), at every nested
/// radius. The estimate made without a reference must find p = 1 within 2 se and the bias
/// within [0.6, 1.6] of the bias measured against the closed form. (1280 iterations: at 640
/// the exponent's se is 0.25 and the estimate only a lower bound. At 0.62 of a pixel, past
/// the pixel's half, p falls to 0.79 ± 0.05: the disc then reaches beyond the pixel, and over
/// many pixels the bias^2 of an edge grows as r, p = 0.5.)
#[test]
fn a_step_edge_has_a_bias_of_order_r() {
    let (h, res) = (1.0f64, 24u32);
    // The edge through the middle of pixel column 8: sx = (2 * 8.5 / res - 1) tan 30.
    let t = 30f64.to_radians().tan();
    let edge = -2.0 * (2.0 * 8.5 / res as f64 - 1.0) * t;
    let scene = plane_scene_to(h as f32, res, edge as f32);
    let truth = analytic_reference(h, res, edge);
    // A pixel is 2 tan 30 * 2 / res = 0.096 wide: radii of 0.31 and 0.47 of it; the region
    // is the edge's column, rows away from the image's border.
    for radius in [0.03f32, 0.045] {
        let (e, m) = estimated_and_measured(&scene, radius, 1280, [8, 4, 9, 20], &truth);
        let (b, mb) = (e.bias2.value.unwrap(), m.bias2.value.unwrap());
        let ratio = (b / mb).sqrt();
        let (p, ps) = (e.p.value.unwrap(), e.p.se.unwrap());
        let say = format!(
            "radius {radius}: {}; measured bias^2 {mb:.3e} ± {:.1e}, variance {:.1e}; ratio {ratio:.2}",
            e.line(),
            m.bias2.se.unwrap(),
            m.variance.value.unwrap()
        );
        eprintln!("{say}");
        assert!(e.resolved && e.reliable, "{say}");
        assert!((p - 1.0).abs() <= 2.0 * ps, "{say}");
        // The two agree within 3 se of their difference (the estimate's se is 2-7x the
        // measurement's here), and within the issue's [0.6, 1.6].
        let se = (e.bias2.se.unwrap().powi(2) + m.bias2.se.unwrap().powi(2)).sqrt();
        assert!((b - mb).abs() <= 3.0 * se, "{say}");
        assert!((0.6..=1.6).contains(&ratio), "{say}");
    }
}
