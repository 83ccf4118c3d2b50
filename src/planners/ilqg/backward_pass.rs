//! The iLQR backward pass: a Riccati recursion on the quadratic cost model and the linearised
//! dynamics, with Levenberg-Marquardt regularisation of `Q_uu` (Tassa et al. 2012, eq. 5.2's
//! `k*` and `K*`).
use nalgebra::{DMatrix, DVector};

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

/// Runs the recursion with regularisation `mu` added to `Q_uu`. `a[t]`, `b[t]` are the
/// dynamics Jacobians of knot `t < H-1`; `costs[t]` the cost model of every knot.
/// Returns `None` when some `Q_uu + μI` is not positive definite (raise `μ` and retry).
pub fn backward_pass(
    a: &[DMatrix<f64>],
    b: &[DMatrix<f64>],
    costs: &[KnotCost],
    mu: f64,
) -> Option<Gains> {
    let h = costs.len();
    assert!(
        h >= 2 && a.len() >= h - 1 && b.len() >= h - 1,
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
        let (at, bt, c) = (&a[t], &b[t], &costs[t]);
        // tr_mul (Aᵀ·M) avoids materialising transposes; V_xx·A and V_xx·B are shared
        let vxx_a = &vxx * at;
        let vxx_b = &vxx * bt;
        let qx = &c.lx + at.tr_mul(&vx);
        let qu = &c.lu + bt.tr_mul(&vx);
        let qxx = &c.lxx + at.tr_mul(&vxx_a);
        let qux = &c.lux + bt.tr_mul(&vxx_a);
        let quu = &c.luu + bt.tr_mul(&vxx_b);
        let quu_reg = &quu + DMatrix::<f64>::identity(nu, nu) * mu;
        let chol = quu_reg.cholesky()?;
        let k = -chol.solve(&qu);
        let big_k = -chol.solve(&qux);
        gains.dv[0] += k.dot(&qu);
        gains.dv[1] += 0.5 * k.dot(&(&quu * &k));
        // V_x = Q_x + Kᵀ(Q_uu k + Q_u) + Q_uxᵀ k;  V_xx = Q_xx + Kᵀ(Q_uu K + Q_ux) + Q_uxᵀ K
        vx = &qx + big_k.tr_mul(&(&quu * &k + &qu)) + qux.tr_mul(&k);
        vxx = &qxx + big_k.tr_mul(&(&quu * &big_k + &qux)) + qux.tr_mul(&big_k);
        vxx = (&vxx + vxx.transpose()) * 0.5;
        gains.k[t] = k;
        gains.big_k[t] = big_k;
    }
    Some(gains)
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
        let g = backward_pass(&[a], &[b], &costs, 0.0).unwrap();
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
                0.0
            )
            .is_none(),
            "indefinite Q_uu is refused"
        );
    }
}
