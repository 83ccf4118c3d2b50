//! The triangle's scalar model as the algorithms see it (A.2.1): values, features and
//! curvature from the closed form of [`envs::policy_eval::tsitsiklis`], full batches of the six
//! transitions, and the normalised gradient steps.
//!
//! "We normalize the gradient steps to stabilize the updates" (A.2.1) is read as: every
//! gradient step on the value parameter (TD(0)'s and direct BBO's ω, TDC's/GTD2's θ, gradient
//! BBO's ψ) moves it by its learning rate along the unit direction of the update,
//! `Δ = α d/‖d‖` ([`normalised_step`]; for one scalar, `α·sign(d)`). Why this reading:
//! - every quantity of the spiral scales with `e^{εω}`, so an unnormalised step (or one divided
//!   by `‖∂V̂/∂ω‖` only) shrinks like `|V̂|` as the error falls and the gradient-TD methods crawl;
//!   a step divided by `‖∂V̂/∂ω‖²` is scale-free, but the MSPBE's slope relative to its size is
//!   `2ε`, so at table A.1's rates TDC would need millions of steps;
//! - a unit step keeps the fixed points and the direction of every method, and is the one
//!   reading under which table A.1's rates converge in thousands of steps.
//!
//! The auxiliary weight w of TDC/GTD2 is a least-squares fit, not a gradient step of the value
//! parameter: it is updated as normalised LMS (features `φ/‖φ‖`), which keeps its fast rate of
//! 1e0 stable; see [`super::tdc::triangle_step`].
use envs::policy_eval::tsitsiklis::{spiral, Spiral, TRANSITIONS};

/// Values, features `φ = ∂V̂/∂ω` and curvature `∂²V̂/∂ω²` at one parameter, with `‖φ‖`.
#[derive(Clone, Copy, Debug)]
pub struct Features {
    /// `V̂(s)` per state.
    pub v: [f64; 3],
    /// `∂V̂(s)/∂ω`.
    pub phi: [f64; 3],
    /// `∂²V̂(s)/∂ω²`.
    pub hess: [f64; 3],
    /// `‖∂V̂/∂ω‖` over the three states.
    pub norm: f64,
}

impl Features {
    /// At parameter `omega`.
    pub fn at(omega: f64) -> Self {
        let Spiral { v, dv, d2v } = spiral(omega);
        let norm = dv.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-300);
        Self {
            v,
            phi: dv,
            hess: d2v,
            norm,
        }
    }
}

/// The expectation of `f(s, s')` over the six transitions (each of probability 1/6 under the
/// uniform stationary distribution): the full-batch updates of A.2.1.
pub fn transitions_mean(f: impl Fn(usize, usize) -> f64) -> f64 {
    TRANSITIONS.iter().map(|&(i, j)| f(i, j)).sum::<f64>() / TRANSITIONS.len() as f64
}

/// A normalised gradient step of length `lr` along `direction` (A.2.1).
pub fn normalised_step(lr: f64, direction: f64) -> f64 {
    if direction == 0.0 || !direction.is_finite() {
        0.0
    } else {
        lr * direction.signum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalised_step_has_the_learning_rate_as_length() {
        assert_eq!(normalised_step(0.1, 437.0), 0.1);
        assert_eq!(normalised_step(0.1, -1e-30), -0.1);
        assert_eq!(normalised_step(0.1, 0.0), 0.0);
        assert_eq!(normalised_step(0.1, f64::NAN), 0.0);
    }

    /// Why TD(0) diverges on the triangle: its expected update `E[δ ∂V̂/∂ω]` is `e^{2εω}` times
    /// a positive constant for every ω (the spiral only grows along TD's direction), so no
    /// finite TD fixed point exists. Catches a transposed kernel or sign error in the spiral.
    #[test]
    fn triangle_expected_td_direction_has_one_sign() {
        use envs::policy_eval::tsitsiklis;
        let g = |w: f64| {
            let s = tsitsiklis::spiral(w);
            let d: f64 = tsitsiklis::TRANSITIONS
                .iter()
                .map(|&(i, j)| (tsitsiklis::GAMMA * s.v[j] - s.v[i]) * s.dv[i])
                .sum::<f64>()
                / 6.0;
            d / (2.0 * tsitsiklis::EPSILON * w).exp()
        };
        let g0 = g(0.0);
        assert!(g0 > 0.0);
        for k in 0..200 {
            let w = -50.0 + 0.5 * k as f64;
            assert!((g(w) - g0).abs() < 1e-4 * g0, "ω={w}: {} vs {g0}", g(w));
        }
    }
}
