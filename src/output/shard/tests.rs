use super::*;

#[test]
fn a_record_round_trips_bit_for_bit() {
    let mut a = PixelRecord::default();
    a.core.rgb = [1.5, -0.0, 3.25e-300];
    a.core.total.n = [4.0, 3.0, 2.0, 1.0, 0.0, 4.0];
    a.core.total.x = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9];
    a.blocks[3].n = [1, 1, 1, 0, 0, 1];
    a.blocks[5].n = [3, 2, 1, 1, 0, 3];
    a.blocks[3].x[2] = std::f32::consts::PI;
    a.core.total.d = [0.25, -1e-9];
    a.blocks[3].d = [0.25, -1e-9];
    for x in [5.0, 1.0, 9.0, -2.0] {
        a.core.tails.camera.add(x);
        a.core.tails.interaction[1].add(-x);
    }
    a.core.tails.camera_draws = 7;
    a.core.tails.s_draws = u32::MAX;
    let mut buf = Vec::new();
    encode(a.view(), &mut buf);
    assert_eq!(buf.len(), RECORD_BYTES);
    let b = decode(&buf).unwrap();
    let mut again = Vec::new();
    encode(b.view(), &mut again);
    assert_eq!(buf, again);
    assert_eq!(b.core.tails.camera.values(), [9.0, 5.0, 1.0, -2.0]);
    // A tail list out of order, or a NaN sum, is refused.
    let mut bad = buf.clone();
    let first_top = 3 * 8 + 17 * 8 + BLOCKS * (6 * 4 + 9 * 4 + 2 * 4) + 1;
    bad[first_top..first_top + 4].copy_from_slice(&(-100f32).to_le_bytes());
    assert!(decode(&bad).is_none());
    let mut nan = buf.clone();
    nan[..8].copy_from_slice(&f64::NAN.to_le_bytes());
    assert!(decode(&nan).is_none());
    // So is a negative sum of squared deviations (block 3's ninth sum).
    let mut neg = buf.clone();
    let dev = 3 * 8 + 17 * 8 + 3 * (6 * 4 + 9 * 4 + 2 * 4) + 6 * 4 + 8 * 4;
    neg[dev..dev + 4].copy_from_slice(&(-1f32).to_le_bytes());
    assert!(decode(&neg).is_none());
    // And deviations in a block that holds no measured iteration (block 0, empty).
    let mut stray = buf.clone();
    let dev0 = 3 * 8 + 17 * 8 + 6 * 4 + 8 * 4;
    stray[dev0..dev0 + 4].copy_from_slice(&1f32.to_le_bytes());
    assert!(decode(&stray).is_none());
    // So are counts that do not add up to their total, or a block count above the
    // block's iterations.
    let mut sum = buf.clone();
    sum[3 * 8..3 * 8 + 8].copy_from_slice(&5.0f64.to_le_bytes());
    assert!(decode(&sum).is_none());
    let block3 = 3 * 8 + 17 * 8 + 3 * (6 * 4 + 9 * 4 + 2 * 4);
    let mut over = buf.clone();
    over[block3..block3 + 4].copy_from_slice(&0u32.to_le_bytes());
    assert!(decode(&over).is_none());
    // So is a NaN in a block's sums, or an infinite tail value.
    let block0 = 3 * 8 + 17 * 8 + 6 * 4;
    let mut nan = buf.clone();
    nan[block0..block0 + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    assert!(decode(&nan).is_none());
    // And in the nested-radius sums, of the total or of a block.
    let mut nan = buf.clone();
    nan[3 * 8 + 15 * 8..3 * 8 + 16 * 8].copy_from_slice(&f64::NAN.to_le_bytes());
    assert!(decode(&nan).is_none());
    let block0_d = block0 + 9 * 4;
    let mut nan = buf.clone();
    nan[block0_d..block0_d + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    assert!(decode(&nan).is_none());
    let mut inf = buf.clone();
    inf[first_top..first_top + 4].copy_from_slice(&f32::INFINITY.to_le_bytes());
    assert!(decode(&inf).is_none());
}

#[test]
fn overlapping_or_foreign_shards_are_named() {
    let base = ShardInfo {
        scene: "s.toml".into(),
        scene_fingerprint: "00".into(),
        width: 4,
        height: 4,
        nf: 10,
        nb: 2,
        radius: 0.1,
        diffuse_depth: 1,
        max_length: 8,
        seed: 1,
        estimator: "u".into(),
        integrator: "bdpm".into(),
        components: "thinned".into(),
        stats: true,
        iterations: vec![[0, 4]],
        seconds: 1.0,
        run: String::new(),
    };
    let later = ShardInfo {
        iterations: vec![[4, 8]],
        ..base.clone()
    };
    assert_eq!(base.mismatch("a", &later, "b"), None);
    let overlap = ShardInfo {
        iterations: vec![[3, 5]],
        ..base.clone()
    };
    let m = base.mismatch("a", &overlap, "b").unwrap();
    assert!(m.contains("both hold 3-3"), "{m}");
    let radius = ShardInfo {
        radius: 0.2,
        ..later.clone()
    };
    let m = base.mismatch("a", &radius, "b").unwrap();
    assert!(m.contains("radius 0.2 differs from 0.1 in a"), "{m}");
    // The same contents under another name are the same scene; other contents are not.
    let renamed = ShardInfo {
        scene: "../s.toml".into(),
        ..later.clone()
    };
    assert_eq!(base.mismatch("a", &renamed, "b"), None);
    let other = ShardInfo {
        scene_fingerprint: "01".into(),
        ..later.clone()
    };
    assert!(base
        .mismatch("a", &other, "b")
        .unwrap()
        .contains("scene contents"));
    for (what, o) in [
        (
            "components",
            ShardInfo {
                components: "every".into(),
                ..later.clone()
            },
        ),
        (
            "stats",
            ShardInfo {
                stats: false,
                ..later.clone()
            },
        ),
        (
            "size",
            ShardInfo {
                width: 8,
                scene_fingerprint: "02".into(),
                ..later.clone()
            },
        ),
    ] {
        let m = base.mismatch("a", &o, "b").unwrap();
        assert!(m.contains(what), "{what}: {m}");
    }
    // Headers no render writes.
    for bad in [
        ShardInfo {
            nf: 0,
            ..base.clone()
        },
        ShardInfo {
            radius: -1.0,
            ..base.clone()
        },
        ShardInfo {
            iterations: vec![],
            ..base.clone()
        },
        ShardInfo {
            seconds: f64::NAN,
            ..base.clone()
        },
        ShardInfo {
            iterations: vec![[0, u64::MAX]],
            ..base.clone()
        },
    ] {
        assert!(bad.implausible().is_some(), "{bad:?}");
    }
    assert_eq!(base.implausible(), None);
    let mut all = base.clone();
    all.absorb(&later);
    assert_eq!(all.ranges_text(), "0-7");
    assert_eq!(all.count(), 8);
    all.absorb(&ShardInfo {
        iterations: vec![[12, 16]],
        ..base.clone()
    });
    assert_eq!(all.ranges_text(), "0-7, 12-15");
    assert_eq!(all.count(), 12);
}
