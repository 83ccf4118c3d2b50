//! Nonlinear TDC of Bhatnagar et al. (2009): linear TDC (Sutton et al. 2009) on the local
//! linearisation of V̂, i.e. with the features `φ = ∇_θV̂_θ(s)`, `φ' = ∇_θV̂_θ(s')`, plus a
//! correction for the curvature of V̂:
//!
//! ```text
//! δ = r + γ V̂_θ(s') − V̂_θ(s)
//! h = (δ − φᵀw) ∇²V̂_θ(s) w
//! θ ← θ + α [ δ φ − γ φ' (φᵀw) − h ]          (slow timescale)
//! w ← w + β (δ − φᵀw) φ                       (fast timescale)
//! ```
//!
//! (Bhatnagar et al. also project θ onto a compact set; like the thesis' implementation we do
//! not.) `φᵀw` is the network's Jacobian-vector product and `∇²V̂ w` its gradient (the
//! R-operator of [`super::value_net::jvp`]), so the whole θ direction is the gradient of one
//! scalar with stop-gradients, one backward pass:
//! `∇_θ mean[ sg(δ) V̂(s) − γ sg(φᵀw) V̂(s') − sg(δ − φᵀw) (φᵀw)(θ) ]`.
//! Both θ and w go through Adam (A.2.2), w stored as a second network of the same shape.
//! A.2.2: TDC uses tanh (a ReLU network has `∇²V̂ = 0` almost everywhere in the first layer).
use burn::optim::ModuleOptimizer;
use serde::{Deserialize, Serialize};

use super::triangle::{normalised_step, transitions_mean, Features};
use super::value_net::{jvp, Theta, ValueNet};
use super::Batch;
use crate::config::{Checks, Validate};

/// Hyperparameters, the keys of an `algorithm = "tdc"` or `"gtd2"` entry (table A.5 row "TDC";
/// table A.1 for the triangle).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TdcSettings {
    /// β: the fast timescale (w).
    pub fast_lr: f64,
    /// α: the slow timescale (θ).
    pub slow_lr: f64,
}

impl Validate for TdcSettings {
    fn validate(&self, c: &mut Checks) {
        c.range("fast_lr", self.fast_lr, 1e-12, 10.0);
        c.range("slow_lr", self.slow_lr, 1e-12, 10.0);
    }
}

/// Which of the two gradient-TD updates of θ (they share w's update and the correction h).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GradientTd {
    /// `θ ← θ + α[δφ − γφ'(φᵀw) − h]`.
    Tdc,
    /// `θ ← θ + α[(φ − γφ')(φᵀw) − h]` (see [`super::gtd2`]).
    Gtd2,
}

/// The learner: V̂_θ, the auxiliary weights w and their optimisers.
pub struct Tdc {
    theta: ValueNet,
    w: ValueNet,
    theta_optim: ModuleOptimizer,
    w_optim: ModuleOptimizer,
    kind: GradientTd,
    s: TdcSettings,
    gamma: f64,
}

impl Tdc {
    /// θ = `init`, w = 0, discount `gamma`.
    pub fn new(init: ValueNet, kind: GradientTd, s: TdcSettings, gamma: f64) -> Self {
        let zero = init.theta().detach().scale(0.0);
        let w = init.clone().lerp_towards(&zero, 1.0);
        let adam = || models::adam(1e-8);
        Self {
            theta: init,
            w,
            theta_optim: adam(),
            w_optim: adam(),
            kind,
            s,
            gamma,
        }
    }

    /// The value estimate V̂_θ.
    pub fn value(&self) -> &ValueNet {
        &self.theta
    }

    /// The descent directions of θ and w on a batch (the negated ascent directions of the
    /// module doc, means over the batch) and `mean δ²`.
    pub fn directions(&self, b: &Batch) -> (Theta, Theta, f64) {
        let tanh = self.theta.is_tanh();
        let th = self.theta.theta();
        let w = self.w.theta().detach();
        let v = self.theta.forward(b.obs.clone());
        let v_next = self.theta.forward(b.next_obs.clone());
        let gamma_nd = b.not_done.clone().mul_scalar(self.gamma);
        let delta = (b.reward.clone() + gamma_nd.clone() * v_next.clone() - v.clone()).detach();
        let u = jvp(&th, &w, tanh, b.obs.clone()); // φᵀw, differentiable in θ
        let u_sg = u.clone().detach();
        let corr = (delta.clone() - u_sg.clone()).detach(); // δ − φᵀw
        let first = match self.kind {
            GradientTd::Tdc => delta.clone() * v.clone(),
            GradientTd::Gtd2 => u_sg.clone() * v.clone(),
        };
        // ascent objective of θ: its gradient is the θ direction of the doc comment
        let objective = (first - gamma_nd * u_sg * v_next - corr.clone() * u).mean();
        let dir_theta = self.theta.grads(objective.backward());
        // w direction: mean (δ − φᵀw) φ, the gradient of mean sg(δ − φᵀw) V̂(s)
        let dir_w = self
            .theta
            .grads((corr * self.theta.forward(b.obs.clone())).mean().backward());
        let msd = delta.square().mean().into_scalar::<f32>() as f64;
        (dir_theta.scale(-1.0), dir_w.scale(-1.0), msd)
    }

