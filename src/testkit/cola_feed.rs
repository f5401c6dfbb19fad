//! A loopback TCP scanner that plays the device's side of a CoLa session and streams bytes
//! fed from outside: the hardware-in-the-loop replay's stand-in for an Ethernet SICK scanner.
//!
//! It answers the session a driver sets up — `SetAccessMode` (accepted), `FirmwareVersion`,
//! `DeviceIdent`, `LMCstartmeas`, `Run`, `sEN LMDscandata 1` — in the framing it was started
//! with, and any other request with `sFA` 3 ("variable unknown"). Once the client has
//! subscribed, every [`FeedItem`] sent to the feed is written to the socket exactly as given
//! (a telegram, a truncated one, garbage); an item marked `cut_after` closes the connection
//! after its bytes, and the device waits for the next connection and session before it
//! writes the following items. Items fed while nobody is subscribed wait in the feed, so no
//! byte is lost to the timing of a reconnection. The device allocates freely: it is a test
//! double, not a driver.

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{channel, Receiver, Sender, TryRecvError};
use std::sync::Arc;
use std::time::Duration;

use crate::sync::worker::Worker;
use crate::wire::cola::{self, Framing};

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
    pub fn start(framing: Framing) -> std::io::Result<(Self, Sender<FeedItem>)> {
        let listener = TcpListener::bind("127.0.0.1:0")?;
        listener.set_nonblocking(true)?;
        let addr = listener.local_addr()?;
        let stats = Arc::new(FeedStats::default());
        let (tx, rx) = channel();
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

/// The answer payload (CoLa-B bytes or CoLa-A text) to a request payload.
fn answer(framing: Framing, req: &[u8]) -> Option<Vec<u8>> {
    let m = cola::parse_message(req).ok()?;
    let s16 = |v: &mut Vec<u8>, s: &[u8]| match framing {
        Framing::B => {
            v.extend_from_slice(&(s.len() as u16).to_be_bytes());
            v.extend_from_slice(s);
        }
        Framing::A => {
            v.extend_from_slice(format!("{:X} ", s.len()).as_bytes());
            v.extend_from_slice(s);
        }
    };
    let one = |v: &mut Vec<u8>, x: u8| match framing {
        Framing::B => v.push(x),
        Framing::A => v.extend_from_slice(format!("{x:X}").as_bytes()),
    };
    let mut v = Vec::new();
    match (&req[..3.min(req.len())], m.name) {
        (b"sMN", b"SetAccessMode") => {
            v.extend_from_slice(b"sAN SetAccessMode ");
            one(&mut v, 1);
        }
        (b"sRN", b"FirmwareVersion") => {
            v.extend_from_slice(b"sRA FirmwareVersion ");
            s16(&mut v, b"SIM-1.0");
        }
        (b"sRN", b"DeviceIdent") => {
            v.extend_from_slice(b"sRA DeviceIdent ");
            s16(&mut v, b"ugv-sim");
            if framing == Framing::A {
                v.push(b' ');
            }
            s16(&mut v, b"1.0");
        }
        (b"sMN", b"LMCstartmeas") => {
            v.extend_from_slice(b"sAN LMCstartmeas ");
            one(&mut v, 0);
        }
        (b"sMN", b"Run") => {
            v.extend_from_slice(b"sAN Run ");
            one(&mut v, 1);
        }
        (b"sEN", b"LMDscandata") => {
            v.extend_from_slice(b"sEA LMDscandata ");
            one(&mut v, u8::from(m.body == b"\x01" || m.body == b"1"));
        }
        _ => return None,
    }
    Some(v)
}

fn take_frame(framing: Framing, rx: &mut Vec<u8>) -> Option<Vec<u8>> {
    loop {
        let start = rx.iter().position(|&b| b == cola::STX)?;
        rx.drain(..start);
        let end = match framing {
            Framing::A => rx.iter().position(|&b| b == cola::ETX)? + 1,
            Framing::B => {
                if rx.len() < 8 {
                    return None;
                }
                if rx[..4] != cola::B_MAGIC {
                    rx.drain(..1);
                    continue;
                }
                let n = u32::from_be_bytes([rx[4], rx[5], rx[6], rx[7]]) as usize;
                if rx.len() < 8 + n + 1 {
                    return None;
                }
                8 + n + 1
            }
        };
        return Some(rx.drain(..end).collect());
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
    let mut rx = Vec::new();
    let mut buf = [0u8; 4096];
    let mut subscribed = false;
    loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(());
        }
        match sock.read(&mut buf) {
            Ok(0) => return Ok(()),
            Ok(n) => rx.extend_from_slice(&buf[..n]),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
            Err(e) => return Err(e),
        }
        while let Some(frame) = take_frame(framing, &mut rx) {
            let Ok(payload) = cola::frame_payload(framing, &frame) else {
                continue;
            };
            let reply = match answer(framing, payload) {
                Some(p) => p,
                None => {
                    stats.unknown_requests.fetch_add(1, Ordering::Relaxed);
                    match framing {
                        Framing::B => b"sFA\x00\x03".to_vec(),
                        Framing::A => b"sFA 3".to_vec(),
                    }
                }
            };
            let mut out = vec![0u8; reply.len() + 16];
            if let Ok(n) = cola::emit_frame(framing, &reply, &mut out) {
                sock.write_all(&out[..n])?;
            }
            if reply.starts_with(b"sEA LMDscandata") {
                subscribed = matches!(reply.last(), Some(1) | Some(b'1'));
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
            assert!(a.starts_with(b"sAN SetAccessMode "));
            let sub: &[u8] = match framing {
                Framing::B => b"sEN LMDscandata \x01",
                Framing::A => b"sEN LMDscandata 1",
            };
            let a = answer(framing, sub).unwrap();
            assert!(matches!(a.last(), Some(1) | Some(b'1')), "{a:?}");
            assert!(answer(framing, b"sRN Nothing").is_none());
        }
    }
}
