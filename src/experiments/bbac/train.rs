//! One seed's training loop, read top to bottom: act, step, store, update, evaluate,
//! diagnostics, episode end, checkpoint.
//!
//! Resume is exact: the RNG of step t is seeded by (seed, t), episode e resets the env with
//! seed (seed, e), and checkpoints are taken at episode ends and hold every network, optimizer,
//! the replay buffer and the loop's own state ([`SeedState`]).
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use anyhow::Result;
use envs::Env;
use indicatif::MultiProgress;
use rand::{rngs::StdRng, Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use super::diagnostics::{state_slice, ObsScale};
use super::report::SeedReport;
use super::{make_env, BbacConfig};
use crate::bbac::{self, Learner, ReplayBuffer, UpdateStats};
use crate::plot::MapSnapshot;
use crate::progress::{bar, stop_requested};
use crate::run::{latest_checkpoint, read_state, save_checkpoint, write_state, Metrics};
use crate::viz::Viz;

/// Everything a seed's loop needs from its run.
pub struct SeedCtx<'a> {
    /// The run's config.
    pub cfg: &'a BbacConfig,
    /// `seed<k>/` in the run folder.
    pub dir: PathBuf,
    /// The run's recording.
    pub viz: &'a Viz,
    /// `--stop-after`.
    pub stop_after: Option<u64>,
    /// Continue from the seed's latest checkpoint.
    pub resume: bool,
}

/// The loop's state at a checkpoint besides the learner and the replay buffer: what the
/// metrics rows after a resume need to come out as an uninterrupted run's would.
#[derive(Serialize, Deserialize)]
pub struct SeedState {
    /// The seed's report so far.
    pub report: SeedReport,
    /// Value maps so far (for the end-of-run PNG).
    pub maps: Vec<MapSnapshot>,
    /// The last update's statistics.
    pub last: UpdateStats,
    /// The last finished episode's return.
    pub last_episode_return: f64,
    /// The ensemble disagreement on the last finished episode.
    pub last_disagreement: f64,
}

/// burn's initialiser RNG is per backend: seeds draw their networks under one lock so
/// parallel seeds get the same networks whatever the thread schedule.
static INIT: Mutex<()> = Mutex::new(());

/// The RNG of one step (or, with `u64::MAX − e`, of episode e's start).
fn step_rng(seed: u64, step: u64) -> StdRng {
    StdRng::seed_from_u64(
        seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ step.wrapping_mul(0xD1B5_4A32_D192_ED03),
    )
}

/// What a seed's training returns: its report and its value maps.
pub type SeedOutcome = (SeedReport, Vec<MapSnapshot>);

