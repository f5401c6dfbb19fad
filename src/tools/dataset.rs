//! Readers of the labelled LiDAR data sets used for evaluation and training data: the KITTI
//! 3-D object layout (`velodyne/*.bin`, `label_2/*.txt`, `calib/*.txt`) and the Argoverse 2
//! layout of `../shared/data/lidar/argoverse2` (`*.bin` + one `*.txt` of boxes per sweep).
//!
//! Every box comes out in the LiDAR / ego frame (x forward, y left, z up), centred, with the
//! yaw of its length about z. KITTI's `label_2` box is the bottom-face centre in the rectified
//! camera frame; it goes to the LiDAR frame through the inverse of `R0_rect · Tr_velo_to_cam`,
//! its centre is lifted by half the height, and `yaw = −rotation_y − π/2`.

use crate::point::{Point, XYZR_RECORD_LEN};
use anyhow::{bail, Context};
use std::path::{Path, PathBuf};

/// The evaluation classes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Class {
    /// Passenger car (KITTI `Car`, Argoverse `REGULAR_VEHICLE`).
    Car,
    /// Pedestrian.
    Pedestrian,
    /// Cyclist: rider and bicycle (KITTI `Cyclist`; Argoverse `BICYCLE`, `BICYCLIST`,
    /// `MOTORCYCLE`, `MOTORCYCLIST`).
    Cyclist,
    /// Other vehicles: vans, trucks, buses, trailers.
    OtherVehicle,
    /// Anything else labelled (bollards, cones, signs, strollers, misc).
    Other,
}

impl Class {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Class::Car => "car",
            Class::Pedestrian => "pedestrian",
            Class::Cyclist => "cyclist",
            Class::OtherVehicle => "other_vehicle",
            Class::Other => "other",
        }
    }

    /// True for the classes whose recall is scored (car, pedestrian, cyclist).
    pub fn is_scored(self) -> bool {
        matches!(self, Class::Car | Class::Pedestrian | Class::Cyclist)
    }

    /// Class of a KITTI `type`; `None` for `DontCare`.
    pub fn from_kitti(t: &str) -> Option<Class> {
        Some(match t {
            "Car" => Class::Car,
            "Pedestrian" => Class::Pedestrian,
            "Cyclist" => Class::Cyclist,
            "Van" | "Truck" | "Tram" => Class::OtherVehicle,
            "DontCare" => return None,
            _ => Class::Other,
        })
    }

    /// Class of an Argoverse 2 category.
    pub fn from_argoverse(t: &str) -> Class {
        match t {
            "REGULAR_VEHICLE" => Class::Car,
            "PEDESTRIAN" | "OFFICIAL_SIGNALER" => Class::Pedestrian,
            "BICYCLE" | "BICYCLIST" | "MOTORCYCLE" | "MOTORCYCLIST" | "WHEELED_RIDER" => {
                Class::Cyclist
            }
            "LARGE_VEHICLE" | "BUS" | "BOX_TRUCK" | "TRUCK" | "TRUCK_CAB" | "VEHICULAR_TRAILER"
            | "ARTICULATED_BUS" | "SCHOOL_BUS" | "RAILED_VEHICLE" => Class::OtherVehicle,
            _ => Class::Other,
        }
    }
}

/// A labelled box in the LiDAR frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Labelled {
    /// Class.
    pub class: Class,
    /// Centre (m).
    pub center: [f32; 3],
    /// Length, width, height (m).
    pub size: [f32; 3],
    /// Yaw of the length about z (rad).
    pub yaw: f32,
}

impl Labelled {
    /// True when `p` lies inside the box.
    pub fn contains(&self, p: &Point) -> bool {
        let (c, s) = (self.yaw.cos(), self.yaw.sin());
        let (dx, dy) = (p.x - self.center[0], p.y - self.center[1]);
        let u = dx * c + dy * s;
        let v = -dx * s + dy * c;
        u.abs() <= self.size[0] * 0.5
            && v.abs() <= self.size[1] * 0.5
            && (p.z - self.center[2]).abs() <= self.size[2] * 0.5
    }

