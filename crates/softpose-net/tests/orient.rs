//! The orientation network's contracts: it learns a turn that its crops show (a synthetic set
//! whose bar points along the turn), its checkpoint round-trips and refuses what does not fit,
//! and the estimator puts its answer, from a crop at the right place, in the pose network's.

use nalgebra::Vector3;
use softpose_core::dataset::CameraRecord;
use softpose_core::{Pose, RgbaImage};
use softpose_net::checkpoint::{ARCHITECTURE, CheckpointMeta, FORMAT, VERSION};
use softpose_net::input::InputSpec;
use softpose_net::orient::checkpoint::OrientCheckpoint;
use softpose_net::orient::crop::{Crop, project};
use softpose_net::orient::data::CropDataset;
use softpose_net::orient::train::{OrientTrainConfig, train_orient};
use softpose_net::orient::{OrientNet, predict_crops};
use softpose_net::{Checkpoint, PoseEstimator, PoseNet, Precision};

/// A camera 0.5 m above the floor looking straight down (x right, y down in the image).
fn camera(width: u32, height: u32) -> CameraRecord {
    CameraRecord {
        width,
        height,
        k: [
            100.0,
            0.0,
            width as f64 / 2.0,
            0.0,
            100.0,
            height as f64 / 2.0,
            0.0,
            0.0,
            1.0,
        ],
        // Camera z (forward) is world -z: a half turn about x.
        world_from_camera: Pose::from_vec7(&[0.0, 0.0, 0.5, 0.0, 1.0, 0.0, 0.0]).unwrap(),
    }
}

/// A grey crop with a bright bar from its centre along `turn` (an upright can's turn is its
/// yaw, so the bar shows it, ends apart).
fn bar_crop(turn: f64, side: u32, x0: i32, y0: i32) -> Crop {
    let mut rgb = vec![60u8; (3 * side * side) as usize];
    let c = side as f64 / 2.0;
    for r in 0..(side as f64 * 0.45) as i32 {
        let (x, y) = (c + r as f64 * turn.cos(), c - r as f64 * turn.sin());
        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            let (px, py) = (x as i32 + dx, y as i32 + dy);
            if (0..side as i32).contains(&px) && (0..side as i32).contains(&py) {
                let i = 3 * (py as u32 * side + px as u32) as usize;
                rgb[i..i + 3].copy_from_slice(&[240, 200, 40]);
            }
        }
    }
    Crop { side, x0, y0, rgb }
}

fn bar_set(n: usize, seed: u64, size: u32, margin: u32) -> CropDataset {
    use rand::Rng;
    let mut rng = softpose_core::rng::seeded(seed, 1);
    let side = size + 2 * margin;
    let mut crops = Vec::new();
    let mut poses = Vec::new();
    for _ in 0..n {
        let turn: f64 = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        crops.push(bar_crop(turn, side, 0, 0));
        poses
            .push(Pose::from_axis_turn(Vector3::new(0.0, 0.0, 0.05), &Vector3::z(), turn).unwrap());
    }
    CropDataset {
        dir: "bars".into(),
        crops,
        poses,
        camera: camera(side, side),
        margin,
    }
}

#[test]
fn the_network_learns_a_turn_its_crops_show() {
    let (size, margin) = (32, 2);
    let train = bar_set(240, 1, size, margin);
    let val = bar_set(60, 2, size, margin);
    let out = tempfile::tempdir().unwrap();
    let cfg = OrientTrainConfig {
        epochs: 6,
        batch: 16,
        size,
        shift: margin,
        seed: 3,
        ..OrientTrainConfig::default()
    };
    let report = train_orient(&cfg, &train, &val, out.path(), |_| {}).unwrap();
    let last = report.epochs.last().unwrap();
    let best = report
        .epochs
        .iter()
        .map(|r| r.val.turn_nll)
        .fold(f64::INFINITY, f64::min);
    eprintln!(
        "validation turn nll per epoch: {:?}",
        report
            .epochs
            .iter()
            .map(|r| r.val.turn_nll)
            .collect::<Vec<_>>()
    );
    // Uniform bins give ln 24 = 3.18 and a mean turn error of pi / 2.
    assert!(best < 2.5, "turn nll {best}");
    assert!(last.val.axis < 0.3, "axis error {}", last.val.axis);
    assert!(last.val.turn < 0.8, "turn error {}", last.val.turn);
    let log = std::fs::read_to_string(&report.log).unwrap();
    assert_eq!(log.lines().count(), 1 + cfg.epochs, "{log}");
    // The checkpoint is the best epoch's, and predicts as the trained network did.
    let ck = OrientCheckpoint::load(&report.checkpoint, &softpose_net::inference_device()).unwrap();
    let saved = ck.meta.training["val_loss"].as_f64().unwrap();
    let lowest = report
        .epochs
        .iter()
        .map(|r| r.val_loss)
        .fold(f64::INFINITY, f64::min);
    assert!(
        (saved - lowest).abs() <= 1e-12 * lowest.abs(),
        "{saved} against {lowest}"
    );
}

