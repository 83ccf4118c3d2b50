//! `embodied sweep` and `embodied table`: the local backend, a real one-node Slurm
//! (scripts/slurm_local.sh), a SIGKILLed sweep resumed, and bad specs refused before anything
//! runs. The experiment is the demo at a size of seconds; its runs are deterministic per seed,
//! so every route to the same sweep must give the same numbers.
mod common;
use std::path::{Path, PathBuf};

use common::{root, run, says, text};

const EMBODIED: &str = env!("CARGO_BIN_EXE_embodied");

/// A 2-cell × 2-seed spec of the demo into `dir`, `steps` fit steps per run.
fn spec(dir: &Path, steps: u64, extra: &str) -> PathBuf {
    let p = dir.join("demo_sweep.toml");
    let sets: Vec<String> = common::TINY_DEMO
        .iter()
        .filter(|s| !s.starts_with("model.steps="))
        .map(|s| format!("{s:?}"))
        .chain([format!("\"model.steps={steps}\"")])
        .collect();
    std::fs::write(
        &p,
        format!(
            "binary = {:?}\nconfig = \"runs/demo/default.toml\"\nseeds = [0, 1]\nset = [{}]\n{extra}\n[grid]\nmodel.lr = [1e-3, 3e-3]\n",
            env!("CARGO_BIN_EXE_demo"),
            sets.join(", ")
        ),
    )
    .unwrap();
    p
}

fn sweep(spec: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "sweep",
        spec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    run(EMBODIED, &args)
}

