//! BBO policy evaluation (thesis §3.6.1, A.2): TD(0)'s divergence and the gradient-TD
//! methods' convergence on the Tsitsiklis triangle, exact LQ values against Monte Carlo,
//! the BBO critic loss's gradient against finite differences, and smoke runs of `bbo_eval`.
mod common;
use std::path::Path;

use burn::prelude::*;
use embodied::bbo::gradient_bbo::{GradientBbo, GradientBboSettings};
use embodied::bbo::train::{train_triangle, SeedRun, TrainSettings};
use embodied::bbo::value_net::ValueNetConfig;
use embodied::bbo::{Algorithm, Batch, LowerLevel, MethodConfig};
use envs::policy_eval::{self, lq_pendulum::LqPendulumConfig, tsitsiklis, LqPendulum};
use rand::{rngs::StdRng, SeedableRng};

fn method(algorithm: Algorithm, f: impl FnOnce(&mut MethodConfig)) -> MethodConfig {
    let mut m = MethodConfig {
        name: format!("{algorithm:?}"),
        algorithm,
        lr: None,
        lower_lr: None,
        upper_lr: None,
        prior_weight: None,
        lower_steps: None,
        lower_level: None,
        fast_lr: None,
        slow_lr: None,
    };
    f(&mut m);
    m
}

/// Table A.1's learning rates on the triangle with normalised steps (see `src/bbo/triangle.rs`):
/// TD(0)'s error grows past 10× its start within the shipped budget (150k steps) and is flagged
/// diverged; TDC, GTD2 and gradient BBO with the exact lower-level MAP end below 1e-2 MSE
/// without ever rising above the start; gradient BBO whose lower level takes local gradient
/// steps follows TD(0) upwards (its local optimum lies on TD's side).
#[test]
fn triangle_td0_diverges_and_tdc_gtd2_bbo_converge() {
    let t = |steps| TrainSettings {
        steps,
        eval_every: 50,
        batch_size: 6,
        gamma: tsitsiklis::GAMMA,
        hidden: 1,
        divergence_factor: 10.0,
    };
    let mse = |r: &SeedRun| r.curve.last().unwrap().1.powi(2);
    let td0 = method(Algorithm::Td0, |m| m.lr = Some(2e-3));
    let r = train_triangle(&td0, &t(150_000), 0.0, None, &mut |_, _| {});
    let start = r.curve[0].1;
    let step = r.diverged_at_step.expect("TD(0) diverges on the triangle");
    assert!(
        r.curve.last().unwrap().1 > 10.0 * start,
        "{:?}",
        r.curve.last()
    );
    assert!(
        (100_000..150_000).contains(&step),
        "TD(0) diverged at step {step}"
    );
    let gradient_td = |fast: f64| {
        move |m: &mut MethodConfig| {
            m.fast_lr = Some(fast);
            m.slow_lr = Some(0.1);
        }
    };
    let bbo = |level: LowerLevel| {
        move |m: &mut MethodConfig| {
            m.upper_lr = Some(0.1);
            m.prior_weight = Some(0.0);
            m.lower_level = Some(level);
            if level == LowerLevel::Steps {
                m.lower_lr = Some(0.8);
                m.lower_steps = Some(1);
            }
        }
    };
    for (m, steps) in [
        (method(Algorithm::Tdc, gradient_td(1.0)), 10_000),
        (method(Algorithm::Gtd2, gradient_td(0.8)), 10_000),
        (
            method(Algorithm::GradientBbo, bbo(LowerLevel::ExactMap)),
            1_000,
        ),
    ] {
        let r = train_triangle(&m, &t(steps), 0.0, None, &mut |_, _| {});
        assert!(r.diverged_at_step.is_none(), "{} diverged", m.name);
        let max = r.curve.iter().map(|c| c.1).fold(0.0, f64::max);
        assert!(
            mse(&r) < 1e-2,
            "{}: final MSE {} after {steps} steps",
            m.name,
            mse(&r)
        );
        assert!(
            max <= start * 1.0001,
            "{}: RMSE rose to {max} (start {start})",
            m.name
        );
    }
    let local = method(Algorithm::GradientBbo, bbo(LowerLevel::Steps));
    let r = train_triangle(&local, &t(10_000), 0.0, None, &mut |_, _| {});
    assert!(
        r.diverged_at_step.is_some(),
        "gradient BBO with local lower-level steps: {:?}",
        r.curve.last()
    );
}

