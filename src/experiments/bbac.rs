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
//! Resume is exact: the RNG of step t is seeded by (seed, t), episode e resets the env with
//! seed (seed, e), and checkpoints are taken at episode ends and hold every network, optimizer
//! and the replay buffer.
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use anyhow::{bail, Context, Result};
use envs::{Cartpole, CartpoleConfig, Env, MountainCarContinuous};
use indicatif::MultiProgress;
use rand::{rngs::StdRng, Rng, SeedableRng};
use rerun::blueprint::{Horizontal, Spatial2DView, TimeSeriesView, Vertical};
use serde::{Deserialize, Serialize};

use crate::bbac::{self, AgentConfig, Algo, Learner, ReplayBuffer};
use crate::cli::{RunArgs, EXIT_DIVERGED, EXIT_INTERRUPTED};
use crate::config::{self, Checks, Validate};
use crate::device::Backend;
use crate::progress::{bar, install_stop_handler, stop_requested};
use crate::run::{latest_checkpoint, save_checkpoint, Metrics, MetricsTable, Run};
use crate::viz::Viz;

/// Experiment name: `runs/out/bbac/`.
pub const EXPERIMENT: &str = "bbac";
/// rerun application id (`rerun_blueprints/bbac.rbl`).
pub const APP_ID: &str = "embodied_bbac";
/// The default config.
pub const DEFAULT_CONFIG: &str = "runs/bbac/mountaincar.toml";

/// Which environment.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EnvName {
    /// MountainCarContinuous-v0 (gym's constants).
    MountainCar,
    /// MuJoCo cart-pole swing-up with the eq. A.30 sparse reward.
    Cartpole,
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
    }
}

/// The default layout (`rerun_blueprints/bbac.rbl`), for L = 8 critics.
pub fn blueprint() -> rerun::blueprint::Blueprint {
    blueprint_for(8)
}

/// Learning curves on top; below, seed 0's `members` value maps side by side and the replay
/// visitation (figures 3.7–3.9), all on the `env_step` timeline.
pub fn blueprint_for(members: usize) -> rerun::blueprint::Blueprint {
    let mut maps: Vec<rerun::blueprint::ContainerLike> = (0..members)
        .map(|m| {
            Spatial2DView::new(&format!("E_a[Q] critic {m}"))
                .with_origin(format!("maps/seed0/q/member{m}"))
                .into()
        })
        .collect();
    maps.push(
        Spatial2DView::new("replay visitation")
            .with_origin("maps/seed0/visitation")
            .into(),
    );
    rerun::blueprint::Blueprint::new(Vertical::new([
        Horizontal::new([
            TimeSeriesView::new("evaluation return")
                .with_origin("curves/eval_return")
                .into(),
            TimeSeriesView::new("episode return")
                .with_origin("curves/episode_return")
                .into(),
            TimeSeriesView::new("ensemble disagreement")
                .with_origin("curves/disagreement")
                .into(),
            TimeSeriesView::new("losses")
                .with_origin("curves/losses")
                .into(),
        ])
        .into(),
        Horizontal::new(maps).into(),
    ]))
}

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
    #[serde(deserialize_with = "bbac::nan_from_null")]
    pub final_return: f64,
    /// Training episodes.
    pub episodes: u64,
    /// First update with a non-finite loss (the seed stopped there).
    pub diverged_at_step: Option<u64>,
    /// Stopped by SIGINT or `--stop-after`.
    #[serde(skip)]
    pub interrupted: bool,
}

/// The environment of a run, built per seed.
fn make_env(cfg: &BbacConfig) -> Result<Box<dyn Env + Send>> {
    Ok(match cfg.env {
        EnvName::MountainCar => Box::new(MountainCarContinuous::new()),
        EnvName::Cartpole => Box::new(Cartpole::new(cfg.cartpole.clone())?),
    })
}

