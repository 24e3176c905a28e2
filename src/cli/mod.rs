//! The command line: `bdpm render`, `bdpm suggest` (`suggest.rs`), `bdpm view`, and `bdpm`
//! alone (the viewer on the embedded default scene).

pub mod converge;
pub mod merge;
pub mod suggest;

pub use crate::analysis::text::{reference_line, tail_note, vanished_term};
pub use crate::signal::{install_signal_handlers, interrupted, signal_name};

use crate::noise::{Estimator, RegionStats};
use crate::output::atomic::check_writable;
use crate::render::{Integrator, IterationStats, Renderer, Settings};
use crate::scene::{open_scene, Scene};
use anyhow::{bail, Result};
use clap::{Args, Parser, Subcommand};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

#[derive(Parser)]
#[command(
    name = "bdpm",
    version,
    about = "Bidirectional path tracing with photon maps, and where its noise comes from"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
}

#[derive(Subcommand)]
pub enum Command {
    /// Render a scene headless; write an EXR and a JSON summary.
    Render(RenderArgs),
    /// Run a pilot, fit the timing model and suggest NF and NB (uniform and per pixel).
    Suggest(suggest::SuggestArgs),
    /// Render each method for the same wall time and chart its error against a reference
    /// (CSV, PNG): BDPM at the scene's and at the suggested counts, and the path tracer.
    Converge(converge::ConvergeArgs),
    /// Merge shards (`render --first-iteration K --out SHARD.exr`) of one render into one
    /// snapshot, exactly: EXR, its state file and a JSON summary.
    Merge(merge::MergeArgs),
    /// Open the viewer on a scene (default: the embedded scene).
    View {
        /// Scene file (TOML), or `embedded:default`.
        scene: Option<String>,
        /// Load this RGB EXR of the image's size as image A, the reference to compare with.
        #[arg(long)]
        reference: Option<PathBuf>,
    },
}

#[derive(Args, Clone, Debug)]
pub struct RenderArgs {
    /// Scene file (TOML); `embedded:default` for the built-in scene.
    pub scene: String,
    /// Light paths per iteration.
    #[arg(long)]
    pub nf: Option<u64>,
    /// Camera paths per pixel per iteration.
    #[arg(long)]
    pub nb: Option<u32>,
    /// Merge radius (scene units).
    #[arg(long, conflicts_with = "radius_rel", allow_negative_numbers = true)]
    pub radius: Option<f64>,
    /// Merge radius relative to the largest side of the scene's bounding box.
    #[arg(long, allow_negative_numbers = true)]
    pub radius_rel: Option<f64>,
    /// Diffuse scatterings a camera path may make (merges at the first D + 1 diffuse vertices).
    #[arg(long)]
    pub diffuse_depth: Option<u32>,
    /// Most segments of a full path, light to camera.
    #[arg(long)]
    pub max_length: Option<u32>,
    /// Iterations to run (default 16 unless --seconds is given).
    #[arg(long, conflicts_with = "seconds")]
    pub iters: Option<u64>,
    /// Render for this many seconds (whole iterations).
    #[arg(long, allow_negative_numbers = true)]
    pub seconds: Option<f64>,
    /// Random seed: the same seed gives the same image at any thread count.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Image width (overrides the scene's camera).
    #[arg(long)]
    pub width: Option<u32>,
    /// Image height (overrides the scene's camera).
    #[arg(long)]
    pub height: Option<u32>,
    /// The method: bidirectional path tracing with photon maps, or the reference path tracer.
    #[arg(long, value_enum, default_value = "bdpm")]
    pub integrator: Integrator,
    /// Estimator of the B and F moments: all-pairs U-statistics or the paper's split.
    #[arg(long, value_parser = parse_estimator, default_value = "u")]
    pub estimator: Estimator,
    /// Region for the statistics: X0,Y0,X1,Y1 in pixels (X1, Y1 exclusive).
    #[arg(long, value_parser = parse_roi)]
    pub roi: Option<[u32; 4]>,
    /// Switch off the noise-component accumulation (to measure its cost).
    #[arg(long)]
    pub no_stats: bool,
    /// When to gather the noise components: every iteration, or thinned (every iteration
    /// for 32, then one round of 16 iterations in 8; the default).
    #[arg(long, value_enum)]
    pub components: Option<crate::render::Schedule>,
    /// Write the EXR snapshot (image, noise layers) here (render only).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// How the EXR is compressed (lossless every way): none writes fastest, rle a file about a
    /// fifth smaller in twice the time, zip about half the size and slower still.
    #[arg(long, value_enum, default_value = "none")]
    pub compression: crate::output::exr::ExrCompression,
    /// Write the JSON summary here.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// Render as a shard of a longer render, starting at this iteration: writes the state
    /// file `OUT.state` beside `--out`, which `bdpm merge` adds exactly to other shards'.
    #[arg(long)]
    pub first_iteration: Option<u64>,
    /// Render with a per-pixel NB map (EXR channel `nb`, as `suggest --nb-map-out` writes).
    #[arg(long)]
    pub nb_map: Option<PathBuf>,
    /// Write PNG figures (image, component map, predicted and measured sigma) into this folder.
    #[arg(long)]
    pub figures: Option<PathBuf>,
    /// Measure the error over the region against this RGB EXR of the same size (render and suggest).
    #[arg(long)]
    pub reference: Option<PathBuf>,
    /// Print nothing but errors.
    #[arg(long, short)]
    pub quiet: bool,
}

