//! Test doubles (std): emulated scanners and pseudo-terminals that stand in for the
//! vehicle's devices in tests, examples and the hardware-in-the-loop replay.
//!
//! | module | what |
//! | --- | --- |
//! | [`pty`] | pseudo-terminal pairs standing in for serial ports |
//! | [`emulator_lms2xx`] | an emulated LMS2xx on a pty master |
//! | [`emulator_cola`] | a loopback TCP scanner replaying real recordings |
//! | [`cola_feed`] | a loopback TCP scanner whose scan stream is fed byte for byte (HIL replay) |
//! | [`replay_lms2xx`] | a recorded LMS2xx session played back on a pty master |

pub mod cola_feed;
pub mod emulator_cola;
pub mod emulator_lms2xx;
pub mod pty;
pub mod replay_lms2xx;
