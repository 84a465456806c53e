//! Joint inference on cluttered scenes: per scene, several objects dropped and settled together
//! (`Physics::generate_together`), the camera's image of them, and chains over every object's
//! pose at once ([`SceneTarget`], one MALA/HMC/MH block per object), then each object's errors.
//!
//! Starts ([`ClutterInit`]): each object's true pose moved by a fixed distance and turned by a
//! fixed angle, in seeded random directions (the protocol of softpose's single-object "Full
//! 6-DoF" runs), or found from the image alone by the scene search ([`ClutterBench::search`]). With the
//! search's candidates, each object's block may also re-seed that object from them
//! (`proposals`), an exact data-driven move.

mod search;

pub use search::{RestState, SceneSearch, SceneSearchSettings, rest_states};

use std::sync::Arc;
use std::time::Instant;

use nalgebra::{Point3, Unit, UnitQuaternion, Vector3};
use rand::Rng as _;
use serde::Serialize;
use softpose_assets::catalog::ObjectKind;
use softpose_core::dataset::{BOP_RESULTS_HEADER, BopGt, BopResult};
use softpose_core::metrics::{PoseErrors, add, add_s};
use softpose_core::{Camera, Error, Pose, Result, SceneConfig, rng};
use softpose_physics::{Body, Physics};
use softpose_render::soft::SoftVisibility;
use softpose_render::{Gpu, HardRenderer, SoftModel, SoftRenderer};
use softpose_sampler::{Blocks, DataDriven, GaussianMixture, Kernel, run_chains};

use crate::refine::{SamplerKind, base_kernel};
use crate::scene_target::{OBJECT_DIM, SceneTarget};
use crate::target::Coordinates;
use crate::{refine, stats};

/// Objects at least this visible are scored in the summary (the and BOP's habit).
pub const MIN_VISIBLE: f64 = 0.5;
const START_SALT: u64 = 0x434c_5554_5354_0000;
const CHAIN_SALT: u64 = 0x434c_5554_4348_0000;

/// Where a cluttered experiment's chains start.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ClutterInit {
    /// Each true pose moved by `start_position` and turned by `start_rotation`.
    Perturbed,
    /// The scene search's starts, from the image alone.
    Auto,
}

/// How a cluttered experiment runs.
#[derive(Clone, Debug, Serialize)]
pub struct ClutterSettings {
    /// Where the chains start (default perturbed).
    pub init: ClutterInit,
    /// The scene search's knobs (with `init` auto).
    pub search: SceneSearchSettings,
    /// Probability that a block's step re-seeds its object from the scene search's candidates
    /// (default 0: local moves only; needs the search's candidates).
    pub proposals: f64,
    /// Scenes (default 20).
    pub scenes: usize,
    /// Seeds the scenes, the starts and the chains.
    pub seed: u64,
    /// Each start's distance from the truth (m; default 0.01).
    pub start_position: f64,
    /// Each start's rotation from the truth (rad; default 0.35, 20 degrees).
    pub start_rotation: f64,
    /// The kernel of every object's block.
    pub sampler: SamplerKind,
    /// Warm-up iterations per chain (default 40).
    pub warmup: usize,
    /// Iterations after warm-up (default 80).
    pub steps: usize,
    /// Chains, advanced together (default 2).
    pub chains: usize,
    /// log p = -meanL1 / tau (default full mode's, 0.01).
    pub tau: f64,
    /// HMC's leapfrog steps.
    pub leapfrog: usize,
}

impl Default for ClutterSettings {
    fn default() -> Self {
        ClutterSettings {
            init: ClutterInit::Perturbed,
            search: SceneSearchSettings::default(),
            proposals: 0.0,
            scenes: 20,
            seed: 0,
            start_position: 0.01,
            start_rotation: 0.35,
            sampler: SamplerKind::Mala,
            warmup: 40,
            steps: 80,
            chains: 2,
            tau: refine::DEFAULT_TAU_FULL,
            leapfrog: 4,
        }
    }
}

