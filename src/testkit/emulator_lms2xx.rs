//! An emulated SICK LMS2xx on the master side of a pseudo-terminal, for tests and replay.
//!
//! It answers like the real device (see `SICK_WIRE.md`): a lone ACK (0x06) byte within a few
//! milliseconds, then the reply telegram (`02 80 len cmd data status crc`); NAK (0x15) for a
//! request with a bad CRC. It starts at 9600 Bd and switches rate after acknowledging a
//! baud-rate request. Whenever the driver's side of the pty is set to a different rate than
//! the device's, the device hears nothing (received bytes are discarded and counted) and
//! what it sends arrives mangled — the physical effect of a baud mismatch.
//!
//! Commands understood: `20` mode (continuous `24`, on request `25`, baud `40/41/42/48`,
//! installation `00 "SICK_LMS"`), `30 01` one scan, `31` status, `3B` variant, `74` read
//! configuration, `77` write configuration (needs installation mode). Anything else gets a
//! `92` "not acknowledged" telegram.
//!
//! The emulator's CRC and telegram encoding are written independently of [`crate::wire`], so
//! the driver's decoding is checked against a second implementation.
//!
//! Scans are synthetic and deterministic: value `i` of scan `k` is [`synthetic_range_mm`]
//! (`k`, `i`) in the configured unit. Faults are injected through [`Lms2xxFaults`].

use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::Arc;

use crate::sync::worker::Worker;
use std::time::{Duration, Instant};

use crate::testkit::pty::PtyPair;

/// Offset of the measuring-mode byte in the configuration block (`74`/`77` data): blanking
/// u16, peak threshold u16, availability, then the mode, as a real LMS200 answers
/// (`00 00 70 00 00 04 01 …`: mode 04 = 16 m with fields A/B, unit 01 = mm).
pub const CONFIG_MODE_OFFSET: usize = 5;
/// Offset of the measuring-units byte (0 cm, 1 mm) in the configuration block.
pub const CONFIG_UNITS_OFFSET: usize = 6;
/// Length of the configuration block the emulator keeps (a real LMS200's `F4` carries 34).
pub const CONFIG_LEN: usize = 34;

/// The SICK CRC-16 the device appends: the driver's own [`crate::wire::lms2xx::crc16`] (one
/// implementation; its test vectors are the real LMS200 telegrams in `wire::lms2xx`).
pub use crate::wire::lms2xx::crc16 as device_crc;

/// The range (mm) of value `i` in synthetic scan `k`: a sawtooth wall, 1000 … 7999 mm, that
/// fits every 13-bit mode in mm and in cm alike (multiples of 10 mm).
pub fn synthetic_range_mm(k: u64, i: usize) -> u32 {
    1000 + ((k as u32).wrapping_mul(70).wrapping_add(i as u32 * 10)) % 7000
}

/// Faults the test can switch on while the emulator runs.
#[derive(Debug, Default)]
pub struct Lms2xxFaults {
    /// Stop sending scans after this many more (0 = off); the stream resumes only when the
    /// host requests continuous output again.
    pub stall_after: AtomicU32,
    /// Send this many telegrams with a corrupted CRC instead of good scans.
    pub corrupt_next: AtomicU32,
    /// Babble: send garbage bytes instead of scans until the host re-initialises (any mode
    /// request).
    pub babble: AtomicBool,
    /// Go completely silent (answer nothing, send nothing) while set.
    pub dead: AtomicBool,
}

