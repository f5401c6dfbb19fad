//! The V4L2 kernel ABI this driver uses, written out by hand from `linux/videodev2.h` (no
//! bindgen, so no libclang): the five structures, their constants, the `VIDIOC_*` request
//! numbers computed as the kernel's `_IOR`/`_IOW`/`_IOWR` macros do, and one checked
//! [`ioctl`] wrapper.
//!
//! Layouts follow the C declarations field by field with `#[repr(C)]`; the sizes the kernel
//! expects on x86_64 and aarch64 (both LP64, both with the generic `_IOC` encoding) are
//! asserted at compile time, and so are the resulting request numbers, which encode the
//! size: a wrong field would make the kernel answer `ENOTTY` instead of misreading memory.
//! Other targets compile with the same layout rules (the kernel structures are defined with
//! C types) but carry no assertion.

#![allow(unsafe_code)]
#![allow(non_camel_case_types)]

use core::mem::size_of;
use std::os::fd::{AsRawFd, BorrowedFd};

/// `V4L2_BUF_TYPE_VIDEO_CAPTURE`.
pub const BUF_TYPE_VIDEO_CAPTURE: u32 = 1;
/// `V4L2_MEMORY_MMAP`.
pub const MEMORY_MMAP: u32 = 1;
/// `V4L2_FIELD_NONE`: progressive frames.
pub const FIELD_NONE: u32 = 1;
/// `V4L2_CAP_VIDEO_CAPTURE`.
pub const CAP_VIDEO_CAPTURE: u32 = 0x0000_0001;
/// `V4L2_CAP_STREAMING`: the streaming (mmap) I/O ioctls.
pub const CAP_STREAMING: u32 = 0x0400_0000;
/// `V4L2_CAP_DEVICE_CAPS`: `device_caps` is filled in (describes this node).
pub const CAP_DEVICE_CAPS: u32 = 0x8000_0000;
/// `V4L2_CAP_TIMEPERFRAME` in `v4l2_captureparm::capability`: the frame rate can be set.
pub const CAP_TIMEPERFRAME: u32 = 0x1000;
/// `V4L2_BUF_FLAG_ERROR`: the buffer was dequeued but its data may be damaged.
pub const BUF_FLAG_ERROR: u32 = 0x0000_0040;

/// `struct v4l2_capability` (`VIDIOC_QUERYCAP`).
#[repr(C)]
#[derive(Clone, Copy)]
pub struct v4l2_capability {
    /// Driver name.
    pub driver: [u8; 16],
    /// Device name.
    pub card: [u8; 32],
    /// Location of the device in the system.
    pub bus_info: [u8; 32],
    /// Driver version (`KERNEL_VERSION`).
    pub version: u32,
    /// Capabilities of the physical device as a whole.
    pub capabilities: u32,
    /// Capabilities of this device node (when `CAP_DEVICE_CAPS` is set).
    pub device_caps: u32,
    /// Reserved, zero.
    pub reserved: [u32; 3],
}

/// `struct v4l2_pix_format` (single-planar image format).
#[repr(C)]
#[derive(Clone, Copy)]
pub struct v4l2_pix_format {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// FourCC, little-endian (`v4l2_fourcc`).
    pub pixelformat: u32,
    /// `enum v4l2_field`.
    pub field: u32,
    /// Bytes per line including padding.
    pub bytesperline: u32,
    /// Bytes per image.
    pub sizeimage: u32,
    /// `enum v4l2_colorspace`.
    pub colorspace: u32,
    /// Private (`V4L2_PIX_FMT_PRIV_MAGIC` when the fields below are valid).
    pub priv_: u32,
    /// Format flags.
    pub flags: u32,
    /// `ycbcr_enc` / `hsv_enc` (a union of two `__u32`).
    pub ycbcr_enc: u32,
    /// `enum v4l2_quantization`.
    pub quantization: u32,
    /// `enum v4l2_xfer_func`.
    pub xfer_func: u32,
}

