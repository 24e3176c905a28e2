//! The photon map: a hash grid with cells 2r wide, built by counting sort, queried over
//! the 2x2x2 cells that a sphere of radius r can touch (as SmallVCM's hashgrid does, but
//! visiting each hash bucket once, so a bucket two cells share is not counted twice).
//!
//! Cell (x, y, z) goes to bucket (h(y, z) + x) mod the table's size: the cells x and x + 1
//! of a row are neighbouring buckets, so the photons of both are one range of the sorted
//! photons, and a query reads at most four ranges where it would read eight (five where the
//! table wraps between a row's two cells; merging is bound by the latency of those reads).

use crate::arch::{prefetch, resize_huge};
use crate::trace::light_paths::{LightPaths, MergeRecord, MIS_INLINE};
use glam::{Vec3, Vec4};
use rayon::prelude::*;

/// One merge query: a camera vertex looking for photons.
#[derive(Clone, Copy, Debug)]
pub struct Query {
    pub pos: Vec3,
    /// The most segments a light path may have to merge here (max length less the camera's).
    pub budget: u32,
    /// Which of the light path's MIS partial sums this camera vertex reads.
    pub slot: u32,
}

#[derive(Default)]
pub struct PhotonMap {
    inv_cell: f32,
    radius: f32,
    r2: f32,
    mask: u32,
    /// Bucket b holds photons[starts[b]..starts[b + 1]].
    starts: Vec<u32>,
    /// One bit per bucket: occupied. Small enough for the cache, it spares the query the
    /// memory read of an empty bucket (most of the 8 for photons on a wall).
    occupied: Vec<u64>,
    /// Positions and the light path's segments alone, four photons to a 64-byte block
    /// (`PosBlock`): all the distance and budget tests read (the hot loop of merging), four
    /// photons at a time.
    pos: Vec<PosBlock>,
    /// What a merge reads of a photon that passed them: one 64-byte record, a cache line,
    /// holding up to `MIS_INLINE` of its MIS partial sums.
    recs: Vec<MergeRecord>,
    /// The MIS partial sums that do not fit the record (slots 1..=`extra`), `extra` per
    /// photon; none where stride <= `MIS_INLINE`.
    mis_extra: Vec<f32>,
    stride: usize,
    /// stride - MIS_INLINE, or 0.
    extra: usize,
    /// Build scratch, kept for the next build: each photon's bucket, the photons grouped
    /// by the high bits of their bucket, and the photons in bucket order.
    buckets: Vec<u32>,
    keyed: Vec<u64>,
    order: Vec<u64>,
}

/// Four consecutive photons (in bucket order) as the distance tests read them: one lane
/// each, a cache line in all. Lanes past the last photon are never used (masked).
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(64))]
struct PosBlock {
    x: Vec4,
    y: Vec4,
    z: Vec4,
    /// Segments of the photon's light path, as f32 (exact: they are small integers).
    segments: Vec4,
}

impl PosBlock {
    /// Bit l set if photon l of the block is within r (r2 = r^2) of (px, py, pz) and its
    /// light path has at most `budget` segments; bit 4 + l if it is also within r/sqrt2, bit
    /// 8 + l within r/2 (the nested radii, `Hit::nested`). The same arithmetic as
    /// `(pos - p).length_squared() <= r2` photon by photon, lane by lane.
    #[inline(always)]
    fn pass(&self, px: Vec4, py: Vec4, pz: Vec4, r2: Vec4, budget: Vec4) -> u32 {
        let (dx, dy, dz) = (self.x - px, self.y - py, self.z - pz);
        let d2 = dx * dx + dy * dy + dz * dz;
        let ok = self.segments.cmple(budget);
        (d2.cmple(r2) & ok).bitmask()
            | ((d2.cmple(r2 * 0.5) & ok).bitmask() << 4)
            | ((d2.cmple(r2 * 0.25) & ok).bitmask() << 8)
    }
}

/// The blocks holding photons [s, e) (s < e): first and last, and the masks of the lanes
/// inside the range in the first and in the last.
#[inline(always)]
fn blocks_of(s: u32, e: u32) -> (u32, u32, u32, u32) {
    let (first, last) = (s / 4, (e - 1) / 4);
    (
        first,
        last,
        (0xF << (s % 4)) & 0xF,
        (1 << (e - 4 * last)) - 1,
    )
}

