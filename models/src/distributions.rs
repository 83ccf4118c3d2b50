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

/// The per-dimension terms `log N(u; μ, σ) − log(1 − tanh²(u))` of a tanh-squashed Gaussian's
/// log-density at pre-squash values `u`, for tensors of any rank that broadcast together
/// (summed over the action dimension they give [`TanhGaussian::log_prob_pre_tanh`]).
/// `log(1 − tanh²(u)) = 2(log 2 − u − softplus(−2u))` keeps it finite where tanh saturates.
pub fn log_density_terms<const D: usize>(
    u: Tensor<D>,
    mean: Tensor<D>,
    log_std: Tensor<D>,
) -> Tensor<D> {
    let z = (u.clone() - mean) / log_std.clone().exp();
    let normal = z.square().mul_scalar(-0.5) - log_std - 0.5 * (2.0 * std::f32::consts::PI).ln();
    let log_det = (u.clone().neg().add_scalar(std::f32::consts::LN_2)
        - softplus(u.mul_scalar(-2.0), 1.0))
    .mul_scalar(2.0);
    normal - log_det
}

/// `log Φ(x)`, the standard normal's log-CDF, finite with finite gradients for every `x`: erf
/// above `x = −3`, below it `log φ(x) + log R(−x)` with Sampford's bound on Mills' ratio
/// `R(t) ≈ 4 / (3t + √(t² + 8))` (0.07 % off at the switch, tighter beyond), where
/// `1 + erf` would round to 0 in f32.
pub fn log_normal_cdf<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    const SWITCH: f32 = -3.0;
    let near = x
        .clone()
        .clamp_min(SWITCH)
        .mul_scalar(std::f32::consts::FRAC_1_SQRT_2)
        .erf()
        .add_scalar(1.0)
        .mul_scalar(0.5)
        .log();
    let t = x.clone().clamp_max(SWITCH).neg();
    let mills = (t.clone().mul_scalar(3.0) + t.clone().square().add_scalar(8.0).sqrt())
        .recip()
        .mul_scalar(4.0);
    let tail = t.square().mul_scalar(-0.5) - 0.5 * (2.0 * std::f32::consts::PI).ln() + mills.log();
    near.mask_where(x.lower_elem(SWITCH), tail)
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

    /// `log p(tanh(u))` for pre-squash values `u`, summed over the action dimensions
    /// ([`log_density_terms`]).
    ///
    /// # Shapes
    /// - `u`: `[batch, dim]` -> `[batch, 1]`
    pub fn log_prob_pre_tanh(&self, u: Tensor<2>) -> Tensor<2> {
        log_density_terms(u, self.mean.clone(), self.log_std.clone()).sum_dim(1)
    }

    /// The deterministic action `tanh(μ)` (evaluation).
    pub fn mode(&self) -> Tensor<2> {
        self.mean.clone().tanh()
    }
}

/// An action box `[low, high]^dim`: tanh-squashed actions in `(-1, 1)` are mapped affinely
/// onto it, `a = c + h·y` with centre `c = (low + high)/2` and half-width `h = (high − low)/2`,
/// and densities pick up `−Σ_i log h_i`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ActionBox {
    /// Lower bounds.
    pub low: Vec<f32>,
    /// Upper bounds.
    pub high: Vec<f32>,
}

impl ActionBox {
    /// The box `[low, high]`.
    ///
    /// # Panics
    /// If the lengths differ or some `low >= high`.
    pub fn new(low: Vec<f32>, high: Vec<f32>) -> Self {
        assert!(
            low.len() == high.len() && low.iter().zip(&high).all(|(l, h)| l < h),
            "ActionBox: need low < high elementwise, got {low:?} and {high:?}"
        );
        Self { low, high }
    }

    /// Dimensions.
    pub fn dim(&self) -> usize {
        self.low.len()
    }

    fn centre_half(&self, device: &Device) -> (Tensor<2>, Tensor<2>) {
        let n = self.dim();
        let c: Vec<f32> = self
            .low
            .iter()
            .zip(&self.high)
            .map(|(l, h)| 0.5 * (l + h))
            .collect();
        let w: Vec<f32> = self
            .low
            .iter()
            .zip(&self.high)
            .map(|(l, h)| 0.5 * (h - l))
            .collect();
        (
            Tensor::<1>::from_floats(c.as_slice(), device).reshape([1, n]),
            Tensor::<1>::from_floats(w.as_slice(), device).reshape([1, n]),
        )
    }

    /// `(-1, 1)` actions to the box // [batch, dim]
    pub fn to_box(&self, y: Tensor<2>) -> Tensor<2> {
        let (c, h) = self.centre_half(&y.device());
        y * h + c
    }

    /// Box actions in the unit box, `(a − c)/h` // [batch, dim]
    pub fn to_unit(&self, a: Tensor<2>) -> Tensor<2> {
        let (c, h) = self.centre_half(&a.device());
        (a - c) / h
    }

    /// Box actions back to pre-tanh values `atanh((a − c)/h)`, clamped inside `±(1 − 1e-6)`.
    pub fn pre_tanh(&self, a: Tensor<2>) -> Tensor<2> {
        self.pre_tanh_within(a, 1e-6)
    }

