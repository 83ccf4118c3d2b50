//! Gradient BBO, the MAP two-timescale form of thesis §3.4.1 used for policy evaluation in
//! §3.6.1 (eq. 3.27-3.28; the control form is eq. 3.10-3.11):
//!
//! ```text
//! ψ ← ψ + α [ (r + γ V̂_ω(s') − B̂_ψ(s)) ∇_ψ B̂_ψ(s) ] − α (σ²/σ0²)(ψ − φ0)   (fast, eq. 3.27)
//! ω ← ω + β (ψ − ω)                                                        (slow, eq. 3.28)
//! ```
//!
//! ψ parameterises the Bellman operator B̂ (the MAP of the posterior over operators given the
//! targets bootstrapped from V̂_ω); ω the value estimate. The fast step runs `lower_steps`
//! times per slow step, each on a fresh minibatch, with the targets of the current ω. The
//! Gaussian prior is centred at the initial parameters φ0 (Glorot-uniform init); its weight
//! `σ²/σ0²` is `prior_weight` (0: gradient BBO without prior).
//!
//! Neural networks (A.2.2 trains every level with Adam): the fast step is an Adam step on the
//! negative log posterior `mean (y − B̂_ψ(s))² + prior_weight · ‖ψ − φ0‖²` (eq. 3.7, the data
//! term a batch mean, the prior over the full parameter vector); the slow step is an Adam step
//! of rate β on `½‖ω − ψ‖²`, whose gradient is eq. 3.28's direction. Named options keep the
//! forms first shipped here: `upper_step = "polyak"` (eq. 3.28 verbatim in parameter space)
//! and `prior_form = "per_tensor_mean"` (`Σ_tensors mean (ψ − φ0)²`). The scalar triangle model
//! takes normalised gradient steps and eq. 3.28 verbatim, or solves its lower level exactly
//! ([`triangle_step`]).
use anyhow::{bail, Result};
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use serde::{Deserialize, Deserializer, Serialize};

use envs::policy_eval::tsitsiklis::{spiral, EPSILON};

use super::tagged;
use super::triangle::{normalised_step, transitions_mean, Features};
use super::value_net::{Theta, ValueNet};
use super::{Batch, PriorForm};
use crate::config::{Checks, Validate};

/// Hyperparameters, the keys of an `algorithm = "gradient_bbo"` entry (table A.5 rows
/// "Gradient BBO w/ and w/o prior"; table A.1 for the triangle): `upper_lr`, `prior_weight`,
/// and with `lower_level = "steps"` (the default) `lower_lr`, `lower_steps`; with
/// `lower_level = "exact_map"` those two are an error.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GradientBboSettings {
    /// β: step of the slow (upper-level, ω) update.
    pub upper_lr: f64,
    /// How ω moves towards ψ (`upper_step`, default `adam` as A.2.2 trains).
    pub upper_step: UpperStep,
    /// `σ²/σ0²`: weight of the Gaussian prior centred at φ0; 0 disables it.
    pub prior_weight: f64,
    /// How the prior's squared distance is taken (`prior_form`, default eq. 3.7's full vector).
    pub prior_form: PriorForm,
    /// How the lower-level problem is solved.
    #[serde(flatten)]
    pub lower_level: LowerLevel,
}

/// How the slow step moves ω towards ψ (`upper_step = "..."`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UpperStep {
    /// An Adam step of rate β on `½‖ω − ψ‖²`, whose gradient `ω − ψ` is eq. 3.28's direction:
    /// A.2.2 optimises every level with Adam, so table A.5's upper-level rates are Adam's.
    #[default]
    Adam,
    /// Eq. 3.28 verbatim, `ω ← ω + β(ψ − ω)`: the form this project first shipped (a named
    /// option; table A.5's β then means something else).
    Polyak,
}

