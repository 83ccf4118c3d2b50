//! The SAC-style actor (CleanRL's `Actor`): an MLP trunk whose output splits into the mean and
//! the log-std of a [`TanhGaussian`]; the log-std is squashed into `[log_std_min, log_std_max]`
//! with `min + ½(max − min)(tanh(x) + 1)`, and actions are rescaled to the action box.
use burn::nn::activation::ActivationConfig;
use burn::prelude::*;

use crate::{EnsembleMlp, Mlp, MlpConfig, TanhGaussian};

/// Configuration of a [`GaussianActor`].
#[derive(Config, Debug)]
pub struct GaussianActorConfig {
    /// Observation features.
    pub obs_dim: usize,
    /// Action dimensions.
    pub act_dim: usize,
    /// Hidden widths (table A.6: `[256, 256]`).
    #[config(default = "vec![256, 256]")]
    pub hidden: Vec<usize>,
    /// Lower bound of the log-std (CleanRL: −5).
    #[config(default = -5.0)]
    pub log_std_min: f32,
    /// Upper bound of the log-std (CleanRL: 2).
    #[config(default = 2.0)]
    pub log_std_max: f32,
}

/// A tanh-Gaussian policy network.
#[derive(Module, Debug)]
pub struct GaussianActor {
    trunk: Mlp,
    act_dim: usize,
    log_std_min: f32,
    log_std_max: f32,
}

impl GaussianActorConfig {
    /// Builds the actor on `device`.
    pub fn init(&self, device: &Device) -> GaussianActor {
        let trunk = self.trunk().init(device);
        GaussianActor {
            trunk,
            act_dim: self.act_dim,
            log_std_min: self.log_std_min,
            log_std_max: self.log_std_max,
        }
    }
}

impl GaussianActor {
    /// The action distribution (in `[-1, 1]^act_dim`; scale to the env's box outside).
    ///
    /// # Shapes
    /// - `obs`: `[batch, obs_dim]` -> distribution over `[batch, act_dim]`
    pub fn forward(&self, obs: Tensor<2>) -> TanhGaussian {
        gaussian_head(
            self.trunk.forward(obs),
            self.act_dim,
            self.log_std_min,
            self.log_std_max,
        )
    }

    /// A reparameterised action and its log-probability from unit-normal noise `eps`.
    ///
    /// # Shapes
    /// - `obs`: `[batch, obs_dim]`, `eps`: `[batch, act_dim]` -> (`[batch, act_dim]`, `[batch, 1]`)
    pub fn sample(&self, obs: Tensor<2>, eps: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        self.forward(obs).rsample(eps)
    }
}

/// Splits a trunk output `[rows, 2·act_dim]` into the mean and the squashed log-std.
pub(crate) fn gaussian_head(
    out: Tensor<2>,
    act_dim: usize,
    log_std_min: f32,
    log_std_max: f32,
) -> TanhGaussian {
    let [b, _] = out.dims();
    let mean = out.clone().slice([0..b, 0..act_dim]);
    let raw = out.slice([0..b, act_dim..2 * act_dim]).tanh();
    let log_std = raw
        .add_scalar(1.0)
        .mul_scalar(0.5 * (log_std_max - log_std_min))
        .add_scalar(log_std_min);
    TanhGaussian { mean, log_std }
}

/// `L` tanh-Gaussian actors as one batched module (the RP-BBAC exploration actors θ_l of
/// thesis algorithm 1): an [`EnsembleMlp`] trunk, the same head as [`GaussianActor`].
#[derive(Module, Debug)]
pub struct EnsembleGaussianActor {
    trunk: EnsembleMlp,
    act_dim: usize,
    log_std_min: f32,
    log_std_max: f32,
}

impl GaussianActorConfig {
    /// The trunk: observations to the mean and raw log-std of every action dimension.
    fn trunk(&self) -> MlpConfig {
        MlpConfig::new(self.obs_dim, 2 * self.act_dim)
            .with_hidden(self.hidden.clone())
            .with_activation(ActivationConfig::Relu)
    }

    /// `members` independent actors of this configuration, batched.
    pub fn init_ensemble(&self, members: usize, device: &Device) -> EnsembleGaussianActor {
        let trunk = self.trunk().ensemble(members).init(device);
        EnsembleGaussianActor {
            trunk,
            act_dim: self.act_dim,
            log_std_min: self.log_std_min,
            log_std_max: self.log_std_max,
        }
    }
}

impl EnsembleGaussianActor {
    /// Every member's action distribution on the same observations, flattened member-major:
    /// row `l·batch + i` is member `l` at observation `i`.
    ///
    /// # Shapes
    /// - `obs`: `[batch, obs_dim]` -> distribution over `[members·batch, act_dim]`
    pub fn forward_shared(&self, obs: Tensor<2>) -> TanhGaussian {
        self.member_major_head(self.trunk.forward_shared(obs))
    }

    /// Every member on its own observations.
    ///
    /// # Shapes
    /// - `obs`: `[members, batch, obs_dim]` -> distribution over `[members·batch, act_dim]`
    pub fn forward(&self, obs: Tensor<3>) -> TanhGaussian {
        self.member_major_head(self.trunk.forward(obs))
    }

