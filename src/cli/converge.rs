//! `bdpm converge`: speed against accuracy, method against method. Each method renders the
//! scene for the same wall time; its error against a reference (relative MSE over the
//! region, split into variance and bias^2: docs/noise-model.md §7) is sampled at
//! log-spaced times. The methods: BDPM at the scene's counts, BDPM at the suggested counts
//! (uniform, and per pixel; the pilot's time counted in their curves), and the reference
//! path tracer.

use super::{check_args, interrupted, prepare_text, settings_for, RenderArgs};
use crate::analysis::mixture::Segment;
use crate::analysis::plan::{plan, PlanOptions};
use crate::analysis::reference::{load_reference, Reference};
use crate::analysis::report::{Report, ReportOptions};
use crate::render::{Integrator, Renderer, Settings};
use crate::scene::Scene;
use anyhow::{bail, Result};
use clap::Args;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

mod font;
use font::FONT;

#[derive(Args, Clone, Debug)]
pub struct ConvergeArgs {
    #[command(flatten)]
    pub render: RenderArgs,
    /// Write the curves here (CSV: method, seconds, iterations, rel_mse, variance, bias2).
    #[arg(long)]
    pub csv: PathBuf,
    /// Also draw them, log-log, one colour per method (PNG).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Pilot iterations of the suggested methods (their curves continue the pilot: its time
    /// and its iterations count in them).
    #[arg(long, default_value_t = 12, allow_negative_numbers = true, value_parser = super::whole::<u64, 9, { u64::MAX }>)]
    pub pilot_iters: u64,
}

/// One sample of a curve.
#[derive(Clone, Debug)]
pub struct Row {
    pub method: String,
    /// Render time so far (the pilot's included; the error's own computation not).
    pub seconds: f64,
    pub iterations: u64,
    pub rel_mse: f64,
    pub variance: f64,
    pub bias2: f64,
}

/// The methods, in the order they run, with their plot colours. With a list of radii
/// (`--radius-rel A,B,..`) the first is one `bdpm-rA` method per radius instead.
pub const METHODS: [(&str, [u8; 3]); 4] = [
    ("bdpm", [60, 120, 230]),
    ("bdpm-suggested", [230, 120, 40]),
    ("bdpm-per-pixel", [60, 170, 80]),
    ("path", [200, 50, 60]),
];

/// Colours of the methods past the four of `METHODS` (one per extra radius).
const MORE_COLOURS: [[u8; 3]; 4] = [
    [140, 60, 200],
    [20, 160, 170],
    [120, 120, 120],
    [190, 160, 20],
];

/// The methods present in `rows`, in order of first appearance, with their colours: those of
/// `METHODS` by name, the others (the radii) from `MORE_COLOURS` in turn.
fn methods_of(rows: &[Row]) -> Vec<(String, [u8; 3])> {
    let mut out: Vec<(String, [u8; 3])> = Vec::new();
    let mut more = MORE_COLOURS.iter().cycle();
    for r in rows {
        if !out.iter().any(|m| m.0 == r.method) {
            let c = match METHODS.iter().find(|m| m.0 == r.method) {
                Some(m) => m.1,
                None => *more.next().unwrap_or(&MORE_COLOURS[0]),
            };
            out.push((r.method.clone(), c));
        }
    }
    out
}

/// Samples are taken from this render time on, each 1.5 times the one before, and at the end.
const FIRST_SAMPLE: f64 = 0.02;
const SAMPLE_RATIO: f64 = 1.5;

/// The pilot a curve continues: its part of the image and the region's sums that weigh it
/// (`analysis::mixture`).
type Kept<'a> = Option<(&'a Segment, &'a crate::analysis::optimise::Sums)>;