/// One object of one scene.
#[derive(Clone, Debug, Serialize)]
pub struct ObjectRecord {
    /// The object kind's name.
    pub name: String,
    /// Its BOP object id.
    pub obj_id: u32,
    /// Whether it is scored with ADD-S (a cylinder: the cans).
    pub symmetric: bool,
    /// Share of it the camera sees (BOP's visib_fract).
    pub visible: f64,
    /// The same share from the soft renderer (its blurred coverage; see
    /// `softpose_render::soft::visibility`).
    pub soft_visible: f64,
    /// Whether it had come to rest (fallen asleep) when the scene's simulated time ran out.
    pub at_rest: bool,
    /// The true settled pose.
    pub truth: Pose,
    /// The chains' start.
    pub start: Pose,
    /// The answer: the best state's settled pose.
    pub refined: Pose,
    /// Errors of the start.
    pub start_errors: PoseErrors,
    /// Errors of the answer.
    pub refined_errors: PoseErrors,
    /// ADD or ADD-S (m) of the start.
    pub start_add: f64,
    /// ADD or ADD-S (m) of the answer.
    pub refined_add: f64,
    /// The object's diameter (m), for ADD(-S) recall at 0.1 d.
    pub diameter: f64,
    /// How far (m) the object moves when the true scene is settled again from rest: physics'
    /// own floor under the errors (settling a settled pile is not exactly the identity).
    pub resettled: f64,
}

/// One scene.
#[derive(Clone, Debug, Serialize)]
pub struct SceneRecord {
    /// Scene number within the seed.
    pub scene: u64,
    /// Its objects, in the order given.
    pub objects: Vec<ObjectRecord>,
    /// meanL1 of the soft render at the truth, the start and the answer.
    pub loss_truth: f64,
    /// meanL1 at the start.
    pub loss_start: f64,
    /// meanL1 at the answer.
    pub loss_refined: f64,
    /// Renders (scene evaluations) and joint settles the chains made.
    pub renders: usize,
    /// Joint settles.
    pub settles: usize,
    /// Iterations per chain (warm-up and draws).
    pub iterations: usize,
    /// Wall time of the chains (s).
    pub seconds: f64,
    /// Share of the draws that accepted their proposal, over all chains.
    pub acceptance: f64,
    /// Wall time of the scene search (s; 0 for perturbed starts).
    pub search_seconds: f64,
    /// Silhouettes and soft renders the scene search scored (0 for perturbed starts).
    pub search_candidates: usize,
}

/// What a joint refinement found.
#[derive(Clone, Debug, Serialize)]
pub struct JointAnswer {
    /// Every object's answer: the best state's settled poses.
    pub poses: Vec<Pose>,
    /// meanL1 of the soft render at the starts (unsettled).
    pub loss_start: f64,
    /// meanL1 at the answer.
    pub loss: f64,
    /// Scene evaluations the chains made.
    pub renders: usize,
    /// Joint settles.
    pub settles: usize,
    /// Wall time of the chains (s).
    pub seconds: f64,
    /// Share of the draws that accepted their proposal, over all chains.
    pub acceptance: f64,
}

/// The kinds' bodies for physics.
pub fn bodies(kinds: &[ObjectKind], cfg: &SceneConfig) -> Result<Vec<Body>> {
    kinds
        .iter()
        .map(|k| {
            Body::new(
                k.shapes.clone(),
                k.mass,
                cfg.object.friction,
                cfg.object.restitution,
            )
        })
        .collect()
}

/// A cylinder-shaped object, scored with ADD-S.
pub fn is_symmetric(kind: &ObjectKind) -> bool {
    kind.name == "can" || kind.name == "soup_can"
}

fn model_points(mesh: &softpose_assets::Mesh) -> Vec<Point3<f64>> {
    let step = (mesh.positions.len() / 500).max(1);
    mesh.positions
        .iter()
        .step_by(step)
        .map(|p| Point3::new(p[0] as f64, p[1] as f64, p[2] as f64))
        .collect()
}

/// `truth` moved by `distance` and turned by `angle`, in directions drawn from `r`.
fn offset(truth: &Pose, distance: f64, angle: f64, r: &mut rng::Rng) -> Result<Pose> {
    let unit = |r: &mut rng::Rng| loop {
        let v = Vector3::new(
            r.random_range(-1.0..1.0),
            r.random_range(-1.0..1.0),
            r.random_range(-1.0..1.0),
        );
        if let Some(u) = Unit::try_new(v, 1e-3).filter(|_| v.norm() <= 1.0) {
            break u;
        }
    };
    let dir = unit(r);
    let axis = unit(r);
    Pose::from_parts(
        truth.translation() + dir.into_inner() * distance,
        UnitQuaternion::from_axis_angle(&axis, angle) * truth.rotation(),
    )
}

