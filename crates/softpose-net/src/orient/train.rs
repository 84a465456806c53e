//! Training the orientation network with Adam on the orientation heads' loss
//! ([`crate::loss::orientation_loss_per_sample`]): each step's crops shifted by a seeded random
//! offset (as far off as the pose network's position may put the crop at inference), a
//! validation pass per epoch at fixed offsets, a CSV log and the best epoch's checkpoint.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use rand::Rng;
use rand::seq::SliceRandom;
use serde::Serialize;
use softpose_core::rng;

use super::checkpoint::{ARCHITECTURE, FORMAT, OrientCheckpoint, OrientMeta, STEM, VERSION};
use super::crop::{Crop, CropSpec};
use super::data::{CropDataset, crop_tensor};
use super::model::OrientNet;
use super::predict_crops;
use crate::checkpoint::Precision;
use crate::data::orientation_labels;
use crate::eval::{OrientationSummary, Prediction, orientation_summary};
use crate::loss::{orientation_loss_of, orientation_loss_per_sample};
use crate::{Error, Result};

/// Every knob of [`train_orient`], with its default.
#[derive(Clone, Debug, Serialize)]
pub struct OrientTrainConfig {
    /// Passes over the training set (default 8).
    pub epochs: usize,
    /// Crops per step (default 32).
    pub batch: usize,
    /// Adam learning rate (default 2e-3).
    pub lr: f64,
    /// The learning rate at the end of a cosine decay over the run (default 5e-5; `None`:
    /// constant).
    pub lr_final: Option<f64>,
    /// Weight of the axis term `1 - <a_hat, a>` (default 1).
    pub beta: f64,
    /// Weight of the turn bins' cross-entropy (default 0.5).
    pub gamma: f64,
    /// Side of the crop in camera pixels, a multiple of 16 (default 64: the default can is at
    /// most 56 px long in the overhead camera).
    pub size: u32,
    /// Largest shift of a crop from the can's centre, per axis, in pixels (default 10: the pose
    /// network's position is 6 mm off on our scenes, 16 mm on Drake's, 2.2 mm a pixel).
    pub shift: u32,
    /// Seeds the initial weights, the order of every epoch and the shifts.
    pub seed: u64,
    /// Precision of the saved parameters.
    pub precision: Precision,
    /// Stop each epoch after this many steps (smoke tests).
    pub max_steps_per_epoch: Option<usize>,
}

impl Default for OrientTrainConfig {
    fn default() -> Self {
        OrientTrainConfig {
            epochs: 8,
            batch: 32,
            lr: 2e-3,
            lr_final: Some(5e-5),
            beta: 1.0,
            gamma: 0.5,
            size: 64,
            shift: 10,
            seed: 0,
            precision: Precision::F16,
            max_steps_per_epoch: None,
        }
    }
}

impl OrientTrainConfig {
    /// Checks the settings alone.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Training(m));
        if self.epochs == 0 || self.batch == 0 || self.epochs > 10_000 || self.batch > 4_096 {
            return bad(format!(
                "{} epochs of batch {}: both at least 1, at most 10,000 epochs and batches of 4,096",
                self.epochs, self.batch
            ));
        }
        if self.size == 0 || self.size > 512 || !self.size.is_multiple_of(16) {
            return bad(format!(
                "crop size {} must be a multiple of 16 in 16..=512",
                self.size
            ));
        }
        let lr_ok = |v: f64| v.is_finite() && v > 0.0;
        if !lr_ok(self.lr)
            || self.lr_final.is_some_and(|v| !lr_ok(v))
            || [self.beta, self.gamma]
                .iter()
                .any(|w| !w.is_finite() || *w < 0.0)
        {
            return bad(format!(
                "lr and lr_final must be positive, beta and gamma non-negative: lr {} lr_final \
                 {:?} beta {} gamma {}",
                self.lr, self.lr_final, self.beta, self.gamma
            ));
        }
        Ok(())
    }

    fn learning_rate(&self, done: f64) -> f64 {
        crate::train::cosine_rate(self.lr, self.lr_final, done)
    }
}

/// One epoch's log row.
#[derive(Clone, Debug, Serialize)]
pub struct OrientEpoch {
    /// Epoch, from 1.
    pub epoch: usize,
    /// Mean training loss of its steps.
    pub train_loss: f64,
    /// Mean validation loss (the training loss's terms at the validation shifts).
    pub val_loss: f64,
    /// The heads against the validation labels.
    pub val: OrientationSummary,
    /// Wall seconds (training, validation, saving).
    pub seconds: f64,
    /// Whether its validation loss was the lowest so far (its checkpoint was saved).
    pub best: bool,
}

/// Progress reported to [`train_orient`]'s callback.
pub enum OrientEvent<'a> {
    /// After every step: epoch, step, steps per epoch, running mean loss.
    Step(usize, usize, usize, f64),
    /// After each epoch.
    Epoch(&'a OrientEpoch),
}

