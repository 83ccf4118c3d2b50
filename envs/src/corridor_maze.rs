//! CorridorMaze (thesis §4.5, appendix B.3.1), the controlled domain of APES.
//!
//! The state is `s = (c, l)`: corridor `c ∈ {0, .., Nc}` (0 is the hallway where all corridors
//! meet) and depth `l ∈ {0, .., Nl}`, starting at `(0, 0)`. The action `a ∈ [0, 1]` moves the
//! agent by B.3.1's deterministic transition:
//!
//! ```text
//! f0(a)    = (0, 0)                                   if a > w/2
//!            (min(⌊(2a/w)·Nc⌋ + 1, Nc), 1)            otherwise         (in the hallway)
//! f1(s, a) = l − 1  if a ∈ [(c − 1)/Nc, (c − 1 + w/2)/Nc] and l > 0      (back)
//!            l + 1  if a ∈ [(c − w/2)/Nc, c/Nc] and l < Nl               (deeper)
//!            l      otherwise,                and c ← 0 once l = 0        (in corridor c)
//! ```
//!
//! The observation is the length-`Nc` vector holding the depth `l` (raw, as B.3.1 writes it)
//! at entry `c` and 0 elsewhere, followed by the task id: the one-hot of the corridor to
//! traverse next ([`OBS_STATE`] and [`OBS_TASK`] are the two slices). A cycle of corridor `k`
//! is: enter it, reach depth `Nl`, and return to the hallway. The task is a sequence of
//! cycles; rewards are *semi-sparse* (1 on reaching the end of the designated corridor and 1
//! on returning to the hallway after it) or *sparse* (1 once the whole sequence is done).
//! The episode terminates when the sequence is done (nothing more can be earned).
//!
//! **Geometry: 4 physical corridors in every task.** Table 4.3's fixed-mask densities (S 0.04,
//! H1 0.05, H10 0.50, H20 1.00) come out exactly for 20 history slots of (4-entry
//! observation + 1 action), so the thesis' prior reads a 4-corridor maze whatever the task:
//! `Nc = 4` in the transition and the observation, and a task's "Nc" is the number of
//! corridors in its sequence. Source tasks (behavioural cloning): corridors 1, 2 in that
//! order, semi-sparse, 24 steps (two 12-step cycles). "Interpolate" (the transfer task with
//! Nc = 2): sparse, corridors 2, 1, 30 steps, maximum return 1. "Extrapolate" (Nc = 4):
//! semi-sparse, corridors 1, 2, 3, 4, 60 steps, maximum return 8. The thesis does not give
//! the extrapolated order; 1..4 visits the two corridors the prior has never seen last.
//!
//! The expert samples `a` uniformly inside the interval that moves it optimally from the
//! current state (B.3.1's "Expert Setup"); it reads the state only, so DAgger can hand control
//! back to it anywhere, also in a wrong corridor (it walks back out).
use rand::Rng;
#[cfg(test)]
use rand::{rngs::StdRng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::{BoxSpace, Env, EnvError, EnvSpec, EpisodeClock, Space, Step};

/// Physical corridors (see the module doc).
pub const CORRIDORS: usize = 4;
/// The observation's depth slice (entry `c − 1` holds the depth in corridor `c`).
pub const OBS_STATE: std::ops::Range<usize> = 0..CORRIDORS;
/// The observation's task-id slice (one-hot of the corridor to traverse next).
pub const OBS_TASK: std::ops::Range<usize> = CORRIDORS..2 * CORRIDORS;

/// Which reward the task pays.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CorridorReward {
    /// 1 at the end of the designated corridor and 1 on returning after it.
    SemiSparse,
    /// 1 when the whole sequence is done.
    Sparse,
}

/// One CorridorMaze task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CorridorMazeConfig {
    /// The corridors to traverse, in order (each in `1..=4`).
    pub sequence: Vec<usize>,
    /// The reward.
    pub reward: CorridorReward,
    /// Corridor length `Nl` (B.3.1: 6).
    pub depth: usize,
    /// Width `w` of the action intervals that move the agent (B.3.1: 0.9).
    pub width: f64,
    /// Time limit (source 24, interpolate 30, extrapolate 60).
    pub max_episode_steps: usize,
}

