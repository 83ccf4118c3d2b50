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
use burn::optim::ModuleOptimizer;
use serde::{Deserialize, Serialize};

use super::triangle::{normalised_step, transitions_mean, Features};
use super::value_net::{Theta, ValueNet};
use super::{Batch, PriorForm};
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
    /// How the prior's squared distance is taken (default eq. 3.7's full vector).
    #[serde(default)]
    pub prior_form: PriorForm,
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
            prior_form: PriorForm::default(),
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
            optim: models::adam(1e-8),
            s,
            gamma,
        }
    }

    /// The value estimate.
    pub fn value(&self) -> &ValueNet {
        &self.omega
    }

    /// The descent direction of one step on a batch: the gradient of `mean (sg[r + γV̂_ω(s')]
    /// − V̂_ω(s))² + prior` (the semi-gradient: the target is held fixed), with the loss.
    pub fn direction(&self, b: &Batch) -> (Theta, f64) {
        let y = b.td_target(&self.omega, self.gamma);
        let mut loss = (y - self.omega.forward(b.obs.clone())).square().mean();
        if self.s.prior_weight > 0.0 {
            loss = loss
                + self
                    .omega
                    .theta()
                    .prior_loss(&self.phi0, self.s.prior_form)
                    .mul_scalar(self.s.prior_weight);
        }
        let value = loss.clone().detach().into_scalar::<f32>() as f64;
        (self.omega.grads(loss.backward()), value)
    }

    /// One Adam step along [`DirectBbo::direction`] on a sampled batch. Returns the loss.
    pub fn update(&mut self, sample: &mut dyn FnMut() -> Batch) -> f64 {
        let (dir, value) = self.direction(&sample());
        self.omega = self
            .omega
            .clone()
            .step_along(&mut self.optim, self.s.lr, dir);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bbo::reference::{batch, dot, rel_err, rows, tanh_net, Reference};
    use burn::nn::activation::ActivationConfig;
    use burn::prelude::*;

    /// TD(0)'s step against its closed form, computed without autodiff: the descent
    /// direction is `−2 mean[(r + γ(1−d)V̂(s') − V̂(s)) ∇V̂(s)]` (finite-difference ∇ of an
    /// f64 re-implementation), and the first Adam step moves every weight by
    /// `−α g / (|g| + ε)`.
    #[test]
    fn td0_step_matches_its_closed_form() {
        let device = Device::flex().autodiff();
        let net = tanh_net(2, 5, 3, &device);
        let gamma = 0.9;
        let b = batch(6, 7, &device);
        let refn = Reference::of(&net);
        let n = rows(&b).len() as f64;
        let mut want = vec![0.0; refn.p.len()];
        for (s, r, nd, s2) in rows(&b) {
            let delta = r + gamma * nd * refn.value(&s2) - refn.value(&s);
            for (w, g) in want.iter_mut().zip(refn.grad(&s)) {
                *w += -2.0 * delta * g / n;
            }
        }
        let mut td0 = DirectBbo::new(net, (&Td0Settings { lr: 1e-3 }).into(), gamma);
        let (dir, _) = td0.direction(&b);
        let got: Vec<f64> = dir.to_vec().into_iter().map(f64::from).collect();
        let e = rel_err(&got, &want);
        assert!(e < 1e-4, "direction off by {e}: {got:?} vs {want:?}");
        let before = refn.p.clone();
        td0.update(&mut || b.clone());
        let after: Vec<f64> = td0
            .value()
            .theta()
            .to_vec()
            .into_iter()
            .map(f64::from)
            .collect();
        for ((a, p), g) in after.iter().zip(&before).zip(&want) {
            let step = -1e-3 * g / (g.abs() + 1e-8);
            assert!((a - p - step).abs() < 2e-6, "Adam step {} vs {step}", a - p);
        }
    }

    /// The output layer of the net is a linear value function `θᵀφ` over the features
    /// `φ = [act(W1ᵀs + b1), 1]`, so its part of TD(0)'s direction must be the linear TD(0)
    /// update `−2 mean[δφ]` (Sutton 1988), computed here from the features alone.
    #[test]
    fn output_layer_follows_the_linear_td0_update() {
        let device = Device::flex().autodiff();
        let net = crate::bbo::reference::net(2, 6, ActivationConfig::Relu, 13, &device);
        let gamma = 0.9;
        let b = batch(8, 14, &device);
        let refn = Reference::of(&net);
        let theta = refn.output_layer().to_vec();
        let n = rows(&b).len() as f64;
        let mut want = vec![0.0; theta.len()];
        for (s, r, nd, s2) in rows(&b) {
            let (phi, phi2) = (refn.features(&s), refn.features(&s2));
            let delta = r + gamma * nd * dot(&theta, &phi2) - dot(&theta, &phi);
            for (w, f) in want.iter_mut().zip(&phi) {
                *w -= 2.0 * delta * f / n;
            }
        }
        let td0 = DirectBbo::new(net, (&Td0Settings { lr: 1e-3 }).into(), gamma);
        let got: Vec<f64> = td0.direction(&b).0.to_vec()[2 * 6 + 6..]
            .iter()
            .map(|&x| f64::from(x))
            .collect();
        let e = rel_err(&got, &want);
        assert!(
            e < 1e-4,
            "linear TD(0) update off by {e}: {got:?} vs {want:?}"
        );
    }
}
