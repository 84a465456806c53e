//! Refining a start pose against an observation with one of the samplers.

use serde::{Deserialize, Serialize};
use softpose_core::{Pose, rng};
use softpose_sampler::{
    Chain, DataDriven, GaussianMixture, Hmc, Kernel, Mala, Mh, ModeJump, run_chains_until,
};

use crate::candidates::Mode;
use crate::target::{Coordinates, Likelihood, PoseTarget, TargetStats};

use crate::{Error, Result};
use softpose_render::{Light, SoftRenderer};

/// Which sampler refines.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum SamplerKind {
    /// Random-walk Metropolis-Hastings, the write-up's proposal.
    Mh,
    /// Metropolis-adjusted Langevin.
    Mala,
    /// Hamiltonian Monte Carlo.
    Hmc,
}

impl SamplerKind {
    /// Every sampler, in table order.
    pub const ALL: [SamplerKind; 3] = [SamplerKind::Mh, SamplerKind::Mala, SamplerKind::Hmc];

    /// Lower-case name, as in tables, CSV files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            SamplerKind::Mh => "mh",
            SamplerKind::Mala => "mala",
            SamplerKind::Hmc => "hmc",
        }
    }

    /// A sampler by name: mh, mala or hmc (any case, surrounding spaces ignored).
    pub fn parse(s: &str) -> Result<SamplerKind> {
        match s.trim().to_ascii_lowercase().as_str() {
            "mh" => Ok(SamplerKind::Mh),
            "mala" => Ok(SamplerKind::Mala),
            "hmc" => Ok(SamplerKind::Hmc),
            other => Err(Error::Usage(format!(
                "unknown sampler {other:?}: use mh, mala or hmc"
            ))),
        }
    }

    /// A list like "mh,mala,hmc" or "all".
    pub fn parse_list(s: &str) -> Result<Vec<SamplerKind>> {
        if s.trim() == "all" {
            return Ok(Self::ALL.to_vec());
        }
        let v = s.split(',').map(Self::parse).collect::<Result<Vec<_>>>()?;
        if v.is_empty() {
            return Err(Error::Usage("no sampler given".into()));
        }
        Ok(v)
    }
}

/// Default probability of a half-turn yaw jump per iteration (lying mode): off, because the
/// flipped pose that fits best is also shifted along the can's axis (the label's red end must
/// land on red), so a jump in yaw alone lands 4.5 cm off and should rarely be accepted (not
/// measured); spread starts, which were measured, do the job.
pub const DEFAULT_JUMP: f64 = 0.0;

/// Default probability of a data-driven proposal per iteration (see [`proposal_mixture`]): off.
pub const DEFAULT_PROPOSALS: f64 = 0.0;

/// How many of the start search's distinct modes the data-driven proposal mixes.
pub const PROPOSAL_MODES: usize = 8;

/// Default likelihood temperature: log p = -meanL1 / tau. The write-up's is 1; at 1 a 100-step
/// chain barely concentrates (meanL1 differences between good and bad poses are about 1), and
/// 0.03 gave the lowest errors of 1, 0.1 and 0.03 in a 10-trial pilot (docs/RESULTS.md).
pub const DEFAULT_TAU: f64 = 0.03;

/// Default likelihood temperature in full mode: 0.01. The roll about the can's axis shows only
/// in the label, whose meanL1 rises by just 0.02-0.06 over a 0.3 rad roll (with a second dip
/// there), so at 0.03 chains wander in roll; 0.01 kept the roll, by a pilot on seeds 0 and 1
/// (docs/RESULTS.md, "Full 6-DoF").
pub const DEFAULT_TAU_FULL: f64 = 0.01;

/// The default temperature for coordinates `c` (`Auto`: lying's; see
/// [`RefineSettings::for_start`]).
pub fn default_tau(c: Coordinates) -> f64 {
    match c {
        Coordinates::Lying | Coordinates::Planar | Coordinates::Auto => DEFAULT_TAU,
        Coordinates::Full => DEFAULT_TAU_FULL,
    }
}

/// Default chains per refinement: two, started half a turn apart in yaw.
pub const DEFAULT_CHAINS: usize = 2;

/// [`base_kernel`], mixed in lying mode with half-turn yaw jumps of probability `jump`
/// (see `softpose_sampler::ModeJump`; 0 gives the plain kernel).
pub fn kernel(
    kind: SamplerKind,
    leapfrog: usize,
    coords: Coordinates,
    jump: f64,
) -> Box<dyn Kernel> {
    let k = base_kernel(kind, leapfrog, coords);
    if jump > 0.0 && coords != Coordinates::Full {
        Box::new(ModeJump::new(k, 2, std::f64::consts::PI, jump))
    } else {
        k
    }
}

/// Full-mode MH's step per translation axis (m). The write-up has no 6-DoF proposal; its lying
/// scales (0.032 m, 0.89 rad) accepted 3-15 % of 6-DoF moves and turned half the starts further
/// from the truth (docs/RESULTS.md, "Full 6-DoF"), so full mode steps like MALA's scales.
pub const FULL_MH_STEP_M: f64 = 0.003;
/// Full-mode MH's step per rotation-tangent axis (rad).
pub const FULL_MH_STEP_RAD: f64 = 0.05;

/// The local kernels' scale per coordinate: 3 mm per translation axis, 0.1 rad per angle.
fn local_scale(coords: Coordinates) -> Vec<f64> {
    match coords {
        Coordinates::Planar => vec![0.003, 0.003, 0.1],
        Coordinates::Lying => vec![0.003, 0.003, 0.1, 0.1],
        Coordinates::Full | Coordinates::Auto => vec![0.003, 0.003, 0.003, 0.1, 0.1, 0.1],
    }
}

/// The kernel of a sampler with its default scales: planar (m, m, rad), lying (m, m, rad,
/// rad), full (m x3, rad x3). Planar MH is the write-up's; lying MH moves translation, yaw or
/// roll with probability 1/3 each, roll with the write-up's yaw step. Full-mode MH moves
/// translation or rotation with probability 1/2 each, by [`FULL_MH_STEP_M`] and
/// [`FULL_MH_STEP_RAD`] per axis.
pub fn base_kernel(kind: SamplerKind, leapfrog: usize, coords: Coordinates) -> Box<dyn Kernel> {
    let scale = local_scale(coords);
    match (kind, coords) {
        (SamplerKind::Mh, Coordinates::Planar) => Box::new(Mh::write_up()),
        (SamplerKind::Mh, Coordinates::Lying) => {
            let mut mh = Mh::write_up();
            let yaw_step = mh.blocks[1].1.clone();
            mh.blocks.push((vec![3], yaw_step));
            Box::new(mh)
        }
        (SamplerKind::Mh, Coordinates::Full | Coordinates::Auto) => Box::new(Mh {
            blocks: vec![
                (vec![0, 1, 2], vec![FULL_MH_STEP_M; 3]),
                (vec![3, 4, 5], vec![FULL_MH_STEP_RAD; 3]),
            ],
        }),
        (SamplerKind::Mala, _) => Box::new(Mala::new(scale, 0.5)),
        (SamplerKind::Hmc, _) => Box::new(Hmc::new(scale, 0.3, leapfrog)),
    }
}

/// How to refine.
#[derive(Clone, Debug, Serialize)]
pub struct RefineSettings {
    /// Not serialised: the experiment's and comparison's configs, which embed these settings,
    /// list their samplers.
    #[serde(skip)]
    pub sampler: SamplerKind,
    /// Warm-up iterations per chain, during which MALA's and HMC's step sizes adapt (default 20).
    pub warmup: usize,
    /// Iterations per chain after warm-up, kept as draws (default 100).
    pub steps: usize,
    /// Chains, advanced together (one batched render per round). In lying mode chain c starts
    /// at the start's yaw plus c 2 pi / chains: local moves from one yaw reach the truth or the
    /// silhouette's half-turn twin, so two chains half a turn apart reach both.
    pub chains: usize,
    /// log p = -meanL1 / tau.
    pub tau: f64,
    /// Leapfrog steps per HMC iteration (default 4; the other samplers ignore it).
    pub leapfrog: usize,
    /// Probability of a half-turn yaw jump per iteration (lying mode).
    pub jump: f64,
    /// Probability per iteration of a data-driven proposal drawn around the start search's
    /// modes (see [`proposal_mixture`]; default [`DEFAULT_PROPOSALS`]).
    pub proposals: f64,
    /// Which pose coordinates the chains move (default [`Coordinates::Lying`]).
    pub coordinates: Coordinates,
}

