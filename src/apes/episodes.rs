//! Whole-episode replay for APES (B.3: "we sample batch size number of entire episodes"):
//! both stages store episodes, BC for its expert labels, transfer RL for Retrace, which
//! needs each step's successors and behaviour log-probabilities.
use std::io::Write;
use std::path::Path;

use anyhow::{bail, Context, Result};
use burn::prelude::*;
use rand::{rngs::StdRng, Rng};

use super::inputs::InputSpec;
use crate::tensors::matrix;

/// One episode as collected.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Episode {
    /// `x_0 .. x_len` (the last one the state the episode ended in) // [(len + 1)·obs_dim]
    pub obs: Vec<f32>,
    /// The executed actions `a_0 .. a_{len−1}` // [len·act_dim]
    pub act: Vec<f32>,
    /// The expert's labels (BC; algorithm 5's `a_f`), empty in RL // [len·act_dim]
    pub label: Vec<f32>,
    /// Rewards // [len]
    pub reward: Vec<f32>,
    /// `log b(a_t | x_t)` of the behaviour policy (Retrace's importance weights) // [len]
    pub log_behaviour: Vec<f32>,
    /// The MDP ended (no bootstrap after the last step); else the time limit cut it.
    pub terminated: bool,
}

impl Episode {
    /// Steps taken.
    pub fn len(&self) -> usize {
        self.reward.len()
    }
    /// No step taken.
    pub fn is_empty(&self) -> bool {
        self.reward.is_empty()
    }
    /// The return.
    pub fn total_reward(&self) -> f64 {
        self.reward.iter().map(|&r| r as f64).sum()
    }
}

/// A ring buffer of episodes of at most `max_len` steps, stored as fixed-size records.
pub struct EpisodeBuffer {
    obs_dim: usize,
    act_dim: usize,
    max_len: usize,
    capacity: usize,
    episodes: Vec<Episode>,
    next: usize,
}

impl EpisodeBuffer {
    /// An empty buffer.
    pub fn new(capacity: usize, max_len: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            obs_dim,
            act_dim,
            max_len,
            capacity,
            episodes: Vec::new(),
            next: 0,
        }
    }
    /// Episodes held.
    pub fn len(&self) -> usize {
        self.episodes.len()
    }
    /// Nothing held.
    pub fn is_empty(&self) -> bool {
        self.episodes.is_empty()
    }
    /// The longest episode it takes.
    pub fn max_len(&self) -> usize {
        self.max_len
    }

    /// Adds an episode, replacing the oldest when full.
    ///
    /// # Panics
    /// If the episode is empty, too long or its buffers disagree in length.
    pub fn push(&mut self, e: Episode) {
        let n = e.len();
        assert!(n >= 1 && n <= self.max_len, "episode of {n} steps");
        assert_eq!(e.obs.len(), (n + 1) * self.obs_dim);
        assert_eq!(e.act.len(), n * self.act_dim);
        assert!(e.label.is_empty() || e.label.len() == n * self.act_dim);
        assert_eq!(e.log_behaviour.len(), n);
        if self.episodes.len() < self.capacity {
            self.episodes.push(e);
        } else {
            self.episodes[self.next] = e;
        }
        self.next = (self.next + 1) % self.capacity;
    }

    /// `n` episodes drawn uniformly with replacement.
    pub fn sample(&self, n: usize, rng: &mut StdRng) -> Vec<&Episode> {
        (0..n)
            .map(|_| &self.episodes[rng.random_range(0..self.episodes.len())])
            .collect()
    }

    /// `n` time steps drawn uniformly from every stored step (an episode with probability
    /// proportional to its length, then a step of it), as `(episode, step)`.
    pub fn sample_steps(&self, n: usize, rng: &mut StdRng) -> Vec<(&Episode, usize)> {
        let longest = self.episodes.iter().map(Episode::len).max().unwrap_or(1);
        (0..n)
            .map(|_| loop {
                // rejection keeps the draw exact for episodes of any length
                let e = &self.episodes[rng.random_range(0..self.episodes.len())];
                let t = rng.random_range(0..longest);
                if t < e.len() {
                    break (e, t);
                }
            })
            .collect()
    }

    /// The mean episode length (0 when empty).
    pub fn mean_len(&self) -> f32 {
        let steps: usize = self.episodes.iter().map(Episode::len).sum();
        steps as f32 / self.episodes.len().max(1) as f32
    }

    /// Writes the buffer to `path`: a little-endian header, then per episode its length,
    /// flag and buffers.
    pub fn save(&self, path: &Path) -> Result<()> {
        let mut f = std::io::BufWriter::new(
            std::fs::File::create(path)
                .with_context(|| format!("cannot write {}", path.display()))?,
        );
        let header = [
            self.obs_dim,
            self.act_dim,
            self.max_len,
            self.capacity,
            self.next,
            self.episodes.len(),
        ];
        for v in header {
            f.write_all(&(v as u64).to_le_bytes())?;
        }
        for e in &self.episodes {
            for v in [e.len(), e.terminated as usize, !e.label.is_empty() as usize] {
                f.write_all(&(v as u64).to_le_bytes())?;
            }
            for buf in [&e.obs, &e.act, &e.label, &e.reward, &e.log_behaviour] {
                for v in buf.iter() {
                    f.write_all(&v.to_le_bytes())?;
                }
            }
        }
        f.flush()?;
        Ok(())
    }

    /// Reads what [`EpisodeBuffer::save`] wrote; the dimensions must match.
    pub fn load(path: &Path, obs_dim: usize, act_dim: usize) -> Result<Self> {
        let bytes =
            std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
        let mut r = Reader {
            bytes: &bytes,
            at: 0,
            path,
        };
        let h: Vec<usize> = (0..6).map(|_| r.word()).collect::<Result<_>>()?;
        if (h[0], h[1]) != (obs_dim, act_dim) {
            bail!(
                "{}: episodes of obs {} / act {}, the env has {obs_dim} / {act_dim}",
                path.display(),
                h[0],
                h[1]
            );
        }
        let mut buf = Self::new(h[3], h[2], obs_dim, act_dim);
        buf.next = h[4];
        for _ in 0..h[5] {
            let (n, terminated, labelled) = (r.word()?, r.word()?, r.word()?);
            let e = Episode {
                obs: r.floats((n + 1) * obs_dim)?,
                act: r.floats(n * act_dim)?,
                label: r.floats(labelled * n * act_dim)?,
                reward: r.floats(n)?,
                log_behaviour: r.floats(n)?,
                terminated: terminated == 1,
            };
            buf.episodes.push(e);
        }
        if r.at != bytes.len() {
            bail!("{}: trailing bytes after the episodes", path.display());
        }
        Ok(buf)
    }
}

