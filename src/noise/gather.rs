//! Sparse per-pixel gathering of one iteration's C_ij = E_j + M_ij (noise-model.md §3): the
//! camera pass appends merges, `finish` computes the iteration's estimates.

use super::{tail, IterEstimates};

/// Sparse per-pixel gathering of one iteration's C_ij = E_j + M_ij.
///
/// The camera pass only appends its merges (j, i, y) to one of two lists through a
/// [`MergeSink`], in order of j: merges at a camera path's first diffuse vertex (the
/// pixel's camera paths share their few light paths there) and the others, "scattered"
/// (after a diffuse bounce a vertex lands anywhere, and its light paths are mostly met
/// once in the pixel; a pixel of one camera path sends all its merges there). Which list
/// a merge goes to changes the speed only. `finish` does the bookkeeping, its tables hot
/// in the cache: work O(merges + n), never O(NF).
///
/// - First-vertex merges are grouped per light path through a small open-addressing index
///   (load at most 1/2; a slot holds key and entry, so a probe reads one word; only used
///   slots are cleared). sum_ij M_ij^2 is summed merge by merge, (x + y)^2 = x^2 + 2xy +
///   y^2: y^2 for every merge, 2xy where the entry already holds x of the same (i, j).
/// - Scattered merges: one bit per light path finds those whose light path is met exactly
///   once in the pixel (contributing y^2 to sum_ij M_ij^2 and to sum_i M_i^2, nothing to
///   any grouping); the others join their light path's entry, with the cross term against
///   the first-vertex part of the same M_ij looked up in the first list (a few per pixel).
///
/// Buffers only grow and are filled by index, with their counts kept apart: the loops over
/// merges call nothing (a call in a loop makes the compiler keep its f64 sums in memory,
/// and every merge would then wait for the one before).
#[derive(Default)]
pub struct PixelGather {
    nf: u64,
    n: usize,
    e: Vec<f64>,
    am: Vec<f64>,
    am_even_light: Vec<f64>,
    /// Per camera path: the merge part of q_j = sum_i C_ij^2.
    qm: Vec<f64>,
    first: Vec<Merge>,
    n_first: usize,
    scattered: Vec<Merge>,
    n_scattered: usize,
    /// One per light path grouped through the index: `n_entries` used, room for
    /// index.len() / 2.
    entries: Vec<Entry>,
    n_entries: usize,
    /// (light path << 32) | entry, or EMPTY.
    index: Vec<u64>,
    shift: u32,
    /// One bit per light path; all zero between pixels.
    seen: Vec<u64>,
    /// Scratch of `finish`: light paths met again (repeats possible), their merges.
    again: Vec<u32>,
    repeated: Vec<Merge>,
    /// A signal stopped `finish` partway: its estimates are not the pixel's, and the tables
    /// are cleared.
    abandoned: bool,
}

/// A merge of light path `i` with camera path `j`, luminance `y` (MIS-weighted).
#[derive(Clone, Copy, Debug, Default)]
struct Merge {
    j: u32,
    i: u32,
    y: f32,
}

/// A light path grouped through the index: 32 bytes, half a cache line.
#[derive(Clone, Copy, Default)]
struct Entry {
    /// sum_j M_ij and its sum over even j.
    m: f64,
    m_even: f64,
    /// M_ij of the camera path j = `cur_j`, so far.
    cur: f64,
    cur_j: u32,
    /// Its slot in `index`, to clear it; the top bit: it has first-vertex merges.
    slot: u32,
}

impl Entry {
    /// Add y to M_ij, whose value so far is `cur`; `j_even` = `even_mask(j)`.
    #[inline(always)]
    fn add(&mut self, j: u32, y: f64, cur: f64, j_even: u64) {
        self.m += y;
        self.m_even += f64::from_bits(y.to_bits() & j_even);
        self.cur = cur + y;
        self.cur_j = j;
    }
}

const EMPTY: u64 = u64::MAX;
/// Slots of the index of an empty pixel.
const MIN_INDEX: usize = 1024;
const HAS_FIRST: u32 = 1 << 31;