    /// Points of `points` inside the box.
    pub fn count_inside(&self, points: &[Point]) -> usize {
        let r = 0.5 * (self.size[0].hypot(self.size[1]));
        points
            .iter()
            .filter(|p| (p.x - self.center[0]).abs() <= r && (p.y - self.center[1]).abs() <= r)
            .filter(|p| self.contains(p))
            .count()
    }
}

/// One labelled frame.
#[derive(Debug, Clone)]
pub struct LabelledFrame {
    /// Name (file stem) for reports.
    pub name: String,
    /// Which data set.
    pub source: &'static str,
    /// The points (reflectance on KITTI's 0–1 scale).
    pub points: Vec<Point>,
    /// The labelled boxes.
    pub labels: Vec<Labelled>,
    /// The class of every point, where the data set labels points (SemanticKITTI).
    pub point_classes: Option<std::sync::Arc<super::eval_semantic::PointClasses>>,
}

/// Read every record of a float32 `x y z reflectance` file, scaling reflectance by `scale`;
/// non-finite points are kept, so per-point label files stay aligned.
///
/// # Errors
/// Unreadable file, or a length that is not a multiple of 16.
pub fn read_records(path: &Path, scale: f32) -> anyhow::Result<Vec<Point>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    if bytes.len() % XYZR_RECORD_LEN != 0 {
        bail!(
            "{}: length {} is not a multiple of 16",
            path.display(),
            bytes.len()
        );
    }
    Ok(bytes
        .chunks_exact(XYZR_RECORD_LEN)
        .map(|r| Point::from_xyzr_le(r, scale))
        .collect())
}

/// Read a float32 `x y z reflectance` file, scaling reflectance by `scale` and dropping
/// non-finite points.
///
/// # Errors
/// As [`read_records`].
pub fn read_bin(path: &Path, scale: f32) -> anyhow::Result<Vec<Point>> {
    let mut v = read_records(path, scale)?;
    v.retain(Point::is_finite);
    Ok(v)
}

type M3 = [[f64; 3]; 3];

/// The two matrices of a KITTI `calib/*.txt` this tree uses: `R0_rect` (3×3, row-major) and
/// `Tr_velo_to_cam` (3×4, row-major), so that `p_rect = R0 · (Rv · p_velo + tv)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KittiCalib {
    /// `R0_rect`, row-major.
    pub r0: [f64; 9],
    /// `Tr_velo_to_cam`, row-major 3×4.
    pub tr: [f64; 12],
}

fn calib_values<const N: usize>(line: &str, key: &str) -> anyhow::Result<[f64; N]> {
    let v: Vec<f64> = line
        .split_whitespace()
        .map(|t| {
            t.parse::<f64>()
                .with_context(|| format!("{key}: bad number `{t}`"))
        })
        .collect::<anyhow::Result<_>>()?;
    v.as_slice()
        .try_into()
        .map_err(|_| anyhow::anyhow!("{key} has {} values, expected {N}", v.len()))
}

impl KittiCalib {
    /// Parse the text of a KITTI calibration file.
    ///
    /// # Errors
    /// A file without `R0_rect` or `Tr_velo_to_cam`, or with a bad number or a wrong count.
    pub fn parse(calib: &str) -> anyhow::Result<KittiCalib> {
        let mut r0 = None;
        let mut tr = None;
        for line in calib.lines() {
            if let Some(v) = line.strip_prefix("R0_rect:") {
                r0 = Some(calib_values::<9>(v, "R0_rect")?);
            } else if let Some(v) = line.strip_prefix("Tr_velo_to_cam:") {
                tr = Some(calib_values::<12>(v, "Tr_velo_to_cam")?);
            }
        }
        let (Some(r0), Some(tr)) = (r0, tr) else {
            bail!("calib lacks R0_rect or Tr_velo_to_cam")
        };
        Ok(KittiCalib { r0, tr })
    }

    /// Rectified-camera coordinates of a LiDAR point: `R0 · (Rv · p + tv)`.
    pub fn velo_to_rect(&self, v: [f64; 3]) -> [f64; 3] {
        let (tr, r0) = (&self.tr, &self.r0);
        let mut c = [0.0; 3];
        for (r, cr) in c.iter_mut().enumerate() {
            *cr = tr[r * 4] * v[0] + tr[r * 4 + 1] * v[1] + tr[r * 4 + 2] * v[2] + tr[r * 4 + 3];
        }
        let mut d = [0.0; 3];
        for (r, dr) in d.iter_mut().enumerate() {
            *dr = r0[r * 3] * c[0] + r0[r * 3 + 1] * c[1] + r0[r * 3 + 2] * c[2];
        }
        d
    }

