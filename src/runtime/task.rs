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
//! - **Perception thread**: runs [`super::cycle::Cycle`] on a fixed `cycle_ms` tick (or as
//!   soon as a scan arrives with `trigger = "scan"`), never waits on I/O. Each cycle drains
//!   the scan channels into the accumulator (each scan placed with its laser's mount and the
//!   pose filter's pose at its receive time), renders the history into the vehicle frame at
//!   the cycle's time, runs the cycle and hands its frames to the [`TxQueue`]. When no scan
//!   came the cloud ages (points older than `history_ms` expire) and the laser's health is
//!   not refreshed: a silent or blind laser (no valid point) becomes a sensor time-out in the
//!   heartbeat after `sensor_timeout_ms`.
//! - **can-io thread**: owns the backend; every millisecond it receives (`VEH_Motion`
//!   through the monitor's E2E check, `VEH_Imu` and `VEH_GnssPos` through their own),
//!   applies the perception thread's [`MonitorEvent`]s to the [`StatusMonitor`], sends the
//!   heartbeat when due (its own timer: it keeps coming when the cycle stalls), publishes
//!   "untrusted" in an atomic for the next cycle and drains the transmit queue.
//! - No lock is shared between the perception thread and any other thread.
//!
//! Shutdown ([`run`] returns when `stop()` says so): the perception thread ends its cycle,
//! the can-io thread sends a final heartbeat and flushes the queue, drivers stop, the log is
//! drained, and the [`TaskSummary`] is returned.

use std::io::Write as _;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

use crate::decide::status::{MonitorParams, SensorSpec, StatusMonitor};
use crate::decide::track::EgoMotion;
use crate::io::can::candump::CandumpWriter;
use crate::io::can::slcan::Slcan;
use crate::io::can::socketcan::SocketCanBackend;
use crate::io::can::{CanBackend, RxEvent, TxQueue, TxWorker};
use crate::io::cola_tcp::{ColaConfig, ColaDriver};
use crate::io::health::DriverHealth;
use crate::io::lms2xx_serial::{Lms2xxConfig, Lms2xxDriver};
use crate::io::record::{scan_channel, ScanChannel};
use crate::perception::accumulate::{Accumulator, MountTransform, WorldPoint};
use crate::perception::detect::DetectorStorage;
use crate::perception::pose::{PoseFilter, PoseParams};
use crate::point::{Frame, Point};
use crate::sync::queue::DropOldestQueue;
use crate::time::{Duration, Instant};
use crate::wire::can::e2e::{E2eReceiver, E2eStatus};
use crate::wire::can::messages::{self, sensor, GnssFix, VehGnssPos, VehImu};
use crate::wire::can::{CanFrame, CanId};
use crate::wire::cola::Framing;
use crate::wire::lms2xx::Baud;

use super::clock::Clock;
use super::config::{CanBackendKind, LaserDriver, RunConfig, Trigger};
use super::cycle::{Cycle, CycleInput, CycleParams};
use super::histogram::Histogram;

/// A vehicle input handed from the can-io thread to the perception thread.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VehicleInput {
    /// `VEH_Motion` (a signal the vehicle marks invalid is `None`).
    Motion {
        /// Receive time.
        at: Instant,
        /// Speed (m/s).
        speed_mps: Option<f32>,
        /// Yaw rate (rad/s).
        yaw_rate_rps: Option<f32>,
    },
    /// `VEH_Imu` yaw rate.
    Imu {
        /// Receive time.
        at: Instant,
        /// Yaw rate (rad/s).
        yaw_rate_rps: f32,
    },
    /// `VEH_GnssPos` with a fix.
    Gnss {
        /// Receive time.
        at: Instant,
        /// East (m).
        east_m: f64,
        /// North (m).
        north_m: f64,
    },
}

