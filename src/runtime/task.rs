//! The live vehicle task behind `ugv-perception run --config FILE.toml`.
//!
//! Threads and hand-offs (every queue preallocated, every hand-off lock-free):
//!
//! ```text
//!  laser readers (io::cola_tcp / io::lms2xx_serial) ──ScanChannel──┐
//!                                                                  ▼
//!  can-io thread ──VehicleInput queue──▶ perception thread (RT): pose filter → accumulate
//!   │  ▲  owns the CAN backend,             → runtime::cycle → frames ──TxQueue──┐
//!   │  │  the StatusMonitor and the         └─ MonitorEvent queue ─────────────┐ │
//!   │  └─ heartbeat timer                                                      │ │
//!   └◀─────────────────────────────────────────────────────────────────────────┘◀┘
//!  log thread: drains the deferred log ring
//! ```
//!
//! - **Perception thread**: runs [`super::pipeline::Pipeline`] (the per-cycle body the replay
//!   runs too) on a fixed `cycle_ms` tick (or as soon as a scan arrives with
//!   `trigger = "scan"`), never waits on I/O. Between cycles it feeds the vehicle inputs to
//!   the pose filter and places every scan as it takes it from its channel (the laser's
//!   mount and the pose at its receive time, into the accumulators); with `trigger = "scan"`
//!   a cycle starts as soon as a scan is placed, or, when another laser's scan is due within
//!   half a cycle, once that scan came (at most half a cycle later, [`super::coalesce`]), so
//!   one cycle serves both. Each cycle takes the newest camera frame if one came, runs the
//!   pipeline's step at the cycle's time and hands its frames to the [`TxQueue`]. When no scan came the cloud ages (points older than the laser's history
//!   expire). The heartbeat judges a laser by its reader's receive stamp of its newest scan
//!   and the cycle's verdict on its content ([`super::watch`]): a silent laser becomes a
//!   sensor time-out `sensor_timeout_ms` after its last scan, a blind one (no valid point)
//!   that long after its last valid scan.
//! - **camera thread** (with `[camera]`): `io::camera::CameraDriver` on a V4L2 device or a
//!   frame file, into a drop-oldest slot channel; a camera that does not start is a warning
//!   and the optional camera times out in the heartbeat.
//! - **can-io thread**: owns the backend (SCHED_FIFO one below the perception thread with
//!   `realtime`); every millisecond, and at once when the perception thread unparks it after
//!   queuing a cycle's frames, it receives (`VEH_Motion`
//!   through the monitor's E2E check, `VEH_Imu` and `VEH_GnssPos` through their own),
//!   applies the perception thread's [`MonitorEvent`]s to the [`StatusMonitor`], sends the
//!   heartbeat when due (its own timer: it keeps coming when the cycle stalls), publishes
//!   "untrusted" in an atomic for the next cycle and drains the transmit queue.
//! - **laser readers**: with `realtime`, SCHED_FIFO two below the perception thread.
//! - No lock is shared between the perception thread and any other thread.
//!
//! Shutdown ([`run`] returns when `stop()` says so): the perception thread ends its cycle,
//! the can-io thread sends a final heartbeat and flushes the queue, drivers stop, the log is
//! drained, and the [`TaskSummary`] is returned.

use std::io::Write as _;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

use crate::decide::status::{MonitorParams, SensorSpec, StatusMonitor};
use crate::io::camera::{
    frame_channel, CameraDriver, CameraError, FileFrameSource, FrameChannel, FrameSource, Pacing,
};
use crate::io::camera_v4l2::{V4l2Config, V4l2Source};
use crate::io::can::candump::CandumpWriter;
use crate::io::can::slcan::Slcan;
use crate::io::can::socketcan::SocketCanBackend;
use crate::io::can::{CanBackend, RxEvent, TxQueue, TxWorker};
use crate::io::cola_tcp::{ColaConfig, ColaDriver};
use crate::io::health::DriverHealth;
use crate::io::lms2xx_serial::{Lms2xxConfig, Lms2xxDriver};
use crate::io::record::{scan_channel, ScanChannel};
use crate::perception::camera::registration::Camera;
use crate::perception::detect::DetectConfig;
use crate::perception::ground::KnownGround;
use crate::perception::pose::PoseParams;
use crate::sync::queue::DropOldestQueue;
use crate::time::{Duration, Instant};
use crate::wire::can::messages::sensor;
use crate::wire::cola::Framing;
use crate::wire::lms2xx::Baud;

use super::camera::CameraParams;
use super::clock::Clock;
use super::coalesce::Coalescer;
use super::config::{CameraConfig, CameraSource, CanBackendKind, LaserDriver, RunConfig, Trigger};
use super::cycle::CycleParams;
use super::histogram::{Histogram, Quantiles};
use super::pipeline::{
    LaserSpec, Pipeline, PipelineError, PipelineParams, PipelineStorage, VehicleRx,
};
use super::watch::{oldest_seen, LaserWatch};
use crate::decide::corridor::CorridorParams;
use crate::decide::track::TrackParams;

/// A vehicle input handed from the can-io thread to the perception thread.
pub use super::pipeline::VehicleInput;

/// What the perception thread tells the status monitor (applied by the can-io thread).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MonitorEvent {
    /// Valid data from monitored sensor `idx` (`messages::sensor`) at this time (the camera).
    SensorSeen(usize, Instant),
    /// The cycle placed a scan of laser `laser` received at this time; `valid`: it held at
    /// least one valid point (see [`super::watch`]).
    LaserPlaced {
        /// Laser index in the configuration.
        laser: usize,
        /// The scan's receive stamp (the reader thread's).
        at: Instant,
        /// It added a point to the cloud.
        valid: bool,
    },
    /// A cycle finished at this time after this much processing.
    CycleFinished(Instant, Duration),
    /// Input records or points were dropped.
    InputsDropped(u64),
}

