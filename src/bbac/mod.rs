//! Deep exploration with Bayesian Bellman operators (thesis §3.5, algorithms 1–3): the
//! Randomized-Prior Bayesian Bellman Actor-Critic and the baselines it is compared with, all
//! behind one [`Learner`] interface and built from the same `models` modules.
//!
//! | `algo` | file | critic | exploration |
//! |---|---|---|---|
//! | `rpbbac` | [`rpbbac`] | L anchored critics + L Polyak targets (eq. 3.23–3.24) | member l ~ Unif per episode |
//! | `bac` | [`rpbbac`] | the same, bootstrapping from the critic itself (Q̂ω = B̂ψ) | same |
//! | `sac` | [`sac`] | two soft Q's, double-min (Haarnoja et al. 2018) | entropy |
//! | `sac_star` | [`sac`] | one soft Q, no min (A.3, "SAC*") | entropy |
//! | `sac_icm` | [`sac`] + [`icm`] | SAC on r + intrinsic forward-model error | entropy + curiosity |
//!
//! Every critic is an [`models::EnsembleMlp`] (SAC's two Q's are an ensemble of 2), so the
//! L-member update is a handful of batched matmuls, not a loop over members.
pub mod icm;
pub mod losses;
pub mod params;
pub mod policy_step;
#[cfg(test)]
pub(crate) mod reference;
pub mod replay;
pub mod rpbbac;
pub mod sac;

use std::path::Path;
use std::time::Duration;

use anyhow::Result;
use burn::prelude::*;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

pub use replay::{Batch, ReplayBuffer};

use crate::run::{load_parts, save_parts, Part};

/// Which learner a run trains.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Algo {
    /// Randomized-Prior Bayesian Bellman Actor-Critic (algorithm 1).
    Rpbbac,
    /// Soft Actor-Critic with two Q's and the double-min.
    Sac,
    /// SAC with a single soft Q (thesis A.3).
    SacStar,
    /// RP-BBAC without target critics (Q̂ω = B̂ψ).
    Bac,
    /// SAC with an intrinsic curiosity module (Pathak et al. 2017).
    SacIcm,
}

impl Algo {
    /// The config/CLI spelling.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Rpbbac => "rpbbac",
            Algo::Sac => "sac",
            Algo::SacStar => "sac_star",
            Algo::Bac => "bac",
            Algo::SacIcm => "sac_icm",
        }
    }
}

/// Learner hyperparameters (table A.6 plus the RP-BBAC prior of A.3 and ICM's).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentConfig {
    /// Hidden widths of every actor and critic (table A.6: `[256, 256]`).
    pub hidden: Vec<usize>,
    /// Adam learning rate of every network and of the temperature (3e-4).
    pub lr: f64,
    /// Adam epsilon (PyTorch's 1e-8; burn's default is 1e-5).
    pub adam_eps: f32,
    /// Discount γ (0.99).
    pub gamma: f64,
    /// Minibatch size (256).
    pub batch_size: usize,
    /// Target smoothing coefficient τ = β of eq. 3.24 (5e-3).
    pub tau: f64,
    /// Entropy target of the automatic temperature; `None` is −|A| (Haarnoja et al. 2018).
    pub target_entropy: Option<f64>,
    /// Initial temperature α.
    pub init_alpha: f64,
    /// RP-BBAC ensemble size L (8).
    pub ensemble: usize,
    /// RP-BBAC prior scale σ (MountainCar 100, cartpole 32).
    pub prior_scale: f64,
    /// RP-BBAC regularisation weight λ = 1/σ0² (3e-5).
    pub reg_weight: f64,
    /// RP-BBAC's prior anchors φ0 + ε_l: `init` (the thesis: each critic's random
    /// initialisation, σ entering only the prior weight σ²/σ0² of eq. 3.23) or `sigma_scaled`
    /// (the output layer of that initialisation multiplied by σ as well, a σ-times larger
    /// prior function; this project's earlier form).
    #[serde(default)]
    pub anchor: Anchor,
    /// The states each RP-BBAC exploration actor's step (eq. 3.25) reads: `per_member` (the
    /// thesis' algorithm 2 line 10: member l draws its own batch B_l from D) or `shared` (the
    /// critic's minibatch for every member; this project's earlier form).
    #[serde(default)]
    pub actor_states: ActorStates,
    /// Intrinsic curiosity (used by `sac_icm`).
    pub icm: icm::IcmConfig,
}

