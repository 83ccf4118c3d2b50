//! Stage 1 of APES: variational behavioural cloning with DAgger (thesis algorithms 4–5,
//! eq. 4.6 / B.6, table B.3). One policy `π = πH πL` imitates the expert, and every prior is
//! distilled from it at once, with no gradient from any prior into π (lines 9170–9172,
//! 9217–9221), so all priors learn from the same π and the same data.
//!
//! The loss per step, averaged over the real steps of a batch of whole episodes:
//! - `−log Σ_z πH(z|x_k) πL(a_e|s_t, z)`: the negative log-likelihood of the expert's label
//!   under the latent-marginalised policy, weighted by `βae = 1`. Eq. B.6 writes this term as
//!   `β_ae D̃(π ‖ πe)`, a KL to the expert estimated on expert samples; without importance
//!   weights (which B.2.2 drops for BC) and with the expert's density unknown (it samples
//!   uniformly inside an interval) that KL cannot be evaluated as written, and its
//!   π-dependent part on expert samples is exactly this cross-entropy.
//! - `β_zu KL(πH(·|x_k) ‖ U_z)` in closed form over the 10 latents, and
//!   `β_au Σ_z πH(z|x_k) KL(πL(·|s_t, z) ‖ U_a)`, each latent's KL to the uniform on the action
//!   box by one reparameterised sample (`log πL(a_z|s, z) + log vol`).
//! - Per latent-level prior (S, H<n>, APES): `β0 KL(sg πH(·|x_k) ‖ πH0(·|IGF(x_{t−20:t})))` in
//!   closed form; the APES prior samples its straight-through mask per row and pays
//!   `α_m ‖m‖₁` (eq. 4.5, the mask's sum, per step).
//! - Per action-level prior (KL-a, flat): `β0 KL(sg π(·|x) ‖ π0(·|x))` by Monte Carlo, one
//!   sample per latent weighted by πH exactly, with exact mixture densities; only
//!   `−log π0(a_z|x)` carries gradient (into π0).
use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use models::{ActionBox, Categorical};
use rand::{rngs::StdRng, Rng};
use serde::{Deserialize, Serialize};

use super::episodes::EpisodeBatch;
use super::model::{masked_mean, HierPolicy, LatentView, ModelConfig, Prior, PriorKind};
use crate::bbac::normal;
use crate::tensors::{matrix, scalar};

/// Table B.3's hyperparameters and the collection schedule (`[bc]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BcHyper {
    /// Episodes collected in the source task (B.3: 4e3 expert trajectories).
    pub episodes: usize,
    /// Adam learning rate of π and every prior (3e-4).
    pub lr: f64,
    /// Adam epsilon (PyTorch's and optax's 1e-8).
    pub adam_eps: f32,
    /// Weight of `KL(πH ‖ U_z)` (1e-3).
    pub beta_zu: f64,
    /// Weight of `E_πH KL(πL ‖ U_a)` (1e-2).
    pub beta_au: f64,
    /// Weight of every prior's distillation KL (1: with π0 → π stopped it only scales π0's
    /// own loss).
    pub beta0: f64,
    /// Weight of the expert term (1).
    pub beta_ae: f64,
    /// Weight `α_m` of the learned mask's ‖m‖₁ (1e-1).
    pub alpha_m: f64,
    /// Probability that the learner's action is executed (1e-1); the expert's label is
    /// always stored.
    pub dagger_rate: f64,
    /// Episodes per minibatch (128).
    pub batch_episodes: usize,
    /// Gradient updates per collected episode. "One epoch" (B.3.3: in expectation once over
    /// each sample) is `1 / batch_episodes` = 0.0078125, ~31 updates for 4e3 episodes.
    pub updates_per_episode: f64,
    /// Episodes collected before the first update.
    pub warmup_episodes: usize,
}

/// The priors BC trains, by name (`s`, `h1`, `h10`, `h20`, `apes`, `h1_kl_a`, `h1_flat`).
#[derive(Module, Debug)]
pub struct BcNets {
    /// The imitating policy π.
    pub pi: HierPolicy,
    /// Every prior, in the order of the config's `priors`.
    pub priors: Vec<Prior>,
}

/// The terms of one BC loss evaluation (per-step means over the batch's real steps).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct BcTerms {
    /// `−log π(a_e | x)`.
    pub nll: f64,
    /// `KL(πH ‖ U_z)`.
    pub kl_zu: f64,
    /// `E_πH KL(πL ‖ U_a)`.
    pub kl_au: f64,
    /// Each prior's KL from π (at z for latent priors, at a for KL-a and flat).
    pub kl_prior: Vec<f64>,
    /// Each prior's mask density `ρ(m)` (the sampled mask for APES during training).
    pub rho: Vec<f64>,
    /// The whole loss.
    pub total: f64,
}

/// Uniform noise in `(0, 1)` `[rows, cols]` from the run's RNG.
pub fn uniform(rng: &mut StdRng, rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    let v: Vec<f32> = (0..rows * cols)
        .map(|_| rng.random_range(1e-6f32..1.0 - 1e-6))
        .collect();
    matrix(v, rows, cols, device)
}

