//! Real LMS200 telegrams (`shared/data/sick/lms2xx/atlasbuggy_lms200/`: 15 logged sessions at
//! 38400 Bd, measuring mode 04 = 16 m with fields A/B, mm): every CRC-valid `B0` scan
//! decodes and every corrupt read counts as an error, through `scan-dump`'s decoding and
//! through the serial driver fed over a pseudo-terminal at 38400 Bd. The expected counts come
//! from the data set's own index (`atlasbuggy_lms200_index.csv`), not from our decoder.
//! SKIPPED when the data is absent.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use ugv_perception::io::health::DriverHealth;
use ugv_perception::io::lms2xx_serial::{Lms2xxConfig, Lms2xxDriver, Units};
use ugv_perception::io::record::scan_channel;
use ugv_perception::testkit::replay_lms2xx::{Lms2xxReplay, Session};
use ugv_perception::tools::recording;
use ugv_perception::tools::scan_dump;
use ugv_perception::wire::lms2xx::{Baud, Field, Resolution, ValueMode};

fn data() -> Option<PathBuf> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let d = std::env::var_os("UGV_SHARED_DATA")
        .map(PathBuf::from)
        .into_iter()
        .chain([root.join("../shared/data"), root.join("../../shared/data")])
        .find(|d| d.is_dir())?
        .join("sick/lms2xx/atlasbuggy_lms200");
    d.is_dir().then_some(d)
}

/// Per session: (CRC-valid B0 frames, other CRC-valid frames, corrupt reads) from the index.
fn index(dir: &std::path::Path) -> BTreeMap<String, (usize, usize, usize)> {
    let text = std::fs::read_to_string(dir.join("atlasbuggy_lms200_index.csv")).unwrap();
    let mut m: BTreeMap<String, (usize, usize, usize)> = BTreeMap::new();
    for line in text.lines().skip(1) {
        // Split on commas outside the quoted time stamp ("2017-08-04 23:22:05,301").
        let mut f: Vec<String> = vec![String::new()];
        let mut quoted = false;
        for ch in line.chars() {
            match ch {
                '"' => quoted = !quoted,
                ',' if !quoted => f.push(String::new()),
                c => f.last_mut().unwrap().push(c),
            }
        }
        let e = m.entry(f[0].clone()).or_default();
        match (f[2].as_str(), f[6].as_str()) {
            ("ok", "0xB0") => e.0 += 1,
            ("ok", _) => e.1 += 1,
            _ => e.2 += 1,
        }
    }
    m
}

fn session_file(dir: &std::path::Path, session: &str, bad: bool) -> PathBuf {
    let suffix = if bad {
        "_badcrc_reencoded.bin"
    } else {
        "_reencoded.bin"
    };
    dir.join(format!("atlasbuggy_lms200_{session}{suffix}"))
}

#[test]
fn every_valid_scan_decodes_and_every_corrupt_read_is_an_error() {
    let Some(dir) = data() else {
        println!("SKIPPED: shared/data/sick/lms2xx not found");
        return;
    };
    let idx = index(&dir);
    assert_eq!(idx.len(), 15);
    let (mut scans, mut corrupt) = (0, 0);
    for (session, &(b0, other, bad)) in &idx {
        let path = session_file(&dir, session, false);
        let rec = recording::read(&path).unwrap();
        // Default mode: followed from the device's own F4/F7 configuration replies.
        let s = scan_dump::process_following_config(&rec, ValueMode::Range13FieldsDazzle, |_| {});
        assert_eq!(
            (s.scans as usize, s.other_messages as usize, s.errors),
            (b0, other, 0),
            "{session}: {}",
            s.line()
        );
        assert_eq!(s.points as usize, 361 * b0, "{session}");
        scans += s.scans;
        if bad > 0 {
            let path = session_file(&dir, session, true);
            let rec = recording::read(&path).unwrap();
            let s = scan_dump::process(&rec, ValueMode::Range14Fields, |_| {});
            assert_eq!(s.scans, 0, "{session} corrupt reads: {}", s.line());
            assert!(
                s.errors as usize >= bad,
                "{session}: {bad} corrupt reads, {}",
                s.line()
            );
            corrupt += bad;
        }
    }
    assert_eq!(scans, 892);
    assert_eq!(corrupt, 5);
}

