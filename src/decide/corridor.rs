//! Driving corridor from vehicle speed and yaw rate, the brake request and the steering
//! corridor.
//!
//! **Driving corridor.** The vehicle is predicted to follow a circular arc of curvature
//! `κ = yaw_rate / speed` (a straight line when nearly straight or nearly stopped) for
//! [`CorridorParams::horizon_m`] metres. The corridor is that arc widened to half the vehicle
//! width plus a margin on each side. A box is in the corridor when its footprint, projected on
//! the arc's normal at its centre, overlaps the band; its distance is the arc length to its
//! near face minus the vehicle's front overhang.
//!
//! **Brake request.** Candidates are (confirmed) obstacles in the corridor whose class
//! **plausibility** `Pl` reaches [`BrakeParams::pl_min`] — plausibility, not belief, so an
//! obstacle the evidence cannot rule out still brakes even when its belief is low. The
//! nearest candidate gives distance, time to collision (arc distance over closing speed along
//! the path), and the deceleration that stops the vehicle a safety gap before it. Brake rises
//! at `TTC < brake_ttc_s` (or distance below `min_gap_m`), emergency at
//! `TTC < emergency_ttc_s` when the vehicle is not already slowing as stopping needs (the
//! deceleration that stops it before the obstacle exceeds the measured one by
//! [`BrakeParams::emergency_shortfall_mps2`]); each falls only after its condition has been
//! false, against a
//! threshold raised by `ttc_hysteresis_s`, for `release_cycles` consecutive cycles, so the
//! request does not chatter.
//!
//! **Steering corridor.** At each look-ahead distance of
//! [`STEER_LOOKAHEAD_M`](crate::wire::can::messages::STEER_LOOKAHEAD_M) the boxes whose
//! footprint overlaps a slice around the predicted path point block lateral intervals; the
//! free gap around the path centre is reported (see the DBC comment of `UGV_SteerCorridor`).
//! An occupancy-map input can be added later through the same interval list.
//!
//! Promises: `no_std`, no allocation (fixed arrays of [`MAX_OBSTACLES`] intervals; more are
//! counted and make the corridor invalid), no clock, no panic; non-finite inputs are ignored.

use crate::config::budget;
use crate::decide::track::{
    Detection, EgoMotion, Track, TrackParams, TrackState, TrackTable, UpdateStats,
};
use crate::time::Instant;
use crate::wire::can::messages::{
    encode, encode_obstacle_list, list_frames, BrakeRequest, ListError, ObjectClass, ObstacleRepr,
    SteerCorridor, TrackState as CanTrackState, TxCounters, STEER_LOOKAHEAD_M, TRACK_NONE,
    TTC_NONE_S,
};
use crate::wire::can::CanFrame;

/// Obstacles one corridor evaluation considers (`memory.toml` `[tracks] max_tracks`).
pub const MAX_OBSTACLES: usize = budget::TRACKS_MAX_TRACKS;

/// Lateral extent reported by the steering corridor (the `Str_*` signal range), m.
pub const STEER_LIMIT_M: f32 = 12.7;

/// Vehicle geometry and corridor shape.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorridorParams {
    /// Vehicle width (m).
    pub vehicle_width_m: f32,
    /// Margin added on each side of the vehicle (m).
    pub margin_m: f32,
    /// Distance from the vehicle frame's origin to the front bumper (m): the brake's distances
    /// and times to collision are measured from it (`[vehicle] front_bumper_x_m`).
    pub front_x_m: f32,
    /// Corridor length along the path (m).
    pub horizon_m: f32,
    /// Below this speed (m/s) the path is straight (curvature from yaw rate is meaningless).
    pub min_speed_for_curvature_mps: f32,
    /// Largest curvature used (1/m), e.g. the vehicle's minimum turning radius.
    pub max_curvature: f32,
    /// Half thickness of the steering-corridor slice around each look-ahead point (m).
    pub slice_half_m: f32,
}

impl Default for CorridorParams {
    /// A 2 m wide vehicle with 0.3 m margins, front 1 m ahead of the sensor origin, 50 m
    /// horizon, minimum turning radius 4 m, 1 m slices.
    fn default() -> Self {
        Self {
            vehicle_width_m: 2.0,
            margin_m: 0.3,
            front_x_m: 1.0,
            horizon_m: 50.0,
            min_speed_for_curvature_mps: 0.5,
            max_curvature: 0.25,
            slice_half_m: 1.0,
        }
    }
}

/// An obstacle box as the corridor sees it (vehicle frame).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ObstacleBox {
    /// Track id.
    pub id: u8,
    /// Centre (m).
    pub x: f32,
    /// Centre (m).
    pub y: f32,
    /// Length along `yaw` (m).
    pub length: f32,
    /// Width (m).
    pub width: f32,
    /// Yaw (rad).
    pub yaw: f32,
    /// Velocity over ground (m/s, vehicle axes).
    pub vx: f32,
    /// Velocity over ground (m/s, vehicle axes).
    pub vy: f32,
    /// Class code.
    pub class: u8,
    /// Belief of the class.
    pub bel: f32,
    /// Plausibility of the class.
    pub pl: f32,
    /// The track is confirmed.
    pub confirmed: bool,
}

