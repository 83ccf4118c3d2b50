//! RP-BBAC and the SAC family: the eq. 3.23 critic gradient on a hand-made batch, learning on
//! a one-step bandit, and the `bbac` binary end to end (summary keys, pictures, resume).
mod common;
use burn::prelude::*;
use common::{metrics_without_wall_time, text};
use embodied::bbac::params::{flat_params, sq_distance};
use embodied::bbac::rpbbac::Rpbbac;
use embodied::bbac::{self, AgentConfig, Algo, Batch, Learner};
use embodied::tensors::{matrix, to_vec};
use rand::{rngs::StdRng, SeedableRng};

fn tiny(hidden: Vec<usize>, ensemble: usize) -> AgentConfig {
    AgentConfig {
        hidden,
        ensemble,
        batch_size: 64,
        ..AgentConfig::table_a6()
    }
}

fn hand_batch(d: &Device) -> Batch {
    Batch {
        obs: matrix(vec![0.1, -0.3, 0.5, 0.2, -0.4, 0.0], 3, 2, d),
        act: matrix(vec![0.5, -0.2, 0.9], 3, 1, d),
        rew: matrix(vec![1.0, 0.0, -0.5], 3, 1, d),
        not_done: matrix(vec![1.0, 1.0, 0.0], 3, 1, d),
        next_obs: matrix(vec![0.2, -0.2, 0.4, 0.3, -0.4, 0.1], 3, 2, d),
    }
}

/// One critic step on a hand-made batch moves every member's ψ as eq. 3.23 says: the loss
/// gradient w.r.t. the output bias of member l is `mean_i(B̂ψ_l(s_i,a_i) − y_l,i) + σ²λ(b_l − b_l^anchor)`,
/// and an SGD step along it equals the eq. 3.23 update written out by hand.
#[test]
fn critic_gradient_is_eq_3_23() {
    let d = Device::flex().autodiff();
    d.seed(4);
    let cfg = AgentConfig {
        prior_scale: 10.0,
        reg_weight: 0.02,
        ..tiny(vec![5], 3)
    };
    let mut agent = Rpbbac::new(&cfg, 2, 1, true, &d);
    let batch = hand_batch(&d);
    // move ψ off its anchor so the prior term is not zero
    let mut warm = StdRng::seed_from_u64(1);
    for _ in 0..5 {
        agent.update(&batch, &mut warm);
    }
    let y = agent.bootstrap_targets(&batch, &mut StdRng::seed_from_u64(2));
    let y_vals = to_vec(y.clone());
    let (loss, q) = agent.critic_loss(&batch, y);
    let q_vals = to_vec(q.inner());
    let grads = loss.backward();
    let last = agent.critic().layers().last().unwrap();
    let gb = to_vec(last.bias.val().grad(&grads).expect("bias gradient"));
    let b_now = to_vec(last.bias.val().inner());
    // anchors are flattened in visiting order: the output bias is the last tensor
    let init_anchor = to_vec(agent.anchor().last().unwrap().clone());
    assert!(
        b_now
            .iter()
            .zip(&init_anchor)
            .any(|(b, a)| (b - a).abs() > 1e-6),
        "ψ moved off its anchor"
    );
    let s2l = cfg.prior_scale.powi(2) * cfg.reg_weight;
    for l in 0..3 {
        let td: f64 = (0..3)
            .map(|i| (q_vals[l * 3 + i] - y_vals[l * 3 + i]) as f64)
            .sum::<f64>()
            / 3.0;
        let want = td + s2l * (b_now[l] - init_anchor[l]) as f64;
        assert!(
            (gb[l] as f64 - want).abs() < 1e-4 * (1.0 + want.abs()),
            "member {l}: gradient {} vs eq. 3.23 {want}",
            gb[l]
        );
        let alpha = 0.1;
        let stepped = b_now[l] as f64 - alpha * gb[l] as f64;
        let by_hand = b_now[l] as f64 - alpha * (td + s2l * (b_now[l] - init_anchor[l]) as f64);
        assert!((stepped - by_hand).abs() < 1e-5);
    }
    // the prior term: zero at the anchor (where every critic starts), positive away from it
    let fresh = Rpbbac::new(&cfg, 2, 1, true, &d);
    assert_eq!(
        sq_distance(fresh.critic(), fresh.anchor()).into_scalar::<f32>(),
        0.0
    );
    assert!(sq_distance(agent.critic(), agent.anchor()).into_scalar::<f32>() > 0.0);
    assert_eq!(flat_params(agent.critic()).len(), agent.anchor().len());
}

/// Every learner learns a one-step bandit with reward −(a − 0.5)²: the greedy action of the
/// test-time policy moves to 0.5 (a sign or wiring error in any critic or actor loss fails this).
#[test]
fn every_learner_solves_a_one_step_bandit() {
    let d = Device::flex().autodiff();
    for algo in [
        Algo::Sac,
        Algo::SacStar,
        Algo::SacIcm,
        Algo::Rpbbac,
        Algo::Bac,
    ] {
        d.seed(7);
        let mut cfg = AgentConfig {
            lr: 3e-3,
            init_alpha: 0.05,
            prior_scale: 1.0,
            reg_weight: 1e-3,
            ..tiny(vec![32, 32], 4)
        };
        // curiosity pays for novel (s, a): keep it small next to the bandit's reward
        cfg.icm.eta = 0.01;
        let mut agent = bbac::build(algo, &cfg, 1, 1, &d);
        let mut rng = StdRng::seed_from_u64(3);
        let mut replay = bbac::ReplayBuffer::new(10_000, 1, 1);
        for i in 0..2000 {
            let a = -1.0 + 2.0 * (i as f32 + 0.5) / 2000.0;
            replay.push(&[0.0], &[a], -((a - 0.5) as f64).powi(2), &[0.0], true);
        }
        for _ in 0..400 {
            let b = replay.sample(64, &mut rng, &d);
            let s = agent.update(&b, &mut rng);
            assert!(s.critic_loss.is_finite(), "{algo:?}: loss {s:?}");
        }
        let a = agent.act_greedy(&[0.0])[0];
        assert!(
            (a - 0.5).abs() < 0.15,
            "{algo:?}: greedy action {a}, want 0.5"
        );
    }
}

fn tiny_run(out: &std::path::Path, algo: &str, extra: &[&str]) -> std::process::Output {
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
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(full.join("summary.json")).unwrap()).unwrap();
    for k in [
        "solved_seeds",
        "n_seeds",
        "final_return_mean",
        "final_return_std",
        "env_steps",
    ] {
        assert!(s.get(k).is_some(), "summary.json lacks `{k}`: {s}");
    }
    assert_eq!(s["n_seeds"], 2);
    assert_eq!(s["env_steps"], 300);
    for f in [
        "learning_curve.png",
        "value_maps_seed0.png",
        "value_maps_seed1.png",
        "recording.rrd",
        "seed0/metrics.csv",
        "seed1/checkpoints/latest",
    ] {
        assert!(full.join(f).exists(), "missing {f}");
    }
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
    assert!(
        t.contains("| rpbbac | ") && t.contains("| sac_icm | "),
        "{t}"
    );
    assert!(full.join("comparison.png").exists());
}

#[test]
fn bad_algo_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let o = tiny_run(&dir.path().join("x"), "ppo", &[]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("algo"), "{}", text(&o));
}
