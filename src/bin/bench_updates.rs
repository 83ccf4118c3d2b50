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

use bench::{
    apes_update_flop, matmul_gflops, mlp_step_rate, mlp_train_flop, rate, update_flop, ApesSizes,
};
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
    #[arg(long, value_parser = ["sac_update", "rpbbac_l8_update", "apes_transfer_update", "mlp_step", "matmul_peak"])]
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
    embodied::keep_freed_memory();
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
            let s = learner.update(&b, &replay, &mut rng);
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
    if want("apes_transfer_update") {
        let (u, n, sizes) = apes_transfer_rate(&device, args.secs);
        let gflop = apes_update_flop(&sizes) / 1e9;
        emit(
            "apes_transfer_update",
            u,
            "updates/s",
            &args,
            serde_json::json!({"iterations": n, "batch_episodes": 128, "episode_steps": 30,
                "hidden": [512, 512], "latents": 10, "high_history": 24, "prior_history": 20,
                "variant": "h1", "config": APES_CONFIG, "gflop_per_update": gflop, "gflops": u * gflop}),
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

/// The transfer config whose sizes the APES bench uses (table B.2/B.4, Nc = 2: 30 steps).
const APES_CONFIG: &str = "runs/apes/corridor_sparse2.toml";

/// One APES transfer update (Retrace over whole episodes, double-Q critic step, πH step with
/// the closed-form KLs, πL once for all latents, Polyak) at the sizes of [`APES_CONFIG`],
/// on 128 random-action CorridorMaze episodes of 30 steps, with an H1 prior and πL of
/// random weights (the cost does not depend on them).
fn apes_transfer_rate(device: &burn::tensor::Device, secs: f64) -> (f64, u64, ApesSizes) {
    use embodied::apes::episodes::{EpisodeBatch, EpisodeBuffer};
    use embodied::apes::inputs::FixedMask;
    use embodied::apes::model::{low_net, Prior, PriorKind};
    use embodied::apes::transfer::{PolicyCritic, PolyakPer, Roles, TransferLearner};
    use embodied::experiments::apes::transfer::TransferConfig;
    let cfg: TransferConfig = embodied::config::load(std::path::Path::new(APES_CONFIG), &[])
        .expect("the APES transfer config")
        .config;
    let mut env = cfg.env.make().expect("CorridorMaze");
    let obs_dim = env.observation_space().dim();
    let bx = embodied::apes::action_box(env.as_ref()).unwrap();
    let mut rng = StdRng::seed_from_u64(0);
    let mut buffer = EpisodeBuffer::new(256, env.max_episode_steps(), obs_dim, 1);
    for e in 0..256u64 {
        let ep = embodied::experiments::apes::run_episode(env.as_mut(), e, |_, _| {
            (vec![rng.random_range(0.0f32..1.0)], None, 0.0)
        })
        .unwrap();
        buffer.push(ep);
    }
    let plain = device.clone().inner();
    let m = &cfg.model;
    let prior = Prior::new(PriorKind::Fixed(FixedMask::History(1)), m, 1, &plain);
    let low = low_net(m, 1, &plain);
    let specs = [
        m.inputs.high.clone(),
        m.inputs.low.clone(),
        m.inputs.prior.clone(),
    ];
    let refs: Vec<&_> = specs.iter().collect();
    // the JAX reference's update: the policy step on the target critics' pass, τ per update
    let mut rl = cfg.rl.clone();
    rl.policy_critic = PolicyCritic::Target;
    rl.polyak_per = PolyakPer::Update;
    let mut learner = TransferLearner::new(
        Roles::of("h1").unwrap(),
        m,
        specs.clone(),
        rl,
        bx,
        Some(low),
        Some(prior),
        1.0,
        device,
    );
    let max_len = buffer.max_len();
    let (u, n) = rate(secs, || {
        let sample = buffer.sample(128, &mut rng);
        let b = EpisodeBatch::new(&sample, max_len, &refs, obs_dim, 1, device);
        let s = learner.update(&b, &mut rng);
        assert!(s.critic_loss.is_finite());
    });
    let sizes = ApesSizes {
        high_in: specs[0].width(1),
        low_in: specs[1].width(1),
        prior_in: specs[2].width(1),
        act: 1,
        latents: m.latents,
        hidden: m.hidden.clone(),
        episodes: 128,
        steps: max_len,
    };
    (u, n, sizes)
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

    /// APES at toy sizes, counted by hand: inputs πH 2, πL 1, πH0 1, act 1, 2 latents, one
    /// hidden layer of 2, 1 episode of 1 step (2 states, 1 step). πL 3-2-2 on 4 rows:
    /// 2·4·(6+4) = 80; critics 3-2-1 on 4 rows: 2·(2·4·8) = 128, on 1 row: 2·16 = 32; critic
    /// step 3·16 − 12 = 36, twice: 72; πH0 1-2-2 on 2 rows: 2·2·6 = 24; πH 2-2-2 on 2 rows:
    /// pass 2·2·8 = 32, training step 96 − 16 = 80. Total 80+128+32+72+24+32+80 = 448.
    #[test]
    fn apes_update_flop_matches_a_hand_count() {
        let z = ApesSizes {
            high_in: 2,
            low_in: 1,
            prior_in: 1,
            act: 1,
            latents: 2,
            hidden: vec![2],
            episodes: 1,
            steps: 1,
        };
        assert_eq!(apes_update_flop(&z), 448.0);
    }
}
