//! The error of a render without a reference: its variance and the bias of its merges,
//! estimated from the run itself through the nested radii (docs/noise-model.md §8).
//!
//! Every merge is also counted within r/sqrt2 and r/2, with those radii's kernels and the
//! same MIS weight (camera_pass.rs): each iteration gives a pixel the differences
//! D1 = S(r) - S(r/sqrt2) and D2 = S(r/sqrt2) - S(r/2) of the same photons. Where the bias
//! of the estimate goes as c r^p,
//!     E[D1] = c r^p (1 - 2^(-p/2)),  E[D2] = 2^(-p/2) E[D1],
//! so the bias at r is E[D1] / (1 - 2^(-p/2)), and 2^p = E[D1]^2 / E[D2]^2. Over a region,
//! with the weights of the error split against a reference (reference.rs), here taken from
//! the render's own 3x3 neighbourhood without the pixel:
//!     M_k    = mean_p w_p E[D_k,p]^2, each E[D]^2 estimated by the mean's square less its
//!              variance (from the spread of the block means), so that noise is not read as
//!              bias;
//!     p      = log2(M_1 / M_2), clamped to [P_MIN, P_MAX];
//!     bias^2 = M_1 / (1 - 2^(-p/2))^2,
//! and the variance of the mean image as in the split, mean_p w_p Var(Y_p). The whole chain
//! is recomputed without each iteration block (the weights held at the whole run's) and
//! jackknifed for its standard errors; the values reported are the plug-in ones.
//! Where p's interval reaches below P_RELIABLE the factor is not known well (it grows without
//! bound as p falls): bias^2 is then M_1 alone, the lower bound the first difference sets,
//! and marked unreliable.

use crate::analysis::reference::ValueSe;
use crate::noise::{count, jackknife, Accum, BLOCKS};
use serde::Serialize;

/// The exponent's range. Below 2 the bias is that of an edge or a crease (a pixel that a
/// step in the density crosses has a bias of order r, a corner of the kernel's disc cut by
/// another surface less), 2 is a smooth density's curvature, above 2 only where the
/// curvature vanishes. Below 0.3 the factor exceeds 10: nothing measured that steep is
/// trusted.
pub const P_MIN: f64 = 0.3;
pub const P_MAX: f64 = 3.0;
/// Below this lower end of p's interval (p - 2 se) bias^2 is a lower bound.
pub const P_RELIABLE: f64 = 0.5;

/// bias(r) / E[D1] at exponent p.
pub fn factor(p: f64) -> f64 {
    1.0 / (1.0 - (-p / 2.0).exp2())
}

/// The error of the current mean image over a region, estimated without a reference.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ErrorEstimate {
    pub pixels: usize,
    /// mean_p w_p Var(Y_p): the noise the mean image still has.
    pub variance: ValueSe,
    /// The relative squared bias of the merges at the current radius.
    pub bias2: ValueSe,
    /// variance + bias^2.
    pub total: ValueSe,
    /// The exponent of the bias in r, as used (clamped); its se.
    pub p: ValueSe,
    /// Whether bias^2 stands above twice its standard error.
    pub resolved: bool,
    /// Whether bias^2 is known as a value (not only as a lower bound).
    pub reliable: bool,
}

/// One replicate's sums over the region: [M1, M2, variance].
type Parts = [f64; 3];

/// A replicate's (exponent as estimated, before clamping, bias^2, variance, M1); the
/// exponent None where not estimable.
type Chain = (Option<f64>, f64, f64, f64);

/// The estimate for a replicate's sums: bias^2 with the exponent clamped to [P_MIN, P_MAX]
/// (2 where it is not estimable), and M1, the square of the first difference alone.
fn chain(a: &Parts, np: f64) -> Chain {
    let (m1, m2, var) = (a[0] / np, a[1] / np, a[2] / np);
    let p_raw = (m1 > 0.0 && m2 > 0.0).then(|| (m1 / m2).log2());
    let p = p_raw.map_or(2.0, |x| x.clamp(P_MIN, P_MAX));
    (p_raw, m1 * factor(p).powi(2), var, m1)
}

