//! A run's folder and its outputs: `runs/out/<experiment>/<run-name>/` with the resolved
//! `config.toml`, `metrics.csv`, `checkpoints/`, `recording.rrd`, `plots/` and `summary.json`.
//!
//! Checkpoints are written atomically: files go into `checkpoints/step_N.tmp/`, the folder is
//! renamed to `checkpoints/step_N/`, then `checkpoints/latest` (a one-line file naming it) is
//! replaced by rename. A crash at any point leaves the previous checkpoint intact.
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use anyhow::{bail, Context, Result};
use serde::Serialize;

/// Default root of all run folders.
pub const DEFAULT_OUT_ROOT: &str = "runs/out";

/// An open run folder.
pub struct Run {
    /// The folder.
    pub dir: PathBuf,
    /// Experiment name (`runs/out/<experiment>`).
    pub experiment: String,
    /// Run name (the folder's name).
    pub name: String,
    started: Instant,
    /// Wall time carried over from before a resume, in seconds.
    pub wall_offset: f64,
}

impl Run {
    /// Creates a fresh run folder. `out`: the exact folder (from `--out`), else
    /// `runs/out/<experiment>/<name>` with `name = {env}__{experiment}__{seed}__{unix_time}`.
    pub fn create(experiment: &str, env: &str, seed: u64, out: Option<&Path>) -> Result<Self> {
        let dir = match out {
            Some(d) => d.to_path_buf(),
            None => PathBuf::from(DEFAULT_OUT_ROOT)
                .join(experiment)
                .join(format!("{env}__{experiment}__{seed}__{}", unix_time())),
        };
        if dir.join("checkpoints").join("latest").exists() {
            bail!("run folder {} already holds a run; pass --resume to continue it or choose another --out", dir.display());
        }
        fs::create_dir_all(dir.join("checkpoints"))
            .with_context(|| format!("cannot create run folder {}", dir.display()))?;
        Ok(Self::at(dir, experiment, 0.0))
    }

    /// Opens an existing run folder to resume it: `out` if given, else the newest folder
    /// under `runs/out/<experiment>/` that has a checkpoint. Returns it with its latest
    /// checkpoint.
    pub fn open_for_resume(experiment: &str, out: Option<&Path>) -> Result<(Self, PathBuf)> {
        let dir = match out {
            Some(d) => d.to_path_buf(),
            None => newest_with_checkpoint(&PathBuf::from(DEFAULT_OUT_ROOT).join(experiment))?,
        };
        let Some(checkpoint) = latest_checkpoint(&dir)? else {
            bail!(
                "--resume: run folder {} has no checkpoint (checkpoints/latest is missing)",
                dir.display()
            );
        };
        Ok((Self::at(dir, experiment, 0.0), checkpoint))
    }

    fn at(dir: PathBuf, experiment: &str, wall_offset: f64) -> Self {
        let name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        Self {
            dir,
            experiment: experiment.into(),
            name,
            started: Instant::now(),
            wall_offset,
        }
    }

    /// Seconds of wall time this run has used, including before a resume.
    pub fn wall_time(&self) -> f64 {
        self.wall_offset + self.started.elapsed().as_secs_f64()
    }

    /// `<dir>/<name>`.
    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// Writes the resolved config as `config.toml` (atomically).
    pub fn write_config(&self, toml_text: &str) -> Result<()> {
        write_atomic(&self.path("config.toml"), toml_text.as_bytes())
    }

    /// Writes `summary.json` (atomically) and prints its path.
    pub fn write_summary<T: Serialize>(&self, summary: &T) -> Result<PathBuf> {
        let p = self.path("summary.json");
        let text = serde_json::to_string_pretty(summary)?;
        write_atomic(&p, text.as_bytes())?;
        println!("summary: {}", p.display());
        Ok(p)
    }
}

/// What an experiment declares about itself, implemented by its config type: where its runs
/// go, its rerun application and layout, and how `--device` and `--resume` apply to it.
pub trait Experiment: Serialize + serde::de::DeserializeOwned + crate::config::Validate {
    /// Folder under `runs/out/`, and the name in messages.
    const NAME: &'static str;
    /// The rerun application id its layout is tied to (`rerun_blueprints/<NAME>.rbl`).
    const APP_ID: &'static str;
    /// The config used when none is given.
    const DEFAULT_CONFIG: &'static str;
    /// Why `--resume` is refused, for experiments that keep no checkpoints.
    const NO_RESUME: Option<&'static str> = None;
    /// The backend `--device` sets, for experiments that train on one.
    fn device_mut(&mut self) -> Option<&mut crate::device::Backend> {
        None
    }
    /// The viewer layout of this run.
    fn blueprint(&self) -> rerun::blueprint::Blueprint;
}

