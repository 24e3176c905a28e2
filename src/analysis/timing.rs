//! The cost model of one iteration (noise-model.md §5):
//!     T = t0 + tL NF + sum_p NB_p (tC + tM NF)
//! fitted online from the iterations' timed phases and counts.
//!
//! The fit is phase by phase, each phase on the counts that drive it (see `fit`): light
//! tracing and the photon-map build on NF, camera tracing on camera paths, merging on merge
//! queries and photons found (found per query grows with NF: that is what makes tM). Rows are
//! the medians of each distinct count setting, so a stalled iteration cannot pull the fit, and
//! each regression is non-negative least squares that keeps no term the data does not support.
//! Where NF never varied, merging cannot be split into its per-query and per-photon parts and
//! `from_design` is false; `suggest` therefore runs its pilot over a design of counts.

use crate::render::IterationStats;
use serde::Serialize;

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct TimingModel {
    pub t0: f64,
    pub t_light: f64,
    pub t_camera: f64,
    pub t_merge: f64,
    /// True when the iterations varied NF, so the NF-dependence of merging was measured.
    #[serde(skip)]
    pub from_design: bool,
}

impl TimingModel {
    /// Predicted seconds per iteration with `nf` light paths and `paths` camera paths in all.
    pub fn seconds(&self, nf: f64, paths: f64) -> f64 {
        self.t0 + self.t_light * nf + paths * (self.t_camera + self.t_merge * nf)
    }

    /// Clamp negative coefficients (noise) at zero so predictions stay monotone.
    fn clamped(mut self) -> Self {
        self.t0 = self.t0.max(0.0);
        self.t_light = self.t_light.max(0.0);
        self.t_camera = self.t_camera.max(0.0);
        self.t_merge = self.t_merge.max(0.0);
        self
    }
}

/// The median (0 for no values).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n == 0 {
        0.0
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Non-negative least squares of y on two regressors (x1, x2), relative residuals: the
/// feasible fit among {both, x2 only, x1 only} with the smallest residual.
fn nnls2(rows: &[(f64, f64, f64)]) -> (f64, f64) {
    let mut best = (f64::INFINITY, 0.0, 0.0);
    let mut consider = |a: f64, b: f64| {
        if a < 0.0 || b < 0.0 || !a.is_finite() || !b.is_finite() {
            return;
        }
        let r: f64 = rows
            .iter()
            .map(|&(x1, x2, y)| ((a * x1 + b * x2 - y) / y.max(1e-12)).powi(2))
            .sum();
        if r < best.0 * (1.0 - 1e-9) {
            best = (r, a, b);
        }
    };
    // weights 1/y^2 (relative errors)
    let (mut s11, mut s12, mut s22, mut s1y, mut s2y) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &(x1, x2, y) in rows {
        let w = 1.0 / (y * y).max(1e-24);
        s11 += w * x1 * x1;
        s12 += w * x1 * x2;
        s22 += w * x2 * x2;
        s1y += w * x1 * y;
        s2y += w * x2 * y;
    }
    let det = s11 * s22 - s12 * s12;
    // Only trust the two-term fit when the regressors are far from collinear.
    if det > 1e-3 * s11 * s22 {
        consider((s22 * s1y - s12 * s2y) / det, (s11 * s2y - s12 * s1y) / det);
    }
    // Ties (collinear regressors: the counts never varied) go to the second regressor, the
    // one that grows with NF.
    if s22 > 0.0 {
        consider(0.0, s2y / s22);
    }
    if s11 > 0.0 {
        consider(s1y / s11, 0.0);
    }
    if best.0.is_finite() {
        (best.1, best.2)
    } else {
        (0.0, 0.0)
    }
}

