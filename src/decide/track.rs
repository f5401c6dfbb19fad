//! Kalman tracking of obstacles: a constant-velocity filter per obstacle in a fixed-capacity
//! track table, gated nearest-neighbour association, stable ids, birth / confirmation /
//! death, velocity and time to collision. This is also paper 001's low-level fusion.
//!
//! Frame and state: the vehicle frame (x forward, y left, m). A track's state is
//! `[x, y, vx, vy]`: box centre and its velocity **over ground**, expressed in the current
//! vehicle axes. Prediction moves the object by its velocity and then moves the frame with
//! the vehicle's own motion (speed and yaw rate over the interval, an arc), so a parked car
//! has zero velocity while the vehicle drives past it.
//!
//! Association: for every (track, detection) pair the squared Mahalanobis distance of the
//! innovation is computed; pairs inside the χ² gate (and a Euclidean gate) are sorted by that
//! distance and assigned greedily, each track and each detection at most once (gated global
//! nearest neighbour). Unassigned detections give birth to tentative tracks; a tentative
//! track is confirmed after [`TrackParams::confirm_hits`] hits and dropped at its first miss;
//! a confirmed track coasts (predicted only) for up to [`TrackParams::max_coast`] misses.
//!
//! Promises: `no_std`, no allocation (the table is `[Option<Track>; N]`, sized by
//! `memory.toml` `[tracks] max_tracks`), no clock (the caller passes [`Instant`]s), no panic
//! on any input: non-finite detections are rejected and counted, a full table counts the
//! births it could not make, time going backwards skips the prediction and is counted.

use nalgebra::{Matrix2, Matrix2x4, Matrix4, Vector2, Vector4};

use crate::config::budget;
use crate::time::Instant;

/// Tracks the default table holds (`memory.toml` `[tracks] max_tracks`).
pub const MAX_TRACKS: usize = budget::TRACKS_MAX_TRACKS;

/// Most detections one update considers (indices are `u8`); the rest are counted.
pub const MAX_DETECTIONS_PER_UPDATE: usize = 255;

/// Class codes a track keeps evidence for (`ObjectClass` raw values; 0 is *undecided*).
pub const CLASS_CODES: usize = 10;

/// Default [`TrackParams::class_alpha`].
pub const CLASS_ALPHA: f32 = 0.3;

/// Candidate detections kept per track during association (a track whose candidates all
/// went to closer tracks stays unassociated this update).
const CANDIDATES: usize = 4;

/// One detected obstacle as the detection pipeline hands it over (vehicle frame, m, rad).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Detection {
    /// Box centre, forward (m).
    pub x: f32,
    /// Box centre, left (m).
    pub y: f32,
    /// Box centre, up (m).
    pub z: f32,
    /// Box length along its yaw (m).
    pub length: f32,
    /// Box width (m).
    pub width: f32,
    /// Box height (m).
    pub height: f32,
    /// Box yaw about z (rad).
    pub yaw: f32,
    /// Class code (`wire::can::messages::ObjectClass::raw`).
    pub class: u8,
    /// Belief of the class.
    pub bel: f32,
    /// Plausibility of the class.
    pub pl: f32,
    /// Points in the obstacle.
    pub points: u32,
    /// Whether the box is cut by the edge of the region of interest.
    pub clip: Clip,
    /// How far the detector's box completion moved the centre away from the part the
    /// sensor saw (m, box centre minus seen part's centre; zero when the box is the seen
    /// part). The filter measures the seen part, which does not move when the class that
    /// decides the completion flickers between cycles.
    pub completion: [f32; 2],
}

/// Where a detected box is cut by the edge of the region of interest (its visible extent
/// ends there, not the object). A cut box's centre moves at half the relative speed while
/// the object passes the edge, so the tracker measures the uncut face instead.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Clip {
    /// Not cut: the box centre is measured.
    #[default]
    None,
    /// Its rear (smaller x) face lies on the region's near edge: the front face is measured.
    Rear,
    /// Its front (larger x) face lies on the region's far edge: the rear face is measured.
    Front,
}

impl Detection {
    /// Centre of the part the sensor saw: the box centre less the completion.
    pub fn seen_part(&self) -> [f32; 2] {
        [self.x - self.completion[0], self.y - self.completion[1]]
    }

    fn is_finite(&self) -> bool {
        [
            self.x,
            self.y,
            self.completion[0],
            self.completion[1],
            self.z,
            self.length,
            self.width,
            self.height,
            self.yaw,
            self.bel,
            self.pl,
        ]
        .iter()
        .all(|v| v.is_finite())
    }
}

/// The vehicle's own motion over the last interval.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EgoMotion {
    /// Speed over ground, m/s, positive forward.
    pub speed_mps: f32,
    /// Yaw rate, rad/s, positive to the left.
    pub yaw_rate_rps: f32,
}

/// Life-cycle state of a track.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrackState {
    /// Born, not yet confirmed.
    Tentative,
    /// Confirmed and measured in the last update.
    Confirmed,
    /// Confirmed but not measured in the last update (predicted only).
    Coasted,
}

