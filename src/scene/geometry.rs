//! Triangles and the BVH (obvhs CWBVH): closest hit and occlusion. A scene of a few dozen
//! triangles (a Cornell box) is instead intersected by testing every triangle, four at a time
//! (`TriBlock`), as SmallVCM loops over its few objects: there a tree's traversal costs more
//! than the tests it saves.
//!
//! Two problems of obvhs 0.4 are handled here and tested below:
//! - its CWBVH builder makes a very slow tree when axis-aligned walls lie on the
//!   max faces of the scene bounds (every Cornell box); a degenerate triangle
//!   just outside the bounds restores a good tree;
//! - its triangle test is not watertight, so rays leak through shared edges;
//!   we intersect with our own test, which accepts hits a hair outside an edge;
//! - its traversal culls every node the ray leaves before t = 1e-4 (`EPSILON` in its
//!   `cwbvh::node`, an absolute distance in place of the ray's tmin), so a hit closer than
//!   that to the ray's origin is lost: a ray from near a corner passes through the
//!   adjacent wall, and a scene 1e-4 wide is invisible. The tree is traversed from an origin
//!   moved back along the ray (`TREE_BACKOFF`), the triangles tested from the true one.

use glam::{Vec3, Vec3A, Vec4};
use obvhs::{
    aabb::Aabb,
    cwbvh::{builder::build_cwbvh_from_tris, CwBvh},
    ray::{Ray, RayHit},
    triangle::Triangle,
    BvhBuildParams,
};
use std::time::Duration;

/// Barycentric slack that closes the cracks between triangles sharing an edge.
const EDGE_EPS: f32 = 1e-6;

/// How far back along the ray (in units of its parameter t) the tree's traversal starts, so
/// that a node holding a hit at t >= 0 is left at t + TREE_BACKOFF, past obvhs's 1e-4.
const TREE_BACKOFF: f32 = 1e-3;

/// The traversal's ray for the interval (tmin, tmax) of the ray from `origin`: started
/// `TREE_BACKOFF` back, its interval shifted by as much.
fn tree_ray(origin: Vec3, dir: Vec3, tmin: f32, tmax: f32) -> Ray {
    let back = origin - dir * TREE_BACKOFF;
    Ray::new(
        back.into(),
        dir.into(),
        tmin + TREE_BACKOFF,
        tmax + TREE_BACKOFF,
    )
}

#[derive(Clone, Copy, Debug)]
pub struct Hit {
    pub t: f32,
    pub prim: u32,
    pub b1: f32,
    pub b2: f32,
}

pub struct Geometry {
    /// Triangles in BVH order (so primitive ids index them directly).
    tris: Vec<Triangle>,
    /// Original triangle index of each BVH-ordered triangle (u32::MAX for padding).
    original: Vec<u32>,
    bvh: CwBvh,
    /// Every triangle, four to a block, where the scene has at most `ALL_TRIANGLES_MAX`;
    /// empty otherwise (the BVH answers).
    blocks: Vec<TriBlock>,
    pub bounds_min: Vec3,
    pub bounds_max: Vec3,
}

impl Geometry {
    /// Bytes the geometry holds: its triangles, the BVH and the small-scene blocks.
    pub fn bytes(&self) -> u64 {
        use crate::arch::bytes_of;
        bytes_of(&self.tris)
            + bytes_of(&self.original)
            + bytes_of(&self.bvh.nodes)
            + bytes_of(&self.bvh.primitive_indices)
            + self.bvh.exact_node_aabbs.as_ref().map_or(0, bytes_of)
            + bytes_of(&self.blocks)
    }
}

pub(crate) fn to_triangle(t: &[Vec3; 3]) -> Triangle {
    Triangle {
        v0: t[0].into(),
        v1: t[1].into(),
        v2: t[2].into(),
    }
}

/// a x b, component by component: plain f32 products and differences, never fused (glam's
/// `cross` becomes a fused multiply-subtract where the target has FMA), so that `TriBlock`'s
/// lanes, which write the same expressions, give the same bits on any target.
#[inline(always)]
fn cross(a: Vec3A, b: Vec3A) -> Vec3A {
    Vec3A::new(
        a.y * b.z - a.z * b.y,
        a.z * b.x - a.x * b.z,
        a.x * b.y - a.y * b.x,
    )
}

