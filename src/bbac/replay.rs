//! A uniform replay buffer D of (s, a, r, s', terminated), flat `f32` rows, saved with
//! checkpoints so a resumed run samples the same minibatches.
use std::io::Write;
use std::path::Path;

use anyhow::{bail, Context, Result};
use burn::prelude::*;
use rand::rngs::StdRng;
use rand::Rng;

use crate::tensors::matrix;
pub use crate::tensors::Batch;

/// Ring buffer of transitions.
#[derive(Clone, Debug)]
pub struct ReplayBuffer {
    obs_dim: usize,
    act_dim: usize,
    capacity: usize,
    rows: Vec<f32>,
    len: usize,
    next: usize,
}

impl ReplayBuffer {
    /// An empty buffer of `capacity` transitions.
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            obs_dim,
            act_dim,
            capacity,
            rows: Vec::new(),
            len: 0,
            next: 0,
        }
    }

    fn width(&self) -> usize {
        2 * self.obs_dim + self.act_dim + 2
    }

    /// Stored transitions.
    pub fn len(&self) -> usize {
        self.len
    }

    /// No transition yet.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Adds a transition, overwriting the oldest when full.
    pub fn push(&mut self, obs: &[f32], act: &[f32], rew: f64, next_obs: &[f32], terminated: bool) {
        let w = self.width();
        let row = obs
            .iter()
            .chain(act)
            .copied()
            .chain([rew as f32, terminated as u8 as f32])
            .chain(next_obs.iter().copied());
        if self.len < self.capacity {
            self.rows.extend(row);
            self.len += 1;
        } else {
            for (slot, v) in self.rows[self.next * w..(self.next + 1) * w]
                .iter_mut()
                .zip(row)
            {
                *slot = v;
            }
        }
        debug_assert_eq!(self.rows.len(), self.len * w);
        self.next = (self.next + 1) % self.capacity;
    }

    /// State `i` (for visitation histograms).
    pub fn state(&self, i: usize) -> &[f32] {
        let w = self.width();
        &self.rows[i * w..i * w + self.obs_dim]
    }

    /// `n` transitions drawn uniformly with replacement.
    pub fn sample(&self, n: usize, rng: &mut StdRng, device: &Device) -> Batch {
        assert!(self.len > 0, "sampling an empty replay buffer");
        let (o, a, w) = (self.obs_dim, self.act_dim, self.width());
        let (mut obs, mut act, mut rew, mut nd, mut next) = (
            Vec::with_capacity(n * o),
            Vec::with_capacity(n * a),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n * o),
        );
        for _ in 0..n {
            let i = rng.random_range(0..self.len);
            let r = &self.rows[i * w..(i + 1) * w];
            obs.extend_from_slice(&r[..o]);
            act.extend_from_slice(&r[o..o + a]);
            rew.push(r[o + a]);
            nd.push(1.0 - r[o + a + 1]);
            next.extend_from_slice(&r[o + a + 2..]);
        }
        Batch {
            obs: matrix(obs, n, o, device),
            act: matrix(act, n, a, device),
            reward: matrix(rew, n, 1, device),
            not_done: matrix(nd, n, 1, device),
            next_obs: matrix(next, n, o, device),
        }
    }

    /// The states `s` of `n` transitions drawn uniformly with replacement: `[n, obs_dim]`
    /// (a batch of states from d(·), algorithm 2 line 10).
    pub fn sample_states(&self, n: usize, rng: &mut StdRng, device: &Device) -> Tensor<2> {
        assert!(self.len > 0, "sampling an empty replay buffer");
        let (o, w) = (self.obs_dim, self.width());
        let mut obs = Vec::with_capacity(n * o);
        for _ in 0..n {
            let i = rng.random_range(0..self.len);
            obs.extend_from_slice(&self.rows[i * w..i * w + o]);
        }
        matrix(obs, n, o, device)
    }

    /// Writes the buffer to `path` (little-endian header + rows).
    pub fn save(&self, path: &Path) -> Result<()> {
        let mut f = std::io::BufWriter::new(
            std::fs::File::create(path)
                .with_context(|| format!("cannot write {}", path.display()))?,
        );
        for v in [
            self.obs_dim,
            self.act_dim,
            self.capacity,
            self.len,
            self.next,
        ] {
            f.write_all(&(v as u64).to_le_bytes())?;
        }
        for v in &self.rows {
            f.write_all(&v.to_le_bytes())?;
        }
        f.flush()?;
        Ok(())
    }

    /// Reads what [`ReplayBuffer::save`] wrote; the dimensions must match.
    pub fn load(path: &Path, obs_dim: usize, act_dim: usize) -> Result<Self> {
        let bytes =
            std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
        if bytes.len() < 40 {
            bail!("{}: truncated replay buffer file", path.display());
        }
        let h: Vec<usize> = (0..5)
            .map(|i| u64::from_le_bytes(bytes[i * 8..i * 8 + 8].try_into().unwrap()) as usize)
            .collect();
        let mut b = Self::new(h[2], h[0], h[1]);
        if (h[0], h[1]) != (obs_dim, act_dim) {
            bail!(
                "{}: buffer of obs {} / act {}, the env has {obs_dim} / {act_dim}",
                path.display(),
                h[0],
                h[1]
            );
        }
        let n = h[3] * b.width();
        if bytes.len() != 40 + 4 * n {
            bail!(
                "{}: expected {} rows of {} floats",
                path.display(),
                h[3],
                b.width()
            );
        }
        b.rows = bytes[40..]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect();
        b.len = h[3];
        b.next = h[4];
        Ok(b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn ring_overwrites_oldest_and_round_trips_through_a_file() {
        let mut b = ReplayBuffer::new(3, 2, 1);
        for i in 0..5 {
            let f = i as f32;
            b.push(&[f, -f], &[0.5 * f], f as f64, &[f + 1.0, 0.0], i == 4);
        }
        assert_eq!(b.len(), 3);
        // rows hold transitions 3, 4, 2 (slots 0, 1 overwritten)
        assert_eq!(b.state(0), &[3.0, -3.0]);
        assert_eq!(b.state(2), &[2.0, -2.0]);
        let dir = tempfile::tempdir().unwrap();
        b.save(&dir.path().join("r.bin")).unwrap();
        let c = ReplayBuffer::load(&dir.path().join("r.bin"), 2, 1).unwrap();
        assert_eq!(
            (c.rows.clone(), c.len, c.next),
            (b.rows.clone(), b.len, b.next)
        );
        assert!(ReplayBuffer::load(&dir.path().join("r.bin"), 3, 1).is_err());
        let d = Device::flex();
        let batch = c.sample(64, &mut StdRng::seed_from_u64(0), &d);
        let (o, r, nd, n) = (
            crate::tensors::to_vec(batch.obs),
            crate::tensors::to_vec(batch.reward),
            crate::tensors::to_vec(batch.not_done),
            crate::tensors::to_vec(batch.next_obs),
        );
        for i in 0..64 {
            assert_eq!(
                r[i],
                o[2 * i],
                "reward column belongs to the same transition"
            );
            assert_eq!(n[2 * i], o[2 * i] + 1.0);
            assert_eq!(nd[i], if o[2 * i] == 4.0 { 0.0 } else { 1.0 });
        }
    }
}
