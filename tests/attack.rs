//! The hostile-input corpus (tests/attack/cases.txt): each case's exit code and the words
//! of its message, with no stray file left behind; and the classes that need more than one
//! command: an allocation over the process's limit, a stale shard state, concurrent writers.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

#[path = "common/attack.rs"]
mod attack_common;
use attack_common::*;
#[test]
#[cfg(unix)]
fn the_corpus_is_answered_as_it_says() {
    let d = fresh("corpus");
    let s = scene(&d);
    mkfifo(&d.join("fifo"));
    std::fs::create_dir_all(d.join("folder")).unwrap();
    // A reference of the scene, and an all-black one of its size.
    let o = Command::new(BIN)
        .args(["render", s.to_str().unwrap(), "--iters", "2", "-q", "--out"])
        .arg(d.join("ref.exr"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let zeros = vec![0.0f32; 16 * 16];
    bdpm::output::exr::write_channels(
        &d.join("black.exr"),
        16,
        16,
        vec![
            ("R".into(), zeros.clone()),
            ("G".into(), zeros.clone()),
            ("B".into(), zeros),
        ],
        &[],
    )
    .unwrap();
    // A camera that looks away from everything, and a scene with a value of the wrong type.
    std::fs::write(
        d.join("away.toml"),
        std::fs::read_to_string(&s).unwrap().replace(
            "target = [0.278, 0.273, 0.0]",
            "target = [0.278, 0.273, -2.0]",
        ),
    )
    .unwrap();
    std::fs::write(
        d.join("badtype.toml"),
        std::fs::read_to_string(&s)
            .unwrap()
            .replace("width = 16", "width = \"16\""),
    )
    .unwrap();
    // An NB map of the right size made for another scene.
    bdpm::output::exr::write_channels(
        &d.join("othermap.exr"),
        16,
        16,
        vec![("nb".into(), vec![4.0f32; 16 * 16])],
        &[bdpm::output::exr::scene_attribute("/elsewhere/other.toml")],
    )
    .unwrap();
    // An NB map of the scene's size without a scene tag (made elsewhere: taken on its size).
    bdpm::output::exr::write_channels(
        &d.join("map.exr"),
        16,
        16,
        vec![("nb".into(), vec![3.0f32; 16 * 16])],
        &[],
    )
    .unwrap();
    // One face of more corners than bdpm triangulates (it took minutes, then overflowed the
    // stack).
    let n = bdpm::scene::MAX_FACE_CORNERS + 1;
    let mut big = String::new();
    for i in 0..n {
        let a = std::f64::consts::TAU * i as f64 / n as f64;
        big += &format!("v {} {} 0\n", a.cos(), a.sin());
    }
    big += &format!(
        "f {}\n",
        (1..=n).map(|i| i.to_string()).collect::<Vec<_>>().join(" ")
    );
    std::fs::write(d.join("bigface.obj"), big).unwrap();
    // Faces all of zero area: nothing is left once they are dropped.
    std::fs::write(
        d.join("flat.obj"),
        "v 0 0 0\nv 1 1 1\nv 2 2 2\nf 1 2 3\nf 3 2 1\n",
    )
    .unwrap();
    // A light whose emission is not a number (read as 0 it would render dark in silence).
    std::fs::write(
        d.join("kenan.obj"),
        "mtllib kenan.mtl\nusemtl e\nv 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\n",
    )
    .unwrap();
    std::fs::write(
        d.join("kenan.mtl"),
        "newmtl e\nKd 0.5 0.5 0.5\nKe nan 1 1\n",
    )
    .unwrap();
    // The reference cut short, and a file that is no EXR at all.
    let whole = std::fs::read(d.join("ref.exr")).unwrap();
    std::fs::write(d.join("cut.exr"), &whole[..whole.len() / 2]).unwrap();
    std::fs::write(d.join("text.exr"), "not an image\n").unwrap();
    // An OBJ whose face points past its vertices.
    std::fs::write(
        d.join("badface.obj"),
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 9\n",
    )
    .unwrap();
    // The fixtures of tests/attack/files, and those that are not text.
    let files = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/attack/files"));
    for e in std::fs::read_dir(files).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), d.join(e.file_name())).unwrap();
    }
    let mut latin = std::fs::read(&s).unwrap();
    latin.extend_from_slice(b"# caf\xe9\n");
    std::fs::write(d.join("latin1.toml"), latin).unwrap();
    std::fs::write(d.join("empty.exr"), "").unwrap();
    // NB maps tagged with a scene's fingerprint: of this scene (a copy of the scene in
    // another folder is the same scene), and of another (an edited scene at the same path
    // is not).
    let tagged = |name: &str, scene: &Path| {
        let sc = bdpm::scene::load_scene(scene).unwrap();
        bdpm::output::exr::write_channels(
            &d.join(name),
            16,
            16,
            vec![("nb".into(), vec![3.0f32; 16 * 16])],
            &bdpm::output::exr::scene_attributes(&sc),
        )
        .unwrap();
    };
    tagged("ourmap.exr", &s);
    tagged("awaymap.exr", &d.join("away.toml"));
    std::fs::create_dir_all(d.join("copy")).unwrap();
    for f in ["s.toml", "q.obj"] {
        std::fs::copy(d.join(f), d.join("copy").join(f)).unwrap();
    }
    let before = listing(&d);
    let cases = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/attack/cases.txt"
    ))
    .unwrap();
    let mut n = 0;
    for line in cases
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
    {
        let f: Vec<&str> = line.splitn(3, " | ").collect();
        let (code, words, args) = (f[0].parse::<i32>().unwrap(), f[1], f[2]);
        let args: Vec<String> = args
            .split_whitespace()
            .map(|a| {
                a.replace("{scene}", s.to_str().unwrap())
                    .replace("{fifo}", d.join("fifo").to_str().unwrap())
                    .replace("{folder}", d.join("folder").to_str().unwrap())
                    .replace("{d}", d.to_str().unwrap())
            })
            .collect();
        let start = Instant::now();
        let o = Command::new(BIN).args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(code), "{line}: {err}");
        // Words after `!` must not be there.
        match words.strip_prefix('!') {
            Some(absent) => assert!(!err.contains(absent), "{line}: {err}"),
            None => assert!(err.contains(words), "{line}: {err}"),
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "{line}: took {:?}",
            start.elapsed()
        );
        assert_eq!(listing(&d), before, "{line}: files changed");
        n += 1;
    }
    assert!(n >= 10, "{n} cases read");
    std::fs::remove_dir_all(&d).ok();
}

