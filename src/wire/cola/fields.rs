//! Field readers of a CoLa payload: binary (CoLa-B) and ASCII hex / decimal (CoLa-A).

use super::Error;

/// Field reader shared by the two framings.
pub(super) trait Fields<'a> {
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

pub(super) struct BinFields<'a> {
    pub(super) b: &'a [u8],
    pub(super) pos: usize,
}

impl<'a> BinFields<'a> {
    pub(super) fn take(&mut self, n: usize) -> Result<&'a [u8], Error> {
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

pub(super) struct AsciiFields<'a> {
    pub(super) b: &'a [u8],
    pub(super) pos: usize,
}

impl<'a> AsciiFields<'a> {
    pub(super) fn new(b: &'a [u8]) -> Self {
        Self { b, pos: 0 }
    }

    /// The next token; consumes the single space after it.
    pub(super) fn token(&mut self) -> Result<&'a [u8], Error> {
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
    pub(super) fn hex(&mut self) -> Result<u32, Error> {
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
    pub(super) fn signed(&mut self) -> Result<u32, Error> {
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
pub(super) const HEX_SPACE: u8 = 0xFE;
/// Hex digit values; [`HEX_SPACE`] for a space, 0xFF for anything else.
pub(super) const HEX: [u8; 256] = {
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

pub(super) fn fits(v: u32, width: usize) -> Result<u32, Error> {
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
