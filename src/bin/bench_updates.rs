//! Update-throughput benchmark (not a test): gradient updates per second of SAC and RP-BBAC
//! (L = 8) at table A.6 sizes (2×256 ReLU, batch 256) with obs 8 and act 2, and one Adam step
//! of a 10-256-256-1 MLP at batch 256. Prints one JSON object per line:
//! `{"name": "sac_update", "value": U, "unit": "updates/s", "backend": "flex", ...}`, with
//! `gflop_per_update` (the matrix products the algorithm must compute, see
//! [`bench::update_flop`]) and `gflops` (the rate sustained), and the roofline to
//! read them against: `{"name": "matmul_peak", "value": G, "unit": "GFLOP/s", "n": N,
//! "threads": T}`, square matmuls on T threads at once.
#[path = "common/bench.rs"]
mod bench;

use bench::{matmul_gflops, mlp_step_rate, mlp_train_flop, rate, update_flop};
use clap::Parser;
use embodied::bbac::{self, Algo, ReplayBuffer};
use embodied::Backend;
use rand::{rngs::StdRng, Rng, SeedableRng};

#[derive(Parser)]
#[command(about = "SAC / RP-BBAC update throughput (JSON lines)")]
struct Args {
    /// Seconds to time each measurement (after a short warm-up).
    #[arg(long, default_value_t = 5.0)]
    secs: f64,
    /// burn backend.
    #[arg(long, value_enum, default_value_t = Backend::Flex)]
    device: Backend,
    /// Measurements to run (repeatable; default: all).
    #[arg(long, value_parser = ["sac_update", "rpbbac_l8_update", "mlp_step", "matmul_peak"])]
    only: Vec<String>,
    /// Hidden widths of actors and critics (table A.6: 256,256).
    #[arg(long, value_delimiter = ',', default_values_t = [256usize, 256])]
    hidden: Vec<usize>,
}

fn emit(name: &str, value: f64, unit: &str, args: &Args, extra: serde_json::Value) {
    let mut j = serde_json::json!({"name": name, "value": value, "unit": unit, "backend": args.device.name()});
    if let (Some(o), Some(e)) = (j.as_object_mut(), extra.as_object()) {
        o.extend(e.clone());
    }
    println!("{j}");
}

fn main() {
    let args = Args::parse();
    let want = |n: &str| args.only.is_empty() || args.only.iter().any(|o| o == n);
    let device = args.device.autodiff();
    device.seed(0);
    let (obs, act, batch) = (8, 2, 256);
    let cfg = bbac::AgentConfig {
        hidden: args.hidden.clone(),
        ..bbac::AgentConfig::table_a6()
    };
    let mut rng = StdRng::seed_from_u64(0);
    let mut replay = ReplayBuffer::new(10_000, obs, act);
    for _ in 0..10_000 {
        let s: Vec<f32> = (0..obs).map(|_| rng.random_range(-1.0..1.0)).collect();
        let a: Vec<f32> = (0..act).map(|_| rng.random_range(-1.0..1.0)).collect();
        let s2: Vec<f32> = (0..obs).map(|_| rng.random_range(-1.0..1.0)).collect();
        replay.push(
            &s,
            &a,
            rng.random_range(-1.0..1.0),
            &s2,
            rng.random_bool(0.01),
        );
    }
    for (name, algo) in [
        ("sac_update", Algo::Sac),
        ("rpbbac_l8_update", Algo::Rpbbac),
    ] {
        if !want(name) {
            continue;
        }
        let mut learner = bbac::build(algo, &cfg, obs, act, &device);
        let (u, n) = rate(args.secs, || {
            let b = replay.sample(batch, &mut rng, &device);
            let s = learner.update(&b, &mut rng);
            assert!(s.critic_loss.is_finite());
        });
        let ensemble = if algo == Algo::Rpbbac {
            cfg.ensemble
        } else {
            2
        };
        let gflop = update_flop(
            algo == Algo::Rpbbac,
            obs,
            act,
            &args.hidden,
            batch,
            ensemble,
        ) / 1e9;
        emit(
            name,
            u,
            "updates/s",
            &args,
            serde_json::json!({"iterations": n, "batch": batch, "hidden": args.hidden, "obs": obs, "act": act, "ensemble": ensemble,
                "gflop_per_update": gflop, "gflops": u * gflop}),
        );
    }
    if want("mlp_step") {
        let (u, n, _) = mlp_step_rate(&device, batch, args.secs);
        let gflop = mlp_train_flop(&[10, 256, 256, 1], batch) / 1e9;
        emit(
            "mlp_step",
            u,
            "updates/s",
            &args,
            serde_json::json!({"iterations": n, "batch": batch, "gflop_per_update": gflop, "gflops": u * gflop}),
        );
    }
    if want("matmul_peak") {
        let plain = args.device.device();
        for (n, threads) in [(256, 2), (1024, 1), (1024, 2)] {
            let g = matmul_gflops(&plain, n, threads, args.secs);
            emit(
                "matmul_peak",
                g,
                "GFLOP/s",
                &args,
                serde_json::json!({"n": n, "threads": threads}),
            );
        }
    }
}

/// The FLOP counts of `common/bench.rs` (tested here only: `bench_backends` includes the
/// same file, and its tests would run twice).
#[cfg(test)]
mod tests {
    use super::bench::*;

    /// Widths 3-4-2 at batch 5: forward 2·5·(3·4 + 4·2) = 200.
    #[test]
    fn mlp_pass_flop_counts_multiply_adds_twice() {
        assert_eq!(mlp_pass_flop(&[3, 4, 2], 5), 200.0);
    }

    /// SAC* (one Q), obs 1, act 1, one hidden layer of 2, batch 1, counted by hand:
    /// actor 1-2-2, critic 2-2-1: a pass costs pa = 2(2+4) = 12, pc = 2(4+2) = 12;
    /// first layers 4 and 8. Target 12 + 12; critic step 36 − 8 = 28; actor step
    /// 12 + 24 + 24 − 4 = 56. Total 108.
    #[test]
    fn update_flop_matches_a_hand_count() {
        assert_eq!(update_flop(false, 1, 1, &[2], 1, 1), 108.0);
        // RP-BBAC with L = 1 does the same products as SAC* plus one behavioural actor step
        assert_eq!(update_flop(true, 1, 1, &[2], 1, 1), 108.0 + 56.0);
    }
}
