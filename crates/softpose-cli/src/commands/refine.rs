use std::path::PathBuf;

use anyhow::Context as _;
use serde_json::json;
use softpose_core::dataset::{BOP_RESULTS_HEADER, BopGt, BopResult};
use softpose_core::{Pose, RgbaImage};
use softpose_eval::candidates::{Found, SearchSettings};
use softpose_eval::detection::Detection;
use softpose_eval::{Coordinates, Likelihood, PoseTarget, Refined};
use softpose_sampler::diagnostics::{bulk_ess, split_rhat};

use softpose_eval::SamplerKind;

use crate::{Context, RenderKind, SceneArgs};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub obs: super::estimate::ObservationArgs,
    /// Where the chains start: auto (candidates from the silhouette and the network, at both
    /// ends of the axis and 12 rolls, scored together; one distinct start per chain),
    /// silhouette (its candidates only), network (its estimate as it is), or a pose
    /// x,y,z,qw,qx,qy,qz.
    #[arg(long, default_value = "auto", allow_hyphen_values = true)]
    pub init: String,
    #[command(flatten)]
    pub flags: RefineFlags,
    /// BOP ids of the image and object in the results CSV: scene_id,im_id,obj_id.
    #[arg(long, default_value = "0,0,1")]
    pub bop_ids: String,
    #[arg(long, default_value = "softpose-refine")]
    pub out: PathBuf,
    /// Overwrite a non-empty output folder.
    #[arg(long)]
    pub force: bool,
    /// Several objects in the image, refined jointly (names as for `generate --objects`). Starts:
    /// --init auto (the default) finds every object from the image (each kind's rest states
    /// from physics, placed one at a time, largest first, by silhouette, soft render and
    /// settling, in two passes), or give one start pose per object, in the same order, with
    /// --init 'x,y,z,qw,qx,qy,qz;...' (and --truth likewise). Chains move one object per
    /// iteration in full coordinates and settle them all together; with --init auto,
    /// --proposals re-seeds an object from its search candidates. Writes report.json,
    /// panel.png and a BOP line per object (obj_id per object found; --bop-ids gives scene_id
    /// and im_id). An object counts as found when its visible part explains --min-explained of
    /// the image's difference from the empty scene; with none found refine exits 1.
    /// --coordinates, --polish and --jump do not apply.
    #[arg(long)]
    pub objects: Option<String>,
    /// Drake's models folder for YCB objects (e.g. ../shared/ycb); with --objects.
    #[arg(long)]
    pub ycb: Option<PathBuf>,
    /// With --objects and --init auto.
    #[command(flatten)]
    pub search: super::clutter::SearchArgs,
    #[command(flatten)]
    pub scene: SceneArgs,
}

