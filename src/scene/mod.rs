//! Scenes: camera, lights, triangles and their materials, and the light-selection table.
//!
//! `file` reads the TOML scene file (and the scenes compiled into the binary); `obj` reads
//! OBJ/MTL meshes through tobj. Errors name the file and the problem; nothing here panics on
//! bad input. `material` holds the surfaces' BSDFs, `geometry` the triangles and their BVH, and
//! `offset` the hit points and ray origins off a surface: what a ray meets in the scene. Uses
//! only the base modules (`arch`, `rng`).

mod file;
mod fingerprint;
pub mod geometry;
mod lint;
pub mod material;
mod obj;
pub mod offset;
pub mod progress;

pub use file::{
    default_scene, embedded_scene, load_scene, open_scene, parse_scene, EmbeddedResolver, Resolver,
    EMBEDDED,
};
pub use lint::{MAX_COORDINATE, MAX_FACE_CORNERS};
pub use material::{Material, DEFAULT_MATERIAL};
pub use obj::{load_obj, normalise_mtl_obj, read_text_lossy, MAX_MESH_FILE};

use geometry::Geometry;
use glam::Vec3;
use serde::Deserialize;

#[derive(Debug, thiserror::Error)]
#[error("{file}: {problem}")]
pub struct SceneError {
    pub file: String,
    pub problem: String,
}

pub(crate) fn err(file: impl Into<String>, problem: impl Into<String>) -> SceneError {
    SceneError {
        file: file.into(),
        problem: problem.into(),
    }
}

#[derive(Clone, Copy, Debug)]
pub enum Light {
    /// Isotropic point light, radiant intensity per channel (W/sr).
    Point { position: Vec3, intensity: Vec3 },
    /// One emissive triangle: cosine emission of radiance `radiance` on the side of its
    /// geometric normal (OBJ winding, right-hand rule).
    Area { tri: u32, radiance: Vec3 },
}

#[derive(Clone, Debug)]
pub struct Camera {
    pub eye: Vec3,
    pub forward: Vec3,
    pub right: Vec3,
    pub up: Vec3,
    pub tan_half_vfov: f32,
    pub width: u32,
    pub height: u32,
}

impl Camera {
    /// Direction through image position (x, y) in pixels; (0, 0) is the top-left corner.
    #[inline]
    pub fn direction(&self, x: f32, y: f32) -> Vec3 {
        let aspect = self.width as f32 / self.height as f32;
        let sx = (2.0 * x / self.width as f32 - 1.0) * self.tan_half_vfov * aspect;
        let sy = (1.0 - 2.0 * y / self.height as f32) * self.tan_half_vfov;
        (self.forward + self.right * sx + self.up * sy).normalize()
    }

    pub fn with_resolution(&self, width: u32, height: u32) -> Camera {
        Camera {
            width,
            height,
            ..self.clone()
        }
    }
}

/// Render defaults a scene file may carry; the command line overrides each.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenderDefaults {
    pub nf: Option<u64>,
    pub nb: Option<u64>,
    pub radius: Option<f64>,
    pub radius_rel: Option<f64>,
    pub diffuse_depth: Option<u32>,
    pub max_length: Option<u32>,
    pub seed: Option<u64>,
    /// When the noise components are gathered: "every" or "thinned" (the default).
    pub components: Option<Schedule>,
}

