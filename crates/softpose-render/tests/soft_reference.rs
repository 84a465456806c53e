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

/// Two objects, the upper lying across the lower and hiding part of it: each object's exact
/// gradient against central differences of the scene's loss moving that object alone.
#[test]
fn two_object_gradients_match_finite_differences() {
    let mut cfg = SceneConfig::default();
    cfg.soft.width = 64;
    cfg.soft.height = 48;
    let bg = RgbaImage::filled(64, 48, [140, 148, 158, 255]);
    let mut upper = default_can::mesh();
    for p in upper.texture.data.chunks_exact_mut(4) {
        p.swap(0, 2);
    }
    let m = SoftModel::with_objects(&cfg, &[default_can::mesh(), upper], &bg).unwrap();
    let z = cfg.resting_height();
    let r = z - cfg.bin.floor_top;
    let truth = [
        Pose::lying(0.004, -0.006, z, 0.4).unwrap(),
        Pose::lying(0.012, 0.004, z + 2.0 * r, 1.7).unwrap(),
    ];
    let observed = reference::render_scene(&m, &truth).to_rgba8();
    let mut rn = rng::seeded(98, 0);
    let floor = [0.5, 0.5, 0.5, 0.05, 0.05, 0.05];
    let (mut checked, mut worst) = (0, 0.0f64);
    let n = 6;
    for k in 0..n {
        let mut start = truth;
        for p in start.iter_mut() {
            *p = p.perturbed(
                Vector3::new(
                    rn.random_range(-0.004..0.004),
                    rn.random_range(-0.004..0.004),
                    rn.random_range(0.0..0.003),
                ),
                Vector3::new(
                    rn.random_range(-0.1..0.1),
                    rn.random_range(-0.1..0.1),
                    rn.random_range(-0.3..0.3),
                ),
            );
        }
        let lg = reference::loss_grad_scene(&m, &start, &observed);
        for o in 0..2 {
            for i in 0..6 {
                let fd = |h: f64| {
                    let shift = |s: f64| {
                        let (mut dt, mut om) = (Vector3::zeros(), Vector3::zeros());
                        if i < 3 {
                            dt[i] = s
                        } else {
                            om[i - 3] = s
                        }
                        let mut moved = start;
                        moved[o] = start[o].perturbed(dt, om);
                        reference::loss_scene(&m, &moved, &observed)
                    };
                    (shift(h) - shift(-h)) / (2.0 * h)
                };
                let g = lg.grads[o][i];
                let close = |fd: f64| (g - fd).abs() <= (0.02 * fd.abs()).max(1e-3 * floor[i]);
                let f = [1e-7, 1e-8]
                    .into_iter()
                    .map(fd)
                    .find(|&f| close(f))
                    .unwrap_or_else(|| fd(1e-7));
                if g.abs().max(f.abs()) < floor[i] {
                    assert!(
                        (g - f).abs() < floor[i],
                        "scene {k} object {o} theta_{i}: {g} vs {f}"
                    );
                    continue;
                }
                let rel = (g - f).abs() / f.abs();
                assert!(
                    rel < 0.02,
                    "scene {k} object {o} theta_{i}: analytic {g} vs finite difference {f}"
                );
                worst = worst.max(rel);
                checked += 1;
            }
        }
    }
    eprintln!(
        "two objects: {checked} of {} components above the floor, worst relative error {worst:.2e}",
        12 * n
    );
    assert!(checked >= 4 * n, "too few components above the floor");
}