/// How one object is refined: the sampler, its chains, the likelihood, the start search and the
/// detection (what `refine` and `bop` share; [`Default`] gives the command line's defaults).
#[derive(clap::Args, Debug, Clone)]
pub struct RefineFlags {
    /// The sampler: mh (the write-up's random walk), mala or hmc.
    #[arg(long, value_enum, default_value_t = SamplerKind::Mh)]
    pub sampler: SamplerKind,
    /// Sampling steps per chain after warm-up (the write-up's chain has 100).
    #[arg(long, default_value_t = 100)]
    pub steps: usize,
    /// Warm-up steps (step sizes adapt for mala and hmc; recorded, and searched for the answer).
    #[arg(long, default_value_t = 20)]
    pub warmup: usize,
    /// Chains, advanced together; in lying mode started evenly spread in yaw (two: half a
    /// turn apart, covering the silhouette's twin).
    #[arg(long, default_value_t = softpose_eval::refine::DEFAULT_CHAINS)]
    pub chains: usize,
    /// Likelihood temperature: log p = -meanL1 / tau (1 is the write-up's; the default, 0.03 in
    /// lying coordinates and 0.01 in full, concentrates a 100-step chain).
    #[arg(long, allow_hyphen_values = true)]
    pub tau: Option<f64>,
    /// What scores a settled pose: the soft renderer (default; gives gradients) or the
    /// camera's raster image (the write-up's exact setting; mh only).
    #[arg(long, value_enum, default_value_t = RenderKind::Soft)]
    pub render: RenderKind,
    /// Pose coordinates the chains move: lying (x, y, yaw, roll), planar (x, y, yaw at the
    /// start's roll: the write-up's), full (translation and a rotation tangent about the start;
    /// the start search then tries every rest state: side, upright, leaning) or auto (that
    /// search, then lying chains when the best start lies on its side and full ones otherwise;
    /// --tau is lying's, full runs at a third of it).
    #[arg(long, value_enum, default_value_t = Coordinates::Lying)]
    pub coordinates: Coordinates,
    /// HMC leapfrog steps per iteration.
    #[arg(long, default_value_t = 4)]
    pub leapfrog: usize,
    /// Probability per iteration of a half-turn yaw jump (a Metropolis move mixed into every
    /// sampler; 0 gives the plain kernels, the write-up's MH among them).
    #[arg(long, default_value_t = softpose_eval::refine::DEFAULT_JUMP)]
    pub jump: f64,
    /// Probability per iteration of a data-driven proposal: a draw from a mixture of Gaussians
    /// around the start search's best distinct candidates (up to 8) and the network's likeliest
    /// turns (with orientation heads), accepted with the proposal's density at both ends so the
    /// chains keep the same target; 0, the default, gives the plain kernels. Needs scored
    /// starts.
    #[arg(long, default_value_t = softpose_eval::refine::DEFAULT_PROPOSALS)]
    pub proposals: f64,
    /// Steps of a final stage at the camera's full size (soft renders at the camera's
    /// resolution, up to 320x240; at most --steps, plus a third as many warm-up steps), every
    /// chain started at the answer of the first stage; 0 skips it. The first stage's half-size likelihood places a foreign image's can to about
    /// 4 mm, the full size to about 1.5 mm (docs/RESULTS.md).
    #[arg(long, default_value_t = 30)]
    pub polish: usize,
    /// The polish stage first scores the answer turned about the object's own axis at this many
    /// evenly spaced angles, at both ends, in one batched render at the camera's size, each turn
    /// with its own appearance fitted; the best turn's appearance is kept and its first chain
    /// starts there (0: no scan; see `softpose_eval::refine::polish`).
    #[arg(long, default_value_t = softpose_eval::refine::DEFAULT_POLISH_TURNS)]
    pub polish_turns: usize,
    /// Seeds the chains (and nothing else: the start search is deterministic).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The start search scores every candidate at the soft size divided by this first (1: all
    /// at full soft size; see `SearchSettings::coarse`).
    #[arg(long, default_value_t = 2)]
    pub search_coarse: u32,
    /// The light and the object's appearance are chosen at this many of the first scoring's
    /// best distinct candidates (see `SearchSettings::light_at`).
    #[arg(long, default_value_t = SearchSettings::default().light_at)]
    pub search_light_at: usize,
    /// The pooled candidates are scored at full size under this many of the best lights, each
    /// with its own appearance, to choose the chains' light and appearance (0: the coarse
    /// choice; see `SearchSettings::profile_lights`).
    #[arg(long, default_value_t = SearchSettings::default().profile_lights)]
    pub search_profile_lights: usize,
    /// Render the start search with back faces too (by default it skips them, about half the
    /// triangles; see `SearchSettings::cull_back_faces`). The chains always render every
    /// triangle.
    #[arg(long)]
    pub search_back_faces: bool,
    /// The answer counts as the object found when, over the pixels its render covers, it
    /// explains at least this share of the image's difference from the empty scene; otherwise
    /// refine reports that no object was found, exits 1 and writes no BOP line.
    #[arg(long, default_value_t = softpose_eval::detection::DEFAULT_MIN_EXPLAINED)]
    pub min_explained: f64,
}

impl Default for RefineFlags {
    fn default() -> Self {
        #[derive(clap::Parser)]
        struct Wrap {
            #[command(flatten)]
            flags: RefineFlags,
        }
        use clap::Parser as _;
        Wrap::try_parse_from(["softpose"])
            .expect("every refinement flag has a default")
            .flags
    }
}

/// Whether the soft render of `answer` explains `corrected` over its footprint (see
/// `softpose_eval::detection`), at the renderer's size.
fn soft_detection(
    soft: &mut softpose_render::SoftRenderer,
    answer: &Pose,
    corrected: &RgbaImage,
    min_explained: f64,
) -> anyhow::Result<Detection> {
    let render = soft.render(&[*answer])?.remove(0);
    let footprint: Vec<bool> = render.data.chunks_exact(4).map(|p| p[3] >= 0.5).collect();
    let m = soft.model();
    Ok(Detection::new(
        &render.to_rgba8(),
        &footprint,
        &m.background,
        &m.fit_observation(corrected)?,
        min_explained,
    )?)
}

