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
    /// Dynamics derivatives only at every `(derivative_skip + 1)`-th knot (and the last),
    /// linearly interpolated in between (MJPC's derivative skip); 0 = every knot.
    pub derivative_skip: usize,
    /// Worker threads for derivatives and rollouts (0 = every core).
    pub workers: usize,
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
            derivative_skip: 0,
            workers: 0,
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
        c.range("derivative_skip", self.derivative_skip, 0, 64);
        c.range("workers", self.workers, 0, 256);
    }
}
