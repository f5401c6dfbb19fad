//! Perturbations of a labelled frame that a real vehicle adds and the dev sets do not show
//! (`eval --tilt`, `--range-noise`, `--dropout`; issue 12 asks 1, 3, 6).
//!
//! Applied to each frame's points before detection, with the labels moved consistently:
//! - **Tilt** (`--tilt PITCH_DEG,ROLL_DEG`): the sensor mounted pitched and rolled. The frame's
//!   points are seen from a sensor whose axes are rotated by roll about x, then pitch about y
//!   (the simulator's `Mount` order): positive pitch is nose down (the ground ahead reads
//!   higher, `z' = x·sin θ + z·cos θ`), positive roll is left side up (the ground on the
//!   left reads lower). Points and label centres turn about the sensor's origin
//!   ([`sensor_origin`]); a label's yaw follows its turned length axis and its height grows to
//!   the vertical extent of the turned box, so the points of the object stay inside it.
//! - **Range noise** (`--range-noise SIGMA_M`): every return moved along its ray from the
//!   sensor's origin by a Gaussian of σ metres (seeded).
//! - **Dropout** (`--dropout SHARE[,RUN]`): missing returns in pieces of scan lines: the
//!   returns are grouped by the host sensor's angular grid (one elevation band × `RUN`
//!   azimuth steps, [`super::eval_proxy::host_sensor`]) and each group is dropped with
//!   probability `SHARE` (seeded). The angular grid, not the stored order, defines the runs:
//!   KITTI stores its points ring by ring, Argoverse 2 in firing order (all lasers of one
//!   azimuth, two sensors interleaved), and a run should be a piece of one scan line in both.
//!
//! Order: dropout and noise (the measurement) in the sensor's own frame, then the tilt (the
//! mount); noise along the ray and the turn about the origin commute.
//!
//! Reflectance does not reach detection (the deployed network does not read the reflectance
//! variance; `tests/detect_perturb.rs` checks a frame with its reflectance zeroed gives the
//! same obstacles and classes), so there is no `--no-intensity`.

use super::dataset::Labelled;
use crate::point::Point;

/// What to do to each frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Perturb {
    /// Pitch and roll of the mount (rad).
    pub tilt: (f32, f32),
    /// σ of the range noise (m).
    pub range_noise_m: f32,
    /// Share of the returns dropped, and the run length in azimuth steps.
    pub dropout: (f32, u32),
    /// Seed of the noise and the dropout.
    pub seed: u64,
}

impl Default for Perturb {
    fn default() -> Self {
        Self {
            tilt: (0.0, 0.0),
            range_noise_m: 0.0,
            dropout: (0.0, 1),
            seed: 2026,
        }
    }
}

/// The sensor's origin in a data set's frame (m): KITTI and SemanticKITTI are in the sensor
/// frame; Argoverse 2 in the ego frame with its roof sensors about 1.9 m above the ground at
/// the origin (the proxy's host height, [`super::eval_proxy::host_sensor`]).
pub fn sensor_origin(source: &str) -> [f32; 3] {
    [0.0, 0.0, super::eval_proxy::host_sensor(source).2]
}

/// SplitMix64 finaliser.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Uniform in [0, 1) from 64 bits.
fn unit(z: u64) -> f32 {
    (z >> 40) as f32 / (1u64 << 24) as f32
}

impl Perturb {
    /// True when the perturbation changes nothing.
    pub fn is_identity(&self) -> bool {
        self.tilt == (0.0, 0.0) && self.range_noise_m == 0.0 && self.dropout.0 == 0.0
    }

    /// The sensor's axes in the frame (columns of R = R_y(pitch) · R_x(roll)).
    fn axes(&self) -> [[f32; 3]; 3] {
        let (sp, cp) = self.tilt.0.sin_cos();
        let (sr, cr) = self.tilt.1.sin_cos();
        // x axis: R_y(θ)·e_x with nose down = (cos θ, 0, −sin θ); y: R_y·R_x·e_y; z likewise.
        [
            [cp, 0.0, -sp],
            [sp * sr, cr, cp * sr],
            [sp * cr, -sr, cp * cr],
        ]
    }

