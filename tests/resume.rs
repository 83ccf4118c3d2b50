//! Runs, checkpoints and resume: an interrupted run resumed from its last checkpoint writes
//! exactly the metrics of an uninterrupted one; SIGINT checkpoints and exits cleanly.
mod common;
use common::{metrics_without_wall_time, text, tiny_demo};

#[test]
fn resume_after_interruption_reproduces_the_uninterrupted_run() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full");
    let o = tiny_demo(&full, &[]);
    assert!(o.status.success(), "{}", text(&o));
    common::has_files(
        &full,
        &[
            "config.toml",
            "metrics.csv",
            "summary.json",
            "recording.rrd",
            "checkpoints/latest",
            "plots/losses_train_mse.png",
        ],
    );
    let summary = common::summary(&full);
    assert_eq!(summary["dynamics_model"]["steps_done"], 300);
    let eval = summary["dynamics_model"]["final_eval_loss"]
        .as_f64()
        .unwrap();
    let base = summary["dynamics_model"]["zero_change_eval_loss"]
        .as_f64()
        .unwrap();
    assert!(
        eval < 0.1 * base,
        "the fitted model beats predicting no change: {eval} vs {base}"
    );

    let part = dir.path().join("part");
    let o = tiny_demo(&part, &["--stop-after", "170"]);
    assert_eq!(o.status.code(), Some(130), "{}", text(&o));
    assert!(
        !part.join("summary.json").exists(),
        "an interrupted run writes no summary"
    );
    assert_eq!(
        std::fs::read_to_string(part.join("checkpoints/latest")).unwrap(),
        "step_000000170"
    );
    let o = tiny_demo(&part, &["--resume"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("resuming from"), "{}", text(&o));
    assert_eq!(
        metrics_without_wall_time(&full),
        metrics_without_wall_time(&part)
    );
    assert_eq!(
        summary["dynamics_model"],
        common::summary(&part)["dynamics_model"]
    );
    // resuming a finished run reports the same fit again (it once wrote null losses)
    let o = tiny_demo(&part, &["--resume"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(
        summary["dynamics_model"],
        common::summary(&part)["dynamics_model"]
    );

    // a fresh run into a folder that holds one is refused, not overwritten
    let o = tiny_demo(&full, &[]);
    assert!(
        !o.status.success() && text(&o).contains("--resume"),
        "{}",
        text(&o)
    );
}

#[test]
fn same_seed_same_numbers_and_ndarray_backend_works() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        dir.path().join("a"),
        dir.path().join("b"),
        dir.path().join("c"),
    );
    assert!(tiny_demo(&a, &[]).status.success());
    assert!(tiny_demo(&b, &[]).status.success());
    assert_eq!(metrics_without_wall_time(&a), metrics_without_wall_time(&b));
    let o = tiny_demo(&c, &["--device", "ndarray"]);
    assert!(o.status.success(), "{}", text(&o));
    let s = common::summary(&c);
    assert_eq!(s["device"], "ndarray");
}

#[test]
fn sigint_writes_a_checkpoint_and_exits_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sig");
    let mut args: Vec<String> = vec!["--out".into(), out.display().to_string()];
    for s in common::TINY_DEMO
        .iter()
        .filter(|s| !s.starts_with("model.steps"))
    {
        args.push("--set".into());
        args.push(s.to_string());
    }
    args.extend(["--set".into(), "model.steps=100000000".into()]);
    let child = common::spawn(env!("CARGO_BIN_EXE_demo"), &args);
    common::wait_for(&[out.join("checkpoints/latest")], 120);
    let o = common::interrupt(child);
    assert_eq!(o.status.code(), Some(130), "{}", text(&o));
    let latest = std::fs::read_to_string(out.join("checkpoints/latest")).unwrap();
    let dir = out.join("checkpoints").join(latest.trim());
    common::has_files(&dir, &["model.bpk", "optim.bpk", "state.toml"]);
    assert!(text(&o).contains("resume with --resume"), "{}", text(&o));
}
