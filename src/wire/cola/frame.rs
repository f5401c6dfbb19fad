//! CoLa-A and CoLa-B framing: the two [`Format`]s, a frame's payload, frame emission.

use super::{xor, Error, Framing, B_HEADER_LEN, B_MAGIC, ETX, MAX_FRAME_LEN, STX};
use crate::wire::framer::{Format, FrameError, Step};

/// Stream format of CoLa-A for [`crate::wire::framer::Framer`].
#[derive(Debug, Clone, Copy)]
pub struct ColaA;

/// Stream format of CoLa-B for [`crate::wire::framer::Framer`].
#[derive(Debug, Clone, Copy)]
pub struct ColaB;

/// A big-endian u32 from the first four bytes (0 when shorter).
pub(super) fn be32(b: &[u8]) -> u32 {
    match b.get(..4) {
        Some(&[a, b, c, d]) => u32::from_be_bytes([a, b, c, d]),
        _ => 0,
    }
}

pub(super) fn garbage_until_stx(buf: &[u8]) -> Step {
    let n = buf
        .iter()
        .skip(1)
        .position(|&b| b == STX)
        .map_or(buf.len(), |p| p + 1);
    Step::Skip {
        len: n,
        error: FrameError::Garbage,
    }
}

/// Index of the first byte outside 0x20–0x7E. Checks 32-byte blocks without early exit
/// first (the compiler vectorises that), then finds the byte inside the block.
pub(super) fn first_non_printable(b: &[u8]) -> Option<usize> {
    let printable = |x: u8| x.wrapping_sub(0x20) < 0x5F;
    let mut blocks = b.chunks_exact(32);
    let mut at = 0;
    for c in &mut blocks {
        if c.iter().fold(true, |all, &x| all & printable(x)) {
            at += 32;
            continue;
        }
        return c.iter().position(|&x| !printable(x)).map(|p| at + p);
    }
    blocks
        .remainder()
        .iter()
        .position(|&x| !printable(x))
        .map(|p| at + p)
}

impl Format for ColaA {
    const MAX_FRAME_LEN: usize = MAX_FRAME_LEN;

    fn step(buf: &[u8]) -> Step {
        Self::step_from(buf, 0)
    }

    fn step_from(buf: &[u8], scanned: usize) -> Step {
        match buf.first() {
            None => Step::NeedMore,
            Some(&STX) => {
                // Bytes before `scanned` were printable (checked by the previous call).
                let from = scanned.max(1);
                let rest = buf.get(from..).unwrap_or(&[]);
                match first_non_printable(rest) {
                    None => Step::NeedMore,
                    Some(p) => {
                        let i = from + p;
                        match rest.get(p) {
                            Some(&ETX) => Step::Frame { len: i + 1 },
                            Some(&STX) => Step::Skip {
                                len: i,
                                error: FrameError::Unterminated,
                            },
                            _ => Step::Skip {
                                len: i,
                                error: FrameError::BadByte,
                            },
                        }
                    }
                }
            }
            Some(_) => garbage_until_stx(buf),
        }
    }
}

impl Format for ColaB {
    const MAX_FRAME_LEN: usize = MAX_FRAME_LEN;

    fn step(buf: &[u8]) -> Step {
        if buf.first() != Some(&STX) {
            return garbage_until_stx(buf);
        }
        if buf.iter().take(4).any(|&b| b != STX) {
            return Step::Skip {
                len: 1,
                error: FrameError::Garbage,
            };
        }
        let Some(len) = buf.get(4..8) else {
            return Step::NeedMore;
        };
        let plen = be32(len) as usize;
        if plen == 0 || plen > MAX_FRAME_LEN - B_HEADER_LEN - 1 {
            return Step::Skip {
                len: 1,
                error: FrameError::BadLength,
            };
        }
        let total = B_HEADER_LEN + plen + 1;
        let Some(frame) = buf.get(..total) else {
            return Step::NeedMore;
        };
        let payload = frame.get(B_HEADER_LEN..total - 1).unwrap_or(&[]);
        if frame.last().copied() != Some(xor(payload)) {
            return Step::Skip {
                len: 1,
                error: FrameError::Checksum,
            };
        }
        Step::Frame { len: total }
    }
}

