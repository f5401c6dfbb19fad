//! The vehicle pose filter (no_std): an extended Kalman filter over the planar pose and its
//! rates, fed by the vehicle bus (speed and yaw rate of `VEH_Motion`), an IMU yaw rate
//! (`VEH_Imu`) and GNSS fixes (`VEH_GnssPos`) where they come.
//!
//! State `[x, y, ψ, v, ω]`: position (m) and heading (rad) in a world frame fixed at start
//! (the vehicle frame at the first update, or the local east-north plane of the GNSS when
//! fixes come), speed over ground (m/s, forward) and yaw rate (rad/s, left). Prediction is the
//! constant-turn-rate-and-velocity model (midpoint heading); process noise is white
//! longitudinal acceleration, white yaw acceleration and a small position random walk
//! (wheel slip, a speed signal's scale error) so GNSS can pull the position back. Each measurement is a scalar update
//! (GNSS east and north as two), in the order they arrive; a measurement older than the
//! filter's time is applied at the filter's time (the bus delivers them in order, so the
//! error is one frame period at most).
//!
//! Two poses come out, as in an odometry frame and a map frame (ROS REP 105):
//! - the **local pose** ([`PoseFilter::pose`], [`PoseFilter::pose_at`]) integrates the
//!   filter's rates and takes the small corrections a rate measurement makes to the pose,
//!   but never a GNSS fix's, so it is continuous: without GNSS it is the world pose. Everything that places data of one
//!   moment against another (the scan accumulator, the camera's projection, the water voids)
//!   uses it; a jump there would move every held scan against the newest and make parked
//!   objects look as if they moved (after a stale gap the dead-reckoned position is metres
//!   off and the first fixes pull it back over several cycles).
//! - the **world pose** ([`PoseFilter::world_pose`]) is the filter's mean, GNSS-corrected,
//!   for whoever needs a position on the map; it may jump.
//!
//! [`PoseFilter::pose_at`] gives the local pose at any time near the filter's (a scan's time)
//! without changing the filter: it is propagated forward or backward with the current rates.
//! Non-finite measurements are refused and counted; no panic, no allocation, no clock.

use nalgebra::{Matrix5, Vector5};

use crate::time::Instant;

/// A planar pose in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose2 {
    /// Position (m).
    pub x: f32,
    /// Position (m).
    pub y: f32,
    /// Heading (rad, from the world x axis, left positive).
    pub yaw: f32,
}

impl Pose2 {
    /// A vehicle-frame point `(x, y)` in the world frame.
    pub fn to_world(&self, x: f32, y: f32) -> (f32, f32) {
        let (s, c) = libm::sincosf(self.yaw);
        (self.x + c * x - s * y, self.y + s * x + c * y)
    }

    /// A world point `(x, y)` in this pose's vehicle frame.
    pub fn to_vehicle(&self, x: f32, y: f32) -> (f32, f32) {
        let (s, c) = libm::sincosf(self.yaw);
        let (dx, dy) = (x - self.x, y - self.y);
        (c * dx + s * dy, -s * dx + c * dy)
    }
}

/// Noise parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseParams {
    /// Longitudinal acceleration noise (m/s², standard deviation).
    pub accel_std: f32,
    /// Yaw acceleration noise (rad/s², standard deviation).
    pub yaw_accel_std: f32,
    /// Wheel-speed noise (m/s).
    pub speed_std: f32,
    /// Vehicle yaw-rate noise (rad/s).
    pub yaw_rate_std: f32,
    /// IMU yaw-rate noise (rad/s).
    pub imu_yaw_rate_std: f32,
    /// GNSS position noise per axis (m).
    pub gnss_std_m: f32,
    /// Position random walk (m per √s): wheel slip, the speed signal's scale error.
    pub position_walk: f32,
}

impl Default for PoseParams {
    /// 2 m/s², 1 rad/s², 0.05 m/s, 0.01 rad/s, 0.005 rad/s, 1 m, 0.3 m/√s.
    fn default() -> Self {
        Self {
            accel_std: 2.0,
            yaw_accel_std: 1.0,
            speed_std: 0.05,
            yaw_rate_std: 0.01,
            imu_yaw_rate_std: 0.005,
            gnss_std_m: 1.0,
            position_walk: 0.3,
        }
    }
}

/// Counters of the filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PoseStats {
    /// Measurements used.
    pub updates: u32,
    /// Measurements refused (non-finite, or they made the filter non-finite).
    pub refused: u32,
    /// GNSS fixes used.
    pub gnss_fixes: u32,
}

