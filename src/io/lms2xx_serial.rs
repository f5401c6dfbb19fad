//! SICK LMS2xx driver over a serial port (RS-232, or RS-422 through a USB adapter: both are
//! tty devices opened with `serialport::TTYPort`).
//!
//! Start-up, as the device expects it:
//! 1. open the port at 9600 Bd (the rate after power-on) and find the device's current rate
//!    by sending "values on request" (`20 25`) at 9600, the configured rate, 19200, 38400 and
//!    500 kBd in turn until it answers (a device left at another rate by an earlier session);
//! 2. switch to the configured rate (`20 4x`; the device answers at the old rate, then both
//!    sides change) and check the link with a status request (`31`);
//! 3. set the variant (`3B` field, resolution);
//! 4. set the measuring mode and unit: read the configuration (`74`), and only if they differ,
//!    enter installation mode (`20 00 "SICK_LMS"`) and write it back changed (`77`);
//! 5. request continuous output (`20 24`) and stream `B0` scans into the [`ScanChannel`].
//!
//! Every request waits for the ACK byte and the reply telegram (`request + 0x80`) within
//! [`Lms2xxConfig::reply_timeout`]; a NAK or a time-out fails that step. While streaming, a
//! device that sends no good scan for [`Lms2xxConfig::stall_timeout`] (silent) or more than
//! [`Lms2xxConfig::babble_limit`] bad frames in a row (garbage, CRC errors) is re-initialised
//! from step 1; an I/O error on the port closes it and reopens it after
//! [`Lms2xxConfig::retry_backoff`]. All counters go to the shared [`DriverHealth`].
//!
//! Memory: the receive storage ([`RX_STORAGE_BYTES`]) is allocated once per thread before the
//! port opens; scans are decoded straight into preallocated channel slots. Nothing is
//! allocated while streaming.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant as StdInstant};

use std::os::fd::AsRawFd;

use serialport::{ClearBuffer, SerialPort, TTYPort};

use crate::io::health::{monotonic_now, DriverHealth, LinkState};
use crate::io::record::ScanChannel;
use crate::sync::worker::{sleep_unless_stopped, Worker};
use crate::wire::framer::{Event, Framer, FramerStats};
use crate::wire::lms2xx::{
    self, command, decode_scan, Baud, Field, Lms2xx, Request, Resolution, TelegramRepr, ValueMode,
    DEFAULT_PASSWORD, HOST_ADDRESS,
};

/// Receive storage per LMS2xx connection: four maximum-size frames.
pub const RX_STORAGE_BYTES: usize = 4 * lms2xx::MAX_FRAME_LEN;

/// Offset of the measuring-mode byte in the configuration block read with `74` and written
/// with `77` ([`lms2xx::CONFIG_MODE_OFFSET`], checked against a real LMS200's `F4`/`F7`).
pub const CONFIG_MODE_OFFSET: usize = lms2xx::CONFIG_MODE_OFFSET;
/// Offset of the measuring-units byte (0 cm, 1 mm) in the configuration block.
pub const CONFIG_UNITS_OFFSET: usize = lms2xx::CONFIG_UNITS_OFFSET;
/// Longest configuration block the driver handles.
pub const MAX_CONFIG_LEN: usize = 64;

/// Measuring unit of the range values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Units {
    /// Centimetres (up to 81.91 m in 13-bit modes).
    Cm,
    /// Millimetres (up to 8.191 m in 13-bit modes).
    Mm,
}

/// The measuring-mode byte of the configuration block for a value packing, `None` when the
/// packing has no configuration byte the driver knows (16-bit ranges).
pub fn measuring_mode_byte(mode: ValueMode) -> Option<u8> {
    match mode {
        ValueMode::Range13FieldsDazzle => Some(0x00),
        ValueMode::Range13Reflector => Some(0x01),
        ValueMode::Range13FieldsAbc => Some(0x02),
        ValueMode::Range14Reflector => Some(0x03),
        ValueMode::Range14Fields => Some(0x04),
        ValueMode::Range15Reflector => Some(0x05),
        ValueMode::Range15Field => Some(0x06),
        ValueMode::Range16 => None,
    }
}

