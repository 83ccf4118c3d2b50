//! The APES networks (thesis B.3.2, tables B.1–B.2): the hierarchical policy
//! `π(a, z | x) = πH(z | x_k) πL(a | s_t, z)` and the priors distilled from it, each with the
//! input selection of its config ([`super::inputs`]), and the densities that marginalise the
//! categorical latent exactly.
use burn::nn::activation::ActivationConfig;
use burn::prelude::*;
use models::distributions::log_density_terms;
use models::{
    cross_log_prob, log_normal_cdf, logsumexp, ActionBox, Categorical, GaussianActor,
    GaussianActorConfig, LatentGaussian, LatentGaussianConfig, LearnedMask, LearnedMaskConfig, Mlp,
    MlpConfig, TanhGaussian,
};
use serde::{Deserialize, Serialize};

use super::inputs::{fixed_mask, FixedMask, InputSpec};

/// Network sizes and every module's input (`[model]` of the APES configs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Categories of the latent z (table B.3: 10).
    pub latents: usize,
    /// Hidden widths of every network (table B.1: `[512, 512]`, ReLU, linear output).
    pub hidden: Vec<usize>,
    /// Bounds of the Gaussian heads' log-std (the SAC convention, not in the thesis).
    pub log_std_min: f32,
    /// Upper bound of the log-std.
    pub log_std_max: f32,
    /// RelaxedBernoulli temperature τ of learned masks (not in the thesis: 0.5).
    pub mask_temperature: f32,
    /// Magnitude of the one-hot latent πL and πL0 read (not in the thesis: 1, a plain
    /// one-hot; see [`models::LatentGaussianConfig::latent_scale`]).
    #[serde(default = "one")]
    pub latent_input_scale: f32,
    /// Initial logit of learned masks (not in the thesis: 0, every input open with
    /// probability ½ at the start).
    pub mask_init_logit: f32,
    /// What each module reads.
    pub inputs: Inputs,
}

fn one() -> f32 {
    1.0
}

/// The input selections of table B.2.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Inputs {
    /// πH and the critic: `x_k`, the task id and the history (CorridorMaze: 24 steps).
    pub high: InputSpec,
    /// πL and πL0: the current state `s_t` only (no task id, no exteroception).
    pub low: InputSpec,
    /// The high-level priors πH0 (and the flat prior): the gated 20-slot history of
    /// `(s_i, a_{i−1})`; never the task id.
    pub prior: InputSpec,
}

/// The kind of a prior, from its name (`s`, `h<n>`, `apes`, `h<n>_kl_a`, `h<n>_flat`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PriorKind {
    /// πH0 through a fixed mask, sharing π's πL (APES-S, APES-H<n>): KL at z.
    Fixed(FixedMask),
    /// πH0 through a learned mask, sharing π's πL (APES): KL at z.
    Learned,
    /// πH0 on the last n slots with its own πL0 (APES-H<n>-KL-a): KL at a.
    KlA(usize),
    /// One Gaussian πL0(a | x_{t−n:t}), no latent (APES-H<n>-flat): KL at a.
    Flat(usize),
}

impl PriorKind {
    /// Parses a prior name; the error says which names exist.
    pub fn parse(name: &str) -> Result<Self, String> {
        let h = |s: &str| s.strip_prefix('h').and_then(|n| n.parse::<usize>().ok());
        let kind = match name {
            "s" => Some(Self::Fixed(FixedMask::State)),
            "apes" => Some(Self::Learned),
            _ => {
                if let Some(n) = name.strip_suffix("_kl_a").and_then(h) {
                    Some(Self::KlA(n))
                } else if let Some(n) = name.strip_suffix("_flat").and_then(h) {
                    Some(Self::Flat(n))
                } else {
                    h(name).map(|n| Self::Fixed(FixedMask::History(n)))
                }
            }
        };
        match kind {
            Some(Self::Fixed(FixedMask::History(0)) | Self::KlA(0) | Self::Flat(0)) | None => {
                Err(format!(
                    "prior `{name}`: expected `s`, `apes`, `h<n>`, `h<n>_kl_a` or `h<n>_flat` with n >= 1"
                ))
            }
            Some(k) => Ok(k),
        }
    }

