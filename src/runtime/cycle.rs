//! One perception cycle: points in the vehicle frame → detection → classification →
//! tracking → corridor, brake and steering decisions → CAN frames.
//!
//! This is the only copy of the cycle: the live task ([`super::task`]), the embedded-scene
//! replay (`ugv-perception run` with no argument), the benchmarks and the tests all call
//! [`Cycle::run`]. It reads no clock (the caller passes the cycle's time), waits on nothing,
//! and allocates nothing after [`Cycle::new`]: the detector's storage is the caller's, the
//! output stage, the detection list and the frame buffer are allocated once there.
//!
//! What it promises about its input:
//! - points that are not finite are not used and are counted ([`CycleReport::invalid_points`]);
//!   a cycle with no valid point says so ([`CycleReport::valid_points`] = 0), and the caller
//!   must then not refresh the laser's health (a blind sensor becomes a time-out fault);
//! - points beyond the detector's capacity are counted ([`CycleReport::truncated_points`]),
//!   never silently lost;
//! - detections beyond the track table's per-update limit are counted.

use crate::config::budget;
use crate::config::Roi;
use crate::decide::corridor::{
    frames_per_cycle, half_extents, BrakeParams, CorridorParams, CycleResult, VehicleOutput,
    MAX_OBSTACLES,
};
use crate::decide::track::{Clip, Detection, EgoMotion, TrackParams};
use crate::fusion::classify::{Classifier, Evidence};
use crate::nn::Profile;
use crate::perception::detect::{ClassDecision, DetectConfig, Detector, DetectorStorage, Obstacle};
use crate::perception::ground::memory::{GroundMemory, GroundMemoryParams, GroundMemoryStats};
use crate::perception::pose::Pose2;
use crate::point::Point;
use crate::time::Instant;
use crate::wire::can::CanFrame;

use super::camera::CameraStage;

/// Parameters of a cycle.
#[derive(Debug, Clone, Copy)]
pub struct CycleParams {
    /// Detection pipeline.
    pub detect: DetectConfig,
    /// Class profile of the classifier.
    pub profile: Profile,
    /// Tracker.
    pub track: TrackParams,
    /// Brake logic.
    pub brake: BrakeParams,
    /// Driving and steering corridor.
    pub corridor: CorridorParams,
    /// The ground remembered where it was seen (`perception::ground::memory`), used in the
    /// cycles given a pose ([`CycleInput::pose`]); `None` leaves it out.
    pub ground_memory: Option<GroundMemoryParams>,
}

impl Default for CycleParams {
    /// Default detection, the urban profile, default tracking and decisions.
    fn default() -> Self {
        Self {
            detect: DetectConfig::default(),
            profile: Profile::Urban,
            track: TrackParams::default(),
            brake: BrakeParams::default(),
            corridor: CorridorParams::default(),
            ground_memory: Some(GroundMemoryParams::default()),
        }
    }
}

/// Why a cycle could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CycleError {
    /// The detection configuration is invalid or needs more grid cells than `memory.toml`
    /// `[grid]` budgets.
    Detector,
    /// The embedded network of the profile was refused.
    Classifier,
}

impl core::fmt::Display for CycleError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            CycleError::Detector => f.write_str(
                "detection configuration invalid (ROI / cell size need more cells than memory.toml [grid] allows)",
            ),
            CycleError::Classifier => f.write_str("the profile's embedded network was refused"),
        }
    }
}

impl core::error::Error for CycleError {}

/// The inputs of one cycle.
#[derive(Debug, Clone, Copy)]
pub struct CycleInput<'p> {
    /// The cycle's time (the newest scan's time, or the tick time when no scan came).
    pub now: Instant,
    /// The accumulated cloud, in the current vehicle frame.
    pub points: &'p [Point],
    /// The vehicle's motion (zero when unknown).
    pub ego: EgoMotion,
    /// The local pose at `now` (`perception::pose`), for the ground memory; `None` when no
    /// pose is kept (the cycle then remembers nothing).
    pub pose: Option<Pose2>,
    /// The status is not Ok: the brake request is marked degraded, the corridor invalid.
    pub untrusted: bool,
}

/// What one cycle did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleReport {
    /// The decisions and the frames written.
    pub result: CycleResult,
    /// Obstacles handed to the tracker.
    pub detections: usize,
    /// Finite points seen.
    pub valid_points: u32,
    /// Non-finite points ignored.
    pub invalid_points: u32,
    /// Points beyond the detector's capacity (`memory.toml [frame] max_points`), ignored.
    pub truncated_points: u32,
    /// Kept obstacles beyond the detection list's capacity, ignored.
    pub detections_dropped: u32,
    /// Confirmed tracks after the update.
    pub confirmed_tracks: usize,
}

