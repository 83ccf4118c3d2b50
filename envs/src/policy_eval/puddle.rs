//! Puddle World (Boyan & Moore 1995; Sutton 1996's constants) with the random up/down policy
//! of thesis A.2.2.
//!
//! The agent moves in `[0, 1]²`: each action shifts it by 0.05 along one axis plus Gaussian
//! noise (std 0.01 per coordinate), clipped to the square. Every step costs −1, and
//! `−400·(0.1 − d)` per puddle whose centre segment is `d < 0.1` away. The episode terminates
//! on entering the goal corner `x + y ≥ 1.9`. Puddles: segments `(0.1, 0.75)–(0.45, 0.75)`
//! and `(0.45, 0.4)–(0.45, 0.8)`, radius 0.1.
use rand::{rngs::StdRng, Rng};
use rand_distr::{Distribution, Normal};

use super::{normalise, Transitions};

/// Step length of an action.
pub const STEP: f64 = 0.05;
/// Puddle radius.
pub const RADIUS: f64 = 0.1;
/// The two puddles' centre segments.
pub const PUDDLES: [[[f64; 2]; 2]; 2] = [[[0.1, 0.75], [0.45, 0.75]], [[0.45, 0.4], [0.45, 0.8]]];

/// Puddle World dynamics and the evaluated policy.
#[derive(Clone, Copy, Debug)]
pub struct PuddleWorld {
    /// Std of the per-coordinate Gaussian motion noise.
    pub noise: f64,
}

impl Default for PuddleWorld {
    fn default() -> Self {
        Self { noise: 0.01 }
    }
}

fn segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let t = (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / (dx * dx + dy * dy)).clamp(0.0, 1.0);
    ((p[0] - a[0] - t * dx).powi(2) + (p[1] - a[1] - t * dy).powi(2)).sqrt()
}

impl PuddleWorld {
    /// Lower corner of the state space.
    pub const LOW: [f64; 2] = [0.0, 0.0];
    /// Upper corner of the state space.
    pub const HIGH: [f64; 2] = [1.0, 1.0];

    /// The puddle penalty at `p` (≤ 0).
    pub fn puddle_penalty(p: [f64; 2]) -> f64 {
        PUDDLES
            .iter()
            .map(|s| segment_distance(p, s[0], s[1]))
            .filter(|d| *d < RADIUS)
            .map(|d| -400.0 * (RADIUS - d))
            .sum()
    }

    /// In the goal corner.
    pub fn is_goal(p: [f64; 2]) -> bool {
        p[0] + p[1] >= 1.9
    }

    /// One step of the policy: up or down with probability 1/2 each (A.2.2).
    /// Returns `(next_state, reward, terminal)`; the reward is that of the state entered.
    pub fn step(&self, s: [f64; 2], rng: &mut StdRng) -> ([f64; 2], f64, bool) {
        let dy = if rng.random_bool(0.5) { STEP } else { -STEP };
        let n = Normal::new(0.0, self.noise.max(1e-300)).expect("finite std");
        let (ex, ey) = if self.noise > 0.0 {
            (n.sample(rng), n.sample(rng))
        } else {
            (0.0, 0.0)
        };
        let next = [
            (s[0] + ex).clamp(0.0, 1.0),
            (s[1] + dy + ey).clamp(0.0, 1.0),
        ];
        (next, -1.0 + Self::puddle_penalty(next), Self::is_goal(next))
    }

    /// The observation the learner sees: the state scaled to `[-1, 1]²`.
    pub fn observe(s: [f64; 2]) -> [f32; 2] {
        [
            normalise(s[0], Self::LOW[0], Self::HIGH[0]),
            normalise(s[1], Self::LOW[1], Self::HIGH[1]),
        ]
    }

    /// `n` on-policy transitions, each from a state drawn uniformly at random (A.2.2).
    pub fn dataset(&self, n: usize, rng: &mut StdRng) -> Transitions {
        let mut d = Transitions::new(2);
        for _ in 0..n {
            let s = [rng.random_range(0.0..=1.0), rng.random_range(0.0..=1.0)];
            let (s2, r, term) = self.step(s, rng);
            d.push(&Self::observe(s), r, &Self::observe(s2), term);
        }
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn puddle_penalty_is_deepest_on_the_segment() {
        assert_eq!(PuddleWorld::puddle_penalty([0.9, 0.1]), 0.0);
        assert!((PuddleWorld::puddle_penalty([0.3, 0.75]) + 40.0).abs() < 1e-12);
        assert!((PuddleWorld::puddle_penalty([0.3, 0.8]) + 20.0).abs() < 1e-9);
    }

    #[test]
    fn steps_move_vertically_and_stay_in_the_square() {
        let w = PuddleWorld { noise: 0.0 };
        let mut rng = StdRng::seed_from_u64(0);
        for _ in 0..100 {
            let (n, r, _) = w.step([0.9, 0.98], &mut rng);
            assert_eq!(n[0], 0.9);
            assert!(n[1] == 1.0 || (n[1] - 0.93).abs() < 1e-12);
            assert!(r <= -1.0);
        }
        let d = w.dataset(50, &mut rng);
        assert_eq!(d.len(), 50);
        assert!(d
            .obs
            .iter()
            .chain(&d.next_obs)
            .all(|x| (-1.0..=1.0).contains(x)));
    }
}
