//! Region statistics, as in the paper's red rectangle, and the region's weighted sums that
//! the optimiser uses: one weighting for both (docs/noise-model.md §6).
//!
//! Each relative term is sqrt(mean over the region's pixels of term_p / L_p^2), so the three
//! combine in quadrature into the region's relative rms. L_p is the pixel's own estimate,
//! which is noisy and correlated with its own moments (a photon that raises F raises L
//! too): the plug-in is biased low on short runs. Every region statistic is therefore
//! computed from all blocks and from all blocks but one, for each block, and jackknifed:
//! bias-corrected, with a standard error that includes the weights' own noise and the
//! correlation between pixels (they share light paths). The tails of what each statistic
//! averages are diagnosed alongside (tail.rs).

use super::jackknife::{jackknife, BLOCKS};
use super::tail::{Diagnosis, Pool};
use super::{count, sum, Accum, Estimator, Pixel, Sums};
use rayon::prelude::*;

/// A value with its standard error, the shape of its tail and whether it can be trusted
/// (None: not estimable / not diagnosable).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Est {
    pub value: Option<f64>,
    pub se: Option<f64>,
    pub khat: Option<f64>,
    pub reliable: bool,
}

/// Region statistics, relative and per iteration. Pixels with L = 0 (no signal) are left
/// out; the others are weighted by `rel_weight`.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct RegionStats {
    pub pixels: usize,
    #[serde(rename = "L")]
    pub l: Est,
    pub term_interaction: Est,
    pub term_camera: Est,
    pub term_light: Est,
    pub sigma_predicted: Est,
    pub sigma_measured: Est,
}

impl Est {
    /// "value ± se", "value ± ?" without an error, "not estimable" without a value.
    pub fn fmt_value(&self) -> String {
        match (self.value, self.se) {
            (Some(v), Some(s)) => format!("{v:.4} ± {s:.4}"),
            (Some(v), None) => format!("{v:.4} ± ?"),
            _ => "not estimable".into(),
        }
    }
}

impl RegionStats {
    /// The three terms in the order [interaction, camera, light].
    pub fn terms(&self) -> [&Est; 3] {
        [&self.term_interaction, &self.term_camera, &self.term_light]
    }
    /// True when every term is diagnosed as trustworthy.
    pub fn terms_reliable(&self) -> bool {
        self.terms().iter().all(|e| e.reliable)
    }
}

/// What one pass over a region's blocks gathers before its replicates are known.
#[derive(Default)]
struct FirstPass {
    /// Iterations per block: [all iterations, since the counts changed] (their maxima over
    /// the pixels).
    m: [[f64; BLOCKS]; 2],
    /// Over the pixels with the first pixel's counts in every block (the first one among
    /// them): the sum of their S and, per block, of its S.
    s_total: f64,
    s_block: [f64; BLOCKS],
    /// The others, by their index among the pixels.
    others: Vec<usize>,
}

