//! One analysis of a render's state, shared by every caller: `bdpm render`, `bdpm suggest`
//! (each round), `bdpm converge` (each point of a curve) and the viewer's worker ask
//! `Report::of` for what they show, so a new statistic is added once. The region table,
//! the JSON summaries and the viewer's side panel are views of a `Report`.

use crate::analysis::bias::{self, ErrorEstimate};
use crate::analysis::plan::{self, Plan, PlanOptions};
use crate::analysis::reference::{self, Reference, ReferenceError};
use crate::analysis::timing::TimingModel;
use crate::noise::RegionStats;
use crate::render::Renderer;
use anyhow::Result;
use std::time::Instant;

/// What a report is asked for.
#[derive(Clone, Copy)]
pub struct ReportOptions<'a> {
    /// The region [x0, y0, x1, y1).
    pub roi: [u32; 4],
    /// The region statistics (the table) and the error estimated without a reference; off
    /// where only the error against a reference is wanted.
    pub stats: bool,
    /// The plan and suggestion, from this timing model.
    pub plan: Option<(&'a TimingModel, PlanOptions)>,
    /// The error against this reference, and whether it is an earlier state of the run.
    pub reference: Option<(&'a Reference, bool)>,
}

/// The analysis of one state of a render.
pub struct Report {
    pub stats: RegionStats,
    /// The plan, where asked for and possible.
    pub plan: Option<Plan>,
    /// Why no plan could be made, where one was asked for.
    pub plan_error: Option<String>,
    pub reference: Option<ReferenceError>,
    /// The error estimated without a reference (variance and the merges' bias, from the
    /// nested radii); None for the path tracer, or where not estimable yet.
    pub estimate: Option<ErrorEstimate>,
    /// Why the reference could not be compared with, where one was given.
    pub reference_problem: Option<String>,
    /// Seconds spent on the statistics, the plan and the reference error.
    pub seconds: [f64; 3],
}

impl Report {
    pub fn of(r: &Renderer, o: &ReportOptions) -> Report {
        let t = Instant::now();
        let stats = if o.stats && r.settings.stats {
            r.region(o.roi)
        } else {
            RegionStats::default()
        };
        let t_stats = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let (plan, plan_error) = match o.plan {
            Some((m, po)) if r.settings.stats => match plan::plan(r, m, &po, &stats) {
                Ok(p) => (Some(p), None),
                Err(e) => (None, Some(format!("{e:#}"))),
            },
            Some(_) => (
                None,
                Some("the noise components are off (--no-stats)".into()),
            ),
            None => (None, None),
        };
        let t_plan = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let (reference, reference_problem) = match o.reference {
            None => (None, None),
            Some((rf, nested)) => {
                match reference::reference_error(&r.accum, r.roi_pixels(o.roi), rf, nested) {
                    Ok(e) => (Some(e), None),
                    Err(e) => (None, Some(format!("{e:#}"))),
                }
            }
        };
        // Part of the statistics: not computed where only the error is wanted (converge's
        // points).
        let estimate = match r.settings.integrator {
            crate::render::Integrator::Bdpm if o.stats => {
                let c = &r.scene.camera;
                bias::error_estimate(&r.accum, c.width, c.height, r.roi_pixels(o.roi))
            }
            _ => None,
        };
        Report {
            stats,
            plan,
            plan_error,
            reference,
            estimate,
            reference_problem,
            seconds: [t_stats, t_plan, t.elapsed().as_secs_f64()],
        }
    }

    /// The reference error, or the reason it could not be had (callers that must have it).
    pub fn reference_or_fail(&self) -> Result<Option<ReferenceError>> {
        match &self.reference_problem {
            Some(p) => anyhow::bail!("{p}"),
            None => Ok(self.reference),
        }
    }
}
