//! Property tests of the readers and the argument checks: arbitrary and mutated inputs never
//! panic; they load, or fail with a message that names the file. Fixed budget (cases and
//! seed): together they run in a few seconds.

use bdpm::scene::{parse_scene, Resolver};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use std::collections::HashMap;

/// Files held in memory, named as a scene names them.
struct Mem(HashMap<String, String>);

impl Resolver for Mem {
    fn read(&self, name: &str) -> Result<String, String> {
        self.0
            .get(name)
            .cloned()
            .ok_or_else(|| "no such file".into())
    }
    fn display(&self, name: &str) -> String {
        format!("mem:{name}")
    }
}

const SCENE: &str = "[camera]\neye = [0.5, 0.5, -1.0]\ntarget = [0.5, 0.5, 0.0]\nvfov_deg = 40.0\nwidth = 8\nheight = 8\n\n[[mesh]]\nobj = \"a.obj\"\n\n[[light]]\ntype = \"point\"\nposition = [0.5, 0.9, 0.5]\nintensity = [1.0, 1.0, 1.0]\n\n[render]\nnf = 100\nnb = 2\n";
const OBJ: &str = "mtllib a.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvn 0 0 -1\nusemtl red\nf 1//1 2//1 3//1\nusemtl glass\nf 1 3 4\n";
const MTL: &str = "newmtl red\nKd 0.8 0.1 0.1\nKs 0 0 0\nNs 10\nnewmtl glass\nillum 7\nNi 1.5\nKs 1 1 1\nKe 0 0 0\n";

/// Apply byte edits (position, byte, kind: replace, insert, delete) to `text`.
fn mutate(text: &str, edits: &[(usize, u8, u8)]) -> String {
    let mut b = text.as_bytes().to_vec();
    for &(pos, byte, kind) in edits {
        if b.is_empty() {
            b.push(byte);
            continue;
        }
        let p = pos % b.len();
        match kind % 3 {
            0 => b[p] = byte,
            1 => b.insert(p, byte),
            _ => {
                b.remove(p);
            }
        }
    }
    String::from_utf8_lossy(&b).into_owned()
}

/// Bytes that matter to the formats, more often than others.
fn byte() -> impl Strategy<Value = u8> {
    prop_oneof![
        3 => proptest::sample::select(b" \n\t\r0123456789.-e+[]=\"/#,fvnKdseilmtu".to_vec()),
        1 => any::<u8>(),
    ]
}

fn edits() -> impl Strategy<Value = Vec<(usize, u8, u8)>> {
    proptest::collection::vec((any::<usize>(), byte(), any::<u8>()), 1..12)
}

fn runner(cases: u32) -> TestRunner {
    TestRunner::new_with_rng(
        Config {
            cases,
            failure_persistence: None,
            ..Config::default()
        },
        TestRng::from_seed(RngAlgorithm::ChaCha, &[7; 32]),
    )
}

/// Parse the three files; a failure must name a file.
fn check(scene: &str, obj: &str, mtl: &str) -> Result<(), TestCaseError> {
    let files = Mem(HashMap::from([
        ("a.obj".to_string(), obj.to_string()),
        ("a.mtl".to_string(), mtl.to_string()),
    ]));
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        parse_scene("mem:scene.toml", scene, &files)
    }));
    match r {
        Err(_) => Err(TestCaseError::fail(format!(
            "panicked on\n--- scene\n{scene}\n--- obj\n{obj}\n--- mtl\n{mtl}"
        ))),
        Ok(Err(e)) => {
            let msg = e.to_string();
            prop_assert!(msg.contains("mem:"), "message names no file: {msg}");
            Ok(())
        }
        Ok(Ok(_)) => Ok(()),
    }
}

#[test]
fn the_unmutated_files_load() {
    check(SCENE, OBJ, MTL).unwrap();
}

#[test]
fn mutated_scene_files_never_panic() {
    runner(300)
        .run(&edits(), |e| check(&mutate(SCENE, &e), OBJ, MTL))
        .unwrap();
}

#[test]
fn mutated_obj_files_never_panic() {
    runner(400)
        .run(&edits(), |e| check(SCENE, &mutate(OBJ, &e), MTL))
        .unwrap();
}

#[test]
fn mutated_mtl_files_never_panic() {
    runner(400)
        .run(&edits(), |e| check(SCENE, OBJ, &mutate(MTL, &e)))
        .unwrap();
}

#[test]
fn arbitrary_text_never_panics() {
    fn text() -> impl Strategy<Value = String> {
        proptest::collection::vec(byte(), 0..200)
            .prop_map(|b| String::from_utf8_lossy(&b).into_owned())
    }
    runner(200)
        .run(&(text(), text(), text()), |(s, o, m)| {
            check(&s, &o, &m)?;
            check(SCENE, &o, &m)
        })
        .unwrap();
}

/// The argument checks: arbitrary numbers for the options never panic the binary (exit 0,
/// 1 or 2 only, never 101) and never leave an output behind on failure.
#[test]
fn arbitrary_arguments_never_panic() {
    let dir = std::env::temp_dir().join(format!("bdpm-prop-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let num = prop_oneof![
        Just("0".to_string()),
        Just("-1".to_string()),
        Just("NaN".to_string()),
        Just("inf".to_string()),
        Just("4294967295".to_string()),
        Just("1e-50".to_string()),
        (1u32..64).prop_map(|x| x.to_string()),
    ];
    let flag = proptest::sample::select(vec![
        "--nf",
        "--nb",
        "--radius",
        "--radius-rel",
        "--diffuse-depth",
        "--max-length",
        "--seconds",
        "--threads",
        "--width",
        "--height",
    ]);
    let out = dir.join("o.exr");
    runner(40)
        .run(&proptest::collection::vec((flag, num), 1..4), |args| {
            let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_bdpm"));
            cmd.args([
                "render",
                "embedded:default",
                "-q",
                "--width",
                "4",
                "--height",
                "4",
            ]);
            let mut has_seconds = false;
            for (f, v) in &args {
                has_seconds |= *f == "--seconds";
                // Keep the budget: a valid --seconds renders a tenth of a second.
                let v = match v.parse::<f64>() {
                    Ok(x) if *f == "--seconds" && x > 0.0 && x.is_finite() => "0.1".to_string(),
                    _ => v.clone(),
                };
                cmd.arg(format!("{f}={v}"));
            }
            if !has_seconds {
                cmd.args(["--iters", "1"]);
            }
            let o = cmd.arg("--out").arg(&out).output().unwrap();
            let code = o.status.code();
            prop_assert!(
                matches!(code, Some(0) | Some(1) | Some(2)),
                "{args:?}: exit {code:?}: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            if code != Some(0) {
                prop_assert!(!out.exists(), "{args:?}: output left behind");
            }
            let _ = std::fs::remove_file(&out);
            Ok(())
        })
        .unwrap();
}
