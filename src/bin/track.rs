//! `cargo run --release --bin track -- [runs/track/default.toml] [--motion PATH|NAME]
//! [--seconds S] [--model PATH --site-map PATH] [--eval DIR] [--set k=v] [--spawn]`
use clap::Parser;
use embodied::cli::{exit_on_error, RunArgs};
use embodied::experiments::track::{self, TrackArgs};

/// MPC motion imitation: a MuJoCo humanoid tracks mocap clips with iLQG or predictive sampling.
#[derive(Parser)]
#[command(version, about)]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    #[command(flatten)]
    track: TrackArgs,
}

fn main() {
    let args = Args::parse();
    exit_on_error(|| track::run(&args.run, &args.track))
}
