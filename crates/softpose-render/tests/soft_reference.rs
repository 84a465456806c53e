//! The soft model's exact gradient against central finite differences of the same loss, on the
//! f64 CPU reference. meanL1 has kinks wherever a pixel's colour crosses the observed one, and
//! the model has kinks where bilinear lookups cross texel lines or a pixel crosses a triangle's
//! medial axis; steps of 1e-7 (f64 makes them possible) stay between kinks. The GPU's gradient
//! is checked against this reference in `soft.rs`.

use std::path::PathBuf;

use nalgebra::Vector3;
use rand::Rng;
use softpose_assets::{Mesh, default_can};
use softpose_core::{Pose, RgbaImage, SceneConfig, rng};
use softpose_render::SoftModel;
use softpose_render::soft::reference;

fn check(mesh: &Mesh, w: u32, h: u32, n: usize) {
    let mut cfg = SceneConfig::default();
    cfg.soft.width = w;
    cfg.soft.height = h;
    let bg = RgbaImage::filled(w, h, [140, 148, 158, 255]);
    let m = SoftModel::new(&cfg, mesh, &bg).unwrap();
    let z = cfg.resting_height();
    let truth = Pose::lying(0.01, 0.02, z, 0.4).unwrap();
    let observed = reference::render(&m, &truth).to_rgba8();
    let mut r = rng::seeded(99, 0);
    // Gradients under these floors (per metre, per radian) count as tiny and are compared
    // absolutely against the floor.
    let floor = [0.5, 0.5, 0.5, 0.05, 0.05, 0.05];
    let (mut checked, mut worst) = (0, 0.0f64);
    for k in 0..n {
        let start = Pose::lying(
            0.01 + r.random_range(-0.01..0.01),
            0.02 + r.random_range(-0.01..0.01),
            z + r.random_range(-0.001..0.004),
            0.4 + r.random_range(-0.6..0.6),
        )
        .unwrap()
        .perturbed(
            Vector3::zeros(),
            Vector3::new(r.random_range(-0.1..0.1), r.random_range(-0.1..0.1), 0.0),
        );
        let lg = reference::loss_grad(&m, &start, &observed);
        for i in 0..6 {
            let fd = |h: f64| {
                let shift = |s: f64| {
                    let mut dt = Vector3::zeros();
                    let mut om = Vector3::zeros();
                    if i < 3 {
                        dt[i] = s
                    } else {
                        om[i - 3] = s
                    }
                    reference::loss(&m, &start.perturbed(dt, om), &observed)
                };
                (shift(h) - shift(-h)) / (2.0 * h)
            };
            let g = lg.grad[i];
            let close = |fd: f64| (g - fd).abs() <= (0.02 * fd.abs()).max(1e-3 * floor[i]);
            // A kink inside [-h, h] spoils that step; a smaller one then lies between kinks.
            let f = [1e-7, 1e-8]
                .into_iter()
                .map(fd)
                .find(|&f| close(f))
                .unwrap_or_else(|| fd(1e-7));
            if g.abs().max(f.abs()) < floor[i] {
                assert!((g - f).abs() < floor[i], "pose {k} theta_{i}: {g} vs {f}");
                continue;
            }
            let rel = (g - f).abs() / f.abs();
            assert!(
                rel < 0.02,
                "{}: pose {k} theta_{i}: analytic {g} vs finite difference {f}",
                mesh.name
            );
            worst = worst.max(rel);
            checked += 1;
        }
    }
    eprintln!(
        "{}: {checked} of {} components above the floor, worst relative error {worst:.2e}",
        mesh.name,
        6 * n
    );
    assert!(checked >= 2 * n, "too few components above the floor");
}

#[test]
fn gradient_matches_finite_differences_default_can() {
    check(&default_can::mesh(), 64, 48, 20);
}

#[test]
fn gradient_matches_finite_differences_ycb() {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/ycb/ycb/meshes/005_tomato_soup_can_textured.gltf");
    if !p.exists() {
        assert!(
            std::env::var_os("SOFTPOSE_REQUIRE_YCB").is_none(),
            "SOFTPOSE_REQUIRE_YCB is set (as CI sets it) but the YCB mesh in ../shared is missing"
        );
        eprintln!(
            "skipping: {} not found (../shared/ycb is optional)",
            p.display()
        );
        return;
    }
    let mesh = Mesh::load(&p)
        .unwrap()
        .transformed(&softpose_assets::ycb::object_from_gltf());
    check(&mesh, 64, 48, 20);
}
