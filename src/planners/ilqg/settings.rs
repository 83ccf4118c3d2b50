//! iLQG settings: every hyperparameter, with its default.
use serde::{Deserialize, Serialize};

use crate::config::Checks;

/// How the regularisation `μ` enters the control step (Tassa et al. 2012, eq. 10).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Regularization {
    /// `Q_uu + μI`.
    Control,
    /// `Q_uu + μBᵀB`, `Q_ux + μBᵀA`: μ on the next state's value (MJPC's default).
    StateControl,
}

/// iLQG (iLQR) hyperparameters (Tassa et al. 2012; MJPC's defaults where it has one).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IlqgSettings {
    /// Line-search candidates rolled out in parallel: step sizes log-spaced from 1 down to
    /// `linesearch_min_step` and a last one of 0 (the nominal with feedback), as MJPC.
    pub linesearch_steps: usize,
    /// Smallest non-zero line-search step (MJPC: 1e-3).
    pub linesearch_min_step: f64,
    /// How `μ` enters the control step (MJPC's default: state-control).
    pub regularization_type: Regularization,
    /// Smallest regularisation `μ_min` (MJPC: 1e-6).
    pub regularization_min: f64,
    /// Largest regularisation (MJPC: 1e6).
    pub regularization_max: f64,
    /// Factor of the μ schedule (MJPC: 2): raised by it per failed backward pass and after
    /// an insufficient step, lowered after a good one, by the surprise `actual / expected`
    /// improvement (Tassa 2012 II.F as MJPC implements it).
    pub regularization_factor: f64,
    /// Backward-pass retries with raised μ before the iteration gives up (MJPC: 5).
    pub regularization_retries: usize,
    /// Finite-difference step of `mjd_transitionFD`.
    pub fd_eps: f64,
    /// Centred (true) or forward (false) differences for the dynamics derivatives.
    pub fd_centered: bool,
    /// Newton iterations of each finite-difference solve, as MJPC runs them: from the knot's
    /// warm start with tolerance 0, so the centre and every perturbed solve stop alike (MJPC:
    /// 1). 0: the model's own solver settings, each solve to its tolerance.
    pub fd_solver_iterations: usize,
    /// MJPC's derivative skip: A, B computed at every `derivative_skip + 1`-th knot (and the
    /// last), linearly interpolated in between. 0: every knot. Not with `derivative_reuse`.
    pub derivative_skip: usize,
    /// Reuse the previous iteration's dynamics derivatives, time-aligned (its knot t+1 for
    /// this knot t in sync mode), where the dynamics cannot have changed much: never at the
    /// first `exact_knots`, nor where the nominal's contact set differs from the one they
    /// were computed at, nor once they are `max_reuse_age` iterations old. False: every
    /// knot exactly, every iteration.
    pub derivative_reuse: bool,
    /// Knots from the start whose derivatives are always computed (their feedback is
    /// applied next).
    pub exact_knots: usize,
    /// Iterations a reused derivative may age before it is recomputed.
    pub max_reuse_age: usize,
    /// Worker threads for derivatives and rollouts (0 = every core).
    pub workers: usize,
    /// Warm-start each knot's finite-difference solves from that knot's `qacc` in the
    /// nominal rollout (exact up to solver tolerance); false: whatever the worker last held.
    pub warmstart: bool,
    /// Fill B in closed form where the model makes it known (filter actuators:
    /// [`envs::Sim::control_jacobian`]) and skip the control perturbations; false: always
    /// by finite differences.
    pub closed_form_b: bool,
    /// Solve the control step as a box QP so that `ū + k` respects the control limits and
    /// `K` acts on the free controls only (Tassa et al. 2014; MJPC); false: unconstrained
    /// Newton step, controls clamped in the rollout.
    pub box_qp: bool,
    /// When the state is where the nominal said it would be one knot on (sync mode), take
    /// the nominal shifted by one knot instead of rolling the previous policy out afresh.
    pub shift_nominal: bool,
}

impl Default for IlqgSettings {
    fn default() -> Self {
        Self {
            linesearch_steps: 6,
            linesearch_min_step: 1e-3,
            regularization_type: Regularization::StateControl,
            regularization_min: 1e-6,
            regularization_max: 1e6,
            regularization_factor: 2.0,
            regularization_retries: 5,
            fd_eps: 1e-6,
            fd_centered: false,
            fd_solver_iterations: 0,
            derivative_skip: 0,
            derivative_reuse: true,
            exact_knots: 9,
            max_reuse_age: 3,
            workers: 0,
            warmstart: true,
            closed_form_b: true,
            box_qp: true,
            shift_nominal: true,
        }
    }
}

impl IlqgSettings {
    /// `fd_solver_iterations` as [`envs::Sim::set_fd_solver_iterations`] takes it (0: none).
    pub fn fd_solver(&self) -> Option<usize> {
        (self.fd_solver_iterations > 0).then_some(self.fd_solver_iterations)
    }

    /// Range checks (keys under `section`).
    pub fn validate(&self, c: &mut Checks) {
        c.range("linesearch_steps", self.linesearch_steps, 2, 64);
        c.require(
            self.linesearch_min_step > 0.0 && self.linesearch_min_step < 1.0,
            "linesearch_min_step",
            self.linesearch_min_step,
            "a number in (0, 1)",
        );
        c.range(
            "regularization_retries",
            self.regularization_retries,
            1,
            100,
        );
        c.positive("regularization_min", self.regularization_min);
        c.require(
            self.regularization_max > self.regularization_min,
            "regularization_max",
            self.regularization_max,
            "a number > regularization_min",
        );
        c.require(
            self.regularization_factor > 1.0,
            "regularization_factor",
            self.regularization_factor,
            "a number > 1",
        );
        c.range("fd_eps", self.fd_eps, 1e-12, 1e-1);
        c.range("fd_solver_iterations", self.fd_solver_iterations, 0, 1000);
        c.range("derivative_skip", self.derivative_skip, 0, 10_000);
        c.require(
            !(self.derivative_reuse && self.derivative_skip > 0),
            "derivative_skip",
            self.derivative_skip,
            "0 while derivative_reuse = true (one derivative schedule at a time)",
        );
        c.range("exact_knots", self.exact_knots, 1, 10_000);
        c.range("max_reuse_age", self.max_reuse_age, 1, 10_000);
        c.range("workers", self.workers, 0, 256);
    }
}
