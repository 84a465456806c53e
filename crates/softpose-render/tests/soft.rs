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
        assert!(
            std::env::var_os("SOFTPOSE_REQUIRE_YCB").is_none(),
            "SOFTPOSE_REQUIRE_YCB is set (as CI sets it) but the YCB mesh in ../shared is missing"
        );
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

#[test]
fn gpu_images_match_the_cpu_reference_with_view_mips() {
    let mut cfg = scene(160, 120);
    cfg.soft.view_mips = true;
    let bg = RgbaImage::filled(160, 120, [90, 90, 90, 255]);
    let model = softpose_render::SoftModel::new(&cfg, &default_can::mesh(), &bg).unwrap();
    assert!(model.view_mips && model.objects[0].coarser.len() > 3);
    images_match_reference(&default_can::mesh(), &cfg, 6);
    if let Some(m) = ycb() {
        let mut cfg = scene(64, 48);
        cfg.soft.view_mips = true;
        images_match_reference(&m, &cfg, 2);
    }
}

/// The camera's image of `truth`, brightened by one level so that no rendered colour ties with
/// it: where |C - O| is exactly 0 in f32 but not in f64 (a pixel whose silhouette A is below
/// f32's resolution over an identical background), meanL1's kink gives the two precisions
/// different one-sided slopes, both valid.
fn observed_for(soft: &mut SoftRenderer, hard: &mut HardRenderer, truth: &Pose) -> RgbaImage {
    let mut img = hard.render(Some(truth)).unwrap();
    for (i, v) in img.data.iter_mut().enumerate() {
        if i % 4 != 3 {
            *v = (*v).min(254) + 1;
        }
    }
    let obs = soft.model().fit_observation(&img).unwrap();
    soft.set_observation(&img).unwrap();
    obs
}

fn gradients_match_reference(mesh: &Mesh, cfg: &SceneConfig, n: usize) {
    let (mut soft, mut hard) = setup(cfg, mesh);
    let truth = Pose::lying(0.01, 0.02, cfg.resting_height(), 0.4).unwrap();
    let obs = observed_for(&mut soft, &mut hard, &truth);
    // Near the truth, lying; every other pose also tilted (rolled and pitched by 0.15 rad) so
    // the full 6-DoF chain rule is exercised away from the lying configuration too.
    let poses = random_poses(n, 11, cfg)
        .into_iter()
        .enumerate()
        .map(|(k, p)| {
            let q = Pose::lying(
                0.01 + 0.1 * (p.translation().x + 0.015),
                0.02 + 0.1 * p.translation().y,
                p.translation().z,
                p.yaw(),
            )
            .unwrap();
            if k % 2 == 1 {
                q.perturbed(Vector3::zeros(), Vector3::new(0.15, -0.15, 0.0))
            } else {
                q
            }
        })
        .collect::<Vec<_>>();
    let gpu = soft.loss_grad(&poses).unwrap();
    // The model is piecewise smooth: at the rare pixel whose evaluation point lies within f32's
    // rounding of a kink (a texel line, a segment end, a triangle's medial axis), f32 and f64
    // take different one-sided slopes. Errors are therefore measured against the gradient's
    // mass, the sum over pixels of each pixel's absolute contribution, and the components where
    // the two disagree beyond 1e-3 of it are counted.
    let (mut worst, mut worst_plain, mut odd) = (0.0f64, 0.0f64, 0usize);
    for (p, g) in poses.iter().zip(&gpu) {
        let c = reference::loss_grad(soft.model(), p, &obs);
        assert!(
            (g.loss - c.loss).abs() < 1e-4 * c.loss.max(1.0),
            "loss {} vs {}",
            g.loss,
            c.loss
        );
        let pixels = reference::pixel_loss_grads(soft.model(), p, &obs);
        let scale = c.grad.iter().fold(0.0f64, |a, b| a.max(b.abs()));
        for i in 0..6 {
            let mass: f64 = pixels.iter().map(|q| q.grad[i].abs()).sum();
            let err = (g.grad[i] - c.grad[i]).abs();
            worst = worst.max(err / mass.max(1e-9));
            worst_plain = worst_plain.max(err / scale.max(1.0));
            if err > 1e-3 * mass {
                odd += 1;
            }
            assert!(
                err < 0.02 * mass,
                "pose {p} theta_{i}: GPU {} vs CPU {} (mass {mass})",
                g.grad[i],
                c.grad[i]
            );
        }
    }
    eprintln!(
        "{}: GPU vs CPU gradient over {n} poses: worst error {worst:.2e} of the gradient's mass, \
         {worst_plain:.2e} of the largest component; {odd} of {} components off by more than 1e-3 of the mass",
        mesh.name,
        6 * n
    );
}

