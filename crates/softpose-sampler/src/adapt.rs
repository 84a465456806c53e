//! Step-size adaptation by dual averaging (Nesterov 2009, as in Hoffman and Gelman 2014, Alg. 5):
//! during warm-up the log step size is steered so the mean acceptance statistic approaches a
//! target (0.574 for MALA, 0.8 for HMC); afterwards the averaged step size is frozen.

/// Dual-averaging state of one step size (Hoffman and Gelman's gamma 0.05, t0 10, kappa 0.75).
#[derive(Clone, Debug)]
pub struct DualAveraging {
    target: f64,
    mu: f64,
    gamma: f64,
    t0: f64,
    kappa: f64,
    t: f64,
    h_bar: f64,
    log_eps: f64,
    log_eps_bar: f64,
}

impl DualAveraging {
    /// Starts at `initial_step`, shrinking towards 10 x `initial_step`, aiming at a mean
    /// acceptance statistic of `target`.
    pub fn new(initial_step: f64, target: f64) -> Self {
        DualAveraging {
            target,
            mu: (10.0 * initial_step).ln(),
            gamma: 0.05,
            t0: 10.0,
            kappa: 0.75,
            t: 0.0,
            h_bar: 0.0,
            log_eps: initial_step.ln(),
            log_eps_bar: 0.0,
        }
    }

    /// Feeds one acceptance statistic; returns the step size for the next iteration.
    pub fn update(&mut self, accept_stat: f64) -> f64 {
        let a = if accept_stat.is_finite() {
            accept_stat.clamp(0.0, 1.0)
        } else {
            0.0
        };
        self.t += 1.0;
        let w = 1.0 / (self.t + self.t0);
        self.h_bar = (1.0 - w) * self.h_bar + w * (self.target - a);
        self.log_eps = self.mu - self.t.sqrt() / self.gamma * self.h_bar;
        let eta = self.t.powf(-self.kappa);
        self.log_eps_bar = eta * self.log_eps + (1.0 - eta) * self.log_eps_bar;
        self.log_eps.exp()
    }

    /// The step size to freeze after warm-up.
    pub fn final_step(&self) -> f64 {
        self.log_eps_bar.exp()
    }
}

/// A step size that adapts during warm-up and is frozen after it.
#[derive(Clone, Debug)]
pub struct AdaptiveStep {
    /// The current step size (the frozen one after warm-up).
    pub eps: f64,
    adapt: Option<DualAveraging>,
}

impl AdaptiveStep {
    /// Starts at `eps` and adapts towards a mean acceptance statistic of `target_accept`.
    pub fn new(eps: f64, target_accept: f64) -> Self {
        AdaptiveStep {
            eps,
            adapt: Some(DualAveraging::new(eps, target_accept)),
        }
    }

    /// Warm-up: sets `eps` from one acceptance statistic; nothing once frozen.
    pub fn learn(&mut self, accept_stat: f64) {
        if let Some(a) = &mut self.adapt {
            self.eps = a.update(accept_stat);
        }
    }

    /// Ends adaptation: `eps` becomes the averaged step size; later calls change nothing.
    pub fn freeze(&mut self) {
        if let Some(a) = self.adapt.take() {
            self.eps = a.final_step();
        }
    }
}
