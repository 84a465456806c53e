//! The write-up's experiment: per trial a fresh seeded scene, the network's start, refinement,
//! and the errors before and after.

use serde::{Deserialize, Serialize};
use softpose_core::Camera;
use softpose_core::dataset::{BOP_RESULTS_HEADER, BopGt, BopResult};
use softpose_core::metrics::{PoseErrors, add, add_s};
use softpose_core::{Pose, RgbaImage};

use crate::refine::{RefineSettings, SamplerKind};
use crate::workbench::{InitMode, Trial, Workbench, vstack};
use crate::{Result, stats};

/// Starts further than this from the truth are counted apart in the table, as in the write-up.
pub const FAR_START_M: f64 = 0.1;
const CHAIN_SALT: u64 = 0x4348_4149_4e00_0000;
const POLISH_SALT: u64 = 0x504f_4c49_5348;

/// Which scenes an experiment keeps, by how the can came to rest (see
/// `softpose_physics::scene::RestKind`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum RestFilter {
    /// Every scene (the default).
    Any,
    /// On its side.
    Side,
    /// Standing on either end.
    Upright,
    /// Leaning, at rest: asleep when the simulated time ran out, and settled again by
    /// `physics` it stays within 2 mm and 0.05 rad. A can still falling is tilted too, and the
    /// physics can put one to sleep balanced on its rim, where settling it again drops it (seed
    /// 8 had two: 9 and 58 mm).
    Leaning,
}

/// How far a leaning scene's can may move when settled again and still count as at rest: metres
/// and radians.
const AT_REST: (f64, f64) = (0.002, 0.05);

impl RestFilter {
    /// Whether a scene whose can settled as `settled` is kept; `physics` settles a leaning can
    /// again to see that it rests.
    pub fn keeps(
        self,
        settled: &softpose_physics::Settled,
        physics: &softpose_physics::Physics,
    ) -> bool {
        use softpose_physics::scene::RestKind;
        match (self, RestKind::of(&settled.pose)) {
            (RestFilter::Any, _) => true,
            (RestFilter::Side, k) => k == RestKind::Side,
            (RestFilter::Upright, k) => {
                k == RestKind::UprightTopUp || k == RestKind::UprightTopDown
            }
            (RestFilter::Leaning, k) => k == RestKind::Leaning && at_rest(settled, physics),
        }
    }
}

/// Whether a scene's can is at rest: asleep when the simulated time ran out, and settled again
/// by `physics` within 2 mm and 0.05 rad. A can still falling, or one the physics put to sleep
/// balanced on its rim, is not.
pub fn at_rest(settled: &softpose_physics::Settled, physics: &softpose_physics::Physics) -> bool {
    settled.asleep
        && physics.settle(&settled.pose).is_ok_and(|again| {
            (again.pose.translation() - settled.pose.translation()).norm() < AT_REST.0
                && again.pose.rotation().angle_to(&settled.pose.rotation()) < AT_REST.1
        })
}

/// Turns of [`turn_visibility`]: 5 degrees apart, as the polish stage's scan.
pub const VISIBILITY_TURNS: usize = 72;

/// How much the camera's image tells a can's turn about its own axis (see [`turn_visibility`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TurnVisibility {
    /// The meanL1 (0-255) between the image of the truth and of the truth turned to the most
    /// alike of the turns more than [`crate::refine::RIVAL_TURN`] from it.
    pub least: f64,
    /// The turns (radians, in (0, 2 pi)) whose image is the truth's, pixel for pixel: the image
    /// cannot tell them from the truth. A can on its end right under the camera shows only that
    /// end, and the default can's bottom looks the same half a turn round.
    pub twins: Vec<f64>,
}

impl TurnVisibility {
    /// The geodesic rotation error of `answer` against the nearest of `truth` and its twins:
    /// the error the image can tell.
    pub fn rotation_error(&self, answer: &Pose, truth: &Pose) -> f64 {
        use nalgebra::{UnitQuaternion, Vector3};
        std::iter::once(0.0)
            .chain(self.twins.iter().copied())
            .map(|a| {
                let twin =
                    truth.rotation() * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a);
                answer.rotation().angle_to(&twin)
            })
            .fold(f64::INFINITY, f64::min)
    }
}

