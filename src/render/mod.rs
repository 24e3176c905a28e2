//! One progressive renderer: settings, per-pixel accumulators, and the iteration that runs
//! the four timed phases (light tracing, photon-map build, camera tracing, merging).

use crate::noise::{Accum, BlockSums, Estimator, PixelAccum, PixelNoise, RegionStats, BLOCKS};
pub use crate::scene::Schedule;
use crate::scene::{luminance, Scene};
use crate::trace::camera_pass::{
    render_row, CameraSettings, PassCounters, PixelSample, Scratch, GROUP_PATHS,
};
use crate::trace::light_paths::MergeRecord;
use crate::trace::light_paths::{trace_light_paths_into, LightPaths, LightSettings};
use crate::trace::path_tracer;
use crate::trace::photon_map::PhotonMap;
use anyhow::{bail, Result};
use rayon::prelude::*;
use serde::Serialize;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// The render threads: `threads` of them (default: one per core), each running `start` first
/// (the viewer lowers their priority there). The one way every front end builds its pool.
pub fn thread_pool(
    threads: Option<usize>,
    start: impl Fn(usize) + Send + Sync + 'static,
) -> Result<rayon::ThreadPool> {
    let n = threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .start_handler(start)
        .build()
        .map_err(|e| anyhow::anyhow!("cannot start {n} render threads: {e}"))
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Integrator {
    Bdpm,
    Path,
}

/// What the user set. A change of radius, depth, max length, integrator or seed resets
/// the accumulators; a change of NF or NB keeps the components.
#[derive(Clone, Debug, PartialEq)]
pub struct Settings {
    pub nf: u64,
    pub nb: u32,
    /// Per-pixel camera path counts (overrides `nb` where present).
    pub nb_map: Option<Arc<Vec<u32>>>,
    pub radius: f32,
    pub diffuse_depth: u32,
    pub max_length: u32,
    pub seed: u64,
    pub integrator: Integrator,
    pub estimator: Estimator,
    /// Gather the noise components (off only to measure their cost).
    pub stats: bool,
    /// When to gather them: every iteration, or thinned once they are precise (`Schedule`).
    pub schedule: Schedule,
}

/// The mean of an NB map.
pub fn map_mean(m: &[u32]) -> f64 {
    m.iter().map(|&x| x as f64).sum::<f64>() / m.len().max(1) as f64
}

impl Settings {
    /// Whether going from these settings to `new` restarts the render (the radius, the
    /// depths, the integrator or the seed change what every iteration estimates).
    pub fn restarts_at(&self, new: &Settings) -> bool {
        new.radius != self.radius
            || new.diffuse_depth != self.diffuse_depth
            || new.max_length != self.max_length
            || new.integrator != self.integrator
            || new.seed != self.seed
    }

    /// Whether `new` has other ray counts (NF, NB or the NB map): the moments are kept.
    pub fn counts_differ(&self, new: &Settings) -> bool {
        new.nf != self.nf || new.nb != self.nb || new.nb_map != self.nb_map
    }

    /// Camera paths per pixel per iteration, averaged over the image (the NB map's mean).
    pub fn mean_nb(&self) -> f64 {
        self.nb_map
            .as_deref()
            .map_or(self.nb as f64, |m| map_mean(m))
    }

    /// The scene file's `[render]` defaults, and bdpm's where the scene is silent.
    pub fn from_scene(scene: &Scene) -> Settings {
        let d = &scene.defaults;
        let radius = d
            .radius
            .unwrap_or_else(|| d.radius_rel.unwrap_or(0.008333) * scene.size() as f64);
        Settings {
            nf: d.nf.unwrap_or(100_000),
            nb: d.nb.map(|x| x.min(u32::MAX as u64) as u32).unwrap_or(4),
            nb_map: None,
            radius: radius as f32,
            diffuse_depth: d.diffuse_depth.unwrap_or(1),
            max_length: d.max_length.unwrap_or(10),
            seed: d.seed.unwrap_or(1),
            integrator: Integrator::Bdpm,
            estimator: Estimator::U,
            stats: true,
            schedule: d.components.unwrap_or_default(),
        }
    }
}

#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct PhaseSeconds {
    pub total: f64,
    pub light: f64,
    pub build: f64,
    pub camera: f64,
    pub merge: f64,
}

