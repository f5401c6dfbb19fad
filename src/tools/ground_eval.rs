//! `ugv-perception ground-eval`: score the ground segmentation point by point on SemanticKITTI
//! and sanity-check it on the KITTI and Argoverse 2 frames with object boxes.
//!
//! SemanticKITTI: a point is ground when its class (lower 16 bits of the label) is road 40,
//! parking 44, sidewalk 48, other-ground 49 or terrain 72; unlabeled (0) and outlier (1)
//! points are ignored (and counted). Only points inside the region of interest are scored.
//! Every method of [`GroundMethod`] is run on the same grid and printed side by side with
//! precision, recall, F1 and the segmentation time per frame (µs, grid insertion excluded).
//!
//! Box frames (no per-point labels): for every labelled object box with enough points, the
//! share of its body points (more than 0.3 m above the box bottom) wrongly called ground, and
//! the ground height found under the box centre against the box bottom.

use crate::config::Roi;
use crate::perception::grid::{Column, GridGeometry, VoxelGrid, NO_CELL};
use crate::perception::ground::{GroundCell, GroundConfig, GroundMap, GroundMethod, GroundPatch};
use crate::point::Point;
use crate::tools::dataset;
use anyhow::{bail, Context};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// `println!` that ignores a closed stdout (`ground-eval | head` must not panic).
macro_rules! say {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout().lock(), $($t)*);
    }};
}

/// SemanticKITTI classes counted as ground.
pub const GROUND_CLASSES: [u16; 5] = [40, 44, 48, 49, 72];
/// Methods compared, default first.
pub const METHODS: [GroundMethod; 3] = [
    GroundMethod::LowerEnvelope,
    GroundMethod::ProbabilityMarkov,
    GroundMethod::GlobalPlane,
];

/// One evaluation region: its box and cell size.
#[derive(Debug, Clone, Copy)]
pub struct EvalRoi {
    /// Name printed in the tables.
    pub name: &'static str,
    /// Region of interest.
    pub roi: Roi,
    /// Grid cell edge (m).
    pub cell_m: f32,
}

/// The two regions scored: the default forward ROI and a 50 m × 50 m all-round one.
pub fn eval_rois() -> [EvalRoi; 2] {
    [
        EvalRoi {
            name: "default x0..20 y-10..10 cell 0.1",
            roi: Roi::default(),
            cell_m: 0.1,
        },
        EvalRoi {
            name: "large x-25..25 y-25..25 cell 0.2",
            roi: Roi {
                x_min: -25.0,
                x_max: 25.0,
                y_min: -25.0,
                y_max: 25.0,
                ..Roi::default()
            },
            cell_m: 0.2,
        },
    ]
}

/// Point-by-point confusion counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Confusion {
    /// Ground called ground.
    pub tp: u64,
    /// Non-ground called ground.
    pub fp: u64,
    /// Ground called non-ground.
    pub fn_: u64,
    /// Non-ground called non-ground.
    pub tn: u64,
    /// Points in the ROI skipped because unlabeled or outlier.
    pub ignored: u64,
}

impl Confusion {
    /// TP / (TP + FP), 0 when nothing was called ground.
    pub fn precision(&self) -> f64 {
        ratio(self.tp, self.tp + self.fp)
    }
    /// TP / (TP + FN), 0 when there is no ground.
    pub fn recall(&self) -> f64 {
        ratio(self.tp, self.tp + self.fn_)
    }
    /// Harmonic mean of precision and recall.
    pub fn f1(&self) -> f64 {
        let (p, r) = (self.precision(), self.recall());
        if p + r > 0.0 {
            2.0 * p * r / (p + r)
        } else {
            0.0
        }
    }
}

fn ratio(a: u64, b: u64) -> f64 {
    if b == 0 {
        0.0
    } else {
        a as f64 / b as f64
    }
}

/// Reusable storage for grid and ground map.
pub struct Workspace {
    cols: Vec<Column>,
    cells: Vec<GroundCell>,
    patches: Vec<GroundPatch>,
    point_cell: Vec<u32>,
}

impl Default for Workspace {
    fn default() -> Self {
        Self::new()
    }
}

impl Workspace {
    /// Storage sized by the memory budget.
    pub fn new() -> Self {
        Self {
            cols: vec![Column::EMPTY; VoxelGrid::STORAGE_LEN],
            cells: vec![GroundCell::UNKNOWN; GroundMap::STORAGE_LEN],
            patches: vec![GroundPatch::EMPTY; GroundMap::PATCH_STORAGE_LEN],
            point_cell: Vec::new(),
        }
    }
}

