//! Camera frames: the [`FrameSource`] trait, preallocated [`Frame`] slots, the versioned frame
//! file format, a file-backed source that replays it, and the capture thread.
//!
//! Every frame slot holds the largest frame the budget allows (`memory.toml [camera]`
//! `max_width` × `max_height` × 2 bytes of YUYV); the pool has `pool_depth` slots in all. A
//! source fills a slot in place, so nothing is allocated per frame.
//!
//! # Frame file format, version 1 (all integers little-endian)
//!
//! ```text
//! header, 32 bytes
//! offset size field
//! 0      4    magic "UGVF"
//! 4      2    version = 1 (readers reject any other)
//! 6      2    header length in bytes (32 for version 1; readers skip extra bytes)
//! 8      4    pixel format FourCC ("YUYV")
//! 12     2    width in pixels
//! 14     2    height in pixels
//! 16     4    bytes per frame (width × height × 2 for YUYV)
//! 20     4    nominal frame interval in µs (0 = unknown)
//! 24     8    reserved, 0
//!
//! then per frame, 16 bytes + payload
//! 0      8    capture time, i64 µs on the recorder's monotonic clock
//! 8      4    sequence number, u32 (as the camera counted)
//! 12     4    payload length, u32 (= bytes per frame)
//! 16     n    payload (YUYV: Y0 U Y1 V per pixel pair, rows top to bottom)
//! ```

use crate::sync::worker::Worker;
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::Path;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

use crate::config::budget;
use crate::io::health::{monotonic_now, DriverHealth, LinkState};
use crate::sync::queue::{QueueError, SlotChannel};
use crate::time::Instant;

/// Bytes of pixel storage in one frame slot (the budget's largest YUYV frame).
pub const FRAME_SLOT_BYTES: usize = budget::CAMERA_MAX_WIDTH * budget::CAMERA_MAX_HEIGHT * 2;
/// Bytes of the whole frame pool (`pool_depth` slots; memory.toml region `camera`).
pub const FRAME_POOL_BYTES: usize =
    budget::CAMERA_POOL_DEPTH * (FRAME_SLOT_BYTES + core::mem::size_of::<Frame>());
// The frame pool must fit its memory.toml region (checked at build time).
const _: () = assert!(FRAME_POOL_BYTES <= budget::CAMERA_BUDGET_BYTES);

/// Magic bytes at the start of a frame file.
pub const FILE_MAGIC: [u8; 4] = *b"UGVF";
/// The frame file version this code writes and reads.
pub const FILE_VERSION: u16 = 1;
/// Header bytes of a version-1 frame file.
pub const FILE_HEADER_LEN: usize = 32;
/// Bytes before each frame's payload.
pub const FRAME_RECORD_HEADER_LEN: usize = 16;

/// Pixel formats the pipeline accepts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelFormat {
    /// YUYV 4:2:2, 2 bytes per pixel.
    Yuyv,
}

impl PixelFormat {
    /// The V4L2 FourCC code.
    pub const fn fourcc(self) -> [u8; 4] {
        match self {
            PixelFormat::Yuyv => *b"YUYV",
        }
    }

    /// The format of a FourCC code, `None` if unsupported.
    pub fn from_fourcc(code: [u8; 4]) -> Option<Self> {
        (code == *b"YUYV").then_some(PixelFormat::Yuyv)
    }

    /// Bytes per pixel.
    pub const fn bytes_per_pixel(self) -> usize {
        2
    }
}

/// Size and format of the frames a source delivers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameGeometry {
    /// Width in pixels.
    pub width: u16,
    /// Height in pixels.
    pub height: u16,
    /// Pixel format.
    pub format: PixelFormat,
}

impl FrameGeometry {
    /// Bytes of one frame.
    pub const fn frame_bytes(&self) -> usize {
        self.width as usize * self.height as usize * self.format.bytes_per_pixel()
    }

    /// Checks the geometry fits a frame slot.
    ///
    /// # Errors
    /// [`CameraError::TooLarge`] when width, height or bytes exceed the budget, or a side is 0.
    pub fn check_budget(&self) -> Result<(), CameraError> {
        if self.width == 0
            || self.height == 0
            || usize::from(self.width) > budget::CAMERA_MAX_WIDTH
            || usize::from(self.height) > budget::CAMERA_MAX_HEIGHT
            || self.frame_bytes() > FRAME_SLOT_BYTES
        {
            return Err(CameraError::TooLarge);
        }
        Ok(())
    }
}

