//! Training data for the network (std): real objects cut from the shared LiDAR data, turned
//! into feature vectors by the project's own [`crate::perception::features::from_points`].
//!
//! Sources (all under `../shared/data/lidar/` relative to the crate root by default):
//! - `lidarnet_objects/lidarnet_objects.csv`: LiDARNet objects (car, pedestrian, bush,
//!   pole/trunk), one point a line. Its y axis is vertical and its unit is 0.2 m (a pedestrian
//!   is ≈ 8.3 units tall, a car ≈ 7.5 units high and ≈ 18 units long), so a point
//!   `(x, y, z)` becomes `(0.2 x, 0.2 z, 0.2 y)` metres (x forward, y left, z up). No intensity:
//!   the reflectance is 0, so these objects have zero reflectance variance.
//! - `kitti_full/training` and `kitti_reduced/training`: every labelled box (`label_2`, camera
//!   frame) with the velodyne points inside it (via `calib`'s `R0_rect · Tr_velo_to_cam`).
//! - `argoverse2/*.txt`: every labelled box (ego frame) with the sweep's points inside it
//!   (intensity 0–255 scaled to 0–1).
//!
//! - the detector's own clusters on those labelled KITTI and Argoverse 2 frames
//!   ([`detector_clusters`]): partial views, fragments and merges as the network meets them
//!   at run time, labelled by the object they lie on.
//!
//! Points within [`GROUND_MARGIN_M`] of a box's bottom face are left out (the detector removes
//! the ground before clustering), and boxes with fewer than [`MIN_POINTS`] points are skipped
//! (counted). Each sample carries a *group* (LiDARNet object, KITTI frame, Argoverse log) so
//! the held-out split never puts views of one scene on both sides.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use crate::nn::Profile;
use crate::perception::features::{from_points, FEATURE_LEN};
use crate::point::Point;
use crate::tools::dataset;

/// Boxes with fewer points than this are skipped.
pub const MIN_POINTS: usize = 20;
/// Points this close above a box's bottom face count as ground and are left out (m).
pub const GROUND_MARGIN_M: f32 = 0.15;
/// LiDARNet's unit in metres.
pub const LIDARNET_UNIT_M: f32 = 0.2;
/// Cell and height-voxel size used for the features (the detection grid's default, m).
pub const CELL_M: f32 = crate::config::budget::GRID_DEFAULT_CELL_MM as f32 / 1000.0;
/// Height-voxel size (m).
pub const Z_CELL_M: f32 = crate::config::budget::GRID_DEFAULT_Z_CELL_MM as f32 / 1000.0;

/// One labelled object.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// The feature vector ([`crate::perception::features::FeatureVector::to_array`]).
    pub features: [f32; FEATURE_LEN],
    /// The dataset's own label, lower case (`car`, `pedestrian`, `bush`, `pole`, `van`, …).
    pub label: String,
    /// Split group: objects of one group are all trained on or all held out.
    pub group: String,
    /// Dataset name (`lidarnet`, `kitti`, `argoverse2`).
    pub source: &'static str,
    /// True for a cluster the detector produced on a labelled frame (a partial view, a
    /// fragment or a merge, as the network sees objects at run time); false for a
    /// ground-truth cut-out.
    pub from_detector: bool,
    /// True for an object of a thinned copy of its frame ([`thin_rings`]: a sensor with half
    /// the beams): trained on, never scored.
    pub augmented: bool,
}

/// Width of the elevation bands of [`thin_rings`] (degrees): about one beam of a 64-beam
/// sensor (HDL-64E: 0.33–0.5°), two to three of the central beams of a VLP-32C.
pub const THIN_BAND_DEG: f32 = 0.4;

/// Where the sensor sits in each data set's frame (m above the frame's origin), for the
/// elevation of [`thin_rings`]: KITTI and LiDARNet are in the sensor frame (0); Argoverse 2
/// is in the ego frame with its lidars on the roof (about 1.9 m; an estimate — the bands
/// only need to follow the beams' elevation order).
pub fn sensor_z(source: &str) -> f32 {
    match source {
        "argoverse2" => 1.9,
        _ => 0.0,
    }
}

/// The points of every other band of elevation ([`THIN_BAND_DEG`] wide, seen from a sensor
/// at height `sensor_z` above the origin): the frame as a sensor with about half the beams
/// would see it (the same horizontal resolution, twice the spacing between rings), so the
/// network meets the sparser views of an unseen sensor.
pub fn thin_rings(points: &[Point], sensor_z: f32) -> Vec<Point> {
    points
        .iter()
        .filter(|p| {
            let r = (p.x * p.x + p.y * p.y).sqrt();
            let el = (p.z - sensor_z).atan2(r).to_degrees();
            let band = (el / THIN_BAND_DEG).floor();
            band.is_finite() && (band as i64).rem_euclid(2) == 0
        })
        .copied()
        .collect()
}

