//! The foundation demo (the main job until the MPC tracker lands): a MuJoCo cart-pole
//! swing-up by an energy-shaping controller and a MountainCarContinuous run by a bang-bang
//! policy, both drawn in rerun, then a small MLP dynamics model of MountainCar fitted with
//! Adam, with checkpoints, `--resume` and SIGINT handling: the plumbing every learner uses.
//!
//! Resume is exact: every random draw of training step `t` comes from an RNG seeded by
//! `(seed, t)`, and the checkpoint holds the model, Adam's moments and the step, so a resumed
//! run writes the same `metrics.csv` rows as an uninterrupted one.
use std::path::Path;

use anyhow::{bail, Context, Result};
use burn::module::Module;
use burn::nn::activation::ActivationConfig;
use burn::optim::{GradientsParams, ModuleOptimizer};
use envs::{Cartpole, CartpoleConfig, Env, MountainCarContinuous};
use models::{Mlp, MlpConfig};
use rand::{rngs::StdRng, Rng, SeedableRng};
use rerun::blueprint::{Blueprint, Horizontal, Spatial3DView, TimeSeriesView, Vertical};
use serde::{Deserialize, Serialize};

use crate::cli::{RunArgs, EXIT_DIVERGED, EXIT_INTERRUPTED};
use crate::config::{Checks, Validate};
use crate::device::Backend;
use crate::progress::{bar, stop_requested};
use crate::run::{
    load_parts, read_state, save_checkpoint, save_parts, write_state, Experiment, Metrics, Part,
    Run, Started,
};
use crate::tensors::{matrix, scalar};
use crate::viz::Viz;

/// Every setting of the demo run (`runs/demo/default.toml`).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemoConfig {
    /// Seeds env resets, the dataset, minibatches and burn's initialisation.
    pub seed: u64,
    /// burn backend.
    pub device: Backend,
    /// Scripted rollouts.
    pub rollout: RolloutConfig,
    /// Dynamics-model fit.
    pub model: ModelConfig,
}

/// Scripted rollouts drawn in rerun.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RolloutConfig {
    /// Cart-pole control steps (0.01 s each).
    pub cartpole_steps: usize,
    /// Cart-pole settings (reward, noise, episode length).
    pub cartpole: CartpoleConfig,
    /// MountainCar steps at most (the episode ends at the flag).
    pub mountaincar_steps: usize,
    /// Log a 3D frame every this many steps.
    pub draw_every: usize,
}

/// The MLP that predicts MountainCar's state change from (state, action).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Hidden widths.
    pub hidden: Vec<usize>,
    /// Adam learning rate.
    pub lr: f64,
    /// Adam epsilon (burn's default 1e-5; PyTorch's 1e-8).
    pub adam_eps: f32,
    /// Minibatch size.
    pub batch_size: usize,
    /// Gradient steps.
    pub steps: u64,
    /// Random transitions in the training set (another 20% are held out).
    pub dataset: usize,
    /// Write a metrics row every this many steps.
    pub eval_every: u64,
    /// Write a checkpoint every this many steps.
    pub checkpoint_every: u64,
    /// Keep checkpoints at multiples of this (the latest is always kept).
    pub keep_every: u64,
}

impl Validate for DemoConfig {
    fn validate(&self, c: &mut Checks) {
        c.section("rollout", |c| {
            c.range("cartpole_steps", self.rollout.cartpole_steps, 1, 100_000);
            c.range(
                "mountaincar_steps",
                self.rollout.mountaincar_steps,
                1,
                100_000,
            );
            c.at_least_one("draw_every", self.rollout.draw_every);
            c.section("cartpole", |c| {
                c.non_negative("init_noise", self.rollout.cartpole.init_noise);
                c.range(
                    "max_episode_steps",
                    self.rollout.cartpole.max_episode_steps,
                    1,
                    1_000_000,
                );
                c.range("frame_skip", self.rollout.cartpole.frame_skip, 1, 1000);
            });
        });
        c.section("model", |c| {
            let m = &self.model;
            c.widths("hidden", &m.hidden);
            c.range("lr", m.lr, 1e-8, 1.0);
            c.range("adam_eps", m.adam_eps, 1e-12, 1.0);
            c.range("batch_size", m.batch_size, 1, 1 << 16);
            c.range("steps", m.steps, 1, 100_000_000);
            c.range("dataset", m.dataset, m.batch_size.max(1), 100_000_000);
            c.at_least_one("eval_every", m.eval_every as usize);
            c.at_least_one("checkpoint_every", m.checkpoint_every as usize);
        });
    }
}

