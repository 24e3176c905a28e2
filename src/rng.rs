//! Replayable randomness: every path draws from its own PCG stream, derived from
//! (seed, iteration, purpose, index). Results therefore never depend on how rayon
//! schedules the work, so the same seed gives the same image at any thread count.

use glam::Vec3;
use rand_core::RngCore;
use rand_pcg::Pcg32;
use std::f32::consts::PI;

/// What a stream is used for; keeps light and camera streams disjoint.
#[derive(Clone, Copy)]
#[repr(u64)]
pub enum Purpose {
    LightPath = 1,
    CameraPath = 2,
    PathTracer = 3,
}

fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A small PCG32 stream with the sampling helpers the integrators need.
pub struct Rng(Pcg32);

impl Rng {
    pub fn new(seed: u64, iteration: u64, purpose: Purpose, index: u64) -> Self {
        let a = splitmix64(seed ^ splitmix64(iteration.wrapping_add(0x1234_5678)));
        let b = splitmix64(a ^ (purpose as u64).wrapping_mul(0xD1B5_4A32_D192_ED03));
        let state = splitmix64(b ^ splitmix64(index));
        let stream = splitmix64(state ^ 0xA076_1D64_78BD_642F);
        Rng(Pcg32::new(state, stream))
    }

    /// Uniform in [0, 1).
    #[inline]
    pub fn uniform(&mut self) -> f32 {
        (self.0.next_u32() >> 8) as f32 * (1.0 / 16_777_216.0)
    }

    #[inline]
    pub fn uniform2(&mut self) -> (f32, f32) {
        (self.uniform(), self.uniform())
    }
}

/// An orthonormal basis around `n` (Duff et al. 2017).
#[inline]
pub fn basis(n: Vec3) -> (Vec3, Vec3) {
    let sign = 1.0f32.copysign(n.z);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    (
        Vec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x),
        Vec3::new(b, sign + n.y * n.y * a, -n.y),
    )
}

/// (sin, cos) of 2 pi `u` for `u` in [0, 1), within 4e-7 of the exact values (tested):
/// the turn split into quarters, the angle within its quarter in [-pi/4, pi/4], and the
/// Taylor polynomials there (degree 7 and 8, whose first omitted terms are below 3.2e-7
/// and 2.5e-8). Inlined where directions are sampled, it costs a few multiplies where the
/// library's `sin_cos` is a call.
#[inline(always)]
pub fn sin_cos_turn(u: f32) -> (f32, f32) {
    let q4 = 4.0 * u;
    // q4.round() for q4 >= 0, without its call to libm (the baseline has no rounding
    // instruction): the floor by truncation, plus one where the fraction (exact) is 0.5 or more
    let f = q4 as u32;
    let q = f + (q4 - f as f32 >= 0.5) as u32;
    let a = (q4 - q as f32) * (0.5 * PI);
    let a2 = a * a;
    let s = a * (1.0 + a2 * (-1.0 / 6.0 + a2 * (1.0 / 120.0 + a2 * (-1.0 / 5040.0))));
    let c = 1.0 + a2 * (-0.5 + a2 * (1.0 / 24.0 + a2 * (-1.0 / 720.0 + a2 * (1.0 / 40320.0))));
    // Rotate by the q quarter turns (q from 0 to 4): (s, c), (c, -s), (-s, -c), (-c, s) for
    // q mod 4 = 0, 1, 2, 3. Without a branch (q is random: a branch on it is mispredicted
    // three times in four): swap where q is odd, then flip the sign bits.
    let odd = 0u32.wrapping_sub(q & 1);
    let (sb, cb) = (s.to_bits(), c.to_bits());
    let (a, b) = ((cb & odd) | (sb & !odd), (sb & odd) | (cb & !odd));
    (
        f32::from_bits(a ^ ((q & 2) << 30)),
        f32::from_bits(b ^ (((q + 1) & 2) << 30)),
    )
}

