//! Soft Actor-Critic (Haarnoja et al. 2018) and its variants from thesis A.3:
//! - `sac`: two soft Q's as an ensemble of 2, the double-min in target and actor loss,
//!   `y = r + γ(1 − d)(min_i Q̂ω_i(s', a') − α log π(a'|s'))`, a' ~ π(·|s');
//!   actor `mean[α log π(a|s) − min_i Q_i(s, a)]`; automatic temperature with target −|A|;
//! - `sac_star`: one soft Q, updates (6) and (13) of Haarnoja et al. (2018b), no min;
//! - `sac_icm`: `sac` trained on `r + r_int` from an [`Icm`].
//!
//! The losses are [`super::losses`]; the actor step is [`regularised_policy_step`] with the
//! [`Entropy`] regulariser. The critic step and the actor/temperature step run on two threads
//! ([`two_thread_update`]), each with its own backward pass; the actor reads a `no_grad`
//! critic, and the targets the actor, from before this step's update.
use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use models::{EnsembleMlp, GaussianActor, GaussianActorConfig, MlpConfig};
use rand::rngs::StdRng;

use super::icm::Icm;
use super::losses::{ensemble_bellman_loss, soft_bellman_target};
use super::params::{force_init, polyak};
use super::policy_step::{regularised_policy_step, Entropy, Temperature};
use super::{
    adam, critic_input, ensemble_q_values, greedy_action, normal, per_member, repeat_rows, single,
    two_thread_update, AgentConfig, Algo, Batch, Learner, PerMember, ReplayBuffer, SideBalance,
    TakeTargets, UpdateStats,
};
use crate::run::Part;
use crate::tensors::{scalar, to_vec};

/// SAC, SAC* or SAC+ICM.
pub struct Sac {
    cfg: AgentConfig,
    act_dim: usize,
    device: Device,
    plain: Device,
    critic: EnsembleMlp,
    target: EnsembleMlp,
    actor: GaussianActor,
    temperature: Temperature,
    icm: Option<Icm>,
    opt_critic: ModuleOptimizer,
    opt_actor: ModuleOptimizer,
    opt_temperature: ModuleOptimizer,
    opt_icm: ModuleOptimizer,
    /// where the update makes its target actions (speed only; tests fix it)
    pub(crate) balance: SideBalance,
}

impl Sac {
    /// Initialises the networks of `algo` (one of `sac`, `sac_star`, `sac_icm`) on `device`.
    pub fn new(
        cfg: &AgentConfig,
        obs_dim: usize,
        act_dim: usize,
        algo: Algo,
        device: &Device,
    ) -> Self {
        let n_q = if algo == Algo::SacStar { 1 } else { 2 };
        let critic = MlpConfig::new(obs_dim + act_dim, 1)
            .with_hidden(cfg.hidden.clone())
            .ensemble(n_q)
            .init(device);
        let actor = GaussianActorConfig::new(obs_dim, act_dim)
            .with_hidden(cfg.hidden.clone())
            .init(device);
        let icm = (algo == Algo::SacIcm).then(|| Icm::new(&cfg.icm, obs_dim, act_dim, device));
        force_init(&critic);
        force_init(&actor);
        force_init(&icm);
        Self {
            target: critic.valid(),
            critic,
            actor,
            temperature: Temperature::new(cfg.init_alpha, device),
            icm,
            opt_critic: adam(cfg),
            opt_actor: adam(cfg),
            opt_temperature: adam(cfg),
            opt_icm: adam(cfg),
            balance: SideBalance::default(),
            cfg: cfg.clone(),
            act_dim,
            device: device.clone(),
            plain: device.clone().without_autodiff(),
        }
    }
}

/// `min` over the Q members (the identity for one Q): `[n, B, 1]` -> `[B, 1]`.
fn min_q(q: Tensor<3>) -> Tensor<2> {
    let [_, b, _] = q.dims();
    q.min_dim(0).reshape([b, 1])
}

