//! `track --interactive` driven as a person drives it: through a pseudo-terminal, with keys
//! sent and the watched config edited while the humanoid walks, then checked in the run's
//! outputs (`metrics.csv`, `changes.csv`, `summary.json`). Needs the shared CMU clips
//! (`$EMBODIED_MOTIONS`, default `../shared/motions/cmu`): skips with a message without them.
mod common;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::motions;
use embodied::run::MetricsTable;
use portable_pty::{native_pty_system, CommandBuilder, PtySize};

/// The complete rows of a CSV without quoted fields that is still being written: header,
/// then rows as strings.
fn rows(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let mut lines = text
        .split_inclusive('\n')
        .filter_map(|l| l.strip_suffix('\n'));
    let header = lines
        .next()
        .map(|h| h.split(',').map(String::from).collect())
        .unwrap_or_default();
    let body = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    (header, body)
}

/// The latest simulated clip time in `metrics.csv` (0 before the first row).
fn clip_time(run: &Path) -> f64 {
    let (h, r) = rows(&run.join("metrics.csv"));
    let Some(i) = h.iter().position(|c| c == "eval/clip_time") else {
        return 0.0;
    };
    r.last().and_then(|row| row[i].parse().ok()).unwrap_or(0.0)
}

/// The program under test in its pseudo-terminal, with everything it prints collected.
struct Session {
    child: Box<dyn portable_pty::Child + Send + Sync>,
    keys: Box<dyn Write + Send>,
    screen: Arc<Mutex<String>>,
    run: PathBuf,
}

impl Session {
    fn key(&mut self, bytes: &[u8]) {
        self.keys.write_all(bytes).unwrap();
        self.keys.flush().unwrap();
    }

