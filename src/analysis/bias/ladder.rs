//! The bias across the radii that `suggest --budget` pilots (docs/noise-model.md §9).
//!
//! The pilots at the radii tried trace the same paths: the random streams depend on the
//! seed, the iteration and the path, not on the radius, and every pilot runs the same design
//! of counts. So the difference of two pilots' pixel means estimates the difference of their
//! estimators' biases with little noise: the same
//! photons and camera paths, merged within two radii. Where the bias goes as c r^p, the step
//! between neighbouring radii f_k < f_{k+1} has
//!     E[Y_{k+1} - Y_k] = c (f_{k+1}^p - f_k^p),
//! and over a region, with the per-pixel squares estimated as in `error_estimate` (the mean
//! difference's square less its variance, from the spread of the block means),
//!     Q_k = mean_p w_p E[Y_{k+1} - Y_k]^2 = C (f_{k+1}^p - f_k^p)^2,   C = mean_p w_p c_p^2.
//! p and C are fitted to the Q_k in logs (on a ladder of equal ratios the log Q_k lie on a line
//! of slope 2p in log f), and bias^2(f) = C f^(2p) at every radius. A constant part of the
//! bias, one that does not change with the radius, cancels in every step: what is estimated is
//! the radius's part. The whole chain is recomputed without each iteration block and
//! jackknifed. Compared with the nested radii of one pilot (which span a factor 2), the
//! ladder spans the radii tried.

use super::{Spread, P_MAX, P_MIN, P_RELIABLE};
use crate::analysis::reference::ValueSe;
use crate::noise::{count, jackknife, sum, Accum, BLOCKS};
use serde::Serialize;

/// One pilot's per-block sums over the region's pixels: the iterations and the luminance
/// estimates summed per block, pixel by pixel in the region's order.
#[derive(Clone, Debug)]
pub struct Rung {
    pub factor: f64,
    n: Vec<[f64; BLOCKS]>,
    s: Vec<[f64; BLOCKS]>,
}

impl Rung {
    /// The sums of a pilot at radius `factor` times the scene's, over the pixels `idx`.
    pub fn of(accum: &Accum, idx: &[usize], factor: f64) -> Rung {
        let mut n = Vec::with_capacity(idx.len());
        let mut s = Vec::with_capacity(idx.len());
        for &p in idx {
            let a = accum.pixel(p);
            let (mut np, mut sp) = ([0.0; BLOCKS], [0.0; BLOCKS]);
            for g in (0..BLOCKS).filter(|&g| accum.written(g)) {
                let b = a.block(g);
                np[g] = b.n[count::ALL] as f64;
                sp[g] = b.value(sum::S);
            }
            n.push(np);
            s.push(sp);
        }
        Rung { factor, n, s }
    }
}

/// The ladder's estimate.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Ladder {
    /// The factors, in increasing order; `bias2` and the steps follow it.
    pub factors: Vec<f64>,
    /// The exponent as used (clamped to [P_MIN, P_MAX]) and its se.
    pub p: ValueSe,
    /// bias^2 at each radius, C f^(2p).
    pub bias2: Vec<ValueSe>,
    /// Q_k, the mean square of the step from radius k to k + 1.
    pub steps: Vec<ValueSe>,
    /// Per radius below the scene's (factor f < 1): the mean square of the step from it to
    /// the scene's radius, mean_p w_p E[Y_1 - Y_f]^2 = C (1 - f^p)^2, so that the scene
    /// radius's bias^2 C is at least this over (1 - f^P_MAX)^2 whatever p is.
    pub below: Vec<(f64, ValueSe)>,
    /// p's interval lies above P_RELIABLE and two steps at least are resolved.
    pub reliable: bool,
}

/// A fit: (p as fitted, p as used, C at it).
type Fit = (f64, f64, f64);

/// The exponent over [0.05, 6] and C that fit `q` in logs (the steps with Q_k > 0, each with
/// weight `wk[k]`), and C at the exponent clamped to [P_MIN, P_MAX]: (p as fitted, p as used,
/// C at it). None with fewer than two positive steps.
fn fit(q: &[f64], f: &[f64], wk: &[f64], use_k: &[bool]) -> Option<Fit> {
    let used: Vec<usize> = (0..q.len()).filter(|&k| use_k[k]).collect();
    // The steps the whole run fits, in every replicate (a replicate without one of them
    // has no fit: its spread then makes the se unknown, not small).
    if used.len() < 2 || used.iter().any(|&k| q[k] <= 0.0) {
        return None;
    }
    // log C and the residual at exponent p.
    let at = |p: f64| {
        let g: Vec<f64> = used
            .iter()
            .map(|&k| 2.0 * (f[k + 1].powf(p) - f[k].powf(p)).abs().max(1e-300).ln())
            .collect();
        let sw: f64 = used
            .iter()
            .map(|&k| wk[k])
            .sum::<f64>()
            .max(f64::MIN_POSITIVE);
        let lc = used
            .iter()
            .zip(&g)
            .map(|(&k, gk)| wk[k] * (q[k].ln() - gk))
            .sum::<f64>()
            / sw;
        let res: f64 = used
            .iter()
            .zip(&g)
            .map(|(&k, gk)| wk[k] * (q[k].ln() - lc - gk).powi(2))
            .sum();
        (res, lc)
    };
    let grid = |lo: f64, hi: f64, steps: usize| {
        (0..=steps)
            .map(|i| lo + (hi - lo) * i as f64 / steps as f64)
            .min_by(|&a, &b| at(a).0.total_cmp(&at(b).0))
            .expect("a grid")
    };
    let coarse = grid(0.05, 6.0, 595);
    let p_raw = grid((coarse - 0.01).max(0.05), (coarse + 0.01).min(6.0), 200);
    let p = p_raw.clamp(P_MIN, P_MAX);
    Some((p_raw, p, at(p).1.exp()))
}

