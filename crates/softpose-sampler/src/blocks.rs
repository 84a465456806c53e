//! Block updates (Metropolis-within-Gibbs): each transition picks one block of coordinates at
//! random and lets that block's kernel move it against the density with the other coordinates
//! held fixed. For a scene of several objects a block is one object's pose, so a move of one
//! object is scored (and settled) with every other object in place.

use std::ops::Range;

use rand::Rng as _;
use softpose_core::rng::Rng;

use crate::kernels::{Kernel, Pending, State, Step};

/// A random-scan composition of kernels over disjoint blocks of coordinates. Each block's kernel
/// leaves the conditional density of its block invariant, so each transition leaves the joint
/// density invariant, whatever the block drawn; every block adapts its own step size.
pub struct Blocks {
    blocks: Vec<(Range<usize>, Box<dyn Kernel>)>,
    dim: usize,
    current: usize,
    /// The current transition's state restricted to its block, and the inner kernel's pending.
    sub: Option<(State, Pending)>,
    /// The last evaluation's full field: the state's field if the transition accepts.
    last_grad: Option<Vec<f64>>,
}

impl Blocks {
    /// Blocks of coordinates, each with its kernel. Panics unless the ranges are non-empty and
    /// tile `0..n` in order (a programming error, not a user's).
    pub fn new(blocks: Vec<(Range<usize>, Box<dyn Kernel>)>) -> Blocks {
        assert!(!blocks.is_empty(), "at least one block");
        let mut end = 0;
        for (r, _) in &blocks {
            assert!(
                r.start == end && r.end > r.start,
                "blocks must tile the coordinates in order: {r:?} after {end}"
            );
            end = r.end;
        }
        let needs: Vec<bool> = blocks.iter().map(|(_, k)| k.needs_grad()).collect();
        assert!(
            needs.iter().all(|&n| n == needs[0]),
            "every block's kernel needs the gradient, or none does"
        );
        Blocks {
            blocks,
            dim: end,
            current: 0,
            sub: None,
            last_grad: None,
        }
    }

    /// `n` equal blocks of `size` coordinates, block `i` moved by `kernel(i)`.
    pub fn equal(
        n: usize,
        size: usize,
        mut kernel: impl FnMut(usize) -> Box<dyn Kernel>,
    ) -> Blocks {
        Blocks::new(
            (0..n)
                .map(|i| (i * size..(i + 1) * size, kernel(i)))
                .collect(),
        )
    }

    /// The number of blocks.
    pub fn len(&self) -> usize {
        self.blocks.len()
    }

    /// Whether there are no blocks (never: [`Blocks::new`] needs one).
    pub fn is_empty(&self) -> bool {
        self.blocks.is_empty()
    }

    /// Block `i`'s kernel (for its step size).
    pub fn kernel(&self, i: usize) -> &dyn Kernel {
        self.blocks[i].1.as_ref()
    }

    fn restrict(&self, s: &State) -> State {
        let r = self.blocks[self.current].0.clone();
        State {
            x: s.x[r.clone()].to_vec(),
            log_p: s.log_p,
            grad: s.grad.as_ref().map(|g| g[r].to_vec()),
        }
    }

    fn embed(&self, full: &[f64], block: &[f64]) -> Vec<f64> {
        let mut x = full.to_vec();
        x[self.blocks[self.current].0.clone()].copy_from_slice(block);
        x
    }
}

impl Kernel for Blocks {
    fn name(&self) -> &'static str {
        match self.blocks[0].1.name() {
            "mh" => "mh blocks",
            "mala" => "mala blocks",
            "hmc" => "hmc blocks",
            _ => "blocks",
        }
    }
    fn needs_grad(&self) -> bool {
        self.blocks[0].1.needs_grad()
    }
    fn begin(&mut self, s: &State, rng: &mut Rng) -> Pending {
        assert_eq!(s.x.len(), self.dim, "a state of the blocks' dimension");
        self.current = rng.random_range(0..self.blocks.len());
        let sub = self.restrict(s);
        let pending = self.blocks[self.current].1.begin(&sub, rng);
        let point = self.embed(&s.x, &pending.point);
        self.sub = Some((sub, pending));
        Pending::at(point)
    }
    fn advance(
        &mut self,
        s: &State,
        pending: &mut Pending,
        log_p: f64,
        grad: Option<Vec<f64>>,
        rng: &mut Rng,
    ) -> Option<Step> {
        let (sub, mut inner) = self.sub.take().expect("advance follows begin");
        let r = self.blocks[self.current].0.clone();
        let sub_grad = grad.as_ref().map(|g| g[r].to_vec());
        self.last_grad = grad;
        match self.blocks[self.current]
            .1
            .advance(&sub, &mut inner, log_p, sub_grad, rng)
        {
            None => {
                pending.point = self.embed(&s.x, &inner.point);
                self.sub = Some((sub, inner));
                None
            }
            Some(step) => {
                let state = if step.accepted {
                    State {
                        x: self.embed(&s.x, &step.state.x),
                        log_p: step.state.log_p,
                        grad: self.last_grad.take(),
                    }
                } else {
                    s.clone()
                };
                Some(Step { state, ..step })
            }
        }
    }
    fn adapt(&mut self, accept_stat: f64) {
        self.blocks[self.current].1.adapt(accept_stat);
    }
    fn end_warmup(&mut self) {
        for (_, k) in &mut self.blocks {
            k.end_warmup();
        }
    }
    /// The first block's step size.
    fn step_size(&self) -> Option<f64> {
        self.blocks[0].1.step_size()
    }
}
