//! Policy evaluation with Bayesian Bellman Operators (thesis §3.6.1, figures 3.3/3.4,
//! appendix A.2): every method of `[[methods]]` is trained on the task's dataset for each
//! seed, `RMSE(V̂, V^π)` is logged against steps (metrics.csv, rerun, PNG), and a table of the
//! final RMSEs is printed and written to `summary.json`.
//!
//! Ground truth: exact for the triangle (`V^π = 0`) and the LQ pendulum (Lyapunov equation),
//! Monte Carlo on a 25×25 grid for Puddle World and Mountain Car, cached under
//! `runs/out/bbo_ground_truth/` keyed by task and every ground-truth parameter.
use std::path::PathBuf;

use anyhow::{Context, Result};
use envs::policy_eval::{
    self, lq_pendulum::LqPendulumConfig, mountain_car as mc, EvalSet, LqPendulum, PuddleWorld,
    Transitions,
};
use rand::{rngs::StdRng, SeedableRng};
use rerun::blueprint::{Blueprint, TimeSeriesView, Vertical};
use serde::{Deserialize, Serialize};

use crate::bbo::train::{
    geometry, train_batched, train_network, train_triangle, BatchState, SeedRun, TrainSettings,
};
use crate::bbo::{Algorithm, LowerLevel, MethodConfig, UpperStep};
use crate::cli::{RunArgs, EXIT_INTERRUPTED};
use crate::config::{Checks, Validate};
use crate::device::Backend;
use crate::plot::{draw, Curve};
use crate::progress::{bar, stop_requested};
use crate::run::{write_atomic, Experiment, Metrics, Started, DEFAULT_OUT_ROOT};

/// `[task]`: which task (`name = "..."`, one of the four benchmarks), with exactly that task's
/// keys: its dataset and its ground truth (any other key is an error).
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "name", rename_all = "snake_case")]
pub enum TaskConfig {
    /// Tsitsiklis & Van Roy's triangle (A.2.1), scalar spiral model.
    Tsitsiklis(TsitsiklisTask),
    /// Puddle World, random up/down policy.
    Puddle(PuddleTask),
    /// Mountain Car, push along the velocity.
    Mountaincar(MountaincarTask),
    /// The 100-link LQ pendulum, optimal policy.
    Pendulum(PendulumTask),
}

/// `name = "tsitsiklis"`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TsitsiklisTask {
    /// The initial parameter ω0.
    pub omega0: f64,
}

/// `name = "puddle"`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PuddleTask {
    /// Transitions in the dataset (A.2.2: 2e4).
    pub transitions: usize,
    /// Ground-truth grid side (A.2.2: 25).
    pub grid: usize,
    /// Monte Carlo rollouts per grid state (A.2.2: 1000).
    pub mc_rollouts: usize,
    /// Steps per rollout at most (A.2.2: 1000).
    pub mc_horizon: usize,
    /// Std of the motion noise.
    pub noise: f64,
}

/// `name = "mountaincar"`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MountaincarTask {
    /// Transitions in the dataset (A.2.2: 2e4).
    pub transitions: usize,
    /// Ground-truth grid side (A.2.2: 25).
    pub grid: usize,
    /// Monte Carlo rollouts per grid state (A.2.2: 1000).
    pub mc_rollouts: usize,
    /// Steps per rollout at most (A.2.2: 1000).
    pub mc_horizon: usize,
}

/// `name = "pendulum"`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PendulumTask {
    /// Transitions in the dataset (A.2.2: 5e4).
    pub transitions: usize,
    /// Evaluation states with exact values (A.2.2: 5000).
    pub eval_states: usize,
    /// The LQ system.
    pub pendulum: LqPendulumConfig,
}

crate::bbo::tagged::tagged_enum!(TaskConfig, tag "name", label "task", {
    Tsitsiklis = "tsitsiklis",
    Puddle = "puddle",
    Mountaincar = "mountaincar",
    Pendulum = "pendulum",
});

/// The Monte Carlo ground-truth keys of Puddle World and Mountain Car.
fn check_monte_carlo(c: &mut Checks, grid: usize, rollouts: usize, horizon: usize) {
    c.range("grid", grid, 2, 1000);
    c.range("mc_rollouts", rollouts, 1, 1_000_000);
    c.range("mc_horizon", horizon, 1, 1_000_000);
}

