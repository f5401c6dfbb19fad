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
//! [`PoseFilter::pose_at`] gives the pose at any time near the filter's (a scan's time)
//! without changing the filter: the mean is propagated forward or backward with the
//! current rates. Non-finite measurements are refused and counted; no panic, no allocation,
//! no clock.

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

    /// The pose at the filter's time.
    pub fn pose(&self) -> Pose2 {
        Pose2 {
            x: self.x[X],
            y: self.x[Y],
            yaw: self.x[YAW],
        }
    }

    /// The pose at `t` (mean propagated with the current rates, forward or backward).
    pub fn pose_at(&self, t: Instant) -> Pose2 {
        let dt = match self.t {
            Some(ft) => t.since(ft).as_secs_f32().clamp(-1.0, 1.0),
            None => 0.0,
        };
        let x = motion(&self.x, dt);
        Pose2 {
            x: x[X],
            y: x[Y],
            yaw: x[YAW],
        }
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
        if let Some(v) = speed_mps {
            self.scalar_update(V, v, self.params.speed_std);
        }
        if let Some(w) = yaw_rate_rps {
            self.scalar_update(W, w, self.params.yaw_rate_std);
        }
    }

    /// An IMU yaw rate (rad/s) at `t`.
    pub fn imu_yaw_rate(&mut self, t: Instant, yaw_rate_rps: f32) {
        self.predict_to(t);
        self.scalar_update(W, yaw_rate_rps, self.params.imu_yaw_rate_std);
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
    let (v, w) = (x[V], x[W]);
    let yaw = x[YAW] + 0.5 * w * dt;
    let (s, c) = libm::sincosf(yaw);
    Vector5::new(
        x[X] + v * c * dt,
        x[Y] + v * s * dt,
        wrap(x[YAW] + w * dt),
        v,
        w,
    )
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
        let (e_dr, e_g) = ((dr.pose().x - 50.0).abs(), (g.pose().x - 50.0).abs());
        assert!(e_dr > 4.5, "dead reckoning {e_dr}");
        assert!(e_g < 0.5 * e_dr, "with GNSS {e_g} vs {e_dr}");
        assert_eq!(g.stats().gnss_fixes, 101);
        g.motion(ms(6000), Some(f32::NAN), None);
        assert_eq!(g.stats().refused, 1);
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
