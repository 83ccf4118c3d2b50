//! iLQG (iLQR) planner (thesis eq. 5.2; Tassa et al. 2012; MJPC's `ilqg` planner):
//! 1. nominal rollout from the current state with the previous policy (warm start: the plan
//!    shifted to the new time; in sync mode the last nominal itself, shifted by the knots
//!    since, when the state is where it predicted);
//! 2. dynamics derivatives `A_t, B_t` by MuJoCo's `mjd_transitionFD`, the scheduled knots in
//!    parallel (one `MjData` per worker; the others reused from the last iteration or
//!    interpolated, MJPC's derivative skip), each
//!    solve warm-started from its knot's `qacc` and B in closed form for filter actuators;
//!    the cost model by burn autodiff ([`crate::planners::cost`]);
//! 3. backward pass with state-control or control regularisation and, within control
//!    limits, the box QP of Tassa 2014 ([`backward_pass`]);
//! 4. forward pass: line search over log-spaced α and 0 in parallel, `u = ū + αk + K(x ⊖ x̄)`,
//!    the best kept if it lowers the cost; μ follows the surprise, actual over expected
//!    improvement (Tassa 2012 II.F as MJPC).
pub mod backward_pass;
pub mod boxqp;
pub mod policy;
pub mod settings;

use std::sync::Arc;
use std::time::Instant;

use anyhow::Result;
use burn::tensor::Device;
use envs::tasks::Task;
use envs::Sim;
use nalgebra::{DMatrix, DVector};

pub use backward_pass::{backward_pass, FilterRows, Gains, Limits};
pub use policy::{state_difference, IlqgPolicy};
pub use settings::IlqgSettings;

use super::cost::{knot_cost, residual_gradients, KnotCost};
use super::rollout::{
    check_horizon, continue_rollout, fill_plan, interpolate, on_workers, rollout, Trajectory,
};
use super::{worker_count, IterStats, Planner, PlannerConfig, Policy};

/// The iLQG planner.
pub struct Ilqg {
    settings: IlqgSettings,
    device: Device,
    workers: Vec<Sim>,
    /// (nq, nv, nu, na, nr)
    dims: (usize, usize, usize, usize, usize),
    dt: f64,
    ctrl_range: Vec<[f64; 2]>,
    state: Vec<f64>,
    nominal: Trajectory,
    /// One candidate trajectory per line-search step.
    candidates: Vec<Trajectory>,
    policy: Option<IlqgPolicy>,
    /// `A_t` // (horizon - 1, nx × nx)
    a: Vec<DMatrix<f64>>,
    /// `B_t` // (horizon - 1, nx × nu)
    b: Vec<DMatrix<f64>>,
    gains: Gains,
    mu: f64,
    delta: f64,
    /// B's non-zero entries `(row, gain)` per control when the model makes them known
    /// ([`Sim::control_jacobian`]); B is then filled once and never finite-differenced.
    control_jacobian: Option<Vec<(usize, f64)>>,
    reuse: Reuse,
}

/// What the derivative schedule remembers of the stored `A_t, B_t` (one entry per knot).
#[derive(Clone, Debug, Default)]
struct Reuse {
    /// Time of knot 0 when they were last scheduled.
    start: Option<f64>,
    /// Iterations since each was computed.
    age: Vec<usize>,
    /// Contact signature of the state each was computed at.
    contacts: Vec<u64>,
    /// Whether each holds a derivative at all.
    valid: Vec<bool>,
}

impl Ilqg {
    /// A planner with these settings whose cost derivatives run on `device` (autodiff
    /// enabled); [`Planner::allocate`] before use.
    pub fn new(settings: IlqgSettings, device: Device) -> Result<Self> {
        Ok(Self {
            settings,
            device,
            workers: Vec::new(),
            dims: (0, 0, 0, 0, 0),
            dt: 0.0,
            ctrl_range: Vec::new(),
            state: Vec::new(),
            nominal: Trajectory::default(),
            candidates: Vec::new(),
            policy: None,
            a: Vec::new(),
            b: Vec::new(),
            gains: Gains::default(),
            mu: 1.0,
            delta: 1.0,
            control_jacobian: None,
            reuse: Reuse::default(),
        })
    }

    fn nx(&self) -> usize {
        2 * self.dims.1 + self.dims.3
    }

