//! Figures 3.7–3.9: the 2-D slice of the state space the value maps cover, the grid of
//! states every critic's `E_a[Q(s, a)]` is evaluated on, and the replay visitation histogram;
//! also the observation scaling the learner sees them through.
use super::EnvName;
use crate::bbac::ReplayBuffer;

/// The 2-D slice of the state space the maps show: axis names, ranges, the observation of a
/// grid point, and the grid coordinates of an observation.
pub struct StateSlice {
    /// Axis names (x, y).
    pub axes: [&'static str; 2],
    range: [(f32, f32); 2],
    obs: fn(f32, f32) -> Vec<f32>,
    coords: fn(&[f32]) -> (f32, f32),
}

/// The slice of `env`'s maps.
pub fn state_slice(env: EnvName) -> StateSlice {
    match env {
        EnvName::MountainCar => StateSlice {
            axes: ["position", "velocity"],
            range: [(-1.2, 0.6), (-0.07, 0.07)],
            obs: |x, v| vec![x, v],
            coords: |o| (o[0], o[1]),
        },
        // pole angle (0 = upright) and angular velocity, cart centred and still
        EnvName::Cartpole => StateSlice {
            axes: ["pole angle", "angular velocity"],
            range: [(-std::f32::consts::PI, std::f32::consts::PI), (-10.0, 10.0)],
            obs: |th, w| vec![0.0, th.cos(), th.sin(), 0.0, w],
            coords: |o| (o[2].atan2(o[1]), o[4]),
        },
        // torso height (qpos[2], observation 0) and forward velocity (qvel[0], observation
        // 22), every other dimension zero: a coarse slice of a 376-D state
        EnvName::Humanoid => StateSlice {
            axes: ["torso height", "forward velocity"],
            range: [(0.0, 2.0), (-3.0, 3.0)],
            obs: |z, v| {
                let mut o = vec![0.0; envs::humanoid::OBS_DIM];
                (o[0], o[1], o[22]) = (z, 1.0, v);
                o
            },
            coords: |o| (o[0], o[22]),
        },
    }
}

impl StateSlice {
    /// The `n × n` grid states as the learner sees them (scaled by `scale`), row-major
    /// `[n², obs_dim]`.
    pub fn grid_observations(&self, n: usize, scale: &ObsScale) -> Vec<f32> {
        let obs_dim = scale.centre.len();
        let grid = self.grid(n);
        grid.chunks(obs_dim).flat_map(|o| scale.apply(o)).collect()
    }

    /// Grid states, row-major with row 0 at the top (highest velocity), `n × n`.
    fn grid(&self, n: usize) -> Vec<f32> {
        let mut out = Vec::new();
        for r in 0..n {
            for c in 0..n {
                let x = self.range[0].0
                    + (self.range[0].1 - self.range[0].0) * (c as f32 + 0.5) / n as f32;
                let y = self.range[1].1
                    - (self.range[1].1 - self.range[1].0) * (r as f32 + 0.5) / n as f32;
                out.extend((self.obs)(x, y));
            }
        }
        out
    }

    /// log(1 + count) of replay states per grid cell, same layout as [`StateSlice::grid`].
    pub fn visitation(&self, replay: &ReplayBuffer, scale: &ObsScale, n: usize) -> Vec<f32> {
        let mut h = vec![0f32; n * n];
        for i in 0..replay.len() {
            let (x, y) = (self.coords)(&scale.invert(replay.state(i)));
            let c =
                ((x - self.range[0].0) / (self.range[0].1 - self.range[0].0) * n as f32).floor();
            let r =
                ((self.range[1].1 - y) / (self.range[1].1 - self.range[1].0) * n as f32).floor();
            if (0.0..n as f32).contains(&c) && (0.0..n as f32).contains(&r) {
                h[r as usize * n + c as usize] += 1.0;
            }
        }
        h.iter().map(|v| v.ln_1p()).collect()
    }
}

/// Affine map of the finite-bounded observation dimensions onto [-1, 1] (identity elsewhere).
#[derive(Clone, Debug)]
pub struct ObsScale {
    centre: Vec<f32>,
    half: Vec<f32>,
}

impl ObsScale {
    /// The scale of `space` (`enabled = false`: the identity).
    pub fn new(space: &envs::Space, enabled: bool) -> Self {
        let n = space.dim();
        let (mut centre, mut half) = (vec![0.0; n], vec![1.0; n]);
        if let (true, envs::Space::Box(b)) = (enabled, space) {
            for i in 0..n {
                if b.low[i].is_finite() && b.high[i].is_finite() && b.high[i] > b.low[i] {
                    centre[i] = 0.5 * (b.low[i] + b.high[i]);
                    half[i] = 0.5 * (b.high[i] - b.low[i]);
                }
            }
        }
        Self { centre, half }
    }
    /// Raw observation -> the learner's.
    pub fn apply(&self, obs: &[f32]) -> Vec<f32> {
        obs.iter()
            .zip(self.centre.iter().zip(&self.half))
            .map(|(o, (c, h))| (o - c) / h)
            .collect()
    }
    /// The learner's observation -> raw.
    pub fn invert(&self, obs: &[f32]) -> Vec<f32> {
        obs.iter()
            .zip(self.centre.iter().zip(&self.half))
            .map(|(o, (c, h))| o * h + c)
            .collect()
    }
}
