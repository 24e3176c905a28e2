//! The side panel (scene, counts, goal, suggestions, region table), the status bar and the
//! pixel probe.

use super::app::{App, Intent};
use super::worker::{self, Command, Snapshot};
use crate::noise::{Est, Estimator};
use eframe::egui::{self, Color32};
use std::path::PathBuf;

impl App {
    pub(super) fn controls(&mut self, ui: &mut egui::Ui) {
        // Long: the side panel drawn top to bottom in egui's immediate mode; its sections share
        // the settings being edited and the commit rule of `edit`, which must see every field
        // of the frame.
        ui.heading("bdpm");
        ui.label("Bidirectional photon mapping: where the noise comes from.");
        ui.separator();
        ui.label("Scene");
        ui.horizontal(|ui| {
            let l = ui.label("file");
            let field = ui
                .add(
                    egui::TextEdit::singleline(&mut self.scene_path)
                        .desired_width(150.0)
                        .hint_text("path/to/scene.toml"),
                )
                .labelled_by(l.id)
                .on_hover_text("A scene file, or embedded:default / embedded:paper_cornell");
            // Escape gives the field back what it held before the edit.
            if field.gained_focus() {
                self.scene_path_before = Some(self.scene_path.clone());
            }
            if field.lost_focus() {
                if ui.input(|i| i.key_pressed(egui::Key::Escape)) {
                    if let Some(p) = self.scene_path_before.take() {
                        self.scene_path = p;
                    }
                } else if ui.input(|i| i.key_pressed(egui::Key::Enter)) {
                    self.push(Command::LoadScene(self.scene_path.clone()));
                }
            }
            if ui
                .button("Load")
                .on_hover_text("Load the scene file named in the field (Enter does the same)")
                .clicked()
            {
                self.push(Command::LoadScene(self.scene_path.clone()));
            }
        });
        ui.horizontal(|ui| {
            if ui
                .button("Open…")
                .on_hover_text("Browse folders for a scene file (.toml)")
                .clicked()
            {
                self.browser = Some(std::env::current_dir().unwrap_or_else(|_| PathBuf::from(".")));
            }
            if ui
                .button("Default scene")
                .on_hover_text("The scene compiled into the program")
                .clicked()
            {
                self.scene_path = "embedded:default".into();
                self.push(Command::LoadScene(self.scene_path.clone()));
            }
            let l = ui.label("scenes");
            egui::ComboBox::from_id_salt("scenes")
                .selected_text("assets/...")
                .show_ui(ui, |ui| {
                    for f in asset_scenes() {
                        if ui.selectable_label(false, &f).clicked() {
                            self.scene_path = f.clone();
                            self.push(Command::LoadScene(f));
                        }
                    }
                })
                .response
                .labelled_by(l.id);
        });
        let Some(snap) = self.snapshot.clone() else {
            ui.label("waiting for the first iteration ...");
            return;
        };
        // An edit applied and now running is no longer pending.
        if self.edit.as_ref() == Some(&snap.settings) {
            self.edit = None;
        }
        let mut s = self.edit.clone().unwrap_or_else(|| snap.settings.clone());
        // Whether a field is being typed in or dragged (hold), and whether one was just
        // committed (Enter, focus lost, drag ended) or a switch flipped (apply).
        let (active, commit) = (std::cell::Cell::new(false), std::cell::Cell::new(false));
        let track = |r: &egui::Response| {
            active.set(active.get() || r.dragged() || r.has_focus());
            commit.set(commit.get() || r.drag_stopped() || r.lost_focus());
        };
        ui.separator();
        ui.label("Ray counts (per iteration)");
        egui::Grid::new("counts").num_columns(2).show(ui, |ui| {
            let l = ui.label("NF light paths");
            let sp = s.nf as f64 * 0.01;
            let r = ui
                .add(
                    egui::DragValue::new(&mut s.nf)
                        .speed(sp)
                        .update_while_editing(false),
                )
                .labelled_by(l.id)
                .on_hover_text(
                    "Light paths (photon paths) per iteration; drag, or type and press Enter",
                );
            track(&r);
            ui.end_row();
            let l = ui.label("NB camera paths");
            let mut nb = s.nb;
            let r = ui
                .add(egui::DragValue::new(&mut nb).update_while_editing(false))
                .labelled_by(l.id)
                .on_hover_text("Camera paths per pixel per iteration (replaces a per-pixel map)");
            track(&r);
            if r.changed() {
                s.nb = nb;
                s.nb_map = None;
            }
            ui.end_row();
            let l = ui.label("radius");
            let sp = s.radius as f64 * 0.01;
            let r = ui
                .add(
                    egui::DragValue::new(&mut s.radius)
                        .speed(sp)
                        .max_decimals(6)
                        .update_while_editing(false),
                )
                .labelled_by(l.id)
                .on_hover_text("Merge radius in scene units; a change starts the render again");
            track(&r);
            ui.end_row();
            let l = ui.label("diffuse depth");
            let r = ui
                .add(egui::DragValue::new(&mut s.diffuse_depth).update_while_editing(false))
                .labelled_by(l.id)
                .on_hover_text(
                    "Diffuse bounces of a camera path: merges at its first D + 1 diffuse vertices",
                );
            track(&r);
            ui.end_row();
            let l = ui.label("seed");
            let r = ui
                .add(egui::DragValue::new(&mut s.seed).update_while_editing(false))
                .labelled_by(l.id)
                .on_hover_text("Random seed: the same seed gives the same image");
            track(&r);
            ui.end_row();
            let l = ui.label("components");
            let mut thin = s.schedule == crate::render::Schedule::Thinned;
            if ui
                .checkbox(&mut thin, "thinned after 32 iterations")
                .labelled_by(l.id)
                .on_hover_text(
                    "Gather the noise components every iteration for 32, then one round of 16 \
                     iterations in 8 (an eighth of their cost); off: every iteration",
                )
                .changed()
            {
                commit.set(true);
                s.schedule = if thin {
                    crate::render::Schedule::Thinned
                } else {
                    crate::render::Schedule::Every
                };
            }
            ui.end_row();
            ui.label("estimator");
            ui.horizontal(|ui| {
                let a = ui
                    .radio_value(&mut s.estimator, Estimator::U, "U-statistic")
                    .on_hover_text("All-pairs estimators of B and F (never noisier)");
                let b = ui
                    .radio_value(&mut s.estimator, Estimator::Split, "split")
                    .on_hover_text("The paper's odd/even split estimators");
                if a.changed() || b.changed() {
                    commit.set(true);
                }
            });
            ui.end_row();
        });
        if s.nb_map.is_some() {
            ui.label(format!("per-pixel NB map in use (mean {:.1})", s.mean_nb()));
        }
        ui.small("Changing NF or NB keeps the accumulated moments (they do not depend on the counts) and recomputes the terms for the new counts; the measured variance restarts. Radius, depth, max length or seed reset everything.");
        if let Some(e) = &self.edit_error {
            ui.colored_label(ui.visuals().error_fg_color, e);
        }
        if s == snap.settings {
            self.edit = None;
            self.edit_error = None;
        } else if active.get() && !commit.get() {
            // Still typing or dragging: nothing applies yet.
            self.edit = Some(s);
        } else if commit.get() || self.edit.as_ref() != Some(&s) {
            match check_settings(&s) {
                Ok(()) => {
                    self.edit_error = None;
                    self.push(Command::Settings(s.clone()));
                }
                Err(e) => self.edit_error = Some(e),
            }
            self.edit = Some(s);
        }
        ui.horizontal(|ui| {
            if snap.paused {
                if ui
                    .button("Resume (Space)")
                    .on_hover_text("Resume rendering (Space)")
                    .clicked()
                {
                    self.push(Command::Resume);
                }
            } else if ui
                .button("Pause (Space)")
                .on_hover_text("Pause rendering (Space); the image and statistics stay")
                .clicked()
            {
                self.push(Command::Pause);
            }
            if ui
                .button("Reset")
                .on_hover_text("Forget everything accumulated and start again (R)")
                .clicked()
            {
                self.push(Command::Reset);
            }
        });
        ui.horizontal(|ui| {
            let l = ui.label("stop at");
            let kinds = ["never", "iterations", "seconds", "rms"];
            egui::ComboBox::from_id_salt("goal")
                .selected_text(kinds[self.goal_kind])
                .show_ui(ui, |ui| {
                    for (k, name) in kinds.iter().enumerate() {
                        ui.selectable_value(&mut self.goal_kind, k, *name);
                    }
                })
                .response
                .labelled_by(l.id)
                .on_hover_text(
                    "Render until this many iterations or seconds, or until the region's \
                     relative rms of the image falls to a target (only with every term \
                     reliable); then pause",
                );
            if self.goal_kind > 0 {
                let l = ui.label("value");
                ui.add(
                    egui::DragValue::new(&mut self.goal_value)
                        .range(1e-4..=1e9)
                        .max_decimals(4)
                        .update_while_editing(false),
                )
                .labelled_by(l.id);
            }
            if ui
                .button("Go")
                .on_hover_text("Start (or restart) counting towards the goal")
                .clicked()
            {
                let v = self.goal_value;
                self.push(Command::Goal(match self.goal_kind {
                    1 => worker::Goal::Iterations(v.max(1.0) as u64),
                    2 => worker::Goal::Seconds(v),
                    3 => worker::Goal::Rms(v),
                    _ => worker::Goal::None,
                }));
            }
        });
        // Saving and the charts first: they stay in view on a small window.
        ui.horizontal(|ui| {
            if ui
                .button("Save EXR (Ctrl+S)")
                .on_hover_text("Save the image and every noise layer as an EXR (Ctrl+S)")
                .clicked()
            {
                self.pending.push(Intent::SaveExr);
            }
            if ui
                .button("Save PNG")
                .on_hover_text("Save the current view as a PNG (Ctrl+P)")
                .clicked()
            {
                self.pending.push(Intent::SavePng);
            }
        });
        ui.horizontal(|ui| {
            ui.checkbox(&mut self.show_charts, "Charts (C)")
                .on_hover_text("Show the charts: rms against time, sigma per iteration, the efficiency landscape, phase times (C)");
            ui.checkbox(&mut self.show_help, "Help (H)")
                .on_hover_text("How to read the maps, and every shortcut (H or F1)");
        });
        ui.separator();
        self.reference_controls(ui, &snap);
        ui.separator();
        self.suggestions(ui, &snap);
        self.radius_panel(ui, &snap);
        ui.separator();
        region_table(ui, &snap);
    }

