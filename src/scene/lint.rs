//! Checks of OBJ and MTL text that name the line: what tobj refuses without saying where,
//! and what it takes without a word (a face of one or two corners dropped, a polyline read as
//! a polygon, an unknown material, a number that is not one). The pass over every line
//! (`face_shapes`) only counts words; the lines' numbers are parsed only on the way to an
//! error (`locate_problem`, `locate_value`), so a large mesh loads at the speed it did.

/// Largest vertex coordinate accepted: far beyond any scene, small enough that extents,
/// areas and the BVH's bounds stay finite in f32 (obvhs indexes out of bounds on an extent
/// that overflows).
pub const MAX_COORDINATE: f32 = 1e15;

/// The most corners one face may have. tobj triangulates a polygon in time that grows with
/// the square of its corners, and recursion as deep: 16384 corners take 0.6 s, 200000 took
/// 91 s and then overflowed the loader's stack.
pub const MAX_FACE_CORNERS: usize = 16384;

/// A line of the file as a message quotes it: trimmed, and cut at 60 characters (a line of
/// a crafted file may be megabytes long).
pub fn quoted(line: &str) -> String {
    let t = line.trim();
    match t.char_indices().nth(60) {
        Some((i, _)) => format!("{} ...", &t[..i]),
        None => t.to_string(),
    }
}

fn at(k: usize, line: &str, why: impl std::fmt::Display) -> String {
    format!("at line {} (`{}`): {why}", k + 1, quoted(line))
}

/// The statements an OBJ may hold (those bdpm reads, and those it ignores by design).
const OBJ_KEYS: [&str; 16] = [
    "v", "vt", "vn", "vp", "f", "l", "p", "o", "g", "s", "mtllib", "usemtl", "#", "cstype", "deg",
    "curv",
];

/// The lines of a text and those of them that are OBJ statements (`v`, `f`, ...): an OBJ
/// without faces told from a file that is not an OBJ.
pub fn statements(text: &str) -> (usize, usize) {
    text.lines().fold((0, 0), |(n, s), line| {
        let key = line.split_whitespace().next().unwrap_or("");
        let is = OBJ_KEYS.contains(&key) || key.starts_with('#');
        (n + 1, s + is as usize)
    })
}

/// One pass over the lines of a normalised text (`normalise_mtl_obj`: words apart by one
/// space), counting spaces only: the first face of fewer than 3 or of more than
/// MAX_FACE_CORNERS corners is an error (tobj drops the first in silence and takes minutes
/// over the second). Returns the polyline and point elements (`l`, `p`), which are not
/// surfaces, and where the file has texture indices but no texture coordinate at all, the
/// first such face (tobj leaves them out; bdpm does not use them: said, not refused).
pub fn face_shapes(text: &str) -> Result<(usize, Option<String>), String> {
    let mut lines_and_points = 0;
    let mut seen_vt = false;
    let mut texture_without_vt = None;
    for (k, line) in text.lines().enumerate() {
        let b = line.as_bytes();
        seen_vt |= b.starts_with(b"vt ");
        // Corners with texture or normal indices (most large meshes have none: one search
        // for a slash a face).
        let slashed = b.first() == Some(&b'f') && line.contains('/');
        // A texture index with no texture coordinate before it (tobj takes it in silence).
        // (a byte scan: a texture index is a slash after the vertex's digits and before more)
        if slashed && !seen_vt && texture_without_vt.is_none() {
            let vt = b.windows(3).any(|w| {
                w[1] == b'/' && w[0].is_ascii_digit() && (w[2].is_ascii_digit() || w[2] == b'-')
            });
            if vt {
                texture_without_vt = Some(at(
                    k,
                    line,
                    "texture indices, and the file has no texture coordinate (`vt`): they are left out",
                ));
            }
        }
        // A texture or normal index 0 (tobj refuses it without a line, or worse).
        if slashed && line.contains("/0") {
            let zero = line
                .split(' ')
                .skip(1)
                .any(|c| c.split('/').skip(1).any(|i| i == "0"));
            if zero {
                return Err(at(
                    k,
                    line,
                    "a texture or normal index of 0: indices count from 1 (or back from -1)",
                ));
            }
        }
        if b.len() < 2 || b[1] != b' ' {
            // ("f" alone: a face of no corners)
            if b == b"f" {
                return Err(at(k, line, "a face needs 3 corners, 0 given"));
            }
            continue;
        }
        match b[0] {
            b'f' => {
                let n = b.iter().filter(|&&c| c == b' ').count();
                if n < 3 {
                    return Err(at(k, line, format!("a face needs 3 corners, {n} given")));
                }
                if n > MAX_FACE_CORNERS {
                    return Err(at(
                        k,
                        line,
                        format!(
                            "a face of {n} corners; at most {MAX_FACE_CORNERS} are taken \
                             (a polygon is triangulated in time that grows with the square of \
                             its corners: split it)"
                        ),
                    ));
                }
            }
            b'l' | b'p' => lines_and_points += 1,
            _ => {}
        }
    }
    Ok((lines_and_points, texture_without_vt.filter(|_| !seen_vt)))
}

