//! A simulated drive: the world, the vehicle and the sensors of one scenario manifest,
//! stepped in time order, producing the bytes each channel carries (faults applied) and
//! taking the perception's CAN frames back (closed loop).
//!
//! Events come in time order; at equal times lasers first (in manifest order), then the
//! camera, then the vehicle's CAN frames (`VEH_Imu`, `VEH_Motion`, `VEH_GnssPos`). Every
//! sensor draws from its own seeded generator, so the bytes depend only on the manifest
//! and on the brake frames received.

use super::camera::{self, CameraModel};
use super::lidar::{Lms2xxPushbroom, Mrs1104, LMS_PERIOD_US, MRS_LAYER_PERIOD_US};
use super::vehicle::Vehicle;
use super::world::{Shape, World};
use super::{scenes, Rng};
use crate::tools::scenario::{FaultKind, LaserDriver, Manifest};
use crate::wire::can::messages;
use crate::wire::can::CanFrame;
use crate::wire::cola::Framing;
use anyhow::{anyhow, Result};

/// What a channel carries at one instant.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// Bytes of laser `idx` (a telegram, possibly faulty); `cut_after`: the TCP connection
    /// closes after them.
    Laser {
        /// Laser index in the manifest.
        idx: usize,
        /// Time of the last byte (µs).
        t_us: i64,
        /// Bytes.
        bytes: Vec<u8>,
        /// Connection cut after the bytes.
        cut_after: bool,
    },
    /// A camera frame (YUYV).
    Camera {
        /// Capture time (µs).
        t_us: i64,
        /// Sequence number.
        seq: u32,
        /// Pixels.
        pixels: Vec<u8>,
    },
    /// A vehicle CAN frame.
    Can {
        /// Time on the bus (µs).
        t_us: i64,
        /// Frame.
        frame: CanFrame,
    },
}

impl Event {
    /// Its time.
    pub fn t_us(&self) -> i64 {
        match self {
            Event::Laser { t_us, .. } | Event::Camera { t_us, .. } | Event::Can { t_us, .. } => {
                *t_us
            }
        }
    }
}

enum Device {
    Mrs(Mrs1104),
    Lms(Lms2xxPushbroom),
}

struct Laser {
    dev: Device,
    next_us: i64,
    period_us: i64,
    cut_fired: Vec<bool>,
}

/// Counts of what the faults did, for the report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FaultCounts {
    /// Telegrams corrupted.
    pub corrupted: u64,
    /// Telegrams truncated.
    pub truncated: u64,
    /// Connections cut.
    pub cuts: u64,
    /// Telegrams not sent (stall).
    pub stalled: u64,
    /// Camera frames not delivered.
    pub camera_lost: u64,
    /// `VEH_Motion` frames not sent.
    pub odometry_lost: u64,
}

/// The simulated drive.
pub struct Session {
    /// The manifest.
    pub manifest: Manifest,
    /// The world.
    pub world: World,
    /// The vehicle.
    pub vehicle: Vehicle,
    lasers: Vec<Laser>,
    camera: Option<(CameraModel, Rng, i64, u32, i64)>,
    next_imu: i64,
    next_motion: i64,
    next_gnss: i64,
    /// Smallest distance front bumper → obstacle so far (m).
    pub min_gap_m: f32,
    /// What the faults did.
    pub faults: FaultCounts,
}

impl Session {
    /// A drive for `m` (which must name a scene).
    ///
    /// # Errors
    /// No scene, an unknown scene, a camera the budget cannot hold.
    pub fn new(m: &Manifest) -> Result<Self> {
        let name = m
            .scene
            .as_deref()
            .ok_or_else(|| anyhow!("scenario {} has no simulator scene", m.name))?;
        let mut world = scenes::by_name(name).ok_or_else(|| {
            anyhow!(
                "unknown scene `{name}` (known: {})",
                scenes::NAMES.join(", ")
            )
        })?;
        if let Some(j) = m.jitter {
            super::jitter_world(&mut world, j);
        }
        let mut lasers = Vec::new();
        for (i, l) in m.lasers.iter().enumerate() {
            let seed = m.seed.wrapping_add(i as u64 * 1_000_003);
            let (dev, period_us) = match l.driver {
                LaserDriver::ColaA | LaserDriver::ColaB => {
                    let framing = if l.driver == LaserDriver::ColaA {
                        Framing::A
                    } else {
                        Framing::B
                    };
                    (
                        Device::Mrs(Mrs1104::new(
                            l.mount,
                            framing,
                            l.fov_deg[0],
                            l.fov_deg[1],
                            seed,
                        )),
                        MRS_LAYER_PERIOD_US,
                    )
                }
                LaserDriver::Lms2xx => (
                    Device::Lms(Lms2xxPushbroom::new(l.mount, seed)),
                    LMS_PERIOD_US,
                ),
            };
            lasers.push(Laser {
                dev,
                // Stagger the sensors a little so their telegrams do not all coincide.
                next_us: period_us + 1_000 * i as i64,
                period_us,
                cut_fired: vec![false; m.faults.len()],
            });
        }
        let camera = m.camera.as_ref().map(|c| {
            (
                CameraModel {
                    width: c.width,
                    height: c.height,
                    hfov_deg: c.hfov_deg,
                    mount: c.mount,
                },
                Rng::new(m.seed, 31),
                i64::from(c.interval_ms) * 1000,
                0u32,
                i64::from(c.interval_ms) * 1000,
            )
        });
        let mut s = Self {
            manifest: m.clone(),
            world,
            vehicle: Vehicle::new(m.vehicle),
            lasers,
            camera,
            next_imu: 0,
            next_motion: 0,
            next_gnss: 0,
            min_gap_m: f32::INFINITY,
            faults: FaultCounts::default(),
        };
        s.update_gap(0);
        Ok(s)
    }

