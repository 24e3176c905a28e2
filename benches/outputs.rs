//! What a render does after its iterations, on SmallVCM's scene at 512x512, each part timed
//! in one process: the region statistics, the suggestion, the
//! snapshot's channels and its EXR (RLE, uncompressed and ZIP, to a temporary file never put in
//! place), the state file. `cargo bench --bench outputs` (one thread; `BDPM_THREADS=2`;
//! `BDPM_ITERS=10` after 10 iterations).
//! Prints the median of 7 rounds of each part, in ms.

use bdpm::output::exr::ExrCompression;
use bdpm::render::{Renderer, Settings};
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn main() {
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse().ok());
    let threads = env("BDPM_THREADS").unwrap_or(1);
    let iters: usize = env("BDPM_ITERS").unwrap_or(1);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool");
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/benches/scenes/smallvcm_diffuse_point.toml"
    );
    let scene = bdpm::scene::load_scene(std::path::Path::new(path)).expect("benchmark scene");
    let mut s = Settings::from_scene(&scene);
    (s.nf, s.nb, s.max_length, s.diffuse_depth, s.radius) = (262_144, 1, 10, 9, 0.00665);
    let (w, h) = (scene.camera.width, scene.camera.height);
    let mut r = pool.install(|| Renderer::new(std::sync::Arc::new(scene), s).expect("renderer"));
    for _ in 0..iters {
        pool.install(|| r.iterate());
    }
    let dir = std::env::temp_dir().join(format!("bdpm-outputs-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temporary folder");
    let roi = [0, 0, w, h];
    let names = [
        "region statistics",
        "suggestion",
        "channels",
        "EXR, RLE",
        "EXR, none",
        "EXR, ZIP",
        "state file",
    ];
    let mut t: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    let ms = |at: Instant| at.elapsed().as_secs_f64() * 1e3;
    for _ in 0..7 {
        pool.install(|| {
            let at = Instant::now();
            let stats = r.region(roi);
            t[0].push(ms(at));
            let at = Instant::now();
            let model = bdpm::analysis::timing::fit(&r.history).expect("a timing model");
            let o = bdpm::analysis::plan::PlanOptions {
                roi,
                absolute: false,
                target_rms: 0.01,
                per_pixel: true,
            };
            // At NB 1 the components are not estimable and the plan says so, as in the CLI.
            std::hint::black_box(bdpm::analysis::plan::plan(&r, &model, &o, &stats).ok());
            t[1].push(ms(at));
            let at = Instant::now();
            std::hint::black_box(bdpm::output::exr::channels(&r));
            t[2].push(ms(at));
            for (k, c) in [
                (3, ExrCompression::Rle),
                (4, ExrCompression::None),
                (5, ExrCompression::Zip),
            ] {
                let at = Instant::now();
                let p = bdpm::output::exr::prepare_exr_with(
                    &r,
                    &dir.join("out.exr"),
                    1.0,
                    Vec::new(),
                    c,
                )
                .expect("EXR written");
                t[k].push(ms(at));
                drop(p);
            }
            let at = Instant::now();
            let info = bdpm::output::shard::ShardInfo::of(&r, 1.0);
            let p = bdpm::output::shard::prepare_state(&dir.join("out.state"), &info, &r.accum)
                .expect("state written");
            t[6].push(ms(at));
            drop(p);
        });
    }
    let _ = std::fs::remove_dir(&dir);
    println!("after {iters} iteration(s) at {w}x{h}, {threads} thread(s), medians of 7 rounds:");
    for (n, v) in names.iter().zip(t) {
        println!("  {n:<18} {:7.1} ms", median(v));
    }
}
