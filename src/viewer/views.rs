//! Display images derived from a snapshot: exposure and tone mapping for the image, the
//! RGB component map, and false colour for the scalar maps. Display-side only: nothing here
//! re-renders.

use super::worker::Snapshot;
use crate::output::figures::{percentile, relative_terms, srgb8};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ViewMode {
    Image,
    Components,
    SigmaMeasured,
    SigmaPredicted,
    Ratio,
    NbMap,
    Starvation,
    Interaction,
    Camera,
    Light,
    Tails,
    /// B - A over A, per pixel (A: the reference or pinned image).
    Difference,
    /// (B - A) over the noise of that difference: beyond +-2, more than noise (a bias).
    BiasZ,
    /// Estimated bias^2 over the variance, without a reference (the nested radii).
    BiasRatio,
}

impl ViewMode {
    pub const ALL: [ViewMode; 14] = [
        ViewMode::Image,
        ViewMode::Components,
        ViewMode::SigmaMeasured,
        ViewMode::SigmaPredicted,
        ViewMode::Ratio,
        ViewMode::NbMap,
        ViewMode::Starvation,
        ViewMode::Interaction,
        ViewMode::Camera,
        ViewMode::Light,
        ViewMode::Tails,
        ViewMode::Difference,
        ViewMode::BiasZ,
        ViewMode::BiasRatio,
    ];

    pub fn label(&self) -> &'static str {
        match self {
            ViewMode::Image => "Image",
            ViewMode::Components => "Components (RGB)",
            ViewMode::SigmaMeasured => "Measured sigma",
            ViewMode::SigmaPredicted => "Predicted sigma",
            ViewMode::Ratio => "Predicted / measured",
            ViewMode::NbMap => "NB map",
            ViewMode::Starvation => "Starvation",
            ViewMode::Interaction => "Interaction term",
            ViewMode::Camera => "Camera term",
            ViewMode::Light => "Light term",
            ViewMode::Tails => "Reliability (tail shape k)",
            ViewMode::Difference => "B - A (relative)",
            ViewMode::BiasZ => "B - A over its noise (bias)",
            ViewMode::BiasRatio => "Bias² / variance (estimated)",
        }
    }

    /// Keyboard shortcut digit.
    pub fn key(&self) -> usize {
        ViewMode::ALL.iter().position(|m| m == self).unwrap_or(0)
    }
}

/// The colour of pixels with no value (no signal, or not estimable yet).
pub const NO_DATA: [u8; 3] = [40, 40, 40];

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ToneMap {
    Clamp,
    Reinhard,
    Filmic,
}

/// The colour scale of a scalar view: value range and how it maps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ColourBar {
    pub lo: f32,
    pub hi: f32,
    /// Diverging (blue-white-red around 0 or 1) instead of sequential.
    pub diverging: bool,
    pub log2: bool,
    pub unit: &'static str,
}

/// A perceptual sequential ramp (viridis-like control points).
pub fn sequential(t: f32) -> [u8; 3] {
    const C: [[f32; 3]; 6] = [
        [0.267, 0.005, 0.329],
        [0.230, 0.322, 0.546],
        [0.128, 0.567, 0.551],
        [0.369, 0.789, 0.383],
        [0.741, 0.873, 0.150],
        [0.993, 0.906, 0.144],
    ];
    ramp(&C, t)
}

/// Blue - white - red for signed quantities, t in [0, 1] with 0.5 neutral.
pub fn diverging(t: f32) -> [u8; 3] {
    const C: [[f32; 3]; 3] = [[0.23, 0.30, 0.75], [0.95, 0.95, 0.95], [0.71, 0.02, 0.15]];
    ramp(&C, t)
}

fn ramp(c: &[[f32; 3]], t: f32) -> [u8; 3] {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (c.len() - 1) as f32;
    let i = (x.floor() as usize).min(c.len() - 2);
    let f = x - i as f32;
    let mut o = [0u8; 3];
    for k in 0..3 {
        o[k] = ((c[i][k] * (1.0 - f) + c[i + 1][k] * f) * 255.0 + 0.5) as u8;
    }
    o
}