#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Counts {
    pub light_paths: u64,
    pub photons: u64,
    pub camera_paths: u64,
    pub merge_queries: u64,
    pub photons_found: u64,
}

#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct IterationStats {
    pub iteration: u64,
    pub nf: u64,
    pub seconds: PhaseSeconds,
    pub counts: Counts,
    /// A signal stopped the camera pass inside this iteration: only some pixels hold it
    /// (each pixel's statistics count its own iterations).
    pub partial: bool,
    /// The iteration wrote a block plane of the accumulators for the first time: its pages
    /// were faulted in and zeroed then (`Accum::new`), a cost the later iterations do not
    /// pay. The timing model leaves such iterations out where it has others.
    pub first_touch: bool,
}

mod memory;
pub use memory::*;

pub use crate::scene::MAX_LENGTH;

/// Side of the tiles over which the per-pixel tail map pools its draws.
pub const TAIL_TILE: u32 = 8;

pub struct Renderer {
    pub scene: Arc<Scene>,
    pub settings: Settings,
    pub width: u32,
    pub height: u32,
    pub accum: Accum,
    /// The next iteration's number (it keys the random streams and the blocks).
    pub iteration: u64,
    /// The number of the first iteration this renderer ran (`start_at`; 0 unless a shard).
    pub first_iteration: u64,
    /// The iteration the component schedule last restarted at (the counts or the schedule
    /// changed, or `restart_schedule`); it counts from here.
    pub counts_since: u64,
    pub history: Vec<IterationStats>,
    /// This run's identity in the process: new with every renderer and every reset, so that
    /// an image pinned from it is known to be an earlier state of the same run.
    pub run: u64,
    /// The light paths and photon map of the last iteration, kept so that the next one
    /// reuses their memory.
    buffers: Buffers,
}

#[derive(Default)]
struct Buffers {
    paths: LightPaths,
    map: PhotonMap,
    /// One camera-pass scratch per worker thread, kept from row to row and iteration to
    /// iteration (each thread locks only its own).
    scratch: Vec<Mutex<Scratch>>,
}

/// A new run identity (`Renderer::run`).
fn next_run() -> u64 {
    static RUNS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    RUNS.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
}

impl Renderer {
    /// What the renderer holds after its iterations so far, for `memory_estimate` (None
    /// before the first): the most photons an iteration held, and the bytes its camera-pass
    /// scratch has reserved.
    pub fn held(&self) -> Option<Held> {
        let photons = self.history.iter().map(|h| h.counts.photons).max()?;
        let scratch = self
            .buffers
            .scratch
            .iter()
            .map(|s| s.lock().map_or(0, |s| s.bytes()))
            .sum();
        Some(Held {
            photons,
            scratch,
            planes: self.accum.planes_written() as u64,
            own_planes: self.accum.planes_with_own_counts() as u64,
        })
    }

    pub fn new(scene: Arc<Scene>, settings: Settings) -> Result<Renderer> {
        let (width, height) = (scene.camera.width, scene.camera.height);
        validate(&scene, &settings, width, height)?;
        let accum = Accum::try_new((width * height) as usize)?;
        Renderer::from_accum(scene, settings, accum, 0, 0)
    }

    /// Start at iteration `k` instead of 0 (a shard of a longer render, `shard.rs`): the
    /// iterations draw the random numbers and fill the blocks that iterations k, k + 1, ...
    /// of one long run would, and the component schedule counts from iteration 0 as that
    /// run's does. Only before the first iteration.
    pub fn start_at(&mut self, k: u64) -> Result<()> {
        if !self.history.is_empty() || self.iteration != self.first_iteration {
            bail!("start_at is only allowed before the first iteration");
        }
        if k > MAX_FIRST_ITERATION {
            bail!("the first iteration must be at most 2^62 (got {k})");
        }
        self.iteration = k;
        self.first_iteration = k;
        self.counts_since = 0;
        Ok(())
    }

    /// A renderer over accumulators filled elsewhere (merged shards), for reading only.
    pub fn from_accum(
        scene: Arc<Scene>,
        settings: Settings,
        accum: Accum,
        first_iteration: u64,
        iterations: u64,
    ) -> Result<Renderer> {
        let (width, height) = (scene.camera.width, scene.camera.height);
        if accum.len() != (width as usize) * (height as usize) {
            bail!("{} accumulators for a {width}x{height} image", accum.len());
        }
        Ok(Renderer {
            accum,
            scene,
            settings,
            width,
            height,
            iteration: first_iteration + iterations,
            first_iteration,
            counts_since: 0,
            history: Vec::new(),
            run: next_run(),
            buffers: Buffers::default(),
        })
    }

