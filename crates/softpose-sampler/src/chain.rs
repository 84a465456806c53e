//! Running one chain: warm-up (step sizes adapt), then sampling with everything recorded.

use serde::Serialize;
use softpose_core::rng::Rng;

use crate::kernels::{Kernel, Pending, State, Step};
use crate::{Density, Error};

/// One sampling iteration as recorded.
#[derive(Clone, Debug, Serialize)]
pub struct Record {
    /// The state after the iteration (the previous one again when the proposal was rejected).
    pub x: Vec<f64>,
    /// `log p` at `x`.
    pub log_p: f64,
    /// Whether the proposal was accepted.
    pub accepted: bool,
    /// HMC only: the energy error exceeded the divergence bound (the proposal was rejected).
    pub divergent: bool,
    /// The proposal had zero density (e.g. the can settled outside the bin).
    pub impossible: bool,
    /// The chain's density and gradient evaluations so far, start included.
    pub density_evals: usize,
    /// Likewise its gradient evaluations.
    pub grad_evals: usize,
    /// Wall time since the run began, at the end of this iteration.
    pub seconds: f64,
}

/// One chain's run: every warm-up and sampling iteration, the step size and what it cost.
#[derive(Clone, Debug, Serialize)]
pub struct Chain {
    /// Name of the kernel that ran it ([`Kernel::name`]).
    pub kernel: String,
    /// Warm-up iterations, in order (step sizes adapting).
    pub warmup: Vec<Record>,
    /// Sampling iterations after warm-up, in order: the samples.
    pub draws: Vec<Record>,
    /// The kernel's step size at the end of the run (MALA, HMC); `None` for kernels without one.
    pub step_size: Option<f64>,
    /// Density evaluations in all, start included.
    pub density_evals: usize,
    /// Gradient evaluations in all, start included.
    pub grad_evals: usize,
    /// Wall time of the run (shared by chains advanced together).
    pub seconds: f64,
}

impl Chain {
    /// Share of the draws (warm-up excluded) that accepted their proposal; 0 without draws.
    pub fn acceptance_rate(&self) -> f64 {
        self.draws.iter().filter(|r| r.accepted).count() as f64 / self.draws.len().max(1) as f64
    }

    /// Number of divergent draws (warm-up excluded).
    pub fn divergences(&self) -> usize {
        self.draws.iter().filter(|r| r.divergent).count()
    }

    /// Coordinate `i` of every draw.
    pub fn coordinate(&self, i: usize) -> Vec<f64> {
        self.draws.iter().map(|r| r.x[i]).collect()
    }

    /// The highest-density state seen (warm-up included): the write-up's answer.
    pub fn best(&self) -> Option<&Record> {
        self.warmup
            .iter()
            .chain(&self.draws)
            .max_by(|a, b| a.log_p.total_cmp(&b.log_p))
    }
}

/// One chain; see [`run_chains`].
pub fn run(
    kernel: &mut dyn Kernel,
    d: &mut dyn Density,
    x0: Vec<f64>,
    warmup: usize,
    steps: usize,
    rng: &mut Rng,
) -> Result<Chain, Error> {
    let mut kernels: [&mut dyn Kernel; 1] = [kernel];
    Ok(run_chains(
        &mut kernels,
        d,
        &[x0],
        warmup,
        steps,
        std::slice::from_mut(rng),
    )?
    .remove(0))
}

fn record(st: &Step) -> Record {
    Record {
        x: st.state.x.clone(),
        log_p: st.state.log_p,
        accepted: st.accepted,
        divergent: st.divergent,
        impossible: st.impossible,
        density_evals: 0,
        grad_evals: 0,
        seconds: 0.0,
    }
}

/// Advances several chains together, one kernel and one generator each: every round collects the
/// point each unfinished transition waits for and evaluates them in one batch. Each chain draws
/// only from its own generator, so a chain's draws do not depend on how many run beside it.
pub fn run_chains(
    kernels: &mut [&mut dyn Kernel],
    d: &mut dyn Density,
    x0: &[Vec<f64>],
    warmup: usize,
    steps: usize,
    rngs: &mut [Rng],
) -> Result<Vec<Chain>, Error> {
    run_chains_until(kernels, d, x0, warmup, steps, rngs, &mut |_| false)
}

