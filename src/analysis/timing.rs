//! The cost model of one iteration (noise-model.md §5):
//!     T = t0 + tL NF + sum_p NB_p (tC + tM NF)
//! fitted online from the iterations' timed phases and counts.
//!
//! The fit is phase by phase, each phase on the counts that drive it (see `fit`): light
//! tracing and the photon-map build on NF, camera tracing on camera paths, merging on merge
//! queries and photons found (found per query grows with NF: that is what makes tM), each
//! with a constant for its work per pixel where the counts varied enough to see it. Rows are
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

/// Non-negative least squares of y on up to three regressors, relative residuals (weights
/// 1/y^2): the feasible fit with the smallest residual among the `candidates` (subsets of the
/// regressors, by index), each solved by its normal equations. A subset whose regressors are
/// close to collinear is not tried (the data cannot tell them apart); ties go to the earlier
/// candidate. The coefficients of regressors a candidate leaves out are 0.
fn nnls<const K: usize>(rows: &[([f64; K], f64)], candidates: &[&[usize]]) -> [f64; K] {
    let mut best = (f64::INFINITY, [0.0; K]);
    let w = |y: f64| 1.0 / (y * y).max(1e-24);
    for &set in candidates {
        let m = set.len();
        // The normal equations of the subset, with their right-hand side in column m.
        let mut a = [[0.0f64; 4]; 3];
        for (x, y) in rows {
            for (i, &ri) in set.iter().enumerate() {
                for (j, &rj) in set.iter().enumerate() {
                    a[i][j] += w(*y) * x[ri] * x[rj];
                }
                a[i][m] += w(*y) * x[ri] * y;
            }
        }
        let diag: [f64; 3] = std::array::from_fn(|i| if i < m { a[i][i] } else { 1.0 });
        if diag.iter().any(|&d| d <= 0.0) {
            continue;
        }
        let Some((c, det)) = solve(&mut a, m) else {
            continue;
        };
        // Only trust a fit of several terms when they are far from collinear: the Gram
        // determinant over the product of its diagonal (1 for orthogonal regressors).
        if m > 1 && det <= 1e-3 * diag.iter().product::<f64>() {
            continue;
        }
        if c[..m].iter().any(|&v| v < 0.0 || !v.is_finite()) {
            continue;
        }
        let mut coef = [0.0; K];
        for (i, &ri) in set.iter().enumerate() {
            coef[ri] = c[i];
        }
        let r: f64 = rows
            .iter()
            .map(|(x, y)| {
                let f: f64 = (0..K).map(|k| coef[k] * x[k]).sum();
                ((f - y) / y.max(1e-12)).powi(2)
            })
            .sum();
        // Better by more than rounding: exact fits (one row, each candidate fits it) leave
        // residuals of 0 or about 1e-32, a tie that goes to the earlier candidate.
        if r < best.0 * (1.0 - 1e-9) - 1e-24 * rows.len() as f64 {
            best = (r, coef);
        }
    }
    best.1
}

/// Solve the m x m system `a` (right-hand side in column m) by Gaussian elimination with
/// partial pivoting: the solution and the matrix's determinant (None where it is singular).
fn solve(a: &mut [[f64; 4]; 3], m: usize) -> Option<([f64; 3], f64)> {
    let mut det = 1.0;
    for col in 0..m {
        let piv = (col..m).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[piv][col] == 0.0 {
            return None;
        }
        if piv != col {
            a.swap(piv, col);
            det = -det;
        }
        det *= a[col][col];
        for r in col + 1..m {
            let f = a[r][col] / a[col][col];
            for c in col..=m {
                a[r][c] -= f * a[col][c];
            }
        }
    }
    let mut x = [0.0; 3];
    for r in (0..m).rev() {
        let s: f64 = (r + 1..m).map(|c| a[r][c] * x[c]).sum();
        x[r] = (a[r][m] - s) / a[r][r];
    }
    Some((x, det))
}

