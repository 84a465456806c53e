//! Training with Adam on loss (2): seeded initialisation and shuffling, a validation pass per
//! epoch, a CSV log, and the checkpoint of the epoch with the lowest validation loss.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::Device;
use rand::seq::SliceRandom;
use serde::Serialize;
use softpose_core::{RgbaImage, rng};

use crate::checkpoint::{ARCHITECTURE, Checkpoint, CheckpointMeta, FORMAT, Precision, VERSION};
use crate::data::{PoseDataset, input_tensor, label_tensors, orientation_labels};
use crate::eval::{EvalSummary, evaluate};
use crate::input::InputSpec;
use crate::loss::{LossWeights, orientation_loss_per_sample, pose_loss};
use crate::model::PoseNet;
use crate::{Error, Result};

/// Every training knob, with the write-up's defaults where it gives them.
#[derive(Clone, Debug, Serialize)]
pub struct TrainConfig {
    /// Passes over the training set (write-up: 10).
    pub epochs: usize,
    /// Images per step (write-up: 10).
    pub batch: usize,
    /// Adam learning rate (default 1e-3, PyTorch's Adam default the write-up used).
    pub lr: f64,
    /// Weight of the quaternion term of loss (2) (default 0.1: the position term is in metres).
    pub alpha: f64,
    /// Weight of the orientation heads' axis term `1 - <a_hat, a>` (default 0.1, as alpha).
    pub beta: f64,
    /// Weight of the turn bins' cross-entropy (default 0.02: ln 24 = 3.2 at the start, so the
    /// term begins near the others' size).
    pub gamma: f64,
    /// Network input size; the camera image is box-filtered down to it by an integer factor
    /// (default 80x60, a quarter of the 320x240 camera).
    pub width: u32,
    /// Network input height (default 60); see `width`.
    pub height: u32,
    /// Seeds parameter initialisation and the shuffling of every epoch.
    pub seed: u64,
    /// Precision of the saved parameters (training is always f32).
    pub precision: Precision,
    /// Stop each epoch after this many steps (for smoke tests); `None` = whole epochs.
    pub max_steps_per_epoch: Option<usize>,
    /// If set, the learning rate falls from `lr` to this along a cosine over the whole run
    /// (default: constant `lr`, as in the write-up).
    pub lr_final: Option<f64>,
    /// Start from this checkpoint's parameters and normalisation instead of a fresh network
    /// (fine-tuning); its input size must match.
    pub init: Option<std::path::PathBuf>,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            epochs: 10,
            batch: 10,
            lr: 1e-3,
            alpha: 0.1,
            beta: 0.1,
            gamma: 0.02,
            width: 80,
            height: 60,
            seed: 0,
            precision: Precision::F16,
            max_steps_per_epoch: None,
            lr_final: None,
            init: None,
        }
    }
}

impl TrainConfig {
    /// The loss's weights.
    pub fn weights(&self) -> LossWeights {
        LossWeights {
            alpha: self.alpha,
            beta: self.beta,
            gamma: self.gamma,
        }
    }

    /// Checks the settings alone (before any data is read or file written).
    pub fn validate(&self) -> Result<()> {
        if self.epochs == 0 || self.batch == 0 {
            return Err(Error::Training(
                "epochs and batch must be at least 1".into(),
            ));
        }
        if self.epochs > 10_000 || self.batch > 4_096 {
            return Err(Error::Training(format!(
                "{} epochs of batch {}: at most 10,000 epochs and batches of 4,096",
                self.epochs, self.batch
            )));
        }
        let lr_ok = |v: f64| v.is_finite() && v > 0.0;
        if !lr_ok(self.lr)
            || [self.alpha, self.beta, self.gamma]
                .iter()
                .any(|w| !w.is_finite() || *w < 0.0)
            || self.lr_final.is_some_and(|v| !lr_ok(v))
        {
            return Err(Error::Training(format!(
                "lr and lr_final must be positive and alpha, beta and gamma non-negative, got \
                 lr {} lr_final {:?} alpha {} beta {} gamma {}",
                self.lr, self.lr_final, self.alpha, self.beta, self.gamma
            )));
        }
        Ok(())
    }
}