    /// LiDAR-from-camera transform: (rotation, translation) such that
    /// `p_velo = R · p_rect + t`.
    pub fn rect_to_velo(&self) -> (M3, [f64; 3]) {
        // p_rect = R0 (Rv p + tv)  ⇒  p = Rvᵀ (R0ᵀ p_rect − tv)   (R0, Rv orthonormal).
        let rv = |i: usize, j: usize| self.tr[i * 4 + j];
        let tv = [self.tr[3], self.tr[7], self.tr[11]];
        let r0m = |i: usize, j: usize| self.r0[i * 3 + j];
        let mut m = [[0.0; 3]; 3];
        for (i, row) in m.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                // (Rvᵀ R0ᵀ)[i][j] = Σ_k Rv[k][i] R0[j][k]
                *v = (0..3).map(|k| rv(k, i) * r0m(j, k)).sum();
            }
        }
        let mut t = [0.0; 3];
        for (i, ti) in t.iter_mut().enumerate() {
            *ti = -(0..3).map(|k| rv(k, i) * tv[k]).sum::<f64>();
        }
        (m, t)
    }
}

/// Apply a transform from [`kitti_rect_to_velo`] to a point.
pub fn apply(m: &M3, t: &[f64; 3], q: [f64; 3]) -> [f64; 3] {
    let mut p = [0.0f64; 3];
    for (i, pi) in p.iter_mut().enumerate() {
        *pi = m[i][0] * q[0] + m[i][1] * q[1] + m[i][2] * q[2] + t[i];
    }
    p
}

/// LiDAR-from-camera transform of a KITTI calibration: (rotation, translation) such that
/// `p_velo = R · p_rect + t`.
///
/// # Errors
/// A file without `R0_rect` or `Tr_velo_to_cam`.
pub fn kitti_rect_to_velo(calib: &str) -> anyhow::Result<(M3, [f64; 3])> {
    Ok(KittiCalib::parse(calib)?.rect_to_velo())
}

/// One object of a KITTI `label_2` file, as written (rectified camera frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KittiObject<'a> {
    /// The `type` field (`Car`, `Pedestrian`, …; never `DontCare`).
    pub kind: &'a str,
    /// Height, width, length (m).
    pub hwl: [f64; 3],
    /// Bottom-face centre in the rectified camera frame (m; y points down).
    pub bottom: [f64; 3],
    /// `rotation_y` (rad).
    pub rotation_y: f64,
}

/// The objects of a KITTI `label_2` file (`DontCare` and blank lines skipped).
///
/// # Errors
/// A line with fewer than 15 fields or a bad number.
pub fn kitti_objects(label: &str) -> anyhow::Result<Vec<KittiObject<'_>>> {
    let mut out = Vec::new();
    for (i, line) in label.lines().enumerate() {
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.is_empty() || f[0] == "DontCare" {
            continue;
        }
        if f.len() < 15 {
            bail!("label line {}: {} fields, expected 15", i + 1, f.len());
        }
        let n: Vec<f64> = f[8..15]
            .iter()
            .map(|s| s.parse::<f64>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("label line {}: bad box `{line}`", i + 1))?;
        out.push(KittiObject {
            kind: f[0],
            hwl: [n[0], n[1], n[2]],
            bottom: [n[3], n[4], n[5]],
            rotation_y: n[6],
        });
    }
    Ok(out)
}

/// One box of an Argoverse 2 sweep's `.txt`, as written (ego frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Av2Box<'a> {
    /// The category (`REGULAR_VEHICLE`, …).
    pub category: &'a str,
    /// Centre (m).
    pub center: [f32; 3],
    /// Length, width, height (m).
    pub size: [f32; 3],
    /// Yaw of the length about z (rad).
    pub yaw: f32,
}