    /// Scales μ's rate by `factor` and μ by the rate, within `[μ_min, μ_max]` (MJPC's
    /// schedule: the rate compounds while the direction holds, so μ moves fast when it must).
    fn scale_mu(&mut self, factor: f64) {
        let s = &self.settings;
        self.delta = if factor > 1.0 {
            (self.delta * factor).max(factor)
        } else {
            (self.delta * factor).min(factor)
        };
        self.mu = (self.mu * self.delta).clamp(s.regularization_min, s.regularization_max);
    }

    /// The μ update after a line search from the surprise `z = actual / expected
    /// improvement` (clamped to [0, 2]) and the step `α` taken (Tassa 2012 II.F as MJPC).
    fn update_mu(&mut self, z: f64, step: f64) {
        let f = self.settings.regularization_factor;
        if !z.is_finite() || !step.is_finite() {
            self.scale_mu(f * f);
        } else if z > 0.5 || step > 0.3 {
            self.scale_mu(1.0 / f);
        } else if z < 0.1 || step < 0.06 {
            self.scale_mu(f);
        }
    }

    /// In sync mode the state `d` control steps later (`d` = 1, or more when the planner runs
    /// every few steps, `plan_every`) is the nominal's knot `d`, up to the solver's tolerance;
    /// the previous policy's rollout from it is then the nominal itself shifted by `d` knots,
    /// and only the `d` new knots at the end need simulating. Does that and returns true, or
    /// returns false (nothing changed) when the state is anywhere else.
    fn shift_nominal(
        &mut self,
        task: &dyn Task,
        horizon: usize,
        previous: Option<&IlqgPolicy>,
    ) -> Result<bool> {
        const TOL: f64 = 1e-6;
        let (t_now, dt) = (self.state[0], self.dt);
        let n = &mut self.nominal;
        let d = ((t_now - n.states[0][0]) / dt).round();
        // d + 2 <= horizon leaves the old terminal knot a predecessor (its warm start)
        let fits = !n.failed
            && n.horizon == horizon
            && d >= 1.0
            && d + 2.0 <= horizon as f64
            && n.states[d as usize]
                .iter()
                .zip(&self.state)
                .all(|(a, b)| (a - b).abs() <= TOL);
        let (true, Some(previous)) = (fits, previous) else {
            return Ok(false);
        };
        let d = d as usize;
        for v in [&mut n.states, &mut n.actions, &mut n.residuals, &mut n.qacc] {
            v[..horizon].rotate_left(d);
        }
        n.costs[..horizon].rotate_left(d);
        n.contacts[..horizon].rotate_left(d);
        n.states[0].copy_from_slice(&self.state);
        // the old terminal knot (now H−1−d) keeps its repeated action; simulate from it, the
        // knots past it with the previous policy as a fresh rollout would
        let k0 = horizon - 1 - d;
        let sim = &mut self.workers[0];
        sim.load_state(&n.states[k0]);
        // the warm start a fresh rollout would bring to this knot: the previous knot's qacc
        sim.set_warmstart(&n.qacc[k0 - 1]);
        continue_rollout(sim, task, &self.ctrl_range, n, k0, |k, x, u| {
            if k > k0 {
                previous.action(u, Some(x), t_now + k as f64 * dt);
            }
        })?;
        Ok(!n.failed)
    }

    /// Line-search step sizes: log-spaced from 1 to `linesearch_min_step`, then 0 (MJPC).
    fn alphas(&self) -> Vec<f64> {
        let n = self.settings.linesearch_steps;
        let lo = self.settings.linesearch_min_step.ln();
        let mut a: Vec<f64> = (0..n - 1)
            .map(|i| {
                let w = if n > 2 {
                    i as f64 / (n - 2) as f64
                } else {
                    0.0
                };
                (w * lo).exp()
            })
            .collect();
        a.push(0.0);
        a
    }

    fn apply_fd_solver(&mut self) {
        for w in &mut self.workers {
            w.set_fd_solver_iterations(self.settings.fd_solver());
        }
    }

    /// MJPC's derivative skip: the knots whose A, B are computed (every `skip + 1`-th from
    /// 0, and the last), the rest interpolated by [`Ilqg::interpolate_derivatives`].
    fn skip_schedule(knots: usize, skip: usize) -> Vec<bool> {
        (0..knots)
            .map(|t| t % (skip + 1) == 0 || t + 1 == knots)
            .collect()
    }

