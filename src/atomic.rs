//! Atomic output: write to a temporary file beside the target, then rename, so a failed
//! write never leaves a half-written file behind.

use anyhow::{Context, Result};
use std::path::{Path, PathBuf};

/// Write `path` through `write(tmp)`; `what` names the kind of file in error messages.
pub fn write_atomic(
    path: &Path,
    what: &str,
    write: impl FnOnce(&Path) -> Result<()>,
) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .with_context(|| format!("{}: not a file path", path.display()))?;
    let tmp: PathBuf = dir.join(format!(
        ".{}.tmp{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let res = write(&tmp).and_then(|()| std::fs::rename(&tmp, path).map_err(anyhow::Error::from));
    if let Err(e) = res {
        let _ = std::fs::remove_file(&tmp);
        return Err(e).with_context(|| format!("{}: cannot write the {what}", path.display()));
    }
    Ok(())
}