/// The boxes of an Argoverse 2 sweep's `.txt` (`category cx cy cz length width height yaw n`;
/// blank and `#` lines skipped).
///
/// # Errors
/// A line with fewer than 8 fields or a bad number.
pub fn argoverse_boxes(text: &str) -> anyhow::Result<Vec<Av2Box<'_>>> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() < 8 {
            bail!("line {}: {} fields, expected at least 8", i + 1, f.len());
        }
        let n: Vec<f32> = f[1..8]
            .iter()
            .map(|s| s.parse::<f32>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("line {}: bad box `{line}`", i + 1))?;
        out.push(Av2Box {
            category: f[0],
            center: [n[0], n[1], n[2]],
            size: [n[3], n[4], n[5]],
            yaw: n[6],
        });
    }
    Ok(out)
}

/// The `*.<ext>` files of `dir`, sorted by name.
///
/// # Errors
/// An unreadable folder.
pub fn list_sorted(dir: &Path, ext: &str) -> anyhow::Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == ext))
        .collect();
    v.sort();
    Ok(v)
}

/// Boxes of a KITTI `label_2` file in the LiDAR frame (DontCare skipped).
///
/// # Errors
/// A line with too few fields.
pub fn kitti_labels(label: &str, calib: &str) -> anyhow::Result<Vec<Labelled>> {
    let (m, t) = kitti_rect_to_velo(calib)?;
    let mut out = Vec::new();
    for o in kitti_objects(label)? {
        let Some(class) = Class::from_kitti(o.kind) else {
            continue;
        };
        let [h, w, l] = o.hwl;
        // Bottom-face centre → box centre (camera y points down).
        let p = apply(&m, &t, [o.bottom[0], o.bottom[1] - h / 2.0, o.bottom[2]]);
        let yaw = -o.rotation_y - std::f64::consts::FRAC_PI_2;
        out.push(Labelled {
            class,
            center: [p[0] as f32, p[1] as f32, p[2] as f32],
            size: [l as f32, w as f32, h as f32],
            yaw: yaw as f32,
        });
    }
    Ok(out)
}

/// Boxes of an Argoverse 2 sweep's `.txt` (`category cx cy cz length width height yaw n`).
///
/// # Errors
/// A line with too few fields or a bad number.
pub fn argoverse_labels(text: &str) -> anyhow::Result<Vec<Labelled>> {
    Ok(argoverse_boxes(text)?
        .into_iter()
        .map(|b| Labelled {
            class: Class::from_argoverse(b.category),
            center: b.center,
            size: b.size,
            yaw: b.yaw,
        })
        .collect())
}

/// All frames of a KITTI-layout folder (`velodyne` or `velodyne_reduced`, `label_2`,
/// `calib`), sorted by name.
///
/// # Errors
/// A missing folder or an unreadable file.
pub fn load_kitti(dir: &Path) -> anyhow::Result<Vec<LabelledFrame>> {
    let velo = ["velodyne", "velodyne_reduced"]
        .iter()
        .map(|d| dir.join(d))
        .find(|p| p.is_dir())
        .with_context(|| format!("{}: no velodyne/ or velodyne_reduced/", dir.display()))?;
    let bins = list_sorted(&velo, "bin")?;
    let mut out = Vec::new();
    for bin in bins {
        let stem = bin
            .file_stem()
            .unwrap_or_default()
            .to_string_lossy()
            .to_string();
        let label = std::fs::read_to_string(dir.join("label_2").join(format!("{stem}.txt")))
            .with_context(|| format!("label_2/{stem}.txt"))?;
        let calib = std::fs::read_to_string(dir.join("calib").join(format!("{stem}.txt")))
            .with_context(|| format!("calib/{stem}.txt"))?;
        out.push(LabelledFrame {
            name: stem,
            source: "kitti",
            points: read_bin(&bin, 1.0)?,
            labels: kitti_labels(&label, &calib)?,
            point_classes: None,
        });
    }
    Ok(out)
}

/// All sweeps of an Argoverse 2 folder (`*.bin` with a `*.txt` beside), intensity 0–255
/// scaled to 0–1.
///
/// # Errors
/// A missing folder or an unreadable file.
pub fn load_argoverse(dir: &Path) -> anyhow::Result<Vec<LabelledFrame>> {
    let bins = list_sorted(dir, "bin")?;
    let mut out = Vec::new();
    for bin in bins {
        let txt = bin.with_extension("txt");
        let labels = argoverse_labels(
            &std::fs::read_to_string(&txt).with_context(|| format!("{}", txt.display()))?,
        )?;
        out.push(LabelledFrame {
            name: bin
                .file_stem()
                .unwrap_or_default()
                .to_string_lossy()
                .to_string(),
            source: "argoverse2",
            points: read_bin(&bin, 1.0 / 255.0)?,
            labels,
            point_classes: None,
        });
    }
    Ok(out)
}

