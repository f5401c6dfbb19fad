//! SICK LMS1xx / LMS5xx / TiM / MRS driver over TCP, CoLa-A (port 2111) or CoLa-B (2112).
//!
//! Session, as SICK's own driver runs it (and as the recordings in `shared/data/sick` show):
//! 1. connect (time-out [`ColaConfig::connect_timeout`]);
//! 2. log in: `sMN SetAccessMode <level> <password hash>` → `sAN SetAccessMode 1`;
//! 3. read the identity: `sRN FirmwareVersion`, and `sRN DeviceIdent` when configured
//!    (MRS1xxx), into [`DeviceIdentity`];
//! 4. `sMN LMCstartmeas`, `sMN Run`;
//! 5. subscribe: `sEN LMDscandata 1` → `sEA LMDscandata 1`;
//! 6. stream: every `sSN LMDscandata` is decoded straight into a preallocated
//!    [`ScanChannel`] slot. A telegram repeating the previous (scan counter, telegram
//!    counter) pair is dropped and counted as a duplicate (captures keep TCP retransmissions).
//!
//! A dropped connection, a failed step or a device silent for
//! [`ColaConfig::silence_timeout`] closes the socket; the driver reconnects after a backoff
//! that doubles from [`ColaConfig::backoff_min`] to [`ColaConfig::backoff_max`] and resets
//! once scans flow again. The reader thread, its receive storage, the channel and the
//! [`DriverHealth`] counters all survive reconnections.
//!
//! Memory: receive storage of `memory.toml [telegram] max_telegram_bytes` is allocated once
//! when the thread starts; nothing is allocated per telegram.

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant as StdInstant};

use crate::config::budget;
use crate::io::health::{monotonic_now, DriverHealth, LinkState};
use crate::io::record::ScanChannel;
use crate::sync::worker::{sleep_unless_stopped, Worker};
use crate::wire::cola::{
    self, decode_frame, frame_payload, parse_message, ColaA, ColaB, Framing, Kind, Request,
    AUTHORISED_CLIENT_PASSWORD,
};
use crate::wire::framer::{Event, Format, Framer, FramerStats};
use crate::wire::scan::Label;

/// Receive storage per connection (memory.toml region `telegram`).
pub const RX_STORAGE_BYTES: usize = budget::TELEGRAM_MAX_TELEGRAM_BYTES;

// One connection's receive storage must fit the `telegram` region (checked at build time).
const _: () = assert!(RX_STORAGE_BYTES <= budget::TELEGRAM_BUDGET_BYTES);

/// Configuration of one CoLa TCP driver.
#[derive(Debug, Clone)]
pub struct ColaConfig {
    /// Device address, e.g. `192.168.0.1:2112`.
    pub addr: SocketAddr,
    /// CoLa-A (ASCII, usually port 2111) or CoLa-B (binary, usually 2112).
    pub framing: Framing,
    /// Sensor index written into each record.
    pub sensor: u8,
    /// `SetAccessMode` user level (3 = authorised client).
    pub access_level: u8,
    /// `SetAccessMode` password hash.
    pub password: u32,
    /// Also read `DeviceIdent` (MRS1xxx and newer firmware answer it; LMS1xx/5xx, TiM do not
    /// need it).
    pub read_device_ident: bool,
    /// Longest wait for the TCP connection.
    pub connect_timeout: Duration,
    /// Longest wait for one reply during the session set-up.
    pub reply_timeout: Duration,
    /// Longest time without any byte while streaming before the connection is dropped.
    pub silence_timeout: Duration,
    /// First reconnection delay.
    pub backoff_min: Duration,
    /// Longest reconnection delay.
    pub backoff_max: Duration,
}

impl ColaConfig {
    /// Defaults for the device at `ip` on the conventional port of `framing` (CoLa-A 2111,
    /// CoLa-B 2112).
    pub fn for_device(ip: std::net::IpAddr, framing: Framing) -> Self {
        let port = match framing {
            Framing::A => cola::PORT_A,
            Framing::B => cola::PORT_B,
        };
        Self::new(SocketAddr::new(ip, port), framing)
    }

