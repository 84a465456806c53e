//! The soft renderer with several objects per scene: one object partly hiding another, against
//! the f64 CPU reference (images and each object's gradient), against the one-object renderer
//! where the objects do not meet, and bad input. Needs a wgpu adapter (lavapipe on CPU machines).

use std::path::PathBuf;
use std::sync::{Arc, OnceLock};

use nalgebra::Vector3;
use softpose_assets::catalog::ObjectKind;
use softpose_assets::{Mesh, default_can};
use softpose_core::{Pose, RgbaImage, SceneConfig};
use softpose_render::soft::MAX_OBJECTS;
use softpose_render::soft::reference;
use softpose_render::{Gpu, SoftModel, SoftRenderer};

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

fn background(w: u32, h: u32) -> RgbaImage {
    let mut bg = RgbaImage::filled(w, h, [0; 4]);
    for (i, p) in bg.data.chunks_exact_mut(4).enumerate() {
        let (x, y) = ((i as u32 % w) as u8, (i as u32 / w) as u8);
        p.copy_from_slice(&[120 + x / 2, 130 + y / 2, 150, 255]);
    }
    bg
}

/// The default can with its texture's channels permuted: a second object whose colours differ,
/// so a texture read from the wrong object shows.
fn recoloured_can() -> Mesh {
    let mut m = default_can::mesh();
    m.name = "recoloured can".into();
    for p in m.texture.data.chunks_exact_mut(4) {
        p.swap(0, 2);
        p[1] = 255 - p[1];
    }
    m
}

fn ycb_root() -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/ycb");
    if !p.join("ycb/009_gelatin_box.sdf").exists() {
        assert!(
            std::env::var_os("SOFTPOSE_REQUIRE_YCB").is_none(),
            "SOFTPOSE_REQUIRE_YCB is set (as CI sets it) but ../shared/ycb is missing"
        );
        eprintln!("skipping the YCB part: ../shared/ycb not found (it is optional)");
        return None;
    }
    Some(p)
}

/// Object 0 lies on the floor; object 1 lies across it, on top, hiding part of it.
fn stacked(cfg: &SceneConfig, yaw: f64) -> [Pose; 2] {
    let z = cfg.resting_height();
    let r = z - cfg.bin.floor_top;
    [
        Pose::lying(0.004, -0.006, z, yaw).unwrap(),
        Pose::lying(0.012, 0.004, z + 2.0 * r, yaw + 1.3).unwrap(),
    ]
}

/// Small moves of both objects, tilted on odd scenes so the full 6-DoF chain rule is exercised.
fn near(truth: &[Pose; 2], n: usize) -> Vec<[Pose; 2]> {
    (0..n)
        .map(|k| {
            let s = k as f64 - 0.5 * n as f64;
            let tilt = if k % 2 == 1 { 0.12 } else { 0.0 };
            let a = truth[0].perturbed(
                Vector3::new(0.0015 * s, -0.001 * s, 0.0),
                Vector3::new(tilt, 0.0, 0.05 * s),
            );
            let b = truth[1].perturbed(
                Vector3::new(-0.001 * s, 0.002, 0.001 * s),
                Vector3::new(0.0, -tilt, -0.07 * s),
            );
            [a, b]
        })
        .collect()
}

fn renderer(cfg: &SceneConfig, meshes: &[Mesh]) -> SoftRenderer {
    let bg = background(cfg.soft.width, cfg.soft.height);
    let model = SoftModel::with_objects(cfg, meshes, &bg).unwrap();
    SoftRenderer::from_model(gpu(), model).unwrap()
}