/// a . b as (x + y) + z, as `TriBlock`'s lanes sum it.
#[inline(always)]
fn dot(a: Vec3A, b: Vec3A) -> f32 {
    a.x * b.x + a.y * b.y + a.z * b.z
}

#[inline]
fn intersect(tri: &Triangle, ray: &Ray) -> Option<(f32, f32, f32)> {
    let e1 = tri.v1 - tri.v0;
    let e2 = tri.v2 - tri.v0;
    let p = cross(ray.direction, e2);
    let det = dot(e1, p);
    if det.abs() < 1e-20 {
        return None;
    }
    let inv = 1.0 / det;
    let s = ray.origin - tri.v0;
    let b1 = dot(s, p) * inv;
    if !(-EDGE_EPS..=1.0 + EDGE_EPS).contains(&b1) {
        return None;
    }
    let q = cross(s, e1);
    let b2 = dot(ray.direction, q) * inv;
    if !(b2 >= -EDGE_EPS && b1 + b2 <= 1.0 + EDGE_EPS) {
        return None;
    }
    let t = dot(e2, q) * inv;
    if t > ray.tmin && t < ray.tmax {
        Some((t, b1, b2))
    } else {
        None
    }
}

/// Scenes of at most this many triangles are intersected by testing all of them.
pub const ALL_TRIANGLES_MAX: usize = 32;

/// Four triangles as the lane-wise test reads them: vertex 0 and the two edges from it, one
/// lane per triangle. An unused lane is a degenerate triangle (zero edges), which never hits.
#[derive(Clone, Copy, Debug, Default)]
struct TriBlock {
    v0: [Vec4; 3],
    e1: [Vec4; 3],
    e2: [Vec4; 3],
    /// The triangles' indices in the input (lanes past the last: u32::MAX).
    prim: [u32; 4],
}

impl TriBlock {
    fn pack(input: &[[Vec3; 3]]) -> Vec<TriBlock> {
        input
            .chunks(4)
            .enumerate()
            .map(|(c, four)| {
                let mut b = TriBlock {
                    prim: [u32::MAX; 4],
                    ..Default::default()
                };
                for (l, t) in four.iter().enumerate() {
                    let (e1, e2) = (t[1] - t[0], t[2] - t[0]);
                    for a in 0..3 {
                        b.v0[a][l] = t[0][a];
                        b.e1[a][l] = e1[a];
                        b.e2[a][l] = e2[a];
                    }
                    b.prim[l] = (4 * c + l) as u32;
                }
                b
            })
            .collect()
    }

    /// `intersect` in four lanes: t, b1, b2 and the mask of lanes hit in (tmin, tmax). The
    /// same f32 operations in the same order as `intersect` (its `cross` and `dot`), so each
    /// lane's t and barycentrics are those the scalar test gives its triangle.
    #[inline(always)]
    fn test(&self, o: [Vec4; 3], d: [Vec4; 3], tmin: Vec4, tmax: Vec4) -> (Vec4, Vec4, Vec4, u32) {
        let [e1x, e1y, e1z] = self.e1;
        let [e2x, e2y, e2z] = self.e2;
        let [dx, dy, dz] = d;
        // p = d x e2, det = e1 . p
        let (px, py, pz) = (
            dy * e2z - dz * e2y,
            dz * e2x - dx * e2z,
            dx * e2y - dy * e2x,
        );
        let det = e1x * px + e1y * py + e1z * pz;
        let inv = Vec4::ONE / det;
        let (sx, sy, sz) = (o[0] - self.v0[0], o[1] - self.v0[1], o[2] - self.v0[2]);
        let b1 = (sx * px + sy * py + sz * pz) * inv;
        // q = s x e1
        let (qx, qy, qz) = (
            sy * e1z - sz * e1y,
            sz * e1x - sx * e1z,
            sx * e1y - sy * e1x,
        );
        let b2 = (dx * qx + dy * qy + dz * qz) * inv;
        let t = (e2x * qx + e2y * qy + e2z * qz) * inv;
        let (lo, hi) = (Vec4::splat(-EDGE_EPS), Vec4::splat(1.0 + EDGE_EPS));
        let ok = det.abs().cmpge(Vec4::splat(1e-20))
            & b1.cmpge(lo)
            & b1.cmple(hi)
            & b2.cmpge(lo)
            & (b1 + b2).cmple(hi)
            & t.cmpgt(tmin)
            & t.cmplt(tmax);
        (t, b1, b2, ok.bitmask())
    }
}

