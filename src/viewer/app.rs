//! The viewer: panels emit intents, `App::apply` turns them into worker commands; the image
//! view derives its texture from the latest snapshot only when the snapshot or the view
//! changes. The UI never waits on the worker.

use super::browser::browser;
use super::charts::charts;
use super::views::{self, ColourBar, ToneMap, ViewMode};
use super::worker::{self, Command, Snapshot, WorkerHandle};
use eframe::egui::{self, Color32, Pos2, Rect, Vec2};
use std::path::PathBuf;
use std::sync::Arc;

/// What a panel asks for; applied in one place. Most are the worker's commands as they are;
/// saving is the viewer's (it names the file, and a PNG is written from the view on screen).
#[derive(Debug, Clone)]
pub enum Intent {
    Worker(Command),
    SaveExr,
    SavePng,
}

impl From<Command> for Intent {
    fn from(c: Command) -> Intent {
        Intent::Worker(c)
    }
}

pub struct App {
    pub worker: WorkerHandle,
    /// When input last came (`now_ms`): the worker's frames slow down after IDLE_AFTER.
    last_input: Arc<std::sync::atomic::AtomicU64>,
    pub snapshot: Option<Arc<Snapshot>>,
    pub(super) texture: Option<egui::TextureHandle>,
    pub(super) texture_key: (u64, ViewMode, u32, ToneMap, bool),
    /// Image A's texture (side by side), with the key it was made for.
    pub texture_a: Option<egui::TextureHandle>,
    pub(super) texture_a_key: (u64, u32, ToneMap),
    /// Show image A in place of the live render B (key A; image view).
    pub show_a: bool,
    /// A and B side by side (key B).
    pub side_by_side: bool,
    /// Whether the worker was last told that the tail map is shown.
    tails_sent: bool,
    /// The reference field's text.
    pub reference_path: String,
    pub rgba: Vec<u8>,
    pub bar: Option<ColourBar>,
    pub component_scale: f32,
    pub mode: ViewMode,
    pub exposure: f32,
    pub tone: ToneMap,
    /// Zoom (screen pixels per image pixel); None: fit.
    pub zoom: Option<f32>,
    pub(super) pan: Vec2,
    pub(super) drag_start: Option<Pos2>,
    /// Where the pointer was at the last pan event while a pan button is held.
    pub(super) pan_from: Option<Pos2>,
    pub region_drag: Option<(Pos2, Pos2)>,
    pub scene_path: String,
    /// The scene field's text when its edit began (Escape restores it).
    pub(super) scene_path_before: Option<String>,
    /// Settings being edited in the side panel, not yet applied: a typed value applies on
    /// Enter or when its field loses focus, a dragged one when the drag ends.
    pub edit: Option<crate::render::Settings>,
    /// Why the edited settings were refused (shown in red; nothing applied).
    pub edit_error: Option<String>,
    pub target_rms: f64,
    /// The seconds "Choose the radius" decides for.
    pub radius_budget: f64,
    pub show_charts: bool,
    pub show_help: bool,
    /// The goal being edited: kind (never, iterations, seconds, rms) and value.
    pub goal_kind: usize,
    pub goal_value: f64,
    pub status: String,
    pub error: Option<String>,
    pub exr_dir: PathBuf,
    pub(super) pending: Vec<Intent>,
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

/// The longest a new snapshot waits for its frame.
pub const SNAPSHOT_FRAME: std::time::Duration = std::time::Duration::from_millis(250);

/// After this long without input the window is idle: a new snapshot then waits longer for
/// its frame (`frame_wait`), from IDLE_FRAME up to IDLE_FRAME_MAX. Where the processor draws
/// the window (no GPU), a frame of the default window costs about 0.15 s of processor time
/// (Mesa's llvmpipe, 1500x950, in proportion to the area): four frames a second took the
/// render 30% of its speed beside an idle window, one a second 13% (benches/ui_throughput.py).
pub const IDLE_AFTER: std::time::Duration = std::time::Duration::from_secs(2);
pub const IDLE_FRAME: std::time::Duration = std::time::Duration::from_secs(1);
pub const IDLE_FRAME_MAX: std::time::Duration = std::time::Duration::from_secs(4);

/// How long a new snapshot may wait for its frame after `quiet` without input: SNAPSHOT_FRAME
/// in use; idle, an eighth of the time since the last input, within [IDLE_FRAME,
/// IDLE_FRAME_MAX] (one frame a second for the first 8 s, every 4 s after 32 s). Any input
/// draws at once and brings the quick frames back.
pub fn frame_wait(quiet: std::time::Duration) -> std::time::Duration {
    if quiet <= IDLE_AFTER {
        SNAPSHOT_FRAME
    } else {
        (quiet / 8).clamp(IDLE_FRAME, IDLE_FRAME_MAX)
    }
}

/// `frame_wait` for the time since the last input, `last_input` (`now_ms`).
fn wait_after(last_input: &std::sync::atomic::AtomicU64) -> std::time::Duration {
    let quiet = now_ms().saturating_sub(last_input.load(std::sync::atomic::Ordering::Relaxed));
    frame_wait(std::time::Duration::from_millis(quiet))
}

/// Milliseconds since the first call: the clock of the last input.
fn now_ms() -> u64 {
    static EPOCH: std::sync::OnceLock<std::time::Instant> = std::sync::OnceLock::new();
    EPOCH
        .get_or_init(std::time::Instant::now)
        .elapsed()
        .as_millis() as u64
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
            self.push(Command::Target(p.target_rms));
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
        let notes = sc
            .as_ref()
            .filter(|s| !s.notes.is_empty())
            .map(|s| s.notes.join("; "));
        // A new snapshot asks for a frame within SNAPSHOT_FRAME: requests coalesce, so the
        // window is redrawn at most about 4 times a second for the render's progress (input
        // is drawn at once). Drawing is the UI's main cost where the GPU is emulated on the
        // processor (Mesa's llvmpipe took 1.4 cores at 10 frames a second beside the render).
        let last_input = Arc::new(std::sync::atomic::AtomicU64::new(now_ms()));
        let seen = last_input.clone();
        let wait = move || wait_after(&seen);
        let pace = wait.clone();
        let worker = worker::spawn(
            sc.map(Arc::new),
            None,
            // An error, a message or a reached goal is drawn at once; a snapshot when due.
            move |urgent| {
                if urgent {
                    repaint_ctx.request_repaint();
                } else {
                    repaint_ctx.request_repaint_after(wait());
                }
            },
            // An idle window is sent snapshots no faster than it draws them.
            move || pace().max(worker::PUBLISH_EVERY),
        );
        if let Some(e) = &err {
            if let Ok(mut s) = worker.shared.lock() {
                s.error = Some(e.clone());
            }
        }
        if let Some(n) = notes {
            if let Ok(mut s) = worker.shared.lock() {
                s.message = Some(n);
            }
        }
        App {
            last_input,
            worker,
            snapshot: None,
            texture: None,
            texture_key: (u64::MAX, ViewMode::Image, 0, ToneMap::Filmic, false),
            texture_a: None,
            texture_a_key: (u64::MAX, 0, ToneMap::Filmic),
            show_a: false,
            side_by_side: false,
            reference_path: String::new(),
            rgba: Vec::new(),
            bar: None,
            component_scale: 0.0,
            mode: ViewMode::Image,
            exposure: 0.0,
            tone: ToneMap::Filmic,
            zoom: None,
            pan: Vec2::ZERO,
            drag_start: None,
            pan_from: None,
            region_drag: None,
            scene_path: name,
            scene_path_before: None,
            edit: None,
            edit_error: None,
            target_rms: 0.01,
            radius_budget: 60.0,
            show_charts: true,
            show_help: false,
            tails_sent: false,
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

    pub fn push(&mut self, i: impl Into<Intent>) {
        self.pending.push(i.into());
    }

    fn apply(&mut self) {
        for i in std::mem::take(&mut self.pending) {
            match i {
                Intent::Worker(c) => self.worker.send(c),
                Intent::SaveExr => {
                    // The worker names the file by the iterations it holds when it writes.
                    self.status = format!("saving into {} ...", self.exr_dir.display());
                    self.worker.send(Command::SaveExr(self.exr_dir.clone()));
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
                            let r = crate::output::figures::write_png(&path, w, h, &rgb);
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

    /// The view mode the current texture was made for (None before the first).
    pub fn rgba_mode(&self) -> Option<ViewMode> {
        (self.texture.is_some() && self.texture_key.0 != u64::MAX).then_some(self.texture_key.1)
    }

    /// Whether the image view shows A in place of B now.
    pub fn showing_a(&self) -> bool {
        self.show_a
            && self.mode == ViewMode::Image
            && self
                .snapshot
                .as_ref()
                .is_some_and(|s| s.reference.is_some())
    }

    pub(super) fn update_texture(&mut self, ctx: &egui::Context) {
        let Some(s) = &self.snapshot else { return };
        let show_a = self.showing_a();
        let key = (s.seq, self.mode, self.exposure.to_bits(), self.tone, show_a);
        if key == self.texture_key && self.texture.is_some() {
            return;
        }
        let (rgba, bar, scale) = match (&s.reference, show_a) {
            (Some(a), true) => (
                views::image_rgba(&a.data.rgb, self.exposure, self.tone),
                None,
                0.0,
            ),
            _ => views::render(s, self.mode, self.exposure, self.tone),
        };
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

    /// Image A's texture for the side-by-side view (remade when A, exposure or tone change).
    pub(super) fn update_texture_a(&mut self, ctx: &egui::Context) {
        let Some(a) = self.snapshot.as_ref().and_then(|s| s.reference.clone()) else {
            self.texture_a = None;
            return;
        };
        let id = Arc::as_ptr(&a.data) as usize as u64;
        let key = (id, self.exposure.to_bits(), self.tone);
        if key == self.texture_a_key && self.texture_a.is_some() {
            return;
        }
        let rgba = views::image_rgba(&a.data.rgb, self.exposure, self.tone);
        let size = [a.data.width as usize, a.data.height as usize];
        let img = egui::ColorImage::from_rgba_unmultiplied(size, &rgba);
        match &mut self.texture_a {
            Some(t) => t.set(img, egui::TextureOptions::NEAREST),
            None => {
                self.texture_a =
                    Some(ctx.load_texture("bdpm-view-a", img, egui::TextureOptions::NEAREST))
            }
        }
        self.texture_a_key = key;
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
                    self.push(if paused {
                        Command::Resume
                    } else {
                        Command::Pause
                    });
                }
                if i.key_pressed(egui::Key::R) {
                    self.push(Command::Reset);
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
                // Compare: A flips between image A and the live render B, B shows both.
                if i.key_pressed(egui::Key::A) {
                    self.show_a = !self.show_a;
                    if self.show_a {
                        self.mode = ViewMode::Image;
                    }
                }
                if i.key_pressed(egui::Key::B) {
                    self.side_by_side = !self.side_by_side;
                }
                if i.key_pressed(egui::Key::P) {
                    self.push(Command::PinReference);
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
}

const HELP: &str = "Reading the component map (view 1): each pixel's noise of one iteration splits into three terms \
— red: interaction (Cm - L²)/(NF·NB), falls with either count; green: camera-path (1 - 1/NF)(B - L²)/NB, falls only with \
more camera paths per pixel; blue: light-path (1 - 1/NB)(F - L²)/NF, falls only with more light paths. Green regions want a larger NB, \
blue regions a larger NF; red regions are helped by either. The suggestions weigh this against the measured cost of \
each ray kind. A term marked (!) is heavy-tailed: a few paths dominate it, its error bar understates the error, and \
a change of counts is recommended only if it pays even when that term is far larger than it reads; the reliability view shows where (tail shape k per 8x8 tile, \
above 0.7 unreliable). Compare: load a reference EXR or pin the render as image A (Reference panel); A flips \
between A and the live render B, B shows them side by side, and the views B - A and B - A over its noise show where they \
differ and whether by more than noise (bias); the error chart splits the error against A into variance and bias^2. \
Keys: 0-9 view modes, Space pause, R reset, F fit, Shift+1 1:1, P pin the render as A, A flip A/B, B side by side, C charts, H help, Ctrl+S save EXR, \
Ctrl+P save PNG. Mouse: left-drag a region, wheel zoom, right-drag pan, double-click whole image.";

impl eframe::App for App {
    fn save(&mut self, storage: &mut dyn eframe::Storage) {
        storage.set_string(Prefs::KEY, self.prefs().to_json());
    }

    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        let ctx = ui.ctx().clone();
        // SIGTERM, SIGINT or SIGHUP close the window as its close button does (preferences
        // saved); a watcher thread (`run`) asks for the frame that sees the signal.
        if crate::signal::interrupted().is_some() {
            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
        }
        if ctx.input(|i| !i.events.is_empty()) {
            self.last_input
                .store(now_ms(), std::sync::atomic::Ordering::Relaxed);
        }
        ctx.request_repaint_after(wait_after(&self.last_input));
        self.poll();
        self.shortcuts(&ctx);
        // The worker keeps the tail map current only while it is on screen.
        let tails = self.mode == ViewMode::Tails;
        if tails != self.tails_sent {
            self.tails_sent = tails;
            self.worker.send(Command::ShowTails(tails));
        }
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
            self.push(Command::LoadScene(path));
        }
        self.apply();
    }
}

/// Open the viewer window (blocks until it is closed).
pub fn run(scene: Option<String>, reference: Option<PathBuf>) -> anyhow::Result<()> {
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
            // A signal wakes the window within a fifth of a second, however idle it is.
            let ctx = cc.egui_ctx.clone();
            let _ = std::thread::Builder::new()
                .name("bdpm-signal".into())
                .spawn(move || loop {
                    std::thread::sleep(std::time::Duration::from_millis(200));
                    if crate::signal::interrupted().is_some() {
                        ctx.request_repaint();
                        break;
                    }
                });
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
            if let Some(r) = reference {
                app.reference_path = r.display().to_string();
                app.push(Command::LoadReference(r));
            }
            Ok(Box::new(app))
        }),
    )
    .map_err(|e| anyhow::anyhow!("cannot open the viewer window: {e}"))
}
