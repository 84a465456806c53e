//! The three transition kernels. Each takes the current state and returns the next, with what
//! it cost and whether it moved.

use rand::Rng as _;
use rand_distr::{Distribution, StandardNormal};
use softpose_core::rng::Rng;

use crate::Density;
use crate::adapt::DualAveraging;

/// A chain state: position, log density and (for gradient kernels) the field at it.
#[derive(Clone, Debug, PartialEq)]
pub struct State {
    pub x: Vec<f64>,
    pub log_p: f64,
    pub grad: Option<Vec<f64>>,
}

impl State {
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
    pub state: State,
    pub accepted: bool,
    /// min(1, acceptance ratio): the statistic step-size adaptation targets.
    pub accept_stat: f64,
    /// HMC only: the energy error exceeded the divergence bound.
    pub divergent: bool,
    /// The proposal reached a state of zero density (e.g. a can settled outside the bin).
    pub impossible: bool,
    pub density_evals: usize,
    pub grad_evals: usize,
}

pub trait Kernel {
    fn name(&self) -> &'static str;
    fn needs_grad(&self) -> bool;
    fn step(&mut self, d: &mut dyn Density, s: &State, rng: &mut Rng) -> Step;
    /// Warm-up: learn from one transition's acceptance statistic.
    fn adapt(&mut self, _accept_stat: f64) {}
    /// Freeze what warm-up learned.
    fn end_warmup(&mut self) {}
    fn step_size(&self) -> Option<f64> {
        None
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
    fn step(&mut self, d: &mut dyn Density, s: &State, rng: &mut Rng) -> Step {
        let (idx, std) = &self.blocks[rng.random_range(0..self.blocks.len())];
        let mut x = s.x.clone();
        for (&i, &sd) in idx.iter().zip(std) {
            x[i] += sd * normal(rng);
        }
        let log_p = d.log_density(&x);
        let (ok, stat) = accept(log_p - s.log_p, rng);
        Step {
            state: if ok {
                State {
                    x,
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
        }
    }
}

/// Metropolis-adjusted Langevin: x' = x + (eps^2 / 2) S^2 g(x) + eps S xi, with the exact
/// forward and reverse proposal densities in the acceptance ratio. S is a diagonal scale.
#[derive(Clone, Debug)]
pub struct Mala {
    pub scale: Vec<f64>,
    pub eps: f64,
    adapt: Option<DualAveraging>,
}

impl Mala {
    pub const TARGET_ACCEPT: f64 = 0.574;

    pub fn new(scale: Vec<f64>, eps: f64) -> Mala {
        Mala {
            scale,
            eps,
            adapt: Some(DualAveraging::new(eps, Self::TARGET_ACCEPT)),
        }
    }

    fn log_q(&self, to: &[f64], from: &[f64], g_from: &[f64]) -> f64 {
        let e2 = self.eps * self.eps;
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
    fn step(&mut self, d: &mut dyn Density, s: &State, rng: &mut Rng) -> Step {
        let g = s.grad.as_ref().expect("MALA states carry their gradient");
        let e2 = self.eps * self.eps;
        let x: Vec<f64> = (0..s.x.len())
            .map(|i| {
                let s2 = self.scale[i] * self.scale[i];
                s.x[i] + 0.5 * e2 * s2 * g[i] + self.eps * self.scale[i] * normal(rng)
            })
            .collect();
        let (log_p, g2) = d.log_density_and_grad(&x);
        let impossible = log_p == f64::NEG_INFINITY;
        let log_ratio = if impossible {
            f64::NEG_INFINITY
        } else {
            log_p - s.log_p + self.log_q(&s.x, &x, &g2) - self.log_q(&x, &s.x, g)
        };
        let (ok, stat) = accept(log_ratio, rng);
        Step {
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
        }
    }
    fn adapt(&mut self, accept_stat: f64) {
        if let Some(a) = &mut self.adapt {
            self.eps = a.update(accept_stat);
        }
    }
    fn end_warmup(&mut self) {
        if let Some(a) = self.adapt.take() {
            self.eps = a.final_step();
        }
    }
    fn step_size(&self) -> Option<f64> {
        Some(self.eps)
    }
}

/// Hamiltonian Monte Carlo: L leapfrog steps with a diagonal mass matrix (inverse mass S^2),
/// exact Hamiltonian acceptance, and divergence detection (energy error above `max_energy_error`).
/// Every leapfrog position is evaluated (for poses: settled) before its field is used.
#[derive(Clone, Debug)]
pub struct Hmc {
    pub scale: Vec<f64>,
    pub eps: f64,
    pub leapfrog_steps: usize,
    pub max_energy_error: f64,
    adapt: Option<DualAveraging>,
}

impl Hmc {
    pub const TARGET_ACCEPT: f64 = 0.8;

    pub fn new(scale: Vec<f64>, eps: f64, leapfrog_steps: usize) -> Hmc {
        Hmc {
            scale,
            eps,
            leapfrog_steps: leapfrog_steps.max(1),
            max_energy_error: 1000.0,
            adapt: Some(DualAveraging::new(eps, Self::TARGET_ACCEPT)),
        }
    }

    fn kinetic(&self, p: &[f64]) -> f64 {
        p.iter()
            .zip(&self.scale)
            .map(|(p, s)| 0.5 * p * p * s * s)
            .sum()
    }
}

impl Kernel for Hmc {
    fn name(&self) -> &'static str {
        "hmc"
    }
    fn needs_grad(&self) -> bool {
        true
    }
    fn step(&mut self, d: &mut dyn Density, s: &State, rng: &mut Rng) -> Step {
        let n = s.x.len();
        // Momentum ~ N(0, M) with M = S^-2.
        let p0: Vec<f64> = (0..n).map(|i| normal(rng) / self.scale[i]).collect();
        let h0 = -s.log_p + self.kinetic(&p0);
        let mut x = s.x.clone();
        let mut p = p0;
        let mut g = s.grad.clone().expect("HMC states carry their gradient");
        let mut log_p = s.log_p;
        let (mut evals, mut impossible) = (0, false);
        for _ in 0..self.leapfrog_steps {
            for i in 0..n {
                p[i] += 0.5 * self.eps * g[i];
                x[i] += self.eps * self.scale[i] * self.scale[i] * p[i];
            }
            let (lp, g2) = d.log_density_and_grad(&x);
            evals += 1;
            log_p = lp;
            g = g2;
            if lp == f64::NEG_INFINITY || !lp.is_finite() {
                impossible = lp == f64::NEG_INFINITY;
                break;
            }
            for i in 0..n {
                p[i] += 0.5 * self.eps * g[i];
            }
        }
        let h1 = -log_p + self.kinetic(&p);
        let energy_error = h1 - h0;
        let divergent =
            !impossible && (!energy_error.is_finite() || energy_error > self.max_energy_error);
        let log_ratio = if impossible || divergent {
            f64::NEG_INFINITY
        } else {
            -energy_error
        };
        let (ok, stat) = accept(log_ratio, rng);
        Step {
            state: if ok {
                State {
                    x,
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
            density_evals: evals,
            grad_evals: evals,
        }
    }
    fn adapt(&mut self, accept_stat: f64) {
        if let Some(a) = &mut self.adapt {
            self.eps = a.update(accept_stat);
        }
    }
    fn end_warmup(&mut self) {
        if let Some(a) = self.adapt.take() {
            self.eps = a.final_step();
        }
    }
    fn step_size(&self) -> Option<f64> {
        Some(self.eps)
    }
}
