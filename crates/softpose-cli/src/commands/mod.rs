pub mod bop;
pub mod clutter;
pub mod compare;
pub mod demo;
pub mod estimate;
pub mod experiment;
pub mod generate;
pub mod refine;
pub mod render;
pub mod train;
pub mod train_orient;

use indicatif::{ProgressBar, ProgressStyle};

/// A progress bar on stderr (hidden when stderr is not a terminal).
pub fn progress(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} {per_sec} eta {eta} {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(what.to_owned());
    bar
}

/// Runs `load` with a progress bar labelled `what`; `load` reports (done, total).
pub fn load_with_progress<T, E>(
    what: &str,
    load: impl FnOnce(&mut dyn FnMut(usize, usize)) -> Result<T, E>,
) -> anyhow::Result<T>
where
    anyhow::Error: From<E>,
{
    let bar = progress(0, what);
    let loaded = load(&mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    Ok(loaded)
}

/// A training step on the epoch's progress bar, made at its first step.
pub fn step_bar(
    bar: &mut Option<ProgressBar>,
    (epoch, epochs): (usize, usize),
    (step, steps): (usize, usize),
    running_loss: f64,
) {
    let b = bar.get_or_insert_with(|| progress(steps as u64, &format!("epoch {epoch}/{epochs}")));
    b.set_position(step as u64);
    b.set_message(format!("loss {running_loss:.4}"));
}

/// A training error, with the fix for a diverged loss.
pub fn training_error(e: softpose_net::Error) -> anyhow::Error {
    match e {
        softpose_net::Error::Training(m) if m.contains("loss became") => {
            anyhow::anyhow!("{m}: try a smaller --lr")
        }
        e => e.into(),
    }
}

/// The orientation heads' scores on one line; the turn's only where some axis is within 0.5 rad.
pub fn orientation_scores(o: &softpose_net::eval::OrientationSummary) -> String {
    let turn = if o.axis_within_0_5 > 0.0 {
        format!("turn {:.3} rad  top-3 {:.0} %", o.turn, 100.0 * o.turn_top3)
    } else {
        "turn - (no axis within 0.5 rad)".into()
    };
    format!(
        "rotation {:.3} rad  axis {:.3} rad (as a line {:.3}; {:.0} % within 0.5)  {turn}  nll {:.2}  calibration error {:.3}",
        o.rotation,
        o.axis,
        o.axis_line,
        100.0 * o.axis_within_0_5,
        o.turn_nll,
        o.turn_calibration_error
    )
}

/// Creates `out` unless it holds files and `force` is not set.
/// The command's output folder, locked until the returned guard is dropped.
pub fn prepare_output(
    out: &std::path::Path,
    force: bool,
) -> anyhow::Result<softpose_core::dataset::OutputDir> {
    Ok(softpose_core::dataset::prepare_output_dir(out, force)?)
}

/// How every trial-running command (demo, experiment, compare) starts and refines.
#[derive(clap::Args, Debug, Clone)]
pub struct TrialArgs {
    /// Seeds the scenes, the random start yaws and the chains (training used seeds 1 and 2).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Warm-up iterations (step sizes adapt for mala and hmc; searched for the answer too).
    #[arg(long, default_value_t = 20)]
    pub warmup: usize,
    /// scored (the default: the silhouette's and the network's candidates at both ends and 12
    /// rolls, scored in one batched render, one distinct start per chain), network (the
    /// estimate, settled), network-position (its position at a uniform random yaw: the
    /// write-up's main test, with --roll fixed --coordinates planar) or perturbed (the truth
    /// moved 10 mm and turned 20 degrees in random directions: the full-mode test).
    #[arg(long, default_value = "scored")]
    pub init: String,
    /// Likelihood temperature: log p = -meanL1 / tau (the write-up's is 1); default 0.03 in
    /// lying coordinates, 0.01 in full.
    #[arg(long)]
    pub tau: Option<f64>,
    /// HMC leapfrog steps per iteration.
    #[arg(long, default_value_t = 4)]
    pub leapfrog: usize,
    /// Probability per iteration of a half-turn yaw jump (a Metropolis move mixed into every
    /// sampler; 0, the default, gives the plain kernels).
    #[arg(long, default_value_t = softpose_eval::refine::DEFAULT_JUMP)]
    pub jump: f64,
    /// Probability per iteration of a data-driven proposal: a draw from a mixture of Gaussians
    /// around the start search's best distinct candidates (up to 8) and the network's likeliest
    /// turns (with orientation heads), accepted with the proposal's density at both ends so the
    /// chains keep the same target; 0, the default, gives the plain kernels. Needs scored
    /// starts. In `compare` it applies to the samplers written NAME+data only.
    #[arg(long, default_value_t = softpose_eval::refine::DEFAULT_PROPOSALS)]
    pub proposals: f64,
    /// Chains per refinement, started spread evenly in yaw (two: half a turn apart).
    #[arg(long, default_value_t = softpose_eval::refine::DEFAULT_CHAINS)]
    pub chains: usize,
    /// Network checkpoint (NAME.json beside NAME.bpk; default: the one shipped in assets/posenet).
    #[arg(long)]
    pub checkpoint: Option<std::path::PathBuf>,
    /// What the chains move: lying (x, y, yaw, roll), planar (x, y, yaw at roll 0: the
    /// write-up's, for --roll fixed), full (translation and a rotation tangent: 6-DoF, for
    /// --poses full) or auto (per trial: lying when the best start lies on its side, else full;
    /// --tau is lying's, full runs at a third of it).
    #[arg(long, value_enum, default_value_t = softpose_eval::Coordinates::Lying)]
    pub coordinates: softpose_eval::Coordinates,
}

impl TrialArgs {
    pub fn coordinates(&self) -> softpose_eval::Coordinates {
        self.coordinates
    }

    pub fn tau(&self) -> f64 {
        self.tau
            .unwrap_or_else(|| softpose_eval::refine::default_tau(self.coordinates()))
    }

    pub fn init(&self) -> anyhow::Result<softpose_eval::InitMode> {
        Ok(softpose_eval::InitMode::parse(&self.init)?)
    }

    /// The refinement settings these flags give with `steps`, validated before anything is
    /// written.
    pub fn settings(
        &self,
        sampler: softpose_eval::SamplerKind,
        steps: usize,
    ) -> anyhow::Result<softpose_eval::RefineSettings> {
        let s = softpose_eval::RefineSettings {
            sampler,
            warmup: self.warmup,
            steps,
            chains: self.chains,
            tau: self.tau(),
            leapfrog: self.leapfrog,
            jump: self.jump,
            proposals: self.proposals,
            coordinates: self.coordinates(),
        };
        use anyhow::Context as _;
        s.validate().context(
            "check --steps, --warmup, --chains, --leapfrog, --tau, --jump and --proposals",
        )?;
        Ok(s)
    }
}