    /// Iterations this renderer has run.
    pub fn iterations_run(&self) -> u64 {
        self.iteration - self.first_iteration
    }

    /// Change settings between iterations; resets what the change invalidates.
    pub fn update(&mut self, s: Settings) -> Result<()> {
        validate(&self.scene, &s, self.width, self.height)?;
        let old = &self.settings;
        let reset = old.restarts_at(&s);
        let counts_changed = old.counts_differ(&s);
        if reset {
            self.reset();
        } else if counts_changed || s.schedule != old.schedule {
            self.accum.restart_measured();
            self.counts_since = self.iteration;
        }
        self.settings = s;
        Ok(())
    }

    /// Gather the components on every iteration again, as after a change of counts, the
    /// moments and the measured variance kept: the viewer calls it when the region changes
    /// or a term's tail diagnosis flags it (decisions the thinned rounds would serve late).
    pub fn restart_schedule(&mut self) {
        self.counts_since = self.iteration;
    }

    pub fn reset(&mut self) {
        // Fresh zeroed memory rather than writing every accumulator: untouched pages cost
        // nothing until the next iteration writes them (500 MB at 512x512).
        let n = self.accum.len();
        self.accum = Accum::default(); // the old buffers freed before the new are taken
        self.accum = Accum::new(n);
        self.iteration = 0;
        self.first_iteration = 0;
        self.counts_since = 0;
        self.history.clear();
        self.run = next_run();
    }

    #[inline]
    pub fn nb_at(&self, p: usize) -> u32 {
        match &self.settings.nb_map {
            Some(m) => m[p],
            None => self.settings.nb,
        }
    }

