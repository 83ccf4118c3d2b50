//! An independent reference for the learners' tests: the value network of
//! [`super::value_net`] re-written in f64 over a flat parameter vector, with ∇_θV̂ and the
//! Hessian-vector product `∇²V̂ w` by central finite differences, so expected updates are
//! computed without burn, autodiff or the R-operator the learners use.
use burn::prelude::*;

use burn::module::Param;
use burn::nn::activation::ActivationConfig;

use super::value_net::ValueNet;
use super::Batch;

/// A `d → h → 1` tanh value net with weights uniform in [−1, 1) from `seed`, built without
/// the device's random generator (which tests running in parallel share and re-seed).
pub fn tanh_net(d: usize, h: usize, seed: u64, device: &Device) -> ValueNet {
    net(d, h, ActivationConfig::Tanh, seed, device)
}

/// [`tanh_net`] with any activation the value net allows.
pub fn net(d: usize, h: usize, act: ActivationConfig, seed: u64, device: &Device) -> ValueNet {
    use rand::{rngs::StdRng, Rng, SeedableRng};
    let mut rng = StdRng::seed_from_u64(seed);
    let mut u = |k: usize| -> Vec<f32> { (0..k).map(|_| rng.random_range(-1.0..1.0)).collect() };
    let m = |v: Vec<f32>, r: usize, c: usize| crate::tensors::matrix(v, r, c, device);
    let v1 = |v: Vec<f32>| Tensor::<1>::from_floats(v.as_slice(), device);
    ValueNet {
        w1: Param::from_tensor(m(u(d * h), d, h)),
        b1: Param::from_tensor(v1(u(h))),
        w2: Param::from_tensor(m(u(h), h, 1)),
        b2: Param::from_tensor(v1(u(1))),
        activation: act.init(device),
    }
}

/// V̂ as plain numbers: `w2ᵀ act(W1ᵀ s + b1) + b2`, parameters flat in `Theta::to_vec`'s
/// order (`w1` row-major `[d_in, hidden]`, `b1`, `w2`, `b2`).
pub struct Reference {
    d: usize,
    h: usize,
    tanh: bool,
    /// The parameters.
    pub p: Vec<f64>,
}

impl Reference {
    /// The reference of `net`'s current parameters.
    pub fn of(net: &ValueNet) -> Self {
        let [d, h] = net.w1.val().dims();
        let p = net.theta().to_vec().into_iter().map(f64::from).collect();
        Self {
            d,
            h,
            tanh: net.is_tanh(),
            p,
        }
    }

    /// The reference of flat parameters `p` of geometry `g` (the batched trainer's layout).
    pub fn flat(g: &super::value_net::Geometry, p: &[f32]) -> Self {
        Self {
            d: g.d,
            h: g.h,
            tanh: g.tanh,
            p: p.iter().map(|&x| f64::from(x)).collect(),
        }
    }

    /// V̂(s) with parameters `p`.
    pub fn value_at(&self, p: &[f64], s: &[f64]) -> f64 {
        let (d, h) = (self.d, self.h);
        let (w1, rest) = p.split_at(d * h);
        let (b1, rest) = rest.split_at(h);
        let (w2, b2) = rest.split_at(h);
        let mut v = b2[0];
        for j in 0..h {
            let z: f64 = b1[j] + (0..d).map(|i| s[i] * w1[i * h + j]).sum::<f64>();
            let a = if self.tanh { z.tanh() } else { z.max(0.0) };
            v += w2[j] * a;
        }
        v
    }

    /// The output layer's features `[act(W1ᵀs + b1), 1]`: with the first layer held, V̂ is
    /// linear in `(w2, b2)` over them, the setting of the linear TD closed forms.
    pub fn features(&self, s: &[f64]) -> Vec<f64> {
        let (d, h) = (self.d, self.h);
        let (w1, b1) = (&self.p[..d * h], &self.p[d * h..d * h + h]);
        let mut f: Vec<f64> = (0..h)
            .map(|j| {
                let z = b1[j] + (0..d).map(|i| s[i] * w1[i * h + j]).sum::<f64>();
                if self.tanh {
                    z.tanh()
                } else {
                    z.max(0.0)
                }
            })
            .collect();
        f.push(1.0);
        f
    }

    /// The output layer's parameters `(w2, b2)`, the weights on [`Self::features`].
    pub fn output_layer(&self) -> &[f64] {
        &self.p[self.d * self.h + self.h..]
    }

    /// V̂(s).
    pub fn value(&self, s: &[f64]) -> f64 {
        self.value_at(&self.p, s)
    }

    /// ∇_θV̂(s) at parameters `p`, central differences.
    pub fn grad_at(&self, p: &[f64], s: &[f64]) -> Vec<f64> {
        const EPS: f64 = 1e-6;
        let mut q = p.to_vec();
        (0..p.len())
            .map(|k| {
                q[k] = p[k] + EPS;
                let up = self.value_at(&q, s);
                q[k] = p[k] - EPS;
                let down = self.value_at(&q, s);
                q[k] = p[k];
                (up - down) / (2.0 * EPS)
            })
            .collect()
    }

    /// φ = ∇_θV̂(s).
    pub fn grad(&self, s: &[f64]) -> Vec<f64> {
        self.grad_at(&self.p, s)
    }

    /// `∇²V̂(s) w`, central differences of the gradient along w.
    pub fn hvp(&self, s: &[f64], w: &[f64]) -> Vec<f64> {
        const EPS: f64 = 1e-4;
        let shift = |k: f64| -> Vec<f64> { self.p.iter().zip(w).map(|(a, b)| a + k * b).collect() };
        let (up, down) = (self.grad_at(&shift(EPS), s), self.grad_at(&shift(-EPS), s));
        up.iter()
            .zip(&down)
            .map(|(a, b)| (a - b) / (2.0 * EPS))
            .collect()
    }
}

/// A batch's transitions as numbers: `(s, r, not_done, s')` per row.
pub fn rows(b: &Batch) -> Vec<(Vec<f64>, f64, f64, Vec<f64>)> {
    let f = |t: Tensor<2>| -> Vec<f64> {
        crate::tensors::to_vec(t)
            .into_iter()
            .map(f64::from)
            .collect()
    };
    let (obs, r, nd, next) = (
        f(b.obs.clone()),
        f(b.reward.clone()),
        f(b.not_done.clone()),
        f(b.next_obs.clone()),
    );
    let d = obs.len() / r.len();
    (0..r.len())
        .map(|i| {
            (
                obs[i * d..(i + 1) * d].to_vec(),
                r[i],
                nd[i],
                next[i * d..(i + 1) * d].to_vec(),
            )
        })
        .collect()
}

/// A batch of `n` transitions in 2-D with rewards in [−1, 1] and the last one terminal.
pub fn batch(n: usize, seed: u64, device: &Device) -> Batch {
    use rand::{rngs::StdRng, Rng, SeedableRng};
    let mut rng = StdRng::seed_from_u64(seed);
    let mut u = |k: usize| -> Vec<f32> { (0..k).map(|_| rng.random_range(-1.0..1.0)).collect() };
    let m = |v: Vec<f32>, c: usize| crate::tensors::matrix(v, n, c, device);
    let mut nd = vec![1.0; n];
    nd[n - 1] = 0.0;
    Batch {
        obs: m(u(2 * n), 2),
        act: (),
        reward: m(u(n), 1),
        not_done: m(nd, 1),
        next_obs: m(u(2 * n), 2),
    }
}

/// `a · b`.
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// `max |a − b| / max |b|`.
pub fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(0.0f64, |m, x| m.max(x.abs())).max(1e-12);
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
        / scale
}
