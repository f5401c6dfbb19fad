//! A deterministic LiDAR scene simulator: a spinning multi-ring scanner over a sloped ground
//! with boxes for road users and structures. It makes the frames this repository may ship
//! (the KITTI and Argoverse licences forbid shipping theirs) and their ground truth.
//!
//! The scanner sits at the vehicle-frame origin; the ground is the plane
//! `z = ground_z + slope_x · x + slope_y · y` (so nothing downstream may assume a height). Each
//! ray is intersected with the ground and every box (slab test in the box frame); the nearest
//! hit within range becomes a point with range noise from a seeded xorshift generator, so the
//! same scene always renders to the same bytes.

use crate::point::Point;

/// What a box in the scene is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Passenger car.
    Car,
    /// Pedestrian.
    Pedestrian,
    /// Cyclist with bicycle.
    Cyclist,
    /// A structure that is not a road user (wall, hedge, pole).
    Structure,
}

impl Kind {
    /// Lower-case name as in the ground-truth files.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Car => "car",
            Kind::Pedestrian => "pedestrian",
            Kind::Cyclist => "cyclist",
            Kind::Structure => "structure",
        }
    }
}

/// An oriented box standing on the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneBox {
    /// What it is.
    pub kind: Kind,
    /// Centre x (m).
    pub x: f32,
    /// Centre y (m).
    pub y: f32,
    /// Length along its yaw (m).
    pub length: f32,
    /// Width (m).
    pub width: f32,
    /// Height above the ground (m).
    pub height: f32,
    /// Yaw about z (rad).
    pub yaw: f32,
    /// Surface reflectance 0–1.
    pub reflectance: f32,
}

/// A scene and its scanner.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Ground height at the origin (m, below the sensor when negative).
    pub ground_z: f32,
    /// Ground slope along x (m/m).
    pub slope_x: f32,
    /// Ground slope along y (m/m).
    pub slope_y: f32,
    /// Boxes standing on the ground.
    pub boxes: std::vec::Vec<SceneBox>,
    /// Number of laser rings.
    pub rings: u32,
    /// Lowest and highest ring elevation (deg).
    pub elevation_deg: (f32, f32),
    /// Azimuth step (deg).
    pub azimuth_step_deg: f32,
    /// Maximum range (m).
    pub max_range: f32,
    /// Standard deviation of the range noise (m).
    pub range_noise: f32,
    /// Seed of the noise generator.
    pub seed: u64,
}

impl Scene {
    /// Ground height under `(x, y)`.
    pub fn ground_at(&self, x: f32, y: f32) -> f32 {
        self.ground_z + self.slope_x * x + self.slope_y * y
    }

    /// The embedded default scene: a 32-ring scanner 1.9 m above a road rising 3 % ahead,
    /// two cars, a pedestrian, a cyclist, a wall and a pole.
    pub fn default_scene() -> Scene {
        let b = |kind, x, y, length, width, height, yaw: f32, reflectance| SceneBox {
            kind,
            x,
            y,
            length,
            width,
            height,
            yaw,
            reflectance,
        };
        Scene {
            ground_z: -1.9,
            slope_x: 0.03,
            slope_y: -0.01,
            boxes: std::vec![
                b(Kind::Car, 9.0, -3.2, 4.3, 1.8, 1.5, 0.08, 0.45),
                b(Kind::Car, 16.0, 4.0, 4.6, 1.9, 1.6, 1.45, 0.3),
                b(Kind::Pedestrian, 6.5, 2.0, 0.6, 0.5, 1.75, 0.0, 0.2),
                b(Kind::Cyclist, 12.5, -0.5, 1.8, 0.6, 1.7, 0.35, 0.35),
                b(Kind::Structure, 14.0, -9.0, 20.0, 0.4, 2.5, 0.0, 0.15),
                b(Kind::Structure, 4.0, -6.5, 0.25, 0.25, 4.0, 0.0, 0.6),
            ],
            rings: 32,
            elevation_deg: (-25.0, 5.0),
            azimuth_step_deg: 0.2,
            max_range: 60.0,
            range_noise: 0.01,
            seed: 0x5eed_2026,
        }
    }

    /// Render the scene into points (vehicle frame, KITTI reflectance scale).
    pub fn render(&self) -> std::vec::Vec<Point> {
        let mut rng = XorShift(self.seed.max(1));
        let mut out = std::vec::Vec::new();
        let steps = (360.0 / self.azimuth_step_deg) as u32;
        for ring in 0..self.rings {
            let t = if self.rings > 1 {
                ring as f32 / (self.rings - 1) as f32
            } else {
                0.0
            };
            let el = (self.elevation_deg.0 + t * (self.elevation_deg.1 - self.elevation_deg.0))
                .to_radians();
            for s in 0..steps {
                let az = (s as f32 * self.azimuth_step_deg).to_radians();
                let dir = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
                let Some((range, refl)) = self.cast(dir) else {
                    continue;
                };
                let r = range + self.range_noise * rng.gauss();
                let refl = (refl + 0.03 * rng.gauss()).clamp(0.0, 1.0);
                out.push(Point::new(dir[0] * r, dir[1] * r, dir[2] * r, refl));
            }
        }
        out
    }

