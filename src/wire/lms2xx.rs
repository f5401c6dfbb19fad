//! SICK LMS2xx (LMS200/211/221/291) binary telegrams over RS-232 / RS-422.
//!
//! ```text
//! offset  size  field
//! 0       1     STX 0x02
//! 1       1     address: 0x00 host → device, 0x80 | device address in replies
//! 2       2     len, u16 LE: bytes of command + data (+ status in replies)
//! 4       1     command (reply = request + 0x80; 0x90/0x91/0x92 unsolicited)
//! 5       len-1 data (replies: last byte is the status byte)
//! 4+len   2     CRC-16, u16 LE, over offsets 0 .. 4+len (see [`crc16`])
//! ```
//! A frame is `len + 6` bytes, at most [`MAX_FRAME_LEN`]. Before a reply the device sends one
//! byte, [`ACK`] or [`NAK`].
//!
//! Layers: [`Telegram`] is a view over bytes (no accessor panics once
//! [`Telegram::check_len`] succeeds, and none panics at all, returning zeros on short
//! buffers); [`TelegramRepr`] holds a parsed telegram; [`Lms2xx`] is the stream [`Format`]
//! for [`crate::wire::framer::Framer`] (resynchronises after garbage, tells "need more" from
//! "malformed", returns the lone ACK/NAK bytes); [`decode_scan`] turns a `B0` reply into a
//! [`Scan`]; [`Request`] builds what a driver sends and [`ScanReply`] what an emulated device
//! answers.
#![deny(unsafe_code)]

use crate::wire::framer::{Format, FrameError, Step};
use crate::wire::scan::{flags, Scan, Source, ANGLE_UNITS_PER_DEG};

/// Start of a telegram.
pub const STX: u8 = 0x02;
/// Acknowledge byte sent before a reply.
pub const ACK: u8 = 0x06;
/// Not-acknowledge byte sent instead of a reply.
pub const NAK: u8 = 0x15;
/// Header bytes before the command: STX, address, length.
pub const HEADER_LEN: usize = 4;
/// CRC bytes at the end.
pub const CRC_LEN: usize = 2;
/// Longest frame (a 401-value `B0` reply with indices is 812 bytes).
pub const MAX_FRAME_LEN: usize = 812;
/// Largest value of the length field.
pub const MAX_LEN_FIELD: usize = MAX_FRAME_LEN - HEADER_LEN - CRC_LEN;
/// Shortest frame: length field 1 (command only).
pub const MIN_FRAME_LEN: usize = HEADER_LEN + 1 + CRC_LEN;
/// Address of the host (requests).
pub const HOST_ADDRESS: u8 = 0x00;
/// Offset of the measuring-mode byte in the configuration block (the data of a `F4` reply
/// before its status byte, and of a `77` request): blanking u16, peak threshold u16,
/// availability u8, measuring mode u8, unit u8, … A real LMS200 answers
/// `00 00 70 00 00 04 01 00 00 02 02 …` (mode 04, mm), and the `77` its driver wrote carries
/// the same block (`shared/data/sick/lms2xx/`).
pub const CONFIG_MODE_OFFSET: usize = 5;
/// Offset of the measuring-unit byte (0 cm, 1 mm) in the configuration block.
pub const CONFIG_UNITS_OFFSET: usize = 6;
/// Nominal scan rate of the LMS2xx (75 Hz) in 1/100 Hz.
pub const SCAN_FREQUENCY_CHZ: u32 = 7500;

/// Command and reply codes.
pub mod command {
    /// Select operating mode (and baud rate).
    pub const MODE: u8 = 0x20;
    /// Request measured values.
    pub const SCAN: u8 = 0x30;
    /// Request status.
    pub const STATUS: u8 = 0x31;
    /// Switch variant (angular field and resolution).
    pub const VARIANT: u8 = 0x3B;
    /// Read configuration.
    pub const READ_CONFIG: u8 = 0x74;
    /// Define configuration (measuring mode, unit, ...).
    pub const CONFIG: u8 = 0x77;
    /// Offset added to a request code to make its reply code.
    pub const REPLY_BIT: u8 = 0x80;
    /// Reply to [`MODE`].
    pub const MODE_REPLY: u8 = 0xA0;
    /// Measured values (reply to [`SCAN`] and continuous output).
    pub const SCAN_REPLY: u8 = 0xB0;
    /// Reply to [`STATUS`].
    pub const STATUS_REPLY: u8 = 0xB1;
    /// Reply to [`VARIANT`].
    pub const VARIANT_REPLY: u8 = 0xBB;
    /// Power-on message.
    pub const POWER_ON: u8 = 0x90;
    /// Reset confirmation.
    pub const RESET_CONFIRM: u8 = 0x91;
    /// Not acknowledged (bad command).
    pub const NOT_ACKNOWLEDGED: u8 = 0x92;
}

/// Errors of the LMS2xx wire layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Error {
    /// The buffer is shorter than the telegram says.
    Truncated,
    /// The first byte is not STX.
    BadStart,
    /// The length field is 0 or above [`MAX_LEN_FIELD`].
    BadLength,
    /// The CRC does not match.
    Checksum,
    /// The output buffer is too small.
    BufferTooSmall,
    /// The telegram is not a `B0` scan reply.
    NotScanReply,
    /// The value count does not match the telegram length.
    BadCount,
    /// The value count matches no known variant (100° at 0.25/0.5/1°, 180° at 0.5/1°).
    UnknownLayout,
    /// The unit bits are neither cm nor mm.
    UnknownUnit,
    /// The reply carries no status byte.
    NoStatus,
}

impl core::fmt::Display for Error {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Error::Truncated => f.write_str("LMS2xx telegram is shorter than its length field says"),
            Error::BadStart => f.write_str("LMS2xx telegram does not start with STX"),
            Error::BadLength => write!(f, "LMS2xx length field is 0 or above {MAX_LEN_FIELD}"),
            Error::Checksum => f.write_str("LMS2xx CRC does not match"),
            Error::BufferTooSmall => f.write_str("output buffer too small for the LMS2xx telegram"),
            Error::NotScanReply => f.write_str("LMS2xx telegram is not a B0 scan reply"),
            Error::BadCount => f.write_str("LMS2xx value count does not match the telegram length"),
            Error::UnknownLayout => f.write_str("LMS2xx value count matches no known layout (100 deg at 0.25/0.5/1 deg, 180 deg at 0.5/1 deg)"),
            Error::UnknownUnit => f.write_str("LMS2xx unit bits are neither cm nor mm"),
            Error::NoStatus => f.write_str("LMS2xx reply carries no status byte"),
        }
    }
}

impl core::error::Error for Error {}

