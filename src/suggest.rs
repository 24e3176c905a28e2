//! `bdpm suggest`: a pilot render, the timing model, the best counts, and (with
//! `--validate`) the proof: equal-time renders at the current and the suggested counts.

use crate::cli::{interrupted, open_scene, settings_for, RenderArgs};
use crate::noise::region::rel_weight;
use crate::noise::Sums;
use crate::optimise::{self, Bounds, Component};
use crate::render::{Renderer, Settings, MEMORY_LIMIT};
use crate::timing::{self, TimingModel};
use anyhow::{bail, Context, Result};
use clap::Args;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

#[derive(Args, Clone, Debug)]
pub struct SuggestArgs {
    #[command(flatten)]
    pub render: RenderArgs,
    /// Pilot iterations (cycled over NF at 1/2, 1, 2x and NB at 1/2, 1x, to fit the timing model).
    #[arg(long, default_value_t = 24)]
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
    /// Weights 1 (absolute noise) instead of 1/L^2 (relative).
    #[arg(long)]
    pub absolute: bool,
    /// Render this many seconds at the current and at the suggested counts and measure.
    #[arg(long, allow_negative_numbers = true)]
    pub validate: Option<f64>,
}

#[derive(Serialize, Clone, Debug)]
pub struct Suggestion {
    pub nf: u64,
    pub nb: u32,
    /// The optimum lies on the edge of the trusted range: apply it and suggest again.
    pub at_trust_edge: bool,
    pub predicted_speedup: f64,
    /// predicted_speedup +- 2 jackknife standard errors over the iteration blocks (None:
    /// fewer than two blocks).
    pub predicted_speedup_range: Option<[f64; 2]>,
    /// Every term of the region passed its tail diagnosis.
    pub reliable: bool,
    /// Reliable, and the whole range lies above MIN_GAIN: only then is a change worth making.
    pub change_recommended: bool,
    pub nf_range: [u64; 2],
    pub nb_range: [u32; 2],
    pub seconds_to_target_current: f64,
    pub seconds_to_target_suggested: f64,
    /// Region mean of w sigma^2 for one iteration, predicted at the current and suggested counts.
    pub variance_current: f64,
    pub variance_suggested: f64,
    /// Predicted seconds per iteration at the current and suggested counts.
    pub seconds_per_iteration_current: f64,
    pub seconds_per_iteration_suggested: f64,
    pub per_pixel: Option<PerPixel>,
    /// The region's weighted sums and the search box the suggestion was made from.
    #[serde(skip)]
    pub sums: optimise::Sums,
    #[serde(skip)]
    pub bounds: Bounds,
}

impl Suggestion {
    /// What the suggestion recommends: a change only when it is reliable and its whole
    /// speed-up range lies above 1 (so it does not flip between the edges of its box).
    pub fn recommendation(&self) -> String {
        if self.change_recommended {
            format!("recommended: NF {}, NB {}", self.nf, self.nb)
        } else if !self.reliable {
            "keep the current counts: a term is heavy-tailed, the estimate is not trustworthy yet"
                .into()
        } else {
            format!("keep the current counts: the speed-up range does not clear {MIN_GAIN}x")
        }
    }
}

#[derive(Serialize, Clone, Debug)]
pub struct PerPixel {
    pub nf: u64,
    pub nb_mean: f64,
    pub predicted_speedup: f64,
    /// Half-width of the box the per-pixel components were smoothed over, chosen by
    /// cross-validation between odd and even blocks (null: the region's mean).
    pub smoothing: Option<u32>,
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
    /// Mean over the region of Var(pixel mean) / L^2 (or without 1/L^2 if absolute).
    pub final_variance: f64,
    pub final_variance_se: f64,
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
    pub timing_model: TimingModel,
    pub timing_fit: &'static str,
    pub suggestion: Suggestion,
    pub validation: Option<Validation>,
}

/// The region's pixels with estimable components, their weights 1/L^2 (1 if `absolute`) and
/// their components regularised for the per-pixel allocation (premultiplied by the weight:
/// `Component::w` is 1).
pub struct PixelComponents {
    pub idx: Vec<usize>,
    pub weights: Vec<f64>,
    pub comps: Vec<Component>,
    /// Half-width of the box the components were smoothed over (None: the region's mean).
    pub smoothing: Option<u32>,
}

