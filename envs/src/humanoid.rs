//! Gym's Humanoid on MuJoCo (`envs/assets/humanoid_gym.xml`), as Humanoid-v3 defines it, in
//! the dense variant and the thesis' sparse variant (§3.6.2, A.3.3).
//!
//! Read from Gymnasium 1.0's `humanoid_v3.py` / `mujoco_env.py` (the v3 reward; v4 dropped the
//! contact cost and v5 restored it with v3's constants):
//! - action: the 17 motor controls in [−0.4, 0.4]; 5 physics steps of 3 ms per action
//!   (dt = 0.015 s), then `mj_rnePostConstraint` so `cfrc_ext` holds the contact forces;
//! - observation (376): `qpos[2..]`, `qvel`, `cinert`, `cvel`, `qfrc_actuator`, `cfrc_ext`
//!   (the torso's x and y left out), every body including the world;
//! - dense reward: `1.25·ẋ_com + 5·healthy − 0.1·‖ctrl‖² − min(5e-7·‖cfrc_ext‖², 10)`, where
//!   ẋ_com is the mass centre's x velocity over the action and healthy means the torso
//!   height is in (1, 2); the episode terminates once it is not;
//! - reset: qpos0 and zero velocity, each coordinate plus uniform noise in ±0.01;
//! - 1000 actions per episode (Gym's registration).
//!
//! Checked here (2026-12-17) against Gymnasium 1.0 with MuJoCo 3 from PyPI: the model compiles to
//! Gym's masses, inertias, joints and gears exactly and 300 random actions give the same
//! trajectory to the last bit; with no reset noise and the same 18 actions, the rewards agree
//! with `Humanoid-v5` to 2e-5 (f32 actions here), except on the terminating step, where v5
//! withholds the healthy reward and v3 (this env) pays it.
//!
//! The sparse variant (A.3.3) removes the positive shaping terms (forward and healthy reward)
//! and the early termination: the reward is `sparse_bonus·1(‖torso_xy‖ ≥ 5 m) − ctrl cost −
//! contact cost`. The thesis does not give the bonus' size; `sparse_bonus` (default 1) is
//! this project's choice.
use std::path::PathBuf;

use rand::{rngs::StdRng, Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::{assets, reseed, BoxSpace, Env, EnvError, EnvSpec, EpisodeClock, Sim, Space, Step};

/// Which reward the humanoid pays.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HumanoidReward {
    /// Gym's Humanoid-v3: forward and healthy reward, control and contact costs, termination.
    Dense,
    /// Thesis A.3.3: a bonus only ≥ 5 m from the origin, the costs, no early termination.
    Sparse,
}

/// Humanoid settings (Gym's defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HumanoidConfig {
    /// Reward variant.
    pub reward: HumanoidReward,
    /// Weight of the mass centre's forward velocity (1.25).
    pub forward_reward_weight: f64,
    /// Per-step reward while healthy (5).
    pub healthy_reward: f64,
    /// Weight of `‖ctrl‖²` (0.1).
    pub ctrl_cost_weight: f64,
    /// Weight of `‖cfrc_ext‖²` (5e-7).
    pub contact_cost_weight: f64,
    /// Upper clip of the contact cost (10).
    pub contact_cost_max: f64,
    /// Torso heights (exclusive) that count as healthy ([1, 2]).
    pub healthy_z_range: [f64; 2],
    /// Half-width of the uniform reset noise on qpos and qvel (0.01).
    pub reset_noise_scale: f64,
    /// Sparse variant: distance of the torso from the origin (xy) that pays the bonus (5 m).
    pub goal_distance: f64,
    /// Sparse variant: the bonus per step beyond `goal_distance` (this project's choice: 1).
    pub sparse_bonus: f64,
    /// Episode length in actions (1000).
    pub max_episode_steps: usize,
    /// Physics steps per action (5).
    pub frame_skip: usize,
    /// MJCF file; `None` is the bundled `envs/assets/humanoid_gym.xml`.
    pub model: Option<PathBuf>,
}

impl Default for HumanoidConfig {
    fn default() -> Self {
        Self {
            reward: HumanoidReward::Dense,
            forward_reward_weight: 1.25,
            healthy_reward: 5.0,
            ctrl_cost_weight: 0.1,
            contact_cost_weight: 5e-7,
            contact_cost_max: 10.0,
            healthy_z_range: [1.0, 2.0],
            reset_noise_scale: 1e-2,
            goal_distance: 5.0,
            sparse_bonus: 1.0,
            max_episode_steps: 1000,
            frame_skip: 5,
            model: None,
        }
    }
}

