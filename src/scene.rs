//! Scenes: the TOML scene file, OBJ/MTL meshes (tobj), materials, lights, camera.
//!
//! Errors name the file and the problem; nothing here panics on bad input.

use crate::geometry::Geometry;
use glam::Vec3;
use serde::Deserialize;
use std::io::{BufReader, Cursor};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
#[error("{file}: {problem}")]
pub struct SceneError {
    pub file: String,
    pub problem: String,
}

fn err(file: impl Into<String>, problem: impl Into<String>) -> SceneError {
    SceneError {
        file: file.into(),
        problem: problem.into(),
    }
}

/// Surface scattering; a closed set matched in the hot loops.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Material {
    /// Two-sided Lambertian with albedo `Kd`.
    Diffuse { albedo: Vec3 },
    /// Ideal mirror with reflectance `Ks`.
    Mirror { reflectance: Vec3 },
    /// Ideal smooth dielectric with index of refraction `Ni`.
    Glass { ior: f32 },
}

impl Material {
    pub fn is_diffuse(&self) -> bool {
        matches!(self, Material::Diffuse { .. })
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
    pub components: Option<crate::render::Schedule>,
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
}

/// One mesh ready for the scene: triangles, per-triangle material and emission.
pub struct MeshData {
    pub tris: Vec<[Vec3; 3]>,
    pub normals: Vec<Option<[Vec3; 3]>>,
    pub material: Vec<Material>,
    pub emission: Vec<Vec3>,
}

pub const DEFAULT_MATERIAL: Material = Material::Diffuse {
    albedo: Vec3::splat(0.5),
};

#[inline]
pub fn luminance(c: Vec3) -> f32 {
    0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z
}

impl Scene {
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
        let mut seen = std::collections::HashSet::new();
        let (mut degenerate, mut duplicate) = (0usize, 0usize);
        for m in meshes {
            for (k, t) in m.tris.iter().enumerate() {
                if (t[1] - t[0]).cross(t[2] - t[0]).length_squared() == 0.0 {
                    degenerate += 1;
                    continue;
                }
                let mut key = t.map(|v| v.to_array().map(f32::to_bits));
                key.sort_unstable();
                if !seen.insert(key) {
                    duplicate += 1;
                    continue;
                }
                let mat = m.material[k];
                let id = match materials.iter().position(|x| *x == mat) {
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
        let geometry = Geometry::build(&tri_vertices, true);
        let mut scene = Scene {
            name: name.to_string(),
            camera,
            geometry,
            tri_vertices,
            tri_normals,
            tri_material,
            tri_emission,
            materials,
            lights,
            light_cdf: Vec::new(),
            light_prob: Vec::new(),
            tri_light,
            defaults,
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
        let t = &self.tri_vertices[tri as usize];
        (t[1] - t[0]).cross(t[2] - t[0]).normalize_or_zero()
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

    /// Pick a light by power with a uniform number u.
    #[inline]
    pub fn pick_light(&self, u: f32) -> usize {
        let i = self.light_cdf.partition_point(|&c| c <= u);
        i.min(self.lights.len() - 1)
    }

    /// Largest side of the scene's bounding box.
    pub fn size(&self) -> f32 {
        (self.geometry.bounds_max - self.geometry.bounds_min).max_element()
    }
}

// ---------------------------------------------------------------------------------------------
// Scene files

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneFile {
    camera: Option<CameraDef>,
    #[serde(default)]
    mesh: Vec<MeshDef>,
    #[serde(default)]
    light: Vec<LightDef>,
    #[serde(default)]
    render: RenderDefaults,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraDef {
    eye: [f32; 3],
    target: [f32; 3],
    #[serde(default = "default_up")]
    up: [f32; 3],
    vfov_deg: f32,
    width: u32,
    height: u32,
}

fn default_up() -> [f32; 3] {
    [0.0, 1.0, 0.0]
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MeshDef {
    obj: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LightDef {
    #[serde(rename = "type")]
    kind: String,
    position: [f32; 3],
    intensity: [f32; 3],
}

/// Where the files named by a scene come from: the file system, or the embedded assets.
pub trait Resolver {
    fn read(&self, name: &str) -> Result<String, String>;
    fn display(&self, name: &str) -> String;
}

struct FsResolver {
    dir: PathBuf,
}

/// Largest OBJ or MTL file read (bytes): a mesh file larger than this is refused before it
/// is read (and only regular files are read: a FIFO or a device would block or never end).
pub const MAX_MESH_FILE: u64 = 4 << 30;

/// A mesh or material file as text: UTF-8, or Latin-1 and other 8-bit text read lossily (a
/// byte that is not UTF-8 becomes U+FFFD; exporters write names and comments in Latin-1).
pub fn read_text_lossy(path: &Path) -> Result<String, String> {
    let m = std::fs::metadata(path).map_err(|e| e.to_string())?;
    if !m.is_file() {
        return Err("not a regular file".into());
    }
    if m.len() > MAX_MESH_FILE {
        return Err(format!("{} bytes; the limit is {MAX_MESH_FILE}", m.len()));
    }
    let bytes = std::fs::read(path).map_err(|e| e.to_string())?;
    Ok(match String::from_utf8(bytes) {
        Ok(s) => s,
        Err(e) => String::from_utf8_lossy(e.as_bytes()).into_owned(),
    })
}

/// Rewrite an MTL or OBJ text into the forms tobj reads without failing or panicking, as
/// common loaders accept them: a byte-order mark dropped; runs of whitespace as one space;
/// colour lines (`Ka`, `Kd`, `Ks`, `Ke`, `Tf`) with one or two numbers completed (g and b
/// default to r, as the MTL format says), bare ones dropped; an empty material name in
/// `newmtl` / `usemtl` given a placeholder. tobj 4 panics on a colour line with fewer than
/// three numbers; this guards it.
pub fn normalise_mtl_obj(text: &str) -> String {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut out = String::with_capacity(text.len() + 64);
    for line in text.lines() {
        let mut words = line.split_whitespace();
        let Some(key) = words.next() else {
            out.push('\n');
            continue;
        };
        let rest: Vec<&str> = words.collect();
        match key {
            "Ka" | "Kd" | "Ks" | "Ke" | "Tf"
                if rest.first().is_none_or(|w| w.parse::<f32>().is_ok()) =>
            {
                match rest.len() {
                    0 => {}
                    1 => out.push_str(&format!("{key} {0} {0} {0}", rest[0])),
                    2 => out.push_str(&format!("{key} {} {} {}", rest[0], rest[1], rest[0])),
                    _ => out.push_str(&format!("{key} {}", rest.join(" "))),
                }
            }
            "newmtl" | "usemtl" if rest.is_empty() => {
                out.push_str(&format!("{key} (unnamed)"));
            }
            _ => {
                out.push_str(key);
                for w in &rest {
                    out.push(' ');
                    out.push_str(w);
                }
            }
        }
        out.push('\n');
    }
    out
}

/// Largest vertex coordinate accepted: far beyond any scene, small enough that extents,
/// areas and the BVH's bounds stay finite in f32 (obvhs indexes out of bounds on an extent
/// that overflows).
pub const MAX_COORDINATE: f32 = 1e15;

impl Resolver for FsResolver {
    fn read(&self, name: &str) -> Result<String, String> {
        read_text_lossy(&self.dir.join(name))
    }
    fn display(&self, name: &str) -> String {
        self.dir.join(name).display().to_string()
    }
}

/// The assets compiled into the binary, so `bdpm` works from any directory.
pub struct EmbeddedResolver;

pub const EMBEDDED: &[(&str, &str)] = &[
    ("default.toml", include_str!("../assets/default.toml")),
    (
        "paper_cornell.toml",
        include_str!("../assets/paper_cornell.toml"),
    ),
    (
        "cornell_gray.obj",
        include_str!("../assets/cornell_gray.obj"),
    ),
    (
        "cornell_gray.mtl",
        include_str!("../assets/cornell_gray.mtl"),
    ),
];

impl Resolver for EmbeddedResolver {
    fn read(&self, name: &str) -> Result<String, String> {
        EMBEDDED
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, s)| s.to_string())
            .ok_or_else(|| "no such embedded asset".to_string())
    }
    fn display(&self, name: &str) -> String {
        format!("embedded:{name}")
    }
}

fn vec3(a: [f32; 3]) -> Vec3 {
    Vec3::from(a)
}

fn finite3(a: [f32; 3]) -> bool {
    a.iter().all(|x| x.is_finite())
}

/// Load a scene file from disk.
pub fn load_scene(path: &Path) -> Result<Scene, SceneError> {
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(path)
        .map_err(|e| err(&shown, format!("cannot read the scene file: {e}")))?;
    let dir = path
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."));
    let dir = if dir.as_os_str().is_empty() {
        PathBuf::from(".")
    } else {
        dir
    };
    parse_scene(&shown, &text, &FsResolver { dir })
}

/// The embedded default scene.
pub fn default_scene() -> Result<Scene, SceneError> {
    embedded_scene("default")
}

/// A scene compiled into the binary, by name (`default`, `paper_cornell`).
pub fn embedded_scene(name: &str) -> Result<Scene, SceneError> {
    let file = format!("{name}.toml");
    let shown = format!("embedded:{name}");
    let text = EmbeddedResolver.read(&file).map_err(|_| {
        let names: Vec<&str> = EMBEDDED
            .iter()
            .filter_map(|(n, _)| n.strip_suffix(".toml"))
            .collect();
        err(
            &shown,
            format!("no such embedded scene (there are: {})", names.join(", ")),
        )
    })?;
    parse_scene(&shown, &text, &EmbeddedResolver)
}

/// Parse scene TOML; meshes are read through `resolver`.
pub fn parse_scene(shown: &str, text: &str, resolver: &dyn Resolver) -> Result<Scene, SceneError> {
    let file: SceneFile = toml::from_str(text)
        .map_err(|e| err(shown, format!("malformed scene TOML: {}", e.message())))?;
    let cam = file
        .camera
        .ok_or_else(|| err(shown, "no [camera] table: a scene needs a camera"))?;
    if !(finite3(cam.eye) && finite3(cam.target) && finite3(cam.up)) {
        return Err(err(shown, "camera eye/target/up must be finite numbers"));
    }
    if cam.width == 0 || cam.height == 0 {
        return Err(err(shown, "camera width and height must be at least 1"));
    }
    if !(cam.vfov_deg > 0.0 && cam.vfov_deg < 179.0) {
        return Err(err(
            shown,
            "camera vfov_deg must be between 0 and 179 degrees",
        ));
    }
    let forward = (vec3(cam.target) - vec3(cam.eye)).normalize_or_zero();
    let right = forward.cross(vec3(cam.up)).normalize_or_zero();
    if forward == Vec3::ZERO || right == Vec3::ZERO {
        return Err(err(
            shown,
            "camera target equals eye, or up is parallel to the view direction",
        ));
    }
    let up = right.cross(forward);
    let camera = Camera {
        eye: vec3(cam.eye),
        forward,
        right,
        up,
        tan_half_vfov: (cam.vfov_deg.to_radians() * 0.5).tan(),
        width: cam.width,
        height: cam.height,
    };
    let mut meshes = Vec::new();
    for m in &file.mesh {
        meshes.push(load_obj(&m.obj, resolver)?);
    }
    let mut points = Vec::new();
    for l in &file.light {
        if l.kind != "point" {
            return Err(err(shown, format!("unknown light type \"{}\" (supported: \"point\"; area lights come from Ke in the MTL)", l.kind)));
        }
        if !finite3(l.position) || !finite3(l.intensity) || l.intensity.iter().any(|&x| x < 0.0) {
            return Err(err(
                shown,
                "light position and intensity must be finite, intensity non-negative",
            ));
        }
        points.push((vec3(l.position), vec3(l.intensity)));
    }
    let r = &file.render;
    if let (Some(a), Some(b)) = (r.radius, r.radius_rel) {
        return Err(err(
            shown,
            format!("render.radius = {a} and render.radius_rel = {b} both given: say one"),
        ));
    }
    if let Some(l) = file.light.iter().find(|l| {
        let p = vec3(l.intensity);
        p.max_element() > 1e30
    }) {
        return Err(err(
            shown,
            format!(
                "light intensity {:?} is too large (at most 1e30 per channel: the accumulators square it)",
                l.intensity
            ),
        ));
    }
    if let Some(x) = r.radius {
        if !(x > 0.0 && x.is_finite()) {
            return Err(err(
                shown,
                format!("render.radius must be a positive number (got {x})"),
            ));
        }
    }
    if let Some(x) = r.radius_rel {
        if !(x > 0.0 && x.is_finite()) {
            return Err(err(
                shown,
                format!("render.radius_rel must be a positive number (got {x})"),
            ));
        }
    }
    if r.nf == Some(0) || r.nb == Some(0) {
        return Err(err(shown, "render.nf and render.nb must be at least 1"));
    }
    if meshes.iter().all(|m| m.tris.is_empty()) {
        return Err(err(
            shown,
            "the scene has no geometry: add a [[mesh]] with obj = \"file.obj\"",
        ));
    }
    Scene::from_parts(shown, camera, meshes, points, file.render)
}

fn parse_material(m: &tobj::Material) -> (Material, Vec3) {
    let illum = m.illumination_model.unwrap_or(2);
    let kd = m.diffuse.map(vec3).unwrap_or(Vec3::splat(0.5));
    let ks = m.specular.map(vec3).unwrap_or(Vec3::ONE);
    let ke = m
        .emissive
        .map(vec3)
        .or_else(|| {
            m.unknown_param.get("Ke").and_then(|s| {
                let v: Vec<f32> = s
                    .split_whitespace()
                    .filter_map(|x| x.parse().ok())
                    .collect();
                (v.len() == 3).then(|| Vec3::new(v[0], v[1], v[2]))
            })
        })
        .unwrap_or(Vec3::ZERO)
        .max(Vec3::ZERO);
    let mat = match illum {
        3 | 5 => Material::Mirror {
            reflectance: ks.clamp(Vec3::ZERO, Vec3::ONE),
        },
        4 | 6 | 7 if m.optical_density.is_some() => Material::Glass {
            ior: m.optical_density.unwrap_or(1.5).max(1.0001),
        },
        _ => Material::Diffuse {
            albedo: kd.clamp(Vec3::ZERO, Vec3::ONE),
        },
    };
    (mat, ke)
}

/// Load one OBJ (and its MTL) through the resolver.
pub fn load_obj(name: &str, resolver: &dyn Resolver) -> Result<MeshData, SceneError> {
    let shown = resolver.display(name);
    let text = resolver
        .read(name)
        .map_err(|e| err(&shown, format!("cannot read the OBJ file: {e}")))?;
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: false,
        ignore_points: true,
        ignore_lines: true,
    };
    let obj_dir = Path::new(name)
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default();
    let mut warnings = Vec::new();
    let text = normalise_mtl_obj(&text);
    let mut reader = BufReader::new(Cursor::new(text.as_bytes()));
    // Why a material library failed, for the warning (tobj only says "open file failed").
    let mtl_problem = std::cell::RefCell::new(None::<String>);
    let loaded = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        tobj::load_obj_buf(&mut reader, &opts, |mtl: &Path| {
            let rel = obj_dir.join(mtl);
            let rel_s = rel.to_string_lossy().replace('\\', "/");
            match resolver.read(&rel_s) {
                Ok(s) => {
                    let s = normalise_mtl_obj(&s);
                    let r = tobj::load_mtl_buf(&mut BufReader::new(Cursor::new(s.into_bytes())));
                    if let Err(e) = &r {
                        *mtl_problem.borrow_mut() =
                            Some(format!("{}: {e}", resolver.display(&rel_s)));
                    }
                    r
                }
                Err(e) => {
                    *mtl_problem.borrow_mut() = Some(format!("{}: {e}", resolver.display(&rel_s)));
                    Err(tobj::LoadError::OpenFileFailed)
                }
            }
        })
    }))
    .map_err(|_| {
        err(
            &shown,
            "the OBJ/MTL reader failed on this file (malformed input)",
        )
    })?;
    let (models, mats) = loaded.map_err(|e| err(&shown, format!("malformed OBJ: {e}")))?;
    let mats = match mats {
        Ok(m) => m,
        Err(e) => {
            let why = mtl_problem
                .borrow()
                .clone()
                .unwrap_or_else(|| e.to_string());
            warnings.push(format!(
                "{shown}: material library not loaded ({why}); faces use gray Lambert 0.5"
            ));
            Vec::new()
        }
    };
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    let parsed: Vec<(Material, Vec3)> = mats.iter().map(parse_material).collect();
    if let Some((m, (_, e))) = mats
        .iter()
        .zip(&parsed)
        .find(|(_, (_, e))| e.max_element().is_nan() || e.max_element() > 1e30)
    {
        return Err(err(
            &shown,
            format!(
                "material \"{}\": emission Ke {e} is too large (at most 1e30: the accumulators square it)",
                m.name
            ),
        ));
    }
    let mut out = MeshData {
        tris: Vec::new(),
        normals: Vec::new(),
        material: Vec::new(),
        emission: Vec::new(),
    };
    for model in &models {
        let mesh = &model.mesh;
        if mesh.positions.iter().any(|x| !x.is_finite()) {
            return Err(err(
                &shown,
                format!(
                    "object \"{}\" has a NaN or infinite vertex coordinate",
                    model.name
                ),
            ));
        }
        if let Some(x) = mesh.positions.iter().find(|x| x.abs() > MAX_COORDINATE) {
            return Err(err(
                &shown,
                format!(
                    "object \"{}\" has a vertex coordinate {x:e}, beyond the {MAX_COORDINATE:e} bdpm accepts",
                    model.name
                ),
            ));
        }
        let has_normals =
            !mesh.normal_indices.is_empty() && mesh.normal_indices.len() == mesh.indices.len();
        if has_normals && mesh.normals.iter().any(|x| !x.is_finite()) {
            return Err(err(
                &shown,
                format!("object \"{}\" has a NaN or infinite normal", model.name),
            ));
        }
        let (mat, emit) = mesh
            .material_id
            .and_then(|id| parsed.get(id).copied())
            .unwrap_or((DEFAULT_MATERIAL, Vec3::ZERO));
        for (f, tri) in mesh.indices.chunks(3).enumerate() {
            if tri.len() < 3 {
                return Err(err(
                    &shown,
                    format!("object \"{}\": face with fewer than 3 vertices", model.name),
                ));
            }
            // The three corners of face f from `data` (x, y, z triples), or an error naming it.
            let corners =
                |idx: [u32; 3], data: &[f32], what: &str| -> Result<[Vec3; 3], SceneError> {
                    let count = data.len() / 3;
                    let mut c = [Vec3::ZERO; 3];
                    for k in 0..3 {
                        let i = idx[k] as usize;
                        if i >= count {
                            return Err(err(
                                &shown,
                                format!(
                                "object \"{}\": face {} uses {what} {} but there are only {count}",
                                model.name,
                                f + 1,
                                i + 1
                            ),
                            ));
                        }
                        c[k] = Vec3::new(data[3 * i], data[3 * i + 1], data[3 * i + 2]);
                    }
                    Ok(c)
                };
            let v = corners([tri[0], tri[1], tri[2]], &mesh.positions, "vertex")?;
            let normals = if has_normals {
                let ni = &mesh.normal_indices[3 * f..3 * f + 3];
                Some(
                    corners([ni[0], ni[1], ni[2]], &mesh.normals, "normal")?
                        .map(Vec3::normalize_or_zero),
                )
            } else {
                None
            };
            out.tris.push(v);
            out.normals.push(normals);
            out.material.push(mat);
            out.emission.push(emit);
        }
    }
    if out.tris.is_empty() {
        return Err(err(&shown, "the OBJ has no faces"));
    }
    Ok(out)
}

/// Load the scene a command names, with the resolution overrides applied.
pub fn open_scene(name: &str, width: Option<u32>, height: Option<u32>) -> anyhow::Result<Scene> {
    let mut scene = match name.strip_prefix("embedded:") {
        Some(n) => embedded_scene(n)?,
        None => load_scene(Path::new(name))?,
    };
    let (w, h) = (
        width.unwrap_or(scene.camera.width),
        height.unwrap_or(scene.camera.height),
    );
    if w == 0 || h == 0 {
        anyhow::bail!("width and height must be at least 1");
    }
    if w > 16384 || h > 16384 {
        anyhow::bail!("width and height must be at most 16384");
    }
    scene.camera = scene.camera.with_resolution(w, h);
    Ok(scene)
}
