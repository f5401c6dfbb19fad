//! A byte-stream framer on caller-provided storage, shared by the SICK formats.
//!
//! A [`Format`] looks at the bytes at the front of the stream and answers with one [`Step`]:
//! a complete checked frame, a lone ACK/NAK byte, bytes to drop (garbage or a malformed
//! frame, with the reason), or "need more bytes". [`Framer`] keeps the unread bytes in a
//! slice the caller provides, applies the steps and counts everything it drops in
//! [`FramerStats`], so nothing is lost silently.
//!
//! Promise: no input makes [`Framer::next_event`] panic or loop forever: each step consumes at
//! least one byte or asks for more, and a frame that cannot fit the storage is dropped as
//! [`FrameError::Overflow`]. Splitting a stream at any byte boundary yields the same frames.
#![deny(unsafe_code)]

/// Why bytes were dropped from the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameError {
    /// Bytes before a start-of-frame marker.
    Garbage,
    /// The length field is out of bounds.
    BadLength,
    /// The checksum (CRC or XOR) does not match.
    Checksum,
    /// A new start marker came before the end marker (CoLa-A).
    Unterminated,
    /// A byte that cannot occur inside this frame type (CoLa-A non-printable).
    BadByte,
    /// The frame does not fit the framer's storage.
    Overflow,
}

impl core::fmt::Display for FrameError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FrameError::Garbage => f.write_str("bytes before a start-of-frame marker"),
            FrameError::BadLength => f.write_str("frame length field out of bounds"),
            FrameError::Checksum => f.write_str("frame checksum (CRC or XOR) does not match"),
            FrameError::Unterminated => f.write_str("a new start marker came before the end marker"),
            FrameError::BadByte => f.write_str("a byte that cannot occur inside this frame type"),
            FrameError::Overflow => f.write_str("frame does not fit the framer's storage (memory.toml [telegram] max_telegram_bytes)"),
        }
    }
}

impl core::error::Error for FrameError {}

/// One decision of a [`Format`] about the front of the buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    /// A complete, checked frame of `len` bytes starts at offset 0.
    Frame {
        /// Frame length including markers and checksum.
        len: usize,
    },
    /// A lone acknowledge byte (LMS2xx 0x06) at offset 0.
    Ack,
    /// A lone not-acknowledge byte (LMS2xx 0x15) at offset 0.
    Nak,
    /// Drop `len` (≥ 1) bytes for `error`, then look again.
    Skip {
        /// Bytes to drop.
        len: usize,
        /// Why.
        error: FrameError,
    },
    /// The front looks like the start of a frame; more bytes are needed.
    NeedMore,
}

/// A frame format: how to cut frames from the front of a byte buffer.
pub trait Format {
    /// Longest frame this format allows (bytes, markers and checksum included).
    const MAX_FRAME_LEN: usize;
    /// Decide about the front of `buf` (non-empty). Must return `Skip` with `len >= 1` or
    /// `Frame` with `1 <= len <= buf.len()` or `Ack`/`Nak`, or `NeedMore`.
    fn step(buf: &[u8]) -> Step;

    /// [`Format::step`] with a hint: the previous call on a buffer with this same front
    /// returned [`Step::NeedMore`] after looking at its first `scanned` bytes, which have not
    /// changed since. A format that searches for an end marker resumes there instead of
    /// rescanning (linear time for frames arriving in many pieces). Default: ignore the hint.
    fn step_from(buf: &[u8], scanned: usize) -> Step {
        let _ = scanned;
        Self::step(buf)
    }
}

/// What the framer found.
#[derive(Debug, PartialEq, Eq)]
pub enum Event<'a> {
    /// A complete frame (markers and checksum included), valid until the next call.
    Frame(&'a [u8]),
    /// A lone ACK byte.
    Ack,
    /// A lone NAK byte.
    Nak,
    /// Bytes were dropped for this reason (also counted in [`FramerStats`]).
    Dropped(FrameError),
}

