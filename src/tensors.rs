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

/// Runs `f` on a worker of rayon's global pool (inline if already on one), for a gradient step
/// that runs on one thread: burn-flex splits its large products over that pool, and an op
/// issued from outside it is injected cold and waited on, the caller asleep, once per op; from
/// a worker the split is pushed to its own deque and the caller works on it too. Measured
/// (issue 29, 2026-12-24, release, 2-core Zen 3, three interleaved rounds): `mlp_step` 695 →
/// 784 steps/s, `apes_transfer_update` 1.59 → 1.66 updates/s, the same numbers.
pub fn on_pool_worker<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    rayon::scope(|_| f())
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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, Rng, SeedableRng};

    /// `Σ_k a[i, k] b[k, j]` in f64 for row-major `a` `[m, k]` and `b` `[k, n]`.
    fn naive(a: &[f32], b: &[f32], m: usize, k: usize, n: usize) -> Vec<f64> {
        let mut c = vec![0.0f64; m * n];
        for i in 0..m {
            for j in 0..n {
                c[i * n + j] = (0..k)
                    .map(|l| a[i * k + l] as f64 * b[l * n + j] as f64)
                    .sum();
            }
        }
        c
    }

    /// vendor/burn-flex.patch hands gemm uninitialised outputs: every element must still be
    /// written, on the 2-D path (plain, transposed operand, empty inner dimension) and the
    /// batched one, with and without autodiff. A skipped element shows as garbage (or as the
    /// previous, freed output of the same size, which the loop makes likely to be reused).
    #[test]
    fn matmul_writes_every_output_element() {
        let mut rng = StdRng::seed_from_u64(1);
        for device in [Device::flex(), Device::flex().autodiff()] {
            for &(m, k, n) in &[
                (1, 1, 1),
                (3, 0, 4),
                (7, 5, 3),
                (64, 33, 129),
                (256, 10, 256),
            ] {
                for _ in 0..2 {
                    let a: Vec<f32> = (0..m * k).map(|_| rng.random_range(-1.0..1.0)).collect();
                    let b: Vec<f32> = (0..k * n).map(|_| rng.random_range(-1.0..1.0)).collect();
                    let want = naive(&a, &b, m, k, n);
                    let check = |got: Vec<f32>, what: &str| {
                        assert_eq!(got.len(), m * n, "{what}");
                        for (g, w) in got.iter().zip(&want) {
                            assert!(
                                (*g as f64 - w).abs() <= 1e-4 * (1.0 + w.abs()),
                                "{what} ({m}, {k}, {n}): {g} vs {w}"
                            );
                        }
                    };
                    // an empty inner dimension: gemm must write the zeros itself
                    let mat = |v: Vec<f32>, r: usize, c: usize| match v.is_empty() {
                        true => Tensor::<2>::zeros([r, c], &device),
                        false => matrix(v, r, c, &device),
                    };
                    let ta = mat(a.clone(), m, k);
                    let tb = mat(b.clone(), k, n);
                    check(to_vec(ta.clone().matmul(tb.clone())), "2-D");
                    // the same product with a transposed (strided) left operand
                    let a_t: Vec<f32> = (0..k * m).map(|i| a[(i % m) * k + i / m]).collect();
                    let at = mat(a_t, k, m).transpose();
                    check(to_vec(at.matmul(tb.clone())), "strided");
                    // batched: three copies of the product in one [3, m, n] output (burn's
                    // reshape reads a 0 as "keep", so no empty operand here)
                    if k > 0 {
                        let ba = ta.clone().unsqueeze::<3>().repeat_dim(0, 3);
                        let bb = tb.clone().unsqueeze::<3>().repeat_dim(0, 3);
                        let batched = to_vec(ba.matmul(bb));
                        assert_eq!(batched.len(), 3 * m * n);
                        for c in batched.chunks(m * n) {
                            check(c.to_vec(), "batched");
                        }
                    }
                }
            }
        }
    }
}