pub struct Scene {
    /// Where the scene came from (a path, or `embedded:NAME`).
    pub name: String,
    pub camera: Camera,
    pub geometry: Geometry,
    /// Per triangle: vertices, for sampling and normals.
    pub tri_vertices: Vec<[Vec3; 3]>,
    /// Per triangle: optional per-vertex shading normals.
    pub tri_normals: Vec<Option<[Vec3; 3]>>,
    /// Per triangle: the unit geometric normal (OBJ winding; zero for a degenerate triangle),
    /// computed once: every hit needs it.
    tri_ng: Vec<Vec3>,
    pub tri_material: Vec<u32>,
    pub tri_emission: Vec<Vec3>,
    pub materials: Vec<Material>,
    pub lights: Vec<Light>,
    /// Light selection by power: cumulative distribution and probabilities.
    light_cdf: Vec<f32>,
    pub light_prob: Vec<f32>,
    /// Light index of each emissive triangle (u32::MAX if not emissive).
    pub tri_light: Vec<u32>,
    pub defaults: RenderDefaults,
    /// The files the scene was read from: the scene file, its meshes and their MTLs (empty
    /// for an embedded scene).
    pub sources: Vec<std::path::PathBuf>,
    /// What bdpm assumed to make the scene (a bare OBJ opened without a scene file).
    pub notes: Vec<String>,
}

/// A ray's first surface: where, how precisely, which way it faces, what it is made of.
#[derive(Clone, Copy, Debug)]
pub struct SurfaceHit {
    pub prim: u32,
    /// Distance along the (unit) ray direction.
    pub t: f32,
    pub pos: Vec3,
    /// Bound on the floating-point error of `pos`, per axis (for `offset::offset_origin`).
    pub err: Vec3,
    /// Geometric normal (winding order).
    pub ng: Vec3,
    /// Shading normal (interpolated, or `ng`).
    pub n: Vec3,
    /// Direction back along the ray.
    pub wo: Vec3,
    pub material: Material,
}

/// One mesh ready for the scene: triangles, per-triangle material and emission.
/// The brightest light accepted, per channel (a point light's intensity in W/sr, or an
/// area light's Ke): the EXR stores the moments, squares of the radiance, as 32-bit floats,
/// and a pixel beside a light of 1e12 keeps them six orders of magnitude below f32's
/// largest value in the paper's box (tests/attack.rs).
pub const MAX_EMISSION: f32 = 1e12;

/// Most segments of a path, and most diffuse scatterings of a camera path (the renderer's MIS
/// partial sums and path buffers are sized by them; a scene's render defaults are checked
/// against them).
pub const MAX_LENGTH: u32 = 1024;

pub struct MeshData {
    pub tris: Vec<[Vec3; 3]>,
    pub normals: Vec<Option<[Vec3; 3]>>,
    pub material: Vec<Material>,
    pub emission: Vec<Vec3>,
}

/// `face_status`: a face kept, one of zero area, a copy of an earlier face.
const FACE_KEPT: u8 = 0;
const FACE_DEGENERATE: u8 = 1;
const FACE_DUPLICATE: u8 = 2;

/// The status of every face of `meshes`, in order (mesh by mesh): of zero area, a copy of an
/// earlier face (the same three corners in any order, to the bit), or kept. Copies are found
/// by sorting (hash of the sorted corners, index) pairs, in parallel, and comparing the
/// corners within runs of equal hashes: 16 bytes a face, where a hash set of the corners
/// took about 75, and a fifth of the time on a mesh of millions of faces. The result does
/// not depend on the thread count (the pairs are unique, so their order is).
fn face_status(meshes: &[MeshData]) -> Vec<u8> {
    use rayon::prelude::*;
    use std::hash::{BuildHasher, BuildHasherDefault};
    let faces: Vec<&[Vec3; 3]> = meshes.iter().flat_map(|m| m.tris.iter()).collect();
    let key = |t: &[Vec3; 3]| {
        let mut k = t.map(|v| v.to_array().map(f32::to_bits));
        k.sort_unstable();
        k
    };
    let hasher = BuildHasherDefault::<rustc_hash::FxHasher>::default();
    let mut status: Vec<u8> = faces
        .par_iter()
        .map(|t| {
            if (t[1] - t[0]).cross(t[2] - t[0]).length_squared() == 0.0 {
                FACE_DEGENERATE
            } else {
                FACE_KEPT
            }
        })
        .collect();
    let mut order: Vec<(u64, u32)> = faces
        .par_iter()
        .enumerate()
        .filter(|(i, _)| status[*i] == FACE_KEPT)
        .map(|(i, t)| (hasher.hash_one(key(t)), i as u32))
        .collect();
    order.par_sort_unstable();
    // Within a run of equal hashes (in index order), a face whose corners match an earlier
    // one's is a copy. Runs are one face long but for copies and hash collisions.
    let mut start = 0;
    while start < order.len() {
        let h = order[start].0;
        let end = start + order[start..].iter().take_while(|o| o.0 == h).count();
        for j in start + 1..end {
            let kj = key(faces[order[j].1 as usize]);
            if order[start..j]
                .iter()
                .any(|o| status[o.1 as usize] == FACE_KEPT && key(faces[o.1 as usize]) == kj)
            {
                status[order[j].1 as usize] = FACE_DUPLICATE;
            }
        }
        start = end;
    }
    status
}

