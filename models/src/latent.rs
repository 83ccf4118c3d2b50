//! The low level of a hierarchical policy, `πL(a | s, z)` (thesis B.3.2): an MLP on the
//! state slice and the one-hot latent, with the tanh-Gaussian head of [`crate::GaussianActor`].
//! Marginalising the categorical latent exactly needs πL under every latent at once:
//! [`LatentGaussian::all_latents`] evaluates it once for all `K` latents of every row, and
//! [`cross_log_prob`] gives the density of each latent's sample under every latent, from
//! which the mixture density `log π(a|x) = log Σ_z πH(z|x) πL(a|s, z)` follows.
use burn::nn::activation::ActivationConfig;
use burn::prelude::*;

use crate::distributions::log_density_terms;
use crate::policy::gaussian_head;
use crate::{Mlp, MlpConfig, TanhGaussian};

/// Configuration of a [`LatentGaussian`].
#[derive(Config, Debug)]
pub struct LatentGaussianConfig {
    /// State features (the module's own input, without the latent).
    pub state_dim: usize,
    /// Categories of the latent `z`.
    pub latents: usize,
    /// Action dimensions.
    pub act_dim: usize,
    /// Hidden widths (table B.1: `[512, 512]`).
    #[config(default = "vec![512, 512]")]
    pub hidden: Vec<usize>,
    /// Lower bound of the log-std.
    #[config(default = -5.0)]
    pub log_std_min: f32,
    /// Upper bound of the log-std.
    #[config(default = 2.0)]
    pub log_std_max: f32,
    /// Magnitude of the one-hot latent fed to the trunk (1: a plain one-hot). Larger values
    /// make the latents' outputs differ more at initialisation and their first-layer
    /// weights learn faster, breaking the symmetry between latents.
    #[config(default = 1.0)]
    pub latent_scale: f32,
}

/// `πL(a | s, z)`.
#[derive(Module, Debug)]
pub struct LatentGaussian {
    trunk: Mlp,
    latents: usize,
    act_dim: usize,
    log_std_min: f32,
    log_std_max: f32,
    latent_scale: f32,
}

impl LatentGaussianConfig {
    /// Builds the module on `device`.
    pub fn init(&self, device: &Device) -> LatentGaussian {
        LatentGaussian {
            trunk: MlpConfig::new(self.state_dim + self.latents, 2 * self.act_dim)
                .with_hidden(self.hidden.clone())
                .with_activation(ActivationConfig::Relu)
                .init(device),
            latents: self.latents,
            act_dim: self.act_dim,
            log_std_min: self.log_std_min,
            log_std_max: self.log_std_max,
            latent_scale: self.latent_scale,
        }
    }
}

impl LatentGaussian {
    /// πL for given one-hot latents.
    ///
    /// # Shapes
    /// - `s`: `[batch, state_dim]`, `z`: `[batch, latents]` -> distribution over `[batch, act]`
    pub fn forward(&self, s: Tensor<2>, z: Tensor<2>) -> TanhGaussian {
        gaussian_head(
            self.trunk
                .forward(Tensor::cat(vec![s, z.mul_scalar(self.latent_scale)], 1)),
            self.act_dim,
            self.log_std_min,
            self.log_std_max,
        )
    }

    /// πL under every latent: row `n·K + z` is state `n` with latent `z`.
    ///
    /// # Shapes
    /// - `s`: `[batch, state_dim]` -> distribution over `[batch·K, act]`
    pub fn all_latents(&self, s: Tensor<2>) -> TanhGaussian {
        let [n, sd] = s.dims();
        let k = self.latents;
        let tiled = s
            .reshape([n, 1, sd])
            .expand([n, k, sd])
            .reshape([n * k, sd]);
        let eye = Tensor::<2>::eye(k, &tiled.device());
        let z = eye.reshape([1, k, k]).expand([n, k, k]).reshape([n * k, k]);
        self.forward(tiled, z)
    }

