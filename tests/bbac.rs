//! The `bbac` binary end to end: summary keys, pictures, exact resume (after a clean stop
//! and after SIGKILL), the comparison table and bad input. The learners' unit tests (the
//! eq. 3.23 gradient, the one-step bandit) live next to them in `src/bbac/`.
mod common;
use common::{metrics_without_wall_time, text};

/// The arguments of a tiny cart-pole run of `algo` into `out` (two seeds on two threads).
fn tiny_args(out: &std::path::Path, algo: &str) -> Vec<String> {
    let mut args: Vec<String> = vec![
        "runs/bbac/cartpole.toml".into(),
        "--out".into(),
        out.display().to_string(),
    ];
    for s in [
        format!("algo=\"{algo}\""),
        "seeds=[0, 1]".into(),
        "threads=2".into(),
        "cartpole.max_episode_steps=50".into(),
        "train.total_steps=300".into(),
        "train.learning_starts=100".into(),
        "train.eval_every=100".into(),
        "train.checkpoint_every=100".into(),
        "diagnostics.every=150".into(),
        "diagnostics.grid=8".into(),
        "diagnostics.action_samples=2".into(),
        "agent.hidden=[16]".into(),
        "agent.ensemble=3".into(),
        "agent.batch_size=32".into(),
        "agent.icm.hidden=[8]".into(),
        "agent.icm.feature_dim=4".into(),
    ] {
        args.push("--set".into());
        args.push(s);
    }
    args
}

fn tiny_run(out: &std::path::Path, algo: &str, extra: &[&str]) -> std::process::Output {
    let mut args = tiny_args(out, algo);
    args.extend(extra.iter().map(|s| s.to_string()));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    common::run(env!("CARGO_BIN_EXE_bbac"), &args)
}

