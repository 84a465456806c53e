//! One step of each kernel on a rendered scene (settles and soft renders included), for one
//! chain and for 8 chains advanced together (their renders batched).

use std::sync::Arc;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use softpose_assets::default_can;
use softpose_core::{SceneConfig, rng};
use softpose_eval::{Coordinates, PoseTarget};
use softpose_physics::Physics;
use softpose_render::{Gpu, HardRenderer, SoftRenderer};
use softpose_sampler::{Hmc, Kernel, Mala, Mh, run_chains};

fn kernel(name: &str) -> Box<dyn Kernel> {
    let scale = vec![0.003, 0.003, 0.1];
    match name {
        "mh" => Box::new(Mh::write_up()),
        "mala" => Box::new(Mala::new(scale, 0.5)),
        _ => Box::new(Hmc::new(scale, 0.3, 4)),
    }
}

fn samplers(c: &mut Criterion) {
    let gpu = Arc::new(Gpu::new().unwrap());
    // Planar chains sample the write-up's fixed-roll scenes.
    let mut cfg = SceneConfig::default();
    cfg.spawn.roll = softpose_core::config::SpawnRoll::Fixed;
    let physics = Physics::new(&cfg).unwrap();
    let mesh = default_can::mesh();
    let mut hard = HardRenderer::new(gpu.clone(), &cfg, &mesh).unwrap();
    let bg = hard.render(None).unwrap();
    let truth = physics.generate(1, 0).unwrap().settled.pose;
    let observed = hard.render(Some(&truth)).unwrap();
    let mut group = c.benchmark_group("sampler_step");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(4))
        .warm_up_time(Duration::from_secs(1));
    for name in ["mh", "mala", "hmc"] {
        for chains in [1usize, 8] {
            let mut soft = SoftRenderer::new(gpu.clone(), &cfg, &mesh, &bg).unwrap();
            soft.set_observation(&observed).unwrap();
            let mut target =
                PoseTarget::new(physics.clone(), soft, 0.1, Coordinates::Planar, truth).unwrap();
            let t = truth.translation();
            let starts: Vec<Vec<f64>> = (0..chains)
                .map(|k| vec![t.x + 0.001 * k as f64, t.y, truth.yaw() + 0.3])
                .collect();
            let mut boxed: Vec<Box<dyn Kernel>> = (0..chains).map(|_| kernel(name)).collect();
            let mut rngs: Vec<_> = (0..chains).map(|k| rng::seeded(4, k as u64)).collect();
            group.throughput(Throughput::Elements(chains as u64));
            group.bench_function(BenchmarkId::new(name, format!("{chains}_chains")), |b| {
                b.iter(|| {
                    let mut ks: Vec<&mut dyn Kernel> = boxed
                        .iter_mut()
                        .map(|k| k.as_mut() as &mut dyn Kernel)
                        .collect();
                    run_chains(&mut ks, &mut target, &starts, 0, 1, &mut rngs).unwrap()
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, samplers);
criterion_main!(benches);