    /// The KL is taken over actions (KL-a, flat) rather than the latent.
    pub fn action_level(self) -> bool {
        matches!(self, Self::KlA(_) | Self::Flat(_))
    }

    /// The fixed mask this prior reads through (the learned one's initial mask is all ones).
    pub fn mask(self, spec: &InputSpec, act_dim: usize) -> Vec<f32> {
        match self {
            Self::Fixed(m) => fixed_mask(spec, act_dim, m),
            Self::Learned => vec![1.0; spec.width(act_dim)],
            Self::KlA(n) | Self::Flat(n) => fixed_mask(spec, act_dim, FixedMask::History(n)),
        }
    }
}

/// `π = πH πL`.
#[derive(Module, Debug)]
pub struct HierPolicy {
    /// πH(z | x_k): logits over the latents.
    pub high: Mlp,
    /// πL(a | s_t, z).
    pub low: LatentGaussian,
}

/// One prior distilled by BC: πH0 (and for KL-a its own πL0), or the flat πL0, reading the
/// history through its mask.
#[derive(Module, Debug)]
pub struct Prior {
    /// πH0(z | IGF(x_{t−n:t})) (latent and KL-a priors).
    pub high: Option<Mlp>,
    /// KL-a's own πL0(a | s_t, z).
    pub low: Option<LatentGaussian>,
    /// The flat prior πL0(a | IGF(x_{t−n:t})).
    pub flat: Option<GaussianActor>,
    /// APES's learned mask (while BC trains it).
    pub learned: Option<LearnedMask>,
    /// The mask applied when none is sampled: a fixed mask, or the learned one frozen.
    #[module(skip)]
    pub mask: Vec<f32>,
}

/// The high level: an MLP to `latents` logits.
pub fn high_net(d_in: usize, cfg: &ModelConfig, device: &Device) -> Mlp {
    MlpConfig::new(d_in, cfg.latents)
        .with_hidden(cfg.hidden.clone())
        .with_activation(ActivationConfig::Relu)
        .init(device)
}

/// The low level πL on the `low` input.
pub fn low_net(cfg: &ModelConfig, act_dim: usize, device: &Device) -> LatentGaussian {
    LatentGaussianConfig::new(cfg.inputs.low.width(act_dim), cfg.latents, act_dim)
        .with_hidden(cfg.hidden.clone())
        .with_log_std_min(cfg.log_std_min)
        .with_log_std_max(cfg.log_std_max)
        .with_latent_scale(cfg.latent_input_scale)
        .init(device)
}

/// A flat tanh-Gaussian policy on `d_in` features.
pub fn flat_net(d_in: usize, cfg: &ModelConfig, act_dim: usize, device: &Device) -> GaussianActor {
    GaussianActorConfig::new(d_in, act_dim)
        .with_hidden(cfg.hidden.clone())
        .with_log_std_min(cfg.log_std_min)
        .with_log_std_max(cfg.log_std_max)
        .init(device)
}

impl HierPolicy {
    /// A fresh policy.
    pub fn new(cfg: &ModelConfig, act_dim: usize, device: &Device) -> Self {
        Self {
            high: high_net(cfg.inputs.high.width(act_dim), cfg, device),
            low: low_net(cfg, act_dim, device),
        }
    }

    /// Every latent's view of a batch: πH on the `high` input rows, πL on the `low` rows.
    pub fn view(&self, x_high: Tensor<2>, s: Tensor<2>) -> LatentView {
        LatentView {
            high: Categorical::from_logits(self.high.forward(x_high)),
            low: self.low.all_latents_distinct(s),
        }
    }

