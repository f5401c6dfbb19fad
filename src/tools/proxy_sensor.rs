//! `eval --proxy N --proxy-sensor S`: the far proxy's target sensors, and a case re-sampled
//! as one of them would see it.
//!
//! A target sensor is a spinning scanner with evenly spaced beams (the widest spacing in
//! the band a far pedestrian lies in: −10° … +1° from a 1.5–2.5 m mount), an azimuth step,
//! and a vertical field of view. It stands where the host's sensor stands, `mount` metres
//! above the host's ground there. The whole case frame is re-sampled on its grid (ring
//! `k` at elevation `(k + phase) · step`, azimuth cells of its step):
//! - a **host** return is kept when its elevation seen from the target sensor lies within
//!   half the host's own beam spacing of a ring (so each ring takes about one host ring's
//!   returns at every range); per ring and azimuth cell the nearest one;
//! - a **pedestrian** return is the cut-out point nearest the ring's line per azimuth cell,
//!   moved up or down onto that line (by at most half the cut-out's own level spacing).
//!   A case is **dropped** when the cut-out's levels lie farther apart than the target's
//!   rings at the new range: the target would then see surface the cut-out does not hold;
//! - where a ring and azimuth cell hold both, the nearer surface wins as in the standard
//!   proxy: host returns behind the pedestrian (in its silhouette per ring) are removed, and a
//!   pedestrian return more than 0.3 m behind a host return is dropped.
//!
//! What it does not model: beams of uneven spacing (the dense centre of some 32- and 40-beam
//! sensors makes them *denser* near the horizon than modelled), the host's own occlusions
//! as seen from another height, beam divergence and mixed returns.

use crate::point::Point;
use std::collections::HashMap;

/// One target sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetSensor {
    /// Report name.
    pub name: &'static str,
    /// Beam spacing (degrees).
    pub el_step_deg: f32,
    /// Azimuth step (degrees).
    pub az_step_deg: f32,
    /// Lowest and highest beam (degrees).
    pub fov_deg: (f32, f32),
}

/// The target sensors: the 32-beam HDL-32E (1.33°, 0.16° at 10 Hz, −30.7° … +10.7°); a
/// 40-beam sensor at its outer spacing (1.0°, 0.2°, −25° … +15°); a 64-beam sensor over 33°
/// (0.53°, 1024 columns: 0.35°, ±16.6°); a 128-beam sensor (0.35°, 2048 columns: 0.18°,
/// ±22.5°), drawn only when named (`--proxy-sensor 128`): `mix` draws among the first
/// [`MIX_SENSORS`], so its cases stay those of session 9.
pub const TARGET_SENSORS: [TargetSensor; 4] = [
    TargetSensor {
        name: "32-beam",
        el_step_deg: 1.33,
        az_step_deg: 0.16,
        fov_deg: (-30.7, 10.7),
    },
    TargetSensor {
        name: "40-beam",
        el_step_deg: 1.0,
        az_step_deg: 0.2,
        fov_deg: (-25.0, 15.0),
    },
    TargetSensor {
        name: "64-beam",
        el_step_deg: 0.53,
        az_step_deg: 0.35,
        fov_deg: (-16.6, 16.6),
    },
    TargetSensor {
        name: "128-beam",
        el_step_deg: 0.35,
        az_step_deg: 0.18,
        fov_deg: (-22.5, 22.5),
    },
];

/// How many of [`TARGET_SENSORS`] `--proxy-sensor mix` draws from (the 32-, 40- and
/// 64-beam ones).
pub const MIX_SENSORS: usize = 3;

/// The sensor named `name` (`32`, `40`, `64`, `128`, with or without `-beam`).
pub fn target_sensor(name: &str) -> Option<usize> {
    let n = name.trim_end_matches("-beam");
    TARGET_SENSORS
        .iter()
        .position(|s| s.name.trim_end_matches("-beam") == n)
}

/// Where and how one case's target sensor stands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetPose {
    /// Index in [`TARGET_SENSORS`].
    pub sensor: usize,
    /// Height of the sensor in the frame (m): the host's ground under its sensor + mount.
    pub z: f32,
    /// Mount above the ground (m), for the report.
    pub mount_m: f32,
    /// Phase of the ring and azimuth grids (in steps).
    pub phase: [f32; 2],
    /// The host returns kept are moved onto their ring's line (by at most half the host's
    /// beam spacing in elevation, as the pedestrian's are), so every ring of the re-sampled
    /// frame is a cone about the target, as a real target sensor's would be (`eval
    /// --proxy-snap-rings`). Default false: they keep their heights, so the host's own rings
    /// show through within each target ring's band (README *The beam geometry read from
    /// the frame (session 13)*).
    pub snap_host: bool,
}