/// What [`start`] hands an experiment: its config, its run folder and its recording.
pub struct Started<C> {
    /// The resolved config (file, `--set`, `--device`; on `--resume` the run's own snapshot).
    pub cfg: C,
    /// The run folder, created or reopened.
    pub run: Run,
    /// The recording (`recording.rrd`, or `recording.resume-<time>.rrd` after a resume), with
    /// the layout embedded.
    pub viz: crate::viz::Viz,
    /// The checkpoint to continue from, with `--resume`.
    pub resume_from: Option<PathBuf>,
}

/// The prologue every experiment runs: load the config (`CONFIG` or the default, then
/// `--set` and the experiment's own `extra_overrides`, then `--device`), or with `--resume`
/// the run's `config.toml` snapshot with the same overrides on top; `prepare` finishes the
/// config and names a fresh run (`<env>`, seed); then the SIGINT handler, the run folder with
/// its `config.toml`, and the recording with its layout.
pub fn start<C: Experiment>(
    args: &crate::cli::RunArgs,
    extra_overrides: &[String],
    prepare: impl FnOnce(&mut C) -> Result<(String, u64)>,
) -> Result<Started<C>> {
    let mut overrides = args.set.clone();
    overrides.extend_from_slice(extra_overrides);
    let (mut cfg, resumed): (C, Option<(Run, PathBuf)>) = if args.resume {
        if let Some(why) = C::NO_RESUME {
            bail!("--resume: {why}");
        }
        let (run, checkpoint) = Run::open_for_resume(C::NAME, args.out.as_deref())?;
        let cfg = crate::config::load(&run.path("config.toml"), &overrides)?.config;
        (cfg, Some((run, checkpoint)))
    } else {
        let path = args.config_path(C::DEFAULT_CONFIG);
        (crate::config::load(&path, &overrides)?.config, None)
    };
    if let (Some(d), Some(slot)) = (args.device, cfg.device_mut()) {
        *slot = d;
    }
    let (env, seed) = prepare(&mut cfg)?;
    if args.check_config {
        return Err(ConfigChecked.into());
    }
    crate::progress::install_stop_handler();
    let (run, resume_from, rrd) = match resumed {
        Some((run, checkpoint)) => {
            let rrd = run.path(&format!("recording.resume-{}.rrd", unix_time()));
            (run, Some(checkpoint), rrd)
        }
        None => {
            let run = Run::create(C::NAME, &env, seed, args.out.as_deref())?;
            let rrd = run.path("recording.rrd");
            (run, None, rrd)
        }
    };
    run.write_config(&crate::config::to_toml(&cfg))?;
    println!("run folder: {}", run.dir.display());
    let viz = crate::viz::Viz::create(C::APP_ID, &run.name, &rrd, &args.live())?;
    viz.blueprint(&cfg.blueprint())?;
    Ok(Started {
        cfg,
        run,
        viz,
        resume_from,
    })
}

pub use crate::cli::ConfigChecked;

/// Seconds since the Unix epoch (0 on a clock set before it): run names and resume files.
fn unix_time() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

fn newest_with_checkpoint(root: &Path) -> Result<PathBuf> {
    let mut best: Option<(SystemTime, PathBuf)> = None;
    let entries = fs::read_dir(root)
        .with_context(|| format!("--resume: no runs under {}", root.display()))?;
    for e in entries.flatten() {
        let latest = e.path().join("checkpoints").join("latest");
        if let Ok(m) = fs::metadata(&latest).and_then(|m| m.modified()) {
            if best.as_ref().is_none_or(|(t, _)| m > *t) {
                best = Some((m, e.path()));
            }
        }
    }
    best.map(|(_, p)| p)
        .with_context(|| format!("--resume: no run under {} has a checkpoint", root.display()))
}

/// Writes `bytes` to `path` through a temporary file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    {
        let mut f =
            fs::File::create(&tmp).with_context(|| format!("cannot write {}", tmp.display()))?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    fs::rename(&tmp, path)
        .with_context(|| format!("cannot rename {} to {}", tmp.display(), path.display()))?;
    Ok(())
}