/// How much `observed`, `hard`'s image of a can at `truth`, tells the can's turn about its own
/// axis: `truth` turned by each of [`VISIBILITY_TURNS`] turns (same end up; a body of
/// revolution turned about its axis rests where it rested) and rendered again.
pub fn turn_visibility(
    hard: &mut softpose_render::HardRenderer,
    truth: &Pose,
    observed: &RgbaImage,
) -> Result<TurnVisibility> {
    let (mut least, mut twins) = (f64::INFINITY, vec![]);
    for (k, p) in crate::refine::turned(truth, VISIBILITY_TURNS)
        .into_iter()
        .enumerate()
        .take(VISIBILITY_TURNS)
        .skip(1)
    {
        let d = observed.mean_l1(&hard.render(Some(&p))?)?;
        if d == 0.0 {
            twins.push(std::f64::consts::TAU * k as f64 / VISIBILITY_TURNS as f64);
        }
        if p.rotation().angle_to(&truth.rotation()) > crate::refine::RIVAL_TURN {
            least = least.min(d);
        }
    }
    Ok(TurnVisibility { least, twins })
}

/// Scenes looked at per trial asked for before a rest filter gives up.
pub const REST_SCAN_PER_TRIAL: usize = 500;

/// Settings of the experiment. The default is the write-up's: 50 trials, every sampler,
/// network-position starts, seed 0, default refinement.
#[derive(Clone, Debug, Serialize)]
pub struct ExperimentConfig {
    /// Trials, one fresh scene each (default 50).
    pub trials: usize,
    /// Samplers run on every trial, from the same start (default all three).
    pub samplers: Vec<SamplerKind>,
    /// Seeds the scenes (scene i is `generate(seed, i)`), the random start yaws and the chains.
    pub seed: u64,
    /// Where the chains start (default [`InitMode::NetworkPosition`], the write-up's).
    pub init: InitMode,
    /// Which scenes are trials (default every scene: trial i is scene i); otherwise the first
    /// `trials` scenes of the seed that the filter keeps, each trial numbered by its scene.
    pub rest: RestFilter,
    /// These scenes of the seed are the trials, in this order, when not empty (`rest` must be
    /// `Any` and `trials` their number): a rerun of the trials a record picked out.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub scenes: Vec<usize>,
    /// How every trial is refined; its `sampler` is replaced by each of `samplers` in turn.
    #[serde(flatten)]
    pub refine: RefineSettings,
    /// Steps of the polish stage after the chains (see [`crate::refine::polish`]; default 0,
    /// none: the write-up's protocol has none).
    #[serde(default)]
    pub polish: usize,
    /// Turns of the polish stage's scan at both ends (see [`crate::refine::turn_scan`]; 0: no
    /// scan).
    #[serde(default)]
    pub polish_turns: usize,
}

impl Default for ExperimentConfig {
    fn default() -> Self {
        ExperimentConfig {
            trials: 50,
            samplers: SamplerKind::ALL.to_vec(),
            seed: 0,
            init: InitMode::NetworkPosition,
            rest: RestFilter::Any,
            scenes: vec![],
            refine: RefineSettings::default(),
            polish: 0,
            polish_turns: crate::refine::DEFAULT_POLISH_TURNS,
        }
    }
}

