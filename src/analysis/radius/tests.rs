use super::*;

/// A point with the given seconds per iteration, variance parts and bias^2 (its se and
/// reliability), every term tame (+-10%) unless `heavy` names one.
fn pt(
    factor: f64,
    seconds: f64,
    parts: [f64; 3],
    bias: (f64, f64, bool),
    heavy: Option<usize>,
) -> RadiusPoint {
    let (b, se, reliable) = bias;
    let range = if reliable {
        [(b - 2.0 * se).max(0.0), b + 2.0 * se]
    } else {
        [(b - 2.0 * se).max(0.0), f64::INFINITY]
    };
    RadiusPoint {
        factor,
        radius: 0.01 * factor,
        nf: 1000,
        nb: 4,
        seconds_per_iteration: seconds,
        seconds_at_common_counts: seconds,
        t_camera: 0.0,
        t_merge: 0.0,
        moments: parts,
        parts,
        bias2: ValueSe {
            value: Some(b),
            se: Some(se),
        },
        p: ValueSe {
            value: Some(2.0),
            se: Some(0.1),
        },
        bias_reliable: reliable,
        bias_resolved: b > 2.0 * se,
        bias_from: "nested",
        bias2_range: range,
        variance_at_budget: f64::NAN,
        error_at_budget: f64::NAN,
        boxes: std::array::from_fn(|k| {
            if heavy == Some(k) {
                (0.8, f64::INFINITY, true)
            } else {
                (0.9, 1.1, false)
            }
        }),
        timing_error: 0.1,
        weights: Vec::new(),
    }
}

/// The predicted error is T V / B + bias^2, and with no bias at any radius a larger radius
/// that halves an interaction-dominated variance at the same cost is chosen; the guarantee
/// is the corner the boxes allow (variance low where the change starts, high where it ends,
/// and the timing 10% slow).
#[test]
fn a_larger_radius_that_removes_noise_is_chosen() {
    let pts = vec![
        pt(1.0, 1.0, [1.0, 0.1, 0.1], (0.0, 1e-4, true), None),
        pt(2.0, 1.0, [0.5, 0.1, 0.1], (1e-3, 1e-4, true), None),
    ];
    let d = decide(pts, 10.0, None);
    assert_eq!(d.base, 0);
    assert!((d.points[0].error_at_budget - 0.12).abs() < 1e-12);
    assert!((d.points[1].error_at_budget - 0.071).abs() < 1e-12);
    assert!(d.recommended && d.chosen == 1, "{d:?}");
    assert!((d.predicted_gain - 0.12 / 0.071).abs() < 1e-9);
    // The worst corner: every term at 0.9 before and 1.1 after... but one scale per term,
    // common to both radii: the ratio's minimum over s in [0.9, 1.1]^3 and both biases.
    let worst = (0..8)
        .map(|c: u32| {
            let s: Vec<f64> = (0..3)
                .map(|k| if c >> k & 1 == 1 { 1.1 } else { 0.9 })
                .collect();
            let before = (s[0] * 1.0 + s[1] * 0.1 + s[2] * 0.1) / 10.0;
            let after = 1.1 * (s[0] * 0.5 + s[1] * 0.1 + s[2] * 0.1) / 10.0 + 1.2e-3;
            before / after
        })
        .fold(f64::INFINITY, f64::min);
    assert!((d.guaranteed_gain - worst).abs() < 1e-9, "{d:?} vs {worst}");
    assert!(d.decided_by.contains("x2.00"), "{}", d.decided_by);
}

/// The same change with the larger radius's bias^2 known only as a lower bound: it may be
/// any size, so the rule keeps the radius and says why.
#[test]
fn a_lower_bound_blocks_a_larger_radius() {
    let pts = vec![
        pt(1.0, 1.0, [1.0, 0.1, 0.1], (0.0, 1e-4, true), None),
        pt(2.0, 1.0, [0.5, 0.1, 0.1], (1e-3, 1e-4, false), None),
    ];
    let d = decide(pts, 10.0, None);
    assert!(!d.recommended && d.chosen == 0, "{d:?}");
    assert_eq!(d.best_predicted, 1);
    assert!(d.decided_by.contains("lower bound"), "{}", d.decided_by);
}

/// With a long budget the bias dominates: a smaller radius with less bias is chosen, even
/// where its own bias^2 is only a lower bound (the scene radius's, scaled by r^(2 P_MIN),
/// bounds it from above); with a short budget the same radii keep the scene's.
#[test]
fn a_long_budget_goes_to_a_smaller_radius() {
    let make = |reliable_small: bool| {
        vec![
            pt(
                0.5,
                1.0,
                [2.0, 0.1, 0.1],
                (0.25e-2, 1e-4, reliable_small),
                None,
            ),
            pt(1.0, 1.0, [1.0, 0.1, 0.1], (1e-2, 1e-4, true), None),
        ]
    };
    for reliable_small in [true, false] {
        let d = decide(make(reliable_small), 10_000.0, None);
        assert!(d.recommended && d.factor == 0.5, "{reliable_small}: {d:?}");
        if !reliable_small {
            let top = (1e-2 + 2e-4) * 0.5f64.powf(2.0 * P_MIN);
            assert!((d.points[0].bias2_range[1] - top).abs() < 1e-15);
        }
        let d = decide(make(reliable_small), 1.0, None);
        assert!(!d.recommended && d.chosen == 1, "{d:?}");
    }
}

