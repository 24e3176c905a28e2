//! The three-term noise law of BDPM, per pixel (`docs/noise-model.md` is the contract).
//!
//! One iteration gives pixel p a matrix C_ij (light path i, camera path j), luminance only.
//! `PixelGather` receives the merges of one pixel sparsely — light paths that never touched
//! the pixel are accounted for in closed form — and `IterEstimates` holds that iteration's
//! unbiased estimates of L, Cm = <<C^2>>, B = <<C>_F^2>_B, F = <<C>_B^2>_F and L^2. The
//! accumulator averages them over iterations; the law
//!     sigma^2 = alpha/(NF n) + beta/n + phi/NF,
//!     alpha = Cm - B - F + L^2, beta = B - L^2, phi = F - L^2,
//! predicts the noise at any counts, and its Fig. 3 form gives the interaction, camera and
//! light terms shown and exported.

/// Which estimator of B and F the derived quantities use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Estimator {
    /// All-pairs U-statistics (default; never noisier than the split).
    #[default]
    U,
    /// The paper's odd/even split.
    Split,
}

/// One iteration's estimates for one pixel. `None`: not estimable at these counts.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct IterEstimates {
    pub s: f64,
    pub cm: f64,
    pub b_u: Option<f64>,
    pub f_u: Option<f64>,
    pub l2_u: Option<f64>,
    pub b_split: Option<f64>,
    pub f_split: Option<f64>,
    /// The largest per-camera-path summands of B_U (its tail; empty where NF < 2), of
    /// `camera_paths`.
    pub camera_top: tail::Top,
    pub camera_paths: u32,
}

/// Estimates computed directly from a dense matrix `c[i][j]` (NF rows, n columns):
/// the definitions of noise-model.md §3, used to test the sparse path.
pub fn estimates_dense(c: &[Vec<f64>]) -> IterEstimates {
    let nf = c.len();
    let n = c[0].len();
    let (nff, nn) = (nf as f64, n as f64);
    let a: Vec<f64> = (0..n).map(|j| (0..nf).map(|i| c[i][j]).sum()).collect();
    let q: Vec<f64> = (0..n)
        .map(|j| (0..nf).map(|i| c[i][j] * c[i][j]).sum())
        .collect();
    let b: Vec<f64> = (0..nf).map(|i| c[i].iter().sum()).collect();
    let r: Vec<f64> = (0..nf).map(|i| c[i].iter().map(|x| x * x).sum()).collect();
    let sa: f64 = a.iter().sum();
    let sq: f64 = q.iter().sum();
    let mut e = IterEstimates {
        s: sa / (nff * nn),
        cm: sq / (nff * nn),
        camera_paths: n as u32,
        ..Default::default()
    };
    if nf >= 2 {
        e.b_u = Some((0..n).map(|j| a[j] * a[j] - q[j]).sum::<f64>() / (nn * nff * (nff - 1.0)));
        for j in 0..n {
            e.camera_top.add((a[j] * a[j] - q[j]) / (nff * (nff - 1.0)));
        }
        let (nf1, nf2) = (nf.div_ceil(2) as f64, (nf / 2) as f64);
        e.b_split = Some(
            (0..n)
                .map(|j| {
                    let even: f64 = (0..nf).step_by(2).map(|i| c[i][j]).sum();
                    let odd: f64 = (1..nf).step_by(2).map(|i| c[i][j]).sum();
                    (even / nf1) * (odd / nf2)
                })
                .sum::<f64>()
                / nn,
        );
    }
    if n >= 2 {
        e.f_u = Some((0..nf).map(|i| b[i] * b[i] - r[i]).sum::<f64>() / (nff * nn * (nn - 1.0)));
        let (n1, n2) = (n.div_ceil(2) as f64, (n / 2) as f64);
        e.f_split = Some(
            (0..nf)
                .map(|i| {
                    let even: f64 = (0..n).step_by(2).map(|j| c[i][j]).sum();
                    let odd: f64 = (1..n).step_by(2).map(|j| c[i][j]).sum();
                    (even / n1) * (odd / n2)
                })
                .sum::<f64>()
                / nff,
        );
    }
    if nf >= 2 && n >= 2 {
        let sa2: f64 = a.iter().map(|x| x * x).sum();
        let sb2: f64 = b.iter().map(|x| x * x).sum();
        e.l2_u = Some((sa * sa - sa2 - sb2 + sq) / (nff * (nff - 1.0) * nn * (nn - 1.0)));
    }
    e
}

