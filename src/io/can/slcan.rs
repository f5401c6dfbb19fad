//! slcan (Lawicel serial-line CAN) over a serial port: the line codec and the backend.
//!
//! Lines end in `\r`. Frames: `t<iii><l><dd…>` (standard id, 3 hex digits, length digit,
//! 2 hex digits per byte) and `T<iiiiiiii><l><dd…>` (extended); received frames may carry a
//! 4-hex-digit timestamp after the data, which is ignored. The adapter answers `\r` (OK) or
//! `\a` (BEL, error). Commands: `S0`…`S8` bit rate, `O` open, `C` close.
//!
//! [`Slcan::open`] opens the port with the `serialport` crate and sends `C`, `S<n>`, `O`;
//! it does not wait for the answers (some adapters and every pty peer stay silent) but
//! [`Slcan::try_recv`] counts `\a` answers as bus errors. Reading is non-blocking through a
//! fixed line buffer; an over-long or malformed line is dropped and counted, and the reader
//! resynchronises at the next `\r` or `\a`.

use std::io::{ErrorKind, Read, Write};

use super::{CanBackend, RxEvent, TxError};
use crate::time::Instant;
use crate::wire::can::{CanFrame, CanId};

/// Longest line: `T` + 8 id + 1 length + 16 data + 4 timestamp + `\r`.
pub const MAX_LINE: usize = 31;

/// Why a line is not a valid slcan frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SlcanError {
    /// A character that is not a hex digit where one is required.
    BadHex,
    /// The length digit is above 8 or the line is shorter than it says.
    BadLength,
    /// The identifier is out of range for its kind.
    BadId,
    /// The line is longer than [`MAX_LINE`].
    TooLong,
}

impl core::fmt::Display for SlcanError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            SlcanError::BadHex => {
                f.write_str("slcan line has a non-hex character where a hex digit is required")
            }
            SlcanError::BadLength => {
                f.write_str("slcan length digit above 8 or line shorter than it says")
            }
            SlcanError::BadId => f.write_str("slcan identifier out of range for its kind"),
            SlcanError::TooLong => write!(f, "slcan line longer than {MAX_LINE} bytes"),
        }
    }
}

impl core::error::Error for SlcanError {}

/// One parsed line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SlcanLine {
    /// A data frame.
    Frame(CanFrame),
    /// A remote-frame request (`r`/`R`); not used by the vehicle interface.
    Remote,
    /// An empty line: the adapter's OK.
    Ack,
    /// Any other command or answer (first byte).
    Other(u8),
}

/// The `S<n>` code of a bit rate, `None` when slcan has none for it.
pub fn bitrate_code(bitrate: u32) -> Option<u8> {
    Some(match bitrate {
        10_000 => b'0',
        20_000 => b'1',
        50_000 => b'2',
        100_000 => b'3',
        125_000 => b'4',
        250_000 => b'5',
        500_000 => b'6',
        800_000 => b'7',
        1_000_000 => b'8',
        _ => return None,
    })
}

const HEX: &[u8; 16] = b"0123456789ABCDEF";

/// Writes the transmit command of `frame` (with its final `\r`) into `out`; returns its length.
pub fn encode_frame(frame: &CanFrame, out: &mut [u8; MAX_LINE]) -> usize {
    let mut n = 0;
    let mut put = |b: u8, n: &mut usize| {
        out[*n] = b;
        *n += 1;
    };
    let (cmd, digits, id) = match frame.id() {
        CanId::Standard(id) => (b't', 3, u32::from(id)),
        CanId::Extended(id) => (b'T', 8, id),
    };
    put(cmd, &mut n);
    for k in (0..digits).rev() {
        put(HEX[((id >> (4 * k)) & 0xF) as usize], &mut n);
    }
    put(b'0' + frame.len() as u8, &mut n);
    for &b in frame.data() {
        put(HEX[usize::from(b >> 4)], &mut n);
        put(HEX[usize::from(b & 0xF)], &mut n);
    }
    put(b'\r', &mut n);
    n
}

