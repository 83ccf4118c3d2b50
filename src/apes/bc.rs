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
//!   π-dependent part on expert samples is exactly this cross-entropy. Labels on the box's
//!   face are pulled inside by `label_margin` before `atanh` ([`BcHyper::label_margin`]).
//! - `β_zu KL(πH(·|x_k) ‖ U_z)` in closed form over the 10 latents, and
//!   `β_au Σ_z πH(z|x_k) KL(πL(·|s_t, z) ‖ U_a)`, each latent's KL to the uniform on the action
//!   box by one reparameterised sample (`log πL(a_z|s, z) + log vol`).
//! - Per latent-level prior (S, H<n>, APES): `β0 KL(sg πH(·|x_k) ‖ πH0(·|IGF(x_{t−20:t})))` in
//!   closed form; the APES prior samples its straight-through mask per row and pays
//!   `α_m ‖m‖₁` (eq. 4.5, the mask's sum) once per episode, as eq. 4.4 / 4.6 put it outside
//!   the sum over t: against per-step means that is `α_m ‖m‖₁ / L̄`, with `L̄` the mean
//!   episode length of the data ([`MaskPenalty`]).
//! - Per action-level prior (KL-a, flat): `β0 KL(sg π(·|x) ‖ π0(·|x))` by Monte Carlo, one
//!   sample per latent weighted by πH exactly, with exact mixture densities; only
//!   `−log π0(a_z|x)` carries gradient (into π0).
use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use models::{logsumexp, ActionBox, Categorical};
use rand::{rngs::StdRng, Rng};
use serde::{Deserialize, Serialize};

use super::episodes::EpisodeBatch;
use super::model::{
    censored_per_latent_log_prob, masked_mean, HierPolicy, LatentView, ModelConfig, Prior,
    PriorKind, ON_FACE,
};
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
    /// Labels are clipped to `±(1 − label_margin)` of the box before `atanh` (not in the
    /// thesis). At the floor 1e-6 an expert action clamped to the box's face becomes a
    /// pre-tanh target of ±7.25, which the tanh-Gaussian can only fit with a huge mean and a
    /// tiny std.
    pub label_margin: f64,
    /// How a label on the box's face enters the likelihood (not in the thesis): as a density
    /// at `atanh(1 − label_margin)`, or censored, as the probability πL puts beyond the face.
    #[serde(default)]
    pub saturated_labels: SaturatedLabels,
    /// How the expert's label enters π's loss: the latent-marginalised likelihood, or eq.
    /// B.5 / B.6's bound, each latent's likelihood weighted by πH (see [`ExpertTerm`]).
    #[serde(default)]
    pub expert_term: ExpertTerm,
    /// How often `α_m ‖m‖₁` is paid: once per episode (eq. 4.4 / 4.6, the default) or at
    /// every step (the form before issue 28, 24× / 35× the thesis' weight).
    pub mask_penalty: MaskPenalty,
    /// Adam learning rate of the learned mask's logits (not in the thesis; see the configs).
    pub mask_lr: f64,
    /// Probability that the learner's action is executed (1e-1); the expert's label is
    /// always stored.
    pub dagger_rate: f64,
    /// What a minibatch holds: `batch_size` time steps, each with its history window
    /// (`steps`), or `batch_size` whole episodes (`episodes`).
    pub batch: BcBatch,
    /// Table B.3's batch size (128), in the unit of `batch`.
    pub batch_size: usize,
    /// Gradient updates per collected episode. "One epoch" (B.3.3: in expectation once over
    /// each sample) is `episode length / batch_size` with step batches (24/128 = 0.1875 on
    /// CorridorMaze, 750 updates for 4e3 episodes) and `1 / batch_size` with episode batches
    /// (0.0078125, ~31 updates).
    pub updates_per_episode: f64,
    /// Episodes collected before the first update.
    pub warmup_episodes: usize,
}

