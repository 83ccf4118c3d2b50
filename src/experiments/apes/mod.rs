//! The `apes` binary's jobs (thesis chapter 4 on its controlled domain): `bc` trains one
//! policy per seed by behavioural cloning with DAgger and distils and exports every prior
//! ([`bc`]); `transfer` trains a variant of table B.2 on a transfer task by KL-regularised RL
//! from an exported prior ([`transfer`]); `expert` rolls out the expert; `report` turns run
//! folders into tables 4.2–4.4 ([`report`]).
//!
//! Runs go to `runs/out/apes_bc/` and `runs/out/apes_transfer/`; both record to the rerun
//! application `embodied_apes` (layouts `rerun_blueprints/apes_bc.rbl`, `apes_transfer.rbl`).
pub mod bc;
pub mod explore;
pub mod report;
pub mod transfer;

use anyhow::{Context, Result};
use burn::prelude::*;
use rand::rngs::StdRng;
use rand::SeedableRng;
use rerun::blueprint::{
    BarChartView, Blueprint, Horizontal, Spatial2DView, Spatial3DView, TimeSeriesView, Vertical,
};
use serde::Serialize;

use crate::apes::episodes::Episode;
use crate::apes::inputs::InputSpec;
use crate::apes::transfer::Actor;
use crate::apes::{EnvConfig, ExpertEnv};
use crate::tensors::{matrix, to_vec};
use crate::viz::Viz;

/// The rerun application of both stages.
pub const APP_ID: &str = "embodied_apes";

/// The BC layout: the learned mask (figure 4.4, its columns labelled), the per-step latent
/// histograms of πH and of the latent-level priors along a greedy rollout (figure B.2) and,
/// for a domain with a 3-D scene (CubeStack), that rollout's scene; below, one quantity per
/// plot: the losses, the KL to each prior, each prior's mask density ρ(m), the KLs of π's own
/// regularisers, the saturated labels and the update count. Opens at the last episode, where the final results are.
pub fn bc_blueprint(priors: &[String], scene: bool) -> Blueprint {
    let mut top = vec![
        Spatial2DView::new("learned mask (white = kept; figure 4.4)")
            .with_origin("bc/mask")
            .into(),
        BarChartView::new("πH(z | x_k), last rollout step")
            .with_origin("rollout/pi_h")
            .into(),
        BarChartView::new("πH0(z | IGF(x)), last rollout step")
            .with_origin("rollout/pi_h0")
            .into(),
    ];
    if scene {
        top.push(
            Spatial3DView::new("rollout scene and paths (figure 4.6)")
                .with_origin("rollout/scene")
                .into(),
        );
    }
    let per_prior = |stat: &str| -> Vec<String> {
        priors
            .iter()
            .map(|p| format!("+ $origin/{stat}_{p}/**"))
            .collect()
    };
    crate::viz::layout(
        Vertical::new([
            Horizontal::new(top).into(),
            Horizontal::new([
                TimeSeriesView::new("BC loss and NLL (nats)")
                    .with_origin("losses")
                    .with_contents(["+ $origin/total/**", "+ $origin/nll/**"])
                    .into(),
                TimeSeriesView::new("KL(π ‖ prior) per prior (nats)")
                    .with_origin("charts")
                    .with_contents(per_prior("kl"))
                    .into(),
                TimeSeriesView::new("mask density ρ(m) per prior")
                    .with_origin("charts")
                    .with_contents(per_prior("rho"))
                    .into(),
            ])
            .into(),
            Horizontal::new([
                TimeSeriesView::new("KL of π's regularisers z_u, a_u (nats)")
                    .with_origin("charts")
                    .with_contents(["+ $origin/kl_zu/**", "+ $origin/kl_au/**"])
                    .into(),
                TimeSeriesView::new("NLL on saturated labels (nats)")
                    .with_origin("losses/nll_saturated")
                    .into(),
                TimeSeriesView::new("saturated labels (fraction of steps)")
                    .with_origin("charts/saturated_labels")
                    .into(),
                TimeSeriesView::new("gradient updates (count)")
                    .with_origin("charts/updates")
                    .into(),
            ])
            .into(),
        ]),
        "episode",
    )
}

