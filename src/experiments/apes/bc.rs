//! `apes bc CONFIG`: stage 1 for every seed, read top to bottom: collect an episode with
//! DAgger, store it with the expert's labels, update π and every prior, log, checkpoint; at
//! the end freeze the masks, measure each prior's KL on held-out expert episodes, export
//! every prior, and copy the best seed's to `<run>/priors/<name>` for transfer (lines
//! 9194–9197: "used the models from the best-performing trial for transfer").
//!
//! Resume is exact: episode e's collection and the updates after it draw from
//! `episode_rng(seed, e)`, and a checkpoint holds the networks, Adam, the episodes and the
//! loop state.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Result;
use burn::module::Module;
use rand::rngs::StdRng;
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::{
    act, checked_env, each_seed, episode_rng, expert_return, input_now, mean_return, run_episode,
    Ended, APP_ID,
};
use crate::apes::bc::{bc_loss, bc_nets, bc_step, BcBatch, BcHyper, BcNets, BcOptimizers, BcTerms};
use crate::apes::episodes::{EpisodeBatch, EpisodeBuffer};
use crate::apes::export::{export, Manifest, FORMAT};
use crate::apes::model::{ModelConfig, PriorKind};
use crate::apes::transfer::Actor;
use crate::apes::{action_box, EnvConfig, ExpertEnv};
use crate::cli::RunArgs;
use crate::config::{Checks, Validate};
use crate::device::Backend;
use crate::progress::{bar, stop_requested};
use crate::run::{
    latest_checkpoint, load_parts, read_state, save_checkpoint, save_parts, write_state,
    Experiment, Metrics, Part, Started,
};
use crate::viz::Viz;

/// Every setting of a BC run (`runs/apes/corridor_bc.toml`).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BcConfig {
    /// One BC trial per seed (B.3.3: four).
    pub seeds: Vec<u64>,
    /// burn backend.
    pub device: Backend,
    /// The source task.
    pub env: EnvConfig,
    /// The priors distilled from π, by name (`s`, `h<n>`, `apes`, `h<n>_kl_a`, `h<n>_flat`).
    pub priors: Vec<String>,
    /// Networks and inputs.
    pub model: ModelConfig,
    /// Table B.3.
    pub bc: BcHyper,
    /// Bookkeeping.
    pub schedule: BcSchedule,
}

/// Replay size, evaluation and checkpoints of a BC run.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BcSchedule {
    /// Episodes kept (all of them by default).
    pub replay_episodes: usize,
    /// Held-out expert episodes for the final KLs, and policy evaluation episodes.
    pub eval_episodes: usize,
    /// A metrics row every this many episodes.
    pub log_every: usize,
    /// A checkpoint every this many episodes.
    pub checkpoint_every: usize,
    /// π's greedy return on validation episodes (seeded apart from the final evaluation's)
    /// every this many episodes, logged as `eval/validation_return`; 0: never. It draws on
    /// no training stream, so the training numbers are the same with it on or off.
    #[serde(default)]
    pub validation_every: usize,
    /// Episodes per validation.
    #[serde(default = "default_validation_episodes")]
    pub validation_episodes: usize,
    /// Which networks the run measures and exports: the last (`"last"`, the thesis') or
    /// those of the best validation return (`"best"`: π and every prior together, as they
    /// were after that episode; early stopping on source-task validation rollouts, a named
    /// option beside the thesis' form).
    #[serde(default)]
    pub keep: BcKeep,
}

fn default_validation_episodes() -> usize {
    20
}

/// [`BcSchedule::keep`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BcKeep {
    /// The networks at the end of the run.
    #[default]
    Last,
    /// The networks at the best validation return (the first of equal ones).
    Best,
}

impl Validate for BcConfig {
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
        c.require(
            !self.priors.is_empty(),
            "priors",
            "[]",
            "a non-empty list of prior names",
        );
        for p in &self.priors {
            if let Err(e) = PriorKind::parse(p) {
                c.require(false, "priors", p, &e);
            }
        }
        validate_model(&self.model, c);
        c.section("bc", |c| {
            let h = &self.bc;
            c.range("episodes", h.episodes, 1, 100_000_000);
            c.range("lr", h.lr, 1e-9, 1.0);
            c.range("adam_eps", h.adam_eps as f64, 1e-12, 1.0);
            for (k, v) in [
                ("beta_zu", h.beta_zu),
                ("beta_au", h.beta_au),
                ("beta_ae", h.beta_ae),
                ("alpha_m", h.alpha_m),
            ] {
                c.non_negative(k, v);
            }
            c.positive("beta0", h.beta0);
            c.range("dagger_rate", h.dagger_rate, 0.0, 1.0);
            c.range("mask_lr", h.mask_lr, 0.0, 10.0);
            c.range("label_margin", h.label_margin, 1e-6, 0.5);
            c.range("batch_size", h.batch_size, 1, 1 << 16);
            c.range("updates_per_episode", h.updates_per_episode, 0.0, 1e4);
            c.range("warmup_episodes", h.warmup_episodes, 1, 100_000_000);
        });
        c.section("schedule", |c| {
            let s = &self.schedule;
            c.range("replay_episodes", s.replay_episodes, 1, 100_000_000);
            c.range("eval_episodes", s.eval_episodes, 1, 1_000_000);
            c.at_least_one("log_every", s.log_every);
            c.at_least_one("checkpoint_every", s.checkpoint_every);
            c.range("validation_episodes", s.validation_episodes, 1, 1_000_000);
            c.require(
                s.keep == BcKeep::Last || s.validation_every > 0,
                "keep",
                "\"best\"",
                "\"last\", or \"best\" with validation_every > 0",
            );
        });
    }
}

