//! Analytic checks: a point light above a large diffuse plane, where the radiance is
//! known in closed form: L(x) = (rho / pi) I h / (h^2 + |x|^2)^(3/2).

mod common;
use bdpm::render::{Integrator, Renderer};
use common::*;

/// Exact mean radiance over a region of pixels (pixel areas integrated on a fine grid).
fn analytic_region(h: f64, res: u32, roi: [u32; 4]) -> f64 {
    let mut total = 0.0;
    let mut count = 0.0;
    for py in roi[1]..roi[3] {
        for px in roi[0]..roi[2] {
            total += analytic_pixel(h, res, px, py, 24);
            count += 1.0;
        }
    }
    total / count
}

fn check(integrator: Integrator, nb: u32, iters: usize) {
    let res = 24;
    let h = 1.0f32;
    let scene = plane_scene(h, res);
    let radius = 0.01;
    let mut r = Renderer::new(scene, settings(50_000, nb, radius, integrator)).unwrap();
    for roi in [[8, 8, 16, 16], [0, 0, 6, 6]] {
        let (m, se) = region_mean(&mut r, roi, iters);
        let want = analytic_region(h as f64, res, roi);
        // Radius bias of BDPM: the disk average of L differs from L by (r^2 / 8) lap L;
        // |lap L| <= 12 L / h^2 for this L, so the relative bias is below 1.5 r^2 / h^2.
        let bias = 1.5 * (radius as f64 / h as f64).powi(2) * want;
        assert!(
            (m - want).abs() < 4.0 * se + bias,
            "{integrator:?} roi {roi:?}: {m} vs analytic {want} (se {se})"
        );
    }
}

#[test]
fn bdpm_matches_the_analytic_plane() {
    check(Integrator::Bdpm, 2, 40);
}

#[test]
fn path_tracer_matches_the_analytic_plane() {
    check(Integrator::Path, 8, 40);
}
