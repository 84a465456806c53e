use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde_json::json;
use softpose_core::RgbaImage;
use softpose_core::metrics::PoseErrors;
use softpose_eval::{SamplerKind, Workbench};
use softpose_render::Gpu;

use crate::{Context, SceneArgs};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(long, default_value = "softpose-demo")]
    pub out: PathBuf,
    /// Overwrite a non-empty output folder.
    #[arg(long)]
    pub force: bool,
    #[arg(long, default_value = "mala")]
    pub sampler: String,
    #[arg(long, default_value_t = 100)]
    pub steps: usize,
    #[command(flatten)]
    pub trial: super::TrialArgs,
    #[command(flatten)]
    pub scene: SceneArgs,
}

fn line(name: &str, e: &PoseErrors) -> String {
    format!(
        "{name:<8} position error {:.4} m, yaw error {:.3} rad ({:.3} modulo the half turn), rotation error {:.3} rad",
        e.position, e.yaw, e.yaw_symmetric, e.rotation
    )
}

/// The whole pipeline on one seeded scene: generate, estimate, refine, report.
pub fn run(a: &Args) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let sampler = SamplerKind::parse(&a.sampler)?;
    let init = a.trial.init()?;
    let settings = a.trial.settings(sampler, a.steps)?;
    let ctx = Context::new(&a.scene)?;
    let estimator = super::estimate::load_estimator(a.trial.checkpoint.as_ref())?;
    let _out = super::prepare_output(&a.out, a.force)?;
    let mut bench = Workbench::new(&ctx.config, &ctx.mesh, Arc::new(Gpu::new()?), estimator)?;
    let softpose_eval::workbench::Trial {
        truth,
        observed,
        network,
        start,
        starts,
        modes,
        chain_observation,
        ..
    } = bench.trial(a.trial.seed, 0, init, a.trial.chains)?;
    say!("scene 0 of seed {}", a.trial.seed);
    say!("true pose      [x,y,z,qw,qx,qy,qz]: {truth}");
    say!("network pose   {network}");
    say!("start ({}) {start}", a.trial.init);
    let r = bench.refine(
        &chain_observation,
        &starts,
        &modes,
        &settings,
        a.trial.seed,
        &mut |_| false,
    )?;
    say!("refined pose   {}", r.answer);
    let (en, es, er) = (
        PoseErrors::between(&network, &truth),
        PoseErrors::between(&start, &truth),
        PoseErrors::between(&r.answer, &truth),
    );
    say!("{}", line("network", &en));
    say!("{}", line("start", &es));
    say!("{}", line("refined", &er));
    say!(
        "{} x ({} warm-up + {} steps): meanL1 {:.3} -> {:.3}, acceptance {:.2}, {} renders in {:.1} s",
        sampler.name(),
        a.trial.warmup,
        a.steps,
        r.start_mean_l1,
        r.answer_mean_l1,
        r.chains[0].acceptance_rate(),
        r.stats.renders,
        r.seconds
    );
    write_outputs(&a.out, &mut bench, &observed, &start, &r.answer)?;
    let record = json!({
        "seed": a.trial.seed, "sampler": sampler, "init": init, "tau": a.trial.tau(), "steps": a.steps, "warmup": a.trial.warmup,
        "truth": truth, "network": network, "start": start, "refined": r.answer,
        "errors": { "network": en, "start": es, "refined": er },
        "mean_l1": { "start": r.start_mean_l1, "refined": r.answer_mean_l1 },
        "renders": r.stats.renders, "seconds": r.seconds,
    });
    std::fs::write(
        a.out.join("result.json"),
        serde_json::to_string_pretty(&record)?,
    )?;
    say!(
        "wrote {}/observed.png, panel.png (observed | start | refined), result.json in {:.1} s",
        a.out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

fn write_outputs(
    out: &Path,
    bench: &mut Workbench,
    observed: &RgbaImage,
    start: &softpose_core::Pose,
    refined: &softpose_core::Pose,
) -> anyhow::Result<()> {
    observed.save_png(&out.join("observed.png"))?;
    let panel = RgbaImage::hstack(&[
        observed,
        &bench.hard.render(Some(start))?,
        &bench.hard.render(Some(refined))?,
    ]);
    panel.save_png(&out.join("panel.png"))?;
    Ok(())
}
