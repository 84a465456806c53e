//! Everything one trial needs, built once: physics, the camera renderer (observations), the soft
//! renderer (likelihood), the empty-bin background and the network.

use std::sync::Arc;

use crate::target::{Likelihood, PoseTarget};
use softpose_assets::Mesh;
use softpose_core::{Pose, RgbaImage, SceneConfig};
use softpose_net::PoseEstimator;
use softpose_physics::Physics;
use softpose_physics::scene::Scene;
use softpose_render::{Gpu, HardRenderer, SoftRenderer};
use softpose_sampler::Chain;

use crate::refine::{RefineSettings, Refined, refine};
use crate::{Error, Result};

/// Where a trial's chain starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InitMode {
    /// The network's full estimate, settled.
    Network,
    /// The network's position, lying at a uniform random yaw in [0, 2 pi), settled: the
    /// write-up's main test.
    NetworkPosition,
    /// The truth moved [`PERTURB_M`] in a uniformly random direction and turned [`PERTURB_RAD`]
    /// about a uniformly random axis, not settled (the chain settles it): the full-mode test
    /// of how far refinement brings a nearby start.
    Perturbed,
    /// Scored starts (see [`crate::candidates`]): the silhouette's and the network's
    /// candidates at both ends and every roll, scored in one batched render, the object's
    /// appearance fitted at the best; one distinct start per chain.
    Scored,
}

/// Model points of ADD and ADD-S: up to this many mesh vertices.
pub const MODEL_POINTS: usize = 500;

/// Distance of a perturbed start from the truth (m).
pub const PERTURB_M: f64 = 0.01;
/// Angle of a perturbed start from the truth (rad): 20 degrees.
pub const PERTURB_RAD: f64 = 20.0 * std::f64::consts::PI / 180.0;

/// `pose` moved by `dist` and turned by `angle`, both in uniformly random directions.
pub fn perturbed(pose: &Pose, dist: f64, angle: f64, rng: &mut impl rand::Rng) -> Pose {
    let mut unit = || -> nalgebra::Vector3<f64> {
        loop {
            let v = nalgebra::Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let n = v.norm();
            if (1e-3..=1.0).contains(&n) {
                return v / n;
            }
        }
    };
    let t = unit() * dist;
    let w = unit() * angle;
    let mut p = *pose;
    p.0.translation.vector += t;
    p.0.rotation = nalgebra::UnitQuaternion::from_scaled_axis(w) * p.0.rotation;
    p
}

impl InitMode {
    /// A start by its kebab-case name: scored, network, network-position or perturbed.
    pub fn parse(s: &str) -> Result<InitMode> {
        match s {
            "network" => Ok(InitMode::Network),
            "network-position" => Ok(InitMode::NetworkPosition),
            "perturbed" => Ok(InitMode::Perturbed),
            "scored" => Ok(InitMode::Scored),
            o => Err(Error::Usage(format!(
                "unknown start {o:?}: use scored, network, network-position or perturbed"
            ))),
        }
    }
}

/// Stream of the random start yaws: trial i of seed s draws from `seeded(s ^ START_STREAM, i)`,
/// so every command starts trial i at the same place.
const START_STREAM: u64 = 0x5354_4152_5400_0000;

/// One trial's inputs.
pub struct Trial {
    /// Trial index (scene `index` of the seed).
    pub index: usize,
    /// The scene's settled pose.
    pub truth: Pose,
    /// The camera's image of the scene.
    pub observed: RgbaImage,
    /// The network's estimate from `observed` (its axis and best turn when it has orientation
    /// heads, see `Prediction::best_pose`).
    pub network: Pose,
    /// The first chain's start.
    pub start: Pose,
    /// One start per chain (scored starts), or the single start every chain spreads from.
    pub starts: Vec<Pose>,
    /// What the chains score against: the observation, with the object's fitted appearance
    /// undone for scored starts.
    pub chain_observation: RgbaImage,
    /// What the start search found (scored starts only).
    pub search: Option<crate::candidates::Found>,
    /// The data-driven proposals' modes: the search's best distinct candidates (up to
    /// `refine::PROPOSAL_MODES`) and the network's most probable turns (see
    /// [`crate::candidates::Found::modes`]); none without a search.
    pub modes: Vec<crate::candidates::Mode>,
}