    /// Acts at one state (`[1, width]` inputs): `z ~ πH`, `a ~ πL(·|s, z)`, or with `greedy`
    /// the most likely latent and `tanh(μ)`. Returns the box action and `log π(a|x)`, the
    /// latent-marginalised density Retrace's importance weights need.
    pub fn act(
        &self,
        x_high: Tensor<2>,
        s: Tensor<2>,
        bx: &ActionBox,
        rng: &mut rand::rngs::StdRng,
        greedy: bool,
    ) -> (Vec<f32>, f32) {
        use rand::Rng;
        let view = self.view(x_high, s);
        let z = if greedy {
            view.high.argmax()[0]
        } else {
            view.high.sample(&[rng.random::<f32>()])[0]
        };
        let a_dim = bx.dim();
        let mean = view.low.mean.clone().slice([z..z + 1, 0..a_dim]);
        let u = if greedy {
            mean
        } else {
            let std = view.low.log_std.clone().slice([z..z + 1, 0..a_dim]).exp();
            mean + std * crate::bbac::normal(rng, 1, a_dim, &view.low.mean.device())
        };
        let log_prob = view.log_prob_pre_tanh(u.clone(), bx).into_scalar::<f32>();
        let a = crate::tensors::to_vec(bx.to_box(u.tanh()));
        (a, log_prob)
    }
}

impl Prior {
    /// A fresh prior of `kind`.
    pub fn new(kind: PriorKind, cfg: &ModelConfig, act_dim: usize, device: &Device) -> Self {
        let w = cfg.inputs.prior.width(act_dim);
        let latent = !matches!(kind, PriorKind::Flat(_));
        Self {
            high: latent.then(|| high_net(w, cfg, device)),
            low: matches!(kind, PriorKind::KlA(_)).then(|| low_net(cfg, act_dim, device)),
            flat: matches!(kind, PriorKind::Flat(_)).then(|| flat_net(w, cfg, act_dim, device)),
            learned: (kind == PriorKind::Learned).then(|| {
                LearnedMaskConfig::new(w)
                    .with_temperature(cfg.mask_temperature)
                    .with_init_logit(cfg.mask_init_logit)
                    .init(device)
            }),
            mask: kind.mask(&cfg.inputs.prior, act_dim),
        }
    }

    /// `IGF(x) = m ⊙ x` (eq. 4.4): with `noise` (uniform `[rows, width]`) a straight-through
    /// sample of the learned mask, else the fixed (or frozen) mask. Returns the gated input and
    /// the mask applied `[rows, width]` (for the ‖m‖₁ penalty).
    pub fn gate(&self, x: Tensor<2>, noise: Option<Tensor<2>>) -> (Tensor<2>, Tensor<2>) {
        let [rows, w] = x.dims();
        let m = match (&self.learned, noise) {
            (Some(learned), Some(u)) => learned.sample(u),
            _ => Tensor::<1>::from_floats(self.mask.as_slice(), &x.device())
                .reshape([1, w])
                .expand([rows, w]),
        };
        (x * m.clone(), m)
    }

    /// πH0's latent distribution on gated input (latent and KL-a priors).
    pub fn high_dist(&self, gated: Tensor<2>) -> Option<Categorical> {
        self.high
            .as_ref()
            .map(|h| Categorical::from_logits(h.forward(gated)))
    }

    /// `log π0(a_i | x)` of an action-level prior for `S` pre-tanh actions per row `u`
    /// `[N·S, act]`, in the box: KL-a's mixture over its own πL0 under every latent at the
    /// states `s`, or the flat prior's one Gaussian on the gated history // [N, S]
    pub fn log_prob_actions(
        &self,
        gated: Tensor<2>,
        s: Tensor<2>,
        u: Tensor<2>,
        bx: &ActionBox,
    ) -> Tensor<2> {
        let n = gated.dims()[0];
        let samples = u.dims()[0] / n;
        match (self.high_dist(gated.clone()), &self.low, &self.flat) {
            (Some(q), Some(low), _) => mixture_log_prob(&q, &low.all_latents_distinct(s), u, bx),
            (_, _, Some(flat)) => flat
                .forward(repeat_rows(gated, samples))
                .log_prob_pre_tanh(u)
                .sub_scalar(bx.log_half_width())
                .reshape([n, samples]),
            _ => unreachable!("action-level priors hold πH0 and πL0, or the flat πL0"),
        }
    }

