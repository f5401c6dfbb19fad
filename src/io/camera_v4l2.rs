//! V4L2 camera capture (Linux) without bindgen: open a device, negotiate YUYV at the
//! configured size and frame rate, stream through mmap buffers and copy each frame into a
//! preallocated [`Frame`] slot with the driver's capture timestamp.
//!
//! The kernel interface is a small hand-written binding over `libc::ioctl` ([`sys`]: the
//! five structures with their sizes asserted against the kernel ABI on x86_64 and aarch64,
//! the `VIDIOC_*` numbers computed like the kernel's `_IOWR` macros), so the default build
//! needs no libclang and no system package. This module and [`sys`] are the only `unsafe`
//! code of the drivers; every block says what it relies on.
//!
//! Streaming: `VIDIOC_REQBUFS` (mmap, 2 to [`MAX_BUFFERS`] buffers), each buffer mapped
//! once at open and queued, `VIDIOC_STREAMON`; [`FrameSource::next_frame`] waits with
//! `poll` up to the time-out (the descriptor is non-blocking, so nothing else waits),
//! dequeues one buffer, copies its rows into the frame slot (dropping the driver's line
//! padding) and queues it again. Nothing is allocated after open.
//!
//! This machine has no `/dev/video*`, so negotiation and streaming are compiled, not run;
//! what is tested here: an absent path ([`CameraError::NoDevice`]), a file that is not a
//! V4L2 device (the real `VIDIOC_QUERYCAP` answers `ENOTTY` → [`CameraError::Open`]), an
//! oversized request refused before the device is touched ([`CameraError::TooLarge`]) and
//! the row copy. [`V4l2Source::open`] fails with [`CameraError::FormatRefused`] when the
//! camera will not do YUYV at the requested size or rate.

#![allow(unsafe_code)]

pub mod sys;

use std::fs::OpenOptions;
use std::os::fd::{AsFd, AsRawFd, OwnedFd};
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;
use std::ptr::NonNull;
use std::time::Duration;

use self::sys::Abi;
use crate::io::camera::{CameraError, Frame, FrameGeometry, FrameSource, FrameStatus, PixelFormat};
use crate::time::Instant;

/// Most kernel buffers a source maps (the kernel's `VIDEO_MAX_FRAME`).
pub const MAX_BUFFERS: usize = 32;

/// What to ask the camera for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct V4l2Config {
    /// Width in pixels (at most `memory.toml [camera] max_width`).
    pub width: u16,
    /// Height in pixels (at most `memory.toml [camera] max_height`).
    pub height: u16,
    /// Frames per second (0: leave the camera's rate; a camera that cannot set its rate
    /// keeps its own).
    pub fps: u32,
    /// Kernel mmap buffers (clamped to 2..=[`MAX_BUFFERS`]; the driver may give more).
    pub buffers: u32,
    /// Longest wait for one frame.
    pub timeout: Duration,
}

impl Default for V4l2Config {
    fn default() -> Self {
        Self {
            width: 640,
            height: 480,
            fps: 30,
            buffers: 4,
            timeout: Duration::from_millis(500),
        }
    }
}

/// One kernel buffer mapped into this process.
struct Mapping {
    ptr: NonNull<u8>,
    len: usize,
}

/// A V4L2 capture device streaming YUYV through mmap buffers.
pub struct V4l2Source {
    maps: heapless::Vec<Mapping, MAX_BUFFERS>,
    geometry: FrameGeometry,
    /// Bytes per line in the driver's buffers (≥ width × 2).
    stride: usize,
    timeout: Duration,
    streaming: bool,
    card: [u8; 32],
    // Dropped last: `Drop` unmaps and stops streaming while the descriptor is still open.
    fd: OwnedFd,
}

// SAFETY: the mappings are owned by this value alone (nothing else holds their pointers)
// and are only read through `&mut self`, so moving the source to the capture thread moves
// sole access with it.
unsafe impl Send for V4l2Source {}

impl core::fmt::Debug for V4l2Source {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("V4l2Source")
            .field("card", &self.card())
            .field("geometry", &self.geometry)
            .field("stride", &self.stride)
            .field("buffers", &self.maps.len())
            .finish_non_exhaustive()
    }
}

