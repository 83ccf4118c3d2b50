//! CubeStack (thesis B.3.1), the robotic domain of APES: FetchPickAndPlace with four cubes of
//! distinct masses, a target pad and a tube around it (`envs/assets/cubestack.xml`, whose
//! header gives the geometry; a mocap-welded gripper replaces Fetch's arm).
//!
//! **Action** `[dx, dy, dz, g] ∈ [−1, 1]⁴`. The end effector's target is its current position
//! plus `5 cm · (dx, dy, dz)` (Fetch's scale), clamped to the workspace above the table; the
//! mocap eases there (a cosine profile) during the first 45 of the step's 60 physics
//! sub-steps of 2 ms and holds for the rest; the weld pulls the gripper along, so it arrives
//! at rest within a millimetre of the target. `g` is the gripper
//! command, **positive closes**, as the thesis' expert uses it (+0.05 closes, −0.1 opens,
//! the reverse of stock Fetch): each finger's position target is its current opening minus
//! `g` metres (Fetch's relative control, sign flipped), within `[0, 0.05]`. Both rules read
//! only the current state, so the env stays Markov in its observation.
//!
//! **Observation** (32 entries; [`OBS_GRIP`] .. [`OBS_TASK`]): the grip site's position (world
//! frame), the grasp state (the opening between the fingers, 0 .. 0.1 m), each cube's
//! position in the world frame and relative to the grip site, and the task id, the one-hot of
//! the next cube to stack (all zeros once the task is done). No velocities.
//! [`OBS_PROPRIO`] is the proprioceptive part the prior may read.
//!
//! **Task and reward** (sparse). A task is an order of cubes, heaviest first: the source
//! tasks a random pair ([`CubeStackConfig::task_cubes`] = 2), transfer all four. The reward
//! is 1 when the next cube of the order comes to rest on top of the stack inside the tube:
//! within 3 cm of the pad along x and y (anywhere inside the tube, which leaves an upright
//! cube 2 cm of play and a leaning one a little more), half a cube above the top of the
//! stack so far (the pad, or the last stacked cube where it came to rest) ±2 cm (a tilted
//! cube rests a little high; one on the wrong level is 5 cm off), slower than 5 cm/s and
//! touching neither finger. Then the following cube is next; anything else
//! pays 0, so a wrong cube in the tube spoils the stack for good. The episode terminates once
//! the whole order is stacked.
//!
//! **Expert** ([`CubeStack::expert_plan`], B.3.1's six phases), decided afresh from the
//! simulator state at every step so DAgger can hand control to it anywhere: (1) above the
//! next cube at 20 cm, open; (2) down to 5 mm above its centre; (3) close (+0.05) until both
//! fingers touch it; (4) lift to 20 cm above its spawn height; (5) carry it over the pad;
//! (6) open (−0.1) until it has dropped within 14 cm of the pad (or come to rest on a stack
//! that leaning cubes have raised), when the next cube's phases begin. The displacement is a P controller with gain 21 (thesis) on the position error,
//! no D term: the action sets the next target relative to where the gripper is, so the loop
//! is first order and there is no momentum to damp (error × |1 − 21·0.05| = 0.05 per
//! step). Gaussian noise σ = 0.2 goes on the xyz dimensions only. It needs ~16 steps per
//! cube: inside the thesis' 35 steps it stacks 94% of pairs, inside its 65 steps 78% of
//! fours (99% in 80; 200 seeded episodes each).
use std::path::PathBuf;

use mujoco_rs::prelude::*;
use rand::seq::index::sample;
use rand::{rngs::StdRng, SeedableRng};
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::{
    assets, reseed, BoxSpace, Env, EnvError, EnvSpec, EpisodeClock, Sim, SimError, Space, Step,
};

/// Cubes in the model.
pub const CUBES: usize = 4;
/// Grip site position (world).
pub const OBS_GRIP: std::ops::Range<usize> = 0..3;
/// Opening between the fingers (m).
pub const OBS_GRASP: usize = 3;
/// The proprioceptive slice: grip position and grasp state.
pub const OBS_PROPRIO: std::ops::Range<usize> = 0..4;
/// Cube positions in the world frame, 3 per cube.
pub const OBS_CUBES: std::ops::Range<usize> = 4..4 + 3 * CUBES;
/// Cube positions relative to the grip site, 3 per cube.
pub const OBS_CUBES_REL: std::ops::Range<usize> = 4 + 3 * CUBES..4 + 6 * CUBES;
/// The task id: one-hot of the next cube.
pub const OBS_TASK: std::ops::Range<usize> = 4 + 6 * CUBES..4 + 7 * CUBES;