/// What loading skipped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LoadStats {
    /// Boxes with fewer than [`MIN_POINTS`] points.
    pub too_few_points: usize,
    /// Boxes whose features could not be computed.
    pub no_features: usize,
    /// Points outside the feature code's local grid (objects larger than 6.4 m).
    pub points_outside: u64,
}

/// The profile's class index of a dataset label; `None` for labels not used (`dontcare`).
pub fn class_of(profile: Profile, label: &str) -> Option<usize> {
    let l = label.to_ascii_lowercase();
    let l = l.as_str();
    if l == "dontcare" {
        return None;
    }
    // A detector cluster on no labelled object: something other than a road user, but the
    // dev frames label no trees, poles or rocks, so it says nothing about off-road classes.
    if l == UNLABELLED {
        return match profile {
            Profile::Urban => Some(4),
            Profile::OffRoad => None,
        };
    }
    Some(match profile {
        Profile::Urban => match l {
            "car" | "regular_vehicle" => 0,
            "pedestrian" | "person_sitting" | "official_signaler" => 1,
            "cyclist" | "bicyclist" | "motorcyclist" => 2,
            "van" | "truck" | "tram" | "large_vehicle" | "bus" | "box_truck" | "school_bus"
            | "articulated_bus" | "vehicular_trailer" | "truck_cab" => 3,
            _ => 4,
        },
        Profile::OffRoad => match l {
            "rock" | "stone" => 0,
            "pole" | "trunk" => 1,
            "bush" | "shrub" | "vegetation" => 2,
            "water" => 3,
            _ => 4,
        },
    })
}

/// Label of a detector cluster that lies on no labelled object.
pub const UNLABELLED: &str = "unlabelled_cluster";

/// Half-angle of KITTI's camera view (rad): KITTI labels objects only inside it, so a
/// detector cluster outside it cannot be called "not a road user".
const KITTI_VIEW_HALF_ANGLE: f32 = 0.70;

/// The detector's own clusters on the labelled frames of `frames` as training samples, with
/// the label of the object they lie on: the kept obstacles of the default detector (all
/// around, ±20 m), at least [`MIN_POINTS`] points each. An obstacle takes the class of the
/// labelled box its centre lies in (grown by 0.3 m: fragments), else of the labelled object
/// it matches under the evaluation's gate (partial views whose box centre lies outside the
/// box), else [`UNLABELLED`] — except on KITTI outside the camera's view, where it is left
/// out. `group` names each frame's split group (the same as its cut-outs').
///
/// # Errors
/// A detector configuration the budget refuses.
pub fn detector_clusters(
    frames: &[crate::tools::dataset::LabelledFrame],
    group: impl Fn(&crate::tools::dataset::LabelledFrame) -> String,
    augmented: bool,
    out: &mut Vec<Sample>,
) -> Result<()> {
    use crate::perception::detect::{DetectConfig, Detector, DetectorStorage};
    use crate::tools::dataset::{Class, Labelled};
    let cfg = DetectConfig {
        roi: crate::config::Roi {
            x_min: -20.0,
            x_max: 20.0,
            y_min: -20.0,
            y_max: 20.0,
            ..Default::default()
        },
        ..DetectConfig::default()
    };
    let mut storage = DetectorStorage::new();
    let mut det = Detector::new(cfg, storage.buffers())
        .map_err(|e| anyhow::anyhow!("detector configuration: {e}"))?;
    let name = |c: Class| match c {
        Class::Car => "car",
        Class::Pedestrian => "pedestrian",
        Class::Cyclist => "cyclist",
        Class::OtherVehicle => "van",
        Class::Other => "other",
    };
    for f in frames {
        det.process(&f.points);
        let kept: Vec<_> = det
            .obstacles()
            .iter()
            .filter(|o| o.verdict.keep && o.features.points as usize >= MIN_POINTS)
            .collect();
        let matched = crate::tools::eval::match_objects(&f.labels, &kept);
        let mut by_match = vec![None; kept.len()];
        for (i, m) in matched.iter().enumerate() {
            if let Some(j) = m {
                by_match[*j] = Some(f.labels[i].class);
            }
        }
        for (o, m) in kept.iter().zip(by_match) {
            let c = Point::new(o.bbox.x, o.bbox.y, o.bbox.z, 0.0);
            let inside = f.labels.iter().find(|l| {
                Labelled {
                    size: [l.size[0] + 0.6, l.size[1] + 0.6, l.size[2] + 2.0],
                    ..**l
                }
                .contains(&c)
            });
            let label = match (inside.map(|l| l.class).or(m), f.source) {
                (Some(class), _) => name(class),
                (None, "kitti")
                    if !(o.bbox.x > 0.0
                        && libm::atan2f(o.bbox.y, o.bbox.x).abs() < KITTI_VIEW_HALF_ANGLE) =>
                {
                    continue
                }
                (None, _) => UNLABELLED,
            };
            out.push(Sample {
                features: o.features.to_array(),
                label: label.to_string(),
                group: group(f),
                source: f.source,
                from_detector: true,
                augmented,
            });
        }
    }
    Ok(())
}