fn io_err(_: std::io::Error) -> CameraError {
    CameraError::Io
}

impl V4l2Source {
    /// Opens `path`, sets YUYV at the configured size and rate and starts streaming.
    ///
    /// # Errors
    /// [`CameraError::TooLarge`] (checked first, before the device is touched),
    /// [`CameraError::NoDevice`] when the path does not exist, [`CameraError::Open`] when it
    /// cannot be opened or is not a streaming capture device, [`CameraError::FormatRefused`]
    /// when the camera will not do YUYV at the requested size or rate, [`CameraError::Io`]
    /// when buffer set-up or `VIDIOC_STREAMON` fails.
    pub fn open(path: &Path, cfg: &V4l2Config) -> Result<Self, CameraError> {
        let wanted = FrameGeometry {
            width: cfg.width,
            height: cfg.height,
            format: PixelFormat::Yuyv,
        };
        wanted.check_budget()?;
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(libc::O_NONBLOCK | libc::O_CLOEXEC)
            .open(path)
            .map_err(|e| match e.kind() {
                std::io::ErrorKind::NotFound => CameraError::NoDevice,
                _ => CameraError::Open,
            })?;
        let fd = OwnedFd::from(file);

        let mut caps = sys::v4l2_capability::zeroed();
        sys::ioctl(fd.as_fd(), sys::VIDIOC_QUERYCAP, &mut caps).map_err(|_| CameraError::Open)?;
        let node_caps = if caps.capabilities & sys::CAP_DEVICE_CAPS != 0 {
            caps.device_caps
        } else {
            caps.capabilities
        };
        if node_caps & sys::CAP_VIDEO_CAPTURE == 0 || node_caps & sys::CAP_STREAMING == 0 {
            return Err(CameraError::Open);
        }

        let mut fmt = sys::v4l2_format::zeroed();
        fmt.type_ = sys::BUF_TYPE_VIDEO_CAPTURE;
        fmt.fmt.pix = sys::v4l2_pix_format {
            width: u32::from(cfg.width),
            height: u32::from(cfg.height),
            pixelformat: u32::from_le_bytes(PixelFormat::Yuyv.fourcc()),
            field: sys::FIELD_NONE,
            ..Self::zero_pix()
        };
        sys::ioctl(fd.as_fd(), sys::VIDIOC_S_FMT, &mut fmt)
            .map_err(|_| CameraError::FormatRefused)?;
        // SAFETY: for `V4L2_BUF_TYPE_VIDEO_CAPTURE` the kernel fills the `pix` member; all
        // its fields are integers, so any bytes are a valid value.
        let got = unsafe { fmt.fmt.pix };
        let row = wanted.frame_bytes() / usize::from(cfg.height);
        let stride = if got.bytesperline == 0 {
            row
        } else {
            got.bytesperline as usize
        };
        if got.pixelformat != u32::from_le_bytes(PixelFormat::Yuyv.fourcc())
            || got.width != u32::from(cfg.width)
            || got.height != u32::from(cfg.height)
            || stride < row
        {
            return Err(CameraError::FormatRefused);
        }

        if cfg.fps > 0 {
            Self::set_rate(&fd, cfg.fps)?;
        }

        let mut src = Self {
            maps: heapless::Vec::new(),
            geometry: wanted,
            stride,
            timeout: cfg.timeout,
            streaming: false,
            card: caps.card,
            fd,
        };
        // From here on an error drops `src`, which unmaps what was mapped.
        src.map_buffers(cfg.buffers)?;
        let mut ty: libc::c_int = sys::BUF_TYPE_VIDEO_CAPTURE as libc::c_int;
        sys::ioctl(src.fd.as_fd(), sys::VIDIOC_STREAMON, &mut ty).map_err(io_err)?;
        src.streaming = true;
        Ok(src)
    }

    /// The device's name (`v4l2_capability::card`), for logs.
    pub fn card(&self) -> &str {
        let n = self.card.iter().position(|&b| b == 0).unwrap_or(32);
        core::str::from_utf8(&self.card[..n]).unwrap_or("?")
    }

    /// Number of kernel buffers mapped.
    pub fn buffers(&self) -> usize {
        self.maps.len()
    }