    /// [`LatentGaussian::all_latents`] evaluated once per distinct row of `s` and gathered
    /// back (the gradient of a gathered row flows to its one evaluation). πL reads only the
    /// state slice, which in a discrete domain (CorridorMaze: at most 25 values) repeats
    /// across a batch of thousands of states; with continuous inputs every row is distinct and
    /// this costs a hash per row on top of `all_latents`.
    ///
    /// # Shapes
    /// - `s`: `[batch, state_dim]` -> distribution over `[batch·K, act]`
    pub fn all_latents_distinct(&self, s: Tensor<2>) -> TanhGaussian {
        let [n, w] = s.dims();
        let k = self.latents;
        let rows: Vec<f32> = s
            .clone()
            .inner()
            .into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .expect("f32 states");
        let mut first = std::collections::HashMap::<Vec<u32>, usize>::new();
        let mut unique: Vec<i64> = Vec::new();
        let index: Vec<usize> = rows
            .chunks(w.max(1))
            .enumerate()
            .map(|(i, r)| {
                let key: Vec<u32> = r.iter().map(|v| v.to_bits()).collect();
                *first.entry(key).or_insert_with(|| {
                    unique.push(i as i64);
                    unique.len() - 1
                })
            })
            .collect();
        if unique.len() == n {
            return self.all_latents(s);
        }
        let device = s.device();
        let distinct = s.select(0, Tensor::<1, Int>::from_ints(unique.as_slice(), &device));
        let d = self.all_latents(distinct);
        let gather: Vec<i64> = index
            .iter()
            .flat_map(|&u| (0..k).map(move |z| (u * k + z) as i64))
            .collect();
        let idx = Tensor::<1, Int>::from_ints(gather.as_slice(), &device);
        TanhGaussian {
            mean: d.mean.select(0, idx.clone()),
            log_std: d.log_std.select(0, idx),
        }
    }

    /// Categories of the latent.
    pub fn latents(&self) -> usize {
        self.latents
    }

    /// Action dimensions.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }
}

