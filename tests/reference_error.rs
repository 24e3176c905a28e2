//! Error against a reference, on the plane under a point light whose radiance is known in
//! closed form (tests/analytic.rs): the variance part is calibrated (with no radius bias the
//! bias^2 left is zero within its error), and at a large radius the bias dominates and
//! shrinks as the radius does, at the rate its leading term gives. Against another render of
//! the same method, independent or an earlier state of the same run, bias^2 is zero within
//! its error and the printed parts add up.

mod common;
use bdpm::analysis::reference::{reference_error, Reference, ReferenceError};
use bdpm::render::{Integrator, Renderer};
use common::*;
use std::sync::Arc;

const RES: u32 = 24;

/// The exact pixel values (each pixel's area integrated on a 16x16 grid).
fn analytic_image(h: f64) -> Vec<f64> {
    (0..RES)
        .flat_map(|py| (0..RES).map(move |px| analytic_pixel(h, RES, px, py, 16)))
        .collect()
}

/// The plane's exact image as a noise-free reference.
fn analytic_reference() -> Reference {
    Reference {
        width: RES,
        height: RES,
        y: analytic_image(1.0),
        var: None,
        iters: None,
        var_unknown: None,
        origin: Vec::new(),
        rgb: Vec::new(),
    }
}

fn error_at(radius: f32, iters: usize, seed: u64) -> ReferenceError {
    let scene = plane_scene(1.0, RES);
    let mut s = settings(50_000, 2, radius, Integrator::Bdpm);
    s.seed = seed;
    let mut r = Renderer::new(scene, s).unwrap();
    for _ in 0..iters {
        r.iterate();
    }
    let reference = analytic_reference();
    reference_error(&r.accum, r.roi_pixels([0, 0, RES, RES]), &reference, false).unwrap()
}

/// assets/cornell_color.toml at n x n.
fn cornell_color(n: u32) -> Arc<bdpm::scene::Scene> {
    Arc::new(
        bdpm::scene::open_scene(
            concat!(env!("CARGO_MANIFEST_DIR"), "/assets/cornell_color.toml"),
            Some(n),
            Some(n),
        )
        .unwrap(),
    )
}

fn v(x: &bdpm::analysis::reference::ValueSe) -> (f64, f64) {
    (x.value.unwrap(), x.se.unwrap())
}

#[test]
fn without_radius_bias_the_error_is_the_variance() {
    // r = 0.01: the relative radius bias is below 1.5 r^2 = 1.5e-4 (tests/analytic.rs), so
    // bias^2 below 2.3e-8: nothing against the noise of 32 iterations.
    let e = error_at(0.01, 32, 3);
    let (mse, _) = v(&e.rel_mse);
    let (var, _) = v(&e.variance);
    let (b2, se) = v(&e.bias2);
    assert!(
        b2.abs() < 3.0 * se + 2.3e-8,
        "bias^2 {b2} ± {se} (mse {mse}, variance {var})"
    );
    assert!(var > 0.0 && mse > 0.0);
}

#[test]
fn at_a_large_radius_the_bias_dominates_and_falls_as_r_to_the_fourth() {
    // r = 0.4 and 0.2 over h = 1; the smaller bias needs more iterations to stand out.
    let big = error_at(0.4, 64, 5);
    let half = error_at(0.2, 192, 6);
    let (b1, s1) = v(&big.bias2);
    let (b2, s2) = v(&half.bias2);
    let (var1, _) = v(&big.variance);
    assert!(
        b1 > 3.0 * s1 && b1 > var1,
        "r = 0.3: bias^2 {b1} ± {s1}, variance {var1}"
    );
    assert!(b2 > 3.0 * s2, "r = 0.15: bias^2 {b2} ± {s2}");
    // The disk average's leading error is (r^2 / 8) lap L, so bias^2 scales as r^4: 16 for
    // twice the radius. The next term, (r^4 / 192) lap^2 L, is not small at r = 0.4 over
    // h = 1 (it changes bias^2 by tens of percent), so the check is the rate's order: 16
    // within a factor 1.6, beyond 3 standard errors of the ratio.
    let ratio = b1 / b2;
    let se = ratio * ((s1 / b1).powi(2) + (s2 / b2).powi(2)).sqrt();
    assert!(
        ratio > 16.0 / 1.6 - 3.0 * se && ratio < 16.0 * 1.6 + 3.0 * se,
        "bias^2 ratio {ratio} ± {se} for a radius ratio of 2"
    );
}

