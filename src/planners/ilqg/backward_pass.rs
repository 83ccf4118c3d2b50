//! The iLQR backward pass: a Riccati recursion on the quadratic cost model and the linearised
//! dynamics, with Levenberg-Marquardt regularisation of `Q_uu` (Tassa et al. 2012, eq. 5.2's
//! `k*` and `K*`).
use nalgebra::{DMatrix, DVector};

use super::boxqp::box_qp;
use super::settings::Regularization;
use crate::planners::cost::KnotCost;

/// Feedforward `k_t` and feedback `K_t` of every knot but the last, and the expected cost
/// change `ΔV(α) = α·dv[0] + α²·dv[1]`.
#[derive(Clone, Debug, Default)]
pub struct Gains {
    /// `k_t` // (horizon - 1, nu)
    pub k: Vec<DVector<f64>>,
    /// `K_t` // (horizon - 1, nu × nx)
    pub big_k: Vec<DMatrix<f64>>,
    /// Expected improvement terms.
    pub dv: [f64; 2],
}

/// Where a model's actuators are first-order filters ([`envs::Sim::control_jacobian`]), the
/// rows of the activations in A and B are known and sparse: activation `j` (state row
/// `rows[j].0`) moves only by itself, `act' = (1 − g_j)·act + g_j·ctrl_j`. The backward pass
/// then multiplies with the dense rows of A only (`0 .. dense`) and handles the rest as
/// diagonal scalings, which leaves every product the same up to rounding.
#[derive(Clone, Copy, Debug)]
pub struct FilterRows<'a> {
    /// The rows of A above the activations (2·nv): dense.
    pub dense: usize,
    /// Per control `j`: the state row of its activation and the gain `g_j`.
    pub rows: &'a [(usize, f64)],
}

/// Control limits for the box QP of the control step: `k_t` keeps `ū_t + k_t` inside
/// `range`, and `K_t` acts only on the controls left free.
#[derive(Clone, Copy, Debug)]
pub struct Limits<'a> {
    /// The nominal controls `ū_t` // (horizon, nu)
    pub nominal: &'a [Vec<f64>],
    /// `[lo, hi]` per control.
    pub range: &'a [[f64; 2]],
}

/// Runs the recursion with regularisation `mu` of kind `reg` (Tassa et al. 2012, eq. 10:
/// `Q̃_uu = Q_uu + μBᵀB`, `Q̃_ux = Q_ux + μBᵀA` for [`Regularization::StateControl`];
/// `Q̃_uu = Q_uu + μI` for [`Regularization::Control`]; `k`, `K` from the regularised terms,
/// the value update from the plain ones). `a[t]`, `b[t]` are the
/// dynamics Jacobians of knot `t < H-1`; `costs[t]` the cost model of every knot. With
/// `filter`, B and A's activation rows are read from it instead (A's rows below
/// `filter.dense` and `b` are not used). With `limits`, the control step is the box QP of
/// Tassa et al. 2014 ([`box_qp`]); without, the unconstrained Newton step.
/// Returns `None` when some `Q̃_uu` is not positive definite (raise `μ` and retry).
#[allow(clippy::too_many_arguments)]
pub fn backward_pass(
    a: &[DMatrix<f64>],
    b: &[DMatrix<f64>],
    costs: &[KnotCost],
    mu: f64,
    reg: Regularization,
    filter: Option<FilterRows>,
    limits: Option<Limits>,
) -> Option<Gains> {
    let h = costs.len();
    assert!(
        h >= 2 && a.len() >= h - 1 && (filter.is_some() || b.len() >= h - 1),
        "backward_pass: horizon {h}, {} A, {} B",
        a.len(),
        b.len()
    );
    let nu = costs[0].lu.len();
    let mut vx = costs[h - 1].lx.clone();
    let mut vxx = costs[h - 1].lxx.clone();
    let mut gains = Gains {
        k: vec![DVector::zeros(nu); h - 1],
        big_k: vec![DMatrix::zeros(0, 0); h - 1],
        dv: [0.0; 2],
    };
    for t in (0..h - 1).rev() {
        let (qx, qu, qxx, qux, quu) = match filter {
            None => q_dense(&a[t], &b[t], &costs[t], &vx, &vxx),
            Some(f) => q_filter(&a[t], f, &costs[t], &vx, &vxx),
        };
        let (quu_reg, qux_reg) = match (reg, filter) {
            (Regularization::Control, _) => {
                (&quu + DMatrix::<f64>::identity(nu, nu) * mu, qux.clone())
            }
            (Regularization::StateControl, None) => {
                let bt_t = b[t].transpose();
                (&quu + &bt_t * &b[t] * mu, &qux + &bt_t * &a[t] * mu)
            }
            (Regularization::StateControl, Some(f)) => {
                // BᵀB = diag(g²); BᵀA has g_j(1 − g_j) at (j, row_j) only
                let (mut quu_reg, mut qux_reg) = (quu.clone(), qux.clone());
                for (j, &(r, g)) in f.rows.iter().enumerate() {
                    quu_reg[(j, j)] += mu * g * g;
                    qux_reg[(j, r)] += mu * g * (1.0 - g);
                }
                (quu_reg, qux_reg)
            }
        };
        let (k, big_k) = match limits {
            None => {
                let chol = quu_reg.cholesky()?;
                (-chol.solve(&qu), -chol.solve(&qux_reg))
            }
            Some(l) => control_step_in_box(&quu_reg, &qu, &qux_reg, &l.nominal[t], l.range)?,
        };
        gains.dv[0] += k.dot(&qu);
        gains.dv[1] += 0.5 * k.dot(&(&quu * &k));
        // V_x = Q_x + Kᵀ(Q_uu k + Q_u) + Q_uxᵀ k;  V_xx = Q_xx + Kᵀ(Q_uu K + Q_ux) + Q_uxᵀ K
        let (big_k_t, qux_t) = (big_k.transpose(), qux.transpose());
        vx = &qx + &big_k_t * (&quu * &k + &qu) + &qux_t * &k;
        vxx = &qxx + &big_k_t * (&quu * &big_k + &qux) + &qux_t * &big_k;
        vxx = (&vxx + vxx.transpose()) * 0.5;
        gains.k[t] = k;
        gains.big_k[t] = big_k;
    }
    Some(gains)
}

