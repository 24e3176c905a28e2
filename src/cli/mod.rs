//! The command line: `bdpm render`, `bdpm suggest` (`suggest.rs`), `bdpm view`, and `bdpm`
//! alone (the viewer on the embedded default scene).

mod checks;
pub mod converge;
mod docs;
pub mod merge;
pub mod render;
pub mod suggest;
mod values;

pub use checks::*;
pub use docs::markdown_reference;
pub use render::{region_table, render};
pub use values::whole;
use values::{num, parse_estimator, parse_roi, sig};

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
    /// Run a pilot, fit the timing model and suggest NF and NB (uniform and per pixel), and with --budget the radius.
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
    #[arg(long, allow_negative_numbers = true, value_parser = whole::<u64, 1, 4294967295>)]
    pub nf: Option<u64>,
    /// Camera paths per pixel per iteration.
    #[arg(long, allow_negative_numbers = true, value_parser = whole::<u32, 1, 16777216>)]
    pub nb: Option<u32>,
    /// Merge radius (scene units).
    #[arg(long, conflicts_with = "radius_rel", allow_negative_numbers = true)]
    pub radius: Option<f64>,
    /// Merge radius relative to the largest side of the scene's bounding box (`converge`
    /// takes a list, A,B,..: one method per radius).
    #[arg(long, allow_negative_numbers = true, value_delimiter = ',')]
    pub radius_rel: Vec<f64>,
    /// Diffuse scatterings a camera path may make (merges at the first D + 1 diffuse vertices).
    #[arg(long, allow_negative_numbers = true, value_parser = whole::<u32, 0, 1024>)]
    pub diffuse_depth: Option<u32>,
    /// Most segments of a full path, light to camera.
    #[arg(long, allow_negative_numbers = true, value_parser = whole::<u32, 2, 1024>)]
    pub max_length: Option<u32>,
    /// Iterations to run (default 16 unless --seconds is given).
    #[arg(long, conflicts_with = "seconds", allow_negative_numbers = true, value_parser = whole::<u64, 1, { u64::MAX }>)]
    pub iters: Option<u64>,
    /// Render for this many seconds (whole iterations).
    #[arg(long, allow_negative_numbers = true)]
    pub seconds: Option<f64>,
    /// Random seed: the same seed gives the same image at any thread count.
    #[arg(long, allow_negative_numbers = true, value_parser = whole::<u64, 0, { u64::MAX }>)]
    pub seed: Option<u64>,
    /// Worker threads (default: all cores).
    #[arg(long, allow_negative_numbers = true, value_parser = whole::<usize, 1, 1024>)]
    pub threads: Option<usize>,
    /// Image width (overrides the scene's camera).
    #[arg(long, allow_negative_numbers = true, value_parser = whole::<u32, 1, 16384>)]
    pub width: Option<u32>,
    /// Image height (overrides the scene's camera).
    #[arg(long, allow_negative_numbers = true, value_parser = whole::<u32, 1, 16384>)]
    pub height: Option<u32>,
    /// The method: bidirectional path tracing with photon maps, or the reference path tracer.
    #[arg(long, value_enum, default_value = "bdpm")]
    pub integrator: Integrator,
    /// Estimator of the B and F moments: all-pairs U-statistics or the paper's split.
    #[arg(long, value_parser = parse_estimator, default_value = "u")]
    pub estimator: Estimator,
    /// Region for the statistics: X0,Y0,X1,Y1 in pixels (X1, Y1 exclusive).
    #[arg(long, value_parser = parse_roi, allow_hyphen_values = true)]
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
    #[arg(long, allow_negative_numbers = true, value_parser = whole::<u64, 0, { u64::MAX }>)]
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

/// `open_scene` on a thread of its own, with a spinner on stderr that names the loading phase
/// once loading has taken half a second (a mesh of millions of triangles takes seconds; none
/// when quiet). A signal meanwhile ends the wait at once: nothing has been written yet, and
/// the parser and the tree's builder cannot be stopped midway, so the load is left behind.
pub fn open_scene_shown(
    name: &str,
    width: Option<u32>,
    height: Option<u32>,
    quiet: bool,
    threads: Option<usize>,
) -> Result<Scene> {
    let (tx, rx) = std::sync::mpsc::channel();
    {
        let name = name.to_string();
        // The tree's build and the face checks run in parallel, on as many threads as the
        // render (`--threads`).
        let pool = crate::render::thread_pool(threads, |_| {})?;
        std::thread::Builder::new()
            .name("bdpm-load".into())
            .spawn(move || {
                let _ = tx.send(pool.install(|| open_scene(&name, width, height)));
            })?;
    }
    let start = std::time::Instant::now();
    let mut bar: Option<indicatif::ProgressBar> = None;
    let result = loop {
        match rx.recv_timeout(std::time::Duration::from_millis(100)) {
            Ok(r) => break r,
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                break Err(anyhow::anyhow!("{name}: the scene's loader stopped"))
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
        }
        if let Some(sig) = interrupted() {
            break Err(anyhow::anyhow!(
                "{name}: interrupted by {} while loading the scene: nothing was written",
                signal_name(sig)
            ));
        }
        if quiet || start.elapsed().as_millis() < 500 {
            continue;
        }
        let b = bar.get_or_insert_with(|| {
            let b = indicatif::ProgressBar::new_spinner();
            if let Ok(st) =
                indicatif::ProgressStyle::with_template("{spinner} loading {msg} [{elapsed}]")
            {
                b.set_style(st);
            }
            b
        });
        if let Some(p) = crate::scene::progress::current() {
            b.set_message(format!("{name}: {p}"));
        }
        b.tick();
    };
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    result
}