/// Configuration of one LMS2xx serial driver.
#[derive(Debug, Clone)]
pub struct Lms2xxConfig {
    /// Serial device path (`/dev/ttyUSB0`, `/dev/ttyS0`, a pty slave).
    pub path: String,
    /// Sensor index written into each [`crate::io::record::ScanRecord`].
    pub sensor: u8,
    /// Rate to stream at (500 kBd needs RS-422).
    pub baud: Baud,
    /// Angular field of the variant.
    pub field: Field,
    /// Angular resolution of the variant (0.25° only with the 100° field).
    pub resolution: Resolution,
    /// How the device packs range values (the measuring mode to configure).
    pub value_mode: ValueMode,
    /// Range unit to configure.
    pub units: Units,
    /// Longest wait for the ACK and reply to one request.
    pub reply_timeout: Duration,
    /// Longest time without a good scan while streaming before re-initialising.
    pub stall_timeout: Duration,
    /// Bad frames (CRC or length errors) without a good scan in between before the device
    /// counts as babbling and is re-initialised; also, more than `babble_limit` × 812 bytes
    /// dropped without a good scan.
    pub babble_limit: u32,
    /// Wait between failed initialisations or port reopenings.
    pub retry_backoff: Duration,
}

impl Lms2xxConfig {
    /// Defaults for `path`: 500 kBd, 180° at 0.5°, 8 m mode with fields and dazzle, mm.
    pub fn new(path: impl Into<String>) -> Self {
        Self {
            path: path.into(),
            sensor: 0,
            baud: Baud::B500k,
            field: Field::Deg180,
            resolution: Resolution::Half,
            value_mode: ValueMode::Range13FieldsDazzle,
            units: Units::Mm,
            reply_timeout: Duration::from_millis(300),
            stall_timeout: Duration::from_millis(250),
            babble_limit: 32,
            retry_backoff: Duration::from_millis(100),
        }
    }
}

/// Why a request or the start-up failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lms2xxError {
    /// The serial port could not be opened or configured.
    Open,
    /// A read or write on the port failed.
    Io,
    /// No ACK and reply within the reply time-out.
    Timeout,
    /// The device answered NAK (it received a telegram with a bad CRC).
    Nak,
    /// The device answered "not acknowledged" (`92`): it does not know the command.
    NotAcknowledged,
    /// The device refused the request (reply status byte says failure).
    Refused,
    /// The device was not found at any baud rate.
    NoDevice,
    /// The configuration combines options the device does not have (0.25° at 180°, 16-bit).
    BadConfig,
    /// The driver was asked to stop.
    Stopped,
}

impl core::fmt::Display for Lms2xxError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Lms2xxError::Open => f.write_str("the serial port could not be opened or configured"),
            Lms2xxError::Io => f.write_str("a read or write on the serial port failed"),
            Lms2xxError::Timeout => f.write_str("no ACK and reply from the LMS2xx within the reply time-out"),
            Lms2xxError::Nak => f.write_str("the LMS2xx answered NAK (it received a telegram with a bad CRC)"),
            Lms2xxError::NotAcknowledged => f.write_str("the LMS2xx answered 92 (not acknowledged): it does not know the command"),
            Lms2xxError::Refused => f.write_str("the LMS2xx refused the request"),
            Lms2xxError::NoDevice => f.write_str("no LMS2xx answered at any baud rate"),
            Lms2xxError::BadConfig => f.write_str("the configuration combines options the LMS2xx does not have (0.25 deg at 180 deg, 16-bit)"),
            Lms2xxError::Stopped => f.write_str("the driver was asked to stop"),
        }
    }
}

impl core::error::Error for Lms2xxError {}

/// Why streaming ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StreamEnd {
    Silent,
    Babbling,
    Io,
    Stopped,
}

/// A running LMS2xx driver thread.
#[derive(Debug)]
pub struct Lms2xxDriver {
    health: Arc<DriverHealth>,
    worker: Worker<()>,
}

impl Lms2xxDriver {
    /// Starts the reader thread: it opens the port, initialises the device and streams scans
    /// into `channel` until [`Lms2xxDriver::stop`], re-initialising as needed.
    ///
    /// # Errors
    /// [`Lms2xxError::BadConfig`] for an impossible variant or measuring mode;
    /// [`Lms2xxError::Io`] if the thread cannot be spawned.
    pub fn spawn(
        cfg: Lms2xxConfig,
        channel: Arc<ScanChannel>,
        health: Arc<DriverHealth>,
    ) -> Result<Self, Lms2xxError> {
        if (cfg.field == Field::Deg180 && cfg.resolution == Resolution::Quarter)
            || measuring_mode_byte(cfg.value_mode).is_none()
        {
            return Err(Lms2xxError::BadConfig);
        }
        let h = Arc::clone(&health);
        let worker = Worker::spawn(format!("lms2xx-{}", cfg.sensor), move |stop| {
            run(&cfg, &channel, &h, stop)
        })
        .map_err(|_| Lms2xxError::Io)?;
        Ok(Self { health, worker })
    }