/// `k` by the box QP (eq. 9 of Tassa et al. 2014) and `K` on its free set: the rows of the
/// clamped controls are zero, since a perturbation cannot move a control held at a bound.
fn control_step_in_box(
    quu: &DMatrix<f64>,
    qu: &DVector<f64>,
    qux: &DMatrix<f64>,
    nominal: &[f64],
    range: &[[f64; 2]],
) -> Option<(DVector<f64>, DMatrix<f64>)> {
    let nu = qu.len();
    let lower = DVector::from_fn(nu, |i, _| range[i][0] - nominal[i]);
    let upper = DVector::from_fn(nu, |i, _| range[i][1] - nominal[i]);
    let r = box_qp(quu, qu, &lower, &upper, &DVector::zeros(nu))?;
    let mut big_k = DMatrix::zeros(nu, qux.ncols());
    if let Some(chol) = &r.free_chol {
        let free: Vec<usize> = (0..nu).filter(|&i| !r.clamped[i]).collect();
        let rhs = DMatrix::from_fn(free.len(), qux.ncols(), |i, j| qux[(free[i], j)]);
        let kf = -chol.solve(&rhs);
        for (a, &i) in free.iter().enumerate() {
            big_k.row_mut(i).copy_from(&kf.row(a));
        }
    }
    Some((r.x, big_k))
}

/// `(Q_x, Q_u, Q_xx, Q_ux, Q_uu)` of one knot.
type QTerms = (
    DVector<f64>,
    DVector<f64>,
    DMatrix<f64>,
    DMatrix<f64>,
    DMatrix<f64>,
);

/// The Q terms with dense A and B.
fn q_dense(
    at: &DMatrix<f64>,
    bt: &DMatrix<f64>,
    c: &KnotCost,
    vx: &DVector<f64>,
    vxx: &DMatrix<f64>,
) -> QTerms {
    // explicit transposes: nalgebra sends `DMatrix * DMatrix` to matrixmultiply's GEMM
    // (AVX2/FMA chosen at run time) but `tr_mul` to per-column dot products
    let (at_t, bt_t) = (at.transpose(), bt.transpose());
    let vxx_a = vxx * at;
    let vxx_b = vxx * bt;
    (
        &c.lx + &at_t * vx,
        &c.lu + &bt_t * vx,
        &c.lxx + &at_t * &vxx_a,
        &c.lux + &bt_t * &vxx_a,
        &c.luu + &bt_t * &vxx_b,
    )
}

