//! Error against a reference image, split into the noise the render still has and its bias
//! (docs/noise-model.md §7).
//!
//! Over a region, on luminance Y, with eps = (0.01 mean Y_ref)^2 and a weight w_p per pixel:
//!     rel MSE   = mean_p w_p (Y_p - Yref_p)^2
//!     variance  = mean_p w_p Var(Y_p),  Var(Y_p) = s_p^2 / n_p
//!     reference = mean_p w_p c_p Var(Yref_p)   (the reference's part, where it is known)
//!     bias^2    = rel MSE - variance - reference
//! so the printed parts add up. E[(Y - Yref)^2] = Var(Y) + c Var(Yref) + bias^2, with c = 1
//! for an independent reference and c = 1 - 2 m/n for an earlier state of the same run (m of
//! its n iterations are the reference's: B - A then shares A's samples).
//!
//! The weight is 1 / (Yref_p^2 + eps) for a reference whose noise is unknown (taken as
//! noise-free: another renderer's converged image). For a noisy reference that weight
//! would favour the pixels where the reference happens to be low, where (Y - Yref)^2 is
//! high: bias^2 would come out positive where there is none. Its weight is therefore taken
//! from the reference's 3x3 neighbourhood without the pixel itself, which its own noise
//! does not enter.
//!
//! Each part is the plug-in value with a standard error from the jackknife over the
//! iteration blocks; bias^2 is reported as computed, also when noise makes it negative.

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
    /// Iterations per pixel of a bdpm reference (the nested split needs them).
    pub iters: Option<Vec<f64>>,
    /// Why the reference's own variance is unknown, where it is a bdpm image.
    pub var_unknown: Option<&'static str>,
    /// The header attributes of a bdpm EXR (seed, counts, scene, ...), to tell whether it is
    /// an earlier state of the run it is compared with.
    pub origin: Vec<(String, String)>,
    /// Linear RGB per pixel (what the viewer shows as image A).
    pub rgb: Vec<[f32; 3]>,
}

