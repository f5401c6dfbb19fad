//! SICK CoLa-A (ASCII) and CoLa-B (binary) telegrams of the LMS1xx/LMS5xx/TiM/MRS scanners.
//!
//! ```text
//! CoLa-A:  02 | ASCII tokens separated by single spaces | 03          (no checksum)
//! CoLa-B:  02 02 02 02 | payload length u32 BE | payload | XOR of the payload bytes
//! payload: "sXX" command type, ' ', name, ' ', body     (sFA: "sFA" + error code)
//! ```
//! CoLa-A numbers are upper-case hex, or decimal with a sign (`+12`, `-5`); CoLa-B integers
//! are big-endian. [`ColaA`] and [`ColaB`] are stream [`Format`]s for
//! [`crate::wire::framer::Framer`]; [`frame_payload`] checks a frame and returns its payload;
//! [`parse_message`] splits a payload into [`Message`]; [`decode_scandata`] fills a
//! [`Scan`] from an `LMDscandata` body in either framing; [`Request`] builds what a driver
//! sends; [`emit_frame`] wraps any payload.
//!
//! `LMDscandata` body (CoLa-B byte offset from frame start / CoLa-A token index, counting
//! `sSN`=0, `LMDscandata`=1):
//! ```text
//!  24/2 version u16          26/3 device number u16    28/4 serial u32
//!  32/5-6 device status 2×u8 34/7 telegram counter u16 36/8 scan counter u16
//!  38/9 time since start-up u32 µs                     42/10 time of transmission u32 µs
//!  46/11-12 inputs 2×u8      48/13-14 outputs 2×u8     50/15 layer angle i16 (1/100°, MRS)
//!  52/16 scan frequency u32 (1/100 Hz)                 56/17 measurement frequency u32 (100 Hz)
//!  60/18 encoders u16, then per encoder: position u32, speed u16
//!  16-bit channels u16, then per channel:
//!        name 5 chars (DIST1-3, RSSI1-3, ANGL, VANG), scale f32, offset f32,
//!        start angle i32 (1/10000°), step u16 (1/10000°), count u16, count × u16
//!  8-bit channels u16, the same with count × u8
//!  position flag u16 [x y z f32, rotation x y z f32, rotation type u8, transmit name u8]
//!  name flag u16 [length u16, bytes]      comment flag u16 [length u16, bytes]
//!  time flag u16 [year u16, month day hour minute second u8, µs u32]
//!  event flag u16 [type 4 chars, encoder position u32, time u32 µs, angle i32]
//! ```
//! In CoLa-A every field is one token, except strings: a length token, one space, then
//! exactly that many bytes (which may contain spaces). Distance in mm = value × scale +
//! offset × 1000. A measurement frequency above 10000 (some MRS firmware sends it ×100) is
//! divided by 100. A body that ends cleanly at a trailer flag (older firmware) reads the
//! missing flags as 0.
//!
//! Promise: no input panics; errors are [`Error`] values; a scan that fails to decode is
//! left empty.
#![deny(unsafe_code)]

use crate::config::budget;
use crate::wire::framer::{Format, FrameError, Step};
use crate::wire::scan::{
    DeviceTime, Encoder, Label, Position, Scan, ScanEvent, Source, MAX_ENCODERS, MAX_POINTS,
};

/// Start of a CoLa-A frame (and each byte of the CoLa-B magic).
pub const STX: u8 = 0x02;
/// End of a CoLa-A frame.
pub const ETX: u8 = 0x03;
/// The four start bytes of a CoLa-B frame.
pub const B_MAGIC: [u8; 4] = [STX; 4];
/// CoLa-B header: magic and length.
pub const B_HEADER_LEN: usize = 8;
/// Longest frame accepted (`memory.toml` `[telegram] max_telegram_bytes`).
pub const MAX_FRAME_LEN: usize = budget::TELEGRAM_MAX_TELEGRAM_BYTES;
/// TCP port of CoLa-A by convention.
pub const PORT_A: u16 = 2111;
/// TCP port of CoLa-B by convention.
pub const PORT_B: u16 = 2112;
/// Password hash of the "authorised client" access level 3.
pub const AUTHORISED_CLIENT_PASSWORD: u32 = 0xF472_4744;
/// Name of the scan data telegram.
pub const SCANDATA: &[u8] = b"LMDscandata";

/// Errors of the CoLa wire layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Error {
    /// The frame or body ended before a field.
    Truncated,
    /// Frame markers (STX/ETX or the CoLa-B magic) or the length are wrong.
    BadFrame,
    /// CoLa-B XOR checksum mismatch.
    Checksum,
    /// The payload is not `sXX name ...`.
    BadCommand,
    /// The message is not an `LMDscandata` telegram.
    NotScanData,
    /// A CoLa-A token is not a number of the field's width.
    BadNumber,
    /// Bytes left after the last field.
    TrailingBytes,
    /// A channel has more points than [`MAX_POINTS`].
    TooManyPoints,
    /// A channel's point count differs from the first channel's.
    ChannelMismatch,
    /// A trailer flag is neither 0 nor 1.
    BadFlag,
    /// The output buffer is too small.
    BufferTooSmall,
    /// The device answered `sFA` with this error code (3 = variable unknown).
    Device(u16),
}

impl core::fmt::Display for Error {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Error::Truncated => f.write_str("CoLa frame or body ended before a field"),
            Error::BadFrame => f.write_str("CoLa frame markers or length are wrong"),
            Error::Checksum => f.write_str("CoLa-B XOR checksum does not match"),
            Error::BadCommand => f.write_str("CoLa payload is not `sXX name ...`"),
            Error::NotScanData => f.write_str("CoLa telegram is not LMDscandata"),
            Error::BadNumber => f.write_str("CoLa-A token is not a number of the field's width"),
            Error::TrailingBytes => f.write_str("bytes left after the last CoLa field"),
            Error::TooManyPoints => write!(f, "CoLa channel has more than {MAX_POINTS} points (memory.toml [scan] max_scan_points)"),
            Error::ChannelMismatch => f.write_str("CoLa channel point count differs from the first channel's"),
            Error::BadFlag => f.write_str("CoLa trailer flag is neither 0 nor 1"),
            Error::BufferTooSmall => f.write_str("output buffer too small for the CoLa telegram"),
            Error::Device(code) => write!(f, "device answered sFA error code {code}"),
        }
    }
}

impl core::error::Error for Error {}

/// The two framings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Framing {
    /// ASCII, STX/ETX (port 2111).
    A,
    /// Binary, magic + length + XOR (port 2112).
    B,
}

/// XOR of all bytes (the CoLa-B checksum).
pub fn xor(bytes: &[u8]) -> u8 {
    // Eight bytes at a time, then fold the lanes.
    let mut words = bytes.chunks_exact(8);
    let mut acc = 0u64;
    for w in &mut words {
        acc ^= u64::from_le_bytes(w.try_into().unwrap_or([0; 8]));
    }
    let lanes = acc.to_le_bytes().iter().fold(0, |a, &b| a ^ b);
    words.remainder().iter().fold(lanes, |a, &b| a ^ b)
}

/// Stream format of CoLa-A for [`crate::wire::framer::Framer`].
#[derive(Debug, Clone, Copy)]
pub struct ColaA;

/// Stream format of CoLa-B for [`crate::wire::framer::Framer`].
#[derive(Debug, Clone, Copy)]
pub struct ColaB;

/// A big-endian u32 from the first four bytes (0 when shorter).
fn be32(b: &[u8]) -> u32 {
    match b.get(..4) {
        Some(&[a, b, c, d]) => u32::from_be_bytes([a, b, c, d]),
        _ => 0,
    }
}

fn garbage_until_stx(buf: &[u8]) -> Step {
    let n = buf
        .iter()
        .skip(1)
        .position(|&b| b == STX)
        .map_or(buf.len(), |p| p + 1);
    Step::Skip {
        len: n,
        error: FrameError::Garbage,
    }
}

/// Index of the first byte outside 0x20–0x7E. Checks 32-byte blocks without early exit
/// first (the compiler vectorises that), then finds the byte inside the block.
fn first_non_printable(b: &[u8]) -> Option<usize> {
    let printable = |x: u8| x.wrapping_sub(0x20) < 0x5F;
    let mut blocks = b.chunks_exact(32);
    let mut at = 0;
    for c in &mut blocks {
        if c.iter().fold(true, |all, &x| all & printable(x)) {
            at += 32;
            continue;
        }
        return c.iter().position(|&x| !printable(x)).map(|p| at + p);
    }
    blocks
        .remainder()
        .iter()
        .position(|&x| !printable(x))
        .map(|p| at + p)
}