// Long: one loop samples the curve, of a plain run or of the pilot kept.
#[allow(clippy::too_many_arguments)]
fn curve(
    method: &str,
    mut r: Renderer,
    offset: f64,
    budget: f64,
    roi: [u32; 4],
    reference: &Reference,
    kept: Kept<'_>,
    rows: &mut Vec<Row>,
) {
    let mut t = offset;
    let mut next = FIRST_SAMPLE.max(offset);
    while t < budget && interrupted().is_none() {
        let start = Instant::now();
        r.iterate();
        t += start.elapsed().as_secs_f64();
        if t >= next || t >= budget {
            if let Some((segment, sums)) = kept {
                // The image the pilot kept makes: its rel MSE (its variance is not measured,
                // the pilot's counts having changed every iteration).
                let Some(e) = crate::analysis::mixture::rel_mse(&r, segment, sums, roi, reference)
                else {
                    break;
                };
                rows.push(Row {
                    method: method.to_string(),
                    seconds: t,
                    iterations: r.iteration,
                    rel_mse: e,
                    variance: f64::NAN,
                    bias2: f64::NAN,
                });
                next = t * SAMPLE_RATIO;
                continue;
            }
            // The reference was checked to be non-zero over the region.
            let options = ReportOptions {
                roi,
                stats: false,
                plan: None,
                reference: Some((reference, false)),
            };
            let Some(e) = Report::of(&r, &options).reference else {
                break;
            };
            let v = |x: crate::analysis::reference::ValueSe| x.value.unwrap_or(f64::NAN);
            rows.push(Row {
                method: method.to_string(),
                seconds: t,
                iterations: r.iteration,
                rel_mse: v(e.rel_mse),
                variance: v(e.variance),
                bias2: v(e.bias2),
            });
            next = t * SAMPLE_RATIO;
        }
    }
}

