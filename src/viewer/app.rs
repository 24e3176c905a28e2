//! The viewer: panels emit intents, `App::apply` turns them into worker commands; the image
//! view derives its texture from the latest snapshot only when the snapshot or the view
//! changes. The UI never waits on the worker.

use super::views::{self, ColourBar, ToneMap, ViewMode};
use super::worker::{self, Command, Snapshot, WorkerHandle};
use crate::noise::{Est, Estimator};
use crate::plan::Suggestion;
use crate::render::Settings;
use crate::timing::TimingModel;
use eframe::egui::{self, Color32, Pos2, Rect, Sense, Vec2};
use egui_plot::{Heatmap, Legend, Line, Plot, PlotPoint, PlotPoints, Points};
use std::path::PathBuf;
use std::sync::Arc;

/// What a panel asks for; applied in one place.
#[derive(Debug, Clone)]
pub enum Intent {
    Settings(Settings),
    LoadScene(String),
    Pause,
    Resume,
    Reset,
    Region([u32; 4]),
    Apply { per_pixel: bool },
    SaveExr,
    SavePng,
    Target(f64),
    Goal(worker::Goal),
}

pub struct App {
    pub worker: WorkerHandle,
    pub snapshot: Option<Arc<Snapshot>>,
    texture: Option<egui::TextureHandle>,
    texture_key: (u64, ViewMode, u32, ToneMap),
    pub rgba: Vec<u8>,
    pub bar: Option<ColourBar>,
    pub component_scale: f32,
    pub mode: ViewMode,
    pub exposure: f32,
    pub tone: ToneMap,
    /// Zoom (screen pixels per image pixel); None: fit.
    pub zoom: Option<f32>,
    pan: Vec2,
    drag_start: Option<Pos2>,
    pub region_drag: Option<(Pos2, Pos2)>,
    pub scene_path: String,
    /// The scene field's text when its edit began (Escape restores it).
    scene_path_before: Option<String>,
    pub target_rms: f64,
    pub show_charts: bool,
    pub show_help: bool,
    /// The goal being edited: kind (never, iterations, seconds, rms) and value.
    pub goal_kind: usize,
    pub goal_value: f64,
    pub status: String,
    pub error: Option<String>,
    pub exr_dir: PathBuf,
    pending: Vec<Intent>,
    /// The scene file browser: open, and the folder it shows.
    pub browser: Option<PathBuf>,
    /// Image rectangle on screen at the last frame (for tests and the probe).
    pub image_rect: Option<Rect>,
}

/// What the viewer remembers between runs (eframe's storage, as JSON).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Prefs {
    pub scene: String,
    pub mode: usize,
    pub exposure: f32,
    pub tone: usize,
    pub show_charts: bool,
    pub exr_dir: PathBuf,
    pub target_rms: f64,
}

const TONES: [ToneMap; 3] = [ToneMap::Filmic, ToneMap::Reinhard, ToneMap::Clamp];

impl Prefs {
    /// The key under which they are stored.
    pub const KEY: &'static str = "bdpm.prefs";
    pub fn from_json(s: &str) -> Option<Prefs> {
        serde_json::from_str(s).ok()
    }
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }
}

impl App {
    /// What to remember of this viewer.
    pub fn prefs(&self) -> Prefs {
        Prefs {
            scene: self.scene_path.clone(),
            mode: self.mode.key(),
            exposure: self.exposure,
            tone: TONES.iter().position(|t| *t == self.tone).unwrap_or(0),
            show_charts: self.show_charts,
            exr_dir: self.exr_dir.clone(),
            target_rms: self.target_rms,
        }
    }

    /// Take back what an earlier run remembered (the scene is chosen before, in `run`).
    pub fn apply_prefs(&mut self, p: &Prefs) {
        self.mode = ViewMode::ALL
            .get(p.mode)
            .copied()
            .unwrap_or(ViewMode::Image);
        if p.exposure.is_finite() {
            self.exposure = p.exposure.clamp(-8.0, 8.0);
        }
        self.tone = TONES.get(p.tone).copied().unwrap_or(ToneMap::Filmic);
        self.show_charts = p.show_charts;
        if p.exr_dir.is_dir() {
            self.exr_dir = p.exr_dir.clone();
        }
        if p.target_rms.is_finite() && p.target_rms > 0.0 {
            self.target_rms = p.target_rms;
            self.pending.push(Intent::Target(p.target_rms));
        }
    }

