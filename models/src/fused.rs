//! A linear layer with its bias and ReLU in one pass over the output, as a burn backend
//! extension (issue 29 item 3): on Flex the product is written by gemm into an uninitialised
//! buffer (vendor/burn-flex.patch) and one epilogue loop adds the bias and clips it, where the
//! graph `relu(x·w + b)` makes two more passes and two more allocations; under `Autodiff` a
//! hand-written backward computes what burn's own nodes for that graph compute, with the same
//! backend calls, so values and gradients are bit-identical to the unfused graph (tested below).
//!
//! Shapes: `x [rows, k]`, `w [k, n]`, `b [1, n]`; or one layer per ensemble member,
//! `x [m, rows, k]`, `w [m, k, n]`, `b [m, 1, n]`.
// burn-ndarray is deprecated, but still a backend this project runs on (src/device.rs), and the
// extension must name it or a run on it panics; the macro's code carries the warning's span.
#![allow(deprecated)]
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::autodiff::{Autodiff, NodeId};
use burn::backend::flex::FlexTensor;
use burn::backend::ops::FloatTensorOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Backend, DType, Flex, NdArray, TensorMetadata};
use burn::prelude::*;

/// The fused layer on every backend this project dispatches to: NdArray (and any backend
/// without its own body) composes burn's primitives, Flex fuses, Autodiff differentiates.
#[backend_extension(Flex, NdArray, Autodiff)]
pub trait FusedLinearBackend: Backend {
    /// `relu(x·w + b)` when `relu`, else `x·w + b`.
    fn fused_linear(
        x: FloatTensor<Self>,
        w: FloatTensor<Self>,
        b: FloatTensor<Self>,
        relu: bool,
    ) -> FloatTensor<Self> {
        composed::<Self>(x, w, b, relu)
    }
}

/// The unfused graph: what every backend computes, and the reference for the fused one.
fn composed<B: Backend>(
    x: FloatTensor<B>,
    w: FloatTensor<B>,
    b: FloatTensor<B>,
    relu: bool,
) -> FloatTensor<B> {
    epilogue::<B>(B::float_matmul(x, w), b, relu)
}

/// `relu(y + b)` or `y + b` as two of burn's passes.
fn epilogue<B: Backend>(y: FloatTensor<B>, b: FloatTensor<B>, relu: bool) -> FloatTensor<B> {
    let z = B::float_add(y, b);
    if relu {
        B::relu(z)
    } else {
        z
    }
}

impl FusedLinearBackend for NdArray {}

impl FusedLinearBackend for Flex {
    fn fused_linear(x: FlexTensor, w: FlexTensor, b: FlexTensor, relu: bool) -> FlexTensor {
        if x.dtype() != DType::F32 || b.dtype() != DType::F32 {
            return composed::<Flex>(x, w, b, relu);
        }
        let mut y = Flex::float_matmul(x, w);
        let shape = y.shape();
        let n = shape[shape.num_dims() - 1];
        let b = match b.layout().contiguous_offsets() {
            Some(_) => b,
            None => b.to_contiguous(),
        };
        let bias = b.as_slice::<f32>().expect("contiguous f32 bias");
        let len = shape.num_elements();
        let whole = matches!(y.layout().contiguous_offsets(), Some((0, end)) if end == len);
        // one bias row per leading (member) index, shared by that block's rows
        if !whole || n == 0 || bias.len() % n != 0 || len % bias.len().max(1) != 0 {
            return epilogue::<Flex>(y, b, relu);
        }
        let block = len / (bias.len() / n);
        let out = y.storage_mut::<f32>();
        // relu as burn-flex's: NaN kept, everything not above 0 becomes 0
        let clip = |z: f32| if z.is_nan() || z > 0.0 { z } else { 0.0 };
        for (out, bias) in out.chunks_exact_mut(block).zip(bias.chunks_exact(n)) {
            for row in out.chunks_exact_mut(n) {
                match relu {
                    true => row
                        .iter_mut()
                        .zip(bias)
                        .for_each(|(o, c)| *o = clip(*o + c)),
                    false => row.iter_mut().zip(bias).for_each(|(o, c)| *o += c),
                }
            }
        }
        y
    }
}

