//! The per-cycle body of the vehicle task, one copy for the live task ([`super::task`]) and
//! the hardware-in-the-loop replay (`tools::replay::perception`): scans, vehicle inputs and
//! camera frames go in with their timestamps, [`Pipeline::step`] runs one cycle at a time and
//! yields its CAN frames.
//!
//! ```text
//!  on_scan(laser, scan, t) ──▶ accumulator of that laser (mount + pose filter's pose at t)
//!  on_vehicle(input)       ──▶ pose filter (speed / yaw rate, IMU yaw rate, GNSS)
//!  on_camera(frame)        ──▶ newest frame slot (runtime::camera)
//!  step(now)               ──▶ pose predicted to now → every accumulator rendered into the
//!                              vehicle frame at now (each with its laser's history) →
//!                              runtime::cycle (detect → classify, with the camera's evidence
//!                              → track → decide) → frames
//! ```
//!
//! Each laser has its own accumulator (an equal share of `memory.toml [accumulate]
//! max_points`) and its own history: a pushbroom keeps the sweep it builds up, a multi-layer
//! scanner about one revolution. The status monitor is not here: the live task runs it on
//! its CAN thread, the replay beside the pipeline; both feed it from what the methods return.
//!
//! Promises: no clock read (every time comes in), no I/O, no wait, and no allocation after
//! [`Pipeline::new`]; everything is sized there from `memory.toml`.

use crate::config::budget;
use crate::decide::status::StatusMonitor;
use crate::decide::track::{Detection, EgoMotion};
use crate::io::camera::Frame as CameraFrame;
use crate::io::record::ScanRecord;
use crate::perception::accumulate::{Accumulator, AddStats, Mount, MountTransform, WorldPoint};
use crate::perception::camera::registration::Camera;
use crate::perception::detect::DetectorStorage;
use crate::perception::pose::{PoseFilter, PoseParams};
use crate::point::{Frame, Point};
use crate::time::{Duration, Instant};
use crate::wire::can::e2e::{E2eReceiver, E2eStatus};
use crate::wire::can::messages::{self, GnssFix, VehGnssPos, VehImu};
use crate::wire::can::{CanFrame, CanId};

use super::camera::{CameraParams, CameraStage, CameraStats, WaterMap};
use super::cycle::{Cycle, CycleError, CycleInput, CycleParams, CycleReport};
use super::water_memory::{cell_is_dry, WaterMemory, DRY_CELL_SHARE};
use crate::decide::track::Clip;
use crate::wire::can::messages::ObjectClass;
use crate::wire::scan::{flags, ANGLE_UNITS_PER_DEG};

/// Most lasers one pipeline takes (the configuration allows 8).
pub const MAX_LASERS: usize = 8;

/// A vehicle input for the pose filter.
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

/// Decodes the vehicle's frames into [`VehicleInput`]s: `VEH_Motion` through the status
/// monitor's E2E and plausibility check, `VEH_Imu` and `VEH_GnssPos` through their own E2E
/// receivers. One copy for the live task's CAN thread and the replay.
#[derive(Debug, Clone)]
pub struct VehicleRx {
    imu: E2eReceiver,
    gnss: E2eReceiver,
}

impl Default for VehicleRx {
    fn default() -> Self {
        Self::new()
    }
}

fn e2e_ok(s: E2eStatus) -> bool {
    matches!(
        s,
        E2eStatus::Ok | E2eStatus::Initial | E2eStatus::OkSomeLost(_)
    )
}

impl VehicleRx {
    /// Receivers that tolerate up to two lost frames.
    pub fn new() -> Self {
        Self {
            imu: E2eReceiver::new(2),
            gnss: E2eReceiver::new(2),
        }
    }