/// The default data root: `../shared/data/lidar` beside the crate.
pub fn default_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/lidar")
}

fn push(
    out: &mut Vec<Sample>,
    stats: &mut LoadStats,
    pts: &[Point],
    label: &str,
    group: String,
    source: &'static str,
    augmented: bool,
) {
    if pts.len() < MIN_POINTS {
        stats.too_few_points += 1;
        return;
    }
    match from_points(pts, CELL_M, Z_CELL_M, None) {
        Some((_, f, drops)) => {
            stats.points_outside += drops.outside as u64;
            out.push(Sample {
                features: f.to_array(),
                label: label.to_ascii_lowercase(),
                group,
                source,
                from_detector: false,
                augmented,
            });
        }
        None => stats.no_features += 1,
    }
}

/// Load the LiDARNet objects CSV.
///
/// # Errors
/// Unreadable file or a malformed line (with its line number).
pub fn load_lidarnet(
    csv: &Path,
    out: &mut Vec<Sample>,
    stats: &mut LoadStats,
    thin: bool,
) -> Result<()> {
    let text =
        std::fs::read_to_string(csv).with_context(|| format!("reading {}", csv.display()))?;
    let mut objects: BTreeMap<u32, (String, Vec<Point>)> = BTreeMap::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 6 {
            bail!(
                "{}:{}: expected 6 fields, got {}",
                csv.display(),
                i + 1,
                f.len()
            );
        }
        let id: u32 = f[0]
            .parse()
            .with_context(|| format!("{}:{}: object id", csv.display(), i + 1))?;
        let num = |s: &str| -> Result<f32> {
            s.trim()
                .parse::<f32>()
                .with_context(|| format!("{}:{}: bad number `{s}`", csv.display(), i + 1))
        };
        let (x, y, z) = (num(f[3])?, num(f[4])?, num(f[5])?);
        let u = LIDARNET_UNIT_M;
        let e = objects
            .entry(id)
            .or_insert_with(|| (f[1].to_string(), Vec::new()));
        e.1.push(Point::new(x * u, z * u, y * u, 0.0));
    }
    for (id, (label, pts)) in objects {
        let pts = if thin {
            thin_rings(&pts, sensor_z("lidarnet"))
        } else {
            pts
        };
        push(
            out,
            stats,
            &pts,
            &label,
            format!("lidarnet/{id}"),
            "lidarnet",
            thin,
        );
    }
    Ok(())
}

/// Load one KITTI `training` directory (`velodyne` or `velodyne_reduced`, `label_2`, `calib`).
///
/// # Errors
/// Unreadable or malformed files.
pub fn load_kitti(
    dir: &Path,
    out: &mut Vec<Sample>,
    stats: &mut LoadStats,
    thin: bool,
) -> Result<()> {
    let velo_dir = if dir.join("velodyne").is_dir() {
        dir.join("velodyne")
    } else {
        dir.join("velodyne_reduced")
    };
    let frames = dataset::list_sorted(&dir.join("label_2"), "txt")?;
    for label_path in frames {
        let stem = label_path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or_default()
            .to_string();
        let calib = std::fs::read_to_string(dir.join("calib").join(format!("{stem}.txt")))
            .with_context(|| format!("reading calib of {stem}"))?;
        let calib =
            dataset::KittiCalib::parse(&calib).with_context(|| format!("calib of {stem}"))?;
        let pts = dataset::read_bin(&velo_dir.join(format!("{stem}.bin")), 1.0)?;
        let pts = if thin {
            thin_rings(&pts, sensor_z("kitti"))
        } else {
            pts
        };
        // Camera-rectified coordinates of every point.
        let cam: Vec<[f64; 3]> = pts
            .iter()
            .map(|p| calib.velo_to_rect([p.x as f64, p.y as f64, p.z as f64]))
            .collect();
        let labels = std::fs::read_to_string(&label_path)?;
        let objects =
            dataset::kitti_objects(&labels).with_context(|| label_path.display().to_string())?;
        for o in objects {
            let [h, w, l] = o.hwl;
            let [cx, cy, cz] = o.bottom;
            let ry = o.rotation_y;
            let (c, s) = (ry.cos(), ry.sin());
            let inside: Vec<Point> = cam
                .iter()
                .zip(&pts)
                .filter(|(q, _)| {
                    let (dx, dy, dz) = (q[0] - cx, q[1] - cy, q[2] - cz);
                    let lx = c * dx - s * dz;
                    let lz = s * dx + c * dz;
                    lx.abs() <= l / 2.0
                        && lz.abs() <= w / 2.0
                        && dy >= -h
                        && dy <= -(GROUND_MARGIN_M as f64)
                })
                .map(|(_, p)| *p)
                .collect();
            push(
                out,
                stats,
                &inside,
                o.kind,
                format!("kitti/{}/{stem}", dir.display()),
                "kitti",
                thin,
            );
        }
    }
    Ok(())
}

