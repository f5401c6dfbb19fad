//! The versioned binary format of a quantized network, read by the firmware and written by
//! the training program.
//!
//! All integers little-endian. Version 2 (written; version 1 is read too):
//!
//! | offset | size | field |
//! | --- | --- | --- |
//! | 0 | 4 | magic `b"UGVN"` |
//! | 4 | 2 | version (`2`; `1` has no class reliabilities) |
//! | 6 | 1 | profile code ([`Profile::code`]) |
//! | 7 | 1 | reserved, 0 |
//! | 8 | 2 × 4 | `n_in`, `n_h1`, `n_h2`, `n_out` (u16) |
//! | 16 | 4 | feature mask (u32, bit k ⇔ `FeatureVector::NAMES[k]`) |
//! | 20 | 4 | reliability (f32, held-out int8 accuracy) |
//! | 24 | 4 `n_out` | class reliabilities (f32 each, 0–1; version 2 only: [`QuantNet::class_reliability`]) |
//! | … | `n_in` | transform codes (u8) |
//! | … | 4 `n_in` | means (f32) |
//! | … | 4 `n_in` | 1 / standard deviations (f32) |
//! | … | 256 | sigmoid lookup table (i8) |
//! | … | per layer 1, 2, 3 | weights `out × in` (i8, row-major by output), bias `out` (i32), multiplier `out` (i32), shift `out` (u8) |
//! | end − 4 | 4 | CRC-32 (IEEE, reflected, as zlib) of every byte before it |
//!
//! [`parse`] checks magic, version, sizes against the `memory.toml` capacities, every code,
//! the exact length and the CRC, so a parsed [`QuantNet`] can never index out of bounds.

use super::{Profile, QLayer, QuantNet, Transform, HIDDEN1, HIDDEN2, MAX_INPUTS, MAX_OUTPUTS};
use crate::perception::features::FEATURE_LEN;

/// The blob's magic bytes.
pub const MAGIC: [u8; 4] = *b"UGVN";
/// The version this build writes.
pub const VERSION: u16 = 2;
/// The oldest version this build reads (one reliability for every class).
pub const VERSION_V1: u16 = 1;

/// Why a blob was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BlobError {
    /// Shorter than its header or than its sizes say.
    Truncated,
    /// Longer than its sizes say.
    TrailingBytes,
    /// The magic is not `UGVN`.
    BadMagic,
    /// A version this build does not know.
    UnknownVersion(u16),
    /// An unknown profile code.
    UnknownProfile(u8),
    /// An unknown transform code.
    UnknownTransform(u8),
    /// A layer size is 0 or beyond the `memory.toml` [nn] capacity, or the feature mask does
    /// not select exactly `n_in` features.
    BadShape,
    /// The CRC does not match.
    BadCrc,
    /// The output buffer is too short ([`emit`]).
    BufferTooShort,
}

impl core::fmt::Display for BlobError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            BlobError::Truncated => f.write_str("network blob is shorter than its header or its sizes say"),
            BlobError::TrailingBytes => f.write_str("network blob is longer than its sizes say"),
            BlobError::BadMagic => f.write_str("not a network blob (the magic is not UGVN)"),
            BlobError::UnknownVersion(v) => write!(f, "network blob version {v} is not one this build knows"),
            BlobError::UnknownProfile(p) => write!(f, "network blob names unknown profile code {p}"),
            BlobError::UnknownTransform(t) => write!(f, "network blob names unknown feature transform code {t}"),
            BlobError::BadShape => f.write_str("network blob layer sizes are 0 or beyond memory.toml [nn] (max_inputs, hidden1, hidden2, max_outputs), or its feature mask does not select exactly its input count"),
            BlobError::BadCrc => f.write_str("network blob CRC does not match (corrupted file)"),
            BlobError::BufferTooShort => f.write_str("output buffer too short for the network blob"),
        }
    }
}

impl core::error::Error for BlobError {}

/// CRC-32 (IEEE 802.3, reflected polynomial 0xEDB88320, init and final xor 0xFFFFFFFF).
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = 0xFFFF_FFFFu32;
    for &b in bytes {
        crc ^= b as u32;
        for _ in 0..8 {
            let mask = (crc & 1).wrapping_neg();
            crc = (crc >> 1) ^ (0xEDB8_8320 & mask);
        }
    }
    !crc
}

/// Exact byte length of a blob of [`VERSION`] with these sizes.
pub const fn blob_len(n_in: usize, h1: usize, h2: usize, n_out: usize) -> usize {
    blob_len_v1(n_in, h1, h2, n_out) + 4 * n_out
}

