//! The value network every method of ch. 3.6.1 shares: one hidden layer (A.2.2: 256 units for
//! Puddle World and Mountain Car, 512 for the pendulum; ReLU, tanh for TDC), Glorot-uniform
//! weights and zero biases (the Keras defaults the thesis' code used).
//!
//! Besides the forward pass it provides what the gradient-TD methods need and burn's
//! first-order autodiff does not give directly: the Jacobian-vector product `∇V̂(s)ᵀw`
//! ([`jvp`]), written out for this network, whose gradient with respect to the parameters is
//! the Hessian-vector product `∇²V̂(s) w` (Pearlmutter's R-operator: `∇_θ(∇_θV̂ᵀw) = ∇²_θV̂ w`
//! for a `w` held fixed).
use burn::module::{Param, ParamId};
use burn::nn::activation::{Activation, ActivationConfig};
use burn::nn::Initializer;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use burn::tensor::Gradients;

use rand::rngs::StdRng;
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::PriorForm;

/// Configuration of a [`ValueNet`].
#[derive(Config, Debug)]
pub struct ValueNetConfig {
    /// Observation size.
    pub d_in: usize,
    /// Hidden units.
    #[config(default = 256)]
    pub hidden: usize,
    /// Hidden activation: ReLU or tanh (others are rejected by [`ValueNetConfig::init`]).
    #[config(default = "ActivationConfig::Relu")]
    pub activation: ActivationConfig,
}

/// `V̂(s) = w2ᵀ σ(W1ᵀ s + b1) + b2`.
#[derive(Module, Debug)]
pub struct ValueNet {
    /// `[d_in, hidden]`.
    pub w1: Param<Tensor<2>>,
    /// `[hidden]`.
    pub b1: Param<Tensor<1>>,
    /// `[hidden, 1]`.
    pub w2: Param<Tensor<2>>,
    /// `[1]`.
    pub b2: Param<Tensor<1>>,
    /// σ.
    pub activation: Activation,
}

impl ValueNetConfig {
    /// Glorot-uniform weights, zero biases, on `device`.
    ///
    /// # Panics
    /// If the activation is neither ReLU nor tanh (the R-operator needs σ').
    pub fn init(&self, device: &Device) -> ValueNet {
        assert!(
            matches!(
                self.activation,
                ActivationConfig::Relu | ActivationConfig::Tanh
            ),
            "ValueNet: ReLU or tanh only"
        );
        let glorot = Initializer::XavierUniform { gain: 1.0 };
        ValueNet {
            w1: glorot.init_with(
                [self.d_in, self.hidden],
                Some(self.d_in),
                Some(self.hidden),
                device,
            ),
            b1: Param::from_tensor(Tensor::zeros([self.hidden], device)),
            w2: glorot.init_with([self.hidden, 1], Some(self.hidden), Some(1), device),
            b2: Param::from_tensor(Tensor::zeros([1], device)),
            activation: self.activation.init(device),
        }
    }
}

/// The network's parameters (or a direction in parameter space) as plain tensors.
#[derive(Clone, Debug)]
pub struct Theta {
    /// `[d_in, hidden]`.
    pub w1: Tensor<2>,
    /// `[hidden]`.
    pub b1: Tensor<1>,
    /// `[hidden, 1]`.
    pub w2: Tensor<2>,
    /// `[1]`.
    pub b2: Tensor<1>,
}

