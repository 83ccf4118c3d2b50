//! `apes explore CONFIG --prior PATH`: what an exported prior offers a transfer task to
//! explore with (issue 28). Each step samples the latent from πH0 on the gated history and
//! the action from πL (BC's, or KL-a's own πL0; the flat prior samples its action directly),
//! so the returns say whether acting from the prior alone ever reaches the task's reward,
//! which decides whether a transfer run can learn from a sparse one. `--actor pi` /
//! `pi-greedy` roll out BC's own π = πH πL instead (sampled, or the most likely latent and
//! the mean action as `apes bc` evaluates it): how π does on another task, and whether its
//! failures depend on the evaluation's greediness.
use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result};
use burn::prelude::Device;
use rand::rngs::StdRng;
use rand::SeedableRng;
use serde::Serialize;

use super::{env_of_config, input_now, returns};
use crate::apes::action_box;
use crate::apes::export::import;
use crate::apes::model::HierPolicy;
use crate::tensors::to_vec;

/// What acts in `apes explore`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ExploreActor {
    /// The prior: z from πH0 on the gated history, a from πL (or the flat prior's own a).
    Prior,
    /// BC's π: z from πH, a from πL, both sampled.
    Pi,
    /// BC's π as `apes bc` evaluates it: the most likely latent and tanh of πL's mean.
    PiGreedy,
}

/// One JSON line of `apes explore` (keys are an interface, see the README).
#[derive(Serialize)]
pub struct ExploreReport {
    /// The config whose env was rolled out.
    pub config: String,
    /// The prior's folder.
    pub prior: String,
    /// The prior's name (manifest).
    pub name: String,
    /// What acted (`prior`, `pi`, `pi-greedy`).
    pub actor: ExploreActor,
    /// Episodes.
    pub episodes: usize,
    /// Mean return of the prior's rollouts.
    pub return_mean: f64,
    /// Their standard deviation.
    pub return_std: f64,
    /// The fraction of episodes with any reward.
    pub rewarded_rate: f64,
    /// The fraction of episodes that earned the env's maximum return.
    pub success_rate: f64,
    /// The env's maximum return.
    pub max_return: f64,
    /// Per task (the env's label, e.g. CubeStack's cube order `0-2`): episodes and mean
    /// return; empty for an env with one task.
    pub by_task: BTreeMap<String, TaskReturn>,
    /// For `pi` and `pi-greedy`: greedy π's action errors on its own and on the expert's
    /// rollouts, overall and per phase of the expert's plan (`apes bc`'s `action_error`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub action_error: Vec<super::bc::ActionError>,
}

/// One task's share of an [`ExploreReport`].
#[derive(Serialize)]
pub struct TaskReturn {
    /// Episodes of this task.
    pub episodes: usize,
    /// Their mean return.
    pub return_mean: f64,
}

/// Rolls out the prior in `prior` (or, by `actor`, BC's π exported with it) on `config`'s env
/// for `episodes` episodes and prints an [`ExploreReport`].
pub fn explore(config: &Path, prior: &Path, episodes: usize, actor: ExploreActor) -> Result<i32> {
    let mut env = env_of_config(config)?;
    let device = Device::flex();
    let obs_dim = env.observation_space().dim();
    let bx = action_box(env.as_ref()).map_err(anyhow::Error::msg)?;
    let imported = import(prior, env.id(), obs_dim, &bx, &device)
        .with_context(|| format!("--prior {}", prior.display()))?;
    let m = &imported.manifest;
    let inputs = &m.model.inputs;
    let (prior_spec, low_spec) = (inputs.prior.clone(), inputs.low.clone());
    let p = &imported.prior;
    let pi = HierPolicy {
        high: imported.high.clone(),
        low: imported.low.clone(),
    };
    // the latent priors act through BC's πL, KL-a through its own πL0
    let hier = p.high.clone().map(|high| HierPolicy {
        high,
        low: p.low.clone().unwrap_or_else(|| imported.low.clone()),
    });
    let a_dim = bx.dim();
    let mut rng = StdRng::seed_from_u64(0);
    let mut tasks = Vec::new();
    let rets = returns(env.as_mut(), episodes, 0, |ep, env| {
        if ep.act.is_empty() {
            tasks.push(env.task());
        }
        if actor != ExploreActor::Prior {
            let x = input_now(&inputs.high, ep, obs_dim, a_dim, &device);
            let s = input_now(&low_spec, ep, obs_dim, a_dim, &device);
            let greedy = actor == ExploreActor::PiGreedy;
            return (pi.act(x, s, &bx, &mut rng, greedy).0, None, 0.0);
        }
        let x = input_now(&prior_spec, ep, obs_dim, a_dim, &device);
        let (gated, _) = p.gate(x, None);
        let a = match (&hier, &p.flat) {
            (Some(pi), _) => {
                let s = input_now(&low_spec, ep, obs_dim, a_dim, &device);
                pi.act(gated, s, &bx, &mut rng, false).0
            }
            (None, Some(flat)) => {
                let eps = crate::bbac::normal(&mut rng, 1, a_dim, &device);
                to_vec(flat.forward(gated).rsample_in(eps, &bx).0)
            }
            (None, None) => unreachable!("an imported prior has πH0 or a flat πL0"),
        };
        (a, None, 0.0)
    })
    .context("prior rollout")?;
    let (mean, std) = crate::plot::mean_std(&rets);
    let max_return = env.max_return();
    let share = |f: &dyn Fn(f64) -> bool| {
        rets.iter().filter(|r| f(**r)).count() as f64 / episodes.max(1) as f64
    };
    let mut by_task: BTreeMap<String, TaskReturn> = BTreeMap::new();
    for (task, r) in tasks.into_iter().zip(&rets).filter(|(t, _)| !t.is_empty()) {
        let e = by_task.entry(task).or_insert(TaskReturn {
            episodes: 0,
            return_mean: 0.0,
        });
        e.episodes += 1;
        e.return_mean += (r - e.return_mean) / e.episodes as f64;
    }
    let action_error = match actor {
        ExploreActor::Prior => Vec::new(),
        _ => super::bc::action_errors(
            env.as_mut(),
            &pi,
            [&inputs.high, &low_spec],
            &bx,
            &device,
            0,
            episodes.min(20),
        )?,
    };
    let report = ExploreReport {
        config: config.display().to_string(),
        prior: prior.display().to_string(),
        name: m.name.clone(),
        actor,
        episodes,
        return_mean: mean,
        return_std: std,
        rewarded_rate: share(&|r| r > 0.0),
        success_rate: share(&|r| r >= max_return - 1e-9),
        max_return,
        by_task,
        action_error,
    };
    println!("{}", serde_json::to_string(&report)?);
    Ok(0)
}
