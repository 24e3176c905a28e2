//! The radius stage: a pilot at each radius tried, all centred on the same counts with the
//! same seed, the ladder of their biases, and the decision among them (`decide`). Both
//! `suggest --budget` and the viewer's "Choose the radius" run it.

use super::{budget_for_target, decide, prepare, RadiusDecision, RadiusPoint};
use crate::analysis::bias::ladder::{ladder, Rung};
use crate::analysis::pilot::pilot_plan_until;
use crate::analysis::plan::{Plan, PlanOptions};
use crate::analysis::timing::TimingModel;
use crate::render::{Renderer, Settings};
use crate::scene::Scene;
use crate::signal::interrupted;
use anyhow::{Context, Result};
use std::sync::Arc;

/// The radii tried where none are given (`suggest --radii`, the viewer), as factors of the
/// scene's.
pub const DEFAULT_RADII: [f64; 4] = [0.5, 0.71, 1.41, 2.0];

/// What the stage decides for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Aim {
    /// The seconds the render will run.
    Budget(f64),
    /// A total error (relative MSE) to reach soonest.
    TargetError(f64),
}

/// The stage's inputs.
pub struct Stage<'a> {
    pub scene: &'a Arc<Scene>,
    /// The scene radius's settings (its counts are replaced by `common`).
    pub first: &'a Settings,
    /// The counts every radius's pilot is centred on.
    pub common: (u64, u32),
    /// The least pilot iterations (`--pilot-iters`).
    pub pilot_iters: u64,
    /// The factors of the scene's radius tried (1 is always tried besides).
    pub radii: &'a [f64],
    pub opts: PlanOptions,
    /// A pilot of the scene radius at `common` for `pilot_iters` iterations, reused where the
    /// stage's pilots are that long; and the timing model that sizes them.
    pub reuse: Option<(&'a Renderer, &'a TimingModel, &'a Plan)>,
    pub model: &'a TimingModel,
    /// Keep the chosen radius's renderer (a render follows and continues it).
    pub keep_renderers: bool,
}

/// What the stage found.
pub struct Chosen {
    pub decision: RadiusDecision,
    /// Where another radius is recommended: its pilot's model and plan, and its renderer where
    /// `keep_renderers`.
    pub chosen: Option<(Option<Renderer>, TimingModel, Plan)>,
    /// Where the radius is kept and its pilot ran afresh (longer than `pilot_iters`), with
    /// `keep_renderers`: that pilot and its model.
    pub kept: Option<(Renderer, TimingModel)>,
}

/// The iterations of each radius's pilot: `pilot_iters`, or with a budget as many as 5% of it
/// buys at the common counts, if more (the bias needs them, and a render after the stage
/// continues the chosen radius's pilot).
pub fn pilot_iterations(
    aim: Aim,
    model: &TimingModel,
    common: (u64, u32),
    pixels: f64,
    pilot_iters: u64,
) -> u64 {
    match aim {
        Aim::Budget(b) => {
            let t = model.seconds(common.0 as f64, common.1 as f64 * pixels);
            ((0.05 * b / t.max(1e-9)).ceil() as u64).clamp(pilot_iters, pilot_iters.max(4096))
        }
        Aim::TargetError(_) => pilot_iters,
    }
}

/// Run the stage. `progress` hears each pilot as it starts (its factor, its place, how many);
/// `stop` is asked after each pilot iteration (besides a signal): a stage stopped early
/// decides among the radii whose pilots finished, or fails where the first did not.
pub fn run(
    st: &Stage,
    aim: Aim,
    progress: &mut dyn FnMut(f64, usize, usize),
    stop: &dyn Fn() -> bool,
) -> Result<Chosen> {
    let stopped = || interrupted().is_some() || stop();
    let (w, h) = (st.scene.camera.width, st.scene.camera.height);
    let iters = pilot_iterations(aim, st.model, st.common, (w * h) as f64, st.pilot_iters);
    let total = st.radii.len() + 1;
    let pilot_at = |f: f64| -> Result<(Renderer, TimingModel, Plan)> {
        let mut s = st.first.clone();
        (s.nf, s.nb) = st.common;
        s.radius = (st.first.radius as f64 * f) as f32;
        pilot_plan_until(st.scene, &s, iters, &st.opts, stop)
            .with_context(|| format!("at radius x{f}"))
    };
    // The scene radius's: the pilot given where it ran at those counts for as long.
    let reuse = st
        .reuse
        .filter(|(r, _, _)| (r.settings.nf, r.settings.nb) == st.common && iters == st.pilot_iters);
    let fresh = match reuse {
        Some(_) => None,
        None => {
            progress(1.0, 1, total);
            Some(pilot_at(1.0)?)
        }
    };
    let (r0, m0, pl0) = match (&fresh, reuse) {
        (Some((r, m, pl)), _) => (r, m, pl),
        (None, Some(x)) => x,
        (None, None) => unreachable!("a pilot either ran or was reused"),
    };
    // Every radius is weighed over the scene radius's pixels with its weights, so that each
    // variance and each bias (the ladder's too) add in one measure.
    let first_point = RadiusPoint::of(r0, pl0, m0, 1.0, st.common, None, None);
    let (idx0, wts0) = (pl0.idx.clone(), first_point.weights.clone());
    let mut points = vec![first_point];
    let mut rungs = vec![Rung::of(&r0.accum, &idx0, 1.0)];
    let fresh = fresh.filter(|_| st.keep_renderers).map(|(r, m, _)| (r, m));
    // Per radius tried: its model and plan, and its renderer where one is kept.
    let mut kept: Vec<Option<(Option<Renderer>, TimingModel, Plan)>> = vec![None];
    let mut skipped = Vec::new();
    for (i, &f) in st.radii.iter().enumerate() {
        if stopped() {
            break;
        }
        progress(f, i + 2, total);
        // A radius whose pilot fails is left out and said; one a signal cut short is
        // dropped (its blocks would not match the others').
        let (r, m, pl) = match pilot_at(f) {
            Ok(x) => x,
            Err(e) => {
                skipped.push(format!("x{f}: {e:#}"));
                continue;
            }
        };
        if stopped() {
            break;
        }
        rungs.push(Rung::of(&r.accum, &idx0, f));
        points.push(RadiusPoint::of(
            &r,
            &pl,
            &m,
            f,
            st.common,
            None,
            Some((&idx0, &wts0)),
        ));
        kept.push(Some((st.keep_renderers.then_some(r), m, pl)));
    }
    let lad = ladder(&rungs, &wts0);
    // (in the order `kept` holds them: `prepare` sorts the points)
    let factors: Vec<f64> = points.iter().map(|p| p.factor).collect();
    prepare(&mut points, lad.as_ref());
    let budget = match aim {
        Aim::Budget(b) => b,
        Aim::TargetError(x) => budget_for_target(&points, x)?,
    };
    let mut d = decide(points, budget, lad);
    d.skipped = skipped;
    let (chosen, kept_pilot) = if d.recommended {
        let k = factors
            .iter()
            .position(|&f| f == d.factor)
            .expect("the chosen radius was tried");
        (kept[k].take(), None)
    } else {
        (None, fresh)
    };
    Ok(Chosen {
        decision: d,
        chosen,
        kept: kept_pilot,
    })
}
