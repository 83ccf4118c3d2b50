//! One gradient step of a regularised stochastic policy, the actor update the learners share:
//! minimise `mean[ρ(s, a) − Q(s, a)]` over a ~ π(·|s) reparameterised
//! ([`super::losses::regularised_policy_loss`]). The regulariser ρ is the only thing that
//! differs between
//! - SAC's actor and RP-BBAC's behavioural policy (eq. 3.26): [`Entropy`], `ρ = α log π(a|s)`
//!   with SAC's automatic temperature trained in the same backward pass;
//! - APES's KL-regularised policy (eq. 4.4): [`KlToPrior`], `ρ = α(log π(a|s) − log π0(a|s))`,
//!   the one-sample estimate of `α KL(π(·|s) ‖ π0(·|s))`.
use burn::module::{Module, Param};
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use burn::tensor::Gradients;

use super::losses::{regularised_policy_loss, temperature_loss};
use crate::tensors::scalar;

/// A policy that draws reparameterised actions with their log-probabilities.
pub trait StochasticPolicy: Module {
    /// `(a, log π(a|s))` for unit-normal noise `eps`: `[B, act]`, `[B, 1]`.
    fn rsample(&self, obs: Tensor<2>, eps: Tensor<2>) -> (Tensor<2>, Tensor<2>);
}

impl StochasticPolicy for models::GaussianActor {
    fn rsample(&self, obs: Tensor<2>, eps: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        self.sample(obs, eps)
    }
}

/// What a policy pays for its actions besides the critic's value.
pub trait Regulariser {
    /// The per-sample penalty `ρ(s, a)` `[B, 1]` of actions `action` drawn with `log_prob`.
    fn penalty(&self, obs: &Tensor<2>, action: &Tensor<2>, log_prob: &Tensor<2>) -> Tensor<2>;
    /// The regulariser's own loss, minimised in the policy's backward pass (e.g. SAC's
    /// temperature), if it has parameters.
    fn loss(&self, log_prob: Tensor<2>) -> Option<Tensor<1>>;
    /// Steps those parameters from the backward pass's gradients.
    fn step(&mut self, grads: &mut Gradients, lr: f64);
}

/// SAC's automatic temperature: `α = exp(log α)`, trained so the policy's entropy tracks a
/// target (Haarnoja et al. 2018b, eq. 18).
#[derive(Module, Debug)]
pub struct Temperature {
    log_alpha: Param<Tensor<1>>,
}

impl Temperature {
    /// `α = init` on `device`.
    pub fn new(init: f64, device: &Device) -> Self {
        Self {
            log_alpha: Param::from_tensor(Tensor::from_floats([init.ln() as f32], device)),
        }
    }
    /// The current α as a number.
    pub fn alpha(&self) -> f64 {
        scalar(self.log_alpha.val().inner().exp())
    }
    /// [`temperature_loss`] at this α.
    pub fn loss(&self, log_prob: Tensor<2>, target_entropy: f64) -> Tensor<1> {
        temperature_loss(self.log_alpha.val(), log_prob, target_entropy)
    }
}

/// The entropy penalty `α log π(a|s)` with SAC's automatic temperature (SAC's actor; RP-BBAC's
/// behavioural policy, eq. 3.26). α is read once, before the step.
pub struct Entropy<'a> {
    temperature: &'a mut Temperature,
    optimizer: &'a mut ModuleOptimizer,
    target_entropy: f64,
    alpha: f64,
}

impl<'a> Entropy<'a> {
    /// The penalty at the temperature's current α, and its update towards `target_entropy`.
    pub fn new(
        temperature: &'a mut Temperature,
        optimizer: &'a mut ModuleOptimizer,
        target_entropy: f64,
    ) -> Self {
        let alpha = temperature.alpha();
        Self {
            temperature,
            optimizer,
            target_entropy,
            alpha,
        }
    }
}

impl Regulariser for Entropy<'_> {
    fn penalty(&self, _obs: &Tensor<2>, _action: &Tensor<2>, log_prob: &Tensor<2>) -> Tensor<2> {
        log_prob.clone().mul_scalar(self.alpha)
    }
    fn loss(&self, log_prob: Tensor<2>) -> Option<Tensor<1>> {
        Some(self.temperature.loss(log_prob, self.target_entropy))
    }
    fn step(&mut self, grads: &mut Gradients, lr: f64) {
        let g = GradientsParams::from_module(grads, &*self.temperature);
        *self.temperature = self.optimizer.step(lr, self.temperature.clone(), g);
    }
}