/// Run every method for `--seconds` each; returns the rows in method order.
pub fn run(a: &ConvergeArgs) -> Result<Vec<Row>> {
    let r = &a.render;
    for (flag, unused) in [
        ("--out", r.out.is_some()),
        ("--summary", r.summary.is_some()),
        ("--figures", r.figures.is_some()),
        ("--iters", r.iters.is_some()),
        ("--nb-map", r.nb_map.is_some()),
        ("--no-stats", r.no_stats),
        ("--integrator", r.integrator != Integrator::Bdpm),
    ] {
        if unused {
            bail!("converge does not use {flag} (it renders every method itself)");
        }
    }
    let Some(seconds) = r.seconds else {
        bail!("converge needs --seconds: the wall time each method renders for");
    };
    if !(seconds.is_finite() && seconds > 0.0) {
        bail!("--seconds must be a positive number (got {seconds})");
    }
    let Some(ref_path) = &r.reference else {
        bail!("converge needs --reference REF.exr: the image the error is measured against");
    };
    if a.pilot_iters < 9 {
        bail!("--pilot-iters must be at least 9 (the pilot cycles a 3x3 design of counts)");
    }
    if let Some(p) = &a.plot {
        if p.extension().is_none_or(|e| !e.eq_ignore_ascii_case("png")) {
            bail!("{}: --plot must end in .png", p.display());
        }
    }
    if !a.render.quiet {
        super::note_text_output("--csv", &a.csv, "CSV");
    }
    let mut outputs: Vec<(&str, &Path)> = vec![("--csv", &a.csv)];
    if let Some(p) = &a.plot {
        outputs.push(("--plot", p));
    }
    check_args(r, &outputs)?;
    for (_, p) in &outputs {
        crate::output::atomic::check_writable(p)?;
    }
    let scene: Arc<Scene> = Arc::new(super::open_scene_shown(
        &r.scene, r.width, r.height, r.quiet, r.threads,
    )?);
    super::check_not_inputs(&outputs, &super::inputs_of(&scene, r))?;
    super::note_assumptions(&scene, r.quiet);
    let (w, h) = (scene.camera.width, scene.camera.height);
    let roi = super::region_of(r.roi, w, h)?;
    let reference = load_reference(ref_path, w, h)?;
    reference.check_region(roi, ref_path)?;
    // `--radius-rel` may be a list here: one render of the scene's counts per radius.
    let radii = r.radius_rel.clone();
    if let Some((k, f)) = radii
        .iter()
        .enumerate()
        .find(|(k, f)| radii[..*k].contains(f))
    {
        bail!(
            "--radius-rel: {f} is given twice (at places {} and {}): one method per radius",
            radii.iter().position(|x| x == f).unwrap() + 1,
            k + 1
        );
    }
    let radius_settings = radii
        .iter()
        .map(|&f| {
            let mut one = r.clone();
            one.radius_rel = vec![f];
            settings_for(&scene, &one)
        })
        .collect::<Result<Vec<_>>>()?;
    let base = match radius_settings.first() {
        Some(s) if radii.len() > 1 => s.clone(),
        _ => settings_for(&scene, r)?,
    };
    let pool = crate::render::thread_pool(r.threads, |_| {})?;
    let mut rows = Vec::new();
    pool.install(|| -> Result<()> {
        let quiet = r.quiet;
        // A method's curve: a fresh renderer at `s`, or (`kept`) the pilot's renderer `from`
        // continued at `s`, its iterations kept in the image.
        let mut run = |method: &str,
                       s: Settings,
                       offset: f64,
                       from: Option<(Renderer, &Segment, &crate::analysis::optimise::Sums)>|
         -> Result<()> {
            let (r, kept) = match from {
                Some((mut r, seg, sums)) => {
                    r.update(s)?;
                    (r, Some((seg, sums)))
                }
                None => (Renderer::new(scene.clone(), s)?, None),
            };
            let before = rows.len();
            curve(method, r, offset, seconds, roi, &reference, kept, &mut rows);
            // A method with no point is said, not dropped in silence.
            if rows.len() == before && !quiet && interrupted().is_none() {
                eprintln!(
                    "note: {method}: no point within {seconds} s (its curve starts after {offset:.2} s of pilot, and a point needs a whole iteration): give more --seconds"
                );
            }
            Ok(())
        };
        // One method per radius where a list is given; the suggestions are made at the first.
        if radii.len() > 1 {
            for (&f, rs) in radii.iter().zip(&radius_settings) {
                run(&format!("bdpm-r{}", super::num(f)), rs.clone(), 0.0, None)?;
            }
        } else {
            run("bdpm", base.clone(), 0.0, None)?;
        }
        // The suggestion from a pilot at the scene's counts; its time starts both curves.
        let start = Instant::now();
        let (pilot, model) = crate::analysis::pilot::pilot(&scene, &base, a.pilot_iters)?;
        let opts = PlanOptions {
            roi,
            absolute: false,
            target_rms: 0.01,
            per_pixel: true,
        };
        let p = plan(&pilot, &model, &opts, &pilot.region(roi))?;
        let pilot_secs = start.elapsed().as_secs_f64();
        // Both suggested methods continue the pilot, its iterations kept in their images
        // (the pilot is run again for the second: the same seed gives the same iterations;
        // its time is counted once, in each curve's start).
        let segment = Segment::of(&pilot);
        let sums = crate::analysis::optimise::sums(&p.comps);
        let mut s = base.clone();
        s.nf = p.suggestion.nf;
        s.nb = p.suggestion.nb;
        run(
            "bdpm-suggested",
            s,
            pilot_secs,
            Some((pilot, &segment, &sums)),
        )?;
        if let Some(pp) = p.map {
            let mut s = base.clone();
            s.nf = pp.nf;
            s.nb_map = Some(Arc::new(pp.nb));
            let (again, _) = crate::analysis::pilot::pilot(&scene, &base, a.pilot_iters)?;
            run(
                "bdpm-per-pixel",
                s,
                pilot_secs,
                Some((again, &segment, &sums)),
            )?;
        }
        let mut s = base.clone();
        s.integrator = Integrator::Path;
        s.stats = false;
        run("path", s, 0.0, None)?;
        Ok(())
    })?;
    let mut pending = vec![prepare_text(&a.csv, &csv(&rows))?];
    if let Some(p) = &a.plot {
        let (pw, ph, rgb) = plot(&rows, 720, 480);
        pending.push(crate::output::figures::prepare_png(p, pw, ph, &rgb)?);
    }
    super::commit_all(pending)?;
    Ok(rows)
}

