//! The network's contracts: shapes, unit quaternions and axes, loss (2) and the orientation terms
//! by hand, checkpoint round trip and its errors (and checkpoints from before the orientation
//! heads), the orientation scores, and a training run on a tiny synthetic set whose loss falls.

use burn::tensor::{Tensor, TensorData};
use softpose_core::{Pose, RgbaImage};
use softpose_net::checkpoint::{
    ARCHITECTURE, ARCHITECTURE_POSE_ONLY, CheckpointMeta, FORMAT, VERSION,
};
use softpose_net::data::{PoseDataset, input_tensor, orientation_labels};
use softpose_net::eval::{OrientationPrediction, Prediction, orientation_summary};
use softpose_net::input::InputSpec;
use softpose_net::loss::{orientation_loss_per_sample, pose_loss_per_sample};
use softpose_net::model::{OrientationOutput, TURN_BINS, turn_bin, turn_bin_centre};
use softpose_net::{Checkpoint, PoseNet, PoseOutput, Precision, TrainConfig};

const W: u32 = 32;
const H: u32 = 24;

fn device() -> burn::tensor::Device {
    softpose_net::inference_device()
}

fn tensor2(rows: &[&[f32]]) -> Tensor<2> {
    let n = rows.len();
    let k = rows[0].len();
    let data: Vec<f32> = rows.iter().flat_map(|r| r.to_vec()).collect();
    Tensor::from_data(TensorData::new(data, [n, k]), &device())
}

fn values(t: Tensor<1>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

/// A synthetic image: a bright square whose place encodes the label's x and y.
fn blob_image(x: f64, y: f64) -> RgbaImage {
    let mut img = RgbaImage::filled(W, H, [40, 40, 40, 255]);
    let cx = ((x + 0.1) / 0.2 * (W as f64 - 6.0)) as u32 + 3;
    let cy = ((y + 0.1) / 0.2 * (H as f64 - 6.0)) as u32 + 3;
    for j in cy - 2..cy + 2 {
        for i in cx - 2..cx + 2 {
            let o = 4 * (j * W + i) as usize;
            img.data[o..o + 4].copy_from_slice(&[230, 60, 50, 255]);
        }
    }
    img
}

fn synthetic(n: usize, seed: u64) -> PoseDataset {
    use rand::Rng;
    let mut rng = softpose_core::rng::seeded(seed, 0);
    let mut images = Vec::new();
    let mut poses = Vec::new();
    for _ in 0..n {
        let (x, y) = (rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1));
        images.push(blob_image(x, y));
        poses.push(Pose::lying(x, y, 0.034, rng.random_range(0.0..std::f64::consts::TAU)).unwrap());
    }
    PoseDataset {
        dir: "synthetic".into(),
        images,
        poses,
        source_size: (W, H),
        camera: None,
    }
}

fn meta(model: &PoseNet, precision: Precision) -> CheckpointMeta {
    CheckpointMeta {
        format: FORMAT.into(),
        version: VERSION,
        architecture: ARCHITECTURE.into(),
        parameters: model.parameter_count(),
        precision,
        input: InputSpec::new(W, H),
        source_width: W,
        source_height: H,
        camera: None,
        position_mean: [0.0, 0.0, 0.03],
        position_std: [0.1, 0.1, 0.01],
        training: serde_json::json!({}),
    }
}

#[test]
fn outputs_have_the_right_shapes_and_unit_quaternions() {
    let d = device();
    let model = PoseNet::seeded(&d, 1);
    // ResNet18 (11.69 M) + 1000x256 + heads + the 4->3 point-wise layer.
    let count = model.parameter_count();
    assert!((11_900_000..12_000_000).contains(&count), "{count}");
    let ds = synthetic(3, 1);
    let refs: Vec<&RgbaImage> = ds.images.iter().collect();
    let out = model.forward(
        input_tensor(&InputSpec::new(W, H), &refs, &d),
        &[0.0; 3],
        &[1.0; 3],
    );
    assert_eq!(out.position.dims(), [3, 3]);
    assert_eq!(out.quaternion.dims(), [3, 4]);
    let o = out
        .orientation
        .expect("a fresh network has orientation heads");
    assert_eq!(o.axis.dims(), [3, 3]);
    assert_eq!(o.turn_logits.dims(), [3, TURN_BINS]);
    let q = out.quaternion.into_data().try_to_vec::<f32>().unwrap();
    let a = o.axis.into_data().try_to_vec::<f32>().unwrap();
    for row in q.chunks(4).chain(a.chunks(3)) {
        let n: f32 = row.iter().map(|x| x * x).sum::<f32>().sqrt();
        assert!((n - 1.0).abs() < 1e-5, "norm {n}");
    }
}

