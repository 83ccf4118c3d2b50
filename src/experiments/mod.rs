//! One module per experiment: its config struct, its loop and its rerun blueprint.
//! The binaries in `src/bin/` only parse arguments and call `run`.
pub mod bbac;
pub mod bbo_eval;
pub mod demo;
pub mod track;

/// `(experiment, rerun application id, default layout)` of every experiment, for
/// `embodied blueprints` (which writes `rerun_blueprints/<experiment>.rbl`).
pub fn blueprints() -> Vec<(&'static str, &'static str, rerun::blueprint::Blueprint)> {
    vec![
        (demo::EXPERIMENT, demo::APP_ID, demo::blueprint()),
        (track::EXPERIMENT, track::APP_ID, track::blueprint()),
        (bbac::EXPERIMENT, bbac::APP_ID, bbac::blueprint()),
        (
            bbo_eval::EXPERIMENT,
            bbo_eval::APP_ID,
            bbo_eval::blueprint(),
        ),
    ]
}
