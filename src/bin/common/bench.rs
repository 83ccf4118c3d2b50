//! Timing helpers shared by the benchmark binaries (`bench_*`), which print JSON lines.
//! Not part of the library: each of them includes this file with
//! `#[path = "common/bench.rs"] mod bench;` (a folder without `main.rs` is no binary).
use std::time::Instant;

use burn::optim::GradientsParams;
use burn::prelude::*;
use models::{Mlp, MlpConfig};

/// Calls `f` a few times to warm up, then as often as fits in `secs`: `(calls/s, calls)`.
pub fn rate(secs: f64, mut f: impl FnMut()) -> (f64, u64) {
    for _ in 0..3 {
        f();
    }
    let t = Instant::now();
    let mut n = 0u64;
    while t.elapsed().as_secs_f64() < secs {
        f();
        n += 1;
    }
    (n as f64 / t.elapsed().as_secs_f64(), n)
}

/// The reference workload: one Adam step (forward, backward, update) of a 10-256-256-1 ReLU
/// MLP on a fixed batch `[batch, 10]`, timed for `secs` on `device` (an autodiff device).
/// Returns `(steps/s, steps, trained model)`.
pub fn mlp_step_rate(device: &Device, batch: usize, secs: f64) -> (f64, u64, Mlp) {
    let mut slot = Some(
        MlpConfig::new(10, 1)
            .with_hidden(vec![256, 256])
            .init(device),
    );
    let mut optim = models::adam(1e-5);
    let x = Tensor::<2>::random(
        [batch, 10],
        burn::tensor::Distribution::Normal(0.0, 1.0),
        device,
    );
    let y = Tensor::<2>::random(
        [batch, 1],
        burn::tensor::Distribution::Normal(0.0, 1.0),
        device,
    );
    let (r, n) = rate(secs, || {
        embodied::tensors::on_pool_worker(|| {
            let m = slot.take().expect("model");
            let loss = (m.forward(x.clone()) - y.clone()).square().mean();
            let grads = GradientsParams::from_grads(loss.backward(), &m);
            slot = Some(optim.step(3e-4, m, grads));
            let _ = loss.into_scalar::<f32>();
        })
    });
    (r, n, slot.expect("model"))
}

/// Floating-point operations of the matrix products in one pass of an MLP with layer widths
/// `widths` at batch `batch` (2 per multiply-add): the forward pass, and equally the weight
/// gradients of its backward pass.
pub fn mlp_pass_flop(widths: &[usize], batch: usize) -> f64 {
    widths
        .windows(2)
        .map(|w| 2.0 * (batch * w[0] * w[1]) as f64)
        .sum()
}

/// The matrix-product FLOPs of one training step of an MLP on data: the forward pass, the
/// weight gradients, and the input gradients of every layer but the first (its input is data).
pub fn mlp_train_flop(widths: &[usize], batch: usize) -> f64 {
    3.0 * mlp_pass_flop(widths, batch) - mlp_pass_flop(&widths[..2], batch)
}

/// The layer widths of an MLP: `d_in`, the hidden widths, `d_out`.
fn widths(d_in: usize, hidden: &[usize], d_out: usize) -> Vec<usize> {
    std::iter::once(d_in)
        .chain(hidden.iter().copied())
        .chain([d_out])
        .collect()
}

/// The matrix-product FLOPs of one learner update at batch `batch` (elementwise work left
/// out): what an implementation of the algorithm must compute, whatever its framework, so
/// `updates/s × flop` is the rate it sustains against the machine's matmul peak.
/// `ensemble` is the number of Q's for SAC (2, or 1 for SAC*) and `L` for RP-BBAC.
pub fn update_flop(
    rpbbac: bool,
    obs: usize,
    act: usize,
    hidden: &[usize],
    batch: usize,
    ensemble: usize,
) -> f64 {
    let (a, c) = (widths(obs, hidden, 2 * act), widths(obs + act, hidden, 1));
    let (pa, pc) = (mlp_pass_flop(&a, batch), mlp_pass_flop(&c, batch));
    let n = ensemble as f64;
    // a critic trained on replay actions
    let critic_step = mlp_train_flop(&c, batch);
    // an actor stepped through frozen critics: its own training step, plus each critic's
    // forward pass and input gradient down to the action
    let actor_step = |critics: f64| mlp_train_flop(&a, batch) + critics * 2.0 * pc;
    if rpbbac {
        // per member: target action and target critic, critic step, exploration actor step
        // (eqs. 3.23-3.25); then the behavioural policy through all L critics (eq. 3.26)
        n * (pa + pc + critic_step + actor_step(1.0)) + actor_step(n)
    } else {
        // target action and the target Q's, the Q's step, the actor through every Q
        pa + n * pc + n * critic_step + actor_step(n)
    }
}

/// The sizes of one APES transfer update (the H1 variant: frozen πL and πH0, trained πH).
pub struct ApesSizes {
    /// Input widths of πH (= the critic's state part), πL (without the one-hot) and πH0.
    pub high_in: usize,
    pub low_in: usize,
    pub prior_in: usize,
    pub act: usize,
    pub latents: usize,
    pub hidden: Vec<usize>,
    pub episodes: usize,
    pub steps: usize,
}

/// The matrix-product FLOPs of one APES transfer update computed the direct way, as the JAX
/// reference does: πL on (s, one-hot z) for every latent at the `episodes·(steps + 1)`
/// states; both target critics on every latent's action there and on the taken actions; the
/// critic step on the steps; πH0 and πH forward at every state, and πH's training step.
/// The Rust update computes the same values with fewer (πL once per distinct state row, the
/// state's part of the critic's first layer once per state), so `updates/s × this` is the
/// rate of the reference's work.
pub fn apes_update_flop(z: &ApesSizes) -> f64 {
    let widths = |d_in: usize, d_out: usize| widths(d_in, &z.hidden, d_out);
    let (states, steps) = (z.episodes * (z.steps + 1), z.episodes * z.steps);
    let critic = widths(z.high_in + z.act, 1);
    let high = widths(z.high_in, z.latents);
    mlp_pass_flop(&widths(z.low_in + z.latents, 2 * z.act), states * z.latents)
        + 2.0 * mlp_pass_flop(&critic, states * z.latents)
        + 2.0 * mlp_pass_flop(&critic, steps)
        + 2.0 * mlp_train_flop(&critic, steps)
        + mlp_pass_flop(&widths(z.prior_in, z.latents), states)
        + mlp_pass_flop(&high, states)
        + mlp_train_flop(&high, states)
}

/// The machine's matmul ceiling on `device` (no autodiff): `threads` threads each multiplying
/// two `[n, n]` matrices for `secs`; total GFLOP/s over all threads.
pub fn matmul_gflops(device: &Device, n: usize, threads: usize, secs: f64) -> f64 {
    let calls: Vec<(f64, u64)> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let a = Tensor::<2>::random(
                        [n, n],
                        burn::tensor::Distribution::Normal(0.0, 1.0),
                        device,
                    );
                    let b = Tensor::<2>::random(
                        [n, n],
                        burn::tensor::Distribution::Normal(0.0, 1.0),
                        device,
                    );
                    rate(secs, || {
                        let _ = a
                            .clone()
                            .matmul(b.clone())
                            .slice([0..1, 0..1])
                            .into_scalar::<f32>();
                    })
                })
            })
            .collect();
        workers
            .into_iter()
            .map(|w| w.join().expect("matmul thread panicked"))
            .collect()
    });
    calls
        .iter()
        .map(|(r, _)| r * 2.0 * (n * n * n) as f64)
        .sum::<f64>()
        / 1e9
}