    const fn zero_pix() -> sys::v4l2_pix_format {
        sys::v4l2_pix_format {
            width: 0,
            height: 0,
            pixelformat: 0,
            field: 0,
            bytesperline: 0,
            sizeimage: 0,
            colorspace: 0,
            priv_: 0,
            flags: 0,
            ycbcr_enc: 0,
            quantization: 0,
            xfer_func: 0,
        }
    }

    /// Sets the frame interval to 1/`fps` when the camera can set it.
    fn set_rate(fd: &OwnedFd, fps: u32) -> Result<(), CameraError> {
        let mut parm = sys::v4l2_streamparm::zeroed();
        parm.type_ = sys::BUF_TYPE_VIDEO_CAPTURE;
        if sys::ioctl(fd.as_fd(), sys::VIDIOC_G_PARM, &mut parm).is_err() {
            return Ok(()); // no rate control at all: the camera runs at its own rate
        }
        // SAFETY: for a capture buffer type the kernel fills `capture`; integers only.
        let mut capture = unsafe { parm.parm.capture };
        if capture.capability & sys::CAP_TIMEPERFRAME == 0 {
            return Ok(());
        }
        capture.timeperframe = sys::v4l2_fract {
            numerator: 1,
            denominator: fps,
        };
        parm.parm.capture = capture;
        sys::ioctl(fd.as_fd(), sys::VIDIOC_S_PARM, &mut parm)
            .map_err(|_| CameraError::FormatRefused)
    }

    /// Requests mmap buffers, maps and queues each.
    fn map_buffers(&mut self, wanted: u32) -> Result<(), CameraError> {
        let mut req = sys::v4l2_requestbuffers::zeroed();
        req.count = wanted.clamp(2, MAX_BUFFERS as u32);
        req.type_ = sys::BUF_TYPE_VIDEO_CAPTURE;
        req.memory = sys::MEMORY_MMAP;
        sys::ioctl(self.fd.as_fd(), sys::VIDIOC_REQBUFS, &mut req).map_err(io_err)?;
        if req.count < 2 || req.count as usize > MAX_BUFFERS {
            return Err(CameraError::Io);
        }
        for index in 0..req.count {
            let mut b = Self::capture_buffer();
            b.index = index;
            sys::ioctl(self.fd.as_fd(), sys::VIDIOC_QUERYBUF, &mut b).map_err(io_err)?;
            let len = b.length as usize;
            // SAFETY: `m.offset` is the member the kernel fills for V4L2_MEMORY_MMAP.
            let offset = unsafe { b.m.offset };
            // SAFETY: maps `len` bytes of the driver's buffer `index` at the offset the
            // driver gave for it, shared with the kernel; the descriptor is open. The
            // mapping is recorded at once, so `Drop` unmaps it whatever happens next.
            let ptr = unsafe {
                libc::mmap(
                    core::ptr::null_mut(),
                    len,
                    libc::PROT_READ | libc::PROT_WRITE,
                    libc::MAP_SHARED,
                    self.fd.as_raw_fd(),
                    libc::off_t::from(offset),
                )
            };
            if ptr == libc::MAP_FAILED {
                return Err(CameraError::Io);
            }
            let ptr = NonNull::new(ptr.cast::<u8>()).ok_or(CameraError::Io)?;
            if self.maps.push(Mapping { ptr, len }).is_err() {
                // Cannot happen (count ≤ MAX_BUFFERS was checked); unmap rather than leak.
                // SAFETY: `ptr`/`len` are the mapping just made and recorded nowhere else.
                unsafe { libc::munmap(ptr.as_ptr().cast(), len) };
                return Err(CameraError::Io);
            }
            sys::ioctl(self.fd.as_fd(), sys::VIDIOC_QBUF, &mut b).map_err(io_err)?;
        }
        Ok(())
    }

    fn capture_buffer() -> sys::v4l2_buffer {
        let mut b = sys::v4l2_buffer::zeroed();
        b.type_ = sys::BUF_TYPE_VIDEO_CAPTURE;
        b.memory = sys::MEMORY_MMAP;
        b
    }

