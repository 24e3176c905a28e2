//! The worker's snapshots: what each holds and when the analysis is redone, and Apply's
//! steps toward the optimum after it.

use super::*;

impl Worker {
    /// Publish a snapshot. The region statistics (jackknifed over blocks and pairs of
    /// blocks), the suggestion and (while its view is shown) the tail map are recomputed
    /// about once a second (less often where they cost more than 12.5 ms), or at once after
    /// any command (`Publish::AfterCommand`) or a new region.
    pub(super) fn publish(&mut self, why: Publish) {
        // Long: a snapshot is assembled in one place, in the order its parts depend on each
        // other (noise, the analysis when due, the tracks, the goal), under one timing of its
        // own cost.
        let changed = why == Publish::AfterCommand;
        let Some(r) = &self.renderer else { return };
        let (w, h) = (r.width, r.height);
        let region = self.region.unwrap_or([0, 0, w, h]);
        let noise = crate::viewer::snapshot::NoiseMap::build(r.accum.len(), |p| r.noise_at(p));
        // At most an eightieth of the worker's time goes to them: the render waits meanwhile
        // (at 160x160 they take about 85 ms on two cores, 120 ms with the tail map, so
        // they are recomputed every 7-10 s; a change or a new region recomputes them at once).
        // Under load their cost grows with the competition: the cadence is capped at
        // ANALYSIS_AGE_MAX, so the panel is never older than that (the worker's share is then
        // larger than an eightieth).
        let every = analysis_every(self.stats_cost);
        let due = changed
            || self.last_plan.elapsed() >= every
            || self.stats.as_ref().is_none_or(|s| s.0 != region);
        let t0 = Instant::now();
        let model = timing::fit(&r.history[r.history.len().saturating_sub(64)..]);
        // The analysis every caller shares (analysis::report), when it is due.
        let mut reference_result = None;
        if due {
            let plan_options = plan::PlanOptions {
                roi: region,
                absolute: false,
                target_rms: self.target,
                per_pixel: true,
            };
            let reference = self.reference.as_ref().map(|a| {
                let nested = a.run == Some(r.run) || (a.run.is_none() && a.data.nested_in(r));
                (a.data.as_ref(), nested)
            });
            let options = crate::analysis::report::ReportOptions {
                roi: region,
                stats: true,
                plan: match (r.iteration >= 2, &model) {
                    (true, Some(m)) => Some((m, plan_options)),
                    _ => None,
                },
                reference,
            };
            let planned = options.plan.is_some();
            let report = crate::analysis::report::Report::of(r, &options);
            // A reference that cannot be compared with says why; the rest of the analysis stands.
            reference_result = match (&report.reference, &report.reference_problem) {
                (Some(e), _) => Some(Ok(*e)),
                (None, Some(p)) => Some(Err(p.clone())),
                _ => None,
            };
            let flagged = !report.stats.terms_reliable();
            self.stats = Some((region, report.stats));
            self.error_estimate = report.estimate;
            self.bias_map = report.estimate.map(|e| {
                Arc::new(crate::analysis::bias::bias_map(
                    &r.accum,
                    w,
                    h,
                    e.p.value.unwrap_or(2.0),
                ))
            });
            // A term newly flagged: back to gathering every iteration (the flags, not the
            // standard errors, drive the schedule: see render::Schedule).
            self.restart_schedule |= flagged && !self.flagged;
            self.flagged = flagged;
            if planned {
                if let Some(p) = &report.plan {
                    self.mix_sums = Some(crate::analysis::optimise::sums(&p.comps));
                }
                self.plan = report.plan.map(|p| (p.suggestion, p.map));
                self.plan_at = r.iteration;
            }
        }
        let region_stats = self.stats.as_ref().map(|s| s.1).unwrap_or_default();
        if due {
            if self.tails_shown {
                self.tail_map = Some(Arc::new(r.tail_map()));
            }
            self.last_plan = Instant::now();
            self.stats_cost = t0.elapsed();
        }
        let elapsed = self.started.elapsed().as_secs_f64();
        if due {
            self.reference_error = None;
            if let (Some(a), Some(e)) = (&self.reference, reference_result) {
                let rf = &a.data;
                match e {
                    Err(err) => self.error(format!("A: {err}")),
                    Ok(e) => {
                        // The variance the components predict for the image, weighted as the error is.
                        let (mut pv, mut np) = (0.0, 0usize);
                        for q in r.roi_pixels(region) {
                            let p = noise.get(q);
                            np += 1;
                            if let (Some(v), true) = (p.var_predicted, p.iterations > 0.0) {
                                pv += v.max(0.0) / p.iterations / (rf.y[q] * rf.y[q] + e.eps);
                            }
                        }
                        if let (Some(m), Some(v), Some(b)) =
                            (e.rel_mse.value, e.variance.value, e.bias2.value)
                        {
                            self.error_track.push(ErrorPoint {
                                seconds: elapsed,
                                rel_mse: m,
                                variance: v,
                                bias2: b,
                                bias2_se: e.bias2.se.unwrap_or(f64::NAN),
                                predicted_variance: pv / np.max(1) as f64,
                                reference_variance: e.reference_variance,
                            });
                        }
                        self.reference_error = Some(e);
                    }
                }
            }
        }
        let (g_it, g_t) = (
            r.iteration.saturating_sub(self.goal_start.0),
            self.goal_start.1.elapsed().as_secs_f64(),
        );
        let per_it = if g_it > 0 { g_t / g_it as f64 } else { 0.0 };
        // Final-image rms so far: measured from Var(S)/NI, predicted from sigma^2 / NI.
        // The weights are the region statistics' own (noise/region.rs `rel_weight`).
        let mut meas = (0.0, 0usize);
        let mut pred = (0.0, 0usize);
        let lit: Vec<f64> = r
            .roi_pixels(region)
            .map(|q| noise.get(q).l)
            .filter(|&l| l > 0.0)
            .collect();
        let lbar = lit.iter().sum::<f64>() / lit.len().max(1) as f64;
        for q in r.roi_pixels(region) {
            let p = noise.get(q);
            if p.l > 0.0 && p.iterations >= 2.0 {
                let wt = crate::noise::region::rel_weight(p.l, lbar);
                if let Some(v) = p.var_measured {
                    meas.0 += v / p.iterations * wt;
                    meas.1 += 1;
                }
                if let Some(v) = p.var_predicted {
                    pred.0 += v.max(0.0) / p.iterations * wt;
                    pred.1 += 1;
                }
            }
        }
        let rms_now = (meas.1 > 0).then(|| (meas.0 / meas.1 as f64).sqrt());
        if self.goal.reached.is_none() {
            let g = &mut self.goal;
            g.held = false;
            let reached = match g.goal {
                Goal::None => None,
                Goal::Iterations(n) => {
                    g.progress = Some((g_it as f64 / n.max(1) as f64).min(1.0));
                    g.eta = Some(per_it * n.saturating_sub(g_it) as f64);
                    (g_it >= n).then(|| format!("{n} iterations"))
                }
                Goal::Seconds(sec) => {
                    g.progress = Some((g_t / sec).min(1.0));
                    g.eta = Some((sec - g_t).max(0.0));
                    (g_t >= sec).then(|| format!("{sec} s"))
                }
                Goal::Rms(t) => match rms_now {
                    Some(now) => {
                        // rms falls as 1/sqrt(time): the time to go is t_so_far ((now/t)^2 - 1).
                        g.progress = Some((t / now).powi(2).min(1.0));
                        g.eta = Some((elapsed * ((now / t).powi(2) - 1.0)).max(0.0));
                        let met = now <= t;
                        g.held = met && !region_stats.terms_reliable();
                        (met && !g.held).then(|| format!("relative rms {now:.4} <= {t}"))
                    }
                    None => None,
                },
            };
            if let Some(what) = reached {
                g.reached = Some(what);
                g.eta = Some(0.0);
                self.paused = true;
            }
        }
        if meas.1 > 0 && pred.1 > 0 {
            self.rms_track.push(RmsPoint {
                seconds: elapsed,
                measured: (meas.0 / meas.1 as f64).sqrt(),
                predicted: (pred.0 / pred.1 as f64).sqrt(),
            });
        }
        if let (true, Some(p), Some(m)) = (
            due,
            region_stats.sigma_predicted.value,
            region_stats.sigma_measured.value,
        ) {
            self.sigma_track.push(SigmaPoint {
                iteration: r.iteration,
                predicted: p,
                measured: m,
            });
        }
        for t in [
            &mut self.rms_track as &mut dyn TrackTrim,
            &mut self.sigma_track,
            &mut self.error_track,
        ] {
            t.trim(2000);
        }
        let nb: Vec<u32> = (0..r.accum.len()).map(|p| r.nb_at(p)).collect();
        let memory = crate::render::memory_estimate(
            &r.scene,
            &r.settings,
            w,
            h,
            rayon::current_num_threads(),
            r.held(),
            u64::MAX,
        ) + (w as u64 * h as u64) * crate::render::snapshot_pixel_bytes();
        // The image: with the iterations before the last change of counts kept, or the mean.
        let (image, kept) = match self.kept_image() {
            Some(m) => (m.image, Some((m.pilot_iterations, m.pilot_weight))),
            None => (r.mean_image(), None),
        };
        self.seq += 1;
        let snap = Snapshot {
            seq: self.seq,
            scene: r.scene.name.clone(),
            width: w,
            height: h,
            iteration: r.iteration,
            elapsed,
            settings: r.settings.clone(),
            image,
            kept,
            noise,
            nb,
            history: r.history[r.history.len().saturating_sub(200)..].to_vec(),
            samples_per_pixel: r
                .history
                .iter()
                .map(|h| h.counts.camera_paths as f64)
                .sum::<f64>()
                / (w as f64 * h as f64).max(1.0),
            model,
            suggestion: self.plan.as_ref().map(|p| p.0.clone()),
            starvation: self
                .plan
                .as_ref()
                .and_then(|p| p.1.as_ref().map(|m| m.starvation.clone())),
            region,
            region_stats,
            analysis_age: self.last_plan.elapsed().as_secs_f64(),
            tail_map: self.tail_map.clone(),
            rms_track: self.rms_track.clone(),
            sigma_track: self.sigma_track.clone(),
            memory_bytes: memory,
            paused: self.paused,
            goal: self.goal.clone(),
            reference: self.reference.clone(),
            reference_error: self.reference_error,
            error_estimate: self.error_estimate,
            bias_map: self.bias_map.clone(),
            error_track: self.error_track.clone(),
            radius_choice: self.radius_choice.clone(),
        };
        if let Ok(mut s) = self.shared.lock() {
            s.latest = Some(Arc::new(snap));
        }
        self.last_publish = Instant::now();
        // A command's result and a reached goal at once; the render's progress when due.
        (self.repaint)(changed || self.goal.reached.is_some() && self.paused);
    }