impl ObstacleBox {
    /// The box of a track. Water does not move: its velocity over ground is zero whatever
    /// the track's filter reads from a region whose seen extent changes (a pushbroom sweeps
    /// a puddle a band at a time), so its time to collision comes from the vehicle's speed.
    pub fn from_track(t: &Track) -> Self {
        let moves = t.class != ObjectClass::Water.raw();
        let [x, y] = t.position();
        Self {
            id: t.id,
            x,
            y,
            length: t.size[0],
            width: t.size[1],
            yaw: t.yaw,
            vx: if moves { t.x[2] } else { 0.0 },
            vy: if moves { t.x[3] } else { 0.0 },
            class: t.class,
            bel: t.bel,
            pl: t.pl,
            confirmed: !matches!(t.state, TrackState::Tentative),
        }
    }

    fn is_finite(&self) -> bool {
        [
            self.x,
            self.y,
            self.length,
            self.width,
            self.yaw,
            self.vx,
            self.vy,
            self.pl,
        ]
        .iter()
        .all(|v| v.is_finite())
    }

    /// Half extents of the footprint along and across a direction `heading` (rad).
    fn half_extents(&self, heading: f32) -> (f32, f32) {
        half_extents(self.length, self.width, self.yaw - heading)
    }
}

/// Half extents (along, across) of a `length` × `width` footprint turned by `angle` (rad)
/// from a direction: the half sides of the rectangle bounding it along that direction
/// (negative sizes count as 0).
pub fn half_extents(length: f32, width: f32, angle: f32) -> (f32, f32) {
    let (s, c) = libm::sincosf(angle);
    let (l, w) = (length.max(0.0) * 0.5, width.max(0.0) * 0.5);
    (l * c.abs() + w * s.abs(), l * s.abs() + w * c.abs())
}

/// Where a box lies relative to the predicted path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathHit {
    /// Arc length from the vehicle front to the box's near face (m, ≥ 0).
    pub distance_m: f32,
    /// The box's near face is at or behind the front bumper: it overlaps the vehicle's own
    /// length (a box beside or behind the vehicle, or a coasted track predicted through it).
    /// Listed as in the path, never a brake target: braking cannot avoid it.
    pub overlaps_vehicle: bool,
    /// Signed lateral offset of the box centre from the path (m, left positive).
    pub lateral_m: f32,
    /// Speed at which the gap closes along the path (m/s; ≤ 0 when opening).
    pub closing_mps: f32,
}

impl PathHit {
    /// Time to collision (s), `None` when the gap is not closing.
    pub fn ttc_s(&self) -> Option<f32> {
        (self.closing_mps > 1e-3).then(|| self.distance_m / self.closing_mps)
    }

    /// Constant deceleration (m/s²) that closes the gap to `stop_gap_m` exactly as the
    /// closing speed reaches 0 (the room counts as at least 0.1 m).
    pub fn stopping_decel_mps2(&self, stop_gap_m: f32) -> f32 {
        let room = (self.distance_m - stop_gap_m).max(0.1);
        let v = self.closing_mps.max(0.0);
        v * v / (2.0 * room)
    }
}

/// The predicted driving corridor of one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corridor {
    /// Path curvature (1/m, positive to the left).
    pub curvature: f32,
    /// Vehicle speed (m/s).
    pub speed_mps: f32,
    /// Half width of the corridor band (m).
    pub half_width_m: f32,
    params: CorridorParams,
}

