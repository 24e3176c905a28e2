//! `bdpm suggest`: a pilot render, the timing model, the best counts (`plan`), and (with
//! `--validate`) the proof: equal-time renders at the current and the suggested counts.

use super::{interrupted, settings_for, RenderArgs};
use crate::analysis::pilot::pilot;
use crate::analysis::plan::{PlanOptions, Suggestion};
use crate::analysis::report::{Report, ReportOptions};
use crate::analysis::timing::TimingModel;
use crate::render::{Renderer, Settings};
use anyhow::{bail, Result};
use clap::Args;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

pub mod text;

#[derive(Args, Clone, Debug)]
pub struct SuggestArgs {
    #[command(flatten)]
    pub render: RenderArgs,
    /// Pilot iterations (cycled over NF and NB each at 1/2, 1 and 2x, to fit the timing model).
    /// 48: on the paper's scene a heavy-tailed camera term read from 24 iterations is so low
    /// that the decision near the optimum flips from seed to seed (benches/advice.sh).
    #[arg(long, default_value_t = 48, allow_negative_numbers = true, value_parser = super::whole::<u64, 9, { u64::MAX }>)]
    pub pilot_iters: u64,
    /// Target relative rms of the region for the time-to-target estimate.
    #[arg(long, default_value_t = 0.01, allow_negative_numbers = true)]
    pub target_rms: f64,
    /// Also suggest a per-pixel NB map (Neyman allocation).
    #[arg(long)]
    pub per_pixel: bool,
    /// Write the per-pixel NB map (EXR channels `nb`, `starvation`).
    #[arg(long)]
    pub nb_map_out: Option<PathBuf>,
    /// Weights 1 (absolute noise) instead of the relative 1/(L^2 + (0.1 mean L)^2).
    #[arg(long)]
    pub absolute: bool,
    /// Rounds at most: while the suggestion is recommended and lies on the edge of the box the
    /// timing model is trusted in, pilot again at the suggested counts and suggest from there.
    #[arg(long, default_value_t = 4, allow_negative_numbers = true, value_parser = super::whole::<u32, 1, { u32::MAX as u64 }>)]
    pub rounds: u32,
    /// Render this many seconds at the current and at the suggested counts and measure.
    #[arg(long, allow_negative_numbers = true)]
    pub validate: Option<f64>,
    /// Then render this many seconds at the final counts, keeping the last pilot's iterations:
    /// the image combines both with the weights the law gives (`--out` writes it).
    #[arg(long, allow_negative_numbers = true)]
    pub then_render: Option<f64>,
    /// The seconds the render will run: the radius is then chosen too (a pilot at each of
    /// --radii, the counts best for each), for the least variance + bias^2 after that time.
    #[arg(long, allow_negative_numbers = true, conflicts_with = "target_error")]
    pub budget: Option<f64>,
    /// A target total error (relative MSE, variance + bias^2): the radius and the counts that
    /// reach it soonest (as --budget, at the time the counts alone would need).
    #[arg(long, allow_negative_numbers = true)]
    pub target_error: Option<f64>,
    /// The radii tried with --budget or --target-error, as factors of the scene's
    /// [default: 0.5,0.71,1.41,2].
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub radii: Vec<f64>,
}

#[derive(Serialize, Clone, Debug)]
pub struct Validation {
    pub seconds: f64,
    pub current: Measured,
    pub suggested: Measured,
    pub per_pixel: Option<Measured>,
    pub measured_speedup: f64,
    pub measured_speedup_per_pixel: Option<f64>,
}

#[derive(Serialize, Clone, Debug)]
pub struct Measured {
    pub nf: u64,
    pub nb: f64,
    pub iterations: u64,
    /// Mean over the region of Var(pixel mean) times the pixel's weight.
    pub final_variance: f64,
    pub final_variance_se: f64,
}

/// One round: the counts its pilot ran at and what it suggested from them.
#[derive(Serialize, Clone, Debug)]
pub struct Round {
    pub nf: u64,
    pub nb: u32,
    pub suggested_nf: u64,
    pub suggested_nb: u32,
    pub predicted_speedup: f64,
    pub guaranteed_speedup: f64,
    pub recommended: bool,
    pub at_trust_edge: bool,
    pub decided_by: String,
}

