//! BBO policy evaluation (thesis §3.6.1, A.2) through the `bbo_eval` binary: smoke runs,
//! TD(0)'s divergence on the Tsitsiklis triangle reported without stopping, and config errors;
//! and the exact LQ pendulum values (envs code) against Monte Carlo. The learners' unit tests
//! live next to them in `src/bbo/`.
mod common;
use std::path::Path;

use envs::policy_eval::{self, lq_pendulum::LqPendulumConfig, LqPendulum};
use rand::{rngs::StdRng, SeedableRng};

/// The exact (Lyapunov) values of the LQ pendulum's optimal policy equal Monte Carlo returns
/// within 2% on a few stationary states (a 5-link pendulum with an action penalty keeps the test fast).
#[test]
fn lq_pendulum_lyapunov_values_match_monte_carlo() {
    // an action penalty, so the optimal policy is not dead-beat and P is not just Q
    let cfg = LqPendulumConfig {
        links: 5,
        noise: 0.3,
        action_penalty: 0.01,
        ..Default::default()
    };
    let sys = LqPendulum::new(cfg, 0.98).expect("Riccati and Lyapunov solve");
    let mut rng = StdRng::seed_from_u64(4);
    let set = sys.eval_set(3, 500, 50, &mut rng);
    let d = sys.dim();
    let states: Vec<nalgebra::DVector<f64>> = (0..3)
        .map(|i| {
            nalgebra::DVector::from_iterator(
                d,
                set.obs[i * d..(i + 1) * d].iter().map(|x| *x as f64),
            )
        })
        .collect();
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let mc = policy_eval::monte_carlo_values(
        &states,
        2000,
        400,
        0.98,
        7,
        threads,
        |s, rng| {
            let (n, r) = sys.step(s, rng);
            (n, r, false)
        },
        &|| {},
    );
    for i in 0..3 {
        let exact = set.values[i];
        let rel = (mc[i] - exact).abs() / exact.abs();
        eprintln!(
            "state {i}: Lyapunov {exact:.4}, Monte Carlo {:.4}, relative error {:.4}",
            mc[i], rel
        );
        assert!(
            rel < 0.02,
            "state {i}: Lyapunov {exact} vs Monte Carlo {}",
            mc[i]
        );
    }
}

/// The shipped Mountain Car config with 2 lower-level steps instead of 10, written into `dir`
/// (`--set` cannot address one entry of the `[[methods]]` array).
fn short_mountaincar(dir: &Path) -> std::path::PathBuf {
    let text = std::fs::read_to_string(common::root().join("runs/bbo/mountaincar.toml"))
        .unwrap()
        .replace("lower_steps = 10", "lower_steps = 2");
    let cfg = dir.join("mc.toml");
    std::fs::write(&cfg, text).unwrap();
    cfg
}