impl Experiment for DemoConfig {
    const NAME: &'static str = "demo";
    const APP_ID: &'static str = "embodied_demo";
    const DEFAULT_CONFIG: &'static str = "runs/demo/default.toml";
    fn device_mut(&mut self) -> Option<&mut Backend> {
        Some(&mut self.device)
    }
    /// The two scenes above, the learning curves below.
    fn blueprint(&self) -> Blueprint {
        let series =
            |title: &str, origin: &str| TimeSeriesView::new(title).with_origin(origin).into();
        crate::viz::layout(
            Vertical::new([
                Horizontal::new([
                    Spatial3DView::new("cart-pole")
                        .with_origin("world/cartpole")
                        .into(),
                    Spatial3DView::new("mountain car")
                        .with_origin("world/mountaincar")
                        .into(),
                ])
                .into(),
                Horizontal::new([
                    series("cart-pole cos θ", "charts/cartpole_cos_theta"),
                    series("cart-pole reward", "charts/cartpole_reward"),
                    series("mountain-car position (m)", "charts/mountaincar_position"),
                    series("dynamics model: training MSE", "losses"),
                    series("dynamics model: held-out MSE", "eval"),
                ])
                .into(),
            ]),
            "global_step",
        )
    }
}

/// `summary.json` of the demo; its keys are an interface (README "demo").
#[derive(Debug, Serialize)]
pub struct Summary {
    /// `demo`.
    pub experiment: &'static str,
    /// The run folder's name.
    pub run: String,
    /// The burn backend.
    pub device: &'static str,
    /// The resolved config.
    pub config: DemoConfig,
    /// Wall time of the run, including before a resume [s].
    pub wall_time_s: f64,
    /// The scripted cart-pole swing-up.
    pub cartpole: CartpoleRollout,
    /// The scripted MountainCar run.
    pub mountaincar: MountainCarRollout,
    /// The dynamics-model fit.
    pub dynamics_model: FitReport,
}

/// The scripted rollouts, kept in `rollouts.json` so a resumed run reports them too.
#[derive(Debug, Serialize, Deserialize)]
struct Rollouts {
    cartpole: CartpoleRollout,
    mountaincar: MountainCarRollout,
}

/// Runs the demo; returns the process exit code.
pub fn run(args: &RunArgs) -> Result<i32> {
    let Started {
        cfg,
        run,
        viz,
        resume_from,
    } = crate::run::start(args, &[], |cfg: &mut DemoConfig| {
        Ok(("cartpole+mountaincar".into(), cfg.seed))
    })?;
    let rollouts_file = run.path("rollouts.json");
    let rollouts = if resume_from.is_none() {
        let r = Rollouts {
            cartpole: cartpole_rollout(&cfg, &viz)?,
            mountaincar: mountaincar_rollout(&cfg, &viz)?,
        };
        crate::run::write_atomic(&rollouts_file, serde_json::to_string_pretty(&r)?.as_bytes())?;
        r
    } else {
        let text = std::fs::read_to_string(&rollouts_file)
            .with_context(|| format!("--resume: cannot read {}", rollouts_file.display()))?;
        serde_json::from_str(&text).with_context(|| {
            format!(
                "--resume: {} is not the demo's rollouts",
                rollouts_file.display()
            )
        })?
    };

    let fit = fit_dynamics(&cfg, &run, resume_from.as_deref(), &viz, args.stop_after)?;
    let rrd = viz.finish()?;
    println!("recording: {}", rrd.display());
    if fit.interrupted {
        println!(
            "interrupted at step {}: resume with --resume --out {}",
            fit.steps_done,
            run.dir.display()
        );
        return Ok(EXIT_INTERRUPTED);
    }
    let diverged_at = fit.diverged_at_step;
    run.write_summary(&Summary {
        experiment: DemoConfig::NAME,
        run: run.name.clone(),
        device: cfg.device.name(),
        wall_time_s: run.wall_time(),
        config: cfg,
        cartpole: rollouts.cartpole,
        mountaincar: rollouts.mountaincar,
        dynamics_model: fit,
    })?;
    match diverged_at {
        Some(s) => {
            eprintln!("training diverged at step {s} (loss is not finite); stopped cleanly");
            Ok(EXIT_DIVERGED)
        }
        None => {
            crate::plot::plot_runs(std::slice::from_ref(&run.dir), None)?;
            Ok(0)
        }
    }
}

