//! The three transition kernels. Each takes the current state and returns the next, with what
//! it cost and whether it moved.

use rand::Rng as _;
use rand_distr::{Distribution, StandardNormal};
use softpose_core::rng::Rng;

use crate::Density;
use crate::adapt::AdaptiveStep;

/// A chain state: position, log density and (for gradient kernels) the field at it.
#[derive(Clone, Debug, PartialEq)]
pub struct State {
    /// Position in the density's coordinates.
    pub x: Vec<f64>,
    /// `log p(x)`; `-inf` for an impossible state.
    pub log_p: f64,
    /// The field `g(x)`, present when the kernels need it.
    pub grad: Option<Vec<f64>>,
}

impl State {
    /// Evaluates `d` at `x`, with the field when `with_grad`.
    pub fn new(d: &mut dyn Density, x: Vec<f64>, with_grad: bool) -> State {
        if with_grad {
            let (log_p, g) = d.log_density_and_grad(&x);
            State {
                x,
                log_p,
                grad: Some(g),
            }
        } else {
            let log_p = d.log_density(&x);
            State {
                x,
                log_p,
                grad: None,
            }
        }
    }
}

/// What one transition did.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// The next state (the current one again when the proposal was rejected).
    pub state: State,
    /// Whether the proposal was accepted.
    pub accepted: bool,
    /// min(1, acceptance ratio): the statistic step-size adaptation targets.
    pub accept_stat: f64,
    /// HMC only: the energy error exceeded the divergence bound.
    pub divergent: bool,
    /// The proposal reached a state of zero density (e.g. a can settled outside the bin).
    pub impossible: bool,
    /// Density evaluations the transition made (HMC: one per leapfrog step).
    pub density_evals: usize,
    /// Field evaluations the transition made.
    pub grad_evals: usize,
}

/// A transition in progress: the kernel waits for the density (and field) at `point`.
/// Splitting transitions this way lets many chains be advanced together, their evaluations
/// batched (one renderer call for all chains' proposals).
#[derive(Clone, Debug)]
pub struct Pending {
    /// Where the density (and field) is wanted next.
    pub point: Vec<f64>,
    momentum: Vec<f64>,
    h0: f64,
    leapfrogs: usize,
}

impl Pending {
    pub(crate) fn at(point: Vec<f64>) -> Pending {
        Pending {
            point,
            momentum: vec![],
            h0: 0.0,
            leapfrogs: 0,
        }
    }
}

/// A transition kernel. Transitions are split into [`Kernel::begin`] and [`Kernel::advance`] so
/// that many chains can share batched evaluations; [`Kernel::step`] runs one alone.
pub trait Kernel {
    /// Short name for records: "mh", "mala", "hmc", or one of them with "+jump".
    fn name(&self) -> &'static str;
    /// Whether evaluations must carry the field; such kernels refuse a density without one.
    fn needs_grad(&self) -> bool;
    /// Starts a transition from `s`.
    fn begin(&mut self, s: &State, rng: &mut Rng) -> Pending;
    /// Takes the evaluation at `pending.point` (`grad` present when the kernel needs it) and
    /// either finishes the transition or moves `pending.point` and asks again (`None`).
    fn advance(
        &mut self,
        s: &State,
        pending: &mut Pending,
        log_p: f64,
        grad: Option<Vec<f64>>,
        rng: &mut Rng,
    ) -> Option<Step>;
    /// Warm-up: learn from one transition's acceptance statistic.
    fn adapt(&mut self, _accept_stat: f64) {}
    /// Freeze what warm-up learned.
    fn end_warmup(&mut self) {}
    /// The current step size of a kernel that adapts one (frozen after warm-up); `None` by
    /// default.
    fn step_size(&self) -> Option<f64> {
        None
    }
    /// One whole transition against `d`.
    fn step(&mut self, d: &mut dyn Density, s: &State, rng: &mut Rng) -> Step {
        let mut p = self.begin(s, rng);
        loop {
            let (lp, g) = evaluate(d, &p.point, self.needs_grad());
            if let Some(step) = self.advance(s, &mut p, lp, g, rng) {
                return step;
            }
        }
    }
}

