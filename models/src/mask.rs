//! Information gating (thesis eq. 4.4–4.5): a prior reads its history `x` through
//! `IGF(x) = m ⊙ x`. A mask is either fixed (the APES-S/H1/H10/H20 ablations) or learned
//! (APES): logits `w` per input element, a relaxed sample `m_soft ~ RelaxedBernoulli(τ, w)`,
//! its threshold `m_hard = 1(m_soft > 0.5)`, and the straight-through mask
//! `m = m_soft + sg(m_hard − m_soft)`, exactly 0/1 forward with the relaxed gradient backward.
//! The sparsity penalty is `‖m‖₁` (eq. 4.5). After training the mask is frozen at
//! `m = 1(w > 0)`, the mode of the Bernoulli.
//!
//! The thesis does not give τ: the default 0.5 keeps the relaxed samples near 0/1 (so the
//! hard threshold rarely disagrees with the relaxed value) while the gradient stays usable.
use burn::module::Param;
use burn::prelude::*;
use burn::tensor::activation::sigmoid;

/// Configuration of a [`LearnedMask`].
#[derive(Config, Debug)]
pub struct LearnedMaskConfig {
    /// Input elements gated.
    pub size: usize,
    /// RelaxedBernoulli temperature τ (not in the thesis; see the module doc).
    #[config(default = 0.5)]
    pub temperature: f32,
    /// Initial logit of every element: 0 opens each input with probability ½; positive
    /// values start with the inputs open (σ(3) ≈ 0.95).
    #[config(default = 0.0)]
    pub init_logit: f32,
}

/// A learned hard attention mask (APES).
#[derive(Module, Debug)]
pub struct LearnedMask {
    /// The logits `w` // [size]
    pub logits: Param<Tensor<1>>,
    temperature: f32,
}

impl LearnedMaskConfig {
    /// Builds the mask on `device` with every logit at `init_logit`.
    pub fn init(&self, device: &Device) -> LearnedMask {
        LearnedMask {
            logits: Param::from_tensor(Tensor::full([self.size], self.init_logit, device)),
            temperature: self.temperature,
        }
    }
}

/// `m_soft = σ((w + log u − log(1 − u)) / τ)`, a RelaxedBernoulli(τ, w) sample from uniform
/// noise `u ∈ (0, 1)` (Maddison et al. 2016's BinConcrete).
pub fn relaxed_bernoulli<const D: usize>(logits: Tensor<D>, u: Tensor<D>, tau: f32) -> Tensor<D> {
    let logistic = u.clone().log() - u.neg().add_scalar(1.0).log();
    sigmoid((logits + logistic).div_scalar(tau))
}

/// `m_soft + sg(1(m_soft > 0.5) − m_soft)`: the hard mask forward, the soft gradient backward.
pub fn straight_through<const D: usize>(soft: Tensor<D>) -> Tensor<D> {
    let hard = soft.clone().greater_elem(0.5).float();
    soft.clone() + (hard - soft).detach()
}

impl LearnedMask {
    /// One straight-through mask per row from uniform noise `u` `[rows, size]`.
    pub fn sample(&self, u: Tensor<2>) -> Tensor<2> {
        let [rows, size] = u.dims();
        let w = self.logits.val().reshape([1, size]).expand([rows, size]);
        straight_through(relaxed_bernoulli(w, u, self.temperature))
    }

    /// The frozen mask `1(w > 0)` as numbers.
    pub fn frozen(&self) -> Vec<f32> {
        self.logits
            .val()
            .inner()
            .into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .expect("f32 logits")
            .into_iter()
            .map(|w| (w > 0.0) as u8 as f32)
            .collect()
    }

    /// Elements gated.
    pub fn size(&self) -> usize {
        self.logits.dims()[0]
    }
}

/// `ρ(m) = Σm / |m|`, the fraction of inputs a mask lets through (table 4.3).
pub fn density(mask: &[f32]) -> f64 {
    mask.iter().map(|&m| m as f64).sum::<f64>() / mask.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_device;
    use rand::{rngs::StdRng, Rng, SeedableRng};

    /// Forward values are exactly 0 or 1; the gradient w.r.t. the logits equals the
    /// gradient of the relaxed sample (checked against central finite differences of it).
    #[test]
    fn straight_through_is_hard_forward_and_relaxed_backward() {
        let d = test_device().autodiff();
        let n = 64;
        let mut rng = StdRng::seed_from_u64(1);
        let u: Vec<f32> = (0..n).map(|_| rng.random_range(0.01f32..0.99)).collect();
        let w0: Vec<f32> = (0..n).map(|_| rng.random_range(-2.0f32..2.0)).collect();
        let mask = LearnedMask {
            logits: Param::from_tensor(Tensor::<1>::from_floats(w0.as_slice(), &d)),
            temperature: 0.5,
        };
        let ut = Tensor::<1>::from_floats(u.as_slice(), &d).reshape([1, n]);
        let m = mask.sample(ut.clone());
        let coef: Vec<f32> = (0..n).map(|i| 1.0 + i as f32 / n as f32).collect();
        let loss =
            (m.clone() * Tensor::<1>::from_floats(coef.as_slice(), &d).reshape([1, n])).sum();
        let grads = loss.backward();
        let g: Vec<f32> = mask
            .logits
            .grad(&grads)
            .unwrap()
            .into_data()
            .try_into_vec()
            .unwrap();
        let fwd: Vec<f32> = m.inner().into_data().try_into_vec().unwrap();
        assert!(fwd.iter().all(|&v| v == 0.0 || v == 1.0), "{fwd:?}");
        let soft = |w: f32, u: f32| 1.0 / (1.0 + (-(w + (u / (1.0 - u)).ln()) / 0.5).exp());
        for i in 0..n {
            assert_eq!(fwd[i], (soft(w0[i], u[i]) > 0.5) as u8 as f32);
            let h = 1e-3;
            let fd = coef[i] * (soft(w0[i] + h, u[i]) - soft(w0[i] - h, u[i])) / (2.0 * h);
            assert!(
                (fd - g[i]).abs() < 1e-3 * (1.0 + fd.abs()),
                "element {i}: relaxed gradient {fd} vs straight-through {}",
                g[i]
            );
        }
        // the gradient of ‖m‖₁ is not zero although the forward values are piecewise constant
        assert!(g.iter().any(|v| v.abs() > 1e-3));
    }

    #[test]
    fn frozen_mask_is_the_sign_of_the_logits() {
        let d = test_device();
        let mask = LearnedMask {
            logits: Param::from_tensor(Tensor::<1>::from_floats([0.5, -0.1, 2.0, -3.0], &d)),
            temperature: 0.5,
        };
        let f = mask.frozen();
        assert_eq!(f, vec![1.0, 0.0, 1.0, 0.0]);
        assert_eq!(density(&f), 0.5);
    }
}