/// The rows as CSV, with a header.
pub fn csv(rows: &[Row]) -> String {
    let mut s = String::from("method,seconds,iterations,rel_mse,variance,bias2\n");
    for r in rows {
        s.push_str(&format!(
            "{},{:.6},{},{:.6e},{:.6e},{:.6e}\n",
            r.method, r.seconds, r.iterations, r.rel_mse, r.variance, r.bias2
        ));
    }
    s
}

/// The last sample of each method, for the terminal.
pub fn report(rows: &[Row]) -> String {
    let mut s =
        String::from("method           seconds  iterations  rel MSE     variance    bias^2\n");
    for (m, _) in methods_of(rows) {
        if let Some(r) = rows.iter().rev().find(|r| r.method == m) {
            s.push_str(&format!(
                "{:<16} {:>7.2}  {:>10}  {:<10.3e}  {:<10.3e}  {:.3e}\n",
                m, r.seconds, r.iterations, r.rel_mse, r.variance, r.bias2
            ));
        }
    }
    s
}

/// Width in pixels of `text` drawn by `text_at` at `scale`.
fn text_width(text: &str, scale: i64) -> i64 {
    text.chars().count() as i64 * 6 * scale
}

/// Draw `text` with its top-left corner at (x, y), each font pixel `scale` pixels wide.
fn text_at(
    put: &mut impl FnMut(i64, i64, [u8; 3]),
    text: &str,
    x: i64,
    y: i64,
    scale: i64,
    c: [u8; 3],
) {
    for (k, ch) in text.chars().enumerate() {
        let Some((_, rows)) = FONT.iter().find(|(f, _)| *f == ch) else {
            continue;
        };
        let gx = x + k as i64 * 6 * scale;
        for (ry, bits) in rows.iter().enumerate() {
            for rx in 0..5 {
                if bits & (0b10000 >> rx) != 0 {
                    for dy in 0..scale {
                        for dx in 0..scale {
                            put(gx + rx * scale + dx, y + ry as i64 * scale + dy, c);
                        }
                    }
                }
            }
        }
    }
}