    pub fn new(ctx: &egui::Context, scene: Option<String>) -> App {
        let repaint_ctx = ctx.clone();
        let (sc, err) = match scene
            .as_deref()
            .map(|s| crate::scene::open_scene(s, None, None))
        {
            None => (crate::scene::default_scene().ok(), None),
            Some(Ok(s)) => (Some(s), None),
            Some(Err(e)) => (crate::scene::default_scene().ok(), Some(format!("{e:#}"))),
        };
        let name = sc.as_ref().map(|s| s.name.clone()).unwrap_or_default();
        let worker = worker::spawn(sc.map(Arc::new), None, move || {
            repaint_ctx.request_repaint()
        });
        if let Some(e) = &err {
            if let Ok(mut s) = worker.shared.lock() {
                s.error = Some(e.clone());
            }
        }
        App {
            worker,
            snapshot: None,
            texture: None,
            texture_key: (u64::MAX, ViewMode::Image, 0, ToneMap::Filmic),
            rgba: Vec::new(),
            bar: None,
            component_scale: 0.0,
            mode: ViewMode::Image,
            exposure: 0.0,
            tone: ToneMap::Filmic,
            zoom: None,
            pan: Vec2::ZERO,
            drag_start: None,
            region_drag: None,
            scene_path: name,
            scene_path_before: None,
            target_rms: 0.01,
            show_charts: true,
            show_help: false,
            goal_kind: 0,
            goal_value: 100.0,
            status: String::new(),
            error: err,
            exr_dir: std::env::current_dir().unwrap_or_else(|_| PathBuf::from(".")),
            pending: Vec::new(),
            browser: None,
            image_rect: None,
        }
    }

    pub fn push(&mut self, i: Intent) {
        self.pending.push(i);
    }

    fn apply(&mut self) {
        for i in std::mem::take(&mut self.pending) {
            match i {
                Intent::Settings(s) => self.worker.send(Command::Settings(s)),
                Intent::LoadScene(p) => self.worker.send(Command::LoadScene(p)),
                Intent::Pause => self.worker.send(Command::Pause),
                Intent::Resume => self.worker.send(Command::Resume),
                Intent::Reset => self.worker.send(Command::Reset),
                Intent::Region(r) => self.worker.send(Command::Region(r)),
                Intent::Apply { per_pixel } => {
                    self.worker.send(Command::ApplySuggestion { per_pixel })
                }
                Intent::Target(t) => self.worker.send(Command::Target(t)),
                Intent::Goal(g) => self.worker.send(Command::Goal(g)),
                Intent::SaveExr => {
                    let n = self.snapshot.as_ref().map_or(0, |s| s.iteration);
                    let path = self.exr_dir.join(format!("bdpm-snapshot-{n:05}.exr"));
                    self.status = format!("saving {} ...", path.display());
                    self.worker.send(Command::SaveExr(path));
                }
                Intent::SavePng => {
                    if let Some(s) = &self.snapshot {
                        let path = self
                            .exr_dir
                            .join(format!("bdpm-view-{:05}.png", s.iteration));
                        let (w, h) = (s.width, s.height);
                        let rgb: Vec<u8> = self
                            .rgba
                            .chunks(4)
                            .flat_map(|c| [c[0], c[1], c[2]])
                            .collect();
                        let shared = self.worker.shared.clone();
                        self.status = format!("saving {} ...", path.display());
                        std::thread::spawn(move || {
                            let r = crate::figures::write_png(&path, w, h, &rgb);
                            if let Ok(mut sh) = shared.lock() {
                                match r {
                                    Ok(()) => {
                                        sh.message = Some(format!("saved {}", path.display()))
                                    }
                                    Err(e) => sh.error = Some(format!("{e:#}")),
                                }
                            }
                        });
                    }
                }
            }
        }
    }

    fn poll(&mut self) {
        if let Ok(mut sh) = self.worker.shared.lock() {
            if let Some(s) = &sh.latest {
                if self
                    .snapshot
                    .as_ref()
                    .is_none_or(|o| o.seq != s.seq || !Arc::ptr_eq(o, s))
                {
                    self.snapshot = Some(s.clone());
                }
            } else {
                self.snapshot = None;
            }
            if let Some(m) = sh.message.take() {
                self.status = m;
            }
            self.error = sh.error.clone();
        }
    }