#[test]
fn gpu_gradients_match_the_cpu_reference_default_can() {
    gradients_match_reference(&default_can::mesh(), &scene(64, 48), 10);
}

#[test]
fn gpu_gradients_match_the_cpu_reference_ycb() {
    if let Some(m) = ycb() {
        gradients_match_reference(&m, &scene(64, 48), 4);
    }
}

#[test]
fn small_sigma_approaches_the_hard_render() {
    let mesh = default_can::mesh();
    let pose = Pose::lying(0.02, -0.04, SceneConfig::default().resting_height(), 0.9).unwrap();
    let mut diffs = vec![];
    for sigma in [2.0, 0.5, 0.02] {
        let mut cfg = scene(160, 120);
        cfg.soft.sigma = sigma;
        cfg.soft.texture_level = Some(0);
        let (mut soft, mut hard) = setup(&cfg, &mesh);
        let h = hard
            .render(Some(&pose))
            .unwrap()
            .downsampled(160, 120)
            .unwrap();
        let s = soft.render(&[pose]).unwrap().remove(0).to_rgba8();
        diffs.push(s.mean_l1(&h).unwrap());
    }
    eprintln!("mean abs difference soft vs hard (0-255) at sigma 2, 0.5, 0.02 px^2: {diffs:.3?}");
    assert!(diffs[0] > diffs[1] && diffs[1] > diffs[2], "{diffs:?}");
    assert!(diffs[2] < 1.0, "{diffs:?}");
}

#[test]
fn batches_equal_single_renders_and_repeat_exactly() {
    let cfg = scene(80, 60);
    let (mut soft, mut hard) = setup(&cfg, &default_can::mesh());
    observed_for(
        &mut soft,
        &mut hard,
        &Pose::lying(0.0, 0.0, cfg.resting_height(), 1.0).unwrap(),
    );
    let poses = random_poses(16, 5, &cfg);
    let batch = soft.loss_grad(&poses).unwrap();
    assert_eq!(
        batch,
        soft.loss_grad(&poses).unwrap(),
        "bit-identical on repeat"
    );
    for (p, b) in poses.iter().zip(&batch).step_by(5) {
        assert_eq!(soft.loss_grad(std::slice::from_ref(p)).unwrap()[0], *b);
    }
    let imgs = soft.render(&poses[..3]).unwrap();
    assert_eq!(imgs[1], soft.render(&poses[1..2]).unwrap()[0]);
    // More than one submission's worth of poses.
    let many: Vec<Pose> = (0..70).map(|k| poses[k % 16]).collect();
    let lg = soft.loss_grad(&many).unwrap();
    assert_eq!(lg[69], batch[69 % 16]);
}