/// Most warm-up plus steps per chain: a chain keeps every state, and at the renders per second
/// of a CPU machine a million iterations already take days.
pub const MAX_ITERATIONS: usize = 1_000_000;
/// Most chains per refinement (every round renders all of them in one batch).
pub const MAX_CHAINS: usize = 256;
/// Most leapfrog steps per HMC iteration.
pub const MAX_LEAPFROG: usize = 1_000;

impl Default for RefineSettings {
    /// MALA, 20 warm-up + 100 steps, [`DEFAULT_CHAINS`] chains, lying coordinates and their
    /// [`default_tau`], 4 leapfrog steps (HMC), no yaw jumps.
    fn default() -> Self {
        RefineSettings {
            sampler: SamplerKind::Mala,
            warmup: 20,
            steps: 100,
            chains: DEFAULT_CHAINS,
            tau: default_tau(Coordinates::Lying),
            leapfrog: 4,
            jump: DEFAULT_JUMP,
            proposals: DEFAULT_PROPOSALS,
            coordinates: Coordinates::Lying,
        }
    }
}

impl RefineSettings {
    /// The settings for chains from `start`: [`Coordinates::Auto`] resolved (see
    /// [`Coordinates::for_start`]), and when that gives full coordinates `tau` scaled by
    /// [`DEFAULT_TAU_FULL`] / [`DEFAULT_TAU`], the defaults' ratio (`tau` is lying's under auto).
    pub fn for_start(&self, start: &Pose) -> RefineSettings {
        if self.coordinates != Coordinates::Auto {
            return self.clone();
        }
        let coordinates = self.coordinates.for_start(start);
        let tau = match coordinates {
            Coordinates::Full => self.tau * DEFAULT_TAU_FULL / DEFAULT_TAU,
            _ => self.tau,
        };
        RefineSettings {
            coordinates,
            tau,
            ..self.clone()
        }
    }

    /// Checks every setting is in range: at least one step, chain and leapfrog step, at most
    /// [`MAX_ITERATIONS`], [`MAX_CHAINS`] and [`MAX_LEAPFROG`], `jump` in [0, 1] and a positive
    /// finite `tau`.
    pub fn validate(&self) -> Result<()> {
        if self.steps == 0 || self.chains == 0 || self.leapfrog == 0 {
            return Err(Error::Settings(
                "steps, chains and leapfrog must be at least 1".into(),
            ));
        }
        if self.steps.saturating_add(self.warmup) > MAX_ITERATIONS {
            return Err(Error::Settings(format!(
                "warm-up plus steps is {}, more than the {MAX_ITERATIONS} a chain may run",
                self.steps as u128 + self.warmup as u128
            )));
        }
        if self.chains > MAX_CHAINS || self.leapfrog > MAX_LEAPFROG {
            return Err(Error::Settings(format!(
                "{} chains and {} leapfrog steps: at most {MAX_CHAINS} chains and \
                 {MAX_LEAPFROG} leapfrog steps",
                self.chains, self.leapfrog
            )));
        }
        if !(0.0..=1.0).contains(&self.proposals) {
            return Err(Error::Settings(format!(
                "the data-driven proposal probability must be in [0, 1], got {}",
                self.proposals
            )));
        }
        if !(0.0..=1.0).contains(&self.jump) {
            return Err(Error::Settings(format!(
                "jump probability must be in [0, 1], got {}",
                self.jump
            )));
        }
        if !(self.tau.is_finite() && self.tau > 0.0) {
            return Err(Error::Settings(format!(
                "tau must be a positive number, got {}",
                self.tau
            )));
        }
        Ok(())
    }
}

/// The best state so far after one iteration (all chains together).
#[derive(Clone, Debug, Serialize)]
pub struct TracePoint {
    /// Iterations done, warm-up included (from 1).
    pub iteration: usize,
    /// Evaluations so far, summed over chains: all of them, and those with a gradient.
    pub density_evals: usize,
    /// Of `density_evals`, those that also computed the gradient.
    pub grad_evals: usize,
    /// Wall time since the run began (s).
    pub seconds: f64,
    /// Soft meanL1 (0-255) of the best state.
    pub best_mean_l1: f64,
    /// Settled pose of the best state.
    pub best: Pose,
}

/// What [`refine`] returns.
pub struct Refined {
    /// Settled pose of the highest-density state: the answer.
    pub answer: Pose,
    /// Soft meanL1 (0-255) of the answer.
    pub answer_mean_l1: f64,
    /// Soft meanL1 (0-255) of the first start (infinite if it settles outside the bin).
    pub start_mean_l1: f64,
    /// Every chain's warm-up and draws.
    pub chains: Vec<Chain>,
    /// The coordinates the chains moved.
    pub coordinates: Coordinates,
    /// What the target did over the run.
    pub stats: TargetStats,
    /// Wall time of the sampling (s).
    pub seconds: f64,
    /// The best state after each iteration; iterations before any state settled in the bin are left
    /// out.
    pub trace: Vec<TracePoint>,
}

/// The data-driven proposal of a chain on `target`: a mixture of Gaussians at the coordinates
/// of each pose of `modes` (the start search's best distinct candidates and the network's most
/// probable turns, see [`crate::candidates::Found::modes`]) with their weights, with 1.5 times
/// the local kernels' scales (see [`base_kernel`]); yaw and roll wrap. `None` without modes.
pub fn proposal_mixture(target: &PoseTarget, modes: &[Mode]) -> Result<Option<GaussianMixture>> {
    if modes.is_empty() {
        return Ok(None);
    }
    let coords = target.coordinates_kind();
    let stds: Vec<f64> = local_scale(coords).iter().map(|v| 1.5 * v).collect();
    let tau = std::f64::consts::TAU;
    let periods = match coords {
        Coordinates::Lying => vec![None, None, Some(tau), Some(tau)],
        Coordinates::Planar => vec![None, None, Some(tau)],
        Coordinates::Full | Coordinates::Auto => vec![None; 6],
    };
    let means: Vec<Vec<f64>> = modes.iter().map(|m| target.coordinates(&m.pose)).collect();
    let weights = modes.iter().map(|m| m.weight).collect();
    let mixture = GaussianMixture::new(weights, means, vec![stds; modes.len()])
        .and_then(|m| m.with_periods(periods))
        .map_err(|e| Error::Settings(e.to_string()))?;
    Ok(Some(mixture))
}

