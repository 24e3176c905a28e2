//! Helpers of the command-line tests: the binary, scratch folders, small scenes.

use std::path::{Path, PathBuf};
use std::process::Command;

pub fn bdpm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bdpm"))
}

pub fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bdpm-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

pub const CAMERA: &str = "[camera]\neye = [0.278, 0.273, -0.8]\ntarget = [0.278, 0.273, 0.0]\nvfov_deg = 39.3\nwidth = 16\nheight = 16\n";
pub const LIGHT: &str =
    "[[light]]\ntype = \"point\"\nposition = [0.278, 0.45, 0.28]\nintensity = [1.0, 1.0, 1.0]\n";
pub const GOOD_OBJ: &str = "v 0 0 0\nv 1 0 0\nv 1 0 1\nv 0 0 1\nf 1 2 3 4\n";

/// Run `bdpm render` on a scene in `dir`; expect failure mentioning `want`, and no output.
pub fn expect_error(dir: &Path, scene: &str, extra: &[&str], want: &str) {
    let out = dir.join("out.exr");
    let summary = dir.join("out.json");
    let mut cmd = bdpm();
    cmd.args(["render", scene]);
    if !extra.contains(&"--seconds") {
        cmd.args(["--iters", "1"]);
    }
    if !extra.contains(&"--nf") {
        cmd.args(["--nf", "1000"]);
    }
    if !extra.contains(&"--nb") {
        cmd.args(["--nb", "1"]);
    }
    let o = cmd
        .arg("--out")
        .arg(&out)
        .arg("--summary")
        .arg(&summary)
        .args(extra)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success(),
        "expected failure for {scene} {extra:?}"
    );
    assert!(
        err.contains(want),
        "stderr for {scene} {extra:?} lacks {want:?}: {err}"
    );
    assert!(!err.contains("panicked"), "panic: {err}");
    assert!(
        !out.exists() && !summary.exists(),
        "an output file was written"
    );
    let leftovers: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains("tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left behind");
}

pub fn render_to(dir: &Path, name: &str, threads: &str, extra: &[&str]) -> PathBuf {
    let out = dir.join(name);
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/paper_cornell.toml");
    let o = bdpm()
        .args([
            "render",
            scene,
            "--width",
            "24",
            "--height",
            "20",
            "--nf",
            "5000",
            "--nb",
            "3",
            "--iters",
            "3",
            "--seed",
            "7",
            "-q",
            "--threads",
            threads,
        ])
        .args(extra)
        .arg("--out")
        .arg(&out)
        .arg("--summary")
        .arg(out.with_extension("json"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

pub fn scene_with(d: &Path, name: &str, obj: &[u8], mtl: Option<&[u8]>) -> String {
    std::fs::write(d.join(format!("{name}.obj")), obj).unwrap();
    if let Some(m) = mtl {
        std::fs::write(d.join(format!("{name}.mtl")), m).unwrap();
    }
    let s = d.join(format!("{name}.toml"));
    std::fs::write(
        &s,
        format!("{CAMERA}[[mesh]]\nobj = \"{name}.obj\"\n{LIGHT}"),
    )
    .unwrap();
    s.to_string_lossy().to_string()
}

pub fn quick(scene: &str, extra: &[&str]) -> std::process::Output {
    bdpm()
        .args([
            "render", scene, "--iters", "2", "--nf", "500", "--nb", "2", "-q",
        ])
        .args(extra)
        .output()
        .unwrap()
}

/// Render the embedded scene at 8x8 for one iteration into `path` (an EXR of another size).
pub fn write_8x8_exr(path: &Path) {
    let o = bdpm()
        .args([
            "render",
            "embedded:default",
            "--width",
            "8",
            "--height",
            "8",
        ])
        .args(["--iters", "1", "-q", "--out"])
        .arg(path)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}
