//! Cost derivatives for the derivative-based planners.
//!
//! The gradient of `Σ_t Σ_i w_i·norm_i(r_t,i)` with respect to every residual of the horizon
//! comes from **burn autodiff**, in one backward pass over a `[H, dim_r]` tensor. burn 0.22
//! differentiates to first order only, so the Gauss-Newton Hessian is assembled from
//! first-order pieces: `J_rᵀ·H_n·J_r`, with each norm's small per-block Hessian `H_n` in
//! **closed form** (`nL2_α`: `w(I/s − x xᵀ/s³)`, `s = √(xᵀx + α²)`; quadratic: `w I`). The
//! chain rule to the state and control goes through the task's residual Jacobians (MuJoCo
//! site Jacobians for the tracking task).
use burn::prelude::*;
use envs::tasks::{Norm, Term};
use nalgebra::{DMatrix, DVector};

use crate::tensors::{matrix, to_vec};

/// Consecutive terms with the same dimension and norm kind, evaluated as one tensor block.
#[derive(Clone, Debug)]
struct Group {
    offset: usize,
    dim: usize,
    count: usize,
    quadratic: bool,
    weights: Vec<f32>,
    alphas: Vec<f32>,
}

fn groups(terms: &[Term]) -> Vec<Group> {
    let mut out: Vec<Group> = Vec::new();
    let mut off = 0;
    for t in terms {
        let (quadratic, alpha) = match t.norm {
            Norm::Quadratic => (true, 0.0),
            Norm::SmoothL2 { alpha } => (false, alpha as f32),
        };
        match out.last_mut() {
            Some(g)
                if g.dim == t.dim
                    && g.quadratic == quadratic
                    && g.offset + g.dim * g.count == off =>
            {
                g.count += 1;
                g.weights.push(t.weight as f32);
                g.alphas.push(alpha);
            }
            _ => out.push(Group {
                offset: off,
                dim: t.dim,
                count: 1,
                quadratic,
                weights: vec![t.weight as f32],
                alphas: vec![alpha],
            }),
        }
        off += t.dim;
    }
    out.retain(|g| g.dim > 0);
    out
}

/// Total cost of a horizon of residuals as a burn scalar (differentiable in `r`).
///
/// # Shapes
/// - `r`: `[horizon, dim_r]` -> `[1]`
pub fn total_cost(terms: &[Term], r: Tensor<2>) -> Tensor<1> {
    let [h, nr] = r.dims();
    let device = r.device();
    let mut total: Option<Tensor<1>> = None;
    for g in groups(terms) {
        assert!(
            g.offset + g.dim * g.count <= nr,
            "residual has {nr} columns, terms need more"
        );
        let x = r
            .clone()
            .slice([0..h, g.offset..g.offset + g.dim * g.count])
            .reshape([h, g.count, g.dim]);
        let sq = x.square().sum_dim(2).reshape([h, g.count]);
        let w = Tensor::<1>::from_floats(g.weights.as_slice(), &device).reshape([1, g.count]);
        let c = if g.quadratic {
            sq.mul_scalar(0.5) * w
        } else {
            let a = Tensor::<1>::from_floats(g.alphas.as_slice(), &device).reshape([1, g.count]);
            ((sq + a.clone().square()).sqrt() - a) * w
        };
        let s = c.sum();
        total = Some(match total {
            Some(t) => t + s,
            None => s,
        });
    }
    total.unwrap_or_else(|| Tensor::<1>::zeros([1], &device))
}

/// `∂cost/∂r` for every knot by burn autodiff: `residuals` is `horizon` rows of `dim_r`.
/// `device` must have autodiff enabled.
pub fn residual_gradients(
    terms: &[Term],
    residuals: &[Vec<f64>],
    device: &Device,
) -> Vec<Vec<f64>> {
    let h = residuals.len();
    let nr = residuals.first().map_or(0, |r| r.len());
    let flat: Vec<f32> = residuals
        .iter()
        .flat_map(|r| r.iter().map(|v| *v as f32))
        .collect();
    let r = matrix(flat, h, nr, device).require_grad();
    let grads = total_cost(terms, r.clone()).backward();
    let g = to_vec(r.grad(&grads).expect("r requires grad"));
    g.chunks(nr)
        .map(|c| c.iter().map(|v| *v as f64).collect())
        .collect()
}

/// Closed-form Hessian of one weighted norm block at `x`.
pub fn norm_hessian(norm: Norm, weight: f64, x: &[f64]) -> DMatrix<f64> {
    let n = x.len();
    match norm {
        Norm::Quadratic => DMatrix::identity(n, n) * weight,
        Norm::SmoothL2 { alpha } => {
            let s = (x.iter().map(|v| v * v).sum::<f64>() + alpha * alpha).sqrt();
            let xv = DVector::from_column_slice(x);
            (DMatrix::identity(n, n) / s - &xv * xv.transpose() / (s * s * s)) * weight
        }
    }
}

