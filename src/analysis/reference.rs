//! Error against a reference image, split into the noise the render still has and its bias
//! (docs/noise-model.md §7).
//!
//! Over a region, on luminance Y, with eps = (0.01 mean Y_ref)^2:
//!     rel MSE  = mean_p (Y_p - Yref_p)^2 / (Yref_p^2 + eps)
//!     variance = mean_p Var(Y_p) / (Yref_p^2 + eps),  Var(Y_p) = s_p^2 / n_p
//!     bias^2   = rel MSE - variance - (the reference's own variance, where it is known)
//! E[(Y - Yref)^2] = Var(Y) + bias^2 + Var(Yref) for independent renders, so bias^2 is
//! unbiased for the squared radius bias (plus whatever else differs between the methods).
//! Each is the plug-in value with a standard error from the jackknife over the iteration
//! blocks; bias^2 is reported as computed, also when noise makes it negative.

use crate::noise::{count, jackknife, sum, Accum, BLOCKS};
use anyhow::{bail, Result};
use serde::Serialize;
use std::path::Path;

/// A reference image: luminance per pixel and, for a bdpm EXR, the variance of its mean.
pub struct Reference {
    pub width: u32,
    pub height: u32,
    pub y: Vec<f64>,
    pub var: Option<Vec<f64>>,
    /// Linear RGB per pixel (what the viewer shows as image A).
    pub rgb: Vec<[f32; 3]>,
}

impl Reference {
    /// The current mean image of a run as a reference (the viewer's "pin"): its luminance,
    /// its RGB and the variance of each pixel's mean, as a bdpm EXR of it would carry.
    pub fn from_run(accum: &Accum, width: u32, height: u32) -> Reference {
        let y = accum.iter().map(|a| a.totals().l()).collect();
        let var = accum
            .iter()
            .map(|a| {
                let t = a.totals();
                let n = t.n[count::ALL];
                t.var_measured().map_or(0.0, |v| v / n.max(1.0))
            })
            .collect();
        let rgb = accum
            .iter()
            .map(|a| a.mean_rgb().map(|c| c as f32))
            .collect();
        Reference {
            width,
            height,
            y,
            var: Some(var),
            rgb,
        }
    }
}

/// Read an RGB EXR of the render's size (any renderer's; a bdpm EXR also carries its noise).
pub fn load_reference(path: &Path, width: u32, height: u32) -> Result<Reference> {
    let (w, h) = crate::output::exr::exr_size(path)?;
    if (w as u32, h as u32) != (width, height) {
        bail!(
            "{}: the reference is {w}x{h} but the image is {width}x{height}",
            path.display()
        );
    }
    let chans = crate::output::exr::read_exr(path)?.channels;
    let get = |n: &str| chans.iter().find(|c| c.0 == n).map(|c| &c.1);
    let (Some(r), Some(g), Some(b)) = (get("R"), get("G"), get("B")) else {
        bail!(
            "{}: the reference has no R, G and B channels",
            path.display()
        );
    };
    let mut y = Vec::with_capacity(r.len());
    let mut rgb = Vec::with_capacity(r.len());
    for p in 0..r.len() {
        let (cr, cg, cb) = (r[p], g[p], b[p]);
        if !(cr.is_finite() && cg.is_finite() && cb.is_finite()) || cr < 0.0 || cg < 0.0 || cb < 0.0
        {
            bail!(
                "{}: reference pixel ({}, {}) is ({cr}, {cg}, {cb}): NaN, infinite or negative",
                path.display(),
                p as u32 % width,
                p as u32 / width
            );
        }
        y.push(0.2126 * cr as f64 + 0.7152 * cg as f64 + 0.0722 * cb as f64);
        rgb.push([cr, cg, cb]);
    }
    // bdpm's own EXR: the std of one iteration and the iterations, so Var(mean) is known.
    let var = match (get("sigma.measured"), get("count.iterations")) {
        (Some(s), Some(n)) => Some(
            s.iter()
                .zip(n)
                .map(|(&s, &n)| {
                    if s.is_finite() && n >= 2.0 {
                        (s as f64).powi(2) / n as f64
                    } else {
                        0.0
                    }
                })
                .collect(),
        ),
        _ => None,
    };
    Ok(Reference {
        width,
        height,
        y,
        var,
        rgb,
    })
}