/// Little-endian words and floats read in order from a saved buffer.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
    path: &'a Path,
}

impl Reader<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8]> {
        let Some(b) = self.bytes.get(self.at..self.at + n) else {
            bail!("{}: truncated episode buffer", self.path.display());
        };
        self.at += n;
        Ok(b)
    }
    fn word(&mut self) -> Result<usize> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap()) as usize)
    }
    fn floats(&mut self, n: usize) -> Result<Vec<f32>> {
        Ok(self
            .take(4 * n)?
            .chunks(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect())
    }
}

/// A batch of episodes as tensors, padded to `T` steps: row `b·(T+1) + t` of a per-state
/// tensor is episode `b` at step `t ∈ 0..=T`, row `b·T + t` of a per-step tensor its step `t`.
/// Padded rows repeat the episode's last state and are switched off by `valid`.
pub struct EpisodeBatch {
    /// Episodes.
    pub b: usize,
    /// Steps (the buffer's `max_len`).
    pub t: usize,
    /// Each requested module's input at every state // [B·(T+1), width]
    pub inputs: Vec<Tensor<2>>,
    /// Executed actions // [B·T, act]
    pub act: Tensor<2>,
    /// Expert labels (BC) // [B·T, act]
    pub label: Option<Tensor<2>>,
    /// Rewards // [B, T] (host)
    pub reward: Vec<f32>,
    /// `log b(a_t|x_t)` // [B, T] (host)
    pub log_behaviour: Vec<f32>,
    /// 1 on real steps, 0 on padding // [B, T] (host)
    pub valid: Vec<f32>,
    /// Episode lengths.
    pub lens: Vec<usize>,
    /// Terminated (no bootstrap after the last step).
    pub terminated: Vec<bool>,
    /// The mean episode length of the data the batch was drawn from: per-episode sums (eq.
    /// 4.6's mask penalty) are this many per-step means.
    pub episode_len: f32,
}

