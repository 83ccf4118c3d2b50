//! `track --interactive`: the design loop chapter 5 sells ("any parameter change [is]
//! immediately reflected in the performance of the controller", thesis ~6724-6730), as
//! MuJoCo MPC's GUI gives it: the planner runs asynchronously at `1/slowdown` of real time,
//! the run's config file is watched and its live keys act at the next planning iteration,
//! and the terminal's keys pause, step, change speed, restart or switch clips, push the
//! pelvis and switch planners, until `q`.
//!
//! Threads: the agent (this one: keys, file, pacing, the simulation, the outputs), the
//! planner (plans from the latest state, takes new settings between iterations) and the
//! keyboard reader. The planner never sees pushes: they are disturbances of the world.
use std::collections::{BTreeMap, VecDeque};
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use crossterm::event::{self, Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use envs::motion::clips_in;
use envs::tasks::TrackingTask;
use rerun::blueprint::{Blueprint, Horizontal, TextLogView, TimeSeriesView, Vertical};
use serde::{Deserialize, Serialize};

use super::{
    episode, hold_controls, knots, Episode, Step, StepRecorder, TrackArgs, TrackConfig, TrackResult,
};
use crate::cli::RunArgs;
use crate::planners::{self, ilqg::IlqgSettings, sampling::SamplingSettings, Planner};
use crate::planners::{IterStats, PlannerConfig, Policy};
use crate::run::{Experiment, Metrics, Run, Started};
use crate::tracking::TrackingErrors;
use crate::viz::Viz;

/// `[interactive]` of a track config: what the keys do (`track --interactive` only).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InteractiveSettings {
    /// Impulse of one arrow key on the pelvis' body [N·s], applied as a force over one
    /// control step (MuJoCo `xfrc_applied`).
    pub push_impulse: f64,
    /// Factor on `slowdown` of one `-` (slower) or `+` (faster) key.
    pub speed_factor: f64,
}

impl Default for InteractiveSettings {
    fn default() -> Self {
        Self {
            push_impulse: 15.0,
            speed_factor: 1.5,
        }
    }
}

/// Config keys that take effect while the run goes (dotted prefixes); every other key is
/// refused with its name until the run is restarted.
pub const LIVE_KEYS: [&str; 6] = [
    "cost.",
    "planner.",
    "horizon_s",
    "slowdown",
    "draw_every",
    "interactive.",
];

fn is_live(key: &str) -> bool {
    LIVE_KEYS
        .iter()
        .any(|p| key == p.trim_end_matches('.') || (p.ends_with('.') && key.starts_with(p)))
}

/// One key's command.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Command {
    Pause,
    StepOnce,
    Slower,
    Faster,
    Restart,
    NextClip,
    PreviousClip,
    /// Direction of the push in the ground plane (unit x or y).
    Push([f64; 2]),
    SwitchPlanner,
    Quit,
}

/// The keys, as the README and the start-up line show them.
pub const KEYS: &str = "space pause/resume · . step (paused) · -/+ slower/faster · r restart · n/p next/previous clip · arrows push pelvis ±x/±y · m iLQG/sampling · q quit";

fn command(k: &KeyEvent) -> Option<Command> {
    if k.kind == KeyEventKind::Release {
        return None;
    }
    Some(match k.code {
        KeyCode::Char('c') if k.modifiers.contains(KeyModifiers::CONTROL) => Command::Quit,
        KeyCode::Char(' ') => Command::Pause,
        KeyCode::Char('.') => Command::StepOnce,
        KeyCode::Char('-') => Command::Slower,
        KeyCode::Char('+') | KeyCode::Char('=') => Command::Faster,
        KeyCode::Char('r') => Command::Restart,
        KeyCode::Char('n') => Command::NextClip,
        KeyCode::Char('p') => Command::PreviousClip,
        KeyCode::Right => Command::Push([1.0, 0.0]),
        KeyCode::Left => Command::Push([-1.0, 0.0]),
        KeyCode::Up => Command::Push([0.0, 1.0]),
        KeyCode::Down => Command::Push([0.0, -1.0]),
        KeyCode::Char('m') => Command::SwitchPlanner,
        KeyCode::Char('q') | KeyCode::Esc => Command::Quit,
        _ => return None,
    })
}

/// The terminal in raw mode (restored on drop, also when the run fails), with a reader
/// thread turning key presses into commands.
struct Terminal {
    keys: Receiver<Command>,
    width: usize,
}

