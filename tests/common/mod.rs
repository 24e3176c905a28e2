#![allow(dead_code)]
use bdpm::noise::Estimator;
use bdpm::render::{Integrator, Renderer, Settings};
use bdpm::scene::{Camera, MeshData, RenderDefaults, Scene, DEFAULT_MATERIAL};
use glam::Vec3;
use std::sync::Arc;

pub fn settings(nf: u64, nb: u32, radius: f32, integrator: Integrator) -> Settings {
    Settings {
        nf,
        nb,
        nb_map: None,
        radius,
        diffuse_depth: 1,
        max_length: 10,
        seed: 1,
        integrator,
        estimator: Estimator::U,
        stats: integrator == Integrator::Bdpm,
        schedule: bdpm::render::Schedule::Every,
    }
}

pub fn paper_scene(w: u32, h: u32) -> Arc<Scene> {
    let mut s = bdpm::scene::load_scene(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets/paper_cornell.toml"
    )))
    .unwrap();
    s.camera = s.camera.with_resolution(w, h);
    Arc::new(s)
}

/// A 20 x 20 gray (albedo 0.5) plane at y = 0, a point light of intensity 1 at height
/// `h`, a camera at height 2 looking straight down (vfov 60 degrees).
pub fn plane_scene(h: f32, res: u32) -> Arc<Scene> {
    plane_scene_to(h, res, 10.0)
}

/// The plane of `plane_scene` cut at world x = `edge` (it spans x from -10 to `edge`): where
/// the edge lies in view, the density of photons steps from the plane's to none. The camera's
/// right is world -x, so the plane fills the image's right side.
pub fn plane_scene_to(h: f32, res: u32, edge: f32) -> Arc<Scene> {
    let c = [
        Vec3::new(-10.0, 0.0, -10.0),
        Vec3::new(edge, 0.0, -10.0),
        Vec3::new(edge, 0.0, 10.0),
        Vec3::new(-10.0, 0.0, 10.0),
    ];
    let mesh = MeshData {
        tris: vec![[c[0], c[1], c[2]], [c[0], c[2], c[3]]],
        normals: vec![None, None],
        material: vec![DEFAULT_MATERIAL; 2],
        emission: vec![Vec3::ZERO; 2],
    };
    let forward = Vec3::NEG_Y;
    let up0 = Vec3::Z;
    let right = forward.cross(up0).normalize();
    let camera = Camera {
        eye: Vec3::new(0.0, 2.0, 0.0),
        forward,
        right,
        up: right.cross(forward),
        tan_half_vfov: 30f32.to_radians().tan(),
        width: res,
        height: res,
    };
    Arc::new(
        Scene::from_parts(
            "plane",
            camera,
            vec![mesh],
            vec![(Vec3::new(0.0, h, 0.0), Vec3::ONE)],
            RenderDefaults::default(),
        )
        .unwrap(),
    )
}

/// Per-iteration region means of luminance S over `iters` iterations: (mean, standard error).
/// The standard error comes from the spread across iterations, so it includes the
/// correlation between pixels that share light paths.
pub fn region_mean(r: &mut Renderer, roi: [u32; 4], iters: usize) -> (f64, f64) {
    let mut prev: Vec<f64> = r
        .accum
        .iter()
        .map(|a| a.totals().x[bdpm::noise::sum::S])
        .collect();
    let mut vals = Vec::new();
    for _ in 0..iters {
        r.iterate();
        let mut sum = 0.0;
        let mut n = 0.0;
        for y in roi[1]..roi[3] {
            for x in roi[0]..roi[2] {
                let p = (y * r.width + x) as usize;
                sum += r.accum[p].totals().x[bdpm::noise::sum::S] - prev[p];
                n += 1.0;
            }
        }
        vals.push(sum / n);
        prev = r
            .accum
            .iter()
            .map(|a| a.totals().x[bdpm::noise::sum::S])
            .collect();
    }
    let m = vals.iter().sum::<f64>() / vals.len() as f64;
    let v = vals.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (vals.len() - 1) as f64;
    (m, (v / vals.len() as f64).sqrt())
}

/// The exact radiance of pixel (px, py) of `plane_scene(h, res)`, its area integrated on an
/// n x n grid: L(x) = (rho / pi) I h / (h^2 + |x|^2)^(3/2) with rho = 0.5, I = 1.
pub fn analytic_pixel(h: f64, res: u32, px: u32, py: u32, n: u32) -> f64 {
    analytic_pixel_to(h, res, px, py, n, f64::INFINITY)
}

/// The same for `plane_scene_to(h, res, edge)`: what lies beyond the edge is black.
pub fn analytic_pixel_to(h: f64, res: u32, px: u32, py: u32, n: u32, edge: f64) -> f64 {
    let t = 30f64.to_radians().tan();
    let mut acc = 0.0;
    for a in 0..n {
        for b in 0..n {
            let sx = (2.0 * (px as f64 + (a as f64 + 0.5) / n as f64) / res as f64 - 1.0) * t;
            let sy = (1.0 - 2.0 * (py as f64 + (b as f64 + 0.5) / n as f64) / res as f64) * t;
            // camera 2 above the plane looking down: hit at world x = -2 sx (the camera's
            // right is -x), z = 2 sy
            if -2.0 * sx > edge {
                continue;
            }
            let d2 = h * h + 4.0 * (sx * sx + sy * sy);
            acc += 0.5 / std::f64::consts::PI * h / d2.powf(1.5);
        }
    }
    acc / (n * n) as f64
}