/// The figures of the run: the `summary:` line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TaskSummary {
    /// Cycles run.
    pub cycles: u64,
    /// Scans consumed.
    pub scans: u64,
    /// Valid points accumulated from the scans.
    pub points: u64,
    /// Cycles longer than `cycle_ms`.
    pub overruns: u64,
    /// Cycle time p50 (µs).
    pub cycle_p50_us: u64,
    /// Cycle time p99 (µs).
    pub cycle_p99_us: u64,
    /// Longest cycle (µs).
    pub cycle_max_us: u64,
    /// Heap allocations after start-up (any thread).
    pub allocations_after_start: u64,
    /// Frames written to the backend.
    pub can_tx: u64,
    /// Frames dropped on the transmit path.
    pub can_tx_dropped: u64,
    /// Data frames received.
    pub can_rx: u64,
    /// Received vehicle frames that failed the E2E check.
    pub can_rx_e2e_errors: u64,
    /// Cycles with the brake requested.
    pub brake_cycles: u64,
    /// Where the latency goes (not on the `summary:` line; the benchmark prints it).
    pub latency: LatencyReport,
}

/// Where the time from a scan telegram's last byte read to its cycle's CAN frames goes: one
/// sample per telegram (every telegram a cycle placed, also those a cycle served together),
/// from its receive stamp (the reader thread's, after the telegram's last byte was read).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LatencyReport {
    /// Receive stamp → taken from its channel by the perception thread (it waits here while
    /// a cycle runs, and for the poll).
    pub wake: Quantiles,
    /// Taken → placed in its laser's accumulator (pose at its time, mount transform).
    pub place: Quantiles,
    /// Placed → its cycle's step starts (waiting for another laser's scan that is due,
    /// [`super::coalesce`], and placing the batch's other scans).
    pub hold: Quantiles,
    /// Per cycle that served a telegram: step start → frames encoded (detection …
    /// decisions).
    pub step: Quantiles,
    /// Cycle time (placement + step + frames queued), every cycle.
    pub cycle: Quantiles,
    /// Receive stamp → the cycle's frames in the transmit queue.
    pub queued: Quantiles,
    /// Receive stamp → the cycle's frames written to the CAN backend (the can-io thread saw
    /// the transmit queue empty after that cycle's frames were queued; a telegram whose
    /// cycle's frames it found mixed with the next cycle's counts at the later time).
    pub written: Quantiles,
    /// How far each telegram came from when its laser's learnt period said it was due
    /// (absolute; [`super::coalesce`]): the prediction the wait relies on.
    pub due_error: Quantiles,
    /// Cycles that served more than one telegram.
    pub coalesced_cycles: u64,
    /// Cycles whose start waited for another laser's scan that was due.
    pub held_cycles: u64,
    /// Of those, cycles that got the awaited scan before the wait's deadline.
    pub held_served: u64,
    /// Telegrams beyond the per-cycle sample table ([`MAX_SAMPLED`]), placed but not in
    /// the latency figures (counted, not hidden).
    pub unsampled: u64,
    /// Minor page faults of the perception thread in its loop.
    pub minor_faults: u64,
    /// Major page faults of the perception thread in its loop.
    pub major_faults: u64,
    /// Cycles of the perception thread that took at least one page fault.
    pub cycles_with_faults: u64,
}

/// Telegrams one cycle keeps latency samples of (more are counted in
/// [`LatencyReport::unsampled`]).
pub const MAX_SAMPLED: usize = 64;

/// One telegram's latency sample handed to the can-io thread: the cycle that served it and
/// its receive stamp.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct WrittenSample {
    cycle: u64,
    received_at: Instant,
}

impl core::fmt::Display for TaskSummary {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "summary: cycles={} scans={} points={} overruns={} cycle_p50_us={} cycle_p99_us={} cycle_max_us={} allocations_after_start={} can_tx={} can_tx_dropped={} can_rx={} can_rx_e2e_errors={} brake_cycles={}",
            self.cycles,
            self.scans,
            self.points,
            self.overruns,
            self.cycle_p50_us,
            self.cycle_p99_us,
            self.cycle_max_us,
            self.allocations_after_start,
            self.can_tx,
            self.can_tx_dropped,
            self.can_rx,
            self.can_rx_e2e_errors,
            self.brake_cycles
        )
    }
}

/// Why the task could not start.
#[derive(Debug)]
pub enum TaskError {
    /// The CAN backend could not be opened.
    Can(std::io::Error),
    /// A laser driver could not be started (index, reason).
    Laser(usize, &'static str),
    /// A thread could not be spawned.
    Spawn(std::io::Error),
    /// The perception pipeline could not be built.
    Cycle(PipelineError),
    /// The camera could not be started.
    Camera(CameraError),
    /// The camera's intrinsics and mount give no valid projection.
    Calibration,
    /// A thread panicked (a bug: reported, never hidden).
    Panicked(&'static str),
}

impl core::fmt::Display for TaskError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            TaskError::Can(e) => write!(f, "opening the CAN backend: {e}"),
            TaskError::Laser(i, why) => write!(f, "starting laser[{i}]: {why}"),
            TaskError::Spawn(e) => write!(f, "spawning a thread: {e}"),
            TaskError::Cycle(e) => write!(f, "building the perception cycle: {e}"),
            TaskError::Camera(e) => write!(f, "starting the camera: {e}"),
            TaskError::Calibration => f.write_str(
                "the camera's intrinsics and mount give no valid projection (check [camera] fx, fy, hfov_deg, mount)",
            ),
            TaskError::Panicked(t) => write!(f, "the {t} thread panicked"),
        }
    }
}

