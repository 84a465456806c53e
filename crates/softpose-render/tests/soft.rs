//! The GPU soft renderer against the CPU reference: images, gradients, finite differences, the
//! hard-render limit, batching and bad input. Needs a wgpu adapter (lavapipe on CPU machines).

use std::path::PathBuf;
use std::sync::{Arc, OnceLock};

use nalgebra::Vector3;
use softpose_assets::{Mesh, default_can};
use softpose_core::{Pose, RgbaImage, SceneConfig, rng};
use softpose_render::soft::reference;
use softpose_render::{Gpu, HardRenderer, SoftRenderer};

fn gpu() -> Arc<Gpu> {
    static GPU: OnceLock<Arc<Gpu>> = OnceLock::new();
    GPU.get_or_init(|| Arc::new(Gpu::new().expect("a wgpu adapter (install mesa-vulkan-drivers)")))
        .clone()
}

fn scene(w: u32, h: u32) -> SceneConfig {
    let mut cfg = SceneConfig::default();
    cfg.soft.width = w;
    cfg.soft.height = h;
    cfg
}

fn ycb() -> Option<Mesh> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/ycb/ycb/meshes/005_tomato_soup_can_textured.gltf");
    if !p.exists() {
        eprintln!(
            "skipping the YCB part: {} not found (../shared/ycb is optional)",
            p.display()
        );
        return None;
    }
    Some(
        Mesh::load(&p)
            .unwrap()
            .transformed(&softpose_assets::ycb::object_from_gltf()),
    )
}

/// Random lying poses near the bin centre, some tilted and rolled, from a fixed seed.
fn random_poses(n: usize, seed: u64, cfg: &SceneConfig) -> Vec<Pose> {
    use rand::Rng;
    let mut r = rng::seeded(seed, 0);
    (0..n)
        .map(|_| {
            let p = Pose::lying(
                r.random_range(-0.08..0.05),
                r.random_range(-0.12..0.12),
                cfg.resting_height() + r.random_range(-0.002..0.01),
                r.random_range(0.0..std::f64::consts::TAU),
            )
            .unwrap();
            let roll = Vector3::new(r.random_range(-0.2..0.2), r.random_range(-0.2..0.2), 0.0);
            p.perturbed(Vector3::zeros(), roll)
        })
        .collect()
}

fn setup(cfg: &SceneConfig, mesh: &Mesh) -> (SoftRenderer, HardRenderer) {
    let mut hard = HardRenderer::new(gpu(), cfg, mesh).unwrap();
    let bg = hard.render(None).unwrap();
    (SoftRenderer::new(gpu(), cfg, mesh, &bg).unwrap(), hard)
}

fn images_match_reference(mesh: &Mesh, cfg: &SceneConfig, n: usize) {
    let (mut soft, _) = setup(cfg, mesh);
    let poses = random_poses(n, 7, cfg);
    let gpu_imgs = soft.render(&poses).unwrap();
    let mut worst = 0.0f32;
    for (p, g) in poses.iter().zip(&gpu_imgs) {
        let c = reference::render(soft.model(), p);
        let d = g.max_abs_diff(&c);
        worst = worst.max(d);
        assert!(d < 1e-3, "pose {p}: max abs difference {d}");
    }
    eprintln!(
        "{}: worst max-abs pixel difference GPU vs CPU over {n} poses: {worst:.2e}",
        mesh.name
    );
}

#[test]
fn gpu_images_match_the_cpu_reference_default_can() {
    images_match_reference(&default_can::mesh(), &scene(80, 60), 10);
}

#[test]
fn gpu_images_match_the_cpu_reference_ycb() {
    if let Some(m) = ycb() {
        images_match_reference(&m, &scene(64, 48), 3);
    }
}

fn observed_for(soft: &mut SoftRenderer, hard: &mut HardRenderer, truth: &Pose) -> RgbaImage {
    let img = hard.render(Some(truth)).unwrap();
    let obs = soft.model().fit_observation(&img).unwrap();
    soft.set_observation(&img).unwrap();
    obs
}

fn gradients_match_reference(mesh: &Mesh, cfg: &SceneConfig, n: usize) {
    let (mut soft, mut hard) = setup(cfg, mesh);
    let truth = Pose::lying(0.01, 0.02, cfg.resting_height(), 0.4).unwrap();
    let obs = observed_for(&mut soft, &mut hard, &truth);
    let poses = random_poses(n, 11, cfg)
        .into_iter()
        .map(|p| {
            Pose::lying(
                0.01 + 0.1 * (p.translation().x + 0.015),
                0.02 + 0.1 * p.translation().y,
                p.translation().z,
                p.yaw(),
            )
            .unwrap()
        })
        .collect::<Vec<_>>();
    let gpu = soft.loss_grad(&poses).unwrap();
    let mut worst = 0.0f64;
    for (p, g) in poses.iter().zip(&gpu) {
        let c = reference::loss_grad(soft.model(), p, &obs);
        assert!(
            (g.loss - c.loss).abs() < 1e-3 * c.loss.max(1.0),
            "loss {} vs {}",
            g.loss,
            c.loss
        );
        let scale = c.grad.iter().fold(0.0f64, |a, b| a.max(b.abs()));
        for i in 0..6 {
            let err = (g.grad[i] - c.grad[i]).abs() / scale.max(1.0);
            worst = worst.max(err);
            assert!(
                err < 0.02,
                "pose {p} theta_{i}: GPU {} vs CPU {}",
                g.grad[i],
                c.grad[i]
            );
        }
    }
    eprintln!(
        "{}: worst GPU-vs-CPU gradient error over {n} poses: {worst:.2e} (relative to the largest component)",
        mesh.name
    );
}

#[test]
fn gpu_gradients_match_the_cpu_reference_default_can() {
    gradients_match_reference(&default_can::mesh(), &scene(64, 48), 6);
}
