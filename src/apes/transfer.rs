//! Stage 2 of APES: transfer by KL-regularised RL (thesis eq. 4.4, B.7–B.9, table B.4), a
//! SAC-like learner with a Retrace critic and double Q. What each variant trains and what it
//! is regularised towards is table B.2's "Reuse" and "KL level" columns ([`Roles`]).
//!
//! One update on a batch of whole episodes:
//! 1. πL (frozen or trained) is evaluated once for all K latents at every state of the batch,
//!    and one action is drawn per latent, `a_z ~ πL(·|s, z)`.
//! 2. The target critics (double-Q min) value those actions and the taken ones:
//!    `V'(x) = Σ_z πH(z|x) Q'(x, a_z)`, exact in z; Retrace (λ, traces clipped to [0, 1])
//!    turns them into targets with `log π(a_t|x_t)` from the same πL pass ([`super::retrace`]).
//! 3. Both critics regress onto the targets (eq. B.9), masked to real steps.
//! 4. The policy step maximises `Σ_z πH(z|x)[Q(x, a_z) − (action-level KL terms)] −
//!    β0·KL_z(πH ‖ πH0) − βu·KL_z(πH ‖ U)` per step (eq. 4.4 with the bound of eq. 4.3 / B.5):
//!    the latent-level KLs in closed form, the action-level ones by the one-sample-per-latent
//!    estimate with exact mixture densities. `Q` is the online double-Q minimum before this
//!    update's critic step, as in SAC (B.3: "kept constant with the original SAC
//!    implementation"); [`PolicyCritic::Target`] reads the Polyak targets instead, as MPO
//!    does, which saves a critic pass (step 2's serves both) but trains πH against a critic
//!    that is ~94 % its random initialisation after 100 updates at τ = 6e-4.
//! 5. Polyak averaging of the target critics, at a per-update rate that keeps table B.4's
//!    τ per environment step ([`PolyakPer`]).
use burn::module::Module;
use burn::nn::activation::ActivationConfig;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use models::{ActionBox, Categorical, EnsembleMlp, GaussianActor, LatentGaussian, Mlp, MlpConfig};
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

use super::episodes::EpisodeBatch;
use super::inputs::InputSpec;
use super::model::{
    flat_net, high_net, low_net, masked_mean, HierPolicy, LatentView, ModelConfig, Prior, PriorKind,
};
use super::retrace::{retrace_targets, RetraceInputs};
use crate::bbac::normal;
use crate::bbac::params::{force_init, polyak};
use crate::run::Part;
use crate::tensors::{matrix, scalar, to_vec};

/// Table B.4 and what the thesis leaves open (`[rl]` of the transfer configs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RlHyper {
    /// Critic learning rate (Nc=2 sparse 3e-6, Nc=4 semi-sparse 3e-5).
    pub q_lr: f64,
    /// Policy learning rate (3e-4).
    pub pi_lr: f64,
    /// Weight β0 of the KL to the prior, at the variant's level (1e-2 / 1e-1).
    pub beta0: f64,
    /// Weight βu of the KL to the uniform prior (1e-2 / 0).
    pub beta_u: f64,
    /// Polyak rate of the target critics (table B.4's "Q update rate", 6e-4).
    pub polyak: f64,
    /// What `polyak` is a rate per: an environment step (the thesis' one update per step;
    /// with fewer updates each applies `1 − (1 − τ)^(steps per update)`) or an update.
    pub polyak_per: PolyakPer,
    /// Which critics the policy step reads (SAC: the online ones).
    pub policy_critic: PolicyCritic,
    /// Retrace λ (0.99).
    pub retrace_lambda: f64,
    /// Discount γ (not in the thesis).
    pub gamma: f64,
    /// Episodes per minibatch (128).
    pub batch_episodes: usize,
    /// Adam epsilon.
    pub adam_eps: f32,
}

/// The unit of `rl.polyak`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PolyakPer {
    /// Per environment step: the targets' time constant in env steps is the thesis' at any
    /// number of updates per episode.
    EnvStep,
    /// Per gradient update (the form before issue 28).
    Update,
}

impl PolyakPer {
    /// The rate applied at each update when `env_steps_per_update` environment steps pass
    /// between updates.
    pub fn per_update(self, tau: f64, env_steps_per_update: f64) -> f64 {
        match self {
            Self::EnvStep => 1.0 - (1.0 - tau).powf(env_steps_per_update),
            Self::Update => tau,
        }
    }
}

/// The critics the policy step differentiates through.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PolicyCritic {
    /// The online critics before this update's critic step (SAC).
    Online,
    /// The Polyak targets (MPO's form; the form before issue 28).
    Target,
}