/// Counters of a [`Framer`] since it was made or [`Framer::reset`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FramerStats {
    /// Frames returned.
    pub frames: u64,
    /// ACK bytes returned.
    pub acks: u64,
    /// NAK bytes returned.
    pub naks: u64,
    /// Bytes dropped (all reasons).
    pub dropped_bytes: u64,
    /// Drop events with reason [`FrameError::Garbage`].
    pub garbage: u64,
    /// Drop events with reason [`FrameError::BadLength`].
    pub bad_length: u64,
    /// Drop events with reason [`FrameError::Checksum`].
    pub checksum: u64,
    /// Drop events with reason [`FrameError::Unterminated`] or [`FrameError::BadByte`].
    pub malformed: u64,
    /// Drop events with reason [`FrameError::Overflow`].
    pub overflow: u64,
    /// Bytes refused by [`Framer::push`] because the storage was full.
    pub refused_bytes: u64,
    /// Runs of consecutive error drops between two good events (frame, ACK, NAK): one bad
    /// frame and the resynchronisation attempts inside it count once.
    pub error_runs: u64,
    /// Resynchronisations: runs of dropped bytes of any reason (leading garbage included)
    /// between two good events. A corrupted frame whose body holds start markers is dropped
    /// as a checksum error and then as garbage at each marker inside it; all of that is one
    /// loss of alignment, found again at the next good frame, and counts once. A one-byte
    /// ACK / NAK does not end it: sliding through a corrupt LMS2xx telegram meets 0x06 and
    /// 0x15 bytes that read as ACK / NAK (they are counted as such) but realign nothing.
    pub resyncs: u64,
}

impl FramerStats {
    /// Every drop event except leading garbage.
    pub fn errors(&self) -> u64 {
        self.bad_length + self.checksum + self.malformed + self.overflow
    }
}

/// Cuts frames of format `F` out of a byte stream, on storage the caller provides.
pub struct Framer<'s, F: Format> {
    buf: &'s mut [u8],
    start: usize,
    end: usize,
    stats: FramerStats,
    in_error_run: bool,
    in_drop_run: bool,
    /// Bytes at the front examined by the last `NeedMore` (0 after any consumption).
    scanned: usize,
    _format: core::marker::PhantomData<F>,
}

impl<'s, F: Format> Framer<'s, F> {
    /// An empty framer on `storage` (give it at least `F::MAX_FRAME_LEN` bytes, or longer
    /// frames are dropped as [`FrameError::Overflow`]).
    pub fn new(storage: &'s mut [u8]) -> Self {
        Self {
            buf: storage,
            start: 0,
            end: 0,
            stats: FramerStats::default(),
            in_error_run: false,
            in_drop_run: false,
            scanned: 0,
            _format: core::marker::PhantomData,
        }
    }

    /// Drop every buffered byte and zero the counters (e.g. after a reconnect).
    pub fn reset(&mut self) {
        self.start = 0;
        self.end = 0;
        self.scanned = 0;
        self.stats = FramerStats::default();
        self.in_error_run = false;
        self.in_drop_run = false;
    }

    /// Drop every buffered byte, keep the counters (a new stream starts aligned: its first
    /// drop is a new resynchronisation).
    pub fn discard_buffered(&mut self) {
        self.start = 0;
        self.end = 0;
        self.scanned = 0;
        self.in_drop_run = false;
    }

    /// Counters so far.
    pub fn stats(&self) -> FramerStats {
        self.stats
    }

    /// Bytes buffered and not yet framed.
    pub fn buffered(&self) -> usize {
        self.end - self.start
    }

    /// Move the unread bytes to the front when fewer than `want` bytes are free at the end
    /// (so a frame arriving in many pieces is moved about once, not once per piece).
    fn compact(&mut self, want: usize) {
        if self.start > 0 && self.buf.len() - self.end < want {
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.start = 0;
        }
    }

    /// Free space to read into directly (e.g. `port.read(framer.spare_mut())`), followed by
    /// [`Framer::commit`]. Empty when the storage is full of an unfinished frame.
    pub fn spare_mut(&mut self) -> &mut [u8] {
        self.compact(self.buf.len() / 2);
        self.buf.get_mut(self.end..).unwrap_or(&mut [])
    }

    /// Declare that `n` bytes were written into [`Framer::spare_mut`] (clamped to its size).
    pub fn commit(&mut self, n: usize) {
        self.end = (self.end + n).min(self.buf.len());
    }