    /// Defaults for `addr`: authorised client, FirmwareVersion only, 1 s silence time-out,
    /// backoff 100 ms … 5 s.
    pub fn new(addr: SocketAddr, framing: Framing) -> Self {
        Self {
            addr,
            framing,
            sensor: 0,
            access_level: 3,
            password: AUTHORISED_CLIENT_PASSWORD,
            read_device_ident: false,
            connect_timeout: Duration::from_secs(2),
            reply_timeout: Duration::from_secs(2),
            silence_timeout: Duration::from_secs(1),
            backoff_min: Duration::from_millis(100),
            backoff_max: Duration::from_secs(5),
        }
    }
}

/// What the device said about itself.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DeviceIdentity {
    /// `FirmwareVersion` string.
    pub firmware: Label,
    /// `DeviceIdent` name (empty unless read).
    pub ident_name: Label,
    /// `DeviceIdent` version (empty unless read).
    pub ident_version: Label,
}

/// Why a session step failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColaError {
    /// TCP connect failed or timed out.
    Connect,
    /// The connection was closed or a socket call failed.
    Io,
    /// No reply within the reply time-out.
    Timeout,
    /// The device answered `sFA` with this code.
    Device(u16),
    /// The device refused (`SetAccessMode` answered 0, subscription not confirmed).
    Refused,
    /// A reply could not be parsed.
    Malformed,
    /// The driver was asked to stop.
    Stopped,
}

impl core::fmt::Display for ColaError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ColaError::Connect => f.write_str("TCP connect to the scanner failed or timed out"),
            ColaError::Io => {
                f.write_str("the scanner connection was closed or a socket call failed")
            }
            ColaError::Timeout => {
                f.write_str("no reply from the scanner within the reply time-out")
            }
            ColaError::Device(code) => write!(f, "the scanner answered sFA error code {code}"),
            ColaError::Refused => {
                f.write_str("the scanner refused (access mode or subscription not confirmed)")
            }
            ColaError::Malformed => f.write_str("a scanner reply could not be parsed"),
            ColaError::Stopped => f.write_str("the driver was asked to stop"),
        }
    }
}

impl core::error::Error for ColaError {}

/// A running CoLa driver thread.
#[derive(Debug)]
pub struct ColaDriver {
    health: Arc<DriverHealth>,
    identity: Arc<Mutex<Option<DeviceIdentity>>>,
    worker: Worker<()>,
}

impl ColaDriver {
    /// Starts the reader thread (it connects, sets up the session and streams until
    /// [`ColaDriver::stop`], reconnecting as needed).
    ///
    /// # Errors
    /// [`ColaError::Io`] if the thread cannot be spawned.
    pub fn spawn(
        cfg: ColaConfig,
        channel: Arc<ScanChannel>,
        health: Arc<DriverHealth>,
    ) -> Result<Self, ColaError> {
        let identity = Arc::new(Mutex::new(None));
        let (h, id) = (Arc::clone(&health), Arc::clone(&identity));
        let worker = Worker::spawn(format!("cola-{}", cfg.sensor), move |s| match cfg.framing {
            Framing::A => run::<ColaA>(&cfg, &channel, &h, &id, s),
            Framing::B => run::<ColaB>(&cfg, &channel, &h, &id, s),
        })
        .map_err(|_| ColaError::Io)?;
        Ok(Self {
            health,
            identity,
            worker,
        })
    }

    /// The driver's counters.
    pub fn health(&self) -> &Arc<DriverHealth> {
        &self.health
    }

    /// The identity read at the last successful log-in.
    pub fn identity(&self) -> Option<DeviceIdentity> {
        self.identity.lock().map(|g| *g).unwrap_or(None)
    }

    /// Stops the thread and waits for it.
    pub fn stop(self) {
        self.worker.stop();
    }
}

const READ_SLICE: Duration = Duration::from_millis(20);