/// Light hypotheses in one batch: pose i under lights[i] renders as it does alone after
/// set_lighting(lights[i]), and the lights differ (so a renderer that ignored them would fail).
#[test]
fn per_pose_lights_equal_renders_under_each_light() {
    use softpose_render::Light;
    let cfg = scene(80, 60);
    let (mut soft, _) = setup(&cfg, &default_can::mesh());
    let poses = random_poses(3, 9, &cfg);
    let lights = [
        Light {
            ambient: 0.5,
            directional: 0.5,
            direction: [0.0, 0.0, 1.0],
        },
        Light {
            ambient: 0.15,
            directional: 0.85,
            direction: [0.6, 0.0, 0.8],
        },
        Light {
            ambient: 0.3,
            directional: 0.9,
            direction: [0.0, -2.0, 1.0],
        },
    ];
    let batch: Vec<Pose> = poses.iter().flat_map(|p| [*p; 3]).collect();
    let lit: Vec<Light> = poses.iter().flat_map(|_| lights).collect();
    let imgs = soft.render_lit(&batch, &lit).unwrap();
    for (i, (p, l)) in batch.iter().zip(&lit).enumerate() {
        soft.set_lighting(l.ambient, l.directional, l.direction)
            .unwrap();
        assert_eq!(
            imgs[i],
            soft.render(std::slice::from_ref(p)).unwrap()[0],
            "pose {i}"
        );
    }
    assert_ne!(imgs[0], imgs[1], "the lights must change the image");
    assert_ne!(imgs[1], imgs[2], "the lights must change the image");
    let e = soft.render_lit(&batch, &lit[..2]).unwrap_err().to_string();
    assert!(e.contains("one light per pose"), "{e}");
    let dark = [Light {
        direction: [0.0; 3],
        ..lights[0]
    }];
    let e = soft.render_lit(&batch[..1], &dark).unwrap_err().to_string();
    assert!(e.contains("must be non-zero"), "{e}");
}

#[test]
fn bad_input_gives_errors_not_panics() {
    let cfg = scene(80, 60);
    let (mut soft, _) = setup(&cfg, &default_can::mesh());
    let e = soft.loss_grad(&[Pose::identity()]).unwrap_err().to_string();
    assert!(e.contains("observation"), "{e}");
    let e = soft
        .set_observation(&RgbaImage::filled(100, 100, [0; 4]))
        .unwrap_err()
        .to_string();
    assert!(e.contains("100x100") && e.contains("80x60"), "{e}");
    soft.set_observation(&RgbaImage::filled(80, 60, [0; 4]))
        .unwrap();
    let nan = Pose(nalgebra::Isometry3::translation(f64::NAN, 0.0, 0.0));
    assert!(
        soft.loss_grad(&[nan])
            .unwrap_err()
            .to_string()
            .contains("NaN")
    );
    // Edge-on and degenerate triangles and a can partly behind the camera stay finite.
    let mut flat = default_can::mesh();
    for p in flat.positions.iter_mut() {
        p[0] = 0.0;
    }
    let bg = RgbaImage::filled(80, 60, [100, 100, 100, 255]);
    let mut s2 = SoftRenderer::new(gpu(), &cfg, &flat, &bg).unwrap();
    s2.set_observation(&bg).unwrap();
    let side_on = Pose::lying(0.0, 0.0, 0.05, 0.0).unwrap();
    let near_camera = Pose::lying(0.0, 0.0, 0.62, 0.3).unwrap();
    for lg in s2.loss_grad(&[side_on, near_camera]).unwrap() {
        assert!(
            lg.loss.is_finite() && lg.grad.iter().all(|g| g.is_finite()),
            "{lg:?}"
        );
    }
    let mut empty = default_can::mesh();
    empty.triangles.clear();
    let e = SoftRenderer::new(gpu(), &cfg, &empty, &bg)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("no triangles"), "{e}");
}

