//! The hostile-input corpus (tests/attack/cases.txt): each case's exit code and the words
//! of its message, with no stray file left behind; and the classes that need more than one
//! command: an allocation over the process's limit, a stale shard state, a signal.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_bdpm");
const CAMERA: &str = "[camera]\neye = [0.278, 0.273, -0.8]\ntarget = [0.278, 0.273, 0.0]\nvfov_deg = 39.3\nwidth = 16\nheight = 16\n";

fn fresh(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bdpm-attack-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A scene of a lit quad in `d`, its path.
fn scene(d: &Path) -> PathBuf {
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

fn listing(d: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    v.sort();
    v
}

#[cfg(unix)]
fn mkfifo(p: &Path) {
    let ok = Command::new("mkfifo").arg(p).status().unwrap().success();
    assert!(ok, "mkfifo {}", p.display());
}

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

/// Wait `ms`, send `child` one SIGTERM, and wait for it: its status and how long it took
/// after the signal.
#[cfg(unix)]
fn term_after(child: &mut std::process::Child, ms: u64) -> (std::process::ExitStatus, Duration) {
    std::thread::sleep(Duration::from_millis(ms));
    let t = Instant::now();
    let ok = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok);
    (child.wait().unwrap(), t.elapsed())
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
    let (status, after) = term_after(&mut child, 1500);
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
        let (status, after) = term_after(&mut child, 1500);
        let mut err = String::new();
        std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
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
    let (status, after) = term_after(&mut child, 2500);
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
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
    let (status, after) = term_after(&mut child, 700);
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert_eq!(status.code(), Some(143), "{err}");
    assert!(
        after < Duration::from_secs(1),
        "{after:?} after the signal: {err}"
    );
    assert!(err.contains("while loading the scene"), "{err}");
    assert!(!out.exists(), "{:?}", listing(&d));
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