/// The evaluation class of a SemanticKITTI semantic id (lower 16 bits of a `.label` entry),
/// for the ids that carry instances; `None` for stuff classes (ground, buildings, vegetation).
///
/// Cars (10, moving 252) are `Car`; persons (30, moving 254) `Pedestrian`; bicycles,
/// motorcycles and their riders (11, 15, 31, 32, moving 253, 255) `Cyclist`, as KITTI and
/// Argoverse label rider and bicycle as one; trucks, buses, other vehicles (13, 16, 18, 20,
/// moving 256–259) `OtherVehicle`.
pub fn class_from_semantickitti(semantic: u32) -> Option<Class> {
    Some(match semantic {
        10 | 252 => Class::Car,
        30 | 254 => Class::Pedestrian,
        11 | 15 | 31 | 32 | 253 | 255 => Class::Cyclist,
        13 | 16 | 18 | 20 | 256..=259 => Class::OtherVehicle,
        _ => return None,
    })
}

/// Boxes of a SemanticKITTI scan's instances: one per (semantic id, instance id) pair of
/// [`class_from_semantickitti`], the minimum-area rectangle (1° steps) of its points in the
/// ground plane and their height range. These are boxes of the *visible* points (the data set
/// has no boxes): a car seen from one side has its box centre on that side, so this set is
/// lenient on the centres of partial views.
///
/// # Errors
/// `labels` and `points` of different lengths.
pub fn semantickitti_labels(points: &[Point], labels: &[u32]) -> anyhow::Result<Vec<Labelled>> {
    if points.len() != labels.len() {
        bail!(
            "semantickitti: {} points but {} labels",
            points.len(),
            labels.len()
        );
    }
    let mut groups: std::collections::BTreeMap<u32, (Class, Vec<Point>)> =
        std::collections::BTreeMap::new();
    for (p, &l) in points.iter().zip(labels) {
        let (semantic, instance) = (l & 0xFFFF, l >> 16);
        if instance == 0 || !p.is_finite() {
            continue;
        }
        if let Some(class) = class_from_semantickitti(semantic) {
            groups.entry(l).or_insert((class, Vec::new())).1.push(*p);
        }
    }
    let mut out = Vec::new();
    for (class, pts) in groups.into_values() {
        let (mut z0, mut z1) = (f32::INFINITY, f32::NEG_INFINITY);
        for p in &pts {
            z0 = z0.min(p.z);
            z1 = z1.max(p.z);
        }
        // (area, yaw, u centre, w centre, du, dw)
        let mut best = (f32::INFINITY, 0.0f32, 0.0f32, 0.0f32, 0.0f32, 0.0f32);
        for deg in 0..90 {
            let a = (deg as f32).to_radians();
            let (c, s) = (a.cos(), a.sin());
            let (mut u0, mut u1, mut w0, mut w1) = (
                f32::INFINITY,
                f32::NEG_INFINITY,
                f32::INFINITY,
                f32::NEG_INFINITY,
            );
            for p in &pts {
                let (u, w) = (p.x * c + p.y * s, -p.x * s + p.y * c);
                u0 = u0.min(u);
                u1 = u1.max(u);
                w0 = w0.min(w);
                w1 = w1.max(w);
            }
            // Pad by 5 cm so the box holds its own points and a one-line view has an area.
            let (du, dw) = (u1 - u0 + 0.1, w1 - w0 + 0.1);
            if du * dw < best.0 {
                best = (du * dw, a, 0.5 * (u0 + u1), 0.5 * (w0 + w1), du, dw);
            }
        }
        let (_, a, uc, wc, du, dw) = best;
        let (c, s) = (a.cos(), a.sin());
        let (length, width, yaw) = if du >= dw {
            (du, dw, a)
        } else {
            (dw, du, a + core::f32::consts::FRAC_PI_2)
        };
        out.push(Labelled {
            class,
            center: [uc * c - wc * s, uc * s + wc * c, 0.5 * (z0 + z1)],
            size: [length, width, z1 - z0 + 0.1],
            yaw,
        });
    }
    Ok(out)
}

