//! An emulated SICK LMS1xx/LMS5xx/TiM/MRS on a loopback TCP port that replays a real
//! recording byte for byte, for tests and hardware-in-the-loop replay.
//!
//! A [`Recording`] is read from the `*.telegrams.txt` conversions in `shared/data/sick`
//! (`<t_rel_s> <A|B> <H>D|D>H> <hex frame>` per line). The emulator answers each request of a
//! client with the answer the real device gave in the recording: the reply that followed the
//! byte-identical recorded request (counted as `exact`), else the reply to a recorded request
//! of the same command and name (`by_name`), else a synthesized `sFA` error 3 "variable
//! unknown" (`unknown`). After the client subscribes to `LMDscandata`, it sends every
//! recorded `sSN LMDscandata` frame in order — duplicates included — paced by the recorded
//! times scaled by [`ColaEmuConfig::time_scale`]. The scan cursor carries over between
//! connections, as a real device keeps scanning while a client reconnects.
//!
//! Faults ([`ColaFaults`]): close the connection after a number of scans, or go silent while
//! keeping it open. The emulator allocates freely: it is a test double, not a driver.

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::sync::worker::Worker;

/// CoLa framing of a recorded frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RecFraming {
    /// ASCII STX … ETX.
    A,
    /// Binary 02020202 + length + payload + XOR.
    B,
}

/// One recorded frame.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedFrame {
    /// Seconds since the first frame of the recording.
    pub t_s: f64,
    /// Framing.
    pub framing: RecFraming,
    /// True for device → host.
    pub from_device: bool,
    /// The whole frame as it was on the wire.
    pub bytes: Vec<u8>,
    /// True when the frame was made up by [`Recording::cola_a_from_telegram`], not recorded.
    pub synthesized: bool,
}

impl RecordedFrame {
    /// The payload (without markers, length and checksum), empty for a malformed frame.
    pub fn payload(&self) -> &[u8] {
        payload_of(self.framing, &self.bytes).unwrap_or(&[])
    }

    /// Command type and name (`sSN`, `LMDscandata`), `None` if the payload has none.
    pub fn command(&self) -> Option<(&[u8], &[u8])> {
        command_of(self.payload())
    }
}

fn payload_of(framing: RecFraming, b: &[u8]) -> Option<&[u8]> {
    match framing {
        RecFraming::A => {
            (b.len() >= 2 && b[0] == 0x02 && b[b.len() - 1] == 0x03).then(|| &b[1..b.len() - 1])
        }
        RecFraming::B => {
            if b.len() < 9 || b[..4] != [2, 2, 2, 2] {
                return None;
            }
            let n = u32::from_be_bytes([b[4], b[5], b[6], b[7]]) as usize;
            (b.len() == n + 9).then(|| &b[8..8 + n])
        }
    }
}

fn command_of(p: &[u8]) -> Option<(&[u8], &[u8])> {
    let kind = p.get(..3)?;
    if kind == b"sFA" {
        return Some((kind, &[]));
    }
    let rest = p.get(4..)?;
    let end = rest.iter().position(|&b| b == b' ').unwrap_or(rest.len());
    Some((kind, &rest[..end]))
}

/// The answer kind for a request kind (`sRN` → `sRA`, …).
fn answer_kind(req: &[u8]) -> Option<&'static [u8]> {
    Some(match req {
        b"sRN" => b"sRA",
        b"sWN" => b"sWA",
        b"sMN" => b"sAN",
        b"sEN" => b"sEA",
        _ => return None,
    })
}

/// A device recording: frames in both directions, in order.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// All frames.
    pub frames: Vec<RecordedFrame>,
}