/// Runs the chains on `target` (which holds the observation) from `starts`: one pose per
/// chain (scored starts), or a single pose that every chain starts from, spread evenly in yaw
/// in lying and planar coordinates; `stop` may end the run after any iteration. With
/// `s.proposals` above 0 every chain's kernel is mixed with data-driven proposals around
/// `modes` (see [`proposal_mixture`]; none when `modes` is empty).
pub fn refine(
    target: &mut PoseTarget,
    starts: &[Pose],
    modes: &[Mode],
    s: &RefineSettings,
    seed: u64,
    stop: &mut dyn FnMut(&[Chain]) -> bool,
) -> Result<Refined> {
    s.validate()?;
    if !(starts.len() == 1 || starts.len() == s.chains) {
        return Err(Error::Settings(format!(
            "{} start poses for {} chains: give one, or one per chain",
            starts.len(),
            s.chains
        )));
    }
    // The target's coordinates and temperature rule (`s` may say `Auto`).
    let coords = target.coordinates_kind();
    let u0 = target.coordinates(&starts[0]);
    let mixture = if s.proposals > 0.0 {
        proposal_mixture(target, modes)?
    } else {
        None
    };
    let mut boxed: Vec<Box<dyn Kernel>> = (0..s.chains)
        .map(|_| {
            let k = kernel(s.sampler, s.leapfrog, coords, s.jump);
            match &mixture {
                Some(m) => Box::new(DataDriven::new(k, m.clone(), s.proposals)) as Box<dyn Kernel>,
                None => k,
            }
        })
        .collect();
    let mut kernels: Vec<&mut dyn Kernel> = boxed
        .iter_mut()
        .map(|k| k.as_mut() as &mut dyn Kernel)
        .collect();
    let mut rngs: Vec<_> = (0..s.chains).map(|c| rng::seeded(seed, c as u64)).collect();
    let t0 = std::time::Instant::now();
    let starts: Vec<Vec<f64>> = (0..s.chains)
        .map(|c| {
            if starts.len() > 1 {
                return target.coordinates(&starts[c]);
            }
            let mut u = u0.clone();
            if coords != Coordinates::Full {
                u[2] += std::f64::consts::TAU * c as f64 / s.chains as f64;
            }
            u
        })
        .collect();
    let chains = run_chains_until(
        &mut kernels,
        target,
        &starts,
        s.warmup,
        s.steps,
        &mut rngs,
        stop,
    )
    .map_err(Error::Sampler)?;
    let seconds = t0.elapsed().as_secs_f64();
    if let Some(e) = &target.last_error {
        return Err(Error::Render(format!(
            "the renderer failed on {} proposals: {e}",
            target.stats.render_errors
        )));
    }
    let start_lp = softpose_sampler::Density::log_density(target, &u0);
    let tau = target.tau();
    // Best-so-far trace over iterations, all chains together.
    let iterations = chains
        .iter()
        .map(|c| c.warmup.len() + c.draws.len())
        .max()
        .unwrap_or(0);
    let mut trace = Vec::with_capacity(iterations);
    // Every chain's start is a state seen (already evaluated, so these are cache hits).
    let mut best: Option<(f64, Vec<f64>)> = None;
    for u in &starts {
        let lp = softpose_sampler::Density::log_density(target, u);
        if lp.is_finite() && best.as_ref().is_none_or(|(b, _)| lp > *b) {
            best = Some((lp, u.clone()));
        }
    }
    for it in 0..iterations {
        let (mut de, mut ge, mut secs) = (0, 0, 0.0f64);
        for c in &chains {
            if let Some(r) = c.warmup.iter().chain(&c.draws).nth(it) {
                de += r.density_evals;
                ge += r.grad_evals;
                secs = secs.max(r.seconds);
                if r.log_p.is_finite() && best.as_ref().is_none_or(|(lp, _)| r.log_p > *lp) {
                    best = Some((r.log_p, r.x.clone()));
                }
            }
        }
        if let Some((lp, x)) = &best
            && let Some(pose) = target.settled(x)
        {
            trace.push(TracePoint {
                iteration: it + 1,
                density_evals: de,
                grad_evals: ge,
                seconds: secs,
                best_mean_l1: -lp * tau,
                best: pose,
            });
        }
    }
    let (best_lp, best_x) = best.ok_or_else(|| {
        Error::NoStart("every state of every chain left the bin; start closer to the object".into())
    })?;
    let answer = target
        .settled(&best_x)
        .ok_or_else(|| Error::NoStart("the best state has no settled pose".into()))?;
    Ok(Refined {
        answer,
        answer_mean_l1: -best_lp * tau,
        start_mean_l1: -start_lp * tau,
        chains,
        coordinates: coords,
        stats: target.stats,
        seconds,
        trace,
    })
}

/// Largest soft size of the polish stage: its renders cost about four times the first stage's
/// at the default 160x120.
pub const POLISH_MAX: (u32, u32) = (320, 240);

/// `config` as the polish stage renders it: the soft size at [`polish_size`] of the camera, and
/// every triangle sampling its own mip level (`soft.per_triangle_mips`), so that an upright
/// can's lid shows its tab; `None` when the camera gives no size other than the soft size.
pub fn polish_config(
    config: &softpose_core::SceneConfig,
) -> Result<Option<softpose_core::SceneConfig>> {
    let Some((w, h)) = polish_size(&config.camera()?.intrinsics) else {
        return Ok(None);
    };
    if (w, h) == (config.soft.width, config.soft.height) {
        return Ok(None);
    }
    let mut out = config.clone();
    (out.soft.width, out.soft.height) = (w, h);
    out.soft.per_triangle_mips = true;
    Ok(Some(out))
}

/// Edge sharpness (px^2) of the polish scan's renders (`soft.sigma` is 0.5 by default): the
/// camera's raster image has hard edges, and a blurred rim hides the narrow band of label that
/// is all an upright can on its lid shows of its heading (docs/history/any-orientation.md).
/// Chosen on seed 15's upright scenes.
pub const SCAN_SIGMA: f64 = 0.05;

/// `polish` (a [`polish_config`]) as the polish stage's turn scan renders it: mip levels by view
/// (`soft.view_mips`, in place of the per-triangle levels) and edges at [`SCAN_SIGMA`]. Forward
/// renders only: it has no gradient, and the chains keep `polish`.
pub fn scan_config(polish: &softpose_core::SceneConfig) -> softpose_core::SceneConfig {
    let mut out = polish.clone();
    out.soft.view_mips = true;
    out.soft.per_triangle_mips = false;
    out.soft.sigma = SCAN_SIGMA;
    out
}

/// The polish stage's soft size: the camera's size divided by the smallest whole number that
/// gives at most [`POLISH_MAX`]; `None` when no divisor does.
pub fn polish_size(camera: &softpose_core::camera::Intrinsics) -> Option<(u32, u32)> {
    (1..=64u32)
        .find(|k| {
            camera.width.is_multiple_of(*k)
                && camera.height.is_multiple_of(*k)
                && camera.width / k <= POLISH_MAX.0
                && camera.height / k <= POLISH_MAX.1
        })
        .map(|k| (camera.width / k, camera.height / k))
}

/// Turns of the polish stage's scan (see [`turn_scan`]): 5 degrees apart. The start search
/// places candidates 30 degrees apart at its size, and its chains do not always cross the
/// label's local optima in between; an upright can's tab moves about a pixel in 5 degrees
/// (docs/history/any-orientation.md).
pub const DEFAULT_POLISH_TURNS: usize = 72;

/// A pose [`polish`] is given besides the answer has its turns scanned when it stands farther
/// than this from the answer (m).
const ALSO_SCANNED: f64 = 1e-3;

/// `pose` turned about the object's own axis (its z) by 2 pi k / `turns`, k = 0..`turns`, then
/// the same flipped end for end (half a turn about its x): 2 `turns` poses, `pose` first. The
/// shape of a body of revolution is the same in all of them, so they differ by the texture.
pub fn turned(pose: &Pose, turns: usize) -> Vec<Pose> {
    use nalgebra::{UnitQuaternion, Vector3};
    let flip = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let mut out = Vec::with_capacity(2 * turns);
    for end in [UnitQuaternion::identity(), flip] {
        for k in 0..turns {
            let turn = UnitQuaternion::from_axis_angle(
                &Vector3::z_axis(),
                std::f64::consts::TAU * k as f64 / turns as f64,
            );
            let q = pose.rotation() * end * turn;
            out.push(Pose::from_parts(pose.translation(), q).expect("a finite pose turned"));
        }
    }
    out
}

/// Scores [`turned`]`(answer, turns)` on `target` in one batched forward render: the settled
/// poses and their meanL1 (0-255), best first; those that left the bin are left out.
pub fn turn_scan(target: &mut PoseTarget, answer: &Pose, turns: usize) -> Vec<(Pose, f64)> {
    scored(target, &turned(answer, turns.max(1)))
}

/// `poses` scored on `target` in one batched forward render: settled, with their meanL1
/// (0-255), best first; those that left the bin are left out.
fn scored(target: &mut PoseTarget, poses: &[Pose]) -> Vec<(Pose, f64)> {
    let us: Vec<Vec<f64>> = poses.iter().map(|p| target.coordinates(p)).collect();
    let scores = softpose_sampler::Density::evaluate_batch(target, &us, false);
    let tau = target.tau();
    let mut out: Vec<(Pose, f64)> = us
        .iter()
        .zip(scores)
        .filter(|(_, (lp, _))| lp.is_finite())
        .filter_map(|(u, (lp, _))| target.settled(u).map(|p| (p, -lp * tau)))
        .collect();
    out.sort_by(|a, b| a.1.total_cmp(&b.1));
    out
}

/// What the polish stage needs to fit the object's appearance again at its scan's turns: the
/// exposure-matched observation and the empty scene, both at the camera's size (see
/// [`crate::appearance::match_background`]), and the renderer of the scan.
pub struct Refit<'a> {
    /// The observation with the whole image's exposure undone.
    pub observed: &'a softpose_core::RgbaImage,
    /// The first stage's observation (its appearance undone as well; the camera's size): an
    /// end change must win against it too (see [`polish`]).
    pub first: &'a softpose_core::RgbaImage,
    /// The empty scene.
    pub background: &'a softpose_core::RgbaImage,
    /// Renders the scanned turns, at the target's size and under its light (a renderer of
    /// [`scan_config`]); `None`: the target's renderer does.
    pub scanner: Option<&'a mut SoftRenderer>,
    /// The lights the scan ranks again when it cannot tell the turn under the target's (see
    /// [`crate::candidates::light_hypotheses`]); empty: none.
    pub lights: &'a [Light],
}