/// The largest merge radius over the scene's size that a render accepts.
pub const MAX_RADIUS_REL: f64 = 1.0;

/// Settings from the scene's defaults and the command line.
pub fn settings_for(scene: &Scene, a: &RenderArgs) -> Result<Settings> {
    for (flag, v) in [("--nf", a.nf), ("--nb", a.nb.map(u64::from))] {
        if v == Some(0) {
            bail!("{flag} 0: at least 1 path per iteration (a pixel, for --nb)");
        }
    }
    let mut s = Settings::from_scene(scene);
    if a.radius_rel.len() > 1 {
        bail!(
            "--radius-rel takes one radius here (got {} values; converge takes a list)",
            a.radius_rel.len()
        );
    }
    let (radius, from) = match (a.radius, a.radius_rel.first().copied()) {
        (Some(r), _) => (r, format!("--radius {}", num(r))),
        (None, Some(f)) => (
            f * scene.size() as f64,
            format!(
                "--radius-rel {} x the scene's size {}",
                num(f),
                sig(scene.size() as f64)
            ),
        ),
        (None, None) => (
            s.radius as f64,
            match (scene.defaults.radius, scene.defaults.radius_rel) {
                (Some(r), _) => format!("render.radius = {} in the scene", num(r)),
                (None, Some(f)) => format!(
                    "render.radius_rel = {} in the scene x its size {}",
                    num(f),
                    sig(scene.size() as f64)
                ),
                (None, None) => format!(
                    "the default radius_rel x the scene's size {}",
                    sig(scene.size() as f64)
                ),
            },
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
    // A disc wider than the scene blurs every surface into one colour. (A small one is not
    // refused by the scene's size: a small box on a huge ground plane has a tiny radius over
    // the scene's extent; an image that stays black says so, naming the radius.)
    let size = scene.size() as f64;
    if size > 0.0 && radius / size > MAX_RADIUS_REL {
        bail!(
            "{}: the merge radius {} (from {from}) is {} times the scene's size: it must be at most {MAX_RADIUS_REL} times it",
            scene.name,
            sig(radius),
            sig(radius / size),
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
    /// The signal came inside the last iteration's camera pass: only some pixels hold it
    /// (the EXR's `count.iterations` channel counts each pixel's own).
    pub partial_last_iteration: bool,
    pub integrator: Integrator,
    pub estimator: Estimator,
    pub width: u32,
    pub height: u32,
    pub nf: u64,
    pub nb: u32,
    /// With `--nb-map`: the map's mean camera paths per pixel (`nb` is then not used).
    pub nb_map_mean: Option<f64>,
    pub radius: f32,
    /// The largest side of the scene's bounding box (what `--radius-rel` multiplies).
    pub scene_size: f64,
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
    /// The error over the region estimated without a reference: the variance of the mean
    /// image and the merges' bias from the nested radii (docs/noise-model.md §8).
    pub error_estimate: Option<crate::analysis::bias::ErrorEstimate>,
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
    // Two runs committing outputs into the same folders take turns, so that each run's set
    // lands whole (the EXR and the JSON of one run, never of two): an advisory lock on each
    // folder for the few renames, in one order (no deadlock), released when it ends.
    let mut folders: Vec<PathBuf> = pending
        .iter()
        .filter_map(|p| p.file_target())
        .filter_map(|f| f.parent().map(Path::to_path_buf))
        .collect();
    folders.sort();
    folders.dedup();
    let _locks: Vec<std::fs::File> = folders.iter().filter_map(|d| lock_folder(d)).collect();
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

/// An exclusive advisory lock on a folder (flock on its descriptor; None where the folder
/// cannot be opened or the platform has no flock: the renames then go unguarded).
fn lock_folder(dir: &Path) -> Option<std::fs::File> {
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    let f = std::fs::File::open(dir).ok()?;
    #[cfg(target_os = "linux")]
    {
        use std::os::fd::AsRawFd;
        // SAFETY: flock on a descriptor this function owns.
        if unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX) } != 0 {
            return None;
        }
    }
    Some(f)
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

/// 0, or after an interrupt its line on stderr (which outputs hold `what`, or that none was
/// asked for) and 128 + the signal.
fn exit_code_after(what: &str, outputs: &[Option<&Path>]) -> i32 {
    match interrupted() {
        None => 0,
        Some(sig) => {
            let outs: Vec<String> = outputs
                .iter()
                .flatten()
                .map(|p| p.display().to_string())
                .collect();
            if outs.is_empty() {
                eprintln!(
                    "interrupted by {}: nothing was written (no output was asked for)",
                    signal_name(sig)
                );
            } else {
                eprintln!(
                    "interrupted by {}: {} hold {what}",
                    signal_name(sig),
                    outs.join(" and ")
                );
            }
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
                    let outs = [
                        a.render.summary.as_deref(),
                        a.nb_map_out.as_deref(),
                        a.render.out.as_deref(),
                    ];
                    if !a.render.quiet {
                        report_text(&suggest::text::report(&s), &outs[..2]);
                    }
                    exit_code_after(&format!("{} (finished iterations only)", s.scene), &outs)
                }
                Err(e) => failed(&e),
            };
        }
        Some(Command::Converge(a)) => {
            return match converge::run(&a) {
                Ok(rows) => {
                    if !a.render.quiet {
                        let t = format!("{}wrote {}\n", converge::report(&rows), a.csv.display());
                        report_text(&t, &[Some(a.csv.as_path()), a.plot.as_deref()]);
                    }
                    exit_code_after(
                        &format!("{} (finished iterations only)", a.render.scene),
                        &[Some(a.csv.as_path()), a.plot.as_deref()],
                    )
                }
                Err(e) => failed(&e),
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
                    if !a.quiet && info.iterations.len() > 1 {
                        eprintln!(
                            "note: the merged iterations have gaps ({}): the image is exact for \
                             the {} it holds; shards of the missing iterations merge in later",
                            info.ranges_text(),
                            info.count()
                        );
                    }
                    0
                }
                Err(e) => failed(&e),
            };
        }
        Some(Command::View { scene, reference }) => return view(scene, reference),
        None => return view(None, None),
    };
    match render(&args) {
        Ok((_, s)) => {
            if !args.quiet {
                let mut t = format!(
                    "{}: {} iterations in {:.2} s ({:.3} s/iteration), mean RGB ({:.4}, {:.4}, {:.4})\n",
                    s.scene, s.iterations, s.seconds, s.seconds_per_iteration.total, s.mean_rgb[0], s.mean_rgb[1], s.mean_rgb[2]
                );
                if s.integrator == Integrator::Bdpm && !args.no_stats {
                    t += &region_table(&s);
                }
                if let Some(e) = &s.error_estimate {
                    t += &format!("{}\n{}\n", e.line(), e.advice());
                }
                if let Some(e) = &s.reference {
                    t += &reference_line(e);
                    if let Some(v) = e.verdict() {
                        t += &format!("{v}\n");
                    }
                }
                if let Some(p) = &args.out {
                    t += &format!("wrote {}\n", p.display());
                }
                report_text(&t, &[args.out.as_deref(), args.summary.as_deref()]);
                if s.iterations > 0 && s.mean_rgb.iter().all(|&c| c <= 0.0) {
                    eprintln!(
                        "warning: the image is black after {} iterations: no light reaches the camera. \
                         Likely causes: the camera looks away from the geometry or from outside a closed \
                         box, the light is inside a closed object or outside the scene, every material is \
                         black, or the lights have zero intensity{}",
                        s.iterations,
                        if (s.radius as f64) < 1e-6 * s.scene_size {
                            format!(
                                "; or the merge radius {} is too small for photons to land in it ({} times the scene's size)",
                                sig(s.radius as f64),
                                sig(s.radius as f64 / s.scene_size)
                            )
                        } else {
                            String::new()
                        }
                    );
                }
            }
            exit_code_after(
                &format!(
                    "{} iterations of {}{}",
                    s.iterations,
                    s.scene,
                    if s.partial_last_iteration {
                        ", the last stopped partway: only some pixels hold it (the EXR's `count.iterations` channel counts each pixel's)"
                    } else {
                        " (finished iterations only)"
                    }
                ),
                &[
                    args.out.as_deref(),
                    args.summary.as_deref(),
                    args.figures.as_deref(),
                ],
            )
        }
        Err(e) => failed(&e),
    }
}

/// What bdpm assumed to make the scene (a bare OBJ), on stderr unless quiet.
pub fn note_assumptions(scene: &Scene, quiet: bool) {
    if !quiet {
        for n in &scene.notes {
            eprintln!("note: {n}");
        }
    }
}

/// The human-readable report on standard output, or on standard error where an output is
/// written to standard output (`-`): the text never lands inside an EXR, JSON or CSV stream.
fn report_text(text: &str, outputs: &[Option<&Path>]) {
    if outputs.iter().flatten().any(|p| p.as_os_str() == "-") {
        eprint!("{text}");
    } else {
        print!("{text}");
    }
}

/// A command that failed: its error on stderr, and 1, or 128 + the signal when a signal cut
/// it short (whatever the command was doing when it noticed).
fn failed(e: &anyhow::Error) -> i32 {
    eprintln!("error: {e:#}");
    match interrupted() {
        None => 1,
        Some(sig) => 128 + sig,
    }
}