/// The perception cycle with all its state (tracks, brake hysteresis, counters).
pub struct Cycle<'a> {
    det: Detector<'a>,
    memory: Option<GroundMemory<'a>>,
    classifier: Classifier,
    profile: Profile,
    output: Box<VehicleOutput>,
    detections: Box<[Detection]>,
    frames: Box<[CanFrame]>,
    last_frames: usize,
    last_detections: usize,
}

impl<'a> Cycle<'a> {
    /// Frames the buffer holds: brake request, steering corridor and the full obstacle list.
    pub const MAX_FRAMES: usize = frames_per_cycle(MAX_OBSTACLES);

    /// A cycle on the detector storage `storage`; everything else is allocated here.
    ///
    /// # Errors
    /// [`CycleError`] when the detector or the classifier cannot be built.
    pub fn new(params: CycleParams, storage: &'a mut DetectorStorage) -> Result<Self, CycleError> {
        let (buffers, memory) =
            storage.buffers_with_memory(params.ground_memory.unwrap_or_default());
        let mut det = Detector::new(params.detect, buffers).map_err(|_| CycleError::Detector)?;
        let memory = params.ground_memory.map(|_| memory);
        let classifier = Classifier::new(params.profile).map_err(|_| CycleError::Classifier)?;
        det.set_classifier(Some(classifier));
        let blank = CanFrame::new_standard8(0, [0; 8]).map_err(|_| CycleError::Detector)?;
        Ok(Self {
            det,
            memory,
            classifier,
            profile: params.profile,
            output: Box::new(VehicleOutput::new(
                params.track,
                params.brake,
                params.corridor,
            )),
            detections: vec![Detection::default(); budget::OBSTACLES_MAX_OBSTACLES]
                .into_boxed_slice(),
            frames: vec![blank; Self::MAX_FRAMES].into_boxed_slice(),
            last_frames: 0,
            last_detections: 0,
        })
    }

    /// Runs one cycle. The frames it wrote are [`Cycle::frames`] until the next call.
    pub fn run(&mut self, input: &CycleInput<'_>) -> CycleReport {
        self.run_with_camera(input, None, &[])
    }

    /// Runs one cycle with the camera's evidence: each kept obstacle that `camera` gives a
    /// mass function is classified again with it as the classifier's camera source (the
    /// detector's own decision has the camera vacuous). `None`, or an obstacle the camera
    /// cannot see, keeps the laser-only decision. `extra` detections (the camera's water
    /// obstacles) follow the detector's; those beyond the list's capacity are counted.
    pub fn run_with_camera(
        &mut self,
        input: &CycleInput<'_>,
        mut camera: Option<&mut CameraStage>,
        extra: &[Detection],
    ) -> CycleReport {
        let mut valid = 0u32;
        for p in input.points {
            valid += u32::from(p.is_finite());
        }
        let invalid = input.points.len() as u32 - valid;
        let roi = self.det.config().roi;
        let edge = self.det.config().cell_m;
        let memory = self.memory.as_mut().zip(input.pose);
        let obstacles = self
            .det
            .process_remembering(input.points, memory.map(|(m, pose)| (m, pose, input.now)));
        let mut nd = 0;
        let mut dropped = 0u32;
        for o in obstacles.iter().filter(|o| o.verdict.keep) {
            let Some(slot) = self.detections.get_mut(nd) else {
                dropped += 1;
                continue;
            };
            let mass = camera.as_deref_mut().and_then(|c| c.mass(o));
            *slot = match mass {
                Some(m) => {
                    let r = self.classifier.classify(
                        &o.features,
                        &Evidence {
                            penetration: None,
                            camera: Some(m),
                        },
                    );
                    let fused = Obstacle {
                        class: ClassDecision::of(&r),
                        ..*o
                    };
                    detection_of(&fused, &roi, edge, self.profile)
                }
                None => detection_of(o, &roi, edge, self.profile),
            };
            nd += 1;
        }
        for d in extra {
            let Some(slot) = self.detections.get_mut(nd) else {
                dropped += 1;
                continue;
            };
            *slot = *d;
            nd += 1;
        }
        let truncated = self.det.stats().truncated_points;
        self.decide(
            input.now,
            input.ego,
            nd,
            input.untrusted,
            CycleReport {
                result: empty_result(),
                detections: nd,
                valid_points: valid,
                invalid_points: invalid,
                truncated_points: truncated,
                detections_dropped: dropped,
                confirmed_tracks: 0,
            },
        )
    }