/// Trains seed `k` of the run.
pub fn train_seed(ctx: &SeedCtx, k: usize, bars: &MultiProgress) -> Result<SeedOutcome> {
    let (cfg, t) = (ctx.cfg, &ctx.cfg.train);
    let seed = cfg.seeds[k];
    let started = std::time::Instant::now();
    let (mut env, mut eval_env) = (make_env(cfg)?, make_env(cfg)?);
    let (obs_dim, act_dim) = (env.observation_space().dim(), env.action_space().dim());
    let device = cfg.device.autodiff();
    let mut learner = {
        let _g = INIT.lock().unwrap_or_else(|e| e.into_inner());
        device.seed(seed);
        bbac::build(cfg.algo, &cfg.agent, obs_dim, act_dim, &device)
    };
    std::fs::create_dir_all(&ctx.dir)?;
    let mut replay = ReplayBuffer::new(t.replay_size, obs_dim, act_dim);
    let mut state = SeedState {
        report: SeedReport {
            seed,
            final_return: f64::NAN,
            ..Default::default()
        },
        maps: Vec::new(),
        last: UpdateStats::nan(),
        last_episode_return: f64::NAN,
        last_disagreement: f64::NAN,
    };
    let mut start = 0u64;
    if ctx.resume {
        if let Some(ck) = latest_checkpoint(&ctx.dir)? {
            learner.load(&ck)?;
            replay = ReplayBuffer::load(&ck.join("replay.bin"), obs_dim, act_dim)?;
            state = read_state(&ck)?;
            start = state.report.env_steps;
            println!("seed {seed}: resuming from {} (step {start})", ck.display());
        }
    }
    // training seconds of the invocations before this one (0 on a fresh start): metrics'
    // wall_time goes on from it
    let time_before = state.report.train_time_s;
    let train_time = || time_before + started.elapsed().as_secs_f64();
    let mut metrics = Metrics::open(&ctx.dir, ctx.resume.then_some(start))?;
    let scale = ObsScale::new(env.observation_space(), cfg.normalize_obs);
    // learners act in [-1, 1]^n; the env's box may be narrower (the humanoid's ±0.4)
    let act_box = ObsScale::new(env.action_space(), true);
    let slice = state_slice(cfg.env);
    let grid_states = slice.grid_observations(cfg.diagnostics.grid, &scale);
    let tag = format!("seed_{seed}");
    let pb = bars.add(bar(t.total_steps, &format!("{} s{seed}", cfg.algo.name())));
    pb.set_position(start);

    let mut episode_rng = step_rng(seed, u64::MAX - state.report.episodes);
    let mut member = learner.begin_episode(&mut episode_rng);
    let mut obs = scale.apply(&env.reset(Some(seed ^ (state.report.episodes << 20)))?);
    let (mut ep_return, mut ep_states, mut ep_actions) = (0.0, Vec::new(), Vec::new());
    let mut checkpoint_due = false;
    for step in start + 1..=t.total_steps {
        // act: uniform random actions until learning starts, then the exploration policy
        let mut rng = step_rng(seed, step);
        let action: Vec<f32> = if step <= t.learning_starts {
            (0..act_dim)
                .map(|_| rng.random_range(-1.0f32..1.0))
                .collect()
        } else {
            learner.explore(&obs, &mut rng)
        };

        // step the environment
        let s = env.step(&act_box.invert(&action))?;
        ep_return += s.reward;
        ep_states.extend_from_slice(&obs);
        ep_actions.extend_from_slice(&action);
        let next = scale.apply(&s.obs);

        // store the transition (a truncated episode bootstraps, a terminated one does not)
        replay.push(&obs, &action, s.reward, &next, s.terminated);
        obs = next;
        state.report.env_steps = step;

        // update: `updates_per_step` gradient steps once learning has started (table A.6: 1)
        if step > t.learning_starts {
            for _ in 0..t.updates_per_step {
                let batch = replay.sample(cfg.agent.batch_size, &mut rng, &device);
                state.last = learner.update(&batch, &replay, &mut rng);
                if !(state.last.critic_loss.is_finite() && state.last.actor_loss.is_finite()) {
                    state.report.diverged_at_step = Some(step);
                    break;
                }
            }
            if state.report.diverged_at_step.is_some() {
                break;
            }
        }
        pb.inc(1);
        // Ctrl-C: run on to this episode's end and checkpoint there (checkpoints sit at
        // episode ends, which keeps a resume exact), then stop
        let interrupting = stop_requested();
        checkpoint_due |= step % t.checkpoint_every == 0 || interrupting;
        ctx.viz.set_step("global_step", step as i64);

        // evaluate the deterministic test-time policy
        if step % t.eval_every == 0 || step == t.total_steps {
            let episodes = t.eval_episodes;
            let (ret, success) = evaluate(
                eval_env.as_mut(),
                learner.as_ref(),
                (&scale, &act_box),
                seed ^ step,
                episodes,
            )?;
            let report = &mut state.report;
            report.final_return = ret;
            report.final_success_rate = success;
            // the solved rule (report::SOLVED_RULE): most episodes reach the goal
            report.solved = success > 0.5;
            if report.solved {
                report.first_solved_step.get_or_insert(step);
            }
            if success > 0.0 {
                report.first_reached_step.get_or_insert(step);
            }
            let last = &state.last;
            metrics.row(
                step,
                train_time(),
                &[
                    ("eval/return", ret),
                    ("eval/solved", report.solved as u8 as f64),
                    ("eval/success_rate", success),
                    ("charts/episodic_return", state.last_episode_return),
                    ("charts/disagreement", state.last_disagreement),
                    ("losses/critic", last.critic_loss),
                    ("losses/actor", last.actor_loss),
                    ("charts/alpha", last.alpha),
                    ("charts/q_mean", last.q_mean),
                    ("charts/intrinsic", last.intrinsic),
                ],
            )?;
            ctx.viz.scalar(&format!("eval/return/{tag}"), ret)?;
            ctx.viz
                .scalar(&format!("losses/critic/{tag}"), last.critic_loss)?;
            ctx.viz
                .scalar(&format!("losses/actor/{tag}"), last.actor_loss)?;
            let solved = if report.solved { " solved" } else { "" };
            pb.set_message(format!(
                "eval {ret:.1}{solved} ep {:.1}",
                state.last_episode_return
            ));
        }

        // diagnostics: every critic's E_a[Q] over the state grid and the replay visitation
        if cfg.diagnostics.every > 0 && step % cfg.diagnostics.every == 0 {
            let d = &cfg.diagnostics;
            let mut map_rng = step_rng(seed ^ 0xD1A6, step);
            let n_grid = d.grid * d.grid;
            let q = learner.value_maps(&grid_states, n_grid, d.action_samples, &mut map_rng);
            let visitation = slice.visitation(&replay, &scale, d.grid);
            for (m, map) in q.iter().enumerate() {
                ctx.viz
                    .heatmap(&format!("maps/{tag}/q/member{m}"), map, d.grid, d.grid)?;
            }
            ctx.viz.heatmap(
                &format!("maps/{tag}/visitation"),
                &visitation,
                d.grid,
                d.grid,
            )?;
            state.maps.push(MapSnapshot {
                step,
                q,
                visitation,
            });
        }

        // episode end: disagreement on the episode, then checkpoint, then the next episode
        if s.terminated || s.truncated {
            let n = ep_actions.len() / act_dim;
            state.last_disagreement = disagreement(&learner.q_values(&ep_states, &ep_actions, n));
            state.last_episode_return = ep_return;
            state.report.episodes += 1;
            ctx.viz
                .scalar(&format!("charts/episodic_return/{tag}"), ep_return)?;
            ctx.viz.scalar(
                &format!("charts/disagreement/{tag}"),
                state.last_disagreement,
            )?;
            if let Some(m) = member {
                ctx.viz.scalar(&format!("charts/member/{tag}"), m as f64)?;
            }
            // checkpoint: at the first episode end after every `checkpoint_every` steps
            if checkpoint_due || step == t.total_steps {
                metrics.flush()?;
                // the run's mark first: a SIGKILL right after a seed's checkpoint must find it
                mark_run_checkpoint(
                    ctx.dir
                        .parent()
                        .expect("seed folders live in the run folder"),
                )?;
                state.report.train_time_s = train_time();
                save_checkpoint(&ctx.dir, step, t.keep_every, |d| {
                    learner.save(d)?;
                    replay.save(&d.join("replay.bin"))?;
                    write_state(d, &state)
                })?;
                checkpoint_due = false;
                if interrupting && step < t.total_steps {
                    state.report.interrupted = true;
                    break;
                }
            }
            let mut episode_rng = step_rng(seed, u64::MAX - state.report.episodes);
            member = learner.begin_episode(&mut episode_rng);
            obs = scale.apply(&env.reset(Some(seed ^ (state.report.episodes << 20)))?);
            ep_return = 0.0;
            ep_states.clear();
            ep_actions.clear();
        }
        if ctx.stop_after == Some(step) {
            state.report.interrupted = true;
            break;
        }
    }
    pb.finish();
    metrics.flush()?;
    state.report.train_time_s = train_time();
    Ok((state.report, state.maps))
}