/// A heavy-tailed camera term that dominates, and a larger radius that costs more time per
/// iteration without lowering that term: the term may be far larger than estimated, and
/// then the change loses (its ceiling is the time ratio), so the rule keeps the radius
/// though the estimate predicts a gain.
#[test]
fn a_heavy_term_the_radius_does_not_help_blocks_it() {
    let pts = vec![
        pt(1.0, 1.0, [1.0, 0.5, 0.0], (0.0, 1e-4, true), Some(1)),
        pt(2.0, 1.3, [0.3, 0.5, 0.0], (0.0, 1e-4, true), Some(1)),
    ];
    let d = decide(pts, 10.0, None);
    assert!(d.points[1].error_at_budget < d.points[0].error_at_budget);
    assert!(!d.recommended, "{d:?}");
    assert!(
        d.decided_by.contains("camera term is heavy-tailed"),
        "{}",
        d.decided_by
    );
}

/// Near the optimum (a gain under MIN_GAIN) nothing changes; the exponents of quantities
/// that go as known powers of the radius are recovered.
#[test]
fn near_the_optimum_it_keeps_and_the_exponents_are_fitted() {
    let pts: Vec<RadiusPoint> = [0.5f64, 0.71, 1.0, 1.41, 2.0]
        .iter()
        .map(|&f| {
            let mut p = pt(
                f,
                1.0 + 0.01 * f,
                [0.5, 0.2, 0.1],
                (1e-6 * f.powi(4), 1e-9, true),
                None,
            );
            p.moments = [1.0 / f, 0.2, 0.1 * f.powf(0.5)];
            p.seconds_at_common_counts = f.powf(1.5);
            p
        })
        .collect();
    let d = decide(pts, 10.0, None);
    assert!(!d.recommended, "{d:?}");
    assert!((d.guaranteed_gain - 1.0).abs() < 1e-12);
    let e = d.exponents;
    assert!((e.interaction.unwrap() + 1.0).abs() < 1e-9);
    assert!(e.camera.unwrap().abs() < 1e-9);
    assert!((e.light.unwrap() - 0.5).abs() < 1e-9);
    assert!((e.seconds.unwrap() - 1.5).abs() < 1e-9);
    assert!((e.bias2.unwrap() - 4.0).abs() < 1e-9);
}

/// A smaller radius whose own bias^2 is not measured, from a scene radius whose bias^2 is
/// known only from below: the coupled bound (the smaller radius's bias^2 at most
/// f^(2 P_MIN) times the scene radius's, whatever that is) still decides, where the two
/// biases taken apart could not.
#[test]
fn a_bias_known_from_below_decides_a_smaller_radius() {
    let pts = vec![
        pt(0.5, 1.0, [0.2, 0.0, 0.0], (0.0, 1e-3, false), None),
        pt(1.0, 1.0, [0.1, 0.0, 0.0], (1e-2, 1e-4, false), None),
    ];
    let d = decide(pts, 100.0, None);
    let k = 0.5f64.powf(2.0 * P_MIN);
    // The worst corner: the variance high (1.1, the new radius's time 10% slow) and the
    // scene radius's bias^2 at its lower end 9.8e-3.
    let worst = (1.1e-3 + 9.8e-3) / (1.1 * 1.1 * 2e-3 + k * 9.8e-3);
    assert!(d.recommended && d.factor == 0.5, "{d:?}");
    assert!(
        (d.guaranteed_gain - worst).abs() < 1e-9,
        "{} vs {worst}",
        d.guaranteed_gain
    );
    // Without that lower bound (bias^2 not resolved from 0) it keeps.
    let pts = vec![
        pt(0.5, 1.0, [0.2, 0.0, 0.0], (0.0, 1e-3, false), None),
        pt(1.0, 1.0, [0.1, 0.0, 0.0], (1e-4, 1e-4, false), None),
    ];
    assert!(!decide(pts, 100.0, None).recommended);
}

/// Where a heavy-tailed term blocks a radius, the words give the factor on that term's
/// estimate at which the predicted gain falls to 1: (E0 - c0 - E' + c') / (c' - c0) for its
/// parts c0, c' after the budget.
#[test]
fn the_words_give_the_breaking_factor() {
    let pts = vec![
        pt(0.5, 1.0, [0.1, 0.5, 0.0], (0.1, 1e-3, true), Some(1)),
        pt(1.0, 1.0, [0.05, 0.4, 0.0], (0.4, 1e-3, true), Some(1)),
    ];
    let d = decide(pts, 10.0, None);
    assert!(!d.recommended, "{d:?}");
    // E0 = 0.045 + 0.4 = 0.445 (camera part 0.04), E' = 0.06 + 0.1 = 0.16 (camera 0.05):
    // s = (0.405 - 0.11) / 0.01 = 29.5.
    assert!(
        d.decided_by.contains("29.5x its estimate"),
        "{}",
        d.decided_by
    );
}