/// Filter and life-cycle parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackParams {
    /// χ² gate on the squared Mahalanobis distance (2 degrees of freedom; 9.21 = 99 %).
    pub gate_chi2: f32,
    /// Euclidean gate on the centre distance (m), whatever the covariance says.
    pub gate_m: f32,
    /// Hits that confirm a tentative track.
    pub confirm_hits: u8,
    /// Consecutive misses a confirmed track survives.
    pub max_coast: u8,
    /// White-acceleration process noise (m/s² standard deviation).
    pub accel_noise: f32,
    /// Position measurement noise at 0 m (m standard deviation).
    pub meas_noise_m: f32,
    /// Additional measurement noise per metre of range.
    pub meas_noise_per_m: f32,
    /// Initial velocity standard deviation of a new track (m/s).
    pub init_vel_std: f32,
    /// Smoothing weight of a new box size measurement (0..1).
    pub size_alpha: f32,
    /// Smoothing weight of a new class measurement (0..1]: every class's belief and
    /// plausibility are averaged over the track's measurements with this weight and the
    /// track reports the class of highest smoothed belief. 1 reports the last measurement's
    /// class, belief and plausibility as they came.
    pub class_alpha: f32,
}

impl Default for TrackParams {
    /// 99 % gate within 3 m, confirm after 3 hits, coast 5 misses (0.5 s at 10 Hz),
    /// 2 m/s² acceleration noise, 10 cm + 1 % of range measurement noise.
    fn default() -> Self {
        Self {
            gate_chi2: 9.21,
            gate_m: 3.0,
            confirm_hits: 3,
            max_coast: 5,
            accel_noise: 2.0,
            meas_noise_m: 0.10,
            meas_noise_per_m: 0.01,
            init_vel_std: 10.0,
            size_alpha: 0.5,
            class_alpha: CLASS_ALPHA,
        }
    }
}

/// One tracked obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Track {
    /// Stable id (0..=254), unique among live tracks.
    pub id: u8,
    /// Life-cycle state.
    pub state: TrackState,
    /// Filter state `[x, y, vx, vy]` (m, m/s, vehicle frame, velocity over ground) of the
    /// part of the object the sensor sees; the box centre is [`Track::position`].
    pub x: Vector4<f32>,
    /// State covariance.
    pub p: Matrix4<f32>,
    /// Box centre height (m).
    pub z: f32,
    /// Smoothed box length, width, height (m).
    pub size: [f32; 3],
    /// Smoothed shift from the seen part (the filter's position) to the box centre
    /// ([`Detection::completion`]), rotated with the vehicle while coasting. A class flicker
    /// that completes the box in one cycle and not in the next moves this, not the filter:
    /// it reads as a change of shape, never as motion.
    pub completion: [f32; 2],
    /// Box yaw of the last measurement (rad), rotated with the vehicle while coasting.
    pub yaw: f32,
    /// Class reported: the one of highest smoothed belief (the last measurement's with
    /// [`TrackParams::class_alpha`] 1).
    pub class: u8,
    /// Smoothed belief of the reported class.
    pub bel: f32,
    /// Smoothed plausibility of the reported class.
    pub pl: f32,
    /// Smoothed belief and plausibility per class code ([`CLASS_CODES`]). A measurement of
    /// class `c` with (bel, pl) is, for every other class, a belief of 0 and a plausibility
    /// of at most 1 − bel; an *undecided* measurement carries no class evidence and leaves
    /// them as they are.
    pub class_evidence: [[f32; 2]; CLASS_CODES],
    /// Points of the last measurement.
    pub points: u32,
    /// Measurements associated so far.
    pub hits: u32,
    /// Consecutive updates without a measurement.
    pub misses: u8,
    /// Time of birth.
    pub born: Instant,
    /// Time of the last measurement.
    pub last_seen: Instant,
}

impl Track {
    /// Box centre (m): the filtered seen part plus the smoothed completion.
    pub fn position(&self) -> [f32; 2] {
        [
            self.x[0] + self.completion[0],
            self.x[1] + self.completion[1],
        ]
    }

    /// Velocity over ground in the vehicle axes (m/s).
    pub fn velocity(&self) -> [f32; 2] {
        [self.x[2], self.x[3]]
    }

    /// Velocity relative to the vehicle (m/s) when it drives at `ego_speed_mps`.
    pub fn relative_velocity(&self, ego_speed_mps: f32) -> [f32; 2] {
        [self.x[2] - ego_speed_mps, self.x[3]]
    }

    /// Age at `now` (s, ≥ 0).
    pub fn age_s(&self, now: Instant) -> f32 {
        now.since(self.born).as_secs_f32().max(0.0)
    }

    /// Time to collision with a plane `front_x_m` ahead of the vehicle origin, from the
    /// box's near face and the longitudinal closing speed; `None` when not closing.
    pub fn time_to_collision(&self, ego_speed_mps: f32, front_x_m: f32) -> Option<f32> {
        let closing = -(self.x[2] - ego_speed_mps);
        let gap = (self.position()[0] - 0.5 * self.size[0] - front_x_m).max(0.0);
        if closing > 1e-3 && gap.is_finite() {
            Some(gap / closing)
        } else {
            None
        }
    }

    /// True once confirmed (state `Confirmed` or `Coasted`).
    pub fn is_confirmed(&self) -> bool {
        !matches!(self.state, TrackState::Tentative)
    }
}

