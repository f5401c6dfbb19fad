//! Signal packing: Intel (little-endian) bit fields and the DBC's physical ↔ raw scaling.
//!
//! `raw = round((physical − offset) / factor)` with ties to even (what `cantools` does,
//! Python's `round`), computed in `f64`; `physical = raw · factor + offset`. Encoding
//! saturates at the signal's DBC range `[min|max]` and at its bit width; NaN encodes as the
//! minimum. No function here panics: start bit and length are masked to the 64-bit payload.

/// One signal of a DBC message (Intel byte order; the DBC uses no Motorola signals).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SignalDef {
    /// Signal name as in the DBC.
    pub name: &'static str,
    /// Start bit (least significant bit, Intel numbering).
    pub start: u8,
    /// Length in bits, 1..=64.
    pub len: u8,
    /// Two's-complement signed raw value.
    pub signed: bool,
    /// Physical value of one raw step.
    pub factor: f64,
    /// Physical value of raw 0.
    pub offset: f64,
    /// Smallest physical value (DBC range).
    pub min: f64,
    /// Largest physical value (DBC range).
    pub max: f64,
    /// Smallest raw value (range ∩ bit width), computed by the constructors.
    pub raw_min: i64,
    /// Largest raw value (range ∩ bit width), computed by the constructors.
    pub raw_max: i64,
}

const fn const_ceil(x: f64) -> i64 {
    let q = x as i64;
    if (q as f64) < x {
        q + 1
    } else {
        q
    }
}

const fn const_floor(x: f64) -> i64 {
    let q = x as i64;
    if (q as f64) > x {
        q - 1
    } else {
        q
    }
}

/// Raw limits of a signal: its range in raw steps, cut to its bit width.
const fn limits(len: u8, signed: bool, factor: f64, offset: f64, min: f64, max: f64) -> (i64, i64) {
    let len = if len == 0 {
        1
    } else if len > 63 {
        63
    } else {
        len
    };
    let (lo_bits, hi_bits) = if signed {
        (-(1i64 << (len - 1)), (1i64 << (len - 1)) - 1)
    } else {
        (0, (1i64 << len) - 1)
    };
    let mut lo = const_ceil((min - offset) / factor - 1e-9);
    let mut hi = const_floor((max - offset) / factor + 1e-9);
    if lo < lo_bits {
        lo = lo_bits;
    }
    if lo > hi_bits {
        lo = hi_bits;
    }
    if hi > hi_bits {
        hi = hi_bits;
    }
    if hi < lo {
        hi = lo;
    }
    (lo, hi)
}

impl SignalDef {
    /// A signal as the DBC writes it: `start|len@1± (factor,offset) [min|max]`.
    #[allow(clippy::too_many_arguments)]
    pub const fn new(
        name: &'static str,
        start: u8,
        len: u8,
        signed: bool,
        factor: f64,
        offset: f64,
        min: f64,
        max: f64,
    ) -> Self {
        let (raw_min, raw_max) = limits(len, signed, factor, offset, min, max);
        Self {
            name,
            start,
            len,
            signed,
            factor,
            offset,
            min,
            max,
            raw_min,
            raw_max,
        }
    }

    /// An unsigned signal.
    pub const fn unsigned(
        name: &'static str,
        start: u8,
        len: u8,
        factor: f64,
        min: f64,
        max: f64,
    ) -> Self {
        let (raw_min, raw_max) = limits(len, false, factor, 0.0, min, max);
        Self {
            name,
            start,
            len,
            signed: false,
            factor,
            offset: 0.0,
            min,
            max,
            raw_min,
            raw_max,
        }
    }

    /// A signed signal.
    pub const fn signed(
        name: &'static str,
        start: u8,
        len: u8,
        factor: f64,
        min: f64,
        max: f64,
    ) -> Self {
        let (raw_min, raw_max) = limits(len, true, factor, 0.0, min, max);
        Self {
            name,
            start,
            len,
            signed: true,
            factor,
            offset: 0.0,
            min,
            max,
            raw_min,
            raw_max,
        }
    }

    /// A 1-bit flag.
    pub const fn flag(name: &'static str, start: u8) -> Self {
        Self::unsigned(name, start, 1, 1.0, 0.0, 1.0)
    }

    /// Smallest and largest raw value this signal may carry (range ∩ bit width).
    pub const fn raw_limits(&self) -> (i64, i64) {
        (self.raw_min, self.raw_max)
    }

    /// The raw value of `physical`, rounded half to even and saturated at the limits.
    pub fn to_raw(&self, physical: f64) -> i64 {
        let (lo, hi) = self.raw_limits();
        if physical.is_nan() {
            return lo;
        }
        let r = libm::rint((physical - self.offset) / self.factor);
        if r <= lo as f64 {
            lo
        } else if r >= hi as f64 {
            hi
        } else {
            r as i64
        }
    }

