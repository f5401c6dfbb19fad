//! The hardware-in-the-loop replays: every committed scenario under `hil/scenarios/` runs
//! through the real byte paths (pty + LMS2xx driver, loopback TCP + CoLa driver, slcan on a
//! pty through the transmit queue) and must reproduce its golden CAN log frame for frame;
//! the simulated ones must also regenerate their stored channel bytes exactly. Fault
//! scenarios must show the status their manifest names, count their drops, and not panic.

use std::path::{Path, PathBuf};

use ugv_perception::tools::replay::{replay, GoldenState, Options, Summary};
use ugv_perception::tools::scenario::Scenario;
use ugv_perception::tools::sim::session::Session;

fn scenarios() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("hil/scenarios");
    let mut v: Vec<PathBuf> = std::fs::read_dir(&root)
        .expect("hil/scenarios")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("manifest.toml").is_file())
        .collect();
    v.sort();
    v
}

fn run(dir: &Path) -> (Summary, String) {
    let mut out = Vec::new();
    let s = replay(dir, &Options::default(), &mut out)
        .unwrap_or_else(|e| panic!("{}: {e:#}", dir.display()));
    (s, String::from_utf8_lossy(&out).into_owned())
}

#[test]
fn every_committed_scenario_matches_its_golden_log() {
    let all = scenarios();
    let faults = all
        .iter()
        .filter(|p| p.to_string_lossy().contains("fault"))
        .count();
    assert!(faults >= 6, "{faults} fault scenarios");
    assert!(
        all.len() - faults >= 3,
        "{} driving scenarios",
        all.len() - faults
    );
    let mut total_bytes = 0u64;
    for dir in &all {
        for f in std::fs::read_dir(dir).unwrap() {
            total_bytes += f.unwrap().metadata().unwrap().len();
        }
        let (s, log) = run(dir);
        let name = dir.file_name().unwrap().to_string_lossy().into_owned();
        assert_eq!(s.golden, GoldenState::Match, "{name}:\n{log}");
        assert!(
            s.missing_expectations.is_empty(),
            "{name}: {:?}",
            s.missing_expectations
        );
        assert_eq!(s.lost_scans, 0, "{name}: scans lost by a driver");
        assert_ne!(
            s.bytes_identical,
            Some(false),
            "{name}: simulator bytes changed"
        );
        assert!(s.cycles > 0 && s.frames_out > 0, "{name}");
        assert!(s.scans.iter().all(|&n| n > 0), "{name}: {:?}", s.scans);
        let m = Scenario::open(dir).unwrap().manifest;
        if name.contains("fault") {
            assert!(
                !m.expect.is_empty(),
                "{name}: a fault scenario names its status"
            );
            assert!(!m.faults.is_empty(), "{name}");
        }
        // Drops are counted where the fault makes them.
        let e = &s.laser_errors[0];
        match name.as_str() {
            "fault_corrupt_telegrams" | "fault_truncated_telegrams" => {
                assert!(e[0] + e[1] > 0, "{name}: {e:?}")
            }
            "fault_tcp_cut" => assert!(e[3] >= 1, "{name}: {e:?}"),
            "fault_can_tx_full" => assert!(s.tx_dropped > 0, "{name}"),
            _ => {}
        }
        assert!(log.contains("laser0: scans="), "{name}");
    }
    assert!(
        total_bytes < 5_000_000,
        "committed scenarios take {total_bytes} bytes"
    );
}

#[test]
fn two_replays_are_bit_identical() {
    for name in [
        "urban_stop_pedestrian",
        "fault_tcp_cut",
        "recorded_tim781s_tcp",
    ] {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("hil/scenarios")
            .join(name);
        let (a, _) = run(&dir);
        let (b, _) = run(&dir);
        assert!(!a.output.is_empty());
        assert_eq!(a.output, b.output, "{name}");
    }
}

#[test]
fn the_stop_scenario_stops_short_of_the_pedestrian_because_of_the_brake() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("hil/scenarios/urban_stop_pedestrian");
    let (s, log) = run(&dir);
    assert!(s.brake_events >= 1, "{log}");
    assert_eq!(s.final_speed_mps, Some(0.0), "{log}");
    let gap = s.min_gap_m.unwrap();
    assert!(gap > 0.2, "stopped {gap} m short:\n{log}");
    // Open loop (nobody listens to the brake), the same drive ends in the pedestrian.
    let m = Scenario::open(&dir).unwrap().manifest;
    let mut open = Session::new(&m).unwrap();
    while open.next_event().is_some() {}
    assert_eq!(
        open.min_gap_m, 0.0,
        "without braking the vehicle reaches the pedestrian"
    );
    assert!(open.vehicle.speed_mps > 7.9);
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for f in std::fs::read_dir(from).unwrap() {
        let f = f.unwrap();
        std::fs::copy(f.path(), to.join(f.file_name())).unwrap();
    }
}

