//! Light paths (photons): NF paths from the lights, a photon at every diffuse vertex.
//!
//! Each photon keeps the index of its light path (the noise components need C_ij per light
//! path) and the MIS partial sums that `mis.rs` explains.

use crate::rng::{cosine_hemisphere, uniform_sphere, uniform_triangle, Purpose, Rng};
use crate::scene::material::{continue_probability, sample, Transport};
use crate::scene::offset::{hit_point, offset_origin};
use crate::scene::{Light, Scene};
use crate::trace::mis;
use glam::{Vec3, Vec4};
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

/// MIS partial sums a `MergeRecord` holds: the last ones, those of the camera's first
/// `MIS_INLINE` diffuse vertices (`mis::light_slot` gives the largest slots to the first).
pub const MIS_INLINE: usize = 9;

/// A photon as merging reads it: one cache line, so that a merge misses the cache once
/// (a merge at a camera path's later vertices lands anywhere in the map; with its MIS sum
/// apart, it would miss twice).
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(64))]
pub struct MergeRecord {
    /// Direction towards the previous vertex of the light path.
    pub wi: Vec3,
    /// Index of the light path in this iteration.
    pub path: u32,
    /// Flux carried by the light path (not divided by NF), W per channel.
    pub power: Vec3,
    /// MIS partial sums of slots extra + 1 ..= stride, in order (`PhotonMap::light_sum`);
    /// unused entries past the stride are zero.
    mis: [f32; MIS_INLINE],
}

impl MergeRecord {
    /// The record of a photon: `last`, its last partial sums (at most `MIS_INLINE`).
    pub fn new(wi: Vec3, path: u32, power: Vec3, last: &[f32]) -> MergeRecord {
        MergeRecord {
            wi,
            path,
            power,
            // element by element: a copy of a few words whose length is not a constant
            // would be a call to memcpy
            mis: std::array::from_fn(|k| last.get(k).copied().unwrap_or(0.0)),
        }
    }

    /// The `i`-th partial sum it holds (slot extra + 1 + i).
    #[inline]
    pub fn inline_sum(&self, i: usize) -> f32 {
        self.mis[i]
    }
}

// One line: a field added to the record must not make it two (align(64) would round it up).
const _: () = assert!(std::mem::size_of::<MergeRecord>() == 64);

/// The photons of one chunk of light paths, kept as the photon map copies them (its build
/// reads each photon at random: one line of record and a quarter line of position, where a
/// photon and its partial sums apart took three).
#[derive(Default)]
pub struct Part {
    /// Each photon's position, and its light path's segments as the fourth lane (exact as
    /// f32: they are small integers).
    pub pos: Vec<Vec4>,
    /// Each photon's merge record: direction, light path, power, last MIS partial sums.
    pub recs: Vec<MergeRecord>,
    /// The MIS partial sums the records have no room for, `stride - MIS_INLINE` a photon.
    pub mis_extra: Vec<f32>,
}

impl Part {
    /// Add photon `p` with its `stride` MIS partial sums `mis`.
    pub fn push(&mut self, p: &Photon, mis: &[f32]) {
        let extra = mis.len().saturating_sub(MIS_INLINE);
        self.pos.push(p.pos.extend(p.segments as f32));
        self.recs
            .push(MergeRecord::new(p.wi, p.path, p.power, &mis[extra..]));
        self.mis_extra.extend_from_slice(&mis[..extra]);
    }

    pub fn clear(&mut self) {
        self.pos.clear();
        self.recs.clear();
        self.mis_extra.clear();
    }

    /// Number of photons.
    pub fn len(&self) -> usize {
        self.pos.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }
}

/// One iteration's light paths: their photons in parts (one per chunk of 4096 paths, in
/// path order), each photon with `stride` MIS partial sums (see `mis::light_partial_sums`).
/// The parts keep their memory from iteration to iteration.
#[derive(Default)]
pub struct LightPaths {
    pub parts: Vec<Part>,
    pub stride: usize,
    pub paths: u64,
}

impl LightPaths {
    /// One part holding all photons, photon i with the partial sums
    /// `mis[i * stride..(i + 1) * stride]` (tests build photon sets by hand).
    pub fn from_photons(photons: Vec<Photon>, mis: Vec<f32>, stride: usize, paths: u64) -> Self {
        let mut part = Part::default();
        for (i, p) in photons.iter().enumerate() {
            part.push(p, &mis[i * stride..(i + 1) * stride]);
        }
        LightPaths {
            parts: vec![part],
            stride,
            paths,
        }
    }