fn run<F: Format>(
    cfg: &ColaConfig,
    channel: &ScanChannel,
    health: &DriverHealth,
    identity: &Mutex<Option<DeviceIdentity>>,
    stop: &AtomicBool,
) {
    let mut storage = vec![0u8; RX_STORAGE_BYTES];
    let mut framer = Framer::<F>::new(&mut storage);
    let mut seen = FramerStats::default();
    let mut backoff = cfg.backoff_min;
    let mut connected_before = false;
    let mut last_pair: Option<(u16, u16)> = None;
    let mut sequence: u64 = 0;
    while !stop.load(Ordering::Relaxed) {
        health.set_state(LinkState::Initialising);
        let sock = TcpStream::connect_timeout(&cfg.addr, cfg.connect_timeout)
            .and_then(|s| s.set_read_timeout(Some(READ_SLICE)).map(|()| s))
            .and_then(|s| s.set_nodelay(true).map(|()| s));
        let sock = sock.inspect_err(|e| {
            log::warn!(
                "cola {}: cannot connect ({e}); retrying in {backoff:?}",
                cfg.addr
            );
        });
        let Ok(sock) = sock else {
            health.set_state(LinkState::Backoff);
            sleep_unless_stopped(backoff, stop);
            backoff = (backoff * 2).min(cfg.backoff_max);
            continue;
        };
        if connected_before {
            health.add_reconnects(1);
            log::info!("cola {}: reconnected", cfg.addr);
        }
        connected_before = true;
        framer.discard_buffered();
        let mut link = Link {
            sock,
            framer: &mut framer,
            seen: &mut seen,
            framing: cfg.framing,
        };
        let streamed = match link.set_up(cfg, health, stop) {
            Ok(id) => {
                if let Ok(mut g) = identity.lock() {
                    *g = Some(id);
                }
                health.set_state(LinkState::Streaming);
                log::info!("cola {}: streaming", cfg.addr);
                let streamed =
                    link.stream(cfg, channel, health, stop, &mut last_pair, &mut sequence);
                if !stop.load(Ordering::Relaxed) {
                    log::warn!(
                        "cola {}: stream ended (closed, error or silent); reconnecting",
                        cfg.addr
                    );
                }
                streamed
            }
            Err(ColaError::Stopped) => false,
            Err(e) => {
                if e == ColaError::Timeout {
                    health.add_timeouts(1);
                }
                log::warn!(
                    "cola {}: session set-up failed: {e}; retrying in {backoff:?}",
                    cfg.addr
                );
                false
            }
        };
        drop(link);
        if streamed {
            backoff = cfg.backoff_min;
        }
        if !stop.load(Ordering::Relaxed) {
            health.set_state(LinkState::Backoff);
            sleep_unless_stopped(backoff, stop);
            backoff = (backoff * 2).min(cfg.backoff_max);
        }
    }
    health.set_state(LinkState::Idle);
}

struct Link<'a, 's, F: Format> {
    sock: TcpStream,
    framer: &'a mut Framer<'s, F>,
    seen: &'a mut FramerStats,
    framing: Framing,
}

/// Splits one CoLa string off `body`: CoLa-B `u16 BE length` + bytes; CoLa-A hex length
/// token, a space, the bytes. Returns the string and the rest (after a separating space).
fn split_string(framing: Framing, body: &[u8]) -> Option<(&[u8], &[u8])> {
    match framing {
        Framing::B => {
            let len = usize::from(u16::from_be_bytes([*body.first()?, *body.get(1)?]));
            let s = body.get(2..2 + len)?;
            Some((s, body.get(2 + len..).unwrap_or(&[])))
        }
        Framing::A => {
            let sp = body.iter().position(|&b| b == b' ')?;
            let tok = core::str::from_utf8(body.get(..sp)?).ok()?;
            let len = usize::from_str_radix(tok, 16).ok()?;
            let s = body.get(sp + 1..sp + 1 + len)?;
            let rest = body.get(sp + 1 + len..).unwrap_or(&[]);
            Some((s, rest.strip_prefix(b" ").unwrap_or(rest)))
        }
    }
}

/// True when an answer body starts with the value 1 (CoLa-B byte 1, CoLa-A token `1`).
fn body_is_one(framing: Framing, body: &[u8]) -> bool {
    match framing {
        Framing::B => body.first() == Some(&1),
        Framing::A => body.first() == Some(&b'1') && body.get(1).is_none_or(|&b| b == b' '),
    }
}