/// `table.csv` of a sweep without the wall-time rows (they differ between routes).
fn table(out: &Path) -> Vec<String> {
    let o = run(EMBODIED, &["table", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let csv = std::fs::read_to_string(out.join("table.csv")).unwrap();
    let rows: Vec<String> = csv
        .lines()
        .filter(|l| !l.contains("wall_time"))
        .map(String::from)
        .collect();
    assert!(
        rows.len() > 4,
        "a header and rows per cell and metric: {rows:?}"
    );
    rows
}

#[test]
fn local_sweep_runs_every_cell_and_seed_and_tables_them() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("local");
    let s = spec(d.path(), 300, "");
    let o = sweep(&s, &out, &["--jobs", "2"]);
    assert!(o.status.success(), "{}", text(&o));
    for cell in ["model.lr-0.001", "model.lr-0.003"] {
        for seed in [0, 1] {
            let run_dir = out.join(cell).join(format!("seed_{seed}"));
            common::has_files(&run_dir, &["summary.json", "exit_code", "stdout.log"]);
            // the cell's override and the seed reached the run
            let cfg = std::fs::read_to_string(run_dir.join("config.toml")).unwrap();
            says(
                &cfg,
                &[&format!("seed = {seed}"), &format!("lr = {}", &cell[9..])],
            );
        }
    }
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    let runs = manifest["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 4);
    assert!(runs.iter().all(|r| r["state"] == "finished"), "{manifest}");
    let rows = table(&out);
    // the table's mean is the mean of the two seeds' own summaries
    let loss = |seed: u64| {
        common::summary(&out.join("model.lr-0.003").join(format!("seed_{seed}")))["dynamics_model"]
            ["final_eval_loss"]
            .as_f64()
            .unwrap()
    };
    let row = rows
        .iter()
        .find(|r| r.starts_with("0.003,dynamics_model.final_eval_loss,"))
        .unwrap();
    let mean: f64 = row.split(',').nth(3).unwrap().parse().unwrap();
    assert!((mean - (loss(0) + loss(1)) / 2.0).abs() < 1e-12, "{row}");
    assert!(out.join("plots/curves.png").is_file());
    // a second invocation finds everything done and starts nothing
    let o = sweep(&s, &out, &[]);
    assert!(o.status.success(), "{}", text(&o));
    says(&text(&o), &["4 runs (finished 4), 0 to do"]);
    // the same folder with other arguments is refused, not mixed in
    let o = sweep(&s, &out, &["--set", "model.hidden=[16]"]);
    assert!(!o.status.success(), "{}", text(&o));
    says(
        &text(&o),
        &[
            "made with other arguments",
            "model.hidden=[16]",
            "another --out",
        ],
    );
}

/// Starts a one-at-a-time sweep and returns once its first run is done and its second (whose
/// folder comes back too) has checkpointed but not finished.
fn start_until_second_run_checkpoints(spec: &Path, out: &Path) -> (std::process::Child, PathBuf) {
    let args: Vec<String> = [
        "sweep",
        spec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--jobs",
        "1",
    ]
    .map(String::from)
    .to_vec();
    let child = common::spawn(EMBODIED, &args);
    let second = out.join("model.lr-0.001/seed_1");
    common::wait_for(
        &[
            out.join("model.lr-0.001/seed_0/exit_code"),
            second.join("checkpoints/latest"),
        ],
        120,
    );
    (child, second)
}

#[test]
fn sigkill_midway_then_again_gives_the_uninterrupted_table() {
    let d = tempfile::tempdir().unwrap();
    let s = spec(d.path(), 3000, "");
    let full = d.path().join("full");
    let o = sweep(&s, &full, &["--jobs", "1"]);
    assert!(o.status.success(), "{}", text(&o));

    let part = d.path().join("part");
    let (mut child, second) = start_until_second_run_checkpoints(&s, &part);
    // a second sweep on the same folder while the first runs is refused
    let o = sweep(&s, &part, &["--jobs", "1"]);
    assert!(!o.status.success(), "{}", text(&o));
    says(&text(&o), &["another `embodied sweep` is running"]);
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    std::thread::sleep(std::time::Duration::from_millis(300));
    assert!(
        !second.join("exit_code").exists(),
        "the second run was still going when the sweep died"
    );
    let steps_at_kill = std::fs::read_to_string(second.join("checkpoints/latest")).unwrap();
    assert_ne!(steps_at_kill, "step_000003000", "killed mid-run");
    // the run died with the sweep: its checkpoint no longer moves
    std::thread::sleep(std::time::Duration::from_millis(500));
    assert_eq!(
        std::fs::read_to_string(second.join("checkpoints/latest")).unwrap(),
        steps_at_kill
    );

    let o = sweep(&s, &part, &["--jobs", "1"]);
    assert!(o.status.success(), "{}", text(&o));
    says(&text(&o), &["interrupted 1", "3 to do"]);
    let log = std::fs::read_to_string(second.join("stdout.log")).unwrap();
    says(&log, &["resuming from"]);
    assert_eq!(table(&full), table(&part));

    // Ctrl-C: the sweep passes SIGINT on, its run checkpoints and exits 130, and so does the sweep
    let int = d.path().join("int");
    let (child, second_int) = start_until_second_run_checkpoints(&s, &int);
    let o = common::interrupt(child);
    assert_eq!(o.status.code(), Some(130), "{}", text(&o));
    assert_eq!(
        std::fs::read_to_string(second_int.join("exit_code")).unwrap(),
        "130"
    );
    assert!(
        !int.join("model.lr-0.003").exists(),
        "no run starts after the interrupt"
    );
    let o = sweep(&s, &int, &["--jobs", "1"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(table(&full), table(&int));
    for cell in ["model.lr-0.001", "model.lr-0.003"] {
        for seed in [0, 1] {
            let r = format!("{cell}/seed_{seed}");
            assert_eq!(
                common::metrics_without_wall_time(&full.join(&r)),
                common::metrics_without_wall_time(&part.join(&r)),
                "{r}"
            );
        }
    }
}

#[test]
fn slurm_backend_gives_the_local_table() {
    let o = std::process::Command::new("bash")
        .arg("scripts/slurm_local.sh")
        .current_dir(root())
        .output()
        .unwrap();
    if o.status.code() == Some(77) {
        println!("SKIPPED: no local Slurm: {}", text(&o).trim());
        return;
    }
    assert!(o.status.success(), "scripts/slurm_local.sh: {}", text(&o));
    let d = tempfile::tempdir().unwrap();
    let s = spec(
        d.path(),
        300,
        "[slurm]\ncpus_per_task = 1\nmem = \"500M\"\ntime = \"00:10:00\"\n",
    );
    let local = d.path().join("local");
    let o = sweep(&s, &local, &[]);
    assert!(o.status.success(), "{}", text(&o));
    let slurm = d.path().join("slurm");
    let o = sweep(&s, &slurm, &["--backend", "slurm", "--wait", "600"]);
    assert!(o.status.success(), "{}", text(&o));
    says(&text(&o), &["submitted job", "4 array tasks", "finished 4"]);
    let script = std::fs::read_to_string(slurm.join("slurm/array_0.sh")).unwrap();
    says(
        &script,
        &[
            "#SBATCH --array=0-3",
            "#SBATCH --cpus-per-task=1",
            "#SBATCH --mem=500M",
            "#SBATCH --time=00:10:00",
        ],
    );
    assert_eq!(table(&local), table(&slurm));
    // status reads the folders; a resubmission finds nothing to do
    let o = run(
        EMBODIED,
        &[
            "sweep",
            "status",
            s.to_str().unwrap(),
            "--out",
            slurm.to_str().unwrap(),
        ],
    );
    says(&text(&o), &["finished 4"]);
    let o = sweep(&s, &slurm, &["--backend", "slurm"]);
    assert!(o.status.success(), "{}", text(&o));
    says(&text(&o), &["nothing to submit"]);
}

#[test]
fn bad_specs_are_refused_before_anything_runs() {
    let d = tempfile::tempdir().unwrap();
    let s = spec(d.path(), 300, "");
    let base = std::fs::read_to_string(&s).unwrap();
    let out = d.path().join("out");
    let cases: [(&str, &[&str]); 4] = [
        // a value the binary's config rejects: the binary's own message, with the key
        (
            &base.replace("[1e-3, 3e-3]", "[1e-3, -1.0]"),
            &[
                "model.lr",
                "= -1",
                "expected a value in",
                "cell model.lr--1.0, seed 0",
            ],
        ),
        (
            &base.replace("[grid]", "bogus = 1\n[grid]"),
            &["unknown field `bogus`"],
        ),
        (
            &base.replace("[1e-3, 3e-3]", "[]"),
            &["grid.model.lr", "empty list"],
        ),
        (
            &base.replace("runs/demo/default.toml", "runs/demo/missing.toml"),
            &["key `config`", "runs/demo/missing.toml"],
        ),
    ];
    for (text_, says_) in cases {
        std::fs::write(&s, text_).unwrap();
        for backend in ["local", "slurm"] {
            let o = sweep(&s, &out, &["--backend", backend]);
            assert_eq!(o.status.code(), Some(2), "{}", text(&o));
            says(&text(&o), says_);
            says(&text(&o), &["demo_sweep.toml"]);
            assert!(!out.exists(), "nothing was started or submitted");
        }
    }
}

/// Every shipped spec under `runs/sweeps/` passes its dry run: the spec parses and each run's
/// binary accepts its config with the cell's and seed's overrides (a cell that names a key the
/// binary no longer has, or a value it refuses, fails here rather than hours into a sweep).
/// The clip sweep needs the CMU clips (`$EMBODIED_MOTIONS`, default `../shared/motions/cmu`)
/// and is skipped with a message when they are absent.
#[test]
fn every_shipped_spec_passes_its_dry_run() {
    let d = tempfile::tempdir().unwrap();
    let motions = std::env::var_os("EMBODIED_MOTIONS")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("../shared/motions/cmu"));
    let mut specs: Vec<PathBuf> = std::fs::read_dir(root().join("runs/sweeps"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    specs.sort();
    assert!(specs.len() >= 8, "the shipped specs: {specs:?}");
    for spec in &specs {
        let name = spec.file_stem().unwrap().to_string_lossy().into_owned();
        if name.starts_with("track") && !motions.is_dir() {
            eprintln!("SKIPPED {name}: no motion clips at {}", motions.display());
            continue;
        }
        let out = d.path().join(&name);
        let o = sweep(spec, &out, &["--dry-run"]);
        assert!(o.status.success(), "{name}: {}", text(&o));
        says(&text(&o), &["dry run:", "runs checked, nothing started"]);
        assert!(!out.exists(), "{name}: a dry run starts nothing");
    }
}

/// `scripts/keep_runs.py` (what a session commits of a long sweep): small files of every run,
/// no recordings or model files outside checkpoints, and for the unfinished run exactly the
/// checkpoint its `latest` names (run folder and seed folder), replacing one kept before.
#[test]
fn keep_runs_keeps_small_files_and_the_latest_checkpoint_of_unfinished_runs() {
    let d = tempfile::tempdir().unwrap();
    let (src, dst) = (d.path().join("out"), d.path().join("kept"));
    let put = |p: &str, text: &str| {
        let p = src.join(p);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, text).unwrap();
    };
    put("sweep.json", "{}");
    // a finished run: summary.json, its checkpoints not needed
    put("a/seed_0/config.toml", "");
    put("a/seed_0/summary.json", "{}");
    put("a/seed_0/recording.rrd", "rrd");
    put("a/seed_0/seed_0/metrics.csv", "step\n");
    put("a/seed_0/seed_0/checkpoints/latest", "step_000000009");
    put("a/seed_0/seed_0/checkpoints/step_000000009/nets.bpk", "w");
    put("a/seed_0/priors/h1/prior.bpk", "w");
    put("a/seed_0/priors/h1/manifest.toml", "");
    // an unfinished one: the latest checkpoint only
    put("b/seed_0/config.toml", "");
    put("b/seed_0/checkpoints/latest", "step_000000002");
    put("b/seed_0/checkpoints/step_000000002/state.toml", "");
    put("b/seed_0/seed_0/checkpoints/latest", "step_000000200");
    put("b/seed_0/seed_0/checkpoints/step_000000100/nets.bpk", "old");
    put("b/seed_0/seed_0/checkpoints/step_000000200/nets.bpk", "new");
    // a checkpoint kept by an earlier session, since superseded
    let stale = dst.join("b/seed_0/seed_0/checkpoints/step_000000050/nets.bpk");
    std::fs::create_dir_all(stale.parent().unwrap()).unwrap();
    std::fs::write(&stale, "stale").unwrap();
    let script = root().join("scripts/keep_runs.py");
    let o = std::process::Command::new("python3")
        .arg(&script)
        .arg(&src)
        .arg(&dst)
        .output()
        .expect("python3 runs");
    assert!(o.status.success(), "{}", text(&o));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON line");
    let mut kept: Vec<String> = walkdir(&dst);
    kept.sort();
    let want = [
        "a/seed_0/config.toml",
        "a/seed_0/priors/h1/manifest.toml",
        "a/seed_0/seed_0/metrics.csv",
        "a/seed_0/summary.json",
        "b/seed_0/checkpoints/latest",
        "b/seed_0/checkpoints/step_000000002/state.toml",
        "b/seed_0/config.toml",
        "b/seed_0/seed_0/checkpoints/latest",
        "b/seed_0/seed_0/checkpoints/step_000000200/nets.bpk",
        "sweep.json",
    ];
    assert_eq!(kept, want, "{report}");
    assert_eq!(
        report["checkpoints_kept"].as_array().unwrap().len(),
        2,
        "{report}"
    );
}

/// Every file under `dir`, as paths relative to it with `/`.
fn walkdir(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                todo.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap();
                out.push(rel.to_string_lossy().replace('\\', "/"));
            }
        }
    }
    out
}
