//! The pose target every sampler shares: the state is the pose before settling, u, and
//! log p(u) = -meanL1(render_soft(settle(u)), observed) / tau. Its field is the soft renderer's
//! pose gradient taken at settle(u) (settling's Jacobian taken as the identity), a deterministic
//! function of u, which keeps MALA and HMC exact (see the crate docs). A settled pose outside the
//! bin has log p = -infinity.

use std::collections::HashMap;

use nalgebra::Vector3;
use softpose_core::RgbaImage;
use softpose_core::{Error, Pose, Result};
use softpose_physics::Physics;
use softpose_render::{HardRenderer, LossGrad, SoftRenderer};

use softpose_sampler::Density;

/// Which pose coordinates the chain moves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Coordinates {
    /// (x, y, yaw, roll) of a can lying on its side: roll turns it about its own axis. The pose
    /// is placed at the resting height, so away from the walls settling is the identity.
    Lying,
    /// (x, y, yaw) of a can lying on its side at roll 0, dropped from `spawn.drop_height` and
    /// settled: the write-up's (its scenes are `SpawnRoll::Fixed`).
    Planar,
    /// (dt, omega) about a reference pose: translation plus rotation exp(omega) R.
    Full,
    /// Chosen per start ([`Coordinates::for_start`]): lying when the first start lies on its
    /// side, full otherwise. A target is built with the choice, never with `Auto`.
    Auto,
}

impl Coordinates {
    /// `Auto` resolved for `start`: [`Coordinates::Lying`] when it lies on its side (its axis
    /// within 10 degrees of horizontal), else [`Coordinates::Full`]; the others as they are.
    pub fn for_start(self, start: &Pose) -> Coordinates {
        match self {
            Coordinates::Auto => {
                if softpose_physics::scene::RestKind::of(start)
                    == softpose_physics::scene::RestKind::Side
                {
                    Coordinates::Lying
                } else {
                    Coordinates::Full
                }
            }
            c => c,
        }
    }
}

/// Counters of what the target has done.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TargetStats {
    /// Physics settles run, one per point not served from the cache.
    pub settles: usize,
    /// Soft or raster evaluations; `gradients` of them also computed the pose gradient.
    pub renders: usize,
    /// Of `renders`, those that also computed the pose gradient.
    pub gradients: usize,
    /// Points scored -infinity without a render: the can settled outside the bin (or the
    /// coordinates gave no valid pose).
    pub out_of_bin: usize,
    /// Points served from the cache instead of settled and rendered again.
    pub cache_hits: usize,
    /// Points scored -infinity because the renderer failed (see `PoseTarget::last_error`).
    pub render_errors: usize,
}

#[derive(Clone, Debug)]
struct Eval {
    log_p: f64,
    grad: Vec<f64>,
    /// Whether `grad` was computed (a forward-only evaluation leaves it zero).
    has_grad: bool,
    settled: Option<Pose>,
}

/// What a settled pose is scored with.
// One per run: the size difference between the renderers does not matter.
#[allow(clippy::large_enum_variant)]
pub enum Likelihood {
    /// The soft renderer (holding the observation): meanL1 and its pose gradient.
    Soft(SoftRenderer),
    /// The camera's raster render against the observation: meanL1 only, the write-up's exact
    /// setting. Kernels that need a gradient cannot use it.
    Hard {
        /// The camera's raster renderer.
        renderer: HardRenderer,
        /// The observation it is compared with.
        observed: RgbaImage,
    },
}

impl Likelihood {
    /// Whether it gives a pose gradient: only the soft renderer does.
    pub fn has_gradient(&self) -> bool {
        matches!(self, Likelihood::Soft(_))
    }

    /// meanL1 only: the soft renderer's forward pass, or the raster image.
    fn loss(&mut self, poses: &[Pose]) -> Result<Vec<LossGrad>> {
        match self {
            Likelihood::Soft(r) => Ok(r
                .loss(poses)?
                .into_iter()
                .map(|loss| LossGrad {
                    loss,
                    grad: [0.0; 6],
                })
                .collect()),
            Likelihood::Hard { .. } => self.loss_grad(poses),
        }
    }

    fn loss_grad(&mut self, poses: &[Pose]) -> Result<Vec<LossGrad>> {
        match self {
            Likelihood::Soft(r) => r.loss_grad(poses),
            Likelihood::Hard { renderer, observed } => poses
                .iter()
                .map(|p| {
                    Ok(LossGrad {
                        loss: renderer.render(Some(p))?.mean_l1(observed)?,
                        grad: [0.0; 6],
                    })
                })
                .collect(),
        }
    }
}

