//! Helpers shared by the integration tests: running a binary with a tiny config.
#![allow(dead_code)]
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The repository root (tests run from it, so `runs/...` paths resolve).
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The shared CMU clips (`$EMBODIED_MOTIONS`, default `../shared/motions/cmu`), or `None`
/// with a SKIPPED line when they are absent.
pub fn motions() -> Option<PathBuf> {
    let dir = std::env::var_os("EMBODIED_MOTIONS")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("../shared/motions/cmu"));
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!(
            "SKIPPED: no motion clips at {} (set EMBODIED_MOTIONS to the CMU keyframe folder)",
            dir.display()
        );
        None
    }
}

/// `--set` overrides that shrink the demo to a couple of seconds.
pub const TINY_DEMO: &[&str] = &[
    "rollout.cartpole_steps=50",
    "rollout.mountaincar_steps=50",
    "rollout.draw_every=5",
    "model.steps=300",
    "model.dataset=2000",
    "model.batch_size=64",
    "model.hidden=[32]",
    "model.eval_every=10",
    "model.checkpoint_every=50",
];

/// Runs `bin` (a `CARGO_BIN_EXE_*` path) with `args` from the repository root.
pub fn run(bin: &str, args: &[&str]) -> Output {
    Command::new(bin)
        .args(args)
        .current_dir(root())
        .output()
        .expect("binary starts")
}

/// The demo binary with the tiny overrides, writing into `out`, plus `extra` arguments.
pub fn tiny_demo(out: &Path, extra: &[&str]) -> Output {
    let mut args: Vec<String> = vec!["--out".into(), out.display().to_string()];
    for s in TINY_DEMO {
        args.push("--set".into());
        args.push(s.to_string());
    }
    args.extend(extra.iter().map(|s| s.to_string()));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    run(env!("CARGO_BIN_EXE_demo"), &args)
}

/// A run folder's `summary.json`.
pub fn summary(run_dir: &Path) -> serde_json::Value {
    let p = run_dir.join("summary.json");
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// Runs `bin` with `args` and asserts that it succeeded.
pub fn run_ok(bin: &str, args: &[&str]) -> Output {
    let o = run(bin, args);
    assert!(o.status.success(), "{}", text(&o));
    o
}

/// Asserts that `text` (an error message, a program's output) contains every one of `parts`.
pub fn says(text: &str, parts: &[&str]) {
    for p in parts {
        assert!(text.contains(p), "no `{p}` in:\n{text}");
    }
}

/// Asserts that every one of `files` exists under `dir`.
pub fn has_files(dir: &Path, files: &[&str]) {
    for f in files {
        assert!(dir.join(f).exists(), "missing {f} in {}", dir.display());
    }
}

/// Starts `bin` with `args` from the repository root, output captured.
pub fn spawn(bin: &str, args: &[String]) -> std::process::Child {
    Command::new(bin)
        .args(args)
        .current_dir(root())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("binary starts")
}

/// Sends `child` SIGINT (as Ctrl-C would) and waits for it to end.
pub fn interrupt(child: std::process::Child) -> Output {
    let ok = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill starts");
    assert!(ok.success(), "kill -INT {}", child.id());
    child.wait_with_output().expect("the child is waited for")
}

/// Waits until every one of `paths` exists (a running binary's checkpoints).
pub fn wait_for(paths: &[PathBuf], secs: u64) {
    let t0 = std::time::Instant::now();
    while !paths.iter().all(|p| p.exists()) {
        assert!(
            t0.elapsed().as_secs() < secs,
            "no {paths:?} within {secs} s"
        );
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}

/// stdout + stderr as text.
pub fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// metrics.csv without the wall-time column (which legitimately differs between runs).
pub fn metrics_without_wall_time(run_dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(run_dir.join("metrics.csv")).expect("metrics.csv");
    text.lines()
        .map(|l| {
            let mut cols: Vec<&str> = l.split(',').collect();
            cols.remove(1);
            cols.join(",")
        })
        .collect()
}

/// Every view of the layout that `run_dir`'s recording carries selects something the run
/// logged (issue 32); with `shipped`, so does every view of `rerun_blueprints/<shipped>.rbl`
/// (the layout of the experiment's default config, which this run must share).
pub fn assert_views_have_data(run_dir: &Path, shipped: Option<&str>) {
    use embodied::viz::RecordingContents;
    let rrd = run_dir.join("recording.rrd");
    let mut c = RecordingContents::read(&rrd).unwrap();
    let mut layouts = vec![(rrd.clone(), std::mem::take(&mut c.views))];
    if let Some(name) = shipped {
        let rbl = root().join(format!("rerun_blueprints/{name}.rbl"));
        layouts.push((rbl.clone(), RecordingContents::read(&rbl).unwrap().views));
    }
    for (file, views) in layouts {
        assert!(!views.is_empty(), "{}: no layout", file.display());
        c.views = views;
        let empty = c.empty_views();
        assert!(
            empty.is_empty(),
            "{}: views that select nothing {} logged: {empty:?}\nlogged: {:?}",
            file.display(),
            rrd.display(),
            c.entities
        );
    }
}