fn images_and_gradients_match_reference(meshes: &[Mesh], cfg: &SceneConfig, n: usize) {
    let mut soft = renderer(cfg, meshes);
    assert_eq!(soft.object_count(), 2);
    let truth = stacked(cfg, 0.4);
    // The observation: the truth's soft image, one level brighter so no rendered colour ties
    // with it (see tests/soft.rs, `observed_for`).
    let mut obs = soft.render_scenes(&[truth]).unwrap().remove(0).to_rgba8();
    for (i, v) in obs.data.iter_mut().enumerate() {
        if i % 4 != 3 {
            *v = (*v).min(254) + 1;
        }
    }
    soft.set_observation(&obs).unwrap();
    let scenes = near(&truth, n);
    let images = soft.render_scenes(&scenes).unwrap();
    let grads = soft.loss_grad_scenes(&scenes).unwrap();
    let m = soft.model();
    let (mut worst_img, mut worst) = (0.0f32, 0.0f64);
    for ((s, img), g) in scenes.iter().zip(&images).zip(&grads) {
        let r = reference::render_scene(m, s);
        let d = img.max_abs_diff(&r);
        worst_img = worst_img.max(d);
        assert!(d < 1e-3, "scene {s:?}: max abs pixel difference {d}");
        let c = reference::loss_grad_scene(m, s, &obs);
        assert!(
            (g.loss - c.loss).abs() < 1e-4 * c.loss.max(1.0),
            "loss {} vs {}",
            g.loss,
            c.loss
        );
        assert_eq!(g.grads.len(), 2);
        for o in 0..2 {
            // As in tests/soft.rs: errors relative to the gradient's mass (the sum of the pixels'
            // absolute contributions), since f32 and f64 may take different one-sided slopes at
            // the rare pixel on a kink.
            let pixels = reference::pixel_loss_grads_scene(m, s, &obs, o);
            for i in 0..6 {
                let mass: f64 = pixels.iter().map(|q| q.grad[i].abs()).sum();
                let err = (g.grads[o][i] - c.grads[o][i]).abs();
                worst = worst.max(err / mass.max(1e-9));
                assert!(
                    err < 0.02 * mass,
                    "object {o} theta_{i}: GPU {} vs CPU {} (mass {mass})",
                    g.grads[o][i],
                    c.grads[o][i]
                );
            }
            // Each object's gradient is its own: moving the other object's pose must not be
            // what it measures.
            let norm = |v: &[f64; 6]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
            assert!(norm(&c.grads[o]) > 0.0, "object {o} has no gradient");
        }
        assert_ne!(c.grads[0], c.grads[1]);
    }
    eprintln!(
        "{} + {}: GPU vs CPU over {n} two-object scenes: worst pixel {worst_img:.2e}, worst \
         gradient error {worst:.2e} of its mass",
        meshes[0].name, meshes[1].name
    );
}

#[test]
fn two_objects_match_the_cpu_reference() {
    images_and_gradients_match_reference(
        &[default_can::mesh(), recoloured_can()],
        &scene(64, 48),
        6,
    );
}

#[test]
fn two_ycb_objects_match_the_cpu_reference() {
    let Some(root) = ycb_root() else { return };
    let can = ObjectKind::ycb("soup_can", &root).unwrap().mesh;
    let gelatin = ObjectKind::ycb("gelatin_box", &root).unwrap().mesh;
    images_and_gradients_match_reference(&[can, gelatin], &scene(64, 48), 2);
}

/// The upper object hides part of the lower; away from the upper object the scene's image is
/// the lower object's own, and listing the objects the other way round changes nothing.
#[test]
fn occlusion_and_object_order() {
    let cfg = scene(80, 60);
    let (a, b) = (default_can::mesh(), recoloured_can());
    let bg = background(80, 60);
    let mut both = renderer(&cfg, &[a.clone(), b.clone()]);
    let mut swapped = renderer(&cfg, &[b.clone(), a.clone()]);
    let mut only_a = SoftRenderer::new(gpu(), &cfg, &a, &bg).unwrap();
    let mut only_b = SoftRenderer::new(gpu(), &cfg, &b, &bg).unwrap();
    for yaw in [0.4, 2.0] {
        let [pa, pb] = stacked(&cfg, yaw);
        let scene = both.render_scenes(&[[pa, pb]]).unwrap().remove(0);
        let other = swapped.render_scenes(&[[pb, pa]]).unwrap().remove(0);
        let d = scene.max_abs_diff(&other);
        assert!(d < 1e-4, "object order changed the image by {d}");
        let ia = only_a.render(&[pa]).unwrap().remove(0);
        let ib = only_b.render(&[pb]).unwrap().remove(0);
        let (mut apart, mut hidden, mut b_pixels, mut b_shows) = (0.0f32, 0, 0, 0);
        for ((s, x), y) in scene
            .data
            .chunks_exact(4)
            .zip(ia.data.chunks_exact(4))
            .zip(ib.data.chunks_exact(4))
        {
            if y[3] < 1e-6 {
                apart = apart.max((0..4).map(|c| (s[c] - x[c]).abs()).fold(0.0, f32::max));
            }
            if y[3] > 0.99 {
                b_pixels += 1;
                // Where the upper object covers the lower one, the upper's colour shows.
                if x[3] > 0.99 {
                    let to_b: f32 = (0..3).map(|c| (s[c] - y[c]).abs()).sum();
                    let to_a: f32 = (0..3).map(|c| (s[c] - x[c]).abs()).sum();
                    assert!(to_b < 0.05, "{to_b}");
                    hidden += 1;
                    b_shows += (to_b < to_a) as usize;
                }
            }
        }
        eprintln!(
            "yaw {yaw}: {hidden} of the upper object's {b_pixels} pixels hide the lower; away \
             from it the scene differs from the lower object alone by {apart:.1e}"
        );
        assert!(hidden >= 10, "the upper object hides {hidden} pixels");
        assert!(b_shows * 10 >= hidden * 9, "{b_shows} of {hidden}");
        assert!(apart < 1e-4, "{apart}");
    }
}

