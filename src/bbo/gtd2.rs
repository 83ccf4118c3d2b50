//! Nonlinear GTD2 of Bhatnagar et al. (2009), on the same local linearisation `φ = ∇_θV̂_θ(s)`
//! as [`super::tdc`], which implements both (they differ in one term of θ's update):
//!
//! ```text
//! δ = r + γ V̂_θ(s') − V̂_θ(s)
//! h = (δ − φᵀw) ∇²V̂_θ(s) w
//! θ ← θ + α [ (φ − γ φ') (φᵀw) − h ]          (slow timescale)
//! w ← w + β (δ − φᵀw) φ                       (fast timescale)
//! ```
//!
//! GTD2 is not in table A.5 (only in the triangle's table A.1); the shipped configs give it
//! TDC's learning rates and TDC's tanh network.
pub use super::tdc::{GradientTd, Tdc as Gtd2, TdcSettings as Gtd2Settings};

/// The GTD2 step on the triangle's scalar model (discount `gamma`).
pub fn triangle_step(theta: &mut f64, w: &mut f64, s: &Gtd2Settings, gamma: f64) {
    super::tdc::triangle_step(theta, w, GradientTd::Gtd2, s, gamma)
}
