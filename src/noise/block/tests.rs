use crate::noise::tests::uniforms;
use crate::noise::{block_of, sum, Block, PixelAccum, PixelRecord, BLOCKS};

/// Where S barely varies (a relative noise of 1/1000 an iteration), each jackknife
/// replicate's measured variance (the f64 total less one f32 block) matches the exact f64
/// computation from the draws far below the spread the jackknife reads from the replicates:
/// a replicate differs from the full value by about var sqrt(2 / m) / (G - 1) for blocks of
/// m iterations, and the bound is 1% of that. A block that kept S^2's sum in f32 in place of
/// the squared deviations would miss it by orders of magnitude (computed alongside).
#[test]
fn blocks_keep_the_measured_variance_where_s_barely_varies() {
    let iters = BLOCKS * 400;
    let mut next = uniforms(7);
    // Mean 1000, standard deviation 1.
    let draws: Vec<f64> = (0..iters)
        .map(|_| 1000.0 + (next() - 0.5) * 12f64.sqrt())
        .collect();
    let mut acc = PixelRecord::default();
    let mut raw = [0f32; BLOCKS];
    for (i, &s) in draws.iter().enumerate() {
        acc.add_image_only(i as u64, [s; 3], s);
        raw[block_of(i as u64)] += (s * s) as f32;
    }
    let exact_var = |skip: usize| {
        let v: Vec<f64> = (0..iters)
            .filter(|&i| i % BLOCKS != skip)
            .map(|i| draws[i])
            .collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (v.len() - 1) as f64
    };
    let t = acc.totals();
    let var = t.var_measured().unwrap();
    let m = (iters / BLOCKS) as f64;
    let tol = 0.01 * var * (2.0 / m).sqrt() / (BLOCKS - 1) as f64;
    let (mut worst, mut worst_raw) = (0.0f64, 0.0f64);
    for (g, b) in acc.blocks.iter().enumerate() {
        let want = exact_var(g);
        let got = t.minus(&b.sums()).var_measured().unwrap();
        worst = worst.max((got - want).abs());
        // The same replicate from S^2's sum in f32.
        let mut r = t.minus(&b.sums());
        r.x[sum::S2_MEAS] = t.x[sum::S2_MEAS] - raw[g] as f64;
        worst_raw = worst_raw.max((r.var_measured().unwrap() - want).abs());
    }
    assert!(
        worst <= tol,
        "replicate variance off by {worst:.3e} (bound {tol:.3e})"
    );
    assert!(
        worst_raw > 100.0 * tol,
        "S^2's f32 sum off by only {worst_raw:.3e}"
    );
    println!("worst {worst:.3e}, with S^2 in f32 {worst_raw:.3e}, bound {tol:.3e}");
}

/// Two blocks of one pixel filled by different iterations (two shards' share of a block)
/// merge into the block of all of them: the sums to f32 rounding, the squared deviations by
/// the pairwise formula to the same rounding, relative to the sums of |x| and of S^2.
#[test]
fn two_blocks_merge_into_the_block_of_all_their_iterations() {
    let draws: Vec<f64> = (0..300)
        .map(|i| 5.0 + ((i * 37 % 101) as f64 / 50.0).sin())
        .collect();
    let (mut a, mut b, mut all) = (Block::default(), Block::default(), Block::default());
    let one = |s: f64| PixelAccum::image_delta(s, [s * 0.1, -s]);
    for (i, &s) in draws.iter().enumerate() {
        let d = one(s);
        all.add(&d);
        if i % 3 == 0 {
            a.add(&d)
        } else {
            b.add(&d)
        }
    }
    assert!(a.merge(&b));
    assert_eq!(a.n, all.n);
    let scale: f64 = draws.iter().map(|s| s * s).sum();
    let tol = 4.0 * draws.len() as f64 * f32::EPSILON as f64 / 2.0 * scale;
    for k in 0..9 {
        assert!(
            (a.value(k) - all.value(k)).abs() <= tol,
            "sum {k}: merged {} vs {}",
            a.value(k),
            all.value(k)
        );
    }
    // The measured variance itself, which the deviations carry, to 1e-5.
    let (va, vall) = (
        a.sums().var_measured().unwrap(),
        all.sums().var_measured().unwrap(),
    );
    assert!((va - vall).abs() <= 1e-5 * vall, "{va} vs {vall}");
    // A block merged into an empty one is that block bit for bit.
    let mut e = Block::default();
    assert!(e.merge(&all));
    assert_eq!(e, all);
}

