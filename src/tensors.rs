//! Conversions between plain env buffers and burn tensors (observations become tensors only
//! in this crate: `envs` has no burn dependency).
use burn::prelude::*;

/// A minibatch of transitions `(s, a, r, s', 1 − terminated)` on a learner's device, one
/// row per transition: every learner's input. `A` is the actions' type: `Tensor<2>` for
/// control (`[batch, act_dim]`), `()` for policy evaluation, whose data carry no actions.
#[derive(Clone, Debug)]
pub struct Batch<A = Tensor<2>> {
    /// States // [batch, obs_dim]
    pub obs: Tensor<2>,
    /// Actions // [batch, act_dim]
    pub act: A,
    /// Rewards // [batch, 1]
    pub reward: Tensor<2>,
    /// `1 − terminated`: 0 where s' is terminal (no bootstrap), else 1 (a truncated
    /// transition bootstraps) // [batch, 1]
    pub not_done: Tensor<2>,
    /// Next states // [batch, obs_dim]
    pub next_obs: Tensor<2>,
}

/// Row-major `rows x cols` floats to a `[rows, cols]` tensor.
///
/// # Panics
/// If `data.len() != rows * cols`.
pub fn matrix(data: Vec<f32>, rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    assert_eq!(
        data.len(),
        rows * cols,
        "matrix: {} values for a {rows}x{cols} tensor",
        data.len()
    );
    Tensor::<1>::from_floats(data.as_slice(), device).reshape([rows, cols])
}

/// A tensor's values as a flat `Vec<f32>`.
pub fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("f32 data")
}

/// A one-element tensor's value.
pub fn scalar(t: Tensor<1>) -> f64 {
    t.into_scalar::<f32>() as f64
}
