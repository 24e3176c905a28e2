//! Camera paths and merging: for each pixel, NB(p) camera paths; at their first D + 1
//! diffuse vertices they merge with every photon within r, MIS-weighted (`mis.rs`).
//! Each merge is handed to the pixel's `PixelGather` with its light-path index, so the
//! noise components see C_ij.

use crate::noise::{IterEstimates, PixelGather};
use crate::rng::{Purpose, Rng};
use crate::scene::material::{continue_probability, lambert, sample, Transport};
use crate::scene::offset::offset_origin;
use crate::scene::{luminance, Material, Scene};
use crate::trace::mis;
use crate::trace::photon_map::{GatherScratch, Hit, PhotonMap, Query};
use glam::{DVec3, Vec3};
use std::f32::consts::PI;
use std::time::Instant;

/// One merge vertex of a camera path.
#[derive(Clone, Copy, Debug)]
pub struct CameraVertex {
    pub pos: Vec3,
    /// Shading normal turned towards the camera side.
    pub n: Vec3,
    /// Path throughput times the BRDF (albedo / pi).
    pub tp_f: Vec3,
    /// 1-based index among the path's diffuse vertices.
    pub m: u32,
    pub segments: u32,
    /// Camera-side MIS sum of equation (4) in `mis.rs`.
    pub cam_sum: f32,
    pub path: u32,
}

#[derive(Clone, Copy, Debug, Default)]
pub struct PassCounters {
    pub camera_paths: u64,
    pub merge_queries: u64,
    pub photons_found: u64,
    /// Seconds in camera tracing and in merging, summed over the groups of pixels: only
    /// their ratio is used, to split the wall time of the phase.
    pub camera_seconds: f64,
    pub merge_seconds: f64,
    /// A signal stopped the pass: some pixels were not rendered.
    pub skipped: bool,
}

impl PassCounters {
    pub fn merged(mut self, o: PassCounters) -> PassCounters {
        self.camera_paths += o.camera_paths;
        self.merge_queries += o.merge_queries;
        self.photons_found += o.photons_found;
        self.camera_seconds += o.camera_seconds;
        self.merge_seconds += o.merge_seconds;
        self.skipped |= o.skipped;
        self
    }
}

pub struct CameraSettings {
    pub nf: u64,
    pub diffuse_depth: u32,
    pub max_length: u32,
    pub seed: u64,
    pub iteration: u64,
    pub stats: bool,
}

/// Per-thread scratch, reused from pixel to pixel.
#[derive(Default)]
pub struct Scratch {
    pub gather: PixelGather,
    verts: Vec<CameraVertex>,
    emission: Vec<Vec3>,
    chain: Vec<(bool, f32)>,
    queries: Vec<Query>,
    found: GatherScratch,
    spans: Vec<Span>,
}

impl Scratch {
    /// Bytes this scratch has reserved (it grows to the largest group of pixels met).
    pub fn bytes(&self) -> u64 {
        use crate::arch::bytes_of;
        self.gather.bytes()
            + bytes_of(&self.verts)
            + bytes_of(&self.emission)
            + bytes_of(&self.chain)
            + bytes_of(&self.queries)
            + self.found.bytes()
            + bytes_of(&self.spans)
    }
}

/// Merge queries gathered together, so that their memory reads overlap (`PhotonMap::gather`).
const QUERY_BATCH: usize = 64;

/// Hits merged between two checks for a signal (a few milliseconds of merging).
const MERGE_PIECE: usize = 1 << 16;

/// The result of one pixel in one iteration.
pub struct PixelSample {
    pub rgb: [f64; 3],
    pub estimates: Option<IterEstimates>,
    /// The nested-radius differences of its luminance (`IterEstimates::nested`).
    pub nested: [f64; 2],
}