/// The text without its polyline and point elements (tobj reads `l 1 2 3` as a triangle).
pub fn without_lines_and_points(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for line in text.lines() {
        if !matches!(line.split_whitespace().next(), Some("l" | "p")) {
            out.push_str(line);
        }
        out.push('\n');
    }
    out
}

/// Where an OBJ the reader refused goes wrong, for its message (tobj's errors name no line):
/// the first vertex, normal or texture line whose numbers do not parse or are too few or too
/// many, vertex colours on some vertices only, or a face whose index does not parse or points
/// past what was defined before it ("at line 12 (`f 1 2 9`): vertex 9 of 4 defined before
/// it"). None where no line is to blame.
pub fn locate_problem(text: &str) -> Option<String> {
    // Long: one pass over the lines with the three counts a face's indices are checked
    // against, and the first vertex's colour for the others to match.
    let mut counts = [0i64; 3]; // v, vt, vn
    let mut coloured: Option<(bool, usize)> = None;
    for (k, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        let Some(key) = words.next() else { continue };
        let kinds = ["vertex", "texture coordinate", "normal"];
        match key {
            "v" | "vt" | "vn" => {
                // (tobj reads a texture coordinate of one number as malformed)
                let need = if key == "vt" { 2 } else { 3 };
                let nums: Vec<&str> = words.collect();
                if let Some(bad) = nums.iter().find(|w| w.parse::<f32>().is_err()) {
                    return Some(at(k, line, format!("`{}` is not a number", quoted(bad))));
                }
                if nums.len() < need {
                    return Some(at(
                        k,
                        line,
                        format!("{need} numbers needed, {} given", nums.len()),
                    ));
                }
                if key == "v" {
                    if !matches!(nums.len(), 3 | 4 | 6) {
                        return Some(at(
                            k,
                            line,
                            format!(
                                "a vertex is x y z, x y z w or x y z r g b: {} numbers given",
                                nums.len()
                            ),
                        ));
                    }
                    let c = nums.len() == 6;
                    match coloured {
                        None => coloured = Some((c, k)),
                        Some((first, at_line)) if first != c => {
                            return Some(at(
                                k,
                                line,
                                format!(
                                    "a vertex {} a colour where the first vertex (line {}) {}: \
                                     give every vertex a colour or none (bdpm does not use them)",
                                    if c { "with" } else { "without" },
                                    at_line + 1,
                                    if first { "has one" } else { "has none" }
                                ),
                            ))
                        }
                        _ => {}
                    }
                }
                counts[match key {
                    "v" => 0,
                    "vt" => 1,
                    _ => 2,
                }] += 1;
            }
            "f" => {
                let corners: Vec<&str> = words.collect();
                if corners.len() < 3 {
                    return Some(at(
                        k,
                        line,
                        format!("a face needs 3 corners, {} given", corners.len()),
                    ));
                }
                for c in corners {
                    if c.split('/').count() > 3 {
                        return Some(at(
                            k,
                            line,
                            format!(
                                "`{}` is not a corner (v, v/vt, v//vn or v/vt/vn)",
                                quoted(c)
                            ),
                        ));
                    }
                    for (j, part) in c.split('/').take(3).enumerate() {
                        if part.is_empty() && j > 0 {
                            continue;
                        }
                        let Ok(i) = part.parse::<i64>() else {
                            return Some(at(
                                k,
                                line,
                                format!("`{}` is not an index", quoted(part)),
                            ));
                        };
                        let n = counts[j];
                        if i == 0 {
                            return Some(at(
                                k,
                                line,
                                format!(
                                    "{} index 0: indices count from 1 (or back from -1)",
                                    kinds[j]
                                ),
                            ));
                        }
                        // 1-based, or negative: counted back from the last defined.
                        let ok = (i > 0 && i <= n) || (i < 0 && -i <= n);
                        if !ok {
                            return Some(at(
                                k,
                                line,
                                format!("{} {i} of {n} defined before it", kinds[j]),
                            ));
                        }
                    }
                }
            }
            _ => {}
        }
    }
    None
}