    /// Freezes a learned mask at `1(w > 0)`.
    pub fn freeze_mask(&mut self) {
        if let Some(l) = &self.learned {
            self.mask = l.frozen();
        }
    }
}

/// A hierarchical policy on a batch of rows, every latent at once: `high` over `[N, K]`,
/// `low` over `[N·K, act]` (row `n·K + z`).
pub struct LatentView {
    /// πH(·|x).
    pub high: Categorical,
    /// πL(·|s, z) for every z.
    pub low: TanhGaussian,
}

/// One reparameterised action per latent per row: pre-tanh values `u` `[N·K, act]`, box
/// actions `a` `[N·K, act]` and `log πL(a | s, z)` in the box `[N, K]`.
pub struct LatentSamples {
    /// Pre-tanh values.
    pub u: Tensor<2>,
    /// Actions in the box.
    pub a: Tensor<2>,
    /// `log πL(a_z | s, z)`.
    pub log_low: Tensor<2>,
}

impl LatentView {
    /// Categories.
    pub fn k(&self) -> usize {
        self.high.categories()
    }

    /// Samples `a_z ~ πL(·|s, z)` for every row and latent from unit-normal `eps` `[N·K, act]`.
    pub fn sample(&self, eps: Tensor<2>, bx: &ActionBox) -> LatentSamples {
        let n = self.high.log_probs.dims()[0];
        let u = self.low.mean.clone() + self.low.log_std.clone().exp() * eps;
        let log_low = self
            .low
            .log_prob_pre_tanh(u.clone())
            .sub_scalar(bx.log_half_width())
            .reshape([n, self.k()]);
        let a = bx.to_box(u.clone().tanh());
        LatentSamples { u, a, log_low }
    }

    /// The mixture density `log Σ_z πH(z|x) πL(a_i | s, z)` of `S` actions per row, given as
    /// pre-tanh values `u` `[N·S, act]` // [N, S]
    pub fn log_prob_pre_tanh(&self, u: Tensor<2>, bx: &ActionBox) -> Tensor<2> {
        mixture_log_prob(&self.high, &self.low, u, bx)
    }

    /// Each latent's density `log πL(a | s, z)` of one action per row, given as pre-tanh
    /// values `u` `[N, act]`, in the box // [N, K]
    pub fn per_latent_log_prob(&self, u: Tensor<2>, bx: &ActionBox) -> Tensor<2> {
        let n = u.dims()[0];
        cross_log_prob(&self.low, u, self.k())
            .reshape([n, self.k()])
            .sub_scalar(bx.log_half_width())
    }
}

/// `log Σ_z q(z) p_z(a_i)` for a categorical `q` `[N, K]` over components `p` `[N·K, act]`
/// and `S` pre-tanh actions per row `u` `[N·S, act]`, in the box // [N, S]
pub fn mixture_log_prob(
    q: &Categorical,
    components: &TanhGaussian,
    u: Tensor<2>,
    bx: &ActionBox,
) -> Tensor<2> {
    let k = q.categories();
    let n = q.log_probs.dims()[0];
    let cross = cross_log_prob(components, u, k); // [N, S, K]
    let s = cross.dims()[1];
    let joint = cross + q.log_probs.clone().reshape([n, 1, k]);
    logsumexp(joint, 2)
        .reshape([n, s])
        .sub_scalar(bx.log_half_width())
}

/// How close to the box's face (in unit-box terms) a label counts as on it: a clamped
/// expert command.
pub const ON_FACE: f32 = 1e-3;

