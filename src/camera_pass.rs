//! Camera paths and merging: for each pixel, NB(p) camera paths; at their first D + 1
//! diffuse vertices they merge with every photon within r, MIS-weighted (`mis.rs`).
//! Each merge is handed to the pixel's `PixelGather` with its light-path index, so the
//! noise components see C_ij.

use crate::material::{continue_probability, lambert, sample, Transport};
use crate::mis;
use crate::noise::{IterEstimates, PixelGather};
use crate::offset::offset_origin;
use crate::photon_map::{GatherScratch, Hit, PhotonMap, Query};
use crate::rng::{Purpose, Rng};
use crate::scene::{luminance, Material, Scene};
use glam::{DVec3, Vec3};
use std::f32::consts::PI;
use std::time::Instant;

/// One merge vertex of a camera path.
#[derive(Clone, Copy)]
pub struct CameraVertex {
    pub pos: Vec3,
    /// Shading normal turned towards the camera side.
    pub n: Vec3,
    /// Path throughput times the BRDF (albedo / pi).
    pub tp_f: Vec3,
    /// 1-based index among the path's diffuse vertices.
    pub m: u32,
    pub segments: u32,
    /// Camera-side MIS sum of equation (4) in `mis.rs`.
    pub cam_sum: f32,
    pub path: u32,
}

#[derive(Clone, Copy, Debug, Default)]
pub struct PassCounters {
    pub camera_paths: u64,
    pub merge_queries: u64,
    pub photons_found: u64,
    /// Seconds in camera tracing and in merging, summed over the timed (every 8th) pixels:
    /// only their ratio is used, to split the wall time of the phase.
    pub camera_seconds: f64,
    pub merge_seconds: f64,
}

impl PassCounters {
    pub fn merged(mut self, o: PassCounters) -> PassCounters {
        self.camera_paths += o.camera_paths;
        self.merge_queries += o.merge_queries;
        self.photons_found += o.photons_found;
        self.camera_seconds += o.camera_seconds;
        self.merge_seconds += o.merge_seconds;
        self
    }
}

pub struct CameraSettings {
    pub nf: u64,
    pub diffuse_depth: u32,
    pub max_length: u32,
    pub seed: u64,
    pub iteration: u64,
    pub stats: bool,
}

/// Per-thread scratch, reused from pixel to pixel.
#[derive(Default)]
pub struct Scratch {
    pub gather: PixelGather,
    verts: Vec<CameraVertex>,
    emission: Vec<Vec3>,
    chain: Vec<(bool, f32)>,
    queries: Vec<Query>,
    found: GatherScratch,
}

impl Scratch {
    /// Bytes this scratch has reserved (it grows to the largest pixel met).
    pub fn bytes(&self) -> u64 {
        use crate::render::bytes_of;
        self.gather.bytes()
            + bytes_of(&self.verts)
            + bytes_of(&self.emission)
            + bytes_of(&self.chain)
            + bytes_of(&self.queries)
            + self.found.bytes()
    }
}

/// Merge queries gathered together, so that their memory reads overlap (`PhotonMap::gather`).
const QUERY_BATCH: usize = 32;

/// The result of one pixel in one iteration.
pub struct PixelSample {
    pub rgb: [f64; 3],
    pub estimates: Option<IterEstimates>,
}

/// Trace camera path j of pixel (x, y); push its merge vertices; return its emission E_j.
#[allow(clippy::too_many_arguments)]
fn trace_camera_path(
    scene: &Scene,
    s: &CameraSettings,
    x: u32,
    y: u32,
    j: u32,
    pixel: u64,
    verts: &mut Vec<CameraVertex>,
    chain: &mut Vec<(bool, f32)>,
) -> Vec3 {
    let cam = &scene.camera;
    let mut rng = Rng::new(
        s.seed,
        s.iteration,
        Purpose::CameraPath,
        (pixel << 24) | j as u64,
    );
    let (u, v) = rng.uniform2();
    let mut dir = cam.direction(x as f32 + u, y as f32 + v);
    let mut origin = cam.eye;
    let mut tp = Vec3::ONE;
    let mut emission = Vec3::ZERO;
    let mut m = 0u32;
    let (mut prev_cos, mut prev_pdf) = (1.0f32, 1.0f32);
    chain.clear();
    for seg in 1..s.max_length {
        let Some(hit) = scene.intersect(origin, dir) else {
            break;
        };
        let (pos, err, ng, n, wo) = (hit.pos, hit.err, hit.ng, hit.n, hit.wo);
        let mat = hit.material;
        let diffuse = mat.is_diffuse();
        let kappa = mis::ratio_at_arrival(diffuse, prev_cos, prev_pdf, n.dot(wo).abs().max(1e-8));
        chain.push((diffuse, kappa));
        if m == 0 && ng.dot(wo) > 0.0 {
            let le = scene.tri_emission[hit.prim as usize];
            if le != Vec3::ZERO {
                emission += tp * le;
            }
        }
        if let Material::Diffuse { albedo } = mat {
            m += 1;
            // Camera-side sum: every earlier diffuse camera vertex is a valid technique.
            let mut cum = kappa;
            let mut cam_sum = 0.0;
            for &(d, k) in chain.iter().rev().skip(1) {
                if d {
                    cam_sum += cum;
                }
                cum *= k;
            }
            verts.push(CameraVertex {
                pos,
                n: if n.dot(wo) >= 0.0 { n } else { -n },
                tp_f: tp * lambert(albedo),
                m,
                segments: seg,
                cam_sum,
                path: j,
            });
            if m > s.diffuse_depth {
                break;
            }
        }
        let Some(sc) = sample(&mat, n, ng, wo, &mut rng, Transport::Radiance) else {
            break;
        };
        if diffuse && m >= 2 {
            let q = continue_probability(sc.weight);
            if rng.uniform() >= q {
                break;
            }
            tp *= sc.weight / q;
        } else {
            tp *= sc.weight;
        }
        (prev_cos, prev_pdf) = mis::departure(sc.specular, sc.dir, n, sc.pdf);
        origin = offset_origin(pos, err, ng, sc.dir);
        dir = sc.dir;
    }
    emission
}

