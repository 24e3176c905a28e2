//! The binary on bad input: one clear message, a non-zero exit and no output file; inputs
//! from real exporters; outputs that never replace what they should not.

#[path = "common/cli.rs"]
#[allow(dead_code)]
mod cli_common;

use cli_common::*;
use std::process::Command;

#[test]
fn bad_input_is_reported_clearly() {
    let d = tmpdir("bad");
    let w = |name: &str, text: &str| {
        std::fs::write(d.join(name), text).unwrap();
        d.join(name).to_string_lossy().to_string()
    };
    w("good.obj", GOOD_OBJ);
    let missing = d.join("missing.toml").to_string_lossy().to_string();
    expect_error(
        &d,
        &missing,
        &[],
        "missing.toml: cannot read the scene file",
    );
    let s = w("malformed.toml", "[camera\neye = 1");
    expect_error(&d, &s, &[], "malformed.toml: malformed scene TOML");
    let s = w(
        "nocam.toml",
        &format!("[[mesh]]\nobj = \"good.obj\"\n{LIGHT}"),
    );
    expect_error(&d, &s, &[], "no [camera] table");
    let s = w(
        "noobj.toml",
        &format!("{CAMERA}[[mesh]]\nobj = \"nothere.obj\"\n{LIGHT}"),
    );
    expect_error(&d, &s, &[], "nothere.obj: cannot read the OBJ file");
    w("badidx.obj", "v 0 0 0\nv 1 0 0\nv 1 0 1\nf 1 2 9\n");
    let s = w(
        "badidx.toml",
        &format!("{CAMERA}[[mesh]]\nobj = \"badidx.obj\"\n{LIGHT}"),
    );
    expect_error(&d, &s, &[], "badidx.obj");
    w("garbage.obj", "v 0 0 zebra\nf x y z\n");
    let s = w(
        "garbage.toml",
        &format!("{CAMERA}[[mesh]]\nobj = \"garbage.obj\"\n{LIGHT}"),
    );
    expect_error(&d, &s, &[], "garbage.obj: malformed OBJ");
    w("nan.obj", "v 0 0 nan\nv 1 0 0\nv 1 0 1\nf 1 2 3\n");
    let s = w(
        "nan.toml",
        &format!("{CAMERA}[[mesh]]\nobj = \"nan.obj\"\n{LIGHT}"),
    );
    expect_error(&d, &s, &[], "nan, is not a finite number");
    w("inf.obj", "v 0 0 inf\nv 1 0 0\nv 1 0 1\nf 1 2 3\n");
    let s = w(
        "inf.toml",
        &format!("{CAMERA}[[mesh]]\nobj = \"inf.obj\"\n{LIGHT}"),
    );
    expect_error(&d, &s, &[], "inf.obj");
    let s = w(
        "nolight.toml",
        &format!("{CAMERA}[[mesh]]\nobj = \"good.obj\"\n"),
    );
    expect_error(&d, &s, &[], "no light");
    let good = w(
        "good.toml",
        &format!("{CAMERA}[[mesh]]\nobj = \"good.obj\"\n{LIGHT}"),
    );
    expect_error(
        &d,
        &good,
        &["--nf", "0"],
        "--nf 0: at least 1 path per iteration",
    );
    expect_error(
        &d,
        &good,
        &["--nb", "0"],
        "--nb 0: at least 1 path per iteration",
    );
    expect_error(
        &d,
        &good,
        &["--width", "0"],
        "--width 0: an image side must be 1 to 16384 pixels",
    );
    expect_error(&d, &good, &["--radius=-1"], "radius must be positive");
    expect_error(&d, &good, &["--nf", "4000000000"], "GiB");
    // An unwritable output: a folder that does not exist.
    let o = bdpm()
        .args([
            "render",
            &good,
            "--iters",
            "1",
            "--out",
            "/nonexistent-dir/x.exr",
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent-dir/x.exr"));
    // A missing MTL warns and falls back to gray.
    w("nomtl.obj", &format!("mtllib gone.mtl\n{GOOD_OBJ}"));
    let s = w(
        "nomtl.toml",
        &format!("{CAMERA}[[mesh]]\nobj = \"nomtl.obj\"\n{LIGHT}"),
    );
    let o = bdpm()
        .args([
            "render", &s, "--iters", "1", "--nf", "1000", "--nb", "1", "-q",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("warning"));
}

#[test]
fn meaningless_arguments_are_refused_before_the_render() {
    let d = tmpdir("args");
    let good = scene_with(&d, "good", GOOD_OBJ.as_bytes(), None);
    for (extra, want) in [
        (&["--seconds", "NaN"][..], "--seconds must be a positive"),
        (&["--seconds", "0"][..], "--seconds must be a positive"),
        (&["--seconds", "-1"][..], "--seconds must be a positive"),
        (&["--threads", "100000000"][..], "--threads must be between"),
        (&["--threads", "0"][..], "--threads must be between"),
        (
            &["--max-length", "4294967295"][..],
            "--max-length must be at most",
        ),
        (
            &["--diffuse-depth", "4294967295"][..],
            "--diffuse-depth must be at most",
        ),
        (
            &["--radius", "-1"][..],
            "radius must be positive (got -1 from --radius -1)",
        ),
        (
            &["--radius", "1e-50"][..],
            "the merge radius 1e-50 (from --radius 1e-50) is below",
        ),
    ] {
        expect_error(&d, &good, extra, want);
    }
    // suggest: the same checks, and nothing it would silently ignore.
    for (extra, want) in [
        (&["--threads", "0"][..], "--threads must be between"),
        (&["--validate", "NaN"][..], "--validate must be a positive"),
        (&["--validate", "0"][..], "--validate must be a positive"),
        (&["--validate", "-5"][..], "--validate must be a positive"),
        (&["--out", "x.exr"][..], "suggest does not use --out"),
        (&["--iters", "3"][..], "suggest does not use --iters"),
        (
            &["--nb-map", "garbage"][..],
            "suggest does not use --nb-map",
        ),
    ] {
        let o = bdpm()
            .args(["suggest", &good, "--nf", "500", "--nb", "2"])
            .args(extra)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "suggest {extra:?}: {err}");
        assert!(err.contains(want), "suggest {extra:?}: {err}");
    }
    // The embedded scenes are all reachable by name.
    let o = quick("embedded:paper_cornell", &["--width", "8", "--height", "8"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn outputs_never_replace_what_they_should_not_and_never_half_land() {
    let d = tmpdir("outputs");
    let good = scene_with(&d, "good", GOOD_OBJ.as_bytes(), None);
    let same = d.join("same.exr");
    let o = quick(
        &good,
        &[
            "--out",
            same.to_str().unwrap(),
            "--summary",
            same.to_str().unwrap(),
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("name the same file"));
    assert!(!same.exists());
    let png = d.join("x.png");
    let o = quick(&good, &["--out", png.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("name it .exr"));
    assert!(!png.exists());
    // A figures folder that cannot be: checked before the render, nothing written.
    let blocker = d.join("figs");
    std::fs::write(&blocker, "a file where the folder should be").unwrap();
    let (exr, json) = (d.join("f.exr"), d.join("f.json"));
    let o = quick(
        &good,
        &[
            "--out",
            exr.to_str().unwrap(),
            "--summary",
            json.to_str().unwrap(),
            "--figures",
            blocker.to_str().unwrap(),
        ],
    );
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(!exr.exists() && !json.exists(), "outputs left behind");
    // A figure that is a folder fails the check too.
    let figs = d.join("figs2");
    std::fs::create_dir_all(figs.join("image.png")).unwrap();
    let o = quick(
        &good,
        &[
            "--out",
            exr.to_str().unwrap(),
            "--figures",
            figs.to_str().unwrap(),
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(!exr.exists());
    // A character device (our own null device, never the machine's) stays a device.
    let dev = d.join("null.exr");
    let made = std::process::Command::new("mknod")
        .arg(&dev)
        .args(["c", "1", "3"])
        .status();
    if made.is_ok_and(|s| s.success()) {
        let o = quick(&good, &["--out", dev.to_str().unwrap(), "--summary", "-"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        use std::os::unix::fs::FileTypeExt;
        assert!(std::fs::symlink_metadata(&dev)
            .unwrap()
            .file_type()
            .is_char_device());
        // `--summary -` is the JSON on standard output.
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert!(v.get("roi_stats").is_some());
    }
    // A name of 250 bytes: its temporary name still fits.
    let long = d.join(format!("{}.exr", "n".repeat(246)));
    let o = quick(&good, &["--out", long.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(long.exists());
    let tmp: Vec<_> = std::fs::read_dir(&d)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp"))
        .collect();
    assert!(tmp.is_empty(), "temporary files left behind");
}

#[test]
fn files_from_real_exporters_load() {
    let d = tmpdir("exporters");
    let quad = "v 0 0 0\nv 1 0 0\nv 1 0 1\nv 0 0 1\n";
    // Short colour lines (g, b default to r), a bare Kd, whitespace runs, an empty
    // material name, CRLF, Latin-1 bytes in a comment and a name, a BOM, no final newline.
    let mtl = b"newmtl \r\nKd 0.9\r\nKs 0\r\nKa 0.1 0.2\r\nKe\r\nnewmtl Terraind\xe6k\nKd  0.2   0.3 0.4\nNs 10";
    let mut obj = b"\xef\xbb\xbf# made by an exporter \xe9\nmtllib m.mtl\r\n".to_vec();
    obj.extend_from_slice(quad.as_bytes());
    obj.extend_from_slice(b"usemtl \r\nf 1 2 3\r\nusemtl Terraind\xe6k\nf 1 3 4");
    std::fs::write(d.join("m.mtl"), mtl).unwrap();
    let s = scene_with(&d, "export", &obj, None);
    let o = quick(&s, &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(!err.contains("not loaded"), "{err}");
    assert!(!err.contains("out of range"), "{err}");
    // Values outside what a material can be: loaded, clamped, each with a warning that names
    // the MTL file, the material and the value written.
    let mtl = b"newmtl bright\nKd 5 -1 0.5\nnewmtl shiny\nillum 3\nKs 50 1 1\nnewmtl glass\nillum 7\nNi -2\nnewmtl nan\nillum 7\nNi NaN\n";
    let mut obj = b"mtllib range.mtl\n".to_vec();
    obj.extend_from_slice(quad.as_bytes());
    obj.extend_from_slice(b"usemtl bright\nf 1 2 3\nusemtl shiny\nf 1 3 4\nusemtl glass\nf 1 2 4\nusemtl nan\nf 2 3 4\n");
    let s = scene_with(&d, "range", &obj, Some(mtl));
    let o = quick(&s, &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    for want in [
        "range.mtl: material \"bright\": Kd [5, -1, 0.5] is out of range; using [1, 0, 0.5]",
        "material \"shiny\": Ks [50, 1, 1] is out of range",
        "material \"glass\": Ni -2 is out of range; using 1.0001",
        "material \"nan\": Ni NaN is out of range",
    ] {
        assert!(err.contains(want), "missing {want:?} in {err}");
    }
    // A camera far beyond any scene: said so, not "target equals eye".
    let s = d.join("far.toml");
    std::fs::write(
        &s,
        format!(
            "{}[[mesh]]\nobj = \"range.obj\"\n{LIGHT}",
            CAMERA.replace("eye = [0.278, 0.273, -0.8]", "eye = [1e38, 1e38, 1e38]")
        ),
    )
    .unwrap();
    expect_error(
        &d,
        s.to_str().unwrap(),
        &[],
        "camera.eye = [1e38, 1e38, 1e38] at line 2 has a coordinate 1e38",
    );
    // Coordinates whose extent overflows f32: a clear error, not a panic in the BVH.
    let s = scene_with(
        &d,
        "huge",
        b"v -3e38 0 0\nv 3e38 0 0\nv 0 1 0\nf 1 2 3\n",
        None,
    );
    expect_error(&d, &s, &[], "beyond the 1e15");
    // A device named as the OBJ is refused, not read forever.
    let s = d.join("dev.toml");
    std::fs::write(
        &s,
        format!("{CAMERA}[[mesh]]\nobj = \"/dev/zero\"\n{LIGHT}"),
    )
    .unwrap();
    expect_error(&d, s.to_str().unwrap(), &[], "not a regular file");
}

#[test]
fn a_terminated_render_writes_its_iterations_and_says_so() {
    let d = tmpdir("signal");
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/paper_cornell.toml");
    let (exr, json) = (d.join("t.exr"), d.join("t.json"));
    let child = bdpm()
        .args([
            "render",
            scene,
            "--width",
            "32",
            "--height",
            "32",
            "--nf",
            "20000",
            "--nb",
            "8",
            "--seconds",
            "60",
            "-q",
            "--out",
        ])
        .arg(&exr)
        .arg("--summary")
        .arg(&json)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let pid = child.id().to_string();
    assert!(Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap()
        .success());
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(143), "{err}");
    assert!(err.contains("interrupted by SIGTERM"), "{err}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["interrupted"], serde_json::Value::Bool(true));
    assert!(v["iterations"].as_u64().unwrap() >= 1);
    assert!(exr.exists());
}

#[test]
fn duplicate_faces_huge_powers_and_ambiguous_radii() {
    let d = tmpdir("faces");
    // 20000 copies of one face: dropped (with a warning) before the BVH, so the build is fast.
    let mut obj = String::from("v 0 0 0\nv 1 0 0\nv 1 0 1\nv 0 0 1\nv 0 0 0\n");
    for _ in 0..20000 {
        obj.push_str("f 1 2 3\n");
    }
    obj.push_str("f 1 3 4\nf 1 5 2\n");
    let s = scene_with(&d, "dups", obj.as_bytes(), None);
    let o = quick(&s, &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("1 face(s) of zero area and 19999 duplicate face(s)"),
        "{err}"
    );
    // Powers the accumulators cannot square.
    let s = d.join("bright.toml");
    std::fs::write(d.join("q.obj"), GOOD_OBJ).unwrap();
    std::fs::write(
        &s,
        format!("{CAMERA}[[mesh]]\nobj = \"q.obj\"\n[[light]]\ntype = \"point\"\nposition = [0.2, 0.4, 0.2]\nintensity = [1e37, 1, 1]\n"),
    )
    .unwrap();
    expect_error(&d, s.to_str().unwrap(), &[], "too large");
    let s = scene_with(
        &d,
        "ke",
        format!("mtllib ke.mtl\nusemtl hot\n{GOOD_OBJ}").as_bytes(),
        Some(b"newmtl hot\nKd 0.5 0.5 0.5\nKe 1e38 1e38 1e38\n"),
    );
    expect_error(&d, &s, &[], "emission Ke");
    // radius and radius_rel both in the scene file: refused, naming both.
    let s = d.join("radii.toml");
    std::fs::write(
        &s,
        format!("{CAMERA}[[mesh]]\nobj = \"q.obj\"\n{LIGHT}[render]\nradius = 0.01\nradius_rel = 0.02\n"),
    )
    .unwrap();
    expect_error(&d, s.to_str().unwrap(), &[], "both given");
    // An NB map of the wrong size is refused from its header.
    let map = d.join("map.exr");
    write_8x8_exr(&map);
    let good = scene_with(&d, "g", GOOD_OBJ.as_bytes(), None);
    let o = quick(&good, &["--nb-map", map.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("the NB map is 8x8 but the image is 16x16"));
}

/// Rays leave a surface by its own floating-point error, not by a fraction of the scene's
/// size: the Cornell box beside a 10^6-wide ground plane renders as it does alone (an offset
/// of 1e-5 of the scene's size, 10 units here, would let every path leave the box at its
/// first bounce: a black image).
#[test]
fn a_huge_ground_plane_does_not_darken_a_small_box() {
    let d = tmpdir("huge-plane");
    let boxobj = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/cornell_gray.obj");
    std::fs::write(
        d.join("plane.obj"),
        "v -500000 -0.01 -500000\nv 500000 -0.01 -500000\nv 500000 -0.01 500000\nv -500000 -0.01 500000\nf 1 3 2\nf 1 4 3\n",
    )
    .unwrap();
    let mean = |with_plane: bool| {
        let s = d.join(format!("s{with_plane}.toml"));
        let plane = if with_plane {
            "[[mesh]]\nobj = \"plane.obj\"\n"
        } else {
            ""
        };
        std::fs::write(
            &s,
            format!("{CAMERA}[[mesh]]\nobj = \"{boxobj}\"\n{plane}{LIGHT}"),
        )
        .unwrap();
        let json = d.join(format!("s{with_plane}.json"));
        let o = bdpm()
            .args([
                "render",
                s.to_str().unwrap(),
                "--nf",
                "20000",
                "--nb",
                "4",
                "--iters",
                "8",
                "--radius",
                "0.005",
                "-q",
                "--summary",
            ])
            .arg(&json)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        v["mean_rgb"][1].as_f64().unwrap()
    };
    let (alone, beside) = (mean(false), mean(true));
    assert!(alone > 0.1, "the box alone is lit: {alone}");
    // The plane lies outside the box (below its floor): what the camera sees inside is the
    // same scene; 8 iterations of 16x16 pixels agree to a few percent.
    assert!(
        (beside / alone - 1.0).abs() < 0.1,
        "with the plane {beside}, alone {alone}"
    );
}

/// No output may be a file the run reads, under any name: the scene, its OBJ and MTL, the
/// reference, the NB map, through a symbolic or a hard link, for render, suggest and
/// converge alike. Each is refused before anything is written, and the input is intact.
#[test]
fn outputs_that_are_inputs_are_refused() {
    let d = tmpdir("inputs");
    let mtl = b"newmtl m\nKd 0.5 0.5 0.5\n";
    let obj = format!("mtllib s.mtl\nusemtl m\n{GOOD_OBJ}");
    let scene = scene_with(&d, "s", obj.as_bytes(), Some(mtl));
    let refp = d.join("ref.exr");
    let o = quick(&scene, &["--out", refp.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let map = d.join("map.exr");
    let o = bdpm()
        .args([
            "suggest",
            &scene,
            "--nf",
            "500",
            "--nb",
            "4",
            "--pilot-iters",
            "9",
            "-q",
        ])
        .args(["--nb-map-out", map.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink(&scene, d.join("link.json")).unwrap();
        std::fs::hard_link(d.join("s.obj"), d.join("hard.json")).unwrap();
    }
    let (s, r, m) = (
        scene.as_str(),
        refp.to_str().unwrap(),
        map.to_str().unwrap(),
    );
    let obj_p = d.join("s.obj");
    let mtl_p = d.join("s.mtl");
    let link = d.join("link.json");
    let hard = d.join("hard.json");
    let (o_s, l_s, h_s, mtl_s) = (
        obj_p.to_str().unwrap(),
        link.to_str().unwrap(),
        hard.to_str().unwrap(),
        mtl_p.to_str().unwrap(),
    );
    let mut cases: Vec<Vec<&str>> = vec![
        vec!["render", s, "--summary", s],
        vec!["render", s, "--summary", o_s],
        vec!["render", s, "--summary", mtl_s],
        vec!["render", s, "--out", r, "--reference", r],
        vec!["render", s, "--summary", r, "--reference", r],
        vec!["render", s, "--out", m, "--nb-map", m],
        vec!["suggest", s, "--summary", s],
        vec!["suggest", s, "--nb-map-out", r, "--reference", r],
        vec!["converge", s, "--csv", r, "--reference", r],
        vec!["converge", s, "--csv", s, "--reference", r],
    ];
    if cfg!(unix) {
        cases.push(vec!["render", s, "--summary", l_s]);
        cases.push(vec!["render", s, "--summary", h_s]);
    }
    let before: Vec<Vec<u8>> = [s, o_s, mtl_s, r, m]
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    for c in &cases {
        let mut cmd = bdpm();
        cmd.args(c);
        match c[0] {
            "render" => cmd.args(["--iters", "1", "--nf", "500", "--nb", "2", "-q"]),
            "suggest" => cmd.args(["--nf", "500", "--nb", "4", "--pilot-iters", "9", "-q"]),
            _ => cmd.args(["--seconds", "0.5", "-q"]),
        };
        let o = cmd.output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{c:?} succeeded");
        assert!(err.contains("would destroy an input"), "{c:?}: {err}");
        for (p, b) in [s, o_s, mtl_s, r, m].iter().zip(&before) {
            assert_eq!(&std::fs::read(p).unwrap(), b, "{c:?} changed {p}");
        }
    }
}

/// A bare OBJ opens as a scene: the camera framed on it from the side its surfaces face (an
/// open box through its opening), its emissive materials as lights or a point light at the
/// camera, and what was assumed said on stderr.
#[test]
fn a_bare_obj_renders_and_says_what_was_assumed() {
    let d = tmpdir("bare-obj");
    for (obj, light) in [
        ("caustics.obj", "its emissive materials are the lights"),
        ("cornell_gray.obj", "a point light at the camera"),
    ] {
        let json = d.join(format!("{obj}.json"));
        let o = bdpm()
            .arg("render")
            .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/assets/").to_string() + obj)
            .args([
                "--iters",
                "2",
                "--width",
                "32",
                "--height",
                "32",
                "--summary",
            ])
            .arg(&json)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{obj}: {err}");
        assert!(
            err.contains("no scene file") && err.contains("from -z"),
            "{obj}: {err}"
        );
        assert!(err.contains(light), "{obj}: {err}");
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let mean = v["mean_rgb"][1].as_f64().unwrap();
        assert!(mean > 0.01, "{obj}: the image is dark ({mean})");
    }
    // A lone ground quad, its face turned down: seen from below, lit by the headlight.
    std::fs::write(d.join("ground.obj"), GOOD_OBJ).unwrap();
    let json = d.join("ground.json");
    let o = bdpm()
        .arg("render")
        .arg(d.join("ground.obj"))
        .args([
            "--iters",
            "2",
            "--width",
            "16",
            "--height",
            "16",
            "--summary",
        ])
        .arg(&json)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success() && err.contains("from -y"), "{err}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(v["mean_rgb"][1].as_f64().unwrap() > 0.01, "{v}");
}
