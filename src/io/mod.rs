//! Drivers (std): serial ports, TCP, camera and CAN inputs. No allocation after open.
//!
//! Each driver runs one reader thread that owns its device, turns bytes into fixed-size
//! records decoded by [`crate::wire`] and hands them over through a preallocated
//! drop-oldest channel ([`crate::sync::queue`]); its counters live in a shared
//! [`health::DriverHealth`]. `tests/driver_alloc.rs` proves with a counting allocator that
//! the serial and TCP drivers allocate nothing while streaming.
//!
//! | module | what |
//! | --- | --- |
//! | [`can`] | CAN backends (SocketCAN, slcan, candump log) and the transmit path |
//! | [`health`] | per-sensor counters for the status heartbeat, monotonic clock |
//! | [`record`] | the [`record::ScanRecord`] a scanner driver emits and its channel |
//! | [`lms2xx_serial`] | SICK LMS2xx over RS-232/RS-422 (`serialport`) |
//! | [`cola_tcp`] | SICK LMS1xx/LMS5xx/TiM/MRS over TCP, CoLa-A or CoLa-B |
//! | [`camera`] | [`camera::FrameSource`], frame pool, frame file format and replay, capture thread |
//! | [`camera_v4l2`] | V4L2 capture (YUYV, mmap) behind [`camera::FrameSource`]; its own ioctl binding, no bindgen |
//! | [`odometry`] | vehicle speed and yaw rate from the DBC's `VEH_Motion` frame |

pub mod camera;
pub mod camera_v4l2;
pub mod can;
pub mod cola_tcp;
pub mod health;
pub mod lms2xx_serial;
pub mod odometry;
pub mod record;