impl Format for ColaA {
    const MAX_FRAME_LEN: usize = MAX_FRAME_LEN;

    fn step(buf: &[u8]) -> Step {
        Self::step_from(buf, 0)
    }

    fn step_from(buf: &[u8], scanned: usize) -> Step {
        match buf.first() {
            None => Step::NeedMore,
            Some(&STX) => {
                // Bytes before `scanned` were printable (checked by the previous call).
                let from = scanned.max(1);
                let rest = buf.get(from..).unwrap_or(&[]);
                match first_non_printable(rest) {
                    None => Step::NeedMore,
                    Some(p) => {
                        let i = from + p;
                        match rest.get(p) {
                            Some(&ETX) => Step::Frame { len: i + 1 },
                            Some(&STX) => Step::Skip {
                                len: i,
                                error: FrameError::Unterminated,
                            },
                            _ => Step::Skip {
                                len: i,
                                error: FrameError::BadByte,
                            },
                        }
                    }
                }
            }
            Some(_) => garbage_until_stx(buf),
        }
    }
}

impl Format for ColaB {
    const MAX_FRAME_LEN: usize = MAX_FRAME_LEN;

    fn step(buf: &[u8]) -> Step {
        if buf.first() != Some(&STX) {
            return garbage_until_stx(buf);
        }
        if buf.iter().take(4).any(|&b| b != STX) {
            return Step::Skip {
                len: 1,
                error: FrameError::Garbage,
            };
        }
        let Some(len) = buf.get(4..8) else {
            return Step::NeedMore;
        };
        let plen = be32(len) as usize;
        if plen == 0 || plen > MAX_FRAME_LEN - B_HEADER_LEN - 1 {
            return Step::Skip {
                len: 1,
                error: FrameError::BadLength,
            };
        }
        let total = B_HEADER_LEN + plen + 1;
        let Some(frame) = buf.get(..total) else {
            return Step::NeedMore;
        };
        let payload = frame.get(B_HEADER_LEN..total - 1).unwrap_or(&[]);
        if frame.last().copied() != Some(xor(payload)) {
            return Step::Skip {
                len: 1,
                error: FrameError::Checksum,
            };
        }
        Step::Frame { len: total }
    }
}

/// Check a whole frame and return its payload (without markers, length and checksum).
///
/// # Errors
/// [`Error::BadFrame`] for wrong markers or length, [`Error::Checksum`] for a CoLa-B XOR
/// mismatch.
pub fn frame_payload(framing: Framing, frame: &[u8]) -> Result<&[u8], Error> {
    match framing {
        Framing::A => {
            if frame.len() < 2 || frame.first() != Some(&STX) || frame.last() != Some(&ETX) {
                return Err(Error::BadFrame);
            }
            frame.get(1..frame.len() - 1).ok_or(Error::BadFrame)
        }
        Framing::B => {
            if frame.get(..4) != Some(&B_MAGIC[..]) {
                return Err(Error::BadFrame);
            }
            let len = frame.get(4..8).ok_or(Error::BadFrame)?;
            let plen = be32(len) as usize;
            if frame.len() != B_HEADER_LEN + plen + 1 {
                return Err(Error::BadFrame);
            }
            let payload = frame
                .get(B_HEADER_LEN..B_HEADER_LEN + plen)
                .ok_or(Error::BadFrame)?;
            if frame.last().copied() != Some(xor(payload)) {
                return Err(Error::Checksum);
            }
            Ok(payload)
        }
    }
}

/// Frame bytes for a payload.
pub fn frame_len(framing: Framing, payload_len: usize) -> usize {
    match framing {
        Framing::A => payload_len + 2,
        Framing::B => B_HEADER_LEN + payload_len + 1,
    }
}

/// Wrap `payload` in a frame of `framing` into `out`, returning the frame length.
///
/// # Errors
/// [`Error::BufferTooSmall`]; [`Error::BadFrame`] when the payload is empty or the frame would
/// exceed [`MAX_FRAME_LEN`], or a CoLa-A payload holds a byte outside 0x20–0x7E.
pub fn emit_frame(framing: Framing, payload: &[u8], out: &mut [u8]) -> Result<usize, Error> {
    let n = frame_len(framing, payload.len());
    if payload.is_empty() || n > MAX_FRAME_LEN {
        return Err(Error::BadFrame);
    }
    let buf = out.get_mut(..n).ok_or(Error::BufferTooSmall)?;
    match framing {
        Framing::A => {
            if payload.iter().any(|b| !(0x20..=0x7E).contains(b)) {
                return Err(Error::BadFrame);
            }
            let (first, rest) = buf.split_first_mut().ok_or(Error::BufferTooSmall)?;
            let (last, mid) = rest.split_last_mut().ok_or(Error::BufferTooSmall)?;
            *first = STX;
            *last = ETX;
            copy_exact(mid, payload)?;
        }
        Framing::B => {
            let (head, rest) = buf
                .split_at_mut_checked(B_HEADER_LEN)
                .ok_or(Error::BufferTooSmall)?;
            let (magic, len) = head.split_at_mut(4);
            magic.copy_from_slice(&B_MAGIC);
            len.copy_from_slice(&(payload.len() as u32).to_be_bytes());
            let (sum, mid) = rest.split_last_mut().ok_or(Error::BufferTooSmall)?;
            copy_exact(mid, payload)?;
            *sum = xor(payload);
        }
    }
    Ok(n)
}

/// `dst.copy_from_slice(src)` that reports a length mismatch instead of panicking.
fn copy_exact(dst: &mut [u8], src: &[u8]) -> Result<(), Error> {
    if dst.len() != src.len() {
        return Err(Error::BufferTooSmall);
    }
    dst.copy_from_slice(src);
    Ok(())
}

/// Command type of a message (the first three bytes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// `sRN` read variable (host → device).
    Read,
    /// `sRA` read answer.
    ReadReply,
    /// `sWN` write variable.
    Write,
    /// `sWA` write answer.
    WriteReply,
    /// `sMN` method call.
    Method,
    /// `sAN` method answer.
    MethodReply,
    /// `sEN` event (un)subscription.
    Subscribe,
    /// `sEA` event subscription answer.
    SubscribeReply,
    /// `sSN` event data (e.g. each scan).
    Event,
    /// `sFA` error answer.
    Error,
    /// Any other three bytes.
    Unknown([u8; 3]),
}

impl Kind {
    fn from_bytes(b: [u8; 3]) -> Self {
        match &b {
            b"sRN" => Self::Read,
            b"sRA" => Self::ReadReply,
            b"sWN" => Self::Write,
            b"sWA" => Self::WriteReply,
            b"sMN" => Self::Method,
            b"sAN" => Self::MethodReply,
            b"sEN" => Self::Subscribe,
            b"sEA" => Self::SubscribeReply,
            b"sSN" => Self::Event,
            b"sFA" => Self::Error,
            _ => Self::Unknown(b),
        }
    }

    /// True for messages a device sends (answers, events, errors).
    pub fn is_from_device(self) -> bool {
        matches!(
            self,
            Self::ReadReply
                | Self::WriteReply
                | Self::MethodReply
                | Self::SubscribeReply
                | Self::Event
                | Self::Error
        )
    }
}

/// A payload split into command type, name and body.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Message<'a> {
    /// Command type.
    pub kind: Kind,
    /// Variable / method / event name (empty for `sFA`).
    pub name: &'a [u8],
    /// Bytes after the name and its separating space (`sFA`: the error code bytes).
    pub body: &'a [u8],
}

impl Message<'_> {
    /// True for an `LMDscandata` scan (`sSN` event or `sRA` answer).
    pub fn is_scandata(&self) -> bool {
        self.name == SCANDATA && matches!(self.kind, Kind::Event | Kind::ReadReply)
    }
}

