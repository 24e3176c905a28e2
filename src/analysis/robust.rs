//! Decisions that hold where the estimates fail (docs/noise-model.md, "Deciding under heavy
//! tails").
//!
//! A change of counts from `cur` to `new` speeds the render up by
//!     S = T_cur sum_X c_X v_X / (T_new sum_X n_X v_X),
//! with v_X the three count-free components (interaction, camera, light) and c_X, n_X the
//! law's coefficients at the two counts. Written as
//!     S = sum_X w_X r_X / sum_X w_X,   r_X = T_cur c_X / (T_new n_X),   w_X = n_X v_X,
//! S is a weighted mean of the per-term ratios r_X, each the speed-up the change would give
//! if term X were all the noise. Scaling one v_X moves S monotonically towards r_X, so an
//! error in v_X can lower S only to r_X, and only for a term with r_X < S.
//!
//! Each term's scaling is given a box: a term whose tail is diagnosed as heavy, or not yet
//! diagnosable, may be underestimated without limit (its box reaches to infinity) and
//! overestimated down to its robust lower bound; a tame term moves within its standard error.
//! The timing model's ratio T_new / T_cur is given its validated relative error. The
//! guaranteed speed-up is the minimum of S over that box, found exactly: the minimum of a
//! weighted mean over a box of weights puts the largest weight on the terms with ratios
//! below the minimum and the smallest on the others, so it is one of the threshold
//! allocations over the terms sorted by r_X.

use serde::Serialize;

/// The smallest guaranteed speed-up worth a change: the timing model predicts measured speed-ups to
/// about 10%, so a gain below it is within the model's own error (and on a flat landscape
/// the optimum would wander between the edges of its box).
pub const MIN_GAIN: f64 = 1.1;

/// The terms in the order of the law's components.
pub const TERM_NAMES: [&str; 3] = ["interaction", "camera", "light"];

/// What is known of one term: its contribution at the current and at the new counts (the
/// estimated v_X times the law's coefficients) and the box of scalings its error allows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Term {
    pub cur: f64,
    pub new: f64,
    /// Smallest and largest factor the true v_X may be of the estimate (`hi` may be
    /// infinite: a heavy-tailed term).
    pub lo: f64,
    pub hi: f64,
    /// The term's tail was diagnosed as heavy (or not yet diagnosable): its box is open above.
    pub flagged: bool,
}

/// The guaranteed speed-up and what decided it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Guarantee {
    /// S at the estimates.
    pub estimate: f64,
    /// The minimum of S over the terms' boxes and the timing error.
    pub guaranteed: f64,
    /// Per term: r_X, the speed-up if the term were all the noise (None: the term is zero at
    /// both counts).
    pub ceilings: [Option<f64>; 3],
    /// Per flagged term the change hurts (r_X < 1): the factor by which its estimate would
    /// have to be low for S to fall to 1 (None otherwise).
    pub breaking_factor: [Option<f64>; 3],
}

/// The minimum over `w in [lo_X, hi_X]` (hi_X may be infinite) of sum w_X r_X / sum w_X, for
/// terms with non-negative weights.
fn min_weighted_mean(r: &[f64], lo: &[f64], hi: &[f64]) -> f64 {
    let mut order: Vec<usize> = (0..r.len()).collect();
    order.sort_by(|&a, &b| r[a].total_cmp(&r[b]));
    let mut best = f64::INFINITY;
    // Threshold allocations: the first k terms (smallest ratios) at their upper bound, the
    // rest at their lower bound.
    for k in 0..=order.len() {
        let (mut num, mut den) = (0.0, 0.0);
        let mut infinite: Option<f64> = None;
        for (i, &t) in order.iter().enumerate() {
            let w = if i < k { hi[t] } else { lo[t] };
            if w.is_infinite() {
                // An unbounded weight: the mean tends to this term's ratio (the smallest
                // among the unbounded ones, which come first in the order).
                infinite.get_or_insert(r[t]);
            } else {
                num += w * r[t];
                den += w;
            }
        }
        let v = match infinite {
            Some(x) => x,
            None if den > 0.0 => num / den,
            None => continue,
        };
        best = best.min(v);
    }
    best
}