fn hex(c: u8) -> Result<u8, SlcanError> {
    match c {
        b'0'..=b'9' => Ok(c - b'0'),
        b'a'..=b'f' => Ok(c - b'a' + 10),
        b'A'..=b'F' => Ok(c - b'A' + 10),
        _ => Err(SlcanError::BadHex),
    }
}

/// Parses one line without its terminator.
///
/// # Errors
/// [`SlcanError`] for a malformed frame line.
pub fn parse_line(line: &[u8]) -> Result<SlcanLine, SlcanError> {
    if line.len() > MAX_LINE {
        return Err(SlcanError::TooLong);
    }
    let Some(&first) = line.first() else {
        return Ok(SlcanLine::Ack);
    };
    let digits = match first {
        b't' => 3,
        b'T' => 8,
        b'r' | b'R' => return Ok(SlcanLine::Remote),
        other => return Ok(SlcanLine::Other(other)),
    };
    if line.len() < 2 + digits {
        return Err(SlcanError::BadLength);
    }
    let mut id = 0u32;
    for &c in &line[1..1 + digits] {
        id = (id << 4) | u32::from(hex(c)?);
    }
    let len = usize::from(hex(line[1 + digits])?);
    if len > 8 {
        return Err(SlcanError::BadLength);
    }
    let data_hex = &line[2 + digits..];
    // Exactly the data, or the data plus a 4-digit timestamp.
    if data_hex.len() != 2 * len && data_hex.len() != 2 * len + 4 {
        return Err(SlcanError::BadLength);
    }
    let mut data = [0u8; 8];
    for (k, slot) in data.iter_mut().take(len).enumerate() {
        *slot = (hex(data_hex[2 * k])? << 4) | hex(data_hex[2 * k + 1])?;
    }
    for &c in &data_hex[2 * len..] {
        hex(c)?;
    }
    let id = if digits == 3 {
        CanId::standard(id)
    } else {
        CanId::extended(id)
    }
    .map_err(|_| SlcanError::BadId)?;
    CanFrame::new(id, &data[..len])
        .map(SlcanLine::Frame)
        .map_err(|_| SlcanError::BadLength)
}

/// Counters of the slcan link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SlcanCounts {
    /// Malformed or over-long lines dropped.
    pub malformed: u64,
    /// `\a` error answers from the adapter.
    pub nacks: u64,
    /// `\r` OK answers.
    pub acks: u64,
}

/// An slcan adapter on a byte stream (a serial port, or anything `Read + Write`).
#[derive(Debug)]
pub struct Slcan<P> {
    port: P,
    /// The line being received (up to `\r`).
    line: heapless::Vec<u8, MAX_LINE>,
    overflow: bool,
    buf: [u8; 256],
    buf_pos: usize,
    buf_len: usize,
    tail: [u8; MAX_LINE],
    tail_pos: usize,
    tail_len: usize,
    counts: SlcanCounts,
}

impl Slcan<Box<dyn serialport::SerialPort>> {
    /// Opens serial port `path` at `tty_baud` (8N1, no flow control), sets the CAN bit rate
    /// and opens the channel (`C`, `S<n>`, `O`).
    ///
    /// # Errors
    /// The port cannot be opened or written, or `bitrate` has no slcan code
    /// (`InvalidInput`).
    pub fn open(path: &str, tty_baud: u32, bitrate: u32) -> std::io::Result<Self> {
        let code = bitrate_code(bitrate).ok_or_else(|| {
            std::io::Error::new(ErrorKind::InvalidInput, "bit rate has no slcan code")
        })?;
        let port = serialport::new(path, tty_baud)
            .timeout(std::time::Duration::from_millis(1))
            .open()
            .map_err(std::io::Error::from)?;
        let mut s = Self::new(port);
        s.port.write_all(b"C\r")?;
        s.port.write_all(&[b'S', code, b'\r'])?;
        s.port.write_all(b"O\r")?;
        s.port.flush()?;
        Ok(s)
    }
}