/// Split a payload: `sXX name[ body]`, or `sFA` followed by the error code.
///
/// # Errors
/// [`Error::BadCommand`] when the payload is shorter than 4 bytes, the type does not start
/// with `s` or no space follows it.
pub fn parse_message(payload: &[u8]) -> Result<Message<'_>, Error> {
    let Some(&[t0, t1, t2]) = payload.get(..3) else {
        return Err(Error::BadCommand);
    };
    let kind = Kind::from_bytes([t0, t1, t2]);
    if t0 != b's' {
        return Err(Error::BadCommand);
    }
    let rest = payload.get(3..).unwrap_or(&[]);
    if kind == Kind::Error {
        return Ok(Message {
            kind,
            name: &[],
            body: rest,
        });
    }
    let rest = rest.strip_prefix(b" ").ok_or(Error::BadCommand)?;
    let (name, body) = match rest.iter().position(|&b| b == b' ') {
        Some(p) => (
            rest.get(..p).unwrap_or(&[]),
            rest.get(p + 1..).unwrap_or(&[]),
        ),
        None => (rest, &[][..]),
    };
    if name.is_empty() {
        return Err(Error::BadCommand);
    }
    Ok(Message { kind, name, body })
}

/// The error code of an `sFA` message (CoLa-B: u16 BE right after `sFA`; CoLa-A: one token).
///
/// # Errors
/// [`Error::BadCommand`] when `m` is not `sFA`, [`Error::Truncated`] / [`Error::BadNumber`]
/// for a missing or malformed code.
pub fn error_code(framing: Framing, m: &Message<'_>) -> Result<u16, Error> {
    if m.kind != Kind::Error {
        return Err(Error::BadCommand);
    }
    match framing {
        Framing::B => {
            let Some(&[hi, lo]) = m.body.get(..2) else {
                return Err(Error::Truncated);
            };
            Ok(u16::from_be_bytes([hi, lo]))
        }
        Framing::A => {
            let mut f = AsciiFields::new(m.body.strip_prefix(b" ").unwrap_or(m.body));
            let v = f.num(2)?;
            Ok(v as u16)
        }
    }
}

/// Field reader shared by the two framings.
trait Fields<'a> {
    /// An unsigned number of `width` bytes (1, 2 or 4); negative CoLa-A decimals wrap.
    fn num(&mut self, width: usize) -> Result<u32, Error>;
    /// A channel name (CoLa-B: 5 bytes; CoLa-A: one token).
    fn name(&mut self) -> Result<&'a [u8], Error>;
    /// A fixed-size string (CoLa-B: `n` bytes; CoLa-A: one token).
    fn fixed(&mut self, n: usize) -> Result<&'a [u8], Error>;
    /// A length-prefixed string.
    fn string(&mut self) -> Result<&'a [u8], Error>;
    /// `n` values of `width` bytes (1 or 2), passed to `sink(index, value)`.
    fn values(&mut self, width: usize, n: usize, sink: impl FnMut(usize, u32))
        -> Result<(), Error>;
    /// True when every byte was read.
    fn at_end(&self) -> bool;
}

struct BinFields<'a> {
    b: &'a [u8],
    pos: usize,
}

impl<'a> BinFields<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], Error> {
        let s = self.b.get(self.pos..self.pos + n).ok_or(Error::Truncated)?;
        self.pos += n;
        Ok(s)
    }
}

impl<'a> Fields<'a> for BinFields<'a> {
    fn num(&mut self, width: usize) -> Result<u32, Error> {
        let s = self.take(width)?;
        Ok(s.iter().fold(0u32, |a, &b| (a << 8) | u32::from(b)))
    }

    fn name(&mut self) -> Result<&'a [u8], Error> {
        self.take(5)
    }

    fn fixed(&mut self, n: usize) -> Result<&'a [u8], Error> {
        self.take(n)
    }

    fn string(&mut self) -> Result<&'a [u8], Error> {
        let n = self.num(2)? as usize;
        self.take(n)
    }

    #[inline]
    fn values(
        &mut self,
        width: usize,
        n: usize,
        mut sink: impl FnMut(usize, u32),
    ) -> Result<(), Error> {
        let s = self.take(width * n)?;
        if width == 2 {
            for (i, c) in s.chunks_exact(2).enumerate() {
                if let &[hi, lo] = c {
                    sink(i, u32::from(u16::from_be_bytes([hi, lo])));
                }
            }
        } else {
            for (i, &v) in s.iter().enumerate() {
                sink(i, u32::from(v));
            }
        }
        Ok(())
    }

    fn at_end(&self) -> bool {
        self.pos >= self.b.len()
    }
}

struct AsciiFields<'a> {
    b: &'a [u8],
    pos: usize,
}

impl<'a> AsciiFields<'a> {
    fn new(b: &'a [u8]) -> Self {
        Self { b, pos: 0 }
    }

    /// The next token; consumes the single space after it.
    fn token(&mut self) -> Result<&'a [u8], Error> {
        let rest = self.b.get(self.pos..).unwrap_or(&[]);
        if rest.is_empty() {
            return Err(Error::Truncated);
        }
        let n = rest.iter().position(|&c| c == b' ').unwrap_or(rest.len());
        if n == 0 {
            return Err(Error::BadNumber);
        }
        self.pos += n;
        if self.b.get(self.pos) == Some(&b' ') {
            self.pos += 1;
        }
        rest.get(..n).ok_or(Error::Truncated)
    }

    /// Fast path: an upper- or lower-case hex token of at most 8 digits.
    #[inline]
    fn hex(&mut self) -> Result<u32, Error> {
        let mut v: u32 = 0;
        let mut digits = 0;
        let start = self.pos;
        while let Some(&c) = self.b.get(self.pos) {
            let d = match c {
                b'0'..=b'9' => c - b'0',
                b'A'..=b'F' => c - b'A' + 10,
                b'a'..=b'f' => c - b'a' + 10,
                b' ' => break,
                b'+' | b'-' if digits == 0 => {
                    self.pos = start;
                    return self.signed();
                }
                _ => return Err(Error::BadNumber),
            };
            v = (v << 4) | u32::from(d);
            digits += 1;
            self.pos += 1;
        }
        if digits == 0 {
            return Err(if self.pos >= self.b.len() {
                Error::Truncated
            } else {
                Error::BadNumber
            });
        }
        if digits > 8 {
            return Err(Error::BadNumber);
        }
        if self.b.get(self.pos) == Some(&b' ') {
            self.pos += 1;
        }
        Ok(v)
    }

    /// A signed decimal token, two's complement as u32.
    fn signed(&mut self) -> Result<u32, Error> {
        let t = self.token()?;
        let (neg, digits) = match t.split_first() {
            Some((b'-', d)) => (true, d),
            Some((b'+', d)) => (false, d),
            _ => (false, t),
        };
        if digits.is_empty() || digits.len() > 10 {
            return Err(Error::BadNumber);
        }
        let mut v: i64 = 0;
        for &c in digits {
            if !c.is_ascii_digit() {
                return Err(Error::BadNumber);
            }
            v = v * 10 + i64::from(c - b'0');
        }
        let v = if neg { -v } else { v };
        if v < i64::from(i32::MIN) || v > i64::from(u32::MAX) {
            return Err(Error::BadNumber);
        }
        Ok(v as u32)
    }
}

/// Marks a space in [`HEX`].
const HEX_SPACE: u8 = 0xFE;
/// Hex digit values; [`HEX_SPACE`] for a space, 0xFF for anything else.
const HEX: [u8; 256] = {
    let mut t = [0xFFu8; 256];
    let mut i = 0;
    while i < 10 {
        t[b'0' as usize + i] = i as u8;
        i += 1;
    }
    let mut i = 0;
    while i < 6 {
        t[b'A' as usize + i] = 10 + i as u8;
        t[b'a' as usize + i] = 10 + i as u8;
        i += 1;
    }
    t[b' ' as usize] = HEX_SPACE;
    t
};

fn fits(v: u32, width: usize) -> Result<u32, Error> {
    let signed = v as i32;
    match width {
        1 if v <= 0xFF || (-128..0).contains(&signed) => Ok(v & 0xFF),
        2 if v <= 0xFFFF || (-32768..0).contains(&signed) => Ok(v & 0xFFFF),
        4 => Ok(v),
        _ => Err(Error::BadNumber),
    }
}

