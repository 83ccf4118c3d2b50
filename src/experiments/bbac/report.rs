//! What a `bbac` run reports: each seed's [`SeedReport`], the run's `summary.json`
//! ([`Summary`], keys documented in the README), the final table row and the learning-curve
//! PNG (figure 3.5), and `embodied bbac-table` over several runs.
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

use super::{BbacConfig, EnvName};
use crate::bbac::{nan_from_null, Algo};
use crate::config;
use crate::run::MetricsTable;

/// What each seed reports in `summary.json["seeds"]`.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct SeedReport {
    /// The seed.
    pub seed: u64,
    /// Environment steps done.
    pub env_steps: u64,
    /// An evaluation episode of the test-time policy reached the sparse reward.
    pub solved: bool,
    /// First step at which that happened.
    pub first_solved_step: Option<u64>,
    /// Mean return of the last evaluation.
    #[serde(deserialize_with = "nan_from_null")]
    pub final_return: f64,
    /// Training episodes.
    pub episodes: u64,
    /// First update with a non-finite loss (the seed stopped there).
    pub diverged_at_step: Option<u64>,
    /// Stopped by SIGINT or `--stop-after`.
    #[serde(skip)]
    pub interrupted: bool,
}

/// `summary.json` of a run; its keys are an interface (README "bbac").
#[derive(Debug, Serialize, Deserialize)]
pub struct Summary {
    /// Learner.
    pub algo: Algo,
    /// Environment.
    pub env: EnvName,
    /// Seeds whose test-time policy reached the sparse reward in an evaluation episode.
    pub solved_seeds: usize,
    /// Seeds trained.
    pub n_seeds: usize,
    /// Mean over seeds of the last evaluation's return.
    #[serde(deserialize_with = "nan_from_null")]
    pub final_return_mean: f64,
    /// Population std of the same.
    #[serde(deserialize_with = "nan_from_null")]
    pub final_return_std: f64,
    /// Environment steps per seed.
    pub env_steps: u64,
    /// Per seed.
    pub seeds: Vec<SeedReport>,
    /// Wall time of the run (this invocation), seconds.
    pub wall_time_s: f64,
}

/// Figure 3.5: mean ± std over seeds of the evaluation return, one curve per algorithm.
pub fn learning_curves(
    runs: &[(String, Vec<PathBuf>)],
    out: &Path,
    cfg: &BbacConfig,
) -> Result<()> {
    let mut curves = Vec::new();
    for (label, dirs) in runs {
        let tables = dirs
            .iter()
            .map(|d| MetricsTable::read(d))
            .collect::<Result<Vec<_>>>()?;
        if let Some(c) = crate::plot::aggregate(&tables, "eval/return", label) {
            curves.push(c);
        }
    }
    let env = match cfg.env {
        EnvName::MountainCar => "MountainCarContinuous-v0",
        EnvName::Cartpole => "cart-pole swing-up (eq. A.30)",
    };
    crate::plot::draw(
        out,
        &format!("{env}: evaluation return"),
        "environment steps",
        "return",
        &curves,
        false,
    )
}

/// The run's row of the final table.
pub fn summary_row(s: &Summary) -> String {
    format!(
        "| {} | {}/{} | {:.1} ± {:.1} | {} |",
        s.algo.name(),
        s.solved_seeds,
        s.n_seeds,
        s.final_return_mean,
        s.final_return_std,
        s.env_steps
    )
}

/// The final table (markdown) of some rows.
pub fn table(rows: &[String]) -> String {
    let mut t =
        String::from("| algo | solved seeds | final return | env steps |\n|---|---|---|---|\n");
    for r in rows {
        t.push_str(r);
        t.push('\n');
    }
    t
}

/// `embodied bbac-table RUN...`: the final table over several runs (one per algorithm) and
/// their learning curves in one PNG.
pub fn compare(run_dirs: &[PathBuf], out: Option<&Path>) -> Result<String> {
    if run_dirs.is_empty() {
        bail!("bbac-table: give at least one run folder");
    }
    let mut rows = Vec::new();
    let mut curves = Vec::new();
    let mut cfg0: Option<BbacConfig> = None;
    for d in run_dirs {
        let p = d.join("summary.json");
        let s: Summary = serde_json::from_str(
            &std::fs::read_to_string(&p).with_context(|| format!("cannot read {}", p.display()))?,
        )
        .with_context(|| format!("{}: not a bbac summary", p.display()))?;
        rows.push(summary_row(&s));
        let cp = d.join("config.toml");
        let cfg: BbacConfig = config::from_str(
            &std::fs::read_to_string(&cp)
                .with_context(|| format!("cannot read {}", cp.display()))?,
            &cp,
            &[],
        )?
        .config;
        curves.push((
            s.algo.name().to_string(),
            cfg.seeds
                .iter()
                .map(|k| d.join(format!("seed{k}")))
                .collect::<Vec<_>>(),
        ));
        cfg0.get_or_insert(cfg);
    }
    let png = out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| run_dirs[0].join("comparison.png"));
    learning_curves(&curves, &png, cfg0.as_ref().expect("one run"))?;
    Ok(format!(
        "{}\nlearning curves: {}",
        table(&rows),
        png.display()
    ))
}