/// How a reference relates to the render it is compared with.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Relation {
    /// Its noise unknown: taken as noise-free (another renderer's converged image).
    Clean,
    /// An independent render whose noise is known (a bdpm EXR of another seed).
    Independent,
    /// An earlier state of the same run (the viewer's pin; a bdpm EXR of the same scene,
    /// seed and settings with fewer iterations): the split measures the bias relative to
    /// it, which is zero for the same method.
    Nested,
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
        let iters = accum.iter().map(|a| a.totals().n[count::ALL]).collect();
        Reference {
            width,
            height,
            y,
            var: Some(var),
            iters: Some(iters),
            var_unknown: None,
            origin: Vec::new(),
            rgb,
        }
    }

    /// Refuses a reference that is zero over the whole region [x0, y0, x1, y1): the relative
    /// error would be undefined.
    pub fn check_region(&self, roi: [u32; 4], path: &Path) -> Result<()> {
        let any = (roi[1]..roi[3])
            .any(|y| (roi[0]..roi[2]).any(|x| self.y[(y * self.width + x) as usize] > 0.0));
        if !any {
            bail!(
                "{}: the reference is zero over the whole region [{}, {}) x [{}, {}): no relative error is defined",
                path.display(),
                roi[0],
                roi[2],
                roi[1],
                roi[3]
            );
        }
        Ok(())
    }

    /// Whether this bdpm reference is an earlier state of `r`: the same scene, seed,
    /// settings and first iteration, and no more iterations.
    pub fn nested_in(&self, r: &crate::render::Renderer) -> bool {
        let get = |k: &str| {
            self.origin
                .iter()
                .find(|(n, _)| n == k)
                .map(|(_, v)| v.as_str())
        };
        let num = |k: &str| get(k).and_then(|v| v.parse::<f64>().ok());
        let s = &r.settings;
        let est = s.estimator.name();
        get("scene").map(crate::output::exr::scene_identity)
            == Some(crate::output::exr::scene_identity(&r.scene.name))
            && get("seed") == Some(s.seed.to_string().as_str())
            && get("first_iteration") == Some(r.first_iteration.to_string().as_str())
            && get("estimator") == Some(est)
            && get("integrator") == Some(format!("{:?}", s.integrator).to_lowercase().as_str())
            && num("nf") == Some(s.nf as f64)
            && num("nb") == Some(s.nb as f64)
            && num("radius") == Some(s.radius as f64)
            && num("diffuse_depth") == Some(s.diffuse_depth as f64)
            && num("max_length") == Some(s.max_length as f64)
            && num("iterations").is_some_and(|n| n <= r.iterations_run() as f64)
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
    let contents = crate::output::exr::read_exr(path)?;
    let chans = &contents.channels;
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
    // bdpm's own EXR: the std of one iteration and the iterations, so Var(mean) is known
    // where every pixel has two iterations or more.
    let origin = contents.attributes.clone();
    let (mut var, mut iters, mut var_unknown) = (None, None, None);
    if let (Some(s), Some(n)) = (get("sigma.measured"), get("count.iterations")) {
        iters = Some(n.iter().map(|&x| x as f64).collect());
        if n.iter().any(|&x| x < 2.0) {
            var_unknown = Some("fewer than two iterations: its spread is not measured");
        } else {
            var = Some(
                s.iter()
                    .zip(n)
                    .map(|(&s, &n)| {
                        if s.is_finite() {
                            (s as f64).powi(2) / n as f64
                        } else {
                            0.0
                        }
                    })
                    .collect(),
            );
        }
    }
    Ok(Reference {
        width,
        height,
        y,
        var,
        iters,
        var_unknown,
        origin,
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
    /// The reference's part of the expected MSE, subtracted from bias^2: its own variance
    /// (independent), or (1 - 2m/n) times it (nested); None: unknown, the split assumes a
    /// clean reference.
    pub reference_variance: Option<f64>,
    pub relation: Relation,
    /// Why the reference's variance is unknown, where it is a bdpm image.
    #[serde(skip)]
    pub reference_variance_unknown: Option<&'static str>,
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
        // Against an earlier state of the same run there is no bias to call.
        if self.relation == Relation::Nested {
            return None;
        }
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

/// The weights of the split: 1 / (Yref^2 + eps) for a clean reference; for a noisy one the
/// same of the mean of its 3x3 neighbours without the pixel (its own noise left out).
fn weights(r: &Reference, idx: &[usize], eps: f64, clean: bool) -> Vec<f64> {
    if clean {
        idx.iter().map(|&p| 1.0 / (r.y[p] * r.y[p] + eps)).collect()
    } else {
        neighbour_weights(&r.y, r.width, r.height, idx, eps)
    }
}

/// The relative MSE of an image given as luminance per pixel (`y`, the whole image) over the
/// pixels `idx` against `r`, weighted as `reference_error` weighs (its `rel_mse`, the
/// reference's own noise included): for an image that is not a run's plain mean, such as the
/// pilot kept (`analysis::mixture`), whose variance the split cannot measure.
pub fn image_rel_mse(y: &[f64], idx: &[usize], r: &Reference) -> Option<f64> {
    let mean_ref = idx.iter().map(|&p| r.y[p]).sum::<f64>() / idx.len().max(1) as f64;
    if idx.is_empty() || mean_ref <= 0.0 || y.len() != r.y.len() {
        return None;
    }
    let eps = (0.01 * mean_ref).powi(2).max(f64::MIN_POSITIVE);
    let wts = weights(r, idx, eps, r.var.is_none());
    let sum: f64 = idx
        .iter()
        .zip(&wts)
        .map(|(&p, w)| w * (y[p] - r.y[p]).powi(2))
        .sum();
    Some(sum / idx.len() as f64)
}

/// 1 / (m_p^2 + eps) with m_p the mean of image `y`'s 3x3 neighbours of pixel p without p
/// itself (p's own value where it has none): a weight its own noise does not enter.
pub fn neighbour_weights(y: &[f64], width: u32, height: u32, idx: &[usize], eps: f64) -> Vec<f64> {
    let (w, h) = (width as usize, height as usize);
    idx.iter()
        .map(|&p| {
            let (x0, y0) = (p % w, p / w);
            let (mut s, mut n) = (0.0, 0.0);
            for yy in y0.saturating_sub(1)..(y0 + 2).min(h) {
                for xx in x0.saturating_sub(1)..(x0 + 2).min(w) {
                    if (xx, yy) != (x0, y0) {
                        s += y[yy * w + xx];
                        n += 1.0;
                    }
                }
            }
            let m = if n > 0.0 { s / n } else { y[p] };
            1.0 / (m * m + eps)
        })
        .collect()
}

/// The error over the pixels `idx` (all of the region's); `nested`: the reference is an
/// earlier state of this run (`Reference::nested_in`, the viewer's pin). Fails where the
/// reference is zero over the whole region (no relative error is defined).
pub fn reference_error(
    accum: &Accum,
    idx: impl Iterator<Item = usize>,
    r: &Reference,
    nested: bool,
) -> Result<ReferenceError> {
    // Long: one pass over the pixels accumulates every part of the split for every jackknife
    // replicate; the parts must use the same weights to add up.
    let idx: Vec<usize> = idx.collect();
    let mean_ref = idx.iter().map(|&p| r.y[p]).sum::<f64>() / idx.len().max(1) as f64;
    if !idx.is_empty() && mean_ref <= 0.0 {
        bail!("the reference is zero over the whole region: no relative error is defined");
    }
    let eps = (0.01 * mean_ref).powi(2).max(f64::MIN_POSITIVE);
    let relation = match (&r.var, nested) {
        (None, _) => Relation::Clean,
        (Some(_), false) => Relation::Independent,
        (Some(_), true) => Relation::Nested,
    };
    let wts = weights(r, &idx, eps, relation == Relation::Clean);
    // Planes never written hold nothing: they are neither read nor left out.
    let written: Vec<usize> = (0..BLOCKS).filter(|&g| accum.written(g)).collect();
    let mut sizes = [0.0f64; BLOCKS];
    for &p in &idx {
        for &g in &written {
            sizes[g] = sizes[g].max(accum.pixel(p).block(g).n[count::ALL] as f64);
        }
    }
    // [mse, variance, the reference's part] from all blocks (index 0) and without block g
    // (g + 1), and whether a pixel's variance is unmeasured (fewer than two iterations);
    // over fixed chunks of pixels in parallel, added in order (the same at any thread
    // count).
    let pos: Vec<usize> = (0..idx.len()).collect();
    // The jackknife over the render's blocks holds the reference fixed: its own noise adds
    // to the variance of the squared error, per pixel Var[(d + e)^2] = 2 v^2 + 4 v d^2 for
    // a noise e of variance v on a difference d (d^2 estimated as (Y - Yref)^2 less its
    // noise), summed over the pixels as if they were independent.
    let parts: Vec<([[f64; 3]; BLOCKS + 1], bool, f64)> =
        crate::noise::region::per_chunk(&pos, |chunk| {
            let mut acc = [[0.0f64; 3]; BLOCKS + 1];
            let mut unmeasured = false;
            let mut ref_noise = 0.0;
            for &q in chunk {
                let p = idx[q];
                let a = accum.pixel(p);
                let t = a.totals();
                let w = wts[q];
                let rv = r.var.as_ref().map_or(0.0, |v| v[p]);
                let m = r.iters.as_ref().map_or(0.0, |v| v[p]);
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
                    match s.var_measured() {
                        Some(v) => acc[k][1] += v / n * w,
                        None if k == 0 => unmeasured = true,
                        None => {}
                    }
                    let c = if nested {
                        (1.0 - 2.0 * m / n).max(-1.0)
                    } else {
                        1.0
                    };
                    acc[k][2] += c * rv * w;
                    if k == 0 && rv > 0.0 {
                        let v = c.abs() * rv;
                        let noise = s.var_measured().map_or(0.0, |x| x / n) + c * rv;
                        let d2 = ((y - r.y[p]).powi(2) - noise).max(0.0);
                        ref_noise += w * w * (2.0 * v * v + 4.0 * v * d2);
                    }
                }
            }
            (acc, unmeasured, ref_noise)
        });
    let mut acc = [[0.0f64; 3]; BLOCKS + 1];
    let mut unmeasured = false;
    let mut ref_noise = 0.0;
    for (a, u, rn) in parts {
        unmeasured |= u;
        ref_noise += rn;
        for k in 0..=BLOCKS {
            for j in 0..3 {
                acc[k][j] += a[k][j];
            }
        }
    }
    let np = idx.len().max(1) as f64;
    let ref_se2 = ref_noise / (np * np);
    let est = |f: &dyn Fn(&[f64; 3]) -> f64, with_ref: bool| -> ValueSe {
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
        let extra = if with_ref { ref_se2 } else { 0.0 };
        ValueSe {
            value: Some(full),
            se: jackknife::jackknife(full, &minus).map(|j| (j.se * j.se + extra).sqrt()),
        }
    };
    // A variance that is not measured everywhere (one iteration) is unknown, and so is
    // what would be left of the error as bias.
    let unknown = ValueSe::default();
    Ok(ReferenceError {
        pixels: idx.len(),
        eps,
        rel_mse: est(&|a| a[0], true),
        variance: if unmeasured {
            unknown
        } else {
            est(&|a| a[1], false)
        },
        bias2: if unmeasured {
            unknown
        } else {
            est(&|a| a[0] - a[1] - a[2], true)
        },
        reference_variance: r.var.as_ref().map(|_| acc[0][2] / np),
        relation,
        reference_variance_unknown: r.var_unknown,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn four_pixels(iters: u64) -> Accum {
        let mut accum = Accum::new(4);
        for p in 0..4 {
            for i in 0..iters {
                let s = 1.0 + 0.1 * p as f64 + 0.05 * i as f64;
                accum.add_image_only(p, i, [s; 3], s);
            }
        }
        accum
    }

    fn two_by_two(var: Option<Vec<f64>>) -> Reference {
        Reference {
            width: 2,
            height: 2,
            y: vec![1.0, 1.2, 1.1, 1.5],
            iters: var.as_ref().map(|_| vec![2.0; 4]),
            var,
            var_unknown: None,
            origin: Vec::new(),
            rgb: vec![[0.0; 3]; 4],
        }
    }

    /// The printed parts add up, with the weights the reference's kind calls for: its own
    /// value for a clean one (the split as it always was), its neighbours' for a noisy one;
    /// the nested part is (1 - 2m/n) times the reference's variance.
    #[test]
    fn the_split_adds_up_and_takes_out_the_references_own_part() {
        let accum = four_pixels(5);
        let var_ref = vec![0.01, 0.02, 0.0, 0.04];
        for (var, nested) in [
            (None, false),
            (Some(var_ref.clone()), false),
            (Some(var_ref.clone()), true),
        ] {
            let r = two_by_two(var.clone());
            let e = reference_error(&accum, 0..4, &r, nested).unwrap();
            let eps = e.eps;
            let (mut mse, mut v, mut rv) = (0.0, 0.0, 0.0);
            for p in 0..4 {
                // In a 2x2 image every pixel's neighbours are the other three.
                let yw = if var.is_none() {
                    r.y[p]
                } else {
                    (r.y.iter().sum::<f64>() - r.y[p]) / 3.0
                };
                let w = 1.0 / (yw * yw + eps);
                let t = accum[p].totals();
                let y = t.x[sum::S] / 5.0;
                mse += (y - r.y[p]).powi(2) * w / 4.0;
                v += t.var_measured().unwrap() / 5.0 * w / 4.0;
                let c = if nested { 1.0 - 2.0 * 2.0 / 5.0 } else { 1.0 };
                rv += c * var_ref[p] * w / 4.0;
            }
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs().max(1e-300);
            assert!(close(e.rel_mse.value.unwrap(), mse));
            assert!(close(e.variance.value.unwrap(), v));
            let rv = if var.is_some() { rv } else { 0.0 };
            assert_eq!(e.reference_variance.is_some(), var.is_some());
            assert!(close(e.reference_variance.unwrap_or(0.0), rv));
            assert!(close(e.bias2.value.unwrap(), mse - v - rv));
            let sum = e.variance.value.unwrap()
                + e.reference_variance.unwrap_or(0.0)
                + e.bias2.value.unwrap();
            assert!(close(sum, e.rel_mse.value.unwrap()), "the parts add up");
        }
    }

    /// One iteration measures no variance: neither the variance nor bias^2 is claimed. A
    /// reference that is zero over the region has no relative error.
    #[test]
    fn degenerate_inputs_claim_nothing() {
        let e = reference_error(&four_pixels(1), 0..4, &two_by_two(None), false).unwrap();
        assert!(e.rel_mse.value.is_some());
        assert_eq!(e.variance.value, None);
        assert_eq!(e.bias2.value, None);
        let mut zero = two_by_two(None);
        zero.y = vec![0.0; 4];
        assert!(reference_error(&four_pixels(3), 0..4, &zero, false).is_err());
        assert!(zero.check_region([0, 0, 2, 2], Path::new("z.exr")).is_err());
        assert!(two_by_two(None)
            .check_region([0, 0, 2, 2], Path::new("r.exr"))
            .is_ok());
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
