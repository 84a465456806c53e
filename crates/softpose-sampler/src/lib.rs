//! MCMC kernels over a generic log density: random-walk Metropolis-Hastings (the write-up's),
//! MALA and HMC with step sizes adapted by dual averaging, plus the diagnostics Stan and ArviZ
//! users expect (acceptance, divergences, bulk ESS, split R-hat).
//!
//! The kernels only need `log p(x)` and a deterministic vector field `g(x)` standing in for its
//! gradient: MALA's exact forward/backward proposal densities and HMC's reversible,
//! volume-preserving leapfrog keep `p` stationary for any such `g`, so a surrogate gradient (the
//! renderer's gradient at the settled pose) changes efficiency, never correctness.

pub mod adapt;
pub mod chain;
pub mod diagnostics;
pub mod kernels;
pub mod target;

pub use chain::{Chain, Record, run, run_chains, run_chains_until};
pub use kernels::{Hmc, Kernel, Mala, Mh, ModeJump, State, Step};
pub use target::{Coordinates, Likelihood, PoseTarget, TargetStats};

/// A log density (up to a constant) and a gradient-like field. `-inf` marks impossible states.
pub trait Density {
    fn dim(&self) -> usize;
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
