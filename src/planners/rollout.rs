//! Trajectories and rollouts shared by the planners.
use anyhow::Result;
use envs::tasks::Task;
use envs::Sim;

/// A planned trajectory of `horizon` knots.
#[derive(Clone, Debug, Default)]
pub struct Trajectory {
    /// Knots.
    pub horizon: usize,
    /// States `[time, qpos, qvel, act]` // (horizon, 1 + nq + nv + na)
    pub states: Vec<Vec<f64>>,
    /// Actions // (horizon, nu); the last knot repeats the one before (terminal cost only)
    pub actions: Vec<Vec<f64>>,
    /// Residuals // (horizon, dim_r)
    pub residuals: Vec<Vec<f64>>,
    /// Accelerations computed at each knot // (horizon, nv): the warm start of that knot's
    /// derivative solves
    pub qacc: Vec<Vec<f64>>,
    /// Contact set of each knot ([`Sim::contact_signature`]) // (horizon)
    pub contacts: Vec<u64>,
    /// Cost per knot // (horizon)
    pub costs: Vec<f64>,
    /// Sum of `costs`.
    pub total: f64,
    /// Whether the rollout became unstable (its cost is then +inf).
    pub failed: bool,
}

impl Trajectory {
    /// Buffers for `horizon` knots.
    pub fn allocate(horizon: usize, state_dim: usize, nu: usize, nr: usize, nv: usize) -> Self {
        Self {
            horizon,
            qacc: vec![vec![0.0; nv]; horizon],
            contacts: vec![0; horizon],
            states: vec![vec![0.0; state_dim]; horizon],
            actions: vec![vec![0.0; nu]; horizon],
            residuals: vec![vec![0.0; nr]; horizon],
            costs: vec![0.0; horizon],
            total: 0.0,
            failed: false,
        }
    }
}

/// Simulates `traj.horizon` knots from `start`, taking each action from `policy(k, state,
/// action)` (which may read the state to apply feedback) and clamping it to `ctrl_range`,
/// and records states, actions, residuals and costs. The terminal knot repeats the last action.
pub fn rollout(
    sim: &mut Sim,
    task: &dyn Task,
    start: &[f64],
    ctrl_range: &[[f64; 2]],
    traj: &mut Trajectory,
    policy: impl FnMut(usize, &[f64], &mut [f64]),
) -> Result<()> {
    sim.load_state(start);
    // a fixed warm start for the first solve: what the worker last simulated would make the
    // plan depend on how the rollouts were dealt to the workers (their number)
    sim.clear_warmstart();
    continue_rollout(sim, task, ctrl_range, traj, 0, policy)
}

/// [`rollout`] from knot `k0` of `traj`, whose earlier knots (states, actions, costs) are
/// kept; the simulation must hold knot `k0`'s state. The policy sees the action already in
/// the trajectory at each knot and may leave it.
pub fn continue_rollout(
    sim: &mut Sim,
    task: &dyn Task,
    ctrl_range: &[[f64; 2]],
    traj: &mut Trajectory,
    k0: usize,
    mut policy: impl FnMut(usize, &[f64], &mut [f64]),
) -> Result<()> {
    traj.failed = false;
    traj.total = traj.costs[..k0].iter().sum();
    let h = traj.horizon;
    for k in k0..h {
        sim.read_state(&mut traj.states[k]);
        if k + 1 < h {
            let (states, actions) = (&traj.states, &mut traj.actions);
            policy(k, &states[k], &mut actions[k]);
            for (u, r) in actions[k].iter_mut().zip(ctrl_range) {
                *u = u.clamp(r[0], r[1]);
            }
        } else if k > 0 {
            let last = traj.actions[k - 1].clone();
            traj.actions[k].copy_from_slice(&last);
        }
        sim.step1(&traj.actions[k]);
        traj.contacts[k] = sim.contact_signature();
        let time = traj.states[k][0];
        task.residual(sim, time, &traj.actions[k], &mut traj.residuals[k]);
        traj.costs[k] = task.cost(&traj.residuals[k]);
        traj.total += traj.costs[k];
        if k + 1 < h {
            if sim.step2().is_err() {
                traj.failed = true;
                traj.total = f64::INFINITY;
                return Ok(());
            }
            // step2 computed this knot's acceleration (integration leaves qacc alone)
            traj.qacc[k].copy_from_slice(sim.qacc());
        }
    }
    if !traj.total.is_finite() {
        traj.failed = true;
        traj.total = f64::INFINITY;
    }
    Ok(())
}

