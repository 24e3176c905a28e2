//! The side panel's radius section: "Choose the radius" for a budget of seconds (the radius
//! stage of `suggest --budget`), each radius's predicted error after it, and what Apply then
//! does.

use super::app::App;
use super::worker::{self, Command, Snapshot};
use eframe::egui;

impl App {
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
            if ui
                .add_enabled(snap.iteration >= 2, egui::Button::new("Choose the radius"))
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
        if d.recommended {
            ui.small("Apply renders at this radius and these counts from now on (a restart).");
        }
    }
}
