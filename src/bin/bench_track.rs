//! Tracking benchmark (not a test): tracks the first `--secs` of walk with the configured
//! iLQG (sync mode, one iteration per control step; `--model smpl` for
//! `runs/track/smpl.toml`, `simple` for `runs/track/default.toml`) and prints JSON lines
//! `{"name", "value", "unit"}`:
//! - `realtime_factor` (simulated s / wall s), `mpjpe_g` (m);
//! - `ilqg_<part>_s` (seconds per iteration): derivatives, cost_derivatives, backward,
//!   rollouts, total; `ilqg_knots_exact`: the fraction of knots whose A, B were computed
//!   (the rest reused, `planner.derivative_reuse`);
//! - the honest floor, `fd_floor_{warm,cold}_{1t,2t}_s`: the time of H−1 `mjd_transitionFD`
//!   calls as the planner makes them (B in closed form where the model allows it), averaged
//!   over the states the walk actually passed through (contacts included), warm-started
//!   from each state's own `qacc` or cold, on one and two threads;
//! - `planner_overhead`: iteration time / (warm two-thread floor × `ilqg_knots_exact`), what
//!   the planner spends beyond the derivatives it must compute;
//! - `transition_fd_horizon_{1t,2t}_s`: the older raw floor, H−1 cold calls with B at the
//!   clip's initial state (kept for continuity with earlier numbers);
//! - with derivative reuse on, the same run with it off: every line above from `realtime_factor`
//!   to `ilqg_knots_exact` again, suffixed `_reuse_off`.
use std::time::Instant;

use clap::Parser;
use embodied::cli::{exit_on_error, RunArgs};
use embodied::experiments::track::{self, TrackArgs, TrackConfig, TrackResult};
use embodied::planners::PlannerConfig;
use embodied::run::Experiment;
use envs::Sim;