/// Energy-shaping swing-up with a linear balancing law near the top (Åström & Furuta 2000).
fn swingup_action(obs: &[f32]) -> f32 {
    let (x, cos, sin, xd, thd) = (
        obs[0] as f64,
        obs[1] as f64,
        obs[2] as f64,
        obs[3] as f64,
        obs[4] as f64,
    );
    let theta = sin.atan2(cos);
    if cos > 0.85 {
        // linear state feedback around the upright (u pushes the cart under the pole)
        let u = 12.0 * theta + 2.5 * thd + 0.6 * x + 1.0 * xd;
        return u.clamp(-1.0, 1.0) as f32;
    }
    // pole energy relative to upright: I = m l^2 / 3 of a 1 m, 0.1 kg rod; m g l_c = 0.49
    let energy = 0.5 * (0.1 / 3.0) * thd * thd + 0.1 * 9.81 * 0.5 * (cos - 1.0);
    let pump = if thd.abs() < 1e-3 {
        1.0
    } else {
        -(0.0 - energy).signum() * (thd * cos).signum()
    };
    (0.8 * pump - 0.25 * x - 0.15 * xd).clamp(-1.0, 1.0) as f32
}

/// `summary.json["cartpole"]`.
#[derive(Debug, Serialize, Deserialize)]
pub struct CartpoleRollout {
    /// Return of the scripted swing-up.
    #[serde(rename = "return")]
    pub return_: f64,
    /// Steps run.
    pub steps: usize,
    /// Steps with cos θ > 0.95.
    pub upright_steps: usize,
    /// Largest cos θ reached.
    pub max_cos_theta: f32,
}

/// `summary.json["mountaincar"]`.
#[derive(Debug, Serialize, Deserialize)]
pub struct MountainCarRollout {
    /// Return of the bang-bang policy.
    #[serde(rename = "return")]
    pub return_: f64,
    /// Steps run.
    pub steps: usize,
    /// The car reached the flag.
    pub reached_goal: bool,
}

fn cartpole_rollout(cfg: &DemoConfig, viz: &Viz) -> Result<CartpoleRollout> {
    let mut env = Cartpole::new(cfg.rollout.cartpole.clone())?;
    let mut obs = env.reset(Some(cfg.seed))?;
    let rails: Vec<[f32; 3]> = vec![[-2.0, 0.0, 1.0], [2.0, 0.0, 1.0]];
    viz.line_strip("world/cartpole/rail", &rails, [90, 90, 90, 255], true)?;
    let (mut ret, mut upright, mut max_cos) = (0.0, 0usize, -1.0f32);
    let steps = cfg.rollout.cartpole_steps.min(env.max_episode_steps());
    let pb = bar(steps as u64, "cart-pole");
    for t in 0..steps {
        let a = swingup_action(&obs);
        let s = env.step(&[a])?;
        ret += s.reward;
        obs = s.obs;
        max_cos = max_cos.max(obs[1]);
        upright += (obs[1] > 0.95) as usize;
        if t % cfg.rollout.draw_every == 0 {
            viz.set_step("global_step", t as i64);
            let (x, cos, sin) = (obs[0], obs[1], obs[2]);
            viz.boxes(
                "world/cartpole/cart",
                &[[x, 0.0, 1.0]],
                &[[0.2, 0.15, 0.1]],
                &[[0.0, 0.0, 0.0, 1.0]],
                &[[180, 130, 80, 255]],
            )?;
            viz.capsules(
                "world/cartpole/pole",
                &[[x, 0.0, 1.0]],
                &[[x + sin, 0.0, 1.0 + cos]],
                &[0.045],
                &[[200, 150, 90, 255]],
            )?;
            viz.scalar("charts/cartpole_reward", s.reward)?;
            viz.scalar("charts/cartpole_cos_theta", cos as f64)?;
        }
        pb.inc(1);
        if t % 50 == 0 {
            pb.set_message(format!("return {ret:.2}"));
        }
        if s.truncated || s.terminated {
            break;
        }
    }
    pb.finish_and_clear();
    println!(
        "cart-pole: return {ret:.3} over {steps} steps, upright (cos θ > 0.95) for {upright} steps"
    );
    Ok(CartpoleRollout {
        return_: ret,
        steps,
        upright_steps: upright,
        max_cos_theta: max_cos,
    })
}

fn hill_height(x: f32) -> f32 {
    (3.0 * x).sin() * 0.45 + 0.55
}