impl Validate for TaskConfig {
    fn validate(&self, c: &mut Checks) {
        match self {
            TaskConfig::Tsitsiklis(t) => c.range("omega0", t.omega0, -1e4, 1e4),
            TaskConfig::Puddle(t) => {
                c.range("transitions", t.transitions, 1, 10_000_000);
                check_monte_carlo(c, t.grid, t.mc_rollouts, t.mc_horizon);
                c.range("noise", t.noise, 0.0, 1.0);
            }
            TaskConfig::Mountaincar(t) => {
                c.range("transitions", t.transitions, 1, 10_000_000);
                check_monte_carlo(c, t.grid, t.mc_rollouts, t.mc_horizon);
            }
            TaskConfig::Pendulum(t) => {
                c.range("transitions", t.transitions, 1, 10_000_000);
                c.range("eval_states", t.eval_states, 1, 1_000_000);
                let p = &t.pendulum;
                c.section("pendulum", |c| {
                    c.range("links", p.links, 1, 500);
                    c.positive("mass", p.mass);
                    c.positive("length", p.length);
                    c.range("dt", p.dt, 1e-6, 1.0);
                    c.range("noise", p.noise, 0.0, 100.0);
                    c.positive("penalty", p.penalty);
                    c.range("action_penalty", p.action_penalty, 0.0, 1e6);
                    c.range("policy_noise", p.policy_noise, 0.0, 100.0);
                });
            }
        }
    }
}

/// Every setting of a `bbo_eval` run (`runs/bbo/<task>.toml`).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BboEvalConfig {
    /// First seed; the run uses `seed, seed + 1, ..., seed + seeds − 1`. A seed fixes the
    /// dataset, the network initialisation and the minibatch stream.
    pub seed: u64,
    /// Number of seeds (each with its own dataset).
    pub seeds: usize,
    /// Training steps per method and seed.
    pub steps: u64,
    /// Measure RMSE every this many steps.
    pub eval_every: u64,
    /// How networks are trained: `batched` (default, every seed at once, hand-written passes,
    /// checkpoints and `--resume`) or `burn` (one seed at a time through burn autodiff on
    /// `device`, the reference; no checkpoints).
    #[serde(default)]
    pub engine: Engine,
    /// burn backend of `engine = "burn"`.
    pub device: Backend,
    /// Minutes between checkpoints of a running method (batched engine).
    #[serde(default = "default_checkpoint_minutes")]
    pub checkpoint_minutes: f64,
    /// Discount (A.2.2: 0.98; A.2.1: 0.9).
    pub gamma: f64,
    /// Minibatch size (A.2.2: 512).
    pub batch_size: usize,
    /// Hidden units of the one-hidden-layer value network (A.2.2: 256; pendulum 512).
    pub hidden: usize,
    /// A method diverged when its RMSE exceeds this × its initial RMSE (or is not finite).
    pub divergence_factor: f64,
    /// The task.
    pub task: TaskConfig,
    /// The methods to compare.
    pub methods: Vec<MethodConfig>,
    /// Run only these `[[methods]]` entries, by name (default: all): one method per run, as a
    /// sweep over methods wants (`runs/sweeps/bbo_puddle.toml`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub only: Vec<String>,
}

/// `engine = "..."`: which trainer runs the network tasks.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Engine {
    /// [`crate::bbo::batched`]: all seeds together.
    #[default]
    Batched,
    /// [`train_network`]: burn autodiff, one seed at a time.
    Burn,
}

fn default_checkpoint_minutes() -> f64 {
    10.0
}

impl BboEvalConfig {
    /// Whether this run keeps checkpoints (network tasks on the batched engine).
    pub fn checkpoints(&self) -> bool {
        self.engine == Engine::Batched && !matches!(self.task, TaskConfig::Tsitsiklis(_))
    }
}

impl Validate for BboEvalConfig {
    fn validate(&self, c: &mut Checks) {
        c.range("seeds", self.seeds, 1, 1000);
        c.range("steps", self.steps, 1, 100_000_000);
        c.range("eval_every", self.eval_every, 1, 100_000_000);
        c.range("gamma", self.gamma, 0.0, 0.9999);
        c.range("batch_size", self.batch_size, 1, 1 << 16);
        c.range("hidden", self.hidden, 1, 8192);
        c.range("checkpoint_minutes", self.checkpoint_minutes, 0.0, 1e4);
        c.require(
            self.divergence_factor > 1.0 && self.divergence_factor.is_finite(),
            "divergence_factor",
            self.divergence_factor,
            "a finite number > 1",
        );
        c.require(
            !self.methods.is_empty(),
            "methods",
            "[]",
            "at least one [[methods]] entry",
        );
        for (i, m) in self.methods.iter().enumerate() {
            c.section(&format!("methods[{i}]"), |c| m.validate(c));
            if self.methods[..i].iter().any(|o| o.name == m.name) {
                c.require(
                    false,
                    &format!("methods[{i}].name"),
                    &m.name,
                    "a name no other method has",
                );
            }
        }
        for (i, name) in self.only.iter().enumerate() {
            c.require(
                self.methods.iter().any(|m| &m.name == name),
                &format!("only[{i}]"),
                name,
                "the name of a [[methods]] entry",
            );
        }
        // the triangle's scalar model takes eq. 3.28's step (A.2.1); networks have no exact MAP
        let triangle = matches!(self.task, TaskConfig::Tsitsiklis(_));
        for (i, m) in self.methods.iter().enumerate() {
            let Algorithm::GradientBbo(s) = &m.algorithm else {
                continue;
            };
            if triangle && s.upper_step == UpperStep::Adam {
                c.require(
                    false,
                    &format!("methods[{i}].upper_step"),
                    "adam",
                    "`polyak`: the triangle's scalar model takes eq. 3.28's step (A.2.1)",
                );
            }
            if !triangle && s.lower_level == LowerLevel::ExactMap {
                c.require(
                    false,
                    &format!("methods[{i}].lower_level"),
                    "exact_map",
                    "`steps`: the exact lower level exists only for the triangle's scalar model",
                );
            }
        }
        c.section("task", |c| self.task.validate(c));
    }
}

