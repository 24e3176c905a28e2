//! The speed of the per-merge bookkeeping of the noise components (`PixelGather`), replayed
//! on a synthetic merge stream shaped like the paper scene's (no rendering, no memory noise):
//! `cargo bench --bench gather`. Prints the median of 15 runs, in ns per merge.

use bdpm::noise::PixelGather;
use bdpm::rng::{Purpose, Rng};

/// A merge stream shaped like the paper scene's at NB = 100 (per camera path: 12 merges at
/// its first vertex with a pool of 33 light paths near the pixel, 12 after a bounce with
/// light paths anywhere of 300000): (j, i, y, scattered).
fn paper_like_stream(rng: &mut Rng, n: usize) -> Vec<(u32, u32, f32, bool)> {
    let pool: Vec<u32> = (0..33)
        .map(|_| (rng.uniform() * 300_000.0) as u32)
        .collect();
    let mut out = Vec::new();
    for j in 0..n as u32 {
        for _ in 0..12 {
            out.push((
                j,
                pool[(rng.uniform() * 33.0) as usize],
                rng.uniform(),
                false,
            ));
        }
        for _ in 0..12 {
            out.push((j, (rng.uniform() * 300_000.0) as u32, rng.uniform(), true));
        }
    }
    out
}

fn main() {
    let mut rng = Rng::new(1, 0, Purpose::LightPath, 0);
    let pixels: Vec<_> = (0..8).map(|_| paper_like_stream(&mut rng, 100)).collect();
    let merges: usize = pixels.iter().map(|p| p.len()).sum();
    let mut g = PixelGather::new();
    let mut times = Vec::new();
    let mut check = 0.0;
    for _ in 0..15 {
        let t = std::time::Instant::now();
        for p in pixels.iter().cycle().take(80) {
            g.begin(300_000, 100);
            let mut sink = g.sink(p.len());
            for &(j, i, y, scattered) in p {
                if scattered {
                    sink.scattered(j, i, y);
                } else {
                    sink.first(j, i, y);
                }
            }
            drop(sink);
            check += g.finish().f_u.unwrap();
        }
        times.push(t.elapsed().as_secs_f64() * 1e9 / (10 * merges) as f64);
    }
    times.sort_by(f64::total_cmp);
    println!(
        "PixelGather: {:.2} ns per merge (median of 15; check {check:.6e})",
        times[7]
    );
}
