//! Mountain Car for policy evaluation (A.2.2): gym's `MountainCarContinuous-v0` dynamics
//! ([`crate::mountain_car`]) under the fixed policy "push right (+1) when the velocity is
//! positive, else left (−1)". The reward is gym's: −0.1·a² per step, +100 on reaching the
//! flag, which terminates the episode.
use rand::{rngs::StdRng, Rng};

use super::{normalise, Transitions};
use crate::mountain_car::{MountainCarContinuous, MAX_POSITION, MAX_SPEED, MIN_POSITION};

/// Lower corner `[position, velocity]` of the state space.
pub const LOW: [f64; 2] = [MIN_POSITION as f64, -MAX_SPEED as f64];
/// Upper corner of the state space.
pub const HIGH: [f64; 2] = [MAX_POSITION as f64, MAX_SPEED as f64];

/// The evaluated policy.
pub fn policy(s: [f32; 2]) -> f32 {
    if s[1] > 0.0 {
        1.0
    } else {
        -1.0
    }
}

/// One step of the policy: `(next_state, reward, terminal)`.
pub fn step(s: [f32; 2]) -> ([f32; 2], f64, bool) {
    MountainCarContinuous::transition(s, policy(s))
}

/// The observation the learner sees: position and velocity scaled to `[-1, 1]`.
pub fn observe(s: [f32; 2]) -> [f32; 2] {
    [
        normalise(s[0] as f64, LOW[0], HIGH[0]),
        normalise(s[1] as f64, LOW[1], HIGH[1]),
    ]
}

/// `n` on-policy transitions, each from a state drawn uniformly at random (A.2.2).
pub fn dataset(n: usize, rng: &mut StdRng) -> Transitions {
    let mut d = Transitions::new(2);
    for _ in 0..n {
        let s = [
            rng.random_range(LOW[0] as f32..=HIGH[0] as f32),
            rng.random_range(LOW[1] as f32..=HIGH[1] as f32),
        ];
        let (s2, r, term) = step(s);
        d.push(&observe(s), r, &observe(s2), term);
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn policy_pumps_energy_and_reaches_the_flag_from_rest() {
        let mut s = [-0.5f32, 0.0];
        let mut reached = false;
        for _ in 0..999 {
            let (n, r, term) = step(s);
            assert!((r + 0.1).abs() < 1e-9 || term);
            s = n;
            if term {
                reached = true;
                break;
            }
        }
        assert!(reached);
        assert_eq!(observe([MIN_POSITION, -MAX_SPEED]), [-1.0, -1.0]);
    }
}