impl TargetPose {
    fn spec(&self) -> &'static TargetSensor {
        &TARGET_SENSORS[self.sensor]
    }

    /// Elevation of ring `k` (degrees).
    fn ring(&self, k: i32) -> f32 {
        (k as f32 + self.phase[0]) * self.spec().el_step_deg
    }

    /// The nearest ring to elevation `el` (degrees) within the field of view, and its
    /// elevation.
    fn nearest_ring(&self, el: f32) -> Option<(i32, f32)> {
        let s = self.spec();
        let k = (el / s.el_step_deg - self.phase[0]).round() as i32;
        let e = self.ring(k);
        (e >= s.fov_deg.0 && e <= s.fov_deg.1).then_some((k, e))
    }

    fn az_cell(&self, az: f32) -> i32 {
        (az / self.spec().az_step_deg + self.phase[1]).floor() as i32
    }

    /// Ring spacing at horizontal range `d` (m).
    pub fn ring_spacing_at(&self, d: f32) -> f32 {
        d * self.spec().el_step_deg.to_radians().tan()
    }
}

/// The largest vertical gap (m) between the height levels of a cut-out's points (points
/// within 3 cm of each other in height are one level): the coarsest vertical sampling it
/// holds, what a target's rings must exceed for the re-sampling to find a point on each.
pub fn level_spacing(points: &[Point]) -> f32 {
    let mut z: Vec<f32> = points
        .iter()
        .map(|p| p.z)
        .filter(|z| z.is_finite())
        .collect();
    z.sort_by(f32::total_cmp);
    z.windows(2)
        .map(|w| w[1] - w[0])
        .filter(|&g| g > 0.03)
        .fold(0.0, f32::max)
}

/// True when the target sees the cut-out (`spacing`, its [`level_spacing`]) at horizontal
/// range `d` without needing surface it does not hold: its levels lie no farther apart than
/// the rings there.
pub fn dense_enough(pose: &TargetPose, spacing: f32, d: f32) -> bool {
    spacing <= pose.ring_spacing_at(d)
}

