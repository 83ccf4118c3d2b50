//! `cargo run --release --bin bbac -- [runs/bbac/mountaincar.toml] [--set algo=sac] [--set k=v]`
use clap::Parser;
use embodied::cli::{exit_on_error, RunArgs};

/// Deep exploration on sparse rewards: RP-BBAC, BAC, SAC, SAC* and SAC+ICM (thesis §3.6.2).
#[derive(Parser)]
#[command(version, about)]
struct Args {
    #[command(flatten)]
    run: RunArgs,
}

fn main() {
    let args = Args::parse();
    exit_on_error(|| embodied::experiments::bbac::run(&args.run))
}