/// Candidate half-widths of the smoothing box; None is the whole region (uniform).
const SMOOTHING: [Option<u32>; 7] = [Some(0), Some(1), Some(2), Some(4), Some(8), Some(16), None];

/// Box-smooth `v` (NaN: no value) over a w x h grid with half-width `r` (None: global mean).
fn smooth(v: &[f64], w: usize, h: usize, r: Option<u32>) -> Vec<f64> {
    let Some(r) = r else {
        let (s, n) = v
            .iter()
            .filter(|x| !x.is_nan())
            .fold((0.0, 0.0), |a, &x| (a.0 + x, a.1 + 1.0));
        let m = if n > 0.0 { s / n } else { f64::NAN };
        return v
            .iter()
            .map(|x| if x.is_nan() { f64::NAN } else { m })
            .collect();
    };
    // Summed-area tables of values and of counts.
    let mut sv = vec![0.0; (w + 1) * (h + 1)];
    let mut sn = vec![0.0; (w + 1) * (h + 1)];
    for y in 0..h {
        for x in 0..w {
            let q = v[y * w + x];
            let (a, c) = if q.is_nan() { (0.0, 0.0) } else { (q, 1.0) };
            let i = (y + 1) * (w + 1) + x + 1;
            sv[i] = a + sv[i - 1] + sv[i - (w + 1)] - sv[i - w - 2];
            sn[i] = c + sn[i - 1] + sn[i - (w + 1)] - sn[i - w - 2];
        }
    }
    let r = r as usize;
    let mut out = vec![f64::NAN; v.len()];
    for y in 0..h {
        for x in 0..w {
            if v[y * w + x].is_nan() {
                continue;
            }
            let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(w));
            let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(h));
            let rect = |t: &[f64]| {
                t[y1 * (w + 1) + x1] - t[y0 * (w + 1) + x1] - t[y1 * (w + 1) + x0]
                    + t[y0 * (w + 1) + x0]
            };
            out[y * w + x] = rect(&sv) / rect(&sn);
        }
    }
    out
}

/// The smoothing whose estimate from one half of the blocks best predicts the other half
/// (squared error of the Neyman score w (alpha/NF + beta), both ways round): the data
/// choose how much spatial structure they support. None (uniform) without two halves.
pub fn choose_smoothing(odd: &[f64], even: &[f64], w: usize, h: usize) -> Option<u32> {
    let mut best = (f64::INFINITY, None);
    for r in SMOOTHING {
        let (so, se) = (smooth(odd, w, h, r), smooth(even, w, h, r));
        let mut e = 0.0;
        let mut any = false;
        for p in 0..odd.len() {
            if !odd[p].is_nan() && !even[p].is_nan() {
                e += (so[p] - even[p]).powi(2) + (se[p] - odd[p]).powi(2);
                any = true;
            }
        }
        if any && e < best.0 {
            best = (e, r);
        }
    }
    best.1
}

/// Components of the region's pixels, regularised (see `PixelComponents`), scaled so that
/// their sums are the jackknife-corrected region sums `target` [alpha, beta, phi].
pub fn components(
    r: &Renderer,
    roi: [u32; 4],
    absolute: bool,
    target: [f64; 3],
    lbar: f64,
) -> PixelComponents {
    let est = r.settings.estimator;
    let nf = r.settings.nf as f64;
    let (w, h) = ((roi[2] - roi[0]) as usize, (roi[3] - roi[1]) as usize);
    let nan3 = [f64::NAN; 3];
    // w abp from a set of sums, NaN where not estimable.
    let wabp = |s: &Sums| -> [f64; 3] {
        let l = s.l();
        match s.moments(est).abp() {
            Some(abp) if l > 0.0 => {
                let wt = if absolute { 1.0 } else { rel_weight(l, lbar) };
                abp.map(|x| wt * x)
            }
            _ => nan3,
        }
    };
    let score = |c: [f64; 3]| c[0] / nf + c[1];
    let mut full = Vec::with_capacity(w * h);
    let (mut odd, mut even) = (Vec::with_capacity(w * h), Vec::with_capacity(w * h));
    let mut halves = [false; 2];
    for p in r.roi_pixels(roi) {
        let a = &r.accum[p];
        let mut hs = [Sums::default(); 2];
        for (g, b) in a.blocks.iter().enumerate() {
            hs[g % 2].add(&b.sums());
        }
        for k in 0..2 {
            halves[k] |= hs[k].n[crate::noise::count::ALL] > 0.0;
        }
        full.push(wabp(&a.totals()));
        odd.push(score(wabp(&hs[1])));
        even.push(score(wabp(&hs[0])));
    }
    let smoothing = if halves[0] && halves[1] {
        choose_smoothing(&odd, &even, w, h)
    } else {
        None
    };
    let fields: Vec<Vec<f64>> = (0..3)
        .map(|k| {
            let v: Vec<f64> = full.iter().map(|c| c[k]).collect();
            smooth(&v, w, h, smoothing)
        })
        .collect();
    let mut out = PixelComponents {
        idx: Vec::new(),
        weights: Vec::new(),
        comps: Vec::new(),
        smoothing,
    };
    for (q, p) in r.roi_pixels(roi).enumerate() {
        if full[q][0].is_nan() {
            continue;
        }
        let l = r.accum[p].totals().l();
        out.idx.push(p);
        out.weights
            .push(if absolute { 1.0 } else { rel_weight(l, lbar) });
        out.comps.push(Component::new(
            1.0,
            [fields[0][q], fields[1][q], fields[2][q]],
        ));
    }
    // Scale to the corrected sums (smoothing and clamping move them a little).
    let s = optimise::sums(&out.comps);
    let f = [s.a, s.b, s.f];
    for c in &mut out.comps {
        for (k, x) in [&mut c.alpha, &mut c.beta, &mut c.phi]
            .into_iter()
            .enumerate()
        {
            if f[k] > 0.0 {
                *x *= target[k] / f[k];
            }
        }
    }
    out
}

