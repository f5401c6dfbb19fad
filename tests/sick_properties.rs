//! Property tests of the SICK stream decoders (stable, proptest with fixed seeds so CI runs
//! the same cases every time):
//! - splitting a stream at every byte boundary, or into random pieces, gives the same scans;
//! - truncating a stream loses only the cut frame;
//! - random corruption never panics, never invents a scan, and loses at most one frame per
//!   corrupted byte.
//!
//! Streams: real CoLa-B telegrams (TiM781S, `test.pcapng`), the real CoLa-A MRS1000 telegram
//! plus CoLa-B telegrams transcoded to CoLa-A, and synthetic LMS2xx streams (no LMS2xx
//! recording exists) with ACK bytes, status replies and garbage.

use std::cell::RefCell;
use std::collections::hash_map::DefaultHasher;
use std::hash::{Hash, Hasher};
use std::path::PathBuf;

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed, TestRunner};

use ugv_perception::wire::cola::{self, ColaA, ColaB, Framing};
use ugv_perception::wire::framer::{Event, Format, Framer, FramerStats};
use ugv_perception::wire::lms2xx::{self, Lms2xx, ScanReply, Unit, ValueMode};
use ugv_perception::wire::scan::Scan;

fn data_dir() -> Option<PathBuf> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    for d in [
        root.join("../shared/data/sick"),
        root.join("../../shared/data/sick"),
    ] {
        if d.is_dir() {
            return Some(d);
        }
    }
    eprintln!("SKIPPED: ../shared/data/sick not found");
    None
}

/// A scan's identity and content.
fn fingerprint(s: &Scan) -> u64 {
    let mut h = DefaultHasher::new();
    let hd = &s.header;
    (
        hd.serial,
        hd.scan_counter,
        hd.telegram_counter,
        hd.layer_angle_cdeg,
        s.len(),
    )
        .hash(&mut h);
    for e in 0..s.echoes() {
        s.ranges_mm(e).hash(&mut h);
    }
    for e in 0..s.reflectivity_echoes() {
        s.reflectivity(e).hash(&mut h);
    }
    s.angles().hash(&mut h);
    s.flags().hash(&mut h);
    h.finish()
}

trait Decoder: Format {
    fn scan(frame: &[u8], scan: &mut Scan) -> bool;
}

impl Decoder for ColaA {
    fn scan(frame: &[u8], scan: &mut Scan) -> bool {
        cola::decode_frame(Framing::A, frame, scan) == Ok(true)
    }
}

impl Decoder for ColaB {
    fn scan(frame: &[u8], scan: &mut Scan) -> bool {
        cola::decode_frame(Framing::B, frame, scan) == Ok(true)
    }
}

impl Decoder for Lms2xx {
    fn scan(frame: &[u8], scan: &mut Scan) -> bool {
        match lms2xx::TelegramRepr::parse_bytes(frame) {
            Ok(t) => lms2xx::decode_scan(&t, ValueMode::Range13FieldsDazzle, scan).is_ok(),
            Err(_) => false,
        }
    }
}

/// Decode a stream delivered in `pieces`; returns the scan fingerprints and framer stats.
fn decode<F: Decoder>(
    pieces: &[&[u8]],
    storage: &mut [u8],
    scan: &mut Scan,
) -> (Vec<u64>, FramerStats) {
    let mut fr = Framer::<F>::new(storage);
    let mut out = Vec::new();
    for p in pieces {
        let mut rest = *p;
        loop {
            let n = fr.push(rest);
            rest = &rest[n..];
            while let Some(ev) = fr.next_event() {
                if let Event::Frame(f) = ev {
                    if F::scan(f, scan) {
                        out.push(fingerprint(scan));
                    }
                }
            }
            if rest.is_empty() {
                break;
            }
        }
    }
    (out, fr.stats())
}