/// The viewer layout of a run of `methods`: the RMSE curves of all methods together (mean
/// over seeds, `eval/rmse/<method>/mean`), and every seed's curve below
/// (`eval/rmse/<method>/seed_<k>`). rerun's entity filters match one path or a whole subtree,
/// so the first view lists the methods' means and the second takes `eval/rmse` without them.
pub fn blueprint_of(methods: &[MethodConfig]) -> Blueprint {
    let means: Vec<String> = methods
        .iter()
        .map(|m| format!("/eval/rmse/{}/mean", slug(&m.name)))
        .collect();
    let all = "+ /eval/rmse/**".to_string();
    let (mean_view, seed_view) = if means.is_empty() {
        (vec![all.clone()], vec![all])
    } else {
        (
            means.iter().map(|p| format!("+ {p}")).collect(),
            std::iter::once(all)
                .chain(means.iter().map(|p| format!("- {p}")))
                .collect::<Vec<_>>(),
        )
    };
    crate::viz::layout(
        Vertical::new([
            TimeSeriesView::new("RMSE(V̂, V^π), mean over seeds")
                .with_origin("eval/rmse")
                .with_contents(mean_view)
                .into(),
            TimeSeriesView::new("RMSE per method and seed")
                .with_origin("eval/rmse")
                .with_contents(seed_view)
                .into(),
        ]),
        "global_step",
    )
}

/// The default viewer layout (`rerun_blueprints/bbo_eval.rbl`), for any config: without the
/// method names both views show every curve under `eval/rmse` (a run sends
/// [`blueprint_of`] its methods).
pub fn blueprint() -> Blueprint {
    blueprint_of(&[])
}

/// `name` as an entity-path / CSV-column segment.
pub fn slug(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect();
    s.split('_')
        .filter(|p| !p.is_empty())
        .collect::<Vec<_>>()
        .join("_")
}

/// The ground-truth evaluation set, cached for the Monte Carlo tasks.
pub fn ground_truth(cfg: &BboEvalConfig) -> Result<(EvalSet, GroundTruthInfo)> {
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let estimator = |key, rollouts, horizon| MonteCarlo {
        key,
        rollouts,
        horizon,
        gamma: cfg.gamma,
        threads,
    };
    match &cfg.task {
        TaskConfig::Tsitsiklis(_) => Ok((
            EvalSet {
                obs_dim: 1,
                obs: vec![],
                values: vec![0.0; 3],
            },
            GroundTruthInfo::source("exact: V = 0"),
        )),
        TaskConfig::Pendulum(t) => {
            let sys = LqPendulum::new(t.pendulum.clone(), cfg.gamma)
                .context("LQ pendulum ground truth")?;
            // evaluation states: independent of the training seed
            let mut rng = StdRng::seed_from_u64(0xe7a1_5eed);
            let set = sys.eval_set(t.eval_states, 1000, 10, &mut rng);
            Ok((
                set,
                GroundTruthInfo {
                    states: Some(t.eval_states),
                    ..GroundTruthInfo::source(
                        "exact: discounted Lyapunov equation of the Riccati-optimal gain with Gaussian torque noise",
                    )
                },
            ))
        }
        TaskConfig::Puddle(t) => {
            let (grid, rollouts, horizon) = (t.grid, t.mc_rollouts, t.mc_horizon);
            let key = format!(
                "puddle__grid{grid}_r{rollouts}_h{horizon}_g{}_noise{}",
                cfg.gamma, t.noise
            );
            let w = PuddleWorld { noise: t.noise };
            let states = policy_eval::grid_states(grid, PuddleWorld::LOW, PuddleWorld::HIGH);
            estimator(key, rollouts, horizon).values(
                &states,
                |s, rng| w.step(*s, rng),
                PuddleWorld::observe,
            )
        }
        TaskConfig::Mountaincar(t) => {
            let (grid, rollouts, horizon) = (t.grid, t.mc_rollouts, t.mc_horizon);
            let key = format!(
                "mountaincar__grid{grid}_r{rollouts}_h{horizon}_g{}",
                cfg.gamma
            );
            let states: Vec<[f32; 2]> = policy_eval::grid_states(grid, mc::LOW, mc::HIGH)
                .iter()
                .map(|s| [s[0] as f32, s[1] as f32])
                .collect();
            estimator(key, rollouts, horizon).values(&states, |s, _| mc::step(*s), mc::observe)
        }
    }
}

