//! Motion imitation end to end: the shared CMU clips load, IK reproduces the first frame, and
//! a short MPC run tracks the walk. The clips are found through `$EMBODIED_MOTIONS` (default
//! `../shared/motions/cmu`); tests that need them skip with a message when they are absent.
mod common;
use std::path::{Path, PathBuf};

use common::{motions, run, text};
use embodied::experiments::track::{self, TrackConfig};
use embodied::run::Experiment;
use envs::motion::{clips_in, Motion};

/// The shared walk clip (CMU 137_40).
const WALK: &str = "CMU-CMU-137-137_40_poses.xml";

/// The walk clip and a scratch folder, or `None` (and a SKIPPED line) without the clips.
fn walk_and_scratch() -> Option<(PathBuf, tempfile::TempDir)> {
    Some((motions()?.join(WALK), tempfile::tempdir().unwrap()))
}

fn config() -> TrackConfig {
    embodied::config::load(&common::root().join(TrackConfig::DEFAULT_CONFIG), &[])
        .unwrap()
        .config
}

/// `track --motion MOTION --seconds S --out OUT EXTRA...`, which must succeed.
fn track_walk(motion: &Path, seconds: &str, out: &Path, extra: &[&str]) {
    let (motion, out) = (motion.to_str().unwrap(), out.to_str().unwrap());
    let mut args = vec!["--motion", motion, "--seconds", seconds, "--out", out];
    args.extend_from_slice(extra);
    common::run_ok(env!("CARGO_BIN_EXE_track"), &args);
}

#[test]
fn every_shared_clip_loads_with_its_frame_count() {
    let Some(dir) = motions() else { return };
    let expected = [
        ("jump", 121),
        ("spin_kick", 115),
        ("cartwheel1", 78),
        ("crouch_flip", 145),
        ("monkey_flip", 260),
        ("run", 39),
        ("walk", 510),
    ];
    let clips = clips_in(&dir).unwrap();
    assert_eq!(clips.len(), 7);
    for c in clips {
        let m = Motion::load(&c).unwrap();
        let (_, n) = expected
            .iter()
            .find(|(name, _)| *name == m.name)
            .unwrap_or_else(|| panic!("unexpected clip {}", m.name));
        assert_eq!(m.len(), *n, "{}", m.name);
        assert_eq!(m.qpos0.as_ref().map(Vec::len), Some(28));
        assert_eq!(m.qvel0.as_ref().map(Vec::len), Some(27));
    }
}

#[test]
fn ik_reproduces_the_first_frame_of_walk() {
    let Some(dir) = motions() else { return };
    let mut cfg = config();
    cfg.model = common::root().join(&cfg.model);
    let ep = track::episode(&cfg, &dir.join(WALK)).unwrap();
    let (mean, max) = ep.ik_error;
    eprintln!("walk frame 0 IK: mean {mean:.4} m, max {max:.4} m");
    assert!(mean < 0.02, "mean site error {mean} m >= 2 cm");
    assert!(max < 0.08, "max site error {max} m");
}