fn bbo_eval(config: &Path, out: &Path, sets: &[&str]) -> std::process::Output {
    let mut args: Vec<String> = vec![
        config.display().to_string(),
        "--out".into(),
        out.display().to_string(),
    ];
    for s in sets {
        args.push("--set".into());
        args.push(s.to_string());
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    common::run(env!("CARGO_BIN_EXE_bbo_eval"), &args)
}

const TINY_MOUNTAINCAR: &[&str] = &[
    "seeds=2",
    "steps=40",
    "eval_every=10",
    "batch_size=64",
    "hidden=16",
    "task.transitions=2000",
    "task.grid=5",
    "task.mc_rollouts=1",
    "task.mc_horizon=300",
];

/// A tiny Mountain Car run of every method: summary.json has the documented keys per method,
/// metrics.csv one column per method and seed, a PNG is written, and the same seed gives the
/// same numbers.
#[test]
fn bbo_eval_smoke_run_is_complete_and_deterministic() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = short_mountaincar(dir.path());
    let sets = TINY_MOUNTAINCAR;
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    for out in [&a, &b] {
        let o = bbo_eval(&cfg, out, sets);
        assert_eq!(o.status.code(), Some(0), "{}", common::text(&o));
    }
    common::assert_views_have_data(&a, Some("bbo_eval"));
    let summary = common::summary(&a);
    let methods = summary["methods"].as_object().unwrap();
    assert_eq!(methods.len(), 8);
    for (name, m) in methods {
        for key in [
            "final_rmse_mean",
            "final_rmse_std",
            "diverged",
            "diverged_at_step",
            "seeds",
            "wall_s_per_100k_steps",
        ] {
            assert!(m.get(key).is_some(), "{name}: no `{key}`");
        }
        assert_eq!(m["seeds"], serde_json::json!([0, 1]));
    }
    assert_eq!(
        methods["gradient BBO w/ prior"]["algorithm"],
        "gradient_bbo"
    );
    assert_eq!(methods["TD(0)"]["algorithm"], "td0");
    assert!(a.join("plots/rmse.png").is_file());
    let header = std::fs::read_to_string(a.join("metrics.csv"))
        .unwrap()
        .lines()
        .next()
        .unwrap()
        .to_string();
    assert!(
        header.contains("eval/rmse/gradient_bbo_w_prior/seed_1")
            && header.contains("eval/rmse/td_0/mean")
            && !header.contains(",rmse/"),
        "{header}"
    );
    assert_eq!(
        common::metrics_without_wall_time(&a),
        common::metrics_without_wall_time(&b),
        "same seed, same numbers"
    );
}

/// A run stopped part-way through a method (`--stop-after`, as SIGINT: checkpoint, exit 130)
/// and continued with `--resume` ends with the same numbers as a run that was never stopped;
/// the uninterrupted run's summary names the engine and each method's wall time.
#[test]
fn bbo_eval_resumes_a_stopped_run_to_the_same_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = short_mountaincar(dir.path());
    let (whole, parts) = (dir.path().join("whole"), dir.path().join("parts"));
    let o = bbo_eval(&cfg, &whole, TINY_MOUNTAINCAR);
    assert_eq!(o.status.code(), Some(0), "{}", common::text(&o));
    let out = parts.to_str().unwrap();
    let cfg_s = cfg.to_str().unwrap();
    let mut args = vec![cfg_s, "--out", out, "--stop-after", "20"];
    let sets: Vec<String> = TINY_MOUNTAINCAR
        .iter()
        .flat_map(|s| ["--set".to_string(), s.to_string()])
        .collect();
    args.extend(sets.iter().map(|s| s.as_str()));
    let o = common::run(env!("CARGO_BIN_EXE_bbo_eval"), &args);
    assert_eq!(o.status.code(), Some(130), "{}", common::text(&o));
    assert!(common::summary(&parts)["interrupted"].as_bool().unwrap());
    let o = common::run(env!("CARGO_BIN_EXE_bbo_eval"), &["--resume", "--out", out]);
    assert_eq!(o.status.code(), Some(0), "{}", common::text(&o));
    let (a, b) = (common::summary(&whole), common::summary(&parts));
    assert!(!b["interrupted"].as_bool().unwrap());
    for (name, m) in a["methods"].as_object().unwrap() {
        assert_eq!(
            m["final_rmse_per_seed"], b["methods"][name]["final_rmse_per_seed"],
            "{name}"
        );
        assert_eq!(
            m["steps_done_per_seed"],
            serde_json::json!([40, 40]),
            "{name}"
        );
        assert!(m["wall_s"].as_f64().unwrap() > 0.0, "{name}");
    }
    assert_eq!(a["engine"], "batched");
    assert_eq!(
        common::metrics_without_wall_time(&whole),
        common::metrics_without_wall_time(&parts),
        "resumed metrics.csv"
    );
}

