//! embodied: a JAX-free research framework in Rust for embodied reinforcement learning and
//! control, on burn 0.22 (CPU: flex and ndarray), MuJoCo (mujoco-rs) and rerun.
//!
//! # Crate map
//! - [`apes`]: APES, hierarchical KL-regularised RL with learned information gating (thesis ch. 4).
//! - [`bbac`]: RP-BBAC, BAC, SAC, SAC* and SAC+ICM learners (thesis §3.5, algorithms 1–3).
//! - [`bbo`]: Bayesian Bellman Operators for policy evaluation (thesis §3.4.1, §3.6.1).
//! - [`config`]: TOML run configs with `--set` overrides and range checks.
//! - [`device`]: the burn backend as a run-time choice.
//! - [`run`]: run folders, `metrics.csv`, atomic checkpoints, `summary.json`.
//! - [`viz`]: rerun recordings (file + live), primitives, heatmaps, blueprints.
//! - [`plot`]: PNG learning curves.
//! - [`progress`]: progress bars and the SIGINT stop flag.
//! - [`cli`]: arguments shared by the experiment binaries, exit codes.
//! - [`tensors`]: conversions between env buffers and burn tensors, and the minibatch
//!   [`tensors::Batch`] every learner reads.
//! - [`planners`]: the MPC planner interface, iLQG and predictive sampling.
//! - [`tracking`]: IK initialisation and MPJPE/success metrics for motion imitation.
//! - [`experiments`]: one module per experiment (config, loop, blueprint).
#![warn(missing_docs)]

/// mimalloc keeps freed large blocks in its own segments. glibc's malloc returns every block
/// above 128 KiB with `munmap`, and with the two update threads of [`bbac`] each `munmap`
/// costs a TLB shootdown on the other core (13 % of the RP-BBAC update in `perf`).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

pub mod apes;
pub mod bbac;
pub mod bbo;
pub mod cli;
pub mod config;
pub mod device;
pub mod experiments;
pub mod planners;
pub mod plot;
pub mod progress;
pub mod run;
pub mod tensors;
pub mod tracking;
pub mod viz;

pub use device::Backend;

/// Helpers of the unit tests.
#[cfg(test)]
pub(crate) mod test_util {
    /// Asserts that `text` (an error message) contains every one of `parts`.
    pub fn says(text: &str, parts: &[&str]) {
        for p in parts {
            assert!(text.contains(p), "no `{p}` in:\n{text}");
        }
    }
}