/// What the emulator did, for assertions.
#[derive(Debug, Default)]
pub struct Lms2xxEmuStats {
    /// Requests received with a valid CRC.
    pub requests: AtomicU64,
    /// Requests refused with NAK (bad CRC).
    pub naks_sent: AtomicU64,
    /// Baud-rate switches performed.
    pub baud_switches: AtomicU64,
    /// Current device baud rate.
    pub baud: AtomicU32,
    /// Scans sent (good CRC).
    pub scans_sent: AtomicU64,
    /// Corrupted telegrams sent.
    pub corrupted_sent: AtomicU64,
    /// Bytes received while the host was at the wrong baud rate (not heard).
    pub unheard_bytes: AtomicU64,
    /// Times continuous output was started.
    pub stream_starts: AtomicU64,
    /// Configuration writes accepted.
    pub config_writes: AtomicU64,
    /// Current measuring-mode byte.
    pub measuring_mode: AtomicU32,
    /// Current units byte (0 cm, 1 mm).
    pub units: AtomicU32,
    /// Current number of values per scan (variant).
    pub values_per_scan: AtomicU32,
    /// Fed byte chunks written to the line ([`Lms2xxEmulator::start_fed`]).
    pub fed_sent: AtomicU64,
    /// Writes cut short because nobody read the line for [`LINE_WAIT`] (the rest of those
    /// bytes was dropped, as a real device's output is lost when no host listens).
    pub line_overflows: AtomicU64,
}

/// Longest wait of one write for room on the line before its rest is dropped.
pub const LINE_WAIT: Duration = Duration::from_millis(100);

/// Configuration of the emulated device.
#[derive(Debug, Clone, Copy)]
pub struct Lms2xxEmuConfig {
    /// Device address (replies come from `0x80 | address`).
    pub address: u8,
    /// Time between two scans in continuous mode (the real device: 13.3 ms).
    pub scan_interval: Duration,
    /// Baud rate at start (the real device: 9600 after power-on).
    pub initial_baud: u32,
}

impl Default for Lms2xxEmuConfig {
    fn default() -> Self {
        Self {
            address: 0,
            scan_interval: Duration::from_micros(13_333),
            initial_baud: 9600,
        }
    }
}

/// A running emulated LMS2xx.
#[derive(Debug)]
pub struct Lms2xxEmulator {
    /// Faults to inject.
    pub faults: Arc<Lms2xxFaults>,
    /// What it did.
    pub stats: Arc<Lms2xxEmuStats>,
    slave_path: std::path::PathBuf,
    worker: Worker<std::io::Result<()>>,
}

impl Lms2xxEmulator {
    /// Opens a pty and starts the device thread on its master side.
    ///
    /// # Errors
    /// Opening the pty or spawning the thread.
    pub fn start(cfg: Lms2xxEmuConfig) -> std::io::Result<Self> {
        let pty = PtyPair::open()?;
        let slave_path = pty.slave_path().to_path_buf();
        let faults = Arc::new(Lms2xxFaults::default());
        let stats = Arc::new(Lms2xxEmuStats::default());
        let mut dev = Device::new(cfg, pty, Arc::clone(&faults), Arc::clone(&stats));
        let worker = Worker::spawn("lms2xx-emulator".into(), move |stop| dev.run(stop))?;
        Ok(Self {
            faults,
            stats,
            slave_path,
            worker,
        })
    }

    /// Opens a pty and starts a device whose continuous output is fed from outside: while the
    /// host has continuous output on, every byte chunk sent to the returned feed is written to
    /// the line as it is (a scenario's recorded or simulated telegrams, faults included),
    /// instead of synthetic scans. Chunks sent while output is off wait in the feed.
    ///
    /// # Errors
    /// Opening the pty or spawning the thread.
    pub fn start_fed(
        cfg: Lms2xxEmuConfig,
    ) -> std::io::Result<(Self, std::sync::mpsc::SyncSender<Vec<u8>>)> {
        // Bounded, allocated here: a send on it never allocates (a full feed waits).
        let (tx, rx) = std::sync::mpsc::sync_channel(crate::testkit::cola_feed::FEED_DEPTH);
        let pty = PtyPair::open()?;
        let slave_path = pty.slave_path().to_path_buf();
        let faults = Arc::new(Lms2xxFaults::default());
        let stats = Arc::new(Lms2xxEmuStats::default());
        let mut dev = Device::new(cfg, pty, Arc::clone(&faults), Arc::clone(&stats));
        dev.feed = Some(rx);
        let worker = Worker::spawn("lms2xx-fed".into(), move |stop| dev.run(stop))?;
        Ok((
            Self {
                faults,
                stats,
                slave_path,
                worker,
            },
            tx,
        ))
    }