/// What [`polish`] returns.
pub struct Polished {
    /// The polish chains' run; its answer is the stage's.
    pub refined: Refined,
    /// The observation the chains scored against when the appearance was fitted again (the
    /// exposure-matched observation with the new appearance undone); `None` when the target's
    /// was kept.
    pub corrected: Option<softpose_core::RgbaImage>,
    /// How much better (meanL1, 0-255) the scan's chosen turn scored than its rival, the best
    /// scanned pose turned more than [`RIVAL_TURN`] from it: a small margin says the image
    /// barely tells the turn (a can's plain bottom seen from above); negative where the end
    /// check kept a turn that scored worse than one on the other end. `None` without a scan.
    pub turn_margin: Option<f64>,
    /// Poses the scan rendered with their own appearance, and those the silhouette fits
    /// rendered, outside the target's counters (a plain scan renders through the target: its
    /// renders are in `refined.stats` with the chains').
    pub scan_renders: usize,
    /// Of `scan_renders`, those of the silhouette fits ([`crate::silhouette::fit`]).
    pub silhouette_renders: usize,
    /// Passes of the stage: 2 where it ran again from its first answer (see [`polish`]); then
    /// `refined` (but its seconds) and `turn_margin` are the second pass's.
    pub passes: usize,
}

/// A scanned pose is the chosen turn's rival when it is turned more than this from it (rad).
pub const RIVAL_TURN: f64 = 0.5;

/// Below this [`Polished::turn_margin`] (meanL1, 0-255) `refine` says the image barely tells
/// the turn.
pub const CLEAR_TURN_MARGIN: f64 = 0.005;

/// [`Polished::turn_margin`]: `scores[rival] - scores[chosen]` over `poses` turned more than
/// [`RIVAL_TURN`] from `poses[chosen]`; `None` when none is.
fn turn_margin(poses: &[Pose], scores: &[f64], chosen: usize) -> Option<f64> {
    let q = poses[chosen].rotation();
    poses
        .iter()
        .zip(scores)
        .filter(|(p, _)| p.rotation().angle_to(&q) > RIVAL_TURN)
        .map(|(_, l)| l - scores[chosen])
        .min_by(f64::total_cmp)
}

/// The polish stage on `target`, the first stage's likelihood at a finer size:
///
/// 1. a scan of `turns` turns at both ends from `answer` and from each pose of `also` more than
///    1 mm from it (none when `turns` is 0): the start search places a can from its silhouette
///    and the chains can carry it millimetres away while its turn is wrong, so the start's place
///    is scanned too (docs/history/any-orientation.md); with `refit.scanner`, also from those
///    places fitted to the image's silhouette ([`crate::silhouette::fit`]) that lie more than
///    1 mm from every place listed before them: a place fitted to a wrong turn's label hides
///    the right turn;
/// 2. with `refit`, every scanned turn rendered again under the target's light with its own
///    appearance fitted (see [`crate::candidates::fitted_renders`]), by `refit.scanner` (the
///    camera's filtering and hard edges, [`scan_config`]) when given: the best turn by that
///    score is the first chain's start (a turn on the other end only if it also wins with the
///    appearance of the best turn on the answer's end and with the first stage's,
///    `refit.first`, or if it also wins with its appearance priced: see
///    [`APPEARANCE_PRICE`]), and the target's observation becomes the observation corrected by
///    the appearance fitted at the chosen turn under the chains' light (step 3; the
///    empirical-Bayes plug-in of the start search, made again at the finer size: a light and
///    appearance fitted at a wrong turn keep that turn ahead,
///    docs/history/any-orientation.md); without it the plain scan's best starts the first chain;
/// 3. the lights of `refit.lights` ranked at that scan's [`LIGHT_TURNS`] best distinct turns,
///    and, where its margin is under [`WIDE_LIGHT_MARGIN`], at turns all round the chosen one;
///    where the best light's best turn is not the scan's choice, every turn is scanned again
///    under that light and its choice taken if it scores better (the first stage chose its
///    light at a coarser size, where the label's detail that fits a light is not drawn: Drake's
///    blurred overhead/009 ends 0.93 rad off under the first stage's light, 0.17 with its turn
///    chosen under the one ranked again). The chains run under the first stage's light, with
///    the appearance fitted under it at the chosen turn, or under the ranked light where it
///    refits that turn plainly and more plainly ([`PLAIN_LIGHT_FIT`]);
/// 4. `s.chains` chains of `steps` steps (at most `s.steps`, plus a third as many warm-up
///    steps, no data-driven proposals): the first from the scan's best (where it is turned
///    more than [`RIVAL_TURN`] from `answer`, at a place searched for its turn:
///    [`PLACE_STEPS`]), the others from `answer`, so a scan misled by the answer's position
///    error cannot take the stage away from it (all from `answer` without a scan).
///
/// The answer is the best state seen under the stage's likelihood, every chain's start
/// included, so with two or more chains it never scores worse than `answer` there; except that
/// with a scanner, a chain's best turned more than [`RIVAL_TURN`] from it and scoring within
/// [`JUDGE_TIE`] of it is scored against it by the scanner (own appearance), and the better of
/// them is the answer: the chains' soft model cannot tell the heading of a can on its lid.
///
/// Where the refit scan's margin is under [`WIDE_LIGHT_MARGIN`] and the answer stands more than
/// [`SCAN_AGAIN_MOVE`] from the scanned place, steps 1-4 run once more from that answer (no
/// pose of `also` scanned; the answer's place fitted to the silhouette is); there the light the
/// first pass's chains ran under takes the first stage's light's part. The stage's answer, chains, margin and `start_mean_l1` (the chains'
/// score of the first chain's start) are the last pass's; its `seconds` and `scan_renders` are
/// both passes'.
#[allow(clippy::too_many_arguments)]
pub fn polish(
    target: &mut PoseTarget,
    answer: &Pose,
    also: &[Pose],
    s: &RefineSettings,
    steps: usize,
    turns: usize,
    refit: Option<Refit<'_>>,
    seed: u64,
) -> Result<Polished> {
    let t0 = std::time::Instant::now();
    let (refit, mut scanner) = match refit {
        Some(mut r) => {
            let sc = r.scanner.take();
            (Some(r), sc)
        }
        None => (None, None),
    };
    let (first, scanned_at) = polish_pass(
        target,
        answer,
        also,
        s,
        steps,
        turns,
        refit.as_ref(),
        scanner.as_deref_mut(),
        seed,
    )?;
    let moved = |p: &Pose| (first.refined.answer.translation() - p.translation()).norm();
    let again = refit.is_some()
        && first.turn_margin.is_some_and(|m| m < WIDE_LIGHT_MARGIN)
        && scanned_at.is_some_and(|p| moved(&p) > SCAN_AGAIN_MOVE);
    if !again {
        return Ok(first);
    }
    let answer = first.refined.answer;
    let (mut second, _) = polish_pass(
        target,
        &answer,
        &[],
        s,
        steps,
        turns,
        refit.as_ref(),
        scanner,
        seed ^ SCAN_AGAIN_SALT,
    )?;
    second.scan_renders += first.scan_renders;
    second.silhouette_renders += first.silhouette_renders;
    second.passes = 2;
    second.corrected = second.corrected.or(first.corrected);
    second.refined.seconds = t0.elapsed().as_secs_f64();
    Ok(second)
}

/// Where the polish scan cannot tell the turn (its margin under [`WIDE_LIGHT_MARGIN`]) and the
/// stage's answer stands more than this (metres) from the scanned place, the stage runs again
/// from its answer: the first stage places a can to about a millimetre, and a lid's tab
/// misplaced by that fits a wrong turn as well as the right one (seed 20 scenes 73 and 89, on
/// their bottom: scanned 1.05 and 1.10 mm from the truth, both a wrong turn; scanned under the
/// scene's light at the chains' answers, 0.25 and 0.30 mm from it, both the truth's, margins
/// 0.017 and 0.019).
pub const SCAN_AGAIN_MOVE: f64 = 0.5e-3;

/// Seeds the chains of the polish stage's second pass (see [`SCAN_AGAIN_MOVE`]).
const SCAN_AGAIN_SALT: u64 = 0x5ca9_a6a1;

