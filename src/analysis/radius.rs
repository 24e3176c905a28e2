//! The radius as the third decision (docs/noise-model.md §9).
//!
//! Each candidate radius gets a pilot of its own (its moments, its timing model and its
//! nested-radius bias: nothing is carried over from another radius by an assumed power of r),
//! and from it a point: the best counts at that radius, their variance per iteration, their
//! seconds per iteration and the bias^2, both weighted per pixel as the error against a
//! reference is (the error split's weights), so that they add to the error `render
//! --reference` measures. After a budget of B seconds the total error at a radius is
//!     E = T V / B + bias^2,
//! and a change from the scene's radius to another one is made by the one-sided rule the
//! counts follow (robust.rs): the ratio of the errors is linear-fractional in each unknown
//! scaling (each noise term, common to both radii, since the same paths carry its tail; each
//! radius's bias^2 on its own), and a change is recommended only where its least value over
//! the box clears MIN_GAIN. A bias^2 known only as a lower bound has no upper end, so the rule
//! never moves to a larger radius on it; a smaller radius's bias^2 is bounded by the scene
//! radius's (a bias that goes as a positive power of r falls with r).

use crate::analysis::bias::{self, ladder::Ladder, P_MAX, P_MIN};
use crate::analysis::plan::Plan;
use crate::analysis::reference::ValueSe;
use crate::analysis::robust::{self, Part, MIN_GAIN, TERM_NAMES};
use crate::analysis::timing::TimingModel;
use crate::render::Renderer;
use serde::Serialize;

/// What one radius's pilot measured, and the error it predicts after the budget.
#[derive(Clone, Debug, Serialize)]
pub struct RadiusPoint {
    /// The radius over the scene's.
    pub factor: f64,
    /// The radius in scene units.
    pub radius: f64,
    /// The counts for this radius: its plan's suggestion where recommended, else those its
    /// pilot was centred on.
    pub nf: u64,
    pub nb: u32,
    /// Predicted seconds per iteration at (nf, nb).
    pub seconds_per_iteration: f64,
    /// Predicted seconds per iteration at the counts every radius's pilot was centred on:
    /// what the radius alone costs.
    pub seconds_at_common_counts: f64,
    /// The timing model's per-camera-path and merge coefficients.
    pub t_camera: f64,
    pub t_merge: f64,
    /// The count-free components' region means [alpha, beta, phi] (noise-model.md §2),
    /// with the error split's weights.
    pub moments: [f64; 3],
    /// The one-iteration variance's parts [interaction, camera, light] at (nf, nb).
    pub parts: [f64; 3],
    /// The squared bias of the merges at this radius, weighted as the variance.
    pub bias2: ValueSe,
    pub p: ValueSe,
    pub bias_reliable: bool,
    pub bias_resolved: bool,
    /// Where bias^2 comes from: "ladder" (the steps between the radii's pilots,
    /// bias/ladder.rs) where that is reliable, else "nested" (this pilot's nested radii).
    pub bias_from: &'static str,
    /// The range bias^2 may lie in (the upper end null where unbounded).
    pub bias2_range: [f64; 2],
    /// The variance after the budget, T V / B, and the total error with bias^2.
    pub variance_at_budget: f64,
    pub error_at_budget: f64,
    /// Each term's box of scalings (plan::term_boxes).
    #[serde(skip)]
    pub boxes: [(f64, f64, bool); 3],
    /// The weights of the plan's pixels (`plan.idx`) in the error: the split's.
    #[serde(skip)]
    pub weights: Vec<f64>,
    #[serde(skip)]
    pub timing_error: f64,
}