impl Terminal {
    fn open() -> Result<Self> {
        crossterm::terminal::enable_raw_mode().context(
            "--interactive reads keys from a terminal: run it in one (stdin is not a TTY)",
        )?;
        let (tx, keys) = mpsc::channel();
        std::thread::spawn(move || {
            while let Ok(ev) = event::read() {
                if let Event::Key(k) = ev {
                    if let Some(c) = command(&k) {
                        if tx.send(c).is_err() {
                            break;
                        }
                    }
                }
            }
        });
        let width = crossterm::terminal::size()
            .map(|(w, _)| w as usize)
            .unwrap_or(100);
        Ok(Self { keys, width })
    }

    /// Redraws the status line in place (cut to the terminal's width, so it never wraps).
    fn status(&self, line: &str) {
        let cut: String = line.chars().take(self.width.saturating_sub(1)).collect();
        print!("\r\x1b[2K{cut}");
        let _ = std::io::stdout().flush();
    }

    /// A line above the status line.
    fn say(&self, line: &str) {
        print!("\r\x1b[2K{line}\r\n");
        let _ = std::io::stdout().flush();
    }
}

impl Drop for Terminal {
    fn drop(&mut self) {
        let _ = crossterm::terminal::disable_raw_mode();
        println!();
    }
}

/// Watches the config file (the `notify` crate on its folder, since editors save by
/// renaming a new file over the old; polling when no watcher can be set up) and hands over
/// its text when it changed.
struct ConfigWatch {
    path: PathBuf,
    events: Receiver<()>,
    _watcher: Option<notify::RecommendedWatcher>,
    last_text: String,
    /// A burst of events is read once it has been quiet this long (editors write in steps).
    quiet: Duration,
    pending: Option<Instant>,
    last_poll: Instant,
}

impl ConfigWatch {
    fn new(path: &Path) -> Result<(Self, Option<String>)> {
        use notify::Watcher;
        let last_text = fs::read_to_string(path)
            .with_context(|| format!("{}: cannot be read", path.display()))?;
        let (tx, events) = mpsc::channel();
        let name = path.file_name().map(|n| n.to_os_string());
        let watcher = notify::recommended_watcher(move |res: notify::Result<notify::Event>| {
            if let Ok(ev) = res {
                if ev.paths.iter().any(|p| p.file_name() == name.as_deref()) {
                    let _ = tx.send(());
                }
            }
        })
        .and_then(|mut w| {
            let dir = path
                .parent()
                .filter(|d| !d.as_os_str().is_empty())
                .unwrap_or(Path::new("."));
            w.watch(dir, notify::RecursiveMode::NonRecursive)?;
            Ok(w)
        });
        let (watcher, note) = match watcher {
            Ok(w) => (Some(w), None),
            Err(e) => (
                None,
                Some(format!(
                    "config watch: {e}; polling {} every 0.5 s instead",
                    path.display()
                )),
            ),
        };
        Ok((
            Self {
                path: path.to_path_buf(),
                events,
                _watcher: watcher,
                last_text,
                quiet: Duration::from_millis(100),
                pending: None,
                last_poll: Instant::now(),
            },
            note,
        ))
    }

    /// Whether the file's text changed since the last call that said so.
    fn changed(&mut self) -> bool {
        if self.events.try_iter().count() > 0 {
            self.pending = Some(Instant::now());
        }
        let due = match (&self._watcher, self.pending) {
            (Some(_), Some(t)) => t.elapsed() >= self.quiet,
            (Some(_), None) => false,
            (None, _) => self.last_poll.elapsed() >= Duration::from_millis(500),
        };
        if !due {
            return false;
        }
        self.pending = None;
        self.last_poll = Instant::now();
        match fs::read_to_string(&self.path) {
            Ok(text) if text != self.last_text => {
                self.last_text = text;
                true
            }
            _ => false,
        }
    }
}

/// Dotted leaf keys of a config and their values as TOML text.
fn leaves(cfg: &TrackConfig) -> BTreeMap<String, String> {
    fn walk(prefix: &str, v: &toml::Value, out: &mut BTreeMap<String, String>) {
        match v {
            toml::Value::Table(t) if !t.is_empty() => {
                for (k, v) in t {
                    let key = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    walk(&key, v, out);
                }
            }
            other => {
                out.insert(prefix.to_string(), other.to_string());
            }
        }
    }
    let mut out = BTreeMap::new();
    if let Ok(v) = toml::Value::try_from(cfg) {
        walk("", &v, &mut out);
    }
    out
}

