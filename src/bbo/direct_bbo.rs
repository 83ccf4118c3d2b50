//! Direct BBO (§3.6.1): the Bellman operator is the value function itself, `B̂ = Q̂_ω`, so the
//! slow update (eq. 3.28) disappears and eq. 3.27 acts on ω directly, with targets
//! bootstrapped from the same parameters:
//!
//! ```text
//! ω ← ω + α [ (r + γ V̂_ω(s') − V̂_ω(s)) ∇_ω V̂_ω(s) ] − α (σ²/σ0²)(ω − φ0)
//! ```
//!
//! This is the update model-free Bayesian methods take when they bootstrap their samples.
//! Without the prior (`prior_weight = 0`) it is semi-gradient TD(0), which is how this file
//! also provides the TD(0) baseline.
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use serde::{Deserialize, Serialize};

use super::triangle::{normalised_step, transitions_mean, Features};
use super::value_net::{Theta, ValueNet};
use super::Batch;
use crate::config::{Checks, Validate};

/// Hyperparameters, the keys of an `algorithm = "direct_bbo"` entry (table A.5 row "Direct BBO
/// w/ prior").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DirectBboSettings {
    /// α.
    pub lr: f64,
    /// `σ²/σ0²`; 0 gives TD(0).
    pub prior_weight: f64,
}

impl Validate for DirectBboSettings {
    fn validate(&self, c: &mut Checks) {
        c.range("lr", self.lr, 1e-12, 10.0);
        c.range("prior_weight", self.prior_weight, 0.0, 1e3);
    }
}

/// TD(0)'s hyperparameters, the keys of an `algorithm = "td0"` entry (table A.5 row "TD(0)";
/// table A.1): direct BBO without the prior.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Td0Settings {
    /// α.
    pub lr: f64,
}

impl Validate for Td0Settings {
    fn validate(&self, c: &mut Checks) {
        c.range("lr", self.lr, 1e-12, 10.0);
    }
}

impl From<&Td0Settings> for DirectBboSettings {
    /// TD(0) is direct BBO with `prior_weight = 0`.
    fn from(s: &Td0Settings) -> Self {
        DirectBboSettings {
            lr: s.lr,
            prior_weight: 0.0,
        }
    }
}

/// The learner: V̂_ω, φ0 and the optimiser.
pub struct DirectBbo {
    omega: ValueNet,
    phi0: Theta,
    optim: ModuleOptimizer,
    s: DirectBboSettings,
    gamma: f64,
}

impl DirectBbo {
    /// ω = φ0 = `init`, discount `gamma`.
    pub fn new(init: ValueNet, s: DirectBboSettings, gamma: f64) -> Self {
        Self {
            phi0: init.theta().detach(),
            omega: init,
            optim: AdamConfig::new().with_epsilon(1e-8).init(),
            s,
            gamma,
        }
    }

    /// The value estimate.
    pub fn value(&self) -> &ValueNet {
        &self.omega
    }

    /// One Adam step on `mean (sg[r + γV̂_ω(s')] − V̂_ω(s))² + prior` (the semi-gradient:
    /// the target is held fixed). Returns the loss.
    pub fn update(&mut self, sample: &mut dyn FnMut() -> Batch) -> f64 {
        let b = sample();
        let y = b.td_target(&self.omega, self.gamma);
        let mut loss = (y - self.omega.forward(b.obs.clone())).square().mean();
        if self.s.prior_weight > 0.0 {
            loss = loss
                + self
                    .omega
                    .theta()
                    .prior_loss(&self.phi0)
                    .mul_scalar(self.s.prior_weight);
        }
        let value = loss.clone().detach().into_scalar::<f32>() as f64;
        let grads = GradientsParams::from_grads(loss.backward(), &self.omega);
        self.omega = self.optim.step(self.s.lr, self.omega.clone(), grads);
        value
    }
}

/// The update on the triangle's scalar model: a full-batch, normalised gradient step along
/// `E[δ ∂V̂/∂ω] − (σ²/σ0²)(ω − φ0)` with discount `gamma` (see [`super::triangle`]).
pub fn triangle_step(omega: &mut f64, phi0: f64, s: &DirectBboSettings, gamma: f64) {
    let f = Features::at(*omega);
    let d = transitions_mean(|i, j| (gamma * f.v[j] - f.v[i]) * f.phi[i])
        - s.prior_weight * (*omega - phi0);
    *omega += normalised_step(s.lr, d);
}