/// The transfer layout: returns (and, for a variant with a trained prior, the KL to it)
/// above, the learner's losses and statistics below, one quantity per plot, at the last
/// evaluation.
pub fn transfer_blueprint(kl_to_prior: bool) -> Blueprint {
    let series = |title: &str, origin: &str| TimeSeriesView::new(title).with_origin(origin).into();
    let mut top = vec![
        series("evaluation return", "eval/return"),
        series("episode return (training)", "charts/episodic_return"),
    ];
    if kl_to_prior {
        top.push(series("KL to the prior (nats)", "charts/kl_prior"));
    }
    crate::viz::layout(
        Vertical::new([
            Horizontal::new(top).into(),
            Horizontal::new([
                series("critic loss", "losses/critic"),
                series("policy loss", "losses/policy"),
                series("Retrace target Q", "charts/q_target"),
                series("Retrace trace c (mean)", "charts/trace"),
            ])
            .into(),
        ]),
        "global_step",
    )
}

/// Figure 4.6 for envs with a 3D scene ([`ExpertEnv::scene`]): the scene at every step of a
/// rollout (timeline `rollout_step`), then each track's whole path, dotted for the end
/// effector and dashed for objects, with a labelled marker where it ended.
pub struct SceneLog {
    path: String,
    tracks: Vec<(crate::apes::Track, Vec<[f32; 3]>)>,
}

impl SceneLog {
    /// A log under `path` (e.g. `rollout/scene/seed_0`).
    pub fn new(path: String) -> Self {
        Self {
            path,
            tracks: Vec::new(),
        }
    }

    /// Draws `env`'s scene now and extends the paths.
    pub fn step(&mut self, viz: &Viz, env: &dyn ExpertEnv) -> Result<()> {
        let Some((sim, tracks)) = env.scene() else {
            return Ok(());
        };
        crate::viz::log_geoms(viz, sim, &format!("{}/geoms", self.path), None)?;
        for t in tracks {
            let p = t.pos.map(|v| v as f32);
            match self.tracks.iter_mut().find(|(u, _)| u.name == t.name) {
                Some((_, pts)) => pts.push(p),
                None => self.tracks.push((t, vec![p])),
            }
        }
        Ok(())
    }

    /// The tracks so far and their paths.
    pub fn tracks(&self) -> &[(crate::apes::Track, Vec<[f32; 3]>)] {
        &self.tracks
    }

    /// Logs the paths (static: they stand beside every step of the rollout) and, when there
    /// are any, draws them as the PNG `png` too.
    pub fn finish(self, viz: &Viz, png: &std::path::Path, title: &str) -> Result<()> {
        if self.tracks.is_empty() {
            return Ok(());
        }
        let panels: Vec<crate::plot::PathTrack> = self
            .tracks
            .iter()
            .map(|(t, pts)| crate::plot::PathTrack {
                name: &t.name,
                rgba: t.rgba,
                dashed: t.dashed,
                points: pts,
            })
            .collect();
        crate::plot::paths_panels(png, title, &panels)?;
        let rec = viz.rec();
        for (i, (t, pts)) in self.tracks.iter().enumerate() {
            let base = format!("{}/paths/track_{i}", self.path);
            let c = rerun::Color::from_unmultiplied_rgba(t.rgba[0], t.rgba[1], t.rgba[2], 255);
            if t.dashed {
                let dashes: Vec<Vec<[f32; 3]>> =
                    pts.windows(2).step_by(2).map(<[_]>::to_vec).collect();
                rec.log_static(
                    format!("{base}/path"),
                    &rerun::LineStrips3D::new(dashes)
                        .with_colors([c])
                        .with_radii([0.002]),
                )?;
            } else {
                rec.log_static(
                    format!("{base}/path"),
                    &rerun::Points3D::new(pts.iter().copied())
                        .with_colors([c])
                        .with_radii([0.003]),
                )?;
            }
            if let Some(&end) = pts.last() {
                rec.log_static(
                    format!("{base}/end"),
                    &rerun::Points3D::new([end])
                        .with_colors([c])
                        .with_radii([0.01])
                        .with_labels([t.name.as_str()]),
                )?;
            }
        }
        Ok(())
    }
}

/// How one seed's training ended.
pub enum Ended<T> {
    /// Trained to the end.
    Done(T),
    /// Stopped by SIGINT or `--stop-after` after checkpointing.
    Interrupted,
    /// A loss became non-finite at this episode.
    Diverged(u64),
}