/// y if `keep`, else 0, without a branch: where it depends on a light path's parity, a
/// branch would be mispredicted every other merge.
#[inline(always)]
fn keep_if(y: f64, keep: bool) -> f64 {
    f64::from_bits(y.to_bits() & (keep as u64).wrapping_neg())
}

/// Light path i's home slot in an index of 2^(32 - shift) slots.
#[inline(always)]
fn home(i: u32, shift: u32) -> usize {
    (i.wrapping_mul(0x9E37_79B1) >> shift) as usize
}

/// All ones if camera path j is even, else zero: selects y for the even camera half.
#[inline(always)]
fn even_mask(j: u32) -> u64 {
    ((j & 1) as u64).wrapping_sub(1)
}

/// Word and mask of light path i's bit.
#[inline(always)]
fn bit_of(i: u32) -> (usize, u64) {
    ((i / 64) as usize, 1 << (i % 64))
}

/// Mark the light paths of scattered merges; list those marked already in `again`.
/// Adds the merges to the per-camera-path sums. Returns the count listed and sum y^2.
#[inline(never)]
fn mark(
    scattered: &[Merge],
    seen: &mut [u64],
    again: &mut [u32],
    am: &mut [f64],
    am_even: &mut [f64],
    qm: &mut [f64],
) -> (usize, f64) {
    let (mut n, mut s, mut run) = (0, 0.0, RunSums::new());
    for m in scattered {
        run.add(m, am, am_even, qm);
        let y = m.y as f64;
        s += y * y;
        run.q += y * y;
        let (w, b) = bit_of(m.i);
        let word = seen[w];
        again[n] = m.i;
        n += (word & b != 0) as usize;
        seen[w] = word | b;
    }
    run.flush(am, am_even, qm);
    (n, s)
}

/// Unmark the scattered merges; those still marked are their light path's only merge
/// (returns their sum y^2), the others are listed in `repeated` (returns their count).
#[inline(never)]
fn sort_out(scattered: &[Merge], seen: &mut [u64], repeated: &mut [Merge]) -> (usize, f64) {
    let (mut n, mut s) = (0, 0.0);
    for m in scattered {
        let (w, b) = bit_of(m.i);
        let word = seen[w];
        let once = word & b != 0;
        let y = m.y as f64;
        s += keep_if(y * y, once);
        seen[w] = word & !b;
        // most are once: a predictable branch beats a store per merge
        if !once {
            repeated[n] = *m;
            n += 1;
        }
    }
    (n, s)
}

/// Grow `v` to at least `len` elements (never shrinks: what lies beyond a count is unused).
fn room<T: Default + Clone>(v: &mut Vec<T>, len: usize) {
    if v.len() < len {
        v.resize(len.next_power_of_two(), T::default());
    }
}

/// Where the camera pass writes one batch of merges: room for a set number of them, filled
/// without a call; the counts are committed when the sink is dropped.
pub struct MergeSink<'a> {
    first: &'a mut [Merge],
    scattered: &'a mut [Merge],
    n_first: usize,
    n_scattered: usize,
    counts: (&'a mut usize, &'a mut usize),
}

impl MergeSink<'_> {
    /// A merge at the camera path's first diffuse vertex (j in nondecreasing order).
    #[inline(always)]
    pub fn first(&mut self, j: u32, i: u32, y: f32) {
        self.first[self.n_first] = Merge { j, i, y };
        self.n_first += 1;
    }
    /// A merge whose light path is probably met only once in the pixel (j in
    /// nondecreasing order). Speed only: the results are those of `first`, up to the order
    /// of additions.
    #[inline(always)]
    pub fn scattered(&mut self, j: u32, i: u32, y: f32) {
        self.scattered[self.n_scattered] = Merge { j, i, y };
        self.n_scattered += 1;
    }
}

impl Drop for MergeSink<'_> {
    fn drop(&mut self) {
        *self.counts.0 += self.n_first;
        *self.counts.1 += self.n_scattered;
    }
}