impl Theta {
    /// `self + k·o`.
    pub fn axpy(&self, k: f64, o: &Theta) -> Theta {
        Theta {
            w1: self.w1.clone() + o.w1.clone().mul_scalar(k),
            b1: self.b1.clone() + o.b1.clone().mul_scalar(k),
            w2: self.w2.clone() + o.w2.clone().mul_scalar(k),
            b2: self.b2.clone() + o.b2.clone().mul_scalar(k),
        }
    }
    /// `k·self`.
    pub fn scale(&self, k: f64) -> Theta {
        Theta {
            w1: self.w1.clone().mul_scalar(k),
            b1: self.b1.clone().mul_scalar(k),
            w2: self.w2.clone().mul_scalar(k),
            b2: self.b2.clone().mul_scalar(k),
        }
    }
    /// Every tensor detached from the autodiff graph.
    pub fn detach(&self) -> Theta {
        Theta {
            w1: self.w1.clone().detach(),
            b1: self.b1.clone().detach(),
            w2: self.w2.clone().detach(),
            b2: self.b2.clone().detach(),
        }
    }
    /// The Gaussian prior's negative log density up to its weight: the squared distance of
    /// `self` from `o` in the given form.
    pub fn prior_loss(&self, o: &Theta, form: PriorForm) -> Tensor<1> {
        let sq = |p: Tensor<2>, q: Tensor<2>| {
            let d = (p - q).square();
            match form {
                PriorForm::FullVector => d.sum(),
                PriorForm::PerTensorMean => d.mean(),
            }
        };
        let sq1 = |p: Tensor<1>, q: Tensor<1>| sq(p.unsqueeze(), q.unsqueeze());
        sq(self.w1.clone(), o.w1.clone())
            + sq1(self.b1.clone(), o.b1.clone())
            + sq(self.w2.clone(), o.w2.clone())
            + sq1(self.b2.clone(), o.b2.clone())
    }
    /// Values as flat `f32`s, in the order w1, b1, w2, b2.
    pub fn to_vec(&self) -> Vec<f32> {
        let mut v = crate::tensors::to_vec(self.w1.clone());
        v.extend(crate::tensors::to_vec(self.b1.clone()));
        v.extend(crate::tensors::to_vec(self.w2.clone()));
        v.extend(crate::tensors::to_vec(self.b2.clone()));
        v
    }
}

/// `tanh z = 1 − 2 / (e^{2z} + 1)`: the same function (and, through autodiff, derivative),
/// several times faster on burn-flex than its `tanh` kernel at these sizes (measured:
/// TDC 68 → 34 ms per step in the dev profile on this 2-core machine).
fn fast_tanh<const D: usize>(z: Tensor<D>) -> Tensor<D> {
    z.mul_scalar(2.0)
        .exp()
        .add_scalar(1.0)
        .recip()
        .mul_scalar(-2.0)
        .add_scalar(1.0)
}

fn tanh_of(act: &Activation) -> bool {
    matches!(act, Activation::Tanh(_))
}

/// `V̂_θ(x)`.
///
/// # Shapes
/// - `x`: `[batch, d_in]` -> `[batch, 1]`
pub fn forward(th: &Theta, tanh: bool, x: Tensor<2>) -> Tensor<2> {
    let z = x.matmul(th.w1.clone()) + th.b1.clone().unsqueeze::<2>();
    let h = if tanh {
        fast_tanh(z)
    } else {
        burn::tensor::activation::relu(z)
    };
    h.matmul(th.w2.clone()) + th.b2.clone().unsqueeze::<2>()
}

/// The Jacobian-vector product `∇_θV̂_θ(x)ᵀ d` per row (the R-operator of the forward pass):
/// `u = σ(z)ᵀd_w2 + (σ'(z) ⊙ (xᵀd_W1 + d_b1))ᵀ w2 + d_b2`, `z = W1ᵀx + b1`.
/// Differentiable in `th` (not in `d`): its gradient is `∇²V̂ d` (for ReLU σ'' = 0 a.e.).
///
/// # Shapes
/// - `x`: `[batch, d_in]` -> `[batch, 1]`
pub fn jvp(th: &Theta, d: &Theta, tanh: bool, x: Tensor<2>) -> Tensor<2> {
    let z = x.clone().matmul(th.w1.clone()) + th.b1.clone().unsqueeze::<2>();
    let (h, dh) = if tanh {
        let h = fast_tanh(z);
        (h.clone(), h.square().neg().add_scalar(1.0))
    } else {
        (
            burn::tensor::activation::relu(z.clone()),
            z.greater_elem(0.0).float(),
        )
    };
    let dz = x.matmul(d.w1.clone()) + d.b1.clone().unsqueeze::<2>();
    h.matmul(d.w2.clone()) + (dh * dz).matmul(th.w2.clone()) + d.b2.clone().unsqueeze::<2>()
}