/// The checks of `[model]` both stages share.
pub fn validate_model(m: &ModelConfig, c: &mut Checks) {
    c.section("model", |c| {
        c.range("latents", m.latents, 2, 1024);
        c.widths("hidden", &m.hidden);
        c.require(
            m.log_std_min < m.log_std_max,
            "log_std_min",
            m.log_std_min,
            "a number below log_std_max",
        );
        c.positive("mask_temperature", m.mask_temperature as f64);
        c.range("mask_init_logit", m.mask_init_logit as f64, -20.0, 20.0);
        c.section("inputs", |c| {
            for (k, spec) in [
                ("high", &m.inputs.high),
                ("low", &m.inputs.low),
                ("prior", &m.inputs.prior),
            ] {
                c.range(&format!("{k}.slots"), spec.slots, 1, 10_000);
                c.require(
                    !spec.slot_obs.is_empty() || spec.slot_action,
                    &format!("{k}.slot_obs"),
                    "[]",
                    "observation ranges, or slot_action = true",
                );
                for [a, b] in spec.current.iter().chain(&spec.slot_obs) {
                    c.require(
                        a < b,
                        k,
                        format!("[{a}, {b}]"),
                        "ranges [start, end) with start < end",
                    );
                }
            }
        });
    });
}

impl Experiment for BcConfig {
    const NAME: &'static str = "apes_bc";
    const APP_ID: &'static str = APP_ID;
    const DEFAULT_CONFIG: &'static str = "runs/apes/corridor_bc.toml";
    fn device_mut(&mut self) -> Option<&mut Backend> {
        Some(&mut self.device)
    }
    fn blueprint(&self) -> rerun::blueprint::Blueprint {
        super::bc_blueprint(&self.priors, matches!(self.env, EnvConfig::Cubestack(_)))
    }
}

/// A seed's loop state at a checkpoint.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct BcState {
    /// Episodes collected.
    pub episode: u64,
    /// Updates done.
    pub updates: u64,
    /// Fractional updates owed (`updates_per_episode` below 1).
    pub credit: f64,
    /// The last update's terms.
    pub last: BcTerms,
    /// The best validation return so far and the episode it was measured after
    /// (`keep = "best"`; that episode's networks are the checkpoint's `best_nets`).
    #[serde(default)]
    pub best: Option<(f64, u64)>,
}

/// One exported prior in `summary.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PriorSummary {
    /// `ρ(m)`, the fraction of the history the prior reads.
    pub rho_m: f64,
    /// The per-step KL from π on held-out expert episodes: `KL(πH ‖ πH0)` for latent priors,
    /// the action-level KL for KL-a and flat.
    pub kl_h_h0: f64,
    /// π's per-step negative log-likelihood of the expert's labels on the same episodes.
    pub bc_loss: f64,
    /// The exported folder (`apes transfer --set prior=PATH`).
    pub path: String,
}

/// One BC seed in `summary.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SeedSummary {
    /// The seed.
    pub seed: u64,
    /// π's greedy return on the source task.
    pub policy_return: f64,
    /// π's per-step NLL of held-out expert labels.
    pub bc_loss: f64,
    /// Updates done.
    pub updates: u64,
    /// The episode after which the measured and exported networks were taken: the last one,
    /// or the best validation's with `keep = "best"`.
    #[serde(default)]
    pub kept_episode: u64,
    /// Per prior: ρ(m), KL, path.
    pub priors: BTreeMap<String, PriorSummary>,
    /// π's action error against the expert's noise-free action, on π's greedy rollouts and
    /// on the expert's (absent in summaries written before it existed).
    #[serde(default)]
    pub action_error: Vec<ActionError>,
}