/// Fit the model to the iterations seen, phase by phase (see the module note):
/// - light tracing + photon-map build = a0 + tL NF,
/// - camera tracing = c0 + c P (P camera paths),
/// - merging = m0 + m_q Q + m_f Found (Q merge queries, Found photons found; found per
///   query grows with NF, so m_f is what makes merging cost grow with NF),
///
/// then tC = c + m_q Q/P and tM = m_f Found/(P NF) at the counts' average ratios, and t0 is
/// a0 + c0 + m0 plus the median time outside the phases. The constants c0 and m0 are the
/// work done once per pixel and iteration (the estimates of each pixel, its accumulators):
/// without them, a pilot that varies NB reads that work as a per-path cost and overstates
/// the time wherever NB grows. Each regression is non-negative least squares;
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
    // An iteration that faulted in a fresh block plane paid a one-off cost: left out where
    // every group has iterations that did not (the model is of the render's steady state; a
    // fresh pilot's first BLOCKS iterations all touch a new plane). Where some group has
    // none, all are kept: some groups without their first touches and others with them
    // would skew the design more than first touches in all.
    if groups.iter().all(|(_, g)| g.iter().any(|h| !h.first_touch)) {
        for (_, g) in groups.iter_mut() {
            g.retain(|h| !h.first_touch);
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
            first_touch: false,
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
    // Each phase on the counts that drive it, with a constant where the rows can tell one
    // apart (a per-iteration cost of the phase: for the camera pass and merging, the
    // per-pixel work of writing the estimates, which does not grow with the paths). At one
    // setting of the counts the two-term fits are collinear and skipped, and the part that
    // grows comes before the constant alone: everything goes to the part that grows.
    const WITH_CONSTANT: [&[usize]; 3] = [&[0, 1], &[1], &[0]];
    let light: Vec<([f64; 2], f64)> = history
        .iter()
        .map(|h| ([1.0, h.nf as f64], h.seconds.light + h.seconds.build))
        .collect();
    let [a0, tl] = nnls(&light, &WITH_CONSTANT);
    let camera: Vec<([f64; 2], f64)> = history
        .iter()
        .map(|h| ([1.0, h.counts.camera_paths as f64], h.seconds.camera))
        .collect();
    let [c0, cam] = nnls(&camera, &[&[1], &[0, 1], &[0]]);
    let merge: Vec<([f64; 3], f64)> = history
        .iter()
        .map(|h| {
            (
                [
                    1.0,
                    h.counts.merge_queries as f64,
                    h.counts.photons_found as f64,
                ],
                h.seconds.merge,
            )
        })
        .collect();
    // Ties (collinear regressors: the counts never varied) go to the photons found, the
    // regressor that grows with NF.
    let [m0, mq, mf] = nnls(
        &merge,
        &[&[1, 2], &[2], &[1], &[0, 1, 2], &[0, 1], &[0, 2], &[0]],
    );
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
            t0: a0 + c0 + m0 + rest,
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
    use crate::noise::BLOCKS;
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
            first_touch: false,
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

    /// A pilot's 3x3 design over a render whose camera pass and merging each cost a constant
    /// per iteration besides their per-path and per-photon parts (the per-pixel work), and
    /// whose first BLOCKS iterations fault in fresh memory: the fit finds the constants,
    /// leaves the first touches out, and predicts 4x away (NB up, NF down: where a fit
    /// without the constants overstated the time) within 1%.
    #[test]
    fn per_iteration_constants_and_first_touches_are_fitted_apart() {
        let (c0, c, m0, mq, mf, tl) = (0.5e-3, 8.5e-8, 1.9e-3, 2.8e-8, 1.5e-8, 1.2e-7);
        let truth = |nf: f64, p: f64| {
            let (q, found) = (1.6 * p, 1.6 * p * nf * 5.4e-5);
            (tl * nf, c0 + c * p, m0 + mq * q + mf * found, q, found)
        };
        // 27 iterations: three of each design point, two of them first touches for seven of
        // the nine (their medians would be first touches); 48: the default pilot.
        for n in [27u64, 48] {
            let mut rng = Rng::new(3, 0, Purpose::LightPath, 0);
            let h: Vec<IterationStats> = (0..n)
                .map(|k| {
                    let nf = 20_000.0 * [1.0, 0.5, 2.0][(k % 3) as usize];
                    let p = 65_536.0 * [1.0, 0.5, 2.0][((k / 3) % 3) as usize];
                    let (l, cam, merge, q, found) = truth(nf, p);
                    let jitter = 1.0 + 0.01 * (rng.uniform() as f64 - 0.5);
                    let touch = if k < BLOCKS as u64 { 3e-3 } else { 0.0 };
                    IterationStats {
                        iteration: k,
                        nf: nf as u64,
                        seconds: PhaseSeconds {
                            total: (l + cam + merge + touch) * jitter,
                            light: l * jitter,
                            build: 0.0,
                            camera: cam * jitter,
                            merge: (merge + touch) * jitter,
                        },
                        counts: Counts {
                            light_paths: nf as u64,
                            camera_paths: p as u64,
                            merge_queries: q as u64,
                            photons_found: found as u64,
                            ..Default::default()
                        },
                        partial: false,
                        first_touch: k < BLOCKS as u64,
                    }
                })
                .collect();
            let m = fit(&h).unwrap();
            assert!(m.from_design);
            let ratio = |nf: f64, p: f64| {
                let t = truth(nf, p);
                m.seconds(nf, p) / (t.0 + t.1 + t.2)
            };
            let base = ratio(20_000.0, 65_536.0);
            for (nf, p) in [
                (5_000.0, 262_144.0),
                (80_000.0, 65_536.0),
                (10_000.0, 131_072.0),
            ] {
                let r = ratio(nf, p) / base;
                assert!(
                    (r - 1.0).abs() < 0.01,
                    "{n} iterations, at ({nf}, {p}): {r}"
                );
            }
        }
    }

    /// One setting of the counts, whatever its times: each phase goes to its part that
    /// grows, never to the constant (an exact fit of each candidate leaves only rounding).
    #[test]
    fn one_setting_of_the_counts_never_fits_a_constant() {
        let mut rng = Rng::new(5, 0, Purpose::LightPath, 0);
        for _ in 0..2000 {
            let mut u = || rng.uniform() as f64;
            let (nf, paths) = ((1.0 + 1e5 * u()) as u64, (1.0 + 1e6 * u()) as u64);
            let (tl, tc, tm) = (1e-3 * u() + 1e-9, 1e-2 * u() + 1e-9, 1e-2 * u() + 1e-9);
            let h = IterationStats {
                iteration: 0,
                nf,
                seconds: PhaseSeconds {
                    total: tl + tc + tm,
                    light: tl,
                    build: 0.0,
                    camera: tc,
                    merge: tm,
                },
                counts: Counts {
                    light_paths: nf,
                    camera_paths: paths,
                    merge_queries: 2 * paths,
                    photons_found: 3 * paths,
                    ..Default::default()
                },
                partial: false,
                first_touch: false,
            };
            let m = fit(&[h]).unwrap();
            // (t0 holds the time outside the phases: here rounding only)
            assert!(
                m.t0 <= 1e-12 * (tl + tc + tm),
                "a constant at ({nf}, {paths}): {m:?}"
            );
            let t = m.seconds(nf as f64, paths as f64);
            assert!(
                (t / (tl + tc + tm) - 1.0).abs() < 1e-9,
                "{t} vs {}",
                tl + tc + tm
            );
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