impl CorridorMazeConfig {
    /// The source task of behavioural cloning: corridors 1, 2, semi-sparse, 24 steps.
    pub fn source() -> Self {
        Self {
            sequence: vec![1, 2],
            reward: CorridorReward::SemiSparse,
            depth: 6,
            width: 0.9,
            max_episode_steps: 24,
        }
    }
    /// The interpolated transfer task: corridors 2, 1, sparse, 30 steps.
    pub fn interpolate() -> Self {
        Self {
            sequence: vec![2, 1],
            reward: CorridorReward::Sparse,
            max_episode_steps: 30,
            ..Self::source()
        }
    }
    /// The extrapolated transfer task: corridors 1..4, semi-sparse, 60 steps.
    pub fn extrapolate() -> Self {
        Self {
            sequence: vec![1, 2, 3, 4],
            max_episode_steps: 60,
            ..Self::source()
        }
    }
    /// The most a policy can earn: 1 (sparse) or 2 per corridor (semi-sparse).
    pub fn max_return(&self) -> f64 {
        match self.reward {
            CorridorReward::Sparse => 1.0,
            CorridorReward::SemiSparse => 2.0 * self.sequence.len() as f64,
        }
    }
    /// A description of what is wrong, if anything.
    pub fn problem(&self) -> Option<String> {
        if self.sequence.is_empty() || self.sequence.iter().any(|c| !(1..=CORRIDORS).contains(c)) {
            return Some(format!(
                "sequence {:?}: expected a non-empty list of corridors in 1..={CORRIDORS}",
                self.sequence
            ));
        }
        if !(1..=1000).contains(&self.depth) {
            return Some(format!("depth {}: expected 1..=1000", self.depth));
        }
        if !(self.width > 0.0 && self.width <= 1.0) {
            return Some(format!("width {}: expected a number in (0, 1]", self.width));
        }
        None
    }
}

/// B.3.1's transition from corridor `c`, depth `l` under action `a`: the next `(c, l)`.
pub fn transition(c: usize, l: usize, a: f64, depth: usize, width: f64) -> (usize, usize) {
    let n = CORRIDORS as f64;
    if c == 0 {
        // f0: enter a corridor, or stay in the hallway
        if a > width / 2.0 {
            return (0, 0);
        }
        let k = ((2.0 * a / width * n).floor() as usize + 1).min(CORRIDORS);
        return (k, 1);
    }
    let cf = c as f64;
    let back = ((cf - 1.0) / n..=(cf - 1.0 + width / 2.0) / n).contains(&a);
    let deeper = ((cf - width / 2.0) / n..=cf / n).contains(&a);
    let l_new = if back && l > 0 {
        l - 1
    } else if deeper && l < depth {
        l + 1
    } else {
        l
    };
    (if l_new == 0 { 0 } else { c }, l_new)
}

/// The maze with one task.
pub struct CorridorMaze {
    cfg: CorridorMazeConfig,
    c: usize,
    l: usize,
    /// Index into the sequence of the corridor to traverse next.
    next: usize,
    /// The designated corridor's end was reached; returning completes its cycle.
    reached_end: bool,
    clock: EpisodeClock,
    spec: EnvSpec,
}

impl CorridorMaze {
    /// The maze for `cfg`; an invalid task is an error naming the field.
    pub fn new(cfg: CorridorMazeConfig) -> Result<Self, String> {
        if let Some(p) = cfg.problem() {
            return Err(format!("CorridorMaze: {p}"));
        }
        let mut high = vec![cfg.depth as f32; CORRIDORS];
        high.extend([1.0; CORRIDORS]);
        Ok(Self {
            spec: EnvSpec {
                id: "CorridorMaze".into(),
                observation: Space::Box(BoxSpace::new(vec![0.0; 2 * CORRIDORS], high)),
                action: Space::Box(BoxSpace::uniform(1, 0.0, 1.0)),
                max_episode_steps: cfg.max_episode_steps,
            },
            cfg,
            c: 0,
            l: 0,
            next: 0,
            reached_end: false,
            clock: EpisodeClock::default(),
        })
    }

    /// The task.
    pub fn config(&self) -> &CorridorMazeConfig {
        &self.cfg
    }

    /// The state `(c, l)`.
    pub fn state(&self) -> (usize, usize) {
        (self.c, self.l)
    }

    /// The current observation: depths, then the task id (all zero once the sequence is done).
    pub fn observation(&self) -> Vec<f32> {
        let mut o = vec![0.0; 2 * CORRIDORS];
        if self.c > 0 {
            o[OBS_STATE.start + self.c - 1] = self.l as f32;
        }
        if let Some(&k) = self.cfg.sequence.get(self.next) {
            o[OBS_TASK.start + k - 1] = 1.0;
        }
        o
    }

    /// A short name for every observation entry, in order (figure axes).
    pub fn observation_names() -> Vec<String> {
        let depth = (1..=CORRIDORS).map(|c| format!("depth {c}"));
        depth
            .chain((1..=CORRIDORS).map(|c| format!("task {c}")))
            .collect()
    }