impl From<SoftRenderer> for Likelihood {
    fn from(r: SoftRenderer) -> Self {
        Likelihood::Soft(r)
    }
}

/// The [`Density`] every sampler runs on (see the module docs): its state is the pose in one of
/// the [`Coordinates`], and every evaluation is cached by its exact coordinates.
pub struct PoseTarget {
    physics: Physics,
    renderer: Likelihood,
    tau: f64,
    coords: Coordinates,
    reference: Pose,
    cache: HashMap<Vec<u64>, Eval>,
    /// What the target has done so far.
    pub stats: TargetStats,
    /// The last renderer error, if any: a failing GPU must not pass for a bad pose.
    pub last_error: Option<String>,
}

impl PoseTarget {
    /// `renderer` must already hold the observation. `reference` fixes the height (lying) or
    /// the rotation the tangent coordinates start from (full).
    pub fn new(
        physics: Physics,
        renderer: impl Into<Likelihood>,
        tau: f64,
        coords: Coordinates,
        reference: Pose,
    ) -> Result<Self> {
        if !(tau.is_finite() && tau > 0.0) {
            return Err(Error::Config(format!(
                "tau must be a positive number, got {tau}"
            )));
        }
        if coords == Coordinates::Auto {
            return Err(Error::Config(
                "a pose target needs concrete coordinates: resolve Coordinates::Auto with \
                 Coordinates::for_start first"
                    .into(),
            ));
        }
        Ok(PoseTarget {
            physics,
            renderer: renderer.into(),
            tau,
            coords,
            reference,
            cache: HashMap::new(),
            stats: TargetStats::default(),
            last_error: None,
        })
    }

    /// Whether the likelihood gives a pose gradient, which MALA and HMC need.
    pub fn has_gradient(&self) -> bool {
        self.renderer.has_gradient()
    }

    /// The settled pose of coordinates `u`, settled now without rendering (`None` when it
    /// leaves the bin); counted in `stats.settles`.
    pub fn settle(&mut self, u: &[f64]) -> Option<Pose> {
        self.stats.settles += 1;
        let p = self.pose(u).ok()?;
        self.physics.settle(&p).ok().map(|s| s.pose)
    }

    /// `pose` settled through this target's coordinates ([`PoseTarget::settle`] of
    /// [`PoseTarget::coordinates`]): lying coordinates keep its place, yaw and roll only.
    pub fn settle_pose(&mut self, pose: &Pose) -> Option<Pose> {
        let u = self.coordinates(pose);
        self.settle(&u)
    }

    /// Moves the reference to `reference`: full coordinates are then the tangent at it (so a
    /// chain far from the old reference starts at zero). The cache is emptied, since every
    /// coordinate means another pose; `stats` are kept.
    pub fn recentre(&mut self, reference: Pose) {
        self.reference = reference;
        self.cache.clear();
    }

    /// The renderer back, to score another observation without building it again.
    pub fn into_likelihood(self) -> Likelihood {
        self.renderer
    }

    /// What the target scores with (for example to render its answer).
    pub fn likelihood_mut(&mut self) -> &mut Likelihood {
        &mut self.renderer
    }

    /// The pre-settle pose of coordinates `u`.
    pub fn pose(&self, u: &[f64]) -> Result<Pose> {
        match self.coords {
            // At the resting height: clear of the walls it is already at rest (settling returns
            // it unchanged, see `Physics::at_rest_on_the_floor`); at a wall physics pushes it.
            Coordinates::Lying => {
                let z = self.physics.config().resting_height();
                Pose::lying_rolled(u[0], u[1], z, u[2], u[3])
            }
            Coordinates::Planar => Pose::lying(u[0], u[1], self.drop_z(), u[2]),
            Coordinates::Full | Coordinates::Auto => {
                let p = self.reference.perturbed(
                    Vector3::new(u[0], u[1], u[2]),
                    Vector3::new(u[3], u[4], u[5]),
                );
                p.check_finite()?;
                Ok(p)
            }
        }
    }

    fn drop_z(&self) -> f64 {
        self.physics.config().resting_height() + self.physics.config().spawn.drop_height
    }

    /// Which coordinates the chains move (never `Auto`).
    pub fn coordinates_kind(&self) -> Coordinates {
        self.coords
    }

    /// The likelihood temperature: log p = -meanL1 / tau.
    pub fn tau(&self) -> f64 {
        self.tau
    }

    /// Coordinates of a pose (lying: its x, y, yaw and roll; planar: x, y and yaw).
    pub fn coordinates(&self, p: &Pose) -> Vec<f64> {
        let t = p.translation();
        match self.coords {
            Coordinates::Lying => vec![t.x, t.y, p.yaw(), p.roll()],
            Coordinates::Planar => vec![t.x, t.y, p.yaw()],
            Coordinates::Full | Coordinates::Auto => {
                let dt = p.translation() - self.reference.translation();
                let w = (p.rotation() * self.reference.rotation().inverse()).scaled_axis();
                vec![dt.x, dt.y, dt.z, w.x, w.y, w.z]
            }
        }
    }

