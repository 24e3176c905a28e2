//! The bias estimated without a reference (nested radii) against the bias measured with one,
//! on the paper's box at 64x64 and its counts NF 100000, NB 4 (docs/noise-model.md §8).
//!
//! The reference is bdpm itself at a quarter of the radius, rendered for BDPM_REF_ITERS
//! iterations (default 40000) with another seed; what the split against it measures is the bias at r less
//! that at r/4, which the estimate predicts as bias(r) (1 - 4^(-p)). Regions come from the
//! reference: the hot spot (luminance over 3x the image's median), the edges (a neighbour's
//! luminance differing by over 30%), the rest. For BDPM_SEEDS seeds (default 5), each after
//! BDPM_ITERS iterations (default 2000: at 64x64 the bias^2 of the hot spot and the edges
//! reaches the variance after about a thousand), prints per region the variance, the bias^2
//! measured against the reference, the estimate and their ratio (of the biases, not their
//! squares), and counts the ratios within [0.6, 1.6] over the hot spot and the edges, and
//! among them where bias^2 >= the variance.
//! BDPM_REF_EXR=FILE takes an independent reference instead (an unbiased one, as
//! benches/reference/mitsuba_reference.py renders: the estimate is then compared as it is);
//! its regions are then read from FILE's `_regions.pgm` beside it where there is one (the
//! committed masks of benches/reference/paper_box_64.exr, written by BDPM_WRITE_REGIONS=PGM).
//! `cargo bench --bench bias`

#[path = "../tests/common/mod.rs"]
mod common;
use bdpm::analysis::bias::error_estimate;
use bdpm::analysis::reference::{reference_error, Reference};
use bdpm::render::{Integrator, Renderer};
use common::{paper_scene, settings};
use std::time::Instant;

fn main() {
    let env = |k: &str, d: u64| {
        std::env::var(k)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(d)
    };
    let (ref_iters, seeds, iters) = (
        env("BDPM_REF_ITERS", 40000),
        env("BDPM_SEEDS", 5),
        env("BDPM_ITERS", 2000),
    );
    let res = 64;
    let scene = paper_scene(res, res);
    let radius = 0.008333 * scene.size();
    let external = std::env::var("BDPM_REF_EXR").ok();
    let rf = match &external {
        Some(path) => {
            println!("reference: {path}");
            bdpm::analysis::reference::load_reference(std::path::Path::new(path), res, res).unwrap()
        }
        None => {
            let mut s = settings(100_000, 4, radius / 4.0, Integrator::Bdpm);
            s.seed = 1000;
            let mut reference = Renderer::new(scene.clone(), s).unwrap();
            let t = Instant::now();
            for _ in 0..ref_iters {
                reference.iterate();
            }
            println!(
                "reference: radius r/4, {} iterations in {:.0} s",
                reference.iterations_run(),
                t.elapsed().as_secs_f64()
            );
            Reference::from_run(&reference.accum, res, res)
        }
    };
    // The regions, from the reference's luminance, or from the committed masks where the
    // reference has them (REF with .exr replaced by _regions.pgm: 2 hot spot, 1 edges, 0 the
    // rest). BDPM_WRITE_REGIONS=FILE writes the regions computed and stops.
    let y = &rf.y;
    let mut sorted = y.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let w = res as usize;
    let mut label: Vec<u8> = (0..y.len())
        .map(|p| {
            let (x0, y0) = (p % w, p / w);
            let step = [(0, 1), (2, 1), (1, 0), (1, 2)].iter().any(|&(dx, dy)| {
                let (x, yy) = ((x0 + dx).wrapping_sub(1), (y0 + dy).wrapping_sub(1));
                x < w && yy < w && (y[yy * w + x] / y[p] - 1.0).abs() > 0.3
            });
            if y[p] > 3.0 * median {
                2
            } else if y[p] > 0.0 && step {
                1
            } else {
                0
            }
        })
        .collect();
    if let Ok(out) = std::env::var("BDPM_WRITE_REGIONS") {
        let mut t = format!("P2\n# regions: 2 hot spot, 1 edges, 0 the rest\n{res} {res}\n2\n");
        for row in label.chunks(w) {
            let r: Vec<String> = row.iter().map(|v| v.to_string()).collect();
            t += &(r.join(" ") + "\n");
        }
        std::fs::write(&out, t).unwrap();
        println!("wrote {out}");
        return;
    }
    if let Some(masks) = external
        .as_ref()
        .map(|p| p.replace(".exr", "_regions.pgm"))
        .filter(|m| std::path::Path::new(m).exists())
    {
        let text = std::fs::read_to_string(&masks).unwrap();
        let nums: Vec<u8> = text
            .lines()
            .filter(|l| !l.starts_with('#'))
            .flat_map(|l| l.split_whitespace())
            .skip(4)
            .map(|v| v.parse().unwrap())
            .collect();
        assert_eq!(nums.len(), y.len(), "{masks}: not {res}x{res}");
        println!("regions: {masks}");
        label = nums;
    }
    let hot: Vec<usize> = (0..y.len()).filter(|&p| label[p] == 2).collect();
    let edge: Vec<usize> = (0..y.len()).filter(|&p| label[p] == 1).collect();
    let rest: Vec<usize> = (0..y.len()).filter(|&p| label[p] == 0).collect();
    let regions = [
        ("hot spot", hot),
        ("edges", edge),
        ("rest", rest),
        ("image", (0..y.len()).collect()),
    ];
    let (mut within, mut dominated) = (0, 0);
    let (mut within_all, mut all) = (0, 0);
    for seed in 1..=seeds {
        let mut s = settings(100_000, 4, radius, Integrator::Bdpm);
        s.seed = seed;
        let mut r = Renderer::new(scene.clone(), s).unwrap();
        for _ in 0..iters {
            r.iterate();
        }
        for (name, idx) in &regions {
            let e = error_estimate(&r.accum, res, res, idx.iter().copied()).unwrap();
            let m = reference_error(&r.accum, idx.iter().copied(), &rf, false).unwrap();
            let (b, p) = (e.bias2.value.unwrap(), e.p.value.unwrap_or(2.0));
            // Against bdpm at r/4 the split measures b(r) - b(r/4).
            let predicted = if external.is_some() {
                b
            } else {
                b * (1.0 - 4f64.powf(-p)).powi(2)
            };
            let mb = m.bias2.value.unwrap();
            let ratio = (predicted / mb).sqrt();
            if *name == "hot spot" || *name == "edges" {
                all += 1;
                within_all += (0.6..=1.6).contains(&ratio) as u32;
                if mb >= e.variance.value.unwrap() {
                    dominated += 1;
                    within += (0.6..=1.6).contains(&ratio) as u32;
                }
            }
            println!(
                "seed {seed} {name:9} {:5} px: variance {:.2e}, measured bias^2 {mb:.2e} ± {:.1e} \
                 (reference's {:.1e}), estimated {b:.2e} ± {:.1e} p {p:.2} ± {:.2}{}; \
                 as measured {predicted:.2e}, bias ratio {:.2}",
                idx.len(),
                e.variance.value.unwrap(),
                m.bias2.se.unwrap_or(f64::NAN),
                m.reference_variance.unwrap_or(f64::NAN),
                e.bias2.se.unwrap_or(f64::NAN),
                e.p.se.unwrap_or(f64::NAN),
                if e.reliable { "" } else { " (lower bound)" },
                ratio,
            );
        }
    }
    println!(
        "hot spot and edges after {iters} iterations: the estimated bias within [0.6, 1.6] of the \
         measured in {within_all} of {all}; where bias^2 >= the variance, in {within} of {dominated}"
    );
}