/// Per pixel, the mean luminance less the reference's (the `error.bias` EXR layer; its
/// expectation is the pixel's bias, its noise that of the pixel's mean).
pub fn bias_layer(accum: &Accum, r: &Reference) -> Vec<f32> {
    accum
        .iter()
        .zip(&r.y)
        .map(|(a, &y)| (a.totals().l() - y) as f32)
        .collect()
}

/// A value with its standard error.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ValueSe {
    pub value: Option<f64>,
    pub se: Option<f64>,
}

/// The error of the current mean image over a region against a reference.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ReferenceError {
    pub pixels: usize,
    /// The denominator's floor (0.01 mean Y_ref)^2.
    pub eps: f64,
    pub rel_mse: ValueSe,
    pub variance: ValueSe,
    pub bias2: ValueSe,
    /// The reference's own relative variance, subtracted from bias^2 (None: unknown, the
    /// split assumes a clean reference).
    pub reference_variance: Option<f64>,
}

/// Whether bias^2 stands above the variance by more than twice its standard error, and whether
/// the reference is clean enough to call that bias: Some(true) when it is (its own variance,
/// where known, under a third of bias^2), Some(false) when the reference's own noise could
/// account for it, None when bias^2 does not stand above the variance. The margin of three:
/// a heavy-tailed reference's sample variance understates its variance (a path tracer's
/// fireflies that have not happened yet), and what it understates is left in bias^2.
pub fn bias_over_variance(
    bias2: f64,
    se: f64,
    variance: f64,
    ref_var: Option<f64>,
) -> Option<bool> {
    (bias2 - 2.0 * se > variance).then(|| ref_var.is_none_or(|rv| bias2 > 3.0 * rv))
}

impl ReferenceError {
    /// What the split says to do, when it says something.
    pub fn verdict(&self) -> Option<String> {
        let (b, se, v) = (self.bias2.value?, self.bias2.se?, self.variance.value?);
        match bias_over_variance(b, se, v, self.reference_variance)? {
            true => Some(
                "bias^2 exceeds the variance: more rays no longer help; a smaller radius does"
                    .into(),
            ),
            false => Some(format!(
                "bias^2 exceeds the variance, but the reference's own noise (its variance {:.1e} \
                 against bias^2 {b:.1e}) could account for it: a longer reference tells",
                self.reference_variance.unwrap_or(0.0)
            )),
        }
    }
}