impl<F: Format> Link<'_, '_, F> {
    fn account(&mut self, health: &DriverHealth) {
        let s = self.framer.stats();
        let p = *self.seen;
        let d = |a: u64, b: u64| a.saturating_sub(b);
        health.add_crc_errors(d(s.checksum, p.checksum));
        health.add_malformed(d(
            s.bad_length + s.malformed + s.overflow,
            p.bad_length + p.malformed + p.overflow,
        ));
        // One per loss of alignment (a corrupted telegram costs one), not one per start
        // marker skipped inside it.
        health.add_resyncs(d(s.resyncs, p.resyncs));
        health.add_skipped_bytes(d(s.dropped_bytes, p.dropped_bytes));
        *self.seen = s;
    }

    /// Reads what the socket has. `Ok(0)` on a read time-out; `Err` when the peer closed.
    fn fill(&mut self) -> Result<usize, ColaError> {
        let spare = self.framer.spare_mut();
        if spare.is_empty() {
            return Ok(0);
        }
        match self.sock.read(spare) {
            Ok(0) => Err(ColaError::Io),
            Ok(n) => {
                self.framer.commit(n);
                Ok(n)
            }
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                ) =>
            {
                Ok(0)
            }
            Err(_) => Err(ColaError::Io),
        }
    }

    fn send(&mut self, req: &Request<'_>) -> Result<(), ColaError> {
        let mut out = [0u8; cola::MAX_REQUEST_PAYLOAD + 16];
        let n = req
            .emit(self.framing, &mut out)
            .map_err(|_| ColaError::Malformed)?;
        self.sock
            .write_all(out.get(..n).unwrap_or(&[]))
            .map_err(|_| ColaError::Io)
    }

    /// Sends `req` and waits for the answer of kind `kind` carrying the request's name;
    /// `on_reply` sees the answer body.
    fn transact<R>(
        &mut self,
        req: &Request<'_>,
        kind: Kind,
        cfg: &ColaConfig,
        health: &DriverHealth,
        stop: &AtomicBool,
        mut on_reply: impl FnMut(&[u8]) -> R,
    ) -> Result<R, ColaError> {
        self.send(req)?;
        let deadline = StdInstant::now() + cfg.reply_timeout;
        let name = req.name().as_bytes();
        loop {
            let mut result = None;
            while let Some(ev) = self.framer.next_event() {
                let Event::Frame(frame) = ev else { continue };
                let Ok(payload) = frame_payload(self.framing, frame) else {
                    health.add_malformed(1);
                    continue;
                };
                let Ok(m) = parse_message(payload) else {
                    health.add_malformed(1);
                    continue;
                };
                health.add_telegrams_ok(1);
                if m.kind == Kind::Error {
                    health.add_nak(1);
                    let code = cola::error_code(self.framing, &m).unwrap_or(0);
                    result = Some(Err(ColaError::Device(code)));
                    break;
                }
                if m.kind == kind && m.name == name {
                    result = Some(Ok(on_reply(m.body)));
                    break;
                }
                health.add_other_telegrams(1);
            }
            self.account(health);
            if let Some(r) = result {
                return r;
            }
            if stop.load(Ordering::Relaxed) {
                return Err(ColaError::Stopped);
            }
            if StdInstant::now() >= deadline {
                return Err(ColaError::Timeout);
            }
            self.fill()?;
        }
    }

    fn set_up(
        &mut self,
        cfg: &ColaConfig,
        health: &DriverHealth,
        stop: &AtomicBool,
    ) -> Result<DeviceIdentity, ColaError> {
        let framing = self.framing;
        let login = Request::SetAccessMode {
            level: cfg.access_level,
            password: cfg.password,
        };
        if !self.transact(&login, Kind::MethodReply, cfg, health, stop, |b| {
            body_is_one(framing, b)
        })? {
            return Err(ColaError::Refused);
        }
        let firmware = self
            .transact(
                &Request::Read("FirmwareVersion"),
                Kind::ReadReply,
                cfg,
                health,
                stop,
                |b| split_string(framing, b).map(|(s, _)| Label::new(s)),
            )?
            .ok_or(ColaError::Malformed)?;
        let mut id = DeviceIdentity {
            firmware,
            ..DeviceIdentity::default()
        };
        if cfg.read_device_ident {
            let (n, v) = self
                .transact(
                    &Request::Read("DeviceIdent"),
                    Kind::ReadReply,
                    cfg,
                    health,
                    stop,
                    |b| {
                        let (name, rest) = split_string(framing, b)?;
                        let (ver, _) = split_string(framing, rest)?;
                        Some((Label::new(name), Label::new(ver)))
                    },
                )?
                .ok_or(ColaError::Malformed)?;
            id.ident_name = n;
            id.ident_version = v;
        }
        self.transact(
            &Request::StartMeasurement,
            Kind::MethodReply,
            cfg,
            health,
            stop,
            |_| (),
        )?;
        self.transact(&Request::Run, Kind::MethodReply, cfg, health, stop, |_| ())?;
        let on = self.transact(
            &Request::SubscribeScanData(true),
            Kind::SubscribeReply,
            cfg,
            health,
            stop,
            |b| body_is_one(framing, b),
        )?;
        if !on {
            return Err(ColaError::Refused);
        }
        Ok(id)
    }

    /// Streams until the connection drops, the device goes silent or `stop`. Returns true
    /// when at least one scan arrived.
    fn stream(
        &mut self,
        cfg: &ColaConfig,
        channel: &ScanChannel,
        health: &DriverHealth,
        stop: &AtomicBool,
        last_pair: &mut Option<(u16, u16)>,
        sequence: &mut u64,
    ) -> bool {
        let mut last_byte = StdInstant::now();
        let mut any = false;
        loop {
            if stop.load(Ordering::Relaxed) {
                return any;
            }
            match self.fill() {
                Ok(0) => {}
                Ok(_) => last_byte = StdInstant::now(),
                Err(_) => return any,
            }
            while let Some(ev) = self.framer.next_event() {
                let Event::Frame(frame) = ev else { continue };
                let Some(mut slot) = channel.acquire() else {
                    health.add_queue_drops(1);
                    continue;
                };
                match decode_frame(self.framing, frame, &mut slot.scan) {
                    Ok(true) => {
                        health.add_telegrams_ok(1);
                        let h = &slot.scan.header;
                        let pair = (h.scan_counter, h.telegram_counter);
                        if *last_pair == Some(pair) {
                            health.add_duplicates(1);
                            channel.release(slot);
                            continue;
                        }
                        *last_pair = Some(pair);
                        let now = monotonic_now();
                        slot.received_at = now;
                        slot.sensor = cfg.sensor;
                        slot.sequence = *sequence;
                        *sequence += 1;
                        if channel.publish(slot) {
                            health.add_queue_drops(1);
                        }
                        health.scan_pushed(now);
                        any = true;
                    }
                    Ok(false) => {
                        health.add_telegrams_ok(1);
                        health.add_other_telegrams(1);
                        channel.release(slot);
                    }
                    Err(cola::Error::Device(_)) => {
                        health.add_nak(1);
                        channel.release(slot);
                    }
                    Err(_) => {
                        health.add_malformed(1);
                        channel.release(slot);
                    }
                }
            }
            self.account(health);
            if last_byte.elapsed() > cfg.silence_timeout {
                health.add_timeouts(1);
                return any;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strings_split_in_both_framings() {
        assert_eq!(
            split_string(Framing::B, b"\x00\x05V3.13rest"),
            Some((&b"V3.13"[..], &b"rest"[..]))
        );
        assert_eq!(split_string(Framing::B, b"\x00\x09short"), None);
        assert_eq!(
            split_string(Framing::A, b"8 MRS1xxxx 9 1.0.0.0R"),
            Some((&b"MRS1xxxx"[..], &b"9 1.0.0.0R"[..]))
        );
        assert_eq!(
            split_string(Framing::A, b"A with space"),
            Some((&b"with space"[..], &b""[..]))
        );
        assert_eq!(split_string(Framing::A, b"zz x"), None);
    }

    #[test]
    fn conventional_ports_by_framing() {
        let ip = std::net::IpAddr::from([192, 168, 0, 1]);
        assert_eq!(ColaConfig::for_device(ip, Framing::A).addr.port(), 2111);
        assert_eq!(ColaConfig::for_device(ip, Framing::B).addr.port(), 2112);
    }

    #[test]
    fn answers_of_one_are_recognised() {
        assert!(body_is_one(Framing::B, b"\x01"));
        assert!(!body_is_one(Framing::B, b"\x00"));
        assert!(body_is_one(Framing::A, b"1"));
        assert!(body_is_one(Framing::A, b"1 extra"));
        assert!(!body_is_one(Framing::A, b"10"));
    }
}
