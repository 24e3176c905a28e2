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
/// snapshot costs the worker about 1.5 ms at 160x160 (the per-pixel noise and moments in
/// one parallel pass, the image), 4 a second (README).
pub const PUBLISH_EVERY: Duration = Duration::from_millis(250);

pub use super::snapshot::*;

/// Steps Apply takes by itself after the first (`suggest --rounds` 4 is the first and three more).
const APPLY_STEPS: u32 = 3;
/// Iterations at the applied counts before the next step is judged: the statistics and the
/// timing model then hold the new counts.
const STEP_ITERATIONS: u64 = 24;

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
        let _ = self.tx.send(Command::Shutdown);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Start the worker on `scene`; `repaint` is called after each publication.
pub fn spawn(
    scene: Option<Arc<Scene>>,
    settings: Option<Settings>,
    repaint: impl Fn() + Send + 'static,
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
                Ok(pool) => {
                    pool.install(|| Worker::new(sh, scene, settings, Box::new(repaint)).run(rx))
                }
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
    repaint: Box<dyn Fn() + Send>,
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
    error_track: Vec<ErrorPoint>,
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
        repaint: Box<dyn Fn() + Send>,
    ) -> Self {
        let now = Instant::now();
        let mut w = Worker {
            shared,
            renderer: None,
            paused: false,
            region: None,
            target: 0.01,
            repaint,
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
            error_track: Vec::new(),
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
        (self.repaint)();
    }

    fn message(&self, m: String) {
        if let Ok(mut s) = self.shared.lock() {
            s.message = Some(m);
        }
        (self.repaint)();
    }

    fn restart_tracks(&mut self) {
        self.rms_track.clear();
        self.sigma_track.clear();
        self.error_track.clear();
        self.started = Instant::now();
        self.plan = None;
        self.last_plan = Instant::now() - Duration::from_secs(10);
    }

    /// Apply one command; returns false on shutdown.
    fn apply(&mut self, c: Command) -> bool {
        // Long: one match arm per command; each arm is short.
        // A change the user makes ends Apply's steps.
        if matches!(
            c,
            Command::Settings(_) | Command::Reset | Command::LoadScene(_)
        ) {
            self.stepping = None;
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
                if let Some(r) = &mut self.renderer {
                    let resets = s.radius != r.settings.radius
                        || s.diffuse_depth != r.settings.diffuse_depth
                        || s.seed != r.settings.seed
                        || s.max_length != r.settings.max_length
                        || s.integrator != r.settings.integrator;
                    match r.update(s) {
                        Ok(()) => {
                            if resets {
                                self.restart_tracks();
                            }
                        }
                        Err(e) => self.error(format!("{e:#}")),
                    }
                }
            }
            Command::ApplySuggestion { per_pixel } => {
                // The uniform Apply goes on by itself, as `suggest --rounds` does.
                self.stepping = match (&self.renderer, per_pixel) {
                    (Some(r), false) => Some((APPLY_STEPS, r.iteration)),
                    _ => None,
                };
                if let (Some(r), Some((sug, map))) = (&mut self.renderer, &self.plan) {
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
                    if let Err(e) = r.update(s) {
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
                    match crate::output::exr::write_exr(
                        r,
                        &path,
                        self.started.elapsed().as_secs_f64(),
                    ) {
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
            if (iterated && self.last_publish.elapsed() >= PUBLISH_EVERY) || changed || goal_due {
                self.publish(if changed {
                    Publish::AfterCommand
                } else {
                    Publish::Periodic
                });
                self.step_toward_optimum();
            }
        }
    }

    /// After Apply: once a plan has been made from `STEP_ITERATIONS` iterations at the
    /// applied counts, apply it again while it is recommended and ends on the edge of the
    /// box the timing model is trusted in (the optimum lies beyond), at most `APPLY_STEPS`
    /// times, saying each step; stop, saying why, otherwise.
    fn step_toward_optimum(&mut self) {
        let Some((left, at)) = self.stepping else {
            return;
        };
        let Some(r) = &mut self.renderer else {
            self.stepping = None;
            return;
        };
        if self.plan_at < at + STEP_ITERATIONS {
            return;
        }
        let Some((sug, _)) = &self.plan else {
            self.stepping = None;
            return;
        };
        if sug.recommended && sug.at_trust_edge && left > 0 {
            let mut s = r.settings.clone();
            s.nf = sug.nf;
            s.nb = sug.nb;
            s.nb_map = None;
            let msg = format!(
                "Apply, step {}: NF {}, NB {} ({})",
                APPLY_STEPS - left + 2,
                sug.nf,
                sug.nb,
                sug.decided_by
            );
            match r.update(s) {
                Ok(()) => {
                    self.stepping = Some((left - 1, r.iteration));
                    self.message(msg);
                }
                Err(e) => {
                    self.stepping = None;
                    self.error(format!("{e:#}"));
                }
            }
        } else {
            let msg = format!(
                "Apply: the steps end at NF {}, NB {} ({})",
                r.settings.nf,
                r.settings.nb,
                sug.recommendation()
            );
            self.stepping = None;
            self.message(msg);
        }
    }

    /// Publish a snapshot. The region statistics (jackknifed over blocks and pairs of
    /// blocks), the suggestion and (while its view is shown) the tail map are recomputed
    /// about once a second (less often where they cost more than 12.5 ms), or at once after
    /// any command (`Publish::AfterCommand`) or a new region.
    fn publish(&mut self, why: Publish) {
        // Long: a snapshot is assembled in one place, in the order its parts depend on each
        // other (noise, the analysis when due, the tracks, the goal), under one timing of its
        // own cost.
        let changed = why == Publish::AfterCommand;
        let Some(r) = &self.renderer else { return };
        let (w, h) = (r.width, r.height);
        let region = self.region.unwrap_or([0, 0, w, h]);
        let (moments, noise) = r.moments_and_noise();
        // At most an eightieth of the worker's time goes to them: the render waits meanwhile
        // (at 160x160 they take about 85 ms on two cores, 120 ms with the tail map, so
        // they are recomputed every 7-10 s; a change or a new region recomputes them at once).
        let every = Duration::from_secs(1).max(self.stats_cost * 80);
        let due = changed
            || self.last_plan.elapsed() >= every
            || self.stats.as_ref().is_none_or(|s| s.0 != region);
        let t0 = Instant::now();
        let model = timing::fit(&r.history[r.history.len().saturating_sub(64)..]);
        // The analysis every caller shares (analysis::report), when it is due.
        let mut reference_result = None;
        if due {
            let plan_options = plan::PlanOptions {
                roi: region,
                absolute: false,
                target_rms: self.target,
                per_pixel: true,
            };
            let reference = self.reference.as_ref().map(|a| {
                let nested = a.run == Some(r.run) || (a.run.is_none() && a.data.nested_in(r));
                (a.data.as_ref(), nested)
            });
            let options = crate::analysis::report::ReportOptions {
                roi: region,
                stats: true,
                plan: match (r.iteration >= 2, &model) {
                    (true, Some(m)) => Some((m, plan_options)),
                    _ => None,
                },
                reference,
            };
            let planned = options.plan.is_some();
            let report = crate::analysis::report::Report::of(r, &options);
            // A reference that cannot be compared with says why; the rest of the analysis stands.
            reference_result = match (&report.reference, &report.reference_problem) {
                (Some(e), _) => Some(Ok(*e)),
                (None, Some(p)) => Some(Err(p.clone())),
                _ => None,
            };
            let flagged = !report.stats.terms_reliable();
            self.stats = Some((region, report.stats));
            // A term newly flagged: back to gathering every iteration (the flags, not the
            // standard errors, drive the schedule: see render::Schedule).
            self.restart_schedule |= flagged && !self.flagged;
            self.flagged = flagged;
            if planned {
                self.plan = report.plan.map(|p| (p.suggestion, p.map));
                self.plan_at = r.iteration;
            }
        }
        let region_stats = self.stats.as_ref().map(|s| s.1).unwrap_or_default();
        if due {
            if self.tails_shown {
                self.tail_map = Some(Arc::new(r.tail_map()));
            }
            self.last_plan = Instant::now();
            self.stats_cost = t0.elapsed();
        }
        let elapsed = self.started.elapsed().as_secs_f64();
        if due {
            self.reference_error = None;
            if let (Some(a), Some(e)) = (&self.reference, reference_result) {
                let rf = &a.data;
                match e {
                    Err(err) => self.error(format!("A: {err}")),
                    Ok(e) => {
                        // The variance the components predict for the image, weighted as the error is.
                        let (mut pv, mut np) = (0.0, 0usize);
                        for q in r.roi_pixels(region) {
                            let p = &noise[q];
                            np += 1;
                            if let (Some(v), true) = (p.var_predicted, p.iterations > 0.0) {
                                pv += v.max(0.0) / p.iterations / (rf.y[q] * rf.y[q] + e.eps);
                            }
                        }
                        if let (Some(m), Some(v), Some(b)) =
                            (e.rel_mse.value, e.variance.value, e.bias2.value)
                        {
                            self.error_track.push(ErrorPoint {
                                seconds: elapsed,
                                rel_mse: m,
                                variance: v,
                                bias2: b,
                                bias2_se: e.bias2.se.unwrap_or(f64::NAN),
                                predicted_variance: pv / np.max(1) as f64,
                                reference_variance: e.reference_variance,
                            });
                        }
                        self.reference_error = Some(e);
                    }
                }
            }
        }
        let (g_it, g_t) = (
            r.iteration.saturating_sub(self.goal_start.0),
            self.goal_start.1.elapsed().as_secs_f64(),
        );
        let per_it = if g_it > 0 { g_t / g_it as f64 } else { 0.0 };
        // Final-image rms so far: measured from Var(S)/NI, predicted from sigma^2 / NI.
        // The weights are the region statistics' own (noise/region.rs `rel_weight`).
        let mut meas = (0.0, 0usize);
        let mut pred = (0.0, 0usize);
        let lit: Vec<f64> = r
            .roi_pixels(region)
            .map(|q| noise[q].l)
            .filter(|&l| l > 0.0)
            .collect();
        let lbar = lit.iter().sum::<f64>() / lit.len().max(1) as f64;
        for q in r.roi_pixels(region) {
            let p = &noise[q];
            if p.l > 0.0 && p.iterations >= 2.0 {
                let wt = crate::noise::region::rel_weight(p.l, lbar);
                if let Some(v) = p.var_measured {
                    meas.0 += v / p.iterations * wt;
                    meas.1 += 1;
                }
                if let Some(v) = p.var_predicted {
                    pred.0 += v.max(0.0) / p.iterations * wt;
                    pred.1 += 1;
                }
            }
        }
        let rms_now = (meas.1 > 0).then(|| (meas.0 / meas.1 as f64).sqrt());
        if self.goal.reached.is_none() {
            let g = &mut self.goal;
            g.held = false;
            let reached = match g.goal {
                Goal::None => None,
                Goal::Iterations(n) => {
                    g.progress = Some((g_it as f64 / n.max(1) as f64).min(1.0));
                    g.eta = Some(per_it * n.saturating_sub(g_it) as f64);
                    (g_it >= n).then(|| format!("{n} iterations"))
                }
                Goal::Seconds(sec) => {
                    g.progress = Some((g_t / sec).min(1.0));
                    g.eta = Some((sec - g_t).max(0.0));
                    (g_t >= sec).then(|| format!("{sec} s"))
                }
                Goal::Rms(t) => match rms_now {
                    Some(now) => {
                        // rms falls as 1/sqrt(time): the time to go is t_so_far ((now/t)^2 - 1).
                        g.progress = Some((t / now).powi(2).min(1.0));
                        g.eta = Some((elapsed * ((now / t).powi(2) - 1.0)).max(0.0));
                        let met = now <= t;
                        g.held = met && !region_stats.terms_reliable();
                        (met && !g.held).then(|| format!("relative rms {now:.4} <= {t}"))
                    }
                    None => None,
                },
            };
            if let Some(what) = reached {
                g.reached = Some(what);
                g.eta = Some(0.0);
                self.paused = true;
            }
        }
        if meas.1 > 0 && pred.1 > 0 {
            self.rms_track.push(RmsPoint {
                seconds: elapsed,
                measured: (meas.0 / meas.1 as f64).sqrt(),
                predicted: (pred.0 / pred.1 as f64).sqrt(),
            });
        }
        if let (true, Some(p), Some(m)) = (
            due,
            region_stats.sigma_predicted.value,
            region_stats.sigma_measured.value,
        ) {
            self.sigma_track.push(SigmaPoint {
                iteration: r.iteration,
                predicted: p,
                measured: m,
            });
        }
        for t in [
            &mut self.rms_track as &mut dyn TrackTrim,
            &mut self.sigma_track,
            &mut self.error_track,
        ] {
            t.trim(2000);
        }
        let nb: Vec<u32> = (0..r.accum.len()).map(|p| r.nb_at(p)).collect();
        let memory = crate::render::memory_estimate(
            &r.scene,
            &r.settings,
            w,
            h,
            rayon::current_num_threads(),
            r.held(),
            u64::MAX,
        ) + (w as u64 * h as u64) * crate::render::snapshot_pixel_bytes();
        self.seq += 1;
        let snap = Snapshot {
            seq: self.seq,
            scene: r.scene.name.clone(),
            width: w,
            height: h,
            iteration: r.iteration,
            elapsed,
            settings: r.settings.clone(),
            image: r.mean_image(),
            noise,
            moments,
            nb,
            history: r.history[r.history.len().saturating_sub(200)..].to_vec(),
            samples_per_pixel: r
                .history
                .iter()
                .map(|h| h.counts.camera_paths as f64)
                .sum::<f64>()
                / (w as f64 * h as f64).max(1.0),
            model,
            suggestion: self.plan.as_ref().map(|p| p.0.clone()),
            starvation: self
                .plan
                .as_ref()
                .and_then(|p| p.1.as_ref().map(|m| m.starvation.clone())),
            region,
            region_stats,
            tail_map: self.tail_map.clone(),
            rms_track: self.rms_track.clone(),
            sigma_track: self.sigma_track.clone(),
            memory_bytes: memory,
            paused: self.paused,
            goal: self.goal.clone(),
            reference: self.reference.clone(),
            reference_error: self.reference_error,
            error_track: self.error_track.clone(),
        };
        if let Ok(mut s) = self.shared.lock() {
            s.latest = Some(Arc::new(snap));
        }
        self.last_publish = Instant::now();
        (self.repaint)();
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
