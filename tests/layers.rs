//! The source tree's layering: every file's `crate::` and `super::` paths, resolved to the
//! files they name, must form no circle between files, and no file may import from a later
//! stage of the pipeline (src/lib.rs lists the stages).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The stages, lowest first: a file may use its own stage and those before it.
const STAGES: [&[&str]; 9] = [
    &["arch.rs", "rng.rs", "signal.rs"],
    &["noise"],
    &["scene"],
    &["trace"],
    &["render"],
    &["output"],
    &["analysis"],
    &["viewer"],
    &["cli"],
];

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

fn files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The module path of a file: src/a/b.rs and src/a/b/mod.rs are [a, b].
fn module_of(rel: &Path) -> Vec<String> {
    let mut v: Vec<String> = rel
        .iter()
        .map(|c| c.to_string_lossy().trim_end_matches(".rs").to_string())
        .collect();
    if v.last()
        .is_some_and(|l| l == "mod" || l == "lib" || l == "main")
    {
        v.pop();
    }
    v
}

/// The file that holds module path `m` or the longest prefix of it that is a file.
fn resolve(m: &[String]) -> Option<PathBuf> {
    for n in (1..=m.len()).rev() {
        let base = m[..n].iter().fold(PathBuf::new(), |p, c| p.join(c));
        for cand in [base.with_extension("rs"), base.join("mod.rs")] {
            if src().join(&cand).is_file() {
                return Some(cand);
            }
        }
    }
    None
}

/// The paths a line names after `crate::` or `super::`, braces expanded one level.
fn paths_in(line: &str, module: &[String]) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    for (key, up) in [("crate::", None), ("super::", Some(1))] {
        let mut rest = line;
        while let Some(i) = rest.find(key) {
            let before = &rest[..i];
            rest = &rest[i + key.len()..];
            if key == "super::" && before.ends_with("crate::") {
                continue;
            }
            let mut base: Vec<String> = match up {
                None => Vec::new(),
                Some(_) if module.is_empty() => continue,
                Some(_) => module[..module.len() - 1].to_vec(),
            };
            let end = rest
                .find(|c: char| !(c.is_alphanumeric() || c == '_' || c == ':' || c == '{'))
                .unwrap_or(rest.len());
            let path = &rest[..end];
            let (head, brace) = match path.find('{') {
                Some(b) => (&path[..b], Some(b)),
                None => (path, None),
            };
            base.extend(
                head.split("::")
                    .filter(|s| !s.is_empty() && *s != "*")
                    .map(String::from),
            );
            if let Some(b) = brace {
                let inner = &rest[b + 1..];
                let inner = &inner[..inner.find('}').unwrap_or(inner.len())];
                for item in inner.split(',') {
                    let item = item.trim().split("::").next().unwrap_or("").trim();
                    if !item.is_empty() && item != "self" && item != "*" {
                        let mut p = base.clone();
                        p.push(item.split_whitespace().next().unwrap().to_string());
                        out.push(p);
                    }
                }
            }
            out.push(base);
        }
    }
    out
}

fn stage(rel: &Path) -> Option<usize> {
    let first = rel.iter().next()?.to_string_lossy().to_string();
    STAGES.iter().position(|s| s.contains(&first.as_str()))
}

/// Each file and the files it uses (itself excluded).
fn graph() -> BTreeMap<PathBuf, BTreeSet<PathBuf>> {
    let mut all = Vec::new();
    files(&src(), &mut all);
    let mut g = BTreeMap::new();
    for f in all {
        let rel = f.strip_prefix(src()).unwrap().to_path_buf();
        let module = module_of(&rel);
        let text = std::fs::read_to_string(&f).unwrap();
        let mut deps = BTreeSet::new();
        let mut in_tests = false;
        for line in text.lines() {
            let t = line.trim_start();
            if t.starts_with("//") {
                continue;
            }
            // Inside a file's `mod tests { .. }` (to the end of the file), `super` is the
            // file itself.
            if t.starts_with("mod tests {") {
                in_tests = true;
            }
            for p in paths_in(line, &module) {
                if in_tests && line.contains("super::") && !line.contains("crate::") {
                    continue;
                }
                if let Some(d) = resolve(&p) {
                    if d != rel {
                        deps.insert(d);
                    }
                }
            }
        }
        g.insert(rel, deps);
    }
    g
}

#[test]
fn no_file_imports_from_a_later_stage() {
    let g = graph();
    let mut bad = Vec::new();
    for (f, deps) in &g {
        let Some(s) = stage(f) else { continue };
        for d in deps {
            if let Some(t) = stage(d) {
                if t > s {
                    bad.push(format!("{} -> {}", f.display(), d.display()));
                }
            }
        }
    }
    assert!(
        bad.is_empty(),
        "imports from a later stage:\n{}",
        bad.join("\n")
    );
}

#[test]
fn no_circle_between_files() {
    let g = graph();
    // Depth-first search with colours; a grey node met again closes a circle.
    fn visit(
        f: &PathBuf,
        g: &BTreeMap<PathBuf, BTreeSet<PathBuf>>,
        colour: &mut BTreeMap<PathBuf, u8>,
        stack: &mut Vec<PathBuf>,
        found: &mut Vec<String>,
    ) {
        colour.insert(f.clone(), 1);
        stack.push(f.clone());
        for d in g.get(f).into_iter().flatten() {
            match colour.get(d).copied().unwrap_or(0) {
                0 => visit(d, g, colour, stack, found),
                1 => {
                    let i = stack.iter().position(|x| x == d).unwrap();
                    let c: Vec<String> =
                        stack[i..].iter().map(|p| p.display().to_string()).collect();
                    found.push(format!("{} -> {}", c.join(" -> "), d.display()));
                }
                _ => {}
            }
        }
        stack.pop();
        colour.insert(f.clone(), 2);
    }
    let mut colour = BTreeMap::new();
    let mut found = Vec::new();
    for f in g.keys() {
        if colour.get(f).copied().unwrap_or(0) == 0 {
            visit(f, &g, &mut colour, &mut Vec::new(), &mut found);
        }
    }
    assert!(
        found.is_empty(),
        "circles between files:\n{}",
        found.join("\n")
    );
}

#[test]
fn the_graph_reads_imports() {
    // The reader itself: the render uses the trace's camera pass and the scene, and the
    // viewer's worker uses the analysis (a reader that found nothing would pass the tests
    // above vacuously).
    let g = graph();
    let render = &g[Path::new("render/mod.rs")];
    assert!(
        render.contains(Path::new("trace/camera_pass.rs")),
        "{render:?}"
    );
    assert!(render.contains(Path::new("scene/mod.rs")), "{render:?}");
    let worker = &g[Path::new("viewer/worker.rs")];
    assert!(worker.contains(Path::new("analysis/plan.rs")), "{worker:?}");
    assert!(g.values().map(|d| d.len()).sum::<usize>() > 60);
}