    /// Decodes `f` received at `now`. Returns the input for the pose filter (if any) and
    /// whether the frame failed its E2E check (counted by the caller). Frames of other
    /// identifiers give `(None, false)`.
    pub fn decode(
        &mut self,
        f: &CanFrame,
        now: Instant,
        monitor: &mut StatusMonitor,
    ) -> (Option<VehicleInput>, bool) {
        let id = f.id();
        if id == CanId::Standard(messages::VEH_MOTION.id) {
            let before = monitor.diag().rx_e2e_errors;
            let input = monitor.vehicle_frame(now, f).map(|m| VehicleInput::Motion {
                at: now,
                speed_mps: m.speed_valid.then_some(m.speed_mps),
                yaw_rate_rps: m.yaw_rate_valid.then_some(m.yaw_rate_rps),
            });
            (input, monitor.diag().rx_e2e_errors > before)
        } else if id == CanId::Standard(messages::VEH_IMU.id) {
            match messages::decode::<VehImu>(f) {
                Ok((m, c)) if e2e_ok(self.imu.observe(c)) => (
                    m.valid.then_some(VehicleInput::Imu {
                        at: now,
                        yaw_rate_rps: m.yaw_rate_rps,
                    }),
                    false,
                ),
                _ => (None, true),
            }
        } else if id == CanId::Standard(messages::VEH_GNSS_POS.id) {
            match messages::decode::<VehGnssPos>(f) {
                Ok((m, c)) if e2e_ok(self.gnss.observe(c)) => (
                    (!matches!(m.fix_type, GnssFix::NoFix | GnssFix::Unknown(_))).then_some(
                        VehicleInput::Gnss {
                            at: now,
                            east_m: m.east_m,
                            north_m: m.north_m,
                        },
                    ),
                    false,
                ),
                _ => (None, true),
            }
        } else {
            (None, false)
        }
    }
}

/// One laser of the pipeline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaserSpec {
    /// Pose of the scanner in the vehicle frame.
    pub mount: Mount,
    /// How long its points stay in the cloud.
    pub history: Duration,
}

/// Everything a pipeline is built from.
#[derive(Debug, Clone)]
pub struct PipelineParams {
    /// The cycle (detection, classifier profile, tracking, decisions).
    pub cycle: CycleParams,
    /// The lasers, in sensor order (at most [`MAX_LASERS`]).
    pub lasers: Vec<LaserSpec>,
    /// The pose filter.
    pub pose: PoseParams,
    /// The camera, if one is fitted.
    pub camera: Option<(Camera, CameraParams)>,
}

/// Why a pipeline could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PipelineError {
    /// The cycle could not be built.
    Cycle(CycleError),
    /// No laser, or more than [`MAX_LASERS`].
    Lasers,
    /// The camera's image is larger than `memory.toml [camera]` / `[camera_model]` allow.
    CameraTooLarge,
}

impl core::fmt::Display for PipelineError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            PipelineError::Cycle(e) => write!(f, "{e}"),
            PipelineError::Lasers => write!(f, "a pipeline takes 1 to {MAX_LASERS} lasers"),
            PipelineError::CameraTooLarge => f.write_str(
                "camera image larger than memory.toml [camera] max_width x max_height or [camera_model] max_pixels",
            ),
        }
    }
}

impl core::error::Error for PipelineError {}

/// The large buffers a pipeline borrows (the detector's grids and the accumulator rings),
/// allocated once by [`PipelineStorage::new`].
pub struct PipelineStorage {
    detector: DetectorStorage,
    ring: Box<[WorldPoint]>,
}

impl PipelineStorage {
    /// Allocates the detector storage and `memory.toml [accumulate] max_points` world points.
    pub fn new() -> Self {
        Self {
            detector: DetectorStorage::new(),
            ring: vec![WorldPoint::default(); budget::ACCUMULATE_MAX_POINTS].into_boxed_slice(),
        }
    }
}

impl Default for PipelineStorage {
    fn default() -> Self {
        Self::new()
    }
}

/// What one [`Pipeline::step`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// The cycle's report.
    pub cycle: CycleReport,
    /// Points in the rendered cloud.
    pub points: u32,
    /// Points the cloud buffer could not hold (`memory.toml [frame] max_points`), dropped.
    pub overflow: u32,
    /// The camera's part of the cycle.
    pub camera: CameraStats,
}

impl StepReport {
    /// Points or records this cycle lost (for the monitor's input-drop count).
    pub fn dropped(&self) -> u64 {
        u64::from(self.overflow)
            + u64::from(self.cycle.truncated_points)
            + u64::from(self.cycle.detections_dropped)
    }
}

struct LaserState<'a> {
    acc: Accumulator<'a>,
    mount: MountTransform,
    history: Duration,
}

/// The per-cycle body of the vehicle task (see the module documentation).
pub struct Pipeline<'a> {
    lasers: Vec<LaserState<'a>>,
    pose: PoseFilter,
    cycle: Cycle<'a>,
    cloud: Box<[Point]>,
    n_points: usize,
    camera: Option<Box<CameraStage>>,
    water: Option<Box<WaterState<'a>>>,
    overwritten: u64,
}

