//! Deep-exploration experiments of thesis §3.6.2 / A.3: RP-BBAC against SAC, SAC*, BAC and
//! SAC+ICM on sparse-reward MountainCarContinuous-v0 and the eq. A.30 cart-pole swing-up.
//!
//! One run trains one `algo` over `seeds` (in parallel on `threads`). Each seed:
//! behaviour from uniform random actions for `learning_starts` steps, then from the learner's
//! exploration policy (RP-BBAC: the episode's sampled member), one gradient update per env
//! step (table A.6), an evaluation of the deterministic test-time policy every `eval_every`
//! steps, and every `diagnostics.every` steps the critics' `E_a[Q(s, a)]` over a
//! (position, velocity) grid and the replay buffer's visitation histogram (figures 3.7–3.9).
//!
//! - [`train`]: one seed's loop (act, step, store, update, evaluate, diagnostics, episode
//!   end, checkpoint) and its exact resume;
//! - [`diagnostics`]: the state slice, grid and visitation of the value maps;
//! - [`report`]: `summary.json`, the final table and `embodied bbac-table`.
pub mod diagnostics;
pub mod report;
pub mod train;

use std::path::PathBuf;
use std::sync::Mutex;

use anyhow::Result;
use envs::{Cartpole, CartpoleConfig, Env, Humanoid, HumanoidConfig, MountainCarContinuous};
use indicatif::MultiProgress;
use rerun::blueprint::{Horizontal, Spatial2DView, TimeSeriesView, Vertical};
use serde::{Deserialize, Serialize};

pub use report::{compare, SeedReport, Summary};

use crate::bbac::{AgentConfig, Algo};
use crate::cli::{RunArgs, EXIT_DIVERGED, EXIT_INTERRUPTED};
use crate::config::{Checks, Validate};
use crate::device::Backend;
use crate::progress::stop_requested;
use crate::run::Experiment;
use train::{train_seed, SeedCtx};

/// Which environment.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EnvName {
    /// MountainCarContinuous-v0 (gym's constants).
    MountainCar,
    /// MuJoCo cart-pole swing-up with the eq. A.30 sparse reward.
    Cartpole,
    /// Gym's Humanoid-v3 on MuJoCo, dense or the thesis' sparse variant (`[humanoid]`).
    Humanoid,
}

impl EnvName {
    /// The short name in run folders and plot titles.
    pub fn short(self) -> &'static str {
        match self {
            EnvName::MountainCar => "mountaincar",
            EnvName::Cartpole => "cartpole",
            EnvName::Humanoid => "humanoid",
        }
    }
}

/// Every setting of a run (`runs/bbac/*.toml`).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BbacConfig {
    /// Learner.
    pub algo: Algo,
    /// Environment.
    pub env: EnvName,
    /// Seeds, one independent training each.
    pub seeds: Vec<u64>,
    /// Seeds trained at once (threads). Each update already runs on two threads (critic, actors),
    /// so on 2 cores `threads = 1` leaves one core to each update thread.
    pub threads: usize,
    /// burn backend.
    pub device: Backend,
    /// Cart-pole settings (`env = "cartpole"`).
    #[serde(default)]
    pub cartpole: CartpoleConfig,
    /// Humanoid settings (`env = "humanoid"`; Gym's Humanoid-v3 defaults).
    #[serde(default)]
    pub humanoid: HumanoidConfig,
    /// Training loop.
    pub train: TrainConfig,
    /// Value-map and visitation diagnostics.
    pub diagnostics: DiagnosticsConfig,
    /// Scale the observation dimensions with finite bounds to [-1, 1] before the learner
    /// sees them (MountainCar's velocity spans only ±0.07); every algorithm gets the same.
    pub normalize_obs: bool,
    /// Learner hyperparameters.
    pub agent: AgentConfig,
}

/// The interaction loop.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Environment steps per seed (A.3.1: 1e5 on MountainCar).
    pub total_steps: u64,
    /// Uniform-random steps before learning starts.
    pub learning_starts: u64,
    /// Gradient updates per environment step (table A.6: 1).
    pub updates_per_step: usize,
    /// Replay capacity (table A.6: 1e6).
    pub replay_size: usize,
    /// Evaluate the test-time policy every this many steps.
    pub eval_every: u64,
    /// Episodes per evaluation.
    pub eval_episodes: usize,
    /// Checkpoint at the first episode end after every multiple of this.
    pub checkpoint_every: u64,
    /// Keep checkpoints at multiples of this (the latest is always kept).
    pub keep_every: u64,
}

/// Figures 3.7–3.9.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiagnosticsConfig {
    /// Compute the maps every this many steps (0: never).
    pub every: u64,
    /// Grid cells per axis.
    pub grid: usize,
    /// Policy actions averaged per grid state for `E_a[Q(s, a)]`.
    pub action_samples: usize,
}