const HASH_Y: u32 = 19_349_663;
const HASH_Z: u32 = 83_492_791;

/// The bucket of cell (x, y, z) before the mask: its row's hash, plus x.
#[inline]
fn hash(x: i32, y: i32, z: i32) -> u32 {
    ((y as u32).wrapping_mul(HASH_Y) ^ (z as u32).wrapping_mul(HASH_Z)).wrapping_add(x as u32)
}

impl PhotonMap {
    /// Build anew from `paths`, reusing this map's memory (an iteration's map is tens of
    /// megabytes: fresh pages would cost their faults and zeroing every iteration).
    pub fn rebuild(&mut self, paths: &LightPaths, radius: f32) {
        // Long: the photon map's build (hash, count, prefix sums, scatter, the MIS side tables)
        // in one function: its phases reuse each other's buffers and are timed as one phase of
        // the iteration.
        let n = paths.len();
        let size = n.max(1).next_power_of_two() as u32;
        let mask = size - 1;
        let inv_cell = 1.0 / (2.0 * radius);
        let cell_of = |p: Vec3| {
            let c = p * inv_cell;
            hash(floor_i32(c.x), floor_i32(c.y), floor_i32(c.z)) & mask
        };
        // A counting sort of the photons by bucket in two stable passes, both in parallel
        // (the same order as one serial pass: within a bucket, photons in their order). The
        // buckets are taken in (at most 256) `groups` of 2^shift consecutive ones, at least
        // 64 (a word of occupancy bits); at 2^20 buckets a group's starts take 16 KiB and
        // stay in the cache while its photons are placed.
        let lb = size.trailing_zeros();
        let shift = (lb.saturating_sub(8)).max(6).min(lb);
        let (per_group, groups) = (1usize << shift, (size >> shift) as usize);
        // Pass 1, part by part: each photon's bucket, and how many of the part's photons
        // fall in each group. (Buffers are resized, not cleared: every element is
        // overwritten, and only growth is zero-filled.)
        let buckets = &mut self.buckets;
        resize_huge(buckets, n, 0);
        let mut slices = Vec::with_capacity(paths.parts.len());
        let mut tail = &mut buckets[..];
        for part in &paths.parts {
            let (head, rest) = tail.split_at_mut(part.len());
            slices.push(head);
            tail = rest;
        }
        let counts: Vec<Vec<u32>> = slices
            .into_par_iter()
            .zip(paths.parts.par_iter())
            .map(|(out, part)| {
                let mut count = vec![0u32; groups];
                for (o, p) in out.iter_mut().zip(&part.pos) {
                    *o = cell_of(p.truncate());
                    count[(*o >> shift) as usize] += 1;
                }
                count
            })
            .collect();
        // Pass 1, continued: each photon, as (index << 32) | bucket, placed in its group
        // (groups in order; within one, the parts in order): a part has a slice per group.
        let keyed = &mut self.keyed;
        resize_huge(keyed, n, 0);
        let mut group_start = Vec::with_capacity(groups + 1);
        let mut per_part: Vec<Vec<&mut [u64]>> = (0..paths.parts.len())
            .map(|_| Vec::with_capacity(groups))
            .collect();
        let mut tail = &mut keyed[..];
        let mut at = 0;
        for g in 0..groups {
            group_start.push(at);
            for (c, count) in counts.iter().enumerate() {
                let (head, rest) = tail.split_at_mut(count[g] as usize);
                per_part[c].push(head);
                tail = rest;
                at += count[g] as usize;
            }
        }
        group_start.push(at);
        let part_start: Vec<usize> = paths
            .parts
            .iter()
            .scan(0, |s, p| {
                let first = *s;
                *s += p.len();
                Some(first)
            })
            .collect();
        per_part
            .into_par_iter()
            .enumerate()
            .for_each(|(c, mut outs)| {
                let first = part_start[c];
                let mut cursor = vec![0usize; groups];
                let len = paths.parts[c].len();
                for (i, &b) in self.buckets[first..first + len].iter().enumerate() {
                    let g = (b >> shift) as usize;
                    outs[g][cursor[g]] = (((first + i) as u64) << 32) | b as u64;
                    cursor[g] += 1;
                }
            });
        // Pass 2, group by group: the group's bucket starts, occupancy bits, and its photons
        // in bucket order, as (part << 32) | index in the part.
        let (starts, occupied, order) = (&mut self.starts, &mut self.occupied, &mut self.order);
        resize_huge(starts, size as usize + 1, 0);
        starts[size as usize] = n as u32;
        occupied.clear();
        occupied.resize((size as usize).div_ceil(64), 0);
        resize_huge(order, n, 0);
        let mut order_parts = Vec::with_capacity(groups);
        let mut tail = &mut order[..];
        for g in 0..groups {
            let (head, rest) = tail.split_at_mut(group_start[g + 1] - group_start[g]);
            order_parts.push(head);
            tail = rest;
        }
        let keyed = &self.keyed[..];
        starts[..size as usize]
            .par_chunks_mut(per_group)
            .zip(occupied.par_chunks_mut(per_group.div_ceil(64)))
            .zip(order_parts)
            .enumerate()
            .for_each_init(
                || vec![0u32; per_group],
                |fill, (g, ((starts, occupied), order))| {
                    let (lo, hi) = (group_start[g], group_start[g + 1]);
                    let low = per_group as u32 - 1;
                    starts.fill(0);
                    for &e in &keyed[lo..hi] {
                        starts[(e as u32 & low) as usize] += 1;
                    }
                    let mut sum = lo as u32;
                    for (k, (s, f)) in starts.iter_mut().zip(fill.iter_mut()).enumerate() {
                        let count = *s;
                        occupied[k / 64] |= ((count > 0) as u64) << (k % 64);
                        (*s, *f) = (sum, sum - lo as u32);
                        sum += count;
                    }
                    // a group's photons come in increasing index: their parts, by a cursor
                    let mut part = 0;
                    for &e in &keyed[lo..hi] {
                        let j = (e >> 32) as usize;
                        while part + 1 < part_start.len() && part_start[part + 1] <= j {
                            part += 1;
                        }
                        let k = (e as u32 & low) as usize;
                        order[fill[k] as usize] =
                            ((part as u64) << 32) | (j - part_start[part]) as u64;
                        fill[k] += 1;
                    }
                },
            );
        let stride = paths.stride;
        // The photons' data in bucket order: a random gather, in parallel chunks, its reads
        // prefetched a few photons ahead.
        let extra = stride.saturating_sub(MIS_INLINE);
        let (pos, recs, mis_extra) = (&mut self.pos, &mut self.recs, &mut self.mis_extra);
        resize_huge(pos, n.div_ceil(4), PosBlock::default());
        resize_huge(recs, n, MergeRecord::default());
        resize_huge(mis_extra, n * extra, 0.0);
        const CHUNK: usize = 8192;
        const AHEAD: usize = 16;
        let part = |id: u64| {
            (
                &paths.parts[(id >> 32) as usize],
                (id & 0xffff_ffff) as usize,
            )
        };
        let order = &self.order[..];
        let fill_chunk =
            |c: usize, pos: &mut [PosBlock], recs: &mut [MergeRecord], out: &mut [f32]| {
                let ids = &order[c * CHUNK..c * CHUNK + recs.len()];
                for (o, &id) in ids.iter().enumerate() {
                    if let Some(&a) = ids.get(o + AHEAD) {
                        let (p, i) = part(a);
                        prefetch(&p.recs[i]);
                        prefetch(&p.pos[i]);
                    }
                    let (p, i) = part(id);
                    let q = p.pos[i];
                    let b = &mut pos[o / 4];
                    let l = o % 4;
                    (b.x[l], b.y[l], b.z[l], b.segments[l]) = (q.x, q.y, q.z, q.w);
                    recs[o] = p.recs[i];
                    let from = &p.mis_extra[i * extra..(i + 1) * extra];
                    for (d, s) in out[o * extra..(o + 1) * extra].iter_mut().zip(from) {
                        *d = *s;
                    }
                }
            };
        let chunks = pos
            .par_chunks_mut(CHUNK / 4)
            .zip(recs.par_chunks_mut(CHUNK));
        if extra > 0 {
            chunks
                .zip(mis_extra.par_chunks_mut(CHUNK * extra))
                .enumerate()
                .for_each(|(c, ((p, r), m))| fill_chunk(c, p, r, m));
        } else {
            chunks
                .enumerate()
                .for_each(|(c, (p, r))| fill_chunk(c, p, r, &mut []));
        }
        self.inv_cell = inv_cell;
        self.radius = radius;
        self.r2 = radius * radius;
        self.mask = mask;
        self.stride = stride;
        self.extra = extra;
    }