#[test]
fn simplified_ycb_mesh_renders_like_the_full_one() {
    let Some(m) = ycb() else { return };
    let cfg = scene(160, 120);
    let mut full_cfg = cfg.clone();
    full_cfg.soft.max_triangles = 0;
    let (mut lod, mut hard) = setup(&cfg, &m);
    let (mut full, _) = setup(&full_cfg, &m);
    assert_eq!(lod.model().objects[0].source_triangles, m.triangles.len());
    assert!(
        lod.model().triangles.len() <= cfg.soft.max_triangles
            && lod.model().objects[0].lod_cell > 0.0
    );
    assert_eq!(full.model().triangles.len(), m.triangles.len());
    let poses = random_poses(4, 11, &cfg);
    let a = lod.render(&poses).unwrap();
    let b = full.render(&poses).unwrap();
    let mut worst: f64 = 0.0;
    let mut worst_vs_hard: f64 = 0.0;
    for ((x, y), p) in a.iter().zip(&b).zip(&poses) {
        // Over the whole image (the can covers about 3 % of it) and against the camera's render.
        let d = x.to_rgba8().mean_l1(&y.to_rgba8()).unwrap();
        let h = hard.render(Some(p)).unwrap();
        let h = softpose_core::RgbaImage::new(h.width, h.height, h.data).unwrap();
        let dh = x
            .to_rgba8()
            .mean_l1(&lod.model().fit_observation(&h).unwrap())
            .unwrap();
        let dfull = y
            .to_rgba8()
            .mean_l1(&full.model().fit_observation(&h).unwrap())
            .unwrap();
        worst = worst.max(d);
        worst_vs_hard = worst_vs_hard.max(dh - dfull);
    }
    eprintln!(
        "YCB {} -> {} triangles (cell {:.1} mm): mean abs difference to the full mesh's soft render at most {worst:.3} (0-255); \
         distance to the camera render grows by at most {worst_vs_hard:.3}",
        m.triangles.len(),
        lod.model().triangles.len(),
        lod.model().objects[0].lod_cell * 1000.0
    );
    assert!(worst < 0.5, "{worst}");
    assert!(worst_vs_hard < 0.25, "{worst_vs_hard}");
}

/// The coarse model (half size, half the triangles) ranks poses against an observation
/// as the full model does: for the camera's image of a pose, the pose itself beats copies moved
/// 5 mm or more or rolled at both sizes, and the copies score in nearly the same order.
#[test]
fn coarse_model_ranks_poses_like_the_full_one() {
    let Some(m) = ycb() else { return };
    let cfg = scene(160, 120);
    let (mut full, mut hard) = setup(&cfg, &m);
    let mut coarse = full.resized(80, 60, 500).unwrap();
    let cm = coarse.model();
    assert!(cm.triangles.len() <= 500 && cm.triangles.len() > 100);
    assert_eq!(
        (cm.width, cm.background.width, cm.camera.intrinsics.width),
        (80, 80, 80)
    );
    assert!((cm.camera.intrinsics.fx - 0.5 * full.model().camera.intrinsics.fx).abs() < 1e-9);
    for (k, truth) in random_poses(3, 12, &cfg).into_iter().enumerate() {
        let observed = hard.render(Some(&truth)).unwrap();
        full.set_observation(&observed).unwrap();
        coarse.set_observation(&observed).unwrap();
        let mut poses = vec![truth];
        for d in [0.002, 0.005, 0.01] {
            poses.push(
                Pose::from_parts(
                    truth.translation() + Vector3::new(d, -d, 0.0),
                    truth.rotation(),
                )
                .unwrap(),
            );
        }
        for roll in [0.5, 1.5, std::f64::consts::PI] {
            let turn = nalgebra::UnitQuaternion::from_axis_angle(
                &nalgebra::Unit::new_normalize(truth.axis()),
                roll,
            );
            poses.push(Pose::from_parts(truth.translation(), turn * truth.rotation()).unwrap());
        }
        let lf = full.loss(&poses).unwrap();
        let lc = coarse.loss(&poses).unwrap();
        eprintln!("scene {k}: full {lf:.3?}\n         coarse {lc:.3?}");
        // The truth beats every copy moved 5 mm or more or rolled at both sizes (at the coarse
        // size a 2 mm move is half a pixel and may tie).
        for i in 2..poses.len() {
            assert!(lf[0] < lf[i] && lc[0] < lc[i], "scene {k}: pose {i}");
        }
        assert!(lf[0] < lf[1], "scene {k}");
        // Pairs ordered alike (Kendall's tau over the 21 pairs).
        let (mut agree, mut pairs) = (0, 0);
        for i in 0..poses.len() {
            for j in 0..i {
                pairs += 1;
                if (lf[i] - lf[j]).signum() == (lc[i] - lc[j]).signum() {
                    agree += 1;
                }
            }
        }
        assert!(
            agree * 10 >= pairs * 8,
            "scene {k}: {agree} of {pairs} pairs agree"
        );
    }
    assert!(full.resized(0, 60, 500).is_err());
    assert!(
        full.resized(70, 60, 500).is_err(),
        "160 is not a multiple of 70"
    );
}