/// One pass of [`polish`]: the stage, and the scanned pose its first chain started from (`None`
/// without a refit scan).
#[allow(clippy::too_many_arguments)]
fn polish_pass(
    target: &mut PoseTarget,
    answer: &Pose,
    also: &[Pose],
    s: &RefineSettings,
    steps: usize,
    turns: usize,
    refit: Option<&Refit<'_>>,
    mut scanner: Option<&mut SoftRenderer>,
    seed: u64,
) -> Result<(Polished, Option<Pose>)> {
    let t0 = std::time::Instant::now();
    let mut best = *answer;
    let mut scanned_at = None;
    let mut corrected = None;
    let mut margin = None;
    let mut scan_renders = 0;
    let mut silhouette_renders = 0;
    // What the scan's model needs to judge the chains' bests: the observation and the empty
    // scene at the stage's size, the first stage's observation, and the stage's light.
    let mut judge = None;
    if turns > 0 {
        let mut places: Vec<Pose> = vec![*answer];
        for p in also {
            if (p.translation() - answer.translation()).norm() > ALSO_SCANNED {
                places.push(*p);
            }
        }
        match refit {
            // The plain scan's scores would be thrown away: settle the turns and render them
            // once, each with its appearance fitted.
            Some(r) if matches!(target.likelihood_mut(), Likelihood::Soft(_)) => {
                // Each place fitted to the silhouette as well: a turn's label fits only at its
                // own place, so a place fitted to a wrong turn hides the right one.
                if let (Some(sc), Likelihood::Soft(soft)) =
                    (scanner.as_deref_mut(), target.likelihood_mut())
                {
                    let obs = sc.model().fit_observation(r.observed)?;
                    let mask = crate::silhouette::mask(&obs, &sc.model().background);
                    let light = soft.model().light;
                    let fits = places
                        .iter()
                        .map(|p| crate::silhouette::fit(target, sc, p, &mask, light))
                        .collect::<Result<Vec<(Pose, usize)>>>()?;
                    for (f, n) in fits {
                        silhouette_renders += n;
                        if places
                            .iter()
                            .all(|p| (p.translation() - f.translation()).norm() > ALSO_SCANNED)
                        {
                            places.push(f);
                        }
                    }
                }
                let scanned: Vec<Pose> = places.iter().flat_map(|p| turned(p, turns)).collect();
                // Each settled pose with its index in `scanned`.
                let (poses, origin): (Vec<Pose>, Vec<usize>) = scanned
                    .iter()
                    .enumerate()
                    .filter_map(|(i, p)| target.settle_pose(p).map(|s| (s, i)))
                    .unzip();
                if let (Likelihood::Soft(soft), false) = (target.likelihood_mut(), poses.is_empty())
                {
                    let first_light = soft.model().light;
                    let (obs, bg) = (
                        soft.model().fit_observation(r.observed)?,
                        soft.model().background.clone(),
                    );
                    let first = soft.model().fit_observation(r.first)?;
                    // The scan's renderer, or the target's.
                    let sc: &mut SoftRenderer = match scanner.as_deref_mut() {
                        Some(sc) => sc,
                        None => &mut *soft,
                    };
                    let render = |sc: &mut SoftRenderer, poses: &[Pose], lights: &[Light]| {
                        crate::candidates::fitted_renders(sc, poses, lights, &obs, &bg)
                    };
                    let fitted = render(sc, &poses, &[first_light])?;
                    scan_renders += poses.len();
                    let mut scan = ScanChoice::new(&fitted, &poses, answer, &first, &obs, &bg);
                    // The light the scan's turn was chosen under.
                    let mut light = first_light;
                    // Another light's appearances: the ranking's best at its best turn, and
                    // every turn's where it was scanned again.
                    let mut ranked_best = None;
                    let mut again = None;
                    // The light hypotheses ranked again at the scan's best distinct turns, and
                    // all round the chosen one where the scan cannot tell the turn: the
                    // first stage ranked them at a coarser size (a grey bottom fixes the light
                    // poorly, and the band of label that shows the turn needs the right one).
                    // Where the best light's best turn is not the scan's, every turn is scanned
                    // again under it, and its choice is taken if it scores better.
                    if r.lights.len() > 1 {
                        let mut at = distinct_turns(&poses, &scan.own, LIGHT_TURNS);
                        if let (Some(k), Some(m)) = (scan.chosen, scan.margin)
                            && m < WIDE_LIGHT_MARGIN
                        {
                            for i in around_turns(&origin, k, turns, WIDE_LIGHT_STEP) {
                                if !at.contains(&i) {
                                    at.push(i);
                                }
                            }
                        }
                        let at_poses: Vec<Pose> = at.iter().map(|&i| poses[i]).collect();
                        // The scan rendered the first stage's light at these turns already.
                        let own = r.lights.iter().position(|l| l.same_as(&first_light));
                        let others: Vec<Light> = (0..r.lights.len())
                            .filter(|&l| Some(l) != own)
                            .map(|l| r.lights[l])
                            .collect();
                        let f_others = render(sc, &at_poses, &others)?;
                        let n = at.len();
                        let ranked =
                            crate::candidates::rank_fitted(r.lights, n, |l, i| match other_render(
                                l, own, n, i,
                            ) {
                                Some(j) => &f_others[j],
                                None => &fitted[at[i]],
                            });
                        scan_renders += n * others.len();
                        ranked_best = ranked
                            .first()
                            .filter(|b| !b.light.same_as(&first_light))
                            .map(|b| (b.light, b.appearance, at[b.at]));
                        if let Some(l) = light_to_rescan(&ranked, &at, &first_light, scan.chosen) {
                            // Its renders at the ranked turns are made; the rest are rendered.
                            let lr = r.lights.iter().position(|h| h.same_as(&l));
                            let mut made: Vec<Option<_>> = f_others.into_iter().map(Some).collect();
                            let mut fitted_l: Vec<Option<_>> =
                                (0..poses.len()).map(|_| None).collect();
                            for (i, &t) in at.iter().enumerate() {
                                if let Some(j) = lr.and_then(|lr| other_render(lr, own, n, i)) {
                                    fitted_l[t] = made[j].take();
                                }
                            }
                            let rest: Vec<usize> = (0..poses.len())
                                .filter(|&t| fitted_l[t].is_none())
                                .collect();
                            let rest_poses: Vec<Pose> = rest.iter().map(|&t| poses[t]).collect();
                            for (t, f) in rest.iter().zip(render(sc, &rest_poses, &[l])?) {
                                fitted_l[*t] = Some(f);
                            }
                            scan_renders += rest.len();
                            let fitted_l: Vec<_> = fitted_l.into_iter().flatten().collect();
                            let other =
                                ScanChoice::new(&fitted_l, &poses, answer, &first, &obs, &bg);
                            if other.best_own() < scan.best_own() {
                                (light, scan) = (l, other);
                            }
                            again = Some((l, fitted_l));
                        }
                    }
                    if let Some(k) = scan.chosen {
                        // The chains run under the first stage's light, or under the light
                        // ranked again where it explains the chosen turn by itself
                        // ([`takes_light`]).
                        let other = match (&again, ranked_best) {
                            (Some((l, f)), _) => Some((*l, f[k].appearance)),
                            (None, Some((l, a, i))) if i == k => Some((l, a)),
                            _ => None,
                        };
                        let (chain_light, look) = match other {
                            Some((l, a)) if takes_light(&a, &fitted[k].appearance) => (l, a),
                            _ => (first_light, fitted[k].appearance),
                        };
                        let c = if look.at_bound() {
                            r.first.clone()
                        } else {
                            crate::appearance::corrected(r.observed, r.background, &look)?
                        };
                        if !chain_light.same_as(&first_light) {
                            soft.set_lighting(
                                chain_light.ambient,
                                chain_light.directional,
                                chain_light.direction,
                            )?;
                        }
                        soft.set_observation(&c)?;
                        best = poses[k];
                        scanned_at = Some(best);
                        corrected = Some(c);
                        margin = scan.margin;
                    }
                    judge = Some((light, obs, bg, first));
                }
            }
            _ => {
                let scanned: Vec<Pose> = places.iter().flat_map(|p| turned(p, turns)).collect();
                let (poses, scores): (Vec<Pose>, Vec<f64>) =
                    scored(target, &scanned).into_iter().unzip();
                if let Some(p) = poses.first() {
                    best = *p;
                    margin = turn_margin(&poses, &scores, 0);
                }
            }
        }
    }
    // The first stage fitted the answer's place to the answer's turn: a scanned turn apart from
    // it starts from a place fitted to its own turn, or the chains' race is not even.
    target.recentre(best);
    if best.rotation().angle_to(&answer.rotation()) > RIVAL_TURN {
        best = fit_place(target, &best, &PLACE_STEPS);
        target.recentre(best);
    }
    let mut starts = vec![*answer; s.chains];
    starts[0] = best;
    let steps = steps.min(s.steps).max(1);
    let settings = RefineSettings {
        warmup: steps.div_ceil(3),
        steps,
        proposals: 0.0,
        ..s.clone()
    };
    let mut refined = refine(target, &starts, &[], &settings, seed, &mut |_| false)?;
    // The chains' likelihood does not tell every turn the scan's model tells (a can on its lid):
    // when a chain's best stands turned apart from the answer, the scan's model picks.
    if let (Some(sc), Some((light, obs, bg, first))) = (scanner, &judge) {
        let tau = target.tau();
        let mut bests: Vec<(Pose, f64)> = vec![(refined.answer, refined.answer_mean_l1)];
        for c in &refined.chains {
            let top = c
                .warmup
                .iter()
                .chain(&c.draws)
                .filter(|r| r.log_p.is_finite())
                .max_by(|a, b| a.log_p.total_cmp(&b.log_p));
            if let Some(r) = top
                && -r.log_p * tau < refined.answer_mean_l1 + JUDGE_TIE
                && let Some(p) = target.settled(&r.x)
                && p.rotation().angle_to(&refined.answer.rotation()) > RIVAL_TURN
            {
                bests.push((p, -r.log_p * tau));
            }
        }
        if bests.len() > 1 {
            let poses: Vec<Pose> = bests.iter().map(|b| b.0).collect();
            let fitted = crate::candidates::fitted_renders(sc, &poses, &[*light], obs, bg)?;
            scan_renders += poses.len();
            let own = own_scores(&fitted, first, bg);
            let k = (0..own.len())
                .min_by(|&a, &b| own[a].total_cmp(&own[b]))
                .unwrap_or(0);
            (refined.answer, refined.answer_mean_l1) = bests[k];
        }
    }
    // The stage's time is the scan's and the refit's as well as the chains'.
    refined.seconds = t0.elapsed().as_secs_f64();
    Ok((
        Polished {
            refined,
            corrected,
            turn_margin: margin,
            scan_renders: scan_renders + silhouette_renders,
            silhouette_renders,
            passes: 1,
        },
        scanned_at,
    ))
}