    /// Number of photons.
    pub fn len(&self) -> usize {
        self.parts.iter().map(|p| p.len()).sum()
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
    out.parts.par_iter_mut().enumerate().for_each(|(c, part)| {
        part.clear();
        // A signal: the rest is skipped (the caller abandons the iteration).
        if crate::signal::interrupted().is_some() {
            return;
        }
        let c = c as u64;
        let mut verts = Vec::with_capacity(s.max_length as usize + 1);
        let mut sums = vec![0.0; stride];
        for i in c * chunk..((c + 1) * chunk).min(s.nf) {
            trace_one(scene, s, i, &mut verts, &mut sums, part);
        }
    });
    out.stride = stride;
    out.paths = s.nf;
}

/// Trace light path i, adding its photons to `part` (`sums`: room for a photon's partial
/// sums, `stride` of them).
fn trace_one(
    scene: &Scene,
    s: &LightSettings,
    i: u64,
    verts: &mut Vec<Vtx>,
    sums: &mut [f32],
    part: &mut Part,
) {
    #[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
    if crate::arch::fast() {
        // SAFETY: the processor has the twin's features, checked just above.
        return unsafe { trace_one_fast(scene, s, i, verts, sums, part) };
    }
    trace_one_any(scene, s, i, verts, sums, part)
}

/// `trace_one_any` compiled for `arch::fast`. Safety: only where it is true.
#[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
#[target_feature(enable = "avx2,bmi1,bmi2,lzcnt,popcnt")]
unsafe fn trace_one_fast(
    scene: &Scene,
    s: &LightSettings,
    i: u64,
    verts: &mut Vec<Vtx>,
    sums: &mut [f32],
    part: &mut Part,
) {
    trace_one_any(scene, s, i, verts, sums, part)
}

#[inline(always)]
fn trace_one_any(
    scene: &Scene,
    s: &LightSettings,
    i: u64,
    verts: &mut Vec<Vtx>,
    sums: &mut [f32],
    part: &mut Part,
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
            mis::light_partial_sums(verts.iter().map(|v| (v.diffuse, v.rho)), sums);
            let photon = Photon {
                pos,
                path: i as u32,
                wi: wo,
                segments: seg,
                power,
            };
            part.push(&photon, sums);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The twin compiled for `arch::fast` traces what the baseline code traces, bit for bit:
    /// every photon's position, segments, merge record and MIS partial sums, from the paper's
    /// point light in its box and from the caustics scene's area light (a BVH, glass, a
    /// mirror). Where the processor lacks the features both calls run the baseline code.
    #[test]
    fn the_fast_twin_traces_the_baseline_photons_bit_for_bit() {
        for name in ["paper_cornell", "caustics"] {
            let path = format!("{}/assets/{name}.toml", env!("CARGO_MANIFEST_DIR"));
            let scene = crate::scene::load_scene(std::path::Path::new(&path)).unwrap();
            twin_traces_the_baseline(&scene, name);
        }
    }

    fn twin_traces_the_baseline(scene: &Scene, name: &str) {
        // a stride past the merge record's room: partial sums kept apart too
        let s = LightSettings {
            nf: 5000,
            max_length: 14,
            diffuse_depth: 12,
            seed: 5,
            iteration: 2,
        };
        let stride = s.diffuse_depth.min(s.max_length) as usize;
        let (mut a, mut b) = (Part::default(), Part::default());
        let (mut verts, mut sums) = (Vec::new(), vec![0.0; stride]);
        for i in 0..s.nf {
            trace_one(scene, &s, i, &mut verts, &mut sums, &mut a);
            trace_one_any(scene, &s, i, &mut verts, &mut sums, &mut b);
        }
        assert!(
            a.len() > 3000 && !a.mis_extra.is_empty(),
            "{name}: {} photons",
            a.len()
        );
        let bits = |v: &[Vec4]| {
            v.iter()
                .flat_map(|p| p.to_array().map(f32::to_bits))
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&a.pos), bits(&b.pos), "{name}");
        assert_eq!(format!("{:?}", a.recs), format!("{:?}", b.recs), "{name}");
        let extra = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(extra(&a.mis_extra), extra(&b.mis_extra), "{name}");
    }
}
