//! `cargo run --release --bin demo -- [runs/demo/default.toml] [--set k=v] [--spawn]`
use clap::Parser;
use embodied::cli::{exit_on_error, RunArgs};

/// Foundation demo: cart-pole and MountainCar rollouts in rerun, and a checkpointed model fit.
#[derive(Parser)]
#[command(version, about)]
struct Args {
    #[command(flatten)]
    run: RunArgs,
}

fn main() {
    let args = Args::parse();
    exit_on_error(|| embodied::experiments::demo::run(&args.run))
}