    /// The decision half of the cycle on detections given directly (tests and replays that
    /// start from obstacles rather than points): tracking, corridor, brake, steering, frames.
    /// Detections beyond the list's capacity are counted in `detections_dropped`.
    pub fn run_detections(
        &mut self,
        now: Instant,
        ego: EgoMotion,
        detections: &[Detection],
        untrusted: bool,
    ) -> CycleReport {
        let n = detections.len().min(self.detections.len());
        self.detections[..n].copy_from_slice(&detections[..n]);
        self.decide(
            now,
            ego,
            n,
            untrusted,
            CycleReport {
                result: empty_result(),
                detections: n,
                valid_points: 0,
                invalid_points: 0,
                truncated_points: 0,
                detections_dropped: (detections.len() - n) as u32,
                confirmed_tracks: 0,
            },
        )
    }

    fn decide(
        &mut self,
        now: Instant,
        ego: EgoMotion,
        nd: usize,
        untrusted: bool,
        mut report: CycleReport,
    ) -> CycleReport {
        self.last_detections = nd;
        // The frame buffer holds frames_per_cycle(MAX_OBSTACLES) by construction, so the
        // only error of `cycle` cannot happen; should it, nothing is sent this cycle.
        match self.output.cycle(
            now,
            ego,
            &self.detections[..nd],
            untrusted,
            &mut self.frames,
        ) {
            Ok(r) => {
                self.last_frames = r.frames;
                report.result = r;
            }
            Err(_) => self.last_frames = 0,
        }
        report.confirmed_tracks = self
            .output
            .tracks
            .iter()
            .filter(|t| t.is_confirmed())
            .count();
        report
    }

    /// The frames of the last cycle: brake request, steering corridor, obstacle list.
    pub fn frames(&self) -> &[CanFrame] {
        &self.frames[..self.last_frames]
    }

    /// The detections the last cycle handed to the tracker (with the camera's evidence).
    pub fn detections(&self) -> &[Detection] {
        &self.detections[..self.last_detections]
    }

    /// The output stage (tracks, brake logic).
    pub fn output(&self) -> &VehicleOutput {
        &self.output
    }

    /// The detector (its statistics of the last frame).
    pub fn detector(&self) -> &Detector<'a> {
        &self.det
    }

    /// Counts of the ground memory's last cycle; `None` when it is left out.
    pub fn ground_memory_stats(&self) -> Option<GroundMemoryStats> {
        self.memory.as_ref().map(|m| m.stats())
    }

    /// The class profile.
    pub fn profile(&self) -> Profile {
        self.profile
    }
}

fn empty_result() -> CycleResult {
    CycleResult {
        brake: Default::default(),
        steer: Default::default(),
        obstacles: 0,
        frames: 0,
        tracking: Default::default(),
    }
}

/// The tracker's view of one kept obstacle: its box, class decision and where the edge of
/// the region of interest (`roi`, cells of `edge` metres) cuts it.
pub fn detection_of(o: &Obstacle, roi: &Roi, edge: f32, profile: Profile) -> Detection {
    let b = &o.bbox;
    let (hx, _) = half_extents(b.length, b.width, b.yaw);
    let clip = if b.x - hx <= roi.x_min + edge {
        Clip::Rear
    } else if b.x + hx >= roi.x_max - edge {
        Clip::Front
    } else {
        Clip::None
    };
    Detection {
        x: b.x,
        y: b.y,
        z: b.z,
        length: b.length,
        width: b.width,
        height: b.height,
        yaw: b.yaw,
        class: o.class.can_code(Some(profile)),
        bel: o.class.bel,
        pl: o.class.pl,
        points: o.features.points,
        clip,
        completion: [b.x - o.seen_centre[0], b.y - o.seen_centre[1]],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blind_input_is_counted_not_hidden() {
        let mut storage = DetectorStorage::new();
        let mut c = Cycle::new(CycleParams::default(), &mut storage).unwrap();
        let nans = [Point::new(f32::NAN, 0.0, 0.0, 0.0); 100];
        let r = c.run(&CycleInput {
            now: Instant::from_millis(0),
            points: &nans,
            ego: EgoMotion::default(),
            pose: Some(Pose2 {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
            }),
            untrusted: false,
        });
        assert_eq!((r.valid_points, r.invalid_points), (0, 100));
        assert_eq!(r.detections, 0);
        assert_eq!(c.frames().len(), r.result.frames);
        assert!(
            r.result.frames >= 2,
            "brake request and corridor are always sent"
        );
    }

    #[test]
    fn too_many_points_are_counted() {
        let mut storage = DetectorStorage::new();
        let mut c = Cycle::new(CycleParams::default(), &mut storage).unwrap();
        let pts = vec![Point::new(10.0, 0.0, -1.5, 0.1); budget::FRAME_MAX_POINTS + 7];
        let r = c.run(&CycleInput {
            now: Instant::from_millis(0),
            points: &pts,
            ego: EgoMotion::default(),
            pose: None,
            untrusted: false,
        });
        assert_eq!(r.truncated_points, 7);
    }
}