fn mountaincar_rollout(cfg: &DemoConfig, viz: &Viz) -> Result<MountainCarRollout> {
    let mut env = MountainCarContinuous::new();
    let mut obs = env.reset(Some(cfg.seed))?;
    let hill: Vec<[f32; 3]> = (0..=100)
        .map(|i| -1.2 + 1.8 * i as f32 / 100.0)
        .map(|x| [x, 0.0, hill_height(x)])
        .collect();
    viz.line_strip("world/mountaincar/hill", &hill, [120, 120, 120, 255], true)?;
    viz.spheres(
        "world/mountaincar/flag",
        &[[0.45, 0.0, hill_height(0.45) + 0.05]],
        0.03,
        [40, 200, 40, 255],
    )?;
    let (mut ret, mut reached, mut steps) = (0.0, false, 0);
    let pb = bar(cfg.rollout.mountaincar_steps as u64, "mountaincar");
    for t in 0..cfg.rollout.mountaincar_steps {
        // push along the velocity: pumps energy until the car clears the right hill
        let a = if obs[1] >= 0.0 { 1.0 } else { -1.0 };
        let s = env.step(&[a])?;
        ret += s.reward;
        obs = s.obs;
        steps = t + 1;
        if t % cfg.rollout.draw_every == 0 || s.terminated {
            viz.set_step("global_step", t as i64);
            viz.spheres(
                "world/mountaincar/car",
                &[[obs[0], 0.0, hill_height(obs[0]) + 0.03]],
                0.04,
                [220, 60, 60, 255],
            )?;
            viz.scalar("charts/mountaincar_position", obs[0] as f64)?;
        }
        pb.inc(1);
        if s.terminated || s.truncated {
            reached = s.terminated;
            break;
        }
    }
    pb.finish_and_clear();
    println!("mountaincar: return {ret:.3} in {steps} steps, reached the flag: {reached}");
    Ok(MountainCarRollout {
        return_: ret,
        steps,
        reached_goal: reached,
    })
}

/// What the dynamics fit reports in `summary.json["dynamics_model"]`.
#[derive(Debug, Serialize)]
pub struct FitReport {
    /// Steps completed (including those before a resume).
    pub steps_done: u64,
    /// Last minibatch MSE.
    pub final_train_loss: f64,
    /// Last held-out MSE.
    pub final_eval_loss: f64,
    /// Held-out MSE of predicting no change (the baseline the model must beat).
    pub zero_change_eval_loss: f64,
    /// First step whose loss was NaN or inf.
    pub diverged_at_step: Option<u64>,
    /// Stopped by SIGINT or `--stop-after`.
    #[serde(skip)]
    pub interrupted: bool,
}

/// `(inputs [n, 3], targets [n, 2])` of random MountainCar transitions, normalised:
/// position and velocity scaled to [-1, 1], the state change scaled by its range. States are
/// drawn away from the walls (x in [-1.1, 0.5]): the inelastic wall stop makes velocity changes
/// there 20x larger than anywhere else, which would dominate the MSE of so small a demo.
fn dataset(seed: u64, n: usize) -> (Vec<f32>, Vec<f32>) {
    let mut rng = StdRng::seed_from_u64(seed ^ 0x5eed_da7a);
    let (mut x, mut y) = (Vec::with_capacity(n * 3), Vec::with_capacity(n * 2));
    for _ in 0..n {
        let s = [
            rng.random_range(-1.1f32..0.5),
            rng.random_range(-0.07f32..0.07),
        ];
        let a: f32 = rng.random_range(-1.0..1.0);
        let (s2, _, _) = MountainCarContinuous::transition(s, a);
        x.extend_from_slice(&[(s[0] + 0.3) / 0.9, s[1] / 0.07, a]);
        y.extend_from_slice(&[(s2[0] - s[0]) / 0.07, (s2[1] - s[1]) / 0.004]);
    }
    (x, y)
}

/// What a checkpoint of the fit holds: the model and Adam's moments.
fn parts<'a>(model: &'a mut Mlp, optim: &'a mut ModuleOptimizer) -> Vec<Part<'a>> {
    vec![
        Part::module("model", model),
        Part::optimizer("optim", optim),
    ]
}

/// The fit's loop state at a checkpoint.
#[derive(Serialize, Deserialize)]
struct FitState {
    step: u64,
    wall_time_s: f64,
    /// The last losses, so that resuming a finished run reports them (TOML has no NaN:
    /// absent before the first step; older checkpoints lack them).
    #[serde(default)]
    train_loss: Option<f64>,
    #[serde(default)]
    eval_loss: Option<f64>,
}

