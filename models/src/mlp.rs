//! A fully connected network: `d_in -> hidden... -> d_out`, one activation between layers.
use burn::nn::activation::{Activation, ActivationConfig};
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;

use crate::fused;

/// Configuration of an [`Mlp`].
#[derive(Config, Debug)]
pub struct MlpConfig {
    /// Input features.
    pub d_in: usize,
    /// Output features.
    pub d_out: usize,
    /// Hidden layer widths (table A.6: `[256, 256]`).
    #[config(default = "vec![256, 256]")]
    pub hidden: Vec<usize>,
    /// Activation between layers (none after the last).
    #[config(default = "ActivationConfig::Relu")]
    pub activation: ActivationConfig,
}

/// A multilayer perceptron.
#[derive(Module, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
    activation: Activation,
}

impl MlpConfig {
    /// `members` independent networks of this shape, batched.
    pub fn ensemble(self, members: usize) -> crate::EnsembleMlpConfig {
        crate::EnsembleMlpConfig::new(members, self)
    }

    /// Builds the network on `device` (burn's default Kaiming-uniform weights).
    pub fn init(&self, device: &Device) -> Mlp {
        let layers = layer_shapes(self.d_in, &self.hidden, self.d_out)
            .into_iter()
            .map(|(i, o)| LinearConfig::new(i, o).init(device))
            .collect();
        Mlp {
            layers,
            activation: self.activation.init(device),
        }
    }
}

impl Mlp {
    /// # Shapes
    /// - `x`: `[batch, d_in]` -> `[batch, d_out]`
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        chain(&self.layers, &self.activation, x, |l| {
            let w = l.weight.val();
            let n = w.dims()[1];
            let b = match &l.bias {
                Some(b) => b.val().reshape([1, n]),
                None => Tensor::zeros([1, n], &w.device()),
            };
            (w, b)
        })
    }

    /// An MLP from given layers (tests, weight surgery).
    pub fn from_layers(layers: Vec<Linear>, activation: ActivationConfig, device: &Device) -> Self {
        Mlp {
            layers,
            activation: activation.init(device),
        }
    }

    /// The weight of layer `i` (tests, analysis).
    pub fn layers_weight(&self, i: usize) -> Tensor<2> {
        self.layers[i].weight.val()
    }

    /// Number of linear layers.
    pub fn depth(&self) -> usize {
        self.layers.len()
    }
}

/// `(in, out)` of every layer of a stack `d_in -> hidden... -> d_out`.
pub(crate) fn layer_shapes(d_in: usize, hidden: &[usize], d_out: usize) -> Vec<(usize, usize)> {
    let widths: Vec<usize> = std::iter::once(d_in)
        .chain(hidden.iter().copied())
        .chain(std::iter::once(d_out))
        .collect();
    widths.windows(2).map(|w| (w[0], w[1])).collect()
}

/// Applies `layers` in order (`params` gives one's weight and bias, `[.., k, n]` and
/// `[.., 1, n]`) with `activation` between them, none after the last. Each layer is one
/// [`fused::linear`]; a ReLU goes into it, any other activation runs after it.
pub(crate) fn chain<L, const D: usize>(
    layers: &[L],
    activation: &Activation,
    x: Tensor<D>,
    params: impl Fn(&L) -> (Tensor<D>, Tensor<D>),
) -> Tensor<D> {
    let last = layers.len() - 1;
    let relu = matches!(activation, Activation::Relu(_));
    layers.iter().enumerate().fold(x, |h, (i, layer)| {
        let (w, b) = params(layer);
        match (i < last, relu) {
            (true, true) => fused::linear(h, w, b, true),
            (true, false) => activation.forward(fused::linear(h, w, b, false)),
            (false, _) => fused::linear(h, w, b, false),
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_device;

    #[test]
    fn output_shape_and_parameter_count() {
        let d = test_device();
        let m = MlpConfig::new(10, 1).init(&d);
        let y = m.forward(Tensor::zeros([7, 10], &d));
        assert_eq!(y.dims(), [7, 1]);
        assert_eq!(m.num_params(), 10 * 256 + 256 + 256 * 256 + 256 + 256 + 1);
    }

    /// The gradient of a scalar loss through the stack matches central finite differences.
    #[test]
    fn input_gradient_matches_finite_differences() {
        let d = test_device().autodiff();
        d.seed(3);
        let m = MlpConfig::new(3, 1)
            .with_hidden(vec![8])
            .with_activation(ActivationConfig::Tanh)
            .init(&d);
        let x0 = [0.3f32, -0.2, 0.5];
        let x = Tensor::<2>::from_floats([x0], &d).require_grad();
        let y = m.forward(x.clone()).sum();
        let g = y.backward();
        let grad: Vec<f32> = x.grad(&g).unwrap().into_data().try_to_vec::<f32>().unwrap();
        let f = |v: [f32; 3]| -> f64 {
            m.forward(Tensor::<2>::from_floats([v], &d))
                .into_scalar::<f32>() as f64
        };
        for i in 0..3 {
            let (mut p, mut q) = (x0, x0);
            let h = 1e-2;
            p[i] += h;
            q[i] -= h;
            let fd = (f(p) - f(q)) / (2.0 * h as f64);
            assert!(
                (fd - grad[i] as f64).abs() < 1e-3,
                "dim {i}: fd {fd} vs autodiff {}",
                grad[i]
            );
        }
    }
}
