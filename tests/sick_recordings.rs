//! Every real SICK recording in `../shared/data/sick/` parses completely through the wire
//! decoders: every `LMDscandata` decoded, point counts / frequency / angles as announced,
//! duplicates found by (scan counter, telegram counter), zero checksum errors.

use std::collections::HashSet;
use std::path::PathBuf;

use ugv_perception::wire::cola::{self, ColaA, ColaB, Framing};
use ugv_perception::wire::framer::{Event, Framer};
use ugv_perception::wire::scan::Scan;

/// `../shared/data/sick` beside the crate (CI, `/work/main`), or two levels up for a git
/// worktree in `wt/<name>`.
fn data_dir() -> Option<PathBuf> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let d = root.join("../shared/data/sick");
    let alt = root.join("../../shared/data/sick");
    if d.is_dir() {
        Some(d)
    } else if alt.is_dir() {
        Some(alt)
    } else {
        eprintln!("SKIPPED: {} not found", d.display());
        None
    }
}

/// Frames of a `*.telegrams.txt` conversion: (framing, device→host, bytes).
fn telegrams(path: &std::path::Path) -> Vec<(Framing, bool, Vec<u8>)> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut out = Vec::new();
    for line in text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.is_empty())
    {
        let f: Vec<&str> = line.split(' ').collect();
        assert_eq!(f.len(), 4, "{line}");
        let framing = if f[1] == "A" { Framing::A } else { Framing::B };
        let bytes: Vec<u8> = (0..f[3].len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&f[3][i..i + 2], 16).unwrap())
            .collect();
        out.push((framing, f[2] == "D>H", bytes));
    }
    out
}

/// What one recording must contain: file, scans (distinct), points per scan, echoes,
/// scan frequency (1/100 Hz), start angle, step (1/10000°), duplicates.
struct Expect {
    file: &'static str,
    scans: usize,
    points: usize,
    echoes: usize,
    rssi: usize,
    freq_chz: u32,
    start: i32,
    step: i32,
    duplicates: usize,
}

const EXPECT: &[Expect] = &[
    Expect {
        file: "20210302_lms111.pcapng.json.telegrams.txt",
        scans: 172,
        points: 541,
        echoes: 1,
        rssi: 0,
        freq_chz: 5000,
        start: -450_000,
        step: 5000,
        duplicates: 3,
    },
    Expect {
        file: "20210302_lms511.pcapng.json.telegrams.txt",
        scans: 174,
        points: 1141,
        echoes: 1,
        rssi: 1,
        freq_chz: 2500,
        start: -50_000,
        step: 1667,
        duplicates: 0,
    },
    Expect {
        file: "20210125-tim781s-scandata.pcapng.json.telegrams.txt",
        scans: 140,
        points: 811,
        echoes: 1,
        rssi: 1,
        freq_chz: 1500,
        start: -450_000,
        step: 3333,
        duplicates: 0,
    },
    Expect {
        file: "20210722_143600_ros2_mrs1104_sick_scan_xd.pcapng.json.telegrams.txt",
        scans: 96,
        points: 1101,
        echoes: 1,
        rssi: 0,
        freq_chz: 5000,
        start: -475_000,
        step: 2500,
        duplicates: 0,
    },
    Expect {
        file: "mrs1xxx_test01_tcp_data.json.telegrams.txt",
        scans: 43,
        points: 1101,
        echoes: 3,
        rssi: 3,
        freq_chz: 5000,
        start: -475_000,
        step: 2500,
        duplicates: 0,
    },
    Expect {
        file: "test.pcapng.telegrams.txt",
        scans: 16,
        points: 811,
        echoes: 1,
        rssi: 1,
        freq_chz: 1500,
        start: -450_000,
        step: 3333,
        duplicates: 0,
    },
];

