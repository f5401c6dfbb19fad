//! `candump -L` log files: writer (a [`CanBackend`] that records what would be sent) and
//! reader (replays a recorded log).
//!
//! One frame a line: `(<seconds>.<microseconds>) <interface> <id>#<data hex>`, standard ids
//! with 3 hex digits, extended with 8, data in upper-case hex. The writer's timestamp is
//! `epoch_micros + at` so a run on a simulated clock gives the same log, bit for bit. The
//! reader accepts exactly this format (can-utils' `log2asc` silently skips anything else, so
//! a reader that refused less would hide broken logs) and reports the line of any error.

use std::io::{BufRead, ErrorKind, Write};

use super::{CanBackend, RxEvent, TxError};
use crate::time::Instant;
use crate::wire::can::{CanFrame, CanId};

/// Longest line the writer produces: `(` 20 `.` 6 `) ` iface(≤16) ` ` 8 `#` 16 `\n`.
const MAX_LINE: usize = 80;
/// Longest interface name (Linux `IFNAMSIZ` less its NUL).
const MAX_IFACE_LEN: usize = 15;

/// Writes one frame in `candump -L` form into `out`; returns the length (newline included).
pub fn format_line(micros: i64, iface: &str, frame: &CanFrame, out: &mut [u8; MAX_LINE]) -> usize {
    let mut w = Cursor { buf: out, n: 0 };
    let micros = micros.max(0);
    let _ = write!(
        w,
        "({}.{:06}) {} ",
        micros / 1_000_000,
        micros % 1_000_000,
        iface
    );
    let _ = match frame.id() {
        CanId::Standard(id) => write!(w, "{id:03X}#"),
        CanId::Extended(id) => write!(w, "{id:08X}#"),
    };
    for b in frame.data() {
        let _ = write!(w, "{b:02X}");
    }
    let _ = w.write_all(b"\n");
    w.n
}

struct Cursor<'a> {
    buf: &'a mut [u8; MAX_LINE],
    n: usize,
}

impl Write for Cursor<'_> {
    fn write(&mut self, data: &[u8]) -> std::io::Result<usize> {
        let room = MAX_LINE - self.n;
        let k = data.len().min(room);
        self.buf[self.n..self.n + k].copy_from_slice(&data[..k]);
        self.n += k;
        Ok(k)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// A log file as a transmit backend.
#[derive(Debug)]
pub struct CandumpWriter<W: Write> {
    out: W,
    iface: heapless::String<16>,
    epoch_micros: i64,
    frames: u64,
}

impl<W: Write> CandumpWriter<W> {
    /// A writer naming interface `iface` (truncated to 16 bytes) with timestamps
    /// `epoch_micros + at`.
    pub fn new(out: W, iface: &str, epoch_micros: i64) -> Self {
        let mut name = heapless::String::new();
        for c in iface.chars().filter(|c| c.is_ascii_graphic()) {
            if name.push(c).is_err() {
                break;
            }
        }
        Self {
            out,
            iface: name,
            epoch_micros,
            frames: 0,
        }
    }

    /// Frames written.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Flushes and returns the writer.
    ///
    /// # Errors
    /// The flush error.
    pub fn into_inner(mut self) -> std::io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

impl<W: Write + Send> CanBackend for CandumpWriter<W> {
    fn try_send(&mut self, frame: &CanFrame, at: Instant) -> Result<(), TxError> {
        let mut line = [0u8; MAX_LINE];
        let n = format_line(
            self.epoch_micros.saturating_add(at.micros),
            &self.iface,
            frame,
            &mut line,
        );
        self.out.write_all(&line[..n]).map_err(|e| match e.kind() {
            ErrorKind::WouldBlock => TxError::WouldBlock,
            k => TxError::Io(k),
        })?;
        self.frames += 1;
        Ok(())
    }

    fn try_recv(&mut self) -> Result<Option<RxEvent>, TxError> {
        Ok(None)
    }
}

/// Why a log line could not be read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CandumpError {
    /// The line is not `(<s>.<us>) <iface> <id>#<hex>`.
    Syntax,
    /// The identifier has the wrong number of digits or is out of range.
    BadId,
    /// Odd number of hex digits, a non-hex digit, or more than 8 bytes.
    BadData,
    /// CAN FD (`##`) or remote (`R`) frames are not part of this interface.
    Unsupported,
}

impl core::fmt::Display for CandumpError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            CandumpError::Syntax => f.write_str("line is not `(<s>.<us>) <iface> <id>#<hex>`"),
            CandumpError::BadId => {
                f.write_str("identifier has the wrong number of digits or is out of range")
            }
            CandumpError::BadData => {
                f.write_str("odd number of hex digits, a non-hex digit or more than 8 bytes")
            }
            CandumpError::Unsupported => {
                f.write_str("CAN FD (##) and remote (R) frames are not part of this interface")
            }
        }
    }
}