/// Cosine-weighted direction about `n` (a unit vector); its solid-angle pdf is cos/pi.
/// The direction is unit length to rounding (r^2 + z^2 = 1 in an orthonormal basis), not
/// normalised again.
#[inline]
pub fn cosine_hemisphere(n: Vec3, u: (f32, f32)) -> Vec3 {
    let r = u.0.sqrt();
    let (sin, cos) = sin_cos_turn(u.1);
    let (t, b) = basis(n);
    let z = (1.0 - u.0).max(0.0).sqrt();
    t * (r * cos) + b * (r * sin) + n * z
}

/// Uniform direction on the sphere; pdf 1/(4 pi).
#[inline]
pub fn uniform_sphere(u: (f32, f32)) -> Vec3 {
    let z = 1.0 - 2.0 * u.0;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let (sin, cos) = sin_cos_turn(u.1);
    Vec3::new(r * cos, r * sin, z)
}

/// Uniform point on a triangle, as barycentrics (b1, b2).
#[inline]
pub fn uniform_triangle(u: (f32, f32)) -> (f32, f32) {
    let s = u.0.sqrt();
    (1.0 - s, u.1 * s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_replayable_and_distinct() {
        let mut a = Rng::new(1, 2, Purpose::LightPath, 3);
        let mut b = Rng::new(1, 2, Purpose::LightPath, 3);
        let mut c = Rng::new(1, 2, Purpose::CameraPath, 3);
        let xa: Vec<f32> = (0..8).map(|_| a.uniform()).collect();
        let xb: Vec<f32> = (0..8).map(|_| b.uniform()).collect();
        let xc: Vec<f32> = (0..8).map(|_| c.uniform()).collect();
        assert_eq!(xa, xb);
        assert_ne!(xa, xc);
    }

    #[test]
    fn sin_cos_turn_is_within_4e_7_of_the_exact_values() {
        // every 2^-20 of the turn, and the ends of each quarter
        let mut worst = 0.0f64;
        let us = (0..1 << 20).map(|i| i as f32 / (1 << 20) as f32).chain([
            0.125,
            0.375,
            0.625,
            0.875,
            1.0 - f32::EPSILON / 2.0,
        ]);
        for u in us {
            let (s, c) = sin_cos_turn(u);
            let a = std::f64::consts::TAU * u as f64;
            worst = worst
                .max((s as f64 - a.sin()).abs())
                .max((c as f64 - a.cos()).abs());
        }
        assert!(worst < 4e-7, "worst error {worst:e}");
    }

    #[test]
    fn sampled_directions_are_unit_length() {
        let mut rng = Rng::new(3, 0, Purpose::LightPath, 0);
        let n = Vec3::new(-0.2, 0.9, 0.1).normalize();
        for _ in 0..100_000 {
            let (a, b) = (
                cosine_hemisphere(n, rng.uniform2()),
                uniform_sphere(rng.uniform2()),
            );
            assert!((a.length() - 1.0).abs() < 2e-6 && (b.length() - 1.0).abs() < 2e-6);
        }
        for n in [Vec3::Z, -Vec3::Z, Vec3::X, Vec3::new(0.0, 0.6, -0.8)] {
            let d = cosine_hemisphere(n, (0.3, 0.7));
            assert!((d.length() - 1.0).abs() < 2e-6, "{n}");
        }
    }

    #[test]
    fn cosine_sampling_has_the_right_mean_cosine() {
        // E[cos] under pdf cos/pi over the hemisphere is 2/3; the standard
        // deviation of cos is sqrt(1/2 - 4/9), so with N samples the mean's
        // standard error is 0.2357/sqrt(N). Allow 4 standard errors.
        let n = Vec3::new(0.3, -0.5, 0.8).normalize();
        let mut rng = Rng::new(7, 0, Purpose::LightPath, 0);
        let count = 200_000;
        let mut sum = 0.0f64;
        for _ in 0..count {
            let d = cosine_hemisphere(n, rng.uniform2());
            assert!(d.dot(n) >= -1e-6);
            sum += d.dot(n) as f64;
        }
        let mean = sum / count as f64;
        let se = (0.5f64 - 4.0 / 9.0).sqrt() / (count as f64).sqrt();
        assert!((mean - 2.0 / 3.0).abs() < 4.0 * se, "mean cos {mean}");
    }
}
