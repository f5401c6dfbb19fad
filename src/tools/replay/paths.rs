//! The real byte paths of a replay: each laser's bytes go to an emulated device (a pty for
//! the LMS2xx, a loopback TCP server for CoLa) and come back through the project's own
//! driver thread; vehicle CAN goes in, and the perception's frames come out, as slcan lines
//! on a pseudo-terminal through the `io::can` backend and transmit queue.
//!
//! Determinism on the simulated clock: after writing a laser record the replay waits until
//! the driver has delivered exactly the scans those bytes complete. How many that is comes
//! from a second framer and decoder run over the same bytes here ([`Predictor`]: same wire
//! code, same duplicate rule, reset on a reconnection as the driver resets), so a corrupt or
//! truncated telegram is waited for as zero scans and a scan the driver loses is counted
//! (`lost_scans`), never waited for forever.

use std::io::{Read, Write};
use std::sync::mpsc::SyncSender;
use std::sync::Arc;
use std::time::{Duration as StdDuration, Instant as StdInstant};

use anyhow::{anyhow, bail, Context, Result};

use crate::io::can::slcan::{self, Slcan, SlcanLine};
use crate::io::can::{CanBackend, RxEvent, TxQueue, TxWorker};
use crate::io::cola_tcp::{ColaConfig, ColaDriver};
use crate::io::health::DriverHealth;
use crate::io::lms2xx_serial::{Lms2xxConfig, Lms2xxDriver};
use crate::io::record::{scan_channel, ScanChannel, ScanRecord};
use crate::testkit::cola_feed::{ColaFeedDevice, FeedItem};
use crate::testkit::emulator_lms2xx::{Lms2xxEmuConfig, Lms2xxEmulator};
use crate::testkit::pty::PtyPair;
use crate::time::Instant;
use crate::tools::scenario::LaserDriver;
use crate::wire::can::CanFrame;
use crate::wire::cola::{self, ColaA, ColaB, Framing};
use crate::wire::framer::{Event, Framer};
use crate::wire::lms2xx::{self, Lms2xx, Resolution, TelegramRepr, ValueMode};
use crate::wire::scan::Scan;

/// Longest wall-clock wait for a device, a driver or the bus.
pub const WAIT: StdDuration = StdDuration::from_secs(5);

/// Counts how many scans a byte stream completes, with the drivers' own wire code.
pub struct Predictor {
    driver: LaserDriver,
    storage: Vec<u8>,
    filled: Vec<u8>,
    scan: Box<Scan>,
    last_pair: Option<(u16, u16)>,
}

impl Predictor {
    /// A predictor for `driver`'s stream.
    pub fn new(driver: LaserDriver) -> Self {
        Self {
            driver,
            storage: vec![0; crate::io::cola_tcp::RX_STORAGE_BYTES],
            filled: Vec::new(),
            scan: Box::new(Scan::new()),
            last_pair: None,
        }
    }

    /// Scans the driver will deliver once it has read `bytes` (after everything before).
    pub fn feed(&mut self, bytes: &[u8]) -> usize {
        // The framer borrows its storage, so replay the unframed tail each time.
        let mut input = std::mem::take(&mut self.filled);
        input.extend_from_slice(bytes);
        let (n, rest) = match self.driver {
            LaserDriver::ColaA => Self::cola::<ColaA>(
                Framing::A,
                &mut self.storage,
                &input,
                &mut self.scan,
                &mut self.last_pair,
            ),
            LaserDriver::ColaB => Self::cola::<ColaB>(
                Framing::B,
                &mut self.storage,
                &input,
                &mut self.scan,
                &mut self.last_pair,
            ),
            LaserDriver::Lms2xx => Self::lms(&mut self.storage, &input, &mut self.scan),
        };
        self.filled = rest;
        n
    }

    /// The connection was cut: the driver drops what it had buffered.
    pub fn reset(&mut self) {
        self.filled.clear();
    }