/// The pose filter.
#[derive(Debug, Clone)]
pub struct PoseFilter {
    params: PoseParams,
    x: Vector5<f32>,
    p: Matrix5<f32>,
    /// The local pose: the rates integrated, never corrected.
    local: Pose2,
    t: Option<Instant>,
    gnss_origin: Option<(f64, f64)>,
    stats: PoseStats,
}

const X: usize = 0;
const Y: usize = 1;
const YAW: usize = 2;
const V: usize = 3;
const W: usize = 4;

impl PoseFilter {
    /// A filter at the origin, at rest, with a small position / heading uncertainty and a
    /// large speed / yaw-rate one.
    pub fn new(params: PoseParams) -> Self {
        Self {
            params,
            x: Vector5::zeros(),
            p: Matrix5::from_diagonal(&Vector5::new(0.01, 0.01, 0.0001, 100.0, 1.0)),
            local: Pose2::default(),
            t: None,
            gnss_origin: None,
            stats: PoseStats::default(),
        }
    }

    /// The filter's time (of its last prediction), `None` before the first input.
    pub fn time(&self) -> Option<Instant> {
        self.t
    }

    /// Counters.
    pub fn stats(&self) -> PoseStats {
        self.stats
    }

    /// Speed (m/s) and yaw rate (rad/s) estimates.
    pub fn rates(&self) -> (f32, f32) {
        (self.x[V], self.x[W])
    }

    /// The local (continuous) pose at the filter's time.
    pub fn pose(&self) -> Pose2 {
        self.local
    }

    /// The world pose at the filter's time: the filter's mean, GNSS-corrected where fixes
    /// come (it may jump; see the module notes).
    pub fn world_pose(&self) -> Pose2 {
        Pose2 {
            x: self.x[X],
            y: self.x[Y],
            yaw: self.x[YAW],
        }
    }

    /// The local pose at `t` (propagated with the current rates, forward or backward).
    pub fn pose_at(&self, t: Instant) -> Pose2 {
        let dt = match self.t {
            Some(ft) => t.since(ft).as_secs_f32().clamp(-1.0, 1.0),
            None => 0.0,
        };
        advance(self.local, self.x[V], self.x[W], dt)
    }

    /// Propagates the filter to `t` (no-op when `t` is not later than the filter's time).
    pub fn predict_to(&mut self, t: Instant) {
        let Some(ft) = self.t else {
            self.t = Some(t);
            return;
        };
        if t <= ft {
            return;
        }
        let dt = t.since(ft).as_secs_f32().min(5.0);
        let (v, yaw) = (self.x[V], self.x[YAW] + 0.5 * self.x[W] * dt);
        let (s, c) = libm::sincosf(yaw);
        let mut f = Matrix5::identity();
        f[(X, YAW)] = -v * s * dt;
        f[(X, V)] = c * dt;
        f[(X, W)] = -v * s * 0.5 * dt * dt;
        f[(Y, YAW)] = v * c * dt;
        f[(Y, V)] = s * dt;
        f[(Y, W)] = v * c * 0.5 * dt * dt;
        f[(YAW, W)] = dt;
        let qa = self.params.accel_std * self.params.accel_std;
        let qw = self.params.yaw_accel_std * self.params.yaw_accel_std;
        let mut q = Matrix5::zeros();
        let walk = self.params.position_walk * self.params.position_walk * dt;
        q[(X, X)] = walk;
        q[(Y, Y)] = walk;
        q[(V, V)] = qa * dt * dt;
        q[(W, W)] = qw * dt * dt;
        q[(YAW, YAW)] = qw * dt * dt * dt * dt / 4.0;
        q[(YAW, W)] = qw * dt * dt * dt / 2.0;
        q[(W, YAW)] = q[(YAW, W)];
        let xn = motion(&self.x, dt);
        let pn = f * self.p * f.transpose() + q;
        if xn.iter().all(|v| v.is_finite()) && pn.iter().all(|v| v.is_finite()) {
            self.local = advance(self.local, self.x[V], self.x[W], dt);
            self.x = xn;
            self.p = pn;
        }
        self.t = Some(t);
    }