/// Everything one trial needs (see the module docs), built once and reused over trials and
/// samplers.
pub struct Workbench {
    /// The scenes' physics: generates scenes and settles poses.
    pub physics: Physics,
    /// The camera's raster renderer: observations and figure panels.
    pub hard: HardRenderer,
    soft: Option<SoftRenderer>,
    /// `soft` at the start search's coarse size (see `candidates::coarse_renderer`).
    coarse: Option<SoftRenderer>,
    /// The polish stage's renderer (see [`crate::refine::polish_size`]), made when first used.
    fine: Option<SoftRenderer>,
    /// The polish scan's renderer (see [`crate::refine::scan_config`]), made with `fine`.
    scan: Option<SoftRenderer>,
    mesh: Mesh,
    gpu: Arc<Gpu>,
    /// The camera's image of the empty bin.
    pub background: RgbaImage,
    /// The pose network: each trial's network estimate and the start search's network candidates.
    pub estimator: PoseEstimator,
    /// Up to 500 of the mesh's vertices (object frame, every k-th), for ADD and ADD-S.
    pub model_points: Vec<nalgebra::Point3<f64>>,
}

impl Workbench {
    /// Builds the physics and, on `gpu`, the renderers for `config` and `mesh`; renders the empty
    /// bin and samples the model points.
    pub fn new(
        config: &SceneConfig,
        mesh: &Mesh,
        gpu: Arc<Gpu>,
        estimator: PoseEstimator,
    ) -> Result<Self> {
        let physics = Physics::new(config)?;
        let mut hard = HardRenderer::new(gpu.clone(), config, mesh)?;
        let background = hard.render(None)?;
        let soft = SoftRenderer::new(gpu.clone(), config, mesh, &background)?;
        let coarse = crate::candidates::coarse_renderer(
            &soft,
            &crate::candidates::SearchSettings::default(),
        )?;
        let model_points = mesh.sample_points(MODEL_POINTS);
        Ok(Workbench {
            physics,
            hard,
            soft: Some(soft),
            coarse,
            fine: None,
            scan: None,
            mesh: mesh.clone(),
            gpu,
            background,
            estimator,
            model_points,
        })
    }

    /// Scene `index` of `seed` and the camera's image of it.
    pub fn scene(&mut self, seed: u64, index: u64) -> Result<(Scene, RgbaImage)> {
        let scene = self.physics.generate(seed, index)?;
        let observed = self.hard.render(Some(&scene.settled.pose))?;
        Ok((scene, observed))
    }

    /// Trial `index` of `seed`: the scene, its camera image, the network's estimate and the
    /// start(s) of `chains` chains.
    pub fn trial(
        &mut self,
        seed: u64,
        index: usize,
        init: InitMode,
        chains: usize,
    ) -> Result<Trial> {
        let (scene, observed) = self.scene(seed, index as u64)?;
        let network = self.estimator.predict_one(&observed)?.best_pose()?;
        if init == InitMode::Scored {
            let found = self.search(&observed, chains)?;
            let starts: Vec<Pose> = found.starts.iter().map(|c| c.pose).collect();
            let modes = found.modes(crate::refine::PROPOSAL_MODES);
            return Ok(Trial {
                modes,
                index,
                truth: scene.settled.pose,
                start: starts[0],
                starts,
                chain_observation: found.corrected.clone(),
                observed,
                network,
                search: Some(found),
            });
        }
        let start = self.start(
            &network,
            &scene.settled.pose,
            init,
            &mut softpose_core::rng::seeded(seed ^ START_STREAM, index as u64),
        )?;
        Ok(Trial {
            index,
            truth: scene.settled.pose,
            chain_observation: observed.clone(),
            observed,
            network,
            start,
            starts: vec![start],
            search: None,
            modes: vec![],
        })
    }

    /// Scored starts for `observed` (see [`crate::candidates::search`]).
    pub fn search(
        &mut self,
        observed: &RgbaImage,
        chains: usize,
    ) -> Result<crate::candidates::Found> {
        let soft = self
            .soft
            .as_mut()
            .ok_or_else(|| Error::Usage("soft renderer lost by an earlier failure".into()))?;
        let camera = self.physics.config().camera()?;
        // Scenes of lying cans are searched among lying candidates only.
        let settings = crate::candidates::SearchSettings {
            lying_only: self.physics.config().spawn.orientation
                == softpose_core::config::SpawnOrientation::Lying,
            ..Default::default()
        };
        let (matched, _) = crate::appearance::match_background(observed, &self.background)?;
        let proposals = crate::candidates::propose(
            &matched,
            Some(&self.background),
            &camera,
            &self.physics,
            Some(&self.estimator),
            &settings,
        );
        let mut found = crate::candidates::search(
            soft,
            self.coarse.as_mut(),
            &self.physics,
            observed,
            &self.background,
            proposals.candidates,
            chains,
            &settings,
        )?;
        found.notes = proposals.notes;
        Ok(found)
    }