/// The terms' replicates where the moments barely vary: each of Cm, B, F and L^2 an
/// iteration is L^2 (1 + its offset + tau z), z standard normal, and a term is a small
/// difference of them (the camera term here 1e-3 L^2). A replicate (the f64 total less one
/// f32 block) differs from the exact one by the blocks' f32 rounding, about 6e-8 sqrt(m / 3)
/// of a block's m L^2, while the replicates spread by about tau L^2 / (G - 1) / sqrt(m):
/// the rounding is about 3e-8 m / tau of that spread. The bound is 1% of the spread at
/// tau = 1e-2 (0.13% predicted), and at tau = 1e-3 (1.3% predicted) 5%: f32 blocks cost
/// precision only where the estimates of an iteration agree to 1e-3 over blocks of many
/// hundred iterations.
#[test]
fn the_terms_replicates_keep_their_precision_where_the_moments_barely_vary() {
    use crate::noise::{count, Estimator, IterEstimates, Sums};
    let m = 400usize;
    for (tau, bound) in [(1e-2, 0.01), (1e-3, 0.05)] {
        let mut next = uniforms(11);
        let mut normal = move || {
            // 1 - u: in (0, 1], so that its logarithm is finite.
            let (u, v) = (1.0 - next(), next());
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        };
        let l = 3.0f64;
        let mut acc = PixelRecord::default();
        let mut exact = [Sums::default(); BLOCKS];
        for i in 0..BLOCKS * m {
            let s = l * (1.0 + 0.5 * tau * normal());
            let mut q = |off: f64| l * l * (1.0 + off + tau * normal());
            let (cm, b, f, l2) = (q(3e-3), q(1e-3), q(2e-3), q(0.0));
            let e = IterEstimates {
                s,
                cm,
                b_u: Some(b),
                f_u: Some(f),
                l2_u: Some(l2),
                b_split: Some(b),
                f_split: Some(f),
                camera_paths: 4,
                ..Default::default()
            };
            acc.add(i as u64, [s; 3], &e);
            let g = block_of(i as u64);
            let d = &mut exact[g];
            for k in [
                count::ALL,
                count::EST,
                count::B,
                count::F,
                count::L2,
                count::MEAS,
            ] {
                d.n[k] += 1.0;
            }
            for (k, x) in [
                (sum::S, s),
                (sum::CM, cm),
                (sum::L2, l2),
                (sum::B_U, b),
                (sum::F_U, f),
                (sum::B_SPLIT, b),
                (sum::F_SPLIT, f),
                (sum::S_MEAS, s),
                (sum::S2_MEAS, s * s),
            ] {
                d.x[k] += x;
            }
        }
        let t = acc.totals();
        let terms = |s: &Sums| s.moments(Estimator::U).terms(1e4, 4.0).unwrap();
        for k in 0..3 {
            let want: Vec<f64> = exact.iter().map(|b| terms(&t.minus(b))[k]).collect();
            let got: Vec<f64> = acc
                .blocks
                .iter()
                .map(|b| terms(&t.minus(&b.sums()))[k])
                .collect();
            let mean = want.iter().sum::<f64>() / BLOCKS as f64;
            let spread =
                (want.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (BLOCKS - 1) as f64).sqrt();
            let worst = want
                .iter()
                .zip(&got)
                .map(|(w, g)| (w - g).abs())
                .fold(0.0, f64::max);
            println!(
                "tau {tau:e}, term {k}: worst {worst:.3e}, spread {spread:.3e}, {:.4}",
                worst / spread
            );
            assert!(
                worst <= bound * spread,
                "tau {tau:e}, term {k}: replicates off by {worst:.3e}, spread {spread:.3e}"
            );
        }
    }
}