    /// The interval of actions that move the agent optimally from the current state.
    pub fn expert_interval(&self) -> (f64, f64) {
        let (n, w) = (CORRIDORS as f64, self.cfg.width);
        let Some(&k) = self.cfg.sequence.get(self.next) else {
            // the sequence is done: staying in the hallway is as good as anything
            return (w / 2.0, 1.0);
        };
        if self.c == 0 {
            let kf = k as f64;
            return ((kf - 1.0) * w / (2.0 * n), kf * w / (2.0 * n));
        }
        let c = self.c as f64;
        if self.c == k && !self.reached_end {
            ((c - w / 2.0) / n, c / n)
        } else {
            ((c - 1.0) / n, (c - 1.0 + w / 2.0) / n)
        }
    }

    /// An expert action: uniform inside [`CorridorMaze::expert_interval`] (its ends kept
    /// out, where float rounding could land on a neighbouring interval), from `rng`.
    pub fn expert_action(&self, rng: &mut impl Rng) -> f32 {
        let (lo, hi) = self.expert_interval();
        let margin = 1e-4 * (hi - lo);
        rng.random_range(lo + margin..hi - margin) as f32
    }

    /// The middle of the expert's interval: what its uniform actions scatter around.
    pub fn expert_mean_action(&self) -> f32 {
        let (lo, hi) = self.expert_interval();
        (0.5 * (lo + hi)) as f32
    }
}