#[derive(Parser)]
#[command(about = "MPC tracking benchmark (JSON lines)")]
struct Args {
    /// Seconds of the walk clip to track.
    #[arg(long, default_value_t = 3.0)]
    secs: f64,
    /// The humanoid, by its shipped config: `simple` (runs/track/default.toml) or `smpl`
    /// (runs/track/smpl.toml); not with a config path.
    #[arg(long, value_enum, conflicts_with = "config")]
    model: Option<Humanoid>,
    /// Repetitions of each floor measurement.
    #[arg(long, default_value_t = 3)]
    reps: usize,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum Humanoid {
    Simple,
    Smpl,
}

fn line(name: &str, value: f64, unit: &str) {
    println!(
        "{}",
        serde_json::json!({"name": name, "value": value, "unit": unit})
    );
}

/// Seconds for `knots` transition derivatives at each of `states` (state, ctrl, qacc),
/// averaged over the states and scaled to `knots`, on `threads` threads.
fn floor(
    sim: &Sim,
    states: &[(Vec<f64>, Vec<f64>, Vec<f64>)],
    knots: usize,
    threads: usize,
    warm: bool,
    with_b: bool,
    reps: usize,
) -> f64 {
    let (_, nv, nu, na) = sim.dims();
    let nx = 2 * nv + na;
    let t = Instant::now();
    for _ in 0..reps {
        std::thread::scope(|s| {
            for w in 0..threads {
                let mut sim = sim.fork();
                s.spawn(move || {
                    let (mut a, mut b) = (vec![0.0; nx * nx], vec![0.0; nx * nu]);
                    let zero = vec![0.0; nv];
                    for (state, ctrl, qacc) in states.iter().skip(w).step_by(threads) {
                        sim.load_state(state);
                        sim.set_warmstart(if warm { qacc } else { &zero });
                        sim.transition_fd(ctrl, 1e-6, false, &mut a, with_b.then_some(&mut b));
                    }
                });
            }
        });
    }
    t.elapsed().as_secs_f64() / reps as f64 * knots as f64 / states.len() as f64
}

/// The per-run lines, names suffixed by `suffix`.
fn run_lines(r: &TrackResult, suffix: &str) {
    line(
        &format!("realtime_factor{suffix}"),
        r.summary.realtime_factor,
        "x",
    );
    line(&format!("mpjpe_g{suffix}"), r.summary.mpjpe_g, "m");
    let t = &r.timing;
    for (k, v) in [
        ("derivatives", t.derivatives_s),
        ("cost_derivatives", t.cost_derivatives_s),
        ("backward", t.backward_s),
        ("rollouts", t.rollouts_s),
        ("total", t.total_s),
    ] {
        line(&format!("ilqg_{k}_s{suffix}"), v, "s/iteration");
    }
    line(
        &format!("ilqg_knots_exact{suffix}"),
        t.knots_exact,
        "fraction",
    );
}

fn main() {
    let mut args = Args::parse();
    if let Some(h) = args.model {
        args.run.config = Some(
            match h {
                Humanoid::Simple => TrackConfig::DEFAULT_CONFIG,
                Humanoid::Smpl => "runs/track/smpl.toml",
            }
            .into(),
        );
    }
    exit_on_error(|| {
        let targs = TrackArgs {
            motion: None,
            seconds: Some(args.secs),
            model: None,
            site_map: None,
            eval: None,
            interactive: false,
        };
        let cfg: TrackConfig = track::load_config(&args.run, &targs)?;
        let PlannerConfig::Ilqg(settings) = &cfg.planner else {
            anyhow::bail!("bench_track times iLQG: set planner.name = \"ilqg\"");
        };
        let mut ep = track::episode(&cfg, &cfg.motion)?;
        // the floors run the finite differences as the planner does
        ep.sim.set_fd_solver_iterations(settings.fd_solver());
        let horizon = ((cfg.horizon_s / ep.sim.timestep()).round() as usize).max(2);
        // the older raw floor: H−1 cold calls with B at the initial state
        let zero = vec![0.0; ep.sim.dims().1];
        let first = vec![(ep.sim.state(), track::hold_controls(&ep.sim), zero); horizon - 1];
        let raw = |threads| {
            floor(
                &ep.sim,
                &first,
                horizon - 1,
                threads,
                false,
                true,
                args.reps,
            )
        };
        line("transition_fd_horizon_1t_s", raw(1), "s");
        line("transition_fd_horizon_2t_s", raw(2), "s");

        let r = track::track_clip(&cfg, &cfg.motion, None, None, 0.0)?;
        run_lines(&r, "");

        // the honest floor at the visited states, each with its own qacc as warm start
        let mut sim = ep.sim.fork();
        let visited: Vec<(Vec<f64>, Vec<f64>, Vec<f64>)> = r
            .visited
            .iter()
            .map(|(x, u)| {
                sim.load_state(x);
                sim.step1(u);
                let ok = sim.step2().is_ok();
                let qacc = sim.qacc().to_vec();
                (
                    x.clone(),
                    u.clone(),
                    if ok { qacc } else { vec![0.0; qacc.len()] },
                )
            })
            .collect();
        anyhow::ensure!(!visited.is_empty(), "the walk ran no step");
        let with_b = !(settings.closed_form_b && ep.sim.control_jacobian().is_some());
        let mut warm2 = 0.0;
        for threads in [1, 2] {
            for warm in [true, false] {
                let f = floor(
                    &ep.sim,
                    &visited,
                    horizon - 1,
                    threads,
                    warm,
                    with_b,
                    args.reps,
                );
                let w = if warm { "warm" } else { "cold" };
                line(&format!("fd_floor_{w}_{threads}t_s"), f, "s");
                if warm && threads == 2 {
                    warm2 = f;
                }
            }
        }
        let t = &r.timing;
        line(
            "planner_overhead",
            t.total_s / (warm2 * t.knots_exact.max(1e-9)),
            "x",
        );

        if settings.derivative_reuse {
            let mut off = cfg.clone();
            if let PlannerConfig::Ilqg(s) = &mut off.planner {
                s.derivative_reuse = false;
            }
            let r = track::track_clip(&off, &off.motion, None, None, 0.0)?;
            run_lines(&r, "_reuse_off");
        }
        Ok(0)
    })
}
