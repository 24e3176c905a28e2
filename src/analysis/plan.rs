//! What the optimiser says about a render's accumulated components: the suggestion (uniform
//! counts with their speed-up range and reliability), the regularised per-pixel components
//! and the per-pixel NB map. `bdpm render`, `bdpm suggest` and the viewer's worker share it.

use crate::analysis::optimise::{self, Bounds, Component};
use crate::analysis::robust;
use crate::analysis::timing::TimingModel;
use crate::noise::region::{rel_weight, Weighting};
use crate::noise::Sums;
use crate::render::{Renderer, MEMORY_LIMIT};
use anyhow::{bail, Result};
use rayon::prelude::*;
use serde::Serialize;

#[derive(Serialize, Clone, Debug)]
pub struct Suggestion {
    pub nf: u64,
    pub nb: u32,
    /// The merge radius the suggestion is made at (scene units): the render's, or the one
    /// `suggest --budget` chose.
    pub radius: f64,
    /// The optimum lies on the edge of the trusted range: apply it and suggest again.
    pub at_trust_edge: bool,
    pub predicted_speedup: f64,
    /// predicted_speedup +- 2 jackknife standard errors over the iteration blocks (None:
    /// fewer than two blocks).
    pub predicted_speedup_range: Option<[f64; 2]>,
    /// Every term of the region passed its tail diagnosis.
    pub reliable: bool,
    /// The guaranteed speed-up (`robust`) clears MIN_GAIN: a change is worth making.
    pub change_recommended: bool,
    /// The same as `change_recommended`.
    pub recommended: bool,
    /// The minimum of the speed-up over the box of the terms' and the timing model's errors
    /// (`robust::guarantee`): heavy-tailed terms may be underestimated without limit.
    pub guaranteed_speedup: f64,
    /// What made or blocked the decision, in words.
    pub decided_by: String,
    /// Per term (interaction, camera, light): the speed-up if that term were all the noise.
    pub ceilings: [Option<f64>; 3],
    pub nf_range: [u64; 2],
    pub nb_range: [u32; 2],
    pub seconds_to_target_current: f64,
    pub seconds_to_target_suggested: f64,
    /// Region mean of w sigma^2 for one iteration, predicted at the current and suggested counts.
    pub variance_current: f64,
    pub variance_suggested: f64,
    /// Predicted seconds per iteration at the current and suggested counts.
    pub seconds_per_iteration_current: f64,
    pub seconds_per_iteration_suggested: f64,
    pub per_pixel: Option<PerPixel>,
    /// The region's weighted sums and the search box the suggestion was made from.
    #[serde(skip)]
    pub sums: optimise::Sums,
    #[serde(skip)]
    pub bounds: Bounds,
    /// Each term's box of scalings (`term_boxes`), for decisions made from this suggestion.
    #[serde(skip)]
    pub boxes: [(f64, f64, bool); 3],
}

impl Suggestion {
    /// What the suggestion recommends, and why: a change only when its guaranteed speed-up
    /// clears MIN_GAIN.
    pub fn recommendation(&self) -> String {
        if self.change_recommended {
            format!(
                "recommended: NF {}, NB {} ({})",
                self.nf, self.nb, self.decided_by
            )
        } else {
            format!("keep the current counts: {}", self.decided_by)
        }
    }
}

#[derive(Serialize, Clone, Debug)]
pub struct PerPixel {
    pub nf: u64,
    /// Mean NB over the whole map (every pixel the render traces).
    pub nb_mean: f64,
    pub predicted_speedup: f64,
    /// The map's guaranteed speed-up over the uniform suggestion (the same box as the
    /// uniform decision's).
    pub guaranteed_over_uniform: f64,
    /// The map beats the uniform suggestion by MIN_GAIN, guaranteed: only then is it
    /// recommended ("uniform counts suffice here" otherwise).
    pub recommended: bool,
    /// Half-width of the box the per-pixel components were smoothed over, chosen by
    /// cross-validation between odd and even blocks (null: the region's mean).
    pub smoothing: Option<u32>,
}

/// The region's pixels with estimable components, their weights (`rel_weight`, or 1 for
/// `Weighting::Absolute`) and
/// their components regularised for the per-pixel allocation (premultiplied by the weight:
/// `Component::w` is 1).
pub struct PixelComponents {
    pub idx: Vec<usize>,
    pub weights: Vec<f64>,
    pub comps: Vec<Component>,
    /// Half-width of the box the components were smoothed over (None: the region's mean).
    pub smoothing: Option<u32>,
}