#[test]
fn a_changed_golden_log_is_a_mismatch_told_in_signals() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("hil/scenarios/fault_can_tx_full");
    let tmp = std::env::temp_dir().join(format!("hil-golden-{}", std::process::id()));
    copy_dir(&src, &tmp);
    // Change the first brake request's deceleration byte.
    let g = std::fs::read_to_string(tmp.join("golden.log")).unwrap();
    let mut lines: Vec<String> = g.lines().map(str::to_string).collect();
    let i = lines.iter().position(|l| l.contains(" 100#")).unwrap();
    let (head, data) = lines[i].split_once('#').unwrap();
    let mut d = data.to_string();
    d.replace_range(10..12, "7F");
    lines[i] = format!("{head}#{d}");
    std::fs::write(tmp.join("golden.log"), lines.join("\n") + "\n").unwrap();
    let (s, log) = run(&tmp);
    std::fs::remove_dir_all(&tmp).ok();
    assert_eq!(s.golden, GoldenState::Mismatch);
    assert!(log.contains("UGV_BrakeRequest"), "{log}");
    assert!(log.contains("Brk_"), "{log}");
}

/// `replay --all ROOT`: one `replay:` line per scenario (the contract's keys, then the
/// appended Table 4 keys), a table with a total row, and the `replay-total:` line last, whose
/// figures pool the scenarios' counts.
#[test]
fn replay_all_scores_each_scenario_and_the_total() {
    let root = std::env::temp_dir().join(format!("hil-all-{}", std::process::id()));
    let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("hil/scenarios");
    for name in ["fault_tcp_cut", "recorded_tim781s_tcp"] {
        copy_dir(&base.join(name), &root.join(name));
    }
    let (a, _) = run(&root.join("fault_tcp_cut"));
    let (b, _) = run(&root.join("recorded_tim781s_tcp"));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
        .args(["replay", "--all"])
        .arg(&root)
        .output()
        .unwrap();
    std::fs::remove_dir_all(&root).ok();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    let replays: Vec<&str> = text.lines().filter(|l| l.starts_with("replay: ")).collect();
    assert_eq!(replays.len(), 2, "{text}");
    let contract = [
        "scenario",
        "cycles",
        "detection",
        "recognition",
        "brake_events",
        "min_gap_m",
        "latency_p50_us",
        "latency_p99_us",
        "latency_max_us",
        "golden",
        "allocations_after_start",
        "effective_detection",
        "effective_recognition",
        "ms_per_frame",
        "class_changes",
    ];
    for l in &replays {
        let keys: Vec<&str> = l["replay: ".len()..]
            .split(' ')
            .map(|kv| kv.split_once('=').unwrap().0)
            .collect();
        assert_eq!(keys, contract, "{l}");
    }
    // The simulated scenario has truth, the recording has none.
    assert!(a.score.truth > 0 && b.score.truth == 0);
    assert!(replays[0].contains(&format!(
        " effective_detection={:.3} ",
        a.score.effective_detected as f64 / a.score.truth as f64
    )));
    assert!(
        replays[1].contains(" effective_detection=n/a "),
        "{}",
        replays[1]
    );
    let last = text.lines().last().unwrap();
    assert!(last.starts_with("replay-total: scenarios=2 "), "{last}");
    assert!(
        last.contains(&format!(" cycles={} ", a.cycles + b.cycles)),
        "{last}"
    );
    let pooled =
        (a.score.detected + b.score.detected) as f64 / (a.score.truth + b.score.truth) as f64;
    assert!(last.contains(&format!(" detection={pooled:.3} ")), "{last}");
    assert!(last.contains(" golden_mismatches=0 "), "{last}");
    // How often a track's class on the bus changed, pooled over the bus's reports.
    assert!(
        a.score.reports > 0,
        "the simulated scenario put obstacles on the bus"
    );
    let changes = (a.score.class_changes + b.score.class_changes) as f64
        / (a.score.reports + b.score.reports) as f64;
    assert!(
        last.ends_with(&format!(" class_changes={changes:.3}")),
        "{last}"
    );
    let rows = text.lines().filter(|l| l.starts_with("| ")).count();
    assert_eq!(
        rows,
        2 + 2 + 1,
        "header, rule, two scenarios, total:\n{text}"
    );
    assert!(text.contains("| **total** | "), "{text}");
}

#[test]
fn an_unknown_scenario_version_is_refused() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("hil/scenarios/fault_tcp_cut");
    let tmp = std::env::temp_dir().join(format!("hil-version-{}", std::process::id()));
    copy_dir(&src, &tmp);
    let m = std::fs::read_to_string(tmp.join("manifest.toml")).unwrap();
    std::fs::write(
        tmp.join("manifest.toml"),
        m.replace("version = 1", "version = 9"),
    )
    .unwrap();
    let e = replay(&tmp, &Options::default(), &mut Vec::new()).unwrap_err();
    std::fs::remove_dir_all(&tmp).ok();
    assert!(
        format!("{e:#}").contains("version 9 is not supported"),
        "{e:#}"
    );
}

