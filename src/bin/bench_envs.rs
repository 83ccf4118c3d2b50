//! Environment speed benchmark (not a test): single-threaded env steps per second under
//! uniform random actions in each env's action box, resetting at episode ends, as JSON lines
//! `{"name": "env_steps_per_s", "value", "unit": "steps/s", "env", "obs_dim", "act_dim",
//! "steps", "secs"}`.
//!
//! `cargo run --release --bin bench_envs -- --secs 5 [--only humanoid]`
#[path = "common/bench.rs"]
#[allow(dead_code)]
mod bench;

use anyhow::Result;
use clap::Parser;
use envs::{
    Cartpole, CartpoleConfig, Env, Humanoid, HumanoidConfig, HumanoidReward, MountainCarContinuous,
    Space,
};
use rand::{rngs::StdRng, Rng, SeedableRng};

#[derive(Parser)]
#[command(about = "environment steps per second (JSON lines)")]
struct Args {
    /// Seconds timed per environment.
    #[arg(long, default_value_t = 3.0)]
    secs: f64,
    /// Only the environments whose name contains this.
    #[arg(long)]
    only: Option<String>,
}

fn main() {
    let args = Args::parse();
    embodied::cli::exit_on_error(|| run(args).map(|()| 0));
}

fn run(args: Args) -> Result<()> {
    let humanoid = |reward| HumanoidConfig {
        reward,
        ..Default::default()
    };
    let envs: Vec<(&str, Box<dyn Env>)> = vec![
        ("mountain_car", Box::new(MountainCarContinuous::new())),
        (
            "cartpole",
            Box::new(Cartpole::new(CartpoleConfig::default())?),
        ),
        (
            "humanoid_dense",
            Box::new(Humanoid::new(humanoid(HumanoidReward::Dense))?),
        ),
        (
            "humanoid_sparse",
            Box::new(Humanoid::new(humanoid(HumanoidReward::Sparse))?),
        ),
    ];
    for (name, mut env) in envs {
        if args.only.as_deref().is_some_and(|o| !name.contains(o)) {
            continue;
        }
        let Space::Box(b) = env.action_space().clone() else {
            anyhow::bail!("{name}: a continuous action space");
        };
        let mut rng = StdRng::seed_from_u64(0);
        env.reset(Some(0))?;
        let mut failure = None;
        let (rate, steps) = bench::rate(args.secs, || {
            let a: Vec<f32> = b
                .low
                .iter()
                .zip(&b.high)
                .map(|(lo, hi)| rng.random_range(*lo..=*hi))
                .collect();
            match env.step(&a) {
                Ok(s) if s.terminated || s.truncated => {
                    if let Err(e) = env.reset(None) {
                        failure.get_or_insert(e.to_string());
                    }
                }
                Ok(_) => {}
                Err(e) => {
                    failure.get_or_insert(e.to_string());
                    let _ = env.reset(None);
                }
            }
        });
        if let Some(e) = failure {
            anyhow::bail!("{name}: {e}");
        }
        println!(
            "{}",
            serde_json::json!({
                "name": "env_steps_per_s",
                "value": rate,
                "unit": "steps/s",
                "env": name,
                "obs_dim": env.observation_space().dim(),
                "act_dim": b.low.len(),
                "steps": steps,
                "secs": args.secs,
            })
        );
    }
    Ok(())
}
