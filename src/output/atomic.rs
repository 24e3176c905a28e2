//! Output files: a regular file is written to a temporary file beside it, then renamed, so a
//! failed write never leaves a half-written file behind; `-` (standard output), a character
//! device or a FIFO is written through; anything else that is not a regular file (a folder,
//! a socket, a block device) is refused and never replaced. A symbolic link is followed: the
//! file it points to is replaced, the link stays.

use anyhow::{bail, Context, Result};
use std::io::Write;
use std::os::unix::fs::FileTypeExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Where an output goes.
#[derive(Debug, PartialEq, Eq)]
pub enum Target {
    /// A regular file (existing or not), written atomically: the path the link resolves to.
    File(PathBuf),
    /// Written through: standard output, a character device or a FIFO.
    Stream(Option<PathBuf>),
}

/// Classify `path` as an output, or refuse it.
pub fn target(path: &Path) -> Result<Target> {
    if path.as_os_str() == "-" {
        return Ok(Target::Stream(None));
    }
    let resolved = match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => std::fs::canonicalize(path).with_context(|| {
            format!("{}: a symbolic link to nothing that exists", path.display())
        })?,
        _ => path.to_path_buf(),
    };
    match std::fs::metadata(&resolved) {
        Err(_) => Ok(Target::File(resolved)),
        Ok(m) if m.is_file() => Ok(Target::File(resolved)),
        Ok(m) if m.file_type().is_char_device() || m.file_type().is_fifo() => {
            Ok(Target::Stream(Some(resolved)))
        }
        Ok(m) if m.is_dir() => bail!("{}: is a folder, not a file", path.display()),
        Ok(_) => bail!(
            "{}: is not a regular file (a socket or block device); refusing to replace it",
            path.display()
        ),
    }
}

/// Longest file name (bytes) whose temporary name `.NAME.tmpPID.N` still fits 255 bytes.
const MAX_NAME_FOR_TMP: usize = 255 - 32;

/// The temporary file for `path`: beside it, of our own naming.
fn tmp_for(path: &Path) -> Result<PathBuf> {
    static N: AtomicU64 = AtomicU64::new(0);
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .with_context(|| format!("{}: not a file path", path.display()))?;
    let n = N.fetch_add(1, Ordering::Relaxed);
    let pid = std::process::id();
    let name = name.to_string_lossy();
    Ok(if name.len() <= MAX_NAME_FOR_TMP {
        dir.join(format!(".{name}.tmp{pid}.{n}"))
    } else {
        dir.join(format!(".bdpm-output.tmp{pid}.{n}"))
    })
}

/// How long a temporary file of a process that no longer runs is left alone before it is
/// removed (a writer in another PID namespace, whose process this one cannot see, is done
/// with its temporary file within seconds of creating it).
const STALE_AFTER: std::time::Duration = std::time::Duration::from_secs(60);

/// Remove temporary files of our own naming for `path` (`.NAME.tmpPID.N` beside it) that a
/// killed run left: only where process PID no longer runs (Linux `/proc`; elsewhere none is
/// removed) and the file is older than [`STALE_AFTER`]. A concurrent writer's file stays.
/// Returns how many were removed.
pub fn remove_stale_temporaries(path: &Path) -> usize {
    if !Path::new("/proc/self").exists() {
        return 0;
    }
    let (Some(dir), Some(name)) = (path.parent(), path.file_name()) else {
        return 0;
    };
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    let name = name.to_string_lossy();
    let prefix = if name.len() <= MAX_NAME_FOR_TMP {
        format!(".{name}.tmp")
    } else {
        ".bdpm-output.tmp".to_string()
    };
    let Ok(rd) = std::fs::read_dir(dir) else {
        return 0;
    };
    let own = std::process::id().to_string();
    let mut removed = 0;
    for e in rd.flatten() {
        let file = e.file_name();
        let file = file.to_string_lossy();
        let Some(rest) = file.strip_prefix(&prefix) else {
            continue;
        };
        // PID.N, both decimal, nothing else.
        let Some((pid, n)) = rest.split_once('.') else {
            continue;
        };
        let decimal = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
        if !decimal(pid) || !decimal(n) || pid == own {
            continue;
        }
        if Path::new("/proc").join(pid).exists() {
            continue;
        }
        let old = e
            .metadata()
            .ok()
            .filter(|m| m.is_file())
            .and_then(|m| m.modified().ok())
            .and_then(|t| t.elapsed().ok())
            .is_some_and(|age| age > STALE_AFTER);
        if old && std::fs::remove_file(e.path()).is_ok() {
            removed += 1;
        }
    }
    removed
}

/// Write `path` through `write(file)`; `what` names the kind of file in error messages.
pub fn write_atomic(
    path: &Path,
    what: &str,
    write: impl FnOnce(&Path) -> Result<()>,
) -> Result<()> {
    let pending = prepare(path, what, write)?;
    pending.commit()
}

