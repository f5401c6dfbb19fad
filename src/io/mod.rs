//! Drivers (std): serial ports, TCP, camera and CAN backends. No allocation after open.
//!
//! | module | what |
//! | --- | --- |
//! | [`can`] | CAN backends (SocketCAN, slcan, candump log) and the transmit path |
//! | [`health`] | per-sensor counters for the status heartbeat |
//! | [`pty`] | pseudo-terminal pairs standing in for serial ports |
//! | [`emulator_lms2xx`] | an emulated LMS2xx on a pty master (tests, replay) |

pub mod camera;
pub mod camera_v4l2;
pub mod can;
pub mod cola_tcp;
pub mod emulator_cola;
pub mod emulator_lms2xx;
pub mod health;
pub mod lms2xx_serial;
pub mod pty;
pub mod record;