    /// A point of the frame as the tilted sensor sees it: p' = Rᵀ (p − o) + o.
    fn turn(&self, p: [f32; 3], o: [f32; 3]) -> [f32; 3] {
        let a = self.axes();
        let d = [p[0] - o[0], p[1] - o[1], p[2] - o[2]];
        let dot = |u: [f32; 3]| u[0] * d[0] + u[1] * d[1] + u[2] * d[2];
        [o[0] + dot(a[0]), o[1] + dot(a[1]), o[2] + dot(a[2])]
    }

    /// A direction as the tilted sensor sees it: Rᵀ v.
    fn turn_dir(&self, v: [f32; 3]) -> [f32; 3] {
        self.turn(v, [0.0; 3])
    }

    /// Perturb the points of one frame (`stream` makes the noise and dropout of each frame or
    /// case its own), whose sensor stands at `origin` with the angular grid `steps_deg`
    /// (elevation, azimuth).
    pub fn points(
        &self,
        pts: &mut Vec<Point>,
        origin: [f32; 3],
        steps_deg: (f32, f32),
        stream: u64,
    ) {
        self.points_from(pts, origin, steps_deg, stream, 0);
    }

    /// [`Perturb::points`] for a part of a frame whose first point is the frame's
    /// `first_index`-th (its noise is drawn on from the part before it; the dropout's runs
    /// are the frame's).
    pub fn points_from(
        &self,
        pts: &mut Vec<Point>,
        origin: [f32; 3],
        steps_deg: (f32, f32),
        stream: u64,
        first_index: u64,
    ) {
        if self.is_identity() {
            return;
        }
        let o = origin;
        let key = mix(self.seed ^ mix(stream));
        let (share, run) = self.dropout;
        if share > 0.0 {
            let (de, da) = (
                steps_deg.0.to_radians(),
                steps_deg.1.to_radians() * run.max(1) as f32,
            );
            pts.retain(|p| {
                let (dx, dy, dz) = (p.x - o[0], p.y - o[1], p.z - o[2]);
                if !(dx.is_finite() && dy.is_finite() && dz.is_finite()) {
                    return true;
                }
                let el = (dz.atan2(dx.hypot(dy)) / de).floor() as i64;
                let az = ((dy.atan2(dx) + core::f32::consts::PI) / da).floor() as i64;
                let h = mix(key ^ mix((el as u64) << 32 ^ (az as u64 & 0xFFFF_FFFF)));
                unit(h) >= share
            });
        }
        if self.range_noise_m > 0.0 {
            for (i, p) in pts.iter_mut().enumerate() {
                let (dx, dy, dz) = (p.x - o[0], p.y - o[1], p.z - o[2]);
                let r = (dx * dx + dy * dy + dz * dz).sqrt();
                if !(r.is_finite() && r > 1e-3) {
                    continue;
                }
                // Box–Muller from two draws of this point's own hash.
                let h = mix(key ^ mix(0x5EED ^ (first_index + i as u64) << 1));
                let u1 = unit(h).max(1e-7);
                let u2 = unit(mix(h));
                let g = (-2.0 * u1.ln()).sqrt() * (core::f32::consts::TAU * u2).cos();
                let k = 1.0 + self.range_noise_m * g / r;
                p.x = o[0] + dx * k;
                p.y = o[1] + dy * k;
                p.z = o[2] + dz * k;
            }
        }
        if self.tilt != (0.0, 0.0) {
            for p in pts.iter_mut() {
                let q = self.turn([p.x, p.y, p.z], o);
                (p.x, p.y, p.z) = (q[0], q[1], q[2]);
            }
        }
    }