fn tone(x: f32, tm: ToneMap) -> f32 {
    match tm {
        ToneMap::Clamp => x,
        ToneMap::Reinhard => x / (1.0 + x),
        ToneMap::Filmic => {
            // Narkowicz's ACES fit
            let (a, b, c, d, e) = (2.51, 0.03, 2.43, 0.59, 0.14);
            (x * (a * x + b)) / (x * (c * x + d) + e)
        }
    }
}

/// Per-pixel scalar of a scalar view (NaN where undefined).
pub fn scalar(s: &Snapshot, mode: ViewMode, p: usize) -> f32 {
    let n = &s.noise.get(p);
    let rel = |v: Option<f64>| {
        if n.l > 0.0 {
            v.map_or(f32::NAN, |x| (x.max(0.0).sqrt() / n.l) as f32)
        } else {
            f32::NAN
        }
    };
    match mode {
        ViewMode::SigmaMeasured => rel(n.var_measured),
        ViewMode::SigmaPredicted => rel(n.var_predicted),
        ViewMode::Ratio => match (n.var_predicted, n.var_measured) {
            (Some(a), Some(b)) if b > 0.0 => (a.max(0.0) / b).sqrt() as f32,
            _ => f32::NAN,
        },
        ViewMode::NbMap => s.nb[p] as f32,
        ViewMode::Starvation => s.starvation.as_ref().map_or(f32::NAN, |v| v[p]),
        ViewMode::Interaction => rel(n.terms.map(|t| t[0])),
        ViewMode::Camera => rel(n.terms.map(|t| t[1])),
        ViewMode::Light => rel(n.terms.map(|t| t[2])),
        // The heaviest of the three terms' tails (NaN: not yet diagnosable).
        ViewMode::Tails => s.tail_map.as_ref().map_or(f32::NAN, |t| {
            t[p].iter()
                .copied()
                .filter(|k| !k.is_nan())
                .fold(f32::NAN, f32::max)
        }),
        ViewMode::Difference => s.reference.as_ref().map_or(f32::NAN, |a| {
            let ya = a.data.y[p];
            if ya > 0.0 {
                ((n.l - ya) / ya) as f32
            } else {
                f32::NAN
            }
        }),
        ViewMode::BiasZ => s.reference.as_ref().map_or(f32::NAN, |a| {
            let vb = n.var_measured.map(|v| v / n.iterations.max(1.0));
            let va = a.data.var.as_ref().map_or(0.0, |v| v[p]);
            match vb {
                Some(vb) if vb + va > 0.0 => ((n.l - a.data.y[p]) / (vb + va).sqrt()) as f32,
                _ => f32::NAN,
            }
        }),
        ViewMode::BiasRatio => s.bias_map.as_ref().map_or(f32::NAN, |m| m[p]),
        ViewMode::Image | ViewMode::Components => f32::NAN,
    }
}

/// RGBA8 of a linear RGB image, exposed and tone mapped.
pub fn image_rgba(image: &[[f32; 3]], exposure_stops: f32, tm: ToneMap) -> Vec<u8> {
    let k = 2f32.powf(exposure_stops);
    let mut out = Vec::with_capacity(image.len() * 4);
    for c in image {
        for x in c {
            out.push(srgb8(tone(x * k, tm)));
        }
        out.push(255);
    }
    out
}

