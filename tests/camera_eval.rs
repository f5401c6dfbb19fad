//! `camera-eval` on the committed off-road scenario through the real binary: the simulator's
//! frames agree with the committed frame file where the runs coincide, every class is
//! measured, the report lines are there, and two runs print the same bytes.

use std::process::Command;

fn run(extra: &[&str]) -> String {
    let dir = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/hil/scenarios/offroad_rocks_trunk_shrub_water"
    );
    let o = Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
        .arg("camera-eval")
        .arg(dir)
        .args(extra)
        .output()
        .expect("binary runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap()
}

#[test]
fn committed_scene_is_measured_per_class_and_deterministically() {
    let out = run(&[]);
    let first = out.lines().next().unwrap();
    // The open-loop frames equal the committed ones until the recorded run brakes.
    let same: Vec<u32> = first
        .split("identical to camera.ugvf: ")
        .nth(1)
        .expect(first)
        .split('/')
        .map(|v| v.trim().parse().unwrap())
        .collect();
    assert!(same[0] >= 1 && same[1] == 24, "{first}");
    for class in ["rock", "trunk", "shrub", "water", "ground"] {
        let line = out
            .lines()
            .find(|l| l.starts_with(&format!("default class {class:<6}")))
            .unwrap_or_else(|| panic!("no row for {class}:\n{out}"));
        let views: u32 = line.split_whitespace().nth(4).unwrap().parse().unwrap();
        assert!(views >= 10, "{line}");
    }
    assert!(out.lines().any(|l| l.starts_with("default water: recall ")));
    assert!(out.lines().any(|l| l.starts_with("fitted water: recall ")));
    assert_eq!(run(&[]), out, "deterministic");
}

#[test]
fn a_jittered_scene_differs_and_a_bad_folder_is_an_error() {
    let a = run(&["--seed", "7", "--jitter", "1"]);
    assert!(a.lines().next().unwrap().contains("seed 7 jitter 1"));
    assert_ne!(a, run(&[]));
    let o = Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
        .args(["camera-eval", "/nonexistent/scenario"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("manifest.toml"));
}