/// What every scene of an experiment shares: physics, renderers, the objects.
pub struct ClutterBench {
    physics: Physics,
    bodies: Vec<Body>,
    kinds: Vec<ObjectKind>,
    hard: HardRenderer,
    gpu: Arc<Gpu>,
    cfg: SceneConfig,
    points: Vec<Vec<Point3<f64>>>,
    diameters: Vec<f64>,
    soft: Option<SoftRenderer>,
    coarse: Option<SoftRenderer>,
    visibility: Option<SoftVisibility>,
    rests: Option<Vec<Vec<RestState>>>,
}

impl ClutterBench {
    /// Physics and renderers for scenes of `kinds` (1 to `softpose_render::soft::MAX_OBJECTS`).
    pub fn new(cfg: &SceneConfig, kinds: Vec<ObjectKind>, gpu: Arc<Gpu>) -> Result<ClutterBench> {
        if kinds.is_empty() || kinds.len() > softpose_render::soft::MAX_OBJECTS {
            return Err(Error::Usage(format!(
                "joint inference takes 1 to {} objects, not {}",
                softpose_render::soft::MAX_OBJECTS,
                kinds.len()
            )));
        }
        let physics = Physics::new(cfg)?;
        let bodies = bodies(&kinds, cfg)?;
        let meshes: Vec<_> = kinds.iter().map(|k| k.mesh.clone()).collect();
        let mut hard = HardRenderer::with_objects(gpu.clone(), cfg, &meshes)?;
        let background = hard.render(None)?;
        let points: Vec<_> = kinds.iter().map(|k| model_points(&k.mesh)).collect();
        let diameters = points
            .iter()
            .map(|p| softpose_core::metrics::diameter(p))
            .collect();
        let model = SoftModel::with_objects(cfg, &meshes, &background)?;
        let soft = SoftRenderer::from_model(gpu.clone(), model)?;
        Ok(ClutterBench {
            physics,
            bodies,
            kinds,
            hard,
            gpu,
            cfg: cfg.clone(),
            points,
            diameters,
            soft: Some(soft),
            coarse: None,
            visibility: None,
            rests: None,
        })
    }

    /// The camera.
    pub fn camera(&self) -> &Camera {
        self.hard.camera()
    }

    /// The GPU the renderers run on.
    pub fn gpu(&self) -> &Arc<Gpu> {
        &self.gpu
    }

    /// The scene configuration.
    pub fn config(&self) -> &SceneConfig {
        &self.cfg
    }

    /// The camera's image of a scene's poses (one per object).
    pub fn observe(&mut self, poses: &[Pose]) -> Result<softpose_core::RgbaImage> {
        self.hard.render_objects(poses)
    }

    /// Each object's visible share of its soft coverage in the scene of `poses` (see
    /// `softpose_render::soft::visibility`).
    pub fn soft_visibility(&mut self, poses: &[Pose]) -> Result<Vec<f64>> {
        if self.visibility.is_none() {
            let model = self
                .soft
                .as_ref()
                .expect("the soft renderer is back after each refinement")
                .model();
            self.visibility = Some(SoftVisibility::new(self.gpu.clone(), model)?);
        }
        let v = self.visibility.as_mut().expect("just built");
        Ok(v.visibility(&[poses])?.remove(0))
    }

    /// The object kinds, in order.
    pub fn kinds(&self) -> &[ObjectKind] {
        &self.kinds
    }

    /// Object `o`'s errors at `estimate` against `truth`, and its ADD-S (cans) or ADD (m).
    pub fn errors(&self, o: usize, estimate: &Pose, truth: &Pose) -> (PoseErrors, f64) {
        let add = if is_symmetric(&self.kinds[o]) {
            add_s(estimate, truth, &self.points[o])
        } else {
            add(estimate, truth, &self.points[o])
        };
        (PoseErrors::between(estimate, truth), add)
    }

