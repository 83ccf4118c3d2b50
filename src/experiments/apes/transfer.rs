//! `apes transfer CONFIG --set variant=NAME --set prior=PATH`: stage 2 for every seed, read
//! top to bottom: collect an episode with the current policy (storing `log b(a|x)` for
//! Retrace), update `updates_per_episode` times on batches of whole episodes, evaluate,
//! checkpoint; at the end the final policy's mean return over `final_eval_episodes`.
//!
//! Resume is exact: episode e and its updates draw from `episode_rng(seed, e)`; checkpoints
//! hold the trained modules, both critics and targets, both Adams, the episodes and the loop
//! state.
use std::path::Path;

use anyhow::{bail, Context, Result};
use burn::module::Module;
use serde::{Deserialize, Serialize};

use super::bc::validate_model;
use super::{
    act, checked_env, each_seed, episode_rng, expert_return, mean_return, run_episode, Ended,
    APP_ID,
};
use crate::apes::episodes::{EpisodeBatch, EpisodeBuffer};
use crate::apes::export::import;
use crate::apes::model::ModelConfig;
use crate::apes::transfer::{RlHyper, RlStats, Roles, TransferLearner};
use crate::apes::{action_box, EnvConfig};
use crate::cli::RunArgs;
use crate::config::{Checks, ConfigError, Validate};
use crate::device::Backend;
use crate::progress::{bar, stop_requested};
use crate::run::{
    latest_checkpoint, load_parts, read_state, save_checkpoint, save_parts, write_state,
    Experiment, Metrics, Started,
};
use crate::viz::Viz;

/// Every setting of a transfer run (`runs/apes/corridor_sparse2.toml`, `corridor_semisparse4.toml`).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransferConfig {
    /// RL seeds (7 by default).
    pub seeds: Vec<u64>,
    /// burn backend.
    pub device: Backend,
    /// The transfer task.
    pub env: EnvConfig,
    /// The method of table B.2: a prior name (`apes`, `s`, `h<n>`, `h<n>_kl_a`, `h<n>_flat`),
    /// `no_prior`, `sac_hier_rec` or `sac_rec`.
    pub variant: String,
    /// The exported prior (a folder `apes bc` wrote); `""` for the from-scratch variants.
    pub prior: String,
    /// Start πH from BC's instead of a fresh one (figure 4.3's option; table B.2: fresh).
    pub init_high_from_bc: bool,
    /// Sizes and inputs of the fresh modules (πH and the critic read `inputs.high`; πL and
    /// the prior's own selections come from the prior's manifest).
    pub model: ModelConfig,
    /// Table B.4.
    pub rl: RlHyper,
    /// Budget, replay, evaluation, checkpoints (not in the thesis: see the config).
    pub schedule: TransferSchedule,
}

/// What the thesis leaves open about the RL loop.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransferSchedule {
    /// Environment steps per seed (1.5e5 with priors, 1e6 without).
    pub env_steps: u64,
    /// Gradient updates per collected episode.
    pub updates_per_episode: usize,
    /// Episodes collected before the first update.
    pub warmup_episodes: usize,
    /// Episodes kept.
    pub replay_episodes: usize,
    /// Evaluate every this many episodes.
    pub eval_every: usize,
    /// Episodes per intermediate evaluation.
    pub eval_episodes: usize,
    /// Episodes of the final evaluation (100).
    pub final_eval_episodes: usize,
    /// Evaluate the most likely latent and the mean action (`true`) or sample.
    pub eval_greedy: bool,
    /// A checkpoint every this many episodes.
    pub checkpoint_every: usize,
}

impl Validate for TransferConfig {
    fn validate(&self, c: &mut Checks) {
        c.require(
            !self.seeds.is_empty(),
            "seeds",
            "[]",
            "a non-empty list of seeds",
        );
        if let Some(p) = self.env.problem() {
            c.require(false, "env", "(table)", &p);
        }
        if let Err(e) = Roles::of(&self.variant) {
            c.require(false, "variant", &self.variant, &e);
        }
        validate_model(&self.model, c);
        c.section("rl", |c| {
            let h = &self.rl;
            c.range("q_lr", h.q_lr, 1e-12, 1.0);
            c.range("pi_lr", h.pi_lr, 1e-12, 1.0);
            c.non_negative("beta0", h.beta0);
            c.non_negative("beta_u", h.beta_u);
            c.range("polyak", h.polyak, 0.0, 1.0);
            c.range("retrace_lambda", h.retrace_lambda, 0.0, 1.0);
            c.range("gamma", h.gamma, 0.0, 1.0);
            c.range("batch_episodes", h.batch_episodes, 1, 1 << 16);
            c.range("adam_eps", h.adam_eps as f64, 1e-12, 1.0);
        });
        c.section("schedule", |c| {
            let s = &self.schedule;
            c.range("env_steps", s.env_steps, 1, 10_000_000_000);
            c.range("updates_per_episode", s.updates_per_episode, 0, 10_000);
            c.range("warmup_episodes", s.warmup_episodes, 1, 100_000_000);
            c.range("replay_episodes", s.replay_episodes, 1, 100_000_000);
            c.at_least_one("eval_every", s.eval_every);
            c.at_least_one("eval_episodes", s.eval_episodes);
            c.at_least_one("final_eval_episodes", s.final_eval_episodes);
            c.at_least_one("checkpoint_every", s.checkpoint_every);
        });
    }
}