    fn scalar_update(&mut self, i: usize, z: f32, std: f32) -> bool {
        if !z.is_finite() {
            self.stats.refused += 1;
            return false;
        }
        let r = (std * std).max(1e-9);
        let s = self.p[(i, i)] + r;
        let k = self.p.column(i) / s;
        let nu = z - self.x[i];
        let xn = self.x + k * nu;
        let mut h = nalgebra::RowVector5::zeros();
        h[i] = 1.0;
        let ikh = Matrix5::identity() - k * h;
        let pn = ikh * self.p * ikh.transpose() + k * r * k.transpose();
        if xn.iter().all(|v| v.is_finite()) && pn.iter().all(|v| v.is_finite()) {
            self.x = xn;
            self.p = pn;
            self.stats.updates += 1;
            true
        } else {
            self.stats.refused += 1;
            false
        }
    }

    /// A wheel speed (m/s) and vehicle yaw rate (rad/s) at `t`; `None` for a signal the
    /// vehicle marks invalid.
    pub fn motion(&mut self, t: Instant, speed_mps: Option<f32>, yaw_rate_rps: Option<f32>) {
        self.predict_to(t);
        let before = self.world_pose();
        if let Some(v) = speed_mps {
            self.scalar_update(V, v, self.params.speed_std);
        }
        if let Some(w) = yaw_rate_rps {
            self.scalar_update(W, w, self.params.yaw_rate_std);
        }
        self.follow_rate_update(before);
    }

    /// An IMU yaw rate (rad/s) at `t`.
    pub fn imu_yaw_rate(&mut self, t: Instant, yaw_rate_rps: f32) {
        self.predict_to(t);
        let before = self.world_pose();
        self.scalar_update(W, yaw_rate_rps, self.params.imu_yaw_rate_std);
        self.follow_rate_update(before);
    }

    /// A rate measurement also moves the pose a little through its correlation with the
    /// rates (the distance driven since the last one, corrected): the local pose takes that
    /// small step too, so that without GNSS the two poses are the same.
    fn follow_rate_update(&mut self, before: Pose2) {
        let after = self.world_pose();
        self.local.x += after.x - before.x;
        self.local.y += after.y - before.y;
        self.local.yaw = wrap(self.local.yaw + wrap(after.yaw - before.yaw));
    }

    /// A GNSS fix (local east and north, m) at `t`. The first fix fixes the world origin
    /// at the current position estimate, so the world frame stays continuous.
    pub fn gnss(&mut self, t: Instant, east_m: f64, north_m: f64) {
        if !(east_m.is_finite() && north_m.is_finite()) {
            self.stats.refused += 1;
            return;
        }
        self.predict_to(t);
        let (e0, n0) = *self.gnss_origin.get_or_insert((
            east_m - f64::from(self.x[X]),
            north_m - f64::from(self.x[Y]),
        ));
        let std = self.params.gnss_std_m;
        self.scalar_update(X, (east_m - e0) as f32, std);
        self.scalar_update(Y, (north_m - n0) as f32, std);
        self.stats.gnss_fixes += 1;
    }
}

fn wrap(a: f32) -> f32 {
    use core::f32::consts::PI;
    if !a.is_finite() {
        return 0.0;
    }
    let r = libm::remainderf(a, 2.0 * PI);
    if r >= PI {
        r - 2.0 * PI
    } else {
        r
    }
}

/// The CTRV mean propagation by `dt` (s, may be negative).
fn motion(x: &Vector5<f32>, dt: f32) -> Vector5<f32> {
    let p = advance(
        Pose2 {
            x: x[X],
            y: x[Y],
            yaw: x[YAW],
        },
        x[V],
        x[W],
        dt,
    );
    Vector5::new(p.x, p.y, p.yaw, x[V], x[W])
}

