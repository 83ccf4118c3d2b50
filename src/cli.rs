//! Command-line arguments shared by every experiment binary.
use std::path::PathBuf;

use crate::device::Backend;
use crate::viz::Live;

/// Arguments every run takes (`cargo run --release --bin NAME -- [CONFIG] [OPTIONS]`).
#[derive(clap::Args, Debug, Clone)]
pub struct RunArgs {
    /// Run config (TOML). Defaults to the experiment's `runs/<experiment>/default.toml`.
    pub config: Option<PathBuf>,
    /// Override a config value: `--set section.key=value` (repeatable; value in TOML syntax).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// burn backend (overrides the config's `device`).
    #[arg(long, value_enum)]
    pub device: Option<Backend>,
    /// Run folder (default: `runs/out/<experiment>/<env>__<experiment>__<seed>__<unix time>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Continue from the latest checkpoint of `--out`, or of the newest run of this experiment.
    #[arg(long)]
    pub resume: bool,
    /// Start a rerun viewer and stream to it live (the .rrd file is written as well).
    #[arg(long, conflicts_with = "connect")]
    pub spawn: bool,
    /// Stream live to a running rerun viewer, e.g. `rerun+http://127.0.0.1:9876/proxy`.
    #[arg(long, value_name = "URL")]
    pub connect: Option<String>,
    /// Stop as if interrupted (SIGINT) after this many training steps: checkpoint, exit 130.
    /// For testing resume.
    #[arg(long, hide = true)]
    pub stop_after: Option<u64>,
    /// Load and check the config (file, `--set`, range checks), then exit 0 without running:
    /// what `embodied sweep` asks of every run before it starts or submits any.
    #[arg(long)]
    pub check_config: bool,
}

impl RunArgs {
    /// The live-viewer choice.
    pub fn live(&self) -> Live {
        match (&self.connect, self.spawn) {
            (Some(u), _) => Live::Connect(u.clone()),
            (None, true) => Live::Spawn,
            (None, false) => Live::Off,
        }
    }
    /// The config path, or `default`.
    pub fn config_path(&self, default: &str) -> PathBuf {
        self.config
            .clone()
            .unwrap_or_else(|| PathBuf::from(default))
    }
}

pub use crate::progress::EXIT_INTERRUPTED;

/// What `run::start` returns under `--check-config` once the config has loaded and
/// passed its checks: not a failure; [`exit_on_error`] prints it and exits 0.
#[derive(Debug, thiserror::Error)]
#[error("config ok")]
pub struct ConfigChecked;
/// Exit status of a run whose training diverged (NaN or inf); `summary.json` says where.
pub const EXIT_DIVERGED: i32 = 3;
/// Exit status for bad input (config, CLI values, model or motion files).
pub const EXIT_BAD_INPUT: i32 = 2;

/// The `main` of an experiment binary: parses [`RunArgs`] (`bin` and `about` fill `--help`)
/// and runs `run`, exiting with its code or, on error, as [`exit_on_error`] does.
pub fn experiment_main(
    bin: &'static str,
    about: &'static str,
    run: fn(&RunArgs) -> anyhow::Result<i32>,
) -> ! {
    use clap::{Args, FromArgMatches};
    let command = clap::Command::new(bin)
        .version(env!("CARGO_PKG_VERSION"))
        .about(about);
    let matches = RunArgs::augment_args(command).get_matches();
    let args = RunArgs::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    exit_on_error(|| run(&args))
}

/// Runs `main` (after [`crate::keep_freed_memory`]), printing an error chain and exiting
/// non-zero instead of panicking.
pub fn exit_on_error(main: impl FnOnce() -> anyhow::Result<i32>) -> ! {
    crate::keep_freed_memory();
    match main() {
        Ok(code) => std::process::exit(code),
        Err(e) if e.is::<ConfigChecked>() => {
            println!("{e}");
            std::process::exit(0)
        }
        Err(e) => {
            eprintln!("error: {e}");
            for cause in e.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            let bad_input = e.chain().any(|c| {
                c.is::<crate::config::ConfigError>()
                    || c.is::<envs::EnvError>()
                    || c.is::<envs::SimError>()
                    || c.is::<envs::MotionError>()
            });
            std::process::exit(if bad_input { EXIT_BAD_INPUT } else { 1 });
        }
    }
}
