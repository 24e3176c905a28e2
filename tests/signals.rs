//! Signals against the hostile-input fixtures: one SIGTERM ends every command soon, with 143
//! and what was done, wherever it comes (loading, one long iteration, validation, writing).

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

#[path = "common/attack.rs"]
mod attack_common;
use attack_common::*;

/// Wait `ms`, send `child` one SIGTERM, and wait for it: its status and how long it took
/// after the signal.
#[cfg(unix)]
fn term_after(
    child: &mut std::process::Child,
    ms: u64,
) -> (std::process::ExitStatus, Duration, String) {
    std::thread::sleep(Duration::from_millis(ms));
    let t = Instant::now();
    let ok = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok);
    let (status, after) = (child.wait().unwrap(), t.elapsed());
    // What it printed on its standard error, where that was piped.
    let mut err = String::new();
    if let Some(mut e) = child.stderr.take() {
        std::io::Read::read_to_string(&mut e, &mut err).unwrap();
    }
    (status, after, err)
}

/// One SIGTERM ends converge and merge as it ends render: with 143, soon.
#[test]
#[cfg(unix)]
fn converge_ends_on_one_signal_with_143() {
    let d = fresh("signal");
    let s = scene(&d);
    let refp = d.join("ref.exr");
    let o = Command::new(BIN)
        .args(["render", s.to_str().unwrap(), "--iters", "2", "-q", "--out"])
        .arg(&refp)
        .output()
        .unwrap();
    assert!(o.status.success());
    let mut child = Command::new(BIN)
        .args([
            "converge",
            s.to_str().unwrap(),
            "--seconds",
            "60",
            "-q",
            "--reference",
        ])
        .arg(&refp)
        .arg("--csv")
        .arg(d.join("c.csv"))
        .spawn()
        .unwrap();
    let (status, after, _) = term_after(&mut child, 1500);
    assert!(after < Duration::from_secs(5), "{after:?} after the signal");
    assert_eq!(status.code(), Some(143));
    std::fs::remove_dir_all(&d).ok();
}

/// One SIGTERM inside one long iteration (a radius the size of the scene: millions of merges
/// a batch) ends the render within a second or two with 143: the EXR and the summary hold
/// what was done, the last iteration on part of the image, and say so. A shard, which must
/// hold whole iterations, writes nothing.
#[test]
#[cfg(unix)]
fn a_signal_inside_a_long_iteration_stops_it() {
    let d = fresh("long-iteration");
    let s = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/paper_cornell.toml");
    for shard in [false, true] {
        let (out, summary) = (
            d.join(format!("o{shard}.exr")),
            d.join(format!("o{shard}.json")),
        );
        let mut cmd = Command::new(BIN);
        cmd.args([
            "render",
            s.to_str().unwrap(),
            "--radius-rel",
            "1",
            "--nf",
            "100000",
            "--nb",
            "100",
        ])
        .args([
            "--width", "16", "--height", "16", "--iters", "3", "-q", "--out",
        ])
        .arg(&out)
        .arg("--summary")
        .arg(&summary);
        if shard {
            cmd.args(["--first-iteration", "0"]);
        }
        let mut child = cmd.stderr(std::process::Stdio::piped()).spawn().unwrap();
        let (status, after, err) = term_after(&mut child, 1500);
        assert!(
            after < Duration::from_secs(3),
            "{after:?} after the signal: {err}"
        );
        assert_eq!(status.code(), Some(143), "{err}");
        if shard {
            assert!(err.contains("a shard holds whole iterations"), "{err}");
            assert!(!out.exists() && !summary.exists(), "{:?}", listing(&d));
        } else {
            let j: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
            assert_eq!(j["partial_last_iteration"], true, "{j}");
            assert!(bdpm::output::exr::read_exr(&out).is_ok());
            assert!(err.contains("only some pixels hold it"), "{err}");
        }
    }
    std::fs::remove_dir_all(&d).ok();
}