/// `floor_align = "model"` lifts walk (whose first frame puts the SimpleHumanoid's feet
/// centimetres into the floor) until the lowest geom touches z = 0, moving the task's clip by
/// the same amount and leaving the IK errors as they were; run starts in flight and is left
/// as recorded.
#[test]
fn floor_align_lifts_a_clip_out_of_the_floor_and_leaves_one_in_flight() {
    let Some(dir) = motions() else { return };
    let mut cfg = config();
    cfg.model = common::root().join(&cfg.model);
    let start = |cfg: &TrackConfig, clip: &str| {
        let mut ep = track::episode(cfg, &dir.join(clip)).unwrap();
        ep.sim.kinematics();
        let lowest = ep.sim.lowest_point().unwrap();
        let pelvis_z = ep.task.motion().frames[0][0][2];
        (ep, lowest, pelvis_z)
    };
    cfg.floor_align = track::FloorAlign::None;
    let (raw, raw_lowest, raw_pelvis) = start(&cfg, WALK);
    cfg.floor_align = track::FloorAlign::Model;
    let (lifted, lowest, pelvis) = start(&cfg, WALK);
    eprintln!(
        "walk: lowest geom {raw_lowest:+.4} → {lowest:+.4} m, lifted {:.4} m",
        lifted.floor.0
    );
    assert!(
        raw_lowest < -0.01,
        "walk's raw first frame is in the floor: {raw_lowest}"
    );
    assert!(lowest.abs() < 1e-9, "lowest geom after the lift: {lowest}");
    assert!((lifted.floor.0 + raw_lowest).abs() < 1e-9);
    assert!(
        (pelvis - raw_pelvis - lifted.floor.0).abs() < 1e-12,
        "the task's clip moved"
    );
    assert!((lifted.ik_error.0 - raw.ik_error.0).abs() < 1e-9);
    assert!((lifted.ik_error.1 - raw.ik_error.1).abs() < 1e-9);
    let (run, run_lowest, _) = start(&cfg, "CMU-CMU-108-108_13_poses.xml");
    assert!(
        run_lowest > 0.01 && run.floor.0 == 0.0,
        "run starts in flight: {run_lowest}"
    );
}

#[test]
fn ilqg_tracks_the_start_of_walk_and_sampling_runs() {
    let Some((walk, tmp)) = walk_and_scratch() else {
        return;
    };
    let out = tmp.path().join("ilqg");
    track_walk(&walk, "0.4", &out, &[]);
    let s = common::summary(&out);
    let walk_s = &s["clips"]["walk"];
    assert_eq!(walk_s["planner"], "ilqg");
    assert!(walk_s["mpjpe_g"].as_f64().unwrap() < 0.08, "{walk_s}");
    assert_eq!(walk_s["success_max_0_5"], true);
    common::has_files(
        &out,
        &[
            "metrics.csv",
            "recording.rrd",
            "results.csv",
            "per_clip_errors.csv",
            "success_vs_tau.csv",
            "plots/success_vs_tau.png",
        ],
    );
    common::assert_views_have_data(&out, Some("track"));
    let out = tmp.path().join("sampling");
    track_walk(
        Path::new("walk"),
        "0.2",
        &out,
        &["runs/track/sampling.toml"],
    );
    let s = common::summary(&out);
    let w = &s["clips"]["walk"];
    assert_eq!(w["planner"], "sampling");
    // the sampling planner tracks: every step of 0.2 s simulated, stably, near the clip
    assert!(w["unstable_at_step"].is_null() && w["frames"] == 11, "{w}");
    assert!(w["mpjpe_g"].as_f64().unwrap() < 0.15, "{w}");
}

/// Run and jump, their first second with the default iLQG: no site ever 0.5 m off, and
/// MPJPE-g under 5 cm (measured 0.032 and 0.029 m in a release build).
#[test]
fn ilqg_tracks_the_first_second_of_run_and_jump() {
    let Some(dir) = motions() else { return };
    let tmp = tempfile::tempdir().unwrap();
    for (clip, file) in [
        ("run", "CMU-CMU-108-108_13_poses.xml"),
        ("jump", "CMU-CMU-02-02_04_poses.xml"),
    ] {
        let out = tmp.path().join(clip);
        track_walk(&dir.join(file), "1", &out, &[]);
        let s = common::summary(&out);
        let c = &s["clips"][clip];
        assert_eq!(c["success_max_0_5"], true, "{c}");
        assert!(c["mpjpe_g"].as_f64().unwrap() < 0.05, "{c}");
    }
}

/// The plan does not depend on how many workers share the rollouts and derivatives: every
/// solve starts from a warm start fixed by the plan itself, not by what a worker ran last.
#[test]
fn tracking_is_identical_on_one_and_two_workers() {
    let Some((walk, tmp)) = walk_and_scratch() else {
        return;
    };
    let mpjpe = |w: &str| {
        let out = tmp.path().join(format!("w{w}"));
        track_walk(
            &walk,
            "0.3",
            &out,
            &["--set", &format!("planner.workers={w}")],
        );
        common::summary(&out)["clips"]["walk"]["mpjpe_g"]
            .as_f64()
            .unwrap()
    };
    assert_eq!(mpjpe("1"), mpjpe("2"));
}

