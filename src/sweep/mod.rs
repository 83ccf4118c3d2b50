//! Sweeps: a grid of `--set` overrides × seeds over one experiment binary, run here as child
//! processes ([`local`]) or on a cluster as a Slurm job array ([`slurm`]), read back by
//! [`table`].
//!
//! A spec (`runs/sweeps/*.toml`, [`Spec`]) names the binary, its base config, a grid crossed
//! into cells (plus explicit cells) and the seeds. Each (cell, seed) is one run with its own
//! folder `<sweep>/<cell>/seed_<S>/`; the cell's name comes from its overrides, so the same
//! spec always maps a run to the same folder and a second invocation finds what the first
//! left. `sweep.json` lists every run with its command line and state.
//!
//! A run's state lives in its folder, not in the sweep's memory, so both backends and a
//! SIGKILLed sweep read it the same way: `exit_code` (written by whoever waited for the run)
//! says it ended; without it, `checkpoints/latest` says it can be resumed.
pub mod local;
pub mod slurm;
pub mod table;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

use crate::config::ConfigError;

/// A sweep spec (`runs/sweeps/*.toml`).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Spec {
    /// The experiment binary (`bbac`, `bbo_eval`, `track`, ...), found beside `embodied`, or a
    /// path to one.
    pub binary: String,
    /// The binary's subcommand, before the config (`"transfer"` for `apes transfer`).
    #[serde(default)]
    pub subcommand: Option<String>,
    /// Its base config, relative to the directory the sweep is started from.
    pub config: PathBuf,
    /// Seeds; each cell runs once per seed.
    pub seeds: Vec<u64>,
    /// How a seed reaches the binary: a `--set` with `{seed}` in it (`"seed={seed}"`;
    /// `"seeds=[{seed}]"` for bbac, whose config lists its seeds).
    #[serde(default = "default_seed_set")]
    pub seed_set: String,
    /// Overrides every run gets (`"train.total_steps=20000"`).
    #[serde(default)]
    pub set: Vec<String>,
    /// Keys with lists of values (TOML values, nested tables read as dotted keys), crossed.
    #[serde(default)]
    pub grid: toml::Table,
    /// Cells added after the crossed grid, each its own set of overrides.
    #[serde(default)]
    pub cells: Vec<CellSpec>,
    /// Which runs go first: every seed of a cell before the next cell (`"cell"`), or every
    /// cell at a seed before the next seed (`"seed"`), so that a sweep carried across
    /// sessions has a whole row of its table, one seed of each cell, early.
    #[serde(default)]
    pub order: RunOrder,
    /// Extra arguments after the overrides (e.g. `["--eval"]` for track).
    #[serde(default)]
    pub args: Vec<String>,
    /// Cores one run uses: the local backend runs `cores / threads` at once by default.
    #[serde(default = "crate::config::one")]
    pub threads: usize,
    /// Sweep folder (default `runs/out/sweeps/<spec file name>`).
    #[serde(default)]
    pub out: Option<PathBuf>,
    /// Slurm's settings (the slurm backend only).
    #[serde(default)]
    pub slurm: SlurmSpec,
}

impl crate::config::Validate for Spec {
    fn validate(&self, c: &mut crate::config::Checks) {
        c.require(
            !self.seeds.is_empty(),
            "seeds",
            "[]",
            "a non-empty list of seeds",
        );
        c.require(
            self.seed_set.contains("{seed}") && self.seed_set.contains('='),
            "seed_set",
            &self.seed_set,
            "KEY=VALUE with {seed} in it, e.g. \"seed={seed}\"",
        );
        c.at_least_one("threads", self.threads);
        for (i, s) in self.set.iter().enumerate() {
            c.require(s.contains('='), &format!("set[{i}]"), s, "KEY=VALUE");
        }
    }
}

