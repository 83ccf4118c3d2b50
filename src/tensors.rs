//! Conversions between plain env buffers and burn tensors (observations become tensors only
//! in this crate: `envs` has no burn dependency).
use burn::prelude::*;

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
