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

use anyhow::{Context, Result};

use crate::nn::Profile;
use crate::perception::features::{from_points, FEATURE_LEN};
use crate::point::Point;
use crate::tools::dataset;

/// Boxes with fewer points than this are skipped.
pub const MIN_POINTS: usize = 20;
/// Points this close above a box's bottom face count as ground and are left out (m).
pub const GROUND_MARGIN_M: f32 = 0.15;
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

/// Vertical resolutions (degrees between beams) of the sensors the resampled views mimic:
/// a 128- or 64-beam sensor's dense centre (0.33°, 0.4°), a 40-beam one's outer beams and a
/// VLP-32C's (1.0°), an HDL-32E (1.33°) and a 16-beam VLP-16 (2.0°).
pub const VIEW_ELEVATION_STEPS_DEG: [f32; 5] = [0.33, 0.4, 1.0, 1.33, 2.0];
/// Farthest a resampled view moves an object (m from the sensor, horizontally).
pub const VIEW_MAX_RANGE_M: f32 = 40.0;
/// Largest error of the ground under a resampled view (m): the detector measures heights
/// from the segmented ground, an estimate off by about a cell's height.
pub const VIEW_GROUND_ERROR_M: f32 = 0.1;
/// Resampled views of every ground-truth cut-out of KITTI and Argoverse 2 (LiDARNet, ten
/// times as many objects: one).
pub const VIEWS_PER_CUT_OUT: usize = 3;
/// Range a resampled view may move any object to (m), however near it was recorded (the
/// default of `train --view-reach`): the range factor spans 1 to max(2, this / range). The sensors
/// never seen meet cars and pedestrians anywhere in the ROI (all around ±20 m: up to 28 m
/// away), while LiDARNet's objects were recorded at 3–12 m, so views of at most twice their
/// range never show the network a far LiDARNet car or pedestrian (`train --view-reach 0`:
/// ×1–2 only, as before). With the input noise (`network::INPUT_NOISE`) it gains Argoverse 2
/// left out, whose cars lie at 23 m, on every seed; without it, it costs (README).
pub const VIEW_REACH_M: f32 = 30.0;

/// How many resampled views each cut-out gets and how far they may move it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Views {
    /// Views per KITTI and Argoverse 2 cut-out (LiDARNet: at most one).
    pub per_cut_out: usize,
    /// [`View::reach_m`] of every view.
    pub reach_m: f32,
    /// Views per detector cluster of KITTI and Argoverse 2 ([`detector_clusters`]: its
    /// points, those inside its box above the ground margin, resampled as the cut-outs'
    /// are); 0: none.
    pub per_cluster: usize,
}

/// Resampled views of every detector cluster of KITTI and Argoverse 2 for the urban profile
/// ([`Views::for_profile`]; `train --cluster-views`). Leaving Argoverse 2 out, the network
/// is trained on 7 KITTI car clusters (14 with the thinned frames): the partial views,
/// merges and fragments the detector hands over, as a sparser, farther or differently
/// mounted sensor would see them, were otherwise shown only by the cut-outs' views and the
/// simulator's four-line clusters (`train --lodo --lodo-errors`, README session 11). The
/// off-road profile keeps none (not measured there).
pub const VIEWS_PER_CLUSTER: usize = 3;

impl Views {
    /// The default: [`VIEWS_PER_CUT_OUT`] views reaching [`VIEW_REACH_M`].
    pub const DEFAULT: Views = Views {
        per_cut_out: VIEWS_PER_CUT_OUT,
        reach_m: VIEW_REACH_M,
        per_cluster: 0,
    };
    /// No views.
    pub const NONE: Views = Views {
        per_cut_out: 0,
        reach_m: 0.0,
        per_cluster: 0,
    };
    /// The default of `profile`: [`Views::DEFAULT`], with [`VIEWS_PER_CLUSTER`] views per
    /// detector cluster for the urban profile.
    pub fn for_profile(profile: Profile) -> Views {
        match profile {
            Profile::Urban => Views {
                per_cluster: VIEWS_PER_CLUSTER,
                ..Views::DEFAULT
            },
            Profile::OffRoad => Views::DEFAULT,
        }
    }