/// Re-sample a case as `pose` sees it: the host's returns (`host`, with `host_half_step_deg`
/// half its own beam spacing) and, when given, the placed pedestrian's points (`ped`, with
/// `ped_half_gap` half its level spacing, m). Returns the frame's points (host first, in
/// their order) and the pedestrian returns kept.
pub fn resample(
    host: &[Point],
    host_half_step_deg: f32,
    ped: Option<(&[Point], f32)>,
    pose: &TargetPose,
) -> (Vec<Point>, usize) {
    // Pedestrian: per (ring, azimuth cell) the point nearest the ring's line, moved onto it.
    let mut cells: HashMap<(i32, i32), (f32, f32, Point)> = HashMap::new();
    if let Some((pts, half_gap)) = ped {
        for p in pts {
            let d = p.x.hypot(p.y);
            if d < 0.1 {
                continue;
            }
            let el = (p.z - pose.z).atan2(d).to_degrees();
            let Some((k, e)) = pose.nearest_ring(el) else {
                continue;
            };
            let z_line = pose.z + d * e.to_radians().tan();
            let off = (p.z - z_line).abs();
            if off > half_gap + 1e-4 {
                continue;
            }
            let key = (k, pose.az_cell(p.y.atan2(p.x).to_degrees()));
            let moved = Point::new(p.x, p.y, z_line, p.reflectance);
            match cells.get_mut(&key) {
                Some(c) if off < c.1 || (off == c.1 && d < c.0) => *c = (d, off, moved),
                Some(_) => {}
                None => {
                    cells.insert(key, (d, off, moved));
                }
            }
        }
    }
    // The pedestrian's silhouette per ring: azimuth cells between its outermost returns and
    // the nearest range in the ring.
    let mut rows: HashMap<i32, (i32, i32, f32)> = HashMap::new();
    for (&(k, j), &(d, _, _)) in &cells {
        let e = rows.entry(k).or_insert((j, j, d));
        *e = (e.0.min(j), e.1.max(j), e.2.min(d));
    }
    let mut visible: HashMap<(i32, i32), bool> = cells.keys().map(|&k| (k, true)).collect();
    // Host: per (ring, azimuth cell) the nearest return within the band of a ring.
    let mut host_cells: HashMap<(i32, i32), (f32, usize, f32)> = HashMap::new();
    for (i, p) in host.iter().enumerate() {
        let d = p.x.hypot(p.y);
        if !p.is_finite() || d < 0.1 {
            continue;
        }
        let el = (p.z - pose.z).atan2(d).to_degrees();
        let Some((k, e)) = pose.nearest_ring(el) else {
            continue;
        };
        if (el - e).abs() > host_half_step_deg {
            continue;
        }
        let key = (k, pose.az_cell(p.y.atan2(p.x).to_degrees()));
        if let Some(&(j0, j1, dmin)) = rows.get(&k) {
            if (j0..=j1).contains(&key.1) && d > dmin + 0.1 {
                continue; // shadowed by the pedestrian
            }
        }
        if let (Some(v), Some(c)) = (visible.get_mut(&key), cells.get(&key)) {
            if d < c.0 - 0.3 {
                *v = false; // the host surface hides this return
            } else {
                continue; // the pedestrian hides this host return
            }
        }
        match host_cells.get_mut(&key) {
            Some(c) if d < c.0 => *c = (d, i, e),
            Some(_) => {}
            None => {
                host_cells.insert(key, (d, i, e));
            }
        }
    }
    let mut keep: Vec<(usize, f32, f32)> = host_cells
        .into_values()
        .map(|(d, i, e)| (i, d, e))
        .collect();
    keep.sort_unstable_by_key(|k| k.0);
    let mut out: Vec<Point> = keep
        .into_iter()
        .map(|(i, d, e)| {
            let p = host[i];
            if pose.snap_host {
                Point::new(p.x, p.y, pose.z + d * e.to_radians().tan(), p.reflectance)
            } else {
                p
            }
        })
        .collect();
    // The pedestrian's returns in a fixed order (the map's is not).
    let mut ped_pts: Vec<((i32, i32), Point)> = cells
        .into_iter()
        .filter(|(k, _)| visible[k])
        .map(|(k, (_, _, p))| (k, p))
        .collect();
    ped_pts.sort_by_key(|(k, _)| *k);
    let kept = ped_pts.len();
    out.extend(ped_pts.into_iter().map(|(_, p)| p));
    (out, kept)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(sensor: usize) -> TargetPose {
        TargetPose {
            sensor,
            z: 0.0,
            mount_m: 1.73,
            phase: [0.5, 0.5],
            snap_host: false,
        }
    }

    /// A dense upright body 0.4 m wide, 1.7 m tall, at `x` m ahead, feet at −1.73 m.
    fn body(x: f32) -> Vec<Point> {
        let mut pts = Vec::new();
        for j in 0..9 {
            for k in 0..86 {
                pts.push(Point::new(
                    x,
                    -0.2 + 0.05 * j as f32,
                    -1.73 + 0.02 * k as f32,
                    0.0,
                ));
            }
        }
        pts
    }

    #[test]
    fn a_far_body_on_32_beams_is_a_few_rings_on_their_lines() {
        let p = pose(0);
        let pts = body(25.0);
        let (out, kept) = resample(&[], 0.21, Some((&pts, 0.015)), &p);
        assert_eq!(out.len(), kept);
        // 1.7 m at 25 m spans 3.9°: 2 or 3 rings of 1.33°; 0.4 m spans 0.92°: 6–7 azimuth
        // cells of 0.16°.
        let mut rings: Vec<i32> = out
            .iter()
            .map(|q| ((q.z.atan2(q.x.hypot(q.y)).to_degrees() / 1.33) - 0.5).round() as i32)
            .collect();
        rings.dedup();
        assert!((2..=3).contains(&rings.len()), "{rings:?}");
        assert!((12..=21).contains(&kept), "{kept}");
        for q in &out {
            let el = q.z.atan2(q.x.hypot(q.y)).to_degrees() / 1.33 - 0.5;
            assert!((el - el.round()).abs() < 1e-3, "{q:?} off its ring");
        }
    }

    #[test]
    fn the_body_shadows_the_host_and_a_sparse_cut_out_is_refused() {
        let p = pose(0);
        let pts = body(20.0);
        // A wall 30 m ahead, dense.
        let mut wall = Vec::new();
        for i in 0..200 {
            for k in 0..200 {
                wall.push(Point::new(
                    30.0,
                    -2.0 + 0.02 * i as f32,
                    -1.73 + 0.02 * k as f32,
                    0.0,
                ));
            }
        }
        let (out, kept) = resample(&wall, 0.21, Some((&pts, 0.015)), &p);
        assert!(kept > 0);
        let behind = out
            .iter()
            .filter(|q| q.x == 30.0 && q.y.abs() < 0.25 && q.z < -0.1)
            .count();
        assert_eq!(behind, 0);
        assert!(out.iter().filter(|q| q.x == 30.0).count() > 20);
        // Levels 0.02 m apart are one level (gap 0): dense enough at 20 m on 32 beams
        // (0.46 m); levels 0.6 m apart are not.
        assert_eq!(level_spacing(&pts), 0.0);
        let two = [
            Point::new(20.0, 0.0, 0.0, 0.0),
            Point::new(20.0, 0.0, 0.6, 0.0),
        ];
        assert!((level_spacing(&two) - 0.6).abs() < 1e-5);
        assert!(dense_enough(&p, level_spacing(&pts), 20.0));
        assert!(!dense_enough(&p, 0.6, 20.0));
        assert_eq!(target_sensor("40"), Some(1));
        assert_eq!(target_sensor("64-beam"), Some(2));
        assert_eq!(target_sensor("16"), None);
    }
}
