//! The photon map on SmallVCM's scene, replayed in one process (less drift than whole runs):
//! one iteration's 262144 light paths built into the map, then queried at 600000 positions of
//! a second iteration's photons, in batches of 64 as the camera pass sends them (after a
//! bounce, camera vertices land anywhere, as these do): `cargo bench --bench photon_map`.
//! Prints the medians of 9 runs: the build in ms, the gather in ns per query.

use bdpm::trace::light_paths::{trace_light_paths_into, LightPaths, LightSettings};
use bdpm::trace::photon_map::{GatherScratch, PhotonMap, Query};
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn main() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/benches/scenes/smallvcm_diffuse_point.toml"
    );
    let scene = bdpm::scene::load_scene(std::path::Path::new(path)).expect("benchmark scene");
    let light = |iteration| LightSettings {
        nf: 262_144,
        max_length: 10,
        diffuse_depth: 9,
        seed: 1,
        iteration,
    };
    let mut paths = LightPaths::default();
    trace_light_paths_into(&scene, &light(0), &mut paths);
    let mut at = LightPaths::default();
    trace_light_paths_into(&scene, &light(1), &mut at);
    // budgets and MIS slots of camera vertices 1..9 diffuse bounces in
    let queries: Vec<Query> = at
        .parts
        .iter()
        .flat_map(|p| p.pos.iter())
        .take(600_000)
        .enumerate()
        .map(|(i, ph)| {
            let m = 1 + (i as u32 % 9);
            Query {
                pos: ph.truncate(),
                budget: 10 - m,
                slot: bdpm::trace::mis::light_slot(m, 9, 9),
            }
        })
        .collect();
    let mut map = PhotonMap::default();
    let mut scratch = GatherScratch::default();
    let (mut build, mut gather) = (Vec::new(), Vec::new());
    let mut found = 0;
    for _ in 0..9 {
        let t = Instant::now();
        map.rebuild(&paths, 0.00665);
        build.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        found = 0;
        for batch in queries.chunks(64) {
            map.gather(batch, &mut scratch);
            found += scratch.hits().len();
        }
        gather.push(t.elapsed().as_secs_f64() * 1e9 / queries.len() as f64);
    }
    println!(
        "photon map of {} photons: build median {:.1} ms; gather median {:.1} ns a query \
         ({:.2} photons found a query, {} queries), over 9 runs",
        paths.len(),
        median(build),
        median(gather),
        found as f64 / queries.len() as f64,
        queries.len()
    );
}
