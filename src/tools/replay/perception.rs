//! What the replay drives: the perception task seen through a narrow interface — scans,
//! vehicle frames and camera frames in (with the replay's clock), one cycle at a time out
//! (its CAN frames).
//!
//! [`Perception`] is the seam between the replay's front end (scenario, byte paths, clock,
//! golden log) and the runtime. [`TaskPerception`] implements it with the vehicle task's own
//! per-cycle body, [`crate::runtime::pipeline::Pipeline`] — the same accumulation (each scan
//! placed with its laser's mount and the pose filter's pose at its time), pose filter,
//! camera stage and cycle as `runtime::task`'s perception thread, and the same vehicle-frame
//! decoding ([`VehicleRx`]). Only the thread topology differs: the live task runs the status
//! monitor on its CAN thread, the replay runs it here beside the pipeline, in one thread on
//! the replay's clock.

use anyhow::anyhow;

use crate::config::Roi;
use crate::decide::corridor::{frames_per_cycle, BrakeParams, CorridorParams, MAX_OBSTACLES};
use crate::decide::status::{MonitorParams, SensorSpec, StatusMonitor, TxCounts};
use crate::decide::track::{Detection, TrackParams};
use crate::io::camera::Frame as CameraFrame;
use crate::io::record::ScanRecord;
use crate::nn::Profile;
use crate::perception::accumulate::Mount;
use crate::perception::camera::registration::Camera;
use crate::perception::detect::DetectConfig;
use crate::perception::ground::memory::GroundMemoryParams;
use crate::perception::ground::KnownGround;
use crate::perception::pose::PoseParams;
use crate::point::Point;
use crate::runtime::camera::{CameraParams, CameraStats};
use crate::runtime::cycle::CycleParams;
use crate::runtime::pipeline::{
    LaserSpec, Pipeline, PipelineParams, PipelineStorage, StepReport, VehicleRx,
};
use crate::time::{Duration, Instant};
use crate::tools::scenario::{LaserDriver, Manifest};
use crate::tools::sim;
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
    fn on_camera(&mut self, frame: &CameraFrame, at: Instant);
    /// What the transmit path has dropped so far (for the heartbeat).
    fn set_tx_counts(&mut self, counts: TxCounts);
    /// Runs one cycle at `now`; returns the frames to send (obstacle list, brake, corridor,
    /// and any heartbeat due).
    fn cycle(&mut self, now: Instant) -> &[CanFrame];
}

/// What the last cycle saw, for pictures: the points it ran on and the obstacles it found
/// (vehicle frame).
pub struct Snapshot<'a> {
    /// The accumulated points.
    pub points: &'a [Point],
    /// The obstacles with their class decision.
    pub detections: &'a [Detection],
}

/// How long a laser's points stay in the cloud: a pushbroom (LMS2xx) the sweep it builds
/// up, a scanner that gives 3-D at once (CoLa devices) about one revolution.
pub fn history_of(driver: LaserDriver) -> Duration {
    Duration::from_millis(if driver == LaserDriver::Lms2xx {
        1500
    } else {
        80
    })
}

fn mount_of(m: &sim::Mount) -> Mount {
    Mount {
        x_m: m.x,
        y_m: m.y,
        z_m: m.z,
        roll_deg: m.roll,
        pitch_deg: m.pitch,
        yaw_deg: m.yaw,
    }
}

/// The calibration of the scenario's camera: the simulator's pinhole (focal length from the
/// horizontal field of view, pixel centres at `i + 0.5`) at its mount.
///
/// # Errors
/// A degenerate field of view or size.
pub fn scenario_camera(c: &crate::tools::scenario::CameraSpec) -> anyhow::Result<Camera> {
    let (w, h) = (f64::from(c.width), f64::from(c.height));
    let f = (w / 2.0) / (f64::from(c.hfov_deg).to_radians() / 2.0).tan();
    let m = &c.mount;
    Camera::from_mount(
        f,
        f,
        w / 2.0 - 0.5,
        h / 2.0 - 0.5,
        [m.x, m.y, m.z].map(f64::from),
        [m.roll, m.pitch, m.yaw].map(f64::from),
        u32::from(c.width),
        u32::from(c.height),
    )
    .map_err(|e| anyhow!("camera calibration: {e}"))
}

/// The vehicle task's pipeline with the status monitor beside it (see the module
/// documentation).
pub struct TaskPerception {
    pipeline: Pipeline<'static>,
    rx: VehicleRx,
    monitor: StatusMonitor,
    frames: Vec<CanFrame>,
    n_frames: usize,
    last: Option<StepReport>,
}

