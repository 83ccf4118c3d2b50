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
    /// [`SOLVED_RULE`] holds at the last evaluation: the deterministic test-time policy reached
    /// the sparse reward in more than half of its episodes.
    pub solved: bool,
    /// First evaluation step at which [`SOLVED_RULE`] held.
    pub first_solved_step: Option<u64>,
    /// Fraction of the last evaluation's episodes that reached the sparse reward.
    #[serde(default = "nan", deserialize_with = "nan_from_null")]
    pub final_success_rate: f64,
    /// First evaluation step at which any episode reached the sparse reward.
    #[serde(default)]
    pub first_reached_step: Option<u64>,
    /// Mean return of the last evaluation.
    #[serde(deserialize_with = "nan_from_null")]
    pub final_return: f64,
    /// Training episodes.
    pub episodes: u64,
    /// First update with a non-finite loss (the seed stopped there).
    pub diverged_at_step: Option<u64>,
    /// Seconds of wall time spent training the seed, including every invocation before a
    /// `--resume` (carried in its checkpoints; 0 in checkpoints written before it was kept).
    #[serde(default)]
    pub train_time_s: f64,
    /// Stopped by SIGINT or `--stop-after`.
    #[serde(skip)]
    pub interrupted: bool,
}

/// When a seed counts as solved (`summary.json["solved_rule"]`).
pub const SOLVED_RULE: &str = "the deterministic test-time policy reaches the sparse reward \
     in more than half of the last evaluation's eval_episodes episodes";

fn nan() -> f64 {
    f64::NAN
}

/// `summary.json` of a run; its keys are an interface (README "bbac").
#[derive(Debug, Serialize, Deserialize)]
pub struct Summary {
    /// Learner.
    pub algo: Algo,
    /// Environment.
    pub env: EnvName,
    /// Seeds solved by [`SOLVED_RULE`].
    pub solved_seeds: usize,
    /// [`SOLVED_RULE`], spelled out.
    #[serde(default)]
    pub solved_rule: String,
    /// Mean over seeds of the last evaluation's success rate.
    #[serde(default = "nan", deserialize_with = "nan_from_null")]
    pub final_success_rate_mean: f64,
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
    /// The longest of the seeds' `train_time_s`: the run's training time over all its
    /// invocations (seeds train side by side).
    #[serde(default)]
    pub train_time_s: f64,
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
        EnvName::Humanoid => "Humanoid-v3",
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
        "| {} | {}/{} | {:.2} | {:.1} ± {:.1} | {} |",
        s.algo.name(),
        s.solved_seeds,
        s.n_seeds,
        s.final_success_rate_mean,
        s.final_return_mean,
        s.final_return_std,
        s.env_steps
    )
}

/// The final table (markdown) of some rows.
pub fn table(rows: &[String]) -> String {
    let mut t =
        String::from(
        "| algo | solved seeds | final success rate | final return | env steps |\n|---|---|---|---|---|\n",
    );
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