/// The folder of the latest complete checkpoint, if any.
pub fn latest_checkpoint(run_dir: &Path) -> Result<Option<PathBuf>> {
    let latest = run_dir.join("checkpoints").join("latest");
    match fs::read_to_string(&latest) {
        Ok(name) => {
            let p = run_dir.join("checkpoints").join(name.trim());
            if !p.is_dir() {
                bail!(
                    "{} names {}, which does not exist",
                    latest.display(),
                    p.display()
                );
            }
            Ok(Some(p))
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e).with_context(|| format!("cannot read {}", latest.display())),
    }
}

/// Writes one checkpoint atomically. `write` fills the temporary folder it is given.
/// `keep_every`: checkpoints at multiples of it are kept; the others are removed once a
/// newer one is complete (the latest is always kept).
pub fn save_checkpoint(
    run_dir: &Path,
    step: u64,
    keep_every: u64,
    write: impl FnOnce(&Path) -> Result<()>,
) -> Result<PathBuf> {
    let ckdir = run_dir.join("checkpoints");
    fs::create_dir_all(&ckdir)?;
    let name = format!("step_{step:09}");
    let tmp = ckdir.join(format!("{name}.tmp"));
    let fin = ckdir.join(&name);
    if tmp.exists() {
        fs::remove_dir_all(&tmp)?;
    }
    fs::create_dir_all(&tmp)?;
    write(&tmp)?;
    if fin.exists() {
        fs::remove_dir_all(&fin)?;
    }
    fs::rename(&tmp, &fin)?;
    let previous = latest_checkpoint(run_dir).ok().flatten();
    write_atomic(&ckdir.join("latest"), name.as_bytes())?;
    if let Some(prev) = previous {
        let prev_step = prev
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_prefix("step_"))
            .and_then(|s| s.parse::<u64>().ok());
        if let Some(ps) = prev_step {
            if ps != step && (keep_every == 0 || ps % keep_every != 0) {
                let _ = fs::remove_dir_all(prev);
            }
        }
    }
    Ok(fin)
}

/// One named piece of a checkpoint: a burn module or an optimizer's state, stored as
/// `<dir>/<name>.bpk`. A learner lists its parts once ([`Part::module`], [`Part::optimizer`]);
/// [`save_parts`] and [`load_parts`] walk that list, so saving and loading cannot drift apart.
pub struct Part<'a> {
    name: &'static str,
    io: Box<PartIo<'a>>,
}

/// Saves or loads one part at a path.
type PartIo<'a> = dyn FnMut(Io, &Path) -> Result<(), String> + Send + 'a;

enum Io {
    Save,
    Load,
}

impl<'a> Part<'a> {
    /// A module, stored as `<name>.bpk`.
    pub fn module<M: burn::module::Module>(name: &'static str, m: &'a mut M) -> Self {
        Self::new(name, move |io, p| match io {
            Io::Save => m.clone().save_file(p).map_err(debug),
            Io::Load => m.clone().try_load_file(p).map(|v| *m = v).map_err(debug),
        })
    }
    /// An optimizer's state, stored as `<name>.bpk`.
    pub fn optimizer(name: &'static str, o: &'a mut burn::optim::ModuleOptimizer) -> Self {
        Self::new(name, move |io, p| match io {
            Io::Save => o.save(p).map_err(debug),
            Io::Load => o.clone().load(p).map(|v| *o = v).map_err(debug),
        })
    }
    fn new(
        name: &'static str,
        io: impl FnMut(Io, &Path) -> Result<(), String> + Send + 'a,
    ) -> Self {
        Self {
            name,
            io: Box::new(io),
        }
    }
    fn run(&mut self, io: Io, dir: &Path) -> Result<()> {
        let path = dir.join(format!("{}.bpk", self.name));
        let verb = match io {
            Io::Save => "save",
            Io::Load => "load",
        };
        (self.io)(io, &path).map_err(|e| anyhow::anyhow!("cannot {verb} {}: {e}", path.display()))
    }
}

fn debug(e: impl std::fmt::Debug) -> String {
    format!("{e:?}")
}

/// Writes every part into `dir`.
pub fn save_parts(parts: Vec<Part<'_>>, dir: &Path) -> Result<()> {
    parts.into_iter().try_for_each(|mut p| p.run(Io::Save, dir))
}

