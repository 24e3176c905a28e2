use super::*;
use crate::rng::{Purpose, Rng};

/// A 32x32 field: `truth` plus independent noise of sd `noise` in each half.
fn halves(truth: impl Fn(usize, usize) -> f64, noise: f64, seed: u64) -> [Vec<f64>; 3] {
    let mut r = Rng::new(seed, 0, Purpose::PathTracer, 0);
    let mut gauss = || {
        let (a, b) = (1.0 - r.uniform() as f64, r.uniform() as f64);
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    };
    let mut t = Vec::new();
    let (mut o, mut e) = (Vec::new(), Vec::new());
    for y in 0..32 {
        for x in 0..32 {
            let v = truth(x, y);
            t.push(v);
            o.push(v + noise * gauss());
            e.push(v + noise * gauss());
        }
    }
    [t, o, e]
}

#[test]
fn smoothing_follows_what_the_data_support() {
    // Pure noise around a constant: the region's mean (uniform allocation) or a box as
    // wide as the field (half-width 16 on 32 pixels: the mean but at the edges).
    let [_, o, e] = halves(|_, _| 1.0, 0.5, 1);
    let r = choose_smoothing(&o, &e, 32, 32);
    assert!(matches!(r, None | Some(16)), "{r:?}");
    // A sharp pattern measured precisely: no smoothing.
    let [_, o, e] = halves(
        |x, y| if (x / 2 + y / 2) % 2 == 0 { 1.0 } else { 3.0 },
        0.01,
        2,
    );
    assert_eq!(choose_smoothing(&o, &e, 32, 32), Some(0));
    // A smooth gradient under noise: some smoothing, not the mean, and it brings the
    // field closer to the truth than either raw half.
    let [t, o, e] = halves(|x, _| 1.0 + x as f64 / 8.0, 0.5, 3);
    let r = choose_smoothing(&o, &e, 32, 32);
    assert!(matches!(r, Some(k) if k > 0), "{r:?}");
    let avg: Vec<f64> = o.iter().zip(&e).map(|(a, b)| 0.5 * (a + b)).collect();
    let s = smooth(&avg, 32, 32, r);
    let err = |v: &[f64]| v.iter().zip(&t).map(|(a, b)| (a - b).powi(2)).sum::<f64>();
    assert!(err(&s) < err(&avg) / 2.0, "{} vs {}", err(&s), err(&avg));
}

#[test]
fn smoothing_keeps_missing_pixels_missing() {
    let mut v = vec![1.0; 16];
    v[5] = f64::NAN;
    let s = smooth(&v, 4, 4, Some(1));
    assert!(s[5].is_nan());
    assert!(s
        .iter()
        .enumerate()
        .all(|(i, x)| i == 5 || (x - 1.0).abs() < 1e-12));
}
