//! Tsitsiklis & Van Roy's (1997) triangle, on which nonlinear TD(0) provably diverges
//! (thesis A.2.1).
//!
//! Three states, zero reward, the action-independent kernel of eq. A.27
//! `P = [[1/2, 0, 1/2], [1/2, 1/2, 0], [0, 1/2, 1/2]]` (six transitions of probability 1/2;
//! the stationary distribution is uniform because `P` is doubly stochastic), so `V^π = 0`.
//!
//! The value function has one scalar parameter ω and solves `dV̂/dω = (Q + εI) V̂` (eq. A.28)
//! with `Q = [[1, 1/2, 3/2], [3/2, 1, 1/2], [1/2, 3/2, 1]]` (eq. A.29, read from a garbled
//! table; its eigenvalues on `1⊥` are `±i√3/2`, which is what makes `λ = √3/2` below right):
//! `V̂(ω) = exp(εω) (a cos(λω) − b sin(λω))` with the `a`, `b` the thesis received from the
//! authors of Bhatnagar et al. (2009).

/// `a` of the spiral (A.2.1).
pub const A: [f64; 3] = [-14.9996, -35.0002, 50.0004];
/// `b` of the spiral (A.2.1).
pub const B: [f64; 3] = [-49.0753, 37.5278, 11.5469];
/// `ε` (A.2.1).
pub const EPSILON: f64 = 1e-2;
/// Discount of the triangle experiment (A.2.1).
pub const GAMMA: f64 = 0.9;
/// Eq. A.29.
pub const Q: [[f64; 3]; 3] = [[1.0, 0.5, 1.5], [1.5, 1.0, 0.5], [0.5, 1.5, 1.0]];

/// `λ = √3/2`.
pub fn lambda() -> f64 {
    3f64.sqrt() / 2.0
}

/// The six transitions `(s, s')` of eq. A.27, each of probability `1/6` under the uniform
/// stationary distribution; the reward is 0.
pub const TRANSITIONS: [(usize, usize); 6] = [(0, 0), (0, 2), (1, 0), (1, 1), (2, 1), (2, 2)];

/// `V̂(ω)`, `dV̂/dω` and `d²V̂/dω²` per state, in closed form.
#[derive(Clone, Copy, Debug)]
pub struct Spiral {
    /// `V̂(ω)`.
    pub v: [f64; 3],
    /// `dV̂/dω`.
    pub dv: [f64; 3],
    /// `d²V̂/dω²`.
    pub d2v: [f64; 3],
}

/// Evaluates the spiral value function and its first two derivatives at `omega`.
pub fn spiral(omega: f64) -> Spiral {
    let (l, e) = (lambda(), EPSILON);
    let (s, c) = (l * omega).sin_cos();
    let g = (e * omega).exp();
    let mut out = Spiral {
        v: [0.0; 3],
        dv: [0.0; 3],
        d2v: [0.0; 3],
    };
    for i in 0..3 {
        // f = a cos − b sin; f' = −λ(a sin + b cos); f'' = −λ² f
        let f = A[i] * c - B[i] * s;
        let f1 = -l * (A[i] * s + B[i] * c);
        let f2 = -l * l * f;
        out.v[i] = g * f;
        out.dv[i] = g * (e * f + f1);
        out.d2v[i] = g * (e * e * f + 2.0 * e * f1 + f2);
    }
    out
}

/// Mean squared error `‖V̂(ω) − V^π‖²/3` against the true `V^π = 0`.
pub fn mse(omega: f64) -> f64 {
    spiral(omega).v.iter().map(|v| v * v).sum::<f64>() / 3.0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed form solves eq. A.28 with the matrix of eq. A.29 (to the digits given).
    #[test]
    fn spiral_solves_the_linear_ode() {
        for omega in [-3.0, 0.0, 1.7, 20.0] {
            let s = spiral(omega);
            for i in 0..3 {
                let rhs: f64 = (0..3).map(|j| Q[i][j] * s.v[j]).sum::<f64>() + EPSILON * s.v[i];
                assert!(
                    (s.dv[i] - rhs).abs() < 1e-3 * (1.0 + rhs.abs()),
                    "ω={omega} state {i}: {} vs {rhs}",
                    s.dv[i]
                );
            }
        }
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let h = 1e-5;
        for omega in [-2.0, 0.3, 5.0] {
            let (p, m, s) = (spiral(omega + h), spiral(omega - h), spiral(omega));
            for i in 0..3 {
                let fd1 = (p.v[i] - m.v[i]) / (2.0 * h);
                let fd2 = (p.dv[i] - m.dv[i]) / (2.0 * h);
                assert!((fd1 - s.dv[i]).abs() < 1e-5 * (1.0 + fd1.abs()));
                assert!((fd2 - s.d2v[i]).abs() < 1e-5 * (1.0 + fd2.abs()));
            }
        }
    }
}