#[test]
fn forward_only_loss_equals_the_loss_of_loss_grad() {
    let cfg = scene(80, 60);
    let mesh = default_can::mesh();
    let (mut soft, mut hard) = setup(&cfg, &mesh);
    let poses = random_poses(6, 21, &cfg);
    assert!(soft.loss(&poses).is_err(), "no observation yet");
    soft.set_observation(&hard.render(Some(&poses[0])).unwrap())
        .unwrap();
    let fwd = soft.loss(&poses).unwrap();
    let lg = soft.loss_grad(&poses).unwrap();
    for (f, g) in fwd.iter().zip(&lg) {
        assert!(
            (f - g.loss).abs() < 1e-4 * g.loss.max(1.0),
            "{f} vs {}",
            g.loss
        );
    }
}

/// Sum of alpha and the mean absolute colour difference between two renders.
fn alpha_and_diff(a: &softpose_render::SoftImage, b: &softpose_render::SoftImage) -> (f64, f64) {
    let alpha: f64 = a.data.chunks_exact(4).map(|p| p[3] as f64).sum();
    let diff: f64 = a
        .data
        .iter()
        .zip(&b.data)
        .map(|(x, y)| (x - y).abs() as f64)
        .sum::<f64>()
        / a.data.len() as f64;
    (alpha, diff)
}

fn culling_changes_only_the_rim(mesh: &Mesh, cfg: &SceneConfig) {
    let (mut soft, _) = setup(cfg, mesh);
    let poses = random_poses(4, 21, cfg);
    let all = soft.render(&poses).unwrap();
    soft.set_back_face_culling(true);
    let culled = soft.render(&poses).unwrap();
    for ((p, a), c) in poses.iter().zip(&all).zip(&culled) {
        let (alpha_all, _) = alpha_and_diff(a, a);
        let (alpha_culled, diff) = alpha_and_diff(c, a);
        eprintln!(
            "{}: alpha {alpha_all:.1} -> {alpha_culled:.1}, mean abs difference {diff:.2e}",
            mesh.name
        );
        assert!(alpha_culled > 0.97 * alpha_all, "pose {p}");
        assert!(diff < 1e-3, "pose {p}: {diff}");
        // The reference applies the same rule.
        let r = reference::render(soft.model(), p);
        assert!(
            c.max_abs_diff(&r) < 1e-3,
            "pose {p}: {}",
            c.max_abs_diff(&r)
        );
    }
    // The same mesh wound the other way keeps only the far side: the silhouette stays (the far
    // side covers it too) but the colours are the far side's.
    let mut inside_out = mesh.clone();
    for t in inside_out.triangles.iter_mut() {
        t.swap(1, 2);
    }
    let (mut soft, _) = setup(cfg, &inside_out);
    soft.set_back_face_culling(true);
    for ((a, c), far) in all.iter().zip(&culled).zip(soft.render(&poses).unwrap()) {
        let (_, near_diff) = alpha_and_diff(c, a);
        let (_, far_diff) = alpha_and_diff(&far, a);
        eprintln!("far side only: mean abs difference {far_diff:.2e}");
        assert!(far_diff > 5.0 * near_diff, "{far_diff} vs {near_diff}");
    }
}

#[test]
fn culled_back_faces_change_only_the_rim() {
    culling_changes_only_the_rim(&default_can::mesh(), &scene(80, 60));
    if let Some(m) = ycb() {
        culling_changes_only_the_rim(&m, &scene(80, 60));
    }
}