#[inline]
pub fn luminance(c: Vec3) -> f32 {
    0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z
}

impl Scene {
    /// Bytes the scene holds while it renders: its triangles and their attributes, the
    /// geometry and its BVH, the lights (the memory estimate counts them).
    pub fn bytes(&self) -> u64 {
        use crate::arch::bytes_of;
        self.geometry.bytes()
            + bytes_of(&self.tri_vertices)
            + bytes_of(&self.tri_normals)
            + bytes_of(&self.tri_ng)
            + bytes_of(&self.tri_material)
            + bytes_of(&self.tri_emission)
            + bytes_of(&self.materials)
            + bytes_of(&self.lights)
            + bytes_of(&self.light_cdf)
            + bytes_of(&self.light_prob)
            + bytes_of(&self.tri_light)
    }

    /// A scene of no geometry and one point light, named `name`, seen by a `width` x `height`
    /// camera: for a renderer that is never iterated, only read (`bdpm merge` writes the
    /// merged shards' snapshot through it; the EXR needs the accumulators and the name).
    pub fn placeholder(name: &str, width: u32, height: u32) -> Result<Scene, SceneError> {
        let camera = Camera {
            eye: Vec3::ZERO,
            forward: Vec3::NEG_Z,
            right: Vec3::X,
            up: Vec3::Y,
            tan_half_vfov: 0.5,
            width,
            height,
        };
        Scene::from_parts(
            name,
            camera,
            Vec::new(),
            vec![(Vec3::Y, Vec3::ONE)],
            RenderDefaults::default(),
        )
    }