/// Why a camera operation failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CameraError {
    /// The device (e.g. `/dev/video0`) or file does not exist.
    NoDevice,
    /// The device exists but cannot be opened or queried (permissions, not a capture device).
    Open,
    /// The device refused the requested format, size or rate.
    FormatRefused,
    /// The frame size exceeds `memory.toml [camera]` (or a side is zero).
    TooLarge,
    /// No frame arrived within the time-out.
    Timeout,
    /// A read, write or streaming ioctl failed.
    Io,
    /// The file does not start with the frame-file magic.
    BadMagic,
    /// The file's version is not one this reader knows.
    UnsupportedVersion,
    /// The header is inconsistent (length, pixel format, frame size).
    BadHeader,
    /// A frame record is cut short or its length does not match the header.
    Truncated,
}

impl core::fmt::Display for CameraError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            CameraError::NoDevice => "camera device or frame file not found",
            CameraError::Open => "camera device cannot be opened or queried",
            CameraError::FormatRefused => "camera refused the requested format, size or rate",
            CameraError::TooLarge => "frame size exceeds memory.toml [camera]",
            CameraError::Timeout => "no camera frame within the time-out",
            CameraError::Io => "camera I/O error",
            CameraError::BadMagic => "not a frame file (bad magic)",
            CameraError::UnsupportedVersion => "frame file version not supported",
            CameraError::BadHeader => "frame file header is inconsistent",
            CameraError::Truncated => "frame record truncated or of the wrong length",
        })
    }
}

impl core::error::Error for CameraError {}

/// One frame slot: metadata plus pixel storage of [`FRAME_SLOT_BYTES`].
#[derive(Clone)]
pub struct Frame {
    /// Geometry of the frame held (valid after a successful fill).
    pub geometry: FrameGeometry,
    /// Sequence number from the source.
    pub sequence: u64,
    /// Capture time: the device's timestamp (V4L2) or the recorded one (file).
    pub captured_at: Instant,
    /// Host monotonic time when the frame was handed over.
    pub received_at: Instant,
    len: usize,
    data: Box<[u8]>,
}

impl core::fmt::Debug for Frame {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Frame")
            .field("geometry", &self.geometry)
            .field("sequence", &self.sequence)
            .field("captured_at", &self.captured_at)
            .field("len", &self.len)
            .finish_non_exhaustive()
    }
}

impl Frame {
    /// A slot with [`FRAME_SLOT_BYTES`] of zeroed storage (allocates; call at start-up).
    pub fn new() -> Self {
        Self {
            geometry: FrameGeometry {
                width: 0,
                height: 0,
                format: PixelFormat::Yuyv,
            },
            sequence: 0,
            captured_at: Instant::default(),
            received_at: Instant::default(),
            len: 0,
            data: vec![0u8; FRAME_SLOT_BYTES].into_boxed_slice(),
        }
    }

    /// The pixel bytes of the frame held.
    pub fn pixels(&self) -> &[u8] {
        self.data.get(..self.len).unwrap_or(&[])
    }

    /// Storage for a source to fill `len` bytes into; sets the held length.
    ///
    /// # Errors
    /// [`CameraError::TooLarge`] when `len` exceeds the slot.
    pub fn pixels_mut(&mut self, len: usize) -> Result<&mut [u8], CameraError> {
        let d = self.data.get_mut(..len).ok_or(CameraError::TooLarge)?;
        self.len = len;
        Ok(d)
    }

    /// The luma (Y) of pixel (x, y) of a YUYV frame, `None` outside the frame.
    pub fn luma(&self, x: u16, y: u16) -> Option<u8> {
        if x >= self.geometry.width || y >= self.geometry.height {
            return None;
        }
        let i = (usize::from(y) * usize::from(self.geometry.width) + usize::from(x)) * 2;
        self.pixels().get(i).copied()
    }
}

impl Default for Frame {
    fn default() -> Self {
        Self::new()
    }
}

/// What a source produced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameStatus {
    /// The slot now holds a frame.
    Frame,
    /// No more frames (end of a file; a live camera never says this).
    EndOfStream,
}

/// Anything that produces camera frames: a V4L2 device or a frame file.
pub trait FrameSource {
    /// Size and format of the frames.
    fn geometry(&self) -> FrameGeometry;

    /// Fills `frame` with the next frame, waiting for it if needed.
    ///
    /// # Errors
    /// [`CameraError::Timeout`] when a live device delivers nothing in time; [`CameraError::Io`]
    /// on a device or read error; [`CameraError::Truncated`] for a damaged file record.
    fn next_frame(&mut self, frame: &mut Frame) -> Result<FrameStatus, CameraError>;
}

