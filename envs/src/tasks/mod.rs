//! Tasks as weighted residuals (MuJoCo MPC's shape): a task fills a residual vector from the
//! simulator, and its cost is `Σ_i weight_i · norm_i(block_i)`. Values only: the planners'
//! gradients and Hessians of the cost are computed in the root crate (burn autodiff).
pub mod tracking;

pub use tracking::{TrackingTask, TrackingWeights};

use crate::Sim;

/// A norm applied to one residual block.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Norm {
    /// `½ xᵀx`.
    Quadratic,
    /// The smooth L2 norm of thesis section 5.4: `nL2_α(x) = √(xᵀx + α²) − α`.
    SmoothL2 {
        /// Radius of the smooth (quadratic-like) region around 0.
        alpha: f64,
    },
}

impl Norm {
    /// The norm's value.
    pub fn eval(&self, x: &[f64]) -> f64 {
        let sq: f64 = x.iter().map(|v| v * v).sum();
        match *self {
            Norm::Quadratic => 0.5 * sq,
            Norm::SmoothL2 { alpha } => (sq + alpha * alpha).sqrt() - alpha,
        }
    }
}

/// One block of the residual vector: `dim` entries, one weight, one norm.
#[derive(Clone, Debug, PartialEq)]
pub struct Term {
    /// Name (also the `cost/<name>` log label).
    pub name: String,
    /// Entries in the block.
    pub dim: usize,
    /// Weight.
    pub weight: f64,
    /// Norm.
    pub norm: Norm,
}

/// A planning task: weighted residual terms read from the simulator state.
pub trait Task: Sync {
    /// The residual blocks, in order.
    fn terms(&self) -> &[Term];
    /// Total residual length.
    fn residual_dim(&self) -> usize {
        self.terms().iter().map(|t| t.dim).sum()
    }
    /// Fills `r` (length [`Task::residual_dim`]) at simulated time `time` for control `ctrl`.
    /// `sim` must have positions computed (`mj_kinematics` or a step) for the current qpos.
    fn residual(&self, sim: &Sim, time: f64, ctrl: &[f64], r: &mut [f64]);
    /// Jacobians of the residual: `jx` (`residual_dim × (2·nv + na)`, row-major, with respect
    /// to the state in tangent space `[dq, dv, da]`) and `ju` (`residual_dim × nu`).
    fn residual_jacobians(&self, sim: &Sim, time: f64, jx: &mut [f64], ju: &mut [f64]);
    /// `Σ_i weight_i · norm_i(r_i)`.
    fn cost(&self, r: &[f64]) -> f64 {
        weighted_terms(self.terms(), r).sum()
    }
    /// Per-term weighted costs, for logging under `cost/<name>`.
    fn term_costs(&self, r: &[f64]) -> Vec<f64> {
        weighted_terms(self.terms(), r).collect()
    }
}

/// `weight_i · norm_i(r_i)` of each term, in order.
fn weighted_terms<'a>(terms: &'a [Term], r: &'a [f64]) -> impl Iterator<Item = f64> + 'a {
    terms.iter().scan(0, move |off, t| {
        *off += t.dim;
        Some(t.weight * t.norm.eval(&r[*off - t.dim..*off]))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smooth_l2_is_quadratic_near_zero_and_l2_far_away() {
        let n = Norm::SmoothL2 { alpha: 0.1 };
        assert_eq!(n.eval(&[0.0, 0.0]), 0.0);
        // √(0.3² + 0.4² + 0.1²) − 0.1 = √0.26 − 0.1
        assert!((n.eval(&[0.3, 0.4]) - (0.26f64.sqrt() - 0.1)).abs() < 1e-15);
        assert!((n.eval(&[300.0, 400.0]) - 500.0).abs() < 0.11);
        assert!(
            (n.eval(&[1e-3]) - 1e-6 / 0.2).abs() < 1e-9,
            "≈ x²/(2α) near 0"
        );
    }
}