/// [`Spec::order`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum RunOrder {
    /// Every seed of a cell before the next cell.
    #[default]
    Cell,
    /// Every cell at a seed before the next seed (a session fills whole rows of a table).
    Seed,
}

/// One explicit cell.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CellSpec {
    /// Folder name (default: from the overrides).
    #[serde(default)]
    pub name: Option<String>,
    /// Its overrides, `key = value` (dotted keys quoted or as nested tables).
    pub set: toml::Table,
    /// Runs after every cell without it, at every seed (in either `order`): the cells a
    /// table can do without while a sweep carried across sessions is still filling it in.
    #[serde(default)]
    pub later: bool,
}

/// `[slurm]`: what goes into the `#SBATCH` lines. Nothing cluster-specific is assumed.
#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SlurmSpec {
    /// `--cpus-per-task` (default: `threads`).
    #[serde(default)]
    pub cpus_per_task: Option<usize>,
    /// `--time`, e.g. `"04:00:00"`.
    #[serde(default)]
    pub time: Option<String>,
    /// `--mem`, e.g. `"4G"`.
    #[serde(default)]
    pub mem: Option<String>,
    /// `--partition`.
    #[serde(default)]
    pub partition: Option<String>,
    /// `--account`.
    #[serde(default)]
    pub account: Option<String>,
    /// `--job-name` (default `embodied-<spec name>`).
    #[serde(default)]
    pub job_name: Option<String>,
    /// Most array tasks running at once (`--array=...%N`).
    #[serde(default)]
    pub max_running: Option<usize>,
    /// Further lines, verbatim (`"#SBATCH --qos=long"`, `"module load gcc"`).
    #[serde(default)]
    pub extra: Vec<String>,
}

fn default_seed_set() -> String {
    "seed={seed}".into()
}

/// One cell of the expanded grid.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Cell {
    /// Folder name.
    pub name: String,
    /// `(key, value as TOML)`, in grid order.
    pub overrides: Vec<(String, String)>,
    /// [`CellSpec::later`].
    #[serde(default)]
    pub later: bool,
}

/// One run of the sweep: a cell at a seed.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunPlan {
    /// The cell's name.
    pub cell: String,
    /// The cell's overrides (`key`: value as TOML).
    pub overrides: BTreeMap<String, String>,
    /// The seed.
    pub seed: u64,
    /// The run folder.
    pub dir: PathBuf,
    /// Arguments of a fresh start (after the binary); a resume adds `--resume`.
    pub args: Vec<String>,
    /// State when the manifest was written.
    pub state: State,
}

/// Where a run stands.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum State {
    /// Not started (no checkpoint, no exit code).
    Pending,
    /// Waiting in Slurm's queue.
    Queued,
    /// Running now.
    Running,
    /// Stopped with a checkpoint (SIGINT, or killed): a new invocation resumes it.
    Interrupted,
    /// Exited 0.
    Finished,
    /// Stopped because training diverged (exit 3): a result, not rerun.
    Diverged,
    /// Exited with another code: rerun (resumed when it has a checkpoint).
    Failed,
}

impl State {
    /// Its name in `sweep.json` and in messages.
    pub fn name(self) -> &'static str {
        match self {
            State::Pending => "pending",
            State::Queued => "queued",
            State::Running => "running",
            State::Interrupted => "interrupted",
            State::Finished => "finished",
            State::Diverged => "diverged",
            State::Failed => "failed",
        }
    }
    /// Whether the run is over and a new invocation leaves it alone.
    pub fn done(self) -> bool {
        matches!(self, State::Finished | State::Diverged)
    }
}

/// The file a run's exit status goes into when it ends.
pub const EXIT_FILE: &str = "exit_code";

