//! Drivers (std): serial ports, TCP, camera and CAN backends. No allocation after open.
//!
//! | module | what |
//! | --- | --- |
//! | [`health`] | per-sensor counters for the status heartbeat |
//! | [`pty`] | pseudo-terminal pairs standing in for serial ports |

pub mod health;
pub mod pty;