/// A Monte Carlo ground truth: its cache key and estimator settings.
struct MonteCarlo {
    key: String,
    rollouts: usize,
    horizon: usize,
    gamma: f64,
    threads: usize,
}

impl MonteCarlo {
    /// `V^π` at `states` (observed through `observe`) from the cache, or estimated by
    /// rollouts of `step` and cached.
    fn values<S: Clone + Sync, O: IntoIterator<Item = f32>>(
        &self,
        states: &[S],
        step: impl Fn(&S, &mut StdRng) -> (S, f64, bool) + Sync,
        observe: impl Fn(S) -> O,
    ) -> Result<(EvalSet, GroundTruthInfo)> {
        monte_carlo(&self.key, states.len(), self.threads, |on_state| {
            let v = policy_eval::monte_carlo_values(
                states,
                self.rollouts,
                self.horizon,
                self.gamma,
                1,
                self.threads,
                step,
                on_state,
            );
            let obs = states.iter().flat_map(|s| observe(s.clone())).collect();
            (obs, v)
        })
    }
}

/// A Monte Carlo ground truth on `states` states, read from the cache under `key`
/// or computed by `compute(on_state)` (`(observations, values)`) and cached.
fn monte_carlo(
    key: &str,
    states: usize,
    threads: usize,
    compute: impl FnOnce(&(dyn Fn() + Sync)) -> (Vec<f32>, Vec<f64>),
) -> Result<(EvalSet, GroundTruthInfo)> {
    let dir = PathBuf::from(DEFAULT_OUT_ROOT).join("bbo_ground_truth");
    let file = dir.join(format!("{key}.json"));
    if let Ok(text) = std::fs::read_to_string(&file) {
        if let Ok(set) = serde_json::from_str::<CachedSet>(&text) {
            println!("ground truth: cached {}", file.display());
            return Ok((
                EvalSet {
                    obs_dim: 2,
                    obs: set.obs,
                    values: set.values,
                },
                GroundTruthInfo {
                    cache: Some(file),
                    ..GroundTruthInfo::source("monte carlo (cached)")
                },
            ));
        }
    }
    let pb = bar(states as u64, "ground truth");
    let on_state = || pb.inc(1);
    let started = std::time::Instant::now();
    let (obs, values) = compute(&on_state);
    pb.finish_and_clear();
    let secs = started.elapsed().as_secs_f64();
    println!(
        "ground truth: {} states by Monte Carlo in {secs:.1} s on {threads} threads -> {}",
        states,
        file.display()
    );
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let cached = CachedSet {
        key: key.to_string(),
        obs: obs.clone(),
        values: values.clone(),
    };
    write_atomic(&file, serde_json::to_string(&cached)?.as_bytes())?;
    Ok((
        EvalSet {
            obs_dim: 2,
            obs,
            values,
        },
        GroundTruthInfo {
            cache: Some(file),
            seconds: Some(secs),
            threads: Some(threads),
            ..GroundTruthInfo::source("monte carlo")
        },
    ))
}

/// `summary.json["ground_truth"]`: where `V^π` came from.
#[derive(Debug, Serialize)]
pub struct GroundTruthInfo {
    /// How the values were obtained.
    pub source: &'static str,
    /// The Monte Carlo cache file.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cache: Option<PathBuf>,
    /// Seconds the Monte Carlo estimate took (when computed, not cached).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seconds: Option<f64>,
    /// Threads it ran on.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub threads: Option<usize>,
    /// Evaluation states with exact values (LQ pendulum).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub states: Option<usize>,
}

impl GroundTruthInfo {
    fn source(source: &'static str) -> Self {
        Self {
            source,
            cache: None,
            seconds: None,
            threads: None,
            states: None,
        }
    }
}

/// `summary.json` of a comparison; its keys are an interface (README "bbo_eval").
#[derive(Debug, Serialize)]
pub struct Summary {
    /// `bbo_eval`.
    pub experiment: &'static str,
    /// The run folder's name.
    pub run: String,
    /// The task's name.
    pub task: &'static str,
    /// The trainer of the network tasks (`batched` or `burn`).
    pub engine: Engine,
    /// The burn backend (of `engine = "burn"`).
    pub device: &'static str,
    /// Training steps per method and seed.
    pub steps: u64,
    /// The seeds run.
    pub seeds: Vec<u64>,
    /// Stopped by SIGINT before every method ran.
    pub interrupted: bool,
    /// Where `V^π` came from.
    pub ground_truth: GroundTruthInfo,
    /// States the RMSE is measured on.
    pub eval_states: usize,
    /// Wall time of the run [s].
    pub wall_time_s: f64,
    /// Per method, by its `name`.
    pub methods: std::collections::BTreeMap<String, MethodSummary>,
    /// `plots/rmse.png`.
    pub plot: PathBuf,
    /// The recording.
    pub recording: PathBuf,
    /// The resolved config.
    pub config: BboEvalConfig,
}

#[derive(Serialize, Deserialize)]
struct CachedSet {
    key: String,
    obs: Vec<f32>,
    values: Vec<f64>,
}

