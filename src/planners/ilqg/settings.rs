//! iLQG settings: every hyperparameter, with its default.
use serde::{Deserialize, Serialize};

use crate::config::Checks;

/// iLQG (iLQR) hyperparameters (Tassa et al. 2012; MJPC's defaults where it has one).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IlqgSettings {
    /// Line-search step sizes tried in parallel: `α = 1, β, β², ...` (this many).
    pub linesearch_steps: usize,
    /// Ratio `β` between consecutive line-search steps.
    pub linesearch_ratio: f64,
    /// Smallest regularisation `μ_min`; below it `μ` snaps to 0.
    pub regularization_min: f64,
    /// Largest regularisation; the iteration fails beyond it.
    pub regularization_max: f64,
    /// Growth factor `Δ0` of the regularisation schedule (Tassa 2012, section II.F).
    pub regularization_factor: f64,
    /// Finite-difference step of `mjd_transitionFD`.
    pub fd_eps: f64,
    /// Centred (true) or forward (false) differences for the dynamics derivatives.
    pub fd_centered: bool,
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
}

impl Default for IlqgSettings {
    fn default() -> Self {
        Self {
            linesearch_steps: 6,
            linesearch_ratio: 0.5,
            regularization_min: 1e-6,
            regularization_max: 1e8,
            regularization_factor: 1.6,
            fd_eps: 1e-6,
            fd_centered: false,
            derivative_reuse: false,
            exact_knots: 6,
            max_reuse_age: 4,
            workers: 0,
            warmstart: true,
            closed_form_b: true,
            box_qp: true,
        }
    }
}

impl IlqgSettings {
    /// Range checks (keys under `section`).
    pub fn validate(&self, c: &mut Checks) {
        c.range("linesearch_steps", self.linesearch_steps, 1, 64);
        c.require(
            self.linesearch_ratio > 0.0 && self.linesearch_ratio < 1.0,
            "linesearch_ratio",
            self.linesearch_ratio,
            "a number in (0, 1)",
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
        c.range("exact_knots", self.exact_knots, 1, 10_000);
        c.range("max_reuse_age", self.max_reuse_age, 1, 10_000);
        c.range("workers", self.workers, 0, 256);
    }
}