/// The reward of one step and its named terms.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HumanoidTerms {
    /// `forward_reward_weight · ẋ_com` (dense only).
    pub forward: f64,
    /// `healthy_reward` while healthy (dense only).
    pub healthy: f64,
    /// `ctrl_cost_weight · ‖ctrl‖²`.
    pub ctrl_cost: f64,
    /// `min(contact_cost_weight · ‖cfrc_ext‖², contact_cost_max)`.
    pub contact_cost: f64,
    /// The sparse bonus (sparse only).
    pub bonus: f64,
}

impl HumanoidTerms {
    /// The reward: positive terms minus the costs.
    pub fn reward(&self) -> f64 {
        self.forward + self.healthy + self.bonus - self.ctrl_cost - self.contact_cost
    }
}

/// Gym's Humanoid.
pub struct Humanoid {
    cfg: HumanoidConfig,
    sim: Sim,
    rng: StdRng,
    clock: EpisodeClock,
    spec: EnvSpec,
    body_mass: Vec<f64>,
}

/// Observation length: `(nq − 2) + nv + 10·nbody + 6·nbody + nv + 6·nbody`.
pub const OBS_DIM: usize = 376;

impl Humanoid {
    /// Loads the model and builds the env; call [`Env::reset`] before stepping.
    pub fn new(cfg: HumanoidConfig) -> Result<Self, EnvError> {
        let path = cfg
            .model
            .clone()
            .unwrap_or_else(|| assets::path("humanoid_gym.xml"));
        let sim = Sim::from_xml(&path)?;
        let (nq, nv, nu, _) = sim.dims();
        let body_mass = sim.model().body_mass().to_vec();
        let nbody = body_mass.len();
        let obs_dim = nq.saturating_sub(2) + nv + 10 * nbody + 6 * nbody + nv + 6 * nbody;
        if (nq, nv, nu, obs_dim) != (24, 23, 17, OBS_DIM) {
            return Err(EnvError::Sim(crate::SimError::Load {
                path,
                message: format!(
                    "Gym's humanoid has nq=24, nv=23, nu=17 and 14 bodies (a {OBS_DIM}-D observation); \
                     got nq={nq}, nv={nv}, nu={nu}, {nbody} bodies"
                ),
            }));
        }
        let ranges = sim.ctrl_range();
        let inf = f32::INFINITY;
        let id = match cfg.reward {
            HumanoidReward::Dense => "Humanoid-v3",
            HumanoidReward::Sparse => "Humanoid-v3-sparse",
        };
        Ok(Self {
            spec: EnvSpec {
                id: id.into(),
                observation: Space::Box(BoxSpace::uniform(OBS_DIM, -inf, inf)),
                action: Space::Box(BoxSpace::new(
                    ranges.iter().map(|r| r[0] as f32).collect(),
                    ranges.iter().map(|r| r[1] as f32).collect(),
                )),
                max_episode_steps: cfg.max_episode_steps,
            },
            sim,
            rng: StdRng::seed_from_u64(0),
            clock: EpisodeClock::default(),
            body_mass,
            cfg,
        })
    }

    /// The simulator (for logging geoms).
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// The 376-D observation of the current data.
    pub fn observation(&self) -> Vec<f32> {
        let d = self.sim.data();
        let mut o = Vec::with_capacity(OBS_DIM);
        o.extend(d.qpos()[2..].iter().map(|&x| x as f32));
        o.extend(d.qvel().iter().map(|&x| x as f32));
        o.extend(d.cinert().iter().flatten().map(|&x| x as f32));
        o.extend(d.cvel().iter().flatten().map(|&x| x as f32));
        o.extend(d.qfrc_actuator().iter().map(|&x| x as f32));
        o.extend(d.cfrc_ext().iter().flatten().map(|&x| x as f32));
        o
    }

    /// The mass centre's x and y (`xipos` weighted by body mass, the world's mass being 0).
    pub fn mass_centre(&self) -> [f64; 2] {
        let xipos = self.sim.data().xipos();
        let total: f64 = self.body_mass.iter().sum();
        let mut c = [0.0; 2];
        for (m, p) in self.body_mass.iter().zip(xipos) {
            c[0] += m * p[0] / total;
            c[1] += m * p[1] / total;
        }
        c
    }