/// Load every Argoverse 2 sweep (`*.bin` + `*.txt`) of a directory; the group is the log id
/// (the file name before `_`).
///
/// # Errors
/// Unreadable or malformed files.
pub fn load_argoverse2(
    dir: &Path,
    out: &mut Vec<Sample>,
    stats: &mut LoadStats,
    thin: bool,
) -> Result<()> {
    let sweeps = dataset::list_sorted(dir, "txt")?;
    for txt in sweeps {
        let stem = txt
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or_default()
            .to_string();
        let log = stem.split('_').next().unwrap_or_default().to_string();
        let pts = dataset::read_bin(&txt.with_extension("bin"), 1.0 / 255.0)?;
        let pts = if thin {
            thin_rings(&pts, sensor_z("argoverse2"))
        } else {
            pts
        };
        let text = std::fs::read_to_string(&txt)?;
        let boxes = dataset::argoverse_boxes(&text).with_context(|| txt.display().to_string())?;
        for b in boxes {
            let ([cx, cy, cz], [l, w, h], yaw) = (b.center, b.size, b.yaw);
            let (c, s) = (yaw.cos(), yaw.sin());
            let inside: Vec<Point> = pts
                .iter()
                .filter(|p| {
                    let (dx, dy, dz) = (p.x - cx, p.y - cy, p.z - cz);
                    let lx = c * dx + s * dy;
                    let ly = -s * dx + c * dy;
                    lx.abs() <= l / 2.0
                        && ly.abs() <= w / 2.0
                        && dz <= h / 2.0
                        && dz >= -h / 2.0 + GROUND_MARGIN_M
                })
                .copied()
                .collect();
            push(
                out,
                stats,
                &inside,
                b.category,
                format!("argoverse2/{log}"),
                "argoverse2",
                thin,
            );
        }
    }
    Ok(())
}

/// Load every source found under `root` (missing sources are skipped, listed in the second
/// return value).
///
/// # Errors
/// A source that exists but cannot be read.
pub fn load_all(root: &Path) -> Result<(Vec<Sample>, LoadStats, Vec<String>)> {
    load_all_with(root, true)
}

/// The training objects of `profile`: [`load_all`], and for the off-road profile also the
/// simulator's clusters of rock, trunk, shrub and water ([`super::sim_data`]; the urban
/// network is trained on real data only).
///
/// # Errors
/// As [`load_all`]; a detector configuration the budget refuses.
pub fn load_for(root: &Path, profile: Profile) -> Result<(Vec<Sample>, LoadStats, Vec<String>)> {
    let (mut out, stats, missing) = load_all(root)?;
    if profile == Profile::OffRoad {
        super::sim_data::offroad_clusters(&mut out)?;
    }
    Ok((out, stats, missing))
}

