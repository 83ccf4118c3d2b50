//! MuJoCo cart-pole swing-up (`envs/assets/cartpole.xml`, dm_control's dimensions).
//!
//! Observation (dm_control order): `[x, cos θ, sin θ, ẋ, θ̇]`; action `[u] ∈ [-1, 1]` (motor
//! gear 10); 1000 steps of 0.01 s, no termination. θ = 0 is upright, episodes start hanging
//! down (θ = π) and still, plus optional Gaussian noise.
use std::path::PathBuf;

use rand::{rngs::StdRng, SeedableRng};
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::{assets, reseed, BoxSpace, Env, EnvError, EnvSpec, EpisodeClock, Sim, Space, Step};

/// Which reward the cart-pole pays.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CartpoleReward {
    /// Thesis eq. A.30: `−0.1|a| + 1(|x|<0.1)·1(cos θ>0.95)·1(|ẋ|<1)·1(|θ̇|<1)`.
    SparseA30,
    /// dm_control `swingup_sparse`: 1 when `|x| < 0.25` and `cos θ > 0.995`, else 0.
    DmcSparse,
    /// dm_control `swingup` (smooth): upright · centred · small control · small velocity.
    Dense,
}

/// Cart-pole settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CartpoleConfig {
    /// Reward variant.
    pub reward: CartpoleReward,
    /// Std of the Gaussian noise on the initial x, θ and velocities (dm_control: 0.01;
    /// thesis A.3.2: 0, the pole starts exactly down and still).
    pub init_noise: f64,
    /// Episode length in control steps (dm_control: 1000 = 10 s).
    pub max_episode_steps: usize,
    /// Physics steps per control step (dm_control: 1).
    pub frame_skip: usize,
    /// MJCF file; `None` is the bundled `envs/assets/cartpole.xml`.
    pub model: Option<PathBuf>,
}

impl Default for CartpoleConfig {
    fn default() -> Self {
        Self {
            reward: CartpoleReward::SparseA30,
            init_noise: 0.0,
            max_episode_steps: 1000,
            frame_skip: 1,
            model: None,
        }
    }
}

/// The cart-pole environment.
pub struct Cartpole {
    cfg: CartpoleConfig,
    sim: Sim,
    rng: StdRng,
    clock: EpisodeClock,
    spec: EnvSpec,
}

impl Cartpole {
    /// Loads the model and builds the env; call [`Env::reset`] before stepping.
    pub fn new(cfg: CartpoleConfig) -> Result<Self, EnvError> {
        let path = cfg
            .model
            .clone()
            .unwrap_or_else(|| assets::path("cartpole.xml"));
        let sim = Sim::from_xml(&path)?;
        let (nq, nv, nu, _) = sim.dims();
        if (nq, nv, nu) != (2, 2, 1) {
            return Err(EnvError::Sim(crate::SimError::Load {
                path,
                message: format!("a cart-pole needs nq=2, nv=2, nu=1 (slider, hinge, one motor); got nq={nq}, nv={nv}, nu={nu}"),
            }));
        }
        let inf = f32::INFINITY;
        Ok(Self {
            sim,
            rng: StdRng::seed_from_u64(0),
            clock: EpisodeClock::default(),
            spec: EnvSpec {
                id: match cfg.reward {
                    CartpoleReward::SparseA30 => "cartpole-swingup_sparse_a30",
                    CartpoleReward::DmcSparse => "cartpole-swingup_sparse",
                    CartpoleReward::Dense => "cartpole-swingup",
                }
                .into(),
                observation: Space::Box(BoxSpace::new(
                    vec![-inf, -1.0, -1.0, -inf, -inf],
                    vec![inf, 1.0, 1.0, inf, inf],
                )),
                action: Space::Box(BoxSpace::uniform(1, -1.0, 1.0)),
                max_episode_steps: cfg.max_episode_steps,
            },
            cfg,
        })
    }

    /// The simulator (for logging geoms, or planners).
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// `[x, cos θ, sin θ, ẋ, θ̇]` of the current state.
    pub fn observation(&self) -> Vec<f32> {
        let (q, v) = (self.sim.data().qpos(), self.sim.data().qvel());
        vec![
            q[0] as f32,
            q[1].cos() as f32,
            q[1].sin() as f32,
            v[0] as f32,
            v[1] as f32,
        ]
    }