/// The 2-D slice of the state space the maps show: axis names, ranges, the observation of a
/// grid point, and the grid coordinates of an observation.
struct StateSlice {
    axes: [&'static str; 2],
    range: [(f32, f32); 2],
    obs: fn(f32, f32) -> Vec<f32>,
    coords: fn(&[f32]) -> (f32, f32),
}

fn state_slice(env: EnvName) -> StateSlice {
    match env {
        EnvName::MountainCar => StateSlice {
            axes: ["position", "velocity"],
            range: [(-1.2, 0.6), (-0.07, 0.07)],
            obs: |x, v| vec![x, v],
            coords: |o| (o[0], o[1]),
        },
        // pole angle (0 = upright) and angular velocity, cart centred and still
        EnvName::Cartpole => StateSlice {
            axes: ["pole angle", "angular velocity"],
            range: [(-std::f32::consts::PI, std::f32::consts::PI), (-10.0, 10.0)],
            obs: |th, w| vec![0.0, th.cos(), th.sin(), 0.0, w],
            coords: |o| (o[2].atan2(o[1]), o[4]),
        },
    }
}

impl StateSlice {
    /// Grid states, row-major with row 0 at the top (highest velocity), `n × n`.
    fn grid(&self, n: usize) -> Vec<f32> {
        let mut out = Vec::new();
        for r in 0..n {
            for c in 0..n {
                let x = self.range[0].0
                    + (self.range[0].1 - self.range[0].0) * (c as f32 + 0.5) / n as f32;
                let y = self.range[1].1
                    - (self.range[1].1 - self.range[1].0) * (r as f32 + 0.5) / n as f32;
                out.extend((self.obs)(x, y));
            }
        }
        out
    }

    /// log(1 + count) of replay states per grid cell, same layout as [`StateSlice::grid`].
    fn visitation(&self, replay: &ReplayBuffer, scale: &ObsScale, n: usize) -> Vec<f32> {
        let mut h = vec![0f32; n * n];
        for i in 0..replay.len() {
            let (x, y) = (self.coords)(&scale.invert(replay.state(i)));
            let c =
                ((x - self.range[0].0) / (self.range[0].1 - self.range[0].0) * n as f32).floor();
            let r =
                ((self.range[1].1 - y) / (self.range[1].1 - self.range[1].0) * n as f32).floor();
            if (0.0..n as f32).contains(&c) && (0.0..n as f32).contains(&r) {
                h[r as usize * n + c as usize] += 1.0;
            }
        }
        h.iter().map(|v| v.ln_1p()).collect()
    }
}

/// Affine map of the finite-bounded observation dimensions onto [-1, 1] (identity elsewhere).
#[derive(Clone, Debug)]
struct ObsScale {
    centre: Vec<f32>,
    half: Vec<f32>,
}

impl ObsScale {
    fn new(space: &envs::Space, enabled: bool) -> Self {
        let n = space.dim();
        let (mut centre, mut half) = (vec![0.0; n], vec![1.0; n]);
        if let (true, envs::Space::Box(b)) = (enabled, space) {
            for i in 0..n {
                if b.low[i].is_finite() && b.high[i].is_finite() && b.high[i] > b.low[i] {
                    centre[i] = 0.5 * (b.low[i] + b.high[i]);
                    half[i] = 0.5 * (b.high[i] - b.low[i]);
                }
            }
        }
        Self { centre, half }
    }
    fn apply(&self, obs: &[f32]) -> Vec<f32> {
        obs.iter()
            .zip(self.centre.iter().zip(&self.half))
            .map(|(o, (c, h))| (o - c) / h)
            .collect()
    }
    fn invert(&self, obs: &[f32]) -> Vec<f32> {
        obs.iter()
            .zip(self.centre.iter().zip(&self.half))
            .map(|(o, (c, h))| o * h + c)
            .collect()
    }
}

/// The sparse reward was paid on this step (reward net of its control cost).
fn reached_sparse(step: &envs::Step) -> bool {
    let ctrl: f64 = step
        .info
        .iter()
        .filter(|(k, _)| *k == "ctrl_cost")
        .map(|(_, v)| v)
        .sum();
    step.reward - ctrl > 0.5
}

fn step_rng(seed: u64, step: u64) -> StdRng {
    StdRng::seed_from_u64(
        seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ step.wrapping_mul(0xD1B5_4A32_D192_ED03),
    )
}

/// Mean return of `episodes` deterministic episodes of the test-time policy, and whether any
/// reached the sparse reward.
fn evaluate(
    env: &mut dyn Env,
    learner: &dyn Learner,
    scale: &ObsScale,
    seed: u64,
    episodes: usize,
) -> Result<(f64, bool)> {
    let (mut total, mut reached) = (0.0, false);
    for e in 0..episodes {
        let mut obs = env.reset(Some(seed ^ 0xE7A1 ^ ((e as u64) << 32)))?;
        loop {
            let a = learner.act_greedy(&scale.apply(&obs));
            let s = env.step(&a)?;
            total += s.reward;
            reached |= reached_sparse(&s);
            obs = s.obs;
            if s.terminated || s.truncated {
                break;
            }
        }
    }
    Ok((total / episodes as f64, reached))
}

/// Value maps of seed `k` at one diagnostics step, kept for the end-of-run PNG.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct MapSnapshot {
    /// Environment step.
    pub step: u64,
    /// Per member, `grid × grid` row-major.
    pub q: Vec<Vec<f32>>,
    /// log(1 + visits), same layout.
    pub visitation: Vec<f32>,
}