impl Recording {
    /// A CoLa-B session start-up made up for a capture that holds the scan stream alone:
    /// `SetAccessMode`, `FirmwareVersion` (answered with `firmware`), `LMCstartmeas`, `Run`
    /// and the `LMDscandata` subscription, each request followed by the device's answer, all
    /// at t = 0 and flagged `synthesized`.
    ///
    /// # Errors
    /// `firmware` too long for a CoLa-B frame.
    pub fn synthesized_b_startup(
        firmware: &[u8],
    ) -> Result<Vec<RecordedFrame>, crate::wire::cola::Error> {
        let len = u16::try_from(firmware.len()).map_err(|_| crate::wire::cola::Error::BadFrame)?;
        let version = [&b"sRA FirmwareVersion "[..], &len.to_be_bytes(), firmware].concat();
        let exchange: [(&[u8], &[u8]); 5] = [
            (b"sMN SetAccessMode", b"sAN SetAccessMode \x01"),
            (b"sRN FirmwareVersion", &version),
            (b"sMN LMCstartmeas", b"sAN LMCstartmeas \x00"),
            (b"sMN Run", b"sAN Run \x01"),
            (b"sEN LMDscandata", b"sEA LMDscandata \x01"),
        ];
        let frame = |from_device: bool, payload: &[u8]| {
            let mut bytes = vec![0u8; payload.len() + 9];
            let n =
                crate::wire::cola::emit_frame(crate::wire::cola::Framing::B, payload, &mut bytes)?;
            bytes.truncate(n);
            Ok(RecordedFrame {
                t_s: 0.0,
                framing: RecFraming::B,
                from_device,
                bytes,
                synthesized: true,
            })
        };
        let mut frames = Vec::with_capacity(2 * exchange.len());
        for (request, answer) in exchange {
            frames.push(frame(false, request)?);
            frames.push(frame(true, answer)?);
        }
        Ok(frames)
    }

    /// Reads a `*.telegrams.txt` file.
    ///
    /// # Errors
    /// The file cannot be read, or a line is malformed (bad framing letter, direction or hex).
    pub fn load_telegrams_txt(path: &Path) -> std::io::Result<Self> {
        let text = std::fs::read_to_string(path)?;
        let bad = |n: usize| {
            std::io::Error::new(
                ErrorKind::InvalidData,
                format!("{}:{n}: malformed line", path.display()),
            )
        };
        let mut frames = Vec::new();
        for (n, line) in text.lines().enumerate() {
            if line.starts_with('#') || line.trim().is_empty() {
                continue;
            }
            let mut it = line.split(' ');
            let (Some(t), Some(f), Some(d), Some(h)) = (it.next(), it.next(), it.next(), it.next())
            else {
                return Err(bad(n + 1));
            };
            let t_s: f64 = t.parse().map_err(|_| bad(n + 1))?;
            let framing = match f {
                "A" => RecFraming::A,
                "B" => RecFraming::B,
                _ => return Err(bad(n + 1)),
            };
            let from_device = match d {
                "D>H" => true,
                "H>D" => false,
                _ => return Err(bad(n + 1)),
            };
            let bytes = decode_hex(h).ok_or_else(|| bad(n + 1))?;
            frames.push(RecordedFrame {
                t_s,
                framing,
                from_device,
                bytes,
                synthesized: false,
            });
        }
        Ok(Self { frames })
    }

    /// A CoLa-A session around one real CoLa-A `sSN LMDscandata` telegram (there is no
    /// recorded CoLa-A start-up): synthesized answers to the driver's start-up requests, then
    /// `copies` copies of the telegram, copy `k` with telegram and scan counters (tokens 7
    /// and 8) raised by `k`, every other byte as recorded, `interval_s` apart.
    ///
    /// # Errors
    /// The telegram is not a CoLa-A frame with at least nine tokens of hex counters.
    pub fn cola_a_from_telegram(
        telegram: &[u8],
        copies: usize,
        interval_s: f64,
    ) -> std::io::Result<Self> {
        let bad =
            || std::io::Error::new(ErrorKind::InvalidData, "not a CoLa-A LMDscandata telegram");
        let p = payload_of(RecFraming::A, telegram).ok_or_else(bad)?;
        let mut frames = Vec::new();
        let syn = |t: f64, from_device: bool, text: &str| RecordedFrame {
            t_s: t,
            framing: RecFraming::A,
            from_device,
            bytes: [&[0x02u8][..], text.as_bytes(), &[0x03]].concat(),
            synthesized: true,
        };
        for (req, ans) in [
            ("sMN SetAccessMode 03 F4724744", "sAN SetAccessMode 1"),
            ("sRN FirmwareVersion", "sRA FirmwareVersion 5 V1.00"),
            ("sRN DeviceIdent", "sRA DeviceIdent 8 MRS1xxxx 8 1.0.0.0R"),
            ("sMN LMCstartmeas", "sAN LMCstartmeas 0"),
            ("sMN Run", "sAN Run 1"),
            ("sEN LMDscandata 1", "sEA LMDscandata 1"),
        ] {
            frames.push(syn(0.0, false, req));
            frames.push(syn(0.0, true, ans));
        }
        let tokens: Vec<&[u8]> = p.split(|&b| b == b' ').collect();
        if tokens.len() < 9 || tokens[0] != b"sSN" || tokens[1] != b"LMDscandata" {
            return Err(bad());
        }
        let hex = |t: &[u8]| {
            core::str::from_utf8(t)
                .ok()
                .and_then(|s| u32::from_str_radix(s, 16).ok())
        };
        let (tc, sc) = (
            hex(tokens[7]).ok_or_else(bad)?,
            hex(tokens[8]).ok_or_else(bad)?,
        );
        for k in 0..copies {
            let mut out = vec![0x02u8];
            for (i, t) in tokens.iter().enumerate() {
                if i > 0 {
                    out.push(b' ');
                }
                match i {
                    7 => {
                        out.extend_from_slice(format!("{:X}", (tc + k as u32) & 0xFFFF).as_bytes())
                    }
                    8 => {
                        out.extend_from_slice(format!("{:X}", (sc + k as u32) & 0xFFFF).as_bytes())
                    }
                    _ => out.extend_from_slice(t),
                }
            }
            out.push(0x03);
            frames.push(RecordedFrame {
                t_s: 0.1 + k as f64 * interval_s,
                framing: RecFraming::A,
                from_device: true,
                bytes: out,
                synthesized: k > 0,
            });
        }
        Ok(Self { frames })
    }