/// How gradient BBO solves its lower-level problem (`lower_level = "..."`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(tag = "lower_level", rename_all = "snake_case")]
pub enum LowerLevel {
    /// `lower_steps` gradient steps of ψ per training step at `lower_lr` (eq. 3.27).
    Steps {
        /// α: learning rate of the fast (lower-level, ψ) update.
        lower_lr: f64,
        /// Fast steps per slow step.
        lower_steps: usize,
    },
    /// ψ is the exact global MAP of the lower-level problem (§3.4.1); the triangle's scalar
    /// model only ([`triangle_map`]).
    ExactMap,
}

impl<'de> Deserialize<'de> for GradientBboSettings {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        /// The variant names (serde's error lists them).
        #[derive(Deserialize)]
        #[serde(rename_all = "snake_case")]
        enum Tag {
            Steps,
            ExactMap,
        }
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Steps {
            upper_lr: f64,
            #[serde(default)]
            upper_step: UpperStep,
            prior_weight: f64,
            #[serde(default)]
            prior_form: PriorForm,
            lower_lr: f64,
            lower_steps: usize,
        }
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct ExactMap {
            upper_lr: f64,
            #[serde(default)]
            upper_step: UpperStep,
            prior_weight: f64,
            #[serde(default)]
            prior_form: PriorForm,
        }
        let (tag, keys) = tagged::split(d, "lower_level", "lower_level", Some("steps"))?;
        Ok(match tag {
            Tag::Steps => {
                let k: Steps = keys.read()?;
                GradientBboSettings {
                    upper_lr: k.upper_lr,
                    upper_step: k.upper_step,
                    prior_weight: k.prior_weight,
                    prior_form: k.prior_form,
                    lower_level: LowerLevel::Steps {
                        lower_lr: k.lower_lr,
                        lower_steps: k.lower_steps,
                    },
                }
            }
            Tag::ExactMap => {
                let k: ExactMap = keys.read()?;
                GradientBboSettings {
                    upper_lr: k.upper_lr,
                    upper_step: k.upper_step,
                    prior_weight: k.prior_weight,
                    prior_form: k.prior_form,
                    lower_level: LowerLevel::ExactMap,
                }
            }
        })
    }
}

impl Validate for GradientBboSettings {
    fn validate(&self, c: &mut Checks) {
        if let LowerLevel::Steps { lower_lr, .. } = self.lower_level {
            c.range("lower_lr", lower_lr, 1e-12, 10.0);
        }
        c.range("upper_lr", self.upper_lr, 1e-9, 1.0);
        c.range("prior_weight", self.prior_weight, 0.0, 1e3);
        if let LowerLevel::Steps { lower_steps, .. } = self.lower_level {
            c.range("lower_steps", lower_steps, 1, 1000);
        }
    }
}

/// The learner: B̂_ψ, V̂_ω, the prior mean φ0 and ψ's optimiser.
pub struct GradientBbo {
    psi: ValueNet,
    omega: ValueNet,
    phi0: Theta,
    optim: ModuleOptimizer,
    omega_optim: ModuleOptimizer,
    upper_lr: f64,
    upper_step: UpperStep,
    prior_weight: f64,
    prior_form: PriorForm,
    lower_lr: f64,
    lower_steps: usize,
    gamma: f64,
}

impl GradientBbo {
    /// ψ = ω = φ0 = `init`, discount `gamma`. Networks solve the lower level by gradient
    /// steps only: `lower_level = "exact_map"` is an error here.
    pub fn new(init: ValueNet, s: &GradientBboSettings, gamma: f64) -> Result<Self> {
        let LowerLevel::Steps {
            lower_lr,
            lower_steps,
        } = s.lower_level
        else {
            bail!(
                "gradient BBO with lower_level = \"exact_map\": the exact lower level exists \
                 only for the triangle's scalar model"
            );
        };
        let phi0 = init.theta().detach();
        Ok(Self {
            psi: init.clone(),
            omega: init,
            phi0,
            optim: models::adam(1e-8),
            omega_optim: models::adam(1e-8),
            upper_lr: s.upper_lr,
            upper_step: s.upper_step,
            prior_weight: s.prior_weight,
            prior_form: s.prior_form,
            lower_lr,
            lower_steps,
            gamma,
        })
    }

