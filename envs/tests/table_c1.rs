//! SimpleHumanoid against thesis table C.1 (`../shared/thesis/table_c1_simplehumanoid.csv`,
//! or `$EMBODIED_THESIS_DIR`): every hinge's stiffness, damping and range, and every
//! actuator's position servo (section C.3: target `qmin + slope·(u − umin)` over the control
//! range, so gain `kp·slope`, bias `[kp·(qmin − slope·umin), −kp]`) and force range. Skips with a
//! message when the table is absent.
mod common;
use std::path::PathBuf;

use envs::{assets, Sim};
use mujoco_rs::prelude::*;

struct Row {
    key: String,
    sides: bool,
    stiffness: f64,
    damping: f64,
    qmin: f64,
    qmax: f64,
    kp: f64,
    fmin: f64,
    fmax: f64,
}

fn table() -> Option<Vec<Row>> {
    let dir = std::env::var_os("EMBODIED_THESIS_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/thesis"));
    let path = dir.join("table_c1_simplehumanoid.csv");
    let Ok(text) = std::fs::read_to_string(&path) else {
        eprintln!(
            "SKIPPED: no table C.1 at {} (set EMBODIED_THESIS_DIR to the thesis folder)",
            path.display()
        );
        return None;
    };
    let mut rows = Vec::new();
    for line in text.lines().filter(|l| !l.starts_with('#')).skip(1) {
        // the sides column is quoted ("L,R"): split it off first
        let (sides, line) = if line.contains("\"L,R\"") {
            (true, line.replace("\"L,R\"", "LR"))
        } else {
            (false, line.to_string())
        };
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), 13, "table C.1 row {line}");
        let num = |i: usize| {
            f[i].parse::<f64>()
                .unwrap_or_else(|_| panic!("{line}: {}", f[i]))
        };
        let key = if f[2] == "-" {
            f[0].to_string()
        } else {
            format!("{}_{}", f[0], f[2])
        };
        rows.push(Row {
            key,
            sides,
            stiffness: num(4),
            damping: num(5),
            qmin: num(8).to_radians(),
            qmax: num(9).to_radians(),
            kp: num(10),
            fmin: num(11),
            fmax: num(12),
        });
    }
    Some(rows)
}

#[test]
fn simple_humanoid_matches_table_c1() {
    let Some(rows) = table() else { return };
    let sim = Sim::from_xml(assets::path("simple_humanoid.xml")).unwrap();
    let m = sim.model();
    let mut hinges = 0;
    for r in &rows {
        let names: Vec<String> = if r.sides {
            vec![format!("right_{}", r.key), format!("left_{}", r.key)]
        } else {
            vec![r.key.clone()]
        };
        for name in names {
            let j = sim
                .id(MjtObjBase::mjOBJ_JOINT, &name)
                .unwrap_or_else(|e| panic!("joint {name}: {e}"));
            let dof = m.jnt_dofadr()[j] as usize;
            let close = |a: f64, b: f64| common::close(a, b, 1e-6);
            assert!(close(m.jnt_stiffness()[j], r.stiffness), "{name} stiffness");
            assert!(close(m.dof_damping()[dof], r.damping), "{name} damping");
            // the degrees column is rounded to whole degrees
            let [lo, hi] = m.jnt_range()[j];
            assert!(
                (lo - r.qmin).abs() < 0.01 && (hi - r.qmax).abs() < 0.01,
                "{name} range"
            );
            let a = sim
                .id(MjtObjBase::mjOBJ_ACTUATOR, &name)
                .unwrap_or_else(|e| panic!("actuator {name}: {e}"));
            assert_eq!(
                m.actuator_trnid()[a][0] as usize,
                j,
                "{name} drives its joint"
            );
            common::assert_servo(m, &name, a, [lo, hi], r.kp, [r.fmin, r.fmax], 1e-6);
            hinges += 1;
        }
    }
    assert_eq!(hinges, 21, "table C.1 covers SimpleHumanoid's 21 hinges");
}