/// Per-camera-path sums over a run of merges in order of j, kept in registers.
struct RunSums {
    j: u32,
    /// `even_mask(j)`.
    j_even: u64,
    a: f64,
    a_even: f64,
    /// This run's part of q_j = sum_i C_ij^2 (merge parts only).
    q: f64,
}

impl RunSums {
    fn new() -> Self {
        RunSums {
            j: 0,
            j_even: u64::MAX,
            a: 0.0,
            a_even: 0.0,
            q: 0.0,
        }
    }
    #[inline(always)]
    fn add(&mut self, m: &Merge, am: &mut [f64], am_even: &mut [f64], qm: &mut [f64]) {
        if m.j != self.j {
            self.flush(am, am_even, qm);
            self.j = m.j;
            self.j_even = even_mask(m.j);
        }
        let y = m.y as f64;
        self.a += y;
        self.a_even += keep_if(y, m.i.is_multiple_of(2));
    }
    #[inline(always)]
    fn flush(&mut self, am: &mut [f64], am_even: &mut [f64], qm: &mut [f64]) {
        am[self.j as usize] += self.a;
        am_even[self.j as usize] += self.a_even;
        qm[self.j as usize] += self.q;
        (self.a, self.a_even, self.q) = (0.0, 0.0, 0.0);
    }
}

/// The index and entries, borrowed apart from the rest of `PixelGather`.
struct Tables<'a> {
    index: &'a mut [u64],
    shift: u32,
    entries: &'a mut [Entry],
    n_entries: usize,
}

impl Tables<'_> {
    /// The entry of light path i, if it has one; else its empty slot in the index.
    #[inline(always)]
    fn probe(&self, i: u32) -> Result<usize, usize> {
        let mask = self.index.len() - 1;
        let mut h = home(i, self.shift);
        loop {
            let slot = self.index[h];
            if (slot >> 32) as u32 == i {
                return Ok(slot as u32 as usize);
            }
            if slot == EMPTY {
                return Err(h);
            }
            h = (h + 1) & mask;
        }
    }

    /// A new entry for light path i in the empty slot h (there is room).
    #[inline(always)]
    fn insert(&mut self, i: u32, h: usize, flags: u32) -> usize {
        let k = self.n_entries;
        self.index[h] = ((i as u64) << 32) | k as u64;
        self.entries[k] = Entry {
            cur_j: u32::MAX,
            slot: h as u32 | flags,
            ..Entry::default()
        };
        self.n_entries += 1;
        k
    }
}

impl PixelGather {
    /// Bytes this gather has reserved (its tables grow to the largest pixel met).
    pub fn bytes(&self) -> u64 {
        use crate::arch::bytes_of;
        bytes_of(&self.e)
            + bytes_of(&self.am)
            + bytes_of(&self.am_even_light)
            + bytes_of(&self.qm)
            + bytes_of(&self.first)
            + bytes_of(&self.scattered)
            + bytes_of(&self.entries)
            + bytes_of(&self.index)
            + bytes_of(&self.seen)
            + bytes_of(&self.again)
            + bytes_of(&self.repeated)
    }

    pub fn new() -> Self {
        Self::default()
    }

    /// Start a pixel with NF light paths and n camera paths.
    pub fn begin(&mut self, nf: u64, n: usize) {
        assert!(nf < u32::MAX as u64, "light path indices must fit 32 bits");
        assert!(
            n < u32::MAX as usize,
            "camera path indices must fit 32 bits"
        );
        self.nf = nf;
        self.n = n;
        for v in [
            &mut self.e,
            &mut self.am,
            &mut self.am_even_light,
            &mut self.qm,
        ] {
            v.clear();
            v.resize(n.max(1), 0.0);
        }
        if self.index.is_empty() {
            self.reset_index();
        }
        self.n_first = 0;
        self.n_scattered = 0;
        self.n_entries = 0;
        room(&mut self.seen, (nf as usize).div_ceil(64));
    }

