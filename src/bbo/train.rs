//! The one training loop every method runs: build the value network (seeded Glorot init),
//! then per training step sample minibatches and apply the method's update; every
//! `eval_every` steps measure `RMSE(V̂, V^π)` on the evaluation states. A method whose RMSE
//! becomes non-finite or exceeds `divergence_factor ×` its initial RMSE is stopped and
//! reported as diverged at that step; the caller goes on with the other methods.
use std::time::Instant;

use burn::nn::activation::ActivationConfig;
use burn::prelude::*;
use envs::policy_eval::{tsitsiklis, EvalSet, Transitions};
use indicatif::ProgressBar;
use rand::{rngs::StdRng, SeedableRng};
use serde::Serialize;

use super::direct_bbo::{self, DirectBbo, DirectBboSettings};
use super::gradient_bbo::{self, GradientBbo, GradientBboSettings};
use super::tdc::{self, GradientTd, Tdc, TdcSettings};
use super::value_net::{ValueNet, ValueNetConfig};
use super::{Algorithm, Batch, MethodConfig};
use crate::tensors::matrix;

/// Settings shared by every method of one comparison.
#[derive(Clone, Debug)]
pub struct TrainSettings {
    /// Training steps (slow/upper-level steps for gradient BBO).
    pub steps: u64,
    /// Measure RMSE every this many steps (and at step 0).
    pub eval_every: u64,
    /// Minibatch size (A.2.2: 512).
    pub batch_size: usize,
    /// Discount (A.2.2: 0.98; the triangle: 0.9).
    pub gamma: f64,
    /// Hidden units of the value network.
    pub hidden: usize,
    /// Diverged when RMSE > this × the initial RMSE (or not finite).
    pub divergence_factor: f64,
}

/// The outcome of one method on one seed.
#[derive(Clone, Debug, Serialize)]
pub struct SeedRun {
    /// The seed.
    pub seed: u64,
    /// `(step, rmse)` at every evaluation.
    pub curve: Vec<(u64, f64)>,
    /// First evaluated step where the RMSE crossed the bound.
    pub diverged_at_step: Option<u64>,
    /// The last finite RMSE before stopping.
    pub final_rmse: f64,
    /// Training steps done.
    pub steps_done: u64,
    /// Wall time of the training loop [s].
    pub wall_s: f64,
    /// Stopped by SIGINT.
    pub interrupted: bool,
}

impl SeedRun {
    fn new(seed: u64) -> Self {
        Self {
            seed,
            curve: vec![],
            diverged_at_step: None,
            final_rmse: f64::NAN,
            steps_done: 0,
            wall_s: 0.0,
            interrupted: false,
        }
    }
    /// Records an evaluation; returns true when the run must stop (diverged).
    fn record(&mut self, step: u64, rmse: f64, factor: f64) -> bool {
        let start = self.curve.first().map(|c| c.1).unwrap_or(rmse);
        self.curve.push((step, rmse));
        if !rmse.is_finite() || rmse > factor * start {
            self.diverged_at_step = Some(step);
            return true;
        }
        self.final_rmse = rmse;
        false
    }
}

/// A method's learner on a neural network.
pub enum Learner {
    /// [`GradientBbo`].
    Gradient(GradientBbo),
    /// [`DirectBbo`] (also TD(0)).
    Direct(DirectBbo),
    /// [`Tdc`] (TDC or GTD2).
    GradTd(Tdc),
}

fn req(v: Option<f64>, key: &str) -> f64 {
    v.unwrap_or_else(|| panic!("method config validated: `{key}` present"))
}

impl Learner {
    /// The learner of `m`, starting from `init` (validated config: required keys present).
    pub fn new(m: &MethodConfig, init: ValueNet, gamma: f64) -> Self {
        match m.algorithm {
            Algorithm::GradientBbo => {
                Learner::Gradient(GradientBbo::new(init, gradient_settings(m, gamma)))
            }
            Algorithm::DirectBbo | Algorithm::Td0 => {
                Learner::Direct(DirectBbo::new(init, direct_settings(m, gamma)))
            }
            Algorithm::Tdc => {
                Learner::GradTd(Tdc::new(init, GradientTd::Tdc, tdc_settings(m, gamma)))
            }
            Algorithm::Gtd2 => {
                Learner::GradTd(Tdc::new(init, GradientTd::Gtd2, tdc_settings(m, gamma)))
            }
        }
    }
    /// One training step.
    pub fn update(&mut self, sample: &mut dyn FnMut() -> Batch) -> f64 {
        match self {
            Learner::Gradient(l) => l.update(sample),
            Learner::Direct(l) => l.update(sample),
            Learner::GradTd(l) => l.update(sample),
        }
    }
    /// The current value estimate.
    pub fn value(&self) -> &ValueNet {
        match self {
            Learner::Gradient(l) => l.value(),
            Learner::Direct(l) => l.value(),
            Learner::GradTd(l) => l.value(),
        }
    }
}

/// Gradient BBO's settings from a validated method config.
pub fn gradient_settings(m: &MethodConfig, gamma: f64) -> GradientBboSettings {
    GradientBboSettings {
        gamma,
        upper_lr: req(m.upper_lr, "upper_lr"),
        prior_weight: req(m.prior_weight, "prior_weight"),
        lower_steps: m.lower_steps.unwrap_or(1),
        lower_level: m.lower_level.unwrap_or_default(),
        lower_lr: m.lower_lr.unwrap_or(0.0),
    }
}

/// Direct BBO's (or TD(0)'s, prior 0) settings from a validated method config.
pub fn direct_settings(m: &MethodConfig, gamma: f64) -> DirectBboSettings {
    DirectBboSettings {
        gamma,
        lr: req(m.lr, "lr"),
        prior_weight: if m.algorithm == Algorithm::Td0 {
            0.0
        } else {
            req(m.prior_weight, "prior_weight")
        },
    }
}