/// The sparse reward was paid on this step: the env's `goal` flag where it reports one (the
/// humanoid), else the reward net of its costs (MountainCar's flag, eq. A.30's bonus).
fn reached_sparse(step: &envs::Step) -> bool {
    if let Some((_, goal)) = step.info.iter().find(|(k, _)| *k == "goal") {
        return *goal > 0.5;
    }
    let costs: f64 = step
        .info
        .iter()
        .filter(|(k, _)| k.ends_with("_cost"))
        .map(|(_, v)| v)
        .sum();
    step.reward - costs > 0.5
}

/// Mean return of `episodes` deterministic episodes of the test-time policy, and the
/// fraction of them that reached the sparse reward.
fn evaluate(
    env: &mut dyn Env,
    learner: &dyn Learner,
    (scale, act_box): (&ObsScale, &ObsScale),
    seed: u64,
    episodes: usize,
) -> Result<(f64, f64)> {
    let (mut total, mut successes) = (0.0, 0usize);
    for e in 0..episodes {
        let mut obs = env.reset(Some(seed ^ 0xE7A1 ^ ((e as u64) << 32)))?;
        let mut reached = false;
        loop {
            let a = learner.act_greedy(&scale.apply(&obs));
            let s = env.step(&act_box.invert(&a))?;
            total += s.reward;
            reached |= reached_sparse(&s);
            obs = s.obs;
            if s.terminated || s.truncated {
                break;
            }
        }
        successes += reached as usize;
    }
    let n = episodes as f64;
    Ok((total / n, successes as f64 / n))
}