/// The training dataset of one seed.
pub fn dataset(cfg: &BboEvalConfig, seed: u64) -> Result<Transitions> {
    let mut rng = StdRng::seed_from_u64(seed ^ 0x0da7_a5e7);
    Ok(match &cfg.task {
        TaskConfig::Tsitsiklis(_) => Transitions::new(1),
        TaskConfig::Puddle(t) => PuddleWorld { noise: t.noise }.dataset(t.transitions, &mut rng),
        TaskConfig::Mountaincar(t) => mc::dataset(t.transitions, &mut rng),
        TaskConfig::Pendulum(t) => {
            LqPendulum::new(t.pendulum.clone(), cfg.gamma)?.dataset(t.transitions, 1000, &mut rng)
        }
    })
}

/// One method's result over all seeds (an entry of `summary.json["methods"]`).
#[derive(Debug, Serialize)]
pub struct MethodSummary {
    /// The algorithm (its config spelling, e.g. `gradient_bbo`).
    pub algorithm: &'static str,
    /// Mean over the seeds that did not diverge of the last RMSE (null if all diverged).
    pub final_rmse_mean: Option<f64>,
    /// Population std of the same.
    pub final_rmse_std: Option<f64>,
    /// Whether any seed diverged.
    pub diverged: bool,
    /// The earliest step at which a seed's RMSE crossed the bound (null if none).
    pub diverged_at_step: Option<u64>,
    /// Seeds run.
    pub seeds: Vec<u64>,
    /// Last RMSE per seed (null where not finite).
    pub final_rmse_per_seed: Vec<Option<f64>>,
    /// Divergence step per seed.
    pub diverged_at_step_per_seed: Vec<Option<u64>>,
    /// Training steps done per seed.
    pub steps_done_per_seed: Vec<u64>,
    /// Mean wall time per seed per 100k training steps [s] (batched engine: the batch's time
    /// divided by its seeds).
    pub wall_s_per_100k_steps: f64,
    /// Wall time of the method, all seeds [s].
    pub wall_s: f64,
}

fn summarise(m: &MethodConfig, runs: &[SeedRun]) -> MethodSummary {
    let ok: Vec<f64> = runs
        .iter()
        .filter(|r| r.diverged_at_step.is_none() && r.final_rmse.is_finite())
        .map(|r| r.final_rmse)
        .collect();
    let (mean, std) = if ok.is_empty() {
        (None, None)
    } else {
        let (m, sd) = crate::plot::mean_std(&ok);
        (Some(m), Some(sd))
    };
    let per_100k: Vec<f64> = runs
        .iter()
        .filter(|r| r.steps_done > 0)
        .map(|r| r.wall_s / r.steps_done as f64 * 1e5)
        .collect();
    MethodSummary {
        algorithm: m.algorithm.name(),
        final_rmse_mean: mean,
        final_rmse_std: std,
        diverged: runs.iter().any(|r| r.diverged_at_step.is_some()),
        diverged_at_step: runs.iter().filter_map(|r| r.diverged_at_step).min(),
        seeds: runs.iter().map(|r| r.seed).collect(),
        final_rmse_per_seed: runs
            .iter()
            .map(|r| r.curve.last().map(|c| c.1).filter(|v| v.is_finite()))
            .collect(),
        diverged_at_step_per_seed: runs.iter().map(|r| r.diverged_at_step).collect(),
        steps_done_per_seed: runs.iter().map(|r| r.steps_done).collect(),
        wall_s: runs.iter().map(|r| r.wall_s).sum(),
        wall_s_per_100k_steps: if per_100k.is_empty() {
            0.0
        } else {
            per_100k.iter().sum::<f64>() / per_100k.len() as f64
        },
    }
}

/// Mean ± std over seeds at every step all seeds evaluated with a finite value.
fn curve(label: &str, runs: &[SeedRun]) -> Option<Curve> {
    let first = runs.first()?;
    let mut c = Curve {
        label: label.into(),
        x: vec![],
        mean: vec![],
        std: vec![],
    };
    for (i, &(step, _)) in first.curve.iter().enumerate() {
        let vals: Vec<f64> = runs
            .iter()
            .filter_map(|r| r.curve.get(i).filter(|p| p.0 == step).map(|p| p.1))
            .collect();
        if vals.len() != runs.len() || vals.iter().any(|v| !v.is_finite()) {
            break;
        }
        let (m, sd) = crate::plot::mean_std(&vals);
        c.x.push(step as f64);
        c.mean.push(m);
        c.std.push(sd);
    }
    (!c.x.is_empty()).then_some(c)
}

/// Logs one RMSE reading of `m` on seed `seed` to the recording.
fn log_rmse(viz: &crate::viz::Viz, m: &MethodConfig, seed: u64, step: u64, r: f64) {
    viz.set_step("global_step", step as i64);
    if r.is_finite() {
        let _ = viz.scalar(&format!("eval/rmse/{}/seed_{seed}", slug(&m.name)), r);
    }
}

