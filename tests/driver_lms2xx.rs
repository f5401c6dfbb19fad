//! The LMS2xx serial driver against an emulated device over a real pseudo-terminal: baud
//! detection and switch, variant and measuring-mode set-up, streaming, and recovery from a
//! stalled, babbling, corrupting and dead device.

use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use ugv_perception::io::health::{DriverHealth, HealthSnapshot};
use ugv_perception::io::lms2xx_serial::{Lms2xxConfig, Lms2xxDriver, Units};
use ugv_perception::io::record::{scan_channel, ScanChannel, ScanRecord};
use ugv_perception::testkit::emulator_lms2xx::{
    synthetic_range_mm, Lms2xxEmuConfig, Lms2xxEmulator,
};
use ugv_perception::wire::lms2xx::{Baud, Field, Resolution, ValueMode};

struct Rig {
    emu: Lms2xxEmulator,
    driver: Option<Lms2xxDriver>,
    channel: Arc<ScanChannel>,
    health: Arc<DriverHealth>,
}

fn rig(initial_baud: u32, mut cfg: impl FnMut(&mut Lms2xxConfig)) -> Rig {
    let emu = Lms2xxEmulator::start(Lms2xxEmuConfig {
        initial_baud,
        ..Default::default()
    })
    .unwrap();
    let mut c = Lms2xxConfig::new(emu.path().to_string_lossy());
    c.stall_timeout = Duration::from_millis(400);
    cfg(&mut c);
    let channel = Arc::new(scan_channel().unwrap());
    let health = Arc::new(DriverHealth::new());
    let driver = Lms2xxDriver::spawn(c, Arc::clone(&channel), Arc::clone(&health)).unwrap();
    Rig {
        emu,
        driver: Some(driver),
        channel,
        health,
    }
}

impl Rig {
    /// Pops records until `n` arrived or `timeout`; checks each against the emulator's
    /// synthetic scan and returns the scan numbers found.
    fn collect(&self, n: usize, timeout: Duration, expect_values: usize) -> Vec<u64> {
        let end = Instant::now() + timeout;
        let mut ks = Vec::new();
        while ks.len() < n && Instant::now() < end {
            match self.channel.try_recv() {
                Some(r) => {
                    ks.push(check_record(&r, expect_values));
                    self.channel.release(r);
                }
                None => std::thread::sleep(Duration::from_millis(2)),
            }
        }
        ks
    }

    fn wait_for(
        &self,
        what: &str,
        timeout: Duration,
        cond: impl Fn(&HealthSnapshot) -> bool,
    ) -> HealthSnapshot {
        let end = Instant::now() + timeout;
        loop {
            let s = self.health.snapshot();
            if cond(&s) {
                return s;
            }
            assert!(Instant::now() < end, "timed out waiting for {what}: {s:?}");
            std::thread::sleep(Duration::from_millis(5));
            // Keep the channel drained so the driver never starves.
            while let Some(r) = self.channel.try_recv() {
                self.channel.release(r);
            }
        }
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        if let Some(d) = self.driver.take() {
            d.stop();
        }
    }
}

/// Finds which synthetic scan `r` is and checks every value of it.
fn check_record(r: &ScanRecord, expect_values: usize) -> u64 {
    let ranges = r.scan.ranges_mm(0);
    assert_eq!(ranges.len(), expect_values, "values per scan");
    let k = (0..100u64)
        .find(|&k| synthetic_range_mm(k, 0) == ranges[0])
        .expect("a synthetic scan");
    for (i, &v) in ranges.iter().enumerate() {
        assert_eq!(v, synthetic_range_mm(k, i), "scan {k} value {i}");
    }
    k
}

#[test]
fn switches_from_9600_to_500k_configures_and_streams() {
    let rig = rig(9600, |_| {});
    let ks = rig.collect(20, Duration::from_secs(10), 361);
    assert_eq!(ks.len(), 20, "scans received: {:?}", rig.health.snapshot());
    // Consecutive scans (modulo the 100-scan period of the pattern), none lost.
    for w in ks.windows(2) {
        assert_eq!(w[1], (w[0] + 1) % 100, "{ks:?}");
    }
    let st = &rig.emu.stats;
    assert_eq!(st.baud.load(Ordering::Relaxed), 500_000);
    assert_eq!(st.baud_switches.load(Ordering::Relaxed), 1);
    // The emulator starts in cm; the driver asked for mm: one configuration write.
    assert_eq!(st.config_writes.load(Ordering::Relaxed), 1);
    assert_eq!(st.units.load(Ordering::Relaxed), 1);
    assert_eq!(st.measuring_mode.load(Ordering::Relaxed), 0);
    let h = rig.health.snapshot();
    assert_eq!((h.crc_errors, h.timeouts, h.reinits), (0, 0, 0), "{h:?}");
    assert!(h.last_scan.is_some());
}

