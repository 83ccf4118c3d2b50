//! A batched ensemble of MLPs: one set of weights with a leading member dimension and batched
//! matmuls, so L critics cost a few large tensor ops instead of L small ones (the RP-BBAC
//! ensemble of thesis algorithm 1).
use burn::module::Param;
use burn::nn::activation::Activation;
use burn::nn::Initializer;
use burn::prelude::*;

use crate::mlp::{chain, layer_shapes};
use crate::MlpConfig;

/// Configuration of an [`EnsembleMlp`]: `members` independent networks of one [`MlpConfig`]
/// (made by [`MlpConfig::ensemble`]).
#[derive(Config, Debug)]
pub struct EnsembleMlpConfig {
    /// Ensemble members `L`.
    pub members: usize,
    /// Every member's shape.
    pub mlp: MlpConfig,
}

/// `L` linear layers stored as one `[L, d_in, d_out]` weight and one `[L, 1, d_out]` bias.
#[derive(Module, Debug)]
pub struct EnsembleLinear {
    /// Weights // [members, d_in, d_out]
    pub weight: Param<Tensor<3>>,
    /// Biases // [members, 1, d_out]
    pub bias: Param<Tensor<3>>,
}

impl EnsembleLinear {
    /// Each member initialised like burn's `LinearConfig` default (Kaiming uniform, gain 1/√3).
    pub fn new(members: usize, d_in: usize, d_out: usize, device: &Device) -> Self {
        let init = Initializer::KaimingUniform {
            gain: 1.0 / 3.0f64.sqrt(),
            fan_out_only: false,
        };
        Self {
            weight: init.init_with([members, d_in, d_out], Some(d_in), Some(d_out), device),
            bias: init.init_with([members, 1, d_out], Some(d_in), Some(d_out), device),
        }
    }

    /// # Shapes
    /// - `x`: `[members, batch, d_in]` -> `[members, batch, d_out]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [l, d_in, _] = self.weight.dims();
        assert_eq!(
            (x.dims()[0], x.dims()[2]),
            (l, d_in),
            "EnsembleLinear: input {:?}, weight {:?}",
            x.dims(),
            self.weight.dims()
        );
        crate::fused::linear(x, self.weight.val(), self.bias.val(), false)
    }

    /// Weight and bias as [`chain`] takes them.
    fn params(&self) -> (Tensor<3>, Tensor<3>) {
        (self.weight.val(), self.bias.val())
    }
}

/// The ensemble.
#[derive(Module, Debug)]
pub struct EnsembleMlp {
    layers: Vec<EnsembleLinear>,
    activation: Activation,
}

impl EnsembleMlpConfig {
    /// Builds the ensemble on `device`.
    pub fn init(&self, device: &Device) -> EnsembleMlp {
        let m = &self.mlp;
        let layers = layer_shapes(m.d_in, &m.hidden, m.d_out)
            .into_iter()
            .map(|(i, o)| EnsembleLinear::new(self.members, i, o, device))
            .collect();
        EnsembleMlp {
            layers,
            activation: m.activation.init(device),
        }
    }
}