impl Validate for BbacConfig {
    fn validate(&self, c: &mut Checks) {
        c.require(
            !self.seeds.is_empty(),
            "seeds",
            format!("{:?}", self.seeds),
            "a non-empty list of seeds",
        );
        c.range("threads", self.threads, 1, 64);
        c.section("train", |c| {
            let t = &self.train;
            c.range("total_steps", t.total_steps, 1, 100_000_000);
            c.range(
                "learning_starts",
                t.learning_starts,
                1,
                t.total_steps.max(1),
            );
            c.range("updates_per_step", t.updates_per_step, 1, 64);
            c.range("replay_size", t.replay_size, 1000, 100_000_000);
            c.at_least_one("eval_every", t.eval_every as usize);
            c.range("eval_episodes", t.eval_episodes, 1, 1000);
            c.at_least_one("checkpoint_every", t.checkpoint_every as usize);
            c.at_least_one("keep_every", t.keep_every as usize);
        });
        c.section("diagnostics", |c| {
            c.range("grid", self.diagnostics.grid, 2, 512);
            c.range("action_samples", self.diagnostics.action_samples, 1, 256);
        });
        c.section("agent", |c| {
            let a = &self.agent;
            c.widths("hidden", &a.hidden);
            c.range("lr", a.lr, 1e-8, 1.0);
            c.range("adam_eps", a.adam_eps, 1e-12, 1.0);
            c.range("gamma", a.gamma, 0.0, 1.0);
            c.range("batch_size", a.batch_size, 1, 1 << 16);
            c.range("tau", a.tau, 0.0, 1.0);
            c.range("init_alpha", a.init_alpha, 1e-8, 1e4);
            c.range("ensemble", a.ensemble, 1, 256);
            c.range("prior_scale", a.prior_scale, 0.0, 1e6);
            c.range("reg_weight", a.reg_weight, 0.0, 1e6);
            if let Some(h) = a.target_entropy {
                c.require(h.is_finite(), "target_entropy", h, "a finite number");
            }
            c.section("icm", |c| {
                c.range("feature_dim", a.icm.feature_dim, 1, 4096);
                c.widths("hidden", &a.icm.hidden);
                c.range("eta", a.icm.eta, 0.0, 1e6);
                c.range("beta", a.icm.beta, 0.0, 1.0);
            });
        });
        if self.env == EnvName::Cartpole {
            c.section("cartpole", |c| {
                c.range(
                    "max_episode_steps",
                    self.cartpole.max_episode_steps,
                    1,
                    1_000_000,
                );
                c.range("frame_skip", self.cartpole.frame_skip, 1, 1000);
            });
        }
        if self.env == EnvName::Humanoid {
            let h = &self.humanoid;
            c.section("humanoid", |c| {
                c.range("max_episode_steps", h.max_episode_steps, 1, 1_000_000);
                c.range("frame_skip", h.frame_skip, 1, 1000);
                for (key, v) in [
                    ("forward_reward_weight", h.forward_reward_weight),
                    ("healthy_reward", h.healthy_reward),
                    ("ctrl_cost_weight", h.ctrl_cost_weight),
                    ("contact_cost_weight", h.contact_cost_weight),
                    ("contact_cost_max", h.contact_cost_max),
                    ("goal_distance", h.goal_distance),
                    ("sparse_bonus", h.sparse_bonus),
                ] {
                    c.range(key, v, 0.0, 1e9);
                }
                c.range("reset_noise_scale", h.reset_noise_scale, 0.0, 1.0);
                let [lo, hi] = h.healthy_z_range;
                c.require(
                    lo.is_finite() && hi.is_finite() && lo < hi,
                    "healthy_z_range",
                    format!("{:?}", h.healthy_z_range),
                    "[low, high] with low < high",
                );
            });
        }
    }
}

impl Experiment for BbacConfig {
    const NAME: &'static str = "bbac";
    const APP_ID: &'static str = "embodied_bbac";
    const DEFAULT_CONFIG: &'static str = "runs/bbac/mountaincar.toml";
    fn device_mut(&mut self) -> Option<&mut Backend> {
        Some(&mut self.device)
    }
    /// Learning curves on top; below, the first seed's value map of every critic side by side
    /// and the replay visitation (figures 3.7–3.9).
    fn blueprint(&self) -> rerun::blueprint::Blueprint {
        let seed = format!("seed_{}", self.seeds.first().copied().unwrap_or(0));
        let members = match self.algo {
            Algo::Rpbbac | Algo::Bac => self.agent.ensemble,
            Algo::Sac | Algo::SacIcm => 2,
            Algo::SacStar => 1,
        };
        let mut maps: Vec<rerun::blueprint::ContainerLike> = (0..members)
            .map(|m| {
                Spatial2DView::new(format!("E_a[Q] critic {m}"))
                    .with_origin(format!("maps/{seed}/q/member{m}"))
                    .into()
            })
            .collect();
        maps.push(
            Spatial2DView::new("replay visitation")
                .with_origin(format!("maps/{seed}/visitation"))
                .into(),
        );
        let series = |title: &str, origin: &str| TimeSeriesView::new(title).with_origin(origin);
        crate::viz::layout(
            Vertical::new([
                Horizontal::new([
                    series("evaluation return", "eval/return").into(),
                    series("episode return", "charts/episodic_return").into(),
                    series("ensemble disagreement", "charts/disagreement").into(),
                    series("critic loss", "losses/critic").into(),
                    series("actor loss", "losses/actor").into(),
                ])
                .into(),
                Horizontal::new(maps).into(),
            ]),
            "global_step",
        )
    }
}