/// The state a run folder shows (without the scheduler's view).
pub fn folder_state(dir: &Path) -> State {
    match std::fs::read_to_string(dir.join(EXIT_FILE)) {
        Ok(code) => match code.trim().parse::<i32>() {
            Ok(0) => State::Finished,
            Ok(crate::cli::EXIT_DIVERGED) => State::Diverged,
            Ok(crate::cli::EXIT_INTERRUPTED) => State::Interrupted,
            _ => State::Failed,
        },
        Err(_) if has_checkpoint(dir) => State::Interrupted,
        Err(_) => State::Pending,
    }
}

fn has_checkpoint(dir: &Path) -> bool {
    dir.join("checkpoints").join("latest").is_file()
}

/// The arguments that start or continue `run`: `--resume` when it has a checkpoint.
pub fn launch_args(run: &RunPlan) -> Vec<String> {
    let mut a = run.args.clone();
    if has_checkpoint(&run.dir) {
        a.push("--resume".into());
    }
    a
}

/// Single-quotes `s` for bash.
pub fn quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// `s` as one shell word: as is when that is safe, else single-quoted.
pub fn shell_word(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "._-/=,:+@%".contains(c))
    {
        s.into()
    } else {
        quote(s)
    }
}

/// A loaded spec with where it came from and the runs it expands to.
#[derive(Debug, Clone)]
pub struct Sweep {
    /// The spec file.
    pub path: PathBuf,
    /// Its contents.
    pub spec: Spec,
    /// The sweep folder.
    pub dir: PathBuf,
    /// The experiment binary.
    pub binary: PathBuf,
    /// Every run, in the spec's `order` (default: cells in order, seeds inside).
    pub runs: Vec<RunPlan>,
    /// The grid's keys.
    pub keys: Vec<String>,
    /// What `table` groups by unless told: `cell` when the spec lists cells (their names say
    /// more than their overrides), else the grid's keys.
    pub group_by: Vec<String>,
}

fn field(path: &Path, key: &str, message: impl Into<String>) -> anyhow::Error {
    ConfigError::Field {
        path: path.into(),
        key: key.into(),
        message: message.into(),
    }
    .into()
}

/// Reads and expands a spec; checks everything that needs no binary. `extra_set`: overrides
/// every run gets after the spec's own `set` (`embodied sweep --set`).
pub fn load(path: &Path, out: Option<&Path>, extra_set: &[String]) -> Result<Sweep> {
    let mut spec: Spec = crate::config::load(path, &[])?.config;
    // the extra overrides are the spec's `set` too, and checked as such
    spec.set.extend(extra_set.iter().cloned());
    crate::config::check(&spec, path)?;
    let (cells, keys) = expand(&spec, path)?;
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "sweep".into());
    let dir = out
        .map(Path::to_path_buf)
        .or_else(|| spec.out.clone())
        .unwrap_or_else(|| {
            PathBuf::from(crate::run::DEFAULT_OUT_ROOT)
                .join("sweeps")
                .join(&stem)
        });
    if !spec.config.is_file() {
        return Err(field(
            path,
            "config",
            format!(
                "{}: no such file (paths are relative to where the sweep starts)",
                spec.config.display()
            ),
        ));
    }
    let binary = find_binary(&spec.binary).map_err(|e| field(path, "binary", e.to_string()))?;
    let mut runs = Vec::new();
    for cell in &cells {
        for &seed in &spec.seeds {
            let run_dir = dir.join(&cell.name).join(format!("seed_{seed}"));
            let mut args: Vec<String> = spec.subcommand.iter().cloned().collect();
            args.push(spec.config.display().to_string());
            let sets = spec
                .set
                .iter()
                .cloned()
                .chain(cell.overrides.iter().map(|(k, v)| format!("{k}={v}")))
                .chain([spec.seed_set.replace("{seed}", &seed.to_string())]);
            for s in sets {
                args.extend(["--set".into(), s]);
            }
            args.extend(["--out".into(), run_dir.display().to_string()]);
            args.extend(spec.args.iter().cloned());
            runs.push(RunPlan {
                cell: cell.name.clone(),
                overrides: cell.overrides.iter().cloned().collect(),
                seed,
                state: folder_state(&run_dir),
                dir: run_dir,
                args,
            });
        }
    }
    // stable: the cells keep their order within a seed (and the seeds within a cell)
    let later = |r: &RunPlan| cells.iter().any(|c| c.later && c.name == r.cell);
    let seed_major = spec.order == RunOrder::Seed;
    runs.sort_by_key(|r| {
        let seed = seed_major.then(|| spec.seeds.iter().position(|&s| s == r.seed));
        (later(r), seed)
    });
    let group_by = if spec.cells.is_empty() {
        keys.clone()
    } else {
        vec!["cell".into()]
    };
    Ok(Sweep {
        path: path.into(),
        spec,
        dir,
        binary,
        runs,
        keys,
        group_by,
    })
}