    /// The driver's counters.
    pub fn health(&self) -> &Arc<DriverHealth> {
        &self.health
    }

    /// Asks the thread to stop and waits for it (at most one read time-out plus one request).
    pub fn stop(self) {
        self.worker.stop();
    }
}

/// Read granularity: how long one `read` may block (bounds the reaction to `stop`).
const READ_SLICE: Duration = Duration::from_millis(10);

fn run(cfg: &Lms2xxConfig, channel: &ScanChannel, health: &DriverHealth, stop: &AtomicBool) {
    let mut storage = vec![0u8; RX_STORAGE_BYTES];
    let mut opened_before = false;
    while !stop.load(Ordering::Relaxed) {
        health.set_state(LinkState::Initialising);
        let builder = serialport::new(cfg.path.as_str(), 9600).timeout(READ_SLICE);
        let port = match TTYPort::open(&builder) {
            Ok(port) => Ok(port),
            Err(e) => {
                log::warn!(
                    "lms2xx {}: cannot open the port ({e}); retrying in {:?}",
                    cfg.path,
                    cfg.retry_backoff
                );
                Err(e)
            }
        };
        let Ok(port) = port else {
            health.set_state(LinkState::Backoff);
            sleep_unless_stopped(cfg.retry_backoff, stop);
            continue;
        };
        if opened_before {
            health.add_reconnects(1);
            log::info!("lms2xx {}: port reopened", cfg.path);
        }
        opened_before = true;
        let mut link = Link {
            port,
            framer: Framer::new(&mut storage),
            seen: FramerStats::default(),
        };
        loop {
            if stop.load(Ordering::Relaxed) {
                break;
            }
            health.set_state(LinkState::Initialising);
            match link.initialise(cfg, health, stop) {
                Ok(()) => {}
                Err(Lms2xxError::Io) => {
                    log::warn!(
                        "lms2xx {}: {}; reopening the port",
                        cfg.path,
                        Lms2xxError::Io
                    );
                    break;
                }
                Err(Lms2xxError::Stopped) => break,
                Err(e) => {
                    log::warn!(
                        "lms2xx {}: start-up failed: {e}; retrying in {:?}",
                        cfg.path,
                        cfg.retry_backoff
                    );
                    health.add_reinits(1);
                    health.set_state(LinkState::Backoff);
                    sleep_unless_stopped(cfg.retry_backoff, stop);
                    continue;
                }
            }
            health.set_state(LinkState::Streaming);
            log::info!("lms2xx {}: streaming", cfg.path);
            match link.stream(cfg, channel, health, stop) {
                StreamEnd::Stopped => break,
                StreamEnd::Io => {
                    log::warn!("lms2xx {}: read failed; reopening the port", cfg.path);
                    break;
                }
                StreamEnd::Silent => {
                    log::warn!(
                        "lms2xx {}: no scan within the time-out; re-initialising",
                        cfg.path
                    );
                    health.add_timeouts(1);
                    health.add_reinits(1);
                }
                StreamEnd::Babbling => {
                    log::warn!(
                        "lms2xx {}: bytes but no valid scan (wrong baud rate or mode?); \
                         re-initialising",
                        cfg.path
                    );
                    health.add_reinits(1);
                }
            }
        }
        if !stop.load(Ordering::Relaxed) {
            health.set_state(LinkState::Backoff);
            sleep_unless_stopped(cfg.retry_backoff, stop);
        }
    }
    health.set_state(LinkState::Idle);
}

/// A reply telegram's command and data (status byte included), copied out of the framer.
struct Reply {
    data: [u8; MAX_CONFIG_LEN + 2],
    len: usize,
}

impl Reply {
    fn data(&self) -> &[u8] {
        self.data.get(..self.len).unwrap_or(&[])
    }
}

struct Link<'s> {
    port: TTYPort,
    framer: Framer<'s, Lms2xx>,
    seen: FramerStats,
}