impl Corridor {
    /// The corridor for `speed_mps` and `yaw_rate_rps` (non-finite inputs count as 0).
    pub fn from_motion(speed_mps: f32, yaw_rate_rps: f32, params: CorridorParams) -> Self {
        let v = if speed_mps.is_finite() {
            speed_mps
        } else {
            0.0
        };
        let w = if yaw_rate_rps.is_finite() {
            yaw_rate_rps
        } else {
            0.0
        };
        let curvature = if v.abs() >= params.min_speed_for_curvature_mps {
            (w / v).clamp(-params.max_curvature, params.max_curvature)
        } else {
            0.0
        };
        Self {
            curvature,
            speed_mps: v,
            half_width_m: 0.5 * params.vehicle_width_m + params.margin_m,
            params,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &CorridorParams {
        &self.params
    }

    /// Path coordinates of a point: (arc length from the origin, lateral offset, left +).
    pub fn path_coords(&self, x: f32, y: f32) -> (f32, f32) {
        let k = self.curvature;
        if k.abs() < 1e-4 {
            return (x, y);
        }
        let r = 1.0 / k.abs();
        let sgn = k.signum();
        let phi = libm::atan2f(x, r - sgn * y);
        let dist = libm::hypotf(x, r - sgn * y);
        (phi * r, sgn * (r - dist))
    }

    /// Path heading at arc length `s` (rad).
    pub fn heading_at(&self, s: f32) -> f32 {
        self.curvature * s
    }

    /// The path point at arc length `s` (vehicle frame).
    pub fn point_at(&self, s: f32) -> (f32, f32) {
        let k = self.curvature;
        if k.abs() < 1e-4 {
            return (s, 0.0);
        }
        let (sn, cs) = libm::sincosf(k * s);
        (sn / k, (1.0 - cs) / k)
    }

    /// Whether `b` lies in the corridor, and where.
    pub fn hit(&self, b: &ObstacleBox) -> Option<PathHit> {
        if !b.is_finite() {
            return None;
        }
        let (s, lat) = self.path_coords(b.x, b.y);
        let heading = self.heading_at(s);
        let (along, across) = b.half_extents(heading);
        if lat.abs() - across > self.half_width_m {
            return None;
        }
        let near = s - along - self.params.front_x_m;
        if s + along < self.params.front_x_m.min(0.0) || near > self.params.horizon_m {
            return None;
        }
        let (sh, ch) = libm::sincosf(heading);
        let v_along = b.vx * ch + b.vy * sh;
        Some(PathHit {
            distance_m: near.max(0.0),
            overlaps_vehicle: near <= 0.0,
            lateral_m: lat,
            closing_mps: self.speed_mps - v_along,
        })
    }
}

/// Thresholds of the brake request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BrakeParams {
    /// Smallest class plausibility `Pl` that makes an obstacle a brake candidate.
    pub pl_min: f32,
    /// Only confirmed tracks are candidates (ghost suppression).
    pub require_confirmed: bool,
    /// Brake when the time to collision drops below this (s).
    pub brake_ttc_s: f32,
    /// Emergency stop below this time to collision (s).
    pub emergency_ttc_s: f32,
    /// Added to a threshold while releasing (s).
    pub ttc_hysteresis_s: f32,
    /// Consecutive clear cycles before a request falls.
    pub release_cycles: u8,
    /// Brake whenever a candidate is nearer than this while moving (m).
    pub min_gap_m: f32,
    /// Gap to keep when stopping (m).
    pub stop_gap_m: f32,
    /// Largest deceleration requested (m/s²); the emergency value.
    pub max_decel_mps2: f32,
    /// The emergency stage rises only when, besides `TTC < emergency_ttc_s`, the deceleration
    /// needed to stop `stop_gap_m` before the obstacle exceeds the vehicle's measured
    /// deceleration by more than this (m/s²): a vehicle already slowing as the brake asked
    /// does not get an emergency stop at the end of every stop. Default
    /// [`EMERGENCY_SHORTFALL_MPS2`]; `None`: the time to collision alone raises it (the rule
    /// before session 9).
    pub emergency_shortfall_mps2: Option<f32>,
}

impl Default for BrakeParams {
    /// `Pl ≥ 0.3`, confirmed tracks, brake below 3 s, emergency below 1.2 s, 0.5 s
    /// hysteresis, 3 clear cycles, 2 m minimum gap, stop 1 m before, 8 m/s².
    fn default() -> Self {
        Self {
            pl_min: 0.3,
            require_confirmed: true,
            brake_ttc_s: 3.0,
            emergency_ttc_s: 1.2,
            ttc_hysteresis_s: 0.5,
            release_cycles: 3,
            min_gap_m: 2.0,
            stop_gap_m: 1.0,
            max_decel_mps2: 8.0,
            emergency_shortfall_mps2: Some(EMERGENCY_SHORTFALL_MPS2),
        }
    }
}

/// Default [`BrakeParams::emergency_shortfall_mps2`] (m/s²): the vehicle's measured
/// deceleration may fall this far short of what stopping `stop_gap_m` before the obstacle
/// needs before the emergency stage rises.
pub const EMERGENCY_SHORTFALL_MPS2: f32 = 0.5;

/// A latch with hysteresis: rises at once, falls after `release` clear cycles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
struct Latch {
    active: bool,
    clear: u8,
}

impl Latch {
    fn step(&mut self, on: bool, still: bool, release: u8) -> bool {
        if !self.active {
            if on {
                self.active = true;
                self.clear = 0;
            }
        } else if still {
            self.clear = 0;
        } else {
            self.clear = self.clear.saturating_add(1);
            if self.clear >= release {
                self.active = false;
                self.clear = 0;
            }
        }
        self.active
    }
}

/// The brake decision with its hysteresis state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BrakeLogic {
    params: BrakeParams,
    brake: Latch,
    emergency: Latch,
    held_decel: f32,
    /// The vehicle's measured deceleration (m/s², smoothed; positive when slowing) and the
    /// speed sample it was last updated from ([`BrakeLogic::observe_speed`]).
    decel_mps2: f32,
    last_speed: Option<(Instant, f32)>,
}

impl BrakeLogic {
    /// A released brake logic.
    pub fn new(params: BrakeParams) -> Self {
        Self {
            params,
            brake: Latch::default(),
            emergency: Latch::default(),
            held_decel: 0.0,
            decel_mps2: 0.0,
            last_speed: None,
        }
    }

    /// Feeds the vehicle's speed at `now`: the measured deceleration is the drop in speed
    /// over the interval (smoothed over two cycles). A gap of more than a second, time going
    /// backwards or a non-finite speed forgets it (0: not slowing, the emergency's old rule).
    pub fn observe_speed(&mut self, now: Instant, speed_mps: f32) {
        if !speed_mps.is_finite() {
            self.last_speed = None;
            self.decel_mps2 = 0.0;
            return;
        }
        if let Some((t, v)) = self.last_speed {
            let dt = now.since(t).as_secs_f32();
            if dt > 1e-3 && dt <= 1.0 {
                let a = (v - speed_mps) / dt;
                self.decel_mps2 += 0.5 * (a - self.decel_mps2);
            } else if !(dt > 0.0 && dt <= 1.0) {
                self.decel_mps2 = 0.0;
            }
        }
        if !self.decel_mps2.is_finite() {
            self.decel_mps2 = 0.0;
        }
        self.last_speed = Some((now, speed_mps));
    }

