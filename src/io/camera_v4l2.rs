//! V4L2 camera capture (Linux): open a device, negotiate YUYV at the configured size and
//! frame rate, stream through mmap buffers and copy each frame into a preallocated
//! [`Frame`] slot with the driver's capture timestamp.
//!
//! This cannot run on the build machine (it has no `/dev/video*`); it is compiled and its
//! "device absent" path is tested. [`V4l2Source::open`] fails with
//! [`CameraError::NoDevice`] when the path does not exist, [`CameraError::Open`] when it is
//! not a capture device, and [`CameraError::FormatRefused`] when the camera will not do
//! YUYV at the requested size.

use std::path::Path;
use std::time::Duration;

use v4l::buffer::Type;
use v4l::io::mmap::Stream;
use v4l::io::traits::CaptureStream;
use v4l::video::Capture;
use v4l::{Device, FourCC};

use crate::io::camera::{CameraError, Frame, FrameGeometry, FrameSource, FrameStatus, PixelFormat};
use crate::time::Instant;

/// What to ask the camera for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct V4l2Config {
    /// Width in pixels (at most `memory.toml [camera] max_width`).
    pub width: u16,
    /// Height in pixels (at most `memory.toml [camera] max_height`).
    pub height: u16,
    /// Frames per second.
    pub fps: u32,
    /// Kernel mmap buffers (at least 2).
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

/// A V4L2 capture device streaming YUYV through mmap buffers.
pub struct V4l2Source {
    // Field order matters: the stream (which unmaps its buffers) drops before the device.
    stream: Stream<'static>,
    _device: Device,
    geometry: FrameGeometry,
}

impl core::fmt::Debug for V4l2Source {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("V4l2Source")
            .field("geometry", &self.geometry)
            .finish_non_exhaustive()
    }
}

impl V4l2Source {
    /// Opens `path`, sets YUYV at the configured size and rate and starts streaming.
    ///
    /// # Errors
    /// [`CameraError::NoDevice`], [`CameraError::Open`], [`CameraError::TooLarge`],
    /// [`CameraError::FormatRefused`], [`CameraError::Io`].
    pub fn open(path: &Path, cfg: &V4l2Config) -> Result<Self, CameraError> {
        let wanted = FrameGeometry {
            width: cfg.width,
            height: cfg.height,
            format: PixelFormat::Yuyv,
        };
        wanted.check_budget()?;
        if !path.exists() {
            return Err(CameraError::NoDevice);
        }
        let device = Device::with_path(path).map_err(|_| CameraError::Open)?;
        let caps = device.query_caps().map_err(|_| CameraError::Open)?;
        if !caps
            .capabilities
            .contains(v4l::capability::Flags::VIDEO_CAPTURE)
        {
            return Err(CameraError::Open);
        }
        let mut fmt = device.format().map_err(|_| CameraError::Open)?;
        fmt.width = u32::from(cfg.width);
        fmt.height = u32::from(cfg.height);
        fmt.fourcc = FourCC::new(&PixelFormat::Yuyv.fourcc());
        let got = device
            .set_format(&fmt)
            .map_err(|_| CameraError::FormatRefused)?;
        if got.fourcc.repr != PixelFormat::Yuyv.fourcc()
            || got.width != u32::from(cfg.width)
            || got.height != u32::from(cfg.height)
        {
            return Err(CameraError::FormatRefused);
        }
        if cfg.fps > 0 {
            device
                .set_params(&v4l::video::capture::Parameters::with_fps(cfg.fps))
                .map_err(|_| CameraError::FormatRefused)?;
        }
        let mut stream = Stream::with_buffers(&device, Type::VideoCapture, cfg.buffers.max(2))
            .map_err(|_| CameraError::Io)?;
        stream.set_timeout(cfg.timeout);
        Ok(Self {
            stream,
            _device: device,
            geometry: wanted,
        })
    }
}

impl FrameSource for V4l2Source {
    fn geometry(&self) -> FrameGeometry {
        self.geometry
    }

    fn next_frame(&mut self, frame: &mut Frame) -> Result<FrameStatus, CameraError> {
        let (buf, meta) = self.stream.next().map_err(|e| {
            if e.kind() == std::io::ErrorKind::TimedOut {
                CameraError::Timeout
            } else {
                CameraError::Io
            }
        })?;
        let want = self.geometry.frame_bytes();
        let used = (meta.bytesused as usize).min(buf.len());
        if used < want {
            return Err(CameraError::Truncated);
        }
        let src = buf.get(..want).ok_or(CameraError::Truncated)?;
        frame.pixels_mut(want)?.copy_from_slice(src);
        frame.geometry = self.geometry;
        frame.sequence = u64::from(meta.sequence);
        // time_t is i64 on 64-bit Linux and i32 on some 32-bit targets.
        #[allow(clippy::unnecessary_cast)]
        let (sec, usec) = (meta.timestamp.sec as i64, meta.timestamp.usec as i64);
        let micros = sec.saturating_mul(1_000_000).saturating_add(usec);
        frame.captured_at = Instant::from_micros(micros);
        Ok(FrameStatus::Frame)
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
}
