//! Hand-offs between threads (std): preallocated drop-oldest queues that count every drop,
//! and the one thread handle ([`worker::Worker`]) every driver and emulator runs on.
//!
//! This layer sits below the drivers and the runtime, so a driver needs no runtime to hand
//! its records over.

pub mod queue;
pub mod worker;
