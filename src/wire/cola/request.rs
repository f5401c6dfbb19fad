//! Requests the driver sends (login, start/stop measurement, …) and their encoding.

use super::frame::emit_frame;
use super::{Error, Framing};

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
    pub(super) fn payload(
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

pub(super) struct Writer<'o> {
    pub(super) out: &'o mut [u8; MAX_REQUEST_PAYLOAD],
    pub(super) n: usize,
}

impl Writer<'_> {
    pub(super) fn put(&mut self, b: &[u8]) -> Result<(), Error> {
        let dst = self
            .out
            .get_mut(self.n..self.n + b.len())
            .ok_or(Error::BadCommand)?;
        dst.copy_from_slice(b);
        self.n += b.len();
        Ok(())
    }

    pub(super) fn hex(&mut self, v: u32, digits: usize) -> Result<(), Error> {
        for i in (0..digits).rev() {
            let d = ((v >> (4 * i)) & 0xF) as u8;
            self.put(&[if d < 10 { b'0' + d } else { b'A' + d - 10 }])?;
        }
        Ok(())
    }
}
