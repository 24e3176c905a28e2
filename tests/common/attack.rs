//! What the hostile-input tests share: the binary, a fresh folder, a small scene in it, and
//! the folder's listing.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

pub const BIN: &str = env!("CARGO_BIN_EXE_bdpm");
pub const CAMERA: &str = "[camera]\neye = [0.278, 0.273, -0.8]\ntarget = [0.278, 0.273, 0.0]\nvfov_deg = 39.3\nwidth = 16\nheight = 16\n";

pub fn fresh(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bdpm-attack-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A scene of a lit quad in `d`, its path.
pub fn scene(d: &Path) -> PathBuf {
    std::fs::write(
        d.join("q.obj"),
        "v 0 0 0\nv 1 0 0\nv 1 0 1\nv 0 0 1\nf 1 2 3 4\n",
    )
    .unwrap();
    let s = d.join("s.toml");
    std::fs::write(
        &s,
        format!("{CAMERA}[[mesh]]\nobj = \"q.obj\"\n[[light]]\ntype = \"point\"\nposition = [0.5, 1.0, 0.5]\nintensity = [1.0, 1.0, 1.0]\n"),
    )
    .unwrap();
    s
}

pub fn listing(d: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    v.sort();
    v
}

#[cfg(unix)]
pub fn mkfifo(p: &Path) {
    let ok = Command::new("mkfifo").arg(p).status().unwrap().success();
    assert!(ok, "mkfifo {}", p.display());
}