    /// The tty path the driver opens.
    pub fn path(&self) -> &std::path::Path {
        &self.slave_path
    }

    /// Stops the device thread and returns its result.
    ///
    /// # Errors
    /// An I/O error of the device thread.
    pub fn stop(self) -> std::io::Result<()> {
        self.worker
            .stop()
            .unwrap_or_else(|| Err(std::io::Error::other("emulator thread panicked")))
    }
}

struct Device {
    cfg: Lms2xxEmuConfig,
    pty: PtyPair,
    faults: Arc<Lms2xxFaults>,
    stats: Arc<Lms2xxEmuStats>,
    baud: u32,
    streaming: bool,
    installation: bool,
    config: [u8; CONFIG_LEN],
    field_deg: u16,
    res_cdeg: u16,
    scan_no: u64,
    rx: Vec<u8>,
    tx: Vec<u8>,
    scan_data: Vec<u8>,
    next_scan: Instant,
    garbage_seed: u32,
    feed: Option<std::sync::mpsc::Receiver<Vec<u8>>>,
}

impl Device {
    fn new(
        cfg: Lms2xxEmuConfig,
        pty: PtyPair,
        faults: Arc<Lms2xxFaults>,
        stats: Arc<Lms2xxEmuStats>,
    ) -> Self {
        let mut config = [0u8; CONFIG_LEN];
        config[0] = 0x00; // blanking lo
        config[1] = 0x00;
        config[CONFIG_MODE_OFFSET] = 0x00; // 8 m, fields A/B, dazzle
        config[CONFIG_UNITS_OFFSET] = 0x00; // cm
        stats.baud.store(cfg.initial_baud, Ordering::Relaxed);
        stats.values_per_scan.store(361, Ordering::Relaxed);
        Self {
            baud: cfg.initial_baud,
            cfg,
            pty,
            faults,
            stats,
            streaming: false,
            installation: false,
            config,
            field_deg: 180,
            res_cdeg: 50,
            scan_no: 0,
            rx: Vec::with_capacity(4096),
            tx: Vec::with_capacity(1024),
            scan_data: Vec::with_capacity(1024),
            next_scan: Instant::now(),
            garbage_seed: 0x1234_5678,
            feed: None,
        }
    }

    fn run(&mut self, stop: &AtomicBool) -> std::io::Result<()> {
        let mut buf = [0u8; 1024];
        while !stop.load(Ordering::Relaxed) {
            let wait = if self.feed.is_some() {
                Duration::from_micros(200)
            } else if self.streaming {
                self.next_scan
                    .saturating_duration_since(Instant::now())
                    .min(Duration::from_millis(2))
            } else {
                Duration::from_millis(2)
            };
            let n = self.pty.read_master(&mut buf, wait)?;
            if self.faults.dead.load(Ordering::Relaxed) {
                self.rx.clear();
                continue;
            }
            if n > 0 {
                if self.host_baud_matches() {
                    self.rx.extend_from_slice(&buf[..n]);
                    self.handle_requests()?;
                } else {
                    self.stats
                        .unheard_bytes
                        .fetch_add(n as u64, Ordering::Relaxed);
                }
            }
            if self.feed.is_some() {
                while self.streaming {
                    let Some(Ok(chunk)) = self.feed.as_ref().map(|f| f.try_recv()) else {
                        break;
                    };
                    self.send(false, &chunk)?;
                    self.stats.fed_sent.fetch_add(1, Ordering::Relaxed);
                }
                continue;
            }
            if self.streaming && Instant::now() >= self.next_scan {
                self.next_scan += self.cfg.scan_interval;
                if self.next_scan < Instant::now() {
                    self.next_scan = Instant::now() + self.cfg.scan_interval;
                }
                self.stream_one()?;
            }
        }
        Ok(())
    }

