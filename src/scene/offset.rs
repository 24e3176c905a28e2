//! Ray origins that do not re-hit the surface they leave, whatever the scene's size.
//!
//! A hit point is computed from the triangle's corners and its barycentrics, with a bound on
//! its floating-point error per component (pbrt-v4's bound for that sum: gamma(7) times the
//! sum of |b_i v_i|). A ray leaving it starts past that bound along the geometric normal, on
//! the side it leaves by, rounded one ulp further away. The offset scales with the corners'
//! own magnitudes, not with the scene: a small box next to a 10^6-wide ground plane keeps
//! its light paths inside the box.

use glam::Vec3;

/// gamma(n) = n u / (1 - n u), u = 2^-24: the relative error bound of n f32 operations.
#[inline]
pub fn gamma(n: i32) -> f32 {
    let u = f32::EPSILON * 0.5;
    (n as f32 * u) / (1.0 - n as f32 * u)
}

/// The point at barycentrics (b1, b2) of triangle `t`, and its error bound per component.
#[inline]
pub fn hit_point(t: &[Vec3; 3], b1: f32, b2: f32) -> (Vec3, Vec3) {
    let b0 = 1.0 - b1 - b2;
    let (a, b, c) = (t[0] * b0, t[1] * b1, t[2] * b2);
    let p = a + b + c;
    let err = (a.abs() + b.abs() + c.abs()) * gamma(7);
    (p, err)
}

/// The origin of a ray leaving `p` (error bound `err`) in direction `w`, off a surface of
/// geometric normal `ng`.
#[inline(always)]
pub fn offset_origin(p: Vec3, err: Vec3, ng: Vec3, w: Vec3) -> Vec3 {
    let d = ng.abs().dot(err);
    let off = if w.dot(ng) < 0.0 { -ng * d } else { ng * d };
    let po = p + off;
    let away = |x: f32, o: f32| {
        if o > 0.0 {
            x.next_up()
        } else if o < 0.0 {
            x.next_down()
        } else {
            x
        }
    };
    Vec3::new(away(po.x, off.x), away(po.y, off.y), away(po.z, off.z))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on triangles of very different sizes and positions: the offset origin lies
    /// strictly on the chosen side of the triangle's plane (evaluated in f64), and close.
    #[test]
    fn offset_origins_lie_on_the_chosen_side_at_any_scale() {
        let mut s = 1u64;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32
        };
        for scale in [1e-3f32, 1.0, 1e3, 1e6] {
            for _ in 0..2000 {
                let shift = Vec3::new(next(), next(), next()) * scale * 3.0;
                let t = [
                    shift + Vec3::new(next(), next(), next()) * scale,
                    shift + Vec3::new(next(), next(), next()) * scale,
                    shift + Vec3::new(next(), next(), next()) * scale,
                ];
                let ng = (t[1] - t[0]).cross(t[2] - t[0]).normalize_or_zero();
                if ng == Vec3::ZERO {
                    continue;
                }
                let (b1, b2) = (next() * 0.5, next() * 0.5);
                let (p, e) = hit_point(&t, b1, b2);
                for w in [ng, -ng] {
                    let o = offset_origin(p, e, ng, w);
                    // Signed distance of o from the plane, in f64.
                    let n64 = ng.as_dvec3();
                    let dist = (o.as_dvec3() - t[0].as_dvec3()).dot(n64);
                    assert!(
                        dist * w.dot(ng) as f64 > 0.0,
                        "scale {scale}: origin on the wrong side"
                    );
                    assert!(
                        dist.abs() < 1e-5 * (scale as f64) * 10.0,
                        "scale {scale}: offset {dist}"
                    );
                }
            }
        }
    }
}