/// The `fmt` union of `struct v4l2_format`: 200 raw bytes, aligned like a pointer because
/// its `v4l2_window` member holds pointers.
#[repr(C)]
#[derive(Clone, Copy)]
pub union v4l2_format_fmt {
    /// `V4L2_BUF_TYPE_VIDEO_CAPTURE`.
    pub pix: v4l2_pix_format,
    /// The whole union.
    pub raw_data: [u8; 200],
    _align: [usize; 0],
}

/// `struct v4l2_format` (`VIDIOC_G_FMT`, `VIDIOC_S_FMT`).
#[repr(C)]
#[derive(Clone, Copy)]
pub struct v4l2_format {
    /// `enum v4l2_buf_type`.
    pub type_: u32,
    /// Format of that buffer type.
    pub fmt: v4l2_format_fmt,
}

/// `struct v4l2_requestbuffers` (`VIDIOC_REQBUFS`).
#[repr(C)]
#[derive(Clone, Copy)]
pub struct v4l2_requestbuffers {
    /// Buffers wanted; the driver writes how many it allocated.
    pub count: u32,
    /// `enum v4l2_buf_type`.
    pub type_: u32,
    /// `enum v4l2_memory`.
    pub memory: u32,
    /// Buffer capabilities (written by the driver).
    pub capabilities: u32,
    /// Flags.
    pub flags: u8,
    /// Reserved, zero.
    pub reserved: [u8; 3],
}

/// `struct v4l2_timecode`.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct v4l2_timecode {
    /// Frame rate type.
    pub type_: u32,
    /// Flags.
    pub flags: u32,
    /// Frames.
    pub frames: u8,
    /// Seconds.
    pub seconds: u8,
    /// Minutes.
    pub minutes: u8,
    /// Hours.
    pub hours: u8,
    /// User bits.
    pub userbits: [u8; 4],
}

/// The `m` union of `struct v4l2_buffer`.
#[repr(C)]
#[derive(Clone, Copy)]
pub union v4l2_buffer_m {
    /// `V4L2_MEMORY_MMAP`: the offset to pass to `mmap`.
    pub offset: u32,
    /// `V4L2_MEMORY_USERPTR` (`unsigned long`).
    pub userptr: libc::c_ulong,
    /// `V4L2_MEMORY_DMABUF`.
    pub fd: i32,
    _planes: *mut libc::c_void,
}

/// `struct v4l2_buffer` (`VIDIOC_QUERYBUF`, `VIDIOC_QBUF`, `VIDIOC_DQBUF`).
#[repr(C)]
#[derive(Clone, Copy)]
pub struct v4l2_buffer {
    /// Buffer number.
    pub index: u32,
    /// `enum v4l2_buf_type`.
    pub type_: u32,
    /// Bytes of data in the buffer.
    pub bytesused: u32,
    /// `V4L2_BUF_FLAG_*`.
    pub flags: u32,
    /// `enum v4l2_field`.
    pub field: u32,
    /// Capture time (`CLOCK_MONOTONIC` for `V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC`).
    pub timestamp: libc::timeval,
    /// Timecode.
    pub timecode: v4l2_timecode,
    /// Frame counter set by the driver.
    pub sequence: u32,
    /// `enum v4l2_memory`.
    pub memory: u32,
    /// Where the memory is.
    pub m: v4l2_buffer_m,
    /// Size of the buffer in bytes.
    pub length: u32,
    /// Reserved.
    pub reserved2: u32,
    /// `request_fd` / `reserved` (a union of two 32-bit fields).
    pub request_fd: i32,
}

/// `struct v4l2_fract`.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct v4l2_fract {
    /// Numerator.
    pub numerator: u32,
    /// Denominator.
    pub denominator: u32,
}

/// `struct v4l2_captureparm`.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct v4l2_captureparm {
    /// `V4L2_CAP_TIMEPERFRAME` when the frame interval can be set.
    pub capability: u32,
    /// Capture mode.
    pub capturemode: u32,
    /// Frame interval in seconds.
    pub timeperframe: v4l2_fract,
    /// Driver-specific.
    pub extendedmode: u32,
    /// Buffers for `read()`.
    pub readbuffers: u32,
    /// Reserved.
    pub reserved: [u32; 4],
}

/// The `parm` union of `struct v4l2_streamparm`.
#[repr(C)]
#[derive(Clone, Copy)]
pub union v4l2_streamparm_parm {
    /// Capture parameters.
    pub capture: v4l2_captureparm,
    /// The whole union.
    pub raw_data: [u8; 200],
}