impl<'a> Fields<'a> for AsciiFields<'a> {
    fn num(&mut self, width: usize) -> Result<u32, Error> {
        let v = self.hex()?;
        fits(v, width)
    }

    fn name(&mut self) -> Result<&'a [u8], Error> {
        self.token()
    }

    fn fixed(&mut self, _n: usize) -> Result<&'a [u8], Error> {
        self.token()
    }

    fn string(&mut self) -> Result<&'a [u8], Error> {
        let n = self.num(2)? as usize;
        let s = self.b.get(self.pos..self.pos + n).ok_or(Error::Truncated)?;
        self.pos += n;
        match self.b.get(self.pos) {
            Some(&b' ') => self.pos += 1,
            None => {}
            Some(_) => return Err(Error::BadNumber),
        }
        Ok(s)
    }

    #[inline]
    fn values(
        &mut self,
        width: usize,
        n: usize,
        mut sink: impl FnMut(usize, u32),
    ) -> Result<(), Error> {
        // Hot loop: one table lookup per byte, no re-slicing.
        let b = self.b;
        let max_digits = 2 * width;
        for i in 0..n {
            let start = self.pos;
            let mut pos = start;
            let mut v: u32 = 0;
            while let Some(&c) = b.get(pos) {
                let d = HEX[c as usize];
                if d < 16 {
                    v = (v << 4) | u32::from(d);
                    pos += 1;
                } else if d == HEX_SPACE {
                    break;
                } else {
                    // Signed decimal or a bad byte: the general path decides.
                    pos = usize::MAX;
                    break;
                }
            }
            let digits = pos.wrapping_sub(start);
            if pos == usize::MAX || digits == 0 || digits > max_digits {
                self.pos = start;
                let v = fits(self.hex()?, width)?;
                sink(i, v);
                continue;
            }
            self.pos = if b.get(pos) == Some(&b' ') {
                pos + 1
            } else {
                pos
            };
            sink(i, v);
        }
        Ok(())
    }

    fn at_end(&self) -> bool {
        self.pos >= self.b.len()
    }
}

/// Decode an `LMDscandata` message (from [`parse_message`]) into `scan`.
///
/// # Errors
/// [`Error::NotScanData`] for another message; [`Error::Truncated`], [`Error::BadNumber`],
/// [`Error::TooManyPoints`], [`Error::ChannelMismatch`], [`Error::BadFlag`],
/// [`Error::TrailingBytes`] for a malformed body. On error the scan is left empty.
pub fn decode_scandata(framing: Framing, m: &Message<'_>, scan: &mut Scan) -> Result<(), Error> {
    scan.clear();
    if !m.is_scandata() {
        return Err(Error::NotScanData);
    }
    let r = match framing {
        Framing::A => decode_body(&mut AsciiFields::new(m.body), scan, Source::ColaA),
        Framing::B => decode_body(&mut BinFields { b: m.body, pos: 0 }, scan, Source::ColaB),
    };
    if r.is_err() {
        scan.clear();
    }
    r
}

/// Check a frame, split it and decode it if it is an `LMDscandata` telegram.
///
/// Returns `Ok(true)` for a decoded scan, `Ok(false)` for another (valid) message.
///
/// # Errors
/// As [`frame_payload`], [`parse_message`], [`decode_scandata`]; [`Error::Device`] for an
/// `sFA` answer.
pub fn decode_frame(framing: Framing, frame: &[u8], scan: &mut Scan) -> Result<bool, Error> {
    let payload = frame_payload(framing, frame)?;
    let m = parse_message(payload)?;
    if m.kind == Kind::Error {
        return Err(Error::Device(error_code(framing, &m)?));
    }
    if !m.is_scandata() {
        return Ok(false);
    }
    decode_scandata(framing, &m, scan).map(|()| true)
}

#[derive(Clone, Copy)]
enum Target {
    Dist(usize),
    Rssi(usize),
    Ignore,
}

fn target(name: &[u8]) -> Target {
    match name {
        b"DIST1" => Target::Dist(0),
        b"DIST2" => Target::Dist(1),
        b"DIST3" => Target::Dist(2),
        b"RSSI1" => Target::Rssi(0),
        b"RSSI2" => Target::Rssi(1),
        b"RSSI3" => Target::Rssi(2),
        _ => Target::Ignore,
    }
}

fn channels<'a, F: Fields<'a>>(
    f: &mut F,
    width: usize,
    scan: &mut Scan,
    have_layout: &mut bool,
) -> Result<(), Error> {
    let n_channels = f.num(2)?;
    for _ in 0..n_channels {
        let name = f.name()?;
        let scale = f32::from_bits(f.num(4)?);
        let offset = f32::from_bits(f.num(4)?);
        let start = f.num(4)? as i32;
        let step = f.num(2)? as i32;
        let count = f.num(2)? as usize;
        if count > MAX_POINTS {
            return Err(Error::TooManyPoints);
        }
        if !*have_layout {
            scan.set_layout(count, start, step)
                .map_err(|_| Error::TooManyPoints)?;
            *have_layout = true;
        }
        let mut t = target(name);
        if !matches!(t, Target::Ignore) && count != scan.len() {
            return Err(Error::ChannelMismatch);
        }
        if let Target::Dist(e) = t {
            if e == 0 || scan.header.range_scale == 0.0 {
                scan.header.range_scale = scale;
            }
        }
        if let Target::Rssi(_) = t {
            scan.header.reflectivity_full_scale = if width == 1 { 0xFF } else { 0xFFFF };
        }
        let identity = scale == 1.0 && offset == 0.0;
        // A row beyond the capacity is skipped and counted.
        let claimed = match t {
            Target::Dist(e) if scan.claim_range_row(e).is_err() => false,
            Target::Rssi(e) if scan.claim_reflectivity_row(e).is_err() => false,
            _ => true,
        };
        if !claimed {
            t = Target::Ignore;
        }
        match t {
            Target::Dist(e) => {
                let row = scan.ranges_mm_mut(e);
                if identity {
                    f.values(width, count, |i, v| {
                        if let Some(r) = row.get_mut(i) {
                            *r = v;
                        }
                    })?;
                } else {
                    let off_mm = offset * 1000.0;
                    f.values(width, count, |i, v| {
                        if let Some(r) = row.get_mut(i) {
                            let mm = v as f32 * scale + off_mm;
                            *r = if mm.is_finite() && mm > 0.0 {
                                (mm + 0.5) as u32
                            } else {
                                0
                            };
                        }
                    })?;
                }
            }
            Target::Rssi(e) => {
                let row = scan.reflectivity_mut(e);
                if identity {
                    f.values(width, count, |i, v| {
                        if let Some(r) = row.get_mut(i) {
                            *r = v as u16;
                        }
                    })?;
                } else {
                    f.values(width, count, |i, v| {
                        if let Some(r) = row.get_mut(i) {
                            let x = v as f32 * scale + offset;
                            *r = if x.is_finite() && x > 0.0 {
                                (x + 0.5).min(65535.0) as u16
                            } else {
                                0
                            };
                        }
                    })?;
                }
            }
            Target::Ignore => {
                scan.header.ignored_channels = scan.header.ignored_channels.saturating_add(1);
                f.values(width, count, |_, _| {})?;
            }
        }
    }
    Ok(())
}

/// Read a trailer flag; a body that ends exactly here reads as 0 (older firmware).
fn flag<'a, F: Fields<'a>>(f: &mut F) -> Result<bool, Error> {
    if f.at_end() {
        return Ok(false);
    }
    match f.num(2)? {
        0 => Ok(false),
        1 => Ok(true),
        _ => Err(Error::BadFlag),
    }
}

