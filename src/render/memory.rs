//! What a render will hold: bytes per photon, per camera path and per pixel, and the
//! estimate that refuses a run over its limit before it starts.

use super::*;

/// Bytes the renderer holds per photon: the traced photon (position and segments, merge
/// record, the partial sums the record has no room for), and its photon-map copy (the
/// same), and the build's bucket (4), grouped photon (8), order (8) and bucket starts (4 per
/// bucket, up to two buckets a photon: the table is the next power of two).
fn photon_bytes(diffuse_depth: u32, max_length: u32) -> u64 {
    let stride = diffuse_depth.min(max_length) as u64;
    let photon = 16
        + std::mem::size_of::<MergeRecord>() as u64
        + 4 * stride.saturating_sub(crate::trace::light_paths::MIS_INLINE as u64);
    let (traced, map) = (photon, photon + 4 + 8 + 8 + 2 * 4);
    traced + map
}

/// Bytes the renderer holds per light path at the expected worst: max_length - 1 photons
/// (at most 8; Russian roulette ends longer paths).
pub fn path_bytes(diffuse_depth: u32, max_length: u32) -> u64 {
    photon_bytes(diffuse_depth, max_length) * (max_length.saturating_sub(1)).min(8) as u64
}

/// Channels of the EXR a run writes, at most (`exr_io::channels`, plus `error.bias` with a
/// reference); tested there.
pub const OUTPUT_CHANNELS: u64 = 19;

/// The program itself: code, libraries, thread stacks (measured: 9.0 MiB peak for a 1x1
/// render of one light path).
/// The largest first iteration a shard may start at (the iteration number must not overflow).
pub const MAX_FIRST_ITERATION: u64 = 1 << 62;

const PROCESS_BYTES: u64 = 10 << 20;

/// Bytes the noise components' gather holds per merge of a pixel (the merge itself), and per
/// light path the pixel's camera paths meet (its entry, 32, and two index slots, 16).
const MERGE_BYTES: u64 = 12;
const ENTRY_BYTES: u64 = 32 + 16;

/// Photons a light path leaves in this scene, on average: 1024 light paths traced ahead
/// (with an iteration number no render uses), so the estimate before a run follows the
/// scene's albedos and Russian roulette instead of a worst case.
pub fn photons_per_path(scene: &Scene, s: &Settings) -> f64 {
    const SAMPLE: u64 = 1024;
    let mut paths = LightPaths::default();
    trace_light_paths_into(
        scene,
        &LightSettings {
            nf: SAMPLE,
            max_length: s.max_length,
            diffuse_depth: s.diffuse_depth,
            seed: s.seed,
            iteration: u64::MAX,
        },
        &mut paths,
    );
    paths.len() as f64 / SAMPLE as f64
}

/// Merges a camera path makes, expected before any iteration: `photons` spread evenly over
/// the scene's surface, found by D + 1 queries of area pi r^2 each. A hot spot makes more;
/// once the renderer has run, `Renderer::held` reports what its scratch holds.
pub fn expected_merges_per_camera_path(scene: &Scene, s: &Settings, photons: f64) -> f64 {
    let area: f64 = (0..scene.tri_vertices.len() as u32)
        .map(|t| scene.tri_area(t) as f64)
        .sum();
    let r = s.radius as f64;
    (s.diffuse_depth as f64 + 1.0) * photons * std::f64::consts::PI * r * r / area.max(1e-30)
}

/// Bytes a camera path holds in its thread's scratch while its group of pixels is rendered: four f64
/// sums of the gather, its emission, and up to D + 1 merge vertices. Its merges are counted
/// apart (`expected_merges_per_camera_path`, `MERGE_BYTES`): their number depends on the
/// scene's photon density.
pub fn camera_path_bytes(diffuse_depth: u32) -> u64 {
    4 * 8
        + std::mem::size_of::<glam::Vec3>() as u64
        + (diffuse_depth as u64 + 1)
            * std::mem::size_of::<crate::trace::camera_pass::CameraVertex>() as u64
}

/// Bytes a pixel holds: its accumulator, its blocks' sums in the `planes` block planes
/// written and its own counts in `own` of them (`Accum`), the kind of the iteration being
/// written, and NB, and at the end the outputs (the mean image, and the EXR's channels,
/// filled in place: `exr_io::channels`).
fn pixel_bytes(planes: u64, own: u64) -> u64 {
    std::mem::size_of::<PixelAccum>() as u64
        + planes * std::mem::size_of::<BlockSums>() as u64
        + own * std::mem::size_of::<[u32; 6]>() as u64
        + 1
        + 8
        + 12
        + 4 * OUTPUT_CHANNELS
}

