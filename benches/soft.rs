//! The soft renderer: forward and loss + gradient, default can and YCB mesh, 128x128 and the
//! default likelihood size, batches of 1 and 16 poses. Throughput is reported per pose.

use std::hint::black_box;
use std::sync::Arc;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::Vector3;
use softpose_assets::{Mesh, default_can};
use softpose_core::{Pose, SceneConfig};
use softpose_render::{Gpu, HardRenderer, SoftRenderer};

fn meshes() -> Vec<(&'static str, Mesh)> {
    let mut v = vec![("default_can", default_can::mesh())];
    let ycb = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/ycb/ycb/meshes/005_tomato_soup_can_textured.gltf");
    if ycb.exists() {
        let m = Mesh::load(&ycb)
            .unwrap()
            .transformed(&softpose_assets::ycb::object_from_gltf());
        v.push(("ycb_can", m.clone()));
        // The same mesh without simplification (soft.max_triangles = 0), as the baseline.
        v.push(("ycb_can_full", m));
    } else {
        eprintln!("skipping the YCB benches: {} not found", ycb.display());
    }
    v
}

fn soft(c: &mut Criterion) {
    let gpu = Arc::new(Gpu::new().unwrap());
    eprintln!("adapter: {}", gpu.describe());
    let mut group = c.benchmark_group("soft");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(4))
        .warm_up_time(Duration::from_secs(1));
    // 128x128: a square camera of that size; "default": the 320x240 camera's 160x120 likelihood.
    // (name, camera size, soft size)
    type Size = (&'static str, (u32, u32), (u32, u32));
    let sizes: [Size; 2] = [
        ("128x128", (128, 128), (128, 128)),
        ("160x120", (320, 240), (160, 120)),
    ];
    for (mesh_name, mesh) in meshes() {
        for (size_name, cam, soft_size) in sizes {
            let full = mesh_name.ends_with("_full");
            if full && size_name != "128x128" {
                continue;
            }
            let mut cfg = SceneConfig::default();
            if full {
                cfg.soft.max_triangles = 0;
            }
            if let Ok(v) = std::env::var("SOFTPOSE_BENCH_MAX_TRIANGLES")
                && !full
            {
                cfg.soft.max_triangles = v.parse().unwrap();
            }
            (cfg.camera.width, cfg.camera.height) = cam;
            (cfg.soft.width, cfg.soft.height) = soft_size;
            let mut hard = HardRenderer::new(gpu.clone(), &cfg, &mesh).unwrap();
            let bg = hard.render(None).unwrap();
            let z = cfg.resting_height();
            let truth = Pose::lying(0.01, 0.02, z, 0.4).unwrap();
            let mut r = SoftRenderer::new(gpu.clone(), &cfg, &mesh, &bg).unwrap();
            r.set_observation(&hard.render(Some(&truth)).unwrap())
                .unwrap();
            for batch in [1usize, 16] {
                if full && batch == 1 {
                    continue;
                }
                let poses: Vec<Pose> = (0..batch)
                    .map(|k| {
                        truth.perturbed(
                            Vector3::new(0.002 * (k % 4) as f64, 0.002 * (k / 4) as f64, 0.0),
                            Vector3::new(0.0, 0.0, 0.05 * k as f64),
                        )
                    })
                    .collect();
                group.throughput(Throughput::Elements(batch as u64));
                let id = format!("{mesh_name}/{size_name}/batch{batch}");
                group.bench_function(BenchmarkId::new("forward", &id), |b| {
                    b.iter(|| r.render(black_box(&poses)).unwrap())
                });
                group.bench_function(BenchmarkId::new("loss_grad", &id), |b| {
                    b.iter(|| r.loss_grad(black_box(&poses)).unwrap())
                });
            }
        }
    }
    group.finish();
}

criterion_group!(benches, soft);
criterion_main!(benches);