#[test]
fn bad_motion_inputs_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let bad = tmp.path().join("bad.xml");
    std::fs::write(&bad, "<mujoco><keyframe><key name=\"x_1\" mpos=\"1 2 3\"/><key name=\"x_2\" mpos=\"1 2 3\"/></keyframe></mujoco>")
        .unwrap();
    let (code, t) = track_fails(&["--motion", bad.to_str().unwrap()], &tmp.path().join("o"));
    assert_eq!(code, 2, "{t}");
    common::says(&t, &["bad.xml", "expected 48"]);
    let (code, t) = track_fails(&["--motion", "no_such_clip"], &tmp.path().join("p"));
    assert!(code != 0 && t.contains("no_such_clip"), "{t}");
}

/// `track ARGS --out OUT`, which must fail without a panic: its exit code and output.
fn track_fails(args: &[&str], out: &Path) -> (i32, String) {
    let mut all = args.to_vec();
    all.extend(["--out", out.to_str().unwrap()]);
    let o = run(env!("CARGO_BIN_EXE_track"), &all);
    let t = text(&o);
    assert!(!o.status.success() && !t.contains("panicked"), "{t}");
    (o.status.code().unwrap_or(-1), t)
}

#[test]
fn async_mode_and_a_custom_site_map_run() {
    let Some((walk, tmp)) = walk_and_scratch() else {
        return;
    };
    // the same humanoid given as "another model" with a 5-marker site map
    let map = tmp.path().join("map.toml");
    std::fs::write(&map, "pelvis = \"tracking[pelvis]\"\nhead = \"tracking[head]\"\nlhand = \"tracking[lhand]\"\nrhand = \"tracking[rhand]\"\nltoe = \"tracking[ltoe]\"\n").unwrap();
    let model = common::root().join("envs/assets/simple_humanoid.xml");
    let out = tmp.path().join("async");
    let o = run(
        env!("CARGO_BIN_EXE_track"),
        &[
            "--motion",
            walk.to_str().unwrap(),
            "--seconds",
            "0.3",
            "--model",
            model.to_str().unwrap(),
            "--site-map",
            map.to_str().unwrap(),
            "--set",
            "mode=\"async\"",
            "--set",
            "slowdown=3.0",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    common::assert_views_have_data(&out, None);
    let s = common::summary(&out);
    assert_eq!(s["mode"], "async");
    assert_eq!(s["config"]["site_map"].as_object().unwrap().len(), 5);
    let w = &s["clips"]["walk"];
    assert!(w["frames"].as_u64().unwrap() >= 17, "{w}");
    assert!(w["mpjpe_g"].as_f64().unwrap() < 0.15, "{w}");
    // a site map naming a site the model lacks is a clear error
    std::fs::write(
        &map,
        "pelvis = \"no_such_site\"\nhead = \"tracking[head]\"\n",
    )
    .unwrap();
    let (walk, model, map) = (
        walk.to_str().unwrap(),
        model.to_str().unwrap(),
        map.to_str().unwrap(),
    );
    let args = ["--motion", walk, "--model", model, "--site-map", map];
    let (code, t) = track_fails(&args, &tmp.path().join("x"));
    assert_eq!(code, 2, "{t}");
    common::says(&t, &["no site named 'no_such_site'"]);
}

/// `plan_every = 3`: the planner iterates at every third control step only (the rows of
/// `metrics.csv` with a planner time), the agent follows its policy in between and still
/// tracks the walk.
#[test]
fn plan_every_plans_at_every_nth_step_and_still_tracks() {
    let Some((walk, tmp)) = walk_and_scratch() else {
        return;
    };
    let out = tmp.path().join("pe3");
    track_walk(&walk, "0.3", &out, &["--set", "plan_every=3"]);
    let text = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = header
        .iter()
        .position(|&h| h == "charts/planner_iteration_s")
        .expect("a planner time column");
    let planned: Vec<usize> = text
        .lines()
        .skip(1)
        .enumerate()
        .filter(|(_, l)| !l.split(',').nth(col).unwrap_or("").is_empty())
        .map(|(i, _)| i)
        .collect();
    let rows = text.lines().count() - 1;
    assert!(rows >= 12, "{rows} steps");
    assert_eq!(
        planned,
        (0..rows).step_by(3).collect::<Vec<_>>(),
        "planned rows"
    );
    let walk = &common::summary(&out)["clips"]["walk"];
    let mpjpe = walk["mpjpe_g"].as_f64().unwrap();
    assert!(mpjpe < 0.08, "MPJPE-g {mpjpe}");
    assert_eq!(walk["success_max_0_5"], true);
}

#[test]
fn sync_mode_is_deterministic() {
    let Some((walk, tmp)) = walk_and_scratch() else {
        return;
    };
    let errors = |name: &str| -> Vec<String> {
        let out = tmp.path().join(name);
        track_walk(&walk, "0.2", &out, &[]);
        // the step, the site errors and the costs (not the wall-time or timing columns)
        let text = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
        let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
        let keep: Vec<usize> = (0..header.len())
            .filter(|&i| {
                let h = header[i];
                h == "step" || h.starts_with("eval/") || h.starts_with("cost/")
            })
            .collect();
        assert!(keep.len() > 5, "{header:?}");
        text.lines()
            .map(|l| {
                let c: Vec<&str> = l.split(',').collect();
                keep.iter().map(|&i| c[i]).collect::<Vec<_>>().join(",")
            })
            .collect()
    };
    let (a, b) = (errors("a"), errors("b"));
    assert!(a.len() > 10);
    assert_eq!(a, b);
}

/// `track` with a humanoid whose numbers are bad (found by mutating
/// `simple_humanoid.xml`: a NaN bias made the hold controls' clamp panic, an infinite gain
/// tracked no frame and exited 0) exits 2 naming the actuator and attribute, without a panic;
/// a reversed range is refused too (by MuJoCo's compiler, naming the actuator).
#[test]
fn track_refuses_models_with_bad_numbers() {
    let Some((walk, tmp)) = walk_and_scratch() else {
        return;
    };
    let clean =
        std::fs::read_to_string(common::root().join("envs/assets/simple_humanoid.xml")).unwrap();
    let first = "gainprm=\"141.3716694\" biasprm=\"0 -180 0\"            forcerange=\"-180 180\"";
    assert!(clean.contains(first), "the mutated line is in the model");
    for (i, (mutated, says)) in [
        (
            "gainprm=\"141.3716694\" biasprm=\"NaN -180 0\" forcerange=\"-180 180\"",
            "actuator 'abdomen_z' has biasprm = NaN -180 0",
        ),
        (
            "gainprm=\"inf\" biasprm=\"0 -180 0\" forcerange=\"-180 180\"",
            "actuator 'abdomen_z' has gainprm = inf",
        ),
        (
            "gainprm=\"141.3716694\" biasprm=\"0 -180 0\" forcerange=\"180 -180\"",
            "invalid force range for actuator",
        ),
    ]
    .into_iter()
    .enumerate()
    {
        let model = tmp.path().join(format!("bad{i}.xml"));
        std::fs::write(&model, clean.replacen(first, mutated, 1)).unwrap();
        // the config's own model key: the same humanoid's site map applies
        let set = format!("model={:?}", model.to_str().unwrap());
        let args = [
            "--motion",
            walk.to_str().unwrap(),
            "--seconds",
            "0.1",
            "--set",
            &set,
        ];
        let (code, t) = track_fails(&args, &tmp.path().join(format!("out{i}")));
        assert_eq!(code, 2, "{t}");
        common::says(&t, &[says, &format!("bad{i}.xml")]);
    }
}
