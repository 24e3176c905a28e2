use super::*;

/// Standard normal draws from a 64-bit LCG started at `seed` (Box-Muller).
fn normals(mut seed: u64) -> impl FnMut() -> f64 {
    let mut u = move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    move || (-2.0 * u().ln()).sqrt() * (std::f64::consts::TAU * u()).cos()
}

/// A 20 x 20 region of constant image 1 whose pixels' nested differences have the means of
/// a bias c r^p (r = 1) and noise `sigma` per iteration, over `iters` iterations.
fn synthetic(c: f64, p: f64, sigma: f64, iters: u64, seed: u64) -> Accum {
    let mut z = normals(seed);
    let (h, f) = ((-p / 2.0).exp2(), 1.0 - (-p / 2.0).exp2());
    let (m1, m2) = (c * f, c * h * f);
    let mut a = Accum::new(400);
    for px in 0..400 {
        for it in 0..iters {
            let d = [m1 + sigma * z(), m2 + sigma * z()];
            a.add_image(px, it, [1.0; 3], 1.0, d);
        }
    }
    a
}

fn estimate(a: &Accum) -> ErrorEstimate {
    error_estimate(a, 20, 20, 0..400).expect("estimable")
}

/// The weight of a pixel of the constant image 1 (eps = (0.01 * 1)^2).
const W: f64 = 1.0 / (1.0 + 1e-4);

#[test]
fn the_factor_is_the_sum_of_the_nested_differences() {
    // bias(r) = D1 + D2 + ... = D1 (1 + 2^-p/2 + 2^-p + ...): 2 at p = 2, 3.4 at p = 1,
    // 5.33 at p = 0.6.
    assert!((factor(2.0) - 2.0).abs() < 1e-12);
    assert!((factor(1.0) - 3.414).abs() < 1e-3);
    assert!((factor(0.6) - 5.33).abs() < 1e-2);
}

#[test]
fn a_mean_square_less_its_variance_is_unbiased() {
    // Zero mean, unit noise, 16 blocks of 3: the plain square of the mean would average
    // 1/48; less the blocks' spread it averages 0 (within 3 se over 4000 draws).
    let mut z = normals(7);
    let n = [3.0; BLOCKS];
    let draws: Vec<f64> = (0..4000)
        .map(|_| {
            let d: [f64; BLOCKS] = std::array::from_fn(|_| z() + z() + z());
            mean_square(&n, &d, None).unwrap()
        })
        .collect();
    let mean = draws.iter().sum::<f64>() / 4000.0;
    let sd = (draws.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 3999.0).sqrt();
    assert!(mean.abs() < 3.0 * sd / 4000f64.sqrt(), "{mean} ± {sd}");
    // Leaving a block out uses the other 15; two blocks are the least.
    let mut two = [0.0; BLOCKS];
    two[0] = 1.0;
    two[1] = 3.0;
    let mut n2 = [0.0; BLOCKS];
    n2[0] = 1.0;
    n2[1] = 1.0;
    // mean 2, block spread 2 over 1 degree of freedom, variance of the mean 1: 4 - 1
    assert_eq!(mean_square(&n2, &two, None), Some(3.0));
    assert_eq!(mean_square(&n2, &two, Some(0)), None);
}