impl EpisodeBatch {
    /// Builds the batch of `episodes` with one input tensor per `specs` entry.
    pub fn new(
        episodes: &[&Episode],
        max_len: usize,
        specs: &[&InputSpec],
        obs_dim: usize,
        act_dim: usize,
        device: &Device,
    ) -> Self {
        let (b, t) = (episodes.len(), max_len);
        let mut inputs = Vec::new();
        for spec in specs {
            let w = spec.width(act_dim);
            let mut data = Vec::with_capacity(b * (t + 1) * w);
            for e in episodes {
                for step in 0..=t {
                    spec.fill(
                        &e.obs,
                        &e.act,
                        step.min(e.len()),
                        obs_dim,
                        act_dim,
                        &mut data,
                    );
                }
            }
            inputs.push(matrix(data, b * (t + 1), w, device));
        }
        let pad = |src: &[f32], n: usize, width: usize| -> Vec<f32> {
            let mut v = src.to_vec();
            v.resize(n * width, 0.0);
            v
        };
        let mut act = Vec::with_capacity(b * t * act_dim);
        let mut label = Vec::with_capacity(b * t * act_dim);
        let (mut reward, mut logb, mut valid) = (Vec::new(), Vec::new(), Vec::new());
        for e in episodes {
            act.extend(pad(&e.act, t, act_dim));
            label.extend(pad(
                if e.label.is_empty() { &e.act } else { &e.label },
                t,
                act_dim,
            ));
            reward.extend(pad(&e.reward, t, 1));
            logb.extend(pad(&e.log_behaviour, t, 1));
            valid.extend((0..t).map(|s| (s < e.len()) as u8 as f32));
        }
        let labelled = episodes.iter().all(|e| !e.label.is_empty());
        let episode_len = valid.iter().sum::<f32>() / b.max(1) as f32;
        Self {
            b,
            t,
            inputs,
            act: matrix(act, b * t, act_dim, device),
            label: labelled.then(|| matrix(label, b * t, act_dim, device)),
            reward,
            log_behaviour: logb,
            valid,
            lens: episodes.iter().map(|e| e.len()).collect(),
            terminated: episodes.iter().map(|e| e.terminated).collect(),
            episode_len,
        }
    }

    /// A batch of single steps (BC's `batch = "steps"`): row `i` is step `t_i` of its
    /// episode with its whole history window, as a one-step episode (`T = 1`, the state
    /// rows `x_{t_i}` and `x_{t_i + 1}`); `episode_len` is the mean length of the buffer the
    /// steps came from.
    pub fn of_steps(
        picks: &[(&Episode, usize)],
        episode_len: f32,
        specs: &[&InputSpec],
        obs_dim: usize,
        act_dim: usize,
        device: &Device,
    ) -> Self {
        let b = picks.len();
        let inputs = specs
            .iter()
            .map(|spec| {
                let w = spec.width(act_dim);
                let mut data = Vec::with_capacity(b * 2 * w);
                for (e, t) in picks {
                    for step in [*t, *t + 1] {
                        spec.fill(&e.obs, &e.act, step, obs_dim, act_dim, &mut data);
                    }
                }
                matrix(data, b * 2, w, device)
            })
            .collect();
        let at = |v: &[f32], t: usize, w: usize| v[t * w..(t + 1) * w].to_vec();
        let act: Vec<f32> = picks
            .iter()
            .flat_map(|(e, t)| at(&e.act, *t, act_dim))
            .collect();
        let labelled = picks.iter().all(|(e, _)| !e.label.is_empty());
        let label: Vec<f32> = picks
            .iter()
            .flat_map(|(e, t)| at(if labelled { &e.label } else { &e.act }, *t, act_dim))
            .collect();
        Self {
            b,
            t: 1,
            inputs,
            act: matrix(act, b, act_dim, device),
            label: labelled.then(|| matrix(label, b, act_dim, device)),
            reward: picks.iter().map(|(e, t)| e.reward[*t]).collect(),
            log_behaviour: picks.iter().map(|(e, t)| e.log_behaviour[*t]).collect(),
            valid: vec![1.0; b],
            lens: vec![1; b],
            terminated: picks
                .iter()
                .map(|(e, t)| e.terminated && t + 1 == e.len())
                .collect(),
            episode_len,
        }
    }