/// A ray's origin and direction splatted over four lanes, by axis.
#[inline(always)]
fn lanes(v: Vec3) -> [Vec4; 3] {
    [Vec4::splat(v.x), Vec4::splat(v.y), Vec4::splat(v.z)]
}

impl Geometry {
    /// Build over `tris`, with one degenerate triangle past the bounds that keeps the CWBVH
    /// builder from producing a degenerate tree for walls on the bounds (tested).
    pub fn build(input: &[[Vec3; 3]]) -> Geometry {
        let mut tris: Vec<Triangle> = input.iter().map(to_triangle).collect();
        let mut lo = Vec3::splat(f32::INFINITY);
        let mut hi = Vec3::splat(f32::NEG_INFINITY);
        for t in input {
            for v in t {
                lo = lo.min(*v);
                hi = hi.max(*v);
            }
        }
        if input.is_empty() {
            lo = Vec3::ZERO;
            hi = Vec3::ZERO;
        }
        let p = hi + (hi - lo).max(Vec3::splat(1e-3)) * 0.01;
        tris.push(Triangle {
            v0: p.into(),
            v1: p.into(),
            v2: p.into(),
        });
        let bvh = build_cwbvh_from_tris(
            &tris,
            BvhBuildParams::medium_build(),
            &mut Duration::default(),
        );
        let n_real = input.len() as u32;
        let original: Vec<u32> = bvh
            .primitive_indices
            .iter()
            .map(|&i| if i < n_real { i } else { u32::MAX })
            .collect();
        let ordered = bvh
            .primitive_indices
            .iter()
            .map(|&i| tris[i as usize])
            .collect();
        let blocks = if input.len() <= ALL_TRIANGLES_MAX {
            TriBlock::pack(input)
        } else {
            Vec::new()
        };
        Geometry {
            tris: ordered,
            original,
            bvh,
            blocks,
            bounds_min: lo,
            bounds_max: hi,
        }
    }

    pub fn bounds(&self) -> Aabb {
        Aabb::new(self.bounds_min.into(), self.bounds_max.into())
    }

    /// Closest hit along the ray in (tmin, tmax).
    #[inline]
    pub fn closest(&self, origin: Vec3, dir: Vec3, tmin: f32, tmax: f32) -> Option<Hit> {
        if self.blocks.is_empty() {
            self.closest_in_tree(origin, dir, tmin, tmax)
        } else {
            self.closest_of_all(origin, dir, tmin, tmax)
        }
    }

    /// Closest hit, testing every triangle. Among hits at the same t the first triangle in
    /// the input wins.
    fn closest_of_all(&self, origin: Vec3, dir: Vec3, tmin: f32, tmax: f32) -> Option<Hit> {
        let (o, d) = (lanes(origin), lanes(dir));
        let tmin = Vec4::splat(tmin);
        let mut best: Option<Hit> = None;
        let mut best_t = tmax;
        for b in &self.blocks {
            let (t, b1, b2, mut m) = b.test(o, d, tmin, Vec4::splat(best_t));
            while m != 0 {
                let l = m.trailing_zeros() as usize;
                m &= m - 1;
                if t[l] < best_t {
                    best_t = t[l];
                    best = Some(Hit {
                        t: t[l],
                        prim: b.prim[l],
                        b1: b1[l],
                        b2: b2[l],
                    });
                }
            }
        }
        best
    }

    /// Closest hit, through the BVH.
    fn closest_in_tree(&self, origin: Vec3, dir: Vec3, tmin: f32, tmax: f32) -> Option<Hit> {
        let (id, t, b1, b2) = self.traverse_closest(origin, dir, tmin, tmax, || {})?;
        let prim = self.original[id];
        if prim == u32::MAX {
            return None;
        }
        Some(Hit { t, prim, b1, b2 })
    }