impl RadiusPoint {
    /// The point of a pilot at radius `factor` times the scene's: its renderer (back at the
    /// counts it was centred on), its plan and timing model; `common` the counts every
    /// radius's pilot was centred on; `counts` the counts to take at this radius where they
    /// are fixed (the scene's radius: the counts-only rounds' result). Where the bias is not
    /// estimable (too few blocks) its range is open above.
    pub fn of(
        r: &Renderer,
        plan: &Plan,
        model: &TimingModel,
        factor: f64,
        common: (u64, u32),
        counts: Option<(u64, u32)>,
        pixels: Option<(&[usize], &[f64])>,
    ) -> RadiusPoint {
        let g = &plan.suggestion;
        let (nf, nb) = match counts {
            Some(c) => c,
            None if g.recommended => (g.nf, g.nb),
            None => (r.settings.nf, r.settings.nb),
        };
        let image = (r.width * r.height) as f64;
        let (f, n) = (nf as f64, nb as f64);
        // The error split's weights (those of `render --reference` and of the error
        // estimate), for the variance and the bias alike, over this pilot's pixels or those
        // given (the scene radius's, so that every radius is weighed alike): the plan's
        // components carry the plan's weights, which are taken out.
        let (idx, w): (Vec<usize>, Vec<f64>) = match pixels {
            Some((i, w)) => (i.to_vec(), w.to_vec()),
            None => (
                plan.idx.clone(),
                bias::split_weights(&r.accum, r.width, r.height, &plan.idx)
                    .unwrap_or_else(|| plan.weights.clone()),
            ),
        };
        // The plan's component of each pixel (pixels it has none for count as none).
        let mut at = vec![usize::MAX; r.accum.len()];
        for (k, &p) in plan.idx.iter().enumerate() {
            at[p] = k;
        }
        let mut s = [0.0f64; 3];
        let mut used = 0usize;
        for (&p, &sw) in idx.iter().zip(&w) {
            let Some(k) = at.get(p).copied().filter(|&k| k != usize::MAX) else {
                continue;
            };
            let (c, pw) = (&plan.comps[k], plan.weights[k]);
            let x = if pw > 0.0 { sw / pw } else { 0.0 };
            s[0] += x * c.alpha;
            s[1] += x * c.beta;
            s[2] += x * c.phi;
            used += 1;
        }
        let np = used.max(1) as f64;
        let e = bias::error_estimate_weighted(&r.accum, &idx, &w);
        let (bias2, p, reliable, resolved) = match &e {
            Some(e) => (e.bias2, e.p, e.reliable, e.resolved),
            None => (ValueSe::default(), ValueSe::default(), false, false),
        };
        let two_se = bias2.se.map_or(f64::INFINITY, |s| 2.0 * s);
        let b = bias2.value.unwrap_or(0.0);
        let bias2_range = if reliable && two_se.is_finite() {
            [(b - two_se).max(0.0), b + two_se]
        } else {
            // A lower bound (M1 alone), or nothing known: open above.
            [(b - two_se).max(0.0), f64::INFINITY]
        };
        let timing_error = if model.from_design {
            crate::analysis::plan::TIMING_ERROR
        } else {
            crate::analysis::plan::TIMING_ERROR_UNDESIGNED
        };
        RadiusPoint {
            factor,
            radius: r.settings.radius as f64,
            nf,
            nb,
            seconds_per_iteration: model.seconds(f, n * image),
            seconds_at_common_counts: model.seconds(common.0 as f64, common.1 as f64 * image),
            t_camera: model.t_camera,
            t_merge: model.t_merge,
            moments: [s[0] / np, s[1] / np, s[2] / np],
            parts: [s[0] / (f * n) / np, s[1] / n / np, s[2] / f / np],
            weights: w,
            bias2,
            p,
            bias_reliable: reliable,
            bias_resolved: resolved,
            bias_from: "nested",
            bias2_range,
            variance_at_budget: f64::NAN,
            error_at_budget: f64::NAN,
            boxes: g.boxes,
            timing_error,
        }
    }

    fn variance_per_iteration(&self) -> f64 {
        self.parts.iter().map(|x| x.max(0.0)).sum()
    }
}

/// How each measured quantity goes with the radius: the exponent of a least-squares power
/// law over the radii where it is positive (None with fewer than two).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Exponents {
    pub interaction: Option<f64>,
    pub camera: Option<f64>,
    pub light: Option<f64>,
    /// Seconds per iteration at the common counts.
    pub seconds: Option<f64>,
    /// bias^2, over the radii where it is resolved.
    pub bias2: Option<f64>,
}

