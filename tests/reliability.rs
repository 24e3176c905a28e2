//! How sure the noise estimates are: coverage of the region statistics' error bars on a
//! tame scene, the tail diagnosis on the paper's hot spot, and suggestions that say when
//! they cannot be trusted.

mod common;
use bdpm::analysis::timing::TimingModel;
use bdpm::noise::jackknife::coverage_of_two_se;
use bdpm::noise::{Est, RegionStats};
use bdpm::render::{Integrator, Renderer};
use bdpm::scene::Scene;
use common::*;
use std::sync::Arc;

/// The paper's box with the point light 10 cm under the ceiling (tame) or at the paper's
/// 6 mm (the hot spot).
fn scene(hot: bool, res: u32) -> Arc<Scene> {
    if hot {
        return paper_scene(res, res);
    }
    let mut s = bdpm::scene::load_scene(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/paper_low_light.toml"
    )))
    .unwrap();
    s.camera = s.camera.with_resolution(res, res);
    Arc::new(s)
}

fn render(scene: &Arc<Scene>, nf: u64, nb: u32, seed: u64, iters: usize) -> Renderer {
    let radius = 0.008333 * scene.size();
    let mut s = settings(nf, nb, radius, Integrator::Bdpm);
    s.seed = seed;
    let mut r = Renderer::new(scene.clone(), s).unwrap();
    for _ in 0..iters {
        r.iterate();
    }
    r
}