impl core::error::Error for CandumpError {}

/// One parsed log line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogRecord<'a> {
    /// Timestamp in microseconds.
    pub micros: i64,
    /// Interface name.
    pub iface: &'a str,
    /// The frame.
    pub frame: CanFrame,
}

/// Parses one line (without its newline).
///
/// # Errors
/// [`CandumpError`] when the line is not a classic data frame in `candump -L` form.
pub fn parse_line(line: &str) -> Result<LogRecord<'_>, CandumpError> {
    let rest = line.strip_prefix('(').ok_or(CandumpError::Syntax)?;
    let (ts, rest) = rest.split_once(") ").ok_or(CandumpError::Syntax)?;
    let (secs, us) = ts.split_once('.').ok_or(CandumpError::Syntax)?;
    if secs.is_empty()
        || us.len() != 6
        || !secs.bytes().chain(us.bytes()).all(|b| b.is_ascii_digit())
    {
        return Err(CandumpError::Syntax);
    }
    let secs: i64 = secs.parse().map_err(|_| CandumpError::Syntax)?;
    let us: i64 = us.parse().map_err(|_| CandumpError::Syntax)?;
    let micros = secs
        .checked_mul(1_000_000)
        .and_then(|s| s.checked_add(us))
        .ok_or(CandumpError::Syntax)?;
    let (iface, rest) = rest.split_once(' ').ok_or(CandumpError::Syntax)?;
    // A Linux interface name: 1 to 15 printable characters (IFNAMSIZ 16 with its NUL). The
    // fuzzer found names with NUL bytes and of any length, which no log line can carry back.
    if iface.is_empty()
        || iface.len() > MAX_IFACE_LEN
        || !iface.bytes().all(|b| b.is_ascii_graphic())
    {
        return Err(CandumpError::Syntax);
    }
    let (id, data) = rest.split_once('#').ok_or(CandumpError::Syntax)?;
    if data.starts_with('#') || data.starts_with('R') {
        return Err(CandumpError::Unsupported);
    }
    if !id.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(CandumpError::BadId);
    }
    let raw = u32::from_str_radix(id, 16).map_err(|_| CandumpError::BadId)?;
    let id = match id.len() {
        3 => CanId::standard(raw),
        8 => CanId::extended(raw),
        _ => return Err(CandumpError::BadId),
    }
    .map_err(|_| CandumpError::BadId)?;
    if data.len() % 2 != 0 || data.len() > 16 || !data.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(CandumpError::BadData);
    }
    let mut bytes = [0u8; 8];
    for (k, slot) in bytes.iter_mut().take(data.len() / 2).enumerate() {
        *slot =
            u8::from_str_radix(&data[2 * k..2 * k + 2], 16).map_err(|_| CandumpError::BadData)?;
    }
    let frame = CanFrame::new(id, &bytes[..data.len() / 2]).map_err(|_| CandumpError::BadData)?;
    Ok(LogRecord {
        micros,
        iface,
        frame,
    })
}

/// Reads a log line by line into one reused buffer.
#[derive(Debug)]
pub struct CandumpReader<R: BufRead> {
    input: R,
    line: String,
    line_no: usize,
}

/// A read error with the 1-based line it happened on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReadError {
    /// The line is malformed.
    Line(usize, CandumpError),
    /// The input failed.
    Io(ErrorKind),
}

impl core::fmt::Display for ReadError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ReadError::Line(line, e) => write!(f, "candump line {line}: {e}"),
            ReadError::Io(kind) => write!(f, "reading the candump log failed: {kind}"),
        }
    }
}

impl core::error::Error for ReadError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            ReadError::Line(_, e) => Some(e),
            _ => None,
        }
    }
}

impl<R: BufRead> CandumpReader<R> {
    /// A reader over `input`.
    pub fn new(input: R) -> Self {
        Self {
            input,
            line: String::with_capacity(128),
            line_no: 0,
        }
    }