/// The Q terms with A's activation rows and B known diagonal ([`FilterRows`]).
fn q_filter(
    at: &DMatrix<f64>,
    f: FilterRows,
    c: &KnotCost,
    vx: &DVector<f64>,
    vxx: &DMatrix<f64>,
) -> QTerms {
    let (n, nx, nu) = (f.dense, at.ncols(), f.rows.len());
    let top = at.rows(0, n);
    // V_xx·A: the dense rows through GEMM, then each activation column's own (1 − g) term
    let mut vxx_a = vxx.columns(0, n) * top;
    for &(r, g) in f.rows {
        vxx_a.column_mut(r).axpy(1.0 - g, &vxx.column(r), 1.0);
    }
    let top_t = top.transpose();
    let mut qx = &c.lx + &top_t * vx.rows(0, n);
    let mut qxx = &c.lxx + &top_t * vxx_a.rows(0, n);
    for &(r, g) in f.rows {
        qx[r] += (1.0 - g) * vx[r];
        add_row(&mut qxx, r, 1.0 - g, &vxx_a, r);
    }
    // B = g_j at (row_j, j): Q_u, Q_ux, Q_uu are gathered rows of V_x, V_xx·A, V_xx
    let mut qu = c.lu.clone();
    let mut qux = c.lux.clone();
    let mut quu = c.luu.clone();
    for (i, &(ri, gi)) in f.rows.iter().enumerate() {
        qu[i] += gi * vx[ri];
        add_row(&mut qux, i, gi, &vxx_a, ri);
        for (j, &(rj, gj)) in f.rows.iter().enumerate() {
            quu[(i, j)] += gi * gj * vxx[(ri, rj)];
        }
    }
    debug_assert_eq!((qux.nrows(), qux.ncols(), quu.nrows()), (nu, nx, nu));
    (qx, qu, qxx, qux, quu)
}