/// The error over the pixels `idx` (all of the region's).
pub fn reference_error(
    accum: &Accum,
    idx: impl Iterator<Item = usize>,
    r: &Reference,
) -> ReferenceError {
    let idx: Vec<usize> = idx.collect();
    let mean_ref = idx.iter().map(|&p| r.y[p]).sum::<f64>() / idx.len().max(1) as f64;
    let eps = (0.01 * mean_ref).powi(2).max(f64::MIN_POSITIVE);
    // Planes never written hold nothing: they are neither read nor left out.
    let written: Vec<usize> = (0..BLOCKS).filter(|&g| accum.written(g)).collect();
    let mut sizes = [0.0f64; BLOCKS];
    for &p in &idx {
        for &g in &written {
            sizes[g] = sizes[g].max(accum.pixel(p).block(g).n[count::ALL] as f64);
        }
    }
    // [mse, variance] from all blocks (index 0) and without block g (g + 1), and the
    // reference's variance; over fixed chunks of pixels in parallel, added in order (the
    // same at any thread count).
    let parts: Vec<([[f64; 2]; BLOCKS + 1], f64)> =
        crate::noise::region::per_chunk(&idx, |chunk| {
            let mut acc = [[0.0f64; 2]; BLOCKS + 1];
            let mut ref_var = 0.0;
            for &p in chunk {
                let a = accum.pixel(p);
                let t = a.totals();
                let w = 1.0 / (r.y[p] * r.y[p] + eps);
                ref_var += r.var.as_ref().map_or(0.0, |v| v[p]) * w;
                for (k, s) in std::iter::once((0, t)).chain(
                    written
                        .iter()
                        .map(|&g| (g + 1, t.minus(&a.block(g).sums()))),
                ) {
                    let n = s.n[count::ALL];
                    if n <= 0.0 {
                        continue;
                    }
                    let y = s.x[sum::S] / n;
                    acc[k][0] += (y - r.y[p]).powi(2) * w;
                    acc[k][1] += s.var_measured().map_or(0.0, |v| v / n) * w;
                }
            }
            (acc, ref_var)
        });
    let mut acc = [[0.0f64; 2]; BLOCKS + 1];
    let mut ref_var = 0.0;
    for (a, v) in parts {
        ref_var += v;
        for k in 0..=BLOCKS {
            acc[k][0] += a[k][0];
            acc[k][1] += a[k][1];
        }
    }
    let np = idx.len().max(1) as f64;
    let ref_var = r.var.as_ref().map(|_| ref_var / np);
    let est = |f: &dyn Fn(&[f64; 2]) -> f64| -> ValueSe {
        if idx.is_empty() {
            return ValueSe::default();
        }
        let full = f(&acc[0]) / np;
        let minus: Vec<(f64, f64)> = (0..BLOCKS)
            .filter(|&g| sizes[g] > 0.0)
            .map(|g| (sizes[g], f(&acc[g + 1]) / np))
            .collect();
        // The plug-in value (the error of the image as it is: a jackknifed squared error
        // would subtract the very variance the split reports), with the jackknife's se.
        ValueSe {
            value: Some(full),
            se: jackknife::jackknife(full, &minus).map(|j| j.se),
        }
    };
    // The accumulators are sums over pixels (est divides by their number): so is this.
    let rv = ref_var.unwrap_or(0.0) * np;
    ReferenceError {
        pixels: idx.len(),
        eps,
        rel_mse: est(&|a| a[0]),
        variance: est(&|a| a[1]),
        bias2: est(&|a| a[0] - a[1] - rv),
        reference_variance: ref_var,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_split_adds_up_and_takes_out_the_references_own_variance() {
        // Four pixels, five iterations each of known values.
        let mut accum = Accum::new(4);
        for p in 0..4 {
            for i in 0..5u64 {
                let s = 1.0 + 0.1 * p as f64 + 0.05 * i as f64;
                accum.add_image_only(p, i, [s; 3], s);
            }
        }
        let var_ref = [0.01, 0.02, 0.0, 0.04];
        let r = Reference {
            width: 2,
            height: 2,
            y: vec![1.0, 1.2, 1.1, 1.5],
            var: Some(var_ref.to_vec()),
            rgb: vec![[0.0; 3]; 4],
        };
        let e = reference_error(&accum, 0..4, &r);
        let eps = e.eps;
        let (mut mse, mut var, mut rv) = (0.0, 0.0, 0.0);
        for p in 0..4 {
            let w = 1.0 / (r.y[p] * r.y[p] + eps);
            let t = accum[p].totals();
            let y = t.x[sum::S] / 5.0;
            mse += (y - r.y[p]).powi(2) * w / 4.0;
            var += t.var_measured().unwrap() / 5.0 * w / 4.0;
            rv += var_ref[p] * w / 4.0;
        }
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs().max(1e-300);
        assert!(close(e.rel_mse.value.unwrap(), mse));
        assert!(close(e.variance.value.unwrap(), var));
        assert!(close(e.reference_variance.unwrap(), rv));
        assert!(close(e.bias2.value.unwrap(), mse - var - rv));
    }

    #[test]
    fn bias_is_called_only_above_the_variance_and_the_references_noise() {
        // Within two standard errors of the variance: nothing to say.
        assert_eq!(bias_over_variance(1.1, 0.1, 1.0, None), None);
        // Clearly above, a clean reference (or one assumed clean): bias.
        assert_eq!(bias_over_variance(2.0, 0.1, 1.0, None), Some(true));
        assert_eq!(bias_over_variance(2.0, 0.1, 1.0, Some(0.5)), Some(true));
        // Above, but the reference's own variance is more than a third of it.
        assert_eq!(bias_over_variance(2.0, 0.1, 1.0, Some(0.7)), Some(false));
    }
}