static INIT: Mutex<()> = Mutex::new(());

struct SeedCtx<'a> {
    cfg: &'a BbacConfig,
    dir: PathBuf,
    viz: &'a Viz,
    stop_after: Option<u64>,
    resume: bool,
    started: std::time::Instant,
}

fn train_seed(
    ctx: &SeedCtx,
    k: usize,
    bars: &MultiProgress,
) -> Result<(SeedReport, Vec<MapSnapshot>)> {
    let cfg = ctx.cfg;
    let seed = cfg.seeds[k];
    let t = &cfg.train;
    let mut env = make_env(cfg)?;
    let mut eval_env = make_env(cfg)?;
    let obs_dim = env.observation_space().dim();
    let act_dim = env.action_space().dim();
    let device = cfg.device.autodiff();
    let mut learner = {
        // burn's initialiser RNG is per backend: seed and draw under one lock so parallel seeds
        // get the same networks whatever the thread schedule
        let _g = INIT.lock().unwrap_or_else(|e| e.into_inner());
        device.seed(seed);
        bbac::build(cfg.algo, &cfg.agent, obs_dim, act_dim, &device)
    };
    std::fs::create_dir_all(&ctx.dir)?;
    let mut replay = ReplayBuffer::new(t.replay_size, obs_dim, act_dim);
    let mut report = SeedReport {
        seed,
        final_return: f64::NAN,
        ..Default::default()
    };
    let mut maps: Vec<MapSnapshot> = Vec::new();
    let mut last = bbac::UpdateStats {
        critic_loss: f64::NAN,
        actor_loss: f64::NAN,
        alpha: f64::NAN,
        q_mean: f64::NAN,
        intrinsic: f64::NAN,
    };
    let (mut last_ep_return, mut last_disagreement) = (f64::NAN, f64::NAN);
    let mut start = 0u64;
    if ctx.resume {
        if let Some(ck) = latest_checkpoint(&ctx.dir)? {
            learner.load(&ck)?;
            replay = ReplayBuffer::load(&ck.join("replay.bin"), obs_dim, act_dim)?;
            let state: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(ck.join("state.json"))?)?;
            report =
                serde_json::from_value(state["report"].clone()).context("state.json: `report`")?;
            maps = serde_json::from_value(state["maps"].clone()).context("state.json: `maps`")?;
            last = serde_json::from_value(state["last"].clone()).context("state.json: `last`")?;
            last_ep_return = state["last_episode_return"].as_f64().unwrap_or(f64::NAN);
            last_disagreement = state["last_disagreement"].as_f64().unwrap_or(f64::NAN);
            println!(
                "seed {seed}: resuming from {} (step {})",
                ck.display(),
                report.env_steps
            );
            start = report.env_steps;
        }
    }
    let mut metrics = Metrics::open(&ctx.dir, ctx.resume.then_some(start))?;
    let slice = state_slice(cfg.env);
    let scale = ObsScale::new(env.observation_space(), cfg.normalize_obs);
    let grid_states: Vec<f32> = slice
        .grid(cfg.diagnostics.grid)
        .chunks(obs_dim)
        .flat_map(|o| scale.apply(o))
        .collect();
    let n_grid = cfg.diagnostics.grid * cfg.diagnostics.grid;
    let tag = format!("seed{k}");

    let pb = bars.add(bar(t.total_steps, &format!("{} s{seed}", cfg.algo.name())));
    pb.set_position(start);
    let mut rng0 = step_rng(seed, u64::MAX - report.episodes);
    let mut member = learner.begin_episode(&mut rng0);
    let mut obs = scale.apply(&env.reset(Some(seed ^ (report.episodes << 20)))?);
    let (mut ep_return, mut ep_states, mut ep_actions) =
        (0.0, Vec::<f32>::new(), Vec::<f32>::new());
    let mut checkpoint_due = false;
    for step in start + 1..=t.total_steps {
        let mut rng = step_rng(seed, step);
        let action: Vec<f32> = if step <= t.learning_starts {
            (0..act_dim)
                .map(|_| rng.random_range(-1.0f32..1.0))
                .collect()
        } else {
            learner.explore(&obs, &mut rng)
        };
        let s = env.step(&action)?;
        ep_return += s.reward;
        ep_states.extend_from_slice(&obs);
        ep_actions.extend_from_slice(&action);
        let next = scale.apply(&s.obs);
        replay.push(&obs, &action, s.reward, &next, s.terminated);
        obs = next;
        report.env_steps = step;
        if step > t.learning_starts {
            for _ in 0..t.updates_per_step {
                let batch = replay.sample(cfg.agent.batch_size, &mut rng, &device);
                last = learner.update(&batch, &mut rng);
                if !(last.critic_loss.is_finite() && last.actor_loss.is_finite()) {
                    report.diverged_at_step = Some(step);
                    break;
                }
            }
            if report.diverged_at_step.is_some() {
                break;
            }
        }
        pb.inc(1);
        if step % t.checkpoint_every == 0 {
            checkpoint_due = true;
        }
        if step % t.eval_every == 0 || step == t.total_steps {
            let (ret, reached) = evaluate(
                eval_env.as_mut(),
                learner.as_ref(),
                &scale,
                seed ^ step,
                t.eval_episodes,
            )?;
            report.final_return = ret;
            if reached {
                report.solved = true;
                report.first_solved_step.get_or_insert(step);
            }
            metrics.row(
                step,
                ctx.started.elapsed().as_secs_f64(),
                &[
                    ("eval/return", ret),
                    ("eval/solved", reached as u8 as f64),
                    ("train/episode_return", last_ep_return),
                    ("train/disagreement", last_disagreement),
                    ("loss/critic", last.critic_loss),
                    ("loss/actor", last.actor_loss),
                    ("train/alpha", last.alpha),
                    ("train/q_mean", last.q_mean),
                    ("train/intrinsic", last.intrinsic),
                ],
            )?;
            ctx.viz.set_step("env_step", step as i64);
            ctx.viz.scalar(&format!("curves/eval_return/{tag}"), ret)?;
            ctx.viz.scalars(
                &format!("curves/losses/{tag}"),
                &[("critic", last.critic_loss), ("actor", last.actor_loss)],
            )?;
            pb.set_message(format!(
                "eval {ret:.1}{} ep {last_ep_return:.1}",
                if report.solved { " solved" } else { "" }
            ));
        }
        if cfg.diagnostics.every > 0 && step % cfg.diagnostics.every == 0 {
            let mut mrng = step_rng(seed ^ 0xD1A6, step);
            let q = learner.value_maps(
                &grid_states,
                n_grid,
                cfg.diagnostics.action_samples,
                &mut mrng,
            );
            let visitation = slice.visitation(&replay, &scale, cfg.diagnostics.grid);
            ctx.viz.set_step("env_step", step as i64);
            let g = cfg.diagnostics.grid;
            for (m, map) in q.iter().enumerate() {
                ctx.viz
                    .heatmap(&format!("maps/{tag}/q/member{m}"), map, g, g)?;
            }
            ctx.viz
                .heatmap(&format!("maps/{tag}/visitation"), &visitation, g, g)?;
            maps.push(MapSnapshot {
                step,
                q,
                visitation,
            });
        }
        if s.terminated || s.truncated {
            // ensemble disagreement: std over critics of Q at the episode's (s, a), averaged
            let n = ep_actions.len() / act_dim;
            let qs = learner.q_values(&ep_states, &ep_actions, n);
            last_disagreement = disagreement(&qs);
            last_ep_return = ep_return;
            report.episodes += 1;
            ctx.viz.set_step("env_step", step as i64);
            ctx.viz
                .scalar(&format!("curves/episode_return/{tag}"), ep_return)?;
            ctx.viz
                .scalar(&format!("curves/disagreement/{tag}"), last_disagreement)?;
            if let Some(m) = member {
                ctx.viz.scalar(&format!("curves/member/{tag}"), m as f64)?;
            }
            if checkpoint_due || step == t.total_steps {
                metrics.flush()?;
                let state = serde_json::json!({
                    "report": report, "maps": maps, "last": last,
                    "last_episode_return": last_ep_return, "last_disagreement": last_disagreement,
                });
                save_checkpoint(&ctx.dir, step, t.keep_every, |d| {
                    learner.save(d)?;
                    replay.save(&d.join("replay.bin"))?;
                    std::fs::write(d.join("state.json"), state.to_string())?;
                    Ok(())
                })?;
                mark_run_checkpoint(
                    ctx.dir
                        .parent()
                        .expect("seed folders live in the run folder"),
                )?;
                checkpoint_due = false;
            }
            let mut erng = step_rng(seed, u64::MAX - report.episodes);
            member = learner.begin_episode(&mut erng);
            obs = scale.apply(&env.reset(Some(seed ^ (report.episodes << 20)))?);
            ep_return = 0.0;
            ep_states.clear();
            ep_actions.clear();
        }
        if stop_requested() || ctx.stop_after == Some(step) {
            report.interrupted = true;
            break;
        }
    }
    pb.finish();
    metrics.flush()?;
    Ok((report, maps))
}