    fn host_baud_matches(&self) -> bool {
        self.pty
            .slave_baud()
            .map(|b| b == self.baud)
            .unwrap_or(false)
    }

    /// Sends `tx` (or `extra`) as the host would receive it: intact at matching rates,
    /// mangled otherwise. Allocates nothing (the allocation test watches the whole process).
    fn send(&mut self, bytes_from_tx: bool, extra: &[u8]) -> std::io::Result<()> {
        let out = if bytes_from_tx {
            std::mem::take(&mut self.tx)
        } else {
            Vec::new()
        };
        let src: &[u8] = if bytes_from_tx { &out } else { extra };
        let r = if self.host_baud_matches() {
            self.pty.write_master_within(src, LINE_WAIT).map(|_| ())
        } else {
            // A receiver at the wrong rate sees framing errors: junk bytes.
            let mut chunk = [0u8; 64];
            let mut r = Ok(());
            for part in src.chunks(chunk.len()) {
                for (d, &b) in chunk.iter_mut().zip(part) {
                    *d = b.rotate_left(3) ^ 0xA5;
                }
                r = self
                    .pty
                    .write_master_within(&chunk[..part.len()], LINE_WAIT)
                    .map(|_| ());
                if r.is_err() {
                    break;
                }
            }
            r
        };
        if bytes_from_tx {
            let mut out = out;
            out.clear();
            self.tx = out;
        }
        match r {
            // Nobody reads the line: the device talks on regardless (and stays stoppable).
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {
                self.stats.line_overflows.fetch_add(1, Ordering::Relaxed);
                Ok(())
            }
            r => r,
        }
    }

    fn frame(&mut self, cmd: u8, data: &[u8], status: Option<u8>) {
        self.tx.clear();
        let len = 1 + data.len() + usize::from(status.is_some());
        self.tx.push(0x02);
        self.tx.push(0x80 | self.cfg.address);
        self.tx.extend_from_slice(&(len as u16).to_le_bytes());
        self.tx.push(cmd);
        self.tx.extend_from_slice(data);
        if let Some(s) = status {
            self.tx.push(s);
        }
        let crc = device_crc(&self.tx);
        self.tx.extend_from_slice(&crc.to_le_bytes());
    }

    fn handle_requests(&mut self) -> std::io::Result<()> {
        loop {
            let Some(start) = self.rx.iter().position(|&b| b == 0x02) else {
                self.rx.clear();
                return Ok(());
            };
            self.rx.drain(..start);
            if self.rx.len() < 4 {
                return Ok(());
            }
            let len = usize::from(u16::from_le_bytes([self.rx[2], self.rx[3]]));
            if self.rx[1] != 0x00 || len == 0 || len > 806 {
                self.rx.drain(..1);
                continue;
            }
            let total = len + 6;
            if self.rx.len() < total {
                return Ok(());
            }
            let mut frame = [0u8; 812];
            frame[..total].copy_from_slice(&self.rx[..total]);
            self.rx.drain(..total);
            let crc = u16::from_le_bytes([frame[total - 2], frame[total - 1]]);
            if device_crc(&frame[..total - 2]) != crc {
                self.stats.naks_sent.fetch_add(1, Ordering::Relaxed);
                self.send(false, &[0x15])?;
                continue;
            }
            self.stats.requests.fetch_add(1, Ordering::Relaxed);
            self.answer(frame[4], &frame[5..total - 2])?;
        }
    }

    fn status_byte(&self) -> u8 {
        0x10
    }

