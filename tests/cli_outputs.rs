//! The binary's outputs: EXR round trip and the same image at any thread count, the error
//! against a reference, suggest's map, the memory estimate and shards (converge:
//! tests/converge.rs).

#[path = "common/cli.rs"]
#[allow(dead_code)]
mod cli_common;

use cli_common::*;
use std::path::{Path, PathBuf};

#[test]
fn exr_round_trip_and_determinism_across_thread_counts() {
    let d = tmpdir("exr");
    let started = std::time::Instant::now();
    let a = render_to(&d, "one.exr", "1", &[]);
    let wall = started.elapsed().as_secs_f64();
    let b = render_to(&d, "two.exr", "2", &[]);
    let z = render_to(&d, "zip.exr", "1", &["--compression", "zip"]);
    let u = render_to(&d, "rle.exr", "1", &["--compression", "rle"]);
    // Uncompressed (the default) is the largest of the three, ZIP the smallest.
    let size = |p: &PathBuf| std::fs::metadata(p).unwrap().len();
    assert!(
        size(&a) > size(&u) && size(&u) > size(&z),
        "none {} RLE {} ZIP {}",
        size(&a),
        size(&u),
        size(&z)
    );
    let e = bdpm::output::exr::read_exr(&a).unwrap();
    let (w, h, ca, attrs) = (e.width, e.height, e.channels, e.attributes);
    assert_eq!((w, h), (24, 20));
    let names: Vec<&str> = ca.iter().map(|c| c.0.as_str()).collect();
    for want in [
        "R",
        "G",
        "B",
        "count.nb",
        "count.iterations",
        "raw.L",
        "raw.Cm",
        "raw.B",
        "raw.F",
        "raw.L2",
        "terms.interaction",
        "terms.camera",
        "terms.light",
        "sigma.predicted",
        "sigma.measured",
    ] {
        assert!(
            names.contains(&want),
            "channel {want} missing from {names:?}"
        );
    }
    for key in [
        "nf",
        "nb",
        "radius",
        "diffuse_depth",
        "iterations",
        "seed",
        "seconds",
        "scene",
        "bdpm_version",
    ] {
        assert!(
            attrs.iter().any(|(k, _)| k == key),
            "attribute {key} missing"
        );
    }
    let get = |c: &[(String, Vec<f32>)], n: &str| c.iter().find(|x| x.0 == n).unwrap().1.clone();
    assert!(get(&ca, "count.nb").iter().all(|&x| x == 3.0));
    assert!(get(&ca, "R").iter().any(|&x| x > 0.0));
    // The image's mean in the file equals the summary's mean_rgb.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.with_extension("json")).unwrap()).unwrap();
    let r = get(&ca, "R");
    let mean = r.iter().map(|&x| x as f64).sum::<f64>() / r.len() as f64;
    assert!((mean - summary["mean_rgb"][0].as_f64().unwrap()).abs() < 1e-5 * mean.max(1.0));
    for key in ["seconds_per_iteration", "counts_per_iteration", "roi_stats"] {
        assert!(summary.get(key).is_some(), "summary lacks {key}");
    }
    // The time outside the iterations, by phase: each measured, and with the iterations
    // no more than the whole process took.
    let mut total = summary["seconds"].as_f64().unwrap();
    for phase in ["setup", "statistics", "suggestion", "outputs"] {
        let t = summary["outside"][phase].as_f64();
        assert!(t.is_some_and(|t| t >= 0.0), "outside.{phase}: {t:?}");
        total += t.unwrap_or(0.0);
    }
    assert!(total <= wall, "phases {total} s, process {wall} s");
    // The region statistics (passes over fixed chunks of pixels, in parallel) are the same
    // at 1 and 2 threads, to the last digit. (The suggestion is not: it rests on the timing
    // measured at each thread count.)
    let summary_two: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(b.with_extension("json")).unwrap()).unwrap();
    assert!(summary["roi_stats"]["term_camera"]["se"].is_f64());
    assert_eq!(summary["roi_stats"], summary_two["roi_stats"]);
    // Same seed, 1 vs 2 threads, none vs ZIP vs RLE (all lossless): bit for bit.
    for (other, what) in [
        (&b, "1 and 2 threads"),
        (&z, "no compression and ZIP"),
        (&u, "no compression and RLE"),
    ] {
        let cb = bdpm::output::exr::read_exr(other).unwrap().channels;
        assert_eq!(ca.len(), cb.len());
        for (x, y) in ca.iter().zip(cb.iter()) {
            assert_eq!(x.0, y.0);
            let same =
                x.1.iter()
                    .zip(&y.1)
                    .all(|(p, q)| p.to_bits() == q.to_bits());
            assert!(same, "channel {} differs between {what}", x.0);
        }
    }
}

