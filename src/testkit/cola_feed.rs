//! A loopback TCP scanner that plays the device's side of a CoLa session and streams bytes
//! fed from outside: the hardware-in-the-loop replay's stand-in for an Ethernet SICK scanner.
//!
//! It answers the session a driver sets up — `SetAccessMode` (accepted), `FirmwareVersion`,
//! `DeviceIdent`, `LMCstartmeas`, `Run`, `sEN LMDscandata 1` — in the framing it was started
//! with, and any other request with `sFA` 3 ("variable unknown"). Once the client has
//! subscribed, every [`FeedItem`] sent to the feed is written to the socket exactly as given
//! (a telegram, a truncated one, garbage); an item marked `cut_after` closes the connection
//! after its bytes, and the device waits for the next connection and session before it
//! writes the following items. Items fed while nobody is subscribed wait in the feed (a bounded
//! channel of [`FEED_DEPTH`] items, allocated at start: a full feed blocks the sender, it never
//! drops), so no byte is lost to the timing of a reconnection. Once started the device
//! allocates nothing (fixed request and answer buffers; a fed item's bytes were allocated by
//! the sender), neither in a session's set-up nor while streaming, so the replay's
//! allocation count over the perception's code is not inflated by the device thread that
//! runs meanwhile.

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TryRecvError};
use std::sync::Arc;
use std::time::Duration;

use crate::sync::worker::Worker;
use crate::wire::cola::{self, Framing};

/// Items the feed holds before a send waits.
pub const FEED_DEPTH: usize = 4096;

/// Bytes to write to the client.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FeedItem {
    /// The bytes.
    pub bytes: Vec<u8>,
    /// Close the connection after them.
    pub cut_after: bool,
}

/// What the device did.
#[derive(Debug, Default)]
pub struct FeedStats {
    /// Connections accepted.
    pub connections: AtomicU64,
    /// Subscriptions to `LMDscandata` (one per good session).
    pub subscriptions: AtomicU64,
    /// Requests answered with `sFA`.
    pub unknown_requests: AtomicU64,
    /// Feed items written.
    pub items_sent: AtomicU64,
    /// Connections closed by a `cut_after` item.
    pub cuts: AtomicU64,
}

/// A running fed device on `127.0.0.1:<ephemeral>`.
#[derive(Debug)]
pub struct ColaFeedDevice {
    addr: SocketAddr,
    /// What it did.
    pub stats: Arc<FeedStats>,
    // Stopped and joined when the device is dropped.
    _worker: Worker<()>,
}

impl ColaFeedDevice {
    /// Binds an ephemeral loopback port; returns the device and its feed.
    ///
    /// # Errors
    /// Binding or spawning fails.
    pub fn start(framing: Framing) -> std::io::Result<(Self, SyncSender<FeedItem>)> {
        let listener = TcpListener::bind("127.0.0.1:0")?;
        listener.set_nonblocking(true)?;
        let addr = listener.local_addr()?;
        let stats = Arc::new(FeedStats::default());
        let (tx, rx) = sync_channel(FEED_DEPTH);
        let st = Arc::clone(&stats);
        let worker = Worker::spawn("cola-feed".into(), move |s| {
            serve(&listener, framing, &rx, s, &st)
        })?;
        Ok((
            Self {
                addr,
                stats,
                _worker: worker,
            },
            tx,
        ))
    }

    /// The address a driver connects to.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }
}

fn serve(
    listener: &TcpListener,
    framing: Framing,
    feed: &Receiver<FeedItem>,
    stop: &AtomicBool,
    stats: &FeedStats,
) {
    while !stop.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((sock, _)) => {
                stats.connections.fetch_add(1, Ordering::Relaxed);
                let _ = session(sock, framing, feed, stop, stats);
            }
            Err(_) => std::thread::sleep(Duration::from_millis(1)),
        }
    }
}