/// A serial port that never waits and never allocates: `read` and `write` first poll the
/// descriptor without blocking and report `WouldBlock` when it is not ready (a plain
/// `serialport` read that times out builds a boxed error message, i.e. allocates, which the
/// running task must not do).
#[derive(Debug)]
pub struct NonBlockingTty(serialport::TTYPort);

impl NonBlockingTty {
    fn ready(&self, events: libc::c_short) -> bool {
        use std::os::fd::AsRawFd;
        let mut pfd = libc::pollfd {
            fd: self.0.as_raw_fd(),
            events,
            revents: 0,
        };
        // SAFETY: one valid pollfd on the stack, count 1, timeout 0 (never waits).
        #[allow(unsafe_code)]
        let r = unsafe { libc::poll(&mut pfd, 1, 0) };
        r > 0 && pfd.revents != 0
    }
}

impl Read for NonBlockingTty {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if !self.ready(libc::POLLIN) {
            return Err(ErrorKind::WouldBlock.into());
        }
        self.0.read(buf)
    }
}

impl Write for NonBlockingTty {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if !self.ready(libc::POLLOUT) {
            return Err(ErrorKind::WouldBlock.into());
        }
        self.0.write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.0.flush()
    }
}

impl Slcan<NonBlockingTty> {
    /// Opens tty `path` like [`Slcan::open`], for the running task: the port never waits
    /// and never allocates after this call.
    ///
    /// # Errors
    /// As [`Slcan::open`].
    pub fn open_tty(path: &str, tty_baud: u32, bitrate: u32) -> std::io::Result<Self> {
        let code = bitrate_code(bitrate).ok_or_else(|| {
            std::io::Error::new(ErrorKind::InvalidInput, "bit rate has no slcan code")
        })?;
        let port = serialport::TTYPort::open(
            &serialport::new(path, tty_baud).timeout(std::time::Duration::from_millis(100)),
        )
        .map_err(std::io::Error::from)?;
        let mut s = Self::new(NonBlockingTty(port));
        for cmd in [&b"C\r"[..], &[b'S', code, b'\r'], b"O\r"] {
            s.port.0.write_all(cmd)?;
        }
        s.port.0.flush()?;
        Ok(s)
    }
}

impl<P: Read + Write> Slcan<P> {
    /// An slcan link over an already configured stream.
    pub fn new(port: P) -> Self {
        Self {
            port,
            line: heapless::Vec::new(),
            overflow: false,
            buf: [0; 256],
            buf_pos: 0,
            buf_len: 0,
            tail: [0; MAX_LINE],
            tail_pos: 0,
            tail_len: 0,
            counts: SlcanCounts::default(),
        }
    }

    /// The link's counters.
    pub fn counts(&self) -> SlcanCounts {
        self.counts
    }

    /// The underlying stream.
    pub fn get_mut(&mut self) -> &mut P {
        &mut self.port
    }

    fn fill(&mut self) -> Result<bool, TxError> {
        match self.port.read(&mut self.buf) {
            Ok(0) => Ok(false),
            Ok(n) => {
                self.buf_pos = 0;
                self.buf_len = n;
                Ok(true)
            }
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                ) =>
            {
                Ok(false)
            }
            Err(e) => Err(TxError::Io(e.kind())),
        }
    }
}

impl<P: Write> Slcan<P> {
    /// Writes as much of the pending line as the port takes now.
    fn flush_tail(&mut self) -> Result<(), TxError> {
        while self.tail_pos < self.tail_len {
            match self.port.write(&self.tail[self.tail_pos..self.tail_len]) {
                Ok(0) => return Err(TxError::Io(ErrorKind::WriteZero)),
                Ok(n) => self.tail_pos += n,
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                    return Ok(())
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(TxError::Io(e.kind())),
            }
        }
        Ok(())
    }

