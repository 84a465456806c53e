use anyhow::Context as _;
use std::path::PathBuf;
use std::sync::Arc;

use softpose_eval::Workbench;
use softpose_eval::compare::{self, Budget, CompareConfig, Variant};
use softpose_render::Gpu;

use crate::{Context, SceneArgs};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Comma-separated samplers; NAME+data mixes in the data-driven proposals at --proposals
    /// (e.g. mala,mala+data to compare with and without).
    #[arg(long, default_value = "mh,mala,hmc")]
    pub samplers: String,
    #[arg(long, default_value_t = 10)]
    pub trials: usize,
    /// Per run: forward-render equivalents (e.g. 400; a gradient evaluation counts at its
    /// measured cost) or wall time in seconds (e.g. 8s).
    #[arg(long, default_value = "400")]
    pub budget: String,
    #[arg(long, default_value = "softpose-compare")]
    pub out: PathBuf,
    #[arg(long)]
    pub force: bool,
    /// Which scenes are trials: any (scene i is trial i), or the first --trials scenes whose can
    /// rests on its side, upright (either end) or leaning on a wall (with --poses full).
    #[arg(long, value_enum, default_value_t = softpose_eval::experiment::RestFilter::Any)]
    pub rest: softpose_eval::experiment::RestFilter,
    #[command(flatten)]
    pub trial: super::TrialArgs,
    #[command(flatten)]
    pub scene: SceneArgs,
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    let samplers = Variant::parse_list(&a.samplers)?;
    let cfg = CompareConfig {
        trials: a.trials,
        budget: Budget::parse(&a.budget).context("--budget")?,
        seed: a.trial.seed,
        init: a.trial.init()?,
        rest: a.rest,
        // The budget ends a run; this only caps it.
        refine: a.trial.settings(samplers[0].sampler, 100_000)?,
        samplers,
    };
    if cfg.trials == 0 {
        anyhow::bail!("--trials must be at least 1");
    }
    let ctx = Context::new(&a.scene)?;
    let estimator = super::estimate::load_estimator(a.trial.checkpoint.as_ref())?;
    let _out = super::prepare_output(&a.out, a.force)?;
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
        "{}\n{}\n{}\nCost model: forward render {:.2} ms, loss + gradient {:.2} ms: a gradient counts as {:.2} renders.\n",
        compare::table(&cfg, &result.runs),
        compare::time_to_reference(&cfg, &result.rows, &result.runs),
        compare::time_to_mode(&cfg, &result.runs),
        c.forward_seconds * 1e3,
        c.gradient_seconds * 1e3,
        c.gradient_cost
    );
    say!("{table}");
    std::fs::write(a.out.join("summary.md"), &table)?;
    compare::write_csv(&a.out.join("traces.csv"), &result.rows)?;
    std::fs::write(
        a.out.join("runs.json"),
        serde_json::to_string_pretty(
            &serde_json::json!({ "config": cfg, "cost": c, "runs": result.runs }),
        )?,
    )?;
    compare::plot(&a.out.join("convergence.png"), &cfg, &result.rows)?;
    say!(
        "wrote {0}/summary.md, traces.csv, runs.json and convergence.png",
        a.out.display()
    );
    Ok(())
}