/// Candidate half-widths of the smoothing box; None is the whole region (uniform).
const SMOOTHING: [Option<u32>; 7] = [Some(0), Some(1), Some(2), Some(4), Some(8), Some(16), None];

/// Box-smooth `v` (NaN: no value) over a w x h grid with half-width `r` (None: global mean).
fn smooth(v: &[f64], w: usize, h: usize, r: Option<u32>) -> Vec<f64> {
    let Some(r) = r else {
        let (s, n) = v
            .iter()
            .filter(|x| !x.is_nan())
            .fold((0.0, 0.0), |a, &x| (a.0 + x, a.1 + 1.0));
        let m = if n > 0.0 { s / n } else { f64::NAN };
        return v
            .iter()
            .map(|x| if x.is_nan() { f64::NAN } else { m })
            .collect();
    };
    // Summed-area tables of values and of counts.
    let mut sv = vec![0.0; (w + 1) * (h + 1)];
    let mut sn = vec![0.0; (w + 1) * (h + 1)];
    for y in 0..h {
        for x in 0..w {
            let q = v[y * w + x];
            let (a, c) = if q.is_nan() { (0.0, 0.0) } else { (q, 1.0) };
            let i = (y + 1) * (w + 1) + x + 1;
            sv[i] = a + sv[i - 1] + sv[i - (w + 1)] - sv[i - w - 2];
            sn[i] = c + sn[i - 1] + sn[i - (w + 1)] - sn[i - w - 2];
        }
    }
    let r = r as usize;
    let mut out = vec![f64::NAN; v.len()];
    for y in 0..h {
        for x in 0..w {
            if v[y * w + x].is_nan() {
                continue;
            }
            let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(w));
            let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(h));
            let rect = |t: &[f64]| {
                t[y1 * (w + 1) + x1] - t[y0 * (w + 1) + x1] - t[y1 * (w + 1) + x0]
                    + t[y0 * (w + 1) + x0]
            };
            out[y * w + x] = rect(&sv) / rect(&sn);
        }
    }
    out
}

/// The smoothing whose estimate from one half of the blocks best predicts the other half
/// (squared error of the Neyman score w (alpha/NF + beta), both ways round): the data
/// choose how much spatial structure they support. None (uniform) without two halves.
pub fn choose_smoothing(odd: &[f64], even: &[f64], w: usize, h: usize) -> Option<u32> {
    let mut best = (f64::INFINITY, None);
    for r in SMOOTHING {
        let (so, se) = (smooth(odd, w, h, r), smooth(even, w, h, r));
        let mut e = 0.0;
        let mut any = false;
        for p in 0..odd.len() {
            if !odd[p].is_nan() && !even[p].is_nan() {
                e += (so[p] - even[p]).powi(2) + (se[p] - odd[p]).powi(2);
                any = true;
            }
        }
        if any && e < best.0 {
            best = (e, r);
        }
    }
    best.1
}

