//! Accumulation (no_std): scans placed in the world with their laser's mount and the pose at
//! their time, kept over a bounded history, and re-expressed in the current vehicle frame
//! each cycle (paper 001: "the laser sensor is angled downward to scan the terrain in front
//! of the vehicle as it moves; the UGV possesses a 3D point cloud over time").
//!
//! - A single-line scanner tilted down sweeps the ground as a pushbroom: each scan adds one
//!   line of points, the history builds the 3-D cloud.
//! - A multi-layer scan (MRS1104) carries its layer's elevation
//!   ([`ScanHeader::layer_angle_cdeg`](crate::wire::scan::ScanHeader), positive up) and
//!   gives 3-D at once.
//! - Several lasers merge: each adds its scans with its own mount.
//!
//! Frames (DESIGN, ROS REP 103): vehicle x forward, y left, z up, origin on the ground
//! under the rear axle. A scan point at SICK angle `a` (90° straight ahead, counter-clockwise
//! seen from above) and range `r` is `r·(cos e cos φ, cos e sin φ, sin e)` in the sensor frame
//! with `φ = a − 90°` and `e` the layer elevation; the mount turns it by roll about x, then
//! pitch about y, then yaw about z (`R = Rz(yaw)·Ry(pitch)·Rx(roll)`, so a positive pitch
//! tilts the view down) and moves it by `(x, y, z)`.
//!
//! Storage is the caller's ring of [`WorldPoint`]s (`memory.toml [accumulate] max_points`):
//! when full, the oldest points are overwritten (counted). Points are stamped with their
//! scan's time (the intra-scan sweep time is not modelled: 13 ms for an LMS2xx, a few cm at
//! urban speed). Invalid echoes (no return, flagged dazzle / overflow …) are not added and
//! are counted. No allocation, no clock, no panic.

use crate::perception::pose::Pose2;
use crate::point::{Frame, Point};
use crate::time::{Duration, Instant};
use crate::wire::scan::{flags, Scan, ANGLE_UNITS_PER_DEG};

/// A scanner's pose in the vehicle frame (m and degrees).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Mount {
    /// Forward of the rear axle (m).
    pub x_m: f32,
    /// Left (m).
    pub y_m: f32,
    /// Above the ground (m).
    pub z_m: f32,
    /// About x (deg).
    pub roll_deg: f32,
    /// About y (deg; positive tilts the view down).
    pub pitch_deg: f32,
    /// About z (deg; positive turns the view left).
    pub yaw_deg: f32,
}

/// A mount as a rotation matrix and a translation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MountTransform {
    r: [[f32; 3]; 3],
    t: [f32; 3],
}

impl MountTransform {
    /// `R = Rz(yaw)·Ry(pitch)·Rx(roll)`, `t = (x, y, z)`.
    pub fn new(m: &Mount) -> Self {
        let d = core::f32::consts::PI / 180.0;
        let (sr, cr) = libm::sincosf(m.roll_deg * d);
        let (sp, cp) = libm::sincosf(m.pitch_deg * d);
        let (sy, cy) = libm::sincosf(m.yaw_deg * d);
        Self {
            r: [
                [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                [-sp, cp * sr, cp * cr],
            ],
            t: [m.x_m, m.y_m, m.z_m],
        }
    }

    /// A sensor-frame point in the vehicle frame.
    pub fn apply(&self, p: [f32; 3]) -> [f32; 3] {
        let r = &self.r;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + self.t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + self.t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + self.t[2],
        ]
    }
}

/// One accumulated point in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WorldPoint {
    /// World x (m).
    pub x: f32,
    /// World y (m).
    pub y: f32,
    /// Height above the ground plane of the vehicle frame (m).
    pub z: f32,
    /// Reflectance 0..1.
    pub reflectance: f32,
    /// Time of its scan.
    pub t: Instant,
}

/// What [`Accumulator::add_scan`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AddStats {
    /// Points added.
    pub added: u32,
    /// Echoes without a valid return, not added.
    pub invalid: u32,
    /// Old points overwritten because the ring was full.
    pub overwritten: u32,
}

/// What [`Accumulator::render`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RenderStats {
    /// Points written into the frame.
    pub points: u32,
    /// Points older than the history, skipped.
    pub expired: u32,
    /// Points that did not fit the frame (counted, not silently lost).
    pub overflow: u32,
}

/// The bounded history of placed scans.
pub struct Accumulator<'a> {
    ring: &'a mut [WorldPoint],
    head: usize,
    len: usize,
}

impl<'a> Accumulator<'a> {
    /// An empty accumulator on `ring`.
    pub fn new(ring: &'a mut [WorldPoint]) -> Self {
        Self {
            ring,
            head: 0,
            len: 0,
        }
    }

    /// Points held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Forgets every point.
    pub fn clear(&mut self) {
        self.head = 0;
        self.len = 0;
    }