/// Trace camera path j of pixel (x, y); push its merge vertices; return its emission E_j.
#[allow(clippy::too_many_arguments)]
fn trace_camera_path(
    scene: &Scene,
    s: &CameraSettings,
    x: u32,
    y: u32,
    j: u32,
    pixel: u64,
    verts: &mut Vec<CameraVertex>,
    chain: &mut Vec<(bool, f32)>,
) -> Vec3 {
    #[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
    if crate::arch::fast() {
        // SAFETY: the processor has the twin's features, checked just above.
        return unsafe { trace_camera_path_fast(scene, s, x, y, j, pixel, verts, chain) };
    }
    trace_camera_path_any(scene, s, x, y, j, pixel, verts, chain)
}

/// `trace_camera_path_any` compiled for `arch::fast`. Safety: only where it is true.
#[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
#[target_feature(enable = "avx2,bmi1,bmi2,lzcnt,popcnt")]
#[allow(clippy::too_many_arguments)]
unsafe fn trace_camera_path_fast(
    scene: &Scene,
    s: &CameraSettings,
    x: u32,
    y: u32,
    j: u32,
    pixel: u64,
    verts: &mut Vec<CameraVertex>,
    chain: &mut Vec<(bool, f32)>,
) -> Vec3 {
    trace_camera_path_any(scene, s, x, y, j, pixel, verts, chain)
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn trace_camera_path_any(
    scene: &Scene,
    s: &CameraSettings,
    x: u32,
    y: u32,
    j: u32,
    pixel: u64,
    verts: &mut Vec<CameraVertex>,
    chain: &mut Vec<(bool, f32)>,
) -> Vec3 {
    let cam = &scene.camera;
    let mut rng = Rng::new(
        s.seed,
        s.iteration,
        Purpose::CameraPath,
        (pixel << 24) | j as u64,
    );
    let (u, v) = rng.uniform2();
    let mut dir = cam.direction(x as f32 + u, y as f32 + v);
    let mut origin = cam.eye;
    let mut tp = Vec3::ONE;
    let mut emission = Vec3::ZERO;
    let mut m = 0u32;
    let (mut prev_cos, mut prev_pdf) = (1.0f32, 1.0f32);
    chain.clear();
    for seg in 1..s.max_length {
        let Some(hit) = scene.intersect(origin, dir) else {
            break;
        };
        let (pos, err, ng, n, wo) = (hit.pos, hit.err, hit.ng, hit.n, hit.wo);
        let mat = hit.material;
        let diffuse = mat.is_diffuse();
        let kappa = mis::ratio_at_arrival(diffuse, prev_cos, prev_pdf, n.dot(wo).abs().max(1e-8));
        chain.push((diffuse, kappa));
        if m == 0 && ng.dot(wo) > 0.0 {
            let le = scene.tri_emission[hit.prim as usize];
            if le != Vec3::ZERO {
                emission += tp * le;
            }
        }
        if let Material::Diffuse { albedo } = mat {
            m += 1;
            // Camera-side sum: every earlier diffuse camera vertex is a valid technique.
            let mut cum = kappa;
            let mut cam_sum = 0.0;
            for &(d, k) in chain.iter().rev().skip(1) {
                if d {
                    cam_sum += cum;
                }
                cum *= k;
            }
            verts.push(CameraVertex {
                pos,
                n: if n.dot(wo) >= 0.0 { n } else { -n },
                tp_f: tp * lambert(albedo),
                m,
                segments: seg,
                cam_sum,
                path: j,
            });
            if m > s.diffuse_depth {
                break;
            }
        }
        let Some(sc) = sample(&mat, n, ng, wo, &mut rng, Transport::Radiance) else {
            break;
        };
        if diffuse && m >= 2 {
            let q = continue_probability(sc.weight);
            if rng.uniform() >= q {
                break;
            }
            tp *= sc.weight / q;
        } else {
            tp *= sc.weight;
        }
        (prev_cos, prev_pdf) = mis::departure(sc.specular, sc.dir, n, sc.pdf);
        origin = offset_origin(pos, err, ng, sc.dir);
        dir = sc.dir;
    }
    emission
}

/// The merges of one pixel's hits in one batch of queries, added to `sum` one by one in
/// their order (so a pixel's sum does not depend on where the batches split its hits), and
/// (STATS) each handed to the pixel's gather. Its own function, its sums local: in the loop
/// of `render_pixels`, whose calls they would live across, the compiler keeps them in memory.
///
/// `nested` adds the nested-radius differences of the merges' luminance: each merge counted
/// again within r/sqrt2 and r/2, with those radii's kernels (2x and 4x the density) and the
/// same MIS weight (the weights at r: the differences then estimate the bias at r).
/// [S(r) - S(r/sqrt2), S(r/sqrt2) - S(r/2)] before the division by NF n.
///
/// `shared`: the pixel has more than one camera path, whose first diffuse vertices share
/// their light paths (the gather groups those merges through its index); a pixel of one
/// camera path meets a light path there about once, and all its merges go to the
/// scattered list, whose marks are cheaper (the same estimates up to the order of
/// additions: `PixelGather`).
#[inline(never)]
#[allow(clippy::too_many_arguments)]
fn merge_batch<const STATS: bool>(
    map: &PhotonMap,
    verts: &[CameraVertex],
    queries: &[Query],
    hits: &[Hit],
    inv_area: f32,
    gather: &mut PixelGather,
    shared: bool,
    (mut sum, mut nested): (DVec3, [f64; 2]),
) -> (DVec3, [f64; 2]) {
    let mut sink = gather.sink(if STATS { hits.len() } else { 0 });
    for h in hits {
        let (q, k) = (h.query(), h.photon());
        let v = &verts[q as usize];
        let ph = map.record(k);
        if ph.wi.dot(v.n) <= 0.0 {
            continue;
        }
        let light = map.light_sum(k, queries[q as usize].slot);
        let w = 1.0 / (1.0 + light + v.cam_sum);
        let c = v.tp_f * ph.power * (w * inv_area);
        sum += c.as_dvec3();
        let y = luminance(c);
        let (in_h, in_q) = h.nested();
        let (in_h, in_q) = (in_h as u32 as f32, in_q as u32 as f32);
        nested[0] += (y * (1.0 - 2.0 * in_h)) as f64;
        nested[1] += (y * (2.0 * in_h - 4.0 * in_q)) as f64;
        if STATS {
            if shared && v.m == 1 {
                sink.first(v.path, ph.path, y);
            } else {
                sink.scattered(v.path, ph.path, y);
            }
        }
    }
    (sum, nested)
}

/// Camera paths per group of pixels: a row's pixels are rendered in groups of at least this
/// many camera paths (or the rest of the row), whose merge queries share batches. At NB = 1 a
/// pixel has about three queries, too few alone for their reads to overlap.
pub const GROUP_PATHS: u32 = 32;

/// One pixel of a group: its column, and where its merge vertices and emissions (one per
/// camera path) end in the scratch.
#[derive(Clone, Copy)]
struct Span {
    x: u32,
    verts_end: usize,
    emission_end: usize,
}

/// Render row `y` of one iteration (`width` pixels, `nb(x)` camera paths each) in groups of
/// pixels of at least `GROUP_PATHS` camera paths, or the rest of the row (`render_pixels`),
/// handing each pixel's result to `out(x, ..)` in order of x.
#[allow(clippy::too_many_arguments)]
pub fn render_row(
    scene: &Scene,
    map: &PhotonMap,
    s: &CameraSettings,
    y: u32,
    width: u32,
    nb: impl Fn(u32) -> u32,
    scr: &mut Scratch,
    counters: &mut PassCounters,
    mut out: impl FnMut(u32, PixelSample),
) {
    let mut x0 = 0;
    while x0 < width {
        // A signal: the rest of the row is not rendered (the iteration ends partial).
        if crate::signal::interrupted().is_some() {
            counters.skipped = true;
            return;
        }
        let (mut x1, mut paths) = (x0, 0);
        while x1 < width && paths < GROUP_PATHS {
            paths += nb(x1);
            x1 += 1;
        }
        render_pixels(scene, map, s, y, x0..x1, &nb, scr, counters, &mut out);
        x0 = x1;
    }
}

/// Render the pixels `xs` of row `y` of one iteration, `nb(x)` camera paths each, handing
/// each pixel's result to `out(x, ..)` in order of x. The camera paths of the group are traced
/// first; their merge queries then go to the photon map in batches of `QUERY_BATCH`, which
/// may span pixels. Each pixel's result is the same as if it were rendered alone.
#[allow(clippy::too_many_arguments)]
pub fn render_pixels(
    scene: &Scene,
    map: &PhotonMap,
    s: &CameraSettings,
    y: u32,
    xs: std::ops::Range<u32>,
    nb: impl Fn(u32) -> u32,
    scr: &mut Scratch,
    counters: &mut PassCounters,
    mut out: impl FnMut(u32, PixelSample),
) {
    let Scratch {
        gather,
        verts,
        emission,
        chain,
        queries,
        found,
        spans,
    } = scr;
    let t0 = Instant::now();
    verts.clear();
    emission.clear();
    spans.clear();
    for x in xs {
        let n = nb(x);
        let pixel = y as u64 * scene.camera.width as u64 + x as u64;
        for j in 0..n {
            // A pixel of very many camera paths checks for a signal as it goes; the group is
            // then not written at all.
            if j % 4096 == 4095 && crate::signal::interrupted().is_some() {
                counters.skipped = true;
                return;
            }
            let e = trace_camera_path(scene, s, x, y, j, pixel, verts, chain);
            emission.push(e);
        }
        spans.push(Span {
            x,
            verts_end: verts.len(),
            emission_end: emission.len(),
        });
        counters.camera_paths += n as u64;
    }
    counters.merge_queries += verts.len() as u64;
    let t1 = Instant::now();
    let inv_area = 1.0 / (PI * map.radius() * map.radius());
    // The batch in `queries` / `found`: verts[batch..batch_end], its hits from `next` on
    // not yet merged.
    let (mut batch, mut batch_end, mut next) = (0, 0, 0);
    let (mut vs, mut es) = (0, 0);
    for span in spans.iter() {
        let (ve, ee) = (span.verts_end, span.emission_end);
        let n = ee - es;
        let mut rgb_e = DVec3::ZERO;
        if s.stats {
            gather.begin(s.nf, n);
        }
        for (j, e) in emission[es..ee].iter().enumerate() {
            if *e != Vec3::ZERO {
                rgb_e += e.as_dvec3();
                if s.stats {
                    gather.emission(j, luminance(*e) as f64);
                }
            }
        }
        let mut rgb_m = (DVec3::ZERO, [0.0; 2]);
        let mut q = vs;
        while q < ve {
            if q == batch_end {
                // Each batch checks for a signal: at a huge radius one batch merges millions
                // of photons. This pixel and the rest of the group are then not written.
                if crate::signal::interrupted().is_some() {
                    counters.skipped = true;
                    return;
                }
                (batch, batch_end, next) = (q, (q + QUERY_BATCH).min(verts.len()), 0);
                queries.clear();
                queries.extend(verts[batch..batch_end].iter().map(|v| Query {
                    pos: v.pos,
                    budget: s.max_length - v.segments,
                    slot: mis::light_slot(v.m, s.diffuse_depth, map.stride()),
                }));
                map.gather(queries, found);
                counters.photons_found += found.hits().len() as u64;
            }
            // this pixel's hits in the batch: those of its queries below `end`
            let end = ve.min(batch_end);
            let hits = found.hits();
            let lim = (end - batch) as u32;
            let stop = next + hits[next..].partition_point(|h| h.query() < lim);
            let (v, qs, h) = (&verts[batch..batch_end], &queries[..], &hits[next..stop]);
            // In pieces of MERGE_PIECE hits, a signal checked between them where there are
            // several (a huge radius: millions of merges a batch); the same sums in the same
            // order either way.
            for piece in h.chunks(MERGE_PIECE) {
                if h.len() > MERGE_PIECE && crate::signal::interrupted().is_some() {
                    counters.skipped = true;
                    return;
                }
                rgb_m = if s.stats {
                    merge_batch::<true>(map, v, qs, piece, inv_area, gather, n > 1, rgb_m)
                } else {
                    merge_batch::<false>(map, v, qs, piece, inv_area, gather, n > 1, rgb_m)
                };
            }
            next = stop;
            q = end;
        }
        let n = n as f64;
        let estimates = s.stats.then(|| gather.finish());
        // A signal during the pixel's merges (`PixelGather::finish` checks too): the pixel
        // and the rest of the group are not written.
        if crate::signal::interrupted().is_some() {
            counters.skipped = true;
            return;
        }
        let (rgb_m, nested) = (rgb_m.0, rgb_m.1.map(|d| d / (s.nf as f64 * n)));
        let estimates = estimates.map(|e| IterEstimates { nested, ..e });
        let rgb = rgb_e / n + rgb_m / (s.nf as f64 * n);
        out(
            span.x,
            PixelSample {
                rgb: rgb.to_array(),
                estimates,
                nested,
            },
        );
        (vs, es) = (ve, ee);
    }
    let t2 = Instant::now();
    counters.camera_seconds += (t1 - t0).as_secs_f64();
    counters.merge_seconds += (t2 - t1).as_secs_f64();
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trace::light_paths::{trace_light_paths_into, LightPaths, LightSettings};

    /// Scene `assets/NAME.toml` at `res` x `res`, one iteration's light paths in a map of
    /// radius `radius`, and the camera settings of the same iteration (stats on).
    fn scene_and_map(
        name: &str,
        res: u32,
        (nf, diffuse_depth, max_length, radius): (u64, u32, u32, f32),
        (seed, iteration): (u64, u64),
    ) -> (Scene, PhotonMap, CameraSettings) {
        let path = format!("{}/assets/{name}.toml", env!("CARGO_MANIFEST_DIR"));
        let mut scene = crate::scene::load_scene(std::path::Path::new(&path)).unwrap();
        scene.camera = scene.camera.with_resolution(res, res);
        let mut paths = LightPaths::default();
        let ls = LightSettings {
            nf,
            max_length,
            diffuse_depth,
            seed,
            iteration,
        };
        trace_light_paths_into(&scene, &ls, &mut paths);
        let mut map = PhotonMap::default();
        map.rebuild(&paths, radius);
        let cs = CameraSettings {
            nf,
            diffuse_depth,
            max_length,
            seed,
            iteration,
            stats: true,
        };
        (scene, map, cs)
    }

    /// The twins compiled for `arch::fast` give what the baseline code gives, bit for bit:
    /// camera paths (their merge vertices and emissions) and the photons each vertex finds,
    /// in the paper's box (intersected triangle by triangle) and in the caustics scene (a
    /// BVH, glass, a mirror, an area light the camera sees). Where the processor lacks the
    /// features both calls run the baseline code, and the test says so.
    #[test]
    fn the_fast_twins_give_the_baseline_results_bit_for_bit() {
        if !crate::arch::fast() {
            eprintln!("no AVX2 and BMI here: the twins are not compared");
        }
        let (nf, diffuse_depth, max_length) = (20000, 4, 10);
        for (name, radius) in [("paper_cornell", 0.03), ("caustics", 0.05)] {
            let (scene, map, cs) =
                scene_and_map(name, 32, (nf, diffuse_depth, max_length, radius), (3, 1));
            let lit = twins_agree(&scene, &map, &cs, name);
            // the caustics scene's light is seen: emission compared too
            assert!(
                name != "caustics" || lit > 0,
                "{name}: no camera path saw emission"
            );
        }
    }

    /// Returns how many camera paths saw emission.
    fn twins_agree(scene: &Scene, map: &PhotonMap, cs: &CameraSettings, name: &str) -> usize {
        let (diffuse_depth, max_length) = (cs.diffuse_depth, cs.max_length);
        let (mut va, mut vb, mut chain) = (Vec::new(), Vec::new(), Vec::new());
        let mut lit = 0;
        for y in 0..32 {
            for x in 0..32 {
                let pixel = y as u64 * 32 + x as u64;
                for j in 0..3 {
                    let a = trace_camera_path(scene, cs, x, y, j, pixel, &mut va, &mut chain);
                    let b = trace_camera_path_any(scene, cs, x, y, j, pixel, &mut vb, &mut chain);
                    assert_eq!(
                        a.to_array().map(f32::to_bits),
                        b.to_array().map(f32::to_bits),
                        "{name} ({x}, {y}) path {j}"
                    );
                    lit += (a != Vec3::ZERO) as usize;
                }
            }
        }
        assert_eq!(format!("{va:?}"), format!("{vb:?}"), "{name}");
        let queries: Vec<Query> = va
            .iter()
            .map(|v| Query {
                pos: v.pos,
                budget: max_length - v.segments,
                slot: mis::light_slot(v.m, diffuse_depth, map.stride()),
            })
            .collect();
        let (mut fa, mut fb) = (GatherScratch::default(), GatherScratch::default());
        let mut found = 0;
        for batch in queries.chunks(QUERY_BATCH) {
            map.gather(batch, &mut fa);
            map.gather_any(batch, &mut fb);
            assert_eq!(fa.hits(), fb.hits(), "{name}");
            found += fa.hits().len();
        }
        assert!(
            va.len() > 2000 && found > 2000,
            "{name}: {} vertices, {found} found",
            va.len()
        );
        lit
    }

    /// Pixels rendered in groups, their queries in batches spanning pixels, give every pixel
    /// bit for bit what it gives rendered alone: image and per-iteration estimates. NB varies
    /// from pixel to pixel (1 to 6, some pixels with no paths' merges at all, and one pixel of
    /// 100 paths whose queries fill several batches), and the diffuse depth is 3: batches split
    /// pixels' hits at many places (counted below).
    #[test]
    fn a_group_of_pixels_gives_each_pixel_what_it_gives_alone() {
        let (scene, map, cs) = scene_and_map("paper_cornell", 16, (4000, 3, 8, 0.02), (7, 2));
        let nb = |x: u32| if x == 9 { 100 } else { 1 + (x * 7) % 6 };
        let mut scr = Scratch::default();
        let mut counters = PassCounters::default();
        let (mut queries, mut merges) = (0, 0);
        // pixels whose queries a batch boundary splits, and pixels spanning three batches
        let (mut split, mut three) = (0, 0);
        for y in 0..16 {
            let mut alone = Vec::new();
            let mut per_pixel = Vec::new();
            for x in 0..16 {
                let q = counters.merge_queries;
                render_pixels(
                    &scene,
                    &map,
                    &cs,
                    y,
                    x..x + 1,
                    nb,
                    &mut scr,
                    &mut counters,
                    |_, px| alone.push(px),
                );
                per_pixel.push((counters.merge_queries - q) as usize);
            }
            let (q0, f0) = (counters.merge_queries, counters.photons_found);
            let mut grouped = Vec::new();
            for (a, b) in [(0, 5), (5, 6), (6, 16)] {
                let mut start = 0;
                for &n in &per_pixel[a as usize..b as usize] {
                    let (first, last) = (start / QUERY_BATCH, (start + n).max(1) - 1);
                    if n > 0 && last / QUERY_BATCH > first {
                        split += 1;
                        three += (last / QUERY_BATCH >= first + 2) as usize;
                    }
                    start += n;
                }
                render_pixels(
                    &scene,
                    &map,
                    &cs,
                    y,
                    a..b,
                    nb,
                    &mut scr,
                    &mut counters,
                    |x, px| grouped.push((x, px)),
                );
            }
            queries += counters.merge_queries - q0;
            merges += counters.photons_found - f0;
            assert_eq!(grouped.len(), 16);
            for (x, (gx, g)) in grouped.iter().enumerate() {
                assert_eq!(*gx, x as u32);
                let a = &alone[x];
                assert_eq!(
                    g.rgb.map(f64::to_bits),
                    a.rgb.map(f64::to_bits),
                    "({x}, {y})"
                );
                assert_eq!(g.estimates, a.estimates, "({x}, {y})");
            }
        }
        assert!(
            split > 10 && three > 5 && merges > 1000,
            "{split} pixels split, {three} over three batches, {queries} queries, {merges} merges"
        );
    }
}