    /// The vehicle's measured deceleration (m/s², positive when slowing).
    pub fn measured_decel_mps2(&self) -> f32 {
        self.decel_mps2
    }

    /// The parameters.
    pub fn params(&self) -> &BrakeParams {
        &self.params
    }

    /// True when `b` may trigger the brake.
    pub fn is_candidate(&self, b: &ObstacleBox) -> bool {
        b.pl >= self.params.pl_min && (b.confirmed || !self.params.require_confirmed)
    }

    /// One cycle: the brake request for `obstacles` in `corridor`. `degraded` is copied into
    /// `Brk_Degraded` (the perception status is not Ok).
    pub fn step(
        &mut self,
        corridor: &Corridor,
        obstacles: &[ObstacleBox],
        degraded: bool,
    ) -> BrakeRequest {
        let p = self.params;
        let mut nearest: Option<(PathHit, &ObstacleBox)> = None;
        for b in obstacles.iter().take(MAX_OBSTACLES) {
            if !self.is_candidate(b) {
                continue;
            }
            if let Some(h) = corridor.hit(b).filter(|h| !h.overlaps_vehicle) {
                if nearest.is_none_or(|(n, _)| h.distance_m < n.distance_m) {
                    nearest = Some((h, b));
                }
            }
        }
        let moving = corridor.speed_mps > 0.1;
        let (brake_on, brake_still, em_on, em_still) = match &nearest {
            Some((h, _)) => {
                let ttc = h.ttc_s().unwrap_or(f32::INFINITY);
                let near = moving && h.distance_m < p.min_gap_m;
                // Short of what stopping needs: the emergency may rise (it holds on the time
                // to collision alone, so it does not chatter while it brakes hard).
                let short = p
                    .emergency_shortfall_mps2
                    .is_none_or(|m| h.stopping_decel_mps2(p.stop_gap_m) > self.decel_mps2 + m);
                (
                    ttc < p.brake_ttc_s || near,
                    ttc < p.brake_ttc_s + p.ttc_hysteresis_s || near,
                    ttc < p.emergency_ttc_s && short,
                    ttc < p.emergency_ttc_s + p.ttc_hysteresis_s,
                )
            }
            None => (false, false, false, false),
        };
        let brake = self.brake.step(brake_on, brake_still, p.release_cycles);
        let emergency = self.emergency.step(em_on, em_still, p.release_cycles);
        let brake = brake || emergency;
        let mut out = BrakeRequest {
            request: brake,
            emergency,
            obstacle_valid: nearest.is_some(),
            degraded,
            track_id: TRACK_NONE,
            distance_m: 102.35,
            ttc_s: TTC_NONE_S,
            decel_mps2: 0.0,
            class: ObjectClass::Undecided,
            pl: 0.0,
        };
        if let Some((h, b)) = nearest {
            out.track_id = b.id;
            out.distance_m = h.distance_m;
            out.ttc_s = h.ttc_s().map_or(TTC_NONE_S, |t| t.min(TTC_NONE_S));
            out.class = ObjectClass::from_raw(b.class);
            out.pl = b.pl.clamp(0.0, 1.0);
            if brake {
                let a = h.stopping_decel_mps2(p.stop_gap_m);
                out.decel_mps2 = if emergency {
                    p.max_decel_mps2
                } else {
                    a.clamp(0.5, p.max_decel_mps2)
                };
            }
        } else if brake {
            // Held by the hysteresis with the target gone: the request keeps the
            // deceleration it last asked for (the emergency value while emergency holds).
            out.decel_mps2 = if emergency {
                p.max_decel_mps2
            } else {
                self.held_decel
            };
        }
        // A request always carries a deceleration; one with nothing to hold is released.
        if brake && (out.decel_mps2.is_nan() || out.decel_mps2 <= 0.0) {
            out.request = false;
            out.emergency = false;
            self.brake = Latch::default();
            self.emergency = Latch::default();
        }
        self.held_decel = if out.request { out.decel_mps2 } else { 0.0 };
        out
    }
}

/// Why a steering corridor is not valid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SteerStats {
    /// Obstacles beyond [`MAX_OBSTACLES`] ignored (the corridor is then marked invalid).
    pub truncated: u16,
}