/// The triangle through the binary (with a tighter divergence bound, so TD(0) crosses it in
/// 40k steps): TD(0) and gradient BBO in the thesis' configuration (table A.1's local steps)
/// are reported as diverged with their steps (a finding: figure 3.3's convergent BBO does not
/// follow from the text), the other methods still run to the end, and the exit status is 0.
#[test]
fn bbo_eval_reports_td0_and_thesis_gradient_bbo_diverging_without_stopping() {
    let dir = tempfile::tempdir().unwrap();
    let o = bbo_eval(
        &common::root().join("runs/bbo/tsitsiklis.toml"),
        &dir.path().join("t"),
        &["steps=40000", "divergence_factor=2"],
    );
    let t = common::text(&o);
    assert_eq!(o.status.code(), Some(0), "{t}");
    let summary = common::summary(&dir.path().join("t"));
    let td = &summary["methods"]["TD(0)"];
    assert_eq!(td["diverged"], true, "{td}");
    assert!(td["diverged_at_step"].as_u64().unwrap() > 0);
    assert_eq!(summary["methods"]["gradient BBO"]["diverged"], true);
    for name in ["TDC", "GTD2", "gradient BBO, exact MAP (oracle)"] {
        let m = &summary["methods"][name];
        assert_eq!(m["diverged"], false, "{name}: {m}");
        assert!(m["final_rmse_mean"].as_f64().unwrap() < 1e-1, "{name}: {m}");
    }
    common::says(&t, &["TD(0)", "diverged at step"]);
}

/// Bad `[task]` and `[[methods]]` keys: exit 2 with the file, the key and the expected form,
/// never a panic. Each task and each algorithm takes exactly its own keys.
#[test]
fn bbo_eval_config_errors_name_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let read = |name: &str| std::fs::read_to_string(common::root().join(name)).unwrap();
    let triangle = read("runs/bbo/tsitsiklis.toml");
    let (puddle, mc) = (
        read("runs/bbo/puddle.toml"),
        read("runs/bbo/mountaincar.toml"),
    );
    let cut = mc.find("mc_horizon = 1000").unwrap();
    let line_end = cut + mc[cut..].find('\n').unwrap() + 1;
    let exact_map = puddle.replacen(
        "algorithm = \"gradient_bbo\"",
        "algorithm = \"gradient_bbo\"\nlower_level = \"exact_map\"",
        1,
    );
    // (config text, --set overrides, what the message must say); every case exits 2, no panic
    let cases: Vec<(String, Vec<&str>, Vec<&str>)> = vec![
        // a key of another algorithm
        (
            triangle.replacen("lr = 2e-3", "lr = 2e-3\nfast_lr = 1.0", 1),
            vec![],
            vec![
                "bad.toml",
                "key `methods[1]`",
                "algorithm `td0`",
                "unknown field `fast_lr`, expected `lr`",
            ],
        ),
        // an unknown key in a method
        (
            triangle.replacen("slow_lr = 0.1", "slow_lr = 0.1\nslow_rate = 0.1", 1),
            vec![],
            vec![
                "key `methods[2]`",
                "algorithm `tdc`",
                "unknown field `slow_rate`",
            ],
        ),
        // a missing key
        (
            triangle.replacen("lr = 2e-3", "", 1),
            vec![],
            vec!["key `methods[1]`", "missing field `lr`"],
        ),
        // a wrong type names the key inside the method
        (
            triangle.replacen("lr = 2e-3", "lr = \"fast\"", 1),
            vec![],
            vec![
                "key `methods[1]`: algorithm `td0`: key `lr`",
                "expected f64",
            ],
        ),
        // an unknown algorithm
        (
            triangle.replacen("algorithm = \"td0\"", "algorithm = \"sarsa\"", 1),
            vec![],
            vec![
                "key `methods[1]`",
                "unknown variant `sarsa`",
                "`gradient_bbo`, `direct_bbo`, `td0`, `tdc`, `gtd2`",
            ],
        ),
        // a key of another task in [task]
        (
            triangle.clone(),
            vec!["task.grid=25"],
            vec![
                "key `task`",
                "task `tsitsiklis`",
                "unknown field `grid`, expected `omega0`",
            ],
        ),
        (
            mc.clone(),
            vec!["task.noise=0.01"],
            vec!["task `mountaincar`", "unknown field `noise`"],
        ),
        // a missing task key, a wrong type in [task], an unknown task
        (
            format!("{}{}", &mc[..cut], &mc[line_end..]),
            vec![],
            vec![
                "key `task`",
                "task `mountaincar`",
                "missing field `mc_horizon`",
            ],
        ),
        (
            mc.clone(),
            vec!["task.grid=\"big\""],
            vec!["task `mountaincar`: key `grid`", "expected usize"],
        ),
        (
            mc.clone(),
            vec!["task.name=cartpole"],
            vec!["key `task`", "unknown variant `cartpole`"],
        ),
        // out of range, and not a table
        (triangle.clone(), vec!["steps=0"], vec!["key `steps` = 0"]),
        (mc.clone(), vec!["task.grid=1"], vec!["key `task.grid` = 1"]),
        (triangle.clone(), vec!["methods=3"], vec!["methods"]),
        // the exact lower level drops the step keys, and exists only for the scalar triangle
        (
            exact_map.clone(),
            vec![],
            vec![
                "key `methods[0]`",
                "lower_level `exact_map`",
                "unknown field `lower_lr`, expected one of `upper_lr`, `upper_step`",
            ],
        ),
        (
            exact_map
                .replacen("lower_lr = 1e-2\n", "", 1)
                .replacen("lower_steps = 10\n", "", 1),
            vec![],
            vec!["methods[0].lower_level", "triangle"],
        ),
    ];
    let bad = dir.path().join("bad.toml");
    for (n, (text, sets, expected)) in cases.into_iter().enumerate() {
        std::fs::write(&bad, text).unwrap();
        let o = bbo_eval(&bad, &dir.path().join(format!("o{n}")), &sets);
        let t = common::text(&o);
        assert_eq!(o.status.code(), Some(2), "case {n}: {t}");
        assert!(!t.contains("panicked"), "case {n}: {t}");
        for e in expected {
            assert!(t.contains(e), "case {n}: no `{e}` in:\n{t}");
        }
    }
}