impl std::error::Error for TaskError {}

/// Counters the threads share (relaxed atomics).
#[derive(Debug, Default)]
struct Shared {
    untrusted: AtomicBool,
    stop_rt: AtomicBool,
    stop_can: AtomicBool,
    rt_ready: AtomicBool,
    cycles: AtomicU64,
    scans: AtomicU64,
    points: AtomicU64,
    overruns: AtomicU64,
    brake_cycles: AtomicU64,
    can_rx: AtomicU64,
    can_rx_e2e_errors: AtomicU64,
    /// The number of the last cycle that placed a scan, stored after its frames and its
    /// [`WrittenSample`]s were queued; `u64::MAX`: none yet.
    last_cycle: AtomicU64,
}

fn open_backend(cfg: &RunConfig) -> Result<Box<dyn CanBackend>, TaskError> {
    let c = &cfg.can;
    Ok(match c.backend {
        CanBackendKind::Slcan => {
            Box::new(Slcan::open_tty(&c.channel, c.tty_baud, c.bitrate).map_err(TaskError::Can)?)
        }
        CanBackendKind::SocketCan => {
            Box::new(SocketCanBackend::open(&c.channel).map_err(TaskError::Can)?)
        }
        CanBackendKind::Candump => {
            let f = std::fs::File::create(&c.channel).map_err(TaskError::Can)?;
            Box::new(CandumpWriter::new(
                std::io::BufWriter::new(f),
                "can0",
                1_700_000_000_000_000,
            ))
        }
    })
}

/// A running laser driver.
enum LaserHandle {
    Cola(ColaDriver),
    Lms(Lms2xxDriver),
}

impl LaserHandle {
    fn stop(self) {
        match self {
            LaserHandle::Cola(d) => d.stop(),
            LaserHandle::Lms(d) => d.stop(),
        }
    }
}

/// The started lasers: handles, their channels and health counters.
type Lasers = (
    Vec<LaserHandle>,
    Vec<Arc<ScanChannel>>,
    Vec<Arc<DriverHealth>>,
);

fn start_lasers(cfg: &RunConfig) -> Result<Lasers, TaskError> {
    let mut handles = Vec::new();
    let mut channels = Vec::new();
    let mut healths = Vec::new();
    for (i, l) in cfg.lasers.iter().enumerate() {
        let ch =
            Arc::new(scan_channel().map_err(|_| TaskError::Laser(i, "scan queue depth is 0"))?);
        let health = Arc::new(DriverHealth::new());
        let h = match l.driver {
            LaserDriver::ColaA | LaserDriver::ColaB => {
                let framing = if l.driver == LaserDriver::ColaA {
                    Framing::A
                } else {
                    Framing::B
                };
                let addr = l.address.ok_or(TaskError::Laser(i, "no address"))?;
                let mut c = ColaConfig::new(addr, framing);
                c.sensor = i as u8;
                c.connect_timeout = std::time::Duration::from_millis(500);
                LaserHandle::Cola(
                    ColaDriver::spawn(c, Arc::clone(&ch), Arc::clone(&health))
                        .map_err(|_| TaskError::Laser(i, "cannot spawn the reader thread"))?,
                )
            }
            LaserDriver::Lms2xx => {
                let dev = l.device.clone().ok_or(TaskError::Laser(i, "no device"))?;
                let mut c = Lms2xxConfig::new(dev);
                c.sensor = i as u8;
                c.baud = match l.baud {
                    9600 => Baud::B9600,
                    19_200 => Baud::B19200,
                    38_400 => Baud::B38400,
                    _ => Baud::B500k,
                };
                LaserHandle::Lms(
                    Lms2xxDriver::spawn(c, Arc::clone(&ch), Arc::clone(&health))
                        .map_err(|_| TaskError::Laser(i, "bad variant or cannot spawn"))?,
                )
            }
        };
        handles.push(h);
        channels.push(ch);
        healths.push(health);
    }
    Ok((handles, channels, healths))
}

/// The monitor parameters for `cfg`: laser 0 is the front laser, the others share the
/// auxiliary slot; all required.
pub fn monitor_params(cfg: &RunConfig) -> MonitorParams {
    let mut p = MonitorParams::default();
    let timeout = Duration::from_millis(i64::from(cfg.task.sensor_timeout_ms));
    p.sensors[sensor::LASER_FRONT] = SensorSpec::required(timeout);
    if cfg.lasers.len() > 1 {
        p.sensors[sensor::LASER_AUX] = SensorSpec::required(timeout);
    }
    if let Some(c) = &cfg.camera {
        // Optional: a lost camera degrades the status, it does not stop the vehicle.
        p.sensors[sensor::CAMERA] =
            SensorSpec::optional(Duration::from_millis(i64::from(c.max_age_ms)));
    }
    p.cycle_deadline = Duration::from_millis(i64::from(cfg.task.cycle_ms));
    p.stall_timeout = Duration::from_millis(i64::from(cfg.task.cycle_ms) * 5 / 2);
    p
}

/// The monitored sensor slot of laser `i`.
pub fn sensor_slot(i: usize) -> usize {
    if i == 0 {
        sensor::LASER_FRONT
    } else {
        sensor::LASER_AUX
    }
}