/// The no-return beams (with a camera): where each laser's invalid downward beams would
/// have met the ground, kept like the points, and the map the water rule reads.
struct WaterState<'a> {
    voids: Accumulator<'a>,
    scratch: Box<[Point]>,
    cloud: Box<[Point]>,
    map: WaterMap,
    history: Duration,
    detections: [Detection; MAX_WATER],
    /// Confirmed regions held on the ground after their no-return beams expired.
    memory: WaterMemory,
}

/// Most water obstacles reported per cycle.
pub const MAX_WATER: usize = budget::WATER_MAX_REGIONS;

/// Ground returns for the water map: points within this height of z = 0 (m).
const GROUND_BAND_M: f32 = 0.3;

/// The ground points (vehicle frame) where `scan`'s invalid downward beams would have met
/// z = 0, into `out`; returns how many. Only beams whose ground point lies within the
/// farthest valid return of the same scan count (the scanner showed it measures that far),
/// so a range-limited mode (an LMS2xx in 8 m mode) or a beam that would meet the ground
/// beyond the device's reach is no evidence of water.
fn void_points(scan: &crate::wire::scan::Scan, mount: &MountTransform, out: &mut [Point]) -> usize {
    let ranges = scan.ranges_mm(0);
    let angles = scan.angles();
    let fl = scan.flags();
    let e = f32::from(scan.header.layer_angle_cdeg) * 0.01 * core::f32::consts::PI / 180.0;
    let (se, ce) = libm::sincosf(e);
    let o = mount.apply([0.0; 3]);
    let scale = if scan.header.range_scale.is_finite() && scan.header.range_scale > 0.0 {
        scan.header.range_scale
    } else {
        1.0
    };
    let reach = ranges
        .iter()
        .enumerate()
        .filter(|&(i, _)| fl.get(i).is_none_or(|f| f & flags::INVALID == 0))
        .map(|(_, &r)| r)
        .max()
        .unwrap_or(0) as f32
        * 0.001
        * scale;
    let mut n = 0;
    for (i, &r_mm) in ranges.iter().enumerate() {
        let bad = fl.get(i).is_some_and(|f| f & flags::INVALID != 0);
        if r_mm != 0 && !bad {
            continue;
        }
        let a = angles.get(i).copied().unwrap_or(0) as f32 / ANGLE_UNITS_PER_DEG as f32;
        let phi = (a - 90.0) * core::f32::consts::PI / 180.0;
        let (sp, cp) = libm::sincosf(phi);
        let p = mount.apply([ce * cp, ce * sp, se]);
        let d = [p[0] - o[0], p[1] - o[1], p[2] - o[2]];
        if !(d[2] < -0.02 && o[2] > 0.0) {
            continue;
        }
        let t = -o[2] / d[2];
        if !(t.is_finite() && t <= reach) {
            continue;
        }
        let Some(slot) = out.get_mut(n) else { break };
        *slot = Point::new(o[0] + t * d[0], o[1] + t * d[1], 0.0, 0.0);
        n += 1;
    }
    n
}

impl<'a> Pipeline<'a> {
    /// A pipeline on `storage`; everything else is allocated here.
    ///
    /// # Errors
    /// [`PipelineError`] when the cycle cannot be built, the laser count is out of range or
    /// the camera image exceeds the budget.
    pub fn new(
        params: PipelineParams,
        storage: &'a mut PipelineStorage,
    ) -> Result<Self, PipelineError> {
        let n = params.lasers.len();
        if n == 0 || n > MAX_LASERS {
            return Err(PipelineError::Lasers);
        }
        let PipelineStorage { detector, ring } = storage;
        let cycle = Cycle::new(params.cycle, detector).map_err(PipelineError::Cycle)?;
        // With a camera, an eighth of the accumulation budget keeps the no-return beams.
        let (ring, water) = if params.camera.is_some() {
            let nv = ring.len() / 8;
            let (voids, rest) = ring.split_at_mut(nv);
            let history = params
                .lasers
                .iter()
                .map(|l| l.history)
                .max()
                .unwrap_or(Duration::from_millis(1000));
            let blank = Detection::default();
            let w = WaterState {
                voids: Accumulator::new(voids),
                scratch: vec![Point::default(); budget::SCAN_MAX_SCAN_POINTS].into_boxed_slice(),
                cloud: vec![Point::default(); nv].into_boxed_slice(),
                map: WaterMap::new(),
                history,
                detections: [blank; MAX_WATER],
                memory: WaterMemory::new(),
            };
            (rest, Some(Box::new(w)))
        } else {
            (&mut ring[..], None)
        };
        let share = ring.len() / n;
        let lasers = ring
            .chunks_mut(share.max(1))
            .take(n)
            .zip(&params.lasers)
            .map(|(r, l)| LaserState {
                acc: Accumulator::new(r),
                mount: MountTransform::new(&l.mount),
                history: l.history,
            })
            .collect();
        let camera = match params.camera {
            Some((cam, p)) => Some(Box::new(
                CameraStage::new(cam, p, params.cycle.profile)
                    .ok_or(PipelineError::CameraTooLarge)?,
            )),
            None => None,
        };
        Ok(Self {
            lasers,
            pose: PoseFilter::new(params.pose),
            cycle,
            cloud: vec![Point::default(); budget::FRAME_MAX_POINTS].into_boxed_slice(),
            n_points: 0,
            camera,
            water,
            overwritten: 0,
        })
    }

