//! APES (thesis chapter 4, appendix B.2–B.3): hierarchical KL-regularised RL whose
//! high-level prior reads its history through a learned information-gating mask.
//!
//! The pieces are domain-free; a domain brings an env with an expert ([`ExpertEnv`]) and the
//! configs that say what each module reads ([`inputs::InputSpec`]):
//! - [`inputs`]: each module's input (history slots, observation slices), the fixed masks;
//! - [`model`]: `π = πH πL`, the priors, the latent-marginalised densities;
//! - [`episodes`]: whole-episode replay and batches;
//! - [`bc`]: stage 1, BC with DAgger distilling every prior from one policy (eq. 4.6);
//! - [`export`]: priors as checkpoints with a manifest, and their checked import;
//! - [`retrace`]: the critic targets (eq. B.8–B.9);
//! - [`transfer`]: stage 2, KL-regularised transfer RL (eq. 4.4) for every variant of table B.2.
pub mod bc;
pub mod episodes;
pub mod export;
pub mod inputs;
pub mod model;
pub mod retrace;
pub mod transfer;

use envs::{CorridorMaze, CorridorMazeConfig, CubeStack, CubeStackConfig, Env, Space};
use models::ActionBox;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

/// An env with an expert to imitate (B.3.3's "noisy expert controller") and a known best
/// return.
pub trait ExpertEnv: Env + Send {
    /// The expert's action in the current state.
    fn expert_action(&self, rng: &mut StdRng) -> Vec<f32>;
    /// The expert's action without its noise (the centre its actions scatter around).
    fn expert_mean_action(&self) -> Vec<f32>;
    /// The most a policy can earn in one episode.
    fn max_return(&self) -> f64;
    /// The current episode's task as a short label (CubeStack: the cube order, e.g. `0-2`),
    /// empty where every episode has the same task: what per-task results group by.
    fn task(&self) -> String {
        String::new()
    }
    /// The phase of the expert's plan in the current state (CubeStack's 1..=6), `None` for an
    /// env whose expert has no phases: what per-phase errors group by.
    fn phase(&self) -> Option<u8> {
        None
    }
    /// The MuJoCo scene to draw at each step of a rollout, and the points whose paths the
    /// rollout figure draws (figure 4.6); `None` for envs without a 3D scene.
    fn scene(&self) -> Option<(&envs::Sim, Vec<Track>)> {
        None
    }
}

/// A point of a scene whose path a rollout figure draws.
pub struct Track {
    /// Entity name and label (e.g. `1. cube 0, 0.40 kg`).
    pub name: String,
    /// Where it is now.
    pub pos: [f64; 3],
    /// Its colour.
    pub rgba: [u8; 4],
    /// Dashed (objects) or dotted (the end effector).
    pub dashed: bool,
}

impl ExpertEnv for CorridorMaze {
    fn expert_action(&self, rng: &mut StdRng) -> Vec<f32> {
        vec![CorridorMaze::expert_action(self, rng)]
    }
    fn expert_mean_action(&self) -> Vec<f32> {
        vec![CorridorMaze::expert_mean_action(self)]
    }
    fn max_return(&self) -> f64 {
        self.config().max_return()
    }
}

impl ExpertEnv for CubeStack {
    fn expert_action(&self, rng: &mut StdRng) -> Vec<f32> {
        CubeStack::expert_action(self, rng)
    }
    fn expert_mean_action(&self) -> Vec<f32> {
        CubeStack::expert_mean_action(self)
    }
    fn max_return(&self) -> f64 {
        CubeStack::max_return(self)
    }
    fn phase(&self) -> Option<u8> {
        self.expert_plan().map(|(phase, _, _)| phase)
    }
    fn task(&self) -> String {
        let order: Vec<String> = self.order().iter().map(|c| c.to_string()).collect();
        order.join("-")
    }
    fn scene(&self) -> Option<(&envs::Sim, Vec<Track>)> {
        let gripper = Track {
            name: "gripper".into(),
            pos: self.grip(),
            rgba: [40, 40, 40, 255],
            dashed: false,
        };
        // figure 4.6 labels the cubes by their place in the mass order
        let cubes = self
            .by_mass()
            .into_iter()
            .enumerate()
            .map(|(rank, c)| Track {
                name: format!("{}. cube {c}, {:.2} kg", rank + 1, self.cube_mass(c)),
                pos: self.cube(c),
                rgba: self.cube_rgba(c).map(|v| (v * 255.0).round() as u8),
                dashed: true,
            });
        Some((self.sim(), std::iter::once(gripper).chain(cubes).collect()))
    }
}

/// The APES domains (`[env.<name>]` of the configs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum EnvConfig {
    /// CorridorMaze (B.3.1).
    CorridorMaze(CorridorMazeConfig),
    /// CubeStack (B.3.1).
    Cubestack(CubeStackConfig),
}

impl EnvConfig {
    /// The env.
    pub fn make(&self) -> Result<Box<dyn ExpertEnv>, String> {
        match self {
            Self::CorridorMaze(c) => Ok(Box::new(CorridorMaze::new(c.clone())?)),
            Self::Cubestack(c) => Ok(Box::new(
                CubeStack::new(c.clone()).map_err(|e| e.to_string())?,
            )),
        }
    }
    /// What is wrong with it, if anything.
    pub fn problem(&self) -> Option<String> {
        match self {
            Self::CorridorMaze(c) => c.problem(),
            Self::Cubestack(c) => c.problem(),
        }
    }
}

/// The env's action box.
///
/// # Errors
/// If the action space is not a box.
pub fn action_box(env: &dyn Env) -> Result<ActionBox, String> {
    match env.action_space() {
        Space::Box(b) => Ok(ActionBox::new(b.low.clone(), b.high.clone())),
        _ => Err(format!("{}: APES needs a box action space", env.id())),
    }
}