/// Header of `orient_log.csv`.
pub const ORIENT_LOG_HEADER: &str = "epoch,train_loss,val_loss,val_rotation_error_rad,val_axis_error_rad,val_axis_line_error_rad,val_axis_within_0_5,val_turn_error_rad,val_turn_top3,val_turn_nll,val_turn_calibration_error,seconds,best";

/// The shift of validation crop `i`: fixed by `i` alone, so every run and epoch scores the
/// same crops.
fn validation_shift(i: usize, shift: u32) -> (i32, i32) {
    let mut r = rng::seeded(0x76616c, i as u64);
    let s = shift as i32;
    (r.random_range(-s..=s), r.random_range(-s..=s))
}

/// The validation crops at their fixed shifts.
fn validation_crops(val: &CropDataset, cfg: &OrientTrainConfig) -> Vec<Crop> {
    (0..val.len())
        .map(|i| {
            let (dx, dy) = validation_shift(i, cfg.shift.min(val.margin));
            val.shifted(i, dx, dy, cfg.size)
        })
        .collect()
}

/// The summary and mean loss of `model` on the validation crops.
fn validate(
    model: &OrientNet,
    spec: &CropSpec,
    val: &CropDataset,
    crops: &[Crop],
    cfg: &OrientTrainConfig,
    device: &burn::tensor::Device,
) -> (f64, OrientationSummary) {
    let preds = predict_crops(model, spec, &val.camera, crops, device);
    let mut loss = 0.0;
    let rows: Vec<Prediction> = preds
        .into_iter()
        .zip(&val.poses)
        .map(|(o, t)| {
            loss += orientation_loss_of(&o, t, cfg.beta, cfg.gamma);
            let c = t.translation();
            Prediction {
                row: [c.x as f32, c.y as f32, c.z as f32, 1.0, 0.0, 0.0, 0.0],
                orientation: Some(o),
            }
        })
        .collect();
    let summary = orientation_summary(&rows, &val.poses).unwrap_or_default();
    (loss / val.len().max(1) as f64, summary)
}

/// What [`train_orient`] wrote.
pub struct OrientReport {
    /// Every epoch's row.
    pub epochs: Vec<OrientEpoch>,
    /// The best epoch's checkpoint, `out/orientnet.json`.
    pub checkpoint: PathBuf,
    /// The log, `out/orient_log.csv`.
    pub log: PathBuf,
}

fn log_row(log: &mut std::fs::File, r: &OrientEpoch) -> std::io::Result<()> {
    let v = &r.val;
    writeln!(
        log,
        "{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.4},{:.6},{:.4},{:.6},{:.6},{:.1},{}",
        r.epoch,
        r.train_loss,
        r.val_loss,
        v.rotation,
        v.axis,
        v.axis_line,
        v.axis_within_0_5,
        v.turn,
        v.turn_top3,
        v.turn_nll,
        v.turn_calibration_error,
        r.seconds,
        r.best
    )?;
    log.flush()
}

