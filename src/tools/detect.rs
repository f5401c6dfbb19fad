//! `ugv-perception detect FILE.bin [--roi X_MIN,X_MAX,Y_MIN,Y_MAX] [--reflectance-scale S]`
//!
//! Reads one float32 `x y z reflectance` frame (KITTI velodyne layout) and prints one JSON
//! object per obstacle per line with the keys `x`, `y`, `z` (box centre), `length`, `width`,
//! `height`, `yaw`, `class`, `points` (input frame: x forward, y left, z up, metres), followed by
//! extensions: `bel`, `pl` (the [Bel, Pl] interval of the class decision), `conflict` (K
//! between the fused sources), `best` (the most probable class, also when `class` is
//! `unknown`), `effective_bel`, `effective_pl` (the front/top-view interval that the
//! candidate is an effective obstacle). This
//! command line and output are a contract: extend, don't change. A summary of every counted
//! drop goes to stderr.

use crate::config::Roi;
use crate::fusion::classify::Classifier;
use crate::nn::Profile;
use crate::perception::detect::{DetectConfig, Detector, DetectorStorage, FrameStats, Obstacle};
use crate::perception::morph::Element;
use crate::point::{Frame, Point, XYZR_RECORD_LEN};
use anyhow::{bail, Context};
use clap::Parser;
use std::io::Write;
use std::process::ExitCode;

#[derive(Parser, Debug)]
#[command(
    name = "ugv-perception detect",
    about = "Detect obstacles in one x y z reflectance frame"
)]
struct Args {
    /// float32 little-endian x y z reflectance records (KITTI velodyne layout); `-` reads
    /// standard input. Points outside the ROI and its margin are not stored; more than
    /// memory.toml [frame] max_points inside are thinned evenly (counted as over_budget); a
    /// file of more than 4 × max_points records is refused.
    file: std::path::PathBuf,
    #[command(flatten)]
    grid: GridArgs,
    /// Multiply reflectance by S (e.g. 0.00392 = 1/255 for 0–255 data such as Argoverse 2).
    #[arg(long, default_value_t = 1.0)]
    reflectance_scale: f32,
    /// Structuring element: adaptive (default) or traditional (fixed 0.5 m).
    #[arg(long, default_value = "adaptive")]
    element: String,
    /// Class profile: urban (car, pedestrian, cyclist, other_vehicle, other) or offroad
    /// (rock, trunk, shrub, water, other).
    #[arg(long, default_value = "urban")]
    profile: String,
}

/// The class profile named `urban` or `offroad`.
///
/// # Errors
/// For any other name.
pub fn parse_profile(s: &str) -> anyhow::Result<Profile> {
    match s {
        "urban" => Ok(Profile::Urban),
        "offroad" | "off-road" => Ok(Profile::OffRoad),
        _ => bail!("unknown profile `{s}` (urban | offroad)"),
    }
}

/// Parse `X_MIN,X_MAX,Y_MIN,Y_MAX`.
///
/// # Errors
/// A message when there are not four finite numbers with min < max.
pub fn parse_roi(s: &str) -> Result<[f32; 4], String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|t| t.trim().parse::<f32>().map_err(|e| format!("`{t}`: {e}")))
        .collect::<Result<_, _>>()?;
    if v.len() != 4 || v.iter().any(|x| !x.is_finite()) {
        return Err("expected four finite numbers X_MIN,X_MAX,Y_MIN,Y_MAX".into());
    }
    if v[0] >= v[1] || v[2] >= v[3] {
        return Err("expected X_MIN < X_MAX and Y_MIN < Y_MAX".into());
    }
    Ok([v[0], v[1], v[2], v[3]])
}

/// The structuring element named `adaptive` or `traditional`.
///
/// # Errors
/// For any other name.
pub fn parse_element(s: &str) -> anyhow::Result<Element> {
    match s {
        "adaptive" => Ok(Element::ADAPTIVE),
        "traditional" => Ok(Element::TRADITIONAL),
        _ => bail!("unknown element `{s}` (adaptive | traditional)"),
    }
}