    /// The rows of a per-state tensor `[B·(T+1), ..]` that are steps `0..T` `[B·T, ..]`
    /// (`next = false`) or their successors `1..=T` (`next = true`).
    pub fn steps(&self, x: Tensor<2>, next: bool) -> Tensor<2> {
        let [_, w] = x.dims();
        let (b, t) = (self.b, self.t);
        let from = next as usize;
        x.reshape([b, t + 1, w])
            .slice([0..b, from..from + t, 0..w])
            .reshape([b * t, w])
    }

    /// `valid` as a `[B·T, 1]` tensor.
    pub fn valid_column(&self, device: &Device) -> Tensor<2> {
        matrix(self.valid.clone(), self.b * self.t, 1, device)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn episode(n: usize, seed: f32) -> Episode {
        Episode {
            obs: (0..(n + 1) * 2).map(|i| seed + i as f32).collect(),
            act: (0..n).map(|i| seed * 0.1 + i as f32).collect(),
            label: (0..n).map(|i| -(i as f32)).collect(),
            reward: (0..n).map(|i| i as f32 * 0.5).collect(),
            log_behaviour: (0..n).map(|i| -(i as f32) * 0.25).collect(),
            terminated: n % 2 == 0,
        }
    }

    #[test]
    fn buffer_round_trips_through_a_file_and_wraps() {
        let mut buf = EpisodeBuffer::new(3, 5, 2, 1);
        for (i, n) in [2, 5, 3, 4].into_iter().enumerate() {
            buf.push(episode(n, i as f32));
        }
        assert_eq!(buf.len(), 3);
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("episodes.bin");
        buf.save(&p).unwrap();
        let back = EpisodeBuffer::load(&p, 2, 1).unwrap();
        assert_eq!(back.episodes, buf.episodes);
        assert_eq!(back.next, buf.next);
        assert!(EpisodeBuffer::load(&p, 3, 1).is_err());
        let mut r1 = StdRng::seed_from_u64(0);
        let mut r2 = StdRng::seed_from_u64(0);
        assert_eq!(buf.sample(4, &mut r1), back.sample(4, &mut r2));
    }
    /// A step batch holds, row for row, what the episode batch holds at the same steps:
    /// every input at `x_t` and `x_{t+1}`, the action and the label; the steps are drawn
    /// uniformly over all stored steps (an episode twice as long is drawn twice as often).
    #[test]
    fn step_batches_are_the_episode_batch_rows_and_uniform_over_steps() {
        use crate::apes::inputs::InputSpec;
        let d = Device::flex();
        let mut buf = EpisodeBuffer::new(4, 6, 2, 1);
        buf.push(episode(2, 0.0));
        buf.push(episode(6, 1.0));
        let spec = InputSpec {
            current: vec![[1, 2]],
            slots: 3,
            slot_obs: vec![[0, 2]],
            slot_action: true,
        };
        let w = spec.width(1);
        let mut rng = StdRng::seed_from_u64(3);
        let picks = buf.sample_steps(4000, &mut rng);
        let long = picks.iter().filter(|(e, _)| e.len() == 6).count() as f64 / 4000.0;
        assert!((long - 0.75).abs() < 0.03, "{long}");
        let picks = &picks[..12];
        let steps = EpisodeBatch::of_steps(picks, buf.mean_len(), &[&spec], 2, 1, &d);
        assert_eq!(steps.episode_len, 4.0);
        let whole = EpisodeBatch::new(&[&buf.episodes[0], &buf.episodes[1]], 6, &[&spec], 2, 1, &d);
        let rows = |t: &Tensor<2>| crate::tensors::to_vec(t.clone());
        let (si, wi) = (rows(&steps.inputs[0]), rows(&whole.inputs[0]));
        let (sl, wl) = (
            rows(steps.label.as_ref().unwrap()),
            rows(whole.label.as_ref().unwrap()),
        );
        let (sa, wa) = (rows(&steps.act), rows(&whole.act));
        for (i, (e, t)) in picks.iter().enumerate() {
            let b = (e.len() == 6) as usize;
            for k in 0..2 {
                let s = &si[(2 * i + k) * w..(2 * i + k + 1) * w];
                let r = b * 7 + t + k;
                assert_eq!(s, &wi[r * w..(r + 1) * w], "pick {i} row {k}");
            }
            assert_eq!(sl[i], wl[b * 6 + t]);
            assert_eq!(sa[i], wa[b * 6 + t]);
            assert_eq!(steps.reward[i], whole.reward[b * 6 + t]);
        }
    }
}