/// Seeds checkpoint into `seed<k>/checkpoints/`; the run folder's `checkpoints/latest` names
/// `per_seed/`, so `--resume` finds the run and a fresh run refuses to overwrite it.
fn mark_run_checkpoint(run_dir: &Path) -> Result<()> {
    static MARK: Mutex<()> = Mutex::new(());
    let _g = MARK.lock().unwrap_or_else(|e| e.into_inner());
    crate::run::write_atomic(&run_dir.join("checkpoints").join("latest"), b"per_seed")
}

/// Population std over critics, averaged over the pairs.
fn disagreement(qs: &[Vec<f32>]) -> f64 {
    let (l, n) = (qs.len(), qs.first().map_or(0, Vec::len));
    if l < 2 || n == 0 {
        return 0.0;
    }
    let total: f64 = (0..n)
        .map(|i| crate::plot::mean_std(&qs.iter().map(|q| q[i] as f64).collect::<Vec<_>>()).1)
        .sum();
    total / n as f64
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
    #[serde(deserialize_with = "bbac::nan_from_null")]
    pub final_return_mean: f64,
    /// Population std of the same.
    #[serde(deserialize_with = "bbac::nan_from_null")]
    pub final_return_std: f64,
    /// Environment steps per seed.
    pub env_steps: u64,
    /// Per seed.
    pub seeds: Vec<SeedReport>,
    /// Wall time of the run (this invocation), seconds.
    pub wall_time_s: f64,
}