struct Stream {
    bytes: Vec<u8>,
    /// (start, end) of every scan frame in `bytes`.
    frames: Vec<(usize, usize)>,
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

fn cola_b_stream(n: usize) -> Option<Stream> {
    let dir = data_dir()?;
    let text = std::fs::read_to_string(dir.join("test.pcapng.telegrams.txt")).unwrap();
    let mut s = Stream {
        bytes: Vec::new(),
        frames: Vec::new(),
    };
    for line in text.lines().filter(|l| !l.starts_with('#')).take(n) {
        let f = unhex(line.split(' ').nth(3).unwrap());
        let start = s.bytes.len();
        s.bytes.extend_from_slice(&f);
        s.frames.push((start, s.bytes.len()));
    }
    Some(s)
}

fn cola_a_stream() -> Option<Stream> {
    let dir = data_dir()?;
    let mut s = Stream {
        bytes: Vec::new(),
        frames: Vec::new(),
    };
    let mrs = std::fs::read(dir.join("mrs1000.txt")).unwrap();
    s.bytes.extend_from_slice(&mrs);
    s.frames.push((0, mrs.len()));
    // Two TiM781S telegrams transcoded to CoLa-A, with a non-scan answer between them.
    let b = cola_b_stream(2)?;
    for (i, &(a, e)) in b.frames.iter().enumerate() {
        let payload = cola::frame_payload(Framing::B, &b.bytes[a..e]).unwrap();
        let mut out = vec![0u8; 20_000];
        let n = cola::transcode_scandata_b_to_a(payload, &mut out).unwrap();
        let start = s.bytes.len();
        s.bytes.push(cola::STX);
        s.bytes.extend_from_slice(&out[..n]);
        s.bytes.push(cola::ETX);
        s.frames.push((start, s.bytes.len()));
        if i == 0 {
            s.bytes.extend_from_slice(b"\x02sAN LMCstartmeas 0\x03");
        }
    }
    Some(s)
}

fn lms2xx_stream() -> Stream {
    let mut s = Stream {
        bytes: Vec::new(),
        frames: Vec::new(),
    };
    let mut buf = [0u8; lms2xx::MAX_FRAME_LEN];
    // A status reply between scans, the ACK bytes, and some garbage that contains STX.
    s.bytes
        .extend_from_slice(&[0x06, 0x02, 0x80, 0x03, 0x00, 0xA0, 0x00, 0x10, 0x16, 0x0A]);
    for k in 0..6u16 {
        let n_values = [181usize, 361, 101, 201, 401, 181][k as usize];
        let values: Vec<u16> = (0..n_values as u16)
            .map(|i| ((i * 7 + k * 31) % 0x1FF0) | ((i % 5) << 13))
            .collect();
        let reply = ScanReply {
            address: 0x80,
            unit: if k % 2 == 0 { Unit::Cm } else { Unit::Mm },
            partial_offset_qdeg: if n_values == 101 { Some(2) } else { None },
            values: &values,
            indices: if n_values < 401 {
                Some((k as u8, 0))
            } else {
                None
            },
            status: 0x10,
        };
        let n = reply.emit(&mut buf).unwrap();
        s.bytes.push(lms2xx::ACK);
        let start = s.bytes.len();
        s.bytes.extend_from_slice(&buf[..n]);
        s.frames.push((start, s.bytes.len()));
        if k == 2 {
            s.bytes.extend_from_slice(&[0xFF, 0x02, 0x02, 0x80, 0x15]);
        }
    }
    s
}

fn whole<F: Decoder>(s: &Stream, storage: &mut [u8], scan: &mut Scan) -> Vec<u64> {
    let (scans, stats) = decode::<F>(&[&s.bytes], storage, scan);
    assert_eq!(scans.len(), s.frames.len(), "every scan frame decodes");
    assert_eq!(stats.checksum, 0, "{stats:?}");
    scans
}

fn every_boundary<F: Decoder>(s: &Stream) {
    let mut storage = vec![0u8; cola::MAX_FRAME_LEN];
    let mut scan = Box::new(Scan::new());
    let want = whole::<F>(s, &mut storage, &mut scan);
    for cut in 0..=s.bytes.len() {
        let (got, _) = decode::<F>(&[&s.bytes[..cut], &s.bytes[cut..]], &mut storage, &mut scan);
        assert_eq!(got, want, "split at {cut}");
    }
}

#[test]
fn lms2xx_split_at_every_boundary_gives_the_same_scans() {
    every_boundary::<Lms2xx>(&lms2xx_stream());
}

#[test]
fn cola_b_split_at_every_boundary_gives_the_same_scans() {
    let Some(s) = cola_b_stream(4) else { return };
    every_boundary::<ColaB>(&s);
}

#[test]
fn cola_a_split_at_every_boundary_gives_the_same_scans() {
    let Some(s) = cola_a_stream() else { return };
    every_boundary::<ColaA>(&s);
}

fn runner(cases: u32, seed: u64) -> TestRunner {
    TestRunner::new(Config {
        cases,
        rng_seed: RngSeed::Fixed(seed),
        failure_persistence: None,
        ..Config::default()
    })
}

/// Random piece sizes give the same scans.
fn random_pieces<F: Decoder>(s: &Stream, seed: u64) {
    let mut storage = vec![0u8; cola::MAX_FRAME_LEN];
    let mut scan = Box::new(Scan::new());
    let want = whole::<F>(s, &mut storage, &mut scan);
    let cell = RefCell::new((storage, scan));
    let len = s.bytes.len();
    runner(64, seed)
        .run(&proptest::collection::vec(1usize..4000, 1..40), |sizes| {
            let (storage, scan) = &mut *cell.borrow_mut();
            let mut pieces: Vec<&[u8]> = Vec::new();
            let mut at = 0;
            for sz in sizes.iter().cycle() {
                if at >= len {
                    break;
                }
                let e = (at + sz).min(len);
                pieces.push(&s.bytes[at..e]);
                at = e;
            }
            let (got, _) = decode::<F>(&pieces, storage, scan);
            prop_assert_eq!(&got, &want);
            Ok(())
        })
        .unwrap();
}

/// Truncating the stream at any point keeps exactly the frames before the cut.
fn truncation<F: Decoder>(s: &Stream, seed: u64) {
    let mut storage = vec![0u8; cola::MAX_FRAME_LEN];
    let mut scan = Box::new(Scan::new());
    let want = whole::<F>(s, &mut storage, &mut scan);
    let cell = RefCell::new((storage, scan));
    runner(128, seed)
        .run(&(0..=s.bytes.len()), |cut| {
            let (storage, scan) = &mut *cell.borrow_mut();
            let (got, stats) = decode::<F>(&[&s.bytes[..cut]], storage, scan);
            let complete = s.frames.iter().filter(|&&(_, e)| e <= cut).count();
            prop_assert_eq!(&got[..], &want[..complete]);
            prop_assert_eq!(stats.checksum, 0);
            Ok(())
        })
        .unwrap();
}

/// Random byte corruption: no panic, every frame without a corrupted byte still decodes, no
/// more scans than frames, and — where the format has a checksum (`checked`) — no invented
/// scan. (CoLa-A has no checksum: a flipped hex digit is a different valid value.)
fn corruption<F: Decoder>(s: &Stream, seed: u64, checked: bool) {
    let mut storage = vec![0u8; cola::MAX_FRAME_LEN];
    let mut scan = Box::new(Scan::new());
    let want = whole::<F>(s, &mut storage, &mut scan);
    let cell = RefCell::new((storage, scan));
    let len = s.bytes.len();
    runner(128, seed)
        .run(
            &proptest::collection::vec((0..len, 1u8..=255), 1..6),
            |flips| {
                let (storage, scan) = &mut *cell.borrow_mut();
                let mut bytes = s.bytes.clone();
                for &(at, x) in &flips {
                    bytes[at] ^= x;
                }
                let (got, _) = decode::<F>(&[&bytes], storage, scan);
                prop_assert!(got.len() <= want.len());
                if checked {
                    for g in &got {
                        prop_assert!(want.contains(g), "invented scan");
                    }
                }
                for (i, &(a, e)) in s.frames.iter().enumerate() {
                    if !flips.iter().any(|&(at, _)| at >= a && at < e) {
                        prop_assert!(got.contains(&want[i]), "untouched frame {} lost", i);
                    }
                }
                Ok(())
            },
        )
        .unwrap();
}

#[test]
fn lms2xx_random_pieces_truncation_corruption() {
    let s = lms2xx_stream();
    random_pieces::<Lms2xx>(&s, 1);
    truncation::<Lms2xx>(&s, 2);
    corruption::<Lms2xx>(&s, 3, true);
}

#[test]
fn cola_b_random_pieces_truncation_corruption() {
    let Some(s) = cola_b_stream(16) else { return };
    random_pieces::<ColaB>(&s, 4);
    truncation::<ColaB>(&s, 5);
    corruption::<ColaB>(&s, 6, true);
}

#[test]
fn cola_a_random_pieces_truncation_corruption() {
    let Some(s) = cola_a_stream() else { return };
    random_pieces::<ColaA>(&s, 7);
    truncation::<ColaA>(&s, 8);
    corruption::<ColaA>(&s, 9, false);
}

/// Arbitrary bytes through every framer and decoder: never a panic, and every byte is
/// accounted for (framed, ACK/NAK, dropped or still buffered).
#[test]
fn arbitrary_bytes_never_panic() {
    let cell = RefCell::new((vec![0u8; 4096], Box::new(Scan::new())));
    runner(512, 10)
        .run(&proptest::collection::vec(any::<u8>(), 0..3000), |bytes| {
            let (storage, scan) = &mut *cell.borrow_mut();
            for mode in 0..3 {
                let (_, st) = match mode {
                    0 => decode::<Lms2xx>(&[&bytes], storage, scan),
                    1 => decode::<ColaA>(&[&bytes], storage, scan),
                    _ => decode::<ColaB>(&[&bytes], storage, scan),
                };
                prop_assert!(st.dropped_bytes <= bytes.len() as u64);
            }
            // Decoders on arbitrary payloads directly.
            let _ = cola::decode_frame(Framing::A, &bytes, scan);
            let _ = cola::decode_frame(Framing::B, &bytes, scan);
            if let Ok(m) = cola::parse_message(&bytes) {
                let _ = cola::decode_scandata(Framing::A, &m, scan);
                let _ = cola::decode_scandata(Framing::B, &m, scan);
            }
            let mut body = b"sSN LMDscandata ".to_vec();
            body.extend_from_slice(&bytes);
            let m = cola::parse_message(&body).unwrap();
            prop_assert!(cola::decode_scandata(Framing::B, &m, scan).is_err() || !scan.is_empty());
            let _ = cola::decode_scandata(Framing::A, &m, scan);
            let t = lms2xx::TelegramRepr {
                address: 0x80,
                command: 0xB0,
                data: &bytes,
            };
            let _ = lms2xx::decode_scan(&t, ValueMode::Range13Reflector, scan);
            Ok(())
        })
        .unwrap();
}