/// All scans of a SemanticKITTI folder (`velodyne/*.bin` with `labels/*.label` beside), with
/// the boxes of [`semantickitti_labels`].
///
/// # Errors
/// A missing folder, an unreadable file, or a label file not of one entry per point.
pub fn load_semantickitti(dir: &Path) -> anyhow::Result<Vec<LabelledFrame>> {
    let bins = list_sorted(&dir.join("velodyne"), "bin")?;
    let mut out = Vec::new();
    for bin in bins {
        let stem = bin
            .file_stem()
            .unwrap_or_default()
            .to_string_lossy()
            .to_string();
        let lp = dir.join("labels").join(format!("{stem}.label"));
        let bytes = std::fs::read(&lp).with_context(|| format!("reading {}", lp.display()))?;
        if bytes.len() % 4 != 0 {
            bail!(
                "{}: length {} is not a multiple of 4",
                lp.display(),
                bytes.len()
            );
        }
        let labels: Vec<u32> = bytes
            .chunks_exact(4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        let points = read_records(&bin, 1.0)?;
        let boxes =
            semantickitti_labels(&points, &labels).with_context(|| format!("{}", bin.display()))?;
        let classes = super::eval_semantic::PointClasses::new(&points, &labels);
        out.push(LabelledFrame {
            name: stem,
            source: "semantickitti",
            points: points.into_iter().filter(Point::is_finite).collect(),
            labels: boxes,
            point_classes: Some(std::sync::Arc::new(classes)),
        });
    }
    Ok(out)
}

/// The shared data folder beside the crate (`../shared/data/lidar`), if present.
pub fn shared_lidar_dir() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/lidar");
    p.is_dir().then_some(p)
}

/// LiDARNet's unit in metres (its README: a pedestrian is about 8.2 units tall).
pub const LIDARNET_UNIT_M: f32 = 0.2;

