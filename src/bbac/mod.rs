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
pub mod params;
pub mod replay;
pub mod rpbbac;
pub mod sac;

use std::path::Path;

use anyhow::Result;
use burn::module::{Module, Param};
use burn::prelude::*;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

pub use replay::{Batch, ReplayBuffer};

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
            icm: icm::IcmConfig::default(),
        }
    }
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

/// The interface the training loop drives; every algorithm of this module implements it.
pub trait Learner {
    /// Called at every episode start; returns the ensemble member that drives the episode
    /// (posterior sampling, algorithm 1 line 5) or `None` for single-policy learners.
    fn begin_episode(&mut self, rng: &mut StdRng) -> Option<usize>;
    /// An exploration action (from the episode's member or the stochastic policy).
    fn explore(&self, obs: &[f32], rng: &mut StdRng) -> Vec<f32>;
    /// The deterministic action of the policy evaluated at test time (θ† for RP-BBAC).
    fn act_greedy(&self, obs: &[f32]) -> Vec<f32>;
    /// One gradient update on a minibatch.
    fn update(&mut self, batch: &Batch, rng: &mut StdRng) -> UpdateStats;
    /// Each critic's `E_a[Q(s, a)]` at `states` (`[n, obs_dim]` row-major), with `samples`
    /// actions per state from the policy that acts on that critic: `[members][n]`.
    fn value_maps(
        &self,
        states: &[f32],
        n: usize,
        samples: usize,
        rng: &mut StdRng,
    ) -> Vec<Vec<f32>>;
    /// Each critic's `Q(s, a)` at given pairs: `[members][n]` (ensemble disagreement).
    fn q_values(&self, states: &[f32], actions: &[f32], n: usize) -> Vec<Vec<f32>>;
    /// Writes every module and optimizer state into `dir`.
    fn save(&self, dir: &Path) -> Result<()>;
    /// Restores what [`Learner::save`] wrote.
    fn load(&mut self, dir: &Path) -> Result<()>;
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

/// SAC's automatic temperature: `α = exp(log α)`, trained so the policy's entropy tracks a
/// target (Haarnoja et al. 2018, eq. 18).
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
        crate::tensors::scalar(self.log_alpha.val().inner().exp())
    }
    /// `−log α · (log π + H̄)`, averaged; `log_prob` enters as a constant.
    pub fn loss(&self, log_prob: Tensor<2>, target_entropy: f64) -> Tensor<1> {
        let gap = log_prob.inner().add_scalar(target_entropy).mean();
        -(self.log_alpha.val() * gap)
    }
}

/// One step of an entropy-regularised policy and its temperature: SAC's actor update, and
/// RP-BBAC's behavioural policy (eq. 3.26), `mean[α log π(a|s) − Q(s, a)]` with a ~ π(·|s)
/// drawn with noise `eps`, `q(obs, a)` a `no_grad` critic value `[B, 1]`, and SAC's
/// automatic temperature. Returns the policy loss.
#[allow(clippy::too_many_arguments)]
pub fn soft_policy_step(
    policy: &mut models::GaussianActor,
    opt_policy: &mut burn::optim::ModuleOptimizer,
    temperature: &mut Temperature,
    opt_temperature: &mut burn::optim::ModuleOptimizer,
    cfg: &AgentConfig,
    obs: Tensor<2>,
    eps: Tensor<2>,
    q: impl FnOnce(Tensor<2>, Tensor<2>) -> Tensor<2>,
) -> f64 {
    let act_dim = eps.dims()[1];
    let alpha = temperature.alpha();
    let (a, logp) = policy.forward(obs.clone()).rsample(eps);
    let loss = (logp.clone().mul_scalar(alpha) - q(obs, a)).mean();
    let temperature_loss = temperature.loss(logp, cfg.target_entropy(act_dim));
    let value = crate::tensors::scalar(loss.clone().inner());
    let mut grads = (loss + temperature_loss).backward();
    let g = burn::optim::GradientsParams::from_module(&mut grads, &*policy);
    *policy = opt_policy.step(cfg.lr, policy.clone(), g);
    let g = burn::optim::GradientsParams::from_module(&mut grads, &*temperature);
    *temperature = opt_temperature.step(cfg.lr, temperature.clone(), g);
    value
}

/// Each critic member's `Q(s, a)` at the `n` row-major pairs `(states, actions)`, on the
/// plain device: `[members][n]` (what [`Learner::q_values`] returns).
pub fn ensemble_q_values(
    critic: &models::EnsembleMlp,
    states: &[f32],
    actions: &[f32],
    n: usize,
    plain: &Device,
) -> Vec<Vec<f32>> {
    let (obs_dim, act_dim) = (states.len() / n, actions.len() / n);
    let x = critic_input(
        crate::tensors::matrix(states.to_vec(), n, obs_dim, plain),
        crate::tensors::matrix(actions.to_vec(), n, act_dim, plain),
    );
    per_member(critic.valid().forward_shared(x))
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
pub fn per_member(q: Tensor<3>) -> Vec<Vec<f32>> {
    let [l, n, _] = q.dims();
    let v = crate::tensors::to_vec(q);
    (0..l).map(|m| v[m * n..(m + 1) * n].to_vec()).collect()
}

/// Saves a module as `dir/name.bpk`.
pub fn save_module<M: Module>(m: &M, dir: &Path, name: &str) -> Result<()> {
    m.clone()
        .save_file(dir.join(format!("{name}.bpk")))
        .map_err(|e| anyhow::anyhow!("cannot save {name}: {e:?}"))
}

/// Loads `dir/name.bpk` into a module of the same structure.
pub fn load_module<M: Module>(m: M, dir: &Path, name: &str) -> Result<M> {
    let p = dir.join(format!("{name}.bpk"));
    m.try_load_file(&p)
        .map_err(|e| anyhow::anyhow!("cannot load {}: {e:?}", p.display()))
}

/// Saves an optimizer's state as `dir/name.bpk`.
pub fn save_optim(o: &burn::optim::ModuleOptimizer, dir: &Path, name: &str) -> Result<()> {
    o.save(dir.join(format!("{name}.bpk")))
        .map_err(|e| anyhow::anyhow!("cannot save optimizer {name}: {e:?}"))
}

/// Loads an optimizer's state from `dir/name.bpk`.
pub fn load_optim(
    o: burn::optim::ModuleOptimizer,
    dir: &Path,
    name: &str,
) -> Result<burn::optim::ModuleOptimizer> {
    let p = dir.join(format!("{name}.bpk"));
    o.load(&p)
        .map_err(|e| anyhow::anyhow!("cannot load {}: {e:?}", p.display()))
}

/// Adam as configured.
pub fn adam(cfg: &AgentConfig) -> burn::optim::ModuleOptimizer {
    burn::optim::AdamConfig::new()
        .with_epsilon(cfg.adam_eps)
        .init()
}
