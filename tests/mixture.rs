//! The pilot's iterations kept (analysis/mixture.rs): combined with the render after them
//! by the law's weights, the image has the variance the law predicts for the mixture and the
//! mean of a long run.

mod common;
use bdpm::analysis::{mixture, optimise, plan, timing};
use bdpm::render::{Integrator, Renderer, Settings};
use common::*;

const ROI: [u32; 4] = [4, 4, 20, 20];

/// The region's law sums of a renderer, as `suggest` takes them (relative weights).
fn region_sums(r: &Renderer) -> optimise::Sums {
    let model = timing::fit(&r.history).unwrap();
    let opts = plan::PlanOptions {
        roi: ROI,
        absolute: false,
        target_rms: 0.01,
        per_pixel: false,
    };
    let p = plan::plan(r, &model, &opts, &r.region(ROI)).unwrap();
    optimise::sums(&p.comps)
}

fn settings_at(nf: u64, nb: u32, seed: u64) -> Settings {
    let mut s = settings(nf, nb, 0.05, Integrator::Bdpm);
    s.seed = seed;
    s
}

#[test]
fn the_mixture_has_the_laws_variance_and_an_unbiased_mean() {
    // The analytic plane; a pilot of 18 iterations over the 3x3 design around (2000, 2),
    // then 18 at (4000, 4), over 40 seeds; the truth from 1500 iterations at (4000, 4).
    let res = 24;
    let scene = plane_scene(1.0, res);
    let mut long = Renderer::new(scene.clone(), settings_at(4000, 4, 999)).unwrap();
    for _ in 0..1500 {
        long.iterate();
    }
    let est = long.settings.estimator;
    let pixels: Vec<usize> = long.roi_pixels(ROI).collect();
    let truth: Vec<(f64, f64, bdpm::noise::RawMoments)> = pixels
        .iter()
        .map(|&p| {
            let t = long.accum[p].totals();
            let n = t.n[bdpm::noise::count::ALL];
            (
                t.l(),
                t.var_measured().unwrap() / n,
                long.accum[p].moments(est),
            )
        })
        .collect();
    let sigma2 = |m: &bdpm::noise::RawMoments, (nf, n): (f64, f64)| {
        m.terms(nf, n).unwrap().iter().sum::<f64>()
    };
    let seeds = 40;
    // Per seed: mean over pixels of (x - truth)^2 / predicted, and of x - truth.
    let (mut ratio, mut diff) = (Vec::new(), Vec::new());
    for seed in 0..seeds {
        let (mut r, _) =
            bdpm::analysis::pilot::pilot(&scene, &settings_at(2000, 2, seed), 18).unwrap();
        let pilot = mixture::Segment::of(&r);
        r.update(settings_at(4000, 4, seed)).unwrap();
        for _ in 0..18 {
            r.iterate();
        }
        let m = mixture::combine(&r, &pilot, &region_sums(&r));
        let w = m.pilot_weight;
        assert!(w > 0.05 && w < 0.95, "seed {seed}: pilot weight {w}");
        let (np, nfin) = (m.pilot_iterations as f64, m.final_iterations as f64);
        let (mut rs, mut ds) = (0.0, 0.0);
        for (q, &p) in pixels.iter().enumerate() {
            let (mu, var_mu, mom) = &truth[q];
            let vp = pilot.counts.iter().map(|&c| sigma2(mom, c)).sum::<f64>() / (np * np);
            let vf = sigma2(mom, (4000.0, 4.0)) / nfin;
            let pred = w * w * vp + (1.0 - w) * (1.0 - w) * vf + var_mu;
            let x = m.image[p][1] as f64;
            rs += (x - mu).powi(2) / pred;
            ds += (x - mu) / mu;
        }
        ratio.push(rs / pixels.len() as f64);
        diff.push(ds / pixels.len() as f64);
    }
    // Means over the seeds with their se (seeds are independent; the pixels of one seed are
    // not, which the per-seed averages carry).
    let mean_se = |v: &[f64]| {
        let n = v.len() as f64;
        let m = v.iter().sum::<f64>() / n;
        let s = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0) / n).sqrt();
        (m, s)
    };
    let (rm, rse) = mean_se(&ratio);
    let (dm, dse) = mean_se(&diff);
    eprintln!("measured / predicted variance {rm:.3} ± {rse:.3}; relative mean error {dm:.2e} ± {dse:.1e}");
    assert!((rm - 1.0).abs() <= 3.0 * rse, "variance ratio {rm} ± {rse}");
    assert!(dm.abs() <= 3.0 * dse, "mean off by {dm} ± {dse}");
}