/// What one [`TrackTable::update`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct UpdateStats {
    /// Detections associated with a track.
    pub associated: u16,
    /// Tracks born.
    pub born: u16,
    /// Tracks deleted.
    pub died: u16,
    /// Detections rejected as non-finite.
    pub rejected: u16,
    /// Births refused because the table was full.
    pub table_full: u16,
    /// Detections beyond [`MAX_DETECTIONS_PER_UPDATE`] ignored.
    pub truncated: u16,
    /// True when the timestamp went backwards (prediction skipped).
    pub time_backwards: bool,
}

/// Running totals over the table's life, for the status heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TrackTotals {
    /// Detections rejected as non-finite.
    pub rejected: u32,
    /// Births refused because the table was full.
    pub table_full: u32,
    /// Detections ignored beyond the per-update limit.
    pub truncated: u32,
    /// Updates whose timestamp went backwards.
    pub time_backwards: u32,
}

/// A fixed-capacity table of at most `N` tracks.
#[derive(Debug, Clone)]
pub struct TrackTable<const N: usize = MAX_TRACKS> {
    slots: [Option<Track>; N],
    params: TrackParams,
    next_id: u8,
    last_time: Option<Instant>,
    totals: TrackTotals,
}

impl<const N: usize> TrackTable<N> {
    /// Size of the table in bytes (`memory.toml` region `[tracks]`).
    pub const BYTES: usize = core::mem::size_of::<Self>();

    /// An empty table.
    pub fn new(params: TrackParams) -> Self {
        Self {
            slots: [None; N],
            params,
            next_id: 0,
            last_time: None,
            totals: TrackTotals::default(),
        }
    }

    /// The parameters.
    pub fn params(&self) -> &TrackParams {
        &self.params
    }

    /// Live tracks, in slot order.
    pub fn iter(&self) -> impl Iterator<Item = &Track> {
        self.slots.iter().flatten()
    }

    /// Number of live tracks.
    pub fn len(&self) -> usize {
        self.iter().count()
    }

    /// True when no track is alive.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The live track with `id`.
    pub fn get(&self, id: u8) -> Option<&Track> {
        self.iter().find(|t| t.id == id)
    }

    /// Running totals.
    pub fn totals(&self) -> TrackTotals {
        self.totals
    }

    /// Removes every track (ids keep counting so a new track never reuses a recent id).
    pub fn clear(&mut self) {
        self.slots = [None; N];
        self.last_time = None;
    }

    /// One tracking step at time `now`: predict with `ego`, associate `detections`, update,
    /// give birth, confirm, and delete.
    pub fn update(
        &mut self,
        now: Instant,
        ego: EgoMotion,
        detections: &[Detection],
    ) -> UpdateStats {
        let mut stats = UpdateStats::default();
        let dt = match self.last_time {
            Some(t) if now < t => {
                stats.time_backwards = true;
                self.totals.time_backwards = self.totals.time_backwards.saturating_add(1);
                0.0
            }
            Some(t) => now.since(t).as_secs_f32().min(5.0),
            None => 0.0,
        };
        if !stats.time_backwards {
            self.last_time = Some(now);
        }
        if dt > 0.0 {
            let ego = EgoMotion {
                speed_mps: finite_or(ego.speed_mps, 0.0),
                yaw_rate_rps: finite_or(ego.yaw_rate_rps, 0.0),
            };
            for t in self.slots.iter_mut().flatten() {
                predict(t, dt, ego, &self.params);
            }
        }

        let dets = if detections.len() > MAX_DETECTIONS_PER_UPDATE {
            stats.truncated = (detections.len() - MAX_DETECTIONS_PER_UPDATE) as u16;
            self.totals.truncated = self
                .totals
                .truncated
                .saturating_add(u32::from(stats.truncated));
            &detections[..MAX_DETECTIONS_PER_UPDATE]
        } else {
            detections
        };
        let mut det_ok = [false; MAX_DETECTIONS_PER_UPDATE];
        for (i, d) in dets.iter().enumerate() {
            det_ok[i] = d.is_finite();
            if !det_ok[i] {
                stats.rejected += 1;
            }
        }
        self.totals.rejected = self
            .totals
            .rejected
            .saturating_add(u32::from(stats.rejected));

        // Gated candidates: per track its best CANDIDATES detections, sorted by distance.
        let mut cands = [[(f32::INFINITY, 0u8); CANDIDATES]; N];
        for (ti, slot) in self.slots.iter().enumerate() {
            let Some(t) = slot else { continue };
            let Some(s_inv) = innovation_inverse(t, &self.params) else {
                continue;
            };
            let best = &mut cands[ti];
            for (di, d) in dets.iter().enumerate() {
                if !det_ok[di] {
                    continue;
                }
                let [sx, sy] = d.seen_part();
                let nu = Vector2::new(sx - t.x[0], sy - t.x[1]);
                if nu.norm_squared() > self.params.gate_m * self.params.gate_m {
                    continue;
                }
                let d2 = (nu.transpose() * s_inv * nu)[0];
                if d2.is_nan() || d2 > self.params.gate_chi2 {
                    continue;
                }
                let mut k = CANDIDATES;
                while k > 0 && best[k - 1].0 > d2 {
                    k -= 1;
                }
                if k < CANDIDATES {
                    let mut j = CANDIDATES - 1;
                    while j > k {
                        best[j] = best[j - 1];
                        j -= 1;
                    }
                    best[k] = (d2, di as u8);
                }
            }
        }

        // Greedy global nearest neighbour: repeatedly take the closest free (track, detection)
        // pair among the candidates; ties go to the lower slot, then the lower detection.
        let mut track_used = [false; N];
        let mut det_used = [false; MAX_DETECTIONS_PER_UPDATE];
        loop {
            let mut best: Option<(f32, usize, usize)> = None;
            for (ti, c) in cands.iter().enumerate() {
                if track_used[ti] {
                    continue;
                }
                let free = c
                    .iter()
                    .find(|&&(d2, di)| d2.is_finite() && !det_used[usize::from(di)]);
                if let Some(&(d2, di)) = free {
                    if best.is_none_or(|(b, _, _)| d2 < b) {
                        best = Some((d2, ti, usize::from(di)));
                    }
                }
            }
            let Some((_, ti, di)) = best else { break };
            track_used[ti] = true;
            det_used[di] = true;
            if let Some(t) = self.slots[ti].as_mut() {
                correct(t, &dets[di], now, &self.params);
                stats.associated += 1;
            }
        }

        // Misses and deaths.
        for (ti, slot) in self.slots.iter_mut().enumerate() {
            let Some(t) = slot else { continue };
            if track_used[ti] {
                continue;
            }
            t.misses = t.misses.saturating_add(1);
            let dead = match t.state {
                TrackState::Tentative => true,
                _ => t.misses > self.params.max_coast,
            };
            if dead {
                *slot = None;
                stats.died += 1;
            } else {
                t.state = TrackState::Coasted;
            }
        }

        // Births.
        for (di, d) in dets.iter().enumerate() {
            if !det_ok[di] || det_used[di] {
                continue;
            }
            let Some(free) = self.slots.iter().position(Option::is_none) else {
                stats.table_full += 1;
                continue;
            };
            let id = self.fresh_id();
            self.slots[free] = Some(birth(id, d, now, &self.params));
            stats.born += 1;
        }
        self.totals.table_full = self
            .totals
            .table_full
            .saturating_add(u32::from(stats.table_full));
        if stats.table_full > 0 || stats.rejected > 0 {
            log::debug!(
                "track: {} detections not tracked (table of {N} full, memory.toml [tracks] \
                 max_tracks), {} rejected as invalid",
                stats.table_full,
                stats.rejected
            );
        }
        stats
    }