    /// The closest hit through the BVH as (BVH-ordered triangle, t, b1, b2), calling
    /// `on_test` for each triangle tested. The triangles are tested on the ray itself (`own`,
    /// its tmax the closest hit so far); the traversal, on `tree_ray`, is told t + TREE_BACKOFF.
    #[inline(always)]
    fn traverse_closest(
        &self,
        origin: Vec3,
        dir: Vec3,
        tmin: f32,
        tmax: f32,
        mut on_test: impl FnMut(),
    ) -> Option<(usize, f32, f32, f32)> {
        let mut own = Ray::new(Vec3A::from(origin), Vec3A::from(dir), tmin, tmax);
        let mut hit = RayHit::none();
        let mut best = None;
        let tris = &self.tris;
        self.bvh
            .ray_traverse(tree_ray(origin, dir, tmin, tmax), &mut hit, |_, id| {
                on_test();
                match intersect(&tris[id], &own) {
                    Some((t, b1, b2)) => {
                        own.tmax = t;
                        best = Some((id, t, b1, b2));
                        t + TREE_BACKOFF
                    }
                    None => f32::INFINITY,
                }
            });
        best
    }

    /// True when nothing blocks the open segment (tmin, tmax).
    #[inline]
    pub fn unoccluded(&self, origin: Vec3, dir: Vec3, tmin: f32, tmax: f32) -> bool {
        if self.blocks.is_empty() {
            self.unoccluded_in_tree(origin, dir, tmin, tmax)
        } else {
            let (o, d) = (lanes(origin), lanes(dir));
            let (tmin, tmax) = (Vec4::splat(tmin), Vec4::splat(tmax));
            self.blocks.iter().all(|b| b.test(o, d, tmin, tmax).3 == 0)
        }
    }

    /// `unoccluded` through the BVH.
    fn unoccluded_in_tree(&self, origin: Vec3, dir: Vec3, tmin: f32, tmax: f32) -> bool {
        let own = Ray::new(Vec3A::from(origin), Vec3A::from(dir), tmin, tmax);
        let tris = &self.tris;
        self.bvh
            .ray_traverse_miss(tree_ray(origin, dir, tmin, tmax), |_, id| {
                // any hit of the segment blocks it, whatever the shifted t rounds to
                intersect(&tris[id], &own).map_or(f32::INFINITY, |_| f32::NEG_INFINITY)
            })
    }

