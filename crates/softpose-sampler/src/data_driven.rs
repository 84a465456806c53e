//! Data-driven proposals: a mixture of Gaussians built from the image (the start search's
//! candidates, a network's estimate), proposed as an independence Metropolis-Hastings move and
//! mixed with a local kernel. The acceptance uses the proposal's density at both ends, so the
//! move keeps the target exactly; mixed with probabilities that do not depend on the state, the
//! mixture does too. It lets a chain jump between modes that local moves cannot cross (the can's
//! two ends, its rolls).

use rand::Rng as _;
use rand_distr::{Distribution, StandardNormal};
use softpose_core::rng::Rng;

use crate::kernels::{Kernel, Pending, State, Step, metropolis_step};

/// A mixture of axis-aligned Gaussians: component k has weight `weights[k]` (normalised on
/// construction), mean `means[k]` and per-coordinate standard deviations `stds[k]`.
///
/// A coordinate may be periodic (an angle): its Gaussians are then wrapped onto one period, so
/// the density is periodic too, and draws are placed at the copy nearest the chain's state.
#[derive(Clone, Debug)]
pub struct GaussianMixture {
    weights: Vec<f64>,
    means: Vec<Vec<f64>>,
    stds: Vec<Vec<f64>>,
    periods: Vec<Option<f64>>,
}

/// Copies of a wrapped Gaussian summed on each side: with standard deviations up to a quarter of
/// the period the next copy weighs under 1e-30.
const WRAPS: i32 = 3;

/// Why a mixture cannot be built.
#[derive(Debug, thiserror::Error)]
#[error("Gaussian mixture: {0}")]
pub struct MixtureError(String);

impl GaussianMixture {
    /// Components of equal or given weight. Errors: no component, lengths that differ, a weight
    /// that is negative or not finite, weights summing to 0, a standard deviation that is not
    /// positive and finite, or a mean that is not finite.
    pub fn new(
        weights: Vec<f64>,
        means: Vec<Vec<f64>>,
        stds: Vec<Vec<f64>>,
    ) -> Result<Self, MixtureError> {
        let n = means.len();
        if n == 0 {
            return Err(MixtureError("no component".into()));
        }
        if weights.len() != n || stds.len() != n {
            return Err(MixtureError(format!(
                "{} weights, {n} means and {} standard deviation vectors: give one of each per \
                 component",
                weights.len(),
                stds.len()
            )));
        }
        let dim = means[0].len();
        for (m, s) in means.iter().zip(&stds) {
            if m.len() != dim || s.len() != dim {
                return Err(MixtureError(format!(
                    "a component has {} coordinates and {} standard deviations, the first {dim}",
                    m.len(),
                    s.len()
                )));
            }
            if m.iter().any(|v| !v.is_finite()) {
                return Err(MixtureError(format!("mean {m:?} is not finite")));
            }
            if s.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
                return Err(MixtureError(format!(
                    "standard deviations {s:?} must be positive numbers"
                )));
            }
        }
        if weights.iter().any(|w| !(w.is_finite() && *w >= 0.0)) {
            return Err(MixtureError(format!(
                "weights {weights:?} must be numbers >= 0"
            )));
        }
        let total: f64 = weights.iter().sum();
        if total <= 0.0 {
            return Err(MixtureError("the weights sum to 0".into()));
        }
        Ok(GaussianMixture {
            weights: weights.iter().map(|w| w / total).collect(),
            periods: vec![None; dim],
            means,
            stds,
        })
    }

    /// The same mixture with coordinate `i` periodic of period `periods[i]` where given (2 pi for
    /// an angle). Errors: a length other than the dimension, a period that is not positive and
    /// finite, or a standard deviation over a quarter of its period.
    pub fn with_periods(mut self, periods: Vec<Option<f64>>) -> Result<Self, MixtureError> {
        if periods.len() != self.dim() {
            return Err(MixtureError(format!(
                "{} periods for {} coordinates",
                periods.len(),
                self.dim()
            )));
        }
        for (i, p) in periods.iter().enumerate() {
            let Some(p) = p else { continue };
            if !(p.is_finite() && *p > 0.0) {
                return Err(MixtureError(format!(
                    "period {p} must be a positive number"
                )));
            }
            if self.stds.iter().any(|s| s[i] > 0.25 * p) {
                return Err(MixtureError(format!(
                    "coordinate {i}: a standard deviation over a quarter of its period {p}"
                )));
            }
        }
        self.periods = periods;
        Ok(self)
    }

    /// Number of coordinates.
    pub fn dim(&self) -> usize {
        self.means[0].len()
    }

    /// Number of components.
    pub fn len(&self) -> usize {
        self.means.len()
    }

    /// Always false: a mixture has at least one component.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The normalised weights.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// The component means.
    pub fn means(&self) -> &[Vec<f64>] {
        &self.means
    }

    /// One draw (a component by weight, then its Gaussian), its periodic coordinates moved by
    /// whole periods to the copy nearest `near`.
    pub fn sample_near(&self, near: &[f64], rng: &mut Rng) -> Vec<f64> {
        let mut x = self.sample(rng);
        for ((xi, p), ni) in x.iter_mut().zip(&self.periods).zip(near) {
            if let Some(p) = p {
                *xi += p * ((ni - *xi) / p).round();
            }
        }
        x
    }

    /// One draw: a component by weight, then its Gaussian.
    pub fn sample(&self, rng: &mut Rng) -> Vec<f64> {
        let mut u = rng.random::<f64>();
        let mut k = self.weights.len() - 1;
        for (i, w) in self.weights.iter().enumerate() {
            if u < *w {
                k = i;
                break;
            }
            u -= w;
        }
        self.means[k]
            .iter()
            .zip(&self.stds[k])
            .map(|(m, s)| {
                let z: f64 = StandardNormal.sample(rng);
                m + s * z
            })
            .collect()
    }

    /// The normalised log density at `x` (log-sum-exp over the components; per period for the
    /// periodic coordinates).
    pub fn log_density(&self, x: &[f64]) -> f64 {
        let terms: Vec<f64> = self
            .weights
            .iter()
            .zip(self.means.iter().zip(&self.stds))
            .filter(|(w, _)| **w > 0.0)
            .map(|(w, (m, s))| {
                w.ln()
                    + (0..x.len())
                        .map(|i| log_normal_1d(x[i] - m[i], s[i], self.periods[i]))
                        .sum::<f64>()
            })
            .collect();
        log_sum_exp(&terms)
    }
}

