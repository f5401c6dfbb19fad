//! Pseudo-terminal pairs: the byte path that stands in for a serial port in tests and replay.
//!
//! [`PtyPair::open`] calls `openpty(3)`; the slave's path (`/dev/pts/N`) is what a driver opens
//! with `serialport::TTYPort`, exactly as it would open `/dev/ttyUSB0`. The master side is
//! where an emulated device sits. The pair keeps its own slave descriptor open so the master
//! never sees a hang-up while a driver closes and reopens the port.
//!
//! Linux answers terminal-attribute requests on the master with the slave's settings, so
//! [`PtyPair::slave_baud`] tells the emulated device at which rate the driver set the port —
//! that is how an emulator can refuse to "hear" a driver at the wrong baud rate.
#![allow(unsafe_code)]

use std::fs::File;
use std::io::{self, Read, Write};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::path::PathBuf;

/// A pseudo-terminal: master end for the emulated device, slave path for the driver.
#[derive(Debug)]
pub struct PtyPair {
    master: File,
    _slave: OwnedFd,
    slave_path: PathBuf,
}

impl PtyPair {
    /// Opens a new pair, both ends in raw mode (no echo, no line editing), master non-blocking.
    ///
    /// # Errors
    /// The OS error of `openpty`, `ttyname_r`, `tcsetattr` or `fcntl`.
    pub fn open() -> io::Result<Self> {
        let mut master: libc::c_int = -1;
        let mut slave: libc::c_int = -1;
        // SAFETY: openpty writes two descriptors into the provided ints; name, termios and
        // winsize pointers may be null (then it writes none of them).
        let rc = unsafe {
            libc::openpty(
                &mut master,
                &mut slave,
                core::ptr::null_mut(),
                core::ptr::null(),
                core::ptr::null(),
            )
        };
        if rc != 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: both descriptors were just returned by openpty and are owned by nobody else.
        let master = unsafe { File::from_raw_fd(master) };
        // SAFETY: as above.
        let slave = unsafe { OwnedFd::from_raw_fd(slave) };
        let mut name = [0u8; 128];
        // SAFETY: ttyname_r writes at most `name.len()` bytes, NUL-terminated, into `name`.
        let rc =
            unsafe { libc::ttyname_r(slave.as_raw_fd(), name.as_mut_ptr().cast(), name.len()) };
        if rc != 0 {
            return Err(io::Error::from_raw_os_error(rc));
        }
        let len = name.iter().position(|&b| b == 0).unwrap_or(name.len());
        let slave_path = PathBuf::from(String::from_utf8_lossy(&name[..len]).into_owned());
        make_raw(slave.as_raw_fd())?;
        make_raw(master.as_raw_fd())?;
        // SAFETY: fcntl on a descriptor we own; F_GETFL/F_SETFL take and return plain ints.
        unsafe {
            let fl = libc::fcntl(master.as_raw_fd(), libc::F_GETFL);
            if fl < 0 || libc::fcntl(master.as_raw_fd(), libc::F_SETFL, fl | libc::O_NONBLOCK) < 0 {
                return Err(io::Error::last_os_error());
            }
        }
        Ok(Self {
            master,
            _slave: slave,
            slave_path,
        })
    }

    /// The slave device path, to be opened by the driver under test.
    pub fn slave_path(&self) -> &std::path::Path {
        &self.slave_path
    }

    /// The master end (non-blocking).
    pub fn master(&mut self) -> &mut File {
        &mut self.master
    }

    /// The baud rate the slave side is currently configured for (termios2 `c_ospeed`).
    ///
    /// # Errors
    /// The OS error of the `TCGETS2` ioctl.
    pub fn slave_baud(&self) -> io::Result<u32> {
        // SAFETY: termios2 is plain old data; zeroed is a valid value to be overwritten.
        let mut t: libc::termios2 = unsafe { core::mem::zeroed() };
        // SAFETY: TCGETS2 fills exactly one termios2 through the pointer.
        let rc = unsafe { libc::ioctl(self.master.as_raw_fd(), libc::TCGETS2, &mut t) };
        if rc != 0 {
            return Err(io::Error::last_os_error());
        }
        Ok(t.c_ospeed)
    }

