//! Delete-one-block jackknife over interleaved iteration blocks (docs/noise-model.md §6).
//!
//! Every accumulator keeps its sums in [`BLOCKS`] blocks, iteration i going to block
//! i mod BLOCKS. A statistic theta computed from all blocks and, for each block g, from all
//! blocks but g, gives a bias-corrected value and a standard error that include every
//! nonlinearity of theta (1/L^2 weights taken from the same noisy L, square roots, ratios)
//! and the correlation between pixels that share light paths. Blocks may hold unequal
//! numbers of iterations m_g (n = sum m_g, h_g = n / m_g): the delete-a-group jackknife of
//! Busing, Meijer and van der Leeden (Statistics and Computing 9, 1999),
//!     theta_J = G theta - sum_g (1 - m_g/n) theta_(-g),
//!     pseudo-values  p_g = h_g theta - (h_g - 1) theta_(-g),
//!     var = (1/G) sum_g (p_g - theta_J)^2 / (h_g - 1),
//! which is the ordinary jackknife when all m_g are equal. Its degrees of freedom are G - 1.

/// Interleaved iteration blocks per accumulator.
pub const BLOCKS: usize = 16;

/// A jackknifed value: bias-corrected, with its standard error and the blocks used.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Jack {
    pub value: f64,
    pub se: f64,
    pub groups: usize,
}

/// `full`: theta from all blocks; `minus`: (m_g, theta without block g) for each block that
/// holds iterations (m_g > 0). None with fewer than two such blocks or a non-finite theta.
pub fn jackknife(full: f64, minus: &[(f64, f64)]) -> Option<Jack> {
    let used: Vec<(f64, f64)> = minus.iter().copied().filter(|g| g.0 > 0.0).collect();
    let groups = used.len();
    if groups < 2 || !full.is_finite() || used.iter().any(|g| !g.1.is_finite()) {
        return None;
    }
    let n: f64 = used.iter().map(|g| g.0).sum();
    let gf = groups as f64;
    let value = gf * full - used.iter().map(|&(m, t)| (1.0 - m / n) * t).sum::<f64>();
    let var = used
        .iter()
        .map(|&(m, t)| {
            let h = n / m;
            let p = h * full - (h - 1.0) * t;
            (p - value).powi(2) / (h - 1.0)
        })
        .sum::<f64>()
        / gf;
    Some(Jack {
        value,
        se: var.sqrt(),
        groups,
    })
}

/// P(|T| < 2) for Student's t with `df` degrees of freedom: the coverage that value +- 2 se
/// claims (by numerical integration of the density; df >= 1).
pub fn coverage_of_two_se(df: f64) -> f64 {
    let ln_c =
        ln_gamma((df + 1.0) / 2.0) - ln_gamma(df / 2.0) - 0.5 * (df * std::f64::consts::PI).ln();
    let pdf = |t: f64| (ln_c - (df + 1.0) / 2.0 * (1.0 + t * t / df).ln()).exp();
    let k = 2000;
    let h = 2.0 / (2 * k) as f64;
    let mut s = pdf(0.0) + pdf(2.0);
    for i in 1..2 * k {
        s += pdf(i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    2.0 * s * h / 3.0
}

/// ln Gamma(x) for x > 0 (Lanczos, g = 7, nine terms; 1e-13 relative).
fn ln_gamma(x: f64) -> f64 {
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    for (i, &c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    let t = x + 7.5;
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Purpose, Rng};

    #[test]
    fn t_coverage_matches_tables() {
        // P(|t_15| < 2) = 0.9361; normal limit 0.9545.
        assert!((coverage_of_two_se(15.0) - 0.9361).abs() < 5e-4);
        assert!((coverage_of_two_se(1e6) - 0.9545).abs() < 5e-4);
        assert!((ln_gamma(5.0) - 24f64.ln()).abs() < 1e-12);
    }

    #[test]
    fn equal_blocks_give_the_ordinary_jackknife() {
        // The mean: the jackknife reproduces it and its usual standard error exactly.
        let x = [1.0, 4.0, 2.0, 8.0, 5.0, 7.0];
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        let minus: Vec<(f64, f64)> = x
            .iter()
            .map(|&v| (1.0, (mean * n - v) / (n - 1.0)))
            .collect();
        let j = jackknife(mean, &minus).unwrap();
        let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
        assert!((j.value - mean).abs() < 1e-12);
        assert!((j.se - (var / n).sqrt()).abs() < 1e-12);
        assert!(jackknife(mean, &minus[..1]).is_none());
    }

    /// mean(y) / mean(x)^2 from 16 blocks of one draw each (x uniform on [0.4, 1.6], y
    /// uniform on [0.75, 1.25], independent: theta = 1): the plug-in is biased by about
    /// 3 Var(x) / 16 = 0.0225; the jackknife removes it, and value +- 2 se covers the truth
    /// as often as t with 15 degrees of freedom says. Tolerances: 4 Monte Carlo standard
    /// errors of the mean over the trials, 3 binomial standard deviations for the coverage.
    #[test]
    fn ratio_bias_is_removed_and_coverage_is_honest() {
        let mut r = Rng::new(5, 0, Purpose::PathTracer, 0);
        let trials = 4000;
        let (mut plug, mut jack, mut covered) = (Vec::new(), Vec::new(), 0);
        let truth = 1.0;
        for _ in 0..trials {
            let draws: Vec<(f64, f64)> = (0..16)
                .map(|_| {
                    let x = 0.4 + 1.2 * r.uniform() as f64;
                    let y = 0.75 + 0.5 * r.uniform() as f64;
                    (x, y)
                })
                .collect();
            let (sx, sy) = draws.iter().fold((0.0, 0.0), |a, d| (a.0 + d.0, a.1 + d.1));
            let theta = |sx: f64, sy: f64, n: f64| (sy / n) / (sx / n).powi(2);
            let full = theta(sx, sy, 16.0);
            let minus: Vec<(f64, f64)> = draws
                .iter()
                .map(|d| (1.0, theta(sx - d.0, sy - d.1, 15.0)))
                .collect();
            let j = jackknife(full, &minus).unwrap();
            plug.push(full);
            jack.push(j.value);
            if (j.value - truth).abs() <= 2.0 * j.se {
                covered += 1;
            }
        }
        let stats = |v: &[f64]| {
            let m = v.iter().sum::<f64>() / v.len() as f64;
            let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64;
            (m - truth, (var / v.len() as f64).sqrt())
        };
        let ((pb, pse), (jb, jse)) = (stats(&plug), stats(&jack));
        assert!(
            pb > 4.0 * pse,
            "the plug-in's bias is visible: {pb} (mc se {pse})"
        );
        assert!(jb.abs() < 4.0 * jse, "jackknife bias {jb} (mc se {jse})");
        let p = coverage_of_two_se(15.0);
        let sd = (p * (1.0 - p) / trials as f64).sqrt();
        let c = covered as f64 / trials as f64;
        assert!((c - p).abs() < 3.0 * sd, "coverage {c} against {p}");
    }
}