fn power_law(xy: impl Iterator<Item = (f64, f64)>) -> Option<f64> {
    let pts: Vec<(f64, f64)> = xy
        .filter(|&(x, y)| x > 0.0 && y > 0.0 && y.is_finite())
        .map(|(x, y)| (x.ln(), y.ln()))
        .collect();
    if pts.len() < 2 {
        return None;
    }
    let n = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

/// The decision over the radii.
#[derive(Clone, Debug, Serialize)]
pub struct RadiusDecision {
    pub budget_seconds: f64,
    /// Every radius tried, the scene's included, in increasing order.
    pub points: Vec<RadiusPoint>,
    /// The scene's radius among the points, and the one to render at.
    pub base: usize,
    pub chosen: usize,
    /// The chosen radius, over the scene's and in scene units.
    pub factor: f64,
    pub radius: f64,
    pub recommended: bool,
    /// The total error at the scene's radius over that at the chosen one, after the budget
    /// (the counts at each the best for it): the part of the gain that is the radius's.
    pub predicted_gain: f64,
    /// Its least value over the box of the estimates' errors (1 where the radius is kept).
    pub guaranteed_gain: f64,
    /// The radius with the least predicted error, whether or not it is guaranteed.
    pub best_predicted: usize,
    pub decided_by: String,
    pub exponents: Exponents,
    /// The bias across the radii's pilots (None: fewer than three radii or blocks).
    pub ladder: Option<Ladder>,
    /// Radii left out, and why (a pilot that failed).
    pub skipped: Vec<String>,
}

/// The parts of the error ratio between the points `a` (before) and `b` (after), for
/// `robust::ratio_range`.
fn parts_between(a: &RadiusPoint, b: &RadiusPoint, budget: f64) -> Vec<Part> {
    let slow = 1.0 + a.timing_error.max(b.timing_error);
    let mut parts: Vec<Part> = (0..3)
        .map(|k| Part {
            cur: a.seconds_per_iteration * a.parts[k].max(0.0) / budget,
            new: b.seconds_per_iteration * slow * b.parts[k].max(0.0) / budget,
            lo: a.boxes[k].0.min(b.boxes[k].0),
            hi: a.boxes[k].1.max(b.boxes[k].1),
        })
        .collect();
    parts.push(Part {
        cur: 1.0,
        new: 0.0,
        lo: a.bias2_range[0],
        hi: a.bias2_range[1],
    });
    parts.push(Part {
        cur: 0.0,
        new: 1.0,
        lo: b.bias2_range[0],
        hi: b.bias2_range[1],
    });
    parts
}

/// The parts of the error ratio from the scene's radius `a` to a smaller one `b` with the
/// biases coupled: b's bias^2 is at most f^(2 P_MIN) times a's, for the same unknown a's
/// (bias ~ c r^p with p >= P_MIN), so a single part carries both, open above where a's is
/// known only from below. It decides where a's bias^2 is bounded below and b's is not
/// measured well enough to bound it on its own.
fn coupled(a: &RadiusPoint, b: &RadiusPoint, budget: f64) -> Vec<Part> {
    let mut parts = parts_between(a, b, budget);
    parts.truncate(3);
    parts.push(Part {
        cur: 1.0,
        new: b.factor.powf(2.0 * P_MIN),
        lo: a.bias2_range[0],
        hi: a.bias2_range[1],
    });
    parts
}

/// The points' biases as the decision takes them (idempotent): sorted by radius; the
/// ladder's bias^2 where it is reliable; the scene radius's bias^2 bounded below by each
/// step down the ladder; a smaller radius's bounded above by the scene radius's. Both
/// `decide` and `budget_for_target` take them so.
pub fn prepare(points: &mut [RadiusPoint], ladder: Option<&Ladder>) {
    points.sort_by(|a, b| a.factor.total_cmp(&b.factor));
    if let Some(l) = ladder.filter(|l| l.reliable) {
        for p in points.iter_mut() {
            let Some(k) = l.factors.iter().position(|&f| f == p.factor) else {
                continue;
            };
            let b = l.bias2[k];
            let (v, se) = (b.value.unwrap_or(0.0), b.se.unwrap_or(f64::INFINITY));
            p.bias2 = b;
            p.p = l.p;
            p.bias_reliable = se.is_finite();
            p.bias_resolved = v > 2.0 * se;
            p.bias_from = "ladder";
            p.bias2_range = if se.is_finite() {
                [(v - 2.0 * se).max(0.0), v + 2.0 * se]
            } else {
                [0.0, f64::INFINITY]
            };
        }
    }
    let base = points
        .iter()
        .position(|p| p.factor == 1.0)
        .expect("the scene's radius is among the points");
    // The scene radius's bias^2 is at least each step down to a smaller radius f allows:
    // C (1 - f^p)^2 <= C (1 - f^P_MAX)^2 (bias/ladder.rs).
    if let Some(l) = ladder {
        for (f, q) in &l.below {
            if let (Some(v), Some(se)) = (q.value, q.se) {
                let lo = (v - 2.0 * se).max(0.0) / (1.0 - f.powf(P_MAX)).powi(2);
                let r = &mut points[base].bias2_range;
                r[0] = r[0].max(lo.min(r[1]));
            }
        }
    }
    {
        let b = &mut points[base];
        let lo = b.bias2_range[0];
        if b.bias2.value.is_none_or(|v| v < lo) {
            b.bias2.value = Some(lo);
        }
    }
    // A smaller radius's bias^2 is at most the scene radius's, scaled by the least exponent
    // the estimate allows: bias ~ c r^p with p >= P_MIN.
    let top = points[base].bias2_range[1];
    for p in points.iter_mut().take(base) {
        if p.bias2_range[1].is_infinite() && top.is_finite() {
            p.bias2_range[1] = top * p.factor.powf(2.0 * P_MIN);
            p.bias2_range[0] = p.bias2_range[0].min(p.bias2_range[1]);
        }
    }
}

/// Choose among `points` (each radius's, the scene's among them) for a budget of `budget`
/// seconds, their biases prepared (`prepare`).
pub fn decide(mut points: Vec<RadiusPoint>, budget: f64, ladder: Option<Ladder>) -> RadiusDecision {
    prepare(&mut points, ladder.as_ref());
    let base = points
        .iter()
        .position(|p| p.factor == 1.0)
        .expect("the scene's radius is among the points");
    for p in &mut points {
        p.variance_at_budget = p.seconds_per_iteration * p.variance_per_iteration() / budget;
        p.error_at_budget = p.variance_at_budget + p.bias2.value.unwrap_or(0.0).max(0.0);
    }
    let e0 = points[base].error_at_budget;
    let guaranteed: Vec<f64> = points
        .iter()
        .map(|p| {
            let apart = robust::ratio_range(&parts_between(&points[base], p, budget))[0];
            if p.factor < 1.0 {
                apart.max(robust::ratio_range(&coupled(&points[base], p, budget))[0])
            } else {
                apart
            }
        })
        .collect();
    let best_predicted = (0..points.len())
        .min_by(|&a, &b| {
            points[a]
                .error_at_budget
                .total_cmp(&points[b].error_at_budget)
        })
        .unwrap_or(base);
    let chosen = (0..points.len())
        .filter(|&i| i != base && guaranteed[i] >= MIN_GAIN)
        .min_by(|&a, &b| {
            points[a]
                .error_at_budget
                .total_cmp(&points[b].error_at_budget)
        })
        .unwrap_or(base);
    let recommended = chosen != base;
    let decided_by = words(&points, base, chosen, best_predicted, &guaranteed, budget);
    let exponents = Exponents {
        interaction: power_law(points.iter().map(|p| (p.factor, p.moments[0]))),
        camera: power_law(points.iter().map(|p| (p.factor, p.moments[1]))),
        light: power_law(points.iter().map(|p| (p.factor, p.moments[2]))),
        seconds: power_law(
            points
                .iter()
                .map(|p| (p.factor, p.seconds_at_common_counts)),
        ),
        bias2: match ladder.as_ref().filter(|l| l.reliable) {
            Some(l) => l.p.value.map(|p| 2.0 * p),
            None => power_law(
                points
                    .iter()
                    .filter(|p| p.bias_resolved && p.bias_reliable)
                    .map(|p| (p.factor, p.bias2.value.unwrap_or(0.0))),
            ),
        },
    };
    RadiusDecision {
        budget_seconds: budget,
        base,
        chosen,
        factor: points[chosen].factor,
        radius: points[chosen].radius,
        recommended,
        predicted_gain: e0 / points[chosen].error_at_budget,
        guaranteed_gain: if recommended { guaranteed[chosen] } else { 1.0 },
        best_predicted,
        decided_by,
        exponents,
        points,
        ladder,
        skipped: Vec::new(),
    }
}

/// The budget at which `--target-error x` is decided: the time the scene's radius needs to
/// reach `x` at its counts (T V / (x - bias^2)), or where its bias^2 alone exceeds `x`, the
/// least time any radius tried needs. At that budget a radius whose error is lower reaches
/// `x` sooner.
pub fn budget_for_target(points: &[RadiusPoint], x: f64) -> anyhow::Result<f64> {
    let time = |p: &RadiusPoint| {
        let b = p.bias2.value.unwrap_or(0.0).max(0.0);
        if b < x {
            p.seconds_per_iteration * p.variance_per_iteration() / (x - b)
        } else {
            f64::INFINITY
        }
    };
    let base = points
        .iter()
        .find(|p| p.factor == 1.0)
        .map_or(f64::INFINITY, time);
    let least = points.iter().map(time).fold(f64::INFINITY, f64::min);
    if base.is_finite() {
        Ok(base)
    } else if least.is_finite() {
        Ok(least)
    } else {
        anyhow::bail!(
            "--target-error {x}: the estimated bias^2 exceeds it at every radius tried \
             (a smaller radius in --radii may reach it)"
        )
    }
}

/// What made or blocked the radius decision, in one line.
fn words(
    points: &[RadiusPoint],
    base: usize,
    chosen: usize,
    best: usize,
    guaranteed: &[f64],
    budget: f64,
) -> String {
    let (a, e0) = (&points[base], points[base].error_at_budget);
    let why = |b: &RadiusPoint| {
        if b.factor > a.factor {
            "its variance falls by more than its bias^2 grows"
        } else {
            "its bias^2 falls by more than its variance grows"
        }
    };
    if chosen != base {
        let b = &points[chosen];
        return format!(
            "radius x{:.2}: at least {:.2}x lower total error after {budget} s than the scene's \
             radius (predicted {:.2}x): {}",
            b.factor,
            guaranteed[chosen],
            e0 / b.error_at_budget,
            why(b)
        );
    }
    if best == base {
        let list: Vec<String> = points.iter().map(|p| format!("x{:.2}", p.factor)).collect();
        return format!(
            "keep the radius: it has the least predicted error after {budget} s among {}",
            list.join(", ")
        );
    }
    let b = &points[best];
    let mut w = format!(
        "keep the radius: x{:.2} predicts {:.2}x lower error after {budget} s, but guarantees \
         only {:.2}x",
        b.factor,
        e0 / b.error_at_budget,
        guaranteed[best]
    );
    if b.bias2_range[1].is_infinite() {
        w += &format!(
            "; its bias^2 is known only as a lower bound (p {})",
            b.p.value
                .map_or("not estimable".into(), |v| format!("{v:.2}"))
        );
    }
    if a.bias2_range[0] <= 0.0 && b.factor < a.factor {
        w += "; the scene radius's bias^2 is not resolved from 0";
    }
    for k in 0..3 {
        if a.boxes[k].2 || b.boxes[k].2 {
            let c = a.seconds_per_iteration * a.parts[k]
                / (b.seconds_per_iteration * (1.0 + b.timing_error) * b.parts[k]);
            if c.is_finite() && c < MIN_GAIN {
                w += &format!(
                    "; the {} term is heavy-tailed, and at x{:.2} it gains only {c:.2}x",
                    TERM_NAMES[k], b.factor
                );
                // The factor on that term's estimate at which the predicted gain falls to 1.
                let (cu, nu) = (
                    a.seconds_per_iteration * a.parts[k].max(0.0) / budget,
                    b.seconds_per_iteration * b.parts[k].max(0.0) / budget,
                );
                let (n0, d0) = (a.error_at_budget - cu, b.error_at_budget - nu);
                if nu > cu && n0 > d0 {
                    w += &format!(
                        " (the gain falls to 1 only if it is {:.1}x its estimate)",
                        (n0 - d0) / (nu - cu)
                    );
                } else if c >= 1.0 {
                    w += " (however large it is, the change does not lose)";
                }
            }
        }
    }
    w
}

pub mod stage;

#[cfg(test)]
mod tests;