#[derive(Serialize)]
pub struct SuggestSummary {
    pub scene: String,
    /// Cut short by a signal: the pilot or the validation is shorter than asked.
    pub interrupted: bool,
    pub nf: u64,
    pub nb: u32,
    pub roi: [u32; 4],
    pub pilot_iterations: u64,
    /// Every round (`--rounds`); `suggestion` is the last one's, made at its counts.
    pub rounds: Vec<Round>,
    /// The counts to render at: the last round's suggestion where it is recommended, else
    /// the counts the last round ran at.
    pub final_nf: u64,
    pub final_nb: u32,
    /// The merge radius to render at (scene units): the scene's unless the radius decision
    /// recommends another.
    pub final_radius: f64,
    /// `--budget` / `--target-error`: every radius's pilot and the choice among them.
    pub radius_decision: Option<crate::analysis::radius::RadiusDecision>,
    pub timing_model: TimingModel,
    pub timing_fit: &'static str,
    pub suggestion: Suggestion,
    pub validation: Option<Validation>,
    /// The pilot's error against `--reference` over the region: what the counts can change
    /// (the variance) and what they cannot (bias^2).
    pub reference: Option<crate::analysis::reference::ReferenceError>,
    /// `--then-render`: the render after the pilot, and how the pilot's iterations were
    /// weighted in its image.
    pub then_render: Option<ThenRender>,
}

/// The render after the pilot, the pilot's iterations kept (`analysis::mixture`).
#[derive(Serialize, Clone, Debug)]
pub struct ThenRender {
    pub seconds: f64,
    pub nf: u64,
    pub nb: u32,
    pub mixture: crate::analysis::mixture::Mixture,
}

fn measure(
    scene: Arc<crate::scene::Scene>,
    s: Settings,
    seconds: f64,
    roi: [u32; 4],
    weights: &[(usize, f64)],
) -> Result<Option<Measured>> {
    let mut r = Renderer::new(scene, s)?;
    let start = Instant::now();
    // Two iterations at least (a measured variance needs them), unless a signal comes: an
    // iteration it stops before its camera pass is not counted, so waiting for two would
    // never end.
    while interrupted().is_none() && (r.iteration < 2 || start.elapsed().as_secs_f64() < seconds) {
        r.iterate();
    }
    if r.iteration < 2 {
        // Interrupted first: no measurement (the summary then holds no validation).
        return Ok(None);
    }
    let _ = roi;
    let mut sum = 0.0;
    let mut var = 0.0;
    for &(p, w) in weights {
        let t = r.accum[p].totals();
        let n = t.n[crate::noise::count::MEAS];
        let v = t.var_measured().unwrap_or(0.0) / n;
        sum += w * v;
        // The variance of a sample variance of n near-normal values: 2 v^2 / (n - 1).
        var += (w * v).powi(2) * 2.0 / (n - 1.0);
    }
    let k = weights.len().max(1) as f64;
    let nb = r.settings.mean_nb();
    Ok(Some(Measured {
        nf: r.settings.nf,
        nb,
        iterations: r.iteration,
        final_variance: sum / k,
        final_variance_se: var.sqrt() / k,
    }))
}