    /// The same with at most `n` views per cut-out.
    pub fn at_most(self, n: usize) -> Views {
        Views {
            per_cut_out: self.per_cut_out.min(n),
            ..self
        }
    }
}

/// How one resampled view is drawn ([`resample_view`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// The object's horizontal distance is multiplied by this (≥ 1: farther), scaled so
    /// that its range 1–2 spans the factors 1 to max(2, `reach_m` / distance).
    pub range_factor: f32,
    /// Distance (m) the largest range factor reaches at least (0: the factor as drawn, ×1–2).
    pub reach_m: f32,
    /// Height of the simulated sensor above the data set's sensor (m; mounts of 1.5–2.5 m
    /// against KITTI's 1.73 m).
    pub mount_dz: f32,
    /// Degrees between the simulated sensor's beams.
    pub elevation_step_deg: f32,
    /// Degrees between its firings along a beam.
    pub azimuth_step_deg: f32,
    /// Phases of the beam and firing grids, in steps (0–1).
    pub phase: [f32; 2],
    /// Share of the object's azimuth span hidden from one side (0: none): an occluder in
    /// front of part of it.
    pub occluded: f32,
    /// Which side the occluder hides (true: the lower azimuths).
    pub occlude_low: bool,
    /// How the view's height is measured: `None` from its lowest return (the detector where
    /// the ground segmentation knows no ground under the object), else from the ground
    /// offset by this error (m; the segmented ground is itself an estimate).
    pub ground_error: Option<f32>,
}

impl View {
    /// A random view: range × 1–2 (at most [`VIEW_MAX_RANGE_M`]), mount −0.25…+0.75 m, one of
    /// [`VIEW_ELEVATION_STEPS_DEG`], 0.1–0.4° between firings, in one view of three 20–50 %
    /// of the object hidden from one side, and in one of three its height measured from its
    /// lowest return, in the others from the ground ±[`VIEW_GROUND_ERROR_M`].
    pub fn random(rng: &mut crate::tools::train::network::Rng) -> View {
        let k = VIEW_ELEVATION_STEPS_DEG.len() as u64;
        let range_factor = 1.0 + rng.unit();
        let mount_dz = -0.25 + rng.unit();
        let elevation_step_deg = VIEW_ELEVATION_STEPS_DEG[(rng.next_u64() % k) as usize];
        let azimuth_step_deg = 0.1 + 0.3 * rng.unit();
        let phase = [rng.unit(), rng.unit()];
        let occluded = if rng.unit() < 1.0 / 3.0 {
            0.2 + 0.3 * rng.unit()
        } else {
            0.0
        };
        let occlude_low = rng.unit() < 0.5;
        let ground_error = if rng.unit() < 1.0 / 3.0 {
            None
        } else {
            Some(VIEW_GROUND_ERROR_M * (2.0 * rng.unit() - 1.0))
        };
        View {
            range_factor,
            reach_m: 0.0,
            mount_dz,
            elevation_step_deg,
            azimuth_step_deg,
            phase,
            occluded,
            occlude_low,
            ground_error,
        }
    }
}