    pub fn radius(&self) -> f32 {
        self.radius
    }

    /// Number of MIS partial sums per photon (`mis::light_slot` indexes them).
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// The photon with map index `k`.
    #[inline]
    pub fn record(&self, k: u32) -> &MergeRecord {
        &self.recs[k as usize]
    }

    /// Light-side MIS sum of photon `k` for `slot` = `mis::light_slot(..)`.
    #[inline]
    pub fn light_sum(&self, k: u32, slot: u32) -> f32 {
        let (k, slot) = (k as usize, slot as usize);
        debug_assert!(
            slot <= self.stride,
            "slot {slot} past the stride {}",
            self.stride
        );
        if slot == 0 {
            0.0
        } else if slot > self.extra {
            self.recs[k].inline_sum(slot - self.extra - 1)
        } else {
            self.mis_extra[k * self.extra + slot - 1]
        }
    }

    /// The occupied buckets a sphere of radius r around `p` can touch, each once, as ranges
    /// of buckets `(tag, first, end)` written to `out[n..]` (their first bucket's start
    /// prefetched); returns the new n. `out` has room for 8 past n.
    ///
    /// Without a branch on the occupancy (half the 8 cells of a query on a wall are empty,
    /// at random: a branch would be mispredicted about four times a query). Two cells of a
    /// query sharing a bucket (a hash collision) visit it once: the later one is dropped.
    /// The two cells of a row (x0 and x0 + 1) are neighbouring buckets, one range where both
    /// are kept; two where the table wraps between them.
    #[inline(always)]
    fn push_buckets(&self, p: Vec3, tag: u32, out: &mut [(u32, u32, u32)], n: usize) -> usize {
        let lo = (p - Vec3::splat(self.radius)) * self.inv_cell;
        let (x0, y0, z0) = (floor_i32(lo.x), floor_i32(lo.y), floor_i32(lo.z));
        // cell k: x0 + (k & 1), y0 + (k >> 1 & 1), z0 + (k >> 2), in the build's buckets
        let b: [u32; 8] = std::array::from_fn(|k| {
            let d = |bit: usize| ((k >> bit) & 1) as i32;
            hash(
                x0.wrapping_add(d(0)),
                y0.wrapping_add(d(1)),
                z0.wrapping_add(d(2)),
            ) & self.mask
        });
        let mut keep = [false; 8];
        for k in 0..8 {
            let bk = b[k];
            let mut kk = (self.occupied[(bk >> 6) as usize] >> (bk & 63)) & 1 != 0;
            for &bj in &b[..k] {
                kk &= bj != bk;
            }
            keep[k] = kk;
        }
        let w: &mut [(u32, u32, u32); 8] = (&mut out[n..n + 8]).try_into().unwrap();
        let mut c = 0;
        for row in 0..4 {
            let (b0, b1) = (b[2 * row], b[2 * row + 1]);
            let (k0, k1) = (keep[2 * row], keep[2 * row + 1]);
            // b1 is b0 + 1 but where the table wraps (b0 the last bucket, b1 bucket 0)
            let joined = k0 & k1 & (b1 == b0 + 1);
            let first = if k0 { b0 } else { b1 };
            let end = first + 1 + joined as u32;
            let any = k0 | k1;
            // an empty row's start is not read: prefetch a line in cache instead
            prefetch(&self.starts[if any { first as usize } else { 0 }]);
            w[c] = (tag, first, end);
            c += any as usize;
            // the second cell of a wrapped row, on its own
            w[c] = (tag, b1, b1 + 1);
            c += (k0 & k1 & !joined) as usize;
        }
        n + c
    }