/// Seen from above, an upright can shows its heading by the tab on its lid. At the camera's size
/// with per-triangle mip levels the lid keeps the tab, so its turns score farther from its
/// camera image than with one level for the whole mesh, which blurs the lid to the label's.
#[test]
fn per_triangle_mips_tell_an_upright_cans_heading_apart() {
    use nalgebra::UnitQuaternion;
    let mesh = default_can::mesh();
    let z = SceneConfig::default().bin.floor_top + 0.5 * default_can::HEIGHT;
    let turned = |a: f64| {
        Pose::from_parts(
            Vector3::new(-0.057, -0.070, z),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -0.73 + a),
        )
        .unwrap()
    };
    let turns: Vec<Pose> = (0..12)
        .map(|k| turned(std::f64::consts::TAU * k as f64 / 12.0))
        .collect();
    let margin = |per_triangle: bool| {
        let mut cfg = scene(320, 240);
        cfg.soft.per_triangle_mips = per_triangle;
        let (mut soft, mut hard) = setup(&cfg, &mesh);
        observed_for(&mut soft, &mut hard, &turns[0]);
        let l = soft.loss(&turns).unwrap();
        let wrong = l[1..].iter().copied().fold(f64::MAX, f64::min);
        (wrong - l[0], l)
    };
    let ((per, l_per), (one, l_one)) = (margin(true), margin(false));
    eprintln!(
        "per-triangle: margin {per:.4}, {l_per:.3?}\none level: margin {one:.4}, {l_one:.3?}"
    );
    assert!(per > 0.0, "{l_per:?}");
    // The sharper lid is also nearer the camera's image.
    assert!(l_per[0] < l_one[0], "{} {}", l_per[0], l_one[0]);
    assert!(
        per > 1.5 * one.max(0.0),
        "per-triangle {per}, one level {one}"
    );
}

/// A can standing on its lid, 12 cm from the point under the camera, shows its heading only in
/// the band of label at its rim, seen edge-on. The camera filters that band by its on-screen
/// mip level; with view mips and hard edges (the polish scan's model) the soft renders score
/// the truth best of 12 turns, by a margin the per-triangle levels do not give. And a view-mip
/// model has no gradient: asked for one, it says so.
#[test]
fn view_mips_tell_the_heading_of_a_can_on_its_lid() {
    use nalgebra::UnitQuaternion;
    let mesh = default_can::mesh();
    let z = SceneConfig::default().bin.floor_top + 0.5 * default_can::HEIGHT;
    let flip = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let turned = |a: f64| {
        Pose::from_parts(
            Vector3::new(0.085, -0.085, z),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.4 + a) * flip,
        )
        .unwrap()
    };
    let turns: Vec<Pose> = (0..12)
        .map(|k| turned(std::f64::consts::TAU * k as f64 / 12.0))
        .collect();
    let margin = |view: bool| {
        let mut cfg = scene(320, 240);
        if view {
            cfg.soft.view_mips = true;
            cfg.soft.sigma = 0.05;
        } else {
            cfg.soft.per_triangle_mips = true;
        }
        let (mut soft, mut hard) = setup(&cfg, &mesh);
        let truth = hard.render(Some(&turns[0])).unwrap();
        soft.set_observation(&truth).unwrap();
        let l = soft.loss(&turns).unwrap();
        let wrong = l[1..].iter().copied().fold(f64::MAX, f64::min);
        if view {
            let err = soft.loss_grad(&turns[..1]).unwrap_err().to_string();
            assert!(
                err.contains("view_mips") && err.contains("gradient"),
                "{err}"
            );
        }
        (wrong - l[0], l)
    };
    let ((view, l_view), (per, l_per)) = (margin(true), margin(false));
    eprintln!(
        "view mips: margin {view:.4}, {l_view:.3?}\nper triangle: margin {per:.4}, {l_per:.3?}"
    );
    assert!(view > 0.0, "{l_view:?}");
    assert!(l_view[0] < l_per[0], "{} {}", l_view[0], l_per[0]);
    assert!(
        view > 2.0 * per.max(0.0),
        "view mips {view}, per triangle {per}"
    );
}