    /// Per object, whether the camera's render of the answer explains `observed` over the pixels
    /// where that object is in front (see [`crate::detection`]); `background` is the empty
    /// scene at the camera's size. An object hidden entirely counts as not found.
    pub fn detect(
        &mut self,
        observed: &softpose_core::RgbaImage,
        background: &softpose_core::RgbaImage,
        answer: &[Pose],
        min_explained: f64,
    ) -> crate::Result<Vec<crate::detection::Detection>> {
        let render = self
            .hard
            .render_objects(answer)
            .map_err(crate::Error::from)?;
        let ids = self.hard.object_ids(answer).map_err(crate::Error::from)?;
        (0..answer.len())
            .map(|o| {
                let footprint: Vec<bool> = ids.iter().map(|&i| i as usize == o + 1).collect();
                crate::detection::Detection::new(
                    &render,
                    &footprint,
                    background,
                    observed,
                    min_explained,
                )
            })
            .collect()
    }

    /// `observed` beside the camera's renders of `starts` and `answer`.
    pub fn panel_of(
        &mut self,
        observed: &softpose_core::RgbaImage,
        starts: &[Pose],
        answer: &[Pose],
    ) -> Result<softpose_core::RgbaImage> {
        let s = self.hard.render_objects(starts)?;
        let a = self.hard.render_objects(answer)?;
        Ok(softpose_core::RgbaImage::hstack(&[observed, &s, &a]))
    }

    /// The camera's renders of a scene's truth, start and answer, side by side.
    pub fn panel(&mut self, r: &SceneRecord) -> Result<softpose_core::RgbaImage> {
        let mut row = vec![];
        for f in [
            |o: &ObjectRecord| o.truth,
            |o: &ObjectRecord| o.start,
            |o: &ObjectRecord| o.refined,
        ] {
            let poses: Vec<Pose> = r.objects.iter().map(f).collect();
            row.push(self.hard.render_objects(&poses)?);
        }
        Ok(softpose_core::RgbaImage::hstack(&[
            &row[0], &row[1], &row[2],
        ]))
    }

    /// Scene `index` of `s.seed`: generated, observed, refined from offset starts, scored.
    pub fn run_scene(&mut self, s: &ClutterSettings, index: u64) -> Result<SceneRecord> {
        let scene = self
            .physics
            .generate_together(&self.bodies, s.seed, index)?;
        let truth: Vec<Pose> = scene.settled.iter().map(|x| x.pose).collect();
        let resettled: Vec<f64> = self
            .physics
            .settle_together(&self.bodies, &truth)?
            .iter()
            .zip(&truth)
            .map(|(a, t)| (a.pose.translation() - t.translation()).norm())
            .collect();
        let visible: Vec<f64> = self
            .hard
            .visibility(&truth)?
            .into_iter()
            .map(|(seen, alone)| seen as f64 / alone.max(1) as f64)
            .collect();
        let soft_visible = self.soft_visibility(&truth)?;
        let observed = self.hard.render_objects(&truth)?;
        let (starts, found) = match s.init {
            ClutterInit::Perturbed => {
                let mut r = rng::seeded(s.seed ^ START_SALT, index);
                let starts: Vec<Pose> = truth
                    .iter()
                    .map(|t| offset(t, s.start_position, s.start_rotation, &mut r))
                    .collect::<Result<_>>()?;
                (starts, None)
            }
            ClutterInit::Auto => {
                let found = self.search(&observed, &s.search)?;
                (found.starts.clone(), Some(found))
            }
        };
        let answer = self.refine_from(
            s,
            &observed,
            &starts,
            found.as_ref().map(|f| &f.candidates),
            index,
        )?;
        let soft = self
            .soft
            .as_mut()
            .expect("the soft renderer is back after refine");
        let loss_truth = soft.loss_scenes(&[truth.as_slice()])?[0];
        let refined = &answer.poses;
        let objects = (0..truth.len())
            .map(|o| {
                let k = &self.kinds[o];
                let sym = is_symmetric(k);
                let score = |p: &Pose| {
                    if sym {
                        add_s(p, &truth[o], &self.points[o])
                    } else {
                        add(p, &truth[o], &self.points[o])
                    }
                };
                ObjectRecord {
                    name: k.name.clone(),
                    obj_id: k.obj_id,
                    symmetric: sym,
                    visible: visible[o],
                    soft_visible: soft_visible[o],
                    at_rest: scene.settled[o].asleep,
                    truth: truth[o],
                    start: starts[o],
                    refined: refined[o],
                    start_errors: PoseErrors::between(&starts[o], &truth[o]),
                    refined_errors: PoseErrors::between(&refined[o], &truth[o]),
                    start_add: score(&starts[o]),
                    refined_add: score(&refined[o]),
                    diameter: self.diameters[o],
                    resettled: resettled[o],
                }
            })
            .collect();
        Ok(SceneRecord {
            scene: index,
            objects,
            loss_truth,
            loss_start: answer.loss_start,
            loss_refined: answer.loss,
            renders: answer.renders,
            settles: answer.settles,
            iterations: s.warmup + s.steps,
            seconds: answer.seconds,
            acceptance: answer.acceptance,
            search_seconds: found.as_ref().map_or(0.0, |f| f.seconds),
            search_candidates: found.as_ref().map_or(0, |f| f.silhouettes + f.renders),
        })
    }