fn log_sum_exp(terms: &[f64]) -> f64 {
    let top = terms.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !top.is_finite() {
        return top;
    }
    top + terms.iter().map(|t| (t - top).exp()).sum::<f64>().ln()
}

/// log N(d; 0, s), wrapped onto `period` when given.
fn log_normal_1d(d: f64, s: f64, period: Option<f64>) -> f64 {
    let c = -s.ln() - 0.5 * std::f64::consts::TAU.ln();
    let at = |d: f64| -0.5 * (d / s).powi(2) + c;
    match period {
        None => at(d),
        Some(p) => {
            let d = d - p * (d / p).round();
            let copies: Vec<f64> = (-WRAPS..=WRAPS).map(|k| at(d + k as f64 * p)).collect();
            log_sum_exp(&copies)
        }
    }
}

/// Any kernel mixed with data-driven independence proposals: with probability `probability` the
/// transition instead draws x' from `proposal` and accepts it with probability
/// min(1, p(x') q(x) / (p(x) q(x'))). Both moves leave p invariant, so the mixture does too.
pub struct DataDriven {
    /// The kernel of the local transitions.
    pub inner: Box<dyn Kernel>,
    /// The independence proposal q.
    pub proposal: GaussianMixture,
    /// Probability in [0, 1] that a transition is a data-driven proposal.
    pub probability: f64,
    proposing: bool,
    last_was_proposal: bool,
}

impl DataDriven {
    /// `inner` mixed with draws from `proposal`, taken with `probability`; panics unless it is
    /// in [0, 1].
    pub fn new(inner: Box<dyn Kernel>, proposal: GaussianMixture, probability: f64) -> Self {
        assert!(
            (0.0..=1.0).contains(&probability),
            "proposal probability in [0, 1]"
        );
        DataDriven {
            inner,
            proposal,
            probability,
            proposing: false,
            last_was_proposal: false,
        }
    }

    /// Whether the transition last begun was a data-driven proposal.
    pub fn last_was_proposal(&self) -> bool {
        self.last_was_proposal
    }
}

