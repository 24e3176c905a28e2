//! The charts: measured against predicted noise, speed against accuracy, and the efficiency
//! landscape over (NF, NB).

use super::worker::{ErrorPoint, Snapshot};
use crate::analysis::plan::Suggestion;
use crate::analysis::timing::TimingModel;
use eframe::egui::{self, Color32};
use egui_plot::{Heatmap, Legend, Line, Plot, PlotPoint, PlotPoints, Points};

/// What a time-series chart says until it has two points to draw a line through.
pub const WAITING: &str = "waiting for a second statistics update to draw a line";

/// One colour for measured and one for predicted, in every chart.
const MEASURED: Color32 = Color32::from_rgb(90, 160, 255);
const PREDICTED: Color32 = Color32::from_rgb(255, 120, 90);

/// Bias^2 in the error chart.
const BIAS: Color32 = Color32::from_rgb(200, 120, 255);

/// When bias^2 overtook the variance for good: the time of the first point after which every
/// point has bias^2 above the variance by more than twice its standard error and above what
/// the reference's own noise could explain (`reference::bias_over_variance`, the verdict's
/// rule); None while the last point does not.
pub fn crossover(track: &[ErrorPoint]) -> Option<f64> {
    let above = |p: &ErrorPoint| {
        crate::analysis::reference::bias_over_variance(
            p.bias2,
            p.bias2_se,
            p.variance,
            p.reference_variance,
        ) == Some(true)
    };
    let last_below = track.iter().rposition(|p| !above(p));
    match last_below {
        Some(i) => track.get(i + 1).map(|p| p.seconds),
        None => track.first().map(|p| p.seconds),
    }
}

/// The error of the image against A over the region, against wall time (log-log): relative
/// MSE, its variance and bias^2 parts, the variance the components predict, and the moment
/// bias^2 overtook the variance.
fn error_chart(ui: &mut egui::Ui, s: &Snapshot) {
    let name = s.reference.as_ref().map_or("", |a| a.name.as_str());
    ui.label(format!(
        "Error against A ({name}) over the region, against wall time (log-log)"
    ));
    let t = &s.error_track;
    let line = |f: fn(&ErrorPoint) -> f64| -> PlotPoints {
        t.iter()
            .filter(|p| p.seconds > 0.0 && f(p) > 0.0)
            .map(|p| [p.seconds.log10(), f(p).log10()])
            .collect()
    };
    let cross = crossover(t);
    Plot::new("error_time")
        .height(170.0)
        .legend(Legend::default().position(egui_plot::Corner::LeftBottom))
        .x_axis_label("log10 seconds")
        .y_axis_label("log10 relative MSE")
        .show(ui, |p| {
            p.line(Line::new("rel MSE", line(|e| e.rel_mse)).color(Color32::WHITE));
            p.line(Line::new("variance", line(|e| e.variance)).color(MEASURED));
            p.line(
                Line::new("predicted variance", line(|e| e.predicted_variance))
                    .color(PREDICTED)
                    .style(egui_plot::LineStyle::dashed_loose()),
            );
            p.line(Line::new("bias^2", line(|e| e.bias2)).color(BIAS));
            if let Some(c) = cross.filter(|c| *c > 0.0) {
                p.vline(egui_plot::VLine::new("bias^2 > variance", c.log10()).color(BIAS));
            }
        });
    match cross {
        Some(c) => {
            ui.colored_label(
                BIAS,
                format!(
                    "bias^2 overtook the variance at {c:.1} s: more rays no longer help; a smaller radius does"
                ),
            );
        }
        None if !t.is_empty() => match s.reference_error.as_ref().and_then(|e| e.verdict()) {
            // The verdict's other case: the reference is too noisy to call it bias.
            Some(v) => {
                ui.colored_label(BIAS, v);
            }
            None => {
                ui.small("variance above bias^2: more rays still help");
            }
        },
        None => {
            ui.small("the first error against A comes with the next statistics");
        }
    }
}