impl Experiment for TransferConfig {
    const NAME: &'static str = "apes_transfer";
    const APP_ID: &'static str = APP_ID;
    const DEFAULT_CONFIG: &'static str = "runs/apes/corridor_sparse2.toml";
    fn device_mut(&mut self) -> Option<&mut Backend> {
        Some(&mut self.device)
    }
    fn blueprint(&self) -> rerun::blueprint::Blueprint {
        let kl = Roles::of(&self.variant).map_or(true, Roles::kl_to_prior);
        super::transfer_blueprint(kl)
    }
}

/// A seed's loop state at a checkpoint.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct TransferState {
    /// Episodes collected.
    pub episode: u64,
    /// Environment steps taken.
    pub env_steps: u64,
    /// Updates done.
    pub updates: u64,
    /// The last update's statistics.
    pub last: RlStats,
    /// The last evaluation's mean return.
    pub last_eval: f64,
}

/// `summary.json` of `apes transfer` (keys are an interface: see the README).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TransferSummary {
    /// `apes_transfer`.
    pub experiment: String,
    /// The variant.
    pub variant: String,
    /// The env id.
    pub env: String,
    /// The prior folder (`""` without).
    pub prior: String,
    /// Mean over seeds of the final policy's mean return.
    pub return_mean: f64,
    /// Its standard deviation over seeds.
    pub return_std: f64,
    /// Seeds.
    pub n_seeds: usize,
    /// Each seed's final return.
    pub returns: Vec<f64>,
    /// Environment steps per seed.
    pub env_steps: u64,
    /// Gradient updates per seed.
    pub updates: u64,
    /// The expert's mean return on the task.
    pub expert_return: f64,
    /// The most a policy can earn.
    pub max_return: f64,
    /// Seconds of wall time of this invocation (after `--resume`, since the resume).
    pub wall_time_s: f64,
}

/// `apes transfer`.
pub fn run(args: &RunArgs) -> Result<i32> {
    let Started {
        cfg,
        run,
        viz,
        resume_from,
    } = crate::run::start::<TransferConfig>(args, &[], |cfg| {
        let env = checked_env(
            &cfg.env,
            &cfg.model.inputs,
            &args.config_path(TransferConfig::DEFAULT_CONFIG),
        )?;
        Ok((format!("{}_{}", env.id(), cfg.variant), cfg.seeds[0]))
    })?;
    let roles = Roles::of(&cfg.variant).map_err(anyhow::Error::msg)?;
    if roles.needs_prior() && cfg.prior.is_empty() {
        bail!(ConfigError::Field {
            path: run.path("config.toml"),
            key: "prior".into(),
            message: format!(
                "variant `{}` transfers a prior: give --set prior=PATH, a folder written by `apes bc` (e.g. runs/out/apes_bc/<run>/priors/{})",
                cfg.variant,
                if roles == Roles::NoPrior { "h1" } else { &cfg.variant }
            ),
        });
    }
    let resume = resume_from.is_some();
    let done = match each_seed(&run, &cfg.seeds, "transfer", |seed, dir| {
        train_seed(&cfg, roles, dir, seed, resume, args.stop_after, &viz)
    })? {
        Ok(d) => d,
        Err(code) => {
            viz.finish()?;
            return Ok(code);
        }
    };
    let returns: Vec<f64> = done.iter().map(|d| d.0).collect();
    let (steps, updates) = done.last().map(|d| (d.1, d.2)).unwrap_or_default();
    let mut env = cfg.env.make().map_err(anyhow::Error::msg)?;
    let expert_return = expert_return(env.as_mut(), cfg.schedule.final_eval_episodes)?;
    let (return_mean, return_std) = crate::plot::mean_std(&returns);
    let summary = TransferSummary {
        experiment: TransferConfig::NAME.into(),
        variant: cfg.variant.clone(),
        env: env.id().to_string(),
        prior: cfg.prior.clone(),
        return_mean,
        return_std,
        n_seeds: returns.len(),
        returns,
        env_steps: steps,
        updates,
        expert_return,
        max_return: env.max_return(),
        wall_time_s: run.wall_time(),
    };
    run.write_summary(&summary)?;
    super::plot_seeds(&run, &cfg.seeds);
    println!(
        "{}: return {return_mean:.2} ± {return_std:.2} over {} seeds (expert {expert_return:.2})",
        cfg.variant, summary.n_seeds
    );
    viz.finish()?;
    Ok(0)
}

