//! `cargo run --release --bin apes -- bc [runs/apes/corridor_bc.toml]`,
//! `apes transfer runs/apes/corridor_sparse2.toml --set variant=apes --set prior=PATH`,
//! `apes expert CONFIG`, `apes explore CONFIG --prior PATH`, `apes report DIR...`.
use std::path::PathBuf;

use clap::{Parser, Subcommand};
use embodied::cli::{exit_on_error, RunArgs};
use embodied::experiments::apes;

#[derive(Parser)]
#[command(
    version,
    about = "APES (thesis ch. 4): BC with DAgger and exported priors, then transfer RL with Retrace"
)]
struct Cli {
    #[command(subcommand)]
    job: Job,
}

#[derive(Subcommand)]
enum Job {
    /// Stage 1: behavioural cloning with DAgger; distils and exports every prior.
    Bc(RunArgs),
    /// Stage 2: transfer RL of one variant (table B.2) from an exported prior.
    Transfer(RunArgs),
    /// Rolls out the expert on a config's env and prints its mean return (JSON).
    Expert {
        /// Any APES config (its `[env]` is used).
        config: PathBuf,
        /// Episodes.
        #[arg(long, default_value_t = 100)]
        episodes: usize,
    },
    /// Rolls out an exported prior on a config's env (z from πH0, a from πL) and prints its
    /// mean return and success rate (JSON): what it offers a transfer run to explore.
    Explore {
        /// Any APES config (its `[env]` is used), e.g. a transfer config.
        config: PathBuf,
        /// The prior's folder (`<bc run>/priors/<name>`).
        #[arg(long)]
        prior: PathBuf,
        /// Episodes.
        #[arg(long, default_value_t = 100)]
        episodes: usize,
        /// What acts: the prior, or BC's π exported with it (sampled, or greedy as `apes bc`
        /// evaluates it).
        #[arg(long, value_enum, default_value_t = apes::explore::ExploreActor::Prior)]
        actor: apes::explore::ExploreActor,
    },
    /// Tables 4.2–4.4 (markdown and CSV) from run folders.
    Report {
        /// Run folders, or folders holding them.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Where the tables go.
        #[arg(long, default_value = "runs/out/apes_report")]
        out: PathBuf,
    },
}

fn main() {
    let cli = Cli::parse();
    exit_on_error(|| match cli.job {
        Job::Bc(args) => apes::bc::run(&args),
        Job::Transfer(args) => apes::transfer::run(&args),
        Job::Expert { config, episodes } => apes::expert(&config, episodes),
        Job::Explore {
            config,
            prior,
            episodes,
            actor,
        } => apes::explore::explore(&config, &prior, episodes, actor),
        Job::Report { dirs, out } => {
            print!("{}", apes::report::report(&dirs, &out)?);
            println!("tables: {}", out.display());
            Ok(0)
        }
    })
}