    fn update_texture(&mut self, ctx: &egui::Context) {
        let Some(s) = &self.snapshot else { return };
        let key = (s.seq, self.mode, self.exposure.to_bits(), self.tone);
        if key == self.texture_key && self.texture.is_some() {
            return;
        }
        let (rgba, bar, scale) = views::render(s, self.mode, self.exposure, self.tone);
        let img =
            egui::ColorImage::from_rgba_unmultiplied([s.width as usize, s.height as usize], &rgba);
        match &mut self.texture {
            Some(t) => t.set(img, egui::TextureOptions::NEAREST),
            None => {
                self.texture =
                    Some(ctx.load_texture("bdpm-view", img, egui::TextureOptions::NEAREST))
            }
        }
        self.rgba = rgba;
        self.bar = bar;
        self.component_scale = scale;
        self.texture_key = key;
    }

    fn shortcuts(&mut self, ctx: &egui::Context) {
        let paused = self.snapshot.as_ref().is_some_and(|s| s.paused);
        let typing = ctx.egui_wants_keyboard_input();
        // Ctrl+S / Ctrl+P from the key events, with the modifiers each event carried (the
        // modifier state at frame time misses quick taps when frames are slow).
        let (save_exr, save_png) = ctx.input_mut(|i| {
            (
                i.consume_shortcut(&egui::KeyboardShortcut::new(
                    egui::Modifiers::COMMAND,
                    egui::Key::S,
                )),
                i.consume_shortcut(&egui::KeyboardShortcut::new(
                    egui::Modifiers::COMMAND,
                    egui::Key::P,
                )),
            )
        });
        if save_exr {
            self.pending.push(Intent::SaveExr);
        }
        if save_png {
            self.pending.push(Intent::SavePng);
        }
        ctx.input(|i| {
            if !i.modifiers.command && !typing {
                if i.key_pressed(egui::Key::Space) {
                    self.pending.push(if paused {
                        Intent::Resume
                    } else {
                        Intent::Pause
                    });
                }
                if i.key_pressed(egui::Key::R) {
                    self.pending.push(Intent::Reset);
                }
                if i.key_pressed(egui::Key::F) {
                    self.zoom = None;
                    self.pan = Vec2::ZERO;
                }
                // Shift+1: X11 delivers it as `!`, other platforms as 1 with shift.
                if (i.key_pressed(egui::Key::Num1) && i.modifiers.shift)
                    || i.key_pressed(egui::Key::Exclamationmark)
                {
                    self.zoom = Some(1.0);
                }
                if i.key_pressed(egui::Key::H) || i.key_pressed(egui::Key::F1) {
                    self.show_help = !self.show_help;
                }
                if i.key_pressed(egui::Key::C) {
                    self.show_charts = !self.show_charts;
                }
                let keys = [
                    egui::Key::Num0,
                    egui::Key::Num1,
                    egui::Key::Num2,
                    egui::Key::Num3,
                    egui::Key::Num4,
                    egui::Key::Num5,
                    egui::Key::Num6,
                    egui::Key::Num7,
                    egui::Key::Num8,
                    egui::Key::Num9,
                ];
                if !i.modifiers.shift {
                    for (k, key) in keys.iter().enumerate() {
                        if i.key_pressed(*key) {
                            self.mode = ViewMode::ALL[k];
                        }
                    }
                }
            }
        });
    }

