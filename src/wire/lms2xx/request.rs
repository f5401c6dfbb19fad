//! Requests the host sends (baud, variant, mode, scan), and the scan reply they bring.

use super::scan::{CountWord, Unit};
use super::telegram::{Telegram, TelegramRepr};
use super::{command, Error, CRC_LEN, HEADER_LEN, HOST_ADDRESS, MAX_FRAME_LEN, STX};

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
    pub(super) fn encode(&self, data: &mut [u8; 9]) -> (u8, usize) {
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
