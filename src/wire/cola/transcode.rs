//! CoLa-B → CoLa-A transcoding of an `LMDscandata` payload.

use super::fields::{BinFields, Fields};
use super::message::parse_message;
use super::Error;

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

pub(super) struct AsciiWriter<'o> {
    pub(super) out: &'o mut [u8],
    pub(super) n: usize,
}

impl AsciiWriter<'_> {
    pub(super) fn raw(&mut self, b: &[u8]) -> Result<(), Error> {
        let dst = self
            .out
            .get_mut(self.n..self.n + b.len())
            .ok_or(Error::BufferTooSmall)?;
        dst.copy_from_slice(b);
        self.n += b.len();
        Ok(())
    }

    pub(super) fn token(&mut self, b: &[u8]) -> Result<(), Error> {
        if b.iter().any(|c| !(0x20..=0x7E).contains(c)) {
            return Err(Error::BadFrame);
        }
        self.raw(b" ")?;
        self.raw(b)
    }

    pub(super) fn hex(&mut self, v: u32, min_digits: usize) -> Result<(), Error> {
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

    pub(super) fn num(&mut self, v: u32) -> Result<(), Error> {
        self.hex(v, 1)
    }

    pub(super) fn float(&mut self, bits: u32) -> Result<(), Error> {
        self.hex(bits, 8)
    }
}
