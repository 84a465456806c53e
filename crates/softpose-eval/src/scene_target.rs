//! The target of joint inference over a scene of several objects: the state is every object's
//! pose before settling, u = (u_0, ..., u_{K-1}), each u_k = (dt, omega) about a reference pose,
//! and log p(u) = -meanL1(render_soft(settle_together(u)), observed) / tau. Physics settles all
//! objects together, so a move of one can push another; the soft renderer draws them in one
//! pass and gives the gradient by each object's pose (settling's Jacobian taken as the
//! identity, as for one object: a deterministic field, so MALA and HMC stay exact). A scene
//! where any object settles outside the bin has log p = -infinity.
//!
//! Block kernels ([`softpose_sampler::Blocks`]) with one block of six coordinates per object
//! move one object at a time.

use std::collections::HashMap;

use nalgebra::Vector3;
use softpose_core::{Error, Pose, Result};
use softpose_physics::{Body, Physics};
use softpose_render::SoftRenderer;
use softpose_sampler::Density;

use crate::target::TargetStats;

/// Coordinates per object: (dt, omega) about its reference pose.
pub const OBJECT_DIM: usize = 6;

#[derive(Clone, Debug)]
struct Eval {
    log_p: f64,
    grad: Vec<f64>,
    has_grad: bool,
    settled: Option<Vec<Pose>>,
}

/// The [`Density`] of joint inference (see the module docs). Evaluations are cached by their
/// exact coordinates.
pub struct SceneTarget {
    physics: Physics,
    bodies: Vec<Body>,
    renderer: SoftRenderer,
    tau: f64,
    references: Vec<Pose>,
    cache: HashMap<Vec<u64>, Eval>,
    /// What the target has done so far (a settle is one joint settle of every object).
    pub stats: TargetStats,
    /// The last renderer error, if any.
    pub last_error: Option<String>,
}

impl SceneTarget {
    /// `renderer` draws the scene's objects in the order of `bodies` and holds the observation;
    /// `references` (one per object) are the poses the coordinates start from.
    pub fn new(
        physics: Physics,
        bodies: Vec<Body>,
        renderer: SoftRenderer,
        tau: f64,
        references: Vec<Pose>,
    ) -> Result<SceneTarget> {
        if !(tau.is_finite() && tau > 0.0) {
            return Err(Error::Config(format!(
                "tau must be a positive number, got {tau}"
            )));
        }
        let k = renderer.object_count();
        if bodies.len() != k || references.len() != k {
            return Err(Error::Usage(format!(
                "a scene target of {k} rendered objects got {} bodies and {} reference poses",
                bodies.len(),
                references.len()
            )));
        }
        for r in &references {
            r.check_finite()?;
        }
        Ok(SceneTarget {
            physics,
            bodies,
            renderer,
            tau,
            references,
            cache: HashMap::new(),
            stats: TargetStats::default(),
            last_error: None,
        })
    }

    /// Objects in the scene.
    pub fn object_count(&self) -> usize {
        self.bodies.len()
    }

    /// The renderer (for example to draw the answer).
    pub fn renderer_mut(&mut self) -> &mut SoftRenderer {
        &mut self.renderer
    }

    /// The renderer back, to score another observation without building it again.
    pub fn into_renderer(self) -> SoftRenderer {
        self.renderer
    }

    /// The pre-settle poses of coordinates `u`.
    pub fn poses(&self, u: &[f64]) -> Result<Vec<Pose>> {
        self.references
            .iter()
            .zip(u.chunks_exact(OBJECT_DIM))
            .map(|(r, c)| {
                let p = r.perturbed(
                    Vector3::new(c[0], c[1], c[2]),
                    Vector3::new(c[3], c[4], c[5]),
                );
                p.check_finite()?;
                Ok(p)
            })
            .collect()
    }

    /// Coordinates of the poses (one per object).
    pub fn coordinates(&self, poses: &[Pose]) -> Vec<f64> {
        (0..self.references.len())
            .zip(poses)
            .flat_map(|(o, p)| self.object_coordinates(o, p))
            .collect()
    }

    /// Object `o`'s six coordinates at `pose`.
    pub fn object_coordinates(&self, o: usize, pose: &Pose) -> Vec<f64> {
        let r = &self.references[o];
        let dt = pose.translation() - r.translation();
        let w = (pose.rotation() * r.rotation().inverse()).scaled_axis();
        vec![dt.x, dt.y, dt.z, w.x, w.y, w.z]
    }

    /// The settled poses of coordinates `u`, if they were evaluated and every object stayed in
    /// the bin.
    pub fn settled(&self, u: &[f64]) -> Option<Vec<Pose>> {
        self.cache.get(&key(u)).and_then(|e| e.settled.clone())
    }

    fn impossible(&self) -> Eval {
        Eval {
            log_p: f64::NEG_INFINITY,
            grad: vec![0.0; self.dim()],
            has_grad: true,
            settled: None,
        }
    }

    /// Settles every point not seen before, then scores all of them in one renderer call.
    fn fill(&mut self, xs: &[Vec<f64>], with_grad: bool) {
        let mut todo: Vec<(Vec<u64>, Vec<Pose>)> = vec![];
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
            let settled = self.poses(u).and_then(|p| {
                self.stats.settles += 1;
                self.physics.settle_together(&self.bodies, &p)
            });
            match settled {
                Ok(s) => todo.push((k, s.into_iter().map(|s| s.pose).collect())),
                Err(_) => {
                    self.stats.out_of_bin += 1;
                    let e = self.impossible();
                    self.cache.insert(k, e);
                }
            }
        }
        if todo.is_empty() {
            return;
        }
        let scenes: Vec<&[Pose]> = todo.iter().map(|(_, p)| p.as_slice()).collect();
        self.stats.renders += scenes.len();
        let results: Result<Vec<(f64, Vec<f64>)>> = if with_grad {
            self.stats.gradients += scenes.len();
            self.renderer
                .loss_grad_scenes(&scenes)
                .map(|v| v.into_iter().map(|g| (g.loss, g.grads.concat())).collect())
        } else {
            self.renderer
                .loss_scenes(&scenes)
                .map(|v| v.into_iter().map(|l| (l, vec![0.0; self.dim()])).collect())
        };
        if let Err(e) = &results {
            self.stats.render_errors += scenes.len();
            self.last_error = Some(e.to_string());
        }
        for (i, (k, poses)) in todo.into_iter().enumerate() {
            let e = match &results {
                Ok(r) => Eval {
                    log_p: -r[i].0 / self.tau,
                    grad: r[i].1.iter().map(|g| -g / self.tau).collect(),
                    has_grad: with_grad,
                    settled: Some(poses),
                },
                Err(_) => self.impossible(),
            };
            self.cache.insert(k, e);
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

impl Density for SceneTarget {
    fn dim(&self) -> usize {
        OBJECT_DIM * self.bodies.len()
    }
    fn log_density(&mut self, x: &[f64]) -> f64 {
        self.eval(x, false).log_p
    }
    fn log_density_and_grad(&mut self, x: &[f64]) -> (f64, Vec<f64>) {
        let e = self.eval(x, true);
        (e.log_p, e.grad)
    }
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
