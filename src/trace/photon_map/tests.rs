use super::*;
use crate::rng::{Purpose, Rng};
use crate::trace::light_paths::{Part, Photon};

fn build(paths: &LightPaths, radius: f32) -> PhotonMap {
    let mut map = PhotonMap::default();
    map.rebuild(paths, radius);
    map
}

/// A map of one-segment photons at `positions`, photon i of light path i.
fn map_at(positions: &[Vec3], radius: f32) -> PhotonMap {
    let photons: Vec<Photon> = positions
        .iter()
        .enumerate()
        .map(|(i, &pos)| Photon {
            pos,
            path: i as u32,
            wi: Vec3::Z,
            segments: 1,
            power: Vec3::ONE,
        })
        .collect();
    let n = photons.len() as u64;
    build(&LightPaths::from_photons(photons, Vec::new(), 0, n), radius)
}

/// A random point of the cube of side `side` centred on `c`.
fn near(rng: &mut Rng, c: Vec3, side: f32) -> Vec3 {
    c + (Vec3::new(rng.uniform(), rng.uniform(), rng.uniform()) - 0.5) * side
}

/// The light paths of every photon within r of `p` whose path has at most `budget`
/// segments, one query at a time.
fn query(map: &PhotonMap, p: Vec3, budget: u32) -> Vec<u32> {
    let mut scratch = GatherScratch::default();
    map.gather(
        &[Query {
            pos: p,
            budget,
            slot: 0,
        }],
        &mut scratch,
    );
    scratch
        .hits()
        .iter()
        .map(|h| map.record(h.photon()).path)
        .collect()
}

#[test]
fn query_finds_exactly_the_photons_within_the_radius() {
    // r = 0.03: ~86 candidates per query (the branch-free scan); r = 0.01: ~3 (the
    // branchy one). Path lengths 1..4 against budgets 1..4.
    for (radius, min_hits) in [(0.03f32, 1000), (0.01, 20)] {
        let mut rng = Rng::new(9, 0, Purpose::LightPath, 0);
        // 4999: not a multiple of the four photons of a position block
        let photons: Vec<Photon> = (0..4999)
            .map(|i| Photon {
                pos: Vec3::new(rng.uniform(), rng.uniform(), rng.uniform() * 0.1),
                path: i,
                wi: Vec3::Z,
                segments: 1 + i % 4,
                power: Vec3::ONE,
            })
            .collect();
        let brute = photons.clone();
        let map = build(
            &LightPaths::from_photons(photons, Vec::new(), 0, 5000),
            radius,
        );
        let queries: Vec<Query> = (0..500)
            .map(|i| Query {
                pos: Vec3::new(rng.uniform(), rng.uniform(), rng.uniform() * 0.1),
                budget: 1 + i % 4,
                slot: 0,
            })
            .collect();
        // One batch finds what the queries one at a time find, in the same order.
        let mut batch = GatherScratch::default();
        map.gather(&queries, &mut batch);
        let mut single = GatherScratch::default();
        let mut expected = Vec::new();
        for (i, q) in queries.iter().enumerate() {
            map.gather(std::slice::from_ref(q), &mut single);
            expected.extend(single.hits().iter().map(|h| {
                let (a, b) = h.nested();
                Hit::new(i as u32, h.photon(), a as u32 | (b as u32) << 1)
            }));
        }
        assert!(
            expected.len() > min_hits,
            "r = {radius}: {}",
            expected.len()
        );
        assert_eq!(batch.hits(), expected);
        for &Query { pos: q, budget, .. } in &queries {
            let mut got = query(&map, q, budget);
            got.sort();
            let mut want: Vec<u32> = brute
                .iter()
                .filter(|p| (p.pos - q).length_squared() <= radius * radius && p.segments <= budget)
                .map(|p| p.path)
                .collect();
            want.sort();
            assert_eq!(got, want, "r = {radius}");
        }
        // The nested bits of every hit are the photon's distance tests at r/sqrt2 and r/2
        // (the bias estimate's radii), as the brute force computes them.
        let by_path = |k: u32| &brute[map.record(k).path as usize];
        for h in batch.hits() {
            let q = queries[h.query() as usize].pos;
            let d2 = (by_path(h.photon()).pos - q).length_squared();
            let r2 = radius * radius;
            assert_eq!(
                h.nested(),
                (d2 <= r2 * 0.5, d2 <= r2 * 0.25),
                "r = {radius}"
            );
        }
        let inner = batch.hits().iter().filter(|h| h.nested().1).count();
        assert!(
            inner > 0 && inner < batch.hits().len(),
            "r = {radius}: {inner}"
        );
    }
}