/// SICK's CRC-16 of the LMS2xx: start 0; per byte shift left, XOR 0x8005 if the old top bit
/// was set, then XOR `byte | previous_byte << 8`. No reflection, no final XOR.
pub fn crc16(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0;
    let mut prev: u8 = 0;
    for &b in bytes {
        crc = if crc & 0x8000 != 0 {
            (crc << 1) ^ 0x8005
        } else {
            crc << 1
        };
        crc ^= u16::from(b) | (u16::from(prev) << 8);
        prev = b;
    }
    crc
}

mod field {
    pub const STX: usize = 0;
    pub const ADDRESS: usize = 1;
    pub const LENGTH: core::ops::Range<usize> = 2..4;
    pub const COMMAND: usize = 4;
    pub const DATA: usize = 5;
}

fn u16_le(b: &[u8], at: usize) -> u16 {
    match (b.get(at), b.get(at + 1)) {
        (Some(&lo), Some(&hi)) => u16::from_le_bytes([lo, hi]),
        _ => 0,
    }
}

/// A view of an LMS2xx telegram in a byte buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Telegram<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Telegram<T> {
    /// Wrap a buffer without checking it.
    pub const fn new_unchecked(buffer: T) -> Self {
        Self { buffer }
    }

    /// Wrap a buffer and [`Telegram::check_len`] it.
    ///
    /// # Errors
    /// As [`Telegram::check_len`].
    pub fn new_checked(buffer: T) -> Result<Self, Error> {
        let t = Self::new_unchecked(buffer);
        t.check_len()?;
        Ok(t)
    }

    /// Check that the buffer holds the whole telegram its length field announces.
    ///
    /// # Errors
    /// [`Error::Truncated`] for a short buffer, [`Error::BadLength`] for a length field of 0 or
    /// above [`MAX_LEN_FIELD`].
    pub fn check_len(&self) -> Result<(), Error> {
        let b = self.buffer.as_ref();
        if b.len() < HEADER_LEN {
            return Err(Error::Truncated);
        }
        let len = self.length() as usize;
        if len == 0 || len > MAX_LEN_FIELD {
            return Err(Error::BadLength);
        }
        if b.len() < len + HEADER_LEN + CRC_LEN {
            return Err(Error::Truncated);
        }
        Ok(())
    }

    /// The underlying buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// The start byte (should be [`STX`]).
    pub fn stx(&self) -> u8 {
        self.buffer.as_ref().get(field::STX).copied().unwrap_or(0)
    }

    /// The address byte.
    pub fn address(&self) -> u8 {
        self.buffer
            .as_ref()
            .get(field::ADDRESS)
            .copied()
            .unwrap_or(0)
    }

    /// The length field (command + data + status bytes).
    pub fn length(&self) -> u16 {
        u16_le(self.buffer.as_ref(), field::LENGTH.start)
    }

    /// Total frame length announced by the length field (`length + 6`).
    pub fn total_len(&self) -> usize {
        self.length() as usize + HEADER_LEN + CRC_LEN
    }

    /// The command byte.
    pub fn command(&self) -> u8 {
        self.buffer
            .as_ref()
            .get(field::COMMAND)
            .copied()
            .unwrap_or(0)
    }

    /// The bytes after the command up to the CRC (includes the status byte of a reply).
    pub fn data(&self) -> &[u8] {
        let end = HEADER_LEN + self.length() as usize;
        self.buffer.as_ref().get(field::DATA..end).unwrap_or(&[])
    }

    /// The CRC field.
    pub fn crc(&self) -> u16 {
        u16_le(self.buffer.as_ref(), HEADER_LEN + self.length() as usize)
    }

    /// The CRC computed over STX .. end of data.
    pub fn compute_crc(&self) -> u16 {
        let end = HEADER_LEN + self.length() as usize;
        crc16(self.buffer.as_ref().get(..end).unwrap_or(&[]))
    }

    /// True when the CRC field matches.
    pub fn verify_crc(&self) -> bool {
        self.check_len().is_ok() && self.crc() == self.compute_crc()
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Telegram<T> {
    /// Write the start byte.
    pub fn set_stx(&mut self, v: u8) {
        if let Some(b) = self.buffer.as_mut().get_mut(field::STX) {
            *b = v;
        }
    }

    /// Write the address.
    pub fn set_address(&mut self, v: u8) {
        if let Some(b) = self.buffer.as_mut().get_mut(field::ADDRESS) {
            *b = v;
        }
    }

    /// Write the length field.
    pub fn set_length(&mut self, v: u16) {
        if let Some(b) = self.buffer.as_mut().get_mut(field::LENGTH) {
            b.copy_from_slice(&v.to_le_bytes());
        }
    }

    /// Write the command byte.
    pub fn set_command(&mut self, v: u8) {
        if let Some(b) = self.buffer.as_mut().get_mut(field::COMMAND) {
            *b = v;
        }
    }

    /// The data bytes, mutable (empty when the buffer is shorter than the length field says).
    pub fn data_mut(&mut self) -> &mut [u8] {
        let end = HEADER_LEN + self.length() as usize;
        self.buffer
            .as_mut()
            .get_mut(field::DATA..end)
            .unwrap_or(&mut [])
    }

    /// Compute the CRC and write it after the data.
    pub fn fill_crc(&mut self) {
        let crc = self.compute_crc();
        let at = HEADER_LEN + self.length() as usize;
        if let Some(b) = self.buffer.as_mut().get_mut(at..at + CRC_LEN) {
            b.copy_from_slice(&crc.to_le_bytes());
        }
    }
}

/// The status byte ending a reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Status(pub u8);

/// Severity in bits 0–2 of the [`Status`] byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Severity {
    /// No error.
    Ok,
    /// Information.
    Info,
    /// Warning.
    Warning,
    /// Error.
    Error,
    /// Fatal error.
    Fatal,
    /// A code the manual does not define (5–7).
    Unknown(u8),
}

impl Status {
    /// Severity (bits 0–2).
    pub fn severity(self) -> Severity {
        match self.0 & 0x07 {
            0 => Severity::Ok,
            1 => Severity::Info,
            2 => Severity::Warning,
            3 => Severity::Error,
            4 => Severity::Fatal,
            n => Severity::Unknown(n),
        }
    }

    /// Implausible measured values (bit 6).
    pub fn implausible(self) -> bool {
        self.0 & 0x40 != 0
    }

    /// Pollution of the front screen (bit 7).
    pub fn pollution(self) -> bool {
        self.0 & 0x80 != 0
    }
}

/// A parsed LMS2xx telegram (valid STX, length and CRC).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TelegramRepr<'a> {
    /// Address byte.
    pub address: u8,
    /// Command byte.
    pub command: u8,
    /// Data after the command (replies: including the status byte).
    pub data: &'a [u8],
}

