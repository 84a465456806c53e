//! The CPU reference of the soft model on its own: gradients against finite differences (f64).

use softpose_assets::default_can;
use softpose_core::{Pose, RgbaImage, SceneConfig};
use softpose_render::SoftModel;
use softpose_render::soft::reference;

fn small_scene() -> SceneConfig {
    let mut cfg = SceneConfig::default();
    cfg.soft.width = 64;
    cfg.soft.height = 48;
    cfg
}

#[test]
fn reference_gradient_matches_central_differences() {
    let cfg = small_scene();
    let bg = RgbaImage::filled(64, 48, [140, 148, 158, 255]);
    let m = SoftModel::new(&cfg, &default_can::mesh(), &bg).unwrap();
    let z = cfg.resting_height();
    let truth = Pose::lying(0.01, 0.02, z, 0.4).unwrap();
    let observed = reference::render(&m, &truth).to_rgba8();
    let start = Pose::lying(0.016, 0.012, z, 0.6).unwrap();
    let lg = reference::loss_grad(&m, &start, &observed);
    assert!((lg.loss - reference::loss(&m, &start, &observed)).abs() < 1e-12);
    // meanL1 has kinks wherever a pixel's colour crosses the observed one; steps this small stay
    // between kinks (f64 makes that possible).
    let steps = [1e-7; 6];
    for i in 0..6 {
        let shift = |h: f64| {
            let mut dt = nalgebra::Vector3::zeros();
            let mut om = nalgebra::Vector3::zeros();
            if i < 3 {
                dt[i] = h
            } else {
                om[i - 3] = h
            }
            reference::loss(&m, &start.perturbed(dt, om), &observed)
        };
        let fd = (shift(steps[i]) - shift(-steps[i])) / (2.0 * steps[i]);
        let g = lg.grad[i];
        eprintln!("theta_{i}: analytic {g:.6} fd {fd:.6}");
        assert!(
            (g - fd).abs() <= 1e-3 * fd.abs().max(1.0),
            "theta_{i}: {g} vs {fd}"
        );
    }
}