/// The channel frames travel in: `pool_depth` slots in all (`pool_depth - 2` queued).
pub type FrameChannel = SlotChannel<Frame>;

/// A frame channel with `memory.toml [camera] pool_depth` slots, all allocated now.
///
/// # Errors
/// [`QueueError::ZeroCapacity`] when the budget's pool depth is below 3.
pub fn frame_channel() -> Result<FrameChannel, QueueError> {
    let depth = budget::CAMERA_POOL_DEPTH
        .checked_sub(2)
        .ok_or(QueueError::ZeroCapacity)?;
    FrameChannel::new(depth, || Box::new(Frame::new()))
}

/// Header of a frame file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FileHeader {
    /// Frame size and format.
    pub geometry: FrameGeometry,
    /// Nominal frame interval in µs (0 = unknown).
    pub interval_us: u32,
}

impl FileHeader {
    /// The 32 header bytes.
    pub fn to_bytes(&self) -> [u8; FILE_HEADER_LEN] {
        let mut b = [0u8; FILE_HEADER_LEN];
        b[0..4].copy_from_slice(&FILE_MAGIC);
        b[4..6].copy_from_slice(&FILE_VERSION.to_le_bytes());
        b[6..8].copy_from_slice(&(FILE_HEADER_LEN as u16).to_le_bytes());
        b[8..12].copy_from_slice(&self.geometry.format.fourcc());
        b[12..14].copy_from_slice(&self.geometry.width.to_le_bytes());
        b[14..16].copy_from_slice(&self.geometry.height.to_le_bytes());
        b[16..20].copy_from_slice(&(self.geometry.frame_bytes() as u32).to_le_bytes());
        b[20..24].copy_from_slice(&self.interval_us.to_le_bytes());
        b
    }

    /// Parses the first [`FILE_HEADER_LEN`] bytes; returns the header and its declared length.
    ///
    /// # Errors
    /// [`CameraError::BadMagic`], [`CameraError::UnsupportedVersion`],
    /// [`CameraError::BadHeader`], [`CameraError::TooLarge`].
    pub fn parse(b: &[u8; FILE_HEADER_LEN]) -> Result<(Self, usize), CameraError> {
        let u16_at = |i: usize| u16::from_le_bytes([b[i], b[i + 1]]);
        let u32_at = |i: usize| u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
        if b[0..4] != FILE_MAGIC {
            return Err(CameraError::BadMagic);
        }
        if u16_at(4) != FILE_VERSION {
            return Err(CameraError::UnsupportedVersion);
        }
        let header_len = usize::from(u16_at(6));
        if header_len < FILE_HEADER_LEN {
            return Err(CameraError::BadHeader);
        }
        let format =
            PixelFormat::from_fourcc([b[8], b[9], b[10], b[11]]).ok_or(CameraError::BadHeader)?;
        let geometry = FrameGeometry {
            width: u16_at(12),
            height: u16_at(14),
            format,
        };
        geometry.check_budget()?;
        if u32_at(16) as usize != geometry.frame_bytes() {
            return Err(CameraError::BadHeader);
        }
        Ok((
            Self {
                geometry,
                interval_us: u32_at(20),
            },
            header_len,
        ))
    }
}

/// Writes a frame file (a recorder; allocation is fine here).
#[derive(Debug)]
pub struct FrameFileWriter {
    out: BufWriter<File>,
    header: FileHeader,
}

impl FrameFileWriter {
    /// Creates `path` and writes the header.
    ///
    /// # Errors
    /// [`CameraError::TooLarge`] for a geometry beyond the budget; [`CameraError::Io`].
    pub fn create(path: &Path, header: FileHeader) -> Result<Self, CameraError> {
        header.geometry.check_budget()?;
        let f = File::create(path).map_err(|_| CameraError::Io)?;
        let mut out = BufWriter::new(f);
        out.write_all(&header.to_bytes())
            .map_err(|_| CameraError::Io)?;
        Ok(Self { out, header })
    }

    /// Appends one frame.
    ///
    /// # Errors
    /// [`CameraError::Truncated`] when `pixels` is not exactly one frame; [`CameraError::Io`].
    pub fn write_frame(
        &mut self,
        captured_at: Instant,
        sequence: u32,
        pixels: &[u8],
    ) -> Result<(), CameraError> {
        if pixels.len() != self.header.geometry.frame_bytes() {
            return Err(CameraError::Truncated);
        }
        let mut h = [0u8; FRAME_RECORD_HEADER_LEN];
        h[0..8].copy_from_slice(&captured_at.micros.to_le_bytes());
        h[8..12].copy_from_slice(&sequence.to_le_bytes());
        h[12..16].copy_from_slice(&(pixels.len() as u32).to_le_bytes());
        self.out.write_all(&h).map_err(|_| CameraError::Io)?;
        self.out.write_all(pixels).map_err(|_| CameraError::Io)
    }

