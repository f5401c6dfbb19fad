//! The simulated vehicle: it drives at its cruise speed, obeys the perception's brake
//! request after an actuator delay, and reports what it does on CAN (`VEH_Motion` every
//! 20 ms, `VEH_Imu` every 10 ms, `VEH_GnssPos` every 100 ms, each with its E2E counter and
//! CRC, as `can/ugv_perception.dbc` defines them).
//!
//! Brake model: a request for `d` m/s² received at `t` takes effect at `t + delay` (the
//! manifest's `actuator_delay_ms`), limited to `max_decel_mps2`; a release likewise. Once
//! the vehicle has stopped under a brake request it holds (a parking latch): it does not
//! creep back into the obstacle when the request is released at standstill. A released
//! brake at speed leaves the vehicle coasting at its current speed (no throttle model).

use super::Pose;
use crate::wire::can::e2e::AliveCounter;
use crate::wire::can::messages::{self, VehGnssPos, VehImu, VehMotion};
use crate::wire::can::CanFrame;
use std::collections::VecDeque;

/// Integration step (µs).
pub const STEP_US: i64 = 1_000;

/// Vehicle parameters (from the scenario manifest).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleParams {
    /// Initial (cruise) speed (m/s).
    pub cruise_mps: f32,
    /// Constant yaw rate (rad/s, positive left).
    pub yaw_rate_rps: f32,
    /// Largest deceleration the brakes give (m/s²).
    pub max_decel_mps2: f32,
    /// Delay between a received request and the brake acting (µs).
    pub actuator_delay_us: i64,
    /// Distance from the rear axle to the front bumper (m).
    pub front_overhang_m: f32,
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self {
            cruise_mps: 8.0,
            yaw_rate_rps: 0.0,
            max_decel_mps2: 8.0,
            actuator_delay_us: 150_000,
            front_overhang_m: 3.6,
        }
    }
}

/// The vehicle's state.
#[derive(Debug, Clone)]
pub struct Vehicle {
    /// Parameters.
    pub params: VehicleParams,
    /// Pose in the world.
    pub pose: Pose,
    /// Speed (m/s).
    pub speed_mps: f32,
    /// Acceleration over the last step (m/s², negative braking).
    pub accel_mps2: f32,
    /// Time of the state (µs).
    pub t_us: i64,
    /// Deceleration the brake applies now (m/s²).
    pub applied_decel_mps2: f32,
    pending: VecDeque<(i64, f32)>,
    held: bool,
    motion_ctr: AliveCounter,
    imu_ctr: AliveCounter,
    gnss_ctr: AliveCounter,
    /// Brake requests received (frames with `Request = 1`).
    pub requests_received: u64,
}

impl Vehicle {
    /// A vehicle at the origin heading +x at its cruise speed.
    pub fn new(params: VehicleParams) -> Self {
        Self {
            params,
            pose: Pose::default(),
            speed_mps: params.cruise_mps,
            accel_mps2: 0.0,
            t_us: 0,
            applied_decel_mps2: 0.0,
            pending: VecDeque::new(),
            held: false,
            motion_ctr: AliveCounter::new(),
            imu_ctr: AliveCounter::new(),
            gnss_ctr: AliveCounter::new(),
            requests_received: 0,
        }
    }

    /// Whether it stands still.
    pub fn is_stopped(&self) -> bool {
        self.speed_mps <= 0.0
    }

    /// The world position of the front bumper's centre.
    pub fn front(&self) -> (f32, f32) {
        let (s, c) = self.pose.yaw.sin_cos();
        let f = self.params.front_overhang_m;
        (self.pose.x + c * f, self.pose.y + s * f)
    }

    /// A frame the perception sent at `t_us`: a `UGV_BrakeRequest` with a valid CRC
    /// schedules its deceleration (0 when released); anything else is ignored.
    pub fn on_frame(&mut self, t_us: i64, frame: &CanFrame) {
        if let Ok((b, _)) = messages::decode::<messages::BrakeRequest>(frame) {
            let d = if b.request {
                b.decel_mps2.max(0.0)
            } else {
                0.0
            };
            self.requests_received += u64::from(b.request);
            self.pending.push_back((
                t_us + self.params.actuator_delay_us,
                d.min(self.params.max_decel_mps2),
            ));
        }
    }