/// The points of one object as another sensor would see it: moved away from the sensor
/// along its bearing (×`range_factor`, the distance capped at [`VIEW_MAX_RANGE_M`]), seen
/// from a sensor `mount_dz` higher, on that sensor's grid of beams and firings (one return
/// per cell of elevation × azimuth, the nearest to the sensor), part of it hidden by an
/// occluder when the view says so. The object keeps its shape; what changes is which of its
/// surface points a coarser or farther view samples, as a 16- to 128-beam sensor at 1.5–2.5 m
/// would. Needs the object denser than the simulated grid (true for KITTI's 64 beams and
/// Argoverse 2's two 32-beam sensors when the view is farther or coarser).
pub fn resample_view(points: &[Point], sensor_z: f32, view: &View) -> Vec<Point> {
    let n = points.len().max(1) as f32;
    let (cx, cy) = points
        .iter()
        .fold((0.0f32, 0.0f32), |(a, b), p| (a + p.x / n, b + p.y / n));
    let r = (cx * cx + cy * cy).sqrt();
    if !(r > 0.5 && r.is_finite()) {
        return Vec::new();
    }
    // The factor's span 1–2 stretched to 1 – max(2, reach / r): a near object may be moved
    // out to the reach.
    let top = (view.reach_m / r).max(2.0);
    let k =
        (1.0 + (view.range_factor - 1.0) * (top - 1.0)).clamp(1.0, (VIEW_MAX_RANGE_M / r).max(1.0));
    let (dx, dy) = ((k - 1.0) * cx, (k - 1.0) * cy);
    let sz = sensor_z + view.mount_dz;
    let moved: Vec<Point> = points
        .iter()
        .filter(|p| p.is_finite())
        .map(|p| Point::new(p.x + dx, p.y + dy, p.z, p.reflectance))
        .collect();
    let az = |p: &Point| p.y.atan2(p.x).to_degrees();
    // The occluder: the share `occluded` of the azimuth span, from one side.
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for p in &moved {
        let a = az(p);
        lo = lo.min(a);
        hi = hi.max(a);
    }
    let cut = lo + (hi - lo) * view.occluded.clamp(0.0, 0.9);
    let cut_hi = hi - (hi - lo) * view.occluded.clamp(0.0, 0.9);
    let mut cells: BTreeMap<(i64, i64), (f32, Point)> = BTreeMap::new();
    for p in &moved {
        let a = az(p);
        if view.occluded > 0.0
            && (if view.occlude_low {
                a < cut
            } else {
                a > cut_hi
            })
        {
            continue;
        }
        let d = (p.x * p.x + p.y * p.y).sqrt();
        let el = (p.z - sz).atan2(d).to_degrees();
        let i = (el / view.elevation_step_deg.max(0.01) + view.phase[0]).floor();
        let j = (a / view.azimuth_step_deg.max(0.01) + view.phase[1]).floor();
        if !(i.is_finite() && j.is_finite()) {
            continue;
        }
        let e = cells.entry((i as i64, j as i64)).or_insert((d, *p));
        if d < e.0 {
            *e = (d, *p);
        }
    }
    cells.into_values().map(|(_, p)| p).collect()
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
            // A ridden bicycle or motorcycle, or its rider, is a cyclist; one standing
            // parked (`PARKED_TWO_WHEELER`, Argoverse 2's bicycles and motorcycles with no
            // rider on them) is an obstacle of another shape: *other*.
            "cyclist" | "bicyclist" | "motorcyclist" | "bicycle" | "motorcycle"
            | "wheeled_rider" => 2,
            PARKED_TWO_WHEELER => 4,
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

/// Label of an Argoverse 2 `BICYCLE` or `MOTORCYCLE` box with no rider on it
/// ([`parked_two_wheelers`]): class *other* in the urban profile (a parked bicycle is
/// 1.5 × 0.4 × 1.0 m, a ridden one with its rider 1.6–1.9 m tall; one class for both taught
/// the network neither shape).
pub const PARKED_TWO_WHEELER: &str = "parked_two_wheeler";

/// Horizontal margin (m) around a two-wheeler's box within which a rider's box centre makes
/// it ridden ([`parked_two_wheelers`]).
pub const RIDER_MARGIN_M: f32 = 0.5;

/// For each Argoverse 2 box, whether it is a two-wheeler standing parked: a `BICYCLE` or
/// `MOTORCYCLE` whose box, grown by [`RIDER_MARGIN_M`], holds the centre of no rider's box
/// (`BICYCLIST`, `MOTORCYCLIST`, `WHEELED_RIDER`: Argoverse 2 boxes the rider and the
/// vehicle apart, and labels a bicycle whether or not anyone rides it).
pub fn parked_two_wheelers(boxes: &[dataset::Av2Box<'_>]) -> Vec<bool> {
    let rider = |b: &&dataset::Av2Box<'_>| {
        matches!(b.category, "BICYCLIST" | "MOTORCYCLIST" | "WHEELED_RIDER")
    };
    boxes
        .iter()
        .map(|b| {
            matches!(b.category, "BICYCLE" | "MOTORCYCLE")
                && !boxes.iter().filter(rider).any(|r| {
                    dataset::Labelled {
                        class: dataset::Class::Cyclist,
                        center: b.center,
                        size: [
                            b.size[0] + 2.0 * RIDER_MARGIN_M,
                            b.size[1] + 2.0 * RIDER_MARGIN_M,
                            b.size[2] + 4.0,
                        ],
                        yaw: b.yaw,
                    }
                    .contains(&Point::new(
                        r.center[0],
                        r.center[1],
                        r.center[2],
                        0.0,
                    ))
                })
        })
        .collect()
}

/// Half-angle of KITTI's camera view (rad): KITTI labels objects only inside it, so a
/// detector cluster outside it cannot be called "not a road user".
const KITTI_VIEW_HALF_ANGLE: f32 = 0.70;

/// The detector's own clusters on the labelled frames of `frames` as training samples, with
/// the label of the object they lie on: the kept obstacles of the default detector (all
/// around, ±20 m), at least [`MIN_POINTS`] points each. An obstacle takes the class of the
/// labelled box its centre lies in (grown by 0.3 m: fragments), else of the labelled object
/// it matches under the evaluation's gate (partial views whose box centre lies outside the
/// box), else [`UNLABELLED`] — except on KITTI outside the camera's view, where it is left
/// out. `group` names each frame's split group (the same as its cut-outs'); `parked[k][i]`
/// marks label `i` of frame `k` a parked two-wheeler ([`PARKED_TWO_WHEELER`]; missing
/// entries: not parked).
///
/// # Errors
/// A detector configuration the budget refuses.
pub fn detector_clusters(
    frames: &[crate::tools::dataset::LabelledFrame],
    group: impl Fn(&crate::tools::dataset::LabelledFrame) -> String,
    parked: &[Vec<bool>],
    augmented: bool,
    views: Views,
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
        // The raw face values: the training applies `TrainConfig::face_min_length_m`.
        face_min_length_m: 0.0,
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
    for (fi, f) in frames.iter().enumerate() {
        let is_parked = |i: usize| {
            parked
                .get(fi)
                .and_then(|p| p.get(i))
                .copied()
                .unwrap_or(false)
        };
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
                by_match[*j] = Some(i);
            }
        }
        for (o, m) in kept.iter().zip(by_match) {
            let c = Point::new(o.bbox.x, o.bbox.y, o.bbox.z, 0.0);
            let inside = f.labels.iter().position(|l| {
                Labelled {
                    size: [l.size[0] + 0.6, l.size[1] + 0.6, l.size[2] + 2.0],
                    ..*l
                }
                .contains(&c)
            });
            let label = match (inside.or(m), f.source) {
                (Some(i), _) if is_parked(i) => PARKED_TWO_WHEELER,
                (Some(i), _) => name(f.labels[i].class),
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
            if views.per_cluster > 0 && !augmented {
                // The cluster's points: inside its box, above its ground plus the margin
                // the cut-outs leave.
                let b = &o.bbox;
                let ground = b.z - b.height / 2.0;
                let (c, s) = (b.yaw.cos(), b.yaw.sin());
                let pts: Vec<Point> = f
                    .points
                    .iter()
                    .filter(|p| {
                        let (dx, dy) = (p.x - b.x, p.y - b.y);
                        let u = c * dx + s * dy;
                        let v = -s * dx + c * dy;
                        u.abs() <= b.length / 2.0 + CLUSTER_VIEW_MARGIN_M
                            && v.abs() <= b.width / 2.0 + CLUSTER_VIEW_MARGIN_M
                            && p.z >= ground + GROUND_MARGIN_M
                            && p.z <= ground + b.height + CLUSTER_VIEW_MARGIN_M
                    })
                    .copied()
                    .collect();
                if pts.len() >= MIN_POINTS {
                    let g = group(f);
                    let start = out.len();
                    let seed = view_seed(&format!("{g}/cluster/{}", f.name), out.len());
                    push_views(
                        out,
                        &pts,
                        Some(ground),
                        label,
                        &g,
                        f.source,
                        Views {
                            per_cut_out: views.per_cluster,
                            ..views
                        },
                        seed,
                    );
                    out[start..].iter_mut().for_each(|s| s.from_detector = true);
                }
            }
        }
    }
    Ok(())
}