/// RGBA8 pixels of a view, with its colour bar (scalar views) and the component scale.
pub fn render(
    s: &Snapshot,
    mode: ViewMode,
    exposure_stops: f32,
    tm: ToneMap,
) -> (Vec<u8>, Option<ColourBar>, f32) {
    // Long: one match arm per view mode, each a few lines.
    let n = s.image.len();
    let mut out = Vec::with_capacity(n * 4);
    match mode {
        ViewMode::Image => (image_rgba(&s.image, exposure_stops, tm), None, 0.0),
        ViewMode::Components => {
            // One shared scale for the three terms, as in the paper's Fig. 3.
            let scale = percentile(
                s.noise.iter().flat_map(|p| relative_terms(&p).into_iter()),
                0.99,
            );
            for p in s.noise.iter() {
                if p.l > 0.0 {
                    for x in relative_terms(&p) {
                        out.push(srgb8(x / scale));
                    }
                } else {
                    // No signal: relative noise is undefined there.
                    out.extend_from_slice(&NO_DATA);
                }
                out.push(255);
            }
            (out, None, scale)
        }
        _ => {
            let vals: Vec<f32> = (0..n).map(|p| scalar(s, mode, p)).collect();
            let bar = match mode {
                ViewMode::Ratio => ColourBar {
                    lo: 0.5,
                    hi: 2.0,
                    diverging: true,
                    log2: true,
                    unit: "predicted / measured sigma",
                },
                ViewMode::Starvation => {
                    let m = percentile(vals.iter().map(|v| v.abs()), 0.95).max(0.25);
                    ColourBar { lo: -m, hi: m, diverging: true, log2: false, unit: "log2 of the pixel's best NF:NB over the image's (red: light paths short)" }
                }
                ViewMode::Tails => ColourBar {
                    lo: 0.0,
                    hi: 1.0,
                    diverging: false,
                    log2: false,
                    unit: if s.tail_map.is_some() {
                        "tail shape k of the heaviest term, 8x8 tiles (above 0.7: the estimate is dominated by a few paths; grey: too few draws)"
                    } else {
                        "computing the tail shapes (kept current only while this view is shown)..."
                    },
                },
                ViewMode::Difference => {
                    let m = percentile(vals.iter().map(|v| v.abs()), 0.98).max(1e-3);
                    ColourBar {
                        lo: -m,
                        hi: m,
                        diverging: true,
                        log2: false,
                        unit: if s.reference.is_some() {
                            "(B - A) / A: the live render's difference from image A (noise plus bias; grey: no value)"
                        } else {
                            "no image A: load a reference or pin the render (Reference panel)"
                        },
                    }
                }
                ViewMode::BiasZ => ColourBar {
                    lo: -4.0,
                    hi: 4.0,
                    diverging: true,
                    log2: false,
                    unit: if s.reference.is_some() {
                        "(B - A) / sqrt(Var B + Var A): noise alone stays within +-2; coherent colour beyond it is bias"
                    } else {
                        "no image A: load a reference or pin the render (Reference panel)"
                    },
                },
                ViewMode::BiasRatio => ColourBar {
                    lo: 1.0 / 16.0,
                    hi: 16.0,
                    diverging: true,
                    log2: true,
                    unit: if s.bias_map.is_some() {
                        "estimated bias^2 / variance of the image, pooled over 5x5 pixels (red: the bias dominates, a smaller radius helps; blue: noise, more rays help; a map, not a per-pixel measurement)"
                    } else {
                        "bias^2 / variance: waiting for three iteration blocks"
                    },
                },
                ViewMode::NbMap => {
                    let lo = vals.iter().copied().fold(f32::INFINITY, f32::min);
                    let hi = vals.iter().copied().fold(0.0, f32::max);
                    ColourBar {
                        lo,
                        // A uniform map: one value, drawn at the ramp's middle.
                        hi: if hi > lo { hi } else { lo },
                        diverging: false,
                        log2: false,
                        unit: if hi > lo {
                            "camera paths per pixel per iteration"
                        } else {
                            "camera paths per pixel per iteration (the same everywhere)"
                        },
                    }
                }
                _ => ColourBar {
                    lo: 0.0,
                    hi: percentile(vals.iter().copied(), 0.99),
                    diverging: false,
                    log2: false,
                    unit: "relative sigma of one iteration",
                },
            };
            for v in vals {
                let c = if v.is_nan() {
                    NO_DATA
                } else if bar.diverging {
                    let t = if bar.log2 {
                        0.5 + 0.5 * (v.max(1e-9).log2() / bar.hi.log2())
                    } else {
                        0.5 + 0.5 * v / bar.hi
                    };
                    diverging(t)
                } else if bar.hi > bar.lo {
                    sequential((v - bar.lo) / (bar.hi - bar.lo))
                } else {
                    sequential(0.5)
                };
                out.extend_from_slice(&c);
                out.push(255);
            }
            (out, Some(bar), 0.0)
        }
    }
}