/// The crossed grid, then the explicit cells; and the keys they set, in order.
fn expand(spec: &Spec, path: &Path) -> Result<(Vec<Cell>, Vec<String>)> {
    let axes = grid_axes(&spec.grid, path)?;
    let mut cells: Vec<Vec<(String, String)>> = Vec::new();
    if !axes.is_empty() {
        cells.push(Vec::new());
        for (key, values) in &axes {
            cells = cells
                .into_iter()
                .flat_map(|c| {
                    values.iter().map(move |v| {
                        let mut c = c.clone();
                        c.push((key.clone(), v.clone()));
                        c
                    })
                })
                .collect();
        }
    }
    let mut keys: Vec<String> = axes.iter().map(|(k, _)| k.clone()).collect();
    let mut named: Vec<Cell> = cells
        .into_iter()
        .map(|o| Cell {
            name: cell_name(&o),
            overrides: o,
            later: false,
        })
        .collect();
    for (i, c) in spec.cells.iter().enumerate() {
        let mut leaves = Vec::new();
        dotted(&c.set, "", &mut leaves);
        let o: Vec<(String, String)> = leaves
            .into_iter()
            .map(|(k, v)| (k, v.to_string()))
            .collect();
        if o.is_empty() {
            return Err(field(
                path,
                &format!("cells[{i}].set"),
                "expected at least one override",
            ));
        }
        for (k, _) in &o {
            if !keys.contains(k) {
                keys.push(k.clone());
            }
        }
        let name = match &c.name {
            Some(n) if n.is_empty() || n.contains('/') || n.starts_with('.') => {
                return Err(field(
                    path,
                    &format!("cells[{i}].name"),
                    format!("`{n}`: expected a folder name (no `/`, not starting with `.`)"),
                ))
            }
            Some(n) => n.clone(),
            None => cell_name(&o),
        };
        named.push(Cell {
            name,
            overrides: o,
            later: c.later,
        });
    }
    if named.is_empty() {
        // seeds alone (no grid, no cells): one cell without overrides
        named.push(Cell {
            name: "base".into(),
            overrides: Vec::new(),
            later: false,
        });
    }
    let mut seen = std::collections::HashSet::new();
    for c in &named {
        if !seen.insert(c.name.clone()) {
            return Err(field(
                path,
                "cells",
                format!("two cells are both named `{}`", c.name),
            ));
        }
    }
    Ok((named, keys))
}

/// The leaves of `t` under dotted keys (nested tables are dotted keys), in key order.
fn dotted<'a>(t: &'a toml::Table, prefix: &str, out: &mut Vec<(String, &'a toml::Value)>) {
    for (k, v) in t {
        let key = format!("{prefix}{k}");
        match v {
            toml::Value::Table(inner) => dotted(inner, &format!("{key}."), out),
            v => out.push((key, v)),
        }
    }
}

