//! The render worker: owns the renderer and its accumulators on its own thread (with its
//! rayon pool inside), takes commands over a channel, and after each iteration publishes an
//! immutable snapshot (at most 4 per second) into a slot the UI reads without waiting.
//! A panic in an iteration or a bad scene becomes an error message; the worker lives on.

use crate::analysis::plan::{self, Suggestion};
use crate::analysis::timing;
use crate::noise::RegionStats;
use crate::render::{Renderer, Settings};
use crate::scene::Scene;
use std::panic::AssertUnwindSafe;
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The least time between two snapshots while rendering (a change publishes at once). A
/// snapshot costs the worker about 1.5 ms at 160x160 (the per-pixel noise in
/// one parallel pass, the image), 4 a second (README).
pub const PUBLISH_EVERY: Duration = Duration::from_millis(250);

pub use super::snapshot::*;

mod publish;
mod radius;
pub use radius::choice_line;

/// Steps Apply takes by itself after the first (`suggest --rounds` 4 is the first and three more).
const APPLY_STEPS: u32 = 3;
/// Iterations at the applied counts before the next step is judged: the statistics and the
/// timing model then hold the new counts.
const STEP_ITERATIONS: u64 = 24;

/// The oldest the analysis (region statistics, suggestion) may be when a snapshot is
/// published.
pub const ANALYSIS_AGE_MAX: Duration = Duration::from_secs(10);

/// Why a snapshot is published.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Publish {
    /// A command arrived: the analysis is recomputed at once.
    AfterCommand,
    /// The periodic snapshot: the analysis when its cadence says so.
    Periodic,
}

#[derive(Default)]
pub struct Shared {
    pub latest: Option<Arc<Snapshot>>,
    /// The last error (bad scene, failed save, panic); cleared by a successful load.
    pub error: Option<String>,
    /// Informational messages (e.g. where an EXR was saved).
    pub message: Option<String>,
    /// Set as the window closes: a long command (the radius's pilots) ends early.
    pub shutdown: bool,
}