/// What the perception thread tells the status monitor (applied by the can-io thread).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MonitorEvent {
    /// Valid points from monitored sensor `idx` (`messages::sensor`) at this time.
    SensorSeen(usize, Instant),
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
    /// The perception cycle could not be built.
    Cycle(super::cycle::CycleError),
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
    let shared = Arc::new(Shared::default());
    let tx = Arc::new(TxQueue::from_budget());
    let vehicle: Arc<DropOldestQueue<VehicleInput>> = Arc::new(
        DropOldestQueue::new(crate::config::budget::QUEUES_CAN_RX_QUEUE_DEPTH.max(1))
            .map_err(|_| TaskError::Laser(0, "vehicle queue depth is 0"))?,
    );
    let events: Arc<DropOldestQueue<MonitorEvent>> =
        Arc::new(DropOldestQueue::new(256).map_err(|_| TaskError::Laser(0, "event queue"))?);
    let (lasers, channels, _healths) = start_lasers(cfg)?;
    if let Some(cam) = &cfg.camera {
        log::warn!(
            "camera {:?} configured but not used: camera evidence is not wired into the live cycle yet",
            cam
        );
    }

    // ---- can-io thread ----
    let can_thread = {
        let (shared, tx, vehicle, events, clock) = (
            Arc::clone(&shared),
            Arc::clone(&tx),
            Arc::clone(&vehicle),
            Arc::clone(&events),
            Arc::clone(&clock),
        );
        let params = monitor_params(cfg);
        std::thread::Builder::new()
            .name("can-io".into())
            .spawn(move || can_loop(backend, params, &shared, &tx, &vehicle, &events, &*clock))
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
        let cfg = cfg.clone();
        let channels = channels.clone();
        std::thread::Builder::new()
            .name("perception".into())
            .stack_size(8 << 20)
            .spawn(move || {
                perception_loop(&cfg, &channels, &shared, &tx, &vehicle, &events, &*clock)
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
    log_stop.store(true, Ordering::SeqCst);
    let _ = log_thread.join();
    let hist = match rt {
        Ok(Ok(h)) => h,
        Ok(Err(e)) => return Err(TaskError::Cycle(e)),
        Err(_) => return Err(TaskError::Panicked("perception")),
    };
    if can.is_err() {
        return Err(TaskError::Panicked("can-io"));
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
    })
}

#[allow(clippy::too_many_arguments)]
fn can_loop(
    backend: Box<dyn CanBackend>,
    params: MonitorParams,
    shared: &Shared,
    tx: &TxQueue,
    vehicle: &DropOldestQueue<VehicleInput>,
    events: &DropOldestQueue<MonitorEvent>,
    clock: &dyn Clock,
) {
    let mut monitor = StatusMonitor::new(params, clock.now());
    let mut imu_rx = E2eReceiver::new(2);
    let mut gnss_rx = E2eReceiver::new(2);
    let mut worker = TxWorker::new(backend);
    let tick = std::time::Duration::from_millis(1);
    let mut stopping = false;
    loop {
        let now = clock.now();
        for _ in 0..64 {
            match worker.backend_mut().try_recv() {
                Ok(Some(RxEvent::Frame(f))) => {
                    shared.can_rx.fetch_add(1, Ordering::Relaxed);
                    on_vehicle_frame(
                        &f,
                        now,
                        &mut monitor,
                        &mut imu_rx,
                        &mut gnss_rx,
                        shared,
                        vehicle,
                    );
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
                MonitorEvent::CycleFinished(t, d) => monitor.cycle_finished(t, d),
                MonitorEvent::InputsDropped(n) => monitor.inputs_dropped(n),
            }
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
        if stopping {
            // Flush what is left (bounded: a device that never drains cannot hold us).
            let end = std::time::Instant::now() + std::time::Duration::from_millis(200);
            while !tx.is_empty() && std::time::Instant::now() < end {
                worker.service(tx, clock.now(), usize::MAX);
                std::thread::sleep(std::time::Duration::from_micros(200));
            }
            break;
        }
        if shared.stop_can.load(Ordering::SeqCst) {
            log::info!(
                "can-io thread: {} allocations while armed",
                super::alloc::thread_allocations()
            );
            stopping = true;
            continue;
        }
        std::thread::sleep(tick);
    }
}

fn on_vehicle_frame(
    f: &CanFrame,
    now: Instant,
    monitor: &mut StatusMonitor,
    imu_rx: &mut E2eReceiver,
    gnss_rx: &mut E2eReceiver,
    shared: &Shared,
    vehicle: &DropOldestQueue<VehicleInput>,
) {
    let id = f.id();
    if id == CanId::Standard(messages::VEH_MOTION.id) {
        let before = monitor.diag().rx_e2e_errors;
        if let Some(m) = monitor.vehicle_frame(now, f) {
            vehicle.push(VehicleInput::Motion {
                at: now,
                speed_mps: m.speed_valid.then_some(m.speed_mps),
                yaw_rate_rps: m.yaw_rate_valid.then_some(m.yaw_rate_rps),
            });
        }
        if monitor.diag().rx_e2e_errors > before {
            shared.can_rx_e2e_errors.fetch_add(1, Ordering::Relaxed);
        }
    } else if id == CanId::Standard(messages::VEH_IMU.id) {
        match messages::decode::<VehImu>(f) {
            Ok((m, c)) if e2e_ok(imu_rx.observe(c)) => {
                if m.valid {
                    vehicle.push(VehicleInput::Imu {
                        at: now,
                        yaw_rate_rps: m.yaw_rate_rps,
                    });
                }
            }
            _ => {
                shared.can_rx_e2e_errors.fetch_add(1, Ordering::Relaxed);
            }
        }
    } else if id == CanId::Standard(messages::VEH_GNSS_POS.id) {
        match messages::decode::<VehGnssPos>(f) {
            Ok((m, c)) if e2e_ok(gnss_rx.observe(c)) => {
                if !matches!(m.fix_type, GnssFix::NoFix | GnssFix::Unknown(_)) {
                    vehicle.push(VehicleInput::Gnss {
                        at: now,
                        east_m: m.east_m,
                        north_m: m.north_m,
                    });
                }
            }
            _ => {
                shared.can_rx_e2e_errors.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

fn e2e_ok(s: E2eStatus) -> bool {
    matches!(
        s,
        E2eStatus::Ok | E2eStatus::Initial | E2eStatus::OkSomeLost(_)
    )
}

fn log_end(latency: &Histogram) {
    log::info!(
        "perception thread: {} allocations while armed; latency scan read -> frames queued over {} cycles: p50 {} us, p99 {} us, max {} us",
        super::alloc::thread_allocations(),
        latency.count(),
        latency.quantile_us(0.5),
        latency.quantile_us(0.99),
        latency.max_us()
    );
}

/// The perception thread: returns the cycle-time histogram.
fn perception_loop(
    cfg: &RunConfig,
    channels: &[Arc<ScanChannel>],
    shared: &Shared,
    tx: &TxQueue,
    vehicle: &DropOldestQueue<VehicleInput>,
    events: &DropOldestQueue<MonitorEvent>,
    clock: &dyn Clock,
) -> Result<Histogram, super::cycle::CycleError> {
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
    let mut storage = DetectorStorage::new();
    let params = CycleParams {
        profile: cfg.task.profile,
        ..Default::default()
    };
    let mut cycle = Cycle::new(params, &mut storage)?;
    let mut ring = vec![WorldPoint::default(); crate::config::budget::ACCUMULATE_MAX_POINTS]
        .into_boxed_slice();
    let mut acc = Accumulator::new(&mut ring);
    let mut cloud =
        vec![Point::default(); crate::config::budget::FRAME_MAX_POINTS].into_boxed_slice();
    let mounts: Vec<MountTransform> = cfg
        .lasers
        .iter()
        .map(|l| MountTransform::new(&l.mount))
        .collect();
    let mut pose = PoseFilter::new(PoseParams::default());
    let mut hist = Histogram::new();
    // Latency from the newest scan's last byte read (its receive stamp) to the cycle's
    // frames in the transmit queue.
    let mut latency = Histogram::new();
    let period = Duration::from_millis(i64::from(cfg.task.cycle_ms));
    let history = Duration::from_millis(i64::from(cfg.task.history_ms));
    let mut last_seq: Vec<Option<u64>> = vec![None; channels.len()];
    let mut next = clock.now().add(period);
    shared.rt_ready.store(true, Ordering::SeqCst);
    // ---- the loop: no allocation from here on ----
    while !shared.stop_rt.load(Ordering::SeqCst) {
        // Wait for the tick (or, with trigger = scan, for a scan).
        loop {
            if shared.stop_rt.load(Ordering::SeqCst) {
                log_end(&latency);
                return Ok(hist);
            }
            let now = clock.now();
            if now >= next {
                break;
            }
            if cfg.task.trigger == Trigger::Scan && channels.iter().any(|c| c.has_pending()) {
                break;
            }
            let wait = next
                .since(now)
                .micros
                .min(if cfg.task.trigger == Trigger::Scan {
                    200
                } else {
                    2_000
                });
            clock.sleep_until(now.add(Duration::from_micros(wait)));
        }
        let start = clock.now();
        while let Some(v) = vehicle.try_pop() {
            match v {
                VehicleInput::Motion {
                    at,
                    speed_mps,
                    yaw_rate_rps,
                } => pose.motion(at, speed_mps, yaw_rate_rps),
                VehicleInput::Imu { at, yaw_rate_rps } => pose.imu_yaw_rate(at, yaw_rate_rps),
                VehicleInput::Gnss {
                    at,
                    east_m,
                    north_m,
                } => pose.gnss(at, east_m, north_m),
            }
        }
        let mut newest = None::<Instant>;
        let mut dropped = 0u64;
        for (i, ch) in channels.iter().enumerate() {
            while let Some(rec) = ch.try_recv() {
                if let Some(prev) = last_seq[i] {
                    dropped += rec.sequence.saturating_sub(prev + 1);
                }
                last_seq[i] = Some(rec.sequence);
                let t = rec.received_at;
                let mount = mounts.get(usize::from(rec.sensor)).unwrap_or(&mounts[i]);
                let s = acc.add_scan(&rec.scan, mount, pose.pose_at(t), t);
                shared.scans.fetch_add(1, Ordering::Relaxed);
                shared
                    .points
                    .fetch_add(u64::from(s.added), Ordering::Relaxed);
                if s.added > 0 {
                    events.push(MonitorEvent::SensorSeen(sensor_slot(i), t));
                }
                newest = Some(newest.map_or(t, |n: Instant| n.max(t)));
                ch.release(rec);
            }
        }
        let now = clock.now();
        pose.predict_to(now);
        let mut frame = Frame::new(&mut cloud);
        let r = acc.render(pose.pose(), now, history, &mut frame);
        if r.overflow > 0 {
            dropped += u64::from(r.overflow);
        }
        let (v, w) = pose.rates();
        let report = cycle.run(&CycleInput {
            now,
            points: frame.points(),
            ego: EgoMotion {
                speed_mps: v,
                yaw_rate_rps: w,
            },
            untrusted: shared.untrusted.load(Ordering::Relaxed),
        });
        dropped += u64::from(report.truncated_points) + u64::from(report.detections_dropped);
        for f in cycle.frames() {
            tx.push(*f);
        }
        let end = clock.now();
        let took = end.since(start);
        hist.record(took.micros);
        if let Some(t) = newest {
            latency.record(end.since(t).micros);
        }
        if took > period {
            shared.overruns.fetch_add(1, Ordering::Relaxed);
        }
        if dropped > 0 {
            events.push(MonitorEvent::InputsDropped(dropped));
        }
        events.push(MonitorEvent::CycleFinished(end, took));
        shared.cycles.fetch_add(1, Ordering::Relaxed);
        shared
            .brake_cycles
            .fetch_add(u64::from(report.result.brake.request), Ordering::Relaxed);
        next = next.add(period);
        if next < end {
            // Overran by more than a period: skip the missed ticks rather than bursting.
            next = end.add(period);
        }
    }
    log_end(&latency);
    Ok(hist)
}