/// Metres of end-effector displacement per unit of action (Fetch).
const STEP_SCALE: f64 = 0.05;
/// Cube edge (m).
const CUBE: f64 = 0.05;
/// A finger's travel: 0 closed, this fully open (Fetch's).
const FINGER_MAX: f64 = 0.05;
/// Table top height (m).
const TABLE_Z: f64 = 0.4;
/// Workspace of the end-effector target: z from 1 cm above the table; x, y 15 cm inside its
/// ±0.4 m edges, so that open fingers (5.5 cm out) cannot shove a cube off it.
const WORK_LO: [f64; 3] = [-0.25, -0.25, TABLE_Z + 0.01];
const WORK_HI: [f64; 3] = [0.25, 0.25, TABLE_Z + 0.45];

/// CubeStack settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CubeStackConfig {
    /// Cubes per task: 2 (the source tasks, a random pair per episode) .. 4 (transfer: all).
    pub task_cubes: usize,
    /// Episode length (thesis: 35 for BC, 65 for RL).
    pub max_episode_steps: usize,
    /// Physics steps per env step (thesis: 60, up from Fetch's 20).
    #[serde(default = "default_substeps")]
    pub substeps: usize,
    /// Std of the expert's Gaussian noise on the xyz action dimensions (thesis: 0.2).
    #[serde(default = "default_expert_noise")]
    pub expert_noise: f64,
    /// MJCF file; `None` is the bundled `envs/assets/cubestack.xml`.
    #[serde(default)]
    pub model: Option<PathBuf>,
}

fn default_substeps() -> usize {
    60
}
fn default_expert_noise() -> f64 {
    0.2
}

impl CubeStackConfig {
    /// What is wrong with it, if anything.
    pub fn problem(&self) -> Option<String> {
        if !(1..=CUBES).contains(&self.task_cubes) {
            return Some(format!(
                "task_cubes {}: expected 1..={CUBES}",
                self.task_cubes
            ));
        }
        if self.max_episode_steps == 0 {
            return Some("max_episode_steps = 0: expected at least 1".into());
        }
        if !(1..=10_000).contains(&self.substeps) {
            return Some(format!("substeps {}: expected 1..=10000", self.substeps));
        }
        if !(self.expert_noise.is_finite() && self.expert_noise >= 0.0) {
            return Some(format!(
                "expert_noise {}: expected a number >= 0",
                self.expert_noise
            ));
        }
        None
    }
}

/// Model indices the env reads.
struct Ids {
    grip_site: usize,
    pad_site: usize,
    cube_body: [usize; CUBES],
    cube_geom: [usize; CUBES],
    /// qpos / qvel addresses of each cube's free joint.
    cube_qpos: [usize; CUBES],
    cube_dof: [usize; CUBES],
    finger_geom: [usize; 2],
    finger_qpos: [usize; 2],
    /// Cube indices by mass, heaviest first.
    by_mass: [usize; CUBES],
}

/// The CubeStack environment.
pub struct CubeStack {
    cfg: CubeStackConfig,
    sim: Sim,
    ids: Ids,
    spawn: [[f64; 3]; CUBES],
    rng: StdRng,
    clock: EpisodeClock,
    spec: EnvSpec,
    /// The task: cubes to stack, in order.
    order: Vec<usize>,
    /// Cubes of the order stacked so far.
    stacked: usize,
}

fn load_error(path: &std::path::Path, message: String) -> EnvError {
    EnvError::Sim(SimError::Load {
        path: path.to_path_buf(),
        message,
    })
}