/// One trial with one sampler.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrialRecord {
    /// Trial index (scene `trial` of the seed).
    pub trial: usize,
    /// The sampler that refined.
    pub sampler: SamplerKind,
    /// The scene's settled pose.
    pub truth: Pose,
    /// The network's estimate.
    pub network: Pose,
    /// The first chain's start, as [`Workbench::trial`] made it.
    pub start: Pose,
    /// The answer: the settled pose of the highest-density state.
    pub refined: Pose,
    /// Errors of the network's estimate.
    pub network_errors: PoseErrors,
    /// Errors of `start`.
    pub start_errors: PoseErrors,
    /// Errors of the start after physics settled it (the chain's first state).
    #[serde(default)]
    pub settled_start_errors: PoseErrors,
    /// Errors of the answer.
    pub refined_errors: PoseErrors,
    /// ADD and ADD-S (m, BOP toolkit definitions) over up to 500 model points.
    pub start_add: f64,
    /// ADD-S of the start (m).
    pub start_add_s: f64,
    /// ADD of the answer (m).
    pub refined_add: f64,
    /// ADD-S of the answer (m).
    pub refined_add_s: f64,
    /// Soft meanL1 (0-255) of the first chain's start against the chains' observation (infinite if
    /// it settles outside the bin).
    pub start_mean_l1: f64,
    /// Soft meanL1 (0-255) of the answer; the BOP score is exp(-refined_mean_l1). At the polish
    /// stage's size when it ran.
    pub refined_mean_l1: f64,
    /// Soft meanL1 (0-255) of the truth under the answer's likelihood (its size, light and
    /// observation): above `refined_mean_l1`, the likelihood prefers the answer to the truth;
    /// below it, the search and the chains missed a better state.
    #[serde(default)]
    pub truth_mean_l1: Option<f64>,
    /// The polish scan's margin between its chosen turn and its rival
    /// ([`crate::refine::Polished::turn_margin`]); `None` without a scan.
    #[serde(default)]
    pub turn_margin: Option<f64>,
    /// The chains' answer before the polish stage, and its errors; `None` without one.
    #[serde(default)]
    pub unpolished: Option<Pose>,
    /// Errors of `unpolished`.
    #[serde(default)]
    pub unpolished_errors: Option<PoseErrors>,
    /// Wall time of the sampling (s), the start search not included.
    pub seconds: f64,
    /// Which scored candidate started the first chain, and how long the search took (s).
    #[serde(default)]
    pub start_source: Option<String>,
    /// Seconds the start search took; `None` unless the starts were scored.
    #[serde(default)]
    pub search_seconds: Option<f64>,
    /// Renders of the likelihood over all chains (cache hits not included), the polish chains'
    /// included, each counted as one.
    pub renders: usize,
    /// Renders at the polish stage's size, its scan's and its chains' (each costs about four
    /// first-stage renders at the default sizes); `None` without a polish stage.
    #[serde(default)]
    pub polish_renders: Option<usize>,
    /// Whether the scene's can is at rest ([`at_rest`]); `None` in records made before the
    /// field.
    #[serde(default)]
    pub at_rest: Option<bool>,
    /// Passes of the polish stage (2 where it scanned again from its first answer, see
    /// [`crate::refine::polish`]); `None` without a polish stage.
    #[serde(default)]
    pub polish_passes: Option<usize>,
    /// How much the image tells the can's turn about its axis ([`turn_visibility`]); `None` in
    /// records made before the field.
    #[serde(default)]
    pub turn_visibility: Option<TurnVisibility>,
    /// The answer's rotation error against the nearest of the truth and its twins, the turns
    /// whose image is the truth's ([`TurnVisibility::rotation_error`]); `None` in records made
    /// before the field.
    #[serde(default)]
    pub seen_rotation_error: Option<f64>,
    /// Of `renders`, those that also computed the pose gradient.
    pub gradients: usize,
    /// Acceptance rate of the draws after warm-up, mean over chains.
    pub acceptance: f64,
}

impl TrialRecord {
    /// Whether the start is further than [`FAR_START_M`] from the truth (counted apart in the
    /// table).
    pub fn far_start(&self) -> bool {
        self.start_errors.position > FAR_START_M
    }

    /// Whether refinement ended with a smaller geodesic rotation error than the start's.
    pub fn rotation_improved(&self) -> bool {
        self.refined_errors.rotation < self.start_errors.rotation
    }
}

/// Panels for the figure: observed | start | refined of one trial.
pub struct TrialImages {
    /// The camera's image of the scene.
    pub observed: RgbaImage,
    /// The camera's render of the start.
    pub start: RgbaImage,
    /// The camera's render of the answer.
    pub refined: RgbaImage,
}

/// The scene indices of the trials: 0..trials, or with a rest filter the first `trials` scenes
/// it keeps (an error after [`REST_SCAN_PER_TRIAL`] scenes per trial without enough).
pub fn scene_indices(
    seed: u64,
    trials: usize,
    rest: RestFilter,
    physics: &softpose_physics::Physics,
) -> Result<Vec<usize>> {
    if rest == RestFilter::Any {
        return Ok((0..trials).collect());
    }
    let mut kept = vec![];
    let scan = trials.saturating_mul(REST_SCAN_PER_TRIAL);
    for i in 0..scan {
        if kept.len() == trials {
            break;
        }
        if rest.keeps(&physics.generate(seed, i as u64)?.settled, physics) {
            kept.push(i);
        }
    }
    if kept.len() < trials {
        return Err(crate::Error::Settings(format!(
            "only {} of the first {scan} scenes of seed {} rest {:?}, fewer than the {} trials \
             asked for (scenes drop the can lying unless --poses full)",
            kept.len(),
            seed,
            rest,
            trials
        )));
    }
    Ok(kept)
}

