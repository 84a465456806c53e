//! Each kernel samples known densities correctly: means and variances within 4 Monte Carlo
//! standard errors of the truth, with fixed seeds. Also with a deliberately wrong but
//! deterministic gradient, which must change efficiency only.

use softpose_core::rng;
use softpose_sampler::diagnostics::{ess, split_rhat};
use softpose_sampler::{
    Blocks, DataDriven, Density, GaussianMixture, Hmc, Kernel, Mala, Mh, ModeJump, run, run_chains,
};

/// N(0, S) with S = [[1, 0.8 * 2], [0.8 * 2, 4]].
struct Gaussian {
    /// Replace the gradient by a wrong one (still a deterministic function of x).
    wrong_grad: bool,
}

const S: [[f64; 2]; 2] = [[1.0, 1.6], [1.6, 4.0]];

fn s_inv() -> [[f64; 2]; 2] {
    let det = S[0][0] * S[1][1] - S[0][1] * S[1][0];
    [
        [S[1][1] / det, -S[0][1] / det],
        [-S[1][0] / det, S[0][0] / det],
    ]
}

impl Density for Gaussian {
    fn dim(&self) -> usize {
        2
    }
    fn log_density(&mut self, x: &[f64]) -> f64 {
        let p = s_inv();
        -0.5 * (x[0] * (p[0][0] * x[0] + p[0][1] * x[1]) + x[1] * (p[1][0] * x[0] + p[1][1] * x[1]))
    }
    fn log_density_and_grad(&mut self, x: &[f64]) -> (f64, Vec<f64>) {
        let p = s_inv();
        let g = if self.wrong_grad {
            // The gradient of an isotropic, shifted Gaussian plus a wiggle: wrong everywhere.
            vec![-(x[0] - 0.5) + 0.3 * x[1].sin(), -0.3 * x[1]]
        } else {
            vec![
                -(p[0][0] * x[0] + p[0][1] * x[1]),
                -(p[1][0] * x[0] + p[1][1] * x[1]),
            ]
        };
        (self.log_density(x), g)
    }
}

/// Haario's banana: x0 ~ N(0, 1), x1 = y - B (x0^2 - 1) with y ~ N(0, 1).
/// E = (0, 0), Var = (1, 1 + 2 B^2).
struct Banana;
const B: f64 = 0.5;

impl Density for Banana {
    fn dim(&self) -> usize {
        2
    }
    fn log_density(&mut self, x: &[f64]) -> f64 {
        let y = x[1] + B * (x[0] * x[0] - 1.0);
        -0.5 * x[0] * x[0] - 0.5 * y * y
    }
    fn log_density_and_grad(&mut self, x: &[f64]) -> (f64, Vec<f64>) {
        let y = x[1] + B * (x[0] * x[0] - 1.0);
        (self.log_density(x), vec![-x[0] - y * 2.0 * B * x[0], -y])
    }
}

/// Runs 4 chains and checks mean and variance of both coordinates against the truth.
fn check(
    name: &str,
    make: &dyn Fn() -> Box<dyn Kernel>,
    d: &mut dyn Density,
    mean: [f64; 2],
    var: [f64; 2],
    steps: usize,
) {
    let chains: Vec<_> = (0..4)
        .map(|c| {
            let mut r = rng::seeded(2026, c);
            let mut k = make();
            run(
                k.as_mut(),
                d,
                vec![0.3 * c as f64 - 0.5, 0.2],
                1000,
                steps,
                &mut r,
            )
            .unwrap()
        })
        .collect();
    for i in 0..2 {
        let xs: Vec<Vec<f64>> = chains.iter().map(|c| c.coordinate(i)).collect();
        let all: Vec<f64> = xs.concat();
        let n = all.len() as f64;
        let m = all.iter().sum::<f64>() / n;
        let v = all.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
        let e = ess(&xs);
        let mcse_mean = (v / e).sqrt();
        let sq: Vec<Vec<f64>> = xs
            .iter()
            .map(|c| c.iter().map(|x| (x - mean[i]).powi(2)).collect())
            .collect();
        let sq_all = sq.concat();
        let sq_m = sq_all.iter().sum::<f64>() / n;
        let sq_v = sq_all.iter().map(|x| (x - sq_m).powi(2)).sum::<f64>() / (n - 1.0);
        let mcse_var = (sq_v / ess(&sq)).sqrt();
        let rh = split_rhat(&xs);
        eprintln!(
            "{name} x{i}: mean {m:.3} (truth {}, mcse {mcse_mean:.3}), var {sq_m:.3} (truth {}, mcse {mcse_var:.3}), ess {e:.0}, rhat {rh:.3}, accept {:.2}",
            mean[i],
            var[i],
            chains[0].acceptance_rate()
        );
        assert!(
            (m - mean[i]).abs() < 4.0 * mcse_mean,
            "{name} x{i}: mean {m} vs {}",
            mean[i]
        );
        assert!(
            (sq_m - var[i]).abs() < 4.0 * mcse_var,
            "{name} x{i}: variance {sq_m} vs {}",
            var[i]
        );
        assert!(rh < 1.05, "{name} x{i}: rhat {rh}");
    }
}