fn decode_body<'a, F: Fields<'a>>(f: &mut F, scan: &mut Scan, source: Source) -> Result<(), Error> {
    let h = &mut scan.header;
    h.source = source;
    h.version = f.num(2)? as u16;
    h.device_number = f.num(2)? as u16;
    h.serial = f.num(4)?;
    h.device_status = [f.num(1)? as u8, f.num(1)? as u8];
    h.telegram_counter = f.num(2)? as u16;
    h.scan_counter = f.num(2)? as u16;
    h.time_since_startup_us = f.num(4)?;
    h.transmission_time_us = f.num(4)?;
    h.input_status = [f.num(1)? as u8, f.num(1)? as u8];
    h.output_status = [f.num(1)? as u8, f.num(1)? as u8];
    h.layer_angle_cdeg = f.num(2)? as u16 as i16;
    h.scan_frequency_chz = f.num(4)?;
    let mf = f.num(4)?;
    h.measurement_frequency_hz = if mf > 10_000 { mf / 100 } else { mf }.saturating_mul(100);
    h.encoder_count = f.num(2)? as u16;
    for i in 0..h.encoder_count as usize {
        let e = Encoder {
            position: f.num(4)?,
            speed: f.num(2)? as u16,
        };
        if let Some(slot) = h.encoders.get_mut(i).filter(|_| i < MAX_ENCODERS) {
            *slot = e;
        }
    }
    let mut have_layout = false;
    channels(f, 2, scan, &mut have_layout)?;
    channels(f, 1, scan, &mut have_layout)?;
    let h = &mut scan.header;
    if flag(f)? {
        let mut p = Position::default();
        for v in p.xyz.iter_mut().chain(p.rotation.iter_mut()) {
            *v = f32::from_bits(f.num(4)?);
        }
        p.rotation_type = f.num(1)? as u8;
        p.transmits_name = f.num(1)? as u8;
        h.position = Some(p);
    }
    if flag(f)? {
        h.name = Label::new(f.string()?);
    }
    if flag(f)? {
        h.comment = Label::new(f.string()?);
    }
    if flag(f)? {
        h.time = Some(DeviceTime {
            year: f.num(2)? as u16,
            month: f.num(1)? as u8,
            day: f.num(1)? as u8,
            hour: f.num(1)? as u8,
            minute: f.num(1)? as u8,
            second: f.num(1)? as u8,
            micros: f.num(4)?,
        });
    }
    if flag(f)? {
        let kind = f.fixed(4)?;
        let mut k = [0u8; 4];
        for (d, s) in k.iter_mut().zip(kind.iter()) {
            *d = *s;
        }
        h.event = Some(ScanEvent {
            kind: k,
            encoder_position: f.num(4)?,
            time_us: f.num(4)?,
            angle: f.num(4)? as i32,
        });
    }
    if !f.at_end() {
        return Err(Error::TrailingBytes);
    }
    Ok(())
}

/// Rewrite a CoLa-B `LMDscandata` payload as the CoLa-A payload the same device would send
/// (every number as upper-case hex without leading zeros, floats as 8 hex digits, strings as
/// length token + bytes). Lets a CoLa-A emulator replay the CoLa-B recordings; decoding the
/// result gives the same [`Scan`].
///
/// Returns the CoLa-A payload length written to `out`.
///
/// # Errors
/// [`Error::NotScanData`], the body errors of [`decode_scandata`], [`Error::BufferTooSmall`],
/// [`Error::BadFrame`] when a string holds a byte CoLa-A cannot carry or a channel name is
/// empty or holds a space.
pub fn transcode_scandata_b_to_a(payload_b: &[u8], out: &mut [u8]) -> Result<usize, Error> {
    let m = parse_message(payload_b)?;
    if !m.is_scandata() {
        return Err(Error::NotScanData);
    }
    let mut w = AsciiWriter { out, n: 0 };
    w.raw(payload_b.get(..3).ok_or(Error::BadCommand)?)?;
    w.raw(b" ")?;
    w.raw(m.name)?;
    let mut f = BinFields { b: m.body, pos: 0 };
    // Header: (width, count) runs.
    for width in [2, 2, 4, 1, 1, 2, 2, 4, 4, 1, 1, 1, 1, 2, 4, 4] {
        w.num(f.num(width)?)?;
    }
    let encoders = f.num(2)?;
    w.num(encoders)?;
    for _ in 0..encoders {
        w.num(f.num(4)?)?;
        w.num(f.num(2)?)?;
    }
    for width in [2usize, 1] {
        let channels = f.num(2)?;
        w.num(channels)?;
        for _ in 0..channels {
            let name = f.name()?;
            let end = name
                .iter()
                .rposition(|&c| c != b' ' && c != 0)
                .map_or(0, |p| p + 1);
            let name = name.get(..end).unwrap_or(&[]);
            // A CoLa-A name is one token: not empty, no space.
            if name.is_empty() || name.contains(&b' ') {
                return Err(Error::BadFrame);
            }
            w.token(name)?;
            w.float(f.num(4)?)?;
            w.float(f.num(4)?)?;
            w.num(f.num(4)?)?;
            w.num(f.num(2)?)?;
            let count = f.num(2)?;
            w.num(count)?;
            let mut err = Ok(());
            f.values(width, count as usize, |_, v| {
                if err.is_ok() {
                    err = w.num(v);
                }
            })?;
            err?;
        }
    }
    let flag = |f: &mut BinFields<'_>, w: &mut AsciiWriter<'_>| -> Result<bool, Error> {
        if f.at_end() {
            return Ok(false);
        }
        let v = f.num(2)?;
        w.num(v)?;
        match v {
            0 => Ok(false),
            1 => Ok(true),
            _ => Err(Error::BadFlag),
        }
    };
    if flag(&mut f, &mut w)? {
        for _ in 0..6 {
            w.float(f.num(4)?)?;
        }
        w.num(f.num(1)?)?;
        w.num(f.num(1)?)?;
    }
    for _ in 0..2 {
        if flag(&mut f, &mut w)? {
            let s = f.string()?;
            w.num(s.len() as u32)?;
            w.token(s)?;
        }
    }
    if flag(&mut f, &mut w)? {
        for width in [2, 1, 1, 1, 1, 1, 4] {
            w.num(f.num(width)?)?;
        }
    }
    if flag(&mut f, &mut w)? {
        w.token(f.fixed(4)?)?;
        for _ in 0..3 {
            w.num(f.num(4)?)?;
        }
    }
    if !f.at_end() {
        return Err(Error::TrailingBytes);
    }
    Ok(w.n)
}

struct AsciiWriter<'o> {
    out: &'o mut [u8],
    n: usize,
}

impl AsciiWriter<'_> {
    fn raw(&mut self, b: &[u8]) -> Result<(), Error> {
        let dst = self
            .out
            .get_mut(self.n..self.n + b.len())
            .ok_or(Error::BufferTooSmall)?;
        dst.copy_from_slice(b);
        self.n += b.len();
        Ok(())
    }

    fn token(&mut self, b: &[u8]) -> Result<(), Error> {
        if b.iter().any(|c| !(0x20..=0x7E).contains(c)) {
            return Err(Error::BadFrame);
        }
        self.raw(b" ")?;
        self.raw(b)
    }

    fn hex(&mut self, v: u32, min_digits: usize) -> Result<(), Error> {
        let mut digits = [0u8; 8];
        let mut n = 0;
        let mut x = v;
        while n < 8 && (x != 0 || n < min_digits.max(1)) {
            let d = (x & 0xF) as u8;
            if let Some(slot) = digits.get_mut(7 - n) {
                *slot = if d < 10 { b'0' + d } else { b'A' + d - 10 };
            }
            x >>= 4;
            n += 1;
        }
        self.raw(b" ")?;
        self.raw(digits.get(8 - n..).unwrap_or(&[]))
    }

    fn num(&mut self, v: u32) -> Result<(), Error> {
        self.hex(v, 1)
    }

    fn float(&mut self, bits: u32) -> Result<(), Error> {
        self.hex(bits, 8)
    }
}

/// A request a driver sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request<'a> {
    /// `sMN SetAccessMode <level> <password hash>` (level 3 + [`AUTHORISED_CLIENT_PASSWORD`]
    /// = authorised client).
    SetAccessMode {
        /// User level.
        level: u8,
        /// Password hash.
        password: u32,
    },
    /// `sRN <name>`: read a variable (e.g. `DeviceIdent`, `FirmwareVersion`, `SCdevicestate`).
    Read(&'a str),
    /// `sMN LMCstartmeas`: start measuring.
    StartMeasurement,
    /// `sMN LMCstopmeas`: stop measuring.
    StopMeasurement,
    /// `sMN Run`: leave configuration, apply settings.
    Run,
    /// `sEN LMDscandata 1|0`: (un)subscribe to one `sSN LMDscandata` per scan.
    SubscribeScanData(bool),
    /// `sRN LMDscandata`: ask for one scan.
    PollScanData,
}

/// Longest request payload [`Request::emit`] writes for `Read` names up to 64 bytes.
pub const MAX_REQUEST_PAYLOAD: usize = 80;