/// Check a whole frame and return its payload (without markers, length and checksum).
///
/// # Errors
/// [`Error::BadFrame`] for wrong markers or length, [`Error::Checksum`] for a CoLa-B XOR
/// mismatch.
pub fn frame_payload(framing: Framing, frame: &[u8]) -> Result<&[u8], Error> {
    match framing {
        Framing::A => {
            if frame.len() < 2 || frame.first() != Some(&STX) || frame.last() != Some(&ETX) {
                return Err(Error::BadFrame);
            }
            frame.get(1..frame.len() - 1).ok_or(Error::BadFrame)
        }
        Framing::B => {
            if frame.get(..4) != Some(&B_MAGIC[..]) {
                return Err(Error::BadFrame);
            }
            let len = frame.get(4..8).ok_or(Error::BadFrame)?;
            let plen = be32(len) as usize;
            if frame.len() != B_HEADER_LEN + plen + 1 {
                return Err(Error::BadFrame);
            }
            let payload = frame
                .get(B_HEADER_LEN..B_HEADER_LEN + plen)
                .ok_or(Error::BadFrame)?;
            if frame.last().copied() != Some(xor(payload)) {
                return Err(Error::Checksum);
            }
            Ok(payload)
        }
    }
}

/// Frame bytes for a payload.
pub fn frame_len(framing: Framing, payload_len: usize) -> usize {
    match framing {
        Framing::A => payload_len + 2,
        Framing::B => B_HEADER_LEN + payload_len + 1,
    }
}

/// Wrap `payload` in a frame of `framing` into `out`, returning the frame length.
///
/// # Errors
/// [`Error::BufferTooSmall`]; [`Error::BadFrame`] when the payload is empty or the frame would
/// exceed [`MAX_FRAME_LEN`], or a CoLa-A payload holds a byte outside 0x20–0x7E.
pub fn emit_frame(framing: Framing, payload: &[u8], out: &mut [u8]) -> Result<usize, Error> {
    let n = frame_len(framing, payload.len());
    if payload.is_empty() || n > MAX_FRAME_LEN {
        return Err(Error::BadFrame);
    }
    let buf = out.get_mut(..n).ok_or(Error::BufferTooSmall)?;
    match framing {
        Framing::A => {
            if payload.iter().any(|b| !(0x20..=0x7E).contains(b)) {
                return Err(Error::BadFrame);
            }
            let (first, rest) = buf.split_first_mut().ok_or(Error::BufferTooSmall)?;
            let (last, mid) = rest.split_last_mut().ok_or(Error::BufferTooSmall)?;
            *first = STX;
            *last = ETX;
            copy_exact(mid, payload)?;
        }
        Framing::B => {
            let (head, rest) = buf
                .split_at_mut_checked(B_HEADER_LEN)
                .ok_or(Error::BufferTooSmall)?;
            let (magic, len) = head.split_at_mut(4);
            magic.copy_from_slice(&B_MAGIC);
            len.copy_from_slice(&(payload.len() as u32).to_be_bytes());
            let (sum, mid) = rest.split_last_mut().ok_or(Error::BufferTooSmall)?;
            copy_exact(mid, payload)?;
            *sum = xor(payload);
        }
    }
    Ok(n)
}

/// `dst.copy_from_slice(src)` that reports a length mismatch instead of panicking.
pub(super) fn copy_exact(dst: &mut [u8], src: &[u8]) -> Result<(), Error> {
    if dst.len() != src.len() {
        return Err(Error::BufferTooSmall);
    }
    dst.copy_from_slice(src);
    Ok(())
}
