//! Motion imitation: episode initialisation by inverse kinematics and tracking metrics.
pub mod ik;
pub mod metrics;

pub use metrics::{success_curve, ClipSummary, TrackingErrors};