/// The critic side of one update: the ICM step (SAC+ICM), the soft Q step on
/// `r (+ r_int)` and the Polyak target.
struct CriticStep<'a> {
    cfg: &'a AgentConfig,
    critic: &'a mut EnsembleMlp,
    target: &'a mut EnsembleMlp,
    icm: &'a mut Option<Icm>,
    opt_critic: &'a mut ModuleOptimizer,
    opt_icm: &'a mut ModuleOptimizer,
}

impl CriticStep<'_> {
    /// Returns (critic loss per Q, mean Q, mean intrinsic reward).
    fn run(
        self,
        batch: &Batch,
        alpha: f64,
        targets: &mut TakeTargets<'_, (Tensor<2>, Tensor<2>)>,
    ) -> (f64, f64, f64) {
        let cfg = self.cfg;
        let b = batch.obs.dims()[0];
        let mut reward = batch.reward.clone().inner();
        let (mut icm_loss, mut intrinsic) = (None, f64::NAN);
        if let Some(icm) = &*self.icm {
            let (loss, r_int) =
                icm.loss(batch.obs.clone(), batch.act.clone(), batch.next_obs.clone());
            intrinsic = scalar(r_int.clone().mean());
            reward = reward + r_int;
            icm_loss = Some(loss);
        }
        let q = self
            .critic
            .forward_shared(critic_input(batch.obs.clone(), batch.act.clone()));
        let (a2, logp2) = targets.take();
        let next = batch.next_obs.clone().inner();
        let q_next = min_q(self.target.forward_shared(critic_input(next, a2)));
        let not_done = batch.not_done.clone().inner();
        let y = soft_bellman_target(reward, not_done, q_next, logp2, alpha, cfg.gamma);
        let critic_loss = ensemble_bellman_loss(q.clone(), y.reshape([1, b, 1]));
        let n_q = q.dims()[0];
        let stats = (
            scalar(critic_loss.clone().inner()) / n_q as f64,
            scalar(q.inner().mean()),
            intrinsic,
        );
        let total = match icm_loss {
            Some(l) => critic_loss + l,
            None => critic_loss,
        };
        let mut grads = total.backward();
        let g = GradientsParams::from_module(&mut grads, &*self.critic);
        *self.critic = self.opt_critic.step(cfg.lr, self.critic.clone(), g);
        if let Some(m) = self.icm.take() {
            let g = GradientsParams::from_module(&mut grads, &m);
            *self.icm = Some(self.opt_icm.step(cfg.lr, m, g));
        }
        *self.target = polyak(self.target.clone(), self.critic, cfg.tau);
        stats
    }
}

impl Learner for Sac {
    fn begin_episode(&mut self, _rng: &mut StdRng) -> Option<usize> {
        None
    }

    fn explore(&self, obs: &[f32], rng: &mut StdRng) -> Vec<f32> {
        let dist = self.actor.valid().forward(single(obs, &self.plain));
        to_vec(dist.rsample(normal(rng, 1, self.act_dim, &self.plain)).0)
    }

    fn act_greedy(&self, obs: &[f32]) -> Vec<f32> {
        greedy_action(&self.actor, obs, &self.plain)
    }

    fn update(&mut self, batch: &Batch, _replay: &ReplayBuffer, rng: &mut StdRng) -> UpdateStats {
        let b = batch.obs.dims()[0];
        let alpha = self.temperature.alpha();
        // all noise first, in a fixed order: the numbers do not depend on thread scheduling
        let eps_next = normal(rng, b, self.act_dim, &self.plain);
        let eps_pi = normal(rng, b, self.act_dim, &self.device);
        // the critic side reads the actor, and the actor side the critic, from before this step
        let actor_now = self.actor.valid();
        let frozen = self.critic.clone().no_grad();
        let target_entropy = self.cfg.target_entropy(self.act_dim);
        let Self {
            cfg,
            critic,
            target,
            actor,
            temperature,
            icm,
            opt_critic,
            opt_actor,
            opt_temperature,
            opt_icm,
            balance,
            ..
        } = self;
        let critic_side = CriticStep {
            cfg,
            critic,
            target,
            icm,
            opt_critic,
            opt_icm,
        };
        // The critic (and ICM) step on one thread; the actor and temperature step on the
        // other: ≈0.28 GFLOP a side at table A.6 sizes, and the target actions on the side
        // that has been the shorter one.
        let next = batch.next_obs.clone().inner();
        let ((critic_loss, q_mean, intrinsic), actor_loss) = two_thread_update(
            balance,
            move || actor_now.forward(next).rsample(eps_next),
            move |targets| critic_side.run(batch, alpha, targets),
            || {
                let min_q = |obs, a| min_q(frozen.forward_shared(critic_input(obs, a)));
                let mut entropy = Entropy::new(temperature, opt_temperature, target_entropy);
                let obs = batch.obs.clone();
                regularised_policy_step(actor, opt_actor, cfg.lr, obs, eps_pi, &mut entropy, min_q)
            },
        );
        UpdateStats {
            critic_loss,
            actor_loss,
            alpha,
            q_mean,
            intrinsic,
        }
    }