/// A fixed-capacity byte buffer (the device allocates nothing once started).
struct Buf<const N: usize> {
    bytes: [u8; N],
    len: usize,
}

impl<const N: usize> Buf<N> {
    fn new() -> Self {
        Self {
            bytes: [0; N],
            len: 0,
        }
    }

    /// Appends what fits; the rest is cut (the device's answers are short and fixed).
    fn extend(&mut self, s: &[u8]) {
        let n = s.len().min(N - self.len);
        self.bytes[self.len..self.len + n].copy_from_slice(&s[..n]);
        self.len += n;
    }

    fn push(&mut self, b: u8) {
        self.extend(&[b]);
    }

    /// Appends `v` in upper-case hexadecimal without leading zeros (CoLa-A numbers).
    fn hex(&mut self, v: u32) {
        let digits = b"0123456789ABCDEF";
        let mut d = [0u8; 8];
        let mut k = 0;
        let mut x = v;
        loop {
            d[k] = digits[(x & 0xf) as usize];
            k += 1;
            x >>= 4;
            if x == 0 {
                break;
            }
        }
        for i in (0..k).rev() {
            self.push(d[i]);
        }
    }

    fn as_slice(&self) -> &[u8] {
        &self.bytes[..self.len]
    }

    /// Drops the first `n` bytes.
    fn consume(&mut self, n: usize) {
        let n = n.min(self.len);
        self.bytes.copy_within(n..self.len, 0);
        self.len -= n;
    }
}

/// Longest answer payload.
const ANSWER_BYTES: usize = 64;

/// The answer payload (CoLa-B bytes or CoLa-A text) to a request payload.
fn answer(framing: Framing, req: &[u8]) -> Option<Buf<ANSWER_BYTES>> {
    let m = cola::parse_message(req).ok()?;
    let s16 = |v: &mut Buf<ANSWER_BYTES>, s: &[u8]| match framing {
        Framing::B => {
            v.extend(&(s.len() as u16).to_be_bytes());
            v.extend(s);
        }
        Framing::A => {
            v.hex(s.len() as u32);
            v.push(b' ');
            v.extend(s);
        }
    };
    let one = |v: &mut Buf<ANSWER_BYTES>, x: u8| match framing {
        Framing::B => v.push(x),
        Framing::A => v.hex(u32::from(x)),
    };
    let mut v = Buf::new();
    match (&req[..3.min(req.len())], m.name) {
        (b"sMN", b"SetAccessMode") => {
            v.extend(b"sAN SetAccessMode ");
            one(&mut v, 1);
        }
        (b"sRN", b"FirmwareVersion") => {
            v.extend(b"sRA FirmwareVersion ");
            s16(&mut v, b"SIM-1.0");
        }
        (b"sRN", b"DeviceIdent") => {
            v.extend(b"sRA DeviceIdent ");
            s16(&mut v, b"ugv-sim");
            if framing == Framing::A {
                v.push(b' ');
            }
            s16(&mut v, b"1.0");
        }
        (b"sMN", b"LMCstartmeas") => {
            v.extend(b"sAN LMCstartmeas ");
            one(&mut v, 0);
        }
        (b"sMN", b"Run") => {
            v.extend(b"sAN Run ");
            one(&mut v, 1);
        }
        (b"sEN", b"LMDscandata") => {
            v.extend(b"sEA LMDscandata ");
            one(&mut v, u8::from(m.body == b"\x01" || m.body == b"1"));
        }
        _ => return None,
    }
    Some(v)
}

/// Bytes of requests the device holds.
const RX_BYTES: usize = 8192;