/// Who is trained, who is frozen, and where the KL is taken (table B.2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Roles {
    /// APES, APES-H<n>, APES-S: train πH; freeze πH0 and πL; KL at z.
    LatentPrior,
    /// APES-no-prior: train πH; freeze πL; only the KL to the uniform at z.
    NoPrior,
    /// SAC-hier-rec: πH and πL from scratch; KLs to the uniform at z and a.
    HierScratch,
    /// SAC-rec: one flat policy on x_k from scratch; KL to the uniform at a.
    FlatScratch,
    /// APES-H<n>-KL-a and -flat: train new πH and πL; freeze π0; KL at a.
    ActionPrior,
}

impl Roles {
    /// The roles of a variant name: a prior name (`apes`, `s`, `h<n>`, `h<n>_kl_a`,
    /// `h<n>_flat`) or `no_prior`, `sac_hier_rec`, `sac_rec`.
    pub fn of(variant: &str) -> Result<Self, String> {
        Ok(match variant {
            "no_prior" => Self::NoPrior,
            "sac_hier_rec" => Self::HierScratch,
            "sac_rec" => Self::FlatScratch,
            name => match PriorKind::parse(name) {
                Ok(k) if k.action_level() => Self::ActionPrior,
                Ok(_) => Self::LatentPrior,
                Err(_) => {
                    return Err(format!(
                        "variant `{variant}`: expected a prior name (apes, s, h<n>, h<n>_kl_a, h<n>_flat), no_prior, sac_hier_rec or sac_rec"
                    ))
                }
            },
        })
    }
    /// Needs an exported prior (or at least BC's πL).
    pub fn needs_prior(self) -> bool {
        !matches!(self, Self::HierScratch | Self::FlatScratch)
    }

    /// Has a KL to a trained prior (`charts/kl_prior`), not only to the uniform.
    pub fn kl_to_prior(self) -> bool {
        matches!(self, Self::LatentPrior | Self::ActionPrior)
    }
}

/// The trained policy modules of a variant.
#[derive(Module, Debug)]
pub struct PolicyNets {
    /// πH (every hierarchical variant).
    pub high: Option<Mlp>,
    /// πL when trained (SAC-hier-rec, KL-a, flat).
    pub low: Option<LatentGaussian>,
    /// The flat policy (SAC-rec).
    pub flat: Option<GaussianActor>,
}

/// A policy ready to act, on the plain device.
pub enum Actor {
    /// `πH πL`.
    Hier(HierPolicy),
    /// One Gaussian on x_k.
    Flat(GaussianActor),
}

/// What one update measured.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct RlStats {
    /// Double-Q critic loss.
    pub critic_loss: f64,
    /// Policy loss.
    pub policy_loss: f64,
    /// The KL to the prior per step (at the variant's level; NaN without a prior).
    pub kl_prior: f64,
    /// Mean target `Q_ret`.
    pub q_target: f64,
    /// Mean clipped importance weight `min(1, π/b)`.
    pub trace: f64,
}

/// What steps 1–2 of an update read: the batch, the Polyak targets (V' for Retrace), the
/// critics the policy step reads (the targets where `None`) and the masked mean over steps.
#[derive(Clone, Copy)]
struct StepInputs<'a> {
    batch: &'a EpisodeBatch,
    target: &'a EnsembleMlp,
    online: Option<&'a EnsembleMlp>,
    mean: &'a (dyn Fn(Tensor<2>) -> Tensor<1> + Sync),
}

/// `(V'(x) [N1, 1], log π(a_t|x_t) [N, 1], policy loss, KL to the prior)`.
type PolicyTerms = (Tensor<2>, Tensor<2>, Tensor<1>, f64);

/// The transfer learner of one seed.
pub struct TransferLearner {
    /// The variant's roles.
    pub roles: Roles,
    /// Trained policy modules.
    pub policy: PolicyNets,
    /// BC's πL, frozen (latent-prior variants, no-prior), on the plain device.
    pub frozen_low: Option<LatentGaussian>,
    /// The frozen prior, on the plain device.
    pub prior: Option<Prior>,
    /// Two critics on `(x_k, a)`.
    pub critic: EnsembleMlp,
    /// Their Polyak targets, on the plain device.
    pub target: EnsembleMlp,
    /// Adam of the policy.
    pub opt_pi: ModuleOptimizer,
    /// Adam of the critics.
    pub opt_q: ModuleOptimizer,
    /// Hyperparameters.
    pub hyper: RlHyper,
    /// The env's action box.
    pub bx: ActionBox,
    /// πH / critic, πL and prior inputs.
    pub specs: [InputSpec; 3],
    /// The Polyak rate applied per update (`hyper.polyak` through `hyper.polyak_per`).
    pub polyak_rate: f64,
}

