//! Interactive MPC motion imitation (thesis chapter 5, appendix C): a MuJoCo humanoid with
//! filtered position actuators tracks a mocap clip with iLQG or predictive sampling under the
//! smooth-L2 site cost of eq. 5.3; episodes start from inverse kinematics on the first frames.
//!
//! Modes: `sync` (k planner iterations per control step: deterministic, for evaluation) and
//! `async` (a planner thread plans from the latest state while the agent steps at
//! `1/slowdown` of real time: for interactive use).
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use envs::motion::{clips_in, Motion};
use envs::tasks::{Task, TrackingTask, TrackingWeights};
use envs::Sim;
use mujoco_rs::prelude::MjtObjBase;
use rerun::blueprint::{
    Blueprint, Horizontal, Spatial2DView, Spatial3DView, TimeSeriesView, Vertical,
};
use serde::{Deserialize, Serialize};

use crate::cli::RunArgs;
use crate::config::{self, Checks, Validate};
use crate::planners::{self, control_tick, PlannerConfig};
use crate::progress::{bar, stop_requested};
use crate::run::{Experiment, Metrics, Run, Started};
use crate::tracking::ik::{self, IkSettings};
use crate::tracking::{success_curve, ClipSummary, TrackingErrors};
use crate::viz::{log_geoms, Viz};

pub mod interactive;
pub use interactive::InteractiveSettings;

/// MPC loop mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// k planner iterations per control step.
    Sync,
    /// Planner thread on the latest state; agent at `1/slowdown` real time.
    Async,
}

/// Every setting of a tracking run (`runs/track/default.toml`).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackConfig {
    /// Seed (planner noise).
    pub seed: u64,
    /// Clip: a file, or a clip name looked up in `motions_dir` (overridden by `--motion`).
    pub motion: PathBuf,
    /// Folder of clips, for clip names and `--eval` (overridable with `$EMBODIED_MOTIONS`).
    pub motions_dir: PathBuf,
    /// Track only the first this many seconds (0 = the whole clip).
    pub seconds: f64,
    /// MJCF of the character.
    pub model: PathBuf,
    /// Marker → model site.
    pub site_map: BTreeMap<String, String>,
    /// Planning horizon in seconds (thesis: 0.45 s, H = 27 at 60 Hz).
    pub horizon_s: f64,
    /// Planner iterations per control step (sync mode).
    pub iterations_per_step: usize,
    /// Sync mode: the planner runs at every this many control steps; between, the agent
    /// follows the last policy (its feedback included), as in async mode with a planner that
    /// takes this many control steps per iteration. 1: every step (the default).
    #[serde(default = "crate::config::one")]
    pub plan_every: usize,
    /// Loop mode.
    pub mode: Mode,
    /// Async mode: wall seconds per simulated second.
    pub slowdown: f64,
    /// Log a frame to rerun every this many steps.
    pub draw_every: usize,
    /// Cost weights (eq. 5.3).
    pub cost: TrackingWeights,
    /// IK damping λ for the initial state.
    pub ik_damping: f64,
    /// How the clip is put on the model's floor (not in the thesis; issue 30 item 3).
    #[serde(default)]
    pub floor_align: FloorAlign,
    /// Planner and its settings.
    pub planner: PlannerConfig,
    /// What the keys of `track --interactive` do (optional: its defaults otherwise).
    #[serde(default)]
    pub interactive: InteractiveSettings,
}

/// The shared clips put their subject's lowest toe marker at z = 0, which puts a model whose
/// feet differ from the subject's into the floor (SMPLHumanoid up to 4.5 cm) or above it.
#[derive(Deserialize, Serialize, Clone, Copy, Debug, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum FloorAlign {
    /// The clip as recorded (the thesis; the default).
    #[default]
    None,
    /// The whole clip lifted by as much as the model, posed by IK on the first frame, has its
    /// lowest geom below z = 0 (never lowered: a clip that starts in flight, run or
    /// monkey_flip, stays as recorded). The lift is the model's own geometry against the
    /// subject's, per clip; a model without a free joint `root` is not moved.
    Model,
}