    /// A, B of the knots not marked `exact`, linear in time between the computed knots on
    /// either side (MJPC's `ModelDerivatives::Compute` with `skip`).
    fn interpolate_derivatives(&mut self, exact: &[bool]) {
        let computed: Vec<usize> = (0..exact.len()).filter(|&t| exact[t]).collect();
        for w in computed.windows(2) {
            let (t0, t1) = (w[0], w[1]);
            for t in t0 + 1..t1 {
                let s = (t - t0) as f64 / (t1 - t0) as f64;
                self.a[t] = &self.a[t0] * (1.0 - s) + &self.a[t1] * s;
                if self.control_jacobian.is_none() {
                    self.b[t] = &self.b[t0] * (1.0 - s) + &self.b[t1] * s;
                }
            }
        }
    }

    /// Which knots get exact dynamics derivatives this iteration; shifts the stored ones to
    /// this iteration's times first, so that `a[t]` holds the derivative reused for knot t.
    fn schedule_derivatives(&mut self, horizon: usize) -> Vec<bool> {
        let s = &self.settings;
        let reuse = &mut self.reuse;
        let t0 = self.state[0];
        // knots the stored derivatives lag behind: 1 per control step in sync mode
        let shift = reuse
            .start
            .map(|p| ((t0 - p) / self.dt).round())
            .filter(|&d| d >= 0.0 && d < reuse.valid.len() as f64)
            .map(|d| d as usize);
        match shift {
            Some(d) if s.derivative_reuse => {
                for v in [&mut self.a, &mut self.b] {
                    v.rotate_left(d);
                }
                reuse.age.rotate_left(d);
                reuse.contacts.rotate_left(d);
                reuse.valid.rotate_left(d);
                let n = reuse.valid.len();
                reuse.valid[n - d..].fill(false);
            }
            _ => reuse.valid.fill(false),
        }
        reuse.start = Some(t0);
        let exact: Vec<bool> = (0..horizon - 1)
            .map(|t| {
                t < s.exact_knots
                    || !reuse.valid[t]
                    || reuse.age[t] >= s.max_reuse_age
                    || reuse.contacts[t] != self.nominal.contacts[t]
            })
            .collect();
        for (t, &e) in exact.iter().enumerate() {
            if e {
                reuse.age[t] = 0;
                reuse.contacts[t] = self.nominal.contacts[t];
                reuse.valid[t] = true;
            } else {
                reuse.age[t] += 1;
            }
        }
        // knots past this horizon keep nothing
        reuse.valid[horizon - 1..].fill(false);
        exact
    }

    /// Dynamics derivatives of the knots marked `exact` and residual Jacobians of every knot,
    /// split across the workers.
    fn derivatives(
        &mut self,
        task: &dyn Task,
        horizon: usize,
        exact: &[bool],
    ) -> Result<Vec<(Vec<f64>, Vec<f64>)>> {
        let (nx, nu, nr) = (self.nx(), self.dims.2, self.dims.4);
        let (eps, centered) = (self.settings.fd_eps, self.settings.fd_centered);
        let warmstart = self.settings.warmstart;
        let fd_b = self.control_jacobian.is_none();
        let nominal = &self.nominal;
        // per knot: (A, B, residual Jacobian wrt x, wrt u); A and B stay empty where reused
        let mut out: Vec<[Vec<f64>; 4]> = vec![Default::default(); horizon];
        on_workers(
            &mut self.workers,
            out.iter_mut().enumerate(),
            |sim, (t, slot)| {
                let (mut jx, mut ju) = (vec![0.0; nr * nx], vec![0.0; nr * nu]);
                sim.load_state(&nominal.states[t]);
                sim.kinematics();
                task.residual_jacobians(sim, nominal.states[t][0], &mut jx, &mut ju);
                let (mut a, mut b) = (Vec::new(), Vec::new());
                if exact.get(t) == Some(&true) {
                    a = vec![0.0; nx * nx];
                    sim.load_state(&nominal.states[t]);
                    if warmstart {
                        sim.set_warmstart(&nominal.qacc[t]);
                    }
                    let ctrl = &nominal.actions[t];
                    if fd_b {
                        b = vec![0.0; nx * nu];
                        sim.transition_fd(ctrl, eps, centered, &mut a, Some(&mut b));
                    } else {
                        sim.transition_fd(ctrl, eps, centered, &mut a, None);
                    }
                }
                *slot = [a, b, jx, ju];
                Ok(())
            },
        )?;
        let mut jac = Vec::with_capacity(horizon);
        for (t, [a, b, jx, ju]) in out.into_iter().enumerate() {
            if !a.is_empty() {
                self.a[t] = DMatrix::from_row_slice(nx, nx, &a);
            }
            if !b.is_empty() {
                self.b[t] = DMatrix::from_row_slice(nx, nu, &b);
            }
            jac.push((jx, ju));
        }
        Ok(jac)
    }