/// The guaranteed speed-up of a change with per-iteration seconds `t_cur` and `t_new`, the
/// new one known to a relative error `timing_error`.
pub fn guarantee(terms: &[Term; 3], t_cur: f64, t_new: f64, timing_error: f64) -> Guarantee {
    let ratio = |t: &Term, tn: f64| {
        if t.new > 0.0 {
            Some(t_cur * t.cur / (tn * t.new))
        } else if t.cur > 0.0 {
            Some(f64::INFINITY)
        } else {
            None
        }
    };
    let ceilings = terms.map(|t| ratio(&t, t_new));
    let cur: f64 = terms.iter().map(|t| t.cur.max(0.0)).sum();
    let new: f64 = terms.iter().map(|t| t.new.max(0.0)).sum();
    let estimate = t_cur * cur / (t_new * new);
    // The slowest new iteration the timing model's error allows.
    let t_worst = t_new * (1.0 + timing_error.max(0.0));
    let (mut r, mut lo, mut hi) = (Vec::new(), Vec::new(), Vec::new());
    for t in terms {
        if t.new > 0.0 && t.cur >= 0.0 {
            r.push(t_cur * t.cur / (t_worst * t.new));
            lo.push(t.lo.max(0.0) * t.new);
            hi.push(t.hi.max(t.lo.max(0.0)) * t.new);
        }
    }
    let guaranteed = if r.is_empty() {
        f64::NAN
    } else {
        min_weighted_mean(&r, &lo, &hi)
    };
    // For each flagged term the change hurts, the factor s with S(s v_X) = 1 at the estimates:
    // sum_Y w_Y (r_Y - 1) + s w_X (r_X - 1) = 0.
    let w: Vec<f64> = terms.iter().map(|t| t.new.max(0.0)).collect();
    let rr: Vec<f64> = terms
        .iter()
        .map(|t| {
            if t.new > 0.0 {
                t_cur * t.cur.max(0.0) / (t_new * t.new)
            } else {
                0.0
            }
        })
        .collect();
    let mut breaking_factor = [None; 3];
    for x in 0..3 {
        if terms[x].flagged && w[x] > 0.0 && rr[x] < 1.0 {
            let others: f64 = (0..3)
                .filter(|&y| y != x)
                .map(|y| w[y] * (rr[y] - 1.0))
                .sum();
            let s = others / (w[x] * (1.0 - rr[x]));
            if s > 0.0 {
                breaking_factor[x] = Some(s);
            }
        }
    }
    Guarantee {
        estimate,
        guaranteed,
        ceilings,
        breaking_factor,
    }
}

/// One part of an error that an unknown factor `s` in `[lo, hi]` scales (`hi` may be
/// infinite): it adds `s cur` to the error before a change and `s new` after it. A part of
/// only one side (a bias that a change of radius removes, or one it brings) has the other 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Part {
    pub cur: f64,
    pub new: f64,
    pub lo: f64,
    pub hi: f64,
}

