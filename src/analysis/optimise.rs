//! The best ray counts for a region (noise-model.md §5): minimise
//!     J = T * sum_p w_p sigma_p^2,   sigma_p^2 = alpha_p/(NF n_p) + beta_p/n_p + phi_p/NF,
//! the final variance after a fixed wall time (up to a constant). A pure function of the
//! components, the timing model, the region and the weights; alpha, beta, phi are clamped at 0.

use crate::analysis::timing::TimingModel;
use serde::Serialize;

/// One pixel of the region: its weight and clamped components.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Component {
    pub w: f64,
    pub alpha: f64,
    pub beta: f64,
    pub phi: f64,
}

impl Component {
    pub fn new(w: f64, abp: [f64; 3]) -> Self {
        Component {
            w,
            alpha: abp[0].max(0.0),
            beta: abp[1].max(0.0),
            phi: abp[2].max(0.0),
        }
    }
    pub fn variance(&self, nf: f64, n: f64) -> f64 {
        self.alpha / (nf * n) + self.beta / n + self.phi / nf
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounds {
    pub nf_min: u64,
    pub nf_max: u64,
    pub nb_min: u32,
    pub nb_max: u32,
}

impl Default for Bounds {
    fn default() -> Self {
        Bounds {
            nf_min: 2,
            nf_max: 50_000_000,
            nb_min: 2,
            nb_max: 4096,
        }
    }
}

/// The region's weighted sums: V(NF, n) = A/(NF n) + B/n + F/NF for uniform n.
#[derive(Clone, Copy, Debug, Default)]
pub struct Sums {
    pub a: f64,
    pub b: f64,
    pub f: f64,
    pub pixels: usize,
}

pub fn sums(c: &[Component]) -> Sums {
    let mut s = Sums {
        pixels: c.len(),
        ..Default::default()
    };
    for p in c {
        s.a += p.w * p.alpha;
        s.b += p.w * p.beta;
        s.f += p.w * p.phi;
    }
    s
}

/// J for uniform counts; `image_pixels` is the number of pixels rendered (all pay for NB).
pub fn j_uniform(m: &TimingModel, s: &Sums, image_pixels: usize, nf: f64, nb: f64) -> f64 {
    m.seconds(nf, nb * image_pixels as f64) * (s.a / (nf * nb) + s.b / nb + s.f / nf)
}

#[derive(Clone, Debug, Serialize)]
pub struct UniformSuggestion {
    pub nf: u64,
    pub nb: u32,
    pub j: f64,
    /// NF and NB ranges whose best J is within 10% of the optimum.
    pub nf_range: [u64; 2],
    pub nb_range: [u32; 2],
}

fn log_grid(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    if hi <= lo {
        return vec![lo];
    }
    (0..n)
        .map(|k| (lo.ln() + (hi.ln() - lo.ln()) * k as f64 / (n - 1) as f64).exp())
        .collect()
}

/// 2-D search over (NF, NB): a log grid, then integer refinement around the best cell.
pub fn optimise_uniform(
    m: &TimingModel,
    s: &Sums,
    image_pixels: usize,
    b: &Bounds,
) -> UniformSuggestion {
    let nfs = log_grid(b.nf_min as f64, b.nf_max as f64, 160);
    let nbs = log_grid(b.nb_min as f64, b.nb_max as f64, 160);
    // J on the grid, row per NF; computed once for the search and the flatness profiles.
    let grid: Vec<Vec<f64>> = nfs
        .iter()
        .map(|&nf| {
            nbs.iter()
                .map(|&nb| j_uniform(m, s, image_pixels, nf.round(), nb.round()))
                .collect()
        })
        .collect();
    let mut best = (f64::INFINITY, b.nf_min as f64, b.nb_min as f64);
    for (a, row) in grid.iter().enumerate() {
        for (c, &j) in row.iter().enumerate() {
            if j < best.0 {
                best = (j, nfs[a].round(), nbs[c].round());
            }
        }
    }
    // Integer refinement: coordinate descent with shrinking relative steps.
    let (mut nf, mut nb) = (best.1, best.2);
    let mut j = best.0;
    let mut step = 0.05;
    while step > 1e-4 {
        let mut improved = false;
        for (dnf, dnb) in [
            (1.0 + step, 1.0),
            (1.0 / (1.0 + step), 1.0),
            (1.0, 1.0 + step),
            (1.0, 1.0 / (1.0 + step)),
        ] {
            let cnf = (nf * dnf).round().clamp(b.nf_min as f64, b.nf_max as f64);
            let cnb = (nb * dnb).round().clamp(b.nb_min as f64, b.nb_max as f64);
            let cj = j_uniform(m, s, image_pixels, cnf, cnb);
            if cj < j {
                (nf, nb, j) = (cnf, cnb, cj);
                improved = true;
            }
        }
        if !improved {
            step *= 0.5;
        }
    }
    // Flatness: the profile of min J along each axis, from the grid.
    let within = |x: f64| x <= 1.1 * j;
    let nf_ok: Vec<f64> = (0..nfs.len())
        .filter(|&a| within(grid[a].iter().copied().fold(f64::INFINITY, f64::min)))
        .map(|a| nfs[a])
        .collect();
    let nb_ok: Vec<f64> = (0..nbs.len())
        .filter(|&c| within(grid.iter().map(|row| row[c]).fold(f64::INFINITY, f64::min)))
        .map(|c| nbs[c])
        .collect();
    let range = |v: &[f64], x: f64| {
        [
            v.first().copied().unwrap_or(x).min(x),
            v.last().copied().unwrap_or(x).max(x),
        ]
    };
    let fr = range(&nf_ok, nf);
    let br = range(&nb_ok, nb);
    UniformSuggestion {
        nf: nf as u64,
        nb: nb as u32,
        j,
        nf_range: [fr[0].round() as u64, fr[1].round() as u64],
        nb_range: [br[0].round() as u32, br[1].round() as u32],
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct PerPixelSuggestion {
    pub nf: u64,
    #[serde(skip)]
    pub nb: Vec<u32>,
    pub j: f64,
}

/// J for per-pixel counts `n` over the region (pixels outside the region, `outside` of them,
/// render `nb_outside` paths each).
pub fn j_per_pixel(
    m: &TimingModel,
    c: &[Component],
    nf: f64,
    n: &[u32],
    outside: usize,
    nb_outside: u32,
) -> f64 {
    let paths: f64 =
        n.iter().map(|&x| x as f64).sum::<f64>() + (outside as f64) * nb_outside as f64;
    let v: f64 = c
        .iter()
        .zip(n)
        .map(|(p, &k)| p.w * p.variance(nf, k as f64))
        .sum();
    m.seconds(nf, paths) * v
}

/// The Neyman allocation at a given NF: n_p = lambda s_p, rounded into the bounds.
pub fn neyman(m: &TimingModel, c: &[Component], nf: f64, b: &Bounds) -> Vec<u32> {
    let s: Vec<f64> = c
        .iter()
        .map(|p| (p.w * (p.alpha / nf + p.beta)).sqrt())
        .collect();
    let g: f64 = c.iter().map(|p| p.w * p.phi).sum::<f64>() / nf;
    let a = m.t0 + m.t_light * nf;
    let cost = (m.t_camera + m.t_merge * nf).max(1e-30);
    let smax = s.iter().copied().fold(0.0, f64::max);
    let lambda = if g > 1e-300 && a > 0.0 {
        (a / (g * cost)).sqrt()
    } else if smax > 0.0 {
        b.nb_max as f64 / smax
    } else {
        0.0
    };
    s.iter()
        .map(|&x| (lambda * x).round().clamp(b.nb_min as f64, b.nb_max as f64) as u32)
        .collect()
}

/// Per-pixel NB (Neyman) with NF searched in 1-D.
pub fn optimise_per_pixel(
    m: &TimingModel,
    c: &[Component],
    outside: usize,
    b: &Bounds,
) -> PerPixelSuggestion {
    let eval = |nf: f64| {
        let n = neyman(m, c, nf, b);
        (j_per_pixel(m, c, nf, &n, outside, b.nb_min), n)
    };
    let grid = log_grid(b.nf_min as f64, b.nf_max as f64, 48);
    let mut best = (f64::INFINITY, b.nf_min as f64);
    for &nf in &grid {
        let (j, _) = eval(nf.round());
        if j < best.0 {
            best = (j, nf.round());
        }
    }
    // Golden-section refinement in log NF around the best grid point.
    let ratio = (b.nf_max as f64 / b.nf_min as f64)
        .max(1.0)
        .powf(1.0 / 47.0);
    let (mut lo, mut hi) = ((best.1 / ratio).ln(), (best.1 * ratio).ln());
    let gr = 0.618_033_988_7;
    for _ in 0..40 {
        let x1 = hi - gr * (hi - lo);
        let x2 = lo + gr * (hi - lo);
        let f = |x: f64| eval(x.exp().round().clamp(b.nf_min as f64, b.nf_max as f64)).0;
        if f(x1) < f(x2) {
            hi = x2;
        } else {
            lo = x1;
        }
    }
    let cand = (0.5 * (lo + hi))
        .exp()
        .round()
        .clamp(b.nf_min as f64, b.nf_max as f64);
    let (jc, nc) = eval(cand);
    let (nf, j, n) = if jc <= best.0 {
        (cand, jc, nc)
    } else {
        (best.1, best.0, eval(best.1).1)
    };
    PerPixelSuggestion {
        nf: nf as u64,
        nb: n,
        j,
    }
}

/// Each pixel's own best NF:NB ratio relative to the image's, as log2: > 0 where the pixel
/// would rather have more light paths per camera path (light paths are its bottleneck),
/// < 0 where camera paths are.
///
/// A pixel does not pay for the light paths alone — all P pixels share them — so its own
/// J_p = (cL NF / P + cC n) (beta_p / n + phi_p / NF + alpha_p / (NF n)) has no finite
/// optimum, only a best direction: for large counts alpha drops out and the ratio
///     r_p = NF / n = sqrt(P cC phi_p / (cL beta_p))
/// minimises it, with cL = t0/NF + tL and cC = tC + tM NF priced at the suggested NF.
/// The image's ratio is the same formula on the region's weighted sums. Clamped to +-16.
pub fn starvation(m: &TimingModel, c: &[Component], image_pixels: usize, nf: f64) -> Vec<f32> {
    let cost_l = (m.t0 / nf.max(1.0) + m.t_light).max(1e-30);
    let cost_c = (m.t_camera + m.t_merge * nf).max(1e-30);
    let s = sums(c);
    let log_ratio = |phi: f64, beta: f64| {
        0.5 * ((image_pixels as f64 * cost_c * phi.max(1e-300)) / (cost_l * beta.max(1e-300)))
            .log2()
    };
    let image = log_ratio(s.f, s.b);
    c.iter()
        .map(|p| {
            if p.beta <= 0.0 && p.phi <= 0.0 {
                return 0.0;
            }
            (log_ratio(p.phi, p.beta) - image).clamp(-16.0, 16.0) as f32
        })
        .collect()
}

/// Seconds to reach relative rms `target` in the region: T * mean(w sigma^2) / target^2.
pub fn time_to_target(
    m: &TimingModel,
    s: &Sums,
    image_pixels: usize,
    nf: f64,
    nb: f64,
    target: f64,
) -> f64 {
    let v = (s.a / (nf * nb) + s.b / nb + s.f / nf) / s.pixels.max(1) as f64;
    m.seconds(nf, nb * image_pixels as f64) * v / (target * target)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> TimingModel {
        TimingModel {
            t0: 0.005,
            t_light: 3e-7,
            t_camera: 6e-7,
            t_merge: 2e-12,
            from_design: true,
        }
    }

    #[test]
    fn uniform_optimum_matches_brute_force() {
        let m = model();
        for (alpha, beta, phi) in [(1e3, 0.5, 2e4), (10.0, 5.0, 1e2), (1e5, 0.01, 1e6)] {
            let c = vec![Component::new(1.0, [alpha, beta, phi]); 1000];
            let s = sums(&c);
            let b = Bounds {
                nf_min: 2,
                nf_max: 2_000_000,
                nb_min: 2,
                nb_max: 512,
            };
            let got = optimise_uniform(&m, &s, 1000, &b);
            let mut brute = f64::INFINITY;
            let mut nf = 2.0f64;
            while nf <= 2_000_000.0 {
                for nb in 2..=512 {
                    brute = brute.min(j_uniform(&m, &s, 1000, nf.round(), nb as f64));
                }
                nf *= 1.01;
            }
            assert!(
                got.j <= brute * 1.0001,
                "({alpha},{beta},{phi}): J {} vs brute {}",
                got.j,
                brute
            );
            assert!(got.nf_range[0] <= got.nf && got.nf <= got.nf_range[1]);
            assert!(got.nb_range[0] <= got.nb && got.nb <= got.nb_range[1]);
        }
    }

    #[test]
    fn neyman_allocation_matches_brute_force_on_three_pixels() {
        let m = TimingModel {
            t0: 0.0,
            t_light: 1e-6,
            t_camera: 1e-5,
            t_merge: 0.0,
            from_design: true,
        };
        let c = vec![
            Component::new(1.0, [200.0, 40.0, 50.0]),
            Component::new(1.0, [50.0, 4.0, 10.0]),
            Component::new(1.0, [800.0, 160.0, 30.0]),
        ];
        let b = Bounds {
            nf_min: 2,
            nf_max: 100_000,
            nb_min: 2,
            nb_max: 60,
        };
        let got = optimise_per_pixel(&m, &c, 0, &b);
        // Brute force: every (n1, n2, n3) in [2, 60]^3 at NF on a fine log grid.
        let mut brute = f64::INFINITY;
        let mut nf = 2.0f64;
        while nf <= 100_000.0 {
            for n1 in 2..=60u32 {
                for n2 in 2..=60u32 {
                    for n3 in 2..=60u32 {
                        brute = brute.min(j_per_pixel(&m, &c, nf.round(), &[n1, n2, n3], 0, 2));
                    }
                }
            }
            nf *= 1.05;
        }
        // Rounding each n_p to an integer costs at most ~(0.5/n)^2 relative; n >= 8 here.
        assert!(
            got.j <= brute * 1.005,
            "Neyman J {} vs brute force {}",
            got.j,
            brute
        );
        assert!(
            got.nb[2] > got.nb[1],
            "the noisier pixel gets more camera paths: {:?}",
            got.nb
        );
    }

    #[test]
    fn starvation_sign_follows_the_dominant_term() {
        let m = model();
        let light_heavy = Component::new(1.0, [1.0, 1e-4, 1e4]);
        let camera_heavy = Component::new(1.0, [1.0, 10.0, 1e-2]);
        let c = vec![light_heavy, camera_heavy];
        let st = starvation(&m, &c, 2, 1e4);
        assert!(st[0] > 0.0 && st[1] < 0.0, "{st:?}");
    }

    #[test]
    fn time_to_target_scales_with_the_inverse_square() {
        let m = model();
        let s = sums(&[Component::new(1.0, [1.0, 1.0, 1.0])]);
        let t1 = time_to_target(&m, &s, 1, 1000.0, 10.0, 0.1);
        let t2 = time_to_target(&m, &s, 1, 1000.0, 10.0, 0.05);
        assert!((t2 / t1 - 4.0).abs() < 1e-12);
    }

    /// The rounds of `suggest`: each optimises in the box within 2x of its counts, from
    /// sums known only to 5% (fresh noise every round), and moves while the optimum lies on
    /// the box's edge. From starts far from a known optimum it stops within a few rounds,
    /// where J is within 10% of the optimum's, and never returns to the counts of two
    /// rounds before (no 2-cycle).
    #[test]
    fn rounds_reach_the_optimum_without_cycling() {
        use crate::rng::{Purpose, Rng};
        let m = model();
        let pixels = 64 * 64;
        let box_of = |nf: u64, nb: u32| Bounds {
            nf_min: (nf / 2).max(2),
            nf_max: nf * 2,
            nb_min: (nb / 2).max(2),
            nb_max: (nb * 2).clamp(2, 4096),
        };
        for (k, &(a, b, f)) in [(1e3, 0.5, 2e4), (10.0, 5.0, 1e2), (2e4, 3.0, 5e3)]
            .iter()
            .enumerate()
        {
            let truth = Sums { a, b, f, pixels };
            let best = optimise_uniform(&m, &truth, pixels, &Bounds::default());
            for (start, seed) in [
                ((2_000_000u64, 2u32), 1u64),
                ((200, 1000), 2),
                ((50_000, 64), 3),
            ] {
                let mut rng = Rng::new(seed + 10 * k as u64, 0, Purpose::PathTracer, 0);
                let mut noisy = || {
                    let (u1, u2) = rng.uniform2();
                    let g = (-2.0 * (1.0 - u1 as f64).ln()).sqrt()
                        * (std::f64::consts::TAU * u2 as f64).cos();
                    1.0 + 0.05 * g
                };
                let (mut nf, mut nb) = start;
                let mut seen: Vec<(u64, u32)> = vec![(nf, nb)];
                let mut stopped = false;
                for _ in 0..16 {
                    let s = Sums {
                        a: a * noisy(),
                        b: b * noisy(),
                        f: f * noisy(),
                        pixels,
                    };
                    let bx = box_of(nf, nb);
                    let g = optimise_uniform(&m, &s, pixels, &bx);
                    let edge = (g.nf == bx.nf_min && bx.nf_min > 2)
                        || g.nf == bx.nf_max
                        || (g.nb == bx.nb_min && bx.nb_min > 2)
                        || g.nb == bx.nb_max;
                    (nf, nb) = (g.nf, g.nb);
                    if seen.len() >= 2 {
                        assert_ne!((nf, nb), seen[seen.len() - 2], "a 2-cycle: {seen:?}");
                    }
                    seen.push((nf, nb));
                    if !edge {
                        stopped = true;
                        break;
                    }
                }
                assert!(stopped, "no stop in 16 rounds: {seen:?}");
                let j = j_uniform(&m, &truth, pixels, nf as f64, nb as f64);
                assert!(
                    j <= best.j * 1.1,
                    "case {k} from {start:?}: J {j} against the optimum's {} ({seen:?})",
                    best.j
                );
            }
        }
    }
}