    fn cola<F: crate::wire::framer::Format>(
        framing: Framing,
        storage: &mut [u8],
        input: &[u8],
        scan: &mut Scan,
        last_pair: &mut Option<(u16, u16)>,
    ) -> (usize, Vec<u8>) {
        let mut fr = Framer::<F>::new(storage);
        let mut at = 0;
        let mut n = 0;
        while at < input.len() {
            at += fr.push(&input[at..]);
            while let Some(ev) = fr.next_event() {
                let Event::Frame(frame) = ev else { continue };
                if let Ok(true) = cola::decode_frame(framing, frame, scan) {
                    let pair = (scan.header.scan_counter, scan.header.telegram_counter);
                    if *last_pair != Some(pair) {
                        *last_pair = Some(pair);
                        n += 1;
                    }
                }
            }
        }
        let rest = input[input.len() - fr.buffered()..].to_vec();
        (n, rest)
    }

    fn lms(storage: &mut [u8], input: &[u8], scan: &mut Scan) -> (usize, Vec<u8>) {
        let mut fr = Framer::<Lms2xx>::new(storage);
        let mut at = 0;
        let mut n = 0;
        while at < input.len() {
            at += fr.push(&input[at..]);
            while let Some(ev) = fr.next_event() {
                let Event::Frame(bytes) = ev else { continue };
                if let Ok(t) = TelegramRepr::parse_bytes(bytes) {
                    if t.command == lms2xx::command::SCAN_REPLY
                        && lms2xx::decode_scan(&t, ValueMode::Range13FieldsDazzle, scan).is_ok()
                    {
                        n += 1;
                    }
                }
            }
        }
        let rest = input[input.len() - fr.buffered()..].to_vec();
        (n, rest)
    }
}

/// A device and its driver. Fields drop in order: the driver first, so a replay that ends
/// early (an error, a closed stdout) stops it before its device goes away, and it does not
/// log a lost connection on the way out.
enum Device {
    Cola(ColaDriver, SyncSender<FeedItem>, ColaFeedDevice),
    Lms(Lms2xxDriver, SyncSender<Vec<u8>>, Lms2xxEmulator),
}

/// One laser: emulated device, real driver, its scan channel and health.
pub struct LaserPath {
    dev: Device,
    /// The driver's scan channel.
    pub channel: Arc<ScanChannel>,
    /// The driver's counters.
    pub health: Arc<DriverHealth>,
    predictor: Predictor,
    /// Scans the predictor expected that the driver did not deliver in time.
    pub lost_scans: u64,
    /// Scans delivered.
    pub scans: u64,
}

impl LaserPath {
    /// Starts the device and the driver for laser `sensor`. `simulated`: wall-clock
    /// time-outs of the driver are made long, since time is judged on the replay's clock.
    ///
    /// # Errors
    /// The pty, socket, device or driver cannot start, or the session does not come up.
    pub fn open(driver: LaserDriver, sensor: u8, simulated: bool) -> Result<Self> {
        let channel = Arc::new(scan_channel().map_err(|e| anyhow!("scan channel: {e:?}"))?);
        let health = Arc::new(DriverHealth::default());
        let dev = match driver {
            LaserDriver::ColaA | LaserDriver::ColaB => {
                let framing = if driver == LaserDriver::ColaA {
                    Framing::A
                } else {
                    Framing::B
                };
                let (d, feed) =
                    ColaFeedDevice::start(framing).context("starting the CoLa device")?;
                let mut cfg = ColaConfig::new(d.addr(), framing);
                cfg.sensor = sensor;
                cfg.backoff_min = StdDuration::from_millis(20);
                if simulated {
                    cfg.silence_timeout = StdDuration::from_secs(3600);
                }
                let drv = ColaDriver::spawn(cfg, Arc::clone(&channel), Arc::clone(&health))
                    .map_err(|e| anyhow!("CoLa driver: {e:?}"))?;
                Device::Cola(drv, feed, d)
            }
            LaserDriver::Lms2xx => {
                let (d, feed) = Lms2xxEmulator::start_fed(Lms2xxEmuConfig::default())
                    .context("starting the LMS2xx device")?;
                let mut cfg = Lms2xxConfig::new(d.path().to_string_lossy().into_owned());
                cfg.sensor = sensor;
                cfg.resolution = Resolution::One;
                cfg.value_mode = ValueMode::Range13FieldsDazzle;
                if simulated {
                    cfg.stall_timeout = StdDuration::from_secs(3600);
                }
                let drv = Lms2xxDriver::spawn(cfg, Arc::clone(&channel), Arc::clone(&health))
                    .map_err(|e| anyhow!("LMS2xx driver: {e:?}"))?;
                Device::Lms(drv, feed, d)
            }
        };
        let p = Self {
            dev,
            channel,
            health,
            predictor: Predictor::new(driver),
            lost_scans: 0,
            scans: 0,
        };
        let t0 = StdInstant::now();
        while !p.streaming() {
            if t0.elapsed() > WAIT {
                bail!("laser {sensor}: the driver did not start streaming within {WAIT:?}");
            }
            std::thread::sleep(StdDuration::from_millis(1));
        }
        Ok(p)
    }