fn adam(eps: f32) -> ModuleOptimizer {
    models::adam(eps)
}

/// The double-Q minimum `[rows, 1]` of an ensemble's two members.
fn q_min(net: &EnsembleMlp, x: Tensor<2>) -> Tensor<2> {
    min_of_members(net.forward_shared(x))
}

/// States per critic pass in [`q_min_per_latent`]: its `[2, 10·128, 512]` activations
/// stay a few MiB, which on the 2-core AVX-512 Xeon made the APES update ~10% faster than one
/// pass over the batch's 39 680 rows (measured 1.42 -> 1.55 updates/s).
const LATENT_CRITIC_CHUNK: usize = 128;

/// The double-Q minimum `[N·K, 1]` of every state's `K` actions: state `n` with `a[n·K + z]`.
/// Without autodiff (the value and the frozen-πL policy targets: most of the APES update's
/// products) the chunks run side by side on rayon's pool (issue 29 item 5), each the same ops
/// as alone, concatenated in order: the same bits as one after another.
fn q_min_per_latent(net: &EnsembleMlp, x: Tensor<2>, a: Tensor<2>, k: usize) -> Tensor<2> {
    use rayon::prelude::*;
    let ([n, dx], da) = (x.dims(), a.dims()[1]);
    let part = |s: usize| {
        let e = (s + LATENT_CRITIC_CHUNK).min(n);
        let (xs, as_) = (
            x.clone().slice([s..e, 0..dx]),
            a.clone().slice([s * k..e * k, 0..da]),
        );
        min_of_members(net.forward_shared_repeated(xs, as_, k))
    };
    let starts: Vec<usize> = (0..n).step_by(LATENT_CRITIC_CHUNK).collect();
    // a graph built from two threads would number its nodes in a racy order
    let parts = match x.is_autodiff() || a.is_autodiff() {
        true => starts.into_iter().map(part).collect(),
        false => starts.into_par_iter().map(part).collect(),
    };
    Tensor::cat(parts, 0)
}

fn min_of_members(q: Tensor<3>) -> Tensor<2> {
    let rows = q.dims()[1]; // [2, rows, 1]
    q.min_dim(0).reshape([rows, 1])
}

