//! A recorded LMS2xx session played back on a pty master, as the real device fed it.
//!
//! The session is a run of the device's own telegrams (for instance the LMS200 logs of
//! `shared/data/sick/lms2xx/`): [`Lms2xxReplay`] answers each request the driver sends with
//! an ACK byte and the device's recorded reply to that request (the next unused recorded
//! reply with the reply code `request + 0x80`, the last one again once they are used up), and
//! after "continuous output" (`20 24`) streams the recorded `B0` scans in order, paced at the
//! line's baud rate (10 bits per byte), until they are all sent. It hears the driver only
//! while the pty's baud rate matches its own (9600 at start; a baud request switches it
//! after the reply, as the device does).
//!
//! Only replies the recording lacks are synthesized, and each is counted in
//! [`ReplayStats::synthesized`]: the variant reply `BB` (the logging driver never sent `3B`)
//! and a reply to a request with no recorded answer at all (`92`, not acknowledged). Any
//! extra bytes to inject (for instance a corrupt read) can be placed between two scans.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

use crate::sync::worker::Worker;
use std::time::{Duration, Instant};

use crate::testkit::emulator_lms2xx::device_crc;
use crate::testkit::pty::PtyPair;
use crate::wire::framer::{Event, Framer};
use crate::wire::lms2xx::{Lms2xx, TelegramRepr, MAX_FRAME_LEN};

/// What the replay did.
#[derive(Debug, Default)]
pub struct ReplayStats {
    /// Requests heard (valid CRC, host address).
    pub requests: AtomicU64,
    /// Replies taken from the recording.
    pub recorded_replies: AtomicU64,
    /// Replies the recording lacked and the replay made up.
    pub synthesized: AtomicU64,
    /// Recorded `B0` scans sent.
    pub scans_sent: AtomicU64,
    /// Bytes from the driver heard at the wrong baud rate (ignored).
    pub unheard_bytes: AtomicU64,
    /// The last recorded scan has been sent.
    pub done: AtomicBool,
    /// The replay's current baud rate.
    pub baud: AtomicU64,
}

/// A recorded session split into the parts the replay needs.
#[derive(Debug, Clone, Default)]
pub struct Session {
    /// Recorded replies by reply code, in recording order.
    pub replies: HashMap<u8, Vec<Vec<u8>>>,
    /// Recorded `B0` telegrams, in order.
    pub scans: Vec<Vec<u8>>,
}

impl Session {
    /// Splits a run of recorded telegrams (CRC-valid frames; anything else is skipped).
    pub fn from_telegrams(bytes: &[u8]) -> Self {
        let mut storage = vec![0u8; MAX_FRAME_LEN];
        let mut fr = Framer::<Lms2xx>::new(&mut storage);
        let mut s = Self::default();
        let mut rest = bytes;
        loop {
            let n = fr.push(rest);
            rest = rest.get(n..).unwrap_or(&[]);
            while let Some(ev) = fr.next_event() {
                if let Event::Frame(f) = ev {
                    if let Ok(t) = TelegramRepr::parse_bytes(f) {
                        if t.command == 0xB0 {
                            s.scans.push(f.to_vec());
                        } else {
                            s.replies.entry(t.command).or_default().push(f.to_vec());
                        }
                    }
                }
            }
            if rest.is_empty() {
                return s;
            }
        }
    }
}

/// A running replay on its own pty.
#[derive(Debug)]
pub struct Lms2xxReplay {
    /// Counters.
    pub stats: Arc<ReplayStats>,
    slave_path: std::path::PathBuf,
    worker: Worker<std::io::Result<()>>,
}

impl Lms2xxReplay {
    /// Opens a pty and starts replaying `session`; `inject` bytes go out after the scan with
    /// that index (0-based).
    ///
    /// # Errors
    /// Opening the pty or spawning the thread.
    pub fn start(session: Session, inject: Vec<(usize, Vec<u8>)>) -> std::io::Result<Self> {
        let pty = PtyPair::open()?;
        let slave_path = pty.slave_path().to_path_buf();
        let stats = Arc::new(ReplayStats::default());
        stats.baud.store(9600, Ordering::Relaxed);
        let mut dev = Device {
            pty,
            session,
            inject,
            used: HashMap::new(),
            baud: 9600,
            stats: Arc::clone(&stats),
            streaming: None,
        };
        let worker = Worker::spawn("lms2xx-replay".into(), move |stop| dev.run(stop))?;
        Ok(Self {
            stats,
            slave_path,
            worker,
        })
    }

    /// The tty path the driver opens.
    pub fn path(&self) -> &std::path::Path {
        &self.slave_path
    }

    /// Stops the replay and returns its result.
    ///
    /// # Errors
    /// An I/O error of the replay thread.
    pub fn stop(self) -> std::io::Result<()> {
        self.worker
            .stop()
            .unwrap_or_else(|| Err(std::io::Error::other("replay thread panicked")))
    }
}

struct Stream {
    /// The bytes still to send (scans and injections, in order).
    out: Vec<u8>,
    /// Byte offsets in `out` at which a scan ends.
    scan_ends: Vec<usize>,
    sent: usize,
    started: Instant,
}

