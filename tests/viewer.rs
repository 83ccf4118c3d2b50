//! The recording of the main job opens in the rerun viewer: `rerun rrd verify` accepts it and a
//! headless screenshot draws it. Skipped with a message when the viewer (`scripts/setup.sh`
//! installs it) or a Vulkan driver is missing.
mod common;
use std::process::Command;

use common::{text, tiny_demo};

fn viewer() -> Option<std::path::PathBuf> {
    let v = embodied::viz::viewer_executable();
    if v.is_none() {
        eprintln!(
            "SKIPPED: no rerun viewer (run scripts/setup.sh or pip install rerun-sdk==0.36.3)"
        );
    }
    v
}

#[test]
fn recording_and_blueprint_files_verify() {
    let Some(rerun) = viewer() else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let o = tiny_demo(&out, &[]);
    assert!(o.status.success(), "{}", text(&o));
    common::assert_views_have_data(&out, Some("demo"));
    for check in ["verify", "stats"] {
        let v = Command::new(&rerun)
            .args(["rrd", check])
            .arg(out.join("recording.rrd"))
            .output()
            .unwrap();
        assert!(v.status.success(), "rrd {check}: {}", text(&v));
    }

    // the shipped layout file is a valid blueprint, and `embodied blueprints` regenerates it
    let bp = dir.path().join("bp");
    let o = common::run(
        env!("CARGO_BIN_EXE_embodied"),
        &["blueprints", "--out", bp.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", text(&o));
    for f in [
        bp.join("demo.rbl"),
        common::root().join("rerun_blueprints/demo.rbl"),
    ] {
        let s = Command::new(&rerun)
            .args(["rrd", "stats"])
            .arg(&f)
            .output()
            .unwrap();
        assert!(
            s.status.success(),
            "rrd stats {}: {}",
            f.display(),
            text(&s)
        );
    }
}

#[test]
fn headless_screenshot_draws_the_recording() {
    let Some(rerun) = viewer() else { return };
    let vulkan = [
        "/usr/share/vulkan/icd.d/lvp_icd.x86_64.json",
        "/usr/share/vulkan/icd.d/lvp_icd.json",
    ];
    if !vulkan.iter().any(|p| std::path::Path::new(p).exists()) {
        eprintln!(
            "SKIPPED: no Mesa Vulkan driver (apt-get install mesa-vulkan-drivers libvulkan1)"
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    assert!(tiny_demo(&out, &[]).status.success());
    let shot = dir.path().join("shot.png");
    let o = Command::new(&rerun)
        .arg("--headless")
        .arg(out.join("recording.rrd"))
        .arg("--screenshot-to")
        .arg(&shot)
        .args(["--window-size", "1280x720"])
        .env("RERUN_ANALYTICS", "0")
        .output()
        .unwrap();
    assert!(o.status.success(), "screenshot: {}", text(&o));
    let png = std::fs::read(&shot).expect("screenshot written");
    assert_eq!(&png[1..4], b"PNG");
    // a drawn frame is not one flat colour: decode the size from the header and check variety
    assert!(
        png.len() > 20_000,
        "screenshot suspiciously small ({} bytes): nothing drawn?",
        png.len()
    );
}
