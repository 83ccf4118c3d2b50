//! An independent reference for the learners' tests: the MLPs and the tanh-Gaussian head
//! re-written in f64 over the parameters read from the modules, so expected targets, losses
//! and gradients (by finite differences) are computed without burn's ops or autodiff.
use burn::module::Module;
use burn::prelude::*;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};

use super::params::flat_params;
use super::Batch;
use crate::tensors::to_vec;

/// One MLP, or one member of an ensemble of them, as plain numbers: ReLU between layers,
/// none after the last (every network here).
#[derive(Clone, Debug)]
pub struct Net64 {
    /// Per layer `(d_in, d_out, weight row-major [d_in, d_out], bias [d_out])`.
    layers: Vec<(usize, usize, Vec<f64>, Vec<f64>)>,
}

impl Net64 {
    /// Member `l` of `members` of a module whose float parameters are, layer by layer, a
    /// weight `[(L,) d_in, d_out]` then a bias `[(L, 1,) d_out]` (`members` = 1 for an `Mlp`).
    pub fn member<M: Module>(module: &M, members: usize, l: usize) -> Self {
        let p: Vec<Vec<f64>> = flat_params(module)
            .into_iter()
            .map(|t| to_vec(t).into_iter().map(f64::from).collect())
            .collect();
        let layers = p
            .chunks_exact(2)
            .map(|wb| {
                let d_out = wb[1].len() / members;
                let d_in = wb[0].len() / (members * d_out);
                let w = wb[0][l * d_in * d_out..(l + 1) * d_in * d_out].to_vec();
                (d_in, d_out, w, wb[1][l * d_out..(l + 1) * d_out].to_vec())
            })
            .collect();
        Self { layers }
    }

    /// The output at input `x`.
    pub fn forward(&self, x: &[f64]) -> Vec<f64> {
        let last = self.layers.len() - 1;
        self.layers
            .iter()
            .enumerate()
            .fold(x.to_vec(), |h, (k, (d_in, d_out, w, b))| {
                (0..*d_out)
                    .map(|j| {
                        let z = b[j] + (0..*d_in).map(|i| h[i] * w[i * d_out + j]).sum::<f64>();
                        if k < last {
                            z.max(0.0)
                        } else {
                            z
                        }
                    })
                    .collect()
            })
    }

    /// Every parameter, weights then bias per layer.
    pub fn params(&self) -> Vec<f64> {
        self.layers
            .iter()
            .flat_map(|(_, _, w, b)| w.iter().chain(b).copied())
            .collect()
    }

    /// The same network with parameters `p` (in [`Self::params`]' order).
    pub fn with_params(&self, p: &[f64]) -> Self {
        let mut rest = p;
        let layers = self
            .layers
            .iter()
            .map(|(i, o, w, b)| {
                let (nw, r) = rest.split_at(w.len());
                let (nb, r) = r.split_at(b.len());
                rest = r;
                (*i, *o, nw.to_vec(), nb.to_vec())
            })
            .collect();
        Self { layers }
    }

    /// `∇_p f(net_p)` by central differences.
    pub fn grad(&self, f: impl Fn(&Net64) -> f64) -> Vec<f64> {
        const EPS: f64 = 1e-6;
        let p = self.params();
        let mut q = p.clone();
        (0..p.len())
            .map(|k| {
                q[k] = p[k] + EPS;
                let up = f(&self.with_params(&q));
                q[k] = p[k] - EPS;
                let down = f(&self.with_params(&q));
                q[k] = p[k];
                (up - down) / (2.0 * EPS)
            })
            .collect()
    }
}

/// The actor head on a trunk output `[mean | raw log-std]` and unit noise `eps`: the action
/// `tanh(u)`, u = μ + σε, with log σ = −5 + 3.5(tanh(raw) + 1) (bounds −5, 2), and its
/// log-density `Σ log N(u; μ, σ) − log(1 − tanh² u)`.
pub fn tanh_gaussian(out: &[f64], eps: &[f64]) -> (Vec<f64>, f64) {
    let k = eps.len();
    let (lo, hi) = (-5.0, 2.0);
    let mut logp = 0.0;
    let a = (0..k)
        .map(|i| {
            let log_std = lo + 0.5 * (hi - lo) * (out[k + i].tanh() + 1.0);
            let u = out[i] + log_std.exp() * eps[i];
            let t = u.tanh();
            logp += -0.5 * eps[i] * eps[i]
                - log_std
                - 0.5 * (2.0 * std::f64::consts::PI).ln()
                - (1.0 - t * t).ln();
            t
        })
        .collect();
    (a, logp)
}

/// `n` unit normals drawn as the learners' `normal` draws them.
pub fn normals(rng: &mut StdRng, n: usize) -> Vec<f64> {
    (0..n)
        .map(|_| {
            let x: f32 = StandardNormal.sample(rng);
            f64::from(x)
        })
        .collect()
}

/// One transition as numbers.
pub struct Row {
    pub s: Vec<f64>,
    pub a: Vec<f64>,
    pub r: f64,
    pub not_done: f64,
    pub s2: Vec<f64>,
}

/// A batch's transitions as numbers.
pub fn rows(b: &Batch) -> Vec<Row> {
    let f = |t: &Tensor<2>| -> Vec<f64> { to_vec(t.clone()).into_iter().map(f64::from).collect() };
    let (obs, act, r, nd, next) = (
        f(&b.obs),
        f(&b.act),
        f(&b.reward),
        f(&b.not_done),
        f(&b.next_obs),
    );
    let n = r.len();
    let (o, a) = (obs.len() / n, act.len() / n);
    (0..n)
        .map(|i| Row {
            s: obs[i * o..(i + 1) * o].to_vec(),
            a: act[i * a..(i + 1) * a].to_vec(),
            r: r[i],
            not_done: nd[i],
            s2: next[i * o..(i + 1) * o].to_vec(),
        })
        .collect()
}

/// `[x | y]`.
pub fn cat(x: &[f64], y: &[f64]) -> Vec<f64> {
    x.iter().chain(y).copied().collect()
}

/// `|got − want| ≤ tol·(1 + |want|)`, with a message naming `what`.
pub fn assert_close(got: f64, want: f64, tol: f64, what: &str) {
    assert!(
        (got - want).abs() <= tol * (1.0 + want.abs()),
        "{what}: {got} vs {want} by hand"
    );
}