impl Validate for TrackConfig {
    fn validate(&self, c: &mut Checks) {
        c.non_negative("seconds", self.seconds);
        c.range("horizon_s", self.horizon_s, 0.02, 10.0);
        c.range("iterations_per_step", self.iterations_per_step, 1, 100);
        c.range("plan_every", self.plan_every, 1, 1000);
        c.range("slowdown", self.slowdown, 0.01, 1000.0);
        c.at_least_one("draw_every", self.draw_every);
        // MPJPE-l measures the other markers against the root marker: one alone measures nothing
        c.require(
            self.site_map.len() >= 2,
            "site_map",
            format!("{:?}", self.site_map),
            "at least two `marker = \"site name\"` pairs (the root `pelvis` and one more)",
        );
        c.positive("ik_damping", self.ik_damping);
        c.section("cost", |c| {
            for (k, v) in [
                ("sites", self.cost.sites),
                ("ctrl", self.cost.ctrl),
                ("act_dot", self.cost.act_dot),
            ] {
                c.non_negative(k, v);
            }
            for (marker, v) in &self.cost.site_weights {
                c.require(
                    self.site_map.contains_key(marker),
                    &format!("site_weights.{marker}"),
                    v,
                    "a marker of site_map",
                );
                c.non_negative(&format!("site_weights.{marker}"), *v);
            }
            for (k, v) in [
                ("alpha_sites", self.cost.alpha_sites),
                ("alpha_ctrl", self.cost.alpha_ctrl),
                ("alpha_act_dot", self.cost.alpha_act_dot),
            ] {
                c.positive(k, v);
            }
        });
        c.section("interactive", |c| {
            c.non_negative("push_impulse", self.interactive.push_impulse);
            c.range("speed_factor", self.interactive.speed_factor, 1.0, 10.0);
        });
        c.section("planner", |c| match &self.planner {
            PlannerConfig::Ilqg(s) => s.validate(c),
            PlannerConfig::Sampling(s) => s.validate(c),
        });
    }
}

impl Experiment for TrackConfig {
    const NAME: &'static str = "track";
    const APP_ID: &'static str = "embodied_track";
    const DEFAULT_CONFIG: &'static str = "runs/track/default.toml";
    const NO_RESUME: Option<&'static str> = Some(
        "tracking runs keep no checkpoints (MPC has no training state); rerun the clip instead",
    );
    /// The scene, and per-site errors, cost terms and (sync) the planner's cost and timing.
    fn blueprint(&self) -> Blueprint {
        let mut plots = vec![
            TimeSeriesView::new("site errors (m)")
                .with_origin("eval/site_error")
                .into(),
            cost_terms_view(),
        ];
        // the async planner's iterations are not the agent's steps: nothing to plot per step
        if self.mode == Mode::Sync {
            plots.extend([
                TimeSeriesView::new("planner's cost over the horizon")
                    .with_origin("cost/planner")
                    .into(),
                TimeSeriesView::new("planner iteration time (s)")
                    .with_origin("charts")
                    .into(),
            ]);
        }
        crate::viz::layout(
            Horizontal::new([self.scene_views(), Vertical::new(plots).into()]),
            "global_step",
        )
    }
}

/// Eq. 5.3's terms at the agent's state, per step (the planner's horizon total has its own
/// plot: it is tens of times larger).
pub(crate) fn cost_terms_view() -> rerun::blueprint::ContainerLike {
    TimeSeriesView::new("cost terms of eq. 5.3 per step")
        .with_origin("cost")
        .with_contents(["+ $origin/**", "- $origin/planner"])
        .into()
}

/// Extra CLI of `track`.
#[derive(clap::Args, Debug, Clone)]
pub struct TrackArgs {
    /// Clip to track: a path, or a clip name in `motions_dir` (`walk`, `CMU-CMU-137-137_40_poses`).
    #[arg(long)]
    pub motion: Option<String>,
    /// Track only the first S seconds.
    #[arg(long, value_name = "S")]
    pub seconds: Option<f64>,
    /// Another humanoid's MJCF (with `--site-map`).
    #[arg(long, requires = "site_map")]
    pub model: Option<PathBuf>,
    /// TOML file of `marker = "site name"` pairs for `--model`.
    #[arg(long)]
    pub site_map: Option<PathBuf>,
    /// Track every clip of this folder and write a results table (with `--interactive`: the
    /// clips `n`/`p` switch between).
    #[arg(long, value_name = "DIR")]
    pub eval: Option<PathBuf>,
    /// Asynchronous MPC at `slowdown` with live config edits and keyboard control, until `q`
    /// (README "track --interactive").
    #[arg(long)]
    pub interactive: bool,
}

/// Resolves `--motion`: an existing path, or a name matched against the clips of `dir`
/// (file stem, or the clip's key prefix such as `walk`).
pub fn resolve_motion(arg: &str, dir: &Path) -> Result<PathBuf> {
    let p = PathBuf::from(arg);
    if p.is_file() {
        return Ok(p);
    }
    let clips = clips_in(dir).with_context(|| {
        format!("motion `{arg}`: not a file, and the motions folder cannot be listed (set motions_dir or $EMBODIED_MOTIONS)")
    })?;
    for c in &clips {
        if c.file_stem().is_some_and(|s| s == arg) {
            return Ok(c.clone());
        }
    }
    for c in &clips {
        if Motion::load(c).is_ok_and(|m| m.name == arg) {
            return Ok(c.clone());
        }
    }
    bail!(
        "motion `{arg}`: no such file, and no clip of that name in {}",
        dir.display()
    )
}

fn motions_dir(cfg: &TrackConfig) -> PathBuf {
    std::env::var_os("EMBODIED_MOTIONS")
        .map(PathBuf::from)
        .unwrap_or_else(|| cfg.motions_dir.clone())
}