/// Where `α_m ‖m‖₁` enters the loss.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MaskPenalty {
    /// Once per episode (eq. 4.4 / 4.6): `α_m ‖m‖₁ / L̄` beside the per-step means.
    PerEpisode,
    /// At every step: `α_m ‖m‖₁` beside the per-step means.
    PerStep,
}

/// How expert labels on the action box's face (clamped commands) enter π's likelihood.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SaturatedLabels {
    /// As any label: the tanh-Gaussian's density at the pre-tanh target `atanh(1 − margin)`.
    #[default]
    Density,
    /// Censored (Tobit): the clamped command only says the expert's wish lay beyond the face,
    /// so such a dimension contributes `log P(tanh u ≥ 1 − δ)` (δ = 1e-3), a probability ≤ 1,
    /// instead of a density that grows without bound as the std shrinks.
    Censored,
}

/// The expert term of eq. B.6, `β_ae D̃(π ‖ πe)` on expert samples, read two ways.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ExpertTerm {
    /// `−log Σ_z πH(z|x) πL(a_e|s, z)`: the mixture's likelihood, πH free to spread a label
    /// over several latents.
    #[default]
    Marginal,
    /// `−Σ_z πH(z|x) log πL(a_e|s, z)`: eq. B.5's upper bound, its `E_πH` summed exactly
    /// (B.2.2: "explicitly marginalizing over it"); ≥ the marginal's value (Jensen), equal
    /// where πH is one-hot, so it rewards πH for naming the one latent that explains a label.
    Bound,
}

/// The unit of a BC minibatch (B.3 says "entire episodes", table B.3 "batch size 128").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BcBatch {
    /// Time steps drawn uniformly from every stored step, each with its history window.
    Steps,
    /// Whole episodes drawn uniformly.
    Episodes,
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
    /// The fraction of labelled steps with some action entry within 1e-3 of the box's face
    /// (a clamped expert action).
    pub saturated: f64,
    /// The mean `−log π(a_e | x)` over those steps (0 where there are none).
    pub nll_saturated: f64,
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
    let margin = h.label_margin as f32;
    let per_latent = match h.saturated_labels {
        SaturatedLabels::Density => {
            view.per_latent_log_prob(bx.pre_tanh_within(label.clone(), margin), bx)
        }
        SaturatedLabels::Censored => {
            censored_per_latent_log_prob(&view.low, label.clone(), bx, margin, k)
        }
    };
    let p = view.high.probs();
    let nll_rows = logsumexp(per_latent.clone() + view.high.log_probs.clone(), 1).neg();
    let nll = mean(nll_rows.clone());
    let fit = match h.expert_term {
        ExpertTerm::Marginal => nll.clone(),
        // eq. B.5 / B.6's bound: the expert's action scored under each latent, πH-weighted
        ExpertTerm::Bound => mean((p.clone() * per_latent).sum_dim(1).neg()),
    };
    let kl_zu = mean(view.high.kl_uniform());
    let eps = normal(rng, n * k, a_dim, &device);
    let samples = view.sample(eps, bx);
    let kl_au = mean((p.clone() * samples.log_low.clone().add_scalar(bx.log_volume())).sum_dim(1));
    let mut total = fit.mul_scalar(h.beta_ae)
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
            // eq. 4.4 / 4.6: paid once per episode, i.e. 1/L̄ of it beside per-step means
            let per_step = match h.mask_penalty {
                MaskPenalty::PerEpisode => h.alpha_m / batch.episode_len.max(1.0) as f64,
                MaskPenalty::PerStep => h.alpha_m,
            };
            total = total + mean(m.clone().sum_dim(1)).mul_scalar(per_step);
        }
        terms.kl_prior.push(scalar(kl.inner()));
        terms.rho.push(scalar(m.inner().mean()));
    }
    (terms.saturated, terms.nll_saturated) = saturation(bx, label, nll_rows, &batch.valid);
    terms.nll = scalar(nll.inner());
    terms.kl_zu = scalar(kl_zu.inner());
    terms.kl_au = scalar(kl_au.inner());
    terms.total = scalar(total.clone().inner());
    (total, terms)
}