    /// Waits up to `timeout` for bytes on the master and reads what is there.
    /// Returns 0 on time-out.
    ///
    /// # Errors
    /// The OS error of `poll` or `read`.
    pub fn read_master(
        &mut self,
        buf: &mut [u8],
        timeout: std::time::Duration,
    ) -> io::Result<usize> {
        let mut pfd = libc::pollfd {
            fd: self.master.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ms = libc::c_int::try_from(timeout.as_millis()).unwrap_or(libc::c_int::MAX);
        // SAFETY: one valid pollfd.
        let rc = unsafe { libc::poll(&mut pfd, 1, ms) };
        if rc < 0 {
            let e = io::Error::last_os_error();
            return if e.kind() == io::ErrorKind::Interrupted {
                Ok(0)
            } else {
                Err(e)
            };
        }
        if rc == 0 {
            return Ok(0);
        }
        match self.master.read(buf) {
            Ok(n) => Ok(n),
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => Ok(0),
            Err(e) => Err(e),
        }
    }

    /// Writes all of `bytes` to the master, waiting while the pty buffer is full, at most
    /// [`WRITE_TIMEOUT`] in all.
    ///
    /// # Errors
    /// The OS error of `write` or `poll`; [`io::ErrorKind::TimedOut`] when the buffer stayed
    /// full (nobody reads the slave) and not all bytes went out in time.
    pub fn write_master(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.write_master_within(bytes, WRITE_TIMEOUT).map(|_| ())
    }

    /// Writes `bytes` to the master, waiting for room at most `timeout` in all; returns how
    /// many were written (all of them, or the error).
    ///
    /// # Errors
    /// The OS error of `write` or `poll`; [`io::ErrorKind::TimedOut`] after `timeout` with
    /// bytes left (the count written so far is lost to the caller: use a short `bytes`
    /// or treat the rest as dropped).
    pub fn write_master_within(
        &mut self,
        mut bytes: &[u8],
        timeout: std::time::Duration,
    ) -> io::Result<usize> {
        let total = bytes.len();
        let end = std::time::Instant::now() + timeout;
        while !bytes.is_empty() {
            match self.master.write(bytes) {
                Ok(n) => bytes = &bytes[n..],
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                    let left = end.saturating_duration_since(std::time::Instant::now());
                    if left.is_zero() {
                        // A bare kind: no message to allocate (emulators call this).
                        return Err(io::Error::from(io::ErrorKind::TimedOut));
                    }
                    poll_writable(self.master.as_raw_fd(), left.min(WRITE_POLL))?;
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
        Ok(total)
    }
}

/// Longest wait of [`PtyPair::write_master`] for room in the pty buffer.
pub const WRITE_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(2);

/// Longest single wait for room (so a full buffer is re-checked, never waited on forever).
const WRITE_POLL: std::time::Duration = std::time::Duration::from_millis(5);

/// Waits up to `timeout` until `fd` can take bytes (a time-out or an interrupted wait is
/// not an error: the caller retries the write and judges the time).
fn poll_writable(fd: std::os::fd::RawFd, timeout: std::time::Duration) -> io::Result<()> {
    let mut pfd = libc::pollfd {
        fd,
        events: libc::POLLOUT,
        revents: 0,
    };
    let ms = libc::c_int::try_from(timeout.as_millis())
        .unwrap_or(libc::c_int::MAX)
        .max(1);
    // SAFETY: one valid pollfd on the stack, count 1.
    let rc = unsafe { libc::poll(&mut pfd, 1, ms) };
    if rc < 0 {
        let e = io::Error::last_os_error();
        if e.kind() != io::ErrorKind::Interrupted {
            return Err(e);
        }
    }
    Ok(())
}

/// Waits up to `timeout` until `fd` has bytes to read (or a hang-up / error to report).
/// Returns false on time-out. Never allocates: drivers use it instead of a read time-out,
/// because `serialport` builds a boxed error message for every timed-out read.
///
/// # Errors
/// The OS error of `poll` (an interrupted wait counts as a time-out).
pub fn poll_readable(fd: std::os::fd::RawFd, timeout: std::time::Duration) -> io::Result<bool> {
    let mut pfd = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let ms = libc::c_int::try_from(timeout.as_millis()).unwrap_or(libc::c_int::MAX);
    // SAFETY: one valid pollfd on the stack, count 1.
    let rc = unsafe { libc::poll(&mut pfd, 1, ms) };
    if rc < 0 {
        let e = io::Error::last_os_error();
        return if e.kind() == io::ErrorKind::Interrupted {
            Ok(false)
        } else {
            Err(e)
        };
    }
    Ok(rc > 0)
}

fn make_raw(fd: libc::c_int) -> io::Result<()> {
    // SAFETY: termios is plain old data; tcgetattr fills it, cfmakeraw edits it in place and
    // tcsetattr reads it.
    unsafe {
        let mut t: libc::termios = core::mem::zeroed();
        if libc::tcgetattr(fd, &mut t) != 0 {
            return Err(io::Error::last_os_error());
        }
        libc::cfmakeraw(&mut t);
        if libc::tcsetattr(fd, libc::TCSANOW, &t) != 0 {
            return Err(io::Error::last_os_error());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serialport::SerialPort;
    use std::time::Duration;

    #[test]
    fn bytes_cross_and_the_master_sees_the_slave_baud() {
        let mut pty = PtyPair::open().unwrap();
        let path = pty.slave_path().to_string_lossy().into_owned();
        let mut port = serialport::TTYPort::open(
            &serialport::new(&path, 9600).timeout(Duration::from_millis(200)),
        )
        .unwrap();
        assert_eq!(pty.slave_baud().unwrap(), 9600);
        port.set_baud_rate(500_000).unwrap();
        assert_eq!(pty.slave_baud().unwrap(), 500_000);
        port.write_all(&[0x02, 0x00, 0x06]).unwrap();
        let mut buf = [0u8; 16];
        let mut got = Vec::new();
        while got.len() < 3 {
            let n = pty
                .read_master(&mut buf, Duration::from_millis(500))
                .unwrap();
            assert!(n > 0, "no bytes reached the master");
            got.extend_from_slice(&buf[..n]);
        }
        assert_eq!(got, [0x02, 0x00, 0x06]);
        pty.write_master(&[0x15, 0x03]).unwrap();
        let mut back = [0u8; 2];
        port.read_exact(&mut back).unwrap();
        assert_eq!(back, [0x15, 0x03]);
    }

    #[test]
    fn a_write_nobody_reads_gives_up_after_its_bound() {
        let mut pty = PtyPair::open().unwrap();
        let big = vec![0x55u8; 1 << 20];
        let t0 = std::time::Instant::now();
        let e = pty
            .write_master_within(&big, Duration::from_millis(100))
            .unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::TimedOut);
        let took = t0.elapsed();
        assert!(
            took >= Duration::from_millis(100) && took < Duration::from_secs(2),
            "{took:?}"
        );
    }
}