/// A loaded character + clip, ready to track.
pub struct Episode {
    /// The agent's simulator.
    pub sim: Sim,
    /// The tracking task.
    pub task: Arc<TrackingTask>,
    /// Index of the pelvis among the tracked sites.
    pub root: usize,
    /// IK result of the first frame (mean, max error in metres).
    pub ik_error: (f64, f64),
    /// How far the clip was moved up to meet the model's feet, and the model's lowest geom
    /// height after IK on the first frame (negative: into the floor), in metres.
    pub floor: (f64, f64),
    /// Control steps to track.
    pub steps: usize,
}

/// Loads the model and clip, builds the task and sets the initial state by IK (section 5.4).
pub fn episode(cfg: &TrackConfig, motion_path: &Path) -> Result<Episode> {
    let mut sim = Sim::from_xml(&cfg.model)?;
    let mut motion = Motion::load(motion_path)?;
    if cfg.seconds > 0.0 {
        motion = motion.truncate(cfg.seconds);
    }
    if motion.len() < 2 {
        bail!(
            "motion file {}: needs at least two frames",
            motion_path.display()
        );
    }
    let site_map: Vec<(String, String)> = cfg
        .site_map
        .iter()
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    let mut task = TrackingTask::new(&sim, motion.clone(), &site_map, &cfg.cost)?;
    let root = site_map
        .iter()
        .position(|(k, _)| k == "pelvis")
        .unwrap_or(0);
    let sites: Vec<usize> = task.sites().iter().map(|s| s.0).collect();
    let cols: Vec<usize> = task.sites().iter().map(|s| s.1).collect();
    let settings = IkSettings {
        damping: cfg.ik_damping,
        ..Default::default()
    };
    let f0: Vec<[f64; 3]> = cols.iter().map(|&c| motion.frames[0][c]).collect();
    let f1: Vec<[f64; 3]> = cols.iter().map(|&c| motion.frames[1][c]).collect();
    // start from the model's default pose moved to the first frame's pelvis and turned to
    // its heading (from the hips, when the site map has them), so a clip that does not face
    // +x starts right
    sim.reset();
    let mut init = sim.data().qpos().to_vec();
    let root_adr = sim
        .id(MjtObjBase::mjOBJ_JOINT, "root")
        .ok()
        .map(|j| sim.model().jnt_qposadr()[j] as usize);
    if let Some(adr) = root_adr {
        init[adr..adr + 3].copy_from_slice(&f0[root]);
        let at = |name: &str| site_map.iter().position(|(k, _)| k == name).map(|i| f0[i]);
        if let (Some(l), Some(r)) = (at("lhip"), at("rhip")) {
            init[adr + 3..adr + 7].copy_from_slice(&ik::heading_quat(l, r));
        }
    }
    let (mut r0, v0) = ik::initial_state(
        &mut sim,
        &sites,
        &f0,
        &f1,
        1.0 / motion.fps,
        &init,
        &settings,
    )?;
    let mut floor_offset = 0.0;
    if let (FloorAlign::Model, Some(adr)) = (cfg.floor_align, root_adr) {
        sim.data_mut().qpos_mut().copy_from_slice(&r0.qpos);
        sim.kinematics();
        if let Some(lowest) = sim.lowest_point().filter(|z| *z < 0.0) {
            // moving clip and root together leaves every site residual, so the IK solution
            // moves with the clip, its errors and v0 unchanged
            floor_offset = -lowest;
            r0.qpos[adr + 2] += floor_offset;
            for frame in &mut motion.frames {
                for p in frame.iter_mut() {
                    p[2] += floor_offset;
                }
            }
            task = TrackingTask::new(&sim, motion.clone(), &site_map, &cfg.cost)?;
        }
    }
    let (_, nv, _, na) = sim.dims();
    let mut state = vec![0.0];
    state.extend(&r0.qpos);
    state.extend(&v0[..nv]);
    // activations start at the position targets of the initial pose, so the servos hold it
    state.extend(std::iter::repeat_n(0.0, na));
    sim.set_state(&state);
    sim.kinematics();
    let clearance = sim.lowest_point().unwrap_or(0.0);
    let hold = hold_controls(&sim);
    let mut st = sim.state();
    let (nq, _, nu, _) = sim.dims();
    for (i, u) in hold.iter().enumerate().take(nu) {
        // SAFETY: actuator_actadr has nu entries; -1 marks an actuator without activation.
        let adr = unsafe { *sim.model().ffi().actuator_actadr.add(i) };
        if adr >= 0 {
            st[1 + nq + nv + adr as usize] = *u;
        }
    }
    sim.set_state(&st);
    let steps = (motion.duration() / sim.timestep()).floor() as usize;
    Ok(Episode {
        sim,
        task: Arc::new(task),
        root,
        ik_error: (r0.mean_error, r0.max_error),
        floor: (floor_offset, clearance),
        steps,
    })
}