/// Why TD(0) diverges there: its expected update `E[δ ∂V̂/∂ω]` is `e^{2εω}` times a
/// positive constant for every ω (the spiral only grows along TD's direction), so no finite
/// TD fixed point exists. Catches a transposed kernel or sign error in the spiral.
#[test]
fn triangle_expected_td_direction_has_one_sign() {
    let g = |w: f64| {
        let s = tsitsiklis::spiral(w);
        let d: f64 = tsitsiklis::TRANSITIONS
            .iter()
            .map(|&(i, j)| (tsitsiklis::GAMMA * s.v[j] - s.v[i]) * s.dv[i])
            .sum::<f64>()
            / 6.0;
        d / (2.0 * tsitsiklis::EPSILON * w).exp()
    };
    let g0 = g(0.0);
    assert!(g0 > 0.0);
    for k in 0..200 {
        let w = -50.0 + 0.5 * k as f64;
        assert!((g(w) - g0).abs() < 1e-4 * g0, "ω={w}: {} vs {g0}", g(w));
    }
}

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

/// ∇ψ of gradient BBO's critic loss (negative log posterior, eq. 3.27) by burn autodiff equals
/// central finite differences along random directions, with the prior active.
#[test]
fn bbo_critic_loss_gradient_matches_finite_differences() {
    let device = Device::flex().autodiff();
    device.seed(11);
    let net = ValueNetConfig::new(2).with_hidden(8).init(&device);
    let s = GradientBboSettings {
        gamma: 0.98,
        lower_lr: 1e-2,
        upper_lr: 0.5,
        prior_weight: 0.3,
        lower_steps: 3,
        lower_level: LowerLevel::Steps,
    };
    let mut bbo = GradientBbo::new(net, s);
    let mut rng = StdRng::seed_from_u64(2);
    let data = policy_eval::PuddleWorld::default().dataset(256, &mut rng);
    // move ψ away from φ0 (and ω away from its start) so every term of the loss is active
    for _ in 0..5 {
        bbo.update(&mut || Batch::sample(&data, 64, &mut rng, &device));
    }
    let b = Batch::sample(&data, 64, &mut rng, &device);
    let psi = bbo.operator().theta();
    let grad = bbo
        .operator()
        .grads(bbo.loss_at(&psi, &b).backward())
        .to_vec();
    let psi = psi.detach();
    for k in 0..3 {
        device.seed(100 + k);
        let dir = ValueNetConfig::new(2)
            .with_hidden(8)
            .init(&device)
            .theta()
            .detach();
        let dv = dir.to_vec();
        let analytic: f64 = grad
            .iter()
            .zip(&dv)
            .map(|(g, d)| (*g as f64) * (*d as f64))
            .sum();
        let h = 1e-2;
        let l = |k: f64| bbo.loss_at(&psi.axpy(k * h, &dir), &b).into_scalar::<f32>() as f64;
        let fd = (l(1.0) - l(-1.0)) / (2.0 * h);
        assert!(
            (fd - analytic).abs() < 2e-2 * (1.0 + analytic.abs()),
            "direction {k}: finite differences {fd} vs autodiff {analytic}"
        );
    }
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
    let cfg = common::root().join("runs/bbo/mountaincar.toml");
    // `--set` cannot address one entry of the `[[methods]]` array: shorten through a copy
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("lower_steps = 10", "lower_steps = 2");
    let cfg = dir.path().join("mc.toml");
    std::fs::write(&cfg, text).unwrap();
    let sets = TINY_MOUNTAINCAR;
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    for out in [&a, &b] {
        let o = bbo_eval(&cfg, out, sets);
        assert_eq!(o.status.code(), Some(0), "{}", common::text(&o));
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("summary.json")).unwrap()).unwrap();
    let methods = summary["methods"].as_object().unwrap();
    assert_eq!(methods.len(), 6);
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
    assert!(a.join("plots/rmse.png").is_file());
    let header = std::fs::read_to_string(a.join("metrics.csv"))
        .unwrap()
        .lines()
        .next()
        .unwrap()
        .to_string();
    assert!(
        header.contains("rmse/gradient_bbo_w_prior/seed_1") && header.contains("rmse/td_0/mean"),
        "{header}"
    );
    assert_eq!(
        common::metrics_without_wall_time(&a),
        common::metrics_without_wall_time(&b),
        "same seed, same numbers"
    );
}

