//! The scenario simulator (host tool, std): a deterministic, seeded world — urban streets
//! or off-road terrain — a vehicle that obeys the brake request, and virtual sensors that
//! emit exactly the bytes the real devices send.
//!
//! - [`world`]: ground (slope, ditch), objects with materials (cars, pedestrians, cyclists,
//!   poles, walls, kerbs, rocks, trunks, porous shrubs, water), their motion and the ground
//!   truth (boxes, classes, traversable cells); the ray caster.
//! - [`scenes`]: the scene builders (`urban-stop`, `offroad`, …).
//! - [`vehicle`]: the simulated vehicle (speed, yaw rate, brake with actuator delay) and its
//!   CAN frames `VEH_Motion`, `VEH_Imu`, `VEH_GnssPos` (E2E counter and CRC).
//! - [`lidar`]: an MRS1104 (4 layers, CoLa-B / CoLa-A `LMDscandata` on TCP) and an LMS2xx
//!   pushbroom (serial `B0` telegrams with CRC), ray-cast on their real angular grids with
//!   range noise, reflectivity by material and occlusion.
//! - [`camera`]: a pinhole renderer into YUYV frames of the project's frame file format.
//!
//! The same scene, seed and brake commands always give the same bytes: every random draw
//! comes from one [`Rng`] per sensor, called in a fixed order.

pub mod camera;
pub mod catalog;
pub mod lidar;
pub mod scenes;
pub mod session;
pub mod vehicle;
pub mod world;

use world::{Shape, World};

pub use vehicle::Vehicle;

/// A seeded SplitMix64 generator: small, fast, and the same sequence on every machine.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator for `seed` and a stream number (one stream per sensor).
    pub fn new(seed: u64, stream: u64) -> Self {
        let mut r = Self(seed ^ stream.wrapping_mul(0xA076_1D64_78BD_642F));
        r.next_u64();
        r
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Standard normal (Box–Muller, one value per call).
    pub fn gauss(&mut self) -> f32 {
        let u1 = self.uniform().max(1e-7);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (core::f32::consts::TAU * u2).cos()
    }
}

/// A sensor's mount in the vehicle frame (m, degrees; roll about x, then pitch about y, then
/// yaw about z; positive pitch tilts the view down).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Mount {
    /// Forward of the rear axle (m).
    pub x: f32,
    /// Left (m).
    pub y: f32,
    /// Up from the ground (m).
    pub z: f32,
    /// Roll (degrees).
    pub roll: f32,
    /// Pitch (degrees, positive down).
    pub pitch: f32,
    /// Yaw (degrees, positive left).
    pub yaw: f32,
}

impl Mount {
    /// Rotate a sensor-frame direction into the vehicle frame (R = Rz(yaw) Ry(pitch) Rx(roll)).
    pub fn rotate(&self, d: [f32; 3]) -> [f32; 3] {
        let (sr, cr) = self.roll.to_radians().sin_cos();
        let (sp, cp) = self.pitch.to_radians().sin_cos();
        let (sy, cy) = self.yaw.to_radians().sin_cos();
        // Rx(roll)
        let (x, y, z) = (d[0], cr * d[1] - sr * d[2], sr * d[1] + cr * d[2]);
        // Ry(pitch): +pitch turns +x towards -z (view down).
        let (x, z) = (cp * x + sp * z, -sp * x + cp * z);
        // Rz(yaw)
        [cy * x - sy * y, sy * x + cy * y, z]
    }
}

/// The vehicle's pose in the world (x, y in m, heading in rad).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// World x (m).
    pub x: f32,
    /// World y (m).
    pub y: f32,
    /// Heading (rad, positive left of world x).
    pub yaw: f32,
}

impl Pose {
    /// A vehicle-frame point or direction into the world: `(origin, direction)`.
    pub fn sensor_ray(&self, mount: &Mount, dir_sensor: [f32; 3]) -> ([f32; 3], [f32; 3]) {
        let dv = mount.rotate(dir_sensor);
        let (s, c) = self.yaw.sin_cos();
        let o = [
            self.x + c * mount.x - s * mount.y,
            self.y + s * mount.x + c * mount.y,
            mount.z,
        ];
        let d = [c * dv[0] - s * dv[1], s * dv[0] + c * dv[1], dv[2]];
        (o, d)
    }

