//! CAN frames of the vehicle interface: the frame type, end-to-end protection and the
//! messages of `can/ugv_perception.dbc`.
//!
//! The DBC file is the source of truth. [`messages`] is generated from it at build time
//! (`build/dbc.rs`), signal for signal (start bit, length, sign, factor, offset, range), and
//! `tests/can_cantools.rs` proves frame by frame that these encoders give the same bytes as
//! `cantools` for the same values, and that the signal tables equal the DBC's.
//!
//! Promises: everything here is `no_std` and allocation-free; no function panics on any
//! input. [`CanFrame::new`] refuses over-long payloads and out-of-range identifiers; encoders
//! saturate out-of-range physical values at the DBC limits (NaN encodes as the minimum);
//! decoders check identifier, length and CRC before they read a signal.
//!
//! Layout of every frame (classic CAN, 11-bit id, 8 data bytes, Intel byte order):
//!
//! | byte | bits | content |
//! | --- | --- | --- |
//! | 0 | 0..7 | CRC-8 SAE J1850 over data ID (low, high) and bytes 1..7 ([`e2e`]) |
//! | 1 | 8..11 | alive counter 0..14 per identifier |
//! | 1..7 | 12..63 | the message's signals ([`messages`]) |

pub mod e2e;
pub mod messages;
pub mod signal;

pub use e2e::{AliveCounter, E2eError, E2eReceiver, E2eStatus};
pub use messages::{Message, MessageDef, SignalDef};

/// Largest standard (11-bit) identifier.
pub const MAX_STANDARD_ID: u32 = 0x7FF;
/// Largest extended (29-bit) identifier.
pub const MAX_EXTENDED_ID: u32 = 0x1FFF_FFFF;
/// Payload bytes of a classic CAN frame.
pub const MAX_DLC: usize = 8;

/// Why a CAN frame or identifier could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameError {
    /// The identifier does not fit 11 bits (standard) or 29 bits (extended).
    IdOutOfRange,
    /// More than 8 payload bytes for a classic CAN frame.
    PayloadTooLong,
}

impl core::fmt::Display for FrameError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FrameError::IdOutOfRange => {
                f.write_str("CAN identifier does not fit 11 bits (standard) or 29 bits (extended)")
            }
            FrameError::PayloadTooLong => {
                f.write_str("more than 8 payload bytes for a classic CAN frame")
            }
        }
    }
}

impl core::error::Error for FrameError {}

/// A CAN identifier, standard (11 bit) or extended (29 bit); only valid values exist.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum CanId {
    /// 11-bit identifier.
    Standard(u16),
    /// 29-bit identifier.
    Extended(u32),
}

impl CanId {
    /// A standard identifier.
    ///
    /// # Errors
    /// [`FrameError::IdOutOfRange`] when `id > 0x7FF`.
    pub const fn standard(id: u32) -> Result<Self, FrameError> {
        if id > MAX_STANDARD_ID {
            Err(FrameError::IdOutOfRange)
        } else {
            Ok(CanId::Standard(id as u16))
        }
    }

    /// An extended identifier.
    ///
    /// # Errors
    /// [`FrameError::IdOutOfRange`] when `id > 0x1FFF_FFFF`.
    pub const fn extended(id: u32) -> Result<Self, FrameError> {
        if id > MAX_EXTENDED_ID {
            Err(FrameError::IdOutOfRange)
        } else {
            Ok(CanId::Extended(id))
        }
    }

    /// The identifier's numeric value (without any flag bit).
    pub const fn raw(self) -> u32 {
        match self {
            CanId::Standard(id) => id as u32,
            CanId::Extended(id) => id,
        }
    }

    /// True for a 29-bit identifier.
    pub const fn is_extended(self) -> bool {
        matches!(self, CanId::Extended(_))
    }
}

/// A classic CAN data frame: identifier, length 0..=8 and the payload.
///
/// Bytes beyond `len` are always zero, so two frames with equal content compare equal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: CanId,
    len: u8,
    data: [u8; MAX_DLC],
}

impl CanFrame {
    /// A frame with `payload` as its data.
    ///
    /// # Errors
    /// [`FrameError::PayloadTooLong`] when `payload` is longer than 8 bytes.
    pub fn new(id: CanId, payload: &[u8]) -> Result<Self, FrameError> {
        if payload.len() > MAX_DLC {
            return Err(FrameError::PayloadTooLong);
        }
        let mut data = [0u8; MAX_DLC];
        data[..payload.len()].copy_from_slice(payload);
        Ok(Self {
            id,
            len: payload.len() as u8,
            data,
        })
    }

    /// A standard-id frame of 8 bytes (what every message of the DBC uses).
    ///
    /// # Errors
    /// [`FrameError::IdOutOfRange`] when `id > 0x7FF`.
    pub fn new_standard8(id: u32, data: [u8; MAX_DLC]) -> Result<Self, FrameError> {
        Ok(Self {
            id: CanId::standard(id)?,
            len: MAX_DLC as u8,
            data,
        })
    }

    /// The identifier.
    pub const fn id(&self) -> CanId {
        self.id
    }

    /// The data length code (payload bytes, 0..=8).
    pub const fn len(&self) -> usize {
        self.len as usize
    }

    /// True when the frame carries no payload.
    pub const fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The payload (exactly [`len`](Self::len) bytes).
    pub fn data(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }

    /// All 8 data bytes, zero beyond the length.
    pub const fn data8(&self) -> &[u8; MAX_DLC] {
        &self.data
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identifiers_are_range_checked() {
        assert_eq!(CanId::standard(0x7FF), Ok(CanId::Standard(0x7FF)));
        assert_eq!(CanId::standard(0x800), Err(FrameError::IdOutOfRange));
        assert_eq!(
            CanId::extended(0x1FFF_FFFF).map(CanId::raw),
            Ok(0x1FFF_FFFF)
        );
        assert_eq!(CanId::extended(0x2000_0000), Err(FrameError::IdOutOfRange));
        assert!(CanId::extended(5).unwrap().is_extended());
        assert!(!CanId::standard(5).unwrap().is_extended());
    }

    #[test]
    fn frame_refuses_over_long_payload() {
        let id = CanId::standard(0x123).unwrap();
        assert_eq!(CanFrame::new(id, &[0; 9]), Err(FrameError::PayloadTooLong));
        let f = CanFrame::new(id, &[1, 2, 3]).unwrap();
        assert_eq!(f.len(), 3);
        assert_eq!(f.data(), &[1, 2, 3]);
        assert_eq!(f.data8(), &[1, 2, 3, 0, 0, 0, 0, 0]);
        assert!(CanFrame::new(id, &[]).unwrap().is_empty());
        assert_eq!(
            CanFrame::new_standard8(0x800, [0; 8]),
            Err(FrameError::IdOutOfRange)
        );
    }
}
