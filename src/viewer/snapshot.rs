//! What the viewer and its worker say to each other: the commands, and the snapshot the
//! worker publishes (the image, its noise, the statistics, the suggestion, the tracks).

use crate::analysis::plan::Suggestion;
use crate::analysis::timing::TimingModel;
use crate::noise::{PixelNoise, RegionStats};
use crate::render::{IterationStats, Settings};
use std::path::PathBuf;
use std::sync::Arc;

/// What the worker is asked to do.
#[derive(Debug, Clone)]
pub enum Command {
    /// New settings; the renderer keeps or resets its accumulators as the change requires.
    Settings(Settings),
    /// Load a scene file (or `embedded:default`); resets everything.
    LoadScene(String),
    Pause,
    Resume,
    Reset,
    Region([u32; 4]),
    /// Apply the current suggestion: uniform counts, or the per-pixel NB map. `radius`: the
    /// radius of the radius choice the window showed, where it recommends one: Apply then
    /// sets that radius and its counts, if the worker's choice is still that one.
    ApplySuggestion {
        per_pixel: bool,
        radius: Option<f64>,
    },
    /// Choose the radius for a budget of this many seconds: a pilot at each radius tried, as
    /// `suggest --budget` runs them (the render waits meanwhile).
    ChooseRadius(f64),
    /// Target relative rms for the time-to-target estimate.
    Target(f64),
    /// Render until this goal, then pause.
    Goal(Goal),
    /// Save the EXR snapshot into this folder (named by the iterations it holds).
    SaveExr(PathBuf),
    /// Load an RGB EXR of the image's size as image A, the reference the error is measured
    /// against (the same loading as `render --reference`).
    LoadReference(PathBuf),
    /// The current mean image becomes A (compare a later run against this one).
    PinReference,
    ClearReference,
    /// Whether the tail map is on screen: it is kept current only then (it costs about a
    /// third of the periodic statistics).
    ShowTails(bool),
    Shutdown,
}

/// Image A: a reference loaded from an EXR or a pinned earlier state of the render.
#[derive(Clone)]
pub struct RefImage {
    /// Where it came from, for the UI ("ref.exr", "pinned at iteration 40").
    pub name: String,
    pub data: Arc<crate::analysis::reference::Reference>,
    /// The run it was pinned from (`Renderer::run`; None: a file).
    pub run: Option<u64>,
}

/// The error of the image against A over the region at a moment of the render: relative MSE
/// and its split (reference.rs), and the variance the components predict for the image.
#[derive(Clone, Copy, Debug)]
pub struct ErrorPoint {
    pub seconds: f64,
    pub rel_mse: f64,
    pub variance: f64,
    pub bias2: f64,
    pub bias2_se: f64,
    pub predicted_variance: f64,
    /// The reference's own relative variance (None: unknown, assumed clean).
    pub reference_variance: Option<f64>,
}

/// When a render pauses by itself: after a number of iterations, of seconds, or when the region's measured
/// relative rms of the image reaches a target (and every term is reliable: a target judged
/// on a heavy-tailed term is not called reached).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum Goal {
    #[default]
    None,
    Iterations(u64),
    Seconds(f64),
    Rms(f64),
}

/// Where the render stands against its goal.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct GoalState {
    pub goal: Goal,
    /// The iteration the goal counts from.
    pub from_iteration: u64,
    /// Done so far, as a fraction (0..1) where it can be said.
    pub progress: Option<f64>,
    /// Seconds left, estimated.
    pub eta: Option<f64>,
    /// Set once reached (the render then pauses), with what was reached.
    pub reached: Option<String>,
    /// The target rms is met by the measure but a term is heavy-tailed: not called reached.
    pub held: bool,
}

/// Region rms of the final image at a moment of the render: measured from the per-pixel
/// sample variances, predicted from the components.
#[derive(Clone, Copy, Debug)]
pub struct RmsPoint {
    pub seconds: f64,
    pub measured: f64,
    pub predicted: f64,
}

/// One iteration's region rms (relative, one iteration): predicted and measured.
#[derive(Clone, Copy, Debug)]
pub struct SigmaPoint {
    pub iteration: u64,
    pub predicted: f64,
    pub measured: f64,
}