/// `only` runs the named methods alone (what a sweep over methods sets), with the numbers they
/// have inside the full comparison; a name that is no method is refused, naming the key.
#[test]
fn bbo_eval_only_runs_the_named_methods_with_the_same_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = short_mountaincar(dir.path());
    let (all, only) = (dir.path().join("all"), dir.path().join("only"));
    let o = bbo_eval(&cfg, &all, TINY_MOUNTAINCAR);
    assert_eq!(o.status.code(), Some(0), "{}", common::text(&o));
    let mut sets = TINY_MOUNTAINCAR.to_vec();
    sets.push("only=[\"TD(0)\", \"TDC\"]");
    let o = bbo_eval(&cfg, &only, &sets);
    assert_eq!(o.status.code(), Some(0), "{}", common::text(&o));
    let (a, b) = (common::summary(&all), common::summary(&only));
    let names: Vec<&String> = b["methods"].as_object().unwrap().keys().collect();
    assert_eq!(names, ["TD(0)", "TDC"]);
    assert!(a["methods"].as_object().unwrap().len() > 2);
    for n in names {
        assert_eq!(
            a["methods"][n]["final_rmse_per_seed"], b["methods"][n]["final_rmse_per_seed"],
            "{n}"
        );
    }
    sets.pop();
    sets.push("only=[\"TD(1)\"]");
    let o = bbo_eval(&cfg, &dir.path().join("bad"), &sets);
    assert_eq!(o.status.code(), Some(2), "{}", common::text(&o));
    common::says(
        &common::text(&o),
        &["only[0]", "TD(1)", "[[methods]] entry"],
    );
}