/// `struct v4l2_streamparm` (`VIDIOC_G_PARM`, `VIDIOC_S_PARM`).
#[repr(C)]
#[derive(Clone, Copy)]
pub struct v4l2_streamparm {
    /// `enum v4l2_buf_type`.
    pub type_: u32,
    /// Parameters of that buffer type.
    pub parm: v4l2_streamparm_parm,
}

// The generic `_IOC` encoding (asm-generic/ioctl.h; x86, arm, arm64, riscv): direction in
// bits 30-31, argument size in bits 16-29, type in bits 8-15, number in bits 0-7.
const IOC_WRITE: u32 = 1;
const IOC_READ: u32 = 2;

const fn ioc(dir: u32, nr: u32, size: usize) -> u32 {
    // `size` fits the 14-bit field for every structure here (asserted below on the two
    // checked targets; the largest is 208 bytes).
    (dir << 30) | ((size as u32) << 16) | ((b'V' as u32) << 8) | nr
}
const fn ior<T>(nr: u32) -> u32 {
    ioc(IOC_READ, nr, size_of::<T>())
}
const fn iow<T>(nr: u32) -> u32 {
    ioc(IOC_WRITE, nr, size_of::<T>())
}
const fn iowr<T>(nr: u32) -> u32 {
    ioc(IOC_READ | IOC_WRITE, nr, size_of::<T>())
}

/// `_IOR('V', 0, struct v4l2_capability)`.
pub const VIDIOC_QUERYCAP: u32 = ior::<v4l2_capability>(0);
/// `_IOWR('V', 5, struct v4l2_format)`.
pub const VIDIOC_S_FMT: u32 = iowr::<v4l2_format>(5);
/// `_IOWR('V', 8, struct v4l2_requestbuffers)`.
pub const VIDIOC_REQBUFS: u32 = iowr::<v4l2_requestbuffers>(8);
/// `_IOWR('V', 9, struct v4l2_buffer)`.
pub const VIDIOC_QUERYBUF: u32 = iowr::<v4l2_buffer>(9);
/// `_IOWR('V', 15, struct v4l2_buffer)`.
pub const VIDIOC_QBUF: u32 = iowr::<v4l2_buffer>(15);
/// `_IOWR('V', 17, struct v4l2_buffer)`.
pub const VIDIOC_DQBUF: u32 = iowr::<v4l2_buffer>(17);
/// `_IOW('V', 18, int)`.
pub const VIDIOC_STREAMON: u32 = iow::<libc::c_int>(18);
/// `_IOW('V', 19, int)`.
pub const VIDIOC_STREAMOFF: u32 = iow::<libc::c_int>(19);
/// `_IOWR('V', 21, struct v4l2_streamparm)`.
pub const VIDIOC_G_PARM: u32 = iowr::<v4l2_streamparm>(21);
/// `_IOWR('V', 22, struct v4l2_streamparm)`.
pub const VIDIOC_S_PARM: u32 = iowr::<v4l2_streamparm>(22);

// The kernel ABI on the two targets a vehicle computer runs (both LP64, same alignment
// rules, same videodev2.h): sizes, offsets and request numbers as `sizeof`, `offsetof` and
// the VIDIOC_* macros of <linux/videodev2.h> give them (compared with gcc on x86_64).
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
const _: () = {
    assert!(size_of::<v4l2_capability>() == 104);
    assert!(size_of::<v4l2_pix_format>() == 48);
    assert!(size_of::<v4l2_format>() == 208);
    assert!(core::mem::offset_of!(v4l2_format, fmt) == 8);
    assert!(size_of::<v4l2_requestbuffers>() == 20);
    assert!(size_of::<v4l2_timecode>() == 16);
    assert!(size_of::<v4l2_buffer>() == 88);
    assert!(core::mem::offset_of!(v4l2_buffer, timestamp) == 24);
    assert!(core::mem::offset_of!(v4l2_buffer, sequence) == 56);
    assert!(core::mem::offset_of!(v4l2_buffer, m) == 64);
    assert!(core::mem::offset_of!(v4l2_buffer, length) == 72);
    assert!(size_of::<v4l2_captureparm>() == 40);
    assert!(size_of::<v4l2_streamparm>() == 204);
    assert!(VIDIOC_QUERYCAP == 0x8068_5600);
    assert!(VIDIOC_S_FMT == 0xc0d0_5605);
    assert!(VIDIOC_REQBUFS == 0xc014_5608);
    assert!(VIDIOC_QUERYBUF == 0xc058_5609);
    assert!(VIDIOC_QBUF == 0xc058_560f);
    assert!(VIDIOC_DQBUF == 0xc058_5611);
    assert!(VIDIOC_STREAMON == 0x4004_5612);
    assert!(VIDIOC_STREAMOFF == 0x4004_5613);
    assert!(VIDIOC_G_PARM == 0xc0cc_5615);
    assert!(VIDIOC_S_PARM == 0xc0cc_5616);
};