/// Margin (m) about a detector cluster's box within which its points are gathered for its
/// resampled views (the box was fitted over them; half a cell keeps the outline's returns).
pub const CLUSTER_VIEW_MARGIN_M: f32 = 0.05;

/// The default data root: `../shared/data/lidar` beside the crate.
pub fn default_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/lidar")
}

/// One cut-out's sample; `ground_z` is the ground under it (the labelled box's bottom face),
/// so its height is measured from the ground as the detector measures its clusters' (from
/// the segmented ground), not from its lowest return — which a sparse or far view lifts
/// well above the ground (`None`: the lowest point, as the detector does where it knows no
/// ground).
#[allow(clippy::too_many_arguments)]
fn push(
    out: &mut Vec<Sample>,
    stats: &mut LoadStats,
    pts: &[Point],
    ground_z: Option<f32>,
    label: &str,
    group: String,
    source: &'static str,
    augmented: bool,
) {
    if pts.len() < MIN_POINTS {
        stats.too_few_points += 1;
        return;
    }
    match from_points(pts, CELL_M, Z_CELL_M, ground_z) {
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

/// [`VIEWS_PER_CUT_OUT`] (or `views`) resampled views of one cut-out ([`resample_view`]),
/// augmented (trained on, never scored); the draws follow `seed`. Views left with fewer
/// than [`MIN_POINTS`] points are not kept (not counted: the object is counted once).
#[allow(clippy::too_many_arguments)]
fn push_views(
    out: &mut Vec<Sample>,
    pts: &[Point],
    ground_z: Option<f32>,
    label: &str,
    group: &str,
    source: &'static str,
    views: Views,
    seed: u64,
) {
    let mut rng = crate::tools::train::network::Rng::new(seed);
    let mut ignored = LoadStats::default();
    for _ in 0..views.per_cut_out {
        let v = View {
            reach_m: views.reach_m,
            ..View::random(&mut rng)
        };
        let p = resample_view(pts, sensor_z(source), &v);
        let ground = match (ground_z, v.ground_error) {
            (Some(g), Some(e)) => Some(g + e),
            _ => None,
        };
        push(
            out,
            &mut ignored,
            &p,
            ground,
            label,
            group.to_string(),
            source,
            true,
        );
    }
}

/// A seed per object for [`push_views`] (FNV-1a of the group and the object's index).
fn view_seed(group: &str, k: usize) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for b in group.bytes().chain(k.to_le_bytes()) {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    h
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
    views: Views,
) -> Result<()> {
    let objects = dataset::lidarnet_objects(csv)?;
    for (id, (label, pts)) in objects {
        let pts = if thin {
            thin_rings(&pts, sensor_z("lidarnet"))
        } else {
            pts
        };
        let group = format!("lidarnet/{id}");
        // LiDARNet's objects come cut out without their ground: the lowest point stands
        // for it.
        push(
            out,
            stats,
            &pts,
            None,
            &label,
            group.clone(),
            "lidarnet",
            thin,
        );
        if !thin && pts.len() >= MIN_POINTS {
            push_views(
                out,
                &pts,
                None,
                &label,
                &group,
                "lidarnet",
                views.at_most(1),
                view_seed(&group, 0),
            );
        }
    }
    Ok(())
}

/// The split group of a KITTI frame: `kitti/<set>/<split>/<stem>` from the folder's last two
/// names (`kitti_full/training`), never its absolute path, so the groups, the split and the
/// views' seeds (FNV-1a of the group) are the same in every checkout.
fn kitti_group(dir: &Path, stem: &str) -> String {
    let name = |p: Option<&Path>| {
        p.and_then(Path::file_name)
            .map_or(String::new(), |n| n.to_string_lossy().into_owned())
    };
    format!("kitti/{}/{}/{stem}", name(dir.parent()), name(Some(dir)))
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
    views: Views,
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
        let to_velo = calib.rect_to_velo();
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
        for (k, o) in objects.into_iter().enumerate() {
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
            let group = kitti_group(dir, &stem);
            // The ground under the box: its bottom face's centre in the LiDAR frame.
            let ground = Some(dataset::apply(&to_velo.0, &to_velo.1, o.bottom)[2] as f32);
            push(
                out,
                stats,
                &inside,
                ground,
                o.kind,
                group.clone(),
                "kitti",
                thin,
            );
            if !thin && inside.len() >= MIN_POINTS {
                let seed = view_seed(&group, k);
                push_views(out, &inside, ground, o.kind, &group, "kitti", views, seed);
            }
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
    views: Views,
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
        let parked = parked_two_wheelers(&boxes);
        for (k, b) in boxes.into_iter().enumerate() {
            let label = if parked[k] {
                PARKED_TWO_WHEELER
            } else {
                b.category
            };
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
            let group = format!("argoverse2/{log}");
            // The ground under the box: its bottom face.
            let ground = Some(cz - h / 2.0);
            push(
                out,
                stats,
                &inside,
                ground,
                label,
                group.clone(),
                "argoverse2",
                thin,
            );
            if !thin && inside.len() >= MIN_POINTS {
                let seed = view_seed(&format!("{group}/{stem}"), k);
                push_views(
                    out,
                    &inside,
                    ground,
                    label,
                    &group,
                    "argoverse2",
                    views,
                    seed,
                );
            }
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
    load_all_with(root, true, Views::DEFAULT)
}

/// The training objects of `profile`: [`load_all`], and the simulator's clusters: for the
/// off-road profile of rock, trunk, shrub and water ([`super::sim_data::offroad_clusters`]),
/// for the urban profile of cars, pedestrians, cyclists and *other* on random streets as the
/// four-line MRS1104 sees them ([`super::sim_data::urban_clusters`],
/// [`super::sim_data::URBAN_WORLDS`] streets).
///
/// # Errors
/// As [`load_all`]; a detector configuration the budget refuses.
pub fn load_for(root: &Path, profile: Profile) -> Result<(Vec<Sample>, LoadStats, Vec<String>)> {
    load_for_with(
        root,
        profile,
        Views::for_profile(profile),
        super::sim_data::URBAN_WORLDS,
        false,
    )
}

/// [`load_for`] with `views` resampled views per cut-out ([`push_views`]; 0: none) and
/// `urban_sim_worlds` simulated streets for the urban profile (0: real data only), with
/// street furniture when `furniture` is set ([`super::sim_data::random_street`]).
///
/// # Errors
/// As [`load_for`].
pub fn load_for_with(
    root: &Path,
    profile: Profile,
    views: Views,
    urban_sim_worlds: u64,
    furniture: bool,
) -> Result<(Vec<Sample>, LoadStats, Vec<String>)> {
    let (mut out, stats, missing) = load_all_with(root, true, views)?;
    match profile {
        Profile::OffRoad => super::sim_data::offroad_clusters(&mut out)?,
        Profile::Urban => {
            super::sim_data::urban_clusters(urban_sim_worlds, furniture, &mut out)?;
        }
    }
    Ok((out, stats, missing))
}

/// [`load_all`], with the detector's clusters (`detector`) or the cut-outs only, and `views`
/// resampled views of each cut-out.
///
/// # Errors
/// A source that exists but cannot be read.
pub fn load_all_with(
    root: &Path,
    detector: bool,
    views: Views,
) -> Result<(Vec<Sample>, LoadStats, Vec<String>)> {
    let mut out = Vec::new();
    let mut stats = LoadStats::default();
    let mut missing = Vec::new();
    // The thinned copies' skips are not counted (the same boxes, fewer points).
    let mut thin_stats = LoadStats::default();
    let csv = root.join("lidarnet_objects/lidarnet_objects.csv");
    if csv.is_file() {
        load_lidarnet(&csv, &mut out, &mut stats, false, views)?;
        load_lidarnet(&csv, &mut out, &mut thin_stats, true, Views::NONE)?;
    } else {
        missing.push(csv.display().to_string());
    }
    for k in ["kitti_full/training", "kitti_reduced/training"] {
        let d = root.join(k);
        if d.join("label_2").is_dir() {
            load_kitti(&d, &mut out, &mut stats, false, views)?;
            load_kitti(&d, &mut out, &mut thin_stats, true, Views::NONE)?;
        } else {
            missing.push(d.display().to_string());
        }
    }
    let av = root.join("argoverse2");
    if av.is_dir() {
        load_argoverse2(&av, &mut out, &mut stats, false, views)?;
        load_argoverse2(&av, &mut out, &mut thin_stats, true, Views::NONE)?;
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
            let group = |f: &crate::tools::dataset::LabelledFrame| kitti_group(&d, &f.name);
            detector_clusters(&frames, group, &[], false, views, &mut out)?;
            detector_clusters(&thinned(&frames), group, &[], true, Views::NONE, &mut out)?;
        }
    }
    if av.is_dir() {
        let frames = crate::tools::dataset::load_argoverse(&av)?;
        let group = |f: &crate::tools::dataset::LabelledFrame| {
            let log = f.name.split('_').next().unwrap_or_default();
            format!("argoverse2/{log}")
        };
        // The same boxes, in the same order, as `dataset::argoverse_labels` reads them.
        let parked = frames
            .iter()
            .map(|f| {
                let txt = av.join(format!("{}.txt", f.name));
                let text =
                    std::fs::read_to_string(&txt).with_context(|| txt.display().to_string())?;
                Ok(parked_two_wheelers(&dataset::argoverse_boxes(&text)?))
            })
            .collect::<Result<Vec<_>>>()?;
        detector_clusters(&frames, group, &parked, false, views, &mut out)?;
        detector_clusters(
            &thinned(&frames),
            group,
            &parked,
            true,
            Views::NONE,
            &mut out,
        )?;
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
    fn resampled_view_moves_the_object_and_samples_it_on_the_coarser_grid() {
        // A dense 2 m × 1.5 m wall facing the sensor at 10 m: a point every 0.01 m.
        let mut pts = Vec::new();
        for i in 0..200 {
            for k in 0..150 {
                pts.push(Point::new(
                    10.0,
                    -1.0 + 0.01 * i as f32,
                    -1.5 + 0.01 * k as f32,
                    0.0,
                ));
            }
        }
        let view = View {
            range_factor: 2.0,
            reach_m: 0.0,
            mount_dz: 0.0,
            elevation_step_deg: 1.0,
            azimuth_step_deg: 0.5,
            phase: [0.0, 0.0],
            occluded: 0.0,
            occlude_low: true,
            ground_error: None,
        };
        let v = resample_view(&pts, 0.0, &view);
        // At 20 m the wall spans 2 / 20 rad = 5.7° of azimuth and 4.3° of elevation: about
        // 11.5 × 4.3 cells of 0.5° × 1°, each one return.
        assert!((40..=72).contains(&v.len()), "{} points", v.len());
        assert!(v.iter().all(|p| (p.x - 20.0).abs() < 0.05), "moved to 20 m");
        let (w0, w1) = v
            .iter()
            .fold((f32::MAX, f32::MIN), |(a, b), p| (a.min(p.y), b.max(p.y)));
        assert!(
            w1 - w0 > 1.6 && w1 - w0 <= 2.0,
            "keeps its width: {w0}..{w1}"
        );
        // Not farther than the cap.
        let far = resample_view(
            &pts,
            0.0,
            &View {
                range_factor: 10.0,
                ..view
            },
        );
        assert!(far.iter().all(|p| p.x <= VIEW_MAX_RANGE_M + 1e-3));
        // With a reach of 30 m the largest factor moves the wall at 10 m to 30 m (×3, not
        // ×2), half of it to 20 m; an object beyond half the reach keeps ×1–2.
        for (factor, to) in [(2.0, 30.0), (1.5, 20.0)] {
            let reached = resample_view(
                &pts,
                0.0,
                &View {
                    range_factor: factor,
                    reach_m: 30.0,
                    ..view
                },
            );
            assert!(!reached.is_empty());
            assert!(
                reached.iter().all(|p| (p.x - to).abs() < 0.05),
                "moved to {to} m"
            );
        }
        let far_away: Vec<Point> = pts
            .iter()
            .map(|p| Point::new(p.x + 10.0, p.y, p.z, 0.0))
            .collect();
        let kept = resample_view(
            &far_away,
            0.0,
            &View {
                reach_m: 30.0,
                ..view
            },
        );
        assert!(kept.iter().all(|p| (p.x - 40.0).abs() < 0.05), "20 m × 2");
        // An occluder hiding 40 % of the span from the low azimuths (right side, y < 0).
        let hidden = resample_view(
            &pts,
            0.0,
            &View {
                occluded: 0.4,
                ..view
            },
        );
        assert!(hidden.len() < v.len() * 7 / 10 && hidden.len() > v.len() / 2);
        assert!(hidden.iter().all(|p| p.y > -1.0 + 0.4 * 2.0 - 0.05));
        // Random views: deterministic for a seed, the range factor within 1–2.
        let mut a = crate::tools::train::network::Rng::new(9);
        let mut b = crate::tools::train::network::Rng::new(9);
        for _ in 0..20 {
            let (va, vb) = (View::random(&mut a), View::random(&mut b));
            assert_eq!(va, vb);
            assert!((1.0..2.0).contains(&va.range_factor));
            assert!(VIEW_ELEVATION_STEPS_DEG.contains(&va.elevation_step_deg));
        }
    }

    #[test]
    fn cut_out_heights_are_measured_from_the_ground_when_it_is_known() {
        // A 1.6 m person-sized column on the ground at z = -1.7 whose lowest returns are at
        // 0.5 m (the lower beams miss the legs): from the ground it is 1.6 m tall, as the
        // detector measures it; from its lowest return 1.1 m.
        let pts: Vec<Point> = (0..60)
            .map(|k| {
                let z = -1.7 + 0.5 + 1.1 * k as f32 / 59.0;
                Point::new(15.0 + 0.01 * (k % 5) as f32, 0.02 * (k % 7) as f32, z, 0.0)
            })
            .collect();
        let (mut out, mut stats) = (Vec::new(), LoadStats::default());
        push(
            &mut out,
            &mut stats,
            &pts,
            Some(-1.7),
            "pedestrian",
            "g".into(),
            "kitti",
            false,
        );
        push(
            &mut out,
            &mut stats,
            &pts,
            None,
            "pedestrian",
            "g".into(),
            "kitti",
            false,
        );
        let h =
            |s: &Sample| crate::perception::features::FeatureVector::from_array(&s.features).height;
        assert_eq!(out.len(), 2);
        assert!((h(&out[0]) - 1.6).abs() < 0.02, "{}", h(&out[0]));
        assert!((h(&out[1]) - 1.1).abs() < 0.02, "{}", h(&out[1]));
        // Resampled views keep the ground (±VIEW_GROUND_ERROR_M) or, in about one of three,
        // measure from their lowest return.
        let mut rng = crate::tools::train::network::Rng::new(3);
        let views: Vec<View> = (0..300).map(|_| View::random(&mut rng)).collect();
        let lowest = views.iter().filter(|v| v.ground_error.is_none()).count();
        assert!((70..130).contains(&lowest), "{lowest} of 300");
        assert!(views
            .iter()
            .filter_map(|v| v.ground_error)
            .all(|e| e.abs() <= VIEW_GROUND_ERROR_M));
    }

    #[test]
    fn two_wheelers_without_a_rider_are_parked() {
        let text = "BICYCLE 10 2 -1.2 1.7 0.5 1.1 0.0 40\n\
                    BICYCLE 20 -3 -1.2 1.7 0.5 1.1 1.57 40\n\
                    BICYCLIST 20.1 -3.2 -0.8 1.8 0.7 1.8 1.57 80\n\
                    MOTORCYCLE 30 5 -1.1 2.1 0.8 1.2 0.0 60\n\
                    PEDESTRIAN 10.2 2.9 -0.9 0.6 0.6 1.7 0.0 50\n";
        let boxes = dataset::argoverse_boxes(text).unwrap();
        // The first bicycle has a pedestrian beside it (not a rider), the second a rider on
        // it, the motorcycle no one.
        assert_eq!(
            parked_two_wheelers(&boxes),
            [true, false, false, true, false]
        );
        assert_eq!(class_of(Profile::Urban, PARKED_TWO_WHEELER), Some(4));
        assert_eq!(class_of(Profile::Urban, "bicycle"), Some(2));
        assert_eq!(class_of(Profile::Urban, "BICYCLIST"), Some(2));
        assert_eq!(class_of(Profile::OffRoad, PARKED_TWO_WHEELER), Some(4));
    }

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