/// A written temporary file waiting to be renamed over its target (or streamed to it).
/// Dropped without `commit`, it removes the temporary file.
pub struct Pending {
    tmp: PathBuf,
    /// While it exists, a second signal removes the temporary file before ending the run.
    _registered: crate::signal::TempRegistration,
    target: Target,
    shown: PathBuf,
    what: String,
    done: bool,
}

/// Write the output for `path` to its temporary file; `commit` puts it in place. Several
/// outputs are prepared first and committed together, so a failure in any of them leaves
/// none behind.
pub fn prepare(
    path: &Path,
    what: &str,
    write: impl FnOnce(&Path) -> Result<()>,
) -> Result<Pending> {
    let target = target(path)?;
    let tmp = match &target {
        Target::File(f) => {
            remove_stale_temporaries(f);
            tmp_for(f)?
        }
        // A stream's bytes wait in the temporary folder.
        Target::Stream(_) => tmp_for(&std::env::temp_dir().join("bdpm-stream"))?,
    };
    let mut p = Pending {
        _registered: crate::signal::register_temp(&tmp),
        tmp,
        target,
        shown: path.to_path_buf(),
        what: what.to_string(),
        done: false,
    };
    if let Err(e) = write(&p.tmp) {
        p.discard();
        return Err(e).with_context(|| format!("{}: cannot write the {what}", path.display()));
    }
    Ok(p)
}

impl Pending {
    /// The regular file this output will replace (None for a stream).
    pub fn file_target(&self) -> Option<PathBuf> {
        match &self.target {
            Target::File(f) => Some(f.clone()),
            Target::Stream(_) => None,
        }
    }

    fn discard(&mut self) {
        let _ = std::fs::remove_file(&self.tmp);
        self.done = true;
    }

    /// Rename the temporary file over the target, or copy it into the stream.
    pub fn commit(mut self) -> Result<()> {
        let res = match &self.target {
            Target::File(f) => std::fs::rename(&self.tmp, f).map_err(anyhow::Error::from),
            Target::Stream(dest) => (|| -> Result<()> {
                let bytes = std::fs::read(&self.tmp)?;
                match dest {
                    None => {
                        let mut out = std::io::stdout().lock();
                        out.write_all(&bytes)?;
                        out.flush()?;
                    }
                    Some(d) => {
                        let mut f = open_stream(d)?;
                        f.write_all(&bytes)?;
                    }
                }
                Ok(())
            })(),
        };
        let (shown, what) = (self.shown.clone(), self.what.clone());
        if matches!(self.target, Target::Stream(_)) || res.is_err() {
            self.discard();
        }
        self.done = true;
        res.with_context(|| format!("{}: cannot write the {what}", shown.display()))
    }
}