    /// [`Self::pre_tanh`] with the unit-box value clamped inside `±(1 − margin)`: a label on
    /// the box's face (a clamped expert action) becomes `atanh(1 − margin)`, not ±7.
    pub fn pre_tanh_within(&self, a: Tensor<2>, margin: f32) -> Tensor<2> {
        let m = margin.max(1e-6);
        let y = self.to_unit(a).clamp(-1.0 + m, 1.0 - m);
        // atanh(y) = ½ log((1 + y)/(1 − y))
        (y.clone().add_scalar(1.0) / y.neg().add_scalar(1.0))
            .log()
            .mul_scalar(0.5)
    }

    /// `Σ_i log h_i`, subtracted from `(-1, 1)` log-densities.
    pub fn log_half_width(&self) -> f32 {
        self.log_half_widths().iter().sum()
    }

    /// `log h_i` per dimension (a density's Jacobian term where only some dimensions are
    /// densities, as in a censored likelihood).
    pub fn log_half_widths(&self) -> Vec<f32> {
        self.low
            .iter()
            .zip(&self.high)
            .map(|(l, h)| (0.5 * (h - l)).ln())
            .collect()
    }

    /// `log` of the box volume: the log-density of the uniform on it is its negative.
    pub fn log_volume(&self) -> f32 {
        self.low
            .iter()
            .zip(&self.high)
            .map(|(l, h)| (h - l).ln())
            .sum()
    }
}

impl TanhGaussian {
    /// A reparameterised sample in `bx` and its log-density there // ([batch, dim], [batch, 1])
    pub fn rsample_in(&self, eps: Tensor<2>, bx: &ActionBox) -> (Tensor<2>, Tensor<2>) {
        let (y, logp) = self.rsample(eps);
        (bx.to_box(y), logp.sub_scalar(bx.log_half_width()))
    }

    /// The log-density of box actions `a` // [batch, 1]
    pub fn log_prob_in(&self, a: Tensor<2>, bx: &ActionBox) -> Tensor<2> {
        self.log_prob_pre_tanh(bx.pre_tanh(a))
            .sub_scalar(bx.log_half_width())
    }

    /// The deterministic action `tanh(μ)` in `bx`.
    pub fn mode_in(&self, bx: &ActionBox) -> Tensor<2> {
        bx.to_box(self.mode())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_device;

    /// `log Φ` against tabulated values on both sides of the switch, and its gradient
    /// against the analytic `φ(x)/Φ(x)` (finite deep in the tail, where erf alone gives 0).
    #[test]
    fn log_normal_cdf_matches_tables_and_its_gradient_is_the_inverse_mills_ratio() {
        let d = test_device().autodiff();
        // Φ(x) from the tables (Abramowitz & Stegun 26.2)
        let table = [
            (2.0f32, 0.977_249_87f64),
            (0.0, 0.5),
            (-1.0, 0.158_655_25),
            (-2.9, 1.865_88e-3),
            (-3.1, 9.676_03e-4),
            (-5.0, 2.866_52e-7),
            (-10.0, 7.619_85e-24),
        ];
        let xs: Vec<f32> = table.iter().map(|t| t.0).collect();
        let x = Tensor::<1>::from_floats(xs.as_slice(), &d).require_grad();
        let y = log_normal_cdf(x.clone());
        let vals: Vec<f32> = y.clone().inner().into_data().try_to_vec().unwrap();
        for ((xv, p), v) in table.iter().zip(&vals) {
            assert!(
                (*v as f64 - p.ln()).abs() < 2e-3 * p.ln().abs().max(1.0),
                "log Φ({xv}) = {v}, expected {}",
                p.ln()
            );
        }
        let g = y.sum().backward();
        let grad: Vec<f32> = x.grad(&g).unwrap().into_data().try_to_vec().unwrap();
        for ((xv, p), gv) in table.iter().zip(&grad) {
            let phi = (-0.5 * (*xv as f64).powi(2)).exp() / (2.0 * std::f64::consts::PI).sqrt();
            let want = phi / p;
            assert!(
                (*gv as f64 - want).abs() < 1e-2 * want.max(1.0),
                "d log Φ/dx at {xv}: {gv}, expected {want}"
            );
        }
    }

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

    /// In a box the density still integrates to 1 and a sample's log-density equals
    /// `log_prob_in` of the same action.
    #[test]
    fn box_density_integrates_to_one_and_matches_the_sample() {
        let d = test_device();
        let bx = ActionBox::new(vec![0.0], vec![1.0]);
        let n = 4000;
        let a: Vec<f32> = (0..n).map(|i| (i as f32 + 0.5) / n as f32).collect();
        let dist = TanhGaussian {
            mean: Tensor::<2>::full([n, 1], 0.4, &d),
            log_std: Tensor::<2>::full([n, 1], -0.3, &d),
        };
        let lp: Vec<f32> = dist
            .log_prob_in(
                Tensor::<1>::from_floats(a.as_slice(), &d).reshape([n, 1]),
                &bx,
            )
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let integral: f64 = lp.iter().map(|l| (*l as f64).exp() / n as f64).sum();
        assert!(
            (integral - 1.0).abs() < 1e-2,
            "∫ p(a) da over [0, 1] = {integral}"
        );
        let one = TanhGaussian {
            mean: Tensor::<2>::from_floats([[0.4]], &d),
            log_std: Tensor::<2>::from_floats([[-0.3]], &d),
        };
        let (s, ls) = one.rsample_in(Tensor::<2>::from_floats([[0.7]], &d), &bx);
        let again = one.log_prob_in(s.clone(), &bx).into_scalar::<f32>();
        let s = s.into_scalar::<f32>();
        assert!((0.0..=1.0).contains(&s));
        assert!((ls.into_scalar::<f32>() - again).abs() < 1e-4);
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