    /// Flushes and closes the file.
    ///
    /// # Errors
    /// [`CameraError::Io`].
    pub fn finish(mut self) -> Result<(), CameraError> {
        self.out.flush().map_err(|_| CameraError::Io)
    }
}

/// How a file source paces its frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pacing {
    /// Deliver frames as fast as they are asked for (simulated clock).
    AsFastAsPossible,
    /// Wait so frames come at the recorded intervals (real time).
    RealTime,
}

/// Replays a frame file through the [`FrameSource`] interface.
#[derive(Debug)]
pub struct FileFrameSource {
    input: BufReader<File>,
    header: FileHeader,
    data_start: u64,
    looping: bool,
    pacing: Pacing,
    first_recorded: Option<i64>,
    started: std::time::Instant,
    /// Frames delivered so far.
    pub frames: u64,
}

impl FileFrameSource {
    /// Opens `path` and checks its header.
    ///
    /// # Errors
    /// [`CameraError::NoDevice`] when the file does not exist; the header errors of
    /// [`FileHeader::parse`]; [`CameraError::Io`].
    pub fn open(path: &Path, pacing: Pacing, looping: bool) -> Result<Self, CameraError> {
        let f = File::open(path).map_err(|e| {
            if e.kind() == std::io::ErrorKind::NotFound {
                CameraError::NoDevice
            } else {
                CameraError::Io
            }
        })?;
        let mut input = BufReader::new(f);
        let mut h = [0u8; FILE_HEADER_LEN];
        input
            .read_exact(&mut h)
            .map_err(|_| CameraError::BadMagic)?;
        let (header, header_len) = FileHeader::parse(&h)?;
        input
            .seek(SeekFrom::Start(header_len as u64))
            .map_err(|_| CameraError::Io)?;
        Ok(Self {
            input,
            header,
            data_start: header_len as u64,
            looping,
            pacing,
            first_recorded: None,
            started: std::time::Instant::now(),
            frames: 0,
        })
    }

    /// The file's header.
    pub fn header(&self) -> FileHeader {
        self.header
    }

    fn read_record(&mut self, frame: &mut Frame) -> Result<FrameStatus, CameraError> {
        let mut h = [0u8; FRAME_RECORD_HEADER_LEN];
        match read_full(&mut self.input, &mut h) {
            Ok(0) => return Ok(FrameStatus::EndOfStream),
            Ok(n) if n < h.len() => return Err(CameraError::Truncated),
            Ok(_) => {}
            Err(_) => return Err(CameraError::Io),
        }
        let t = i64::from_le_bytes([h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7]]);
        let seq = u32::from_le_bytes([h[8], h[9], h[10], h[11]]);
        let len = u32::from_le_bytes([h[12], h[13], h[14], h[15]]) as usize;
        if len != self.header.geometry.frame_bytes() {
            return Err(CameraError::Truncated);
        }
        let dst = frame.pixels_mut(len)?;
        match read_full(&mut self.input, dst) {
            Ok(n) if n == len => {}
            Ok(_) => return Err(CameraError::Truncated),
            Err(_) => return Err(CameraError::Io),
        }
        frame.geometry = self.header.geometry;
        frame.sequence = u64::from(seq);
        frame.captured_at = Instant::from_micros(t);
        Ok(FrameStatus::Frame)
    }
}