/// Runs the task until `stop()` returns true (polled every 10 ms), then shuts down and
/// returns the summary. `clock` stamps cycles and heartbeats; the drivers stamp scans with
/// the process monotonic clock, so a live run passes [`super::clock::MonotonicClock`].
///
/// # Errors
/// [`TaskError`] when something cannot start; a panicked thread is reported at the end.
pub fn run(
    cfg: &RunConfig,
    clock: Arc<dyn Clock>,
    stop: &dyn Fn() -> bool,
) -> Result<TaskSummary, TaskError> {
    let logger = super::log::install(cfg.task.log_level);
    let backend = open_backend(cfg)?;
    let shared = Arc::new(Shared {
        last_cycle: AtomicU64::new(u64::MAX),
        ..Shared::default()
    });
    let tx = Arc::new(TxQueue::from_budget());
    let vehicle: Arc<DropOldestQueue<VehicleInput>> = Arc::new(
        DropOldestQueue::new(crate::config::budget::QUEUES_CAN_RX_QUEUE_DEPTH.max(1))
            .map_err(|_| TaskError::Laser(0, "vehicle queue depth is 0"))?,
    );
    let events: Arc<DropOldestQueue<MonitorEvent>> =
        Arc::new(DropOldestQueue::new(256).map_err(|_| TaskError::Laser(0, "event queue"))?);
    let samples: Arc<DropOldestQueue<WrittenSample>> = Arc::new(
        DropOldestQueue::new(8 * MAX_SAMPLED).map_err(|_| TaskError::Laser(0, "sample queue"))?,
    );
    // With `realtime`, the readers run at SCHED_FIFO two below the perception thread: a
    // scan's last byte is read and stamped when it comes, not when the machine's other work
    // lets the reader run (the stamps are the period the cycle's wait predicts from). They
    // inherit the policy of the thread that spawns them.
    let (lasers, channels, healths) = if cfg.task.realtime {
        std::thread::scope(|s| {
            s.spawn(|| {
                let req = super::rt::RtRequest {
                    priority: (cfg.task.priority - 2).max(1),
                    cpu: None,
                    prefault_stack_bytes: 0,
                    lock_memory: false,
                };
                for w in super::rt::enter_realtime(&req) {
                    log::warn!("real time (laser readers): {w}; running without it");
                }
                start_lasers(cfg)
            })
            .join()
            .map_err(|_| TaskError::Panicked("laser start-up"))?
        })?
    } else {
        start_lasers(cfg)?
    };
    // A camera that does not start is a warning, not a failure: the cycle runs without its
    // evidence (vacuous) and the heartbeat reports the optional camera timed out.
    let (camera_driver, camera_feed) = match cfg.camera.as_ref().map(start_camera) {
        Some(Ok((d, f))) => (Some(d), Some(f)),
        Some(Err(e)) => {
            log::warn!("{e}; running without the camera");
            (None, None)
        }
        None => (None, None),
    };

    // ---- can-io thread ----
    let can_thread = {
        let (shared, tx, vehicle, events, clock) = (
            Arc::clone(&shared),
            Arc::clone(&tx),
            Arc::clone(&vehicle),
            Arc::clone(&events),
            Arc::clone(&clock),
        );
        let samples = Arc::clone(&samples);
        let params = monitor_params(cfg);
        let healths = healths.clone();
        let rt_priority = cfg.task.realtime.then_some(cfg.task.priority);
        std::thread::Builder::new()
            .name("can-io".into())
            .spawn(move || {
                can_loop(
                    backend,
                    params,
                    rt_priority,
                    &healths,
                    &shared,
                    &tx,
                    &vehicle,
                    &events,
                    &samples,
                    &*clock,
                )
            })
            .map_err(TaskError::Spawn)?
    };

    // ---- perception thread ----
    let rt_thread = {
        let (shared, tx, vehicle, events, clock) = (
            Arc::clone(&shared),
            Arc::clone(&tx),
            Arc::clone(&vehicle),
            Arc::clone(&events),
            Arc::clone(&clock),
        );
        let samples = Arc::clone(&samples);
        let cfg = cfg.clone();
        let channels = channels.clone();
        let can_io = can_thread.thread().clone();
        std::thread::Builder::new()
            .name("perception".into())
            .stack_size(8 << 20)
            .spawn(move || {
                perception_loop(
                    &cfg,
                    &channels,
                    camera_feed.as_ref(),
                    &shared,
                    &tx,
                    &vehicle,
                    &events,
                    &samples,
                    &*clock,
                    &can_io,
                )
            })
            .map_err(TaskError::Spawn)?
    };

    // ---- log thread ----
    let log_stop = Arc::new(AtomicBool::new(false));
    // Raised once the log thread has written its first records: whatever std sets up lazily
    // on a thread's first write to stderr happens before the allocation counter is armed.
    let log_ready = Arc::new(AtomicBool::new(false));
    let log_thread = {
        let stop = Arc::clone(&log_stop);
        let ready = Arc::clone(&log_ready);
        std::thread::Builder::new()
            .name("log".into())
            .spawn(move || {
                let mut err = std::io::stderr();
                let _ = writeln!(err.lock(), "log thread: started");
                logger.drain(&mut err);
                ready.store(true, Ordering::SeqCst);
                while !stop.load(Ordering::Relaxed) {
                    logger.drain(&mut err);
                    std::thread::sleep(std::time::Duration::from_millis(20));
                }
                logger.drain(&mut err);
                let _ = writeln!(
                    err,
                    "log thread: {} allocations while armed",
                    super::alloc::thread_allocations()
                );
            })
            .map_err(TaskError::Spawn)?
    };

    // Start-up ends when the perception thread has built everything and entered its loop.
    loop {
        let ready = shared.rt_ready.load(Ordering::SeqCst) && log_ready.load(Ordering::SeqCst);
        if ready || rt_thread.is_finished() || log_thread.is_finished() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    let allocs_at_start = super::alloc::allocations();
    super::alloc::arm();
    while !stop() && !rt_thread.is_finished() && !can_thread.is_finished() {
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    let allocations = super::alloc::allocations() - allocs_at_start;
    super::alloc::disarm();

    // ---- shutdown ----
    shared.stop_rt.store(true, Ordering::SeqCst);
    let rt = rt_thread.join();
    shared.stop_can.store(true, Ordering::SeqCst);
    let can = can_thread.join();
    for l in lasers {
        l.stop();
    }
    if let Some(d) = camera_driver {
        if let Err(e) = d.stop() {
            log::warn!("camera reader ended with: {e}");
        }
    }
    log_stop.store(true, Ordering::SeqCst);
    let _ = log_thread.join();
    let (hist, mut latency) = match rt {
        Ok(Ok(h)) => h,
        Ok(Err(e)) => return Err(TaskError::Cycle(e)),
        Err(_) => return Err(TaskError::Panicked("perception")),
    };
    match can {
        Ok(written) => latency.written = written,
        Err(_) => return Err(TaskError::Panicked("can-io")),
    }
    let counts = tx.counts();
    Ok(TaskSummary {
        cycles: shared.cycles.load(Ordering::SeqCst),
        scans: shared.scans.load(Ordering::SeqCst),
        points: shared.points.load(Ordering::SeqCst),
        overruns: shared.overruns.load(Ordering::SeqCst),
        cycle_p50_us: hist.quantile_us(0.5),
        cycle_p99_us: hist.quantile_us(0.99),
        cycle_max_us: hist.max_us(),
        allocations_after_start: allocations,
        can_tx: counts.sent,
        can_tx_dropped: counts.to_tx_counts().dropped,
        can_rx: shared.can_rx.load(Ordering::SeqCst),
        can_rx_e2e_errors: shared.can_rx_e2e_errors.load(Ordering::SeqCst),
        brake_cycles: shared.brake_cycles.load(Ordering::SeqCst),
        latency,
    })
}

#[allow(clippy::too_many_arguments)]
fn can_loop(
    backend: Box<dyn CanBackend>,
    params: MonitorParams,
    rt_priority: Option<i32>,
    lasers: &[Arc<DriverHealth>],
    shared: &Shared,
    tx: &TxQueue,
    vehicle: &DropOldestQueue<VehicleInput>,
    events: &DropOldestQueue<MonitorEvent>,
    samples: &DropOldestQueue<WrittenSample>,
    clock: &dyn Clock,
) -> Quantiles {
    if let Some(p) = rt_priority {
        // Below the perception thread, above everything else: the heartbeat and the frames
        // must not wait for the reader threads or other processes.
        let req = super::rt::RtRequest {
            priority: (p - 1).max(1),
            cpu: None,
            prefault_stack_bytes: 64 * 1024,
            lock_memory: false,
        };
        for w in super::rt::enter_realtime(&req) {
            log::warn!("real time (can-io): {w}; running without it");
        }
    }
    let mut written = Histogram::new();
    let mut written_seq = u64::MAX;
    // A sample of a cycle whose frames may not be written yet, taken from the queue early.
    let mut early: Option<WrittenSample> = None;
    // Records every queued sample of cycles up to `last` as written at `t`.
    let mut record_written = |written: &mut Histogram, last: u64, t: Instant| {
        while let Some(s) = early.take().or_else(|| samples.try_pop()) {
            if s.cycle > last {
                early = Some(s);
                break;
            }
            written.record(t.since(s.received_at).micros);
        }
    };
    let mut monitor = StatusMonitor::new(params, clock.now());
    let mut rx = VehicleRx::new();
    let mut worker = TxWorker::new(backend);
    let mut watch = vec![LaserWatch::new(); lasers.len()];
    let tick = std::time::Duration::from_millis(1);
    let mut stopping = false;
    loop {
        let now = clock.now();
        for _ in 0..64 {
            match worker.backend_mut().try_recv() {
                Ok(Some(RxEvent::Frame(f))) => {
                    shared.can_rx.fetch_add(1, Ordering::Relaxed);
                    let (input, e2e_error) = rx.decode(&f, now, &mut monitor);
                    if let Some(v) = input {
                        vehicle.push(v);
                    }
                    if e2e_error {
                        shared.can_rx_e2e_errors.fetch_add(1, Ordering::Relaxed);
                    }
                }
                Ok(Some(RxEvent::BusError)) => tx.note_bus_error(),
                Ok(Some(RxEvent::Command(_))) => {}
                Ok(None) => break,
                Err(_) => {
                    tx.note_bus_error();
                    break;
                }
            }
        }
        while let Some(e) = events.try_pop() {
            match e {
                MonitorEvent::SensorSeen(i, t) => monitor.sensor_seen(i, t),
                MonitorEvent::LaserPlaced { laser, at, valid } => {
                    if let Some(w) = watch.get_mut(laser) {
                        w.placed(at, valid);
                    }
                }
                MonitorEvent::CycleFinished(t, d) => monitor.cycle_finished(t, d),
                MonitorEvent::InputsDropped(n) => monitor.inputs_dropped(n),
            }
        }
        // Each laser by the reader's stamp of its newest scan (see `runtime::watch`).
        let seen = |i: usize| watch[i].seen(lasers[i].snapshot().last_scan);
        if let Some(t) = (!lasers.is_empty()).then(|| seen(0)).flatten() {
            monitor.sensor_seen(sensor::LASER_FRONT, t);
        }
        if let Some(t) = oldest_seen((1..lasers.len()).map(seen)) {
            monitor.sensor_seen(sensor::LASER_AUX, t);
        }
        monitor.set_tx_counts(tx.counts().to_tx_counts());
        let beat = if stopping {
            Some(monitor.heartbeat_now(now))
        } else {
            monitor.poll(now)
        };
        if let Some((_, frames)) = beat {
            for f in frames {
                tx.push(f);
            }
        }
        shared
            .untrusted
            .store(monitor.output_untrusted(now), Ordering::Relaxed);
        worker.service(tx, now, usize::MAX);
        let last = shared.last_cycle.load(Ordering::Acquire);
        if last != u64::MAX && last != written_seq && tx.is_empty() {
            // Every frame and sample of that cycle was queued before `last` was stored, and
            // the queue is empty now: they are written.
            written_seq = last;
            record_written(&mut written, last, clock.now());
        }
        if stopping {
            // Flush what is left (bounded: a device that never drains cannot hold us).
            let end = std::time::Instant::now() + std::time::Duration::from_millis(200);
            while !tx.is_empty() && std::time::Instant::now() < end {
                worker.service(tx, clock.now(), usize::MAX);
                std::thread::sleep(std::time::Duration::from_micros(200));
            }
            let last = shared.last_cycle.load(Ordering::Acquire);
            if last != u64::MAX && tx.is_empty() {
                record_written(&mut written, last, clock.now());
            }
            return written.quantiles();
        }
        if shared.stop_can.load(Ordering::SeqCst) {
            log::info!(
                "can-io thread: {} allocations while armed",
                super::alloc::thread_allocations()
            );
            stopping = true;
            continue;
        }
        // Woken early by the perception thread when it queued a cycle's frames.
        std::thread::park_timeout(tick);
    }
}

fn log_end(latency: &LatencyReport, pipeline: &Pipeline<'_>) {
    if let Some(c) = pipeline.camera_stats() {
        log::info!(
            "perception thread: camera frames taken {}, refused {} (size or format); water regions unexamined {}, remembered ones forgotten for newer {}",
            c.frames,
            c.refused,
            c.water_regions_dropped,
            c.water_memory_evicted
        );
    }
    log::info!(
        "perception thread: {} allocations while armed; latency scan read -> frames queued: {}",
        super::alloc::thread_allocations(),
        latency.queued
    );
    log::info!(
        "perception thread: wake {}; place {}; hold {}; step {}; page faults {} minor, {} major in {} cycles",
        latency.wake,
        latency.place,
        latency.hold,
        latency.step,
        latency.minor_faults,
        latency.major_faults,
        latency.cycles_with_faults
    );
}

/// The perception thread's camera: the reader's channel and the calibration.
struct CameraFeed {
    channel: Arc<FrameChannel>,
    camera: Camera,
    params: CameraParams,
}

/// The pipeline parameters of `cfg` (lasers with their mount and history, the profile).
pub fn pipeline_params(cfg: &RunConfig) -> PipelineParams {
    let mut corridor = CorridorParams::default();
    match cfg.vehicle.front_bumper_x_m {
        Some(x) => corridor.front_x_m = x,
        None => log::warn!(
            "[vehicle] front_bumper_x_m not given: the brake measures distances from a front bumper {} m ahead of the vehicle origin",
            corridor.front_x_m
        ),
    }
    if let Some(w) = cfg.vehicle.width_m {
        corridor.vehicle_width_m = w;
    }
    let mut detect = DetectConfig::default();
    // The ground the vehicle stands on (`GroundConfig::known_ground`).
    detect.ground.known_ground = Some(KnownGround::vehicle(
        corridor.front_x_m,
        corridor.vehicle_width_m,
    ));
    PipelineParams {
        cycle: CycleParams {
            profile: cfg.task.profile,
            corridor,
            detect,
            brake: cfg.brake,
            track: TrackParams {
                class_alpha: cfg.track.class_alpha,
                ..TrackParams::default()
            },
            ground_memory: cfg.ground.params(),
        },
        lasers: cfg
            .lasers
            .iter()
            .map(|l| LaserSpec {
                mount: l.mount,
                history: Duration::from_millis(i64::from(
                    l.history_ms.unwrap_or(cfg.task.history_ms),
                )),
            })
            .collect(),
        pose: PoseParams::default(),
        camera: None,
    }
}

/// The perception thread: returns the cycle-time histogram.
#[allow(clippy::too_many_arguments)]
fn perception_loop(
    cfg: &RunConfig,
    channels: &[Arc<ScanChannel>],
    camera: Option<&CameraFeed>,
    shared: &Shared,
    tx: &TxQueue,
    vehicle: &DropOldestQueue<VehicleInput>,
    events: &DropOldestQueue<MonitorEvent>,
    samples: &DropOldestQueue<WrittenSample>,
    clock: &dyn Clock,
    can_io: &std::thread::Thread,
) -> Result<(Histogram, LatencyReport), PipelineError> {
    if cfg.task.realtime {
        let req = super::rt::RtRequest {
            priority: cfg.task.priority,
            cpu: cfg.task.cpu,
            ..Default::default()
        };
        for w in super::rt::enter_realtime(&req) {
            log::warn!("real time: {w}; running without it");
        }
    }
    // ---- start-up: everything the loop uses is allocated here ----
    let mut storage = PipelineStorage::new();
    let mut params = pipeline_params(cfg);
    params.camera = camera.map(|c| (c.camera, c.params));
    let mut pipeline = Pipeline::new(params, &mut storage)?;
    let mut hist = Histogram::new();
    // Per telegram: receive stamp → frames queued, and its stages; per cycle: the step.
    let mut lat = LatencyHists {
        queued: Histogram::new(),
        wake: Histogram::new(),
        place: Histogram::new(),
        hold: Histogram::new(),
        step: Histogram::new(),
        due_error: Histogram::new(),
        report: LatencyReport::default(),
    };
    let (minor0, major0) = super::rt::thread_page_faults();
    let mut faults_before = minor0 + major0;
    let report = |hist: &Histogram, lat: &LatencyHists| {
        let (minor, major) = super::rt::thread_page_faults();
        LatencyReport {
            wake: lat.wake.quantiles(),
            place: lat.place.quantiles(),
            hold: lat.hold.quantiles(),
            step: lat.step.quantiles(),
            due_error: lat.due_error.quantiles(),
            cycle: hist.quantiles(),
            queued: lat.queued.quantiles(),
            written: Quantiles::default(),
            minor_faults: minor.saturating_sub(minor0),
            major_faults: major.saturating_sub(major0),
            ..lat.report
        }
    };
    let period = Duration::from_millis(i64::from(cfg.task.cycle_ms));
    let scan_trigger = cfg.task.trigger == Trigger::Scan;
    let mut coalescer = Coalescer::new(
        channels.len(),
        Duration::from_micros(i64::from(cfg.task.coalesce_us)),
    );
    let mut last_seq: Vec<Option<u64>> = vec![None; channels.len()];
    // The telegrams the next cycle serves: receive stamp and when each was placed.
    let mut batch = [(Instant::default(), Instant::default()); MAX_SAMPLED];
    let mut next = clock.now().add(period);
    shared.rt_ready.store(true, Ordering::SeqCst);
    // ---- the loop: no allocation from here on ----
    while !shared.stop_rt.load(Ordering::SeqCst) {
        // Wait for the tick, or (trigger = scan) for a batch of scans, placing every scan
        // as it is taken from its channel.
        let mut n_batch = 0usize;
        let mut in_batch = 0u32;
        let mut newest = None::<Instant>;
        let mut dropped = 0u64;
        let mut placing = Duration::default();
        let mut ready = None::<Instant>;
        // The batch's lasers when it began to wait for another laser's due scan.
        let mut held = None::<u32>;
        let start = loop {
            if shared.stop_rt.load(Ordering::SeqCst) {
                let r = report(&hist, &lat);
                log_end(&r, &pipeline);
                return Ok((hist, r));
            }
            while let Some(v) = vehicle.try_pop() {
                pipeline.on_vehicle(v);
            }
            for (i, ch) in channels.iter().enumerate() {
                while let Some(rec) = ch.try_recv() {
                    let taken = clock.now();
                    if let Some(prev) = last_seq[i] {
                        dropped += rec.sequence.saturating_sub(prev + 1);
                    }
                    last_seq[i] = Some(rec.sequence);
                    let t = rec.received_at;
                    if let Some(e) = coalescer.observe(i, t) {
                        lat.due_error.record(e.micros.abs());
                    }
                    let s = pipeline.on_scan(i, &rec, t);
                    ch.release(rec);
                    shared.scans.fetch_add(1, Ordering::Relaxed);
                    shared
                        .points
                        .fetch_add(u64::from(s.added), Ordering::Relaxed);
                    events.push(MonitorEvent::LaserPlaced {
                        laser: i,
                        at: t,
                        valid: s.added > 0,
                    });
                    newest = Some(newest.map_or(t, |n: Instant| n.max(t)));
                    in_batch |= 1 << i.min(31);
                    let placed = clock.now();
                    placing.micros += placed.since(taken).micros;
                    lat.wake.record(taken.since(t).micros);
                    lat.place.record(placed.since(taken).micros);
                    match batch.get_mut(n_batch) {
                        Some(slot) => {
                            *slot = (t, placed);
                            n_batch += 1;
                        }
                        None => lat.report.unsampled += 1,
                    }
                }
            }
            let now = clock.now();
            if now >= next {
                break now;
            }
            let mut wait_until = now.add(Duration::from_micros(if scan_trigger {
                200
            } else {
                2_000
            }));
            if scan_trigger && newest.is_some() {
                let r = *ready.get_or_insert(now);
                match coalescer.hold_until(in_batch, r, now) {
                    None => break now,
                    Some(deadline) => {
                        held = Some(held.unwrap_or(in_batch));
                        wait_until = deadline.min(now.add(Duration::from_micros(50)));
                    }
                }
            }
            clock.sleep_until(wait_until.min(next));
        };
        if let Some(before) = held {
            lat.report.held_cycles += 1;
            lat.report.held_served += u64::from(in_batch != before);
        }
        lat.report.coalesced_cycles += u64::from(n_batch > 1);
        for &(_, placed) in &batch[..n_batch] {
            lat.hold.record(start.since(placed).micros);
        }
        while let Some(v) = vehicle.try_pop() {
            pipeline.on_vehicle(v);
        }
        if let Some(c) = camera {
            // Only the newest frame matters: older ones go straight back to the pool.
            let mut latest = None;
            while let Some(f) = c.channel.try_recv() {
                if let Some(old) = latest.replace(f) {
                    c.channel.release(old);
                }
            }
            if let Some(f) = latest {
                if pipeline.on_camera(&f, f.received_at) {
                    events.push(MonitorEvent::SensorSeen(sensor::CAMERA, f.received_at));
                }
                c.channel.release(f);
            }
        }
        let now = clock.now();
        let report = pipeline.step(now, shared.untrusted.load(Ordering::Relaxed));
        let stepped = clock.now();
        dropped += report.dropped();
        for f in pipeline.frames() {
            tx.push(*f);
        }
        let end = clock.now();
        let cycle_no = shared.cycles.load(Ordering::Relaxed);
        if newest.is_some() {
            for &(t, _) in &batch[..n_batch] {
                lat.queued.record(end.since(t).micros);
                samples.push(WrittenSample {
                    cycle: cycle_no,
                    received_at: t,
                });
            }
            shared.last_cycle.store(cycle_no, Ordering::Release);
            lat.step.record(stepped.since(now).micros);
        }
        // Lock-free wake-up (a futex word): the frames go out now, not at the next tick.
        can_io.unpark();
        let took = Duration::from_micros(end.since(start).micros + placing.micros);
        hist.record(took.micros);
        coalescer.cycle_done(took);
        let (minor, major) = super::rt::thread_page_faults();
        if minor + major > faults_before {
            lat.report.cycles_with_faults += 1;
            faults_before = minor + major;
        }
        if took > period {
            shared.overruns.fetch_add(1, Ordering::Relaxed);
        }
        if dropped > 0 {
            events.push(MonitorEvent::InputsDropped(dropped));
        }
        events.push(MonitorEvent::CycleFinished(end, took));
        shared.cycles.fetch_add(1, Ordering::Relaxed);
        shared.brake_cycles.fetch_add(
            u64::from(report.cycle.result.brake.request),
            Ordering::Relaxed,
        );
        next = next.add(period);
        if next < end {
            // Overran by more than a period: skip the missed ticks rather than bursting.
            next = end.add(period);
        }
    }
    let r = report(&hist, &lat);
    log_end(&r, &pipeline);
    Ok((hist, r))
}

/// The perception thread's latency histograms and counters.
struct LatencyHists {
    queued: Histogram,
    wake: Histogram,
    place: Histogram,
    hold: Histogram,
    step: Histogram,
    due_error: Histogram,
    /// The counters (its quantiles are filled at the end).
    report: LatencyReport,
}

/// Starts the camera reader of `cfg`: a V4L2 device or a frame file (paced in real time),
/// its frames into a drop-oldest slot channel, and the calibration from the intrinsics and
/// mount.
///
/// # Errors
/// The source does not open, the calibration is degenerate, the thread cannot start.
fn start_camera(cfg: &CameraConfig) -> Result<(CameraDriver, CameraFeed), TaskError> {
    let channel = Arc::new(frame_channel().map_err(|_| TaskError::Camera(CameraError::TooLarge))?);
    let health = Arc::new(DriverHealth::new());
    let (driver, geometry) = match &cfg.source {
        CameraSource::File(f) => {
            let src = FileFrameSource::open(std::path::Path::new(f), Pacing::RealTime, cfg.looping)
                .map_err(TaskError::Camera)?;
            let g = src.geometry();
            (
                CameraDriver::spawn(src, Arc::clone(&channel), health, 10)
                    .map_err(TaskError::Camera)?,
                g,
            )
        }
        CameraSource::Device(d) => {
            let v = V4l2Config {
                width: cfg.width,
                height: cfg.height,
                fps: cfg.fps,
                ..V4l2Config::default()
            };
            let src = V4l2Source::open(std::path::Path::new(d), &v).map_err(TaskError::Camera)?;
            let g = src.geometry();
            (
                CameraDriver::spawn(src, Arc::clone(&channel), health, 10)
                    .map_err(TaskError::Camera)?,
                g,
            )
        }
    };
    let [fx, fy, cx, cy] = cfg.intrinsics_for(geometry.width, geometry.height);
    let m = &cfg.mount;
    let camera = Camera::from_mount(
        fx,
        fy,
        cx,
        cy,
        [m.x_m, m.y_m, m.z_m].map(f64::from),
        [m.roll_deg, m.pitch_deg, m.yaw_deg].map(f64::from),
        u32::from(geometry.width),
        u32::from(geometry.height),
    )
    .map_err(|_| TaskError::Calibration)?;
    let params = CameraParams {
        max_age: Duration::from_millis(i64::from(cfg.max_age_ms)),
        ..CameraParams::default()
    };
    Ok((
        driver,
        CameraFeed {
            channel,
            camera,
            params,
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::decide::corridor::BrakeParams;

    const CONFIG: &str = r#"
[[laser]]
driver = "cola-b"
address = "127.0.0.1:2112"

[can]
backend = "candump"
channel = "/tmp/x.log"

[vehicle]
front_bumper_x_m = 3.6
width_m = 1.9
"#;

    /// The file's vehicle, brake and track keys reach the cycle's parameters, and the ground
    /// the vehicle stands on is its footprint.
    #[test]
    fn the_configured_vehicle_brake_and_track_reach_the_cycle() {
        let plain = pipeline_params(&RunConfig::parse(CONFIG).unwrap()).cycle;
        assert_eq!(plain.brake, BrakeParams::default());
        assert_eq!(plain.track.class_alpha, TrackParams::default().class_alpha);
        assert_eq!(plain.corridor.front_x_m, 3.6);
        assert_eq!(
            plain.detect.ground.known_ground,
            Some(KnownGround::vehicle(3.6, 1.9))
        );
        let text = format!(
            "{CONFIG}\n[brake]\nstop_gap_m = 2.5\nemergency_shortfall_mps2 = -1\n[track]\nclass_alpha = 1.0\n"
        );
        let set = pipeline_params(&RunConfig::parse(&text).unwrap()).cycle;
        assert_eq!(set.brake.stop_gap_m, 2.5);
        assert_eq!(set.brake.emergency_shortfall_mps2, None);
        assert_eq!(set.track.class_alpha, 1.0);
        assert_eq!(set.track.gate_m, plain.track.gate_m);
        assert_eq!(
            plain.ground_memory,
            Some(crate::perception::ground::memory::GroundMemoryParams::default())
        );
        let off = pipeline_params(
            &RunConfig::parse(&format!("{CONFIG}\n[ground]\nmemory = false\n")).unwrap(),
        )
        .cycle;
        assert_eq!(off.ground_memory, None);
    }
}