/// The steps (metres, largest first) of the place search for a polish start turned apart from
/// the answer. Seed 27 scene 37, upright: the scan chose the truth's turn
/// (0.007 rad from it) at the first stage's place, fitted to a turn a quarter off and 1.1 mm
/// from the truth's; there the chains' model scores it 0.266 (the truth's place 0.186, the
/// answer's quarter turn 0.212), and 30 steps of MALA did not carry it the millimetre.
pub const PLACE_STEPS: [f64; 3] = [1.0e-3, 0.5e-3, 0.25e-3];

/// Moves of the place search at one step at most.
const PLACE_MOVES: usize = 3;

/// `pose` moved on the floor by a pattern search under `target`'s likelihood: at each of
/// `steps`, its eight neighbours that far along x, y and both diagonals are settled and scored
/// in one batch, and the best is taken while it scores better (at most [`PLACE_MOVES`] times).
fn fit_place(target: &mut PoseTarget, pose: &Pose, steps: &[f64]) -> Pose {
    let Some(mut here) = scored(target, std::slice::from_ref(pose)).pop() else {
        return *pose;
    };
    for &h in steps {
        for _ in 0..PLACE_MOVES {
            let around = crate::silhouette::floor_neighbours(&here.0, h);
            match scored(target, &around).into_iter().next() {
                Some(b) if b.1 < here.1 => here = b,
                _ => break,
            }
        }
    }
    here.0
}

/// A polish chain's best turned apart from the stage's answer is judged by the scan's model only
/// when the chains' likelihood scores it within this of the answer (meanL1): the chains' model
/// cannot tell a can on its lid from its turns (gaps under 0.002 on seed 15's), while a clearly
/// worse state is a wrong mode the scan's free appearance could dress up (foreign image
/// overhead/007, leaning: 3.4 against 2.1).
pub const JUDGE_TIE: f64 = 0.02;

/// What a unit of appearance change ([`crate::appearance::Appearance::change`]) costs in the
/// polish scan's end check (meanL1, 0-255): a turn on the other end wins when its own score
/// plus this times its change is below the same sum for the best turn on the answer's end (a
/// refit at its bounds never wins so). A weak prior on the appearance: an end that needs a
/// stronger appearance to score as well is the less likely one. At 0.05 a change of 0.1 costs
/// the margin at which `refine` warns ([`CLEAR_TURN_MARGIN`]).
///
/// Every scan of the upright strata of seeds 12, 13 and 15-18 whose best turn stood on the
/// other end (docs/history/any-orientation.md):
/// - seed 12 scenes 7 and 65 and seed 18 scene 40: the wrong end scores 0.0011-0.0031 better at
///   changes of 0.30-0.43 against the right end's 0.02-0.15, and loses at a price of 0.012 or
///   more;
/// - seed 16 scene 34 and seed 17 scene 37: the right end refits at 0.005-0.60 and scores
///   0.12-0.43 better than the chosen end, whose refit needs more (0.47-0.91) or ran to its
///   bounds; it wins at any price.
///
/// On Drake's overhead/002, under a warm light no hypothesis matches, the right end at 0.63
/// scores 1.004 and the chosen end at 0.66 scores 1.065: it wins. (The threshold this price
/// replaced, a plain appearance under 0.3, saw neither end as plain and kept the can over.)
pub const APPEARANCE_PRICE: f64 = 0.05;

/// How many of the scan's best distinct turns [`polish`] ranks the lights again at (turns all
/// round the chosen one join them below [`WIDE_LIGHT_MARGIN`]).
pub const LIGHT_TURNS: usize = 4;

/// Below this margin of the polish scan's turn under the first stage's light (meanL1, 0-255; a
/// negative margin, where the end check kept a turn that scored worse, too) the lights are
/// ranked at turns all round the chosen one ([`WIDE_LIGHT_STEP`]) as well as at the scan's
/// [`LIGHT_TURNS`] best distinct turns: under a wrong light the right turn need not be among
/// those, so the right light is never asked there.
///
/// Seed 19 scene 38 (a can on its lid, 14 cm from the point under the camera; the start search's
/// light comes from the side opposite the scene's): under the first stage's light the scan put
/// a quarter turn ahead by 0.0078, and the right turn was not among its best four; under the
/// scene's light, ranked there, the right turn scores 0.082 against that light's 0.164 at the
/// quarter turn (docs/history/any-orientation.md).
pub const WIDE_LIGHT_MARGIN: f64 = 0.01;

/// Where the scan's margin is under [`WIDE_LIGHT_MARGIN`], the lights are also ranked at every
/// this-many-th scanned turn from the chosen one, at its place and both ends: about `2 turns /
/// WIDE_LIGHT_STEP` turns (the default 72 turns: every 30 degrees, 24 turns; where `turns` is
/// not a multiple of it, the gap across turn 0 is shorter).
pub const WIDE_LIGHT_STEP: usize = 6;

/// Indices into the scan's settled poses (`origin[i]`: pose `i`'s index among the scanned
/// poses, `2 turns` per place, see [`turned`]) at the place of pose `k`, both ends, every
/// `step`-th turn from `k`'s.
fn around_turns(origin: &[usize], k: usize, turns: usize, step: usize) -> Vec<usize> {
    let (turns, step) = (turns.max(1), step.max(1));
    let place = |i: usize| origin[i] / (2 * turns);
    let phase = |i: usize| origin[i] % turns % step;
    (0..origin.len())
        .filter(|&i| place(i) == place(k) && phase(i) == phase(k))
        .collect()
}

/// Where light `l`'s render at ranked turn `i` of `n` lies among the renders of every light but
/// `own` (light-major); `None` for `own` itself, whose renders are the scan's.
fn other_render(l: usize, own: Option<usize>, n: usize, i: usize) -> Option<usize> {
    match own {
        Some(o) if l == o => None,
        Some(o) if l > o => Some((l - 1) * n + i),
        _ => Some(l * n + i),
    }
}

/// The light the polish scan scans every turn again under: the best of `ranked` (the light
/// hypotheses ranked at the scan's turns `at`, indices into its poses) when it is not `first`,
/// the scan's light, and its best turn is not the scan's `chosen` one; `None` otherwise, where
/// that light's best of the ranked turns is the scan's choice already.
fn light_to_rescan(
    ranked: &[crate::candidates::RankedLight],
    at: &[usize],
    first: &Light,
    chosen: Option<usize>,
) -> Option<Light> {
    let best = ranked.first()?;
    (!best.light.same_as(first) && at.get(best.at).copied() != chosen).then_some(best.light)
}

/// Whether the polish chains run under another light than the first stage's: where that
/// light's appearance at the scan's chosen turn, `a`, is plain (its
/// [`crate::appearance::Appearance::change`] under [`PLAIN_LIGHT_FIT`]) and plainer than the
/// first stage's light's there, `b` (or `b` ran to its bounds; `a` never may).
fn takes_light(a: &crate::appearance::Appearance, b: &crate::appearance::Appearance) -> bool {
    !a.at_bound() && a.change() < PLAIN_LIGHT_FIT && (b.at_bound() || a.change() < b.change())
}