    /// Places the scan of laser `laser` taken at `at` (its receive time on the task's
    /// clock) with the laser's mount and the pose filter's pose at `at`. A scan of an
    /// unknown laser adds nothing. The caller refreshes the laser's health only when
    /// `added > 0` (a blind laser becomes a time-out).
    pub fn on_scan(&mut self, laser: usize, rec: &ScanRecord, at: Instant) -> AddStats {
        let pose = self.pose.pose_at(at);
        let Some(l) = self.lasers.get_mut(laser) else {
            return AddStats::default();
        };
        let s = l.acc.add_scan(&rec.scan, &l.mount, pose, at);
        self.overwritten += u64::from(s.overwritten);
        if let Some(w) = self.water.as_deref_mut() {
            let k = void_points(&rec.scan, &l.mount, &mut w.scratch);
            w.voids.add_vehicle_points(&w.scratch[..k], pose, at);
        }
        s
    }

    /// Adds points already in the vehicle frame at `at` to laser `laser`'s history (a
    /// replayed cloud, a test), placed with the pose filter's pose at `at`.
    pub fn on_vehicle_points(&mut self, laser: usize, points: &[Point], at: Instant) -> AddStats {
        let pose = self.pose.pose_at(at);
        let Some(l) = self.lasers.get_mut(laser) else {
            return AddStats::default();
        };
        let s = l.acc.add_vehicle_points(points, pose, at);
        self.overwritten += u64::from(s.overwritten);
        s
    }

    /// A vehicle input for the pose filter.
    pub fn on_vehicle(&mut self, v: VehicleInput) {
        match v {
            VehicleInput::Motion {
                at,
                speed_mps,
                yaw_rate_rps,
            } => self.pose.motion(at, speed_mps, yaw_rate_rps),
            VehicleInput::Imu { at, yaw_rate_rps } => self.pose.imu_yaw_rate(at, yaw_rate_rps),
            VehicleInput::Gnss {
                at,
                east_m,
                north_m,
            } => self.pose.gnss(at, east_m, north_m),
        }
    }

    /// A camera frame captured at `at` (task clock): it becomes the newest frame the next
    /// cycles project their obstacles into. Without a camera configured, or for a frame of
    /// another size than the calibration's, nothing happens (returns false; counted).
    pub fn on_camera(&mut self, frame: &CameraFrame, at: Instant) -> bool {
        match self.camera.as_mut() {
            Some(c) => c.take_frame(frame, at),
            None => false,
        }
    }