/// Components of the region's pixels, regularised (see `PixelComponents`), scaled so that
/// their sums are the jackknife-corrected region sums `target` [alpha, beta, phi].
pub fn components(
    r: &Renderer,
    roi: [u32; 4],
    weighting: Weighting,
    target: [f64; 3],
    lbar: f64,
) -> PixelComponents {
    let est = r.settings.estimator;
    let nf = r.settings.nf as f64;
    let (w, h) = ((roi[2] - roi[0]) as usize, (roi[3] - roi[1]) as usize);
    let nan3 = [f64::NAN; 3];
    // w abp from a set of sums, NaN where not estimable.
    let wabp = |s: &Sums| -> [f64; 3] {
        let l = s.l();
        match s.moments(est).abp() {
            Some(abp) if l > 0.0 => {
                let wt = match weighting {
                    Weighting::Absolute => 1.0,
                    Weighting::Relative => rel_weight(l, lbar),
                };
                abp.map(|x| wt * x)
            }
            _ => nan3,
        }
    };
    let score = |c: [f64; 3]| c[0] / nf + c[1];
    // Per pixel, in parallel (in pixel order): the components from all blocks and from the
    // odd and the even blocks.
    let all = crate::noise::count::ALL;
    let pixels: Vec<usize> = r.roi_pixels(roi).collect();
    let rows: Vec<([f64; 3], f64, f64, [bool; 2])> = pixels
        .par_iter()
        .map(|&p| {
            let a = r.accum.pixel(p);
            let t = a.totals();
            let mut hs = [Sums::default(); 2];
            for (g, b) in a.filled_blocks() {
                hs[g % 2].add(&b.sums());
            }
            (
                wabp(&t),
                score(wabp(&hs[1])),
                score(wabp(&hs[0])),
                [hs[0].n[all] > 0.0, hs[1].n[all] > 0.0],
            )
        })
        .collect();
    let full: Vec<[f64; 3]> = rows.iter().map(|r| r.0).collect();
    let odd: Vec<f64> = rows.iter().map(|r| r.1).collect();
    let even: Vec<f64> = rows.iter().map(|r| r.2).collect();
    let halves = rows
        .iter()
        .fold([false; 2], |h, r| [h[0] || r.3[0], h[1] || r.3[1]]);
    drop(rows);
    let smoothing = if halves[0] && halves[1] {
        choose_smoothing(&odd, &even, w, h)
    } else {
        None
    };
    let fields: Vec<Vec<f64>> = (0..3)
        .map(|k| {
            let v: Vec<f64> = full.iter().map(|c| c[k]).collect();
            smooth(&v, w, h, smoothing)
        })
        .collect();
    let mut out = PixelComponents {
        idx: Vec::new(),
        weights: Vec::new(),
        comps: Vec::new(),
        smoothing,
    };
    for (q, p) in r.roi_pixels(roi).enumerate() {
        if full[q][0].is_nan() {
            continue;
        }
        let l = r.accum[p].totals().l();
        out.idx.push(p);
        out.weights.push(match weighting {
            Weighting::Absolute => 1.0,
            Weighting::Relative => rel_weight(l, lbar),
        });
        out.comps.push(Component::new(
            1.0,
            [fields[0][q], fields[1][q], fields[2][q]],
        ));
    }
    // Scale to the corrected sums (smoothing and clamping move them a little).
    let s = optimise::sums(&out.comps);
    let f = [s.a, s.b, s.f];
    for c in &mut out.comps {
        for (k, x) in [&mut c.alpha, &mut c.beta, &mut c.phi]
            .into_iter()
            .enumerate()
        {
            if f[k] > 0.0 {
                *x *= target[k] / f[k];
            }
        }
    }
    out
}

pub use crate::analysis::robust::MIN_GAIN;

/// The timing model's relative error at the suggestion, as validated over pilots with a
/// design of counts within TRUST of the current ones (docs/performance.md), and a wider one
/// where the counts never varied (merging's dependence on NF then was not measured).
pub const TIMING_ERROR: f64 = 0.10;
pub const TIMING_ERROR_UNDESIGNED: f64 = 0.25;

/// The jackknife's block values of a statistic (its pseudo-values): block g's own estimate,
/// from the full value and the value without the block.
fn block_values(full: f64, minus: &[(f64, f64)]) -> Vec<f64> {
    let n: f64 = minus.iter().map(|g| g.0).sum();
    minus
        .iter()
        .filter(|g| g.0 > 0.0)
        .map(|&(m, t)| {
            let h = n / m;
            h * full - (h - 1.0) * t
        })
        .collect()
}

/// Each term's box of scalings (lo, hi, flagged) for `robust::guarantee`.
///
/// A term whose tail is heavy or not yet diagnosable may be underestimated without limit
/// (hi infinite: a short run has not yet met its rare events, and no finite extrapolation of
/// a tail with k > 0.7 is trustworthy). Below, its estimate can be high only through a few
/// large draws; the median of its block values, which such draws cannot move, bounds that
/// side (a heavy tail's median of blocks is low, never high: a lower bound, never the
/// decision). A tame term moves within two standard errors.
pub fn term_boxes(
    stats: &crate::noise::RegionStats,
    ws: &crate::noise::region::WeightedSums,
) -> [(f64, f64, bool); 3] {
    let est = stats.terms();
    std::array::from_fn(|k| {
        let theta = ws.corrected[k];
        let reps: Vec<(f64, f64)> = ws.minus.iter().map(|&(m, x)| (m, x[k])).collect();
        let se = crate::noise::jackknife::jackknife(ws.full[k], &reps).map(|j| j.se);
        if theta <= 0.0 {
            return (1.0, 1.0, !est[k].reliable);
        }
        match (est[k].reliable, se) {
            (true, Some(se)) => (
                (1.0 - 2.0 * se / theta).max(0.0),
                1.0 + 2.0 * se / theta,
                false,
            ),
            _ => {
                let mut b = block_values(ws.full[k], &reps);
                let lo = if b.is_empty() {
                    0.0
                } else {
                    b.sort_by(f64::total_cmp);
                    let mid = b.len() / 2;
                    let med = if b.len() % 2 == 1 {
                        b[mid]
                    } else {
                        0.5 * (b[mid - 1] + b[mid])
                    };
                    (med / theta).clamp(0.0, 1.0)
                };
                (lo, f64::INFINITY, true)
            }
        }
    })
}

