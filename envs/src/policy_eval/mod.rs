//! Policy-evaluation benchmarks of thesis ch. 3.6.1 / appendix A.2: a fixed policy, a dataset
//! of its transitions and the true value function `V^π` on a set of evaluation states.
//!
//! - [`tsitsiklis`]: the three-state triangle of Tsitsiklis & Van Roy (1997) with its spiral
//!   scalar-parameter value function (A.2.1, eq. A.27-A.29).
//! - [`puddle`]: Puddle World (Boyan & Moore 1995), random up/down policy.
//! - [`mountain_car`]: gym's Mountain Car, bang-bang policy along the velocity.
//! - [`lq_pendulum`]: the linearised n-link pendulum (Dann et al. 2014), a linear-quadratic
//!   MDP whose values are exact (Riccati + Lyapunov equations).
//! - [`ground_truth`]: Monte Carlo values on a grid, deterministic and parallel across cores.
//!
//! Everything is plain `f32`/`f64` (no burn): the root crate turns [`Transitions`] into tensors.
pub mod ground_truth;
pub mod lq_pendulum;
pub mod mountain_car;
pub mod puddle;
pub mod tsitsiklis;

pub use ground_truth::{grid_states, monte_carlo_values};
pub use lq_pendulum::{LqPendulum, LqPendulumConfig};
pub use puddle::PuddleWorld;

/// A dataset of transitions `(s, r, s', terminal)`, row-major observations.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Transitions {
    /// Observation size.
    pub obs_dim: usize,
    /// `(n, obs_dim)` observations.
    pub obs: Vec<f32>,
    /// `(n)` rewards.
    pub reward: Vec<f32>,
    /// `(n, obs_dim)` next observations.
    pub next_obs: Vec<f32>,
    /// `(n)` 1.0 where `s'` is terminal (no bootstrap), else 0.0.
    pub terminal: Vec<f32>,
}

impl Transitions {
    /// An empty dataset of `obs_dim`-dimensional observations.
    pub fn new(obs_dim: usize) -> Self {
        Self {
            obs_dim,
            ..Default::default()
        }
    }
    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.reward.len()
    }
    /// No transitions.
    pub fn is_empty(&self) -> bool {
        self.reward.is_empty()
    }
    /// Appends one transition.
    pub fn push(&mut self, obs: &[f32], reward: f64, next_obs: &[f32], terminal: bool) {
        debug_assert_eq!(obs.len(), self.obs_dim);
        debug_assert_eq!(next_obs.len(), self.obs_dim);
        self.obs.extend_from_slice(obs);
        self.reward.push(reward as f32);
        self.next_obs.extend_from_slice(next_obs);
        self.terminal.push(if terminal { 1.0 } else { 0.0 });
    }
}

/// A task's evaluation set: observations (as the learner sees them) and `V^π` there.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalSet {
    /// Observation size.
    pub obs_dim: usize,
    /// `(m, obs_dim)` observations.
    pub obs: Vec<f32>,
    /// `(m)` true values.
    pub values: Vec<f64>,
}

/// Maps `x` in `[lo, hi]` to `[-1, 1]` (A.2.2: observations are normalised to [-1, +1]).
pub fn normalise(x: f64, lo: f64, hi: f64) -> f32 {
    (2.0 * (x - lo) / (hi - lo) - 1.0) as f32
}