    /// Run one iteration on the current rayon pool.
    pub fn iterate(&mut self) -> IterationStats {
        // Long: the iteration's phases in order (light paths, photon map, camera pass,
        // accumulation), each timed, sharing the renderer's buffers.
        let t_start = Instant::now();
        let s = self.settings.clone();
        let scene = self.scene.clone();
        let w = self.width;
        let it = self.iteration;
        let nb_map = s.nb_map.clone();
        let nb_of = move |p: usize| nb_map.as_ref().map_or(s.nb, |m| m[p]);
        let mut st = IterationStats {
            iteration: self.iteration,
            nf: s.nf,
            first_touch: !self.accum.written(crate::noise::block_of(it)),
            ..Default::default()
        };
        match s.integrator {
            Integrator::Bdpm => {
                let t0 = Instant::now();
                let buf = &mut self.buffers;
                trace_light_paths_into(
                    &scene,
                    &LightSettings {
                        nf: s.nf,
                        max_length: s.max_length,
                        diffuse_depth: s.diffuse_depth,
                        seed: s.seed,
                        iteration: self.iteration,
                    },
                    &mut buf.paths,
                );
                let t1 = Instant::now();
                // A signal during the light paths: the iteration is abandoned before any
                // pixel holds it (the light paths check it chunk by chunk).
                if crate::signal::interrupted().is_some() {
                    st.seconds.total = t_start.elapsed().as_secs_f64();
                    return st;
                }
                st.counts.light_paths = buf.paths.paths;
                st.counts.photons = buf.paths.len() as u64;
                buf.map.rebuild(&buf.paths, s.radius);
                let map = &buf.map;
                let t2 = Instant::now();
                let cs = CameraSettings {
                    nf: s.nf,
                    diffuse_depth: s.diffuse_depth,
                    max_length: s.max_length,
                    seed: s.seed,
                    iteration: self.iteration,
                    stats: s.stats && s.schedule.gathers(self.iteration - self.counts_since),
                };
                // One row per job: rayon then balances the threads to the last row (a
                // scratch per job, as map_init gives, split the image into ~10 jobs on two
                // threads, and the last left a thread idle for up to a tenth of the image).
                let threads = rayon::current_num_threads();
                if buf.scratch.len() < threads {
                    buf.scratch.resize_with(threads, Default::default);
                }
                let scratch = &buf.scratch;
                let counters = self
                    .accum
                    .rows_mut(w as usize, it)
                    .with_max_len(1)
                    .enumerate()
                    .map(|(y, mut row)| {
                        let worker = rayon::current_thread_index().unwrap_or(0) % scratch.len();
                        let mut guard = scratch[worker].lock().unwrap_or_else(|e| e.into_inner());
                        let scr = &mut *guard;
                        let mut c = PassCounters::default();
                        let nb = |x: u32| nb_of(y * w as usize + x as usize);
                        let out = |x: u32, px: PixelSample| {
                            let (acc, b) = row.pixel(x as usize);
                            match &px.estimates {
                                Some(e) => acc.add(b, px.rgb, e),
                                None => acc.add_image(b, px.rgb, lum3(px.rgb), px.nested),
                            }
                        };
                        render_row(&scene, map, &cs, y as u32, w, nb, scr, &mut c, out);
                        c
                    })
                    .reduce(PassCounters::default, PassCounters::merged);
                self.accum.finish();
                let t3 = Instant::now();
                let wall = (t3 - t2).as_secs_f64();
                let cpu = counters.camera_seconds + counters.merge_seconds;
                let frac = if cpu > 0.0 {
                    counters.camera_seconds / cpu
                } else {
                    0.5
                };
                st.seconds.light = (t1 - t0).as_secs_f64();
                st.seconds.build = (t2 - t1).as_secs_f64();
                st.seconds.camera = wall * frac;
                st.seconds.merge = wall * (1.0 - frac);
                st.counts.camera_paths = counters.camera_paths;
                st.counts.merge_queries = counters.merge_queries;
                st.counts.photons_found = counters.photons_found;
                st.partial = counters.skipped;
            }
            Integrator::Path => {
                let t0 = Instant::now();
                let paths: u64 = self
                    .accum
                    .rows_mut(w as usize, it)
                    .enumerate()
                    .map(|(y, mut row)| {
                        let mut paths = 0u64;
                        for x in 0..row.len() {
                            let (acc, b) = row.pixel(x);
                            let n = nb_of(y * w as usize + x);
                            let c = path_tracer::render_pixel(
                                &scene,
                                s.seed,
                                it,
                                x as u32,
                                y as u32,
                                n,
                                s.max_length,
                            )
                            .as_dvec3()
                            .to_array();
                            acc.add_image_only(b, c, lum3(c));
                            paths += n as u64;
                        }
                        paths
                    })
                    .sum();
                self.accum.finish();
                st.seconds.camera = t0.elapsed().as_secs_f64();
                st.counts.camera_paths = paths;
            }
        }
        st.seconds.total = t_start.elapsed().as_secs_f64();
        self.iteration += 1;
        self.history.push(st);
        st
    }

    pub fn mean_image(&self) -> Vec<[f32; 3]> {
        self.accum
            .par_iter()
            .map(|a| a.mean_rgb().map(|x| x as f32))
            .collect()
    }

    pub fn mean_rgb(&self) -> [f64; 3] {
        let mut s = [0.0f64; 3];
        for a in self.accum.iter() {
            let m = a.mean_rgb();
            for k in 0..3 {
                s[k] += m[k];
            }
        }
        s.map(|x| x / self.accum.len() as f64)
    }

    /// Per-pixel noise at the current counts (values only; `Pixel::derive` adds the per-pixel
    /// standard errors).
    pub fn noise(&self) -> Vec<PixelNoise> {
        let s = &self.settings;
        (0..self.accum.len())
            .into_par_iter()
            .map(|p| self.accum[p].values(s.estimator, s.nf as f64, self.nb_at(p) as f64))
            .collect()
    }

    /// Every pixel's raw moments and `noise`, from one pass (a snapshot shows both).
    /// Pixel p's noise at the current counts (its moments' values, without standard errors).
    pub fn noise_at(&self, p: usize) -> PixelNoise {
        let s = &self.settings;
        self.accum[p].values(s.estimator, s.nf as f64, self.nb_at(p) as f64)
    }

    /// The pixel indices of [x0, x1) x [y0, y1).
    pub fn roi_pixels(&self, roi: [u32; 4]) -> impl ExactSizeIterator<Item = usize> {
        let [x0, y0, x1, y1] = roi;
        let (w, rw) = (self.width as usize, x1.saturating_sub(x0) as usize);
        let n = rw * y1.saturating_sub(y0) as usize;
        // One range, not a flat map: its exact length lets a collection reserve its memory
        // once (`region::lit`) instead of growing by copies into fresh pages.
        (0..n).map(move |k| (y0 as usize + k / rw) * w + x0 as usize + k % rw)
    }