    /// Move a label with the points: its centre turned about `origin`, its yaw that of its
    /// turned length axis, its size the extents of the turned box along that heading, across
    /// it and upright (the upright box around the turned one: at 5° a car's footprint grows
    /// by about 0.13 m, its gate by half that).
    pub fn label(&self, l: &mut Labelled, origin: [f32; 3]) {
        if self.tilt == (0.0, 0.0) {
            return;
        }
        l.center = self.turn(l.center, origin);
        let (s, c) = l.yaw.sin_cos();
        let u = self.turn_dir([c, s, 0.0]);
        let v = self.turn_dir([-s, c, 0.0]);
        let w = self.turn_dir([0.0, 0.0, 1.0]);
        l.yaw = u[1].atan2(u[0]);
        // Extents of the turned box along its new heading, across it and upright.
        let (sy, cy) = l.yaw.sin_cos();
        let along = |e: [f32; 3]| {
            let d = |a: [f32; 3]| (a[0] * e[0] + a[1] * e[1] + a[2] * e[2]).abs();
            l.size[0] * d(u) + l.size[1] * d(v) + l.size[2] * d(w)
        };
        l.size = [
            along([cy, sy, 0.0]),
            along([-sy, cy, 0.0]),
            along([0.0, 0.0, 1.0]),
        ];
    }
}

/// Parse `--tilt PITCH_DEG,ROLL_DEG` (each within ±30°) into radians.
pub fn parse_tilt(s: &str) -> Result<(f32, f32), String> {
    let v = numbers(s)?;
    match v.as_slice() {
        [p, r] if p.abs() <= 30.0 && r.abs() <= 30.0 => Ok((p.to_radians(), r.to_radians())),
        _ => Err("expected PITCH_DEG,ROLL_DEG, both finite and within ±30".into()),
    }
}

/// Parse `--range-noise SIGMA_M` (0 ≤ σ ≤ 1 m).
pub fn parse_noise(s: &str) -> Result<f32, String> {
    match numbers(s)?.as_slice() {
        [v] if (0.0..=1.0).contains(v) => Ok(*v),
        _ => Err("expected SIGMA_M, a number of m in 0..=1".into()),
    }
}

/// Parse `--dropout SHARE[,RUN]` (share in 0..1, run ≥ 1 azimuth steps, default 1).
pub fn parse_dropout(s: &str) -> Result<(f32, u32), String> {
    let v = numbers(s)?;
    let (share, run) = match v.as_slice() {
        [a] => (*a, 1.0),
        [a, b] => (*a, *b),
        _ => return Err("expected SHARE[,RUN]".into()),
    };
    if !(0.0..1.0).contains(&share) || !(1.0..=10_000.0).contains(&run) || run.fract() != 0.0 {
        return Err("SHARE must be in 0..1 and RUN a whole number of azimuth steps >= 1".into());
    }
    Ok((share, run as u32))
}