/// Result of segmenting one frame with one method.
pub struct Segmented {
    /// Per point: `Some(is_ground)` inside the ROI, `None` outside.
    pub ground: Vec<Option<bool>>,
    /// Ground height per grid cell (`None` = unknown), indexed as the grid.
    pub heights: Vec<Option<f32>>,
    /// The grid geometry used.
    pub geom: GridGeometry,
    /// Segmentation time per run (µs), one entry per run.
    pub times_us: Vec<f64>,
}

/// Bin `points` into the grid of `roi` and segment it with `cfg`, `runs` times (timed).
///
/// # Errors
/// When the geometry or the storage is refused.
pub fn segment_frame(
    ws: &mut Workspace,
    points: &[Point],
    roi: &EvalRoi,
    cfg: &GroundConfig,
    runs: usize,
) -> anyhow::Result<Segmented> {
    let geom = GridGeometry::new(roi.roi, roi.cell_m, 0.1)
        .map_err(|e| anyhow::anyhow!("grid geometry refused: {e}"))?;
    let mut grid = VoxelGrid::new(geom, &mut ws.cols)
        .map_err(|e| anyhow::anyhow!("grid storage refused: {e}"))?;
    ws.point_cell.clear();
    ws.point_cell.resize(points.len(), NO_CELL);
    grid.insert(points, &mut ws.point_cell);
    let mut map = GroundMap::new(&mut ws.cells, &mut ws.patches);
    let mut times_us = Vec::with_capacity(runs.max(1));
    for _ in 0..runs.max(1) {
        let t = Instant::now();
        map.segment(&grid, cfg)
            .map_err(|e| anyhow::anyhow!("segmentation refused: {e}"))?;
        times_us.push(t.elapsed().as_secs_f64() * 1e6);
    }
    let ground = points
        .iter()
        .zip(&ws.point_cell)
        .map(|(p, &c)| (c != NO_CELL).then(|| map.is_ground(c as usize, p.z)))
        .collect();
    let heights = (0..geom.len()).map(|i| map.ground_height(i)).collect();
    Ok(Segmented {
        ground,
        heights,
        geom,
        times_us,
    })
}

/// Score `seg` against SemanticKITTI labels.
pub fn score(seg: &Segmented, labels: &[u32]) -> Confusion {
    let mut c = Confusion::default();
    for (g, &l) in seg.ground.iter().zip(labels) {
        let Some(pred) = *g else { continue };
        let class = (l & 0xffff) as u16;
        if class == 0 || class == 1 {
            c.ignored += 1;
            continue;
        }
        let truth = GROUND_CLASSES.contains(&class);
        match (pred, truth) {
            (true, true) => c.tp += 1,
            (true, false) => c.fp += 1,
            (false, true) => c.fn_ += 1,
            (false, false) => c.tn += 1,
        }
    }
    c
}

/// Read a float32 `x y z reflectance` file, keeping every record (labels stay aligned).
pub use super::dataset::read_records as read_points;

/// Read a SemanticKITTI `.label` file.
///
/// # Errors
/// When the file cannot be read or its length is not a multiple of 4.
pub fn read_labels(path: &Path) -> anyhow::Result<Vec<u32>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    if bytes.len() % 4 != 0 {
        bail!(
            "{}: length {} is not a multiple of 4",
            path.display(),
            bytes.len()
        );
    }
    Ok(bytes
        .chunks_exact(4)
        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect())
}

/// An object box in the LiDAR / ego frame.
#[derive(Debug, Clone, Copy)]
pub struct ObjBox {
    /// Centre x (m).
    pub x: f32,
    /// Centre y (m).
    pub y: f32,
    /// Bottom z (m).
    pub z_bottom: f32,
    /// Length along the heading (m).
    pub length: f32,
    /// Width (m).
    pub width: f32,
    /// Height (m).
    pub height: f32,
    /// Heading about z (rad).
    pub yaw: f32,
}

impl ObjBox {
    /// True when `p` is inside the box.
    pub fn contains(&self, p: &Point) -> bool {
        let (s, c) = self.yaw.sin_cos();
        let (dx, dy) = (p.x - self.x, p.y - self.y);
        let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
        u.abs() <= 0.5 * self.length
            && v.abs() <= 0.5 * self.width
            && p.z >= self.z_bottom
            && p.z <= self.z_bottom + self.height
    }
}