/// Sparse per-pixel gathering of one iteration's C_ij = E_j + M_ij.
///
/// The camera pass only appends its merges (j, i, y) to one of two lists through a
/// [`MergeSink`], in order of j: merges at a camera path's first diffuse vertex (the
/// pixel's camera paths share their few light paths there) and the others, "scattered"
/// (after a diffuse bounce a vertex lands anywhere, and its light paths are mostly met
/// once in the pixel). `finish` does the bookkeeping, its tables hot in the cache: work
/// O(merges + n), never O(NF).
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
            for &m in &repeated[..n_rep] {
                self.add_repeated(m, &mut sr);
            }
            self.repeated = repeated;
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

/// Running sum, sum of squares and count.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Moments {
    pub n: f64,
    pub sum: f64,
    pub sum2: f64,
}

impl Moments {
    #[inline]
    pub fn add(&mut self, x: f64) {
        self.n += 1.0;
        self.sum += x;
        self.sum2 += x * x;
    }
    pub fn mean(&self) -> Option<f64> {
        (self.n > 0.0).then(|| self.sum / self.n)
    }
    /// Unbiased sample variance.
    pub fn variance(&self) -> Option<f64> {
        (self.n >= 2.0)
            .then(|| ((self.sum2 - self.sum * self.sum / self.n) / (self.n - 1.0)).max(0.0))
    }
    /// Standard error of the mean.
    pub fn std_error(&self) -> Option<f64> {
        self.variance().map(|v| (v / self.n).sqrt())
    }
}

/// Sums of one block of iterations (or of several): counts and sums of the per-iteration
/// estimates. Counts: all iterations (the image), those with estimates, those where B, F
/// and L^2 were estimable, and those since the counts last changed (the measured variance).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sums {
    pub n: [f64; 6],
    pub x: [f64; 9],
}

/// Index into `Sums::n`.
pub mod count {
    pub const ALL: usize = 0;
    pub const EST: usize = 1;
    pub const B: usize = 2;
    pub const F: usize = 3;
    pub const L2: usize = 4;
    pub const MEAS: usize = 5;
}

/// Index into `Sums::x`.
pub mod sum {
    pub const S: usize = 0;
    pub const CM: usize = 1;
    pub const L2: usize = 2;
    pub const B_U: usize = 3;
    pub const F_U: usize = 4;
    pub const B_SPLIT: usize = 5;
    pub const F_SPLIT: usize = 6;
    /// S and S^2 since the counts last changed.
    pub const S_MEAS: usize = 7;
    pub const S2_MEAS: usize = 8;
}

