//! Forward-mode dual numbers with six tangents (the pose's translation and rotation), so the CPU
//! reference gets exact derivatives from the same code that computes values.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// The arithmetic the reference renderer is written in: `f64` for values, [`Dual`] for values
/// with derivatives.
pub trait Real:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    fn cst(v: f64) -> Self;
    fn val(self) -> f64;
    fn exp(self) -> Self;
    /// ln(1 + e^x), stable for large |x|.
    fn softplus(self) -> Self;
    fn abs(self) -> Self;
    fn sqr(self) -> Self {
        self * self
    }
    fn min1(self) -> Self {
        if self.val() > 1.0 {
            Self::cst(1.0)
        } else {
            self
        }
    }
}

fn softplus(x: f64) -> f64 {
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}

fn sigmoid(x: f64) -> f64 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

impl Real for f64 {
    fn cst(v: f64) -> Self {
        v
    }
    fn val(self) -> f64 {
        self
    }
    fn exp(self) -> Self {
        f64::exp(self)
    }
    fn softplus(self) -> Self {
        softplus(self)
    }
    fn abs(self) -> Self {
        f64::abs(self)
    }
}

pub const N: usize = 6;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dual {
    pub v: f64,
    pub d: [f64; N],
}

impl Dual {
    /// The `i`-th input variable at value `v`.
    pub fn var(v: f64, i: usize) -> Dual {
        let mut d = [0.0; N];
        d[i] = 1.0;
        Dual { v, d }
    }

    fn chain(self, v: f64, dv: f64) -> Dual {
        Dual {
            v,
            d: self.d.map(|x| x * dv),
        }
    }
}

impl Add for Dual {
    type Output = Dual;
    fn add(self, o: Dual) -> Dual {
        let mut d = self.d;
        for (a, b) in d.iter_mut().zip(o.d) {
            *a += b;
        }
        Dual { v: self.v + o.v, d }
    }
}

impl Sub for Dual {
    type Output = Dual;
    fn sub(self, o: Dual) -> Dual {
        self + (-o)
    }
}

impl Neg for Dual {
    type Output = Dual;
    fn neg(self) -> Dual {
        Dual {
            v: -self.v,
            d: self.d.map(|x| -x),
        }
    }
}

impl Mul for Dual {
    type Output = Dual;
    fn mul(self, o: Dual) -> Dual {
        let mut d = [0.0; N];
        for i in 0..N {
            d[i] = self.d[i] * o.v + self.v * o.d[i];
        }
        Dual { v: self.v * o.v, d }
    }
}

impl Div for Dual {
    type Output = Dual;
    fn div(self, o: Dual) -> Dual {
        let inv = 1.0 / o.v;
        let q = self.v * inv;
        let mut d = [0.0; N];
        for i in 0..N {
            d[i] = (self.d[i] - q * o.d[i]) * inv;
        }
        Dual { v: q, d }
    }
}

impl Real for Dual {
    fn cst(v: f64) -> Self {
        Dual { v, d: [0.0; N] }
    }
    fn val(self) -> f64 {
        self.v
    }
    fn exp(self) -> Self {
        let e = self.v.exp();
        self.chain(e, e)
    }
    fn softplus(self) -> Self {
        self.chain(softplus(self.v), sigmoid(self.v))
    }
    fn abs(self) -> Self {
        if self.v < 0.0 { -self } else { self }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivatives_match_finite_differences() {
        let f = |x: Dual| {
            (x * x + Dual::cst(1.0)).softplus() / x.exp().abs() - (x * Dual::cst(0.3)).exp()
        };
        let g = |x: f64| (x * x + 1.0).softplus() / x.exp() - (0.3 * x).exp();
        for x0 in [-2.0, -0.1, 0.7, 3.0] {
            let d = f(Dual::var(x0, 2)).d[2];
            let h = 1e-6;
            let fd = (g(x0 + h) - g(x0 - h)) / (2.0 * h);
            assert!(
                (d - fd).abs() < 1e-6 * (1.0 + fd.abs()),
                "{x0}: {d} vs {fd}"
            );
        }
    }
}