impl Request<'_> {
    fn payload(
        &self,
        framing: Framing,
        out: &mut [u8; MAX_REQUEST_PAYLOAD],
    ) -> Result<usize, Error> {
        let mut w = Writer { out, n: 0 };
        match *self {
            Self::SetAccessMode { level, password } => {
                w.put(b"sMN SetAccessMode ")?;
                match framing {
                    Framing::A => {
                        w.hex(u32::from(level), 2)?;
                        w.put(b" ")?;
                        w.hex(password, 8)?;
                    }
                    Framing::B => {
                        w.put(&[level])?;
                        w.put(&password.to_be_bytes())?;
                    }
                }
            }
            Self::Read(name) => {
                if name.is_empty() || name.bytes().any(|b| !b.is_ascii_graphic()) {
                    return Err(Error::BadCommand);
                }
                w.put(b"sRN ")?;
                w.put(name.as_bytes())?;
            }
            Self::StartMeasurement => w.put(b"sMN LMCstartmeas")?,
            Self::StopMeasurement => w.put(b"sMN LMCstopmeas")?,
            Self::Run => w.put(b"sMN Run")?,
            Self::SubscribeScanData(on) => {
                w.put(b"sEN LMDscandata ")?;
                match framing {
                    Framing::A => w.put(if on { b"1" } else { b"0" })?,
                    Framing::B => w.put(&[u8::from(on)])?,
                }
            }
            Self::PollScanData => w.put(b"sRN LMDscandata")?,
        }
        Ok(w.n)
    }

    /// The name the device's answer carries (`SetAccessMode`, `LMDscandata`, ...).
    pub fn name(&self) -> &str {
        match *self {
            Self::SetAccessMode { .. } => "SetAccessMode",
            Self::Read(n) => n,
            Self::StartMeasurement => "LMCstartmeas",
            Self::StopMeasurement => "LMCstopmeas",
            Self::Run => "Run",
            Self::SubscribeScanData(_) | Self::PollScanData => "LMDscandata",
        }
    }

    /// Write the framed request into `out`, returning its length.
    ///
    /// # Errors
    /// [`Error::BufferTooSmall`]; [`Error::BadCommand`] for an empty, non-ASCII or too long
    /// variable name.
    pub fn emit(&self, framing: Framing, out: &mut [u8]) -> Result<usize, Error> {
        let mut p = [0u8; MAX_REQUEST_PAYLOAD];
        let n = self.payload(framing, &mut p)?;
        emit_frame(framing, p.get(..n).unwrap_or(&[]), out)
    }
}

struct Writer<'o> {
    out: &'o mut [u8; MAX_REQUEST_PAYLOAD],
    n: usize,
}

