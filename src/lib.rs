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
//! - [`sweep`]: grids of runs, locally or as a Slurm job array, and their tables.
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

/// mimalloc's `mi_option_purge_delay` (position 15 of `mi_option_e` in the bundled v2
/// `mimalloc.h`; the sys crate exports no name for it).
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// Keeps freed memory in the process instead of returning it to the OS 10 ms later (mimalloc's
/// default): APES's updates allocate activations of ~160 MB a layer, which otherwise come back
/// as fresh pages the kernel zeroes, 24 % of an update in `perf` and +20 % update rate when
/// kept. Called at the start of every binary ([`cli::exit_on_error`]); the process's memory
/// stays at its high-water mark.
pub fn keep_freed_memory() {
    // SAFETY: sets one allocator option; mimalloc documents mi_option_set as callable any time
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1) }
}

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
pub mod sweep;
pub mod tensors;
pub mod tracking;
pub mod viz;

pub use device::Backend;

/// Helpers of the unit tests.
#[cfg(test)]
mod tests {
    /// The option the allocator reads back is the one set (the enum position is right for
    /// the bundled mimalloc: a wrong one would set some other option).
    #[test]
    fn keep_freed_memory_sets_mimallocs_purge_delay() {
        super::keep_freed_memory();
        // SAFETY: reads one allocator option
        let v = unsafe { libmimalloc_sys::mi_option_get(super::MI_OPTION_PURGE_DELAY) };
        assert_eq!(v, -1);
        // its neighbours keep their defaults (eager_commit_delay 1, use_numa_nodes 0)
        let (before, after) = unsafe {
            (
                libmimalloc_sys::mi_option_get(14),
                libmimalloc_sys::mi_option_get(16),
            )
        };
        assert_eq!((before, after), (1, 0));
    }
}

#[cfg(test)]
pub(crate) mod test_util {
    /// Asserts that `text` (an error message) contains every one of `parts`.
    pub fn says(text: &str, parts: &[&str]) {
        for p in parts {
            assert!(text.contains(p), "no `{p}` in:\n{text}");
        }
    }

    /// Every float parameter of `m` times `k` (a network's output made far from uniform,
    /// where KL(p ‖ q) and KL(q ‖ p) agree to second order).
    pub fn scaled<M: burn::module::Module>(m: M, k: f64) -> M {
        struct Scale(f64);
        impl burn::module::ModuleMapper for Scale {
            fn map_float<const D: usize>(
                &mut self,
                p: burn::module::Param<burn::Tensor<D>>,
            ) -> burn::module::Param<burn::Tensor<D>> {
                p.map(|t| t.mul_scalar(self.0))
            }
        }
        m.map(&mut Scale(k))
    }
}