/// `log Π_i f_zi` of each of `k` components for one box-action `label` per row, where `f_zi`
/// is component z's density at dimension i (pre-tanh target `atanh` of the label within
/// `margin`) for labels inside the box and, for labels on its face (within [`ON_FACE`]), the
/// probability `P(±tanh u ≥ 1 − ON_FACE)` = `Φ((±μ − atanh(1 − ON_FACE))/σ)`: the censored
/// likelihood of a command the expert clamped // [N, K]
pub fn censored_per_latent_log_prob(
    components: &TanhGaussian,
    label: Tensor<2>,
    bx: &ActionBox,
    margin: f32,
    k: usize,
) -> Tensor<2> {
    let [n, a] = label.dims();
    let device = label.device();
    let y = bx.to_unit(label.clone());
    let upper = y
        .clone()
        .greater_equal_elem(1.0 - ON_FACE)
        .float()
        .reshape([n, 1, a]);
    let lower = y.lower_equal_elem(ON_FACE - 1.0).float().reshape([n, 1, a]);
    let inside = (upper.clone() + lower.clone()).neg().add_scalar(1.0);
    let u = bx.pre_tanh_within(label, margin).reshape([n, 1, a]);
    let mean = components.mean.clone().reshape([n, k, a]);
    let log_std = components.log_std.clone().reshape([n, k, a]);
    let log_h =
        Tensor::<1>::from_floats(bx.log_half_widths().as_slice(), &device).reshape([1, 1, a]);
    let density = log_density_terms(u, mean.clone(), log_std.clone()) - log_h;
    let face = (1.0 - ON_FACE).atanh();
    let std = log_std.exp();
    let beyond_up = log_normal_cdf((mean.clone().sub_scalar(face)) / std.clone());
    let beyond_down = log_normal_cdf((mean.neg().sub_scalar(face)) / std);
    (density * inside + beyond_up * upper + beyond_down * lower)
        .sum_dim(2)
        .reshape([n, k])
}

/// Repeats every row of `x` `k` times (row `n·k + j` is row `n`) // [N·k, w]
pub fn repeat_rows(x: Tensor<2>, k: usize) -> Tensor<2> {
    let [n, w] = x.dims();
    x.reshape([n, 1, w]).expand([n, k, w]).reshape([n * k, w])
}