    /// Waits until the clip has advanced to `t` seconds of simulated time.
    fn until(&mut self, t: f64, what: &str) {
        let deadline = Instant::now() + Duration::from_secs(120);
        while clip_time(&self.run) < t {
            if let Ok(Some(status)) = self.child.try_wait() {
                panic!(
                    "track exited ({status:?}) before {what}:\n{}",
                    self.screen.lock().unwrap()
                );
            }
            assert!(
                Instant::now() < deadline,
                "clip time never reached {t} s ({what}):\n{}",
                self.screen.lock().unwrap()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// A push raises the site error and the tracker recovers; a site weight set to 0 in the
/// watched file zeroes that site's cost from the change on; a key that cannot change live is
/// refused and a file that fails validation is ignored; pause stops the timeline; `m` switches
/// to predictive sampling, which goes on tracking; `q` exits 0 with the summary.
#[test]
fn interactive_tracking_takes_keys_and_config_edits_while_it_runs() {
    let Some(dir) = motions() else { return };
    let scratch = tempfile::tempdir().unwrap();
    let root = common::root();
    let (cfg_path, run) = (scratch.path().join("live.toml"), scratch.path().join("run"));
    let base = std::fs::read_to_string(root.join("runs/track/default.toml")).unwrap();
    let model = root.join("envs/assets/simple_humanoid.xml");
    // 8x slower than real time: the unoptimised test build, sharing two cores, then plans
    // about as often per simulated second as the release build does at 3x
    let cfg = base
        .replace(
            "model = \"envs/assets/simple_humanoid.xml\"",
            &format!("model = {:?}", model.display().to_string()),
        )
        .replace("seconds = 3.0", "seconds = 8.0")
        .replace("slowdown = 1.0", "slowdown = 8.0");
    assert!(
        cfg.contains("push_impulse = 15.0"),
        "the README's numbers are for 15 N·s"
    );
    assert_ne!(cfg, base);
    std::fs::write(&cfg_path, &cfg).unwrap();

    let pair = native_pty_system()
        .openpty(PtySize {
            rows: 40,
            cols: 200,
            pixel_width: 0,
            pixel_height: 0,
        })
        .unwrap();
    let mut cmd = CommandBuilder::new(env!("CARGO_BIN_EXE_track"));
    cmd.cwd(&root);
    cmd.env("EMBODIED_MOTIONS", &dir);
    for a in [
        cfg_path.to_str().unwrap(),
        "--interactive",
        "--motion",
        "walk",
        "--out",
        run.to_str().unwrap(),
    ] {
        cmd.arg(a);
    }
    let child = pair.slave.spawn_command(cmd).unwrap();
    drop(pair.slave);
    let screen = Arc::new(Mutex::new(String::new()));
    let mut reader = pair.master.try_clone_reader().unwrap();
    let sink = screen.clone();
    std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        while let Ok(n) = reader.read(&mut buf) {
            if n == 0 {
                break;
            }
            sink.lock()
                .unwrap()
                .push_str(&String::from_utf8_lossy(&buf[..n]));
        }
    });
    let keys = pair.master.take_writer().unwrap();
    let mut s = Session {
        child,
        keys,
        screen,
        run: run.clone(),
    };

    // a sideways push (+y, the up arrow) a second in
    s.until(1.0, "the push");
    s.key(b"\x1b[A");
    s.until(3.2, "recovering from the push");
    // lhand's weight to 0, and a key that cannot change live, in one save
    let edited = cfg.replace(
        "act_dot = 0.0005",
        "act_dot = 0.0005\nsite_weights = { lhand = 0.0 }",
    );
    let edited = edited.replace("ik_damping = 0.03", "ik_damping = 0.05");
    assert_ne!(edited, cfg);
    save(&cfg_path, &edited);
    s.until(3.6, "the weight change");
    // a file that fails validation: reported, the last good values stay
    save(
        &cfg_path,
        &edited.replace("horizon_s = 0.45", "horizon_s = -1.0"),
    );
    s.until(3.9, "the invalid file");
    // pause for 1.5 s of wall time
    s.key(b" ");
    std::thread::sleep(Duration::from_millis(1500));
    s.key(b" ");
    s.until(4.2, "the resume");
    // iLQG to predictive sampling, which then plans the rest
    s.key(b"m");
    s.until(4.6, "planning with sampling");
    s.key(b"q");
    let deadline = Instant::now() + Duration::from_secs(60);
    let status = loop {
        if let Some(st) = s.child.try_wait().unwrap() {
            break st;
        }
        assert!(Instant::now() < deadline, "q did not end the run");
        std::thread::sleep(Duration::from_millis(50));
    };
    let screen = s.screen.lock().unwrap().clone();
    assert!(status.success(), "exit {status:?}:\n{screen}");

    // changes.csv: what happened, at which step
    let mut rdr = csv::Reader::from_path(run.join("changes.csv")).unwrap();
    let h: Vec<String> = rdr.headers().unwrap().iter().map(String::from).collect();
    let changes: Vec<Vec<String>> = rdr
        .records()
        .map(|r| r.unwrap().iter().map(String::from).collect())
        .collect();
    // the columns README "track --interactive" documents
    assert_eq!(
        h.join(","),
        "step,sim_time,wall_time,source,key,old,new,outcome"
    );
    let find = |key: &str, outcome: &str| -> Vec<&Vec<String>> {
        changes
            .iter()
            .filter(|r| r[4] == key && r[7] == outcome)
            .collect()
    };
    let step_of = |r: &Vec<String>| r[0].parse::<u64>().unwrap();
    let push = find("push", "applied");
    assert_eq!(push.len(), 1, "{changes:?}");
    let push_t: f64 = push[0][1].parse().unwrap();
    let weight = find("cost.site_weights.lhand", "applied");
    assert_eq!(weight.len(), 1, "{changes:?}");
    let weight_step = step_of(weight[0]);
    assert_eq!(find("ik_damping", "refused").len(), 1, "{changes:?}");
    assert!(screen.contains("ik_damping: cannot change"), "{screen}");
    assert_eq!(find("(file)", "invalid").len(), 1, "{changes:?}");
    assert!(!changes.iter().any(|r| r[4] == "horizon_s"), "{changes:?}");
    let pauses = find("paused", "applied");
    assert_eq!(pauses.len(), 2, "{changes:?}");
    let pause_step = step_of(pauses[0]);
    assert_eq!(
        step_of(pauses[1]),
        pause_step,
        "steps were taken while paused"
    );

    let switch = find("planner.name", "applied");
    assert_eq!(switch.len(), 1, "{changes:?}");
    assert_eq!(
        (switch[0][5].as_str(), switch[0][6].as_str()),
        ("ilqg", "sampling")
    );
    let switch_step = step_of(switch[0]);

    let m = MetricsTable::read(&run).unwrap();
    assert!(
        m.steps.iter().filter(|&&st| st > switch_step).count() >= 20,
        "the run did not go on after the switch to sampling"
    );
    let col = |name: &str| m.column(name).unwrap_or_else(|| panic!("no column {name}"));
    let (t, err, lhand) = (
        col("eval/clip_time"),
        col("eval/site_error_mean"),
        col("cost/site_lhand"),
    );
    let mean_over = |a: f64, b: f64| {
        let v: Vec<f64> = (0..t.len())
            .filter(|&i| t[i] >= a && t[i] < b)
            .map(|i| err[i])
            .collect();
        assert!(!v.is_empty(), "no rows in [{a}, {b})");
        v.iter().sum::<f64>() / v.len() as f64
    };
    let peak_over = |a: f64, b: f64| -> f64 {
        (0..t.len())
            .filter(|&i| t[i] >= a && t[i] < b)
            .map(|i| err[i])
            .fold(0.0, f64::max)
    };
    // the push (+y): the pelvis moves off its reference toward +y and the site error rises
    // within 0.7 s; within 2 s the error is back near its level before (the async planner is
    // not deterministic, so the test asks for a return, not a curve), and the humanoid has
    // not fallen (a fall leaves errors of 0.5 m and more)
    let oy = col("eval/root_offset_y");
    let window = |a: f64, b: f64| (0..t.len()).filter(move |&i| t[i] >= a && t[i] < b);
    let y0 = window(push_t - 0.5, push_t).map(|i| oy[i]).sum::<f64>()
        / window(push_t - 0.5, push_t).count() as f64;
    let dy = window(push_t, push_t + 0.7)
        .map(|i| oy[i] - y0)
        .fold(f64::MIN, f64::max);
    let before = mean_over(push_t - 0.5, push_t);
    let (peak, peak_t) = window(push_t, push_t + 0.7)
        .map(|i| (err[i], t[i]))
        .fold((0.0, push_t), |a, b| if b.0 > a.0 { b } else { a });
    let near = (1.5 * before).max(before + 0.02);
    let back = window(peak_t, push_t + 2.0).find(|&i| t[i] > peak_t && err[i] < near);
    let late = peak_over(push_t + 1.5, push_t + 2.0);
    let course: Vec<String> = window(push_t - 0.2, push_t + 2.0)
        .filter(|i| i % 6 == 0)
        .map(|i| format!("{:.1}:{:.3}/{:+.3}", t[i] - push_t, err[i], oy[i] - y0))
        .collect();
    eprintln!(
        "push at {push_t:.3} s: pelvis +{dy:.3} m in y; site error {before:.3} m before, peak {peak:.3} m at +{:.2} s, back under {near:.3} m at {}, worst in [1.5, 2] s {late:.3} m; course (error/Δy) {}",
        peak_t - push_t,
        back.map(|i| format!("+{:.2} s", t[i] - push_t)).unwrap_or("never".into()),
        course.join(" ")
    );
    assert!(
        dy > 0.03 && peak > 1.5 * before,
        "the push did not move the humanoid: pelvis +{dy:.3} m in y; site error {before:.3} m before, peak {peak:.3} m"
    );
    assert!(
        back.is_some() && late < 0.3,
        "no recovery within 2 s: before {before:.3} m, peak {peak:.3} m, never back under {near:.3} m, or still {late:.3} m in [1.5, 2] s"
    );
    // the weight: lhand's cost term is 0 from the change on, and was not before
    for (i, &st) in m.steps.iter().enumerate() {
        if st > weight_step {
            assert_eq!(
                lhand[i], 0.0,
                "row {st}: lhand cost after its weight went to 0"
            );
        } else if st > weight_step.saturating_sub(30) {
            assert!(lhand[i] > 0.0, "row {st}: lhand cost 0 before the change");
        }
    }
    // the pause: no rows while paused, so the wall clock jumps by the pause between two rows
    let i = m.steps.iter().position(|&st| st == pause_step).unwrap();
    let gap = m.wall_time[i + 1] - m.wall_time[i];
    assert!(gap >= 1.3, "wall gap across the pause {gap:.3} s");
    // q: the summary of the clip tracked
    let summary = common::summary(&run);
    common::assert_views_have_data(&run, None);
    assert_eq!(summary["mode"], "async");
    assert_eq!(summary["planner"], "sampling");
    let walk = &summary["clips"]["walk"];
    assert_eq!(walk["frames"].as_u64(), Some(m.steps.len() as u64));
    assert!(walk["mpjpe_g"].as_f64().unwrap() > 0.0);
}

/// Without a terminal there are no keys to read: `--interactive` says so and exits non-zero
/// before it creates a run folder.
#[test]
fn interactive_without_a_terminal_says_it_needs_one() {
    let out = tempfile::tempdir().unwrap();
    let run = out.path().join("run");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_track"))
        .args(["--interactive", "--out", run.to_str().unwrap()])
        .current_dir(common::root())
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap();
    assert!(!o.status.success());
    common::says(&common::text(&o), &["--interactive", "terminal"]);
    assert!(!run.exists(), "a run folder was created");
}

/// Saves `text` as editors do, by writing a temporary file and renaming it over `path`: an
/// in-place write (truncate, then write) can be read half-written by the watcher, which
/// then reports one more invalid file than the test made (seen once on a loaded machine).
fn save(path: &std::path::Path, text: &str) {
    let tmp = path.with_extension("toml.tmp");
    std::fs::write(&tmp, text).unwrap();
    std::fs::rename(&tmp, path).unwrap();
}