    /// Rolls out every line-search step in parallel; returns the index of the best candidate
    /// and its step size.
    fn line_search(&mut self, task: &dyn Task, horizon: usize) -> Result<(usize, f64)> {
        let n = self.settings.linesearch_steps;
        let alphas = self.alphas();
        let (nominal, gains, state, range) =
            (&self.nominal, &self.gains, &self.state, &self.ctrl_range);
        let model = self.workers[0].model().clone();
        let dims = (self.dims.0, self.dims.1, self.dims.3);
        let nx = self.nx();
        on_workers(
            &mut self.workers,
            self.candidates.iter_mut().take(n).enumerate(),
            |sim, (i, traj)| {
                let mut dx = vec![0.0; nx];
                traj.horizon = horizon;
                rollout(sim, task, state, range, traj, |t, x, u| {
                    u.copy_from_slice(&nominal.actions[t]);
                    state_difference(&model, dims, x, &nominal.states[t], &mut dx);
                    let du =
                        &gains.big_k[t] * DVector::from_column_slice(&dx) + &gains.k[t] * alphas[i];
                    for (a, d) in u.iter_mut().zip(du.iter()) {
                        *a += d;
                    }
                })
            },
        )?;
        let best = (0..n)
            .min_by(|&i, &j| {
                self.candidates[i]
                    .total
                    .total_cmp(&self.candidates[j].total)
            })
            .expect("n >= 1");
        Ok((best, alphas[best]))
    }

    fn snapshot(&self, horizon: usize) -> IlqgPolicy {
        IlqgPolicy {
            model: self.workers[0].model().clone(),
            times: self.nominal.states[..horizon]
                .iter()
                .map(|s| s[0])
                .collect(),
            states: self.nominal.states[..horizon].to_vec(),
            actions: self.nominal.actions[..horizon].to_vec(),
            gains: self.gains.big_k.clone(),
            ctrl_range: self.ctrl_range.clone(),
            dims: (self.dims.0, self.dims.1, self.dims.3),
        }
    }
}

impl Planner for Ilqg {
    fn allocate(&mut self, sim: &Sim, task: &dyn Task, max_horizon: usize) {
        let (nq, nv, nu, na) = sim.dims();
        let nr = task.residual_dim();
        self.dims = (nq, nv, nu, na, nr);
        self.dt = sim.timestep();
        self.ctrl_range = sim.ctrl_range();
        self.workers = (0..worker_count(self.settings.workers))
            .map(|_| sim.fork())
            .collect();
        self.apply_fd_solver();
        let sd = 1 + nq + nv + na;
        self.state = vec![0.0; sd];
        self.nominal = Trajectory::allocate(max_horizon, sd, nu, nr, nv);
        self.candidates = (0..self.settings.linesearch_steps)
            .map(|_| Trajectory::allocate(max_horizon, sd, nu, nr, nv))
            .collect();
        let nx = 2 * nv + na;
        self.a = vec![DMatrix::zeros(nx, nx); max_horizon];
        self.b = vec![DMatrix::zeros(nx, nu); max_horizon];
        self.reuse = Reuse {
            start: None,
            age: vec![0; max_horizon],
            contacts: vec![0; max_horizon],
            valid: vec![false; max_horizon],
        };
        self.control_jacobian = if self.settings.closed_form_b {
            sim.control_jacobian()
        } else {
            None
        };
        if let Some(cj) = &self.control_jacobian {
            for b in &mut self.b {
                for (i, &(row, gain)) in cj.iter().enumerate() {
                    b[(row, i)] = gain;
                }
            }
        }
    }

    fn reset(&mut self, horizon: usize, initial_action: Option<&[f64]>) {
        fill_plan(
            self.nominal.actions.iter_mut().take(horizon),
            initial_action,
        );
        self.policy = None;
        self.gains = Gains::default();
        // MJPC's initial regularisation and rate
        self.mu = 1.0;
        self.delta = 1.0;
        self.reuse.start = None;
    }

    fn set_state(&mut self, state: &[f64]) {
        self.state.copy_from_slice(state);
    }