/// The merges of one batch of queries: their sum, and (STATS) each handed to the pixel's
/// gather. Its own function, its sums local: in the loop of `render_pixel`, whose calls they
/// would live across, the compiler keeps them in memory.
#[inline(never)]
fn merge_batch<const STATS: bool>(
    map: &PhotonMap,
    verts: &[CameraVertex],
    queries: &[Query],
    hits: &[Hit],
    inv_area: f32,
    gather: &mut PixelGather,
) -> DVec3 {
    let mut sum = DVec3::ZERO;
    let mut sink = gather.sink(if STATS { hits.len() } else { 0 });
    for h in hits {
        let (q, k) = (h.query(), h.photon());
        let v = &verts[q as usize];
        let ph = map.record(k);
        if ph.wi.dot(v.n) <= 0.0 {
            continue;
        }
        let light = map.light_sum(k, queries[q as usize].slot);
        let w = 1.0 / (1.0 + light + v.cam_sum);
        let c = v.tp_f * ph.power * (w * inv_area);
        sum += c.as_dvec3();
        if STATS {
            let y = luminance(c);
            if v.m == 1 {
                sink.first(v.path, ph.path, y);
            } else {
                sink.scattered(v.path, ph.path, y);
            }
        }
    }
    sum
}

/// Render one pixel of one iteration with `n` camera paths.
pub fn render_pixel(
    scene: &Scene,
    map: &PhotonMap,
    s: &CameraSettings,
    x: u32,
    y: u32,
    n: u32,
    scr: &mut Scratch,
    counters: &mut PassCounters,
) -> PixelSample {
    let pixel = y as u64 * scene.camera.width as u64 + x as u64;
    // Every 8th pixel is timed: the camera/merge split of the phase is a ratio, and the clock
    // read costs as much as a merge query.
    let timed = x.is_multiple_of(8);
    let t0 = timed.then(Instant::now);
    scr.verts.clear();
    scr.emission.clear();
    for j in 0..n {
        let e = trace_camera_path(scene, s, x, y, j, pixel, &mut scr.verts, &mut scr.chain);
        scr.emission.push(e);
    }
    let t1 = timed.then(Instant::now);
    let inv_area = 1.0 / (PI * map.radius() * map.radius());
    let mut rgb_e = Vec3::ZERO.as_dvec3();
    let mut rgb_m = Vec3::ZERO.as_dvec3();
    if s.stats {
        scr.gather.begin(s.nf, n as usize);
    }
    for (j, e) in scr.emission.iter().enumerate() {
        if *e != Vec3::ZERO {
            rgb_e += e.as_dvec3();
            if s.stats {
                scr.gather.emission(j, luminance(*e) as f64);
            }
        }
    }
    let mut found = 0u64;
    for verts in scr.verts.chunks(QUERY_BATCH) {
        scr.queries.clear();
        scr.queries.extend(verts.iter().map(|v| {
            let slot = mis::light_slot(v.m, s.diffuse_depth, map.stride());
            Query {
                pos: v.pos,
                budget: s.max_length - v.segments,
                slot,
            }
        }));
        map.gather(&scr.queries, &mut scr.found);
        let (hits, queries) = (scr.found.hits(), &scr.queries);
        found += hits.len() as u64;
        rgb_m += if s.stats {
            merge_batch::<true>(map, verts, queries, hits, inv_area, &mut scr.gather)
        } else {
            merge_batch::<false>(map, verts, queries, hits, inv_area, &mut scr.gather)
        };
    }
    let estimates = s.stats.then(|| scr.gather.finish());
    counters.camera_paths += n as u64;
    counters.merge_queries += scr.verts.len() as u64;
    counters.photons_found += found;
    if let (Some(t0), Some(t1)) = (t0, t1) {
        let t2 = Instant::now();
        counters.camera_seconds += (t1 - t0).as_secs_f64();
        counters.merge_seconds += (t2 - t1).as_secs_f64();
    }
    let rgb = rgb_e / n as f64 + rgb_m / (s.nf as f64 * n as f64);
    PixelSample {
        rgb: rgb.to_array(),
        estimates,
    }
}