    /// The settled pose of coordinates `u`, if it was evaluated and stayed in the bin.
    pub fn settled(&self, u: &[f64]) -> Option<Pose> {
        self.cache.get(&key(u)).and_then(|e| e.settled)
    }

    fn eval_from(&self, g: &LossGrad, settled: Pose) -> Eval {
        let grad = match self.coords {
            // Roll turns the pose about its own axis: omega along the settled pose's axis.
            Coordinates::Lying => {
                let [gx, gy, gyaw] = g.lying();
                let w = Vector3::new(g.grad[3], g.grad[4], g.grad[5]);
                [gx, gy, gyaw, w.dot(&settled.axis())]
                    .map(|v| -v / self.tau)
                    .to_vec()
            }
            Coordinates::Planar => g.lying().map(|v| -v / self.tau).to_vec(),
            Coordinates::Full | Coordinates::Auto => g.grad.map(|v| -v / self.tau).to_vec(),
        };
        Eval {
            log_p: -g.loss / self.tau,
            grad,
            has_grad: true,
            settled: Some(settled),
        }
    }

    /// Settles every point not seen before, then scores all of them in one renderer call.
    fn fill(&mut self, xs: &[Vec<f64>], with_grad: bool) {
        let mut todo: Vec<(Vec<u64>, Pose)> = vec![];
        for u in xs {
            let k = key(u);
            if self
                .cache
                .get(&k)
                .is_some_and(|e| e.has_grad || !with_grad || e.settled.is_none())
            {
                self.stats.cache_hits += 1;
                continue;
            }
            if todo.iter().any(|(t, _)| *t == k) {
                continue;
            }
            let settled = self.pose(u).and_then(|p| {
                self.stats.settles += 1;
                self.physics.settle(&p)
            });
            match settled {
                Ok(s) => todo.push((k, s.pose)),
                Err(_) => {
                    self.stats.out_of_bin += 1;
                    self.cache.insert(k, self.impossible());
                }
            }
        }
        if todo.is_empty() {
            return;
        }
        let poses: Vec<Pose> = todo.iter().map(|(_, p)| *p).collect();
        self.stats.renders += poses.len();
        let results = if with_grad {
            self.stats.gradients += poses.len();
            self.renderer.loss_grad(&poses)
        } else {
            self.renderer.loss(&poses)
        };
        if let Err(e) = &results {
            self.stats.render_errors += poses.len();
            self.last_error = Some(e.to_string());
        }
        for (i, (k, pose)) in todo.into_iter().enumerate() {
            let e = match &results {
                Ok(lg) => Eval {
                    has_grad: with_grad,
                    ..self.eval_from(&lg[i], pose)
                },
                Err(_) => self.impossible(),
            };
            self.cache.insert(k, e);
        }
    }

    fn impossible(&self) -> Eval {
        Eval {
            log_p: f64::NEG_INFINITY,
            grad: vec![0.0; self.dim()],
            has_grad: true,
            settled: None,
        }
    }

    fn eval(&mut self, u: &[f64], with_grad: bool) -> Eval {
        self.fill(&[u.to_vec()], with_grad);
        self.cache[&key(u)].clone()
    }
}

fn key(u: &[f64]) -> Vec<u64> {
    u.iter().map(|v| v.to_bits()).collect()
}

impl Density for PoseTarget {
    fn has_gradient(&self) -> bool {
        self.renderer.has_gradient()
    }
    fn dim(&self) -> usize {
        match self.coords {
            Coordinates::Lying => 4,
            Coordinates::Planar => 3,
            Coordinates::Full | Coordinates::Auto => 6,
        }
    }
    fn log_density(&mut self, x: &[f64]) -> f64 {
        self.eval(x, false).log_p
    }
    fn log_density_and_grad(&mut self, x: &[f64]) -> (f64, Vec<f64>) {
        let e = self.eval(x, true);
        (e.log_p, e.grad)
    }
    /// Settles every new point, then renders all of them in one batch.
    fn evaluate_batch(&mut self, xs: &[Vec<f64>], with_grad: bool) -> Vec<(f64, Option<Vec<f64>>)> {
        self.fill(xs, with_grad);
        xs.iter()
            .map(|u| {
                let e = &self.cache[&key(u)];
                (e.log_p, with_grad.then(|| e.grad.clone()))
            })
            .collect()
    }
}