impl Link<'_> {
    /// Adds what the framer dropped since the last call to the health counters; returns the
    /// number of drop events with an error (checksum, length, overflow) and of bytes dropped.
    fn account(&mut self, health: &DriverHealth) -> (u64, u64) {
        let s = self.framer.stats();
        let d = |a: u64, b: u64| a.saturating_sub(b);
        health.add_crc_errors(d(s.checksum, self.seen.checksum));
        health.add_malformed(d(
            s.bad_length + s.malformed + s.overflow,
            self.seen.bad_length + self.seen.malformed + self.seen.overflow,
        ));
        // One per loss of alignment (as the CoLa driver), not one per STX skipped inside it.
        health.add_resyncs(d(s.resyncs, self.seen.resyncs));
        health.add_skipped_bytes(d(s.dropped_bytes, self.seen.dropped_bytes));
        // Bad frames as error runs: sliding through one corrupt telegram meets every STX-valued
        // byte inside it (a real LMS200's out-of-sync read gave 58 drop events), which is one
        // bad frame, not babbling.
        let errors = d(s.error_runs, self.seen.error_runs);
        let skipped = d(s.dropped_bytes, self.seen.dropped_bytes);
        self.seen = s;
        (errors, skipped)
    }

    /// Reads what the port has (up to one read slice). `Err` on a port error.
    fn fill(&mut self) -> Result<usize, Lms2xxError> {
        let spare = self.framer.spare_mut();
        if spare.is_empty() {
            return Ok(0);
        }
        // Wait here rather than in `read`: serialport allocates an error message for every
        // read that times out, and this loop must not allocate.
        match crate::testkit::pty::poll_readable(self.port.as_raw_fd(), READ_SLICE) {
            Ok(true) => {}
            Ok(false) => return Ok(0),
            Err(_) => return Err(Lms2xxError::Io),
        }
        match std::io::Read::read(&mut self.port, spare) {
            Ok(n) => {
                self.framer.commit(n);
                Ok(n)
            }
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => Ok(0),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => Ok(0),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => Ok(0),
            Err(_) => Err(Lms2xxError::Io),
        }
    }

    fn send(&mut self, req: &Request) -> Result<(), Lms2xxError> {
        let mut out = [0u8; 32];
        let n = req.emit(&mut out).map_err(|_| Lms2xxError::BadConfig)?;
        self.send_bytes(out.get(..n).unwrap_or(&[]))
    }

    fn send_bytes(&mut self, bytes: &[u8]) -> Result<(), Lms2xxError> {
        std::io::Write::write_all(&mut self.port, bytes).map_err(|_| Lms2xxError::Io)?;
        std::io::Write::flush(&mut self.port).map_err(|_| Lms2xxError::Io)
    }

    /// Sends a raw request (command + data) built with [`TelegramRepr::emit`].
    fn send_raw(&mut self, cmd: u8, data: &[u8]) -> Result<(), Lms2xxError> {
        let mut out = [0u8; MAX_CONFIG_LEN + 8];
        let n = TelegramRepr {
            address: HOST_ADDRESS,
            command: cmd,
            data,
        }
        .emit(&mut out)
        .map_err(|_| Lms2xxError::BadConfig)?;
        self.send_bytes(out.get(..n).unwrap_or(&[]))
    }

    /// Waits for the reply with command `reply`, skipping the ACK byte and unrelated
    /// telegrams (scans still streaming from before).
    fn await_reply(
        &mut self,
        reply: u8,
        cfg: &Lms2xxConfig,
        health: &DriverHealth,
        stop: &AtomicBool,
    ) -> Result<Reply, Lms2xxError> {
        let deadline = StdInstant::now() + cfg.reply_timeout;
        loop {
            let mut found: Option<Result<Reply, Lms2xxError>> = None;
            while let Some(ev) = self.framer.next_event() {
                match ev {
                    Event::Frame(bytes) => {
                        let Ok(t) = TelegramRepr::parse_bytes(bytes) else {
                            health.add_malformed(1);
                            continue;
                        };
                        health.add_telegrams_ok(1);
                        if t.command == reply {
                            let mut r = Reply {
                                data: [0; MAX_CONFIG_LEN + 2],
                                len: 0,
                            };
                            let n = t.data.len().min(r.data.len());
                            if let (Some(d), Some(s)) = (r.data.get_mut(..n), t.data.get(..n)) {
                                d.copy_from_slice(s);
                            }
                            r.len = n;
                            found = Some(Ok(r));
                            break;
                        } else if t.command == command::NOT_ACKNOWLEDGED {
                            found = Some(Err(Lms2xxError::NotAcknowledged));
                            break;
                        }
                        health.add_other_telegrams(1);
                    }
                    Event::Nak => {
                        health.add_nak(1);
                        found = Some(Err(Lms2xxError::Nak));
                        break;
                    }
                    Event::Ack | Event::Dropped(_) => {}
                }
            }
            self.account(health);
            if let Some(r) = found {
                return r;
            }
            if stop.load(Ordering::Relaxed) {
                return Err(Lms2xxError::Stopped);
            }
            if StdInstant::now() >= deadline {
                return Err(Lms2xxError::Timeout);
            }
            self.fill()?;
        }
    }

    fn request(
        &mut self,
        req: &Request,
        cfg: &Lms2xxConfig,
        health: &DriverHealth,
        stop: &AtomicBool,
    ) -> Result<Reply, Lms2xxError> {
        self.send(req)?;
        self.await_reply(req.reply_command(), cfg, health, stop)
    }

    /// A mode request (`20 xx`): reply `A0` with status 0 means accepted.
    fn mode(
        &mut self,
        req: &Request,
        cfg: &Lms2xxConfig,
        health: &DriverHealth,
        stop: &AtomicBool,
    ) -> Result<(), Lms2xxError> {
        let r = self.request(req, cfg, health, stop)?;
        match r.data().first() {
            Some(0) => Ok(()),
            _ => Err(Lms2xxError::Refused),
        }
    }

    fn set_port_baud(&mut self, baud: Baud) -> Result<(), Lms2xxError> {
        self.port
            .set_baud_rate(baud.bits_per_second())
            .map_err(|_| Lms2xxError::Io)?;
        let _ = self.port.clear(ClearBuffer::All);
        self.framer.discard_buffered();
        Ok(())
    }

    fn initialise(
        &mut self,
        cfg: &Lms2xxConfig,
        health: &DriverHealth,
        stop: &AtomicBool,
    ) -> Result<(), Lms2xxError> {
        // 1. Find the device's current rate.
        let mut candidates = [
            Baud::B9600,
            cfg.baud,
            Baud::B19200,
            Baud::B38400,
            Baud::B500k,
        ];
        let mut found = None;
        for i in 0..candidates.len() {
            let b = candidates[i];
            if candidates[..i].contains(&b) {
                continue;
            }
            self.set_port_baud(b)?;
            match self.mode(&Request::StopContinuous, cfg, health, stop) {
                Ok(()) => {
                    found = Some(b);
                    break;
                }
                Err(e @ (Lms2xxError::Io | Lms2xxError::Stopped)) => return Err(e),
                Err(_) => {}
            }
        }
        candidates[0] = found.ok_or(Lms2xxError::NoDevice)?;
        // 2. Switch to the configured rate.
        if candidates[0] != cfg.baud {
            self.mode(&Request::Baud(cfg.baud), cfg, health, stop)?;
            self.set_port_baud(cfg.baud)?;
            // The device needs a moment after the switch before it listens at the new rate.
            std::thread::sleep(Duration::from_millis(20));
        }
        self.request(&Request::Status, cfg, health, stop)?;
        // 3. Variant.
        let r = self.request(
            &Request::Variant(cfg.field, cfg.resolution),
            cfg,
            health,
            stop,
        )?;
        if r.data().first() != Some(&1) {
            return Err(Lms2xxError::Refused);
        }
        // 4. Measuring mode and unit, written only when they differ.
        let mode = measuring_mode_byte(cfg.value_mode).ok_or(Lms2xxError::BadConfig)?;
        let units = u8::from(cfg.units == Units::Mm);
        self.send_raw(command::READ_CONFIG, &[])?;
        let r = self.await_reply(command::READ_CONFIG | command::REPLY_BIT, cfg, health, stop)?;
        let block_len = r.len.saturating_sub(1); // last byte is the status
        if block_len <= CONFIG_UNITS_OFFSET || block_len > MAX_CONFIG_LEN {
            return Err(Lms2xxError::Refused);
        }
        let mut block = [0u8; MAX_CONFIG_LEN];
        block[..block_len].copy_from_slice(&r.data()[..block_len]);
        if block[CONFIG_MODE_OFFSET] != mode || block[CONFIG_UNITS_OFFSET] != units {
            block[CONFIG_MODE_OFFSET] = mode;
            block[CONFIG_UNITS_OFFSET] = units;
            self.mode(
                &Request::InstallationMode(DEFAULT_PASSWORD),
                cfg,
                health,
                stop,
            )?;
            self.send_raw(command::CONFIG, &block[..block_len])?;
            let r = self.await_reply(command::CONFIG | command::REPLY_BIT, cfg, health, stop)?;
            if r.data().first() != Some(&1) {
                return Err(Lms2xxError::Refused);
            }
        }
        // 5. Continuous output.
        self.mode(&Request::StartContinuous, cfg, health, stop)
    }

    fn stream(
        &mut self,
        cfg: &Lms2xxConfig,
        channel: &ScanChannel,
        health: &DriverHealth,
        stop: &AtomicBool,
    ) -> StreamEnd {
        let mut last_good = StdInstant::now();
        let mut errors_since_good: u64 = 0;
        let mut skipped_since_good: u64 = 0;
        let mut bytes_since_good: u64 = 0;
        let mut sequence = health.snapshot().scans;
        let byte_limit = u64::from(cfg.babble_limit) * lms2xx::MAX_FRAME_LEN as u64;
        loop {
            if stop.load(Ordering::Relaxed) {
                return StreamEnd::Stopped;
            }
            match self.fill() {
                Ok(n) => bytes_since_good += n as u64,
                Err(_) => return StreamEnd::Io,
            }
            while let Some(ev) = self.framer.next_event() {
                let Event::Frame(bytes) = ev else {
                    continue;
                };
                let Ok(t) = TelegramRepr::parse_bytes(bytes) else {
                    health.add_malformed(1);
                    errors_since_good += 1;
                    continue;
                };
                health.add_telegrams_ok(1);
                if t.command != command::SCAN_REPLY {
                    health.add_other_telegrams(1);
                    continue;
                }
                let Some(mut slot) = channel.acquire() else {
                    health.add_queue_drops(1);
                    continue;
                };
                match decode_scan(&t, cfg.value_mode, &mut slot.scan) {
                    Ok(()) => {
                        let now = monotonic_now();
                        slot.received_at = now;
                        slot.sensor = cfg.sensor;
                        slot.sequence = sequence;
                        sequence += 1;
                        if channel.publish(slot) {
                            health.add_queue_drops(1);
                        }
                        health.scan_pushed(now);
                        last_good = StdInstant::now();
                        errors_since_good = 0;
                        skipped_since_good = 0;
                        bytes_since_good = 0;
                    }
                    Err(_) => {
                        channel.release(slot);
                        health.add_malformed(1);
                        errors_since_good += 1;
                    }
                }
            }
            let (errors, skipped) = self.account(health);
            errors_since_good += errors;
            skipped_since_good += skipped;
            if errors_since_good > u64::from(cfg.babble_limit) || skipped_since_good > byte_limit {
                return StreamEnd::Babbling;
            }
            if last_good.elapsed() > cfg.stall_timeout {
                // Bytes but no scan: babbling; nothing at all: silent.
                return if bytes_since_good > 0 {
                    StreamEnd::Babbling
                } else {
                    StreamEnd::Silent
                };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn impossible_configurations_are_refused() {
        let ch = Arc::new(crate::io::record::scan_channel().unwrap());
        let h = Arc::new(DriverHealth::new());
        let mut c = Lms2xxConfig::new("/dev/null");
        c.resolution = Resolution::Quarter;
        assert_eq!(
            Lms2xxDriver::spawn(c, Arc::clone(&ch), Arc::clone(&h)).err(),
            Some(Lms2xxError::BadConfig)
        );
        let mut c = Lms2xxConfig::new("/dev/null");
        c.value_mode = ValueMode::Range16;
        assert_eq!(
            Lms2xxDriver::spawn(c, ch, h).err(),
            Some(Lms2xxError::BadConfig)
        );
    }

    #[test]
    fn every_13_to_15_bit_mode_has_a_configuration_byte() {
        let modes = [
            ValueMode::Range13FieldsDazzle,
            ValueMode::Range13Reflector,
            ValueMode::Range13FieldsAbc,
            ValueMode::Range14Reflector,
            ValueMode::Range14Fields,
            ValueMode::Range15Reflector,
            ValueMode::Range15Field,
        ];
        let bytes: Vec<u8> = modes
            .iter()
            .filter_map(|&m| measuring_mode_byte(m))
            .collect();
        assert_eq!(bytes, [0, 1, 2, 3, 4, 5, 6]);
    }
}