/// The per-term parts [interaction, camera, light] of the one-iteration variance of
/// components `comps` under NB `nbs` (in the same order) at `nf`.
fn map_parts(comps: &[Component], nbs: impl Iterator<Item = u32>, nf: f64) -> [f64; 3] {
    comps.iter().zip(nbs).fold([0.0; 3], |acc, (c, n)| {
        let n = n as f64;
        [
            acc[0] + c.alpha / (nf * n),
            acc[1] + c.beta / n,
            acc[2] + c.phi / nf,
        ]
    })
}

/// What made or blocked a decision, in one line.
fn decision_words(
    g: &robust::Guarantee,
    terms: &[robust::Term; 3],
    stats: &crate::noise::RegionStats,
    recommended: bool,
    designed: bool,
) -> String {
    let est = stats.terms();
    let name = |k: usize| robust::TERM_NAMES[k];
    let heavy: Vec<usize> = (0..3)
        .filter(|&k| terms[k].flagged && est[k].khat.is_some())
        .collect();
    let undiagnosed: Vec<usize> = (0..3)
        .filter(|&k| terms[k].flagged && est[k].khat.is_none())
        .collect();
    let mut w = if g.guaranteed.is_finite() {
        format!("at least {:.2}x", g.guaranteed)
    } else {
        "no guaranteed speed-up".into()
    };
    if !recommended && g.guaranteed.is_finite() {
        w += &format!(", below {MIN_GAIN}x");
    }
    for &k in &heavy {
        match (g.ceilings[k], g.breaking_factor[k]) {
            (_, Some(f)) => w += &format!(
                "; the {} term is heavy-tailed and the change costs it: S falls to 1 if it is {f:.2}x its estimate",
                name(k)
            ),
            (Some(c), None) if c.is_finite() => w += &format!(
                "; the {} term is heavy-tailed, and its ceiling {c:.2}x bounds what it can add",
                name(k)
            ),
            _ => w += &format!("; the {} term is heavy-tailed", name(k)),
        }
    }
    if heavy.len() == 2 {
        let (a, b) = (heavy[0], heavy[1]);
        let up = |k: usize| g.ceilings[k].is_some_and(|c| c > 1.0);
        if up(a) != up(b) {
            w += &format!(
                "; the {} and {} terms pull apart: the change helps one and costs the other",
                name(a),
                name(b)
            );
        }
    }
    if !undiagnosed.is_empty() {
        let n: Vec<&str> = undiagnosed.iter().map(|&k| name(k)).collect();
        w += &format!("; {} not yet diagnosable (too few draws)", n.join(", "));
    }
    if !designed {
        w += "; timing model from unvaried counts (+-25%)";
    }
    w
}

/// How far from the current counts a suggestion may move: the span the pilot measured (NF
/// from 1/2 to 2 times), so the timing model interpolates rather than extrapolates (farther
/// out the photon map may outgrow a cache level, and the linear model no longer holds:
/// docs/performance.md). A suggestion at
/// this edge says: apply it and run `suggest` again from there.
pub const TRUST: f64 = 2.0;

/// The search box: within TRUST of the current counts, NF, NB >= 2, photons under the memory cap.
pub fn bounds_for(r: &Renderer) -> Bounds {
    let s = &r.settings;
    let per_path = crate::render::path_bytes(s.diffuse_depth, s.max_length);
    let nf_cap = (MEMORY_LIMIT / 2 / per_path.max(1)).min(u32::MAX as u64);
    let nb = s.mean_nb();
    let nf = s.nf as f64;
    Bounds {
        nf_min: ((nf / TRUST).floor() as u64).max(2),
        nf_max: ((nf * TRUST).ceil() as u64).clamp(2, nf_cap),
        nb_min: ((nb / TRUST).floor() as u32).max(2),
        nb_max: ((nb * TRUST).ceil() as u32).clamp(2, 1 << 24),
    }
}

/// A per-pixel plan over the whole image.
#[derive(Clone, Debug)]
pub struct PixelPlan {
    pub nf: u64,
    /// NB per pixel, row-major.
    pub nb: Vec<u32>,
    /// The starvation map, NaN where the pixel was not in the region's estimable set.
    pub starvation: Vec<f32>,
}