/// A pose moved by `dt` (s, may be negative) at speed `v` and yaw rate `w` (midpoint heading).
fn advance(p: Pose2, v: f32, w: f32, dt: f32) -> Pose2 {
    let yaw = p.yaw + 0.5 * w * dt;
    let (s, c) = libm::sincosf(yaw);
    Pose2 {
        x: p.x + v * c * dt,
        y: p.y + v * s * dt,
        yaw: wrap(p.yaw + w * dt),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(t: i64) -> Instant {
        Instant::from_millis(t)
    }

    #[test]
    fn straight_drive_integrates_speed() {
        let mut f = PoseFilter::new(PoseParams::default());
        for k in 0..=100 {
            f.motion(ms(k * 20), Some(8.0), Some(0.0));
        }
        // 2 s at 8 m/s (the speed estimate settles in the first frames).
        let p = f.pose();
        assert!((p.x - 16.0).abs() < 0.3, "{p:?}");
        assert!(p.y.abs() < 1e-3 && p.yaw.abs() < 1e-3);
        let ahead = f.pose_at(ms(2100));
        assert!((ahead.x - p.x - 0.8).abs() < 0.01);
    }

    #[test]
    fn circle_returns_home_and_gnss_corrects() {
        let mut f = PoseFilter::new(PoseParams::default());
        // 5 m/s at 0.5 rad/s: radius 10 m, a full turn in 4π s.
        let steps = (4.0 * core::f32::consts::PI / 0.01) as i64;
        for k in 0..=steps {
            f.motion(Instant::from_micros(k * 10_000), Some(5.0), Some(0.5));
        }
        let p = f.pose();
        assert!(p.x.abs() < 0.5 && p.y.abs() < 0.5, "{p:?}");
        // A wheel speed 10 % low (4.5 m/s reported, 5 m/s true) for 10 s: dead reckoning
        // ends 5 m short; GNSS fixes of the true position every 100 ms pull it closer.
        let mut dr = PoseFilter::new(PoseParams::default());
        let mut g = PoseFilter::new(PoseParams::default());
        for k in 0..=100 {
            let t = ms(k * 100);
            dr.motion(t, Some(4.5), Some(0.0));
            g.motion(t, Some(4.5), Some(0.0));
            g.gnss(t, 1000.0 + 5.0 * 0.1 * k as f64, 2000.0);
        }
        let (e_dr, e_g) = ((dr.pose().x - 50.0).abs(), (g.world_pose().x - 50.0).abs());
        assert!(e_dr > 4.5, "dead reckoning {e_dr}");
        assert!(e_g < 0.5 * e_dr, "with GNSS {e_g} vs {e_dr}");
        assert_eq!(g.stats().gnss_fixes, 101);
        g.motion(ms(6000), Some(f32::NAN), None);
        assert_eq!(g.stats().refused, 1);
    }

    #[test]
    fn without_gnss_the_local_pose_is_the_world_pose() {
        // Braking at 2 m/s² from 8 m/s in a turn, speed at 100 Hz, IMU at 50 Hz.
        let mut f = PoseFilter::new(PoseParams::default());
        for k in 0..=300 {
            let t = k as f32 * 0.01;
            f.motion(ms(k * 10), Some((8.0 - 2.0 * t).max(0.0)), Some(0.2));
            if k % 2 == 0 {
                f.imu_yaw_rate(ms(k * 10 + 5), 0.2);
            }
            let (l, w) = (f.pose(), f.world_pose());
            assert!(
                (l.x - w.x).abs() < 1e-3
                    && (l.y - w.y).abs() < 1e-3
                    && (l.yaw - w.yaw).abs() < 1e-4,
                "{l:?} vs {w:?} at {t}"
            );
        }
    }

    #[test]
    fn gnss_moves_the_world_pose_never_the_local_one() {
        // 2 s of dead reckoning at 3 m/s without any input (a stale gap: the position runs
        // 6 m ahead of a vehicle that stood), then fixes of where it really is.
        let mut f = PoseFilter::new(PoseParams::default());
        for k in 0..=10 {
            f.motion(ms(k * 100), Some(3.0), Some(0.0));
            f.gnss(ms(k * 100), 500.0 + 0.3 * k as f64, 100.0);
        }
        for k in 11..=30 {
            f.predict_to(ms(k * 100));
        }
        let before = (f.pose(), f.world_pose());
        assert!((before.0.x - 9.0).abs() < 0.05, "{before:?}");
        let mut last = f.pose();
        for k in 31..=40 {
            f.motion(ms(k * 100), Some(3.0), Some(0.0));
            f.gnss(ms(k * 100), 503.0 + 0.3 * (k - 30) as f64, 100.0);
            let p = f.pose();
            // The local pose moves by the speed over the interval, nothing else.
            assert!((p.x - last.x - 0.3).abs() < 0.01, "{last:?} -> {p:?}");
            assert!(p.y.abs() < 1e-4 && p.yaw.abs() < 1e-4, "{p:?}");
            last = p;
        }
        // The world pose is pulled back toward the fixes (6 m behind the dead reckoning).
        let w = f.world_pose();
        assert!(w.x < last.x - 3.0, "world {w:?} local {last:?}");
        assert!(f.pose_at(ms(4050)).x - last.x > 0.14);
    }

    #[test]
    fn frames_round_trip() {
        let p = Pose2 {
            x: 3.0,
            y: -2.0,
            yaw: 0.7,
        };
        let (wx, wy) = p.to_world(1.5, 0.25);
        let (vx, vy) = p.to_vehicle(wx, wy);
        assert!((vx - 1.5).abs() < 1e-5 && (vy - 0.25).abs() < 1e-5);
    }
}