impl AgentConfig {
    /// The temperature's entropy target: `target_entropy`, else −|A|.
    pub fn target_entropy(&self, act_dim: usize) -> f64 {
        self.target_entropy.unwrap_or(-(act_dim as f64))
    }

    /// Table A.6 with the MountainCar prior of A.3.1 (L = 8, σ = 100, λ = 3e-5).
    pub fn table_a6() -> Self {
        Self {
            hidden: vec![256, 256],
            lr: 3e-4,
            adam_eps: 1e-8,
            gamma: 0.99,
            batch_size: 256,
            tau: 5e-3,
            target_entropy: None,
            init_alpha: 1.0,
            ensemble: 8,
            prior_scale: 100.0,
            reg_weight: 3e-5,
            anchor: Anchor::Init,
            actor_states: ActorStates::PerMember,
            icm: icm::IcmConfig::default(),
        }
    }
}

/// RP-BBAC's prior anchors ([`AgentConfig::anchor`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Anchor {
    /// The critic's random initialisation (thesis eq. 3.23).
    #[default]
    Init,
    /// The initialisation with its output layer multiplied by the prior scale σ.
    SigmaScaled,
}

/// RP-BBAC's exploration-actor states ([`AgentConfig::actor_states`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActorStates {
    /// Each member its own batch of states from the replay buffer (algorithm 2 line 10).
    #[default]
    PerMember,
    /// Every member on the critic's minibatch.
    Shared,
}

/// JSON has no NaN (serde_json writes `null`): read `null` back as NaN.
pub fn nan_from_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// What one gradient update reports (NaN where an algorithm has no such quantity).
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize)]
pub struct UpdateStats {
    /// Critic loss (mean over members).
    #[serde(deserialize_with = "nan_from_null")]
    pub critic_loss: f64,
    /// Actor loss of the policy evaluated at test time.
    #[serde(deserialize_with = "nan_from_null")]
    pub actor_loss: f64,
    /// Temperature α.
    #[serde(deserialize_with = "nan_from_null")]
    pub alpha: f64,
    /// Mean critic value on the batch.
    #[serde(deserialize_with = "nan_from_null")]
    pub q_mean: f64,
    /// Mean intrinsic reward on the batch (`sac_icm`).
    #[serde(deserialize_with = "nan_from_null")]
    pub intrinsic: f64,
}

impl UpdateStats {
    /// Every statistic NaN (before the first update).
    pub fn nan() -> Self {
        Self {
            critic_loss: f64::NAN,
            actor_loss: f64::NAN,
            alpha: f64::NAN,
            q_mean: f64::NAN,
            intrinsic: f64::NAN,
        }
    }
}

/// One vector per critic member.
pub type PerMember = Vec<Vec<f32>>;

/// The interface the training loop drives; every algorithm of this module implements it.
pub trait Learner {
    /// Called at every episode start; returns the ensemble member that drives the episode
    /// (posterior sampling, algorithm 1 line 5) or `None` for single-policy learners.
    fn begin_episode(&mut self, rng: &mut StdRng) -> Option<usize>;
    /// An exploration action (from the episode's member or the stochastic policy).
    fn explore(&self, obs: &[f32], rng: &mut StdRng) -> Vec<f32>;
    /// The deterministic action of the policy evaluated at test time (θ† for RP-BBAC).
    fn act_greedy(&self, obs: &[f32]) -> Vec<f32>;
    /// One gradient update on a minibatch `batch` drawn from `replay` (RP-BBAC's exploration
    /// actors draw their own states from it, algorithm 2 line 10).
    fn update(&mut self, batch: &Batch, replay: &ReplayBuffer, rng: &mut StdRng) -> UpdateStats;
    /// Each critic's `E_a[Q(s, a)]` at `states` (`[n, obs_dim]` row-major), with `samples`
    /// actions per state from the policy that acts on that critic: `[members][n]`.
    fn value_maps(&self, states: &[f32], n: usize, samples: usize, rng: &mut StdRng) -> PerMember;
    /// Each critic's `Q(s, a)` at given pairs: `[members][n]` (ensemble disagreement).
    fn q_values(&self, states: &[f32], actions: &[f32], n: usize) -> PerMember;
    /// Every module and optimizer state, by name: what a checkpoint holds.
    fn parts(&mut self) -> Vec<Part<'_>>;
    /// Writes every part into `dir`.
    fn save(&mut self, dir: &Path) -> Result<()> {
        save_parts(self.parts(), dir)
    }
    /// Restores what [`Learner::save`] wrote.
    fn load(&mut self, dir: &Path) -> Result<()> {
        load_parts(self.parts(), dir)
    }
}