    /// Uses `background` (the empty scene, camera or soft size) for the soft renderer instead
    /// of the configuration's bin rendered by the camera.
    pub fn set_background(&mut self, background: &softpose_core::RgbaImage) -> Result<()> {
        let meshes: Vec<_> = self.kinds.iter().map(|k| k.mesh.clone()).collect();
        let model = SoftModel::with_objects(&self.cfg, &meshes, background)?;
        self.soft = Some(SoftRenderer::from_model(self.gpu.clone(), model)?);
        self.coarse = None;
        self.visibility = None;
        Ok(())
    }

    /// Refines every object's pose jointly against `observed` (the camera's image) from
    /// `starts` (one per object, in the kinds' order); `stream` seeds the chains with
    /// `s.seed`.
    pub fn refine(
        &mut self,
        s: &ClutterSettings,
        observed: &softpose_core::RgbaImage,
        starts: &[Pose],
        stream: u64,
    ) -> Result<JointAnswer> {
        self.refine_from(s, observed, starts, None, stream)
    }

    /// [`ClutterBench::refine`] with, per object, candidate poses (the scene search's) that its
    /// block re-seeds it from with probability `s.proposals`.
    pub fn refine_from(
        &mut self,
        s: &ClutterSettings,
        observed: &softpose_core::RgbaImage,
        starts: &[Pose],
        candidates: Option<&Vec<Vec<Pose>>>,
        stream: u64,
    ) -> Result<JointAnswer> {
        if !(s.proposals.is_finite() && (0.0..1.0).contains(&s.proposals)) {
            return Err(Error::Config(format!(
                "the re-seeding probability must be in [0, 1), got {}",
                s.proposals
            )));
        }
        if starts.len() != self.kinds.len() {
            return Err(Error::Usage(format!(
                "{} starts for {} objects: give one start pose per object",
                starts.len(),
                self.kinds.len()
            )));
        }
        if !(s.tau.is_finite() && s.tau > 0.0) {
            return Err(Error::Config(format!(
                "tau must be a positive number, got {}",
                s.tau
            )));
        }
        let mut soft = self
            .soft
            .take()
            .expect("the soft renderer is back after each refinement");
        let start_loss = soft
            .set_observation(observed)
            .and_then(|_| soft.loss_scenes(&[starts]));
        let start_loss = match start_loss {
            Ok(l) => l[0],
            Err(e) => {
                self.soft = Some(soft);
                return Err(e);
            }
        };
        let mut target = SceneTarget::new(
            self.physics.clone(),
            self.bodies.clone(),
            soft,
            s.tau,
            starts.to_vec(),
        )?;
        let mixtures = candidates
            .filter(|_| s.proposals > 0.0)
            .map(|c| reseeding(&target, c));
        let outcome = match mixtures.transpose() {
            Ok(m) => self.chains(s, stream, &mut target, m.as_deref()),
            Err(e) => Err(e),
        };
        let stats = target.stats;
        let mut soft = target.into_renderer();
        let answer = outcome.and_then(|(poses, seconds, acceptance)| {
            let loss = soft.loss_scenes(&[poses.as_slice()])?[0];
            Ok(JointAnswer {
                poses,
                loss_start: start_loss,
                loss,
                renders: stats.renders,
                settles: stats.settles,
                seconds,
                acceptance,
            })
        });
        self.soft = Some(soft);
        answer
    }