    /// Indices of the recorded `sSN LMDscandata` frames sent after the subscription.
    pub fn scan_indices(&self) -> Vec<usize> {
        self.frames
            .iter()
            .enumerate()
            .filter(|(_, f)| f.from_device && f.command() == Some((b"sSN", b"LMDscandata")))
            .map(|(i, _)| i)
            .collect()
    }

    /// The recorded answer to a request `payload`: (frame index, exact match).
    fn answer_for(&self, payload: &[u8]) -> Option<(usize, bool)> {
        let (kind, name) = command_of(payload)?;
        let want = answer_kind(kind)?;
        let reply_after = |i: usize| {
            self.frames[i + 1..]
                .iter()
                .position(|f| {
                    f.from_device
                        && match f.command() {
                            Some((k, n)) => (k == want && n == name) || k == b"sFA",
                            None => false,
                        }
                })
                .map(|p| i + 1 + p)
        };
        let requests = || {
            self.frames
                .iter()
                .enumerate()
                .filter(|(_, f)| !f.from_device)
        };
        for (i, f) in requests() {
            if f.payload() == payload {
                if let Some(r) = reply_after(i) {
                    return Some((r, true));
                }
            }
        }
        for (i, f) in requests() {
            if f.command() == Some((kind, name)) {
                if let Some(r) = reply_after(i) {
                    return Some((r, false));
                }
            }
        }
        None
    }
}

fn decode_hex(h: &str) -> Option<Vec<u8>> {
    if !h.len().is_multiple_of(2) {
        return None;
    }
    (0..h.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(h.get(i..i + 2)?, 16).ok())
        .collect()
}

/// Emulator settings.
#[derive(Debug, Clone, Copy)]
pub struct ColaEmuConfig {
    /// Recorded time × this = replay time (1.0 real time, 0.1 ten times faster, 0 as fast
    /// as the client reads).
    pub time_scale: f64,
    /// Times the recorded scans are sent (1 = once; more loops the scan list, the timeline
    /// continuing with the recording's mean scan period and, in CoLa-B, the counters and
    /// device times continuing too: see [`continue_lap`]).
    pub repeat: u32,
}

impl Default for ColaEmuConfig {
    fn default() -> Self {
        Self {
            time_scale: 0.1,
            repeat: 1,
        }
    }
}

/// Faults to inject while the emulator runs.
#[derive(Debug, Default)]
pub struct ColaFaults {
    /// Close the connection after this many more scans (0 = off; fires once).
    pub drop_after_scans: AtomicU32,
    /// Stop sending (connection stays open) after this many more scans (0 = off), until the
    /// next connection.
    pub stall_after_scans: AtomicU32,
    /// Refuse connections while set (accept and close at once).
    pub refuse: AtomicBool,
}

/// What the emulator did.
#[derive(Debug, Default)]
pub struct ColaEmuStats {
    /// Connections accepted (and served).
    pub connections: AtomicU64,
    /// Requests answered with the reply to the byte-identical recorded request.
    pub exact: AtomicU64,
    /// Requests answered with the reply to a recorded request of the same name.
    pub by_name: AtomicU64,
    /// Requests the recording has no answer for (answered with a synthesized `sFA 3`).
    pub unknown: AtomicU64,
    /// Answers sent that were synthesized, not recorded.
    pub synthesized_sent: AtomicU64,
    /// Scan frames sent.
    pub scans_sent: AtomicU64,
    /// Position of the next scan to send (carries over between connections).
    pub cursor: AtomicUsize,
    /// When each connection refused under [`ColaFaults::refuse`] arrived.
    pub refused_at: Mutex<Vec<Instant>>,
}