/// Builds the learner of `algo`.
pub fn build(
    algo: Algo,
    cfg: &AgentConfig,
    obs_dim: usize,
    act_dim: usize,
    device: &Device,
) -> Box<dyn Learner + Send> {
    match algo {
        Algo::Rpbbac | Algo::Bac => Box::new(rpbbac::Rpbbac::new(
            cfg,
            obs_dim,
            act_dim,
            algo == Algo::Rpbbac,
            device,
        )),
        Algo::Sac | Algo::SacStar | Algo::SacIcm => {
            Box::new(sac::Sac::new(cfg, obs_dim, act_dim, algo, device))
        }
    }
}

/// Each critic member's `Q(s, a)` at the `n` row-major pairs `(states, actions)`, on the
/// plain device: `[members][n]` (what [`Learner::q_values`] returns).
pub fn ensemble_q_values(
    critic: &models::EnsembleMlp,
    states: &[f32],
    actions: &[f32],
    n: usize,
    plain: &Device,
) -> PerMember {
    let (obs_dim, act_dim) = (states.len() / n, actions.len() / n);
    let x = critic_input(
        crate::tensors::matrix(states.to_vec(), n, obs_dim, plain),
        crate::tensors::matrix(actions.to_vec(), n, act_dim, plain),
    );
    per_member(critic.valid().forward_shared(x))
}

/// One observation as a `[1, obs_dim]` batch on `device`.
pub fn single(obs: &[f32], device: &Device) -> Tensor<2> {
    crate::tensors::matrix(obs.to_vec(), 1, obs.len(), device)
}

/// The deterministic action `tanh(μ(s))` of `actor` at one observation (test time).
pub fn greedy_action(actor: &models::GaussianActor, obs: &[f32], plain: &Device) -> Vec<f32> {
    crate::tensors::to_vec(actor.valid().forward(single(obs, plain)).mode())
}

/// Unit-normal noise `[rows, cols]` from the learner's RNG (reparameterised sampling stays a
/// function of the run's seed, whichever backend runs it).
pub fn normal(rng: &mut StdRng, rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    let v: Vec<f32> = (0..rows * cols)
        .map(|_| StandardNormal.sample(rng))
        .collect();
    crate::tensors::matrix(v, rows, cols, device)
}

/// Each of the `n` rows of `states` (row-major) repeated `times` times in a row:
/// `[n·times, dim]`, row `i·times + k` is state `i` (for averaging over sampled actions).
pub fn repeat_rows(states: &[f32], n: usize, times: usize, device: &Device) -> Tensor<2> {
    let dim = states.len() / n;
    let tiled: Vec<f32> = states
        .chunks_exact(dim)
        .flat_map(|s| std::iter::repeat_n(s, times).flatten().copied())
        .collect();
    crate::tensors::matrix(tiled, n * times, dim, device)
}

/// `[obs | act]` rows, the critic input.
pub fn critic_input(obs: Tensor<2>, act: Tensor<2>) -> Tensor<2> {
    Tensor::cat(vec![obs, act], 1)
}

/// Member-major rows `[L·B, d]` as `[L, B, d]`.
pub fn by_member(x: Tensor<2>, members: usize) -> Tensor<3> {
    let [n, d] = x.dims();
    x.reshape([members, n / members, d])
}

/// `[L, n, 1]` as `L` vectors of `n`.
pub fn per_member(q: Tensor<3>) -> PerMember {
    let [l, n, _] = q.dims();
    let v = crate::tensors::to_vec(q);
    (0..l).map(|m| v[m * n..(m + 1) * n].to_vec()).collect()
}