#[test]
fn telegram_conversions_decode_completely() {
    let Some(dir) = data_dir() else { return };
    let mut scan = Box::new(Scan::new());
    for e in EXPECT {
        let frames = telegrams(&dir.join(e.file));
        let mut seen = HashSet::new();
        let mut dups = 0;
        let mut decoded = 0;
        let mut layers = HashSet::new();
        let mut times: Vec<u32> = Vec::new();
        for (framing, from_device, bytes) in &frames {
            let payload = cola::frame_payload(*framing, bytes).unwrap();
            let m = cola::parse_message(payload).unwrap();
            assert_eq!(m.kind.is_from_device(), *from_device, "{}", e.file);
            if !m.is_scandata() {
                assert!(!(m.name == cola::SCANDATA && m.kind == cola::Kind::Event));
                continue;
            }
            cola::decode_scandata(*framing, &m, &mut scan)
                .unwrap_or_else(|err| panic!("{}: {err:?}", e.file));
            decoded += 1;
            let h = &scan.header;
            assert_eq!(scan.len(), e.points, "{}", e.file);
            assert_eq!(scan.echoes(), e.echoes, "{}", e.file);
            assert_eq!(scan.reflectivity_echoes(), e.rssi, "{}", e.file);
            assert_eq!(h.scan_frequency_chz, e.freq_chz, "{}", e.file);
            assert_eq!(
                (h.start_angle, h.angle_step),
                (e.start, e.step),
                "{}",
                e.file
            );
            assert_eq!(
                *scan.angles().last().unwrap(),
                e.start + (e.points as i32 - 1) * e.step,
                "{}",
                e.file
            );
            assert!(h.time.is_some_and(|t| t.year == 1970), "{}", e.file);
            assert!(scan.ranges_mm(0).iter().any(|&r| r > 0), "{}", e.file);
            layers.insert(h.layer_angle_cdeg);
            if !seen.insert((h.scan_counter, h.telegram_counter)) {
                dups += 1;
            } else {
                times.push(h.time_since_startup_us);
            }
        }
        assert_eq!(seen.len(), e.scans, "{}", e.file);
        assert_eq!(decoded, e.scans + e.duplicates, "{}", e.file);
        assert_eq!(dups, e.duplicates, "{}", e.file);
        // The device clock agrees with the announced frequency (median telegram interval;
        // the MRS sends one layer per telegram at the announced rate).
        let mut dt: Vec<u32> = times.windows(2).map(|w| w[1].wrapping_sub(w[0])).collect();
        dt.sort_unstable();
        let measured_hz = 1e6 / f64::from(dt[dt.len() / 2]);
        let announced_hz = f64::from(e.freq_chz) / 100.0;
        assert!(
            (measured_hz - announced_hz).abs() / announced_hz < 0.05,
            "{}: {measured_hz:.2} Hz measured, {announced_hz} Hz announced",
            e.file
        );
        if e.file.contains("mrs1104") {
            let want: HashSet<i16> = [-500, -250, 0, 250].into_iter().collect();
            assert_eq!(layers, want);
        }
    }
}

#[test]
fn cola_a_mrs1000_telegram_decodes() {
    let Some(dir) = data_dir() else { return };
    let bytes = std::fs::read(dir.join("mrs1000.txt")).unwrap();
    let mut st = vec![0u8; cola::MAX_FRAME_LEN];
    let mut fr = Framer::<ColaA>::new(&mut st);
    fr.push(&bytes);
    let mut scan = Box::new(Scan::new());
    let mut n = 0;
    while let Some(ev) = fr.next_event() {
        if let Event::Frame(f) = ev {
            assert_eq!(cola::decode_frame(Framing::A, f, &mut scan), Ok(true));
            n += 1;
        }
    }
    assert_eq!(n, 1);
    assert_eq!(fr.stats().errors(), 0);
    let h = &scan.header;
    assert_eq!(h.serial, 0x107FA24);
    assert_eq!(scan.len(), 1101);
    assert_eq!(scan.echoes(), 3);
    assert_eq!(scan.reflectivity_echoes(), 3);
    assert_eq!(h.layer_angle_cdeg, -500);
    assert_eq!(h.scan_frequency_chz, 5000);
    assert_eq!(h.measurement_frequency_hz, 18_000);
    assert_eq!((h.start_angle, h.angle_step), (-475_000, 2500));
    let t = h.time.unwrap();
    assert_eq!(
        (t.year, t.hour, t.minute, t.second, t.micros),
        (1970, 1, 55, 1, 958_000)
    );
    assert_eq!(&scan.ranges_mm(0)[..6], &[0, 0, 0, 0x6E0, 0x6F5, 0x703]);
}