/// `(key, old, new)` of every leaf that differs (a key on one side only: `-`).
fn diff(old: &TrackConfig, new: &TrackConfig) -> Vec<(String, String, String)> {
    let (a, b) = (leaves(old), leaves(new));
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    let dash = "-".to_string();
    keys.into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| {
            (
                k.clone(),
                a.get(k).unwrap_or(&dash).clone(),
                b.get(k).unwrap_or(&dash).clone(),
            )
        })
        .collect()
}

/// The header of `changes.csv`; a change acts from metrics row `step + 1` on.
pub const CHANGES_COLUMNS: [&str; 8] = [
    "step",
    "sim_time",
    "wall_time",
    "source",
    "key",
    "old",
    "new",
    "outcome",
];

/// What the agent hands the planner thread between iterations.
#[derive(Default)]
struct PlanUpdate {
    task: Option<Arc<TrackingTask>>,
    planner: Option<PlannerConfig>,
    horizon: Option<usize>,
}

/// The planner thread's side of the exchange.
struct Shared {
    stop: AtomicBool,
    state: Mutex<Vec<f64>>,
    policy: Mutex<Box<dyn Policy>>,
    update: Mutex<PlanUpdate>,
    last: Mutex<Option<IterStats>>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    // a panicking planner thread is reported by its join; its data is still usable here
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// The asynchronous planner of one episode (`mode = "async"` and `--interactive`).
pub(super) struct PlannerThread {
    shared: Arc<Shared>,
    handle: Option<std::thread::JoinHandle<Result<(usize, IterStats)>>>,
}

/// The knots a planner is allocated for: room for a horizon of up to 1 s typed in later
/// without a rebuild.
fn capacity(horizon: usize, dt: f64) -> usize {
    horizon.max(knots(1.0, dt))
}

fn build_planner(
    cfg: &PlannerConfig,
    sim: &envs::Sim,
    task: &TrackingTask,
    horizon: usize,
    initial: &[f64],
) -> Result<Box<dyn Planner>> {
    let mut p = planners::by_name(cfg, &crate::Backend::Flex.autodiff())?;
    p.allocate(sim, task, capacity(horizon, sim.timestep()));
    p.reset(horizon, Some(initial));
    Ok(p)
}

impl PlannerThread {
    /// Builds the config's planner for the episode and starts planning from its state.
    pub(super) fn start(cfg: &TrackConfig, ep: &Episode) -> Result<Self> {
        let sim = ep.sim.fork();
        let dt = sim.timestep();
        let mut horizon = knots(cfg.horizon_s, dt);
        let hold = hold_controls(&sim);
        let mut planner = build_planner(&cfg.planner, &sim, &ep.task, horizon, &hold)?;
        let mut allocated = capacity(horizon, dt);
        let shared = Arc::new(Shared {
            stop: AtomicBool::new(false),
            state: Mutex::new(sim.state()),
            policy: Mutex::new(planner.policy()),
            update: Mutex::new(PlanUpdate::default()),
            last: Mutex::new(None),
        });
        let (sh, mut task, mut settings) = (shared.clone(), ep.task.clone(), cfg.planner.clone());
        let handle = std::thread::spawn(move || -> Result<(usize, IterStats)> {
            let (mut n, mut acc) = (0usize, IterStats::default());
            while !sh.stop.load(Ordering::Relaxed) {
                let up = std::mem::take(&mut *lock(&sh.update));
                let state = lock(&sh.state).clone();
                if let Some(t) = up.task {
                    task = t;
                }
                let mut rebuild = false;
                if let Some(h) = up.horizon {
                    horizon = h;
                    rebuild |= h > allocated;
                }
                if let Some(p) = up.planner {
                    settings = p;
                    rebuild |= !planner.set_settings(&settings);
                }
                if rebuild {
                    // the new planner starts from the action the old one gives now
                    let mut u = hold.clone();
                    lock(&sh.policy).action(&mut u, Some(&state), state[0]);
                    planner = build_planner(&settings, &sim, &task, horizon, &u)?;
                    allocated = capacity(horizon, dt);
                }
                planner.set_state(&state);
                let it = planner.optimize_policy(task.as_ref(), horizon)?;
                super::accumulate(&mut acc, &it);
                n += 1;
                *lock(&sh.policy) = planner.policy();
                *lock(&sh.last) = Some(it);
            }
            Ok((n, acc))
        });
        Ok(Self {
            shared,
            handle: Some(handle),
        })
    }

