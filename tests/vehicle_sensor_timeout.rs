//! The live task's laser time-out, end to end: the project's CoLa-B emulator plays the shipped
//! TiM781S capture (15 Hz) in real time on loopback TCP, the task (`runtime::task::run`, default
//! `sensor_timeout_ms`, 100 ms cycle) writes its frames to a candump log, and the emulator stops
//! sending (connection kept open) after 4 s of scans.
//!
//! - While the scanner streams, no `UGV_Status` frame may report the front laser timed out
//!   (the old judgement — seen when a cycle got around to the scan, 150 ms — flapped: the age
//!   it saw reached cycle_ms + one scan period + the cycle's time: this test, its 234 ms
//!   check left out, gave 8 time-outs in 38 streaming heartbeats on that code).
//! - After the last scan the front laser's time-out must be reported within the README's
//!   bound: in the first heartbeat after `sensor_timeout_ms` has passed since the last scan's
//!   receive stamp — at once (1 ms poll, 10 ms event gap) when it makes the state or the
//!   fault flags worse, else in the next periodic one (100 ms). Here no vehicle sends
//!   `VEH_Motion`, so the state is already SafeState with the sensor time-out flag (the
//!   vehicle's) and the periodic bound applies: `sensor_timeout_ms` + 100 ms + 1 ms, plus the
//!   shared machine's scheduling delay (50 ms allowed), and not before `sensor_timeout_ms`
//!   (less the 10 ms poll that sees the emulator stop, and its scheduling: 50 ms allowed).

use std::path::Path;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};

use ugv_perception::io::can::candump::parse_line;
use ugv_perception::io::health::monotonic_now;
use ugv_perception::runtime::clock::MonotonicClock;
use ugv_perception::runtime::config::RunConfig;
use ugv_perception::testkit::emulator_cola::{ColaEmuConfig, ColaEmulator};
use ugv_perception::time::Instant;
use ugv_perception::tools::emulate::scanner_recording;
use ugv_perception::wire::can::messages::{self, sensor, SensorHealth};

/// `CandumpWriter`'s epoch in `runtime::task` (log time = epoch + task clock).
const CANDUMP_EPOCH_US: i64 = 1_700_000_000_000_000;
const SCANS_BEFORE_STOP: u64 = 60;

#[test]
fn a_15_hz_laser_never_times_out_and_a_stopped_one_does_within_the_bound() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let rec = scanner_recording(&root.join("hil/recordings/tim781s_1s.pcapng")).unwrap();
    let emu = ColaEmulator::start(
        rec,
        ColaEmuConfig {
            time_scale: 1.0,
            repeat: 1000,
        },
    )
    .unwrap();
    emu.faults
        .stall_after_scans
        .store(SCANS_BEFORE_STOP as u32, Ordering::SeqCst);
    let log = std::env::temp_dir().join(format!("ugv-sensor-timeout-{}.log", std::process::id()));
    let cfg = RunConfig::parse(&format!(
        r#"
[[laser]]
driver = "cola-b"
address = "{}"
mount = {{ x = 1.2, z = 1.6, pitch = 8.0 }}
[can]
backend = "candump"
channel = "{}"
[task]
cycle_ms = 100
log_level = "warn"
"#,
        emu.addr(),
        log.display()
    ))
    .unwrap();
    let timeout_ms = i64::from(cfg.task.sensor_timeout_ms);
    assert_eq!(timeout_ms, 234, "the default: 100 ms + 2 × 67 ms");

    // When the emulator had sent its last scan (seen within one 10 ms poll of `stop`).
    let stopped_at: Mutex<Option<Instant>> = Mutex::new(None);
    let t0 = std::time::Instant::now();
    let stop = || {
        let mut s = stopped_at.lock().unwrap();
        if s.is_none() && emu.stats.scans_sent.load(Ordering::SeqCst) >= SCANS_BEFORE_STOP {
            *s = Some(monotonic_now());
        }
        let end = s.is_some_and(|t| monotonic_now().since(t).micros > 700_000);
        end || t0.elapsed() > std::time::Duration::from_secs(20)
    };
    let summary = ugv_perception::runtime::task::run(&cfg, Arc::new(MonotonicClock), &stop)
        .expect("the task runs");
    let stopped_at = stopped_at
        .lock()
        .unwrap()
        .expect("the emulator sent its scans within 20 s");
    assert!(summary.scans >= SCANS_BEFORE_STOP - 2, "{summary}");

    // (time in ms on the task's clock, front laser health) of every UGV_Status frame.
    let text = std::fs::read_to_string(&log).unwrap();
    let _ = std::fs::remove_file(&log);
    let beats: Vec<(f64, SensorHealth)> = text
        .lines()
        .filter_map(|l| {
            let r = parse_line(l).ok()?;
            let (st, _) = messages::decode::<messages::Status>(&r.frame).ok()?;
            Some((
                (r.micros - CANDUMP_EPOCH_US) as f64 / 1000.0,
                st.health()[sensor::LASER_FRONT],
            ))
        })
        .collect();
    let stop_ms = stopped_at.micros as f64 / 1000.0;
    let first_ok = beats
        .iter()
        .position(|b| b.1 == SensorHealth::Ok)
        .expect("the front laser became Ok");
    let streaming: Vec<_> = beats[first_ok..]
        .iter()
        .filter(|b| b.0 <= stop_ms)
        .collect();
    assert!(
        streaming.len() >= 30,
        "{} heartbeats while streaming",
        streaming.len()
    );
    let flaps = streaming
        .iter()
        .filter(|b| b.1 == SensorHealth::Timeout)
        .count();
    assert_eq!(
        flaps,
        0,
        "time-outs while a 15 Hz laser streams: {flaps} of {} heartbeats",
        streaming.len()
    );
    let to = beats
        .iter()
        .find(|b| b.0 > stop_ms && b.1 == SensorHealth::Timeout)
        .expect("the stopped laser is timed out")
        .0;
    let after = to - stop_ms;
    eprintln!(
        "time-out reported {after:.1} ms after the last scan was seen sent (time-out {timeout_ms} ms)"
    );
    // The last scan was received up to one 10 ms stop poll (more when the loaded machine
    // delays this thread) before `stop_ms`: 50 ms allowed.
    assert!(
        after >= (timeout_ms - 50) as f64,
        "too early: {after:.1} ms"
    );
    assert!(
        after <= (timeout_ms + 100 + 1 + 50) as f64,
        "too late: {after:.1} ms"
    );
}