/// `Σ x·valid / Σ valid` for per-row values `x` `[N, 1]` and 0/1 `valid` `[N, 1]`.
pub fn masked_mean(x: Tensor<2>, valid: &Tensor<2>, count: f32) -> Tensor<1> {
    (x * valid.clone()).sum().div_scalar(count.max(1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prior_names_parse_and_bad_names_say_what_exists() {
        assert_eq!(
            PriorKind::parse("s"),
            Ok(PriorKind::Fixed(FixedMask::State))
        );
        assert_eq!(
            PriorKind::parse("h10"),
            Ok(PriorKind::Fixed(FixedMask::History(10)))
        );
        assert_eq!(PriorKind::parse("apes"), Ok(PriorKind::Learned));
        assert_eq!(PriorKind::parse("h1_kl_a"), Ok(PriorKind::KlA(1)));
        assert_eq!(PriorKind::parse("h1_flat"), Ok(PriorKind::Flat(1)));
        for bad in ["h0", "x", "h1_kl", "apes2"] {
            let e = PriorKind::parse(bad).unwrap_err();
            assert!(e.contains(bad) && e.contains("h<n>_kl_a"), "{e}");
        }
    }

    /// A label with one dimension inside the box and one on its face: per latent, the inside
    /// one's density times the face one's probability mass beyond `atanh(1 − ON_FACE)` (by
    /// quadrature of the Gaussian), mixed by πH; a label wholly inside gives the density.
    #[test]
    fn censored_likelihood_is_density_inside_and_tail_mass_on_the_face() {
        // mixed by πH as `bc_loss` mixes it
        let censored = |q: &Categorical, c: &TanhGaussian, label: Tensor<2>, bx: &ActionBox| {
            let per_latent = censored_per_latent_log_prob(c, label, bx, 1e-6, q.categories());
            logsumexp(per_latent + q.log_probs.clone(), 1).into_scalar::<f32>()
        };
        let d = Device::flex();
        let bx = ActionBox::new(vec![-1.0, 0.0], vec![1.0, 4.0]);
        let q = Categorical::from_logits(Tensor::<2>::from_floats([[0.3, -0.2]], &d));
        let (mu, ls) = ([[0.2f32, 2.5], [-0.4, 4.5]], [[-0.5f32, 0.1], [-1.0, -0.7]]);
        let comps = TanhGaussian {
            mean: Tensor::<2>::from_floats(mu, &d),
            log_std: Tensor::<2>::from_floats(ls, &d),
        };
        // dimension 0 at 0.3 (inside), dimension 1 at the box's top 4.0 (clamped)
        let label = Tensor::<2>::from_floats([[0.3, 4.0]], &d);
        let got = censored(&q, &comps, label, &bx);
        let p: Vec<f32> = q.probs().into_data().try_into_vec().unwrap();
        let normal = |u: f64, m: f64, s: f64| {
            (-0.5 * ((u - m) / s).powi(2)).exp() / (s * (2.0 * std::f64::consts::PI).sqrt())
        };
        let face = (1.0 - ON_FACE as f64).atanh();
        let by_hand: f64 = (0..2)
            .map(|z| {
                let (m0, s0) = (mu[z][0] as f64, (ls[z][0] as f64).exp());
                let u0 = 0.3f64.atanh();
                let dens = normal(u0, m0, s0) / (1.0 - 0.3f64 * 0.3); // half-width 1
                let (m1, s1) = (mu[z][1] as f64, (ls[z][1] as f64).exp());
                let steps = 200_000;
                let hi = m1 + 12.0 * s1;
                let du = (hi - face) / steps as f64;
                let mass: f64 = (0..steps)
                    .map(|i| normal(face + (i as f64 + 0.5) * du, m1, s1) * du)
                    .sum();
                p[z] as f64 * dens * mass
            })
            .sum();
        assert!(
            (got as f64 - by_hand.ln()).abs() < 2e-3,
            "{got} vs {}",
            by_hand.ln()
        );
        // wholly inside: the mixture density of the density form
        let inside = Tensor::<2>::from_floats([[0.3, 1.0]], &d);
        let a = censored(&q, &comps, inside.clone(), &bx);
        let b = mixture_log_prob(&q, &comps, bx.pre_tanh(inside), &bx).into_scalar::<f32>();
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
    }

    /// The mixture density integrates to one over the box and equals the hand-summed
    /// mixture of the components.
    #[test]
    fn mixture_density_is_the_weighted_sum_of_components() {
        let d = Device::flex();
        let bx = ActionBox::new(vec![0.0], vec![1.0]);
        let q = Categorical::from_logits(Tensor::<2>::from_floats([[0.0, 1.0, -1.0]], &d));
        let comps = TanhGaussian {
            mean: Tensor::<2>::from_floats([[-1.0], [0.0], [1.5]], &d),
            log_std: Tensor::<2>::from_floats([[-1.0], [-0.5], [-2.0]], &d),
        };
        let n = 2000;
        let a: Vec<f32> = (0..n).map(|i| (i as f32 + 0.5) / n as f32).collect();
        let u = bx.pre_tanh(Tensor::<1>::from_floats(a.as_slice(), &d).reshape([n, 1]));
        let lp: Vec<f32> = mixture_log_prob(&q, &comps, u.clone(), &bx)
            .into_data()
            .try_into_vec()
            .unwrap();
        let integral: f64 = lp.iter().map(|l| (*l as f64).exp() / n as f64).sum();
        assert!((integral - 1.0).abs() < 2e-2, "{integral}");
        let p: Vec<f32> = q.probs().into_data().try_into_vec().unwrap();
        let i = 700;
        let ui = u.slice([i..i + 1, 0..1]);
        let by_hand: f32 = (0..3)
            .map(|z| {
                let c = TanhGaussian {
                    mean: comps.mean.clone().slice([z..z + 1, 0..1]),
                    log_std: comps.log_std.clone().slice([z..z + 1, 0..1]),
                };
                p[z] * c
                    .log_prob_pre_tanh(ui.clone())
                    .sub_scalar(bx.log_half_width())
                    .into_scalar::<f32>()
                    .exp()
            })
            .sum();
        assert!(
            (by_hand.ln() - lp[i]).abs() < 1e-4,
            "{} vs {}",
            by_hand.ln(),
            lp[i]
        );
    }
}