    /// Number of triangle tests made by a closest-hit query (a tree-quality probe).
    pub fn count_tests(&self, origin: Vec3, dir: Vec3) -> usize {
        let mut n = 0;
        self.traverse_closest(origin, dir, 0.0, f32::INFINITY, || n += 1);
        n
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::rng::{uniform_sphere, Purpose, Rng};

    /// obvhs builds the tree in parallel (its `parallel` feature, on the loading thread's
    /// rayon pool): the tree must be the same for any number of threads, as the images and
    /// the shards of a render on machines of different sizes depend on it.
    #[test]
    fn the_tree_is_the_same_for_any_thread_count() {
        let mut tris = closed_box(40);
        let mut rng = Rng::new(9, 0, Purpose::LightPath, 0);
        for _ in 0..20_000 {
            let c = Vec3::splat(0.5) + 0.3 * uniform_sphere((rng.uniform(), rng.uniform()));
            let d = 0.01 * uniform_sphere((rng.uniform(), rng.uniform()));
            let e = 0.01 * uniform_sphere((rng.uniform(), rng.uniform()));
            tris.push([c, c + d, c + e]);
        }
        let build = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| Geometry::build(&tris))
        };
        let one = build(1);
        for threads in [2, 3, 4] {
            let g = build(threads);
            assert!(g.bvh == one.bvh, "another tree with {threads} threads");
            assert_eq!(g.original, one.original);
        }
    }

    /// A closed axis-aligned box [0,1]^3 made of 12 triangles, each wall split
    /// into a grid of quads so the tree has something to organise.
    pub fn closed_box(divisions: usize) -> Vec<[Vec3; 3]> {
        let mut tris = Vec::new();
        let n = divisions as f32;
        for axis in 0..3 {
            for side in [0.0f32, 1.0] {
                for i in 0..divisions {
                    for j in 0..divisions {
                        let p = |a: f32, b: f32| {
                            let mut v = [0.0; 3];
                            v[axis] = side;
                            v[(axis + 1) % 3] = a / n;
                            v[(axis + 2) % 3] = b / n;
                            Vec3::from(v)
                        };
                        let (a, b) = (i as f32, j as f32);
                        tris.push([p(a, b), p(a + 1.0, b), p(a + 1.0, b + 1.0)]);
                        tris.push([p(a, b), p(a + 1.0, b + 1.0), p(a, b + 1.0)]);
                    }
                }
            }
        }
        tris
    }

    #[test]
    fn no_ray_escapes_a_closed_box() {
        let geo = Geometry::build(&closed_box(8));
        let mut rng = Rng::new(3, 0, Purpose::PathTracer, 0);
        let mut escaped = 0;
        for _ in 0..200_000 {
            let o = Vec3::new(rng.uniform(), rng.uniform(), rng.uniform()) * 0.98 + 0.01;
            let d = uniform_sphere(rng.uniform2());
            if geo.closest(o, d, 0.0, f32::INFINITY).is_none() {
                escaped += 1;
            }
        }
        assert_eq!(escaped, 0, "rays escaped the closed box");
    }

    #[test]
    fn rays_aimed_at_shared_edges_still_hit() {
        // Rays from the centre straight at the diagonal edge of each wall's quads, in a box
        // of 12 triangles (all tested) and one of 48 (the tree).
        for divisions in [1, 2] {
            let geo = Geometry::build(&closed_box(divisions));
            assert_eq!(geo.blocks.is_empty(), divisions == 2);
            let c = Vec3::new(0.5, 0.5, 0.25);
            let mut rng = Rng::new(4, 0, Purpose::PathTracer, 0);
            for _ in 0..20_000 {
                let t = rng.uniform() / divisions as f32;
                let target = Vec3::new(0.0, t, t); // the x=0 wall's diagonal
                let d = (target - c).normalize();
                let h = geo
                    .closest(c, d, 0.0, f32::INFINITY)
                    .expect("leaked through an edge");
                assert!((h.t - (target - c).length()).abs() < 1e-4);
            }
        }
    }

    /// The closest hit by `intersect`, one triangle after another in input order (the first
    /// of equal t wins).
    pub(crate) fn scalar_closest(
        tris: &[[Vec3; 3]],
        o: Vec3,
        d: Vec3,
        tmin: f32,
        tmax: f32,
    ) -> Option<Hit> {
        let mut ray = Ray::new(o.into(), d.into(), tmin, tmax);
        let mut best = None;
        for (prim, t) in tris.iter().enumerate() {
            if let Some((t, b1, b2)) = intersect(&to_triangle(t), &ray) {
                ray.tmax = t;
                let prim = prim as u32;
                best = Some(Hit { t, prim, b1, b2 });
            }
        }
        best
    }

    #[test]
    fn testing_every_triangle_is_the_scalar_test_of_each() {
        // The embedded Cornell box, closed boxes of 11, 12 and 31 triangles (the last block
        // full or not), and one of 48, past the limit, which keeps the tree.
        let scene = crate::scene::default_scene().unwrap();
        let cases = [
            scene.tri_vertices.clone(),
            closed_box(1),
            closed_box(1)[..11].to_vec(),
            closed_box(2)[..ALL_TRIANGLES_MAX - 1].to_vec(),
        ];
        let mut rng = Rng::new(6, 0, Purpose::PathTracer, 0);
        for tris in &cases {
            assert!(tris.len() <= ALL_TRIANGLES_MAX);
            let geo = Geometry::build(tris);
            assert_eq!(geo.blocks.len(), tris.len().div_ceil(4));
            let (lo, ext) = (geo.bounds_min, geo.bounds_max - geo.bounds_min);
            let mut hits = 0;
            for i in 0..20_000 {
                let o = lo + ext * Vec3::new(rng.uniform(), rng.uniform(), rng.uniform());
                let d = uniform_sphere(rng.uniform2());
                let (tmin, tmax) = if i % 2 == 0 {
                    (0.0, f32::INFINITY)
                } else {
                    (0.05 * rng.uniform(), 0.5 * rng.uniform())
                };
                let got = geo.closest(o, d, tmin, tmax);
                let want = scalar_closest(tris, o, d, tmin, tmax);
                let key = |h: Option<Hit>| h.map(|h| (h.t, h.prim, h.b1, h.b2));
                assert_eq!(key(got), key(want), "from {o} along {d}");
                assert_eq!(geo.unoccluded(o, d, tmin, tmax), want.is_none());
                hits += want.is_some() as usize;
            }
            // Open boxes let some rays out, short segments miss; most hit.
            assert!(hits > 8_000, "{hits} hits");
        }
        let big = Geometry::build(&closed_box(2));
        assert!(big.blocks.is_empty());
    }

    #[test]
    fn the_tree_finds_hits_closer_than_its_traversal_epsilon() {
        // obvhs culls nodes left before t = 1e-4. Rays from 1e-6 to 1e-4 off a wall of a
        // 48-triangle box (past the limit: the tree), aimed at it; and the whole box scaled
        // to 1e-4 across, from random points inside. Both against the scalar test of every
        // triangle, and the shadow test against both.
        let mut rng = Rng::new(7, 0, Purpose::PathTracer, 0);
        let unit = closed_box(2);
        let tiny: Vec<[Vec3; 3]> = unit.iter().map(|t| t.map(|v| v * 1e-4)).collect();
        for (tris, scale) in [(&unit, 1.0f32), (&tiny, 1e-4)] {
            let geo = Geometry::build(tris);
            assert!(geo.blocks.is_empty());
            let mut close = 0;
            for i in 0..20_000 {
                let p = Vec3::new(rng.uniform(), rng.uniform(), rng.uniform());
                let (o, d) = if scale == 1.0 {
                    // off the x = 0 wall by 1e-6..1e-4, heading into it
                    let o = Vec3::new(1e-6 + 1e-4 * rng.uniform(), p.y, p.z);
                    let d = uniform_sphere(rng.uniform2());
                    (o, Vec3::new(-d.x.abs().max(0.05), d.y, d.z).normalize())
                } else {
                    (p * 0.98e-4 + 1e-7, uniform_sphere(rng.uniform2()))
                };
                let tmax = if i % 3 == 0 {
                    2e-5 * scale / 1e-4
                } else {
                    f32::INFINITY
                };
                let want = scalar_closest(tris, o, d, 0.0, tmax);
                let got = geo.closest(o, d, 0.0, tmax);
                let key = |h: Option<Hit>| h.map(|h| (h.t, h.prim, h.b1, h.b2));
                assert_eq!(key(got), key(want), "from {o} along {d}");
                assert_eq!(geo.unoccluded(o, d, 0.0, tmax), want.is_none());
                close += want.is_some_and(|h| h.t < 1e-4) as usize;
            }
            assert!(close > 5_000, "{close} hits under 1e-4");
        }
    }

    #[test]
    fn padding_keeps_the_tree_cheap_for_walls_on_the_bounds() {
        let tris = closed_box(16);
        let padded = Geometry::build(&tris);
        let mut rng = Rng::new(5, 0, Purpose::PathTracer, 0);
        let mut tests = 0usize;
        let rays = 5_000;
        for _ in 0..rays {
            let o = Vec3::new(rng.uniform(), rng.uniform(), rng.uniform()) * 0.9 + 0.05;
            let d = uniform_sphere(rng.uniform2());
            tests += padded.count_tests(o, d);
        }
        let per_ray = tests as f64 / rays as f64;
        // 3072 triangles; a sound tree tests a few dozen per ray.
        assert!(
            per_ray < 100.0,
            "padded tree tests {per_ray} triangles per ray"
        );
    }
}

