//! Adam in one pass over each parameter: burn's `Adam` runs its update as about a dozen
//! tensor ops per parameter (each a pass over the parameter's size and a fresh allocation),
//! which is most of an optimiser step for the small networks of SAC-style agents. [`adam`]
//! computes, element by element, exactly the f32 operations burn's `Adam` composes (same
//! order, no fused multiply-add), so parameters and moments carry the same bits, and keeps
//! burn's own [`AdamState`] so checkpoints written by either load into the other.

use burn::optim::{
    Adam, AdamConfig, AdamState, AdaptiveMomentumState, LearningRate, ModuleOptimizer, Optimizer,
};
use burn::tensor::{DType, Device, Tensor, TensorData};

/// burn's defaults, which every learner here uses.
const BETA_1: f32 = 0.9;
const BETA_2: f32 = 0.999;

/// Adam (β₁ 0.9, β₂ 0.999, no weight decay, no AMSGrad) with denominator constant `epsilon`,
/// as a module optimiser; the same numbers as `AdamConfig::new().with_epsilon(epsilon).init()`.
pub fn adam(epsilon: f32) -> ModuleOptimizer {
    ModuleOptimizer::from(OnePassAdam {
        beta_1: BETA_1,
        beta_2: BETA_2,
        epsilon,
        composed: AdamConfig::new()
            .with_beta_1(BETA_1)
            .with_beta_2(BETA_2)
            .with_epsilon(epsilon)
            .build(),
    })
}

/// The optimiser behind [`adam`].
#[derive(Clone)]
struct OnePassAdam {
    beta_1: f32,
    beta_2: f32,
    epsilon: f32,
    /// burn's Adam, for tensors that are not f32
    composed: Adam,
}

impl Optimizer for OnePassAdam {
    type State<const D: usize> = AdamState<D>;

    fn step<const D: usize>(
        &self,
        lr: LearningRate,
        tensor: Tensor<D>,
        grad: Tensor<D>,
        state: Option<Self::State<D>>,
    ) -> (Tensor<D>, Option<Self::State<D>>) {
        let f32s = |t: &Tensor<D>| t.dtype() == DType::F32;
        let moments_f32 = state.as_ref().is_none_or(|s| {
            f32s(&s.momentum.moment_1)
                && f32s(&s.momentum.moment_2)
                && s.momentum.max_moment_2.is_none()
        });
        if !(f32s(&tensor) && f32s(&grad) && moments_f32) {
            return self.composed.step(lr, tensor, grad, state);
        }
        let device = tensor.device();
        let mut param = tensor.into_data();
        let grad = grad.into_data();
        let (time, m, v) = match state {
            Some(s) => (
                s.momentum.time + 1,
                Some(s.momentum.moment_1.into_data()),
                Some(s.momentum.moment_2.into_data()),
            ),
            None => (1, None, None),
        };
        let g = grad.as_slice::<f32>().expect("f32 gradient");
        let (b1, b2) = (self.beta_1, self.beta_2);
        let (f1, f2) = (1.0 - b1, 1.0 - b2);
        // burn's bias correction, in the same f32 arithmetic (burn-optim adam.rs)
        let bias_correction2_sqrt = (1.0 - b2.powi(time as i32)).sqrt();
        let combined = bias_correction2_sqrt / (1.0 - b1.powi(time as i32));
        let eps = self.epsilon * bias_correction2_sqrt;
        let lr = lr as f32;
        let (m, v) = match (m, v) {
            (Some(mut m), Some(mut v)) => {
                let (ms, vs, p) = (slice(&mut m), slice(&mut v), slice(&mut param));
                for i in 0..g.len() {
                    let gi = g[i];
                    ms[i] = ms[i] * b1 + gi * f1;
                    vs[i] = vs[i] * b2 + (gi * gi) * f2;
                    p[i] -= (ms[i] * combined) / (vs[i].sqrt() + eps) * lr;
                }
                (m, v)
            }
            _ => {
                let (mut ms, mut vs) = (Vec::with_capacity(g.len()), Vec::with_capacity(g.len()));
                let p = slice(&mut param);
                for i in 0..g.len() {
                    let gi = g[i];
                    let (mi, vi) = (gi * f1, (gi * gi) * f2);
                    p[i] -= (mi * combined) / (vi.sqrt() + eps) * lr;
                    ms.push(mi);
                    vs.push(vi);
                }
                let shape = grad.shape().clone();
                (
                    TensorData::new(ms, shape.clone()),
                    TensorData::new(vs, shape),
                )
            }
        };
        let state = AdamState::new(AdaptiveMomentumState::new(
            time,
            Tensor::from_data(m, &device),
            Tensor::from_data(v, &device),
        ));
        (Tensor::from_data(param, &device), Some(state))
    }

    fn to_device<const D: usize>(state: Self::State<D>, device: &Device) -> Self::State<D> {
        <Adam as Optimizer>::to_device(state, device)
    }
}

/// A contiguous f32 tensor's values, writable.
fn slice(d: &mut TensorData) -> &mut [f32] {
    d.as_mut_slice::<f32>().expect("f32 data")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::MlpConfig;
    use burn::optim::GradientsParams;

    /// Ten steps of an MLP's regression loss under [`adam`] and under burn's Adam leave
    /// parameters that agree to the bit, on Flex and NdArray; an optimiser that swapped the
    /// bias corrections, dropped ε's correction or fused a multiply-add would not.
    #[test]
    #[allow(deprecated)] // burn-ndarray, still a backend this project runs on
    fn one_pass_adam_equals_burns_adam_to_the_bit() {
        for device in [Device::flex().autodiff(), Device::ndarray().autodiff()] {
            device.seed(3);
            let cfg = MlpConfig::new(4, 2).with_hidden(vec![16, 16]);
            let init = cfg.init(&device);
            let x = Tensor::<2>::random([32, 4], burn::tensor::Distribution::Default, &device);
            let y = Tensor::<2>::random([32, 2], burn::tensor::Distribution::Default, &device);
            let train = |mut optim: ModuleOptimizer| {
                let mut m = init.clone();
                for step in 0..10 {
                    let loss = (m.forward(x.clone()) - y.clone()).square().mean();
                    let grads = GradientsParams::from_grads(loss.backward(), &m);
                    m = optim.step(1e-2 / (1.0 + step as f64), m, grads);
                }
                let out = m.forward(x.clone()).into_data();
                out.as_slice::<f32>()
                    .unwrap()
                    .iter()
                    .map(|v| v.to_bits())
                    .collect::<Vec<_>>()
            };
            let ours = train(adam(1e-6));
            let burns = train(AdamConfig::new().with_epsilon(1e-6).init());
            assert_eq!(ours, burns, "{device:?}: outputs after 10 steps differ");
            // and the steps moved something
            let before = init.forward(x.clone()).into_data();
            let before: Vec<u32> = before
                .as_slice::<f32>()
                .unwrap()
                .iter()
                .map(|v| v.to_bits())
                .collect();
            assert_ne!(ours, before);
        }
    }
}