/// Runs every trial for every sampler; `on_record` sees each record as it is made, with the
/// images of the first three trials.
pub fn run(
    cfg: &ExperimentConfig,
    bench: &mut Workbench,
    mut on_record: impl FnMut(&TrialRecord, Option<TrialImages>),
) -> Result<Vec<TrialRecord>> {
    let mut out = Vec::with_capacity(cfg.trials * cfg.samplers.len());
    let trials = if cfg.scenes.is_empty() {
        scene_indices(cfg.seed, cfg.trials, cfg.rest, &bench.physics)?
    } else if cfg.rest != RestFilter::Any || cfg.trials != cfg.scenes.len() {
        return Err(crate::Error::Settings(format!(
            "{} scenes named with {} trials and rest {:?}: named scenes are the trials, with \
             any rest",
            cfg.scenes.len(),
            cfg.trials,
            cfg.rest
        )));
    } else {
        cfg.scenes.clone()
    };
    for (n, trial) in trials.into_iter().enumerate() {
        let Trial {
            truth,
            observed,
            network,
            start,
            starts,
            modes,
            chain_observation,
            search,
            ..
        } = bench.trial(cfg.seed, trial, cfg.init, cfg.refine.chains)?;
        let resting = at_rest(
            &bench.physics.generate(cfg.seed, trial as u64)?.settled,
            &bench.physics,
        );
        let visibility = turn_visibility(&mut bench.hard, &truth, &observed)?;
        let start_source = search.as_ref().map(|f| f.starts[0].describe());
        let search_seconds = search.as_ref().map(|f| f.seconds);
        let settled_start = bench
            .physics
            .settle(&start)
            .map(|s| s.pose)
            .unwrap_or(start);
        for &sampler in &cfg.samplers {
            let settings = RefineSettings {
                sampler,
                ..cfg.refine.clone()
            };
            let chain_seed = cfg.seed ^ CHAIN_SALT ^ trial as u64;
            let mut r = bench.refine(
                &chain_observation,
                &starts,
                &modes,
                &settings,
                chain_seed,
                &mut |_| false,
            )?;
            let unpolished = r.answer;
            let polished = if cfg.polish > 0 {
                let resolved = settings.for_start(&starts[0]);
                bench.polish(
                    &chain_observation,
                    &r.answer,
                    &starts[..1],
                    &resolved,
                    cfg.polish,
                    cfg.polish_turns,
                    search.is_some().then_some(&observed),
                    chain_seed ^ POLISH_SALT,
                )?
            } else {
                None
            };
            let final_observation = polished
                .as_ref()
                .and_then(|p| p.corrected.clone())
                .unwrap_or_else(|| chain_observation.clone());
            let turn_margin = polished.as_ref().and_then(|p| p.turn_margin);
            let polish_renders = polished
                .as_ref()
                .map(|p| p.scan_renders + p.refined.stats.renders);
            let polish_passes = polished.as_ref().map(|p| p.passes);
            let polished = polished.map(|p| p.refined);
            if let Some(p) = &polished {
                r.answer = p.answer;
                r.answer_mean_l1 = p.answer_mean_l1;
                r.seconds += p.seconds;
                r.stats.renders += p.stats.renders;
                r.stats.gradients += p.stats.gradients;
            }
            let truth_mean_l1 = bench.mean_l1(&final_observation, &truth, polished.is_some())?;
            let rec = TrialRecord {
                trial,
                sampler,
                truth,
                network,
                start,
                refined: r.answer,
                network_errors: PoseErrors::between(&network, &truth),
                start_errors: PoseErrors::between(&start, &truth),
                settled_start_errors: PoseErrors::between(&settled_start, &truth),
                refined_errors: PoseErrors::between(&r.answer, &truth),
                start_add: add(&start, &truth, &bench.model_points),
                start_add_s: add_s(&start, &truth, &bench.model_points),
                refined_add: add(&r.answer, &truth, &bench.model_points),
                refined_add_s: add_s(&r.answer, &truth, &bench.model_points),
                start_mean_l1: r.start_mean_l1,
                refined_mean_l1: r.answer_mean_l1,
                truth_mean_l1: Some(truth_mean_l1),
                turn_margin,
                unpolished: polished.as_ref().map(|_| unpolished),
                unpolished_errors: polished
                    .as_ref()
                    .map(|_| PoseErrors::between(&unpolished, &truth)),
                seconds: r.seconds,
                start_source: start_source.clone(),
                search_seconds,
                renders: r.stats.renders,
                polish_renders,
                polish_passes,
                at_rest: Some(resting),
                seen_rotation_error: Some(visibility.rotation_error(&r.answer, &truth)),
                turn_visibility: Some(visibility.clone()),
                gradients: r.stats.gradients,
                acceptance: stats::mean(
                    &r.chains
                        .iter()
                        .map(|c| c.acceptance_rate())
                        .collect::<Vec<_>>(),
                ),
            };
            let images = if n < 3 {
                Some(TrialImages {
                    observed: observed.clone(),
                    start: bench.hard.render(Some(&start))?,
                    refined: bench.hard.render(Some(&r.answer))?,
                })
            } else {
                None
            };
            on_record(&rec, images);
            out.push(rec);
        }
    }
    Ok(out)
}