    /// Hands the planner the agent's state and writes the latest policy's action for it.
    pub(super) fn act(&self, state: &[f64], ctrl: &mut [f64]) {
        lock(&self.shared.state).clone_from_slice(state);
        lock(&self.shared.policy).action(ctrl, Some(state), state[0]);
    }

    fn send(&self, f: impl FnOnce(&mut PlanUpdate)) {
        f(&mut lock(&self.shared.update));
    }

    /// Stops the thread; its iteration count and summed timings.
    pub(super) fn stop(&mut self) -> Result<(usize, IterStats)> {
        self.shared.stop.store(true, Ordering::Relaxed);
        match self.handle.take() {
            Some(h) => h
                .join()
                .map_err(|_| anyhow::anyhow!("planner thread panicked"))?,
            None => Ok((0, IterStats::default())),
        }
    }

    fn finished(&self) -> bool {
        self.handle.as_ref().is_none_or(|h| h.is_finished())
    }
}

impl Drop for PlannerThread {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
    }
}

/// Wall-clock pacing that survives pauses and speed changes: simulated time `t` is due at
/// `wall0 + (t − sim0)·slowdown`, re-anchored whenever either changes.
struct Pacer {
    wall0: Instant,
    sim0: f64,
    slowdown: f64,
}

impl Pacer {
    fn new(sim_time: f64, slowdown: f64) -> Self {
        Self {
            wall0: Instant::now(),
            sim0: sim_time,
            slowdown,
        }
    }
    fn wait_for(&self, sim_time: f64) {
        let due =
            self.wall0 + Duration::from_secs_f64(((sim_time - self.sim0) * self.slowdown).max(0.0));
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
    }
}

/// How an episode ended.
enum Next {
    Quit,
    /// Track this clip from its start (`r`, `n`, `p`, or after the simulation failed).
    Clip(usize),
    /// The clip ended: it starts again.
    Loop,
}

/// One clip being tracked.
struct Tracking {
    ep: Episode,
    name: String,
    duration: f64,
    t0: f64,
    planner: PlannerThread,
    /// The agent's copy of the task (the same weights the planner was last sent).
    task: Arc<TrackingTask>,
    recorder: StepRecorder,
    errors: TrackingErrors,
    pelvis_body: usize,
    ctrl: Vec<f64>,
    pacer: Pacer,
    /// (wall, simulated time) of the last 2 s, for the status line's real-time factor.
    window: VecDeque<(Instant, f64)>,
    started: Instant,
    paused_for: Duration,
}

/// Everything that outlives a clip: the live config, the terminal, the watched file and the
/// run's outputs.
struct Session {
    /// The values in force.
    cfg: TrackConfig,
    /// The file's values as last read (changes are what differs from these).
    file_cfg: TrackConfig,
    path: PathBuf,
    overrides: Vec<String>,
    clips: Vec<PathBuf>,
    clip: usize,
    term: Terminal,
    watch: ConfigWatch,
    /// `changes.csv`.
    changes: csv::Writer<fs::File>,
    metrics: Metrics,
    run: Run,
    viz: Viz,
    /// Each planner's last settings, so `m` switches back to what it had.
    ilqg: IlqgSettings,
    sampling: SamplingSettings,
    paused: bool,
    paused_at: Option<Instant>,
    step: u64,
    last_status: Instant,
}

impl Session {
    /// A change: a row of `changes.csv` (step, simulated and wall time, where it came from,
    /// the key, its old and new value, the outcome), a text event on the recording's
    /// `global_step` timeline, and for keys a line on the terminal (the file's changes say
    /// more there, see [`Session::reload`]).
    fn log(
        &mut self,
        t: f64,
        source: &str,
        key: &str,
        old: &str,
        new: &str,
        outcome: &str,
    ) -> Result<()> {
        if source == "key" {
            self.term.say(&format!("{key}: {old} → {new}"));
        }
        let (step, wall) = (
            self.step.to_string(),
            format!("{:.3}", self.run.wall_time()),
        );
        let t = format!("{t:.4}");
        self.changes
            .write_record([step.as_str(), &t, &wall, source, key, old, new, outcome])?;
        self.changes.flush()?;
        self.viz.set_step("global_step", self.step as i64);
        let level = match outcome {
            "applied" | "looped" => rerun::TextLogLevel::INFO,
            _ => rerun::TextLogLevel::WARN,
        };
        self.viz.rec().log(
            "events",
            &rerun::TextLog::new(format!("{source}: {key} {old} → {new} ({outcome})"))
                .with_level(level),
        )?;
        Ok(())
    }