/// The network's sizes and activation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Geometry {
    /// Input size.
    pub d: usize,
    /// Hidden units.
    pub h: usize,
    /// tanh (else ReLU).
    pub tanh: bool,
}

impl Geometry {
    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.d * self.h + 2 * self.h + 1
    }
    /// Never (a net has at least its output bias).
    pub fn is_empty(&self) -> bool {
        false
    }
    pub(crate) fn split<'a>(&self, p: &'a [f32]) -> (&'a [f32], &'a [f32], &'a [f32], f32) {
        let (w1, rest) = p.split_at(self.d * self.h);
        let (b1, rest) = rest.split_at(self.h);
        let (w2, b2) = rest.split_at(self.h);
        (w1, b1, w2, b2[0])
    }
    pub(crate) fn split_mut<'a>(
        &self,
        p: &'a mut [f32],
    ) -> (&'a mut [f32], &'a mut [f32], &'a mut [f32], &'a mut f32) {
        let (w1, rest) = p.split_at_mut(self.d * self.h);
        let (b1, rest) = rest.split_at_mut(self.h);
        let (w2, b2) = rest.split_at_mut(self.h);
        (w1, b1, w2, &mut b2[0])
    }
    /// Glorot-uniform weights (bound `√(6/(fan_in + fan_out))`, the Keras default the thesis'
    /// code used, A.2.2) and zero biases, drawn from `rng`.
    pub fn glorot(&self, rng: &mut StdRng) -> Vec<f32> {
        let mut p = vec![0.0; self.len()];
        let (w1, _, w2, _) = self.split_mut(&mut p);
        let a1 = (6.0 / (self.d + self.h) as f64).sqrt() as f32;
        w1.iter_mut().for_each(|w| *w = rng.random_range(-a1..a1));
        let a2 = (6.0 / (self.h + 1) as f64).sqrt() as f32;
        w2.iter_mut().for_each(|w| *w = rng.random_range(-a2..a2));
        p
    }
}

impl ValueNet {
    /// The network of geometry `g` with flat parameters `p` (in [`Theta::to_vec`]'s order).
    pub fn from_flat(g: &Geometry, p: &[f32], device: &Device) -> ValueNet {
        assert_eq!(p.len(), g.len(), "ValueNet::from_flat: parameter count");
        let (d, h) = (g.d, g.h);
        let v1 = |r: std::ops::Range<usize>| Tensor::<1>::from_floats(&p[r], device);
        let act = if g.tanh {
            ActivationConfig::Tanh
        } else {
            ActivationConfig::Relu
        };
        ValueNet {
            w1: Param::from_tensor(v1(0..d * h).reshape([d, h])),
            b1: Param::from_tensor(v1(d * h..d * h + h)),
            w2: Param::from_tensor(v1(d * h + h..d * h + 2 * h).reshape([h, 1])),
            b2: Param::from_tensor(v1(d * h + 2 * h..d * h + 2 * h + 1)),
            activation: act.init(device),
        }
    }

    /// Whether σ is tanh.
    pub fn is_tanh(&self) -> bool {
        tanh_of(&self.activation)
    }

    /// The parameters as tensors (tracked by autodiff on an autodiff device).
    pub fn theta(&self) -> Theta {
        Theta {
            w1: self.w1.val(),
            b1: self.b1.val(),
            w2: self.w2.val(),
            b2: self.b2.val(),
        }
    }