#[cfg(test)]
mod brute_force {
    use super::*;
    use crate::rng::{uniform_sphere, Purpose, Rng};

    /// The BVH's closest hit equals a loop over every triangle, on the embedded Cornell box.
    #[test]
    fn closest_hit_matches_brute_force_on_the_cornell_box() {
        let scene = crate::scene::default_scene().unwrap();
        let tris = &scene.tri_vertices;
        let geo = &scene.geometry;
        let mut rng = Rng::new(8, 0, Purpose::PathTracer, 0);
        let lo = geo.bounds_min;
        let ext = geo.bounds_max - lo;
        let mut mismatches = 0;
        for _ in 0..20_000 {
            let o = lo + ext * Vec3::new(rng.uniform(), rng.uniform(), rng.uniform());
            let d = uniform_sphere(rng.uniform2());
            let brute = super::tests::scalar_closest(tris, o, d, 0.0, f32::INFINITY)
                .map_or(f32::INFINITY, |h| h.t);
            let bvh = geo
                .closest_in_tree(o, d, 0.0, f32::INFINITY)
                .map_or(f32::INFINITY, |h| h.t);
            if brute != bvh {
                mismatches += 1;
            }
            let occl = geo.unoccluded_in_tree(o, d, 0.0, brute * 0.999);
            assert!(
                occl || brute == f32::INFINITY,
                "shadow ray blocked before the first hit"
            );
            assert_eq!(
                geo.unoccluded_in_tree(o, d, 0.0, brute * 1.001),
                brute == f32::INFINITY,
                "shadow ray through the first hit"
            );
        }
        assert_eq!(mismatches, 0);
    }
}
