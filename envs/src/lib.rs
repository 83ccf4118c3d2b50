//! Environments for embodied, behind one gymnasium-style [`Env`] trait.
//!
//! # Crate map
//! - [`spaces`]: [`BoxSpace`], [`DiscreteSpace`] and the [`Space`] enum, with `contains` checks.
//! - [`Env`], [`Step`], [`EnvError`]: the interface every environment implements.
//! - [`checker`]: [`check_env`], an SB3-style conformance check run over every env in tests.
//! - [`corridor_maze`]: CorridorMaze (thesis B.3.1), the controlled domain of APES.
//! - [`cubestack`]: CubeStack (thesis B.3.1), APES' robotic domain: a mocap gripper stacking
//!   four cubes of distinct masses, with a scripted expert.
//! - [`sim`]: [`Sim`], MuJoCo model loading and stepping with typed errors and warnings.
//! - [`mountain_car`]: `MountainCarContinuous-v0`, gym's exact dynamics, pure Rust.
//! - [`policy_eval`]: policy-evaluation benchmarks with ground-truth values (thesis A.2).
//! - [`cartpole`]: the MuJoCo cart-pole (dm_control dimensions), swing-up with an optional
//!   sparse reward (thesis eq. A.30).
//! - [`humanoid`]: Gym's Humanoid-v3 on MuJoCo (dense) and the thesis' sparse variant (A.3.3).
//! - [`motion`]: reference motions (MJPC keyframe XML, CSV) for tracking.
//! - [`tasks`]: tasks as weighted residuals (MPC), e.g. motion tracking (thesis eq. 5.3).
//! - [`assets`]: paths of the bundled MJCF files in `envs/assets/`.
//!
//! # Why not burn's `rl::Environment`
//! burn 0.22's `rl` feature has an `Environment` trait whose state/action are burn-agnostic
//! generics and a `TransitionBuffer` of tensors. This crate deliberately has no burn
//! dependency (observations become tensors only in the root crate, so planners and MPC code
//! can use the envs without pulling in a tensor library), and our envs need things that trait
//! lacks: observation/action space bounds with `contains` checks, per-env reseeding in
//! `reset(Some(seed))`, named reward terms, and typed simulation errors (MuJoCo warnings)
//! instead of panics. The `terminated`/`truncated` split is the same as burn's.
#![warn(missing_docs)]

pub mod assets;
pub mod cartpole;
pub mod checker;
pub mod corridor_maze;
pub mod cubestack;
pub mod humanoid;
pub mod motion;
pub mod mountain_car;
pub mod policy_eval;
pub mod sim;
pub mod spaces;
pub mod tasks;

pub use cartpole::{Cartpole, CartpoleConfig, CartpoleReward};
pub use checker::check_env;
pub use corridor_maze::{CorridorMaze, CorridorMazeConfig, CorridorReward};
pub use cubestack::{CubeStack, CubeStackConfig};
pub use humanoid::{Humanoid, HumanoidConfig, HumanoidReward};
pub use motion::{Motion, MotionError};
pub use mountain_car::MountainCarContinuous;
pub use sim::{Sim, SimError};
pub use spaces::{BoxSpace, DiscreteSpace, Space};

/// The outcome of one [`Env::step`].
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// Observation after the step (on truncation: the real final observation).
    pub obs: Vec<f32>,
    /// Scalar reward of the transition.
    pub reward: f64,
    /// The MDP reached a terminal state: do not bootstrap.
    pub terminated: bool,
    /// The episode was cut by a time limit: bootstrap from `obs`.
    pub truncated: bool,
    /// Named reward terms (logged as-is), e.g. `("ctrl_cost", -0.01)`.
    pub info: Vec<(&'static str, f64)>,
}