impl<'a> TelegramRepr<'a> {
    /// Parse a telegram: STX, length bounds and CRC are checked.
    ///
    /// # Errors
    /// [`Error::BadStart`], [`Error::Truncated`], [`Error::BadLength`], [`Error::Checksum`].
    pub fn parse(t: &Telegram<&'a [u8]>) -> Result<Self, Error> {
        t.check_len()?;
        if t.stx() != STX {
            return Err(Error::BadStart);
        }
        if !t.verify_crc() {
            return Err(Error::Checksum);
        }
        let buf: &'a [u8] = t.buffer;
        let end = HEADER_LEN + t.length() as usize;
        let data = buf.get(field::DATA..end).ok_or(Error::Truncated)?;
        Ok(Self {
            address: t.address(),
            command: t.command(),
            data,
        })
    }

    /// Parse a whole frame from bytes (as returned by the framer).
    ///
    /// # Errors
    /// As [`TelegramRepr::parse`].
    pub fn parse_bytes(bytes: &'a [u8]) -> Result<Self, Error> {
        Self::parse(&Telegram::new_unchecked(bytes))
    }

    /// True when the telegram comes from a device (address bit 7).
    pub fn is_reply(&self) -> bool {
        self.address & 0x80 != 0
    }

    /// The status byte of a reply (the last data byte).
    ///
    /// # Errors
    /// [`Error::NoStatus`] when there is no data byte.
    pub fn status(&self) -> Result<Status, Error> {
        self.data.last().map(|&s| Status(s)).ok_or(Error::NoStatus)
    }

    /// Bytes of the emitted frame.
    pub fn buffer_len(&self) -> usize {
        HEADER_LEN + 1 + self.data.len() + CRC_LEN
    }

    /// Write the telegram into `out[..buffer_len()]` and return that length.
    ///
    /// # Errors
    /// [`Error::BufferTooSmall`], or [`Error::BadLength`] when the data is too long.
    pub fn emit(&self, out: &mut [u8]) -> Result<usize, Error> {
        let n = self.buffer_len();
        if n > MAX_FRAME_LEN {
            return Err(Error::BadLength);
        }
        let buf = out.get_mut(..n).ok_or(Error::BufferTooSmall)?;
        let mut t = Telegram::new_unchecked(buf);
        t.set_stx(STX);
        t.set_address(self.address);
        t.set_length((1 + self.data.len()) as u16);
        t.set_command(self.command);
        t.data_mut().copy_from_slice(self.data);
        t.fill_crc();
        Ok(n)
    }
}

/// The stream format for [`crate::wire::framer::Framer`]: LMS2xx telegrams plus lone
/// ACK/NAK bytes. On a bad length or CRC it drops the STX byte only, so a frame starting
/// inside the bad one is still found. While it resynchronises inside a bad frame, payload
/// bytes 0x06 / 0x15 are reported as ACK / NAK too (the wire cannot tell them apart): a
/// driver should heed ACK/NAK only while it awaits a reply.
#[derive(Debug, Clone, Copy)]
pub struct Lms2xx;

impl Format for Lms2xx {
    const MAX_FRAME_LEN: usize = MAX_FRAME_LEN;

    fn step(buf: &[u8]) -> Step {
        match buf.first() {
            None => Step::NeedMore,
            Some(&ACK) => Step::Ack,
            Some(&NAK) => Step::Nak,
            Some(&STX) => {
                if buf.len() < HEADER_LEN {
                    return Step::NeedMore;
                }
                let len = u16_le(buf, field::LENGTH.start) as usize;
                if len == 0 || len > MAX_LEN_FIELD {
                    return Step::Skip {
                        len: 1,
                        error: FrameError::BadLength,
                    };
                }
                let total = len + HEADER_LEN + CRC_LEN;
                let Some(frame) = buf.get(..total) else {
                    return Step::NeedMore;
                };
                if crc16(frame.get(..total - CRC_LEN).unwrap_or(&[])) != u16_le(frame, total - 2) {
                    return Step::Skip {
                        len: 1,
                        error: FrameError::Checksum,
                    };
                }
                Step::Frame { len: total }
            }
            Some(_) => {
                let n = buf
                    .iter()
                    .skip(1)
                    .position(|&b| b == STX || b == ACK || b == NAK)
                    .map_or(buf.len(), |p| p + 1);
                Step::Skip {
                    len: n,
                    error: FrameError::Garbage,
                }
            }
        }
    }
}

/// How the measuring mode packs each 16-bit value: range bits and what the upper bits mean.
/// The device is configured with [`command::CONFIG`]; the `B0` reply does not say.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ValueMode {
    /// 13-bit range (8 m / 80 m modes), bits 13/14/15 = field A / field B / dazzle.
    #[default]
    Range13FieldsDazzle,
    /// 13-bit range, bits 13/14/15 = fields A / B / C.
    Range13FieldsAbc,
    /// 13-bit range, bits 13–15 = reflector level 0–7.
    Range13Reflector,
    /// 14-bit range, bits 14/15 = fields A / B.
    Range14Fields,
    /// 14-bit range, bits 14–15 = reflector level 0–3.
    Range14Reflector,
    /// 15-bit range, bit 15 = field A.
    Range15Field,
    /// 15-bit range, bit 15 = reflector level 0–1.
    Range15Reflector,
    /// 16-bit range, no flag bits.
    Range16,
}

impl ValueMode {
    /// The packing of a configuration block's measuring-mode byte (00–06), `None` for
    /// others (e.g. 0F, immediate 32 m).
    pub fn from_config_byte(b: u8) -> Option<Self> {
        Some(match b {
            0x00 => Self::Range13FieldsDazzle,
            0x01 => Self::Range13Reflector,
            0x02 => Self::Range13FieldsAbc,
            0x03 => Self::Range14Reflector,
            0x04 => Self::Range14Fields,
            0x05 => Self::Range15Reflector,
            0x06 => Self::Range15Field,
            _ => return None,
        })
    }

    fn range_bits(self) -> u32 {
        match self {
            Self::Range13FieldsDazzle | Self::Range13FieldsAbc | Self::Range13Reflector => 13,
            Self::Range14Fields | Self::Range14Reflector => 14,
            Self::Range15Field | Self::Range15Reflector => 15,
            Self::Range16 => 16,
        }
    }

    /// Full-scale reflector level in this mode, 0 when the mode has none.
    pub fn reflector_full_scale(self) -> u16 {
        match self {
            Self::Range13Reflector => 7,
            Self::Range14Reflector => 3,
            Self::Range15Reflector => 1,
            _ => 0,
        }
    }

