//! `cargo run --release --bin bbo_eval -- runs/bbo/<task>.toml [--set k=v] [--spawn]`
use clap::Parser;
use embodied::cli::{exit_on_error, RunArgs};

/// BBO policy evaluation: gradient/direct BBO against TD(0), TDC and GTD2 (thesis §3.6.1).
#[derive(Parser)]
#[command(version, about)]
struct Args {
    #[command(flatten)]
    run: RunArgs,
}

fn main() {
    let args = Args::parse();
    exit_on_error(|| embodied::experiments::bbo_eval::run(&args.run))
}