/// Runs one update as two autodiff graphs that share no node, on two threads (burn-autodiff
/// locks each graph on its own): `critic_side` and `actor_side` each on its own long-lived
/// worker ([`SIDE_POOLS`]). `targets` (the target actions a' ~ π(·|s'), from the actor of
/// before this step) is the critic side's input that either side can make: `balance` puts it
/// on the side that has been the shorter one ([`SideBalance`]); the critic side gets it from
/// [`TakeTargets::take`], made there or handed over. All noise is drawn before and every op
/// runs on a one-thread pool wherever it runs, so the numbers do not depend on the schedule.
pub fn two_thread_update<'a, T: Send + 'a, C: Send, A: Send>(
    balance: &mut SideBalance,
    targets: impl FnOnce() -> T + Send + 'a,
    critic_side: impl FnOnce(&mut TakeTargets<'a, T>) -> C + Send,
    actor_side: impl FnOnce() -> A + Send,
) -> (C, A) {
    let on_critic = balance.targets_on_critic;
    let (tx, rx) = std::sync::mpsc::channel();
    let (mut source, mut make) = if on_critic {
        (Source::Here(Box::new(targets)), None)
    } else {
        (Source::Sent(rx), Some(targets))
    };
    let ((critic, critic_busy, made_critic), (actor, actor_busy, made_actor)) =
        SIDE_POOLS.with(|[critic_pool, actor_pool]| {
            let mut critic = None;
            let actor = critic_pool.in_place_scope(|scope| {
                scope.spawn(|_| {
                    let start = std::time::Instant::now();
                    let mut take = TakeTargets {
                        source: std::mem::replace(&mut source, Source::Taken),
                        waited: Duration::ZERO,
                        made: Duration::ZERO,
                    };
                    let out = critic_side(&mut take);
                    critic = Some((out, start.elapsed().saturating_sub(take.waited), take.made));
                });
                actor_pool.install(|| {
                    let start = std::time::Instant::now();
                    let made = make.take().map(|f| {
                        let t = std::time::Instant::now();
                        // the receiver lives until the critic side ends, so this cannot fail
                        let _ = tx.send(f());
                        t.elapsed()
                    });
                    let out = actor_side();
                    (out, start.elapsed(), made.unwrap_or_default())
                })
            });
            (critic.expect("the critic side ran to its end"), actor)
        });
    balance.record(critic_busy, actor_busy, made_critic + made_actor);
    (critic, actor)
}

/// Which of [`two_thread_update`]'s sides makes the target actions: the one that has been
/// shorter, by exponential averages of both sides' busy time and of the targets' own. Speed
/// only: they are the same numbers on either side. Measured (issue 29, 2026-12-24, 2-core
/// Zen 3, `sac_update`): on the critic side ×1.17 at 2×64, where the actor side's many
/// small elementwise ops make it the longer one, and ×0.88 at 2×256, where it is not.
#[derive(Clone, Debug, Default)]
pub struct SideBalance {
    /// where the next update makes them (the actor side to begin with)
    targets_on_critic: bool,
    /// actor side minus critic side, seconds
    lead: Option<f64>,
    /// the targets' own time, seconds
    targets: Option<f64>,
    /// `Some(side)`: always there (tests)
    fixed: Option<bool>,
}

impl SideBalance {
    /// The weight of the newest update in the averages.
    const RATE: f64 = 0.1;

    /// Always on the critic side (`true`) or always on the actor side.
    pub fn fixed(targets_on_critic: bool) -> Self {
        Self {
            targets_on_critic,
            fixed: Some(targets_on_critic),
            ..Self::default()
        }
    }

    fn record(&mut self, critic: Duration, actor: Duration, targets: Duration) {
        if let Some(side) = self.fixed {
            self.targets_on_critic = side;
            return;
        }
        let avg = |old: Option<f64>, new: f64| old.map_or(new, |o| o + Self::RATE * (new - o));
        let t = targets.as_secs_f64();
        // the lead as it would be with the targets on the actor side
        let shift = if self.targets_on_critic { 2.0 * t } else { 0.0 };
        let mut lead = actor.as_secs_f64() - critic.as_secs_f64() + shift;
        if let (Some(old), Some(old_t)) = (self.lead, self.targets) {
            // one update descheduled by the machine moves the average by little
            let bound = 4.0 * old_t.max(t);
            lead = lead.clamp(old - bound, old + bound);
        }
        let (lead, t) = (avg(self.lead, lead), avg(self.targets, t));
        (self.lead, self.targets) = (Some(lead), Some(t));
        // moving them shortens the longer side by t and lengthens the other by t: worth it
        // where the actor side leads by more than t; a quarter of t either way keeps a
        // near tie from flipping each update
        let margin = if self.targets_on_critic { 0.75 } else { 1.25 };
        self.targets_on_critic = lead > margin * t;
    }
}

enum Source<'a, T> {
    Sent(std::sync::mpsc::Receiver<T>),
    Here(Box<dyn FnOnce() -> T + Send + 'a>),
    Taken,
}

/// The critic side's way to the target actions of [`two_thread_update`].
pub struct TakeTargets<'a, T> {
    source: Source<'a, T>,
    waited: Duration,
    made: Duration,
}