/// Controls whose position targets equal the current joint angles (inverts section C.3's
/// affine map `force = gain·a + bias0 + bias1·q`, i.e. `a = −(bias0 + bias1·q)/gain`).
pub fn hold_controls(sim: &Sim) -> Vec<f64> {
    let m = sim.model().ffi();
    let (_, _, nu, _) = sim.dims();
    let q = sim.data().qpos();
    let range = sim.ctrl_range();
    let mut u = vec![0.0; nu];
    for i in 0..nu {
        // SAFETY: actuator arrays: trntype nu, trnid 2·nu, gainprm/biasprm 10·nu; jnt_qposadr njnt.
        let (trntype, joint, gain, b0, b1) = unsafe {
            (
                *m.actuator_trntype.add(i) as u32,
                *m.actuator_trnid.add(2 * i) as usize,
                *m.actuator_gainprm.add(10 * i),
                *m.actuator_biasprm.add(10 * i),
                *m.actuator_biasprm.add(10 * i + 1),
            )
        };
        // only joint transmissions (mjTRN_JOINT) have a joint angle to hold
        if trntype != 0 {
            continue;
        }
        let adr = unsafe { *m.jnt_qposadr.add(joint) } as usize;
        if gain != 0.0 {
            u[i] = (-(b0 + b1 * q[adr]) / gain).clamp(range[i][0], range[i][1]);
        }
    }
    u
}

/// Result of tracking one clip.
pub struct TrackResult {
    /// Per-clip summary.
    pub summary: ClipSummary,
    /// Per-iteration timing means (derivatives, cost derivatives, backward, rollouts, total).
    pub timing: planners::IterStats,
    /// Planner iterations run.
    pub iterations: usize,
    /// First-frame IK error (mean, max).
    pub ik_error: (f64, f64),
    /// [`Episode::floor`].
    pub floor: (f64, f64),
    /// Every state the simulation passed through, with the controls applied there (for
    /// benchmarks that time the planner's work at the states it met).
    pub visited: Vec<(Vec<f64>, Vec<f64>)>,
}

/// Tracks one clip; logs to `viz` and `metrics` when given. `viz` carries the `global_step` of
/// the clip's first step in the recording (`--eval` puts its clips one after another there).
pub fn track_clip(
    cfg: &TrackConfig,
    motion_path: &Path,
    viz: Option<(&Viz, i64)>,
    mut metrics: Option<&mut Metrics>,
    wall_offset: f64,
) -> Result<TrackResult> {
    let (viz, viz_step) = (viz.map(|(v, _)| v), viz.map_or(0, |(_, s)| s));
    let mut ep = episode(cfg, motion_path)?;
    let task = ep.task.clone();
    let horizon = knots(cfg.horizon_s, ep.sim.timestep());
    // sync: the planner steps with the agent; async: it plans on its own thread
    let (planner_thread, mut sync_planner) = match cfg.mode {
        Mode::Sync => {
            // the track config names no backend yet: the cost derivatives run on flex
            let mut p = planners::by_name(&cfg.planner, &crate::Backend::Flex.autodiff())?;
            p.allocate(&ep.sim, task.as_ref(), horizon);
            p.reset(horizon, Some(&hold_controls(&ep.sim)));
            (None, Some(p))
        }
        Mode::Async => (Some(interactive::PlannerThread::start(cfg, &ep)?), None),
    };
    let mut errors = TrackingErrors::new(ep.root);
    let (_, _, nu, _) = ep.sim.dims();
    let mut ctrl = vec![0.0; nu];
    let mut recorder = StepRecorder::new(cfg, &task);
    recorder.step_offset = viz_step;
    if let Some(v) = viz {
        StepRecorder::ground(v)?;
    }
    let pb = bar(ep.steps as u64, &task.motion().name);
    let mut timing = planners::IterStats::default();
    let mut iterations = 0usize;
    let t_start = Instant::now();
    let mut visited = Vec::with_capacity(ep.steps);
    for step in 0..ep.steps {
        if stop_requested() {
            break;
        }
        let state = ep.sim.state();
        let mut last = None;
        match sync_planner.as_mut() {
            Some(p) if step % cfg.plan_every != 0 => {
                p.action_from_policy(&mut ctrl, Some(&state), state[0]);
            }
            Some(p) => {
                for it in control_tick(
                    p.as_mut(),
                    task.as_ref(),
                    &state,
                    &mut ctrl,
                    horizon,
                    cfg.iterations_per_step,
                )? {
                    accumulate(&mut timing, &it);
                    iterations += 1;
                    last = Some(it);
                }
            }
            None => {
                // pace the agent: simulated time × slowdown must not run ahead of wall time
                let target = state[0] * cfg.slowdown;
                let el = t_start.elapsed().as_secs_f64();
                if target > el {
                    std::thread::sleep(std::time::Duration::from_secs_f64(target - el));
                }
                if let Some(p) = &planner_thread {
                    p.act(&state, &mut ctrl);
                }
            }
        }
        visited.push((state.clone(), ctrl.clone()));
        if let Err(e) = ep.sim.step(&ctrl, 1) {
            errors.simulation_failed();
            pb.finish_and_clear();
            eprintln!(
                "{}: simulation unstable at step {step}: {e}",
                task.motion().name
            );
            break;
        }
        ep.sim.kinematics();
        let t = ep.sim.time();
        let m = task.site_positions(&ep.sim);
        let m_hat = task.reference(t);
        let errs = errors.push(&m, &m_hat);
        pb.inc(1);
        if step % 10 == 0 {
            pb.set_message(format!(
                "mean err {:.3} m",
                errors.step_mean.last().copied().unwrap_or(0.0)
            ));
        }
        let draw = viz.filter(|_| step % cfg.draw_every == 0);
        if metrics.is_none() && draw.is_none() {
            // nothing records this step (a benchmark, or a clip of an --eval folder between
            // frames): skip the cost terms
            continue;
        }
        recorder.record(
            &Step {
                sim: &ep.sim,
                task: &task,
                ctrl: &ctrl,
                errors: &errors,
                site_errors: &errs,
                sites: &m,
                reference: &m_hat,
                root: ep.root,
                step: step as u64,
                wall: wall_offset + t_start.elapsed().as_secs_f64(),
                planner: last.as_ref(),
            },
            metrics.as_deref_mut(),
            draw,
            &[],
        )?;
    }
    pb.finish_and_clear();
    let wall = t_start.elapsed().as_secs_f64();
    if let Some(mut p) = planner_thread {
        (iterations, timing) = p.stop()?;
    }
    let timing = per_iteration(timing, iterations);
    let simulated = errors.step_mean.len() as f64 * ep.sim.timestep();
    let rtf = if wall > 0.0 { simulated / wall } else { 0.0 };
    Ok(TrackResult {
        summary: errors.summary(&task.motion().name, rtf, cfg.planner_name()),
        timing,
        iterations,
        ik_error: ep.ik_error,
        floor: ep.floor,
        visited,
    })
}

