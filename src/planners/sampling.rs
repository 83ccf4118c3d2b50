//! Predictive sampling (MJPC's baseline planner, Howell et al. 2022): the action sequence is a
//! spline through `spline_points` knots spread over the horizon; each iteration rolls out the
//! nominal and `num_samples − 1` Gaussian perturbations of it in parallel and keeps the best.
use std::time::Instant;

use anyhow::Result;
use envs::tasks::Task;
use envs::Sim;
use rand::{rngs::StdRng, SeedableRng};
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use super::rollout::{check_horizon, fill_plan, interpolate, on_workers, rollout, Trajectory};
use super::{worker_count, IterStats, Planner, Policy};
use crate::config::Checks;

/// Predictive-sampling hyperparameters (MJPC humanoid tracking: 16 points, 0.15, 32).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SamplingSettings {
    /// Rollouts per iteration, the nominal included.
    pub num_samples: usize,
    /// Spline knots over the horizon.
    pub spline_points: usize,
    /// Noise std as a fraction of each actuator's control range.
    pub noise_std: f64,
    /// Seed of the sampling noise.
    pub seed: u64,
    /// Worker threads (0 = every core).
    pub workers: usize,
}

impl Default for SamplingSettings {
    fn default() -> Self {
        Self {
            num_samples: 32,
            spline_points: 16,
            noise_std: 0.15,
            seed: 0,
            workers: 0,
        }
    }
}

impl SamplingSettings {
    /// Range checks.
    pub fn validate(&self, c: &mut Checks) {
        c.range("num_samples", self.num_samples, 1, 4096);
        c.range("spline_points", self.spline_points, 2, 1024);
        c.non_negative("noise_std", self.noise_std);
        c.range("workers", self.workers, 0, 256);
    }
}

/// A linear spline of actions over time.
#[derive(Clone, Debug, Default)]
pub struct SplinePolicy {
    /// Knot times.
    pub times: Vec<f64>,
    /// Knot values // (spline_points, nu)
    pub values: Vec<Vec<f64>>,
    /// Control range.
    pub ctrl_range: Vec<[f64; 2]>,
}

impl Policy for SplinePolicy {
    fn action(&self, action: &mut [f64], _state: Option<&[f64]>, time: f64) {
        if self.values.is_empty() {
            action.fill(0.0);
            return;
        }
        let dt = if self.times.len() > 1 {
            self.times[1] - self.times[0]
        } else {
            1.0
        };
        interpolate(&self.values, self.times[0], dt, time, action);
        for (a, r) in action.iter_mut().zip(&self.ctrl_range) {
            *a = a.clamp(r[0], r[1]);
        }
    }
}

/// The predictive-sampling planner.
pub struct Sampling {
    settings: SamplingSettings,
    workers: Vec<Sim>,
    rng: StdRng,
    dt: f64,
    state: Vec<f64>,
    nominal: SplinePolicy,
    candidates: Vec<(SplinePolicy, Trajectory)>,
}

impl Sampling {
    /// A planner with these settings; [`Planner::allocate`] before use.
    pub fn new(settings: SamplingSettings) -> Result<Self> {
        let rng = StdRng::seed_from_u64(settings.seed);
        Ok(Self {
            settings,
            workers: Vec::new(),
            rng,
            dt: 0.0,
            state: Vec::new(),
            nominal: SplinePolicy::default(),
            candidates: Vec::new(),
        })
    }

    /// Knot times for a plan starting now.
    fn knot_times(&self, horizon: usize) -> Vec<f64> {
        let p = self.settings.spline_points;
        let span = (horizon - 1) as f64 * self.dt;
        (0..p)
            .map(|i| self.state[0] + span * i as f64 / (p - 1) as f64)
            .collect()
    }
}

impl Planner for Sampling {
    fn allocate(&mut self, sim: &Sim, task: &dyn Task, max_horizon: usize) {
        let (nq, nv, nu, na) = sim.dims();
        let sd = 1 + nq + nv + na;
        self.dt = sim.timestep();
        self.workers = (0..worker_count(self.settings.workers))
            .map(|_| sim.fork())
            .collect();
        self.state = vec![0.0; sd];
        let p = self.settings.spline_points;
        let range = sim.ctrl_range();
        self.nominal = SplinePolicy {
            times: vec![0.0; p],
            values: vec![vec![0.0; nu]; p],
            ctrl_range: range,
        };
        let traj = Trajectory::allocate(max_horizon, sd, nu, task.residual_dim(), nv);
        self.candidates = (0..self.settings.num_samples)
            .map(|_| (self.nominal.clone(), traj.clone()))
            .collect();
    }

    fn reset(&mut self, _horizon: usize, initial_action: Option<&[f64]>) {
        fill_plan(&mut self.nominal.values, initial_action);
    }

    fn set_state(&mut self, state: &[f64]) {
        self.state.copy_from_slice(state);
    }

    fn optimize_policy(&mut self, task: &dyn Task, horizon: usize) -> Result<IterStats> {
        let allocated = self.candidates.first().map_or(0, |(_, t)| t.states.len());
        check_horizon("sampling", horizon, allocated)?;
        let t_start = Instant::now();
        // warm start: the nominal spline re-sampled at the new knot times
        let times = self.knot_times(horizon);
        let nu = self.nominal.ctrl_range.len();
        let shifted: Vec<Vec<f64>> = times
            .iter()
            .map(|&t| {
                let mut a = vec![0.0; nu];
                self.nominal.action(&mut a, None, t);
                a
            })
            .collect();
        let normal = Normal::new(0.0, 1.0).expect("unit normal");
        for (i, (pol, _)) in self.candidates.iter_mut().enumerate() {
            pol.times.copy_from_slice(&times);
            for (v, base) in pol.values.iter_mut().zip(&shifted) {
                v.copy_from_slice(base);
                if i > 0 {
                    for (x, r) in v.iter_mut().zip(&pol.ctrl_range) {
                        let width = if (r[1] - r[0]).is_finite() {
                            r[1] - r[0]
                        } else {
                            2.0
                        };
                        *x = (*x + self.settings.noise_std * width * normal.sample(&mut self.rng))
                            .clamp(r[0], r[1]);
                    }
                }
            }
        }
        let (state, dt) = (self.state.clone(), self.dt);
        on_workers(
            &mut self.workers,
            self.candidates.iter_mut(),
            |sim, (pol, traj)| {
                traj.horizon = horizon;
                let range = pol.ctrl_range.clone();
                rollout(sim, task, &state, &range, traj, |t, _, u| {
                    pol.action(u, None, state[0] + t as f64 * dt)
                })
            },
        )?;
        let best = (0..self.candidates.len())
            .min_by(|&i, &j| {
                self.candidates[i]
                    .1
                    .total
                    .total_cmp(&self.candidates[j].1.total)
            })
            .expect(">= 1 sample");
        let stats = IterStats {
            cost_before: self.candidates[0].1.total,
            cost_after: self.candidates[best].1.total,
            rollouts_s: t_start.elapsed().as_secs_f64(),
            total_s: t_start.elapsed().as_secs_f64(),
            step: best as f64,
            ..Default::default()
        };
        self.nominal = self.candidates[best].0.clone();
        Ok(stats)
    }

    fn action_from_policy(&self, action: &mut [f64], state: Option<&[f64]>, time: f64) {
        self.nominal.action(action, state, time);
    }

    fn policy(&self) -> Box<dyn Policy> {
        Box::new(self.nominal.clone())
    }
}