/// Trains the seeds in turn (`train(seed, seed folder)`), each resuming from its own folder.
/// The run-level checkpoint `--resume` looks for is written before each seed starts, so a
/// run killed at any point (SIGKILL, a lost node) resumes: the seed's own latest checkpoint
/// says where, and a seed killed before its first one starts again from scratch. Returns
/// every seed's outcome, or the exit code to stop with.
pub fn each_seed<T>(
    run: &crate::run::Run,
    seeds: &[u64],
    stage: &str,
    mut train: impl FnMut(u64, &std::path::Path) -> Result<Ended<T>>,
) -> Result<std::result::Result<Vec<T>, i32>> {
    let mut done = Vec::new();
    for (k, &seed) in seeds.iter().enumerate() {
        crate::run::save_checkpoint(&run.dir, k as u64, 0, |d| {
            crate::run::write_state(d, &RunMarker { seed_index: k })
        })?;
        match train(seed, &run.dir.join(format!("seed_{seed}")))? {
            Ended::Done(t) => done.push(t),
            Ended::Interrupted => {
                println!(
                    "interrupted: resume with --resume --out {}",
                    run.dir.display()
                );
                return Ok(Err(crate::cli::EXIT_INTERRUPTED));
            }
            Ended::Diverged(e) => {
                eprintln!("seed {seed}: {stage} diverged (non-finite loss) at episode {e}");
                return Ok(Err(crate::cli::EXIT_DIVERGED));
            }
        }
    }
    Ok(Ok(done))
}

/// `<run>/plots/<column>.png`: every `metrics.csv` column, mean ± std over the seeds' folders.
/// A plot that cannot be drawn is reported and does not fail the run.
pub fn plot_seeds(run: &crate::run::Run, seeds: &[u64]) {
    let dirs: Vec<_> = seeds
        .iter()
        .map(|s| run.dir.join(format!("seed_{s}")))
        .collect();
    if let Err(e) = crate::plot::plot_runs(&dirs, Some(&run.path("plots"))) {
        eprintln!("plots: {e}");
    }
}

/// The run-level checkpoint of a multi-seed run (each seed keeps its own in `seed_<s>/`):
/// what `--resume` finds first.
#[derive(Serialize, serde::Deserialize)]
pub struct RunMarker {
    /// The seed being trained when the run stopped.
    pub seed_index: usize,
}

/// The RNG of episode `e` of a seed (collection, the updates after it): a resumed run draws
/// exactly what an uninterrupted one would.
pub fn episode_rng(seed: u64, e: u64) -> StdRng {
    StdRng::seed_from_u64(
        seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ e.wrapping_mul(0xD1B5_4A32_D192_ED03),
    )
}

/// What an acting rule returns at one step: the executed action, the expert's label (BC),
/// and `log b(a|x)` of the executed action.
pub type Choice = (Vec<f32>, Option<Vec<f32>>, f32);

/// Runs one episode with `choose(episode so far, env)`; the episode holds `x_0..x_t` and
/// `a_0..a_{t−1}` when step t is chosen.
pub fn run_episode(
    env: &mut dyn ExpertEnv,
    seed: u64,
    mut choose: impl FnMut(&Episode, &dyn ExpertEnv) -> Choice,
) -> Result<Episode> {
    let mut ep = Episode {
        obs: env.reset(Some(seed))?,
        ..Episode::default()
    };
    loop {
        let (a, label, log_b) = choose(&ep, &*env);
        let s = env.step(&a)?;
        ep.act.extend_from_slice(&a);
        if let Some(l) = label {
            ep.label.extend(l);
        }
        ep.reward.push(s.reward as f32);
        ep.log_behaviour.push(log_b);
        ep.obs.extend_from_slice(&s.obs);
        if s.terminated || s.truncated {
            ep.terminated = s.terminated;
            return Ok(ep);
        }
    }
}

/// A short name for every observation entry of the env `env_id` (figure axes); `o<i>` for an
/// env without names.
pub fn observation_names(env_id: &str, obs_dim: usize) -> Vec<String> {
    let names = match env_id {
        "CorridorMaze" => envs::CorridorMaze::observation_names(),
        "CubeStack" => envs::CubeStack::observation_names(),
        _ => Vec::new(),
    };
    (0..obs_dim)
        .map(|i| names.get(i).cloned().unwrap_or_else(|| format!("o{i}")))
        .collect()
}