    /// The start of a trial: for the network modes the settled start (an estimate physics
    /// cannot settle, outside the bin, is used as it is; the chain then settles its own
    /// proposals); for `Perturbed` the perturbed truth as it is.
    pub fn start(
        &self,
        network: &Pose,
        truth: &Pose,
        init: InitMode,
        rng: &mut impl rand::Rng,
    ) -> Result<Pose> {
        let raw = match init {
            InitMode::Perturbed => return Ok(perturbed(truth, PERTURB_M, PERTURB_RAD, rng)),
            InitMode::Network | InitMode::Scored => *network,
            InitMode::NetworkPosition => {
                let t = network.translation();
                let z = self.physics.config().resting_height()
                    + self.physics.config().spawn.drop_height;
                Pose::lying(t.x, t.y, z, rng.random_range(0.0..std::f64::consts::TAU))?
            }
        };
        Ok(self.physics.settle(&raw).map(|s| s.pose).unwrap_or(raw))
    }

    /// Refines from `starts` (one, or one per chain) against `observed` with the soft likelihood;
    /// `modes` feed the data-driven proposals when `s.proposals` is above 0.
    pub fn refine(
        &mut self,
        observed: &RgbaImage,
        starts: &[Pose],
        modes: &[crate::candidates::Mode],
        s: &RefineSettings,
        seed: u64,
        stop: &mut dyn FnMut(&[Chain]) -> bool,
    ) -> Result<Refined> {
        let mut soft = self
            .soft
            .take()
            .ok_or_else(|| Error::Usage("soft renderer lost by an earlier failure".into()))?;
        if let Err(e) = soft.set_observation(observed) {
            self.soft = Some(soft);
            return Err(e.into());
        }
        let s = &s.for_start(&starts[0]);
        let mut target = PoseTarget::new(
            self.physics.clone(),
            Likelihood::Soft(soft),
            s.tau,
            s.coordinates,
            starts[0],
        )?;
        let out = refine(&mut target, starts, modes, s, seed, stop);
        if let Likelihood::Soft(r) = target.into_likelihood() {
            self.soft = Some(r);
        }
        out
    }

    /// The polish stage (see [`crate::refine::polish`]) after [`Workbench::refine`]: a scan
    /// of `turns` turns at `answer` and at the poses of `also` (the chains' first start), then `steps` steps of `s.chains` chains from `answer` at
    /// [`crate::refine::polish_size`] of the camera, under the light the first stage used,
    /// against `observed` (the first stage's observation); `s` as the chains ran (an `Auto`
    /// left in it is resolved by `answer`). With `refit` (the camera's raw image of a trial
    /// whose starts were scored) every scanned turn gets its own appearance, as the start
    /// search's profile does. `None` when the camera gives no finer size than the first stage's.
    #[allow(clippy::too_many_arguments)]
    pub fn polish(
        &mut self,
        observed: &RgbaImage,
        answer: &Pose,
        also: &[Pose],
        s: &RefineSettings,
        steps: usize,
        turns: usize,
        refit: Option<&RgbaImage>,
        seed: u64,
    ) -> Result<Option<crate::refine::Polished>> {
        if self.scan.is_none()
            && refit.is_some()
            && let Some(cfg) = crate::refine::polish_config(self.physics.config())?
        {
            let cfg = crate::refine::scan_config(&cfg);
            let scan = SoftRenderer::new(self.gpu.clone(), &cfg, &self.mesh, &self.background)?;
            self.scan = Some(scan);
        }
        let Some(mut fine) = self.fine_renderer()? else {
            return Ok(None);
        };
        let light = self
            .soft
            .as_ref()
            .ok_or_else(|| Error::Usage("soft renderer lost by an earlier failure".into()))?
            .model()
            .light;
        let out = (|| {
            fine.set_lighting(light.ambient, light.directional, light.direction)?;
            fine.set_observation(observed)?;
            Ok::<_, Error>(())
        })();
        if let Err(e) = out {
            self.fine = Some(fine);
            return Err(e);
        }
        let matched = match refit {
            Some(raw) => Some(crate::appearance::match_background(raw, &self.background)?.0),
            None => None,
        };
        let lights = crate::candidates::light_hypotheses(self.physics.config());
        let refit = matched.as_ref().map(|m| crate::refine::Refit {
            observed: m,
            first: observed,
            background: &self.background,
            scanner: self.scan.as_mut(),
            lights: &lights,
        });
        let s = &s.for_start(answer);
        let mut target = PoseTarget::new(
            self.physics.clone(),
            Likelihood::Soft(fine),
            s.tau,
            s.coordinates,
            *answer,
        )?;
        let out = crate::refine::polish(&mut target, answer, also, s, steps, turns, refit, seed);
        if let Likelihood::Soft(r) = target.into_likelihood() {
            self.fine = Some(r);
        }
        out.map(Some)
    }