    /// The next id not used by a live track (ids cycle through 0..=254).
    fn fresh_id(&mut self) -> u8 {
        for _ in 0..255 {
            let id = self.next_id;
            self.next_id = if id >= 254 { 0 } else { id + 1 };
            if self.get(id).is_none() {
                return id;
            }
        }
        // More than 255 live tracks is impossible for N <= 255; fall back to the counter.
        self.next_id
    }
}

fn finite_or(v: f32, d: f32) -> f32 {
    if v.is_finite() {
        v
    } else {
        d
    }
}

fn meas_var(t_x: f32, t_y: f32, p: &TrackParams) -> f32 {
    let range = libm::sqrtf(t_x * t_x + t_y * t_y);
    let s = p.meas_noise_m + p.meas_noise_per_m * range;
    (s * s).max(1e-6)
}

const H: Matrix2x4<f32> = Matrix2x4::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0);

fn innovation_inverse(t: &Track, p: &TrackParams) -> Option<Matrix2<f32>> {
    let r = Matrix2::identity() * meas_var(t.x[0], t.x[1], p);
    let s = H * t.p * H.transpose() + r;
    s.try_inverse().filter(|m| m.iter().all(|v| v.is_finite()))
}

fn predict(t: &mut Track, dt: f32, ego: EgoMotion, p: &TrackParams) {
    let dpsi = ego.yaw_rate_rps * dt;
    let (s, c) = libm::sincosf(dpsi);
    // Vehicle displacement over the arc, in the old frame.
    let dist = ego.speed_mps * dt;
    let (sh, ch) = libm::sincosf(0.5 * dpsi);
    let (dx, dy) = (dist * ch, dist * sh);
    // Rotation of old-frame vectors into the new frame: R(-dpsi).
    let r = Matrix2::new(c, s, -s, c);
    let mut f = Matrix4::zeros();
    f.fixed_view_mut::<2, 2>(0, 0).copy_from(&r);
    f.fixed_view_mut::<2, 2>(0, 2).copy_from(&(r * dt));
    f.fixed_view_mut::<2, 2>(2, 2).copy_from(&r);
    let shift = r * Vector2::new(dx, dy);
    let mut x = f * t.x;
    x[0] -= shift[0];
    x[1] -= shift[1];
    let q = p.accel_noise * p.accel_noise;
    let (dt2, dt3, dt4) = (dt * dt, dt * dt * dt, dt * dt * dt * dt);
    let mut qm = Matrix4::zeros();
    for i in 0..2 {
        qm[(i, i)] = dt4 / 4.0 * q;
        qm[(i, i + 2)] = dt3 / 2.0 * q;
        qm[(i + 2, i)] = dt3 / 2.0 * q;
        qm[(i + 2, i + 2)] = dt2 * q;
    }
    let pn = f * t.p * f.transpose() + qm;
    if x.iter().all(|v| v.is_finite()) && pn.iter().all(|v| v.is_finite()) {
        t.x = x;
        t.p = pn;
        t.yaw = wrap_angle(t.yaw - dpsi);
        let c = r * Vector2::new(t.completion[0], t.completion[1]);
        t.completion = [c[0], c[1]];
    }
}

