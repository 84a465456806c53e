//! The pose network: a training step (Adam, loss (2), batch 10) and inference per image at the
//! shipped input size, on the backend compiled in (burn flex by default).

use std::time::Duration;

use burn::optim::{AdamConfig, GradientsParams};
use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use softpose_core::{Pose, RgbaImage};
use softpose_net::data::{input_tensor, label_tensors};
use softpose_net::input::InputSpec;
use softpose_net::loss::pose_loss;
use softpose_net::{PoseNet, TrainConfig};

fn images(n: usize, spec: &InputSpec) -> (Vec<RgbaImage>, Vec<Pose>) {
    let imgs = (0..n)
        .map(|i| RgbaImage::filled(spec.width, spec.height, [(i * 20) as u8, 100, 150, 255]))
        .collect();
    let poses = (0..n)
        .map(|i| Pose::lying(0.01 * i as f64, 0.0, 0.034, 0.3 * i as f64).unwrap())
        .collect();
    (imgs, poses)
}

fn network(c: &mut Criterion) {
    let cfg = TrainConfig::default();
    let spec = InputSpec::new(cfg.width, cfg.height);
    let mut group = c.benchmark_group("network");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(10))
        .warm_up_time(Duration::from_secs(2));
    let size = format!("{}x{}", cfg.width, cfg.height);

    let device = softpose_net::training_device();
    let (imgs, poses) = images(cfg.batch, &spec);
    let refs: Vec<&RgbaImage> = imgs.iter().collect();
    let mut model = Some(PoseNet::seeded(&device, 0));
    let mut optim = AdamConfig::new().init();
    group.throughput(Throughput::Elements(cfg.batch as u64));
    group.bench_function(format!("train_step/{size}/batch{}", cfg.batch), |b| {
        b.iter(|| {
            let m = model.take().unwrap();
            let out = m.forward(input_tensor(&spec, &refs, &device), &[0.0; 3], &[1.0; 3]);
            let (p, q) = label_tensors(&poses, &device);
            let loss = pose_loss(&out, p, q, cfg.alpha);
            let grads = GradientsParams::from_grads(loss.backward(), &m);
            model = Some(optim.step(cfg.lr, m, grads));
        })
    });

    let plain = softpose_net::inference_device();
    let net = PoseNet::seeded(&plain, 0);
    for batch in [1usize, 10] {
        let (imgs, _) = images(batch, &spec);
        group.throughput(Throughput::Elements(batch as u64));
        group.bench_function(format!("inference/{size}/batch{batch}"), |b| {
            b.iter_batched(
                || imgs.iter().collect::<Vec<_>>(),
                |refs| {
                    let out = net.forward(input_tensor(&spec, &refs, &plain), &[0.0; 3], &[1.0; 3]);
                    out.position.into_data()
                },
                BatchSize::SmallInput,
            )
        });
    }
    group.finish();
}

criterion_group!(benches, network);
criterion_main!(benches);
