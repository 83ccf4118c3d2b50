//! The Slurm backend: one `sbatch` job array per submission, one array task per run.
//!
//! The script decides at task start whether to pass `--resume` (a task that is requeued or
//! resubmitted finds the checkpoint its last attempt left), forwards Slurm's warning signal
//! as SIGINT so a run near its time limit checkpoints, and writes the run's exit status into
//! its folder, where `status` and the next submission read it.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

use super::{folder_state, quote, state_counts, Manifest, RunPlan, State, Sweep};

/// Seconds before the time limit at which Slurm sends the run SIGINT (`--signal=B:INT@N`).
pub const WARN_BEFORE_LIMIT_S: u32 = 120;

/// One submitted array: its job id and which run each array index is.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Job {
    /// Slurm's job id.
    pub id: String,
    /// The sbatch script.
    pub script: PathBuf,
    /// Array index → run folder.
    pub tasks: BTreeMap<usize, PathBuf>,
}

/// The manifest's `scheduler` for this backend.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Bookkeeping {
    /// Every submission, oldest first.
    pub jobs: Vec<Job>,
}

fn bookkeeping(dir: &Path) -> Bookkeeping {
    Manifest::read(dir)
        .ok()
        .and_then(|m| serde_json::from_value(m.scheduler).ok())
        .unwrap_or_default()
}

/// Whether the Slurm client commands are here.
pub fn available() -> bool {
    Command::new("sbatch")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
}

/// Queued or running states by run folder, from `squeue` over the sweep's jobs.
pub fn queue_states(jobs: &[Job]) -> Result<BTreeMap<PathBuf, State>> {
    let mut out = BTreeMap::new();
    if jobs.is_empty() {
        return Ok(out);
    }
    // -r: one line per array task, also for tasks still pending. Every job is listed and ours
    // picked out, since `-j` with an id that has left the queue fails for all of them.
    let o = Command::new("squeue")
        .args(["-h", "-r", "-o", "%i %T"])
        .output()
        .context("cannot run squeue")?;
    if !o.status.success() {
        bail!(
            "squeue failed: {}",
            String::from_utf8_lossy(&o.stderr).trim()
        );
    }
    let text = String::from_utf8_lossy(&o.stdout);
    for line in text.lines() {
        let mut it = line.split_whitespace();
        let (Some(id), Some(state)) = (it.next(), it.next()) else {
            continue;
        };
        let Some((job, task)) = id.split_once('_') else {
            continue;
        };
        let Ok(task) = task.parse::<usize>() else {
            continue;
        };
        let Some(dir) = jobs
            .iter()
            .find(|j| j.id == job)
            .and_then(|j| j.tasks.get(&task))
        else {
            continue;
        };
        let s = match state {
            "PENDING" | "CONFIGURING" | "REQUEUED" | "REQUEUE_HOLD" => State::Queued,
            _ => State::Running,
        };
        out.insert(dir.clone(), s);
    }
    Ok(out)
}

/// Submits every run that is neither done nor already queued or running; returns the job id
/// (None when nothing was left to submit).
pub fn submit(sweep: &Sweep, dry_run: bool) -> Result<Option<String>> {
    let mut book = bookkeeping(&sweep.dir);
    let queued = if available() {
        queue_states(&book.jobs)?
    } else if dry_run {
        BTreeMap::new()
    } else {
        bail!("the slurm backend needs sbatch and squeue on PATH (a real cluster, or scripts/slurm_local.sh for a one-node one here)");
    };
    let todo: Vec<&RunPlan> = sweep
        .runs
        .iter()
        .filter(|r| !folder_state(&r.dir).done() && !queued.contains_key(&r.dir))
        .collect();
    if todo.is_empty() {
        println!(
            "sweep {}: nothing to submit ({})",
            sweep.dir.display(),
            summary(sweep, &queued)
        );
        return Ok(None);
    }
    let slurm_dir = sweep.dir.join("slurm");
    std::fs::create_dir_all(&slurm_dir)
        .with_context(|| format!("cannot create {}", slurm_dir.display()))?;
    let n = book.jobs.len();
    let script = slurm_dir.join(format!("array_{n}.sh"));
    let cwd = std::env::current_dir()?;
    let text = script_text(sweep, &todo, &cwd);
    crate::run::write_atomic(&script, text.as_bytes())?;
    if dry_run {
        println!("{text}");
        println!(
            "dry run: {} array tasks written to {}, nothing submitted",
            todo.len(),
            script.display()
        );
        return Ok(None);
    }
    for r in &todo {
        std::fs::create_dir_all(&r.dir)?;
    }
    let o = Command::new("sbatch")
        .arg("--parsable")
        .arg(&script)
        .output()
        .context("cannot run sbatch")?;
    if !o.status.success() {
        bail!(
            "sbatch {} failed: {}",
            script.display(),
            String::from_utf8_lossy(&o.stderr).trim()
        );
    }
    // --parsable: `jobid[;cluster]`
    let id = String::from_utf8_lossy(&o.stdout)
        .trim()
        .split(';')
        .next()
        .unwrap_or_default()
        .to_string();
    if id.is_empty() {
        bail!("sbatch printed no job id");
    }
    book.jobs.push(Job {
        id: id.clone(),
        script: script.clone(),
        tasks: todo
            .iter()
            .enumerate()
            .map(|(i, r)| (i, r.dir.clone()))
            .collect(),
    });
    let queued_now: Vec<PathBuf> = todo.iter().map(|r| r.dir.clone()).collect();
    sweep.write_manifest("slurm", serde_json::to_value(&book)?, |r| {
        queued_now.contains(&r.dir).then_some(State::Queued)
    })?;
    println!(
        "submitted job {id}: {} array tasks ({}); `embodied sweep status {}` to follow",
        todo.len(),
        script.display(),
        sweep.path.display()
    );
    Ok(Some(id))
}