/// Restores every part from `dir` (what [`save_parts`] wrote).
pub fn load_parts(parts: Vec<Part<'_>>, dir: &Path) -> Result<()> {
    parts.into_iter().try_for_each(|mut p| p.run(Io::Load, dir))
}

/// Reads a checkpoint's `state.toml` into its typed form.
pub fn read_state<T: serde::de::DeserializeOwned>(checkpoint: &Path) -> Result<T> {
    let p = checkpoint.join(STATE_FILE);
    let text = fs::read_to_string(&p).with_context(|| format!("cannot read {}", p.display()))?;
    toml::from_str(&text)
        .with_context(|| format!("{}: not a checkpoint state of this experiment", p.display()))
}

/// Writes a checkpoint's `state.toml` (inside the temporary checkpoint folder). TOML, not
/// JSON: serde_json's default float parser is off by an ulp for some numbers, which broke
/// exact resume; TOML's writes the shortest round-trip form and parses it back exactly, and
/// spells NaN.
pub fn write_state<T: Serialize>(checkpoint: &Path, state: &T) -> Result<()> {
    let p = checkpoint.join(STATE_FILE);
    let text = toml::to_string(state).context("checkpoint state as TOML")?;
    fs::write(&p, text).with_context(|| format!("cannot write {}", p.display()))
}

/// The loop state's file in a checkpoint folder.
pub const STATE_FILE: &str = "state.toml";

/// `metrics.csv`: `step,wall_time,<scalar names...>`; the columns are fixed by the first row.
pub struct Metrics {
    path: PathBuf,
    columns: Vec<String>,
    file: Option<fs::File>,
}

impl Metrics {
    /// A writer for `<run>/metrics.csv`. On resume (`resume_step = Some(s)`), rows after step
    /// `s` (written after the checkpoint) are dropped so the file continues exactly.
    pub fn open(run_dir: &Path, resume_step: Option<u64>) -> Result<Self> {
        let path = run_dir.join("metrics.csv");
        let mut columns = Vec::new();
        if let (Some(s), true) = (resume_step, path.exists()) {
            let text = fs::read_to_string(&path)?;
            let mut kept = String::new();
            // a row cut short by a hard kill has no newline: it is dropped with the rest
            for (i, line) in text.split_inclusive('\n').enumerate() {
                let Some(line) = line.strip_suffix('\n') else {
                    break;
                };
                if i == 0 {
                    columns = line.split(',').skip(2).map(String::from).collect();
                    kept.push_str(line);
                    kept.push('\n');
                    continue;
                }
                let step: u64 = line
                    .split(',')
                    .next()
                    .and_then(|v| v.parse().ok())
                    .unwrap_or(u64::MAX);
                if step <= s {
                    kept.push_str(line);
                    kept.push('\n');
                }
            }
            write_atomic(&path, kept.as_bytes())?;
            let file = fs::OpenOptions::new().append(true).open(&path)?;
            return Ok(Self {
                path,
                columns,
                file: Some(file),
            });
        }
        Ok(Self {
            path,
            columns,
            file: None,
        })
    }

    /// Appends one row. Names missing from a later row are written empty; new names after the
    /// first row are an error (the CSV header is fixed).
    pub fn row(&mut self, step: u64, wall_time: f64, scalars: &[(&str, f64)]) -> Result<()> {
        if self.file.is_none() {
            self.columns = scalars.iter().map(|(k, _)| k.to_string()).collect();
            let mut f = fs::File::create(&self.path)?;
            writeln!(f, "step,wall_time,{}", self.columns.join(","))?;
            self.file = Some(f);
        }
        for (k, _) in scalars {
            if !self.columns.iter().any(|c| c == k) {
                bail!("metrics.csv: scalar `{k}` is not among the columns fixed by the first row");
            }
        }
        let vals: Vec<String> = self
            .columns
            .iter()
            .map(|c| {
                scalars
                    .iter()
                    .find(|(k, _)| k == c)
                    .map(|(_, v)| format!("{v}"))
                    .unwrap_or_default()
            })
            .collect();
        let f = self.file.as_mut().expect("opened above");
        writeln!(f, "{step},{wall_time:.3},{}", vals.join(","))?;
        Ok(())
    }