    /// Image A: load a reference EXR or pin the render; flip, side by side; the error.
    fn reference_controls(&mut self, ui: &mut egui::Ui, snap: &Snapshot) {
        ui.label("Reference (image A)");
        ui.horizontal(|ui| {
            let l = ui.label("EXR");
            let field = ui
                .add(
                    egui::TextEdit::singleline(&mut self.reference_path)
                        .desired_width(150.0)
                        .hint_text("reference.exr"),
                )
                .labelled_by(l.id)
                .on_hover_text(
                    "An RGB EXR of the image's size: a long render of bdpm or of another \
                     renderer, or an earlier `bdpm render --out`",
                );
            let enter = field.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter));
            if ui
                .button("Load reference...")
                .on_hover_text("Load the EXR named in the field as image A (Enter does the same)")
                .clicked()
                || enter
            {
                let p = PathBuf::from(self.reference_path.trim());
                let p = if p.is_relative() {
                    self.exr_dir.join(p)
                } else {
                    p
                };
                self.push(Command::LoadReference(p));
            }
        });
        ui.horizontal(|ui| {
            if ui
                .button("Pin as A (P)")
                .on_hover_text("The current mean image becomes A: change a setting and compare the new run against it (P)")
                .clicked()
            {
                self.push(Command::PinReference);
            }
            let has_a = snap.reference.is_some();
            ui.add_enabled_ui(has_a, |ui| {
                ui.checkbox(&mut self.show_a, "Show A (A)")
                    .on_hover_text("Flip the image view between A and the live render B (key A)");
                ui.checkbox(&mut self.side_by_side, "Side by side (B)")
                    .on_hover_text("A on the left, the live render B on the right (key B)");
                if ui.button("Clear").on_hover_text("Forget image A").clicked() {
                    self.push(Command::ClearReference);
                    self.show_a = false;
                }
            });
        });
        let Some(a) = &snap.reference else {
            ui.small("no image A");
            return;
        };
        ui.small(format!("A: {}", a.name));
        let g = snap.region;
        let (mut la, mut lb, mut n) = (0.0, 0.0, 0usize);
        for y in g[1]..g[3] {
            for x in g[0]..g[2] {
                let p = (y * snap.width + x) as usize;
                la += a.data.y[p];
                lb += snap.noise.get(p).l;
                n += 1;
            }
        }
        let n = n.max(1) as f64;
        ui.label(format!(
            "region mean L: A {:.5}, B {:.5} (B/A {:.4})",
            la / n,
            lb / n,
            lb / la.max(f64::MIN_POSITIVE)
        ));
        if let Some(e) = &snap.reference_error {
            ui.label(crate::analysis::text::reference_line(e).trim_end());
            if let Some(v) = e.verdict() {
                ui.colored_label(Color32::from_rgb(255, 200, 90), v);
            }
        }
    }

    pub(super) fn status_bar(&self, ui: &mut egui::Ui) {
        ui.horizontal(|ui| {
            // A scene loading in the worker (seconds for a large mesh): its phase, redrawn
            // while it lasts.
            if let Some(p) = crate::scene::progress::current() {
                ui.colored_label(Color32::from_rgb(120, 200, 255), format!("loading: {p}"));
                ui.separator();
                ui.ctx()
                    .request_repaint_after(std::time::Duration::from_millis(200));
            }
            if let Some(s) = &self.snapshot {
                let last = s.history.last();
                let spi = last.map_or(0.0, |h| h.seconds.total);
                let paths = last.map_or(0, |h| h.counts.camera_paths);
                let spp = s.samples_per_pixel;
                ui.label(format!(
                    "{} | iteration {} | {:.0} samples/pixel | {:.1} s | {:.3} s/it | {:.2} M camera paths/s | {:.2} M photons | ~{:.0} MB{}",
                    s.scene,
                    s.iteration,
                    spp,
                    s.elapsed,
                    spi,
                    paths as f64 / spi.max(1e-9) / 1e6,
                    last.map_or(0, |h| h.counts.photons) as f64 / 1e6,
                    s.memory_bytes as f64 / 1e6,
                    if s.paused { " | paused" } else { "" }
                ));
                if let Some((n, w)) = s.kept {
                    ui.separator();
                    ui.label(format!("image: the {n} iterations before the last count change kept, weight {w:.2}"))
                        .on_hover_text("Every iteration at this radius is an unbiased sample of the same image; \
                                        those at the earlier counts are combined with the later ones by the \
                                        weights the noise law gives them, as `suggest --then-render` does.");
                }
                let g = &s.goal;
                if let Some(what) = &g.reached {
                    ui.separator();
                    ui.colored_label(
                        Color32::from_rgb(120, 220, 120),
                        format!("goal reached: {what} (paused)"),
                    );
                } else if g.goal != worker::Goal::None {
                    ui.separator();
                    ui.label(format!(
                        "goal {:.0}%{}{}",
                        100.0 * g.progress.unwrap_or(0.0),
                        g.eta
                            .map_or(String::new(), |e| format!(", ETA {}", fmt_secs(e))),
                        if g.held {
                            format!(
                                " (rms reached, but {}: not called reached)",
                                crate::analysis::text::flag_words(&s.region_stats)
                                    .unwrap_or_else(|| "a term is flagged".into())
                            )
                        } else {
                            String::new()
                        }
                    ));
                }
            } else {
                ui.label("starting ...");
            }
            if !self.status.is_empty() {
                ui.separator();
                ui.label(&self.status);
            }
        });
    }
}