/// How far π's actions fall from the expert's noise-free action `a*`, over the states of
/// greedy-π rollouts (`on = "pi"`) or of noisy-expert rollouts (`on = "expert"`): per action
/// dimension, in box units, the mean |a − a*| of π's greedy action (most likely latent,
/// `tanh(μ)`) and of the latent whose `tanh(μ)` is nearest `a*`; πH's mean probability of
/// each of those latents; and the rollouts' mean return. A small nearest-latent error beside
/// a large greedy one says πL has the action but πH does not choose it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ActionError {
    /// Whose rollouts: `pi` or `expert`.
    pub on: String,
    /// Mean |a − a*| of the greedy action, per dimension.
    pub greedy: Vec<f64>,
    /// Mean |a − a*| of the nearest latent's action, per dimension.
    pub nearest_latent: Vec<f64>,
    /// πH's mean probability of its greedy latent.
    pub p_greedy: f64,
    /// πH's mean probability of the nearest latent.
    pub p_nearest: f64,
    /// Mean return of the rollouts.
    pub return_mean: f64,
    /// The same errors per phase of the expert's plan (CubeStack's six phases, module doc of
    /// `envs::cubestack`), keyed by the phase number; empty for an env without phases.
    #[serde(default)]
    pub by_phase: BTreeMap<String, PhaseError>,
}

/// [`ActionError`] restricted to the steps in one phase of the expert's plan.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct PhaseError {
    /// Steps in this phase.
    pub steps: usize,
    /// Mean |a − a*| of the greedy action, per dimension.
    pub greedy: Vec<f64>,
    /// Mean |a − a*| of the nearest latent's action, per dimension.
    pub nearest_latent: Vec<f64>,
    /// πH's mean probability of its greedy latent.
    pub p_greedy: f64,
    /// πH's mean probability of the nearest latent.
    pub p_nearest: f64,
}

/// `summary.json` of `apes bc` (keys are an interface: see the README).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BcSummary {
    /// `apes_bc`.
    pub experiment: String,
    /// The env id.
    pub env: String,
    /// The trial whose priors are in `<run>/priors`.
    pub best_seed: u64,
    /// Episodes collected per seed.
    pub episodes: usize,
    /// The best seed's priors (copied to `<run>/priors/<name>`).
    pub priors: BTreeMap<String, PriorSummary>,
    /// Every seed.
    pub seeds: Vec<SeedSummary>,
    /// The expert's mean return on the source task.
    pub expert_return: f64,
    /// Seconds of wall time of this invocation (after `--resume`, since the resume).
    pub wall_time_s: f64,
}

/// `apes bc`.
pub fn run(args: &RunArgs) -> Result<i32> {
    let Started {
        cfg,
        run,
        viz,
        resume_from,
    } = crate::run::start::<BcConfig>(args, &[], |cfg| {
        let env = checked_env(
            &cfg.env,
            &cfg.model.inputs,
            &args.config_path(BcConfig::DEFAULT_CONFIG),
        )?;
        Ok((env.id().to_string(), cfg.seeds[0]))
    })?;
    let resume = resume_from.is_some();
    let seeds = match each_seed(&run, &cfg.seeds, "BC", |seed, dir| {
        train_seed(&cfg, dir, seed, resume, args.stop_after, &viz)
    })? {
        Ok(s) => s,
        Err(code) => {
            viz.finish()?;
            return Ok(code);
        }
    };
    // the best trial: the highest source return, then the lowest held-out NLL
    let best = seeds
        .iter()
        .max_by(|a, b| {
            a.policy_return
                .total_cmp(&b.policy_return)
                .then(b.bc_loss.total_cmp(&a.bc_loss))
        })
        .expect("at least one seed")
        .clone();
    let mut priors = BTreeMap::new();
    for (name, p) in &best.priors {
        let to = run.dir.join("priors").join(name);
        copy_dir(Path::new(&p.path), &to)?;
        let mut p = p.clone();
        p.path = to.display().to_string();
        priors.insert(name.clone(), p);
    }
    let mut env = cfg.env.make().map_err(anyhow::Error::msg)?;
    let expert_return = expert_return(env.as_mut(), cfg.schedule.eval_episodes)?;
    let summary = BcSummary {
        experiment: BcConfig::NAME.into(),
        env: env.id().to_string(),
        best_seed: best.seed,
        episodes: cfg.bc.episodes,
        priors,
        seeds,
        expert_return,
        wall_time_s: run.wall_time(),
    };
    run.write_summary(&summary)?;
    super::plot_seeds(&run, &cfg.seeds);
    for (name, p) in &summary.priors {
        println!(
            "{name:>8}: rho(m) {:.2}  KL {:.3}  -> {}",
            p.rho_m, p.kl_h_h0, p.path
        );
    }
    viz.finish()?;
    Ok(0)
}

fn copy_dir(from: &Path, to: &Path) -> Result<()> {
    let tmp = to.with_extension("tmp");
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp)?;
    }
    std::fs::create_dir_all(&tmp)?;
    for e in std::fs::read_dir(from)? {
        let e = e?;
        std::fs::copy(e.path(), tmp.join(e.file_name()))?;
    }
    if to.exists() {
        std::fs::remove_dir_all(to)?;
    }
    std::fs::rename(&tmp, to)?;
    Ok(())
}