/// One control step's outcome, as [`StepRecorder::record`] writes it.
pub(crate) struct Step<'a> {
    pub sim: &'a Sim,
    pub task: &'a TrackingTask,
    /// The control applied.
    pub ctrl: &'a [f64],
    pub errors: &'a TrackingErrors,
    /// Each site's error at the state reached.
    pub site_errors: &'a [f64],
    /// Model sites and reference markers at the state reached.
    pub sites: &'a [[f64; 3]],
    pub reference: &'a [[f64; 3]],
    pub root: usize,
    /// 0-based control step (the metrics row is `step + 1`).
    pub step: u64,
    /// Wall time of the run [s].
    pub wall: f64,
    /// The planner iteration behind the control, when known.
    pub planner: Option<&'a planners::IterStats>,
}

/// Writes a step's metrics row (`eval/site_error_*`, `cost/*`, planner time) and its rerun
/// frame (bodies, reference markers, error segments, follow camera, the same scalars).
pub(crate) struct StepRecorder {
    /// Added to the step on the recording's `global_step` timeline.
    pub(crate) step_offset: i64,
    markers: Vec<String>,
    term_names: Vec<String>,
    residual: Vec<f64>,
}

impl StepRecorder {
    pub(crate) fn new(cfg: &TrackConfig, task: &TrackingTask) -> Self {
        Self {
            step_offset: 0,
            markers: cfg.site_map.keys().cloned().collect(),
            term_names: task
                .terms()
                .iter()
                .map(|t| format!("cost/{}", t.name))
                .collect(),
            residual: vec![0.0; task.residual_dim()],
        }
    }

    /// The floor, once per recording.
    pub(crate) fn ground(viz: &Viz) -> Result<()> {
        viz.rec().log_static(
            "world/ground",
            &rerun::Boxes3D::from_centers_and_half_sizes(
                [[0.0f32, 0.0, -0.01]],
                [[5.0f32, 5.0, 0.01]],
            )
            .with_colors([rerun::Color::from_rgb(60, 70, 90)]),
        )?;
        Ok(())
    }

