//! What the replay drives: the perception task seen through a narrow interface — scans,
//! vehicle frames and camera frames in (with the replay's clock), one cycle at a time out
//! (its CAN frames).
//!
//! [`Perception`] is the seam between the replay's front end (scenario, byte paths, clock,
//! golden log) and the runtime. [`InterimCycle`] implements it with the vehicle task's one
//! perception cycle ([`crate::runtime::cycle::Cycle`]: detection, classification, tracking,
//! decisions, frames) and `decide::status` for the heartbeat. Its glue is still interim: a
//! plain scan accumulator (every valid point placed with its laser's mount and the odometry
//! pose at its scan time, kept for `history_ms`, re-expressed in the vehicle frame at each
//! cycle) and a dead-reckoned pose, where `runtime::task`'s perception loop uses
//! `perception::accumulate` and the pose filter.

use crate::config::Roi;
use crate::decide::corridor::{frames_per_cycle, MAX_OBSTACLES};
use crate::decide::status::{MonitorParams, SensorSpec, StatusMonitor, TxCounts};
use crate::decide::track::{Detection, EgoMotion};
use crate::io::record::ScanRecord;
use crate::nn::Profile;
use crate::perception::detect::{DetectConfig, DetectorStorage};
use crate::point::Point;
use crate::runtime::cycle::{detection_of, Cycle, CycleInput, CycleParams};
use crate::time::{Duration, Instant};
use crate::tools::sim::Mount;
use crate::wire::can::messages::sensor;
use crate::wire::can::CanFrame;

/// The perception task as the replay drives it. No method may block or allocate after
/// construction.
pub trait Perception {
    /// A scan from laser `laser`, received at `at` (replay clock).
    fn on_scan(&mut self, laser: usize, rec: &ScanRecord, at: Instant);
    /// A frame received from the vehicle bus at `at`.
    fn on_vehicle_frame(&mut self, frame: &CanFrame, at: Instant);
    /// A camera frame captured at `at`.
    fn on_camera(&mut self, at: Instant);
    /// What the transmit path has dropped so far (for the heartbeat).
    fn set_tx_counts(&mut self, counts: TxCounts);
    /// Runs one cycle at `now`; returns the frames to send (obstacle list, brake, corridor,
    /// and any heartbeat due).
    fn cycle(&mut self, now: Instant) -> &[CanFrame];
}

/// Largest number of points kept in the accumulator.
pub const HISTORY_POINTS: usize = 60_000;

#[derive(Clone, Copy, Default)]
struct WorldPoint {
    x: f32,
    y: f32,
    z: f32,
    r: f32,
    /// Expiry time (µs).
    t_us: i64,
}

#[derive(Clone, Copy, Default)]
struct Pose2 {
    x: f32,
    y: f32,
    yaw: f32,
    t_us: i64,
    speed: f32,
    yaw_rate: f32,
}

impl Pose2 {
    fn advance(&mut self, t_us: i64) {
        let dt = (t_us - self.t_us).max(0) as f32 * 1e-6;
        let yaw_mid = self.yaw + 0.5 * self.yaw_rate * dt;
        self.x += self.speed * dt * yaw_mid.cos();
        self.y += self.speed * dt * yaw_mid.sin();
        self.yaw += self.yaw_rate * dt;
        self.t_us = self.t_us.max(t_us);
    }
}

/// Laser mount and history of one laser.
#[derive(Debug, Clone, Copy)]
pub struct LaserMount {
    /// Mount in the vehicle frame.
    pub mount: Mount,
    /// How long its points are kept (ms): a multi-layer scanner one revolution, a pushbroom
    /// the sweep it builds up.
    pub history_ms: u32,
}

/// The interim cycle (see the module documentation).
pub struct InterimCycle {
    mounts: Vec<LaserMount>,
    rot: Vec<[[f32; 3]; 3]>,
    history: Vec<WorldPoint>,
    head: usize,
    len: usize,
    points: Vec<Point>,
    pose: Pose2,
    cycle: Cycle<'static>,
    profile: Profile,
    frames: Vec<CanFrame>,
    n_frames: usize,
    detections: Vec<Detection>,
    monitor: StatusMonitor,
    laser_points: Vec<u32>,
    last_points: usize,
    last_detections: usize,
}