/// A seed's env with what the loops read from it: the observation length, the action box,
/// the three module inputs `[high, low, prior]` and the plain device to act on.
struct Domain {
    env: Box<dyn crate::apes::ExpertEnv>,
    obs_dim: usize,
    bx: models::ActionBox,
    specs: [crate::apes::inputs::InputSpec; 3],
    plain: burn::prelude::Device,
}

impl Domain {
    fn new(cfg: &BcConfig) -> Result<Self> {
        let env = cfg.env.make().map_err(anyhow::Error::msg)?;
        let i = &cfg.model.inputs;
        Ok(Self {
            obs_dim: env.observation_space().dim(),
            bx: action_box(env.as_ref()).map_err(anyhow::Error::msg)?,
            specs: [i.high.clone(), i.low.clone(), i.prior.clone()],
            plain: cfg.device.device(),
            env,
        })
    }
}

/// The checkpointed parts of a BC seed: every network (one module), both Adams, and the
/// best validation's networks when `keep = "best"` has measured one.
fn bc_parts<'a>(
    nets: &'a mut BcNets,
    opt: &'a mut BcOptimizers,
    best: Option<&'a mut BcNets>,
) -> Vec<Part<'a>> {
    let mut parts = vec![
        Part::module("nets", nets),
        Part::optimizer("adam", &mut opt.nets),
        Part::optimizer("adam_mask", &mut opt.mask),
    ];
    parts.extend(best.map(|b| Part::module("best_nets", b)));
    parts
}

fn train_seed(
    cfg: &BcConfig,
    dir: &Path,
    seed: u64,
    resume: bool,
    stop_after: Option<u64>,
    viz: &Viz,
) -> Result<Ended<SeedSummary>> {
    let (h, sched) = (&cfg.bc, &cfg.schedule);
    let mut dom = Domain::new(cfg)?;
    let (obs_dim, a_dim) = (dom.obs_dim, dom.bx.dim());
    let m = &cfg.model;
    let device = cfg.device.autodiff();
    device.seed(seed);
    let (mut nets, kinds) = bc_nets(&cfg.priors, m, a_dim, &device).map_err(anyhow::Error::msg)?;
    let mut opt = BcOptimizers::new(h.adam_eps);
    let max_len = dom.env.max_episode_steps();
    let mut buffer = EpisodeBuffer::new(sched.replay_episodes, max_len, obs_dim, a_dim);
    let mut state = BcState {
        last: BcTerms {
            nll: f64::NAN,
            kl_zu: f64::NAN,
            kl_au: f64::NAN,
            total: f64::NAN,
            ..BcTerms::default()
        },
        ..BcState::default()
    };
    let mut best: Option<BcNets> = None;
    std::fs::create_dir_all(dir)?;
    if resume {
        if let Some(ck) = latest_checkpoint(dir)? {
            state = read_state(&ck)?;
            // a placeholder of the right structure for the stored snapshot to load into
            best = state.best.map(|_| nets.clone());
            load_parts(bc_parts(&mut nets, &mut opt, best.as_mut()), &ck)?;
            buffer = EpisodeBuffer::load(&ck.join("episodes.bin"), obs_dim, a_dim)?;
            println!(
                "seed {seed}: resuming from {} (episode {})",
                ck.display(),
                state.episode
            );
        }
    }
    let mut metrics = Metrics::open(dir, resume.then_some(state.episode))?;
    let pb = bar(h.episodes as u64, &format!("bc s{seed}"));
    pb.set_position(state.episode);
    let tag = format!("seed_{seed}");
    let started = std::time::Instant::now();
    // owned, so that validation can borrow the whole domain between updates
    let specs = dom.specs.clone();
    let spec_refs: Vec<&_> = specs.iter().collect();
    for e in state.episode..h.episodes as u64 {
        // collect: the learner acts with probability `dagger_rate`, the expert labels every step
        let mut rng = episode_rng(seed, e);
        let actor = Actor::Hier(nets.pi.valid());
        let ep = run_episode(dom.env.as_mut(), seed ^ (e << 20), |ep, env| {
            let label = env.expert_action(&mut rng);
            let a = if rng.random_bool(h.dagger_rate) {
                act(
                    &actor, &dom.specs, ep, obs_dim, &dom.bx, &mut rng, false, &dom.plain,
                )
                .0
            } else {
                label.clone()
            };
            (a, Some(label), 0.0)
        })?;
        buffer.push(ep);

        // update: `updates_per_episode` on average, once `warmup_episodes` are stored
        if buffer.len() >= h.warmup_episodes {
            state.credit += h.updates_per_episode;
        }
        while state.credit >= 1.0 - 1e-9 {
            let batch = match h.batch {
                BcBatch::Steps => {
                    let picks = buffer.sample_steps(h.batch_size, &mut rng);
                    let len = buffer.mean_len();
                    EpisodeBatch::of_steps(&picks, len, &spec_refs, obs_dim, a_dim, &device)
                }
                BcBatch::Episodes => {
                    let sample = buffer.sample(h.batch_size, &mut rng);
                    EpisodeBatch::new(&sample, max_len, &spec_refs, obs_dim, a_dim, &device)
                }
            };
            state.last = bc_step(&mut nets, &mut opt, &kinds, &batch, h, &dom.bx, &mut rng);
            state.credit -= 1.0;
            state.updates += 1;
            if !state.last.total.is_finite() {
                return Ok(Ended::Diverged(e));
            }
        }
        state.episode = e + 1;
        pb.inc(1);

        let validate = sched.validation_every > 0
            && state.episode.is_multiple_of(sched.validation_every as u64);
        let validation = if validate {
            let r = validation_return(&mut dom, &nets, sched.validation_episodes, seed)?;
            if sched.keep == BcKeep::Best && state.best.is_none_or(|(b, _)| r > b) {
                state.best = Some((r, state.episode));
                best = Some(nets.clone());
            }
            r
        } else {
            f64::NAN
        };
        if validate
            || state.episode % sched.log_every as u64 == 0
            || state.episode == h.episodes as u64
        {
            let last = &state.last;
            let mut row = vec![
                ("losses/total".to_string(), last.total),
                ("losses/nll".to_string(), last.nll),
                ("charts/kl_zu".to_string(), last.kl_zu),
                ("charts/kl_au".to_string(), last.kl_au),
                ("charts/saturated_labels".to_string(), last.saturated),
                ("losses/nll_saturated".to_string(), last.nll_saturated),
                ("charts/updates".to_string(), state.updates as f64),
            ];
            if sched.validation_every > 0 {
                row.push(("eval/validation_return".to_string(), validation));
            }
            // NaN until the first update (the columns are fixed by the first row)
            for (i, name) in cfg.priors.iter().enumerate() {
                let at = |v: &Vec<f64>| v.get(i).copied().unwrap_or(f64::NAN);
                row.push((format!("charts/kl_{name}"), at(&last.kl_prior)));
                row.push((format!("charts/rho_{name}"), at(&last.rho)));
            }
            let cols: Vec<(&str, f64)> = row.iter().map(|(k, v)| (k.as_str(), *v)).collect();
            metrics.row(state.episode, started.elapsed().as_secs_f64(), &cols)?;
            viz.set_step("episode", state.episode as i64);
            for (key, v) in &row {
                if v.is_finite() {
                    viz.scalar(&format!("{key}/{tag}"), *v)?;
                }
            }
            pb.set_message(format!("nll {:.3} updates {}", last.nll, state.updates));
        }
        let stop = stop_requested() || stop_after.is_some_and(|s| state.episode >= s);
        if state.episode % sched.checkpoint_every as u64 == 0
            || stop
            || state.episode == h.episodes as u64
        {
            metrics.flush()?;
            save_checkpoint(dir, state.episode, 0, |d| {
                save_parts(bc_parts(&mut nets, &mut opt, best.as_mut()), d)?;
                buffer.save(&d.join("episodes.bin"))?;
                write_state(d, &state)
            })?;
        }
        if stop && state.episode < h.episodes as u64 {
            pb.abandon();
            return Ok(Ended::Interrupted);
        }
    }
    pb.finish();
    metrics.flush()?;
    let (nets, kept_episode) = match (sched.keep, best, state.best) {
        (BcKeep::Best, Some(b), Some((_, at))) => (b, at),
        _ => (nets, state.episode),
    };
    finish_seed(
        cfg,
        &mut dom,
        dir,
        seed,
        nets,
        &kinds,
        state,
        kept_episode,
        viz,
    )
}