    fn controls(&mut self, ui: &mut egui::Ui) {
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
                    self.pending
                        .push(Intent::LoadScene(self.scene_path.clone()));
                }
            }
            if ui
                .button("Load")
                .on_hover_text("Load the scene file named in the field (Enter does the same)")
                .clicked()
            {
                self.pending
                    .push(Intent::LoadScene(self.scene_path.clone()));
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
                self.pending
                    .push(Intent::LoadScene(self.scene_path.clone()));
            }
            let l = ui.label("scenes");
            egui::ComboBox::from_id_salt("scenes")
                .selected_text("assets/...")
                .show_ui(ui, |ui| {
                    for f in asset_scenes() {
                        if ui.selectable_label(false, &f).clicked() {
                            self.scene_path = f.clone();
                            self.pending.push(Intent::LoadScene(f));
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
        let mut s = snap.settings.clone();
        let before = s.clone();
        ui.separator();
        ui.label("Ray counts (per iteration)");
        egui::Grid::new("counts").num_columns(2).show(ui, |ui| {
            let l = ui.label("NF light paths");
            let sp = s.nf as f64 * 0.01;
            ui.add(
                egui::DragValue::new(&mut s.nf)
                    .range(2..=20_000_000)
                    .speed(sp),
            )
            .labelled_by(l.id)
            .on_hover_text("Light paths (photon paths) per iteration; drag or type");
            ui.end_row();
            let l = ui.label("NB camera paths");
            let mut nb = s.nb;
            if ui
                .add(egui::DragValue::new(&mut nb).range(1..=4096))
                .labelled_by(l.id)
                .on_hover_text("Camera paths per pixel per iteration (replaces a per-pixel map)")
                .changed()
            {
                s.nb = nb;
                s.nb_map = None;
            }
            ui.end_row();
            let l = ui.label("radius");
            let sp = s.radius as f64 * 0.01;
            ui.add(
                egui::DragValue::new(&mut s.radius)
                    .range(1e-6..=1e3)
                    .speed(sp)
                    .max_decimals(6),
            )
            .labelled_by(l.id)
            .on_hover_text("Merge radius in scene units; a change starts the render again");
            ui.end_row();
            let l = ui.label("diffuse depth");
            ui.add(egui::DragValue::new(&mut s.diffuse_depth).range(0..=9))
                .labelled_by(l.id)
                .on_hover_text(
                    "Diffuse bounces of a camera path: merges at its first D + 1 diffuse vertices",
                );
            ui.end_row();
            let l = ui.label("seed");
            ui.add(egui::DragValue::new(&mut s.seed))
                .labelled_by(l.id)
                .on_hover_text("Random seed: the same seed gives the same image");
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
                s.schedule = if thin {
                    crate::render::Schedule::Thinned
                } else {
                    crate::render::Schedule::Every
                };
            }
            ui.end_row();
            ui.label("estimator");
            ui.horizontal(|ui| {
                ui.radio_value(&mut s.estimator, Estimator::U, "U-statistic")
                    .on_hover_text("All-pairs estimators of B and F (never noisier)");
                ui.radio_value(&mut s.estimator, Estimator::Split, "split")
                    .on_hover_text("The paper's odd/even split estimators");
            });
            ui.end_row();
        });
        if s.nb_map.is_some() {
            ui.label(format!("per-pixel NB map in use (mean {:.1})", s.mean_nb()));
        }
        ui.small("Changing NF or NB keeps the accumulated moments (they do not depend on the counts) and recomputes the terms for the new counts; the measured variance restarts. Radius, depth, max length or seed reset everything.");
        if s != before {
            self.pending.push(Intent::Settings(s));
        }
        ui.horizontal(|ui| {
            if snap.paused {
                if ui
                    .button("Resume (Space)")
                    .on_hover_text("Resume rendering (Space)")
                    .clicked()
                {
                    self.pending.push(Intent::Resume);
                }
            } else if ui
                .button("Pause (Space)")
                .on_hover_text("Pause rendering (Space); the image and statistics stay")
                .clicked()
            {
                self.pending.push(Intent::Pause);
            }
            if ui
                .button("Reset")
                .on_hover_text("Forget everything accumulated and start again (R)")
                .clicked()
            {
                self.pending.push(Intent::Reset);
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
                        .max_decimals(4),
                )
                .labelled_by(l.id);
            }
            if ui
                .button("Go")
                .on_hover_text("Start (or restart) counting towards the goal")
                .clicked()
            {
                let v = self.goal_value;
                self.pending.push(Intent::Goal(match self.goal_kind {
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
        self.suggestions(ui, &snap);
        ui.separator();
        region_table(ui, &snap);
    }

    fn suggestions(&mut self, ui: &mut egui::Ui, snap: &Snapshot) {
        ui.label("Suggestions");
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
                        .max_decimals(4),
                )
                .labelled_by(l.id)
                .changed()
            {
                self.target_rms = t;
                self.pending.push(Intent::Target(t));
            }
        });
        ui.label(format!(
            "time to target: {} now, {} suggested{}",
            fmt_secs(g.seconds_to_target_current),
            fmt_secs(g.seconds_to_target_suggested),
            if g.reliable {
                ""
            } else {
                " (a heavy-tailed term: may still rise)"
            }
        ));
        ui.horizontal(|ui| {
            if ui
                .button("Apply")
                .on_hover_text("Render from now on at the suggested uniform NF and NB")
                .clicked()
            {
                self.pending.push(Intent::Apply { per_pixel: false });
            }
            if g.per_pixel.is_some()
                && ui
                    .button("Apply per-pixel NB")
                    .on_hover_text("Render from now on with the suggested NF and per-pixel NB map")
                    .clicked()
            {
                self.pending.push(Intent::Apply { per_pixel: true });
            }
        });
    }

    fn image_view(&mut self, ui: &mut egui::Ui) {
        ui.horizontal(|ui| {
            // Each label before its widget.
            let l = ui.label("view");
            egui::ComboBox::from_id_salt("view")
                .selected_text(self.mode.label())
                .show_ui(ui, |ui| {
                    for m in ViewMode::ALL {
                        ui.selectable_value(
                            &mut self.mode,
                            m,
                            format!("{} {}", m.key(), m.label()),
                        );
                    }
                })
                .response
                .labelled_by(l.id);
            if self.mode == ViewMode::Image {
                let l = ui.label(format!("exposure {:+.1} EV", self.exposure));
                ui.add(egui::Slider::new(&mut self.exposure, -8.0..=8.0).show_value(false))
                    .labelled_by(l.id);
                let l = ui.label("tone map");
                egui::ComboBox::from_id_salt("tone map")
                    .selected_text(format!("{:?}", self.tone))
                    .show_ui(ui, |ui| {
                        for t in [ToneMap::Filmic, ToneMap::Reinhard, ToneMap::Clamp] {
                            ui.selectable_value(&mut self.tone, t, format!("{t:?}"));
                        }
                    })
                    .response
                    .labelled_by(l.id);
            }
            if ui
                .button("Fit (F)")
                .on_hover_text("Fit the image to the view (F)")
                .clicked()
            {
                self.zoom = None;
                self.pan = Vec2::ZERO;
            }
            if ui
                .button("1:1")
                .on_hover_text("One image pixel per screen pixel (Shift+1)")
                .clicked()
            {
                self.zoom = Some(1.0);
            }
        });
        let Some(snap) = self.snapshot.clone() else {
            ui.centered_and_justified(|ui| ui.label("rendering the first iteration ..."));
            return;
        };
        self.update_texture(ui.ctx());
        let Some(tex) = &self.texture else { return };
        let avail = ui.available_rect_before_wrap();
        let bar_h = if self.bar.is_some() || self.mode == ViewMode::Components {
            44.0
        } else {
            0.0
        };
        let area = Rect::from_min_max(avail.min, Pos2::new(avail.max.x, avail.max.y - bar_h));
        let (w, h) = (snap.width as f32, snap.height as f32);
        let fit = (area.width() / w).min(area.height() / h).max(0.01);
        let zoom = self.zoom.unwrap_or(fit);
        let size = Vec2::new(w, h) * zoom;
        let rect = Rect::from_center_size(area.center() + self.pan, size);
        let resp = ui.allocate_rect(area, Sense::click_and_drag());
        let painter = ui.painter_at(area);
        painter.rect_filled(area, 0.0, Color32::from_gray(24));
        painter.image(
            tex.id(),
            rect,
            Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0)),
            Color32::WHITE,
        );
        self.image_rect = Some(rect);
        let to_px = |p: Pos2| ((p.x - rect.min.x) / zoom, (p.y - rect.min.y) / zoom);
        let to_screen = |x: f32, y: f32| Pos2::new(rect.min.x + x * zoom, rect.min.y + y * zoom);
        // Zoom with the wheel about the cursor; pan with the right or middle button.
        if resp.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                let f = (scroll * 0.002).exp();
                let new = (zoom * f).clamp(0.05, 64.0);
                if let Some(c) = resp.hover_pos() {
                    let rel = c - area.center() - self.pan;
                    self.pan += rel - rel * (new / zoom);
                }
                self.zoom = Some(new);
            }
        }
        if resp.dragged_by(egui::PointerButton::Secondary)
            || resp.dragged_by(egui::PointerButton::Middle)
        {
            self.pan += resp.drag_delta();
        }
        // Region: drag with the left button.
        if resp.drag_started_by(egui::PointerButton::Primary) {
            // Where the button went down, not where the drag was recognised (a few pixels on).
            self.drag_start = ui
                .ctx()
                .input(|i| i.pointer.press_origin())
                .or(resp.interact_pointer_pos());
        }
        if let (Some(a), Some(b)) = (self.drag_start, resp.interact_pointer_pos()) {
            if resp.dragged_by(egui::PointerButton::Primary) {
                self.region_drag = Some((a, b));
            }
        }
        if resp.drag_stopped() {
            if let Some((a, b)) = self.region_drag.take() {
                let (ax, ay) = to_px(a);
                let (bx, by) = to_px(b);
                let clampx = |v: f32| v.clamp(0.0, w) as u32;
                let clampy = |v: f32| v.clamp(0.0, h) as u32;
                let r = [
                    clampx(ax.min(bx)),
                    clampy(ay.min(by)),
                    clampx(ax.max(bx).ceil()),
                    clampy(ay.max(by).ceil()),
                ];
                if r[2] > r[0] && r[3] > r[1] {
                    self.pending.push(Intent::Region(r));
                }
            }
            self.drag_start = None;
        }
        if resp.double_clicked() {
            self.pending
                .push(Intent::Region([0, 0, snap.width, snap.height]));
        }
        // The region, like the paper's red rectangle.
        let reg = snap.region;
        let rr = Rect::from_min_max(
            to_screen(reg[0] as f32, reg[1] as f32),
            to_screen(reg[2] as f32, reg[3] as f32),
        );
        if reg != [0, 0, snap.width, snap.height] {
            painter.rect_stroke(
                rr,
                0.0,
                egui::Stroke::new(2.0, Color32::RED),
                egui::StrokeKind::Outside,
            );
        }
        if let Some((a, b)) = self.region_drag {
            painter.rect_stroke(
                Rect::from_two_pos(a, b),
                0.0,
                egui::Stroke::new(1.5, Color32::YELLOW),
                egui::StrokeKind::Outside,
            );
        }
        // Pixel probe.
        if let Some(p) = resp.hover_pos() {
            let (x, y) = to_px(p);
            if x >= 0.0 && y >= 0.0 && x < w && y < h && self.region_drag.is_none() {
                let i = (y as u32 * snap.width + x as u32) as usize;
                resp.on_hover_ui_at_pointer(|ui| probe(ui, &snap, x as u32, y as u32, i));
            }
        }
        // Colour bar / legend.
        let legend = Rect::from_min_max(Pos2::new(avail.min.x, avail.max.y - bar_h), avail.max);
        if self.mode == ViewMode::Components {
            let p = ui.painter_at(legend);
            let y = legend.min.y + 6.0;
            let mut x = legend.min.x + 8.0;
            for (c, t) in [
                (Color32::RED, "interaction"),
                (Color32::GREEN, "camera-path"),
                (Color32::from_rgb(60, 90, 255), "light-path"),
            ] {
                p.rect_filled(
                    Rect::from_min_size(Pos2::new(x, y), Vec2::new(14.0, 14.0)),
                    2.0,
                    c,
                );
                p.text(
                    Pos2::new(x + 18.0, y),
                    egui::Align2::LEFT_TOP,
                    t,
                    egui::FontId::proportional(13.0),
                    Color32::LIGHT_GRAY,
                );
                x += 120.0;
            }
            p.text(
                Pos2::new(x + 10.0, y),
                egui::Align2::LEFT_TOP,
                format!(
                    "full intensity = relative sigma {:.3} (one iteration); dark grey: no signal",
                    self.component_scale
                ),
                egui::FontId::proportional(13.0),
                Color32::LIGHT_GRAY,
            );
        } else if let Some(bar) = self.bar {
            colour_bar(ui, legend, &bar);
        }
    }

    fn status_bar(&self, ui: &mut egui::Ui) {
        ui.horizontal(|ui| {
            if let Some(s) = &self.snapshot {
                let last = s.history.last();
                let spi = last.map_or(0.0, |h| h.seconds.total);
                let paths = last.map_or(0, |h| h.counts.camera_paths);
                let spp = s.iteration as f64 * s.settings.mean_nb();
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
                            " (rms reached, but a term is heavy-tailed: not called reached)"
                        } else {
                            ""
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

/// A small scene-file browser (folders and .toml files), so no system dialog is needed.
fn browser(ctx: &egui::Context, dir: &mut Option<PathBuf>) -> Option<String> {
    let mut chosen = None;
    let mut open = dir.is_some();
    let d = dir.clone()?;
    egui::Window::new("Open a scene")
        .open(&mut open)
        .default_size([420.0, 360.0])
        .show(ctx, |ui| {
            ui.label(d.display().to_string());
            if let Some(parent) = d.parent() {
                if ui.button("Up (..)").clicked() {
                    *dir = Some(parent.to_path_buf());
                }
            }
            egui::ScrollArea::vertical()
                .max_height(300.0)
                .show(ui, |ui| {
                    let mut entries: Vec<PathBuf> = std::fs::read_dir(&d)
                        .map(|rd| rd.filter_map(|e| e.ok()).map(|e| e.path()).collect())
                        .unwrap_or_default();
                    entries.sort();
                    for p in entries {
                        let name = p
                            .file_name()
                            .map(|n| n.to_string_lossy().to_string())
                            .unwrap_or_default();
                        if name.starts_with('.') {
                            continue;
                        }
                        if p.is_dir() {
                            if ui
                                .selectable_label(false, format!("[folder] {name}/"))
                                .clicked()
                            {
                                *dir = Some(p.clone());
                            }
                        } else if p.extension().is_some_and(|x| x == "toml")
                            && name != "Cargo.toml"
                            && ui.selectable_label(false, &name).clicked()
                        {
                            chosen = Some(p.to_string_lossy().to_string());
                        }
                    }
                });
        });
    if !open || chosen.is_some() {
        *dir = None;
    }
    chosen
}

fn fmt_secs(s: f64) -> String {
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
            for (name, e) in [
                ("interaction", &r.term_interaction),
                ("camera", &r.term_camera),
                ("light", &r.term_light),
                ("predicted rms", &r.sigma_predicted),
                ("measured rms", &r.sigma_measured),
                ("L", &r.l),
            ] {
                ui.label(name);
                ui.label(e.fmt_value());
                tail_cell(ui, e);
                ui.end_row();
            }
        });
    ui.small("relative noise of one iteration, as in the paper's Fig. 3; ± one jackknife standard error; k: tail shape");
    if !r.terms_reliable() {
        ui.colored_label(
            Color32::from_rgb(255, 140, 60),
            "(!) A term is not yet trustworthy: the measured sigma and the time to target may still rise.",
        );
    }
}

fn probe(ui: &mut egui::Ui, s: &Snapshot, x: u32, y: u32, i: usize) {
    let c = s.image[i];
    let n = &s.noise[i];
    ui.label(format!("pixel ({x}, {y})"));
    ui.label(format!("RGB {:.4} {:.4} {:.4}", c[0], c[1], c[2]));
    ui.label(format!("L {:.5}   NB {}", n.l, s.nb[i]));
    let root =
        |v: Option<f64>| v.map_or("n/a".to_string(), |x| format!("{:.4}", x.max(0.0).sqrt()));
    if let Some(t) = n.terms {
        ui.label(format!(
            "terms: interaction {}  camera {}  light {}",
            root(Some(t[0])),
            root(Some(t[1])),
            root(Some(t[2]))
        ));
    } else {
        ui.label("terms: not estimable yet");
    }
    ui.label(format!(
        "sigma predicted {}  measured {}",
        root(n.var_predicted),
        root(n.var_measured)
    ));
}

fn colour_bar(ui: &mut egui::Ui, r: Rect, bar: &ColourBar) {
    let p = ui.painter_at(r);
    let strip = Rect::from_min_max(
        Pos2::new(r.min.x + 60.0, r.min.y + 6.0),
        Pos2::new(r.max.x - 60.0, r.min.y + 20.0),
    );
    let n = 64;
    for k in 0..n {
        let t = (k as f32 + 0.5) / n as f32;
        let c = if bar.diverging {
            views::diverging(t)
        } else {
            views::sequential(t)
        };
        let x0 = strip.min.x + strip.width() * k as f32 / n as f32;
        let x1 = strip.min.x + strip.width() * (k + 1) as f32 / n as f32;
        p.rect_filled(
            Rect::from_min_max(Pos2::new(x0, strip.min.y), Pos2::new(x1 + 1.0, strip.max.y)),
            0.0,
            Color32::from_rgb(c[0], c[1], c[2]),
        );
    }
    let font = egui::FontId::proportional(12.0);
    let (lo, hi) = if bar.log2 {
        (1.0 / bar.hi, bar.hi)
    } else {
        (bar.lo, bar.hi)
    };
    p.text(
        Pos2::new(strip.min.x - 4.0, strip.center().y),
        egui::Align2::RIGHT_CENTER,
        format!("{lo:.3}"),
        font.clone(),
        Color32::LIGHT_GRAY,
    );
    p.text(
        Pos2::new(strip.max.x + 4.0, strip.center().y),
        egui::Align2::LEFT_CENTER,
        format!("{hi:.3}"),
        font.clone(),
        Color32::LIGHT_GRAY,
    );
    p.text(
        Pos2::new(strip.center().x, strip.max.y + 2.0),
        egui::Align2::CENTER_TOP,
        bar.unit,
        font,
        Color32::LIGHT_GRAY,
    );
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

/// One colour for measured and one for predicted, in every chart.
const MEASURED: Color32 = Color32::from_rgb(90, 160, 255);
const PREDICTED: Color32 = Color32::from_rgb(255, 120, 90);

/// The charts: speed against accuracy and the efficiency landscape.
fn charts(ui: &mut egui::Ui, s: &Snapshot) {
    ui.columns(2, |cols| {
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
        Plot::new("rms_time")
            .height(170.0)
            .legend(Legend::default())
            .x_axis_label("log10 seconds")
            .y_axis_label("log10 relative rms")
            .show(&mut cols[0], |p| {
                p.line(Line::new("measured", meas).color(MEASURED));
                p.line(Line::new("predicted", pred).color(PREDICTED));
            });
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
        if !s.region_stats.terms_reliable() {
            cols[0].colored_label(
                Color32::from_rgb(255, 140, 60),
                "(!) a term is heavy-tailed: measured sigma may still be rising",
            );
        }
        Plot::new("sigma_iter")
            .height(150.0)
            .legend(Legend::default())
            .x_axis_label("iteration")
            .show(&mut cols[0], |p| {
                p.line(Line::new("predicted", a).color(PREDICTED));
                p.line(Line::new("measured", b).color(MEASURED));
            });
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
            let j = crate::optimise::j_uniform(m, &g.sums, pixels, 10f64.powf(x), 10f64.powf(y))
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

const HELP: &str = "Reading the component map (view 1): each pixel's noise of one iteration splits into three terms \
— red: interaction (Cm - L²)/(NF·NB), falls with either count; green: camera-path (1 - 1/NF)(B - L²)/NB, falls only with \
more camera paths per pixel; blue: light-path (1 - 1/NB)(F - L²)/NF, falls only with more light paths. Green regions want a larger NB, \
blue regions a larger NF; red regions are helped by either. The suggestions weigh this against the measured cost of \
each ray kind. A term marked (!) is heavy-tailed: a few paths dominate it, its error bar understates the error, and \
no change of counts is recommended until it settles; the reliability view shows where (tail shape k per 8x8 tile, \
above 0.7 unreliable). Keys: 0-9 view modes, Space pause, R reset, F fit, Shift+1 1:1, C charts, H help, Ctrl+S save EXR, \
Ctrl+P save PNG. Mouse: left-drag a region, wheel zoom, right-drag pan, double-click whole image.";

impl eframe::App for App {
    fn save(&mut self, storage: &mut dyn eframe::Storage) {
        storage.set_string(Prefs::KEY, self.prefs().to_json());
    }

    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        let ctx = ui.ctx().clone();
        self.poll();
        self.shortcuts(&ctx);
        egui::Panel::bottom("status").show(ui, |ui| self.status_bar(ui));
        if let Some(e) = self.error.clone() {
            egui::Panel::top("error").show(ui, |ui| {
                ui.colored_label(Color32::from_rgb(255, 120, 100), format!("Error: {e}"));
            });
        }
        egui::Panel::left("controls")
            .resizable(true)
            .default_size(300.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| self.controls(ui));
            });
        if self.show_charts {
            if let Some(s) = self.snapshot.clone() {
                egui::Panel::bottom("charts")
                    .resizable(true)
                    .default_size(380.0)
                    .show(ui, |ui| charts(ui, &s));
            }
        }
        if self.show_help {
            egui::Panel::right("help")
                .default_size(260.0)
                .show(ui, |ui| {
                    ui.heading("Reading the map");
                    ui.label(HELP);
                });
        }
        egui::CentralPanel::default().show(ui, |ui| self.image_view(ui));
        if let Some(path) = browser(&ctx, &mut self.browser) {
            self.scene_path = path.clone();
            self.pending.push(Intent::LoadScene(path));
        }
        self.apply();
    }
}

/// Open the viewer window (blocks until it is closed).
pub fn run(scene: Option<String>) -> anyhow::Result<()> {
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_inner_size([1500.0, 950.0])
            .with_title("bdpm"),
        renderer: eframe::Renderer::Wgpu,
        ..Default::default()
    };
    eframe::run_native(
        "bdpm",
        options,
        Box::new(move |cc| {
            let prefs = cc
                .storage
                .and_then(|s| s.get_string(Prefs::KEY))
                .and_then(|s| Prefs::from_json(&s));
            // A scene named on the command line wins; else the last one.
            let scene = scene.or_else(|| prefs.as_ref().map(|p| p.scene.clone()));
            let mut app = App::new(&cc.egui_ctx, scene);
            if let Some(p) = &prefs {
                app.apply_prefs(p);
            }
            Ok(Box::new(app))
        }),
    )
    .map_err(|e| anyhow::anyhow!("cannot open the viewer window: {e}"))
}