/// The split against another bdpm render of the same method and radius, where there is no
/// bias to find: over 10 seeds, against an independent reference (8 iterations of another
/// seed) and a nested one (the first 8 iterations of the same run, as the viewer's pin),
/// bias^2 lies within 2 standard errors of zero in at least 17 of the 20 (a 2-se interval
/// that covers 95% leaves 17 or more with probability 0.98), and the parts add up.
#[test]
fn against_the_same_method_bias_is_zero_within_its_error() {
    const N: u32 = 48;
    let scene = cornell_color(N);
    let roi = [0, 0, N, N];
    let run = |seed: u64| {
        let mut s = settings(20_000, 4, 0.004, Integrator::Bdpm);
        s.seed = seed;
        Renderer::new(scene.clone(), s).unwrap()
    };
    let (mut within, mut lines) = (0, Vec::new());
    for seed in 0..10 {
        let mut a = run(1000 + seed);
        for _ in 0..8 {
            a.iterate();
        }
        let independent = Reference::from_run(&a.accum, N, N);
        let mut b = run(seed);
        for _ in 0..8 {
            b.iterate();
        }
        let nested = Reference::from_run(&b.accum, N, N);
        for _ in 8..32 {
            b.iterate();
        }
        for (rf, is_nested) in [(&independent, false), (&nested, true)] {
            let e = reference_error(&b.accum, b.roi_pixels(roi), rf, is_nested).unwrap();
            let (m, _) = v(&e.rel_mse);
            let (var, _) = v(&e.variance);
            let (b2, se) = v(&e.bias2);
            let rv = e.reference_variance.unwrap();
            assert!(
                (m - (var + rv + b2)).abs() <= 1e-12 * m,
                "the parts add up: {m} = {var} + {rv} + {b2}"
            );
            if b2.abs() <= 2.0 * se {
                within += 1;
            }
            lines.push(format!(
                "seed {seed} nested {is_nested}: mse {m:.3e} variance {var:.3e} reference {rv:.3e} bias^2 {b2:.2e} ± {se:.1e} ({:+.1} se)",
                b2 / se
            ));
        }
    }
    eprintln!("{}", lines.join("\n"));
    assert!(
        within >= 17,
        "{within} of 20 within 2 se:\n{}",
        lines.join("\n")
    );
}

/// The analysis every caller shares: `Report::of` gives the region table and the error the
/// functions it stands on give, and a reference it cannot compare with leaves the rest.
#[test]
fn one_report_holds_the_table_and_the_error() {
    use bdpm::analysis::report::{Report, ReportOptions};
    let scene = plane_scene(1.0, RES);
    let mut r = Renderer::new(scene, settings(20_000, 2, 0.05, Integrator::Bdpm)).unwrap();
    for _ in 0..4 {
        r.iterate();
    }
    let roi = [0, 0, RES, RES];
    let rf = analytic_reference();
    let report = |rf: &Reference| {
        Report::of(
            &r,
            &ReportOptions {
                roi,
                stats: true,
                plan: None,
                reference: Some((rf, false)),
            },
        )
    };
    let rep = report(&rf);
    assert_eq!(rep.stats, r.region(roi));
    assert_eq!(
        rep.reference,
        Some(reference_error(&r.accum, r.roi_pixels(roi), &rf, false).unwrap())
    );
    let zero = Reference {
        y: vec![0.0; (RES * RES) as usize],
        ..rf
    };
    let rep = report(&zero);
    assert_eq!(rep.reference, None);
    assert!(rep.reference_problem.unwrap().contains("zero"));
    assert_eq!(rep.stats, r.region(roi));
}

/// The error of an image that is not a run's plain mean (the pilot kept, converge's suggested
/// curves) is the split's rel MSE: for the plain mean image of a run the two agree, against an
/// independent noisy reference and against a clean one.
#[test]
fn the_error_of_an_image_is_the_splits_rel_mse() {
    use bdpm::analysis::reference::image_rel_mse;
    const N: u32 = 32;
    let scene = cornell_color(N);
    let run = |seed: u64, iters: usize| {
        let mut s = settings(10_000, 4, 0.004, Integrator::Bdpm);
        s.seed = seed;
        let mut r = Renderer::new(scene.clone(), s).unwrap();
        for _ in 0..iters {
            r.iterate();
        }
        r
    };
    let a = run(7, 16);
    let noisy = Reference::from_run(&a.accum, N, N);
    let mut clean = Reference::from_run(&a.accum, N, N);
    clean.var = None;
    clean.iters = None;
    let b = run(8, 6);
    let idx: Vec<usize> = (0..(N * N) as usize).collect();
    let y: Vec<f64> = b.accum.iter().map(|a| a.totals().l()).collect();
    for rf in [&noisy, &clean] {
        let e = reference_error(&b.accum, idx.iter().copied(), rf, false).unwrap();
        let m = e.rel_mse.value.unwrap();
        let i = image_rel_mse(&y, &idx, rf).unwrap();
        assert!((i - m).abs() <= 1e-12 * m, "image {i} split {m}");
    }
    // A reference of zeros over the region has no relative error.
    let mut dark = Reference::from_run(&a.accum, N, N);
    dark.y = vec![0.0; dark.y.len()];
    assert!(image_rel_mse(&y, &idx, &dark).is_none());
}