#[test]
fn ranges_are_14_bit_millimetres_as_the_config_reply_says() {
    let Some(dir) = data() else {
        println!("SKIPPED: shared/data/sick/lms2xx not found");
        return;
    };
    let bytes = std::fs::read(session_file(&dir, "2017_Aug_05_19-01-20", false)).unwrap();
    let session = Session::from_telegrams(&bytes);
    let rec = recording::parse(&bytes, "x.bin").unwrap();
    let mut got: Vec<Vec<u32>> = Vec::new();
    scan_dump::process_following_config(&rec, ValueMode::Range13FieldsDazzle, |n| {
        if let scan_dump::Note::Scan(ev) = n {
            got.push(ev.scan.ranges_mm(0).to_vec());
        }
    });
    assert_eq!(got.len(), session.scans.len());
    let mut above_8191 = 0;
    for (scan, telegram) in got.iter().zip(&session.scans) {
        for (i, &r) in scan.iter().enumerate() {
            let raw = u16::from_le_bytes([telegram[7 + 2 * i], telegram[8 + 2 * i]]);
            assert_eq!(r, u32::from(raw & 0x3FFF));
            above_8191 += usize::from(r > 8191);
        }
    }
    // Ranges beyond 8.191 m exist (a 13-bit reading would cut them to field flags).
    assert!(above_8191 > 100, "{above_8191}");
}

/// Feeds one session through the serial driver; returns (scans the driver delivered, health).
fn replay(
    bytes: &[u8],
    inject: Vec<(usize, Vec<u8>)>,
) -> (
    Vec<Vec<u32>>,
    Session,
    ugv_perception::io::health::HealthSnapshot,
    u64,
) {
    let session = Session::from_telegrams(bytes);
    let dev = Lms2xxReplay::start(session.clone(), inject).unwrap();
    let mut c = Lms2xxConfig::new(dev.path().to_string_lossy());
    c.baud = Baud::B38400;
    c.field = Field::Deg180;
    c.resolution = Resolution::Half;
    c.value_mode = ValueMode::Range14Fields;
    c.units = Units::Mm;
    // A 732-byte scan takes 190 ms at 38400 Bd, a corrupt read as long again.
    c.stall_timeout = Duration::from_secs(2);
    let channel = Arc::new(scan_channel().unwrap());
    let health = Arc::new(DriverHealth::new());
    let driver = Lms2xxDriver::spawn(c, Arc::clone(&channel), Arc::clone(&health)).unwrap();
    let mut got = Vec::new();
    let budget = Duration::from_secs(30) + Duration::from_millis(250) * session.scans.len() as u32;
    let end = Instant::now() + budget;
    while got.len() < session.scans.len() && Instant::now() < end {
        match channel.try_recv() {
            Some(r) => {
                got.push(r.scan.ranges_mm(0).to_vec());
                channel.release(r);
            }
            None => std::thread::sleep(Duration::from_millis(5)),
        }
    }
    driver.stop();
    let h = health.snapshot();
    let synthesized = dev.stats.synthesized.load(Ordering::Relaxed);
    assert_eq!(dev.stats.baud.load(Ordering::Relaxed), 38_400);
    dev.stop().unwrap();
    (got, session, h, synthesized)
}

#[test]
fn the_serial_driver_delivers_every_recorded_scan_over_a_pty_at_38400() {
    let Some(dir) = data() else {
        println!("SKIPPED: shared/data/sick/lms2xx not found");
        return;
    };
    let idx = index(&dir);
    // The three corrupt reads of B0 length (out of sync with the stream: each holds an ACK, a
    // whole type reply and the start of a scan), injected into one session after scans 10,
    // 20 and 30, as a line glitch would put them; offsets from the data set's index.
    let bad: Vec<(usize, Vec<u8>)> = [
        ("2017_Aug_05_19-07-55", 586),
        ("2017_Aug_05_19-09-36", 8),
        ("2017_Aug_05_19-10-47", 0),
    ]
    .iter()
    .enumerate()
    .map(|(i, (s, at))| {
        let b = std::fs::read(session_file(&dir, s, true)).unwrap();
        (10 * (i + 1), b[*at..*at + 732].to_vec())
    })
    .collect();
    let sessions: Vec<(String, usize)> = idx
        .iter()
        .filter(|(_, v)| v.0 > 0)
        .map(|(k, v)| (k.clone(), v.0))
        .collect();
    assert_eq!(sessions.len(), 12);
    // All sessions at once, each on its own pty: the longest (227 scans) takes ~45 s.
    let handles: Vec<_> = sessions
        .into_iter()
        .map(|(name, b0)| {
            let bytes = std::fs::read(session_file(&dir, &name, false)).unwrap();
            let inject = if name == "2017_Aug_05_19-13-49" {
                bad.clone()
            } else {
                Vec::new()
            };
            std::thread::spawn(move || {
                let injected = !inject.is_empty();
                let (got, session, h, synthesized) = replay(&bytes, inject);
                (name, b0, got, session, h, synthesized, injected)
            })
        })
        .collect();
    let mut total = 0;
    for hd in handles {
        let (name, b0, got, session, h, synthesized, injected) = hd.join().unwrap();
        assert_eq!(session.scans.len(), b0, "{name}");
        assert_eq!(got.len(), b0, "{name}: scans through the driver, {h:?}");
        for (k, (scan, telegram)) in got.iter().zip(&session.scans).enumerate() {
            assert_eq!(scan.len(), 361, "{name} scan {k}");
            for (i, &r) in scan.iter().enumerate() {
                let raw = u16::from_le_bytes([telegram[7 + 2 * i], telegram[8 + 2 * i]]);
                assert_eq!(r, u32::from(raw & 0x3FFF), "{name} scan {k} value {i}");
            }
        }
        // Only the variant reply (3B was never logged) is made up; nothing re-initialised.
        assert_eq!(synthesized, 1, "{name}");
        assert_eq!((h.reinits, h.timeouts), (0, 0), "{name}: {h:?}");
        if injected {
            assert!(h.crc_errors + h.malformed >= 3, "{name}: {h:?}");
        } else {
            assert_eq!((h.crc_errors, h.malformed), (0, 0), "{name}: {h:?}");
        }
        total += got.len();
    }
    assert_eq!(total, 892);
}

