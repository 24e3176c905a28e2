//! The pilot: a short render that spans the box of counts a suggestion may move in, the
//! timing model fitted to it, and the plan made from its moments. `suggest`, `converge`, the
//! radius decision and the viewer all start from it.

use crate::analysis::plan::{Plan, PlanOptions};
use crate::analysis::report::{Report, ReportOptions};
use crate::analysis::timing::{self, TimingModel};
use crate::render::Renderer;
use crate::signal::interrupted;
use anyhow::{bail, Context, Result};
use std::sync::Arc;

/// The pilot: `iters` iterations spanning the box a suggestion may move in (NF and NB each at
/// 1/2, 1 and 2 times the current counts, a 3x3 design), then the timing model fitted to
/// them. NB at 2x too: fitted from NB at 1/2 and 1x only, the model overstated the time at
/// twice the camera paths by up to 21% (benches/advice.sh, part timing).
/// The renderer returned is back at the base counts, its components kept.
pub fn pilot(
    scene: &Arc<crate::scene::Scene>,
    base: &crate::render::Settings,
    iters: u64,
) -> Result<(Renderer, timing::TimingModel)> {
    pilot_until(scene, base, iters, &|| false)
}

/// `pilot`, ending early (as a signal ends it) when `stop` says so after an iteration.
pub fn pilot_until(
    scene: &Arc<crate::scene::Scene>,
    base: &crate::render::Settings,
    iters: u64,
    stop: &dyn Fn() -> bool,
) -> Result<(Renderer, timing::TimingModel)> {
    let mut r = Renderer::new(scene.clone(), base.clone())?;
    for k in 0..iters {
        let mut s = base.clone();
        s.nf = ((base.nf as f64 * [1.0, 0.5, 2.0][(k % 3) as usize]).round() as u64).max(2);
        s.nb = match (k / 3) % 3 {
            0 => base.nb,
            1 => (base.nb / 2).max(1),
            _ => base.nb.saturating_mul(2).min(1 << 24),
        };
        r.update(s)?;
        r.iterate();
        if interrupted().is_some() || stop() {
            break;
        }
    }
    if r.iteration < 9 {
        bail!(
            "interrupted after {} pilot iterations: too few to fit the timing model",
            r.iteration
        );
    }
    r.update(base.clone())?;
    let model = timing::fit(&r.history).context("no iterations")?;
    Ok((r, model))
}

/// A pilot (`pilot`) and the plan made from it over `opts.roi`, with the region's statistics.
pub fn pilot_plan(
    scene: &Arc<crate::scene::Scene>,
    base: &crate::render::Settings,
    iters: u64,
    opts: &PlanOptions,
) -> Result<(Renderer, TimingModel, Plan)> {
    pilot_plan_until(scene, base, iters, opts, &|| false)
}

/// `pilot_plan`, its pilot ending early when `stop` says so (`pilot_until`).
pub fn pilot_plan_until(
    scene: &Arc<crate::scene::Scene>,
    base: &crate::render::Settings,
    iters: u64,
    opts: &PlanOptions,
    stop: &dyn Fn() -> bool,
) -> Result<(Renderer, TimingModel, Plan)> {
    let (r, m) = pilot_until(scene, base, iters, stop)?;
    let report = Report::of(
        &r,
        &ReportOptions {
            roi: opts.roi,
            stats: true,
            plan: Some((&m, *opts)),
            reference: None,
        },
    );
    match report.plan {
        Some(pl) => Ok((r, m, pl)),
        None => bail!("{}", report.plan_error.unwrap_or_default()),
    }
}