#[test]
fn the_exponent_and_the_bias_are_recovered_within_their_error_bars() {
    // For each exponent, 30 seeds, with noise small enough that p's interval stays above
    // 0.5 (the estimate is then reliable in every seed): the share of seeds whose 2-se
    // interval covers the true value must reach what the jackknife's 15 degrees of freedom
    // give (about 0.94), less three binomial sd of 30 seeds (0.13): at least 24 of 30.
    for (p, c, sigma) in [(2.0, 0.05, 0.05), (1.0, 0.05, 0.02), (0.7, 0.08, 0.01)] {
        let truth = c * c * W;
        let (mut cover_b, mut cover_p) = (0, 0);
        for seed in 0..30 {
            let e = estimate(&synthetic(c, p, sigma, 64, 1000 + seed));
            let (b, bs) = (e.bias2.value.unwrap(), e.bias2.se.unwrap());
            let (pv, ps) = (e.p.value.unwrap(), e.p.se.unwrap());
            cover_b += ((b - truth).abs() <= 2.0 * bs) as u32;
            cover_p += ((pv - p).abs() <= 2.0 * ps) as u32;
            assert!(e.resolved && e.reliable, "p {p} seed {seed}: {}", e.line());
            // no image noise: the variance is 0 and the total is the bias
            assert_eq!(e.variance.value, Some(0.0));
            assert_eq!(e.total.value, e.bias2.value);
        }
        assert!(cover_b >= 24, "p {p}: bias^2 covered in {cover_b} of 30");
        assert!(
            cover_p >= 24,
            "p {p}: the exponent covered in {cover_p} of 30"
        );
    }
}

#[test]
fn no_bias_is_not_read_from_noise() {
    // The path tracer's case and a converged one: zero means, noise 0.2. bias^2 is within
    // its 2 se of zero in at least 24 of 30 seeds (as above), and resolved in at most 6.
    let (mut covered, mut resolved) = (0, 0);
    for seed in 0..30 {
        let e = estimate(&synthetic(0.0, 2.0, 0.2, 64, 2000 + seed));
        let (b, s) = (e.bias2.value.unwrap(), e.bias2.se.unwrap());
        covered += (b.abs() <= 2.0 * s) as u32;
        resolved += e.resolved as u32;
    }
    assert!(covered >= 24, "covered in {covered} of 30");
    assert!(resolved <= 6, "resolved in {resolved} of 30");
    // Without merges (the path tracer) the differences are exactly zero: so is bias^2.
    let e = estimate(&synthetic(0.0, 2.0, 0.0, 16, 1));
    assert_eq!(e.bias2.value, Some(0.0));
    assert!(!e.resolved);
    assert!(e.advice().contains("no bias resolved"), "{}", e.advice());
}

#[test]
fn a_shallow_exponent_gives_a_lower_bound() {
    // p = 0.6 under noise large enough that p's interval reaches below 0.5: bias^2 is then
    // the first difference's square alone, at most the truth (within its se), and said to be
    // a lower bound. With the noise 20 times smaller the same bias is measured, reliable.
    let (c, p) = (0.05, 0.6);
    let truth = c * c * W;
    let noisy = estimate(&synthetic(c, p, 0.05, 64, 5));
    assert!(!noisy.reliable, "{}", noisy.line());
    let (b, s) = (noisy.bias2.value.unwrap(), noisy.bias2.se.unwrap());
    assert!(
        b <= truth + 2.0 * s,
        "{} against the truth {truth:.3e}",
        noisy.line()
    );
    let first = c * (1.0 - (-p / 2.0f64).exp2());
    assert!((b - first * first * W).abs() <= 3.0 * s, "{}", noisy.line());
    assert!(noisy.line().contains("lower bound"), "{}", noisy.line());
    let clean = estimate(&synthetic(c, p, 0.0025, 64, 5));
    assert!(clean.reliable && clean.resolved, "{}", clean.line());
    let (b, s) = (clean.bias2.value.unwrap(), clean.bias2.se.unwrap());
    assert!(
        (b - truth).abs() <= 3.0 * s,
        "{} against {truth:.3e}",
        clean.line()
    );
}

#[test]
fn too_few_blocks_are_not_estimable() {
    assert!(error_estimate(&synthetic(0.05, 2.0, 0.2, 2, 1), 20, 20, 0..400).is_none());
    assert!(error_estimate(&synthetic(0.05, 2.0, 0.2, 3, 1), 20, 20, 0..400).is_some());
    // A dark region neither.
    let dark = Accum::new(4);
    assert!(error_estimate(&dark, 2, 2, 0..4).is_none());
}