    /// `extra`: further metrics columns (the interactive loop's clip time and pushes).
    pub(crate) fn record(
        &mut self,
        s: &Step,
        metrics: Option<&mut Metrics>,
        viz: Option<&Viz>,
        extra: &[(&str, f64)],
    ) -> Result<()> {
        // each term of eq. 5.3 at the state reached, with the control that was applied
        let t = s.sim.time();
        s.task.residual(s.sim, t, s.ctrl, &mut self.residual);
        let terms = s.task.term_costs(&self.residual);
        let step_cost: f64 = terms.iter().sum();
        if let Some(mt) = metrics {
            let mut row: Vec<(&str, f64)> = vec![
                (
                    "eval/site_error_mean",
                    *s.errors.step_mean.last().expect("pushed"),
                ),
                (
                    "eval/site_error_max",
                    *s.errors.step_max.last().expect("pushed"),
                ),
            ];
            if let Some(it) = s.planner {
                row.extend([
                    ("cost/planner", it.cost_after),
                    ("charts/planner_iteration_s", it.total_s),
                ]);
            }
            row.push(("cost/total", step_cost));
            row.extend(
                self.term_names
                    .iter()
                    .map(String::as_str)
                    .zip(terms.iter().copied()),
            );
            row.extend_from_slice(extra);
            mt.row(s.step + 1, s.wall, &row)?;
        }
        let Some(v) = viz else {
            return Ok(());
        };
        v.set_step("global_step", self.step_offset + s.step as i64);
        log_geoms(v, s.sim, "world/humanoid", Some([200, 150, 100, 255]))?;
        let f32s = |p: &[f64; 3]| [p[0] as f32, p[1] as f32, p[2] as f32];
        let refs: Vec<[f32; 3]> = s.reference.iter().map(f32s).collect();
        v.spheres("world/reference", &refs, 0.03, [40, 220, 40, 255])?;
        // each site's error as a line from the model's site to its reference
        let pairs: Vec<([f32; 3], [f32; 3])> = s
            .sites
            .iter()
            .zip(&refs)
            .map(|(a, &b)| (f32s(a), b))
            .collect();
        v.segments("world/site_error", &pairs, &[[230, 40, 40, 255]], None)?;
        v.look_at_camera(
            "world/follow_camera",
            f32s(&s.sites[s.root]),
            [1.2, -3.2, 0.6],
        )?;
        for (name, e) in self.markers.iter().zip(s.site_errors) {
            v.scalar(&format!("eval/site_error/{name}"), *e)?;
        }
        v.scalar("cost/total", step_cost)?;
        for (name, c) in self.term_names.iter().zip(&terms) {
            v.scalar(name, *c)?;
        }
        if let Some(it) = s.planner {
            v.scalar("cost/planner", it.cost_after)?;
            v.scalar("charts/planner_iteration_s", it.total_s)?;
        }
        for (name, x) in extra {
            v.scalar(name, *x)?;
        }
        Ok(())
    }
}

/// Knots of a horizon in seconds.
pub(crate) fn knots(horizon_s: f64, dt: f64) -> usize {
    ((horizon_s / dt).round() as usize).max(2)
}

/// Summed timings over `n` iterations as per-iteration means.
fn per_iteration(mut acc: planners::IterStats, n: usize) -> planners::IterStats {
    let n = n.max(1) as f64;
    for v in [
        &mut acc.derivatives_s,
        &mut acc.cost_derivatives_s,
        &mut acc.backward_s,
        &mut acc.rollouts_s,
        &mut acc.total_s,
        &mut acc.knots_exact,
    ] {
        *v /= n;
    }
    acc
}

fn accumulate(acc: &mut planners::IterStats, it: &planners::IterStats) {
    acc.derivatives_s += it.derivatives_s;
    acc.cost_derivatives_s += it.cost_derivatives_s;
    acc.backward_s += it.backward_s;
    acc.rollouts_s += it.rollouts_s;
    acc.total_s += it.total_s;
    acc.knots_exact += it.knots_exact;
}

impl TrackConfig {
    /// The humanoid seen by the follow camera and in 3-D.
    fn scene_views(&self) -> rerun::blueprint::ContainerLike {
        Horizontal::new([
            Spatial2DView::new("following the pelvis")
                .with_origin("world/follow_camera")
                .with_contents(["/world/**"])
                .into(),
            Spatial3DView::new("humanoid").with_origin("world").into(),
        ])
        .into()
    }

    /// The planner's registry name.
    pub fn planner_name(&self) -> &'static str {
        match self.planner {
            PlannerConfig::Ilqg(_) => "ilqg",
            PlannerConfig::Sampling(_) => "sampling",
        }
    }
}

impl TrackArgs {
    /// The config keys these options set, as `--set` overrides, so they are parsed and
    /// range-checked exactly like the config file's own values: `--seconds`, `--model` and
    /// `--site-map` (its `marker = "site name"` pairs replace `site_map`).
    pub fn overrides(&self) -> Result<Vec<String>> {
        let quoted = |s: &str| toml::Value::String(s.to_string()).to_string();
        let mut sets = Vec::new();
        if let Some(s) = self.seconds {
            sets.push(format!("seconds={}", toml::Value::Float(s)));
        }
        if let Some(m) = &self.model {
            sets.push(format!("model={}", quoted(&m.display().to_string())));
        }
        if let Some(p) = &self.site_map {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("--site-map {}: cannot be read", p.display()))?;
            let expected = "`marker = \"site name\"` lines";
            let table: toml::Table =
                toml::from_str(&text).map_err(|e| crate::config::ConfigError::Field {
                    path: p.clone(),
                    key: "(top level)".into(),
                    message: format!("expected {expected}: {}", e.to_string().trim()),
                })?;
            let mut pairs = Vec::new();
            for (marker, site) in &table {
                let site = site
                    .as_str()
                    .ok_or_else(|| crate::config::ConfigError::Field {
                        path: p.clone(),
                        key: marker.clone(),
                        message: format!("expected a site name string ({expected}), found {site}"),
                    })?;
                pairs.push(format!("{} = {}", quoted(marker), quoted(site)));
            }
            sets.push(format!("site_map={{ {} }}", pairs.join(", ")));
        }
        Ok(sets)
    }
}