    /// For every query, the photons within r whose light path
    /// has at most `budget` segments, as `scratch.hits()`: in order of query, then bucket,
    /// then photon — the order a query-at-a-time loop visits them.
    ///
    /// Merging is bound by memory latency, so the work goes in passes over all queries:
    /// first every bucket range (independent reads that overlap), then every distance
    /// test (prefetching each hit's photon record and MIS sums), and the caller's pass over
    /// the hits finds those in cache.
    pub fn gather(&self, queries: &[Query], scratch: &mut GatherScratch) {
        #[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
        if crate::arch::fast() {
            // SAFETY: the processor has the twin's features, checked just above.
            return unsafe { self.gather_fast(queries, scratch) };
        }
        self.gather_any(queries, scratch)
    }

    /// `gather_any` compiled for `arch::fast`. Safety: only where it is true.
    #[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
    #[target_feature(enable = "avx2,bmi1,bmi2,lzcnt,popcnt")]
    unsafe fn gather_fast(&self, queries: &[Query], scratch: &mut GatherScratch) {
        self.gather_any(queries, scratch)
    }

    /// `gather` in the baseline code, on any processor.
    #[inline(always)]
    pub(crate) fn gather_any(&self, queries: &[Query], scratch: &mut GatherScratch) {
        assert!(
            queries.len() <= QUERY_MASK as usize,
            "too many queries for a hit's bits"
        );
        scratch.n_hits = 0;
        if self.recs.is_empty() {
            return;
        }
        let room = 8 * queries.len();
        if scratch.buckets.len() < room {
            scratch.buckets.resize(room, (0, 0, 0));
        }
        let mut n = 0;
        for (q, &Query { pos: p, .. }) in queries.iter().enumerate() {
            n = self.push_buckets(p, q as u32, &mut scratch.buckets, n);
        }
        scratch.ranges.clear();
        // lanes scanned: whole blocks of four, those outside a range masked
        let mut lanes_scanned = 0;
        for &(q, first, end) in &scratch.buckets[..n] {
            let (s, e) = (self.starts[first as usize], self.starts[end as usize]);
            // a row's range often spans more than a line: its first and last ones
            prefetch(&self.pos[s as usize / 4]);
            prefetch(&self.pos[(e as usize - 1) / 4]);
            scratch.ranges.push((q, s, e));
            lanes_scanned += 4 * ((e as usize).div_ceil(4) - s as usize / 4);
        }
        if scratch.hits.len() < lanes_scanned {
            scratch.hits.resize(lanes_scanned, Hit(0));
        }
        // a slice, not the Vec: its pointer and length then stay in registers
        let buf = &mut scratch.hits[..lanes_scanned];
        let mut len = 0;
        if lanes_scanned > DENSE * queries.len() {
            // Many candidates per query (a fifth of them hits): a branch on the tests would
            // be mispredicted every few blocks, so write every lane, advance over those that
            // pass — and prefetch after.
            for &(q, s, e) in &scratch.ranges {
                let Query { pos: p, budget, .. } = queries[q as usize];
                self.scan(p, budget, s, e, |t, m| {
                    // one bounds check for the four (each index below is provably < 4)
                    let w: &mut [Hit; 4] = (&mut buf[len..len + 4]).try_into().unwrap();
                    let (b0, b1, b2) = (m & 1, (m >> 1) & 1, (m >> 2) & 1);
                    let hit = Hit::new(q, t, 0).0;
                    let lane = |l: u64| hit + (l << 32) + (Hit::nested_bits(m, l as u32) << 30);
                    w[0] = Hit(lane(0));
                    w[b0 as usize] = Hit(lane(1));
                    w[(b0 + b1) as usize] = Hit(lane(2));
                    w[(b0 + b1 + b2) as usize] = Hit(lane(3));
                    len += (b0 + b1 + b2 + ((m >> 3) & 1)) as usize; // no popcnt in the baseline
                });
            }
            for h in &buf[..len] {
                self.prefetch_hit(h.photon(), queries[h.query() as usize].slot);
            }
        } else {
            // Few: a branch on the block's mask predicts well (mostly none pass); prefetch
            // as hits come.
            for &(q, s, e) in &scratch.ranges {
                let Query {
                    pos: p,
                    budget,
                    slot,
                } = queries[q as usize];
                self.scan(p, budget, s, e, |t, all| {
                    let mut m = all & 0xF;
                    while m != 0 {
                        let l = m.trailing_zeros();
                        self.prefetch_hit(t + l, slot);
                        buf[len] = Hit::new(q, t + l, Hit::nested_bits(all, l) as u32);
                        len += 1;
                        m &= m - 1;
                    }
                });
            }
        }
        scratch.n_hits = len;
    }