/// `log p` and, if asked, the field at `x`.
pub fn evaluate<D: Density + ?Sized>(
    d: &mut D,
    x: &[f64],
    with_grad: bool,
) -> (f64, Option<Vec<f64>>) {
    if with_grad {
        let (lp, g) = d.log_density_and_grad(x);
        (lp, Some(g))
    } else {
        (d.log_density(x), None)
    }
}

fn normal(rng: &mut Rng) -> f64 {
    StandardNormal.sample(rng)
}

fn accept(log_ratio: f64, rng: &mut Rng) -> (bool, f64) {
    let stat = if log_ratio.is_nan() {
        0.0
    } else {
        log_ratio.min(0.0).exp()
    };
    (rng.random::<f64>() < stat, stat)
}

/// The one-evaluation Metropolis-Hastings step the mixed-in moves end with: `point`, where the
/// density is `log_p` (and the field `grad`), accepted with probability
/// min(1, exp(log_p - s.log_p + log_q_ratio)), `log_q_ratio` = log q(x | x') - log q(x' | x)
/// (0 for a symmetric move). An impossible point is rejected without a draw.
pub(crate) fn metropolis_step(
    s: &State,
    point: &[f64],
    log_p: f64,
    grad: Option<Vec<f64>>,
    log_q_ratio: f64,
    rng: &mut Rng,
) -> Step {
    let log_ratio = log_p - s.log_p + log_q_ratio;
    let accept_stat = if log_ratio.is_nan() {
        0.0
    } else {
        log_ratio.min(0.0).exp()
    };
    let accepted = log_p.is_finite() && rng.random::<f64>() < accept_stat;
    let grad_evals = usize::from(grad.is_some());
    let state = if accepted {
        State {
            x: point.to_vec(),
            log_p,
            grad,
        }
    } else {
        s.clone()
    };
    Step {
        state,
        accepted,
        accept_stat,
        divergent: false,
        impossible: !log_p.is_finite(),
        density_evals: 1,
        grad_evals,
    }
}

/// Random-walk Metropolis-Hastings with block proposals: each step picks one block uniformly and
/// adds independent normal noise to its coordinates. The write-up's kernel is two blocks over
/// (x, y, yaw): translation (x, y) with variance 0.001 and yaw with variance pi/4.
#[derive(Clone, Debug)]
pub struct Mh {
    /// (coordinates, standard deviations) per block.
    pub blocks: Vec<(Vec<usize>, Vec<f64>)>,
}

impl Mh {
    /// The write-up's proposal over lying coordinates (x, y, yaw).
    pub fn write_up() -> Mh {
        let t = 0.001f64.sqrt();
        Mh {
            blocks: vec![
                (vec![0, 1], vec![t, t]),
                (vec![2], vec![(std::f64::consts::PI / 4.0).sqrt()]),
            ],
        }
    }

    /// One block with the given standard deviation on every coordinate.
    pub fn isotropic(stds: Vec<f64>) -> Mh {
        Mh {
            blocks: vec![((0..stds.len()).collect(), stds)],
        }
    }
}

impl Kernel for Mh {
    fn name(&self) -> &'static str {
        "mh"
    }
    fn needs_grad(&self) -> bool {
        false
    }
    fn begin(&mut self, s: &State, rng: &mut Rng) -> Pending {
        let (idx, std) = &self.blocks[rng.random_range(0..self.blocks.len())];
        let mut x = s.x.clone();
        for (&i, &sd) in idx.iter().zip(std) {
            x[i] += sd * normal(rng);
        }
        Pending::at(x)
    }
    fn advance(
        &mut self,
        s: &State,
        p: &mut Pending,
        log_p: f64,
        _grad: Option<Vec<f64>>,
        rng: &mut Rng,
    ) -> Option<Step> {
        let (ok, stat) = accept(log_p - s.log_p, rng);
        Some(Step {
            state: if ok {
                State {
                    x: std::mem::take(&mut p.point),
                    log_p,
                    grad: None,
                }
            } else {
                s.clone()
            },
            accepted: ok,
            accept_stat: stat,
            divergent: false,
            impossible: log_p == f64::NEG_INFINITY,
            density_evals: 1,
            grad_evals: 0,
        })
    }
}