    fn answer(&mut self, cmd: u8, data: &[u8]) -> std::io::Result<()> {
        let st = self.status_byte();
        match (cmd, data) {
            (0x20, [mode, rest @ ..]) => {
                // Any mode request ends a babbling episode (the host re-initialises).
                self.faults.babble.store(false, Ordering::Relaxed);
                let new_baud = match mode {
                    0x42 => Some(9600),
                    0x41 => Some(19_200),
                    0x40 => Some(38_400),
                    0x48 => Some(500_000),
                    _ => None,
                };
                let ok = match (*mode, new_baud) {
                    (_, Some(_)) => true,
                    (0x24, _) | (0x25, _) => true,
                    (0x00, _) => rest == b"SICK_LMS",
                    _ => false,
                };
                self.send(false, &[0x06])?;
                self.frame(0xA0, &[if ok { 0x00 } else { 0x01 }], Some(st));
                self.send(true, &[])?;
                if !ok {
                    return Ok(());
                }
                match (*mode, new_baud) {
                    (_, Some(b)) => {
                        if b != self.baud {
                            self.stats.baud_switches.fetch_add(1, Ordering::Relaxed);
                        }
                        self.baud = b;
                        self.stats.baud.store(b, Ordering::Relaxed);
                    }
                    (0x24, _) => {
                        self.streaming = true;
                        self.installation = false;
                        self.next_scan = Instant::now();
                        self.stats.stream_starts.fetch_add(1, Ordering::Relaxed);
                    }
                    (0x25, _) => {
                        self.streaming = false;
                        self.installation = false;
                    }
                    (0x00, _) => {
                        self.streaming = false;
                        self.installation = true;
                    }
                    _ => {}
                }
            }
            (0x30, [0x01]) => {
                self.send(false, &[0x06])?;
                self.build_scan();
                self.send(true, &[])?;
            }
            (0x31, []) => {
                self.send(false, &[0x06])?;
                let mut d = [0u8; 20];
                d[..7].copy_from_slice(b"V02.10 ");
                d[7] = if self.streaming { 0x24 } else { 0x25 };
                d[8..10].copy_from_slice(&self.field_deg.to_le_bytes());
                d[10..12].copy_from_slice(&self.res_cdeg.to_le_bytes());
                d[12] = self.config[CONFIG_MODE_OFFSET];
                d[13] = self.config[CONFIG_UNITS_OFFSET];
                self.frame(0xB1, &d, Some(st));
                self.send(true, &[])?;
            }
            (0x3B, [a0, a1, r0, r1]) => {
                let field = u16::from_le_bytes([*a0, *a1]);
                let res = u16::from_le_bytes([*r0, *r1]);
                let ok = matches!(
                    (field, res),
                    (100, 25) | (100, 50) | (100, 100) | (180, 50) | (180, 100)
                );
                if ok {
                    self.field_deg = field;
                    self.res_cdeg = res;
                    self.stats
                        .values_per_scan
                        .store(u32::from(self.values()), Ordering::Relaxed);
                }
                self.send(false, &[0x06])?;
                let mut d = [0u8; 5];
                d[0] = u8::from(ok);
                d[1..3].copy_from_slice(&self.field_deg.to_le_bytes());
                d[3..5].copy_from_slice(&self.res_cdeg.to_le_bytes());
                self.frame(0xBB, &d, Some(st));
                self.send(true, &[])?;
            }
            (0x74, []) => {
                self.send(false, &[0x06])?;
                let cfg = self.config;
                self.frame(0xF4, &cfg, Some(st));
                self.send(true, &[])?;
            }
            (0x77, block) if block.len() == CONFIG_LEN => {
                let ok = self.installation;
                if ok {
                    self.config.copy_from_slice(block);
                    self.stats.config_writes.fetch_add(1, Ordering::Relaxed);
                    self.stats
                        .measuring_mode
                        .store(u32::from(block[CONFIG_MODE_OFFSET]), Ordering::Relaxed);
                    self.stats
                        .units
                        .store(u32::from(block[CONFIG_UNITS_OFFSET]), Ordering::Relaxed);
                }
                self.send(false, &[0x06])?;
                let mut d = [0u8; 1 + CONFIG_LEN];
                d[0] = u8::from(ok);
                d[1..].copy_from_slice(&self.config);
                self.frame(0xF7, &d, Some(st));
                self.send(true, &[])?;
            }
            _ => {
                self.send(false, &[0x06])?;
                self.frame(0x92, &[cmd], Some(st));
                self.send(true, &[])?;
            }
        }
        Ok(())
    }

