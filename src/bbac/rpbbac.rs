//! Randomized-Prior Bayesian Bellman Actor-Critic (thesis algorithms 1–3) and BAC.
//!
//! Per member l of L, all batched in one [`EnsembleMlp`] / [`EnsembleGaussianActor`]:
//! - critic ψ_l, eq. 3.23:
//!   `ψ_l ← ψ_l − α[(B̂ψ_l(s,a) − (r + γQ̂ω_l(s',a')))∇B̂ψ_l + (σ²/σ0²)(ψ_l − ε_l − φ0)]`, a' ~ π_θl(·|s'),
//!   as the minibatch loss `½ mean (B̂ψ_l − y_l)² + ½σ²λ‖ψ_l − (φ0 + ε_l)‖²` with λ = 1/σ0²;
//! - target critic ω_l, eq. 3.24: `ω_l ← ω_l − β(ω_l − ψ_l)` (Polyak, β = τ); BAC bootstraps
//!   from the critic itself (Q̂ω = B̂ψ);
//! - exploration actor θ_l, eq. 3.25, on its own critic (reparameterised: `−mean B̂ψ_l(s, a)`,
//!   a ~ π_θl(·|s));
//! - behavioural policy θ†, eq. 3.26: `mean[α log π†(a|s) − (1/L)Σ_l B̂ψ_l(s, a)]` with SAC's
//!   automatic temperature; the policy evaluated at test time.
//!
//! The prior: the thesis draws its prior functions "as randomly initialized neural networks"
//! (A.3.1). Here member l's anchor φ0 + ε_l is its own independent initialisation (φ0 the
//! zero-mean centre of the initialiser's distribution, ε_l ~ P_E that distribution) with the
//! output layer multiplied by the prior scale σ, so the prior function a member starts from
//! and is pulled back to has an amplitude that grows with σ (A.3: σ = 100 on MountainCar,
//! whose goal pays 100; 32 on the cart-pole). The pull is eq. 3.23's σ²/σ0² = σ²λ (σ = 100,
//! λ = 3e-5 gives 0.3). With the unscaled initialisation as anchor (σ only in σ²λ), every
//! member's optimism about unvisited states is a few tenths, far below the action cost of
//! pumping, and all members settle on doing nothing (measured: MountainCar seed 0, no goal
//! in 15k steps, episode returns → −0.7).
//!
//! The update runs on two threads with one backward pass each: the critic step, and the step
//! of the actors, the behavioural policy and the temperature, whose losses read a `no_grad`
//! copy of the critic. Each optimizer sees only its own loss's gradient, both actors see the
//! critic from before this step's update, and the targets the actors from before it.
use std::path::Path;

use anyhow::Result;
use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use models::{
    EnsembleGaussianActor, EnsembleMlp, EnsembleMlpConfig, GaussianActor, GaussianActorConfig,
};
use rand::rngs::StdRng;
use rand::Rng;

use super::params::{flat_params, force_init, polyak, sq_distance};
use super::{
    adam, by_member, critic_input, ensemble_q_values, load_module, load_optim, normal, per_member,
    repeat_rows, save_module, save_optim, soft_policy_step, AgentConfig, Batch, Learner,
    Temperature, UpdateStats,
};
use crate::tensors::{matrix, scalar, to_vec};

/// RP-BBAC (`with_target`) or BAC learner.
pub struct Rpbbac {
    cfg: AgentConfig,
    obs_dim: usize,
    act_dim: usize,
    with_target: bool,
    device: Device,
    plain: Device,
    critic: EnsembleMlp,
    anchor_module: EnsembleMlp,
    anchor: Vec<Tensor<1>>,
    target: EnsembleMlp,
    actors: EnsembleGaussianActor,
    behaviour: GaussianActor,
    temperature: Temperature,
    opt_critic: ModuleOptimizer,
    opt_actors: ModuleOptimizer,
    opt_behaviour: ModuleOptimizer,
    opt_temperature: ModuleOptimizer,
    member: usize,
}