/// Metropolis-adjusted Langevin: x' = x + (eps^2 / 2) S^2 g(x) + eps S xi, with the exact
/// forward and reverse proposal densities in the acceptance ratio. S is a diagonal scale.
#[derive(Clone, Debug)]
pub struct Mala {
    /// The diagonal scale S, one entry per coordinate.
    pub scale: Vec<f64>,
    /// The step size eps, adapted during warm-up towards [`Mala::TARGET_ACCEPT`].
    pub step: AdaptiveStep,
}

impl Mala {
    /// The acceptance statistic warm-up aims at (0.574, optimal for MALA).
    pub const TARGET_ACCEPT: f64 = 0.574;

    /// MALA with scale `scale` and initial step size `eps`.
    pub fn new(scale: Vec<f64>, eps: f64) -> Mala {
        Mala {
            scale,
            step: AdaptiveStep::new(eps, Self::TARGET_ACCEPT),
        }
    }

    fn log_q(&self, to: &[f64], from: &[f64], g_from: &[f64]) -> f64 {
        let e2 = self.step.eps * self.step.eps;
        (0..to.len())
            .map(|i| {
                let s2 = self.scale[i] * self.scale[i];
                let mean = from[i] + 0.5 * e2 * s2 * g_from[i];
                -(to[i] - mean).powi(2) / (2.0 * e2 * s2)
            })
            .sum()
    }
}

impl Kernel for Mala {
    fn name(&self) -> &'static str {
        "mala"
    }
    fn needs_grad(&self) -> bool {
        true
    }
    fn begin(&mut self, s: &State, rng: &mut Rng) -> Pending {
        let g = s.grad.as_ref().expect("MALA states carry their gradient");
        let e2 = self.step.eps * self.step.eps;
        Pending::at(
            (0..s.x.len())
                .map(|i| {
                    let s2 = self.scale[i] * self.scale[i];
                    s.x[i] + 0.5 * e2 * s2 * g[i] + self.step.eps * self.scale[i] * normal(rng)
                })
                .collect(),
        )
    }
    fn advance(
        &mut self,
        s: &State,
        p: &mut Pending,
        log_p: f64,
        grad: Option<Vec<f64>>,
        rng: &mut Rng,
    ) -> Option<Step> {
        let g = s.grad.as_ref().expect("MALA states carry their gradient");
        let g2 = grad.expect("MALA evaluations carry the field");
        let x = std::mem::take(&mut p.point);
        let impossible = log_p == f64::NEG_INFINITY;
        let log_ratio = if impossible {
            f64::NEG_INFINITY
        } else {
            log_p - s.log_p + self.log_q(&s.x, &x, &g2) - self.log_q(&x, &s.x, g)
        };
        let (ok, stat) = accept(log_ratio, rng);
        Some(Step {
            state: if ok {
                State {
                    x,
                    log_p,
                    grad: Some(g2),
                }
            } else {
                s.clone()
            },
            accepted: ok,
            accept_stat: stat,
            divergent: false,
            impossible,
            density_evals: 1,
            grad_evals: 1,
        })
    }
    fn adapt(&mut self, accept_stat: f64) {
        self.step.learn(accept_stat);
    }
    fn end_warmup(&mut self) {
        self.step.freeze();
    }
    fn step_size(&self) -> Option<f64> {
        Some(self.step.eps)
    }
}