/// The length of the first whole frame in `rx` (after dropping bytes before its start), or
/// `None` until one is complete.
fn take_frame(framing: Framing, rx: &mut Buf<RX_BYTES>) -> Option<usize> {
    loop {
        let Some(start) = rx.as_slice().iter().position(|&b| b == cola::STX) else {
            rx.consume(rx.len);
            return None;
        };
        rx.consume(start);
        let b = rx.as_slice();
        let end = match framing {
            Framing::A => b.iter().position(|&x| x == cola::ETX)? + 1,
            Framing::B => {
                if b.len() < 8 {
                    return None;
                }
                if b[..4] != cola::B_MAGIC {
                    rx.consume(1);
                    continue;
                }
                let n = u32::from_be_bytes([b[4], b[5], b[6], b[7]]) as usize;
                if n + 9 > RX_BYTES {
                    // Longer than the device holds: not a request of this session.
                    rx.consume(1);
                    continue;
                }
                if b.len() < 8 + n + 1 {
                    return None;
                }
                8 + n + 1
            }
        };
        return Some(end);
    }
}

fn session(
    mut sock: TcpStream,
    framing: Framing,
    feed: &Receiver<FeedItem>,
    stop: &AtomicBool,
    stats: &FeedStats,
) -> std::io::Result<()> {
    sock.set_nonblocking(false)?;
    sock.set_read_timeout(Some(Duration::from_micros(300)))?;
    sock.set_nodelay(true)?;
    let mut rx: Buf<RX_BYTES> = Buf::new();
    let mut buf = [0u8; 4096];
    let mut out = [0u8; ANSWER_BYTES + 16];
    let mut subscribed = false;
    loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(());
        }
        match sock.read(&mut buf) {
            Ok(0) => return Ok(()),
            Ok(n) => {
                if rx.len + n > RX_BYTES {
                    // A flood without a frame: forget it.
                    rx.consume(rx.len);
                }
                rx.extend(&buf[..n]);
            }
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
            Err(e) => return Err(e),
        }
        while let Some(len) = take_frame(framing, &mut rx) {
            let reply = cola::frame_payload(framing, &rx.as_slice()[..len])
                .ok()
                .map(|payload| answer(framing, payload));
            rx.consume(len);
            let Some(reply) = reply else {
                continue;
            };
            let reply = reply.unwrap_or_else(|| {
                stats.unknown_requests.fetch_add(1, Ordering::Relaxed);
                let mut v = Buf::new();
                v.extend(match framing {
                    Framing::B => b"sFA\x00\x03",
                    Framing::A => b"sFA 3",
                });
                v
            });
            if let Ok(n) = cola::emit_frame(framing, reply.as_slice(), &mut out) {
                sock.write_all(&out[..n])?;
            }
            let r = reply.as_slice();
            if r.starts_with(b"sEA LMDscandata") {
                subscribed = matches!(r.last(), Some(1) | Some(b'1'));
                if subscribed {
                    stats.subscriptions.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
        if !subscribed {
            continue;
        }
        loop {
            match feed.try_recv() {
                Ok(item) => {
                    sock.write_all(&item.bytes)?;
                    stats.items_sent.fetch_add(1, Ordering::Relaxed);
                    if item.cut_after {
                        stats.cuts.fetch_add(1, Ordering::Relaxed);
                        let _ = sock.shutdown(std::net::Shutdown::Both);
                        return Ok(());
                    }
                }
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => return Ok(()),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers_the_session_in_both_framings() {
        for framing in [Framing::A, Framing::B] {
            let login: &[u8] = match framing {
                Framing::B => b"sMN SetAccessMode \x03\xF4\x72\x47\x44",
                Framing::A => b"sMN SetAccessMode 03 F4724744",
            };
            let a = answer(framing, login).unwrap();
            assert!(a.as_slice().starts_with(b"sAN SetAccessMode "));
            let sub: &[u8] = match framing {
                Framing::B => b"sEN LMDscandata \x01",
                Framing::A => b"sEN LMDscandata 1",
            };
            let a = answer(framing, sub).unwrap();
            assert!(
                matches!(a.as_slice().last(), Some(1) | Some(b'1')),
                "{:?}",
                a.as_slice()
            );
            assert!(answer(framing, b"sRN Nothing").is_none());
        }
    }
}