/// π's mean greedy return over `episodes` validation episodes, seeded apart from training's
/// (`seed ^ e << 20`), the held-out labels' (`<< 24`) and the final evaluation's episodes.
fn validation_return(dom: &mut Domain, nets: &BcNets, episodes: usize, seed: u64) -> Result<f64> {
    let mut rng = episode_rng(seed, u64::MAX - 2);
    greedy_return(
        dom,
        &Actor::Hier(nets.pi.valid()),
        episodes,
        seed ^ 1 << 48,
        &mut rng,
    )
}

/// The mean return of `actor`'s greedy rollouts over `episodes` episodes seeded from
/// `episode_seed` (as [`mean_return`] seeds them).
fn greedy_return(
    dom: &mut Domain,
    actor: &Actor,
    episodes: usize,
    episode_seed: u64,
    rng: &mut StdRng,
) -> Result<f64> {
    let (obs_dim, specs, bx, plain) = (dom.obs_dim, &dom.specs, &dom.bx, &dom.plain);
    let (r, _) = mean_return(dom.env.as_mut(), episodes, episode_seed, |ep, _| {
        let (a, lp) = act(actor, specs, ep, obs_dim, bx, rng, true, plain);
        (a, None, lp)
    })?;
    Ok(r)
}

/// Freezes the masks, measures π and every prior on held-out expert episodes, exports the
/// priors into `<seed dir>/priors/<name>`, and draws the learned mask and a rollout's latent
/// histograms.
#[allow(clippy::too_many_arguments)]
fn finish_seed(
    cfg: &BcConfig,
    dom: &mut Domain,
    dir: &Path,
    seed: u64,
    mut nets: BcNets,
    kinds: &[PriorKind],
    state: BcState,
    kept_episode: u64,
    viz: &Viz,
) -> Result<Ended<SeedSummary>> {
    let sched = &cfg.schedule;
    let (obs_dim, a_dim) = (dom.obs_dim, dom.bx.dim());
    let m = &cfg.model;
    for p in nets.priors.iter_mut() {
        p.freeze_mask();
    }
    let nets_plain = nets.valid();
    // held-out expert episodes
    let mut rng = episode_rng(seed, u64::MAX - 1);
    let mut held_out = Vec::new();
    for i in 0..sched.eval_episodes {
        held_out.push(run_episode(
            dom.env.as_mut(),
            seed ^ (i as u64) << 24,
            |_, e| {
                let a = e.expert_action(&mut rng);
                (a.clone(), Some(a), 0.0)
            },
        )?);
    }
    let refs: Vec<&_> = held_out.iter().collect();
    let specs: Vec<&_> = dom.specs.iter().collect();
    let max_len = dom.env.max_episode_steps();
    let batch = EpisodeBatch::new(&refs, max_len, &specs, obs_dim, a_dim, &dom.plain);
    let (_, terms) = bc_loss(
        &nets_plain,
        kinds,
        &batch,
        &cfg.bc,
        &dom.bx,
        &mut rng,
        false,
    );
    // π's greedy return on the source task
    let actor = Actor::Hier(nets_plain.pi.clone());
    let policy_return = greedy_return(dom, &actor, sched.eval_episodes, seed, &mut rng)?;
    std::fs::create_dir_all(dir.join("priors"))?;
    let mut priors = BTreeMap::new();
    for (i, (name, prior)) in cfg.priors.iter().zip(&nets.priors).enumerate() {
        let path: PathBuf = dir.join("priors").join(name);
        let rho_m = models::density(&prior.mask);
        let manifest = Manifest {
            format: FORMAT,
            name: name.clone(),
            env: dom.env.id().to_string(),
            obs_dim,
            action_box: dom.bx.clone(),
            model: m.clone(),
            mask: prior.mask.clone(),
            rho_m,
            kl: terms.kl_prior[i],
            source: dir.display().to_string(),
            seed,
        };
        export(&path, &manifest, prior, &nets.pi)?;
        priors.insert(
            name.clone(),
            PriorSummary {
                rho_m,
                kl_h_h0: terms.kl_prior[i],
                bc_loss: terms.nll,
                path: path.display().to_string(),
            },
        );
        if kinds[i] == PriorKind::Learned {
            let id = dom.env.spec().id.clone();
            mask_figure(
                viz,
                dir,
                &id,
                name,
                seed,
                &prior.mask,
                &m.inputs.prior,
                a_dim,
            )?;
        }
    }
    log_rollout(viz, cfg, dom, &nets_plain, kinds, seed, dir)?;
    let action_error = action_errors(
        dom.env.as_mut(),
        &nets_plain.pi,
        [&dom.specs[0], &dom.specs[1]],
        &dom.bx,
        &dom.plain,
        seed,
        sched.eval_episodes.min(20),
    )?;
    println!(
        "seed {seed}: source return {policy_return:.2}, held-out NLL {:.3}",
        terms.nll
    );
    for e in &action_error {
        println!(
            "seed {seed}: on {} rollouts (return {:.2}) |a - a*| greedy {:.3?}, nearest latent {:.3?}; πH p(greedy) {:.2}, p(nearest) {:.2}",
            e.on, e.return_mean, e.greedy, e.nearest_latent, e.p_greedy, e.p_nearest
        );
    }
    Ok(Ended::Done(SeedSummary {
        seed,
        policy_return,
        bc_loss: terms.nll,
        updates: state.updates,
        kept_episode,
        priors,
        action_error,
    }))
}