    /// Test photons [s, e) against a query at p with a path-length budget, a block of four
    /// at a time: `f(t, m)` for the block starting at photon t, bit l of m set if photon
    /// t + l is in the range and passes, bits 4 + l and 8 + l if it is within the nested
    /// radii too (`PosBlock::pass`).
    #[inline(always)]
    fn scan(&self, p: Vec3, budget: u32, s: u32, e: u32, mut f: impl FnMut(u32, u32)) {
        let (px, py, pz) = (Vec4::splat(p.x), Vec4::splat(p.y), Vec4::splat(p.z));
        let (r2, budget) = (Vec4::splat(self.r2), Vec4::splat(budget as f32));
        let (first, last, mut allow, tail) = blocks_of(s, e);
        for blk in first..=last {
            if blk == last {
                allow &= tail;
            }
            f(
                4 * blk,
                self.pos[blk as usize].pass(px, py, pz, r2, budget) & (allow * 0x111),
            );
            allow = 0xF;
        }
    }

    /// Prefetch what merging reads of photon `k` found by a query with MIS `slot`.
    #[inline(always)]
    fn prefetch_hit(&self, k: u32, slot: u32) {
        prefetch(&self.recs[k as usize]);
        let slot = slot as usize;
        if slot > 0 && slot <= self.extra {
            prefetch(&self.mis_extra[k as usize * self.extra + slot - 1]);
        }
    }
}