/// [`run_chains`] that also ends early, after any iteration at which `stop` (shown the chains so
/// far) says so: how equal-budget comparisons cut runs at a render count or a wall time.
pub fn run_chains_until(
    kernels: &mut [&mut dyn Kernel],
    d: &mut dyn Density,
    x0: &[Vec<f64>],
    warmup: usize,
    steps: usize,
    rngs: &mut [Rng],
    stop: &mut dyn FnMut(&[Chain]) -> bool,
) -> Result<Vec<Chain>, Error> {
    let t0 = std::time::Instant::now();
    let k = kernels.len();
    if x0.len() != k || rngs.len() != k {
        return Err(Error::Mismatch {
            kernels: k,
            starts: x0.len(),
            generators: rngs.len(),
        });
    }
    if let Some(x) = x0.iter().find(|x| x.len() != d.dim()) {
        return Err(Error::Dimension {
            density: d.dim(),
            start: x.len(),
        });
    }
    if let Some(kn) = kernels.iter().find(|kn| kn.needs_grad())
        && !d.has_gradient()
    {
        return Err(Error::NoGradient { kernel: kn.name() });
    }
    let with_grad = kernels.iter().any(|kn| kn.needs_grad());
    let first = d.evaluate_batch(x0, with_grad);
    let mut states: Vec<State> = x0
        .iter()
        .zip(first)
        .map(|(x, (log_p, grad))| State {
            x: x.clone(),
            log_p,
            grad,
        })
        .collect();
    let mut chains: Vec<Chain> = kernels
        .iter()
        .map(|kn| Chain {
            kernel: kn.name().to_owned(),
            warmup: Vec::with_capacity(warmup),
            draws: Vec::with_capacity(steps),
            step_size: None,
            density_evals: 1,
            grad_evals: usize::from(with_grad),
            seconds: 0.0,
        })
        .collect();
    for it in 0..warmup + steps {
        if it == warmup {
            kernels.iter_mut().for_each(|kn| kn.end_warmup());
        }
        let mut pending: Vec<Option<Pending>> = (0..k)
            .map(|c| Some(kernels[c].begin(&states[c], &mut rngs[c])))
            .collect();
        let mut done: Vec<Option<Step>> = vec![None; k];
        while pending.iter().any(|p| p.is_some()) {
            let waiting: Vec<usize> = (0..k).filter(|&c| pending[c].is_some()).collect();
            let points: Vec<Vec<f64>> = waiting
                .iter()
                .map(|&c| pending[c].as_ref().expect("waiting").point.clone())
                .collect();
            let evals = d.evaluate_batch(&points, with_grad);
            for (&c, (log_p, grad)) in waiting.iter().zip(evals) {
                let p = pending[c].as_mut().expect("waiting");
                if let Some(step) = kernels[c].advance(&states[c], p, log_p, grad, &mut rngs[c]) {
                    pending[c] = None;
                    done[c] = Some(step);
                }
            }
        }
        for c in 0..k {
            let st = done[c].take().expect("every transition finished");
            if it < warmup {
                kernels[c].adapt(st.accept_stat);
            }
            let ch = &mut chains[c];
            ch.density_evals += st.density_evals;
            ch.grad_evals += st.grad_evals;
            let mut r = record(&st);
            (r.density_evals, r.grad_evals, r.seconds) =
                (ch.density_evals, ch.grad_evals, t0.elapsed().as_secs_f64());
            if it < warmup {
                ch.warmup.push(r)
            } else {
                ch.draws.push(r)
            }
            states[c] = st.state;
        }
        if stop(&chains) {
            break;
        }
    }
    if warmup + steps == warmup {
        kernels.iter_mut().for_each(|kn| kn.end_warmup());
    }
    let seconds = t0.elapsed().as_secs_f64();
    for (ch, kn) in chains.iter_mut().zip(kernels.iter()) {
        ch.step_size = kn.step_size();
        ch.seconds = seconds;
    }
    Ok(chains)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Mala, Mh};

    /// A standard normal scored without a gradient, like the raster likelihood.
    struct NoGrad;
    impl Density for NoGrad {
        fn dim(&self) -> usize {
            1
        }
        fn has_gradient(&self) -> bool {
            false
        }
        fn log_density(&mut self, x: &[f64]) -> f64 {
            -0.5 * x[0] * x[0]
        }
        fn log_density_and_grad(&mut self, x: &[f64]) -> (f64, Vec<f64>) {
            (self.log_density(x), vec![0.0])
        }
    }

    #[test]
    fn gradient_kernels_refuse_a_density_without_a_gradient() {
        let mut r = softpose_core::rng::seeded(1, 0);
        let err = run(
            &mut Mala::new(vec![1.0], 0.5),
            &mut NoGrad,
            vec![0.0],
            1,
            1,
            &mut r,
        )
        .unwrap_err();
        assert!(matches!(err, Error::NoGradient { kernel: "mala" }), "{err}");
        assert!(
            run(
                &mut Mh::isotropic(vec![0.5]),
                &mut NoGrad,
                vec![0.0],
                1,
                5,
                &mut r
            )
            .is_ok()
        );
    }

    #[test]
    fn starts_of_the_wrong_size_or_number_are_errors() {
        let mut r = softpose_core::rng::seeded(1, 0);
        let err = run(
            &mut Mh::isotropic(vec![0.5]),
            &mut NoGrad,
            vec![0.0, 1.0],
            1,
            1,
            &mut r,
        );
        assert!(matches!(
            err,
            Err(Error::Dimension {
                density: 1,
                start: 2
            })
        ));
        let mut k = Mh::isotropic(vec![0.5]);
        let mut ks: [&mut dyn Kernel; 1] = [&mut k];
        let err = run_chains(
            &mut ks,
            &mut NoGrad,
            &[vec![0.0], vec![0.0]],
            1,
            1,
            &mut [r],
        );
        assert!(matches!(err, Err(Error::Mismatch { starts: 2, .. })));
    }
}