/// The fraction of real steps whose label touches the box's face (within [`ON_FACE`] in unit-box
/// terms) and their mean NLL (issue 28's check of CubeStack's clamped expert actions).
fn saturation(bx: &ActionBox, label: Tensor<2>, nll: Tensor<2>, valid: &[f32]) -> (f64, f64) {
    let a_dim = bx.dim();
    let unit = crate::tensors::to_vec(bx.to_unit(label.inner()));
    let nll = crate::tensors::to_vec(nll.inner());
    let (mut n, mut hit, mut sum) = (0usize, 0usize, 0.0f64);
    for (i, row) in unit
        .chunks(a_dim)
        .enumerate()
        .filter(|(i, _)| valid[*i] > 0.0)
    {
        n += 1;
        if row.iter().any(|y| y.abs() >= 1.0 - ON_FACE) {
            hit += 1;
            sum += nll[i] as f64;
        }
    }
    (hit as f64 / n.max(1) as f64, sum / hit.max(1) as f64)
}

/// The two Adams of BC: the networks' at `lr`, the learned masks' logits at `mask_lr`.
pub struct BcOptimizers {
    /// π and every prior's networks.
    pub nets: ModuleOptimizer,
    /// The learned masks' logits.
    pub mask: ModuleOptimizer,
}

impl BcOptimizers {
    /// Fresh Adams with epsilon `eps`.
    pub fn new(eps: f32) -> Self {
        let adam = || models::adam(eps);
        Self {
            nets: adam(),
            mask: adam(),
        }
    }
}