    /// Split a raw value into (range in device units, flags, reflector level).
    /// Special 13-bit codes set a flag and range 0; wider modes have no special codes.
    pub fn split(self, v: u16) -> (u16, u16, u16) {
        let bits = self.range_bits();
        let mask: u16 = if bits >= 16 {
            0xFFFF
        } else {
            (1u16 << bits) - 1
        };
        let range = v & mask;
        let upper = if bits >= 16 { 0 } else { v >> bits };
        let (field_flags, level) = match self {
            Self::Range13FieldsDazzle => (
                bit(upper, 0, flags::FIELD_A)
                    | bit(upper, 1, flags::FIELD_B)
                    | bit(upper, 2, flags::DAZZLED),
                0,
            ),
            Self::Range13FieldsAbc => (
                bit(upper, 0, flags::FIELD_A)
                    | bit(upper, 1, flags::FIELD_B)
                    | bit(upper, 2, flags::FIELD_C),
                0,
            ),
            Self::Range14Fields => (
                bit(upper, 0, flags::FIELD_A) | bit(upper, 1, flags::FIELD_B),
                0,
            ),
            Self::Range15Field => (bit(upper, 0, flags::FIELD_A), 0),
            Self::Range13Reflector | Self::Range14Reflector | Self::Range15Reflector => (0, upper),
            Self::Range16 => (0, 0),
        };
        if bits == 13 {
            let special = match range {
                0x1FFF => flags::NO_ECHO,
                0x1FFE => flags::DAZZLED,
                0x1FFD => flags::OVERFLOW,
                0x1FFB => flags::LOW_SNR,
                0x1FFA => flags::CHANNEL_ERROR,
                0x1FF7 => flags::ABOVE_MAX,
                _ => 0,
            };
            if special != 0 {
                return (0, field_flags | special, level);
            }
        }
        (range, field_flags, level)
    }
}

fn bit(upper: u16, n: u32, flag: u16) -> u16 {
    if upper & (1 << n) != 0 {
        flag
    } else {
        0
    }
}

/// Range unit of a `B0` reply (count word bits 14–15).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    /// Centimetres (`00`).
    Cm,
    /// Millimetres (`01`).
    Mm,
}

/// The count word of a `B0` reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CountWord(pub u16);

impl CountWord {
    /// Number of values (bits 0–9).
    pub fn count(self) -> usize {
        (self.0 & 0x03FF) as usize
    }

    /// Partial-scan offset in quarter degrees when bit 13 is set.
    pub fn partial_offset_qdeg(self) -> Option<u8> {
        if self.0 & (1 << 13) != 0 {
            Some(((self.0 >> 11) & 0x3) as u8)
        } else {
            None
        }
    }

    /// Unit (bits 14–15).
    ///
    /// # Errors
    /// [`Error::UnknownUnit`] for `10` and `11`.
    pub fn unit(self) -> Result<Unit, Error> {
        match self.0 >> 14 {
            0 => Ok(Unit::Cm),
            1 => Ok(Unit::Mm),
            _ => Err(Error::UnknownUnit),
        }
    }

    /// Build a count word.
    pub fn new(count: u16, unit: Unit, partial_offset_qdeg: Option<u8>) -> Self {
        let mut w = count & 0x03FF;
        if let Some(q) = partial_offset_qdeg {
            w |= 1 << 13 | (u16::from(q & 3) << 11);
        }
        if unit == Unit::Mm {
            w |= 1 << 14;
        }
        Self(w)
    }
}

/// Angular field and resolution of a scan, inferred from the value count.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// First angle (1/10000°, SICK convention: 90° ahead).
    pub start: i32,
    /// Step (1/10000°).
    pub step: i32,
}

/// Field and resolution from the number of values: 100° field (40°–140°) at 0.25/0.5/1° gives
/// 401/201/101 values, 180° at 0.5/1° gives 361/181; a partial scan is at 1° shifted by its
/// offset.
///
/// # Errors
/// [`Error::UnknownLayout`] for any other count.
pub fn layout_for(count: usize, partial_offset_qdeg: Option<u8>) -> Result<Layout, Error> {
    let deg = ANGLE_UNITS_PER_DEG;
    let (start, step) = match count {
        101 => (40 * deg, deg),
        201 => (40 * deg, deg / 2),
        401 => (40 * deg, deg / 4),
        181 => (0, deg),
        361 => (0, deg / 2),
        _ => return Err(Error::UnknownLayout),
    };
    match partial_offset_qdeg {
        Some(q) if step == deg => Ok(Layout {
            start: start + i32::from(q) * deg / 4,
            step,
        }),
        Some(_) => Err(Error::UnknownLayout),
        None => Ok(Layout { start, step }),
    }
}

/// Decode a `B0` reply into `scan` (cleared first).
///
/// ```text
/// data offset  size  field
/// 0            2     count word u16 LE (bits 0–9 N, 11–12 partial offset, 13 partial, 14–15 unit)
/// 2            2N    N values u16 LE (bits per `mode`)
/// 2+2N         0|2   [scan index u8, telegram index u8] when the device sends them
/// last         1     status byte
/// ```
/// Ranges become mm; flags and reflector levels per `mode`; scan frequency is the nominal
/// 75 Hz; the status byte lands in `device_status[1]`.
///
/// # Errors
/// [`Error::NotScanReply`], [`Error::BadCount`], [`Error::UnknownLayout`],
/// [`Error::UnknownUnit`]. On error the scan is left empty.
pub fn decode_scan(t: &TelegramRepr<'_>, mode: ValueMode, scan: &mut Scan) -> Result<(), Error> {
    scan.clear();
    if t.command != command::SCAN_REPLY {
        return Err(Error::NotScanReply);
    }
    let cw = CountWord(u16_le(t.data, 0));
    let n = cw.count();
    let extra = t
        .data
        .len()
        .checked_sub(2 + 2 * n + 1)
        .ok_or(Error::BadCount)?;
    let indices = match extra {
        0 => None,
        2 => Some((
            t.data.get(2 + 2 * n).copied().unwrap_or(0),
            t.data.get(3 + 2 * n).copied().unwrap_or(0),
        )),
        _ => return Err(Error::BadCount),
    };
    let unit = cw.unit()?;
    let partial = cw.partial_offset_qdeg();
    let layout = layout_for(n, partial)?;
    let refl_fs = mode.reflector_full_scale();
    scan.set_layout(n, layout.start, layout.step)
        .map_err(|_| Error::BadCount)?;
    let _ = scan.claim_range_row(0);
    if refl_fs > 0 {
        let _ = scan.claim_reflectivity_row(0);
    }
    let h = &mut scan.header;
    h.source = Source::Lms2xx;
    h.device_number = u16::from(t.address & 0x7F);
    h.device_status = [0, t.data.last().copied().unwrap_or(0)];
    h.scan_frequency_chz = SCAN_FREQUENCY_CHZ;
    h.partial_offset_qdeg = partial;
    h.range_scale = if unit == Unit::Cm { 10.0 } else { 1.0 };
    h.reflectivity_full_scale = refl_fs;
    if let Some((scan_index, telegram_index)) = indices {
        h.scan_counter = u16::from(scan_index);
        h.telegram_counter = u16::from(telegram_index);
    }
    let mult: u32 = if unit == Unit::Cm { 10 } else { 1 };
    let values = t.data.get(2..2 + 2 * n).unwrap_or(&[]);
    for (i, raw) in values.chunks_exact(2).enumerate() {
        let v = u16::from_le_bytes([
            raw.first().copied().unwrap_or(0),
            raw.get(1).copied().unwrap_or(0),
        ]);
        let (range, f, level) = mode.split(v);
        if let Some(r) = scan.ranges_mm_mut(0).get_mut(i) {
            *r = u32::from(range) * mult;
        }
        if let Some(fl) = scan.flags_mut().get_mut(i) {
            *fl = f;
        }
        if let Some(l) = scan.reflectivity_mut(0).get_mut(i) {
            *l = level;
        }
    }
    Ok(())
}