/// Fit the model to the iterations seen, phase by phase (see the module note):
/// - light tracing + photon-map build = a0 + tL NF,
/// - camera tracing = c P (P camera paths),
/// - merging = m_q Q + m_f Found (Q merge queries, Found photons found; found per query
///   grows with NF, so m_f is what makes merging cost grow with NF),
///
/// then tC = c + m_q Q/P and tM = m_f Found/(P NF) at the counts' average ratios, and t0 is
/// a0 plus the median time outside the phases. Each regression is non-negative least squares;
/// where the counts never varied, a regression keeps one term (the data supports no more)
/// and `from_design` is false.
pub fn fit(history: &[IterationStats]) -> Option<TimingModel> {
    if history.iter().all(|h| h.partial) {
        return None;
    }
    // Robustness: one row per distinct (NF, camera paths), each value the median over the
    // iterations at those counts, so a stalled iteration cannot pull the fit.
    let mut groups: Vec<((u64, u64), Vec<&IterationStats>)> = Vec::new();
    // An iteration a signal stopped partway timed only part of its work: left out.
    for h in history.iter().filter(|h| !h.partial) {
        let key = (h.nf, h.counts.camera_paths);
        match groups.iter_mut().find(|g| g.0 == key) {
            Some(g) => g.1.push(h),
            None => groups.push((key, vec![h])),
        }
    }
    let med = |g: &[&IterationStats], f: &dyn Fn(&IterationStats) -> f64| {
        median(g.iter().map(|h| f(h)).collect())
    };
    let rows: Vec<IterationStats> = groups
        .iter()
        .map(|(_, g)| IterationStats {
            iteration: 0,
            partial: false,
            nf: g[0].nf,
            seconds: crate::render::PhaseSeconds {
                total: med(g, &|h| h.seconds.total),
                light: med(g, &|h| h.seconds.light),
                build: med(g, &|h| h.seconds.build),
                camera: med(g, &|h| h.seconds.camera),
                merge: med(g, &|h| h.seconds.merge),
            },
            counts: crate::render::Counts {
                light_paths: g[0].counts.light_paths,
                photons: med(g, &|h| h.counts.photons as f64) as u64,
                camera_paths: g[0].counts.camera_paths,
                merge_queries: med(g, &|h| h.counts.merge_queries as f64) as u64,
                photons_found: med(g, &|h| h.counts.photons_found as f64) as u64,
            },
        })
        .collect();
    let history = &rows[..];
    let light: Vec<(f64, f64, f64)> = history
        .iter()
        .map(|h| (1.0, h.nf as f64, h.seconds.light + h.seconds.build))
        .collect();
    let (a0, tl) = nnls2(&light);
    let cam = median(
        history
            .iter()
            .map(|h| h.seconds.camera / h.counts.camera_paths.max(1) as f64)
            .collect(),
    );
    let merge: Vec<(f64, f64, f64)> = history
        .iter()
        .map(|h| {
            (
                h.counts.merge_queries as f64,
                h.counts.photons_found as f64,
                h.seconds.merge,
            )
        })
        .collect();
    let (mq, mf) = nnls2(&merge);
    let paths: f64 = history.iter().map(|h| h.counts.camera_paths as f64).sum();
    let queries: f64 = history.iter().map(|h| h.counts.merge_queries as f64).sum();
    let found_per_light: f64 = history
        .iter()
        .map(|h| h.counts.photons_found as f64 / h.nf.max(1) as f64)
        .sum();
    let rest = median(
        history
            .iter()
            .map(|h| {
                h.seconds.total
                    - h.seconds.light
                    - h.seconds.build
                    - h.seconds.camera
                    - h.seconds.merge
            })
            .collect(),
    );
    let distinct = |f: fn(&IterationStats) -> u64| {
        let mut v: Vec<u64> = history.iter().map(f).collect();
        v.sort();
        v.dedup();
        v.len()
    };
    let varied = distinct(|h| h.nf) >= 2;
    Some(
        TimingModel {
            t0: a0 + rest,
            t_light: tl,
            t_camera: cam + mq * queries / paths.max(1.0),
            t_merge: mf * found_per_light / paths.max(1.0),
            from_design: varied,
        }
        .clamped(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::{Counts, PhaseSeconds};
    use crate::rng::{Purpose, Rng};

    fn obs(m: &TimingModel, nf: u64, paths: u64, noise: f64) -> IterationStats {
        let t = m.seconds(nf as f64, paths as f64) * (1.0 + noise);
        IterationStats {
            iteration: 0,
            nf,
            seconds: PhaseSeconds {
                total: t,
                light: m.t_light * nf as f64 * (1.0 + noise),
                build: 0.0,
                camera: m.t_camera * paths as f64 * (1.0 + noise),
                merge: m.t_merge * paths as f64 * nf as f64 * (1.0 + noise),
            },
            counts: Counts {
                light_paths: nf,
                camera_paths: paths,
                merge_queries: 2 * paths,
                // photons found per query grow with NF
                photons_found: 2 * paths * nf / 10_000,
                ..Default::default()
            },
            partial: false,
        }
    }

    #[test]
    fn design_fit_recovers_the_coefficients_despite_outliers() {
        let truth = TimingModel {
            t0: 0.01,
            t_light: 2e-7,
            t_camera: 3e-7,
            t_merge: 4e-12,
            from_design: true,
        };
        let mut rng = Rng::new(1, 0, Purpose::LightPath, 0);
        let mut h = Vec::new();
        for k in 0..40 {
            let nf = if k % 2 == 0 { 100_000 } else { 50_000 };
            let p = if (k / 2) % 2 == 0 { 400_000 } else { 200_000 };
            // 2% jitter, and every tenth iteration a 3x stall.
            let noise = 0.02 * (rng.uniform() as f64 - 0.5) + if k % 10 == 9 { 2.0 } else { 0.0 };
            h.push(obs(&truth, nf, p, noise));
        }
        let m = fit(&h).unwrap();
        assert!(m.from_design);
        // Predictions 4x away stay within 3% (the jitter is 1%, the stalls are voted out).
        for (nf, p) in [
            (400_000u64, 400_000u64),
            (100_000, 1_600_000),
            (25_000, 100_000),
        ] {
            let (a, b) = (
                m.seconds(nf as f64, p as f64),
                truth.seconds(nf as f64, p as f64),
            );
            assert!((a / b - 1.0).abs() < 0.03, "at ({nf}, {p}): {a} vs {b}");
        }
    }

    #[test]
    fn a_single_count_falls_back_to_the_phases() {
        let truth = TimingModel {
            t0: 0.0,
            t_light: 2e-7,
            t_camera: 3e-7,
            t_merge: 0.0,
            from_design: false,
        };
        let h: Vec<_> = (0..5).map(|_| obs(&truth, 100_000, 400_000, 0.0)).collect();
        let m = fit(&h).unwrap();
        assert!(!m.from_design);
        assert!((m.t_light / 2e-7 - 1.0).abs() < 1e-9 && (m.t_camera / 3e-7 - 1.0).abs() < 1e-9);
        assert!(
            (m.seconds(100_000.0, 400_000.0) / truth.seconds(100_000.0, 400_000.0) - 1.0).abs()
                < 1e-9
        );
    }
}