/// "scene_id,im_id,obj_id".
fn parse_bop_ids(s: &str) -> anyhow::Result<(u64, u64, u32)> {
    let p: Vec<&str> = s.split(',').map(str::trim).collect();
    let bad =
        || anyhow::anyhow!("--bop-ids must be scene_id,im_id,obj_id (whole numbers), got {s:?}");
    if p.len() != 3 {
        return Err(bad());
    }
    Ok((
        p[0].parse().map_err(|_| bad())?,
        p[1].parse().map_err(|_| bad())?,
        p[2].parse().map_err(|_| bad())?,
    ))
}

/// Checks the flags before anything is read or written.
pub fn check(f: &RefineFlags) -> anyhow::Result<()> {
    settings(f).map(|_| ())
}

/// The chains' settings these flags give, validated before anything is read or written.
fn settings(f: &RefineFlags) -> anyhow::Result<softpose_eval::RefineSettings> {
    let settings = softpose_eval::RefineSettings {
        sampler: f.sampler,
        warmup: f.warmup,
        steps: f.steps,
        chains: f.chains,
        tau: f
            .tau
            .unwrap_or_else(|| softpose_eval::refine::default_tau(f.coordinates)),
        leapfrog: f.leapfrog,
        jump: f.jump,
        proposals: f.proposals,
        coordinates: f.coordinates,
    };
    settings
        .validate()
        .context("check --steps, --warmup, --chains, --leapfrog, --tau, --jump and --proposals")?;
    if !(0.0..1.0).contains(&f.min_explained) {
        anyhow::bail!(
            "--min-explained must be a share in [0, 1), got {}",
            f.min_explained
        );
    }
    if f.render == RenderKind::Hard && f.sampler != SamplerKind::Mh {
        anyhow::bail!(
            "--render hard scores raster images, which have no gradient: use it with --sampler mh"
        );
    }
    Ok(settings)
}

/// The polish stage (see `softpose_eval::refine::polish`): a turn scan with the appearance
/// fitted again, then short chains at the camera's size (up to 320x240) from the answer, which
/// they replace; with the detection made at that size, the scan's turn margin and the stage's
/// passes. None when it does not run.
#[allow(clippy::too_many_arguments)]
fn polish(
    f: &RefineFlags,
    verbose: bool,
    ctx: &Context,
    settings: &softpose_eval::RefineSettings,
    found: &Found,
    observed: &RgbaImage,
    background: &RgbaImage,
    refined: &mut Refined,
) -> anyhow::Result<Option<(Detection, Option<f64>, usize)>> {
    if let Some(cfg) = softpose_eval::refine::polish_config(&ctx.config)?
        && f.polish > 0
        && f.render == RenderKind::Soft
    {
        let (fw, fh) = (cfg.soft.width, cfg.soft.height);
        let mut fine = ctx.soft_renderer_for(&cfg, background)?;
        let l = found.light;
        fine.set_lighting(l.ambient, l.directional, l.direction)?;
        fine.set_observation(&found.corrected)?;
        let mut fine_target = PoseTarget::new(
            ctx.physics.clone(),
            fine,
            settings.tau,
            settings.coordinates,
            refined.answer,
        )?;
        let (matched, _) = softpose_eval::appearance::match_background(observed, background)?;
        let mut scanner =
            ctx.soft_renderer_for(&softpose_eval::refine::scan_config(&cfg), background)?;
        let polished = softpose_eval::refine::polish(
            &mut fine_target,
            &refined.answer,
            &found
                .starts
                .first()
                .map(|c| c.pose)
                .into_iter()
                .collect::<Vec<_>>(),
            &softpose_eval::RefineSettings {
                chains: f.chains,
                ..settings.clone()
            },
            f.polish,
            f.polish_turns,
            Some(softpose_eval::refine::Refit {
                observed: &matched,
                first: &found.corrected,
                background,
                scanner: Some(&mut scanner),
                lights: &softpose_eval::candidates::light_hypotheses(&ctx.config),
            }),
            f.seed ^ 0x504f,
        )?;
        let fine_run = &polished.refined;
        let corrected = polished.corrected.as_ref().unwrap_or(&found.corrected);
        let polish = &fine_run.chains[0];
        if verbose {
            say!(
                "polish at {fw}x{fh}{}: {} turns scanned{}{}, then {} chain(s) x ({} warm-up + {} steps), meanL1 {:.3} -> {:.3}{} ({:.1} s)",
                if polished.passes > 1 {
                    format!(
                        " in {} passes (the turn was unclear and the chains moved the object, so it scanned and ran again from their answer)",
                        polished.passes
                    )
                } else {
                    String::new()
                },
                2 * f.polish_turns,
                if polished.passes > 1 { " per pass" } else { "" },
                if polished.corrected.is_some() {
                    " (each with its own appearance; the best's kept)"
                } else {
                    ""
                },
                f.chains,
                polish.warmup.len(),
                polish.draws.len(),
                fine_run.start_mean_l1,
                fine_run.answer_mean_l1,
                if polished.passes > 1 {
                    " in the last pass"
                } else {
                    ""
                },
                fine_run.seconds
            );
            if let Some(m) = polished.turn_margin {
                say!(
                    "turn margin {m:.4} meanL1: the scan's turn against the best one more than {} rad from it{}",
                    softpose_eval::refine::RIVAL_TURN,
                    if m < softpose_eval::refine::CLEAR_TURN_MARGIN {
                        " (the image barely tells the turn about the object's axis)"
                    } else {
                        ""
                    }
                );
            }
        }
        refined.answer = fine_run.answer;
        refined.answer_mean_l1 = fine_run.answer_mean_l1;
        refined.seconds += fine_run.seconds;
        if let Likelihood::Soft(fine) = fine_target.likelihood_mut() {
            return Ok(Some((
                soft_detection(fine, &refined.answer, corrected, f.min_explained)?,
                polished.turn_margin,
                polished.passes,
            )));
        }
    }
    Ok(None)
}