    /// A world point in the vehicle frame (x forward, y left).
    pub fn to_vehicle(&self, wx: f32, wy: f32) -> (f32, f32) {
        let (s, c) = self.yaw.sin_cos();
        let (dx, dy) = (wx - self.x, wy - self.y);
        (c * dx + s * dy, -s * dx + c * dy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rng_is_seeded_and_repeatable() {
        let a: Vec<u64> = (0..4)
            .scan(Rng::new(7, 1), |r, _| Some(r.next_u64()))
            .collect();
        let b: Vec<u64> = (0..4)
            .scan(Rng::new(7, 1), |r, _| Some(r.next_u64()))
            .collect();
        let c: Vec<u64> = (0..4)
            .scan(Rng::new(7, 2), |r, _| Some(r.next_u64()))
            .collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
        let mut r = Rng::new(1, 0);
        let m: f32 = (0..10_000).map(|_| r.gauss()).sum::<f32>() / 10_000.0;
        assert!(m.abs() < 0.05, "mean {m}");
    }

    #[test]
    fn positive_pitch_looks_down_and_yaw_left() {
        let m = Mount {
            pitch: 30.0,
            ..Mount::default()
        };
        let d = m.rotate([1.0, 0.0, 0.0]);
        assert!(d[2] < -0.49 && d[2] > -0.51, "{d:?}");
        let m = Mount {
            yaw: 90.0,
            ..Mount::default()
        };
        let d = m.rotate([1.0, 0.0, 0.0]);
        assert!(d[1] > 0.99, "{d:?}");
    }
}

/// Moves (±2.5 m along, ±1 m across) and resizes (×0.8–1.25) every object of `world` with a
/// generator seeded by `seed`: a differently laid-out scene of the same kind (the manifest's
/// `jitter`).
pub fn jitter_world(world: &mut World, seed: u64) {
    let mut rng = Rng::new(seed, 77);
    let mut u = |lo: f32, hi: f32| lo + (hi - lo) * rng.uniform();
    for o in &mut world.objects {
        o.x += u(-2.5, 2.5);
        o.y += u(-1.0, 1.0);
        let k = u(0.8, 1.25);
        o.shape = match o.shape {
            Shape::Box {
                length,
                width,
                height,
                yaw,
            } => Shape::Box {
                length: length * k,
                width: width * k,
                height: height * k,
                yaw,
            },
            Shape::Cylinder { radius, height } => Shape::Cylinder {
                radius: radius * k,
                height: height * k,
            },
            Shape::Log {
                radius,
                length,
                yaw,
            } => Shape::Log {
                radius: radius * k,
                length: length * k,
                yaw: yaw + u(-0.3, 0.3),
            },
            Shape::Ellipsoid { rx, ry, rz } => Shape::Ellipsoid {
                rx: rx * k,
                ry: ry * k,
                rz: rz * k,
            },
            Shape::Surface { length, width } => Shape::Surface {
                length: length * k,
                width: width * k,
            },
        };
    }
}

/// `ugv-perception sim --out DIR [--only NAME] [--seed S] [--jitter J] [--recording FILE]`: writes the committed
/// scenarios (see [`catalog`]) into `DIR` and records each one's golden run
/// (`replay --update-golden`).
pub mod cmd {
    use crate::tools::replay::{self, Options};
    use crate::tools::sim::catalog;
    use anyhow::Context;
    use clap::Parser;
    use std::path::PathBuf;
    use std::process::ExitCode;

    #[derive(Parser, Debug)]
    #[command(
        name = "ugv-perception sim",
        about = "Write the simulated HIL scenarios and their golden runs"
    )]
    struct Args {
        /// Folder to write the scenario folders into (e.g. hil/scenarios).
        #[arg(long)]
        out: PathBuf,
        /// Only the scenario of this name.
        #[arg(long)]
        only: Option<String>,
        /// Simulator seed instead of the catalog's (sensor and camera noise); with `--jitter`,
        /// scenes to measure on that are not the committed ones (write them to a temporary
        /// folder, not over `hil/scenarios`).
        #[arg(long)]
        seed: Option<u64>,
        /// Lay the scene out differently: every object moved and resized by a generator seeded
        /// by J (the manifest's `jitter`).
        #[arg(long)]
        jitter: Option<u64>,
        /// The TiM781S capture for the recorded scenario.
        #[arg(long, default_value = "hil/recordings/tim781s_1s.pcapng")]
        recording: PathBuf,
    }

    /// Entry point.
    ///
    /// # Errors
    /// Unwritable folders, a failing golden run.
    pub fn main(args: &[String]) -> anyhow::Result<ExitCode> {
        let a = match crate::tools::parse_args::<Args>("sim", args) {
            Ok(a) => a,
            Err(code) => return Ok(code),
        };
        let want = |n: &str| a.only.as_deref().is_none_or(|o| o == n);
        let stdout = std::io::stdout();
        let mut out = stdout.lock();
        let opts = Options {
            update_golden: true,
            ..Options::default()
        };
        for mut m in catalog::simulated() {
            if !want(&m.name) {
                continue;
            }
            if let Some(s) = a.seed {
                m.seed = s;
            }
            m.jitter = a.jitter;
            let dir = a.out.join(&m.name);
            std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
            std::fs::write(dir.join("manifest.toml"), m.to_toml())?;
            // Empty channel files so the folder opens; the golden run fills them.
            for l in &m.lasers {
                std::fs::write(
                    dir.join(&l.file),
                    crate::tools::scenario::channel_bytes(l.driver, &[]),
                )?;
            }
            let s = replay::replay(&dir, &opts, &mut out)?;
            use std::io::Write;
            writeln!(out, "{}", replay::summary_line(&s))?;
        }
        if want(catalog::RECORDED) {
            let dir = a.out.join(catalog::RECORDED);
            catalog::write_recorded(&dir, &a.recording)?;
            let s = replay::replay(&dir, &opts, &mut out)?;
            use std::io::Write;
            writeln!(out, "{}", replay::summary_line(&s))?;
        }
        Ok(ExitCode::SUCCESS)
    }
}