    /// Integrate up to `t_us`.
    pub fn step_to(&mut self, t_us: i64) {
        while self.t_us < t_us {
            let dt_us = STEP_US.min(t_us - self.t_us);
            let now = self.t_us + dt_us;
            while let Some(&(at, d)) = self.pending.front() {
                if at > self.t_us {
                    break;
                }
                self.applied_decel_mps2 = d;
                self.pending.pop_front();
            }
            let dt = dt_us as f32 * 1e-6;
            let v0 = self.speed_mps;
            let v1 = if self.held {
                0.0
            } else {
                (v0 - self.applied_decel_mps2 * dt).max(0.0)
            };
            if v1 == 0.0 && self.applied_decel_mps2 > 0.0 {
                self.held = true;
            }
            let ds = 0.5 * (v0 + v1) * dt;
            let yaw_rate = if v1 > 0.0 {
                self.params.yaw_rate_rps
            } else {
                0.0
            };
            let yaw_mid = self.pose.yaw + 0.5 * yaw_rate * dt;
            self.pose.x += ds * yaw_mid.cos();
            self.pose.y += ds * yaw_mid.sin();
            self.pose.yaw += yaw_rate * dt;
            self.accel_mps2 = (v1 - v0) / dt;
            self.speed_mps = v1;
            self.t_us = now;
        }
    }

    /// Current yaw rate (rad/s).
    pub fn yaw_rate(&self) -> f32 {
        if self.speed_mps > 0.0 {
            self.params.yaw_rate_rps
        } else {
            0.0
        }
    }

    /// `VEH_Motion` now.
    pub fn motion_frame(&mut self) -> CanFrame {
        let m = VehMotion {
            speed_valid: true,
            yaw_rate_valid: true,
            speed_mps: self.speed_mps,
            yaw_rate_rps: self.yaw_rate(),
        };
        messages::encode(&m, &mut self.motion_ctr)
    }

    /// `VEH_Imu` now.
    pub fn imu_frame(&mut self) -> CanFrame {
        let m = VehImu {
            valid: true,
            accel_x_mps2: self.accel_mps2,
            accel_y_mps2: self.speed_mps * self.yaw_rate(),
            yaw_rate_rps: self.yaw_rate(),
        };
        messages::encode(&m, &mut self.imu_ctr)
    }

    /// `VEH_GnssPos` now (east = world x, north = world y; RTK fixed).
    pub fn gnss_frame(&mut self) -> CanFrame {
        let m = VehGnssPos {
            fix_type: messages::GnssFix::RtkFixed,
            east_m: f64::from(self.pose.x),
            north_m: f64::from(self.pose.y),
        };
        messages::encode(&m, &mut self.gnss_ctr)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::can::messages::BrakeRequest;

    fn brake(decel: f32, request: bool) -> CanFrame {
        let b = BrakeRequest {
            request,
            decel_mps2: decel,
            ..BrakeRequest::default()
        };
        messages::encode_with_counter(&b, 0)
    }

    #[test]
    fn brakes_after_the_delay_stops_in_the_textbook_distance_and_holds() {
        let p = VehicleParams {
            cruise_mps: 10.0,
            max_decel_mps2: 8.0,
            actuator_delay_us: 200_000,
            ..VehicleParams::default()
        };
        let mut v = Vehicle::new(p);
        v.on_frame(0, &brake(5.0, true));
        v.step_to(200_000);
        assert!((v.pose.x - 2.0).abs() < 1e-3, "{}", v.pose.x);
        assert_eq!(v.speed_mps, 10.0);
        v.step_to(3_000_000);
        // 2 m during the delay + v²/2d = 10 m.
        assert!((v.pose.x - 12.0).abs() < 0.02, "{}", v.pose.x);
        assert!(v.is_stopped());
        v.on_frame(3_000_000, &brake(0.0, false));
        v.step_to(5_000_000);
        assert!(v.is_stopped());
        assert!((v.pose.x - 12.0).abs() < 0.02);
    }

    #[test]
    fn odometry_frames_decode_to_the_state_with_counters() {
        let mut v = Vehicle::new(VehicleParams::default());
        let a = v.motion_frame();
        let b = v.motion_frame();
        let (m, ca) = messages::decode::<VehMotion>(&a).unwrap();
        let (_, cb) = messages::decode::<VehMotion>(&b).unwrap();
        assert!((m.speed_mps - 8.0).abs() < 0.01);
        assert_ne!(ca, cb);
        v.step_to(1_000_000);
        let (g, _) = messages::decode::<VehGnssPos>(&v.gnss_frame()).unwrap();
        assert!((g.east_m - 8.0).abs() < 0.02);
    }
}
