//! `embodied sweep SPEC`, `embodied table SWEEP_DIR`, `embodied plot <run-dir>...`,
//! `embodied bbac-table <run-dir>...` and `embodied blueprints`: tools over run folders.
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
    /// Runs a sweep spec (runs/sweeps/*.toml): every (cell, seed) not yet done, here or as a
    /// Slurm job array. Again after an interruption: finished runs are skipped, interrupted
    /// ones resumed. `embodied sweep status SPEC` shows where each run stands.
    Sweep(SweepArgs),
    /// Mean ± std over seeds of a sweep's summary.json numbers, grouped by grid keys:
    /// markdown (printed, table.md), CSV (table.csv) and learning-curve PNGs (plots/).
    Table {
        /// The sweep folder (holding sweep.json).
        dir: PathBuf,
        /// Group by these grid keys, or `cell`, or `seed` (default: the cells' names when
        /// the spec lists cells, else every grid key).
        #[arg(long, num_args = 1..)]
        by: Vec<String>,
        /// summary.json numbers to show, dotted paths; `*` matches anything (default: all).
        #[arg(long = "metric", value_name = "PATTERN")]
        metrics: Vec<String>,
        /// metrics.csv columns to plot per group (`*` allowed; default: `eval/*`, else the first).
        #[arg(long)]
        curve: Option<String>,
        /// Output folder (default: the sweep folder).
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

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
struct SweepArgs {
    #[command(subcommand)]
    status: Option<SweepStatus>,
    /// The sweep spec (TOML).
    #[arg(required = true)]
    spec: Option<PathBuf>,
    /// Where the runs go: child processes here, or an sbatch job array.
    #[arg(long, value_enum, default_value_t = Backend::Local)]
    backend: Backend,
    /// Runs at once (local; default: cores / the spec's threads).
    #[arg(long)]
    jobs: Option<usize>,
    /// Check the spec and every run's config, print what would run, start nothing.
    #[arg(long)]
    dry_run: bool,
    /// Slurm: after submitting, wait until the sweep's jobs have left the queue (seconds).
    #[arg(long, value_name = "SECONDS")]
    wait: Option<u64>,
    /// Sweep folder (default: the spec's `out`, else runs/out/sweeps/<spec name>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// An override every run gets after the spec's `set` (a short version of a sweep:
    /// `--set train.total_steps=2000`; give it its own `--out`).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
}

#[derive(Subcommand)]
enum SweepStatus {
    /// Each run's state, from its folder and (slurm) the queue.
    Status {
        /// The sweep spec (TOML).
        spec: PathBuf,
        /// Sweep folder, as given to `embodied sweep --out`.
        #[arg(long)]
        out: Option<PathBuf>,
        /// The `--set` given to `embodied sweep`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum Backend {
    Local,
    Slurm,
}

fn sweep(a: SweepArgs) -> anyhow::Result<i32> {
    use embodied::sweep;
    if let Some(SweepStatus::Status { spec, out, set }) = a.status {
        let s = sweep::load(&spec, out.as_deref(), &set)?;
        print!("{}", sweep::slurm::status(&s)?);
        return Ok(0);
    }
    let spec = a.spec.expect("clap requires the spec");
    let s = sweep::load(&spec, a.out.as_deref(), &a.set)?;
    s.check_same_runs()?;
    s.check_configs()?;
    if a.dry_run && matches!(a.backend, Backend::Local) {
        for r in &s.runs {
            let state = r.state;
            let args: Vec<String> = sweep::launch_args(r)
                .iter()
                .map(|a| sweep::shell_word(a))
                .collect();
            println!(
                "{:<12} {} {}",
                state.name(),
                s.binary.display(),
                args.join(" ")
            );
        }
        println!("dry run: {} runs checked, nothing started", s.runs.len());
        return Ok(0);
    }
    match a.backend {
        Backend::Local => sweep::local::run(&s, a.jobs),
        Backend::Slurm => {
            sweep::slurm::submit(&s, a.dry_run)?;
            if let (Some(secs), false) = (a.wait, a.dry_run) {
                sweep::slurm::wait(&s, std::time::Duration::from_secs(secs))?;
                print!("{}", sweep::slurm::status(&s)?);
                let all_done = s.runs.iter().all(|r| sweep::folder_state(&r.dir).done());
                return Ok(if all_done { 0 } else { 1 });
            }
            Ok(0)
        }
    }
}

fn main() {
    let args = Args::parse();
    exit_on_error(|| {
        match args.cmd {
            Cmd::Sweep(a) => return sweep(a),
            Cmd::Table {
                dir,
                by,
                metrics,
                curve,
                out,
            } => print!(
                "{}",
                embodied::sweep::table::write(
                    &dir,
                    &by,
                    &metrics,
                    curve.as_deref(),
                    out.as_deref()
                )?
            ),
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
