//! "Choose the radius": the radius stage of `suggest --budget` run from the viewer, at the
//! current render's scene, radius and counts (the suggestion's where it is recommended), and
//! Apply setting all three when it recommends another radius.

use super::*;
use crate::analysis::radius::stage::{self, Aim, Stage};
use crate::analysis::radius::RadiusDecision;

/// The least pilot iterations of each radius (`suggest --pilot-iters`' default).
const PILOT_ITERS: u64 = 48;

impl Worker {
    /// Run the radius stage for `budget` seconds of rendering. The render waits meanwhile
    /// (the pilots are renders of their own, 5% of the budget each at least); each pilot is
    /// said as it starts, and a shutdown asked for is heard between them.
    pub(super) fn choose_radius(&mut self, budget: f64) {
        self.radius_choice = None;
        let Some(r) = &self.renderer else {
            return self.error("no scene to choose the radius for".into());
        };
        if !(budget.is_finite() && budget > 0.0) {
            return self.error(format!(
                "the radius is chosen for a budget of seconds above 0 (got {budget})"
            ));
        }
        let Some(model) = timing::fit(&r.history[r.history.len().saturating_sub(64)..]) else {
            return self.error("no iterations yet to time the pilots by".into());
        };
        let mut first = r.settings.clone();
        first.nb_map = None;
        let common = match &self.plan {
            Some((g, _)) if g.recommended => (g.nf, g.nb),
            _ => (first.nf, first.nb),
        };
        let opts = plan::PlanOptions {
            roi: self.region.unwrap_or([0, 0, r.width, r.height]),
            absolute: false,
            target_rms: self.target,
            per_pixel: false,
        };
        let scene = r.scene.clone();
        let st = Stage {
            scene: &scene,
            first: &first,
            common,
            pilot_iters: PILOT_ITERS,
            radii: &stage::DEFAULT_RADII,
            opts,
            reuse: None,
            model: &model,
            keep_renderers: false,
        };
        let shared = self.shared.clone();
        let stop = || shared.lock().map_or(true, |s| s.shutdown);
        let t0 = Instant::now();
        let result = stage::run(
            &st,
            Aim::Budget(budget),
            &mut |f, k, n| {
                self.message(format!(
                    "choosing the radius for {budget:.0} s: pilot {k} of {n} (x{f}), the render waits"
                ))
            },
            &stop,
        );
        match result {
            Ok(c) => {
                let d = c.decision;
                self.message(format!(
                    "radius chosen in {:.1} s: {}",
                    t0.elapsed().as_secs_f64(),
                    choice_line(&d)
                ));
                self.radius_choice = Some(Arc::new(d));
            }
            Err(e) => {
                self.message("the radius was not chosen (the error says why)".into());
                self.error(format!("choosing the radius: {e:#}"))
            }
        }
    }

    /// The settings Apply renders at with a radius choice that recommends a change to the
    /// radius `shown` (the one the window showed): its radius and its counts there (None: no
    /// choice, the radius kept, or another choice made since).
    pub(super) fn radius_settings(&self, shown: f64) -> Option<Settings> {
        let (r, d) = (self.renderer.as_ref()?, self.radius_choice.as_ref()?);
        if !d.recommended || d.radius != shown {
            return None;
        }
        let p = &d.points[d.chosen];
        let mut s = r.settings.clone();
        s.radius = p.radius as f32;
        (s.nf, s.nb, s.nb_map) = (p.nf, p.nb, None);
        Some(s)
    }
}

/// The choice in a line: the radius and counts, or why the radius stays (`decided_by`).
pub fn choice_line(d: &RadiusDecision) -> String {
    let p = &d.points[d.chosen];
    if d.recommended {
        format!(
            "x{} (radius {:.4}) at NF {}, NB {}: {:.2}x lower error predicted, at least {:.2}x",
            d.factor, d.radius, p.nf, p.nb, d.predicted_gain, d.guaranteed_gain
        )
    } else {
        d.decided_by.clone()
    }
}
