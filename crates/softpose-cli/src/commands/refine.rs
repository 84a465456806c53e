use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context as _;
use serde_json::json;
use softpose_core::{Pose, RgbaImage, rng};
use softpose_sampler::diagnostics::{bulk_ess, split_rhat};
use softpose_sampler::{Chain, Coordinates, Kernel, Likelihood, PoseTarget, run_chains};

use crate::{Context, CoordinateKind, RenderKind, SamplerKind, SceneArgs};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The observed camera image (PNG, the camera's size).
    #[arg(long, value_name = "IMAGE")]
    pub observed: PathBuf,
    /// Starting pose x,y,z,qw,qx,qy,qz; the chain moves its lying coordinates (x, y, yaw).
    #[arg(long, allow_hyphen_values = true)]
    pub init: String,
    #[arg(long, value_enum, default_value_t = SamplerKind::Mh)]
    pub sampler: SamplerKind,
    /// Sampling steps per chain after warm-up (the write-up's chain has 100).
    #[arg(long, default_value_t = 100)]
    pub steps: usize,
    /// Warm-up steps (step sizes adapt for mala and hmc; recorded, and searched for the answer).
    #[arg(long, default_value_t = 20)]
    pub warmup: usize,
    #[arg(long, default_value_t = 1)]
    pub chains: usize,
    /// Likelihood temperature: log p = -meanL1 / tau (1 is the write-up's; the default 0.03
    /// concentrates a 100-step chain).
    #[arg(long, default_value_t = softpose_eval::refine::DEFAULT_TAU, allow_hyphen_values = true)]
    pub tau: f64,
    /// What scores a settled pose: the soft renderer (default; gives gradients) or the
    /// camera's raster image (the write-up's exact setting; mh only).
    #[arg(long, value_enum, default_value_t = RenderKind::Soft)]
    pub render: RenderKind,
    /// Pose coordinates the chains move: lying (x, y, yaw) or full (translation and a
    /// rotation tangent about --init).
    #[arg(long, value_enum, default_value_t = CoordinateKind::Lying)]
    pub coordinates: CoordinateKind,
    /// HMC leapfrog steps per iteration.
    #[arg(long, default_value_t = 4)]
    pub leapfrog: usize,
    /// Probability per iteration of a half-turn yaw jump (a Metropolis move mixed into every
    /// sampler; 0 gives the plain kernels, the write-up's MH among them).
    #[arg(long, default_value_t = softpose_eval::refine::DEFAULT_JUMP)]
    pub jump: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The empty scene seen by the same camera (default: rendered from the scene config).
    #[arg(long, value_name = "IMAGE")]
    pub background: Option<PathBuf>,
    #[arg(long, default_value = "softpose-refine")]
    pub out: PathBuf,
    /// Overwrite a non-empty output folder.
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub scene: SceneArgs,
}

