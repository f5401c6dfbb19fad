//! The CoLa TCP driver against an emulator on 127.0.0.1 that replays the real recordings
//! in `../shared/data/sick` byte for byte, start-up exchange included: log-in, identity,
//! start, subscription, streaming, duplicates, a dropped connection, a silent device, and
//! CoLa-A with the real MRS1000 telegram.

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use ugv_perception::io::cola_tcp::{ColaConfig, ColaDriver};
use ugv_perception::io::health::DriverHealth;
use ugv_perception::io::record::{scan_channel, ScanChannel};
use ugv_perception::testkit::emulator_cola::{ColaEmuConfig, ColaEmulator, Recording};
use ugv_perception::wire::cola::Framing;

fn data(name: &str) -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/sick")
        .join(name);
    if p.exists() {
        Some(p)
    } else {
        println!("SKIPPED: {} not found", p.display());
        None
    }
}

/// What the recording says, computed here from the raw frames (CoLa-B offsets of
/// `SICK_WIRE.md`: telegram counter at byte 34, scan counter at 36, big-endian).
struct Expect {
    /// (scan counter, telegram counter) of each distinct scan, in order.
    pairs: Vec<(u16, u16)>,
    /// Recorded scans repeating the previous pair.
    duplicates: usize,
    /// The recorded `SetAccessMode` level and password.
    login: (u8, u32),
    /// Whether the recorded host read `DeviceIdent`.
    reads_ident: bool,
}

fn expect(rec: &Recording) -> Expect {
    let mut pairs: Vec<(u16, u16)> = Vec::new();
    let mut duplicates = 0;
    for i in rec.scan_indices() {
        let b = &rec.frames[i].bytes;
        let pair = (
            u16::from_be_bytes([b[36], b[37]]),
            u16::from_be_bytes([b[34], b[35]]),
        );
        if pairs.last() == Some(&pair) {
            duplicates += 1;
        } else {
            pairs.push(pair);
        }
    }
    let login = rec
        .frames
        .iter()
        .find(|f| !f.from_device && f.command() == Some((b"sMN", b"SetAccessMode")))
        .map(|f| {
            let p = f.payload();
            let a = b"sMN SetAccessMode ".len();
            (
                p[a],
                u32::from_be_bytes([p[a + 1], p[a + 2], p[a + 3], p[a + 4]]),
            )
        })
        .expect("a recorded log-in");
    let reads_ident = rec
        .frames
        .iter()
        .any(|f| !f.from_device && f.command() == Some((b"sRN", b"DeviceIdent")));
    Expect {
        pairs,
        duplicates,
        login,
        reads_ident,
    }
}

struct Run {
    emu: ColaEmulator,
    driver: ColaDriver,
    channel: Arc<ScanChannel>,
    health: Arc<DriverHealth>,
}

fn start(rec: Recording, framing: Framing, tweak: impl FnOnce(&mut ColaConfig)) -> Run {
    let emu = ColaEmulator::start(
        rec,
        ColaEmuConfig {
            time_scale: 0.05,
            repeat: 1,
        },
    )
    .unwrap();
    let mut cfg = ColaConfig::new(emu.addr(), framing);
    cfg.silence_timeout = Duration::from_millis(400);
    cfg.backoff_min = Duration::from_millis(20);
    cfg.backoff_max = Duration::from_millis(200);
    tweak(&mut cfg);
    let channel = Arc::new(scan_channel().unwrap());
    let health = Arc::new(DriverHealth::new());
    let driver = ColaDriver::spawn(cfg, Arc::clone(&channel), Arc::clone(&health)).unwrap();
    Run {
        emu,
        driver,
        channel,
        health,
    }
}

