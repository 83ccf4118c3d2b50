//! Backend benchmark (not a test): one Adam step of a 10-256-256-1 MLP at batch 256, and the
//! forward pass alone, on each CPU backend. Prints one JSON object per line:
//! `{"name": "mlp_step", "backend": "flex", "value": 312.4, "unit": "steps/s"}`.
// only the MLP-step helpers are used here
#[allow(dead_code)]
#[path = "common/bench.rs"]
mod bench;

use bench::{mlp_step_rate, rate};
use burn::prelude::*;
use clap::Parser;
use embodied::Backend;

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

fn main() {
    let args = Args::parse();
    let backends = if args.device.is_empty() {
        vec![Backend::Flex, Backend::Ndarray]
    } else {
        args.device.clone()
    };
    for b in backends {
        let device = b.autodiff();
        device.seed(0);
        let (steps, _, model) = mlp_step_rate(&device, args.batch, args.secs);
        println!(
            "{}",
            serde_json::json!({"name": "mlp_step", "backend": b.name(), "value": steps, "unit": "steps/s", "batch": args.batch})
        );
        let inference = model.valid();
        let xi = Tensor::<2>::random(
            [args.batch, 10],
            burn::tensor::Distribution::Normal(0.0, 1.0),
            &device,
        )
        .inner();
        let (fwd, _) = rate(args.secs, || {
            let _ = inference.forward(xi.clone()).sum().into_scalar::<f32>();
        });
        println!(
            "{}",
            serde_json::json!({"name": "mlp_forward", "backend": b.name(), "value": fwd, "unit": "passes/s", "batch": args.batch})
        );
    }
}