/// An allocation past the process's memory limit ends with a message, not a panic.
#[test]
#[cfg(target_os = "linux")]
fn an_allocation_over_the_limit_is_an_error() {
    let d = fresh("alloc");
    let s = scene(&d);
    let out = d.join("big.exr");
    let script = format!(
        "ulimit -v 3000000; exec {BIN} render {} --width 2048 --height 2048 --iters 1 -q --out {}",
        s.display(),
        out.display()
    );
    let o = Command::new("sh").args(["-c", &script]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("cannot allocate") && !err.contains("panicked"),
        "{err}"
    );
    assert!(!out.exists());
    std::fs::remove_dir_all(&d).ok();
}

/// A render that is not a shard removes the state file an earlier shard left beside its
/// EXR, so that `merge` never takes that state for the new image's.
#[test]
fn a_render_removes_a_stale_shard_state() {
    let d = fresh("stale");
    let s = scene(&d);
    let out = d.join("r.exr");
    let run = |extra: &[&str]| {
        let o = Command::new(BIN)
            .args(["render", s.to_str().unwrap(), "--iters", "2", "-q", "--out"])
            .arg(&out)
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    run(&["--first-iteration", "0"]);
    let state = bdpm::output::shard::state_path(&out);
    assert!(state.is_file());
    run(&[]);
    assert!(out.is_file() && !state.exists(), "{:?}", listing(&d));
    std::fs::remove_dir_all(&d).ok();
}

/// The brightest light accepted keeps every channel of the EXR finite: the paper's box at
/// 32x32 with its point light at the limit, the moments (squares of the radiance) included.
#[test]
fn the_brightest_light_accepted_stays_finite() {
    let d = fresh("bright");
    let limit = bdpm::scene::MAX_EMISSION;
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets/paper_cornell.toml"
    ))
    .unwrap()
    .replace(
        "intensity = [1.0, 1.0, 1.0]",
        &format!("intensity = [{limit:e}, {limit:e}, {limit:e}]"),
    )
    .replace(
        "obj = \"cornell_gray.obj\"",
        concat!(
            "obj = \"",
            env!("CARGO_MANIFEST_DIR"),
            "/assets/cornell_gray.obj\""
        ),
    );
    let s = d.join("bright.toml");
    std::fs::write(&s, text).unwrap();
    let scene = std::sync::Arc::new(
        bdpm::scene::open_scene(s.to_str().unwrap(), Some(32), Some(32)).unwrap(),
    );
    let settings = bdpm::render::Settings::from_scene(&scene);
    let mut r = bdpm::render::Renderer::new(scene, settings).unwrap();
    for _ in 0..8 {
        r.iterate();
    }
    let mut largest = 0f32;
    for (name, c) in bdpm::output::exr::channels(&r) {
        if name.starts_with("tail.") || name.starts_with("raw.B") || name.starts_with("raw.F") {
            // NaN where not estimable; never infinite.
            assert!(c.iter().all(|x| !x.is_infinite()), "{name} has inf");
            continue;
        }
        assert!(c.iter().all(|x| x.is_finite()), "{name} is not finite");
        largest = largest.max(c.iter().fold(0f32, |a, &b| a.max(b.abs())));
    }
    assert!(
        largest < f32::MAX / 1e6,
        "largest channel value {largest:e}"
    );
    // One step past the limit is refused, naming it.
    let over = std::fs::read_to_string(&s)
        .unwrap()
        .replace(&format!("{limit:e}, {limit:e}, {limit:e}"), "2e12, 1, 1");
    std::fs::write(&s, over).unwrap();
    let e = bdpm::scene::open_scene(s.to_str().unwrap(), None, None)
        .err()
        .unwrap();
    assert!(format!("{e:#}").contains("at most 1e12"), "{e:#}");
    std::fs::remove_dir_all(&d).ok();
}

