//! Box-constrained quadratic programme of the control step (Tassa, Mansard & Todorov 2014,
//! "Control-limited differential dynamic programming"; MJPC's `mju_boxQP`): minimise
//! `½ xᵀHx + gᵀx` subject to `lower ≤ x ≤ upper` by projected Newton: the dimensions clamped
//! at a bound whose gradient pushes outward are held, a Newton step is taken on the free
//! ones through the Cholesky factor of `H_free`, and an Armijo line search projects it back
//! into the box.
use nalgebra::{Cholesky, DMatrix, DVector, Dyn};

/// The solution and what the backward pass needs of it.
pub struct BoxQp {
    /// The minimiser.
    pub x: DVector<f64>,
    /// Which dimensions ended clamped at a bound.
    pub clamped: Vec<bool>,
    /// Cholesky factor of `H` restricted to the free dimensions (`None` when all are
    /// clamped).
    pub free_chol: Option<Cholesky<f64, Dyn>>,
}

const MAX_ITER: usize = 100;
const MIN_GRAD: f64 = 1e-8;
const MIN_REL_IMPROVE: f64 = 1e-8;
const STEP_DEC: f64 = 0.6;
const MIN_STEP: f64 = 1e-22;
const ARMIJO: f64 = 0.1;

/// Solves the box QP from the starting point `x0` (clamped into the box first; the previous
/// iteration's `k` is a good one). `None` when `H` restricted to the free dimensions is not
/// positive definite (the caller raises its regularisation).
pub fn box_qp(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    lower: &DVector<f64>,
    upper: &DVector<f64>,
    x0: &DVector<f64>,
) -> Option<BoxQp> {
    let n = g.len();
    let clamp =
        |x: &DVector<f64>| DVector::from_fn(n, |i, _| x[i].clamp(lower[i], upper[i].max(lower[i])));
    let value = |x: &DVector<f64>| x.dot(g) + 0.5 * x.dot(&(h * x));
    let mut x = clamp(x0);
    let mut v = value(&x);
    let mut clamped = vec![false; n];
    let mut chol: Option<Cholesky<f64, Dyn>> = None;
    for _ in 0..MAX_ITER {
        let grad = g + h * &x;
        let now = clamped_at(&x, &grad, lower, upper);
        // factor again only when the clamped set changes
        if now != clamped || chol.is_none() {
            chol = free_factor(h, &now)?;
        }
        clamped = now;
        let free: Vec<usize> = (0..n).filter(|&i| !clamped[i]).collect();
        let Some(factor) = &chol else {
            break; // every dimension clamped
        };
        let gf = DVector::from_fn(free.len(), |i, _| grad[free[i]]);
        if gf.norm() < MIN_GRAD {
            break;
        }
        // Newton step on the free dimensions with the clamped ones held where they are
        let xc = DVector::from_fn(n, |i, _| if clamped[i] { x[i] } else { 0.0 });
        let grad_clamped = g + h * &xc;
        let rhs = DVector::from_fn(free.len(), |i, _| grad_clamped[free[i]]);
        let step_free = factor.solve(&rhs);
        let mut search = DVector::zeros(n);
        for (k, &i) in free.iter().enumerate() {
            search[i] = -step_free[k] - x[i];
        }
        let sdotg = search.dot(&grad);
        if sdotg >= 0.0 {
            break; // no descent left (round-off)
        }
        let mut step = 1.0;
        let mut candidate = clamp(&(&x + &search * step));
        let mut vc = value(&candidate);
        while (vc - v) / (step * sdotg) < ARMIJO {
            step *= STEP_DEC;
            if step < MIN_STEP {
                break;
            }
            candidate = clamp(&(&x + &search * step));
            vc = value(&candidate);
        }
        let improve = v - vc;
        x = candidate;
        v = vc;
        if improve < MIN_REL_IMPROVE * v.abs().max(1e-300) {
            break;
        }
    }
    // the factor must be of the final free set
    let grad = g + h * &x;
    let last = clamped_at(&x, &grad, lower, upper);
    if last != clamped {
        chol = free_factor(h, &last)?;
        clamped = last;
    }
    Some(BoxQp {
        x,
        clamped,
        free_chol: chol,
    })
}