pub(super) fn fmt_secs(s: f64) -> String {
    if !s.is_finite() {
        "-".into()
    } else if s < 120.0 {
        format!("{s:.1} s")
    } else if s < 7200.0 {
        format!("{:.1} min", s / 60.0)
    } else {
        format!("{:.1} h", s / 3600.0)
    }
}

/// The tail shape of an estimate, and a warning where it is unreliable.
fn tail_cell(ui: &mut egui::Ui, e: &Est) {
    match (e.khat, e.reliable) {
        (Some(k), true) => {
            ui.label(format!("k {k:.2}"));
        }
        (Some(k), false) => {
            ui.colored_label(Color32::from_rgb(255, 140, 60), format!("(!) k {k:.2}"))
                .on_hover_text(
                    "Heavy tail: a few paths dominate this estimate, and its error bar \
                     understates the error. Run longer, lower the light, or change D.",
                );
        }
        (None, true) => {
            ui.label("");
        }
        (None, false) => {
            ui.label("k ?")
                .on_hover_text("Not yet diagnosable: too few draws.");
        }
    }
}

fn region_table(ui: &mut egui::Ui, s: &Snapshot) {
    let r = &s.region_stats;
    let g = s.region;
    ui.label(format!(
        "Region [{}, {}) x [{}, {}) — drag on the image; double-click resets",
        g[0], g[2], g[1], g[3]
    ));
    egui::Grid::new("region")
        .num_columns(3)
        .striped(true)
        .show(ui, |ui| {
            for (k, (name, e)) in [
                ("interaction", &r.term_interaction),
                ("camera", &r.term_camera),
                ("light", &r.term_light),
                ("predicted rms", &r.sigma_predicted),
                ("measured rms", &r.sigma_measured),
                ("L", &r.l),
            ]
            .into_iter()
            .enumerate()
            {
                ui.label(name);
                match crate::analysis::text::vanished_term(k, s.settings.nf, s.settings.mean_nb()) {
                    Some(t) => {
                        ui.label(t);
                        ui.label("");
                    }
                    None => {
                        ui.label(e.fmt_value());
                        tail_cell(ui, e);
                    }
                }
                ui.end_row();
            }
        });
    ui.small("relative noise of one iteration, as in the paper's Fig. 3; ± one jackknife standard error; k: tail shape");
    if let Some(e) = &s.error_estimate {
        ui.label(format!("Without a reference: {}", e.line()))
            .on_hover_text("The image's relative MSE over the region: its variance and the merges' bias, estimated from the nested radii r/√2 and r/2 (docs/noise-model.md §8)");
        ui.label(e.advice());
    }
    if let Some(w) = crate::analysis::text::flag_words(r) {
        ui.colored_label(
            Color32::from_rgb(255, 140, 60),
            format!("(!) {w}: the measured sigma and the time to target may still rise."),
        );
    }
}