/// The answer, the chains' diagnostics and the target's counters, on stdout.
fn print_run(f: &RefineFlags, solved: &Solved) {
    let (refined, tau, names, ess, rhat) = (
        &solved.refined,
        solved.tau,
        solved.coordinates,
        &solved.ess,
        &solved.rhat,
    );
    let (answer, chains, seconds, stats) = (
        refined.answer,
        &refined.chains,
        refined.seconds,
        refined.stats,
    );
    say!("answer [x,y,z,qw,qx,qy,qz]: {answer}");
    say!(
        "meanL1 {:.3} at the answer, {:.3} at the settled start (tau {})",
        refined.answer_mean_l1,
        refined.start_mean_l1,
        tau
    );
    say!(
        "sampler {:?}: {} chain(s) x ({} warm-up + {} steps)",
        f.sampler,
        f.chains,
        f.warmup,
        f.steps
    );
    for (c, ch) in chains.iter().enumerate() {
        say!(
            "  chain {c}: acceptance {:.2}, divergences {}, step size {}",
            ch.acceptance_rate(),
            ch.divergences(),
            ch.step_size.map_or("-".into(), |s| format!("{s:.3}"))
        );
    }
    for i in 0..names.len() {
        let r = rhat[i].map_or("-".into(), |r| format!("{r:.3}"));
        say!("  {:>3}: bulk ESS {:.1}, split R-hat {r}", names[i], ess[i]);
    }
    say!(
        "  {} settles, {} renders ({} cached), {} left the bin; {:.1} s, {:.1} renders/s",
        stats.settles,
        stats.renders,
        stats.cache_hits,
        stats.out_of_bin,
        seconds,
        stats.renders as f64 / seconds.max(1e-9)
    );
}

/// The detection at the chains' size, when the polish stage made none.
fn detect(
    target: &mut PoseTarget,
    answer: &Pose,
    found: &Found,
    background: &RgbaImage,
    observed: &RgbaImage,
    min_explained: f64,
) -> anyhow::Result<Detection> {
    Ok(match target.likelihood_mut() {
        Likelihood::Soft(soft) => soft_detection(soft, answer, &found.corrected, min_explained)?,
        Likelihood::Hard { renderer, .. } => {
            let render = renderer.render(Some(answer))?;
            let empty = renderer.render(None)?;
            let footprint = render.diff_mask(&empty, 0)?;
            Detection::new(&render, &footprint, background, observed, min_explained)?
        }
    })
}

/// The sampled coordinates' names, in the chains' order.
fn coordinate_names(coordinates: Coordinates) -> &'static [&'static str] {
    match coordinates {
        Coordinates::Lying => &["x", "y", "yaw", "roll"],
        Coordinates::Planar => &["x", "y", "yaw"],
        Coordinates::Full | Coordinates::Auto => &["x", "y", "z", "wx", "wy", "wz"],
    }
}

/// Bulk ESS and (with more than one chain) split R-hat per coordinate.
fn diagnostics(chains: &[softpose_sampler::Chain], dims: usize) -> (Vec<f64>, Vec<Option<f64>>) {
    let series = |i: usize| chains.iter().map(|c| c.coordinate(i)).collect::<Vec<_>>();
    let ess = (0..dims).map(|i| bulk_ess(&series(i))).collect();
    let rhat = (0..dims)
        .map(|i| (chains.len() > 1).then(|| split_rhat(&series(i))))
        .collect();
    (ess, rhat)
}