/// One Adam step of π and every prior on [`bc_loss`]; the mask logits step at `mask_lr`.
pub fn bc_step(
    nets: &mut BcNets,
    opt: &mut BcOptimizers,
    kinds: &[PriorKind],
    batch: &EpisodeBatch,
    h: &BcHyper,
    bx: &ActionBox,
    rng: &mut StdRng,
) -> BcTerms {
    crate::tensors::on_pool_worker(|| {
        let (loss, terms) = bc_loss(nets, kinds, batch, h, bx, rng, true);
        let mut grads = loss.backward();
        // the logits' gradients leave `grads` first, so the networks' Adam never sees them
        let mut mask_grads = GradientsParams::new();
        for mask in nets.priors.iter().filter_map(|p| p.learned.as_ref()) {
            let id = mask.logits.id;
            if let Some(g) = GradientsParams::from_module(&mut grads, mask).remove::<1>(id) {
                mask_grads.register(id, g);
            }
        }
        let net_grads = GradientsParams::from_grads(grads, &*nets);
        *nets = opt.nets.step(h.lr, nets.clone(), net_grads);
        if !mask_grads.is_empty() {
            *nets = opt.mask.step(h.mask_lr, nets.clone(), mask_grads);
        }
        terms
    })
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::apes::episodes::{Episode, EpisodeBuffer};
    use crate::apes::export::tests::tiny_model;
    use crate::apes::inputs::{fixed_mask, FixedMask, InputSpec};
    use crate::apes::model::Inputs;
    use crate::tensors::to_vec;
    use crate::test_util::scaled;
    use burn::module::{ModuleVisitor, Param};
    use burn::tensor::Gradients;
    use rand::SeedableRng;

    /// Weights that differ from each other and from 1, so a term with the wrong weight shows.
    fn hyper() -> BcHyper {
        BcHyper {
            episodes: 0,
            lr: 1e-3,
            adam_eps: 1e-8,
            beta_zu: 0.3,
            beta_au: 0.2,
            beta0: 0.7,
            beta_ae: 1.3,
            alpha_m: 0.4,
            label_margin: 1e-6,
            saturated_labels: SaturatedLabels::Density,
            expert_term: ExpertTerm::Marginal,
            mask_penalty: MaskPenalty::PerEpisode,
            mask_lr: 1e-2,
            dagger_rate: 0.1,
            batch: BcBatch::Episodes,
            batch_size: 2,
            updates_per_episode: 1.0,
            warmup_episodes: 1,
        }
    }

    fn random_episode(len: usize, obs_dim: usize, rng: &mut StdRng) -> Episode {
        let mut v = |n: usize, lo: f32, hi: f32| -> Vec<f32> {
            (0..n).map(|_| rng.random_range(lo..hi)).collect()
        };
        Episode {
            obs: v((len + 1) * obs_dim, -1.0, 1.0),
            act: v(len, -0.9, 1.9),
            label: v(len, -0.9, 1.9),
            reward: vec![0.0; len],
            log_behaviour: vec![0.0; len],
            terminated: false,
        }
    }

    /// Every parameter's gradient, in visiting order (empty where none reached it).
    fn grads_of<M: Module>(m: &M, g: &Gradients) -> Vec<Vec<f32>> {
        struct Collect<'a>(&'a Gradients, Vec<Vec<f32>>);
        impl ModuleVisitor for Collect<'_> {
            fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
                self.1
                    .push(p.val().grad(self.0).map(to_vec).unwrap_or_default());
            }
        }
        let mut c = Collect(g, Vec::new());
        m.visit(&mut c);
        c.1
    }

    fn host(t: Tensor<2>) -> (Vec<f64>, usize) {
        let w = t.dims()[1];
        (to_vec(t).into_iter().map(f64::from).collect(), w)
    }

    /// `log πL(a|s, z)` of one pre-tanh value in the box, by hand.
    fn log_tanh_normal(u: f64, mu: f64, log_std: f64, half: f64) -> f64 {
        let z = (u - mu) / log_std.exp();
        -0.5 * z * z
            - log_std
            - 0.5 * (2.0 * std::f64::consts::PI).ln()
            - (1.0 - u.tanh().powi(2)).ln()
            - half.ln()
    }

    fn softmax(l: &[f64]) -> Vec<f64> {
        let m = l.iter().cloned().fold(f64::MIN, f64::max);
        let e: Vec<f64> = l.iter().map(|x| (x - m).exp()).collect();
        let s: f64 = e.iter().sum();
        e.into_iter().map(|x| x / s).collect()
    }

    /// A seeded autodiff device, the tiny model (edited), the box [−1, 2] and BC's nets for an
    /// H1 and an APES prior.
    fn h1_and_apes(
        seed: u64,
        edit: impl FnOnce(&mut ModelConfig),
    ) -> (Device, ModelConfig, ActionBox, BcNets, Vec<PriorKind>) {
        let d = Device::flex().autodiff();
        d.seed(seed);
        let mut m = tiny_model();
        edit(&mut m);
        let bx = ActionBox::new(vec![-1.0], vec![2.0]);
        let names = ["h1".to_string(), "apes".to_string()];
        let (nets, kinds) = bc_nets(&names, &m, 1, &d).unwrap();
        (d, m, bx, nets, kinds)
    }

    /// Random episodes of `lens` steps (8 observation entries, 1 action) as one batch padded
    /// to 4 steps, read through `m`'s three inputs.
    fn random_batch(m: &ModelConfig, lens: &[usize], rng: &mut StdRng, d: &Device) -> EpisodeBatch {
        let eps: Vec<Episode> = lens.iter().map(|&n| random_episode(n, 8, rng)).collect();
        let refs: Vec<&Episode> = eps.iter().collect();
        let specs = [&m.inputs.high, &m.inputs.low, &m.inputs.prior];
        EpisodeBatch::new(&refs, 4, &specs, 8, 1, d)
    }

    /// `m` with `shift` added to its only parameter of two entries: the output bias of the
    /// two-latent heads of these tests (their hidden layers are wider).
    fn shift_output_bias<M: burn::module::Module>(m: M, shift: [f64; 2]) -> M {
        struct Shift([f64; 2], usize);
        impl burn::module::ModuleMapper for Shift {
            fn map_float<const D: usize>(
                &mut self,
                p: burn::module::Param<burn::Tensor<D>>,
            ) -> burn::module::Param<burn::Tensor<D>> {
                if D != 1 || p.shape().dims::<1>()[0] != 2 {
                    return p;
                }
                self.1 += 1;
                let s = self.0;
                p.map(|t| {
                    let add = burn::Tensor::<1>::from_floats(s, &t.device()).reshape(t.shape());
                    t + add
                })
            }
        }
        let mut shift = Shift(shift, 0);
        let m = m.map(&mut shift);
        assert_eq!(
            shift.1, 1,
            "expected exactly one output bias of two entries"
        );
        m
    }

    /// Two episodes (3 and 2 steps, padded to 4), two latents, the box [−1, 2], an H1 and
    /// an APES prior: every term of the loss and the total equal a computation from the
    /// networks' raw outputs in f64, with the KLs as `KL(π ‖ π0) = Σ p log(p/q)` (π0 in the
    /// second slot: swapping them fails) and the mask paid once per episode (α_m‖m‖₁ / L̄,
    /// L̄ = 2.5; the per-step form is 2.5× as much).
    #[test]
    fn bc_loss_equals_a_hand_computation_term_by_term() {
        let (d, m, bx, mut nets, kinds) = h1_and_apes(3, |m| m.latents = 2);
        // latent distributions far from uniform and from each other, so that KL(π ‖ π0)
        // and KL(π0 ‖ π) differ by far more than the tolerance (near uniform they agree to
        // second order); the output biases make that so whatever the random weights are (the
        // device seed is global, so tests running beside this one change the draws)
        nets.pi.high = shift_output_bias(scaled(nets.pi.high, 4.0), [3.0, -3.0]);
        for p in nets.priors.iter_mut() {
            p.high = p
                .high
                .take()
                .map(|h| shift_output_bias(scaled(h, 4.0), [-1.5, 1.5]));
        }
        let mut rng = StdRng::seed_from_u64(11);
        let batch = random_batch(&m, &[3, 2], &mut rng, &d);
        let h = hyper();
        let mut loss_rng = StdRng::seed_from_u64(5);
        let mut eps_rng = loss_rng.clone();
        let (total, terms) = bc_loss(&nets, &kinds, &batch, &h, &bx, &mut loss_rng, false);

        // the networks' outputs on the step rows
        let rows = |i: usize| batch.steps(batch.inputs[i].clone(), false);
        let (logits, k) = host(nets.pi.high.forward(rows(0)));
        let low = nets.pi.low.all_latents(rows(1));
        let (mu, _) = host(low.mean);
        let (ls, _) = host(low.log_std);
        let (xp, w) = host(rows(2));
        let h1 = fixed_mask(&m.inputs.prior, 1, FixedMask::History(1));
        let gated: Vec<f32> = xp
            .iter()
            .enumerate()
            .map(|(i, x)| (*x as f32) * h1[i % w])
            .collect();
        let q_h1 = host(nets.priors[0].high.as_ref().unwrap().forward(matrix(
            gated,
            xp.len() / w,
            w,
            &d,
        )))
        .0;
        let q_apes = host(nets.priors[1].high.as_ref().unwrap().forward(rows(2))).0;
        let (labels, _) = host(batch.label.clone().unwrap());
        let n = labels.len();
        let eps = to_vec(normal(&mut eps_rng, n * k, 1, &d));

        let (c, half) = (0.5, 1.5);
        let (mut nll, mut kl_zu, mut kl_au, mut kl0, mut kl1) = (0.0, 0.0, 0.0, 0.0, 0.0);
        let mut bound = 0.0;
        let mut kl_rev0 = 0.0;
        let kl =
            |p: &[f64], q: &[f64]| -> f64 { p.iter().zip(q).map(|(p, q)| p * (p / q).ln()).sum() };
        let count: f64 = batch.valid.iter().map(|&v| v as f64).sum();
        for i in (0..n).filter(|&i| batch.valid[i] > 0.0) {
            let p = softmax(&logits[i * k..(i + 1) * k]);
            let u = ((labels[i] - c) / half).atanh();
            let lik: f64 = (0..k)
                .map(|z| p[z] * log_tanh_normal(u, mu[i * k + z], ls[i * k + z], half).exp())
                .sum();
            nll -= lik.ln();
            bound -= (0..k)
                .map(|z| p[z] * log_tanh_normal(u, mu[i * k + z], ls[i * k + z], half))
                .sum::<f64>();
            kl_zu += p.iter().map(|p| p * p.ln()).sum::<f64>() + (k as f64).ln();
            kl_au += (0..k)
                .map(|z| {
                    let j = i * k + z;
                    let uz = mu[j] + ls[j].exp() * eps[j] as f64;
                    p[z] * (log_tanh_normal(uz, mu[j], ls[j], half) + 3f64.ln())
                })
                .sum::<f64>();
            kl0 += kl(&p, &softmax(&q_h1[i * k..(i + 1) * k]));
            kl_rev0 += kl(&softmax(&q_h1[i * k..(i + 1) * k]), &p);
            kl1 += kl(&p, &softmax(&q_apes[i * k..(i + 1) * k]));
        }
        let [nll, bound, kl_zu, kl_au, kl0, kl1, kl_rev0] =
            [nll, bound, kl_zu, kl_au, kl0, kl1, kl_rev0].map(|x| x / count);
        let penalty = h.alpha_m * w as f64 / 2.5;
        let want = h.beta_ae * nll
            + h.beta_zu * kl_zu
            + h.beta_au * kl_au
            + h.beta0 * (kl0 + kl1)
            + penalty;
        let close = |a: f64, b: f64, what: &str| {
            assert!(
                (a - b).abs() <= 1e-4 * (1.0 + b.abs()),
                "{what}: {a} vs {b} by hand"
            )
        };
        close(terms.nll, nll, "nll");
        close(terms.kl_zu, kl_zu, "KL(πH ‖ U)");
        close(terms.kl_au, kl_au, "E KL(πL ‖ U)");
        close(terms.kl_prior[0], kl0, "KL(πH ‖ πH0) H1");
        close(terms.kl_prior[1], kl1, "KL(πH ‖ πH0) APES");
        assert!(
            (kl0 - kl_rev0).abs() > 1e-2 * (1.0 + kl0),
            "KL {kl0} too symmetric to test ({kl_rev0})"
        );
        close(terms.total, want, "total");
        close(scalar(total.inner()), want, "loss tensor");
        assert_eq!(terms.rho, vec![models::density(&h1), 1.0]);

        // eq. B.5's bound in place of the marginal: only the expert term changes, by Jensen
        // upwards, and the reported NLL stays the marginal's
        let hb = BcHyper {
            expert_term: ExpertTerm::Bound,
            ..hyper()
        };
        let mut loss_rng = StdRng::seed_from_u64(5);
        let (total_b, terms_b) = bc_loss(&nets, &kinds, &batch, &hb, &bx, &mut loss_rng, false);
        assert!(bound > nll + 1e-3, "bound {bound} not above the NLL {nll}");
        close(terms_b.nll, nll, "nll under the bound");
        close(
            terms_b.total,
            want + h.beta_ae * (bound - nll),
            "total with the bound",
        );
        close(scalar(total_b.inner()), terms_b.total, "bound loss tensor");
    }

    /// The stop-gradient of lines 9170–9172: scaling every prior's term leaves π's gradient
    /// exactly as it was and scales the priors' own; the APES logits get a gradient through
    /// the straight-through mask (nonzero, and from the penalty alone when β0 = 0).
    #[test]
    fn priors_never_push_pi_and_the_mask_logits_get_a_gradient() {
        let (d, m, bx, nets, kinds) = h1_and_apes(4, |m| m.mask_init_logit = 0.0);
        let mut rng = StdRng::seed_from_u64(2);
        let batch = random_batch(&m, &[4, 3], &mut rng, &d);
        let grads = |beta0: f64| {
            let h = BcHyper { beta0, ..hyper() };
            let (loss, _) = bc_loss(
                &nets,
                &kinds,
                &batch,
                &h,
                &bx,
                &mut StdRng::seed_from_u64(9),
                true,
            );
            let g = loss.backward();
            (
                grads_of(&nets.pi, &g),
                grads_of(&nets.priors[0], &g),
                grads_of(nets.priors[1].learned.as_ref().unwrap(), &g),
            )
        };
        let (pi_a, h1_a, mask_a) = grads(0.7);
        let (pi_b, h1_b, _) = grads(2.1);
        let (_, h1_0, mask_0) = grads(0.0);
        assert!(pi_a.iter().all(|g| !g.is_empty()) && pi_a.iter().flatten().any(|g| *g != 0.0));
        assert_eq!(pi_a, pi_b, "a prior's term moved π");
        for (a, b) in h1_a.iter().flatten().zip(h1_b.iter().flatten()) {
            assert!((b - 3.0 * a).abs() <= 1e-5 * (1.0 + b.abs()), "{a} {b}");
        }
        assert!(h1_0.iter().flatten().all(|g| *g == 0.0));
        // the penalty alone pushes every logit down; the KL's gradient reaches them too
        assert!(mask_0[0].iter().all(|g| *g > 0.0), "{mask_0:?}");
        let moved = mask_a[0]
            .iter()
            .zip(&mask_0[0])
            .filter(|(a, b)| a != b)
            .count();
        assert!(moved > mask_a[0].len() / 2, "{mask_a:?} vs {mask_0:?}");
    }

    /// The action-level KL estimate is exactly 0 when π0 is π: a KL-a prior reading π's
    /// own input through an all-ones mask with π's weights copied in.
    #[test]
    fn action_level_kl_vanishes_when_the_prior_is_pi() {
        let d = Device::flex().autodiff();
        d.seed(6);
        let mut m = tiny_model();
        let shared = InputSpec {
            current: vec![],
            slots: 3,
            slot_obs: vec![[0, 4]],
            slot_action: true,
        };
        m.inputs = Inputs {
            high: shared.clone(),
            low: m.inputs.low.clone(),
            prior: shared,
        };
        let bx = ActionBox::new(vec![-1.0], vec![2.0]);
        let (mut nets, kinds) = bc_nets(&["h3_kl_a".to_string()], &m, 1, &d).unwrap();
        nets.priors[0].high = Some(nets.pi.high.clone());
        nets.priors[0].low = Some(nets.pi.low.clone());
        let mut rng = StdRng::seed_from_u64(8);
        let batch = random_batch(&m, &[4, 2], &mut rng, &d);
        let (_, terms) = bc_loss(&nets, &kinds, &batch, &hyper(), &bx, &mut rng, true);
        assert!(terms.kl_prior[0].abs() < 1e-5, "{}", terms.kl_prior[0]);
        // a prior with its own weights is measurably different
        let (fresh, _) = bc_nets(&["h3_kl_a".to_string()], &m, 1, &d).unwrap();
        let nets = BcNets {
            pi: nets.pi,
            priors: fresh.priors,
        };
        let (_, terms) = bc_loss(&nets, &kinds, &batch, &hyper(), &bx, &mut rng, true);
        assert!(terms.kl_prior[0].abs() > 1e-3, "{}", terms.kl_prior[0]);
    }

    /// Issue 28's mask test: 10 random ±1 inputs and a constant; the expert's action is
    /// 0.8·sign(x_3), πH and the APES prior read the 10 inputs and πL only the constant,
    /// so only x_3 tells the prior which latent π uses. Within a bounded number of steps
    /// at the shipped mask settings (open logits at 0, `mask_lr` 1e-2, the penalty once
    /// per episode) x_3's logit rises above 0, every other one falls below, and the frozen
    /// mask keeps exactly x_3, with every logit decided (|w| > ln 19).
    #[test]
    fn the_learned_mask_keeps_exactly_the_informative_input() {
        let d = Device::flex().autodiff();
        d.seed(7);
        let (obs_dim, len) = (11, 8);
        let spec = |slot_obs| InputSpec {
            current: vec![],
            slots: 1,
            slot_obs,
            slot_action: false,
        };
        let m = ModelConfig {
            latents: 2,
            hidden: vec![32],
            log_std_min: -5.0,
            log_std_max: 2.0,
            mask_temperature: 0.5,
            mask_init_logit: 0.0,
            latent_input_scale: 1.0,
            inputs: Inputs {
                high: spec(vec![[0, 10]]),
                low: spec(vec![[10, 11]]),
                prior: spec(vec![[0, 10]]),
            },
        };
        let bx = ActionBox::new(vec![-1.0], vec![1.0]);
        let (mut nets, kinds) = bc_nets(&["apes".to_string()], &m, 1, &d).unwrap();
        let mut rng = StdRng::seed_from_u64(1);
        let mut buffer = EpisodeBuffer::new(64, len, obs_dim, 1);
        for _ in 0..64 {
            let mut ep = Episode::default();
            for _ in 0..=len {
                for _ in 0..10 {
                    ep.obs.push(if rng.random::<bool>() { 1.0 } else { -1.0 });
                }
                ep.obs.push(1.0);
            }
            for t in 0..len {
                let a = 0.8 * ep.obs[t * obs_dim + 3].signum();
                ep.act.push(a);
                ep.label.push(a);
                ep.reward.push(0.0);
                ep.log_behaviour.push(0.0);
            }
            buffer.push(ep);
        }
        let h = BcHyper {
            lr: 3e-3,
            beta_zu: 1e-3,
            beta_au: 1e-2,
            beta0: 1.0,
            beta_ae: 1.0,
            alpha_m: 0.1,
            batch: BcBatch::Steps,
            batch_size: 64,
            ..hyper()
        };
        let specs = [&m.inputs.high, &m.inputs.low, &m.inputs.prior];
        let mut opt = BcOptimizers::new(1e-8);
        let logits = |nets: &BcNets| to_vec(nets.priors[0].learned.as_ref().unwrap().logits.val());
        for _ in 0..600 {
            let picks = buffer.sample_steps(h.batch_size, &mut rng);
            let batch = EpisodeBatch::of_steps(&picks, buffer.mean_len(), &specs, obs_dim, 1, &d);
            bc_step(&mut nets, &mut opt, &kinds, &batch, &h, &bx, &mut rng);
        }
        let w = logits(&nets);
        assert!(w[3] > 0.0, "x_3's logit {w:?}");
        assert!(
            w.iter().enumerate().all(|(i, &v)| i == 3 || v < 0.0),
            "{w:?}"
        );
        // decided, not drifted: a hard RelaxedBernoulli sample is open with probability
        // σ(w), so |w| > ln 19 means the prior trained behind its frozen mask ≥ 95 % of the
        // time (π's 3e-4 leaves |w| ≈ 0.2 here, the empty-mask defect of issue 28)
        assert!(
            w.iter().all(|v| v.abs() > 19f32.ln()),
            "undecided logits {w:?}"
        );
        nets.priors[0].freeze_mask();
        let mut keep = vec![0.0; 10];
        keep[3] = 1.0;
        assert_eq!(nets.priors[0].mask, keep);
    }
}