/// Hamiltonian Monte Carlo: L leapfrog steps with a diagonal mass matrix (inverse mass S^2),
/// exact Hamiltonian acceptance, and divergence detection (energy error above `max_energy_error`).
/// Every leapfrog position is evaluated (for poses: settled) before its field is used.
#[derive(Clone, Debug)]
pub struct Hmc {
    /// The diagonal scale S, one entry per coordinate: the inverse mass is S^2.
    pub scale: Vec<f64>,
    /// The leapfrog step size eps, adapted during warm-up towards [`Hmc::TARGET_ACCEPT`].
    pub step: AdaptiveStep,
    /// Leapfrog steps L per transition (at least 1).
    pub leapfrog_steps: usize,
    /// Energy error above which a transition is divergent and rejected (default 1000, as in Stan).
    pub max_energy_error: f64,
}

impl Hmc {
    /// The acceptance statistic warm-up aims at (0.8, Stan's default).
    pub const TARGET_ACCEPT: f64 = 0.8;

    /// HMC with scale `scale`, initial step size `eps` and `leapfrog_steps` leapfrog steps (at
    /// least 1).
    pub fn new(scale: Vec<f64>, eps: f64, leapfrog_steps: usize) -> Hmc {
        Hmc {
            scale,
            step: AdaptiveStep::new(eps, Self::TARGET_ACCEPT),
            leapfrog_steps: leapfrog_steps.max(1),
            max_energy_error: 1000.0,
        }
    }

    fn kinetic(&self, p: &[f64]) -> f64 {
        p.iter()
            .zip(&self.scale)
            .map(|(p, s)| 0.5 * p * p * s * s)
            .sum()
    }
}

impl Hmc {
    /// Moves the position a full step with the current momentum: the next point to evaluate.
    fn drift(&self, x: &mut [f64], p: &[f64]) {
        for i in 0..x.len() {
            x[i] += self.step.eps * self.scale[i] * self.scale[i] * p[i];
        }
    }
}

impl Kernel for Hmc {
    fn name(&self) -> &'static str {
        "hmc"
    }
    fn needs_grad(&self) -> bool {
        true
    }
    fn begin(&mut self, s: &State, rng: &mut Rng) -> Pending {
        let n = s.x.len();
        // Momentum ~ N(0, M) with M = S^-2.
        let mut p: Vec<f64> = (0..n).map(|i| normal(rng) / self.scale[i]).collect();
        let h0 = -s.log_p + self.kinetic(&p);
        let g = s.grad.as_ref().expect("HMC states carry their gradient");
        for i in 0..n {
            p[i] += 0.5 * self.step.eps * g[i];
        }
        let mut x = s.x.clone();
        self.drift(&mut x, &p);
        Pending {
            point: x,
            momentum: p,
            h0,
            leapfrogs: 0,
        }
    }
    fn advance(
        &mut self,
        s: &State,
        pd: &mut Pending,
        log_p: f64,
        grad: Option<Vec<f64>>,
        rng: &mut Rng,
    ) -> Option<Step> {
        let g = grad.expect("HMC evaluations carry the field");
        pd.leapfrogs += 1;
        let impossible = log_p == f64::NEG_INFINITY;
        let broken = impossible || !log_p.is_finite();
        for i in 0..g.len() {
            pd.momentum[i] += 0.5 * self.step.eps * g[i];
        }
        if !broken && pd.leapfrogs < self.leapfrog_steps {
            for i in 0..g.len() {
                pd.momentum[i] += 0.5 * self.step.eps * g[i];
            }
            let p = pd.momentum.clone();
            self.drift(&mut pd.point, &p);
            return None;
        }
        let h1 = -log_p + self.kinetic(&pd.momentum);
        let energy_error = h1 - pd.h0;
        let divergent =
            !impossible && (!energy_error.is_finite() || energy_error > self.max_energy_error);
        let log_ratio = if impossible || divergent {
            f64::NEG_INFINITY
        } else {
            -energy_error
        };
        let (ok, stat) = accept(log_ratio, rng);
        Some(Step {
            state: if ok {
                State {
                    x: std::mem::take(&mut pd.point),
                    log_p,
                    grad: Some(g),
                }
            } else {
                s.clone()
            },
            accepted: ok,
            accept_stat: stat,
            divergent,
            impossible,
            density_evals: pd.leapfrogs,
            grad_evals: pd.leapfrogs,
        })
    }
    fn adapt(&mut self, accept_stat: f64) {
        self.step.learn(accept_stat);
    }
    fn end_warmup(&mut self) {
        self.step.freeze();
    }
    fn step_size(&self) -> Option<f64> {
        Some(self.step.eps)
    }
}

