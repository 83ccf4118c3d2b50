//! Bayesian Bellman Operators for policy evaluation (thesis §3.4.1, §3.6.1, appendix A.2):
//! gradient BBO (MAP, two timescales), direct BBO, and the TD(0), TDC and GTD2 baselines,
//! sharing one value network ([`value_net`]) and one training loop ([`train`]).
//!
//! - [`gradient_bbo`]: eq. 3.27-3.28, with and without the Gaussian prior.
//! - [`direct_bbo`]: B̂ = Q̂ with prior; without the prior it is TD(0).
//! - [`tdc`], [`gtd2`]: nonlinear TDC/GTD2 (Bhatnagar et al. 2009) with the Hessian-vector
//!   correction computed by the R-operator.
//! - [`triangle`]: the scalar spiral model of the Tsitsiklis triangle (closed-form derivatives).
//! - [`train`]: the loop: sample minibatches, update, log RMSE(V̂, V^π), catch divergence.
//!
//! The method is a config choice: [`MethodConfig`] (`[[methods]]` in `runs/bbo/*.toml`).
pub mod direct_bbo;
pub mod gradient_bbo;
pub mod gtd2;
pub mod tdc;
pub mod train;
pub mod triangle;
pub mod value_net;

use burn::prelude::*;
use envs::policy_eval::Transitions;
use rand::{rngs::StdRng, Rng};
use serde::{Deserialize, Serialize};

use crate::config::Checks;
use crate::tensors::matrix;

/// The algorithms (`algorithm = "..."` of a `[[methods]]` entry).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Algorithm {
    /// Gradient BBO, eq. 3.27-3.28 (`lower_lr`, `upper_lr`, `prior_weight`, `lower_steps`).
    GradientBbo,
    /// Direct BBO (`lr`, `prior_weight`).
    DirectBbo,
    /// TD(0) = direct BBO without prior (`lr`).
    Td0,
    /// Nonlinear TDC (`fast_lr`, `slow_lr`), tanh network.
    Tdc,
    /// Nonlinear GTD2 (`fast_lr`, `slow_lr`), tanh network.
    Gtd2,
}

/// How gradient BBO solves its lower-level problem (`lower_level = "..."`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LowerLevel {
    /// `lower_steps` gradient steps of ψ per training step at `lower_lr` (eq. 3.27).
    #[default]
    Steps,
    /// ψ is the exact global MAP of the lower-level problem (§3.4.1); the triangle's scalar
    /// model only ([`gradient_bbo::triangle_map`]).
    ExactMap,
}

impl LowerLevel {
    /// The config spelling.
    pub fn name(self) -> &'static str {
        match self {
            LowerLevel::Steps => "steps",
            LowerLevel::ExactMap => "exact_map",
        }
    }
}

/// One method to compare: an algorithm and its hyperparameters. Only the keys the algorithm
/// uses may be given (see [`Algorithm`]).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MethodConfig {
    /// Label in the table, the plot legend and the rerun entity path.
    pub name: String,
    /// The algorithm.
    pub algorithm: Algorithm,
    /// Learning rate of direct BBO / TD(0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lr: Option<f64>,
    /// Gradient BBO: lower-level (fast, ψ) learning rate α.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lower_lr: Option<f64>,
    /// Gradient BBO: upper-level (slow, ω) step β of eq. 3.28.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upper_lr: Option<f64>,
    /// Gradient/direct BBO: weight of the prior loss `σ²/σ0²` (0 = no prior).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior_weight: Option<f64>,
    /// Gradient BBO: lower-level steps per training step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lower_steps: Option<usize>,
    /// Gradient BBO: how the lower level is solved (default `steps`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lower_level: Option<LowerLevel>,
    /// TDC/GTD2: fast timescale (w) learning rate β.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fast_lr: Option<f64>,
    /// TDC/GTD2: slow timescale (θ) learning rate α.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slow_lr: Option<f64>,
}