    fn update_gap(&mut self, t_us: i64) {
        let (fx, fy) = self.vehicle.front();
        for o in &self.world.objects {
            if !o.class.is_obstacle() {
                continue;
            }
            let (cx, cy) = o.position(t_us);
            let (l, w, _, yaw) = o.extent();
            let (l, w) = match o.shape {
                Shape::Surface { .. } => (l, w),
                _ => (l, w),
            };
            let (s, c) = yaw.sin_cos();
            let (dx, dy) = (fx - cx, fy - cy);
            let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
            let du = (u.abs() - l / 2.0).max(0.0);
            let dv = (v.abs() - w / 2.0).max(0.0);
            let d = (du * du + dv * dv).sqrt();
            if d < self.min_gap_m {
                self.min_gap_m = d;
            }
        }
    }

    fn fault_active(&self, kind: FaultKind, channel: &str, t_us: i64) -> Option<usize> {
        self.manifest
            .faults
            .iter()
            .position(|f| f.kind == kind && f.channel == channel && f.active(t_us))
    }

    /// The next event, `None` once the scenario's duration is over.
    pub fn next_event(&mut self) -> Option<Event> {
        loop {
            let laser = self
                .lasers
                .iter()
                .enumerate()
                .min_by_key(|(i, l)| (l.next_us, *i))
                .map(|(i, l)| (l.next_us, i));
            let cam = self.camera.as_ref().map(|c| c.2);
            let can = self.next_imu.min(self.next_motion).min(self.next_gnss);
            let mut t = can;
            if let Some((lt, _)) = laser {
                t = t.min(lt);
            }
            if let Some(ct) = cam {
                t = t.min(ct);
            }
            if t > self.manifest.duration_us {
                return None;
            }
            self.vehicle.step_to(t);
            self.update_gap(t);
            let pose = self.vehicle.pose;
            if let Some((lt, i)) = laser.filter(|(lt, _)| *lt == t) {
                let name = self.manifest.lasers[i].name.clone();
                let l = &mut self.lasers[i];
                l.next_us = lt + l.period_us;
                let mut bytes = match &mut l.dev {
                    Device::Mrs(d) => d.telegram(&self.world, &pose, t),
                    Device::Lms(d) => d.telegram(&self.world, &pose, t),
                };
                if self
                    .fault_active(FaultKind::SerialStall, &name, t)
                    .is_some()
                {
                    self.faults.stalled += 1;
                    continue;
                }
                let mut cut_after = false;
                if let Some(k) = self.fault_active(FaultKind::TcpCut, &name, t) {
                    // The first telegram of the window is cut in half and the connection
                    // closes; the device stays away for the rest of the window.
                    if self.lasers[i].cut_fired[k] {
                        self.faults.stalled += 1;
                        continue;
                    } else {
                        self.lasers[i].cut_fired[k] = true;
                        bytes.truncate(bytes.len() / 2);
                        cut_after = true;
                        self.faults.cuts += 1;
                    }
                }
                if self
                    .fault_active(FaultKind::CorruptTelegrams, &name, t)
                    .is_some()
                {
                    let mid = bytes.len() / 2;
                    bytes[mid] ^= 0x5A;
                    self.faults.corrupted += 1;
                }
                if self
                    .fault_active(FaultKind::TruncatedTelegrams, &name, t)
                    .is_some()
                {
                    bytes.truncate(bytes.len() * 2 / 3);
                    self.faults.truncated += 1;
                }
                return Some(Event::Laser {
                    idx: i,
                    t_us: t,
                    bytes,
                    cut_after,
                });
            }
            if cam == Some(t) {
                let lost = self
                    .fault_active(FaultKind::CameraLost, "camera", t)
                    .is_some();
                let Some((model, rng, next, seq, period)) = self.camera.as_mut() else {
                    continue;
                };
                *next += *period;
                let s = *seq;
                *seq += 1;
                let mut pixels = vec![0u8; model.frame_bytes()];
                camera::render(model, &self.world, &pose, t, rng, &mut pixels);
                if lost {
                    self.faults.camera_lost += 1;
                    continue;
                }
                return Some(Event::Camera {
                    t_us: t,
                    seq: s,
                    pixels,
                });
            }
            let frame = if self.next_imu == t {
                self.next_imu += i64::from(messages::VEH_IMU.cycle_ms) * 1000;
                self.vehicle.imu_frame()
            } else if self.next_motion == t {
                self.next_motion += i64::from(messages::VEH_MOTION.cycle_ms) * 1000;
                let f = self.vehicle.motion_frame();
                if self
                    .fault_active(FaultKind::OdometryLost, "can", t)
                    .is_some()
                {
                    self.faults.odometry_lost += 1;
                    continue;
                }
                f
            } else {
                self.next_gnss += i64::from(messages::VEH_GNSS_POS.cycle_ms) * 1000;
                self.vehicle.gnss_frame()
            };
            return Some(Event::Can { t_us: t, frame });
        }
    }

