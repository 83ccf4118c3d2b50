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
use super::{worker_count, IterStats, Planner, PlannerConfig, Policy};
use crate::config::Checks;

/// How the spline passes through its knots.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Interpolation {
    /// Piecewise linear.
    Linear,
    /// Cubic Hermite with finite-difference slopes (MJPC's spline).
    #[default]
    Cubic,
}

/// Predictive-sampling hyperparameters (MJPC humanoid tracking: 16 points, 0.15, 32).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SamplingSettings {
    /// Rollouts per iteration, the nominal included.
    pub num_samples: usize,
    /// Spline knots over the horizon.
    pub spline_points: usize,
    /// Noise std as a fraction of each actuator's half range `(hi − lo)/2` (MJPC).
    pub noise_std: f64,
    /// Spline through the knots (MJPC: cubic).
    pub interpolation: Interpolation,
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
            interpolation: Interpolation::Cubic,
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

/// A spline of actions over time.
#[derive(Clone, Debug, Default)]
pub struct SplinePolicy {
    /// Knot times.
    pub times: Vec<f64>,
    /// Knot values // (spline_points, nu)
    pub values: Vec<Vec<f64>>,
    /// Control range.
    pub ctrl_range: Vec<[f64; 2]>,
    /// Between the knots: linear or cubic.
    pub interpolation: Interpolation,
}

impl SplinePolicy {
    /// The slope of every dimension at knot `i`: central differences inside, one-sided at
    /// the ends.
    fn slope(&self, i: usize, d: usize) -> f64 {
        let n = self.values.len();
        let (a, b) = (i.saturating_sub(1), (i + 1).min(n - 1));
        let dt = self.times[b] - self.times[a];
        if dt > 0.0 {
            (self.values[b][d] - self.values[a][d]) / dt
        } else {
            0.0
        }
    }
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
        let n = self.values.len();
        if self.interpolation == Interpolation::Cubic && n > 1 && dt > 0.0 {
            // Hermite basis on the segment [i, i+1], in the same clamped local coordinate
            let x = ((time - self.times[0]) / dt).clamp(0.0, (n - 1) as f64);
            let i = (x.floor() as usize).min(n - 2);
            let s = x - i as f64;
            let (s2, s3) = (s * s, s * s * s);
            let (h00, h10, h01, h11) = (
                2.0 * s3 - 3.0 * s2 + 1.0,
                s3 - 2.0 * s2 + s,
                -2.0 * s3 + 3.0 * s2,
                s3 - s2,
            );
            for (d, a) in action.iter_mut().enumerate() {
                *a = h00 * self.values[i][d]
                    + h10 * dt * self.slope(i, d)
                    + h01 * self.values[i + 1][d]
                    + h11 * dt * self.slope(i + 1, d);
            }
        } else {
            interpolate(&self.values, self.times[0], dt, time, action);
        }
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
            interpolation: self.settings.interpolation,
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
                        let half = if (r[1] - r[0]).is_finite() {
                            0.5 * (r[1] - r[0])
                        } else {
                            1.0
                        };
                        *x = (*x + self.settings.noise_std * half * normal.sample(&mut self.rng))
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

    fn set_settings(&mut self, cfg: &PlannerConfig) -> bool {
        let PlannerConfig::Sampling(new) = cfg else {
            return false;
        };
        let s = &self.settings;
        // these size the candidates and the spline, and fix the noise stream
        if (new.num_samples, new.spline_points, new.workers, new.seed)
            != (s.num_samples, s.spline_points, s.workers, s.seed)
            || new.interpolation != s.interpolation
        {
            return false;
        }
        self.settings = new.clone();
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spline(f: impl Fn(f64) -> f64, interpolation: Interpolation) -> SplinePolicy {
        let times: Vec<f64> = (0..6).map(|i| 1.0 + 0.5 * i as f64).collect();
        SplinePolicy {
            values: times.iter().map(|&t| vec![f(t)]).collect(),
            times,
            ctrl_range: vec![[-100.0, 100.0]],
            interpolation,
        }
    }

    /// The cubic spline passes through its knots, reproduces a quadratic exactly on the
    /// interior segments (central slopes are exact there), clamps outside and to the
    /// control range; the linear one is linear between knots.
    #[test]
    fn cubic_spline_interpolates_knots_and_quadratics() {
        let q = |t: f64| 0.7 * t * t - 2.0 * t + 0.3;
        let p = spline(q, Interpolation::Cubic);
        let mut a = [0.0];
        for (t, v) in p.times.iter().zip(&p.values) {
            p.action(&mut a, None, *t);
            assert!((a[0] - v[0]).abs() < 1e-12, "knot {t}");
        }
        for t in [1.6, 1.95, 2.3, 2.8, 2.95] {
            p.action(&mut a, None, t);
            assert!((a[0] - q(t)).abs() < 1e-12, "t = {t}: {} vs {}", a[0], q(t));
        }
        p.action(&mut a, None, 99.0);
        assert!((a[0] - q(3.5)).abs() < 1e-12, "held after the last knot");
        let mut tight = spline(q, Interpolation::Cubic);
        tight.ctrl_range = vec![[-0.5, 0.5]];
        tight.action(&mut a, None, 3.5);
        assert_eq!(a[0], 0.5);
        let l = spline(q, Interpolation::Linear);
        l.action(&mut a, None, 1.25);
        assert!((a[0] - 0.5 * (q(1.0) + q(1.5))).abs() < 1e-12);
    }
}
