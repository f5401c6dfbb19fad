//! Paper 001's water rule in the closed loop: in `offroad_water_reach` the pushbroom's beams
//! find no return on the puddle across the track and the camera sees water there, so the
//! water obstacle reaches the brake logic and the vehicle stops short of the puddle; without
//! the camera (`--laser-only`) nothing stands on the track and it drives in. The same on a
//! scene that is not committed (another seed, the objects moved and resized).

use std::path::{Path, PathBuf};

use ugv_perception::tools::replay::{replay, Options, Summary};

/// One replay at a time: each runs the real drivers against emulated devices with start-up
/// time-outs, which a loaded machine running them side by side can miss.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn run(dir: &Path, laser_only: bool) -> (Summary, String) {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut out = Vec::new();
    let opts = Options {
        laser_only,
        ..Options::default()
    };
    let s = replay(dir, &opts, &mut out).unwrap_or_else(|e| panic!("{}: {e:#}", dir.display()));
    (s, String::from_utf8_lossy(&out).into_owned())
}

fn assert_stops_short(dir: &Path) {
    let (s, log) = run(dir, false);
    assert!(s.brake_events >= 1, "{log}");
    assert_eq!(s.final_speed_mps, Some(0.0), "{log}");
    let gap = s.min_gap_m.unwrap();
    assert!(gap > 0.0, "drove into the puddle:\n{log}");
    let (l, log) = run(dir, true);
    assert_eq!(
        l.min_gap_m,
        Some(0.0),
        "laser only reaches the puddle:\n{log}"
    );
    assert_eq!(l.brake_events, 0, "{log}");
}

#[test]
fn the_vehicle_stops_short_of_the_puddle_only_with_the_camera() {
    assert_stops_short(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("hil/scenarios/offroad_water_reach"),
    );
}

#[test]
fn and_on_a_scene_laid_out_differently() {
    let tmp: PathBuf = std::env::temp_dir().join(format!("ugv-water-stop-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let args: Vec<String> = [
        "--out",
        tmp.to_str().unwrap(),
        "--only",
        "offroad_water_reach",
        "--seed",
        "11",
        "--jitter",
        "2",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    ugv_perception::tools::sim::cmd::main(&args).unwrap();
    let dir = tmp.join("offroad_water_reach");
    assert!(std::fs::read_to_string(dir.join("manifest.toml"))
        .unwrap()
        .contains("jitter = 2"));
    assert_stops_short(&dir);
    let _ = std::fs::remove_dir_all(&tmp);
}