impl MethodConfig {
    /// Required keys of each algorithm.
    fn keys(&self) -> &'static [&'static str] {
        match self.algorithm {
            Algorithm::GradientBbo if self.lower_level == Some(LowerLevel::ExactMap) => {
                &["upper_lr", "prior_weight"]
            }
            Algorithm::GradientBbo => &["lower_lr", "upper_lr", "prior_weight", "lower_steps"],
            Algorithm::DirectBbo => &["lr", "prior_weight"],
            Algorithm::Td0 => &["lr"],
            Algorithm::Tdc | Algorithm::Gtd2 => &["fast_lr", "slow_lr"],
        }
    }

    /// Range checks: every required key present and in range, no key of another algorithm.
    pub fn validate(&self, c: &mut Checks) {
        c.require(
            !self.name.trim().is_empty() && self.name.len() <= 64,
            "name",
            &self.name,
            "a non-empty label of at most 64 characters",
        );
        let req = self.keys();
        if self.lower_level.is_some() && self.algorithm != Algorithm::GradientBbo {
            c.require(
                false,
                "lower_level",
                self.lower_level.map_or("", LowerLevel::name),
                "no `lower_level`: only `gradient_bbo` has a lower level",
            );
        }
        let given: [(&str, Option<f64>); 7] = [
            ("lr", self.lr),
            ("lower_lr", self.lower_lr),
            ("upper_lr", self.upper_lr),
            ("prior_weight", self.prior_weight),
            ("lower_steps", self.lower_steps.map(|v| v as f64)),
            ("fast_lr", self.fast_lr),
            ("slow_lr", self.slow_lr),
        ];
        let mut algo = serde_json::to_value(self.algorithm)
            .ok()
            .and_then(|v| v.as_str().map(String::from))
            .unwrap_or_default();
        if let Some(LowerLevel::ExactMap) = self.lower_level {
            algo.push_str(" with lower_level = \"exact_map\"");
        }
        for (key, v) in given {
            match (req.contains(&key), v) {
                (true, None) => c.require(
                    false,
                    key,
                    "(missing)",
                    &format!("a value: `{algo}` needs {}", req.join(", ")),
                ),
                (false, Some(v)) => c.require(
                    false,
                    key,
                    v,
                    &format!("no `{key}`: `{algo}` uses only {}", req.join(", ")),
                ),
                (true, Some(v)) => match key {
                    "prior_weight" => c.range(key, v, 0.0, 1e3),
                    "lower_steps" => c.range(key, v, 1.0, 1000.0),
                    "upper_lr" => c.range(key, v, 1e-9, 1.0),
                    _ => c.range(key, v, 1e-12, 10.0),
                },
                (false, None) => {}
            }
        }
    }

    /// Whether the network uses tanh (TDC and GTD2, A.2.2) rather than ReLU.
    pub fn tanh(&self) -> bool {
        matches!(self.algorithm, Algorithm::Tdc | Algorithm::Gtd2)
    }
}

/// A minibatch of transitions on the learner's device.
#[derive(Clone, Debug)]
pub struct Batch {
    /// `[batch, obs_dim]`.
    pub obs: Tensor<2>,
    /// `[batch, 1]`.
    pub reward: Tensor<2>,
    /// `[batch, obs_dim]`.
    pub next_obs: Tensor<2>,
    /// `[batch, 1]`: 0 where `s'` is terminal (no bootstrap), else 1.
    pub not_done: Tensor<2>,
}

impl Batch {
    /// `size` transitions drawn uniformly with replacement from `data`.
    pub fn sample(data: &Transitions, size: usize, rng: &mut StdRng, device: &Device) -> Batch {
        let d = data.obs_dim;
        let (mut o, mut r, mut o2, mut nd) = (
            Vec::with_capacity(size * d),
            Vec::with_capacity(size),
            Vec::with_capacity(size * d),
            Vec::with_capacity(size),
        );
        for _ in 0..size {
            let i = rng.random_range(0..data.len());
            o.extend_from_slice(&data.obs[i * d..(i + 1) * d]);
            o2.extend_from_slice(&data.next_obs[i * d..(i + 1) * d]);
            r.push(data.reward[i]);
            nd.push(1.0 - data.terminal[i]);
        }
        Batch {
            obs: matrix(o, size, d, device),
            reward: matrix(r, size, 1, device),
            next_obs: matrix(o2, size, d, device),
            not_done: matrix(nd, size, 1, device),
        }
    }
}
