//! APES end to end through the `apes` binary on tiny settings: BC exports every prior with
//! the documented `summary.json` keys, transfer loads one by path and refuses one that does
//! not fit, the expert earns the maximum return, and resume is exact.
mod common;
use common::{run, run_ok, says, summary, text};

const BIN: &str = env!("CARGO_BIN_EXE_apes");

/// BC in seconds: one seed, 32-wide nets, 48 episodes, an update per episode after 8.
const TINY_BC: &[&str] = &[
    "seeds=[0]",
    "model.hidden=[32]",
    "bc.episodes=48",
    "bc.warmup_episodes=8",
    "bc.batch=\"episodes\"",
    "bc.batch_size=8",
    "bc.updates_per_episode=1.0",
    "schedule.eval_episodes=4",
    "schedule.log_every=4",
    "schedule.checkpoint_every=16",
];

/// Transfer in seconds: one seed, 32-wide nets, 40 episodes of 30 steps.
const TINY_RL: &[&str] = &[
    "seeds=[0]",
    "model.hidden=[32]",
    "rl.batch_episodes=4",
    "schedule.env_steps=1200",
    "schedule.warmup_episodes=4",
    "schedule.eval_every=10",
    "schedule.final_eval_episodes=3",
    "schedule.checkpoint_every=10",
];

fn args(
    cmd: &str,
    config: &str,
    out: &std::path::Path,
    sets: &[&str],
    extra: &[String],
) -> Vec<String> {
    let mut a = vec![
        cmd.to_string(),
        config.to_string(),
        "--out".into(),
        out.display().to_string(),
    ];
    for s in sets {
        a.push("--set".into());
        a.push(s.to_string());
    }
    a.extend(extra.iter().cloned());
    a
}

/// `apes explore CONFIG --prior PRIOR --episodes N --actor ACTOR`'s JSON line.
fn explore(
    config: &str,
    prior: &std::path::Path,
    episodes: usize,
    actor: &str,
) -> serde_json::Value {
    let (prior, n) = (prior.display().to_string(), episodes.to_string());
    let a = [
        "explore",
        config,
        "--prior",
        &prior,
        "--episodes",
        &n,
        "--actor",
        actor,
    ];
    let o = run_ok(BIN, &a);
    serde_json::from_slice(&o.stdout).expect("one JSON line")
}

/// Seed 0's `metrics.csv` without its wall-time column (which differs run to run).
fn metrics(run_dir: &std::path::Path) -> Vec<String> {
    let t = std::fs::read_to_string(run_dir.join("seed_0/metrics.csv")).unwrap();
    t.lines()
        .map(|l| {
            let mut c: Vec<&str> = l.split(',').collect();
            c.remove(1);
            c.join(",")
        })
        .collect()
}

fn call(a: &[String]) -> std::process::Output {
    let refs: Vec<&str> = a.iter().map(String::as_str).collect();
    run(BIN, &refs)
}

/// `apes transfer` on the sparse Nc = 2 task with [`TINY_RL`] and `extra` overrides.
fn tiny_transfer(out: &std::path::Path, extra: &[String]) -> std::process::Output {
    let sets: Vec<&str> = TINY_RL
        .iter()
        .copied()
        .chain(extra.iter().map(String::as_str))
        .collect();
    call(&args(
        "transfer",
        "runs/apes/corridor_sparse2.toml",
        out,
        &sets,
        &[],
    ))
}