    /// One Adam step of θ and of w along [`Tdc::directions`] on a sampled minibatch.
    /// Returns `mean δ²`.
    pub fn update(&mut self, sample: &mut dyn FnMut() -> Batch) -> f64 {
        let (dir_theta, dir_w, msd) = self.directions(&sample());
        self.theta =
            self.theta
                .clone()
                .step_along(&mut self.theta_optim, self.s.slow_lr, dir_theta);
        self.w = self
            .w
            .clone()
            .step_along(&mut self.w_optim, self.s.fast_lr, dir_w);
        msd
    }

    /// Sets the auxiliary weights w (tests start it away from 0).
    #[cfg(test)]
    pub(crate) fn set_w(&mut self, w: &Theta) {
        let zero = self.w.theta().detach().scale(0.0);
        self.w = self.w.clone().lerp_towards(&zero.axpy(1.0, w), 1.0);
    }
}

/// Both gradient-TD updates on the triangle's scalar model with its closed-form `d²V̂/dω²`
/// (full batch, discount `gamma`): updates `(θ, w)` in place.
///
/// w is fitted by normalised LMS on the features `φ̃ = φ/‖φ‖`, so it stores `w̃ = ‖φ‖ w`; the θ
/// direction is then formed with `w = w̃/‖φ‖` in the doc comment's units (`φᵀw = φ̃ᵀw̃`,
/// `h = (δ − φᵀw) ∇²V̂ w`). Scaling h consistently matters: with `∇²V̂` divided by `‖φ‖` only
/// once, h is out of scale with the other terms and θ stalls at a spurious stationary point
/// (MSE ≈ 0.44). θ takes a normalised step ([`super::triangle`]).
pub fn triangle_step(theta: &mut f64, w: &mut f64, kind: GradientTd, s: &TdcSettings, gamma: f64) {
    let f = Features::at(*theta);
    let g = gamma;
    let w_raw = *w / f.norm;
    let dtheta = transitions_mean(|i, j| {
        let delta = g * f.v[j] - f.v[i];
        let u = f.phi[i] * w_raw;
        let h = (delta - u) * f.hess[i] * w_raw;
        match kind {
            GradientTd::Tdc => delta * f.phi[i] - g * f.phi[j] * u - h,
            GradientTd::Gtd2 => (f.phi[i] - g * f.phi[j]) * u - h,
        }
    });
    let phi_n = f.phi.map(|x| x / f.norm);
    let dw = transitions_mean(|i, j| (g * f.v[j] - f.v[i] - phi_n[i] * *w) * phi_n[i]);
    *theta += normalised_step(s.slow_lr, dtheta);
    *w += s.fast_lr * dw;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bbo::reference::{batch, dot, rel_err, rows, tanh_net, Reference};
    use crate::bbo::value_net::Theta;
    use burn::nn::activation::ActivationConfig;
    use burn::prelude::*;

    /// TDC's and GTD2's θ and w directions against the module doc's formulas computed without
    /// autodiff (an f64 re-implementation of V̂, its gradient φ and the Hessian-vector
    /// product ∇²V̂ w by finite differences), at a non-zero w; and the first Adam step of
    /// each moves every weight by `−lr g / (|g| + ε)`.
    #[test]
    fn tdc_and_gtd2_steps_match_their_closed_forms() {
        for kind in [GradientTd::Tdc, GradientTd::Gtd2] {
            let device = Device::flex().autodiff();
            let net = tanh_net(2, 4, 5, &device);
            let w_net = tanh_net(2, 4, 6, &device);
            let gamma = 0.8;
            let b = batch(5, 9, &device);
            let refn = Reference::of(&net);
            let w: Vec<f64> = Reference::of(&w_net).p.iter().map(|x| 0.5 * x).collect();
            let s = TdcSettings {
                fast_lr: 2e-3,
                slow_lr: 1e-3,
            };
            let mut tdc = Tdc::new(net, kind, s, gamma);
            tdc.set_w(&w_net.theta().scale(0.5));
            let n = rows(&b).len() as f64;
            let dim = refn.p.len();
            let (mut want_t, mut want_w) = (vec![0.0; dim], vec![0.0; dim]);
            for (st, r, nd, s2) in rows(&b) {
                let (phi, phi2) = (refn.grad(&st), refn.grad(&s2));
                let delta = r + gamma * nd * refn.value(&s2) - refn.value(&st);
                let u: f64 = phi.iter().zip(&w).map(|(a, b)| a * b).sum();
                let hw = refn.hvp(&st, &w);
                for k in 0..dim {
                    let h = (delta - u) * hw[k];
                    let ascent = match kind {
                        GradientTd::Tdc => delta * phi[k] - gamma * nd * phi2[k] * u - h,
                        GradientTd::Gtd2 => (phi[k] - gamma * nd * phi2[k]) * u - h,
                    };
                    want_t[k] -= ascent / n;
                    want_w[k] -= (delta - u) * phi[k] / n;
                }
            }
            let (dt, dw, _) = tdc.directions(&b);
            let f = |t: Theta| -> Vec<f64> { t.to_vec().into_iter().map(f64::from).collect() };
            let (got_t, got_w) = (f(dt), f(dw));
            let (et, ew) = (rel_err(&got_t, &want_t), rel_err(&got_w, &want_w));
            assert!(et < 1e-3, "{kind:?} θ direction off by {et}");
            assert!(ew < 1e-3, "{kind:?} w direction off by {ew}");
            let (t0, w0) = (f(tdc.value().theta()), f(tdc.w.theta()));
            tdc.update(&mut || b.clone());
            let (t1, w1) = (f(tdc.value().theta()), f(tdc.w.theta()));
            for (k, g) in want_t.iter().enumerate() {
                let step = -1e-3 * g / (g.abs() + 1e-8);
                assert!((t1[k] - t0[k] - step).abs() < 2e-6, "{kind:?} θ Adam step");
            }
            for (k, g) in want_w.iter().enumerate() {
                let step = -2e-3 * g / (g.abs() + 1e-8);
                assert!((w1[k] - w0[k] - step).abs() < 4e-6, "{kind:?} w Adam step");
            }
        }
    }

    /// With w zero on the first layer, the output layer of the net is a linear value function
    /// `θᵀφ` over the features `φ = [act(W1ᵀs + b1), 1]` and its Hessian term vanishes there,
    /// so its part of each direction must be the linear update of Sutton et al. (2009), which
    /// Bhatnagar et al. (2009) extend: TDC `δφ − γφ'(φᵀw)`, GTD2 `(φ − γφ')(φᵀw)`, and w
    /// `(δ − φᵀw)φ`. The expected values use only the features and these formulas, not V̂'s
    /// gradient.
    #[test]
    fn output_layer_follows_the_linear_tdc_and_gtd2_updates() {
        for kind in [GradientTd::Tdc, GradientTd::Gtd2] {
            let device = Device::flex().autodiff();
            let net = crate::bbo::reference::net(2, 6, ActivationConfig::Relu, 11, &device);
            let gamma = 0.9;
            let b = batch(8, 12, &device);
            let refn = Reference::of(&net);
            let theta = refn.output_layer().to_vec();
            let w_out: Vec<f64> = (0..theta.len()).map(|k| 0.3 - 0.1 * k as f64).collect();
            let w = Theta {
                w1: Tensor::zeros([2, 6], &device),
                b1: Tensor::zeros([6], &device),
                w2: crate::tensors::matrix(
                    w_out[..6].iter().map(|&x| x as f32).collect(),
                    6,
                    1,
                    &device,
                ),
                b2: Tensor::from_floats([w_out[6] as f32], &device),
            };
            let mut tdc = Tdc::new(
                net,
                kind,
                TdcSettings {
                    fast_lr: 1e-3,
                    slow_lr: 1e-3,
                },
                gamma,
            );
            tdc.set_w(&w);
            let n = rows(&b).len() as f64;
            let (mut want_t, mut want_w) = (vec![0.0; 7], vec![0.0; 7]);
            for (s, r, nd, s2) in rows(&b) {
                let (phi, phi2) = (refn.features(&s), refn.features(&s2));
                let delta = r + gamma * nd * dot(&theta, &phi2) - dot(&theta, &phi);
                let u = dot(&phi, &w_out);
                for k in 0..7 {
                    let ascent = match kind {
                        GradientTd::Tdc => delta * phi[k] - gamma * nd * phi2[k] * u,
                        GradientTd::Gtd2 => (phi[k] - gamma * nd * phi2[k]) * u,
                    };
                    want_t[k] -= ascent / n;
                    want_w[k] -= (delta - u) * phi[k] / n;
                }
            }
            let (dt, dw, _) = tdc.directions(&b);
            let out = |t: Theta| -> Vec<f64> {
                t.to_vec()[2 * 6 + 6..]
                    .iter()
                    .map(|&x| f64::from(x))
                    .collect()
            };
            let (et, ew) = (rel_err(&out(dt), &want_t), rel_err(&out(dw), &want_w));
            assert!(et < 1e-4, "{kind:?} linear θ update off by {et}");
            assert!(ew < 1e-4, "{kind:?} linear w update off by {ew}");
        }
    }
}