/// Means of one sampler's records, over the trials whose start is within [`FAR_START_M`].
#[derive(Clone, Debug, Serialize)]
pub struct SamplerSummary {
    /// The sampler summarised.
    pub sampler: SamplerKind,
    /// Trials whose start is within [`FAR_START_M`], over which `start`, `refined` and
    /// `rotation_improved` are taken.
    pub trials: usize,
    /// Trials left out because their start was further.
    pub far_starts: usize,
    /// Mean errors of the starts.
    pub start: PoseErrors,
    /// Mean errors of the answers.
    pub refined: PoseErrors,
    /// Mean errors of the network's estimates, over all trials.
    pub network: PoseErrors,
    /// Mean of the answers' rotation errors the image can tell (`seen_rotation_error`), over
    /// `trials`; `None` where a record lacks it.
    pub refined_seen_rotation: Option<f64>,
    /// Trials (of `trials`) whose refined rotation error is below the start's.
    pub rotation_improved: usize,
    /// Median wall time of refinement per trial (s), over all trials.
    pub median_seconds: f64,
    /// Mean acceptance rate, over all trials.
    pub mean_acceptance: f64,
}

/// One summary per sampler, in the order the records first name them.
pub fn summarise(records: &[TrialRecord]) -> Vec<SamplerSummary> {
    let mut samplers: Vec<SamplerKind> = vec![];
    for r in records {
        if !samplers.contains(&r.sampler) {
            samplers.push(r.sampler);
        }
    }
    samplers
        .into_iter()
        .map(|s| {
            let all: Vec<&TrialRecord> = records.iter().filter(|r| r.sampler == s).collect();
            let near: Vec<&TrialRecord> = all.iter().copied().filter(|r| !r.far_start()).collect();
            SamplerSummary {
                sampler: s,
                trials: near.len(),
                far_starts: all.len() - near.len(),
                start: PoseErrors::mean(near.iter().map(|r| &r.start_errors)),
                refined: PoseErrors::mean(near.iter().map(|r| &r.refined_errors)),
                network: PoseErrors::mean(all.iter().map(|r| &r.network_errors)),
                refined_seen_rotation: near
                    .iter()
                    .map(|r| r.seen_rotation_error)
                    .collect::<Option<Vec<f64>>>()
                    .map(|v| stats::mean(&v)),
                rotation_improved: near.iter().filter(|r| r.rotation_improved()).count(),
                median_seconds: stats::median(&all.iter().map(|r| r.seconds).collect::<Vec<_>>()),
                mean_acceptance: stats::mean(&all.iter().map(|r| r.acceptance).collect::<Vec<_>>()),
            }
        })
        .collect()
}