    /// After Apply: once a plan has been made from `STEP_ITERATIONS` iterations at the
    /// applied counts, apply it again while it is recommended and ends on the edge of the
    /// box the timing model is trusted in (the optimum lies beyond), at most `APPLY_STEPS`
    /// times, saying each step; stop, saying why, otherwise.
    pub(super) fn step_toward_optimum(&mut self) {
        let Some((left, at)) = self.stepping else {
            return;
        };
        let Some(r) = &self.renderer else {
            self.stepping = None;
            return;
        };
        if self.plan_at < at + STEP_ITERATIONS {
            return;
        }
        let Some((sug, _)) = &self.plan else {
            self.stepping = None;
            return;
        };
        if sug.recommended && sug.at_trust_edge && left > 0 {
            let mut s = r.settings.clone();
            s.nf = sug.nf;
            s.nb = sug.nb;
            s.nb_map = None;
            let msg = format!(
                "Apply, step {}: NF {}, NB {} ({})",
                APPLY_STEPS - left + 2,
                sug.nf,
                sug.nb,
                sug.decided_by
            );
            match self.update_settings(s) {
                Ok(()) => {
                    self.stepping =
                        Some((left - 1, self.renderer.as_ref().map_or(0, |r| r.iteration)));
                    self.message(msg);
                }
                Err(e) => {
                    self.stepping = None;
                    self.error(format!("{e:#}"));
                }
            }
        } else {
            let msg = format!(
                "Apply: the steps end at NF {}, NB {} ({})",
                r.settings.nf,
                r.settings.nb,
                sug.recommendation()
            );
            self.stepping = None;
            self.message(msg);
        }
    }
}

/// How often the analysis is redone when its last run took `cost`: an eightieth of the
/// worker's time, at most once a second, and at least every `ANALYSIS_AGE_MAX`.
pub(super) fn analysis_every(cost: Duration) -> Duration {
    Duration::from_secs(1).max(cost * 80).min(ANALYSIS_AGE_MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cadence_is_an_eightieth_within_its_bounds() {
        assert_eq!(
            analysis_every(Duration::from_millis(5)),
            Duration::from_secs(1)
        );
        assert_eq!(
            analysis_every(Duration::from_millis(100)),
            Duration::from_secs(8)
        );
        // Under load the statistics cost more; the panel is still redone every 10 s.
        assert_eq!(analysis_every(Duration::from_secs(2)), ANALYSIS_AGE_MAX);
    }
}