/// The backward of `relu(x·w + b)`: the ReLU mask from the output, then the calls burn's own
/// matmul and broadcast-add nodes make, so the gradients carry the same bits.
#[derive(Debug)]
struct FusedLinearBackward;

impl<B: Backend> Backward<B, 3> for FusedLinearBackward {
    /// `x` (for `∂w`), `w` (for `∂x`), the output (for the ReLU mask; `None` without ReLU).
    type State = (Option<NodeId>, Option<NodeId>, Option<FloatTensor<B>>);

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, ck: &mut Checkpointer) {
        let [node_x, node_w, node_b] = ops.parents;
        let (x, w, y) = ops.state;
        let grad = grads.consume::<B>(&ops.node);
        let dz = match y {
            Some(y) => B::relu_backward(y, grad),
            None => grad,
        };
        let w = node_x
            .as_ref()
            .map(|_| ck.retrieve_node_output::<FloatTensor<B>>(w.expect("w kept for ∂x")));
        let x = node_w
            .as_ref()
            .map(|_| ck.retrieve_node_output::<FloatTensor<B>>(x.expect("x kept for ∂w")));
        let dx = || w.map(|w| B::float_matmul(dz.clone(), B::float_transpose(w)));
        let dw = || x.map(|x| B::float_matmul(B::float_transpose(x), dz.clone()));
        // Two independent products: side by side where the pool has a second thread, since
        // a transposed operand halves what one split product gains from it (issue 29: a
        // 256³ ∂x or ∂w 263-284 µs split, 370 µs on one thread; both at once ~370 µs)
        let (dx, dw) = if rayon::current_num_threads() > 1 {
            rayon::join(dx, dw)
        } else {
            (dx(), dw())
        };
        if let (Some(node), Some(dx)) = (node_x, dx) {
            grads.register::<B>(node.id, dx);
        }
        if let (Some(node), Some(dw)) = (node_w, dw) {
            grads.register::<B>(node.id, dw);
        }
        if let Some(node) = node_b {
            let dims = dz.shape().num_dims();
            let rows = dz.shape()[dims - 2];
            // what burn's broadcast add does for a bias broadcast over the rows
            let db = if rows > 1 {
                B::float_sum_dim(dz, dims - 2)
            } else {
                dz
            };
            grads.register::<B>(node.id, db);
        }
    }
}

/// Autodiff's float tensor (a signature on one line, as Flex's).
type Ad<B, C> = FloatTensor<Autodiff<B, C>>;

impl<B: Backend + FusedLinearBackend, C: CheckpointStrategy> FusedLinearBackend for Autodiff<B, C> {
    fn fused_linear(x: Ad<B, C>, w: Ad<B, C>, b: Ad<B, C>, relu: bool) -> Ad<B, C> {
        let (x_tracked, w_tracked) = (x.is_tracked(), w.is_tracked());
        let inner = |x: Ad<B, C>, w: Ad<B, C>, b: Ad<B, C>| {
            B::fused_linear(
                x.into_primitive(),
                w.into_primitive(),
                b.into_primitive(),
                relu,
            )
        };
        match FusedLinearBackward
            .prepare::<C>([x.node(), w.node(), b.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(mut prep) => {
                // x is needed only for ∂w and w only for ∂x, as burn's linear keeps them
                let x_state = w_tracked.then(|| prep.checkpoint(&x));
                let w_state = x_tracked.then(|| prep.checkpoint(&w));
                let y = inner(x, w, b);
                let kept = relu.then(|| y.clone());
                prep.finish((x_state, w_state, kept), y)
            }
            OpsKind::UnTracked(prep) => prep.finish(inner(x, w, b)),
        }
    }
}

/// `relu(x·w + b)` (`relu`) or `x·w + b` through the fused op.
///
/// # Shapes
/// - `x [.., rows, k]`, `w [.., k, n]`, `b [.., 1, n]` -> `[.., rows, n]`, the leading
///   dimension (if any) the same in all three
///
/// # Panics
/// On any other shapes.
pub fn linear<const D: usize>(x: Tensor<D>, w: Tensor<D>, b: Tensor<D>, relu: bool) -> Tensor<D> {
    use burn::backend::Dispatch;
    let (xd, wd, bd) = (x.dims(), w.dims(), b.dims());
    assert!(
        (D == 2 || D == 3)
            && xd[D - 1] == wd[D - 2]
            && bd[D - 2] == 1
            && bd[D - 1] == wd[D - 1]
            && (D == 2 || (xd[0] == wd[0] && bd[0] == wd[0])),
        "fused linear: x {xd:?}, w {wd:?}, b {bd:?} (expected [.., rows, k], [.., k, n], [.., 1, n])"
    );
    let y = <Dispatch as FusedLinearBackend>::fused_linear(
        x.into_dispatch(),
        w.into_dispatch(),
        b.into_dispatch(),
        relu,
    );
    Tensor::from_dispatch(y)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, Rng, SeedableRng};