#[test]
fn finds_a_device_left_at_38400_and_sets_the_100_degree_variant_in_cm() {
    let rig = rig(38_400, |c| {
        c.baud = Baud::B19200;
        c.field = Field::Deg100;
        c.resolution = Resolution::Quarter;
        c.units = Units::Cm;
        c.value_mode = ValueMode::Range13FieldsDazzle;
    });
    let ks = rig.collect(5, Duration::from_secs(10), 401);
    assert_eq!(ks.len(), 5, "{:?}", rig.health.snapshot());
    assert_eq!(rig.emu.stats.baud.load(Ordering::Relaxed), 19_200);
    // Already in cm and mode 0: nothing written.
    assert_eq!(rig.emu.stats.config_writes.load(Ordering::Relaxed), 0);
}

#[test]
fn a_stalled_stream_times_out_and_is_restarted() {
    let rig = rig(9600, |_| {});
    assert_eq!(rig.collect(5, Duration::from_secs(10), 361).len(), 5);
    rig.emu.faults.stall_after.store(3, Ordering::Relaxed);
    let h = rig.wait_for(
        "a time-out and re-initialisation",
        Duration::from_secs(10),
        |s| s.timeouts >= 1 && s.reinits >= 1,
    );
    assert_eq!(h.crc_errors, 0);
    let before = rig.health.snapshot().scans;
    assert_eq!(
        rig.collect(5, Duration::from_secs(10), 361).len(),
        5,
        "stream resumed"
    );
    assert!(rig.health.snapshot().scans > before);
    assert!(rig.emu.stats.stream_starts.load(Ordering::Relaxed) >= 2);
}

#[test]
fn a_babbling_device_is_detected_and_reinitialised() {
    let rig = rig(9600, |c| c.babble_limit = 8);
    assert_eq!(rig.collect(3, Duration::from_secs(10), 361).len(), 3);
    rig.emu.faults.babble.store(true, Ordering::Relaxed);
    let h = rig.wait_for(
        "a re-initialisation after babble",
        Duration::from_secs(10),
        |s| s.reinits >= 1,
    );
    assert!(h.resyncs + h.crc_errors + h.malformed > 8, "{h:?}");
    assert_eq!(
        rig.collect(5, Duration::from_secs(10), 361).len(),
        5,
        "stream resumed"
    );
}

#[test]
fn a_few_corrupted_scans_are_counted_and_skipped_without_reinit() {
    let rig = rig(9600, |_| {});
    assert_eq!(rig.collect(3, Duration::from_secs(10), 361).len(), 3);
    rig.emu.faults.corrupt_next.store(3, Ordering::Relaxed);
    let h = rig.wait_for("three CRC errors", Duration::from_secs(10), |s| {
        s.crc_errors >= 3
    });
    assert_eq!(h.reinits, 0, "{h:?}");
    let ks = rig.collect(10, Duration::from_secs(10), 361);
    assert_eq!(ks.len(), 10);
    assert_eq!(rig.emu.stats.corrupted_sent.load(Ordering::Relaxed), 3);
}

#[test]
fn a_dead_device_is_retried_until_it_comes_back() {
    let rig = rig(9600, |_| {});
    assert_eq!(rig.collect(3, Duration::from_secs(10), 361).len(), 3);
    rig.emu.faults.dead.store(true, Ordering::Relaxed);
    rig.wait_for(
        "repeated failed initialisations",
        Duration::from_secs(15),
        |s| s.timeouts >= 1 && s.reinits >= 2,
    );
    rig.emu.faults.dead.store(false, Ordering::Relaxed);
    assert_eq!(
        rig.collect(5, Duration::from_secs(15), 361).len(),
        5,
        "{:?}",
        rig.health.snapshot()
    );
}
