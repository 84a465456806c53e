//! Foundation costs: one physics settle and one camera render, on the default scene.

use std::hint::black_box;
use std::sync::Arc;

use criterion::{Criterion, criterion_group, criterion_main};
use softpose_assets::default_can;
use softpose_core::{Pose, SceneConfig};
use softpose_physics::Physics;
use softpose_render::{Gpu, HardRenderer};

fn settle(c: &mut Criterion) {
    let cfg = SceneConfig::default();
    let ph = Physics::new(&cfg).unwrap();
    let start = Pose::lying(0.02, -0.05, cfg.resting_height() + 0.01, 0.8).unwrap();
    c.bench_function("settle/lying_drop_1cm", |b| {
        b.iter(|| ph.settle(black_box(&start)).unwrap())
    });
    let mut no_sleep = cfg.clone();
    no_sleep.physics.stop_when_asleep = false;
    let ph_full = Physics::new(&no_sleep).unwrap();
    c.bench_function("settle/lying_drop_1cm_full_second", |b| {
        b.iter(|| ph_full.settle(black_box(&start)).unwrap())
    });
}

fn render_hard(c: &mut Criterion) {
    let cfg = SceneConfig::default();
    let gpu = Arc::new(Gpu::new().unwrap());
    eprintln!("adapter: {}", gpu.describe());
    let mut r = HardRenderer::new(gpu.clone(), &cfg, &default_can::mesh()).unwrap();
    let pose = Pose::lying(0.02, -0.05, cfg.resting_height(), 0.8).unwrap();
    c.bench_function("render_hard/default_can_320x240", |b| {
        b.iter(|| r.render(black_box(Some(&pose))).unwrap())
    });
    let ycb = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/ycb/ycb/meshes/005_tomato_soup_can_textured.gltf");
    if ycb.exists() {
        let mesh = softpose_assets::Mesh::load(&ycb)
            .unwrap()
            .transformed(&softpose_assets::ycb::object_from_gltf());
        let mut r = HardRenderer::new(gpu, &cfg, &mesh).unwrap();
        c.bench_function("render_hard/ycb_can_320x240", |b| {
            b.iter(|| r.render(black_box(Some(&pose))).unwrap())
        });
    } else {
        eprintln!("skipping the YCB render bench: {} not found", ycb.display());
    }
}

criterion_group!(benches, settle, render_hard);
criterion_main!(benches);