/// `dst[i, :] += s · src[j, :]`.
fn add_row(dst: &mut DMatrix<f64>, i: usize, s: f64, src: &DMatrix<f64>, j: usize) {
    for c in 0..dst.ncols() {
        dst[(i, c)] += s * src[(j, c)];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// On a linear-quadratic problem (double integrator), one backward pass from any nominal
    /// gives the LQR gains of the discrete Riccati recursion, computed here independently.
    #[test]
    fn recovers_lqr_gains_on_a_double_integrator() {
        let dt = 0.1;
        let a = DMatrix::from_row_slice(2, 2, &[1.0, dt, 0.0, 1.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.5 * dt * dt, dt]);
        let q = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 0.1]);
        let r = DMatrix::from_row_slice(1, 1, &[0.01]);
        let qf = DMatrix::from_row_slice(2, 2, &[10.0, 0.0, 0.0, 1.0]);
        let h = 30;
        // nominal: x = 0, u = 0, so the cost gradients vanish and k must be 0
        let mut costs: Vec<KnotCost> = (0..h)
            .map(|_| KnotCost {
                lx: DVector::zeros(2),
                lu: DVector::zeros(1),
                lxx: q.clone(),
                luu: r.clone(),
                lux: DMatrix::zeros(1, 2),
            })
            .collect();
        costs[h - 1].lxx = qf.clone();
        let gains = backward_pass(
            &vec![a.clone(); h - 1],
            &vec![b.clone(); h - 1],
            &costs,
            0.0,
            Regularization::Control,
            None,
            None,
        )
        .unwrap();
        // independent textbook recursion: P_T = Qf; K_t = -(R + BᵀPB)⁻¹ BᵀPA; P = Q + AᵀPA + AᵀPB K
        let mut p = qf.clone();
        for t in (0..h - 1).rev() {
            let s = &r + b.transpose() * &p * &b;
            let kk = -s.clone().try_inverse().unwrap() * b.transpose() * &p * &a;
            p = &q + a.transpose() * &p * &a + a.transpose() * &p * &b * &kk;
            assert!(
                (&gains.big_k[t] - &kk).abs().max() < 1e-9,
                "t = {t}: {} vs {}",
                gains.big_k[t],
                kk
            );
            assert!(gains.k[t].norm() < 1e-12);
        }
        // the steady-state gain stabilises the system
        let closed = &a + &b * &gains.big_k[0];
        let eig = closed.complex_eigenvalues();
        assert!(
            eig.iter().all(|e| e.norm() < 1.0),
            "closed loop eigenvalues {eig}"
        );
    }

    /// The structured recursion of filter actuators gives the dense one's gains: a random
    /// problem with nv = 3, three filter actuators whose activations sit at rows 6..9.
    #[test]
    fn filter_rows_give_the_dense_gains() {
        use rand::{rngs::StdRng, Rng, SeedableRng};
        let mut rng = StdRng::seed_from_u64(5);
        let (n, nu) = (6, 3);
        let nx = n + nu;
        let mut r = |rows, cols| DMatrix::from_fn(rows, cols, |_, _| rng.random_range(-1.0..1.0));
        let rows: Vec<(usize, f64)> = (0..nu).map(|j| (n + j, 0.3 + 0.1 * j as f64)).collect();
        let h = 6;
        let mut a = Vec::new();
        let mut b = Vec::new();
        for _ in 0..h - 1 {
            let mut at = r(nx, nx);
            let mut bt = DMatrix::zeros(nx, nu);
            for (j, &(row, g)) in rows.iter().enumerate() {
                at.row_mut(row).fill(0.0);
                at[(row, row)] = 1.0 - g;
                bt[(row, j)] = g;
            }
            a.push(at);
            b.push(bt);
        }
        let costs: Vec<KnotCost> = (0..h)
            .map(|_| {
                let m = r(nx + nu, nx + nu);
                let hess = &m * m.transpose() + DMatrix::identity(nx + nu, nx + nu);
                KnotCost {
                    lx: DVector::from_fn(nx, |i, _| hess[(i, 0)]),
                    lu: DVector::from_fn(nu, |i, _| hess[(nx + i, 1)]),
                    lxx: hess.view((0, 0), (nx, nx)).into_owned(),
                    luu: hess.view((nx, nx), (nu, nu)).into_owned(),
                    lux: hess.view((nx, 0), (nu, nx)).into_owned(),
                }
            })
            .collect();
        for reg in [Regularization::Control, Regularization::StateControl] {
            let dense = backward_pass(&a, &b, &costs, 0.1, reg, None, None).unwrap();
            let filter = FilterRows {
                dense: n,
                rows: &rows,
            };
            // B and A's activation rows must not be read: pass garbage there
            let mut a_bent = a.clone();
            for at in &mut a_bent {
                for &(row, _) in &rows {
                    at.row_mut(row).fill(f64::NAN);
                }
            }
            let structured =
                backward_pass(&a_bent, &[], &costs, 0.1, reg, Some(filter), None).unwrap();
            for t in 0..h - 1 {
                assert!((&dense.k[t] - &structured.k[t]).amax() < 1e-10, "k at {t}");
                assert!(
                    (&dense.big_k[t] - &structured.big_k[t]).amax() < 1e-10,
                    "K at {t}"
                );
            }
            assert!((dense.dv[0] - structured.dv[0]).abs() < 1e-9);
            assert!(dense.k[0].amax() > 1e-3, "a non-trivial problem");
        }
    }

    /// With a non-zero gradient, `k` is the exact minimiser of the one-step quadratic model.
    #[test]
    fn feedforward_minimises_the_quadratic_model() {
        let a = DMatrix::identity(1, 1);
        let b = DMatrix::from_row_slice(1, 1, &[1.0]);
        let costs = vec![
            KnotCost {
                lx: DVector::zeros(1),
                lu: DVector::from_vec(vec![0.4]),
                lxx: DMatrix::zeros(1, 1),
                luu: DMatrix::from_row_slice(1, 1, &[2.0]),
                lux: DMatrix::zeros(1, 1),
            },
            KnotCost {
                lx: DVector::from_vec(vec![1.0]),
                lu: DVector::zeros(1),
                lxx: DMatrix::from_row_slice(1, 1, &[3.0]),
                luu: DMatrix::zeros(1, 1),
                lux: DMatrix::zeros(1, 1),
            },
        ];
        // total model: 0.4u + u² + (1·u + 1.5u²) -> minimiser u = -1.4/5
        let g =
            backward_pass(&[a], &[b], &costs, 0.0, Regularization::Control, None, None).unwrap();
        assert!((g.k[0][0] + 1.4 / 5.0).abs() < 1e-12);
        assert!(
            backward_pass(
                &[DMatrix::identity(1, 1)],
                &[DMatrix::zeros(1, 1)],
                &[
                    KnotCost {
                        luu: DMatrix::from_row_slice(1, 1, &[-1.0]),
                        ..costs[0].clone()
                    },
                    costs[1].clone()
                ],
                0.0,
                Regularization::Control,
                None,
                None
            )
            .is_none(),
            "indefinite Q_uu is refused"
        );
    }
}