type MakeKernel = Box<dyn Fn() -> Box<dyn Kernel>>;

fn kernels() -> Vec<(&'static str, MakeKernel)> {
    vec![
        (
            "mh",
            Box::new(|| Box::new(Mh::isotropic(vec![1.2, 2.4])) as Box<dyn Kernel>),
        ),
        (
            "mala",
            Box::new(|| Box::new(Mala::new(vec![1.0, 2.0], 0.5)) as Box<dyn Kernel>),
        ),
        (
            "hmc",
            Box::new(|| Box::new(Hmc::new(vec![1.0, 2.0], 0.3, 8)) as Box<dyn Kernel>),
        ),
        (
            "mala+jump",
            Box::new(|| {
                Box::new(ModeJump::new(
                    Box::new(Mala::new(vec![1.0, 2.0], 0.5)),
                    1,
                    1.5,
                    0.2,
                )) as Box<dyn Kernel>
            }),
        ),
        // One coordinate per block: Metropolis-within-Gibbs on the correlated targets.
        (
            "mh blocks",
            Box::new(|| {
                Box::new(Blocks::equal(2, 1, |i| {
                    Box::new(Mh::isotropic(vec![[0.8, 1.6][i]])) as Box<dyn Kernel>
                })) as Box<dyn Kernel>
            }),
        ),
        (
            "mala blocks",
            Box::new(|| {
                Box::new(Blocks::equal(2, 1, |i| {
                    Box::new(Mala::new(vec![[1.0, 2.0][i]], 0.5)) as Box<dyn Kernel>
                })) as Box<dyn Kernel>
            }),
        ),
        (
            "hmc blocks",
            Box::new(|| {
                Box::new(Blocks::equal(2, 1, |i| {
                    Box::new(Hmc::new(vec![[1.0, 2.0][i]], 0.3, 4)) as Box<dyn Kernel>
                })) as Box<dyn Kernel>
            }),
        ),
        (
            "mala+data",
            Box::new(|| {
                // Deliberately unlike the targets (off-centre, unequal weights): only the
                // proposal-density correction keeps them.
                let q = GaussianMixture::new(
                    vec![0.7, 0.3],
                    vec![vec![1.0, 0.5], vec![-1.5, -2.0]],
                    vec![vec![1.0, 2.0], vec![0.7, 1.5]],
                )
                .unwrap();
                Box::new(DataDriven::new(
                    Box::new(Mala::new(vec![1.0, 2.0], 0.5)),
                    q,
                    0.3,
                )) as Box<dyn Kernel>
            }),
        ),
    ]
}

#[test]
fn every_kernel_samples_a_correlated_gaussian() {
    for (name, make) in kernels() {
        check(
            name,
            make.as_ref(),
            &mut Gaussian { wrong_grad: false },
            [0.0; 2],
            [S[0][0], S[1][1]],
            8000,
        );
    }
}

