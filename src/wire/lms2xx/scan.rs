//! Scan replies' value words (modes, units, count word, layout) decoded into a [`Scan`].

use super::telegram::{u16_le, TelegramRepr};
use super::{command, Error, SCAN_FREQUENCY_CHZ};
use crate::wire::scan::{flags, Scan, Source, ANGLE_UNITS_PER_DEG};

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

    pub(super) fn range_bits(self) -> u32 {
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

pub(super) fn bit(upper: u16, n: u32, flag: u16) -> u16 {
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
