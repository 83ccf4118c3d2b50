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

    /// Distance in units of the last place between two f32s (0 for +0 and −0).
    fn ulps(a: f32, b: f32) -> u64 {
        let ordered = |x: f32| {
            let bits = x.to_bits() as i64;
            if bits & 0x8000_0000 != 0 {
                -(bits & 0x7fff_ffff)
            } else {
                bits
            }
        };
        ordered(a).abs_diff(ordered(b))
    }

    /// The largest ulp error of vendor/burn-flex.patch's branch-free `tanh_f32` against f64
    /// `tanh` rounded to f32, over the bit patterns `start, start + step, ...` of one sign
    /// below `end` (positive ones: the function is odd by construction, the sign bit copied
    /// back).
    fn tanh_worst(start: f32, end: f32, step: u32) -> (u64, f32) {
        let mut worst = (0, 0.0);
        let mut bits = start.to_bits();
        while bits < end.to_bits() {
            let x = f32::from_bits(bits);
            let e = ulps(burn_flex::ops::unary::tanh_f32(x), (x as f64).tanh() as f32);
            if e > worst.0 {
                worst = (e, x);
            }
            bits = match bits.checked_add(step) {
                Some(b) => b,
                None => break,
            };
        }
        worst
    }

    /// The patch's tanh: within 1 ulp on a sample of the finite f32s (every 101st bit
    /// pattern) and on every f32 of [0.6, 0.65], where it switches from the
    /// polynomial to the exponential form; the special values as libm gives them. An error
    /// in a coefficient, the ln 2 split or the exponent bits shows as thousands of ulp.
    #[test]
    fn flex_tanh_is_within_1_ulp_of_the_correctly_rounded_value() {
        let (e, x) = tanh_worst(0.0, f32::MAX, 101);
        assert!(e <= 1, "tanh({x:e}): {e} ulp");
        let (e, x) = tanh_worst(0.6, 0.65, 1);
        assert!(e <= 1, "tanh({x:e}) near the switch: {e} ulp");
        for x in [1e-30f32, 0.3, 0.9, 4.0, 12.0] {
            let (t, m) = (
                burn_flex::ops::unary::tanh_f32(x),
                burn_flex::ops::unary::tanh_f32(-x),
            );
            assert_eq!(m.to_bits(), (-t).to_bits(), "odd at {x}");
        }
        let tanh = burn_flex::ops::unary::tanh_f32;
        assert_eq!(tanh(0.0).to_bits(), 0.0f32.to_bits());
        assert_eq!(tanh(-0.0).to_bits(), (-0.0f32).to_bits());
        assert_eq!(tanh(f32::INFINITY), 1.0);
        assert_eq!(tanh(f32::NEG_INFINITY), -1.0);
        assert_eq!(tanh(f32::MAX), 1.0);
        assert_eq!(tanh(f32::from_bits(1)), f32::from_bits(1));
        assert!(tanh(f32::NAN).is_nan());
    }

    /// The same over every positive finite f32, with libm's `tanhf` beside it, in one pass
    /// (about 70 s in the test profile): `cargo test --lib -- --ignored flex_tanh_exhaustive`.
    #[test]
    #[ignore]
    fn flex_tanh_exhaustive() {
        let (mut ours, mut libm, mut differ) = ((0, 0.0f32), (0, 0.0f32), 0u64);
        for bits in 0..f32::INFINITY.to_bits() {
            let x = f32::from_bits(bits);
            let (t, l) = (burn_flex::ops::unary::tanh_f32(x), x.tanh());
            let want = (x as f64).tanh() as f32;
            for (worst, got) in [(&mut ours, t), (&mut libm, l)] {
                let e = ulps(got, want);
                if e > worst.0 {
                    *worst = (e, x);
                }
            }
            differ += (t.to_bits() != l.to_bits()) as u64;
        }
        let ((e, x), (l, lx)) = (ours, libm);
        println!("{{\"name\": \"flex_tanh_worst_ulp\", \"value\": {e}, \"at\": {x:e}}}");
        println!("{{\"name\": \"libm_tanhf_worst_ulp\", \"value\": {l}, \"at\": {lx:e}}}");
        println!("{{\"name\": \"flex_tanh_differs_from_libm\", \"value\": {differ}}}");
        assert!(e <= 1, "tanh({x:e}): {e} ulp");
    }

    /// `Tensor::tanh` on Flex goes through the patch's `tanh_f32` on contiguous and strided
    /// (sliced) tensors, plain and under autodiff, whose backward is still `1 − tanh²`.
    #[test]
    fn flex_tensor_tanh_is_the_patched_one_and_differentiates() {
        let mut rng = StdRng::seed_from_u64(3);
        let v: Vec<f32> = (0..4096).map(|_| rng.random_range(-6.0f32..6.0)).collect();
        let want: Vec<u32> = v
            .iter()
            .map(|&x| burn_flex::ops::unary::tanh_f32(x).to_bits())
            .collect();
        let libm_differs = v
            .iter()
            .zip(&want)
            .filter(|(x, w)| x.tanh().to_bits() != **w)
            .count();
        for device in [Device::flex(), Device::flex().autodiff()] {
            let t = matrix(v.clone(), 1024, 4, &device);
            let got: Vec<u32> = to_vec(t.clone().tanh())
                .iter()
                .map(|x| x.to_bits())
                .collect();
            assert_eq!(got, want, "contiguous");
            let cols = t.clone().slice([0..1024, 1..3]).tanh();
            let got = to_vec(cols);
            for (i, g) in got.iter().enumerate() {
                assert_eq!(g.to_bits(), want[(i / 2) * 4 + 1 + i % 2], "strided {i}");
            }
            // one column: blocks of one element
            let got = to_vec(t.clone().slice([0..1024, 3..4]).tanh());
            for (i, g) in got.iter().enumerate() {
                assert_eq!(g.to_bits(), want[i * 4 + 3], "column {i}");
            }
        }
        let device = Device::flex().autodiff();
        let x = matrix(v.clone(), 1024, 4, &device).require_grad();
        let grads = x.clone().tanh().sum().backward();
        let g = to_vec(x.grad(&grads).expect("tanh's gradient"));
        for (gi, wi) in g.iter().zip(&want) {
            let y = f32::from_bits(*wi);
            assert!((gi - (1.0 - y * y)).abs() <= 1e-6, "{gi} vs 1 - {y}^2");
        }
        // were the patch dropped, Flex would give libm's values, which differ by 1-2 ulp in places
        assert!(
            libm_differs > 0,
            "libm's tanhf agrees with the patch on every draw"
        );
    }
}