#[test]
fn loss_matches_hand_computed_values() {
    let s = std::f32::consts::FRAC_1_SQRT_2;
    // Sample 1: position off by (0.01, -0.02, 0.03) -> L1 0.06; quaternions equal -> 0; qw > 0.
    // Sample 2: exact position; q_hat = (-s, s, 0, 0) vs q = (1, 0, 0, 0): <q_hat, q> = -s,
    // alpha (1 + s), and the q_w penalty max(0, s) = s.
    let out = PoseOutput {
        position: tensor2(&[&[0.11, -0.02, 0.06], &[0.0, 0.0, 0.034]]),
        quaternion: tensor2(&[&[1.0, 0.0, 0.0, 0.0], &[-s, s, 0.0, 0.0]]),
        orientation: None,
    };
    let p = tensor2(&[&[0.10, 0.0, 0.03], &[0.0, 0.0, 0.034]]);
    let q = tensor2(&[&[1.0, 0.0, 0.0, 0.0], &[1.0, 0.0, 0.0, 0.0]]);
    let alpha = 0.5;
    let l = values(pose_loss_per_sample(&out, p, q, alpha));
    let expected = [0.06, alpha as f32 * (1.0 + s) + s];
    for (a, b) in l.iter().zip(expected) {
        assert!((a - b).abs() < 1e-6, "{l:?} vs {expected:?}");
    }
}

#[test]
fn orientation_terms_match_hand_computed_values() {
    // Sample 1: axis right, turn logits uniform -> beta 0 + gamma ln 24.
    // Sample 2: axis at right angles -> beta; logit 2 on the true bin, 0 elsewhere ->
    // gamma (ln(e^2 + 23) - 2).
    let poses = [
        Pose::lying_rolled(0.0, 0.0, 0.05, 0.3, 0.0).unwrap(),
        Pose::from_axis_turn(nalgebra::Vector3::zeros(), &nalgebra::Vector3::z(), 1.0).unwrap(),
    ];
    let (axis, turn) = orientation_labels(&poses, &device());
    let true_bin = turn_bin(1.0);
    assert_eq!(true_bin, 4, "1 rad is nearest bin 4 (60 degrees)");
    let a0 = poses[0].axis();
    let mut logits = vec![0f32; 2 * TURN_BINS];
    logits[TURN_BINS + true_bin] = 2.0;
    let out = OrientationOutput {
        axis: tensor2(&[&[a0.x as f32, a0.y as f32, a0.z as f32], &[1.0, 0.0, 0.0]]),
        turn_logits: Tensor::from_data(TensorData::new(logits, [2, TURN_BINS]), &device()),
    };
    let (beta, gamma) = (0.3, 0.05);
    let l = values(orientation_loss_per_sample(&out, axis, turn, beta, gamma));
    let expected = [
        (gamma * (TURN_BINS as f64).ln()) as f32,
        (beta + gamma * ((2f64.exp() + 23.0).ln() - 2.0)) as f32,
    ];
    for (a, b) in l.iter().zip(expected) {
        assert!((a - b).abs() < 1e-5, "{l:?} vs {expected:?}");
    }
}