#[test]
fn photons_around_a_cell_corner_are_each_found_once() {
    // Every photon within r of the query, spread over the eight cells (buckets) that
    // meet at a corner, in bucket ranges of all lengths mod 4: a lane of a position
    // block read outside its range would be a photon found twice.
    let radius = 0.05f32;
    let corner = Vec3::new(10.0, 6.0, 4.0) * (2.0 * radius);
    let mut rng = Rng::new(11, 0, Purpose::LightPath, 3);
    for n in [1usize, 5, 13, 37, 101] {
        let at: Vec<Vec3> = (0..n).map(|_| near(&mut rng, corner, radius)).collect();
        let map = map_at(&at, radius);
        for q in [corner, corner + Vec3::splat(0.1 * radius)] {
            let mut got = query(&map, q, 1);
            got.sort();
            assert_eq!(got, (0..n as u32).collect::<Vec<_>>(), "{n} photons");
        }
    }
}

#[test]
fn rows_split_where_the_table_wraps_find_each_photon_once() {
    // A query whose first row starts in the last bucket and goes on in bucket 0, with a
    // photon in each of its two cells, in tables of 4 to 64 buckets (the other photons
    // far away, in cells of their own): both are found, each once.
    let radius = 0.05f32;
    let cell = 2.0 * radius;
    let mut rng = Rng::new(13, 0, Purpose::LightPath, 4);
    for n in [3u32, 4, 7, 8, 15, 16, 33, 64] {
        let mask = n.next_power_of_two() - 1;
        let (y, z) = (-2, 5);
        let x = (-50..50)
            .find(|&x| hash(x, y, z) & mask == mask)
            .expect("some x of the row lands in the last bucket");
        // on the face between cells x and x + 1, r inside cells y and z
        let q = Vec3::new((x + 1) as f32, y as f32, z as f32) * cell
            + Vec3::new(0.0, radius, radius) * 1.01;
        let at: Vec<Vec3> = [-0.5f32, 0.5]
            .iter()
            .map(|&dx| q + Vec3::new(dx * radius, 0.0, 0.0))
            .chain((2..n).map(|i| Vec3::new(40.0 + 3.0 * i as f32, rng.uniform(), 0.0) * cell))
            .collect();
        let map = map_at(&at, radius);
        assert_eq!(map.mask, mask);
        let lo = (q - Vec3::splat(radius)) * map.inv_cell;
        assert_eq!(
            (floor_i32(lo.x), floor_i32(lo.y), floor_i32(lo.z)),
            (x, y, z)
        );
        let mut got = query(&map, q, 1);
        got.sort();
        assert_eq!(
            got,
            vec![0, 1],
            "{n} photons: the two around the wrapped row"
        );
    }
    // Random maps of 2..9 photons around one point, queried all about it: rows that wrap
    // and rows sharing buckets, against the brute-force answer.
    for n in 2..10u32 {
        let centre = Vec3::new(3.0, -2.0, 5.0) * cell;
        let at: Vec<Vec3> = (0..n)
            .map(|_| near(&mut rng, centre, 3.0 * radius))
            .collect();
        let map = map_at(&at, radius);
        for _ in 0..200 {
            let q = near(&mut rng, centre, 3.0 * radius);
            let mut got = query(&map, q, 1);
            got.sort();
            let want: Vec<u32> = (0..n)
                .filter(|&i| (at[i as usize] - q).length_squared() <= radius * radius)
                .collect();
            assert_eq!(got, want, "{n} photons, query at {q}");
        }
    }
}

#[test]
fn floor_matches_the_library_floor() {
    let mut rng = Rng::new(3, 0, Purpose::LightPath, 1);
    for k in -300..300 {
        for x in [
            k as f32,
            k as f32 + 0.5,
            k as f32 - 1e-3,
            (rng.uniform() - 0.5) * 4e4,
        ] {
            assert_eq!(floor_i32(x), x.floor() as i32, "x = {x}");
        }
    }
    assert_eq!(floor_i32(-0.0), 0);
}