/// The ladder over the rungs (each pilot's sums over the same pixels), `wts` the pixels'
/// weights. None with fewer than three rungs, or fewer than three blocks in common.
pub fn ladder(rungs: &[Rung], wts: &[f64]) -> Option<Ladder> {
    let mut order: Vec<usize> = (0..rungs.len()).collect();
    order.sort_by(|&a, &b| rungs[a].factor.total_cmp(&rungs[b].factor));
    let r: Vec<&Rung> = order.iter().map(|&k| &rungs[k]).collect();
    let m = r.len();
    let np = wts.len();
    if m < 3 || np == 0 || r.iter().any(|x| x.n.len() != np) {
        return None;
    }
    let f: Vec<f64> = r.iter().map(|x| x.factor).collect();
    // The blocks every rung filled, and their sizes (the most iterations of any pixel).
    let mut sizes = [0.0f64; BLOCKS];
    for (g, size) in sizes.iter_mut().enumerate() {
        if r.iter().all(|x| x.n.iter().any(|n| n[g] > 0.0)) {
            *size = r[0].n.iter().map(|n| n[g]).fold(0.0, f64::max);
        }
    }
    let blocks: Vec<usize> = (0..BLOCKS).filter(|&g| sizes[g] > 0.0).collect();
    if blocks.len() < 3 {
        return None;
    }
    let pos: Vec<usize> = (0..np).collect();
    // Per replicate (0: all blocks, g + 1: without block g), per step: sum_p w_p E[D]^2.
    // The steps between neighbours, then from each smaller radius to the scene's (factor 1).
    let base = f.iter().position(|&x| x == 1.0);
    let mut pairs: Vec<(usize, usize)> = (0..m - 1).map(|k| (k, k + 1)).collect();
    if let Some(b) = base {
        pairs.extend((0..b).map(|k| (k, b)));
    }
    let np_pairs = pairs.len();
    let parts = crate::noise::region::per_chunk(&pos, |chunk| {
        let mut acc = vec![vec![0.0f64; np_pairs]; BLOCKS + 1];
        for &q in chunk {
            for (k, &(i, j)) in pairs.iter().enumerate() {
                let (a, b) = (r[i], r[j]);
                // A pixel whose rungs counted different iterations (a partial last
                // iteration) has no step.
                if blocks.iter().any(|&g| a.n[q][g] != b.n[q][g]) {
                    continue;
                }
                let (mut n, mut d) = ([0.0; BLOCKS], [0.0; BLOCKS]);
                for &g in &blocks {
                    n[g] = a.n[q][g];
                    d[g] = b.s[q][g] - a.s[q][g];
                }
                let sp = Spread::of(&n, &d);
                acc[0][k] += wts[q] * sp.mean_square().unwrap_or(0.0);
                for &g in &blocks {
                    acc[g + 1][k] += wts[q] * sp.without(n[g], d[g]).mean_square().unwrap_or(0.0);
                }
            }
        }
        acc
    });
    let mut acc = vec![vec![0.0f64; np_pairs]; BLOCKS + 1];
    for a in parts {
        for (x, y) in acc.iter_mut().zip(a) {
            for (u, v) in x.iter_mut().zip(y) {
                *u += v;
            }
        }
    }
    let q: Vec<Vec<f64>> = acc
        .iter()
        .map(|x| x.iter().map(|v| v / np as f64).collect())
        .collect();
    let steps_all: Vec<ValueSe> = (0..np_pairs)
        .map(|k| {
            let minus: Vec<(f64, f64)> = blocks.iter().map(|&g| (sizes[g], q[g + 1][k])).collect();
            ValueSe {
                value: Some(q[0][k]),
                se: jackknife::jackknife(q[0][k], &minus).map(|j| j.se),
            }
        })
        .collect();
    let steps: Vec<ValueSe> = steps_all[..m - 1].to_vec();
    let below: Vec<(f64, ValueSe)> = pairs[m - 1..]
        .iter()
        .zip(&steps_all[m - 1..])
        .map(|(&(i, _), &v)| (f[i], v))
        .collect();
    // Each step weighted in the fit by its precision in logs, (Q / se)^2, the same in every
    // replicate: a step lost in its noise hardly counts.
    let wk: Vec<f64> = steps
        .iter()
        .map(|s| match (s.value, s.se) {
            (Some(v), Some(e)) if v > 0.0 => (v / e.max(1e-6 * v)).powi(2),
            _ => 1.0,
        })
        .collect();
    let use_k: Vec<bool> = q[0][..m - 1].iter().map(|&x| x > 0.0).collect();
    let (p_raw, p, c) = fit(&q[0][..m - 1], &f, &wk, &use_k)?;
    let reps: Vec<(f64, Option<Fit>)> = blocks
        .iter()
        .map(|&g| (sizes[g], fit(&q[g + 1][..m - 1], &f, &wk, &use_k)))
        .collect();
    let jack = |value: f64, pick: &dyn Fn(&Fit) -> f64| {
        let minus: Option<Vec<(f64, f64)>> = reps
            .iter()
            .map(|(s, x)| x.as_ref().map(|x| (*s, pick(x))))
            .collect();
        ValueSe {
            value: Some(value),
            se: minus
                .and_then(|m| jackknife::jackknife(value, &m))
                .map(|j| j.se),
        }
    };
    let p_se = jack(p_raw, &|x| x.0).se;
    let bias2: Vec<ValueSe> = (0..m)
        .map(|i| jack(c * f[i].powf(2.0 * p), &|x| x.2 * f[i].powf(2.0 * x.1)))
        .collect();
    let resolved = steps
        .iter()
        .filter(|s| matches!((s.value, s.se), (Some(v), Some(e)) if v > 2.0 * e))
        .count();
    // (and the exponent inside the model's range: the bounds drawn from the steps assume it)
    let reliable =
        resolved >= 2 && p_raw <= P_MAX && matches!(p_se, Some(s) if p_raw - 2.0 * s >= P_RELIABLE);
    Some(Ladder {
        factors: f,
        p: ValueSe {
            value: Some(p),
            se: p_se,
        },
        bias2,
        steps,
        below,
        reliable,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Purpose, Rng};

    /// Rungs of synthetic block sums: per pixel a bias c_p f^p (c_p of either sign, one
    /// exponent), shared noise (the same paths at every radius) and a little noise of each
    /// rung's own, 16 blocks of `per` iterations.
    fn rungs(p: f64, seed: u64, own: f64) -> (Vec<Rung>, Vec<f64>, f64) {
        let mut rng = Rng::new(seed, 0, Purpose::PathTracer, 0);
        let mut u = || rng.uniform() as f64;
        let mut gauss = move || {
            let (a, b) = (u().max(1e-12), u());
            (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
        };
        let factors = [0.5, 0.5f64.sqrt(), 1.0, 2f64.sqrt(), 2.0];
        let (pixels, per) = (400, 4.0);
        let c: Vec<f64> = (0..pixels)
            .map(|k| if k % 3 == 0 { -0.02 } else { 0.01 } * (1.0 + 0.5 * (k % 7) as f64 / 7.0))
            .collect();
        let truth_c = c.iter().map(|x| x * x).sum::<f64>() / pixels as f64;
        let mut out: Vec<Rung> = factors
            .iter()
            .map(|&f| Rung {
                factor: f,
                n: vec![[per; BLOCKS]; pixels],
                s: vec![[0.0; BLOCKS]; pixels],
            })
            .collect();
        for q in 0..pixels {
            for g in 0..BLOCKS {
                let shared = gauss() * 0.5 * per.sqrt();
                for rung in out.iter_mut() {
                    let mean = 1.0 + c[q] * rung.factor.powf(p);
                    rung.s[q][g] = per * mean + shared + own * gauss() * per.sqrt();
                }
            }
        }
        (out, vec![1.0; pixels], truth_c)
    }

    /// The exponent and bias^2 at each radius cover their truth within 2 se in most seeds,
    /// for p = 2 and p = 1; a bias that does not change with the radius is not read from
    /// the shared noise (the steps are not resolved, and it is not reliable).
    #[test]
    fn the_ladder_recovers_a_known_exponent() {
        for p in [2.0, 1.0] {
            let (mut hit_p, mut hit_b, seeds) = (0, 0, 30);
            for seed in 0..seeds {
                let (r, w, c) = rungs(p, 100 + seed, 0.002);
                let l = ladder(&r, &w).unwrap();
                let (pv, ps) = (l.p.value.unwrap(), l.p.se.unwrap());
                hit_p += ((pv - p).abs() <= 2.0 * ps) as u32;
                let b = &l.bias2[4];
                let truth = c * 2f64.powf(2.0 * p);
                hit_b += ((b.value.unwrap() - truth).abs() <= 2.0 * b.se.unwrap()) as u32;
                assert!(l.reliable, "p {p} seed {seed}: {l:?}");
            }
            eprintln!("p {p}: p covered in {hit_p}, bias^2 in {hit_b} of {seeds}");
            // 2 se covers 95% of a normal estimate: at least 24 of 30 (binomial 1% tail).
            assert!(
                hit_p >= 24 && hit_b >= 24,
                "p {p}: {hit_p} {hit_b} of {seeds}"
            );
        }
        let (r, w, _) = rungs(0.0, 7, 0.002);
        let l = ladder(&r, &w);
        assert!(l.as_ref().is_none_or(|l| !l.reliable), "{l:?}");
    }
}