/// A checkpoint of a comparison (`checkpoints/step_N/state.cbor`): the results of the
/// methods finished, and the state of the one running (all its seeds), so `--resume`
/// continues it with the same numbers.
#[derive(Default, Serialize, Deserialize)]
struct Progress {
    /// Results of `methods[..done.len()]`.
    done: Vec<Vec<SeedRun>>,
    /// `methods[done.len()]` part-way.
    current: Option<BatchState>,
    /// Wall time of the run up to the checkpoint [s].
    wall_s: f64,
}

impl Progress {
    const FILE: &'static str = "state.cbor";

    fn read(dir: &std::path::Path) -> Result<Self> {
        let file = dir.join(Self::FILE);
        let f = std::fs::File::open(&file)
            .with_context(|| format!("--resume: cannot read {}", file.display()))?;
        ciborium::from_reader(std::io::BufReader::new(f))
            .with_context(|| format!("--resume: {} is not a bbo_eval checkpoint", file.display()))
    }

    /// Writes a checkpoint named after the method index `method` and the running method's step.
    fn save(
        run: &crate::run::Run,
        done: &[Vec<SeedRun>],
        current: Option<&BatchState>,
        method: usize,
    ) -> Result<()> {
        #[derive(Serialize)]
        struct View<'a> {
            done: &'a [Vec<SeedRun>],
            current: Option<&'a BatchState>,
            wall_s: f64,
        }
        let view = View {
            done,
            current,
            wall_s: run.wall_time(),
        };
        let mut bytes = Vec::new();
        ciborium::into_writer(&view, &mut bytes)?;
        let step = method as u64 * 1_000_000_000 + current.map_or(0, |c| c.steps_done);
        crate::run::save_checkpoint(&run.dir, step, u64::MAX, |dir| {
            write_atomic(&dir.join(Self::FILE), &bytes)
        })?;
        Ok(())
    }
}

