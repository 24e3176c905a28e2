//! OBJ meshes and MTL materials, read through tobj, with the forms real exporters write
//! (short colour lines, whitespace runs, empty names, Latin-1) accepted.

use super::file::Resolver;
use super::lint::{self, MAX_COORDINATE};
use super::{err, Material, MeshData, SceneError, DEFAULT_MATERIAL};
use glam::Vec3;
use std::io::{BufReader, Cursor};
use std::path::Path;

fn vec3(a: [f32; 3]) -> Vec3 {
    Vec3::from(a)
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
/// default to r, as the MTL format says), bare ones dropped; a texture coordinate of one
/// number completed with v = 0 (tobj refuses it); an empty material name in
/// `newmtl` / `usemtl` given a placeholder. tobj 4 panics on a colour line with fewer than
/// three numbers; this guards it.
pub fn normalise_mtl_obj(text: &str) -> String {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut out = String::with_capacity(text.len() + 64);
    for line in text.lines() {
        // Most lines are already in that form (vertices and faces): copied as they are.
        if is_plain(line) {
            out.push_str(line);
            out.push('\n');
        } else {
            rewrite_line(line, &mut out);
        }
    }
    out
}

/// One line of `normalise_mtl_obj`, rewritten into `out` with its newline.
fn rewrite_line(line: &str, out: &mut String) {
    let mut words = line.split_whitespace();
    let Some(key) = words.next() else {
        out.push('\n');
        return;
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
        // A texture coordinate of one number (u alone, as the format allows): v is 0.
        "vt" if rest.len() == 1 => out.push_str(&format!("vt {} 0", rest[0])),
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

/// Whether `normalise_mtl_obj` leaves `line` as it is: words of printable ASCII separated by
/// single spaces, not starting with a key it rewrites.
fn is_plain(line: &str) -> bool {
    let b = line.as_bytes();
    let words_ok = !b.is_empty()
        && b[0] != b' '
        && b[b.len() - 1] != b' '
        && b.iter().all(|&c| c > b' ' && c < 0x7f || c == b' ')
        && !b.windows(2).any(|w| w == b"  ");
    let key = line.split(' ').next().unwrap_or("");
    let short_vt = key == "vt" && !line["vt ".len().min(line.len())..].contains(' ');
    words_ok && !short_vt && !matches!(key, "Ka" | "Kd" | "Ks" | "Ke" | "Tf" | "newmtl" | "usemtl")
}

/// The material of an MTL entry and its emission. Values outside what the material can be
/// (an albedo or reflectance outside [0, 1], an index of refraction below 1 or not a number,
/// a negative emission) are clamped, each with a warning naming the material and the value.
fn parse_material(m: &tobj::Material, shown: &str, warnings: &mut Vec<String>) -> (Material, Vec3) {
    let illum = m.illumination_model.unwrap_or(2);
    let kd = m.diffuse.map(vec3).unwrap_or(Vec3::splat(0.5));
    let ks = m.specular.map(vec3).unwrap_or(Vec3::ONE);
    let ke_raw = m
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
        .unwrap_or(Vec3::ZERO);
    let mut warn = |what: &str, v: String, to: String| {
        warnings.push(format!(
            "{shown}: material \"{}\": {what} {v} is out of range; using {to}",
            m.name
        ))
    };
    let unit = |c: Vec3| c.clamp(Vec3::ZERO, Vec3::ONE);
    let in_unit = |c: Vec3| c.cmpge(Vec3::ZERO).all() && c.cmple(Vec3::ONE).all();
    // (a NaN is kept, for the caller to refuse: `max` would read it as 0, a light gone dark)
    let ke = if ke_raw.is_nan() {
        ke_raw
    } else {
        ke_raw.max(Vec3::ZERO)
    };
    if ke_raw.cmplt(Vec3::ZERO).any() {
        warn("Ke", format!("{ke_raw}"), format!("{ke}"));
    }
    // Glass needs its index of refraction: without Ni the material is Lambert (said below).
    let glass_without_ni = matches!(illum, 4 | 6 | 7) && m.optical_density.is_none();
    let mat = match illum {
        3 | 5 => {
            if !in_unit(ks) {
                warn("Ks", format!("{ks}"), format!("{}", unit(ks)));
            }
            Material::Mirror {
                reflectance: unit(ks),
            }
        }
        4 | 6 | 7 if !glass_without_ni => {
            let ni = m.optical_density.unwrap_or(1.5);
            // NaN fails the comparison and is replaced too.
            let ior = if ni >= 1.0001 { ni } else { 1.0001 };
            if ior != ni {
                warn("Ni", format!("{ni}"), format!("{ior}"));
            }
            Material::Glass { ior }
        }
        _ => {
            if !in_unit(kd) {
                warn("Kd", format!("{kd}"), format!("{}", unit(kd)));
            }
            Material::Diffuse { albedo: unit(kd) }
        }
    };
    if glass_without_ni {
        warnings.push(format!(
            "{shown}: material \"{}\": illum {illum} is glass, but no Ni gives its index of refraction: taken as Lambert",
            m.name
        ));
    }
    (mat, ke)
}

/// Load one OBJ (and its MTL) through the resolver.
pub fn load_obj(name: &str, resolver: &dyn Resolver) -> Result<MeshData, SceneError> {
    // Long: reading an OBJ with tobj and checking every face, material and value it gives, in
    // file order, so each message names what it found where.
    let shown = resolver.display(name);
    // The text as read is dropped once normalised: a large OBJ is held once, not twice.
    let text = normalise_mtl_obj(
        &resolver
            .read(name)
            .map_err(|e| err(&shown, format!("cannot read the OBJ file: {e}")))?,
    );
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
    let (lines_and_points, texture_without_vt) =
        lint::face_shapes(&text).map_err(|e| err(&shown, e))?;
    if let Some(w) = texture_without_vt {
        warnings.push(format!("{shown} {w}"));
    }
    // tobj reads a polyline of three points as a triangle: they are no surfaces.
    let text = if lines_and_points > 0 {
        warnings.push(format!(
            "{shown}: left out {lines_and_points} polyline and point element(s) (`l`, `p`): they are not surfaces"
        ));
        let t = lint::without_lines_and_points(&text);
        drop(text);
        t
    } else {
        text
    };
    let mut reader = BufReader::new(Cursor::new(text.as_bytes()));
    // Why a material library failed, for the warning (tobj only says "open file failed").
    let mtl_problem = std::cell::RefCell::new(None::<String>);
    // What each library says that bdpm does not use, for the warnings.
    let mtl_said = std::cell::RefCell::new(Vec::<String>::new());
    // The material libraries read, to name them in warnings.
    let mtl_read = std::cell::RefCell::new(Vec::<String>::new());
    let _stage = super::progress::enter(super::progress::Phase::Parsing);
    let loaded =
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            tobj::load_obj_buf(&mut reader, &opts, |mtl: &Path| {
                let path_of = |m: &Path| obj_dir.join(m).to_string_lossy().replace('\\', "/");
                let rel_s = path_of(mtl);
                // `mtllib a.mtl b.mtl` names two libraries (tobj reads one name with a space):
                // where no file has the whole name, each word is one, read in turn as one text.
                let whole = resolver.read(&rel_s);
                let libs: Vec<(String, Result<String, String>)> = match whole {
                    Err(_) if mtl.to_string_lossy().contains(' ') => mtl
                        .to_string_lossy()
                        .split_whitespace()
                        .map(|w| {
                            let r = path_of(Path::new(w));
                            let t = resolver.read(&r);
                            (r, t)
                        })
                        .collect(),
                    w => vec![(rel_s, w)],
                };
                let mut text = String::new();
                let mut problems = Vec::new();
                for (rel_s, read) in libs {
                    let lib = resolver.display(&rel_s);
                    match read {
                        Ok(s) => {
                            mtl_read.borrow_mut().push(lib.clone());
                            // (noted from the text as written: the normalisation drops a bare
                            // colour)
                            let (problem, notes) = lint::mtl_notes(&s);
                            mtl_said
                                .borrow_mut()
                                .extend(notes.into_iter().map(|n| format!("{lib}: {n}")));
                            problems.push(problem.map(|p| format!("{lib} {p}")));
                            text += &normalise_mtl_obj(&s);
                        }
                        Err(e) => {
                            *mtl_problem.borrow_mut() = Some(format!("{lib}: {e}"));
                            return Err(tobj::LoadError::OpenFileFailed);
                        }
                    }
                }
                let r = tobj::load_mtl_buf(&mut BufReader::new(Cursor::new(text.into_bytes())));
                if let Err(e) = &r {
                    // tobj names no line: the first line whose numbers do not parse.
                    *mtl_problem.borrow_mut() =
                        Some(problems.into_iter().flatten().next().unwrap_or_else(|| {
                            format!("{}: {e}", resolver.display(&path_of(mtl)))
                        }));
                }
                r
            })
        }))
        .map_err(|_| {
            let at = lint::locate_problem(&text).map_or(String::new(), |w| format!(", {w}"));
            err(
                &shown,
                format!("the OBJ/MTL reader failed on this file (malformed input){at}"),
            )
        })?;
    let (models, mats) = loaded.map_err(|e| {
        let at = lint::locate_problem(&text).map_or(String::new(), |w| format!(", {w}"));
        err(&shown, format!("malformed OBJ: {e}{at}"))
    })?;
    let loaded_mtl = mats.is_ok();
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
    let libraries = mtl_read.borrow().join(", ");
    let mtl_shown = if libraries.is_empty() {
        shown.clone()
    } else {
        libraries
    };
    warnings.extend(mtl_said.into_inner());
    let names: Vec<&str> = mats.iter().map(|m| m.name.as_str()).collect();
    // (where a library failed to load, that warning says why its materials are missing)
    if loaded_mtl {
        warnings.extend(
            lint::unknown_materials(&text, &names)
                .into_iter()
                .map(|w| format!("{shown} {w}")),
        );
    }
    let parsed: Vec<(Material, Vec3)> = mats
        .iter()
        .map(|m| parse_material(m, &mtl_shown, &mut warnings))
        .collect();
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    if let Some((m, (_, e))) = mats
        .iter()
        .zip(&parsed)
        .find(|(_, (_, e))| e.is_nan() || e.max_element() > super::MAX_EMISSION)
    {
        return Err(err(
            &mtl_shown,
            if e.is_nan() {
                format!(
                    "material \"{}\": emission Ke {e} is not a number (give three numbers from 0 to {:e})",
                    m.name,
                    super::MAX_EMISSION
                )
            } else {
                format!(
                    "material \"{}\": emission Ke {e} is too large (at most {:e}: the EXR stores the moments, squares of the radiance, as 32-bit floats)",
                    m.name,
                    super::MAX_EMISSION
                )
            },
        ));
    }
    let mut out = MeshData {
        tris: Vec::new(),
        normals: Vec::new(),
        material: Vec::new(),
        emission: Vec::new(),
    };
    let mut zero_normals = 0usize;
    for model in &models {
        let mesh = &model.mesh;
        // tobj's positions name no line: the first vertex line to blame is found then.
        if let Some(x) = mesh
            .positions
            .iter()
            .find(|x| !x.is_finite() || x.abs() > MAX_COORDINATE)
        {
            return Err(err(
                &shown,
                lint::locate_value(&text, "v").unwrap_or_else(|| {
                    format!(
                        "a vertex coordinate {x:e} is not finite or beyond the {MAX_COORDINATE:e} bdpm accepts"
                    )
                }),
            ));
        }
        let has_normals =
            !mesh.normal_indices.is_empty() && mesh.normal_indices.len() == mesh.indices.len();
        if has_normals && mesh.normals.iter().any(|x| !x.is_finite()) {
            return Err(err(
                &shown,
                lint::locate_value(&text, "vn")
                    .unwrap_or_else(|| "a normal is not a finite vector".into()),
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
                let n = corners([ni[0], ni[1], ni[2]], &mesh.normals, "normal")?
                    .map(Vec3::normalize_or_zero);
                // A corner's normal of no direction (`vn 0 0 0`): the face is shaded flat.
                if n.contains(&Vec3::ZERO) {
                    zero_normals += 1;
                    None
                } else {
                    Some(n)
                }
            } else {
                None
            };
            out.tris.push(v);
            out.normals.push(normals);
            out.material.push(mat);
            out.emission.push(emit);
        }
    }
    if zero_normals > 0 {
        eprintln!(
            "warning: {shown}: {zero_normals} triangle(s) use a normal of no direction (`vn 0 0 0`): they are shaded by their geometric normal"
        );
    }
    if out.tris.is_empty() {
        return Err(err(
            &shown,
            match lint::statements(&text) {
                (n, 0) if n > 0 => format!(
                    "the OBJ has no faces: none of its {n} lines is an OBJ statement (v, f, ...): is it an OBJ file?"
                ),
                _ => "the OBJ has no faces".to_string(),
            },
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {

    /// The lines `normalise_mtl_obj` copies as they are are those it would rewrite into
    /// themselves.
    #[test]
    fn plain_lines_are_their_own_rewriting() {
        let mut lines: Vec<String> = [
            "v 0.5 1 -2",
            "f 1/2/3 4/5/6 7/8/9",
            "f 1 2 3 4",
            "vn 0 0 1",
            "o box",
            "usemtl white",
            "Kd 0.5",
            "Kd 1 2 3",
            "newmtl",
            "v  1 2 3",
            " v 1 2 3",
            "v 1 2 3 ",
            "v\t1 2 3",
            "# comment é",
            "",
            "f 1 2 3\r",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        // Random lines: words joined mostly by one space, at times by two, a tab or with a
        // space before or after.
        let words = [
            "v", "f", "1", "2/3/4", "-0.5", "1e-3", "Kd", "usemtl", "o", "#", "é",
        ];
        let seps = [" ", " ", " ", " ", " ", " ", "  ", "\t"];
        let mut x: u64 = 7;
        let mut next = |n: usize| {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (x >> 33) as usize % n
        };
        for _ in 0..5000 {
            let mut l = String::new();
            if next(20) == 0 {
                l.push(' ');
            }
            for k in 0..1 + next(6) {
                if k > 0 {
                    l.push_str(seps[next(seps.len())]);
                }
                l.push_str(words[next(words.len())]);
            }
            if next(20) == 0 {
                l.push(' ');
            }
            lines.push(l);
        }
        let mut plain = 0;
        for l in &lines {
            if super::is_plain(l) {
                let mut out = String::new();
                super::rewrite_line(l, &mut out);
                assert_eq!(out, format!("{l}\n"), "{l:?}");
                plain += 1;
            }
            // The whole text's normalisation is the lines' rewritings, whichever path.
            let mut want = String::new();
            super::rewrite_line(l, &mut want);
            if !l.is_empty() && !l.contains('\r') {
                assert_eq!(super::normalise_mtl_obj(l), want, "{l:?}");
            }
        }
        assert!(plain > 500, "{plain} plain lines");
    }
}