/// [`ActionError`] on `episodes` rollouts of greedy π and of the noisy expert; `specs` are
/// πH's and πL's inputs.
pub fn action_errors(
    env: &mut dyn ExpertEnv,
    pi: &crate::apes::model::HierPolicy,
    specs: [&crate::apes::inputs::InputSpec; 2],
    bx: &models::ActionBox,
    device: &burn::prelude::Device,
    seed: u64,
    episodes: usize,
) -> Result<Vec<ActionError>> {
    let (obs_dim, a_dim) = (env.observation_space().dim(), bx.dim());
    let mut out = Vec::new();
    for on in ["pi", "expert"] {
        let mut rng = episode_rng(seed, u64::MAX - 3);
        let mut all = PhaseError::default();
        let mut by_phase: BTreeMap<String, PhaseError> = BTreeMap::new();
        let rets = super::returns(env, episodes, seed ^ 0xAC7E, |ep, env| {
            let target = env.expert_mean_action();
            let x = input_now(specs[0], ep, obs_dim, a_dim, device);
            let s = input_now(specs[1], ep, obs_dim, a_dim, device);
            let view = pi.view(x, s);
            let p = crate::tensors::to_vec(view.high.probs());
            let means = crate::tensors::to_vec(bx.to_box(view.low.mean.clone().tanh()));
            let err = |z: usize| -> Vec<f64> {
                (0..a_dim)
                    .map(|i| (means[z * a_dim + i] - target[i]).abs() as f64)
                    .collect()
            };
            let total = |z: usize| err(z).iter().sum::<f64>();
            let zg = view.high.argmax()[0];
            let zn = (0..p.len())
                .min_by(|&a, &b| total(a).total_cmp(&total(b)))
                .unwrap_or(0);
            let (eg, en) = (err(zg), err(zn));
            let phase = env.phase().map(|k| k.to_string());
            for acc in
                std::iter::once(&mut all).chain(phase.map(|k| by_phase.entry(k).or_default()))
            {
                acc.add(&eg, &en, p[zg] as f64, p[zn] as f64);
            }
            let a = match on {
                "pi" => means[zg * a_dim..(zg + 1) * a_dim].to_vec(),
                _ => env.expert_action(&mut rng),
            };
            (a, None, 0.0)
        })?;
        let all = all.mean();
        out.push(ActionError {
            on: on.to_string(),
            greedy: all.greedy,
            nearest_latent: all.nearest_latent,
            p_greedy: all.p_greedy,
            p_nearest: all.p_nearest,
            return_mean: crate::plot::mean_std(&rets).0,
            by_phase: by_phase.into_iter().map(|(k, v)| (k, v.mean())).collect(),
        });
    }
    Ok(out)
}

