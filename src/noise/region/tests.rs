use super::*;
use crate::noise::tests::uniforms;

#[test]
fn shared_count_path_equals_the_general_one() {
    // 300 pixels of 12 iterations, and one odd pixel that missed an iteration. First in
    // the list, the odd pixel's counts are the ones shared, so every other pixel takes the
    // general path; last, they all take the shared-count path. Same statistics either way
    // (to rounding: the pixels' order of addition differs).
    use crate::noise::IterEstimates;
    let mut next = uniforms(99);
    let est = |x: f64| IterEstimates {
        s: x,
        cm: x * x * 1.5,
        b_u: Some(x * x * 1.2),
        f_u: Some(x * x * 1.1),
        l2_u: Some(x * x * 0.9),
        b_split: Some(x * x * 1.25),
        f_split: Some(x * x * 1.05),
        camera_paths: 4,
        ..Default::default()
    };
    let mut pixels = Vec::new();
    for p in 0..301 {
        let mut a = crate::noise::PixelRecord::default();
        for it in 0..12u64 {
            if p == 300 && it == 5 {
                continue;
            }
            let x = 0.5 + next();
            a.add(it, [x; 3], &est(x));
        }
        pixels.push(a);
    }
    let odd_first: Vec<Pixel> = std::iter::once(pixels[300].view())
        .chain(pixels[..300].iter().map(|r| r.view()))
        .collect();
    let odd_last: Vec<Pixel> = pixels.iter().map(|r| r.view()).collect();
    for e in [Estimator::U, Estimator::Split] {
        let a = region_stats(odd_first.iter().map(|&p| (p, 4.0)), e, 1000.0);
        let b = region_stats(odd_last.iter().map(|&p| (p, 4.0)), e, 1000.0);
        assert_eq!(a.pixels, 301);
        for (x, y) in [
            (a.l, b.l),
            (a.term_interaction, b.term_interaction),
            (a.term_camera, b.term_camera),
            (a.term_light, b.term_light),
            (a.sigma_predicted, b.sigma_predicted),
            (a.sigma_measured, b.sigma_measured),
        ] {
            let close = |u: Option<f64>, v: Option<f64>| match (u, v) {
                (Some(u), Some(v)) => (u - v).abs() <= 1e-10 * u.abs().max(1e-300),
                (None, None) => true,
                _ => false,
            };
            assert!(
                close(x.value, y.value) && x.value.is_some(),
                "{x:?} vs {y:?}"
            );
            assert!(close(x.se, y.se) && x.se.is_some(), "{x:?} vs {y:?}");
        }
    }
}

#[test]
fn shared_count_arithmetic_equals_the_general_one() {
    let mut next = uniforms(12345);
    for case in 0..200 {
        let mut s = Sums::default();
        for k in 0..6 {
            s.n[k] = (next() * 5.0).floor();
        }
        if case % 3 == 0 {
            s.n[count::ALL] = s.n[count::ALL].max(1.0);
        }
        for k in 0..9 {
            s.x[k] = next() * 4.0 - 1.0;
        }
        for est in [Estimator::U, Estimator::Split] {
            for (nf, n) in [(1000.0, 4.0), (1.0, 3.0), (50.0, 1.0)] {
                let a = quantities(&s, est, nf, n, 1.3);
                let b = quantities_fixed(&s.x, &RepCounts::new(s.n), est, &Coefs::new(nf, n), 1.3);
                for q in 0..Q {
                    match (a[q], b[q]) {
                        (Some(x), Some(y)) => assert!(
                            (x - y).abs() <= 1e-9 * (1.0 + x.abs()),
                            "case {case} q {q}: {x} vs {y}"
                        ),
                        (None, None) => {}
                        other => panic!("case {case} q {q}: {other:?}"),
                    }
                }
            }
        }
    }
}

