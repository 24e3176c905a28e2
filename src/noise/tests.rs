//! Estimator tests on synthetic C matrices with known moments.

use super::*;
use crate::rng::{Purpose, Rng};

/// Uniform draws in [0, 1) from a 64-bit LCG started at `seed` (fixed synthetic data, for
/// the noise module's tests).
pub(super) fn uniforms(mut seed: u64) -> impl FnMut() -> f64 {
    move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Toy pixel: light path X ~ U(0,1), camera path Y ~ U(0,1), a 1-D merge kernel of
/// half-width h, and light-independent emission e(Y) = 0.3 Y:
///     C(X, Y) = 0.3 Y + (1 + X) 1[|X - Y| < h] / (2h).
struct Toy {
    h: f64,
}

/// Composite Simpson on [a, b] with 2k intervals.
fn simpson(f: impl Fn(f64) -> f64, a: f64, b: f64) -> f64 {
    let k = 2000;
    let dx = (b - a) / (2 * k) as f64;
    let mut s = f(a) + f(b);
    for i in 1..2 * k {
        s += f(a + i as f64 * dx) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    s * dx / 3.0
}

impl Toy {
    fn e(y: f64) -> f64 {
        0.3 * y
    }
    /// Kernel interval of x given y (and vice versa).
    fn range(&self, y: f64) -> (f64, f64) {
        ((y - self.h).max(0.0), (y + self.h).min(1.0))
    }
    /// <C>_F (y) = e(y) + int_range (1 + x) dx / 2h.
    fn mean_f(&self, y: f64) -> f64 {
        let (a, b) = self.range(y);
        Self::e(y) + ((b - a) + 0.5 * (b * b - a * a)) / (2.0 * self.h)
    }
    /// <C>_B (x) = E[e(Y)] + (1 + x) len(x) / 2h.
    fn mean_b(&self, x: f64) -> f64 {
        let (a, b) = self.range(x);
        0.15 + (1.0 + x) * (b - a) / (2.0 * self.h)
    }
    /// Integrate over [0,1] split at the kinks h and 1 - h.
    fn int(&self, f: impl Fn(f64) -> f64 + Copy) -> f64 {
        let h = self.h;
        simpson(f, 0.0, h) + simpson(f, h, 1.0 - h) + simpson(f, 1.0 - h, 1.0)
    }
    fn exact(&self) -> (f64, f64, f64, f64) {
        let h = self.h;
        let l = self.int(|y| self.mean_f(y));
        let b = self.int(|y| self.mean_f(y).powi(2));
        let f = self.int(|x| self.mean_b(x).powi(2));
        // Cm = E[e^2] + 2 E[e(Y) (<C>_F(Y) - e(Y))] + E[(1+X)^2 len(X)] / 4h^2
        let e2 = 0.09 / 3.0;
        let cross = self.int(|y| Self::e(y) * (self.mean_f(y) - Self::e(y)));
        let k2 = self.int(|x| {
            let (a, b) = self.range(x);
            (1.0 + x).powi(2) * (b - a)
        }) / (4.0 * h * h);
        (l, e2 + 2.0 * cross + k2, b, f)
    }

    /// One iteration through the sparse gatherer. Returns the estimates.
    fn iterate(&self, g: &mut PixelGather, rng: &mut Rng, nf: usize, n: usize) -> IterEstimates {
        let xs: Vec<f64> = (0..nf).map(|_| rng.uniform() as f64).collect();
        let ys: Vec<f64> = (0..n).map(|_| rng.uniform() as f64).collect();
        g.begin(nf as u64, n);
        for (j, &y) in ys.iter().enumerate() {
            g.emission(j, Self::e(y));
            for (i, &x) in xs.iter().enumerate() {
                if (x - y).abs() < self.h {
                    g.first(j as u32, i as u32, ((1.0 + x) / (2.0 * self.h)) as f32);
                }
            }
        }
        g.finish()
    }
}

fn law(m: (f64, f64, f64, f64), nf: f64, n: f64) -> f64 {
    let (l, cm, b, f) = m;
    (cm - l * l) / (nf * n)
        + (1.0 - 1.0 / nf) * (b - l * l) / n
        + (1.0 - 1.0 / n) * (f - l * l) / nf
}

#[test]
fn sparse_gather_equals_the_dense_definitions() {
    let mut rng = Rng::new(11, 0, Purpose::LightPath, 0);
    let mut g = PixelGather::new();
    // A big pixel between small ones: its index grows, the next pixel's finish shrinks it.
    let cases = [
        (7usize, 5usize),
        (2, 2),
        (1, 3),
        (6, 1),
        (6000, 400),
        (300, 9),
        (7, 5),
    ];
    for (nf, n) in cases {
        let per_path = if nf > 1000 { 60.0 } else { 6.0 };
        let mut c = vec![vec![0.0f64; n]; nf];
        g.begin(nf as u64, n);
        for j in 0..n {
            let e = if rng.uniform() < 0.5 {
                rng.uniform() as f64
            } else {
                0.0
            };
            g.emission(j, e);
            for row in c.iter_mut() {
                row[j] += e;
            }
            // a few merges, some repeated for the same (i, j), each to either list: the
            // same light path and camera path in both lists, repeats within each; camera
            // paths 0-1, 4-5, .. through one sink (as the camera pass feeds them, with room
            // to spare), the others one merge at a time
            let merges: Vec<(usize, f32, bool)> = (0..(rng.uniform() * per_path) as usize)
                .map(|_| {
                    let i = (rng.uniform() * nf as f32) as usize % nf;
                    (i, rng.uniform() * 3.0, rng.uniform() < 0.5)
                })
                .collect();
            if (j / 2) % 2 == 0 {
                let mut sink = g.sink(merges.len() + 3);
                for &(i, y, scattered) in &merges {
                    if scattered {
                        sink.scattered(j as u32, i as u32, y);
                    } else {
                        sink.first(j as u32, i as u32, y);
                    }
                }
            } else {
                for &(i, y, scattered) in &merges {
                    if scattered {
                        g.scattered(j as u32, i as u32, y);
                    } else {
                        g.first(j as u32, i as u32, y);
                    }
                }
            }
            for &(i, y, _) in &merges {
                c[i][j] += y as f64;
            }
        }
        let sparse = g.finish();
        let dense = estimates_dense(&c);
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * (1.0 + a.abs().max(b.abs()));
        let opt = |a: Option<f64>, b: Option<f64>| match (a, b) {
            (Some(a), Some(b)) => close(a, b),
            (None, None) => true,
            _ => false,
        };
        assert!(
            close(sparse.s, dense.s) && close(sparse.cm, dense.cm),
            "{nf}x{n}"
        );
        assert!(
            opt(sparse.b_u, dense.b_u) && opt(sparse.f_u, dense.f_u),
            "{nf}x{n}: {sparse:?} vs {dense:?}"
        );
        assert!(opt(sparse.l2_u, dense.l2_u), "{nf}x{n}");
        assert!(
            opt(sparse.b_split, dense.b_split) && opt(sparse.f_split, dense.f_split),
            "{nf}x{n}"
        );
        // The camera term's draws: each camera path's summand of B_U, the largest kept.
        let (st, dt) = (sparse.camera_top.values(), dense.camera_top.values());
        assert_eq!(st.len(), dt.len(), "{nf}x{n}");
        assert_eq!(sparse.camera_paths, n as u32);
        for (a, b) in st.iter().zip(dt) {
            assert!(
                (a - b).abs() <= 1e-5 * (1.0 + a.abs().max(b.abs())),
                "{nf}x{n}: camera summands {st:?} vs {dt:?}"
            );
        }
    }
}

/// Averaged estimators match the exact moments, and the law matches the sample variance
/// of S, within 4 standard errors, at four very different count pairs.
#[test]
fn estimators_match_exact_moments_and_the_law_matches_the_variance() {
    let toy = Toy { h: 0.1 };
    let exact = toy.exact();
    let (l, cm, b, f) = exact;
    let mut g = PixelGather::new();
    for (k, (nf, n, iters)) in [
        (200usize, 4usize, 3000usize),
        (50, 50, 1500),
        (2000, 2, 1500),
        (4, 400, 1500),
    ]
    .into_iter()
    .enumerate()
    {
        let mut rng = Rng::new(42, k as u64, Purpose::CameraPath, 0);
        let mut acc = PixelRecord::default();
        let mut s4 = Moments::default();
        // L, Cm, B_U, F_U, B_split, F_split, L2_U
        let mut ms = [Moments::default(); 7];
        // The sums of |x| of each of `Sums::x`: what bounds the f32 blocks' rounding.
        let mut abs = [0.0f64; 9];
        for it in 0..iters {
            let e = toy.iterate(&mut g, &mut rng, nf, n);
            acc.add(it as u64, [e.s; 3], &e);
            let o = |x: Option<f64>| x.unwrap_or(0.0).abs();
            let xs = [
                e.s,
                e.cm,
                o(e.l2_u),
                o(e.b_u),
                o(e.f_u),
                o(e.b_split),
                o(e.f_split),
                e.s,
                e.s * e.s,
            ];
            for (a, x) in abs.iter_mut().zip(xs) {
                *a += x.abs();
            }
            s4.add((e.s - l).powi(2));
            for (m, x) in ms.iter_mut().zip([
                Some(e.s),
                Some(e.cm),
                e.b_u,
                e.f_u,
                e.b_split,
                e.f_split,
                e.l2_u,
            ]) {
                m.add(x.unwrap());
            }
        }
        // The running total is the sum of the blocks, to the blocks' f32 rounding: each of a
        // block's m additions rounds once, by at most 2^-24 of the partial sum, itself at
        // most the block's sum of |x| (S^2's sum, from the deviations and the mean, twice
        // that: the deviations' rounding and the mean's square's).
        let mut bt = Sums::default();
        for b in &acc.blocks {
            bt.add(&b.sums());
        }
        let tt = acc.totals();
        assert_eq!(bt.n, tt.n);
        let m = iters.div_ceil(BLOCKS) as f64;
        for k in 0..9 {
            let tol = 4.0 * m * f32::EPSILON as f64 / 2.0 * abs[k];
            assert!(
                (bt.x[k] - tt.x[k]).abs() <= tol,
                "({nf},{n}) sum {k}: blocks {} vs total {} (bound {tol:.3e})",
                bt.x[k],
                tt.x[k]
            );
        }
        // The blocks hold the same sums.
        let (mu, msplit) = (acc.moments(Estimator::U), acc.moments(Estimator::Split));
        for (got, m) in [
            (mu.l, &ms[0]),
            (mu.cm, &ms[1]),
            (mu.b.unwrap(), &ms[2]),
            (mu.f.unwrap(), &ms[3]),
            (msplit.b.unwrap(), &ms[4]),
            (msplit.f.unwrap(), &ms[5]),
            (mu.l2, &ms[6]),
        ] {
            let want = m.mean().unwrap();
            assert!((got - want).abs() <= 1e-9 * want.abs().max(1e-300));
        }
        let check = |name: &str, m: &Moments, want: f64| {
            let got = m.mean().unwrap();
            let se = m.std_error().unwrap();
            assert!(
                (got - want).abs() < 4.0 * se + 1e-12,
                "({nf},{n}) {name}: {got} vs exact {want} (se {se})"
            );
        };
        check("L", &ms[0], l);
        check("Cm", &ms[1], cm);
        check("B_U", &ms[2], b);
        check("F_U", &ms[3], f);
        check("B_split", &ms[4], b);
        check("F_split", &ms[5], f);
        check("L2_U", &ms[6], l * l);
        // The law against the sample variance of S; the variance's standard error comes
        // from the spread of (S - L)^2.
        let var_meas = acc.totals().var_measured().unwrap();
        let se_var = s4.std_error().unwrap();
        let var_law = law(exact, nf as f64, n as f64);
        assert!(
            (var_meas - var_law).abs() < 4.0 * se_var,
            "({nf},{n}) variance {var_meas} vs law {var_law} (se {se_var})"
        );
        // The predicted variance from the estimated moments agrees too.
        let noise = acc.view().derive(Estimator::U, nf as f64, n as f64);
        let pred = noise.var_predicted.unwrap();
        let se_pred = noise.var_predicted_se.unwrap();
        assert!(
            (pred - var_meas).abs() < 4.0 * (se_var * se_var + se_pred * se_pred).sqrt(),
            "({nf},{n}) predicted {pred} vs measured {var_meas}"
        );
    }
}

#[test]
fn an_accumulator_is_the_size_the_docs_state() {
    // docs/noise-model.md §6.1 and README state it; memory estimates use it.
    assert_eq!(std::mem::size_of::<PixelAccum>(), 392);
    assert_eq!(std::mem::size_of::<Block>(), 68);
    assert_eq!(
        std::mem::size_of::<PixelAccum>() + BLOCKS * std::mem::size_of::<BlockSums>(),
        1096
    );
}

#[test]
fn zeroed_accumulators_are_empty_ones() {
    // Renderers and merges start from zeroed memory; an empty accumulator must be all zero
    // bits, and so must a block.
    let mut v = Accum::new(3);
    assert!(v.iter().all(|a| a.record() == PixelRecord::default()));
    let e = IterEstimates {
        s: 0.5,
        ..Default::default()
    };
    v.add(1, 17, [0.5; 3], &e);
    let a = v.pixel(1);
    assert_eq!(a.tails.s.values(), [0.5]);
    assert_eq!(a.total.n[crate::noise::count::ALL], 1.0);
    assert_eq!(a.block(1).n[crate::noise::count::ALL], 1);
    assert_eq!(v.pixel(0).record(), PixelRecord::default());
    assert_eq!(v.pixel(2).record(), PixelRecord::default());
}

#[test]
fn an_image_of_accumulators_adds_as_its_pixels_alone() {
    // The planes of `Accum` hold what each pixel's own blocks hold, whatever the iteration,
    // and merging, restarting and setting work pixel by pixel.
    let mut rng = Rng::new(8, 0, Purpose::CameraPath, 0);
    let mut image = Accum::new(5);
    let mut alone = vec![PixelRecord::default(); 5];
    for it in 0..37u64 {
        for p in 0..5 {
            let x = rng.uniform() as f64;
            let e = IterEstimates {
                s: x,
                cm: x * x,
                b_u: Some(x),
                b_split: Some(x),
                camera_paths: 2,
                ..Default::default()
            };
            if p == 3 && it % 3 == 0 {
                image.add_image_only(p, it, [x; 3], x);
                alone[p].add_image_only(it, [x; 3], x);
            } else {
                image.add(p, it, [x; 3], &e);
                alone[p].add(it, [x; 3], &e);
            }
        }
        if it == 20 {
            image.restart_measured();
            alone.iter_mut().for_each(|a| a.restart_measured());
        }
    }
    for p in 0..5 {
        assert_eq!(image.pixel(p).record(), alone[p]);
    }
    let mut merged = Accum::new(5);
    for p in 0..5 {
        assert!(merged.merge(p, &alone[p]));
    }
    merged.set(4, &PixelRecord::default());
    for p in 0..4 {
        assert_eq!(merged.pixel(p).record(), alone[p]);
    }
    assert_eq!(merged.pixel(4).record(), PixelRecord::default());
}

#[test]
fn u_statistics_are_no_noisier_than_the_split() {
    // Halves of 2 camera paths: the case where noise-model.md reports ~15% less spread.
    let toy = Toy { h: 0.1 };
    let mut g = PixelGather::new();
    let mut rng = Rng::new(5, 0, Purpose::CameraPath, 0);
    let (mut fu, mut fs) = (Moments::default(), Moments::default());
    let iters = 4000;
    for _ in 0..iters {
        let e = toy.iterate(&mut g, &mut rng, 100, 4);
        fu.add(e.f_u.unwrap());
        fs.add(e.f_split.unwrap());
    }
    let (vu, vs) = (fu.variance().unwrap(), fs.variance().unwrap());
    // Var(U) <= Var(split) in theory; allow two standard errors of a variance ratio.
    let tol = 2.0 * (4.0 / iters as f64).sqrt();
    assert!(vu <= vs * (1.0 + tol), "var F_U {vu} > var F_split {vs}");
}

#[test]
fn a_single_camera_path_leaves_f_unestimable_but_sigma_predictable() {
    let toy = Toy { h: 0.1 };
    let exact = toy.exact();
    let mut g = PixelGather::new();
    let mut rng = Rng::new(6, 0, Purpose::CameraPath, 0);
    let mut acc = PixelRecord::default();
    for it in 0..3000 {
        let e = toy.iterate(&mut g, &mut rng, 300, 1);
        assert!(e.f_u.is_none() && e.f_split.is_none() && e.l2_u.is_none());
        acc.add(it, [e.s; 3], &e);
    }
    let noise = acc.view().derive(Estimator::U, 300.0, 1.0);
    let t = noise.terms.expect("terms at n = 1 need no F");
    assert_eq!(t[2], 0.0, "light term vanishes at n = 1");
    assert!(t.iter().all(|x| x.is_finite()));
    let pred = noise.var_predicted.unwrap();
    let meas = noise.var_measured.unwrap();
    let law1 = law(exact, 300.0, 1.0);
    // measured variance has relative standard error ~ sqrt(2/(N-1)) for near-normal S;
    // this S is far from normal (merge counts are Poisson-like), so allow 6 of them.
    let rel = 6.0 * (2.0f64 / 2999.0).sqrt();
    assert!(
        (pred - law1).abs() < rel * law1 + 4.0 * noise.var_predicted_se.unwrap_or(0.0),
        "pred {pred} vs law {law1}"
    );
    assert!(
        (meas - law1).abs() < rel * law1,
        "meas {meas} vs law {law1}"
    );
    // What-if at n = 2 needs F: not estimable, and said so.
    assert!(acc.moments(Estimator::U).sigma_at(300.0, 2.0).is_none());
}

#[test]
fn a_single_light_path_leaves_b_unestimable() {
    let toy = Toy { h: 0.3 };
    let mut g = PixelGather::new();
    let mut rng = Rng::new(7, 0, Purpose::CameraPath, 0);
    let mut acc = PixelRecord::default();
    for it in 0..50 {
        let e = toy.iterate(&mut g, &mut rng, 1, 8);
        assert!(e.b_u.is_none() && e.b_split.is_none() && e.l2_u.is_none());
        assert!(e.f_u.is_some());
        acc.add(it, [e.s; 3], &e);
    }
    let noise = acc.view().derive(Estimator::U, 1.0, 8.0);
    let t = noise.terms.expect("camera term vanishes at NF = 1");
    assert_eq!(t[1], 0.0);
    assert!(t.iter().all(|x| x.is_finite()));
}

#[test]
fn unreached_pixels_and_single_iterations_give_no_nan() {
    let mut g = PixelGather::new();
    g.begin(1000, 10);
    let e = g.finish();
    assert_eq!(e.s, 0.0);
    assert_eq!(e.b_u, Some(0.0));
    let mut acc = PixelRecord::default();
    acc.add(0, [0.0; 3], &e);
    let noise = acc.view().derive(Estimator::U, 1000.0, 10.0);
    assert!(
        noise.var_measured.is_none(),
        "one iteration: no measured variance"
    );
    assert!(
        noise.terms_se.iter().all(|s| s.is_none()),
        "one iteration: no standard errors"
    );
    assert!(noise.terms.unwrap().iter().all(|x| *x == 0.0));
    // Region statistics leave the L = 0 pixel out.
    let r = region_stats([(acc.view(), 10.0)].into_iter(), Estimator::U, 1000.0);
    assert_eq!(r.pixels, 0);
    assert!(r.term_camera.value.is_none());
}

#[test]
fn negative_estimates_are_kept_raw_and_clamped_only_under_roots() {
    // Two iterations whose B estimates fall below L^2 (pure noise).
    let mut acc = PixelRecord::default();
    let e = IterEstimates {
        s: 1.0,
        cm: 1.5,
        b_u: Some(0.9),
        f_u: Some(1.2),
        l2_u: Some(1.0),
        b_split: Some(0.9),
        f_split: Some(1.2),
        ..Default::default()
    };
    acc.add(0, [1.0; 3], &e);
    acc.add(1, [1.0; 3], &IterEstimates { s: 1.02, ..e });
    let m = acc.moments(Estimator::U);
    let abp = m.abp().unwrap();
    assert!(abp[1] < 0.0, "raw beta stays negative: {abp:?}");
    let noise = acc.view().derive(Estimator::U, 10.0, 4.0);
    assert!(noise.terms.unwrap()[1] < 0.0);
    let r = region_stats([(acc.view(), 4.0)].into_iter(), Estimator::U, 10.0);
    assert_eq!(
        r.term_camera.value,
        Some(0.0),
        "clamped at 0 under the root"
    );
    assert!(r.sigma_predicted.value.unwrap().is_finite());
}

/// The standard errors say how far to trust the components: across independent replicas,
/// the spread of the averaged estimate matches the reported standard error, also for a
/// heavy-tailed pixel (a rare light path with a huge weight).
#[test]
fn standard_errors_are_calibrated_even_with_heavy_tails() {
    let toy = Toy { h: 0.05 };
    let mut g = PixelGather::new();
    let replicas = 60;
    let iters = 60;
    let (nf, n) = (100usize, 6usize);
    for heavy in [false, true] {
        let mut means = Vec::new();
        let mut se2 = 0.0;
        for rep in 0..replicas {
            let mut rng = Rng::new(
                99,
                rep as u64 + if heavy { 1000 } else { 0 },
                Purpose::CameraPath,
                0,
            );
            let mut acc = PixelRecord::default();
            for it in 0..iters {
                let mut e = toy.iterate(&mut g, &mut rng, nf, n);
                if heavy && rng.uniform() < 0.02 {
                    // A firefly: one extra element 200x the kernel height in B's estimate.
                    e.b_u = Some(e.b_u.unwrap() + 200.0 / (2.0 * toy.h));
                }
                acc.add(it as u64, [e.s; 3], &e);
            }
            // The camera term and its jackknife standard error over the blocks.
            let noise = acc.view().derive(Estimator::U, nf as f64, n as f64);
            means.push(noise.terms.unwrap()[1]);
            se2 += noise.terms_se[1].unwrap().powi(2);
        }
        let r = replicas as f64;
        let mu = means.iter().sum::<f64>() / r;
        let m2 = means.iter().map(|x| (x - mu).powi(2)).sum::<f64>() / r;
        let m4 = means.iter().map(|x| (x - mu).powi(4)).sum::<f64>() / r;
        let kurtosis = m4 / (m2 * m2);
        let spread = (m2 * r / (r - 1.0)).sqrt();
        let reported = (se2 / r).sqrt();
        // Relative standard error of a standard deviation from R replicas with kurtosis k:
        // sqrt((k - 1) / (4 (R - 1))). Allow 4 of them.
        let tol = 4.0 * ((kurtosis - 1.0) / (4.0 * (r - 1.0))).sqrt();
        assert!(
            (spread / reported - 1.0).abs() < tol,
            "heavy={heavy}: spread {spread} vs reported se {reported} (tol {tol})"
        );
    }
}
