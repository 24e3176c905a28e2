//! The cost of the noise components, in one process: the paper's scene at its counts
//! (NF 300000, NB 100), one iteration with the components and one without per round, the
//! order alternating; prints the median per-round ratio of the camera + merge phase (the
//! only phase they touch) and of the whole iteration.
//! `BDPM_RES=128 BDPM_ROUNDS=7 BDPM_THREADS=1 cargo bench --bench components`

#[path = "../tests/common/mod.rs"]
mod common;
use bdpm::render::{Integrator, Renderer};
use common::{paper_scene, settings};

fn main() {
    let env = |k: &str, d: u32| {
        std::env::var(k)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(d)
    };
    let (res, rounds) = (env("BDPM_RES", 128), env("BDPM_ROUNDS", 7));
    let threads = env("BDPM_THREADS", 1);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads as usize)
        .build()
        .unwrap();
    let scene = paper_scene(res, res);
    let radius = 0.008333 * scene.size();
    let mut s = settings(300_000, 100, radius, Integrator::Bdpm);
    let with = Renderer::new(scene.clone(), s.clone()).unwrap();
    s.stats = false;
    let without = Renderer::new(scene, s).unwrap();
    let mut r = [with, without];
    // warm-up: first-touch page faults and buffer growth
    for x in r.iter_mut() {
        pool.install(|| x.iterate());
    }
    let (mut pass, mut total) = (Vec::new(), Vec::new());
    for k in 0..rounds {
        let mut t = [(0.0, 0.0); 2];
        for o in 0..2 {
            let which = (o + k as usize) % 2;
            let st = pool.install(|| r[which].iterate());
            t[which] = (st.seconds.camera + st.seconds.merge, st.seconds.total);
        }
        println!(
            "round {k}: with {:.3} s, without {:.3} s (camera + merge {:.3} / {:.3})",
            t[0].1, t[1].1, t[0].0, t[1].0
        );
        pass.push(t[0].0 / t[1].0);
        total.push(t[0].1 / t[1].1);
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    println!(
        "{res}x{res}, {threads} thread(s), {rounds} rounds: noise components cost +{:.1}% of the iteration (+{:.1}% of camera + merge), medians of per-round ratios",
        100.0 * (median(&mut total) - 1.0),
        100.0 * (median(&mut pass) - 1.0)
    );
}