/// The sums over a pixel's filled blocks that `Spread::mean_square` needs: iterations,
/// differences, their squares over the iterations, and the blocks counted. A replicate
/// without one block subtracts that block's terms (no second pass over the blocks).
#[derive(Clone, Copy, Default)]
struct Spread {
    s0: f64,
    s1: f64,
    s2: f64,
    g: f64,
}

impl Spread {
    fn of(n: &[f64; BLOCKS], d: &[f64; BLOCKS]) -> Spread {
        let mut s = Spread::default();
        for b in (0..BLOCKS).filter(|&b| n[b] > 0.0) {
            s.s0 += n[b];
            s.s1 += d[b];
            s.s2 += d[b] * d[b] / n[b];
            s.g += 1.0;
        }
        s
    }

    /// The same without block `b` (of `n` iterations summing to `d`; nothing if empty).
    fn without(self, n: f64, d: f64) -> Spread {
        if n <= 0.0 {
            return self;
        }
        Spread {
            s0: self.s0 - n,
            s1: self.s1 - d,
            s2: self.s2 - d * d / n,
            g: self.g - 1.0,
        }
    }

    /// The estimated square of the pixel's mean difference E[D]^2: the mean's square less
    /// its variance, the spread of the block means (between-block sum of squares over
    /// G - 1). None with fewer than two blocks.
    fn mean_square(self) -> Option<f64> {
        if self.g < 2.0 {
            return None;
        }
        let mean = self.s1 / self.s0;
        let ss = (self.s2 - self.s1 * mean).max(0.0);
        Some(mean * mean - ss / ((self.g - 1.0) * self.s0))
    }
}

/// `Spread::mean_square` of the blocks (n_g iterations summing to d_g), block `skip` left
/// out.
fn mean_square(n: &[f64; BLOCKS], d: &[f64; BLOCKS], skip: Option<usize>) -> Option<f64> {
    let s = Spread::of(n, d);
    match skip {
        Some(b) => s.without(n[b], d[b]),
        None => s,
    }
    .mean_square()
}

/// The error of the mean image over the pixels `idx` of a `width` x `height` render, from
/// its nested-radius sums and its measured variance. None where fewer than three blocks hold
/// iterations (no spread to tell noise from bias) or the region is dark.
pub fn error_estimate(
    accum: &Accum,
    width: u32,
    height: u32,
    idx: impl Iterator<Item = usize>,
) -> Option<ErrorEstimate> {
    let idx: Vec<usize> = idx.collect();
    let wts = split_weights(accum, width, height, &idx)?;
    error_estimate_weighted(accum, &idx, &wts)
}

/// The error split's weights for the pixels `idx` (reference.rs): 1 / (m_p^2 + eps), m_p the
/// mean of the render's own 3x3 neighbours of p without p, eps (1% of the region's mean)^2.
/// None where the region is empty or dark.
pub fn split_weights(accum: &Accum, width: u32, height: u32, idx: &[usize]) -> Option<Vec<f64>> {
    let y: Vec<f64> = accum.iter().map(|a| a.totals().l()).collect();
    let mean_y = idx.iter().map(|&p| y[p]).sum::<f64>() / idx.len().max(1) as f64;
    if idx.is_empty() || mean_y <= 0.0 || !mean_y.is_finite() {
        return None;
    }
    let eps = (0.01 * mean_y).powi(2).max(f64::MIN_POSITIVE);
    Some(crate::analysis::reference::neighbour_weights(
        &y, width, height, idx, eps,
    ))
}