/// Region-of-interest and grid options shared by `detect`, `eval` and `bench`.
#[derive(clap::Args, Debug, Clone, Copy)]
pub struct GridArgs {
    /// Region of interest X_MIN,X_MAX,Y_MIN,Y_MAX in metres (default 0,20,-10,10).
    /// Negative numbers parse as typed (`--roi -20,20,-20,20`).
    #[arg(long, value_parser = parse_roi, allow_hyphen_values = true)]
    pub roi: Option<[f32; 4]>,
    /// Height band Z_MIN,Z_MAX kept, in metres (default -3.2,3.2; the 64 height voxels grow
    /// to cover it). Widen it for a sensor mounted more than 3 m above the ground.
    /// `--z-range -2.5,1.5` parses as typed.
    #[arg(long, value_parser = parse_pair, allow_hyphen_values = true)]
    pub z_range: Option<[f32; 2]>,
    /// Grid cell edge in metres (default 0.1); the ROI must fit the grid budget
    /// (`memory.toml [grid] max_cells_x x max_cells_y`), and a cell may not be larger than the
    /// smallest obstacle the detector reports (0.2 m).
    #[arg(long)]
    pub cell: Option<f32>,
}

/// The ground experiments shared by `eval` and `bench` (both off by default).
#[derive(clap::Args, Debug, Clone, Copy)]
pub struct GroundArgs {
    /// How far below the height band's floor the crop reaches and the band may follow a
    /// ground found there (m; `DetectConfig::ground_band_m`, default 0: the fixed band; an
    /// experiment, off by default).
    #[arg(long)]
    pub ground_band: Option<f32>,
    /// Refuse lone returns below the road before the ground stage
    /// (`GroundConfig::refuse_pits`; an experiment, off by default).
    #[arg(long)]
    pub refuse_pits: bool,
}

impl GroundArgs {
    /// Sets these options in `cfg`.
    ///
    /// # Errors
    /// A `--ground-band` that is not a number of metres in 0..=10.
    pub fn apply(&self, cfg: &mut DetectConfig) -> anyhow::Result<()> {
        if let Some(v) = self.ground_band {
            if !(v.is_finite() && (0.0..=10.0).contains(&v)) {
                bail!("--ground-band must be a number of m in 0..=10");
            }
            cfg.ground_band_m = v;
        }
        if self.refuse_pits {
            cfg.ground.refuse_pits = true;
        }
        Ok(())
    }
}

/// Largest grid cell (m) for a detector configuration: the smallest footprint its
/// effective-obstacle templates fully accept (the person/bicycle template's lower edge,
/// 0.2 m by default). A larger cell cannot resolve the smallest obstacle it should report:
/// `--cell 100` made the whole ROI one cell and reported nothing.
pub fn max_cell_m(cfg: &DetectConfig) -> f32 {
    cfg.effective
        .footprints
        .iter()
        .map(|f| f.width.b.min(f.length.b))
        .fold(f32::INFINITY, f32::min)
}

impl GridArgs {
    /// [`GridArgs::config`], refusing a cell larger than [`max_cell_m`].
    ///
    /// # Errors
    /// A `--cell` that is not finite and positive, or larger than [`max_cell_m`].
    pub fn checked_config(&self) -> anyhow::Result<DetectConfig> {
        let cfg = self.config();
        let max = max_cell_m(&cfg);
        if let Some(c) = self.cell {
            if !(c.is_finite() && c > 0.0) {
                bail!("--cell {c}: the cell edge must be a positive number of metres");
            }
            if c > max {
                bail!(
                    "--cell {c}: a cell larger than {max} m (the smallest obstacle footprint the \
                     detector reports) cannot resolve it; use --cell {max} or less (and a smaller \
                     --roi if the grid then needs more than {} x {} cells)",
                    crate::config::budget::GRID_MAX_CELLS_X,
                    crate::config::budget::GRID_MAX_CELLS_Y
                );
            }
        }
        Ok(cfg)
    }

    /// The detection configuration these options describe.
    pub fn config(&self) -> DetectConfig {
        let mut cfg = DetectConfig::default();
        if let Some([x0, x1, y0, y1]) = self.roi {
            cfg.roi = Roi {
                x_min: x0,
                x_max: x1,
                y_min: y0,
                y_max: y1,
                ..cfg.roi
            };
        }
        if let Some([z0, z1]) = self.z_range {
            cfg.roi.z_min = z0;
            cfg.roi.z_max = z1;
            cfg.z_cell_m = cfg.z_cell_m.max((z1 - z0) / 64.0);
        }
        if let Some(c) = self.cell {
            cfg.cell_m = c;
        }
        cfg
    }
}