    fn streaming(&self) -> bool {
        use std::sync::atomic::Ordering::Relaxed;
        match &self.dev {
            Device::Cola(_, _, d) => d.stats.subscriptions.load(Relaxed) > 0,
            Device::Lms(_, _, d) => d.stats.stream_starts.load(Relaxed) > 0,
        }
    }

    /// Writes one record's bytes and waits until the driver has delivered the scans they
    /// complete; `on_scan` sees each (then its slot goes back to the channel).
    ///
    /// Allocation counting (`alloc_guard`) is armed from the hand-over of the bytes to the
    /// device until the last scan is taken, so the driver thread's framing and decoding are
    /// counted; the replay's own work (predicting the scans, copying the bytes) is done
    /// before, unarmed, and the hand-over itself (a bounded channel) allocates nothing.
    ///
    /// # Errors
    /// The device is gone.
    pub fn deliver(
        &mut self,
        bytes: &[u8],
        cut_after: bool,
        mut on_scan: impl FnMut(&ScanRecord),
    ) -> Result<usize> {
        let expected = self.predictor.feed(bytes);
        if cut_after {
            self.predictor.reset();
        }
        let owned = bytes.to_vec();
        super::alloc_guard::arm();
        let sent = match &self.dev {
            Device::Cola(_, feed, _) => feed
                .send(FeedItem {
                    bytes: owned,
                    cut_after,
                })
                .map_err(|_| anyhow!("the CoLa device stopped")),
            Device::Lms(_, feed, _) => feed
                .send(owned)
                .map_err(|_| anyhow!("the LMS2xx device stopped")),
        };
        if let Err(e) = sent {
            super::alloc_guard::disarm();
            return Err(e);
        }
        let t0 = StdInstant::now();
        let mut got = 0;
        while got < expected {
            if let Some(slot) = self.channel.try_recv() {
                on_scan(&slot);
                self.channel.release(slot);
                got += 1;
                continue;
            }
            if t0.elapsed() > WAIT {
                self.lost_scans += (expected - got) as u64;
                break;
            }
            std::hint::spin_loop();
            std::thread::yield_now();
        }
        super::alloc_guard::disarm();
        self.scans += got as u64;
        Ok(got)
    }

    /// Stops the driver and the device.
    pub fn stop(self) {
        match self.dev {
            Device::Cola(drv, feed, d) => {
                drv.stop();
                drop(feed);
                drop(d);
            }
            Device::Lms(drv, feed, d) => {
                drv.stop();
                drop(feed);
                let _ = d.stop();
            }
        }
    }
}

/// The vehicle bus: slcan on a pty. The perception's side is the `io::can` slcan backend
/// (with the budgeted transmit queue in front of it); the replay's side is the pty master,
/// where the vehicle writes its frames and reads the perception's.
pub struct CanPath {
    pty: PtyPair,
    /// The transmit worker owning the perception's backend.
    pub worker: TxWorker<Slcan<Box<dyn serialport::SerialPort>>>,
    /// The perception's transmit queue.
    pub queue: TxQueue,
    line: Vec<u8>,
    /// Bytes or lines on the replay's side that were not frames.
    pub other_lines: u64,
}