/// Linear interpolation of a knot sequence `values` (at `t0 + k·dt`) at time `t`, clamped at
/// both ends.
pub fn interpolate(values: &[Vec<f64>], t0: f64, dt: f64, t: f64, out: &mut [f64]) {
    let n = values.len();
    if n == 0 {
        return;
    }
    // a plan whose knots all sit at one time (a fresh planner's) holds its first knot: 0/0
    // would make every action NaN
    let x = if dt > 0.0 {
        ((t - t0) / dt).clamp(0.0, (n - 1) as f64)
    } else {
        0.0
    };
    let i = (x.floor() as usize).min(n - 1);
    let j = (i + 1).min(n - 1);
    let w = x - i as f64;
    for (o, (a, b)) in out.iter_mut().zip(values[i].iter().zip(&values[j])) {
        *o = a + w * (b - a);
    }
}

/// Sets every row of a plan to `initial` (or to zero): what a planner's `reset` does.
pub fn fill_plan<'a>(rows: impl IntoIterator<Item = &'a mut Vec<f64>>, initial: Option<&[f64]>) {
    for r in rows {
        match initial {
            Some(a) => r.copy_from_slice(a),
            None => r.fill(0.0),
        }
    }
}

/// Runs `f(sim, item)` for every item, the items dealt round-robin to the worker sims, one
/// scoped thread per worker (how every planner parallelises derivatives and rollouts).
pub fn on_workers<T: Send>(
    workers: &mut [Sim],
    items: impl IntoIterator<Item = T>,
    f: impl Fn(&mut Sim, T) -> Result<()> + Sync,
) -> Result<()> {
    let n = workers.len().max(1);
    let mut chunks: Vec<Vec<T>> = (0..n).map(|_| Vec::new()).collect();
    for (i, item) in items.into_iter().enumerate() {
        chunks[i % n].push(item);
    }
    let f = &f;
    std::thread::scope(|scope| {
        let handles: Vec<_> = workers
            .iter_mut()
            .zip(chunks)
            .map(|(sim, chunk)| {
                scope.spawn(move || chunk.into_iter().try_for_each(|it| f(sim, it)))
            })
            .collect();
        handles
            .into_iter()
            .try_for_each(|h| h.join().expect("planner worker panicked"))
    })
}

/// The error a planner returns for a horizon it was not allocated for.
pub fn check_horizon(planner: &str, horizon: usize, allocated: usize) -> Result<()> {
    if horizon < 2 || horizon > allocated {
        anyhow::bail!(
            "{planner}: horizon {horizon} outside [2, {allocated}] (allocate a longer one)"
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Linear between knots, clamped outside, and a zero-length grid (a fresh sampling
    /// planner's all-zero knot times) holds the first knot instead of returning NaN.
    #[test]
    fn interpolate_is_linear_clamped_and_finite_on_a_degenerate_grid() {
        let v = vec![vec![0.0, 10.0], vec![2.0, 20.0], vec![4.0, 40.0]];
        let mut out = [0.0; 2];
        interpolate(&v, 1.0, 0.5, 1.25, &mut out);
        assert_eq!(out, [1.0, 15.0]);
        interpolate(&v, 1.0, 0.5, 9.0, &mut out);
        assert_eq!(out, [4.0, 40.0]);
        interpolate(&v, 1.0, 0.5, -3.0, &mut out);
        assert_eq!(out, [0.0, 10.0]);
        interpolate(&v, 0.0, 0.0, 0.0, &mut out);
        assert_eq!(out, [0.0, 10.0]);
    }
}