/// Loads the config with the track-specific CLI and resolves the clip.
pub fn load_config(args: &RunArgs, targs: &TrackArgs) -> Result<TrackConfig> {
    let mut sets = args.set.clone();
    sets.extend(targs.overrides()?);
    let path = args.config_path(TrackConfig::DEFAULT_CONFIG);
    let mut cfg: TrackConfig = config::load(&path, &sets)?.config;
    prepare(&mut cfg, targs)?;
    Ok(cfg)
}

/// Resolves `--motion` (or the config's clip) and names the run after it (`eval` with
/// `--eval`).
fn prepare(cfg: &mut TrackConfig, targs: &TrackArgs) -> Result<(String, u64)> {
    let motion = targs
        .motion
        .clone()
        .unwrap_or_else(|| cfg.motion.display().to_string());
    cfg.motion = resolve_motion(&motion, &motions_dir(cfg))?;
    let name = match &targs.eval {
        Some(_) => "eval".to_string(),
        None => cfg
            .motion
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
    };
    Ok((name, cfg.seed))
}

/// `summary.json` of a tracking run; its keys are an interface (README "track").
#[derive(Debug, Serialize)]
pub struct Summary {
    /// `track`.
    pub experiment: &'static str,
    /// The run folder's name.
    pub run: String,
    /// `ilqg` or `sampling`.
    pub planner: &'static str,
    /// `sync` or `async`.
    pub mode: Mode,
    /// Per clip, by name.
    pub clips: BTreeMap<String, ClipSummary>,
    /// Figure 5.5: the success rate of both failure criteria at each threshold τ.
    pub success_vs_tau: SuccessVsTau,
    /// The first clip's planner time per iteration, by part [s].
    pub planner_time_per_iteration_s: IterationTimes,
    /// The first clip's fraction of knots whose dynamics derivatives were computed, not
    /// reused (iLQG; 0 for sampling).
    pub derivative_knots_exact: f64,
    /// Wall time of the run [s].
    pub wall_time_s: f64,
    /// The resolved config.
    pub config: TrackConfig,
}

/// `summary.json["success_vs_tau"]`.
#[derive(Debug, Serialize)]
pub struct SuccessVsTau {
    /// Thresholds τ (m).
    pub tau: Vec<f64>,
    /// Success rate under `T^max_τ`.
    pub max: Vec<f64>,
    /// Success rate under `T^mean_τ`.
    pub mean: Vec<f64>,
}

/// `summary.json["planner_time_per_iteration_s"]`.
#[derive(Debug, Serialize)]
pub struct IterationTimes {
    /// Dynamics derivatives.
    pub derivatives: f64,
    /// Cost derivatives.
    pub cost_derivatives: f64,
    /// Backward pass.
    pub backward: f64,
    /// Rollouts.
    pub rollouts: f64,
    /// The whole iteration.
    pub total: f64,
}

/// `track`: one clip (default) or `--eval DIR`. Returns the exit code.
pub fn run(args: &RunArgs, targs: &TrackArgs) -> Result<i32> {
    if targs.interactive {
        return interactive::run(args, targs);
    }
    let clips = match &targs.eval {
        Some(dir) => {
            let c = clips_in(dir)?;
            if c.is_empty() {
                bail!(
                    "--eval {}: no .xml or .csv clips in the folder",
                    dir.display()
                );
            }
            Some(c)
        }
        None => None,
    };
    let Started { cfg, run, viz, .. } =
        crate::run::start(args, &targs.overrides()?, |cfg| prepare(cfg, targs))?;
    let clips = clips.unwrap_or_else(|| vec![cfg.motion.clone()]);
    let mut metrics = Metrics::open(&run.dir, None)?;
    let mut results = Vec::new();
    let mut viz_step = 0i64;
    for clip in &clips {
        let r = track_clip(
            &cfg,
            clip,
            Some((&viz, viz_step)),
            if clips.len() == 1 {
                Some(&mut metrics)
            } else {
                None
            },
            run.wall_time(),
        )?;
        let s = &r.summary;
        println!(
            "{:<14} frames {:>4}  MPJPE-g {:.4} m  MPJPE-l {:.4} m (PHC {:.4})  success T^max_0.5 {}  T^mean_0.5 {}  real-time factor {:.3}  (IK: mean {:.3} m, max {:.3} m; clip moved up {:+.3} m, lowest geom at {:+.3} m)",
            s.clip, s.frames, s.mpjpe_g, s.mpjpe_l, s.mpjpe_l_phc, s.success_max_0_5, s.success_mean_0_5, s.realtime_factor, r.ik_error.0, r.ik_error.1, r.floor.0, r.floor.1
        );
        viz_step += r.summary.frames as i64;
        results.push(r);
        if stop_requested() {
            break;
        }
    }
    metrics.flush()?;
    write_outputs(&run, cfg, &results)?;
    let rrd = viz.finish()?;
    println!("recording: {}", rrd.display());
    Ok(if stop_requested() {
        crate::cli::EXIT_INTERRUPTED
    } else {
        0
    })
}