    /// `len` draws from U(-1, 1).
    fn uniform(rng: &mut StdRng, len: usize) -> Vec<f32> {
        (0..len).map(|_| rng.random_range(-1.0..1.0)).collect()
    }

    fn random<const D: usize>(rng: &mut StdRng, dims: [usize; D], device: &Device) -> Tensor<D> {
        let v = uniform(rng, dims.iter().product());
        Tensor::<1>::from_floats(v.as_slice(), device).reshape(dims)
    }

    fn bits<const D: usize>(t: Tensor<D>) -> Vec<u32> {
        let v = t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap();
        v.iter().map(|x| x.to_bits()).collect()
    }

    /// Values and the three gradients of `Σ r ⊙ layer(x)` through the fused op and through
    /// burn's own `relu(x.matmul(w) + b)`, bit for bit, on 2-D and ensemble shapes, with and
    /// without ReLU, on Flex (fused) and NdArray (composed), untracked and tracked; weights and
    /// inputs drawn from U(-1, 1), so about half the pre-activations are negative and the mask
    /// matters, and (2-D) one input row zero, so that output row is the bias alone.
    #[test]
    fn fused_layer_equals_the_unfused_graph_to_the_bit() {
        let mut rng = StdRng::seed_from_u64(7);
        for base in [Device::flex(), Device::ndarray()] {
            for (lead, rows, k, n) in [(0, 5, 3, 4), (0, 256, 10, 64), (3, 7, 6, 5), (2, 1, 4, 3)] {
                for relu in [false, true] {
                    let d = base.clone().autodiff();
                    let three = lead > 0;
                    let what = format!("{base:?} lead {lead} ({rows}, {k}, {n}) relu {relu}");
                    if three {
                        compare(
                            random(&mut rng, [lead, rows, k], &d),
                            random(&mut rng, [lead, k, n], &d),
                            random(&mut rng, [lead, 1, n], &d),
                            random(&mut rng, [lead, rows, n], &d),
                            relu,
                            &what,
                        );
                    } else {
                        let x = random(&mut rng, [rows, k], &d)
                            .slice_assign([0..1, 0..k], Tensor::zeros([1, k], &d));
                        compare(
                            x,
                            random(&mut rng, [k, n], &d),
                            random(&mut rng, [1, n], &d),
                            random(&mut rng, [rows, n], &d),
                            relu,
                            &what,
                        );
                    }
                }
            }
        }
    }