/// The triangle through the binary (with a tighter divergence bound, so TD(0) crosses it in
/// 40k steps): TD(0) and local-step BBO are reported as diverged with their steps, the other
/// methods still run to the end, and the exit status is 0.
#[test]
fn bbo_eval_reports_td0_divergence_without_stopping() {
    let dir = tempfile::tempdir().unwrap();
    let o = bbo_eval(
        &common::root().join("runs/bbo/tsitsiklis.toml"),
        &dir.path().join("t"),
        &["steps=40000", "divergence_factor=2"],
    );
    let t = common::text(&o);
    assert_eq!(o.status.code(), Some(0), "{t}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("t/summary.json")).unwrap())
            .unwrap();
    let td = &summary["methods"]["TD(0)"];
    assert_eq!(td["diverged"], true, "{td}");
    assert!(td["diverged_at_step"].as_u64().unwrap() > 0);
    assert_eq!(
        summary["methods"]["gradient BBO (local steps)"]["diverged"],
        true
    );
    for name in ["TDC", "GTD2", "gradient BBO"] {
        let m = &summary["methods"][name];
        assert_eq!(m["diverged"], false, "{name}: {m}");
        assert!(m["final_rmse_mean"].as_f64().unwrap() < 1e-1, "{name}: {m}");
    }
    assert!(t.contains("TD(0)") && t.contains("diverged at step"), "{t}");
}

/// Bad method keys: exit 2 with the file, the key and the expected form.
#[test]
fn bbo_eval_config_errors_name_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = common::root().join("runs/bbo/tsitsiklis.toml");
    let text = std::fs::read_to_string(&cfg).unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        text.replacen("lr = 2e-3", "lr = 2e-3\nfast_lr = 1.0", 1),
    )
    .unwrap();
    let o = bbo_eval(&bad, &dir.path().join("o"), &[]);
    let t = common::text(&o);
    assert_eq!(o.status.code(), Some(2), "{t}");
    assert!(
        t.contains("bad.toml") && t.contains("methods[2].fast_lr") && t.contains("td0"),
        "{t}"
    );
    std::fs::write(&bad, text.replacen("lr = 2e-3", "", 1)).unwrap();
    let t = common::text(&bbo_eval(&bad, &dir.path().join("o2"), &[]));
    assert!(
        t.contains("methods[2].lr") && t.contains("(missing)"),
        "{t}"
    );
    let o = bbo_eval(&cfg, &dir.path().join("o3"), &["task.grid=25"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        common::text(&o).contains("task.grid"),
        "{}",
        common::text(&o)
    );
    let o = bbo_eval(&cfg, &dir.path().join("o4"), &["steps=0"]);
    assert_eq!(o.status.code(), Some(2));
    let o = bbo_eval(&cfg, &dir.path().join("o5"), &["methods=3"]);
    assert_eq!(o.status.code(), Some(2), "{}", common::text(&o));
    assert!(!common::text(&o).contains("panicked"));
    // the exact lower level exists only for the scalar triangle, and drops the step keys
    let puddle = std::fs::read_to_string(common::root().join("runs/bbo/puddle.toml")).unwrap();
    std::fs::write(
        &bad,
        puddle.replacen(
            "algorithm = \"gradient_bbo\"",
            "algorithm = \"gradient_bbo\"\nlower_level = \"exact_map\"",
            1,
        ),
    )
    .unwrap();
    let o = bbo_eval(&bad, &dir.path().join("o6"), &[]);
    let t = common::text(&o);
    assert_eq!(o.status.code(), Some(2), "{t}");
    assert!(
        t.contains("methods[0].lower_lr")
            && t.contains("exact_map")
            && t.contains("uses only upper_lr, prior_weight"),
        "{t}"
    );
    let text = std::fs::read_to_string(&bad)
        .unwrap()
        .replacen("lower_lr = 1e-2\n", "", 1)
        .replacen("lower_steps = 10\n", "", 1);
    std::fs::write(&bad, text).unwrap();
    let o = bbo_eval(&bad, &dir.path().join("o7"), &[]);
    let t = common::text(&o);
    assert_eq!(o.status.code(), Some(2), "{t}");
    assert!(
        t.contains("methods[0].lower_level") && t.contains("triangle"),
        "{t}"
    );
}

/// The triangle's exact lower level finds the global minimiser of the operator loss: no
/// point of a 100x finer scan over ±300 around ω (with and without the prior) does better.
#[test]
fn triangle_exact_map_is_the_global_minimiser() {
    use embodied::bbo::gradient_bbo::{triangle_loss, triangle_map};
    for (omega, prior) in [(0.0, 0.0), (-37.3, 0.0), (12.0, 1.0), (-250.0, 1e-3)] {
        let s = GradientBboSettings {
            gamma: 0.9,
            lower_lr: 0.0,
            upper_lr: 0.1,
            prior_weight: prior,
            lower_steps: 1,
            lower_level: LowerLevel::ExactMap,
        };
        let psi = triangle_map(omega, 0.0, &s);
        let got = triangle_loss(psi, omega, 0.0, &s);
        let scan = (0..=60_000)
            .map(|k| omega - 300.0 + 0.01 * k as f64)
            .map(|p| triangle_loss(p, omega, 0.0, &s))
            .fold(f64::INFINITY, f64::min);
        assert!(
            got <= scan * (1.0 + 1e-9),
            "ω={omega}, prior {prior}: ψ*={psi} has loss {got}, the scan {scan}"
        );
        assert!(
            got < triangle_loss(omega, omega, 0.0, &s),
            "ω={omega}: ψ = ω is not the MAP here"
        );
    }
}