/// `[grid]`'s axes: each key's non-empty list of values, as TOML.
fn grid_axes(grid: &toml::Table, path: &Path) -> Result<Vec<(String, Vec<String>)>> {
    let mut leaves = Vec::new();
    dotted(grid, "", &mut leaves);
    leaves
        .into_iter()
        .map(|(key, v)| match v {
            toml::Value::Array(values) if !values.is_empty() => {
                Ok((key, values.iter().map(|v| v.to_string()).collect()))
            }
            toml::Value::Array(_) => Err(field(
                path,
                &format!("grid.{key}"),
                "empty list: expected at least one value",
            )),
            other => Err(field(
                path,
                &format!("grid.{key}"),
                format!("{other}: expected a list of values, e.g. [{other}]"),
            )),
        })
        .collect()
}

/// A folder name from overrides: `key-value` joined by `__`, unsafe characters as `_`, with a
/// hash of the exact overrides when that loses information or grows long.
pub fn cell_name(overrides: &[(String, String)]) -> String {
    if overrides.is_empty() {
        return "base".into();
    }
    let exact: String = overrides
        .iter()
        .map(|(k, v)| format!("{k}={v}"))
        .collect::<Vec<_>>()
        .join("\n");
    let mut lossy = false;
    let mut clean = |s: &str| -> String {
        let s = s.trim_matches('"');
        s.chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_') {
                    c
                } else {
                    lossy = true;
                    '_'
                }
            })
            .collect()
    };
    let name = overrides
        .iter()
        .map(|(k, v)| format!("{}-{}", clean(k), clean(v)))
        .collect::<Vec<_>>()
        .join("__");
    if lossy || name.len() > 80 {
        let short: String = name.chars().take(60).collect();
        format!("{short}__{:08x}", fnv1a(exact.as_bytes()) as u32)
    } else {
        name
    }
}

/// FNV-1a: stable across Rust versions and platforms, unlike `DefaultHasher`.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// `name` beside the running executable (where cargo puts every binary of the package), or
/// `name` itself when it is a path.
fn find_binary(name: &str) -> Result<PathBuf> {
    if name.contains('/') {
        let p = PathBuf::from(name);
        if !p.is_file() {
            bail!("{name}: no such file");
        }
        return Ok(std::fs::canonicalize(&p)?);
    }
    if name.is_empty() || name.contains(char::is_whitespace) {
        bail!("`{name}`: expected an experiment binary's name, e.g. \"bbac\"");
    }
    let exe = std::env::current_exe().context("cannot find the running executable")?;
    let p = exe.with_file_name(name);
    if !p.is_file() {
        bail!(
            "`{name}`: not built beside {} (build it: cargo build --release --bin {name})",
            exe.display()
        );
    }
    Ok(p)
}

impl Sweep {
    /// Asks the binary to check every run's config (`--check-config`: load, overrides, range
    /// checks, then exit) so a bad value is refused before anything starts or is submitted.
    pub fn check_configs(&self) -> Result<()> {
        // every run, not one per cell: a cell's runs differ in their seed, which can be bad too
        for r in &self.runs {
            // without `--out`: a check creates no run folder
            let mut args: Vec<String> = r
                .args
                .iter()
                .take_while(|a| *a != "--out")
                .cloned()
                .collect();
            args.extend(self.spec.args.iter().cloned());
            args.push("--check-config".into());
            let o = Command::new(&self.binary)
                .args(&args)
                .output()
                .with_context(|| format!("cannot start {}", self.binary.display()))?;
            if !o.status.success() {
                let msg = String::from_utf8_lossy(&o.stderr);
                let msg = msg.trim().strip_prefix("error: ").unwrap_or(msg.trim());
                bail!(ConfigError::Field {
                    path: self.path.clone(),
                    key: format!("grid (cell {}, seed {})", r.cell, r.seed),
                    message: format!("{} refuses its config: {msg}", self.spec.binary),
                });
            }
        }
        Ok(())
    }