/// The objects of the LiDARNet CSV (`object,label,complexity,x,y,z`, y up, unit
/// [`LIDARNET_UNIT_M`]) by object id: each one's label and its points in metres, z up
/// (x, z, y of the file).
///
/// # Errors
/// Unreadable file, or a line without 6 fields or with a bad or non-finite number (with its
/// line number).
pub fn lidarnet_objects(
    csv: &Path,
) -> anyhow::Result<std::collections::BTreeMap<u32, (String, Vec<Point>)>> {
    let text =
        std::fs::read_to_string(csv).with_context(|| format!("reading {}", csv.display()))?;
    let mut objects = std::collections::BTreeMap::new();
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
        let num = |s: &str| -> anyhow::Result<f32> {
            let v: f32 = s
                .trim()
                .parse()
                .with_context(|| format!("{}:{}: bad number `{s}`", csv.display(), i + 1))?;
            if !v.is_finite() {
                bail!("{}:{}: non-finite number", csv.display(), i + 1);
            }
            Ok(v * LIDARNET_UNIT_M)
        };
        let (x, up, z) = (num(f[3])?, num(f[4])?, num(f[5])?);
        objects
            .entry(id)
            .or_insert_with(|| (f[1].to_string(), Vec::new()))
            .1
            .push(Point::new(x, z, up, 0.0));
    }
    Ok(objects)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kitti_box_lands_on_its_points() {
        let Some(dir) = shared_lidar_dir() else {
            eprintln!("SKIPPED: ../shared/data/lidar not found");
            return;
        };
        let frames = load_kitti(&dir.join("kitti_full/training")).unwrap();
        assert_eq!(frames.len(), 6);
        // Frame 000000 has one pedestrian about 8.4 m ahead; its box must hold LiDAR points.
        let f = &frames[0];
        let ped = f
            .labels
            .iter()
            .find(|l| l.class == Class::Pedestrian)
            .unwrap();
        assert!((ped.center[0] - 8.4).abs() < 1.0, "{ped:?}");
        assert!(
            ped.count_inside(&f.points) > 50,
            "{}",
            ped.count_inside(&f.points)
        );
    }

    #[test]
    fn argoverse_counts_match_the_data_set() {
        let Some(dir) = shared_lidar_dir() else {
            eprintln!("SKIPPED: ../shared/data/lidar not found");
            return;
        };
        let frames = load_argoverse(&dir.join("argoverse2")).unwrap();
        assert_eq!(frames.len(), 3);
        // The data set's own interior counts check the box test (same points, same boxes).
        let txt = std::fs::read_to_string(
            dir.join("argoverse2")
                .join(format!("{}.txt", frames[0].name)),
        )
        .unwrap();
        let mut checked = 0;
        for (line, l) in txt
            .lines()
            .filter(|l| !l.starts_with('#'))
            .zip(&frames[0].labels)
        {
            let want: usize = line.split_whitespace().nth(8).unwrap().parse().unwrap();
            if want >= 50 {
                let got = l.count_inside(&frames[0].points);
                let tol = (want as f32 * 0.1).max(5.0);
                assert!(
                    (got as f32 - want as f32).abs() <= tol,
                    "{line}: counted {got}"
                );
                checked += 1;
            }
        }
        assert!(checked > 5);
    }

    #[test]
    fn semantickitti_boxes_hold_their_instances() {
        // A synthetic car instance: a 4 x 2 m rectangle outline turned by 30 degrees around
        // (10, 5), two heights; one stuff point and one unlabelled person point beside it.
        let (c, s) = (30f32.to_radians().cos(), 30f32.to_radians().sin());
        let mut pts = Vec::new();
        let mut labels = Vec::new();
        for k in 0..=40 {
            for (u, w) in [
                (-2.0 + 0.1 * k as f32, -1.0),
                (-2.0 + 0.1 * k as f32, 1.0),
                (-2.0, -1.0 + 0.05 * k as f32),
                (2.0, -1.0 + 0.05 * k as f32),
            ] {
                for z in [-1.2f32, 0.2] {
                    pts.push(Point::new(
                        10.0 + u * c - w * s,
                        5.0 + u * s + w * c,
                        z,
                        0.0,
                    ));
                    labels.push(10 | 7 << 16);
                }
            }
        }
        pts.push(Point::new(0.0, 0.0, 0.0, 0.0));
        labels.push(40 | 3 << 16); // road: stuff, no box
        pts.push(Point::new(1.0, 0.0, 0.0, 0.0));
        labels.push(30); // a person without an instance id: no box
        let boxes = semantickitti_labels(&pts, &labels).unwrap();
        assert_eq!(boxes.len(), 1, "{boxes:?}");
        let b = boxes[0];
        assert_eq!(b.class, Class::Car);
        assert!(
            (b.center[0] - 10.0).abs() < 0.02 && (b.center[1] - 5.0).abs() < 0.02,
            "{b:?}"
        );
        assert!(
            (b.size[0] - 4.1).abs() < 0.02 && (b.size[1] - 2.1).abs() < 0.02,
            "{b:?}"
        );
        assert!((b.yaw - 30f32.to_radians()).abs() < 0.02, "{b:?}");
        assert!((b.center[2] + 0.5).abs() < 1e-5 && (b.size[2] - 1.5).abs() < 1e-5);
        assert_eq!(b.count_inside(&pts), pts.len() - 2);
        assert!(semantickitti_labels(&pts[1..], &labels).is_err());
    }

    #[test]
    fn semantickitti_scan_has_its_road_users() {
        let Some(dir) = shared_lidar_dir() else {
            eprintln!("SKIPPED: ../shared/data/lidar not found");
            return;
        };
        let frames = load_semantickitti(&dir.join("semantickitti")).unwrap();
        assert_eq!(frames.len(), 1);
        let f = &frames[0];
        // Within ±20 m and with at least 20 points: three cars and two persons.
        let near: Vec<&Labelled> = f
            .labels
            .iter()
            .filter(|l| l.center[0].abs() < 20.0 && l.center[1].abs() < 20.0)
            .filter(|l| l.count_inside(&f.points) >= 20)
            .collect();
        let count = |c| near.iter().filter(|l| l.class == c).count();
        assert_eq!(
            (count(Class::Car), count(Class::Pedestrian)),
            (3, 2),
            "{near:?}"
        );
    }
}