/// Exact byte length of a version-1 blob (no class reliabilities) with these sizes.
pub const fn blob_len_v1(n_in: usize, h1: usize, h2: usize, n_out: usize) -> usize {
    const fn layer(o: usize, i: usize) -> usize {
        o * i + o * 9
    }
    24 + n_in * 9 + 256 + layer(h1, n_in) + layer(h2, h1) + layer(n_out, h2) + 4
}

/// The largest blob the capacities allow.
pub const MAX_BLOB_BYTES: usize = blob_len(MAX_INPUTS, HIDDEN1, HIDDEN2, MAX_OUTPUTS);

struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> Result<[u8; N], BlobError> {
        let end = self.at.checked_add(N).ok_or(BlobError::Truncated)?;
        let s = self.b.get(self.at..end).ok_or(BlobError::Truncated)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        self.at = end;
        Ok(a)
    }
    fn u8(&mut self) -> Result<u8, BlobError> {
        Ok(self.take::<1>()?[0])
    }
    fn u16(&mut self) -> Result<u16, BlobError> {
        Ok(u16::from_le_bytes(self.take()?))
    }
    fn u32(&mut self) -> Result<u32, BlobError> {
        Ok(u32::from_le_bytes(self.take()?))
    }
    fn i32(&mut self) -> Result<i32, BlobError> {
        Ok(i32::from_le_bytes(self.take()?))
    }
    fn f32(&mut self) -> Result<f32, BlobError> {
        Ok(f32::from_le_bytes(self.take()?))
    }
    fn layer<const O: usize, const I: usize>(
        &mut self,
        o: usize,
        i: usize,
        l: &mut QLayer<O, I>,
    ) -> Result<(), BlobError> {
        l.n_out = o;
        l.n_in = i;
        for row in l.w.iter_mut().take(o) {
            for w in row.iter_mut().take(i) {
                *w = self.u8()? as i8;
            }
        }
        for b in l.bias.iter_mut().take(o) {
            *b = self.i32()?;
        }
        for m in l.mult.iter_mut().take(o) {
            *m = self.i32()?;
        }
        for s in l.shift.iter_mut().take(o) {
            *s = self.u8()?;
        }
        Ok(())
    }
}

/// Parse a blob into a network.
///
/// # Errors
/// Every [`BlobError`] except [`BlobError::BufferTooShort`].
pub fn parse(b: &[u8]) -> Result<QuantNet, BlobError> {
    let mut r = Reader { b, at: 0 };
    if r.take::<4>()? != MAGIC {
        return Err(BlobError::BadMagic);
    }
    let version = r.u16()?;
    if version != VERSION && version != VERSION_V1 {
        return Err(BlobError::UnknownVersion(version));
    }
    let pcode = r.u8()?;
    let profile = Profile::from_code(pcode).ok_or(BlobError::UnknownProfile(pcode))?;
    let _reserved = r.u8()?;
    let (n_in, h1, h2, n_out) = (
        r.u16()? as usize,
        r.u16()? as usize,
        r.u16()? as usize,
        r.u16()? as usize,
    );
    let feature_mask = r.u32()?;
    let reliability = r.f32()?;
    let shape_ok = (1..=MAX_INPUTS).contains(&n_in)
        && (1..=HIDDEN1).contains(&h1)
        && (1..=HIDDEN2).contains(&h2)
        && (2..=MAX_OUTPUTS).contains(&n_out)
        && feature_mask >> FEATURE_LEN == 0
        && feature_mask.count_ones() as usize == n_in
        && (0.0..=1.0).contains(&reliability);
    if !shape_ok {
        return Err(BlobError::BadShape);
    }
    let want = if version == VERSION_V1 {
        blob_len_v1(n_in, h1, h2, n_out)
    } else {
        blob_len(n_in, h1, h2, n_out)
    };
    if b.len() < want {
        return Err(BlobError::Truncated);
    }
    if b.len() > want {
        return Err(BlobError::TrailingBytes);
    }
    let stored = u32::from_le_bytes([b[want - 4], b[want - 3], b[want - 2], b[want - 1]]);
    if crc32(&b[..want - 4]) != stored {
        return Err(BlobError::BadCrc);
    }
    // Entries beyond the outputs stay 0; a version-1 blob has one reliability for all.
    let mut class_reliability = [0.0f32; MAX_OUTPUTS];
    for c in class_reliability.iter_mut().take(n_out) {
        *c = if version == VERSION_V1 {
            reliability
        } else {
            r.f32()?
        };
        if !(0.0..=1.0).contains(c) {
            return Err(BlobError::BadShape);
        }
    }
    let mut net = QuantNet {
        profile,
        feature_mask,
        reliability,
        class_reliability,
        n_in,
        transform: [Transform::Identity; MAX_INPUTS],
        mean: [0.0; MAX_INPUTS],
        inv_std: [0.0; MAX_INPUTS],
        lut: [0; 256],
        l1: QLayer::ZERO,
        l2: QLayer::ZERO,
        l3: QLayer::ZERO,
    };
    for t in net.transform.iter_mut().take(n_in) {
        let c = r.u8()?;
        *t = Transform::from_code(c).ok_or(BlobError::UnknownTransform(c))?;
    }
    for m in net.mean.iter_mut().take(n_in) {
        *m = r.f32()?;
    }
    for s in net.inv_std.iter_mut().take(n_in) {
        *s = r.f32()?;
    }
    for v in net.lut.iter_mut() {
        *v = r.u8()? as i8;
    }
    r.layer(h1, n_in, &mut net.l1)?;
    r.layer(h2, h1, &mut net.l2)?;
    r.layer(n_out, h2, &mut net.l3)?;
    Ok(net)
}