/// One SIGTERM during `suggest --validate` ends it at once with 143: the summary is written,
/// the validation left out of it.
#[test]
#[cfg(unix)]
fn a_signal_during_validation_leaves_it_out() {
    let d = fresh("validate");
    let summary = d.join("v.json");
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/tiny.toml");
    let mut child = Command::new(BIN)
        .args(["suggest", scene, "--validate", "30", "-q", "--summary"])
        .arg(&summary)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let (status, after, err) = term_after(&mut child, 2500);
    assert_eq!(status.code(), Some(143), "{err}");
    assert!(
        after < Duration::from_secs(2),
        "{after:?} after the signal: {err}"
    );
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(j["interrupted"], true, "{j}");
    assert!(j["validation"].is_null(), "{j}");
    std::fs::remove_dir_all(&d).ok();
}

/// One SIGTERM while a large mesh loads (about a million triangles: seconds of parsing and
/// building the tree, neither of which can be stopped midway) ends the run at once with 143,
/// nothing written.
#[test]
#[cfg(unix)]
fn a_signal_while_loading_ends_the_run_at_once() {
    let d = fresh("loading");
    let obj = d.join("grid.obj");
    let n = 700;
    let mut text = String::with_capacity(40 << 20);
    for y in 0..=n {
        for x in 0..=n {
            text.push_str(&format!(
                "v {} {} 0\n",
                x as f32 / n as f32,
                y as f32 / n as f32
            ));
        }
    }
    for y in 0..n {
        for x in 0..n {
            let a = y * (n + 1) + x + 1;
            text.push_str(&format!("f {a} {} {} {}\n", a + 1, a + n + 2, a + n + 1));
        }
    }
    std::fs::write(&obj, text).unwrap();
    let out = d.join("o.exr");
    let mut child = Command::new(BIN)
        .args([
            "render",
            obj.to_str().unwrap(),
            "--iters",
            "1",
            "-q",
            "--out",
        ])
        .arg(&out)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let (status, after, err) = term_after(&mut child, 700);
    assert_eq!(status.code(), Some(143), "{err}");
    assert!(
        after < Duration::from_secs(1),
        "{after:?} after the signal: {err}"
    );
    assert!(err.contains("while loading the scene"), "{err}");
    assert!(!out.exists(), "{:?}", listing(&d));
    std::fs::remove_dir_all(&d).ok();
}

/// A second signal while the outputs are written ends the run at once and leaves no
/// temporary file behind (and no output: none was committed).
#[test]
#[cfg(target_os = "linux")]
fn a_second_signal_while_writing_leaves_no_temporary_file() {
    let d = fresh("second");
    let s = scene(&d);
    let out = d.join("big.exr");
    let mut child = Command::new(BIN)
        .args([
            "render",
            s.to_str().unwrap(),
            "--width",
            "1536",
            "--height",
            "1536",
        ])
        .args([
            "--iters",
            "1",
            "--nf",
            "100",
            "--nb",
            "1",
            "--compression",
            "zip",
            "-q",
        ])
        .arg("--out")
        .arg(&out)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let kill = |pid: u32| {
        Command::new("kill")
            .args(["-TERM", &pid.to_string()])
            .status()
            .unwrap()
    };
    // The first signal as soon as the run is under way; it finishes the iteration and
    // writes. The second the moment a temporary file appears.
    std::thread::sleep(Duration::from_millis(200));
    kill(child.id());
    let start = Instant::now();
    let tmp_seen = loop {
        let any = listing(&d).iter().any(|n| n.contains(".tmp"));
        if any || start.elapsed() > Duration::from_secs(60) {
            break any;
        }
        if let Ok(Some(_)) = child.try_wait() {
            break false;
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    if tmp_seen {
        kill(child.id());
    }
    let status = child.wait().unwrap();
    assert!(tmp_seen, "no temporary file appeared ({:?})", listing(&d));
    assert_eq!(status.code(), Some(143));
    let left: Vec<String> = listing(&d)
        .into_iter()
        .filter(|n| n.contains(".tmp"))
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
    assert!(!out.exists());
    std::fs::remove_dir_all(&d).ok();
}