    /// Light-path-independent contribution of camera path j (emission seen directly).
    #[inline]
    pub fn emission(&mut self, j: usize, e: f64) {
        self.e[j] += e;
    }

    /// Room for `k` more merges, written through the sink returned.
    pub fn sink(&mut self, k: usize) -> MergeSink<'_> {
        room(&mut self.first, self.n_first + k);
        room(&mut self.scattered, self.n_scattered + k);
        MergeSink {
            first: &mut self.first[self.n_first..self.n_first + k],
            scattered: &mut self.scattered[self.n_scattered..self.n_scattered + k],
            n_first: 0,
            n_scattered: 0,
            counts: (&mut self.n_first, &mut self.n_scattered),
        }
    }

    /// One merge at a first vertex (j in nondecreasing order); `sink` for many.
    pub fn first(&mut self, j: u32, i: u32, y: f32) {
        assert!((j as usize) < self.n, "camera path {j} of {}", self.n);
        self.sink(1).first(j, i, y);
    }

    /// One scattered merge (j in nondecreasing order); `sink` for many.
    pub fn scattered(&mut self, j: u32, i: u32, y: f32) {
        assert!((j as usize) < self.n, "camera path {j} of {}", self.n);
        self.sink(1).scattered(j, i, y);
    }

    #[inline(always)]
    fn tables(&mut self) -> Tables<'_> {
        Tables {
            index: &mut self.index,
            shift: self.shift,
            entries: &mut self.entries,
            n_entries: self.n_entries,
        }
    }

    /// An empty index of MIN_INDEX slots (and room for its entries).
    fn reset_index(&mut self) {
        self.index = vec![EMPTY; MIN_INDEX];
        self.shift = 32 - MIN_INDEX.trailing_zeros();
        room(&mut self.entries, MIN_INDEX / 2);
    }

    /// `finish` stopped by a signal: the caller sees the signal and drops the pixel; the
    /// tables are cleared for whatever pixel comes next on this scratch.
    #[cold]
    fn abandon(&mut self) -> IterEstimates {
        self.abandoned = false;
        self.seen.fill(0);
        self.n_entries = 0;
        self.reset_index();
        IterEstimates::default()
    }

    /// Double the index (and the room for entries).
    #[cold]
    fn grow(&mut self) {
        let size = self.index.len() * 2;
        let old = std::mem::replace(&mut self.index, vec![EMPTY; size]);
        self.shift -= 1;
        let mask = size - 1;
        for en in &mut self.entries[..self.n_entries] {
            let word = old[(en.slot & !HAS_FIRST) as usize];
            let key = (word >> 32) as u32;
            let mut h = home(key, self.shift);
            while self.index[h] != EMPTY {
                h = (h + 1) & mask;
            }
            self.index[h] = word;
            en.slot = (en.slot & HAS_FIRST) | h as u32;
        }
        room(&mut self.entries, size / 2);
    }

    /// Group first-vertex merges from `start` on until all are done (returns their count)
    /// or the index is full (returns where it stopped). Adds to sr and the run's sums.
    /// Not inlined: in `finish` its sums would live across calls and be kept in memory.
    #[inline(never)]
    fn group_first(&mut self, start: usize, sr: &mut f64, run: &mut RunSums) -> usize {
        let mut t = Tables {
            index: &mut self.index,
            shift: self.shift,
            entries: &mut self.entries,
            n_entries: self.n_entries,
        };
        let (seen, am, am_even, qm) = (
            &mut self.seen[..],
            &mut self.am[..],
            &mut self.am_even_light[..],
            &mut self.qm[..],
        );
        let room = t.index.len() / 2;
        let (mut s, mut r) = (*sr, std::mem::replace(run, RunSums::new()));
        let mut done = self.n_first;
        for (p, m) in self.first[start..self.n_first].iter().enumerate() {
            // Millions of merges in one pixel (a radius near the scene's size): a signal is
            // checked every 65536 of them, and the pixel abandoned (`finish`).
            if p & 0xFFFF == 0xFFFF && crate::signal::interrupted().is_some() {
                done = self.n_first;
                self.abandoned = true;
                break;
            }
            let k = match t.probe(m.i) {
                Ok(k) => k,
                Err(_) if t.n_entries == room => {
                    done = start + p;
                    break;
                }
                Err(h) => {
                    let (w, b) = bit_of(m.i);
                    seen[w] |= b;
                    t.insert(m.i, h, HAS_FIRST)
                }
            };
            r.add(m, am, am_even, qm);
            let en = &mut t.entries[k];
            let y = m.y as f64;
            let cur = if en.cur_j == m.j { en.cur } else { 0.0 };
            let d = y * (y + 2.0 * cur);
            s += d;
            r.q += d;
            en.add(m.j, y, cur, r.j_even);
        }
        self.n_entries = t.n_entries;
        (*sr, *run) = (s, r);
        done
    }

    /// Add scattered merge m (its y^2 already in sr) to its light path's entry.
    fn add_repeated(&mut self, m: Merge, sr: &mut f64) {
        if self.n_entries == self.index.len() / 2 {
            self.grow();
        }
        let mut t = self.tables();
        let k = match t.probe(m.i) {
            Ok(k) => k,
            Err(h) => t.insert(m.i, h, 0),
        };
        self.n_entries = t.n_entries;
        let en = self.entries[k];
        let cur = if en.cur_j == m.j {
            en.cur
        } else if en.slot & HAS_FIRST != 0 {
            // M_ij of the first-vertex merges (in order of j)
            let first = &self.first[..self.n_first];
            let start = first.partition_point(|f| f.j < m.j);
            first[start..]
                .iter()
                .take_while(|f| f.j == m.j)
                .filter(|f| f.i == m.i)
                .map(|f| f.y as f64)
                .sum()
        } else {
            0.0
        };
        let y = m.y as f64;
        *sr += 2.0 * cur * y;
        self.qm[m.j as usize] += 2.0 * cur * y;
        self.entries[k].add(m.j, y, cur, even_mask(m.j));
    }

    /// Finish the pixel: the iteration's estimates (noise-model.md §3, sparse form).
    pub fn finish(&mut self) -> IterEstimates {
        // Long: a pixel's moments from its camera paths' merges in one pass (the sums of the
        // U-statistics need each path's values once).
        debug_assert!(self.first[..self.n_first].is_sorted_by_key(|m| m.j));
        debug_assert!(self.scattered[..self.n_scattered].is_sorted_by_key(|m| m.j));
        // sr = sum_ij M_ij^2, sm2 = sum_i M_i^2, sm12 = sum_i M_i^even M_i^odd (camera halves)
        let (mut sr, mut sm2, mut sm12) = (0.0f64, 0.0f64, 0.0f64);
        // First-vertex merges, grouped per light path; each entry marks its light path.
        let mut run = RunSums::new();
        let mut start = 0;
        loop {
            start = self.group_first(start, &mut sr, &mut run);
            if start == self.n_first {
                break;
            }
            self.grow();
        }
        if self.abandoned {
            return self.abandon();
        }
        run.flush(&mut self.am, &mut self.am_even_light, &mut self.qm);
        // Scattered merges: mark their light paths; those marked already are met again.
        let ns = self.n_scattered;
        room(&mut self.again, ns);
        room(&mut self.repeated, ns);
        let scattered = &self.scattered[..ns];
        let (n_again, s) = mark(
            scattered,
            &mut self.seen,
            &mut self.again,
            &mut self.am,
            &mut self.am_even_light,
            &mut self.qm,
        );
        sr += s;
        // Unmark the light paths met again: a scattered merge still marked is then its
        // light path's only merge, which adds y^2 to sm2 and nothing to sm12 (one camera
        // half is empty). The others join their light path's entry, in order of j.
        for &i in &self.again[..n_again] {
            let (w, b) = bit_of(i);
            self.seen[w] &= !b;
        }
        let (n_rep, s) = sort_out(scattered, &mut self.seen, &mut self.repeated);
        sm2 += s;
        if n_rep > 0 {
            for en in &mut self.entries[..self.n_entries] {
                en.cur_j = u32::MAX;
            }
            let repeated = std::mem::take(&mut self.repeated);
            for (k, &m) in repeated[..n_rep].iter().enumerate() {
                // (a signal checked every 65536, as in `group_first`)
                if k & 0xFFFF == 0xFFFF && crate::signal::interrupted().is_some() {
                    self.abandoned = true;
                    break;
                }
                self.add_repeated(m, &mut sr);
            }
            self.repeated = repeated;
            if self.abandoned {
                return self.abandon();
            }
        }
        for en in &self.entries[..self.n_entries] {
            sm2 += en.m * en.m;
            sm12 += en.m_even * (en.m - en.m_even);
            let slot = &mut self.index[(en.slot & !HAS_FIRST) as usize];
            let (w, b) = bit_of((*slot >> 32) as u32);
            self.seen[w] &= !b;
            *slot = EMPTY;
        }
        // One bright pixel can grow the index a hundredfold; do not make the pixels after
        // it probe a table that no longer fits the cache.
        if self.index.len() > 4 * MIN_INDEX && self.index.len() > 8 * self.n_entries {
            self.reset_index();
        }
        let n = self.n;
        let nf = self.nf as f64;
        let nn = n as f64;
        // sq = sum_j q_j, q_j = sum_i C_ij^2; bu_num = sum_j (a_j^2 - q_j), a_j = sum_i C_ij
        let (mut sa, mut sa2, mut sq, mut bs) = (0.0, 0.0, sr, 0.0);
        let (mut e_tot, mut e2, mut e_even, mut sm, mut sm_even_cam, mut sem) =
            (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let nf1 = self.nf.div_ceil(2) as f64;
        let nf2 = (self.nf / 2) as f64;
        let mut camera = tail::Top::default();
        let per_pair = 1.0 / (nf * (nf - 1.0));
        for j in 0..n {
            let (e, am) = (self.e[j], self.am[j]);
            let a = nf * e + am;
            let qe = nf * e * e + 2.0 * e * am;
            sq += qe;
            sa += a;
            sa2 += a * a;
            // Camera path j's summand of B_U, (a_j^2 - q_j) / (NF (NF - 1)).
            camera.add((a * a - (qe + self.qm[j])) * per_pair);
            if self.nf >= 2 {
                let a1 = nf1 * e + self.am_even_light[j];
                let a2 = nf2 * e + (am - self.am_even_light[j]);
                bs += a1 * a2;
            }
            e_tot += e;
            e2 += e * e;
            sm += am;
            sem += e * am;
            if j % 2 == 0 {
                e_even += e;
                sm_even_cam += am;
            }
        }
        let bu_num = sa2 - sq;
        let mut out = IterEstimates {
            s: sa / (nf * nn),
            cm: sq / (nf * nn),
            camera_paths: n as u32,
            ..Default::default()
        };
        if self.nf >= 2 {
            out.camera_top = camera;
            out.b_u = Some(bu_num / (nn * nf * (nf - 1.0)));
            out.b_split = Some(bs / (nf1 * nf2 * nn));
        }
        if n >= 2 {
            let sb2 = nf * e_tot * e_tot + 2.0 * e_tot * sm + sm2;
            let sr_all = nf * e2 + 2.0 * sem + sr;
            out.f_u = Some((sb2 - sr_all) / (nf * nn * (nn - 1.0)));
            let e_odd = e_tot - e_even;
            let cross =
                nf * e_even * e_odd + e_even * (sm - sm_even_cam) + e_odd * sm_even_cam + sm12;
            let (n1, n2) = (n.div_ceil(2) as f64, (n / 2) as f64);
            out.f_split = Some(cross / (nf * n1 * n2));
            if self.nf >= 2 {
                out.l2_u = Some((sa * sa - sa2 - sb2 + sq) / (nf * (nf - 1.0) * nn * (nn - 1.0)));
            }
        }
        out
    }
}