/// Any kernel mixed with a mode jump: with probability `probability` the transition instead
/// proposes `x[coordinate] +- offset` (sign by a fair coin, so the proposal is symmetric) and
/// accepts it by the Metropolis ratio. Both moves leave the target invariant, so the mixture does
/// too. In lying mode a half-turn in yaw (offset pi) jumps between the two silhouettes' basins that
/// only the label tells apart, which local gradient moves rarely cross.
pub struct ModeJump {
    /// The kernel of the transitions that do not jump.
    pub inner: Box<dyn Kernel>,
    /// Index of the coordinate a jump moves (2, yaw, in lying coordinates).
    pub coordinate: usize,
    /// Length of a jump in that coordinate's units (pi for a half-turn in yaw).
    pub offset: f64,
    /// Probability in [0, 1] that a transition is a jump.
    pub probability: f64,
    jumping: bool,
    last_was_jump: bool,
}

impl ModeJump {
    /// `inner` mixed with jumps of `offset` along `coordinate`, taken with `probability`;
    /// panics unless it is in [0, 1].
    pub fn new(inner: Box<dyn Kernel>, coordinate: usize, offset: f64, probability: f64) -> Self {
        assert!(
            (0.0..=1.0).contains(&probability),
            "jump probability in [0, 1]"
        );
        ModeJump {
            inner,
            coordinate,
            offset,
            probability,
            jumping: false,
            last_was_jump: false,
        }
    }
}

impl Kernel for ModeJump {
    fn name(&self) -> &'static str {
        match self.inner.name() {
            "mh" => "mh+jump",
            "mala" => "mala+jump",
            "hmc" => "hmc+jump",
            _ => "jump mixture",
        }
    }
    fn needs_grad(&self) -> bool {
        self.inner.needs_grad()
    }
    fn begin(&mut self, s: &State, rng: &mut Rng) -> Pending {
        self.jumping = self.probability > 0.0 && rng.random::<f64>() < self.probability;
        self.last_was_jump = self.jumping;
        if !self.jumping {
            return self.inner.begin(s, rng);
        }
        let mut x = s.x.clone();
        x[self.coordinate] += if rng.random::<bool>() {
            self.offset
        } else {
            -self.offset
        };
        Pending::at(x)
    }
    fn advance(
        &mut self,
        s: &State,
        pending: &mut Pending,
        log_p: f64,
        grad: Option<Vec<f64>>,
        rng: &mut Rng,
    ) -> Option<Step> {
        if !self.jumping {
            return self.inner.advance(s, pending, log_p, grad, rng);
        }
        // The jump is symmetric: no proposal-density term.
        Some(metropolis_step(s, &pending.point, log_p, grad, 0.0, rng))
    }
    fn adapt(&mut self, accept_stat: f64) {
        // Step sizes learn from the inner kernel's own moves only.
        if !self.last_was_jump {
            self.inner.adapt(accept_stat);
        }
    }
    fn end_warmup(&mut self) {
        self.inner.end_warmup()
    }
    fn step_size(&self) -> Option<f64> {
        self.inner.step_size()
    }
}