/// Figure 4.4's axes for a prior's history mask: a column per input element of a slot (each
/// observation entry, then the action taken before it) and a row per history slot, oldest
/// first (`t-19` … `t`).
pub fn mask_labels(env_id: &str, spec: &InputSpec, a_dim: usize) -> (Vec<String>, Vec<String>) {
    let obs_dim = spec.slot_obs.iter().map(|&[_, b]| b).max().unwrap_or(0);
    let names = observation_names(env_id, obs_dim);
    let mut columns: Vec<String> = spec
        .slot_obs
        .iter()
        .flat_map(|&[a, b]| names[a..b].to_vec())
        .collect();
    if spec.slot_action {
        columns.extend((0..a_dim).map(|j| match a_dim {
            1 => "a(t-1)".to_string(),
            _ => format!("a{j}(t-1)"),
        }));
    }
    let h = spec.slots;
    let rows = (0..h)
        .map(|r| match h - 1 - r {
            0 => "t".to_string(),
            back => format!("t-{back}"),
        })
        .collect();
    (columns, rows)
}

/// Figure 4.4 as a PNG: the history part of `mask` (over `spec`'s slots) as an image, one row
/// per slot (oldest on top, labelled `t-19` … `t`), one column per slot entry (labelled with
/// the observation entry's name or `a<j>(t-1)`), black = masked, `ρ(m)` in the title.
pub fn mask_png(
    path: &std::path::Path,
    title: &str,
    env_id: &str,
    mask: &[f32],
    spec: &InputSpec,
    a_dim: usize,
) -> Result<()> {
    let (w, h) = (spec.slot_width(a_dim), spec.slots);
    if mask.len() != spec.width(a_dim) {
        anyhow::bail!(
            "{}: a mask of {} entries for an input of {}",
            path.display(),
            mask.len(),
            spec.width(a_dim)
        );
    }
    let body = &mask[spec.current_width()..];
    let (columns, rows) = mask_labels(env_id, spec, a_dim);
    let panel = crate::plot::GrayPanel::new(env_id, body.to_vec(), w, h).labelled(columns, rows);
    crate::plot::gray_panels(
        path,
        &format!(
            "{title} (row = history slot, oldest on top; black = masked; ρ = {:.2})",
            models::density(mask)
        ),
        &[panel],
    )
}

/// The `[1, width]` input of `spec` at the episode's current step.
pub fn input_now(
    spec: &InputSpec,
    ep: &Episode,
    obs_dim: usize,
    act_dim: usize,
    device: &Device,
) -> Tensor<2> {
    let t = ep.obs.len() / obs_dim - 1;
    let mut v = Vec::with_capacity(spec.width(act_dim));
    spec.fill(&ep.obs, &ep.act, t, obs_dim, act_dim, &mut v);
    let w = v.len();
    matrix(v, 1, w, device)
}

/// `actor`'s action at the episode's current step and its log-density.
#[allow(clippy::too_many_arguments)]
pub fn act(
    actor: &Actor,
    specs: &[InputSpec; 3],
    ep: &Episode,
    obs_dim: usize,
    bx: &models::ActionBox,
    rng: &mut StdRng,
    greedy: bool,
    device: &Device,
) -> (Vec<f32>, f32) {
    let a_dim = bx.dim();
    let x = input_now(&specs[0], ep, obs_dim, a_dim, device);
    match actor {
        Actor::Hier(pi) => {
            let s = input_now(&specs[1], ep, obs_dim, a_dim, device);
            pi.act(x, s, bx, rng, greedy)
        }
        Actor::Flat(f) => {
            let dist = f.forward(x);
            if greedy {
                let a = dist.mode_in(bx);
                let lp = dist.log_prob_in(a.clone(), bx).into_scalar::<f32>();
                (to_vec(a), lp)
            } else {
                let (a, lp) = dist.rsample_in(crate::bbac::normal(rng, 1, a_dim, device), bx);
                (to_vec(a), lp.into_scalar::<f32>())
            }
        }
    }
}

/// The expert's mean return over `episodes` episodes of `env`.
pub fn expert_return(env: &mut dyn ExpertEnv, episodes: usize) -> Result<f64> {
    let mut rng = episode_rng(0, u64::MAX);
    mean_return(env, episodes, 1, |_, e| {
        (e.expert_action(&mut rng), None, 0.0)
    })
    .map(|r| r.0)
}