/// Quadratic model of the cost at one knot, in the planner's tangent-space state.
#[derive(Clone, Debug)]
pub struct KnotCost {
    /// `∂c/∂x` (`nx`).
    pub lx: DVector<f64>,
    /// `∂c/∂u` (`nu`).
    pub lu: DVector<f64>,
    /// `∂²c/∂x²` (Gauss-Newton, `nx × nx`).
    pub lxx: DMatrix<f64>,
    /// `∂²c/∂u²` (`nu × nu`).
    pub luu: DMatrix<f64>,
    /// `∂²c/∂u∂x` (`nu × nx`).
    pub lux: DMatrix<f64>,
}

/// Chains the residual gradient `g` and the blocks' Hessians through the residual Jacobians
/// `jx` (`dim_r × nx`) and `ju` (`dim_r × nu`), both row-major. Only the columns a block
/// touches are multiplied (site blocks touch `dq`, the control block `u`, ...).
pub fn knot_cost(
    terms: &[Term],
    r: &[f64],
    g: &[f64],
    jx: &[f64],
    ju: &[f64],
    nx: usize,
    nu: usize,
) -> KnotCost {
    let nr = r.len();
    let jxm = DMatrix::from_row_slice(nr, nx, jx);
    let jum = DMatrix::from_row_slice(nr, nu, ju);
    let gv = DVector::from_column_slice(g);
    let lx = jxm.transpose() * &gv;
    let lu = jum.transpose() * &gv;
    let (mut lxx, mut luu, mut lux) = (
        DMatrix::zeros(nx, nx),
        DMatrix::zeros(nu, nu),
        DMatrix::zeros(nu, nx),
    );
    let mut off = 0;
    for t in terms {
        let rows = off..off + t.dim;
        off += t.dim;
        if t.dim == 0 || t.weight == 0.0 {
            continue;
        }
        let h = norm_hessian(t.norm, t.weight, &r[rows.clone()]);
        let cx: Vec<usize> = (0..nx)
            .filter(|&c| rows.clone().any(|i| jxm[(i, c)] != 0.0))
            .collect();
        let cu: Vec<usize> = (0..nu)
            .filter(|&c| rows.clone().any(|i| jum[(i, c)] != 0.0))
            .collect();
        let jxb = DMatrix::from_fn(t.dim, cx.len(), |i, j| jxm[(rows.start + i, cx[j])]);
        let jub = DMatrix::from_fn(t.dim, cu.len(), |i, j| jum[(rows.start + i, cu[j])]);
        let hjx = &h * &jxb;
        let hju = &h * &jub;
        let bxx = jxb.transpose() * &hjx;
        let buu = jub.transpose() * &hju;
        let bux = jub.transpose() * &hjx;
        for (a, &i) in cx.iter().enumerate() {
            for (b, &j) in cx.iter().enumerate() {
                lxx[(i, j)] += bxx[(a, b)];
            }
        }
        for (a, &i) in cu.iter().enumerate() {
            for (b, &j) in cu.iter().enumerate() {
                luu[(i, j)] += buu[(a, b)];
            }
            for (b, &j) in cx.iter().enumerate() {
                lux[(i, j)] += bux[(a, b)];
            }
        }
    }
    KnotCost {
        lx,
        lu,
        lxx,
        luu,
        lux,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn terms() -> Vec<Term> {
        vec![
            Term {
                name: "a".into(),
                dim: 3,
                weight: 2.0,
                norm: Norm::SmoothL2 { alpha: 0.1 },
            },
            Term {
                name: "b".into(),
                dim: 3,
                weight: 0.5,
                norm: Norm::SmoothL2 { alpha: 0.3 },
            },
            Term {
                name: "u".into(),
                dim: 2,
                weight: 0.1,
                norm: Norm::Quadratic,
            },
        ]
    }

    fn cost(terms: &[Term], r: &[f64]) -> f64 {
        let mut off = 0;
        terms
            .iter()
            .map(|t| {
                off += t.dim;
                t.weight * t.norm.eval(&r[off - t.dim..off])
            })
            .sum()
    }

    #[test]
    fn grouping_merges_equal_blocks_only() {
        let g = groups(&terms());
        assert_eq!(g.len(), 2);
        assert_eq!((g[0].count, g[0].dim, g[1].count), (2, 3, 1));
    }

    /// The burn gradient and the closed-form Hessian match central finite differences of the cost.
    #[test]
    fn autodiff_gradient_and_hessian_match_finite_differences() {
        let device = crate::Backend::Flex.autodiff();
        let t = terms();
        let r = vec![
            vec![0.05, -0.2, 0.3, 1.0, -0.5, 0.02, 0.4, -0.7],
            vec![0.0, 0.01, -0.02, 0.0, 0.0, 0.0, 1.0, 2.0],
        ];
        let total = crate::tensors::scalar(total_cost(
            &t,
            matrix(
                r.iter().flatten().map(|v| *v as f32).collect(),
                2,
                8,
                &device,
            ),
        ));
        assert!((total - (cost(&t, &r[0]) + cost(&t, &r[1]))).abs() < 1e-5);
        let g = residual_gradients(&t, &r, &device);
        let h = 1e-5;
        for k in 0..2 {
            for i in 0..8 {
                let (mut p, mut m) = (r[k].clone(), r[k].clone());
                p[i] += h;
                m[i] -= h;
                let fd = (cost(&t, &p) - cost(&t, &m)) / (2.0 * h);
                assert!(
                    (fd - g[k][i]).abs() < 2e-4 * (1.0 + fd.abs()),
                    "knot {k} entry {i}: fd {fd} vs autodiff {}",
                    g[k][i]
                );
            }
        }
        // Hessian of each block against finite differences of the analytic gradient w x / s
        let x = [0.05, -0.2, 0.3];
        let hm = norm_hessian(Norm::SmoothL2 { alpha: 0.1 }, 2.0, &x);
        let grad = |x: &[f64]| -> Vec<f64> {
            let s = (x.iter().map(|v| v * v).sum::<f64>() + 0.01).sqrt();
            x.iter().map(|v| 2.0 * v / s).collect()
        };
        for j in 0..3 {
            let (mut p, mut m) = (x.to_vec(), x.to_vec());
            p[j] += h;
            m[j] -= h;
            let (gp, gm) = (grad(&p), grad(&m));
            for i in 0..3 {
                let fd = (gp[i] - gm[i]) / (2.0 * h);
                assert!(
                    (fd - hm[(i, j)]).abs() < 1e-5,
                    "H[{i},{j}]: fd {fd} vs {}",
                    hm[(i, j)]
                );
            }
        }
    }

    /// Chaining through linear residual Jacobians reproduces the exact derivatives of
    /// c(x, u) = Σ norm(Jx x + Ju u) (Gauss-Newton is exact for the gradient).
    #[test]
    fn knot_cost_chains_through_the_jacobians() {
        let t = terms();
        let (nx, nu) = (4, 2);
        let jx: Vec<f64> = (0..8 * nx)
            .map(|i| ((i * 7 % 11) as f64 - 5.0) / 10.0)
            .collect();
        let ju: Vec<f64> = (0..8 * nu)
            .map(|i| ((i * 3 % 5) as f64 - 2.0) / 4.0)
            .collect();
        let res = |x: &[f64], u: &[f64]| -> Vec<f64> {
            (0..8)
                .map(|i| {
                    (0..nx).map(|c| jx[i * nx + c] * x[c]).sum::<f64>()
                        + (0..nu).map(|c| ju[i * nu + c] * u[c]).sum::<f64>()
                })
                .collect()
        };
        let (x0, u0) = (vec![0.1, -0.3, 0.2, 0.05], vec![0.4, -0.1]);
        let r = res(&x0, &u0);
        let g = residual_gradients(&t, &[r.clone()], &crate::Backend::Flex.autodiff()).remove(0);
        let kc = knot_cost(&t, &r, &g, &jx, &ju, nx, nu);
        // central differences of the cost along each coordinate of `at`
        let h = 1e-5;
        let fd = |at: &[f64], f: &dyn Fn(&[f64]) -> f64| -> Vec<f64> {
            (0..at.len())
                .map(|i| {
                    let (mut p, mut m) = (at.to_vec(), at.to_vec());
                    p[i] += h;
                    m[i] -= h;
                    (f(&p) - f(&m)) / (2.0 * h)
                })
                .collect()
        };
        let lx = fd(&x0, &|x| cost(&t, &res(x, &u0)));
        let lu = fd(&u0, &|u| cost(&t, &res(&x0, u)));
        for (name, fd, analytic) in [("lx", lx, &kc.lx), ("lu", lu, &kc.lu)] {
            for (i, (f, a)) in fd.iter().zip(analytic.iter()).enumerate() {
                assert!((f - a).abs() < 1e-3, "{name}[{i}]: fd {f} vs {a}");
            }
        }
        // the residual map is linear, so the Gauss-Newton Hessian is the exact Hessian
        let e = 1e-4;
        for i in 0..nx {
            for j in 0..nx {
                let f = |di: f64, dj: f64| {
                    let mut x = x0.clone();
                    x[i] += di;
                    x[j] += dj;
                    cost(&t, &res(&x, &u0))
                };
                let fd = (f(e, e) - f(e, -e) - f(-e, e) + f(-e, -e)) / (4.0 * e * e);
                assert!(
                    (fd - kc.lxx[(i, j)]).abs() < 1e-2 * (1.0 + fd.abs()),
                    "lxx[{i},{j}]: fd {fd} vs {}",
                    kc.lxx[(i, j)]
                );
            }
        }
    }
}