/// The BC loss on a batch whose inputs are `[high, low, prior]`. With `train`, learned masks
/// are sampled (straight-through); without, every mask is the frozen one.
pub fn bc_loss(
    nets: &BcNets,
    kinds: &[PriorKind],
    batch: &EpisodeBatch,
    h: &BcHyper,
    bx: &ActionBox,
    rng: &mut StdRng,
    train: bool,
) -> (Tensor<1>, BcTerms) {
    let device = batch.act.device();
    let x_high = batch.steps(batch.inputs[0].clone(), false);
    let s = batch.steps(batch.inputs[1].clone(), false);
    let x_prior = batch.steps(batch.inputs[2].clone(), false);
    let label = batch.label.clone().expect("BC batches carry expert labels");
    let valid = batch.valid_column(&device);
    let count: f32 = batch.valid.iter().sum();
    let mean = |x: Tensor<2>| masked_mean(x, &valid, count);
    let [n, a_dim] = label.dims();

    // π: the expert's likelihood and the two uniform-prior KLs
    let view = nets.pi.view(x_high, s.clone());
    let k = view.k();
    let nll = mean(view.log_prob_pre_tanh(bx.pre_tanh(label), bx).neg());
    let kl_zu = mean(view.high.kl_uniform());
    let eps = normal(rng, n * k, a_dim, &device);
    let samples = view.sample(eps, bx);
    let p = view.high.probs();
    let kl_au = mean((p.clone() * samples.log_low.clone().add_scalar(bx.log_volume())).sum_dim(1));
    let mut total = nll.clone().mul_scalar(h.beta_ae)
        + kl_zu.clone().mul_scalar(h.beta_zu)
        + kl_au.clone().mul_scalar(h.beta_au);

    // the priors, on π with its gradient stopped
    let sg = LatentView {
        high: Categorical {
            log_probs: view.high.log_probs.clone().detach(),
        },
        low: models::TanhGaussian {
            mean: view.low.mean.clone().detach(),
            log_std: view.low.log_std.clone().detach(),
        },
    };
    let p_sg = p.detach();
    let u_sg = samples.u.clone().detach();
    let log_pi_samples = sg.log_prob_pre_tanh(u_sg.clone(), bx); // [N, K]: log π(a_z | x)
    let mut terms = BcTerms::default();
    for (prior, kind) in nets.priors.iter().zip(kinds) {
        let noise =
            (train && prior.learned.is_some()).then(|| uniform(rng, n, x_prior.dims()[1], &device));
        let (gated, m) = prior.gate(x_prior.clone(), noise);
        let (kl, loss) = match kind {
            PriorKind::Fixed(_) | PriorKind::Learned => {
                let q = prior.high_dist(gated).expect("latent prior");
                let kl = mean(sg.high.kl(&q));
                (kl.clone(), kl)
            }
            PriorKind::KlA(_) | PriorKind::Flat(_) => {
                let log_prior = prior.log_prob_actions(gated, s.clone(), u_sg.clone(), bx);
                let weighted = |x: Tensor<2>| mean((p_sg.clone() * x).sum_dim(1));
                let kl = weighted(log_pi_samples.clone() - log_prior.clone()).detach();
                (kl, weighted(log_prior.neg()))
            }
        };
        total = total + loss.mul_scalar(h.beta0);
        if *kind == PriorKind::Learned {
            let l1 = m.clone().sum_dim(1).mean();
            total = total + l1.mul_scalar(h.alpha_m);
        }
        terms.kl_prior.push(scalar(kl.inner()));
        terms.rho.push(scalar(m.inner().mean()));
    }
    terms.nll = scalar(nll.inner());
    terms.kl_zu = scalar(kl_zu.inner());
    terms.kl_au = scalar(kl_au.inner());
    terms.total = scalar(total.clone().inner());
    (total, terms)
}

/// One Adam step of π and every prior on [`bc_loss`].
pub fn bc_step(
    nets: &mut BcNets,
    optimizer: &mut ModuleOptimizer,
    kinds: &[PriorKind],
    batch: &EpisodeBatch,
    h: &BcHyper,
    bx: &ActionBox,
    rng: &mut StdRng,
) -> BcTerms {
    let (loss, terms) = bc_loss(nets, kinds, batch, h, bx, rng, true);
    let grads = GradientsParams::from_grads(loss.backward(), &*nets);
    *nets = optimizer.step(h.lr, nets.clone(), grads);
    terms
}

/// Fresh BC networks for `names` (each a [`PriorKind`] name).
pub fn bc_nets(
    names: &[String],
    cfg: &ModelConfig,
    act_dim: usize,
    device: &Device,
) -> Result<(BcNets, Vec<PriorKind>), String> {
    let kinds: Vec<PriorKind> = names
        .iter()
        .map(|n| PriorKind::parse(n))
        .collect::<Result<_, _>>()?;
    let nets = BcNets {
        pi: HierPolicy::new(cfg, act_dim, device),
        priors: kinds
            .iter()
            .map(|&k| Prior::new(k, cfg, act_dim, device))
            .collect(),
    };
    crate::bbac::params::force_init(&nets);
    Ok((nets, kinds))
}