impl CubeStack {
    /// Loads the model and builds the env; call [`Env::reset`] before stepping.
    pub fn new(cfg: CubeStackConfig) -> Result<Self, EnvError> {
        let path = cfg
            .model
            .clone()
            .unwrap_or_else(|| assets::path("cubestack.xml"));
        if let Some(p) = cfg.problem() {
            return Err(load_error(&path, format!("config: {p}")));
        }
        let sim = Sim::from_xml(&path)?;
        let site = |n: &str| sim.id(MjtObjBase::mjOBJ_SITE, n);
        let body = |n: &str| sim.id(MjtObjBase::mjOBJ_BODY, n);
        let geom = |n: &str| sim.id(MjtObjBase::mjOBJ_GEOM, n);
        let joint = |n: &str| sim.id(MjtObjBase::mjOBJ_JOINT, n);
        let m = sim.model();
        let (qadr, dadr) = (m.jnt_qposadr(), m.jnt_dofadr());
        let mut ids = Ids {
            grip_site: site("grip")?,
            pad_site: site("pad")?,
            cube_body: [0; CUBES],
            cube_geom: [0; CUBES],
            cube_qpos: [0; CUBES],
            cube_dof: [0; CUBES],
            finger_geom: [geom("finger_l")?, geom("finger_r")?],
            finger_qpos: [
                qadr[joint("finger_l")?] as usize,
                qadr[joint("finger_r")?] as usize,
            ],
            by_mass: [0, 1, 2, 3],
        };
        for c in 0..CUBES {
            let name = format!("cube{c}");
            ids.cube_body[c] = body(&name)?;
            ids.cube_geom[c] = geom(&name)?;
            let j = joint(&name)?;
            ids.cube_qpos[c] = qadr[j] as usize;
            ids.cube_dof[c] = dadr[j] as usize;
        }
        if m.nmocap() != 1 || sim.dims().2 != 2 {
            return Err(load_error(
                &path,
                format!(
                    "CubeStack needs one mocap body and two finger actuators; got {} and {}",
                    m.nmocap(),
                    sim.dims().2
                ),
            ));
        }
        let mass = m.body_mass();
        ids.by_mass
            .sort_by(|&a, &b| mass[ids.cube_body[b]].total_cmp(&mass[ids.cube_body[a]]));
        let q0 = m.qpos0();
        let spawn = std::array::from_fn(|c| {
            let a = ids.cube_qpos[c];
            [q0[a], q0[a + 1], q0[a + 2]]
        });
        let inf = f32::INFINITY;
        let mut low = vec![-inf; OBS_TASK.end];
        let mut high = vec![inf; OBS_TASK.end];
        for i in OBS_TASK {
            (low[i], high[i]) = (0.0, 1.0);
        }
        Ok(Self {
            spec: EnvSpec {
                id: "CubeStack".into(),
                observation: Space::Box(BoxSpace::new(low, high)),
                action: Space::Box(BoxSpace::uniform(4, -1.0, 1.0)),
                max_episode_steps: cfg.max_episode_steps,
            },
            cfg,
            sim,
            ids,
            spawn,
            rng: StdRng::seed_from_u64(0),
            clock: EpisodeClock::default(),
            order: Vec::new(),
            stacked: 0,
        })
    }

    /// The settings.
    pub fn config(&self) -> &CubeStackConfig {
        &self.cfg
    }

    /// The simulator (for drawing).
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// The task of this episode: the cubes to stack, in order.
    pub fn order(&self) -> &[usize] {
        &self.order
    }

    /// Cubes of the order stacked so far.
    pub fn stacked(&self) -> usize {
        self.stacked
    }

    /// Cube indices by mass, heaviest first.
    pub fn by_mass(&self) -> [usize; CUBES] {
        self.ids.by_mass
    }

    /// The grip site's position.
    pub fn grip(&self) -> [f64; 3] {
        self.sim.data().site_xpos()[self.ids.grip_site]
    }

    /// The pad's centre (on the table top).
    pub fn pad(&self) -> [f64; 3] {
        self.sim.data().site_xpos()[self.ids.pad_site]
    }

    /// Cube `c`'s centre.
    pub fn cube(&self, c: usize) -> [f64; 3] {
        self.sim.data().xpos()[self.ids.cube_body[c]]
    }

    /// The opening between the fingers.
    pub fn opening(&self) -> f64 {
        let q = self.sim.data().qpos();
        q[self.ids.finger_qpos[0]] + q[self.ids.finger_qpos[1]]
    }

    /// Cube `c`'s mass (kg).
    pub fn cube_mass(&self, c: usize) -> f64 {
        self.sim.model().body_mass()[self.ids.cube_body[c]]
    }

    /// Cube `c`'s colour (RGBA in 0..1, from the model).
    pub fn cube_rgba(&self, c: usize) -> [f32; 4] {
        self.sim.model().geom_rgba()[self.ids.cube_geom[c]]
    }