/// `error_estimate` with the pixels' weights given (`wts[k]` for pixel `idx[k]`): the
/// radius decision weighs the bias as the plan weighs the variance, so that the two add.
pub fn error_estimate_weighted(accum: &Accum, idx: &[usize], wts: &[f64]) -> Option<ErrorEstimate> {
    if idx.is_empty() || idx.len() != wts.len() {
        return None;
    }
    let written: Vec<usize> = (0..BLOCKS).filter(|&g| accum.written(g)).collect();
    let mut sizes = [0.0f64; BLOCKS];
    for &p in idx {
        for &g in &written {
            sizes[g] = sizes[g].max(accum.pixel(p).block(g).n[count::ALL] as f64);
        }
    }
    if sizes.iter().filter(|&&s| s > 0.0).count() < 3 {
        return None;
    }
    let pos: Vec<usize> = (0..idx.len()).collect();
    // Per replicate (0: all blocks, g + 1: without block g), fixed chunks added in order.
    let parts = crate::noise::region::per_chunk(&pos, |chunk| {
        let mut acc = [[0.0f64; 3]; BLOCKS + 1];
        for &q in chunk {
            let a = accum.pixel(idx[q]);
            let w = wts[q];
            let mut n = [0.0; BLOCKS];
            let mut d = [[0.0; BLOCKS]; 2];
            for &g in &written {
                let b = a.block(g);
                n[g] = b.n[count::ALL] as f64;
                d[0][g] = b.d[0] as f64;
                d[1][g] = b.d[1] as f64;
            }
            let spread = [Spread::of(&n, &d[0]), Spread::of(&n, &d[1])];
            let t = a.totals();
            for (r, skip) in
                std::iter::once((0, None)).chain(written.iter().map(|&g| (g + 1, Some(g))))
            {
                let s = match skip {
                    None => t,
                    Some(g) => t.minus(&a.block(g).sums()),
                };
                let nn = s.n[count::ALL];
                if nn <= 0.0 {
                    continue;
                }
                for k in 0..2 {
                    let sp = match skip {
                        Some(g) => spread[k].without(n[g], d[k][g]),
                        None => spread[k],
                    };
                    acc[r][k] += w * sp.mean_square().unwrap_or(0.0);
                }
                acc[r][2] += w * s.var_measured().map_or(0.0, |v| v / nn);
            }
        }
        acc
    });
    let mut acc = [[0.0f64; 3]; BLOCKS + 1];
    for a in parts {
        for r in 0..=BLOCKS {
            for k in 0..3 {
                acc[r][k] += a[r][k];
            }
        }
    }
    let np = idx.len() as f64;
    let full = chain(&acc[0], np);
    let reps: Vec<(f64, Chain)> = (0..BLOCKS)
        .filter(|&g| sizes[g] > 0.0)
        .map(|g| (sizes[g], chain(&acc[g + 1], np)))
        .collect();
    let jack = |value: f64, f: &dyn Fn(&Chain) -> Option<f64>| {
        let minus: Option<Vec<(f64, f64)>> =
            reps.iter().map(|(m, c)| f(c).map(|x| (*m, x))).collect();
        ValueSe {
            value: Some(value),
            se: minus
                .and_then(|m| jackknife::jackknife(value, &m))
                .map(|j| j.se),
        }
    };
    let (p, _, var, _) = full;
    // The exponent's se from the replicates' exponents as estimated (clamping them would
    // shrink it); reported clamped. Known only where every replicate has one.
    let p_raw = p.map(|pv| jack(pv, &|c| c.0));
    // Reliable: the exponent's interval stays above P_RELIABLE. Otherwise the factor is not
    // known (it grows without bound as p falls), and bias^2 is given as the lower bound the
    // first difference alone sets: the bias is D1 + D2 + ..., terms of one sign where it
    // goes as a power of r, so at least D1 (the factor's least value, 1, as p grows).
    let reliable = matches!(
        p_raw.map(|x| (x.value, x.se)),
        Some((Some(v), Some(s))) if v - 2.0 * s >= P_RELIABLE
    );
    let bias2 = if reliable {
        jack(full.1, &|c| Some(c.1))
    } else {
        jack(full.3, &|c| Some(c.3))
    };
    let pick = |c: &Chain| if reliable { c.1 } else { c.3 };
    let variance = jack(var, &|c| Some(c.2));
    let total = jack(pick(&full) + var, &|c| Some(pick(c) + c.2));
    let resolved = matches!((bias2.value, bias2.se), (Some(b), Some(s)) if b > 2.0 * s);
    let p = match p_raw {
        Some(x) => ValueSe {
            value: x.value.map(|v| v.clamp(P_MIN, P_MAX)),
            se: x.se,
        },
        None => ValueSe::default(),
    };
    Some(ErrorEstimate {
        pixels: idx.len(),
        variance,
        bias2,
        total,
        p,
        resolved,
        reliable,
    })
}

