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

/// The caustics scene (971 triangles: the BVH) scaled by `k` about the origin: its camera
/// moved with it, its directions and radiances unchanged.
fn scaled_caustics(k: f32, res: u32) -> std::sync::Arc<bdpm::scene::Scene> {
    std::sync::Arc::new(try_scaled_caustics(k, res).unwrap())
}

/// `scaled_caustics`, or why the scene is refused.
fn try_scaled_caustics(k: f32, res: u32) -> Result<bdpm::scene::Scene, bdpm::scene::SceneError> {
    use bdpm::scene::{Light, MeshData, Scene};
    let s = bdpm::scene::load_scene(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets/caustics.toml"
    )))
    .unwrap();
    let mesh = MeshData {
        tris: s.tri_vertices.iter().map(|t| t.map(|v| v * k)).collect(),
        normals: s.tri_normals.clone(),
        material: s
            .tri_material
            .iter()
            .map(|&m| s.materials[m as usize])
            .collect(),
        emission: s.tri_emission.clone(),
    };
    let points = s
        .lights
        .iter()
        .filter_map(|l| match *l {
            Light::Point {
                position,
                intensity,
            } => Some((position * k, intensity * k * k)),
            Light::Area { .. } => None,
        })
        .collect();
    let mut camera = s.camera.with_resolution(res, res);
    camera.eye *= k;
    Scene::from_parts("caustics", camera, vec![mesh], points, s.defaults)
}

#[test]
fn the_image_does_not_depend_on_the_scenes_size() {
    // Radiance is scale-free: the same box 1e-4 and 1e3 times as large, with the radius
    // scaled alike, gives the same mean image, within the sampling error of each (their
    // difference's standard error is at most the sum of theirs, whatever their correlation).
    // At 1e-4 the whole scene is smaller than the distance under which obvhs's traversal
    // drops the tree's nodes.
    let roi = [0, 0, 24, 24];
    let mean = |k: f32| {
        let mut s = settings(20_000, 2, 0.01 * k, Integrator::Bdpm);
        s.stats = false;
        let mut r = Renderer::new(scaled_caustics(k, 24), s).unwrap();
        region_mean(&mut r, roi, 12)
    };
    let (m1, se1) = mean(1.0);
    assert!(m1 > 0.01 && se1 < 0.1 * m1, "unit box: {m1} +- {se1}");
    // And at both ends of the sizes accepted (bdpm::scene::MIN_SIZE, MAX_SIZE): just
    // outside them the scene is refused, saying the range.
    let own = scaled_caustics(1.0, 24).size();
    let (lo, hi) = (bdpm::scene::MIN_SIZE / own, bdpm::scene::MAX_SIZE / own);
    for k in [1e-4f32, 1e3, lo * 1.001, hi * 0.999] {
        let (m, se) = mean(k);
        assert!(
            (m - m1).abs() < 4.0 * (se + se1),
            "scale {k}: {m} +- {se} against {m1} +- {se1}"
        );
    }
    for k in [lo * 0.9, hi * 1.1] {
        let msg = try_scaled_caustics(k, 24).err().map(|e| e.to_string());
        let msg = msg.unwrap_or_else(|| format!("scale {k} accepted"));
        assert!(
            msg.contains("outside the range bdpm renders correctly"),
            "{msg}"
        );
    }
}