    /// Region statistics over [x0, x1) x [y0, y1) at the current counts.
    pub fn region(&self, roi: [u32; 4]) -> RegionStats {
        self.region_at(roi, self.settings.nf, |p| self.nb_at(p))
    }

    /// Region statistics predicted at other counts (NF, NB per pixel).
    pub fn region_at(&self, roi: [u32; 4], nf: u64, nb: impl Fn(usize) -> u32) -> RegionStats {
        crate::noise::region_stats(
            self.roi_pixels(roi)
                .map(|p| (self.accum.pixel(p), nb(p) as f64)),
            self.settings.estimator,
            nf as f64,
        )
    }

    /// Per-pixel tail shapes [interaction, camera, light], pooled over 8x8 tiles.
    pub fn tail_map(&self) -> Vec<[f32; 3]> {
        crate::noise::region::tail_map(
            &self.accum,
            self.width,
            self.height,
            TAIL_TILE,
            self.settings.nf as f64,
            |p| self.nb_at(p),
        )
    }
}

fn lum3(c: [f64; 3]) -> f64 {
    luminance(glam::Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32)) as f64
}

fn validate(scene: &Scene, s: &Settings, width: u32, height: u32) -> Result<()> {
    if s.nf == 0 {
        bail!("nf must be at least 1");
    }
    if s.nf > u32::MAX as u64 {
        bail!("nf = {} is too large (light-path indices are 32-bit)", s.nf);
    }
    if s.nb == 0 && s.nb_map.is_none() {
        bail!("nb must be at least 1");
    }
    if s.nb > 1 << 24 {
        bail!(
            "nb = {} is too large (at most 2^24 camera paths per pixel)",
            s.nb
        );
    }
    if let Some(m) = &s.nb_map {
        if m.len() != (width * height) as usize {
            bail!(
                "the NB map has {} entries but the image has {}x{} pixels",
                m.len(),
                width,
                height
            );
        }
        if m.iter().any(|&n| n == 0 || n > 1 << 24) {
            bail!("the NB map holds a count of 0 or above 2^24");
        }
    }
    if !(s.radius > 0.0 && s.radius.is_finite()) {
        bail!("the merge radius must be positive (got {})", s.radius);
    }
    if s.max_length < 2 {
        bail!("max-length must be at least 2 segments");
    }
    if s.max_length > MAX_LENGTH || s.diffuse_depth > MAX_LENGTH {
        bail!(
            "max-length ({}) and diffuse-depth ({}) must be at most {MAX_LENGTH}",
            s.max_length,
            s.diffuse_depth
        );
    }
    // The render's length is not known here: every block plane counts.
    let need = memory_estimate(
        scene,
        s,
        width,
        height,
        rayon::current_num_threads(),
        None,
        u64::MAX,
    );
    if need > MEMORY_LIMIT {
        bail!(
            "these counts would need about {:.1} GiB (NF = {}, {}x{} pixels); the limit is {} GiB",
            need as f64 / (1u64 << 30) as f64,
            s.nf,
            width,
            height,
            MEMORY_LIMIT >> 30
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::Schedule;

    #[test]
    fn the_thinned_schedule_keeps_the_blocks_balanced() {
        let g: Vec<bool> = (0..1024).map(|i| Schedule::Thinned.gathers(i)).collect();
        assert!(g[..32].iter().all(|&x| x), "every iteration at first");
        // After that, whole rounds of 16 (one iteration per block), one round in 8.
        let mut per_block = [0u32; 16];
        for (i, &x) in g.iter().enumerate().skip(32) {
            if x {
                per_block[i % 16] += 1;
            }
        }
        assert!(
            per_block.iter().all(|&c| c == per_block[0]),
            "{per_block:?}"
        );
        let after = g[32..].iter().filter(|&&x| x).count() as f64 / (1024 - 32) as f64;
        assert!(
            (after - 1.0 / 8.0).abs() < 0.02,
            "fraction gathered {after}"
        );
        assert!((0..1024).all(|i| Schedule::Every.gathers(i)));
    }
}
