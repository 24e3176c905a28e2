//! The TOML scene file: camera, meshes, point lights and render defaults; and the scenes
//! compiled into the binary.

use super::lint::quoted;
use super::Camera;
use super::{err, load_obj, read_text_lossy, RenderDefaults, Scene, SceneError, MAX_COORDINATE};
use glam::Vec3;
use serde::Deserialize;
use std::path::{Path, PathBuf};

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

/// Three numbers, neither more nor fewer (toml's own reading of `[f32; 3]` drops a fourth in
/// silence).
fn three<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[f32; 3], D::Error> {
    let v: Vec<f32> = Deserialize::deserialize(d)?;
    <[f32; 3]>::try_from(v.as_slice()).map_err(|_| {
        serde::de::Error::custom(format!("expected three numbers [x, y, z], got {}", v.len()))
    })
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraDef {
    #[serde(deserialize_with = "three")]
    eye: [f32; 3],
    #[serde(deserialize_with = "three")]
    target: [f32; 3],
    #[serde(default = "default_up", deserialize_with = "three")]
    up: [f32; 3],
    vfov_deg: f32,
    /// Either may be left to the command line (`--width`, `--height`; `open_scene` asks).
    width: Option<u32>,
    height: Option<u32>,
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
    #[serde(deserialize_with = "three")]
    position: [f32; 3],
    #[serde(deserialize_with = "three")]
    intensity: [f32; 3],
}

/// Where the files named by a scene come from: the file system, or the embedded assets.
pub trait Resolver {
    fn read(&self, name: &str) -> Result<String, String>;
    fn display(&self, name: &str) -> String;
}

struct FsResolver {
    dir: PathBuf,
    /// Every file read, so that the commands can refuse an output that is one of them.
    read: std::cell::RefCell<Vec<PathBuf>>,
}

impl Resolver for FsResolver {
    fn read(&self, name: &str) -> Result<String, String> {
        let p = self.dir.join(name);
        self.read.borrow_mut().push(p.clone());
        read_text_lossy(&p)
    }
    fn display(&self, name: &str) -> String {
        self.dir.join(name).display().to_string()
    }
}

/// The assets compiled into the binary, so `bdpm` works from any directory.
pub struct EmbeddedResolver;

pub const EMBEDDED: &[(&str, &str)] = &[
    ("default.toml", include_str!("../../assets/default.toml")),
    (
        "paper_cornell.toml",
        include_str!("../../assets/paper_cornell.toml"),
    ),
    (
        "cornell_gray.obj",
        include_str!("../../assets/cornell_gray.obj"),
    ),
    (
        "cornell_gray.mtl",
        include_str!("../../assets/cornell_gray.mtl"),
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

/// Where `key` of the `index`-th table `table` (`camera`, `light`, `render`) is set in the
/// scene text: " at line N"; empty where it is not found (a default, an inline table).
fn line_of(text: &str, table: &str, index: usize, key: &str) -> String {
    let mut current = String::new();
    let mut seen: usize = 0;
    for (k, line) in text.lines().enumerate() {
        let t = line.trim();
        if let Some(h) = t.strip_prefix('[') {
            let name = h
                .trim_start_matches('[')
                .split(']')
                .next()
                .unwrap_or("")
                .trim();
            current = name.to_string();
            if current == table {
                seen += 1;
            }
            continue;
        }
        let at_key = t
            .strip_prefix(key)
            .is_some_and(|r| r.trim_start().starts_with('='));
        if current == table && seen == index + 1 && at_key {
            return format!(" at line {}", k + 1);
        }
    }
    String::new()
}

/// toml's type errors in the scene's words: Rust's type names become what a scene writes.
fn plain_toml_message(m: &str) -> String {
    let mut m = m
        .replace(
            "expected u32",
            "expected a whole number from 0 to 4294967295",
        )
        .replace("expected u64", "expected a whole number, 0 or more")
        .replace("expected f32", "expected a number")
        .replace("expected f64", "expected a number")
        .replace("expected struct CameraDef", "expected a [camera] table")
        .replace(
            "expected struct RenderDefaults",
            "expected a [render] table",
        )
        .replace(
            "expected an array of length 3",
            "expected three numbers [x, y, z]",
        );
    if m.contains("wanted string or table") {
        m += " (components = \"every\" or \"thinned\")";
    }
    if m.contains("number too large to fit in target type") {
        m += " (TOML's whole numbers end at 9223372036854775807)";
    }
    m
}

/// The largest scene file read (a scene of 100000 point lights is about 10 MB).
pub const MAX_SCENE_FILE: u64 = 64 << 20;

/// A bare OBJ (and its MTLs) as a scene: a camera outside its bounding box on the side
/// (+z, -z, +x or -x with +y up; +y or -y) from which the most surface area faces it (a closed model
/// shows half its area from any side and is seen from +z, the OBJ convention; an open box
/// is seen through its opening), framing it with a 40 degree field of view at 256x256; its
/// emissive materials as lights, or, where it has none, a point light at the camera. What
/// was assumed is in `Scene::notes`.
fn obj_scene(path: &Path, shown: &str, resolver: &FsResolver) -> Result<Scene, SceneError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    let mesh = load_obj(&name, resolver)?;
    if mesh.tris.is_empty() {
        return Err(err(shown, "the OBJ has no faces"));
    }
    let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    for t in &mesh.tris {
        for v in t {
            lo = lo.min(*v);
            hi = hi.max(*v);
        }
    }
    let centre = 0.5 * (lo + hi);
    let radius = (0.5 * (hi - lo).length()).max(1e-6);
    let vfov = 40f32;
    let distance = radius / (0.5 * vfov.to_radians()).tan() * 1.1;
    // The side whose direction most of the area faces (a 5% margin keeps +z on a tie).
    // (the camera's side, its up, its name); from above or below, +y is not up.
    let sides = [
        (Vec3::Z, Vec3::Y, "+z"),
        (Vec3::NEG_Z, Vec3::Y, "-z"),
        (Vec3::X, Vec3::Y, "+x"),
        (Vec3::NEG_X, Vec3::Y, "-x"),
        (Vec3::Y, Vec3::NEG_Z, "+y"),
        (Vec3::NEG_Y, Vec3::Z, "-y"),
    ];
    let facing = |d: Vec3| -> f32 {
        mesh.tris
            .iter()
            .map(|t| {
                let n = (t[1] - t[0]).cross(t[2] - t[0]);
                0.5 * n.dot(d).max(0.0)
            })
            .sum()
    };
    let areas: Vec<f32> = sides.iter().map(|(d, _, _)| facing(*d)).collect();
    let mut pick = 0;
    for k in 1..sides.len() {
        if areas[k] > areas[pick] * 1.05 {
            pick = k;
        }
    }
    let (towards, up, side) = sides[pick];
    let extent = 0.5 * (hi - lo).abs().dot(towards.abs());
    let eye = centre + towards * (distance + extent);
    let forward = -towards;
    let right = forward.cross(up).normalize();
    let camera = Camera {
        eye,
        forward,
        right,
        up: right.cross(forward),
        tan_half_vfov: (0.5 * vfov.to_radians()).tan(),
        width: 256,
        height: 256,
    };
    let emissive = mesh.emission.iter().any(|e| e.max_element() > 0.0);
    let mut notes = vec![format!(
        "{shown}: no scene file; the camera looks at the model's centre from {side} (256x256, 40 degrees)"
    )];
    let points = if emissive {
        notes.push("its emissive materials are the lights".into());
        Vec::new()
    } else {
        // Irradiance pi at the model's centre: a white Lambert surface there reads about 1.
        let d2 = (eye - centre).length_squared();
        let i = std::f32::consts::PI * d2;
        notes.push(format!(
            "no emissive material: a point light at the camera, intensity {i:.3e} W/sr"
        ));
        vec![(eye, Vec3::splat(i))]
    };
    let mut scene =
        Scene::from_parts(shown, camera, vec![mesh], points, RenderDefaults::default())?;
    scene.notes = notes;
    Ok(scene)
}

/// Load a scene file from disk: scene TOML, or a bare OBJ (`obj_scene`).
pub fn load_scene(path: &Path) -> Result<Scene, SceneError> {
    let shown = path.display().to_string();
    if path.as_os_str() == "-" {
        return Err(err(
            &shown,
            "a scene is read from a file, not from standard input: save it and give its name",
        ));
    }
    // Its kind and size first, from the metadata: opening a FIFO would wait for a writer,
    // and a device or a huge file would be read until memory runs out.
    let m = std::fs::metadata(path)
        .map_err(|e| err(&shown, format!("cannot read the scene file: {e}")))?;
    if !m.is_file() {
        return Err(err(
            &shown,
            "the scene is not a regular file (a folder, a FIFO or a device)",
        ));
    }
    let is_obj = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("obj"));
    if !is_obj && m.len() > MAX_SCENE_FILE {
        return Err(err(
            &shown,
            format!(
                "the scene file is {} bytes; the limit is {MAX_SCENE_FILE} (meshes belong in OBJ files)",
                m.len()
            ),
        ));
    }
    let dir = path
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."));
    let dir = if dir.as_os_str().is_empty() {
        PathBuf::from(".")
    } else {
        dir
    };
    let resolver = FsResolver {
        dir,
        read: Default::default(),
    };
    let mut scene = if is_obj {
        obj_scene(path, &shown, &resolver)?
    } else {
        let bytes = std::fs::read(path)
            .map_err(|e| err(&shown, format!("cannot read the scene file: {e}")))?;
        let text = String::from_utf8(bytes).map_err(|e| {
            let ok = &e.as_bytes()[..e.utf8_error().valid_up_to()];
            let line = ok.iter().filter(|&&b| b == b'\n').count() + 1;
            let col = ok.len() - ok.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1) + 1;
            err(
                &shown,
                format!(
                    "the scene file is not UTF-8 text: byte {} (line {line}, column {col}) is not valid UTF-8",
                    ok.len() + 1
                ),
            )
        })?;
        parse_scene(&shown, &text, &resolver)?
    };
    // A bare OBJ is read through the resolver: it is not listed twice.
    scene.sources = std::iter::once(path.to_path_buf())
        .chain(resolver.read.into_inner())
        .collect();
    scene.sources.dedup();
    Ok(scene)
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
    // Long: the scene file's tables checked in order, each message naming the key and value it
    // found.
    let file: SceneFile = toml::from_str(text).map_err(|e| {
        // Where: the line and column of the span toml reports, and the line itself.
        let mut single = "";
        let place = e.span().map_or(String::new(), |sp| {
            let before = &text[..sp.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let col = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
            let src = quoted(text.lines().nth(line - 1).unwrap_or(""));
            if src.starts_with("[[camera]]") || src.starts_with("[[render]]") {
                single = " ([camera] and [render] are single tables: one pair of brackets)";
            }
            if src.starts_with("[mesh]") || src.starts_with("[light]") {
                single = " (meshes and lights are arrays of tables: write [[mesh]] and [[light]])";
            }
            format!(" at line {line}, column {col} (`{src}`)")
        });
        // A mesh under another name is read as TOML: say what it looks like.
        let first = text
            .lines()
            .map(str::trim)
            .find(|l| !l.is_empty() && !l.starts_with('#'))
            .unwrap_or("");
        let obj_like = ["v ", "vn ", "vt ", "f ", "o ", "g ", "mtllib ", "usemtl "]
            .iter()
            .any(|k| first.starts_with(k));
        err(
            shown,
            format!(
                "malformed scene TOML{place}: {}{single}{}",
                plain_toml_message(e.message()),
                if obj_like {
                    " (the file reads as an OBJ mesh: a bare mesh is taken as a scene when its name ends in .obj)"
                } else {
                    ""
                }
            ),
        )
    })?;
    let cam = file
        .camera
        .ok_or_else(|| err(shown, "no [camera] table: a scene needs a camera"))?;
    let at = |table: &str, index: usize, key: &str| line_of(text, table, index, key);
    for (what, v) in [("eye", cam.eye), ("target", cam.target), ("up", cam.up)] {
        if !finite3(v) {
            return Err(err(
                shown,
                format!(
                    "camera.{what} = {v:?}{}: each coordinate must be a finite number",
                    at("camera", 0, what)
                ),
            ));
        }
        if let Some(x) = v.iter().find(|x| x.abs() > MAX_COORDINATE) {
            return Err(err(
                shown,
                format!(
                    "camera.{what} = {v:?}{} has a coordinate {x:e}, beyond the {MAX_COORDINATE:e} bdpm accepts",
                    at("camera", 0, what)
                ),
            ));
        }
    }
    for (what, v) in [("width", cam.width), ("height", cam.height)] {
        if v == Some(0) {
            return Err(err(
                shown,
                format!(
                    "camera.{what} = 0{}: an image side must be 1 to 16384 pixels",
                    at("camera", 0, what)
                ),
            ));
        }
    }
    if !(cam.vfov_deg > 0.0 && cam.vfov_deg < 179.0) {
        return Err(err(
            shown,
            format!(
                "camera.vfov_deg = {}{}: the vertical field of view must lie above 0 and below 179 degrees",
                cam.vfov_deg,
                at("camera", 0, "vfov_deg")
            ),
        ));
    }
    let forward = (vec3(cam.target) - vec3(cam.eye)).normalize_or_zero();
    let right = forward.cross(vec3(cam.up)).normalize_or_zero();
    if forward == Vec3::ZERO {
        return Err(err(
            shown,
            format!(
                "camera.target = {:?}{} is the eye's position: the camera looks nowhere",
                cam.target,
                at("camera", 0, "target")
            ),
        ));
    }
    if right == Vec3::ZERO {
        return Err(err(
            shown,
            format!(
                "camera.up = {:?}{} is zero or parallel to the view direction {:?} (target - eye): give a direction across it",
                cam.up,
                at("camera", 0, "up"),
                (vec3(cam.target) - vec3(cam.eye)).to_array()
            ),
        ));
    }
    let up = right.cross(forward);
    let camera = Camera {
        eye: vec3(cam.eye),
        forward,
        right,
        up,
        tan_half_vfov: (cam.vfov_deg.to_radians() * 0.5).tan(),
        // (0: not given; `open_scene` takes the command line's or says so)
        width: cam.width.unwrap_or(0),
        height: cam.height.unwrap_or(0),
    };
    let mut meshes = Vec::new();
    for (k, m) in file.mesh.iter().enumerate() {
        // (its line looked up only for a message: a scene may list many meshes)
        let entry = || format!("mesh {} (obj = {:?}{})", k + 1, m.obj, at("mesh", k, "obj"));
        if m.obj.trim().is_empty() {
            return Err(err(
                shown,
                format!("{}: the OBJ file's name is empty", entry()),
            ));
        }
        // A file that cannot be read is named with the entry that names it.
        meshes.push(load_obj(&m.obj, resolver).map_err(|mut e| {
            if e.problem.starts_with("cannot read") {
                e.problem = format!("{} (named by {} in {shown})", e.problem, entry());
            }
            e
        })?);
    }
    let mut points = Vec::new();
    for (k, l) in file.light.iter().enumerate() {
        if l.kind != "point" {
            return Err(err(shown, format!("light {}{}: unknown type \"{}\" (supported: \"point\"; area lights come from Ke in the MTL)", k + 1, at("light", k, "type"), l.kind)));
        }
        if !finite3(l.position) {
            return Err(err(
                shown,
                format!(
                    "light {}: position = {:?}{}: each coordinate must be a finite number",
                    k + 1,
                    l.position,
                    at("light", k, "position")
                ),
            ));
        }
        if !finite3(l.intensity) || l.intensity.iter().any(|&x| x < 0.0) {
            return Err(err(
                shown,
                format!(
                    "light {}: intensity = {:?}{}: each channel must be a finite number, 0 or more",
                    k + 1,
                    l.intensity,
                    at("light", k, "intensity")
                ),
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
    if let Some((k, l)) = file.light.iter().enumerate().find(|(_, l)| {
        let p = vec3(l.intensity);
        p.max_element() > super::MAX_EMISSION
    }) {
        return Err(err(
            shown,
            format!(
                "light {}: intensity = {:?}{} is too large (at most {:e} per channel: the EXR stores the moments, squares of the radiance, as 32-bit floats)",
                k + 1,
                l.intensity,
                at("light", k, "intensity"),
                super::MAX_EMISSION
            ),
        ));
    }
    for (key, v) in [("radius", r.radius), ("radius_rel", r.radius_rel)] {
        if let Some(x) = v.filter(|x| !(*x > 0.0 && x.is_finite())) {
            return Err(err(
                shown,
                format!(
                    "render.{key} = {x}{}: the radius must be a positive number",
                    at("render", 0, key)
                ),
            ));
        }
    }
    for (key, v, lo) in [
        ("max_length", r.max_length, 2),
        ("diffuse_depth", r.diffuse_depth, 0),
    ] {
        if let Some(v) = v.filter(|&v| v < lo || v > super::MAX_LENGTH) {
            return Err(err(
                shown,
                format!(
                    "render.{key} = {v}{}: it must be {lo} to {}{}",
                    at("render", 0, key),
                    super::MAX_LENGTH,
                    if key == "max_length" {
                        " segments"
                    } else {
                        " diffuse scatterings"
                    }
                ),
            ));
        }
    }
    for (key, v, most) in [("nf", r.nf, u32::MAX as u64), ("nb", r.nb, 1 << 24)] {
        if let Some(v) = v.filter(|&v| v > most) {
            return Err(err(
                shown,
                format!(
                    "render.{key} = {v}{}: at most {most} paths per iteration{}",
                    at("render", 0, key),
                    if key == "nb" { " a pixel" } else { "" }
                ),
            ));
        }
        if v == Some(0) {
            return Err(err(
                shown,
                format!(
                    "render.{key} = 0{}: at least 1 path per iteration",
                    at("render", 0, key)
                ),
            ));
        }
    }
    if meshes.iter().all(|m| m.tris.is_empty()) {
        return Err(err(
            shown,
            "the scene has no geometry: add a [[mesh]] with obj = \"file.obj\"",
        ));
    }
    Scene::from_parts(shown, camera, meshes, points, file.render)
}

/// Load the scene a command names, with the resolution overrides applied.
pub fn open_scene(name: &str, width: Option<u32>, height: Option<u32>) -> anyhow::Result<Scene> {
    let _loading = super::progress::Loading::start();
    let mut scene = match name.strip_prefix("embedded:") {
        Some(n) => embedded_scene(n)?,
        None => load_scene(Path::new(name))?,
    };
    let (w, h) = (
        width.unwrap_or(scene.camera.width),
        height.unwrap_or(scene.camera.height),
    );
    // Each side named by where it came from: the flag, or the scene's camera.
    for (side, given, v) in [("width", width, w), ("height", height, h)] {
        if v == 0 && given.is_none() {
            anyhow::bail!(
                "{}: camera.{side} is not given: set it in [camera] (or give --{side} on the command line)",
                scene.name
            );
        }
        if !(1..=16384).contains(&v) {
            let from = match given {
                Some(_) => format!("--{side} {v}"),
                None => format!("{}: the camera's {side} {v}", scene.name),
            };
            anyhow::bail!("{from}: an image side must be 1 to 16384 pixels");
        }
    }
    scene.camera = scene.camera.with_resolution(w, h);
    Ok(scene)
}