    /// The trunk's `[members, batch, 2·act_dim]` output as one distribution over
    /// `[members·batch, act_dim]`.
    fn member_major_head(&self, out: Tensor<3>) -> TanhGaussian {
        let [l, b, d] = out.dims();
        gaussian_head(
            out.reshape([l * b, d]),
            self.act_dim,
            self.log_std_min,
            self.log_std_max,
        )
    }

    /// Ensemble size.
    pub fn members(&self) -> usize {
        self.trunk.members()
    }

    /// The trunk (for tests and analysis).
    pub fn trunk(&self) -> &EnsembleMlp {
        &self.trunk
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_device;

    #[test]
    fn log_std_stays_in_bounds_and_actions_in_the_box() {
        let d = test_device();
        d.seed(2);
        let actor = GaussianActorConfig::new(4, 2)
            .with_hidden(vec![16])
            .init(&d);
        let obs = Tensor::<2>::random([64, 4], burn::tensor::Distribution::Normal(0.0, 100.0), &d);
        let dist = actor.forward(obs.clone());
        let ls: Vec<f32> = dist
            .log_std
            .clone()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert!(
            ls.iter().all(|v| (-5.0..=2.0).contains(v)),
            "log-std outside [-5, 2]"
        );
        let (a, lp) = actor.sample(
            obs,
            Tensor::<2>::random([64, 2], burn::tensor::Distribution::Normal(0.0, 1.0), &d),
        );
        assert_eq!((a.dims(), lp.dims()), ([64, 2], [64, 1]));
        let a: Vec<f32> = a.into_data().try_to_vec::<f32>().unwrap();
        assert!(a.iter().all(|v| v.abs() <= 1.0));
    }

    /// Gradients reach the actor through the reparameterised sample (the SAC actor loss path).
    #[test]
    fn reparameterised_sample_carries_gradients() {
        let d = test_device().autodiff();
        let actor = GaussianActorConfig::new(3, 1).with_hidden(vec![8]).init(&d);
        let obs = Tensor::<2>::from_floats([[0.1, -0.2, 0.3]], &d);
        let (a, lp) = actor.sample(obs, Tensor::<2>::from_floats([[0.7]], &d));
        let grads = (a.sum() + lp.sum()).backward();
        let mut total = 0.0f32;
        actor.trunk.clone().map(&mut GradSum {
            grads: &grads,
            total: &mut total,
        });
        assert!(total > 0.0, "no gradient reached the actor");
    }

    /// Member `m` of the batched actors equals a `GaussianActor` built on its slice of weights.
    #[test]
    fn ensemble_actor_member_equals_a_single_actor_on_its_weights() {
        let d = test_device();
        d.seed(9);
        let (l, b, o, a) = (3, 5, 4, 2);
        let cfg = GaussianActorConfig::new(o, a).with_hidden(vec![8]);
        let ens = cfg.init_ensemble(l, &d);
        let obs = Tensor::<2>::random([b, o], burn::tensor::Distribution::Normal(0.0, 1.0), &d);
        let all = ens.forward_shared(obs.clone());
        for m in 0..l {
            let layers: Vec<burn::nn::Linear> = ens
                .trunk()
                .layers()
                .iter()
                .map(|layer| {
                    let [_, din, dout] = layer.weight.dims();
                    burn::nn::Linear {
                        weight: burn::module::Param::from_tensor(
                            layer
                                .weight
                                .val()
                                .slice([m..m + 1, 0..din, 0..dout])
                                .reshape([din, dout]),
                        ),
                        bias: Some(burn::module::Param::from_tensor(
                            layer
                                .bias
                                .val()
                                .slice([m..m + 1, 0..1, 0..dout])
                                .reshape([dout]),
                        )),
                    }
                })
                .collect();
            let single = GaussianActor {
                trunk: Mlp::from_layers(layers, ActivationConfig::Relu, &d),
                act_dim: a,
                log_std_min: -5.0,
                log_std_max: 2.0,
            };
            let one = single.forward(obs.clone());
            let rows = m * b..(m + 1) * b;
            let dm = (all.mean.clone().slice([rows.clone(), 0..a]) - one.mean)
                .abs()
                .max()
                .into_scalar::<f32>();
            let ds = (all.log_std.clone().slice([rows, 0..a]) - one.log_std)
                .abs()
                .max()
                .into_scalar::<f32>();
            assert!(
                dm < 1e-5 && ds < 1e-5,
                "member {m}: mean diff {dm}, log-std diff {ds}"
            );
        }
    }

    struct GradSum<'a> {
        grads: &'a burn::tensor::Gradients,
        total: &'a mut f32,
    }
    impl burn::module::ModuleMapper for GradSum<'_> {
        fn map_float<const D: usize>(
            &mut self,
            param: burn::module::Param<Tensor<D>>,
        ) -> burn::module::Param<Tensor<D>> {
            if let Some(g) = param.val().grad(self.grads) {
                *self.total += g.abs().sum().into_scalar::<f32>();
            }
            param
        }
    }
}