/// What the last cycle saw, for pictures: the points it ran on and the obstacles it found
/// (vehicle frame).
pub struct Snapshot<'a> {
    /// The accumulated points.
    pub points: &'a [Point],
    /// The obstacles with their class decision.
    pub detections: &'a [Detection],
}

fn rotation(m: &Mount) -> [[f32; 3]; 3] {
    let col = |d: [f32; 3]| m.rotate(d);
    let (a, b, c) = (
        col([1.0, 0.0, 0.0]),
        col([0.0, 1.0, 0.0]),
        col([0.0, 0.0, 1.0]),
    );
    [[a[0], b[0], c[0]], [a[1], b[1], c[1]], [a[2], b[2], c[2]]]
}

impl InterimCycle {
    /// A cycle for these lasers and class profile, with a camera or not.
    ///
    /// # Errors
    /// A detector configuration the budget cannot hold, a classifier that does not load.
    pub fn new(mounts: Vec<LaserMount>, profile: Profile, camera: bool) -> anyhow::Result<Self> {
        // The detector keeps references into its storage for its whole life: leak it once at
        // start-up (one storage per replay process run).
        let storage: &'static mut DetectorStorage = Box::leak(Box::new(DetectorStorage::new()));
        let cfg = DetectConfig {
            roi: Roi {
                x_min: 0.0,
                x_max: 25.0,
                y_min: -6.0,
                y_max: 6.0,
                z_min: -3.2,
                z_max: 3.2,
            },
            ..DetectConfig::default()
        };
        let cycle = Cycle::new(
            CycleParams {
                detect: cfg,
                profile,
                ..CycleParams::default()
            },
            storage,
        )
        .map_err(|e| anyhow::anyhow!("cycle: {e:?}"))?;
        let mut params = MonitorParams::default();
        let period = |l: &LaserMount| Duration::from_millis(i64::from(l.history_ms.min(100)) + 50);
        if let Some(l) = mounts.first() {
            params.sensors[sensor::LASER_FRONT] = SensorSpec::required(period(l));
        }
        if let Some(l) = mounts.get(1) {
            params.sensors[sensor::LASER_AUX] = SensorSpec::required(period(l));
        }
        if camera {
            params.sensors[sensor::CAMERA] = SensorSpec::optional(Duration::from_millis(600));
        }
        let rot = mounts.iter().map(|l| rotation(&l.mount)).collect();
        Ok(Self {
            laser_points: vec![0; mounts.len()],
            mounts,
            rot,
            history: vec![WorldPoint::default(); HISTORY_POINTS],
            head: 0,
            len: 0,
            points: vec![Point::default(); crate::config::budget::FRAME_MAX_POINTS],
            pose: Pose2::default(),
            cycle,
            profile,
            frames: vec![
                CanFrame::new_standard8(0, [0; 8]).map_err(|e| anyhow::anyhow!("{e:?}"))?;
                frames_per_cycle(MAX_OBSTACLES) + 2
            ],
            n_frames: 0,
            detections: vec![Detection::default(); crate::config::budget::OBSTACLES_MAX_OBSTACLES],
            monitor: StatusMonitor::new(params, Instant::from_micros(0)),
            last_points: 0,
            last_detections: 0,
        })
    }
}

impl InterimCycle {
    /// The last cycle's points and obstacles.
    pub fn snapshot(&self) -> Snapshot<'_> {
        Snapshot {
            points: &self.points[..self.last_points],
            detections: &self.detections[..self.last_detections],
        }
    }
}

