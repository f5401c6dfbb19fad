//! Proof of "no allocation after open": a counting global allocator watches the whole
//! process while the LMS2xx serial driver and the CoLa TCP driver stream hundreds of scans
//! (their emulators' streaming paths allocate nothing either). One test in its own binary,
//! so no other test allocates meanwhile.

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use ugv_perception::io::cola_tcp::{ColaConfig, ColaDriver};
use ugv_perception::io::health::DriverHealth;
use ugv_perception::io::lms2xx_serial::{Lms2xxConfig, Lms2xxDriver};
use ugv_perception::io::record::{scan_channel, ScanChannel};
use ugv_perception::runtime::alloc;
use ugv_perception::testkit::emulator_cola::{ColaEmuConfig, ColaEmulator, Recording};
use ugv_perception::testkit::emulator_lms2xx::{Lms2xxEmuConfig, Lms2xxEmulator};
use ugv_perception::wire::cola::Framing;

// The allocator the binary installs (`runtime::alloc`), armed for the whole test: every
// allocation of any thread is counted.
#[global_allocator]
static GLOBAL: alloc::CountingAlloc = alloc::CountingAlloc;

/// Pops (and releases) records until `n` more scans were pushed; returns how many popped.
fn pump(ch: &ScanChannel, n: u64) -> u64 {
    let target = ch.counters().pushed + n;
    let end = Instant::now() + Duration::from_secs(30);
    let mut popped = 0;
    while ch.counters().pushed < target {
        assert!(Instant::now() < end, "stream stalled: {:?}", ch.counters());
        while let Some(r) = ch.try_recv() {
            popped += 1;
            ch.release(r);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    popped
}

#[test]
fn streaming_allocates_nothing() {
    alloc::arm();
    assert!(
        alloc::installed(),
        "the counting allocator is not the global allocator"
    );
    // LMS2xx over a pty at 500 kBd; scans 12 ms apart so reads also time out in between.
    let emu = Lms2xxEmulator::start(Lms2xxEmuConfig {
        scan_interval: Duration::from_millis(12),
        ..Default::default()
    })
    .unwrap();
    let ch = Arc::new(scan_channel().unwrap());
    let health = Arc::new(DriverHealth::new());
    let mut cfg = Lms2xxConfig::new(emu.path().to_string_lossy());
    cfg.stall_timeout = Duration::from_millis(100);
    let drv = Lms2xxDriver::spawn(cfg, Arc::clone(&ch), Arc::clone(&health)).unwrap();
    pump(&ch, 10); // open, initialise, warm up
    let before = alloc::allocations();
    assert!(
        before > 0,
        "the counting allocator sees the set-up allocations"
    );
    let popped = pump(&ch, 100);
    // A stalled stream: time-out, re-initialisation (rate search, configuration), restart.
    emu.faults.stall_after.store(1, Ordering::Relaxed);
    pump(&ch, 20);
    let during = alloc::allocations() - before;
    assert!(popped > 0);
    let h = health.snapshot();
    assert!(h.timeouts >= 1 && h.reinits >= 1, "{h:?}");
    assert_eq!(
        during, 0,
        "allocations while the LMS2xx driver streamed, timed out and re-initialised"
    );
    drv.stop();
    emu.stop().unwrap();

    // CoLa-B over loopback, replaying the LMS511 recording as fast as it is read.
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/sick/20210302_lms511.pcapng.json.telegrams.txt");
    if !path.exists() {
        println!("SKIPPED: {} not found", path.display());
        return;
    }
    let emu = ColaEmulator::start(
        Recording::load_telegrams_txt(&path).unwrap(),
        ColaEmuConfig {
            time_scale: 0.02,
            repeat: 1,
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
    pump(&ch, 10);
    let before = alloc::allocations();
    // (A reconnection is not measured: the emulator itself allocates while it serves a new
    // connection, so the count could not be attributed to the driver.)
    pump(&ch, 150);
    let during = alloc::allocations() - before;
    assert_eq!(
        during, 0,
        "allocations while the CoLa driver streamed 150 scans"
    );
    drv.stop();
}