/// The kernel of a sampler flag with its default scales (see `softpose_eval::refine::kernel`).
pub fn kernel(
    kind: SamplerKind,
    leapfrog: usize,
    coords: CoordinateKind,
    jump: f64,
) -> Box<dyn Kernel> {
    let kind = match kind {
        SamplerKind::Mh => softpose_eval::SamplerKind::Mh,
        SamplerKind::Mala => softpose_eval::SamplerKind::Mala,
        SamplerKind::Hmc => softpose_eval::SamplerKind::Hmc,
    };
    let coords = match coords {
        CoordinateKind::Lying => Coordinates::Lying,
        CoordinateKind::Full => Coordinates::Full,
    };
    softpose_eval::refine::kernel(kind, leapfrog, coords, jump)
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    if a.steps == 0 {
        anyhow::bail!("--steps must be at least 1");
    }
    if a.chains == 0 {
        anyhow::bail!("--chains must be at least 1");
    }
    if !(a.tau.is_finite() && a.tau > 0.0) {
        anyhow::bail!("--tau must be a positive number, got {}", a.tau);
    }
    if !(0.0..=1.0).contains(&a.jump) {
        anyhow::bail!("--jump must be a probability in [0, 1], got {}", a.jump);
    }
    if a.leapfrog == 0 {
        anyhow::bail!("--leapfrog must be at least 1");
    }
    if a.render == RenderKind::Hard && a.sampler != SamplerKind::Mh {
        anyhow::bail!(
            "--render hard scores raster images, which have no gradient: use it with --sampler mh"
        );
    }
    let ctx = Context::new(&a.scene)?;
    let init = Pose::parse(&a.init).context("--init")?;
    let cam = ctx.config.camera()?.intrinsics;
    let observed = RgbaImage::load_png(&a.observed)?;
    observed
        .check_size(cam.width, cam.height)
        .with_context(|| {
            format!(
                "--observed {} does not match the camera",
                a.observed.display()
            )
        })?;
    let start = ctx
        .physics
        .settle(&init)
        .with_context(|| format!("--init {init} cannot be settled"))?;
    super::prepare_output(&a.out, a.force)?;

    let mut hard = ctx.hard_renderer()?;
    let background = match &a.background {
        Some(p) => RgbaImage::load_png(p)?,
        None => hard.render(None)?,
    };
    let likelihood = match a.render {
        RenderKind::Soft => {
            let mut soft = ctx.soft_renderer(&background)?;
            soft.set_observation(&observed)?;
            Likelihood::Soft(soft)
        }
        RenderKind::Hard => Likelihood::Hard {
            renderer: ctx.hard_renderer()?,
            observed: observed.clone(),
        },
    };
    let coords = match a.coordinates {
        CoordinateKind::Lying => Coordinates::Lying,
        CoordinateKind::Full => Coordinates::Full,
    };
    let mut target = PoseTarget::new(ctx.physics.clone(), likelihood, a.tau, coords, init)?;
    let u0 = target.coordinates(&init);

    let t0 = Instant::now();
    // All chains advance together: each round's proposals are settled, then rendered in one batch.
    let mut boxed: Vec<Box<dyn Kernel>> = (0..a.chains)
        .map(|_| kernel(a.sampler, a.leapfrog, a.coordinates, a.jump))
        .collect();
    let mut kernels: Vec<&mut dyn Kernel> = boxed
        .iter_mut()
        .map(|k| k.as_mut() as &mut dyn Kernel)
        .collect();
    let mut rngs: Vec<_> = (0..a.chains)
        .map(|c| rng::seeded(a.seed, c as u64))
        .collect();
    let starts = vec![u0.clone(); a.chains];
    let chains: Vec<Chain> = run_chains(
        &mut kernels,
        &mut target,
        &starts,
        a.warmup,
        a.steps,
        &mut rngs,
    );
    let seconds = t0.elapsed().as_secs_f64();
    if let Some(e) = &target.last_error {
        anyhow::bail!(
            "the renderer failed on {} proposals: {e}",
            target.stats.render_errors
        );
    }

    let best = chains
        .iter()
        .filter_map(|c| c.best())
        .max_by(|x, y| x.log_p.total_cmp(&y.log_p))
        .filter(|b| b.log_p.is_finite())
        .context("every state of every chain left the bin; start closer to the object")?;
    let answer = target
        .settled(&best.x)
        .context("the best state has a settled pose")?;
    let start_lp = softpose_sampler::Density::log_density(&mut target, &u0);

    let names: &[&str] = match a.coordinates {
        CoordinateKind::Lying => &["x", "y", "yaw"],
        CoordinateKind::Full => &["x", "y", "z", "wx", "wy", "wz"],
    };
    let series = |i: usize| chains.iter().map(|c| c.coordinate(i)).collect::<Vec<_>>();
    let ess: Vec<f64> = (0..names.len()).map(|i| bulk_ess(&series(i))).collect();
    let rhat: Vec<Option<f64>> = (0..names.len())
        .map(|i| (a.chains > 1).then(|| split_rhat(&series(i))))
        .collect();
    let stats = target.stats;

    println!("answer [x,y,z,qw,qx,qy,qz]: {answer}");
    println!(
        "meanL1 {:.3} at the answer, {:.3} at the settled start (tau {})",
        -best.log_p * a.tau,
        -start_lp * a.tau,
        a.tau
    );
    println!(
        "sampler {:?}: {} chain(s) x ({} warm-up + {} steps)",
        a.sampler, a.chains, a.warmup, a.steps
    );
    for (c, ch) in chains.iter().enumerate() {
        println!(
            "  chain {c}: acceptance {:.2}, divergences {}, step size {}",
            ch.acceptance_rate(),
            ch.divergences(),
            ch.step_size.map_or("-".into(), |s| format!("{s:.3}"))
        );
    }
    for i in 0..names.len() {
        let r = rhat[i].map_or("-".into(), |r| format!("{r:.3}"));
        println!("  {:>3}: bulk ESS {:.1}, split R-hat {r}", names[i], ess[i]);
    }
    println!(
        "  {} settles, {} renders ({} cached), {} left the bin; {:.1} s, {:.1} renders/s",
        stats.settles,
        stats.renders,
        stats.cache_hits,
        stats.out_of_bin,
        seconds,
        stats.renders as f64 / seconds.max(1e-9)
    );

    let report = json!({
        "sampler": format!("{:?}", a.sampler).to_lowercase(),
        "render": format!("{:?}", a.render).to_lowercase(),
        "tau": a.tau,
        "seed": a.seed,
        "steps": a.steps,
        "warmup": a.warmup,
        "coordinates": names,
        "init": init,
        "start_settled": start.pose,
        "answer": { "pose": answer, "coordinates": best.x, "mean_l1": -best.log_p * a.tau },
        "diagnostics": { "bulk_ess": ess, "split_rhat": rhat },
        "stats": {
            "settles": stats.settles, "renders": stats.renders, "cache_hits": stats.cache_hits,
            "out_of_bin": stats.out_of_bin, "seconds": seconds,
            "renders_per_second": stats.renders as f64 / seconds.max(1e-9),
        },
        "chains": chains,
    });
    let p = a.out.join("report.json");
    std::fs::write(&p, serde_json::to_string_pretty(&report)?)
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", p.display()))?;
    let panel = RgbaImage::hstack(&[
        &observed,
        &hard.render(Some(&start.pose))?,
        &hard.render(Some(&answer))?,
    ]);
    panel.save_png(&a.out.join("panel.png"))?;
    println!(
        "wrote {}/report.json and panel.png (observed | start | answer)",
        a.out.display()
    );
    Ok(())
}