    /// Nearest hit of a ray from the origin: (range, reflectance).
    fn cast(&self, d: [f32; 3]) -> Option<(f32, f32)> {
        let mut best: Option<(f32, f32)> = None;
        // Ground: n·p = ground_z with n = (−slope_x, −slope_y, 1).
        let denom = d[2] - self.slope_x * d[0] - self.slope_y * d[1];
        if denom < -1e-6 {
            let t = self.ground_z / denom;
            if t > 0.5 && t < self.max_range {
                best = Some((t, 0.12));
            }
        }
        for b in &self.boxes {
            let g = self.ground_at(b.x, b.y);
            let (c, s) = (b.yaw.cos(), b.yaw.sin());
            // Ray in the box frame (origin at the box centre, bottom at z = 0).
            let o = [-b.x * c - b.y * s, b.x * s - b.y * c, -g];
            let dl = [d[0] * c + d[1] * s, -d[0] * s + d[1] * c, d[2]];
            let half = [b.length * 0.5, b.width * 0.5];
            let (mut t0, mut t1) = (0.0f32, self.max_range);
            let bounds = [(-half[0], half[0]), (-half[1], half[1]), (0.0, b.height)];
            let mut hit = true;
            for k in 0..3 {
                if dl[k].abs() < 1e-9 {
                    if o[k] < bounds[k].0 || o[k] > bounds[k].1 {
                        hit = false;
                        break;
                    }
                    continue;
                }
                let (mut a, mut z) = ((bounds[k].0 - o[k]) / dl[k], (bounds[k].1 - o[k]) / dl[k]);
                if a > z {
                    std::mem::swap(&mut a, &mut z);
                }
                t0 = t0.max(a);
                t1 = t1.min(z);
                if t0 > t1 {
                    hit = false;
                    break;
                }
            }
            if hit && t0 > 0.5 && best.is_none_or(|(r, _)| t0 < r) {
                best = Some((t0, b.reflectance));
            }
        }
        best
    }

    /// Ground truth as lines `kind x y z length width height yaw` (box centre, vehicle frame).
    pub fn truth(&self) -> std::string::String {
        let mut s = std::string::String::new();
        for b in &self.boxes {
            let z = self.ground_at(b.x, b.y) + b.height * 0.5;
            s.push_str(&format!(
                "{} {:.3} {:.3} {:.3} {:.3} {:.3} {:.3} {:.4}\n",
                b.kind.name(),
                b.x,
                b.y,
                z,
                b.length,
                b.width,
                b.height,
                b.yaw
            ));
        }
        s
    }
}

/// Points as little-endian float32 `x y z reflectance` records (KITTI velodyne layout).
pub fn to_xyzr_bytes(points: &[Point]) -> std::vec::Vec<u8> {
    let mut v = std::vec::Vec::with_capacity(points.len() * 16);
    for p in points {
        for f in [p.x, p.y, p.z, p.reflectance] {
            v.extend_from_slice(&f.to_le_bytes());
        }
    }
    v
}

/// xorshift64* with a Box–Muller normal draw: small, seeded, reproducible.
struct XorShift(u64);

impl XorShift {
    fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    fn uniform(&mut self) -> f32 {
        ((self.next_u64() >> 40) as f32 + 0.5) / (1u64 << 24) as f32
    }

    fn gauss(&mut self) -> f32 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (2.0 * core::f32::consts::PI * u2).cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rendering_is_deterministic_and_hits_the_boxes() {
        let s = Scene::default_scene();
        let a = s.render();
        let b = s.render();
        assert_eq!(a, b);
        assert!(a.len() > 20_000, "{} points", a.len());
        // Points on the pedestrian: inside its footprint, above the ground.
        let ped = s.boxes[2];
        let on_ped = a
            .iter()
            .filter(|p| (p.x - ped.x).abs() < 0.35 && (p.y - ped.y).abs() < 0.3)
            .filter(|p| p.z > s.ground_at(p.x, p.y) + 0.1)
            .count();
        assert!(on_ped > 30, "pedestrian has {on_ped} points");
        // Ground points lie on the plane within the noise.
        let near_ground = a
            .iter()
            .filter(|p| (p.z - s.ground_at(p.x, p.y)).abs() < 0.05)
            .count();
        assert!(near_ground > a.len() / 2);
        assert_eq!(s.truth().lines().count(), s.boxes.len());
    }
}

/// The embedded default scenario's frame as shipped in `hil/scenes/default.bin`.
pub const DEFAULT_FRAME: &[u8] = include_bytes!("../../hil/scenes/default.bin");
/// The embedded default scenario's ground truth (`hil/scenes/default.truth.txt`).
pub const DEFAULT_TRUTH: &str = include_str!("../../hil/scenes/default.truth.txt");

/// [`DEFAULT_FRAME`] decoded (reflectance as stored), at most the frame budget's points.
pub fn default_frame_points() -> std::vec::Vec<Point> {
    let mut points = std::vec![Point::default(); crate::config::budget::FRAME_MAX_POINTS];
    let n = {
        let mut f = crate::point::Frame::new(&mut points);
        f.extend_from_xyzr_le(DEFAULT_FRAME, 1.0);
        f.len()
    };
    points.truncate(n);
    points
}

#[cfg(test)]
mod golden {
    use super::*;

    /// The shipped scene is the simulator's output, byte for byte. `UPDATE_GOLDEN=1 cargo test
    /// golden` rewrites it after a deliberate change to the simulator.
    #[test]
    fn golden_default_scene_matches_the_simulator() {
        let s = Scene::default_scene();
        let bytes = to_xyzr_bytes(&s.render());
        if std::env::var_os("UPDATE_GOLDEN").is_some() {
            let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/hil/scenes");
            std::fs::write(format!("{dir}/default.bin"), &bytes).unwrap();
            std::fs::write(format!("{dir}/default.truth.txt"), s.truth()).unwrap();
            return;
        }
        assert!(
            DEFAULT_FRAME == bytes.as_slice(),
            "hil/scenes/default.bin differs from the simulator"
        );
        assert_eq!(DEFAULT_TRUTH, s.truth());
    }
}
