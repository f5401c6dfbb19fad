//! The main job on its embedded default: `ugv-perception run` through the real binary.
//! It brakes for the pedestrian in the lane, its CAN log decodes with `cantools` without a
//! CRC, counter or range error, and two runs give the same log bit for bit. The first
//! heartbeat says Init; a brake request always carries its deceleration; nothing at or
//! behind the bumper is a brake target; a blind laser (all-NaN frames) becomes a sensor
//! time-out (SafeState) within two cycles; an out-of-range speed is sent invalid.

use std::process::Command;

fn run(log: &std::path::Path) -> String {
    run_with(log, &[])
}

fn run_with(log: &std::path::Path, extra: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
        .args(["run", "--candump"])
        .arg(log)
        .args(extra)
        .output()
        .expect("binary runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn embedded_scenario_brakes_and_its_can_log_is_valid_and_deterministic() {
    let dir = std::env::temp_dir().join(format!("ugv-run-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (a, b) = (dir.join("a.log"), dir.join("b.log"));
    let stdout = run(&a);
    run(&b);
    let la = std::fs::read(&a).unwrap();
    assert!(!la.is_empty());
    assert_eq!(
        la,
        std::fs::read(&b).unwrap(),
        "two runs of one scenario differ"
    );

    let summary = stdout
        .lines()
        .find(|l| l.starts_with("summary:"))
        .expect("summary line");
    let field = |k: &str| -> u64 {
        summary
            .split_whitespace()
            .find_map(|kv| kv.strip_prefix(&format!("{k}=")))
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("{k} in {summary}"))
    };
    assert_eq!(field("cycles"), 30);
    // The pedestrian is confirmed at cycle 2 (8.82 m, TTC 1.1 s: emergency) and braked for
    // until its near face reaches the bumper (cycle 13, 0.02 m), then the request holds two
    // cycles at the emergency deceleration and is released: 14 cycles. (13 before session 8's
    // merged detector and retrained blobs put her near face 0.1 m farther: 8.7 m at cycle 2,
    // 0.7 m at cycle 12.)
    assert_eq!(field("brake_cycles"), 14, "{summary}");
    assert_eq!(field("emergency_cycles"), 14, "{summary}");
    assert_eq!(field("log_errors"), 0);
    assert_eq!(field("truncated"), 0);
    // The first cycles see the scene far enough away that nothing is confirmed yet, and the
    // first heartbeat (before any cycle finished) says Init.
    assert!(stdout.lines().any(|l| l.starts_with("cycle   0")
        && l.contains("brake=0")
        && l.ends_with("status=Init")));
    for l in stdout.lines().filter(|l| l.contains("brake=1")) {
        assert!(
            !l.contains("decel=0.00"),
            "a request without deceleration: {l}"
        );
        assert!(
            !l.contains("distance=0.00m"),
            "braking on a target at the bumper: {l}"
        );
    }

    let dbc = concat!(env!("CARGO_MANIFEST_DIR"), "/can/ugv_perception.dbc");
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/hil/can_check.py");
    match Command::new("python3")
        .args([script, "decode-log", dbc])
        .arg(&a)
        .output()
    {
        Ok(o) if String::from_utf8_lossy(&o.stderr).contains("No module named") => {
            eprintln!(
                "SKIPPED cantools check: {}",
                String::from_utf8_lossy(&o.stderr)
            );
        }
        Ok(o) => {
            let text = String::from_utf8_lossy(&o.stdout);
            assert!(
                o.status.success(),
                "cantools check failed: {text} {}",
                String::from_utf8_lossy(&o.stderr)
            );
            for k in [
                "\"crc_errors\": []",
                "\"counter_errors\": []",
                "\"range_errors\": []",
                "\"unknown\": []",
            ] {
                assert!(text.contains(k), "{k} not in {text}");
            }
            assert!(text.contains("\"UGV_BrakeRequest\": 30"), "{text}");
        }
        Err(e) => eprintln!("SKIPPED cantools check: python3: {e}"),
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_blind_laser_is_a_fault_within_two_cycles() {
    let dir = std::env::temp_dir().join(format!("ugv-run-blind-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scene = dir.join("nan.bin");
    let mut bytes = Vec::new();
    for _ in 0..1000 {
        for _ in 0..4 {
            bytes.extend_from_slice(&f32::NAN.to_le_bytes());
        }
    }
    std::fs::write(&scene, bytes).unwrap();
    let stdout = run_with(
        &dir.join("a.log"),
        &["--scene", scene.to_str().unwrap(), "--cycles", "5"],
    );
    let states: Vec<&str> = stdout
        .lines()
        .filter(|l| l.starts_with("cycle"))
        .map(|l| l.rsplit("status=").next().unwrap())
        .collect();
    assert_eq!(states[0], "Init", "{stdout}");
    assert!(
        states[2..].iter().all(|s| *s == "SafeState"),
        "no valid point: sensor time-out from the third heartbeat on: {states:?}"
    );
    assert!(
        stdout.contains("invalid_points=0"),
        "NaN records are dropped on reading and counted: {stdout}"
    );
    assert!(stdout.contains("1000 dropped on reading"), "{stdout}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_out_of_range_speed_is_sent_invalid() {
    let dir = std::env::temp_dir().join(format!("ugv-run-speed-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("a.log");
    let stdout = run_with(&log, &["--speed", "400", "--cycles", "3"]);
    assert!(stdout.contains("outside VEH_Motion's range"), "{stdout}");
    // VEH_Motion (0A0) in the log: speed valid bit (bit 12) clear, speed 0.
    let text = std::fs::read_to_string(&log).unwrap();
    let line = text
        .lines()
        .find(|l| l.contains(" 0A0#"))
        .expect("a VEH_Motion frame");
    let hex = line.rsplit('#').next().unwrap();
    let b1 = u8::from_str_radix(&hex[2..4], 16).unwrap();
    assert_eq!(b1 & 0x10, 0, "Veh_SpeedValid clear: {line}");
    assert_eq!(&hex[4..8], "0000", "Veh_Speed 0: {line}");
    let _ = std::fs::remove_dir_all(&dir);
}
