//! BDPM's mean image against the reference path tracer on Cornell boxes.
//!
//! Tolerance: 4 standard errors of the difference, each taken from the spread of the
//! region mean across iterations, plus the radius bias. With r = 0.002 of the scene size
//! (1.1 mm) and regions kept more than r away from edges, the blur bias is at most
//! (r^2 / 8) |lap L| <= 1.5 (r / d)^2 L for illumination varying on the scale d >= 0.2 m
//! of the light distance: below 1e-4 L. (The paper scene's ceiling hot spot, 6 mm across
//! above the light, is left out of the regions: its pixel noise dwarfs everything else.)

mod common;
use bdpm::render::{Integrator, Renderer};
use common::*;
use std::sync::Arc;

fn compare(scene: Arc<bdpm::scene::Scene>, rois: &[[u32; 4]], nf: u64, iters: usize) {
    let radius = 0.002 * scene.size();
    for roi in rois {
        let mut b =
            Renderer::new(scene.clone(), settings(nf, 2, radius, Integrator::Bdpm)).unwrap();
        let mut p =
            Renderer::new(scene.clone(), settings(nf, 8, radius, Integrator::Path)).unwrap();
        let (mb, sb) = region_mean(&mut b, *roi, iters);
        let (mp, sp) = region_mean(&mut p, *roi, iters);
        let tol = 4.0 * (sb * sb + sp * sp).sqrt() + 1e-4 * mp;
        assert!(
            (mb - mp).abs() < tol,
            "{} roi {roi:?}: bdpm {mb} ± {sb} vs path {mp} ± {sp}",
            scene.name
        );
    }
}

#[test]
fn bdpm_agrees_with_the_path_tracer_on_the_paper_scene() {
    let scene = paper_scene(48, 48);
    // floor front, left wall, back wall below the ceiling, top of the short block
    compare(
        scene,
        &[
            [15, 42, 33, 47],
            [1, 16, 5, 30],
            [12, 14, 18, 20],
            [30, 33, 36, 36],
        ],
        60_000,
        24,
    );
}

#[test]
fn bdpm_agrees_with_the_path_tracer_on_the_coloured_box_with_an_area_light() {
    let mut s = bdpm::scene::load_scene(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets/cornell_color.toml"
    )))
    .unwrap();
    s.camera = s.camera.with_resolution(48, 48);
    compare(
        Arc::new(s),
        &[
            [15, 42, 33, 47],
            [1, 16, 5, 30],
            [42, 16, 46, 30],
            [12, 14, 18, 20],
        ],
        60_000,
        24,
    );
}
