//! Bad configs and CLI values: a clear message naming file, key and expected form, exit code 2,
//! and never a panic.
mod common;
use common::{run, text};

fn demo_with_config(body: &str, extra: &[&str]) -> (i32, String) {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("bad.toml");
    let base = std::fs::read_to_string(common::root().join("runs/demo/default.toml")).unwrap();
    std::fs::write(&cfg, format!("{base}\n{body}")).unwrap();
    let out = dir.path().join("out");
    let mut args = vec![cfg.to_str().unwrap(), "--out", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    let o = run(env!("CARGO_BIN_EXE_demo"), &args);
    let t = text(&o);
    assert!(!t.contains("panicked"), "must not panic:\n{t}");
    (o.status.code().unwrap_or(-1), t)
}

#[test]
fn unknown_key_names_file_and_key() {
    let (code, t) = demo_with_config("[extra]\nlearning_rate = 3\n", &[]);
    assert_eq!(code, 2, "{t}");
    common::says(&t, &["bad.toml", "unknown field `extra`"]);
    let (code, t) = demo_with_config("", &["--set", "model.lr_typo=1"]);
    assert_eq!(code, 2, "{t}");
    common::says(&t, &["model", "unknown field `lr_typo`"]);
}

#[test]
fn wrong_type_names_key_and_expected_type() {
    let (code, t) = demo_with_config("", &["--set", "model.steps=\"many\""]);
    assert_eq!(code, 2, "{t}");
    common::says(&t, &["bad.toml", "model.steps", "expected u64"]);
    let (code, t) = demo_with_config("", &["--set", "device=gpu"]);
    assert_eq!(code, 2, "{t}");
    common::says(&t, &["device", "flex", "ndarray"]);
}

#[test]
fn out_of_range_value_names_key_and_range() {
    let (code, t) = demo_with_config("", &["--set", "model.lr=5"]);
    assert_eq!(code, 2, "{t}");
    common::says(&t, &["model.lr", "[0.00000001, 1]"]);
    let (code, t) = demo_with_config("", &["--set", "model.batch_size=0"]);
    assert_eq!(code, 2, "{t}");
    assert!(t.contains("model.batch_size"), "{t}");
}

#[test]
fn malformed_toml_and_missing_file_and_bad_cli_values() {
    let (code, t) = demo_with_config("[model\n", &[]);
    assert_eq!(code, 2, "{t}");
    common::says(&t, &["not valid TOML", "bad.toml"]);
    let o = run(env!("CARGO_BIN_EXE_demo"), &["runs/demo/nope.toml"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("runs/demo/nope.toml") && text(&o).contains("cannot be read"));
    let o = run(env!("CARGO_BIN_EXE_demo"), &["--device", "tpu"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("invalid value 'tpu'"), "{}", text(&o));
    let (code, t) = demo_with_config("", &["--set", "novalue"]);
    assert_eq!(code, 2, "{t}");
    assert!(t.contains("KEY=VALUE"), "{t}");
}

/// A `--site-map` file is checked like the config's own `site_map`: an empty map and a
/// one-marker map (MPJPE-l has nothing to measure against the root) are bad input, exit 2,
/// whichever way they arrive; a file that is not `marker = "site"` lines names the file.
#[test]
fn track_site_maps_are_validated_however_they_arrive() {
    let dir = tempfile::tempdir().unwrap();
    let track = |args: &[&str]| {
        let out = dir.path().join(format!("out{}", args.len()));
        let mut all = vec!["--out", out.to_str().unwrap()];
        all.extend_from_slice(args);
        let o = run(env!("CARGO_BIN_EXE_track"), &all);
        let t = text(&o);
        assert!(!t.contains("panicked"), "must not panic:\n{t}");
        (o.status.code().unwrap_or(-1), t)
    };
    for (name, body) in [
        ("empty.toml", ""),
        ("one.toml", "pelvis = \"tracking[pelvis]\"\n"),
    ] {
        let map = dir.path().join(name);
        std::fs::write(&map, body).unwrap();
        let (code, t) = track(&["--site-map", map.to_str().unwrap()]);
        assert_eq!(code, 2, "{name}: {t}");
        assert!(
            t.contains("site_map") && t.contains("at least two"),
            "{name}: {t}"
        );
        let (code, t) = track(&["--set", &format!("site_map={{ {} }}", body.trim())]);
        assert_eq!(code, 2, "{name} via --set: {t}");
        assert!(
            t.contains("site_map") && t.contains("at least two"),
            "{name}: {t}"
        );
    }
    let map = dir.path().join("bad.toml");
    std::fs::write(&map, "pelvis = 3\nhead = \"tracking[head]\"\n").unwrap();
    let (code, t) = track(&["--site-map", map.to_str().unwrap()]);
    assert_eq!(code, 2, "{t}");
    common::says(&t, &["bad.toml", "pelvis", "site name"]);
    let (code, t) = track(&["--seconds=-1"]);
    assert_eq!(code, 2, "{t}");
    common::says(&t, &["seconds", ">= 0"]);
}