    /// Runs the chains; returns the best state's settled poses, the wall time and the
    /// acceptance rate.
    fn chains(
        &self,
        s: &ClutterSettings,
        index: u64,
        target: &mut SceneTarget,
        mixtures: Option<&[GaussianMixture]>,
    ) -> Result<(Vec<Pose>, f64, f64)> {
        let k = target.object_count();
        let mut kernels: Vec<Box<dyn Kernel>> = (0..s.chains)
            .map(|_| {
                Box::new(Blocks::equal(k, OBJECT_DIM, |o| {
                    let local = base_kernel(s.sampler, s.leapfrog, Coordinates::Full);
                    match mixtures {
                        Some(m) => Box::new(DataDriven::new(local, m[o].clone(), s.proposals)),
                        None => local,
                    }
                })) as Box<dyn Kernel>
            })
            .collect();
        let mut ks: Vec<&mut dyn Kernel> = kernels
            .iter_mut()
            .map(|b| b.as_mut() as &mut dyn Kernel)
            .collect();
        let x0 = vec![vec![0.0; k * OBJECT_DIM]; s.chains];
        let mut rngs: Vec<_> = (0..s.chains as u64)
            .map(|c| rng::seeded(s.seed ^ CHAIN_SALT, index * 1000 + c))
            .collect();
        let t0 = Instant::now();
        let chains = run_chains(&mut ks, target, &x0, s.warmup, s.steps, &mut rngs)
            .map_err(|e| Error::Usage(e.to_string()))?;
        let seconds = t0.elapsed().as_secs_f64();
        if let Some(e) = &target.last_error {
            return Err(Error::Gpu(format!("the soft renderer failed: {e}")));
        }
        let best = chains
            .iter()
            .filter_map(|c| c.best())
            .max_by(|a, b| a.log_p.total_cmp(&b.log_p))
            .filter(|b| b.log_p.is_finite())
            .ok_or_else(|| {
                Error::Usage("every state of every chain left the bin: no answer".into())
            })?;
        let settled = target
            .settled(&best.x)
            .ok_or_else(|| Error::Usage("the best state has no settled poses".into()))?;
        let acceptance =
            chains.iter().map(|c| c.acceptance_rate()).sum::<f64>() / chains.len() as f64;
        Ok((settled, seconds, acceptance))
    }
}

/// Per object, the re-seeding proposal of its block: a Gaussian mixture, of equal weights, at
/// the block coordinates of each of its candidates, with the scales of refine's data-driven
/// proposals (4.5 mm per axis, 0.15 rad per rotation axis).
fn reseeding(target: &SceneTarget, candidates: &[Vec<Pose>]) -> Result<Vec<GaussianMixture>> {
    if candidates.len() != target.object_count() || candidates.iter().any(|c| c.is_empty()) {
        return Err(Error::Usage(format!(
            "re-seeding needs candidates for each of the {} objects",
            target.object_count()
        )));
    }
    let stds = vec![0.0045, 0.0045, 0.0045, 0.15, 0.15, 0.15];
    candidates
        .iter()
        .enumerate()
        .map(|(o, c)| {
            let means: Vec<Vec<f64>> = c.iter().map(|p| target.object_coordinates(o, p)).collect();
            GaussianMixture::new(vec![1.0; means.len()], means, vec![stds.clone(); c.len()])
                .map_err(|e| Error::Config(e.to_string()))
        })
        .collect()
}

/// Per object kind (and all), over objects at least [`MIN_VISIBLE`] visible: mean errors before
/// and after, ADD(-S) recall at 0.1 d.
#[derive(Clone, Debug, Serialize)]
pub struct KindSummary {
    /// The kind ("all" for every object).
    pub name: String,
    /// Objects scored.
    pub objects: usize,
    /// Objects left out for being under [`MIN_VISIBLE`] visible.
    pub hidden: usize,
    /// Mean position error of the starts (m).
    pub start_position: f64,
    /// Mean position error of the answers (m).
    pub position: f64,
    /// Mean rotation error of the starts (rad).
    pub start_rotation: f64,
    /// Mean rotation error of the answers (rad): geodesic, or the axis angle for the cans.
    pub rotation: f64,
    /// Mean ADD(-S) of the answers (m).
    pub add: f64,
    /// Share of answers with ADD(-S) under a tenth of the diameter.
    pub recall: f64,
    /// The same share for the starts.
    pub start_recall: f64,
    /// Mean distance (m) the true objects move when their scene is settled again.
    pub resettled: f64,
}