impl Rpbbac {
    /// Initialises every network on `device` (an autodiff device); prior anchors are drawn here
    /// (algorithm 1 line 2) from the device's RNG.
    pub fn new(
        cfg: &AgentConfig,
        obs_dim: usize,
        act_dim: usize,
        with_target: bool,
        device: &Device,
    ) -> Self {
        let plain = device.clone().without_autodiff();
        let l = cfg.ensemble;
        let critic = EnsembleMlpConfig::new(l, obs_dim + act_dim, 1)
            .with_hidden(cfg.hidden.clone())
            .init(device)
            .scale_output(cfg.prior_scale);
        let anchor_module = critic.valid();
        let actor_cfg = GaussianActorConfig::new(obs_dim, act_dim).with_hidden(cfg.hidden.clone());
        let (actors, behaviour) = (actor_cfg.init_ensemble(l, device), actor_cfg.init(device));
        force_init(&actors);
        force_init(&behaviour);
        Self {
            anchor: flat_params(&anchor_module),
            target: critic.valid(),
            anchor_module,
            critic,
            actors,
            behaviour,
            temperature: Temperature::new(cfg.init_alpha, device),
            opt_critic: adam(cfg),
            opt_actors: adam(cfg),
            opt_behaviour: adam(cfg),
            opt_temperature: adam(cfg),
            cfg: cfg.clone(),
            obs_dim,
            act_dim,
            with_target,
            device: device.clone(),
            plain,
            member: 0,
        }
    }

    /// `[L, rows, obs]` copies of `obs` next to each member's actions `[L·rows, act]`.
    fn member_input(obs: Tensor<2>, actions: Tensor<2>, l: usize) -> Tensor<3> {
        let [b, o] = obs.dims();
        Tensor::cat(
            vec![
                obs.reshape([1, b, o]).repeat_dim(0, l),
                by_member(actions, l),
            ],
            2,
        )
    }

    /// The critic loss of eq. 3.23 on `batch` with bootstrap targets `y` (`[L, B, 1]`, constant).
    pub fn critic_loss(&self, batch: &Batch, y: Tensor<3>) -> (Tensor<1>, Tensor<3>) {
        Self::critic_loss_of(&self.critic, &self.anchor, &self.cfg, batch, y)
    }

    fn critic_loss_of(
        critic: &EnsembleMlp,
        anchor: &[Tensor<1>],
        cfg: &AgentConfig,
        batch: &Batch,
        y: Tensor<3>,
    ) -> (Tensor<1>, Tensor<3>) {
        let q = critic.forward_shared(critic_input(batch.obs.clone(), batch.act.clone()));
        let fit = (q.clone() - y)
            .square()
            .mean_dim(1)
            .sum()
            .reshape([1])
            .mul_scalar(0.5);
        // eq. 3.23's prior term σ²/σ0² (ψ_l − ε_l − φ0)
        let reg =
            sq_distance(critic, anchor).mul_scalar(0.5 * cfg.prior_scale.powi(2) * cfg.reg_weight);
        (fit + reg, q)
    }

    /// `r + γ(1 − d)Q̂ω_l(s', a'_l)`, a'_l ~ π_θl(·|s'): `[L, B, 1]` without autodiff.
    pub fn bootstrap_targets(&self, batch: &Batch, rng: &mut StdRng) -> Tensor<3> {
        let b = batch.next_obs.dims()[0];
        let eps = normal(rng, self.cfg.ensemble * b, self.act_dim, &self.plain);
        let q_net = if self.with_target {
            self.target.clone()
        } else {
            self.critic.valid()
        };
        Self::targets_at(
            &q_net,
            self.cfg.gamma,
            batch,
            Self::target_actions(&self.actors.valid(), batch, eps),
        )
    }

    /// a'_l ~ π_θl(·|s') for every member: `[L·B, act]` on the plain device.
    fn target_actions(actors: &EnsembleGaussianActor, batch: &Batch, eps: Tensor<2>) -> Tensor<2> {
        actors
            .forward_shared(batch.next_obs.clone().inner())
            .rsample(eps)
            .0
    }