/// A running emulator on `127.0.0.1:<ephemeral>`.
#[derive(Debug)]
pub struct ColaEmulator {
    addr: SocketAddr,
    /// Faults to inject.
    pub faults: Arc<ColaFaults>,
    /// What it did.
    pub stats: Arc<ColaEmuStats>,
    /// Payload of every request received, in order (for assertions).
    pub requests: Arc<Mutex<Vec<Vec<u8>>>>,
    // Stopped and joined when the emulator is dropped.
    _worker: Worker<()>,
}

impl ColaEmulator {
    /// Binds an ephemeral loopback port and starts serving `rec`.
    ///
    /// # Errors
    /// Binding or spawning fails.
    pub fn start(rec: Recording, cfg: ColaEmuConfig) -> std::io::Result<Self> {
        Self::start_on(SocketAddr::from(([127, 0, 0, 1], 0)), rec, cfg)
    }

    /// As [`ColaEmulator::start`], listening on `addr` (port 0: an ephemeral one).
    ///
    /// # Errors
    /// Binding (e.g. the port is taken) or spawning fails.
    pub fn start_on(addr: SocketAddr, rec: Recording, cfg: ColaEmuConfig) -> std::io::Result<Self> {
        let listener = TcpListener::bind(addr)?;
        listener.set_nonblocking(true)?;
        let addr = listener.local_addr()?;
        let faults = Arc::new(ColaFaults::default());
        let stats = Arc::new(ColaEmuStats::default());
        let requests = Arc::new(Mutex::new(Vec::new()));
        let server = Server {
            rec: Arc::new(rec),
            cfg,
            faults: Arc::clone(&faults),
            stats: Arc::clone(&stats),
            requests: Arc::clone(&requests),
        };
        let worker = Worker::spawn("cola-emulator".into(), move |stop| {
            server.run(&listener, stop)
        })?;
        Ok(Self {
            addr,
            faults,
            stats,
            requests,
            _worker: worker,
        })
    }

    /// The address to connect to.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }
}

struct Server {
    rec: Arc<Recording>,
    cfg: ColaEmuConfig,
    faults: Arc<ColaFaults>,
    stats: Arc<ColaEmuStats>,
    requests: Arc<Mutex<Vec<Vec<u8>>>>,
}