/// The steering corridor for `obstacles`: at each look-ahead distance, the free lateral
/// interval around the predicted path. `trusted` goes into `Str_Valid` (and is cleared when
/// obstacles had to be ignored).
pub fn steering_corridor(
    corridor: &Corridor,
    obstacles: &[ObstacleBox],
    trusted: bool,
) -> (SteerCorridor, SteerStats) {
    let mut stats = SteerStats::default();
    if obstacles.len() > MAX_OBSTACLES {
        stats.truncated = (obstacles.len() - MAX_OBSTACLES).min(usize::from(u16::MAX)) as u16;
    }
    let min_gap = 2.0 * corridor.half_width_m;
    let mut out = SteerCorridor {
        valid: trusted && stats.truncated == 0,
        ..Default::default()
    };
    for (i, &d) in STEER_LOOKAHEAD_M.iter().enumerate() {
        let (cx, cy) = corridor.point_at(d);
        let cy = cy.clamp(-STEER_LIMIT_M, STEER_LIMIT_M);
        let mut iv = [(0.0f32, 0.0f32); MAX_OBSTACLES];
        let mut n = 0;
        for b in obstacles.iter().take(MAX_OBSTACLES) {
            if !b.is_finite() {
                continue;
            }
            let (hx, hy) = b.half_extents(0.0);
            if (b.x - cx).abs() > hx + corridor.params.slice_half_m {
                continue;
            }
            let lo = (b.y - hy).max(-STEER_LIMIT_M);
            let hi = (b.y + hy).min(STEER_LIMIT_M);
            if lo < hi {
                iv[n] = (lo, hi);
                n += 1;
            }
        }
        let iv = &mut iv[..n];
        iv.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        // Merge into disjoint blocked intervals (in place).
        let mut m = 0usize;
        for k in 0..iv.len() {
            if m > 0 && iv[k].0 <= iv[m - 1].1 {
                iv[m - 1].1 = iv[m - 1].1.max(iv[k].1);
            } else {
                iv[m] = iv[k];
                m += 1;
            }
        }
        let blocked = &iv[..m];
        // Gaps between blocked intervals, bounded by the sensing width.
        let gap_of = |g: usize| -> (f32, f32) {
            let lo = if g == 0 {
                -STEER_LIMIT_M
            } else {
                blocked[g - 1].1
            };
            let hi = if g == m { STEER_LIMIT_M } else { blocked[g].0 };
            (lo, hi)
        };
        let inside = blocked.iter().any(|&(lo, hi)| cy > lo && cy < hi);
        let (right, left) = if !inside {
            let g = blocked.iter().take_while(|&&(lo, _)| lo < cy).count();
            gap_of(g)
        } else {
            // Nearest gap wide enough for the vehicle, on either side.
            let mut best: Option<(f32, (f32, f32))> = None;
            for g in 0..=m {
                let (lo, hi) = gap_of(g);
                if hi - lo < min_gap {
                    continue;
                }
                let dist = if hi <= cy { cy - hi } else { lo - cy };
                if best.is_none_or(|(bd, _)| dist < bd) {
                    best = Some((dist, (lo, hi)));
                }
            }
            best.map_or((cy, cy), |(_, g)| g)
        };
        out.set_lookahead(i, inside, left, right);
    }
    (out, stats)
}

/// Frames [`VehicleOutput::cycle`] writes for `n` obstacles: brake request, steering
/// corridor, then the obstacle list.
pub const fn frames_per_cycle(n: usize) -> usize {
    2 + list_frames(n)
}

/// What one [`VehicleOutput::cycle`] decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleResult {
    /// The brake request sent.
    pub brake: BrakeRequest,
    /// The steering corridor sent.
    pub steer: SteerCorridor,
    /// Obstacles in the list.
    pub obstacles: usize,
    /// Frames written.
    pub frames: usize,
    /// The tracker's step.
    pub tracking: UpdateStats,
}

/// The behaviour behind the perception's output frames: tracking, corridor, brake logic,
/// steering corridor and the obstacle list, one call per perception cycle.
#[derive(Debug, Clone)]
pub struct VehicleOutput<const N: usize = MAX_OBSTACLES> {
    /// The track table.
    pub tracks: TrackTable<N>,
    /// The brake logic with its hysteresis state.
    pub brake: BrakeLogic,
    /// Corridor parameters.
    pub corridor: CorridorParams,
    counters: TxCounters,
    cycle: u16,
    boxes: [ObstacleBox; N],
    reprs: [ObstacleRepr; N],
}

impl<const N: usize> VehicleOutput<N> {
    /// Size in bytes (`memory.toml` region `[tracks]`: the track table and the per-cycle
    /// obstacle arrays).
    pub const BYTES: usize = core::mem::size_of::<Self>();

    /// A fresh output stage.
    pub fn new(track: TrackParams, brake: BrakeParams, corridor: CorridorParams) -> Self {
        Self {
            tracks: TrackTable::new(track),
            brake: BrakeLogic::new(brake),
            corridor,
            counters: TxCounters::default(),
            cycle: 0,
            boxes: [ObstacleBox::default(); N],
            reprs: [ObstacleRepr::default(); N],
        }
    }