/// One row of the training log.
#[derive(Clone, Debug, Serialize)]
pub struct EpochRecord {
    /// Epoch number, from 1.
    pub epoch: usize,
    /// Mean training loss (2) over the epoch's steps.
    pub train_loss: f64,
    /// Validation scores after the epoch.
    pub val: EvalSummary,
    /// Wall time of the epoch in seconds (training, validation and any checkpoint save).
    pub seconds: f64,
    /// Whether its validation loss was the lowest so far (its checkpoint was saved).
    pub best: bool,
}

/// Progress reported to [`train`]'s callback.
pub enum TrainEvent<'a> {
    /// After every training step.
    Step {
        /// Epoch, from 1.
        epoch: usize,
        /// Step within the epoch, from 1.
        step: usize,
        /// Steps per epoch.
        steps: usize,
        /// Mean training loss of the epoch's steps so far.
        running_loss: f64,
    },
    /// After each epoch's validation (and checkpoint, when it is the best).
    Epoch(&'a EpochRecord),
}

/// What [`train`] did and wrote.
pub struct TrainReport {
    /// Every epoch's log row, in order.
    pub epochs: Vec<EpochRecord>,
    /// The best epoch's checkpoint, `out/posenet.json` (with `posenet.bpk` beside it).
    pub checkpoint: PathBuf,
    /// The training log, `out/train_log.csv`.
    pub log: PathBuf,
}

/// Header row of `train_log.csv`, one column per [`EpochRecord`] value (errors in metres and
/// radians).
/// The last five are the orientation heads' (empty for a network without them): the rotation
/// error of axis and best turn, the axis error, the turn error where the axis is within 0.5 rad,
/// the true bin's mean negative log-probability and the calibration error.
pub const LOG_HEADER: &str = "epoch,train_loss,val_loss,val_position_error_m,val_rotation_error_rad,val_yaw_error_rad,val_yaw_error_symmetric_rad,seconds,best,val_orientation_rotation_error_rad,val_axis_error_rad,val_turn_error_rad,val_turn_nll,val_turn_calibration_error";

/// The checkpoint `--init` names, checked against the training size.
/// What every step of an epoch reads.
struct EpochContext<'a> {
    cfg: &'a TrainConfig,
    train: &'a PoseDataset,
    spec: &'a InputSpec,
    stats: ([f32; 3], [f32; 3]),
    device: &'a Device,
}

/// One epoch of Adam steps over `batches` (indices into the training set); returns the model
/// and the sum of the steps' losses. A loss that is not finite stops training with an error.
fn train_epoch<'b>(
    mut model: PoseNet,
    optim: &mut ModuleOptimizer,
    batches: impl Iterator<Item = &'b [usize]>,
    epoch: usize,
    steps: usize,
    ctx: &EpochContext,
    on_event: &mut impl FnMut(TrainEvent),
) -> Result<(PoseNet, f64)> {
    let (cfg, train) = (ctx.cfg, ctx.train);
    let mut sum = 0.0;
    for (step, idx) in batches.enumerate() {
        let images: Vec<&RgbaImage> = idx.iter().map(|&i| &train.images[i]).collect();
        let poses: Vec<_> = idx.iter().map(|&i| train.poses[i]).collect();
        let x = input_tensor(ctx.spec, &images, ctx.device);
        let (p, q) = label_tensors(&poses, ctx.device);
        let output = model.forward(x, &ctx.stats.0, &ctx.stats.1);
        let mut loss = pose_loss(&output, p, q, cfg.alpha);
        if let Some(o) = &output.orientation {
            let (axis, turn) = orientation_labels(&poses, ctx.device);
            loss = loss + orientation_loss_per_sample(o, axis, turn, cfg.beta, cfg.gamma).mean();
        }
        let value = loss.clone().into_scalar::<f32>() as f64;
        if !value.is_finite() {
            return Err(Error::Training(format!(
                "loss became {value} at epoch {epoch} step {}; lower the learning rate",
                step + 1
            )));
        }
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(learning_rate(cfg, epoch, step, steps), model, grads);
        sum += value;
        on_event(TrainEvent::Step {
            epoch,
            step: step + 1,
            steps,
            running_loss: sum / (step + 1) as f64,
        });
    }
    Ok((model, sum))
}