/// Bytes a pixel of the viewer's snapshots holds beyond `pixel_bytes`: the noise (12 f32,
/// `viewer::snapshot::NoiseMap`), the image and the NB of each pixel, in the snapshot being
/// drawn and in the one being published.
pub fn snapshot_pixel_bytes() -> u64 {
    2 * (12 * 4 + 12 + 4)
}

/// What a renderer holds, once it has run (`Renderer::held`).
#[derive(Clone, Copy, Debug)]
pub struct Held {
    /// The most photons an iteration held.
    pub photons: u64,
    /// Bytes the camera-pass scratch of every thread has reserved.
    pub scratch: u64,
    /// Block planes of the accumulators written (`Accum::planes_written`).
    pub planes: u64,
    /// Of them, those that hold each pixel's own counts (`Accum::planes_with_own_counts`).
    pub own_planes: u64,
}

/// Memory a run needs: the program, the scene (its triangles and BVH, `Scene::bytes`), the
/// photons, every pixel's accumulator and outputs, and the camera-pass scratch. Before the first iteration (`held` None; what the limit is
/// checked against) the photons are NF times `photons_per_path` and the scratch holds the
/// camera paths of one group of pixels per thread (`camera_path_bytes`, and the merges
/// expected of a pixel at the largest NB), and a run of `iterations` writes min(iterations,
/// BLOCKS) block planes
/// (u64::MAX: a run of unknown length, all of them); after, what the renderer holds.
/// Checked against measured peak RSS in tests/cli_outputs.rs; the mesh's part in
/// tests/attack.rs.
pub fn memory_estimate(
    scene: &Scene,
    s: &Settings,
    width: u32,
    height: u32,
    threads: usize,
    held: Option<Held>,
    iterations: u64,
) -> u64 {
    let (planes, own) = match held {
        Some(h) => (h.planes, h.own_planes),
        None => {
            let planes = iterations.min(BLOCKS as u64);
            (planes, if own_counts(s) { planes } else { 0 })
        }
    };
    let photon_count = match held {
        Some(h) => h.photons as f64,
        None => s.nf as f64 * photons_per_path(scene, s),
    };
    let photons = (photon_count * photon_bytes(s.diffuse_depth, s.max_length) as f64)
        .min(u64::MAX as f64) as u64;
    let pixels = width as u64 * height as u64;
    let scratch = match held {
        Some(h) => h.scratch,
        None => {
            let nb = s
                .nb_map
                .as_ref()
                .and_then(|m| m.iter().max().copied())
                .unwrap_or(s.nb) as f64;
            // the camera paths of a group of pixels (`GROUP_PATHS`), the last of them at the
            // largest NB
            let group = nb + (GROUP_PATHS - 1) as f64;
            let mut pixel = group * camera_path_bytes(s.diffuse_depth) as f64;
            if s.stats && s.integrator == Integrator::Bdpm {
                let merges = nb * expected_merges_per_camera_path(scene, s, photon_count);
                // The merge lists grow by doubling: up to twice their length reserved.
                pixel += 2.0 * merges * MERGE_BYTES as f64
                    + merges.min(s.nf as f64) * ENTRY_BYTES as f64;
            }
            ((threads.max(1) as u64).min(pixels) as f64 * pixel).min(u64::MAX as f64) as u64
        }
    };
    PROCESS_BYTES
        .saturating_add(scene.bytes())
        .saturating_add(photons)
        .saturating_add(pixels.saturating_mul(pixel_bytes(planes, own)))
        .saturating_add(scratch)
}

/// Whether a run's planes will hold each pixel's own counts: where the components are
/// gathered and an NB map puts NB = 1 (no light term, no F or L^2) beside larger NB.
fn own_counts(s: &Settings) -> bool {
    let mixed = s
        .nb_map
        .as_ref()
        .is_some_and(|m| m.iter().any(|&n| n < 2) && m.iter().any(|&n| n >= 2));
    mixed && s.stats && s.integrator == Integrator::Bdpm
}

pub const MEMORY_LIMIT: u64 = 16 << 30;