/// Baud rates of the LMS2xx serial line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Baud {
    /// 9600 Bd (after power-on).
    B9600,
    /// 19200 Bd.
    B19200,
    /// 38400 Bd.
    B38400,
    /// 500 kBd (RS-422 only).
    B500k,
}

impl Baud {
    /// The mode byte of the [`command::MODE`] request selecting this rate.
    pub fn mode_byte(self) -> u8 {
        match self {
            Self::B9600 => 0x42,
            Self::B19200 => 0x41,
            Self::B38400 => 0x40,
            Self::B500k => 0x48,
        }
    }

    /// Bits per second.
    pub fn bits_per_second(self) -> u32 {
        match self {
            Self::B9600 => 9600,
            Self::B19200 => 19_200,
            Self::B38400 => 38_400,
            Self::B500k => 500_000,
        }
    }

    /// The rate selected by a [`command::MODE`] byte.
    pub fn from_mode_byte(b: u8) -> Option<Self> {
        match b {
            0x42 => Some(Self::B9600),
            0x41 => Some(Self::B19200),
            0x40 => Some(Self::B38400),
            0x48 => Some(Self::B500k),
            _ => None,
        }
    }
}

/// Angular field of the variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Field {
    /// 100° (40°–140°).
    Deg100,
    /// 180° (0°–180°).
    Deg180,
}

/// Angular resolution of the variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Resolution {
    /// 0.25° (100° field only).
    Quarter,
    /// 0.5°.
    Half,
    /// 1°.
    One,
}

impl Resolution {
    /// Resolution in 1/100° (the wire unit).
    pub fn centidegrees(self) -> u16 {
        match self {
            Self::Quarter => 25,
            Self::Half => 50,
            Self::One => 100,
        }
    }
}

/// Mode byte of "continuous output of all measured values".
pub const MODE_CONTINUOUS: u8 = 0x24;
/// Mode byte of "output on request" (stops continuous output).
pub const MODE_ON_REQUEST: u8 = 0x25;
/// Mode byte of the installation mode (followed by the 8-byte password).
pub const MODE_INSTALLATION: u8 = 0x00;
/// The factory password of the installation mode.
pub const DEFAULT_PASSWORD: [u8; 8] = *b"SICK_LMS";

/// A request a driver sends to an LMS2xx (always to [`HOST_ADDRESS`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request {
    /// `31`: request status.
    Status,
    /// `20 24`: start continuous output of all values.
    StartContinuous,
    /// `20 25`: stop continuous output (values on request).
    StopContinuous,
    /// `20 4x`: switch baud rate.
    Baud(Baud),
    /// `20 00 password`: installation mode (needed before [`command::CONFIG`]).
    InstallationMode([u8; 8]),
    /// `30 01`: send one scan.
    ScanOnce,
    /// `3B field u16 resolution u16`: switch variant.
    Variant(Field, Resolution),
}

impl Request {
    fn encode(&self, data: &mut [u8; 9]) -> (u8, usize) {
        match *self {
            Self::Status => (command::STATUS, 0),
            Self::StartContinuous => {
                data[0] = MODE_CONTINUOUS;
                (command::MODE, 1)
            }
            Self::StopContinuous => {
                data[0] = MODE_ON_REQUEST;
                (command::MODE, 1)
            }
            Self::Baud(b) => {
                data[0] = b.mode_byte();
                (command::MODE, 1)
            }
            Self::InstallationMode(pw) => {
                data[0] = MODE_INSTALLATION;
                data[1..9].copy_from_slice(&pw);
                (command::MODE, 9)
            }
            Self::ScanOnce => {
                data[0] = 0x01;
                (command::SCAN, 1)
            }
            Self::Variant(f, r) => {
                let deg: u16 = if f == Field::Deg100 { 100 } else { 180 };
                data[0..2].copy_from_slice(&deg.to_le_bytes());
                data[2..4].copy_from_slice(&r.centidegrees().to_le_bytes());
                (command::VARIANT, 4)
            }
        }
    }

    /// Bytes of the emitted frame.
    pub fn buffer_len(&self) -> usize {
        let mut d = [0u8; 9];
        HEADER_LEN + 1 + self.encode(&mut d).1 + CRC_LEN
    }

    /// The reply command the device answers with (request + 0x80).
    pub fn reply_command(&self) -> u8 {
        let mut d = [0u8; 9];
        self.encode(&mut d).0 | command::REPLY_BIT
    }

    /// Write the request frame into `out`, returning its length.
    ///
    /// # Errors
    /// [`Error::BufferTooSmall`].
    pub fn emit(&self, out: &mut [u8]) -> Result<usize, Error> {
        let mut d = [0u8; 9];
        let (command, n) = self.encode(&mut d);
        let data = d.get(..n).unwrap_or(&[]);
        TelegramRepr {
            address: HOST_ADDRESS,
            command,
            data,
        }
        .emit(out)
    }
}

/// A `B0` reply as an emulated device would send it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScanReply<'a> {
    /// Reply address (0x80 | device address).
    pub address: u8,
    /// Unit bits.
    pub unit: Unit,
    /// Partial-scan offset in quarter degrees.
    pub partial_offset_qdeg: Option<u8>,
    /// Raw 16-bit values.
    pub values: &'a [u16],
    /// Optional (scan index, telegram index).
    pub indices: Option<(u8, u8)>,
    /// Status byte.
    pub status: u8,
}

