//! `suggest --budget`: the radius chosen through the command line, its JSON, the render after
//! it, and its refusals (the decision itself: analysis/radius/tests.rs and tests/bias.rs).

#[path = "common/cli.rs"]
#[allow(dead_code)]
mod cli_common;

use cli_common::*;

/// `suggest --budget`: a point per radius (the scene's and each of --radii, in order), the
/// choice among them and the final triple agree with each other; bad budgets and radii are
/// refused with their flag and value.
#[test]
fn suggest_budget_decides_the_radius() {
    let d = tmpdir("budget");
    let sj = d.join("s.json");
    let o = bdpm()
        .args(["suggest", "embedded:paper_cornell", "--width", "32"])
        .args([
            "--height", "32", "--nf", "20000", "--nb", "4", "--rounds", "1",
        ])
        .args(["--pilot-iters", "18", "--budget", "4", "--radii", "2,0.5"])
        .arg("--summary")
        .arg(&sj)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("radius for a budget of 4"), "{out}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&sj).unwrap()).unwrap();
    let dec = &v["radius_decision"];
    let f: Vec<f64> = dec["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["factor"].as_f64().unwrap())
        .collect();
    assert_eq!(f, [0.5, 1.0, 2.0], "{dec}");
    assert_eq!(dec["base"], 1);
    let chosen = &dec["points"][dec["chosen"].as_u64().unwrap() as usize];
    assert_eq!(v["final_radius"], chosen["radius"], "{dec}");
    assert_eq!(v["suggestion"]["radius"], chosen["radius"], "{dec}");
    let scene_r = dec["points"][1]["radius"].as_f64().unwrap();
    for p in dec["points"].as_array().unwrap() {
        let want = scene_r * p["factor"].as_f64().unwrap();
        assert!(
            (p["radius"].as_f64().unwrap() - want).abs() < 1e-6 * want,
            "{p}"
        );
        // The error after the budget is its two parts.
        let (e, var) = (
            p["error_at_budget"].as_f64().unwrap(),
            p["variance_at_budget"].as_f64().unwrap(),
        );
        let b = p["bias2"]["value"].as_f64().unwrap_or(0.0).max(0.0);
        assert!((e - var - b).abs() <= 1e-9 * e, "{p}");
    }
    if dec["recommended"].as_bool().unwrap() {
        assert!(dec["guaranteed_gain"].as_f64().unwrap() >= 1.1, "{dec}");
        assert_eq!(
            (&v["final_nf"], &v["final_nb"]),
            (&chosen["nf"], &chosen["nb"])
        );
    } else {
        assert_eq!(dec["chosen"], 1);
    }
    // With a render after it: the radius pilots run 5% of the budget each (more than
    // --pilot-iters here), and the render continues the pilot of the radius it renders at.
    let (tj, exr) = (d.join("t.json"), d.join("t.exr"));
    let o = bdpm()
        .args(["suggest", "embedded:paper_cornell", "--width", "32"])
        .args([
            "--height", "32", "--nf", "20000", "--nb", "4", "--rounds", "1",
        ])
        .args([
            "--pilot-iters",
            "18",
            "--budget",
            "8",
            "--radii",
            "2,0.5",
            "-q",
        ])
        .args(["--then-render", "0.3", "--out"])
        .arg(&exr)
        .arg("--summary")
        .arg(&tj)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let t: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&tj).unwrap()).unwrap();
    let kept = t["then_render"]["mixture"]["pilot_iterations"]
        .as_u64()
        .unwrap();
    assert!(kept > 18 && exr.exists(), "{}", t["then_render"]);
    for (args, words) in [
        (
            &["--radii", "2,2", "--budget", "4"][..],
            "--radii: 2 is given twice",
        ),
        (
            &["--budget", "0"][..],
            "--budget must be a positive finite number (got 0)",
        ),
        (
            &["--target-error", "-1"][..],
            "--target-error must be a positive finite number (got -1)",
        ),
        (&["--budget", "4", "--radii", "1"][..], "not be 1 (got 1)"),
        (&["--budget", "4", "--radii", "32"][..], "[1/16, 16]"),
    ] {
        let o = bdpm()
            .args(["suggest", "embedded:paper_cornell"])
            .args(args)
            .output()
            .unwrap();
        assert!(!o.status.success(), "{args:?}");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains(words), "{args:?}: {e}");
    }
}