impl TransferLearner {
    /// A learner for `roles`: fresh trained modules and critics on `device` (autodiff), the
    /// given frozen πL and prior; `env_steps_per_update` sets the Polyak rate per update.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        roles: Roles,
        cfg: &ModelConfig,
        specs: [InputSpec; 3],
        hyper: RlHyper,
        bx: ActionBox,
        frozen_low: Option<LatentGaussian>,
        prior: Option<Prior>,
        env_steps_per_update: f64,
        device: &Device,
    ) -> Self {
        let a = bx.dim();
        let mut mcfg = cfg.clone();
        mcfg.inputs.high = specs[0].clone();
        mcfg.inputs.low = specs[1].clone();
        let wh = specs[0].width(a);
        let policy = PolicyNets {
            high: (roles != Roles::FlatScratch).then(|| high_net(wh, &mcfg, device)),
            low: matches!(roles, Roles::HierScratch | Roles::ActionPrior)
                .then(|| low_net(&mcfg, a, device)),
            flat: (roles == Roles::FlatScratch).then(|| flat_net(wh, &mcfg, a, device)),
        };
        let critic = MlpConfig::new(wh + a, 1)
            .with_hidden(cfg.hidden.clone())
            .with_activation(ActivationConfig::Relu)
            .ensemble(2)
            .init(device);
        force_init(&policy);
        force_init(&critic);
        Self {
            roles,
            policy,
            frozen_low,
            prior,
            target: critic.valid(),
            critic,
            opt_pi: adam(hyper.adam_eps),
            opt_q: adam(hyper.adam_eps),
            polyak_rate: hyper
                .polyak_per
                .per_update(hyper.polyak, env_steps_per_update),
            hyper,
            bx,
            specs,
        }
    }

    /// The current policy on the plain device, to act with.
    pub fn actor(&self) -> Actor {
        match (&self.policy.flat, &self.policy.high) {
            (Some(f), _) => Actor::Flat(f.valid()),
            (None, Some(h)) => Actor::Hier(HierPolicy {
                high: h.valid(),
                low: match (&self.policy.low, &self.frozen_low) {
                    (Some(l), _) => l.valid(),
                    (None, Some(l)) => l.clone(),
                    (None, None) => unreachable!("a hierarchical variant has a πL"),
                },
            }),
            (None, None) => unreachable!("every variant has a policy"),
        }
    }

    /// One update on a batch with inputs `[high, low, prior]` (see the module doc).
    pub fn update(&mut self, batch: &EpisodeBatch, rng: &mut StdRng) -> RlStats {
        crate::tensors::on_pool_worker(|| self.update_here(batch, rng))
    }

    fn update_here(&mut self, batch: &EpisodeBatch, rng: &mut StdRng) -> RlStats {
        let device = batch.act.device();
        let (b, t) = (batch.b, batch.t);
        let n = b * t;
        let x_all = batch.inputs[0].clone();
        let target = self.target.clone();
        let valid = batch.valid_column(&device);
        let count: f32 = batch.valid.iter().sum();
        let mean = |x: Tensor<2>| masked_mean(x, &valid, count);
        let x_steps = batch.steps(x_all.clone(), false);

        // 1. the policy at every state (K samples per state for the hierarchical ones); the
        // policy step reads the critics before this update's critic step. Beside it, on the
        // pool's other thread, the targets' value of the taken steps (no autodiff: the policy
        // graph is built on one thread, as alone, so the bits are those of the serial order).
        let online = match self.hyper.policy_critic {
            PolicyCritic::Online => Some(self.critic.valid()),
            PolicyCritic::Target => None,
        };
        let step = StepInputs {
            batch,
            target: &target,
            online: online.as_ref(),
            mean: &mean,
        };
        let this = &*self;
        let (q_taken, (v_all, log_pi_taken, policy_loss, kl_prior)) = rayon::join(
            || {
                let taken = vec![x_steps.clone().inner(), batch.act.clone().inner()];
                q_min(&target, Tensor::cat(taken, 1))
            },
            || match this.roles {
                Roles::FlatScratch => this.flat_terms(step, rng),
                _ => this.hierarchical_terms(step, rng),
            },
        );

        // 2. Retrace targets
        let q_taken_v = to_vec(q_taken);
        let v_next = to_vec(batch.steps(v_all.inner(), true));
        let log_ratio: Vec<f32> = to_vec(log_pi_taken.inner())
            .iter()
            .zip(&batch.log_behaviour)
            .map(|(p, q)| p - q)
            .collect();
        let y = retrace_targets(
            &RetraceInputs {
                reward: &batch.reward,
                q_taken: &q_taken_v,
                v_next: &v_next,
                log_ratio: &log_ratio,
                lens: &batch.lens,
                terminated: &batch.terminated,
                t,
            },
            self.hyper.gamma as f32,
            self.hyper.retrace_lambda as f32,
        );
        let trace = log_ratio
            .iter()
            .zip(&batch.valid)
            .map(|(r, v)| r.exp().min(1.0) * v)
            .sum::<f32>()
            / count.max(1.0);
        let q_target = y.iter().sum::<f32>() / count.max(1.0);

        // 3. the critics (eq. B.9), both on the same target, beside 4. the policy step: two
        // disjoint graphs (the policy read the critics through `valid()`), each built and
        // differentiated on one thread, so its nodes keep their order: the serial bits
        let y = matrix(y, n, 1, &device);
        let (hyper, valid) = (&self.hyper, &valid);
        let (critic, opt_q) = (&mut self.critic, &mut self.opt_q);
        let (policy, opt_pi) = (&mut self.policy, &mut self.opt_pi);
        let (critic_value, policy_value) = rayon::join(
            || {
                let q = critic.forward_shared(Tensor::cat(vec![x_steps, batch.act.clone()], 1)); // [2, N, 1]
                let err = (q - y.reshape([1, n, 1])).square() * valid.clone().reshape([1, n, 1]);
                let critic_loss = err.sum().div_scalar(count.max(1.0)).mul_scalar(0.5);
                let value = scalar(critic_loss.clone().inner());
                let g = GradientsParams::from_grads(critic_loss.backward(), &*critic);
                *critic = opt_q.step(hyper.q_lr, critic.clone(), g);
                value
            },
            || {
                let value = scalar(policy_loss.clone().inner());
                let g = GradientsParams::from_grads(policy_loss.backward(), &*policy);
                *policy = opt_pi.step(hyper.pi_lr, policy.clone(), g);
                value
            },
        );

        // 5. Polyak
        self.target = polyak(self.target.clone(), &self.critic, self.polyak_rate);
        RlStats {
            critic_loss: critic_value,
            policy_loss: policy_value,
            kl_prior,
            q_target: q_target as f64,
            trace: trace as f64,
        }
    }

    /// Steps 1–2 and the policy loss of SAC-rec, one flat policy on x_k:
    /// `mean[βu(log π(a|x) + log vol) − Q(x, a)]`, a ~ π reparameterised through the critic
    /// `online` (the targets where `None`).
    fn flat_terms(&self, step: StepInputs, rng: &mut StdRng) -> PolicyTerms {
        let StepInputs {
            batch,
            target,
            online,
            mean,
        } = step;
        let device = batch.act.device();
        let n1 = batch.b * (batch.t + 1);
        let bx = &self.bx;
        let x_all = batch.inputs[0].clone();
        let flat = self.policy.flat.as_ref().expect("flat policy");
        let dist = flat.forward(x_all.clone());
        let (a, logp) = dist.rsample_in(normal(rng, n1, bx.dim(), &device), bx);
        let at_steps = models::TanhGaussian {
            mean: batch.steps(dist.mean.clone(), false),
            log_std: batch.steps(dist.log_std.clone(), false),
        };
        let log_pi_taken = at_steps.log_prob_in(batch.act.clone(), bx);
        // the critic's weights are constants here: the gradient reaches π through a
        let q = q_min(
            online.unwrap_or(target),
            Tensor::cat(vec![x_all.clone(), a.clone()], 1),
        );
        let v = match online {
            Some(_) => q_min(target, Tensor::cat(vec![x_all.inner(), a.inner()], 1)),
            None => q.clone().inner(),
        };
        let per = logp
            .add_scalar(bx.log_volume())
            .mul_scalar(self.hyper.beta_u)
            - q;
        let loss = mean(batch.steps(per, false));
        (v, log_pi_taken, loss, f64::NAN)
    }

    /// Steps 1–2 and the policy loss of the hierarchical variants: `(V'(x) [N1, 1],
    /// log π(a_t|x_t) [N, 1], policy loss, KL to the prior)`; the policy reads `online`
    /// (the targets where `None`).
    fn hierarchical_terms(&self, step: StepInputs, rng: &mut StdRng) -> PolicyTerms {
        let StepInputs {
            batch,
            target,
            online,
            mean,
        } = step;
        let device = batch.act.device();
        let (b, t) = (batch.b, batch.t);
        let n1 = b * (t + 1);
        let bx = &self.bx;
        let a_dim = bx.dim();
        let h = &self.hyper;
        let x_all = batch.inputs[0].clone();
        let s_all = batch.inputs[1].clone();
        let high = self.policy.high.as_ref().expect("πH");
        let low = match (&self.policy.low, &self.frozen_low) {
            (Some(l), _) => l.all_latents_distinct(s_all.clone()),
            (None, Some(l)) => l.all_latents_distinct(s_all.clone().inner()),
            (None, None) => unreachable!("a hierarchical variant has a πL"),
        };
        let view = LatentView {
            high: Categorical::from_logits(high.forward(x_all.clone())),
            low,
        };
        let k = view.k();
        let samples = view.sample(normal(rng, n1 * k, a_dim, &device), bx);
        let p = view.high.probs(); // [N1, K]
        let q_z = q_min_per_latent(target, x_all.clone().inner(), samples.a.clone().inner(), k)
            .reshape([n1, k]);
        let v_all = (p.clone().inner() * q_z.clone()).sum_dim(1);

        // log π(a_t | x_t) from the same πL pass, at the step rows
        let step_view = LatentView {
            high: Categorical {
                log_probs: batch.steps(view.high.log_probs.clone().inner(), false),
            },
            low: models::TanhGaussian {
                mean: steps_grouped(batch, view.low.mean.clone().inner(), k),
                log_std: steps_grouped(batch, view.low.log_std.clone().inner(), k),
            },
        };
        let log_pi_taken = step_view.log_prob_pre_tanh(bx.pre_tanh(batch.act.clone().inner()), bx);

        // the policy loss per state, then over the real steps
        let trains_low = self.policy.low.is_some();
        let q_for_pi = match (trains_low, online) {
            // πL trains: the critic is re-run with the gradient into the actions
            (true, _) => q_min_per_latent(
                online.unwrap_or(target),
                x_all.clone(),
                samples.a.clone(),
                k,
            )
            .reshape([n1, k]),
            (false, Some(q)) => {
                q_min_per_latent(q, x_all.clone().inner(), samples.a.clone().inner(), k)
                    .reshape([n1, k])
            }
            (false, None) => q_z,
        };
        let mut per_z = q_for_pi.neg(); // [N1, K]
        let mut kl_prior = f64::NAN;
        // the closed-form KLs at z per state; the action-level terms go into per_z
        let at_z: Option<Tensor<2>> = match self.roles {
            Roles::LatentPrior => {
                let prior = self.prior.as_ref().expect("latent prior");
                let (gated, _) = prior.gate(batch.inputs[2].clone().inner(), None);
                let q0 = prior.high_dist(gated).expect("πH0");
                let kl = view.high.kl(&q0);
                kl_prior = scalar(mean(batch.steps(kl.clone().inner(), false)));
                Some(kl.mul_scalar(h.beta0) + view.high.kl_uniform().mul_scalar(h.beta_u))
            }
            Roles::NoPrior => Some(view.high.kl_uniform().mul_scalar(h.beta_u)),
            Roles::HierScratch => {
                per_z = per_z
                    + samples
                        .log_low
                        .clone()
                        .add_scalar(bx.log_volume())
                        .mul_scalar(h.beta_u);
                Some(view.high.kl_uniform().mul_scalar(h.beta_u))
            }
            Roles::ActionPrior => {
                let prior = self.prior.as_ref().expect("action-level prior");
                let (gated, _) = prior.gate(batch.inputs[2].clone().inner(), None);
                let log_prior = prior.log_prob_actions(
                    gated,
                    s_all.clone().inner(),
                    samples.u.clone().inner(),
                    bx,
                );
                let log_pi = view.log_prob_pre_tanh(samples.u.clone(), bx); // [N1, K]
                let kl = log_pi.clone() - log_prior;
                kl_prior = scalar(mean(
                    batch.steps((p.clone() * kl.clone()).sum_dim(1).inner(), false),
                ));
                per_z = per_z
                    + kl.mul_scalar(h.beta0)
                    + log_pi.add_scalar(bx.log_volume()).mul_scalar(h.beta_u);
                None
            }
            Roles::FlatScratch => unreachable!("handled by the flat branch"),
        };
        let expected = (p * per_z).sum_dim(1);
        let per_state = match at_z {
            Some(t) => t + expected,
            None => expected,
        };
        let loss = mean(batch.steps(per_state, false));
        (v_all, log_pi_taken, loss, kl_prior)
    }

    /// The checkpointed modules and optimizers, in one list for saving and loading.
    pub fn parts(&mut self) -> Vec<Part<'_>> {
        vec![
            Part::module("policy", &mut self.policy),
            Part::module("critic", &mut self.critic),
            Part::module("target", &mut self.target),
            Part::optimizer("adam_pi", &mut self.opt_pi),
            Part::optimizer("adam_q", &mut self.opt_q),
        ]
    }

    /// Initialise πH from BC's (figure 4.3's option).
    pub fn set_high(&mut self, high: Mlp) {
        self.policy.high = Some(high);
    }
}

