//! The checks of a command's arguments before anything is read or written: meaningless
//! values, outputs that are not what their names say, two outputs naming one file, an
//! output that is one of the run's inputs.

use super::*;

/// Upper bounds of the counts that size buffers or threads (documented in README).
pub const MAX_THREADS: usize = 1024;
use crate::render::MAX_LENGTH;

/// The checks of the arguments that need no scene: meaningless values, outputs that are not
/// what their name says, two outputs naming one file.
pub fn check_args(a: &RenderArgs, outputs: &[(&str, &Path)]) -> Result<()> {
    if let Some(s) = a.seconds {
        if !(s.is_finite() && s > 0.0) {
            bail!("--seconds must be a positive number of seconds (got {s})");
        }
    }
    check_threads(a.threads)?;
    if a.no_stats && !a.quiet {
        for (flag, given) in [
            ("--components", a.components.is_some()),
            ("--estimator", a.estimator != crate::noise::Estimator::U),
        ] {
            if given {
                eprintln!("note: {flag} is not used: --no-stats switches the noise components off");
            }
        }
    }
    if a.out.is_none() && a.compression != crate::output::exr::ExrCompression::None && !a.quiet {
        eprintln!("note: --compression is not used without --out (it compresses the EXR)");
    }
    if a.no_stats && a.figures.is_some() {
        bail!(
            "--figures draws the noise components, which --no-stats switches off: drop one of them"
        );
    }
    if let Some(m) = a.max_length {
        if m < 2 {
            bail!(
                "--max-length {m}: a path needs at least 2 segments (camera to surface to light)"
            );
        }
        if m > MAX_LENGTH {
            bail!("--max-length must be at most {MAX_LENGTH} segments (got {m})");
        }
    }
    if let Some(d) = a.diffuse_depth {
        if d > MAX_LENGTH {
            bail!("--diffuse-depth must be at most {MAX_LENGTH} (got {d})");
        }
    }
    if let Some(p) = a.summary.as_deref().filter(|_| !a.quiet) {
        note_text_output("--summary", p, "JSON");
    }
    check_outputs(outputs)
}

/// A text output (`--summary`, `--csv`) named as an image: said, not refused (the output
/// checks that follow, one being an input of the run above all, still apply to it).
pub fn note_text_output(flag: &str, p: &Path, kind: &str) {
    if p.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("exr") || e.eq_ignore_ascii_case("png"))
    {
        eprintln!(
            "note: {flag} {}: the file is {kind}, whatever its name says",
            p.display()
        );
    }
}

/// `--threads`, where given, between 1 and MAX_THREADS.
pub fn check_threads(threads: Option<usize>) -> Result<()> {
    match threads {
        Some(t) if t == 0 || t > MAX_THREADS => {
            bail!("--threads must be between 1 and {MAX_THREADS} (got {t})")
        }
        _ => Ok(()),
    }
}

/// Outputs that are what their names say (`--out` and `--nb-map-out` end in .exr) and
/// name files of their own.
pub fn check_outputs(outputs: &[(&str, &Path)]) -> Result<()> {
    let stdout: Vec<&str> = outputs
        .iter()
        .filter(|(_, p)| p.as_os_str() == "-")
        .map(|(f, _)| *f)
        .collect();
    if stdout.len() > 1 {
        bail!(
            "{} all name standard output (-): one output at most can be written there",
            stdout.join(" and ")
        );
    }
    let mut seen: Vec<(PathBuf, &str)> = Vec::new();
    for &(flag, p) in outputs {
        if matches!(
            crate::output::atomic::target(p)?,
            crate::output::atomic::Target::Stream(_)
        ) {
            continue;
        }
        let ext = p.extension().map(|e| e.to_ascii_lowercase());
        if (flag == "--out" || flag == "--nb-map-out")
            && ext.as_deref() != Some(std::ffi::OsStr::new("exr"))
        {
            bail!("{flag} {}: an EXR is written; name it .exr", p.display());
        }
        let key = canonical_output(p);
        if let Some((_, other)) = seen.iter().find(|(k, _)| *k == key) {
            bail!(
                "{flag} and {other} name the same file ({}): each output needs its own",
                p.display()
            );
        }
        seen.push((key, flag));
    }
    Ok(())
}

/// The files a run reads: the scene's own files (the scene, its meshes and MTLs), the
/// reference and the NB map.
pub fn inputs_of(scene: &crate::scene::Scene, a: &RenderArgs) -> Vec<(&'static str, PathBuf)> {
    let mut v: Vec<(&'static str, PathBuf)> = scene
        .sources
        .iter()
        .enumerate()
        .map(|(k, p)| {
            (
                if k == 0 {
                    "the scene"
                } else {
                    "a file of the scene"
                },
                p.clone(),
            )
        })
        .collect();
    if let Some(p) = &a.reference {
        v.push(("the --reference", p.clone()));
    }
    if let Some(p) = &a.nb_map {
        v.push(("the --nb-map", p.clone()));
    }
    v
}

/// Outputs that are none of the files the run reads. Compared by file identity (device and
/// inode), so another name, a symbolic link or a hard link to an input is caught too: the
/// output would replace the input it was made from.
pub fn check_not_inputs(outputs: &[(&str, &Path)], inputs: &[(&str, PathBuf)]) -> Result<()> {
    for &(flag, out) in outputs {
        if matches!(
            crate::output::atomic::target(out)?,
            crate::output::atomic::Target::Stream(_)
        ) {
            continue;
        }
        let Some(o) = file_identity(out) else {
            continue;
        };
        for (what, inp) in inputs {
            if file_identity(inp) == Some(o) {
                bail!(
                    "{flag} {} is {what} {} (the same file): writing it would destroy an input; name another output",
                    out.display(),
                    inp.display()
                );
            }
        }
    }
    Ok(())
}

/// A file's identity, following links (None: it does not exist).
#[cfg(unix)]
pub fn file_identity(p: &Path) -> Option<(u64, u64)> {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata(p).ok().map(|m| (m.dev(), m.ino()))
}

/// A file's identity where the platform has no inodes: its canonical path.
#[cfg(not(unix))]
pub fn file_identity(p: &Path) -> Option<PathBuf> {
    std::fs::canonicalize(p).ok()
}

/// An output's path with its folder resolved (the file itself may not exist yet).
pub(crate) fn canonical_output(p: &Path) -> PathBuf {
    if let Ok(c) = std::fs::canonicalize(p) {
        return c;
    }
    let dir = p
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let dir = std::fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf());
    dir.join(p.file_name().unwrap_or_default())
}
