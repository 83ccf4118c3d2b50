//! Randomized-Prior Bayesian Bellman Actor-Critic (thesis algorithms 1–3) and BAC.
//!
//! Per member l of L, all batched in one [`EnsembleMlp`] / [`EnsembleGaussianActor`]:
//! - critic ψ_l, eq. 3.23:
//!   `ψ_l ← ψ_l − α[(B̂ψ_l(s,a) − (r + γQ̂ω_l(s',a')))∇B̂ψ_l + (σ²/σ0²)(ψ_l − ε_l − φ0)]`, a' ~ π_θl(·|s'),
//!   as the minibatch loss `½ mean (B̂ψ_l − y_l)² + ½σ²λ‖ψ_l − (φ0 + ε_l)‖²` with λ = 1/σ0²;
//! - target critic ω_l, eq. 3.24: `ω_l ← ω_l − β(ω_l − ψ_l)` (Polyak, β = τ); BAC bootstraps
//!   from the critic itself (Q̂ω = B̂ψ);
//! - exploration actor θ_l, eq. 3.25, on its own critic and its own batch B_l of replay
//!   states (algorithm 2 line 10; `actor_states = "shared"` gives every member the critic's
//!   minibatch), reparameterised: `−mean_{s ∈ B_l} B̂ψ_l(s, a)`, a ~ π_θl(·|s), where the
//!   thesis writes the score-function form `∇ log π · B̂` of the same gradient;
//! - behavioural policy θ†, eq. 3.26: `mean[α log π†(a|s) − (1/L)Σ_l B̂ψ_l(s, a)]` with SAC's
//!   automatic temperature; the policy evaluated at test time.
//!
//! The prior: the thesis draws its prior functions "as randomly initialized neural networks"
//! (A.3.1). Member l's anchor φ0 + ε_l is its own independent initialisation (φ0 the zero-mean
//! centre of the initialiser's distribution, ε_l ~ P_E that distribution), and σ enters only
//! eq. 3.23's pull σ²/σ0² = σ²λ (σ = 100, λ = 3e-5 gives 0.3): `anchor = "init"`, the
//! default. The option `anchor = "sigma_scaled"` also multiplies the anchor's output layer by
//! σ, so the prior function a member starts from and is pulled back to has an amplitude that
//! grows with σ (A.3: σ = 100 on MountainCar, whose goal pays 100). It is kept because an
//! earlier measurement here found the thesis form too timid: with the unscaled anchor (2×64
//! networks, shared actor states) every member's optimism about unvisited states was a few
//! tenths, far below the action cost of pumping, and all members settled on doing nothing
//! (MountainCar seed 0, no goal in 15k steps, episode returns → −0.7).
//!
//! The losses are [`super::losses`]; the behavioural step is [`regularised_policy_step`] with
//! the [`Entropy`] regulariser. The update runs on two threads ([`two_thread_update`]) with one
//! backward pass per graph: the behavioural policy, its temperature and then the critic on one;
//! the target actions and the exploration actors on the other. The policies' losses read a
//! `no_grad` copy of the critic, so each optimizer sees only its own loss's gradient, every
//! policy sees the critic from before this step's update, and the targets the actors from
//! before it.
use std::path::Path;

use anyhow::Result;
use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use models::{EnsembleGaussianActor, EnsembleMlp, GaussianActor, GaussianActorConfig, MlpConfig};
use rand::rngs::StdRng;
use rand::Rng;

use super::losses::{anchored_critic_loss, bootstrap_target, exploration_actors_loss};
use super::params::{flat_params, force_init, polyak, sq_distance};
use super::policy_step::{regularised_policy_step, Entropy, Temperature};
use super::{
    adam, by_member, critic_input, ensemble_q_values, greedy_action, normal, per_member,
    repeat_rows, single, two_thread_update, ActorStates, AgentConfig, Anchor, Batch, Learner,
    PerMember, ReplayBuffer, SideBalance, UpdateStats,
};
use crate::run::{load_parts, Part};
use crate::tensors::{scalar, to_vec};

