//! Benchmark of the live task (not a test): the CoLa emulator replays the MRS1104 recording
//! of `../shared/data/sick` in real time (looped), the LMS2xx emulator streams a pushbroom at
//! 75 Hz on a pty, the task runs with a candump backend for `SECONDS` (default 100). Prints
//! the task's summary, the latency from a scan's last byte read to its cycle's frames queued
//! and written with its stages ([`ugv_perception::runtime::task::LatencyReport`]), page
//! faults, the resident memory at 10 % and at the end of the run, and the load average
//! before and after.
//!
//! `cargo run --release --example live_bench -- [SECONDS] [both|mrs|lms] [rt|nort] [scan|tick]`
//!
//! Defaults: both streams, `realtime = true` (SCHED_FIFO, mlockall; `nort`: without),
//! `trigger = "scan"` (a cycle as soon as a scan arrives; `tick`: every 100 ms).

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

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_default()
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let seconds: f64 = args.first().and_then(|s| s.parse().ok()).unwrap_or(100.0);
    let has = |w: &str| args.iter().any(|a| a == w);
    let (mrs, lms_on) = if has("mrs") {
        (true, false)
    } else if has("lms") {
        (false, true)
    } else {
        (true, true)
    };
    let realtime = !has("nort");
    let trigger = if has("tick") { "tick" } else { "scan" };
    let load0 = loadavg();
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
    let mut lasers = String::new();
    if mrs {
        lasers += &format!(
            "[[laser]]\ndriver = \"cola-b\"\naddress = \"{}\"\nmount = {{ x = 1.2, z = 1.6 }}\n",
            emu.addr()
        );
    }
    if lms_on {
        lasers += &format!(
            "[[laser]]\ndriver = \"lms2xx\"\ndevice = \"{}\"\nmount = {{ x = 1.5, z = 1.8, pitch = 12.0 }}\n",
            lms.path().display()
        );
    }
    let text = format!(
        "{lasers}[can]\nbackend = \"candump\"\nchannel = \"{}\"\n[task]\ncycle_ms = 100\ntrigger = \"{trigger}\"\nrealtime = {realtime}\n",
        log.display()
    );
    let cfg = RunConfig::parse(&text).unwrap();
    println!(
        "live_bench: {seconds} s, streams {}, realtime {realtime}, trigger {trigger}, load average before {load0}",
        match (mrs, lms_on) {
            (true, true) => "MRS1104 + LMS2xx",
            (true, false) => "MRS1104",
            _ => "LMS2xx",
        }
    );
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
    let l = &summary.latency;
    println!("latency scan read -> frames queued:  {}", l.queued);
    println!("latency scan read -> frames written: {}", l.written);
    println!("  wake (receive stamp -> cycle start): {}", l.wake);
    println!("  place (start -> scans placed):       {}", l.place);
    println!("  step (placed -> frames encoded):     {}", l.step);
    println!("  cycle (start -> frames queued):      {}", l.cycle);
    println!(
        "page faults in the perception loop: {} minor, {} major, in {} cycles",
        l.minor_faults, l.major_faults, l.cycles_with_faults
    );
    if l.queued.p50_us > 0 {
        println!(
            "p99/p50 queued {:.2}, written {:.2}",
            l.queued.p99_us as f64 / l.queued.p50_us as f64,
            l.written.p99_us as f64 / l.written.p50_us.max(1) as f64
        );
    }
    println!("load average after: {}", loadavg());
    let v = rss.lock().unwrap().clone();
    println!(
        "resident memory: {} KiB at 10 % of the run, {} KiB at its end",
        v.first().unwrap_or(&0),
        v.get(1).unwrap_or(&0)
    );
    std::mem::forget(lms);
    drop(emu);
}