fn correct(t: &mut Track, d: &Detection, now: Instant, p: &TrackParams) {
    let r = Matrix2::identity() * meas_var(d.x, d.y, p);
    let s = H * t.p * H.transpose() + r;
    // A box cut by the region's edge: the centre implied by its uncut face and the track's
    // (uncut) length. The filter measures the seen part (the centre less the completion).
    let half = 0.5 * t.size[0];
    let [sx, sy] = d.seen_part();
    let mx = match d.clip {
        Clip::None => sx,
        Clip::Rear => sx + 0.5 * d.length.max(0.0) - half,
        Clip::Front => sx - 0.5 * d.length.max(0.0) + half,
    };
    if let Some(s_inv) = s.try_inverse() {
        let k = t.p * H.transpose() * s_inv;
        let nu = Vector2::new(mx - t.x[0], sy - t.x[1]);
        let x = t.x + k * nu;
        // Joseph form keeps P symmetric positive definite.
        let i_kh = Matrix4::identity() - k * H;
        let pn = i_kh * t.p * i_kh.transpose() + k * r * k.transpose();
        if x.iter().all(|v| v.is_finite()) && pn.iter().all(|v| v.is_finite()) {
            t.x = x;
            t.p = pn;
        }
    }
    let a = p.size_alpha.clamp(0.0, 1.0);
    // A cut box's length is the visible part only: keep the track's length then.
    let length = if d.clip == Clip::None {
        d.length.max(0.0)
    } else {
        t.size[0].max(d.length.max(0.0))
    };
    let meas = [length, d.width.max(0.0), d.height.max(0.0)];
    for (s, m) in t.size.iter_mut().zip(meas) {
        *s += a * (m - *s);
    }
    for (c, m) in t.completion.iter_mut().zip(d.completion) {
        *c += a * (m - *c);
    }
    t.z = d.z;
    t.yaw = wrap_angle(d.yaw);
    update_class(t, d, p.class_alpha);
    t.points = d.points;
    t.hits = t.hits.saturating_add(1);
    t.misses = 0;
    t.last_seen = now;
    t.state = if t.hits >= u32::from(p.confirm_hits) {
        TrackState::Confirmed
    } else {
        TrackState::Tentative
    };
}

fn birth(id: u8, d: &Detection, now: Instant, p: &TrackParams) -> Track {
    let pv = meas_var(d.x, d.y, p);
    let vv = p.init_vel_std * p.init_vel_std;
    Track {
        id,
        state: if p.confirm_hits <= 1 {
            TrackState::Confirmed
        } else {
            TrackState::Tentative
        },
        x: {
            let [sx, sy] = d.seen_part();
            Vector4::new(sx, sy, 0.0, 0.0)
        },
        p: Matrix4::from_diagonal(&Vector4::new(pv, pv, vv, vv)),
        z: d.z,
        size: [d.length.max(0.0), d.width.max(0.0), d.height.max(0.0)],
        completion: d.completion,
        yaw: wrap_angle(d.yaw),
        class: d.class,
        bel: d.bel.clamp(0.0, 1.0),
        pl: d.pl.clamp(0.0, 1.0),
        class_evidence: measured_evidence(d),
        points: d.points,
        hits: 1,
        misses: 0,
        born: now,
        last_seen: now,
    }
}

/// The class evidence of one measurement ([`Track::class_evidence`]).
fn measured_evidence(d: &Detection) -> [[f32; 2]; CLASS_CODES] {
    let c = usize::from(d.class);
    if !has_class_evidence(d) {
        return [[0.0, 1.0]; CLASS_CODES];
    }
    let (bel, pl) = (d.bel.clamp(0.0, 1.0), d.pl.clamp(0.0, 1.0));
    let mut e = [[0.0, 1.0 - bel]; CLASS_CODES];
    e[0] = [0.0, 1.0];
    e[c] = [bel, pl];
    e
}

/// Whether `d` names a class (not *undecided*, within [`CLASS_CODES`]).
fn has_class_evidence(d: &Detection) -> bool {
    d.class != 0 && usize::from(d.class) < CLASS_CODES
}

/// The track's class after measurement `d`: smoothed evidence with weight `alpha`, the class
/// of highest smoothed belief reported (ties to the measured class). With `alpha` ≥ 1 (or not
/// finite) the measurement's class, belief and plausibility as they came.
fn update_class(t: &mut Track, d: &Detection, alpha: f32) {
    if alpha.is_nan() || alpha >= 1.0 {
        t.class_evidence = measured_evidence(d);
        (t.class, t.bel, t.pl) = (d.class, d.bel.clamp(0.0, 1.0), d.pl.clamp(0.0, 1.0));
        return;
    }
    if !has_class_evidence(d) {
        return; // no class evidence: the track keeps what it had
    }
    let a = alpha.max(0.0);
    let m = measured_evidence(d);
    for (e, m) in t.class_evidence.iter_mut().zip(m).skip(1) {
        e[0] += a * (m[0] - e[0]);
        e[1] += a * (m[1] - e[1]);
    }
    let mut best = usize::from(d.class);
    for (k, e) in t.class_evidence.iter().enumerate().skip(1) {
        if e[0] > t.class_evidence[best][0] {
            best = k;
        }
    }
    let [b, p] = t.class_evidence[best];
    (t.class, t.bel, t.pl) = (best as u8, b, p);
}