    /// The value estimate V̂_ω (what RMSE is measured on).
    pub fn value(&self) -> &ValueNet {
        &self.omega
    }

    /// The operator network B̂_ψ.
    pub fn operator(&self) -> &ValueNet {
        &self.psi
    }

    /// The negative log posterior of ψ on one batch, with targets from ω (eq. 3.27 is
    /// gradient descent on it).
    pub fn loss(&self, b: &Batch) -> Tensor<1> {
        self.loss_at(&self.psi.theta(), b)
    }

    /// [`GradientBbo::loss`] at operator parameters `psi` (for gradient checks).
    pub fn loss_at(&self, psi: &Theta, b: &Batch) -> Tensor<1> {
        let y = b.td_target(&self.omega, self.gamma);
        let nll = (y - super::value_net::forward(psi, self.psi.is_tanh(), b.obs.clone()))
            .square()
            .mean();
        if self.prior_weight > 0.0 {
            nll + psi
                .prior_loss(&self.phi0, self.prior_form)
                .mul_scalar(self.prior_weight)
        } else {
            nll
        }
    }

    /// One training step: `lower_steps` fast steps (eq. 3.27), then one slow step (eq. 3.28).
    /// Returns the last fast loss.
    pub fn update(&mut self, sample: &mut dyn FnMut() -> Batch) -> f64 {
        let mut last = 0.0;
        for _ in 0..self.lower_steps {
            let b = sample();
            let loss = self.loss(&b);
            last = loss.clone().detach().into_scalar::<f32>() as f64;
            let grads = GradientsParams::from_grads(loss.backward(), &self.psi);
            self.psi = self.optim.step(self.lower_lr, self.psi.clone(), grads);
        }
        // slow step, eq. 3.28
        let psi = self.psi.theta().detach();
        self.omega = match self.upper_step {
            UpperStep::Polyak => self.omega.clone().lerp_towards(&psi, self.upper_lr),
            UpperStep::Adam => {
                let toward = self.omega.theta().detach().axpy(-1.0, &psi); // ∇ ½‖ω − ψ‖²
                self.omega
                    .clone()
                    .step_along(&mut self.omega_optim, self.upper_lr, toward)
            }
        };
        last
    }
}

/// Eq. 3.27-3.28 on the triangle's scalar model (full batch of its six transitions, reward 0,
/// discount `gamma`): updates `(ψ, ω)` in place.
///
/// - [`LowerLevel::Steps`]: `lower_steps` normalised gradient steps of ψ (eq. 3.27, see
///   [`super::triangle`]). On the spiral these track the *local* optimum of the lower-level
///   loss next to ω, and that lies on TD(0)'s side: `∂L/∂ψ` at `ψ = ω` is `−E[δ ∂V̂/∂ω] < 0`
///   for every ω (the one-sign test of [`super::triangle`]), so ω follows ψ upwards and
///   diverges.
/// - [`LowerLevel::ExactMap`]: ψ is the global minimiser `ψ* ∈ argmin L(ψ; ω)` of the bi-level
///   problem that eq. 3.10 approximates (§3.4.1), found by [`triangle_map`]. The target
///   `γPV̂_ω` is the spiral shrunk by `γ|λ(P)| = 0.45`, so ψ* sits about 80 below ω (11 windings)
///   and ω converges to `V̂ = 0`.
pub fn triangle_step(
    psi: &mut f64,
    omega: &mut f64,
    phi0: f64,
    s: &GradientBboSettings,
    gamma: f64,
) {
    match s.lower_level {
        LowerLevel::Steps {
            lower_lr,
            lower_steps,
        } => {
            let fo = Features::at(*omega);
            for _ in 0..lower_steps {
                let fp = Features::at(*psi);
                let d = transitions_mean(|i, j| (gamma * fo.v[j] - fp.v[i]) * fp.phi[i])
                    - s.prior_weight * (*psi - phi0);
                *psi += normalised_step(lower_lr, d);
            }
        }
        LowerLevel::ExactMap => *psi = triangle_map(*omega, phi0, s.prior_weight, gamma),
    }
    // slow step, eq. 3.28
    *omega += s.upper_lr * (*psi - *omega);
}