/// `out` created and its `train_log.csv` opened with the header written.
fn open_log(out: &Path) -> Result<(std::fs::File, PathBuf)> {
    std::fs::create_dir_all(out)
        .map_err(|e| Error::Training(format!("cannot create {}: {e}", out.display())))?;
    let log_path = out.join("train_log.csv");
    let mut log = std::fs::File::create(&log_path)
        .map_err(|e| Error::Training(format!("cannot write {}: {e}", log_path.display())))?;
    writeln!(log, "{LOG_HEADER}").map_err(|e| Error::Training(e.to_string()))?;
    Ok((log, log_path))
}

/// The checkpoint description of a network trained on `train` with `spec` and the position
/// statistics `stats` (mean, std); `training` is left null for the caller.
fn checkpoint_meta(
    cfg: &TrainConfig,
    spec: &InputSpec,
    train: &PoseDataset,
    stats: ([f32; 3], [f32; 3]),
    parameters: usize,
) -> CheckpointMeta {
    CheckpointMeta {
        format: FORMAT.into(),
        version: VERSION,
        architecture: ARCHITECTURE.into(),
        parameters,
        precision: cfg.precision,
        input: spec.clone(),
        source_width: train.source_size.0,
        source_height: train.source_size.1,
        camera: train.camera.clone(),
        position_mean: stats.0,
        position_std: stats.1,
        training: serde_json::Value::Null,
    }
}

fn initial_checkpoint(cfg: &TrainConfig, device: &Device) -> Result<Option<Checkpoint>> {
    let Some(p) = &cfg.init else {
        return Ok(None);
    };
    let ck = Checkpoint::load(p, device)?;
    let (w, h) = (ck.meta.input.width, ck.meta.input.height);
    if (w, h) != (cfg.width, cfg.height) {
        return Err(Error::Training(format!(
            "{} takes {w}x{h} input, training asked for {}x{}; train at {w}x{h}",
            p.display(),
            cfg.width,
            cfg.height,
        )));
    }
    Ok(Some(ck))
}

/// The learning rate at `step` (0-based) of `epoch` (1-based): constant, or cosine from `lr` to
/// `lr_final` over the whole run.
fn learning_rate(cfg: &TrainConfig, epoch: usize, step: usize, steps: usize) -> f64 {
    let done = ((epoch - 1) * steps + step) as f64 / (cfg.epochs * steps).max(1) as f64;
    cosine_rate(cfg.lr, cfg.lr_final, done)
}

/// `start` throughout, or cosine from `start` to `end` as `done` goes from 0 to 1.
pub(crate) fn cosine_rate(start: f64, end: Option<f64>, done: f64) -> f64 {
    match end {
        None => start,
        Some(end) => end + 0.5 * (start - end) * (1.0 + (std::f64::consts::PI * done).cos()),
    }
}

/// One epoch's row of `train_log.csv` (see `LOG_HEADER`), flushed.
fn log_row(log: &mut std::fs::File, r: &EpochRecord) -> std::io::Result<()> {
    let m = &r.val.mean;
    let o = r.val.orientation.map_or(",,,,".to_string(), |o| {
        format!(
            "{:.6},{:.6},{:.6},{:.6},{:.6}",
            o.rotation, o.axis, o.turn, o.turn_nll, o.turn_calibration_error
        )
    });
    writeln!(
        log,
        "{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.1},{},{o}",
        r.epoch,
        r.train_loss,
        r.val.loss,
        m.position,
        m.rotation,
        m.yaw,
        m.yaw_symmetric,
        r.seconds,
        r.best
    )?;
    log.flush()
}

