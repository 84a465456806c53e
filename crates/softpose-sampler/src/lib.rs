//! MCMC kernels over a generic log density (no renderer, no physics: the pose target that
//! scores renders lives in `softpose-eval`): random-walk Metropolis-Hastings (the write-up's),
//! MALA and HMC with step sizes adapted by dual averaging, plus the diagnostics Stan and ArviZ
//! users expect (acceptance, divergences, bulk ESS, split R-hat).
//!
//! The kernels only need `log p(x)` and a deterministic vector field `g(x)` standing in for its
//! gradient: MALA's exact forward/backward proposal densities and HMC's reversible,
//! volume-preserving leapfrog keep `p` stationary for any such `g`, so a surrogate gradient (the
//! renderer's gradient at the settled pose) changes efficiency, never correctness.

pub mod adapt;
pub mod blocks;
pub mod chain;
pub mod data_driven;
pub mod diagnostics;
pub mod kernels;

pub use blocks::Blocks;
pub use chain::{Chain, Record, run, run_chains, run_chains_until};
pub use data_driven::{DataDriven, GaussianMixture};
pub use kernels::{Hmc, Kernel, Mala, Mh, ModeJump, State, Step};

/// Why a run cannot start.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A kernel that follows the gradient was given a density without one.
    #[error(
        "the {kernel} kernel follows the gradient, but this density has none \
         (use random-walk Metropolis-Hastings, or a density with a gradient)"
    )]
    NoGradient {
        /// The kernel's name ([`Kernel::name`]).
        kernel: &'static str,
    },
    /// Chains advanced together need one kernel, one start and one generator each.
    #[error(
        "{kernels} kernel(s), {starts} start(s) and {generators} generator(s): give one of each per chain"
    )]
    Mismatch {
        /// Kernels given.
        kernels: usize,
        /// Starts given.
        starts: usize,
        /// Random generators given.
        generators: usize,
    },
    /// A start's length is not the density's dimension.
    #[error("a start has {start} coordinates but the density has {density}")]
    Dimension {
        /// The density's dimension ([`Density::dim`]).
        density: usize,
        /// The start's length.
        start: usize,
    },
}

/// A log density (up to a constant) and a gradient-like field. `-inf` marks impossible states.
pub trait Density {
    /// Number of coordinates of `x`.
    fn dim(&self) -> usize;
    /// Whether `log_density_and_grad` returns a real field (default true); kernels that follow
    /// it refuse a density without one.
    fn has_gradient(&self) -> bool {
        true
    }
    /// `log p(x)` up to a constant; `-inf` where `x` is impossible.
    fn log_density(&mut self, x: &[f64]) -> f64;
    /// `log p(x)` and the field `g(x)` used as its gradient.
    fn log_density_and_grad(&mut self, x: &[f64]) -> (f64, Vec<f64>);
    /// Several points at once (chains advanced together); densities that can batch their work,
    /// like the pose target's renders, override this.
    fn evaluate_batch(&mut self, xs: &[Vec<f64>], with_grad: bool) -> Vec<(f64, Option<Vec<f64>>)> {
        xs.iter()
            .map(|x| kernels::evaluate(self, x, with_grad))
            .collect()
    }
}
