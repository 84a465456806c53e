//! Joint inference on a cluttered bin: the scene target's density and field, and a short run of
//! block MALA from offset starts on scenes of three default cans dropped together.

use std::sync::{Arc, OnceLock};

use softpose_assets::catalog::ObjectKind;
use softpose_core::{Pose, SceneConfig};
use softpose_eval::SceneTarget;
use softpose_eval::clutter::{self, ClutterBench, ClutterSettings};
use softpose_physics::Physics;
use softpose_render::{Gpu, HardRenderer, SoftModel, SoftRenderer};
use softpose_sampler::Density;

fn gpu() -> Arc<Gpu> {
    static GPU: OnceLock<Arc<Gpu>> = OnceLock::new();
    GPU.get_or_init(|| Arc::new(Gpu::new().expect("a wgpu adapter (install mesa-vulkan-drivers)")))
        .clone()
}

fn cans(cfg: &SceneConfig, n: usize) -> Vec<ObjectKind> {
    let o = &cfg.object;
    (0..n)
        .map(|_| ObjectKind::default_can(o.radius, o.height, o.mass))
        .collect()
}

/// The truth scores above moved copies, and the field of each object points back towards it.
#[test]
fn the_scene_target_prefers_the_truth_and_its_field_points_there() {
    let cfg = SceneConfig::default();
    let kinds = cans(&cfg, 2);
    let physics = Physics::new(&cfg).unwrap();
    let bodies = clutter::bodies(&kinds, &cfg).unwrap();
    let scene = physics.generate_together(&bodies, 7, 0).unwrap();
    let truth: Vec<Pose> = scene.settled.iter().map(|s| s.pose).collect();
    let meshes: Vec<_> = kinds.iter().map(|k| k.mesh.clone()).collect();
    let mut hard = HardRenderer::with_objects(gpu(), &cfg, &meshes).unwrap();
    let bg = hard.render(None).unwrap();
    let observed = hard.render_objects(&truth).unwrap();
    let mut soft =
        SoftRenderer::from_model(gpu(), SoftModel::with_objects(&cfg, &meshes, &bg).unwrap())
            .unwrap();
    soft.set_observation(&observed).unwrap();
    let mut target = SceneTarget::new(physics, bodies, soft, 0.01, truth.clone()).unwrap();
    assert_eq!(target.dim(), 12);
    let at_truth = target.log_density(&[0.0; 12]);
    // Each object moved 4 mm along x, towards the bin's centre (a move into a wall is pushed
    // back by physics): the scene scores lower, and the object's own x field points from where
    // it settled back towards the truth.
    for o in 0..2 {
        let dx = -0.004 * truth[o].translation().x.signum();
        let mut u = vec![0.0; 12];
        u[6 * o] = dx;
        let (lp, g) = target.log_density_and_grad(&u);
        assert!(lp < at_truth, "object {o}: {lp} vs {at_truth}");
        assert!(g.iter().all(|v| v.is_finite()));
        let settled = target.settled(&u).unwrap();
        assert_eq!(settled.len(), 2);
        let moved = settled[o].translation().x - truth[o].translation().x;
        assert!(
            moved * dx > 0.0 && moved.abs() > 0.002,
            "object {o} settled {moved} m off"
        );
        assert!(
            g[6 * o] * moved < 0.0,
            "object {o}'s x field {} should point back",
            g[6 * o]
        );
    }
    let e = SceneTarget::new(
        Physics::new(&cfg).unwrap(),
        clutter::bodies(&kinds[..1], &cfg).unwrap(),
        target.into_renderer(),
        0.01,
        truth,
    )
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("2 rendered objects got 1 bodies"), "{e}");
}

#[test]
fn block_mala_improves_offset_starts_and_reproduces() {
    let cfg = SceneConfig::default();
    let mut bench = ClutterBench::new(&cfg, cans(&cfg, 3), gpu()).unwrap();
    let s = ClutterSettings {
        seed: 3,
        warmup: 15,
        steps: 25,
        ..ClutterSettings::default()
    };
    let a = bench.run_scene(&s, 0).unwrap();
    assert_eq!(a.objects.len(), 3);
    assert!(a.renders > 0 && a.settles > 0);
    for o in &a.objects {
        assert!((o.start_errors.position - s.start_position).abs() < 1e-9);
        assert!((o.start_errors.rotation - s.start_rotation).abs() < 1e-6);
        eprintln!(
            "{}: visible {:.2}, position {:.1} -> {:.1} mm, axis {:.3} -> {:.3} rad",
            o.name,
            o.visible,
            1000.0 * o.start_errors.position,
            1000.0 * o.refined_errors.position,
            o.start_errors.axis,
            o.refined_errors.axis
        );
    }
    assert!(
        a.loss_refined < a.loss_start,
        "{} vs {}",
        a.loss_refined,
        a.loss_start
    );
    let seen: Vec<_> = a.objects.iter().filter(|o| o.visible >= 0.5).collect();
    assert!(!seen.is_empty());
    let mean = |f: &dyn Fn(&clutter::ObjectRecord) -> f64| {
        seen.iter().map(|o| f(o)).sum::<f64>() / seen.len() as f64
    };
    assert!(
        mean(&|o| o.refined_errors.position) < 0.7 * s.start_position,
        "mean position error {}",
        mean(&|o| o.refined_errors.position)
    );
    let b = bench.run_scene(&s, 0).unwrap();
    for (x, y) in a.objects.iter().zip(&b.objects) {
        assert_eq!(x.refined, y.refined, "same seed, same answer");
    }
    let rows = clutter::summarise(std::slice::from_ref(&a));
    assert_eq!(rows.last().unwrap().name, "all");
    let csv = clutter::bop_csv(&[a], bench.camera());
    assert_eq!(csv.lines().count(), 1 + 3, "{csv}");
}

#[test]
fn joint_inference_checks_its_objects() {
    let cfg = SceneConfig::default();
    let e = ClutterBench::new(&cfg, vec![], gpu())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("1 to 8 objects"), "{e}");
    let e = ClutterBench::new(&cfg, cans(&cfg, 9), gpu())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("not 9"), "{e}");
}