/// The Markdown table of the write-up's Table 1, one block of rows per sampler, with the
/// geodesic rotation error and how many trials refinement turned closer to the truth.
pub fn table(summaries: &[SamplerSummary]) -> String {
    let mut t = String::from(
        "| sampler | | yaw error (rad) | yaw error mod pi (rad) | position error (m) | rotation error (rad) | trials (start within 0.1 m) | starts > 0.1 m | median s/trial | acceptance | rotation error below the start's | rotation error the image tells (rad) |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for s in summaries {
        t += &format!(
            "| {} | start | {:.3} | {:.3} | {:.4} | {:.3} | {} | {} | | | | |\n",
            s.sampler.name(),
            s.start.yaw,
            s.start.yaw_symmetric,
            s.start.position,
            s.start.rotation,
            s.trials,
            s.far_starts
        );
        t += &format!(
            "| {} | refined | {:.3} | {:.3} | {:.4} | {:.3} | {} | {} | {:.2} | {:.2} | {}/{} | {} |\n",
            s.sampler.name(),
            s.refined.yaw,
            s.refined.yaw_symmetric,
            s.refined.position,
            s.refined.rotation,
            s.trials,
            s.far_starts,
            s.median_seconds,
            s.mean_acceptance,
            s.rotation_improved,
            s.trials,
            s.refined_seen_rotation
                .map_or("-".to_string(), |r| format!("{r:.3}"))
        );
    }
    t
}

/// Fig. 2 of the write-up: rows of observed | start | refined.
pub fn figure(rows: &[TrialImages]) -> RgbaImage {
    let rows: Vec<RgbaImage> = rows
        .iter()
        .map(|r| RgbaImage::hstack(&[&r.observed, &r.start, &r.refined]))
        .collect();
    vstack(&rows)
}

/// The refined poses of one sampler in the BOP challenge results format (one scene, image id =
/// trial, score = the write-up's similarity exp(-meanL1), time = refinement seconds).
pub fn bop_csv(records: &[TrialRecord], sampler: SamplerKind, camera: &Camera) -> String {
    let mut s = String::from(BOP_RESULTS_HEADER);
    s.push('\n');
    for r in records.iter().filter(|r| r.sampler == sampler) {
        let line = BopResult {
            scene_id: 0,
            im_id: r.trial as u64,
            obj_id: softpose_core::dataset::OBJ_ID,
            score: (-r.refined_mean_l1).exp(),
            gt: BopGt::new(camera, &r.refined),
            time: r.seconds,
        };
        s += &line.csv_line();
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Seed 8's first leaning scenes asleep held two cans balanced on their rim, which settling
    /// again drops: the filter keeps only cans that stay where they are.
    #[test]
    fn leaning_scenes_are_at_rest_when_settled_again() {
        let mut cfg = softpose_core::SceneConfig::default();
        cfg.spawn.orientation = softpose_core::config::SpawnOrientation::Full;
        let physics = softpose_physics::Physics::new(&cfg).unwrap();
        let kept = scene_indices(8, 10, RestFilter::Leaning, &physics).unwrap();
        assert_eq!(kept.len(), 10);
        assert!(!kept.contains(&246) && !kept.contains(&342), "{kept:?}");
        for i in kept {
            let s = physics.generate(8, i as u64).unwrap().settled;
            let again = physics.settle(&s.pose).unwrap();
            let moved = (again.pose.translation() - s.pose.translation()).norm();
            assert!(moved < AT_REST.0, "scene {i} moves {moved} m");
        }
    }

    /// Seed 25 scene 34 is asleep tilted 0.63 rad, balanced on its rim 55 mm from a wall;
    /// settled again it falls (58 mm, 0.94 rad). Its first scene is a can on its side at rest.
    #[test]
    fn a_can_balanced_on_its_rim_is_not_at_rest() {
        use softpose_physics::scene::RestKind;
        let mut cfg = softpose_core::SceneConfig::default();
        cfg.spawn.orientation = softpose_core::config::SpawnOrientation::Full;
        let physics = softpose_physics::Physics::new(&cfg).unwrap();
        let balanced = physics.generate(25, 34).unwrap().settled;
        assert_eq!(RestKind::of(&balanced.pose), RestKind::Leaning);
        // Asleep, so only settling it again tells.
        assert!(balanced.asleep);
        let again = physics.settle(&balanced.pose).unwrap();
        let fell = (again.pose.translation() - balanced.pose.translation()).norm();
        assert!(fell > 0.02, "it moved {fell} m when settled again");
        assert!(!at_rest(&balanced, &physics));
        assert!(!RestFilter::Leaning.keeps(&balanced, &physics));
        let lying = physics.generate(25, 0).unwrap().settled;
        assert_eq!(RestKind::of(&lying.pose), RestKind::Side);
        assert!(at_rest(&lying, &physics));
    }
}