/// `log q_j(u_i)` for every pair: the density of sample `i` of each row under component `j`
/// of the same row, with components and samples `K` per row (`[rows·K, act]`, row-major as
/// [`LatentGaussian::all_latents`] lays them out) and `u` pre-tanh values.
///
/// # Shapes
/// - `dist`: over `[rows·K, act]`, `u`: `[rows·S, act]` -> `[rows, S, K]`
pub fn cross_log_prob(dist: &TanhGaussian, u: Tensor<2>, components: usize) -> Tensor<3> {
    let [nk, a] = dist.mean.dims();
    let rows = nk / components;
    let samples = u.dims()[0] / rows;
    let mean = dist.mean.clone().reshape([rows, 1, components, a]);
    let log_std = dist.log_std.clone().reshape([rows, 1, components, a]);
    let u = u.reshape([rows, samples, 1, a]);
    log_density_terms(u, mean, log_std)
        .sum_dim(3)
        .reshape([rows, samples, components])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_device;

    /// `latent_scale` multiplies the one-hot latent and nothing else: with the same weights, a
    /// scale-3 module on a one-hot equals a scale-1 module on the one-hot times 3, for every
    /// latent of `all_latents`, and differs from the scale-1 module on the plain one-hot.
    #[test]
    fn latent_scale_multiplies_the_latent_input_only() {
        let d = test_device();
        let plain = LatentGaussianConfig::new(2, 3, 1)
            .with_hidden(vec![8])
            .init(&d);
        // the same weights behind a scale of 3 (one init: parallel tests share the seed)
        let scaled = LatentGaussian {
            latent_scale: 3.0,
            ..plain.clone()
        };
        let s = Tensor::<2>::from_floats([[0.3, -1.2], [0.7, 0.1]], &d);
        let vals = |t: Tensor<2>| t.into_data().try_to_vec::<f32>().unwrap();
        let got = vals(scaled.all_latents(s.clone()).mean);
        let eye = Tensor::<2>::eye(3, &d);
        let by_hand: Vec<f32> = (0..2)
            .flat_map(|i| {
                let row = s.clone().slice([i..i + 1, 0..2]).expand([3, 2]);
                vals(plain.forward(row, eye.clone().mul_scalar(3.0)).mean)
            })
            .collect();
        for (a, b) in got.iter().zip(&by_hand) {
            assert!((a - b).abs() < 1e-5, "{got:?} vs {by_hand:?}");
        }
        let unscaled = vals(plain.all_latents(s).mean);
        assert!(got.iter().zip(&unscaled).any(|(a, b)| (a - b).abs() > 1e-3));
    }

    /// Evaluating once per distinct row gives exactly `all_latents`, and the gradient of a
    /// loss reaches the weights as it would through `all_latents`.
    #[test]
    fn distinct_rows_give_the_same_values_and_gradients() {
        let d = test_device().autodiff();
        d.seed(2);
        let pl = LatentGaussianConfig::new(4, 3, 1)
            .with_hidden(vec![8])
            .init(&d);
        let v = [
            0., 1., 0., 0., 3., 0., 0., 0., 0., 1., 0., 0., 0., 0., 2., 0., 3., 0., 0., 0.,
        ];
        let s = Tensor::<1>::from_floats(v, &d).reshape([5, 4]);
        let (a, b) = (pl.all_latents(s.clone()), pl.all_latents_distinct(s));
        let vals = |t: Tensor<2>| t.inner().into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(vals(a.mean.clone()), vals(b.mean.clone()));
        assert_eq!(vals(a.log_std.clone()), vals(b.log_std.clone()));
        let grad = |t: TanhGaussian| {
            let g = (t.mean.square().sum() + t.log_std.sum()).backward();
            let w = pl.trunk.layers_weight(0);
            w.grad(&g).unwrap().into_data().try_to_vec::<f32>().unwrap()
        };
        let (ga, gb) = (grad(a), grad(b));
        for (x, y) in ga.iter().zip(&gb) {
            assert!((x - y).abs() < 1e-4 * (1.0 + x.abs()), "{x} vs {y}");
        }
    }

    /// `all_latents` equals `forward` with each one-hot, and `cross_log_prob` equals the
    /// single-distribution log-density pair by pair.
    #[test]
    fn all_latents_and_cross_densities_match_one_at_a_time() {
        let d = test_device();
        d.seed(4);
        let (n, k) = (3, 4);
        let pl = LatentGaussianConfig::new(2, k, 1)
            .with_hidden(vec![16])
            .init(&d);
        let s = Tensor::<2>::random([n, 2], burn::tensor::Distribution::Normal(0.0, 1.0), &d);
        let all = pl.all_latents(s.clone());
        let u = Tensor::<2>::random([n * k, 1], burn::tensor::Distribution::Normal(0.0, 1.0), &d);
        let cross: Vec<f32> = cross_log_prob(&all, u.clone(), k)
            .into_data()
            .try_into_vec()
            .unwrap();
        let uv: Vec<f32> = u.into_data().try_into_vec().unwrap();
        for z in 0..k {
            let onehot = Tensor::<2>::eye(k, &d)
                .slice([z..z + 1, 0..k])
                .repeat_dim(0, n);
            let one = pl.forward(s.clone(), onehot);
            let rows: Vec<usize> = (0..n).map(|i| i * k + z).collect();
            let idx = Tensor::<1, Int>::from_ints(rows.as_slice(), &d);
            let dm = (all.mean.clone().select(0, idx) - one.mean.clone())
                .abs()
                .max()
                .into_scalar::<f32>();
            assert!(dm < 1e-5, "latent {z}: {dm}");
            for i in 0..n {
                for smp in 0..k {
                    let ui = uv[i * k + smp];
                    let single = one
                        .clone()
                        .log_prob_pre_tanh(Tensor::<2>::full([n, 1], ui, &d))
                        .into_data()
                        .try_into_vec::<f32>()
                        .unwrap()[i];
                    let c = cross[(i * k + smp) * k + z];
                    assert!((single - c).abs() < 1e-4, "{single} vs {c}");
                }
            }
        }
    }
}
