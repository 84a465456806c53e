//! A cluttered bin's costs against the number of objects: dropping and settling them together,
//! rendering the scene, each object's visibility, and the soft renderer's loss with the gradient
//! by every object's pose. Objects: the default can and, when
//! `../shared/ycb` is there, Drake's YCB boxes and bottle; without it, default cans only.

use std::hint::black_box;
use std::sync::Arc;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use softpose_assets::catalog::ObjectKind;
use softpose_core::SceneConfig;
use softpose_physics::{Body, Physics};
use softpose_render::{Gpu, HardRenderer, SoftModel, SoftRenderer};

fn kinds(cfg: &SceneConfig, n: usize) -> Vec<ObjectKind> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/ycb");
    let o = &cfg.object;
    let ycb = ["cracker_box", "sugar_box", "mustard_bottle", "gelatin_box"];
    (0..n)
        .map(|i| match i {
            0 => ObjectKind::default_can(o.radius, o.height, o.mass),
            _ if root.exists() => ObjectKind::ycb(ycb[(i - 1) % ycb.len()], &root).unwrap(),
            _ => ObjectKind::default_can(o.radius, o.height, o.mass),
        })
        .collect()
}

fn clutter(c: &mut Criterion) {
    let cfg = SceneConfig::default();
    let physics = Physics::new(&cfg).unwrap();
    let gpu = Arc::new(Gpu::new().unwrap());
    let mut group = c.benchmark_group("clutter");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(5))
        .warm_up_time(Duration::from_secs(1));
    for n in [1, 3, 5] {
        let kinds = kinds(&cfg, n);
        let bodies: Vec<Body> = kinds
            .iter()
            .map(|k| Body::new(k.shapes.clone(), k.mass, 0.6, 0.0).unwrap())
            .collect();
        group.bench_function(format!("drop_and_settle_{n}_objects"), |b| {
            b.iter(|| {
                physics
                    .generate_together(black_box(&bodies), 40, 0)
                    .unwrap()
            })
        });
        let scene = physics.generate_together(&bodies, 40, 0).unwrap();
        let poses: Vec<_> = scene.settled.iter().map(|s| s.pose).collect();
        group.bench_function(format!("settle_{n}_objects_from_rest"), |b| {
            b.iter(|| physics.settle_together(black_box(&bodies), &poses).unwrap())
        });
        let meshes: Vec<_> = kinds.iter().map(|k| k.mesh.clone()).collect();
        let mut r = HardRenderer::with_objects(gpu.clone(), &cfg, &meshes).unwrap();
        group.bench_function(format!("render_{n}_objects_320x240"), |b| {
            b.iter(|| r.render_objects(black_box(&poses)).unwrap())
        });
        group.bench_function(format!("visibility_{n}_objects_320x240"), |b| {
            b.iter(|| r.visibility(black_box(&poses)).unwrap())
        });
        // The soft renderer at its default size and triangle budget, against the scene's image.
        let observed = r.render_objects(&poses).unwrap();
        let empty = r.render(None).unwrap();
        let model = SoftModel::with_objects(&cfg, &meshes, &empty).unwrap();
        let mut soft = SoftRenderer::from_model(gpu.clone(), model).unwrap();
        soft.set_observation(&observed).unwrap();
        let (w, h) = (cfg.soft.width, cfg.soft.height);
        let moved: Vec<_> = poses
            .iter()
            .map(|p| {
                p.perturbed(
                    nalgebra::Vector3::new(0.002, -0.001, 0.0),
                    nalgebra::Vector3::new(0.0, 0.0, 0.05),
                )
            })
            .collect();
        group.bench_function(format!("soft_loss_grad_{n}_objects_{w}x{h}"), |b| {
            b.iter(|| {
                soft.loss_grad_scenes(black_box(&[moved.as_slice()]))
                    .unwrap()
            })
        });
        let batch = vec![moved.as_slice(); 8];
        group.bench_function(format!("soft_loss_grad_{n}_objects_{w}x{h}_batch_8"), |b| {
            b.iter(|| soft.loss_grad_scenes(black_box(&batch)).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, clutter);
criterion_main!(benches);