/// The first `key` line (`v`, `vn`) with a number that is not finite, or a coordinate beyond
/// MAX_COORDINATE, as a message naming its line and the value.
pub fn locate_value(text: &str, key: &str) -> Option<String> {
    text.lines().enumerate().find_map(|(k, line)| {
        let mut w = line.split_whitespace();
        if w.next() != Some(key) {
            return None;
        }
        let nums: Vec<&str> = w.collect();
        // x y z, and w where there are four (x y z r g b: colours bdpm does not read)
        let used = if nums.len() == 4 { 4 } else { 3 };
        let names = ["x", "y", "z", "w"];
        nums.iter().take(used).enumerate().find_map(|(j, x)| {
            let v = x.parse::<f32>().ok()?;
            let what = format!("its {}", names[j]);
            if !v.is_finite() {
                Some(at(k, line, format!("{what}, {x}, is not a finite number")))
            } else if j == 3 && v == 0.0 {
                Some(at(k, line, "its w, 0, divides the position"))
            } else if j >= 3 {
                None
            } else if v.abs() > MAX_COORDINATE {
                Some(at(
                    k,
                    line,
                    format!("{x} is beyond the {MAX_COORDINATE:e} bdpm accepts"),
                ))
            } else {
                None
            }
        })
    })
}

/// The `usemtl` lines that name no material of the libraries read (`known`): their faces are
/// gray Lambert 0.5. One message per name, at its first use.
pub fn unknown_materials(text: &str, known: &[&str]) -> Vec<String> {
    let known_set: std::collections::HashSet<&str> = known.iter().copied().collect();
    let mut said = std::collections::HashSet::new();
    let mut out = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let Some(name) = line.strip_prefix("usemtl ").map(str::trim) else {
            continue;
        };
        if !known_set.contains(name) && said.insert(name) {
            out.push(at(
                k,
                line,
                format!(
                    "no material \"{name}\" {}: its faces are gray Lambert 0.5",
                    if known.is_empty() {
                        "(no material library was read: the OBJ needs an `mtllib` line)".to_string()
                    } else {
                        format!(
                            "in the material libraries read (they hold: {})",
                            known.join(", ")
                        )
                    }
                ),
            ));
        }
    }
    out
}

/// MTL statements and how bdpm takes them: numbers it reads or that exporters write as a
/// matter of course (not said), and the physically based extension's keys (Blender, 3ds Max:
/// not used, not said either).
const MTL_NUMERIC: [&str; 9] = ["Ka", "Kd", "Ks", "Ke", "Tf", "Ns", "Ni", "d", "Tr"];
const MTL_PBR: [&str; 9] = [
    "Pr",
    "Pm",
    "Ps",
    "Pc",
    "Pcr",
    "aniso",
    "anisor",
    "norm",
    "sharpness",
];