impl Sums {
    pub fn add(&mut self, o: &Sums) {
        for k in 0..6 {
            self.n[k] += o.n[k];
        }
        for k in 0..9 {
            self.x[k] += o.x[k];
        }
    }
    pub fn minus(&self, o: &Sums) -> Sums {
        let mut r = *self;
        for k in 0..6 {
            r.n[k] -= o.n[k];
        }
        for k in 0..9 {
            r.x[k] -= o.x[k];
        }
        r
    }
    fn mean(&self, x: usize, n: usize) -> Option<f64> {
        (self.n[n] > 0.0).then(|| self.x[x] / self.n[n])
    }
    /// Mean S over all iterations (L).
    pub fn l(&self) -> f64 {
        self.mean(sum::S, count::ALL).unwrap_or(0.0)
    }
    /// Sample variance of S since the counts last changed (the measured variance).
    pub fn var_measured(&self) -> Option<f64> {
        let n = self.n[count::MEAS];
        (n >= 2.0).then(|| {
            let s = self.x[sum::S_MEAS];
            ((self.x[sum::S2_MEAS] - s * s / n) / (n - 1.0)).max(0.0)
        })
    }
    /// The count-independent moments: L, Cm, B, F, L^2.
    pub fn moments(&self, est: Estimator) -> RawMoments {
        let l = self.l();
        let l2 = self.mean(sum::L2, count::L2).unwrap_or_else(|| {
            // No iteration had n >= 2 and NF >= 2: (mean S)^2 less its bias var(S)/NI.
            let v = self.var_measured().map_or(0.0, |v| v / self.n[count::ALL]);
            l * l - v
        });
        let (b, f) = match est {
            Estimator::U => (self.mean(sum::B_U, count::B), self.mean(sum::F_U, count::F)),
            Estimator::Split => (
                self.mean(sum::B_SPLIT, count::B),
                self.mean(sum::F_SPLIT, count::F),
            ),
        };
        RawMoments {
            l,
            cm: self.mean(sum::CM, count::EST).unwrap_or(0.0),
            b,
            f,
            l2,
        }
    }
}

/// One block's sums, stored compactly: u32 counts, f64 sums (96 bytes).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Block {
    pub n: [u32; 6],
    pub x: [f64; 9],
}

impl Block {
    pub fn sums(&self) -> Sums {
        Sums {
            n: self.n.map(|c| c as f64),
            x: self.x,
        }
    }
}

/// The largest draws of what each term averages. Light and interaction values can be
/// negative: both tails.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Tails {
    /// Per-camera-path summands of B_U (the camera term's draws).
    pub camera: tail::Top,
    /// Per-iteration F - L^2 (light) and Cm - L^2 (interaction): [upper, lower (negated)].
    pub light: [tail::Top; 2],
    pub interaction: [tail::Top; 2],
    /// Per-iteration S.
    pub s: tail::Top,
    /// Draws of the camera series, of the light and interaction series, of S.
    pub camera_draws: u32,
    pub pair_draws: u32,
    pub s_draws: u32,
}

/// Everything accumulated for one pixel: the image, per-iteration estimates summed in
/// [`BLOCKS`] interleaved blocks (block = iteration mod BLOCKS), and the tails.
/// 24 + 120 + 16 x 96 + 216 = 1896 bytes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PixelAccum {
    pub rgb: [f64; 3],
    /// The sum of the blocks.
    pub total: Sums,
    pub blocks: [Block; BLOCKS],
    pub tails: Tails,
}

impl Default for PixelAccum {
    fn default() -> Self {
        PixelAccum {
            rgb: [0.0; 3],
            total: Sums::default(),
            blocks: [Block::default(); BLOCKS],
            tails: Tails::default(),
        }
    }
}

impl PixelAccum {
    /// Add iteration `iteration`'s estimates.
    pub fn add(&mut self, iteration: u64, rgb: [f64; 3], e: &IterEstimates) {
        let mut d = Self::image_delta(e.s);
        d.n[count::EST] = 1.0;
        d.x[sum::CM] = e.cm;
        if let Some(x) = e.l2_u {
            d.n[count::L2] = 1.0;
            d.x[sum::L2] = x;
        }
        if let (Some(u), Some(sp)) = (e.b_u, e.b_split) {
            d.n[count::B] = 1.0;
            d.x[sum::B_U] = u;
            d.x[sum::B_SPLIT] = sp;
            self.tails.camera.merge(&e.camera_top);
        }
        if let (Some(u), Some(sp)) = (e.f_u, e.f_split) {
            d.n[count::F] = 1.0;
            d.x[sum::F_U] = u;
            d.x[sum::F_SPLIT] = sp;
        }
        self.apply(iteration, rgb, &d, e.s);
        let t = &mut self.tails;
        if e.b_u.is_some() {
            t.camera_draws = t.camera_draws.saturating_add(e.camera_paths);
        }
        if let (Some(l2), Some(f)) = (e.l2_u, e.f_u) {
            let (light, inter) = (f - l2, e.cm - l2);
            t.light[0].add(light);
            t.light[1].add(-light);
            t.interaction[0].add(inter);
            t.interaction[1].add(-inter);
            t.pair_draws = t.pair_draws.saturating_add(1);
        }
    }

