//! Timing helpers shared by the benchmark binaries (`bench_*`), which print JSON lines.
use std::time::Instant;

use burn::optim::{AdamConfig, GradientsParams};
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
    let mut slot = Some(MlpConfig::new(10, 1).with_hidden(vec![256, 256]).init(device));
    let mut optim = AdamConfig::new().init();
    let x = Tensor::<2>::random([batch, 10], burn::tensor::Distribution::Normal(0.0, 1.0), device);
    let y = Tensor::<2>::random([batch, 1], burn::tensor::Distribution::Normal(0.0, 1.0), device);
    let (r, n) = rate(secs, || {
        let m = slot.take().expect("model");
        let loss = (m.forward(x.clone()) - y.clone()).square().mean();
        let grads = GradientsParams::from_grads(loss.backward(), &m);
        slot = Some(optim.step(3e-4, m, grads));
        let _ = loss.into_scalar::<f32>();
    });
    (r, n, slot.expect("model"))
}
