//! One module per experiment: its config struct (which implements [`Experiment`]), its loop,
//! its `summary.json` struct and its rerun layout. The binaries in `src/bin/` only parse
//! arguments and call `run`.
pub mod apes;
pub mod bbac;
pub mod bbo_eval;
pub mod demo;
pub mod track;

use std::path::Path;

use anyhow::Result;
use rerun::blueprint::Blueprint;

use crate::run::Experiment;

/// `(experiment, rerun application id, layout of its default config)` of every experiment,
/// for `embodied blueprints` (which writes `rerun_blueprints/<experiment>.rbl`).
pub fn blueprints() -> Result<Vec<(&'static str, &'static str, Blueprint)>> {
    fn layout<C: Experiment>() -> Result<(&'static str, &'static str, Blueprint)> {
        let cfg: C = crate::config::load(Path::new(C::DEFAULT_CONFIG), &[])?.config;
        Ok((C::NAME, C::APP_ID, cfg.blueprint()))
    }
    Ok(vec![
        layout::<demo::DemoConfig>()?,
        layout::<track::TrackConfig>()?,
        layout::<bbac::BbacConfig>()?,
        layout::<bbo_eval::BboEvalConfig>()?,
        layout::<apes::bc::BcConfig>()?,
        layout::<apes::transfer::TransferConfig>()?,
    ])
}