    /// # Shapes
    /// - `x`: `[batch, d_in]` -> `[batch, 1]`
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        forward(&self.theta(), self.is_tanh(), x)
    }

    /// The gradient of a backward pass with respect to this network's parameters (zeros for
    /// a parameter the loss does not reach).
    pub fn grads(&self, grads: Gradients) -> Theta {
        let mut g = GradientsParams::from_grads(grads, self);
        let th = self.theta().detach();
        Theta {
            w1: g.remove(self.w1.id).unwrap_or_else(|| th.w1.zeros_like()),
            b1: g.remove(self.b1.id).unwrap_or_else(|| th.b1.zeros_like()),
            w2: g.remove(self.w2.id).unwrap_or_else(|| th.w2.zeros_like()),
            b2: g.remove(self.b2.id).unwrap_or_else(|| th.b2.zeros_like()),
        }
    }

    fn ids(&self) -> [ParamId; 4] {
        [self.w1.id, self.b1.id, self.w2.id, self.b2.id]
    }

    /// One optimiser step along `-descent` (i.e. `descent` is used as the gradient): how the
    /// TD-family updates, which are not gradients of any loss, go through Adam.
    pub fn step_along(self, optim: &mut ModuleOptimizer, lr: f64, descent: Theta) -> Self {
        let [i1, i2, i3, i4] = self.ids();
        let mut g = GradientsParams::new();
        g.register(i1, descent.w1.detach());
        g.register(i2, descent.b1.detach());
        g.register(i3, descent.w2.detach());
        g.register(i4, descent.b2.detach());
        optim.step(lr, self, g)
    }

    /// Moves the parameters to `self + k (target − self)` (keeping parameter ids, so an
    /// optimiser's state stays attached): eq. 3.28's slow update.
    pub fn lerp_towards(self, target: &Theta, k: f64) -> Self {
        let t = target.detach();
        // on the inner backend, so the result is a fresh leaf that can track gradients again
        let mix = |p: Tensor<2>, q: Tensor<2>| {
            let (p, q) = (p.inner(), q.inner());
            Tensor::from_inner(p.clone() + (q - p).mul_scalar(k)).require_grad()
        };
        let mix1 = |p: Tensor<1>, q: Tensor<1>| {
            let (p, q) = (p.inner(), q.inner());
            Tensor::from_inner(p.clone() + (q - p).mul_scalar(k)).require_grad()
        };
        ValueNet {
            w1: self.w1.map(|p| mix(p, t.w1)),
            b1: self.b1.map(|p| mix1(p, t.b1)),
            w2: self.w2.map(|p| mix(p, t.w2)),
            b2: self.b2.map(|p| mix1(p, t.b2)),
            activation: self.activation,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn net(tanh: bool) -> (ValueNet, Device) {
        let d = Device::flex().autodiff();
        d.seed(5);
        let act = if tanh {
            ActivationConfig::Tanh
        } else {
            ActivationConfig::Relu
        };
        (
            ValueNetConfig::new(3)
                .with_hidden(16)
                .with_activation(act)
                .init(&d),
            d,
        )
    }

    fn leaf<const D: usize>(t: Tensor<D>) -> Tensor<D> {
        Tensor::from_inner(t.inner()).require_grad()
    }

    fn grad_of_sum_v(net: &ValueNet, x: Tensor<2>) -> Vec<f32> {
        net.grads(net.forward(x).sum().backward()).to_vec()
    }

    /// Pearlmutter's R-operator (gradient of the JVP) equals central differences of two burn
    /// gradients, `(∇V̂(θ + hd) − ∇V̂(θ − hd)) / 2h`, for tanh; and the JVP itself equals the
    /// directional derivative of V̂.
    #[test]
    fn hessian_vector_product_matches_differences_of_gradients() {
        let (n, dev) = net(true);
        let x = Tensor::<2>::from_floats([[0.3, -0.7, 0.5], [-0.2, 0.1, 0.9]], &dev);
        let d = n
            .theta()
            .detach()
            .scale(0.0)
            .axpy(1.0, &n.theta().detach().scale(0.7)); // a direction of θ's shape
        let d = Theta {
            w2: d.w2.neg(),
            ..d
        };
        // R-operator
        let th = n.theta();
        let hv = n
            .grads(jvp(&th, &d, true, x.clone()).sum().backward())
            .to_vec();
        // central differences of gradients
        let fd = gradient_differences(&n, &d, 1e-2, ActivationConfig::Tanh, &x, &dev);
        let mut worst = 0.0f64;
        for (f, h) in fd.iter().zip(&hv) {
            worst = worst.max((f - *h as f64).abs() / (1e-2 + f.abs()));
        }
        assert!(
            worst < 2e-2,
            "R-operator vs differences of gradients: worst relative error {worst}"
        );
        // the JVP is the directional derivative
        let u: f32 = jvp(&n.theta().detach(), &d, true, x.clone())
            .sum()
            .into_scalar::<f32>();
        let f = |k: f64| {
            forward(&n.theta().detach().axpy(k, &d), true, x.clone())
                .sum()
                .into_scalar::<f32>() as f64
        };
        let fd = (f(1e-2) - f(-1e-2)) / 2e-2;
        assert!(
            (fd - u as f64).abs() < 1e-2 * (1.0 + fd.abs()),
            "jvp {u} vs {fd}"
        );
    }

    /// Central differences along `d` of the gradient of `Σ V̂(x)`: `(∇(θ + hd) − ∇(θ − hd))/2h`.
    fn gradient_differences(
        n: &ValueNet,
        d: &Theta,
        h: f64,
        activation: ActivationConfig,
        x: &Tensor<2>,
        dev: &Device,
    ) -> Vec<f64> {
        let g = |k: f64| {
            let t = n.theta().detach().axpy(k * h, d);
            grad_of_sum_v(&net_at(t, activation.clone(), dev), x.clone())
        };
        let (gp, gm) = (g(1.0), g(-1.0));
        gp.iter()
            .zip(&gm)
            .map(|(p, m)| (p - m) as f64 / (2.0 * h))
            .collect()
    }

    /// A network with parameters `t` (leaves, so burn can differentiate it again).
    fn net_at(t: Theta, activation: ActivationConfig, dev: &Device) -> ValueNet {
        ValueNet {
            w1: Param::from_tensor(leaf(t.w1)),
            b1: Param::from_tensor(leaf(t.b1)),
            w2: Param::from_tensor(leaf(t.w2)),
            b2: Param::from_tensor(leaf(t.b2)),
            activation: activation.init(dev),
        }
    }

    /// ReLU: the R-operator keeps only the cross terms (σ'' = 0), and it still matches central
    /// differences of gradients away from kinks.
    #[test]
    fn relu_hessian_vector_product_matches_differences_of_gradients() {
        let (n, dev) = net(false);
        let x = Tensor::<2>::from_floats([[0.3, -0.7, 0.5]], &dev);
        let d = n.theta().detach().scale(0.5);
        let hv = n
            .grads(jvp(&n.theta(), &d, false, x.clone()).sum().backward())
            .to_vec();
        let fds = gradient_differences(&n, &d, 1e-4, ActivationConfig::Relu, &x, &dev);
        for (i, &fd) in fds.iter().enumerate() {
            assert!(
                (fd - hv[i] as f64).abs() < 2e-2 * (1.0 + fd.abs()),
                "param {i}: fd {fd} vs R-op {}",
                hv[i]
            );
        }
    }

    #[test]
    fn lerp_keeps_ids_and_moves_a_fraction() {
        let (a, dev) = net(false);
        dev.seed(9);
        let b = ValueNetConfig::new(3).with_hidden(16).init(&dev);
        let id = a.w1.id;
        let (va, vb) = (a.theta().to_vec(), b.theta().to_vec());
        let c = a.lerp_towards(&b.theta(), 0.25);
        assert_eq!(c.w1.id, id);
        let vc = c.theta().to_vec();
        for i in 0..va.len() {
            assert!((vc[i] - (va[i] + 0.25 * (vb[i] - va[i]))).abs() < 1e-6);
        }
    }
}
