//! MIS across the merge vertices of a path (balance heuristic), as in vertex merging
//! (Georgiev et al. 2012, "Light transport simulation with vertex connection and merging";
//! Vorba 2011, "Bidirectional photon mapping"), restricted to the techniques bdpm has.
//!
//! A full path v_0 (light) .. v_k (eye) can be made by merging at any of its diffuse
//! vertices v_t that the camera reaches within the diffuse depth D (the camera subpath
//! holds at most D + 1 diffuse vertices). With p_L(t), p_E(t) the area pdfs with which the
//! light and camera subpaths sample v_t, technique t has pdf
//!     p_t = prod_{u <= t} p_L(u) * prod_{u >= t} p_E(u),
//! so neighbouring techniques differ by one ratio
//!     rho(t) = p_{t-1} / p_t = p_E(t-1) / p_L(t).                                   (1)
//! Writing p_L(t) = pdf_dir(t-1) cos_t / d^2 and p_E(t-1) = pdf_rev(t) cos_{t-1} / d^2, the
//! d^2 cancel. For a Lambertian v_t, pdf_rev(t) = cos_t / pi, so
//!     rho(t) = cos_{t-1} / (pi pdf_dir(t-1)),                                        (2)
//! known when the path arrives at v_t; for a specular v_t (pdf 1 by convention)
//!     rho(t) = cos_{t-1} / (pdf_dir(t-1) cos_t).                                     (3)
//! The light subpath's own pdf at the light and the camera's at the eye never enter a
//! ratio (no technique merges at v_0 or v_k). The weight of a merge with the photon at
//! light vertex s, found by the camera's m-th diffuse vertex, is
//!     w = 1 / (1 + sum_{t' < s, valid} p_t'/p_s + sum_{t' > s, valid} p_t'/p_s),     (4)
//! the first sum built on the light path (`light_partial_sums`), the second on the camera
//! path (`CameraVertex::cam_sum` in camera_pass.rs), symmetric in form. In an
//! all-Lambertian scene every rho is 1 and w is one over the number of merge vertices
//! available.
//! Russian roulette is left out of the pdfs: any weights that sum to one over the
//! available techniques keep the estimator unbiased.

use glam::Vec3;
use std::f32::consts::PI;

/// What a vertex hands to the next one's rho, (cos_{t-1}, pdf_dir(t-1)) of (2)/(3), after
/// sampling direction `dir` with solid-angle pdf `pdf` about shading normal `n`. For a
/// cosine-sampled diffuse lobe pdf = cos / pi, so cos is pdf * pi (no dot product).
#[inline]
pub fn departure(specular: bool, dir: Vec3, n: Vec3, pdf: f32) -> (f32, f32) {
    let cos = if specular {
        dir.dot(n).abs().max(1e-8)
    } else {
        pdf * PI
    };
    (cos, pdf)
}

/// rho of equations (2)/(3) at arrival at a vertex.
#[inline]
pub fn ratio_at_arrival(diffuse: bool, prev_cos: f32, prev_pdf: f32, cos_here: f32) -> f32 {
    if diffuse {
        prev_cos / (PI * prev_pdf)
    } else {
        prev_cos / (prev_pdf * cos_here)
    }
}

/// For the last vertex s of `verts` (light path order, v_1 first; a diffuse photon vertex),
/// fill `out[k-1]` with P_k = sum over the k nearest earlier diffuse vertices t' of
/// prod_{u=t'+1}^{s} rho(u). Entries past the available vertices repeat the last sum, so a
/// merge at camera diffuse index m reads `out[min(D + 1 - m, stride) - 1]`.
pub fn light_partial_sums(
    verts: impl DoubleEndedIterator<Item = (bool, f32)> + ExactSizeIterator,
    out: &mut [f32],
) {
    let stride = out.len();
    if stride == 0 {
        return;
    }
    let mut it = verts.rev();
    let (_, rho_s) = it.next().expect("at least the photon vertex");
    let mut cum = rho_s;
    let mut k = 0;
    let mut sum = 0.0;
    for (diffuse, rho) in it {
        if k == stride {
            break;
        }
        if diffuse {
            sum += cum;
            out[k] = sum;
            k += 1;
        }
        cum *= rho;
    }
    for o in out.iter_mut().skip(k) {
        *o = sum;
    }
}

/// Which of a photon's `stride` partial sums a camera merge at diffuse index m (1-based)
/// with depth D uses: the sum of the first `slot` (0: none, the light side has no other
/// technique).
#[inline]
pub fn light_slot(m: u32, diffuse_depth: u32, stride: usize) -> u32 {
    ((diffuse_depth + 1).saturating_sub(m) as usize).min(stride) as u32
}

/// The light-side sum for a camera merge at diffuse index m (1-based) with depth D.
#[inline]
pub fn light_sum(partial: &[f32], m: u32, diffuse_depth: u32) -> f32 {
    let k = light_slot(m, diffuse_depth, partial.len()) as usize;
    if k == 0 {
        0.0
    } else {
        partial[k - 1]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn all_lambertian_weights_count_the_techniques() {
        // Light path: 3 diffuse vertices, every rho = 1 (cosine sampling).
        let verts = [(true, 1.0), (true, 1.0), (true, 1.0)];
        let mut out = [0.0f32; 2];
        light_partial_sums(verts.iter().copied(), &mut out);
        assert_eq!(out, [1.0, 2.0]);
        // D = 1: camera m = 1 may also merge one vertex deeper; m = 2 none.
        assert_eq!(light_sum(&out, 1, 1), 1.0);
        assert_eq!(light_sum(&out, 2, 1), 0.0);
        // D = 2, m = 1: two deeper techniques.
        assert_eq!(light_sum(&out, 1, 2), 2.0);
    }

    #[test]
    fn specular_vertices_are_skipped_but_their_ratios_kept() {
        // diffuse(rho=1) -> specular(rho=2) -> diffuse photon (rho=0.5)
        let verts = [(true, 1.0), (false, 2.0), (true, 0.5)];
        let mut out = [0.0f32; 2];
        light_partial_sums(verts.iter().copied(), &mut out);
        // Only v_1 is an earlier diffuse vertex: prod rho(2..3) = 2 * 0.5.
        assert_eq!(out, [1.0, 1.0]);
    }
}
