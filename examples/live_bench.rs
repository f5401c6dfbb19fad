//! Benchmark of the live task (not a test): the CoLa emulator replays the MRS1104 recording
//! of `../shared/data/sick` in real time (looped), the LMS2xx emulator streams a pushbroom at
//! 75 Hz on a pty, the task runs with `trigger = "scan"` (a cycle as soon as a scan arrives)
//! and a candump backend, for `SECONDS` (default 100). Prints the task's summary, the latency
//! from a scan's last byte read to its cycle's frames queued (deferred log, on stderr), and
//! the resident memory at 10 % and at the end of the run.
//!
//! `cargo run --release --example live_bench -- [SECONDS]`

use std::sync::Arc;
use std::time::{Duration, Instant};

use ugv_perception::runtime::clock::MonotonicClock;
use ugv_perception::runtime::config::RunConfig;
use ugv_perception::testkit::emulator_cola::{ColaEmuConfig, ColaEmulator, Recording};
use ugv_perception::testkit::emulator_lms2xx::{Lms2xxEmuConfig, Lms2xxEmulator};

#[global_allocator]
static A: ugv_perception::runtime::alloc::CountingAlloc =
    ugv_perception::runtime::alloc::CountingAlloc;

fn rss_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        })
        .unwrap_or(0)
}

fn main() {
    let seconds: f64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(100.0);
    let data = std::env::var_os("UGV_SHARED_DATA")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| {
            std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data")
        });
    let rec = Recording::load_telegrams_txt(
        &data.join("sick/20210722_143600_ros2_mrs1104_sick_scan_xd.pcapng.json.telegrams.txt"),
    )
    .expect("the MRS1104 recording (set UGV_SHARED_DATA)");
    let emu = ColaEmulator::start(
        rec,
        ColaEmuConfig {
            time_scale: 1.0,
            repeat: 100_000,
        },
    )
    .unwrap();
    let lms = Lms2xxEmulator::start(Lms2xxEmuConfig::default()).unwrap();
    let log = std::env::temp_dir().join("ugv-live-bench.log");
    let cfg = RunConfig::parse(&format!(
        r#"
[[laser]]
driver = "cola-b"
address = "{}"
mount = {{ x = 1.2, z = 1.6 }}
[[laser]]
driver = "lms2xx"
device = "{}"
mount = {{ x = 1.5, z = 1.8, pitch = 12.0 }}
[can]
backend = "candump"
channel = "{}"
[task]
cycle_ms = 100
trigger = "scan"
realtime = true
"#,
        emu.addr(),
        lms.path().display(),
        log.display()
    ))
    .unwrap();
    let start = Instant::now();
    let rss = std::sync::Mutex::new(Vec::new());
    let stop = || {
        let e = start.elapsed().as_secs_f64();
        if let Ok(mut v) = rss.lock() {
            if (v.is_empty() && e > seconds * 0.1) || (v.len() == 1 && e > seconds * 0.99) {
                v.push(rss_kib());
            }
        }
        e >= seconds
    };
    let summary =
        ugv_perception::runtime::task::run(&cfg, Arc::new(MonotonicClock), &stop).unwrap();
    std::thread::sleep(Duration::from_millis(50));
    println!("{summary}");
    let v = rss.lock().unwrap().clone();
    println!(
        "resident memory: {} KiB at 10 % of the run, {} KiB at its end",
        v.first().unwrap_or(&0),
        v.get(1).unwrap_or(&0)
    );
    std::mem::forget(lms);
    drop(emu);
}