    /// Moves cube `c` to `pos` at rest, upright (for tests and scripted scenes).
    pub fn place_cube(&mut self, c: usize, pos: [f64; 3]) {
        let (a, d) = (self.ids.cube_qpos[c], self.ids.cube_dof[c]);
        let data = self.sim.data_mut();
        data.qpos_mut()[a..a + 7].copy_from_slice(&[pos[0], pos[1], pos[2], 1.0, 0.0, 0.0, 0.0]);
        data.qvel_mut()[d..d + 6].fill(0.0);
        data.forward();
    }

    /// Whether finger `f` touches cube `c`.
    fn touches(&self, f: usize, c: usize) -> bool {
        let (fg, cg) = (self.ids.finger_geom[f] as i32, self.ids.cube_geom[c] as i32);
        self.sim.data().contact().iter().any(|k| {
            k.dist <= 0.0 && ((k.geom1 == fg && k.geom2 == cg) || (k.geom1 == cg && k.geom2 == fg))
        })
    }

    /// Both fingers touch cube `c`.
    pub fn holds(&self, c: usize) -> bool {
        self.touches(0, c) && self.touches(1, c)
    }

    /// Neither finger touches cube `c`.
    fn released(&self, c: usize) -> bool {
        !self.touches(0, c) && !self.touches(1, c)
    }

    /// The observation of the current state.
    pub fn observation(&self) -> Vec<f32> {
        let g = self.grip();
        let mut o = Vec::with_capacity(OBS_TASK.end);
        o.extend(g.iter().map(|&v| v as f32));
        o.push(self.opening() as f32);
        for c in 0..CUBES {
            o.extend(self.cube(c).iter().map(|&v| v as f32));
        }
        for c in 0..CUBES {
            let p = self.cube(c);
            o.extend((0..3).map(|i| (p[i] - g[i]) as f32));
        }
        let mut task = [0.0f32; CUBES];
        if let Some(&next) = self.order.get(self.stacked) {
            task[next] = 1.0;
        }
        o.extend(task);
        o
    }

    /// A short name for every observation entry, in order (figure axes).
    pub fn observation_names() -> Vec<String> {
        let xyz = ["x", "y", "z"];
        let mut n: Vec<String> = xyz.iter().map(|a| format!("grip {a}")).collect();
        n.push("grasp".into());
        for rel in ["", "d"] {
            for c in 0..CUBES {
                n.extend(xyz.iter().map(|a| format!("cube{c} {rel}{a}")));
            }
        }
        n.extend((0..CUBES).map(|c| format!("task {c}")));
        n
    }

    /// The height the next cube's centre has when it rests on top of the stack: half a cube
    /// above the pad or above the top of the last cube stacked, wherever that came to rest
    /// (a cube that lands leaning on the tube lifts the stack above it by a centimetre or two).
    fn stack_height(&self) -> f64 {
        let top = match self.stacked.checked_sub(1) {
            Some(k) => self.cube(self.order[k])[2] + 0.5 * CUBE,
            None => self.pad()[2],
        };
        top + 0.5 * CUBE
    }

