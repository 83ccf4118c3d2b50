//! The triangle's scalar model as the algorithms see it (A.2.1): values, features and
//! curvature from the closed form of [`envs::policy_eval::tsitsiklis`], with the gradient
//! steps normalised.
//!
//! "We normalize the gradient steps to stabilize the updates" (A.2.1) is read here as
//! normalising the features: `φ(s) = (dV̂(s)/dω) / ‖dV̂/dω‖` (and `∇²V̂` by the same norm),
//! i.e. a learning rate divided by the norm of the value vector's derivative. The
//! thesis does not spell the normalisation out.
use envs::policy_eval::tsitsiklis::{spiral, TRANSITIONS};

/// Values, normalised features and normalised curvature at one parameter.
#[derive(Clone, Copy, Debug)]
pub struct Features {
    /// `V̂(s)` per state.
    pub v: [f64; 3],
    /// `(dV̂(s)/dω) / ‖dV̂/dω‖`.
    pub phi: [f64; 3],
    /// `(d²V̂(s)/dω²) / ‖dV̂/dω‖`.
    pub hess: [f64; 3],
}

impl Features {
    /// At parameter `omega`.
    pub fn at(omega: f64) -> Self {
        let s = spiral(omega);
        let n = s.dv.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-300);
        Self { v: s.v, phi: s.dv.map(|x| x / n), hess: s.d2v.map(|x| x / n) }
    }
}

/// The expectation of `f(s, s')` over the six transitions (each of probability 1/6 under the
/// uniform stationary distribution): the full-batch updates of A.2.1.
pub fn transitions_mean(f: impl Fn(usize, usize) -> f64) -> f64 {
    TRANSITIONS.iter().map(|&(i, j)| f(i, j)).sum::<f64>() / TRANSITIONS.len() as f64
}