impl Drop for Pending {
    fn drop(&mut self) {
        if !self.done {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Open a character device or FIFO for writing without waiting past a signal: a FIFO nobody
/// reads would block the open until a reader came. Opened non-blocking, it fails at once
/// (ENXIO) while no reader is there; it is tried again for up to a second (a reader started
/// beside the run may come a moment later), then refused, and made blocking for the write.
fn open_stream(d: &Path) -> Result<std::fs::File> {
    #[cfg(target_os = "linux")]
    {
        use std::os::fd::AsRawFd;
        use std::os::unix::fs::OpenOptionsExt;
        let start = std::time::Instant::now();
        let f = loop {
            match std::fs::OpenOptions::new()
                .write(true)
                .custom_flags(libc::O_NONBLOCK)
                .open(d)
            {
                Ok(f) => break f,
                Err(e) if e.raw_os_error() == Some(libc::ENXIO) => {
                    if start.elapsed() > std::time::Duration::from_secs(1)
                        || crate::signal::interrupted().is_some()
                    {
                        bail!("no process is reading the FIFO");
                    }
                    std::thread::sleep(std::time::Duration::from_millis(5));
                }
                Err(e) => return Err(e.into()),
            }
        };
        // SAFETY: fcntl on a descriptor this function owns.
        unsafe {
            let fl = libc::fcntl(f.as_raw_fd(), libc::F_GETFL);
            libc::fcntl(f.as_raw_fd(), libc::F_SETFL, fl & !libc::O_NONBLOCK);
        }
        Ok(f)
    }
    #[cfg(not(target_os = "linux"))]
    Ok(std::fs::OpenOptions::new().write(true).open(d)?)
}

/// Check early that an output file can be created, so a long render never ends in an
/// unwritable path. Leaves nothing behind.
pub fn check_writable(path: &Path) -> Result<()> {
    let path = match target(path)? {
        Target::Stream(_) => return Ok(()),
        Target::File(f) => f,
    };
    let path = path.as_path();
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if !dir.is_dir() {
        // A path through a file names it: "does not exist" would send the user looking for
        // a folder that is there, as a file.
        let through = dir.ancestors().find(|a| a.is_file());
        match through {
            Some(f) => bail!(
                "{}: cannot write here: {} is a file, not a folder",
                path.display(),
                f.display()
            ),
            None => bail!(
                "{}: cannot write here: the folder {} does not exist",
                path.display(),
                dir.display()
            ),
        }
    }
    if path.is_dir() {
        bail!("{}: is a folder, not a file", path.display());
    }
    let probe = dir.join(format!(".bdpm-probe-{}", std::process::id()));
    std::fs::File::create(&probe).with_context(|| {
        format!(
            "{}: cannot write to the folder {}",
            path.display(),
            dir.display()
        )
    })?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("bdpm-atomic-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn entries(d: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn regular_files_are_replaced_and_temporaries_removed() {
        let d = dir("regular");
        let p = d.join("a.txt");
        std::fs::write(&p, "old").unwrap();
        write_atomic(&p, "text", |t| Ok(std::fs::write(t, "new")?)).unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "new");
        let err = write_atomic(&p, "text", |t| {
            std::fs::write(t, "half")?;
            bail!("disk full")
        });
        assert!(err.is_err());
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "new");
        assert_eq!(entries(&d), vec!["a.txt"]);
    }

    #[test]
    fn a_fifo_is_written_through_not_replaced() {
        let d = dir("fifo");
        let p = d.join("pipe");
        let ok = std::process::Command::new("mkfifo").arg(&p).status();
        if !ok.is_ok_and(|s| s.success()) {
            return; // no mkfifo here: nothing to test
        }
        let reader = {
            let p = p.clone();
            std::thread::spawn(move || std::fs::read_to_string(p).unwrap())
        };
        write_atomic(&p, "text", |t| Ok(std::fs::write(t, "through")?)).unwrap();
        assert_eq!(reader.join().unwrap(), "through");
        let m = std::fs::symlink_metadata(&p).unwrap();
        assert!(m.file_type().is_fifo(), "still a FIFO");
        assert_eq!(entries(&d), vec!["pipe"]);
    }

    #[test]
    fn a_symlink_is_followed_and_kept() {
        let d = dir("link");
        let real = d.join("real.txt");
        std::fs::write(&real, "old").unwrap();
        let link = d.join("link.txt");
        std::os::unix::fs::symlink(&real, &link).unwrap();
        write_atomic(&link, "text", |t| Ok(std::fs::write(t, "new")?)).unwrap();
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read_to_string(&real).unwrap(), "new");
    }

    #[test]
    fn folders_are_refused_and_long_names_fit() {
        let d = dir("long");
        assert!(target(&d).is_err());
        let long = d.join("x".repeat(250));
        write_atomic(&long, "text", |t| Ok(std::fs::write(t, "ok")?)).unwrap();
        assert_eq!(std::fs::read_to_string(&long).unwrap(), "ok");
    }

    #[test]
    fn character_devices_are_written_through() {
        // A null device of our own (mknod, as root), never the machine's /dev/null.
        let d = dir("chardev");
        let p = d.join("null");
        let made = std::process::Command::new("mknod")
            .arg(&p)
            .args(["c", "1", "3"])
            .status();
        if !made.is_ok_and(|s| s.success()) {
            return; // not root: no device node to test with
        }
        write_atomic(&p, "text", |t| Ok(std::fs::write(t, "x")?)).unwrap();
        let after = std::fs::symlink_metadata(&p).unwrap();
        assert!(after.file_type().is_char_device(), "still a device");
        assert_eq!(entries(&d), vec!["null"]);
    }

    #[test]
    fn stale_temporaries_of_dead_processes_are_removed_and_live_ones_kept() {
        let d = dir("stale");
        let p = d.join("out.exr");
        let old = std::time::SystemTime::now() - 2 * STALE_AFTER;
        let make = |name: &str, modified: std::time::SystemTime| {
            let f = std::fs::File::create(d.join(name)).unwrap();
            f.set_modified(modified).unwrap();
        };
        // Beyond any pid_max (2^22): that process cannot be running.
        make(".out.exr.tmp4194399.0", old);
        // PID 1 always runs: a concurrent writer's file.
        make(".out.exr.tmp1.0", old);
        // A dead process's file, but recent: left alone for now.
        make(".out.exr.tmp4194398.3", std::time::SystemTime::now());
        // Not of our naming.
        make(".out.exr.tmpx.0", old);
        make(".other.exr.tmp4194399.0", old);
        write_atomic(&p, "EXR", |t| Ok(std::fs::write(t, "x")?)).unwrap();
        let want = [
            ".other.exr.tmp4194399.0",
            ".out.exr.tmp1.0",
            ".out.exr.tmp4194398.3",
            ".out.exr.tmpx.0",
            "out.exr",
        ];
        if Path::new("/proc/self").exists() {
            assert_eq!(entries(&d), want);
        } else {
            assert_eq!(entries(&d).len(), want.len() + 1);
        }
        let _ = std::fs::remove_dir_all(&d);
    }
}