    /// A frame the perception sent at `t_us` (the brake request acts on the vehicle).
    pub fn on_output_frame(&mut self, t_us: i64, frame: &CanFrame) {
        self.vehicle.step_to(t_us.max(self.vehicle.t_us));
        self.vehicle.on_frame(t_us, frame);
    }

    /// The ground truth as text: objects at time 0 with their motion, then the traversable
    /// lattice along the route (0.5 m cells, 60 m × 20 m).
    pub fn truth_text(&self) -> String {
        let mut s = String::from(
            "# ugv-scenario truth v1 (world frame: x along the route, y left, z up, m; yaw rad)\n\
             # object id class x y z length width height yaw vx vy t_start_s t_stop_s\n",
        );
        for b in self.world.truth(0) {
            let o = &self.world.objects[b.id];
            let m = o.motion.unwrap_or_default();
            s.push_str(&format!(
                "object {} {} {:.3} {:.3} {:.3} {:.3} {:.3} {:.3} {:.4} {:.3} {:.3} {:.3} {:.3}\n",
                b.id,
                b.class.name(),
                b.x,
                b.y,
                b.z,
                b.length,
                b.width,
                b.height,
                b.yaw,
                m.vx,
                m.vy,
                m.t_start_us as f64 * 1e-6,
                m.t_stop_us as f64 * 1e-6
            ));
        }
        let (x0, y0, cell, cols, rows) = (-5.0, -10.0, 0.5, 120, 40);
        s.push_str(&format!(
            "# traversable lattice: '.' free, '#' obstacle, '~' water, 'v' ditch; rows from +y down\nlattice x0={x0} y0={y0} cell={cell} cols={cols} rows={rows}\n"
        ));
        for line in self.world.traversable(x0, y0, cell, cols, rows) {
            s.push_str(&line);
            s.push('\n');
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tools::scenario::{Fault, LaserSpec};
    use crate::tools::sim::vehicle::VehicleParams;
    use crate::tools::sim::Mount;

    fn manifest() -> Manifest {
        Manifest {
            name: "t".into(),
            description: String::new(),
            seed: 5,
            duration_us: 1_000_000,
            cycle_ms: 100,
            profile: "urban".into(),
            scene: Some("urban-static".into()),
            jitter: None,
            vehicle: VehicleParams::default(),
            lasers: vec![LaserSpec {
                name: "laser0".into(),
                driver: LaserDriver::ColaB,
                model: "MRS1104".into(),
                mount: Mount {
                    x: 3.5,
                    z: 0.8,
                    ..Mount::default()
                },
                fov_deg: [-20.0, 20.0],
                file: "laser0.chan".into(),
            }],
            camera: None,
            can_file: "vehicle_can.log".into(),
            faults: vec![Fault {
                kind: FaultKind::CorruptTelegrams,
                channel: "laser0".into(),
                from_us: 500_000,
                to_us: 560_000,
                jump_us: 0,
            }],
            expect: vec![],
        }
    }

    #[test]
    fn events_are_in_time_order_repeatable_and_faults_counted() {
        let run = || {
            let mut s = Session::new(&manifest()).unwrap();
            let mut v = Vec::new();
            while let Some(e) = s.next_event() {
                v.push(e);
            }
            (v, s.faults)
        };
        let (a, fa) = run();
        let (b, _) = run();
        assert_eq!(a, b);
        assert!(a.windows(2).all(|w| w[0].t_us() <= w[1].t_us()));
        let lasers = a
            .iter()
            .filter(|e| matches!(e, Event::Laser { .. }))
            .count();
        assert_eq!(lasers, 50);
        let motion = a
            .iter()
            .filter(|e| matches!(e, Event::Can { frame, .. } if frame.id().raw() == 0x0A0))
            .count();
        assert_eq!(motion, 51);
        assert_eq!(fa.corrupted, 3);
    }
}
