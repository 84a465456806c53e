use anyhow::Context as _;
use std::path::PathBuf;

use softpose_net::Precision;
use softpose_net::data::PoseDataset;
use softpose_net::train::{TrainConfig, TrainEvent};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Training set written by `softpose generate`.
    #[arg(long)]
    pub data: PathBuf,
    /// Validation set (a different seed); per-epoch errors and checkpoint choice use it.
    #[arg(long)]
    pub val: PathBuf,
    #[arg(long, default_value_t = 10)]
    pub epochs: usize,
    #[arg(long, default_value_t = 10)]
    pub batch: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Weight of the quaternion term of the loss.
    #[arg(long, default_value_t = 0.1)]
    pub alpha: f64,
    /// Weight of the orientation heads' axis term (1 - cosine of the axis error).
    #[arg(long, default_value_t = 0.1)]
    pub beta: f64,
    /// Weight of the turn bins' cross-entropy.
    #[arg(long, default_value_t = 0.02)]
    pub gamma: f64,
    /// Network input WIDTHxHEIGHT; camera images are box-filtered down to it by an integer factor.
    #[arg(long, default_value = "80x60")]
    pub size: String,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Store the parameters in full precision (default: half, which halves the file).
    #[arg(long)]
    pub f32: bool,
    /// Cosine-decay the learning rate to this over the run (default: constant).
    #[arg(long)]
    pub lr_final: Option<f64>,
    /// Fine-tune: start from this checkpoint (NAME.json) instead of a fresh network.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Stop each epoch after this many steps (quick trials).
    #[arg(long)]
    pub max_steps: Option<usize>,
    /// Output folder: posenet.json + posenet.bpk (best epoch) and train_log.csv.
    #[arg(long)]
    pub out: PathBuf,
    /// Overwrite a non-empty output folder.
    #[arg(long)]
    pub force: bool,
}

pub fn parse_size(s: &str) -> anyhow::Result<(u32, u32)> {
    let parse = || -> Option<(u32, u32)> {
        let (w, h) = s.split_once(['x', 'X'])?;
        Some((w.trim().parse().ok()?, h.trim().parse().ok()?))
    };
    match parse() {
        Some((w, h)) if w > 0 && h > 0 && w <= 1024 && h <= 1024 => Ok((w, h)),
        _ => {
            anyhow::bail!("--size must look like 80x60 (width x height, 1..=1024 each), got {s:?}")
        }
    }
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    let (width, height) = parse_size(&args.size)?;
    let cfg = TrainConfig {
        epochs: args.epochs,
        batch: args.batch,
        lr: args.lr,
        alpha: args.alpha,
        beta: args.beta,
        gamma: args.gamma,
        width,
        height,
        seed: args.seed,
        precision: if args.f32 {
            Precision::F32
        } else {
            Precision::F16
        },
        max_steps_per_epoch: args.max_steps,
        lr_final: args.lr_final,
        init: args.init.clone(),
    };
    cfg.validate()
        .context("check --epochs, --batch, --lr, --lr-final, --alpha, --beta and --gamma")?;
    let _out = super::prepare_output(&args.out, args.force)?;
    let load = |dir: &PathBuf, what: &str| {
        super::load_with_progress(what, |progress| {
            PoseDataset::load(dir, width, height, progress)
        })
    };
    let train_set = load(&args.data, "loading training set")?;
    let val_set = load(&args.val, "loading validation set")?;
    eprintln!(
        "training on {} images, validating on {} ({}x{} -> {width}x{height}, backend {})",
        train_set.len(),
        val_set.len(),
        train_set.source_size.0,
        train_set.source_size.1,
        softpose_net::BACKEND
    );
    let mut bar = None;
    let report = softpose_net::train(&cfg, &train_set, &val_set, &args.out, |event| match event {
        TrainEvent::Step {
            epoch,
            step,
            steps,
            running_loss,
        } => {
            super::step_bar(&mut bar, (epoch, cfg.epochs), (step, steps), running_loss)
        }
        TrainEvent::Epoch(r) => {
            if let Some(b) = bar.take() {
                b.finish_and_clear();
            }
            say!(
                "epoch {:>2}: train loss {}  val loss {:.4}  position {:.4} m  rotation {:.3} rad  yaw {:.3} rad (mod pi {:.3})  {:.0} s{}",
                r.epoch,
                if r.train_loss.is_finite() {
                    format!("{:.4}", r.train_loss)
                } else {
                    "- (no steps)".into()
                },
                r.val.loss,
                r.val.mean.position,
                r.val.mean.rotation,
                r.val.mean.yaw,
                r.val.mean.yaw_symmetric,
                r.seconds,
                if r.best { "  [saved]" } else { "" }
            );
            if let Some(o) = &r.val.orientation {
                say!(
                    "          axis and turn heads: {}",
                    super::orientation_scores(o)
                );
            }
        }
    })
    .map_err(super::training_error)?;
    say!(
        "checkpoint {}; log {}",
        report.checkpoint.display(),
        report.log.display()
    );
    Ok(())
}
