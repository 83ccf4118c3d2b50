//! `MountainCarContinuous-v0` with gym's exact constants and update order
//! (gym/envs/classic_control/continuous_mountain_car.py, TimeLimit 999).
use rand::{rngs::StdRng, Rng, SeedableRng};

use crate::{reseed, BoxSpace, Env, EnvError, EnvSpec, EpisodeClock, Space, Step};

/// Gym's constants.
pub const MIN_POSITION: f32 = -1.2;
/// Right wall.
pub const MAX_POSITION: f32 = 0.6;
/// Speed limit (both directions).
pub const MAX_SPEED: f32 = 0.07;
/// The flag.
pub const GOAL_POSITION: f32 = 0.45;
/// Minimum speed at the flag.
pub const GOAL_VELOCITY: f32 = 0.0;
/// Engine power per unit action.
pub const POWER: f64 = 0.0015;
/// Gym's TimeLimit wrapper for the -v0 registration.
pub const MAX_EPISODE_STEPS: usize = 999;

/// The car on a 1-D hill: observation `[position, velocity]`, action `[force] ∈ [-1, 1]`.
/// Reward: 100 on reaching the flag, minus `0.1·a²` every step (gym uses the unclipped action).
#[derive(Clone, Debug)]
pub struct MountainCarContinuous {
    state: [f32; 2],
    clock: EpisodeClock,
    rng: StdRng,
    spec: EnvSpec,
}

impl Default for MountainCarContinuous {
    fn default() -> Self {
        Self::new()
    }
}

impl MountainCarContinuous {
    /// A new env; call [`Env::reset`] before stepping.
    pub fn new() -> Self {
        Self {
            state: [0.0; 2],
            clock: EpisodeClock::default(),
            rng: StdRng::seed_from_u64(0),
            spec: EnvSpec {
                id: "MountainCarContinuous-v0".into(),
                observation: Space::Box(BoxSpace::new(
                    vec![MIN_POSITION, -MAX_SPEED],
                    vec![MAX_POSITION, MAX_SPEED],
                )),
                action: Space::Box(BoxSpace::uniform(1, -1.0, 1.0)),
                max_episode_steps: MAX_EPISODE_STEPS,
            },
        }
    }
    /// The current `[position, velocity]`.
    pub fn state(&self) -> [f32; 2] {
        self.state
    }
    /// Sets the state directly (for evaluation grids and ground-truth rollouts).
    pub fn set_state(&mut self, state: [f32; 2]) {
        self.state = state;
        self.clock.start();
    }
    /// Gym's transition on a raw state; returns `(next_state, reward, terminated)`.
    /// Computed in f64 from the f32 state and stored back as f32, as gym's numpy code does.
    pub fn transition(state: [f32; 2], action: f32) -> ([f32; 2], f64, bool) {
        let (mut position, mut velocity) = (state[0] as f64, state[1] as f64);
        let force = (action as f64).clamp(-1.0, 1.0);
        velocity += force * POWER - 0.0025 * (3.0 * position).cos();
        velocity = velocity.clamp(-MAX_SPEED as f64, MAX_SPEED as f64);
        position += velocity;
        position = position.clamp(MIN_POSITION as f64, MAX_POSITION as f64);
        if position == MIN_POSITION as f64 && velocity < 0.0 {
            velocity = 0.0;
        }
        let terminated = position >= GOAL_POSITION as f64 && velocity >= GOAL_VELOCITY as f64;
        let mut reward = if terminated { 100.0 } else { 0.0 };
        reward -= (action as f64).powi(2) * 0.1;
        ([position as f32, velocity as f32], reward, terminated)
    }
}

impl Env for MountainCarContinuous {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }
    fn reset(&mut self, seed: Option<u64>) -> Result<Vec<f32>, EnvError> {
        reseed(&mut self.rng, seed);
        self.state = [self.rng.random_range(-0.6f32..-0.4), 0.0];
        self.clock.start();
        Ok(self.state.to_vec())
    }
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        self.clock.check(&self.spec.action, action)?;
        let (next, reward, terminated) = Self::transition(self.state, action[0]);
        self.state = next;
        let truncated = self.clock.tick(terminated, MAX_EPISODE_STEPS);
        let ctrl_cost = -0.1 * (action[0] as f64).powi(2);
        Ok(Step {
            obs: next.to_vec(),
            reward,
            terminated,
            truncated,
            info: vec![
                ("ctrl_cost", ctrl_cost),
                ("goal", if terminated { 100.0 } else { 0.0 }),
            ],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Values computed by hand from gym's update equations.
    #[test]
    fn one_step_matches_hand_computed_gym_update() {
        // v' = 0 + 1*0.0015 - 0.0025*cos(3*(-0.5)) = 0.0015 - 0.0025*0.0707372 = 0.00132315700
        // x' = -0.5 + 0.00132315700 = -0.49867684300
        let (s, r, t) = MountainCarContinuous::transition([-0.5, 0.0], 1.0);
        assert!((s[1] as f64 - 0.001_323_157).abs() < 1e-8, "v = {}", s[1]);
        assert!(
            (s[0] as f64 - (-0.498_676_843)).abs() < 1e-7,
            "x = {}",
            s[0]
        );
        assert!((r - (-0.1)).abs() < 1e-12);
        assert!(!t);
    }

    #[test]
    fn left_wall_stops_the_car_and_goal_pays_100() {
        let (s, _, _) = MountainCarContinuous::transition([-1.2, -0.05], -1.0);
        assert_eq!(s, [-1.2, 0.0]);
        // at x=0.44, v=0.07 the car crosses 0.45 moving right: terminal, +100 - 0.1*0.25
        let (s, r, t) = MountainCarContinuous::transition([0.44, 0.07], 0.5);
        assert!(t && s[0] >= 0.45);
        assert!((r - (100.0 - 0.025)).abs() < 1e-9);
    }

    #[test]
    fn speed_is_clipped() {
        // at x = π/6 gravity vanishes (cos 3x = 0): v = 0.07 + 0.0015 must be clipped
        let (s, _, _) = MountainCarContinuous::transition([std::f32::consts::FRAC_PI_6, 0.07], 1.0);
        assert_eq!(s[1], MAX_SPEED);
    }

    #[test]
    fn truncates_at_999_steps_and_rejects_out_of_range_actions() {
        let mut env = MountainCarContinuous::new();
        env.reset(Some(3)).unwrap();
        assert!(matches!(
            env.step(&[1.5]),
            Err(EnvError::InvalidAction { .. })
        ));
        let mut last = None;
        for _ in 0..MAX_EPISODE_STEPS {
            last = Some(env.step(&[0.0]).unwrap());
        }
        let last = last.unwrap();
        assert!(last.truncated && !last.terminated);
        assert!(matches!(env.step(&[0.0]), Err(EnvError::NeedsReset(_))));
    }

    #[test]
    fn reset_with_seed_is_reproducible_and_in_gym_range() {
        let mut a = MountainCarContinuous::new();
        let mut b = MountainCarContinuous::new();
        let (oa, ob) = (a.reset(Some(7)).unwrap(), b.reset(Some(7)).unwrap());
        assert_eq!(oa, ob);
        assert!(oa[0] >= -0.6 && oa[0] < -0.4 && oa[1] == 0.0);
    }
}
