use anyhow::Context as _;
use std::path::PathBuf;

use softpose_net::Precision;
use softpose_net::orient::data::CropDataset;
use softpose_net::orient::train::{OrientEvent, OrientTrainConfig, train_orient};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Training set written by `softpose generate` (its dataset.json gives the camera).
    #[arg(long)]
    pub data: PathBuf,
    /// Validation set (another seed); per-epoch scores and the checkpoint choice use it.
    #[arg(long)]
    pub val: PathBuf,
    #[arg(long, default_value_t = 8)]
    pub epochs: usize,
    #[arg(long, default_value_t = 32)]
    pub batch: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 2e-3)]
    pub lr: f64,
    /// The learning rate at the end of the cosine decay; 0 keeps --lr constant.
    #[arg(long, default_value_t = 5e-5)]
    pub lr_final: f64,
    /// Weight of the axis term (1 - cosine of the axis error).
    #[arg(long, default_value_t = 1.0)]
    pub beta: f64,
    /// Weight of the turn bins' cross-entropy.
    #[arg(long, default_value_t = 0.5)]
    pub gamma: f64,
    /// Side of the crop in camera pixels (a multiple of 16).
    #[arg(long, default_value_t = 64)]
    pub size: u32,
    /// Largest shift of a training crop from the can's centre, per axis, in pixels.
    #[arg(long, default_value_t = 10)]
    pub shift: u32,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Store the parameters in full precision (default: half).
    #[arg(long)]
    pub f32: bool,
    /// Stop each epoch after this many steps (quick trials).
    #[arg(long)]
    pub max_steps: Option<usize>,
    /// Output folder: orientnet.json + orientnet.bpk (best epoch) and orient_log.csv. Copy the
    /// two orientnet files beside a posenet.json to have that network use them.
    #[arg(long)]
    pub out: PathBuf,
    /// Overwrite a non-empty output folder.
    #[arg(long)]
    pub force: bool,
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    let cfg = OrientTrainConfig {
        epochs: args.epochs,
        batch: args.batch,
        lr: args.lr,
        lr_final: (args.lr_final > 0.0).then_some(args.lr_final),
        beta: args.beta,
        gamma: args.gamma,
        size: args.size,
        shift: args.shift,
        seed: args.seed,
        precision: if args.f32 {
            Precision::F32
        } else {
            Precision::F16
        },
        max_steps_per_epoch: args.max_steps,
    };
    cfg.validate().context(
        "check --epochs, --batch, --lr, --lr-final, --beta, --gamma, --size and --shift",
    )?;
    let _out = super::prepare_output(&args.out, args.force)?;
    let load = |dir: &PathBuf, what: &str| -> anyhow::Result<CropDataset> {
        let bar = super::progress(0, what);
        let ds = CropDataset::load(dir, cfg.size, cfg.shift, |done, total| {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        })?;
        bar.finish_and_clear();
        Ok(ds)
    };
    let train_set = load(&args.data, "loading training set")?;
    let val_set = load(&args.val, "loading validation set")?;
    eprintln!(
        "training the orientation network on {} crops, validating on {} ({} px crops, shifts up \
         to {} px, backend {})",
        train_set.len(),
        val_set.len(),
        cfg.size,
        cfg.shift,
        softpose_net::BACKEND
    );
    let mut bar = None;
    let report = train_orient(&cfg, &train_set, &val_set, &args.out, |event| match event {
        OrientEvent::Step(epoch, step, steps, running) => {
            let b = bar.get_or_insert_with(|| {
                super::progress(steps as u64, &format!("epoch {epoch}/{}", cfg.epochs))
            });
            b.set_position(step as u64);
            b.set_message(format!("loss {running:.4}"));
        }
        OrientEvent::Epoch(r) => {
            if let Some(b) = bar.take() {
                b.finish_and_clear();
            }
            let o = &r.val;
            say!(
                "epoch {:>2}: train loss {:.4}  val loss {:.4}  rotation {:.3} rad  axis {:.3} rad (as a line {:.3}; {:.0} % within 0.5)  turn {:.3} rad  top-3 {:.0} %  nll {:.2}  calibration error {:.3}  {:.0} s{}",
                r.epoch,
                r.train_loss,
                r.val_loss,
                o.rotation,
                o.axis,
                o.axis_line,
                100.0 * o.axis_within_0_5,
                o.turn,
                100.0 * o.turn_top3,
                o.turn_nll,
                o.turn_calibration_error,
                r.seconds,
                if r.best { "  [saved]" } else { "" }
            );
        }
    })
    .map_err(|e| match e {
        softpose_net::Error::Training(m) if m.contains("loss became") => {
            anyhow::anyhow!("{m}: try a smaller --lr")
        }
        e => e.into(),
    })?;
    say!(
        "checkpoint {}; log {}",
        report.checkpoint.display(),
        report.log.display()
    );
    Ok(())
}