    /// `r + γ(1 − d)Q̂ω_l(s', a'_l)` for given target actions `a2` (`[L·B, act]`).
    fn targets_at(q_net: &EnsembleMlp, gamma: f64, batch: &Batch, a2: Tensor<2>) -> Tensor<3> {
        let next = batch.next_obs.clone().inner();
        let b = next.dims()[0];
        let q2 = q_net.forward(Self::member_input(next, a2.clone(), a2.dims()[0] / b));
        let r = batch.rew.clone().inner().reshape([1, b, 1]);
        let nd = batch.not_done.clone().inner().reshape([1, b, 1]);
        r + nd * q2.mul_scalar(gamma)
    }

    /// The prior anchors φ0 + ε_l, flattened in the critic's parameter order (for tests).
    pub fn anchor(&self) -> &[Tensor<1>] {
        &self.anchor
    }

    /// The critic (for tests).
    pub fn critic(&self) -> &EnsembleMlp {
        &self.critic
    }
}

impl Learner for Rpbbac {
    fn begin_episode(&mut self, rng: &mut StdRng) -> Option<usize> {
        // posterior sampling, algorithm 1 line 5
        self.member = rng.random_range(0..self.cfg.ensemble);
        Some(self.member)
    }

    fn explore(&self, obs: &[f32], rng: &mut StdRng) -> Vec<f32> {
        let dist =
            self.actors
                .valid()
                .forward_shared(matrix(obs.to_vec(), 1, self.obs_dim, &self.plain));
        let m = self.member;
        let one = models::TanhGaussian {
            mean: dist.mean.slice([m..m + 1, 0..self.act_dim]),
            log_std: dist.log_std.slice([m..m + 1, 0..self.act_dim]),
        };
        to_vec(one.rsample(normal(rng, 1, self.act_dim, &self.plain)).0)
    }

    fn act_greedy(&self, obs: &[f32]) -> Vec<f32> {
        to_vec(
            self.behaviour
                .valid()
                .forward(matrix(obs.to_vec(), 1, self.obs_dim, &self.plain))
                .mode(),
        )
    }

    fn update(&mut self, batch: &Batch, rng: &mut StdRng) -> UpdateStats {
        let l = self.cfg.ensemble;
        let b = batch.obs.dims()[0];
        // all noise first, in a fixed order: the numbers do not depend on thread scheduling
        let eps_next = normal(rng, l * b, self.act_dim, &self.plain);
        let eps_actors = normal(rng, l * b, self.act_dim, &self.device);
        let eps_behaviour = normal(rng, b, self.act_dim, &self.device);
        // the critic side reads the actors, and the actor side the critic, from before this step
        let actors_now = self.actors.valid();
        let q_net = if self.with_target {
            self.target.clone()
        } else {
            self.critic.valid()
        };
        let frozen = self.critic.clone().no_grad();
        let frozen_actors = frozen.clone();
        let alpha = self.temperature.alpha();
        let Self {
            cfg,
            critic,
            anchor,
            target,
            actors,
            behaviour,
            temperature,
            opt_critic,
            opt_actors,
            opt_behaviour,
            opt_temperature,
            with_target,
            ..
        } = self;
        let (cfg, with_target) = (&*cfg, *with_target);
        // Two threads and three autodiff graphs that share no node. The critic thread steps the
        // behavioural policy and its temperature (eq. 3.26), then the critic (eqs. 3.23-3.24)
        // once the actor thread has sent the target actions; the actor thread draws those and
        // steps the exploration actors (eq. 3.25). This split balances the FLOPs (≈1.8 and 1.6
        // GFLOP per update at table A.6 sizes, L = 8).
        let (tx, rx) = std::sync::mpsc::channel::<Tensor<2>>();
        let ((critic_loss, q_mean, actor_loss), ()) = std::thread::scope(|scope| {
            let critic_side = scope.spawn(move || {
                // the ensemble mean plus entropy, eq. 3.26
                let ensemble_mean = |obs, a| {
                    frozen
                        .forward_shared(critic_input(obs, a))
                        .mean_dim(0)
                        .reshape([b, 1])
                };
                let behaviour_value = soft_policy_step(
                    behaviour,
                    opt_behaviour,
                    temperature,
                    opt_temperature,
                    cfg,
                    batch.obs.clone(),
                    eps_behaviour,
                    ensemble_mean,
                );

                let a2 = rx
                    .recv()
                    .expect("the actor thread sends the target actions");
                let y = Self::targets_at(&q_net, cfg.gamma, batch, a2);
                let (loss, q) = Self::critic_loss_of(critic, anchor, cfg, batch, y);
                let stats = (
                    scalar(loss.clone().inner()) / l as f64,
                    scalar(q.inner().mean()),
                    behaviour_value,
                );
                let mut grads = loss.backward();
                let g = GradientsParams::from_module(&mut grads, &*critic);
                *critic = opt_critic.step(cfg.lr, critic.clone(), g);
                if with_target {
                    // eq. 3.24
                    *target = polyak(target.clone(), critic, cfg.tau);
                }
                stats
            });
            // the receiver lives until the critic thread ends, so this send cannot fail
            let _ = tx.send(Self::target_actions(&actors_now, batch, eps_next));
            // exploration actors, eq. 3.25: each on its own critic
            let (a, _) = actors.forward_shared(batch.obs.clone()).rsample(eps_actors);
            let actors_loss = -frozen_actors
                .forward(Self::member_input(batch.obs.clone(), a, l))
                .mean_dim(1)
                .sum()
                .reshape([1]);
            let mut grads = actors_loss.backward();
            let g = GradientsParams::from_module(&mut grads, &*actors);
            *actors = opt_actors.step(cfg.lr, actors.clone(), g);
            (
                critic_side
                    .join()
                    .expect("the critic update thread panicked"),
                (),
            )
        });
        UpdateStats {
            critic_loss,
            actor_loss,
            alpha,
            q_mean,
            intrinsic: f64::NAN,
        }
    }

