//! Backend benchmark (not a test): one Adam step of a 10-256-256-1 MLP at batch 256, and the
//! forward pass alone, on each CPU backend. Prints one JSON object per line:
//! `{"name": "mlp_step", "backend": "flex", "value": 312.4, "unit": "steps/s"}`.
use std::time::Instant;

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use clap::Parser;
use embodied::Backend;
use models::MlpConfig;

#[derive(Parser)]
#[command(about = "MLP Adam-step throughput per burn backend (JSON lines)")]
struct Args {
    /// Seconds to time each measurement (after a short warm-up).
    #[arg(long, default_value_t = 3.0)]
    secs: f64,
    /// Backends to measure (default: all).
    #[arg(long, value_enum)]
    device: Vec<Backend>,
    /// Batch size.
    #[arg(long, default_value_t = 256)]
    batch: usize,
}

fn rate(secs: f64, mut f: impl FnMut()) -> f64 {
    for _ in 0..5 {
        f();
    }
    let t = Instant::now();
    let mut n = 0u64;
    while t.elapsed().as_secs_f64() < secs {
        f();
        n += 1;
    }
    n as f64 / t.elapsed().as_secs_f64()
}

fn main() {
    let args = Args::parse();
    let backends = if args.device.is_empty() { vec![Backend::Flex, Backend::Ndarray] } else { args.device.clone() };
    for b in backends {
        let device = b.autodiff();
        device.seed(0);
        let mut model = MlpConfig::new(10, 1).with_hidden(vec![256, 256]).init(&device);
        let mut optim = AdamConfig::new().init();
        let x = Tensor::<2>::random([args.batch, 10], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
        let y = Tensor::<2>::random([args.batch, 1], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
        let mut slot = Some(model);
        let steps = rate(args.secs, || {
            let m = slot.take().expect("model");
            let loss = (m.forward(x.clone()) - y.clone()).square().mean();
            let grads = GradientsParams::from_grads(loss.backward(), &m);
            slot = Some(optim.step(3e-4, m, grads));
            let _ = loss.into_scalar::<f32>();
        });
        model = slot.expect("model");
        println!(
            "{}",
            serde_json::json!({"name": "mlp_step", "backend": b.name(), "value": steps, "unit": "steps/s", "batch": args.batch})
        );
        let inference = model.valid();
        let xi = x.clone().inner();
        let fwd = rate(args.secs, || {
            let _ = inference.forward(xi.clone()).sum().into_scalar::<f32>();
        });
        println!(
            "{}",
            serde_json::json!({"name": "mlp_forward", "backend": b.name(), "value": fwd, "unit": "passes/s", "batch": args.batch})
        );
    }
}