/// Trains on `train`, validates on `val`, writes `out/orientnet.{json,bpk}` (best epoch) and
/// `out/orient_log.csv`.
pub fn train_orient(
    cfg: &OrientTrainConfig,
    train: &CropDataset,
    val: &CropDataset,
    out: &Path,
    mut on_event: impl FnMut(OrientEvent),
) -> Result<OrientReport> {
    cfg.validate()?;
    if train.margin < cfg.shift {
        return Err(Error::Training(format!(
            "the training crops have a margin of {} px, the shift asks for {}",
            train.margin, cfg.shift
        )));
    }
    if train.camera != val.camera {
        return Err(Error::Training(
            "the training and validation sets have different cameras; use one camera".into(),
        ));
    }
    let device = crate::training_device();
    let centres: Vec<Crop> = (0..train.len())
        .map(|i| train.shifted(i, 0, 0, cfg.size))
        .collect();
    let spec = CropSpec::new(cfg.size).with_statistics(&centres);
    drop(centres);
    let mut model = OrientNet::seeded(cfg.size as usize, &device, cfg.seed);
    let parameters = model.parameter_count();
    let mut optim = AdamConfig::new().init();
    let mut rng = rng::seeded(cfg.seed, 0x6f7269);
    std::fs::create_dir_all(out)
        .map_err(|e| Error::Training(format!("cannot create {}: {e}", out.display())))?;
    let log_path = out.join("orient_log.csv");
    let mut log = std::fs::File::create(&log_path)
        .map_err(|e| Error::Training(format!("cannot write {}: {e}", log_path.display())))?;
    writeln!(log, "{ORIENT_LOG_HEADER}").map_err(|e| Error::Training(e.to_string()))?;
    let val_crops = validation_crops(val, cfg);
    let steps = train
        .len()
        .div_ceil(cfg.batch)
        .min(cfg.max_steps_per_epoch.unwrap_or(usize::MAX));
    let mut order: Vec<usize> = (0..train.len()).collect();
    let (mut records, mut best_loss) = (Vec::new(), f64::INFINITY);
    let ckpt = out.join(STEM);
    let s = cfg.shift as i32;
    for epoch in 1..=cfg.epochs {
        let start = Instant::now();
        order.shuffle(&mut rng);
        let mut sum = 0.0;
        for (step, idx) in order.chunks(cfg.batch).take(steps).enumerate() {
            let crops: Vec<Crop> = idx
                .iter()
                .map(|&i| {
                    train.shifted(
                        i,
                        rng.random_range(-s..=s),
                        rng.random_range(-s..=s),
                        cfg.size,
                    )
                })
                .collect();
            let poses: Vec<_> = idx.iter().map(|&i| train.poses[i]).collect();
            let x = crop_tensor(&spec, &crops, &train.camera, &device);
            let (axis, turn) = orientation_labels(&poses, &device);
            let o = model.forward(x);
            let loss = orientation_loss_per_sample(&o, axis, turn, cfg.beta, cfg.gamma).mean();
            let value = loss.clone().into_scalar::<f32>() as f64;
            if !value.is_finite() {
                return Err(Error::Training(format!(
                    "loss became {value} at epoch {epoch} step {}; lower the learning rate",
                    step + 1
                )));
            }
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            let done = ((epoch - 1) * steps + step) as f64 / (cfg.epochs * steps).max(1) as f64;
            model = optim.step(cfg.learning_rate(done), model, grads);
            sum += value;
            on_event(OrientEvent::Step(
                epoch,
                step + 1,
                steps,
                sum / (step + 1) as f64,
            ));
        }
        let (val_loss, summary) = validate(&model, &spec, val, &val_crops, cfg, &device);
        let best = val_loss < best_loss;
        if best {
            best_loss = val_loss;
            let meta = OrientMeta {
                format: FORMAT.into(),
                version: VERSION,
                architecture: ARCHITECTURE.into(),
                parameters,
                precision: cfg.precision,
                crop: spec.clone(),
                camera: train.camera.clone(),
                training: serde_json::json!({
                    "config": cfg,
                    "train_data": train.dir,
                    "train_images": train.len(),
                    "val_data": val.dir,
                    "val_images": val.len(),
                    "best_epoch": epoch,
                    "val": summary,
                    "val_loss": val_loss,
                }),
            };
            OrientCheckpoint {
                meta,
                model: model.valid(),
            }
            .save(&ckpt)?;
        }
        let record = OrientEpoch {
            epoch,
            train_loss: sum / steps.max(1) as f64,
            val_loss,
            val: summary,
            seconds: start.elapsed().as_secs_f64(),
            best,
        };
        log_row(&mut log, &record).map_err(|e| Error::Training(e.to_string()))?;
        on_event(OrientEvent::Epoch(&record));
        records.push(record);
    }
    Ok(OrientReport {
        epochs: records,
        checkpoint: ckpt.with_extension("json"),
        log: log_path,
    })
}

/// How a can rests, by the tilt of its axis from the floor: on its side (under 0.3 rad),
/// upright (over 1.27 rad) or leaning.
pub fn rest_kind(pose: &softpose_core::Pose) -> &'static str {
    match pose.tilt() {
        t if t < 0.3 => "side",
        t if t > 1.27 => "upright",
        _ => "leaning",
    }
}

/// One row of [`evaluate_orient`]: the crops of one rest kind (or `"all"`).
#[derive(Clone, Debug, Serialize)]
pub struct OrientScore {
    /// `"all"`, or a [`rest_kind`].
    pub kind: String,
    /// Crops scored.
    pub count: usize,
    /// Mean loss at the given weights.
    pub loss: f64,
    /// The scores.
    pub summary: OrientationSummary,
}

/// Scores `checkpoint` on `val` at the validation shifts of `shift` pixels (as training
/// validates), over all crops and per rest kind.
pub fn evaluate_orient(
    checkpoint: &OrientCheckpoint,
    val: &CropDataset,
    shift: u32,
    beta: f64,
    gamma: f64,
) -> Vec<OrientScore> {
    let cfg = OrientTrainConfig {
        size: checkpoint.meta.crop.size,
        shift,
        beta,
        gamma,
        ..OrientTrainConfig::default()
    };
    let device = crate::inference_device();
    let mut out = Vec::new();
    for kind in ["all", "side", "upright", "leaning"] {
        let keep: Vec<usize> = (0..val.len())
            .filter(|&i| kind == "all" || rest_kind(&val.poses[i]) == kind)
            .collect();
        if keep.is_empty() {
            continue;
        }
        let part = CropDataset {
            dir: val.dir.clone(),
            crops: keep.iter().map(|&i| val.crops[i].clone()).collect(),
            poses: keep.iter().map(|&i| val.poses[i]).collect(),
            camera: val.camera.clone(),
            margin: val.margin,
        };
        // Each crop keeps the shift of its place in the whole set.
        let crops: Vec<Crop> = keep
            .iter()
            .map(|&i| {
                let (dx, dy) = validation_shift(i, shift.min(val.margin));
                val.shifted(i, dx, dy, cfg.size)
            })
            .collect();
        let (loss, summary) = validate(
            &checkpoint.model,
            &checkpoint.meta.crop,
            &part,
            &crops,
            &cfg,
            &device,
        );
        out.push(OrientScore {
            kind: kind.into(),
            count: keep.len(),
            loss,
            summary,
        });
    }
    out
}