pub struct Snapshot {
    pub seq: u64,
    pub scene: String,
    pub width: u32,
    pub height: u32,
    pub iteration: u64,
    pub elapsed: f64,
    pub settings: Settings,
    pub image: Vec<[f32; 3]>,
    /// Where `image` combines the iterations before the last change of counts with those
    /// after it (`analysis::mixture`): how many came before, and their weight.
    pub kept: Option<(u64, f64)>,
    pub noise: NoiseMap,
    pub nb: Vec<u32>,
    pub history: Vec<IterationStats>,
    /// Camera paths traced per pixel over every iteration so far, at the counts each ran.
    pub samples_per_pixel: f64,
    pub model: Option<TimingModel>,
    pub suggestion: Option<Suggestion>,
    pub starvation: Option<Vec<f32>>,
    pub region: [u32; 4],
    pub region_stats: RegionStats,
    /// Seconds since the region statistics and the suggestion were computed.
    pub analysis_age: f64,
    /// Per-pixel tail shapes [interaction, camera, light] (8x8 tiles; NaN: not diagnosable).
    pub tail_map: Option<Arc<Vec<[f32; 3]>>>,
    pub rms_track: Vec<RmsPoint>,
    pub sigma_track: Vec<SigmaPoint>,
    pub memory_bytes: u64,
    pub paused: bool,
    pub goal: GoalState,
    pub reference: Option<RefImage>,
    /// The error against A over the region (None without A).
    pub reference_error: Option<crate::analysis::reference::ReferenceError>,
    /// The error over the region estimated without a reference (the nested radii).
    pub error_estimate: Option<crate::analysis::bias::ErrorEstimate>,
    /// Per pixel, estimated bias^2 over variance, pooled over 5 x 5 (`analysis::bias::bias_map`).
    pub bias_map: Option<Arc<Vec<f32>>>,
    pub error_track: Vec<ErrorPoint>,
    /// The last radius choice (`Command::ChooseRadius`), until the settings or the region change.
    pub radius_choice: Option<Arc<crate::analysis::radius::RadiusDecision>>,
}

/// Every pixel's noise as a snapshot holds it: f32 values, NaN where a value is not
/// estimable (48 bytes a pixel, against 160 for [`PixelNoise`]: the snapshots of a large
/// image are two of these, the one drawn and the one being published). Exact to f32, which is
/// what the views, the probe and the EXR show.
#[derive(Clone, Debug, Default)]
pub struct NoiseMap(Vec<[f32; 12]>);

impl NoiseMap {
    /// `noise` of pixel p, for every pixel (in parallel).
    pub fn build(n: usize, noise: impl Fn(usize) -> PixelNoise + Sync) -> NoiseMap {
        use rayon::prelude::*;
        NoiseMap((0..n).into_par_iter().map(|p| pack(&noise(p))).collect())
    }

    pub fn len(&self) -> usize {
        self.0.len()
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// Pixel p's noise (values rounded to f32).
    pub fn get(&self, p: usize) -> PixelNoise {
        unpack(&self.0[p])
    }

    /// Every pixel's, in order.
    pub fn iter(&self) -> impl Iterator<Item = PixelNoise> + '_ {
        self.0.iter().map(unpack)
    }
}

fn pack(n: &PixelNoise) -> [f32; 12] {
    let o = |v: Option<f64>| v.map_or(f32::NAN, |x| x as f32);
    let t = n.terms.map_or([f32::NAN; 3], |t| t.map(|x| x as f32));
    [
        n.l as f32,
        t[0],
        t[1],
        t[2],
        o(n.terms_se[0]),
        o(n.terms_se[1]),
        o(n.terms_se[2]),
        o(n.var_predicted),
        o(n.var_predicted_se),
        o(n.var_measured),
        o(n.var_measured_se),
        n.iterations as f32,
    ]
}

fn unpack(v: &[f32; 12]) -> PixelNoise {
    let o = |x: f32| (!x.is_nan()).then_some(x as f64);
    // The terms are present together or not at all (`RawMoments::terms`).
    let terms = (!v[1].is_nan()).then(|| [v[1] as f64, v[2] as f64, v[3] as f64]);
    PixelNoise {
        l: v[0] as f64,
        terms,
        terms_se: [o(v[4]), o(v[5]), o(v[6])],
        var_predicted: o(v[7]),
        var_predicted_se: o(v[8]),
        var_measured: o(v[9]),
        var_measured_se: o(v[10]),
        iterations: v[11] as f64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pixel's noise comes back from the map as it went in, rounded to f32, with what was
    /// not estimable still not estimable.
    #[test]
    fn the_noise_map_keeps_each_value_and_each_absence() {
        let full = PixelNoise {
            l: 0.1 + 1e-9,
            terms: Some([1.5, -2.0e-7, 3.0e12]),
            terms_se: [Some(0.25), None, Some(1e-30)],
            var_predicted: Some(7.0),
            var_predicted_se: None,
            var_measured: Some(0.0),
            var_measured_se: Some(2.5),
            iterations: 1234.0,
        };
        let none = PixelNoise {
            terms: None,
            var_predicted: None,
            var_measured: None,
            ..full
        };
        let m = NoiseMap::build(2, |p| if p == 0 { full } else { none });
        let r = |x: f64| x as f32 as f64;
        let (a, b) = (m.get(0), m.get(1));
        assert_eq!(a.l, r(full.l));
        assert_eq!(a.terms, full.terms.map(|t| t.map(r)));
        assert_eq!(a.terms_se, full.terms_se.map(|s| s.map(r)));
        assert_eq!(
            (
                a.var_predicted,
                a.var_predicted_se,
                a.var_measured,
                a.var_measured_se
            ),
            (Some(7.0), None, Some(0.0), Some(2.5))
        );
        assert_eq!(a.iterations, 1234.0);
        assert_eq!(
            (b.terms, b.var_predicted, b.var_measured),
            (None, None, None)
        );
        assert_eq!(m.iter().count(), 2);
    }
}