    /// Refuses a sweep folder whose `sweep.json` ran the same runs with other arguments (another
    /// `--set`, an edited spec): its finished runs would be taken for this sweep's.
    pub fn check_same_runs(&self) -> Result<()> {
        let Ok(old) = Manifest::read(&self.dir) else {
            return Ok(());
        };
        for r in &self.runs {
            if let Some(o) = old.runs.iter().find(|o| o.dir == r.dir) {
                if o.args != r.args {
                    bail!(
                        "sweep folder {} holds run {} made with other arguments:\n  then: {}\n  now:  {}\nchoose another --out for this sweep",
                        self.dir.display(),
                        r.dir.display(),
                        o.args.join(" "),
                        r.args.join(" ")
                    );
                }
            }
        }
        Ok(())
    }

    /// Writes `sweep.json` (atomically) with every run's state: the folder's, unless `live`
    /// (the backend's view: running, queued) says otherwise.
    pub fn write_manifest(
        &self,
        backend: &str,
        extra: serde_json::Value,
        live: impl Fn(&RunPlan) -> Option<State>,
    ) -> Result<()> {
        std::fs::create_dir_all(&self.dir)
            .with_context(|| format!("cannot create sweep folder {}", self.dir.display()))?;
        let runs: Vec<RunPlan> = self
            .runs
            .iter()
            .map(|r| RunPlan {
                state: live(r).unwrap_or_else(|| folder_state(&r.dir)),
                ..r.clone()
            })
            .collect();
        let m = Manifest {
            spec: self.path.clone(),
            binary: self.binary.clone(),
            config: self.spec.config.clone(),
            backend: backend.into(),
            keys: self.keys.clone(),
            group_by: self.group_by.clone(),
            runs,
            scheduler: extra,
        };
        crate::run::write_atomic(
            &self.dir.join(MANIFEST),
            serde_json::to_string_pretty(&m)?.as_bytes(),
        )
    }
}

/// The manifest's file name in the sweep folder.
pub const MANIFEST: &str = "sweep.json";

/// `sweep.json`.
#[derive(Debug, Serialize, Deserialize)]
pub struct Manifest {
    /// The spec it came from.
    pub spec: PathBuf,
    /// The experiment binary.
    pub binary: PathBuf,
    /// The base config.
    pub config: PathBuf,
    /// `local` or `slurm`.
    pub backend: String,
    /// The grid's keys.
    pub keys: Vec<String>,
    /// `table`'s default grouping.
    #[serde(default)]
    pub group_by: Vec<String>,
    /// Every run.
    pub runs: Vec<RunPlan>,
    /// The scheduler's bookkeeping (slurm: job ids and their array indices).
    #[serde(default)]
    pub scheduler: serde_json::Value,
}

impl Manifest {
    /// Reads `<dir>/sweep.json`.
    pub fn read(dir: &Path) -> Result<Self> {
        let p = dir.join(MANIFEST);
        let text = std::fs::read_to_string(&p)
            .with_context(|| format!("{}: not a sweep folder (no {MANIFEST})", dir.display()))?;
        serde_json::from_str(&text)
            .with_context(|| format!("{}: not a sweep manifest", p.display()))
    }
}