    /// Assemble a scene from meshes and point lights; emissive triangles become area lights.
    pub fn from_parts(
        name: &str,
        camera: Camera,
        meshes: Vec<MeshData>,
        point_lights: Vec<(Vec3, Vec3)>,
        defaults: RenderDefaults,
    ) -> Result<Scene, SceneError> {
        let mut tri_vertices = Vec::new();
        let mut tri_normals = Vec::new();
        let mut tri_material = Vec::new();
        let mut tri_emission = Vec::new();
        let mut materials: Vec<Material> = Vec::new();
        // Faces of zero area and exact copies of a face (the same three corners, in any
        // order) are dropped before the BVH build: obvhs's builder is quadratic on
        // coincident triangles (10k copies of one face took 3 s, 100k over two minutes).
        // The first face of each set of copies is kept (`face_status`).
        let total: usize = meshes.iter().map(|m| m.tris.len()).sum();
        // Until the scene is built; then the phase of whoever called (none: idle).
        let _stage = progress::enter(progress::Phase::Faces);
        progress::set_triangles(total);
        let status = face_status(&meshes);
        tri_vertices.reserve_exact(total);
        tri_normals.reserve_exact(total);
        tri_material.reserve_exact(total);
        tri_emission.reserve_exact(total);
        let (degenerate, duplicate) = (
            status.iter().filter(|&&s| s == FACE_DEGENERATE).count(),
            status.iter().filter(|&&s| s == FACE_DUPLICATE).count(),
        );
        let mut statuses = status.iter();
        for m in meshes {
            for (k, t) in m.tris.iter().enumerate() {
                if statuses.next() != Some(&FACE_KEPT) {
                    continue;
                }
                let mat = m.material[k];
                // Faces come in runs of one material: the last one first.
                let last = materials.len().wrapping_sub(1);
                let id = match (materials.last() == Some(&mat))
                    .then_some(last)
                    .or_else(|| materials.iter().position(|x| *x == mat))
                {
                    Some(i) => i,
                    None => {
                        materials.push(mat);
                        materials.len() - 1
                    }
                };
                tri_vertices.push(*t);
                tri_normals.push(m.normals[k]);
                tri_material.push(id as u32);
                tri_emission.push(m.emission[k]);
            }
        }
        drop(status);
        if total > 0 && tri_vertices.is_empty() {
            return Err(err(
                name,
                format!(
                    "all {total} faces are of zero area ({degenerate}) or duplicates ({duplicate}): \
                     there is nothing to render"
                ),
            ));
        }
        if degenerate + duplicate > 0 {
            eprintln!(
                "warning: {name}: left out {degenerate} face(s) of zero area and {duplicate} duplicate face(s)"
            );
        }
        let mut lights = Vec::new();
        for (position, intensity) in point_lights {
            lights.push(Light::Point {
                position,
                intensity,
            });
        }
        let mut tri_light = vec![u32::MAX; tri_vertices.len()];
        for (i, e) in tri_emission.iter().enumerate() {
            let t = &tri_vertices[i];
            let area = 0.5 * (t[1] - t[0]).cross(t[2] - t[0]).length();
            if e.max_element() > 0.0 && area > 0.0 {
                tri_light[i] = lights.len() as u32;
                lights.push(Light::Area {
                    tri: i as u32,
                    radiance: *e,
                });
            }
        }
        if lights.is_empty() {
            return Err(err(
                name,
                "the scene has no light: add a [[light]] or a material with Ke > 0",
            ));
        }
        // The scales bdpm renders correctly (tests/analytic.rs renders the caustics box at
        // both ends: the same mean image as at its own size; at 1/2 of the smallest and 5x
        // the largest it went dark or lost half its light).
        if let Some(size) = extent(&tri_vertices) {
            if !(MIN_SIZE..=MAX_SIZE).contains(&size) {
                return Err(err(
                    name,
                    format!(
                        "the scene's size {size:e} (the largest side of its bounding box) is outside \
                         the range bdpm renders correctly, [{MIN_SIZE:e}, {MAX_SIZE:e}] scene units: \
                         scale the scene"
                    ),
                ));
            }
        }
        progress::set(progress::Phase::Tree);
        let geometry = Geometry::build(&tri_vertices);
        let tri_ng = tri_vertices
            .iter()
            .map(|t| (t[1] - t[0]).cross(t[2] - t[0]).normalize_or_zero())
            .collect();
        let mut scene = Scene {
            name: name.to_string(),
            camera,
            geometry,
            tri_vertices,
            tri_normals,
            tri_ng,
            tri_material,
            tri_emission,
            materials,
            lights,
            light_cdf: Vec::new(),
            light_prob: Vec::new(),
            tri_light,
            defaults,
            sources: Vec::new(),
            notes: Vec::new(),
        };
        let powers: Vec<f32> = (0..scene.lights.len())
            .map(|i| luminance(scene.light_power(i)).max(0.0))
            .collect();
        let total: f32 = powers.iter().sum();
        if total <= 0.0 || !total.is_finite() {
            return Err(err(name, "the lights emit no (finite) power"));
        }
        let mut acc = 0.0;
        for p in &powers {
            acc += p / total;
            scene.light_cdf.push(acc);
            scene.light_prob.push(p / total);
        }
        Ok(scene)
    }

    pub fn tri_area(&self, tri: u32) -> f32 {
        let t = &self.tri_vertices[tri as usize];
        0.5 * (t[1] - t[0]).cross(t[2] - t[0]).length()
    }

    /// Geometric normal (OBJ winding).
    #[inline]
    pub fn geometric_normal(&self, tri: u32) -> Vec3 {
        self.tri_ng[tri as usize]
    }

