//! Decisions (no_std): what the vehicle is told, from the classified obstacles of a cycle.
//!
//! | module | what |
//! | --- | --- |
//! | [`track`] | Kalman tracking of obstacles over cycles |
//! | [`corridor`] | driving corridor, brake request, steering corridor |
//! | [`status`] | status / fault logic behind the CAN heartbeat |

pub mod corridor;
pub mod status;
pub mod track;