fn script_text(sweep: &Sweep, todo: &[&RunPlan], cwd: &Path) -> String {
    let s = &sweep.spec.slurm;
    let abs = |p: &Path| {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            cwd.join(p)
        }
    };
    let name = s.job_name.clone().unwrap_or_else(|| {
        format!(
            "embodied-{}",
            sweep.path.file_stem().unwrap_or_default().to_string_lossy()
        )
    });
    let mut t = String::from("#!/bin/bash\n");
    t.push_str(&format!(
        "# written by `embodied sweep --backend slurm` from {}\n",
        sweep.path.display()
    ));
    let mut line = |k: &str, v: String| t.push_str(&format!("#SBATCH --{k}={v}\n"));
    line("job-name", name);
    let array = match s.max_running {
        Some(m) => format!("0-{}%{m}", todo.len() - 1),
        None => format!("0-{}", todo.len() - 1),
    };
    line("array", array);
    line(
        "cpus-per-task",
        s.cpus_per_task.unwrap_or(sweep.spec.threads).to_string(),
    );
    if let Some(v) = &s.time {
        line("time", v.clone());
    }
    if let Some(v) = &s.mem {
        line("mem", v.clone());
    }
    if let Some(v) = &s.partition {
        line("partition", v.clone());
    }
    if let Some(v) = &s.account {
        line("account", v.clone());
    }
    line("chdir", cwd.display().to_string());
    line(
        "output",
        abs(&sweep.dir.join("slurm/%A_%a.out"))
            .display()
            .to_string(),
    );
    line("signal", format!("B:INT@{WARN_BEFORE_LIMIT_S}"));
    for e in &s.extra {
        t.push_str(e);
        t.push('\n');
    }
    t.push_str(
        r#"set -u
# run DIR BINARY ARGS...: resumes when DIR has a checkpoint, passes SIGINT/SIGTERM on, and
# leaves the exit status in DIR/exit_code
run() {
    local dir=$1; shift
    mkdir -p "$dir"
    rm -f "$dir/exit_code"
    if [ -f "$dir/checkpoints/latest" ]; then set -- "$@" --resume; fi
    "$@" >>"$dir/stdout.log" 2>>"$dir/stderr.log" &
    local pid=$!
    trap 'kill -INT "$pid" 2>/dev/null' INT TERM
    local rc
    wait "$pid"; rc=$?
    # wait returns early when a trapped signal arrives: wait for the run itself
    while kill -0 "$pid" 2>/dev/null; do wait "$pid"; rc=$?; done
    echo "$rc" >"$dir/exit_code.tmp" && mv "$dir/exit_code.tmp" "$dir/exit_code"
    exit "$rc"
}
case "$SLURM_ARRAY_TASK_ID" in
"#,
    );
    for (i, r) in todo.iter().enumerate() {
        let dir = abs(&r.dir);
        let mut parts = vec![
            quote(&dir.display().to_string()),
            quote(&sweep.binary.display().to_string()),
        ];
        parts.extend(r.args.iter().map(|a| quote(a)));
        t.push_str(&format!("{i}) run {} ;;\n", parts.join(" ")));
    }
    t.push_str("*) echo \"no run for array index $SLURM_ARRAY_TASK_ID\" >&2; exit 2 ;;\nesac\n");
    t
}

fn summary(sweep: &Sweep, queued: &BTreeMap<PathBuf, State>) -> String {
    state_counts(sweep.runs.iter().map(|r| {
        queued
            .get(&r.dir)
            .copied()
            .unwrap_or_else(|| folder_state(&r.dir))
    }))
}

/// `embodied sweep status SPEC`: each run's state from the queue and its folder.
pub fn status(sweep: &Sweep) -> Result<String> {
    let book = bookkeeping(&sweep.dir);
    let queued = if available() {
        queue_states(&book.jobs)?
    } else {
        BTreeMap::new()
    };
    let mut t = format!(
        "sweep {} ({} runs{}): {}\n",
        sweep.dir.display(),
        sweep.runs.len(),
        match book.jobs.last() {
            Some(j) => format!(", last slurm job {}", j.id),
            None => String::new(),
        },
        summary(sweep, &queued)
    );
    for r in &sweep.runs {
        let s = queued
            .get(&r.dir)
            .copied()
            .unwrap_or_else(|| folder_state(&r.dir));
        t.push_str(&format!("  {:<12} {}\n", s.name(), r.dir.display()));
    }
    if !book.jobs.is_empty() {
        sweep.write_manifest("slurm", serde_json::to_value(&book)?, |r| {
            queued.get(&r.dir).copied()
        })?;
    }
    Ok(t)
}

/// Waits until none of the sweep's jobs is in the queue (polling `squeue`), at most `timeout`.
pub fn wait(sweep: &Sweep, timeout: std::time::Duration) -> Result<()> {
    let book = bookkeeping(&sweep.dir);
    let start = std::time::Instant::now();
    while !queue_states(&book.jobs)?.is_empty() {
        if start.elapsed() > timeout {
            bail!(
                "sweep {}: jobs still queued after {timeout:?}",
                sweep.dir.display()
            );
        }
        std::thread::sleep(std::time::Duration::from_millis(500));
    }
    Ok(())
}