#[test]
fn every_kernel_samples_a_banana() {
    for (name, make) in kernels() {
        check(
            name,
            make.as_ref(),
            &mut Banana,
            [0.0; 2],
            [1.0, 1.0 + 2.0 * B * B],
            12000,
        );
    }
}

#[test]
fn a_wrong_deterministic_gradient_keeps_the_target() {
    for (name, make) in kernels().into_iter().skip(1) {
        // One coordinate at a time crawls along the correlated Gaussian's ridge, and at 12000
        // steps the Monte Carlo error of the variance is underestimated (MALA blocks came out
        // 4.5 estimated errors low; at 50000 steps, four seeds, within 4 % of the truth).
        let steps = if name.ends_with("blocks") {
            48000
        } else {
            12000
        };
        check(
            &format!("{name} (wrong gradient)"),
            make.as_ref(),
            &mut Gaussian { wrong_grad: true },
            [0.0; 2],
            [S[0][0], S[1][1]],
            steps,
        );
    }
}

#[test]
fn step_sizes_adapt_towards_their_targets() {
    let mut d = Gaussian { wrong_grad: false };
    let mut r = rng::seeded(1, 0);
    let mut mala = Mala::new(vec![1.0, 2.0], 5.0);
    let c = run(&mut mala, &mut d, vec![0.0, 0.0], 2000, 4000, &mut r).unwrap();
    let a = c.acceptance_rate();
    assert!((a - Mala::TARGET_ACCEPT).abs() < 0.1, "mala acceptance {a}");
    let mut hmc = Hmc::new(vec![1.0, 2.0], 5.0, 5);
    let c = run(&mut hmc, &mut d, vec![0.0, 0.0], 2000, 4000, &mut r).unwrap();
    let a = c.acceptance_rate();
    assert!((a - Hmc::TARGET_ACCEPT).abs() < 0.1, "hmc acceptance {a}");
    assert_eq!(c.divergences(), 0);
}

/// A block transition moves one block and leaves the other exactly where it was; each block
/// adapts its own step size (the wide coordinate's grows larger).
#[test]
fn a_block_transition_moves_one_block_only() {
    let mut d = Gaussian { wrong_grad: false };
    let mut r = rng::seeded(3, 0);
    let mut k = Blocks::equal(2, 1, |_| {
        Box::new(Mala::new(vec![1.0], 0.5)) as Box<dyn Kernel>
    });
    let c = run(&mut k, &mut d, vec![0.1, -0.2], 500, 2000, &mut r).unwrap();
    let mut moved = [0, 0];
    for w in c.draws.windows(2) {
        let changed: Vec<bool> = (0..2).map(|i| w[0].x[i] != w[1].x[i]).collect();
        assert!(!(changed[0] && changed[1]), "both blocks moved at once");
        for i in 0..2 {
            moved[i] += changed[i] as usize;
        }
    }
    assert!(moved[0] > 400 && moved[1] > 400, "{moved:?}");
    let (e0, e1) = (
        k.kernel(0).step_size().unwrap(),
        k.kernel(1).step_size().unwrap(),
    );
    // The conditional standard deviations are 0.6 and 1.2: the second block's step grows to
    // about twice the first's.
    assert!(e1 > 1.4 * e0, "step sizes {e0} and {e1}");
}

#[test]
fn same_seed_same_chain() {
    let mut d = Banana;
    let go = |d: &mut Banana| {
        let mut r = rng::seeded(5, 1);
        let mut k = Hmc::new(vec![1.0, 1.0], 0.3, 6);
        run(&mut k, d, vec![0.0, 0.0], 50, 100, &mut r)
            .unwrap()
            .draws
            .iter()
            .map(|r| r.x.clone())
            .collect::<Vec<_>>()
    };
    assert_eq!(go(&mut d), go(&mut d));
}