    /// True when a partly written line is still waiting for the port.
    pub fn has_pending_output(&self) -> bool {
        self.tail_pos < self.tail_len
    }
}

impl<P: Read + Write + Send> CanBackend for Slcan<P> {
    fn try_send(&mut self, frame: &CanFrame, _at: Instant) -> Result<(), TxError> {
        // Finish a line a previous call could only partly write, so lines never interleave.
        self.flush_tail()?;
        if self.tail_pos < self.tail_len {
            return Err(TxError::WouldBlock);
        }
        let n = encode_frame(frame, &mut self.tail);
        self.tail_pos = 0;
        self.tail_len = n;
        self.flush_tail()?;
        if self.tail_pos == 0 {
            // Nothing of this line went out: the frame is not sent.
            self.tail_len = 0;
            return Err(TxError::WouldBlock);
        }
        // Started: the rest follows on the next calls; the frame counts as sent.
        Ok(())
    }

    fn try_recv(&mut self) -> Result<Option<RxEvent>, TxError> {
        loop {
            if self.buf_pos >= self.buf_len && !self.fill()? {
                return Ok(None);
            }
            while self.buf_pos < self.buf_len {
                let b = self.buf[self.buf_pos];
                self.buf_pos += 1;
                if b == b'\r' || b == 0x07 {
                    let overflow = core::mem::replace(&mut self.overflow, false);
                    let line = core::mem::take(&mut self.line);
                    if b == 0x07 {
                        self.counts.nacks += 1;
                        return Ok(Some(RxEvent::BusError));
                    }
                    if overflow {
                        self.counts.malformed += 1;
                        log::debug!("slcan: {}", SlcanError::TooLong);
                        continue;
                    }
                    match parse_line(&line) {
                        Ok(SlcanLine::Frame(f)) => return Ok(Some(RxEvent::Frame(f))),
                        Ok(SlcanLine::Ack) => self.counts.acks += 1,
                        Ok(SlcanLine::Remote) => {}
                        Ok(SlcanLine::Other(c)) => return Ok(Some(RxEvent::Command(c))),
                        Err(e) => {
                            self.counts.malformed += 1;
                            log::debug!("slcan: line dropped: {e}");
                        }
                    }
                } else if self.line.push(b).is_err() {
                    self.overflow = true;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Cursor;

    fn frame(id: u32, data: &[u8]) -> CanFrame {
        CanFrame::new(CanId::standard(id).unwrap(), data).unwrap()
    }

    #[test]
    fn encodes_standard_and_extended() {
        let mut out = [0u8; MAX_LINE];
        let n = encode_frame(&frame(0x101, &[0x00, 0xAB, 0x7F]), &mut out);
        assert_eq!(&out[..n], b"t101300AB7F\r");
        let e = CanFrame::new(CanId::extended(0x1ABC_DEF0).unwrap(), &[1; 8]).unwrap();
        let n = encode_frame(&e, &mut out);
        assert_eq!(&out[..n], b"T1ABCDEF080101010101010101\r");
        let n = encode_frame(&frame(0x7FF, &[]), &mut out);
        assert_eq!(&out[..n], b"t7FF0\r");
    }

    #[test]
    fn parses_frames_with_and_without_timestamp() {
        assert_eq!(
            parse_line(b"t1012abcd"),
            Ok(SlcanLine::Frame(frame(0x101, &[0xAB, 0xCD])))
        );
        assert_eq!(
            parse_line(b"t1012ABCD1234"),
            Ok(SlcanLine::Frame(frame(0x101, &[0xAB, 0xCD])))
        );
        assert_eq!(parse_line(b""), Ok(SlcanLine::Ack));
        assert_eq!(parse_line(b"S6"), Ok(SlcanLine::Other(b'S')));
        assert_eq!(parse_line(b"r1010"), Ok(SlcanLine::Remote));
    }

    #[test]
    fn malformed_lines_are_errors() {
        assert_eq!(parse_line(b"t10"), Err(SlcanError::BadLength));
        assert_eq!(parse_line(b"t1019"), Err(SlcanError::BadLength), "length 9");
        assert_eq!(
            parse_line(b"t1012AB"),
            Err(SlcanError::BadLength),
            "short data"
        );
        assert_eq!(parse_line(b"t1G12ABCD"), Err(SlcanError::BadHex));
        assert_eq!(parse_line(b"t1012ABCG"), Err(SlcanError::BadHex));
        assert_eq!(parse_line(b"t8001AB"), Err(SlcanError::BadId));
        assert_eq!(parse_line(b"T200000001AB"), Err(SlcanError::BadId));
        assert_eq!(parse_line(&[b't'; 40]), Err(SlcanError::TooLong));
    }

    #[test]
    fn stream_reader_resynchronises_and_counts() {
        let mut input = Vec::new();
        input.extend_from_slice(b"O\r\rt1011AA\r");
        input.extend_from_slice(&[b'x'; 50]); // over-long garbage
        input.extend_from_slice(b"\rtZZZ\r\x07t1020\r");
        let mut s = Slcan::new(Cursor::new(input));
        let mut ev = Vec::new();
        while let Some(e) = s.try_recv().unwrap() {
            ev.push(e);
        }
        assert_eq!(
            ev,
            vec![
                RxEvent::Command(b'O'),
                RxEvent::Frame(frame(0x101, &[0xAA])),
                RxEvent::BusError,
                RxEvent::Frame(frame(0x102, &[])),
            ]
        );
        assert_eq!(
            s.counts(),
            SlcanCounts {
                malformed: 2,
                nacks: 1,
                acks: 1
            }
        );
    }

    /// Takes `room` bytes per call, then says "would block".
    struct Trickle {
        out: Vec<u8>,
        room: usize,
    }
    impl Read for Trickle {
        fn read(&mut self, _: &mut [u8]) -> std::io::Result<usize> {
            Err(ErrorKind::WouldBlock.into())
        }
    }
    impl Write for Trickle {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            if self.room == 0 {
                return Err(ErrorKind::WouldBlock.into());
            }
            let n = b.len().min(self.room);
            self.room -= n;
            self.out.extend_from_slice(&b[..n]);
            Ok(n)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn partial_writes_never_interleave_lines() {
        let mut s = Slcan::new(Trickle {
            out: vec![],
            room: 0,
        });
        let a = frame(0x100, &[1, 2, 3, 4]);
        let b = frame(0x101, &[5, 6]);
        assert_eq!(s.try_send(&a, Instant::default()), Err(TxError::WouldBlock));
        s.get_mut().room = 5;
        assert_eq!(
            s.try_send(&a, Instant::default()),
            Ok(()),
            "started: committed"
        );
        assert!(s.has_pending_output());
        assert_eq!(s.try_send(&b, Instant::default()), Err(TxError::WouldBlock));
        s.get_mut().room = 100;
        assert_eq!(s.try_send(&b, Instant::default()), Ok(()));
        assert!(!s.has_pending_output());
        assert_eq!(
            s.get_mut().out.as_slice(),
            b"t100401020304\rt10120506\r".as_slice()
        );
    }

    #[test]
    fn send_writes_the_line() {
        let mut s = Slcan::new(Cursor::new(Vec::new()));
        s.try_send(&frame(0x200, &[1, 2]), Instant::default())
            .unwrap();
        assert_eq!(s.get_mut().get_ref().as_slice(), b"t20020102\r");
        assert_eq!(bitrate_code(500_000), Some(b'6'));
        assert_eq!(bitrate_code(123), None);
    }
}