/// TDC's/GTD2's settings from a validated method config.
pub fn tdc_settings(m: &MethodConfig, gamma: f64) -> TdcSettings {
    TdcSettings {
        gamma,
        fast_lr: req(m.fast_lr, "fast_lr"),
        slow_lr: req(m.slow_lr, "slow_lr"),
    }
}

/// `RMSE(V̂, V^π)` on the evaluation states (`obs: [m, d]`, `values: [m, 1]`, inner device).
pub fn rmse(net: &ValueNet, obs: &Tensor<2>, values: &Tensor<2>) -> f64 {
    let v = net.valid().forward(obs.clone());
    ((v - values.clone()).square().mean().into_scalar::<f32>() as f64).sqrt()
}

/// Trains method `m` on `data` for one seed and measures it on `eval`. `device` must record
/// gradients (`Backend::autodiff`). `on_eval(step, rmse)` is called at every evaluation.
#[allow(clippy::too_many_arguments)]
pub fn train_network(
    m: &MethodConfig,
    data: &Transitions,
    eval: &EvalSet,
    t: &TrainSettings,
    seed: u64,
    device: &Device,
    pb: Option<&ProgressBar>,
    on_eval: &mut dyn FnMut(u64, f64),
) -> SeedRun {
    let started = Instant::now();
    device.seed(seed);
    let act = if m.tanh() {
        ActivationConfig::Tanh
    } else {
        ActivationConfig::Relu
    };
    let init = ValueNetConfig::new(data.obs_dim)
        .with_hidden(t.hidden)
        .with_activation(act)
        .init(device);
    let mut learner = Learner::new(m, init, t.gamma);
    let inner = device.clone().without_autodiff();
    let eval_obs = matrix(eval.obs.clone(), eval.values.len(), eval.obs_dim, &inner);
    let eval_v = matrix(
        eval.values.iter().map(|v| *v as f32).collect(),
        eval.values.len(),
        1,
        &inner,
    );
    // one RNG per (seed): every method sees the same minibatch stream for a seed
    let mut rng = StdRng::seed_from_u64(seed.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ 0xb0b0);
    let mut run = SeedRun::new(seed);
    let r0 = rmse(learner.value(), &eval_obs, &eval_v);
    on_eval(0, r0);
    if run.record(0, r0, t.divergence_factor) {
        run.wall_s = started.elapsed().as_secs_f64();
        return run;
    }
    for step in 1..=t.steps {
        learner.update(&mut || Batch::sample(data, t.batch_size, &mut rng, device));
        run.steps_done = step;
        if let Some(pb) = pb {
            pb.inc(1);
        }
        if step % t.eval_every == 0 || step == t.steps {
            let r = rmse(learner.value(), &eval_obs, &eval_v);
            on_eval(step, r);
            if let Some(pb) = pb {
                pb.set_message(format!("rmse {r:.4}"));
            }
            if run.record(step, r, t.divergence_factor) {
                break;
            }
        }
        if crate::progress::stop_requested() {
            run.interrupted = true;
            break;
        }
    }
    run.wall_s = started.elapsed().as_secs_f64();
    run
}

/// The triangle (A.2.1): the same methods on the scalar spiral model, full-batch normalised
/// gradient steps from ω0 = `omega0` (deterministic: full batches and a fixed start, so every
/// seed gives the same curve). RMSE against `V^π = 0` is `√MSE(ω)` of [`tsitsiklis::mse`].
pub fn train_triangle(
    m: &MethodConfig,
    t: &TrainSettings,
    omega0: f64,
    pb: Option<&ProgressBar>,
    on_eval: &mut dyn FnMut(u64, f64),
) -> SeedRun {
    let started = Instant::now();
    let mut run = SeedRun::new(0);
    let (mut main, mut aux) = (omega0, omega0); // (ψ, ω) for gradient BBO, (θ, w) for TDC/GTD2
    if matches!(m.algorithm, Algorithm::Tdc | Algorithm::Gtd2) {
        aux = 0.0;
    }
    let estimate = |main: f64, aux: f64| {
        if m.algorithm == Algorithm::GradientBbo {
            aux
        } else {
            main
        }
    };
    let r0 = tsitsiklis::mse(estimate(main, aux)).sqrt();
    on_eval(0, r0);
    run.record(0, r0, t.divergence_factor);
    for step in 1..=t.steps {
        match m.algorithm {
            Algorithm::GradientBbo => gradient_bbo::triangle_step(
                &mut main,
                &mut aux,
                omega0,
                &gradient_settings(m, t.gamma),
            ),
            Algorithm::DirectBbo | Algorithm::Td0 => {
                direct_bbo::triangle_step(&mut main, omega0, &direct_settings(m, t.gamma))
            }
            Algorithm::Tdc => tdc::triangle_step(
                &mut main,
                &mut aux,
                GradientTd::Tdc,
                &tdc_settings(m, t.gamma),
            ),
            Algorithm::Gtd2 => tdc::triangle_step(
                &mut main,
                &mut aux,
                GradientTd::Gtd2,
                &tdc_settings(m, t.gamma),
            ),
        }
        run.steps_done = step;
        if let Some(pb) = pb {
            pb.inc(1);
        }
        if step % t.eval_every == 0 || step == t.steps {
            let r = tsitsiklis::mse(estimate(main, aux)).sqrt();
            on_eval(step, r);
            if run.record(step, r, t.divergence_factor) {
                break;
            }
        }
    }
    run.wall_s = started.elapsed().as_secs_f64();
    run
}