/// KITTI `label_2` boxes converted to the LiDAR frame with `calib` (DontCare skipped).
///
/// # Errors
/// When a file cannot be read or parsed.
pub fn read_kitti_boxes(label: &Path, calib: &Path) -> anyhow::Result<Vec<ObjBox>> {
    let calib_text = std::fs::read_to_string(calib)?;
    let (m, t) = dataset::KittiCalib::parse(&calib_text)
        .with_context(|| calib.display().to_string())?
        .rect_to_velo();
    let label_text = std::fs::read_to_string(label)?;
    let objects =
        dataset::kitti_objects(&label_text).with_context(|| label.display().to_string())?;
    Ok(objects
        .into_iter()
        .map(|o| {
            let [h, w, l] = o.hwl;
            let c = dataset::apply(&m, &t, o.bottom);
            ObjBox {
                x: c[0] as f32,
                y: c[1] as f32,
                z_bottom: c[2] as f32,
                length: l as f32,
                width: w as f32,
                height: h as f32,
                yaw: (-o.rotation_y - std::f64::consts::FRAC_PI_2) as f32,
            }
        })
        .collect())
}

/// Argoverse 2 boxes of the `.txt` beside a sweep.
///
/// # Errors
/// When the file cannot be read or parsed.
pub fn read_av2_boxes(path: &Path) -> anyhow::Result<Vec<ObjBox>> {
    let text = std::fs::read_to_string(path)?;
    let boxes = dataset::argoverse_boxes(&text).with_context(|| path.display().to_string())?;
    Ok(boxes
        .into_iter()
        .map(|b| ObjBox {
            x: b.center[0],
            y: b.center[1],
            z_bottom: b.center[2] - 0.5 * b.size[2],
            length: b.size[0],
            width: b.size[1],
            height: b.size[2],
            yaw: b.yaw,
        })
        .collect())
}

/// Box-frame sanity figures of one method.
#[derive(Debug, Clone, Copy, Default)]
pub struct BoxCheck {
    /// Boxes with at least [`MIN_BOX_POINTS`] points in the ROI.
    pub boxes: u32,
    /// Body points (more than 0.3 m above the box bottom) inside those boxes.
    pub body_points: u64,
    /// Body points called ground.
    pub body_called_ground: u64,
    /// Sum of (ground height under the box centre − box bottom) (m).
    pub sum_dz: f64,
    /// Sum of |ground height under the box centre − box bottom| (m).
    pub sum_abs_dz: f64,
    /// Boxes with a ground height under the centre.
    pub dz_boxes: u32,
}

/// Fewest ROI points for a box to be checked.
pub const MIN_BOX_POINTS: usize = 20;

/// Check `seg` against object boxes.
pub fn check_boxes(seg: &Segmented, points: &[Point], boxes: &[ObjBox], acc: &mut BoxCheck) {
    for b in boxes {
        let mut n = 0usize;
        let (mut body, mut bad) = (0u64, 0u64);
        for (p, g) in points.iter().zip(&seg.ground) {
            let Some(g) = *g else { continue };
            if !b.contains(p) {
                continue;
            }
            n += 1;
            if p.z > b.z_bottom + 0.3 {
                body += 1;
                bad += g as u64;
            }
        }
        if n < MIN_BOX_POINTS {
            continue;
        }
        acc.boxes += 1;
        acc.body_points += body;
        acc.body_called_ground += bad;
        if let Some(Some(h)) = seg.geom.cell_index(b.x, b.y).map(|c| seg.heights[c]) {
            let dz = (h - b.z_bottom) as f64;
            acc.sum_dz += dz;
            acc.sum_abs_dz += dz.abs();
            acc.dz_boxes += 1;
        }
    }
}

/// Diagnostic (env `GROUND_EVAL_CLASSES`): wrong calls by SemanticKITTI class and place.
fn print_error_classes(seg: &Segmented, points: &[Point], labels: &[u32]) {
    let mut by: std::collections::BTreeMap<(bool, u16), (u64, f64, f64, f64)> = Default::default();
    for ((g, &l), p) in seg.ground.iter().zip(labels).zip(points) {
        let Some(pred) = *g else { continue };
        let class = (l & 0xffff) as u16;
        if class <= 1 || pred == GROUND_CLASSES.contains(&class) {
            continue;
        }
        let e = by.entry((pred, class)).or_default();
        e.0 += 1;
        e.1 += p.x as f64;
        e.2 += p.y as f64;
        if let Some(c) = seg.geom.cell_index(p.x, p.y) {
            if let Some(h) = seg.heights[c] {
                e.3 += (p.z - h) as f64;
            }
        }
    }
    for ((pred, class), (n, sx, sy, sdz)) in by {
        let kind = if pred { "FP" } else { "FN" };
        let n_ = n as f64;
        say!(
            "    {kind} class {class:>3}: {n:>6} (mean x {:.1}, y {:.1}, z above ground {:+.2})",
            sx / n_,
            sy / n_,
            sdz / n_
        );
    }
}