impl TaskPerception {
    /// The task for scenario manifest `m`: its lasers (mounts, histories), profile and, when
    /// `camera_evidence` is set and the scenario has a camera, the camera stage. The region
    /// of interest is the replay's (vehicle frame x 0–25 m, |y| ≤ 6 m).
    ///
    /// # Errors
    /// A detector configuration the budget cannot hold, a classifier that does not load, a
    /// camera the budget cannot hold.
    pub fn from_manifest(
        m: &Manifest,
        profile: Profile,
        camera_evidence: bool,
        class_alpha: Option<f32>,
        emergency_shortfall: Option<f32>,
        known_ground: bool,
        ground_memory: bool,
    ) -> anyhow::Result<Self> {
        let lasers: Vec<LaserSpec> = m
            .lasers
            .iter()
            .map(|l| LaserSpec {
                mount: mount_of(&l.mount),
                history: history_of(l.driver),
            })
            .collect();
        let camera = match (&m.camera, camera_evidence) {
            (Some(c), true) => Some((scenario_camera(c)?, CameraParams::default())),
            _ => None,
        };
        // The pipeline keeps references into its storage for its whole life: leak it once at
        // start-up (one storage per replay).
        let storage: &'static mut PipelineStorage = Box::leak(Box::new(PipelineStorage::new()));
        let mut detect = DetectConfig {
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
        // The brake measures distances from the simulated vehicle's front bumper.
        let corridor = CorridorParams {
            front_x_m: m.vehicle.front_overhang_m,
            ..CorridorParams::default()
        };
        // The ground the vehicle stands on (`GroundConfig::known_ground`).
        if known_ground {
            detect.ground.known_ground = Some(KnownGround::vehicle(
                corridor.front_x_m,
                corridor.vehicle_width_m,
            ));
        }
        let params = PipelineParams {
            cycle: CycleParams {
                detect,
                profile,
                corridor,
                brake: BrakeParams {
                    emergency_shortfall_mps2: match emergency_shortfall {
                        None => BrakeParams::default().emergency_shortfall_mps2,
                        Some(m) if m < 0.0 => None,
                        Some(m) => Some(m),
                    },
                    ..BrakeParams::default()
                },
                track: TrackParams {
                    class_alpha: class_alpha.unwrap_or(TrackParams::default().class_alpha),
                    ..TrackParams::default()
                },
                ground_memory: ground_memory.then(GroundMemoryParams::default),
            },
            lasers: lasers.clone(),
            pose: PoseParams::default(),
            camera,
        };
        let pipeline = Pipeline::new(params, storage).map_err(|e| anyhow!("pipeline: {e}"))?;
        let mut mp = MonitorParams::default();
        let timeout = |l: &LaserSpec| Duration::from_micros(l.history.micros.min(100_000) + 50_000);
        if let Some(l) = lasers.first() {
            mp.sensors[sensor::LASER_FRONT] = SensorSpec::required(timeout(l));
        }
        if let Some(l) = lasers.get(1) {
            mp.sensors[sensor::LASER_AUX] = SensorSpec::required(timeout(l));
        }
        if m.camera.is_some() {
            mp.sensors[sensor::CAMERA] = SensorSpec::optional(Duration::from_millis(600));
        }
        Ok(Self {
            pipeline,
            rx: VehicleRx::new(),
            monitor: StatusMonitor::new(mp, Instant::from_micros(0)),
            frames: vec![
                CanFrame::new_standard8(0, [0; 8]).map_err(|e| anyhow!("{e:?}"))?;
                frames_per_cycle(MAX_OBSTACLES) + 2
            ],
            n_frames: 0,
            last: None,
        })
    }

    /// The last cycle's points and obstacles.
    pub fn snapshot(&self) -> Snapshot<'_> {
        Snapshot {
            points: self.pipeline.points(),
            detections: self.pipeline.detections(),
        }
    }

    /// The camera stage's figures of the last cycle (zero without a camera).
    pub fn camera_stats(&self) -> CameraStats {
        self.last.map(|r| r.camera).unwrap_or_default()
    }
}

impl Perception for TaskPerception {
    fn on_scan(&mut self, laser: usize, rec: &ScanRecord, at: Instant) {
        let s = self.pipeline.on_scan(laser, rec, at);
        // A laser that delivers no valid point is not seen: it becomes a time-out fault.
        if s.added > 0 {
            let slot = if laser == 0 {
                sensor::LASER_FRONT
            } else {
                sensor::LASER_AUX
            };
            self.monitor.sensor_seen(slot, at);
        }
    }

    fn on_vehicle_frame(&mut self, frame: &CanFrame, at: Instant) {
        if let (Some(v), _) = self.rx.decode(frame, at, &mut self.monitor) {
            self.pipeline.on_vehicle(v);
        }
    }

    fn on_camera(&mut self, frame: &CameraFrame, at: Instant) {
        // Seen by the monitor whether or not the cycle uses the camera's evidence.
        self.monitor.sensor_seen(sensor::CAMERA, at);
        self.pipeline.on_camera(frame, at);
    }

    fn set_tx_counts(&mut self, counts: TxCounts) {
        self.monitor.set_tx_counts(counts);
    }

    fn cycle(&mut self, now: Instant) -> &[CanFrame] {
        let untrusted = self.monitor.output_untrusted(now);
        let report = self.pipeline.step(now, untrusted);
        self.last = Some(report);
        let out = self.pipeline.frames();
        let sent = out.len().min(self.frames.len());
        self.frames[..sent].copy_from_slice(&out[..sent]);
        if report.cycle.result.frames == 0 && sent == 0 {
            self.monitor.set_internal_fault(true);
        }
        if report.dropped() > 0 {
            self.monitor.inputs_dropped(report.dropped());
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