#[test]
fn scenes_check_their_input() {
    let cfg = scene(64, 48);
    let mut two = renderer(&cfg, &[default_can::mesh(), recoloured_can()]);
    let [pa, pb] = stacked(&cfg, 0.3);
    let e = two.render(&[pa]).unwrap_err().to_string();
    assert!(
        e.contains("render_scenes") && e.contains("2 objects"),
        "{e}"
    );
    let e = two.render_scenes(&[vec![pa]]).unwrap_err().to_string();
    assert!(
        e.contains("scene 0 has 1 poses") && e.contains("recoloured can"),
        "{e}"
    );
    let e = two.loss_grad_scenes(&[[pa, pb]]).unwrap_err().to_string();
    assert!(e.contains("set_observation"), "{e}");
    let e = two.loss_scenes(&[[pa, pb]]).unwrap_err().to_string();
    assert!(e.contains("set_observation"), "{e}");
    let e = two.loss_grad(&[pa]).unwrap_err().to_string();
    assert!(e.contains("loss_grad_scenes"), "{e}");
    let nan = Pose(nalgebra::Isometry3::translation(f64::NAN, 0.0, 0.0));
    let e = two.render_scenes(&[[pa, nan]]).unwrap_err().to_string();
    assert!(e.contains("NaN"), "{e}");
    let bg = background(64, 48);
    let many = vec![default_can::mesh(); MAX_OBJECTS + 1];
    let model = SoftModel::with_objects(&cfg, &many, &bg).unwrap();
    let e = SoftRenderer::from_model(gpu(), model)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains(&format!("1 to {MAX_OBJECTS} objects")), "{e}");
    let e = SoftModel::with_objects(&cfg, &[], &bg)
        .unwrap_err()
        .to_string();
    assert!(e.contains("at least one mesh"), "{e}");
    // A batch of many scenes spans submissions and keeps their order.
    let scenes: Vec<[Pose; 2]> = (0..70).map(|k| stacked(&cfg, 0.05 * k as f64)).collect();
    let imgs = two.render_scenes(&scenes).unwrap();
    assert_eq!(imgs.len(), 70);
    let last = two.render_scenes(&scenes[69..]).unwrap().remove(0);
    assert!(imgs[69].max_abs_diff(&last) < 1e-6);
}

/// The soft renderer's per-object visibility: 1 for an object nothing covers, 0 out of view,
/// and for the lower of two stacked cans near the camera renderer's count of its pixels.
#[test]
fn soft_visibility_follows_the_camera_renderer() {
    use softpose_render::HardRenderer;
    use softpose_render::soft::{SoftVisibility, parked};
    let cfg = SceneConfig::default();
    let meshes = [default_can::mesh(), recoloured_can()];
    let mut hard = HardRenderer::with_objects(gpu(), &cfg, &meshes).unwrap();
    let bg = hard.render(None).unwrap();
    let model = SoftModel::with_objects(&cfg, &meshes, &bg).unwrap();
    let mut vis = SoftVisibility::new(gpu(), &model).unwrap();
    let pile = stacked(&cfg, 0.4);
    let apart = [
        Pose::lying(-0.08, 0.0, cfg.resting_height(), 0.0).unwrap(),
        Pose::lying(0.08, 0.05, cfg.resting_height(), 1.0).unwrap(),
    ];
    let away = [apart[0], parked(&model.camera)];
    let v = vis.visibility(&[pile, apart, away]).unwrap();
    let h = hard.visibility(&pile).unwrap();
    let hv: Vec<f64> = h.iter().map(|(s, a)| *s as f64 / *a as f64).collect();
    eprintln!(
        "stacked: soft {:.3?}, camera {hv:.3?}; apart {:.3?}; away {:.3?}",
        v[0], v[1], v[2]
    );
    assert!(hv[0] < 0.9, "the lower can should be partly hidden: {hv:?}");
    for o in 0..2 {
        assert!(
            (v[0][o] - hv[o]).abs() < 0.12,
            "object {o}: {} vs {}",
            v[0][o],
            hv[o]
        );
        assert!((v[1][o] - 1.0).abs() < 0.01, "apart: {:?}", v[1]);
    }
    assert!((v[2][0] - 1.0).abs() < 0.01 && v[2][1] == 0.0, "{:?}", v[2]);
    let e = vis.visibility(&[&pile[..1]]).unwrap_err().to_string();
    assert!(e.contains("one pose per object"), "{e}");
}
