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
//! Neural networks: the fast step is an Adam step on the negative log posterior
//! `mean (y − B̂_ψ(s))² + prior_weight · Σ_tensors mean (ψ − φ0)²` (per-tensor means, as in the
//! thesis' TensorFlow code), the slow step is eq. 3.28 verbatim (a Polyak step in parameter
//! space). The scalar triangle model takes normalised gradient steps, or solves its lower level
//! exactly ([`triangle_step`]).
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;

use envs::policy_eval::tsitsiklis::{spiral, EPSILON};

use super::triangle::{normalised_step, transitions_mean, Features};
use super::value_net::{Theta, ValueNet};
use super::{Batch, LowerLevel};

/// Hyperparameters (table A.5 rows "Gradient BBO w/ and w/o prior"; table A.1 for the triangle).
#[derive(Clone, Debug)]
pub struct GradientBboSettings {
    /// Discount γ.
    pub gamma: f64,
    /// α: learning rate of the fast (lower-level, ψ) update.
    pub lower_lr: f64,
    /// β: step of the slow (upper-level, ω) update.
    pub upper_lr: f64,
    /// `σ²/σ0²`: weight of the Gaussian prior centred at φ0; 0 disables it.
    pub prior_weight: f64,
    /// Fast steps per slow step.
    pub lower_steps: usize,
    /// How the lower-level problem is solved: `lower_steps` gradient steps, or exactly
    /// (the triangle's scalar model only).
    pub lower_level: LowerLevel,
}

/// The learner: B̂_ψ, V̂_ω, the prior mean φ0 and ψ's optimiser.
pub struct GradientBbo {
    psi: ValueNet,
    omega: ValueNet,
    phi0: Theta,
    optim: ModuleOptimizer,
    s: GradientBboSettings,
}

impl GradientBbo {
    /// ψ = ω = φ0 = `init`.
    pub fn new(init: ValueNet, s: GradientBboSettings) -> Self {
        let phi0 = init.theta().detach();
        Self {
            psi: init.clone(),
            omega: init,
            phi0,
            optim: AdamConfig::new().with_epsilon(1e-8).init(),
            s,
        }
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
        let y = (b.reward.clone()
            + b.not_done.clone()
                * self
                    .omega
                    .forward(b.next_obs.clone())
                    .mul_scalar(self.s.gamma))
        .detach();
        let nll = (y - super::value_net::forward(psi, self.psi.is_tanh(), b.obs.clone()))
            .square()
            .mean();
        if self.s.prior_weight > 0.0 {
            nll + psi.prior_loss(&self.phi0).mul_scalar(self.s.prior_weight)
        } else {
            nll
        }
    }

    /// One training step: `lower_steps` fast steps (eq. 3.27), then one slow step (eq. 3.28).
    /// Returns the last fast loss.
    pub fn update(&mut self, sample: &mut dyn FnMut() -> Batch) -> f64 {
        let mut last = 0.0;
        for _ in 0..self.s.lower_steps {
            let b = sample();
            let loss = self.loss(&b);
            last = loss.clone().detach().into_scalar::<f32>() as f64;
            let grads = GradientsParams::from_grads(loss.backward(), &self.psi);
            self.psi = self.optim.step(self.s.lower_lr, self.psi.clone(), grads);
        }
        // slow: ω ← ω + β(ψ − ω)
        self.omega = self
            .omega
            .clone()
            .lerp_towards(&self.psi.theta(), self.s.upper_lr);
        last
    }
}

/// Eq. 3.27-3.28 on the triangle's scalar model (full batch of its six transitions, reward 0):
/// updates `(ψ, ω)` in place.
///
/// - [`LowerLevel::Steps`]: `lower_steps` normalised gradient steps of ψ (eq. 3.27, see
///   [`super::triangle`]). On the spiral these track the *local* optimum of the lower-level
///   loss next to ω, and that lies on TD(0)'s side: `∂L/∂ψ` at `ψ = ω` is `−E[δ ∂V̂/∂ω] < 0`
///   for every ω (the one-sign test of `tests/bbo.rs`), so ω follows ψ upwards and diverges.
/// - [`LowerLevel::ExactMap`]: ψ is the global minimiser `ψ* ∈ argmin L(ψ; ω)` of the bi-level
///   problem that eq. 3.10 approximates (§3.4.1), found by [`triangle_map`]. The target
///   `γPV̂_ω` is the spiral shrunk by `γ|λ(P)| = 0.45`, so ψ* sits about 80 below ω (11 windings)
///   and ω converges to `V̂ = 0`.
pub fn triangle_step(psi: &mut f64, omega: &mut f64, phi0: f64, s: &GradientBboSettings) {
    match s.lower_level {
        LowerLevel::Steps => {
            let fo = Features::at(*omega);
            for _ in 0..s.lower_steps {
                let fp = Features::at(*psi);
                let d = transitions_mean(|i, j| (s.gamma * fo.v[j] - fp.v[i]) * fp.phi[i])
                    - s.prior_weight * (*psi - phi0);
                *psi += normalised_step(s.lower_lr, d);
            }
        }
        LowerLevel::ExactMap => *psi = triangle_map(*omega, phi0, s),
    }
    // slow step, eq. 3.28
    *omega += s.upper_lr * (*psi - *omega);
}

/// The negative log posterior of the triangle's operator parameter ψ given targets from ω:
/// `½ E[(γ V̂_ω(s') − V̂_ψ(s))²] + ½ (σ²/σ0²)(ψ − φ0)²` (eq. 3.27 is its gradient step).
pub fn triangle_loss(psi: f64, omega: f64, phi0: f64, s: &GradientBboSettings) -> f64 {
    let target = spiral(omega).v.map(|v| s.gamma * v);
    loss_against(psi, &target, phi0, s)
}

fn loss_against(psi: f64, target: &[f64; 3], phi0: f64, s: &GradientBboSettings) -> f64 {
    let vp = spiral(psi).v;
    0.5 * transitions_mean(|i, j| (target[j] - vp[i]).powi(2))
        + 0.5 * s.prior_weight * (psi - phi0).powi(2)
}

/// The global minimiser of [`triangle_loss`] over ψ: a scan at a quarter of a unit (a winding
/// of the spiral is `2π/λ ≈ 7.3` long, each basin ≈ 3.6 wide) over `ω ± 2/ε` (any shrink of the
/// target down to `e^{-2}`; φ0 ± 2/ε too when the prior is on), then golden-section search in
/// the best cell. Ties keep ψ = ω, so ω stops once the values underflow.
pub fn triangle_map(omega: f64, phi0: f64, s: &GradientBboSettings) -> f64 {
    let target = spiral(omega).v.map(|v| s.gamma * v);
    let loss = |p: f64| loss_against(p, &target, phi0, s);
    let span = 2.0 / EPSILON;
    let (lo, hi) = if s.prior_weight > 0.0 {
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
