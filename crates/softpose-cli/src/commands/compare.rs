use std::path::PathBuf;
use std::sync::Arc;

use softpose_eval::compare::{self, Budget, CompareConfig};
use softpose_eval::{InitMode, SamplerKind, Workbench};
use softpose_render::Gpu;

use crate::{Context, SceneArgs};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Comma-separated samplers.
    #[arg(long, default_value = "mh,mala,hmc")]
    pub samplers: String,
    #[arg(long, default_value_t = 10)]
    pub trials: usize,
    /// Per run: forward-render equivalents (e.g. 400; a gradient evaluation counts at its
    /// measured cost) or wall time in seconds (e.g. 8s).
    #[arg(long, default_value = "400")]
    pub budget: String,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Step-size adaptation iterations (inside the budget).
    #[arg(long, default_value_t = 20)]
    pub warmup: usize,
    #[arg(long, default_value = "network-position")]
    pub init: String,
    /// Likelihood temperature: log p = -meanL1 / tau (the write-up's is 1).
    #[arg(long, default_value_t = softpose_eval::refine::DEFAULT_TAU)]
    pub tau: f64,
    #[arg(long, default_value_t = 4)]
    pub leapfrog: usize,
    /// Probability per iteration of a half-turn yaw jump (a Metropolis move mixed into every
    /// sampler; 0 gives the plain kernels, the write-up's MH among them).
    #[arg(long, default_value_t = softpose_eval::refine::DEFAULT_JUMP)]
    pub jump: f64,
    /// Chains per refinement, started spread evenly in yaw (two: half a turn apart).
    #[arg(long, default_value_t = softpose_eval::refine::DEFAULT_CHAINS)]
    pub chains: usize,
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    #[arg(long, default_value = "softpose-compare")]
    pub out: PathBuf,
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub scene: SceneArgs,
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    let cfg = CompareConfig {
        samplers: SamplerKind::parse_list(&a.samplers)?,
        trials: a.trials,
        budget: Budget::parse(&a.budget)?,
        seed: a.seed,
        warmup: a.warmup,
        tau: a.tau,
        leapfrog: a.leapfrog,
        jump: a.jump,
        chains: a.chains,
        init: InitMode::parse(&a.init)?,
        max_steps: 100_000,
    };
    if !(cfg.tau.is_finite() && cfg.tau > 0.0) || cfg.leapfrog == 0 || cfg.trials == 0 {
        anyhow::bail!("--tau must be positive, --leapfrog and --trials at least 1");
    }
    let ctx = Context::new(&a.scene)?;
    let estimator = super::estimate::load_estimator(a.checkpoint.as_ref())?;
    super::prepare_output(&a.out, a.force)?;
    let mut bench = Workbench::new(&ctx.config, &ctx.mesh, Arc::new(Gpu::new()?), estimator)?;
    let bar = super::progress((cfg.trials * cfg.samplers.len()) as u64, "runs");
    let result = compare::run(&cfg, &mut bench, |r| {
        bar.inc(1);
        bar.set_message(format!(
            "trial {} {}: yaw error {:.3} rad",
            r.trial,
            r.sampler.name(),
            r.last.yaw
        ));
    })?;
    bar.finish_and_clear();
    let c = result.cost;
    let table = format!(
        "{}\n{}\nCost model: forward render {:.2} ms, loss + gradient {:.2} ms: a gradient counts as {:.2} renders.\n",
        compare::table(&cfg, &result.runs),
        compare::time_to_reference(&cfg, &result.rows, &result.runs),
        c.forward_seconds * 1e3,
        c.gradient_seconds * 1e3,
        c.gradient_cost
    );
    println!("{table}");
    std::fs::write(a.out.join("summary.md"), &table)?;
    compare::write_csv(&a.out.join("traces.csv"), &result.rows)?;
    std::fs::write(
        a.out.join("runs.json"),
        serde_json::to_string_pretty(
            &serde_json::json!({ "config": cfg, "cost": c, "runs": result.runs }),
        )?,
    )?;
    compare::plot(&a.out.join("convergence.png"), &cfg, &result.rows)?;
    println!(
        "wrote {0}/summary.md, traces.csv, runs.json and convergence.png",
        a.out.display()
    );
    Ok(())
}