fn fields(s: &RegionStats) -> [(&'static str, Est); 5] {
    [
        ("L", s.l),
        ("interaction", s.term_interaction),
        ("camera", s.term_camera),
        ("light", s.term_light),
        ("sigma predicted", s.sigma_predicted),
    ]
}

/// K = 100 renders of 16 iterations (16 blocks of one iteration: 15 degrees of freedom);
/// value +- 2 se must cover the value of a 40x longer render as often as t_15 says
/// (93.6%), within 3 binomial standard deviations for K (7.3 points). The long run's own
/// error (1/40 of a short run's variance) lowers the expected coverage by 0.3 points,
/// which the tolerance holds.
#[test]
fn error_bars_cover_the_long_run_value_on_a_tame_scene() {
    const ROI: [u32; 4] = [4, 4, 28, 28];
    let sc = scene(false, 32);
    let long = render(&sc, 10_000, 4, 1, 640).region(ROI);
    let k = 100;
    let mut covered = [0usize; 5];
    let mut sums = [0.0f64; 5];
    let mut sq = [0.0f64; 5];
    let mut ses = [0.0f64; 5];
    for run in 0..k {
        let short = render(&sc, 10_000, 4, 1000 + run as u64, 16).region(ROI);
        for (q, ((_, s), (_, l))) in fields(&short).iter().zip(fields(&long)).enumerate() {
            let (v, se) = (s.value.unwrap(), s.se.unwrap());
            sums[q] += v;
            sq[q] += v * v;
            ses[q] += se;
            if (v - l.value.unwrap()).abs() <= 2.0 * se {
                covered[q] += 1;
            }
        }
    }
    let p = coverage_of_two_se(15.0);
    let tol = 3.0 * (p * (1.0 - p) / k as f64).sqrt();
    let mut report = String::new();
    let mut ok = true;
    for (q, (name, l)) in fields(&long).iter().enumerate() {
        let c = covered[q] as f64 / k as f64;
        report += &format!(
            "{name}: covered {c:.2} (want {p:.3} +- {tol:.3}); mean of short runs {:.4}, long run {:.4}, sd {:.4}, mean se {:.4}\n",
            sums[q] / k as f64,
            l.value.unwrap(),
            (sq[q] / k as f64 - (sums[q] / k as f64).powi(2)).sqrt(),
            ses[q] / k as f64
        );
        ok &= (c - p).abs() <= tol;
    }
    println!("{report}");
    assert!(ok, "{report}");
}

const PAPER_ROI: [u32; 4] = [8, 8, 56, 40];

/// 48 iterations at NF 30000, NB 4, D = 1, 64x64: on the paper's scene the camera term is
/// flagged and the other two are not; with the light lowered nothing is flagged.
#[test]
fn the_hot_spot_flags_the_camera_term_and_only_it() {
    let hot = render(&scene(true, 64), 30_000, 4, 1, 48).region(PAPER_ROI);
    let tame = render(&scene(false, 64), 30_000, 4, 1, 48).region(PAPER_ROI);
    let show = |s: &RegionStats| {
        fields(s)
            .iter()
            .map(|(n, e)| format!("{n}: k {:?} reliable {}", e.khat, e.reliable))
            .collect::<Vec<_>>()
            .join("; ")
    };
    let (h, t) = (show(&hot), show(&tame));
    assert!(!hot.term_camera.reliable, "hot: {h}");
    assert!(
        hot.term_interaction.reliable && hot.term_light.reliable,
        "hot: {h}"
    );
    assert!(tame.terms_reliable(), "tame: {t}");
    assert!(
        !hot.sigma_predicted.reliable,
        "the prediction inherits the flag: {h}"
    );
}

/// A fixed timing model (this machine's order of magnitude), so the test does not depend on
/// the timings of the run.
fn model() -> TimingModel {
    TimingModel {
        t0: 2e-3,
        t_light: 3e-7,
        t_camera: 5e-7,
        t_merge: 4e-12,
        from_design: true,
    }
}

/// Pilots with four seeds: none points another way than a pilot that also claims to be
/// reliable; on the tame scene most are reliable; on the hot spot none claims it.
#[test]
fn pilots_do_not_contradict_each_other_while_claiming_reliability() {
    for hot in [false, true] {
        let sc = scene(hot, 64);
        let mut dirs = Vec::new();
        let mut reliable = 0;
        for seed in 0..4 {
            let r = render(&sc, 30_000, 4, 10 + seed, 48);
            let o = bdpm::analysis::plan::PlanOptions {
                roi: PAPER_ROI,
                absolute: false,
                target_rms: 0.01,
                per_pixel: false,
            };
            let p = bdpm::analysis::plan::plan(&r, &model(), &o, &r.region(PAPER_ROI)).unwrap();
            let g = &p.suggestion;
            if g.reliable {
                reliable += 1;
            }
            if g.reliable && g.change_recommended {
                dirs.push((
                    (g.nf as f64 / 30_000.0).ln().signum(),
                    (g.nb as f64 / 4.0).ln().signum(),
                ));
            }
        }
        for w in dirs.windows(2) {
            assert_eq!(
                w[0], w[1],
                "hot = {hot}: reliable pilots disagree: {dirs:?}"
            );
        }
        if hot {
            assert_eq!(reliable, 0, "the hot spot is never called reliable");
        } else {
            assert!(reliable >= 3, "tame: only {reliable} of 4 pilots reliable");
        }
    }
}

/// The tail map: each 8x8 tile's shapes are the diagnosis of its lit pixels pooled (the
/// region's `diagnose` on the tile), NaN where not diagnosable. Checked where a short run
/// has too few draws for any tile (the map's shortcut: every tile NaN), after enough camera
/// paths for the camera term's tails to be diagnosed in tiles, and at exactly the fewest
/// draws a diagnosis takes.
#[test]
fn the_tail_map_is_each_tiles_diagnosis() {
    let tile = bdpm::render::TAIL_TILE;
    let reference = |r: &Renderer| -> Vec<[f32; 3]> {
        let (w, h) = (r.width, r.height);
        let mut out = vec![[f32::NAN; 3]; (w * h) as usize];
        for ty in (0..h).step_by(tile as usize) {
            for tx in (0..w).step_by(tile as usize) {
                let ps: Vec<usize> = (ty..(ty + tile).min(h))
                    .flat_map(|y| (tx..(tx + tile).min(w)).map(move |x| (y * w + x) as usize))
                    .collect();
                let lit: Vec<_> = ps
                    .iter()
                    .map(|&p| (r.accum.pixel(p), r.nb_at(p) as f64))
                    .filter(|(a, _)| a.totals().l() > 0.0)
                    .collect();
                let lbar =
                    lit.iter().map(|(a, _)| a.totals().l()).sum::<f64>() / lit.len().max(1) as f64;
                let d = bdpm::noise::region::diagnose(&lit, r.settings.nf as f64, lbar);
                let k = [d[1].khat, d[2].khat, d[3].khat].map(|k| k.map_or(f32::NAN, |k| k as f32));
                for p in ps {
                    out[p] = k;
                }
            }
        }
        out
    };
    let bits =
        |m: &[[f32; 3]]| -> Vec<[u32; 3]> { m.iter().map(|k| k.map(f32::to_bits)).collect() };
    let s = scene(false, 24);
    // NB = 2, 5 iterations: 10 camera draws and 5 pair draws a pixel, below 16 everywhere.
    let short = render(&s, 2000, 2, 3, 5);
    let map = short.tail_map();
    assert!(map.iter().all(|k| k.iter().all(|x| x.is_nan())));
    assert_eq!(bits(&map), bits(&reference(&short)));
    // NB = 8, 4 iterations: 32 camera draws a pixel, 2048 a tile; pair draws still 4.
    let camera = render(&s, 2000, 8, 3, 4);
    let map = camera.tail_map();
    let finite = map.iter().filter(|k| k[1].is_finite()).count();
    assert!(finite > map.len() / 2, "{finite} of {} pixels", map.len());
    assert_eq!(bits(&map), bits(&reference(&camera)));
    // NB = 4, 4 iterations: exactly 16 camera draws a pixel, the fewest a diagnosis takes.
    let edge = render(&s, 2000, 4, 3, 4);
    let map = edge.tail_map();
    assert!(map.iter().any(|k| k[1].is_finite()));
    assert_eq!(bits(&map), bits(&reference(&edge)));
}
