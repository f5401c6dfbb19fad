//! SocketCAN backend (Linux) through the `socketcan` crate, configured by interface name.
//!
//! On the vehicle: `ip link set can0 up type can bitrate 500000`, then
//! [`SocketCanBackend::open`]`("can0")`. The socket is non-blocking and subscribes to every
//! error class, so error frames (bus-off, error-passive, controller problems) arrive as
//! [`RxEvent::BusError`] and are counted into the heartbeat. A full device queue
//! (`ENOBUFS`, `EAGAIN`) is [`TxError::WouldBlock`]; a downed interface is [`TxError::Bus`].
//!
//! This machine's kernel has no CAN support: the code compiles and its conversions are
//! unit-tested, but `open` fails here (tested: the error is returned, nothing panics).

use std::io::ErrorKind;

use socketcan::{CanSocket, EmbeddedFrame, ExtendedId, Socket, SocketOptions, StandardId};

use super::{CanBackend, RxEvent, TxError};
use crate::time::Instant;
use crate::wire::can::{CanFrame, CanId};

/// A non-blocking raw CAN socket.
#[derive(Debug)]
pub struct SocketCanBackend {
    socket: CanSocket,
}

impl SocketCanBackend {
    /// Opens interface `ifname` (e.g. `can0`), non-blocking, with error frames enabled.
    ///
    /// # Errors
    /// The OS error (no such device, no CAN support in the kernel, permissions).
    pub fn open(ifname: &str) -> std::io::Result<Self> {
        let socket = CanSocket::open(ifname)?;
        socket.set_nonblocking(true)?;
        socket.set_error_filter_accept_all()?;
        Ok(Self { socket })
    }
}

/// Our frame as a `socketcan` frame.
pub fn to_socketcan(frame: &CanFrame) -> Option<socketcan::CanFrame> {
    match frame.id() {
        CanId::Standard(id) => socketcan::CanFrame::new(StandardId::new(id)?, frame.data()),
        CanId::Extended(id) => socketcan::CanFrame::new(ExtendedId::new(id)?, frame.data()),
    }
}

/// A received `socketcan` frame as an event (remote frames are ignored: `None`).
pub fn from_socketcan(frame: &socketcan::CanFrame) -> Option<RxEvent> {
    match frame {
        socketcan::CanFrame::Data(d) => {
            let id = match d.id() {
                socketcan::Id::Standard(s) => CanId::standard(u32::from(s.as_raw())).ok()?,
                socketcan::Id::Extended(e) => CanId::extended(e.as_raw()).ok()?,
            };
            CanFrame::new(id, d.data()).ok().map(RxEvent::Frame)
        }
        socketcan::CanFrame::Error(_) => Some(RxEvent::BusError),
        socketcan::CanFrame::Remote(_) => None,
    }
}

fn map_err(e: &std::io::Error) -> TxError {
    match e.raw_os_error() {
        Some(libc::ENOBUFS) | Some(libc::EAGAIN) => TxError::WouldBlock,
        Some(libc::ENETDOWN) | Some(libc::ENETUNREACH) | Some(libc::ENXIO) => TxError::Bus,
        _ if e.kind() == ErrorKind::WouldBlock => TxError::WouldBlock,
        _ => TxError::Io(e.kind()),
    }
}

impl CanBackend for SocketCanBackend {
    fn try_send(&mut self, frame: &CanFrame, _at: Instant) -> Result<(), TxError> {
        let f = to_socketcan(frame).ok_or(TxError::Io(ErrorKind::InvalidInput))?;
        self.socket.write_frame(&f).map_err(|e| map_err(&e))
    }

    fn try_recv(&mut self) -> Result<Option<RxEvent>, TxError> {
        loop {
            match self.socket.read_frame() {
                Ok(f) => {
                    if let Some(ev) = from_socketcan(&f) {
                        return Ok(Some(ev));
                    }
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(None),
                Err(e) => {
                    log::warn!("socketcan: receive failed: {e}");
                    return Err(map_err(&e));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use socketcan::Frame as _;

    #[test]
    fn frames_convert_both_ways() {
        let f = CanFrame::new(CanId::standard(0x101).unwrap(), &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
        let s = to_socketcan(&f).unwrap();
        assert_eq!(s.raw_id(), 0x101);
        assert_eq!(s.data(), f.data());
        assert_eq!(from_socketcan(&s), Some(RxEvent::Frame(f)));
        let e = CanFrame::new(CanId::extended(0x1234_5678).unwrap(), &[9]).unwrap();
        let s = to_socketcan(&e).unwrap();
        assert!(s.is_extended());
        assert_eq!(from_socketcan(&s), Some(RxEvent::Frame(e)));
    }

    #[test]
    fn opening_without_can_support_is_an_error_not_a_panic() {
        // No CAN in this kernel (and no such interface on a vehicle either).
        assert!(SocketCanBackend::open("ugvcan-none0").is_err());
    }

    #[test]
    fn errno_mapping() {
        let e = std::io::Error::from_raw_os_error(libc::ENOBUFS);
        assert_eq!(map_err(&e), TxError::WouldBlock);
        let e = std::io::Error::from_raw_os_error(libc::ENETDOWN);
        assert_eq!(map_err(&e), TxError::Bus);
    }
}