/// One flipped byte in one recorded scan of a real session (its CRC fails; the bytes after
/// it hold further STX bytes the framer tries and drops): one CRC error and one
/// resynchronisation, as the CoLa driver counts a loss of alignment, and every other scan
/// delivered.
#[test]
fn a_corrupted_scan_costs_one_resync() {
    let Some(dir) = data() else {
        println!("SKIPPED: shared/data/sick/lms2xx not found");
        return;
    };
    let bytes = std::fs::read(session_file(&dir, "2017_Aug_05_19-07-34", false)).unwrap();
    let mut session = Session::from_telegrams(&bytes);
    let n = session.scans.len();
    assert_eq!(n, 12);
    // The scan in the middle half with the most STX-valued bytes in its body.
    let k = (n / 4..3 * n / 4)
        .max_by_key(|&k| session.scans[k][1..].iter().filter(|&&b| b == 0x02).count())
        .unwrap();
    let victim = &mut session.scans[k];
    let at = 7; // the first range byte
    let markers_after = victim[at + 1..].iter().filter(|&&b| b == 0x02).count();
    assert!(
        markers_after >= 2,
        "STX bytes after the flip ({markers_after}), so a count per byte would differ"
    );
    victim[at] ^= 0x40;
    let dev = Lms2xxReplay::start(session, Vec::new()).unwrap();
    let mut c = Lms2xxConfig::new(dev.path().to_string_lossy());
    c.baud = Baud::B38400;
    c.field = Field::Deg180;
    c.resolution = Resolution::Half;
    c.value_mode = ValueMode::Range14Fields;
    c.units = Units::Mm;
    c.stall_timeout = Duration::from_secs(2);
    let channel = Arc::new(scan_channel().unwrap());
    let health = Arc::new(DriverHealth::new());
    let driver = Lms2xxDriver::spawn(c, Arc::clone(&channel), Arc::clone(&health)).unwrap();
    let mut got = 0;
    let end = Instant::now() + Duration::from_secs(40);
    while got < n - 1 && Instant::now() < end {
        match channel.try_recv() {
            Some(r) => {
                got += 1;
                channel.release(r);
            }
            None => std::thread::sleep(Duration::from_millis(5)),
        }
    }
    // A late extra scan (there must be none) has a moment to show.
    std::thread::sleep(Duration::from_millis(300));
    while let Some(r) = channel.try_recv() {
        got += 1;
        channel.release(r);
    }
    driver.stop();
    dev.stop().unwrap();
    let h = health.snapshot();
    assert_eq!(got, n - 1, "scan {k} corrupted; {h:?}");
    // The bad telegram fails its CRC; STX bytes inside it with impossible lengths are
    // malformed candidates; all of it is one loss of alignment.
    assert_eq!(h.crc_errors, 1, "{h:?}");
    assert_eq!(h.resyncs, 1, "{h:?}");
    assert_eq!((h.reinits, h.timeouts), (0, 0), "{h:?}");
    assert!(h.skipped_bytes > 0, "{h:?}");
}
