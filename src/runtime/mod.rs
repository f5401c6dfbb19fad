//! The runtime (std): the perception cycle and the live vehicle task that runs it.
//!
//! | module | what |
//! | --- | --- |
//! | [`cycle`] | one perception cycle: points → detect → classify → track → decide → CAN frames |
//! | [`pipeline`] | the per-cycle body of the live task and the replay: accumulation, pose, camera, cycle |
//! | [`camera`] | the camera's part of the cycle: newest frame, per-obstacle evidence and mass |
//! | [`water_memory`] | confirmed water held where it was seen until passed, seen dry or 10 s old |
//! | [`clock`] | the injectable clock: monotonic when live, stepped by hand in a replay |
//! | [`config`] | the TOML configuration of `ugv-perception run --config` |
//! | [`task`] | the live task: readers, queues, the real-time thread, transmit, heartbeat |
//! | [`coalesce`] | scan-triggered cycles: start now, or wait briefly for another laser's scan that is due |
//! | [`watch`] | a laser's data age for the heartbeat: its reader's newest receive stamp, the cycle's verdict on content |
//! | [`rt`] | SCHED_FIFO, mlockall, pinning, pre-faulted stack, signals (the unsafe calls) |
//! | [`alloc`] | the counting global allocator behind `allocations_after_start` |
//! | [`log`] | the deferred log ring behind the `log` facade |
//! | [`histogram`] | fixed-bucket cycle-time histogram (p50 / p99 / max) |
//!
//! Arrows: tools → runtime → io → sync; runtime → decide → fusion → nn. Allocation happens
//! only before a loop starts.

pub mod alloc;
pub mod camera;
pub mod clock;
pub mod coalesce;
pub mod config;
pub mod cycle;
pub mod histogram;
pub mod log;
pub mod pipeline;
pub mod rt;
pub mod task;
pub mod watch;
pub mod water_memory;