pub struct WorkerHandle {
    pub tx: Sender<Command>,
    pub shared: Arc<Mutex<Shared>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl WorkerHandle {
    pub fn send(&self, c: Command) {
        let _ = self.tx.send(c);
    }

    /// The latest snapshot; the lock is held only to clone an Arc.
    pub fn latest(&self) -> Option<Arc<Snapshot>> {
        self.shared.lock().ok().and_then(|s| s.latest.clone())
    }
}

impl Drop for WorkerHandle {
    fn drop(&mut self) {
        if let Ok(mut s) = self.shared.lock() {
            s.shutdown = true;
        }
        let _ = self.tx.send(Command::Shutdown);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Start the worker on `scene`; `repaint` is called after each publication (it asks the
/// window for a frame; `true`: at once, for an error, a message or a reached goal), and
/// `pace` says, whenever the worker may publish, the least time between two publications
/// (PUBLISH_EVERY while the window is in use, longer while it is idle: asked afresh each
/// time, so input brings quick snapshots back at once).
pub fn spawn(
    scene: Option<Arc<Scene>>,
    settings: Option<Settings>,
    repaint: impl Fn(bool) + Send + 'static,
    pace: impl Fn() -> Duration + Send + 'static,
) -> WorkerHandle {
    let (tx, rx) = channel();
    let shared = Arc::new(Mutex::new(Shared::default()));
    let sh = shared.clone();
    let thread = std::thread::Builder::new()
        .name("bdpm-worker".into())
        .spawn(move || {
            // Render threads one step below normal priority (nice 5 on Linux): with every
            // core rendering, input and drawing still get a core at once; alone, the render
            // runs at full speed.
            match crate::render::thread_pool(None, |_| lower_priority()) {
                Ok(pool) => pool.install(|| {
                    Worker::new(sh, scene, settings, Box::new(repaint), Box::new(pace)).run(rx)
                }),
                // The UI stays up and says why nothing renders.
                Err(e) => {
                    if let Ok(mut s) = sh.lock() {
                        s.error = Some(format!("{e:#}"));
                    }
                }
            }
        })
        .expect("spawn the render worker");
    WorkerHandle {
        tx,
        shared,
        thread: Some(thread),
    }
}

struct Worker {
    shared: Arc<Mutex<Shared>>,
    renderer: Option<Renderer>,
    paused: bool,
    region: Option<[u32; 4]>,
    target: f64,
    repaint: Box<dyn Fn(bool) + Send>,
    /// The least time between two publications, as the window asks now.
    pace: Box<dyn Fn() -> Duration + Send>,
    seq: u64,
    started: Instant,
    last_publish: Instant,
    last_plan: Instant,
    plan: Option<(Suggestion, Option<plan::PixelPlan>)>,
    /// The iteration the plan was made at.
    plan_at: u64,
    /// Apply's steps toward the optimum (`suggest --rounds`): the steps left, and the
    /// iteration the last one was applied at.
    stepping: Option<(u32, u64)>,
    tail_map: Option<Arc<Vec<[f32; 3]>>>,
    /// Whether the tail map is shown (`Command::ShowTails`).
    tails_shown: bool,
    /// The region statistics of the last `due` publish, with their region.
    stats: Option<([u32; 4], RegionStats)>,
    /// What computing them took last time.
    stats_cost: Duration,
    /// Whether a term of the region was flagged at the last statistics.
    flagged: bool,
    /// Restart the component schedule before the next iteration.
    restart_schedule: bool,
    goal: GoalState,
    /// Iterations and seconds when the goal was set (it counts from there).
    goal_start: (u64, Instant),
    rms_track: Vec<RmsPoint>,
    sigma_track: Vec<SigmaPoint>,
    reference: Option<RefImage>,
    reference_error: Option<crate::analysis::reference::ReferenceError>,
    /// The error estimated without a reference over the region, and the bias map.
    error_estimate: Option<crate::analysis::bias::ErrorEstimate>,
    bias_map: Option<Arc<Vec<f32>>>,
    error_track: Vec<ErrorPoint>,
    /// The iterations before the last change of counts that kept the moments, and the
    /// region's sums that weigh them against those after it: the image shown and saved is
    /// their combination by the law (`analysis::mixture`), as `suggest --then-render` makes.
    segment: Option<crate::analysis::mixture::Segment>,
    mix_sums: Option<crate::analysis::optimise::Sums>,
    /// The last "Choose the radius" (`Command::ChooseRadius`), until the render changes.
    radius_choice: Option<Arc<crate::analysis::radius::RadiusDecision>>,
}

/// Lower the calling thread's scheduling priority a little (Linux: threads have their own nice
/// value). Failure is harmless: the thread keeps its priority.
fn lower_priority() {
    #[cfg(target_os = "linux")]
    // SAFETY: setpriority with PRIO_PROCESS and who = 0 changes only the calling thread's
    // nice value on Linux; it reads and writes no memory of ours.
    unsafe {
        let _ = libc::setpriority(libc::PRIO_PROCESS, 0, 5);
    }
}

fn panic_text(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

impl Worker {
    fn new(
        shared: Arc<Mutex<Shared>>,
        scene: Option<Arc<Scene>>,
        settings: Option<Settings>,
        repaint: Box<dyn Fn(bool) + Send>,
        pace: Box<dyn Fn() -> Duration + Send>,
    ) -> Self {
        let now = Instant::now();
        let mut w = Worker {
            shared,
            renderer: None,
            paused: false,
            region: None,
            target: 0.01,
            repaint,
            pace,
            seq: 0,
            started: now,
            last_publish: now - Duration::from_secs(1),
            last_plan: now - Duration::from_secs(10),
            plan: None,
            plan_at: 0,
            stepping: None,
            tail_map: None,
            tails_shown: false,
            stats: None,
            stats_cost: Duration::ZERO,
            flagged: false,
            restart_schedule: false,
            goal: GoalState::default(),
            goal_start: (0, now),
            rms_track: Vec::new(),
            sigma_track: Vec::new(),
            reference: None,
            reference_error: None,
            error_estimate: None,
            bias_map: None,
            error_track: Vec::new(),
            segment: None,
            mix_sums: None,
            radius_choice: None,
        };
        if let Some(scene) = scene {
            let s = settings.unwrap_or_else(|| Settings::from_scene(&scene));
            match Renderer::new(scene, s) {
                Ok(r) => w.renderer = Some(r),
                Err(e) => w.error(format!("{e:#}")),
            }
        }
        w
    }

    fn error(&self, e: String) {
        if let Ok(mut s) = self.shared.lock() {
            s.error = Some(e);
        }
        (self.repaint)(true);
    }

    fn message(&self, m: String) {
        if let Ok(mut s) = self.shared.lock() {
            s.message = Some(m);
        }
        (self.repaint)(true);
    }

    fn restart_tracks(&mut self) {
        self.segment = None;
        self.mix_sums = None;
        self.rms_track.clear();
        self.sigma_track.clear();
        self.error_track.clear();
        self.started = Instant::now();
        self.plan = None;
        self.last_plan = Instant::now() - Duration::from_secs(10);
    }

    /// Change the renderer's settings. A change of counts that keeps the moments first
    /// keeps the iterations so far as the image's earlier part (`segment`); one that
    /// restarts the render restarts the tracks too (and drops that part).
    fn update_settings(&mut self, s: Settings) -> anyhow::Result<()> {
        let Some(r) = &mut self.renderer else {
            return Ok(());
        };
        let (restarts, counts) = (r.settings.restarts_at(&s), r.settings.counts_differ(&s));
        let kept =
            (counts && !restarts && r.iteration > 0 && r.history.len() as u64 == r.iteration)
                .then(|| crate::analysis::mixture::Segment::of(r));
        r.update(s)?;
        // A radius choice was made at the settings before (its pilots were centred there).
        self.radius_choice = None;
        if restarts {
            self.restart_tracks();
        } else if kept.is_some() {
            self.segment = kept;
        }
        Ok(())
    }

    /// The image with the iterations before the last change of counts kept, combined with
    /// those after it by the law's weights, once the region's sums are known and iterations
    /// followed the change; None: the image is the plain mean.
    fn kept_image(&self) -> Option<crate::analysis::mixture::Mixture> {
        let r = self.renderer.as_ref()?;
        match (&self.segment, &self.mix_sums) {
            (Some(seg), Some(sums)) if r.iteration > seg.counts.len() as u64 => {
                Some(crate::analysis::mixture::combine(r, seg, sums))
            }
            _ => None,
        }
    }

    /// Apply one command; returns false on shutdown.
    fn apply(&mut self, c: Command) -> bool {
        // Long: one match arm per command; each arm is short.
        // A change the user makes ends Apply's steps, and the radius choice made before it
        // (its pilots were centred on the settings and the region it changes).
        if matches!(
            c,
            Command::Settings(_) | Command::Reset | Command::LoadScene(_) | Command::Region(_)
        ) {
            self.stepping = None;
            self.radius_choice = None;
        }
        match c {
            Command::Shutdown => return false,
            Command::Pause => self.paused = true,
            Command::Resume => self.paused = false,
            Command::Target(t) => self.target = t,
            Command::Goal(g) => {
                let it = self.renderer.as_ref().map_or(0, |r| r.iteration);
                self.goal = GoalState {
                    goal: g,
                    from_iteration: it,
                    ..Default::default()
                };
                self.goal_start = (it, Instant::now());
                if g != Goal::None {
                    self.paused = false;
                }
            }
            Command::Reset => {
                if let Some(r) = &mut self.renderer {
                    r.reset();
                }
                self.restart_tracks();
            }
            Command::Region(roi) => {
                self.restart_schedule |= self.region != Some(roi);
                self.region = Some(roi);
                self.plan = None;
                self.last_plan = Instant::now() - Duration::from_secs(10);
            }
            Command::Settings(s) => {
                if let Err(e) = self.update_settings(s) {
                    self.error(format!("{e:#}"));
                }
            }
            Command::ChooseRadius(budget) => self.choose_radius(budget),
            // With a radius choice that recommends another radius, Apply renders at it and
            // its counts there (a restart: every iteration estimates another image).
            Command::ApplySuggestion {
                per_pixel: false,
                radius: Some(shown),
            } if self.radius_settings(shown).is_some() => {
                let s = self.radius_settings(shown).expect("checked");
                self.stepping = None;
                self.radius_choice = None;
                if let Err(e) = self.update_settings(s) {
                    self.error(format!("{e:#}"));
                }
            }
            Command::ApplySuggestion { per_pixel, .. } => {
                // The uniform Apply goes on by itself, as `suggest --rounds` does.
                self.stepping = match (&self.renderer, per_pixel) {
                    (Some(r), false) => Some((APPLY_STEPS, r.iteration)),
                    _ => None,
                };
                if let (Some(r), Some((sug, map))) = (&self.renderer, &self.plan) {
                    let mut s = r.settings.clone();
                    match (per_pixel, map) {
                        (true, Some(pp)) => {
                            s.nf = pp.nf;
                            s.nb_map = Some(Arc::new(pp.nb.clone()));
                        }
                        _ => {
                            s.nf = sug.nf;
                            s.nb = sug.nb;
                            s.nb_map = None;
                        }
                    }
                    if let Err(e) = self.update_settings(s) {
                        self.error(format!("{e:#}"));
                    }
                }
            }
            Command::LoadReference(path) => match &self.renderer {
                Some(r) => {
                    match crate::analysis::reference::load_reference(&path, r.width, r.height) {
                        Ok(rf) => {
                            self.set_reference(RefImage {
                                name: path.display().to_string(),
                                data: Arc::new(rf),
                                run: None,
                            });
                            self.message(format!("A: {}", path.display()));
                        }
                        Err(e) => self.error(format!("{e:#}")),
                    }
                }
                None => self.error("no image to compare with: no scene is loaded".into()),
            },
            Command::PinReference => match &self.renderer {
                Some(r) if r.iteration > 0 => {
                    let name = format!("pinned at iteration {}", r.iteration);
                    let rf = crate::analysis::reference::Reference::from_run(
                        &r.accum, r.width, r.height,
                    );
                    self.set_reference(RefImage {
                        name: name.clone(),
                        data: Arc::new(rf),
                        run: Some(r.run),
                    });
                    self.message(format!("A: {name}"));
                }
                _ => self.error("nothing to pin yet: no iteration has finished".into()),
            },
            Command::ClearReference => {
                self.reference = None;
                self.reference_error = None;
                self.error_track.clear();
            }
            Command::ShowTails(shown) => {
                self.tails_shown = shown;
                if !shown {
                    self.tail_map = None;
                }
            }
            Command::LoadScene(name) => match crate::scene::open_scene(&name, None, None) {
                Ok(scene) => {
                    // What was said of the last scene (a save, a pin) does not carry over.
                    if let Ok(mut sh) = self.shared.lock() {
                        sh.message = None;
                    }
                    if !scene.notes.is_empty() {
                        self.message(scene.notes.join("; "));
                    }
                    let scene = Arc::new(scene);
                    let s = Settings::from_scene(&scene);
                    match Renderer::new(scene, s) {
                        Ok(r) => {
                            // A stays if it fits the new image (the same scene reloaded).
                            if self.reference.as_ref().is_some_and(|a| {
                                (a.data.width, a.data.height) != (r.width, r.height)
                            }) {
                                self.reference = None;
                                self.reference_error = None;
                                self.message(
                                    "A cleared: the new scene's image has another size".into(),
                                );
                            }
                            self.renderer = Some(r);
                            self.region = None;
                            self.restart_tracks();
                            if let Ok(mut sh) = self.shared.lock() {
                                sh.error = None;
                                sh.latest = None;
                            }
                        }
                        Err(e) => self.error(format!("{name}: {e:#}")),
                    }
                }
                Err(e) => self.error(format!("{e:#}")),
            },
            Command::SaveExr(dir) => match &self.renderer {
                Some(r) => {
                    let path = dir.join(format!("bdpm-snapshot-{:05}.exr", r.iterations_run()));
                    let seconds = self.started.elapsed().as_secs_f64();
                    // The image as shown: with the iterations before a change of counts kept.
                    let written = match self.kept_image() {
                        Some(m) => crate::output::exr::prepare_mixture(
                            r,
                            &path,
                            seconds,
                            (&m.image, (m.pilot_iterations, m.pilot_weight)),
                            Default::default(),
                        )
                        .and_then(|p| p.commit()),
                        None => crate::output::exr::write_exr(r, &path, seconds),
                    };
                    match written {
                        Ok(()) => self.message(format!("saved {}", path.display())),
                        Err(e) => self.error(format!("{e:#}")),
                    }
                }
                None => self.error("nothing to save: no scene is loaded".into()),
            },
        }
        true
    }

    fn set_reference(&mut self, a: RefImage) {
        self.reference = Some(a);
        self.error_track.clear();
        // The statistics at once: the error against the new A.
        self.last_plan = Instant::now() - Duration::from_secs(10);
    }

    fn run(mut self, rx: Receiver<Command>) {
        loop {
            // Commands: wait while idle, never while rendering.
            let idle = self.paused || self.renderer.is_none();
            let first = if idle {
                match rx.recv_timeout(Duration::from_millis(200)) {
                    Ok(c) => Some(c),
                    Err(RecvTimeoutError::Timeout) => None,
                    Err(RecvTimeoutError::Disconnected) => return,
                }
            } else {
                rx.try_recv().ok()
            };
            let mut changed = false;
            if let Some(c) = first {
                changed = true;
                if !self.apply(c) {
                    return;
                }
                while let Ok(c) = rx.try_recv() {
                    if !self.apply(c) {
                        return;
                    }
                }
            }
            let mut iterated = false;
            if !self.paused {
                if let Some(r) = &mut self.renderer {
                    if std::mem::take(&mut self.restart_schedule) {
                        r.restart_schedule();
                    }
                    match std::panic::catch_unwind(AssertUnwindSafe(|| r.iterate())) {
                        Ok(_) => iterated = true,
                        Err(p) => {
                            let msg = format!(
                                "the renderer failed: {}; load a scene to go on",
                                panic_text(&*p)
                            );
                            self.renderer = None;
                            self.error(msg);
                        }
                    }
                }
            }
            // An iteration or time goal is judged after every iteration, so the render stops
            // at it exactly.
            let goal_due = iterated
                && self.goal.reached.is_none()
                && match (self.goal.goal, &self.renderer) {
                    (Goal::Iterations(n), Some(r)) => r.iteration >= self.goal_start.0 + n,
                    (Goal::Seconds(t), _) => self.goal_start.1.elapsed().as_secs_f64() >= t,
                    _ => false,
                };
            if (iterated && self.last_publish.elapsed() >= (self.pace)()) || changed || goal_due {
                self.publish(if changed {
                    Publish::AfterCommand
                } else {
                    Publish::Periodic
                });
                self.step_toward_optimum();
            }
        }
    }
}

trait TrackTrim {
    fn trim(&mut self, max: usize);
}

impl<T> TrackTrim for Vec<T> {
    fn trim(&mut self, max: usize) {
        if self.len() > max {
            // Keep every other point of the older half: the log-time charts stay readable.
            let keep: Vec<usize> = (0..self.len())
                .filter(|&i| i >= self.len() / 2 || i % 2 == 0)
                .collect();
            let mut k = 0;
            self.retain(|_| {
                let r = keep.binary_search(&k).is_ok();
                k += 1;
                r
            });
        }
    }
}