/// Trains on `train`, validates on `val` and writes `out/posenet.{json,bpk}` (best epoch) and
/// `out/train_log.csv`.
pub fn train(
    cfg: &TrainConfig,
    train: &PoseDataset,
    val: &PoseDataset,
    out: &Path,
    mut on_event: impl FnMut(TrainEvent),
) -> Result<TrainReport> {
    cfg.validate()?;
    if train.source_size != val.source_size {
        return Err(Error::Training(format!(
            "training images are {}x{}, validation images {}x{}; use one camera",
            train.source_size.0, train.source_size.1, val.source_size.0, val.source_size.1
        )));
    }
    let device = crate::training_device();
    let start_from = initial_checkpoint(cfg, &device)?;
    let (spec, (position_mean, position_std)) = match &start_from {
        Some(ck) => (
            ck.meta.input.clone(),
            (ck.meta.position_mean, ck.meta.position_std),
        ),
        None => (
            InputSpec::new(cfg.width, cfg.height).with_statistics(&train.images),
            train.position_statistics(),
        ),
    };
    // A checkpoint from before the orientation heads gets fresh ones.
    let mut model = match start_from {
        Some(ck) => ck.model.train().with_orientation_heads(&device, cfg.seed),
        None => PoseNet::seeded(&device, cfg.seed),
    };
    let mut optim = AdamConfig::new().init();
    let mut rng = rng::seeded(cfg.seed, 0x74_7261_696e);

    let (mut log, log_path) = open_log(out)?;
    let meta_for = |epoch: usize, val_summary: &EvalSummary, parameters: usize| {
        let mut m = checkpoint_meta(cfg, &spec, train, (position_mean, position_std), parameters);
        m.training = serde_json::json!({
            "config": cfg,
            "train_data": train.dir,
            "train_images": train.len(),
            "val_data": val.dir,
            "val_images": val.len(),
            "best_epoch": epoch,
            "val": val_summary,
        });
        m
    };

    let val_images: Vec<&RgbaImage> = val.images.iter().collect();
    let mut order: Vec<usize> = (0..train.len()).collect();
    let steps =
        (train.len().div_ceil(cfg.batch)).min(cfg.max_steps_per_epoch.unwrap_or(usize::MAX));
    let mut records = Vec::new();
    let mut best_loss = f64::INFINITY;
    let ckpt_path = out.join("posenet");
    for epoch in 1..=cfg.epochs {
        let start = Instant::now();
        order.shuffle(&mut rng);
        let batches = order.chunks(cfg.batch).take(steps);
        let ctx = EpochContext {
            cfg,
            train,
            spec: &spec,
            stats: (position_mean, position_std),
            device: &device,
        };
        let (trained, sum) = train_epoch(
            model,
            &mut optim,
            batches,
            epoch,
            steps,
            &ctx,
            &mut on_event,
        )?;
        model = trained;
        let parameters = model.parameter_count();
        let val_summary = evaluate(
            &model.valid(),
            &meta_for(epoch, &EvalSummary::default(), parameters),
            &val_images,
            &val.poses,
            &cfg.weights(),
            &device,
        )?;
        let best = val_summary.loss < best_loss;
        if best {
            best_loss = val_summary.loss;
            let meta = meta_for(epoch, &val_summary, parameters);
            let model = model.valid();
            Checkpoint { meta, model }.save(&ckpt_path)?;
        }
        let record = EpochRecord {
            epoch,
            train_loss: sum / steps as f64,
            val: val_summary,
            seconds: start.elapsed().as_secs_f64(),
            best,
        };
        log_row(&mut log, &record).map_err(|e| Error::Training(e.to_string()))?;
        on_event(TrainEvent::Epoch(&record));
        records.push(record);
    }
    Ok(TrainReport {
        epochs: records,
        checkpoint: ckpt_path.with_extension("json"),
        log: log_path,
    })
}