/// [`rotation_error`] for an object of `kind` with errors `e`.
pub fn rotation_error_of(kind: &ObjectKind, e: &PoseErrors) -> f64 {
    if is_symmetric(kind) {
        e.axis
    } else {
        e.rotation
    }
}

/// The rotation error a user of this object would quote: a can's axis angle (its roll shows
/// only in the label), the geodesic angle otherwise.
pub fn rotation_error(o: &ObjectRecord, refined: bool) -> f64 {
    let e = if refined {
        &o.refined_errors
    } else {
        &o.start_errors
    };
    if o.symmetric { e.axis } else { e.rotation }
}

/// The table rows: every kind, then all objects.
pub fn summarise(records: &[SceneRecord]) -> Vec<KindSummary> {
    let mut names: Vec<String> = vec![];
    for o in records.iter().flat_map(|r| &r.objects) {
        if !names.contains(&o.name) {
            names.push(o.name.clone());
        }
    }
    names.push("all".into());
    names
        .iter()
        .map(|name| {
            let all: Vec<&ObjectRecord> = records
                .iter()
                .flat_map(|r| &r.objects)
                .filter(|o| name == "all" || &o.name == name)
                .collect();
            let seen: Vec<&&ObjectRecord> =
                all.iter().filter(|o| o.visible >= MIN_VISIBLE).collect();
            let mean = |f: &dyn Fn(&ObjectRecord) -> f64| {
                stats::mean(&seen.iter().map(|o| f(o)).collect::<Vec<_>>())
            };
            let share = |f: &dyn Fn(&ObjectRecord) -> bool| {
                seen.iter().filter(|o| f(o)).count() as f64 / seen.len().max(1) as f64
            };
            KindSummary {
                name: name.clone(),
                objects: seen.len(),
                hidden: all.len() - seen.len(),
                start_position: mean(&|o| o.start_errors.position),
                position: mean(&|o| o.refined_errors.position),
                start_rotation: mean(&|o| rotation_error(o, false)),
                rotation: mean(&|o| rotation_error(o, true)),
                add: mean(&|o| o.refined_add),
                recall: share(&|o| o.refined_add < 0.1 * o.diameter),
                start_recall: share(&|o| o.start_add < 0.1 * o.diameter),
                resettled: mean(&|o| o.resettled),
            }
        })
        .collect()
}

/// A Markdown table of the summaries.
pub fn table(rows: &[KindSummary]) -> String {
    let mut s = String::from(
        "| object | scored (hidden) | position mm: start -> answer | rotation rad: start -> answer | ADD(-S) mm | recall 0.1d: start -> answer | truth re-settled mm |\n|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        s += &format!(
            "| {} | {} ({}) | {:.1} -> {:.1} | {:.3} -> {:.3} | {:.1} | {:.2} -> {:.2} | {:.1} |\n",
            r.name,
            r.objects,
            r.hidden,
            1000.0 * r.start_position,
            1000.0 * r.position,
            r.start_rotation,
            r.rotation,
            1000.0 * r.add,
            r.start_recall,
            r.recall,
            1000.0 * r.resettled
        );
    }
    s
}

/// The BOP challenge CSV: one line per object of every scene (im_id = scene, scene_id 0, score
/// exp(-meanL1) of the answer, time the scene's chains' seconds).
pub fn bop_csv(records: &[SceneRecord], camera: &Camera) -> String {
    let mut s = String::from(BOP_RESULTS_HEADER);
    s.push('\n');
    for r in records {
        for o in &r.objects {
            let gt = BopGt {
                obj_id: o.obj_id,
                ..BopGt::new(camera, &o.refined)
            };
            let line = BopResult {
                scene_id: 0,
                im_id: r.scene,
                obj_id: o.obj_id,
                score: (-r.loss_refined).exp(),
                gt,
                time: r.seconds,
            };
            s += &line.csv_line();
            s.push('\n');
        }
    }
    s
}
