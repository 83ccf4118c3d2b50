//! Gradient BBO, the MAP two-timescale form of thesis §3.4.1 used for policy evaluation in
//! §3.6.1 (eq. 3.27-3.28; the control form is eq. 3.10-3.11):
//!
//! ```text
//! ψ ← ψ + α [ (r + γ V̂_ω(s') − B̂_ψ(s)) ∇_ψ B̂_ψ(s) ] − α (σ²/σ0²)(ψ − φ0)   (fast, eq. 3.27)
//! ω ← ω + β (ψ − ω)                                                        (slow, eq. 3.28)
//! ```
//!
//! ψ parameterises the Bellman operator B̂ (the MAP of the posterior over operators given the
//! targets bootstrapped from V̂_ω); ω the value estimate. The fast step runs `lower_steps`
//! times per slow step, each on a fresh minibatch, with the targets of the current ω. The
//! Gaussian prior is centred at the initial parameters φ0 (Glorot-uniform init); its weight
//! `σ²/σ0²` is `prior_weight` (0: gradient BBO without prior).
//!
//! Neural networks: the fast step is an Adam step on the negative log posterior
//! `mean (y − B̂_ψ(s))² + prior_weight · Σ_tensors mean (ψ − φ0)²` (per-tensor means, as in the
//! thesis' TensorFlow code), the slow step is eq. 3.28 verbatim (a Polyak step in parameter
//! space). The scalar triangle model uses plain normalised gradient steps ([`triangle_step`]).
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;

use super::triangle::{transitions_mean, Features};
use super::value_net::{Theta, ValueNet};
use super::Batch;

/// Hyperparameters (table A.5 rows "Gradient BBO w/ and w/o prior"; table A.1 for the triangle).
#[derive(Clone, Debug)]
pub struct GradientBboSettings {
    /// Discount γ.
    pub gamma: f64,
    /// α: learning rate of the fast (lower-level, ψ) update.
    pub lower_lr: f64,
    /// β: step of the slow (upper-level, ω) update.
    pub upper_lr: f64,
    /// `σ²/σ0²`: weight of the Gaussian prior centred at φ0; 0 disables it.
    pub prior_weight: f64,
    /// Fast steps per slow step.
    pub lower_steps: usize,
}

/// The learner: B̂_ψ, V̂_ω, the prior mean φ0 and ψ's optimiser.
pub struct GradientBbo {
    psi: ValueNet,
    omega: ValueNet,
    phi0: Theta,
    optim: ModuleOptimizer,
    s: GradientBboSettings,
}

impl GradientBbo {
    /// ψ = ω = φ0 = `init`.
    pub fn new(init: ValueNet, s: GradientBboSettings) -> Self {
        let phi0 = init.theta().detach();
        Self { psi: init.clone(), omega: init, phi0, optim: AdamConfig::new().with_epsilon(1e-8).init(), s }
    }

    /// The value estimate V̂_ω (what RMSE is measured on).
    pub fn value(&self) -> &ValueNet {
        &self.omega
    }

    /// The operator network B̂_ψ.
    pub fn operator(&self) -> &ValueNet {
        &self.psi
    }

    /// The negative log posterior of ψ on one batch, with targets from ω (eq. 3.27 is
    /// gradient descent on it).
    pub fn loss(&self, b: &Batch) -> Tensor<1> {
        self.loss_at(&self.psi.theta(), b)
    }

    /// [`GradientBbo::loss`] at operator parameters `psi` (for gradient checks).
    pub fn loss_at(&self, psi: &Theta, b: &Batch) -> Tensor<1> {
        let y = (b.reward.clone() + b.not_done.clone() * self.omega.forward(b.next_obs.clone()).mul_scalar(self.s.gamma)).detach();
        let nll = (y - super::value_net::forward(psi, self.psi.is_tanh(), b.obs.clone())).square().mean();
        if self.s.prior_weight > 0.0 {
            nll + psi.prior_loss(&self.phi0).mul_scalar(self.s.prior_weight)
        } else {
            nll
        }
    }

    /// One training step: `lower_steps` fast steps (eq. 3.27), then one slow step (eq. 3.28).
    /// Returns the last fast loss.
    pub fn update(&mut self, sample: &mut dyn FnMut() -> Batch) -> f64 {
        let mut last = 0.0;
        for _ in 0..self.s.lower_steps {
            let b = sample();
            let loss = self.loss(&b);
            last = loss.clone().detach().into_scalar::<f32>() as f64;
            let grads = GradientsParams::from_grads(loss.backward(), &self.psi);
            self.psi = self.optim.step(self.s.lower_lr, self.psi.clone(), grads);
        }
        // slow: ω ← ω + β(ψ − ω)
        self.omega = self.omega.clone().lerp_towards(&self.psi.theta(), self.s.upper_lr);
        last
    }
}

/// Eq. 3.27-3.28 on the triangle's scalar model (full batch of its six transitions, reward 0,
/// features normalised by `‖dV̂/dω‖`): updates `(ψ, ω)` in place.
pub fn triangle_step(psi: &mut f64, omega: &mut f64, phi0: f64, s: &GradientBboSettings) {
    for _ in 0..s.lower_steps {
        let (fo, fp) = (Features::at(*omega), Features::at(*psi));
        let g = transitions_mean(|i, j| (s.gamma * fo.v[j] - fp.v[i]) * fp.phi[i]);
        *psi += s.lower_lr * (g - s.prior_weight * (*psi - phi0));
    }
    *omega += s.upper_lr * (*psi - *omega);
}