impl<T> TakeTargets<'_, T> {
    /// The target actions: made here, or waited for from the actor side.
    ///
    /// # Panics
    /// When called twice.
    pub fn take(&mut self) -> T {
        let start = std::time::Instant::now();
        match std::mem::replace(&mut self.source, Source::Taken) {
            Source::Sent(rx) => {
                let t = rx.recv().expect("the actor side sends the target actions");
                self.waited = start.elapsed();
                t
            }
            Source::Here(make) => {
                let t = make();
                self.made = start.elapsed();
                t
            }
            Source::Taken => panic!("the target actions are taken once"),
        }
    }
}

thread_local! {
    /// The two workers of [`two_thread_update`]: one-thread rayon pools, made once per calling
    /// thread (so seeds trained side by side keep their own). A thread spawned per update cost
    /// ~40 µs on a quiet machine and 162 µs beside a build (issue 29), and started with a cold
    /// allocator heap and gemm scratch. Being one-thread pools, they also keep burn-flex's
    /// op-level rayon (products above 192³) on the side's own thread: both cores are already
    /// busy, and splitting an op over the global pool injected it cold and left that pool's
    /// idle workers spinning against the two sides.
    static SIDE_POOLS: [rayon::ThreadPool; 2] = ["critic", "actor"].map(|side| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .thread_name(move |_| format!("{side}-update"))
            .build()
            .expect("spawning an update worker thread")
    });
}

