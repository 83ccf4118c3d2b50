//! Planners behind one small interface (MuJoCo MPC's `Planner`): the agent sets the state,
//! asks for planning iterations and reads actions; it knows nothing of the planner's insides.
//! A new planner is one module plus one line in [`by_name`].
//!
//! - [`ilqg`]: iLQG (iLQR) with MuJoCo finite-difference dynamics derivatives (eq. 5.2).
//! - [`sampling`]: predictive sampling (MJPC's baseline planner).
//! - [`cost`]: cost derivatives (burn autodiff gradient, Gauss-Newton Hessian).
//! - [`rollout`]: trajectories and parallel rollouts shared by the planners.
pub mod cost;
pub mod ilqg;
pub mod rollout;
pub mod sampling;

use anyhow::{bail, Result};
use burn::tensor::Device;
use envs::tasks::Task;
use envs::Sim;
use serde::{Deserialize, Serialize};

pub use rollout::Trajectory;

/// Timings and outcome of one planning iteration (seconds).
#[derive(Clone, Debug, Default, Serialize)]
pub struct IterStats {
    /// Nominal cost before the iteration.
    pub cost_before: f64,
    /// Nominal cost after the iteration.
    pub cost_after: f64,
    /// Dynamics derivatives (mjd_transitionFD over the horizon).
    pub derivatives_s: f64,
    /// Cost derivatives (autodiff gradient + Gauss-Newton assembly).
    pub cost_derivatives_s: f64,
    /// Backward pass (Riccati recursion, regularisation retries included).
    pub backward_s: f64,
    /// Rollouts (nominal + line search or candidates).
    pub rollouts_s: f64,
    /// Whole iteration.
    pub total_s: f64,
    /// Line-search step accepted (iLQG), or the index of the best candidate (sampling).
    pub step: f64,
    /// Regularisation after the iteration (iLQG).
    pub regularization: f64,
    /// Fraction of knots whose dynamics derivatives were computed, not reused (iLQG).
    pub knots_exact: f64,
    /// Whether the nominal was the previous one shifted by a knot, not a fresh rollout
    /// (iLQG, sync mode).
    pub nominal_shifted: bool,
}

/// A time-varying feedback policy the agent can query without the planner (a snapshot).
pub trait Policy: Send + Sync {
    /// Writes the action for `time`; `state` (`[time, qpos, qvel, act]`) enables feedback.
    fn action(&self, action: &mut [f64], state: Option<&[f64]>, time: f64);
}

/// The planner interface.
pub trait Planner: Send {
    /// Sizes every buffer once for `max_horizon` knots (one worker `Sim` per thread).
    fn allocate(&mut self, sim: &Sim, task: &dyn Task, max_horizon: usize);
    /// Zeroes the nominal plan (or fills it with `initial_action`).
    fn reset(&mut self, horizon: usize, initial_action: Option<&[f64]>);
    /// The state to plan from: `[time, qpos, qvel, act]`.
    fn set_state(&mut self, state: &[f64]);
    /// One planning iteration.
    fn optimize_policy(&mut self, task: &dyn Task, horizon: usize) -> Result<IterStats>;
    /// The action of the current plan at `time` (`state` for feedback, `None`: open loop).
    fn action_from_policy(&self, action: &mut [f64], state: Option<&[f64]>, time: f64);
    /// A snapshot of the current policy for another thread (asynchronous MPC).
    fn policy(&self) -> Box<dyn Policy>;
    /// Takes new settings in place, keeping the plan, as MJPC's planners read their GUI's
    /// values each iteration. `false`: the planner must be rebuilt instead (another planner,
    /// or a key that sizes its buffers).
    fn set_settings(&mut self, cfg: &PlannerConfig) -> bool;
}

/// Which planner, with its settings (run config `[planner]`).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(tag = "name", rename_all = "snake_case", deny_unknown_fields)]
pub enum PlannerConfig {
    /// iLQG.
    Ilqg(ilqg::IlqgSettings),
    /// Predictive sampling.
    Sampling(sampling::SamplingSettings),
}

/// Builds a planner by name from its settings. `device` (autodiff enabled) runs the cost
/// derivatives of the planners that need them (iLQG).
pub fn by_name(cfg: &PlannerConfig, device: &Device) -> Result<Box<dyn Planner>> {
    Ok(match cfg {
        PlannerConfig::Ilqg(s) => Box::new(ilqg::Ilqg::new(s.clone(), device.clone())?),
        PlannerConfig::Sampling(s) => Box::new(sampling::Sampling::new(s.clone())?),
    })
}

/// Number of worker threads: `requested`, or every core when 0.
pub fn worker_count(requested: usize) -> usize {
    if requested > 0 {
        requested
    } else {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    }
}

/// One synchronous MPC tick: plan `iterations` times from `state`, then read the action.
pub fn control_tick(
    p: &mut dyn Planner,
    task: &dyn Task,
    state: &[f64],
    ctrl: &mut [f64],
    horizon: usize,
    iterations: usize,
) -> Result<Vec<IterStats>> {
    if iterations == 0 {
        bail!("control_tick: at least one planner iteration per step");
    }
    p.set_state(state);
    let stats = (0..iterations)
        .map(|_| p.optimize_policy(task, horizon))
        .collect::<Result<Vec<_>>>()?;
    p.action_from_policy(ctrl, Some(state), state[0]);
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// New settings are taken in place unless they size the planner's buffers or name the
    /// other planner (taking `linesearch_steps` or `num_samples` in place would index past the
    /// candidates allocated for the old value).
    #[test]
    fn settings_change_in_place_unless_they_size_buffers_or_name_another_planner() {
        let ilqg = ilqg::IlqgSettings::default();
        let mut p = by_name(
            &PlannerConfig::Ilqg(ilqg.clone()),
            &crate::Backend::Flex.autodiff(),
        )
        .unwrap();
        let retuned = ilqg::IlqgSettings {
            regularization_factor: ilqg.regularization_factor + 1.0,
            derivative_reuse: !ilqg.derivative_reuse,
            ..ilqg.clone()
        };
        assert!(p.set_settings(&PlannerConfig::Ilqg(retuned.clone())));
        for resized in [
            ilqg::IlqgSettings {
                linesearch_steps: ilqg.linesearch_steps + 1,
                ..retuned.clone()
            },
            ilqg::IlqgSettings {
                workers: ilqg.workers + 1,
                ..retuned.clone()
            },
        ] {
            assert!(!p.set_settings(&PlannerConfig::Ilqg(resized)));
        }
        let sampling = sampling::SamplingSettings::default();
        assert!(!p.set_settings(&PlannerConfig::Sampling(sampling.clone())));
        let mut q = by_name(
            &PlannerConfig::Sampling(sampling.clone()),
            &crate::Backend::Flex.autodiff(),
        )
        .unwrap();
        let noisier = sampling::SamplingSettings {
            noise_std: 2.0 * sampling.noise_std,
            ..sampling.clone()
        };
        assert!(q.set_settings(&PlannerConfig::Sampling(noisier.clone())));
        let more = sampling::SamplingSettings {
            num_samples: sampling.num_samples + 1,
            ..noisier
        };
        assert!(!q.set_settings(&PlannerConfig::Sampling(more)));
        assert!(!q.set_settings(&PlannerConfig::Ilqg(ilqg)));
    }
}