/// `a` wrapped into [−π, π).
pub fn wrap_angle(a: f32) -> f32 {
    if !a.is_finite() {
        return 0.0;
    }
    let two_pi = 2.0 * core::f32::consts::PI;
    let w = a - two_pi * libm::floorf((a + core::f32::consts::PI) / two_pi);
    if w >= core::f32::consts::PI {
        w - two_pi
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(x: f32, y: f32) -> Detection {
        Detection {
            x,
            y,
            length: 1.0,
            width: 1.0,
            height: 1.5,
            class: 2,
            bel: 0.6,
            pl: 0.9,
            points: 40,
            ..Default::default()
        }
    }

    fn ms(t: i64) -> Instant {
        Instant::from_millis(t)
    }

    #[test]
    fn birth_confirmation_and_stable_id() {
        let mut tt: TrackTable<8> = TrackTable::new(TrackParams::default());
        let ego = EgoMotion::default();
        let s = tt.update(ms(0), ego, &[det(10.0, 0.0)]);
        assert_eq!((s.born, tt.len()), (1, 1));
        let id = tt.iter().next().unwrap().id;
        assert_eq!(tt.iter().next().unwrap().state, TrackState::Tentative);
        tt.update(ms(100), ego, &[det(10.0, 0.05)]);
        tt.update(ms(200), ego, &[det(10.0, 0.0)]);
        let t = tt.iter().next().unwrap();
        assert_eq!((t.id, t.state, t.hits), (id, TrackState::Confirmed, 3));
        assert_eq!(tt.len(), 1);
    }

    #[test]
    fn tentative_dies_at_first_miss_confirmed_coasts_then_dies() {
        let p = TrackParams {
            max_coast: 2,
            ..Default::default()
        };
        let mut tt: TrackTable<8> = TrackTable::new(p);
        let ego = EgoMotion::default();
        tt.update(ms(0), ego, &[det(5.0, 0.0)]);
        let s = tt.update(ms(100), ego, &[]);
        assert_eq!((s.died, tt.len()), (1, 0));
        for k in 0..3 {
            tt.update(ms(200 + 100 * k), ego, &[det(5.0, 0.0)]);
        }
        assert!(tt.iter().next().unwrap().is_confirmed());
        tt.update(ms(600), ego, &[]);
        assert_eq!(tt.iter().next().unwrap().state, TrackState::Coasted);
        tt.update(ms(700), ego, &[]);
        assert_eq!(tt.len(), 1);
        let s = tt.update(ms(800), ego, &[]);
        assert_eq!((s.died, tt.len()), (1, 0));
    }

    #[test]
    fn velocity_converges_for_a_moving_obstacle() {
        let mut tt: TrackTable<8> = TrackTable::new(TrackParams::default());
        let ego = EgoMotion::default();
        for k in 0..30 {
            let t = k as f32 * 0.1;
            tt.update(ms(100 * k), ego, &[det(20.0 - 2.0 * t, 1.0 + 0.5 * t)]);
        }
        let t = tt.iter().next().unwrap();
        assert!((t.velocity()[0] + 2.0).abs() < 0.1, "vx {:?}", t.velocity());
        assert!((t.velocity()[1] - 0.5).abs() < 0.1, "vy {:?}", t.velocity());
        let ttc = t.time_to_collision(0.0, 0.0).unwrap();
        let expect = (t.x[0] - 0.5 * t.size[0]) / 2.0;
        assert!((ttc - expect).abs() < 0.2, "{ttc} vs {expect}");
    }

    #[test]
    fn static_obstacle_seen_from_a_moving_vehicle_has_zero_ground_speed() {
        let mut tt: TrackTable<8> = TrackTable::new(TrackParams::default());
        let ego = EgoMotion {
            speed_mps: 5.0,
            yaw_rate_rps: 0.0,
        };
        for k in 0..20 {
            let x = 30.0 - 5.0 * 0.1 * k as f32;
            tt.update(ms(100 * k), ego, &[det(x, 2.0)]);
        }
        let t = tt.iter().next().unwrap();
        assert!(t.velocity()[0].abs() < 0.1, "{:?}", t.velocity());
        assert!((t.relative_velocity(5.0)[0] + 5.0).abs() < 0.1);
        let ttc = t.time_to_collision(5.0, 0.0).unwrap();
        assert!((ttc - (t.x[0] - 0.5) / 5.0).abs() < 0.05);
    }

    /// A parked car 23 m ahead of a vehicle driving at 3 m/s, of which the sensor sees the
    /// 1 m deep rear (near face 23 m), called car in every other cycle only: completed to
    /// 4.4 m then (centre 1.7 m farther), the seen part's box in between. Measured by the box
    /// centre, every flicker is a 1.7 m jump of a young track: read as motion toward the
    /// vehicle (the filter's velocity swings by metres per second) and a time to collision
    /// far below the 7.7 s at the vehicle's own speed. Measured by the seen part, it is a
    /// change of shape: the car stands still and its near face stays where it is.
    #[test]
    fn a_completion_that_flickers_is_a_change_of_shape_not_motion() {
        let mut tt: TrackTable<8> = TrackTable::new(TrackParams::default());
        let v = 3.0;
        let ego = EgoMotion {
            speed_mps: v,
            yaw_rate_rps: 0.0,
        };
        let mut worst_v: f32 = 0.0;
        let mut worst_face: f32 = 0.0;
        let mut worst_ttc = f32::INFINITY;
        for k in 0..20 {
            let near = 23.0 - v * 0.1 * k as f32;
            let seen = near + 0.5;
            let d = if k % 2 == 0 {
                Detection {
                    x: near + 2.2,
                    length: 4.4,
                    width: 1.8,
                    class: 1, // car: completed
                    completion: [1.7, 0.0],
                    ..det(0.0, 0.0)
                }
            } else {
                Detection {
                    x: seen,
                    length: 1.0,
                    width: 1.8,
                    class: 9, // other: the seen part only
                    ..det(0.0, 0.0)
                }
            };
            tt.update(ms(100 * k), ego, &[d]);
            assert_eq!(tt.len(), 1, "one track at cycle {k}");
            let t = tt.iter().next().unwrap();
            if k >= 2 {
                worst_v = worst_v.max(t.velocity()[0].abs());
                // The reported box's near face (centre less half the smoothed length).
                worst_face = worst_face.max((t.position()[0] - 0.5 * t.size[0] - near).abs());
                worst_ttc = worst_ttc.min(t.time_to_collision(v, 0.0).unwrap_or(f32::INFINITY));
            }
        }
        assert!(
            worst_v < 0.3,
            "ground speed read from the flicker: {worst_v} m/s"
        );
        assert!(worst_face < 0.05, "near face moved by {worst_face} m");
        let at_last = (23.0 - v * 1.9) / v;
        assert!(
            worst_ttc > at_last - 0.2,
            "time to collision {worst_ttc} s (the vehicle's own: {at_last} s at the last cycle)"
        );
        let t = tt.iter().next().unwrap();
        assert!(
            t.completion[0] > 0.5 && t.completion[0] < 1.2,
            "smoothed completion {:?}",
            t.completion
        );
    }

    /// A pedestrian whose single cycles are sometimes called cyclist or undecided: the
    /// smoothed class stays pedestrian, with a belief and plausibility between the
    /// measurements'; with `class_alpha` 1 the track reports every cycle's class as it came.
    #[test]
    fn the_class_is_smoothed_over_the_track_and_a_stray_call_does_not_flip_it() {
        let calls = [
            (2u8, 0.6f32, 0.9f32),
            (2, 0.5, 0.8),
            (3, 0.4, 0.7),
            (0, 0.0, 1.0),
            (2, 0.6, 0.9),
            (3, 0.45, 0.75),
        ];
        let run = |alpha: f32| {
            let mut tt: TrackTable<8> = TrackTable::new(TrackParams {
                class_alpha: alpha,
                ..TrackParams::default()
            });
            let mut out = Vec::new();
            for (k, &(class, bel, pl)) in calls.iter().enumerate() {
                let d = Detection {
                    class,
                    bel,
                    pl,
                    ..det(8.0, 0.0)
                };
                tt.update(ms(100 * k as i64), EgoMotion::default(), &[d]);
                let t = tt.iter().next().unwrap();
                out.push((t.class, t.bel, t.pl));
            }
            out
        };
        let smooth = run(CLASS_ALPHA);
        assert!(smooth.iter().all(|&(c, ..)| c == 2), "{smooth:?}");
        for &(_, bel, pl) in &smooth {
            assert!(
                (0.0..=0.6).contains(&bel) && bel <= pl && pl <= 1.0,
                "{smooth:?}"
            );
        }
        let raw = run(1.0);
        let classes: Vec<u8> = raw.iter().map(|r| r.0).collect();
        assert_eq!(classes, [2, 2, 3, 0, 2, 3]);
        assert_eq!(raw[2], (3, 0.4, 0.7));
    }

    #[test]
    fn turning_vehicle_rotates_static_obstacle_into_new_frame() {
        // Vehicle turns left on the spot: a static obstacle ahead moves to the right.
        // (Born confirmed: a tentative track would die at this miss.)
        let mut tt: TrackTable<8> = TrackTable::new(TrackParams {
            confirm_hits: 1,
            ..Default::default()
        });
        tt.update(ms(0), EgoMotion::default(), &[det(10.0, 0.0)]);
        tt.update(
            ms(100),
            EgoMotion {
                speed_mps: 0.0,
                yaw_rate_rps: 1.0,
            },
            &[],
        );
        let t = tt.iter().next().unwrap();
        let (s, c) = libm::sincosf(-0.1);
        assert!(
            (t.x[0] - 10.0 * c).abs() < 1e-3 && (t.x[1] - 10.0 * s).abs() < 1e-3,
            "{:?}",
            t.x
        );
    }

    #[test]
    fn two_obstacles_keep_their_ids_and_far_detection_is_a_new_track() {
        let mut tt: TrackTable<8> = TrackTable::new(TrackParams::default());
        let ego = EgoMotion::default();
        tt.update(ms(0), ego, &[det(10.0, -2.0), det(10.0, 2.0)]);
        let ids: [(u8, f32); 2] = {
            let mut v = tt.iter().map(|t| (t.id, t.x[1]));
            [v.next().unwrap(), v.next().unwrap()]
        };
        for k in 1..10 {
            // order of detections swapped every step
            let d = if k % 2 == 0 {
                [det(10.0, 2.0), det(10.0, -2.0)]
            } else {
                [det(10.0, -2.0), det(10.0, 2.0)]
            };
            tt.update(ms(100 * k), ego, &d);
        }
        for (id, y) in ids {
            assert!((tt.get(id).unwrap().x[1] - y).abs() < 0.1);
        }
        let s = tt.update(
            ms(1000),
            ego,
            &[det(10.0, -2.0), det(10.0, 2.0), det(30.0, 0.0)],
        );
        assert_eq!((s.associated, s.born), (2, 1));
    }

    #[test]
    fn bad_input_is_counted_not_panicking() {
        let mut tt: TrackTable<2> = TrackTable::new(TrackParams::default());
        let ego = EgoMotion {
            speed_mps: f32::NAN,
            yaw_rate_rps: f32::INFINITY,
        };
        let mut bad = det(1.0, 1.0);
        bad.x = f32::NAN;
        let s = tt.update(
            ms(0),
            ego,
            &[bad, det(1.0, 0.0), det(20.0, 0.0), det(40.0, 0.0)],
        );
        assert_eq!((s.rejected, s.born, s.table_full), (1, 2, 1));
        let s = tt.update(ms(-100), ego, &[det(1.0, 0.0), det(20.0, 0.0)]);
        assert!(s.time_backwards);
        let s = tt.update(ms(100), ego, &[det(1.0, 0.0), det(20.0, 0.0)]);
        assert_eq!(s.associated, 2);
        assert!(tt.iter().all(|t| t.x.iter().all(|v| v.is_finite())));
        let many = [det(1.0, 0.0); 300];
        let s = tt.update(ms(200), EgoMotion::default(), &many);
        assert_eq!(s.truncated, 45);
        assert_eq!(tt.totals().rejected, 1);
        assert_eq!(tt.totals().time_backwards, 1);
    }

    #[test]
    fn ids_are_unique_and_recycled_after_254() {
        let p = TrackParams {
            confirm_hits: 1,
            max_coast: 0,
            ..Default::default()
        };
        let mut tt: TrackTable<4> = TrackTable::new(p);
        let mut seen = [0u32; 256];
        for k in 0..300 {
            // one obstacle far from the previous one each step: the old dies, a new is born
            let x = if k % 2 == 0 { 5.0 } else { 50.0 };
            tt.update(ms(100 * k), EgoMotion::default(), &[det(x, 0.0)]);
            for t in tt.iter() {
                seen[usize::from(t.id)] += 1;
            }
        }
        assert_eq!(seen[255], 0, "255 means 'none' on the bus");
        assert!(seen[..255].iter().all(|&c| c >= 1));
    }

    #[test]
    fn wrap_angle_range() {
        for a in [-10.0f32, -3.2, -1.0, 0.0, 3.1, 3.2, 7.0, 100.0] {
            let w = wrap_angle(a);
            assert!(
                (-core::f32::consts::PI..core::f32::consts::PI).contains(&w),
                "{a} -> {w}"
            );
            assert!((libm::sinf(w) - libm::sinf(a)).abs() < 1e-3);
        }
        assert_eq!(wrap_angle(f32::NAN), 0.0);
    }

    #[test]
    fn table_fits_its_budget_region() {
        const { assert!(TrackTable::<MAX_TRACKS>::BYTES <= budget::TRACKS_BUDGET_BYTES) };
        assert!(
            TrackTable::<MAX_TRACKS>::BYTES >= MAX_TRACKS * core::mem::size_of::<Option<Track>>()
        );
    }

    #[test]
    fn a_static_wall_cut_by_the_region_edge_stays_static() {
        // A 6 m wall beside the lane, passed at 8 m/s; the region starts at x = 0, so once
        // its rear end passes, only [0, front] is seen: the visible centre moves at 4 m/s.
        let run = |flag: bool| {
            let mut tt: TrackTable<8> = TrackTable::new(TrackParams::default());
            let ego = EgoMotion {
                speed_mps: 8.0,
                yaw_rate_rps: 0.0,
            };
            for k in 0..14 {
                let centre = 7.0 - 0.8 * k as f32;
                let (rear, front) = ((centre - 3.0).max(0.0), centre + 3.0);
                let d = Detection {
                    x: 0.5 * (rear + front),
                    y: -8.0,
                    length: front - rear,
                    width: 0.2,
                    height: 1.0,
                    pl: 0.9,
                    clip: if flag && centre - 3.0 <= 0.0 {
                        Clip::Rear
                    } else {
                        Clip::None
                    },
                    ..Default::default()
                };
                tt.update(Instant::from_millis(100 * k), ego, &[d]);
            }
            let vx = tt.iter().next().map(|t| t.x[2]).unwrap();
            vx
        };
        let with_clip = run(true);
        let without = run(false);
        assert!(
            with_clip.abs() < 0.3,
            "static wall over ground: {with_clip} m/s"
        );
        assert!(
            without > 2.0,
            "the cut centre alone looks like motion: {without} m/s"
        );
    }
}