    fn optimize_policy(&mut self, task: &dyn Task, horizon: usize) -> Result<IterStats> {
        check_horizon("ilqg", horizon, self.nominal.states.len())?;
        let t_start = Instant::now();
        let mut stats = IterStats::default();
        // 1. nominal rollout: the previous policy (with feedback) shifted to the new time
        let t0 = Instant::now();
        let previous = self.policy.clone();
        let (t_now, dt) = (self.state[0], self.dt);
        let open_loop: Vec<Vec<f64>> = self.nominal.actions[..horizon].to_vec();
        let range = self.ctrl_range.clone();
        self.nominal.horizon = horizon;
        let state = self.state.clone();
        let shifted =
            self.settings.shift_nominal && self.shift_nominal(task, horizon, previous.as_ref())?;
        stats.nominal_shifted = shifted;
        // the warm start; if it is unstable, hold its first action instead
        for hold in [false, true] {
            if shifted {
                break;
            }
            rollout(
                &mut self.workers[0],
                task,
                &state,
                &range,
                &mut self.nominal,
                |t, x, u| match &previous {
                    _ if hold => u.copy_from_slice(&open_loop[0]),
                    Some(p) => p.action(u, Some(x), t_now + t as f64 * dt),
                    None => u.copy_from_slice(&open_loop[t]),
                },
            )?;
            if !self.nominal.failed {
                break;
            }
        }
        stats.cost_before = self.nominal.total;
        stats.rollouts_s += t0.elapsed().as_secs_f64();

        // 2. derivatives
        let t1 = Instant::now();
        let skip = self.settings.derivative_skip;
        let exact = if skip > 0 {
            // nothing computed under the skip is kept for reuse
            self.reuse.start = None;
            Self::skip_schedule(horizon - 1, skip)
        } else {
            self.schedule_derivatives(horizon)
        };
        stats.knots_exact = exact.iter().filter(|&&e| e).count() as f64 / exact.len() as f64;
        let jac = self.derivatives(task, horizon, &exact)?;
        if skip > 0 {
            self.interpolate_derivatives(&exact);
        }
        stats.derivatives_s = t1.elapsed().as_secs_f64();
        let t2 = Instant::now();
        let grads = residual_gradients(
            task.terms(),
            &self.nominal.residuals[..horizon],
            &self.device,
        );
        let (nx, nu) = (self.nx(), self.dims.2);
        let costs: Vec<KnotCost> = (0..horizon)
            .map(|t| {
                knot_cost(
                    task.terms(),
                    &self.nominal.residuals[t],
                    &grads[t],
                    &jac[t].0,
                    &jac[t].1,
                    nx,
                    nu,
                )
            })
            .collect();
        stats.cost_derivatives_s = t2.elapsed().as_secs_f64();

        // 3. backward pass, raising μ until Q_uu is positive definite
        let t3 = Instant::now();
        let filter_rows = self.control_jacobian.clone();
        let filter = filter_rows.as_deref().map(|rows| FilterRows {
            dense: 2 * self.dims.1,
            rows,
        });
        // copies: the loop below raises μ through &mut self
        let (nominal_u, ranges) = (
            self.nominal.actions[..horizon].to_vec(),
            self.ctrl_range.clone(),
        );
        let limits = self.settings.box_qp.then_some(Limits {
            nominal: &nominal_u,
            range: &ranges,
        });
        let mut gains = None;
        for _ in 0..self.settings.regularization_retries {
            gains = backward_pass(
                &self.a[..horizon - 1],
                &self.b[..horizon - 1],
                &costs,
                self.mu,
                self.settings.regularization_type,
                filter,
                limits,
            );
            if gains.is_some() {
                break;
            }
            self.scale_mu(self.settings.regularization_factor);
        }
        stats.backward_s = t3.elapsed().as_secs_f64();
        let Some(gains) = gains else {
            // no positive-definite control step within the retries: keep the nominal
            stats.cost_after = stats.cost_before;
            stats.regularization = self.mu;
            self.policy = Some(self.snapshot(horizon));
            stats.total_s = t_start.elapsed().as_secs_f64();
            return Ok(stats);
        };
        self.gains = gains;

        // 4. line search; the best candidate is kept if it improves on the nominal, and
        // its surprise (actual over expected improvement, ΔV(α)) steers μ
        let t4 = Instant::now();
        let (best, alpha) = self.line_search(task, horizon)?;
        stats.rollouts_s += t4.elapsed().as_secs_f64();
        let dv = self.gains.dv;
        let expected = -alpha * (dv[0] + alpha * dv[1]) + 1e-16;
        let improvement = self.nominal.total - self.candidates[best].total;
        let z = (improvement / expected).clamp(0.0, 2.0);
        if improvement > 0.0 && z > 0.0 {
            std::mem::swap(&mut self.nominal, &mut self.candidates[best]);
            stats.step = alpha;
        } else {
            stats.step = 0.0;
            self.gains.k.iter_mut().for_each(|k| k.fill(0.0));
        }
        self.update_mu(
            if improvement.is_finite() { z } else { f64::NAN },
            stats.step,
        );
        stats.cost_after = self.nominal.total;
        stats.regularization = self.mu;
        self.policy = Some(self.snapshot(horizon));
        stats.total_s = t_start.elapsed().as_secs_f64();
        Ok(stats)
    }

