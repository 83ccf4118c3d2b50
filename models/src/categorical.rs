//! The categorical latent of the hierarchical policies (thesis B.3.2: 10 categories), with the
//! closed-form KL divergences that marginalise it exactly (B.2.2: "explicitly marginalizing
//! over it, rather than using sampling approximations").
use burn::prelude::*;
use burn::tensor::activation::log_softmax;

/// A categorical distribution per row, kept as normalised log-probabilities.
#[derive(Clone, Debug)]
pub struct Categorical {
    /// `log p(z)` // [batch, categories]
    pub log_probs: Tensor<2>,
}

impl Categorical {
    /// The distribution with (unnormalised) `logits` `[batch, categories]`.
    pub fn from_logits(logits: Tensor<2>) -> Self {
        Self {
            log_probs: log_softmax(logits, 1),
        }
    }

    /// `p(z)` // [batch, categories]
    pub fn probs(&self) -> Tensor<2> {
        self.log_probs.clone().exp()
    }

    /// Number of categories.
    pub fn categories(&self) -> usize {
        self.log_probs.dims()[1]
    }

    /// `KL(self ‖ other) = Σ_z p(z)(log p(z) − log q(z))` per row // [batch, 1]
    pub fn kl(&self, other: &Categorical) -> Tensor<2> {
        (self.probs() * (self.log_probs.clone() - other.log_probs.clone())).sum_dim(1)
    }

    /// `KL(self ‖ uniform) = Σ_z p(z) log p(z) + log K` per row // [batch, 1]
    pub fn kl_uniform(&self) -> Tensor<2> {
        let k = self.categories() as f32;
        (self.probs() * self.log_probs.clone())
            .sum_dim(1)
            .add_scalar(k.ln())
    }

    /// Draws one category per row by inverting the CDF at `u[i] ∈ [0, 1)`.
    pub fn sample(&self, u: &[f32]) -> Vec<usize> {
        let k = self.categories();
        host(self.probs())
            .chunks(k)
            .zip(u)
            .map(|(row, &u)| {
                let mut acc = 0.0;
                row.iter()
                    .position(|&pz| {
                        acc += pz;
                        u < acc
                    })
                    .unwrap_or(k - 1)
            })
            .collect()
    }

    /// The most likely category of every row.
    pub fn argmax(&self) -> Vec<usize> {
        let k = self.categories();
        host(self.log_probs.clone())
            .chunks(k)
            .map(|row| {
                (0..k)
                    .max_by(|&a, &b| row[a].total_cmp(&row[b]))
                    .unwrap_or(0)
            })
            .collect()
    }
}

/// A tensor's values on the host, row-major.
fn host(t: Tensor<2>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("f32 values")
}

/// `log Σ_i exp(x_i)` along `dim`, kept as a size-1 dimension, stable for large `x`.
pub fn logsumexp<const D: usize>(x: Tensor<D>, dim: usize) -> Tensor<D> {
    let m = x.clone().max_dim(dim).detach();
    (x - m.clone()).exp().sum_dim(dim).log() + m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_device;
    use rand::{rngs::StdRng, Rng, SeedableRng};

    /// The closed-form KL equals a Monte Carlo estimate `mean log p(z)/q(z)`, z ~ p, and the
    /// KL to the uniform equals the KL to an explicit uniform distribution.
    #[test]
    fn closed_form_kl_matches_monte_carlo() {
        let d = test_device();
        let p =
            Categorical::from_logits(Tensor::<2>::from_floats([[1.0, -0.5, 0.3, 2.0, 0.0]], &d));
        let q =
            Categorical::from_logits(Tensor::<2>::from_floats([[0.2, 0.4, -1.0, 0.0, 1.5]], &d));
        let exact = p.kl(&q).into_scalar::<f32>() as f64;
        let lp: Vec<f32> = p.log_probs.clone().into_data().try_into_vec().unwrap();
        let lq: Vec<f32> = q.log_probs.clone().into_data().try_into_vec().unwrap();
        let mut rng = StdRng::seed_from_u64(0);
        let n = 200_000;
        let u: Vec<f32> = (0..n).map(|_| rng.random::<f32>()).collect();
        let rows = Categorical {
            log_probs: p.log_probs.clone().repeat_dim(0, 1),
        };
        let mut sum = 0.0;
        for &ui in &u {
            let z = rows.sample(&[ui])[0];
            sum += (lp[z] - lq[z]) as f64;
        }
        let mc = sum / n as f64;
        assert!(
            (mc - exact).abs() < 0.01,
            "closed form {exact} vs Monte Carlo {mc}"
        );
        let uniform = Categorical::from_logits(Tensor::<2>::zeros([1, 5], &d));
        let a = p.kl_uniform().into_scalar::<f32>();
        let b = p.kl(&uniform).into_scalar::<f32>();
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        assert!(exact > 0.0 && p.kl(&p).into_scalar::<f32>().abs() < 1e-6);
    }

    #[test]
    fn logsumexp_is_stable_and_exact() {
        let d = test_device();
        let x = Tensor::<2>::from_floats([[1000.0, 1000.0], [0.0, (3.0f32).ln()]], &d);
        let v: Vec<f32> = logsumexp(x, 1).into_data().try_into_vec().unwrap();
        assert!((v[0] - (1000.0 + 2f32.ln())).abs() < 1e-3, "{v:?}");
        assert!((v[1] - 4f32.ln()).abs() < 1e-6, "{v:?}");
    }
}