impl Env for CorridorMaze {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }
    /// The maze is deterministic: `seed` has nothing to reseed.
    fn reset(&mut self, _seed: Option<u64>) -> Result<Vec<f32>, EnvError> {
        (self.c, self.l, self.next, self.reached_end) = (0, 0, 0, false);
        self.clock.start();
        Ok(self.observation())
    }
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        self.clock.check(&self.spec.action, action)?;
        let (depth, width) = (self.cfg.depth, self.cfg.width);
        (self.c, self.l) = transition(self.c, self.l, action[0] as f64, depth, width);
        let mut reward = 0.0;
        let semi = self.cfg.reward == CorridorReward::SemiSparse;
        let mut terminated = false;
        if let Some(&k) = self.cfg.sequence.get(self.next) {
            if self.c == k && self.l == depth && !self.reached_end {
                // half a cycle: the end of the designated corridor
                self.reached_end = true;
                reward += semi as u8 as f64;
            } else if self.reached_end && self.c == 0 {
                // back in the hallway: the cycle is complete
                self.reached_end = false;
                self.next += 1;
                reward += semi as u8 as f64;
                terminated = self.next == self.cfg.sequence.len();
                if terminated && !semi {
                    reward = 1.0;
                }
            }
        }
        let truncated = self.clock.tick(terminated, self.cfg.max_episode_steps);
        Ok(Step {
            obs: self.observation(),
            reward,
            terminated,
            truncated,
            info: vec![("cycles_done", self.next as f64)],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// f0 and f1 at hand-picked actions (w = 0.9, Nc = 4: corridor k is entered with
    /// a ∈ [0.1125(k − 1), 0.1125k); in corridor c, back is [(c−1)/4, (c−0.55)/4] and deeper
    /// [(c−0.45)/4, c/4]).
    #[test]
    fn transitions_follow_b31() {
        let t = |c, l, a| transition(c, l, a, 6, 0.9);
        assert_eq!(t(0, 0, 0.46), (0, 0), "a > w/2 stays in the hallway");
        assert_eq!(t(0, 0, 0.0), (1, 1));
        assert_eq!(t(0, 0, 0.12), (2, 1));
        assert_eq!(t(0, 0, 0.34), (4, 1));
        assert_eq!(t(0, 0, 0.45), (4, 1), "a = w/2 clips to the last corridor");
        assert_eq!(t(2, 3, 0.40), (2, 4), "deeper in corridor 2: [0.3875, 0.5]");
        assert_eq!(t(2, 3, 0.30), (2, 2), "back in corridor 2: [0.25, 0.3625]");
        assert_eq!(t(2, 3, 0.37), (2, 3), "between the intervals: stay");
        assert_eq!(t(2, 3, 0.80), (2, 3), "another corridor's interval: stay");
        assert_eq!(t(2, 6, 0.45), (2, 6), "no deeper than Nl");
        assert_eq!(t(3, 1, 0.55), (0, 0), "back to depth 0 is the hallway");
    }

    /// A hand-traced episode of the source task: enter 1, walk to its end (+1), walk back
    /// (+1), then corridor 2 the same way; the sequence ends the episode after 24 steps.
    #[test]
    fn semi_sparse_rewards_on_a_hand_traced_episode() {
        let mut env = CorridorMaze::new(CorridorMazeConfig::source()).unwrap();
        let obs = env.reset(Some(0)).unwrap();
        assert_eq!(obs, vec![0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
        let mut rewards = Vec::new();
        let mut last = None;
        // corridor 1: enter, 5 deeper, 6 back; corridor 2 the same
        for a in [0.05].into_iter().chain([0.2; 5]).chain([0.05; 6]) {
            let s = env.step(&[a]).unwrap();
            rewards.push(s.reward);
            if rewards.len() == 3 {
                assert_eq!(s.obs[..4], [3.0, 0.0, 0.0, 0.0], "depth 3 in corridor 1");
            }
            last = Some(s);
        }
        assert_eq!(
            last.as_ref().unwrap().obs[4..],
            [0.0, 1.0, 0.0, 0.0],
            "next: 2"
        );
        for a in [0.15].into_iter().chain([0.45; 5]).chain([0.27; 6]) {
            last = Some(env.step(&[a]).unwrap());
            rewards.push(last.as_ref().unwrap().reward);
        }
        let r = |i: usize| rewards[i];
        assert_eq!((r(5), r(11), r(17), r(23)), (1.0, 1.0, 1.0, 1.0));
        assert_eq!(rewards.iter().sum::<f64>(), 4.0);
        let last = last.unwrap();
        assert!(last.terminated && !last.truncated);
        assert!(env.step(&[0.5]).is_err(), "the episode is over");
    }

    /// Sparse pays once, at the end; turning back before a corridor's end earns nothing and
    /// completes no cycle; a wrong corridor earns nothing.
    #[test]
    fn sparse_reward_only_for_the_whole_sequence() {
        let mut env = CorridorMaze::new(CorridorMazeConfig::interpolate()).unwrap();
        env.reset(None).unwrap();
        let mut total = 0.0;
        // corridor 1 first (the task wants 2): nothing
        for a in [0.05].into_iter().chain([0.2; 5]).chain([0.05; 6]) {
            total += env.step(&[a]).unwrap().reward;
        }
        assert_eq!((total, env.state()), (0.0, (0, 0)));
        let mut last = None;
        for a in [0.15].into_iter().chain([0.45; 5]).chain([0.27; 6]) {
            last = Some(env.step(&[a]).unwrap());
        }
        assert_eq!(last.unwrap().reward, 0.0, "half the sequence pays nothing");
        assert!(!env.step(&[0.46]).unwrap().truncated);
        // corridor 1, which was due second: the sequence completes at step 37 > 30
        let mut steps = 0;
        let mut end = None;
        for a in [0.05].into_iter().chain([0.2; 5]).chain([0.05; 6]) {
            let s = env.step(&[a]).unwrap();
            steps += 1;
            if s.terminated || s.truncated {
                end = Some(s);
                break;
            }
        }
        let end = end.unwrap();
        assert!(
            end.truncated && end.reward == 0.0 && steps == 5,
            "time limit at step 30"
        );
    }

    /// The expert earns the maximum return on every task, from every seed, and (where the
    /// time limit leaves room) recovers after being put into a wrong corridor, as DAgger does.
    #[test]
    fn the_expert_reaches_the_maximum_return_on_every_task() {
        for cfg in [
            CorridorMazeConfig::source(),
            CorridorMazeConfig::interpolate(),
            CorridorMazeConfig::extrapolate(),
        ] {
            for seed in 0..20 {
                let mut env = CorridorMaze::new(cfg.clone()).unwrap();
                let mut rng = StdRng::seed_from_u64(seed);
                env.reset(Some(seed)).unwrap();
                let (mut total, mut steps) = (0.0, 0);
                loop {
                    // a wrong turn at the start of every third episode
                    let slack = cfg.max_episode_steps >= 12 * cfg.sequence.len() + 3;
                    let a = if slack && seed % 3 == 0 && steps < 2 {
                        0.4
                    } else {
                        env.expert_action(&mut rng)
                    };
                    let s = env.step(&[a]).unwrap();
                    (total, steps) = (total + s.reward, steps + 1);
                    if s.terminated || s.truncated {
                        assert!(s.terminated, "{cfg:?} seed {seed}: ran out of time");
                        break;
                    }
                }
                assert_eq!(total, cfg.max_return(), "{cfg:?} seed {seed}");
            }
        }
        assert_eq!(CorridorMazeConfig::extrapolate().max_return(), 8.0);
    }

    #[test]
    fn passes_the_env_checker_and_rejects_bad_tasks() {
        let mut env = CorridorMaze::new(CorridorMazeConfig::extrapolate()).unwrap();
        crate::check_env(&mut env, 3, 60).unwrap();
        let bad = CorridorMazeConfig {
            sequence: vec![1, 5],
            ..CorridorMazeConfig::source()
        };
        let e = CorridorMaze::new(bad).err().unwrap();
        assert!(e.contains("sequence") && e.contains("1..=4"), "{e}");
    }
}