fn asset_scenes() -> Vec<String> {
    // The scenes compiled into the binary, wherever the viewer runs; then files nearby.
    let mut v: Vec<String> = crate::scene::EMBEDDED
        .iter()
        .filter_map(|(n, _)| n.strip_suffix(".toml"))
        .map(|n| format!("embedded:{n}"))
        .collect();
    for dir in ["assets", "."] {
        if let Ok(rd) = std::fs::read_dir(dir) {
            let mut found: Vec<String> = rd
                .filter_map(|e| e.ok())
                .map(|e| e.path())
                .filter(|p| {
                    p.extension().is_some_and(|x| x == "toml")
                        && p.file_name().is_some_and(|n| n != "Cargo.toml")
                })
                .map(|p| p.to_string_lossy().to_string())
                .collect();
            found.sort();
            v.extend(found);
        }
    }
    v
}

/// The side panel's settings as typed, checked before they apply: a value out of range is
/// refused with the reason, never clamped to one the user did not type.
pub fn check_settings(s: &crate::render::Settings) -> Result<(), String> {
    if !(2..=20_000_000).contains(&s.nf) {
        return Err(format!("NF {} refused: between 2 and 20000000", s.nf));
    }
    if !(1..=4096).contains(&s.nb) {
        return Err(format!("NB {} refused: between 1 and 4096", s.nb));
    }
    if !(s.radius.is_finite() && (1e-6..=1e3).contains(&s.radius)) {
        return Err(format!(
            "radius {} refused: between 0.000001 and 1000",
            s.radius
        ));
    }
    if s.diffuse_depth > 9 {
        return Err(format!(
            "diffuse depth {} refused: between 0 and 9",
            s.diffuse_depth
        ));
    }
    Ok(())
}
