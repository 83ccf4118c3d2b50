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

#[cfg(test)]
impl Icm {
    /// The intrinsic reward `(s, a, s') ↦ η·½‖f(φ(s), a) − φ(s')‖²` in f64 from this module's
    /// parameters ([`crate::bbac::reference`]), for the learners' tests.
    pub(crate) fn reference(&self) -> impl Fn(&[f64], &[f64], &[f64]) -> f64 {
        use crate::bbac::reference::{cat, Net64};
        let (enc, fwd, eta) = (
            Net64::member(&self.encoder, 1, 0),
            Net64::member(&self.forward_model, 1, 0),
            self.eta,
        );
        move |s, a, s2| {
            let (phi, phi2) = (enc.forward(s), enc.forward(s2));
            let pred = fwd.forward(&cat(&phi, a));
            eta * 0.5
                * pred
                    .iter()
                    .zip(&phi2)
                    .map(|(p, q)| (p - q).powi(2))
                    .sum::<f64>()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bbac::reference::{assert_close, cat, rows, Net64};
    use crate::bbac::tests::hand_batch;

    /// ICM's intrinsic reward and training loss against Pathak et al.'s definitions computed
    /// in f64 from the three networks: `r_int = η·½‖f(φ(s), a) − φ(s')‖²` and
    /// `(1 − β) mean ‖tanh(g(φ(s), φ(s'))) − a‖² + β mean ½‖f(φ(s), a) − φ(s')‖²`.
    #[test]
    fn intrinsic_reward_and_loss_match_the_forward_and_inverse_models_by_hand() {
        let d = Device::flex().autodiff();
        d.seed(3);
        let cfg = IcmConfig {
            feature_dim: 3,
            hidden: vec![5],
            eta: 0.7,
            beta: 0.2,
        };
        let icm = Icm::new(&cfg, 2, 1, &d);
        let b = hand_batch(&d);
        let (loss, r_int) = icm.loss(b.obs.clone(), b.act.clone(), b.next_obs.clone());
        let (r_int, loss) = (
            crate::tensors::to_vec(r_int),
            crate::tensors::scalar(loss.inner()),
        );
        let reward = icm.reference();
        let (enc, inv) = (
            Net64::member(&icm.encoder, 1, 0),
            Net64::member(&icm.inverse_model, 1, 0),
        );
        let mut want_loss = 0.0;
        for (i, t) in rows(&b).iter().enumerate() {
            let r = reward(&t.s, &t.a, &t.s2);
            assert_close(
                f64::from(r_int[i]),
                r,
                1e-5,
                &format!("r_int of transition {i}"),
            );
            let pred_a = inv.forward(&cat(&enc.forward(&t.s), &enc.forward(&t.s2)));
            let inverse: f64 = pred_a
                .iter()
                .zip(&t.a)
                .map(|(p, a)| (p.tanh() - a).powi(2))
                .sum();
            want_loss += ((1.0 - cfg.beta) * inverse + cfg.beta * r / cfg.eta) / 3.0;
        }
        assert_close(loss, want_loss, 1e-5, "ICM loss");
    }
}
