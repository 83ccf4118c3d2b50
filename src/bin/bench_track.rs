//! Tracking benchmark (not a test). JSON lines, one object each:
//! - `realtime_factor` (simulated s / wall s) tracking walk with the default iLQG config;
//! - `ilqg_<part>_s` (seconds per iteration): derivatives, cost_derivatives, backward, rollouts, total;
//! - `transition_fd_horizon_1t_s`, `transition_fd_horizon_2t_s`: the raw cost of H × mjd_transitionFD
//!   on one and on two threads (the physical floor of one iLQG iteration);
//! - `planner_overhead`: iLQG iteration time / two-thread derivative floor.
use std::time::Instant;

use clap::Parser;
use embodied::cli::{exit_on_error, RunArgs};
use embodied::experiments::track::{self, TrackArgs};

#[derive(Parser)]
#[command(about = "MPC tracking benchmark (JSON lines)")]
struct Args {
    /// Seconds of the walk clip to track.
    #[arg(long, default_value_t = 3.0)]
    secs: f64,
    /// Repetitions of the H × transitionFD measurement.
    #[arg(long, default_value_t = 20)]
    reps: usize,
    #[command(flatten)]
    run: RunArgs,
}

fn line(name: &str, value: f64, unit: &str) {
    println!(
        "{}",
        serde_json::json!({"name": name, "value": value, "unit": unit})
    );
}

fn main() {
    let args = Args::parse();
    exit_on_error(|| {
        let targs = TrackArgs {
            motion: None,
            seconds: Some(args.secs),
            model: None,
            site_map: None,
            eval: None,
        };
        let cfg = track::load_config(&args.run, &targs)?;
        // the floor: H transition derivatives from the clip's initial state, on 1 and 2 threads
        let ep = track::episode(&cfg, &cfg.motion)?;
        let horizon = ((cfg.horizon_s / ep.sim.timestep()).round() as usize).max(2);
        let (_, nv, nu, na) = ep.sim.dims();
        let nx = 2 * nv + na;
        let ctrl = track::hold_controls(&ep.sim);
        let state = ep.sim.state();
        let floor = |threads: usize| -> f64 {
            let t = Instant::now();
            for _ in 0..args.reps {
                std::thread::scope(|s| {
                    for w in 0..threads {
                        let (mut sim, ctrl, state) = (ep.sim.fork(), &ctrl, &state);
                        s.spawn(move || {
                            let (mut a, mut b) = (vec![0.0; nx * nx], vec![0.0; nx * nu]);
                            for _ in (w..horizon - 1).step_by(threads) {
                                sim.load_state(state);
                                sim.transition_fd(ctrl, 1e-6, false, &mut a, Some(&mut b));
                            }
                        });
                    }
                });
            }
            t.elapsed().as_secs_f64() / args.reps as f64
        };
        let floor1 = floor(1);
        line("transition_fd_horizon_1t_s", floor1, "s");
        let floor2 = floor(2);
        line("transition_fd_horizon_2t_s", floor2, "s");
        let r = track::track_clip(&cfg, &cfg.motion, None, None, 0.0)?;
        line("realtime_factor", r.summary.realtime_factor, "x");
        line("mpjpe_g", r.summary.mpjpe_g, "m");
        let t = &r.timing;
        for (k, v) in [
            ("derivatives", t.derivatives_s),
            ("cost_derivatives", t.cost_derivatives_s),
            ("backward", t.backward_s),
            ("rollouts", t.rollouts_s),
            ("total", t.total_s),
        ] {
            line(&format!("ilqg_{k}_s"), v, "s/iteration");
        }
        line("ilqg_knots_exact", t.knots_exact, "fraction");
        line("planner_overhead", t.total_s / floor2, "x");
        Ok(0)
    })
}