fn percentile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let i = ((v.len() - 1) as f64 * q).round() as usize;
    v[i]
}

/// `../shared/data/lidar` beside the crate (or two levels up, for a git worktree).
pub fn default_data_dir() -> PathBuf {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let near = root.join("../shared/data/lidar");
    let far = root.join("../../shared/data/lidar");
    if !near.exists() && far.exists() {
        far
    } else {
        near
    }
}

fn config_for(method: GroundMethod, base: &GroundConfig) -> GroundConfig {
    GroundConfig { method, ..*base }
}

const HELP: &str = "usage: ugv-perception ground-eval [--data DIR] [--runs N] [--tol M]

Scores ground segmentation point by point on DIR/semantickitti (velodyne/000000.bin,
labels/000000.label) for every method, in the default ROI and a large all-round ROI, then
sanity-checks on DIR/kitti_full/training and DIR/argoverse2 object boxes.

  --data DIR   LiDAR data folder (default ../shared/data/lidar beside the crate)
  --runs N     timed segmentation runs per method and frame (default 200)
  --tol M      point tolerance above the ground (default from GroundConfig)
  --patch M --dh0 M --dh-slope S --dh-max M --window M --barrier M
  --border-grade G --fill-grade G --fill-reach M --no-bilinear --markov-smooth
               override the other GroundConfig parameters (see `ground::GroundConfig`)
";