/// The learner of a variant: fresh modules, and the frozen ones from the prior's folder.
pub fn build_learner(
    cfg: &TransferConfig,
    roles: Roles,
    env: &dyn envs::Env,
    device: &burn::prelude::Device,
) -> Result<TransferLearner> {
    let obs_dim = env.observation_space().dim();
    let bx = action_box(env).map_err(anyhow::Error::msg)?;
    let high = cfg.model.inputs.high.clone();
    let plain = device.clone().inner();
    // the Polyak rate's env steps per update (table B.4's τ is per env step)
    let steps_per_update =
        env.max_episode_steps() as f64 / cfg.schedule.updates_per_episode.max(1) as f64;
    if !roles.needs_prior() {
        let specs = [
            high,
            cfg.model.inputs.low.clone(),
            cfg.model.inputs.prior.clone(),
        ];
        return Ok(TransferLearner::new(
            roles,
            &cfg.model,
            specs,
            cfg.rl.clone(),
            bx,
            None,
            None,
            steps_per_update,
            device,
        ));
    }
    let imported = import(Path::new(&cfg.prior), env.id(), obs_dim, &bx, &plain)
        .with_context(|| format!("--set prior={}", cfg.prior))?;
    let m = &imported.manifest;
    if roles != Roles::NoPrior && m.name != cfg.variant {
        bail!(ConfigError::Field {
            path: Path::new(&cfg.prior).join("manifest.toml"),
            key: "name".into(),
            message: format!(
                "`{}`: variant `{}` transfers a prior named `{}`; pass that prior's folder, or --set variant={}",
                m.name, cfg.variant, cfg.variant, m.name
            ),
        });
    }
    if roles == Roles::NoPrior && m.model.latents != cfg.model.latents {
        bail!(
            "prior {}: {} latents, model.latents = {}",
            cfg.prior,
            m.model.latents,
            cfg.model.latents
        );
    }
    let mut model = cfg.model.clone();
    model.latents = m.model.latents;
    let specs = [
        high,
        m.model.inputs.low.clone(),
        m.model.inputs.prior.clone(),
    ];
    let (frozen_low, prior) = match roles {
        Roles::LatentPrior => (Some(imported.low), Some(imported.prior)),
        Roles::NoPrior => (Some(imported.low), None),
        _ => (None, Some(imported.prior)),
    };
    let mut learner = TransferLearner::new(
        roles,
        &model,
        specs,
        cfg.rl.clone(),
        bx,
        frozen_low,
        prior,
        steps_per_update,
        device,
    );
    if cfg.init_high_from_bc {
        if m.model.inputs.high != cfg.model.inputs.high {
            bail!(
                "init_high_from_bc: prior {}'s πH reads another input than model.inputs.high",
                cfg.prior
            );
        }
        learner.set_high(imported.high.to_device(device));
    }
    Ok(learner)
}

