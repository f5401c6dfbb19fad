//! Hand-offs between threads (std): preallocated drop-oldest queues that count every drop.
//!
//! This layer sits below the drivers and the runtime, so a driver needs no runtime to hand
//! its records over.

pub mod queue;