/// Runs the comparison; returns the process exit code.
pub fn run(args: &RunArgs) -> Result<i32> {
    let Started {
        cfg,
        mut run,
        viz,
        resume_from,
    } = crate::run::start(args, &[], |cfg: &mut BboEvalConfig| {
        if !cfg.only.is_empty() {
            let only = cfg.only.clone();
            cfg.methods.retain(|m| only.contains(&m.name));
        }
        Ok((cfg.task.name().to_string(), cfg.seed))
    })?;
    let task = cfg.task.name();
    if resume_from.is_some() && !cfg.checkpoints() {
        anyhow::bail!(
            "--resume: only network tasks with engine = \"batched\" keep checkpoints (this run: task {}, engine {:?})",
            task,
            cfg.engine
        );
    }
    let (eval, gt_info) = ground_truth(&cfg)?;
    let seeds: Vec<u64> = (0..cfg.seeds as u64).map(|k| cfg.seed + k).collect();
    let settings = TrainSettings {
        steps: cfg.steps,
        eval_every: cfg.eval_every,
        batch_size: cfg.batch_size,
        gamma: cfg.gamma,
        hidden: cfg.hidden,
        divergence_factor: cfg.divergence_factor,
    };
    let datasets: Vec<Transitions> = seeds
        .iter()
        .map(|&s| dataset(&cfg, s))
        .collect::<Result<_>>()?;
    // with --resume: the methods finished before, and the running one's state
    let mut progress = match &resume_from {
        Some(dir) => Progress::read(dir)?,
        None => Progress::default(),
    };
    run.wall_offset = progress.wall_s;
    let mut results: Vec<Vec<SeedRun>> = std::mem::take(&mut progress.done);
    let mut interrupted = false;
    let mut last_checkpoint = std::time::Instant::now();
    let checkpoint_every = cfg.checkpoint_minutes * 60.0;
    for (mi, m) in cfg.methods.iter().enumerate().skip(results.len()) {
        let runs = match (&cfg.task, cfg.engine) {
            (TaskConfig::Tsitsiklis(t), _) => {
                let pb = bar(cfg.steps, &m.name);
                let mut on_eval = |step: u64, r: f64| log_rmse(&viz, m, seeds[0], step, r);
                let mut r =
                    train_triangle(&m.algorithm, &settings, t.omega0, Some(&pb), &mut on_eval);
                pb.finish_and_clear();
                r.seed = seeds[0];
                vec![r]
            }
            (_, Engine::Batched) => {
                let g = geometry(&m.algorithm, datasets[0].obs_dim, cfg.hidden);
                let mut state = match progress.current.take() {
                    Some(s) => s,
                    None => BatchState::start(&m.algorithm, &g, &eval, &settings, &seeds),
                };
                for (k, r) in state.runs.iter().enumerate() {
                    if r.steps_done == 0 {
                        log_rmse(&viz, m, seeds[k], 0, r.curve[0].1);
                    }
                }
                let pb = bar(cfg.steps, &format!("{} ({} seeds)", m.name, seeds.len()));
                pb.set_position(state.steps_done);
                let data: Vec<&Transitions> = datasets.iter().collect();
                let mut on_eval =
                    |k: usize, step: u64, r: f64| log_rmse(&viz, m, seeds[k], step, r);
                let mut on_chunk = |st: &BatchState| -> Result<bool> {
                    let stopping = stop_requested()
                        || args
                            .stop_after
                            .is_some_and(|n| st.steps_done >= n && st.steps_done < cfg.steps);
                    if stopping || last_checkpoint.elapsed().as_secs_f64() >= checkpoint_every {
                        Progress::save(&run, &results, Some(st), mi)?;
                        last_checkpoint = std::time::Instant::now();
                    }
                    Ok(stopping)
                };
                train_batched(
                    &m.algorithm,
                    &g,
                    &data,
                    &eval,
                    &settings,
                    &mut state,
                    Some(&pb),
                    &mut on_eval,
                    &mut on_chunk,
                )?;
                pb.finish_and_clear();
                println!(
                    "{}: {} seeds batched, {:.1} s ({:.1} s per seed per 100k steps)",
                    m.name,
                    seeds.len(),
                    state.wall_s,
                    state.wall_s / seeds.len() as f64 / state.steps_done.max(1) as f64 * 1e5
                );
                state.runs
            }
            (_, Engine::Burn) => {
                let device = cfg.device.autodiff();
                let mut runs = Vec::new();
                for (k, &seed) in seeds.iter().enumerate() {
                    let pb = bar(cfg.steps, &format!("{} s{seed}", m.name));
                    let mut on_eval = |step: u64, r: f64| log_rmse(&viz, m, seed, step, r);
                    let r = train_network(
                        &m.algorithm,
                        &datasets[k],
                        &eval,
                        &settings,
                        seed,
                        &device,
                        Some(&pb),
                        &mut on_eval,
                    )?;
                    pb.finish_and_clear();
                    let stop = r.interrupted;
                    runs.push(r);
                    if stop {
                        break;
                    }
                }
                runs
            }
        };
        for r in &runs {
            let fin = r.curve.last().map(|c| c.1).unwrap_or(f64::NAN);
            match r.diverged_at_step {
                Some(s) => println!(
                    "{} seed {}: diverged at step {s} (rmse {fin:.4e})",
                    m.name, r.seed
                ),
                None => println!(
                    "{} seed {}: final rmse {fin:.4e} after {} steps",
                    m.name, r.seed, r.steps_done
                ),
            }
        }
        let stop = runs.iter().any(|r| r.interrupted) || stop_requested();
        results.push(runs);
        if stop {
            interrupted = true;
            break;
        }
        if cfg.checkpoints() {
            Progress::save(&run, &results, None, mi + 1)?;
            last_checkpoint = std::time::Instant::now();
        }
    }

    // mean curves to rerun, metrics.csv (one column per method and seed, plus the mean)
    let methods = &cfg.methods[..results.len()];
    let mut curves = Vec::new();
    for (m, runs) in methods.iter().zip(&results) {
        if let Some(c) = curve(&m.name, runs) {
            for (x, y) in c.x.iter().zip(&c.mean) {
                viz.set_step("global_step", *x as i64);
                viz.scalar(&format!("eval/rmse/{}/mean", slug(&m.name)), *y)?;
            }
            curves.push(c);
        }
    }
    let mut steps: Vec<u64> = results
        .iter()
        .flatten()
        .flat_map(|r| r.curve.iter().map(|c| c.0))
        .collect();
    steps.sort_unstable();
    steps.dedup();
    let mut metrics = Metrics::open(&run.dir, None)?;
    let mut names: Vec<String> = Vec::new();
    for (m, runs) in methods.iter().zip(&results) {
        names.push(format!("eval/rmse/{}/mean", slug(&m.name)));
        names.extend(
            runs.iter()
                .map(|r| format!("eval/rmse/{}/seed_{}", slug(&m.name), r.seed)),
        );
    }
    for &step in &steps {
        let mut row: Vec<(&str, f64)> = Vec::new();
        let mut k = 0;
        for (ci, runs) in results.iter().enumerate() {
            let mean = curves
                .iter()
                .find(|c| c.label == methods[ci].name)
                .and_then(|c| {
                    c.x.iter()
                        .position(|x| *x as u64 == step)
                        .map(|i| c.mean[i])
                });
            row.push((names[k].as_str(), mean.unwrap_or(f64::NAN)));
            k += 1;
            for r in runs {
                let v = r
                    .curve
                    .iter()
                    .find(|c| c.0 == step)
                    .map(|c| c.1)
                    .unwrap_or(f64::NAN);
                row.push((names[k].as_str(), v));
                k += 1;
            }
        }
        metrics.row(step, run.wall_time(), &row)?;
    }
    metrics.flush()?;
    std::fs::create_dir_all(run.path("plots"))?;
    let png = run.path("plots/rmse.png");
    if !curves.is_empty() {
        let title = format!(
            "{task}: RMSE(V̂, V^π), mean ± std over {} seed(s)",
            seeds.len()
        );
        // log scale only when the curves span more than a decade (plotters labels no ticks on
        // a log axis narrower than that)
        let means = curves
            .iter()
            .flat_map(|c| c.mean.iter().copied())
            .filter(|v| *v > 0.0);
        let (lo, hi) = means.fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
        draw(&png, &title, "step", "RMSE", &curves, hi > 10.0 * lo)?;
        println!("plot: {}", png.display());
    }

    // table + summary
    let mut table = std::collections::BTreeMap::new();
    println!(
        "\n{:<28} {:>24} {:>18} {:>14}",
        "method", "final RMSE (mean ± std)", "diverged at step", "s / 100k steps"
    );
    for (m, runs) in methods.iter().zip(&results) {
        let s = summarise(m, runs);
        let rmse = match (s.final_rmse_mean, s.final_rmse_std) {
            (Some(a), Some(b)) if a < 1e-3 => format!("{a:.3e} ± {b:.1e}"),
            (Some(a), Some(b)) => format!("{a:.4} ± {b:.4}"),
            _ => "-".into(),
        };
        let div = s
            .diverged_at_step
            .map(|v| v.to_string())
            .unwrap_or_else(|| "no".into());
        println!(
            "{:<28} {:>24} {:>18} {:>14.1}",
            m.name, rmse, div, s.wall_s_per_100k_steps
        );
        table.insert(m.name.clone(), s);
    }
    let rrd = viz.finish()?;
    let summary = Summary {
        experiment: BboEvalConfig::NAME,
        run: run.name.clone(),
        task,
        engine: cfg.engine,
        device: cfg.device.name(),
        steps: cfg.steps,
        seeds,
        interrupted,
        ground_truth: gt_info,
        eval_states: eval.values.len(),
        wall_time_s: run.wall_time(),
        methods: table,
        plot: png,
        recording: rrd,
        config: cfg,
    };
    run.write_summary(&summary)?;
    Ok(if interrupted { EXIT_INTERRUPTED } else { 0 })
}