/// cantools (through `hil/can_check.py`, CRC and counters computed in Python) decodes the
/// simulator's vehicle frames and the golden output of every scenario.
#[test]
fn cantools_decodes_the_simulated_vehicle_bus_and_the_golden_logs() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let have = std::process::Command::new("python3")
        .args(["-c", "import cantools"])
        .status()
        .is_ok_and(|s| s.success());
    if !have {
        println!("SKIPPED: python3 with cantools is not installed (hil/requirements.txt)");
        return;
    }
    let check = |log: &Path| -> serde_json::Value {
        let out = std::process::Command::new("python3")
            .arg(root.join("hil/can_check.py"))
            .args(["decode-log", "can/ugv_perception.dbc"])
            .arg(log)
            .current_dir(root)
            .output()
            .unwrap();
        serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{}: {e}", log.display()))
    };
    for dir in scenarios() {
        let name = dir.file_name().unwrap().to_string_lossy().into_owned();
        let v = check(&dir.join("vehicle_can.log"));
        assert_eq!(v["crc_errors"], serde_json::json!([]), "{name}");
        assert_eq!(v["unknown"], serde_json::json!([]), "{name}");
        if name != "fault_odometry_lost" {
            assert_eq!(v["counter_errors"], serde_json::json!([]), "{name}");
        }
        assert!(
            v["per_message"]["VEH_Motion"].as_u64().unwrap() > 0,
            "{name}"
        );
        let g = check(&dir.join("golden.log"));
        assert_eq!(g["crc_errors"], serde_json::json!([]), "{name}");
        assert_eq!(g["range_errors"], serde_json::json!([]), "{name}");
        if name == "urban_stop_pedestrian" {
            let speeds: Vec<f64> = v["series"]["VEH_Motion"]
                .as_array()
                .unwrap()
                .iter()
                .map(|m| m["Veh_Speed"].as_f64().unwrap())
                .collect();
            assert_eq!(speeds.first(), Some(&8.0));
            assert_eq!(
                speeds.last(),
                Some(&0.0),
                "the vehicle's odometry says it stopped"
            );
        }
    }
}

/// `ugv-perception run` with no argument is the closed-loop replay of the embedded default
/// scenario: per-cycle lines, a brake event with distance and TTC, then the `replay:` line
/// and, last, the task's `summary:` line.
#[test]
fn run_without_arguments_replays_the_embedded_scenario() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
        .arg("run")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<&str> = text.lines().collect();
    let last = lines.last().unwrap();
    assert!(last.starts_with("summary: cycles=70 scans=350 "), "{last}");
    for k in [
        "overruns=",
        "cycle_p99_us=",
        // The binary's counting allocator: nothing allocated after start-up.
        " allocations_after_start=0 ",
        "can_tx=",
        "can_rx_e2e_errors=0",
        "brake_cycles=",
    ] {
        assert!(last.contains(k), "{k} missing: {last}");
    }
    let replay = lines[lines.len() - 2];
    assert!(
        replay.starts_with("replay: scenario=urban_stop_pedestrian cycles=70 "),
        "{replay}"
    );
    assert!(replay.contains(" golden=match "), "{replay}");
    assert!(
        replay.contains(" allocations_after_start=0"),
        "the replay allocated after start-up: {replay}"
    );
    assert!(text.contains("brake event 1 at t="), "{text}");
    assert!(text.contains(" ttc="), "{text}");
    assert!(text.contains("pedestrian@("), "{text}");
}

/// `run | head`: a reader that closes stdout early ends the run quietly (exit 0, nothing on
/// stderr at the default log level: no panic, no error, no lost-connection warning from a
/// driver whose device went away first).
#[test]
fn run_into_a_closed_pipe_ends_quietly() {
    use std::io::{BufRead, BufReader};
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
        .arg("run")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    for _ in 0..3 {
        assert!(lines.next().is_some_and(|l| l.is_ok()));
    }
    drop(lines);
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{:?}: {err}", out.status);
    assert!(err.trim().is_empty(), "stderr: {err}");
}

/// `render` writes a PNG of the chosen cycle.
#[test]
fn render_writes_a_png_of_a_cycle() {
    let out = std::env::temp_dir().join(format!("hil-render-{}.png", std::process::id()));
    let st = std::process::Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
        .args([
            "render",
            "hil/scenarios/fault_tcp_cut",
            "--cycle",
            "5",
            "--out",
        ])
        .arg(&out)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let b = std::fs::read(&out).unwrap();
    std::fs::remove_file(&out).ok();
    assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n");
    // IHDR: 480 x 560 RGB.
    assert_eq!(u32::from_be_bytes([b[16], b[17], b[18], b[19]]), 480);
    assert_eq!(u32::from_be_bytes([b[20], b[21], b[22], b[23]]), 560);
    assert!(b.len() > 2000);
}