/// Parse `MIN,MAX`.
///
/// # Errors
/// A message when there are not two finite numbers with min < max.
pub fn parse_pair(s: &str) -> Result<[f32; 2], String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|t| t.trim().parse::<f32>().map_err(|e| format!("`{t}`: {e}")))
        .collect::<Result<_, _>>()?;
    match v.as_slice() {
        [a, b] if a.is_finite() && b.is_finite() && a < b => Ok([*a, *b]),
        _ => Err("expected two finite numbers MIN,MAX with MIN < MAX".into()),
    }
}

/// Read at most `max_points` records (plus one, to tell "exactly full" from "more") from
/// `path`, or from standard input when `path` is `-`. Never reads more than
/// `(max_points + 1) × 16` bytes, so `/dev/zero` or an endless pipe is refused after about
/// 2 MB instead of growing memory or hanging.
///
/// # Errors
/// An unreadable file, or one holding more than `max_points` records (refused, with the
/// `memory.toml` key that sets the budget).
pub fn read_frame_bytes(path: &std::path::Path, max_points: usize) -> anyhow::Result<Vec<u8>> {
    use std::io::Read;
    let limit = max_points.saturating_add(1).saturating_mul(XYZR_RECORD_LEN);
    let mut bytes = Vec::with_capacity(limit);
    let name = if path.as_os_str() == "-" {
        std::io::stdin()
            .lock()
            .take(limit as u64)
            .read_to_end(&mut bytes)
            .context("reading standard input")?;
        "standard input".to_string()
    } else {
        std::fs::File::open(path)
            .and_then(|f| f.take(limit as u64).read_to_end(&mut bytes))
            .with_context(|| format!("reading {}", path.display()))?;
        path.display().to_string()
    };
    if bytes.len() > max_points * XYZR_RECORD_LEN {
        bail!(
            "{name}: more than {max_points} points (the frame budget, memory.toml [frame] \
             max_points): refused after reading {} bytes; crop the frame or raise the budget",
            bytes.len()
        );
    }
    Ok(bytes)
}

/// Read one `x y z reflectance` frame (a file, or `-` for standard input) into `storage`
/// through a [`Frame`], so NaN points are counted. Returns (points stored, non-finite,
/// overflow). Reads at most `storage.len() + 1` records ([`read_frame_bytes`]).
///
/// # Errors
/// When the input cannot be read, holds more than `storage.len()` records, or its length is
/// not a multiple of 16 bytes.
pub fn read_xyzr(
    path: &std::path::Path,
    reflectance_scale: f32,
    storage: &mut [Point],
) -> anyhow::Result<(usize, u32, u32)> {
    let bytes = read_frame_bytes(path, storage.len())?;
    parse_xyzr(&bytes, reflectance_scale, storage).with_context(|| format!("{}", path.display()))
}

/// Turn the bytes of one `x y z reflectance` frame into points in `storage` through a
/// [`Frame`] (NaN and infinite points counted, points past `storage` counted as overflow).
/// Returns (points stored, non-finite, overflow).
///
/// # Errors
/// A length that is not a multiple of 16 bytes.
pub fn parse_xyzr(
    bytes: &[u8],
    reflectance_scale: f32,
    storage: &mut [Point],
) -> anyhow::Result<(usize, u32, u32)> {
    if !bytes.len().is_multiple_of(XYZR_RECORD_LEN) {
        bail!(
            "length {} is not a multiple of {XYZR_RECORD_LEN} bytes (x y z reflectance float32)",
            bytes.len()
        );
    }
    let mut frame = Frame::new(storage);
    frame.extend_from_xyzr_le(bytes, reflectance_scale);
    let d = frame.drops();
    Ok((frame.len(), d.non_finite, d.overflow))
}

/// One obstacle as the contract's JSON line.
pub fn obstacle_json(o: &Obstacle, profile: Option<Profile>) -> String {
    let b = &o.bbox;
    let c = &o.class;
    format!(
        "{{\"x\":{:.3},\"y\":{:.3},\"z\":{:.3},\"length\":{:.3},\"width\":{:.3},\"height\":{:.3},\"yaw\":{:.4},\"class\":\"{}\",\"points\":{},\"bel\":{:.4},\"pl\":{:.4},\"conflict\":{:.4},\"best\":\"{}\",\"effective_bel\":{:.4},\"effective_pl\":{:.4}}}",
        b.x,
        b.y,
        b.z,
        b.length,
        b.width,
        b.height,
        b.yaw,
        c.name(profile),
        o.features.points,
        c.bel,
        c.pl,
        c.conflict,
        profile.and_then(|p| p.classes().get(c.best as usize).copied()).unwrap_or("unknown"),
        o.verdict.bel,
        o.verdict.pl
    )
}