    /// Add the image only (the reference path tracer, or stats switched off).
    pub fn add_image_only(&mut self, iteration: u64, rgb: [f64; 3], s: f64) {
        let d = Self::image_delta(s);
        self.apply(iteration, rgb, &d, s);
    }

    /// One iteration's image part: its count and S, S, S^2 since the counts changed.
    #[inline(always)]
    fn image_delta(s: f64) -> Sums {
        let mut d = Sums::default();
        d.n[count::ALL] = 1.0;
        d.n[count::MEAS] = 1.0;
        d.x[sum::S] = s;
        d.x[sum::S_MEAS] = s;
        d.x[sum::S2_MEAS] = s * s;
        d
    }

    /// Add one iteration's sums `d` to its block and to the running total.
    #[inline(always)]
    fn apply(&mut self, iteration: u64, rgb: [f64; 3], d: &Sums, s: f64) {
        for k in 0..3 {
            self.rgb[k] += rgb[k];
        }
        let b = &mut self.blocks[(iteration % BLOCKS as u64) as usize];
        for k in 0..6 {
            b.n[k] += d.n[k] as u32;
        }
        for k in 0..9 {
            b.x[k] += d.x[k];
        }
        self.total.add(d);
        self.tails.s.add(s);
        self.tails.s_draws = self.tails.s_draws.saturating_add(1);
    }

    /// Forget what depends on the counts: the measured variance. The tails are kept: each
    /// draw is an unbiased estimate of a count-independent moment, and draws taken at other
    /// counts differ in spread, not in tail shape (a scale mixture has its parts' shape).
    /// `suggest`'s pilot changes the counts every iteration.
    pub fn restart_measured(&mut self) {
        for b in &mut self.blocks {
            b.n[count::MEAS] = 0;
            b.x[sum::S_MEAS] = 0.0;
            b.x[sum::S2_MEAS] = 0.0;
        }
        self.total.n[count::MEAS] = 0.0;
        self.total.x[sum::S_MEAS] = 0.0;
        self.total.x[sum::S2_MEAS] = 0.0;
    }

    /// All blocks summed (kept as a running total: every statistic starts from it, and
    /// summing 16 blocks of every pixel each time cost a quarter of a short run).
    #[inline]
    pub fn totals(&self) -> Sums {
        self.total
    }

    pub fn iterations(&self) -> f64 {
        self.total.n[count::ALL]
    }

    pub fn mean_rgb(&self) -> [f64; 3] {
        let n = self.iterations().max(1.0);
        [self.rgb[0] / n, self.rgb[1] / n, self.rgb[2] / n]
    }

    /// The count-independent moments: L, Cm, B, F, L^2.
    pub fn moments(&self, est: Estimator) -> RawMoments {
        self.totals().moments(est)
    }

    /// Derived quantities at the counts (nf, n) without their standard errors (the maps,
    /// the EXR layers and the probe need only the values).
    pub fn values(&self, est: Estimator, nf: f64, n: f64) -> PixelNoise {
        let t = self.totals();
        let m = t.moments(est);
        let terms = m.terms(nf, n);
        PixelNoise {
            l: m.l,
            terms,
            terms_se: [None; 3],
            var_predicted: terms.map(|t| t.iter().sum()),
            var_predicted_se: None,
            var_measured: t.var_measured(),
            var_measured_se: None,
            iterations: t.n[count::ALL],
        }
    }