/// The memory estimate (which refuses a run over its limit) sees the mesh: 80000 triangles
/// add at least 100 bytes each to it (the triangles, their attributes and the BVH).
#[test]
fn the_memory_estimate_counts_the_mesh() {
    let d = fresh("mesh-bytes");
    let mut obj = String::new();
    let n = 200;
    for i in 0..=n {
        for j in 0..=n {
            obj += &format!("v {} 0 {}\n", i as f32 / n as f32, j as f32 / n as f32);
        }
    }
    for i in 0..n {
        for j in 0..n {
            let a = i * (n + 1) + j + 1;
            obj += &format!(
                "f {} {} {}\nf {} {} {}\n",
                a,
                a + n + 1,
                a + 1,
                a + 1,
                a + n + 1,
                a + n + 2
            );
        }
    }
    std::fs::write(d.join("grid.obj"), obj).unwrap();
    let small = scene(&d);
    let big = d.join("big.toml");
    std::fs::write(
        &big,
        std::fs::read_to_string(&small)
            .unwrap()
            .replace("q.obj", "grid.obj"),
    )
    .unwrap();
    let estimate = |p: &Path| {
        let scene = bdpm::scene::open_scene(p.to_str().unwrap(), None, None).unwrap();
        let s = bdpm::render::Settings::from_scene(&scene);
        (
            bdpm::render::memory_estimate(&scene, &s, 16, 16, 1, None, 16),
            scene.tri_vertices.len(),
        )
    };
    let (e_small, t_small) = estimate(&small);
    let (e_big, t_big) = estimate(&big);
    assert_eq!(t_big - t_small, 2 * n * n - 2);
    let per = (e_big - e_small) as f64 / (t_big - t_small) as f64;
    assert!(per >= 100.0, "{per} bytes per triangle");
    std::fs::remove_dir_all(&d).ok();
}

/// Two runs writing the same outputs at once leave the set of one of them: the EXR and the
/// JSON always name the same seed.
#[test]
fn two_runs_writing_the_same_outputs_leave_one_runs_set() {
    let d = fresh("concurrent");
    let s = scene(&d);
    let (exr, json) = (d.join("same.exr"), d.join("same.json"));
    for round in 0..16 {
        let spawn = |seed: &str| {
            Command::new(BIN)
                .args([
                    "render",
                    s.to_str().unwrap(),
                    "--width",
                    "96",
                    "--height",
                    "96",
                ])
                .args(["--iters", "2", "--seed", seed, "-q", "--out"])
                .arg(&exr)
                .arg("--summary")
                .arg(&json)
                .spawn()
                .unwrap()
        };
        let (mut a, mut b) = (spawn("1"), spawn("2"));
        assert!(a.wait().unwrap().success() && b.wait().unwrap().success());
        let e = bdpm::output::exr::read_exr(&exr).unwrap();
        let exr_seed = e
            .attributes
            .iter()
            .find(|x| x.0 == "seed")
            .unwrap()
            .1
            .clone();
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(
            exr_seed,
            v["seed"].to_string(),
            "round {round}: a mixed set"
        );
    }
    std::fs::remove_dir_all(&d).ok();
}

/// A shard's EXR and its state file belong together: an EXR swapped for another shard's, or
/// truncated, behind its state is refused by merge, naming it.
#[test]
fn merge_refuses_an_exr_that_is_not_its_states() {
    let d = fresh("swap");
    let s = scene(&d);
    for (name, first) in [("s0.exr", "0"), ("s1.exr", "2")] {
        let o = Command::new(BIN)
            .args(["render", s.to_str().unwrap(), "--iters", "2", "-q"])
            .args(["--first-iteration", first, "--out"])
            .arg(d.join(name))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let merge = || {
        Command::new(BIN)
            .arg("merge")
            .arg(d.join("s0.exr"))
            .arg(d.join("s1.exr"))
            .arg("--out")
            .arg(d.join("m.exr"))
            .arg("-q")
            .output()
            .unwrap()
    };
    let o = merge();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::remove_file(d.join("m.exr")).unwrap();
    std::fs::remove_file(bdpm::output::shard::state_path(&d.join("m.exr"))).unwrap();
    // Shard 0's EXR replaced by shard 1's.
    let original = std::fs::read(d.join("s0.exr")).unwrap();
    std::fs::copy(d.join("s1.exr"), d.join("s0.exr")).unwrap();
    let o = merge();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("s0.exr") && err.contains("not the image its state file describes"),
        "{err}"
    );
    // Truncated.
    std::fs::write(d.join("s0.exr"), &original[..original.len() / 3]).unwrap();
    let o = merge();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(!d.join("m.exr").exists());
    std::fs::remove_dir_all(&d).ok();
}