impl Experiment for BboEvalConfig {
    const NAME: &'static str = "bbo_eval";
    const APP_ID: &'static str = "embodied_bbo_eval";
    const DEFAULT_CONFIG: &'static str = "runs/bbo/mountaincar.toml";
    fn device_mut(&mut self) -> Option<&mut Backend> {
        Some(&mut self.device)
    }
    fn blueprint(&self) -> Blueprint {
        blueprint_of(&self.methods)
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;
    use crate::config;
    use crate::test_util::says;

    /// Every shipped config loads, and its snapshot (the run folder's `config.toml`) loads back
    /// to the same config.
    #[test]
    fn shipped_configs_load_and_their_snapshots_read_back() {
        for name in ["tsitsiklis", "puddle", "mountaincar", "pendulum100"] {
            let path = PathBuf::from(format!("runs/bbo/{name}.toml"));
            let cfg: BboEvalConfig = config::load(&path, &[]).unwrap().config;
            let snapshot = config::to_toml(&cfg);
            let again: BboEvalConfig = config::from_str(&snapshot, &path, &[])
                .unwrap_or_else(|e| panic!("{e}\n{snapshot}"))
                .config;
            assert_eq!(cfg.task, again.task, "{snapshot}");
            assert_eq!(cfg.methods.len(), again.methods.len());
            for (a, b) in cfg.methods.iter().zip(&again.methods) {
                assert_eq!(
                    (&a.name, &a.algorithm),
                    (&b.name, &b.algorithm),
                    "{snapshot}"
                );
            }
            assert_eq!(snapshot, config::to_toml(&again));
            let json = serde_json::to_value(&cfg).unwrap();
            assert_eq!(json["task"]["name"], cfg.task.name(), "{json}");
        }
    }

    /// The exact lower level is refused for the network tasks (before any training).
    #[test]
    fn exact_map_is_only_for_the_triangle() {
        let path = Path::new("runs/bbo/puddle.toml");
        let text = std::fs::read_to_string(path)
            .unwrap()
            .replace(
                "lower_lr = 1e-2\nprior_weight",
                "lower_level = \"exact_map\"\nprior_weight",
            )
            .replace("lower_steps = 10\n", "");
        let e = config::from_str::<BboEvalConfig>(&text, path, &[])
            .expect_err("exact_map on puddle is an error")
            .to_string();
        says(&e, &["methods[0].lower_level", "triangle"]);
    }

    /// Both layouts build; method names become lower-case `_`-separated path segments.
    #[test]
    fn blueprints_build_and_names_slug() {
        let path = Path::new("runs/bbo/tsitsiklis.toml");
        let cfg: BboEvalConfig = config::load(path, &[]).unwrap().config;
        let _ = blueprint_of(&cfg.methods);
        let _ = blueprint();
        assert_eq!(
            slug("gradient BBO (local steps)"),
            "gradient_bbo_local_steps"
        );
        assert_eq!(slug("TD(0)"), "td_0");
    }
}