    /// The reward of the current state after action `u`.
    pub fn reward(&self, u: f64) -> f64 {
        let (q, v) = (self.sim.data().qpos(), self.sim.data().qvel());
        let (x, cos, xdot, thdot) = (q[0], q[1].cos(), v[0], v[1]);
        match self.cfg.reward {
            // eq. A.30
            CartpoleReward::SparseA30 => {
                let bonus = x.abs() < 0.1 && cos > 0.95 && xdot.abs() < 1.0 && thdot.abs() < 1.0;
                -0.1 * u.abs() + if bonus { 1.0 } else { 0.0 }
            }
            CartpoleReward::DmcSparse => {
                if x.abs() < 0.25 && cos > 0.995 {
                    1.0
                } else {
                    0.0
                }
            }
            CartpoleReward::Dense => {
                let upright = (cos + 1.0) / 2.0;
                let centered = (1.0 + tolerance_gaussian(x, 2.0)) / 2.0;
                let small_control = (4.0 + tolerance_quadratic(u, 1.0)) / 5.0;
                let small_velocity = (1.0 + tolerance_gaussian(thdot, 5.0)) / 2.0;
                upright * centered * small_control * small_velocity
            }
        }
    }
}

/// dm_control's `rewards.tolerance(x, bounds=(0,0), margin, sigmoid='gaussian', value_at_margin=0.1)`.
fn tolerance_gaussian(x: f64, margin: f64) -> f64 {
    let scale = (-2.0 * 0.1f64.ln()).sqrt();
    let d = x.abs() / margin;
    (-0.5 * (d * scale).powi(2)).exp()
}

/// dm_control's `rewards.tolerance(x, margin, sigmoid='quadratic', value_at_margin=0)`.
fn tolerance_quadratic(x: f64, margin: f64) -> f64 {
    let d = x.abs() / margin;
    if d < 1.0 {
        1.0 - d * d
    } else {
        0.0
    }
}