    /// Copy bytes in; returns how many were taken. Bytes that do not fit are counted in
    /// [`FramerStats::refused_bytes`]; call [`Framer::next_event`] until `None` and push the rest.
    pub fn push(&mut self, bytes: &[u8]) -> usize {
        self.compact(bytes.len());
        let spare = self.buf.get_mut(self.end..).unwrap_or(&mut []);
        let n = spare.len().min(bytes.len());
        if let (Some(dst), Some(src)) = (spare.get_mut(..n), bytes.get(..n)) {
            dst.copy_from_slice(src);
        }
        self.commit(n);
        self.stats.refused_bytes += (bytes.len() - n) as u64;
        n
    }

    fn drop_bytes(&mut self, len: usize, error: FrameError) {
        let len = len.clamp(1, self.end - self.start);
        self.start += len;
        self.stats.dropped_bytes += len as u64;
        if error != FrameError::Garbage && !self.in_error_run {
            self.in_error_run = true;
            self.stats.error_runs += 1;
        }
        if !self.in_drop_run {
            self.in_drop_run = true;
            self.stats.resyncs += 1;
        }
        match error {
            FrameError::Garbage => self.stats.garbage += 1,
            FrameError::BadLength => self.stats.bad_length += 1,
            FrameError::Checksum => self.stats.checksum += 1,
            FrameError::Unterminated | FrameError::BadByte => self.stats.malformed += 1,
            FrameError::Overflow => self.stats.overflow += 1,
        }
    }