    /// Whether cube `c` is at rest: slower than 5 cm/s.
    fn at_rest(&self, c: usize) -> bool {
        let d = self.ids.cube_dof[c];
        let v = &self.sim.data().qvel()[d..d + 3];
        (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt() < 0.05
    }

    /// Whether the next cube has just come to rest on top of the stack (the reward event).
    fn next_cube_placed(&self) -> bool {
        let Some(&c) = self.order.get(self.stacked) else {
            return false;
        };
        let (p, pad) = (self.cube(c), self.pad());
        (p[0] - pad[0]).abs() < 0.03
            && (p[1] - pad[1]).abs() < 0.03
            && (p[2] - self.stack_height()).abs() < 0.02
            && self.at_rest(c)
            && self.released(c)
    }

    /// The expert's phase (1..=6 of the module doc) in the current state, its end-effector
    /// target and gripper command; `None` once every cube of the task has been dropped.
    pub fn expert_plan(&self) -> Option<(u8, [f64; 3], f64)> {
        const CLOSE: f64 = 0.05;
        const OPEN: f64 = -0.1;
        let g = self.grip();
        let pad = self.pad();
        let xy = |a: [f64; 3], b: [f64; 3]| (a[0] - b[0]).hypot(a[1] - b[1]);
        // B.3.1: once the released cube has dropped within 14 cm of the pad, the next one's
        // phases begin (its reward may come a step or two later, when it comes to rest); a
        // third cube on a leaning stack may rest higher, so coming to rest ends the drop too
        let dropped = |c: usize| {
            let p = self.cube(c);
            xy(p, pad) < 0.03 && (p[2] - pad[2] < 0.14 || self.at_rest(c)) && self.released(c)
        };
        let mut k = self.stacked;
        while self.order.get(k).is_some_and(|&c| dropped(c)) {
            k += 1;
        }
        let &c = self.order.get(k)?;
        let p = self.cube(c);
        let lift = self.spawn[c][2] + 0.2;
        let above_pad = [pad[0], pad[1], lift];
        let near_pad = xy(p, pad) < 0.03;
        // tolerances: the noise moves the gripper ~1 cm per axis and step, the open fingers
        // clear a centred cube by 2.5 cm, the tube a centred cube by 2 cm
        Some(if self.holds(c) {
            // carry the cube, not the gripper, over the pad: it may sit off-centre in the grip
            let over_pad = [g[0] + pad[0] - p[0], g[1] + pad[1] - p[1], lift];
            if xy(p, pad) < 0.018 && g[2] > lift - 0.035 {
                (6, over_pad, OPEN) // release over the pad
            } else if xy(p, pad) > 0.03 && g[2] < lift - 0.035 {
                (4, [g[0], g[1], lift], CLOSE) // lift
            } else {
                (5, over_pad, CLOSE) // carry over the pad
            }
        } else if near_pad {
            (6, above_pad, OPEN) // dropping into the tube
        } else if xy(g, p) > 0.03 {
            (1, [p[0], p[1], p[2] + 0.2], OPEN) // above the cube
        } else if g[2] > p[2] + 0.005 + 0.015 || xy(g, p) > 0.02 {
            (2, [p[0], p[1], p[2] + 0.005], OPEN) // down to it, re-centring on the way
        } else {
            (3, [p[0], p[1], p[2] + 0.005], CLOSE) // grasp
        })
    }

    /// The expert's action in the current state (module doc), noise included.
    pub fn expert_action(&self, rng: &mut StdRng) -> Vec<f32> {
        let sigma = self.cfg.expert_noise;
        let noise = Normal::new(0.0, sigma.max(1e-12)).expect("a finite std");
        self.expert_command(|| if sigma > 0.0 { noise.sample(rng) } else { 0.0 })
    }

    /// The expert's action without its noise: what its noisy actions scatter around.
    pub fn expert_mean_action(&self) -> Vec<f32> {
        self.expert_command(|| 0.0)
    }

    /// The clamped P-controller towards the plan's target, `noise()` added per axis.
    fn expert_command(&self, mut noise: impl FnMut() -> f64) -> Vec<f32> {
        const GAIN: f64 = 21.0;
        let Some((_, target, grip)) = self.expert_plan() else {
            return vec![0.0; 4];
        };
        let g = self.grip();
        let mut a: Vec<f32> = (0..3)
            .map(|i| (GAIN * (target[i] - g[i]) + noise()).clamp(-1.0, 1.0) as f32)
            .collect();
        a.push(grip as f32);
        a
    }

    /// The most an episode can earn: one per cube of the task.
    pub fn max_return(&self) -> f64 {
        self.cfg.task_cubes as f64
    }

    /// The end effector's target and the finger actuators' controls for `action`.
    fn targets(&self, action: &[f32]) -> ([f64; 3], Vec<f64>) {
        let g = self.grip();
        let target: [f64; 3] = std::array::from_fn(|i| {
            (g[i] + STEP_SCALE * action[i] as f64).clamp(WORK_LO[i], WORK_HI[i])
        });
        let q = self.sim.data().qpos();
        let ctrl: Vec<f64> = self
            .ids
            .finger_qpos
            .iter()
            .map(|&a| (q[a] - action[3] as f64).clamp(0.0, FINGER_MAX))
            .collect();
        (target, ctrl)
    }
}

impl Env for CubeStack {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }
    fn reset(&mut self, seed: Option<u64>) -> Result<Vec<f32>, EnvError> {
        reseed(&mut self.rng, seed);
        self.sim.reset();
        let mut pick: Vec<usize> = sample(&mut self.rng, CUBES, self.cfg.task_cubes).into_vec();
        // heaviest first: by position in the mass order
        let rank = |c: &usize| self.ids.by_mass.iter().position(|b| b == c).unwrap();
        pick.sort_by_key(rank);
        self.order = pick;
        self.stacked = 0;
        let g = self.grip();
        let data = self.sim.data_mut();
        data.mocap_pos_mut()[0] = g;
        // fingers start open
        for &a in &self.ids.finger_qpos {
            data.qpos_mut()[a] = FINGER_MAX;
        }
        data.ctrl_mut().fill(FINGER_MAX);
        data.forward();
        self.clock.start();
        Ok(self.observation())
    }
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        self.clock.check(&self.spec.action, action)?;
        let (target, ctrl) = self.targets(action);
        // the mocap eases to the target over the step (a cosine profile) and the gripper
        // arrives nearly at rest: a jump would jerk it at hundreds of m/s² and shake a held
        // cube loose, and a cube let go at speed flies past the tube; the last quarter holds
        // still so the weld's lag (4 mm at the end of a full-length ease) can close, else each
        // step falls short by it and every phase takes a step more
        let start = self.sim.data().mocap_pos()[0];
        let n = self.cfg.substeps;
        let ease = (n * 3).div_ceil(4);
        for i in 1..=n {
            let u = (i as f64 / ease as f64).min(1.0);
            let f = 0.5 - 0.5 * (std::f64::consts::PI * u).cos();
            self.sim.data_mut().mocap_pos_mut()[0] =
                std::array::from_fn(|k| start[k] + f * (target[k] - start[k]));
            self.sim.step(&ctrl, 1)?;
        }
        self.sim.data_mut().forward();
        let mut reward = 0.0;
        if self.next_cube_placed() {
            reward = 1.0;
            self.stacked += 1;
        }
        let terminated = self.stacked == self.order.len();
        let truncated = self.clock.tick(terminated, self.cfg.max_episode_steps);
        Ok(Step {
            obs: self.observation(),
            reward,
            terminated,
            truncated,
            info: vec![("stacked", self.stacked as f64)],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    fn env(task_cubes: usize, steps: usize) -> CubeStack {
        CubeStack::new(CubeStackConfig {
            task_cubes,
            max_episode_steps: steps,
            substeps: 60,
            expert_noise: 0.2,
            model: None,
        })
        .unwrap()
    }

    /// The observation's documented slices hold what they say.
    #[test]
    fn observation_layout_matches_its_indices() {
        let mut e = env(2, 35);
        let o = e.reset(Some(3)).unwrap();
        assert_eq!(o.len(), OBS_TASK.end);
        let names = CubeStack::observation_names();
        assert_eq!(names.len(), o.len());
        assert_eq!(names[OBS_GRASP], "grasp");
        assert_eq!(names[OBS_CUBES_REL.start], "cube0 dx");
        assert_eq!(names[OBS_TASK.start], "task 0");
        let g = e.grip();
        for i in 0..3 {
            assert!((o[OBS_GRIP][i] as f64 - g[i]).abs() < 1e-6);
        }
        assert!(
            (o[OBS_GRASP] - 0.1).abs() < 1e-3,
            "fingers start open: {}",
            o[OBS_GRASP]
        );
        for c in 0..CUBES {
            let p = e.cube(c);
            for i in 0..3 {
                assert!((o[OBS_CUBES.start + 3 * c + i] as f64 - p[i]).abs() < 1e-6);
                let rel = o[OBS_CUBES_REL.start + 3 * c + i] as f64;
                assert!((rel - (p[i] - g[i])).abs() < 1e-6);
            }
        }
        let next = e.order()[0];
        let task: Vec<f32> = (0..CUBES)
            .map(|c| if c == next { 1.0 } else { 0.0 })
            .collect();
        assert_eq!(&o[OBS_TASK], &task[..]);
        assert_eq!(e.by_mass(), [0, 1, 2, 3], "cube 0 is the heaviest");
        assert!(
            e.order().windows(2).all(|w| w[0] < w[1]),
            "heaviest first: {:?}",
            e.order()
        );
    }

    /// 1000 random-action steps: no MuJoCo warning (a step error), everything finite, the
    /// cubes on the table or in the tube, the gripper in its workspace.
    #[test]
    fn stays_stable_under_random_actions() {
        let mut e = env(4, 100);
        let mut rng = StdRng::seed_from_u64(7);
        e.reset(Some(7)).unwrap();
        for _ in 0..1000 {
            let a: Vec<f32> = (0..4).map(|_| rng.random_range(-1.0f32..=1.0)).collect();
            let s = e.step(&a).unwrap();
            assert!(s.obs.iter().all(|v| v.is_finite()));
            for c in 0..CUBES {
                let p = e.cube(c);
                assert!(
                    p[2] > TABLE_Z + 0.02 && p[2] < TABLE_Z + 0.6,
                    "cube {c} at {p:?}"
                );
                assert!(
                    p[0].abs() < 0.4 && p[1].abs() < 0.4,
                    "cube {c} off the table: {p:?}"
                );
            }
            let g = e.grip();
            assert!(
                g[2] > TABLE_Z - 0.01 && g[2] < WORK_HI[2] + 0.02,
                "gripper at {g:?}"
            );
            if s.terminated || s.truncated {
                e.reset(None).unwrap();
            }
        }
    }

    /// Cubes put in the tube by hand: the reward fires once per correct placement, in mass
    /// order, and never for a wrong cube, nor for a correct one on a spoilt stack.
    #[test]
    fn reward_fires_once_per_correct_placement_and_never_out_of_order() {
        let mut e = env(4, 65);
        e.reset(Some(0)).unwrap();
        let pad = e.pad();
        let at = |n: usize| [pad[0], pad[1], pad[2] + CUBE * (n as f64 + 0.5) + 0.002];
        let hover = [0.0f32, 0.0, 0.0, -0.1];
        e.place_cube(0, at(0));
        let first = e.step(&hover).unwrap();
        assert_eq!(first.reward, 1.0, "cube 0 on the pad");
        for _ in 0..3 {
            assert_eq!(e.step(&hover).unwrap().reward, 0.0, "paid once");
        }
        e.place_cube(1, at(1));
        assert_eq!(e.step(&hover).unwrap().reward, 1.0, "cube 1 on cube 0");
        // wrong: cube 3 before cube 2
        e.place_cube(3, at(2));
        for _ in 0..3 {
            assert_eq!(
                e.step(&hover).unwrap().reward,
                0.0,
                "a wrong cube pays nothing"
            );
        }
        e.place_cube(2, at(3));
        for _ in 0..3 {
            let s = e.step(&hover).unwrap();
            assert_eq!(
                s.reward, 0.0,
                "the right cube on a spoilt stack pays nothing"
            );
            assert!(!s.terminated);
        }
        assert_eq!(e.stacked(), 2);
    }

    /// The SB3-style conformance check: spaces, seeding, truncation at 35 steps, bad actions.
    #[test]
    fn passes_the_env_checker() {
        crate::check_env(&mut env(2, 35), 2, 100).unwrap();
    }

    /// Runs the noisy expert for `episodes` seeded episodes of `steps` steps on tasks of
    /// `cubes` cubes; returns how many it stacked completely.
    fn expert_wins(cubes: usize, steps: usize, episodes: u64) -> u64 {
        let mut e = env(cubes, steps);
        let mut rng = StdRng::seed_from_u64(11);
        let (mut wins, mut lens) = (0, Vec::new());
        for ep in 0..episodes {
            e.reset(Some(ep)).unwrap();
            let mut ret = 0.0;
            for t in 0..steps {
                let a = e.expert_action(&mut rng);
                let s = e.step(&a).unwrap();
                ret += s.reward;
                if s.terminated || s.truncated {
                    lens.push(t + 1);
                    break;
                }
            }
            if ret == cubes as f64 {
                wins += 1;
            }
        }
        eprintln!("expert, {cubes} cubes: {wins}/{episodes} stacked; lengths {lens:?}");
        wins
    }

    /// The noisy expert stacks a pair in at least 90% of seeded episodes of the thesis' 35
    /// steps (it needs ~16 steps per cube: 2 to reach a cube, 4 down, 1 to grasp, 4 up, 2
    /// to the pad, 2 to drop, plus what the noise costs).
    #[test]
    fn expert_stacks_a_pair() {
        let wins = expert_wins(2, 35, 20);
        assert!(wins >= 18, "{wins}/20 pairs stacked");
    }

    /// The same for all four cubes, in 80 steps: in the thesis' 65 it stacks 78% of fours
    /// (measured over 200 episodes; README).
    #[test]
    fn expert_stacks_four_cubes() {
        let wins = expert_wins(4, 80, 20);
        assert!(wins >= 18, "{wins}/20 stacks of four");
    }
}