/// The negative log posterior of the triangle's operator parameter ψ given targets from ω:
/// `½ E[(γ V̂_ω(s') − V̂_ψ(s))²] + ½ (σ²/σ0²)(ψ − φ0)²` (eq. 3.27 is its gradient step), with
/// `σ²/σ0² = prior_weight` and `γ = gamma`.
pub fn triangle_loss(psi: f64, omega: f64, phi0: f64, prior_weight: f64, gamma: f64) -> f64 {
    let target = spiral(omega).v.map(|v| gamma * v);
    loss_against(psi, &target, phi0, prior_weight)
}

fn loss_against(psi: f64, target: &[f64; 3], phi0: f64, prior_weight: f64) -> f64 {
    let vp = spiral(psi).v;
    0.5 * transitions_mean(|i, j| (target[j] - vp[i]).powi(2))
        + 0.5 * prior_weight * (psi - phi0).powi(2)
}

/// The global minimiser of [`triangle_loss`] over ψ: a scan at a quarter of a unit (a winding
/// of the spiral is `2π/λ ≈ 7.3` long, each basin ≈ 3.6 wide) over `ω ± 2/ε` (any shrink of the
/// target down to `e^{-2}`; φ0 ± 2/ε too when the prior is on), then golden-section search in
/// the best cell. Ties keep ψ = ω, so ω stops once the values underflow.
pub fn triangle_map(omega: f64, phi0: f64, prior_weight: f64, gamma: f64) -> f64 {
    let target = spiral(omega).v.map(|v| gamma * v);
    let loss = |p: f64| loss_against(p, &target, phi0, prior_weight);
    let span = 2.0 / EPSILON;
    let (lo, hi) = if prior_weight > 0.0 {
        (omega.min(phi0) - span, omega.max(phi0) + span)
    } else {
        (omega - span, omega + span)
    };
    let h = 0.25;
    let (mut best, mut best_loss) = (omega, loss(omega));
    let cells = ((hi - lo) / h).ceil() as usize;
    for k in 0..=cells {
        let p = lo + k as f64 * h;
        let l = loss(p);
        if l < best_loss {
            (best, best_loss) = (p, l);
        }
    }
    if best == omega {
        return omega;
    }
    // golden section on [best − h, best + h]
    let r = (5f64.sqrt() - 1.0) / 2.0;
    let (mut a, mut b) = (best - h, best + h);
    let (mut c, mut d) = (b - r * (b - a), a + r * (b - a));
    let (mut fc, mut fd) = (loss(c), loss(d));
    for _ in 0..40 {
        if fc < fd {
            (b, d, fd) = (d, c, fc);
            c = b - r * (b - a);
            fc = loss(c);
        } else {
            (a, c, fc) = (c, d, fd);
            d = a + r * (b - a);
            fd = loss(d);
        }
    }
    let m = 0.5 * (a + b);
    if loss(m) < best_loss {
        m
    } else {
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bbo::value_net::ValueNetConfig;
    use envs::policy_eval;
    use rand::{rngs::StdRng, SeedableRng};

    /// ∇ψ of gradient BBO's critic loss (negative log posterior, eq. 3.27) by burn autodiff
    /// equals central finite differences along random directions, with the prior active.
    #[test]
    fn bbo_critic_loss_gradient_matches_finite_differences() {
        use crate::bbo::reference;
        use burn::nn::activation::ActivationConfig;
        // nets from a local generator: the device's is shared with tests running in parallel
        let device = Device::flex().autodiff();
        let relu_net = |seed| reference::net(2, 8, ActivationConfig::Relu, seed, &device);
        let net = relu_net(11);
        let s = GradientBboSettings {
            upper_lr: 0.5,
            prior_weight: 0.3,
            upper_step: crate::bbo::UpperStep::Adam,
            prior_form: crate::bbo::PriorForm::FullVector,
            lower_level: LowerLevel::Steps {
                lower_lr: 1e-2,
                lower_steps: 3,
            },
        };
        let mut bbo = GradientBbo::new(net, &s, 0.98).unwrap();
        let mut rng = StdRng::seed_from_u64(2);
        let data = policy_eval::PuddleWorld::default().dataset(256, &mut rng);
        // move ψ away from φ0 (and ω away from its start) so every term of the loss is active
        for _ in 0..5 {
            bbo.update(&mut || Batch::sample(&data, 64, &mut rng, &device));
        }
        let b = Batch::sample(&data, 64, &mut rng, &device);
        let psi = bbo.operator().theta();
        let grad = bbo
            .operator()
            .grads(bbo.loss_at(&psi, &b).backward())
            .to_vec();
        let psi = psi.detach();
        for k in 0..3 {
            let dir = relu_net(100 + k).theta().detach();
            let dv = dir.to_vec();
            let analytic: f64 = grad
                .iter()
                .zip(&dv)
                .map(|(g, d)| (*g as f64) * (*d as f64))
                .sum();
            let h = 1e-2;
            let l = |k: f64| bbo.loss_at(&psi.axpy(k * h, &dir), &b).into_scalar::<f32>() as f64;
            let fd = (l(1.0) - l(-1.0)) / (2.0 * h);
            assert!(
                (fd - analytic).abs() < 2e-2 * (1.0 + analytic.abs()),
                "direction {k}: finite differences {fd} vs autodiff {analytic}"
            );
        }
    }

    /// Networks have no exact lower level: the learner refuses it instead of running.
    #[test]
    fn network_learner_rejects_the_exact_lower_level() {
        let device = Device::flex().autodiff();
        let net = ValueNetConfig::new(2).with_hidden(4).init(&device);
        let s = GradientBboSettings {
            upper_lr: 0.1,
            prior_weight: 0.0,
            upper_step: crate::bbo::UpperStep::Adam,
            prior_form: crate::bbo::PriorForm::FullVector,
            lower_level: LowerLevel::ExactMap,
        };
        let e = GradientBbo::new(net, &s, 0.98)
            .err()
            .expect("exact_map is refused");
        assert!(e.to_string().contains("triangle"), "{e}");
    }

    /// The triangle's exact lower level finds the global minimiser of the operator loss: no
    /// point of a 100x finer scan over ±300 around ω (with and without the prior) does better.
    #[test]
    fn triangle_exact_map_is_the_global_minimiser() {
        let gamma = 0.9;
        for (omega, prior) in [(0.0, 0.0), (-37.3, 0.0), (12.0, 1.0), (-250.0, 1e-3)] {
            let psi = triangle_map(omega, 0.0, prior, gamma);
            let got = triangle_loss(psi, omega, 0.0, prior, gamma);
            let scan = (0..=60_000)
                .map(|k| omega - 300.0 + 0.01 * k as f64)
                .map(|p| triangle_loss(p, omega, 0.0, prior, gamma))
                .fold(f64::INFINITY, f64::min);
            assert!(
                got <= scan * (1.0 + 1e-9),
                "ω={omega}, prior {prior}: ψ*={psi} has loss {got}, the scan {scan}"
            );
            assert!(
                got < triangle_loss(omega, omega, 0.0, prior, gamma),
                "ω={omega}: ψ = ω is not the MAP here"
            );
        }
    }
}