fn train_seed(
    cfg: &TransferConfig,
    roles: Roles,
    dir: &Path,
    seed: u64,
    resume: bool,
    stop_after: Option<u64>,
    viz: &Viz,
) -> Result<Ended<(f64, u64, u64)>> {
    let sched = &cfg.schedule;
    let mut env = cfg.env.make().map_err(anyhow::Error::msg)?;
    let mut eval_env = cfg.env.make().map_err(anyhow::Error::msg)?;
    let obs_dim = env.observation_space().dim();
    let device = cfg.device.autodiff();
    let plain = cfg.device.device();
    device.seed(seed);
    let mut learner = build_learner(cfg, roles, env.as_ref(), &device)?;
    let bx = learner.bx.clone();
    let a_dim = bx.dim();
    let max_len = env.max_episode_steps();
    let mut buffer = EpisodeBuffer::new(sched.replay_episodes, max_len, obs_dim, a_dim);
    let mut state = TransferState {
        last_eval: f64::NAN,
        ..Default::default()
    };
    std::fs::create_dir_all(dir)?;
    if resume {
        if let Some(ck) = latest_checkpoint(dir)? {
            load_parts(learner.parts(), &ck)?;
            buffer = EpisodeBuffer::load(&ck.join("episodes.bin"), obs_dim, a_dim)?;
            state = read_state(&ck)?;
            println!(
                "seed {seed}: resuming from {} (episode {})",
                ck.display(),
                state.episode
            );
        }
    }
    let mut metrics = Metrics::open(dir, resume.then_some(state.env_steps))?;
    let pb = bar(sched.env_steps, &format!("{} s{seed}", cfg.variant));
    pb.set_position(state.env_steps);
    let tag = format!("seed_{seed}");
    let started = std::time::Instant::now();
    let specs = learner.specs.clone();
    let spec_refs: Vec<&_> = specs.iter().collect();
    // the mean return of `actor` (greedy or sampled as the schedule says) over `episodes`
    let evaluate = |actor: &crate::apes::transfer::Actor,
                    env: &mut dyn crate::apes::ExpertEnv,
                    episodes: usize,
                    from: u64,
                    rng: &mut rand::rngs::StdRng|
     -> Result<f64> {
        let greedy = sched.eval_greedy;
        mean_return(env, episodes, from, |ep, _| {
            let (a, lp) = act(actor, &specs, ep, obs_dim, &bx, rng, greedy, &plain);
            (a, None, lp)
        })
        .map(|(m, _)| m)
    };
    while state.env_steps < sched.env_steps {
        let e = state.episode;
        let mut rng = episode_rng(seed, e);

        // collect with the current (stochastic) policy, storing log b(a|x)
        let actor = learner.actor();
        let ep = run_episode(env.as_mut(), seed ^ (e << 20), |ep, _| {
            let (a, lp) = act(&actor, &specs, ep, obs_dim, &bx, &mut rng, false, &plain);
            (a, None, lp)
        })?;
        state.env_steps += ep.len() as u64;
        let ep_return = ep.total_reward();
        buffer.push(ep);
        pb.set_position(state.env_steps.min(sched.env_steps));

        // update on batches of whole episodes
        if buffer.len() >= sched.warmup_episodes {
            for _ in 0..sched.updates_per_episode {
                let sample = buffer.sample(cfg.rl.batch_episodes, &mut rng);
                let batch =
                    EpisodeBatch::new(&sample, max_len, &spec_refs, obs_dim, a_dim, &device);
                state.last = learner.update(&batch, &mut rng);
                state.updates += 1;
                if !(state.last.critic_loss.is_finite() && state.last.policy_loss.is_finite()) {
                    return Ok(Ended::Diverged(e));
                }
            }
        }
        state.episode = e + 1;

        // evaluate
        let done = state.env_steps >= sched.env_steps;
        if state.episode % sched.eval_every as u64 == 0 || done {
            let ret = evaluate(
                &learner.actor(),
                eval_env.as_mut(),
                sched.eval_episodes,
                seed ^ e,
                &mut rng,
            )?;
            state.last_eval = ret;
            let l = &state.last;
            let row = [
                ("eval/return", ret),
                ("charts/episodic_return", ep_return),
                ("losses/critic", l.critic_loss),
                ("losses/policy", l.policy_loss),
                ("charts/kl_prior", l.kl_prior),
                ("charts/q_target", l.q_target),
                ("charts/trace", l.trace),
                ("charts/updates", state.updates as f64),
            ];
            metrics.row(state.env_steps, started.elapsed().as_secs_f64(), &row)?;
            viz.set_step("global_step", state.env_steps as i64);
            for (k, v) in row {
                if v.is_finite() {
                    viz.scalar(&format!("{k}/{tag}"), v)?;
                }
            }
            pb.set_message(format!("eval {ret:.2} ep {ep_return:.1}"));
        }
        let stop = stop_requested() || stop_after.is_some_and(|s| state.episode >= s);
        if state.episode % sched.checkpoint_every as u64 == 0 || stop || done {
            metrics.flush()?;
            save_checkpoint(dir, state.episode, 0, |d| {
                save_parts(learner.parts(), d)?;
                buffer.save(&d.join("episodes.bin"))?;
                write_state(d, &state)
            })?;
        }
        if stop && !done {
            pb.abandon();
            return Ok(Ended::Interrupted);
        }
    }
    pb.finish();
    metrics.flush()?;
    // the final policy
    let mut rng = episode_rng(seed, u64::MAX - 1);
    let ret = evaluate(
        &learner.actor(),
        eval_env.as_mut(),
        sched.final_eval_episodes,
        seed ^ 0xE7A1,
        &mut rng,
    )?;
    println!(
        "seed {seed}: final return {ret:.2} after {} steps, {} updates",
        state.env_steps, state.updates
    );
    Ok(Ended::Done((ret, state.env_steps, state.updates)))
}
