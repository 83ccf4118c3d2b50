//! `embodied plot <run-dir>...`, `embodied bbac-table <run-dir>...` and `embodied blueprints`: tools over run folders.
use std::path::PathBuf;

use clap::{Parser, Subcommand};
use embodied::cli::exit_on_error;

#[derive(Parser)]
#[command(version, about = "Tools over embodied run folders")]
struct Args {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Learning curves from metrics.csv as PNG (mean ± std when given several run folders).
    Plot {
        /// Run folders (several = seeds of one experiment).
        #[arg(required = true)]
        runs: Vec<PathBuf>,
        /// Output folder (default: <first run>/plots).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// The bbac final table (solved seeds, final return per algorithm) over run folders, and
    /// their learning curves in one PNG (figure 3.5).
    BbacTable {
        /// Run folders, one per algorithm.
        #[arg(required = true)]
        runs: Vec<PathBuf>,
        /// PNG path (default: <first run>/comparison.png).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Writes every experiment's default layout to rerun_blueprints/<experiment>.rbl.
    Blueprints {
        /// Output folder.
        #[arg(long, default_value = "rerun_blueprints")]
        out: PathBuf,
    },
}

fn main() {
    let args = Args::parse();
    exit_on_error(|| {
        match args.cmd {
            Cmd::Plot { runs, out } => {
                for p in embodied::plot::plot_runs(&runs, out.as_deref())? {
                    println!("{}", p.display());
                }
            }
            Cmd::BbacTable { runs, out } => println!(
                "{}",
                embodied::experiments::bbac::compare(&runs, out.as_deref())?
            ),
            Cmd::Blueprints { out } => {
                std::fs::create_dir_all(&out)?;
                for (name, app, bp) in embodied::experiments::blueprints()? {
                    let p = out.join(format!("{name}.rbl"));
                    embodied::viz::write_blueprint_file(app, &bp, &p)?;
                    println!("{}", p.display());
                }
            }
        }
        Ok(0)
    })
}