struct Device {
    pty: PtyPair,
    session: Session,
    inject: Vec<(usize, Vec<u8>)>,
    used: HashMap<u8, usize>,
    baud: u32,
    stats: Arc<ReplayStats>,
    streaming: Option<Stream>,
}

impl Device {
    fn run(&mut self, stop: &AtomicBool) -> std::io::Result<()> {
        let mut storage = vec![0u8; MAX_FRAME_LEN];
        let mut fr = Framer::<Lms2xx>::new(&mut storage);
        let mut buf = [0u8; 1024];
        while !stop.load(Ordering::Relaxed) {
            let n = self.pty.read_master(&mut buf, Duration::from_millis(1))?;
            if n > 0 {
                if self.pty.slave_baud().ok() == Some(self.baud) {
                    let mut rest = &buf[..n];
                    while !rest.is_empty() {
                        let k = fr.push(rest);
                        rest = &rest[k..];
                        while let Some(ev) = fr.next_event() {
                            if let Event::Frame(f) = ev {
                                let f = f.to_vec();
                                self.answer(&f)?;
                            }
                        }
                    }
                } else {
                    self.stats
                        .unheard_bytes
                        .fetch_add(n as u64, Ordering::Relaxed);
                }
            }
            self.pace()?;
        }
        Ok(())
    }

    /// Sends what the line could have carried since streaming began.
    fn pace(&mut self) -> std::io::Result<()> {
        let bytes_per_s = f64::from(self.baud) / 10.0;
        let Some(s) = self.streaming.as_mut() else {
            return Ok(());
        };
        let due = ((s.started.elapsed().as_secs_f64() * bytes_per_s) as usize).min(s.out.len());
        if due > s.sent {
            self.pty.write_master(&s.out[s.sent..due])?;
            let before = s.scan_ends.iter().filter(|&&e| e <= s.sent).count();
            let after = s.scan_ends.iter().filter(|&&e| e <= due).count();
            self.stats
                .scans_sent
                .fetch_add((after - before) as u64, Ordering::Relaxed);
            s.sent = due;
            if s.sent == s.out.len() {
                self.stats.done.store(true, Ordering::Relaxed);
            }
        }
        Ok(())
    }

    fn recorded(&mut self, reply: u8) -> Option<Vec<u8>> {
        let list = self.session.replies.get(&reply)?;
        let i = self.used.entry(reply).or_insert(0);
        let r = list.get(*i).or_else(|| list.last())?.clone();
        *i += 1;
        Some(r)
    }

    fn synthesize(&self, cmd: u8, data: &[u8]) -> Vec<u8> {
        self.stats.synthesized.fetch_add(1, Ordering::Relaxed);
        let mut t = vec![0x02, 0x80];
        t.extend_from_slice(&((1 + data.len()) as u16).to_le_bytes());
        t.push(cmd);
        t.extend_from_slice(data);
        let crc = device_crc(&t);
        t.extend_from_slice(&crc.to_le_bytes());
        t
    }

    fn answer(&mut self, frame: &[u8]) -> std::io::Result<()> {
        let Ok(t) = TelegramRepr::parse_bytes(frame) else {
            return Ok(());
        };
        if t.address != 0x00 {
            return Ok(());
        }
        self.stats.requests.fetch_add(1, Ordering::Relaxed);
        let reply = t.command | 0x80;
        let telegram = match (t.command, t.data) {
            // Variant: never recorded; the device answers "accepted" with the variant.
            (0x3B, [a0, a1, r0, r1]) => self.synthesize(0xBB, &[1, *a0, *a1, *r0, *r1, 0x10]),
            _ => match self.recorded(reply) {
                Some(r) => {
                    self.stats.recorded_replies.fetch_add(1, Ordering::Relaxed);
                    r
                }
                None => self.synthesize(0x92, &[0x10]),
            },
        };
        let mut out = vec![0x06];
        out.extend_from_slice(&telegram);
        self.pty.write_master(&out)?;
        if t.command == 0x20 {
            match t.data.first() {
                Some(0x42) => self.baud = 9600,
                Some(0x41) => self.baud = 19_200,
                Some(0x40) => self.baud = 38_400,
                Some(0x48) => self.baud = 500_000,
                Some(0x24) if self.streaming.is_none() => self.start_stream(),
                _ => {}
            }
            self.stats
                .baud
                .store(u64::from(self.baud), Ordering::Relaxed);
        }
        Ok(())
    }

    fn start_stream(&mut self) {
        let mut out = Vec::new();
        let mut scan_ends = Vec::new();
        for (i, s) in self.session.scans.iter().enumerate() {
            out.extend_from_slice(s);
            scan_ends.push(out.len());
            for (_, bytes) in self.inject.iter().filter(|(at, _)| *at == i) {
                out.extend_from_slice(bytes);
            }
        }
        self.streaming = Some(Stream {
            out,
            scan_ends,
            sent: 0,
            started: Instant::now(),
        });
    }
}