impl PhaseError {
    /// Adds one step's errors (sums until [`PhaseError::mean`]).
    fn add(&mut self, greedy: &[f64], nearest: &[f64], p_greedy: f64, p_nearest: f64) {
        for (acc, e) in [
            (&mut self.greedy, greedy),
            (&mut self.nearest_latent, nearest),
        ] {
            acc.resize(e.len(), 0.0);
            for (a, v) in acc.iter_mut().zip(e) {
                *a += v;
            }
        }
        self.p_greedy += p_greedy;
        self.p_nearest += p_nearest;
        self.steps += 1;
    }

    /// The sums as means over the steps.
    fn mean(self) -> Self {
        let n = self.steps.max(1) as f64;
        let per = |v: Vec<f64>| v.into_iter().map(|x| x / n).collect();
        Self {
            steps: self.steps,
            greedy: per(self.greedy),
            nearest_latent: per(self.nearest_latent),
            p_greedy: self.p_greedy / n,
            p_nearest: self.p_nearest / n,
        }
    }
}

/// Figure 4.4 of one seed's learned mask: in rerun (`bc/mask/seed_<s>`) and as
/// `mask_<name>.png` ([`super::mask_png`]).
fn mask_figure(
    viz: &Viz,
    dir: &Path,
    env_id: &str,
    name: &str,
    seed: u64,
    mask: &[f32],
    spec: &crate::apes::inputs::InputSpec,
    a_dim: usize,
) -> Result<()> {
    let (w, h) = (spec.slot_width(a_dim), spec.slots);
    let body = &mask[spec.current_width()..];
    // cells of CW×CH pixels with a 1-pixel gap, wide enough that each column's label fits
    // over it, kept white, masked grey (visible on the viewer's black); margins on the left
    // and on top inside the image hold the labels, so the view's auto-fit shows all of it
    const CW: usize = 24;
    const CH: usize = 3;
    const ML: usize = 14;
    const MT: usize = 5;
    let (pw, ph) = (ML + w * CW, MT + h * CH);
    let mut rgb = vec![16u8; pw * ph * 3];
    for (i, &v) in body.iter().enumerate() {
        let (r, c) = (i / w, i % w);
        let shade = if v > 0.5 { 240 } else { 70 };
        for y in MT + r * CH..MT + (r + 1) * CH - 1 {
            for x in ML + c * CW..ML + (c + 1) * CW - 1 {
                rgb[(y * pw + x) * 3..(y * pw + x) * 3 + 3].fill(shade);
            }
        }
    }
    // a final result: static, so it shows wherever the time cursor is
    let path = format!("bc/mask/seed_{seed}");
    viz.rec().log_static(
        path.as_str(),
        &rerun::Image::from_rgb24(rgb, [pw as u32, ph as u32]),
    )?;
    let (columns, rows) = super::mask_labels(env_id, spec, a_dim);
    // every column; the newest slot and every fifth before it (all twenty would overlap)
    let rows = rows
        .into_iter()
        .enumerate()
        .filter(|(r, _)| (h - 1 - r) % 5 == 0);
    let (mut at, mut labels): (Vec<[f32; 2]>, Vec<String>) = columns
        .into_iter()
        .enumerate()
        .map(|(c, l)| ([(ML + c * CW) as f32 + 0.5 * CW as f32, 0.5 * MT as f32], l))
        .unzip();
    for (r, l) in rows {
        at.push([0.5 * ML as f32, (MT + r * CH) as f32 + 0.5 * CH as f32]);
        labels.push(l);
    }
    viz.rec().log_static(
        format!("{path}/labels"),
        &rerun::Points2D::new(at)
            .with_labels(labels)
            .with_radii([0.1]),
    )?;
    let title = format!("{name} mask after BC, seed {seed}");
    super::mask_png(
        &dir.join(format!("mask_{name}.png")),
        &title,
        env_id,
        mask,
        spec,
        a_dim,
    )
}