    /// Derived quantities at the counts (nf, n), with delete-one-block jackknife standard
    /// errors (jackknife.rs).
    pub fn derive(&self, est: Estimator, nf: f64, n: f64) -> PixelNoise {
        let t = self.totals();
        let m = t.moments(est);
        let terms = m.terms(nf, n);
        let measured = t.var_measured();
        // [interaction, camera, light, predicted, measured] from a set of sums.
        let theta = |s: &Sums| -> [Option<f64>; 5] {
            let tm = s.moments(est).terms(nf, n);
            [
                tm.map(|t| t[0]),
                tm.map(|t| t[1]),
                tm.map(|t| t[2]),
                tm.map(|t| t.iter().sum()),
                s.var_measured(),
            ]
        };
        let full = theta(&t);
        let minus: Vec<(f64, f64, [Option<f64>; 5])> = self
            .blocks
            .iter()
            .map(|b| {
                (
                    b.n[count::ALL] as f64,
                    b.n[count::MEAS] as f64,
                    theta(&t.minus(&b.sums())),
                )
            })
            .collect();
        let se = |k: usize| -> Option<f64> {
            let f = full[k]?;
            let reps: Option<Vec<(f64, f64)>> = minus
                .iter()
                .map(|(m, mm, v)| {
                    let m = if k == 4 { *mm } else { *m };
                    if m == 0.0 {
                        Some((0.0, 0.0))
                    } else {
                        v[k].map(|x| (m, x))
                    }
                })
                .collect();
            jackknife::jackknife(f, &reps?).map(|j| j.se)
        };
        PixelNoise {
            l: m.l,
            terms,
            terms_se: [se(0), se(1), if n <= 1.0 { Some(0.0) } else { se(2) }],
            var_predicted: terms.map(|t| t.iter().sum()),
            var_predicted_se: se(3),
            var_measured: measured,
            var_measured_se: se(4),
            iterations: t.n[count::ALL],
        }
    }
}

/// Count-independent moment estimates of one pixel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RawMoments {
    pub l: f64,
    pub cm: f64,
    pub b: Option<f64>,
    pub f: Option<f64>,
    pub l2: f64,
}

impl RawMoments {
    /// (alpha, beta, phi) of the equivalent form; None where B or F was never estimable.
    pub fn abp(&self) -> Option<[f64; 3]> {
        let (b, f) = (self.b?, self.f?);
        Some([self.cm - b - f + self.l2, b - self.l2, f - self.l2])
    }

    /// The Fig. 3 terms [interaction, camera, light] (variances, raw: may be < 0) at (nf, n).
    /// A term whose coefficient vanishes (light at n = 1, camera at NF = 1) is exactly 0
    /// even where its moment is not estimable.
    pub fn terms(&self, nf: f64, n: f64) -> Option<[f64; 3]> {
        let interaction = (self.cm - self.l2) / (nf * n);
        let camera = if nf <= 1.0 {
            0.0
        } else {
            (1.0 - 1.0 / nf) * (self.b? - self.l2) / n
        };
        let light = if n <= 1.0 {
            0.0
        } else {
            (1.0 - 1.0 / n) * (self.f? - self.l2) / nf
        };
        Some([interaction, camera, light])
    }

    /// Predicted per-iteration standard deviation at other counts ("what-if").
    pub fn sigma_at(&self, nf: f64, n: f64) -> Option<f64> {
        self.terms(nf, n)
            .map(|t| t.iter().sum::<f64>().max(0.0).sqrt())
    }
}

/// Per-pixel noise at the current counts: variances, with standard errors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PixelNoise {
    pub l: f64,
    pub terms: Option<[f64; 3]>,
    pub terms_se: [Option<f64>; 3],
    pub var_predicted: Option<f64>,
    pub var_predicted_se: Option<f64>,
    pub var_measured: Option<f64>,
    pub var_measured_se: Option<f64>,
    pub iterations: f64,
}

impl PixelNoise {
    pub fn sigma_predicted(&self) -> Option<f64> {
        self.var_predicted.map(|v| v.max(0.0).sqrt())
    }
    pub fn sigma_measured(&self) -> Option<f64> {
        self.var_measured.map(f64::sqrt)
    }
}

pub mod jackknife;
pub mod region;
pub mod tail;

pub use jackknife::BLOCKS;
pub use region::{region_stats, Est, RegionStats};

#[cfg(test)]
mod tests;
