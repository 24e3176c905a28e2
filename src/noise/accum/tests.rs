use super::*;
use crate::rng::{Purpose, Rng};

/// Iteration `it`'s estimates for pixel `p`: the image only where `plain`, and no F or L^2
/// where `nb1` (NB = 1).
fn estimates(rng: &mut Rng, nb1: bool) -> IterEstimates {
    let x = rng.uniform() as f64;
    IterEstimates {
        s: x,
        cm: x * x,
        b_u: Some(x * 0.5),
        b_split: Some(x * 0.4),
        f_u: (!nb1).then_some(x * 0.3),
        f_split: (!nb1).then_some(x * 0.2),
        l2_u: (!nb1).then_some(x * 0.1),
        camera_paths: 2,
        nested: [x * 0.01, -x * 0.02],
        ..Default::default()
    }
}

/// An image written row by row (`rows_mut`, `finish`) holds what each pixel accumulated
/// alone holds, bit for bit, while its planes share their counts and after they take each
/// pixel's own: pixels that receive different kinds of estimate (NB = 1 beside NB = 2),
/// one an interrupted iteration skips, a restart of the measured variance.
#[test]
fn rows_write_what_each_pixel_alone_holds_with_counts_shared_while_they_agree() {
    let (w, h) = (3usize, 2usize);
    let n = w * h;
    let mut rng = Rng::new(5, 0, Purpose::CameraPath, 0);
    let mut image = Accum::new(n);
    let mut alone = vec![PixelRecord::default(); n];
    for it in 0..40u64 {
        // Iterations 0-19: every pixel alike. 20-29: pixel 4 at NB = 1. 30: pixel 5
        // skipped. 31-39: alike again.
        let plan: Vec<Option<IterEstimates>> = (0..n)
            .map(|p| {
                let skip = it == 30 && p == 5;
                (!skip).then(|| estimates(&mut rng, (20..30).contains(&it) && p == 4))
            })
            .collect();
        image.rows_mut(w, it).enumerate().for_each(|(y, mut row)| {
            for x in 0..row.len() {
                if let Some(e) = &plan[y * w + x] {
                    let (a, b) = row.pixel(x);
                    a.add(b, [e.s; 3], e);
                }
            }
        });
        image.finish();
        for (p, e) in plan.iter().enumerate() {
            if let Some(e) = e {
                alone[p].add(it, [e.s; 3], e);
            }
        }
        if it == 15 {
            image.restart_measured();
            alone.iter_mut().for_each(|a| a.restart_measured());
        }
        if it == 19 {
            assert_eq!(image.planes_with_own_counts(), 0, "all pixels alike so far");
        }
    }
    for p in 0..n {
        assert_eq!(image.pixel(p).record(), alone[p], "pixel {p}");
    }
    // Planes 4-13 (iterations 20-29) saw pixel 4 differ and plane 14 (iteration 30) pixel 5.
    assert_eq!(image.planes_with_own_counts(), 11);
    // Set from the records, the planes share their counts again where the pixels agree.
    let mut set = Accum::new(n);
    for (p, r) in alone.iter().enumerate() {
        set.set(p, r);
    }
    set.compact();
    assert_eq!(set.planes_with_own_counts(), 11);
    for p in 0..n {
        assert_eq!(set.pixel(p).record(), alone[p], "pixel {p} set");
    }
    let mut same = Accum::new(n);
    for p in 0..n {
        same.set(p, &alone[0]);
    }
    same.compact();
    assert_eq!(same.planes_with_own_counts(), 0);
}

/// Shards merged pixel by pixel: in order with the same counts everywhere (as a render's
/// shards are) the planes keep their counts shared; with a pixel whose counts differ each
/// pixel takes its own; merged out of order, each takes its own until `compact` finds them
/// equal. Either way every pixel holds what merging its records alone gives.
#[test]
fn merges_keep_counts_shared_where_the_shards_agree() {
    let n = 5;
    let mut rng = Rng::new(6, 0, Purpose::CameraPath, 0);
    // Two shards of iterations 0-19 and 20-39; in `odd`, pixel 3 has NB = 1 in the second.
    let shard = |rng: &mut Rng, its: std::ops::Range<u64>, odd: bool| -> Vec<PixelRecord> {
        (0..n)
            .map(|p| {
                let mut r = PixelRecord::default();
                for it in its.clone() {
                    let e = estimates(rng, odd && p == 3);
                    r.add(it, [e.s; 3], &e);
                }
                r
            })
            .collect()
    };
    let a = shard(&mut rng, 0..20, false);
    let b = shard(&mut rng, 20..40, false);
    let c = shard(&mut rng, 20..40, true);
    let alone = |x: &PixelRecord, y: &PixelRecord| {
        let mut m = Accum::new(1);
        assert!(m.merge(0, x) && m.merge(0, y));
        m.compact();
        m.pixel(0).record()
    };
    // [the second shard, its pixels' order, planes of own counts before and after compact]
    for (second, order, before, after) in [
        (&b, (0..n).collect::<Vec<_>>(), 0, 0),
        (&c, (0..n).collect(), 16, 16),
        (&b, vec![1, 0, 2, 3, 4], 16, 0),
    ] {
        let mut m = Accum::new(n);
        for p in 0..n {
            assert!(m.merge(p, &a[p]));
        }
        for &p in &order {
            assert!(m.merge(p, &second[p]));
        }
        assert_eq!(m.planes_with_own_counts(), before, "order {order:?}");
        m.compact();
        assert_eq!(m.planes_with_own_counts(), after, "order {order:?}");
        for p in 0..n {
            assert_eq!(m.pixel(p).record(), alone(&a[p], &second[p]), "pixel {p}");
        }
    }
}