    /// Flushes to disk (before a checkpoint, so the CSV never lags behind it).
    pub fn flush(&mut self) -> Result<()> {
        if let Some(f) = self.file.as_mut() {
            f.sync_data()?;
        }
        Ok(())
    }
}

/// A parsed `metrics.csv`.
#[derive(Debug, Clone)]
pub struct MetricsTable {
    /// Column names after `step` and `wall_time`.
    pub columns: Vec<String>,
    /// Steps, one per row.
    pub steps: Vec<u64>,
    /// Wall times, one per row.
    pub wall_time: Vec<f64>,
    /// Values per column (NaN where empty).
    pub values: Vec<Vec<f64>>,
}

impl MetricsTable {
    /// Reads `metrics.csv` of a run folder (or the file itself).
    pub fn read(path: &Path) -> Result<Self> {
        let file = if path.is_dir() {
            path.join("metrics.csv")
        } else {
            path.to_path_buf()
        };
        let mut rdr = csv::Reader::from_path(&file)
            .with_context(|| format!("cannot read {}", file.display()))?;
        let header: Vec<String> = rdr.headers()?.iter().map(String::from).collect();
        if header.len() < 2 || header[0] != "step" || header[1] != "wall_time" {
            bail!(
                "{}: header must start with `step,wall_time`, found {:?}",
                file.display(),
                header
            );
        }
        let columns = header[2..].to_vec();
        let mut t = MetricsTable {
            values: vec![Vec::new(); columns.len()],
            columns,
            steps: Vec::new(),
            wall_time: Vec::new(),
        };
        for (i, rec) in rdr.records().enumerate() {
            let rec = rec.with_context(|| format!("{}: row {}", file.display(), i + 2))?;
            let num =
                |j: usize| -> f64 { rec.get(j).and_then(|v| v.parse().ok()).unwrap_or(f64::NAN) };
            t.steps.push(
                rec.get(0)
                    .and_then(|v| v.parse().ok())
                    .with_context(|| format!("{}: row {}: bad step", file.display(), i + 2))?,
            );
            t.wall_time.push(num(1));
            for (c, col) in t.values.iter_mut().enumerate() {
                col.push(num(c + 2));
            }
        }
        Ok(t)
    }
    /// The values of one column.
    pub fn column(&self, name: &str) -> Option<&[f64]> {
        self.columns
            .iter()
            .position(|c| c == name)
            .map(|i| self.values[i].as_slice())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checkpoints_are_atomic_and_pruned() {
        let dir = tempfile::tempdir().unwrap();
        for step in [10, 20, 30] {
            save_checkpoint(dir.path(), step, 20, |d| {
                Ok(fs::write(d.join("x"), step.to_string())?)
            })
            .unwrap();
        }
        let latest = latest_checkpoint(dir.path()).unwrap().unwrap();
        assert_eq!(fs::read_to_string(latest.join("x")).unwrap(), "30");
        assert!(
            !dir.path().join("checkpoints/step_000000010").exists(),
            "non-kept checkpoint pruned"
        );
        assert!(
            dir.path().join("checkpoints/step_000000020").exists(),
            "every-N checkpoint kept"
        );
        // a writer that fails leaves the previous checkpoint as latest
        let r = save_checkpoint(dir.path(), 40, 20, |_| anyhow::bail!("disk full"));
        assert!(r.is_err());
        assert_eq!(latest_checkpoint(dir.path()).unwrap().unwrap(), latest);
    }

    /// A checkpoint's loop state comes back to the bit: resume promises the uninterrupted
    /// run's numbers, and a float one ulp off after a resume shows in the 16th digit
    /// (serde_json's default parser failed this for ~9% of random doubles).
    #[test]
    fn checkpoint_state_round_trips_every_float_exactly() {
        #[derive(Serialize, serde::Deserialize)]
        struct State {
            values: Vec<f64>,
            nan: f64,
            missing: Option<u64>,
        }
        let mut x = 0x2545_F491_4F6C_DD1Du64;
        let values: Vec<f64> = (0..20_000)
            .map(|i| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                (x >> 11) as f64 / (1u64 << 53) as f64 * 10f64.powi(i % 12 - 6)
            })
            .collect();
        let dir = tempfile::tempdir().unwrap();
        let state = State {
            values: values.clone(),
            nan: f64::NAN,
            missing: None,
        };
        write_state(dir.path(), &state).unwrap();
        let back: State = read_state(dir.path()).unwrap();
        let off = values
            .iter()
            .zip(&back.values)
            .filter(|(a, b)| a.to_bits() != b.to_bits())
            .count();
        assert_eq!(off, 0, "{off} of {} floats changed", values.len());
        assert!(back.nan.is_nan() && back.missing.is_none());
    }