impl Server {
    fn run(&self, listener: &TcpListener, stop: &AtomicBool) {
        let scans = self.rec.scan_indices();
        while !stop.load(Ordering::Relaxed) {
            match listener.accept() {
                Ok((sock, _)) => {
                    if self.faults.refuse.load(Ordering::Relaxed) {
                        drop(sock);
                        self.stats
                            .refused_at
                            .lock()
                            .map(|mut v| v.push(Instant::now()))
                            .ok();
                        continue;
                    }
                    self.stats.connections.fetch_add(1, Ordering::Relaxed);
                    let _ = self.serve(sock, &scans, stop);
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => {
                    std::thread::sleep(Duration::from_millis(2))
                }
                Err(_) => std::thread::sleep(Duration::from_millis(2)),
            }
        }
    }

    /// Recorded time of scan number `p` of the (repeated) scan list.
    fn timeline(&self, scans: &[usize], p: usize) -> f64 {
        let n = scans.len();
        if n == 0 {
            return 0.0;
        }
        let t = |k: usize| self.rec.frames[scans[k]].t_s;
        let span = t(n - 1) - t(0);
        let period = if n > 1 {
            span + span / (n - 1) as f64
        } else {
            0.0
        };
        (p / n) as f64 * period + t(p % n) - t(0)
    }

    fn serve(
        &self,
        mut sock: TcpStream,
        scans: &[usize],
        stop: &AtomicBool,
    ) -> std::io::Result<()> {
        sock.set_nonblocking(false)?;
        sock.set_nodelay(true)?;
        let framing = self.rec.frames.first().map_or(RecFraming::B, |f| f.framing);
        let mut rx: Vec<u8> = Vec::new();
        let mut buf = [0u8; 4096];
        let mut subscribed_at: Option<(Instant, f64)> = None;
        let mut stalled = false;
        // Until the next look at the socket: 1 ms, or less when a scan is due sooner. A
        // socket read timeout would do, but the kernel rounds it up to its tick (4 ms at
        // HZ = 250), and the scans would leave on that grid instead of at their times; the
        // thread sleeps on a high-resolution timer and reads without blocking instead
        // (writes block, as before).
        let mut pause = Duration::from_millis(1);
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(());
            }
            std::thread::sleep(pause);
            pause = Duration::from_millis(1);
            sock.set_nonblocking(true)?;
            let got = sock.read(&mut buf);
            sock.set_nonblocking(false)?;
            match got {
                Ok(0) => return Ok(()),
                Ok(n) => rx.extend_from_slice(&buf[..n]),
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
                Err(e) => return Err(e),
            }
            while let Some(frame) = take_frame(framing, &mut rx) {
                let Some(payload) = payload_of(framing, &frame) else {
                    continue;
                };
                self.requests
                    .lock()
                    .map(|mut r| r.push(payload.to_vec()))
                    .ok();
                match self.rec.answer_for(payload) {
                    Some((i, exact)) => {
                        let f = &self.rec.frames[i];
                        (if exact {
                            &self.stats.exact
                        } else {
                            &self.stats.by_name
                        })
                        .fetch_add(1, Ordering::Relaxed);
                        if f.synthesized {
                            self.stats.synthesized_sent.fetch_add(1, Ordering::Relaxed);
                        }
                        sock.write_all(&f.bytes)?;
                    }
                    None => {
                        self.stats.unknown.fetch_add(1, Ordering::Relaxed);
                        self.stats.synthesized_sent.fetch_add(1, Ordering::Relaxed);
                        let sfa: Vec<u8> = match framing {
                            RecFraming::A => b"\x02sFA 3\x03".to_vec(),
                            RecFraming::B => {
                                let p = b"sFA\x00\x03";
                                let x = p.iter().fold(0u8, |a, &b| a ^ b);
                                [&[2, 2, 2, 2, 0, 0, 0, p.len() as u8][..], p, &[x]].concat()
                            }
                        };
                        sock.write_all(&sfa)?;
                    }
                }
                if command_of(payload) == Some((b"sEN", b"LMDscandata")) {
                    let on = payload.last() == Some(&1) || payload.ends_with(b" 1");
                    let t0 = self.timeline(scans, self.stats.cursor.load(Ordering::Relaxed));
                    subscribed_at = on.then(|| (Instant::now(), t0));
                }
            }
            let Some((start, t0)) = subscribed_at else {
                continue;
            };
            if stalled {
                continue;
            }
            // Send every scan that is due.
            loop {
                let cur = self.stats.cursor.load(Ordering::Relaxed);
                if scans.is_empty() || cur >= scans.len() * self.cfg.repeat.max(1) as usize {
                    break;
                }
                let f = &self.rec.frames[scans[cur % scans.len()]];
                let t = self.timeline(scans, cur);
                let due = Duration::from_secs_f64(((t - t0) * self.cfg.time_scale).max(0.0));
                let elapsed = start.elapsed();
                if elapsed < due {
                    pause = pause.min(due - elapsed);
                    break;
                }
                let lap = cur / scans.len();
                if lap == 0 {
                    sock.write_all(&f.bytes)?;
                } else {
                    let period_s = self.timeline(scans, scans.len());
                    sock.write_all(&continue_lap(f, lap, scans.len(), period_s))?;
                }
                if f.synthesized {
                    self.stats.synthesized_sent.fetch_add(1, Ordering::Relaxed);
                }
                self.stats.cursor.store(cur + 1, Ordering::Relaxed);
                self.stats.scans_sent.fetch_add(1, Ordering::Relaxed);
                if countdown(&self.faults.drop_after_scans) {
                    return Ok(()); // closes the socket
                }
                if countdown(&self.faults.stall_after_scans) {
                    stalled = true;
                    break;
                }
            }
        }
    }
}

