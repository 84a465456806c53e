use std::path::{Path, PathBuf};
use std::sync::Arc;

use softpose_eval::experiment::{self, ExperimentConfig, TrialImages};
use softpose_eval::{SamplerKind, Workbench};
use softpose_render::Gpu;

use crate::{Context, SceneArgs};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(long, default_value_t = 50)]
    pub trials: usize,
    /// mh, mala, hmc, a comma-separated list, or all.
    #[arg(long, default_value = "all")]
    pub sampler: String,
    #[arg(long, default_value_t = 100)]
    pub steps: usize,
    #[arg(long, default_value = "softpose-experiment")]
    pub out: PathBuf,
    #[arg(long)]
    pub force: bool,
    /// Steps of a polish stage after the chains, as `refine --polish`: every chain restarted at
    /// the answer with soft renders at the camera's size (up to 320x240); 0, the default, runs
    /// none (the write-up's protocol). Each polish render costs about four first-stage ones at
    /// the default sizes; `renders` counts them as one.
    #[arg(long, default_value_t = 0)]
    pub polish: usize,
    /// Turns of the polish stage's scan, as `refine --polish-turns`.
    #[arg(long, default_value_t = softpose_eval::refine::DEFAULT_POLISH_TURNS)]
    pub polish_turns: usize,
    /// Which scenes are trials: any (scene i is trial i), or the first --trials scenes whose can
    /// rests on its side, upright (either end) or leaning on a wall (with --poses full).
    #[arg(long, value_enum, default_value_t = softpose_eval::experiment::RestFilter::Any)]
    pub rest: softpose_eval::experiment::RestFilter,
    /// These scenes of the seed (comma-separated indices, e.g. 37,40 from a record's `trial`
    /// fields) are the trials instead of --trials and --rest: reruns the trials that missed.
    #[arg(long, value_name = "LIST", value_delimiter = ',', conflicts_with_all = ["rest", "trials"])]
    pub scenes: Vec<usize>,
    /// Joint inference on a cluttered bin: every scene drops these objects together
    /// (comma-separated names as for `generate --objects`), and the chains move every object's
    /// pose, one block per object. Starts are the truth moved (needs --init perturbed);
    /// writes table.md, scenes.json, figure.png and the BOP CSV with one line per object.
    #[arg(long)]
    pub objects: Option<String>,
    /// Drake's models folder for YCB objects (e.g. ../shared/ycb); with --objects.
    #[arg(long)]
    pub ycb: Option<PathBuf>,
    /// With --objects --init auto.
    #[command(flatten)]
    pub search: super::clutter::SearchArgs,
    #[command(flatten)]
    pub trial: super::TrialArgs,
    #[command(flatten)]
    pub scene: SceneArgs,
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    if a.trials == 0 {
        anyhow::bail!("--trials must be at least 1");
    }
    if !a.scenes.is_empty() && a.objects.is_some() {
        anyhow::bail!("--scenes reruns single-object trials: leave out --objects");
    }
    if let Some(names) = &a.objects {
        return clutter(a, names);
    }
    if a.ycb.is_some() {
        anyhow::bail!("--ycb names where YCB objects come from: give --objects too");
    }
    let samplers = SamplerKind::parse_list(&a.sampler)?;
    let cfg = ExperimentConfig {
        trials: if a.scenes.is_empty() {
            a.trials
        } else {
            a.scenes.len()
        },
        scenes: a.scenes.clone(),
        refine: a.trial.settings(samplers[0], a.steps)?,
        samplers,
        seed: a.trial.seed,
        init: a.trial.init()?,
        rest: a.rest,
        polish: a.polish,
        polish_turns: a.polish_turns,
    };
    let ctx = Context::new(&a.scene)?;
    let estimator = super::estimate::load_estimator(a.trial.checkpoint.as_ref())?;
    let _out = super::prepare_output(&a.out, a.force)?;
    let mut bench = Workbench::new(&ctx.config, &ctx.mesh, Arc::new(Gpu::new()?), estimator)?;
    let bar = super::progress((cfg.trials * cfg.samplers.len()) as u64, "trials");
    let mut figure_rows: Vec<TrialImages> = vec![];
    let mut done: Vec<experiment::TrialRecord> = vec![];
    let records = experiment::run(&cfg, &mut bench, |r, images| {
        done.push(r.clone());
        let n = done.len() as f64;
        let (ys, yr, p) = done.iter().fold((0.0, 0.0, 0.0), |a, r| {
            (
                a.0 + r.start_errors.yaw,
                a.1 + r.refined_errors.yaw,
                a.2 + r.refined_errors.position,
            )
        });
        bar.inc(1);
        bar.set_message(format!(
            "mean yaw error {:.3} -> {:.3} rad, position {:.4} m",
            ys / n,
            yr / n,
            p / n
        ));
        if let Some(img) = images
            && r.sampler == cfg.samplers[0]
        {
            figure_rows.push(img);
        }
    })?;
    bar.finish_and_clear();
    let summaries = experiment::summarise(&records);
    let table = experiment::table(&summaries);
    say!("{table}");
    std::fs::write(a.out.join("table.md"), &table)?;
    let json = serde_json::json!({ "config": cfg, "summary": summaries, "trials": records });
    std::fs::write(
        a.out.join("trials.json"),
        serde_json::to_string_pretty(&json)?,
    )?;
    experiment::figure(&figure_rows).save_png(&a.out.join("figure.png"))?;
    for &sampler in &cfg.samplers {
        let csv = experiment::bop_csv(&records, sampler, bench.hard.camera());
        std::fs::write(
            a.out
                .join(format!("softpose-{}_synthetic-test.csv", sampler.name())),
            csv,
        )?;
    }
    say!(
        "wrote {0}/table.md, {0}/trials.json, BOP results softpose-SAMPLER_synthetic-test.csv and {0}/figure.png (observed | start | refined, {1}, first {2} trials)",
        a.out.display(),
        cfg.samplers[0].name(),
        figure_rows.len()
    );
    Ok(())
}

