//! The tanh-squashed Gaussian of SAC-style actors: `a = tanh(u)`, `u ~ N(μ, σ²)`, with the
//! change-of-variables log-density `log p(a) = Σ_i [log N(u_i; μ_i, σ_i) − log(1 − tanh²(u_i))]`.
use burn::prelude::*;
use burn::tensor::activation::softplus;

/// A diagonal Gaussian squashed by tanh, one row per batch element.
#[derive(Clone, Debug)]
pub struct TanhGaussian {
    /// Mean of the pre-squash Gaussian // [batch, dim]
    pub mean: Tensor<2>,
    /// Log standard deviation // [batch, dim]
    pub log_std: Tensor<2>,
}

impl TanhGaussian {
    /// Reparameterised sample from unit-normal noise `eps`: returns `(action, log_prob)`.
    ///
    /// # Shapes
    /// - `eps`: `[batch, dim]` -> (`[batch, dim]`, `[batch, 1]`)
    pub fn rsample(&self, eps: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let u = self.mean.clone() + self.log_std.clone().exp() * eps;
        let logp = self.log_prob_pre_tanh(u.clone());
        (u.tanh(), logp)
    }

    /// `log p(tanh(u))` for pre-squash values `u`, summed over the action dimensions.
    /// `log(1 − tanh²(u)) = 2(log 2 − u − softplus(−2u))` keeps it finite where tanh saturates.
    ///
    /// # Shapes
    /// - `u`: `[batch, dim]` -> `[batch, 1]`
    pub fn log_prob_pre_tanh(&self, u: Tensor<2>) -> Tensor<2> {
        let std = self.log_std.clone().exp();
        let z = (u.clone() - self.mean.clone()) / std;
        let normal = z.square().mul_scalar(-0.5)
            - self.log_std.clone()
            - 0.5 * (2.0 * std::f32::consts::PI).ln();
        let log_det = (u.clone().neg().add_scalar(std::f32::consts::LN_2)
            - softplus(u.mul_scalar(-2.0), 1.0))
        .mul_scalar(2.0);
        (normal - log_det).sum_dim(1)
    }

    /// The deterministic action `tanh(μ)` (evaluation).
    pub fn mode(&self) -> Tensor<2> {
        self.mean.clone().tanh()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_device;

    /// The log-density equals the analytic change of variables, and integrates to 1 over (-1, 1).
    #[test]
    fn log_prob_matches_the_change_of_variables_and_integrates_to_one() {
        let d = test_device();
        let (mu, log_std) = (0.3f64, -0.4f64);
        let n = 4001;
        let actions: Vec<f64> = (1..n).map(|i| -1.0 + 2.0 * i as f64 / n as f64).collect();
        let u: Vec<f32> = actions.iter().map(|a| a.atanh() as f32).collect();
        let dist = TanhGaussian {
            mean: Tensor::<2>::full([u.len(), 1], mu as f32, &d),
            log_std: Tensor::<2>::full([u.len(), 1], log_std as f32, &d),
        };
        let lp: Vec<f32> = dist
            .log_prob_pre_tanh(Tensor::<1>::from_floats(u.as_slice(), &d).reshape([u.len(), 1]))
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let s = log_std.exp();
        let mut integral = 0.0;
        for (a, l) in actions.iter().zip(&lp) {
            let x = a.atanh();
            let analytic = -0.5 * ((x - mu) / s).powi(2)
                - s.ln()
                - 0.5 * (2.0 * std::f64::consts::PI).ln()
                - (1.0 - a * a).ln();
            assert!(
                (analytic - *l as f64).abs() < 2e-3 * (1.0 + analytic.abs()),
                "a = {a}: {l} vs analytic {analytic}"
            );
            integral += (*l as f64).exp() * 2.0 / n as f64;
        }
        assert!((integral - 1.0).abs() < 1e-2, "∫ p(a) da = {integral}");
    }

    #[test]
    fn samples_lie_in_the_open_box_and_stay_finite_when_saturated() {
        let d = test_device();
        let dist = TanhGaussian {
            mean: Tensor::<2>::from_floats([[0.0, 20.0]], &d),
            log_std: Tensor::<2>::from_floats([[0.0, 0.0]], &d),
        };
        let (a, lp) = dist.rsample(Tensor::<2>::from_floats([[0.5, 0.0]], &d));
        let a: Vec<f32> = a.into_data().try_to_vec::<f32>().unwrap();
        assert!(a.iter().all(|v| v.abs() <= 1.0));
        assert!(
            lp.into_scalar::<f32>().is_finite(),
            "tanh saturation must not give -inf log det"
        );
    }
}