/// What an MTL text says that bdpm cannot take as it stands: the first line whose numbers do
/// not parse (tobj refuses the whole library for it, naming no line), and what bdpm leaves
/// out: colours of more or fewer than three numbers, materials defined twice, statements
/// before any material, unknown illumination models, texture maps, lines it does not know.
pub fn mtl_notes(text: &str) -> (Option<String>, Vec<String>) {
    // Long: one pass over the lines, each kind of statement checked where it is met.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut problem = None;
    let (mut textures, mut unknown): (Vec<&str>, Vec<usize>) = (Vec::new(), Vec::new());
    let (mut names, mut odd) = (std::collections::HashSet::new(), Vec::<String>::new());
    for (k, line) in text.lines().enumerate() {
        let mut w = line.split_whitespace();
        let Some(key) = w.next() else { continue };
        if key.starts_with('#') {
            continue;
        }
        if key == "newmtl" {
            let name = line.trim_start()["newmtl".len()..].trim();
            if !names.insert(name) {
                odd.push(at(
                    k,
                    line,
                    format!("a second material \"{name}\": the last one is used"),
                ));
            }
            continue;
        }
        if names.is_empty() && odd.is_empty() {
            odd.push(at(
                k,
                line,
                "a statement before any newmtl belongs to no material: ignored",
            ));
        }
        let args: Vec<&str> = w.collect();
        if key == "illum" {
            match args.first().map(|x| x.parse::<u32>()) {
                Some(Ok(m)) if m > 10 => odd.push(at(
                    k,
                    line,
                    format!("illum {m} is no MTL illumination model (0 to 10): taken as Lambert"),
                )),
                Some(Ok(_)) => {}
                _ if problem.is_none() => {
                    problem = Some(at(
                        k,
                        line,
                        "an illumination model is a whole number 0 to 10",
                    ))
                }
                _ => {}
            }
        } else if MTL_NUMERIC.contains(&key) {
            // (Tf may be written `Tf xyz r g b` or `Tf spectral FILE`)
            let nums: &[&str] = match args.first() {
                Some(&"xyz") | Some(&"spectral") if key == "Tf" => &[],
                _ => &args,
            };
            if let (None, Some(b)) = (&problem, nums.iter().find(|x| x.parse::<f32>().is_err())) {
                problem = Some(at(k, line, format!("`{}` is not a number", quoted(b))));
            }
            // A colour is r g b (one or two numbers are completed, as the format says).
            let n = nums.len();
            if ["Ka", "Kd", "Ks", "Ke"].contains(&key) && !(1..=3).contains(&n) {
                odd.push(at(
                    k,
                    line,
                    format!(
                        "{key} takes r g b: {n} numbers given; {}",
                        if n == 0 {
                            "ignored"
                        } else {
                            "the first three are used"
                        }
                    ),
                ));
            }
        } else if MTL_PBR.contains(&key) {
            // the physically based extension: not used, and written by every exporter
        } else if key.starts_with("map_") || matches!(key, "bump" | "disp" | "decal" | "refl") {
            if !textures.contains(&key) {
                textures.push(key);
            }
        } else {
            unknown.push(k);
        }
    }
    let mut notes = odd;
    if !textures.is_empty() {
        notes.push(format!(
            "texture maps are not used ({}): the colours are Kd, Ks and Ke",
            textures.join(", ")
        ));
    }
    if let Some(&k) = unknown.first() {
        let line = text.lines().nth(k).unwrap_or("");
        notes.push(format!(
            "{} line(s) not understood as MTL, the first {}",
            unknown.len(),
            at(k, line, "ignored")
        ));
    }
    (problem, notes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_refused_obj_names_its_line() {
        let base = "v 0 0 0\nv 1 0 0\nv 1 1 0\n";
        let say = |tail: &str| locate_problem(&format!("{base}{tail}"));
        for (tail, want) in [
            ("f 1 2 9\n", "at line 4 (`f 1 2 9`): vertex 9 of 3 defined before it"),
            (
                "vn 0 0 1\nf 1//1 2//2 3//1\n",
                "at line 5 (`f 1//1 2//2 3//1`): normal 2 of 1 defined before it",
            ),
            ("v 1 x 0\n", "at line 4 (`v 1 x 0`): `x` is not a number"),
            ("f 1 2\n", "at line 4 (`f 1 2`): a face needs 3 corners, 2 given"),
            ("f 1 a 3\n", "at line 4 (`f 1 a 3`): `a` is not an index"),
            (
                "v 0 0 0 0 0 0 9\n",
                "at line 4 (`v 0 0 0 0 0 0 9`): a vertex is x y z, x y z w or x y z r g b: 7 numbers given",
            ),
        ] {
            assert_eq!(say(tail).as_deref(), Some(want));
        }
        assert!(say("v 1 1 1 0.5 0.5 0.5\n")
            .is_some_and(|m| m.starts_with("at line 4") && m.contains("line 1")));
        // Negative indices count back; a good file has nothing to blame.
        assert_eq!(say("f -1 -2 -3\nf 1 2 3\n"), None);
        assert!(say("f -4 1 2\n").is_some());
    }

    #[test]
    fn faces_are_checked_by_their_corners_and_lines_counted() {
        assert_eq!(
            face_shapes("v 0 0 0\nf 1 2\n"),
            Err("at line 2 (`f 1 2`): a face needs 3 corners, 2 given".into())
        );
        assert_eq!(
            face_shapes("v 0 0 0\nf\n"),
            Err("at line 2 (`f`): a face needs 3 corners, 0 given".into())
        );
        let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nl 1 2 3\np 1\nf 1 2 3\n";
        assert_eq!(face_shapes(text), Ok((2, None)));
        assert_eq!(statements(text), (6, 6));
        assert_eq!(statements("\u{1}\u{2}zz\nqq 1\n"), (2, 0));
        assert_eq!(
            without_lines_and_points("v 0 0 0\nl 1 2 3\nf 1 2 3\n"),
            "v 0 0 0\n\nf 1 2 3\n"
        );
        // A crafted line is quoted short.
        let long = format!("f 1 2 {}", "x".repeat(200_000));
        let e = locate_problem(&format!("v 0 0 0\nv 1 0 0\nv 1 1 0\n{long}\n")).unwrap();
        assert!(e.len() < 200, "{} bytes", e.len());
    }

    #[test]
    fn values_materials_and_mtl_lines_are_named_where_they_are() {
        assert_eq!(
            locate_value("v 0 0 0\nv 1 nan 0\n", "v").as_deref(),
            Some("at line 2 (`v 1 nan 0`): its y, nan, is not a finite number")
        );
        // The fourth number is w: named so.
        assert_eq!(
            locate_value("v 0 0 0 nan\n", "v").as_deref(),
            Some("at line 1 (`v 0 0 0 nan`): its w, nan, is not a finite number")
        );
        assert_eq!(locate_value("v 0 0 0 1e20\n", "v"), None);
        // A colour bdpm does not read is not blamed; a w of 0 is.
        assert_eq!(
            locate_value("v 1 1 1 nan 0 0\nv 0 0 0 0\n", "v").as_deref(),
            Some("at line 2 (`v 0 0 0 0`): its w, 0, divides the position")
        );
        assert_eq!(
            locate_problem("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n").as_deref(),
            Some("at line 4 (`f 0 1 2`): vertex index 0: indices count from 1 (or back from -1)")
        );
        assert_eq!(
            face_shapes("v 0 0 0\nf 1//0 1//1 1//1\n").unwrap_err(),
            "at line 2 (`f 1//0 1//1 1//1`): a texture or normal index of 0: indices count from 1 (or back from -1)"
        );
        assert_eq!(
            face_shapes("v 0 0 0\nvt 0 0\nf 1/10 2/20 3/30\n"),
            Ok((0, None))
        );
        // Texture indices without any texture coordinate: said, wherever the vt lines are.
        assert_eq!(
            face_shapes("v 0 0 0\nf 1/1 2/1 3/1\n"),
            Ok((
                0,
                Some("at line 2 (`f 1/1 2/1 3/1`): texture indices, and the file has no texture coordinate (`vt`): they are left out".into())
            ))
        );
        assert_eq!(
            face_shapes("v 0 0 0\nf 1/1 2/1 3/1\nvt 0 0\n"),
            Ok((0, None))
        );
        assert_eq!(face_shapes("v 0 0 0\nf 1//1 2//1 3//1\n"), Ok((0, None)));
        assert!(locate_problem("v 0 0 0\nf 1/1/1/1 1 1\n")
            .is_some_and(|m| m.contains("is not a corner")));
        let (_, n) = mtl_notes("newmtl a\nKe\nKd 1 1 1 1\nNs -5\n");
        assert!(
            n[0].starts_with("at line 2") && n[0].contains("0 numbers given; ignored"),
            "{n:?}"
        );
        assert!(
            n[1].starts_with("at line 3") && n[1].contains("the first three are used"),
            "{n:?}"
        );
        assert_eq!(n.len(), 2, "{n:?}");
        let u = unknown_materials("usemtl a\nusemtl purple\nusemtl purple\n", &["a"]);
        assert_eq!(u.len(), 1);
        assert!(
            u[0].starts_with("at line 2") && u[0].contains("(they hold: a)"),
            "{u:?}"
        );
        let (p, notes) =
            mtl_notes("\u{feff}newmtl w\nKd abc 0.5 0.5\nmap_Kd wood.png\nd 0.2\nPr 0.5\nzzz 1\n");
        assert_eq!(
            p.as_deref(),
            Some("at line 2 (`Kd abc 0.5 0.5`): `abc` is not a number")
        );
        // d and Pr (standard, and the PBR extension's) are not said.
        assert_eq!(notes.len(), 2, "{notes:?}");
        assert!(notes[0].starts_with("texture maps are not used (map_Kd)"));
        assert!(notes[1].starts_with("1 line(s) not understood") && notes[1].contains("line 6"));
        let (p, notes) = mtl_notes("newmtl w\nTf xyz 1 1 1\nillum 2\nNs 96\nNi 1.45\nd 1\n");
        assert_eq!((p, notes.len()), (None, 0), "a Blender MTL says nothing");
        assert!(mtl_notes("newmtl w\nillum 2.5\n")
            .0
            .is_some_and(|m| m.contains("a whole number 0 to 10")));
        let (_, notes) = mtl_notes("Kd 1 1 1\nnewmtl a\nillum 42\nnewmtl a\n");
        assert_eq!(notes.len(), 3, "{notes:?}");
        assert!(notes[0].starts_with("at line 1") && notes[0].contains("before any newmtl"));
        assert!(notes[1].starts_with("at line 3") && notes[1].contains("illum 42 is no MTL"));
        assert!(notes[2].starts_with("at line 4") && notes[2].contains("a second material \"a\""));
    }
}