/// The dimensions held at a bound by a gradient that pushes outward.
fn clamped_at(
    x: &DVector<f64>,
    grad: &DVector<f64>,
    lower: &DVector<f64>,
    upper: &DVector<f64>,
) -> Vec<bool> {
    (0..x.len())
        .map(|i| (x[i] <= lower[i] && grad[i] > 0.0) || (x[i] >= upper[i] && grad[i] < 0.0))
        .collect()
}

/// The Cholesky factor of `H` on the dimensions not `clamped`: `Some(None)` when none is
/// free, `None` when that block is not positive definite.
fn free_factor(h: &DMatrix<f64>, clamped: &[bool]) -> Option<Option<Cholesky<f64, Dyn>>> {
    let free: Vec<usize> = (0..clamped.len()).filter(|&i| !clamped[i]).collect();
    if free.is_empty() {
        return Some(None);
    }
    let hf = DMatrix::from_fn(free.len(), free.len(), |i, j| h[(free[i], free[j])]);
    Some(Some(hf.cholesky()?))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A hand case: H = I, g = (−3, 0.5, 0.2) in [−1, 1]³: the unconstrained optimum (3, −0.5,
    /// −0.2) lies outside along x₀, so x = (1, −0.5, −0.2) with only x₀ clamped.
    #[test]
    fn clamps_only_the_dimension_whose_optimum_lies_outside() {
        let h = DMatrix::identity(3, 3);
        let g = DVector::from_vec(vec![-3.0, 0.5, 0.2]);
        let (lo, hi) = (
            DVector::from_element(3, -1.0),
            DVector::from_element(3, 1.0),
        );
        let r = box_qp(&h, &g, &lo, &hi, &DVector::zeros(3)).unwrap();
        assert!(
            (&r.x - DVector::from_vec(vec![1.0, -0.5, -0.2])).amax() < 1e-12,
            "{}",
            r.x
        );
        assert_eq!(r.clamped, vec![true, false, false]);
        assert_eq!(r.free_chol.unwrap().l().nrows(), 2);
    }

    /// Coupled dimensions (a dense H) from several starts: the KKT conditions hold (zero
    /// gradient on the free set, outward gradient at clamped bounds, feasibility), and the
    /// value beats every point of a fine grid of the box.
    #[test]
    fn satisfies_kkt_and_beats_a_grid_on_a_coupled_problem() {
        let h = DMatrix::from_row_slice(2, 2, &[2.0, 1.5, 1.5, 2.0]);
        let g = DVector::from_vec(vec![-4.0, 1.0]);
        let (lo, hi) = (
            DVector::from_vec(vec![-1.0, -0.5]),
            DVector::from_vec(vec![1.0, 0.5]),
        );
        let value = |x: &DVector<f64>| x.dot(&g) + 0.5 * x.dot(&(&h * x));
        for start in [[0.0, 0.0], [1.0, 0.5], [-1.0, -0.5], [5.0, -5.0]] {
            let r = box_qp(&h, &g, &lo, &hi, &DVector::from_vec(start.to_vec())).unwrap();
            let grad = &g + &h * &r.x;
            for i in 0..2 {
                assert!(r.x[i] >= lo[i] - 1e-12 && r.x[i] <= hi[i] + 1e-12);
                if r.clamped[i] {
                    let at_lo = (r.x[i] - lo[i]).abs() < 1e-12;
                    assert!(if at_lo { grad[i] > 0.0 } else { grad[i] < 0.0 });
                } else {
                    assert!(grad[i].abs() < 1e-7, "free gradient {grad}");
                }
            }
            let best_grid = (0..=200)
                .flat_map(|i| (0..=200).map(move |j| (i, j)))
                .map(|(i, j)| {
                    let x =
                        DVector::from_vec(vec![-1.0 + i as f64 / 100.0, -0.5 + j as f64 / 200.0]);
                    value(&x)
                })
                .fold(f64::INFINITY, f64::min);
            assert!(
                value(&r.x) <= best_grid + 1e-12,
                "{} vs grid {best_grid}",
                value(&r.x)
            );
            // the unconstrained optimum is outside the box, so something is clamped
            assert!(r.clamped.iter().any(|&c| c));
        }
        // an indefinite free block is refused
        let bad = DMatrix::from_row_slice(2, 2, &[-1.0, 0.0, 0.0, 1.0]);
        assert!(box_qp(
            &bad,
            &DVector::from_vec(vec![0.1, 0.1]),
            &lo,
            &hi,
            &DVector::zeros(2)
        )
        .is_none());
    }
}