/// The frame's counters as one `key=value` line.
pub fn stats_line(s: &FrameStats, non_finite: u32, overflow: u32) -> String {
    format!(
        "points={} non_finite={} over_budget={} in_roi={} outside_roi={} ground={} overhang={} obstacle_points={} clusters={} clusters_dropped={} small={} rejected={} obstacles={} obstacles_dropped={} margin_clusters={} completions_refused={} pits={}",
        s.input_points + non_finite + overflow,
        non_finite,
        overflow + s.truncated_points,
        s.in_roi,
        s.outside_roi,
        s.ground_points,
        s.overhang_points,
        s.obstacle_points,
        s.clusters,
        s.clusters_dropped,
        s.small_clusters,
        s.rejected,
        s.obstacles,
        s.obstacles_dropped,
        s.outside_roi_clusters,
        s.completions_refused,
        s.pit_patches
    )
}

/// Entry point.
///
/// # Errors
/// Bad arguments, an unreadable file, a length not a multiple of 16, an invalid ROI.
pub fn main(args: &[String]) -> anyhow::Result<ExitCode> {
    let a = match super::parse_args::<Args>("detect", args) {
        Ok(a) => a,
        Err(code) => return Ok(code),
    };
    if !a.reflectance_scale.is_finite() {
        bail!("--reflectance-scale must be finite");
    }
    let mut cfg = a.grid.checked_config()?;
    cfg.element = parse_element(&a.element)?;
    let mut storage = DetectorStorage::new();
    let mut det = Detector::new(cfg, storage.buffers())
        .map_err(|e| anyhow::anyhow!("invalid configuration: {e}"))?;
    // Only the points the detector's grid takes are stored, thinned evenly past the budget.
    let binner = det.geometry().binner();
    let mut points = vec![Point::default(); crate::config::budget::FRAME_MAX_POINTS];
    let read = super::frame_read::read_path(&a.file, a.reflectance_scale, &mut points, |p| {
        binner.cell(p).is_some()
    })?;
    let n = read.stored;
    let profile = parse_profile(&a.profile)?;
    let classifier = Classifier::new(profile).map_err(|e| anyhow::anyhow!("classifier: {e}"))?;
    det.set_classifier(Some(classifier));
    det.process(&points[..n]);
    let out = std::io::stdout();
    let mut out = out.lock();
    for o in det.obstacles() {
        writeln!(out, "{}", obstacle_json(o, det.profile()))?;
    }
    // Cropped points are the detector's outside-ROI points, counted where it counts them.
    let mut stats = *det.stats();
    stats.input_points += read.cropped;
    stats.outside_roi += read.cropped;
    eprintln!("{}", stats_line(&stats, read.non_finite, read.thinned));
    if read.thinned > 0 {
        eprintln!(
            "note: {} points in the region over the frame budget (memory.toml [frame] \
             max_points = {}): one in {} kept, evenly over the sweep",
            read.thinned,
            crate::config::budget::FRAME_MAX_POINTS,
            read.stride
        );
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roi_parsing() {
        assert_eq!(parse_roi("0,20,-10,10"), Ok([0.0, 20.0, -10.0, 10.0]));
        assert!(parse_roi("0,20,-10").is_err());
        assert!(parse_roi("20,0,-10,10").is_err());
        assert!(parse_roi("0,nan,-10,10").is_err());
        assert!(parse_roi("a,b,c,d").is_err());
    }

    #[test]
    fn negative_numbers_parse_as_typed() {
        let a = Args::try_parse_from([
            "detect",
            "f.bin",
            "--roi",
            "-20,20,-20,20",
            "--z-range",
            "-2.5,1.5",
        ])
        .map_err(|e| e.to_string());
        let a = a.as_ref().map(|a| (a.grid.roi, a.grid.z_range));
        assert_eq!(a, Ok((Some([-20.0, 20.0, -20.0, 20.0]), Some([-2.5, 1.5]))));
        // All around at the default 0.1 m cell fits the budget.
        let cfg = GridArgs {
            roi: Some([-20.0, 20.0, -20.0, 20.0]),
            z_range: None,
            cell: None,
        }
        .config();
        let mut storage = DetectorStorage::new();
        assert!(Detector::new(cfg, storage.buffers()).is_ok());
    }
}