/// The charts: speed against accuracy and the efficiency landscape (and, with an image A,
/// the error against it).
pub(super) fn charts(ui: &mut egui::Ui, s: &Snapshot) {
    let n = if s.reference.is_some() { 3 } else { 2 };
    ui.columns(n, |cols| {
        if n == 3 {
            error_chart(&mut cols[2], s);
        }
        cols[0].label("Region rms of the image against wall time (log-log)");
        let meas: PlotPoints = s
            .rms_track
            .iter()
            .filter(|p| p.seconds > 0.0 && p.measured > 0.0)
            .map(|p| [p.seconds.log10(), p.measured.log10()])
            .collect();
        let pred: PlotPoints = s
            .rms_track
            .iter()
            .filter(|p| p.seconds > 0.0 && p.predicted > 0.0)
            .map(|p| [p.seconds.log10(), p.predicted.log10()])
            .collect();
        if s.rms_track.len() < 2 {
            cols[0].small(WAITING);
        } else {
            Plot::new("rms_time")
                .height(170.0)
                .legend(Legend::default())
                .x_axis_label("log10 seconds")
                .y_axis_label("log10 relative rms")
                .show(&mut cols[0], |p| {
                    p.line(Line::new("measured", meas).color(MEASURED));
                    p.line(Line::new("predicted", pred).color(PREDICTED));
                });
        }
        cols[0].label("Region sigma of one iteration: predicted and measured");
        let a: PlotPoints = s
            .sigma_track
            .iter()
            .map(|p| [p.iteration as f64, p.predicted])
            .collect();
        let b: PlotPoints = s
            .sigma_track
            .iter()
            .map(|p| [p.iteration as f64, p.measured])
            .collect();
        if let Some(w) = crate::analysis::text::flag_words(&s.region_stats) {
            cols[0].colored_label(
                Color32::from_rgb(255, 140, 60),
                format!("(!) {w}: measured sigma may still be rising"),
            );
        }
        if s.sigma_track.len() < 2 {
            cols[0].small(WAITING);
        } else {
            Plot::new("sigma_iter")
                .height(150.0)
                .legend(Legend::default())
                .x_axis_label("iteration")
                .y_axis_label("relative sigma (1 iteration)")
                .show(&mut cols[0], |p| {
                    p.line(Line::new("predicted", a).color(PREDICTED));
                    p.line(Line::new("measured", b).color(MEASURED));
                });
        }
        cols[1].label("Efficiency landscape log10 J(NF, NB) (lower is better)");
        landscape(&mut cols[1], s);
        cols[1].label("Seconds per iteration by phase");
        let phase = |f: fn(&crate::render::IterationStats) -> f64| -> PlotPoints {
            s.history
                .iter()
                .map(|h| [h.iteration as f64, f(h)])
                .collect()
        };
        Plot::new("phases")
            .height(150.0)
            .legend(Legend::default())
            .x_axis_label("iteration")
            .y_axis_label("seconds")
            .show(&mut cols[1], |p| {
                p.line(Line::new("light", phase(|h| h.seconds.light)));
                p.line(Line::new("build", phase(|h| h.seconds.build)));
                p.line(Line::new("camera", phase(|h| h.seconds.camera)));
                p.line(Line::new("merge", phase(|h| h.seconds.merge)));
                p.line(Line::new("total", phase(|h| h.seconds.total)));
            });
    });
}

/// The efficiency landscape log10 J(NF, NB) on a log grid around the current counts, from
/// exactly the region sums and timing model the suggestion used, with the suggestion's
/// search box and the grid's best cell inside it.
pub struct Landscape {
    pub cols: usize,
    pub rows: usize,
    /// log10 NF and log10 NB of the grid's corners.
    pub lf: [f64; 2],
    pub lb: [f64; 2],
    /// Row-major (row = NB), log10 J.
    pub vals: Vec<f64>,
    /// The search box, log10 [NF lo, NF hi, NB lo, NB hi].
    pub bbox: [f64; 4],
    /// The best cell centre inside the box (log10 NF, log10 NB).
    pub marker: [f64; 2],
}