/// `scenes.json` of a cluttered experiment: the settings, the summary and every scene's record.
fn write_scenes(
    out: &Path,
    names: &[String],
    settings: &softpose_eval::clutter::ClutterSettings,
    records: &[softpose_eval::clutter::SceneRecord],
) -> anyhow::Result<()> {
    let json = serde_json::json!({
        "objects": names,
        "settings": settings,
        "summary": softpose_eval::clutter::summarise(records),
        "scenes": records,
    });
    std::fs::write(
        out.join("scenes.json"),
        serde_json::to_string_pretty(&json)?,
    )?;
    Ok(())
}

/// `experiment --objects`: joint inference on cluttered scenes.
fn clutter(a: &Args, names: &str) -> anyhow::Result<()> {
    use softpose_eval::clutter::{self, ClutterBench, ClutterInit, ClutterSettings};
    let init = match a.trial.init.as_str() {
        "perturbed" => ClutterInit::Perturbed,
        "scored" | "auto" => ClutterInit::Auto,
        o => anyhow::bail!(
            "--objects takes --init auto (the scene search from the image alone; scored is the \
             same) or perturbed (every object's true pose moved 10 mm and turned 20 degrees), \
             not {o:?}"
        ),
    };
    if a.trial.proposals > 0.0 && init != ClutterInit::Auto {
        anyhow::bail!(
            "--proposals re-seeds objects from the scene search's candidates: give --init auto"
        );
    }
    let samplers = SamplerKind::parse_list(&a.sampler)?;
    let [sampler] = samplers[..] else {
        anyhow::bail!("--objects runs one sampler per experiment: give --sampler mh, mala or hmc");
    };
    if a.rest != softpose_eval::experiment::RestFilter::Any {
        anyhow::bail!("--rest filters single-can scenes; drop it with --objects");
    }
    if a.trial.chains == 0 {
        anyhow::bail!("--chains must be at least 1");
    }
    let ctx = Context::new(&a.scene)?;
    let kinds = super::clutter::object_kinds(names, a.ycb.as_deref(), &ctx)?;
    let settings = ClutterSettings {
        init,
        proposals: a.trial.proposals,
        scenes: a.trials,
        seed: a.trial.seed,
        sampler,
        warmup: a.trial.warmup,
        steps: a.steps,
        chains: a.trial.chains,
        tau: a
            .trial
            .tau
            .unwrap_or(softpose_eval::refine::DEFAULT_TAU_FULL),
        leapfrog: a.trial.leapfrog,
        search: a.search.settings()?,
        ..ClutterSettings::default()
    };
    let names: Vec<String> = kinds.iter().map(|k| k.name.clone()).collect();
    let mut bench = ClutterBench::new(&ctx.config, kinds, ctx.gpu()?)?;
    let _out = super::prepare_output(&a.out, a.force)?;
    let bar = super::progress(a.trials as u64, "scenes");
    let (mut records, mut panels) = (vec![], vec![]);
    for i in 0..a.trials as u64 {
        let r = match bench.run_scene(&settings, i) {
            Ok(r) => r,
            Err(e) => {
                // What is done stays in scenes.json (written after every scene).
                return Err(anyhow::Error::new(e).context(format!(
                    "scene {i}; scenes 0..{i} are in {}/scenes.json",
                    a.out.display()
                )));
            }
        };
        if panels.len() < 6 {
            panels.push(bench.panel(&r)?);
        }
        records.push(r);
        write_scenes(&a.out, &names, &settings, &records)?;
        let rows = clutter::summarise(&records);
        let all = rows.last().expect("the all row");
        bar.inc(1);
        bar.set_message(format!(
            "position {:.1} -> {:.1} mm, rotation {:.3} -> {:.3} rad",
            1000.0 * all.start_position,
            1000.0 * all.position,
            all.start_rotation,
            all.rotation
        ));
    }
    bar.finish_and_clear();
    let rows = clutter::summarise(&records);
    let table = clutter::table(&rows);
    say!("{table}");
    std::fs::write(a.out.join("table.md"), &table)?;
    write_scenes(&a.out, &names, &settings, &records)?;
    softpose_eval::workbench::vstack(&panels).save_png(&a.out.join("figure.png"))?;
    let csv_name = format!("softpose-{}_clutter-test.csv", sampler.name());
    std::fs::write(
        a.out.join(&csv_name),
        clutter::bop_csv(&records, bench.camera()),
    )?;
    say!(
        "wrote {0}/table.md, {0}/scenes.json, {0}/{csv_name} (one line per object) and \
         {0}/figure.png (truth | start | answer, first {1} scenes)",
        a.out.display(),
        panels.len()
    );
    Ok(())
}
