//! Scattering at a surface: sampling of the closed set of materials.
//!
//! Directions point away from the surface. Specular lobes carry solid-angle pdf 1 by
//! convention: a delta pdf appears once in every technique that samples it, so it cancels
//! from every MIS ratio (see `mis.rs`).

use crate::rng::{cosine_hemisphere, Rng};
use glam::Vec3;
use std::f32::consts::FRAC_1_PI;

/// Surface scattering; a closed set matched in the hot loops.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Material {
    /// Two-sided Lambertian with albedo `Kd`.
    Diffuse { albedo: Vec3 },
    /// Ideal mirror with reflectance `Ks`.
    Mirror { reflectance: Vec3 },
    /// Ideal smooth dielectric with index of refraction `Ni`.
    Glass { ior: f32 },
}

impl Material {
    pub fn is_diffuse(&self) -> bool {
        matches!(self, Material::Diffuse { .. })
    }
}

/// What a face without a material gets: gray Lambert 0.5.
pub const DEFAULT_MATERIAL: Material = Material::Diffuse {
    albedo: Vec3::splat(0.5),
};

/// Which quantity a path carries: radiance (camera paths) or flux (light paths). They differ
/// only at refraction, where radiance is scaled by (eta_from / eta_to)^2.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    Radiance,
    Importance,
}

pub struct Scatter {
    pub dir: Vec3,
    /// f * |cos| / pdf (the path-throughput multiplier), before Russian roulette.
    pub weight: Vec3,
    /// Solid-angle pdf (1 for specular lobes).
    pub pdf: f32,
    pub specular: bool,
}

/// Lambertian BRDF value for albedo `a`.
#[inline]
pub fn lambert(albedo: Vec3) -> Vec3 {
    albedo * FRAC_1_PI
}

/// Fresnel reflectance of a smooth dielectric; `cos_i` > 0, `eta` = n_from / n_to.
#[inline]
fn fresnel(cos_i: f32, eta: f32) -> (f32, f32) {
    let sin2_t = eta * eta * (1.0 - cos_i * cos_i);
    if sin2_t >= 1.0 {
        return (1.0, 0.0);
    }
    let cos_t = (1.0 - sin2_t).sqrt();
    let rs = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    let rp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    (0.5 * (rs * rs + rp * rp), cos_t)
}

/// Sample a scattered direction. `n` is the shading normal (any orientation), `ng` the
/// geometric normal, `wo` the direction back along the arriving path. Always inlined (into
/// the light and the camera pass): a call would return its `Scatter` through memory.
#[inline(always)]
pub fn sample(
    mat: &Material,
    n: Vec3,
    ng: Vec3,
    wo: Vec3,
    rng: &mut Rng,
    mode: Transport,
) -> Option<Scatter> {
    let cos_o = n.dot(wo);
    let nf = if cos_o >= 0.0 { n } else { -n };
    let s = match *mat {
        Material::Diffuse { albedo } => {
            let dir = cosine_hemisphere(nf, rng.uniform2());
            let c = dir.dot(nf);
            if c <= 0.0 {
                return None;
            }
            Scatter {
                dir,
                weight: albedo,
                pdf: c * FRAC_1_PI,
                specular: false,
            }
        }
        Material::Mirror { reflectance } => Scatter {
            dir: (2.0 * wo.dot(nf) * nf - wo).normalize(),
            weight: reflectance,
            pdf: 1.0,
            specular: true,
        },
        Material::Glass { ior } => {
            // n points outside; entering when wo is on the outside.
            let entering = cos_o > 0.0;
            let eta = if entering { 1.0 / ior } else { ior };
            let cos_i = cos_o.abs();
            let (f, cos_t) = fresnel(cos_i, eta);
            if rng.uniform() < f {
                Scatter {
                    dir: (2.0 * wo.dot(nf) * nf - wo).normalize(),
                    weight: Vec3::ONE,
                    pdf: 1.0,
                    specular: true,
                }
            } else {
                let dir = (-wo * eta + nf * (eta * cos_i - cos_t)).normalize();
                let scale = if mode == Transport::Radiance {
                    eta * eta
                } else {
                    1.0
                };
                Scatter {
                    dir,
                    weight: Vec3::splat(scale),
                    pdf: 1.0,
                    specular: true,
                }
            }
        }
    };
    // Reject directions that cross the geometric surface the wrong way (shading-normal leaks).
    let reflect_side = ng.dot(wo) * ng.dot(s.dir);
    let transmits = matches!(mat, Material::Glass { .. }) && s.dir.dot(nf) < 0.0;
    if (!transmits && reflect_side <= 0.0) || (transmits && reflect_side >= 0.0) {
        return None;
    }
    Some(s)
}

/// Continuation probability for Russian roulette at a vertex with throughput multiplier `w`.
#[inline]
pub fn continue_probability(w: Vec3) -> f32 {
    w.max_element().clamp(0.05, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Purpose;

    #[test]
    fn glass_conserves_energy_and_refracts_by_snell() {
        let mat = Material::Glass { ior: 1.5 };
        let n = Vec3::Z;
        let wo = Vec3::new(0.6, 0.0, 0.8);
        let mut rng = Rng::new(1, 0, Purpose::LightPath, 0);
        let (mut refl, mut refr) = (0, 0);
        for _ in 0..100_000 {
            let s = sample(&mat, n, n, wo, &mut rng, Transport::Importance).unwrap();
            assert_eq!(s.weight, Vec3::ONE);
            if s.dir.z > 0.0 {
                refl += 1;
            } else {
                refr += 1;
                let sin_t = (s.dir.x * s.dir.x + s.dir.y * s.dir.y).sqrt();
                assert!((sin_t * 1.5 - 0.6).abs() < 1e-4, "Snell's law");
            }
        }
        let (f, _) = fresnel(0.8, 1.0 / 1.5);
        let p = refl as f64 / (refl + refr) as f64;
        let se = (f as f64 * (1.0 - f as f64) / 100_000.0).sqrt();
        assert!(
            (p - f as f64).abs() < 4.0 * se,
            "reflect fraction {p} vs Fresnel {f}"
        );
    }

    #[test]
    fn mirror_reflects_about_the_normal() {
        let mat = Material::Mirror {
            reflectance: Vec3::splat(0.9),
        };
        let mut rng = Rng::new(1, 0, Purpose::LightPath, 0);
        let wo = Vec3::new(0.3, 0.4, 0.866).normalize();
        let s = sample(&mat, Vec3::Z, Vec3::Z, wo, &mut rng, Transport::Radiance).unwrap();
        assert!((s.dir - Vec3::new(-wo.x, -wo.y, wo.z)).length() < 1e-5);
        assert!(s.specular);
    }
}
