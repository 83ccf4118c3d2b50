//! burn modules for embodied: MLPs (and, as the method issues land, batched ensembles,
//! policies, distributions and information-gating masks).
//!
//! Every module follows burn 0.22's shape: an `XConfig` (`#[derive(Config)]`), an `X`
//! (`#[derive(Module)]`) and `XConfig::init(&self, &Device)`, with no backend type parameter;
//! the caller picks the [`Device`](burn::tensor::Device) (flex or ndarray, `.autodiff()` for
//! learners).
//!
//! # Crate map
//! - [`mlp`]: [`Mlp`], a fully connected stack with a configurable activation.
//! - [`ensemble`]: [`EnsembleMlp`], L MLPs as one batched module (leading member dimension).
//! - [`distributions`]: [`TanhGaussian`], the squashed Gaussian of SAC-style actors.
//! - [`policy`]: [`GaussianActor`], the tanh-Gaussian actor network, and
//!   [`EnsembleGaussianActor`], L of them batched.
//! - [`categorical`]: [`Categorical`], the latent of hierarchical policies, with closed-form KLs.
//! - [`latent`]: [`LatentGaussian`], the low level `πL(a | s, z)`, evaluated for all latents at once.
//! - [`mask`]: [`LearnedMask`], APES's straight-through information-gating mask.
//! - [`fused`]: linear layers as one op (bias and ReLU in the product's epilogue).
//! - [`adam`](mod@adam): Adam in one pass per parameter, burn's numbers and state.
//!
//! Actions live in `(-1, 1)` until [`ActionBox`] maps them onto an env's box.
#![warn(missing_docs)]

pub mod adam;
pub mod categorical;
pub mod distributions;
pub mod ensemble;
pub mod fused;
pub mod latent;
pub mod mask;
pub mod mlp;
pub mod policy;

pub use adam::adam;
pub use categorical::{logsumexp, Categorical};
pub use distributions::{log_normal_cdf, ActionBox, TanhGaussian};
pub use ensemble::{EnsembleLinear, EnsembleMlp, EnsembleMlpConfig};
pub use latent::{cross_log_prob, LatentGaussian, LatentGaussianConfig};
pub use mask::{density, LearnedMask, LearnedMaskConfig};
pub use mlp::{Mlp, MlpConfig};
pub use policy::{EnsembleGaussianActor, GaussianActor, GaussianActorConfig};

/// The device unit tests run on.
#[cfg(test)]
pub(crate) fn test_device() -> burn::tensor::Device {
    burn::tensor::Device::flex()
}