/// Figure B.2: one greedy rollout of π with the per-step latent distributions of πH and of
/// each latent-level prior, as bar charts on the `rollout_step` timeline.
#[allow(clippy::too_many_arguments)]
fn log_rollout(
    viz: &Viz,
    cfg: &BcConfig,
    dom: &mut Domain,
    nets: &BcNets,
    kinds: &[PriorKind],
    seed: u64,
    dir: &Path,
) -> Result<()> {
    let (obs_dim, a_dim, plain) = (dom.obs_dim, dom.bx.dim(), dom.plain.clone());
    let m = &cfg.model;
    let mut rng = episode_rng(seed, u64::MAX - 2);
    let mut step = 0i64;
    let latent_priors: Vec<(&String, &crate::apes::model::Prior)> = cfg
        .priors
        .iter()
        .zip(&nets.priors)
        .zip(kinds)
        .filter(|(_, k)| !k.action_level())
        .map(|(p, _)| p)
        .collect();
    // per panel (πH, then each latent prior) the per-step distributions, step-major
    let mut hist: Vec<Vec<f32>> = vec![Vec::new(); 1 + latent_priors.len()];
    let bx = dom.bx.clone();
    let mut scene = super::SceneLog::new(format!("rollout/scene/seed_{seed}"));
    let mut drawn = Ok(());
    run_episode(dom.env.as_mut(), seed, |ep, env| {
        let x = input_now(&m.inputs.high, ep, obs_dim, a_dim, &plain);
        let s = input_now(&m.inputs.low, ep, obs_dim, a_dim, &plain);
        let xp = input_now(&m.inputs.prior, ep, obs_dim, a_dim, &plain);
        viz.set_step("rollout_step", step);
        if drawn.is_ok() {
            drawn = scene.step(viz, env);
        }
        let p = crate::tensors::to_vec(nets.pi.view(x.clone(), s.clone()).high.probs());
        let _ = viz.rec().log(
            format!("rollout/pi_h/seed_{seed}"),
            &rerun::BarChart::new(p.iter().map(|&v| v as f64).collect::<Vec<_>>()),
        );
        hist[0].extend(&p);
        for (j, (name, prior)) in latent_priors.iter().enumerate() {
            let (g, _) = prior.gate(xp.clone(), None);
            if let Some(q) = prior.high_dist(g) {
                let q = crate::tensors::to_vec(q.probs());
                let _ = viz.rec().log(
                    format!("rollout/pi_h0/{name}/seed_{seed}"),
                    &rerun::BarChart::new(q.iter().map(|&v| v as f64).collect::<Vec<_>>()),
                );
                hist[j + 1].extend(&q);
            }
        }
        step += 1;
        let (a, lp) = nets.pi.act(x, s, &bx, &mut rng, true);
        (a, None, lp)
    })?;
    drawn?;
    viz.set_step("rollout_step", step);
    scene.step(viz, dom.env.as_ref())?;
    scene.finish(
        viz,
        &dir.join("rollout_paths.png"),
        &format!("greedy rollout, seed {seed}: gripper (dotted) and cubes (dashed), top and side"),
    )?;
    // figure B.2: one panel per distribution, a column per step, a row per latent (dark = likely)
    let k = m.latents;
    let names = std::iter::once("πH(z | x_k)".to_string())
        .chain(latent_priors.iter().map(|(n, _)| format!("πH0 {n}")));
    let panels: Vec<crate::plot::GrayPanel> = names
        .zip(&hist)
        .filter(|(_, h)| !h.is_empty())
        .map(|(name, h)| {
            let steps = h.len() / k;
            let img = (0..k * steps)
                .map(|i| 1.0 - h[(i % steps) * k + i / steps])
                .collect();
            let latents = (0..k).map(|z| format!("z{z}")).collect();
            crate::plot::GrayPanel::new(name, img, steps, k).labelled(Vec::new(), latents)
        })
        .collect();
    crate::plot::gray_panels(
        &dir.join("rollout_latents.png"),
        &format!("greedy rollout, seed {seed}: latent distributions per step (row = latent, dark = likely)"),
        &panels,
    )
}