/// rel MSE against seconds, log-log, a polyline per method in its colour (`METHODS`), on a
/// white field with a grid line at every power of ten labelled 1eN; a key of each method's
/// colour and name at the top; the axes named. Returns (width, height, RGB bytes).
pub fn plot(rows: &[Row], width: u32, height: u32) -> (u32, u32, Vec<u8>) {
    let (wi, hi) = (width as i64, height as i64);
    let mut img = vec![255u8; (width * height * 3) as usize];
    let mut put = |x: i64, y: i64, c: [u8; 3]| {
        if (0..wi).contains(&x) && (0..hi).contains(&y) {
            let i = ((y * wi + x) * 3) as usize;
            img[i..i + 3].copy_from_slice(&c);
        }
    };
    let pts: Vec<(f64, f64)> = rows
        .iter()
        .filter(|r| r.seconds > 0.0)
        .flat_map(|r| [r.rel_mse, r.bias2].map(|y| (r.seconds, y)))
        .filter(|&(_, y)| y > 0.0 && y.is_finite())
        .map(|(x, y)| (x.log10(), y.log10()))
        .collect();
    if pts.is_empty() {
        return (width, height, img);
    }
    let lo = |v: fn(&(f64, f64)) -> f64| pts.iter().map(v).fold(f64::INFINITY, f64::min).floor();
    let hi_ =
        |v: fn(&(f64, f64)) -> f64| pts.iter().map(v).fold(f64::NEG_INFINITY, f64::max).ceil();
    let (x0, x1) = (lo(|p| p.0), hi_(|p| p.0).max(lo(|p| p.0) + 1.0));
    let (y0, y1) = (lo(|p| p.1), hi_(|p| p.1).max(lo(|p| p.1) + 1.0));
    // Margins: the left for the y labels, the bottom for the x labels and the axis name,
    // the top for the key.
    // The key wraps into rows of the chart's width; the top margin grows with them.
    let methods = methods_of(rows);
    let mut key = Vec::new();
    let (mut kx, mut ky) = (64 + 40, 8i64);
    for (name, c) in &methods {
        let w = 16 + text_width(name, 2) + 14;
        if kx + w > wi && kx > 64 + 40 {
            (kx, ky) = (64 + 40, ky + 18);
        }
        key.push((kx, ky, name.as_str(), *c));
        kx += w;
    }
    let (ml, mr, mt, mb) = (64i64, 36i64, 44i64 + (ky - 8), 52i64);
    let sx = |x: f64| ml + ((x - x0) / (x1 - x0) * (wi - ml - mr) as f64).round() as i64;
    let sy = |y: f64| hi - mb - ((y - y0) / (y1 - y0) * (hi - mt - mb) as f64).round() as i64;
    let grid = [210, 210, 210];
    let ink = [60, 60, 60];
    for d in x0 as i64..=x1 as i64 {
        for y in mt..=hi - mb {
            put(sx(d as f64), y, grid);
        }
        let label = format!("1e{d}");
        let x = sx(d as f64) - text_width(&label, 2) / 2;
        text_at(&mut put, &label, x, hi - mb + 6, 2, ink);
    }
    for d in y0 as i64..=y1 as i64 {
        for x in ml..=wi - mr {
            put(x, sy(d as f64), grid);
        }
        let label = format!("1e{d}");
        text_at(
            &mut put,
            &label,
            ml - 6 - text_width(&label, 2),
            sy(d as f64) - 7,
            2,
            ink,
        );
    }
    let title = "seconds";
    text_at(
        &mut put,
        title,
        (ml + wi - mr - text_width(title, 2)) / 2,
        hi - 22,
        2,
        ink,
    );
    text_at(&mut put, "rel MSE", ml + 4, mt - 18, 2, ink);
    for &(kx, ky, name, c) in &key {
        for dy in 0..12 {
            for dx in 0..12 {
                put(kx + dx, ky + dy, c);
            }
        }
        text_at(&mut put, name, kx + 16, ky, 2, c);
    }
    let note = "dashed bias2";
    text_at(
        &mut put,
        note,
        wi - mr - text_width(note, 2),
        mt - 18,
        2,
        ink,
    );
    // Each method's rel MSE, solid with its points, and its bias^2 dashed (where positive:
    // noise can make the split's bias^2 negative, and a log axis has no room for it).
    for (name, c) in &methods {
        for dashed in [false, true] {
            let p: Vec<(i64, i64)> = rows
                .iter()
                .filter(|r| r.method == *name && r.seconds > 0.0)
                .map(|r| (r.seconds, if dashed { r.bias2 } else { r.rel_mse }))
                .filter(|&(_, y)| y > 0.0 && y.is_finite())
                .map(|(x, y)| (sx(x.log10()), sy(y.log10())))
                .collect();
            let mut run = 0i64;
            for s in p.windows(2) {
                let ((ax, ay), (bx, by)) = (s[0], s[1]);
                let n = (bx - ax).abs().max((by - ay).abs()).max(1);
                for i in 0..=n {
                    run += 1;
                    if dashed && (run / 6) % 2 == 1 {
                        continue;
                    }
                    let x = ax + (bx - ax) * i / n;
                    let y = ay + (by - ay) * i / n;
                    for (ox, oy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        put(x + ox, y + oy, *c);
                    }
                }
            }
            if !dashed {
                for &(x, y) in &p {
                    for dy in -2..=2 {
                        for dx in -2..=2 {
                            put(x + dx, y + dy, *c);
                        }
                    }
                }
            }
        }
    }
    (width, height, img)
}

#[cfg(test)]
mod tests;