#[test]
fn chains_run_together_equal_chains_run_alone() {
    for (name, make) in kernels() {
        let starts: Vec<Vec<f64>> = (0..3).map(|c| vec![0.2 * c as f64, -0.1]).collect();
        let alone: Vec<Vec<Vec<f64>>> = (0..3)
            .map(|c| {
                let mut k = make();
                let mut r = rng::seeded(9, c);
                run(
                    k.as_mut(),
                    &mut Banana,
                    starts[c as usize].clone(),
                    20,
                    30,
                    &mut r,
                )
                .unwrap()
                .draws
                .iter()
                .map(|r| r.x.clone())
                .collect()
            })
            .collect();
        let mut boxed: Vec<Box<dyn Kernel>> = (0..3).map(|_| make()).collect();
        let mut ks: Vec<&mut dyn Kernel> = boxed
            .iter_mut()
            .map(|b| b.as_mut() as &mut dyn Kernel)
            .collect();
        let mut rngs: Vec<_> = (0..3).map(|c| rng::seeded(9, c)).collect();
        let together = run_chains(&mut ks, &mut Banana, &starts, 20, 30, &mut rngs).unwrap();
        for c in 0..3 {
            let xs: Vec<Vec<f64>> = together[c].draws.iter().map(|r| r.x.clone()).collect();
            assert_eq!(xs, alone[c], "{name} chain {c}");
        }
    }
}

/// Two far-apart modes in 1-D: weight 0.3 at -6 and 0.7 at +6, standard deviation 0.5.
struct TwoModes;

const MODE_W: f64 = 0.3;

impl Density for TwoModes {
    fn dim(&self) -> usize {
        1
    }
    fn log_density(&mut self, x: &[f64]) -> f64 {
        let g = |m: f64| (-0.5 * ((x[0] - m) / 0.5).powi(2)).exp();
        (MODE_W * g(-6.0) + (1.0 - MODE_W) * g(6.0)).ln()
    }
    fn log_density_and_grad(&mut self, x: &[f64]) -> (f64, Vec<f64>) {
        let g = |m: f64| (-0.5 * ((x[0] - m) / 0.5).powi(2)).exp();
        let (a, b) = (MODE_W * g(-6.0), (1.0 - MODE_W) * g(6.0));
        let d = (a * -(x[0] + 6.0) + b * -(x[0] - 6.0)) / 0.25 / (a + b);
        (self.log_density(x), vec![d])
    }
}

/// Share of `xs` in the positive mode.
fn right_share(xs: &[f64]) -> f64 {
    xs.iter().filter(|x| **x > 0.0).count() as f64 / xs.len() as f64
}

/// The data-driven kernel's mixture of independence proposals (weighted 0.8 / 0.2 towards the
/// lighter mode, wider than the modes) recovers the mode weights 0.3 / 0.7 within 4 MCSE, and
/// jumps between the modes; the same local random walk alone never leaves the mode it started
/// in.
#[test]
fn data_driven_proposals_jump_between_modes_and_keep_their_weights() {
    let q = GaussianMixture::new(
        vec![0.8, 0.2],
        vec![vec![-5.5], vec![6.5]],
        vec![vec![1.0], vec![0.8]],
    )
    .unwrap();
    let steps = 20_000;
    let mut shares = vec![];
    let mut indicator_chains = vec![];
    let mut switches = 0;
    for c in 0..4 {
        let mut r = rng::seeded(99, c);
        let mut k = DataDriven::new(Box::new(Mh::isotropic(vec![0.5])), q.clone(), 0.2);
        let start = if c % 2 == 0 { -6.0 } else { 6.0 };
        let ch = run(&mut k, &mut TwoModes, vec![start], 500, steps, &mut r).unwrap();
        assert_eq!(ch.kernel, "mh+data");
        let xs = ch.coordinate(0);
        switches += xs
            .windows(2)
            .filter(|w| (w[0] > 0.0) != (w[1] > 0.0))
            .count();
        shares.push(right_share(&xs));
        indicator_chains.push(
            xs.iter()
                .map(|x| f64::from(u8::from(*x > 0.0)))
                .collect::<Vec<f64>>(),
        );
    }
    let all: Vec<f64> = indicator_chains.concat();
    let p = all.iter().sum::<f64>() / all.len() as f64;
    let mcse = (p * (1.0 - p) / ess(&indicator_chains)).sqrt();
    eprintln!(
        "data-driven: right-mode share {p:.4} (truth {}, mcse {mcse:.4}), per chain {shares:.3?}, \
         {switches} mode switches",
        1.0 - MODE_W
    );
    assert!(
        (p - (1.0 - MODE_W)).abs() < 4.0 * mcse,
        "share {p} vs {}",
        1.0 - MODE_W
    );
    assert!(mcse < 0.02, "mcse {mcse}");
    assert!(switches > 400, "{switches} switches");
    // Local moves alone stay where they started.
    for (c, start) in [(0, -6.0), (1, 6.0)] {
        let mut r = rng::seeded(99, c);
        let mut k = Mh::isotropic(vec![0.5]);
        let ch = run(&mut k, &mut TwoModes, vec![start], 500, steps, &mut r).unwrap();
        let share = right_share(&ch.coordinate(0));
        assert_eq!(share, if start > 0.0 { 1.0 } else { 0.0 });
    }
}