    fn push(&mut self, p: WorldPoint, stats: &mut AddStats) {
        let cap = self.ring.len();
        if cap == 0 {
            stats.overwritten += 1;
            return;
        }
        let i = (self.head + self.len) % cap;
        self.ring[i] = p;
        if self.len < cap {
            self.len += 1;
        } else {
            self.head = (self.head + 1) % cap;
            stats.overwritten += 1;
        }
        stats.added += 1;
    }

    /// Adds the first echo of `scan`, taken at `t` by a laser at `mount` while the vehicle
    /// was at `pose`.
    pub fn add_scan(
        &mut self,
        scan: &Scan,
        mount: &MountTransform,
        pose: Pose2,
        t: Instant,
    ) -> AddStats {
        let mut stats = AddStats::default();
        let ranges = scan.ranges_mm(0);
        let refl = scan.reflectivity(0);
        let angles = scan.angles();
        let fl = scan.flags();
        let scale = if scan.header.range_scale.is_finite() && scan.header.range_scale > 0.0 {
            scan.header.range_scale
        } else {
            1.0
        };
        let full = f32::from(scan.header.reflectivity_full_scale.max(1));
        let e = f32::from(scan.header.layer_angle_cdeg) * 0.01 * core::f32::consts::PI / 180.0;
        let (se, ce) = libm::sincosf(e);
        let (sy, cy) = libm::sincosf(pose.yaw);
        for (i, &r_mm) in ranges.iter().enumerate() {
            let bad = fl.get(i).is_some_and(|f| f & flags::INVALID != 0);
            if r_mm == 0 || bad {
                stats.invalid += 1;
                continue;
            }
            let r = r_mm as f32 * 0.001 * scale;
            let a = angles.get(i).copied().unwrap_or(0) as f32 / ANGLE_UNITS_PER_DEG as f32;
            let phi = (a - 90.0) * core::f32::consts::PI / 180.0;
            let (sp, cp) = libm::sincosf(phi);
            let v = mount.apply([r * ce * cp, r * ce * sp, r * se]);
            if !(v[0].is_finite() && v[1].is_finite() && v[2].is_finite()) {
                stats.invalid += 1;
                continue;
            }
            let reflectance = refl.get(i).map_or(0.0, |&q| (f32::from(q) / full).min(1.0));
            self.push(
                WorldPoint {
                    x: pose.x + cy * v[0] - sy * v[1],
                    y: pose.y + sy * v[0] + cy * v[1],
                    z: v[2],
                    reflectance,
                    t,
                },
                &mut stats,
            );
        }
        stats
    }

    /// Adds points already in the vehicle frame at `pose` (a replayed cloud, a test).
    pub fn add_vehicle_points(&mut self, points: &[Point], pose: Pose2, t: Instant) -> AddStats {
        let mut stats = AddStats::default();
        for p in points {
            if !p.is_finite() {
                stats.invalid += 1;
                continue;
            }
            let (x, y) = pose.to_world(p.x, p.y);
            self.push(
                WorldPoint {
                    x,
                    y,
                    z: p.z,
                    reflectance: p.reflectance,
                    t,
                },
                &mut stats,
            );
        }
        stats
    }

