//! The reference pages agree with the program: docs/cli.md is the parser's own account of
//! every subcommand and flag, docs/exr.md names every channel and header attribute the EXR
//! writer emits (and nothing it does not).

use std::path::Path;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// docs/cli.md is exactly what the parser says (`BDPM_BLESS=1` writes it).
#[test]
fn cli_reference_is_the_parsers() {
    let want = bdpm::cli::markdown_reference();
    let path = Path::new(ROOT).join("docs/cli.md");
    if std::env::var_os("BDPM_BLESS").is_some() {
        std::fs::write(&path, &want).unwrap();
    }
    let have = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        have == want,
        "docs/cli.md differs from the parser: regenerate with BDPM_BLESS=1 cargo test --release --test docs"
    );
    // The page holds every subcommand and flag (a check of the generator itself).
    for flag in [
        "--nf",
        "--pilot-iters",
        "--rounds",
        "--first-iteration",
        "--csv",
        "--reference",
    ] {
        assert!(want.contains(&format!("`{flag}")), "{flag}");
    }
    for sub in ["render", "suggest", "converge", "merge", "view"] {
        assert!(want.contains(&format!("## `bdpm {sub}`")), "{sub}");
    }
}

/// The backticked names of a Markdown table's first column, under the heading `section`.
fn table_names(doc: &str, section: &str) -> Vec<String> {
    let start = doc
        .find(section)
        .unwrap_or_else(|| panic!("no section {section}"));
    let rest = &doc[start + section.len()..];
    let end = rest.find("\n## ").unwrap_or(rest.len());
    rest[..end]
        .lines()
        .filter(|l| l.starts_with("| `"))
        .flat_map(|l| {
            let first = l.split('|').nth(1).unwrap_or("");
            first
                .split('`')
                .skip(1)
                .step_by(2)
                .map(str::to_string)
                .collect::<Vec<_>>()
        })
        .collect()
}

fn sorted(mut v: Vec<String>) -> Vec<String> {
    v.sort();
    v.dedup();
    v
}

/// docs/exr.md names exactly the channels and attributes the writer emits: a snapshot with
/// a reference, a merged snapshot and an NB map, written by the binary.
#[test]
fn exr_reference_names_what_the_writer_emits() {
    let d = std::env::temp_dir().join(format!("bdpm-docs-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let bin = env!("CARGO_BIN_EXE_bdpm");
    let run = |args: &[&str]| {
        let o = std::process::Command::new(bin).args(args).output().unwrap();
        assert!(
            o.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    };
    let p = |n: &str| d.join(n).to_str().unwrap().to_string();
    let small = ["--width", "16", "--height", "16", "-q"];
    let with = |extra: &[&str]| -> Vec<String> {
        let mut v: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
        v.extend(small.iter().map(|s| s.to_string()));
        v
    };
    let a = with(&[
        "render",
        "embedded:default",
        "--iters",
        "2",
        "--out",
        &p("a.exr"),
    ]);
    run(&as_args(&a));
    let b = with(&[
        "render",
        "embedded:default",
        "--iters",
        "2",
        "--seed",
        "5",
        "--out",
        &p("b.exr"),
        "--reference",
        &p("a.exr"),
    ]);
    run(&as_args(&b));
    for (k, first) in [("s0.exr", "0"), ("s1.exr", "2")] {
        let s = with(&[
            "render",
            "embedded:default",
            "--iters",
            "2",
            "--first-iteration",
            first,
            "--out",
            &p(k),
        ]);
        run(&as_args(&s));
    }
    run(&[
        "merge",
        &p("s0.exr"),
        &p("s1.exr"),
        "--out",
        &p("m.exr"),
        "-q",
    ]);
    let m = with(&[
        "suggest",
        "embedded:default",
        "--nf",
        "2000",
        "--nb",
        "4",
        "--pilot-iters",
        "9",
        "--rounds",
        "1",
        "--nb-map-out",
        &p("map.exr"),
        "--then-render",
        "0.01",
        "--out",
        &p("mix.exr"),
    ]);
    run(&as_args(&m));
    let read = |n: &str| bdpm::output::exr::read_exr(&d.join(n)).unwrap();
    let (a, b, merged, map) = (read("a.exr"), read("b.exr"), read("m.exr"), read("map.exr"));
    let mix = read("mix.exr");
    let doc = std::fs::read_to_string(Path::new(ROOT).join("docs/exr.md")).unwrap();
    let channels = |e: &[&bdpm::output::exr::ExrContents]| {
        sorted(
            e.iter()
                .flat_map(|x| x.channels.iter().map(|c| c.0.clone()))
                .collect(),
        )
    };
    assert_eq!(
        sorted(table_names(&doc, "## Snapshot channels")),
        channels(&[&a, &b, &merged, &mix]),
        "snapshot channels"
    );
    assert_eq!(
        sorted(table_names(&doc, "## NB map")),
        channels(&[&map]),
        "NB map channels"
    );
    let attrs = sorted(
        [&a, &b, &merged, &mix]
            .iter()
            .flat_map(|x| x.attributes.iter().map(|c| c.0.clone()))
            .collect(),
    );
    assert_eq!(
        sorted(table_names(&doc, "## Snapshot header attributes")),
        attrs,
        "snapshot attributes"
    );
    std::fs::remove_dir_all(&d).ok();
}

fn as_args(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}