    fn action_from_policy(&self, action: &mut [f64], state: Option<&[f64]>, time: f64) {
        match &self.policy {
            Some(p) => p.action(action, state, time),
            None => {
                let mut tmp = vec![0.0; action.len()];
                interpolate(
                    &self.nominal.actions[..self.nominal.horizon.max(1)],
                    self.state[0],
                    self.dt,
                    time,
                    &mut tmp,
                );
                action.copy_from_slice(&tmp);
            }
        }
    }

    fn policy(&self) -> Box<dyn Policy> {
        match &self.policy {
            Some(p) => Box::new(p.clone()),
            None => Box::new(IlqgPolicy {
                model: Arc::clone(self.workers[0].model()),
                times: vec![self.state[0]],
                states: vec![self.state.clone()],
                actions: vec![self.nominal.actions[0].clone()],
                gains: Vec::new(),
                ctrl_range: self.ctrl_range.clone(),
                dims: (self.dims.0, self.dims.1, self.dims.3),
            }),
        }
    }

    fn set_settings(&mut self, cfg: &PlannerConfig) -> bool {
        let PlannerConfig::Ilqg(new) = cfg else {
            return false;
        };
        let s = &self.settings;
        // these size the worker sims, the line-search candidates and B's storage
        if (new.workers, new.linesearch_steps, new.closed_form_b)
            != (s.workers, s.linesearch_steps, s.closed_form_b)
        {
            return false;
        }
        let fd_solver_changed = new.fd_solver_iterations != s.fd_solver_iterations;
        self.settings = new.clone();
        if fd_solver_changed {
            self.apply_fd_solver();
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// MJPC's step sizes: 1 down to the minimum, log-spaced, then 0.
    #[test]
    fn line_search_steps_are_log_spaced_then_zero() {
        let p = Ilqg::new(
            IlqgSettings::default(),
            crate::device::Backend::Flex.device(),
        )
        .unwrap();
        let a = p.alphas();
        let want = [
            1.0,
            10f64.powf(-0.75),
            10f64.powf(-1.5),
            10f64.powf(-2.25),
            1e-3,
            0.0,
        ];
        assert_eq!(a.len(), want.len());
        for (x, y) in a.iter().zip(want) {
            assert!((x - y).abs() < 1e-12, "{a:?}");
        }
    }

    /// The μ schedule by hand (factor 2): two good steps halve the rate and then μ twice
    /// (1 → 0.5 → 0.125), a poor one turns the rate up to 2 (0.25), a non-finite surprise
    /// multiplies it by 4 (→ 8, μ = 2), and μ never leaves [μ_min, μ_max].
    #[test]
    fn mu_follows_the_surprise_within_its_bounds() {
        let mut p = Ilqg::new(
            IlqgSettings::default(),
            crate::device::Backend::Flex.device(),
        )
        .unwrap();
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        p.update_mu(1.0, 1.0);
        assert!(
            close(p.mu, 0.5) && close(p.delta, 0.5),
            "{} {}",
            p.mu,
            p.delta
        );
        p.update_mu(0.9, 0.5);
        assert!(close(p.mu, 0.125) && close(p.delta, 0.25));
        p.update_mu(0.2, 0.1); // neither good nor poor: unchanged
        assert!(close(p.mu, 0.125));
        p.update_mu(0.05, 0.01);
        assert!(close(p.mu, 0.25) && close(p.delta, 2.0));
        p.update_mu(f64::NAN, 0.0);
        assert!(close(p.mu, 2.0) && close(p.delta, 8.0));
        for _ in 0..20 {
            p.update_mu(0.0, 0.0);
        }
        assert_eq!(p.mu, p.settings.regularization_max);
        for _ in 0..80 {
            p.update_mu(1.0, 1.0);
        }
        assert_eq!(p.mu, p.settings.regularization_min);
    }

    /// A pendulum on a filtered position servo, asked to hold its angle at 0.
    struct Hold;
    impl Task for Hold {
        fn terms(&self) -> &[envs::tasks::Term] {
            static TERMS: std::sync::OnceLock<Vec<envs::tasks::Term>> = std::sync::OnceLock::new();
            TERMS.get_or_init(|| {
                vec![envs::tasks::Term {
                    name: "angle".into(),
                    dim: 1,
                    weight: 1.0,
                    norm: envs::tasks::Norm::Quadratic,
                }]
            })
        }
        fn residual(&self, sim: &Sim, _time: f64, _ctrl: &[f64], r: &mut [f64]) {
            r[0] = sim.data().qpos()[0];
        }
        fn residual_jacobians(&self, _sim: &Sim, _time: f64, jx: &mut [f64], ju: &mut [f64]) {
            jx.fill(0.0);
            ju.fill(0.0);
            jx[0] = 1.0;
        }
    }

    fn pendulum() -> Sim {
        Sim::from_xml_string(
            "<mujoco><option timestep='0.02'/><worldbody><body><joint name='h' type='hinge' axis='0 1 0' damping='0.1'/>\
             <geom type='capsule' fromto='0 0 0 0.3 0 0' size='0.03' mass='1'/></body></worldbody>\
             <actuator><general joint='h' dyntype='filter' dynprm='0.05' gaintype='fixed' gainprm='5' biastype='affine' biasprm='0 -5 0' ctrllimited='true' ctrlrange='-2 2'/></actuator></mujoco>",
        )
        .unwrap()
    }

    /// The shifted nominal is the previous policy's rollout from the state the real system
    /// reached, and a state elsewhere is refused.
    #[test]
    fn shifted_nominal_equals_a_fresh_rollout_and_needs_the_predicted_state() {
        // one control step between iterations, and three (`plan_every = 3`)
        for d in [1usize, 3] {
            let mut real = pendulum();
            let mut sim_state = real.state();
            sim_state[1] = 0.4;
            real.set_state(&sim_state);
            let task = Hold;
            let h = 12;
            let mut p = Ilqg::new(
                IlqgSettings::default(),
                crate::device::Backend::Flex.autodiff(),
            )
            .unwrap();
            p.allocate(&real, &task, h);
            p.reset(h, None);
            p.set_state(&real.state());
            p.optimize_policy(&task, h).unwrap();
            let mut u = vec![0.0];
            for _ in 0..d {
                let s = real.state();
                p.action_from_policy(&mut u, Some(&s), s[0]);
                real.step(&u, 1).unwrap();
            }
            let s1 = real.state();
            // a fresh rollout of the previous policy from s1
            let previous = p.policy.clone().unwrap();
            let mut fresh = Trajectory::allocate(h, s1.len(), 1, 1, 1);
            let range = p.ctrl_range.clone();
            rollout(
                &mut p.workers[0],
                &task,
                &s1,
                &range,
                &mut fresh,
                |t, x, u| previous.action(u, Some(x), s1[0] + t as f64 * p.dt),
            )
            .unwrap();
            let mut far = s1.clone();
            far[1] += 0.01;
            p.set_state(&far);
            assert!(
                !p.shift_nominal(&task, h, Some(&previous)).unwrap(),
                "d = {d}: a state off the plan is refused"
            );
            p.set_state(&s1);
            assert!(
                !p.shift_nominal(&task, h, None).unwrap(),
                "d = {d}: no policy, no shift"
            );
            assert!(
                p.shift_nominal(&task, h, Some(&previous)).unwrap(),
                "d = {d}"
            );
            for t in 0..h {
                let e = p.nominal.states[t]
                    .iter()
                    .zip(&fresh.states[t])
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                assert!(e < 1e-6, "d = {d}, knot {t}: {e}");
                let du = (p.nominal.actions[t][0] - fresh.actions[t][0]).abs();
                assert!(du < 1e-6, "d = {d}, knot {t}: action off by {du}");
            }
            assert!((p.nominal.total - fresh.total).abs() < 1e-6 * fresh.total.max(1.0));
        }
    }

    /// A planner whose schedule can be driven by hand: 10 knots of 0.1 s, A_t tagged by the
    /// time of the knot it was computed for (A[0, 0] = that time).
    fn planner(reuse: bool) -> Ilqg {
        let settings = IlqgSettings {
            derivative_reuse: reuse,
            exact_knots: 2,
            max_reuse_age: 3,
            ..IlqgSettings::default()
        };
        let mut p = Ilqg::new(settings, crate::device::Backend::Flex.device()).unwrap();
        let h = 10;
        p.dt = 0.1;
        p.state = vec![0.0];
        p.nominal = Trajectory::allocate(h, 1, 1, 1, 1);
        p.a = vec![DMatrix::zeros(1, 1); h];
        p.b = vec![DMatrix::zeros(1, 1); h];
        p.reuse = Reuse {
            start: None,
            age: vec![0; h],
            contacts: vec![0; h],
            valid: vec![false; h],
        };
        p
    }

    /// One control step later: schedule, then "compute" the exact knots by tagging them.
    fn iterate(p: &mut Ilqg, time: f64) -> Vec<bool> {
        p.state[0] = time;
        let exact = p.schedule_derivatives(10);
        for (t, &e) in exact.iter().enumerate() {
            if e {
                p.a[t][(0, 0)] = time + t as f64 * p.dt;
            }
        }
        exact
    }

    /// The schedule: everything on the first iteration; then the first `exact_knots`, the
    /// new last knot and any knot whose contacts changed, the rest reused time-aligned (old
    /// knot t+1 for new knot t) until `max_reuse_age`; a reset forgets everything; without
    /// reuse every knot is exact.
    #[test]
    fn derivative_schedule_reuses_time_aligned_knots_until_contacts_change_or_they_age() {
        let mut p = planner(true);
        assert!(
            iterate(&mut p, 0.0).iter().all(|&e| e),
            "first iteration: all exact"
        );
        // exact: the first 2 knots, the new last one and those of `ts`
        let at = |ts: &[usize]| {
            (0..9)
                .map(|t| t < 2 || t == 8 || ts.contains(&t))
                .collect::<Vec<_>>()
        };
        // every A is the one of its own time, computed now or reused from before
        let own_times = |p: &Ilqg, t0: f64| {
            for t in 0..9 {
                let time = t0 + t as f64 * 0.1;
                assert!(
                    (p.a[t][(0, 0)] - time).abs() < 1e-12,
                    "knot {t}: {}",
                    p.a[t]
                );
            }
        };
        assert_eq!(iterate(&mut p, 0.1), at(&[]));
        own_times(&p, 0.1);
        // a contact appears at knot 5 (and moves along with time): recomputed there only
        p.nominal.contacts[5] = 7;
        assert_eq!(iterate(&mut p, 0.2), at(&[5]));
        p.nominal.contacts.fill(0);
        p.nominal.contacts[4] = 7;
        assert_eq!(iterate(&mut p, 0.3), at(&[]));
        // used at ages 1, 2, 3, then recomputed: the knots 2 and 4 of now came from the
        // first iteration, knot 3 from the contact's recomputation
        p.nominal.contacts.fill(0);
        p.nominal.contacts[3] = 7;
        assert_eq!(iterate(&mut p, 0.4), at(&[2, 4]));
        own_times(&p, 0.4);
        for t in 0..9 {
            assert!(p.reuse.age[t] <= 3, "knot {t} is {} old", p.reuse.age[t]);
        }
        p.reset(10, None);
        assert!(
            iterate(&mut p, 0.4).iter().all(|&e| e),
            "after a reset: all exact"
        );
        let mut q = planner(false);
        iterate(&mut q, 0.0);
        assert!(
            iterate(&mut q, 0.1).iter().all(|&e| e),
            "no reuse: all exact"
        );
    }

    /// Derivative skip: every third knot and the last are computed, the others are the
    /// straight line between their neighbours (a derivative linear in time comes back
    /// exactly); B in closed form is left alone.
    #[test]
    fn derivative_skip_computes_every_nth_knot_and_interpolates_the_rest() {
        let exact = Ilqg::skip_schedule(9, 2);
        let at: Vec<usize> = (0..9).filter(|&t| exact[t]).collect();
        assert_eq!(at, [0, 3, 6, 8]);
        assert!(
            Ilqg::skip_schedule(9, 0).iter().all(|&e| e),
            "skip 0: every knot"
        );
        let mut p = planner(false);
        let time = |t: usize| 0.5 + 0.1 * t as f64;
        for &t in &at {
            p.a[t][(0, 0)] = time(t);
            p.b[t][(0, 0)] = -time(t);
        }
        p.interpolate_derivatives(&exact);
        for t in 0..9 {
            assert!(
                (p.a[t][(0, 0)] - time(t)).abs() < 1e-12,
                "A at knot {t}: {}",
                p.a[t]
            );
            assert!(
                (p.b[t][(0, 0)] + time(t)).abs() < 1e-12,
                "B at knot {t}: {}",
                p.b[t]
            );
        }
        p.control_jacobian = Some(vec![(0, 0.25)]);
        p.b.iter_mut().for_each(|b| b[(0, 0)] = 0.25);
        p.interpolate_derivatives(&exact);
        assert!(
            p.b.iter().all(|b| b[(0, 0)] == 0.25),
            "closed-form B untouched"
        );
    }
}