impl CanPath {
    /// Opens the pty pair and the backend (500 kbit/s).
    ///
    /// # Errors
    /// The pty or the port cannot be opened.
    pub fn open() -> Result<Self> {
        let pty = PtyPair::open().context("openpty for slcan")?;
        let path = pty.slave_path().to_string_lossy().into_owned();
        let backend = Slcan::open(&path, 115_200, 500_000).context("opening slcan")?;
        let mut p = Self {
            pty,
            worker: TxWorker::new(backend),
            queue: TxQueue::from_budget(),
            line: Vec::with_capacity(64),
            other_lines: 0,
        };
        // The backend opened the channel: C, S6, O.
        let t0 = StdInstant::now();
        let mut seen = 0;
        while seen < 3 && t0.elapsed() < WAIT {
            match p.read_line()? {
                Some(_) => seen += 1,
                None => std::thread::sleep(StdDuration::from_micros(200)),
            }
        }
        p.other_lines = 0;
        Ok(p)
    }

    fn read_line(&mut self) -> Result<Option<Vec<u8>>> {
        loop {
            if let Some(p) = self.line.iter().position(|&b| b == b'\r' || b == 7) {
                let mut l: Vec<u8> = self.line.drain(..=p).collect();
                l.pop();
                return Ok(Some(l));
            }
            let mut buf = [0u8; 512];
            match self.pty.master().read(&mut buf) {
                Ok(0) => return Ok(None),
                Ok(n) => self.line.extend_from_slice(&buf[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return Ok(None),
                Err(e) => return Err(anyhow!("reading the slcan pty: {e}")),
            }
        }
    }

    /// The vehicle sends `frame`; returns it as the perception's backend received it.
    ///
    /// # Errors
    /// The pty fails, or the frame does not arrive within [`WAIT`].
    pub fn vehicle_send(&mut self, frame: &CanFrame) -> Result<Option<CanFrame>> {
        let mut line = [0u8; slcan::MAX_LINE];
        let n = slcan::encode_frame(frame, &mut line);
        self.pty
            .write_master(&line[..n])
            .context("writing the slcan pty")?;
        let t0 = StdInstant::now();
        // The perception's receive path is counted (`alloc_guard`), the vehicle's side not.
        super::alloc_guard::arm();
        let got = loop {
            match self.worker.backend_mut().try_recv() {
                Ok(Some(RxEvent::Frame(f))) => break Ok(Some(f)),
                Ok(Some(_)) => {}
                Ok(None) => {
                    if t0.elapsed() > WAIT {
                        break Ok(None);
                    }
                    std::thread::yield_now();
                }
                Err(e) => break Err(e),
            }
        };
        super::alloc_guard::disarm();
        got.map_err(|e| anyhow!("slcan receive: {e:?}"))
    }

    /// Lets the bus take up to `max` queued frames at `now`; returns the frames as they came
    /// off the bus on the replay's side.
    ///
    /// # Errors
    /// The pty fails or a sent frame does not arrive.
    pub fn transmit(&mut self, now: Instant, max: usize, out: &mut Vec<CanFrame>) -> Result<usize> {
        let sent = self.service(now, max);
        self.collect(now, sent, out)?;
        Ok(sent)
    }

    /// The perception's side: let the bus take up to `max` queued frames; returns how many.
    pub fn service(&mut self, now: Instant, max: usize) -> usize {
        self.worker.service(&self.queue, now, max)
    }

    /// The replay's side: read `sent` frames off the bus.
    ///
    /// # Errors
    /// The pty fails or a sent frame does not arrive.
    pub fn collect(&mut self, now: Instant, sent: usize, out: &mut Vec<CanFrame>) -> Result<usize> {
        let t0 = StdInstant::now();
        let mut got = 0;
        while got < sent {
            // Finish a line the port only partly took.
            if self.worker.backend().has_pending_output() {
                super::alloc_guard::arm();
                let _ = self.worker.service(&self.queue, now, 0);
                super::alloc_guard::disarm();
            }
            match self.read_line()? {
                Some(l) => match slcan::parse_line(&l) {
                    Ok(SlcanLine::Frame(f)) => {
                        out.push(f);
                        got += 1;
                    }
                    _ => self.other_lines += 1,
                },
                None => {
                    if t0.elapsed() > WAIT {
                        bail!(
                            "{} of {sent} sent frames did not come off the bus",
                            sent - got
                        );
                    }
                    std::thread::yield_now();
                }
            }
        }
        Ok(sent)
    }

    /// Flushes the master side (nothing more to read).
    pub fn drain(&mut self) {
        let _ = self.pty.master().flush();
    }
}