    /// Soft meanL1 (0-255) of `pose` as it is (not settled) against `observed`, under the light
    /// of the last refinement: at the polish stage's size when `fine`, else the chains'.
    pub fn mean_l1(&mut self, observed: &RgbaImage, pose: &Pose, fine: bool) -> Result<f64> {
        let soft = if fine {
            self.fine.as_mut()
        } else {
            self.soft.as_mut()
        }
        .ok_or_else(|| Error::Usage("no soft renderer of that size made yet".into()))?;
        soft.set_observation(observed)?;
        Ok(soft.loss(std::slice::from_ref(pose))?[0])
    }

    /// The polish stage's renderer, taken out (made on first use); `None` when the camera's
    /// polish size is the soft size.
    fn fine_renderer(&mut self) -> Result<Option<SoftRenderer>> {
        if let Some(f) = self.fine.take() {
            return Ok(Some(f));
        }
        let Some(cfg) = crate::refine::polish_config(self.physics.config())? else {
            return Ok(None);
        };
        Ok(Some(SoftRenderer::new(
            self.gpu.clone(),
            &cfg,
            &self.mesh,
            &self.background,
        )?))
    }

    /// Seconds per evaluation of the soft likelihood at batch 1 on `observed` near `pose`:
    /// (forward only, with gradient), medians of `n` calls each.
    pub fn measure_costs(
        &mut self,
        observed: &RgbaImage,
        pose: &Pose,
        n: usize,
    ) -> Result<(f64, f64)> {
        let soft = self
            .soft
            .as_mut()
            .ok_or_else(|| Error::Usage("no soft renderer".into()))?;
        soft.set_observation(observed)?;
        let mut fwd = Vec::new();
        let mut grad = Vec::new();
        for _ in 0..n {
            let t = std::time::Instant::now();
            soft.loss(std::slice::from_ref(pose))?;
            fwd.push(t.elapsed().as_secs_f64());
            let t = std::time::Instant::now();
            soft.loss_grad(std::slice::from_ref(pose))?;
            grad.push(t.elapsed().as_secs_f64());
        }
        Ok((crate::stats::median(&fwd), crate::stats::median(&grad)))
    }
}

/// Images stacked top to bottom (widths must match; narrower rows are padded black).
pub fn vstack(rows: &[RgbaImage]) -> RgbaImage {
    let w = rows.iter().map(|r| r.width).max().unwrap_or(0);
    let h: u32 = rows.iter().map(|r| r.height).sum();
    let mut out = RgbaImage::filled(w, h, [0, 0, 0, 255]);
    let mut y0 = 0;
    for r in rows {
        for y in 0..r.height {
            let src = &r.data[(4 * y * r.width) as usize..(4 * (y + 1) * r.width) as usize];
            let o = (4 * (y0 + y) * w) as usize;
            out.data[o..o + src.len()].copy_from_slice(src);
        }
        y0 += r.height;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perturbed_starts_are_exactly_that_far() {
        let truth = Pose::lying(0.02, -0.05, 0.049, 0.7).unwrap();
        let mut rng = softpose_core::rng::seeded(3, 0);
        let mut dirs = vec![];
        for _ in 0..20 {
            let p = perturbed(&truth, PERTURB_M, PERTURB_RAD, &mut rng);
            let d = p.translation() - truth.translation();
            assert!((d.norm() - PERTURB_M).abs() < 1e-12);
            let a = p.rotation().angle_to(&truth.rotation());
            assert!((a - PERTURB_RAD).abs() < 1e-9, "{a}");
            dirs.push(d / d.norm());
        }
        // Random directions, not one direction twenty times.
        let mean = dirs.iter().sum::<nalgebra::Vector3<f64>>() / 20.0;
        assert!(mean.norm() < 0.6, "{mean:?}");
    }
}
