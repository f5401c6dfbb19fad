//! The main job on its embedded default: `ugv-perception run` through the real binary.
//! It brakes for the cyclist in the lane, its CAN log decodes with `cantools` without a CRC,
//! counter or range error, and two runs give the same log bit for bit.

use std::process::Command;

fn run(log: &std::path::Path) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
        .args(["run", "--candump"])
        .arg(log)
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
    assert!(field("brake_cycles") >= 5, "{summary}");
    assert!(field("emergency_cycles") >= 1, "{summary}");
    assert_eq!(field("log_errors"), 0);
    // The first cycles see the scene far enough away that nothing is confirmed yet.
    assert!(stdout
        .lines()
        .any(|l| l.starts_with("cycle   0") && l.contains("brake=0")));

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
