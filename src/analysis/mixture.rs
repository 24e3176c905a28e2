//! The pilot pays for itself: iterations of one estimator run at different counts, combined
//! with the weights the law gives them (docs/noise-model.md §5.1).
//!
//! Every iteration at the same radius is an unbiased sample of the same pixel values,
//! whatever its counts; only its variance differs, V(NF, n) = A/(NF n) + B/n + F/NF over
//! the region (the law's sums). The pilot's iterations (a 3x3 design of counts) and those of
//! the render after it (one set of counts) are two means, of variance
//!     V_pilot = (1/N_p^2) sum_i V(c_i),   V_final = V(c_final) / N_f,
//! and their inverse-variance combination w P + (1 - w) F, w = V_final / (V_pilot + V_final),
//! has the variance w^2 V_pilot + (1 - w)^2 V_final, below either alone. The weights come
//! from the region's sums, one pair for the whole image: weights from a pixel's own noisy
//! moments would correlate with its values and bias the image.

use crate::analysis::optimise::Sums;
use crate::render::Renderer;

/// The pilot's part of a render: every pixel's RGB sum and each iteration's counts.
#[derive(Clone, Debug)]
pub struct Segment {
    pub rgb: Vec<[f64; 3]>,
    /// (NF, NB) of each iteration.
    pub counts: Vec<(f64, f64)>,
}

impl Segment {
    /// What `r` holds so far (a pilot renderer, all of whose iterations are its pilot's).
    pub fn of(r: &Renderer) -> Segment {
        let pixels = (r.width as f64 * r.height as f64).max(1.0);
        Segment {
            rgb: r.accum.iter().map(|a| a.rgb).collect(),
            counts: r
                .history
                .iter()
                .map(|st| (st.nf as f64, st.counts.camera_paths as f64 / pixels))
                .collect(),
        }
    }
}

/// The combination of a pilot segment with the iterations rendered after it.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Mixture {
    /// Iterations of the pilot and after it.
    pub pilot_iterations: u64,
    pub final_iterations: u64,
    /// The pilot's weight w in the image.
    pub pilot_weight: f64,
    /// The region's mean relative variance of each mean and of the combination (law-predicted,
    /// per pixel).
    pub variance_pilot: f64,
    pub variance_final: f64,
    pub variance_mixture: f64,
    /// The combined image, linear RGB.
    #[serde(skip)]
    pub image: Vec<[f32; 3]>,
}

/// V(NF, n) of the region's sums.
fn v(s: &Sums, (nf, n): (f64, f64)) -> f64 {
    s.a / (nf * n) + s.b / n + s.f / nf
}

/// The pilot weight and the three variances: `pilot` counts, `n_final` iterations at
/// `final_counts`.
pub fn weights(
    s: &Sums,
    pilot: &[(f64, f64)],
    final_counts: (f64, f64),
    n_final: u64,
) -> (f64, [f64; 3]) {
    let np = pilot.len() as f64;
    let vp = if np > 0.0 {
        pilot.iter().map(|&c| v(s, c)).sum::<f64>() / (np * np)
    } else {
        f64::INFINITY
    };
    let vf = if n_final > 0 {
        v(s, final_counts) / n_final as f64
    } else {
        f64::INFINITY
    };
    let w = match (vp.is_finite(), vf.is_finite()) {
        (true, true) if vp + vf > 0.0 => vf / (vp + vf),
        (true, true) => np / (np + n_final as f64),
        (true, false) => 1.0,
        _ => 0.0,
    };
    let vm = if w >= 1.0 {
        vp
    } else if w <= 0.0 {
        vf
    } else {
        w * w * vp + (1.0 - w) * (1.0 - w) * vf
    };
    (w, [vp, vf, vm])
}

/// Combine the pilot segment `pilot` with what `r` rendered after it at its current counts
/// (uniform, or an NB map taken at its mean), weighted by the region's sums `s`.
pub fn combine(r: &Renderer, pilot: &Segment, s: &Sums) -> Mixture {
    let np = pilot.counts.len() as u64;
    let nf_total = r.iteration.saturating_sub(np);
    // (an NB map's mean: the weights only set how much each part counts, and any pair of
    // weights leaves the image unbiased)
    let c = (r.settings.nf as f64, r.settings.mean_nb());
    let (w, v) = weights(s, &pilot.counts, c, nf_total);
    let [vp, vf, vm] = v.map(|x| x / s.pixels.max(1) as f64);
    let (inv_p, inv_f) = (1.0 / np.max(1) as f64, 1.0 / nf_total.max(1) as f64);
    let image = r
        .accum
        .iter()
        .zip(&pilot.rgb)
        .map(|(a, p)| {
            std::array::from_fn(|k| {
                let fin = a.rgb[k] - p[k];
                (w * p[k] * inv_p + (1.0 - w) * fin * inv_f) as f32
            })
        })
        .collect();
    Mixture {
        pilot_iterations: np,
        final_iterations: nf_total,
        pilot_weight: w,
        variance_pilot: vp,
        variance_final: vf,
        variance_mixture: vm,
        image,
    }
}

/// The relative MSE against `reference` over the region `roi` of the image `combine` makes
/// (`reference::image_rel_mse`, weighted as the error split weighs).
pub fn rel_mse(
    r: &Renderer,
    pilot: &Segment,
    s: &Sums,
    roi: [u32; 4],
    reference: &crate::analysis::reference::Reference,
) -> Option<f64> {
    let m = combine(r, pilot, s);
    let y: Vec<f64> = m
        .image
        .iter()
        .map(|c| 0.2126 * c[0] as f64 + 0.7152 * c[1] as f64 + 0.0722 * c[2] as f64)
        .collect();
    let idx: Vec<usize> = r.roi_pixels(roi).collect();
    crate::analysis::reference::image_rel_mse(&y, &idx, reference)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_variance_weights_beat_either_part() {
        // The pilot's mean has variance 1/4 of a unit, the final's 1/12: w = 0.25, and the
        // mixture's variance 1/16 is below both.
        let s = Sums {
            a: 0.0,
            b: 1.0,
            f: 0.0,
            pixels: 1,
        };
        let pilot = vec![(1.0, 1.0); 4];
        let (w, [vp, vf, vm]) = weights(&s, &pilot, (1.0, 1.0), 12);
        assert!((vp - 0.25).abs() < 1e-12 && (vf - 1.0 / 12.0).abs() < 1e-12);
        assert!((w - 0.25).abs() < 1e-12);
        assert!((vm - 1.0 / 16.0).abs() < 1e-12);
        // Nothing rendered after the pilot: the pilot alone; no pilot: the final alone.
        assert_eq!(weights(&s, &pilot, (1.0, 1.0), 0).0, 1.0);
        assert_eq!(weights(&s, &[], (1.0, 1.0), 12).0, 0.0);
        // A pilot at a quarter of the camera paths is worth a quarter as much per
        // iteration: w = (1/12) / (1/1 + 1/12) for 4 iterations at n = 1/4 of n = 1.
        let quarter = vec![(1.0, 0.25); 4];
        let (w, _) = weights(&s, &quarter, (1.0, 1.0), 12);
        assert!((w - (1.0 / 12.0) / (1.0 + 1.0 / 12.0)).abs() < 1e-12);
    }
}
