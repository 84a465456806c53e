use anyhow::Context as _;
use std::path::PathBuf;

use softpose_net::Precision;
use softpose_net::orient::OrientCheckpoint;
use softpose_net::orient::data::CropDataset;
use softpose_net::orient::train::{OrientEvent, OrientTrainConfig, evaluate_orient, train_orient};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Training set written by `softpose generate` (its dataset.json gives the camera).
    #[arg(long, required_unless_present = "evaluate")]
    pub data: Option<PathBuf>,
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
    /// Score this orientation checkpoint on --val (over all crops and per rest kind, at the
    /// validation shifts of --shift), write OUT/scores.json and train nothing.
    #[arg(long, value_name = "CHECKPOINT")]
    pub evaluate: Option<PathBuf>,
}

fn evaluate(args: &Args, path: &PathBuf) -> anyhow::Result<()> {
    let ck = OrientCheckpoint::load(path, &softpose_net::inference_device())?;
    let val = super::load_with_progress("loading validation set", |progress| {
        CropDataset::load(&args.val, ck.meta.crop.size, args.shift, progress)
    })?;
    if val.camera != ck.meta.camera {
        anyhow::bail!(
            "--val {} has another camera than the one {} was trained on; score it on images of \
             its camera",
            args.val.display(),
            path.display()
        );
    }
    let scores = evaluate_orient(&ck, &val, args.shift, args.beta, args.gamma);
    for s in &scores {
        let o = &s.summary;
        say!(
            "{:>8} ({:>4}): loss {:.4}  {}",
            s.kind,
            s.count,
            s.loss,
            super::orientation_scores(o)
        );
    }
    let _out = super::prepare_output(&args.out, args.force)?;
    let file = args.out.join("scores.json");
    let text = serde_json::json!({
        "checkpoint": path,
        "val": args.val,
        "shift": args.shift,
        "scores": scores,
    });
    std::fs::write(&file, serde_json::to_string_pretty(&text)? + "\n")
        .with_context(|| format!("cannot write {}", file.display()))?;
    say!("scores {}", file.display());
    Ok(())
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    if let Some(path) = &args.evaluate {
        return evaluate(args, path);
    }
    let data = args
        .data
        .as_ref()
        .expect("clap requires --data without --evaluate");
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
    let load = |dir: &PathBuf, what: &str| {
        super::load_with_progress(what, |progress| {
            CropDataset::load(dir, cfg.size, cfg.shift, progress)
        })
    };
    let train_set = load(data, "loading training set")?;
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
            super::step_bar(&mut bar, (epoch, cfg.epochs), (step, steps), running)
        }
        OrientEvent::Epoch(r) => {
            if let Some(b) = bar.take() {
                b.finish_and_clear();
            }
            say!(
                "epoch {:>2}: train loss {:.4}  val loss {:.4}  {}  {:.0} s{}",
                r.epoch,
                r.train_loss,
                r.val_loss,
                super::orientation_scores(&r.val),
                r.seconds,
                if r.best { "  [saved]" } else { "" }
            );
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