/// Seeds checkpoint into `seed<k>/checkpoints/`; the run folder's `checkpoints/latest` names
/// `per_seed/`, so `--resume` finds the run and a fresh run refuses to overwrite it.
fn mark_run_checkpoint(run_dir: &Path) -> Result<()> {
    static MARK: Mutex<()> = Mutex::new(());
    let _g = MARK.lock().unwrap_or_else(|e| e.into_inner());
    crate::run::write_atomic(&run_dir.join("checkpoints").join("latest"), b"per_seed")
}

/// Population std over critics of Q at each (s, a), averaged over the pairs.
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

#[cfg(test)]
mod tests {
    use super::*;

    fn step(reward: f64, info: Vec<(&'static str, f64)>) -> envs::Step {
        envs::Step {
            obs: vec![],
            reward,
            terminated: false,
            truncated: false,
            info,
        }
    }

    /// The sparse reward is read net of every `*_cost` term, and the env's `goal` flag wins
    /// where there is one: a dense humanoid step pays 5 for being healthy without being at
    /// the goal, and a sparse one at the goal can be net negative.
    #[test]
    fn sparse_reward_is_the_goal_flag_or_the_reward_net_of_costs() {
        // MountainCar: +100 at the flag less 0.1·a²; an ordinary step only costs
        assert!(reached_sparse(&step(99.9, vec![("ctrl_cost", -0.1)])));
        assert!(!reached_sparse(&step(-0.1, vec![("ctrl_cost", -0.1)])));
        // eq. A.30: the bonus of 1 less 0.1|a|
        assert!(reached_sparse(&step(0.9, vec![("ctrl_cost", -0.1)])));
        // the humanoid: two costs, and the goal flag decides
        let costs = |goal| vec![("ctrl_cost", -0.3), ("contact_cost", -0.2), ("goal", goal)];
        assert!(
            !reached_sparse(&step(4.5, costs(0.0))),
            "healthy is not the goal"
        );
        assert!(reached_sparse(&step(-0.5 + 1.0, costs(1.0))));
        assert!(reached_sparse(&step(-0.1, costs(1.0))));
    }
}