    /// Runs one cycle at `now`; `untrusted` marks the output degraded (status not Ok). The
    /// frames are [`Pipeline::frames`] until the next call.
    pub fn step(&mut self, now: Instant, untrusted: bool) -> StepReport {
        self.pose.predict_to(now);
        let pose = self.pose.pose();
        let mut n = 0usize;
        let mut overflow = 0u32;
        for l in &self.lasers {
            let mut frame = Frame::new(&mut self.cloud[n..]);
            let r = l.acc.render(pose, now, l.history, &mut frame);
            n += r.points as usize;
            overflow += r.overflow;
        }
        self.n_points = n;
        let (v, w) = self.pose.rates();
        let input = CycleInput {
            now,
            points: &self.cloud[..n],
            ego: EgoMotion {
                speed_mps: v,
                yaw_rate_rps: w,
            },
            pose: Some(pose),
            untrusted,
        };
        let mut camera = CameraStats::default();
        let report = match self.camera.as_deref_mut() {
            Some(c) => {
                c.begin(now, &self.pose);
                let mut nw = 0;
                if let Some(w) = self.water.as_deref_mut() {
                    let roi = self.cycle.detector().config().roi;
                    w.map.reset(roi.x_min, roi.x_max, roi.y_min, roi.y_max);
                    for p in input.points {
                        if p.z.abs() < GROUND_BAND_M {
                            w.map.add_valid(p.x, p.y);
                        }
                    }
                    let mut f = Frame::new(&mut w.cloud);
                    w.voids.render(pose, now, w.history, &mut f);
                    for p in f.points() {
                        w.map.add_void(p.x, p.y);
                    }
                    // The regions first (the map labels its cells), then the camera on each.
                    let mut regions = [None; MAX_WATER];
                    let (mut nr, mut lost) = (0, 0u64);
                    w.map.regions(|r| match regions.get_mut(nr) {
                        Some(slot) => {
                            *slot = Some(r);
                            nr += 1;
                        }
                        None => lost += 1,
                    });
                    c.count_water_dropped(lost);
                    let dets = &mut w.detections;
                    for r in regions.iter().flatten() {
                        if let Some((bel, pl)) = c.water(r, &w.map) {
                            dets[nw] = Detection {
                                x: 0.5 * (r.x_min + r.x_max),
                                y: 0.5 * (r.y_min + r.y_max),
                                z: 0.0,
                                length: r.x_max - r.x_min,
                                width: r.y_max - r.y_min,
                                height: 0.05,
                                yaw: 0.0,
                                class: ObjectClass::Water.raw(),
                                bel,
                                pl,
                                points: r.voids,
                                clip: Clip::None,
                                completion: [0.0; 2],
                            };
                            nw += 1;
                        }
                    }
                    // Water seen before and not contradicted stays where it was seen.
                    let map = &w.map;
                    nw = w.memory.cycle(now, pose, 0.0, dets, nw, |d| {
                        let (mut cells, mut dry) = (0u32, 0u32);
                        map.cells_in_box((d.x, d.y), (d.length, d.width, d.yaw), |valid, void| {
                            cells += 1;
                            dry += u32::from(cell_is_dry(valid, void));
                        });
                        cells > 0 && dry as f32 >= DRY_CELL_SHARE * cells as f32
                    });
                    camera.water = nw as u32;
                    let m = w.memory.stats();
                    camera.water_held = m.held;
                    camera.water_memory_evicted = m.evicted + m.refused;
                }
                let extra = match self.water.as_deref() {
                    Some(w) => &w.detections[..nw],
                    None => &[],
                };
                let r = self.cycle.run_with_camera(&input, Some(c), extra);
                let water = camera.water;
                camera = c.stats();
                camera.water = water;
                r
            }
            None => self.cycle.run(&input),
        };
        StepReport {
            cycle: report,
            points: n as u32,
            overflow,
            camera,
        }
    }

    /// The frames of the last cycle: brake request, steering corridor, obstacle list.
    pub fn frames(&self) -> &[CanFrame] {
        self.cycle.frames()
    }

    /// The cloud the last cycle ran on (vehicle frame at its time).
    pub fn points(&self) -> &[Point] {
        &self.cloud[..self.n_points]
    }

    /// The detections the last cycle handed to the tracker.
    pub fn detections(&self) -> &[Detection] {
        self.cycle.detections()
    }

    /// The cycle (tracks, detector statistics).
    pub fn cycle(&self) -> &Cycle<'a> {
        &self.cycle
    }

    /// The pose filter.
    pub fn pose(&self) -> &PoseFilter {
        &self.pose
    }

    /// Oldest accumulated points overwritten because a laser's ring was full, so far.
    pub fn overwritten(&self) -> u64 {
        self.overwritten
    }

    /// The camera stage's figures (`None` without a camera).
    pub fn camera_stats(&self) -> Option<CameraStats> {
        self.camera.as_ref().map(|c| c.stats())
    }

    /// True when a camera is configured.
    pub fn has_camera(&self) -> bool {
        self.camera.is_some()
    }
}