/// The appearance change under which a light ranked again at the polish size explains the
/// image by itself, and the polish chains take it where it is also plainer than the first
/// stage's light at the chosen turn (see [`polish`]).
///
/// On softpose's own renders the image's light is a hypothesis. In 21 of seed 18's first 48 the
/// answers depended on which light the chains ran under (session 20's binary, always the ranked
/// one, against one that always kept the first stage's). In 17 of them the ranked light
/// refitted the chosen turn more plainly, at changes of 0.007-0.072 (the first stage's light:
/// 0.08-0.55), in the other 4 at 0.12-0.43 (0.04-0.30); docs/results/any/session21/
/// seed18_light_changes.txt. With the chains always under the ranked light the 48 ended at 0.6
/// mm and 0.067 rad, always under the first stage's at 0.8 mm and 0.107 rad (scene 41: 0.10
/// against 2.61 mm).
///
/// No hypothesis is Drake's light: on its lying cans both lights refit at 0.75-0.83
/// (overhead/000 and 008), and the ranked one, which fitted better, placed the cans worse (1.42
/// mm against 0.99 over the 24 images without cast shadows; docs/history/any-orientation.md).
pub const PLAIN_LIGHT_FIT: f64 = 0.15;

/// Up to `n` of `poses`, best `scores` first, each turned more than [`RIVAL_TURN`] from those
/// before it.
fn distinct_turns(poses: &[Pose], scores: &[f64], n: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..poses.len()).collect();
    order.sort_by(|&a, &b| scores[a].total_cmp(&scores[b]));
    let mut out: Vec<usize> = vec![];
    for i in order {
        if out.len() == n {
            break;
        }
        let q = poses[i].rotation();
        if out
            .iter()
            .all(|&j| poses[j].rotation().angle_to(&q) > RIVAL_TURN)
        {
            out.push(i);
        }
    }
    out
}

/// `f` scored with the first stage's appearance (against `first`, its observation with that
/// appearance undone).
fn on_first_appearance(
    f: &crate::candidates::Fitted,
    first: &softpose_core::RgbaImage,
    bg: &softpose_core::RgbaImage,
) -> f64 {
    f.mean_l1_with(&crate::appearance::Appearance::IDENTITY, first, bg)
}

/// Each render's score with its own appearance, except that one whose fit ran to its bounds
/// keeps the first stage's appearance.
fn own_scores(
    fitted: &[crate::candidates::Fitted],
    first: &softpose_core::RgbaImage,
    bg: &softpose_core::RgbaImage,
) -> Vec<f64> {
    fitted
        .iter()
        .map(|f| {
            if f.appearance.at_bound() {
                on_first_appearance(f, first, bg)
            } else {
                f.mean_l1
            }
        })
        .collect()
}

/// One light's scan of the polish stage: each turn's own score, the turn [`pick_turn`] chooses
/// and its [`turn_margin`].
struct ScanChoice {
    own: Vec<f64>,
    chosen: Option<usize>,
    margin: Option<f64>,
}

impl ScanChoice {
    /// `fitted[i]` is `poses[i]` rendered with its own appearance against `obs`; `first` is the
    /// first stage's observation (its appearance undone) at the same size.
    fn new(
        fitted: &[crate::candidates::Fitted],
        poses: &[Pose],
        answer: &Pose,
        first: &softpose_core::RgbaImage,
        obs: &softpose_core::RgbaImage,
        bg: &softpose_core::RgbaImage,
    ) -> ScanChoice {
        let bounded: Vec<bool> = fitted.iter().map(|f| f.appearance.at_bound()).collect();
        let on_first = |i: usize| on_first_appearance(&fitted[i], first, bg);
        // Turn i scored with turn j's appearance.
        let with = |i: usize, j: usize| {
            if bounded[j] {
                on_first(i)
            } else {
                fitted[i].mean_l1_with(&fitted[j].appearance, obs, bg)
            }
        };
        let own = own_scores(fitted, first, bg);
        let flipped: Vec<bool> = poses
            .iter()
            .map(|p| p.axis().dot(&answer.axis()) < 0.0)
            .collect();
        // The other end wins under both appearances (fitted at the answer's end), or it wins
        // once each turn pays for the appearance it needs: an end that only scores as well
        // under a stronger appearance is the less likely one.
        let priced = |i: usize| priced(own[i], &fitted[i].appearance);
        let chosen = pick_turn(&own, &flipped, |k, j| {
            (with(k, j) < own[j] && on_first(k) < on_first(j)) || priced(k) < priced(j)
        });
        let margin = chosen.and_then(|k| turn_margin(poses, &own, k));
        ScanChoice {
            own,
            chosen,
            margin,
        }
    }

    /// The chosen turn's own score (infinite when none is chosen).
    fn best_own(&self) -> f64 {
        self.chosen.map_or(f64::INFINITY, |k| self.own[k])
    }
}

/// A scanned turn's own score with its appearance paid for ([`APPEARANCE_PRICE`]); infinite
/// for a refit at its bounds, which explains nothing.
fn priced(own: f64, appearance: &crate::appearance::Appearance) -> f64 {
    if appearance.at_bound() {
        f64::INFINITY
    } else {
        own + APPEARANCE_PRICE * appearance.change()
    }
}

