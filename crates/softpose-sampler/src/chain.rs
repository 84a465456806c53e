//! Running one chain: warm-up (step sizes adapt), then sampling with everything recorded.

use serde::Serialize;
use softpose_core::rng::Rng;

use crate::Density;
use crate::kernels::{Kernel, State};

/// One sampling iteration as recorded.
#[derive(Clone, Debug, Serialize)]
pub struct Record {
    pub x: Vec<f64>,
    pub log_p: f64,
    pub accepted: bool,
    pub divergent: bool,
    pub impossible: bool,
}

#[derive(Clone, Debug, Serialize)]
pub struct Chain {
    pub kernel: String,
    pub warmup: Vec<Record>,
    pub draws: Vec<Record>,
    pub step_size: Option<f64>,
    pub density_evals: usize,
    pub grad_evals: usize,
}

impl Chain {
    pub fn acceptance_rate(&self) -> f64 {
        self.draws.iter().filter(|r| r.accepted).count() as f64 / self.draws.len().max(1) as f64
    }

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

pub fn run(
    kernel: &mut dyn Kernel,
    d: &mut dyn Density,
    x0: Vec<f64>,
    warmup: usize,
    steps: usize,
    rng: &mut Rng,
) -> Chain {
    let mut s = State::new(d, x0, kernel.needs_grad());
    let (mut evals, mut grads) = (1, usize::from(kernel.needs_grad()));
    let record = |st: &crate::Step| Record {
        x: st.state.x.clone(),
        log_p: st.state.log_p,
        accepted: st.accepted,
        divergent: st.divergent,
        impossible: st.impossible,
    };
    let mut w = Vec::with_capacity(warmup);
    for _ in 0..warmup {
        let st = kernel.step(d, &s, rng);
        kernel.adapt(st.accept_stat);
        evals += st.density_evals;
        grads += st.grad_evals;
        w.push(record(&st));
        s = st.state;
    }
    kernel.end_warmup();
    let mut draws = Vec::with_capacity(steps);
    for _ in 0..steps {
        let st = kernel.step(d, &s, rng);
        evals += st.density_evals;
        grads += st.grad_evals;
        draws.push(record(&st));
        s = st.state;
    }
    Chain {
        kernel: kernel.name().to_owned(),
        warmup: w,
        draws,
        step_size: kernel.step_size(),
        density_evals: evals,
        grad_evals: grads,
    }
}