struct Writer<'a> {
    b: &'a mut [u8],
    at: usize,
}

impl Writer<'_> {
    fn put(&mut self, s: &[u8]) {
        // Length checked by `emit` before writing.
        self.b[self.at..self.at + s.len()].copy_from_slice(s);
        self.at += s.len();
    }
    fn layer<const O: usize, const I: usize>(&mut self, l: &QLayer<O, I>) {
        for row in l.w.iter().take(l.n_out) {
            for &w in row.iter().take(l.n_in) {
                self.put(&[w as u8]);
            }
        }
        for b in l.bias.iter().take(l.n_out) {
            self.put(&b.to_le_bytes());
        }
        for m in l.mult.iter().take(l.n_out) {
            self.put(&m.to_le_bytes());
        }
        for &s in l.shift.iter().take(l.n_out) {
            self.put(&[s]);
        }
    }
}

/// Write a network as a blob into `buf`; returns the length written ([`blob_len`]).
///
/// # Errors
/// [`BlobError::BadShape`] for inconsistent layer sizes, [`BlobError::BufferTooShort`].
pub fn emit(net: &QuantNet, buf: &mut [u8]) -> Result<usize, BlobError> {
    let (n_in, h1, h2, n_out) = (net.n_in, net.l1.n_out, net.l2.n_out, net.l3.n_out);
    let shape_ok = net.l1.n_in == n_in
        && net.l2.n_in == h1
        && net.l3.n_in == h2
        && (1..=MAX_INPUTS).contains(&n_in)
        && (1..=HIDDEN1).contains(&h1)
        && (1..=HIDDEN2).contains(&h2)
        && (2..=MAX_OUTPUTS).contains(&n_out)
        && net.feature_mask.count_ones() as usize == n_in
        && net
            .class_reliability
            .iter()
            .take(n_out)
            .all(|c| (0.0..=1.0).contains(c));
    if !shape_ok {
        return Err(BlobError::BadShape);
    }
    let len = blob_len(n_in, h1, h2, n_out);
    if buf.len() < len {
        return Err(BlobError::BufferTooShort);
    }
    let mut w = Writer { b: buf, at: 0 };
    w.put(&MAGIC);
    w.put(&VERSION.to_le_bytes());
    w.put(&[net.profile.code(), 0]);
    for s in [n_in, h1, h2, n_out] {
        w.put(&(s as u16).to_le_bytes());
    }
    w.put(&net.feature_mask.to_le_bytes());
    w.put(&net.reliability.to_le_bytes());
    for c in net.class_reliability.iter().take(n_out) {
        w.put(&c.to_le_bytes());
    }
    for t in net.transform.iter().take(n_in) {
        w.put(&[t.code()]);
    }
    for m in net.mean.iter().take(n_in) {
        w.put(&m.to_le_bytes());
    }
    for s in net.inv_std.iter().take(n_in) {
        w.put(&s.to_le_bytes());
    }
    for &v in net.lut.iter() {
        w.put(&[v as u8]);
    }
    w.layer(&net.l1);
    w.layer(&net.l2);
    w.layer(&net.l3);
    let crc = crc32(&w.b[..w.at]);
    w.put(&crc.to_le_bytes());
    Ok(w.at)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> QuantNet {
        let mut n = QuantNet {
            profile: Profile::OffRoad,
            feature_mask: 0b11,
            reliability: 0.5,
            class_reliability: [0.0; MAX_OUTPUTS],
            n_in: 2,
            transform: [Transform::Identity; MAX_INPUTS],
            mean: [0.0; MAX_INPUTS],
            inv_std: [0.0; MAX_INPUTS],
            lut: [0; 256],
            l1: QLayer::ZERO,
            l2: QLayer::ZERO,
            l3: QLayer::ZERO,
        };
        n.transform[1] = Transform::Log1p;
        for (i, v) in n.lut.iter_mut().enumerate() {
            *v = (i / 2) as i8;
        }
        (
            n.l1.n_out, n.l1.n_in, n.l2.n_out, n.l2.n_in, n.l3.n_out, n.l3.n_in,
        ) = (3, 2, 2, 3, 2, 2);
        n.l1.w[0][0] = -5;
        n.l1.w[2][1] = 7;
        n.l1.bias[1] = -1000;
        for o in 0..3 {
            n.l1.mult[o] = 1 << 30;
            n.l1.shift[o] = 31;
        }
        n.inv_std[..2].copy_from_slice(&[1.0, 0.5]);
        n.l3.mult[1] = 12345;
        n.class_reliability[..2].copy_from_slice(&[0.25, 0.75]);
        n
    }

    #[test]
    fn crc_of_known_string() {
        // The standard check value of CRC-32/IEEE.
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn roundtrip_and_exact_length() {
        let n = tiny();
        let mut buf = [0xa5u8; MAX_BLOB_BYTES];
        let len = emit(&n, &mut buf).unwrap();
        assert_eq!(len, blob_len(2, 3, 2, 2));
        let back = parse(&buf[..len]).unwrap();
        assert_eq!(back, n);
        assert_eq!(parse(&buf[..len + 1]), Err(BlobError::TrailingBytes));
        assert_eq!(parse(&buf[..len - 1]), Err(BlobError::Truncated));
        assert_eq!(parse(&buf[..10]), Err(BlobError::Truncated));
        assert_eq!(
            emit(&n, &mut buf[..len - 1]),
            Err(BlobError::BufferTooShort)
        );
    }

    #[test]
    fn version_1_blobs_read_with_one_reliability_for_every_class() {
        // A version-1 blob: the version-2 bytes without the class reliabilities, CRC redone.
        let n = tiny();
        let mut buf = [0u8; MAX_BLOB_BYTES];
        let len = emit(&n, &mut buf).unwrap();
        let mut v1: heapless::Vec<u8, MAX_BLOB_BYTES> = heapless::Vec::new();
        v1.extend_from_slice(&buf[..24]).unwrap();
        v1.extend_from_slice(&buf[24 + 4 * 2..len - 4]).unwrap();
        v1[4] = 1;
        let crc = crc32(&v1);
        v1.extend_from_slice(&crc.to_le_bytes()).unwrap();
        assert_eq!(v1.len(), blob_len_v1(2, 3, 2, 2));
        let back = parse(&v1).unwrap();
        assert_eq!(back.class_reliability[..3], [0.5, 0.5, 0.0]);
        assert_eq!(
            QuantNet {
                class_reliability: n.class_reliability,
                ..back
            },
            n
        );
        // A version-2 blob with a class reliability outside [0, 1] is refused.
        let mut bad = n;
        bad.class_reliability[1] = 1.5;
        assert_eq!(emit(&bad, &mut buf), Err(BlobError::BadShape));
    }

    #[test]
    fn corrupt_blobs_are_refused() {
        let n = tiny();
        let mut buf = [0u8; MAX_BLOB_BYTES];
        let len = emit(&n, &mut buf).unwrap();
        let good = buf;
        let mut b = good;
        b[0] = b'X';
        assert_eq!(parse(&b[..len]), Err(BlobError::BadMagic));
        let mut b = good;
        b[4] = 3;
        assert_eq!(parse(&b[..len]), Err(BlobError::UnknownVersion(3)));
        let mut b = good;
        b[6] = 9;
        assert_eq!(parse(&b[..len]), Err(BlobError::UnknownProfile(9)));
        let mut b = good;
        b[8] = 0;
        assert_eq!(parse(&b[..len]), Err(BlobError::BadShape));
        let mut b = good;
        b[10] = 200; // h1 beyond capacity
        assert_eq!(parse(&b[..len]), Err(BlobError::BadShape));
        let mut b = good;
        b[40] ^= 1; // a weight
        assert_eq!(parse(&b[..len]), Err(BlobError::BadCrc));
        // Every single-byte corruption is refused or parses to a different network; none panics.
        for i in 0..len {
            let mut b = good;
            b[i] ^= 0x5a;
            assert!(parse(&b[..len]) != Ok(n), "byte {i}");
        }
    }
}