/// The error against a reference through the command line: the JSON's parts, suggest's
/// pilot, the bias layer, and clear errors for references that do not fit.
#[test]
fn the_error_against_a_reference() {
    let d = tmpdir("reference");
    let good = scene_with(&d, "g", GOOD_OBJ.as_bytes(), None);
    // A bdpm EXR of the same scene as the reference: its own noise is known and taken out.
    let refp = d.join("ref.exr");
    let o = quick(&good, &["--out", refp.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let json = d.join("e.json");
    let o = quick(
        &good,
        &[
            "--reference",
            refp.to_str().unwrap(),
            "--summary",
            json.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let e = &v["reference"];
    for k in ["rel_mse", "variance", "bias2"] {
        assert!(e[k]["value"].is_number(), "{k}: {e}");
    }
    assert!(
        e["reference_variance"].is_number(),
        "a bdpm reference carries its variance"
    );
    // suggest measures its pilot against the reference and says which part counts change.
    let sj = d.join("s.json");
    let o = bdpm()
        .args([
            "suggest",
            &good,
            "--nf",
            "2000",
            "--nb",
            "2",
            "--pilot-iters",
            "9",
        ])
        .args(["--reference", refp.to_str().unwrap(), "--summary"])
        .arg(&sj)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    // Its counts change every iteration: the measured variance restarts each time, so the
    // split claims neither a variance nor a bias (only the error itself).
    assert!(
        out.contains("the pilot's variance is not measured"),
        "{out}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&sj).unwrap()).unwrap();
    assert!(v["reference"]["rel_mse"]["value"].is_number(), "{v}");
    assert!(v["reference"]["bias2"]["value"].is_null(), "{v}");
    // With --out, the EXR carries the signed per-pixel bias layer.
    let out = d.join("with-ref.exr");
    let o = quick(
        &good,
        &[
            "--reference",
            refp.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let chans = bdpm::output::exr::read_exr(&out).unwrap().channels;
    assert!(chans.iter().any(|c| c.0 == "error.bias"));
    // The memory estimate counts this many output channels at most.
    assert!(
        chans.len() as u64 <= bdpm::render::OUTPUT_CHANNELS,
        "{}",
        chans.len()
    );
    // A reference of another size, and one with a NaN pixel: clear errors, nothing written.
    let small = d.join("small.exr");
    write_8x8_exr(&small);
    expect_error(
        &d,
        &good,
        &["--reference", small.to_str().unwrap()],
        "the reference is 8x8 but the image is 16x16",
    );
    let nan = d.join("nan.exr");
    let mut r = vec![0.5f32; 256];
    r[17] = f32::NAN;
    bdpm::output::exr::write_channels(
        &nan,
        16,
        16,
        vec![
            ("R".into(), r),
            ("G".into(), vec![0.5; 256]),
            ("B".into(), vec![0.5; 256]),
        ],
        &[],
    )
    .unwrap();
    expect_error(
        &d,
        &good,
        &["--reference", nan.to_str().unwrap()],
        "reference pixel (1, 1)",
    );
}

/// `suggest` end to end: its JSON, its NB map, and `render --nb-map` rendering exactly that
/// map. The suggested counts stay inside the span the pilot's timing model is trusted in
/// (2x around the current counts), and the map's mean is the one the JSON reports.
#[test]
fn suggest_writes_a_map_that_render_uses() {
    let d = tmpdir("suggest-e2e");
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/tiny.toml");
    let (map, summary) = (d.join("map.exr"), d.join("s.json"));
    let o = bdpm()
        .args([
            "suggest",
            scene,
            "--nf",
            "2000",
            "--nb",
            "2",
            "--pilot-iters",
            "12",
        ])
        .args(["--per-pixel", "--nb-map-out", map.to_str().unwrap()])
        .args(["--summary", summary.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(j["pilot_iterations"], 12);
    let s = &j["suggestion"];
    let (nf, nb) = (s["nf"].as_u64().unwrap(), s["nb"].as_u64().unwrap());
    assert!((1000..=4000).contains(&nf), "NF {nf}");
    assert!((2..=4).contains(&nb), "NB {nb}");
    assert!(s["predicted_speedup"].as_f64().unwrap() > 0.0);
    let pp = &s["per_pixel"];
    let e = bdpm::output::exr::read_exr(&map).unwrap();
    assert_eq!((e.width, e.height), (32, 32));
    let m = e.channel("nb").unwrap();
    assert!(m.iter().all(|&x| x >= 1.0 && x.fract() == 0.0), "{m:?}");
    let mean = m.iter().map(|&x| x as f64).sum::<f64>() / m.len() as f64;
    let want = pp["nb_mean"].as_f64().unwrap();
    assert!(
        (mean - want).abs() < 1e-6 * want,
        "map mean {mean} vs JSON {want}"
    );
    assert!(e.channel("starvation").is_some());
    // render --nb-map: the rendered NB per pixel is the map's.
    let out = d.join("r.exr");
    let o = bdpm()
        .args([
            "render",
            scene,
            "--iters",
            "2",
            "--nf",
            &pp["nf"].to_string(),
        ])
        .args([
            "--nb-map",
            map.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = bdpm::output::exr::read_exr(&out).unwrap();
    assert_eq!(r.channel("count.nb").unwrap(), m);
    let _ = std::fs::remove_dir_all(&d);
}

/// The memory a run reports against what it held: the estimate from what the renderer
/// holds after its iterations within 25% of the measured peak resident memory, for a run
/// dominated by the pixels' accumulators, one by a pixel's camera paths (NB = 2^20) and one
/// by the photons; the estimate made before the run (the one the limit checks) too, on this
/// scene of even photon density. Linux only (the peak comes from /proc).
#[test]
fn the_memory_estimate_covers_what_the_run_holds() {
    if !Path::new("/proc/self/status").exists() {
        return;
    }
    let d = tmpdir("memory");
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/tiny.toml");
    let summary = d.join("s.json");
    // The fourth: an NB map that puts NB = 1 beside NB = 2, so that every block plane holds
    // each pixel's own counts (384 of 1480 bytes a pixel over 16 iterations, more than the
    // tolerance).
    let map = d.join("map.exr");
    let nb: Vec<f32> = (0..256 * 256).map(|p| 1.0 + (p % 2) as f32).collect();
    bdpm::output::exr::write_channels(&map, 256, 256, vec![("nb".into(), nb)], &[]).unwrap();
    let map = map.to_str().unwrap();
    let size = |w: &'static str, nf: &'static str| ["--width", w, "--height", w, "--nf", nf];
    for (args, nb, iters) in [
        (size("256", "1000"), ["--nb", "1"], "2"),
        (size("1", "1000"), ["--nb", "1048576"], "2"),
        (size("64", "2000000"), ["--nb", "1"], "2"),
        (size("256", "1000"), ["--nb-map", map], "16"),
    ] {
        let o = bdpm()
            .args(["render", scene, "--iters", iters, "--threads", "2"])
            .args(args)
            .args(nb)
            .args(["--out", d.join("r.exr").to_str().unwrap()])
            .args(["--summary", summary.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let j: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
        let m = &j["memory"];
        let peak = m["peak_rss_bytes"].as_f64().unwrap();
        for k in ["estimate_bytes", "estimate_before_bytes"] {
            let e = m[k].as_f64().unwrap();
            assert!(
                (e - peak).abs() <= 0.25 * peak,
                "{args:?} {nb:?}: {k} {e:.3e} against a peak of {peak:.3e} bytes"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn shards_merge_into_the_long_run() {
    let d = tmpdir("shards");
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/paper_cornell.toml");
    let shard = |name: &str, first: &str, iters: &str, threads: &str, extra: &[&str]| {
        let out = d.join(name);
        let o = bdpm()
            .args([
                "render", scene, "--width", "24", "--height", "20", "--nf", "5000",
            ])
            .args(["--nb", "3", "--seed", "7", "-q", "--threads", threads])
            .args(["--first-iteration", first, "--iters", iters])
            .args(extra)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert!(bdpm::output::shard::state_path(&out).is_file());
        out
    };
    // Iterations 0-7 in one run; 0-3 and 4-7 as shards on different thread counts.
    let full = shard("full.exr", "0", "8", "2", &[]);
    let a = shard("a.exr", "0", "4", "2", &[]);
    let b = shard("b.exr", "4", "4", "1", &[]);
    let m = d.join("m.exr");
    let o = bdpm()
        .arg("merge")
        .args([&a, &b])
        .arg("--out")
        .arg(&m)
        .arg("--summary")
        .arg(d.join("m.json"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let state = |p: &Path| {
        bdpm::output::shard::open_state(p)
            .unwrap()
            .read_all()
            .unwrap()
    };
    let (sf, sm) = (state(&full), state(&m));
    // Each block holds iterations of one shard only (block = iteration mod 16), so the blocks
    // and the tail lists are the long run's bit for bit. The running totals and the RGB sums
    // add the shards' totals, a different order of additions: equal within f64 rounding.
    for (p, (x, y)) in sf.iter().zip(sm.iter()).enumerate() {
        let (x, y) = (x.record(), y.record());
        assert_eq!(x.blocks, y.blocks, "pixel {p}: blocks differ");
        assert_eq!(x.tails, y.tails, "pixel {p}: tails differ");
        for (u, v) in x
            .total
            .x
            .iter()
            .chain(&x.rgb)
            .zip(y.total.x.iter().chain(&y.rgb))
        {
            assert!(
                (u - v).abs() <= 1e-13 * u.abs().max(v.abs()),
                "pixel {p}: {u} vs {v}"
            );
        }
        assert_eq!(x.total.n, y.total.n);
    }
    // The EXRs: f32 values rounded from those sums, so equal within an ulp or two (the
    // derived layers round twice). On this render they are equal bit for bit.
    let (ef, em) = (
        bdpm::output::exr::read_exr(&full).unwrap(),
        bdpm::output::exr::read_exr(&m).unwrap(),
    );
    assert_eq!(ef.channels.len(), em.channels.len());
    for ((n1, c1), (n2, c2)) in ef.channels.iter().zip(&em.channels) {
        assert_eq!(n1, n2);
        for (k, (u, v)) in c1.iter().zip(c2).enumerate() {
            let ulps = (u.to_bits() as i64 - v.to_bits() as i64).abs();
            assert!(
                ulps <= 2 || (u.is_nan() && v.is_nan()),
                "channel {n1}, pixel {k}: {u} (one run) vs {v} (merged)"
            );
        }
    }
    let attr = |e: &bdpm::output::exr::ExrContents, k: &str| {
        e.attributes.iter().find(|a| a.0 == k).map(|a| a.1.clone())
    };
    assert_eq!(attr(&em, "iterations"), attr(&ef, "iterations"));
    assert_eq!(attr(&em, "iteration_ranges").as_deref(), Some("0-7"));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("m.json")).unwrap()).unwrap();
    assert_eq!(summary["iteration_count"], 8);
    // Refused, each with its reason, and nothing written.
    let c = shard("c.exr", "4", "4", "2", &["--radius", "0.05"]);
    let every = shard("every.exr", "4", "4", "2", &["--components", "every"]);
    let x = d.join("x.exr");
    for (inputs, want) in [
        (vec![&a, &a], "given twice"),
        (vec![&a, &full], "both hold 0-3"),
        (vec![&a, &c], "radius 0.05 differs"),
        (vec![&a, &every], "components every differs from thinned"),
        (vec![&a, &d.join("none.exr")], "no such file"),
        (vec![&a, &d.join("m.json")], "no state file beside it"),
    ] {
        let o = bdpm()
            .arg("merge")
            .args(&inputs)
            .arg("--out")
            .arg(&x)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{inputs:?}: {err}");
        assert!(err.contains(want), "{inputs:?}: wanted {want:?} in {err}");
        assert!(!x.exists() && !bdpm::output::shard::state_path(&x).exists());
    }
    let o = bdpm()
        .arg("merge")
        .arg(&a)
        .arg("--out")
        .arg(&a)
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("one of the shards"));
    let o = bdpm()
        .arg("merge")
        .args([&a, &b])
        .arg("--out")
        .arg(&x)
        .arg("--summary")
        .arg(bdpm::output::shard::state_path(&x))
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("name the same file"));
    assert!(!x.exists());
    // The same scene named from another folder is the same scene (its contents decide).
    let there = d.join("there.exr");
    let o = bdpm()
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/assets"))
        .args([
            "render",
            "paper_cornell.toml",
            "--width",
            "24",
            "--height",
            "20",
        ])
        .args(["--nf", "5000", "--nb", "3", "--seed", "7", "-q"])
        .args(["--first-iteration", "8", "--iters", "2", "--out"])
        .arg(&there)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = bdpm()
        .arg("merge")
        .args([&m, &there])
        .arg("--out")
        .arg(&x)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = bdpm()
        .args([
            "render",
            scene,
            "--iters",
            "1",
            "--first-iteration",
            "3",
            "-q",
        ])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("give --out SHARD.exr"));
}

#[test]
fn a_term_whose_coefficient_vanishes_is_not_shown_as_measured() {
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/tiny.toml");
    for (args, want, unwanted) in [
        (
            ["--nb", "1", "--nf", "3000"],
            "0 at NB = 1",
            "light        sqrt((1-1/NB)(F-L^2)/NF)    0.0000",
        ),
        (
            ["--nb", "4", "--nf", "1"],
            "0 at NF = 1",
            "camera       sqrt((1-1/NF)(B-L^2)/NB)    0.0000",
        ),
    ] {
        let o = bdpm()
            .args(["render", scene, "--iters", "4"])
            .args(args)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let out = String::from_utf8_lossy(&o.stdout);
        assert!(out.contains(want) && !out.contains(unwanted), "{out}");
        assert!(
            out.contains("the prediction is the measured variance itself"),
            "{out}"
        );
    }
}

/// `suggest --rounds`: each round starts at the counts the one before suggested, only a
/// recommended step at the edge of the trusted box goes on, and the final counts are the
/// last round's suggestion when recommended, its own counts otherwise.
#[test]
fn suggest_rounds_chain() {
    let d = tmpdir("rounds");
    let sj = d.join("s.json");
    let o = bdpm()
        .args([
            "suggest",
            "embedded:paper_cornell",
            "--width",
            "64",
            "--height",
            "64",
        ])
        .args(["--nf", "100000", "--nb", "4", "--rounds", "3", "-q"])
        .arg("--summary")
        .arg(&sj)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&sj).unwrap()).unwrap();
    let rounds = v["rounds"].as_array().unwrap();
    assert!(!rounds.is_empty() && rounds.len() <= 3, "{v}");
    assert_eq!(rounds[0]["nf"], 100000);
    for k in 1..rounds.len() {
        let (p, r) = (&rounds[k - 1], &rounds[k]);
        assert_eq!(r["nf"], p["suggested_nf"], "{rounds:?}");
        assert_eq!(r["nb"], p["suggested_nb"], "{rounds:?}");
        assert!(p["recommended"].as_bool().unwrap() && p["at_trust_edge"].as_bool().unwrap());
    }
    let last = rounds.last().unwrap();
    let (nf, nb) = if last["recommended"].as_bool().unwrap() {
        (&last["suggested_nf"], &last["suggested_nb"])
    } else {
        (&last["nf"], &last["nb"])
    };
    assert_eq!((&v["final_nf"], &v["final_nb"]), (nf, nb));
    // The paper's counts are far from this size's optimum: the first step is taken (README,
    // "What bdpm decides under a heavy tail").
    assert!(rounds[0]["recommended"].as_bool().unwrap(), "{rounds:?}");
    let o = bdpm()
        .args(["suggest", "embedded:paper_cornell", "--rounds", "0"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--rounds must be at least 1"));
}