    #[test]
    fn metrics_resume_drops_rows_after_the_checkpoint() {
        let dir = tempfile::tempdir().unwrap();
        let mut m = Metrics::open(dir.path(), None).unwrap();
        for s in 1..=5 {
            m.row(s, 0.0, &[("loss", s as f64)]).unwrap();
        }
        drop(m);
        // a hard kill in the middle of writing row 10 left "1" without a newline
        let mut f = fs::OpenOptions::new()
            .append(true)
            .open(dir.path().join("metrics.csv"))
            .unwrap();
        f.write_all(b"1").unwrap();
        drop(f);
        let mut m = Metrics::open(dir.path(), Some(3)).unwrap();
        m.row(4, 0.0, &[("loss", 40.0)]).unwrap();
        drop(m);
        let t = MetricsTable::read(dir.path()).unwrap();
        assert_eq!(t.steps, vec![1, 2, 3, 4]);
        assert_eq!(t.column("loss").unwrap(), &[1.0, 2.0, 3.0, 40.0]);
    }

    fn adam_step(
        model: models::Mlp,
        optim: &mut burn::optim::ModuleOptimizer,
        device: &burn::tensor::Device,
    ) -> models::Mlp {
        use burn::optim::GradientsParams;
        let x = (0..40).map(|i| (i as f32 * 0.37).sin()).collect();
        let loss = model
            .forward(crate::tensors::matrix(x, 8, 5, device))
            .square()
            .mean();
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        optim.step(1e-2, model, grads)
    }

    /// A module and its Adam state saved as checkpoint parts and loaded into a differently
    /// initialised pair give the same outputs, and the next step is identical too (Adam's
    /// moments and step count restored), on both backends; saved from burn's Adam and
    /// restored into [`models::adam`], so checkpoints of either optimiser load into the other.
    #[test]
    fn parts_round_trip_restores_identical_outputs_and_optimizer_state() {
        use crate::tensors::{matrix, to_vec};
        use burn::optim::AdamConfig;
        for backend in [crate::Backend::Flex, crate::Backend::Ndarray] {
            let device = backend.autodiff();
            device.seed(1);
            let cfg = models::MlpConfig::new(5, 3).with_hidden(vec![32, 32]);
            let mut model = cfg.init(&device);
            let mut optim = AdamConfig::new().init();
            model = adam_step(model, &mut optim, &device);
            let dir = tempfile::tempdir().unwrap();
            save_checkpoint(dir.path(), 1, 0, |d| {
                save_parts(
                    vec![
                        Part::module("m", &mut model),
                        Part::optimizer("o", &mut optim),
                    ],
                    d,
                )
            })
            .unwrap();

            device.seed(99);
            // restored into the project's one-pass Adam: burn's checkpoints load into it, and
            // it continues with burn's numbers
            let (mut restored, mut restored_optim) = (cfg.init(&device), models::adam(1e-5));
            let ck = latest_checkpoint(dir.path()).unwrap().unwrap();
            load_parts(
                vec![
                    Part::module("m", &mut restored),
                    Part::optimizer("o", &mut restored_optim),
                ],
                &ck,
            )
            .unwrap();
            let x = matrix((0..20).map(|i| i as f32 / 7.0).collect(), 4, 5, &device);
            let out = |m: &models::Mlp| to_vec(m.forward(x.clone()));
            assert_eq!(out(&model), out(&restored), "{backend:?}: forward differs");
            model = adam_step(model, &mut optim, &device);
            restored = adam_step(restored, &mut restored_optim, &device);
            assert_eq!(
                out(&model),
                out(&restored),
                "{backend:?}: next step differs"
            );
        }
        // a missing part is an error naming the file, not a panic
        let dir = tempfile::tempdir().unwrap();
        let mut m = models::MlpConfig::new(2, 1).init(&crate::Backend::Flex.device());
        let e = load_parts(vec![Part::module("gone", &mut m)], dir.path()).unwrap_err();
        assert!(e.to_string().contains("gone.bpk"), "{e}");
    }
}