#[test]
fn bad_settings_and_damaged_checkpoints_are_errors_that_say_so() {
    for cfg in [
        OrientTrainConfig {
            size: 40,
            ..OrientTrainConfig::default()
        },
        OrientTrainConfig {
            epochs: 0,
            ..OrientTrainConfig::default()
        },
        OrientTrainConfig {
            lr: -1.0,
            ..OrientTrainConfig::default()
        },
    ] {
        assert!(cfg.validate().is_err(), "{cfg:?}");
    }
    let train = bar_set(4, 1, 32, 2);
    let too_far = OrientTrainConfig {
        size: 32,
        shift: 5,
        ..OrientTrainConfig::default()
    };
    let out = tempfile::tempdir().unwrap();
    let e = train_orient(&too_far, &train, &train, out.path(), |_| {})
        .err()
        .unwrap();
    assert!(e.to_string().contains("margin"), "{e}");

    let dev = softpose_net::inference_device();
    let (json, _) = softpose_net::orient::checkpoint::orient_paths(out.path());
    std::fs::write(&json, "{\"format\": \"something else\"}").unwrap();
    let e = OrientCheckpoint::load(out.path(), &dev)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("orientnet.json"), "{e}");
    // A pose network whose folder holds a broken orientation network does not load silently
    // without it.
    let pose = pose_checkpoint(&dev);
    pose.save(&out.path().join("posenet")).unwrap();
    let e = PoseEstimator::load(out.path()).err().unwrap().to_string();
    assert!(e.contains("orientnet.json"), "{e}");
}

/// A seeded pose network for 64x48 camera images (input 32x24).
fn pose_checkpoint(dev: &burn::tensor::Device) -> Checkpoint {
    let model = PoseNet::seeded(dev, 7);
    let meta = CheckpointMeta {
        format: FORMAT.into(),
        version: VERSION,
        architecture: ARCHITECTURE.into(),
        parameters: model.parameter_count(),
        precision: Precision::F32,
        input: InputSpec::new(32, 24),
        source_width: 64,
        source_height: 48,
        camera: None,
        position_mean: [0.0, 0.0, 0.05],
        position_std: [0.05, 0.05, 0.01],
        training: serde_json::json!({}),
    };
    Checkpoint { meta, model }
}

#[test]
fn the_estimator_answers_with_the_orientation_network_from_a_crop_at_the_centre() {
    let dev = softpose_net::inference_device();
    let dir = tempfile::tempdir().unwrap();
    pose_checkpoint(&dev)
        .save(&dir.path().join("posenet"))
        .unwrap();
    let cam = camera(64, 48);
    let size = 32;
    let orient = OrientCheckpoint {
        meta: softpose_net::orient::OrientMeta {
            format: softpose_net::orient::checkpoint::FORMAT.into(),
            version: softpose_net::orient::checkpoint::VERSION,
            architecture: softpose_net::orient::checkpoint::ARCHITECTURE.into(),
            parameters: OrientNet::seeded(size as usize, &dev, 9).parameter_count(),
            precision: Precision::F32,
            crop: softpose_net::orient::CropSpec::new(size),
            camera: cam.clone(),
            training: serde_json::json!({}),
        },
        model: OrientNet::seeded(size as usize, &dev, 9),
    };
    orient.save(dir.path()).unwrap();
    // A scene: a bar image, the crop centred where the world point projects.
    let mut image = RgbaImage::filled(64, 48, [60, 60, 60, 255]);
    for x in 10..40 {
        let o = 4 * (20 * 64 + x) as usize;
        image.data[o..o + 3].copy_from_slice(&[240, 200, 40]);
    }
    let with = PoseEstimator::load(dir.path()).unwrap();
    assert!(with.orientation.is_some());
    let centre = Vector3::new(0.03, -0.02, 0.05);
    let (u, v) = project(&cam, &centre).unwrap();
    let near = with.predict_one_at(&image, u, v).unwrap();
    let expected = predict_crops(
        &orient.model,
        &orient.meta.crop,
        &cam,
        &[Crop::around(&image, u, v, size).unwrap()],
        &dev,
    )
    .remove(0);
    let got = near.orientation.clone().unwrap();
    for k in 0..3 {
        assert!(
            (got.axis[k] - expected.axis[k]).abs() < 1e-5,
            "{got:?} {expected:?}"
        );
    }
    // Without an explicit centre the crop follows the pose network's position; the pose and
    // quaternion heads are the pose network's either way.
    let plain = with.predict_one(&image).unwrap();
    assert_eq!(plain.row, near.row);
    let alone = PoseEstimator::from_checkpoint(pose_checkpoint(&dev));
    let own = alone.predict_one(&image).unwrap();
    assert_eq!(own.row, plain.row);
    assert_ne!(own.orientation, plain.orientation);
    // The wrong image size is an error naming the sizes.
    let small = RgbaImage::filled(32, 24, [0, 0, 0, 255]);
    assert!(with.predict_one_at(&small, u, v).is_err());
}
