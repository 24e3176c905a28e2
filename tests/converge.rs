//! `bdpm converge`: its curves against a reference, a method per radius, and its refusals.

#[path = "common/cli.rs"]
#[allow(dead_code)]
mod cli_common;

use cli_common::*;

/// `converge`: every method's curve in the CSV, sampled at growing times up to the budget,
/// the error of BDPM falling as it renders, a PNG of the given size; and without a
/// reference, a clear error and no file.
#[test]
fn converge_charts_every_method_against_a_reference() {
    let d = tmpdir("converge");
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/tiny.toml");
    let reference = d.join("ref.exr");
    let o = bdpm()
        .args(["render", scene, "--iters", "200", "--nf", "10000", "-q"])
        .args(["--out", reference.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (csv, png) = (d.join("c.csv"), d.join("c.png"));
    // converge on the tiny scene for 0.4 s a method against the reference.
    let converge = || {
        let mut c = bdpm();
        c.args([
            "converge",
            scene,
            "--seconds",
            "0.4",
            "--pilot-iters",
            "9",
            "-q",
        ])
        .args(["--reference", reference.to_str().unwrap()]);
        c
    };
    let o = converge()
        .args([
            "--csv",
            csv.to_str().unwrap(),
            "--plot",
            png.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("method,seconds,iterations,rel_mse,variance,bias2")
    );
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    for m in ["bdpm", "bdpm-suggested", "bdpm-per-pixel", "path"] {
        let c: Vec<(f64, u64, f64)> = rows
            .iter()
            .filter(|r| r[0] == m)
            .map(|r| {
                (
                    r[1].parse().unwrap(),
                    r[2].parse().unwrap(),
                    r[3].parse().unwrap(),
                )
            })
            .collect();
        assert!(c.len() >= 3, "{m}: {c:?}");
        assert!(
            c.windows(2).all(|w| w[1].0 > w[0].0 && w[1].1 > w[0].1),
            "{m}: {c:?}"
        );
        assert!(
            c.last().unwrap().0 >= 0.4,
            "{m} ends before the budget: {c:?}"
        );
        if m.starts_with("bdpm-") {
            // The suggested methods continue the pilot: its 9 iterations are in their first
            // point, which is of the kept image's rel MSE alone (no measured variance).
            assert!(c[0].1 > 9, "{m}: {c:?}");
            let first = rows.iter().find(|r| r[0] == m).unwrap();
            assert_eq!(
                (first[4].as_str(), first[5].as_str()),
                ("NaN", "NaN"),
                "{first:?}"
            );
        }
        if m == "bdpm" {
            // Variance falls as 1/time: over 10x the time the error must fall (the bias
            // of this radius is far below the first sample's noise).
            let (first, last) = (c[0], *c.last().unwrap());
            assert!(last.0 > 10.0 * first.0, "{c:?}");
            assert!(
                last.2 < 0.5 * first.2,
                "{m}: error {} -> {}",
                first.2,
                last.2
            );
        }
    }
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&png).unwrap()));
    let info = dec.read_info().unwrap().info().clone();
    assert_eq!((info.width, info.height), (720, 480));
    // No reference: refused before anything renders, nothing written.
    let csv2 = d.join("none.csv");
    let o = bdpm()
        .args(["converge", scene, "--seconds", "0.2"])
        .args(["--csv", csv2.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("converge needs --reference"));
    assert!(!csv2.exists());
    // A list of radii: one method per radius, and bias^2 grows with the radius (here 16x
    // apart: the larger radius's bias^2 stands above the smaller's at the last sample).
    let csv3 = d.join("radii.csv");
    let o = converge()
        .args(["--radius-rel", "0.004,0.064"])
        .args(["--csv", csv3.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&csv3).unwrap();
    let last = |m: &str| -> Vec<f64> {
        let row = text.lines().rfind(|l| l.starts_with(&format!("{m},")));
        let row = row.unwrap_or_else(|| panic!("no {m} in {text}"));
        row.split(',').skip(1).map(|x| x.parse().unwrap()).collect()
    };
    let (small, large) = (last("bdpm-r0.004"), last("bdpm-r0.064"));
    assert!(
        large[4] > small[4],
        "bias^2 {} at r0.064, {} at r0.004",
        large[4],
        small[4]
    );
    assert!(
        !text.contains("\nbdpm,"),
        "no method at the scene's radius: {text}"
    );
    // render takes one radius.
    let o = bdpm()
        .args([
            "render",
            scene,
            "--iters",
            "1",
            "-q",
            "--radius-rel",
            "0.01,0.02",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("converge takes a list"));
    let _ = std::fs::remove_dir_all(&d);
}