pub fn run(a: &SuggestArgs) -> Result<SuggestSummary> {
    // Long: the command's steps in order (checks, scene, the rounds of pilot and plan, the map,
    // validation, outputs committed together).
    let r = &a.render;
    for (flag, unused) in [
        ("--out", r.out.is_some() && a.then_render.is_none()),
        ("--figures", r.figures.is_some()),
        ("--iters", r.iters.is_some()),
        ("--seconds", r.seconds.is_some()),
        ("--nb-map", r.nb_map.is_some()),
        ("--no-stats", r.no_stats),
        ("--first-iteration", r.first_iteration.is_some()),
    ] {
        if unused {
            let why = match flag {
                "--iters" | "--seconds" => "the pilot's length is --pilot-iters",
                "--no-stats" => "it plans from the noise components",
                "--nb-map" => "it suggests counts, and --nb-map-out writes a map",
                "--first-iteration" => "it renders no shards",
                "--out" => "it writes the image only with --then-render",
                _ => "it draws no figures",
            };
            bail!("suggest does not use {flag} ({why}; render takes {flag})");
        }
    }
    let mut outputs: Vec<(&str, &Path)> = Vec::new();
    if let Some(p) = &r.out {
        outputs.push(("--out", p));
    }
    if let Some(p) = &r.summary {
        outputs.push(("--summary", p));
    }
    if let Some(p) = &a.nb_map_out {
        outputs.push(("--nb-map-out", p));
    }
    super::check_args(r, &outputs)?;
    for (_, p) in &outputs {
        crate::output::atomic::check_writable(p)?;
    }
    for (flag, v) in [("--validate", a.validate), ("--then-render", a.then_render)] {
        if let Some(v) = v {
            if !(v.is_finite() && v > 0.0) {
                bail!("{flag} must be a positive number of seconds (got {v})");
            }
        }
    }
    for (flag, v) in [("--budget", a.budget), ("--target-error", a.target_error)] {
        if let Some(v) = v {
            if !(v.is_finite() && v > 0.0) {
                bail!("{flag} must be a positive finite number (got {v})");
            }
        }
    }
    if r.integrator != crate::render::Integrator::Bdpm {
        bail!(
            "suggest plans the counts of BDPM from its noise components; the path tracer has none \
             (drop --integrator path)"
        );
    }
    if !a.radii.is_empty() && a.budget.is_none() && a.target_error.is_none() {
        bail!("--radii is used only with --budget or --target-error (the radius is chosen for a budget)");
    }
    if a.radii.len() > 8 {
        bail!("--radii takes 1 to 8 factors (got {})", a.radii.len());
    }
    for (k, &f) in a.radii.iter().enumerate() {
        if !(f.is_finite() && (1.0 / 16.0..=16.0).contains(&f)) || f == 1.0 {
            bail!("--radii: each factor of the scene's radius must lie in [1/16, 16] and not be 1 (got {f})");
        }
        if a.radii[..k].contains(&f) {
            bail!("--radii: {f} is given twice");
        }
    }
    if a.rounds < 1 {
        bail!("--rounds must be at least 1 (got 0)");
    }
    if a.pilot_iters < 9 {
        bail!("--pilot-iters must be at least 9 (the pilot cycles a 3x3 design of counts)");
    }
    if !(a.target_rms.is_finite() && a.target_rms > 0.0) {
        bail!(
            "--target-rms must be a positive finite relative rms (got {})",
            a.target_rms
        );
    }
    // Relative targets above 1 ask for noise larger than the image itself.
    if !a.absolute {
        for (flag, v) in [
            ("--target-rms", Some(a.target_rms)),
            ("--target-error", a.target_error),
        ] {
            if let Some(v) = v.filter(|&v| v > 1.0) {
                bail!(
                    "{flag} {}: a relative target must be at most 1 (the image's own size); \
                     give --absolute for a target in the image's units",
                    super::num(v)
                );
            }
        }
    }
    if a.then_render.is_some() && r.out.is_none() && !r.quiet {
        eprintln!("note: --then-render without --out: the image is rendered and not written (give --out FILE.exr)");
    }
    let scene = Arc::new(super::open_scene_shown(
        &a.render.scene,
        a.render.width,
        a.render.height,
        a.render.quiet,
        a.render.threads,
    )?);
    super::check_not_inputs(&outputs, &super::inputs_of(&scene, &a.render))?;
    super::note_assumptions(&scene, a.render.quiet);
    let first = settings_for(&scene, &a.render)?;
    let (w, h) = (scene.camera.width, scene.camera.height);
    let reference = match &a.render.reference {
        Some(p) => Some(crate::analysis::reference::load_reference(p, w, h)?),
        None => None,
    };
    let roi = super::region_of(a.render.roi, w, h)?;
    if let (Some(rf), Some(p)) = (&reference, &a.render.reference) {
        rf.check_region(roi, p)?;
    }
    let pool = crate::render::thread_pool(a.render.threads, |_| {})?;
    pool.install(|| {
        let want_map = a.per_pixel || a.nb_map_out.is_some();
        let opts = PlanOptions {
            roi,
            absolute: a.absolute,
            target_rms: a.target_rms,
            per_pixel: want_map,
        };
        // Round after round while the step is recommended and stops at the box's edge: the
        // optimum lies beyond it. Each round's pilot is fresh (its counts differ).
        let mut base = first.clone();
        let mut rounds: Vec<Round> = Vec::new();
        let (model, plan, reference, mut last_pilot) = loop {
            let (r, model) = pilot(&scene, &base, a.pilot_iters)?;
            let report = Report::of(
                &r,
                &ReportOptions {
                    roi,
                    stats: true,
                    plan: Some((&model, opts)),
                    reference: reference.as_ref().map(|rf| (rf, rf.nested_in(&r))),
                },
            );
            report.reference_or_fail()?;
            let Some(plan) = report.plan else {
                bail!("{}", report.plan_error.unwrap_or_default());
            };
            let g = &plan.suggestion;
            rounds.push(Round {
                nf: base.nf,
                nb: base.nb,
                suggested_nf: g.nf,
                suggested_nb: g.nb,
                predicted_speedup: g.predicted_speedup,
                guaranteed_speedup: g.guaranteed_speedup,
                recommended: g.recommended,
                at_trust_edge: g.at_trust_edge,
                decided_by: g.decided_by.clone(),
            });
            let more = g.recommended
                && g.at_trust_edge
                && (rounds.len() as u32) < a.rounds.max(1)
                && interrupted().is_none();
            if !more {
                break (model, plan, report.reference, r);
            }
            base.nf = g.nf;
            base.nb = g.nb;
        };
        let last = rounds.last().expect("one round at least");
        let (mut final_nf, mut final_nb) = if last.recommended {
            (last.suggested_nf, last.suggested_nb)
        } else {
            (last.nf, last.nb)
        };
        let (mut model, mut plan) = (model, plan);
        let radius_decision = match (a.budget, a.target_error) {
            (None, None) => None,
            _ if interrupted().is_some() => None,
            (budget, target) => {
                use crate::analysis::radius::stage::{self, Aim, Stage};
                let aim = match (budget, target) {
                    (Some(b), _) => Aim::Budget(b),
                    (None, Some(x)) => Aim::TargetError(x),
                    (None, None) => unreachable!(),
                };
                let st = Stage {
                    scene: &scene,
                    first: &first,
                    common: (final_nf, final_nb),
                    pilot_iters: a.pilot_iters,
                    radii: if a.radii.is_empty() {
                        &crate::analysis::radius::stage::DEFAULT_RADII
                    } else {
                        &a.radii
                    },
                    opts,
                    reuse: Some((&last_pilot, &model, &plan)),
                    model: &model,
                    keep_renderers: a.then_render.is_some(),
                };
                let c = stage::run(&st, aim, &mut |_, _, _| {}, &|| false)?;
                let d = c.decision;
                if d.recommended {
                    let p = &d.points[d.chosen];
                    (final_nf, final_nb) = (p.nf, p.nb);
                    if let Some((r, m, pl)) = c.chosen {
                        (model, plan) = (m, pl);
                        if let Some(r) = r {
                            last_pilot = r;
                        }
                    }
                } else if let Some((r, m)) = c.kept {
                    // The radius kept: the render continues its longer pilot.
                    (last_pilot, model) = (r, m);
                }
                Some(d)
            }
        };
        let final_radius = radius_decision
            .as_ref()
            .map_or(first.radius as f64, |d| d.radius);
        let (suggestion, idx, weights) = (plan.suggestion, plan.idx, plan.weights);
        let map = plan.map;
        let mut pending = Vec::new();
        if let (Some(path), Some(pp)) = (&a.nb_map_out, &map) {
            let chans = vec![
                ("nb".to_string(), pp.nb.iter().map(|&x| x as f32).collect()),
                ("starvation".to_string(), pp.starvation.clone()),
            ];
            // Tagged with its scene, so that a render of another scene refuses it.
            pending.push(crate::output::exr::prepare_channels(
                path,
                w,
                h,
                chans,
                &crate::output::exr::scene_attributes(&scene),
            )?);
        }
        // Validation compares the counts the run started at with the counts it ends at.
        let best = (final_nf, final_nb);
        // A signal during the validation leaves it out (each part needs two iterations).
        let validation = match a.validate {
            None => None,
            Some(secs) => (|| -> Result<Option<Validation>> {
                let weights: Vec<(usize, f64)> =
                    idx.iter().copied().zip(weights.iter().copied()).collect();
                let mut s = first.clone();
                s.seed = first.seed.wrapping_add(1000);
                // (variance only: the radius's bias is not in it)
                let radius_final = final_radius as f32;
                let Some(cur) = measure(scene.clone(), s.clone(), secs, roi, &weights)? else {
                    return Ok(None);
                };
                s.nf = best.0;
                s.nb = best.1;
                s.radius = radius_final;
                let Some(sug) = measure(scene.clone(), s.clone(), secs, roi, &weights)? else {
                    return Ok(None);
                };
                let ppm = match &map {
                    Some(pp) => {
                        s.nf = pp.nf;
                        s.nb_map = Some(Arc::new(pp.nb.clone()));
                        measure(scene.clone(), s, secs, roi, &weights)?
                    }
                    None => None,
                };
                Ok(Some(Validation {
                    seconds: secs,
                    measured_speedup: cur.final_variance / sug.final_variance,
                    measured_speedup_per_pixel: ppm
                        .as_ref()
                        .map(|m| cur.final_variance / m.final_variance),
                    current: cur,
                    suggested: sug,
                    per_pixel: ppm,
                }))
            })()?,
        };
        // The render after the pilot: the last pilot's renderer goes on at the final counts,
        // its moments kept, and its image combines both parts by the law's weights.
        let then_render = match a.then_render {
            None => None,
            Some(secs) => {
                let r = &mut last_pilot;
                let segment = crate::analysis::mixture::Segment::of(r);
                let mut s = r.settings.clone();
                (s.nf, s.nb) = best;
                r.update(s)?;
                let start = Instant::now();
                let t0 = r.iteration;
                // (a signal ends it at once: the pilot alone then makes the image)
                while interrupted().is_none()
                    && (r.iteration < t0 + 2 || start.elapsed().as_secs_f64() < secs)
                {
                    r.iterate();
                }
                let seconds = start.elapsed().as_secs_f64();
                let stats = r.region(roi);
                let sums = crate::analysis::plan::plan(r, &model, &opts, &stats)
                    .map(|p| crate::analysis::optimise::sums(&p.comps))?;
                let m = crate::analysis::mixture::combine(r, &segment, &sums);
                if let Some(p) = &a.render.out {
                    pending.push(crate::output::exr::prepare_mixture(
                        r,
                        p,
                        seconds,
                        (&m.image, (m.pilot_iterations, m.pilot_weight)),
                        a.render.compression,
                    )?);
                }
                Some(ThenRender {
                    seconds,
                    nf: best.0,
                    nb: best.1,
                    mixture: m,
                })
            }
        };
        let summary = SuggestSummary {
            scene: scene.name.clone(),
            interrupted: interrupted().is_some(),
            nf: first.nf,
            nb: first.nb,
            roi,
            pilot_iterations: a.pilot_iters,
            rounds,
            final_nf,
            final_nb,
            final_radius,
            radius_decision,
            timing_model: model,
            timing_fit: if model.from_design {
                "design"
            } else {
                "phases"
            },
            suggestion,
            validation,
            reference,
            then_render,
        };
        if let Some(p) = &a.render.summary {
            pending.push(super::prepare_text(
                p,
                &serde_json::to_string_pretty(&summary)?,
            )?);
        }
        super::commit_all(pending)?;
        Ok(summary)
    })
}

impl SuggestSummary {
    /// The predicted speed-up from the first counts to the final ones: the product of the
    /// recommended rounds' (each predicted by its own pilot).
    pub fn predicted_overall(&self) -> f64 {
        self.rounds
            .iter()
            .filter(|r| r.recommended)
            .map(|r| r.predicted_speedup)
            .product()
    }
}