    /// Shading normal at barycentrics (b1, b2), or the geometric one.
    #[inline(always)]
    pub fn shading_normal(&self, tri: u32, b1: f32, b2: f32) -> Vec3 {
        match &self.tri_normals[tri as usize] {
            Some(n) => {
                let s = n[0] * (1.0 - b1 - b2) + n[1] * b1 + n[2] * b2;
                let s = s.normalize_or_zero();
                if s == Vec3::ZERO {
                    self.geometric_normal(tri)
                } else {
                    s
                }
            }
            None => self.geometric_normal(tri),
        }
    }

    #[inline]
    pub fn material(&self, tri: u32) -> Material {
        self.materials[self.tri_material[tri as usize] as usize]
    }

    /// Total emitted power of light `i` (W per channel).
    pub fn light_power(&self, i: usize) -> Vec3 {
        match self.lights[i] {
            Light::Point { intensity, .. } => intensity * (4.0 * std::f32::consts::PI),
            Light::Area { tri, radiance } => radiance * (std::f32::consts::PI * self.tri_area(tri)),
        }
    }

    /// The first surface along the ray from `origin` in direction `dir`, with what every
    /// integrator needs there. Always inlined: a call would return its 64 bytes through
    /// memory on every hit of the light and camera passes.
    #[inline(always)]
    pub fn intersect(&self, origin: Vec3, dir: Vec3) -> Option<SurfaceHit> {
        let hit = self.geometry.closest(origin, dir, 0.0, f32::INFINITY)?;
        let (pos, err) =
            crate::scene::offset::hit_point(&self.tri_vertices[hit.prim as usize], hit.b1, hit.b2);
        Some(SurfaceHit {
            prim: hit.prim,
            t: hit.t,
            pos,
            err,
            ng: self.geometric_normal(hit.prim),
            n: self.shading_normal(hit.prim, hit.b1, hit.b2),
            wo: -dir,
            material: self.material(hit.prim),
        })
    }

    /// Pick a light by power with a uniform number u.
    #[inline]
    pub fn pick_light(&self, u: f32) -> usize {
        let i = self.light_cdf.partition_point(|&c| c <= u);
        i.min(self.lights.len() - 1)
    }

    /// Largest side of the scene's bounding box.
    /// The largest side of the scene's (padded) bounding box.
    pub fn size(&self) -> f32 {
        (self.geometry.bounds_max - self.geometry.bounds_min).max_element()
    }
}

/// The smallest and the largest scene size (the largest side of the geometry's bounding
/// box) accepted: between them a scene renders the same image at any scale (tested at both
/// ends).
pub const MIN_SIZE: f32 = 1e-8;
pub const MAX_SIZE: f32 = 1e8;

/// The largest side of the triangles' bounding box; None without triangles.
fn extent(tris: &[[Vec3; 3]]) -> Option<f32> {
    let mut it = tris.iter().flatten();
    let first = *it.next()?;
    let (lo, hi) = it.fold((first, first), |(lo, hi), v| (lo.min(*v), hi.max(*v)));
    Some((hi - lo).max_element())
}

/// When the noise components are gathered. The image and the measured variance are
/// gathered every iteration either way.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum Schedule {
    /// Every iteration.
    Every,
    /// Every iteration for the first 32 since the counts last changed (two rounds of 16,
    /// one iteration per block), then one round of 16 in 8: the blocks stay balanced and
    /// the components cost an eighth as much per iteration. It depends on the iteration
    /// count only, never on the estimates it thins (a schedule driven by their standard
    /// errors would thin exactly when a heavy tail has made them look small).
    #[default]
    Thinned,
}

impl Schedule {
    /// Gather at iteration `i` (counted since the counts last changed)?
    pub fn gathers(self, i: u64) -> bool {
        match self {
            Schedule::Every => true,
            Schedule::Thinned => i < 32 || (i / 16).is_multiple_of(8),
        }
    }
}
