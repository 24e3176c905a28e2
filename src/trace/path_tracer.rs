//! The reference: a unidirectional path tracer with next-event estimation to point and
//! area lights, MIS (balance heuristic) between light and BSDF sampling for area lights,
//! and Russian roulette. Same scene, same path-length limit as BDPM.

use crate::rng::{uniform_triangle, Purpose, Rng};
use crate::scene::material::{continue_probability, lambert, sample, Transport};
use crate::scene::offset::offset_origin;
use crate::scene::{Light, Material, Scene};
use glam::Vec3;
use std::f32::consts::FRAC_1_PI;

fn light_pdf_sa(scene: &Scene, tri: u32, d2: f32, cos_l: f32) -> f32 {
    let li = scene.tri_light[tri as usize];
    if li == u32::MAX || cos_l <= 0.0 {
        return 0.0;
    }
    scene.light_prob[li as usize] / scene.tri_area(tri) * d2 / cos_l
}

/// Radiance along one camera ray through image position (px, py).
pub fn radiance(scene: &Scene, rng: &mut Rng, px: f32, py: f32, max_length: u32) -> Vec3 {
    let mut origin = scene.camera.eye;
    let mut dir = scene.camera.direction(px, py);
    let mut tp = Vec3::ONE;
    let mut l = Vec3::ZERO;
    let mut prev_specular = true;
    let mut prev_pdf = 1.0f32;
    for seg in 1..=max_length {
        let Some(hit) = scene.intersect(origin, dir) else {
            break;
        };
        let (pos, err, ng, n, wo) = (hit.pos, hit.err, hit.ng, hit.n, hit.wo);
        let le = scene.tri_emission[hit.prim as usize];
        let cos_l = ng.dot(wo);
        if le != Vec3::ZERO && cos_l > 0.0 {
            if prev_specular {
                l += tp * le;
            } else {
                let pl = light_pdf_sa(scene, hit.prim, hit.t * hit.t, cos_l);
                l += tp * le * (prev_pdf / (prev_pdf + pl));
            }
        }
        if seg == max_length {
            break;
        }
        let mat = hit.material;
        let nf = if n.dot(wo) >= 0.0 { n } else { -n };
        let off = if ng.dot(wo) >= 0.0 { ng } else { -ng };
        if let Material::Diffuse { albedo } = mat {
            // Next-event estimation: one light chosen by power.
            let li = scene.pick_light(rng.uniform());
            let prob = scene.light_prob[li];
            let f = lambert(albedo);
            let p = offset_origin(pos, err, ng, off);
            match scene.lights[li] {
                Light::Point {
                    position,
                    intensity,
                } => {
                    let d = position - p;
                    let dist2 = d.length_squared();
                    let wi = d / dist2.sqrt();
                    let c = nf.dot(wi);
                    if c > 0.0
                        && off.dot(wi) > 0.0
                        && scene.geometry.unoccluded(p, wi, 0.0, dist2.sqrt())
                    {
                        l += tp * f * intensity * (c / dist2 / prob);
                    }
                }
                Light::Area { tri, radiance } => {
                    let t = scene.tri_vertices[tri as usize];
                    let (b1, b2) = uniform_triangle(rng.uniform2());
                    let q = t[0] * (1.0 - b1 - b2) + t[1] * b1 + t[2] * b2;
                    let d = q - p;
                    let dist2 = d.length_squared();
                    let dist = dist2.sqrt();
                    let wi = d / dist;
                    let c = nf.dot(wi);
                    let cl = -scene.geometric_normal(tri).dot(wi);
                    if c > 0.0
                        && cl > 0.0
                        && off.dot(wi) > 0.0
                        && scene.geometry.unoccluded(p, wi, 0.0, dist * (1.0 - 1e-4))
                    {
                        let pl = prob / scene.tri_area(tri) * dist2 / cl;
                        let pb = c * FRAC_1_PI;
                        l += tp * f * radiance * (c / pl * (pl / (pl + pb)));
                    }
                }
            }
        }
        let Some(sc) = sample(&mat, n, ng, wo, rng, Transport::Radiance) else {
            break;
        };
        let mut w = sc.weight;
        if seg >= 2 {
            let q = continue_probability(sc.weight);
            if rng.uniform() >= q {
                break;
            }
            w /= q;
        }
        tp *= w;
        prev_specular = sc.specular;
        prev_pdf = sc.pdf;
        origin = offset_origin(pos, err, ng, sc.dir);
        dir = sc.dir;
    }
    l
}

/// Average of `n` jittered paths through pixel (x, y).
pub fn render_pixel(
    scene: &Scene,
    seed: u64,
    iteration: u64,
    x: u32,
    y: u32,
    n: u32,
    max_length: u32,
) -> Vec3 {
    let pixel = y as u64 * scene.camera.width as u64 + x as u64;
    let mut sum = Vec3::ZERO;
    for j in 0..n {
        let mut rng = Rng::new(
            seed,
            iteration,
            Purpose::PathTracer,
            (pixel << 24) | j as u64,
        );
        let (u, v) = rng.uniform2();
        sum += radiance(scene, &mut rng, x as f32 + u, y as f32 + v, max_length);
    }
    sum / n as f32
}