/// The least and the greatest of `sum s cur / sum s new` over the box of the parts' factors.
///
/// The ratio is linear-fractional in each factor, so its extremes over the box lie at the
/// box's corners; all corners are visited (a decision has a few parts). At a corner where
/// some factors are infinite the ratio is the limit as they grow: its least value over the
/// rates at which they grow is the least `cur / new` among them, its greatest the greatest.
pub fn ratio_range(parts: &[Part]) -> [f64; 2] {
    assert!(parts.len() <= 16, "ratio_range visits 2^n corners");
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for corner in 0u32..(1 << parts.len()) {
        let (mut num, mut den) = (0.0, 0.0);
        let (mut inf_lo, mut inf_hi): (Option<f64>, Option<f64>) = (None, None);
        for (k, p) in parts.iter().enumerate() {
            // A bound that is not a number is no bound: open above, 0 below.
            let s = if corner >> k & 1 == 1 {
                if p.hi.is_nan() {
                    f64::INFINITY
                } else {
                    p.hi
                }
            } else if p.lo.is_nan() {
                0.0
            } else {
                p.lo
            }
            .max(0.0);
            let (c, n) = (p.cur.max(0.0), p.new.max(0.0));
            if s.is_infinite() {
                if c > 0.0 || n > 0.0 {
                    let r = if n > 0.0 { c / n } else { f64::INFINITY };
                    inf_lo = Some(inf_lo.map_or(r, |x| x.min(r)));
                    inf_hi = Some(inf_hi.map_or(r, |x| x.max(r)));
                }
            } else {
                num += s * c;
                den += s * n;
            }
        }
        let (a, b) = match (inf_lo, inf_hi) {
            (Some(a), Some(b)) => (a, b),
            _ if den > 0.0 => (num / den, num / den),
            _ if num > 0.0 => (f64::INFINITY, f64::INFINITY),
            _ => continue,
        };
        lo = lo.min(a);
        hi = hi.max(b);
    }
    // No corner with anything on either side: no ratio (NaN decides nothing).
    if lo > hi {
        return [f64::NAN, f64::NAN];
    }
    [lo, hi]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Purpose, Rng};

    fn term(cur: f64, new: f64, lo: f64, hi: f64) -> Term {
        Term {
            cur,
            new,
            lo,
            hi,
            flagged: hi.is_infinite(),
        }
    }

    /// The exact minimum against a dense search over the box (with a large finite bound for
    /// an open one), on random terms.
    #[test]
    fn the_minimum_is_the_boxs_minimum() {
        let mut rng = Rng::new(5, 0, Purpose::PathTracer, 0);
        let mut u = || rng.uniform() as f64;
        for case in 0..400 {
            let terms: [Term; 3] = std::array::from_fn(|_| {
                let cur = u() * 2.0;
                let new = u() * 2.0 + 1e-3;
                let lo = u();
                let hi = if u() < 0.3 { f64::INFINITY } else { 1.0 + u() };
                term(cur, new, lo, hi)
            });
            let (tc, tn) = (0.5 + u(), 0.5 + u());
            let g = guarantee(&terms, tc, tn, 0.1);
            // Search: each scaling over a grid from lo to hi (an open box: to 1e6).
            let grid = |t: &Term| -> Vec<f64> {
                let hi = if t.hi.is_infinite() { 1e6 } else { t.hi };
                let mut v: Vec<f64> = (0..=20)
                    .map(|i| t.lo + (1.0 - t.lo) * i as f64 / 20.0)
                    .collect();
                v.extend((0..=40).map(|i| 1.0 + (hi - 1.0) * (i as f64 / 40.0).powi(4)));
                v
            };
            let mut search = f64::INFINITY;
            for &a in &grid(&terms[0]) {
                for &b in &grid(&terms[1]) {
                    for &c in &grid(&terms[2]) {
                        let s = [a, b, c];
                        let num: f64 = (0..3).map(|k| s[k] * terms[k].cur).sum();
                        let den: f64 = (0..3).map(|k| s[k] * terms[k].new).sum();
                        if den > 0.0 {
                            search = search.min(tc * num / (tn * 1.1 * den));
                        }
                    }
                }
            }
            // The exact minimum is never above what the search finds, and the search comes
            // within its grid's resolution of it.
            assert!(
                g.guaranteed <= search * (1.0 + 1e-9),
                "case {case}: {g:?} vs {search}"
            );
            assert!(
                g.guaranteed >= search * 0.97 - 1e-9,
                "case {case}: {g:?} vs {search}"
            );
            assert!(g.guaranteed <= g.estimate / 1.1 * (1.0 + 1e-9));
        }
    }

    /// Closed forms: an open box on a term the change favours leaves the estimate the floor
    /// (more of that term only raises S); on a term it hurts, the floor is that term's ratio.
    #[test]
    fn an_open_box_bounds_by_the_ceiling() {
        // The camera term dominates and the change halves its coefficient at equal time:
        // r_camera = 2, r_light = 0.5.
        let t = [
            term(0.0, 0.0, 1.0, 1.0),
            term(1.0, 0.5, 1.0, f64::INFINITY),
            term(0.1, 0.2, 1.0, 1.0),
        ];
        let g = guarantee(&t, 1.0, 1.0, 0.0);
        assert!((g.estimate - 1.1 / 0.7).abs() < 1e-12);
        assert!((g.guaranteed - g.estimate).abs() < 1e-12, "{g:?}");
        assert_eq!(g.ceilings[1], Some(2.0));
        assert_eq!(g.breaking_factor, [None; 3]);
        // The same change (it lowers NF: the light term's coefficient doubles) with the light
        // term flagged instead: it may grow without limit, so the floor is its ratio 0.5 and
        // the rule abstains, though the estimate is 1.57x.
        let mut t2 = t;
        t2[1].hi = 1.0;
        t2[1].flagged = false;
        t2[2].hi = f64::INFINITY;
        t2[2].flagged = true;
        let g = guarantee(&t2, 1.0, 1.0, 0.0);
        assert!((g.guaranteed - 0.5).abs() < 1e-12, "{g:?}");
        // sum_Y w_Y (r_Y - 1) = 0.5 * (2 - 1) = 0.5; w_light (1 - r) = 0.2 * 0.5 = 0.1.
        assert!((g.breaking_factor[2].unwrap() - 5.0).abs() < 1e-12, "{g:?}");
        assert!(g.guaranteed < MIN_GAIN);
        // It decides again once the light term's ceiling clears the margin: NF lowered by
        // less, at a lower cost per iteration (r_light = 1.2 at T_new = 0.5).
        let mut t4 = t2;
        t4[2].new = 0.1 / 0.6;
        let g = guarantee(&t4, 1.0, 0.5, 0.0);
        assert!((g.ceilings[2].unwrap() - 1.2).abs() < 1e-12, "{g:?}");
        assert!(g.guaranteed >= MIN_GAIN, "{g:?}");
        assert!((g.guaranteed - 1.2).abs() < 1e-12, "{g:?}");
        // A lower bound on the favoured term below 1 lowers the floor to that corner.
        let mut t3 = t;
        t3[1].lo = 0.5;
        let g = guarantee(&t3, 1.0, 1.0, 0.0);
        let corner = (0.5 + 0.1) / (0.25 + 0.2);
        assert!((g.guaranteed - corner).abs() < 1e-12, "{g:?} vs {corner}");
    }

    /// `ratio_range` against a dense search over random boxes (an open box searched to 1e6),
    /// parts of one side included.
    #[test]
    fn ratio_range_is_the_boxs_range() {
        let mut rng = Rng::new(9, 0, Purpose::PathTracer, 0);
        let mut u = || rng.uniform() as f64;
        for case in 0..200 {
            let parts: Vec<Part> = (0..4)
                .map(|k| {
                    let (cur, new) = match k {
                        3 => (0.0, u()),
                        2 => (u(), 0.0),
                        _ => (u(), u() + 1e-3),
                    };
                    let lo = u();
                    let hi = if u() < 0.3 { f64::INFINITY } else { lo + u() };
                    Part { cur, new, lo, hi }
                })
                .collect();
            let [lo, hi] = ratio_range(&parts);
            let grid = |p: &Part| -> Vec<f64> {
                let top = if p.hi.is_infinite() { 1e6 } else { p.hi };
                (0..=12)
                    .map(|i| p.lo + (top - p.lo) * (i as f64 / 12.0).powi(3))
                    .collect()
            };
            let g: Vec<Vec<f64>> = parts.iter().map(grid).collect();
            let (mut smin, mut smax) = (f64::INFINITY, 0.0f64);
            for &a in &g[0] {
                for &b in &g[1] {
                    for &c in &g[2] {
                        for &d in &g[3] {
                            let s = [a, b, c, d];
                            let num: f64 = (0..4).map(|k| s[k] * parts[k].cur).sum();
                            let den: f64 = (0..4).map(|k| s[k] * parts[k].new).sum();
                            if den > 0.0 {
                                smin = smin.min(num / den);
                                smax = smax.max(num / den);
                            }
                        }
                    }
                }
            }
            assert!(lo <= smin * (1.0 + 1e-9), "case {case}: {lo} vs {smin}");
            assert!(lo >= smin * 0.98 - 1e-4, "case {case}: {lo} vs {smin}");
            assert!(hi >= smax * (1.0 - 1e-9), "case {case}: {hi} vs {smax}");
            if hi.is_finite() {
                assert!(hi <= smax * 1.02 + 1e-4, "case {case}: {hi} vs {smax}");
            }
        }
    }

    /// Nothing on either side decides nothing (NaN, which clears no margin), and a bound that
    /// is not a number is taken as no bound (open above).
    #[test]
    fn ratio_range_of_nothing_is_nan() {
        let zero = Part {
            cur: 0.0,
            new: 0.0,
            lo: 1.0,
            hi: 1.0,
        };
        assert!(ratio_range(&[zero, zero]).iter().all(|x| x.is_nan()));
        let open = Part {
            cur: 1.0,
            new: 0.5,
            lo: 1.0,
            hi: f64::NAN,
        };
        let other = Part {
            cur: 0.0,
            new: 1.0,
            lo: 1.0,
            hi: 1.0,
        };
        // cur/new of the open part is 2: the ratio runs from 1/1.5 up to 2 as it grows.
        let [lo, hi] = ratio_range(&[open, other]);
        assert!(
            (lo - 1.0 / 1.5).abs() < 1e-12 && (hi - 2.0).abs() < 1e-12,
            "{lo} {hi}"
        );
    }

    /// A change that favours every term is guaranteed its smallest ratio at worst, whatever
    /// the boxes; the timing error divides it.
    #[test]
    fn favoured_everywhere_and_the_timing_error() {
        let t = [
            term(1.0, 0.5, 0.0, f64::INFINITY),
            term(1.0, 0.8, 0.0, f64::INFINITY),
            term(1.0, 0.25, 0.0, f64::INFINITY),
        ];
        let g = guarantee(&t, 1.0, 1.0, 0.1);
        assert!((g.guaranteed - 1.25 / 1.1).abs() < 1e-12, "{g:?}");
    }
}