/// Runs the experiment; returns the process exit code.
pub fn run(args: &RunArgs) -> Result<i32> {
    let path = args.config_path(DEFAULT_CONFIG);
    let mut cfg: BbacConfig = config::load(&path, &args.set)?.config;
    if let Some(d) = args.device {
        cfg.device = d;
    }
    install_stop_handler();
    let run = if args.resume {
        let run = Run::open_for_resume(EXPERIMENT, args.out.as_deref())?;
        let text = std::fs::read_to_string(run.path("config.toml"))
            .with_context(|| format!("cannot read {}", run.path("config.toml").display()))?;
        cfg = config::from_str(&text, &run.path("config.toml"), &[])?.config;
        run
    } else {
        let env_name = match cfg.env {
            EnvName::MountainCar => "mountaincar",
            EnvName::Cartpole => "cartpole",
        };
        let run = Run::create(
            EXPERIMENT,
            &format!("{env_name}-{}", cfg.algo.name()),
            cfg.seeds[0],
            args.out.as_deref(),
        )?;
        run.write_config(&config::to_toml(&cfg))?;
        run
    };
    println!("run folder: {}", run.dir.display());
    let per_seed = run.dir.join("checkpoints").join("per_seed");
    std::fs::create_dir_all(&per_seed)?;
    crate::run::write_atomic(
        &per_seed.join("README"),
        b"checkpoints are per seed: see seed<k>/checkpoints/\n",
    )?;
    let rrd = if args.resume {
        run.path(&format!("recording.resume-{}.rrd", std::process::id()))
    } else {
        run.path("recording.rrd")
    };
    let viz = Viz::create(APP_ID, &run.name, &rrd, &args.live())?;
    let members = match cfg.algo {
        Algo::Rpbbac | Algo::Bac => cfg.agent.ensemble,
        Algo::Sac | Algo::SacIcm => 2,
        Algo::SacStar => 1,
    };
    viz.blueprint(&blueprint_for(members))?;

    let bars = MultiProgress::new();
    let next = Mutex::new(0usize);
    let results: Mutex<Vec<Option<Result<(SeedReport, Vec<MapSnapshot>)>>>> =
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
                    started: std::time::Instant::now(),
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
        n_seeds: reports.len(),
        final_return_mean: mean,
        final_return_std: std,
        env_steps: cfg.train.total_steps,
        seeds: reports.clone(),
        wall_time_s: run.wall_time(),
    };
    run.write_summary(&summary)?;
    let seed_dirs: Vec<PathBuf> = cfg
        .seeds
        .iter()
        .map(|s| run.dir.join(format!("seed{s}")))
        .collect();
    learning_curves(
        &[(cfg.algo.name().to_string(), seed_dirs)],
        &run.path("learning_curve.png"),
        &cfg,
    )?;
    let slice = state_slice(cfg.env);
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
    println!("{}", table(&[summary_row(&summary)]));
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

fn summary_row(s: &Summary) -> String {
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

fn table(rows: &[String]) -> String {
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