#[test]
fn the_parallel_sort_orders_photons_as_one_stable_counting_sort() {
    // Photons in parts of uneven sizes (every third one empty), clustered so that
    // buckets hold several photons of several parts; from none and a single photon (one
    // group of fewer than 64 buckets) to tens of thousands (many groups), the map reused
    // from a larger build each time.
    let mut rng = Rng::new(11, 0, Purpose::LightPath, 7);
    let mut map = PhotonMap::default();
    for n in [
        20_000usize,
        0,
        1,
        2,
        5,
        17,
        33,
        63,
        64,
        65,
        700,
        5000,
        33_000,
    ] {
        let radius = 0.01;
        let mut parts: Vec<Part> = vec![Part::default()];
        let mut left = n;
        while left > 0 {
            let len = if parts.len().is_multiple_of(3) {
                0
            } else {
                ((rng.uniform() * 3000.0) as usize).min(left)
            };
            let photons: Vec<Photon> = (0..len)
                .map(|i| Photon {
                    pos: Vec3::new(rng.uniform(), rng.uniform(), 0.5 * rng.uniform()) * 0.3,
                    path: (n - left + i) as u32,
                    wi: Vec3::Z,
                    segments: 1,
                    power: Vec3::ONE,
                })
                .collect();
            left -= len;
            let mut part = Part::default();
            for p in &photons {
                part.push(p, &[]);
            }
            parts.push(part);
        }
        let paths = LightPaths {
            parts,
            stride: 0,
            paths: n as u64,
        };
        map.rebuild(&paths, radius);
        // the serial statement: each photon's bucket, then a stable sort by bucket
        let size = n.next_power_of_two();
        let inv_cell = 1.0 / (2.0 * radius);
        let cell = |p: Vec3| {
            let c = p * inv_cell;
            hash(floor_i32(c.x), floor_i32(c.y), floor_i32(c.z)) & (size as u32 - 1)
        };
        let mut all: Vec<(u32, u32)> = paths
            .parts
            .iter()
            .flat_map(|p| (0..p.len()).map(|i| (cell(p.pos[i].truncate()), p.recs[i].path)))
            .collect();
        all.sort_by_key(|&(b, _)| b);
        let got = (0..n as u32).map(|k| map.record(k).path);
        assert!(
            all.iter().map(|&(_, path)| path).eq(got),
            "n = {n}: photons out of order"
        );
        for b in 0..size {
            let (s, e) = (map.starts[b] as usize, map.starts[b + 1] as usize);
            assert!(s <= e && e <= n, "n = {n}, bucket {b}: {s}..{e}");
            assert!(
                all[s..e].iter().all(|&(c, _)| c == b as u32),
                "n = {n}, bucket {b}"
            );
            let occupied = (map.occupied[b / 64] >> (b % 64)) & 1 == 1;
            assert_eq!(occupied, e > s, "n = {n}, bucket {b}");
        }
        assert_eq!(map.starts[0], 0);
        assert_eq!(map.starts[size] as usize, n);
    }
}

#[test]
fn every_mis_slot_reads_the_photons_own_partial_sum() {
    let mut rng = Rng::new(5, 0, Purpose::LightPath, 2);
    for stride in [1usize, 3, 9, 14] {
        // over two chunks of the build's parallel gather, the last block not full
        let n = 2 * 8192 + 4001;
        let photons: Vec<Photon> = (0..n)
            .map(|i| Photon {
                pos: Vec3::new(rng.uniform(), rng.uniform(), rng.uniform()),
                path: i,
                wi: Vec3::Z,
                segments: 1 + i % 4,
                power: Vec3::ONE,
            })
            .collect();
        let mis: Vec<f32> = (0..n as usize * stride).map(|_| rng.uniform()).collect();
        let map = build(
            &LightPaths::from_photons(photons, mis.clone(), stride, n as u64),
            0.05,
        );
        assert_eq!(map.stride(), stride);
        for k in 0..n {
            let i = map.record(k).path as usize;
            let partial = &mis[i * stride..(i + 1) * stride];
            for depth in 0..stride as u32 + 2 {
                for m in 1..=depth + 1 {
                    let slot = crate::trace::mis::light_slot(m, depth, stride);
                    assert_eq!(
                        map.light_sum(k, slot),
                        crate::trace::mis::light_sum(partial, m, depth),
                        "stride {stride}, slot {slot}"
                    );
                }
            }
        }
    }
}
