//! The bias estimated without a reference (the nested radii, analysis/bias.rs) against the
//! bias measured with one, on scenes whose truth is known.

mod common;
use bdpm::analysis::bias::error_estimate;
use bdpm::analysis::reference::{reference_error, Reference};
use bdpm::render::{Integrator, Renderer};
use common::*;

/// The analytic plane as a clean reference (its radiance in closed form, noise-free).
fn analytic_reference(h: f64, res: u32) -> Reference {
    let y: Vec<f64> = (0..res * res)
        .map(|p| analytic_pixel(h, res, p % res, p / res, 16))
        .collect();
    Reference {
        width: res,
        height: res,
        rgb: y.iter().map(|&v| [v as f32; 3]).collect(),
        y,
        var: None,
        iters: None,
        var_unknown: None,
        origin: Vec::new(),
    }
}

#[test]
fn the_plane_under_a_point_light_has_a_bias_of_order_r_squared() {
    // A smooth irradiance: the kernel's bias is (r^2 / 8) times its Laplacian, p = 2 as r
    // goes to 0 (the next term, of order r^4, lowers the exponent seen at larger radii).
    // With radii of a quarter and 0.4 of the light's height the bias stands far above the
    // noise, and the estimate made without the reference must agree with the error
    // measured against the closed form: the bias (the root of bias^2) within [0.6, 1.6] of
    // the measured one, and at the smaller radius p within 2 se of 2.
    let (h, res) = (1.0, 24);
    let scene = plane_scene(h as f32, res);
    for radius in [0.25f32, 0.4] {
        let mut r = Renderer::new(
            scene.clone(),
            settings(100_000, 4, radius, Integrator::Bdpm),
        )
        .unwrap();
        for _ in 0..160 {
            r.iterate();
        }
        let roi = [4, 4, 20, 20];
        let e = error_estimate(&r.accum, res, res, r.roi_pixels(roi)).unwrap();
        let m = reference_error(
            &r.accum,
            r.roi_pixels(roi),
            &analytic_reference(h, res),
            false,
        )
        .unwrap();
        let (b, mb) = (e.bias2.value.unwrap(), m.bias2.value.unwrap());
        let ratio = (b / mb).sqrt();
        let say = format!(
            "radius {radius}: {}; measured bias^2 {mb:.3e} ± {:.1e}; ratio {ratio:.2}",
            e.line(),
            m.bias2.se.unwrap()
        );
        eprintln!("{say}");
        assert!(e.resolved && e.reliable, "{say}");
        let (p, ps) = (e.p.value.unwrap(), e.p.se.unwrap());
        if radius == 0.25 {
            // Where the r^2 term is all of the bias, the two agree within their sampling
            // errors (3 se of the difference): a wrong factor (2 where 4 is due, say) would
            // be 0.7x.
            assert!((p - 2.0).abs() <= 2.0 * ps, "{say}");
            let se = (e.bias2.se.unwrap().powi(2) + m.bias2.se.unwrap().powi(2)).sqrt();
            assert!((b - mb).abs() <= 3.0 * se, "{say}");
        }
        assert!((0.6..=1.6).contains(&ratio), "{say}");
    }
}