fn fit_dynamics(
    cfg: &DemoConfig,
    run: &Run,
    resume: Option<&Path>,
    viz: &Viz,
    stop_after: Option<u64>,
) -> Result<FitReport> {
    let m = &cfg.model;
    let device = cfg.device.autodiff();
    device.seed(cfg.seed);
    let mut model: Mlp = MlpConfig::new(3, 2)
        .with_hidden(m.hidden.clone())
        .with_activation(ActivationConfig::Relu)
        .init(&device);
    let mut optim: ModuleOptimizer = models::adam(m.adam_eps);
    let mut start = 0u64;
    let mut last = (f64::NAN, f64::NAN);
    if let Some(ck) = resume {
        load_parts(parts(&mut model, &mut optim), ck)?;
        let state = read_state::<FitState>(ck)?;
        start = state.step;
        last = (
            state.train_loss.unwrap_or(f64::NAN),
            state.eval_loss.unwrap_or(f64::NAN),
        );
        println!("resuming from {} (step {start})", ck.display());
    }
    let mut metrics = Metrics::open(&run.dir, resume.map(|_| start))?;

    let n_eval = (m.dataset / 5).max(1);
    let (xs, ys) = dataset(cfg.seed, m.dataset + n_eval);
    let (x_train, x_eval) = xs.split_at(m.dataset * 3);
    let (y_train, y_eval) = ys.split_at(m.dataset * 2);
    let eval_device = device.clone().without_autodiff();
    let xe = matrix(x_eval.to_vec(), n_eval, 3, &eval_device);
    let ye = matrix(y_eval.to_vec(), n_eval, 2, &eval_device);
    let zero_change = scalar(ye.clone().square().mean());

    let mut report = FitReport {
        steps_done: start,
        final_train_loss: last.0,
        final_eval_loss: last.1,
        zero_change_eval_loss: zero_change,
        diverged_at_step: None,
        interrupted: false,
    };
    let pb = bar(m.steps, "dynamics fit");
    pb.set_position(start);
    let (mut bx, mut by) = (vec![0f32; m.batch_size * 3], vec![0f32; m.batch_size * 2]);
    for step in start + 1..=m.steps {
        // minibatch: the RNG is a function of (seed, step), which makes --resume exact
        let mut rng = StdRng::seed_from_u64(cfg.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ step);
        for b in 0..m.batch_size {
            let i = rng.random_range(0..m.dataset);
            bx[b * 3..b * 3 + 3].copy_from_slice(&x_train[i * 3..i * 3 + 3]);
            by[b * 2..b * 2 + 2].copy_from_slice(&y_train[i * 2..i * 2 + 2]);
        }
        let x = matrix(bx.clone(), m.batch_size, 3, &device);
        let y = matrix(by.clone(), m.batch_size, 2, &device);
        let loss = (model.forward(x) - y).square().mean();
        let loss_value = scalar(loss.clone().detach());
        if !loss_value.is_finite() {
            report.diverged_at_step = Some(step);
            break;
        }
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(m.lr, model, grads);
        report.steps_done = step;
        report.final_train_loss = loss_value;
        pb.inc(1);

        if step % m.eval_every == 0 || step == m.steps {
            let eval = scalar(
                (model.valid().forward(xe.clone()) - ye.clone())
                    .square()
                    .mean(),
            );
            report.final_eval_loss = eval;
            metrics.row(
                step,
                run.wall_time(),
                &[("losses/train_mse", loss_value), ("eval/mse", eval)],
            )?;
            viz.set_step("global_step", step as i64);
            viz.scalar("losses/train_mse", loss_value)?;
            viz.scalar("eval/mse", eval)?;
            pb.set_message(format!("loss {loss_value:.2e} eval {eval:.2e}"));
        }
        let interrupted = stop_requested() || stop_after == Some(step);
        if step % m.checkpoint_every == 0 || step == m.steps || interrupted {
            metrics.flush()?;
            save_checkpoint(&run.dir, step, m.keep_every, |d| {
                let finite = |x: f64| x.is_finite().then_some(x);
                let state = FitState {
                    step,
                    wall_time_s: run.wall_time(),
                    train_loss: finite(report.final_train_loss),
                    eval_loss: finite(report.final_eval_loss),
                };
                save_parts(parts(&mut model, &mut optim), d)?;
                write_state(d, &state)
            })?;
        }
        if interrupted {
            report.interrupted = true;
            break;
        }
    }
    pb.finish_and_clear();
    metrics.flush()?;
    if report.steps_done == 0 && report.diverged_at_step.is_none() && !report.interrupted {
        bail!("dynamics fit ran no step (model.steps <= the checkpoint's step?)");
    }
    if report.diverged_at_step.is_none() && !report.interrupted {
        println!(
            "dynamics model: train MSE {:.3e}, held-out MSE {:.3e} (predicting no change: {:.3e})",
            report.final_train_loss, report.final_eval_loss, zero_change
        );
    }
    Ok(report)
}