    fn value_maps(&self, states: &[f32], n: usize, samples: usize, rng: &mut StdRng) -> PerMember {
        let obs = repeat_rows(states, n, samples, &self.plain);
        let (a, _) = self.actor.valid().forward(obs.clone()).rsample(normal(
            rng,
            n * samples,
            self.act_dim,
            &self.plain,
        ));
        let q = self.critic.valid().forward_shared(critic_input(obs, a));
        let l = q.dims()[0];
        per_member(q.reshape([l, n, samples]).mean_dim(2))
    }

    fn q_values(&self, states: &[f32], actions: &[f32], n: usize) -> PerMember {
        ensemble_q_values(&self.critic, states, actions, n, &self.plain)
    }

    fn parts(&mut self) -> Vec<Part<'_>> {
        let mut parts = vec![
            Part::module("critic", &mut self.critic),
            Part::module("target", &mut self.target),
            Part::module("actor", &mut self.actor),
            Part::module("temperature", &mut self.temperature),
            Part::optimizer("opt_critic", &mut self.opt_critic),
            Part::optimizer("opt_actor", &mut self.opt_actor),
            Part::optimizer("opt_temperature", &mut self.opt_temperature),
        ];
        if let Some(icm) = &mut self.icm {
            parts.push(Part::module("icm", icm));
            parts.push(Part::optimizer("opt_icm", &mut self.opt_icm));
        }
        parts
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bbac::reference::{assert_close, cat, normals, rows, tanh_gaussian, Net64};
    use crate::bbac::tests::{hand_batch, hand_replay, tiny};
    use rand::SeedableRng;