#[test]
fn cola_b_stream_framer_finds_every_frame_of_the_binary_dump() {
    let Some(dir) = data_dir() else { return };
    let bin = std::fs::read(dir.join("example.pcapng.cola.bin")).unwrap();
    // Records: framing u8, direction u8, t f64 LE, len u32 LE, frame.
    let mut stream = Vec::new();
    let mut records = 0;
    let mut at = 0;
    while at < bin.len() {
        let len = u32::from_le_bytes(bin[at + 10..at + 14].try_into().unwrap()) as usize;
        assert_eq!(bin[at], b'B');
        stream.extend_from_slice(&bin[at + 14..at + 14 + len]);
        at += 14 + len;
        records += 1;
    }
    assert_eq!(records, 766);
    let mut st = vec![0u8; cola::MAX_FRAME_LEN];
    let mut fr = Framer::<ColaB>::new(&mut st);
    let mut scan = Box::new(Scan::new());
    let mut counters = Vec::new();
    for chunk in stream.chunks(1460) {
        let mut rest = chunk;
        while !rest.is_empty() {
            let n = fr.push(rest);
            rest = &rest[n..];
            while let Some(ev) = fr.next_event() {
                if let Event::Frame(f) = ev {
                    assert_eq!(cola::decode_frame(Framing::B, f, &mut scan), Ok(true));
                    counters.push(scan.header.scan_counter);
                }
            }
        }
    }
    assert_eq!(fr.stats().errors(), 0);
    assert_eq!(fr.stats().dropped_bytes, 0);
    assert_eq!(counters.len(), 766);
    assert_eq!(counters[0], 44981);
    assert_eq!(*counters.last().unwrap(), 45746);
    assert!(counters.windows(2).all(|w| w[1] == w[0].wrapping_add(1)));
}

/// Every recording in every container, through the reader and `scan-dump`'s engine:
/// (file, distinct scans, points, duplicates, sFA answers).
const CONTAINERS: &[(&str, u64, u64, u64, u64)] = &[
    ("20210302_lms111.pcapng.json", 172, 172 * 541, 3, 0),
    ("20210302_lms511.pcapng.json", 174, 174 * 1141, 0, 0),
    (
        "20210125-tim781s-scandata.pcapng.json",
        140,
        140 * 811,
        0,
        0,
    ),
    (
        "20210722_143600_ros2_mrs1104_sick_scan_xd.pcapng.json",
        96,
        96 * 1101,
        0,
        2,
    ),
    ("mrs1xxx_test01_tcp_data.json", 43, 43 * 1101, 0, 0),
    ("test.pcapng", 16, 16 * 811, 0, 0),
    ("example.pcapng", 766, 766 * 811, 0, 0),
    ("example.pcapng.cola.bin", 766, 766 * 811, 0, 0),
    ("mrs1000.txt", 1, 1101, 0, 0),
    ("test.pcapng.telegrams.txt", 16, 16 * 811, 0, 0),
];

