//! Soft Actor-Critic (Haarnoja et al. 2018) and its variants from thesis A.3:
//! - `sac`: two soft Q's as an ensemble of 2, the double-min in target and actor loss,
//!   `y = r + γ(1 − d)(min_i Q̂ω_i(s', a') − α log π(a'|s'))`, a' ~ π(·|s');
//!   actor `mean[α log π(a|s) − min_i Q_i(s, a)]`; automatic temperature with target −|A|;
//! - `sac_star`: one soft Q, updates (6) and (13) of Haarnoja et al. (2018b), no min;
//! - `sac_icm`: `sac` trained on `r + r_int` from an [`Icm`].
//!
//! The critic step and the actor/temperature step run on two threads, each with its own
//! backward pass; the actor reads a `no_grad` critic, and the targets the actor, from before
//! this step's update.
use std::path::Path;

use anyhow::Result;
use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use models::{EnsembleMlp, EnsembleMlpConfig, GaussianActor, GaussianActorConfig};
use rand::rngs::StdRng;

use super::icm::Icm;
use super::params::{force_init, polyak};
use super::{
    adam, critic_input, ensemble_q_values, load_module, load_optim, normal, per_member,
    repeat_rows, save_module, save_optim, soft_policy_step, AgentConfig, Algo, Batch, Learner,
    Temperature, UpdateStats,
};
use crate::tensors::{matrix, scalar, to_vec};

/// SAC, SAC* or SAC+ICM.
pub struct Sac {
    cfg: AgentConfig,
    obs_dim: usize,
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
        let critic = EnsembleMlpConfig::new(n_q, obs_dim + act_dim, 1)
            .with_hidden(cfg.hidden.clone())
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
            cfg: cfg.clone(),
            obs_dim,
            act_dim,
            device: device.clone(),
            plain: device.clone().without_autodiff(),
        }
    }

    /// `min` over the Q members (the identity for one Q): `[n, B, 1]` -> `[B, 1]`.
    fn min_q(q: Tensor<3>) -> Tensor<2> {
        let [_, b, _] = q.dims();
        q.min_dim(0).reshape([b, 1])
    }
}

impl Learner for Sac {
    fn begin_episode(&mut self, _rng: &mut StdRng) -> Option<usize> {
        None
    }

    fn explore(&self, obs: &[f32], rng: &mut StdRng) -> Vec<f32> {
        let dist = self
            .actor
            .valid()
            .forward(matrix(obs.to_vec(), 1, self.obs_dim, &self.plain));
        to_vec(dist.rsample(normal(rng, 1, self.act_dim, &self.plain)).0)
    }

    fn act_greedy(&self, obs: &[f32]) -> Vec<f32> {
        to_vec(
            self.actor
                .valid()
                .forward(matrix(obs.to_vec(), 1, self.obs_dim, &self.plain))
                .mode(),
        )
    }