fn numbers(s: &str) -> Result<Vec<f32>, String> {
    s.split(',')
        .map(|t| {
            t.trim()
                .parse::<f32>()
                .map_err(|e| format!("`{t}`: {e}"))
                .and_then(|v| {
                    if v.is_finite() {
                        Ok(v)
                    } else {
                        Err(format!("`{t}` is not finite"))
                    }
                })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tools::dataset::Class;

    fn ground_ring(z: f32) -> Vec<Point> {
        let mut v = Vec::new();
        for i in 0..360 {
            let a = (i as f32).to_radians();
            for r in [5.0f32, 10.0, 20.0] {
                v.push(Point::new(r * a.cos(), r * a.sin(), z, 0.5));
            }
        }
        v
    }

    #[test]
    fn identity_changes_nothing() {
        let mut pts = ground_ring(-1.73);
        let before = pts.clone();
        Perturb::default().points(&mut pts, [0.0; 3], (0.42, 0.17), 0);
        assert_eq!(pts, before);
    }

    #[test]
    fn nose_down_pitch_raises_the_ground_ahead() {
        let p = Perturb {
            tilt: (3f32.to_radians(), 0.0),
            ..Perturb::default()
        };
        let mut pts = vec![
            Point::new(10.0, 0.0, -1.73, 0.0),
            Point::new(-10.0, 0.0, -1.73, 0.0),
        ];
        p.points(&mut pts, [0.0; 3], (0.42, 0.17), 0);
        let t = 3f32.to_radians();
        assert!((pts[0].z - (10.0 * t.sin() - 1.73 * t.cos())).abs() < 1e-5);
        assert!((pts[1].z - (-10.0 * t.sin() - 1.73 * t.cos())).abs() < 1e-5);
        // Ranges are kept (a rotation about the sensor).
        assert!((pts[0].x.hypot(pts[0].z) - 10.0f32.hypot(1.73)).abs() < 1e-4);
    }

    #[test]
    fn left_up_roll_lowers_the_ground_on_the_left() {
        let p = Perturb {
            tilt: (0.0, 2f32.to_radians()),
            ..Perturb::default()
        };
        let o = [0.0, 0.0, 1.9];
        let mut pts = vec![
            Point::new(0.0, 10.0, 0.0, 0.0),
            Point::new(0.0, -10.0, 0.0, 0.0),
        ];
        p.points(&mut pts, o, (0.33, 0.2), 0);
        assert!(pts[0].z < -0.3 && pts[1].z > 0.3, "{pts:?}");
        // Turning about the origin keeps the distance to it.
        let d = |q: &Point| (q.x * q.x + q.y * q.y + (q.z - 1.9) * (q.z - 1.9)).sqrt();
        assert!((d(&pts[0]) - 10.0f32.hypot(1.9)).abs() < 1e-4);
    }

    #[test]
    fn labels_turn_with_their_points() {
        let p = Perturb {
            tilt: (4f32.to_radians(), -3f32.to_radians()),
            ..Perturb::default()
        };
        let mut l = Labelled {
            class: Class::Car,
            center: [12.0, 4.0, -0.95],
            size: [4.4, 1.8, 1.5],
            yaw: 0.6,
        };
        // Points filling the box, turned as the label is, stay inside the turned label.
        let mut pts = Vec::new();
        let (s, c) = l.yaw.sin_cos();
        for i in 0..=10 {
            for j in 0..=10 {
                for k in 0..=10 {
                    let (u, v, w) = (
                        (i as f32 / 10.0 - 0.5) * 4.39,
                        (j as f32 / 10.0 - 0.5) * 1.79,
                        (k as f32 / 10.0 - 0.5) * 1.49,
                    );
                    pts.push(Point::new(
                        l.center[0] + u * c - v * s,
                        l.center[1] + u * s + v * c,
                        l.center[2] + w,
                        0.0,
                    ));
                }
            }
        }
        let n = pts.len();
        assert_eq!(l.count_inside(&pts), n);
        let centroid = |v: &[Point]| {
            let k = v.len() as f32;
            [
                v.iter().map(|q| q.x).sum::<f32>() / k,
                v.iter().map(|q| q.y).sum::<f32>() / k,
                v.iter().map(|q| q.z).sum::<f32>() / k,
            ]
        };
        p.points(&mut pts, [0.0; 3], (0.42, 0.17), 0);
        p.label(&mut l, [0.0; 3]);
        let m = centroid(&pts);
        for a in 0..3 {
            assert!((m[a] - l.center[a]).abs() < 1e-3, "{m:?} vs {:?}", l.center);
        }
        // The upright box around the turned one holds every point, and it is hardly larger.
        assert_eq!(l.count_inside(&pts), n);
        assert!(l.size[2] > 1.5 && l.size[2] < 1.5 + 4.4 * 0.1 + 1.8 * 0.1);
        assert!(
            l.size[0] > 4.4 && l.size[0] < 4.4 + 1.5 * 0.1 + 1.8 * 0.01,
            "{:?}",
            l.size
        );
    }

    #[test]
    fn range_noise_moves_along_the_ray_with_its_sigma() {
        let p = Perturb {
            range_noise_m: 0.02,
            ..Perturb::default()
        };
        let o = [0.0, 0.0, 1.9];
        let clean = ground_ring(0.0);
        let mut pts = clean.clone();
        p.points(&mut pts, o, (0.33, 0.2), 7);
        let mut sum2 = 0.0f64;
        for (a, b) in clean.iter().zip(&pts) {
            let da = [a.x - o[0], a.y - o[1], a.z - o[2]];
            let db = [b.x - o[0], b.y - o[1], b.z - o[2]];
            let ra = (da[0] * da[0] + da[1] * da[1] + da[2] * da[2]).sqrt();
            let rb = (db[0] * db[0] + db[1] * db[1] + db[2] * db[2]).sqrt();
            // Same direction.
            for k in 0..3 {
                assert!((da[k] / ra - db[k] / rb).abs() < 1e-5);
            }
            sum2 += f64::from(rb - ra).powi(2);
            assert_eq!(a.reflectance, b.reflectance);
        }
        let sd = (sum2 / clean.len() as f64).sqrt();
        assert!((sd - 0.02).abs() < 0.002, "sd {sd}");
        // Seeded: the same stream gives the same points, another stream others.
        let mut again = clean.clone();
        p.points(&mut again, o, (0.33, 0.2), 7);
        assert_eq!(again, pts);
        let mut other = clean.clone();
        p.points(&mut other, o, (0.33, 0.2), 8);
        assert_ne!(other, pts);
    }

    #[test]
    fn dropout_removes_its_share_in_runs_along_a_scan_line() {
        // One scan line (elevation −10°), 0.2° azimuth steps, a full turn.
        let mut line = Vec::new();
        for i in 0..1800 {
            let a = (-180.0 + 0.2 * (i as f32 + 0.5)).to_radians();
            let r = 10.0;
            line.push(Point::new(
                r * a.cos(),
                r * a.sin(),
                -r * 10f32.to_radians().tan(),
                0.0,
            ));
        }
        for (share, run) in [(0.1f32, 1u32), (0.3, 1), (0.3, 20)] {
            let p = Perturb {
                dropout: (share, run),
                ..Perturb::default()
            };
            let mut kept = line.clone();
            p.points(&mut kept, [0.0; 3], (0.33, 0.2), 3);
            let dropped = 1.0 - kept.len() as f32 / line.len() as f32;
            assert!(
                (dropped - share).abs() < 0.1,
                "{share} {run}: dropped {dropped}"
            );
            // Gaps come in whole runs: count the dropped stretches along the line.
            let kept_set: Vec<bool> = line.iter().map(|q| kept.contains(q)).collect();
            let mut stretches = 0;
            for i in 0..kept_set.len() {
                if !kept_set[i] && (i == 0 || kept_set[i - 1]) {
                    stretches += 1;
                }
            }
            let mean_len = (line.len() - kept.len()) as f32 / stretches.max(1) as f32;
            assert!(
                mean_len >= run as f32 * 0.9,
                "{share} {run}: runs of {mean_len}"
            );
        }
    }

    #[test]
    fn parsers_refuse_bad_values() {
        assert!(parse_tilt("2,-3").is_ok());
        assert!(
            parse_tilt("2").is_err() && parse_tilt("40,0").is_err() && parse_tilt("nan,0").is_err()
        );
        assert_eq!(parse_noise("0.02"), Ok(0.02));
        assert!(parse_noise("-0.01").is_err() && parse_noise("2").is_err());
        assert_eq!(parse_dropout("0.3"), Ok((0.3, 1)));
        assert_eq!(parse_dropout("0.1,20"), Ok((0.1, 20)));
        assert!(
            parse_dropout("1.0").is_err()
                && parse_dropout("0.1,0").is_err()
                && parse_dropout("0.1,2.5").is_err()
        );
    }
}