    /// Writes every point not older than `history` before `now` into `out`, in the vehicle
    /// frame of `pose` (the pose at `now`). `out` is cleared first.
    pub fn render(
        &self,
        pose: Pose2,
        now: Instant,
        history: Duration,
        out: &mut Frame<'_>,
    ) -> RenderStats {
        out.clear();
        let mut stats = RenderStats::default();
        let cap = self.ring.len();
        let (s, c) = libm::sincosf(pose.yaw);
        for k in 0..self.len {
            let p = &self.ring[(self.head + k) % cap];
            if now.since(p.t) > history {
                stats.expired += 1;
                continue;
            }
            let (dx, dy) = (p.x - pose.x, p.y - pose.y);
            let q = Point::new(c * dx + s * dy, -s * dx + c * dy, p.z, p.reflectance);
            match out.push(q) {
                Ok(()) => stats.points += 1,
                Err(_) => stats.overflow += 1,
            }
        }
        stats
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::wire::scan::Scan;
    use std::boxed::Box;
    use std::vec;

    /// A tilted single-line scanner over a flat plane, ranges computed by hand: the laser at
    /// height h, pitched down by θ, sees the ground at range h / (sin θ · cos φ)... along the
    /// beam at azimuth φ the drop per metre is sin θ · cos φ.
    fn ground_scan(scan: &mut Scan, h: f32, pitch_deg: f32, box_at: Option<(f32, f32, f32)>) {
        let n = 181;
        scan.set_layout(n, 0, ANGLE_UNITS_PER_DEG).unwrap(); // 0..180° in 1° steps
        scan.header.range_scale = 1.0;
        scan.header.reflectivity_full_scale = 255;
        let theta = pitch_deg.to_radians();
        let row = scan.claim_range_row(0).unwrap();
        for (i, r) in row.iter_mut().enumerate() {
            let phi = (i as f32 - 90.0).to_radians();
            let drop = theta.sin() * phi.cos();
            let mut range = if drop > 1e-3 { h / drop } else { 0.0 };
            if let Some((fx, half_w, top)) = box_at {
                // Beam in the vehicle frame: direction (cosθ cosφ, sinφ, −sinθ cosφ).
                let (dx, dy, dz) = (theta.cos() * phi.cos(), phi.sin(), -theta.sin() * phi.cos());
                if dx > 0.0 {
                    let t = fx / dx; // hits the box's front face x = fx (laser at x = 0)
                    let (y, z) = (t * dy, h + t * dz);
                    if y.abs() <= half_w && z >= 0.0 && z <= top && t < range {
                        range = t;
                    }
                }
            }
            *r = (range * 1000.0).round() as u32;
        }
    }

    #[test]
    fn pushbroom_over_flat_ground_gives_flat_ground_and_the_box_where_it_is() {
        let mut scan = Box::new(Scan::new());
        let mount = MountTransform::new(&Mount {
            x_m: 1.0,
            z_m: 2.0,
            pitch_deg: 10.0,
            ..Default::default()
        });
        let mut ring = vec![WorldPoint::default(); 20_000];
        // 100 scans of at most 181 points fit: nothing is overwritten.
        let mut acc = Accumulator::new(&mut ring);
        // 5 m/s for 4 s, a scan every 40 ms; a box 1 m high, 2 m wide, its front face at
        // world x = 22 m (the laser at world x = 1 + travelled).
        let speed = 5.0;
        for k in 0..100 {
            let t = Instant::from_millis(k * 40);
            let travelled = speed * k as f32 * 0.04;
            let front_from_laser = 22.0 - (1.0 + travelled);
            ground_scan(&mut scan, 2.0, 10.0, Some((front_from_laser, 1.0, 1.0)));
            let pose = Pose2 {
                x: travelled,
                y: 0.0,
                yaw: 0.0,
            };
            let s = acc.add_scan(&scan, &mount, pose, t);
            assert_eq!(s.overwritten, 0);
        }
        let now = Instant::from_millis(99 * 40);
        let pose_now = Pose2 {
            x: speed * 99.0 * 0.04,
            y: 0.0,
            yaw: 0.0,
        };
        let mut storage = vec![Point::default(); 20_000];
        let mut frame = Frame::new(&mut storage);
        let r = acc.render(pose_now, now, Duration::from_millis(5000), &mut frame);
        assert_eq!(r.overflow, 0);
        assert!(r.points > 2000, "{r:?}");
        let (mut ground, mut on_box) = (0, 0);
        for p in frame.points() {
            let world_x = p.x + pose_now.x;
            if p.z.abs() < 0.02 {
                ground += 1;
            } else {
                // Not ground: it must be on the box's front face, at height 0..1 m.
                assert!(
                    (world_x - 22.0).abs() < 0.02 && p.y.abs() <= 1.0 + 1e-3 && p.z <= 1.0 + 0.02,
                    "stray point {p:?} (world x {world_x})"
                );
                on_box += 1;
            }
        }
        assert!(ground > 1000 && on_box > 20, "ground {ground} box {on_box}");
        // The ground line of one scan straight ahead lies h / tan θ in front of the laser.
        let ahead = 2.0 / 10f32.to_radians().tan();
        assert!((ahead - 11.34).abs() < 0.01);
        // Older than the history: expired.
        let r = acc.render(pose_now, now, Duration::from_millis(100), &mut frame);
        assert!(r.expired > 0 && r.points < 1000);
    }

    #[test]
    fn mount_rotations_follow_rep103() {
        // Positive pitch tilts the view down: the forward beam ends below the mount.
        let m = MountTransform::new(&Mount {
            pitch_deg: 90.0,
            ..Default::default()
        });
        let v = m.apply([1.0, 0.0, 0.0]);
        assert!(v[2] < -0.99, "{v:?}");
        // Positive yaw turns the view left.
        let m = MountTransform::new(&Mount {
            yaw_deg: 90.0,
            ..Default::default()
        });
        let v = m.apply([1.0, 0.0, 0.0]);
        assert!(v[1] > 0.99, "{v:?}");
        // Positive roll turns the sensor's left (y) axis up.
        let m = MountTransform::new(&Mount {
            roll_deg: 90.0,
            ..Default::default()
        });
        let v = m.apply([0.0, 1.0, 0.0]);
        assert!(v[2] > 0.99, "{v:?}");
    }

    #[test]
    fn a_full_ring_overwrites_the_oldest_and_counts() {
        let mut ring = vec![WorldPoint::default(); 3];
        let mut acc = Accumulator::new(&mut ring);
        let pts = [Point::new(1.0, 0.0, 0.0, 0.0); 5];
        let s = acc.add_vehicle_points(&pts, Pose2::default(), Instant::from_millis(0));
        assert_eq!((s.added, s.overwritten), (5, 2));
        assert_eq!(acc.len(), 3);
        let nan = [Point::new(f32::NAN, 0.0, 0.0, 0.0)];
        assert_eq!(
            acc.add_vehicle_points(&nan, Pose2::default(), Instant::from_millis(0))
                .invalid,
            1
        );
    }
}