/// [`load_all`], with the detector's clusters (`detector`) or the cut-outs only.
///
/// # Errors
/// A source that exists but cannot be read.
pub fn load_all_with(root: &Path, detector: bool) -> Result<(Vec<Sample>, LoadStats, Vec<String>)> {
    let mut out = Vec::new();
    let mut stats = LoadStats::default();
    let mut missing = Vec::new();
    // The thinned copies' skips are not counted (the same boxes, fewer points).
    let mut thin_stats = LoadStats::default();
    let csv = root.join("lidarnet_objects/lidarnet_objects.csv");
    if csv.is_file() {
        load_lidarnet(&csv, &mut out, &mut stats, false)?;
        load_lidarnet(&csv, &mut out, &mut thin_stats, true)?;
    } else {
        missing.push(csv.display().to_string());
    }
    for k in ["kitti_full/training", "kitti_reduced/training"] {
        let d = root.join(k);
        if d.join("label_2").is_dir() {
            load_kitti(&d, &mut out, &mut stats, false)?;
            load_kitti(&d, &mut out, &mut thin_stats, true)?;
        } else {
            missing.push(d.display().to_string());
        }
    }
    let av = root.join("argoverse2");
    if av.is_dir() {
        load_argoverse2(&av, &mut out, &mut stats, false)?;
        load_argoverse2(&av, &mut out, &mut thin_stats, true)?;
    } else {
        missing.push(av.display().to_string());
    }
    if !detector {
        return Ok((out, stats, missing));
    }
    // The detector's own clusters on the same labelled frames, in the same split groups, on
    // the frames as recorded and thinned to about half the beams.
    let thinned = |frames: &[crate::tools::dataset::LabelledFrame]| {
        frames
            .iter()
            .map(|f| crate::tools::dataset::LabelledFrame {
                points: thin_rings(&f.points, sensor_z(f.source)),
                ..f.clone()
            })
            .collect::<Vec<_>>()
    };
    for k in ["kitti_full/training", "kitti_reduced/training"] {
        let d = root.join(k);
        if d.join("label_2").is_dir() {
            let frames = crate::tools::dataset::load_kitti(&d)?;
            let group = |f: &crate::tools::dataset::LabelledFrame| {
                format!("kitti/{}/{}", d.display(), f.name)
            };
            detector_clusters(&frames, group, false, &mut out)?;
            detector_clusters(&thinned(&frames), group, true, &mut out)?;
        }
    }
    if av.is_dir() {
        let frames = crate::tools::dataset::load_argoverse(&av)?;
        let group = |f: &crate::tools::dataset::LabelledFrame| {
            let log = f.name.split('_').next().unwrap_or_default();
            format!("argoverse2/{log}")
        };
        detector_clusters(&frames, group, false, &mut out)?;
        detector_clusters(&thinned(&frames), group, true, &mut out)?;
    }
    Ok((out, stats, missing))
}

/// Deterministic group split: the groups are shuffled with `seed` and every fourth group
/// (25 %) of each dataset is held out. Returns (train indices, held-out indices).
pub fn split(samples: &[Sample], seed: u64) -> (Vec<usize>, Vec<usize>) {
    let mut groups: BTreeMap<(&str, &str), Vec<usize>> = BTreeMap::new();
    for (i, s) in samples.iter().enumerate() {
        groups
            .entry((s.source, s.group.as_str()))
            .or_default()
            .push(i);
    }
    let mut by_source: BTreeMap<&str, Vec<Vec<usize>>> = BTreeMap::new();
    for ((src, _), idx) in groups {
        by_source.entry(src).or_default().push(idx);
    }
    let mut rng = crate::tools::train::network::Rng::new(seed ^ 0x5917_u64);
    let (mut train, mut test) = (Vec::new(), Vec::new());
    for (_, mut gs) in by_source {
        rng.shuffle(&mut gs);
        let n_test = (gs.len() + 2) / 4;
        for (k, g) in gs.into_iter().enumerate() {
            if k < n_test {
                test.extend(g);
            } else {
                train.extend(g);
            }
        }
    }
    train.sort_unstable();
    test.sort_unstable();
    (train, test)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thinning_keeps_every_other_elevation_band() {
        // Rings at 0.2°, 0.6°, 1.0°, ... seen from the origin at 10 m: bands 0, 1, 2, ...
        let pts: Vec<Point> = (0..10)
            .map(|k| {
                let el = (0.2 + 0.4 * k as f32).to_radians();
                Point::new(10.0, 0.0, 10.0 * el.tan(), 0.0)
            })
            .collect();
        let kept = thin_rings(&pts, 0.0);
        assert_eq!(kept.len(), 5);
        assert!(kept.iter().zip(pts.iter().step_by(2)).all(|(a, b)| a == b));
        // Below the horizon too, and from a raised sensor the same points shift band.
        let below: Vec<Point> = pts
            .iter()
            .map(|p| Point::new(p.x, p.y, -p.z, 0.0))
            .collect();
        assert_eq!(thin_rings(&below, 0.0).len(), 5);
        let raised = thin_rings(&pts, sensor_z("argoverse2"));
        assert!(!raised.is_empty() && raised.len() < pts.len());
    }
}