    /// Waits until a buffer is ready or the time-out passes.
    fn wait_readable(&self) -> Result<(), CameraError> {
        let ms = i32::try_from(self.timeout.as_millis()).unwrap_or(i32::MAX);
        let mut pfd = libc::pollfd {
            fd: self.fd.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        loop {
            // SAFETY: `pfd` is one valid pollfd for the duration of the call.
            let r = unsafe { libc::poll(&mut pfd, 1, ms) };
            match r {
                0 => return Err(CameraError::Timeout),
                r if r > 0 => {
                    return if pfd.revents & libc::POLLIN != 0 {
                        Ok(())
                    } else {
                        Err(CameraError::Io) // POLLERR / POLLHUP: device gone or stopped
                    };
                }
                _ if std::io::Error::last_os_error().kind() == std::io::ErrorKind::Interrupted => {}
                _ => return Err(CameraError::Io),
            }
        }
    }

    /// Copies the dequeued buffer `b` into `frame`.
    fn copy_out(&self, b: &sys::v4l2_buffer, frame: &mut Frame) -> Result<(), CameraError> {
        let map = self.maps.get(b.index as usize).ok_or(CameraError::Io)?;
        if b.flags & sys::BUF_FLAG_ERROR != 0 {
            return Err(CameraError::Truncated);
        }
        let used = (b.bytesused as usize).min(map.len);
        // SAFETY: the mapping is `map.len` bytes long and lives as long as `self`; after
        // VIDIOC_DQBUF the buffer belongs to user space until it is queued again, so the
        // kernel does not write it while this slice exists.
        let data = unsafe { core::slice::from_raw_parts(map.ptr.as_ptr(), used) };
        let want = self.geometry.frame_bytes();
        let row = want / usize::from(self.geometry.height);
        copy_rows(
            data,
            self.stride,
            row,
            usize::from(self.geometry.height),
            frame.pixels_mut(want)?,
        )?;
        frame.geometry = self.geometry;
        frame.sequence = u64::from(b.sequence);
        // time_t and suseconds_t are i64 on 64-bit Linux, i32 on some 32-bit targets.
        #[allow(clippy::unnecessary_cast)]
        let (sec, usec) = (b.timestamp.tv_sec as i64, b.timestamp.tv_usec as i64);
        frame.captured_at =
            Instant::from_micros(sec.saturating_mul(1_000_000).saturating_add(usec));
        Ok(())
    }
}

/// Copies `rows` rows of `row` bytes, `stride` bytes apart in `src`, packed into `dst`.
///
/// # Errors
/// [`CameraError::Truncated`] when `src` holds fewer than `stride × (rows − 1) + row`
/// bytes; [`CameraError::TooLarge`] when `dst` is shorter than `rows × row`.
pub fn copy_rows(
    src: &[u8],
    stride: usize,
    row: usize,
    rows: usize,
    dst: &mut [u8],
) -> Result<(), CameraError> {
    if rows == 0 || row == 0 {
        return Ok(());
    }
    let need = stride
        .checked_mul(rows - 1)
        .and_then(|n| n.checked_add(row))
        .ok_or(CameraError::Truncated)?;
    if src.len() < need || stride < row {
        return Err(CameraError::Truncated);
    }
    let dst = dst.get_mut(..rows * row).ok_or(CameraError::TooLarge)?;
    if stride == row {
        dst.copy_from_slice(src.get(..rows * row).ok_or(CameraError::Truncated)?);
    } else {
        for (d, s) in dst.chunks_exact_mut(row).zip(src.chunks(stride)) {
            d.copy_from_slice(s.get(..row).ok_or(CameraError::Truncated)?);
        }
    }
    Ok(())
}

impl FrameSource for V4l2Source {
    fn geometry(&self) -> FrameGeometry {
        self.geometry
    }

    fn next_frame(&mut self, frame: &mut Frame) -> Result<FrameStatus, CameraError> {
        self.wait_readable()?;
        let mut b = Self::capture_buffer();
        match sys::ioctl(self.fd.as_fd(), sys::VIDIOC_DQBUF, &mut b) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                return Err(CameraError::Timeout)
            }
            Err(_) => return Err(CameraError::Io),
        }
        let copied = self.copy_out(&b, frame);
        // Give the buffer back whatever the copy said, so the ring never runs dry.
        sys::ioctl(self.fd.as_fd(), sys::VIDIOC_QBUF, &mut b).map_err(io_err)?;
        copied.map(|()| FrameStatus::Frame)
    }
}