    /// The torso's height (qpos[2]) lies in `healthy_z_range` (exclusive).
    pub fn is_healthy(&self) -> bool {
        let z = self.sim.data().qpos()[2];
        let [lo, hi] = self.cfg.healthy_z_range;
        lo < z && z < hi
    }

    /// The torso's distance from the origin in the ground plane.
    pub fn torso_distance(&self) -> f64 {
        let q = self.sim.data().qpos();
        q[0].hypot(q[1])
    }

    /// The reward terms of the current data after a step whose mass centre moved by
    /// `com_dx` in x over `dt`.
    pub fn terms(&self, com_dx: f64, dt: f64) -> HumanoidTerms {
        let c = &self.cfg;
        let d = self.sim.data();
        let ctrl_cost = c.ctrl_cost_weight * d.ctrl().iter().map(|u| u * u).sum::<f64>();
        let contact: f64 = d.cfrc_ext().iter().flatten().map(|f| f * f).sum();
        let contact_cost = (c.contact_cost_weight * contact).min(c.contact_cost_max);
        match c.reward {
            HumanoidReward::Dense => HumanoidTerms {
                forward: c.forward_reward_weight * com_dx / dt,
                // Gym pays it on the terminating step too (terminate_when_unhealthy)
                healthy: c.healthy_reward,
                ctrl_cost,
                contact_cost,
                bonus: 0.0,
            },
            HumanoidReward::Sparse => HumanoidTerms {
                forward: 0.0,
                healthy: 0.0,
                ctrl_cost,
                contact_cost,
                bonus: if self.torso_distance() >= c.goal_distance {
                    c.sparse_bonus
                } else {
                    0.0
                },
            },
        }
    }
}