pub fn landscape_grid(
    m: &TimingModel,
    g: &Suggestion,
    nf0: f64,
    nb0: f64,
    pixels: usize,
) -> Landscape {
    let (cols, rows) = (32, 32);
    let b = &g.bounds;
    let lf = [
        (nf0.min(b.nf_min as f64) / 4.0).max(2.0).log10(),
        (nf0.max(b.nf_max as f64) * 4.0).log10(),
    ];
    let lb = [
        (nb0.min(b.nb_min as f64) / 4.0).max(1.0).log10(),
        (nb0.max(b.nb_max as f64) * 4.0).log10(),
    ];
    let bbox = [
        (b.nf_min as f64).log10(),
        (b.nf_max as f64).log10(),
        (b.nb_min as f64).log10(),
        (b.nb_max as f64).log10(),
    ];
    let mut vals = Vec::with_capacity(cols * rows);
    let mut best = (f64::INFINITY, [nf0.log10(), nb0.log10()]);
    for r in 0..rows {
        let y = lb[0] + (lb[1] - lb[0]) * (r as f64 + 0.5) / rows as f64;
        for c in 0..cols {
            let x = lf[0] + (lf[1] - lf[0]) * (c as f64 + 0.5) / cols as f64;
            let j = crate::analysis::optimise::j_uniform(
                m,
                &g.sums,
                pixels,
                10f64.powf(x),
                10f64.powf(y),
            )
            .max(1e-300)
            .log10();
            vals.push(j);
            let inside = x >= bbox[0] && x <= bbox[1] && y >= bbox[2] && y <= bbox[3];
            if inside && j < best.0 {
                best = (j, [x, y]);
            }
        }
    }
    Landscape {
        cols,
        rows,
        lf,
        lb,
        vals,
        bbox,
        marker: best.1,
    }
}

fn landscape(ui: &mut egui::Ui, s: &Snapshot) {
    let (Some(m), Some(g)) = (&s.model, &s.suggestion) else {
        ui.small("(needs the timing model and a suggestion)");
        return;
    };
    let (nf0, nb0) = (s.settings.nf as f64, s.settings.nb as f64);
    let ls = landscape_grid(m, g, nf0, nb0, s.image.len());
    let (cols, rows, vals) = (ls.cols, ls.rows, ls.vals.clone());
    let (lf0, lb0) = (ls.lf[0], ls.lb[0]);
    let (dx, dy) = (
        (ls.lf[1] - lf0) / cols as f64,
        (ls.lb[1] - lb0) / rows as f64,
    );
    let bb = ls.bbox;
    Plot::new("landscape")
        .height(170.0)
        .legend(Legend::default())
        .x_axis_label("log10 NF")
        .y_axis_label("log10 NB")
        .show(ui, |p| {
            p.heatmap(
                Heatmap::new(vals, cols)
                    .at(PlotPoint::new(lf0, lb0))
                    .tile_size(dx as f32, dy as f32)
                    .show_labels(false),
            );
            p.points(
                Points::new("current", vec![[nf0.log10(), nb0.log10()]])
                    .radius(5.0)
                    .color(Color32::WHITE),
            );
            p.line(
                Line::new(
                    "search box (2x)",
                    vec![
                        [bb[0], bb[2]],
                        [bb[1], bb[2]],
                        [bb[1], bb[3]],
                        [bb[0], bb[3]],
                        [bb[0], bb[2]],
                    ],
                )
                .color(Color32::WHITE),
            );
            p.points(
                Points::new("best in box", vec![ls.marker])
                    .radius(5.0)
                    .color(Color32::RED),
            );
        });
}