impl Perception for InterimCycle {
    fn on_scan(&mut self, laser: usize, rec: &ScanRecord, at: Instant) {
        let (Some(m), Some(r)) = (self.mounts.get(laser), self.rot.get(laser)) else {
            return;
        };
        let mut pose = self.pose;
        pose.advance(at.micros);
        let (s, c) = pose.yaw.sin_cos();
        let mut valid = 0u32;
        for i in 0..rec.scan.len() {
            let Some(p) = rec.scan.point(0, i) else {
                continue;
            };
            let v = [
                r[0][0] * p.x + r[0][1] * p.y + r[0][2] * p.z + m.mount.x,
                r[1][0] * p.x + r[1][1] * p.y + r[1][2] * p.z + m.mount.y,
                r[2][0] * p.x + r[2][1] * p.y + r[2][2] * p.z + m.mount.z,
            ];
            if !(v[0].is_finite() && v[1].is_finite() && v[2].is_finite()) {
                continue;
            }
            valid += 1;
            let w = WorldPoint {
                x: pose.x + c * v[0] - s * v[1],
                y: pose.y + s * v[0] + c * v[1],
                z: v[2],
                r: p.reflectance,
                // Expiry time.
                t_us: at.micros + i64::from(m.history_ms) * 1000,
            };
            let at_ = (self.head + self.len) % self.history.len();
            self.history[at_] = w;
            if self.len < self.history.len() {
                self.len += 1;
            } else {
                self.head = (self.head + 1) % self.history.len();
            }
        }
        if let Some(n) = self.laser_points.get_mut(laser) {
            *n = n.saturating_add(valid);
        }
        // A laser that delivers no valid point is not seen: it becomes a time-out fault.
        if valid > 0 {
            let slot = if laser == 0 {
                sensor::LASER_FRONT
            } else {
                sensor::LASER_AUX
            };
            self.monitor.sensor_seen(slot, at);
        }
    }

    fn on_vehicle_frame(&mut self, frame: &CanFrame, at: Instant) {
        // Only VEH_Motion feeds the pose and the vehicle input's E2E check.
        if frame.id().raw() != u32::from(crate::wire::can::messages::VEH_MOTION.id) {
            return;
        }
        if let Some(m) = self.monitor.vehicle_frame(at, frame) {
            self.pose.advance(at.micros);
            self.pose.speed = if m.speed_valid {
                m.speed_mps
            } else {
                self.pose.speed
            };
            self.pose.yaw_rate = if m.yaw_rate_valid {
                m.yaw_rate_rps
            } else {
                0.0
            };
        }
    }

    fn on_camera(&mut self, at: Instant) {
        self.monitor.sensor_seen(sensor::CAMERA, at);
    }

    fn set_tx_counts(&mut self, counts: TxCounts) {
        self.monitor.set_tx_counts(counts);
    }

    fn cycle(&mut self, now: Instant) -> &[CanFrame] {
        self.pose.advance(now.micros);
        // Expire from the head; points of a laser with a shorter history further in are
        // skipped below.
        let now_us = now.micros;
        while self.len > 0 && self.history[self.head].t_us < now_us {
            self.head = (self.head + 1) % self.history.len();
            self.len -= 1;
        }
        let (s, c) = self.pose.yaw.sin_cos();
        let mut n = 0;
        for k in 0..self.len {
            let w = self.history[(self.head + k) % self.history.len()];
            if w.t_us < now_us {
                continue;
            }
            let (dx, dy) = (w.x - self.pose.x, w.y - self.pose.y);
            if let Some(p) = self.points.get_mut(n) {
                *p = Point::new(c * dx + s * dy, -s * dx + c * dy, w.z, w.r);
                n += 1;
            }
        }
        let untrusted = self.monitor.output_untrusted(now);
        let report = self.cycle.run(&CycleInput {
            now,
            points: &self.points[..n],
            ego: EgoMotion {
                speed_mps: self.pose.speed,
                yaw_rate_rps: self.pose.yaw_rate,
            },
            untrusted,
        });
        // For pictures: the kept obstacles of this cycle as detections.
        let roi = self.cycle.detector().config().roi;
        let edge = self.cycle.detector().config().cell_m;
        let mut nd = 0;
        for o in self
            .cycle
            .detector()
            .obstacles()
            .iter()
            .filter(|o| o.verdict.keep)
        {
            let Some(slot) = self.detections.get_mut(nd) else {
                break;
            };
            *slot = detection_of(o, &roi, edge, self.profile);
            nd += 1;
        }
        self.last_points = n;
        self.last_detections = nd;
        let sent = self.cycle.frames().len().min(self.frames.len());
        self.frames[..sent].copy_from_slice(&self.cycle.frames()[..sent]);
        if report.result.frames == 0 && sent == 0 {
            self.monitor.set_internal_fault(true);
        }
        self.monitor.cycle_finished(now, Duration::from_micros(0));
        self.n_frames = sent;
        if let Some((_, beat)) = self.monitor.poll(now) {
            for f in beat {
                if let Some(slot) = self.frames.get_mut(self.n_frames) {
                    *slot = f;
                    self.n_frames += 1;
                }
            }
        }
        &self.frames[..self.n_frames]
    }
}