/// The target's counters for report.json.
fn stats_json(refined: &Refined) -> serde_json::Value {
    let (stats, seconds) = (refined.stats, refined.seconds);
    json!({
        "settles": stats.settles, "renders": stats.renders, "cache_hits": stats.cache_hits,
        "out_of_bin": stats.out_of_bin, "seconds": seconds,
        "renders_per_second": stats.renders as f64 / seconds.max(1e-9),
    })
}

/// The start's and the answer's errors against `truth`, on stdout.
fn print_errors(ctx: &Context, start: &Pose, answer: &Pose, truth: &Pose) {
    let points = super::estimate::model_points(&ctx.mesh);
    say!(
        "error of the start:  {}",
        super::estimate::errors_line(start, truth, &points)
    );
    say!(
        "error of the answer: {}",
        super::estimate::errors_line(answer, truth, &points)
    );
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    if let Some(names) = &a.objects {
        return joint(a, names);
    }
    if a.ycb.is_some() {
        anyhow::bail!("--ycb names where YCB objects come from: give --objects too");
    }
    let f = &a.flags;
    settings(f)?;
    // Checked before any work.
    let bop_ids = parse_bop_ids(&a.bop_ids)?;
    let ctx = Context::new(&a.scene)?;
    let observed = a.obs.observed(&ctx)?;
    let truth = a.obs.truth()?;
    let background = a.obs.background(&ctx)?;
    let mut network = super::estimate::Network::new(a.obs.checkpoint.clone());
    let candidates = super::estimate::candidates_for(
        &a.init,
        &search_settings(f),
        &mut network,
        &ctx,
        &observed,
        &background,
    )?;
    let _out = super::prepare_output(&a.out, a.force)?;
    let solved = solve(
        f,
        &ctx,
        &observed,
        &background,
        candidates,
        truth.as_ref(),
        true,
    )?;
    print_run(f, &solved);
    if let Some(t) = &truth {
        print_errors(&ctx, &solved.start, &solved.refined.answer, t);
    }
    write_outputs(a, &ctx, &solved, bop_ids)
}

/// What refining one image gives: the answer and its chains, whether it shows the object, the
/// report (report.json) and the observed | start | answer panel.
pub struct Solved {
    /// The answer, the chains, the target's counters.
    pub refined: Refined,
    /// The settled start of the first chain.
    pub start: Pose,
    /// Whether the answer explains the image (a "no object found" answer is not a result).
    pub detection: Detection,
    /// The sampled coordinates' names, in the chains' order.
    pub coordinates: &'static [&'static str],
    /// Bulk ESS per coordinate.
    pub ess: Vec<f64>,
    /// Split R-hat per coordinate (with more than one chain).
    pub rhat: Vec<Option<f64>>,
    /// Likelihood temperature the chains ran at.
    pub tau: f64,
    /// Everything above as report.json holds it, with the start search's choices.
    pub report: serde_json::Value,
    /// Observed | settled start | answer, rendered by the camera renderer.
    pub panel: RgbaImage,
}