impl Writer<'_> {
    fn put(&mut self, b: &[u8]) -> Result<(), Error> {
        let dst = self
            .out
            .get_mut(self.n..self.n + b.len())
            .ok_or(Error::BadCommand)?;
        dst.copy_from_slice(b);
        self.n += b.len();
        Ok(())
    }

    fn hex(&mut self, v: u32, digits: usize) -> Result<(), Error> {
        for i in (0..digits).rev() {
            let d = ((v >> (4 * i)) & 0xF) as u8;
            self.put(&[if d < 10 { b'0' + d } else { b'A' + d - 10 }])?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::framer::{Event, Framer};

    fn hex(s: &str) -> [u8; 256] {
        let mut out = [0u8; 256];
        for (i, c) in s.as_bytes().chunks(2).enumerate() {
            out[i] = u8::from_str_radix(core::str::from_utf8(c).unwrap(), 16).unwrap();
        }
        out
    }

    #[test]
    fn subscribe_vector_cola_b() {
        let want = hex("020202020000001173454e204c4d447363616e64617461200133");
        let mut out = [0xa5u8; 64];
        let n = Request::SubscribeScanData(true)
            .emit(Framing::B, &mut out)
            .unwrap();
        assert_eq!(n, 26);
        assert_eq!(&out[..n], &want[..26]);
        assert_eq!(out[n], 0xa5);
        let p = frame_payload(Framing::B, &out[..n]).unwrap();
        assert_eq!(p, b"sEN LMDscandata \x01");
    }

    #[test]
    fn requests_in_both_framings() {
        let mut out = [0u8; 128];
        let req = Request::SetAccessMode {
            level: 3,
            password: AUTHORISED_CLIENT_PASSWORD,
        };
        let n = req.emit(Framing::A, &mut out).unwrap();
        assert_eq!(&out[..n], b"\x02sMN SetAccessMode 03 F4724744\x03");
        let n = req.emit(Framing::B, &mut out).unwrap();
        // The LMS111 recording's first frame.
        let want = hex("0202020200000017734d4e205365744163636573734d6f64652003f4724744b3");
        assert_eq!(&out[..n], &want[..32]);
        let cases: [(Request<'_>, &[u8]); 6] = [
            (Request::StartMeasurement, b"sMN LMCstartmeas"),
            (Request::StopMeasurement, b"sMN LMCstopmeas"),
            (Request::Run, b"sMN Run"),
            (Request::PollScanData, b"sRN LMDscandata"),
            (Request::Read("DeviceIdent"), b"sRN DeviceIdent"),
            (Request::SubscribeScanData(false), b"sEN LMDscandata 0"),
        ];
        for (r, p) in cases {
            let n = r.emit(Framing::A, &mut out).unwrap();
            assert_eq!(frame_payload(Framing::A, &out[..n]).unwrap(), p);
            let m = parse_message(p).unwrap();
            assert_eq!(m.name, r.name().as_bytes());
        }
        assert_eq!(
            Request::Read("").emit(Framing::A, &mut out),
            Err(Error::BadCommand)
        );
        assert_eq!(
            Request::Read("a b").emit(Framing::A, &mut out),
            Err(Error::BadCommand)
        );
        let long = core::str::from_utf8(&[b'x'; 90]).unwrap();
        assert_eq!(
            Request::Read(long).emit(Framing::B, &mut out),
            Err(Error::BadCommand)
        );
        let mut tiny = [0u8; 4];
        assert_eq!(
            Request::Run.emit(Framing::B, &mut tiny),
            Err(Error::BufferTooSmall)
        );
    }

    #[test]
    fn messages_and_device_errors() {
        let m = parse_message(b"sAN SetAccessMode \x01").unwrap();
        assert_eq!(
            (m.kind, m.name, m.body),
            (Kind::MethodReply, &b"SetAccessMode"[..], &b"\x01"[..])
        );
        assert!(m.kind.is_from_device());
        let m = parse_message(b"sMN Run").unwrap();
        assert_eq!(
            (m.kind, m.name, m.body.len()),
            (Kind::Method, &b"Run"[..], 0)
        );
        assert!(!m.kind.is_from_device());
        let e = parse_message(b"sFA\x00\x03").unwrap();
        assert_eq!(error_code(Framing::B, &e), Ok(3));
        let e = parse_message(b"sFA 3").unwrap();
        assert_eq!(error_code(Framing::A, &e), Ok(3));
        assert_eq!(
            error_code(Framing::B, &parse_message(b"sFA\x00").unwrap()),
            Err(Error::Truncated)
        );
        assert_eq!(error_code(Framing::B, &m), Err(Error::BadCommand));
        assert_eq!(parse_message(b"sR"), Err(Error::BadCommand));
        assert_eq!(parse_message(b"xRN abc"), Err(Error::BadCommand));
        assert_eq!(parse_message(b"sRNabc"), Err(Error::BadCommand));
        assert_eq!(parse_message(b"sRN "), Err(Error::BadCommand));
        assert!(matches!(
            parse_message(b"sXY a").unwrap().kind,
            Kind::Unknown(_)
        ));
        // A framed sFA is reported as a device error by decode_frame.
        let mut out = [0u8; 32];
        let n = emit_frame(Framing::B, b"sFA\x00\x03", &mut out).unwrap();
        let mut s = Scan::new();
        assert_eq!(
            decode_frame(Framing::B, &out[..n], &mut s),
            Err(Error::Device(3))
        );
        let n = emit_frame(Framing::B, b"sAN Run \x01", &mut out).unwrap();
        assert_eq!(decode_frame(Framing::B, &out[..n], &mut s), Ok(false));
    }

    #[test]
    fn frame_checks() {
        let mut out = [0u8; 32];
        let n = emit_frame(Framing::B, b"sMN Run", &mut out).unwrap();
        let mut bad = out;
        bad[n - 1] ^= 1;
        assert_eq!(frame_payload(Framing::B, &bad[..n]), Err(Error::Checksum));
        assert_eq!(
            frame_payload(Framing::B, &out[..n - 1]),
            Err(Error::BadFrame)
        );
        assert_eq!(frame_payload(Framing::B, &out[1..n]), Err(Error::BadFrame));
        assert_eq!(frame_payload(Framing::A, b"\x02abc"), Err(Error::BadFrame));
        assert_eq!(frame_payload(Framing::A, b"\x02abc\x03"), Ok(&b"abc"[..]));
        assert_eq!(
            emit_frame(Framing::A, b"a\x01", &mut out),
            Err(Error::BadFrame)
        );
        assert_eq!(emit_frame(Framing::A, b"", &mut out), Err(Error::BadFrame));
    }

    /// The CoLa-A MRS1000 telegram shape, shortened to 3 points, with every trailer block.
    const MRS_A: &[u8] =
        b"sSN LMDscandata 1 0 107FA24 0 0 3FB0 3FB1 9B6285F9 9B6384B8 0 0 0 0 FE0C 1388 B4 \
1 2A 3E8 \
3 DIST1 3F800000 00000000 FFF8C088 9C4 3 6E0 0 703 DIST2 40000000 00000000 FFF8C088 9C4 3 1 2 3 \
ANGL 3F800000 00000000 FFF8C088 9C4 3 1 2 3 \
1 RSSI1 3F800000 00000000 FFF8C088 9C4 3 FF 80 0 \
1 3F800000 0 0 0 0 0 1 0 \
1 A front left \
1 3 a b \
1 7B2 1 1 1 37 1 E9E30 \
1 FDIN 5 6 -10";

    #[test]
    fn cola_a_scandata_every_field() {
        let m = parse_message(MRS_A).unwrap();
        let mut s = Scan::new();
        decode_scandata(Framing::A, &m, &mut s).unwrap();
        let h = &s.header;
        assert_eq!(h.source, Source::ColaA);
        assert_eq!((h.version, h.device_number, h.serial), (1, 0, 0x107FA24));
        assert_eq!((h.telegram_counter, h.scan_counter), (0x3FB0, 0x3FB1));
        assert_eq!(
            (h.time_since_startup_us, h.transmission_time_us),
            (0x9B6285F9, 0x9B6384B8)
        );
        assert_eq!(h.layer_angle_cdeg, -500);
        assert_eq!(h.scan_frequency_chz, 5000);
        assert_eq!(h.measurement_frequency_hz, 18_000);
        assert_eq!(h.encoder_count, 1);
        assert_eq!(
            h.encoders[0],
            Encoder {
                position: 0x2A,
                speed: 0x3E8
            }
        );
        assert_eq!((h.start_angle, h.angle_step), (-475_000, 2500));
        assert_eq!(s.len(), 3);
        assert_eq!(s.echoes(), 2);
        assert_eq!(s.ranges_mm(0), &[0x6E0, 0, 0x703]);
        assert_eq!(s.ranges_mm(1), &[2, 4, 6]);
        assert_eq!(s.reflectivity(0), &[255, 128, 0]);
        assert_eq!(h.reflectivity_full_scale, 255);
        assert_eq!(h.ignored_channels, 1);
        assert_eq!(s.angles(), &[-475_000, -472_500, -470_000]);
        assert_eq!(h.position.unwrap().xyz[0], 1.0);
        assert_eq!(h.position.unwrap().transmits_name, 0);
        assert_eq!(h.name.as_bytes(), b"front left");
        assert_eq!(h.comment.as_bytes(), b"a b");
        assert_eq!(
            h.time,
            Some(DeviceTime {
                year: 1970,
                month: 1,
                day: 1,
                hour: 1,
                minute: 0x37,
                second: 1,
                micros: 958_000
            })
        );
        assert_eq!(
            h.event,
            Some(ScanEvent {
                kind: *b"FDIN",
                encoder_position: 5,
                time_us: 6,
                angle: -10
            })
        );
    }

    #[test]
    fn cola_a_malformed_bodies() {
        let mut s = Scan::new();
        // A minimal body, then one fault at a time.
        let base = b"sSN LMDscandata 1 0 1 0 0 1 2 3 4 0 0 0 0 0 5DC A2 0 1 DIST1 3F800000 0 0 D05 2 10 20 0 0 0 0 0 0";
        let m = parse_message(base).unwrap();
        decode_scandata(Framing::A, &m, &mut s).unwrap();
        assert_eq!(s.ranges_mm(0), &[16, 32]);
        let bad: [(&[u8], Error); 6] = [
            (b"sSN LMDscandata 1 0 1 0 0 1 2 3 4 0 0 0 0 0 5DC A2 0 1 DIST1 3F800000 0 0 D05 2 10 20 0 0 0 0 0 0 7", Error::TrailingBytes),
            (b"sSN LMDscandata 1 0 1 0 0 1 2 3 4 0 0 0 0 0 5DC A2 0 1 DIST1 3F800000 0 0 D05 2 10 2G 0 0 0 0 0 0", Error::BadNumber),
            (b"sSN LMDscandata 1 0 1 0 0 1 2 3 4 0 0 0 0 0 5DC A2 0 1 DIST1 3F800000 0 0 D05 2 10", Error::Truncated),
            (b"sSN LMDscandata 1 0 1 0 0 1 2 3 4 0 0 0 0 0 5DC A2 0 1 DIST1 3F800000 0 0 D05 801 10", Error::TooManyPoints),
            (b"sSN LMDscandata 1 0 1 0 0 1 2 3 4 0 0 0 0 0 5DC A2 0 1 DIST1 3F800000 0 0 D05 2 10 20 0 2 0 0 0 0", Error::BadFlag),
            (b"sSN LMDscandata 1 0 1 100 0 1 2 3 4 0 0 0 0 0 5DC A2 0 1 DIST1 3F800000 0 0 D05 2 10 20 0 0 0 0 0 0", Error::BadNumber),
        ];
        for (b, e) in bad {
            let m = parse_message(b).unwrap();
            assert_eq!(
                decode_scandata(Framing::A, &m, &mut s),
                Err(e),
                "{}",
                core::str::from_utf8(b).unwrap()
            );
            assert!(s.is_empty());
        }
        let other = parse_message(b"sRA DeviceIdent 1").unwrap();
        assert_eq!(
            decode_scandata(Framing::A, &other, &mut s),
            Err(Error::NotScanData)
        );
    }

    #[test]
    fn cola_b_scale_offset_and_short_trailer() {
        // Build a CoLa-B body by hand: 2 points, DIST1 scale 2, offset 0.5 m, no trailer flags
        // after the time flag is missing (older firmware ends early).
        let mut p = [0u8; 200];
        let mut n = 0;
        let mut put = |b: &[u8]| {
            p[n..n + b.len()].copy_from_slice(b);
            n += b.len();
        };
        put(b"sRA LMDscandata ");
        put(&[0, 1, 0, 1, 1, 2, 3, 4, 0, 0, 0, 9, 0, 10]);
        put(&[0, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 0]);
        put(&(-250i16).to_be_bytes());
        put(&2500u32.to_be_bytes());
        put(&18000u32.to_be_bytes());
        put(&[0, 0, 0, 1]);
        put(b"DIST2");
        put(&2.0f32.to_bits().to_be_bytes());
        put(&0.5f32.to_bits().to_be_bytes());
        put(&(-450_000i32).to_be_bytes());
        put(&10000u16.to_be_bytes());
        put(&2u16.to_be_bytes());
        put(&[0, 100, 0, 0]);
        put(&[0, 0]);
        let mut frame = [0u8; 256];
        let fl = emit_frame(Framing::B, &p[..n], &mut frame).unwrap();
        let mut s = Scan::new();
        assert_eq!(decode_frame(Framing::B, &frame[..fl], &mut s), Ok(true));
        assert_eq!(s.header.layer_angle_cdeg, -250);
        assert_eq!(s.header.measurement_frequency_hz, 18_000);
        assert_eq!(s.header.range_scale, 2.0);
        assert_eq!(s.echoes(), 2);
        assert_eq!(s.ranges_mm(0), &[0, 0]);
        assert_eq!(s.ranges_mm(1), &[700, 500]);
        assert_eq!((s.header.telegram_counter, s.header.scan_counter), (9, 10));
        assert_eq!(s.header.time, None);
        // Bytes after the channels are read as trailer flags: 7 is no flag, one byte is short.
        p[n] = 0;
        p[n + 1] = 7;
        let fl = emit_frame(Framing::B, &p[..n + 2], &mut frame).unwrap();
        assert_eq!(
            decode_frame(Framing::B, &frame[..fl], &mut s),
            Err(Error::BadFlag)
        );
        assert!(s.is_empty());
        let fl = emit_frame(Framing::B, &p[..n + 1], &mut frame).unwrap();
        assert_eq!(
            decode_frame(Framing::B, &frame[..fl], &mut s),
            Err(Error::Truncated)
        );
    }

    struct Buf {
        b: [u8; 600],
        n: usize,
    }

    impl Buf {
        fn put(&mut self, x: &[u8]) {
            self.b[self.n..self.n + x.len()].copy_from_slice(x);
            self.n += x.len();
        }
        /// Copy one CoLa-A number of `width` bytes as big-endian bytes.
        fn num(&mut self, f: &mut AsciiFields<'_>, width: usize) -> u32 {
            let v = f.num(width).unwrap();
            self.put(&v.to_be_bytes()[4 - width..]);
            v
        }
        fn bytes(&self) -> &[u8] {
            &self.b[..self.n]
        }
    }

    #[test]
    fn transcoding_b_to_a_keeps_every_field() {
        // The CoLa-A test telegram is rewritten as CoLa-B field by field, then transcoded back.
        let m = parse_message(MRS_A).unwrap();
        let mut a = Scan::new();
        decode_scandata(Framing::A, &m, &mut a).unwrap();
        let mut b = Buf { b: [0; 600], n: 0 };
        b.put(b"sSN LMDscandata ");
        let mut f = AsciiFields::new(m.body);
        // version .. measurement frequency, encoder count 1 and its block.
        for w in [2, 2, 4, 1, 1, 2, 2, 4, 4, 1, 1, 1, 1, 2, 4, 4, 2, 4, 2] {
            b.num(&mut f, w);
        }
        for width in [2usize, 1] {
            let channels = b.num(&mut f, 2);
            for _ in 0..channels {
                // CoLa-B names are 5 bytes: "ANGL" is padded.
                let name = f.name().unwrap();
                b.put(name);
                b.put(&b"     "[..5 - name.len()]);
                for w in [4usize, 4, 4, 2] {
                    b.num(&mut f, w);
                }
                let count = b.num(&mut f, 2);
                for _ in 0..count {
                    b.num(&mut f, width);
                }
            }
        }
        // Trailer: position block, name, comment, time, event.
        b.num(&mut f, 2);
        for w in [4, 4, 4, 4, 4, 4, 1, 1] {
            b.num(&mut f, w);
        }
        for _ in 0..2 {
            b.num(&mut f, 2);
            let s = f.string().unwrap();
            b.put(&(s.len() as u16).to_be_bytes());
            b.put(s);
        }
        for w in [2, 2, 1, 1, 1, 1, 1, 4, 2] {
            b.num(&mut f, w);
        }
        b.put(f.fixed(4).unwrap());
        for _ in 0..3 {
            b.num(&mut f, 4);
        }
        assert!(f.at_end());
        let mut frame = [0u8; 700];
        let fl = emit_frame(Framing::B, b.bytes(), &mut frame).unwrap();
        let mut sb = Scan::new();
        assert_eq!(decode_frame(Framing::B, &frame[..fl], &mut sb), Ok(true));
        let mut out = [0u8; 1024];
        let an = transcode_scandata_b_to_a(b.bytes(), &mut out).unwrap();
        let mut sa = Scan::new();
        let ma = parse_message(&out[..an]).unwrap();
        decode_scandata(Framing::A, &ma, &mut sa).unwrap();
        for s in [&sa, &sb] {
            let mut h = s.header;
            h.source = Source::None;
            let mut ha = a.header;
            ha.source = Source::None;
            assert_eq!(h, ha);
            assert_eq!(s.ranges_mm(0), a.ranges_mm(0));
            assert_eq!(s.ranges_mm(1), a.ranges_mm(1));
            assert_eq!(s.reflectivity(0), a.reflectivity(0));
        }
        let text = core::str::from_utf8(&out[..an]).unwrap();
        assert!(
            text.contains(" 3F800000 00000000 FFF8C088 9C4 3 "),
            "{text}"
        );
        assert!(text.contains(" A front left 1 3 a b "), "{text}");
        let mut small = [0u8; 40];
        assert_eq!(
            transcode_scandata_b_to_a(b.bytes(), &mut small),
            Err(Error::BufferTooSmall)
        );
        // A channel name CoLa-A cannot carry as one token (found by the cola_b fuzz target):
        // the CoLa-B scan still decodes (channel ignored), the transcoder refuses it.
        let at = b.bytes().windows(5).position(|w| w == b"DIST2").unwrap();
        let mut nul = Buf { b: b.b, n: b.n };
        nul.b[at..at + 5].copy_from_slice(b"\0\0\0\0\0");
        let m = parse_message(nul.bytes()).unwrap();
        assert!(decode_scandata(Framing::B, &m, &mut sb).is_ok());
        assert_eq!(sb.header.ignored_channels, 2);
        assert_eq!(
            transcode_scandata_b_to_a(nul.bytes(), &mut out),
            Err(Error::BadFrame)
        );
        nul.b[at..at + 5].copy_from_slice(b"DI T2");
        assert_eq!(
            transcode_scandata_b_to_a(nul.bytes(), &mut out),
            Err(Error::BadFrame)
        );
        assert_eq!(
            transcode_scandata_b_to_a(b"sAN Run \x01", &mut out),
            Err(Error::NotScanData)
        );
    }

    #[test]
    fn xor_matches_the_bytewise_fold() {
        let mut b = [0u8; 61];
        for (i, v) in b.iter_mut().enumerate() {
            *v = (i as u8).wrapping_mul(37) ^ 0x5A;
        }
        for n in 0..b.len() {
            assert_eq!(xor(&b[..n]), b[..n].iter().fold(0, |a, &x| a ^ x), "n={n}");
        }
    }

    #[test]
    fn non_printable_search_matches_the_plain_search() {
        let mut b = [b'x'; 100];
        assert_eq!(first_non_printable(&b), None);
        for at in [0usize, 5, 31, 32, 33, 63, 64, 95, 99] {
            for bad in [0x02u8, 0x03, 0x1F, 0x7F, 0xFF] {
                b = [b'~'; 100];
                b[at] = bad;
                b[99.min(at + 3)] = 0x03;
                let want = b.iter().position(|x| !(0x20..=0x7E).contains(x));
                assert_eq!(first_non_printable(&b), want, "at {at} byte {bad:#x}");
            }
        }
        assert_eq!(first_non_printable(b" \x7e"), None);
    }

    #[test]
    fn cola_a_framer_resyncs() {
        let mut st = [0u8; 256];
        let mut fr = Framer::<ColaA>::new(&mut st);
        fr.push(b"zz\x02sRA a 1\x02sAN Run 1\x03\x02bad\x01\x02sEA LMDscandata 1\x03\x02part");
        let mut got = 0;
        let mut drops = 0;
        while let Some(ev) = fr.next_event() {
            match ev {
                Event::Frame(f) => {
                    got += 1;
                    assert!(parse_message(frame_payload(Framing::A, f).unwrap()).is_ok());
                }
                Event::Dropped(_) => drops += 1,
                _ => panic!("no ack in CoLa"),
            }
        }
        assert_eq!(got, 2);
        assert!(drops >= 3);
        let s = fr.stats();
        assert_eq!((s.garbage >= 1, s.malformed), (true, 2));
        fr.push(b" 1\x03");
        assert!(matches!(
            fr.next_event(),
            Some(Event::Frame(b"\x02part 1\x03"))
        ));
    }

    #[test]
    fn cola_b_framer_resyncs() {
        let mut one = [0u8; 64];
        let n = Request::SubscribeScanData(true)
            .emit(Framing::B, &mut one)
            .unwrap();
        let mut stream = [0u8; 256];
        let mut len = 0;
        let mut put = |b: &[u8]| {
            stream[len..len + b.len()].copy_from_slice(b);
            len += b.len();
        };
        put(b"\x02\x02\x02\x02\xff\xff\xff\xff"); // bad length
        put(&one[..n - 1]);
        put(&[one[n - 1] ^ 0x40]); // bad checksum
        put(b"\x02\x02\x02junk");
        put(&one[..n]);
        let mut st = [0u8; 512];
        let mut fr = Framer::<ColaB>::new(&mut st);
        fr.push(&stream[..len]);
        let mut frames = 0;
        while let Some(ev) = fr.next_event() {
            if let Event::Frame(f) = ev {
                assert_eq!(f, &one[..n]);
                frames += 1;
            }
        }
        assert_eq!(frames, 1);
        let s = fr.stats();
        assert!(s.bad_length >= 1 && s.checksum >= 1, "{s:?}");
    }
}