    /// The next record as (timestamp µs, frame); `None` at the end. Empty lines are skipped.
    ///
    /// # Errors
    /// [`ReadError::Line`] for a malformed line (the reader can go on with the next one),
    /// [`ReadError::Io`].
    pub fn next_frame(&mut self) -> Result<Option<(i64, CanFrame)>, ReadError> {
        loop {
            self.line.clear();
            let n = self
                .input
                .read_line(&mut self.line)
                .map_err(|e| ReadError::Io(e.kind()))?;
            if n == 0 {
                return Ok(None);
            }
            self.line_no += 1;
            let l = self.line.trim_end_matches(['\n', '\r']);
            if l.is_empty() {
                continue;
            }
            return parse_line(l)
                .map(|r| Some((r.micros, r.frame)))
                .map_err(|e| ReadError::Line(self.line_no, e));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_example_line_of_can_wire_md() {
        let r = parse_line("(1765612800.000000) can0 500#0732F720FEAFFBF8").unwrap();
        assert_eq!(r.micros, 1_765_612_800_000_000);
        assert_eq!(r.iface, "can0");
        assert_eq!(r.frame.id(), CanId::Standard(0x500));
        assert_eq!(
            r.frame.data(),
            &[0x07, 0x32, 0xF7, 0x20, 0xFE, 0xAF, 0xFB, 0xF8]
        );
        let mut out = [0u8; MAX_LINE];
        let n = format_line(r.micros, "can0", &r.frame, &mut out);
        assert_eq!(
            &out[..n],
            b"(1765612800.000000) can0 500#0732F720FEAFFBF8\n"
        );
    }

    #[test]
    fn extended_and_empty_frames() {
        let f = CanFrame::new(CanId::extended(0x18FF_0001).unwrap(), &[]).unwrap();
        let mut out = [0u8; MAX_LINE];
        let n = format_line(1_500_042, "vcan1", &f, &mut out);
        assert_eq!(&out[..n], b"(1.500042) vcan1 18FF0001#\n");
        let r = parse_line("(1.500042) vcan1 18FF0001#").unwrap();
        assert_eq!((r.micros, r.frame), (1_500_042, f));
    }

    #[test]
    fn interface_names_a_log_line_can_carry_back() {
        // Found by fuzz/fuzz_targets/candump_line.rs: a name with NUL bytes (or longer than
        // IFNAMSIZ) parsed, and its line could not be written back.
        assert_eq!(
            parse_line("(0.002000) can\0\0 0A0#00"),
            Err(CandumpError::Syntax)
        );
        assert_eq!(
            parse_line("(0.002000) can0123456789abcdef 0A0#00"),
            Err(CandumpError::Syntax)
        );
        assert!(parse_line("(0.002000) can012345678901 0A0#00").is_ok());
    }

    #[test]
    fn malformed_lines() {
        assert_eq!(
            parse_line("1.000000 can0 100#00"),
            Err(CandumpError::Syntax)
        );
        assert_eq!(parse_line("(1.0) can0 100#00"), Err(CandumpError::Syntax));
        assert_eq!(
            parse_line("(1.000000) can0 1000#00"),
            Err(CandumpError::BadId)
        );
        assert_eq!(
            parse_line("(1.000000) can0 800#00"),
            Err(CandumpError::BadId)
        );
        assert_eq!(
            parse_line("(1.000000) can0 100#0"),
            Err(CandumpError::BadData)
        );
        assert_eq!(
            parse_line("(1.000000) can0 100#001122334455667788"),
            Err(CandumpError::BadData)
        );
        assert_eq!(
            parse_line("(1.000000) can0 100#ZZ"),
            Err(CandumpError::BadData)
        );
        assert_eq!(
            parse_line("(1.000000) can0 100##1AA"),
            Err(CandumpError::Unsupported)
        );
        assert_eq!(
            parse_line("(1.000000) can0 100#R"),
            Err(CandumpError::Unsupported)
        );
    }

    #[test]
    fn writer_then_reader_round_trip() {
        let mut w = CandumpWriter::new(Vec::new(), "can0", 1_000_000_000_000);
        let frames: Vec<CanFrame> = (0..5u8)
            .map(|k| {
                CanFrame::new(CanId::standard(0x100 + u32::from(k)).unwrap(), &[k; 8]).unwrap()
            })
            .collect();
        for (k, f) in frames.iter().enumerate() {
            w.try_send(f, Instant::from_millis(10 * k as i64)).unwrap();
        }
        assert_eq!(w.frames(), 5);
        let mut bytes = w.into_inner().unwrap();
        bytes.extend_from_slice(b"garbage\n");
        let mut r = CandumpReader::new(bytes.as_slice());
        for (k, f) in frames.iter().enumerate() {
            assert_eq!(
                r.next_frame().unwrap(),
                Some((1_000_000_000_000 + 10_000 * k as i64, *f))
            );
        }
        assert_eq!(
            r.next_frame(),
            Err(ReadError::Line(6, CandumpError::Syntax))
        );
        assert_eq!(r.next_frame(), Ok(None));
    }
}