impl Drop for V4l2Source {
    fn drop(&mut self) {
        if self.streaming {
            let mut ty: libc::c_int = sys::BUF_TYPE_VIDEO_CAPTURE as libc::c_int;
            let _ = sys::ioctl(self.fd.as_fd(), sys::VIDIOC_STREAMOFF, &mut ty);
        }
        for m in &self.maps {
            // SAFETY: each entry is a live mapping made in `map_buffers` with exactly this
            // pointer and length, unmapped only here; no slice into it outlives `&mut self`.
            unsafe { libc::munmap(m.ptr.as_ptr().cast(), m.len) };
        }
        self.maps.clear();
        // Release the kernel's buffers (count 0); the descriptor closes after this.
        let mut req = sys::v4l2_requestbuffers::zeroed();
        req.type_ = sys::BUF_TYPE_VIDEO_CAPTURE;
        req.memory = sys::MEMORY_MMAP;
        let _ = sys::ioctl(self.fd.as_fd(), sys::VIDIOC_REQBUFS, &mut req);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absent_device_is_a_clear_error() {
        let r = V4l2Source::open(
            Path::new("/dev/video-does-not-exist"),
            &V4l2Config::default(),
        );
        assert_eq!(
            r.err().map(|e| e.to_string()),
            Some("camera device or frame file not found".into())
        );
    }

    #[test]
    fn a_device_that_is_no_camera_is_refused_by_querycap() {
        // /dev/null opens read-write, and the real VIDIOC_QUERYCAP answers ENOTTY.
        assert_eq!(
            V4l2Source::open(Path::new("/dev/null"), &V4l2Config::default()).err(),
            Some(CameraError::Open)
        );
        // A regular file too.
        let p = std::env::temp_dir().join(format!("ugv-v4l2-{}", std::process::id()));
        std::fs::write(&p, [0u8; 64]).unwrap();
        let r = V4l2Source::open(&p, &V4l2Config::default()).err();
        let _ = std::fs::remove_file(&p);
        assert_eq!(r, Some(CameraError::Open));
    }

    #[test]
    fn oversized_request_is_refused_before_touching_the_device() {
        let cfg = V4l2Config {
            width: 4096,
            height: 2160,
            ..Default::default()
        };
        assert_eq!(
            V4l2Source::open(Path::new("/dev/video0"), &cfg).err(),
            Some(CameraError::TooLarge)
        );
    }

    #[test]
    fn rows_are_copied_without_the_line_padding() {
        // 3 rows of 4 bytes, 6 bytes apart (2 bytes of padding), last row unpadded.
        let src = [
            1, 2, 3, 4, 0xEE, 0xEE, 5, 6, 7, 8, 0xEE, 0xEE, 9, 10, 11, 12,
        ];
        let mut dst = [0xA5u8; 13];
        copy_rows(&src, 6, 4, 3, &mut dst).unwrap();
        assert_eq!(dst[..12], [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]);
        assert_eq!(dst[12], 0xA5);
        // Packed rows.
        let mut dst = [0u8; 8];
        copy_rows(&src[..8], 4, 4, 2, &mut dst).unwrap();
        assert_eq!(dst, [1, 2, 3, 4, 0xEE, 0xEE, 5, 6]);
    }

    #[test]
    fn a_short_buffer_is_truncated_not_a_panic() {
        let src = [0u8; 15];
        let mut dst = [0u8; 12];
        // 6 + 6 + 4 = 16 bytes needed, 15 there.
        assert_eq!(
            copy_rows(&src, 6, 4, 3, &mut dst),
            Err(CameraError::Truncated)
        );
        assert_eq!(
            copy_rows(&src, 4, 4, 3, &mut dst[..8]),
            Err(CameraError::TooLarge)
        );
        assert_eq!(
            copy_rows(&src, 3, 4, 2, &mut dst),
            Err(CameraError::Truncated)
        );
    }
}
