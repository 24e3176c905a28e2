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
    let (n0, c0): (_, [[u32; 6]; BLOCKS]) = (a0.totals().n, std::array::from_fn(|g| a0.counts(g)));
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
                    s[g] = b.value(sum::S);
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

mod lanes;
use lanes::*;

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
    // Long: one pass over the region's pixels computes every replicate (all blocks, each block
    // left out, each pair) with one scratch per thread; split, the passes would read the
    // accumulators again (the region statistics are the viewer's largest cost).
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
                    s -= a.block(*g).value(sum::S);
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
        let counts = |a: Pixel<'_>| -> [[u32; 6]; BLOCKS] { std::array::from_fn(|g| a.counts(g)) };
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
                Some((c0, rc, lanes)) if groups.iter().all(|&g| a.counts(g) == c0[g]) => {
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

mod weighted;
pub use weighted::{diagnose, tail_map, weighted_sums, WeightedSums, Weighting};

#[cfg(test)]
mod tests;
