//! The region's tail diagnoses, its per-tile tail map and the weighted sums the optimiser
//! reads (the same weighting as the region statistics).

use super::*;

/// Tail diagnoses of [L, interaction, camera, light, predicted, measured] over `pixels`.
/// Each pixel's draws are scaled by what one draw weighs in the region's mean: the term's
/// coefficient, the pixel's weight and 1/(its number of draws); L's draws by 1/L.
pub fn diagnose(pixels: &[(Pixel<'_>, f64)], nf: f64, lbar: f64) -> [Diagnosis; 6] {
    // The most draws each pool can receive (every pixel's, lit or not): what bounds the
    // values its diagnosis reads (`Pool::capped`).
    let most = pixels
        .par_iter()
        .map(|(a, _)| {
            let t = &a.tails;
            [t.s_draws as f64, t.pair_draws as f64, t.camera_draws as f64]
        })
        .reduce(|| [0.0; 3], |x, y| [x[0] + y[0], x[1] + y[1], x[2] + y[2]]);
    let caps = [most[0], most[1], most[1], most[2], most[1], most[1]];
    let fill = |chunk: &[(Pixel<'_>, f64)]| {
        let mut pools: [Pool; 6] = std::array::from_fn(|k| Pool::capped(caps[k]));
        for &(a, n) in chunk {
            let l = a.totals().l();
            if l.is_nan() || l <= 0.0 {
                continue;
            }
            let t = &a.tails;
            let w = rel_weight(l, lbar);
            let (cd, pd, sd) = (t.camera_draws as f64, t.pair_draws as f64, t.s_draws as f64);
            let cam = (1.0 - 1.0 / nf) / n * w / cd;
            let light = (1.0 - 1.0 / n) / nf * w / pd;
            let inter = w / (nf * n * pd);
            pools[0].add(&t.s, sd, 1.0 / (l * sd));
            pools[1].add(&t.interaction[0], pd, inter);
            pools[2].add(&t.interaction[1], pd, inter);
            pools[3].add(&t.camera, cd, cam);
            pools[4].add(&t.light[0], pd, light);
            pools[5].add(&t.light[1], pd, light);
        }
        pools
    };
    // A tile of the tail map is one chunk, its six fits too small to be worth a task each; a
    // region's chunks are filled and joined as they finish (a pool's diagnosis does not depend
    // on the order its pixels joined in, and joined pools drop what it cannot read, so a
    // region holds a few pools at a time, not one a chunk), and its fits run in parallel.
    let d: Vec<Diagnosis> = if pixels.len() <= CHUNK {
        fill(pixels).iter_mut().map(|p| p.diagnose()).collect()
    } else {
        let join = |mut a: [Pool; 6], b: [Pool; 6]| {
            for (p, q) in a.iter_mut().zip(b) {
                p.absorb(q);
            }
            a
        };
        let mut pools = pixels
            .par_chunks(CHUNK)
            .map(fill)
            .reduce(|| std::array::from_fn(|k| Pool::capped(caps[k])), join);
        pools.par_iter_mut().map(|p| p.diagnose()).collect()
    };
    let l = d[0];
    let interaction = d[1].heavier(d[2]);
    let camera = d[3];
    let light = d[4].heavier(d[5]);
    // The predicted variance sums the three terms: its tail is its heaviest part's.
    let predicted = interaction.heavier(camera).heavier(light);
    // The measured variance averages (S - mean)^2, whose tail shape is twice S's.
    let measured = Diagnosis {
        khat: l.khat.map(|k| if k > 0.0 { 2.0 * k } else { k }),
        draws: l.draws,
    };
    [l, interaction, camera, light, predicted, measured]
}

/// Per-pixel shape of each term's tail [interaction, camera, light], each pooled over the
/// `tile` x `tile` tile that holds the pixel (NaN: not diagnosable).
pub fn tail_map(
    accum: &Accum,
    width: u32,
    height: u32,
    tile: u32,
    nf: f64,
    nb_of: impl Fn(usize) -> u32 + Sync,
) -> Vec<[f32; 3]> {
    let mut out = vec![[f32::NAN; 3]; accum.len()];
    // A pool that a pixel with fewer than MIN_PIXEL_DRAWS draws joins is not diagnosable, and
    // one that none joins has no draws: where no pixel has that many draws of the three terms
    // (a short run), every tile is NaN. One read of the counts, stopping at the first pixel
    // with enough (at once in a long run).
    let enough = |a: Pixel<'_>| {
        let t = &a.tails;
        crate::noise::tail::enough_draws(t.pair_draws.max(t.camera_draws) as f64)
    };
    if !accum.par_iter().any(enough) {
        return out;
    }
    let tiles: Vec<(u32, u32)> = (0..height)
        .step_by(tile as usize)
        .flat_map(|ty| (0..width).step_by(tile as usize).map(move |tx| (tx, ty)))
        .collect();
    let pixels_of = |(tx, ty): (u32, u32)| {
        (ty..(ty + tile).min(height))
            .flat_map(move |y| (tx..(tx + tile).min(width)).map(move |x| (y * width + x) as usize))
    };
    // Tiles are independent: diagnosed in parallel (each tile's result is its own).
    let shapes: Vec<[f32; 3]> = tiles
        .par_iter()
        .map(|&t| {
            let px = lit(pixels_of(t).map(|p| (accum.pixel(p), nb_of(p) as f64)));
            let lbar = px.iter().map(|(a, _)| a.totals().l()).sum::<f64>() / px.len().max(1) as f64;
            let d = diagnose(&px, nf, lbar);
            [d[1].khat, d[2].khat, d[3].khat].map(|k| k.map_or(f32::NAN, |k| k as f32))
        })
        .collect();
    for (&t, k) in tiles.iter().zip(shapes) {
        for p in pixels_of(t) {
            out[p] = k;
        }
    }
    out
}

/// How the pixels of a region are weighted in the optimiser's sums.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Weighting {
    /// The weights of `region_stats`: relative noise, 1/(L^2 + (0.1 mean L)^2).
    Relative,
    /// Every pixel 1: absolute noise.
    Absolute,
}

impl Weighting {
    pub fn absolute(absolute: bool) -> Weighting {
        if absolute {
            Weighting::Absolute
        } else {
            Weighting::Relative
        }
    }
}

/// The region's weighted sums of (alpha, beta, phi), each clamped at 0 per pixel, with
/// the weights `weighting` gives: from all blocks, jackknife-corrected, and without each
/// block, for the optimiser and the range of its predicted speed-up.
#[derive(Clone, Debug, Default)]
pub struct WeightedSums {
    /// Bias-corrected sums.
    pub corrected: [f64; 3],
    /// From all blocks.
    pub full: [f64; 3],
    /// (iterations in block g, sums without block g) for the blocks that hold iterations.
    pub minus: Vec<(f64, [f64; 3])>,
    pub pixels: usize,
    /// The region's mean L (the weights' floor is relative to it).
    pub lbar: f64,
}

pub fn weighted_sums<'a>(
    pixels: impl Iterator<Item = Pixel<'a>>,
    est: Estimator,
    weighting: Weighting,
) -> WeightedSums {
    let pixels = lit(pixels.map(|a| (a, 0.0)));
    // A pixel counts only where its totals give the three moments (at NB = 1 no pixel's
    // do): where none does, nothing counts, and the passes below are spared.
    if !pixels
        .iter()
        .any(|(a, _)| a.totals().moments(est).abp().is_some())
    {
        return WeightedSums::default();
    }
    let m = first_pass(&pixels).m;
    let used: [bool; BLOCKS] = std::array::from_fn(|g| m[0][g] > 0.0);
    let lbar = mean_l(&pixels, &used);
    let parts = per_chunk(&pixels, |chunk| {
        let mut acc = [[0.0f64; 3]; BLOCKS + 1];
        let mut count = 0;
        for &(a, _) in chunk {
            let v = replicates(a, &used, |r, s| {
                let abp = s.moments(est).abp()?;
                let w = match weighting {
                    Weighting::Absolute => 1.0,
                    Weighting::Relative => rel_weight(s.l(), lbar[r]),
                };
                Some(abp.map(|x| w * x.max(0.0)))
            });
            if v.iter().flatten().any(|q| q.is_none()) {
                continue;
            }
            count += 1;
            for (r, q) in v.iter().enumerate() {
                if let Some(Some(q)) = q {
                    for k in 0..3 {
                        acc[r][k] += q[k];
                    }
                }
            }
        }
        (acc, count)
    });
    let mut acc = [[0.0f64; 3]; BLOCKS + 1];
    let mut count = 0;
    for (a, c) in parts {
        count += c;
        for r in 0..=BLOCKS {
            for k in 0..3 {
                acc[r][k] += a[r][k];
            }
        }
    }
    let minus: Vec<(f64, [f64; 3])> = (0..BLOCKS)
        .filter(|&g| used[g])
        .map(|g| (m[0][g], acc[g + 1]))
        .collect();
    let corrected = std::array::from_fn(|k| {
        let reps: Vec<(f64, f64)> = minus.iter().map(|&(mg, s)| (mg, s[k])).collect();
        jackknife(acc[0][k], &reps).map_or(acc[0][k], |j| j.value.max(0.0))
    });
    WeightedSums {
        corrected,
        full: acc[0],
        minus,
        pixels: count,
        lbar: lbar[0],
    }
}