    /// One perception cycle at `now` (the scan time): track `detections`, decide brake and
    /// steering corridor for `ego`, and encode brake request, steering corridor and obstacle
    /// list (nearest first) into `out`. `untrusted` (the status is not Ok) sets
    /// `Brk_Degraded` and clears `Str_Valid`.
    ///
    /// # Errors
    /// [`ListError::OutputTooSmall`] when `out` holds fewer than
    /// [`frames_per_cycle`]`(N)` frames; nothing is tracked then.
    pub fn cycle(
        &mut self,
        now: Instant,
        ego: EgoMotion,
        detections: &[Detection],
        untrusted: bool,
        out: &mut [CanFrame],
    ) -> Result<CycleResult, ListError> {
        if out.len() < frames_per_cycle(N) {
            return Err(ListError::OutputTooSmall);
        }
        let tracking = self.tracks.update(now, ego, detections);
        let corridor = Corridor::from_motion(ego.speed_mps, ego.yaw_rate_rps, self.corridor);
        let mut n = 0;
        for t in self.tracks.iter() {
            if n < N {
                self.boxes[n] = ObstacleBox::from_track(t);
                n += 1;
            }
        }
        let boxes = &mut self.boxes[..n];
        boxes.sort_unstable_by(|a, b| {
            let ra = a.x * a.x + a.y * a.y;
            let rb = b.x * b.x + b.y * b.y;
            ra.total_cmp(&rb).then(a.id.cmp(&b.id))
        });
        self.brake.observe_speed(now, ego.speed_mps);
        let brake = self.brake.step(&corridor, boxes, untrusted);
        let (steer, _) = steering_corridor(&corridor, boxes, !untrusted);
        for (b, r) in boxes.iter().zip(self.reprs.iter_mut()) {
            let t = self.tracks.get(b.id);
            *r = ObstacleRepr {
                track_id: b.id,
                class: ObjectClass::from_raw(b.class),
                track_state: match t.map(|t| t.state) {
                    Some(TrackState::Confirmed) => CanTrackState::Confirmed,
                    Some(TrackState::Coasted) => CanTrackState::Coasted,
                    _ => CanTrackState::Tentative,
                },
                in_path: corridor.hit(b).is_some(),
                bel: b.bel,
                pl: b.pl,
                position_m: [b.x, b.y, t.map_or(0.0, |t| t.z)],
                size_m: [b.length, b.width, t.map_or(0.0, |t| t.size[2])],
                yaw_rad: b.yaw,
                velocity_mps: [b.vx, b.vy],
                age_s: t.map_or(0.0, |t| t.age_s(now)),
            };
        }
        out[0] = encode(&brake, &mut self.counters.brake);
        out[1] = encode(&steer, &mut self.counters.steer);
        let ts = (now.micros.max(0) / 1000) as u32;
        let listed = encode_obstacle_list(
            self.cycle,
            ts,
            &self.reprs[..n],
            &mut self.counters,
            &mut out[2..],
        )?;
        self.cycle = self.cycle.wrapping_add(1);
        Ok(CycleResult {
            brake,
            steer,
            obstacles: n,
            frames: 2 + listed,
            tracking,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obstacle(x: f32, y: f32) -> ObstacleBox {
        ObstacleBox {
            id: 1,
            x,
            y,
            length: 1.0,
            width: 1.0,
            pl: 0.9,
            bel: 0.6,
            confirmed: true,
            ..Default::default()
        }
    }

    #[test]
    fn water_does_not_move_whatever_its_track_reads() {
        let mut tt: TrackTable = TrackTable::new(TrackParams::default());
        let det = |x: f32, class: ObjectClass| Detection {
            x,
            length: 3.0,
            width: 5.0,
            height: 0.05,
            class: class.raw(),
            bel: 0.7,
            pl: 0.9,
            ..Detection::default()
        };
        // A puddle's box whose centre comes 1 m closer per 0.1 s (its seen extent grows toward
        // the vehicle) while the vehicle stands: the filter reads an approach.
        for k in 0..5 {
            tt.update(
                Instant::from_millis(100 * k),
                EgoMotion::default(),
                &[det(20.0 - k as f32, ObjectClass::Water)],
            );
        }
        let t = tt.iter().next().copied().expect("a track");
        assert!(t.x[2] < -3.0, "the filter reads motion: {}", t.x[2]);
        let b = ObstacleBox::from_track(&t);
        assert_eq!((b.vx, b.vy), (0.0, 0.0));
        // Any other class keeps what its track measured.
        let car = Track {
            class: ObjectClass::Car.raw(),
            ..t
        };
        assert_eq!(ObstacleBox::from_track(&car).vx, t.x[2]);
    }

    #[test]
    fn straight_corridor_band() {
        let c = Corridor::from_motion(10.0, 0.0, CorridorParams::default());
        assert_eq!(c.curvature, 0.0);
        // half width 1.3 + half box 0.5 = 1.8
        assert!(c.hit(&obstacle(20.0, 1.7)).is_some());
        assert!(c.hit(&obstacle(20.0, -1.7)).is_some());
        assert!(c.hit(&obstacle(20.0, 1.9)).is_none());
        let h = c.hit(&obstacle(20.0, 0.0)).unwrap();
        assert!((h.distance_m - 18.5).abs() < 1e-4, "20 - 0.5 - front 1.0");
        assert!((h.ttc_s().unwrap() - 1.85).abs() < 1e-4);
        assert!(c.hit(&obstacle(60.0, 0.0)).is_none(), "beyond the horizon");
        assert!(c.hit(&obstacle(-5.0, 0.0)).is_none(), "behind");
    }

    #[test]
    fn curved_corridor_follows_the_arc() {
        // 10 m/s, 1 rad/s: radius 10 m to the left.
        let c = Corridor::from_motion(10.0, 1.0, CorridorParams::default());
        assert!((c.curvature - 0.1).abs() < 1e-6);
        let (x, y) = c.point_at(core::f32::consts::FRAC_PI_2 * 10.0);
        assert!((x - 10.0).abs() < 1e-3 && (y - 10.0).abs() < 1e-3);
        let (s, lat) = c.path_coords(x, y);
        assert!((s - 15.708).abs() < 1e-2 && lat.abs() < 1e-3);
        assert!(c.hit(&obstacle(x, y)).is_some(), "on the arc");
        assert!(
            c.hit(&obstacle(15.0, 0.0)).is_none(),
            "straight ahead is off a tight left arc"
        );
        let right = Corridor::from_motion(10.0, -1.0, CorridorParams::default());
        let (x, y) = right.point_at(5.0);
        assert!(y < 0.0);
        let (sn, cs) = libm::sincosf(right.heading_at(5.0));
        // one metre along the left normal (-sin h, cos h)
        let (s, lat) = right.path_coords(x - sn, y + cs);
        assert!(
            (s - 5.0).abs() < 1e-3 && (lat - 1.0).abs() < 1e-3,
            "{s} {lat}"
        );
        let (s, lat) = c.path_coords(10.0 - 1.0, 10.0);
        assert!(
            (s - 15.708).abs() < 1e-2 && (lat - 1.0).abs() < 1e-3,
            "left arc: {s} {lat}"
        );
    }

    #[test]
    fn stationary_vehicle_uses_straight_corridor_and_nan_is_ignored() {
        let c = Corridor::from_motion(0.0, 0.5, CorridorParams::default());
        assert_eq!(c.curvature, 0.0);
        let c = Corridor::from_motion(f32::NAN, f32::NAN, CorridorParams::default());
        assert_eq!((c.curvature, c.speed_mps), (0.0, 0.0));
        let mut b = obstacle(5.0, 0.0);
        b.x = f32::NAN;
        assert!(c.hit(&b).is_none());
    }

    #[test]
    fn plausibility_not_belief_decides() {
        let c = Corridor::from_motion(10.0, 0.0, CorridorParams::default());
        let mut logic = BrakeLogic::new(BrakeParams::default());
        let mut uncertain = obstacle(15.0, 0.0); // ttc 1.35 s
        uncertain.bel = 0.05;
        uncertain.pl = 0.8;
        let r = logic.step(&c, &[uncertain], false);
        assert!(r.request && r.obstacle_valid && r.track_id == 1);
        let mut implausible = uncertain;
        implausible.pl = 0.2;
        let mut logic = BrakeLogic::new(BrakeParams::default());
        let r = logic.step(&c, &[implausible], false);
        assert!(!r.request && !r.obstacle_valid && r.track_id == TRACK_NONE);
    }

    #[test]
    fn hysteresis_prevents_chatter() {
        let c = Corridor::from_motion(10.0, 0.0, CorridorParams::default());
        let mut logic = BrakeLogic::new(BrakeParams::default());
        // distance 28.5 (ttc 2.85) then 31.5 (ttc 3.15 < 3.5 release threshold) alternating
        let near = obstacle(30.0, 0.0);
        let far = obstacle(33.0, 0.0);
        let mut states = [false; 10];
        for (k, s) in states.iter_mut().enumerate() {
            *s = logic
                .step(&c, &[if k % 2 == 0 { near } else { far }], false)
                .request;
        }
        assert!(states.iter().all(|&s| s), "{states:?}");
        // Clear for release_cycles cycles: falls on the third.
        let gone = obstacle(45.0, 0.0);
        let r: [bool; 3] = core::array::from_fn(|_| logic.step(&c, &[gone], false).request);
        assert_eq!(r, [true, true, false]);
    }

    #[test]
    fn decel_and_degraded_are_reported() {
        let c = Corridor::from_motion(10.0, 0.0, CorridorParams::default());
        let mut logic = BrakeLogic::new(BrakeParams::default());
        let r = logic.step(&c, &[obstacle(27.0, 0.0)], true); // 25.5 m, ttc 2.55
        assert!(r.request && !r.emergency && r.degraded);
        let expect = 100.0 / (2.0 * 24.5);
        assert!((r.decel_mps2 - expect).abs() < 1e-3, "{}", r.decel_mps2);
        let r = logic.step(&c, &[obstacle(10.0, 0.0)], false); // ttc 0.85
        assert!(r.emergency && r.request);
        assert_eq!(r.decel_mps2, 8.0);
    }

    /// 4.8 m/s, 5.9 m from the obstacle: TTC 1.23 → 1.15 s at constant speed. A vehicle
    /// slowing at 2.5 m/s² (stopping 1 m before it needs 2.35) gets no emergency stop; one
    /// that keeps its speed does, and so does every vehicle under the old rule.
    #[test]
    fn no_emergency_stop_for_a_vehicle_already_slowing_as_needed() {
        let run = |decel: f32, shortfall: Option<f32>| {
            let mut logic = BrakeLogic::new(BrakeParams {
                emergency_shortfall_mps2: shortfall,
                ..BrakeParams::default()
            });
            let (mut v, mut d) = (6.0f32, 8.7f32);
            let (mut emergency, mut min_ttc) = (false, f32::INFINITY);
            for k in 0..12 {
                logic.observe_speed(Instant::from_millis(100 * k), v);
                let c = Corridor::from_motion(v, 0.0, CorridorParams::default());
                // Near face `d` ahead of the 1 m front bumper.
                let r = logic.step(&c, &[obstacle(d + 1.5, 0.0)], false);
                assert!(r.request, "cycle {k}: no brake request at TTC {}", r.ttc_s);
                emergency |= r.emergency;
                min_ttc = min_ttc.min(r.ttc_s);
                d -= v * 0.1;
                v = (v - decel * 0.1).max(0.0);
            }
            assert!(
                min_ttc < 1.1,
                "the run never came below the emergency's 1.2 s: {min_ttc}"
            );
            (emergency, logic.measured_decel_mps2())
        };
        let (slowing, measured) = run(2.5, Some(EMERGENCY_SHORTFALL_MPS2));
        assert!(
            (measured - 2.5).abs() < 0.1,
            "measured deceleration {measured}"
        );
        assert!(
            !slowing,
            "an emergency stop for a vehicle slowing at 2.5 m/s²"
        );
        assert!(
            run(0.0, Some(EMERGENCY_SHORTFALL_MPS2)).0,
            "no emergency at constant speed"
        );
        assert!(
            run(2.5, None).0,
            "the old rule: the time to collision alone"
        );
    }

    #[test]
    fn a_held_request_keeps_its_deceleration() {
        let c = Corridor::from_motion(10.0, 0.0, CorridorParams::default());
        let mut logic = BrakeLogic::new(BrakeParams::default());
        let r = logic.step(&c, &[obstacle(27.0, 0.0)], false);
        assert!(r.request && r.decel_mps2 > 1.0);
        let asked = r.decel_mps2;
        // The target disappears: the request is held for release_cycles - 1 cycles, each
        // with the deceleration it held, then released; never Request=1 with Decel=0.
        let held: [BrakeRequest; 3] = core::array::from_fn(|_| logic.step(&c, &[], false));
        assert!(held[0].request && !held[0].obstacle_valid && held[0].decel_mps2 == asked);
        assert!(held[1].request && held[1].decel_mps2 == asked);
        assert!(!held[2].request && held[2].decel_mps2 == 0.0);
        for r in held {
            assert!(!r.request || r.decel_mps2 > 0.0, "{r:?}");
        }
        // Emergency held: the emergency value.
        let mut logic = BrakeLogic::new(BrakeParams::default());
        assert!(logic.step(&c, &[obstacle(10.0, 0.0)], false).emergency);
        let r = logic.step(&c, &[], false);
        assert!(r.emergency && r.decel_mps2 == 8.0);
    }

    #[test]
    fn no_brake_for_boxes_at_or_behind_the_bumper_but_they_are_listed_in_path() {
        let c = Corridor::from_motion(8.0, 0.0, CorridorParams::default());
        let mut logic = BrakeLogic::new(BrakeParams::default());
        // Near face at the bumper (x 1.5 - 0.5 = front 1.0): distance 0.
        for x in [1.5, 0.5, -1.0] {
            let b = obstacle(x, 0.0);
            if x > 0.0 {
                let h = c.hit(&b).expect("still in the path band (listed)");
                assert!(h.overlaps_vehicle && h.distance_m == 0.0);
            } else {
                assert!(c.hit(&b).is_none(), "wholly behind the origin");
            }
            let r = logic.step(&c, &[b], false);
            assert!(!r.request && !r.obstacle_valid, "x {x}: {r:?}");
        }
        // Just ahead of the bumper: brakes.
        let r = logic.step(&c, &[obstacle(1.6, 0.0)], false);
        assert!(r.request && r.emergency && r.obstacle_valid);
    }

    #[test]
    fn unconfirmed_tracks_do_not_brake_by_default() {
        let c = Corridor::from_motion(10.0, 0.0, CorridorParams::default());
        let mut b = obstacle(10.0, 0.0);
        b.confirmed = false;
        let mut logic = BrakeLogic::new(BrakeParams::default());
        assert!(!logic.step(&c, &[b], false).request);
        let mut logic = BrakeLogic::new(BrakeParams {
            require_confirmed: false,
            ..Default::default()
        });
        assert!(logic.step(&c, &[b], false).request);
    }

    #[test]
    fn steering_corridor_free_gap() {
        let c = Corridor::from_motion(5.0, 0.0, CorridorParams::default());
        // A wall piece left at 10 m (y 2..4) and one right (y -3.5..-2.5).
        let mut l = obstacle(10.0, 3.0);
        l.width = 2.0;
        let r = obstacle(10.0, -3.0);
        let (s, st) = steering_corridor(&c, &[l, r], true);
        assert_eq!(st.truncated, 0);
        assert!(s.valid && !s.blocked10);
        assert!(
            (s.left10_m - 2.0).abs() < 1e-4 && (s.right10_m + 2.5).abs() < 1e-4,
            "{s:?}"
        );
        // Nothing at 5 m and 20 m: the whole sensing width.
        assert_eq!((s.left05_m, s.right05_m), (STEER_LIMIT_M, -STEER_LIMIT_M));
        assert_eq!((s.left20_m, s.right20_m), (STEER_LIMIT_M, -STEER_LIMIT_M));
    }

    #[test]
    fn steering_corridor_blocked_centre_points_to_nearest_wide_gap() {
        let c = Corridor::from_motion(5.0, 0.0, CorridorParams::default());
        let mut mid = obstacle(20.0, 0.5); // blocks y -0.5..1.5 at 20 m
        mid.width = 2.0;
        let mut right = obstacle(20.0, -3.0); // leaves a 1.5 m gap on the right: too narrow
        right.width = 2.0;
        let (s, _) = steering_corridor(&c, &[mid, right], true);
        assert!(s.blocked20);
        assert!(
            (s.right20_m - 1.5).abs() < 1e-4 && s.left20_m == STEER_LIMIT_M,
            "{s:?}"
        );
        let many = [mid; MAX_OBSTACLES + 1];
        let (s, st) = steering_corridor(&c, &many, true);
        assert!(!s.valid);
        assert_eq!(st.truncated, 1);
    }
}