/// Counts of each state, for messages: `finished 3, pending 1`.
pub fn state_counts(states: impl IntoIterator<Item = State>) -> String {
    let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
    for s in states {
        *counts.entry(s.name()).or_default() += 1;
    }
    counts
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(text: &str) -> Result<Sweep> {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.toml");
        std::fs::write(&p, text).unwrap();
        // the test binary stands in for the experiment binary
        let exe = std::env::current_exe().unwrap();
        let text = text.replace("BIN", &exe.display().to_string());
        std::fs::write(&p, text).unwrap();
        load(&p, Some(&dir.path().join("out")), &[])
    }

    #[test]
    fn grid_is_crossed_then_cells_added_with_stable_names() {
        let s = spec(
            "binary = \"BIN\"\nconfig = \"runs/demo/default.toml\"\nseeds = [0, 1]\n\
             [grid]\nmodel.lr = [1e-3, 3e-3]\nalgo = [\"sac\", \"bac\"]\n\
             [[cells]]\nname = \"special\"\nset = { \"model.hidden\" = [32] }\n",
        )
        .unwrap();
        let cells: Vec<&str> = s.runs.iter().step_by(2).map(|r| r.cell.as_str()).collect();
        // toml tables are sorted by key: algo before model.lr; the last axis varies fastest
        assert_eq!(
            cells,
            [
                "algo-sac__model.lr-0.001",
                "algo-sac__model.lr-0.003",
                "algo-bac__model.lr-0.001",
                "algo-bac__model.lr-0.003",
                "special"
            ]
        );
        assert_eq!(s.keys, ["algo", "model.lr", "model.hidden"]);
        let r = &s.runs[3];
        assert_eq!(r.seed, 1);
        let joined = r.args.join(" ");
        assert!(
            joined.contains("--set algo=\"sac\" --set model.lr=0.003 --set seed=1 --out"),
            "{joined}"
        );
        assert!(r.dir.ends_with("algo-sac__model.lr-0.003/seed_1"));
        assert_eq!(s.runs.len(), 10);
    }

    #[test]
    fn seed_order_runs_every_cell_at_a_seed_before_the_next_seed() {
        let text = "binary = \"BIN\"\nconfig = \"runs/demo/default.toml\"\nseeds = [4, 2]\n\
                    [grid]\nalgo = [\"sac\", \"bac\"]\n";
        let order = |s: &Sweep| -> Vec<(String, u64)> {
            s.runs.iter().map(|r| (r.cell.clone(), r.seed)).collect()
        };
        let pairs = |v: &[(&str, u64)]| -> Vec<(String, u64)> {
            v.iter().map(|&(c, s)| (c.to_string(), s)).collect()
        };
        assert_eq!(
            order(&spec(text).unwrap()),
            pairs(&[
                ("algo-sac", 4),
                ("algo-sac", 2),
                ("algo-bac", 4),
                ("algo-bac", 2)
            ])
        );
        let seed_major = spec(&format!("order = \"seed\"\n{text}")).unwrap();
        assert_eq!(
            order(&seed_major),
            pairs(&[
                ("algo-sac", 4),
                ("algo-bac", 4),
                ("algo-sac", 2),
                ("algo-bac", 2)
            ])
        );
        // each run keeps its own folder and arguments
        assert!(seed_major.runs[1].dir.ends_with("algo-bac/seed_4"));
        assert!(seed_major.runs[1]
            .args
            .join(" ")
            .contains("algo=\"bac\" --set seed=4"));
        assert!(spec(&format!("order = \"seeds\"\n{text}")).is_err());
        // a `later` cell waits for every seed of the others, in either order
        let extra = "[[cells]]\nname = \"icm\"\nset = { algo = \"sac_icm\" }\nlater = true\n\
                     [[cells]]\nname = \"star\"\nset = { algo = \"sac_star\" }\n";
        let with_later = |o: &str| order(&spec(&format!("{o}{text}{extra}")).unwrap());
        assert_eq!(
            with_later("order = \"seed\"\n"),
            pairs(&[
                ("algo-sac", 4),
                ("algo-bac", 4),
                ("star", 4),
                ("algo-sac", 2),
                ("algo-bac", 2),
                ("star", 2),
                ("icm", 4),
                ("icm", 2)
            ])
        );
        assert_eq!(
            with_later(""),
            pairs(&[
                ("algo-sac", 4),
                ("algo-sac", 2),
                ("algo-bac", 4),
                ("algo-bac", 2),
                ("star", 4),
                ("star", 2),
                ("icm", 4),
                ("icm", 2)
            ])
        );
    }

    #[test]
    fn a_subcommand_goes_before_the_config_and_seeds_alone_make_one_cell() {
        let s = spec(
            "binary = \"BIN\"\nsubcommand = \"transfer\"\nconfig = \"runs/demo/default.toml\"\nseeds = [3]\n",
        )
        .unwrap();
        assert_eq!(s.runs.len(), 1);
        assert_eq!(s.runs[0].cell, "base");
        assert_eq!(
            &s.runs[0].args[..4],
            ["transfer", "runs/demo/default.toml", "--set", "seed=3"]
        );
    }

    #[test]
    fn names_with_odd_characters_get_a_hash_of_the_exact_overrides() {
        let a = cell_name(&[("methods".into(), "[{ name = \"TD(0)\" }]".into())]);
        let b = cell_name(&[("methods".into(), "[{ name = \"TD[0]\" }]".into())]);
        assert_ne!(a, b, "different overrides, different folders");
        assert!(
            a.chars()
                .all(|c| c.is_ascii_alphanumeric() || "._-".contains(c)),
            "{a}"
        );
        assert_eq!(
            a,
            cell_name(&[("methods".into(), "[{ name = \"TD(0)\" }]".into())])
        );
        // FNV-1a of "a" (the published test vector)
        assert_eq!(fnv1a(b"a"), 0xaf63dc4c8601ec8c);
    }

    #[test]
    fn bad_specs_name_the_key() {
        let base = "binary = \"BIN\"\nconfig = \"runs/demo/default.toml\"\nseeds = [0]\n";
        let err = |t: &str| spec(t).unwrap_err().to_string();
        crate::test_util::says(
            &err(&format!("{base}bogus = 1\n")),
            &["s.toml", "unknown field `bogus`"],
        );
        crate::test_util::says(
            &err(&format!("{base}[grid]\nmodel.lr = []\n")),
            &["grid.model.lr", "empty list"],
        );
        crate::test_util::says(
            &err(&format!("{base}[grid]\nmodel.lr = 3\n")),
            &["grid.model.lr", "list of values"],
        );
        crate::test_util::says(
            &err("binary = \"BIN\"\nconfig = \"runs/nope.toml\"\nseeds = [0]\n"),
            &["key `config`", "runs/nope.toml", "no such file"],
        );
        crate::test_util::says(
            &err("binary = \"no_such_binary\"\nconfig = \"runs/demo/default.toml\"\nseeds = [0]\n"),
            &["key `binary`", "cargo build --release --bin no_such_binary"],
        );
        crate::test_util::says(
            &err("binary = \"BIN\"\nconfig = \"runs/demo/default.toml\"\nseeds = []\n"),
            &["key `seeds`", "non-empty"],
        );
        crate::test_util::says(
            &err(&format!("{base}seed_set = \"seed\"\n")),
            &["seed_set", "{seed}"],
        );
        crate::test_util::says(
            &err(&format!("{base}[slurm]\ncpus = 2\n")),
            &["slurm", "unknown field `cpus`"],
        );
    }

    #[test]
    fn state_names_are_the_manifests() {
        for s in [
            State::Pending,
            State::Queued,
            State::Running,
            State::Interrupted,
            State::Finished,
            State::Diverged,
            State::Failed,
        ] {
            assert_eq!(serde_json::to_value(s).unwrap(), s.name());
        }
    }

    #[test]
    fn folder_state_reads_exit_code_then_checkpoint() {
        let d = tempfile::tempdir().unwrap();
        assert_eq!(folder_state(d.path()), State::Pending);
        std::fs::create_dir_all(d.path().join("checkpoints")).unwrap();
        std::fs::write(d.path().join("checkpoints/latest"), "step_1").unwrap();
        assert_eq!(folder_state(d.path()), State::Interrupted);
        for (code, state) in [
            ("0", State::Finished),
            ("3", State::Diverged),
            ("130", State::Interrupted),
            ("1", State::Failed),
        ] {
            std::fs::write(d.path().join(EXIT_FILE), code).unwrap();
            assert_eq!(folder_state(d.path()), state, "exit {code}");
        }
    }
}
