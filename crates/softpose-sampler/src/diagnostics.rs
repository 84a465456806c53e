//! Convergence diagnostics after Vehtari, Gelman, Simpson, Carpenter and Buerkner (2021):
//! split chains, rank-normalised bulk ESS and R-hat, Geyer's initial monotone sequence.

/// Splits each chain in two halves (dropping a middle draw of odd-length chains).
fn split(chains: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let mut out = vec![];
    for c in chains {
        let h = c.len() / 2;
        out.push(c[..h].to_vec());
        out.push(c[c.len() - h..].to_vec());
    }
    out
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

fn var(x: &[f64]) -> f64 {
    let m = mean(x);
    x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (x.len() as f64 - 1.0)
}

/// Inverse of the standard normal CDF (Acklam's rational approximation, relative error < 1.2e-9).
pub fn probit(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.383_577_518_672_69e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let lo = 0.02425;
    if p < lo {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - lo {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        -probit(1.0 - p)
    }
}

/// Replaces every draw by the normal score of its rank over all chains (ties get average ranks).
pub fn rank_normalize(chains: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let mut all: Vec<(f64, usize, usize)> = chains
        .iter()
        .enumerate()
        .flat_map(|(c, v)| v.iter().enumerate().map(move |(i, &x)| (x, c, i)))
        .collect();
    all.sort_by(|a, b| a.0.total_cmp(&b.0));
    let s = all.len() as f64;
    let mut out: Vec<Vec<f64>> = chains.iter().map(|c| vec![0.0; c.len()]).collect();
    let mut i = 0;
    while i < all.len() {
        let mut j = i;
        while j + 1 < all.len() && all[j + 1].0 == all[i].0 {
            j += 1;
        }
        let rank = 0.5 * (i + j) as f64 + 1.0;
        let z = probit((rank - 0.375) / (s + 0.25));
        for a in &all[i..=j] {
            out[a.1][a.2] = z;
        }
        i = j + 1;
    }
    out
}

/// Classic split R-hat of the given chains.
pub fn rhat(chains: &[Vec<f64>]) -> f64 {
    let sp = split(chains);
    let n = sp[0].len() as f64;
    if n < 2.0 {
        return f64::NAN;
    }
    let means: Vec<f64> = sp.iter().map(|c| mean(c)).collect();
    let w = mean(&sp.iter().map(|c| var(c)).collect::<Vec<_>>());
    let b = n * var(&means);
    let var_plus = (n - 1.0) / n * w + b / n;
    if w == 0.0 {
        return if b == 0.0 { 1.0 } else { f64::INFINITY };
    }
    (var_plus / w).sqrt()
}

/// Rank-normalised split R-hat (bulk).
pub fn split_rhat(chains: &[Vec<f64>]) -> f64 {
    rhat(&rank_normalize(chains))
}

/// Effective sample size of split chains, autocorrelations combined over chains and truncated
/// by Geyer's initial monotone sequence.
pub fn ess(chains: &[Vec<f64>]) -> f64 {
    let sp = split(chains);
    let m = sp.len() as f64;
    let n = sp[0].len();
    if n < 4 {
        return f64::NAN;
    }
    let means: Vec<f64> = sp.iter().map(|c| mean(c)).collect();
    let w = mean(&sp.iter().map(|c| var(c)).collect::<Vec<_>>());
    let var_plus = (n as f64 - 1.0) / n as f64 * w + var(&means);
    if var_plus <= 0.0 {
        return f64::NAN;
    }
    // Autocovariance at lag t averaged over chains (biased estimator, as Stan).
    let acov = |t: usize| -> f64 {
        sp.iter()
            .zip(&means)
            .map(|(c, &mu)| {
                (0..n - t)
                    .map(|i| (c[i] - mu) * (c[i + t] - mu))
                    .sum::<f64>()
                    / n as f64
            })
            .sum::<f64>()
            / m
    };
    let rho = |t: usize| 1.0 - (w - acov(t)) / var_plus;
    let mut sum = 0.0;
    let mut prev_pair = f64::INFINITY;
    let mut t = 0;
    while t + 1 < n {
        let pair = rho(t) + rho(t + 1);
        if pair < 0.0 {
            break;
        }
        let pair = pair.min(prev_pair);
        sum += pair;
        prev_pair = pair;
        t += 2;
    }
    let tau = -1.0 + 2.0 * sum;
    m * n as f64 / tau.max(1.0 / (m * n as f64).log10())
}

/// Rank-normalised bulk ESS.
pub fn bulk_ess(chains: &[Vec<f64>]) -> f64 {
    ess(&rank_normalize(chains))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    #[test]
    fn probit_inverts_known_quantiles() {
        assert!(probit(0.5).abs() < 1e-12);
        assert!((probit(0.975) - 1.959963985).abs() < 1e-7);
        assert!((probit(0.001) + 3.090232306).abs() < 1e-7);
    }

    #[test]
    fn independent_draws_have_full_ess_and_unit_rhat() {
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let chains: Vec<Vec<f64>> = (0..4)
            .map(|_| (0..1000).map(|_| StandardNormal.sample(&mut r)).collect())
            .collect();
        let e = bulk_ess(&chains);
        assert!((3000.0..5000.0).contains(&e), "ess {e}");
        assert!((split_rhat(&chains) - 1.0).abs() < 0.01);
        // An AR(1) chain with phi = 0.9 has ESS about n (1 - phi) / (1 + phi).
        let ar: Vec<Vec<f64>> = (0..4)
            .map(|_| {
                let mut x = 0.0;
                (0..4000)
                    .map(|_| {
                        let e: f64 = StandardNormal.sample(&mut r);
                        x = 0.9 * x + e * 0.19f64.sqrt();
                        x
                    })
                    .collect()
            })
            .collect();
        let e = ess(&ar);
        let expected = 16000.0 * 0.1 / 1.9;
        assert!((e / expected - 1.0).abs() < 0.3, "ess {e} vs {expected}");
        // Chains stuck in different places are flagged.
        let apart: Vec<Vec<f64>> = (0..4)
            .map(|c| {
                (0..500)
                    .map(|i| c as f64 + 0.001 * (i % 7) as f64)
                    .collect()
            })
            .collect();
        assert!(split_rhat(&apart) > 1.5);
    }
}