    fn update(&mut self, batch: &Batch, rng: &mut StdRng) -> UpdateStats {
        let b = batch.obs.dims()[0];
        let alpha = self.temperature.alpha();
        // all noise first, in a fixed order: the numbers do not depend on thread scheduling
        let eps_next = normal(rng, b, self.act_dim, &self.plain);
        let eps_pi = normal(rng, b, self.act_dim, &self.device);
        // the critic side reads the actor, and the actor side the critic, from before this step
        let actor_now = self.actor.valid();
        let frozen = self.critic.clone().no_grad();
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
            ..
        } = self;
        let cfg = &*cfg;
        // The two halves of the update share no graph node, so they run on two threads (two
        // autodiff graphs, each behind its own lock): the critic (and ICM) step, and the actor
        // and temperature step. The actor thread also samples the target actions a' ~ π(·|s')
        // and hands them over, which balances the FLOPs (≈0.28 GFLOP a side at table A.6 sizes).
        let (tx, rx) = std::sync::mpsc::channel::<(Tensor<2>, Tensor<2>)>();
        let (critic_side, actor_loss) = std::thread::scope(|scope| {
            let critic_side = scope.spawn(move || {
                let mut rew = batch.rew.clone().inner();
                let mut icm_loss = None;
                let mut intrinsic = f64::NAN;
                if let Some(icm) = &*icm {
                    let (loss, r_int) =
                        icm.loss(batch.obs.clone(), batch.act.clone(), batch.next_obs.clone());
                    intrinsic = scalar(r_int.clone().mean());
                    rew = rew + r_int;
                    icm_loss = Some(loss);
                }
                let q = critic.forward_shared(critic_input(batch.obs.clone(), batch.act.clone()));
                let (a2, logp2) = rx
                    .recv()
                    .expect("the actor thread sends the target actions");
                let next = batch.next_obs.clone().inner();
                let soft_next = Self::min_q(target.forward_shared(critic_input(next, a2)))
                    - logp2.mul_scalar(alpha);
                let y = rew + batch.not_done.clone().inner() * soft_next.mul_scalar(cfg.gamma);
                let n_q = q.dims()[0];
                let critic_loss = (q.clone() - y.reshape([1, b, 1]))
                    .square()
                    .mean_dim(1)
                    .sum()
                    .reshape([1])
                    .mul_scalar(0.5);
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
                let g = GradientsParams::from_module(&mut grads, &*critic);
                *critic = opt_critic.step(cfg.lr, critic.clone(), g);
                if let Some(m) = icm.take() {
                    let g = GradientsParams::from_module(&mut grads, &m);
                    *icm = Some(opt_icm.step(cfg.lr, m, g));
                }
                *target = polyak(target.clone(), critic, cfg.tau);
                stats
            });
            // the receiver lives until the critic thread ends, so this send cannot fail
            let _ = tx.send(
                actor_now
                    .forward(batch.next_obs.clone().inner())
                    .rsample(eps_next),
            );
            let min_q = |obs, a| Self::min_q(frozen.forward_shared(critic_input(obs, a)));
            let value = soft_policy_step(
                actor,
                opt_actor,
                temperature,
                opt_temperature,
                cfg,
                batch.obs.clone(),
                eps_pi,
                min_q,
            );
            (
                critic_side
                    .join()
                    .expect("the critic update thread panicked"),
                value,
            )
        });
        let (critic_loss, q_mean, intrinsic) = critic_side;
        UpdateStats {
            critic_loss,
            actor_loss,
            alpha,
            q_mean,
            intrinsic,
        }
    }

    fn value_maps(
        &self,
        states: &[f32],
        n: usize,
        samples: usize,
        rng: &mut StdRng,
    ) -> Vec<Vec<f32>> {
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

    fn q_values(&self, states: &[f32], actions: &[f32], n: usize) -> Vec<Vec<f32>> {
        ensemble_q_values(&self.critic, states, actions, n, &self.plain)
    }

    fn save(&self, dir: &Path) -> Result<()> {
        save_module(&self.critic, dir, "critic")?;
        save_module(&self.target, dir, "target")?;
        save_module(&self.actor, dir, "actor")?;
        save_module(&self.temperature, dir, "temperature")?;
        save_optim(&self.opt_critic, dir, "opt_critic")?;
        save_optim(&self.opt_actor, dir, "opt_actor")?;
        save_optim(&self.opt_temperature, dir, "opt_temperature")?;
        if let Some(icm) = &self.icm {
            save_module(icm, dir, "icm")?;
            save_optim(&self.opt_icm, dir, "opt_icm")?;
        }
        Ok(())
    }

    fn load(&mut self, dir: &Path) -> Result<()> {
        self.critic = load_module(self.critic.clone(), dir, "critic")?;
        self.target = load_module(self.target.clone(), dir, "target")?;
        self.actor = load_module(self.actor.clone(), dir, "actor")?;
        self.temperature = load_module(self.temperature.clone(), dir, "temperature")?;
        self.opt_critic = load_optim(self.opt_critic.clone(), dir, "opt_critic")?;
        self.opt_actor = load_optim(self.opt_actor.clone(), dir, "opt_actor")?;
        self.opt_temperature = load_optim(self.opt_temperature.clone(), dir, "opt_temperature")?;
        if let Some(icm) = self.icm.take() {
            self.icm = Some(load_module(icm, dir, "icm")?);
            self.opt_icm = load_optim(self.opt_icm.clone(), dir, "opt_icm")?;
        }
        Ok(())
    }
}
