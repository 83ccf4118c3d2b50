//! The iLQG policy: the nominal trajectory plus feedback gains, `u = ū_t + K_t (x ⊖ x̄_t)`
//! (eq. 5.2 with the accepted line-search step folded into `ū`).
use std::sync::Arc;

use mujoco_rs::prelude::MjModel;
use nalgebra::{DMatrix, DVector};

use crate::planners::Policy;

/// A self-contained copy of the plan, cheap to hand to another thread.
#[derive(Clone)]
pub struct IlqgPolicy {
    /// Model (for the quaternion-aware state difference).
    pub model: Arc<MjModel>,
    /// Knot times // (horizon)
    pub times: Vec<f64>,
    /// Nominal states `[time, qpos, qvel, act]` // (horizon, 1 + nq + nv + na)
    pub states: Vec<Vec<f64>>,
    /// Nominal actions // (horizon, nu)
    pub actions: Vec<Vec<f64>>,
    /// Feedback gains // (horizon - 1, nu × nx); empty before the first backward pass
    pub gains: Vec<DMatrix<f64>>,
    /// Control range per actuator.
    pub ctrl_range: Vec<[f64; 2]>,
    /// (nq, nv, na).
    pub dims: (usize, usize, usize),
}

/// `x ⊖ x̄` in tangent space `[dq, dv, da]` (quaternions via `mj_differentiatePos`).
pub fn state_difference(
    model: &MjModel,
    dims: (usize, usize, usize),
    x: &[f64],
    xbar: &[f64],
    out: &mut [f64],
) {
    let (nq, nv, na) = dims;
    model.differentiate_pos_into(1.0, &xbar[1..1 + nq], &x[1..1 + nq], &mut out[..nv]);
    for i in 0..nv {
        out[nv + i] = x[1 + nq + i] - xbar[1 + nq + i];
    }
    for i in 0..na {
        out[2 * nv + i] = x[1 + nq + nv + i] - xbar[1 + nq + nv + i];
    }
}

impl IlqgPolicy {
    /// Knot index for `time` (zero-order hold, clamped).
    pub fn knot(&self, time: f64) -> usize {
        if self.times.len() < 2 {
            return 0;
        }
        let dt = self.times[1] - self.times[0];
        (((time - self.times[0]) / dt + 1e-6).floor().max(0.0) as usize).min(self.times.len() - 1)
    }
}

impl Policy for IlqgPolicy {
    fn action(&self, action: &mut [f64], state: Option<&[f64]>, time: f64) {
        if self.actions.is_empty() {
            action.fill(0.0);
            return;
        }
        let k = self.knot(time);
        action.copy_from_slice(&self.actions[k]);
        if let (Some(x), Some(gain)) = (state, self.gains.get(k)) {
            if gain.ncols() > 0 {
                let mut dx = vec![0.0; gain.ncols()];
                state_difference(&self.model, self.dims, x, &self.states[k], &mut dx);
                let du = gain * DVector::from_vec(dx);
                for (a, d) in action.iter_mut().zip(du.iter()) {
                    *a += d;
                }
            }
        }
        for (a, r) in action.iter_mut().zip(&self.ctrl_range) {
            *a = a.clamp(r[0], r[1]);
        }
    }
}
