//! The side panel's suggestions: the counts (uniform and per pixel) with `Apply`, and the
//! radius section, "Choose the radius" for a budget of seconds (the radius stage of `suggest
//! --budget`), each radius's predicted error after it, and what Apply then does.

use super::app::App;
use super::panels::fmt_secs;
use super::worker::{self, Command, Snapshot};
use eframe::egui;

impl App {
    pub(super) fn suggestions(&mut self, ui: &mut egui::Ui, snap: &Snapshot) {
        ui.horizontal(|ui| {
            ui.label("Suggestions");
            ui.small(format!("(updated {:.0} s ago)", snap.analysis_age));
        });
        let Some(g) = &snap.suggestion else {
            ui.small("(after a few iterations with NB >= 2)");
            return;
        };
        egui::Grid::new("suggest").num_columns(3).show(ui, |ui| {
            ui.label("");
            ui.label("NF");
            ui.label("NB");
            ui.end_row();
            ui.label("current");
            ui.label(snap.settings.nf.to_string());
            ui.label(if snap.settings.nb_map.is_some() {
                "map".to_string()
            } else {
                snap.settings.nb.to_string()
            });
            ui.end_row();
            ui.label("uniform");
            ui.label(g.nf.to_string());
            ui.label(g.nb.to_string());
            ui.end_row();
            if let Some(p) = &g.per_pixel {
                ui.label("per pixel");
                ui.label(p.nf.to_string());
                ui.label(format!("{:.1} (mean)", p.nb_mean));
                ui.end_row();
            }
        });
        ui.label(format!(
            "predicted speed-up: {:.2}x uniform{}{}",
            g.predicted_speedup,
            g.predicted_speedup_range
                .map_or(String::new(), |r| format!(" [{:.2}, {:.2}]", r[0], r[1])),
            g.per_pixel.as_ref().map_or(String::new(), |p| format!(
                ", {:.2}x per pixel",
                p.predicted_speedup
            ))
        ));
        ui.label(g.recommendation());
        if let Some(p) = &g.per_pixel {
            ui.label(if p.recommended {
                format!(
                    "per-pixel map: at least {:.2}x over uniform",
                    p.guaranteed_over_uniform
                )
            } else {
                format!(
                    "uniform counts suffice here (the map: at least {:.2}x over them)",
                    p.guaranteed_over_uniform
                )
            });
        }
        ui.label(format!(
            "within 10% of best: NF {}–{}, NB {}–{}",
            g.nf_range[0], g.nf_range[1], g.nb_range[0], g.nb_range[1]
        ));
        if g.at_trust_edge {
            ui.small("At the edge of the range the timing model is trusted in (2x): apply, then look again.");
        }
        ui.horizontal(|ui| {
            let l = ui.label("target rms");
            let mut t = self.target_rms;
            if ui
                .add(
                    egui::DragValue::new(&mut t)
                        .range(1e-4..=1.0)
                        .speed(0.001)
                        .max_decimals(4)
                        .update_while_editing(false),
                )
                .labelled_by(l.id)
                .changed()
            {
                self.target_rms = t;
                self.push(Command::Target(t));
            }
        });
        ui.label(format!(
            "time to target: {} now, {} suggested{}",
            fmt_secs(g.seconds_to_target_current),
            fmt_secs(g.seconds_to_target_suggested),
            crate::analysis::text::flag_words(&snap.region_stats)
                .map_or(String::new(), |w| format!(" ({w}: may still rise)"))
        ));
        ui.horizontal(|ui| {
            let hover = match snap.radius_choice.as_deref() {
                Some(d) if d.recommended => {
                    "Render from now on at the chosen radius and its NF and NB (below)"
                }
                _ => "Render from now on at the suggested uniform NF and NB",
            };
            if ui.button("Apply").on_hover_text(hover).clicked() {
                self.push(Command::ApplySuggestion {
                    per_pixel: false,
                    radius: snap
                        .radius_choice
                        .as_deref()
                        .filter(|d| d.recommended)
                        .map(|d| d.radius),
                });
            }
            if g.per_pixel.is_some()
                && ui
                    .button("Apply per-pixel NB")
                    .on_hover_text("Render from now on with the suggested NF and per-pixel NB map")
                    .clicked()
            {
                self.push(Command::ApplySuggestion {
                    per_pixel: true,
                    radius: None,
                });
            }
        });
    }

    pub(super) fn radius_panel(&mut self, ui: &mut egui::Ui, snap: &Snapshot) {
        ui.horizontal(|ui| {
            let l = ui.label("radius for");
            ui.add(
                egui::DragValue::new(&mut self.radius_budget)
                    .range(1.0..=86400.0)
                    .speed(1.0)
                    .suffix(" s")
                    .update_while_editing(false),
            )
            .labelled_by(l.id)
            .on_hover_text("The seconds the render will run: the radius with the least error (variance + bias²) after them is chosen");
            // (while the pilots run, the worker says so in the status line)
            let busy = self.status.starts_with("choosing the radius");
            if ui
                .add_enabled(
                    snap.iteration >= 2 && !busy,
                    egui::Button::new("Choose the radius"),
                )
                .on_hover_text(
                    "A pilot at 0.5, 0.71, 1.41 and 2 times the radius and at the radius itself, \
                     each 5% of the budget or 48 iterations (the render waits meanwhile), as \
                     `suggest --budget` runs them; the bias is estimated from the nested radii and \
                     the steps between the pilots",
                )
                .clicked()
            {
                self.push(Command::ChooseRadius(self.radius_budget));
            }
        });
        let Some(d) = &snap.radius_choice else {
            return;
        };
        egui::Grid::new("radius_choice")
            .num_columns(6)
            .striped(true)
            .show(ui, |ui| {
                for h in ["radius", "NF", "NB", "error", "bias²", ""] {
                    ui.label(h);
                }
                ui.end_row();
                for (i, p) in d.points.iter().enumerate() {
                    ui.label(format!("x{}", p.factor));
                    ui.label(p.nf.to_string());
                    ui.label(p.nb.to_string());
                    ui.label(format!("{:.2e}", p.error_at_budget));
                    ui.label(match (p.bias2.value, p.bias_reliable) {
                        (Some(b), true) => format!("{b:.1e}"),
                        (Some(b), false) => format!("≥ {b:.1e}"),
                        (None, _) => "-".into(),
                    });
                    ui.label(if i == d.chosen { "chosen" } else { "" });
                    ui.end_row();
                }
            });
        ui.label(worker::choice_line(d));
        if d.recommended
            && ui
                .button("Apply the radius")
                .on_hover_text("Render from now on at this radius and its counts (a restart); Apply above does the same")
                .clicked()
        {
            self.push(Command::ApplySuggestion {
                per_pixel: false,
                radius: Some(d.radius),
            });
        }
    }
}