/// Refines one object in `observed` from `candidates` (see
/// [`candidates_for`](super::estimate::candidates_for)): the start search, the chains, the
/// polish stage and the detection. `truth` adds the errors to the report; `verbose` prints the
/// search's choices and the polish stage.
pub fn solve(
    f: &RefineFlags,
    ctx: &Context,
    observed: &RgbaImage,
    background: &RgbaImage,
    candidates: Vec<softpose_eval::candidates::Candidate>,
    truth: Option<&Pose>,
    verbose: bool,
) -> anyhow::Result<Solved> {
    let settings = settings(f)?;
    let (soft, found) = super::estimate::search_starts(
        ctx,
        observed,
        background,
        candidates,
        f.chains,
        &search_settings(f),
        verbose,
    )?;
    let init = found.starts[0].pose;
    let init_method = found.starts[0].source.name();
    warn_if_tilted(f, &init);
    let start = ctx
        .physics
        .settle(&init)
        .with_context(|| format!("--init {init} cannot be settled"))?;
    let starts: Vec<Pose> = found.starts.iter().map(|c| c.pose).collect();
    // --coordinates auto: lying chains for a start on its side, full ones otherwise.
    let settings = settings.for_start(&init);
    let (tau, coords) = (settings.tau, settings.coordinates);
    if verbose && f.coordinates == Coordinates::Auto {
        say!("coordinates: {coords:?} (auto, from the start)");
    }

    let mut hard = ctx.hard_renderer()?;
    let likelihood = match f.render {
        RenderKind::Soft => Likelihood::Soft(soft),
        RenderKind::Hard => Likelihood::Hard {
            renderer: ctx.hard_renderer()?,
            observed: observed.clone(),
        },
    };
    let mut target = PoseTarget::new(ctx.physics.clone(), likelihood, tau, coords, init)?;

    // All chains advance together: each round's proposals are settled, then rendered in one
    // batch; in lying mode they start spread evenly in yaw.
    let modes = found.modes(softpose_eval::refine::PROPOSAL_MODES);
    let mut refined = softpose_eval::refine::refine(
        &mut target,
        &starts,
        &modes,
        &settings,
        f.seed,
        &mut |_| false,
    )?;
    let detection = polish(
        f,
        verbose,
        ctx,
        &settings,
        &found,
        observed,
        background,
        &mut refined,
    )?;
    let answer = refined.answer;
    let turn_margin = detection.as_ref().and_then(|d| d.1);
    let polish_passes = detection.as_ref().map(|d| d.2);
    let detection = match detection {
        Some((d, _, _)) => d,
        None => detect(
            &mut target,
            &answer,
            &found,
            background,
            observed,
            f.min_explained,
        )?,
    };
    // Turns the model's image of the answer cannot tell from it: which turn it is, the image
    // cannot say.
    let answer_image = hard.render(Some(&answer))?;
    let twins =
        softpose_eval::experiment::turn_visibility(&mut hard, &answer, &answer_image)?.twins;
    if verbose && !twins.is_empty() {
        say!(
            "the answer turned {} rad about its axis renders the same image, pixel for pixel: \
             the image cannot tell those turns from it (answer.twin_turns)",
            twins
                .iter()
                .map(|a| format!("{a:.3}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let names = coordinate_names(coords);
    let (ess, rhat) = diagnostics(&refined.chains, names.len());
    let mut report = json!({
        "sampler": f.sampler.name(),
        "render": format!("{:?}", f.render).to_lowercase(),
        "tau": tau,
        "seed": f.seed,
        "steps": f.steps,
        "warmup": f.warmup,
        "coordinates": names,
        "init": init,
        "init_method": init_method,
        "search": search_json(&found),
        "start_settled": start.pose,
        "answer": {
            "pose": answer,
            "mean_l1": refined.answer_mean_l1,
            "turn_margin": turn_margin,
            "polish_passes": polish_passes,
            "twin_turns": twins,
        },
        "detection": detection,
        "start_mean_l1": refined.start_mean_l1,
        "diagnostics": { "bulk_ess": ess, "split_rhat": rhat },
        "stats": stats_json(&refined),
        "chains": refined.chains,
    });
    if let Some(t) = truth {
        let points = super::estimate::model_points(&ctx.mesh);
        report["truth"] = json!(t);
        report["errors"] = json!({
            "start": super::estimate::errors_json(&start.pose, t, &points),
            "answer": super::estimate::errors_json(&answer, t, &points),
        });
    }
    let panel = RgbaImage::hstack(&[observed, &hard.render(Some(&start.pose))?, &answer_image]);
    Ok(Solved {
        refined,
        start: start.pose,
        detection,
        coordinates: names,
        ess,
        rhat,
        tau,
        report,
        panel,
    })
}

/// The BOP results line of a found answer.
pub fn bop_line(
    ctx: &Context,
    solved: &Solved,
    bop_ids: (u64, u64, u32),
) -> anyhow::Result<BopResult> {
    let camera = ctx.config.camera()?;
    Ok(BopResult {
        scene_id: bop_ids.0,
        im_id: bop_ids.1,
        obj_id: bop_ids.2,
        score: (-solved.refined.answer_mean_l1).exp(),
        gt: BopGt {
            obj_id: bop_ids.2,
            ..BopGt::new(&camera, &solved.refined.answer)
        },
        time: solved.refined.seconds,
    })
}

/// The start search's settings these flags give.
pub fn search_settings(f: &RefineFlags) -> SearchSettings {
    SearchSettings {
        coarse: f.search_coarse.max(1),
        light_at: f.search_light_at.max(1),
        profile_lights: f.search_profile_lights,
        cull_back_faces: !f.search_back_faces,
        lying_only: matches!(f.coordinates, Coordinates::Lying | Coordinates::Planar),
        ..SearchSettings::default()
    }
}

/// A note on stderr when lying coordinates start from a tilted can (they cannot represent it).
fn warn_if_tilted(f: &RefineFlags, init: &Pose) {
    if matches!(f.coordinates, Coordinates::Lying | Coordinates::Planar) && init.tilt() > 0.3 {
        eprintln!(
            "note: the start's axis is tilted {:.2} rad from the floor but --coordinates {:?} keeps \
             the can on its side; use --coordinates full for upright or leaning cans",
            init.tilt(),
            f.coordinates
        );
    }
}

/// What the start search did, for report.json.
fn search_json(found: &Found) -> serde_json::Value {
    json!({
        "seconds": found.seconds,
        "timings": found.timings,
        "candidates": found.candidates.len(),
        "starts": found.starts,
        "appearance": found.appearance,
        "light": found.light,
    })
}

/// report.json and panel.png first (kept when no object is found), then the BOP line.
fn write_outputs(
    a: &Args,
    ctx: &Context,
    solved: &Solved,
    bop_ids: (u64, u64, u32),
) -> anyhow::Result<()> {
    let detection = &solved.detection;
    softpose_core::dataset::write_atomic(
        &a.out.join("report.json"),
        serde_json::to_string_pretty(&solved.report)?.as_bytes(),
    )?;
    solved.panel.save_png(&a.out.join("panel.png"))?;
    if !detection.found {
        anyhow::bail!(
            "{headline}: {reason}. Check that the image shows the object, that --background \
             is this camera's empty scene and that --camera and --mesh-pose are right; \
             --min-explained 0 accepts any answer ({out}/report.json and {out}/panel.png were \
             written, no BOP line)",
            headline = detection.headline(),
            reason = detection.reason(),
            out = a.out.display()
        );
    }
    let bop = bop_line(ctx, solved, bop_ids)?;
    let csv_name = format!("softpose-{}_user-test.csv", a.flags.sampler.name());
    softpose_core::dataset::write_atomic(
        &a.out.join(&csv_name),
        format!("{BOP_RESULTS_HEADER}\n{}\n", bop.csv_line()).as_bytes(),
    )?;
    say!(
        "found: over the {} pixels the answer covers it explains {:.0} % of the image's \
         difference from the empty scene",
        detection.footprint,
        100.0 * detection.explained
    );
    say!(
        "wrote {0}/report.json, {0}/{csv_name} (BOP results) and {0}/panel.png (observed | start | answer)",
        a.out.display()
    );
    Ok(())
}

/// Poses separated by ';', one per object.
fn poses_per_object(s: &str, what: &str, objects: usize) -> anyhow::Result<Vec<Pose>> {
    let poses: Vec<Pose> = s
        .split(';')
        .map(|p| Pose::parse(p.trim()).with_context(|| format!("{what} {p:?}")))
        .collect::<anyhow::Result<_>>()
        .with_context(|| {
            format!(
                "with --objects, {what} takes one pose x,y,z,qw,qx,qy,qz per object, separated \
                 by ';' (or --init auto to find them from the image)"
            )
        })?;
    if poses.len() != objects {
        anyhow::bail!(
            "{what} gives {} poses for {objects} objects: one per object, in --objects' order",
            poses.len()
        );
    }
    Ok(poses)
}

/// `refine --objects`: joint refinement of several objects from given starts.
fn joint(a: &Args, names: &str) -> anyhow::Result<()> {
    use softpose_eval::clutter::{ClutterBench, ClutterSettings, rotation_error_of};
    if a.flags.render != RenderKind::Soft {
        anyhow::bail!("--objects scores with the soft renderer only: drop --render hard");
    }
    if a.flags.chains == 0 {
        anyhow::bail!("--chains must be at least 1");
    }
    let (scene_id, im_id, _) = parse_bop_ids(&a.bop_ids)?;
    let search_settings = a.search.settings()?;
    let ctx = Context::new(&a.scene)?;
    let kinds = super::clutter::object_kinds(names, a.ycb.as_deref(), &ctx)?;
    let auto = a.init == "auto";
    if !auto && a.flags.proposals > 0.0 {
        anyhow::bail!(
            "with --objects, --proposals re-seeds objects from the scene search's candidates: \
             give --init auto"
        );
    }
    let given = if auto {
        None
    } else {
        Some(poses_per_object(&a.init, "--init", kinds.len())?)
    };
    let truth = a
        .obs
        .truth
        .as_deref()
        .map(|t| poses_per_object(t, "--truth", kinds.len()))
        .transpose()?;
    let observed = a.obs.observed(&ctx)?;
    let background = a.obs.background(&ctx)?;
    let settings = ClutterSettings {
        seed: a.flags.seed,
        sampler: a.flags.sampler,
        warmup: a.flags.warmup,
        steps: a.flags.steps,
        chains: a.flags.chains,
        tau: a
            .flags
            .tau
            .unwrap_or(softpose_eval::refine::DEFAULT_TAU_FULL),
        leapfrog: a.flags.leapfrog,
        proposals: a.flags.proposals,
        ..ClutterSettings::default()
    };
    let _out = super::prepare_output(&a.out, a.force)?;
    let mut bench = ClutterBench::new(&ctx.config, kinds.clone(), ctx.gpu()?)?;
    bench.set_background(&background)?;
    let (starts, search) = match given {
        Some(g) => (g, None),
        None => {
            let found = bench.search(&observed, &search_settings)?;
            say!(
                "scene search: {} silhouettes, {} soft renders, {} settles in {:.1} s; meanL1 at \
                 the starts {:.3}",
                found.silhouettes,
                found.renders,
                found.settles,
                found.seconds,
                found.loss
            );
            (found.starts.clone(), Some(found))
        }
    };
    let answer = bench.refine_from(
        &settings,
        &observed,
        &starts,
        search.as_ref().map(|f| &f.candidates),
        0,
    )?;
    say!(
        "{} blocks, {} objects ({} warm-up + {} steps, {} chains): meanL1 {:.3} -> {:.3}, \
         acceptance {:.2}, {} renders in {:.1} s",
        a.flags.sampler.name(),
        kinds.len(),
        a.flags.warmup,
        a.flags.steps,
        a.flags.chains,
        answer.loss_start,
        answer.loss,
        answer.acceptance,
        answer.renders,
        answer.seconds
    );
    let camera = *bench.camera();
    let found = bench.detect(&observed, &background, &answer.poses, a.flags.min_explained)?;
    let mut objects = vec![];
    let mut csv = format!("{BOP_RESULTS_HEADER}\n");
    for (o, k) in kinds.iter().enumerate() {
        let pose = answer.poses[o];
        let errors = truth.as_ref().map(|t| bench.errors(o, &pose, &t[o]));
        match &errors {
            Some((e, add)) => say!(
                "{:<16} {pose}  position error {:.4} m, rotation error {:.3} rad, ADD(-S) {:.4} m",
                k.name,
                e.position,
                rotation_error_of(k, e),
                add
            ),
            None => say!("{:<16} {pose}", k.name),
        }
        objects.push(json!({
            "name": k.name,
            "obj_id": k.obj_id,
            "start": starts[o],
            "pose": pose,
            "errors": errors.map(|(e, add)| json!({"pose": e, "add": add})),
            "detection": found[o],
        }));
        if !found[o].found {
            say!(
                "{:<16} not found: its visible part explains {:.2} of the image's difference \
                 from the empty scene (--min-explained {}); no BOP line",
                k.name,
                found[o].explained,
                a.flags.min_explained
            );
            continue;
        }
        let bop = BopResult {
            scene_id,
            im_id,
            obj_id: k.obj_id,
            score: (-answer.loss).exp(),
            gt: BopGt {
                obj_id: k.obj_id,
                ..BopGt::new(&camera, &pose)
            },
            time: answer.seconds,
        };
        csv += &bop.csv_line();
        csv.push('\n');
    }
    let report = json!({
        "objects": objects,
        "settings": settings,
        "search": search,
        "loss_start": answer.loss_start,
        "loss": answer.loss,
        "renders": answer.renders,
        "settles": answer.settles,
        "seconds": answer.seconds,
        "acceptance": answer.acceptance,
    });
    std::fs::write(
        a.out.join("report.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    let panel = bench.panel_of(&observed, &starts, &answer.poses)?;
    panel.save_png(&a.out.join("panel.png"))?;
    if !found.iter().any(|d| d.found) {
        anyhow::bail!(
            "no object found: no answer explains --min-explained {} of the image's difference \
             from the empty scene over the pixels it covers (is the object in the image, and \
             --background its empty scene?); {}/report.json and panel.png were written, no BOP \
             results",
            a.flags.min_explained,
            a.out.display()
        );
    }
    let csv_name = format!("softpose-{}_user-test.csv", a.flags.sampler.name());
    std::fs::write(a.out.join(&csv_name), csv)?;
    say!(
        "wrote {0}/report.json, {0}/{csv_name} (BOP results, one line per object) and \
         {0}/panel.png (observed | start | answer)",
        a.out.display()
    );
    Ok(())
}