/// Half the side of the box over which `bias_map` pools pixels (5 x 5).
pub const MAP_RADIUS: usize = 2;

/// Per pixel, bias^2 over the variance of the mean, both pooled over the 5 x 5 box around
/// it (raw per-pixel estimates of the bias are noise), with the region's exponent `p`: the
/// ratio of the box's summed bias^2 estimates to its summed variances; NaN where the box has
/// no measured variance or too few blocks. A map to see where the bias dominates, not a
/// per-pixel measurement.
pub fn bias_map(accum: &Accum, width: u32, height: u32, p: f64) -> Vec<f32> {
    use rayon::prelude::*;
    let f2 = factor(p.clamp(P_MIN, P_MAX)).powi(2);
    let written: Vec<usize> = (0..BLOCKS).filter(|&g| accum.written(g)).collect();
    // Per pixel (bias^2, variance of the mean), unpooled.
    let parts: Vec<(f64, f64)> = accum
        .par_iter()
        .map(|a| {
            let (mut n, mut d) = ([0.0; BLOCKS], [0.0; BLOCKS]);
            for &g in &written {
                let b = a.block(g);
                n[g] = b.n[count::ALL] as f64;
                d[g] = b.d[0] as f64;
            }
            let t = a.totals();
            let v = t
                .var_measured()
                .map_or(f64::NAN, |v| v / t.n[count::ALL].max(1.0));
            (mean_square(&n, &d, None).map_or(f64::NAN, |m| m * f2), v)
        })
        .collect();
    let (w, h) = (width as usize, height as usize);
    (0..w * h)
        .into_par_iter()
        .map(|q| {
            let (x0, y0) = (q % w, q / w);
            let (mut b, mut v) = (0.0, 0.0);
            for y in y0.saturating_sub(MAP_RADIUS)..(y0 + MAP_RADIUS + 1).min(h) {
                for x in x0.saturating_sub(MAP_RADIUS)..(x0 + MAP_RADIUS + 1).min(w) {
                    let (pb, pv) = parts[y * w + x];
                    if pb.is_finite() && pv.is_finite() {
                        b += pb;
                        v += pv;
                    }
                }
            }
            if v > 0.0 {
                (b.max(0.0) / v) as f32
            } else {
                f32::NAN
            }
        })
        .collect()
}

impl ErrorEstimate {
    /// What helps, in one line.
    pub fn advice(&self) -> String {
        let (Some(b), Some(v)) = (self.bias2.value, self.variance.value) else {
            return "the error is not estimable yet".into();
        };
        if !self.resolved {
            return "no bias resolved (bias^2 within twice its se of 0): more rays help".into();
        }
        let bound = if self.reliable {
            ""
        } else {
            " (a lower bound)"
        };
        if b > v {
            format!(
                "the bias dominates{bound}: a smaller radius helps, more rays do not \
                 (bias^2 {:.0}% of the total)",
                100.0 * b / (b + v)
            )
        } else {
            format!(
                "the noise dominates: more rays help (bias^2{bound} {:.0}% of the total)",
                100.0 * b / (b + v)
            )
        }
    }

    /// The estimate as one line of text.
    pub fn line(&self) -> String {
        let f = |x: &ValueSe| match (x.value, x.se) {
            (Some(v), Some(s)) => format!("{v:.3e} ± {s:.1e}"),
            (Some(v), None) => format!("{v:.3e} ± ?"),
            _ => "not estimable".into(),
        };
        let p = match (self.p.value, self.p.se) {
            (Some(v), Some(s)) => format!("p {v:.2} ± {s:.2}"),
            (Some(v), None) => format!("p {v:.2} ± ?"),
            _ => "p not estimable".into(),
        };
        format!(
            "estimated rel MSE {} = variance {} + bias^2 {}{} ({p})",
            f(&self.total),
            f(&self.variance),
            f(&self.bias2),
            if self.reliable || !self.resolved {
                ""
            } else {
                " (lower bound)"
            },
        )
    }
}

pub mod ladder;

#[cfg(test)]
mod tests;
