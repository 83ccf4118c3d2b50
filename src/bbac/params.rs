//! Parameter-space helpers every actor-critic here needs, for any burn module: flattened
//! copies of the weights (the RP-BBAC prior anchors ε_l + φ0), the squared distance to such an
//! anchor (the prior term of eq. 3.23), and Polyak averaging of a target network (eq. 3.24).
use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::prelude::*;

/// The module's float parameters, each flattened to 1-D, in visiting order.
pub fn flat_params<M: Module>(module: &M) -> Vec<Tensor<1>> {
    struct Collect(Vec<Tensor<1>>);
    impl ModuleVisitor for Collect {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let v = param.val();
            let n = v.shape().num_elements();
            self.0.push(v.reshape([n]));
        }
    }
    let mut c = Collect(Vec::new());
    module.visit(&mut c);
    c.0
}

/// Draws every lazily initialised parameter of `module` now. burn initialises a parameter on
/// its first use; learners call this in their constructor so all weights come from the RNG
/// state seeded for them, not from whatever another thread left when they are first used.
pub fn force_init<M: Module>(module: &M) {
    let _ = flat_params(module);
}

/// `Σ ‖θ − anchor‖²` over every parameter, differentiable in `module`'s parameters; the
/// anchor tensors (from [`flat_params`]) carry no gradient.
pub fn sq_distance<M: Module>(module: &M, anchor: &[Tensor<1>]) -> Tensor<1> {
    let params = flat_params(module);
    assert_eq!(
        params.len(),
        anchor.len(),
        "anchor has {} tensors, the module {}",
        anchor.len(),
        params.len()
    );
    params
        .into_iter()
        .zip(anchor)
        .map(|(p, a)| (p - a.clone()).square().sum())
        .reduce(|a, b| a + b)
        .expect("a module with parameters")
}

/// Polyak averaging `target ← (1 − τ)·target + τ·online` (eq. 3.24 with β = τ), on the
/// target's device; the online parameters enter as constants (`inner`: no autodiff).
pub fn polyak<M: Module>(target: M, online: &M, tau: f64) -> M {
    struct Mix {
        src: std::vec::IntoIter<Tensor<1>>,
        tau: f64,
    }
    impl ModuleMapper for Mix {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let src = self
                .src
                .next()
                .expect("target and online modules have the same parameters");
            param.map(|t| {
                let shape = t.shape();
                t.mul_scalar(1.0 - self.tau) + src.reshape(shape).mul_scalar(self.tau)
            })
        }
    }
    let src = flat_params(online)
        .into_iter()
        .map(|t| t.inner())
        .collect::<Vec<_>>()
        .into_iter();
    target.map(&mut Mix { src, tau })
}

#[cfg(test)]
mod tests {
    use super::*;
    use models::MlpConfig;

    #[test]
    fn polyak_moves_the_target_by_tau_and_distance_is_the_squared_norm() {
        let d = Device::flex();
        d.seed(1);
        let a = MlpConfig::new(2, 1).with_hidden(vec![3]).init(&d);
        let b = MlpConfig::new(2, 1).with_hidden(vec![3]).init(&d);
        let (pa, pb) = (flat_params(&a), flat_params(&b));
        let mixed = flat_params(&polyak(a.clone(), &b, 0.25));
        for ((x, y), m) in pa.iter().zip(&pb).zip(&mixed) {
            let want = x.clone().mul_scalar(0.75) + y.clone().mul_scalar(0.25);
            assert!((want - m.clone()).abs().max().into_scalar::<f32>() < 1e-6);
        }
        let by_hand: f32 = pa
            .iter()
            .zip(&pb)
            .map(|(x, y)| (x.clone() - y.clone()).square().sum().into_scalar::<f32>())
            .sum();
        let d2 = sq_distance(&a, &pb).into_scalar::<f32>();
        assert!(
            (d2 - by_hand).abs() < 1e-5 * by_hand.max(1.0),
            "{d2} vs {by_hand}"
        );
        assert!(sq_distance(&a, &pa).into_scalar::<f32>() == 0.0);
    }
}
