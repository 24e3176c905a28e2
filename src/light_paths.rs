//! Light paths (photons): NF paths from the lights, a photon at every diffuse vertex.
//!
//! Each photon keeps the index of its light path (the noise components need C_ij per light
//! path) and the MIS partial sums that `mis.rs` explains.

use crate::material::{continue_probability, sample, Transport};
use crate::mis;
use crate::offset::{hit_point, offset_origin};
use crate::rng::{cosine_hemisphere, uniform_sphere, uniform_triangle, Purpose, Rng};
use crate::scene::{Light, Scene};
use glam::Vec3;
use rayon::prelude::*;
use std::f32::consts::{FRAC_1_PI, PI};

/// Offset of secondary rays, relative to the scene size.

#[derive(Clone, Copy, Debug)]
pub struct Photon {
    pub pos: Vec3,
    /// Index of the light path in this iteration.
    pub path: u32,
    /// Direction towards the previous vertex of the light path.
    pub wi: Vec3,
    /// Segments of the light path up to this photon.
    pub segments: u32,
    /// Flux carried by one light path (not divided by NF), W per channel.
    pub power: Vec3,
}

/// The photons of one chunk of light paths and their MIS partial sums (`stride` a photon).
#[derive(Default)]
pub struct Part {
    pub photons: Vec<Photon>,
    pub mis: Vec<f32>,
}

/// One iteration's light paths: their photons in parts (one per chunk of 4096 paths, in
/// path order), each part with `stride` MIS partial sums per photon
/// (see `mis::light_partial_sums`). The parts keep their memory from iteration to
/// iteration.
#[derive(Default)]
pub struct LightPaths {
    pub parts: Vec<Part>,
    pub stride: usize,
    pub paths: u64,
}

impl LightPaths {
    /// One part holding all photons (tests build photon sets by hand).
    pub fn from_photons(photons: Vec<Photon>, mis: Vec<f32>, stride: usize, paths: u64) -> Self {
        LightPaths {
            parts: vec![Part { photons, mis }],
            stride,
            paths,
        }
    }

    /// Number of photons.
    pub fn len(&self) -> usize {
        self.parts.iter().map(|p| p.photons.len()).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Per-vertex record while tracing, for the MIS partial sums.
#[derive(Clone, Copy)]
struct Vtx {
    diffuse: bool,
    rho: f32,
}

pub struct LightSettings {
    pub nf: u64,
    pub max_length: u32,
    pub diffuse_depth: u32,
    pub seed: u64,
    pub iteration: u64,
}

/// Trace all light paths of one iteration into `out`, reusing its memory. Deterministic:
/// path i always uses stream i and the photons come out in path order whatever the thread
/// count.
pub fn trace_light_paths_into(scene: &Scene, s: &LightSettings, out: &mut LightPaths) {
    let stride = s.diffuse_depth.min(s.max_length) as usize;
    let chunk = 4096u64;
    let chunks = s.nf.div_ceil(chunk) as usize;
    out.parts.resize_with(chunks, Default::default);
    out.parts
        .par_iter_mut()
        .enumerate()
        .for_each(|(c, Part { photons, mis })| {
            photons.clear();
            mis.clear();
            let c = c as u64;
            let mut verts = Vec::with_capacity(s.max_length as usize + 1);
            for i in c * chunk..((c + 1) * chunk).min(s.nf) {
                trace_one(scene, s, i, stride, &mut verts, photons, mis);
            }
        });
    out.stride = stride;
    out.paths = s.nf;
}

fn trace_one(
    scene: &Scene,
    s: &LightSettings,
    i: u64,
    stride: usize,
    verts: &mut Vec<Vtx>,
    photons: &mut Vec<Photon>,
    mis_out: &mut Vec<f32>,
) {
    let mut rng = Rng::new(s.seed, s.iteration, Purpose::LightPath, i);
    let li = scene.pick_light(rng.uniform());
    let prob = scene.light_prob[li];
    // Emission: origin, direction, flux weight, and the previous vertex's (cos, pdf).
    let (mut origin, mut dir, mut power, mut prev_cos, mut prev_pdf) = match scene.lights[li] {
        Light::Point {
            position,
            intensity,
        } => {
            let d = uniform_sphere(rng.uniform2());
            (
                position,
                d,
                intensity * (4.0 * PI) / prob,
                1.0f32,
                1.0 / (4.0 * PI),
            )
        }
        Light::Area { tri, radiance } => {
            let t = scene.tri_vertices[tri as usize];
            let (b1, b2) = uniform_triangle(rng.uniform2());
            let (p, err) = hit_point(&t, b1, b2);
            let n = scene.geometric_normal(tri);
            let d = cosine_hemisphere(n, rng.uniform2());
            let c = d.dot(n).max(1e-8);
            let area = scene.tri_area(tri);
            (
                offset_origin(p, err, n, d),
                d,
                radiance * (PI * area) / prob,
                c,
                c * FRAC_1_PI,
            )
        }
    };
    verts.clear();
    let max_segments = s.max_length.saturating_sub(1);
    for seg in 1..=max_segments {
        let Some(hit) = scene.intersect(origin, dir) else {
            break;
        };
        let (pos, err, ng, n, wo) = (hit.pos, hit.err, hit.ng, hit.n, hit.wo);
        let mat = hit.material;
        let diffuse = mat.is_diffuse();
        let cos_here = n.dot(wo).abs().max(1e-8);
        let rho = mis::ratio_at_arrival(diffuse, prev_cos, prev_pdf, cos_here);
        verts.push(Vtx { diffuse, rho });
        if diffuse {
            photons.push(Photon {
                pos,
                path: i as u32,
                wi: wo,
                segments: seg,
                power,
            });
            let start = mis_out.len();
            mis_out.resize(start + stride, 0.0);
            mis::light_partial_sums(
                verts.iter().map(|v| (v.diffuse, v.rho)),
                &mut mis_out[start..],
            );
        }
        if seg == max_segments {
            break;
        }
        let Some(sc) = sample(&mat, n, ng, wo, &mut rng, Transport::Importance) else {
            break;
        };
        let q = continue_probability(sc.weight);
        if rng.uniform() >= q {
            break;
        }
        power *= sc.weight / q;
        (prev_cos, prev_pdf) = mis::departure(sc.specular, sc.dir, n, sc.pdf);
        origin = offset_origin(pos, err, ng, sc.dir);
        dir = sc.dir;
    }
}