/// The smallest speed-up worth a change: the timing model predicts measured speed-ups to
/// about 10%, so a gain below it is within the model's own error (and on a flat landscape
/// the optimum would wander between the edges of its box).
pub const MIN_GAIN: f64 = 1.1;

/// How far from the current counts a suggestion may move: the span the pilot measured (NF
/// from 1/2 to 2 times), so the timing model interpolates rather than extrapolates (it was
/// seen to miss by 40% at 4x NF, where the photon map outgrew the caches). A suggestion at
/// this edge says: apply it and run `suggest` again from there.
pub const TRUST: f64 = 2.0;

/// The search box: within TRUST of the current counts, NF, NB >= 2, photons under the memory cap.
pub fn bounds_for(r: &Renderer) -> Bounds {
    let s = &r.settings;
    let per_path = crate::render::path_bytes(s.diffuse_depth, s.max_length);
    let nf_cap = (MEMORY_LIMIT / 2 / per_path.max(1)).min(u32::MAX as u64);
    let nb = match &s.nb_map {
        Some(m) => m.iter().map(|&x| x as f64).sum::<f64>() / m.len().max(1) as f64,
        None => s.nb as f64,
    };
    let nf = s.nf as f64;
    Bounds {
        nf_min: ((nf / TRUST).floor() as u64).max(2),
        nf_max: ((nf * TRUST).ceil() as u64).clamp(2, nf_cap),
        nb_min: ((nb / TRUST).floor() as u32).max(2),
        nb_max: ((nb * TRUST).ceil() as u32).clamp(2, 1 << 24),
    }
}