/// `summary.json`, the tables and their plots of the clips tracked (the first one's planner
/// timing).
fn write_outputs(run: &Run, cfg: TrackConfig, results: &[TrackResult]) -> Result<()> {
    let taus: Vec<f64> = (0..=40).map(|i| i as f64 * 0.025).collect();
    let worst_max: Vec<f64> = results.iter().map(|r| r.summary.worst_max_error).collect();
    let worst_mean: Vec<f64> = results.iter().map(|r| r.summary.worst_mean_error).collect();
    let (sr_max, sr_mean) = (
        success_curve(&worst_max, &taus),
        success_curve(&worst_mean, &taus),
    );
    write_tables(run, results, &taus, &sr_max, &sr_mean)?;
    let timing = results
        .first()
        .map(|r| r.timing.clone())
        .unwrap_or_default();
    let summary = Summary {
        experiment: TrackConfig::NAME,
        run: run.name.clone(),
        planner: cfg.planner_name(),
        mode: cfg.mode,
        clips: results
            .iter()
            .map(|r| (r.summary.clip.clone(), r.summary.clone()))
            .collect(),
        success_vs_tau: SuccessVsTau {
            tau: taus,
            max: sr_max,
            mean: sr_mean,
        },
        planner_time_per_iteration_s: IterationTimes {
            derivatives: timing.derivatives_s,
            cost_derivatives: timing.cost_derivatives_s,
            backward: timing.backward_s,
            rollouts: timing.rollouts_s,
            total: timing.total_s,
        },
        derivative_knots_exact: timing.knots_exact,
        wall_time_s: run.wall_time(),
        config: cfg,
    };
    run.write_summary(&summary)?;
    Ok(())
}

/// `results.csv`, `success_vs_tau.csv` and their PNGs (figures 5.4 and 5.5).
fn write_tables(
    run: &Run,
    results: &[TrackResult],
    taus: &[f64],
    sr_max: &[f64],
    sr_mean: &[f64],
) -> Result<()> {
    let mut csv = String::from(
        "clip,frames,mpjpe_g,mpjpe_l,mpjpe_l_phc,success_max_0_5,success_mean_0_5,realtime_factor\n",
    );
    for r in results {
        let s = &r.summary;
        csv.push_str(&format!(
            "{},{},{:.5},{:.5},{:.5},{},{},{:.4}\n",
            s.clip,
            s.frames,
            s.mpjpe_g,
            s.mpjpe_l,
            s.mpjpe_l_phc,
            s.success_max_0_5,
            s.success_mean_0_5,
            s.realtime_factor
        ));
    }
    crate::run::write_atomic(&run.path("results.csv"), csv.as_bytes())?;
    let mut sr = String::from("tau,success_max,success_mean\n");
    for i in 0..taus.len() {
        sr.push_str(&format!(
            "{:.3},{:.4},{:.4}\n",
            taus[i], sr_max[i], sr_mean[i]
        ));
    }
    crate::run::write_atomic(&run.path("success_vs_tau.csv"), sr.as_bytes())?;
    std::fs::create_dir_all(run.path("plots"))?;
    let curve = |label: &str, y: &[f64]| crate::plot::Curve {
        label: label.into(),
        x: taus.to_vec(),
        mean: y.to_vec(),
        std: vec![0.0; y.len()],
    };
    crate::plot::draw(
        &run.path("plots/success_vs_tau.png"),
        "success rate vs termination threshold",
        "τ (m)",
        "success rate",
        &[curve("T^max", sr_max), curve("T^mean", sr_mean)],
        false,
    )?;
    // figure 5.4: clips in ascending order of their local error
    let mut by_error: Vec<&ClipSummary> = results.iter().map(|r| &r.summary).collect();
    by_error.sort_by(|a, b| a.mpjpe_l.total_cmp(&b.mpjpe_l));
    let mut per_clip = String::from("rank,clip,mpjpe_l,mpjpe_g\n");
    for (i, c) in by_error.iter().enumerate() {
        per_clip.push_str(&format!(
            "{},{},{:.5},{:.5}\n",
            i + 1,
            c.clip,
            c.mpjpe_l,
            c.mpjpe_g
        ));
    }
    crate::run::write_atomic(&run.path("per_clip_errors.csv"), per_clip.as_bytes())?;
    let sorted: Vec<f64> = by_error.iter().map(|c| c.mpjpe_l).collect();
    let xs: Vec<f64> = (0..sorted.len()).map(|i| i as f64).collect();
    let c = crate::plot::Curve {
        label: "MPJPE-l".into(),
        x: xs,
        mean: sorted,
        std: vec![0.0; results.len()],
    };
    if results.len() > 1 {
        crate::plot::draw(
            &run.path("plots/per_clip_errors.png"),
            "per-clip tracking error (sorted)",
            "clip",
            "MPJPE-l (m)",
            &[c],
            false,
        )?;
    }
    Ok(())
}
