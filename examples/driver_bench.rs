//! Driver throughput on this machine: how many scans per second each driver turns from bytes
//! into queued records when its emulator sends as fast as the byte path allows.
//!
//! `cargo run --release --example driver_bench [seconds]`
//!
//! - CoLa-B over loopback TCP: the LMS511 recording (1141 points DIST1 + RSSI1, 5.3 KB per
//!   telegram) looped, as fast as the driver reads;
//! - LMS2xx over a pseudo-terminal: 361-value scans with no gap (a pty has no baud limit;
//!   the real line at 500 kBd carries at most ~68 such scans per second).
//!
//! Also prints the byte sizes of the driver structures for the memory map.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use ugv_perception::io::camera::{FRAME_POOL_BYTES, FRAME_SLOT_BYTES};
use ugv_perception::io::cola_tcp::{self, ColaConfig, ColaDriver};
use ugv_perception::io::health::DriverHealth;
use ugv_perception::io::lms2xx_serial::{self, Lms2xxConfig, Lms2xxDriver};
use ugv_perception::io::odometry::{ODOMETRY_QUEUE_BYTES, ODOMETRY_SAMPLE_BYTES};
use ugv_perception::io::record::{
    scan_channel, ScanChannel, SCAN_CHANNEL_BYTES, SCAN_RECORD_BYTES,
};
use ugv_perception::testkit::emulator_cola::{ColaEmuConfig, ColaEmulator, Recording};
use ugv_perception::testkit::emulator_lms2xx::{Lms2xxEmuConfig, Lms2xxEmulator};
use ugv_perception::wire::cola::Framing;

/// Consumes records for `secs` after a warm-up; returns (scans popped, dropped, seconds).
fn consume(ch: &ScanChannel, secs: f64) -> (u64, u64, f64) {
    let warm = Instant::now() + Duration::from_millis(300);
    while Instant::now() < warm {
        if let Some(r) = ch.try_recv() {
            ch.release(r);
        }
    }
    let d0 = ch.counters().dropped;
    let t0 = Instant::now();
    let mut n = 0;
    while t0.elapsed().as_secs_f64() < secs {
        match ch.try_recv() {
            Some(r) => {
                n += 1;
                ch.release(r);
            }
            None => std::hint::spin_loop(),
        }
    }
    (n, ch.counters().dropped - d0, t0.elapsed().as_secs_f64())
}

fn main() {
    let secs: f64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(2.0);
    println!("structure sizes (bytes):");
    println!("  ScanRecord                  {SCAN_RECORD_BYTES:>9}   [queues]");
    println!("  scan channel (depth+2 slots) {SCAN_CHANNEL_BYTES:>8}   [queues]");
    println!("  OdometrySample              {ODOMETRY_SAMPLE_BYTES:>9}   [queues]");
    println!("  odometry queue              {ODOMETRY_QUEUE_BYTES:>9}   [queues]");
    println!(
        "  CoLa receive storage        {:>9}   [telegram], per connection",
        cola_tcp::RX_STORAGE_BYTES
    );
    println!(
        "  LMS2xx receive storage      {:>9}   [telegram], per port",
        lms2xx_serial::RX_STORAGE_BYTES
    );
    println!("  camera frame slot           {FRAME_SLOT_BYTES:>9}   [camera]");
    println!("  camera frame pool           {FRAME_POOL_BYTES:>9}   [camera]");

    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/sick/20210302_lms511.pcapng.json.telegrams.txt");
    match Recording::load_telegrams_txt(&path) {
        Ok(rec) => {
            let bytes: usize = rec
                .scan_indices()
                .iter()
                .map(|&i| rec.frames[i].bytes.len())
                .sum();
            let per = bytes as f64 / rec.scan_indices().len() as f64;
            let emu = ColaEmulator::start(
                rec,
                ColaEmuConfig {
                    time_scale: 0.0,
                    repeat: 100_000,
                },
            )
            .unwrap();
            let ch = Arc::new(scan_channel().unwrap());
            let drv = ColaDriver::spawn(
                ColaConfig::new(emu.addr(), Framing::B),
                Arc::clone(&ch),
                Arc::new(DriverHealth::new()),
            )
            .unwrap();
            let (n, dropped, t) = consume(&ch, secs);
            let rate = (n + dropped) as f64 / t;
            println!(
                "CoLa-B LMS511 over loopback: {rate:.0} scans/s decoded ({:.1} µs per scan, {:.0} MB/s), {dropped} of them dropped by the queue",
                1e6 / rate,
                rate * per / 1e6
            );
            drv.stop();
        }
        Err(_) => println!("SKIPPED: {} not found", path.display()),
    }

    let emu = Lms2xxEmulator::start(Lms2xxEmuConfig {
        scan_interval: Duration::ZERO,
        ..Default::default()
    })
    .unwrap();
    let ch = Arc::new(scan_channel().unwrap());
    let drv = Lms2xxDriver::spawn(
        Lms2xxConfig::new(emu.path().to_string_lossy()),
        Arc::clone(&ch),
        Arc::new(DriverHealth::new()),
    )
    .unwrap();
    // Wait for the start-up (baud switch, configuration) to finish.
    let end = Instant::now() + Duration::from_secs(10);
    while ch.counters().pushed == 0 && Instant::now() < end {
        std::thread::sleep(Duration::from_millis(5));
    }
    let (n, dropped, t) = consume(&ch, secs);
    let rate = (n + dropped) as f64 / t;
    println!("LMS2xx 361 values over a pty: {rate:.0} scans/s decoded ({:.1} µs per scan, incl. the emulator's encoding on the same 2 cores)", 1e6 / rate);
    drv.stop();
}