    /// The physical value of `raw`.
    pub fn to_physical(&self, raw: i64) -> f64 {
        raw as f64 * self.factor + self.offset
    }

    /// Writes `physical` into the payload.
    pub fn put(&self, data: &mut [u8; 8], physical: f64) {
        put_raw(data, self.start, self.len, self.to_raw(physical) as u64);
    }

    /// Reads the raw value (sign-extended for signed signals).
    pub fn get_raw(&self, data: &[u8; 8]) -> i64 {
        let v = get_raw(data, self.start, self.len);
        let len = u32::from(self.len.clamp(1, 64));
        if self.signed && len < 64 && v & (1u64 << (len - 1)) != 0 {
            (v | !((1u64 << len) - 1)) as i64
        } else {
            v as i64
        }
    }

    /// Reads the physical value.
    pub fn get(&self, data: &[u8; 8]) -> f64 {
        self.to_physical(self.get_raw(data))
    }
}

fn mask(len: u8) -> u64 {
    match len {
        0 => 0,
        64.. => u64::MAX,
        n => (1u64 << n) - 1,
    }
}

/// Writes the low `len` bits of `raw` at Intel start bit `start`; other bits are kept.
pub fn put_raw(data: &mut [u8; 8], start: u8, len: u8, raw: u64) {
    let start = u32::from(start & 63);
    let len = len.min(64 - start as u8);
    let m = mask(len) << start;
    let word = u64::from_le_bytes(*data);
    let word = (word & !m) | ((raw << start) & m);
    *data = word.to_le_bytes();
}

/// Reads `len` bits at Intel start bit `start`, zero-extended.
pub fn get_raw(data: &[u8; 8], start: u8, len: u8) -> u64 {
    let start = u32::from(start & 63);
    let len = len.min(64 - start as u8);
    (u64::from_le_bytes(*data) >> start) & mask(len)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn put_and_get_keep_other_bits() {
        let mut d = [0xA5u8; 8];
        put_raw(&mut d, 12, 11, 0x7FF);
        assert_eq!(get_raw(&d, 12, 11), 0x7FF);
        assert_eq!(d[0], 0xA5, "bits below untouched");
        assert_eq!(
            get_raw(&d, 23, 41),
            get_raw(&[0xA5u8; 8], 23, 41),
            "bits above untouched"
        );
        put_raw(&mut d, 12, 11, 0);
        assert_eq!(get_raw(&d, 12, 11), 0);
        put_raw(&mut d, 0, 64, 0x0123_4567_89AB_CDEF);
        assert_eq!(d, 0x0123_4567_89AB_CDEFu64.to_le_bytes());
    }

    #[test]
    fn signed_values_sign_extend() {
        let s = SignalDef::signed("x", 24, 12, 0.05, -102.4, 102.35);
        let mut d = [0u8; 8];
        s.put(&mut d, -1.0);
        assert_eq!(s.get_raw(&d), -20);
        assert!((s.get(&d) + 1.0).abs() < 1e-9);
        s.put(&mut d, -102.4);
        assert_eq!(s.get_raw(&d), -2048);
    }

    #[test]
    fn encoding_saturates_and_handles_nan() {
        let bel = SignalDef::unsigned("bel", 32, 8, 0.005, 0.0, 1.0);
        assert_eq!(bel.raw_limits(), (0, 200));
        assert_eq!(bel.to_raw(1.7), 200, "range, not bit width, limits");
        assert_eq!(bel.to_raw(-0.3), 0);
        assert_eq!(bel.to_raw(f64::NAN), 0);
        assert_eq!(bel.to_raw(f64::INFINITY), 200);
        let y = SignalDef::signed("y", 36, 11, 0.05, -51.2, 51.15);
        assert_eq!(y.raw_limits(), (-1024, 1023));
        assert_eq!(y.to_raw(-1e9), -1024);
    }

    #[test]
    fn rounding_is_half_to_even_like_cantools() {
        let s = SignalDef::unsigned("c", 0, 8, 1.0, 0.0, 255.0);
        assert_eq!(s.to_raw(2.5), 2);
        assert_eq!(s.to_raw(3.5), 4);
        assert_eq!(s.to_raw(3.4999), 3);
    }

    #[test]
    fn malformed_definitions_do_not_panic() {
        let s = SignalDef::unsigned("odd", 60, 12, 1.0, 0.0, 4095.0);
        let mut d = [0u8; 8];
        s.put(&mut d, 4095.0);
        assert_eq!(get_raw(&d, 60, 4), 0xF);
        let z = SignalDef::unsigned("zero", 3, 0, 1.0, 0.0, 1.0);
        z.put(&mut d, 1.0);
        let _ = z.get(&d);
    }
}