    fn compare<const D: usize>(
        x: Tensor<D>,
        w: Tensor<D>,
        b: Tensor<D>,
        r: Tensor<D>,
        relu: bool,
        what: &str,
    ) {
        let layer = |fused_op: bool, x: Tensor<D>, w: Tensor<D>, b: Tensor<D>| match fused_op {
            true => linear(x, w, b, relu),
            false if relu => burn::tensor::activation::relu(x.matmul(w) + b),
            false => x.matmul(w) + b,
        };
        let run = |fused_op: bool| {
            let (xg, wg, bg) = (
                x.clone().require_grad(),
                w.clone().require_grad(),
                b.clone().require_grad(),
            );
            let y = layer(fused_op, xg.clone(), wg.clone(), bg.clone());
            let untracked = layer(fused_op, x.clone(), w.clone(), b.clone());
            let g = (y.clone() * r.clone()).sum().backward();
            [
                bits(y),
                bits(untracked),
                bits(xg.grad(&g).unwrap()),
                bits(wg.grad(&g).unwrap()),
                bits(bg.grad(&g).unwrap()),
            ]
        };
        let (fused_out, graph) = (run(true), run(false));
        for (i, name) in ["y", "y untracked", "dx", "dw", "db"].iter().enumerate() {
            assert_eq!(fused_out[i], graph[i], "{what}: {name} differs");
        }
    }

    /// The backward against central differences of `Σ r ⊙ relu(x·w + b)` in every entry of
    /// `x`, `w` and `b` (pre-activations kept away from the kink): catches a wrong product or
    /// transpose that the bit-for-bit test would share with a wrong reference.
    #[test]
    fn fused_gradients_match_finite_differences() {
        let mut rng = StdRng::seed_from_u64(11);
        let d = Device::flex().autodiff();
        let (rows, k, n) = (4, 3, 5);
        let mut draw = |len: usize| uniform(&mut rng, len);
        let pre = |x: &[f32], w: &[f32], b: &[f32], i: usize, j: usize| -> f64 {
            b[j] as f64
                + (0..k)
                    .map(|l| x[i * k + l] as f64 * w[l * n + j] as f64)
                    .sum::<f64>()
        };
        // redraw until no pre-activation lies within 0.05 of the kink (h = 1e-3 below)
        let (xv, wv, bv) = loop {
            let (x, w, b) = (draw(rows * k), draw(k * n), draw(n));
            let near = (0..rows * n).any(|e| pre(&x, &w, &b, e / n, e % n).abs() < 0.05);
            if !near {
                break (x, w, b);
            }
        };
        let rv = draw(rows * n);
        let loss64 = |x: &[f32], w: &[f32], b: &[f32]| -> f64 {
            (0..rows * n)
                .map(|e| rv[e] as f64 * pre(x, w, b, e / n, e % n).max(0.0))
                .sum()
        };
        let mk = |v: &[f32], dims: [usize; 2]| {
            Tensor::<1>::from_floats(v, &d).reshape(dims).require_grad()
        };
        let (x, w, b) = (mk(&xv, [rows, k]), mk(&wv, [k, n]), mk(&bv, [1, n]));
        let r = Tensor::<1>::from_floats(rv.as_slice(), &d).reshape([rows, n]);
        let g = (linear(x.clone(), w.clone(), b.clone(), true) * r)
            .sum()
            .backward();
        let h = 1e-3f32;
        for (name, t, v) in [("x", &x, &xv), ("w", &w, &wv), ("b", &b, &bv)] {
            let grad = t.grad(&g).unwrap().into_data().try_to_vec::<f32>().unwrap();
            for i in 0..v.len() {
                let (mut p, mut q) = (v.clone(), v.clone());
                p[i] += h;
                q[i] -= h;
                let f = |u: &Vec<f32>| match name {
                    "x" => loss64(u, &wv, &bv),
                    "w" => loss64(&xv, u, &bv),
                    _ => loss64(&xv, &wv, u),
                };
                let fd = (f(&p) - f(&q)) / (2.0 * h as f64);
                assert!(
                    (fd - grad[i] as f64).abs() < 1e-3,
                    "∂{name}[{i}]: finite differences {fd}, backward {}",
                    grad[i]
                );
            }
        }
    }

    /// Shapes the op does not take are refused with the shapes named.
    #[test]
    #[should_panic(expected = "fused linear: x [2, 3], w [4, 5]")]
    fn mismatched_shapes_are_refused() {
        let d = Device::flex();
        let _ = linear(
            Tensor::<2>::zeros([2, 3], &d),
            Tensor::zeros([4, 5], &d),
            Tensor::zeros([1, 5], &d),
            true,
        );
    }
}