    fn value_maps(
        &self,
        states: &[f32],
        n: usize,
        samples: usize,
        rng: &mut StdRng,
    ) -> Vec<Vec<f32>> {
        let l = self.cfg.ensemble;
        let obs = repeat_rows(states, n, samples, &self.plain);
        let (a, _) = self
            .actors
            .valid()
            .forward_shared(obs.clone())
            .rsample(normal(rng, l * n * samples, self.act_dim, &self.plain));
        let q = self
            .critic
            .valid()
            .forward(Self::member_input(obs, a, l))
            .reshape([l, n, samples])
            .mean_dim(2);
        per_member(q)
    }

    fn q_values(&self, states: &[f32], actions: &[f32], n: usize) -> Vec<Vec<f32>> {
        ensemble_q_values(&self.critic, states, actions, n, &self.plain)
    }

    fn save(&self, dir: &Path) -> Result<()> {
        save_module(&self.critic, dir, "critic")?;
        save_module(&self.anchor_module, dir, "anchor")?;
        save_module(&self.target, dir, "target")?;
        save_module(&self.actors, dir, "actors")?;
        save_module(&self.behaviour, dir, "behaviour")?;
        save_module(&self.temperature, dir, "temperature")?;
        save_optim(&self.opt_critic, dir, "opt_critic")?;
        save_optim(&self.opt_actors, dir, "opt_actors")?;
        save_optim(&self.opt_behaviour, dir, "opt_behaviour")?;
        save_optim(&self.opt_temperature, dir, "opt_temperature")
    }

    fn load(&mut self, dir: &Path) -> Result<()> {
        self.critic = load_module(self.critic.clone(), dir, "critic")?;
        self.anchor_module = load_module(self.anchor_module.clone(), dir, "anchor")?;
        self.anchor = flat_params(&self.anchor_module);
        self.target = load_module(self.target.clone(), dir, "target")?;
        self.actors = load_module(self.actors.clone(), dir, "actors")?;
        self.behaviour = load_module(self.behaviour.clone(), dir, "behaviour")?;
        self.temperature = load_module(self.temperature.clone(), dir, "temperature")?;
        self.opt_critic = load_optim(self.opt_critic.clone(), dir, "opt_critic")?;
        self.opt_actors = load_optim(self.opt_actors.clone(), dir, "opt_actors")?;
        self.opt_behaviour = load_optim(self.opt_behaviour.clone(), dir, "opt_behaviour")?;
        self.opt_temperature = load_optim(self.opt_temperature.clone(), dir, "opt_temperature")?;
        Ok(())
    }
}