/// The polish scan's turn among scanned turns scored with their own appearance (`own`,
/// meanL1): the best, unless it stands on the other end from the answer (`flipped`) and
/// `beats(k, j)` says it does not also beat the best turn `j` on the answer's end (under that
/// turn's appearance and under the first stage's, or with each turn's appearance priced: see
/// [`APPEARANCE_PRICE`]). A free appearance can make one end look like the other (an upright
/// can seen from above shows only its lid or its bottom, and a gain maps one grey disc onto the
/// other), so a better score alone does not change the end.
/// `None` when `own` is empty.
fn pick_turn(own: &[f64], flipped: &[bool], beats: impl Fn(usize, usize) -> bool) -> Option<usize> {
    let best = |keep: &dyn Fn(usize) -> bool| {
        (0..own.len())
            .filter(|&i| keep(i))
            .min_by(|&a, &b| own[a].total_cmp(&own[b]))
    };
    let k = best(&|_| true)?;
    if !flipped[k] {
        return Some(k);
    }
    match best(&|i| !flipped[i]) {
        Some(j) if !beats(k, j) => Some(j),
        _ => Some(k),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn the_scan_changes_the_end_only_when_beats_says_so() {
        // Turn 2 is on the other end and best under its own appearance.
        let own = [0.50, 0.40, 0.30];
        let flipped = [false, false, true];
        // Under the other appearances it still wins: the end changes.
        assert_eq!(pick_turn(&own, &flipped, |_, _| true), Some(2));
        // It loses under one of them: turn 1, the best on the answer's end.
        assert_eq!(pick_turn(&own, &flipped, |_, _| false), Some(1));
        // Only turn 2 against turn 1 is checked.
        assert_eq!(pick_turn(&own, &flipped, |k, j| (k, j) == (2, 1)), Some(2));
        // The best on the answer's end needs no check; every turn flipped keeps the best.
        assert_eq!(
            pick_turn(&[0.3, 0.4], &[false, true], |_, _| unreachable!()),
            Some(0)
        );
        assert_eq!(pick_turn(&[0.3, 0.2], &[true, true], |_, _| false), Some(1));
        assert_eq!(pick_turn(&[], &[], |_, _| false), None);
    }

    #[test]
    fn the_ranking_takes_the_first_light_s_renders_from_the_scan() {
        // Four lights, the first stage's third among them, three ranked turns: the other
        // lights' renders are light-major without it.
        let (own, n) = (Some(2), 3);
        let got: Vec<Vec<Option<usize>>> = (0..4)
            .map(|l| (0..n).map(|i| other_render(l, own, n, i)).collect())
            .collect();
        let want = vec![
            vec![Some(0), Some(1), Some(2)],
            vec![Some(3), Some(4), Some(5)],
            vec![None, None, None],
            vec![Some(6), Some(7), Some(8)],
        ];
        assert_eq!(got, want);
        // Every other render is used once.
        let mut used: Vec<usize> = got.iter().flatten().flatten().copied().collect();
        used.sort();
        assert_eq!(used, (0..9).collect::<Vec<_>>());
        // Without the first stage's light among them, every light is the others'.
        assert_eq!(other_render(2, None, n, 1), Some(7));
    }

    #[test]
    fn the_wide_light_turns_stand_at_the_chosen_place_every_step_from_it() {
        // Two places of 2 x 4 turns; scanned pose 5 (place 0, other end, turn 1) and pose 12
        // (place 1) left the bin.
        let origin: Vec<usize> = (0..16).filter(|&i| i != 5 && i != 12).collect();
        let at = |k: usize, step: usize| -> Vec<usize> {
            around_turns(&origin, k, 4, step)
                .into_iter()
                .map(|i| origin[i])
                .collect()
        };
        // From turn 1 of place 0: turns 1 and 3 at both ends, less the one that left.
        assert_eq!(at(1, 2), vec![1, 3, 7]);
        // From place 1's other end, turn 2 (scanned 14, settled index 12).
        assert_eq!(at(12, 2), vec![8, 10, 14]);
        assert_eq!(at(12, 4), vec![10, 14]);
        // Step 1: the whole place.
        assert_eq!(at(0, 1), vec![0, 1, 2, 3, 4, 6, 7]);
    }

    #[test]
    fn the_chains_take_another_light_only_where_it_fits_plainly() {
        use crate::appearance::{Appearance, GAIN_RANGE};
        let look = |g: f64, o: f64| Appearance {
            gain: [g; 3],
            offset: [o; 3],
            pixels: 900,
        };
        let (plain, strong) = (look(1.02, 0.01), look(0.7, 0.1));
        assert!(plain.change() < PLAIN_LIGHT_FIT && strong.change() > PLAIN_LIGHT_FIT);
        assert!(takes_light(&plain, &strong));
        assert!(!takes_light(&strong, &plain));
        // A tie keeps the first stage's light.
        assert!(!takes_light(&plain, &plain));
        // Plainer but not plain (Drake's lights: changes of 0.75-0.83): kept.
        let (drake_ranked, drake_first) = (look(0.5, 0.1), look(0.47, 0.1));
        assert!((0.75..0.9).contains(&drake_ranked.change()));
        assert!(drake_ranked.change() < drake_first.change());
        assert!(!takes_light(&drake_ranked, &drake_first));
        // A fit at its bounds is never taken, and a plain one beats one.
        let bounded = look(GAIN_RANGE[0], 0.0);
        assert!(!takes_light(&bounded, &strong));
        assert!(takes_light(&plain, &bounded));
        assert!(!takes_light(&strong, &bounded));
    }

    #[test]
    fn the_scan_is_made_again_only_under_a_light_that_moves_its_turn() {
        use crate::appearance::Appearance;
        use crate::candidates::RankedLight;
        let light = |x: f64| Light {
            ambient: 0.3,
            directional: 0.7,
            direction: [x, 0.0, 1.0],
        };
        let ranked = |l: Light, at: usize| RankedLight {
            mean_l1: 1.0,
            light: l,
            appearance: Appearance::IDENTITY,
            at,
        };
        let (first, other) = (light(0.0), light(0.5));
        // The scan's turns 7, 3 and 12, its choice 7.
        let at = [7, 3, 12];
        // Another light whose best is another turn: scanned again under it.
        assert_eq!(
            light_to_rescan(&[ranked(other, 1)], &at, &first, Some(7)).map(|l| l.direction),
            Some(other.direction)
        );
        // Its best is the scan's choice, or it is the scan's own light: no second scan.
        assert!(light_to_rescan(&[ranked(other, 0)], &at, &first, Some(7)).is_none());
        assert!(light_to_rescan(&[ranked(first, 2)], &at, &first, Some(7)).is_none());
        // Only the best light counts, and nothing is ranked: none.
        assert!(
            light_to_rescan(&[ranked(first, 1), ranked(other, 1)], &at, &first, Some(7)).is_none()
        );
        assert!(light_to_rescan(&[], &at, &first, Some(7)).is_none());
    }

    #[test]
    fn an_end_that_needs_a_stronger_appearance_pays_for_it() {
        use crate::appearance::Appearance;
        let a = |gain: [f64; 3], offset: [f64; 3]| Appearance {
            gain,
            offset,
            pixels: 900,
        };
        // Seed 12 scene 7 (upright): the wrong end scores 0.0017 better but needs an offset of
        // 0.31 (its fitted appearances); the right end's fit is nearly none. It stays.
        let wrong = a([0.976; 3], [0.317, 0.310, 0.307]);
        let right = a([0.973; 3], [0.020, 0.020, 0.020]);
        assert!(priced(0.0990, &wrong) > priced(0.1007, &right));
        // Drake's overhead/002: the right end scores 0.061 better with a slightly smaller
        // change than the chosen end's (its fitted appearances). It wins.
        let right = a([0.616, 0.525, 0.540], [0.044, 0.062, 0.035]);
        let chosen = a([0.801, 0.559, 0.580], [0.195, 0.234, 0.195]);
        assert!(priced(1.0038, &right) < priced(1.0648, &chosen));
        // The price is what it says: a change of 0.1 costs 0.005.
        let tenth = a([1.0; 3], [0.1; 3]);
        assert!((priced(1.0, &tenth) - 1.0 - 0.1 * APPEARANCE_PRICE).abs() < 1e-12);
        // A refit at its bounds never wins by price, and anything beats it.
        let wild = a([1.0; 3], [-0.5, 0.0, 0.0]);
        assert_eq!(priced(0.01, &wild), f64::INFINITY);
    }

    #[test]
    fn the_turn_margin_is_to_the_best_pose_turned_past_the_rival_angle() {
        let base = Pose::lying(0.0, 0.0, 0.05, 0.4).unwrap();
        let turns = turned(&base, 36);
        // Turn 0 chosen; turns 1 and 2 (10 and 20 degrees) score nearly as well but are no
        // rivals; turn 3 (30 degrees, 0.52 rad) and the flipped turns are.
        let mut scores = vec![2.0; turns.len()];
        (scores[0], scores[1], scores[2], scores[3], scores[36]) = (1.0, 1.01, 1.02, 1.3, 1.2);
        let m = turn_margin(&turns, &scores, 0).unwrap();
        assert!((m - 0.2).abs() < 1e-12, "{m}");
        scores[36] = 1.5;
        assert!((turn_margin(&turns, &scores, 0).unwrap() - 0.3).abs() < 1e-12);
        // Nothing turned far enough: no margin.
        assert_eq!(turn_margin(&turns[..3], &scores[..3], 0), None);
    }

    #[test]
    fn turned_poses_spin_about_the_own_axis_at_both_ends() {
        let p = Pose::lying_rolled(0.01, -0.02, 0.049, 0.7, 0.3).unwrap();
        let all = turned(&p, 8);
        assert_eq!(all.len(), 16);
        assert!(all[0].rotation().angle_to(&p.rotation()) < 1e-12);
        for (i, q) in all.iter().enumerate() {
            assert_eq!(q.translation(), p.translation());
            let along = q.axis().dot(&p.axis());
            // The first half keeps the axis, the second flips it end for end.
            let want = if i < 8 { 1.0 } else { -1.0 };
            assert!(
                (along - want).abs() < 1e-12,
                "pose {i}: axis . axis {along}"
            );
            // Within each half, pose k is turned 2 pi k / 8 from the half's first.
            let first = &all[8 * (i / 8)];
            let k = (i % 8) as f64;
            let angle = std::f64::consts::TAU * k / 8.0;
            let want = angle.min(std::f64::consts::TAU - angle);
            let got = q.rotation().angle_to(&first.rotation());
            assert!((got - want).abs() < 1e-9, "pose {i}: {got} against {want}");
        }
    }

    #[test]
    fn auto_coordinates_follow_the_start_and_scale_tau_for_full() {
        let side = Pose::lying(0.0, 0.0, 0.049, 0.3).unwrap();
        let upright =
            Pose::from_parts(Vector3::new(0.0, 0.0, 0.066), UnitQuaternion::identity()).unwrap();
        let auto = RefineSettings {
            coordinates: Coordinates::Auto,
            tau: DEFAULT_TAU,
            ..RefineSettings::default()
        };
        let s = auto.for_start(&side);
        assert_eq!((s.coordinates, s.tau), (Coordinates::Lying, DEFAULT_TAU));
        let s = auto.for_start(&upright);
        assert_eq!(s.coordinates, Coordinates::Full);
        assert!((s.tau - DEFAULT_TAU_FULL).abs() < 1e-15);
        // Concrete coordinates are kept as they are, whatever the start.
        let full = RefineSettings {
            coordinates: Coordinates::Full,
            tau: 0.05,
            ..RefineSettings::default()
        };
        let s = full.for_start(&side);
        assert_eq!((s.coordinates, s.tau), (Coordinates::Full, 0.05));
    }
}