/// Entry point of the subcommand.
///
/// # Errors
/// Bad arguments or unreadable data.
pub fn main(args: &[String]) -> anyhow::Result<ExitCode> {
    let mut data = default_data_dir();
    let mut runs = 200usize;
    let mut base = GroundConfig::default();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut val = || it.next().with_context(|| format!("{a} needs a value"));
        match a.as_str() {
            "--data" => data = PathBuf::from(val()?),
            "--runs" => runs = val()?.parse().context("--runs")?,
            "--tol" => base.point_tol_m = val()?.parse().context("--tol")?,
            "--patch" => base.patch_m = val()?.parse().context("--patch")?,
            "--dh0" => base.dh0_m = val()?.parse().context("--dh0")?,
            "--dh-slope" => base.dh_slope = val()?.parse().context("--dh-slope")?,
            "--dh-max" => base.dh_max_m = val()?.parse().context("--dh-max")?,
            "--window" => base.max_window_m = val()?.parse().context("--window")?,
            "--border-grade" => base.border_grade = val()?.parse().context("--border-grade")?,
            "--fill-grade" => base.fill_max_grade = val()?.parse().context("--fill-grade")?,
            "--fill-reach" => base.fill_extrapolate_m = val()?.parse().context("--fill-reach")?,
            "--markov-smooth" => base.markov_smooth = true,
            "--no-bilinear" => base.bilinear = false,
            "--barrier" => base.barrier_m = val()?.parse().context("--barrier")?,
            "-h" | "--help" => {
                say!("{HELP}");
                return Ok(ExitCode::SUCCESS);
            }
            other => bail!("unknown argument {other:?}\n{HELP}"),
        }
    }
    let mut ws = Workspace::new();

    let sk = data.join("semantickitti");
    let points = read_points(&sk.join("velodyne/000000.bin"), 1.0)?;
    let labels = read_labels(&sk.join("labels/000000.label"))?;
    if labels.len() != points.len() {
        bail!(
            "semantickitti: {} points but {} labels",
            points.len(),
            labels.len()
        );
    }
    say!("SemanticKITTI 000000: {} points; ground = road 40, parking 44, sidewalk 48, other-ground 49, terrain 72;", points.len());
    say!(
        "unlabeled (0) and outlier (1) points are ignored; point tolerance {:.2} m\n",
        base.point_tol_m
    );
    for roi in eval_rois() {
        say!("ROI {} (z {}..{})", roi.name, roi.roi.z_min, roi.roi.z_max);
        say!(
            "  {:<16} {:>9} {:>9} {:>7} {:>8} {:>8} {:>8} {:>8}",
            "method",
            "precision",
            "recall",
            "F1",
            "min µs",
            "p50 µs",
            "p99 µs",
            "ignored"
        );
        for m in METHODS {
            let mut seg = segment_frame(&mut ws, &points, &roi, &config_for(m, &base), runs)?;
            let c = score(&seg, &labels);
            let p0 = percentile(&mut seg.times_us, 0.0);
            let p50 = percentile(&mut seg.times_us, 0.5);
            let p99 = percentile(&mut seg.times_us, 0.99);
            if std::env::var_os("GROUND_EVAL_CLASSES").is_some() {
                print_error_classes(&seg, &points, &labels);
            }
            say!(
                "  {:<16} {:>9.4} {:>9.4} {:>7.4} {:>8.1} {:>8.1} {:>8.1} {:>8}",
                m.name(),
                c.precision(),
                c.recall(),
                c.f1(),
                p0,
                p50,
                p99,
                c.ignored
            );
        }
        say!();
    }

    // Box frames.
    let mut frames: Vec<(String, Vec<Point>, Vec<ObjBox>)> = Vec::new();
    let kitti = data.join("kitti_full/training");
    for i in 0..6 {
        let id = format!("{i:06}");
        let bin = kitti.join(format!("velodyne/{id}.bin"));
        if !bin.exists() {
            continue;
        }
        let boxes = read_kitti_boxes(
            &kitti.join(format!("label_2/{id}.txt")),
            &kitti.join(format!("calib/{id}.txt")),
        )?;
        frames.push((format!("kitti {id}"), read_points(&bin, 1.0)?, boxes));
    }
    let av2 = data.join("argoverse2");
    if let Ok(rd) = std::fs::read_dir(&av2) {
        let mut bins: Vec<PathBuf> = rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "bin"))
            .collect();
        bins.sort();
        for bin in bins {
            let boxes = read_av2_boxes(&bin.with_extension("txt"))?;
            let name = format!(
                "av2 {}",
                bin.file_stem().unwrap_or_default().to_string_lossy()
            );
            frames.push((name, read_points(&bin, 1.0 / 255.0)?, boxes));
        }
    }
    say!("Object boxes with >= {MIN_BOX_POINTS} ROI points (KITTI label_2 via calib, Argoverse 2 ego boxes):");
    say!("body = points > 0.3 m above the box bottom; dz = ground height under the box centre − box bottom");
    for roi in eval_rois() {
        say!("ROI {}", roi.name);
        say!(
            "  {:<16} {:<28} {:>6} {:>8} {:>10} {:>9} {:>9}",
            "method",
            "frames",
            "boxes",
            "body",
            "body→grnd",
            "mean dz",
            "mean|dz|"
        );
        for m in METHODS {
            for set in ["kitti", "av2"] {
                let mut acc = BoxCheck::default();
                let mut nf = 0;
                for (name, pts, boxes) in frames.iter().filter(|f| f.0.starts_with(set)) {
                    let seg = segment_frame(&mut ws, pts, &roi, &config_for(m, &base), 1)
                        .with_context(|| name.clone())?;
                    check_boxes(&seg, pts, boxes, &mut acc);
                    if std::env::var_os("GROUND_EVAL_CLASSES").is_some() {
                        let (mut below, mut n) = (0usize, 0usize);
                        for (p, g) in pts.iter().zip(&seg.ground) {
                            if g.is_none() {
                                continue;
                            }
                            n += 1;
                            let c = seg.geom.cell_index(p.x, p.y).unwrap_or(0);
                            if seg.heights[c].is_some_and(|h| p.z < h - 0.3) {
                                below += 1;
                            }
                        }
                        say!("    {name}: {below} of {n} ROI points > 0.3 m below the ground");
                    }
                    nf += 1;
                }
                if nf == 0 {
                    continue;
                }
                let dzn = acc.dz_boxes.max(1) as f64;
                say!(
                    "  {:<16} {:<28} {:>6} {:>8} {:>9.2}% {:>+9.3} {:>9.3}",
                    m.name(),
                    format!("{set} ({nf} frames)"),
                    acc.boxes,
                    acc.body_points,
                    100.0 * ratio(acc.body_called_ground, acc.body_points),
                    acc.sum_dz / dzn,
                    acc.sum_abs_dz / dzn
                );
            }
        }
        say!();
    }
    Ok(ExitCode::SUCCESS)
}