/// Runs `cmd CONFIG` with `sets` through to the end in `<tmp>/full`, and in `<tmp>/cut`
/// stopped after 20 episodes (exit 130) and resumed; their metrics must agree row for row.
/// Returns the two run folders.
fn full_and_resumed(
    tmp: &std::path::Path,
    cmd: &str,
    config: &str,
    sets: &[&str],
) -> (std::path::PathBuf, std::path::PathBuf) {
    let full = tmp.join("full");
    let o = call(&args(cmd, config, &full, sets, &[]));
    assert!(o.status.success(), "{}", text(&o));
    let cut = tmp.join("cut");
    let o = call(&args(
        cmd,
        config,
        &cut,
        sets,
        &["--stop-after".into(), "20".into()],
    ));
    assert_eq!(o.status.code(), Some(130), "{}", text(&o));
    let o = call(&[
        cmd.to_string(),
        "--resume".into(),
        "--out".into(),
        cut.display().to_string(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(metrics(&full), metrics(&cut));
    (full, cut)
}

/// Runs `cmd CONFIG` with `sets` in `<tmp>/killed`, kills it with SIGKILL at a random point
/// after its first checkpoint (no checkpoint on the way out), resumes it to the end and
/// checks it against the uninterrupted run in `full`: the same metrics row for row and the
/// same `summary.json` apart from wall time and the run folder's own path.
fn killed_and_resumed(
    tmp: &std::path::Path,
    cmd: &str,
    config: &str,
    sets: &[&str],
    full: &std::path::Path,
) {
    let cut = tmp.join("killed");
    let mut child = common::spawn(BIN, &args(cmd, config, &cut, sets, &[]));
    common::wait_for(&[cut.join("seed_0/checkpoints/latest")], 300);
    let delay = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .subsec_nanos() as u64
        % 50;
    std::thread::sleep(std::time::Duration::from_millis(delay));
    assert!(
        child.try_wait().unwrap().is_none(),
        "{cmd} ended before the kill ({delay} ms after its first checkpoint): make the run longer"
    );
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let o = call(&[
        cmd.to_string(),
        "--resume".into(),
        "--out".into(),
        cut.display().to_string(),
    ]);
    assert!(
        o.status.success(),
        "killed {delay} ms after the first checkpoint: {}",
        text(&o)
    );
    assert_eq!(
        metrics(full),
        metrics(&cut),
        "killed {delay} ms after the first checkpoint"
    );
    let strip = |dir: &std::path::Path| {
        let mut v = summary(dir);
        v.as_object_mut()
            .unwrap()
            .retain(|k, _| !k.contains("wall") && !k.contains("second"));
        v.to_string().replace(dir.to_str().unwrap(), "")
    };
    assert_eq!(
        strip(full),
        strip(&cut),
        "killed {delay} ms after the first checkpoint"
    );
}

#[test]
fn bc_exports_priors_and_transfer_loads_them_or_refuses() {
    let tmp = tempfile::tempdir().unwrap();
    let bc = tmp.path().join("bc");
    let o = call(&args("bc", "runs/apes/corridor_bc.toml", &bc, TINY_BC, &[]));
    assert!(o.status.success(), "{}", text(&o));
    let s = summary(&bc);
    for name in ["s", "h1", "h10", "h20", "apes", "h1_kl_a", "h1_flat"] {
        let p = &s["priors"][name];
        for key in ["rho_m", "kl_h_h0", "bc_loss"] {
            assert!(
                p[key].as_f64().is_some_and(f64::is_finite),
                "{name}.{key}: {p}"
            );
        }
        let path = std::path::PathBuf::from(p["path"].as_str().unwrap());
        assert!(path.join("manifest.toml").is_file() && path.join("prior.bpk").is_file());
    }
    // the fixed masks' densities (table 4.3)
    let rho = |n: &str| s["priors"][n]["rho_m"].as_f64().unwrap();
    assert_eq!(
        (rho("s"), rho("h1"), rho("h10"), rho("h20")),
        (0.04, 0.05, 0.5, 1.0)
    );
    assert!(s["expert_return"].as_f64() == Some(4.0), "{s}");
    common::assert_views_have_data(&bc, Some("apes_bc"));

    let prior = |n: &str| format!("prior={}", bc.join("priors").join(n).display());
    for (variant, p) in [
        ("h1", Some("h1")),
        ("h1_kl_a", Some("h1_kl_a")),
        ("sac_rec", None),
    ] {
        let out = tmp.path().join(format!("rl_{variant}"));
        let mut extra = vec![format!("variant={variant}")];
        extra.extend(p.map(prior));
        let o = tiny_transfer(&out, &extra);
        assert!(o.status.success(), "{variant}: {}", text(&o));
        // h1 has a trained prior like the default config's `apes`: it shares the shipped layout
        common::assert_views_have_data(&out, (variant == "h1").then_some("apes_transfer"));
        let s = summary(&out);
        for key in [
            "return_mean",
            "return_std",
            "env_steps",
            "expert_return",
            "wall_time_s",
        ] {
            assert!(
                s[key].as_f64().is_some_and(f64::is_finite),
                "{variant} {key}: {s}"
            );
        }
        assert_eq!(s["n_seeds"], 1);
        assert_eq!(s["expert_return"], 1.0);
        assert!(s["env_steps"].as_u64().unwrap() >= 1200);
    }

    // tables 4.2-4.4 from the run folders, the thesis' numbers beside the measured ones
    let rep = tmp.path().join("report");
    let o = run_ok(
        BIN,
        &[
            "report",
            tmp.path().to_str().unwrap(),
            "--out",
            rep.to_str().unwrap(),
        ],
    );
    says(
        &text(&o),
        &[
            "| h1 | 0.05 |",
            "0.05 / 0.22",
            "| h1_kl_a | max 1 |",
            "0.75",
        ],
    );
    let csv = std::fs::read_to_string(rep.join("table_4_2.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4, "{csv}");
    assert!(rep.join("tables.md").is_file());
    // table 4.3 over the BC run's seeds: every fixed mask's ρ is the same in each seed, so its
    // mean is the best seed's and its std 0; n_seeds is the run's
    let t43 = std::fs::read_to_string(rep.join("table_4_3.csv")).unwrap();
    let header: Vec<&str> = t43.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).expect(name);
    let n_seeds = s["seeds"].as_array().unwrap().len().to_string();
    for line in t43.lines().skip(1) {
        let row: Vec<&str> = line.split(',').collect();
        assert_eq!(row[col("n_seeds")], n_seeds, "{line}");
        if ["s", "h1", "h10", "h20"].contains(&row[col("prior")]) {
            assert_eq!(row[col("rho_m_mean")], row[col("rho_m")], "{line}");
            assert_eq!(row[col("rho_m_std")], "0", "{line}");
        }
    }
    // figure 4.4 from the BC run's APES prior, and the BC run's own per-seed one
    let fig = rep.join("figure_4_4_CorridorMaze_0.png");
    assert_eq!(
        &std::fs::read(&fig).unwrap()[1..4],
        b"PNG",
        "{}",
        fig.display()
    );
    assert!(bc.join("seed_0/mask_apes.png").is_file());

    // a prior that is not the variant's, and a variant that needs one without it
    let o = tiny_transfer(
        &tmp.path().join("bad1"),
        &["variant=h10".into(), prior("h1")],
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    says(&text(&o), &["manifest.toml", "`h1`", "variant `h10`"]);
    let o = tiny_transfer(&tmp.path().join("bad2"), &[]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    says(&text(&o), &["prior", "--set prior=PATH"]);
    // a prior distilled for another observation layout
    let manifest = bc.join("priors/h1/manifest.toml");
    let bent = tmp.path().join("bent");
    std::fs::create_dir_all(&bent).unwrap();
    for f in std::fs::read_dir(bc.join("priors/h1")).unwrap() {
        let f = f.unwrap();
        std::fs::copy(f.path(), bent.join(f.file_name())).unwrap();
    }
    let m = std::fs::read_to_string(&manifest)
        .unwrap()
        .replace("obs_dim = 8", "obs_dim = 12");
    std::fs::write(bent.join("manifest.toml"), m).unwrap();
    let o = tiny_transfer(
        &tmp.path().join("bad3"),
        &["variant=h1".into(), format!("prior={}", bent.display())],
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    says(&text(&o), &["obs_dim", "12 entries", "has 8"]);
}

/// The expert earns each task's maximum return (source 4, sparse 1, semi-sparse 8).
#[test]
fn expert_reaches_the_maximum_return_on_every_config() {
    for (config, max) in [
        ("runs/apes/corridor_bc.toml", 4.0),
        ("runs/apes/corridor_sparse2.toml", 1.0),
        ("runs/apes/corridor_semisparse4.toml", 8.0),
    ] {
        let o = run_ok(BIN, &["expert", config, "--episodes", "20"]);
        let line = String::from_utf8_lossy(&o.stdout);
        let v: serde_json::Value = serde_json::from_str(line.trim()).unwrap();
        assert_eq!(v["return_mean"], max, "{config}: {v}");
        assert_eq!(v["max_return"], max, "{config}: {v}");
    }
}

/// A transfer run stopped halfway and resumed writes the same metrics and final return as
/// one that ran through.
#[test]
fn transfer_resume_is_exact() {
    let tmp = tempfile::tempdir().unwrap();
    let sets: Vec<&str> = TINY_RL
        .iter()
        .copied()
        .chain(["variant=sac_hier_rec"])
        .collect();
    let (full, cut) = full_and_resumed(
        tmp.path(),
        "transfer",
        "runs/apes/corridor_sparse2.toml",
        &sets,
    );
    assert_eq!(summary(&full)["returns"], summary(&cut)["returns"]);
    killed_and_resumed(
        tmp.path(),
        "transfer",
        "runs/apes/corridor_sparse2.toml",
        &sets,
        &full,
    );
}

/// BC with DAgger learns the expert in the shipped schedule (batches of 128 time steps, one
/// epoch: 0.1875 updates per episode, ~180 updates over 1000 episodes, 64-wide nets): π
/// earns the source task's maximum return, its NLL of held-out expert labels is well below
/// the uniform policy's (0), a prior that sees more history is closer to π (table 4.3's
/// ordering H1 > H10, H20), and APES' learned mask keeps some but few inputs (0 < ρ < 0.5)
/// and brings its prior closer to π than H1's (table 4.3: .20 against .22).
#[test]
fn bc_learns_the_expert_and_longer_histories_distil_better() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("bc");
    let sets = [
        "seeds=[0]",
        "model.hidden=[64, 64]",
        "priors=[\"s\", \"h1\", \"h10\", \"h20\", \"apes\"]",
        "bc.episodes=1000",
        "bc.warmup_episodes=16",
        "bc.lr=1e-3",
        "schedule.eval_episodes=20",
        "schedule.log_every=100",
        "schedule.checkpoint_every=1000",
    ];
    let o = call(&args("bc", "runs/apes/corridor_bc.toml", &out, &sets, &[]));
    assert!(o.status.success(), "{}", text(&o));
    let s = summary(&out);
    assert_eq!(s["seeds"][0]["policy_return"], 4.0, "{s}");
    assert!(s["seeds"][0]["bc_loss"].as_f64().unwrap() < -1.0, "{s}");
    let kl = |n: &str| s["priors"][n]["kl_h_h0"].as_f64().unwrap();
    assert!(kl("h10") < kl("h1") && kl("h20") < kl("h1"), "{s}");
    let rho = s["priors"]["apes"]["rho_m"].as_f64().unwrap();
    assert!(rho > 0.0 && rho < 0.5, "APES mask density {rho}: {s}");
    assert!(kl("apes") < kl("h1"), "{s}");
    // `apes explore --actor pi-greedy` rolls out the π exported with a prior as BC evaluated it
    let r = explore(
        "runs/apes/corridor_bc.toml",
        &out.join("priors/h1"),
        10,
        "pi-greedy",
    );
    assert_eq!(r["actor"], "pi-greedy", "{r}");
    assert_eq!(r["return_mean"], s["seeds"][0]["policy_return"], "{r}");
}

/// A BC run stopped halfway and resumed writes the same metrics and exports priors that
/// measure the same as one that ran through.
#[test]
fn bc_resume_is_exact() {
    let tmp = tempfile::tempdir().unwrap();
    let (full, cut) = full_and_resumed(tmp.path(), "bc", "runs/apes/corridor_bc.toml", TINY_BC);
    // the exported priors measure the same (their files carry random parameter ids)
    let (a, b) = (summary(&full), summary(&cut));
    assert_eq!(
        a["priors"].to_string().replace(full.to_str().unwrap(), ""),
        b["priors"].to_string().replace(cut.to_str().unwrap(), "")
    );
    killed_and_resumed(
        tmp.path(),
        "bc",
        "runs/apes/corridor_bc.toml",
        TINY_BC,
        &full,
    );
}

/// Validation rollouts during BC draw on no training stream, and `keep = "best"` measures and
/// exports the networks of the best validation: with validation every 8 episodes the training
/// columns equal those of a run without it; the kept episode is the validation column's first
/// maximum; the kept networks measure exactly as a run that stopped at that episode; and a
/// run stopped after the snapshot and resumed (the snapshot in its checkpoint) ends the same.
#[test]
fn bc_validation_leaves_training_alone_and_keep_best_restores_that_snapshot() {
    let tmp = tempfile::tempdir().unwrap();
    let config = "runs/apes/corridor_bc.toml";
    let with = |extra: &[&str]| -> Vec<String> {
        TINY_BC.iter().chain(extra).map(|s| s.to_string()).collect()
    };
    let bc = |name: &str, sets: &[String]| {
        let out = tmp.path().join(name);
        let refs: Vec<&str> = sets.iter().map(String::as_str).collect();
        let o = call(&args("bc", config, &out, &refs, &[]));
        assert!(o.status.success(), "{}", text(&o));
        out
    };
    let best_sets = with(&[
        "schedule.validation_every=8",
        "schedule.validation_episodes=2",
        "schedule.keep=\"best\"",
    ]);
    let plain = bc("plain", &with(&["schedule.validation_every=0"]));
    let best = bc("best", &best_sets);

    // the validation column, dropped, leaves the plain run's rows
    let rows = metrics(&best);
    let header: Vec<&str> = rows[0].split(',').collect();
    let col = header
        .iter()
        .position(|c| *c == "eval/validation_return")
        .expect("an eval/validation_return column");
    let drop_col = |l: &String| {
        let mut c: Vec<&str> = l.split(',').collect();
        c.remove(col);
        c.join(",")
    };
    assert_eq!(
        rows.iter().map(drop_col).collect::<Vec<_>>(),
        metrics(&plain)
    );
    let mut first_max = (f64::NEG_INFINITY, 0u64);
    for l in &rows[1..] {
        let c: Vec<&str> = l.split(',').collect();
        let v: f64 = c[col].parse().unwrap();
        if v > first_max.0 {
            first_max = (v, c[0].parse().unwrap());
        }
    }
    let s = summary(&best);
    let kept = s["seeds"][0]["kept_episode"].as_u64().unwrap();
    assert_eq!(kept, first_max.1, "{s}");
    assert_eq!(summary(&plain)["seeds"][0]["kept_episode"], 48);
    assert!(best.join("plots/eval_validation_return.png").is_file());

    // the kept networks are the networks after episode `kept`
    let stopped = bc("stopped", &with(&[&format!("bc.episodes={kept}")]));
    let measured = |dir: &std::path::Path| {
        let v = summary(dir);
        let p = v["priors"].to_string().replace(dir.to_str().unwrap(), "");
        (p, v["seeds"][0]["bc_loss"].clone())
    };
    assert_eq!(measured(&best), measured(&stopped));

    // resume restores the snapshot too
    let sets: Vec<&str> = best_sets.iter().map(String::as_str).collect();
    let resumed = tmp.path().join("resumed");
    std::fs::create_dir_all(&resumed).unwrap();
    let (full, cut) = full_and_resumed(&resumed, "bc", config, &sets);
    assert_eq!(measured(&full), measured(&cut));
    assert_eq!(measured(&full), measured(&best));
}

/// Bad config values stop before any work with exit 2 and a message naming the file, the
/// key and what is expected.
#[test]
fn bad_apes_configs_name_the_file_and_key() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("x").display().to_string();
    for (cmd, config, set, parts) in [
        (
            "bc",
            "runs/apes/corridor_bc.toml",
            "bc.betaa=1",
            vec!["corridor_bc.toml", "betaa"],
        ),
        (
            "bc",
            "runs/apes/corridor_bc.toml",
            "priors=[\"h0\"]",
            vec!["priors", "h<n>"],
        ),
        (
            "bc",
            "runs/apes/corridor_bc.toml",
            "model.inputs.prior.slot_obs=[[0, 9]]",
            vec!["model.inputs.prior", "<= 8", "CorridorMaze"],
        ),
        (
            "transfer",
            "runs/apes/corridor_sparse2.toml",
            "variant=\"apez\"",
            vec!["corridor_sparse2.toml", "variant", "sac_hier_rec"],
        ),
        (
            "transfer",
            "runs/apes/corridor_sparse2.toml",
            "rl.retrace_lambda=2.0",
            vec!["rl.retrace_lambda", "[0, 1]"],
        ),
    ] {
        let o = run(BIN, &[cmd, config, "--out", &out, "--set", set]);
        assert_eq!(o.status.code(), Some(2), "{set}: {}", text(&o));
        says(&text(&o), &parts);
        assert!(
            !std::path::Path::new(&out).exists(),
            "{set}: a run folder was created"
        );
    }
}

/// The CubeStack configs parse, and πL and the prior πH0 read proprioception only (gripper
/// position and grasp state, observation entries 0..4) and past actions, never a cube
/// coordinate or the task id (thesis lines 9083–9087), while πH and the critic read both.
#[test]
fn cubestack_priors_read_proprioception_only() {
    use embodied::experiments::apes::{bc::BcConfig, transfer::TransferConfig};
    use envs::cubestack::{OBS_CUBES, OBS_PROPRIO, OBS_TASK};
    let path = |p: &str| std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(p);
    let bc: BcConfig = embodied::config::load(&path("runs/apes/cubestack_bc.toml"), &[])
        .unwrap()
        .config;
    let rl: TransferConfig =
        embodied::config::load(&path("runs/apes/cubestack_transfer4.toml"), &[])
            .unwrap()
            .config;
    let reads = |spec: &embodied::apes::inputs::InputSpec, r: std::ops::Range<usize>| {
        spec.current
            .iter()
            .chain(&spec.slot_obs)
            .any(|[a, b]| *a < r.end && r.start < *b)
    };
    for m in [&bc.model, &rl.model] {
        for (name, spec) in [("low", &m.inputs.low), ("prior", &m.inputs.prior)] {
            assert!(reads(spec, OBS_PROPRIO), "{name} reads proprioception");
            assert!(
                !reads(spec, OBS_CUBES.start..OBS_TASK.end),
                "{name} reads {spec:?}"
            );
        }
        assert!(reads(&m.inputs.high, OBS_CUBES) && reads(&m.inputs.high, OBS_TASK));
    }
}

/// The APES pipeline runs on CubeStack unchanged: BC on the source pairs exports priors
/// whose fixed masks have table 4.3's CubeStack densities (S 0.03, H1 0.05, H10 0.50, H20
/// 1.00 over 20 slots of proprioception and action), and transfer to four cubes loads one.
#[test]
fn cubestack_bc_exports_priors_that_transfer_loads() {
    let tmp = tempfile::tempdir().unwrap();
    let bc = tmp.path().join("bc");
    let mut sets: Vec<&str> = TINY_BC.to_vec();
    sets.push("schedule.replay_episodes=48");
    let o = call(&args("bc", "runs/apes/cubestack_bc.toml", &bc, &sets, &[]));
    assert!(o.status.success(), "{}", text(&o));
    common::assert_views_have_data(&bc, None);
    let s = summary(&bc);
    // π's action errors per phase of the expert's plan: phases 1..=6, each with its steps
    for e in s["seeds"][0]["action_error"].as_array().unwrap() {
        let by = e["by_phase"].as_object().expect("by_phase");
        assert!(!by.is_empty(), "{e}");
        for (k, v) in by {
            assert!(matches!(k.parse::<u8>(), Ok(1..=6)), "phase {k}");
            assert!(v["steps"].as_u64().unwrap() > 0, "{e}");
            assert_eq!(v["greedy"].as_array().unwrap().len(), 4, "{e}");
        }
    }
    for (prior, rho) in [("s", 0.025), ("h1", 0.05), ("h10", 0.5), ("h20", 1.0)] {
        let got = s["priors"][prior]["rho_m"].as_f64().unwrap();
        assert!((got - rho).abs() < 1e-9, "{prior}: rho {got}");
    }
    let rl = tmp.path().join("rl");
    let prior = format!("prior=\"{}\"", bc.join("priors/h1").display());
    let mut sets: Vec<&str> = TINY_RL.to_vec();
    sets.extend(["variant=\"h1\"", prior.as_str(), "schedule.env_steps=1300"]);
    let o = call(&args(
        "transfer",
        "runs/apes/cubestack_transfer4.toml",
        &rl,
        &sets,
        &[],
    ));
    assert!(o.status.success(), "{}", text(&o));
    let s = summary(&rl);
    assert_eq!(s["env"], "CubeStack");
    assert_eq!(s["max_return"], 4.0);
    assert!(s["return_mean"].as_f64().unwrap().is_finite());
    // `apes explore` groups its episodes by task: each a pair of distinct cubes, heaviest
    // (lowest index) first, together every episode, and their means average to the total
    let r = explore(
        "runs/apes/cubestack_bc.toml",
        &bc.join("priors/h1"),
        12,
        "prior",
    );
    let by = r["by_task"].as_object().expect("by_task");
    let (mut n, mut total) = (0, 0.0);
    for (task, v) in by {
        let c: Vec<usize> = task.split('-').map(|c| c.parse().unwrap()).collect();
        assert!(c.len() == 2 && c[0] < c[1] && c[1] < 4, "task {task}");
        let k = v["episodes"].as_u64().unwrap();
        n += k;
        total += k as f64 * v["return_mean"].as_f64().unwrap();
    }
    assert!(by.len() > 1, "12 episodes draw more than one pair: {r}");
    assert_eq!(n, 12, "{r}");
    let mean = r["return_mean"].as_f64().unwrap();
    assert!((total / 12.0 - mean).abs() < 1e-9, "{r}");
}

/// Figure 4.6's scene: a CubeStack rollout draws the gripper (dotted) and the four cubes
/// (dashed, labelled by their place in the mass order) with one point per step, where they
/// really were; CorridorMaze has no scene and draws nothing.
#[test]
fn cubestack_rollout_scene_tracks_the_gripper_and_cubes() {
    use embodied::apes::EnvConfig;
    use embodied::experiments::apes::{run_episode, SceneLog};
    use rand::SeedableRng;
    let tmp = tempfile::tempdir().unwrap();
    let viz = embodied::viz::Viz::create(
        "embodied_apes",
        "scene",
        &tmp.path().join("r.rrd"),
        &embodied::viz::Live::Off,
    )
    .unwrap();
    let cfg: EnvConfig =
        toml::from_str("[cubestack]\ntask_cubes = 2\nmax_episode_steps = 12").unwrap();
    let mut env = cfg.make().unwrap();
    let mut scene = SceneLog::new("rollout/scene/seed_0".into());
    let mut rng = rand::rngs::StdRng::seed_from_u64(0);
    let mut grips = Vec::new();
    let ep = run_episode(env.as_mut(), 3, |ep, env| {
        scene.step(&viz, env).unwrap();
        let t = ep.obs.len() / 32 - 1;
        grips.push([ep.obs[32 * t], ep.obs[32 * t + 1], ep.obs[32 * t + 2]]);
        (env.expert_action(&mut rng), None, 0.0)
    })
    .unwrap();
    let tracks = scene.tracks();
    let names: Vec<&str> = tracks.iter().map(|(t, _)| t.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "gripper",
            "1. cube 0, 0.40 kg",
            "2. cube 1, 0.30 kg",
            "3. cube 2, 0.20 kg",
            "4. cube 3, 0.10 kg"
        ]
    );
    assert!(!tracks[0].0.dashed && tracks[1..].iter().all(|(t, _)| t.dashed));
    assert_eq!(tracks[0].1.len(), ep.reward.len());
    for (p, q) in tracks[0].1.iter().zip(&grips) {
        assert!((0..3).all(|i| (p[i] - q[i]).abs() < 1e-5), "{p:?} vs {q:?}");
    }
    let png = tmp.path().join("paths.png");
    scene.finish(&viz, &png, "paths").unwrap();
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);
    let corridor: EnvConfig = toml::from_str(
        "[corridor_maze]\nsequence = [1]\nreward = \"sparse\"\ndepth = 6\nwidth = 0.9\nmax_episode_steps = 12",
    )
    .unwrap();
    assert!(corridor.make().unwrap().scene().is_none());
}