/// Block sizes and the S sums of the pixels with the first one's counts, in one pass
/// (fixed chunks added in order: the same at any thread count).
fn first_pass(pixels: &[(Pixel<'_>, f64)]) -> FirstPass {
    let Some((a0, _)) = pixels.first() else {
        return FirstPass::default();
    };
    let (n0, c0): (_, [[u32; 6]; BLOCKS]) = (a0.totals().n, std::array::from_fn(|g| a0.block(g).n));
    let parts = pixels
        .par_chunks(CHUNK)
        .enumerate()
        .map(|(c, chunk)| {
            let mut p = FirstPass::default();
            for (i, (a, _)) in chunk.iter().enumerate() {
                let t = a.totals();
                // The pixel's blocks past its filled ones are empty, and so are the first
                // pixel's where their totals agree and the filled blocks match.
                let mut same = t.n == n0;
                let mut s = [0.0; BLOCKS];
                // A short run fills few blocks: the empty rest are not read.
                for (g, b) in a.filled_blocks() {
                    p.m[0][g] = f64::max(p.m[0][g], b.n[count::ALL] as f64);
                    p.m[1][g] = f64::max(p.m[1][g], b.n[count::MEAS] as f64);
                    same &= b.n == c0[g];
                    s[g] = b.x[sum::S];
                }
                if same {
                    p.s_total += t.x[sum::S];
                    for g in 0..BLOCKS {
                        p.s_block[g] += s[g];
                    }
                } else {
                    p.others.push(c * CHUNK + i);
                }
            }
            p
        })
        .collect::<Vec<_>>();
    let mut out = FirstPass::default();
    for p in parts {
        for i in 0..2 {
            for g in 0..BLOCKS {
                out.m[i][g] = f64::max(out.m[i][g], p.m[i][g]);
            }
        }
        out.s_total += p.s_total;
        for g in 0..BLOCKS {
            out.s_block[g] += p.s_block[g];
        }
        out.others.extend(p.others);
    }
    out
}

/// Pixels per parallel chunk of a pass over a region. Chunks are fixed and their sums are
/// added in chunk order, so every sum is the same at any thread count.
pub(crate) const CHUNK: usize = 256;

/// `f` of each fixed chunk of `pixels`, in parallel, collected in chunk order.
pub(crate) fn per_chunk<T: Send, P: Sync>(
    pixels: &[P],
    f: impl Fn(&[P]) -> T + Sync + Send,
) -> Vec<T> {
    pixels.par_chunks(CHUNK).map(f).collect()
}

/// `f(r, sums)` of a pixel's sums: from all blocks (r = 0) and without block g (r = g + 1,
/// only for blocks that hold iterations; the others are None).
fn replicates<R: Copy>(
    a: Pixel<'_>,
    used: &[bool; BLOCKS],
    f: impl Fn(usize, &Sums) -> R,
) -> [Option<R>; BLOCKS + 1] {
    let t = a.totals();
    let mut out = [None; BLOCKS + 1];
    out[0] = Some(f(0, &t));
    for g in 0..BLOCKS {
        if used[g] {
            out[g + 1] = Some(f(g + 1, &t.minus(&a.block(g).sums())));
        }
    }
    out
}

/// The floor of the relative weights, as a fraction of the region's mean L: pixels are
/// weighted by 1 / (L^2 + (REL_FLOOR Lbar)^2). Without it a pixel that a short run saw lit
/// in a single iteration (L near 0 in the other blocks) gets an unbounded weight, and the
/// region's relative noise is not estimable at all; with it a pixel 10x dimmer than the
/// region's mean counts half as much as 1/L^2 would give it.
pub const REL_FLOOR: f64 = 0.1;

/// The relative weight of a pixel of luminance `l` in a region of mean luminance `lbar`.
pub fn rel_weight(l: f64, lbar: f64) -> f64 {
    1.0 / (l * l + (REL_FLOOR * lbar).powi(2))
}

/// The region's mean L from all blocks and without each block (indexed as `replicates`),
/// over the pixels lit in the whole run.
fn mean_l(pixels: &[(Pixel<'_>, f64)], used: &[bool; BLOCKS]) -> [f64; BLOCKS + 1] {
    let parts = per_chunk(pixels, |chunk| {
        let mut sum = [0.0; BLOCKS + 1];
        for &(a, _) in chunk {
            for (r, l) in replicates(a, used, |_, s| s.l()).iter().enumerate() {
                sum[r] += l.unwrap_or(0.0);
            }
        }
        sum
    });
    let mut sum = [0.0; BLOCKS + 1];
    for p in parts {
        for r in 0..=BLOCKS {
            sum[r] += p[r];
        }
    }
    sum.map(|x| x / pixels.len().max(1) as f64)
}

/// The pixels lit in the whole run (L > 0), with their camera paths per iteration.
fn lit<'a>(pixels: impl Iterator<Item = (Pixel<'a>, f64)>) -> Vec<(Pixel<'a>, f64)> {
    // Reserved at the most the pixels can give: pages a Vec grows into by doubling are
    // copied into and faulted in afresh, which at 262144 pixels cost more than the filter.
    let (lo, hi) = pixels.size_hint();
    let mut v = Vec::with_capacity(hi.unwrap_or(lo));
    v.extend(pixels.filter(|(a, _)| a.totals().l() > 0.0));
    v
}

/// Quantities per pixel: L, then term / L^2 for interaction, camera, light, predicted and
/// measured variance.
const Q: usize = 6;

fn quantities(s: &Sums, est: Estimator, nf: f64, n: f64, lbar: f64) -> [Option<f64>; Q] {
    let l = s.l();
    let w = rel_weight(l, lbar);
    let t = s.moments(est).terms(nf, n);
    [
        Some(l),
        t.map(|t| t[0] * w),
        t.map(|t| t[1] * w),
        t.map(|t| t[2] * w),
        t.map(|t| (t[0] + t[1] + t[2]) * w),
        s.var_measured().map(|v| v * w),
    ]
}

/// Which quantities are estimable in every single-deletion replicate and in every pair, for
/// pixels with the shared counts (`region_stats`).
type Masks = ([bool; Q], [bool; Q]);

/// The counts of a replicate, shared by every pixel when all pixels received the same
/// iterations (the usual case), with their reciprocals: [`Lanes`] then needs no division
/// but the weight's.
#[derive(Clone, Copy)]
struct RepCounts {
    n: [f64; 6],
    inv: [f64; 6],
    /// 1 / (measured iterations - 1).
    inv_meas1: f64,
}

impl RepCounts {
    fn new(n: [f64; 6]) -> Self {
        RepCounts {
            n,
            inv: n.map(|c| if c > 0.0 { 1.0 / c } else { 0.0 }),
            inv_meas1: 1.0 / (n[count::MEAS] - 1.0).max(1.0),
        }
    }
}

/// The terms' coefficients at (NF, n): [1/(NF n), (1 - 1/NF)/n, (1 - 1/n)/NF], with the
/// flags that a coefficient vanishes (camera at NF = 1, light at n = 1).
#[derive(Clone, Copy)]
struct Coefs {
    c: [f64; 3],
    no_camera: bool,
    no_light: bool,
}

impl Coefs {
    fn new(nf: f64, n: f64) -> Self {
        Coefs {
            c: [1.0 / (nf * n), (1.0 - 1.0 / nf) / n, (1.0 - 1.0 / n) / nf],
            no_camera: nf <= 1.0,
            no_light: n <= 1.0,
        }
    }
}

/// The sums `quantities_fixed` reads, in this order: S, Cm, L^2, B, F (of the estimator),
/// S and S^2 since the counts changed.
const LANE_SUMS: usize = 7;

fn lane_sums(est: Estimator) -> [usize; LANE_SUMS] {
    use super::sum as i;
    let (b, f) = match est {
        Estimator::U => (i::B_U, i::F_U),
        Estimator::Split => (i::B_SPLIT, i::F_SPLIT),
    };
    [i::S, i::CM, i::L2, b, f, i::S_MEAS, i::S2_MEAS]
}

/// One pixel as [`Lanes::add`] reads it: its view, its total sums, the sums the quantities
/// read (`lane_sums`), the used blocks, the coefficients at its NB, the quantities kept.
#[derive(Clone, Copy)]
struct LaneInput<'p, 'a>(
    Pixel<'a>,
    &'p Sums,
    &'p [usize; LANE_SUMS],
    &'p [usize],
    &'p Coefs,
    &'p [bool; Q],
);

/// `quantities_fixed` for every replicate of a pixel with the shared counts, one lane per
/// replicate: each lane's constants (the replicate's reciprocal counts, its weight's floor,
/// which of its quantities exist) are laid out side by side, and the loop over the replicates
/// is straight-line arithmetic, free of per-replicate `Option`s. Its arithmetic is
/// `quantities_fixed`'s, operation for operation (tested bit for bit).
struct Lanes {
    reps: usize,
    /// The replicates as runs: replicates r0..r0 + len delete blocks g and h0..h0 + len, as
    /// indices into a pixel's table of the used blocks' sums, offset by one (0 is a column
    /// of zeros: subtracting it changes nothing).
    runs: Vec<Run>,
    inv_all: Vec<f64>,
    inv_meas: Vec<f64>,
    inv_meas1: Vec<f64>,
    inv_l2: Vec<f64>,
    inv_est: Vec<f64>,
    inv_b: Vec<f64>,
    inv_f: Vec<f64>,
    /// (REL_FLOOR lbar)^2 of the replicate (`rel_weight`).
    floor2: Vec<f64>,
    /// Whether the replicate has L^2, the measured variance, B and F, as masks (all bits
    /// set where it has; `set` reads one as a bool).
    masks: [Vec<f64>; 4],
}

/// Room past a replicate sums' column and a pixel's table of block sums for the last
/// four-wide step of a run (`Lanes::add_any`).
const RUN_PAD: usize = 3;

/// Replicates r0..r0 + len of `Lanes`: the total less block g, less block h0 + k for
/// replicate r0 + k (contiguous columns of the pixel's table: one vector loop).
#[derive(Clone, Copy, Debug)]
struct Run {
    r0: usize,
    g: usize,
    h0: usize,
    len: usize,
}

/// The runs of the deletions `del` (slots, 0 for none), in order: consecutive replicates with
/// the same first slot and consecutive second slots. A single deletion [g, 0] is taken as
/// [0, g] (the total less 0, then less block g: the same value as less block g, then less 0,
/// bit for bit), so that none and the singles are one run, and each first block's pairs one.
fn runs(del: &[[usize; 2]]) -> Vec<Run> {
    let mut runs: Vec<Run> = Vec::new();
    for (r, &[a, b]) in del.iter().enumerate() {
        let (g, h) = if b == 0 { (0, a) } else { (a, b) };
        match runs.last_mut() {
            Some(run) if run.g == g && run.h0 + run.len == h => run.len += 1,
            _ => runs.push(Run {
                r0: r,
                g,
                h0: h,
                len: 1,
            }),
        }
    }
    runs
}

impl Lanes {
    fn new(dels: &[Deletion], groups: &[usize], reps: &[RepCounts], lbar: &[f64]) -> Lanes {
        use super::count as k;
        let slot = |g: Option<usize>| {
            g.map_or(0, |g| {
                1 + groups.iter().position(|&u| u == g).expect("a used block")
            })
        };
        let col = |f: &dyn Fn(&RepCounts) -> f64| reps.iter().map(f).collect::<Vec<f64>>();
        Lanes {
            reps: dels.len(),
            runs: runs(
                &dels
                    .iter()
                    .map(|d| [slot(d[0]), slot(d[1])])
                    .collect::<Vec<_>>(),
            ),
            inv_all: col(&|c| c.inv[k::ALL]),
            inv_meas: col(&|c| c.inv[k::MEAS]),
            inv_meas1: col(&|c| c.inv_meas1),
            inv_l2: col(&|c| c.inv[k::L2]),
            inv_est: col(&|c| c.inv[k::EST]),
            inv_b: col(&|c| c.inv[k::B]),
            inv_f: col(&|c| c.inv[k::F]),
            floor2: lbar.iter().map(|&l| (REL_FLOOR * l).powi(2)).collect(),
            masks: [
                col(&|c| mask(c.n[k::L2] > 0.0)),
                col(&|c| mask(c.n[k::MEAS] >= 2.0)),
                col(&|c| mask(c.n[k::B] > 0.0)),
                col(&|c| mask(c.n[k::F] > 0.0)),
            ],
        }
    }

    /// Scratch for `add`: every element is written before it is read.
    fn scratch(&self) -> Vec<f64> {
        vec![0.0; LANE_SUMS * (self.reps + RUN_PAD) + Q * self.reps]
    }

    /// Add the quantities of the pixel `p` in every replicate to `acc` (quantity k of
    /// replicate r at `acc[k * reps + r]`), for the quantities it keeps.
    ///
    /// Where the processor has AVX2 (`arch::avx2`), the replicates go four to an instruction
    /// through `avx2::quantities`: the same operations in the same order (no fused
    /// multiply-add), so the results are the same bit for bit (both paths tested against
    /// `quantities_fixed`).
    #[inline(always)]
    fn add(&self, p: &LaneInput<'_, '_>, acc: &mut [f64], scratch: &mut [f64]) {
        #[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
        if crate::arch::avx2() {
            // SAFETY: the processor has AVX2, checked just above.
            return unsafe { self.add_avx2(p, acc, scratch) };
        }
        // SAFETY: without AVX2 code.
        unsafe { self.add_any::<false>(p, acc, scratch) }
    }

    /// `add_any` compiled for AVX2. Safety: only on a processor that has it.
    #[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
    #[target_feature(enable = "avx2")]
    unsafe fn add_avx2(&self, p: &LaneInput<'_, '_>, acc: &mut [f64], scratch: &mut [f64]) {
        // SAFETY: this function's own precondition, the processor has AVX2.
        unsafe { self.add_any::<true>(p, acc, scratch) }
    }

    /// What `add` computes; with `AVX2`, the replicates four at a time by
    /// `avx2::quantities`, the rest one at a time.
    ///
    /// Safety: with `AVX2` true, only on a processor that has AVX2 (`add_avx2`, after the
    /// check in `add`, is the one such caller).
    #[inline(always)]
    unsafe fn add_any<const AVX2: bool>(
        &self,
        p: &LaneInput<'_, '_>,
        acc: &mut [f64],
        scratch: &mut [f64],
    ) {
        let LaneInput(a, t, cols, groups, k3, valid) = *p;
        let n = self.reps;
        // The pixel's sums that the quantities read, a column per sum: the used blocks',
        // after a zero. (Copied element by element: `array::map` here was a call, its
        // result stored and read back through memory, block by block.)
        let mut bt = [[0.0; BLOCKS + 1 + RUN_PAD]; LANE_SUMS];
        for (s, &g) in groups.iter().enumerate() {
            let b = &a.block(g).x;
            for (col, &c) in bt.iter_mut().zip(cols) {
                col[s + 1] = b[c];
            }
        }
        // Each replicate's sums: the total less its first deleted block, then its second,
        // four replicates at a time. A run's last four may reach up to three replicates past
        // it, into the padding of its column (`RUN_PAD`) or the next run's, which overwrites
        // them; the quantities read replicates 0..n alone.
        let np = n + RUN_PAD;
        let (x, q) = scratch.split_at_mut(LANE_SUMS * np);
        for &Run { r0, g, h0, len } in &self.runs {
            for (c, col) in bt.iter().enumerate() {
                let base = t.x[cols[c]] - col[g];
                for k in (0..len).step_by(4) {
                    let b: &[f64; 4] = col[h0 + k..][..4].try_into().expect("padded column");
                    let d: &mut [f64; 4] = (&mut x[c * np + r0 + k..][..4])
                        .try_into()
                        .expect("padded sums");
                    for (d, b) in d.iter_mut().zip(b) {
                        *d = base - b;
                    }
                }
            }
        }
        let [c0, c1, c2] = k3.c;
        let (no_camera, no_light) = (k3.no_camera, k3.no_light);
        // Columns of exactly n lanes each: the bounds checks in the loop fold away.
        let col = |k: usize| &x[k * np..][..n];
        let (xs, xcm, xl2, xb, xf, xsm, xs2m) =
            (col(0), col(1), col(2), col(3), col(4), col(5), col(6));
        let mut qs = q.chunks_exact_mut(n);
        let [q0, q1, q2, q3, q4, q5]: [&mut [f64]; Q] =
            std::array::from_fn(|_| &mut qs.next().expect("Q columns")[..n]);
        let (inv_all, inv_meas, inv_meas1) = (
            &self.inv_all[..n],
            &self.inv_meas[..n],
            &self.inv_meas1[..n],
        );
        let (inv_l2, inv_est, inv_b, inv_f) = (
            &self.inv_l2[..n],
            &self.inv_est[..n],
            &self.inv_b[..n],
            &self.inv_f[..n],
        );
        let floor2 = &self.floor2[..n];
        let [has_l2, has_var_r, has_b, has_f] = &self.masks;
        let (has_l2, has_var_r, has_b, has_f) =
            (&has_l2[..n], &has_var_r[..n], &has_b[..n], &has_f[..n]);
        #[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
        let first = if AVX2 {
            let x = [xs, xcm, xl2, xb, xf, xsm, xs2m];
            let inv = [
                inv_all, inv_meas, inv_meas1, inv_l2, inv_est, inv_b, inv_f, floor2,
            ];
            let q = [&mut *q0, &mut *q1, &mut *q2, &mut *q3, &mut *q4, &mut *q5];
            // SAFETY: with `AVX2` true this function's precondition is that the processor
            // has AVX2.
            unsafe { avx2::quantities(x, inv, &self.masks, k3, q) }
        } else {
            0
        };
        #[cfg(not(all(target_arch = "x86_64", not(feature = "portable"))))]
        let first = 0;
        for r in first..n {
            let l = xs[r] * inv_all[r];
            let w = 1.0 / (l * l + floor2[r]);
            let v = ((xs2m[r] - xsm[r] * xsm[r] * inv_meas[r]) * inv_meas1[r]).max(0.0);
            let has_var = set(has_var_r[r]);
            let var = if has_var { v } else { 0.0 };
            let l2 = if set(has_l2[r]) {
                xl2[r] * inv_l2[r]
            } else {
                l * l - var * inv_all[r]
            };
            let cm = xcm[r] * inv_est[r];
            let inter = (cm - l2) * c0;
            let camera = if no_camera {
                0.0
            } else {
                c1 * (xb[r] * inv_b[r] - l2)
            };
            let light = if no_light {
                0.0
            } else {
                c2 * (xf[r] * inv_f[r] - l2)
            };
            let terms = (no_camera || set(has_b[r])) && (no_light || set(has_f[r]));
            q0[r] = l;
            q1[r] = if terms { inter * w } else { 0.0 };
            q2[r] = if terms { camera * w } else { 0.0 };
            q3[r] = if terms { light * w } else { 0.0 };
            q4[r] = if terms {
                (inter + camera + light) * w
            } else {
                0.0
            };
            q5[r] = if has_var { v * w } else { 0.0 };
        }
        let q = &scratch[LANE_SUMS * np..];
        for k in 0..Q {
            if valid[k] {
                for (s, x) in acc[k * n..(k + 1) * n]
                    .iter_mut()
                    .zip(&q[k * n..(k + 1) * n])
                {
                    *s += x;
                }
            }
        }
    }
}

/// All bits set if `b`, else none, as an f64 (a lane mask).
fn mask(b: bool) -> f64 {
    f64::from_bits((b as u64).wrapping_neg())
}

/// Whether a lane mask of `mask` is set.
#[inline(always)]
fn set(m: f64) -> bool {
    m.to_bits() != 0
}

/// The loop of `Lanes::add` four replicates at a time, for processors with AVX2.
#[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
mod avx2 {
    use super::Coefs;
    use std::arch::x86_64::*;

    /// Quantities of the replicates 0..4k (k as many whole groups of four as there are),
    /// written to `q`; returns 4k. Operation for operation the scalar loop of
    /// `Lanes::add_any`: each `if` there is a mask here (`and` where the other side is 0,
    /// a blend where it is a value), and `max(0.0)` keeps the value where it is greater
    /// than 0 and gives 0 otherwise (NaN included), as `f64::max` does (both zeros add to
    /// the same sum).
    ///
    /// Safety: only on a processor that has AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn quantities(
        x: [&[f64]; 7],
        inv: [&[f64]; 8],
        masks: &[Vec<f64>; 4],
        k3: &Coefs,
        q: [&mut [f64]; 6],
    ) -> usize {
        let n = x[0].len();
        let whole = n / 4 * 4;
        // Macros, not closures: a closure would not inherit this function's target feature,
        // and would be called with its vectors passed through memory.
        macro_rules! ld {
            ($s:expr, $r:expr) => {{
                let s: &[f64] = &$s[$r..$r + 4];
                // SAFETY: `s` holds four f64 (an unaligned load reads exactly those).
                unsafe { _mm256_loadu_pd(s.as_ptr()) }
            }};
        }
        macro_rules! st {
            ($d:expr, $r:expr, $v:expr) => {{
                let d: &mut [f64] = &mut $d[$r..$r + 4];
                // SAFETY: `d` holds four f64 (an unaligned store writes exactly those).
                unsafe { _mm256_storeu_pd(d.as_mut_ptr(), $v) }
            }};
        }
        let all = _mm256_castsi256_pd(_mm256_set1_epi64x(-1));
        let zero = _mm256_setzero_pd();
        let no_camera = if k3.no_camera { all } else { zero };
        let no_light = if k3.no_light { all } else { zero };
        let (c0, c1, c2) = (
            _mm256_set1_pd(k3.c[0]),
            _mm256_set1_pd(k3.c[1]),
            _mm256_set1_pd(k3.c[2]),
        );
        let one = _mm256_set1_pd(1.0);
        let [xs, xcm, xl2, xb, xf, xsm, xs2m] = x;
        let [inv_all, inv_meas, inv_meas1, inv_l2, inv_est, inv_b, inv_f, floor2] = inv;
        let [m_l2, m_var, m_b, m_f] = masks;
        let [q0, q1, q2, q3, q4, q5] = q;
        let mut r = 0;
        while r < whole {
            let inv_all_r = ld!(inv_all, r);
            let l = _mm256_mul_pd(ld!(xs, r), inv_all_r);
            let w = _mm256_div_pd(one, _mm256_add_pd(_mm256_mul_pd(l, l), ld!(floor2, r)));
            let xsm_r = ld!(xsm, r);
            let d = _mm256_sub_pd(
                ld!(xs2m, r),
                _mm256_mul_pd(_mm256_mul_pd(xsm_r, xsm_r), ld!(inv_meas, r)),
            );
            let v = _mm256_mul_pd(d, ld!(inv_meas1, r));
            let v = _mm256_and_pd(v, _mm256_cmp_pd::<_CMP_GT_OQ>(v, zero));
            let m_var_r = ld!(m_var, r);
            let var = _mm256_and_pd(v, m_var_r);
            let l2 = _mm256_blendv_pd(
                _mm256_sub_pd(_mm256_mul_pd(l, l), _mm256_mul_pd(var, inv_all_r)),
                _mm256_mul_pd(ld!(xl2, r), ld!(inv_l2, r)),
                ld!(m_l2, r),
            );
            let cm = _mm256_mul_pd(ld!(xcm, r), ld!(inv_est, r));
            let inter = _mm256_mul_pd(_mm256_sub_pd(cm, l2), c0);
            let camera = _mm256_andnot_pd(
                no_camera,
                _mm256_mul_pd(
                    c1,
                    _mm256_sub_pd(_mm256_mul_pd(ld!(xb, r), ld!(inv_b, r)), l2),
                ),
            );
            let light = _mm256_andnot_pd(
                no_light,
                _mm256_mul_pd(
                    c2,
                    _mm256_sub_pd(_mm256_mul_pd(ld!(xf, r), ld!(inv_f, r)), l2),
                ),
            );
            let terms = _mm256_and_pd(
                _mm256_or_pd(no_camera, ld!(m_b, r)),
                _mm256_or_pd(no_light, ld!(m_f, r)),
            );
            let total = _mm256_add_pd(_mm256_add_pd(inter, camera), light);
            st!(q0, r, l);
            st!(q1, r, _mm256_and_pd(_mm256_mul_pd(inter, w), terms));
            st!(q2, r, _mm256_and_pd(_mm256_mul_pd(camera, w), terms));
            st!(q3, r, _mm256_and_pd(_mm256_mul_pd(light, w), terms));
            st!(q4, r, _mm256_and_pd(_mm256_mul_pd(total, w), terms));
            st!(q5, r, _mm256_and_pd(_mm256_mul_pd(v, w), m_var_r));
            r += 4;
        }
        whole
    }
}

/// `quantities` for sums `x` whose counts are `c` (the same arithmetic as `Sums::moments`,
/// `RawMoments::terms` and `Sums::var_measured`, with reciprocals; tested equal): one
/// replicate at a time, the statement of what [`Lanes::add`] computes for all of them.
#[cfg(test)]
fn quantities_fixed(
    x: &[f64; 9],
    c: &RepCounts,
    est: Estimator,
    k3: &Coefs,
    lbar: f64,
) -> [Option<f64>; Q] {
    use super::{count as k, sum as i};
    let l = x[i::S] * c.inv[k::ALL];
    let w = rel_weight(l, lbar);
    let nm = c.n[k::MEAS];
    let var = (nm >= 2.0).then(|| {
        ((x[i::S2_MEAS] - x[i::S_MEAS] * x[i::S_MEAS] * c.inv[k::MEAS]) * c.inv_meas1).max(0.0)
    });
    let l2 = if c.n[k::L2] > 0.0 {
        x[i::L2] * c.inv[k::L2]
    } else {
        l * l - var.map_or(0.0, |v| v * c.inv[k::ALL])
    };
    let cm = x[i::CM] * c.inv[k::EST];
    let (bi, fi) = match est {
        Estimator::U => (i::B_U, i::F_U),
        Estimator::Split => (i::B_SPLIT, i::F_SPLIT),
    };
    let b = (c.n[k::B] > 0.0).then(|| x[bi] * c.inv[k::B]);
    let f = (c.n[k::F] > 0.0).then(|| x[fi] * c.inv[k::F]);
    let inter = (cm - l2) * k3.c[0];
    let camera = if k3.no_camera {
        Some(0.0)
    } else {
        b.map(|b| k3.c[1] * (b - l2))
    };
    let light = if k3.no_light {
        Some(0.0)
    } else {
        f.map(|f| k3.c[2] * (f - l2))
    };
    let t = match (camera, light) {
        (Some(c), Some(li)) => Some([inter, c, li]),
        _ => None,
    };
    [
        Some(l),
        t.map(|t| t[0] * w),
        t.map(|t| t[1] * w),
        t.map(|t| t[2] * w),
        t.map(|t| (t[0] + t[1] + t[2]) * w),
        var.map(|v| v * w),
    ]
}

/// A replicate: the blocks left out (none, one, or two).
type Deletion = [Option<usize>; 2];

/// No block left out, each used block, and (with `pairs`) each pair of used blocks.
fn deletions(used: &[bool; BLOCKS], pairs: bool) -> Vec<Deletion> {
    let mut d = vec![[None, None]];
    d.extend((0..BLOCKS).filter(|&g| used[g]).map(|g| [Some(g), None]));
    if pairs {
        for g in 0..BLOCKS {
            for h in g + 1..BLOCKS {
                if used[g] && used[h] {
                    d.push([Some(g), Some(h)]);
                }
            }
        }
    }
    d
}

fn without(a: Pixel<'_>, t: &Sums, d: &Deletion) -> Sums {
    let mut s = *t;
    for g in d.iter().flatten() {
        s = s.minus(&a.block(*g).sums());
    }
    s
}

/// Region statistics over `pixels` (accumulator, its camera paths per iteration) at NF.
///
/// Each value is the delete-one-block jackknife of its plug-in; its standard error is that
/// of the jackknifed value itself (the jackknife applied again, to the jackknifed values
/// with one block left out: delete-two replicates), because the bias correction adds noise
/// of its own where the weights' bias is large.
pub fn region_stats<'a>(
    pixels: impl Iterator<Item = (Pixel<'a>, f64)>,
    est: Estimator,
    nf: f64,
) -> RegionStats {
    let lit = lit(pixels);
    let first = first_pass(&lit);
    let m = first.m;
    let used: [bool; BLOCKS] = std::array::from_fn(|g| m[0][g] > 0.0);
    // Delete-two replicates need three blocks (the inner jackknife, two).
    let dels = deletions(&used, used.iter().filter(|&&u| u).count() >= 3);
    let singles = 1 + used.iter().filter(|&&u| u).count();
    let groups: Vec<usize> = (0..BLOCKS).filter(|&g| used[g]).collect();
    let reps = dels.len();
    let mut pos = [[usize::MAX; BLOCKS]; BLOCKS];
    for (r, d) in dels.iter().enumerate() {
        match *d {
            [Some(g), None] => pos[g][g] = r,
            [Some(g), Some(h)] => (pos[g][h], pos[h][g]) = (r, r),
            _ => {}
        }
    }
    // Each replicate's mean L. A pixel's L in replicate r is its S less the deleted blocks'
    // over its count less theirs (`without(..).l()`): for the pixels with the first one's
    // counts, the count is the same, and their L sum is the sum of their S less the deleted
    // blocks' sums, over that count; the others, pixel by pixel.
    let mut lbar: Vec<f64> = match lit.first() {
        Some(&(a0, _)) => dels
            .iter()
            .map(|d| {
                let (mut s, mut n) = (first.s_total, a0.totals().n[count::ALL]);
                for &g in d.iter().flatten() {
                    s -= first.s_block[g];
                    n -= a0.block(g).n[count::ALL] as f64;
                }
                if n > 0.0 {
                    s / n
                } else {
                    0.0
                }
            })
            .collect(),
        None => vec![0.0; dels.len()],
    };
    let parts = per_chunk(&first.others, |chunk| {
        let mut lbar = vec![0.0; dels.len()];
        for &i in chunk {
            let a = lit[i].0;
            let t = a.totals();
            let (ts, tn) = (t.x[sum::S], t.n[count::ALL]);
            for (r, d) in dels.iter().enumerate() {
                let (mut s, mut n) = (ts, tn);
                for g in d.iter().flatten() {
                    s -= a.block(*g).x[sum::S];
                    n -= a.block(*g).n[count::ALL] as f64;
                }
                lbar[r] += if n > 0.0 { s / n } else { 0.0 };
            }
        }
        lbar
    });
    for p in parts {
        for (l, x) in lbar.iter_mut().zip(p) {
            *l += x;
        }
    }
    lbar.iter_mut().for_each(|x| *x /= lit.len().max(1) as f64);
    // A pixel enters a quantity where it is estimable from all blocks and without each one;
    // where it is not without some pair, that quantity's error falls back to delete-one.
    // Pixels in fixed chunks, the chunks' sums added in order: the same result at any
    // thread count.
    // Where every pixel has the first one's block counts, the replicates' counts are shared.
    let shared = lit.first().map(|(a0, _)| {
        let counts = |a: Pixel<'_>| -> [[u32; 6]; BLOCKS] { std::array::from_fn(|g| a.block(g).n) };
        let c0 = counts(*a0);
        let t0 = a0.totals();
        let reps: Vec<RepCounts> = dels
            .iter()
            .map(|d| RepCounts::new(without(*a0, &t0, d).n))
            .collect();
        let lanes = Lanes::new(&dels, &groups, &reps, &lbar);
        (c0, reps, lanes)
    });
    let cols = lane_sums(est);
    // Whether each quantity is estimable in every single-deletion replicate, and in every
    // pair, for pixels with the shared counts: a quantity of `Lanes` (`quantities_fixed`) is
    // missing exactly where a count it divides by is too small, so this depends on the counts
    // and on whether the camera or light coefficient vanishes, not on the sums.
    let shared_masks = |reps: &[RepCounts], k3: &Coefs| {
        let some = |c: &RepCounts| {
            let t = (k3.no_camera || c.n[count::B] > 0.0) && (k3.no_light || c.n[count::F] > 0.0);
            [true, t, t, t, t, c.n[count::MEAS] >= 2.0]
        };
        let all = |rs: &[RepCounts]| {
            rs.iter()
                .map(some)
                .fold([true; Q], |acc, m| std::array::from_fn(|k| acc[k] && m[k]))
        };
        (all(&reps[..singles]), all(&reps[singles..]))
    };
    // Quantity k of replicate r at acc[k * reps + r].
    let part = |chunk: &[(Pixel<'_>, f64)]| {
        let mut acc = vec![0.0f64; Q * reps];
        let mut cnt = [0usize; Q];
        let mut pairs_ok = [true; Q];
        let mut v = vec![[None; Q]; dels.len()];
        let mut scratch = None;
        // The coefficients and the shared masks depend on the pixel's NB alone: kept from
        // the last pixel with the same NB (every pixel, at a uniform NB).
        let mut last: Option<(f64, Coefs, Option<Masks>)> = None;
        for &(a, n) in chunk {
            let t = a.totals();
            if last.as_ref().is_none_or(|l| l.0 != n) {
                last = Some((n, Coefs::new(nf, n), None));
            }
            let (_, k3, masks) = last.as_mut().expect("set for this NB just above");
            let k3 = *k3;
            match &shared {
                // Blocks no pixel used hold no counts anywhere (every count is at most the
                // block's iteration count): only the used blocks need comparing.
                Some((c0, rc, lanes)) if groups.iter().all(|&g| a.block(g).n == c0[g]) => {
                    // What the general path below decides from the replicates' values,
                    // decided from the counts: no per-replicate values kept.
                    let (valid, pairs_some) = *masks.get_or_insert_with(|| shared_masks(rc, &k3));
                    let scratch = scratch.get_or_insert_with(|| lanes.scratch());
                    let p = LaneInput(a, &t, &cols, &groups, &k3, &valid);
                    lanes.add(&p, &mut acc, scratch);
                    for k in 0..Q {
                        if valid[k] {
                            cnt[k] += 1;
                            pairs_ok[k] &= pairs_some[k];
                        }
                    }
                    continue;
                }
                _ => {
                    for (r, d) in dels.iter().enumerate() {
                        v[r] = quantities(&without(a, &t, d), est, nf, n, lbar[r]);
                    }
                }
            }
            for k in 0..Q {
                if v[..singles].iter().all(|q| q[k].is_some()) {
                    cnt[k] += 1;
                    pairs_ok[k] &= v[singles..].iter().all(|q| q[k].is_some());
                    for (r, q) in v.iter().enumerate() {
                        acc[k * reps + r] += q[k].unwrap_or(0.0);
                    }
                }
            }
        }
        (acc, cnt, pairs_ok)
    };
    let parts = per_chunk(&lit, part);
    let mut acc = vec![0.0f64; Q * reps];
    let mut cnt = [0usize; Q];
    let mut pairs_ok = [true; Q];
    for (a, c, ok) in parts {
        for (s, x) in acc.iter_mut().zip(&a) {
            *s += x;
        }
        for k in 0..Q {
            cnt[k] += c[k];
            pairs_ok[k] &= ok[k];
        }
    }
    let tails = diagnose(&lit, nf, lbar[0]);
    let est_of = |k: usize| -> Est {
        if cnt[k] == 0 {
            return Est::default();
        }
        let theta = |r: usize| {
            let mean = acc[k * reps + r] / cnt[k] as f64;
            if k == 0 {
                mean
            } else {
                mean.max(0.0).sqrt()
            }
        };
        let sizes = if k == 5 { &m[1] } else { &m[0] };
        // The jackknifed value with block `skip` left out (or none).
        let jack_without = |skip: Option<usize>| {
            let (full, minus): (f64, Vec<(f64, f64)>) = match skip {
                None => (
                    theta(0),
                    groups
                        .iter()
                        .map(|&g| (sizes[g], theta(pos[g][g])))
                        .collect(),
                ),
                Some(s) => (
                    theta(pos[s][s]),
                    groups
                        .iter()
                        .filter(|&&h| h != s)
                        .map(|&h| (sizes[h], theta(pos[s][h])))
                        .collect(),
                ),
            };
            jackknife(full, &minus)
        };
        let d = tails[k];
        let (value, se) = match jack_without(None) {
            Some(j) if dels.len() > singles && pairs_ok[k] => {
                let outer: Option<Vec<(f64, f64)>> = groups
                    .iter()
                    .map(|&g| jack_without(Some(g)).map(|i| (sizes[g], i.value)))
                    .collect();
                let se = outer
                    .and_then(|o| jackknife(j.value, &o))
                    .map_or(j.se, |o| o.se);
                (j.value.max(0.0), Some(se))
            }
            Some(j) => (j.value.max(0.0), Some(j.se)),
            None => (theta(0), None),
        };
        Est {
            value: Some(value),
            se,
            khat: d.khat,
            reliable: d.reliable(),
        }
    };
    let mut r = RegionStats {
        pixels: lit.len(),
        l: est_of(0),
        term_interaction: est_of(1),
        term_camera: est_of(2),
        term_light: est_of(3),
        sigma_predicted: est_of(4),
        sigma_measured: est_of(5),
    };
    // A term whose coefficient vanishes everywhere (light at NB = 1, camera at NF = 1) is
    // exactly 0: nothing to diagnose, nothing to distrust.
    if lit.iter().all(|&(_, n)| n <= 1.0) {
        r.term_light.reliable = r.term_light.value.is_some();
    }
    if nf <= 1.0 {
        r.term_camera.reliable = r.term_camera.value.is_some();
    }
    r
}

/// Tail diagnoses of [L, interaction, camera, light, predicted, measured] over `pixels`.
/// Each pixel's draws are scaled by what one draw weighs in the region's mean: the term's
/// coefficient, the pixel's weight and 1/(its number of draws); L's draws by 1/L.
pub fn diagnose(pixels: &[(Pixel<'_>, f64)], nf: f64, lbar: f64) -> [Diagnosis; 6] {
    let fill = |chunk: &[(Pixel<'_>, f64)]| {
        let mut pools: [Pool; 6] = std::array::from_fn(|_| Pool::new());
        for &(a, n) in chunk {
            let l = a.totals().l();
            if l.is_nan() || l <= 0.0 {
                continue;
            }
            let t = &a.tails;
            let w = rel_weight(l, lbar);
            let (cd, pd, sd) = (t.camera_draws as f64, t.pair_draws as f64, t.s_draws as f64);
            let cam = (1.0 - 1.0 / nf) / n * w / cd;
            let light = (1.0 - 1.0 / n) / nf * w / pd;
            let inter = w / (nf * n * pd);
            pools[0].add(&t.s, sd, 1.0 / (l * sd));
            pools[1].add(&t.interaction[0], pd, inter);
            pools[2].add(&t.interaction[1], pd, inter);
            pools[3].add(&t.camera, cd, cam);
            pools[4].add(&t.light[0], pd, light);
            pools[5].add(&t.light[1], pd, light);
        }
        pools
    };
    // A tile of the tail map is one chunk, its six fits too small to be worth a task each; a
    // region's chunks are filled and its fits run in parallel.
    let d: Vec<Diagnosis> = if pixels.len() <= CHUNK {
        fill(pixels).iter_mut().map(|p| p.diagnose()).collect()
    } else {
        let mut pools: [Pool; 6] = std::array::from_fn(|_| Pool::new());
        for part in per_chunk(pixels, fill) {
            for (p, q) in pools.iter_mut().zip(part) {
                p.absorb(q);
            }
        }
        pools.par_iter_mut().map(|p| p.diagnose()).collect()
    };
    let l = d[0];
    let interaction = d[1].heavier(d[2]);
    let camera = d[3];
    let light = d[4].heavier(d[5]);
    // The predicted variance sums the three terms: its tail is its heaviest part's.
    let predicted = interaction.heavier(camera).heavier(light);
    // The measured variance averages (S - mean)^2, whose tail shape is twice S's.
    let measured = Diagnosis {
        khat: l.khat.map(|k| if k > 0.0 { 2.0 * k } else { k }),
        draws: l.draws,
    };
    [l, interaction, camera, light, predicted, measured]
}

/// Per-pixel shape of each term's tail [interaction, camera, light], each pooled over the
/// `tile` x `tile` tile that holds the pixel (NaN: not diagnosable).
pub fn tail_map(
    accum: &Accum,
    width: u32,
    height: u32,
    tile: u32,
    nf: f64,
    nb_of: impl Fn(usize) -> u32 + Sync,
) -> Vec<[f32; 3]> {
    let mut out = vec![[f32::NAN; 3]; accum.len()];
    // A pool that a pixel with fewer than MIN_PIXEL_DRAWS draws joins is not diagnosable, and
    // one that none joins has no draws: where no pixel has that many draws of the three terms
    // (a short run), every tile is NaN. One read of the counts, stopping at the first pixel
    // with enough (at once in a long run).
    let enough = |a: Pixel<'_>| {
        let t = &a.tails;
        super::tail::enough_draws(t.pair_draws.max(t.camera_draws) as f64)
    };
    if !accum.par_iter().any(enough) {
        return out;
    }
    let tiles: Vec<(u32, u32)> = (0..height)
        .step_by(tile as usize)
        .flat_map(|ty| (0..width).step_by(tile as usize).map(move |tx| (tx, ty)))
        .collect();
    let pixels_of = |(tx, ty): (u32, u32)| {
        (ty..(ty + tile).min(height))
            .flat_map(move |y| (tx..(tx + tile).min(width)).map(move |x| (y * width + x) as usize))
    };
    // Tiles are independent: diagnosed in parallel (each tile's result is its own).
    let shapes: Vec<[f32; 3]> = tiles
        .par_iter()
        .map(|&t| {
            let px = lit(pixels_of(t).map(|p| (accum.pixel(p), nb_of(p) as f64)));
            let lbar = px.iter().map(|(a, _)| a.totals().l()).sum::<f64>() / px.len().max(1) as f64;
            let d = diagnose(&px, nf, lbar);
            [d[1].khat, d[2].khat, d[3].khat].map(|k| k.map_or(f32::NAN, |k| k as f32))
        })
        .collect();
    for (&t, k) in tiles.iter().zip(shapes) {
        for p in pixels_of(t) {
            out[p] = k;
        }
    }
    out
}

/// The region's weighted sums of (alpha, beta, phi), each clamped at 0 per pixel, with
/// the weights of `region_stats` (or 1 if `absolute`): from all blocks, jackknife-corrected, and without
/// each block, for the optimiser and the range of its predicted speed-up.
#[derive(Clone, Debug, Default)]
pub struct WeightedSums {
    /// Bias-corrected sums.
    pub corrected: [f64; 3],
    /// From all blocks.
    pub full: [f64; 3],
    /// (iterations in block g, sums without block g) for the blocks that hold iterations.
    pub minus: Vec<(f64, [f64; 3])>,
    pub pixels: usize,
    /// The region's mean L (the weights' floor is relative to it).
    pub lbar: f64,
}

pub fn weighted_sums<'a>(
    pixels: impl Iterator<Item = Pixel<'a>>,
    est: Estimator,
    absolute: bool,
) -> WeightedSums {
    let pixels = lit(pixels.map(|a| (a, 0.0)));
    // A pixel counts only where its totals give the three moments (at NB = 1 no pixel's
    // do): where none does, nothing counts, and the passes below are spared.
    if !pixels
        .iter()
        .any(|(a, _)| a.totals().moments(est).abp().is_some())
    {
        return WeightedSums::default();
    }
    let m = first_pass(&pixels).m;
    let used: [bool; BLOCKS] = std::array::from_fn(|g| m[0][g] > 0.0);
    let lbar = mean_l(&pixels, &used);
    let parts = per_chunk(&pixels, |chunk| {
        let mut acc = [[0.0f64; 3]; BLOCKS + 1];
        let mut count = 0;
        for &(a, _) in chunk {
            let v = replicates(a, &used, |r, s| {
                let abp = s.moments(est).abp()?;
                let w = if absolute {
                    1.0
                } else {
                    rel_weight(s.l(), lbar[r])
                };
                Some(abp.map(|x| w * x.max(0.0)))
            });
            if v.iter().flatten().any(|q| q.is_none()) {
                continue;
            }
            count += 1;
            for (r, q) in v.iter().enumerate() {
                if let Some(Some(q)) = q {
                    for k in 0..3 {
                        acc[r][k] += q[k];
                    }
                }
            }
        }
        (acc, count)
    });
    let mut acc = [[0.0f64; 3]; BLOCKS + 1];
    let mut count = 0;
    for (a, c) in parts {
        count += c;
        for r in 0..=BLOCKS {
            for k in 0..3 {
                acc[r][k] += a[r][k];
            }
        }
    }
    let minus: Vec<(f64, [f64; 3])> = (0..BLOCKS)
        .filter(|&g| used[g])
        .map(|g| (m[0][g], acc[g + 1]))
        .collect();
    let corrected = std::array::from_fn(|k| {
        let reps: Vec<(f64, f64)> = minus.iter().map(|&(mg, s)| (mg, s[k])).collect();
        jackknife(acc[0][k], &reps).map_or(acc[0][k], |j| j.value.max(0.0))
    });
    WeightedSums {
        corrected,
        full: acc[0],
        minus,
        pixels: count,
        lbar: lbar[0],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Uniform draws in [0, 1) from a 64-bit LCG started at `seed` (fixed synthetic data).
    fn uniforms(mut seed: u64) -> impl FnMut() -> f64 {
        move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        }
    }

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
                    let b =
                        quantities_fixed(&s.x, &RepCounts::new(s.n), est, &Coefs::new(nf, n), 1.3);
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
            let slot = |g: Option<usize>| {
                g.map_or(0, |g| 1 + groups.iter().position(|&u| u == g).unwrap())
            };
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
                    b.x[k] = next() * 2.0 - 1.0;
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
}
