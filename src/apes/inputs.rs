//! What each APES module reads (thesis B.3.2, table B.2): a tiled, flattened, left-zero-padded
//! history of observation slices and previous actions, plus slices read once at the current
//! step (the task id). Each module's selection is part of its config, so a domain decides what
//! a prior may see (CorridorMaze: the depth slice; CubeStack: proprioception only), and an
//! exported prior carries its own.
use serde::{Deserialize, Serialize};

/// One module's input: `current` slices of `x_t`, then `slots` history slots, oldest first,
/// each `[x_i[slot_obs...], a_{i−1}]` (the action slot only with `slot_action`); slots before
/// the episode's start are zeros, as is `a_{−1}`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputSpec {
    /// Observation ranges `[start, end)` read once, at the current step (e.g. the task id).
    #[serde(default)]
    pub current: Vec<[usize; 2]>,
    /// History slots (1: the current step only).
    pub slots: usize,
    /// Observation ranges `[start, end)` of every slot.
    pub slot_obs: Vec<[usize; 2]>,
    /// Whether every slot ends with the action taken before its observation.
    #[serde(default)]
    pub slot_action: bool,
}

fn span(ranges: &[[usize; 2]]) -> usize {
    ranges.iter().map(|[a, b]| b - a).sum()
}

impl InputSpec {
    /// Features of one history slot.
    pub fn slot_width(&self, act_dim: usize) -> usize {
        span(&self.slot_obs) + if self.slot_action { act_dim } else { 0 }
    }

    /// Features of the whole input.
    pub fn width(&self, act_dim: usize) -> usize {
        span(&self.current) + self.slots * self.slot_width(act_dim)
    }

    /// Features of the current-step part (they precede the history).
    pub fn current_width(&self) -> usize {
        span(&self.current)
    }

    /// What is wrong with this selection for observations of `obs_dim` entries, if anything.
    pub fn problem(&self, obs_dim: usize) -> Option<String> {
        if self.slots == 0 {
            return Some("slots = 0: expected at least 1".into());
        }
        if self.slot_obs.is_empty() && !self.slot_action {
            return Some("a slot reads nothing: give slot_obs or slot_action = true".into());
        }
        for [a, b] in self.current.iter().chain(&self.slot_obs) {
            if a >= b || *b > obs_dim {
                return Some(format!(
                    "range [{a}, {b}): expected 0 <= start < end <= {obs_dim} (the observation's length)"
                ));
            }
        }
        None
    }

    /// Appends the input at step `t` of an episode to `out`: `obs` holds the episode's
    /// observations `x_0, x_1, ..` (`obs_dim` each, at least `t + 1` of them), `act` its
    /// actions `a_0, a_1, ..` (`act_dim` each, at least `t`).
    pub fn fill(
        &self,
        obs: &[f32],
        act: &[f32],
        t: usize,
        obs_dim: usize,
        act_dim: usize,
        out: &mut Vec<f32>,
    ) {
        let x_t = &obs[t * obs_dim..(t + 1) * obs_dim];
        for [a, b] in &self.current {
            out.extend_from_slice(&x_t[*a..*b]);
        }
        let width = self.slot_width(act_dim);
        for back in (0..self.slots).rev() {
            let Some(i) = t.checked_sub(back) else {
                out.extend(std::iter::repeat_n(0.0, width));
                continue;
            };
            let x_i = &obs[i * obs_dim..(i + 1) * obs_dim];
            for [a, b] in &self.slot_obs {
                out.extend_from_slice(&x_i[*a..*b]);
            }
            if self.slot_action {
                match i.checked_sub(1) {
                    Some(j) => out.extend_from_slice(&act[j * act_dim..(j + 1) * act_dim]),
                    None => out.extend(std::iter::repeat_n(0.0, act_dim)),
                }
            }
        }
    }
}

/// A fixed information-gating mask over a history input (the APES-S/H* ablations, table
/// B.2): `S` keeps the current slot's observation part, `H{n}` the last `n` slots whole.
/// Anything read once (`current`) is kept.
pub fn fixed_mask(spec: &InputSpec, act_dim: usize, kind: FixedMask) -> Vec<f32> {
    let mut m = vec![1.0; spec.current_width()];
    let (obs_w, width) = (span(&spec.slot_obs), spec.slot_width(act_dim));
    for slot in 0..spec.slots {
        let back = spec.slots - 1 - slot;
        for e in 0..width {
            let keep = match kind {
                FixedMask::State => back == 0 && e < obs_w,
                FixedMask::History(n) => back < n,
            };
            m.push(keep as u8 as f32);
        }
    }
    m
}

/// Which fixed mask.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FixedMask {
    /// The current state only (APES-S).
    State,
    /// The last `n` slots (APES-H{n}).
    History(usize),
}

#[cfg(test)]
mod tests {
    use super::*;

    /// CorridorMaze's prior input (20 slots of 4 depths + 1 action): table 4.3's fixed-mask
    /// densities S 0.04, H1 0.05, H10 0.50, H20 1.00 come out exactly.
    #[test]
    fn fixed_mask_densities_are_table_4_3() {
        let prior = InputSpec {
            current: vec![],
            slots: 20,
            slot_obs: vec![[0, 4]],
            slot_action: true,
        };
        assert_eq!(prior.width(1), 100);
        let rho = |k| models::density(&fixed_mask(&prior, 1, k));
        assert_eq!(rho(FixedMask::State), 0.04);
        assert_eq!(rho(FixedMask::History(1)), 0.05);
        assert_eq!(rho(FixedMask::History(10)), 0.50);
        assert_eq!(rho(FixedMask::History(20)), 1.00);
        // H1 keeps the newest slot: its 4 depths and a_{t-1}, the last 5 entries
        let h1 = fixed_mask(&prior, 1, FixedMask::History(1));
        assert!(h1[95..].iter().all(|&v| v == 1.0) && h1[..95].iter().all(|&v| v == 0.0));
    }

    /// A 3-slot history at t = 1: one zero slot on the left, then (x_0, a_{-1} = 0),
    /// then (x_1, a_0); the task slice once in front.
    #[test]
    fn history_is_left_zero_padded_oldest_first() {
        let spec = InputSpec {
            current: vec![[2, 3]],
            slots: 3,
            slot_obs: vec![[0, 2]],
            slot_action: true,
        };
        let obs = [1.0, 2.0, 9.0, 3.0, 4.0, 8.0];
        let act = [0.5];
        let mut out = Vec::new();
        spec.fill(&obs, &act, 1, 3, 1, &mut out);
        assert_eq!(out, vec![8.0, 0.0, 0.0, 0.0, 1.0, 2.0, 0.0, 3.0, 4.0, 0.5]);
        assert_eq!(out.len(), spec.width(1));
        assert!(spec.problem(3).is_none());
        assert!(spec.problem(2).unwrap().contains("<= 2"));
    }
}