/// The binary writes the documented summary keys, curves and value maps; an interrupted run
/// resumed from its last checkpoint reproduces the uninterrupted metrics.
#[test]
fn bbac_binary_summary_pictures_and_exact_resume() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full");
    let o = tiny_run(&full, "rpbbac", &[]);
    assert!(o.status.success(), "{}", text(&o));
    // (not against the shipped bbac.rbl: that is MountainCar's, with its ensemble's value maps)
    common::assert_views_have_data(&full, None);
    let s = common::summary(&full);
    for k in [
        "solved_seeds",
        "solved_rule",
        "final_success_rate_mean",
        "n_seeds",
        "final_return_mean",
        "final_return_std",
        "env_steps",
    ] {
        assert!(s.get(k).is_some(), "summary.json lacks `{k}`: {s}");
    }
    assert_eq!(s["n_seeds"], 2);
    assert_eq!(s["env_steps"], 300);
    common::has_files(
        &full,
        &[
            "learning_curve.png",
            "value_maps_seed0.png",
            "value_maps_seed1.png",
            "recording.rrd",
            "seed0/metrics.csv",
            "seed1/checkpoints/latest",
        ],
    );
    let part = dir.path().join("part");
    let o = tiny_run(&part, "rpbbac", &["--stop-after", "170"]);
    assert_eq!(o.status.code(), Some(130), "{}", text(&o));
    let o = tiny_run(&part, "rpbbac", &["--resume"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("resuming from"), "{}", text(&o));
    for seed in ["seed0", "seed1"] {
        assert_eq!(
            metrics_without_wall_time(&full.join(seed)),
            metrics_without_wall_time(&part.join(seed)),
            "{seed}"
        );
    }
    // the training time goes on across the resume: wall_time never falls, and the summary's
    // time covers the whole of it
    let wall: Vec<f64> = std::fs::read_to_string(part.join("seed0/metrics.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    assert!(wall.windows(2).all(|w| w[0] <= w[1]), "wall_time {wall:?}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(part.join("summary.json")).unwrap()).unwrap();
    let train_time = summary["seeds"][0]["train_time_s"].as_f64().unwrap();
    assert!(
        train_time >= *wall.last().unwrap(),
        "{train_time} vs {wall:?}"
    );
    assert!(summary["train_time_s"].as_f64().unwrap() >= train_time);
    // the comparison table reads the summaries of several runs
    let sac = dir.path().join("sac");
    let o = tiny_run(&sac, "sac_icm", &[]);
    assert!(o.status.success(), "{}", text(&o));
    let o = common::run(
        env!("CARGO_BIN_EXE_embodied"),
        &["bbac-table", full.to_str().unwrap(), sac.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    common::says(&t, &["| rpbbac | ", "| sac_icm | "]);
    assert!(full.join("comparison.png").exists());
}

#[test]
fn bad_algo_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let o = tiny_run(&dir.path().join("x"), "ppo", &[]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("algo"), "{}", text(&o));
}

/// A run killed with SIGKILL (no checkpoint on the way out) and resumed from its last
/// checkpoint writes the rows of an uninterrupted run, every metric to the bit.
#[test]
fn bbac_resume_after_sigkill_is_exact() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full");
    let o = tiny_run(&full, "rpbbac", &["--set", "train.checkpoint_every=50"]);
    assert!(o.status.success(), "{}", text(&o));
    // the same run with a far horizon, killed hard once both seeds have a checkpoint
    let part = dir.path().join("part");
    let far = |extra: &[&str]| {
        let mut args = tiny_args(&part, "rpbbac");
        let horizon = ["train.checkpoint_every=50", "train.total_steps=100000"];
        args.extend(
            horizon
                .iter()
                .flat_map(|s| ["--set".to_string(), s.to_string()]),
        );
        args.extend(extra.iter().map(|s| s.to_string()));
        args
    };
    let mut child = common::spawn(env!("CARGO_BIN_EXE_bbac"), &far(&[]));
    let latest = |s: &str| part.join(s).join("checkpoints/latest");
    common::wait_for(&[latest("seed0"), latest("seed1")], 300);
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    for s in ["seed0", "seed1"] {
        let latest = std::fs::read_to_string(latest(s)).unwrap();
        let step: u64 = latest.trim().trim_start_matches("step_").parse().unwrap();
        assert!(step < 300, "{s}: killed too late (checkpoint at {step})");
    }
    // resume to the full run's 300 steps, then stop as the full run did at its end
    let args = far(&["--resume", "--stop-after", "300"]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = common::run(env!("CARGO_BIN_EXE_bbac"), &args);
    assert_eq!(o.status.code(), Some(130), "{}", text(&o));
    for seed in ["seed0", "seed1"] {
        assert_eq!(
            metrics_without_wall_time(&full.join(seed)),
            metrics_without_wall_time(&part.join(seed)),
            "{seed}"
        );
    }
}

/// Ctrl-C long before the first scheduled checkpoint still leaves one per seed (at the
/// episode end the run goes on to), so a session's last minutes are not lost, and the run
/// resumes from it.
#[test]
fn bbac_sigint_checkpoints_at_the_episode_end_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let part = dir.path().join("part");
    let mut args = tiny_args(&part, "rpbbac");
    for s in [
        "train.checkpoint_every=1000000",
        "train.total_steps=1000000",
    ] {
        args.extend(["--set".to_string(), s.to_string()]);
    }
    let child = common::spawn(env!("CARGO_BIN_EXE_bbac"), &args);
    // past learning_starts (100 steps), so the checkpoint holds a trained learner
    common::wait_for(&[part.join("recording.rrd")], 120);
    std::thread::sleep(std::time::Duration::from_secs(4));
    let o = common::interrupt(child);
    assert_eq!(o.status.code(), Some(130), "{}", text(&o));
    let mut steps = Vec::new();
    for s in ["seed0", "seed1"] {
        let latest = part.join(s).join("checkpoints/latest");
        let name = std::fs::read_to_string(&latest)
            .unwrap_or_else(|e| panic!("{s}: no checkpoint after Ctrl-C ({e}): {}", text(&o)));
        steps.push(
            name.trim()
                .trim_start_matches("step_")
                .parse::<u64>()
                .unwrap(),
        );
    }
    let until = (steps.iter().max().unwrap() + 60).to_string();
    args.extend(["--resume".to_string(), "--stop-after".to_string(), until]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = common::run(env!("CARGO_BIN_EXE_bbac"), &args);
    assert_eq!(o.status.code(), Some(130), "{}", text(&o));
    assert!(text(&o).contains("resum"), "{}", text(&o));
}

/// Both humanoid configs load and train a few steps: the learner's [-1, 1] actions reach
/// the motors mapped onto their ±0.4 (unmapped, the env refuses them and the run fails),
/// and the dense run's episodes end by termination when the humanoid falls.
#[test]
fn humanoid_configs_train_with_actions_mapped_onto_the_motors() {
    let dir = tempfile::tempdir().unwrap();
    for variant in ["dense", "sparse"] {
        let out = dir.path().join(variant);
        let config = format!("runs/bbac/humanoid_{variant}.toml");
        let mut args: Vec<String> = vec![config, "--out".into(), out.display().to_string()];
        for s in [
            "seeds=[0]",
            "train.total_steps=300",
            "train.learning_starts=150",
            "train.eval_every=300",
            "train.eval_episodes=1",
            "train.checkpoint_every=300",
            "agent.hidden=[16]",
            "agent.ensemble=2",
            "agent.batch_size=16",
            "humanoid.max_episode_steps=100",
        ] {
            args.push("--set".into());
            args.push(s.into());
        }
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = common::run(env!("CARGO_BIN_EXE_bbac"), &args);
        assert!(o.status.success(), "{variant}: {}", text(&o));
        let s = common::summary(&out);
        assert_eq!(s["env"], "humanoid", "{s}");
        assert_eq!(s["env_steps"], 300);
        let episodes = s["seeds"][0]["episodes"].as_u64().unwrap();
        // sparse: 100-step episodes, no termination; dense: uniform random torques fell it sooner
        if variant == "sparse" {
            assert_eq!(episodes, 3, "{s}");
        } else {
            assert!(
                episodes > 3,
                "dense episodes end when the humanoid falls: {s}"
            );
        }
    }
}

/// A humanoid model of the wrong shape and an unknown anchor or actor-state form are clear
/// errors naming what is wrong, not panics.
#[test]
fn bad_humanoid_model_and_agent_forms_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let run = |set: &str| {
        let out = dir.path().join("x");
        let args = [
            "runs/bbac/humanoid_sparse.toml",
            "--out",
            out.to_str().unwrap(),
            "--set",
            "seeds=[0]",
            "--set",
            set,
        ];
        common::run(env!("CARGO_BIN_EXE_bbac"), &args)
    };
    let o = run("humanoid.model=\"envs/assets/cartpole.xml\"");
    assert!(!o.status.success(), "{}", text(&o));
    common::says(&text(&o), &["cartpole.xml", "nq=24"]);
    for set in ["agent.anchor=\"big\"", "agent.actor_states=\"all\""] {
        let o = run(set);
        assert_eq!(o.status.code(), Some(2), "{set}: {}", text(&o));
        let key = set.split('=').next().unwrap().trim_start_matches("agent.");
        assert!(text(&o).contains(key), "{set}: {}", text(&o));
    }
}