impl Env for Humanoid {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<Vec<f32>, EnvError> {
        reseed(&mut self.rng, seed);
        self.sim.reset();
        let mut state = self.sim.state();
        let k = self.cfg.reset_noise_scale;
        let (nq, nv, _, _) = self.sim.dims();
        for x in &mut state[1..1 + nq + nv] {
            *x += self.rng.random_range(-k..=k);
        }
        self.sim.set_state(&state);
        self.clock.start();
        Ok(self.observation())
    }

    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        self.clock.check(&self.spec.action, action)?;
        let ctrl: Vec<f64> = action.iter().map(|&u| u as f64).collect();
        let before = self.mass_centre();
        self.sim.step(&ctrl, self.cfg.frame_skip)?;
        // MuJoCo computes cfrc_ext only on request (Gym's mujoco_env does the same)
        self.sim.data_mut().rne_post_constraint();
        let after = self.mass_centre();
        let dt = self.sim.timestep() * self.cfg.frame_skip as f64;
        let t = self.terms(after[0] - before[0], dt);
        let terminated = self.cfg.reward == HumanoidReward::Dense && !self.is_healthy();
        let truncated = self.clock.tick(terminated, self.cfg.max_episode_steps);
        let goal = (self.torso_distance() >= self.cfg.goal_distance) as u8 as f64;
        Ok(Step {
            obs: self.observation(),
            reward: t.reward(),
            terminated,
            truncated,
            info: vec![
                ("forward_reward", t.forward),
                ("healthy_reward", t.healthy),
                ("ctrl_cost", -t.ctrl_cost),
                ("contact_cost", -t.contact_cost),
                ("goal", goal),
                ("x_position", after[0]),
                ("y_position", after[1]),
            ],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::check_env;

    fn env(reward: HumanoidReward) -> Humanoid {
        Humanoid::new(HumanoidConfig {
            reward,
            ..Default::default()
        })
        .unwrap()
    }

    /// The model has Gym's dimensions and masses: 42.116 kg in all (Gym's humanoid.xml
    /// compiled by MuJoCo 3, mass from geom volumes at density 1000), the observation's blocks
    /// in Gym's order.
    #[test]
    fn has_gyms_dimensions_and_observation_layout() {
        let mut e = env(HumanoidReward::Dense);
        let o = e.reset(Some(0)).unwrap();
        assert_eq!(o.len(), OBS_DIM);
        let total: f64 = e.body_mass.iter().sum();
        assert!((total - 42.116).abs() < 1e-3, "total mass {total} kg");
        // qpos[2] is the torso height 1.4 ± noise; the quaternion follows
        assert!((o[0] - 1.4).abs() <= 0.011, "torso z {}", o[0]);
        assert!((o[1] - 1.0).abs() <= 0.011, "quaternion w {}", o[1]);
        // the world body's cinert block (after 22 + 23 entries) is zero
        assert!(o[45..55].iter().all(|&x| x == 0.0));
        // cinert is [I (6), m·c (3), m] per body: the torso's ends with its mass
        let torso_mass = o[55 + 9];
        assert!(
            (torso_mass as f64 - e.body_mass[1]).abs() < 1e-4,
            "cinert's 10th entry is the body mass: {torso_mass} vs {}",
            e.body_mass[1]
        );
    }

    /// Standing still with zero controls: the dense reward is the healthy reward minus
    /// a small contact cost and a mass-centre velocity term near zero; the humanoid falls, the
    /// torso drops below 1 m and the episode terminates; the sparse variant keeps going
    /// and pays nothing this close to the origin.
    #[test]
    fn falls_terminates_dense_and_not_sparse() {
        let zero = [0.0f32; 17];
        let mut e = env(HumanoidReward::Dense);
        e.reset(Some(1)).unwrap();
        let s = e.step(&zero).unwrap();
        assert!((s.reward - 5.0).abs() < 1.0, "first reward {}", s.reward);
        let mut steps = 1;
        let mut end = s;
        while !(end.terminated || end.truncated) {
            end = e.step(&zero).unwrap();
            steps += 1;
        }
        assert!(
            end.terminated && steps < 200,
            "fell after {steps} steps: {end:?}"
        );
        let mut sp = env(HumanoidReward::Sparse);
        sp.reset(Some(1)).unwrap();
        for _ in 0..steps + 50 {
            let s = sp.step(&zero).unwrap();
            assert!(!s.terminated, "the sparse variant does not terminate early");
            assert!(s.reward <= 0.0, "no bonus at the origin: {}", s.reward);
        }
    }

    /// Contact forces reach the observation and the contact cost once the body rests on the
    /// floor (they are zero without `mj_rnePostConstraint`).
    #[test]
    fn contact_forces_are_observed_and_cost() {
        let mut e = env(HumanoidReward::Sparse);
        e.reset(Some(2)).unwrap();
        let mut last = None;
        for _ in 0..150 {
            last = Some(e.step(&[0.0; 17]).unwrap());
        }
        let s = last.unwrap();
        let cfrc = &s.obs[OBS_DIM - 84..];
        assert!(cfrc.iter().any(|&f| f.abs() > 1.0), "cfrc_ext stays zero");
        let contact = -s.info.iter().find(|(k, _)| *k == "contact_cost").unwrap().1;
        assert!(contact > 0.0, "contact cost {contact}");
    }

    /// The torso moved 5 m from the origin collects the sparse bonus and `goal`.
    #[test]
    fn sparse_bonus_pays_five_metres_out() {
        let mut e = env(HumanoidReward::Sparse);
        e.reset(Some(3)).unwrap();
        let mut state = e.sim.state();
        state[1] = 4.0;
        state[2] = 3.1;
        e.sim.set_state(&state);
        let s = e.step(&[0.0; 17]).unwrap();
        let goal = s.info.iter().find(|(k, _)| *k == "goal").unwrap().1;
        assert_eq!(goal, 1.0);
        let costs: f64 = s
            .info
            .iter()
            .filter(|(k, _)| k.ends_with("_cost"))
            .map(|(_, v)| v)
            .sum();
        assert!((s.reward - costs - 1.0).abs() < 1e-12, "{s:?}");
    }

    /// Walking the mass centre forward pays `1.25·Δx/dt` (a forward push by hand).
    #[test]
    fn forward_reward_is_the_mass_centre_velocity() {
        let e = env(HumanoidReward::Dense);
        let t = e.terms(0.03, 0.015);
        assert!((t.forward - 1.25 * 2.0).abs() < 1e-12);
        assert_eq!(t.healthy, 5.0);
    }

    #[test]
    fn passes_the_env_checker() {
        check_env(&mut env(HumanoidReward::Dense), 2, 300).unwrap();
        check_env(&mut env(HumanoidReward::Sparse), 2, 300).unwrap();
    }
}