/// A V4L2 structure that may be zero-initialised and passed to the kernel by pointer.
///
/// # Safety
/// Implementors are `#[repr(C)]` plain data for which all-zero bytes is a valid value.
pub unsafe trait Abi: Copy {
    /// All fields zero (what the kernel expects in reserved fields).
    fn zeroed() -> Self {
        // SAFETY: the trait's contract: every implementor is plain data (integers, byte
        // arrays, unions of those, a null pointer) for which all-zero bytes is valid.
        unsafe { core::mem::zeroed() }
    }
}
// SAFETY: each is a #[repr(C)] struct of integers, arrays and unions of integers (and one
// raw pointer, which may be null); all-zero is a valid value of each.
unsafe impl Abi for v4l2_capability {}
// SAFETY: as above.
unsafe impl Abi for v4l2_format {}
// SAFETY: as above.
unsafe impl Abi for v4l2_requestbuffers {}
// SAFETY: as above.
unsafe impl Abi for v4l2_buffer {}
// SAFETY: as above.
unsafe impl Abi for v4l2_streamparm {}
// SAFETY: a plain C int.
unsafe impl Abi for libc::c_int {}

/// Issues `ioctl(fd, request, arg)`, retrying on `EINTR`.
///
/// `request` must be one of the `VIDIOC_*` numbers above whose argument type is `T` (each
/// call site names the pair; the number encodes `size_of::<T>()`, so the kernel copies
/// exactly `T`'s bytes).
///
/// # Errors
/// The `errno` the kernel returned (`ENOTTY` for a file that is not a V4L2 device, `EINVAL`
/// for a refused request, `EAGAIN` from `VIDIOC_DQBUF` with no frame ready).
pub fn ioctl<T: Abi>(fd: BorrowedFd<'_>, request: u32, arg: &mut T) -> std::io::Result<()> {
    loop {
        // SAFETY: `fd` is an open descriptor borrowed for the call; `arg` is a valid,
        // exclusive pointer to a `T` for the whole call, and `request` encodes
        // `size_of::<T>()`, so the kernel reads and writes only within `*arg`. The cast of
        // `request` to the libc's request type is what C does with the macro's value.
        let r = unsafe {
            libc::ioctl(
                fd.as_raw_fd(),
                request as libc::Ioctl,
                arg as *mut T as *mut libc::c_void,
            )
        };
        if r != -1 {
            return Ok(());
        }
        let e = std::io::Error::last_os_error();
        if e.kind() != std::io::ErrorKind::Interrupted {
            return Err(e);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fourcc_yuyv_is_little_endian() {
        // v4l2_fourcc('Y','U','Y','V') = 0x56595559.
        assert_eq!(u32::from_le_bytes(*b"YUYV"), 0x5659_5559);
    }

    #[test]
    fn a_file_that_is_no_v4l2_device_answers_enotty() {
        let f = std::fs::File::open("/dev/null").expect("/dev/null");
        let mut caps = v4l2_capability::zeroed();
        let e = ioctl(std::os::fd::AsFd::as_fd(&f), VIDIOC_QUERYCAP, &mut caps)
            .expect_err("/dev/null is no V4L2 device");
        assert_eq!(e.raw_os_error(), Some(libc::ENOTTY));
    }
}