/// Scan `f` as sent in loop `lap` (> 0) of a scan list of `n` scans `period_s` long: as a
/// real device keeps counting, a CoLa-B telegram's telegram and scan counters are raised by
/// `lap × n` and its two device times (µs since start-up, of transmission) by
/// `lap × period_s`, wrapping as the device's would, and its checksum recomputed. Other
/// frames (CoLa-A, too short) are sent as recorded.
pub fn continue_lap(f: &RecordedFrame, lap: usize, n: usize, period_s: f64) -> Vec<u8> {
    let mut b = f.bytes.clone();
    // STX×4, length u32, "sSN LMDscandata " (16), version, device number, serial (4),
    // status (2), telegram counter u16 @34, scan counter u16 @36, times u32 @38 and @42.
    if f.framing != RecFraming::B || b.len() < 47 || !b[8..].starts_with(b"sSN LMDscandata ") {
        return b;
    }
    let dn = (lap.wrapping_mul(n) & 0xFFFF) as u16;
    for at in [34, 36] {
        let v = u16::from_be_bytes([b[at], b[at + 1]]).wrapping_add(dn);
        b[at..at + 2].copy_from_slice(&v.to_be_bytes());
    }
    let dt = ((lap as f64 * period_s * 1e6).round() as u64 & 0xFFFF_FFFF) as u32;
    for at in [38, 42] {
        let v = u32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]]).wrapping_add(dt);
        b[at..at + 4].copy_from_slice(&v.to_be_bytes());
    }
    let last = b.len() - 1;
    b[last] = b[8..last].iter().fold(0u8, |a, x| a ^ x);
    b
}

/// Decrements a non-zero counter; true when it reaches zero now.
fn countdown(c: &AtomicU32) -> bool {
    let v = c.load(Ordering::Relaxed);
    if v == 0 {
        return false;
    }
    c.store(v - 1, Ordering::Relaxed);
    v == 1
}

/// Cuts the first complete frame out of `rx` (dropping garbage before it).
fn take_frame(framing: RecFraming, rx: &mut Vec<u8>) -> Option<Vec<u8>> {
    match framing {
        RecFraming::A => {
            let s = rx.iter().position(|&b| b == 0x02)?;
            let e = rx[s..].iter().position(|&b| b == 0x03)? + s;
            let f = rx[s..=e].to_vec();
            rx.drain(..=e);
            Some(f)
        }
        RecFraming::B => {
            let s = rx.windows(4).position(|w| w == [2, 2, 2, 2])?;
            rx.drain(..s);
            if rx.len() < 8 {
                return None;
            }
            let n = u32::from_be_bytes([rx[4], rx[5], rx[6], rx[7]]) as usize + 9;
            if rx.len() < n {
                return None;
            }
            Some(rx.drain(..n).collect())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn payload_and_command_of_both_framings() {
        let good = decode_hex("0202020200000011734541204c4d447363616e6461746120013c").unwrap();
        // One byte short of its declared length: refused.
        assert_eq!(payload_of(RecFraming::B, &good[..good.len() - 1]), None);
        assert_eq!(
            command_of(payload_of(RecFraming::B, &good).unwrap()),
            Some((&b"sEA"[..], &b"LMDscandata"[..]))
        );
        assert_eq!(command_of(b"sFA\x00\x03"), Some((&b"sFA"[..], &b""[..])));
        assert_eq!(
            payload_of(RecFraming::A, b"\x02sMN Run\x03"),
            Some(&b"sMN Run"[..])
        );
    }

    #[test]
    fn frames_are_cut_from_a_split_stream() {
        let mut rx = b"xx\x02sMN Run\x03\x02sRN Fi".to_vec();
        assert_eq!(
            take_frame(RecFraming::A, &mut rx),
            Some(b"\x02sMN Run\x03".to_vec())
        );
        assert_eq!(take_frame(RecFraming::A, &mut rx), None);
        rx.extend_from_slice(b"rmwareVersion\x03");
        assert_eq!(
            take_frame(RecFraming::A, &mut rx),
            Some(b"\x02sRN FirmwareVersion\x03".to_vec())
        );
    }

    #[test]
    fn cola_a_session_rewrites_only_the_counters() {
        let t = b"\x02sSN LMDscandata 1 0 107FA24 0 0 3FB0 3FB0 9B6285F9 rest of it\x03";
        let r = Recording::cola_a_from_telegram(t, 3, 0.02).unwrap();
        let s = r.scan_indices();
        assert_eq!(s.len(), 3);
        assert_eq!(r.frames[s[0]].bytes, t.to_vec());
        assert_eq!(
            r.frames[s[2]].bytes,
            b"\x02sSN LMDscandata 1 0 107FA24 0 0 3FB2 3FB2 9B6285F9 rest of it\x03".to_vec()
        );
        assert_eq!(r.answer_for(b"sMN Run"), Some((9, true)));
        assert_eq!(r.answer_for(b"sRN Nothing"), None);
    }
}