impl ScanReply<'_> {
    /// Bytes of the emitted frame.
    pub fn buffer_len(&self) -> usize {
        HEADER_LEN
            + 1
            + 2
            + 2 * self.values.len()
            + if self.indices.is_some() { 2 } else { 0 }
            + 1
            + CRC_LEN
    }

    /// Write the reply frame into `out`, returning its length.
    ///
    /// # Errors
    /// [`Error::BufferTooSmall`], [`Error::BadLength`] for more than 1023 values or a frame
    /// over [`MAX_FRAME_LEN`].
    pub fn emit(&self, out: &mut [u8]) -> Result<usize, Error> {
        let n = self.buffer_len();
        if self.values.len() > 0x3FF || n > MAX_FRAME_LEN {
            return Err(Error::BadLength);
        }
        let buf = out.get_mut(..n).ok_or(Error::BufferTooSmall)?;
        let mut t = Telegram::new_unchecked(buf);
        t.set_stx(STX);
        t.set_address(self.address);
        t.set_length((n - HEADER_LEN - CRC_LEN) as u16);
        t.set_command(command::SCAN_REPLY);
        let cw = CountWord::new(
            self.values.len() as u16,
            self.unit,
            self.partial_offset_qdeg,
        );
        let data = t.data_mut();
        let mut at = 0;
        for v in core::iter::once(cw.0).chain(self.values.iter().copied()) {
            if let Some(d) = data.get_mut(at..at + 2) {
                d.copy_from_slice(&v.to_le_bytes());
            }
            at += 2;
        }
        if let Some((s, tl)) = self.indices {
            if let Some(d) = data.get_mut(at..at + 2) {
                d.copy_from_slice(&[s, tl]);
            }
            at += 2;
        }
        if let Some(d) = data.get_mut(at) {
            *d = self.status;
        }
        t.fill_crc();
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::framer::{Event, Framer};

    fn emit(req: Request) -> ([u8; 32], usize) {
        let mut out = [0xa5u8; 32];
        let n = req.emit(&mut out).unwrap();
        assert_eq!(n, req.buffer_len());
        (out, n)
    }

    #[test]
    fn crc_matches_every_vector() {
        let vectors: &[&[u8]] = &[
            &[0x02, 0x00, 0x01, 0x00, 0x31, 0x15, 0x12],
            &[0x02, 0x00, 0x02, 0x00, 0x20, 0x24, 0x34, 0x08],
            &[0x02, 0x00, 0x02, 0x00, 0x20, 0x25, 0x35, 0x08],
            &[0x02, 0x00, 0x02, 0x00, 0x30, 0x01, 0x31, 0x18],
            &[0x02, 0x00, 0x02, 0x00, 0x20, 0x42, 0x52, 0x08],
            &[0x02, 0x00, 0x02, 0x00, 0x20, 0x41, 0x51, 0x08],
            &[0x02, 0x00, 0x02, 0x00, 0x20, 0x40, 0x50, 0x08],
            &[0x02, 0x00, 0x02, 0x00, 0x20, 0x48, 0x58, 0x08],
            &[
                0x02, 0x00, 0x05, 0x00, 0x3B, 0xB4, 0x00, 0x32, 0x00, 0x3B, 0x1F,
            ],
            &[
                0x02, 0x00, 0x0A, 0x00, 0x20, 0x00, 0x53, 0x49, 0x43, 0x4B, 0x5F, 0x4C, 0x4D, 0x53,
                0xBE, 0xC5,
            ],
            &[0x02, 0x80, 0x03, 0x00, 0xA0, 0x00, 0x10, 0x16, 0x0A],
        ];
        for v in vectors {
            let n = v.len();
            assert_eq!(
                crc16(&v[..n - 2]),
                u16::from_le_bytes([v[n - 2], v[n - 1]]),
                "{v:02x?}"
            );
            let t = Telegram::new_checked(*v).unwrap();
            assert!(t.verify_crc());
            assert_eq!(t.total_len(), n);
        }
    }

    #[test]
    fn requests_encode_to_the_manual_vectors() {
        let cases: &[(Request, &[u8])] = &[
            (Request::Status, &[0x02, 0x00, 0x01, 0x00, 0x31, 0x15, 0x12]),
            (
                Request::StartContinuous,
                &[0x02, 0x00, 0x02, 0x00, 0x20, 0x24, 0x34, 0x08],
            ),
            (
                Request::StopContinuous,
                &[0x02, 0x00, 0x02, 0x00, 0x20, 0x25, 0x35, 0x08],
            ),
            (
                Request::ScanOnce,
                &[0x02, 0x00, 0x02, 0x00, 0x30, 0x01, 0x31, 0x18],
            ),
            (
                Request::Baud(Baud::B9600),
                &[0x02, 0x00, 0x02, 0x00, 0x20, 0x42, 0x52, 0x08],
            ),
            (
                Request::Baud(Baud::B19200),
                &[0x02, 0x00, 0x02, 0x00, 0x20, 0x41, 0x51, 0x08],
            ),
            (
                Request::Baud(Baud::B38400),
                &[0x02, 0x00, 0x02, 0x00, 0x20, 0x40, 0x50, 0x08],
            ),
            (
                Request::Baud(Baud::B500k),
                &[0x02, 0x00, 0x02, 0x00, 0x20, 0x48, 0x58, 0x08],
            ),
            (
                Request::Variant(Field::Deg180, Resolution::Half),
                &[
                    0x02, 0x00, 0x05, 0x00, 0x3B, 0xB4, 0x00, 0x32, 0x00, 0x3B, 0x1F,
                ],
            ),
            (
                Request::InstallationMode(DEFAULT_PASSWORD),
                &[
                    0x02, 0x00, 0x0A, 0x00, 0x20, 0x00, 0x53, 0x49, 0x43, 0x4B, 0x5F, 0x4C, 0x4D,
                    0x53, 0xBE, 0xC5,
                ],
            ),
        ];
        for (req, want) in cases {
            let (out, n) = emit(*req);
            assert_eq!(&out[..n], *want, "{req:?}");
            assert_eq!(out[n], 0xa5, "wrote past the frame");
        }
        assert_eq!(Request::Status.reply_command(), 0xB1);
        assert_eq!(
            Request::Variant(Field::Deg100, Resolution::One).reply_command(),
            0xBB
        );
        assert_eq!(Request::StartContinuous.reply_command(), 0xA0);
        let mut small = [0u8; 6];
        assert_eq!(Request::Status.emit(&mut small), Err(Error::BufferTooSmall));
    }

    #[test]
    fn mode_reply_parses() {
        let b = [0x02, 0x80, 0x03, 0x00, 0xA0, 0x00, 0x10, 0x16, 0x0A];
        let r = TelegramRepr::parse_bytes(&b).unwrap();
        assert_eq!(
            (r.address, r.command, r.data),
            (0x80, 0xA0, &[0x00, 0x10][..])
        );
        assert!(r.is_reply());
        assert_eq!(r.status().unwrap(), Status(0x10));
        assert_eq!(r.status().unwrap().severity(), Severity::Ok);
        let mut out = [0xa5u8; 12];
        assert_eq!(r.emit(&mut out), Ok(9));
        assert_eq!(&out[..9], &b);
    }

    #[test]
    fn malformed_telegrams_are_refused() {
        let good = [0x02, 0x80, 0x03, 0x00, 0xA0, 0x00, 0x10, 0x16, 0x0A];
        assert_eq!(TelegramRepr::parse_bytes(&good[..8]), Err(Error::Truncated));
        assert_eq!(TelegramRepr::parse_bytes(&good[..2]), Err(Error::Truncated));
        let mut bad_crc = good;
        bad_crc[6] ^= 1;
        assert_eq!(TelegramRepr::parse_bytes(&bad_crc), Err(Error::Checksum));
        let mut bad_stx = good;
        bad_stx[0] = 0x03;
        assert_eq!(TelegramRepr::parse_bytes(&bad_stx), Err(Error::BadStart));
        let zero_len = [0x02, 0x80, 0x00, 0x00, 0x00, 0x00];
        assert_eq!(TelegramRepr::parse_bytes(&zero_len), Err(Error::BadLength));
        let huge = [0x02, 0x80, 0xFF, 0x03, 0, 0, 0];
        assert_eq!(TelegramRepr::parse_bytes(&huge), Err(Error::BadLength));
        // Accessors on a short buffer return zeros instead of panicking.
        let t = Telegram::new_unchecked(&[0x02u8][..]);
        assert_eq!(
            (t.length(), t.command(), t.crc(), t.data().len()),
            (0, 0, 0, 0)
        );
        assert!(!t.verify_crc());
        let empty = TelegramRepr {
            address: 0x80,
            command: 0xB0,
            data: &[],
        };
        assert_eq!(empty.status(), Err(Error::NoStatus));
    }

    #[test]
    fn status_bits() {
        let s = Status(0x80 | 0x40 | 3);
        assert!(s.pollution() && s.implausible());
        assert_eq!(s.severity(), Severity::Error);
        assert_eq!(Status(4).severity(), Severity::Fatal);
        assert_eq!(Status(6).severity(), Severity::Unknown(6));
        assert!(!Status(0x10).pollution() && !Status(0x10).implausible());
    }

    fn b0(
        values: &[u16],
        unit: Unit,
        partial: Option<u8>,
        indices: Option<(u8, u8)>,
    ) -> ([u8; MAX_FRAME_LEN], usize) {
        let mut out = [0xa5u8; MAX_FRAME_LEN];
        let reply = ScanReply {
            address: 0x80,
            unit,
            partial_offset_qdeg: partial,
            values,
            indices,
            status: 0x10,
        };
        let n = reply.emit(&mut out).unwrap();
        assert_eq!(n, reply.buffer_len());
        (out, n)
    }

    #[test]
    fn continuous_361_point_frames_start_as_documented() {
        let values = [100u16; 361];
        let (cm, n) = b0(&values, Unit::Cm, None, None);
        assert_eq!(n, 732);
        assert_eq!(&cm[..7], &[0x02, 0x80, 0xD6, 0x02, 0xB0, 0x69, 0x01]);
        let (mm, _) = b0(&values, Unit::Mm, None, None);
        assert_eq!(&mm[..7], &[0x02, 0x80, 0xD6, 0x02, 0xB0, 0x69, 0x41]);
        // Preceded by the ACK byte the stream reads `06 02 80 D6 02 B0 69 01`.
        let mut st = [0u8; 1024];
        let mut fr = Framer::<Lms2xx>::new(&mut st);
        fr.push(&[ACK]);
        fr.push(&cm[..n]);
        assert_eq!(fr.next_event(), Some(Event::Ack));
        let Some(Event::Frame(f)) = fr.next_event() else {
            panic!("no frame")
        };
        let r = TelegramRepr::parse_bytes(f).unwrap();
        let mut scan = Scan::new();
        decode_scan(&r, ValueMode::Range13FieldsDazzle, &mut scan).unwrap();
        assert_eq!(scan.len(), 361);
        assert_eq!(scan.ranges_mm(0)[0], 1000);
        assert_eq!(scan.angles()[0], 0);
        assert_eq!(scan.angles()[360], 180 * ANGLE_UNITS_PER_DEG);
        assert_eq!(scan.header.device_status, [0, 0x10]);
        assert_eq!(scan.header.source, Source::Lms2xx);
        assert_eq!(scan.frequency_hz(), 75.0);
    }

    #[test]
    fn every_variant_layout() {
        let deg = ANGLE_UNITS_PER_DEG;
        let cases = [
            (401, 40 * deg, deg / 4, 140 * deg),
            (201, 40 * deg, deg / 2, 140 * deg),
            (101, 40 * deg, deg, 140 * deg),
            (361, 0, deg / 2, 180 * deg),
            (181, 0, deg, 180 * deg),
        ];
        for (n, start, step, last) in cases {
            let values = [0x0123u16; 401];
            // 401 values fill the largest frame: no room for the indices.
            let idx = if n < 401 { Some((7, 1)) } else { None };
            let (f, len) = b0(&values[..n], Unit::Mm, None, idx);
            let r = TelegramRepr::parse_bytes(&f[..len]).unwrap();
            let mut s = Scan::new();
            decode_scan(&r, ValueMode::Range16, &mut s).unwrap();
            assert_eq!(s.len(), n);
            assert_eq!((s.header.start_angle, s.header.angle_step), (start, step));
            assert_eq!(*s.angles().last().unwrap(), last, "n={n}");
            if idx.is_some() {
                assert_eq!((s.header.scan_counter, s.header.telegram_counter), (7, 1));
            }
            assert!(s.ranges_mm(0).iter().all(|&r| r == 0x0123));
        }
        assert_eq!(layout_for(400, None), Err(Error::UnknownLayout));
        assert_eq!(layout_for(201, Some(1)), Err(Error::UnknownLayout));
    }

    #[test]
    fn partial_scans_shift_by_their_offset() {
        let values = [500u16; 101];
        for q in 0..4u8 {
            let (f, n) = b0(&values, Unit::Cm, Some(q), None);
            let r = TelegramRepr::parse_bytes(&f[..n]).unwrap();
            let mut s = Scan::new();
            decode_scan(&r, ValueMode::Range13FieldsDazzle, &mut s).unwrap();
            assert_eq!(s.header.partial_offset_qdeg, Some(q));
            assert_eq!(
                s.angles()[0],
                40 * ANGLE_UNITS_PER_DEG + i32::from(q) * 2500
            );
            assert_eq!(s.header.angle_step, ANGLE_UNITS_PER_DEG);
            assert_eq!(s.ranges_mm(0)[50], 5000);
        }
    }

    #[test]
    fn value_modes_flags_and_special_values() {
        let m = ValueMode::Range13FieldsDazzle;
        assert_eq!(m.split(0x0123), (0x123, 0, 0));
        assert_eq!(m.split(0x2000 | 5), (5, flags::FIELD_A, 0));
        assert_eq!(m.split(0x4000 | 5), (5, flags::FIELD_B, 0));
        assert_eq!(m.split(0x8000 | 5), (5, flags::DAZZLED, 0));
        assert_eq!(m.split(0x1FFF), (0, flags::NO_ECHO, 0));
        assert_eq!(m.split(0x1FFE), (0, flags::DAZZLED, 0));
        assert_eq!(m.split(0x1FFD), (0, flags::OVERFLOW, 0));
        assert_eq!(m.split(0x1FFB), (0, flags::LOW_SNR, 0));
        assert_eq!(m.split(0x1FFA), (0, flags::CHANNEL_ERROR, 0));
        assert_eq!(m.split(0x1FF7), (0, flags::ABOVE_MAX, 0));
        assert_eq!(m.split(0x3FFF), (0, flags::NO_ECHO | flags::FIELD_A, 0));
        assert_eq!(
            ValueMode::Range13FieldsAbc.split(0x8001),
            (1, flags::FIELD_C, 0)
        );
        assert_eq!(ValueMode::Range13Reflector.split(0xE000 | 42), (42, 0, 7));
        assert_eq!(
            ValueMode::Range13Reflector.split(0x1FFB),
            (0, flags::LOW_SNR, 0)
        );
        assert_eq!(
            ValueMode::Range14Fields.split(0x4000 | 0x3FFF),
            (0x3FFF, flags::FIELD_A, 0)
        );
        assert_eq!(
            ValueMode::Range14Fields.split(0x8000 | 9),
            (9, flags::FIELD_B, 0)
        );
        assert_eq!(ValueMode::Range14Reflector.split(0xC000 | 9), (9, 0, 3));
        assert_eq!(
            ValueMode::Range15Field.split(0x8000 | 0x7000),
            (0x7000, flags::FIELD_A, 0)
        );
        assert_eq!(ValueMode::Range15Reflector.split(0x8000 | 1), (1, 0, 1));
        assert_eq!(ValueMode::Range16.split(0xFFFF), (0xFFFF, 0, 0));
    }

    #[test]
    fn reflector_mode_fills_reflectivity_and_invalid_points_are_skipped() {
        let mut values = [0u16; 181];
        values[0] = 0xE000 | 250; // level 7, 250 cm
        values[1] = 0x1FFF; // no echo
        values[2] = 0x2000 | 100; // level 1
        let (f, n) = b0(&values, Unit::Cm, None, None);
        let r = TelegramRepr::parse_bytes(&f[..n]).unwrap();
        let mut s = Scan::new();
        decode_scan(&r, ValueMode::Range13Reflector, &mut s).unwrap();
        assert_eq!(s.header.reflectivity_full_scale, 7);
        assert_eq!(&s.reflectivity(0)[..3], &[7, 0, 1]);
        assert_eq!(&s.ranges_mm(0)[..3], &[2500, 0, 1000]);
        assert_eq!(s.flags()[1], flags::NO_ECHO);
        let p = s.point(0, 0).unwrap();
        assert!((p.y + 2.5).abs() < 1e-5 && p.x.abs() < 1e-5 && (p.reflectance - 1.0).abs() < 1e-6);
        assert!(s.point(0, 1).is_none());
    }

    #[test]
    fn bad_scan_replies() {
        let values = [1u16; 181];
        let (f, n) = b0(&values, Unit::Mm, None, None);
        let r = TelegramRepr::parse_bytes(&f[..n]).unwrap();
        let mut s = Scan::new();
        // Wrong command.
        let not = TelegramRepr { command: 0xB1, ..r };
        assert_eq!(
            decode_scan(&not, ValueMode::Range16, &mut s),
            Err(Error::NotScanReply)
        );
        // Count larger than the data.
        let short = TelegramRepr {
            data: &r.data[..100],
            ..r
        };
        assert_eq!(
            decode_scan(&short, ValueMode::Range16, &mut s),
            Err(Error::BadCount)
        );
        // One stray byte.
        let odd = TelegramRepr {
            data: &r.data[..r.data.len() - 2],
            ..r
        };
        assert_eq!(
            decode_scan(&odd, ValueMode::Range16, &mut s),
            Err(Error::BadCount)
        );
        // Unknown unit bits.
        let mut d = [0u8; 2 + 2 * 181 + 1];
        d.copy_from_slice(r.data);
        d[1] |= 0xC0;
        let unit = TelegramRepr { data: &d, ..r };
        assert_eq!(
            decode_scan(&unit, ValueMode::Range16, &mut s),
            Err(Error::UnknownUnit)
        );
        // Unknown layout.
        let (f2, n2) = b0(&values[..100], Unit::Mm, None, None);
        let r2 = TelegramRepr::parse_bytes(&f2[..n2]).unwrap();
        assert_eq!(
            decode_scan(&r2, ValueMode::Range16, &mut s),
            Err(Error::UnknownLayout)
        );
        assert!(s.is_empty());
    }

    #[test]
    fn framer_resyncs_after_garbage_and_corruption() {
        let values = [300u16; 101];
        let (f, n) = b0(&values, Unit::Cm, None, None);
        let mut corrupt = [0u8; MAX_FRAME_LEN];
        corrupt[..n].copy_from_slice(&f[..n]);
        corrupt[100] ^= 0x55;
        let mut st = [0u8; 2048];
        let mut fr = Framer::<Lms2xx>::new(&mut st);
        let mut frames = 0;
        let mut feed = |fr: &mut Framer<'_, Lms2xx>, bytes: &[u8]| {
            fr.push(bytes);
            while let Some(ev) = fr.next_event() {
                if let Event::Frame(b) = ev {
                    assert!(TelegramRepr::parse_bytes(b).is_ok());
                    frames += 1;
                }
            }
        };
        feed(&mut fr, &[0xFF, 0x80, 0x02, 0x02]);
        feed(&mut fr, &corrupt[..n]);
        feed(&mut fr, &f[..n]);
        feed(&mut fr, &[NAK]);
        feed(&mut fr, &f[..n]);
        assert_eq!(frames, 2);
        let s = fr.stats();
        assert_eq!((s.frames, s.naks), (2, 1));
        assert!(s.checksum >= 1);
        assert!(s.dropped_bytes >= n as u64);
    }

    #[test]
    fn framer_waits_for_a_partial_frame() {
        let (f, n) = b0(&[1u16; 181], Unit::Mm, None, None);
        let mut st = [0u8; 1024];
        let mut fr = Framer::<Lms2xx>::new(&mut st);
        fr.push(&f[..3]);
        assert_eq!(fr.next_event(), None);
        fr.push(&f[3..n - 1]);
        assert_eq!(fr.next_event(), None);
        fr.push(&f[n - 1..n]);
        assert!(matches!(fr.next_event(), Some(Event::Frame(b)) if b.len() == n));
        assert_eq!(fr.stats().errors(), 0);
    }
}
