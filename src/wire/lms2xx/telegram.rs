//! The LMS2xx telegram: header, length, CRC, status byte, the [`Format`] of the stream.

use super::{crc16, Error, ACK, CRC_LEN, HEADER_LEN, MAX_FRAME_LEN, MAX_LEN_FIELD, NAK, STX};
use crate::wire::framer::{Format, FrameError, Step};

pub(super) mod field {
    pub const STX: usize = 0;
    pub const ADDRESS: usize = 1;
    pub const LENGTH: core::ops::Range<usize> = 2..4;
    pub const COMMAND: usize = 4;
    pub const DATA: usize = 5;
}

pub(super) fn u16_le(b: &[u8], at: usize) -> u16 {
    match (b.get(at), b.get(at + 1)) {
        (Some(&lo), Some(&hi)) => u16::from_le_bytes([lo, hi]),
        _ => 0,
    }
}

/// A view of an LMS2xx telegram in a byte buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Telegram<T: AsRef<[u8]>> {
    pub(super) buffer: T,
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