    /// The next event, or `None` when more bytes are needed.
    pub fn next_event(&mut self) -> Option<Event<'_>> {
        let avail = self.end - self.start;
        if avail == 0 {
            self.start = 0;
            self.end = 0;
            return None;
        }
        let front = self.buf.get(self.start..self.end)?;
        let scanned = self.scanned;
        self.scanned = 0;
        match F::step_from(front, scanned) {
            Step::Frame { len } if len >= 1 && len <= avail => {
                let s = self.start;
                self.start += len;
                self.stats.frames += 1;
                self.in_error_run = false;
                self.in_drop_run = false;
                self.buf.get(s..s + len).map(Event::Frame)
            }
            Step::Frame { .. } => {
                // A format bug must not hang the reader: drop one byte.
                self.drop_bytes(1, FrameError::BadLength);
                Some(Event::Dropped(FrameError::BadLength))
            }
            Step::Ack => {
                self.start += 1;
                self.stats.acks += 1;
                self.in_error_run = false;
                Some(Event::Ack)
            }
            Step::Nak => {
                self.start += 1;
                self.stats.naks += 1;
                self.in_error_run = false;
                Some(Event::Nak)
            }
            Step::Skip { len, error } => {
                self.drop_bytes(len, error);
                Some(Event::Dropped(error))
            }
            Step::NeedMore => {
                if avail >= self.buf.len() || avail >= F::MAX_FRAME_LEN {
                    self.drop_bytes(1, FrameError::Overflow);
                    return Some(Event::Dropped(FrameError::Overflow));
                }
                self.scanned = avail;
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Test format: `<` len payload... where len is one byte; no checksum; `!` is an ACK.
    struct Toy;
    impl Format for Toy {
        const MAX_FRAME_LEN: usize = 8;
        fn step(buf: &[u8]) -> Step {
            match buf.first() {
                Some(b'!') => Step::Ack,
                Some(b'?') => Step::Nak,
                Some(b'<') => match buf.get(1) {
                    None => Step::NeedMore,
                    Some(&n) if n as usize + 2 > Self::MAX_FRAME_LEN => Step::Skip {
                        len: 1,
                        error: FrameError::BadLength,
                    },
                    Some(&n) if buf.len() >= n as usize + 2 => Step::Frame {
                        len: n as usize + 2,
                    },
                    Some(_) => Step::NeedMore,
                },
                _ => {
                    let n = buf
                        .iter()
                        .position(|&b| b == b'<' || b == b'!')
                        .unwrap_or(buf.len());
                    Step::Skip {
                        len: n.max(1),
                        error: FrameError::Garbage,
                    }
                }
            }
        }
    }

    fn collect(fr: &mut Framer<'_, Toy>, out: &mut [[u8; 8]; 8], n: &mut usize) {
        while let Some(ev) = fr.next_event() {
            if let Event::Frame(f) = ev {
                out[*n][..f.len()].copy_from_slice(f);
                *n += 1;
            }
        }
    }

    #[test]
    fn frames_garbage_and_acks() {
        let mut st = [0u8; 16];
        let mut fr = Framer::<Toy>::new(&mut st);
        assert_eq!(fr.push(b"xx<\x02ab!?"), 8);
        assert_eq!(fr.next_event(), Some(Event::Dropped(FrameError::Garbage)));
        assert_eq!(fr.next_event(), Some(Event::Frame(b"<\x02ab")));
        assert_eq!(fr.next_event(), Some(Event::Ack));
        assert_eq!(fr.next_event(), Some(Event::Nak));
        assert_eq!(fr.next_event(), None);
        let s = fr.stats();
        assert_eq!(
            (s.frames, s.acks, s.naks, s.garbage, s.dropped_bytes),
            (1, 1, 1, 1, 2)
        );
    }

    #[test]
    fn split_at_every_boundary_gives_same_frames() {
        let stream = b"<\x01a..<\x03bcd<\x09<\x00!";
        for cut in 0..=stream.len() {
            let mut st = [0u8; 32];
            let mut fr = Framer::<Toy>::new(&mut st);
            let mut out = [[0u8; 8]; 8];
            let mut n = 0;
            fr.push(&stream[..cut]);
            collect(&mut fr, &mut out, &mut n);
            fr.push(&stream[cut..]);
            collect(&mut fr, &mut out, &mut n);
            assert_eq!(n, 3, "cut {cut}");
            assert_eq!(&out[0][..3], b"<\x01a");
            assert_eq!(&out[1][..5], b"<\x03bcd");
            assert_eq!(&out[2][..2], b"<\x00");
            assert_eq!(fr.stats().bad_length, 1);
            assert_eq!(fr.stats().error_runs, 1);
        }
    }

    #[test]
    fn a_bad_frame_with_markers_inside_is_one_resync() {
        // A frame with a bad length whose bytes hold more start markers (many drop events,
        // one resynchronisation), a good frame, garbage (a second), a good frame.
        let mut st = [0u8; 64];
        let mut fr = Framer::<Toy>::new(&mut st);
        fr.push(b"<\x09x<y<z<<\x01a..<\x00");
        let mut frames = 0;
        let mut drops = 0;
        while let Some(ev) = fr.next_event() {
            match ev {
                Event::Frame(_) => frames += 1,
                Event::Dropped(_) => drops += 1,
                _ => {}
            }
        }
        assert_eq!(frames, 2);
        assert!(drops >= 6, "{drops} drop events");
        let s = fr.stats();
        assert_eq!((s.resyncs, s.error_runs), (2, 1), "{s:?}");
        fr.reset();
        assert_eq!(fr.stats().resyncs, 0);
    }

    #[test]
    fn full_storage_overflows_instead_of_hanging() {
        let mut st = [0u8; 4];
        let mut fr = Framer::<Toy>::new(&mut st);
        assert_eq!(fr.push(b"<\x05abcdef"), 4);
        assert_eq!(fr.stats().refused_bytes, 4);
        assert_eq!(fr.next_event(), Some(Event::Dropped(FrameError::Overflow)));
        assert!(fr.stats().overflow == 1 && fr.stats().errors() == 1);
        // Draining continues; nothing panics.
        while fr.next_event().is_some() {}
        assert!(fr.buffered() < 4);
    }

    #[test]
    fn spare_and_commit_read_in_place() {
        let mut st = [0u8; 8];
        let mut fr = Framer::<Toy>::new(&mut st);
        let spare = fr.spare_mut();
        spare[..3].copy_from_slice(b"<\x01z");
        fr.commit(3);
        assert_eq!(fr.next_event(), Some(Event::Frame(b"<\x01z")));
        fr.commit(100);
        assert!(fr.buffered() <= 8);
        fr.reset();
        assert_eq!(fr.buffered(), 0);
        assert_eq!(fr.stats(), FramerStats::default());
    }
}