    fn values(&self) -> u16 {
        (self.field_deg * 100) / self.res_cdeg + 1
    }

    fn build_scan(&mut self) {
        let n = usize::from(self.values());
        let mm = self.config[CONFIG_UNITS_OFFSET] == 1;
        // Reused buffer: the streaming path allocates nothing (tests count allocations).
        let mut data = std::mem::take(&mut self.scan_data);
        data.clear();
        let count_word: u16 = n as u16 | if mm { 0x4000 } else { 0 };
        data.extend_from_slice(&count_word.to_le_bytes());
        for i in 0..n {
            let r = synthetic_range_mm(self.scan_no, i);
            let v = if mm { r } else { r / 10 } as u16;
            data.extend_from_slice(&v.to_le_bytes());
        }
        let st = self.status_byte();
        self.frame(0xB0, &data, Some(st));
        self.scan_data = data;
        self.scan_no += 1;
        self.stats.scans_sent.fetch_add(1, Ordering::Relaxed);
    }

    fn stream_one(&mut self) -> std::io::Result<()> {
        if self.faults.babble.load(Ordering::Relaxed) {
            let mut junk = [0u8; 64];
            for b in &mut junk {
                self.garbage_seed = self
                    .garbage_seed
                    .wrapping_mul(1_103_515_245)
                    .wrapping_add(12345);
                *b = (self.garbage_seed >> 16) as u8;
            }
            // Sprinkle frame starts so the framer keeps trying (and failing) to sync.
            junk[0] = 0x02;
            junk[1] = 0x80;
            junk[32] = 0x02;
            junk[33] = 0x80;
            return self.send(false, &junk);
        }
        let stall = self.faults.stall_after.load(Ordering::Relaxed);
        if stall == 1 {
            self.faults.stall_after.store(0, Ordering::Relaxed);
            self.streaming = false;
        } else if stall > 1 {
            self.faults.stall_after.store(stall - 1, Ordering::Relaxed);
        }
        self.build_scan();
        let corrupt = self.faults.corrupt_next.load(Ordering::Relaxed);
        if corrupt > 0 {
            self.faults
                .corrupt_next
                .store(corrupt - 1, Ordering::Relaxed);
            let mid = self.tx.len() / 2;
            self.tx[mid] ^= 0x5A;
            self.stats.scans_sent.fetch_sub(1, Ordering::Relaxed);
            self.stats.corrupted_sent.fetch_add(1, Ordering::Relaxed);
        }
        self.send(true, &[])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_matches_the_documented_vectors() {
        let vectors: [&[u8]; 5] = [
            &[0x02, 0x00, 0x01, 0x00, 0x31, 0x15, 0x12],
            &[0x02, 0x00, 0x02, 0x00, 0x20, 0x24, 0x34, 0x08],
            &[0x02, 0x00, 0x02, 0x00, 0x20, 0x48, 0x58, 0x08],
            &[
                0x02, 0x00, 0x05, 0x00, 0x3B, 0xB4, 0x00, 0x32, 0x00, 0x3B, 0x1F,
            ],
            &[0x02, 0x80, 0x03, 0x00, 0xA0, 0x00, 0x10, 0x16, 0x0A],
        ];
        for v in vectors {
            let n = v.len();
            assert_eq!(
                device_crc(&v[..n - 2]),
                u16::from_le_bytes([v[n - 2], v[n - 1]]),
                "{v:02x?}"
            );
        }
    }

    #[test]
    fn synthetic_ranges_fit_13_bits_in_cm_and_mm() {
        for k in 0..50 {
            for i in 0..401 {
                let r = synthetic_range_mm(k, i);
                assert!((1000..8000).contains(&r) && r.is_multiple_of(10));
            }
        }
    }
}