/// The KL penalty of eq. 4.4, `α(log π(a|s) − log π0(a|s))`, for a prior π0 whose
/// log-density at `(obs, action)` is `log_prior` (evaluated without gradient into π0).
pub struct KlToPrior<F> {
    /// The weight α of the KL term.
    pub alpha: f64,
    /// `log π0(a|s)`: `(obs [B, obs], action [B, act]) -> [B, 1]`.
    pub log_prior: F,
}

impl<F: Fn(&Tensor<2>, &Tensor<2>) -> Tensor<2>> Regulariser for KlToPrior<F> {
    fn penalty(&self, obs: &Tensor<2>, action: &Tensor<2>, log_prob: &Tensor<2>) -> Tensor<2> {
        (log_prob.clone() - (self.log_prior)(obs, action)).mul_scalar(self.alpha)
    }
    fn loss(&self, _log_prob: Tensor<2>) -> Option<Tensor<1>> {
        None
    }
    fn step(&mut self, _grads: &mut Gradients, _lr: f64) {}
}

/// One step of `policy` (and of the regulariser's parameters) on
/// `mean[ρ(s, a) − q(s, a)]`, a ~ π(·|s) drawn with noise `eps`; `q(obs, a)` is a critic
/// value `[B, 1]` that carries no gradient into the critic. Returns the policy loss.
pub fn regularised_policy_step<P: StochasticPolicy>(
    policy: &mut P,
    optimizer: &mut ModuleOptimizer,
    lr: f64,
    obs: Tensor<2>,
    eps: Tensor<2>,
    regulariser: &mut impl Regulariser,
    q: impl FnOnce(Tensor<2>, Tensor<2>) -> Tensor<2>,
) -> f64 {
    let (a, log_prob) = policy.rsample(obs.clone(), eps);
    let penalty = regulariser.penalty(&obs, &a, &log_prob);
    let loss = regularised_policy_loss(penalty, q(obs, a));
    let value = scalar(loss.clone().inner());
    let total = match regulariser.loss(log_prob) {
        Some(own) => loss + own,
        None => loss,
    };
    let mut grads = total.backward();
    let g = GradientsParams::from_module(&mut grads, &*policy);
    *policy = optimizer.step(lr, policy.clone(), g);
    regulariser.step(&mut grads, lr);
    value
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bbac::normal;
    use crate::bbac::params::flat_params;
    use rand::{rngs::StdRng, SeedableRng};

    /// A KL step towards a prior of constant density is the entropy step at the same α (the
    /// constant has no gradient): the two regularisers plug into one step function.
    #[test]
    fn kl_to_a_flat_prior_steps_the_policy_like_the_entropy_bonus() {
        let d = Device::flex().autodiff();
        d.seed(3);
        let actor = models::GaussianActorConfig::new(2, 1)
            .with_hidden(vec![8])
            .init(&d);
        let obs = normal(&mut StdRng::seed_from_u64(1), 16, 2, &d);
        let eps = normal(&mut StdRng::seed_from_u64(2), 16, 1, &d);
        let q = |o: Tensor<2>, a: Tensor<2>| (o.sum_dim(1) * a).no_grad();
        let lr = 1e-2;
        let (mut p1, mut p2) = (actor.clone(), actor);
        let adam = || models::adam(1e-8);
        let (mut o1, mut o2) = (adam(), adam());
        let mut temperature = Temperature::new(0.3, &d);
        let alpha = temperature.alpha();
        let mut opt_t = adam();
        let mut entropy = Entropy::new(&mut temperature, &mut opt_t, -1.0);
        let v1 = regularised_policy_step(
            &mut p1,
            &mut o1,
            lr,
            obs.clone(),
            eps.clone(),
            &mut entropy,
            q,
        );
        let mut kl = KlToPrior {
            alpha,
            log_prior: |o: &Tensor<2>, _a: &Tensor<2>| {
                Tensor::<2>::full([o.dims()[0], 1], -2.5, &o.device())
            },
        };
        let v2 = regularised_policy_step(&mut p2, &mut o2, lr, obs, eps, &mut kl, q);
        // the losses differ by α · 2.5, the steps not at all
        assert!((v2 - v1 - alpha * 2.5).abs() < 1e-4, "{v1} {v2}");
        for (a, b) in flat_params(&p1).into_iter().zip(flat_params(&p2)) {
            let gap = (a - b).abs().max().into_scalar::<f32>();
            assert!(gap < 1e-6, "policy parameters differ by {gap}");
        }
        // and the temperature moved (the entropy regulariser trained its own parameter)
        assert!((temperature.alpha() - 0.3).abs() > 1e-6);
    }
}