    /// The losses one update reports, against the soft Bellman target and actor loss computed
    /// in f64 from the networks before the step, on the hand batch (two non-terminal
    /// transitions and a terminal one), after warm-up updates with τ = 0.5 so the Polyak
    /// targets differ from the critics:
    /// `y = r (+ r_int) + γ(1 − d)(min_k Q̂ω_k(s', a') − α log π(a'|s'))`, a' ~ π(·|s');
    /// critic loss `½ Σ_k mean (Q_k(s, a) − y)²` per Q; actor loss
    /// `mean[α log π(a|s) − min_k Q_k(s, a)]`. SAC takes the min of two Q's, SAC* has one,
    /// SAC+ICM adds `η·½‖f(φ(s), a) − φ(s')‖²` to r. For SAC the check also shows that
    /// bootstrapping from the mean of the two target Q's instead of their min would be caught.
    #[test]
    fn sac_family_losses_match_the_double_min_soft_target_by_hand() {
        for algo in [Algo::Sac, Algo::SacStar, Algo::SacIcm] {
            let d = Device::flex().autodiff();
            d.seed(5);
            let mut cfg = AgentConfig {
                tau: 0.5,
                init_alpha: 0.3,
                ..tiny(vec![6], 2)
            };
            cfg.icm.hidden = vec![5];
            cfg.icm.feature_dim = 3;
            let mut agent = Sac::new(&cfg, 2, 1, algo, &d);
            let (batch, replay) = (hand_batch(&d), hand_replay());
            let mut rng = StdRng::seed_from_u64(9);
            for _ in 0..3 {
                agent.update(&batch, &replay, &mut rng);
            }
            let n_q = agent.critic.members();
            let nets = |m: &EnsembleMlp| (0..n_q).map(|k| Net64::member(m, n_q, k)).collect();
            let (critic, target): (Vec<Net64>, Vec<Net64>) =
                (nets(&agent.critic), nets(&agent.target));
            let pi = Net64::member(&agent.actor, 1, 0);
            let intrinsic = agent.icm.as_ref().map(|icm| icm.reference());
            let alpha = agent.temperature.alpha();
            let mut draws = rng.clone();
            let (eps_next, eps_pi) = (normals(&mut draws, 3), normals(&mut draws, 3));
            let stats = agent.update(&batch, &replay, &mut rng);

            let min = |nets: &[Net64], x: &[f64]| {
                nets.iter()
                    .map(|q| q.forward(x)[0])
                    .fold(f64::INFINITY, f64::min)
            };
            let critic_loss = |boot: &dyn Fn(&[f64]) -> f64| {
                let mut total = 0.0;
                for (i, t) in rows(&batch).iter().enumerate() {
                    let (a2, logp2) = tanh_gaussian(&pi.forward(&t.s2), &eps_next[i..i + 1]);
                    let r_int = intrinsic.as_ref().map_or(0.0, |f| f(&t.s, &t.a, &t.s2));
                    let y = t.r
                        + r_int
                        + cfg.gamma * t.not_done * (boot(&cat(&t.s2, &a2)) - alpha * logp2);
                    let x = cat(&t.s, &t.a);
                    total += critic
                        .iter()
                        .map(|q| (q.forward(&x)[0] - y).powi(2))
                        .sum::<f64>();
                }
                total / (2.0 * 3.0 * n_q as f64)
            };
            let want = critic_loss(&|x| min(&target, x));
            assert_close(
                stats.critic_loss,
                want,
                1e-4,
                &format!("{algo:?} critic loss"),
            );
            if algo == Algo::Sac {
                let one_q =
                    critic_loss(&|x| target.iter().map(|q| q.forward(x)[0]).sum::<f64>() / 2.0);
                assert!(
                    (one_q - want).abs() > 1e-3 * (1.0 + want.abs()),
                    "the min and the mean agree here ({one_q} vs {want}): the check would not see it"
                );
            }
            let actor_loss = rows(&batch)
                .iter()
                .enumerate()
                .map(|(i, t)| {
                    let (a, logp) = tanh_gaussian(&pi.forward(&t.s), &eps_pi[i..i + 1]);
                    alpha * logp - min(&critic, &cat(&t.s, &a))
                })
                .sum::<f64>()
                / 3.0;
            assert_close(
                stats.actor_loss,
                actor_loss,
                1e-4,
                &format!("{algo:?} actor loss"),
            );
        }
    }

    /// The first temperature step, by hand: the loss `−log α · mean(log π(a|s) + H̄)` has
    /// gradient `g = −mean(log π + H̄)` in log α (H̄ = −|A| = −1), and Adam's first step moves
    /// log α by `−lr·g/(|g| + ε)`: α falls while the policy's entropy is above the target.
    #[test]
    fn temperature_takes_its_first_adam_step_by_hand() {
        let d = Device::flex().autodiff();
        d.seed(8);
        let cfg = AgentConfig {
            init_alpha: 0.3,
            ..tiny(vec![6], 2)
        };
        let mut agent = Sac::new(&cfg, 2, 1, Algo::Sac, &d);
        let (batch, replay) = (hand_batch(&d), hand_replay());
        let pi = Net64::member(&agent.actor, 1, 0);
        let mut rng = StdRng::seed_from_u64(4);
        let mut draws = rng.clone();
        let _eps_next = normals(&mut draws, 3);
        let eps_pi = normals(&mut draws, 3);
        agent.update(&batch, &replay, &mut rng);
        let mean_logp = rows(&batch)
            .iter()
            .enumerate()
            .map(|(i, t)| tanh_gaussian(&pi.forward(&t.s), &eps_pi[i..i + 1]).1)
            .sum::<f64>()
            / 3.0;
        let g = -(mean_logp - 1.0);
        let want = 0.3f64.ln() - cfg.lr * g / (g.abs() + cfg.adam_eps as f64);
        assert_close(
            agent.temperature.alpha().ln(),
            want,
            1e-6,
            "log α after one step",
        );
    }
}