fn measure(
    scene: Arc<crate::scene::Scene>,
    s: Settings,
    seconds: f64,
    roi: [u32; 4],
    weights: &[(usize, f64)],
) -> Result<Measured> {
    let mut r = Renderer::new(scene, s)?;
    let start = Instant::now();
    while r.iteration < 2 || (start.elapsed().as_secs_f64() < seconds && interrupted().is_none()) {
        r.iterate();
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
    let nb = match &r.settings.nb_map {
        Some(m) => m.iter().map(|&x| x as f64).sum::<f64>() / m.len() as f64,
        None => r.settings.nb as f64,
    };
    Ok(Measured {
        nf: r.settings.nf,
        nb,
        iterations: r.iteration,
        final_variance: sum / k,
        final_variance_se: var.sqrt() / k,
    })
}

/// Read a per-pixel NB map written by `suggest --nb-map-out` (EXR channel `nb`).
pub fn read_nb_map(path: &Path, width: u32, height: u32) -> Result<Vec<u32>> {
    // The size from the header first: a map of the wrong size is refused before it is decoded.
    let (w, h) = crate::exr_io::exr_size(path)?;
    if (w as u32, h as u32) != (width, height) {
        bail!(
            "{}: the NB map is {w}x{h} but the image is {width}x{height}",
            path.display()
        );
    }
    let (w, h, chans, _) = crate::exr_io::read_exr(path)?;
    if (w as u32, h as u32) != (width, height) {
        bail!(
            "{}: the NB map is {w}x{h} but the image is {width}x{height}",
            path.display()
        );
    }
    let nb = chans
        .iter()
        .find(|c| c.0 == "nb")
        .with_context(|| format!("{}: no channel `nb`", path.display()))?;
    nb.1.iter()
        .map(|&x| {
            if x.is_finite() && x >= 1.0 && x <= (1 << 24) as f32 {
                Ok(x.round() as u32)
            } else {
                bail!(
                    "{}: NB map value {x} is not a count in [1, 2^24]",
                    path.display()
                )
            }
        })
        .collect()
}

/// A per-pixel plan: NF, the NB map over the whole image, the starvation map (NaN where the
/// pixel was not in the region's estimable set).
pub type PixelPlan = (u64, Vec<u32>, Vec<f32>);

/// What the optimiser says about a renderer's accumulated components.
pub struct Plan {
    pub suggestion: Suggestion,
    pub comps: Vec<Component>,
    pub idx: Vec<usize>,
    /// The weight of each pixel of `idx` (1/L^2 from the pilot, or 1).
    pub weights: Vec<f64>,
    /// Per-pixel (NF, NB map over the whole image, starvation map).
    pub map: Option<PixelPlan>,
}

/// What a plan is asked for.
#[derive(Clone, Copy, Debug)]
pub struct PlanOptions {
    /// The region [x0, y0, x1, y1).
    pub roi: [u32; 4],
    /// Weights 1 instead of the relative weights.
    pub absolute: bool,
    /// Relative rms for the time-to-target estimate.
    pub target_rms: f64,
    /// Also the per-pixel NB map.
    pub per_pixel: bool,
}

/// The suggestion for a renderer's accumulated components; `stats` are the region's
/// statistics at the current counts (their tail diagnosis decides `reliable`).
pub fn plan(
    r: &Renderer,
    model: &TimingModel,
    o: &PlanOptions,
    stats: &crate::noise::RegionStats,
) -> Result<Plan> {
    let PlanOptions {
        roi,
        absolute,
        target_rms,
        per_pixel: want_map,
    } = *o;
    let base = &r.settings;
    let ws = crate::noise::region::weighted_sums(
        r.roi_pixels(roi).map(|p| &r.accum[p]),
        base.estimator,
        absolute,
    );
    if ws.pixels == 0 {
        bail!(
            "no pixel of the region has estimable components (is NB >= 2 and is the region lit?)"
        );
    }
    let to_sums = |x: [f64; 3]| optimise::Sums {
        a: x[0],
        b: x[1],
        f: x[2],
        pixels: ws.pixels,
    };
    let sums = to_sums(ws.corrected);
    let pc = components(r, roi, absolute, ws.corrected, ws.lbar);
    let pixels = (r.width * r.height) as usize;
    let bounds = bounds_for(r);
    let best = optimise::optimise_uniform(model, &sums, pixels, &bounds);
    let (nf, nb) = (base.nf as f64, base.nb as f64);
    // J at the current counts, for region sums `s` (a per-pixel map: the regularised
    // components, scaled to `s`).
    let j_cur = |s: &optimise::Sums| match &base.nb_map {
        Some(m) => {
            let ratio = |x: f64, y: f64| if y > 0.0 { x / y } else { 0.0 };
            let k = [ratio(s.a, sums.a), ratio(s.b, sums.b), ratio(s.f, sums.f)];
            let paths = m.iter().map(|&x| x as f64).sum::<f64>().max(1.0);
            let v: f64 = pc
                .comps
                .iter()
                .zip(&pc.idx)
                .map(|(c, &p)| {
                    let n = m[p] as f64;
                    k[0] * c.alpha / (nf * n) + k[1] * c.beta / n + k[2] * c.phi / nf
                })
                .sum();
            model.seconds(nf, paths) * v
        }
        None => optimise::j_uniform(model, s, pixels, nf, nb),
    };
    let speedup = |s: &optimise::Sums| {
        j_cur(s) / optimise::j_uniform(model, s, pixels, best.nf as f64, best.nb as f64)
    };
    let predicted = speedup(&sums);
    let reps: Vec<(f64, f64)> = ws
        .minus
        .iter()
        .map(|&(m, x)| (m, speedup(&to_sums(x))))
        .collect();
    let range = crate::noise::jackknife::jackknife(speedup(&to_sums(ws.full)), &reps)
        .map(|j| [predicted - 2.0 * j.se, predicted + 2.0 * j.se]);
    let reliable = stats.terms_reliable();
    let tt = |nf: f64, nb: f64| optimise::time_to_target(model, &sums, pixels, nf, nb, target_rms);
    let var_at =
        |nf: f64, nb: f64| (sums.a / (nf * nb) + sums.b / nb + sums.f / nf) / sums.pixels as f64;
    let mut suggestion = Suggestion {
        nf: best.nf,
        nb: best.nb,
        at_trust_edge: (best.nf == bounds.nf_min && bounds.nf_min > 2)
            || best.nf == bounds.nf_max
            || (best.nb == bounds.nb_min && bounds.nb_min > 2)
            || best.nb == bounds.nb_max,
        predicted_speedup: predicted,
        predicted_speedup_range: range,
        reliable,
        change_recommended: reliable && range.is_some_and(|r| r[0] > MIN_GAIN),
        nf_range: best.nf_range,
        nb_range: best.nb_range,
        seconds_to_target_current: tt(nf, nb),
        seconds_to_target_suggested: tt(best.nf as f64, best.nb as f64),
        variance_current: var_at(nf, nb),
        variance_suggested: var_at(best.nf as f64, best.nb as f64),
        seconds_per_iteration_current: model.seconds(nf, nb * pixels as f64),
        seconds_per_iteration_suggested: model
            .seconds(best.nf as f64, best.nb as f64 * pixels as f64),
        per_pixel: None,
        sums,
        bounds,
    };
    let mut map = None;
    if want_map {
        let outside = pixels - pc.comps.len();
        let pp = optimise::optimise_per_pixel(model, &pc.comps, outside, &bounds);
        let mut full = vec![bounds.nb_min; pixels];
        for (k, &p) in pc.idx.iter().enumerate() {
            full[p] = pp.nb[k];
        }
        suggestion.per_pixel = Some(PerPixel {
            nf: pp.nf,
            nb_mean: pp.nb_mean,
            predicted_speedup: j_cur(&sums) / pp.j,
            smoothing: pc.smoothing,
        });
        let st = optimise::starvation(model, &pc.comps, pixels, best.nf as f64);
        let mut stf = vec![f32::NAN; pixels];
        for (k, &p) in pc.idx.iter().enumerate() {
            stf[p] = st[k];
        }
        map = Some((pp.nf, full, stf));
    }
    Ok(Plan {
        suggestion,
        comps: pc.comps,
        idx: pc.idx,
        weights: pc.weights,
        map,
    })
}

pub fn run(a: &SuggestArgs) -> Result<SuggestSummary> {
    let r = &a.render;
    for (flag, unused) in [
        ("--out", r.out.is_some()),
        ("--figures", r.figures.is_some()),
        ("--iters", r.iters.is_some()),
        ("--seconds", r.seconds.is_some()),
        ("--nb-map", r.nb_map.is_some()),
        ("--no-stats", r.no_stats),
    ] {
        if unused {
            bail!("suggest does not use {flag} (the pilot's length is --pilot-iters; render takes {flag})");
        }
    }
    let mut outputs: Vec<(&str, &Path)> = Vec::new();
    if let Some(p) = &r.summary {
        outputs.push(("--summary", p));
    }
    if let Some(p) = &a.nb_map_out {
        outputs.push(("--nb-map-out", p));
    }
    crate::cli::check_args(r, &outputs)?;
    for (_, p) in &outputs {
        crate::cli::check_writable(p)?;
    }
    if let Some(v) = a.validate {
        if !(v.is_finite() && v > 0.0) {
            bail!("--validate must be a positive number of seconds (got {v})");
        }
    }
    if a.pilot_iters < 6 {
        bail!("--pilot-iters must be at least 6 (the pilot cycles a 3x2 design of counts)");
    }
    if a.target_rms.is_nan() || a.target_rms <= 0.0 {
        bail!("--target-rms must be positive");
    }
    let scene = Arc::new(open_scene(
        &a.render.scene,
        a.render.width,
        a.render.height,
    )?);
    let base = settings_for(&scene, &a.render)?;
    let (w, h) = (scene.camera.width, scene.camera.height);
    let roi = a.render.roi.unwrap_or([0, 0, w, h]);
    if roi[2] > w || roi[3] > h {
        bail!("--roi lies outside the {w}x{h} image");
    }
    let threads = a
        .render
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()?;
    pool.install(|| {
        let mut r = Renderer::new(scene.clone(), base.clone())?;
        for k in 0..a.pilot_iters {
            // The pilot spans the box the suggestion may move in: NF at 1/2, 1 and 2 times,
            // NB at 1/2 and 1 times the current counts.
            let mut s = base.clone();
            s.nf = ((base.nf as f64 * [1.0, 0.5, 2.0][(k % 3) as usize]).round() as u64).max(2);
            if (k / 3) % 2 == 1 {
                s.nb = (base.nb / 2).max(1);
            }
            r.update(s)?;
            r.iterate();
            if interrupted().is_some() {
                break;
            }
        }
        if r.iteration < 6 {
            bail!(
                "interrupted after {} pilot iterations: too few to fit the timing model",
                r.iteration
            );
        }
        r.update(base.clone())?;
        let model = timing::fit(&r.history).context("no iterations")?;
        let want_map = a.per_pixel || a.nb_map_out.is_some();
        let opts = PlanOptions {
            roi,
            absolute: a.absolute,
            target_rms: a.target_rms,
            per_pixel: want_map,
        };
        let plan = plan(&r, &model, &opts, &r.region(roi))?;
        let (suggestion, idx, weights) = (plan.suggestion, plan.idx, plan.weights);
        let map = plan.map;
        let mut pending = Vec::new();
        if let (Some(path), Some((_, full, st))) = (&a.nb_map_out, &map) {
            let chans = vec![
                ("nb".to_string(), full.iter().map(|&x| x as f32).collect()),
                ("starvation".to_string(), st.clone()),
            ];
            pending.push(crate::exr_io::prepare_channels(path, w, h, chans, &[])?);
        }
        let best = (suggestion.nf, suggestion.nb);
        let validation = match a.validate {
            None => None,
            Some(secs) => {
                let weights: Vec<(usize, f64)> =
                    idx.iter().copied().zip(weights.iter().copied()).collect();
                let mut s = base.clone();
                s.seed = base.seed.wrapping_add(1000);
                let cur = measure(scene.clone(), s.clone(), secs, roi, &weights)?;
                s.nf = best.0;
                s.nb = best.1;
                let sug = measure(scene.clone(), s.clone(), secs, roi, &weights)?;
                let ppm = match &map {
                    Some((nf, m, _)) => {
                        s.nf = *nf;
                        s.nb_map = Some(Arc::new(m.clone()));
                        Some(measure(scene.clone(), s, secs, roi, &weights)?)
                    }
                    None => None,
                };
                Some(Validation {
                    seconds: secs,
                    measured_speedup: cur.final_variance / sug.final_variance,
                    measured_speedup_per_pixel: ppm
                        .as_ref()
                        .map(|m| cur.final_variance / m.final_variance),
                    current: cur,
                    suggested: sug,
                    per_pixel: ppm,
                })
            }
        };
        let summary = SuggestSummary {
            scene: scene.name.clone(),
            interrupted: interrupted().is_some(),
            nf: base.nf,
            nb: base.nb,
            roi,
            pilot_iterations: a.pilot_iters,
            timing_model: model,
            timing_fit: if model.from_design {
                "design"
            } else {
                "phases"
            },
            suggestion,
            validation,
        };
        if let Some(p) = &a.render.summary {
            pending.push(crate::cli::prepare_text(
                p,
                &serde_json::to_string_pretty(&summary)?,
            )?);
        }
        crate::cli::commit_all(pending)?;
        Ok(summary)
    })
}

pub fn report(s: &SuggestSummary) -> String {
    let g = &s.suggestion;
    let m = &s.timing_model;
    let mut t = format!(
        "timing model ({} fit): T = {:.3e} + {:.3e} NF + sum_p NB_p ({:.3e} + {:.3e} NF) s\n",
        s.timing_fit, m.t0, m.t_light, m.t_camera, m.t_merge
    );
    t += &format!(
        "current   NF = {:>9}  NB = {:>5}   seconds to rms target: {:.3e}\n",
        s.nf, s.nb, g.seconds_to_target_current
    );
    t += &format!(
        "suggested NF = {:>9}  NB = {:>5}   seconds to rms target: {:.3e}   predicted speed-up {:.2}x\n",
        g.nf, g.nb, g.seconds_to_target_suggested, g.predicted_speedup
    );
    if let Some(r) = g.predicted_speedup_range {
        t += &format!(
            "  speed-up range (+- 2 jackknife se over the iteration blocks): [{:.2}, {:.2}]\n",
            r[0], r[1]
        );
    }
    t += &format!("  {}\n", g.recommendation());
    if g.at_trust_edge {
        t += &format!("  (at the edge of the range the timing model is trusted in, {TRUST}x around the current counts: apply it and run suggest again)\n");
    }
    t += &format!(
        "  within 10% of the best: NF in [{}, {}], NB in [{}, {}]\n",
        g.nf_range[0], g.nf_range[1], g.nb_range[0], g.nb_range[1]
    );
    if let Some(p) = &g.per_pixel {
        t += &format!(
            "per-pixel NF = {:>9}  mean NB = {:.1}   predicted speed-up {:.2}x\n",
            p.nf, p.nb_mean, p.predicted_speedup
        );
    }
    if let Some(v) = &s.validation {
        t += &format!(
            "measured over {:.0} s each: current {} it, suggested {} it: measured speed-up {:.2}x (predicted {:.2}x)\n",
            v.seconds, v.current.iterations, v.suggested.iterations, v.measured_speedup, g.predicted_speedup
        );
        if let (Some(m), Some(p)) = (v.measured_speedup_per_pixel, &g.per_pixel) {
            t += &format!(
                "  per-pixel NB: measured speed-up {:.2}x (predicted {:.2}x)\n",
                m, p.predicted_speedup
            );
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Purpose, Rng};

    /// A 32x32 field: `truth` plus independent noise of sd `noise` in each half.
    fn halves(truth: impl Fn(usize, usize) -> f64, noise: f64, seed: u64) -> [Vec<f64>; 3] {
        let mut r = Rng::new(seed, 0, Purpose::PathTracer, 0);
        let mut gauss = || {
            let (a, b) = (1.0 - r.uniform() as f64, r.uniform() as f64);
            (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
        };
        let mut t = Vec::new();
        let (mut o, mut e) = (Vec::new(), Vec::new());
        for y in 0..32 {
            for x in 0..32 {
                let v = truth(x, y);
                t.push(v);
                o.push(v + noise * gauss());
                e.push(v + noise * gauss());
            }
        }
        [t, o, e]
    }

    #[test]
    fn smoothing_follows_what_the_data_support() {
        // Pure noise around a constant: the region's mean (uniform allocation) or a box as
        // wide as the field (half-width 16 on 32 pixels: the mean but at the edges).
        let [_, o, e] = halves(|_, _| 1.0, 0.5, 1);
        let r = choose_smoothing(&o, &e, 32, 32);
        assert!(matches!(r, None | Some(16)), "{r:?}");
        // A sharp pattern measured precisely: no smoothing.
        let [_, o, e] = halves(
            |x, y| if (x / 2 + y / 2) % 2 == 0 { 1.0 } else { 3.0 },
            0.01,
            2,
        );
        assert_eq!(choose_smoothing(&o, &e, 32, 32), Some(0));
        // A smooth gradient under noise: some smoothing, not the mean, and it brings the
        // field closer to the truth than either raw half.
        let [t, o, e] = halves(|x, _| 1.0 + x as f64 / 8.0, 0.5, 3);
        let r = choose_smoothing(&o, &e, 32, 32);
        assert!(matches!(r, Some(k) if k > 0), "{r:?}");
        let avg: Vec<f64> = o.iter().zip(&e).map(|(a, b)| 0.5 * (a + b)).collect();
        let s = smooth(&avg, 32, 32, r);
        let err = |v: &[f64]| v.iter().zip(&t).map(|(a, b)| (a - b).powi(2)).sum::<f64>();
        assert!(err(&s) < err(&avg) / 2.0, "{} vs {}", err(&s), err(&avg));
    }

    #[test]
    fn smoothing_keeps_missing_pixels_missing() {
        let mut v = vec![1.0; 16];
        v[5] = f64::NAN;
        let s = smooth(&v, 4, 4, Some(1));
        assert!(s[5].is_nan());
        assert!(s
            .iter()
            .enumerate()
            .all(|(i, x)| i == 5 || (x - 1.0).abs() < 1e-12));
    }
}