impl Env for Cartpole {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }
    fn reset(&mut self, seed: Option<u64>) -> Result<Vec<f32>, EnvError> {
        reseed(&mut self.rng, seed);
        self.sim.reset();
        let mut noise = [0.0; 4];
        if self.cfg.init_noise > 0.0 {
            let n = Normal::new(0.0, self.cfg.init_noise)
                .expect("init_noise is validated as finite and >= 0");
            noise = [(); 4].map(|_| n.sample(&mut self.rng));
        }
        let state = [
            0.0,
            noise[0],
            std::f64::consts::PI + noise[1],
            noise[2],
            noise[3],
        ];
        self.sim.set_state(&state);
        self.clock.start();
        Ok(self.observation())
    }
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        self.clock.check(&self.spec.action, action)?;
        let u = action[0] as f64;
        self.sim.step(&[u], self.cfg.frame_skip)?;
        let truncated = self.clock.tick(false, self.cfg.max_episode_steps);
        let reward = self.reward(u);
        Ok(Step {
            obs: self.observation(),
            reward,
            terminated: false,
            truncated,
            info: vec![("ctrl_cost", -0.1 * u.abs())],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn starts_hanging_down_and_still() {
        let mut env = Cartpole::new(CartpoleConfig::default()).unwrap();
        let o = env.reset(Some(0)).unwrap();
        assert!(
            (o[1] + 1.0).abs() < 1e-6 && o[2].abs() < 1e-6,
            "cos θ = -1 at the start: {o:?}"
        );
        assert_eq!((o[0], o[3], o[4]), (0.0, 0.0, 0.0));
        assert_eq!(env.sim().timestep(), 0.01);
    }

    #[test]
    fn sparse_reward_pays_only_when_balanced_and_centred() {
        let mut env = Cartpole::new(CartpoleConfig::default()).unwrap();
        env.reset(Some(0)).unwrap();
        assert_eq!(env.reward(0.5), -0.05);
        env.sim.set_state(&[0.0, 0.05, 0.1, 0.2, -0.3]);
        assert!((env.reward(0.5) - 0.95).abs() < 1e-12);
        env.sim.set_state(&[0.0, 0.15, 0.1, 0.2, -0.3]);
        assert_eq!(env.reward(0.0), 0.0, "|x| >= 0.1 gets no bonus");
    }

    #[test]
    fn hanging_pole_is_a_stable_equilibrium_without_force() {
        let mut env = Cartpole::new(CartpoleConfig::default()).unwrap();
        env.reset(Some(0)).unwrap();
        for _ in 0..500 {
            env.step(&[0.0]).unwrap();
        }
        let o = env.observation();
        assert!((o[1] + 1.0).abs() < 1e-9 && o[0].abs() < 1e-9, "{o:?}");
    }

    /// The sparse bonus of eq. A.30 is reachable from the hanging start within one episode:
    /// an energy-pumping swing-up hands over to an LQR on MuJoCo's own linearisation at the
    /// top, and the episode collects the bonus. (A learner that never sees the bonus is then
    /// failing to explore, not facing an unsolvable task.)
    #[test]
    fn swing_up_controller_reaches_the_sparse_bonus() {
        use nalgebra::{Matrix1, Matrix4, Matrix4x1, Vector4};
        let mut env = Cartpole::new(CartpoleConfig::default()).unwrap();
        env.reset(Some(0)).unwrap();
        // the LQR gain at the upright equilibrium, from a discrete Riccati iteration on
        // central differences of one RK4 step (mjd_transitionFD does not take RK4)
        let mut top = Cartpole::new(CartpoleConfig::default()).unwrap();
        let mut next = |s: Vector4<f64>, u: f64| -> Vector4<f64> {
            top.sim.set_state(&[0.0, s[0], s[1], s[2], s[3]]);
            top.sim.step(&[u], 1).unwrap();
            let (q, v) = (top.sim.data().qpos(), top.sim.data().qvel());
            Vector4::new(q[0], q[1], v[0], v[1])
        };
        let h = 1e-6;
        let mut a = Matrix4::zeros();
        for j in 0..4 {
            let e = Vector4::ith(j, h);
            a.set_column(j, &((next(e, 0.0) - next(-e, 0.0)) / (2.0 * h)));
        }
        let b: Matrix4x1<f64> =
            (next(Vector4::zeros(), h) - next(Vector4::zeros(), -h)) / (2.0 * h);
        let (q, r) = (
            Matrix4::from_diagonal(&Vector4::new(10.0, 10.0, 1.0, 1.0)),
            Matrix1::new(1.0),
        );
        let mut p = q;
        for _ in 0..5000 {
            let k = (r + b.transpose() * p * b).try_inverse().unwrap() * b.transpose() * p * a;
            p = q + a.transpose() * p * (a - b * k);
        }
        let k = (r + b.transpose() * p * b).try_inverse().unwrap() * b.transpose() * p * a;
        // pole about its hinge: a 1 m rod of 0.1 kg, its centre of mass 0.5 m up
        let (inertia, mgl) = (0.1 / 3.0, 0.1 * 9.81 * 0.5);
        let (mut first, mut paid) = (None, 0);
        for t in 0..1000 {
            let (qp, qv) = (
                env.sim.data().qpos().to_vec(),
                env.sim.data().qvel().to_vec(),
            );
            let (x, th, xd, thd) = (qp[0], qp[1], qv[0], qv[1]);
            let err = (th + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI)
                - std::f64::consts::PI;
            let u = if err.cos() > 0.8 {
                -(k * Vector4::new(x, err, xd, thd))[0]
            } else {
                // energy zero at upright rest; dE/dt = −m l a θ̇ cos θ, so push a ∝ (E − 0)·θ̇ cos θ
                let energy = 0.5 * inertia * thd * thd + mgl * (err.cos() - 1.0);
                5.0 * energy * thd * err.cos() - 0.5 * x - 0.5 * xd
            };
            let s = env.step(&[u.clamp(-1.0, 1.0) as f32]).unwrap();
            if s.reward > 0.5 {
                paid += 1;
                first.get_or_insert(t);
            }
        }
        assert!(
            paid >= 100,
            "the bonus was paid on {paid} steps (first at {first:?}); the swing-up failed"
        );
        eprintln!("swing-up: bonus from step {first:?}, paid on {paid} of 1000 steps");
    }

    #[test]
    fn stays_finite_for_10k_random_steps() {
        let mut env = Cartpole::new(CartpoleConfig {
            init_noise: 0.01,
            ..Default::default()
        })
        .unwrap();
        let mut rng = StdRng::seed_from_u64(1);
        env.reset(Some(1)).unwrap();
        for _ in 0..10_000 {
            let a = [rng.random_range(-1.0f32..=1.0)];
            let s = env.step(&a).unwrap();
            assert!(s.obs.iter().all(|v| v.is_finite()));
            // the slider limit is soft (solreflimit 0.08 s): a few cm of overshoot, no more
            assert!(
                s.obs[0].abs() <= 1.9,
                "the slider limit holds the cart: x = {}",
                s.obs[0]
            );
            if s.truncated {
                env.reset(None).unwrap();
            }
        }
    }
}