/// The env of a config, with every module input checked against its observation (an error
/// names `config` and the key): the prologue both stages share. Returns the env.
pub fn checked_env(
    env: &EnvConfig,
    inputs: &crate::apes::model::Inputs,
    config: &std::path::Path,
) -> Result<Box<dyn ExpertEnv>> {
    let env = env.make().map_err(anyhow::Error::msg)?;
    let obs_dim = env.observation_space().dim();
    for (key, spec) in [
        ("high", &inputs.high),
        ("low", &inputs.low),
        ("prior", &inputs.prior),
    ] {
        if let Some(why) = spec.problem(obs_dim) {
            anyhow::bail!(crate::config::ConfigError::Field {
                path: config.to_path_buf(),
                key: format!("model.inputs.{key}"),
                message: format!("{why} (env {})", env.id()),
            });
        }
    }
    Ok(env)
}

/// Mean and standard deviation of the returns of `episodes` rollouts of `choose`.
pub fn mean_return(
    env: &mut dyn ExpertEnv,
    episodes: usize,
    seed: u64,
    choose: impl FnMut(&Episode, &dyn ExpertEnv) -> Choice,
) -> Result<(f64, f64)> {
    Ok(crate::plot::mean_std(&returns(
        env, episodes, seed, choose,
    )?))
}

/// The returns of `episodes` episodes, seeded as [`mean_return`] seeds them.
pub fn returns(
    env: &mut dyn ExpertEnv,
    episodes: usize,
    seed: u64,
    mut choose: impl FnMut(&Episode, &dyn ExpertEnv) -> Choice,
) -> Result<Vec<f64>> {
    (0..episodes)
        .map(|i| run_episode(env, seed ^ (i as u64) << 16, &mut choose).map(|e| e.total_reward()))
        .collect()
}

/// `apes expert CONFIG`: the expert's mean return over `episodes` episodes on the config's
/// `[env]` (any APES config).
#[derive(Serialize)]
pub struct ExpertReport {
    /// The config read.
    pub config: String,
    /// Mean return.
    pub return_mean: f64,
    /// Its standard deviation.
    pub return_std: f64,
    /// The env's maximum return.
    pub max_return: f64,
    /// Episodes.
    pub episodes: usize,
    /// The fraction of episodes that earned the maximum return (CubeStack: every cube stacked).
    pub expert_success_rate: f64,
    /// `return_mean` again, under the name the CubeStack tables read.
    pub expert_return_mean: f64,
}

/// The env of any APES config's `[env]` table (an error names the file and the key).
pub fn env_of_config(path: &std::path::Path) -> Result<Box<dyn ExpertEnv>> {
    let text = std::fs::read_to_string(path).map_err(|e| crate::config::ConfigError::Io {
        path: path.into(),
        reason: e.to_string(),
    })?;
    let table: toml::Table =
        toml::from_str(&text).map_err(|e| crate::config::ConfigError::Syntax {
            path: path.into(),
            message: e.to_string(),
        })?;
    let field = |message: String| crate::config::ConfigError::Field {
        path: path.into(),
        key: "env".into(),
        message,
    };
    let env_cfg: EnvConfig = table
        .get("env")
        .cloned()
        .ok_or_else(|| {
            field("missing: expected an [env.<domain>] table, e.g. [env.corridor_maze]".into())
        })?
        .try_into()
        .map_err(|e: toml::de::Error| field(e.to_string()))?;
    Ok(env_cfg.make().map_err(field)?)
}

/// Runs the expert of `path`'s env and prints an [`ExpertReport`] as one JSON line.
pub fn expert(path: &std::path::Path, episodes: usize) -> Result<i32> {
    let mut env = env_of_config(path)?;
    let mut rng = StdRng::seed_from_u64(0);
    let rets = returns(env.as_mut(), episodes, 0, |_, env| {
        let a = env.expert_action(&mut rng);
        (a, None, 0.0)
    })
    .context("expert rollout")?;
    let (m, s) = crate::plot::mean_std(&rets);
    let max_return = env.max_return();
    let wins = rets.iter().filter(|&&r| r >= max_return - 1e-9).count();
    let report = ExpertReport {
        config: path.display().to_string(),
        return_mean: m,
        return_std: s,
        max_return,
        episodes,
        expert_success_rate: wins as f64 / episodes.max(1) as f64,
        expert_return_mean: m,
    };
    println!("{}", serde_json::to_string(&report)?);
    Ok(0)
}