impl Kernel for DataDriven {
    fn name(&self) -> &'static str {
        match self.inner.name() {
            "mh" => "mh+data",
            "mala" => "mala+data",
            "hmc" => "hmc+data",
            _ => "data-driven mixture",
        }
    }
    fn needs_grad(&self) -> bool {
        self.inner.needs_grad()
    }
    fn begin(&mut self, s: &State, rng: &mut Rng) -> Pending {
        self.proposing = self.probability > 0.0 && rng.random::<f64>() < self.probability;
        self.last_was_proposal = self.proposing;
        if !self.proposing {
            return self.inner.begin(s, rng);
        }
        Pending::at(self.proposal.sample_near(&s.x, rng))
    }
    fn advance(
        &mut self,
        s: &State,
        pending: &mut Pending,
        log_p: f64,
        grad: Option<Vec<f64>>,
        rng: &mut Rng,
    ) -> Option<Step> {
        if !self.proposing {
            return self.inner.advance(s, pending, log_p, grad, rng);
        }
        let log_q_ratio =
            self.proposal.log_density(&s.x) - self.proposal.log_density(&pending.point);
        Some(metropolis_step(
            s,
            &pending.point,
            log_p,
            grad,
            log_q_ratio,
            rng,
        ))
    }
    fn adapt(&mut self, accept_stat: f64) {
        // Step sizes learn from the local moves only.
        if !self.last_was_proposal {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mixture_density_integrates_to_one_and_samples_match_it() {
        let m = GaussianMixture::new(
            vec![1.0, 3.0],
            vec![vec![-2.0], vec![1.0]],
            vec![vec![0.5], vec![1.5]],
        )
        .unwrap();
        assert_eq!(m.weights(), &[0.25, 0.75]);
        // Riemann sum over [-12, 12].
        let h = 1e-3;
        let total: f64 = (0..24_000)
            .map(|i| m.log_density(&[-12.0 + (i as f64 + 0.5) * h]).exp() * h)
            .sum();
        assert!((total - 1.0).abs() < 1e-6, "{total}");
        // Mean 0.25 * -2 + 0.75 * 1 = 0.25 from draws.
        let mut r = softpose_core::rng::seeded(5, 0);
        let n = 40_000;
        let mean: f64 = (0..n).map(|_| m.sample(&mut r)[0]).sum::<f64>() / n as f64;
        assert!((mean - 0.25).abs() < 0.03, "{mean}");
    }

    #[test]
    fn wrapped_density_integrates_to_one_over_a_period_and_draws_land_near_the_state() {
        let tau = std::f64::consts::TAU;
        let m = GaussianMixture::new(
            vec![1.0, 1.0],
            vec![vec![3.0], vec![-1.0]],
            vec![vec![0.8], vec![0.3]],
        )
        .unwrap()
        .with_periods(vec![Some(tau)])
        .unwrap();
        let h = 1e-4;
        let n = (tau / h) as usize;
        let total: f64 = (0..n)
            .map(|i| m.log_density(&[10.0 + (i as f64 + 0.5) * h]).exp() * h)
            .sum();
        assert!((total - 1.0).abs() < 1e-3, "{total}");
        // Periodic: equal a period apart.
        assert!((m.log_density(&[0.4]) - m.log_density(&[0.4 + 3.0 * tau])).abs() < 1e-9);
        let mut r = softpose_core::rng::seeded(6, 0);
        for _ in 0..100 {
            let x = m.sample_near(&[20.0], &mut r)[0];
            assert!((x - 20.0).abs() <= 0.5 * tau + 1e-9, "{x}");
        }
        let too_wide = GaussianMixture::new(vec![1.0], vec![vec![0.0]], vec![vec![2.0]]).unwrap();
        assert!(too_wide.with_periods(vec![Some(tau)]).is_err());
    }

    #[test]
    fn bad_mixtures_are_errors() {
        let ok = || (vec![1.0], vec![vec![0.0, 0.0]], vec![vec![1.0, 1.0]]);
        assert!(GaussianMixture::new(vec![], vec![], vec![]).is_err());
        let (w, m, _) = ok();
        assert!(GaussianMixture::new(w, m, vec![vec![1.0, 0.0]]).is_err());
        let (_, m, s) = ok();
        assert!(GaussianMixture::new(vec![-1.0], m, s).is_err());
        let (_, m, s) = ok();
        assert!(GaussianMixture::new(vec![0.0], m, s).is_err());
        let (w, _, s) = ok();
        assert!(GaussianMixture::new(w, vec![vec![f64::NAN, 0.0]], s).is_err());
        let (w, _, s) = ok();
        assert!(GaussianMixture::new(w, vec![vec![0.0]], s).is_err());
        let (w, m, s) = ok();
        assert!(GaussianMixture::new(w, m, s).is_ok());
    }
}