#[test]
fn orientation_scores_follow_the_predictions() {
    let truth: Vec<Pose> = (0..8)
        .map(|k| {
            let axis = nalgebra::Vector3::new(0.3 * k as f64 - 1.0, 0.5, 0.2 * k as f64 - 0.7);
            Pose::from_axis_turn(nalgebra::Vector3::zeros(), &axis, turn_bin_centre(3 * k)).unwrap()
        })
        .collect();
    // Certain and right: no error, no calibration error, top-3 always.
    let sure = |t: &Pose, bin: usize, conf: f32| {
        let a = t.axis();
        let mut p = [0f32; TURN_BINS];
        p[bin] = conf;
        p[(bin + 1) % TURN_BINS] = 0.5 * (1.0 - conf);
        p[(bin + TURN_BINS - 1) % TURN_BINS] = 0.5 * (1.0 - conf);
        Prediction {
            row: [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
            orientation: Some(OrientationPrediction {
                axis: [a.x as f32, a.y as f32, a.z as f32],
                turn_probabilities: p,
            }),
        }
    };
    let right: Vec<Prediction> = truth
        .iter()
        .map(|t| sure(t, turn_bin(t.axis_turn()), 1.0))
        .collect();
    let s = orientation_summary(&right, &truth).unwrap();
    assert!(s.rotation < 1e-5 && s.axis < 1e-5 && s.turn < 1e-5, "{s:?}");
    assert_eq!((s.axis_within_0_5, s.turn_top3), (1.0, 1.0));
    assert!(
        s.turn_calibration_error < 1e-6 && s.turn_nll < 1e-6,
        "{s:?}"
    );
    // Confident (0.9) and wrong by half a turn: error pi in turn and rotation, calibration
    // error 0.9.
    let wrong: Vec<Prediction> = truth
        .iter()
        .map(|t| {
            sure(
                t,
                (turn_bin(t.axis_turn()) + TURN_BINS / 2) % TURN_BINS,
                0.9,
            )
        })
        .collect();
    let s = orientation_summary(&wrong, &truth).unwrap();
    assert!((s.turn - std::f64::consts::PI).abs() < 1e-4, "{s:?}");
    assert!((s.rotation - std::f64::consts::PI).abs() < 1e-4, "{s:?}");
    assert_eq!(s.turn_top3, 0.0);
    assert!((s.turn_calibration_error - 0.9).abs() < 1e-6, "{s:?}");
    // The other end: the axis is pi off, the line it lies on is right.
    let other_end: Vec<Prediction> = right
        .iter()
        .map(|p| {
            let mut p = p.clone();
            let o = p.orientation.as_mut().unwrap();
            o.axis = o.axis.map(|v| -v);
            p
        })
        .collect();
    let s = orientation_summary(&other_end, &truth).unwrap();
    assert!(
        (s.axis - std::f64::consts::PI).abs() < 1e-3 && s.axis_line < 1e-3,
        "{s:?}"
    );
    assert_eq!(s.axis_within_0_5, 0.0);
    // Without orientation heads there is nothing to score.
    let none: Vec<Prediction> = right
        .into_iter()
        .map(|p| Prediction {
            orientation: None,
            ..p
        })
        .collect();
    assert!(orientation_summary(&none, &truth).is_none());
}

#[test]
fn checkpoints_from_before_the_orientation_heads_load_and_fine_tune_with_fresh_ones() {
    let d = device();
    let dir = tempfile::tempdir().unwrap();
    // A pose-only network: the same layers without the orientation heads.
    let pose_only = PoseNet::new(&d, false);
    assert!(!pose_only.has_orientation_heads());
    let mut m = meta(&pose_only, Precision::F32);
    m.architecture = ARCHITECTURE_POSE_ONLY.into();
    let json = Checkpoint {
        meta: m,
        model: pose_only,
    }
    .save(&dir.path().join("old"))
    .unwrap();
    let loaded = Checkpoint::load(&json, &d).unwrap();
    assert!(!loaded.model.has_orientation_heads());
    let ds = synthetic(2, 5);
    let refs: Vec<&RgbaImage> = ds.images.iter().collect();
    let x = || input_tensor(&InputSpec::new(W, H), &refs, &d);
    assert!(
        loaded
            .model
            .forward(x(), &[0.0; 3], &[1.0; 3])
            .orientation
            .is_none()
    );
    let tuned = loaded.model.with_orientation_heads(&d, 1);
    assert!(
        tuned
            .forward(x(), &[0.0; 3], &[1.0; 3])
            .orientation
            .is_some()
    );
    // An architecture this build does not know is refused by name.
    let text = std::fs::read_to_string(&json).unwrap();
    std::fs::write(
        dir.path().join("odd.json"),
        text.replace(ARCHITECTURE_POSE_ONLY, "resnet50"),
    )
    .unwrap();
    std::fs::copy(dir.path().join("old.bpk"), dir.path().join("odd.bpk")).unwrap();
    let e = Checkpoint::load(&dir.path().join("odd.json"), &d)
        .unwrap_err()
        .to_string();
    assert!(e.contains("resnet50") && e.contains(ARCHITECTURE), "{e}");
}

#[test]
fn checkpoints_round_trip_and_reject_what_does_not_fit() {
    let d = device();
    let dir = tempfile::tempdir().unwrap();
    let ds = synthetic(4, 2);
    let refs: Vec<&RgbaImage> = ds.images.iter().collect();
    let spec = InputSpec::new(W, H);
    let out = |m: &PoseNet| {
        let o = m.forward(input_tensor(&spec, &refs, &d), &[0.0; 3], &[1.0; 3]);
        (
            o.position.into_data().try_to_vec::<f32>().unwrap(),
            o.quaternion.into_data().try_to_vec::<f32>().unwrap(),
        )
    };
    let model = PoseNet::seeded(&d, 2);
    let before = out(&model);

    // Full precision: identical outputs.
    let ck = Checkpoint {
        meta: meta(&model, Precision::F32),
        model,
    };
    let json = ck.save(&dir.path().join("full")).unwrap();
    let loaded = Checkpoint::load(&json, &d).unwrap();
    assert_eq!(loaded.meta, ck.meta);
    assert_eq!(out(&loaded.model), before);

    // Half precision: half the file, outputs within f16 rounding.
    let ck16 = Checkpoint {
        meta: meta(&ck.model, Precision::F16),
        model: ck.model,
    };
    ck16.save(&dir.path().join("half")).unwrap();
    let size = |n: &str| std::fs::metadata(dir.path().join(n)).unwrap().len() as f64;
    assert!(
        size("half.bpk") < 0.55 * size("full.bpk"),
        "{} vs {}",
        size("half.bpk"),
        size("full.bpk")
    );
    let half = Checkpoint::load(&dir.path().join("half.json"), &d).unwrap();
    let (p16, _) = out(&half.model);
    let worst = p16
        .iter()
        .zip(&before.0)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    assert!(worst < 0.05, "f16 changed a position output by {worst}");

    // A wrong version, a truncated parameter file, a parameter count that does not match.
    let text = std::fs::read_to_string(&json).unwrap();
    std::fs::write(
        dir.path().join("v9.json"),
        text.replace("\"version\": 1", "\"version\": 9"),
    )
    .unwrap();
    std::fs::copy(dir.path().join("full.bpk"), dir.path().join("v9.bpk")).unwrap();
    let e = Checkpoint::load(&dir.path().join("v9.json"), &d)
        .unwrap_err()
        .to_string();
    assert!(e.contains("version 9"), "{e}");

    let bytes = std::fs::read(dir.path().join("full.bpk")).unwrap();
    std::fs::write(dir.path().join("cut.bpk"), &bytes[..bytes.len() / 3]).unwrap();
    std::fs::write(dir.path().join("cut.json"), &text).unwrap();
    let e = Checkpoint::load(&dir.path().join("cut.json"), &d)
        .unwrap_err()
        .to_string();
    assert!(e.contains("cut.bpk"), "{e}");

    std::fs::write(dir.path().join("junk.json"), "{\"format\": 3}").unwrap();
    let e = Checkpoint::load(&dir.path().join("junk.json"), &d)
        .unwrap_err()
        .to_string();
    assert!(e.contains("not a softpose network description"), "{e}");

    let e = Checkpoint::load(&dir.path().join("missing.json"), &d)
        .unwrap_err()
        .to_string();
    assert!(e.contains("cannot read"), "{e}");
}

#[test]
fn training_on_a_tiny_set_lowers_the_loss() {
    let train = synthetic(40, 3);
    let val = synthetic(20, 4);
    let out = tempfile::tempdir().unwrap();
    let cfg = TrainConfig {
        epochs: 10,
        width: W,
        height: H,
        alpha: 0.1,
        seed: 5,
        ..TrainConfig::default()
    };
    let mut first_step_loss = None;
    let report = softpose_net::train(&cfg, &train, &val, out.path(), |e| {
        if let softpose_net::train::TrainEvent::Step { running_loss, .. } = e {
            first_step_loss.get_or_insert(running_loss);
        }
    })
    .unwrap();
    let first = first_step_loss.unwrap();
    let last = report.epochs.last().unwrap().train_loss;
    eprintln!("train loss: first step {first}, last epoch {last}");
    assert!(last < 0.7 * first, "train loss {first} -> {last}");
    let log = std::fs::read_to_string(&report.log).unwrap();
    assert_eq!(log.lines().count(), 1 + cfg.epochs, "{log}");
    // The saved checkpoint is the best epoch's and loads.
    let ck = Checkpoint::load(&report.checkpoint, &device()).unwrap();
    let best = report
        .epochs
        .iter()
        .map(|r| r.val.loss)
        .fold(f64::INFINITY, f64::min);
    // serde_json's float parsing may differ from the written value in the last bit.
    let saved = ck.meta.training["val"]["loss"].as_f64().unwrap();
    assert!(
        (saved - best).abs() <= 1e-12 * best.abs(),
        "{saved} against {best}"
    );
}

#[test]
fn seeded_networks_agree_while_other_threads_build_networks() {
    let d = device();
    let ds = synthetic(2, 9);
    let refs: Vec<&RgbaImage> = ds.images.iter().collect();
    let spec = InputSpec::new(W, H);
    let out = |m: &PoseNet| {
        m.forward(input_tensor(&spec, &refs, &d), &[0.0; 3], &[1.0; 3])
            .position
            .into_data()
            .try_to_vec::<f32>()
            .unwrap()
    };
    // Alone, then with two other threads drawing weights (other seeds) at the same time.
    let alone = out(&PoseNet::seeded(&d, 7));
    let busy = std::thread::scope(|s| {
        let others: Vec<_> = (0..2)
            .map(|k| s.spawn(move || PoseNet::seeded(&device(), 100 + k).parameter_count()))
            .collect();
        let mine = PoseNet::seeded(&d, 7);
        for o in others {
            o.join().unwrap();
        }
        out(&mine)
    });
    assert_eq!(alone, busy);
    assert_ne!(alone, out(&PoseNet::seeded(&d, 8)), "the seed must matter");
}