/// RP-BBAC (`with_target`) or BAC learner.
pub struct Rpbbac {
    cfg: AgentConfig,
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
    /// where the update makes its target actions (speed only; tests fix it)
    pub(crate) balance: SideBalance,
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
        let critic = MlpConfig::new(obs_dim + act_dim, 1)
            .with_hidden(cfg.hidden.clone())
            .ensemble(l)
            .init(device);
        // drawn in one order whichever anchor follows, so both start from the same weights
        force_init(&critic);
        let critic = prior_critic(critic, cfg);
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
            act_dim,
            with_target,
            device: device.clone(),
            plain,
            member: 0,
            balance: SideBalance::default(),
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

    /// Eq. 3.23's loss ([`anchored_critic_loss`]) of `critic` on `batch`, and its values.
    fn critic_loss_of(
        critic: &EnsembleMlp,
        anchor: &[Tensor<1>],
        cfg: &AgentConfig,
        batch: &Batch,
        y: Tensor<3>,
    ) -> (Tensor<1>, Tensor<3>) {
        let q = critic.forward_shared(critic_input(batch.obs.clone(), batch.act.clone()));
        let distance = sq_distance(critic, anchor);
        let loss = anchored_critic_loss(q.clone(), y, distance, cfg.prior_scale, cfg.reg_weight);
        (loss, q)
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

    /// [`bootstrap_target`] for given target actions `a2` (`[L·B, act]`).
    fn targets_at(q_net: &EnsembleMlp, gamma: f64, batch: &Batch, a2: Tensor<2>) -> Tensor<3> {
        let next = batch.next_obs.clone().inner();
        let b = next.dims()[0];
        let q2 = q_net.forward(Self::member_input(next, a2.clone(), a2.dims()[0] / b));
        let (reward, not_done) = (batch.reward.clone().inner(), batch.not_done.clone().inner());
        bootstrap_target(reward, not_done, q2, gamma)
    }

    /// Each member's `B̂ψ_l(s, a)`, a ~ π_θl(·|s) reparameterised from `eps` (`[L·B, act]`),
    /// at its own states `states` (`[L, B, obs]`) or, without them, at the minibatch's:
    /// `[L, B, 1]`, differentiable in the actors only when `critic` carries no gradient.
    fn exploration_values(
        actors: &EnsembleGaussianActor,
        critic: &EnsembleMlp,
        batch: &Batch,
        states: Option<Tensor<3>>,
        eps: Tensor<2>,
    ) -> Tensor<3> {
        let l = actors.members();
        match states {
            Some(s) => {
                let (a, _) = actors.forward(s.clone()).rsample(eps);
                critic.forward(Tensor::cat(vec![s, by_member(a, l)], 2))
            }
            None => {
                let (a, _) = actors.forward_shared(batch.obs.clone()).rsample(eps);
                critic.forward(Self::member_input(batch.obs.clone(), a, l))
            }
        }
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

/// The critics' initialisation ψ_l = φ0 + ε_l, which is also their prior anchor: the random
/// draw itself (the thesis' σ enters eq. 3.23 only through σ²/σ0²) or, with `sigma_scaled`,
/// its output layer multiplied by σ.
fn prior_critic(critic: EnsembleMlp, cfg: &AgentConfig) -> EnsembleMlp {
    match cfg.anchor {
        Anchor::Init => critic,
        Anchor::SigmaScaled => critic.scale_output(cfg.prior_scale),
    }
}

impl Learner for Rpbbac {
    fn begin_episode(&mut self, rng: &mut StdRng) -> Option<usize> {
        // posterior sampling, algorithm 1 line 5
        self.member = rng.random_range(0..self.cfg.ensemble);
        Some(self.member)
    }

    fn explore(&self, obs: &[f32], rng: &mut StdRng) -> Vec<f32> {
        let dist = self.actors.valid().forward_shared(single(obs, &self.plain));
        let m = self.member;
        let one = models::TanhGaussian {
            mean: dist.mean.slice([m..m + 1, 0..self.act_dim]),
            log_std: dist.log_std.slice([m..m + 1, 0..self.act_dim]),
        };
        to_vec(one.rsample(normal(rng, 1, self.act_dim, &self.plain)).0)
    }

    fn act_greedy(&self, obs: &[f32]) -> Vec<f32> {
        greedy_action(&self.behaviour, obs, &self.plain)
    }

    fn update(&mut self, batch: &Batch, replay: &ReplayBuffer, rng: &mut StdRng) -> UpdateStats {
        let l = self.cfg.ensemble;
        let [b, obs_dim] = batch.obs.dims();
        // all noise first, in a fixed order: the numbers do not depend on thread scheduling
        let eps_next = normal(rng, l * b, self.act_dim, &self.plain);
        let eps_actors = normal(rng, l * b, self.act_dim, &self.device);
        let eps_behaviour = normal(rng, b, self.act_dim, &self.device);
        // algorithm 2 line 10: member l's batch B_l of states, `[L, B, obs]`
        let actor_states = match self.cfg.actor_states {
            ActorStates::PerMember => Some(
                replay
                    .sample_states(l * b, rng, &self.device)
                    .reshape([l, b, obs_dim]),
            ),
            ActorStates::Shared => None,
        };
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
            balance,
            ..
        } = self;
        let (cfg, with_target) = (&*cfg, *with_target);
        let target_entropy = cfg.target_entropy(self.act_dim);
        // Three autodiff graphs that share no node, on two threads. The critic side steps the
        // behavioural policy and its temperature (eq. 3.26), then the critic (eqs. 3.23-3.24)
        // with the target actions; the actor side steps the exploration actors (eq. 3.25).
        // This split balances the FLOPs (≈1.8 and 1.6 GFLOP per update at table A.6 sizes,
        // L = 8), and the target actions go to the side that has been the shorter one.
        let ((critic_loss, q_mean, actor_loss), ()) = two_thread_update(
            balance,
            || Self::target_actions(&actors_now, batch, eps_next),
            move |targets| {
                // the ensemble mean plus entropy, eq. 3.26
                let ensemble_mean = |obs, a| {
                    frozen
                        .forward_shared(critic_input(obs, a))
                        .mean_dim(0)
                        .reshape([b, 1])
                };
                let mut entropy = Entropy::new(temperature, opt_temperature, target_entropy);
                let obs = batch.obs.clone();
                let behaviour_value = regularised_policy_step(
                    behaviour,
                    opt_behaviour,
                    cfg.lr,
                    obs,
                    eps_behaviour,
                    &mut entropy,
                    ensemble_mean,
                );
                let y = Self::targets_at(&q_net, cfg.gamma, batch, targets.take());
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
            },
            || {
                // exploration actors, eq. 3.25: each on its own critic
                let q = Self::exploration_values(
                    actors,
                    &frozen_actors,
                    batch,
                    actor_states,
                    eps_actors,
                );
                let mut grads = exploration_actors_loss(q).backward();
                let g = GradientsParams::from_module(&mut grads, &*actors);
                *actors = opt_actors.step(cfg.lr, actors.clone(), g);
            },
        );
        UpdateStats {
            critic_loss,
            actor_loss,
            alpha,
            q_mean,
            intrinsic: f64::NAN,
        }
    }

    fn value_maps(&self, states: &[f32], n: usize, samples: usize, rng: &mut StdRng) -> PerMember {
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

    fn q_values(&self, states: &[f32], actions: &[f32], n: usize) -> PerMember {
        ensemble_q_values(&self.critic, states, actions, n, &self.plain)
    }

    fn parts(&mut self) -> Vec<Part<'_>> {
        vec![
            Part::module("critic", &mut self.critic),
            Part::module("anchor", &mut self.anchor_module),
            Part::module("target", &mut self.target),
            Part::module("actors", &mut self.actors),
            Part::module("behaviour", &mut self.behaviour),
            Part::module("temperature", &mut self.temperature),
            Part::optimizer("opt_critic", &mut self.opt_critic),
            Part::optimizer("opt_actors", &mut self.opt_actors),
            Part::optimizer("opt_behaviour", &mut self.opt_behaviour),
            Part::optimizer("opt_temperature", &mut self.opt_temperature),
        ]
    }

    fn load(&mut self, dir: &Path) -> Result<()> {
        load_parts(self.parts(), dir)?;
        // the anchors are the loaded anchor module's parameters
        self.anchor = flat_params(&self.anchor_module);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bbac::tests::{hand_batch, hand_replay, tiny};
    use rand::SeedableRng;

    /// One critic step on a hand-made batch moves every member's ψ as eq. 3.23 says: the loss
    /// gradient w.r.t. the output bias of member l is `mean_i(B̂ψ_l(s_i,a_i) − y_l,i) + σ²λ(b_l − b_l^anchor)`,
    /// and an SGD step along it equals the eq. 3.23 update written out by hand.
    #[test]
    fn critic_gradient_is_eq_3_23() {
        let d = Device::flex().autodiff();
        d.seed(4);
        let cfg = AgentConfig {
            prior_scale: 10.0,
            reg_weight: 0.02,
            ..tiny(vec![5], 3)
        };
        let mut agent = Rpbbac::new(&cfg, 2, 1, true, &d);
        let (batch, replay) = (hand_batch(&d), hand_replay());
        // move ψ off its anchor so the prior term is not zero
        let mut warm = StdRng::seed_from_u64(1);
        for _ in 0..5 {
            agent.update(&batch, &replay, &mut warm);
        }
        let y = agent.bootstrap_targets(&batch, &mut StdRng::seed_from_u64(2));
        let y_vals = to_vec(y.clone());
        let (loss, q) = agent.critic_loss(&batch, y);
        let q_vals = to_vec(q.inner());
        let grads = loss.backward();
        let last = agent.critic().layers().last().unwrap();
        let gb = to_vec(last.bias.val().grad(&grads).expect("bias gradient"));
        let b_now = to_vec(last.bias.val().inner());
        // anchors are flattened in visiting order: the output bias is the last tensor
        let init_anchor = to_vec(agent.anchor().last().unwrap().clone());
        assert!(
            b_now
                .iter()
                .zip(&init_anchor)
                .any(|(b, a)| (b - a).abs() > 1e-6),
            "ψ moved off its anchor"
        );
        let s2l = cfg.prior_scale.powi(2) * cfg.reg_weight;
        for l in 0..3 {
            let td: f64 = (0..3)
                .map(|i| (q_vals[l * 3 + i] - y_vals[l * 3 + i]) as f64)
                .sum::<f64>()
                / 3.0;
            let want = td + s2l * (b_now[l] - init_anchor[l]) as f64;
            assert!(
                (gb[l] as f64 - want).abs() < 1e-4 * (1.0 + want.abs()),
                "member {l}: gradient {} vs eq. 3.23 {want}",
                gb[l]
            );
            let alpha = 0.1;
            let stepped = b_now[l] as f64 - alpha * gb[l] as f64;
            let by_hand = b_now[l] as f64 - alpha * (td + s2l * (b_now[l] - init_anchor[l]) as f64);
            assert!((stepped - by_hand).abs() < 1e-5);
        }
        // the prior term: zero at the anchor (where every critic starts), positive away from it
        let fresh = Rpbbac::new(&cfg, 2, 1, true, &d);
        assert_eq!(
            sq_distance(fresh.critic(), fresh.anchor()).into_scalar::<f32>(),
            0.0
        );
        assert!(sq_distance(agent.critic(), agent.anchor()).into_scalar::<f32>() > 0.0);
        assert_eq!(flat_params(agent.critic()).len(), agent.anchor().len());
    }

    /// One update's critic loss against eq. 3.23 computed in f64 from the networks before the
    /// step, on the hand batch (two non-terminal transitions, one terminal) after warm-up
    /// updates with τ = 0.5 (so targets, critics and anchors all differ): member l bootstraps
    /// `y_l = r + γ(1 − d)Q̂_l(s', a'_l)`, a'_l ~ π_θl(·|s'), from its own Polyak target ω_l
    /// (RP-BBAC) or its own critic ψ_l (BAC), and the loss per member is
    /// `½ mean (B̂ψ_l(s, a) − y_l)² + ½σ²λ‖ψ_l − (φ0 + ε_l)‖²`. Bootstrapping from the other
    /// network is shown to miss the expected value, so the check sees a swap.
    #[test]
    fn critic_targets_bootstrap_each_member_from_its_polyak_critic_by_hand() {
        use crate::bbac::reference::{assert_close, cat, normals, rows, tanh_gaussian, Net64};
        for with_target in [true, false] {
            let d = Device::flex().autodiff();
            d.seed(6);
            let cfg = AgentConfig {
                tau: 0.5,
                lr: 1e-2,
                prior_scale: 3.0,
                reg_weight: 0.01,
                ..tiny(vec![6], 3)
            };
            let l = cfg.ensemble;
            let mut agent = Rpbbac::new(&cfg, 2, 1, with_target, &d);
            let (batch, replay) = (hand_batch(&d), hand_replay());
            let mut rng = StdRng::seed_from_u64(2);
            for _ in 0..3 {
                agent.update(&batch, &replay, &mut rng);
            }
            let nets = |m: &EnsembleMlp| (0..l).map(|k| Net64::member(m, l, k)).collect::<Vec<_>>();
            let (critic, target, actors) = (
                nets(&agent.critic),
                nets(&agent.target),
                (0..l)
                    .map(|k| Net64::member(&agent.actors, l, k))
                    .collect::<Vec<_>>(),
            );
            let flat = |m: &EnsembleMlp| -> Vec<f64> {
                flat_params(m)
                    .into_iter()
                    .flat_map(to_vec)
                    .map(f64::from)
                    .collect()
            };
            let distance: f64 = flat(&agent.critic)
                .iter()
                .zip(flat(&agent.anchor_module))
                .map(|(p, a)| (p - a).powi(2))
                .sum();
            let eps_next = normals(&mut rng.clone(), l * 3);
            let stats = agent.update(&batch, &replay, &mut rng);
            let loss = |boot: &[Net64]| {
                let mut fit = 0.0;
                for m in 0..l {
                    for (i, t) in rows(&batch).iter().enumerate() {
                        let eps = &eps_next[m * 3 + i..m * 3 + i + 1];
                        let (a2, _) = tanh_gaussian(&actors[m].forward(&t.s2), eps);
                        let y = t.r + cfg.gamma * t.not_done * boot[m].forward(&cat(&t.s2, &a2))[0];
                        fit += (critic[m].forward(&cat(&t.s, &t.a))[0] - y).powi(2) / (2.0 * 3.0);
                    }
                }
                let prior = 0.5 * cfg.prior_scale.powi(2) * cfg.reg_weight * distance;
                (fit + prior) / l as f64
            };
            let (want, swapped) = if with_target {
                (loss(&target), loss(&critic))
            } else {
                (loss(&critic), loss(&target))
            };
            let what = if with_target { "RP-BBAC" } else { "BAC" };
            assert_close(
                stats.critic_loss,
                want,
                1e-4,
                &format!("{what} critic loss"),
            );
            assert!(
                (swapped - want).abs() > 1e-3 * (1.0 + want.abs()),
                "{what}: target and critic give the same loss here ({swapped} vs {want})"
            );
        }
    }

    /// The exploration actors' first Adam step against eq. 3.25 computed in f64: member l
    /// descends `J_l(θ_l) = −mean_{s ∈ B_l} B̂ψ_l(s, tanh(μ_θl(s) + σ_θl(s)ε))` on its own
    /// batch B_l of replay states (algorithm 2 line 10), each on its own critic ψ_l;
    /// ∇J_l by central differences of the reference, and Adam's first step moves every
    /// weight by `−lr·g/(|g| + ε)`. The same check with the shared minibatch as every
    /// member's states is shown to fail, so a learner that ignored B_l would be caught.
    #[test]
    fn exploration_actors_step_is_eq_3_25_on_their_own_states_by_hand() {
        use crate::bbac::reference::{cat, normals, rows, tanh_gaussian, Net64};
        let d = Device::flex().autodiff();
        d.seed(7);
        let cfg = tiny(vec![5], 3);
        let l = cfg.ensemble;
        let mut agent = Rpbbac::new(&cfg, 2, 1, true, &d);
        let (batch, mut replay) = (hand_batch(&d), hand_replay());
        // more distinct states than the minibatch holds
        for k in 0..8 {
            let x = k as f32 / 8.0;
            replay.push(&[x, -x], &[0.1], 0.0, &[x, x], false);
        }
        let critic: Vec<Net64> = (0..l).map(|k| Net64::member(&agent.critic, l, k)).collect();
        let actors: Vec<Net64> = (0..l).map(|k| Net64::member(&agent.actors, l, k)).collect();
        let mut rng = StdRng::seed_from_u64(11);
        let mut draws = rng.clone();
        let (_next, eps, _behaviour) = (
            normals(&mut draws, l * 3),
            normals(&mut draws, l * 3),
            normals(&mut draws, 3),
        );
        let own: Vec<f64> = to_vec(replay.sample_states(l * 3, &mut draws, &agent.plain))
            .into_iter()
            .map(f64::from)
            .collect();
        let shared: Vec<f64> = rows(&batch).iter().flat_map(|t| t.s.clone()).collect();
        agent.update(&batch, &replay, &mut rng);
        let after: Vec<Net64> = (0..l).map(|k| Net64::member(&agent.actors, l, k)).collect();
        let check = |states: &dyn Fn(usize, usize) -> Vec<f64>| -> (usize, usize) {
            let (mut checked, mut wrong) = (0, 0);
            for m in 0..l {
                let j = |net: &Net64| {
                    -(0..3)
                        .map(|i| {
                            let s = states(m, i);
                            let (a, _) =
                                tanh_gaussian(&net.forward(&s), &eps[m * 3 + i..m * 3 + i + 1]);
                            critic[m].forward(&cat(&s, &a))[0]
                        })
                        .sum::<f64>()
                        / 3.0
                };
                let g = actors[m].grad(j);
                let moved: Vec<f64> = after[m]
                    .params()
                    .iter()
                    .zip(actors[m].params())
                    .map(|(a, b)| a - b)
                    .collect();
                for (gk, dk) in g.iter().zip(&moved) {
                    if gk.abs() > 1e-4 {
                        checked += 1;
                        let want = -cfg.lr * gk / (gk.abs() + cfg.adam_eps as f64);
                        wrong += ((dk - want).abs() > 2e-6) as usize;
                    }
                }
            }
            (checked, wrong)
        };
        let (checked, wrong) = check(&|m, i| own[(m * 3 + i) * 2..(m * 3 + i) * 2 + 2].to_vec());
        assert!(checked > 20, "only {checked} weights with a clear gradient");
        assert_eq!(
            wrong, 0,
            "{wrong} of {checked} weights off eq. 3.25's Adam step"
        );
        let (_, wrong_shared) = check(&|_, i| shared[i * 2..i * 2 + 2].to_vec());
        assert!(
            wrong_shared > 0,
            "the shared minibatch passes the same check"
        );
    }

    /// σ enters once (eq. 3.23, `anchor = "init"`): the critics and their anchors are the
    /// plain random initialisation; `sigma_scaled` multiplies that initialisation's output
    /// layer by σ, and nothing else; either way the critic starts at its anchor.
    #[test]
    fn prior_scale_enters_the_anchor_only_when_asked() {
        let d = Device::flex().autodiff();
        let drawn = MlpConfig::new(3, 1)
            .with_hidden(vec![4])
            .ensemble(2)
            .init(&d);
        let plain: Vec<Vec<f32>> = flat_params(&drawn).into_iter().map(to_vec).collect();
        let n = plain.len();
        for (anchor, sigma) in [(Anchor::Init, 1.0), (Anchor::SigmaScaled, 7.0)] {
            let cfg = AgentConfig {
                prior_scale: 7.0,
                anchor,
                ..tiny(vec![4], 2)
            };
            let got = flat_params(&prior_critic(drawn.clone(), &cfg));
            for (k, (a, b)) in plain.iter().zip(got.into_iter().map(to_vec)).enumerate() {
                let factor = if k >= n - 2 { sigma } else { 1.0 };
                for (x, y) in a.iter().zip(&b) {
                    assert!(
                        (x * factor - y).abs() < 1e-5,
                        "{anchor:?} tensor {k}: {x} × {factor} vs {y}"
                    );
                }
            }
            d.seed(12);
            let agent = Rpbbac::new(&cfg, 2, 1, true, &d);
            let flat: Vec<Vec<f32>> = agent.anchor().iter().cloned().map(to_vec).collect();
            let critic: Vec<Vec<f32>> = flat_params(agent.critic())
                .into_iter()
                .map(to_vec)
                .collect();
            assert_eq!(flat, critic, "{anchor:?}: the critic starts at its anchor");
        }
    }
}