/// What the optimiser says about a renderer's accumulated components.
pub struct Plan {
    pub suggestion: Suggestion,
    pub comps: Vec<Component>,
    pub idx: Vec<usize>,
    /// The weight of each pixel of `idx` (`rel_weight` from the pilot, or 1).
    pub weights: Vec<f64>,
    /// The per-pixel plan, when asked for.
    pub map: Option<PixelPlan>,
}

/// What a plan is asked for.
#[derive(Clone, Copy, Debug)]
pub struct PlanOptions {
    /// The region [x0, y0, x1, y1).
    pub roi: [u32; 4],
    /// Weights 1 instead of the relative weights.
    pub absolute: bool,
    /// Relative rms for the time-to-target estimate.
    pub target_rms: f64,
    /// Also the per-pixel NB map.
    pub per_pixel: bool,
}

/// The suggestion for a renderer's accumulated components; `stats` are the region's
/// statistics at the current counts (their tail diagnosis decides `reliable`).
pub fn plan(
    r: &Renderer,
    model: &TimingModel,
    o: &PlanOptions,
    stats: &crate::noise::RegionStats,
) -> Result<Plan> {
    // Long: the suggestion is made in one place from one set of sums (uniform optimum, its
    // range, the robust decision, the per-pixel map against it), so every field of `Suggestion`
    // comes from the same numbers.
    let PlanOptions {
        roi,
        absolute,
        target_rms,
        per_pixel: want_map,
    } = *o;
    let base = &r.settings;
    let weighting = Weighting::absolute(absolute);
    let ws = crate::noise::region::weighted_sums(
        r.roi_pixels(roi).map(|p| r.accum.pixel(p)),
        base.estimator,
        weighting,
    );
    if ws.pixels == 0 {
        bail!(
            "no pixel of the region has estimable components (is NB >= 2 and is the region lit?)"
        );
    }
    let to_sums = |x: [f64; 3]| optimise::Sums {
        a: x[0],
        b: x[1],
        f: x[2],
        pixels: ws.pixels,
    };
    let sums = to_sums(ws.corrected);
    let pc = components(r, roi, weighting, ws.corrected, ws.lbar);
    let pixels = (r.width * r.height) as usize;
    let bounds = bounds_for(r);
    let best = optimise::optimise_uniform(model, &sums, pixels, &bounds);
    let (nf, nb) = (base.nf as f64, base.nb as f64);
    // J at the current counts, for region sums `s` (a per-pixel map: the regularised
    // components, scaled to `s`).
    let j_cur = |s: &optimise::Sums| match &base.nb_map {
        Some(m) => {
            let ratio = |x: f64, y: f64| if y > 0.0 { x / y } else { 0.0 };
            let k = [ratio(s.a, sums.a), ratio(s.b, sums.b), ratio(s.f, sums.f)];
            let paths = m.iter().map(|&x| x as f64).sum::<f64>().max(1.0);
            let v: f64 = pc
                .comps
                .iter()
                .zip(&pc.idx)
                .map(|(c, &p)| {
                    let n = m[p] as f64;
                    k[0] * c.alpha / (nf * n) + k[1] * c.beta / n + k[2] * c.phi / nf
                })
                .sum();
            model.seconds(nf, paths) * v
        }
        None => optimise::j_uniform(model, s, pixels, nf, nb),
    };
    let speedup = |s: &optimise::Sums| {
        j_cur(s) / optimise::j_uniform(model, s, pixels, best.nf as f64, best.nb as f64)
    };
    let predicted = speedup(&sums);
    let reps: Vec<(f64, f64)> = ws
        .minus
        .iter()
        .map(|&(m, x)| (m, speedup(&to_sums(x))))
        .collect();
    let range = crate::noise::jackknife::jackknife(speedup(&to_sums(ws.full)), &reps)
        .map(|j| [predicted - 2.0 * j.se, predicted + 2.0 * j.se]);
    let reliable = stats.terms_reliable();
    // The per-term parts of the one-iteration variance at the current counts (a per-pixel
    // map: the regularised components under it) and at the suggestion.
    let parts_at = |nf: f64, nb: f64| [sums.a / (nf * nb), sums.b / nb, sums.f / nf];
    let cur_parts = match &base.nb_map {
        Some(m) => map_parts(&pc.comps, pc.idx.iter().map(|&p| m[p]), nf),
        None => parts_at(nf, nb),
    };
    let t_cur = match &base.nb_map {
        Some(m) => model.seconds(nf, m.iter().map(|&x| x as f64).sum::<f64>().max(1.0)),
        None => model.seconds(nf, nb * pixels as f64),
    };
    let t_new = model.seconds(best.nf as f64, best.nb as f64 * pixels as f64);
    let boxes = term_boxes(stats, &ws);
    let timing_error = if model.from_design {
        TIMING_ERROR
    } else {
        TIMING_ERROR_UNDESIGNED
    };
    let new_parts = parts_at(best.nf as f64, best.nb as f64);
    let terms: [robust::Term; 3] = std::array::from_fn(|k| robust::Term {
        cur: cur_parts[k],
        new: new_parts[k],
        lo: boxes[k].0,
        hi: boxes[k].1,
        flagged: boxes[k].2,
    });
    let g = robust::guarantee(&terms, t_cur, t_new, timing_error);
    let recommended = g.guaranteed >= MIN_GAIN;
    let decided_by = decision_words(&g, &terms, stats, recommended, model.from_design);
    let tt = |nf: f64, nb: f64| optimise::time_to_target(model, &sums, pixels, nf, nb, target_rms);
    let var_at =
        |nf: f64, nb: f64| (sums.a / (nf * nb) + sums.b / nb + sums.f / nf) / sums.pixels as f64;
    let mut suggestion = Suggestion {
        nf: best.nf,
        nb: best.nb,
        radius: base.radius as f64,
        at_trust_edge: (best.nf == bounds.nf_min && bounds.nf_min > 2)
            || best.nf == bounds.nf_max
            || (best.nb == bounds.nb_min && bounds.nb_min > 2)
            || best.nb == bounds.nb_max,
        predicted_speedup: predicted,
        predicted_speedup_range: range,
        reliable,
        change_recommended: recommended,
        recommended,
        guaranteed_speedup: g.guaranteed,
        decided_by,
        ceilings: g.ceilings,
        nf_range: best.nf_range,
        nb_range: best.nb_range,
        seconds_to_target_current: tt(nf, nb),
        seconds_to_target_suggested: tt(best.nf as f64, best.nb as f64),
        variance_current: var_at(nf, nb),
        variance_suggested: var_at(best.nf as f64, best.nb as f64),
        seconds_per_iteration_current: model.seconds(nf, nb * pixels as f64),
        seconds_per_iteration_suggested: model
            .seconds(best.nf as f64, best.nb as f64 * pixels as f64),
        per_pixel: None,
        sums,
        bounds,
        boxes,
    };
    let mut map = None;
    if want_map {
        let outside = pixels - pc.comps.len();
        let pp = optimise::optimise_per_pixel(model, &pc.comps, outside, &bounds);
        let mut full = vec![bounds.nb_min; pixels];
        for (k, &p) in pc.idx.iter().enumerate() {
            full[p] = pp.nb[k];
        }
        // The map against the uniform suggestion, with the same boxes.
        let ppf = pp.nf as f64;
        let pp_parts = map_parts(&pc.comps, pp.nb.iter().copied(), ppf);
        let t_pp = model.seconds(ppf, full.iter().map(|&x| x as f64).sum::<f64>());
        let over: [robust::Term; 3] = std::array::from_fn(|k| robust::Term {
            cur: new_parts[k],
            new: pp_parts[k],
            ..terms[k]
        });
        let gu = robust::guarantee(&over, t_new, t_pp, timing_error);
        suggestion.per_pixel = Some(PerPixel {
            nf: pp.nf,
            // Over the whole map (what the render will trace), the pixels outside the
            // estimable set included at the lower bound.
            nb_mean: crate::render::map_mean(&full),
            predicted_speedup: j_cur(&sums) / pp.j,
            guaranteed_over_uniform: gu.guaranteed,
            recommended: gu.guaranteed >= MIN_GAIN,
            smoothing: pc.smoothing,
        });
        let st = optimise::starvation(model, &pc.comps, pixels, best.nf as f64);
        let mut stf = vec![f32::NAN; pixels];
        for (k, &p) in pc.idx.iter().enumerate() {
            stf[p] = st[k];
        }
        map = Some(PixelPlan {
            nf: pp.nf,
            nb: full,
            starvation: stf,
        });
    }
    Ok(Plan {
        suggestion,
        comps: pc.comps,
        idx: pc.idx,
        weights: pc.weights,
        map,
    })
}

#[cfg(test)]
mod tests;