/// The environment of a run, built per seed.
fn make_env(cfg: &BbacConfig) -> Result<Box<dyn Env + Send>> {
    Ok(match cfg.env {
        EnvName::MountainCar => Box::new(MountainCarContinuous::new()),
        EnvName::Cartpole => Box::new(Cartpole::new(cfg.cartpole.clone())?),
        EnvName::Humanoid => Box::new(Humanoid::new(cfg.humanoid.clone())?),
    })
}

/// Runs the experiment; returns the process exit code.
pub fn run(args: &RunArgs) -> Result<i32> {
    let crate::run::Started { cfg, run, viz, .. } =
        crate::run::start(args, &[], |cfg: &mut BbacConfig| {
            Ok((
                format!("{}-{}", cfg.env.short(), cfg.algo.name()),
                cfg.seeds[0],
            ))
        })?;
    let per_seed = run.dir.join("checkpoints").join("per_seed");
    std::fs::create_dir_all(&per_seed)?;
    crate::run::write_atomic(
        &per_seed.join("README"),
        b"checkpoints are per seed: see seed<k>/checkpoints/\n",
    )?;

    let bars = MultiProgress::new();
    let next = Mutex::new(0usize);
    // each seed's outcome, filled by whichever thread trained it
    let results: Mutex<Vec<Option<Result<train::SeedOutcome>>>> =
        Mutex::new((0..cfg.seeds.len()).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..cfg.threads.min(cfg.seeds.len()) {
            scope.spawn(|| loop {
                let k = {
                    let mut n = next.lock().unwrap();
                    let k = *n;
                    *n += 1;
                    k
                };
                if k >= cfg.seeds.len() || stop_requested() {
                    break;
                }
                let ctx = SeedCtx {
                    cfg: &cfg,
                    dir: run.dir.join(format!("seed{}", cfg.seeds[k])),
                    viz: &viz,
                    stop_after: args.stop_after,
                    resume: args.resume,
                };
                let r = train_seed(&ctx, k, &bars);
                results.lock().unwrap()[k] = Some(r);
            });
        }
    });
    let mut reports = Vec::new();
    let mut all_maps = Vec::new();
    for (k, r) in results.into_inner().unwrap().into_iter().enumerate() {
        match r {
            Some(Ok((rep, maps))) => {
                reports.push(rep);
                all_maps.push(maps);
            }
            Some(Err(e)) => return Err(e.context(format!("seed {}", cfg.seeds[k]))),
            None => {}
        }
    }
    let rrd = viz.finish()?;
    println!("recording: {}", rrd.display());
    if reports.len() < cfg.seeds.len() || reports.iter().any(|r| r.interrupted) {
        println!(
            "interrupted: resume with --resume --out {}",
            run.dir.display()
        );
        return Ok(EXIT_INTERRUPTED);
    }
    let finals: Vec<f64> = reports.iter().map(|r| r.final_return).collect();
    let (mean, std) = crate::plot::mean_std(&finals);
    let summary = Summary {
        algo: cfg.algo,
        env: cfg.env,
        solved_seeds: reports.iter().filter(|r| r.solved).count(),
        solved_rule: report::SOLVED_RULE.to_string(),
        final_success_rate_mean: crate::plot::mean_std(
            &reports
                .iter()
                .map(|r| r.final_success_rate)
                .collect::<Vec<_>>(),
        )
        .0,
        n_seeds: reports.len(),
        final_return_mean: mean,
        final_return_std: std,
        env_steps: cfg.train.total_steps,
        seeds: reports.clone(),
        wall_time_s: run.wall_time(),
        train_time_s: reports.iter().map(|r| r.train_time_s).fold(0.0, f64::max),
    };
    run.write_summary(&summary)?;
    let seed_dirs: Vec<PathBuf> = cfg
        .seeds
        .iter()
        .map(|s| run.dir.join(format!("seed{s}")))
        .collect();
    report::learning_curves(
        &[(cfg.algo.name().to_string(), seed_dirs)],
        &run.path("learning_curve.png"),
        &cfg,
    )?;
    let slice = diagnostics::state_slice(cfg.env);
    for (k, maps) in all_maps.iter().enumerate() {
        if !maps.is_empty() {
            crate::plot::map_panels(
                &run.path(&format!("value_maps_seed{}.png", cfg.seeds[k])),
                maps,
                cfg.diagnostics.grid,
                slice.axes,
            )?;
        }
    }
    println!("{}", report::table(&[report::summary_row(&summary)]));
    if let Some(r) = reports.iter().find(|r| r.diverged_at_step.is_some()) {
        eprintln!(
            "seed {} diverged at step {} (non-finite loss); stopped that seed cleanly",
            r.seed,
            r.diverged_at_step.unwrap()
        );
        return Ok(EXIT_DIVERGED);
    }
    Ok(0)
}