fn parse_estimator(s: &str) -> Result<Estimator, String> {
    match s {
        "u" => Ok(Estimator::U),
        "split" => Ok(Estimator::Split),
        _ => Err("expected u or split".into()),
    }
}

fn parse_roi(s: &str) -> Result<[u32; 4], String> {
    let v: Vec<u32> = s
        .split(',')
        .map(|x| x.trim().parse::<u32>())
        .collect::<Result<_, _>>()
        .map_err(|_| "expected X0,Y0,X1,Y1 (non-negative integers)".to_string())?;
    if v.len() != 4 {
        return Err("expected four numbers X0,Y0,X1,Y1".into());
    }
    if v[2] <= v[0] || v[3] <= v[1] {
        return Err("the region is empty: need X1 > X0 and Y1 > Y0".into());
    }
    Ok([v[0], v[1], v[2], v[3]])
}

/// A number as a person wrote it: plain, or in exponent form when very small or large.
fn num(x: f64) -> String {
    if x != 0.0 && (x.abs() < 1e-3 || x.abs() >= 1e6) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

/// Settings from the scene's defaults and the command line.
pub fn settings_for(scene: &Scene, a: &RenderArgs) -> Result<Settings> {
    let mut s = Settings::from_scene(scene);
    let (radius, from) = match (a.radius, a.radius_rel) {
        (Some(r), _) => (r, format!("--radius {}", num(r))),
        (None, Some(f)) => (
            f * scene.size() as f64,
            format!(
                "--radius-rel {} x the scene's size {}",
                num(f),
                num(scene.size() as f64)
            ),
        ),
        (None, None) => (
            s.radius as f64,
            format!("the scene's render defaults (size {})", scene.size()),
        ),
    };
    if !(radius > 0.0 && radius.is_finite()) {
        bail!(
            "{}: the merge radius must be positive (got {} from {from}{})",
            scene.name,
            num(radius),
            if scene.size() == 0.0 {
                "; the scene has no extent: give --radius"
            } else {
                ""
            }
        );
    }
    if (radius as f32) < f32::MIN_POSITIVE {
        bail!(
            "{}: the merge radius {} (from {from}) is below what f32 holds (1.2e-38)",
            scene.name,
            num(radius)
        );
    }
    s.radius = radius as f32;
    s.nf = a.nf.unwrap_or(s.nf);
    s.nb = a.nb.unwrap_or(s.nb);
    s.diffuse_depth = a.diffuse_depth.unwrap_or(s.diffuse_depth);
    s.max_length = a.max_length.unwrap_or(s.max_length);
    s.seed = a.seed.unwrap_or(s.seed);
    s.integrator = a.integrator;
    s.estimator = a.estimator;
    s.stats = !a.no_stats && a.integrator == Integrator::Bdpm;
    if let Some(c) = a.components {
        s.schedule = c;
    }
    Ok(s)
}

#[derive(Serialize)]
pub struct Summary {
    pub scene: String,
    /// The run was cut short by a signal (its outputs hold the iterations finished).
    pub interrupted: bool,
    pub integrator: Integrator,
    pub estimator: Estimator,
    pub width: u32,
    pub height: u32,
    pub nf: u64,
    pub nb: u32,
    pub radius: f32,
    pub diffuse_depth: u32,
    pub max_length: u32,
    pub seed: u64,
    pub threads: usize,
    pub iterations: u64,
    /// The number of the first iteration (0 unless a shard, `--first-iteration`).
    pub first_iteration: u64,
    pub seconds: f64,
    /// Medians over the iterations.
    pub seconds_per_iteration: crate::render::PhaseSeconds,
    /// Means over the iterations.
    pub counts_per_iteration: crate::render::Counts,
    pub mean_rgb: [f64; 3],
    pub roi: [u32; 4],
    pub roi_stats: RegionStats,
    /// The cost model fitted to this run's iterations (seconds).
    pub timing_model: Option<crate::analysis::timing::TimingModel>,
    /// What the optimiser suggests from this run (relative noise over the region).
    pub suggestion: Option<crate::analysis::plan::Suggestion>,
    /// The error against `--reference`, over the region.
    pub reference: Option<crate::analysis::reference::ReferenceError>,
    pub memory: Memory,
    /// Where the time outside the iterations went.
    pub outside: Outside,
}

/// Seconds of a run outside its iterations (`seconds`).
#[derive(Serialize, Clone, Copy, Debug, Default)]
pub struct Outside {
    /// From the start of the command to the first iteration: arguments, scene, reference,
    /// NB map, accumulators.
    pub setup: f64,
    /// The region's statistics and the error against the reference.
    pub statistics: f64,
    /// The timing model and the optimiser's suggestion.
    pub suggestion: f64,
    /// The EXR, the state file and the figures, each computed and written to its temporary
    /// file (the summary's own writing and the files' renaming into place are not counted).
    pub outputs: f64,
}

/// What the run was estimated to need and what it held at its peak.
#[derive(Serialize, Clone, Debug)]
pub struct Memory {
    /// `render::memory_estimate` before the first iteration, for the planned iterations (the
    /// limit itself is checked before the run's length is known: with every block plane).
    pub estimate_before_bytes: u64,
    /// `render::memory_estimate` from what the renderer held after its iterations.
    pub estimate_bytes: u64,
    /// The process's peak resident memory up to the outputs (Linux; null elsewhere).
    pub peak_rss_bytes: Option<u64>,
}

/// The peak resident set of this process (Linux `VmHWM`), in bytes.
pub fn peak_rss() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

use crate::analysis::timing::median;

pub fn per_iteration(h: &[IterationStats]) -> (crate::render::PhaseSeconds, crate::render::Counts) {
    let m = |f: fn(&IterationStats) -> f64| median(h.iter().map(f).collect());
    let secs = crate::render::PhaseSeconds {
        total: m(|s| s.seconds.total),
        light: m(|s| s.seconds.light),
        build: m(|s| s.seconds.build),
        camera: m(|s| s.seconds.camera),
        merge: m(|s| s.seconds.merge),
    };
    let n = h.len().max(1) as u64;
    let sum = |f: fn(&IterationStats) -> u64| h.iter().map(f).sum::<u64>() / n;
    let counts = crate::render::Counts {
        light_paths: sum(|s| s.counts.light_paths),
        photons: sum(|s| s.counts.photons),
        camera_paths: sum(|s| s.counts.camera_paths),
        merge_queries: sum(|s| s.counts.merge_queries),
        photons_found: sum(|s| s.counts.photons_found),
    };
    (secs, counts)
}

/// Atomic text write (temp file and rename).
pub fn write_text(path: &Path, text: &str) -> Result<()> {
    prepare_text(path, text)?.commit()
}

/// The text written to its temporary file, to be committed with the run's other outputs.
pub fn prepare_text(path: &Path, text: &str) -> Result<crate::output::atomic::Pending> {
    crate::output::atomic::prepare(path, "file", |tmp| Ok(std::fs::write(tmp, text)?))
}

/// Put every prepared output in place; if one fails, remove those already placed.
pub fn commit_all(pending: Vec<crate::output::atomic::Pending>) -> Result<()> {
    let mut placed: Vec<PathBuf> = Vec::new();
    for p in pending {
        let target = p.file_target();
        if let Err(e) = p.commit() {
            for f in &placed {
                let _ = std::fs::remove_file(f);
            }
            return Err(e);
        }
        placed.extend(target);
    }
    Ok(())
}

/// The region `--roi` names (the whole image without it), checked against the image's size.
pub fn region_of(roi: Option<[u32; 4]>, w: u32, h: u32) -> Result<[u32; 4]> {
    let r = roi.unwrap_or([0, 0, w, h]);
    if r[2] > w || r[3] > h {
        bail!(
            "--roi {},{},{},{} lies outside the {w}x{h} image",
            r[0],
            r[1],
            r[2],
            r[3]
        );
    }
    Ok(r)
}

/// Upper bounds of the counts that size buffers or threads (documented in README).
pub const MAX_THREADS: usize = 1024;
use crate::render::MAX_LENGTH;

/// The checks of the arguments that need no scene: meaningless values, outputs that are not
/// what their name says, two outputs naming one file.
pub fn check_args(a: &RenderArgs, outputs: &[(&str, &Path)]) -> Result<()> {
    if let Some(s) = a.seconds {
        if !(s.is_finite() && s > 0.0) {
            bail!("--seconds must be a positive number of seconds (got {s})");
        }
    }
    check_threads(a.threads)?;
    if let Some(m) = a.max_length {
        if m > MAX_LENGTH {
            bail!("--max-length must be at most {MAX_LENGTH} segments (got {m})");
        }
    }
    if let Some(d) = a.diffuse_depth {
        if d > MAX_LENGTH {
            bail!("--diffuse-depth must be at most {MAX_LENGTH} (got {d})");
        }
    }
    check_outputs(outputs)
}

/// `--threads`, where given, between 1 and MAX_THREADS.
pub fn check_threads(threads: Option<usize>) -> Result<()> {
    match threads {
        Some(t) if t == 0 || t > MAX_THREADS => {
            bail!("--threads must be between 1 and {MAX_THREADS} (got {t})")
        }
        _ => Ok(()),
    }
}

/// Outputs that are what their names say (`--out` and `--nb-map-out` end in .exr) and
/// name files of their own.
pub fn check_outputs(outputs: &[(&str, &Path)]) -> Result<()> {
    let mut seen: Vec<(PathBuf, &str)> = Vec::new();
    for &(flag, p) in outputs {
        if matches!(
            crate::output::atomic::target(p)?,
            crate::output::atomic::Target::Stream(_)
        ) {
            continue;
        }
        if flag == "--out" || flag == "--nb-map-out" {
            let ext = p.extension().map(|e| e.to_ascii_lowercase());
            if ext.as_deref() != Some(std::ffi::OsStr::new("exr")) {
                bail!("{flag} {}: an EXR is written; name it .exr", p.display());
            }
        }
        let key = canonical_output(p);
        if let Some((_, other)) = seen.iter().find(|(k, _)| *k == key) {
            bail!(
                "{flag} and {other} name the same file ({}): each output needs its own",
                p.display()
            );
        }
        seen.push((key, flag));
    }
    Ok(())
}

/// The files a run reads: the scene's own files (the scene, its meshes and MTLs), the
/// reference and the NB map.
pub fn inputs_of(scene: &crate::scene::Scene, a: &RenderArgs) -> Vec<(&'static str, PathBuf)> {
    let mut v: Vec<(&'static str, PathBuf)> = scene
        .sources
        .iter()
        .enumerate()
        .map(|(k, p)| {
            (
                if k == 0 {
                    "the scene"
                } else {
                    "a file of the scene"
                },
                p.clone(),
            )
        })
        .collect();
    if let Some(p) = &a.reference {
        v.push(("the --reference", p.clone()));
    }
    if let Some(p) = &a.nb_map {
        v.push(("the --nb-map", p.clone()));
    }
    v
}

/// Outputs that are none of the files the run reads. Compared by file identity (device and
/// inode), so another name, a symbolic link or a hard link to an input is caught too: the
/// output would replace the input it was made from.
pub fn check_not_inputs(outputs: &[(&str, &Path)], inputs: &[(&str, PathBuf)]) -> Result<()> {
    for &(flag, out) in outputs {
        if matches!(
            crate::output::atomic::target(out)?,
            crate::output::atomic::Target::Stream(_)
        ) {
            continue;
        }
        let Some(o) = file_identity(out) else {
            continue;
        };
        for (what, inp) in inputs {
            if file_identity(inp) == Some(o) {
                bail!(
                    "{flag} {} is {what} {} (the same file): writing it would destroy an input; name another output",
                    out.display(),
                    inp.display()
                );
            }
        }
    }
    Ok(())
}

/// A file's identity, following links (None: it does not exist).
#[cfg(unix)]
pub fn file_identity(p: &Path) -> Option<(u64, u64)> {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata(p).ok().map(|m| (m.dev(), m.ino()))
}

/// A file's identity where the platform has no inodes: its canonical path.
#[cfg(not(unix))]
pub fn file_identity(p: &Path) -> Option<PathBuf> {
    std::fs::canonicalize(p).ok()
}

/// An output's path with its folder resolved (the file itself may not exist yet).
fn canonical_output(p: &Path) -> PathBuf {
    if let Ok(c) = std::fs::canonicalize(p) {
        return c;
    }
    let dir = p
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let dir = std::fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf());
    dir.join(p.file_name().unwrap_or_default())
}

/// Render per the arguments; returns the renderer and the summary (used by tests too).
pub fn render(a: &RenderArgs) -> Result<(Renderer, Summary)> {
    let entered = Instant::now();
    let mut outside = Outside::default();
    let mut outputs: Vec<(&str, &Path)> = Vec::new();
    if let Some(p) = &a.out {
        outputs.push(("--out", p));
    }
    if let Some(p) = &a.summary {
        outputs.push(("--summary", p));
    }
    let state = match (a.first_iteration, &a.out) {
        (None, _) => None,
        (Some(_), None) => bail!("--first-iteration renders a shard: give --out SHARD.exr (its state file is written beside it)"),
        (Some(_), Some(out)) => {
            if matches!(crate::output::atomic::target(out)?, crate::output::atomic::Target::Stream(_)) {
                bail!("--first-iteration needs --out to be a file (its state file is written beside it), not {}", out.display());
            }
            if a.nb_map.is_some() {
                bail!("--first-iteration renders shards at a uniform NB: the state file does not hold an NB map (drop --nb-map or render the map in one run)");
            }
            // The first iteration's range is Renderer::start_at's to check.
            Some(crate::output::shard::state_path(out))
        }
    };
    if let Some(p) = &state {
        outputs.push(("the state file beside --out", p));
    }
    check_args(a, &outputs)?;
    for (_, p) in &outputs {
        check_writable(p)?;
    }
    if let Some(d) = &a.figures {
        crate::output::figures::check_figures_dir(d)?;
        for (flag, p) in &outputs {
            if canonical_output(p).parent() == Some(canonical_output(d).as_path())
                && crate::output::figures::FIGURES
                    .iter()
                    .any(|f| p.file_name() == Some(std::ffi::OsStr::new(f)))
            {
                bail!("{flag} {} is also one of the figures", p.display());
            }
        }
    }
    let scene = open_scene(&a.scene, a.width, a.height)?;
    check_not_inputs(&outputs, &inputs_of(&scene, a))?;
    let mut settings = settings_for(&scene, a)?;
    let (w, h) = (scene.camera.width, scene.camera.height);
    let reference = match &a.reference {
        Some(p) => Some(crate::analysis::reference::load_reference(p, w, h)?),
        None => None,
    };
    if let Some(p) = &a.nb_map {
        settings.nb_map = Some(Arc::new(crate::output::exr::read_nb_map(p, w, h)?));
    }
    let roi = region_of(a.roi, w, h)?;
    if let (Some(rf), Some(p)) = (&reference, &a.reference) {
        rf.check_region(roi, p)?;
    }
    let pool = crate::render::thread_pool(a.threads, |_| {})?;
    let threads = pool.current_num_threads();
    let mut r = pool.install(|| Renderer::new(Arc::new(scene), settings))?;
    if let Some(k) = a.first_iteration {
        r.start_at(k)?;
    }
    let iters = a
        .iters
        .unwrap_or(if a.seconds.is_some() { u64::MAX } else { 16 });
    if iters == 0 {
        bail!("--iters must be at least 1");
    }
    let bar = if a.quiet {
        indicatif::ProgressBar::hidden()
    } else if let Some(s) = a.seconds {
        let b = indicatif::ProgressBar::new((s * 1000.0) as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {wide_bar} {msg} (ETA {eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    } else {
        let b = indicatif::ProgressBar::new(iters);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} iterations {msg} (ETA {eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    };
    let start = Instant::now();
    outside.setup = (start - entered).as_secs_f64();
    pool.install(|| {
        for _ in 0..iters {
            let st = r.iterate();
            match a.seconds {
                Some(_) => bar.set_position(start.elapsed().as_millis() as u64),
                None => bar.inc(1),
            }
            bar.set_message(format!("{:.3} s/it", st.seconds.total));
            if interrupted().is_some() {
                break;
            }
            if let Some(s) = a.seconds {
                if start.elapsed().as_secs_f64() >= s {
                    break;
                }
            }
        }
    });
    bar.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();
    let t = Instant::now();
    let roi_stats = pool.install(|| r.region(roi));
    outside.statistics = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let (spi, cpi) = per_iteration(&r.history);
    let timing_model = crate::analysis::timing::fit(&r.history);
    let suggestion = match (&timing_model, r.settings.stats) {
        (Some(m), true) => pool
            .install(|| {
                let o = crate::analysis::plan::PlanOptions {
                    roi,
                    absolute: false,
                    target_rms: 0.01,
                    per_pixel: true,
                };
                crate::analysis::plan::plan(&r, m, &o, &roi_stats)
            })
            .ok()
            .map(|p| p.suggestion),
        _ => None,
    };
    outside.suggestion = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let reference_image = reference;
    let reference = reference_image
        .as_ref()
        .map(|rf| {
            crate::analysis::reference::reference_error(
                &r.accum,
                r.roi_pixels(roi),
                rf,
                rf.nested_in(&r),
            )
        })
        .transpose()?;
    outside.statistics += t.elapsed().as_secs_f64();
    let s = &r.settings;
    let mut summary = Summary {
        scene: r.scene.name.clone(),
        interrupted: interrupted().is_some(),
        integrator: s.integrator,
        estimator: s.estimator,
        width: w,
        height: h,
        nf: s.nf,
        nb: s.nb,
        radius: s.radius,
        diffuse_depth: s.diffuse_depth,
        max_length: s.max_length,
        seed: s.seed,
        threads,
        iterations: r.iterations_run(),
        first_iteration: r.first_iteration,
        seconds,
        seconds_per_iteration: spi,
        counts_per_iteration: cpi,
        mean_rgb: r.mean_rgb(),
        roi,
        roi_stats,
        timing_model,
        suggestion,
        reference,
        memory: Memory {
            estimate_before_bytes: crate::render::memory_estimate(
                &r.scene, s, w, h, threads, None, iters,
            ),
            estimate_bytes: crate::render::memory_estimate(
                &r.scene,
                s,
                w,
                h,
                threads,
                r.held(),
                iters,
            ),
            peak_rss_bytes: None,
        },
        outside,
    };
    // Every output to its temporary file first; all put in place only when all are written.
    let t = Instant::now();
    let mut pending = Vec::new();
    if let Some(p) = &a.out {
        let extra = match &reference_image {
            Some(rf) => vec![(
                "error.bias".to_string(),
                crate::analysis::reference::bias_layer(&r.accum, rf),
            )],
            None => Vec::new(),
        };
        pending.push(pool.install(|| {
            crate::output::exr::prepare_exr_with(&r, p, seconds, extra, a.compression)
        })?);
    }
    if let Some(p) = &state {
        let info = crate::output::shard::ShardInfo::of(&r, seconds);
        pending.push(crate::output::shard::prepare_state(p, &info, &r.accum)?);
    }
    let mut scale = None;
    if let Some(d) = &a.figures {
        let noise = pool.install(|| r.noise());
        let (sc, figs) = crate::output::figures::prepare_figures(d, w, h, &r.mean_image(), &noise)?;
        pending.extend(figs);
        scale = Some(sc);
    }
    summary.outside.outputs = t.elapsed().as_secs_f64();
    summary.memory.peak_rss_bytes = peak_rss();
    if let Some(p) = &a.summary {
        pending.push(prepare_text(p, &serde_json::to_string_pretty(&summary)?)?);
    }
    commit_all(pending)?;
    if let (Some(d), Some(scale), false) = (&a.figures, scale, a.quiet) {
        println!(
            "wrote figures to {} (component map: full intensity = relative sigma {scale:.3})",
            d.display()
        );
    }
    Ok((r, summary))
}

fn fmt_est(e: &crate::noise::Est) -> String {
    if e.value.is_none() {
        return e.fmt_value();
    }
    format!("{:<18} {}", e.fmt_value(), tail_note(e))
}

/// The paper-style region table.
pub fn region_table(s: &Summary) -> String {
    let r = &s.roi_stats;
    let mut t = format!(
        "region [{}, {}) x [{}, {}): {} pixels, mean L = {}\n",
        s.roi[0],
        s.roi[2],
        s.roi[1],
        s.roi[3],
        r.pixels,
        r.l.value.map_or("-".into(), |v| format!("{v:.5}"))
    );
    t += &format!(
        "relative noise of one iteration (NF = {}, NB = {}):\n",
        s.nf, s.nb
    );
    for (k, (name, e)) in [
        ("interaction  sqrt((Cm-L^2)/(NF NB))", &r.term_interaction),
        ("camera       sqrt((1-1/NF)(B-L^2)/NB)", &r.term_camera),
        ("light        sqrt((1-1/NB)(F-L^2)/NF)", &r.term_light),
        ("predicted rms", &r.sigma_predicted),
        ("measured rms", &r.sigma_measured),
    ]
    .into_iter()
    .enumerate()
    {
        let cell = vanished_term(k, s.nf, s.nb as f64).unwrap_or_else(|| fmt_est(e));
        t += &format!("  {name:<40} {cell}\n");
    }
    if s.nb == 1 || s.nf == 1 {
        t += "  (at NB = 1 or NF = 1 the prediction is the measured variance itself: what more rays of the other kind would do cannot be estimated)\n";
    }
    t
}

/// 0, or after an interrupt its line on stderr and 128 + the signal.
fn exit_code_after(what: &str) -> i32 {
    match interrupted() {
        None => 0,
        Some(sig) => {
            eprintln!(
                "interrupted by {}: the outputs hold {what} (finished iterations only)",
                signal_name(sig)
            );
            128 + sig
        }
    }
}

#[cfg(feature = "viewer")]
fn view(scene: Option<String>, reference: Option<PathBuf>) -> i32 {
    match crate::viewer::run(scene, reference) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: {e:#}");
            eprintln!("(no display? `bdpm render SCENE` renders headless)");
            1
        }
    }
}

#[cfg(not(feature = "viewer"))]
fn view(_scene: Option<String>, _reference: Option<PathBuf>) -> i32 {
    eprintln!("error: this bdpm was built without the viewer (cargo feature `viewer`); `bdpm render SCENE` renders headless");
    1
}

pub fn main() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() { 2 } else { 0 };
        }
    };
    install_signal_handlers();
    let args = match cli.command {
        Some(Command::Render(a)) => a,
        Some(Command::Suggest(a)) => {
            return match suggest::run(&a) {
                Ok(s) => {
                    if !a.render.quiet {
                        print!("{}", suggest::report(&s));
                    }
                    exit_code_after(&s.scene)
                }
                Err(e) => {
                    eprintln!("error: {e:#}");
                    1
                }
            };
        }
        Some(Command::Converge(a)) => {
            return match converge::run(&a) {
                Ok(rows) => {
                    if !a.render.quiet {
                        print!("{}", converge::report(&rows));
                        println!("wrote {}", a.csv.display());
                    }
                    exit_code_after(&a.render.scene)
                }
                Err(e) => {
                    eprintln!("error: {e:#}");
                    1
                }
            };
        }
        Some(Command::Merge(a)) => {
            return match merge::run(&a) {
                Ok(info) => {
                    if !a.quiet {
                        println!(
                            "{}: merged iterations {} ({} in all, {:.2} s of rendering) into {}",
                            info.scene,
                            info.ranges_text(),
                            info.count(),
                            info.seconds,
                            a.out.display()
                        );
                    }
                    0
                }
                Err(e) => {
                    eprintln!("error: {e:#}");
                    1
                }
            };
        }
        Some(Command::View { scene, reference }) => return view(scene, reference),
        None => return view(None, None),
    };
    match render(&args) {
        Ok((_, s)) => {
            if !args.quiet {
                println!(
                    "{}: {} iterations in {:.2} s ({:.3} s/iteration), mean RGB ({:.4}, {:.4}, {:.4})",
                    s.scene, s.iterations, s.seconds, s.seconds_per_iteration.total, s.mean_rgb[0], s.mean_rgb[1], s.mean_rgb[2]
                );
                if s.integrator == Integrator::Bdpm && !args.no_stats {
                    print!("{}", region_table(&s));
                }
                if let Some(e) = &s.reference {
                    print!("{}", reference_line(e));
                    if let Some(v) = e.verdict() {
                        println!("{v}");
                    }
                }
                if let Some(p) = &args.out {
                    println!("wrote {}", p.display());
                }
            }
            exit_code_after(&format!("{} iterations of {}", s.iterations, s.scene))
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            1
        }
    }
}

/// Every subcommand and flag as Markdown, from the parser itself (docs/cli.md is this text;
/// tests/docs.rs checks it).
pub fn markdown_reference() -> String {
    use clap::CommandFactory;
    let mut cmd = Cli::command();
    cmd.build();
    let mut out = String::from(
        "# bdpm's command line\n\nEvery subcommand and every flag, as `bdpm help` gives them \
         (this file is generated from the parser and checked by `tests/docs.rs`; regenerate \
         with `BDPM_BLESS=1 cargo test --release --test docs`). `suggest` and `converge` \
         take `render`'s scene and count options and refuse, by name, the ones only a render \
         uses.\n",
    );
    let text = |s: Option<&clap::builder::StyledStr>| {
        s.map(|x| x.to_string().replace('\n', " "))
            .unwrap_or_default()
    };
    for sub in cmd.get_subcommands() {
        if sub.get_name() == "help" {
            continue;
        }
        out += &format!("\n## `bdpm {}`\n\n", sub.get_name());
        let about = text(sub.get_long_about().or(sub.get_about()));
        if !about.is_empty() {
            out += &format!("{about}\n\n");
        }
        out += "| argument | default | meaning |\n|---|---|---|\n";
        for a in sub.get_arguments() {
            let id = a.get_id().as_str();
            if id == "help" || id == "version" {
                continue;
            }
            let name = match (a.get_long(), a.get_short()) {
                (Some(l), Some(s)) => format!("`--{l}`, `-{s}`"),
                (Some(l), None) => format!("`--{l}`"),
                (None, Some(s)) => format!("`-{s}`"),
                (None, None) => format!("`{}`", id.to_uppercase()),
            };
            let takes_value = a.get_num_args().is_some_and(|n| n.takes_values());
            let name = if takes_value && a.get_long().is_some() {
                let v = a
                    .get_value_names()
                    .and_then(|v| v.first())
                    .map_or(id.to_uppercase(), |v| v.to_string());
                format!("{name} {v}")
            } else {
                name
            };
            let default: Vec<String> = if takes_value {
                a.get_default_values()
                    .iter()
                    .map(|v| v.to_string_lossy().to_string())
                    .collect()
            } else {
                Vec::new()
            };
            let mut help = text(a.get_long_help().or(a.get_help()));
            let values: Vec<String> = a
                .get_possible_values()
                .iter()
                .filter(|v| !v.is_hide_set())
                .map(|v| format!("`{}`", v.get_name()))
                .collect();
            if !values.is_empty() && takes_value {
                let sep = if help.is_empty() || help.ends_with('.') {
                    ""
                } else {
                    "."
                };
                help += &format!("{sep} One of {}.", values.join(", "));
                help = help.trim_start().to_string();
            }
            out += &format!(
                "| {name} | {} | {} |\n",
                if default.is_empty() {
                    String::new()
                } else {
                    format!("`{}`", default.join(","))
                },
                help.replace('|', "\\|")
            );
        }
    }
    out
}