/// Two independent coordinates, each [`TwoModes`].
struct TwoByTwoModes;

impl Density for TwoByTwoModes {
    fn dim(&self) -> usize {
        2
    }
    fn log_density(&mut self, x: &[f64]) -> f64 {
        TwoModes.log_density(&x[..1]) + TwoModes.log_density(&x[1..])
    }
    fn log_density_and_grad(&mut self, x: &[f64]) -> (f64, Vec<f64>) {
        let (a, ga) = TwoModes.log_density_and_grad(&x[..1]);
        let (b, gb) = TwoModes.log_density_and_grad(&x[1..]);
        (a + b, vec![ga[0], gb[0]])
    }
}

/// Re-seeding one object of a scene: blocks whose kernels each mix a local walk with a
/// data-driven proposal for their own coordinate keep each coordinate's mode weights (within 4
/// MCSE) and jump between the modes in both blocks.
#[test]
fn blocks_of_data_driven_kernels_keep_each_block_s_mode_weights() {
    let q = GaussianMixture::new(
        vec![0.8, 0.2],
        vec![vec![-5.5], vec![6.5]],
        vec![vec![1.0], vec![0.8]],
    )
    .unwrap();
    let steps = 40_000;
    let mut per_block: Vec<Vec<Vec<f64>>> = vec![vec![], vec![]];
    let mut switches = [0usize; 2];
    for c in 0..4 {
        let mut r = rng::seeded(77, c);
        let mut k = Blocks::equal(2, 1, |_| {
            Box::new(DataDriven::new(
                Box::new(Mh::isotropic(vec![0.5])),
                q.clone(),
                0.2,
            ))
        });
        let start = if c % 2 == 0 {
            vec![-6.0, 6.0]
        } else {
            vec![6.0, -6.0]
        };
        let ch = run(&mut k, &mut TwoByTwoModes, start, 500, steps, &mut r).unwrap();
        for (b, blocks) in per_block.iter_mut().enumerate() {
            let xs = ch.coordinate(b);
            switches[b] += xs
                .windows(2)
                .filter(|w| (w[0] > 0.0) != (w[1] > 0.0))
                .count();
            blocks.push(xs.iter().map(|x| f64::from(u8::from(*x > 0.0))).collect());
        }
    }
    for (b, chains) in per_block.iter().enumerate() {
        let all: Vec<f64> = chains.concat();
        let p = all.iter().sum::<f64>() / all.len() as f64;
        let mcse = (p * (1.0 - p) / ess(chains)).sqrt();
        eprintln!(
            "block {b}: right-mode share {p:.4} (truth {}, mcse {mcse:.4}), {} switches",
            1.0 - MODE_W,
            switches[b]
        );
        assert!((p - (1.0 - MODE_W)).abs() < 4.0 * mcse, "block {b}: {p}");
        assert!(mcse < 0.03, "block {b}: mcse {mcse}");
        assert!(switches[b] > 200, "block {b}: {} switches", switches[b]);
    }
}