/// Adam as configured.
pub fn adam(cfg: &AgentConfig) -> burn::optim::ModuleOptimizer {
    models::adam(cfg.adam_eps)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::tensors::matrix;
    use rand::SeedableRng;

    pub(crate) fn tiny(hidden: Vec<usize>, ensemble: usize) -> AgentConfig {
        AgentConfig {
            hidden,
            ensemble,
            batch_size: 64,
            ..AgentConfig::table_a6()
        }
    }

    const HAND_OBS: [f32; 6] = [0.1, -0.3, 0.5, 0.2, -0.4, 0.0];
    const HAND_ACT: [f32; 3] = [0.5, -0.2, 0.9];
    const HAND_REWARD: [f32; 3] = [1.0, 0.0, -0.5];
    const HAND_NOT_DONE: [f32; 3] = [1.0, 1.0, 0.0];
    const HAND_NEXT: [f32; 6] = [0.2, -0.2, 0.4, 0.3, -0.4, 0.1];

    /// Three transitions in 2-D with a 1-D action, the last one terminal.
    pub(crate) fn hand_batch(d: &Device) -> Batch {
        Batch {
            obs: matrix(HAND_OBS.to_vec(), 3, 2, d),
            act: matrix(HAND_ACT.to_vec(), 3, 1, d),
            reward: matrix(HAND_REWARD.to_vec(), 3, 1, d),
            not_done: matrix(HAND_NOT_DONE.to_vec(), 3, 1, d),
            next_obs: matrix(HAND_NEXT.to_vec(), 3, 2, d),
        }
    }

    /// A replay buffer holding [`hand_batch`]'s transitions.
    pub(crate) fn hand_replay() -> ReplayBuffer {
        let mut r = ReplayBuffer::new(3, 2, 1);
        for i in 0..3 {
            r.push(
                &HAND_OBS[2 * i..2 * i + 2],
                &HAND_ACT[i..i + 1],
                HAND_REWARD[i] as f64,
                &HAND_NEXT[2 * i..2 * i + 2],
                HAND_NOT_DONE[i] == 0.0,
            );
        }
        r
    }

    /// The target actions made on the critic side, on the actor side or wherever the balance
    /// puts them give the same updates to the bit, for SAC and RP-BBAC: the placement is speed
    /// only. A side that read the actor after its step, or noise drawn inside a side, fails this.
    #[test]
    fn target_actions_on_either_side_give_the_same_numbers() {
        let d = Device::flex().autodiff();
        let cfg = tiny(vec![16, 16], 3);
        let run = |algo: Algo, balance: SideBalance| {
            d.seed(11);
            let mut rng = StdRng::seed_from_u64(5);
            let replay = hand_replay();
            let stats: Vec<u64> = match algo {
                Algo::Sac => {
                    let mut a = sac::Sac::new(&cfg, 2, 1, algo, &d);
                    a.balance = balance;
                    updates(&mut a, &replay, &mut rng, &d)
                }
                _ => {
                    let mut a = rpbbac::Rpbbac::new(&cfg, 2, 1, true, &d);
                    a.balance = balance;
                    updates(&mut a, &replay, &mut rng, &d)
                }
            };
            stats
        };
        fn updates(
            a: &mut dyn Learner,
            replay: &ReplayBuffer,
            rng: &mut StdRng,
            d: &Device,
        ) -> Vec<u64> {
            let mut out = vec![];
            for _ in 0..6 {
                let b = replay.sample(3, rng, d);
                let s = a.update(&b, replay, rng);
                out.extend([s.critic_loss, s.actor_loss, s.q_mean].map(f64::to_bits));
            }
            let q = a.q_values(&HAND_OBS, &HAND_ACT, 3);
            out.extend(q.iter().flatten().map(|v| (*v as f64).to_bits()));
            out
        }
        for algo in [Algo::Sac, Algo::Rpbbac] {
            let critic = run(algo, SideBalance::fixed(true));
            let actor = run(algo, SideBalance::fixed(false));
            assert_eq!(critic, actor, "{algo:?}: critic side vs actor side");
            assert_eq!(
                critic,
                run(algo, SideBalance::default()),
                "{algo:?}: balanced"
            );
        }
    }

    /// Every learner learns a one-step bandit with reward −(a − 0.5)²: the greedy action of the
    /// test-time policy moves to 0.5 (a sign or wiring error in any critic or actor loss fails this).
    #[test]
    fn every_learner_solves_a_one_step_bandit() {
        let d = Device::flex().autodiff();
        for algo in [
            Algo::Sac,
            Algo::SacStar,
            Algo::SacIcm,
            Algo::Rpbbac,
            Algo::Bac,
        ] {
            d.seed(7);
            let mut cfg = AgentConfig {
                lr: 3e-3,
                init_alpha: 0.05,
                prior_scale: 1.0,
                reg_weight: 1e-3,
                ..tiny(vec![32, 32], 4)
            };
            // curiosity pays for novel (s, a): keep it small next to the bandit's reward
            cfg.icm.eta = 0.01;
            let mut agent = build(algo, &cfg, 1, 1, &d);
            let mut rng = StdRng::seed_from_u64(3);
            let mut replay = ReplayBuffer::new(10_000, 1, 1);
            for i in 0..2000 {
                let a = -1.0 + 2.0 * (i as f32 + 0.5) / 2000.0;
                replay.push(&[0.0], &[a], -((a - 0.5) as f64).powi(2), &[0.0], true);
            }
            for _ in 0..400 {
                let b = replay.sample(64, &mut rng, &d);
                let s = agent.update(&b, &replay, &mut rng);
                assert!(s.critic_loss.is_finite(), "{algo:?}: loss {s:?}");
            }
            let a = agent.act_greedy(&[0.0])[0];
            assert!(
                (a - 0.5).abs() < 0.15,
                "{algo:?}: greedy action {a}, want 0.5"
            );
        }
    }
}