impl EnsembleMlp {
    /// Every member on its own input.
    ///
    /// # Shapes
    /// - `x`: `[members, batch, d_in]` -> `[members, batch, d_out]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        chain(&self.layers, &self.activation, x, EnsembleLinear::params)
    }

    /// Every member on the same input.
    ///
    /// # Shapes
    /// - `x`: `[batch, d_in]` -> `[members, batch, d_out]`
    pub fn forward_shared(&self, x: Tensor<2>) -> Tensor<3> {
        let [b, d] = x.dims();
        self.forward(x.reshape([1, b, d]).repeat_dim(0, self.members()))
    }

    /// Every member on `[x_n, a_{n·k+j}]` for `j < k`: each row of `x` beside `k` rows of
    /// `a`, as `forward_shared` on `x`'s rows repeated `k` times and concatenated with `a`,
    /// but with `x`'s part of the first layer computed once per row of `x` and broadcast over
    /// its `k` partners (a critic valuing `k` actions per state: `k`× fewer first-layer
    /// products on the state, no repeated copy of it).
    ///
    /// # Shapes
    /// - `x`: `[n, d_x]`, `a`: `[n·k, d_in − d_x]` -> `[members, n·k, d_out]`
    pub fn forward_shared_repeated(&self, x: Tensor<2>, a: Tensor<2>, k: usize) -> Tensor<3> {
        let l = self.members();
        let ([n, dx], [na, da]) = (x.dims(), a.dims());
        let first = &self.layers[0];
        let [_, d_in, h] = first.weight.dims();
        assert!(
            na == n * k && dx + da == d_in,
            "forward_shared_repeated: x {:?}, a {:?}, k {k}, first layer {:?}",
            x.dims(),
            a.dims(),
            first.weight.dims()
        );
        let w = first.weight.val();
        let wx = w.clone().slice([0..l, 0..dx, 0..h]);
        let wa = w.slice([0..l, dx..d_in, 0..h]);
        let px = crate::fused::linear(
            x.reshape([1, n, dx]).repeat_dim(0, l),
            wx,
            first.bias.val(),
            false,
        ); // [l, n, h]
        let pa = a.reshape([1, na, da]).repeat_dim(0, l).matmul(wa); // [l, n·k, h]
        let pre = (pa.reshape([l, n, k, h]) + px.reshape([l, n, 1, h])).reshape([l, na, h]);
        match &self.layers[1..] {
            [] => pre,
            rest => chain(
                rest,
                &self.activation,
                self.activation.forward(pre),
                EnsembleLinear::params,
            ),
        }
    }

    /// Ensemble size.
    pub fn members(&self) -> usize {
        self.layers[0].weight.dims()[0]
    }

    /// The same ensemble with its output layer (weights and bias) multiplied by `s`: every
    /// member's function scaled by `s` (the amplitude of a randomised prior function).
    pub fn scale_output(mut self, s: f64) -> Self {
        let last = self.layers.last_mut().expect("at least one layer");
        // detached after the product: a parameter must be a graph leaf
        let w = last.weight.val().detach().mul_scalar(s).detach();
        let b = last.bias.val().detach().mul_scalar(s).detach();
        last.weight = Param::from_tensor(w);
        last.bias = Param::from_tensor(b);
        self
    }

    /// The layers (for tests and analysis).
    pub fn layers(&self) -> &[EnsembleLinear] {
        &self.layers
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_device;
    use burn::nn::Linear;

    /// The batched ensemble equals L separate MLPs (burn `Linear` + ReLU) on the same weights.
    #[test]
    fn batched_ensemble_equals_separate_mlps() {
        let d = test_device();
        d.seed(5);
        let (l, b) = (4, 7);
        let ens = MlpConfig::new(3, 2)
            .with_hidden(vec![8, 6])
            .ensemble(l)
            .init(&d);
        let x = Tensor::<3>::random([l, b, 3], burn::tensor::Distribution::Normal(0.0, 1.0), &d);
        let y = ens.forward(x.clone());
        assert_eq!(y.dims(), [l, b, 2]);
        for m in 0..l {
            let mut h: Tensor<2> = x.clone().slice([m..m + 1, 0..b, 0..3]).reshape([b, 3]);
            let n = ens.layers().len();
            for (i, layer) in ens.layers().iter().enumerate() {
                let [_, din, dout] = layer.weight.dims();
                let w = layer
                    .weight
                    .val()
                    .slice([m..m + 1, 0..din, 0..dout])
                    .reshape([din, dout]);
                let bias = layer
                    .bias
                    .val()
                    .slice([m..m + 1, 0..1, 0..dout])
                    .reshape([dout]);
                let lin = Linear {
                    weight: Param::from_tensor(w),
                    bias: Some(Param::from_tensor(bias)),
                };
                h = lin.forward(h);
                if i + 1 < n {
                    h = burn::tensor::activation::relu(h);
                }
            }
            let ym = y.clone().slice([m..m + 1, 0..b, 0..2]).reshape([b, 2]);
            let diff = (ym - h).abs().max().into_scalar::<f32>();
            assert!(diff < 1e-5, "member {m}: max difference {diff}");
        }
        // members differ (independent initialisation)
        let y0 = y.clone().slice([0..1, 0..b, 0..2]);
        let y1 = y.slice([1..2, 0..b, 0..2]);
        assert!((y0 - y1).abs().max().into_scalar::<f32>() > 1e-3);
    }

    #[test]
    fn shared_input_broadcasts_to_every_member() {
        let d = test_device();
        let ens = MlpConfig::new(2, 1)
            .with_hidden(vec![4])
            .ensemble(3)
            .init(&d);
        let x = Tensor::<2>::from_floats([[0.1, 0.2], [0.3, -0.4]], &d);
        let a = ens.forward_shared(x.clone());
        let b = ens.forward(x.reshape([1, 2, 2]).repeat_dim(0, 3));
        assert_eq!(a.dims(), [3, 2, 1]);
        assert!((a - b).abs().max().into_scalar::<f32>() < 1e-7);
    }

    /// The split first layer gives `forward_shared` on the repeated, concatenated rows, and
    /// the same gradients w.r.t. the weights and the actions.
    #[test]
    fn repeated_rows_equal_the_concatenated_input() {
        let d = test_device().autodiff();
        d.seed(3);
        let (n, k, dx, da) = (5, 3, 4, 2);
        let ens = MlpConfig::new(dx + da, 1)
            .with_hidden(vec![8, 6])
            .ensemble(2)
            .init(&d);
        let normal = burn::tensor::Distribution::Normal(0.0, 1.0);
        let x = Tensor::<2>::random([n, dx], normal, &d);
        let a0 = Tensor::<2>::random([n * k, da], normal, &d).inner();
        let run = |split: bool| {
            let a = Tensor::<2>::from_inner(a0.clone()).require_grad();
            let y = if split {
                ens.forward_shared_repeated(x.clone(), a.clone(), k)
            } else {
                let xr = x
                    .clone()
                    .reshape([n, 1, dx])
                    .expand([n, k, dx])
                    .reshape([n * k, dx]);
                ens.forward_shared(Tensor::cat(vec![xr, a.clone()], 1))
            };
            let vals = |t: Tensor<3>| t.inner().into_data().try_to_vec::<f32>().unwrap();
            let out = vals(y.clone());
            let g = y.square().sum().backward();
            let gw = vals(
                ens.layers()[0]
                    .weight
                    .grad(&g)
                    .unwrap()
                    .reshape([1, 2 * (dx + da), 8]),
            );
            let ga = a.grad(&g).unwrap().into_data().try_to_vec::<f32>().unwrap();
            (out, gw, ga)
        };
        let (split, plain) = (run(true), run(false));
        for (u, v) in [
            (&split.0, &plain.0),
            (&split.1, &plain.1),
            (&split.2, &plain.2),
        ] {
            assert_eq!(u.len(), v.len());
            for (p, q) in u.iter().zip(v.iter()) {
                assert!((p - q).abs() < 1e-5 * (1.0 + q.abs()), "{p} vs {q}");
            }
        }
    }
}