    fn start_episode(&self) -> Result<Tracking> {
        let ep = episode(&self.cfg, &self.clips[self.clip])?;
        let task = ep.task.clone();
        let pelvis_site = task.sites()[ep.root].0;
        let pelvis_body = ep.sim.model().site_bodyid()[pelvis_site] as usize;
        let (_, _, nu, _) = ep.sim.dims();
        let mut planner = PlannerThread::start(&self.cfg, &ep)?;
        // the humanoid moves once there is a plan (MJPC plans before the agent steps too)
        while lock(&planner.shared.last).is_none() {
            if planner.finished() {
                planner.stop()?;
                bail!("the planner thread stopped before its first iteration");
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        Ok(Tracking {
            name: task.motion().name.clone(),
            duration: ep.steps as f64 * ep.sim.timestep(),
            t0: ep.sim.time(),
            planner,
            recorder: StepRecorder::new(&self.cfg, &task),
            errors: TrackingErrors::new(ep.root),
            pelvis_body,
            ctrl: vec![0.0; nu],
            pacer: Pacer::new(ep.sim.time(), self.cfg.slowdown),
            window: VecDeque::new(),
            started: Instant::now(),
            paused_for: Duration::ZERO,
            task,
            ep,
        })
    }

    /// Applies the keys pressed since the last step; the push they ask for (N·s in x, y).
    fn keys(&mut self, e: &mut Tracking) -> Result<(Option<Next>, bool, [f64; 2])> {
        let t = e.ep.sim.time();
        let (mut next, mut step_once, mut push) = (None, false, [0.0; 2]);
        let n = self.clips.len();
        for c in self.term.keys.try_iter().collect::<Vec<_>>() {
            match c {
                Command::Quit => next = Some(Next::Quit),
                Command::Restart => next = Some(Next::Clip(self.clip)),
                Command::NextClip => next = Some(Next::Clip((self.clip + 1) % n)),
                Command::PreviousClip => next = Some(Next::Clip((self.clip + n - 1) % n)),
                Command::Pause => {
                    self.paused = !self.paused;
                    match self.paused {
                        true => self.paused_at = Some(Instant::now()),
                        false => {
                            e.paused_for += self
                                .paused_at
                                .take()
                                .map(|p| p.elapsed())
                                .unwrap_or_default();
                            e.pacer = Pacer::new(t, self.cfg.slowdown);
                        }
                    }
                    let (old, new) = ((!self.paused).to_string(), self.paused.to_string());
                    self.log(t, "key", "paused", &old, &new, "applied")?;
                }
                Command::StepOnce => step_once |= self.paused,
                Command::Slower | Command::Faster => {
                    let (old, f) = (self.cfg.slowdown, self.cfg.interactive.speed_factor);
                    let new = if c == Command::Slower {
                        old * f
                    } else {
                        old / f
                    };
                    self.cfg.slowdown = new.clamp(0.01, 1000.0);
                    e.pacer = Pacer::new(t, self.cfg.slowdown);
                    let new = self.cfg.slowdown.to_string();
                    self.log(t, "key", "slowdown", &old.to_string(), &new, "applied")?;
                }
                Command::Push(d) => {
                    let j = self.cfg.interactive.push_impulse;
                    push = [push[0] + d[0] * j, push[1] + d[1] * j];
                    let new = format!("[{}, {}]", d[0] * j, d[1] * j);
                    self.log(t, "key", "push", "[0, 0]", &new, "applied")?;
                }
                Command::SwitchPlanner => {
                    let old = self.cfg.planner_name();
                    self.cfg.planner = match &self.cfg.planner {
                        PlannerConfig::Ilqg(s) => {
                            self.ilqg = s.clone();
                            PlannerConfig::Sampling(self.sampling.clone())
                        }
                        PlannerConfig::Sampling(s) => {
                            self.sampling = s.clone();
                            PlannerConfig::Ilqg(self.ilqg.clone())
                        }
                    };
                    let p = self.cfg.planner.clone();
                    e.planner.send(|u| u.planner = Some(p));
                    let new = self.cfg.planner_name();
                    self.log(t, "key", "planner.name", old, new, "applied")?;
                }
            }
        }
        Ok((next, step_once, push))
    }

    /// Re-reads the watched file when it changed: live keys act at the planner's next
    /// iteration, other keys are refused by name, a file that does not validate is ignored.
    fn reload(&mut self, e: &mut Tracking) -> Result<()> {
        if !self.watch.changed() {
            return Ok(());
        }
        let t = e.ep.sim.time();
        let new = match crate::config::load::<TrackConfig>(&self.path, &self.overrides) {
            Ok(l) => l.config,
            Err(err) => {
                let msg = format!("{err:#}");
                self.term
                    .say(&format!("not applied, the last good values stay: {msg}"));
                return self.log(t, "file", "(file)", "", &msg, "invalid");
            }
        };
        let changed = diff(&self.file_cfg, &new);
        let touched = |prefix: &str| {
            changed
                .iter()
                .any(|(k, _, _)| k == prefix || k.starts_with(&format!("{prefix}.")))
        };
        let (cost, planner, horizon, slowdown) = (
            touched("cost"),
            touched("planner"),
            touched("horizon_s"),
            touched("slowdown"),
        );
        let (draw, keys) = (touched("draw_every"), touched("interactive"));
        for (key, old, value) in &changed {
            if is_live(key) {
                self.term.say(&format!("{key}: {old} → {value}"));
                self.log(t, "file", key, old, value, "applied")?;
            } else {
                self.term.say(&format!(
                    "{key}: cannot change while the run goes (restart for {value}); {old} stays"
                ));
                self.log(t, "file", key, old, value, "refused")?;
            }
        }
        if cost {
            self.cfg.cost = new.cost.clone();
            self.file_cfg.cost = new.cost;
            let mut task = (*e.task).clone();
            task.set_weights(&self.cfg.cost);
            e.task = Arc::new(task);
            let task = e.task.clone();
            e.planner.send(|u| u.task = Some(task));
        }
        if planner {
            self.cfg.planner = new.planner.clone();
            self.file_cfg.planner = new.planner;
            let p = self.cfg.planner.clone();
            e.planner.send(|u| u.planner = Some(p));
        }
        if horizon {
            (self.cfg.horizon_s, self.file_cfg.horizon_s) = (new.horizon_s, new.horizon_s);
            let h = knots(new.horizon_s, e.ep.sim.timestep());
            e.planner.send(|u| u.horizon = Some(h));
        }
        if slowdown {
            (self.cfg.slowdown, self.file_cfg.slowdown) = (new.slowdown, new.slowdown);
            e.pacer = Pacer::new(t, new.slowdown);
        }
        if draw {
            (self.cfg.draw_every, self.file_cfg.draw_every) = (new.draw_every, new.draw_every);
        }
        if keys {
            self.cfg.interactive = new.interactive.clone();
            self.file_cfg.interactive = new.interactive;
        }
        Ok(())
    }

    /// Clip, time, real-time factor, MPJPE-g so far, planner and weights, ~10 times a second.
    fn status(&mut self, e: &mut Tracking) {
        let now = Instant::now();
        if now.duration_since(self.last_status) < Duration::from_millis(100) {
            return;
        }
        self.last_status = now;
        while e
            .window
            .front()
            .is_some_and(|(w, _)| now.duration_since(*w) > Duration::from_secs(2))
        {
            e.window.pop_front();
        }
        let rtf = match (e.window.front(), e.window.back()) {
            (Some(a), Some(b)) if b.0 > a.0 => (b.1 - a.1) / b.0.duration_since(a.0).as_secs_f64(),
            _ => 0.0,
        };
        let mpjpe = if e.errors.step_mean.is_empty() {
            0.0
        } else {
            e.errors.mpjpe_g()
        };
        let w = &self.cfg.cost;
        let factors: String = w
            .site_weights
            .iter()
            .map(|(k, v)| format!(" {k}×{v}"))
            .collect();
        self.term.status(&format!(
            "{} t {:.2}/{:.2} s | {rtf:.2}× real time | MPJPE-g {mpjpe:.3} m | {} H {:.2} s | ws {} wu {} wa {}{factors} | slowdown {:.2}{}",
            e.name,
            e.ep.sim.time() - e.t0,
            e.duration,
            self.cfg.planner_name(),
            self.cfg.horizon_s,
            w.sites,
            w.ctrl,
            w.act_dot,
            self.cfg.slowdown,
            if self.paused { " | PAUSED" } else { "" },
        ));
    }

    /// One control step at the pace of `slowdown`: the planner's latest policy, the push (a
    /// force over the step on the pelvis' body), the metrics row and the frame.
    fn advance(&mut self, e: &mut Tracking, push: [f64; 2]) -> Result<Option<Next>> {
        let dt = e.ep.sim.timestep();
        let t = e.ep.sim.time();
        match self.paused {
            false => e.pacer.wait_for(t + dt),
            true => e.pacer = Pacer::new(t + dt, self.cfg.slowdown),
        }
        e.planner.act(&e.ep.sim.state(), &mut e.ctrl);
        let body = e.pelvis_body;
        e.ep.sim.data_mut().xfrc_applied_mut()[body][..3].copy_from_slice(&[
            push[0] / dt,
            push[1] / dt,
            0.0,
        ]);
        let stepped = e.ep.sim.step(&e.ctrl, 1);
        e.ep.sim.data_mut().xfrc_applied_mut()[body][..3].fill(0.0);
        if let Err(err) = stepped {
            e.errors.simulation_failed();
            let msg = format!("simulation unstable at t = {:.2} s: {err}", t - e.t0);
            self.term
                .say(&format!("{}: {msg}; the clip starts again", e.name));
            self.log(t, "sim", "unstable", "", &msg, "restart")?;
            return Ok(Some(Next::Clip(self.clip)));
        }
        e.ep.sim.kinematics();
        let t = e.ep.sim.time();
        e.window.push_back((Instant::now(), t));
        let m = e.task.site_positions(&e.ep.sim);
        let m_hat = e.task.reference(t);
        let errs = e.errors.push(&m, &m_hat);
        let last = lock(&e.planner.shared.last).clone();
        let draw = (self.step % self.cfg.draw_every as u64 == 0).then_some(&self.viz);
        e.recorder.record(
            &Step {
                sim: &e.ep.sim,
                task: &e.task,
                ctrl: &e.ctrl,
                errors: &e.errors,
                site_errors: &errs,
                sites: &m,
                reference: &m_hat,
                root: e.ep.root,
                step: self.step,
                wall: self.run.wall_time(),
                planner: last.as_ref(),
            },
            Some(&mut self.metrics),
            draw,
            &[
                ("eval/clip_time", t - e.t0),
                ("eval/root_offset_x", m[e.ep.root][0] - m_hat[e.ep.root][0]),
                ("eval/root_offset_y", m[e.ep.root][1] - m_hat[e.ep.root][1]),
                ("interactive/push_x", push[0]),
                ("interactive/push_y", push[1]),
                ("interactive/slowdown", self.cfg.slowdown),
            ],
        )?;
        self.step += 1;
        Ok((t - e.t0 >= e.duration - 1e-9).then_some(Next::Loop))
    }

    /// Tracks the current clip until a key, the clip's end or an interrupt ends it.
    fn run_episode(&mut self) -> Result<(Next, TrackResult)> {
        let mut e = self.start_episode()?;
        let next = loop {
            let (mut next, step_once, push) = self.keys(&mut e)?;
            self.reload(&mut e)?;
            if crate::progress::stop_requested() {
                next = Some(Next::Quit);
            }
            if let Some(n) = next {
                break n;
            }
            if e.planner.finished() {
                // the planner thread only ends on its own with an error, which its join returns
                e.planner.stop()?;
                bail!("the planner thread stopped");
            }
            self.status(&mut e);
            if self.paused && !step_once {
                std::thread::sleep(Duration::from_millis(10));
                continue;
            }
            if let Some(n) = self.advance(&mut e, push)? {
                break n;
            }
        };
        let (n, acc) = e.planner.stop()?;
        let mut active = e.started.elapsed() - e.paused_for;
        if let Some(p) = self.paused_at {
            active = active.saturating_sub(p.elapsed().min(e.started.elapsed()));
        }
        let simulated = e.errors.step_mean.len() as f64 * e.ep.sim.timestep();
        let rtf = simulated / active.as_secs_f64().max(1e-9);
        let result = TrackResult {
            summary: e.errors.summary(&e.name, rtf, self.cfg.planner_name()),
            timing: super::per_iteration(acc, n),
            iterations: n,
            ik_error: e.ep.ik_error,
            floor: e.ep.floor,
            visited: Vec::new(),
        };
        let t = e.ep.sim.time();
        let here = clip_name(&self.clips[self.clip]);
        match next {
            Next::Clip(i) => {
                let new = clip_name(&self.clips[i]);
                self.log(t, "key", "clip", &here, &new, "applied")?;
                self.clip = i;
            }
            Next::Loop => self.log(t, "clip", "clip", &here, &here, "looped")?,
            Next::Quit => {}
        }
        Ok((next, result))
    }
}

fn clip_name(p: &Path) -> String {
    p.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// The clips `n`/`p` walk through: `--eval DIR`'s, else the motions folder's; the run's own
/// clip first when it is in neither.
fn clip_list(cfg: &TrackConfig, targs: &TrackArgs) -> Result<(Vec<PathBuf>, usize)> {
    let mut clips = match &targs.eval {
        Some(dir) => clips_in(dir)?,
        None => clips_in(&super::motions_dir(cfg)).unwrap_or_default(),
    };
    let same = |c: &PathBuf| fs::canonicalize(c).ok() == fs::canonicalize(&cfg.motion).ok();
    let at = match clips.iter().position(same) {
        Some(i) => i,
        None => {
            clips.insert(0, cfg.motion.clone());
            0
        }
    };
    Ok((clips, at))
}

/// The track layout with the run's changes beside the plots.
fn blueprint(cfg: &TrackConfig) -> Blueprint {
    crate::viz::layout(
        Horizontal::new([
            cfg.scene_views(),
            Vertical::new([
                TimeSeriesView::new("site errors (m)")
                    .with_origin("eval/site_error")
                    .into(),
                super::cost_terms_view(),
                TextLogView::new("changes, keys and pushes")
                    .with_origin("events")
                    .into(),
            ])
            .into(),
        ]),
        "global_step",
    )
}

/// `track --interactive`. Returns the exit code.
pub fn run(args: &RunArgs, targs: &TrackArgs) -> Result<i32> {
    use std::io::IsTerminal;
    if !std::io::stdin().is_terminal() && !args.check_config {
        bail!("--interactive reads keys from a terminal, and stdin is not one: run it in a terminal (or without --interactive)");
    }
    let extra = targs.overrides()?;
    let overrides = [args.set.clone(), extra.clone()].concat();
    let path = args.config_path(TrackConfig::DEFAULT_CONFIG);
    let Started { cfg, run, viz, .. } =
        crate::run::start(args, &extra, |cfg: &mut TrackConfig| {
            cfg.mode = super::Mode::Async;
            let single = TrackArgs {
                eval: None,
                ..targs.clone()
            };
            super::prepare(cfg, &single)
        })?;
    let file_cfg: TrackConfig = crate::config::load(&path, &overrides)?.config;
    let (clips, clip) = clip_list(&cfg, targs)?;
    viz.blueprint(&blueprint(&cfg))?;
    StepRecorder::ground(&viz)?;
    let (watch, note) = ConfigWatch::new(&path)?;
    let metrics = Metrics::open(&run.dir, None)?;
    let mut changes = csv::Writer::from_path(run.path("changes.csv"))?;
    changes.write_record(CHANGES_COLUMNS)?;
    let term = Terminal::open()?;
    term.say(&format!("keys: {KEYS}"));
    term.say(&format!(
        "live: edit {} and save; these act at once: {}",
        path.display(),
        LIVE_KEYS.join(" ")
    ));
    if let Some(n) = note {
        term.say(&n);
    }
    let mut s = Session {
        ilqg: match &cfg.planner {
            PlannerConfig::Ilqg(p) => p.clone(),
            _ => IlqgSettings::default(),
        },
        sampling: match &cfg.planner {
            PlannerConfig::Sampling(p) => p.clone(),
            _ => SamplingSettings::default(),
        },
        cfg,
        file_cfg,
        path,
        overrides,
        clips,
        clip,
        term,
        watch,
        changes,
        metrics,
        run,
        viz,
        paused: false,
        paused_at: None,
        step: 0,
        last_status: Instant::now(),
    };
    // the last episode of each clip is its entry in the summary
    let mut results: BTreeMap<String, TrackResult> = BTreeMap::new();
    loop {
        let (next, r) = s.run_episode()?;
        if r.summary.frames > 0 {
            results.insert(r.summary.clip.clone(), r);
        }
        if matches!(next, Next::Quit) {
            break;
        }
    }
    let Session {
        term,
        mut metrics,
        run,
        viz,
        cfg,
        ..
    } = s;
    drop(term);
    metrics.flush()?;
    let results: Vec<TrackResult> = results.into_values().collect();
    super::write_outputs(&run, cfg, &results)?;
    let rrd = viz.finish()?;
    println!("recording: {}", rrd.display());
    Ok(0)
}
