//! The local backend: up to N runs at once as child processes of this one.
//!
//! Each child gets its own process group, so a Ctrl-C at the terminal reaches only the sweep,
//! which passes one SIGINT on to every child (two would make a child quit without its
//! checkpoint). Each child also dies with the sweep (`PR_SET_PDEATHSIG`): a SIGKILLed sweep
//! leaves no orphan writing into a folder that the next invocation resumes.
use std::collections::HashMap;
use std::fs::OpenOptions;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use anyhow::{Context, Result};

use super::{folder_state, launch_args, state_counts, State, Sweep, EXIT_FILE};

/// Runs every run of `sweep` that is not done, `jobs` at a time (default: cores / threads).
/// Returns the exit code: 0 when every run is done, 130 when stopped by SIGINT, 1 otherwise.
pub fn run(sweep: &Sweep, jobs: Option<usize>) -> Result<i32> {
    let _lock = lock(&sweep.dir)?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let jobs = jobs.unwrap_or((cores / sweep.spec.threads).max(1)).max(1);
    let before: Vec<State> = sweep.runs.iter().map(|r| folder_state(&r.dir)).collect();
    let todo: Vec<usize> = (0..before.len()).filter(|&i| !before[i].done()).collect();
    let total = sweep.runs.len() as u64;
    println!(
        "sweep {}: {} runs ({}), {} to do, {jobs} at a time",
        sweep.dir.display(),
        total,
        state_counts(before),
        todo.len()
    );
    let running_state = |live: &HashMap<PathBuf, Child>| {
        let dirs: Vec<PathBuf> = live.keys().cloned().collect();
        move |r: &super::RunPlan| dirs.contains(&r.dir).then_some(State::Running)
    };
    let mut live: HashMap<PathBuf, Child> = HashMap::new();
    sweep.write_manifest("local", serde_json::Value::Null, running_state(&live))?;
    crate::progress::install_stop_handler();
    let pb = crate::progress::bar(total, "sweep");
    pb.set_position(total - todo.len() as u64);
    let mut queue = todo.into_iter();
    let mut forwarded = false;
    loop {
        let stop = crate::progress::stop_requested();
        if stop && !forwarded {
            for child in live.values() {
                // SAFETY: sends a signal to our own child's pid
                unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
            }
            forwarded = true;
        }
        while !stop && live.len() < jobs {
            let Some(i) = queue.next() else { break };
            let r = &sweep.runs[i];
            live.insert(r.dir.clone(), spawn(sweep, i)?);
            sweep.write_manifest("local", serde_json::Value::Null, running_state(&live))?;
        }
        if live.is_empty() {
            break;
        }
        let mut ended = Vec::new();
        for (dir, child) in live.iter_mut() {
            if let Some(status) = child.try_wait()? {
                // a signal is reported the shell's way, 128 + its number
                let code = status
                    .code()
                    .unwrap_or_else(|| 128 + status.signal().unwrap_or(0));
                crate::run::write_atomic(&dir.join(EXIT_FILE), code.to_string().as_bytes())?;
                ended.push(dir.clone());
            }
        }
        for dir in ended {
            live.remove(&dir);
            let state = folder_state(&dir);
            if state.done() {
                pb.inc(1);
            } else if state != State::Interrupted {
                pb.println(format!(
                    "{}: {state:?} (see {})",
                    dir.display(),
                    dir.join("stderr.log").display()
                ));
            }
            pb.set_message(format!("{} running; last: {}", live.len(), short(&dir)));
            sweep.write_manifest("local", serde_json::Value::Null, running_state(&live))?;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    pb.finish_and_clear();
    let states: Vec<State> = sweep.runs.iter().map(|r| folder_state(&r.dir)).collect();
    println!(
        "sweep {}: {}",
        sweep.dir.display(),
        state_counts(states.iter().copied())
    );
    Ok(if crate::progress::stop_requested() {
        crate::cli::EXIT_INTERRUPTED
    } else if !states.iter().all(|s| s.done()) {
        1
    } else {
        0
    })
}

/// Holds `<sweep>/sweep.lock` (flock) while this sweep runs: a second invocation on the same
/// folder would start the same runs twice. The lock dies with the process, also on SIGKILL.
fn lock(dir: &std::path::Path) -> Result<std::fs::File> {
    use std::os::fd::AsRawFd;
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create sweep folder {}", dir.display()))?;
    let p = dir.join("sweep.lock");
    let f = OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&p)
        .with_context(|| format!("cannot open {}", p.display()))?;
    // SAFETY: flock on a file descriptor we own
    if unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        anyhow::bail!(
            "another `embodied sweep` is running in {} (it holds {}); wait for it or stop it",
            dir.display(),
            p.display()
        );
    }
    Ok(f)
}

fn short(dir: &std::path::Path) -> String {
    let mut parts: Vec<String> = dir
        .iter()
        .rev()
        .take(2)
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    parts.reverse();
    parts.join("/")
}

fn spawn(sweep: &Sweep, i: usize) -> Result<Child> {
    let r = &sweep.runs[i];
    std::fs::create_dir_all(&r.dir)
        .with_context(|| format!("cannot create run folder {}", r.dir.display()))?;
    // a stale exit code would outlive the new attempt if this one were killed
    let _ = std::fs::remove_file(r.dir.join(EXIT_FILE));
    let log = |name: &str| {
        OpenOptions::new()
            .create(true)
            .append(true)
            .open(r.dir.join(name))
            .with_context(|| format!("cannot open {}", r.dir.join(name).display()))
    };
    let mut cmd = Command::new(&sweep.binary);
    cmd.args(launch_args(r))
        .stdin(Stdio::null())
        .stdout(log("stdout.log")?)
        .stderr(log("stderr.log")?)
        .process_group(0);
    // SAFETY: prctl is async-signal-safe and touches only the child's own settings
    unsafe {
        cmd.pre_exec(|| {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    cmd.spawn()
        .with_context(|| format!("cannot start {}", sweep.binary.display()))
}