#[test]
fn every_container_parses_completely() {
    use ugv_perception::tools::{recording, scan_dump};
    let Some(dir) = data_dir() else { return };
    for &(file, scans, points, dups, sfa) in CONTAINERS {
        let rec = recording::read(&dir.join(file)).unwrap();
        let mut decode_errors = Vec::new();
        let s = scan_dump::process(
            &rec,
            ugv_perception::wire::lms2xx::ValueMode::default(),
            |n| {
                if let scan_dump::Note::DecodeError { what, .. } = n {
                    decode_errors.push(what);
                }
            },
        );
        assert!(decode_errors.is_empty(), "{file}: {decode_errors:?}");
        assert_eq!(
            (s.scans, s.points, s.errors, s.duplicates),
            (scans, points, 0, dups),
            "{file}"
        );
        assert_eq!(s.device_errors, sfa, "{file}");
        assert_eq!(s.dropped_bytes, 0, "{file}");
        if file.ends_with(".pcapng") {
            assert_eq!(rec.stats.gaps, 0, "{file}");
        }
    }
}

#[test]
fn scan_dump_binary_prints_the_contract_line() {
    let Some(dir) = data_dir() else { return };
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
        .arg("scan-dump")
        .arg(dir.join("20210302_lms111.pcapng.json"))
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let last = text.lines().last().unwrap();
    assert_eq!(
        last,
        format!("scans=172 points={} errors=0 duplicates=3", 172 * 541)
    );
    assert_eq!(text.lines().filter(|l| l.starts_with("scans=")).count(), 1);
    assert_eq!(text.lines().filter(|l| l.contains("DUPLICATE")).count(), 3);
    assert!(text.contains("device: serial 0x114097A"));
    // A missing file is a clear error, not a panic.
    let bad = std::process::Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
        .args(["scan-dump", "/nonexistent/file.pcapng"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("nonexistent"));
}

#[test]
fn raw_lms2xx_serial_dump_through_scan_dump() {
    use ugv_perception::wire::lms2xx::{ScanReply, Unit, ACK};
    // No LMS2xx recording exists: a synthetic dump with ACKs, a corrupted frame and garbage.
    // Leading line noise without STX is garbage, not an error.
    let mut dump = vec![0x55, 0xAA, 0x80];
    let mut buf = [0u8; 900];
    for k in 0..5u8 {
        let values: Vec<u16> = (0..361u16).map(|i| 100 + i + u16::from(k)).collect();
        let n = ScanReply {
            address: 0x80,
            unit: Unit::Mm,
            partial_offset_qdeg: None,
            values: &values,
            indices: Some((k, 0)),
            status: 0,
        }
        .emit(&mut buf)
        .unwrap();
        dump.push(ACK);
        if k == 3 {
            buf[100] ^= 0xFF;
        }
        dump.extend_from_slice(&buf[..n]);
    }
    let dir = std::env::temp_dir().join(format!("ugv-scan-dump-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("lms291.serial.bin");
    std::fs::write(&path, &dump).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
        .arg("scan-dump")
        .arg(&path)
        .args(["--lms2xx-mode", "16"])
        .output()
        .unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("via LMS2xx"), "{text}");
    // The corrupted frame and the resynchronisation inside it count as one error.
    assert_eq!(
        text.lines().last().unwrap(),
        "scans=4 points=1444 errors=1 duplicates=0"
    );
    // The five ACKs are seen; 0x06/0x15 bytes met while resynchronising inside the bad frame
    // also read as ACK/NAK (a driver only looks for them while awaiting a reply).
    let acks: u32 = text
        .split("ack_nak=")
        .nth(1)
        .unwrap()
        .split(' ')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(acks >= 5, "{text}");
}

/// The recording checked into the repository (runs without `../shared`).
#[test]
fn in_repo_recording_dumps_as_documented() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("hil/recordings/tim781s_1s.pcapng");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
        .arg("scan-dump")
        .arg(&path)
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(
        text.lines().last().unwrap(),
        "scans=16 points=12976 errors=0 duplicates=0"
    );
    assert!(text.contains("device: serial 0x119FD06"), "{text}");
    assert_eq!(text.lines().filter(|l| l.contains(" 811 pts ")).count(), 16);
    let notice = std::fs::read_to_string(path.with_file_name("NOTICE")).unwrap();
    assert!(notice.contains("scans=16 points=12976 errors=0 duplicates=0"));
}
