//! Intrinsic Curiosity Module (Pathak et al. 2017) for SAC+ICM: an encoder φ, an inverse
//! model predicting a from (φ(s), φ(s')) that shapes the features, and a forward model
//! predicting φ(s') from (φ(s), a) whose error is the intrinsic reward
//! `r_int = η · ½‖f(φ(s), a) − φ(s')‖²`.
use burn::prelude::*;
use models::{Mlp, MlpConfig};
use serde::{Deserialize, Serialize};

/// ICM hyperparameters.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IcmConfig {
    /// Feature dimension of φ.
    pub feature_dim: usize,
    /// Hidden widths of the encoder, forward and inverse models.
    pub hidden: Vec<usize>,
    /// Intrinsic reward scale η.
    pub eta: f64,
    /// Weight β of the forward loss against the inverse loss, `(1 − β)L_I + βL_F` (0.2).
    pub beta: f64,
}

impl Default for IcmConfig {
    fn default() -> Self {
        Self {
            feature_dim: 32,
            hidden: vec![256],
            eta: 1.0,
            beta: 0.2,
        }
    }
}

/// The three networks.
#[derive(Module, Debug)]
pub struct Icm {
    encoder: Mlp,
    forward_model: Mlp,
    inverse_model: Mlp,
    eta: f64,
    beta: f64,
}

impl Icm {
    /// Builds the module on `device`.
    pub fn new(cfg: &IcmConfig, obs_dim: usize, act_dim: usize, device: &Device) -> Self {
        let f = cfg.feature_dim;
        Self {
            encoder: MlpConfig::new(obs_dim, f)
                .with_hidden(cfg.hidden.clone())
                .init(device),
            forward_model: MlpConfig::new(f + act_dim, f)
                .with_hidden(cfg.hidden.clone())
                .init(device),
            inverse_model: MlpConfig::new(2 * f, act_dim)
                .with_hidden(cfg.hidden.clone())
                .init(device),
            eta: cfg.eta,
            beta: cfg.beta,
        }
    }

    /// `(loss, r_int)`: the ICM training loss and the per-transition intrinsic reward
    /// (`[B, 1]`, no autodiff). The forward loss does not train the encoder (its features
    /// come from the inverse model alone, as in the paper).
    pub fn loss(
        &self,
        obs: Tensor<2>,
        act: Tensor<2>,
        next_obs: Tensor<2>,
    ) -> (Tensor<1>, Tensor<2>) {
        let (phi, phi2) = (self.encoder.forward(obs), self.encoder.forward(next_obs));
        let pred = self
            .forward_model
            .forward(Tensor::cat(vec![phi.clone().detach(), act.clone()], 1));
        let err = (pred - phi2.clone().detach())
            .square()
            .sum_dim(1)
            .mul_scalar(0.5); // [B, 1]
        let inv = self
            .inverse_model
            .forward(Tensor::cat(vec![phi, phi2], 1))
            .tanh();
        let inverse_loss = (inv - act).square().sum_dim(1).mean();
        let loss =
            inverse_loss.mul_scalar(1.0 - self.beta) + err.clone().mean().mul_scalar(self.beta);
        (loss, err.inner().mul_scalar(self.eta))
    }
}