#[test]
fn runs_cover_every_replicate_once_in_order() {
    // Deletions of 1, 2, 3 and 16 used blocks among 16 (pairs from 3), as `Lanes::new`
    // turns them into slots: each run's replicates are the run's slots, in order.
    for k in [1, 2, 3, 16] {
        let used: [bool; BLOCKS] =
            std::array::from_fn(|g| g % (BLOCKS / k) == 0 && g / (BLOCKS / k) < k);
        let dels = deletions(&used, k >= 3);
        let groups: Vec<usize> = (0..BLOCKS).filter(|&g| used[g]).collect();
        let slot =
            |g: Option<usize>| g.map_or(0, |g| 1 + groups.iter().position(|&u| u == g).unwrap());
        let del: Vec<[usize; 2]> = dels.iter().map(|d| [slot(d[0]), slot(d[1])]).collect();
        let rs = runs(&del);
        let mut r = 0;
        for run in &rs {
            assert_eq!(run.r0, r, "{k} blocks: {rs:?}");
            for i in 0..run.len {
                let [a, b] = del[r];
                // a single deletion [g, 0] is read as [0, g]
                let want = if b == 0 { (0, a) } else { (a, b) };
                assert_eq!((run.g, run.h0 + i), want, "{k} blocks, replicate {r}");
                r += 1;
            }
        }
        assert_eq!(r, del.len());
        // none and the singles one run, then one per first block of a pair
        assert_eq!(rs.len(), if k >= 3 { k } else { 1 }, "{k} blocks: {rs:?}");
    }
}

#[test]
fn lanes_compute_each_replicate_as_quantities_fixed_does_bit_for_bit() {
    // Random sums in a pixel's total and blocks, and random counts per replicate (each
    // flag of a replicate on and off: L^2, the measured variance, B and F present or
    // not), at coefficients with and without the camera and light terms.
    let mut next = uniforms(2024);
    let mut cases = 0;
    for case in 0..40 {
        let mut rec = crate::noise::PixelRecord::default();
        for k in 0..9 {
            rec.core.total.x[k] = next() * 8.0 - 2.0;
        }
        for b in rec.blocks.iter_mut() {
            for k in 0..9 {
                b.x[k] = (next() * 2.0 - 1.0) as f32;
            }
        }
        let used: [bool; BLOCKS] = std::array::from_fn(|g| (g * 7 + case) % 5 != 0);
        let dels = deletions(&used, case % 2 == 0);
        let groups: Vec<usize> = (0..BLOCKS).filter(|&g| used[g]).collect();
        let reps: Vec<RepCounts> = dels
            .iter()
            .map(|_| {
                let mut n = [0.0; 6];
                for c in n.iter_mut() {
                    *c = (next() * 4.0).floor();
                }
                RepCounts::new(n)
            })
            .collect();
        let lbar: Vec<f64> = dels.iter().map(|_| 0.2 + next()).collect();
        let lanes = Lanes::new(&dels, &groups, &reps, &lbar);
        let a = rec.view();
        let t = a.totals();
        for est in [Estimator::U, Estimator::Split] {
            for (nf, nb) in [(1000.0, 4.0), (1.0, 3.0), (50.0, 1.0), (1.0, 1.0)] {
                let k3 = Coefs::new(nf, nb);
                let valid = [true, case % 3 != 0, true, case % 4 != 0, true, true];
                let cols = lane_sums(est);
                // `add` (with AVX2 where the processor has it) and the scalar loop alone
                let mut accs = [vec![0.0; Q * dels.len()], vec![0.0; Q * dels.len()]];
                let mut scratch = lanes.scratch();
                let p = LaneInput(a, &t, &cols, &groups, &k3, &valid);
                lanes.add(&p, &mut accs[0], &mut scratch);
                // SAFETY: without AVX2 code.
                unsafe { lanes.add_any::<false>(&p, &mut accs[1], &mut scratch) };
                for (r, d) in dels.iter().enumerate() {
                    let x = without(a, &t, d).x;
                    let q = quantities_fixed(&x, &reps[r], est, &k3, lbar[r]);
                    for k in 0..Q {
                        let want = if valid[k] {
                            0.0 + q[k].unwrap_or(0.0)
                        } else {
                            0.0
                        };
                        for (path, acc) in accs.iter().enumerate() {
                            let got = acc[k * dels.len() + r];
                            assert_eq!(
                                got.to_bits(),
                                want.to_bits(),
                                "case {case} r {r} k {k} path {path}"
                            );
                            cases += 1;
                        }
                    }
                }
            }
        }
    }
    assert!(cases > 80_000, "{cases} values compared");
}