fn read_full(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

impl FrameSource for FileFrameSource {
    fn geometry(&self) -> FrameGeometry {
        self.header.geometry
    }

    fn next_frame(&mut self, frame: &mut Frame) -> Result<FrameStatus, CameraError> {
        let mut status = self.read_record(frame)?;
        if status == FrameStatus::EndOfStream && self.looping && self.frames > 0 {
            self.input
                .seek(SeekFrom::Start(self.data_start))
                .map_err(|_| CameraError::Io)?;
            self.first_recorded = None;
            status = self.read_record(frame)?;
        }
        if status == FrameStatus::Frame {
            self.frames += 1;
            if self.pacing == Pacing::RealTime {
                let t = frame.captured_at.micros;
                let first = *self.first_recorded.get_or_insert_with(|| {
                    self.started = std::time::Instant::now();
                    t
                });
                let due = Duration::from_micros(u64::try_from(t - first).unwrap_or(0));
                if let Some(wait) = due.checked_sub(self.started.elapsed()) {
                    std::thread::sleep(wait);
                }
            }
        }
        Ok(status)
    }
}

/// A running capture thread: pulls frames from a source into a [`FrameChannel`].
#[derive(Debug)]
pub struct CameraDriver {
    worker: Worker<Result<(), CameraError>>,
}

impl CameraDriver {
    /// Starts the thread. It ends at the end of the stream, on [`CameraDriver::stop`], or
    /// after `max_errors` consecutive errors (time-outs and damaged frames are counted in
    /// `health` and retried until then).
    ///
    /// # Errors
    /// [`CameraError::Io`] when the thread cannot be spawned.
    pub fn spawn<S: FrameSource + Send + 'static>(
        mut source: S,
        channel: Arc<FrameChannel>,
        health: Arc<DriverHealth>,
        max_errors: u32,
    ) -> Result<Self, CameraError> {
        let worker = Worker::spawn("camera".into(), move |s| {
            health.set_state(LinkState::Streaming);
            let mut errors = 0u32;
            let r = loop {
                if s.load(Ordering::Relaxed) {
                    break Ok(());
                }
                let Some(mut slot) = channel.acquire() else {
                    health.add_queue_drops(1);
                    std::thread::sleep(Duration::from_millis(1));
                    continue;
                };
                match source.next_frame(&mut slot) {
                    Ok(FrameStatus::Frame) => {
                        errors = 0;
                        let now = monotonic_now();
                        slot.received_at = now;
                        health.add_telegrams_ok(1);
                        if channel.publish(slot) {
                            health.add_queue_drops(1);
                        }
                        health.scan_pushed(now);
                    }
                    Ok(FrameStatus::EndOfStream) => {
                        channel.release(slot);
                        break Ok(());
                    }
                    Err(e) => {
                        channel.release(slot);
                        match e {
                            CameraError::Timeout => health.add_timeouts(1),
                            _ => health.add_malformed(1),
                        }
                        errors += 1;
                        log::warn!("camera: {e} ({errors} in a row, at most {max_errors})");
                        if errors > max_errors {
                            log::error!("camera: giving up after {errors} errors in a row: {e}");
                            break Err(e);
                        }
                    }
                }
            };
            health.set_state(LinkState::Idle);
            r
        })
        .map_err(|_| CameraError::Io)?;
        Ok(Self { worker })
    }

    /// True once the thread has ended (end of stream or too many errors).
    pub fn is_finished(&self) -> bool {
        self.worker.is_finished()
    }

    /// Stops the thread and returns how it ended.
    ///
    /// # Errors
    /// The error that ended the thread, or [`CameraError::Io`] if it panicked.
    pub fn stop(self) -> Result<(), CameraError> {
        self.worker.stop().unwrap_or(Err(CameraError::Io))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn geom() -> FrameGeometry {
        FrameGeometry {
            width: 64,
            height: 48,
            format: PixelFormat::Yuyv,
        }
    }

    #[test]
    fn header_round_trips_and_rejects_bad_input() {
        let h = FileHeader {
            geometry: geom(),
            interval_us: 33_333,
        };
        let b = h.to_bytes();
        assert_eq!(FileHeader::parse(&b), Ok((h, 32)));
        let mut v = b;
        v[4] = 2;
        assert_eq!(FileHeader::parse(&v), Err(CameraError::UnsupportedVersion));
        let mut m = b;
        m[0] = b'X';
        assert_eq!(FileHeader::parse(&m), Err(CameraError::BadMagic));
        let mut f = b;
        f[8..12].copy_from_slice(b"MJPG");
        assert_eq!(FileHeader::parse(&f), Err(CameraError::BadHeader));
        let mut s = b;
        s[16] ^= 1;
        assert_eq!(FileHeader::parse(&s), Err(CameraError::BadHeader));
        let big = FileHeader {
            geometry: FrameGeometry {
                width: 4096,
                height: 48,
                format: PixelFormat::Yuyv,
            },
            interval_us: 0,
        };
        assert_eq!(
            FileHeader::parse(&big.to_bytes()),
            Err(CameraError::TooLarge)
        );
    }

    #[test]
    fn frame_slot_holds_the_budgeted_frame_and_refuses_more() {
        let mut f = Frame::new();
        assert!(f.pixels_mut(FRAME_SLOT_BYTES).is_ok());
        assert_eq!(
            f.pixels_mut(FRAME_SLOT_BYTES + 1).err(),
            Some(CameraError::TooLarge)
        );
    }
}