/// Errors an environment can return.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// The action is not in the action space.
    #[error("action {action:?} is not in the action space {space}")]
    InvalidAction {
        /// The offending action.
        action: Vec<f32>,
        /// The space, formatted.
        space: String,
    },
    /// `step` was called before `reset` or after the episode ended.
    #[error("step() called {0}; call reset() first")]
    NeedsReset(&'static str),
    /// The physics simulation failed.
    #[error(transparent)]
    Sim(#[from] SimError),
}

/// What an environment is: its name, its observation and action spaces and its time limit.
#[derive(Clone, Debug)]
pub struct EnvSpec {
    /// Short identifier, e.g. `MountainCarContinuous-v0`.
    pub id: String,
    /// Every observation is `contains`-ed in it.
    pub observation: Space,
    /// `step` rejects actions outside it with [`EnvError::InvalidAction`]; a discrete action
    /// is passed as one element holding the index.
    pub action: Space,
    /// Episode length limit in steps, after which `truncated` is set.
    pub max_episode_steps: usize,
}

/// A gymnasium-style environment: plain `f32` buffers, no tensors.
pub trait Env {
    /// Short identifier, e.g. `MountainCarContinuous-v0`.
    fn id(&self) -> &str {
        &self.spec().id
    }
    /// The name, the spaces and the time limit.
    fn spec(&self) -> &EnvSpec;
    /// The observation space; every observation is `contains`-ed in it.
    fn observation_space(&self) -> &Space {
        &self.spec().observation
    }
    /// The action space; `step` rejects actions outside it with [`EnvError::InvalidAction`].
    /// A discrete action is passed as one element holding the index.
    fn action_space(&self) -> &Space {
        &self.spec().action
    }
    /// Episode length limit in steps, after which `truncated` is set.
    fn max_episode_steps(&self) -> usize {
        self.spec().max_episode_steps
    }
    /// Start an episode; `Some(seed)` reseeds the env's own RNG first.
    fn reset(&mut self, seed: Option<u64>) -> Result<Vec<f32>, EnvError>;
    /// One control step. `terminated`: the MDP ended; `truncated`: time limit.
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError>;
}

/// The bookkeeping every env keeps about its episode: started, steps taken, ended.
#[derive(Clone, Debug, Default)]
pub struct EpisodeClock {
    steps: usize,
    started: bool,
    done: bool,
}

impl EpisodeClock {
    /// A new episode (`reset`).
    pub fn start(&mut self) {
        *self = Self {
            started: true,
            ..Self::default()
        };
    }
    /// What `step` checks first: an episode is running and `action` lies in `space`.
    pub fn check(&self, space: &Space, action: &[f32]) -> Result<(), EnvError> {
        check_step(self.started, self.done, space, action)
    }
    /// Counts a step that `terminated` or not; returns whether the time `limit` truncates it.
    pub fn tick(&mut self, terminated: bool, limit: usize) -> bool {
        self.steps += 1;
        let truncated = !terminated && self.steps >= limit;
        self.done = terminated || truncated;
        truncated
    }
    /// Steps taken in this episode.
    pub fn steps(&self) -> usize {
        self.steps
    }
}

/// What every env's `reset` starts with: `Some(seed)` reseeds the env's RNG.
pub fn reseed(rng: &mut rand::rngs::StdRng, seed: Option<u64>) {
    if let Some(s) = seed {
        *rng = rand::SeedableRng::seed_from_u64(s);
    }
}

/// The checks every env's `step` starts with: an episode is running (`started` and not
/// `done`) and `action` lies in `space`.
pub fn check_step(
    started: bool,
    done: bool,
    space: &Space,
    action: &[f32],
) -> Result<(), EnvError> {
    if !started {
        return Err(EnvError::NeedsReset("before the first reset"));
    }
    if done {
        return Err(EnvError::NeedsReset("after the episode ended"));
    }
    check_action(space, action)
}

/// Checks `action` against `space`, the error every env's `step` returns for a bad action.
pub fn check_action(space: &Space, action: &[f32]) -> Result<(), EnvError> {
    if space.contains(action) {
        Ok(())
    } else {
        Err(EnvError::InvalidAction {
            action: action.to_vec(),
            space: space.to_string(),
        })
    }
}