impl Run {
    /// Drains records until `total` scans were pushed and all are popped or dropped;
    /// returns (scan counter, telegram counter, points, sequence) of each record popped.
    fn drain(&self, total: u64, timeout: Duration) -> Vec<(u16, u16, usize, u64)> {
        let end = Instant::now() + timeout;
        let mut got = Vec::new();
        loop {
            while let Some(r) = self.channel.try_recv() {
                let h = &r.scan.header;
                got.push((h.scan_counter, h.telegram_counter, r.scan.len(), r.sequence));
                self.channel.release(r);
            }
            let c = self.channel.counters();
            if c.pushed >= total && c.len == 0 {
                return got;
            }
            assert!(
                Instant::now() < end,
                "timed out: {:?} {:?}",
                c,
                self.health.snapshot()
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

fn replay_one(file: &str, points: usize, firmware: &str, ident: Option<(&str, &str)>) {
    let Some(path) = data(file) else { return };
    let rec = Recording::load_telegrams_txt(&path).unwrap();
    let e = expect(&rec);
    let run = start(rec, Framing::B, |c| {
        (c.access_level, c.password) = e.login;
        c.read_device_ident = e.reads_ident;
    });
    let got = run.drain(e.pairs.len() as u64, Duration::from_secs(30));
    let c = run.channel.counters();
    // Every distinct recorded scan reached the consumer or was counted as dropped.
    assert_eq!(c.pushed, e.pairs.len() as u64, "{file}");
    assert_eq!(got.len() as u64 + c.dropped, c.pushed, "{file}");
    // In order, with the recorded counters and point count.
    let mut want = e.pairs.iter();
    for &(sc, tc, n, _) in &got {
        assert_eq!(n, points, "{file}: points of scan {sc}");
        assert!(
            want.any(|&p| p == (sc, tc)),
            "{file}: scan {sc}/{tc} out of order or unknown"
        );
    }
    let h = run.health.snapshot();
    assert_eq!(h.duplicates as usize, e.duplicates, "{file}: duplicates");
    assert_eq!(
        (h.crc_errors, h.malformed, h.timeouts, h.reconnects),
        (0, 0, 0, 0),
        "{file}: {h:?}"
    );
    // The start-up: every request the driver sent is byte-identical to one in the recording.
    let s = &run.emu.stats;
    let sent = run.emu.requests.lock().unwrap().len() as u64;
    assert_eq!(sent, 5 + u64::from(e.reads_ident), "{file}");
    assert_eq!(
        s.exact.load(Ordering::Relaxed),
        sent,
        "{file}: requests answered from the recording"
    );
    assert_eq!(
        s.unknown.load(Ordering::Relaxed) + s.by_name.load(Ordering::Relaxed),
        0
    );
    assert_eq!(
        s.synthesized_sent.load(Ordering::Relaxed),
        0,
        "{file}: nothing made up"
    );
    let id = run.driver.identity().expect("identity read");
    // As the device sent it (LMS firmware strings are padded with spaces).
    assert_eq!(
        id.firmware.as_bytes().trim_ascii_end(),
        firmware.as_bytes(),
        "{file}"
    );
    if let Some((name, version)) = ident {
        assert_eq!(id.ident_name.as_bytes(), name.as_bytes());
        assert_eq!(id.ident_version.as_bytes(), version.as_bytes());
    }
}

#[test]
fn lms111_recording_replays_with_its_duplicates_removed() {
    // SOURCES.md: scans 18, 34 and 50 appear twice in this capture.
    if let Some(p) = data("20210302_lms111.pcapng.json.telegrams.txt") {
        assert_eq!(
            expect(&Recording::load_telegrams_txt(&p).unwrap()).duplicates,
            3
        );
    }
    replay_one(
        "20210302_lms111.pcapng.json.telegrams.txt",
        541,
        "V1.80.2",
        None,
    );
}

#[test]
fn lms511_recording_replays() {
    replay_one(
        "20210302_lms511.pcapng.json.telegrams.txt",
        1141,
        "V1.80",
        None,
    );
}

#[test]
fn tim781s_recording_replays() {
    replay_one(
        "20210125-tim781s-scandata.pcapng.json.telegrams.txt",
        811,
        "V3.13",
        None,
    );
}

#[test]
fn mrs1104_recording_replays_with_device_ident() {
    replay_one(
        "20210722_143600_ros2_mrs1104_sick_scan_xd.pcapng.json.telegrams.txt",
        1101,
        "V 1.0.0",
        Some(("MRS1xxxx", "1.0.0.0R")),
    );
}

#[test]
fn mrs1xxx_imu_recording_replays() {
    let Some(path) = data("mrs1xxx_test01_tcp_data.json.telegrams.txt") else {
        return;
    };
    let rec = Recording::load_telegrams_txt(&path).unwrap();
    let e = expect(&rec);
    let run = start(rec, Framing::B, |c| c.read_device_ident = e.reads_ident);
    let got = run.drain(e.pairs.len() as u64, Duration::from_secs(30));
    assert!(got.iter().all(|g| g.2 == 1101));
    assert_eq!(run.health.snapshot().crc_errors, 0);
}

#[test]
fn a_dropped_connection_is_re_established_and_the_state_survives() {
    let Some(path) = data("20210302_lms511.pcapng.json.telegrams.txt") else {
        return;
    };
    let rec = Recording::load_telegrams_txt(&path).unwrap();
    let e = expect(&rec);
    let run = start(rec, Framing::B, |_| {});
    run.emu.faults.drop_after_scans.store(40, Ordering::Relaxed);
    let got = run.drain(e.pairs.len() as u64, Duration::from_secs(30));
    let h = run.health.snapshot();
    assert_eq!(h.reconnects, 1, "{h:?}");
    assert_eq!(run.emu.stats.connections.load(Ordering::Relaxed), 2);
    // The second session logged in again: twice the start-up requests, all exact.
    assert_eq!(run.emu.stats.exact.load(Ordering::Relaxed), 10);
    // Counters and sequence numbers ran on across the reconnection.
    assert_eq!(h.scans, e.pairs.len() as u64);
    assert!(
        got.windows(2).all(|w| w[1].3 > w[0].3),
        "sequence keeps growing"
    );
    assert_eq!(got.last().map(|g| g.3), Some(e.pairs.len() as u64 - 1));
}

/// One corrupted telegram in the real LMS511 capture (one payload byte flipped, so its XOR
/// checksum fails; its body holds further start bytes 0x02, each of which the framer tries and
/// drops as garbage): one CRC error, one resynchronisation, every other scan delivered.
#[test]
fn a_corrupted_telegram_costs_one_resync() {
    let Some(path) = data("20210302_lms511.pcapng.json.telegrams.txt") else {
        return;
    };
    let mut rec = Recording::load_telegrams_txt(&path).unwrap();
    let e = expect(&rec);
    let scans = rec.scan_indices();
    // A scan in the middle whose neighbours are other scans (not duplicates of it).
    let k = scans.len() / 2;
    let victim = scans[k];
    let pair = |i: usize| {
        let b = &rec.frames[i].bytes;
        (
            u16::from_be_bytes([b[36], b[37]]),
            u16::from_be_bytes([b[34], b[35]]),
        )
    };
    assert!(pair(scans[k - 1]) != pair(victim) && pair(scans[k + 1]) != pair(victim));
    let bytes = &mut rec.frames[victim].bytes;
    let markers_inside = bytes[8..].iter().filter(|&&b| b == 0x02).count();
    assert!(
        markers_inside >= 2,
        "the telegram has start bytes inside ({markers_inside}), so the old count would differ"
    );
    let at = 8 + 40; // inside the payload, past the header fields
    bytes[at] ^= 0x40;
    let run = start(rec, Framing::B, |c| {
        (c.access_level, c.password) = e.login;
        c.read_device_ident = e.reads_ident;
    });
    let want = e.pairs.len() as u64 - 1;
    let got = run.drain(want, Duration::from_secs(30));
    // Give a late extra scan (there must be none) a moment to show.
    std::thread::sleep(Duration::from_millis(100));
    let h = run.health.snapshot();
    assert_eq!(run.channel.counters().pushed, want, "{h:?}");
    assert_eq!(got.len() as u64 + run.channel.counters().dropped, want);
    assert_eq!((h.crc_errors, h.resyncs), (1, 1), "{h:?}");
    assert_eq!((h.malformed, h.reconnects), (0, 0), "{h:?}");
    assert!(h.skipped_bytes > 0, "{h:?}");
}

#[test]
fn a_silent_device_times_out_and_the_driver_reconnects() {
    let Some(path) = data("20210125-tim781s-scandata.pcapng.json.telegrams.txt") else {
        return;
    };
    let rec = Recording::load_telegrams_txt(&path).unwrap();
    let e = expect(&rec);
    let run = start(rec, Framing::B, |c| {
        (c.access_level, c.password) = e.login;
        c.silence_timeout = Duration::from_millis(200);
    });
    run.emu
        .faults
        .stall_after_scans
        .store(30, Ordering::Relaxed);
    run.drain(e.pairs.len() as u64, Duration::from_secs(30));
    let h = run.health.snapshot();
    assert!(h.timeouts >= 1 && h.reconnects >= 1, "{h:?}");
    assert_eq!(h.scans, e.pairs.len() as u64);
}

#[test]
fn cola_a_streams_the_real_mrs1000_telegram() {
    let Some(path) = data("mrs1000.txt") else {
        return;
    };
    let bytes = std::fs::read(&path).unwrap();
    let end = bytes.iter().rposition(|&b| b == 0x03).unwrap();
    let rec = Recording::cola_a_from_telegram(&bytes[..=end], 25, 0.02).unwrap();
    let run = start(rec, Framing::A, |c| c.read_device_ident = true);
    let got = run.drain(25, Duration::from_secs(30));
    assert_eq!(run.channel.counters().pushed, 25);
    for &(sc, tc, n, _) in &got {
        assert_eq!(n, 1101);
        assert!((0x3FB0..0x3FB0 + 25).contains(&sc) && sc == tc);
    }
    let id = run.driver.identity().unwrap();
    assert_eq!(id.ident_name.as_bytes(), b"MRS1xxxx");
    let s = &run.emu.stats;
    assert_eq!(
        s.exact.load(Ordering::Relaxed),
        6,
        "every CoLa-A request matched byte for byte"
    );
    assert_eq!(run.health.snapshot().malformed, 0);
}

#[test]
fn refused_connections_are_retried_with_doubling_backoff() {
    let Some(path) = data("20210302_lms111.pcapng.json.telegrams.txt") else {
        return;
    };
    let rec = Recording::load_telegrams_txt(&path).unwrap();
    let e = expect(&rec);
    let emu = ColaEmulator::start(
        rec,
        ColaEmuConfig {
            time_scale: 0.05,
            repeat: 1,
        },
    )
    .unwrap();
    emu.faults.refuse.store(true, Ordering::Relaxed);
    let mut cfg = ColaConfig::new(emu.addr(), Framing::B);
    cfg.backoff_min = Duration::from_millis(20);
    cfg.backoff_max = Duration::from_millis(320);
    let channel = Arc::new(scan_channel().unwrap());
    let health = Arc::new(DriverHealth::new());
    let driver = ColaDriver::spawn(cfg, Arc::clone(&channel), Arc::clone(&health)).unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    emu.faults.refuse.store(false, Ordering::Relaxed);
    let run = Run {
        emu,
        driver,
        channel,
        health,
    };
    run.drain(e.pairs.len() as u64, Duration::from_secs(30));
    let at = run.emu.stats.refused_at.lock().unwrap().clone();
    let gaps: Vec<u128> = at.windows(2).map(|w| (w[1] - w[0]).as_millis()).collect();
    println!("refused attempts, gaps in ms: {gaps:?}");
    // 20, 40, 80, 160, 320, 320, ... ms: far fewer attempts than a fixed 20 ms retry would make.
    assert!(
        (5..=12).contains(&at.len()),
        "attempts {}: gaps {gaps:?}",
        at.len()
    );
    assert!(
        gaps.windows(2).all(|w| w[1] + 15 >= w[0]),
        "gaps never shrink: {gaps:?}"
    );
    assert!(
        gaps.last().is_some_and(|&g| (300..700).contains(&g)),
        "capped at the maximum: {gaps:?}"
    );
    assert!(
        gaps.first().is_some_and(|&g| g < 150),
        "starts at the minimum: {gaps:?}"
    );
    let h = run.health.snapshot();
    assert!(h.reconnects as usize >= at.len(), "{h:?}");
    assert_eq!(h.scans, e.pairs.len() as u64);
}