/// The step rows `0..T` of a per-state tensor with `k` rows per state `[B·(T+1)·k, w]`
/// -> `[B·T·k, w]`.
fn steps_grouped(batch: &EpisodeBatch, x: Tensor<2>, k: usize) -> Tensor<2> {
    let [rows, w] = x.dims();
    let per_state = x.reshape([rows / k, k * w]);
    let s = batch.steps(per_state, false);
    let n = s.dims()[0];
    s.reshape([n * k, w])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::apes::episodes::EpisodeBuffer;
    use crate::apes::export::tests::tiny_model;
    use crate::apes::inputs::FixedMask;
    use crate::bbac::params::flat_params;
    use envs::{CorridorMaze, CorridorMazeConfig};
    use rand::{Rng, SeedableRng};

    fn snapshot<M: Module>(m: &M) -> Vec<Vec<f32>> {
        flat_params(m)
            .into_iter()
            .map(|t| to_vec(t.inner()))
            .collect()
    }

    /// `n` episodes of uniformly random actions on the interpolate task.
    fn random_episodes(n: usize, rng: &mut StdRng) -> EpisodeBuffer {
        let mut env = CorridorMaze::new(CorridorMazeConfig::interpolate()).unwrap();
        let mut buf = EpisodeBuffer::new(8, 30, 8, 1);
        for e in 0..n {
            let ep = crate::experiments::apes::run_episode(&mut env, e as u64, |_, _| {
                (vec![rng.random_range(0.0f32..1.0)], None, 0.0)
            })
            .unwrap();
            buf.push(ep);
        }
        buf
    }

    /// What every test here starts from: the tiny model on the interpolate task's box,
    /// `n` random episodes and the three input selections.
    struct Fixture {
        d: Device,
        plain: Device,
        m: ModelConfig,
        bx: ActionBox,
        rng: StdRng,
        buf: EpisodeBuffer,
        specs: [InputSpec; 3],
    }

    fn fixture(seed: u64, n: usize) -> Fixture {
        let d = Device::flex().autodiff();
        d.seed(seed);
        let m = tiny_model();
        let mut rng = StdRng::seed_from_u64(seed);
        let buf = random_episodes(n, &mut rng);
        let specs = [
            m.inputs.high.clone(),
            m.inputs.low.clone(),
            m.inputs.prior.clone(),
        ];
        Fixture {
            d,
            plain: Device::flex(),
            bx: ActionBox::new(vec![0.0], vec![1.0]),
            m,
            rng,
            buf,
            specs,
        }
    }

    /// Fast rates and a large Polyak step, so one update moves everything it trains.
    fn test_hyper(batch_episodes: usize) -> RlHyper {
        RlHyper {
            q_lr: 1e-3,
            pi_lr: 1e-3,
            beta0: 0.1,
            beta_u: 0.1,
            polyak: 0.5,
            polyak_per: PolyakPer::Update,
            policy_critic: PolicyCritic::Online,
            retrace_lambda: 0.99,
            gamma: 0.99,
            batch_episodes,
            adam_eps: 1e-8,
        }
    }

    /// One update moves exactly what table B.2 says each variant trains: πH (or the flat
    /// policy), πL where it is trained (its gradient comes through the critic, whose
    /// weights are constants there), the critics and their Polyak targets; the frozen πL and
    /// prior stay bit-identical.
    #[test]
    fn an_update_trains_what_the_variant_trains_and_nothing_else() {
        let Fixture {
            d,
            plain,
            m,
            bx,
            mut rng,
            buf,
            specs,
        } = fixture(1, 4);
        let refs: Vec<&InputSpec> = specs.iter().collect();
        let hyper = test_hyper(4);
        for (variant, kind) in [
            ("h1", Some(PriorKind::Fixed(FixedMask::History(1)))),
            ("apes", Some(PriorKind::Learned)),
            ("no_prior", None),
            ("sac_hier_rec", None),
            ("h1_kl_a", Some(PriorKind::KlA(1))),
            ("h1_flat", Some(PriorKind::Flat(1))),
            ("sac_rec", None),
        ] {
            let roles = Roles::of(variant).unwrap();
            let frozen_low = matches!(roles, Roles::LatentPrior | Roles::NoPrior)
                .then(|| low_net(&m, 1, &plain));
            let prior = kind.map(|k| Prior::new(k, &m, 1, &plain));
            let mut l = TransferLearner::new(
                roles,
                &m,
                specs.clone(),
                hyper.clone(),
                bx.clone(),
                frozen_low,
                prior,
                1.0,
                &d,
            );
            let before = (
                snapshot(&l.policy.high),
                snapshot(&l.policy.low),
                snapshot(&l.policy.flat),
                snapshot(&l.frozen_low),
                snapshot(&l.prior),
                snapshot(&l.critic),
                snapshot(&l.target),
            );
            let sample = buf.sample(4, &mut rng);
            let batch = EpisodeBatch::new(&sample, 30, &refs, 8, 1, &d);
            let stats = l.update(&batch, &mut rng);
            assert!(
                stats.critic_loss.is_finite() && stats.policy_loss.is_finite(),
                "{variant}"
            );
            let moved = |a: &Vec<Vec<f32>>, b: Vec<Vec<f32>>| a != &b;
            let trains_low = matches!(roles, Roles::HierScratch | Roles::ActionPrior);
            assert_eq!(
                moved(&before.0, snapshot(&l.policy.high)),
                roles != Roles::FlatScratch,
                "{variant}: πH"
            );
            assert_eq!(
                moved(&before.1, snapshot(&l.policy.low)),
                trains_low,
                "{variant}: πL"
            );
            assert_eq!(
                moved(&before.2, snapshot(&l.policy.flat)),
                roles == Roles::FlatScratch,
                "{variant}: flat"
            );
            assert!(
                !moved(&before.3, snapshot(&l.frozen_low)),
                "{variant}: the frozen πL moved"
            );
            assert!(
                !moved(&before.4, snapshot(&l.prior)),
                "{variant}: the prior moved"
            );
            assert!(moved(&before.5, snapshot(&l.critic)), "{variant}: critic");
            assert!(moved(&before.6, snapshot(&l.target)), "{variant}: target");
            let has_kl = matches!(roles, Roles::LatentPrior | Roles::ActionPrior);
            assert_eq!(
                stats.kl_prior.is_finite(),
                has_kl,
                "{variant}: kl {}",
                stats.kl_prior
            );
        }
    }
    /// SAC's policy step (issue 28): with `PolicyCritic::Online` πH's update is the same
    /// whatever the Polyak targets hold (they enter only Retrace's target); with `Target`
    /// it reads them. Two learners differ only in their targets (one fresh, one another
    /// random critic).
    #[test]
    fn the_policy_step_reads_the_online_critic_not_the_targets() {
        let Fixture {
            d,
            plain,
            m,
            bx,
            mut rng,
            buf,
            specs,
        } = fixture(6, 3);
        let refs: Vec<&InputSpec> = specs.iter().collect();
        let sample = buf.sample(3, &mut rng);
        let batch = EpisodeBatch::new(&sample, 30, &refs, 8, 1, &d);
        let (low, prior) = (
            low_net(&m, 1, &plain),
            Prior::new(PriorKind::Fixed(FixedMask::History(1)), &m, 1, &plain),
        );
        let learner = || {
            let (low, prior) = (Some(low.clone()), Some(prior.clone()));
            TransferLearner::new(
                Roles::LatentPrior,
                &m,
                specs.clone(),
                test_hyper(3),
                bx.clone(),
                low,
                prior,
                1.0,
                &d,
            )
        };
        let (base, other) = (learner(), learner());
        // a fresh learner with `base`'s modules, its policy step reading `critic`
        let twin = |critic: PolicyCritic, target: &EnsembleMlp| TransferLearner {
            roles: base.roles,
            policy: base.policy.clone(),
            frozen_low: base.frozen_low.clone(),
            prior: base.prior.clone(),
            critic: base.critic.clone(),
            target: target.clone(),
            opt_pi: adam(1e-8),
            opt_q: adam(1e-8),
            hyper: RlHyper {
                policy_critic: critic,
                ..base.hyper.clone()
            },
            bx: base.bx.clone(),
            specs: base.specs.clone(),
            polyak_rate: base.polyak_rate,
        };
        let high_after = |critic: PolicyCritic, target: &EnsembleMlp| {
            let mut l = twin(critic, target);
            l.update(&batch, &mut StdRng::seed_from_u64(8));
            snapshot(l.policy.high.as_ref().unwrap())
        };
        let (own, others) = (&base.target, &other.target);
        assert_ne!(snapshot(own), snapshot(others));
        assert_eq!(
            high_after(PolicyCritic::Online, own),
            high_after(PolicyCritic::Online, others)
        );
        assert_ne!(
            high_after(PolicyCritic::Target, own),
            high_after(PolicyCritic::Target, others)
        );
    }

    /// The KL the latent-prior variants pay and report is `KL(πH ‖ πH0) = Σ p log(p/q)`
    /// with πH the trained policy: computed here from both networks' outputs by hand over
    /// the real steps (swapping πH and πH0 gives a different number).
    #[test]
    fn the_latent_kl_is_from_pi_to_the_prior() {
        let Fixture {
            d,
            plain,
            m,
            bx,
            mut rng,
            buf,
            specs,
        } = fixture(2, 3);
        let refs: Vec<&InputSpec> = specs.iter().collect();
        let hyper = test_hyper(3);
        // a peaked prior, so that the two directions of the KL differ by far more than the
        // tolerance
        let mut prior = Prior::new(PriorKind::Fixed(FixedMask::History(1)), &m, 1, &plain);
        prior.high = prior.high.take().map(|h| crate::test_util::scaled(h, 4.0));
        let mut l = TransferLearner::new(
            Roles::LatentPrior,
            &m,
            specs.clone(),
            hyper,
            bx,
            Some(low_net(&m, 1, &plain)),
            Some(prior.clone()),
            1.0,
            &d,
        );
        let sample = buf.sample(3, &mut rng);
        let batch = EpisodeBatch::new(&sample, 30, &refs, 8, 1, &d);
        let high = l.policy.high.clone().unwrap();
        let stats = l.update(&batch, &mut rng);
        let logits = |t: Tensor<2>| -> Vec<Vec<f64>> {
            let k = t.dims()[1];
            to_vec(t)
                .chunks(k)
                .map(|c| c.iter().map(|&v| v as f64).collect())
                .collect()
        };
        let p = logits(
            batch
                .steps(high.forward(batch.inputs[0].clone()), false)
                .inner(),
        );
        let (gated, _) = prior.gate(batch.inputs[2].clone().inner(), None);
        let q = logits(batch.steps(prior.high.as_ref().unwrap().forward(gated), false));
        let log_softmax = |l: &[f64]| -> Vec<f64> {
            let lse = l.iter().map(|x| x.exp()).sum::<f64>().ln();
            l.iter().map(|x| x - lse).collect()
        };
        let kl = |a: &[f64], b: &[f64]| -> f64 {
            let (la, lb) = (log_softmax(a), log_softmax(b));
            la.iter().zip(&lb).map(|(x, y)| x.exp() * (x - y)).sum()
        };
        let valid: Vec<usize> = (0..p.len()).filter(|&i| batch.valid[i] > 0.0).collect();
        let mean = |f: &dyn Fn(usize) -> f64| {
            valid.iter().map(|&i| f(i)).sum::<f64>() / valid.len() as f64
        };
        let want = mean(&|i| kl(&p[i], &q[i]));
        let swapped = mean(&|i| kl(&q[i], &p[i]));
        assert!(
            (stats.kl_prior - want).abs() < 1e-4 * (1.0 + want),
            "{} vs {want} by hand",
            stats.kl_prior
        );
        assert!(
            (want - swapped).abs() > 1e-2 * (1.0 + want),
            "the test cannot tell the directions apart: {want} {swapped}"
        );
    }
}