/// Lanes scanned per query (candidates, rounded out to whole blocks of four) above which
/// `gather` writes its hits without a branch.
const DENSE: usize = 48;

/// A photon found by a query: photon << 32 | nested << 30 | query, written with one store.
/// `nested`: bit 0 if the photon is within r/sqrt2 of the query, bit 1 within r/2.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Hit(u64);

impl Hit {
    #[inline(always)]
    fn new(query: u32, photon: u32, nested: u32) -> Hit {
        Hit(((photon as u64) << 32) | ((nested as u64) << 30) | query as u64)
    }
    /// The nested bits of lane l of a block's mask (`PosBlock::pass`).
    #[inline(always)]
    fn nested_bits(m: u32, l: u32) -> u64 {
        (((m >> (4 + l)) & 1) | (((m >> (8 + l)) & 1) << 1)) as u64
    }
    /// Index of the query in the batch.
    #[inline(always)]
    pub fn query(self) -> u32 {
        self.0 as u32 & QUERY_MASK
    }
    /// Index of the photon in the map (`PhotonMap::record`).
    #[inline(always)]
    pub fn photon(self) -> u32 {
        (self.0 >> 32) as u32
    }
    /// Whether the photon lies within r/sqrt2 and within r/2 of the query.
    #[inline(always)]
    pub fn nested(self) -> (bool, bool) {
        ((self.0 >> 30) & 1 != 0, (self.0 >> 31) & 1 != 0)
    }
}

/// The bits of a hit that hold its query: at most 2^30 queries a call.
const QUERY_MASK: u32 = (1 << 30) - 1;

/// Reusable buffers of `PhotonMap::gather`.
#[derive(Default)]
pub struct GatherScratch {
    buckets: Vec<(u32, u32, u32)>,
    ranges: Vec<(u32, u32, u32)>,
    /// Every photon found in `hits[..n_hits]`; the rest is room for the branch-free writes.
    hits: Vec<Hit>,
    n_hits: usize,
}

impl GatherScratch {
    /// Bytes reserved.
    pub fn bytes(&self) -> u64 {
        use crate::arch::bytes_of;
        bytes_of(&self.buckets) + bytes_of(&self.ranges) + bytes_of(&self.hits)
    }

    /// The photons the last `gather` found.
    pub fn hits(&self) -> &[Hit] {
        &self.hits[..self.n_hits]
    }
}

/// floor(x) as an integer without a call to libm (x86-64's baseline has no rounding
/// instruction); exact for |x| < 2^31, which scene coordinates over 2r always are.
#[inline(always)]
fn floor_i32(x: f32) -> i32 {
    let i = x as i32;
    i - (x < i as f32) as i32
}

#[cfg(test)]
mod tests;
