//! `ugv-perception traversable FRAME.bin --image IMAGE.png --calib CALIB.txt [--laser-range R] --out MASK.png`
//!
//! The camera path of paper 001 on one frame: the LiDAR points within `R` metres (default
//! 14, the paper's laser reach) are segmented by the project's ground segmentation
//! (`perception::ground`, lower envelope); the ground points are projected into the image
//! (KITTI calibration `P2 · R0_rect · Tr_velo_to_cam`) and their pixels train the colour
//! mixture; every pixel is classified, the horizon and road-connectivity priors applied, and
//! an 8-bit greyscale PNG of the image size is written: 255 traversable, 0 not traversable,
//! 128 undecided. One line of counts and the time per stage goes to stdout. This command
//! line and the mask's values are a contract: extend, don't change.
//!
//! `ugv-perception traversable-score FRAME.bin --mask MASK.png --calib CALIB.txt
//! [--laser-range R] [--far-range F]` scores a mask at the far LiDAR points (R to F = 40 m)
//! labelled by an independent ground segmentation ([`independent_ground`]: a RANSAC plane
//! plus a height threshold, sharing no code with `perception::ground`).
//!
//! `ugv-perception traversable-eval [--data DIR]` runs both on every KITTI frame with an
//! image in the shared data, for each colour space, and prints the table in README.

use crate::config::Roi;
use crate::perception::camera::colour::ColourSpace;
use crate::perception::camera::registration::{reprojection_error, Camera, Plane};
use crate::perception::camera::traversable::{
    above_horizon_samples, connect, fit_ground_plane, open_traversable, seed_keep_probability,
    CameraModel, MaskCounts, RgbImage, TraversableConfig, NOT_TRAVERSABLE, TRAVERSABLE, UNDECIDED,
};
use crate::perception::grid::{Column, GridGeometry, VoxelGrid, NO_CELL};
use crate::perception::ground::{GroundCell, GroundConfig, GroundMap, GroundPatch};
use crate::point::Point;
use crate::tools::dataset::read_bin;
use anyhow::{bail, Context};
use clap::Parser;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

#[derive(Parser, Debug)]
#[command(
    name = "ugv-perception traversable",
    about = "Traversable region in the camera image, learnt from the near LiDAR ground"
)]
struct Args {
    /// float32 little-endian x y z reflectance records (KITTI velodyne layout).
    frame: PathBuf,
    /// The colour image (PNG) of the same instant.
    #[arg(long)]
    image: PathBuf,
    /// KITTI calibration file (P2, R0_rect, Tr_velo_to_cam).
    #[arg(long)]
    calib: PathBuf,
    /// Only LiDAR points within R metres (horizontal range) are used.
    #[arg(long, default_value_t = 14.0)]
    laser_range: f32,
    /// Output mask: 8-bit greyscale PNG, 255 traversable, 0 not, 128 undecided.
    #[arg(long)]
    out: PathBuf,
    /// Colour space of the mixture (rgb, chroma-logi, chroma, hsv-cone).
    #[arg(long, default_value = "rgb")]
    space: String,
    /// Disable the road-connectivity prior.
    #[arg(long)]
    no_connect: bool,
}

/// An 8-bit RGB image read from a PNG.
pub struct Png {
    /// Width (pixels).
    pub width: usize,
    /// Height (pixels).
    pub height: usize,
    /// RGB bytes, row-major.
    pub rgb: Vec<u8>,
}

/// Read a PNG of any colour type / depth as 8-bit RGB.
///
/// # Errors
/// Unreadable or malformed file.
pub fn read_png(path: &Path) -> anyhow::Result<Png> {
    let f = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut dec = png::Decoder::new(std::io::BufReader::new(f));
    dec.set_transformations(png::Transformations::normalize_to_color8());
    let mut reader = dec
        .read_info()
        .with_context(|| format!("reading {}", path.display()))?;
    let size = reader
        .output_buffer_size()
        .with_context(|| format!("{}: image too large", path.display()))?;
    let mut buf = vec![0u8; size];
    let info = reader
        .next_frame(&mut buf)
        .with_context(|| format!("decoding {}", path.display()))?;
    let (w, h) = (info.width as usize, info.height as usize);
    let ch = match info.color_type {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        png::ColorType::Indexed => bail!("{}: palette not expanded", path.display()),
    };
    let mut rgb = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        let line = &buf[y * info.line_size..y * info.line_size + w * ch];
        for p in line.chunks_exact(ch) {
            if ch < 3 {
                rgb.extend_from_slice(&[p[0], p[0], p[0]]);
            } else {
                rgb.extend_from_slice(&p[..3]);
            }
        }
    }
    Ok(Png {
        width: w,
        height: h,
        rgb,
    })
}

/// Write an 8-bit greyscale PNG.
///
/// # Errors
/// Unwritable file, or `grey` shorter than `width × height`.
pub fn write_grey_png(path: &Path, width: usize, height: usize, grey: &[u8]) -> anyhow::Result<()> {
    if grey.len() < width * height {
        bail!("mask shorter than the image");
    }
    let f = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(f), width as u32, height as u32);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header()?;
    w.write_image_data(&grey[..width * height])?;
    w.finish()?;
    Ok(())
}

/// Buffers of one run, allocated once (sized by `memory.toml`).
pub struct Workspace {
    cols: Vec<Column>,
    cells: Vec<GroundCell>,
    patches: Vec<GroundPatch>,
    point_cell: Vec<u32>,
    model: Box<CameraModel>,
    /// The mask of the last frame.
    pub mask: Vec<u8>,
    stack: Vec<u32>,
}

impl Workspace {
    /// Storage for frames up to `memory.toml` `[camera_model] max_pixels`.
    pub fn new(space: ColourSpace) -> Self {
        let px = crate::config::budget::CAMERA_MODEL_MAX_PIXELS;
        Self {
            cols: vec![Column::EMPTY; VoxelGrid::STORAGE_LEN],
            cells: vec![GroundCell::UNKNOWN; GroundMap::STORAGE_LEN],
            patches: vec![GroundPatch::EMPTY; GroundMap::PATCH_STORAGE_LEN],
            point_cell: Vec::new(),
            model: Box::new(CameraModel::new(space)),
            mask: vec![UNDECIDED; px],
            stack: vec![0; px],
        }
    }
}

/// Times (ms) and counts of one run.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunReport {
    /// LiDAR points read.
    pub points: usize,
    /// Points within the laser range.
    pub near: usize,
    /// Near points the ground segmentation calls ground.
    pub near_ground: usize,
    /// Near ground points that land in the image (seeds).
    pub seeds: usize,
    /// Near obstacle points (not ground) that land in the image.
    pub obstacle_pixels: usize,
    /// Training samples of the traversable mixture.
    pub samples: u32,
    /// Components of the mixture.
    pub components: u32,
    /// Mask counts.
    pub counts: MaskCounts,
    /// Stage times (ms): ground, project, train, classify, connect.
    pub ms: [f64; 5],
}

/// Run the camera path on one frame; the mask is left in `ws.mask[..width × height]`.
///
/// # Errors
/// Geometry or storage refused, image larger than the budget, calibration size mismatch.
pub fn run_frame(
    ws: &mut Workspace,
    points: &[Point],
    img: &Png,
    camera: &Camera,
    laser_range: f32,
    cfg: &TraversableConfig,
) -> anyhow::Result<RunReport> {
    let mut rep = RunReport {
        points: points.len(),
        ..RunReport::default()
    };
    let t0 = Instant::now();
    let near: Vec<Point> = points
        .iter()
        .copied()
        .filter(|p| p.range_xy() < laser_range)
        .collect();
    rep.near = near.len();
    // The project's ground segmentation on a grid covering the laser's reach.
    let r = laser_range.max(1.0);
    let cell = (2.0 * r / crate::config::budget::GRID_MAX_CELLS_Y as f32).max(0.1);
    let roi = Roi {
        x_min: -r,
        x_max: r,
        y_min: -r,
        y_max: r,
        z_min: -3.2,
        z_max: 3.2,
    };
    let geom = GridGeometry::new(roi, cell, 0.1)
        .map_err(|e| anyhow::anyhow!("grid geometry refused: {e}"))?;
    let mut grid = VoxelGrid::new(geom, &mut ws.cols)
        .map_err(|e| anyhow::anyhow!("grid storage refused: {e}"))?;
    ws.point_cell.clear();
    ws.point_cell.resize(near.len(), NO_CELL);
    grid.insert(&near, &mut ws.point_cell);
    let mut map = GroundMap::new(&mut ws.cells, &mut ws.patches);
    map.segment(&grid, &GroundConfig::default())
        .map_err(|e| anyhow::anyhow!("ground segmentation refused: {e}"))?;
    let mut ground: Vec<[f32; 3]> = Vec::new();
    let mut obstacles: Vec<[f32; 3]> = Vec::new();
    for (p, &c) in near.iter().zip(&ws.point_cell) {
        if c == NO_CELL {
            continue;
        }
        if map.is_ground(c as usize, p.z) {
            ground.push([p.x, p.y, p.z]);
        } else {
            obstacles.push([p.x, p.y, p.z]);
        }
    }
    rep.near_ground = ground.len();
    rep.ms[0] = ms(t0);

    let t1 = Instant::now();
    let (seeds, keep): (Vec<usize>, Vec<f32>) = ground
        .iter()
        .filter_map(|p| {
            let i = camera
                .project(*p)
                .and_then(|q| camera.pixel_index(q.u, q.v))?;
            let range = (p[0] * p[0] + p[1] * p[1]).sqrt();
            Some((
                i,
                seed_keep_probability(range, laser_range, cfg.seed_range_power),
            ))
        })
        .unzip();
    rep.seeds = seeds.len();
    let mut others: Vec<usize> = obstacles
        .iter()
        .filter_map(|p| {
            camera
                .project(*p)
                .and_then(|q| camera.pixel_index(q.u, q.v))
        })
        .collect();
    rep.obstacle_pixels = others.len();
    // Ground plane for the horizon: least squares through the near ground, or a flat ground
    // 1.73 m under the sensor (KITTI's mount) when the laser saw too little.
    let plane = fit_ground_plane(ground.iter().copied()).unwrap_or(Plane::horizontal(-1.73));
    others.extend(above_horizon_samples(
        camera,
        &plane,
        cfg.horizon_sample_stride,
    ));
    rep.ms[1] = ms(t1);

    let image =
        RgbImage::new(&img.rgb, img.width, img.height).map_err(|e| anyhow::anyhow!("{e}"))?;
    let t2 = Instant::now();
    let st = ws.model.train_weighted(
        &image,
        seeds.iter().copied().zip(keep.iter().copied()),
        others.iter().copied(),
        cfg,
    );
    rep.samples = st.fit.samples;
    rep.components = st.fit.components;
    rep.ms[2] = ms(t2);

    let t3 = Instant::now();
    let mut counts = ws
        .model
        .classify(&image, camera, &plane, cfg, &mut ws.mask)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    rep.ms[3] = ms(t3);
    let t4 = Instant::now();
    counts.opened = open_traversable(
        &mut ws.mask,
        img.width,
        img.height,
        cfg.open_radius,
        &mut ws.stack,
    )
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    if cfg.connect {
        connect(
            &mut ws.mask,
            img.width,
            img.height,
            seeds.iter().copied(),
            &mut ws.stack,
            cfg.disconnected,
            &mut counts,
        )
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    rep.ms[4] = ms(t4);
    rep.counts = counts;
    Ok(rep)
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Read a KITTI calibration for an image of `width × height`.
///
/// # Errors
/// Unreadable file or a calibration the camera model refuses.
pub fn read_camera(path: &Path, width: usize, height: usize) -> anyhow::Result<Camera> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Camera::from_kitti(&text, width as u32, height as u32)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// Entry point of `traversable`.
///
/// # Errors
/// Unreadable inputs, bad calibration, image over the memory budget, unwritable output.
pub fn main(args: &[String]) -> anyhow::Result<ExitCode> {
    let a: Args = match crate::tools::parse_args("ugv-perception traversable", args) {
        Ok(a) => a,
        Err(code) => return Ok(code),
    };
    if !(a.laser_range.is_finite() && a.laser_range > 0.0) {
        bail!("--laser-range must be a positive number of metres");
    }
    let space = ColourSpace::from_name(&a.space).with_context(|| {
        format!(
            "unknown colour space `{}` (rgb | chroma-logi | chroma | hsv-cone)",
            a.space
        )
    })?;
    let points = read_bin(&a.frame, 1.0)?;
    let img = read_png(&a.image)?;
    let camera = read_camera(&a.calib, img.width, img.height)?;
    let cfg = TraversableConfig {
        space,
        connect: !a.no_connect,
        ..TraversableConfig::default()
    };
    let mut ws = Workspace::new(space);
    let t = Instant::now();
    let rep = run_frame(&mut ws, &points, &img, &camera, a.laser_range, &cfg)?;
    let t5 = Instant::now();
    write_grey_png(&a.out, img.width, img.height, &ws.mask)?;
    let write_ms = ms(t5);
    let c = rep.counts;
    println!(
        "traversable: points {} near {} near_ground {} seeds {} samples {} components {} | pixels {} traversable {} not_traversable {} undecided {} above_horizon {} disconnected {} | ms ground {:.2} project {:.2} train {:.2} classify {:.2} connect {:.2} write {:.2} total {:.2}",
        rep.points,
        rep.near,
        rep.near_ground,
        rep.seeds,
        rep.samples,
        rep.components,
        img.width * img.height,
        c.traversable,
        c.not_traversable,
        c.undecided,
        c.above_horizon,
        c.disconnected,
        rep.ms[0],
        rep.ms[1],
        rep.ms[2],
        rep.ms[3],
        rep.ms[4],
        write_ms,
        ms(t) ,
    );
    Ok(ExitCode::SUCCESS)
}

/// Independent ground labels for scoring: a RANSAC plane through the points within
/// `max_range` (fixed-seed sampling, 300 hypotheses, normal within 25° of vertical, inlier
/// band 0.15 m), refined by least squares on its inliers; a point is ground when it lies
/// between 0.3 m below and 0.25 m above that plane. Shares no code with
/// `perception::ground`.
pub fn independent_ground(points: &[Point], max_range: f32) -> (Vec<bool>, Option<[f64; 4]>) {
    let cand: Vec<usize> = (0..points.len())
        .filter(|&i| points[i].range_xy() < max_range && points[i].is_finite())
        .collect();
    let mut labels = vec![false; points.len()];
    if cand.len() < 3 {
        return (labels, None);
    }
    let mut rng: u64 = 0x2545_f491_4f6c_dd1d;
    let mut next = |n: usize| {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        (rng % n as u64) as usize
    };
    let p = |i: usize| [points[i].x as f64, points[i].y as f64, points[i].z as f64];
    let mut best: Option<([f64; 4], usize)> = None;
    for _ in 0..300 {
        let (a, b, c) = (
            p(cand[next(cand.len())]),
            p(cand[next(cand.len())]),
            p(cand[next(cand.len())]),
        );
        let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let mut n = [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ];
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if len < 1e-9 {
            continue;
        }
        n = n.map(|x| x / len);
        if n[2] < 0.0 {
            n = n.map(|x| -x);
        }
        if n[2] < 25f64.to_radians().cos() {
            continue;
        }
        let d = n[0] * a[0] + n[1] * a[1] + n[2] * a[2];
        let inl = cand
            .iter()
            .filter(|&&i| {
                let q = p(i);
                (n[0] * q[0] + n[1] * q[1] + n[2] * q[2] - d).abs() < 0.15
            })
            .count();
        if best.is_none_or(|(_, k)| inl > k) {
            best = Some(([n[0], n[1], n[2], d], inl));
        }
    }
    let Some((pl, _)) = best else {
        return (labels, None);
    };
    // Least-squares refinement z = a x + b y + c on the inliers.
    let inl: Vec<[f64; 3]> = cand
        .iter()
        .map(|&i| p(i))
        .filter(|q| (pl[0] * q[0] + pl[1] * q[1] + pl[2] * q[2] - pl[3]).abs() < 0.15)
        .collect();
    let mut plane = pl;
    if let Some(f) = lsq_plane(&inl) {
        plane = f;
    }
    for &i in &cand {
        let q = p(i);
        let h = plane[0] * q[0] + plane[1] * q[1] + plane[2] * q[2] - plane[3];
        labels[i] = (-0.3..=0.25).contains(&h);
    }
    (labels, Some(plane))
}

/// Unit-normal plane `[nx, ny, nz, d]` (`n·X = d`, nz > 0) fitting `z = a x + b y + c`.
fn lsq_plane(pts: &[[f64; 3]]) -> Option<[f64; 4]> {
    if pts.len() < 3 {
        return None;
    }
    let (mut sxx, mut sxy, mut sx, mut syy, mut sy, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let (mut sxz, mut syz, mut sz) = (0.0, 0.0, 0.0);
    for q in pts {
        sxx += q[0] * q[0];
        sxy += q[0] * q[1];
        sx += q[0];
        syy += q[1] * q[1];
        sy += q[1];
        n += 1.0;
        sxz += q[0] * q[2];
        syz += q[1] * q[2];
        sz += q[2];
    }
    let m = [[sxx, sxy, sx], [sxy, syy, sy], [sx, sy, n]];
    let t = [sxz, syz, sz];
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(&m);
    if d.abs() < 1e-9 {
        return None;
    }
    let mut s = [0.0; 3];
    for (k, o) in s.iter_mut().enumerate() {
        let mut mk = m;
        for r in 0..3 {
            mk[r][k] = t[r];
        }
        *o = det(&mk) / d;
    }
    let len = (s[0] * s[0] + s[1] * s[1] + 1.0).sqrt();
    Some([-s[0] / len, -s[1] / len, 1.0 / len, s[2] / len])
}

/// A mask's score at the far LiDAR points.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Score {
    /// Far points that land in the image.
    pub points: u32,
    /// Traversable (ground) points called traversable.
    pub tp: u32,
    /// Ground points called not traversable.
    pub fn_: u32,
    /// Non-ground points called traversable.
    pub fp: u32,
    /// Non-ground points called not traversable.
    pub tn: u32,
    /// Ground points left undecided.
    pub undecided_ground: u32,
    /// Non-ground points left undecided.
    pub undecided_other: u32,
}

impl Score {
    /// Balanced accuracy over the decided points: mean of the two classes' recalls.
    pub fn balanced(&self) -> f64 {
        let r1 = ratio(self.tp, self.tp + self.fn_);
        let r0 = ratio(self.tn, self.tn + self.fp);
        0.5 * (r1 + r0)
    }

    /// Share of the far points that are decided.
    pub fn decided(&self) -> f64 {
        ratio(self.tp + self.fn_ + self.fp + self.tn, self.points)
    }

    /// Precision of "traversable" over decided points.
    pub fn precision(&self) -> f64 {
        ratio(self.tp, self.tp + self.fp)
    }

    /// Recall of "traversable" over decided ground points.
    pub fn recall(&self) -> f64 {
        ratio(self.tp, self.tp + self.fn_)
    }

    /// Sum of two scores.
    pub fn add(&mut self, o: &Score) {
        self.points += o.points;
        self.tp += o.tp;
        self.fn_ += o.fn_;
        self.fp += o.fp;
        self.tn += o.tn;
        self.undecided_ground += o.undecided_ground;
        self.undecided_other += o.undecided_other;
    }
}

fn ratio(a: u32, b: u32) -> f64 {
    if b == 0 {
        0.0
    } else {
        a as f64 / b as f64
    }
}

/// Score `mask` at the points with `near ≤ range < far` against `ground` labels.
pub fn score_mask(
    points: &[Point],
    ground: &[bool],
    camera: &Camera,
    mask: &[u8],
    near: f32,
    far: f32,
) -> Score {
    let mut s = Score::default();
    for (p, &g) in points.iter().zip(ground) {
        let r = p.range_xy();
        if !(r >= near && r < far) {
            continue;
        }
        let Some(i) = camera
            .project([p.x, p.y, p.z])
            .and_then(|q| camera.pixel_index(q.u, q.v))
        else {
            continue;
        };
        let Some(&m) = mask.get(i) else { continue };
        s.points += 1;
        match (g, m) {
            (true, TRAVERSABLE) => s.tp += 1,
            (true, NOT_TRAVERSABLE) => s.fn_ += 1,
            (false, TRAVERSABLE) => s.fp += 1,
            (false, NOT_TRAVERSABLE) => s.tn += 1,
            (true, _) => s.undecided_ground += 1,
            (false, _) => s.undecided_other += 1,
        }
    }
    s
}

#[derive(Parser, Debug)]
#[command(
    name = "ugv-perception traversable-score",
    about = "Score a traversable mask at the far LiDAR points (independent RANSAC ground)"
)]
struct ScoreArgs {
    /// float32 x y z reflectance frame.
    frame: PathBuf,
    /// The mask written by `traversable`.
    #[arg(long)]
    mask: PathBuf,
    /// KITTI calibration file.
    #[arg(long)]
    calib: PathBuf,
    /// Near edge of the scored band (m).
    #[arg(long, default_value_t = 14.0)]
    laser_range: f32,
    /// Far edge of the scored band (m).
    #[arg(long, default_value_t = 40.0)]
    far_range: f32,
}

fn print_score(name: &str, s: &Score) {
    println!(
        "{name}: far_points {} balanced {:.3} decided {:.3} precision {:.3} recall {:.3} tp {} fn {} fp {} tn {} undecided_ground {} undecided_other {}",
        s.points,
        s.balanced(),
        s.decided(),
        s.precision(),
        s.recall(),
        s.tp,
        s.fn_,
        s.fp,
        s.tn,
        s.undecided_ground,
        s.undecided_other
    );
}

/// Entry point of `traversable-score`.
///
/// # Errors
/// Unreadable inputs.
pub fn score_main(args: &[String]) -> anyhow::Result<ExitCode> {
    let a: ScoreArgs = match crate::tools::parse_args("ugv-perception traversable-score", args) {
        Ok(a) => a,
        Err(code) => return Ok(code),
    };
    let points = read_bin(&a.frame, 1.0)?;
    let m = read_png(&a.mask)?;
    let camera = read_camera(&a.calib, m.width, m.height)?;
    let grey: Vec<u8> = m.rgb.chunks_exact(3).map(|p| p[0]).collect();
    let (ground, _) = independent_ground(&points, a.far_range);
    let s = score_mask(&points, &ground, &camera, &grey, a.laser_range, a.far_range);
    print_score("score", &s);
    Ok(ExitCode::SUCCESS)
}

/// One KITTI frame with an image: (name, velodyne, image, calib).
pub fn camera_frames(data: &Path) -> Vec<(String, PathBuf, PathBuf, PathBuf)> {
    let cam = data.join("camera/kitti/training");
    let velo = data.join("lidar/kitti_full/training/velodyne");
    let mut out = Vec::new();
    let Ok(rd) = std::fs::read_dir(cam.join("image_2")) else {
        return out;
    };
    let mut names: Vec<String> = rd
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            e.file_name()
                .to_str()
                .and_then(|n| n.strip_suffix(".png"))
                .map(str::to_string)
        })
        .collect();
    names.sort();
    for n in names {
        let (v, i, c) = (
            velo.join(format!("{n}.bin")),
            cam.join(format!("image_2/{n}.png")),
            cam.join(format!("calib/{n}.txt")),
        );
        if v.exists() && c.exists() {
            out.push((n, v, i, c));
        }
    }
    out
}

/// The shared data folder: `$UGV_SHARED_DATA`, else `../shared/data` beside the repository.
pub fn shared_data() -> PathBuf {
    std::env::var_os("UGV_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"))
}

#[derive(Parser, Debug)]
#[command(
    name = "ugv-perception traversable-eval",
    about = "Score the camera path on every KITTI frame with an image, per colour space"
)]
struct EvalArgs {
    /// Shared data folder (default: $UGV_SHARED_DATA or ../shared/data).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Laser range R (m).
    #[arg(long, default_value_t = 14.0)]
    laser_range: f32,
    /// Write, per frame, the default variant's overlay (image dimmed, mask tinted, far points
    /// green = ground / red = not) as PNG into this folder.
    #[arg(long)]
    dump: Option<PathBuf>,
    /// Instead of scoring, time the per-frame camera work (train + classify + connect,
    /// default configuration) N times per frame at the KITTI size and resampled to 640 x 480.
    #[arg(long)]
    bench: Option<usize>,
    /// With --dump: an overlay for every variant, not just the default.
    #[arg(long)]
    dump_all: bool,
    /// Runs per variant and frame with different seeds of the training-set sampler (the
    /// summary gives their mean and range).
    #[arg(long, default_value_t = 5)]
    seeds: usize,
}

/// Nearest-neighbour resample of `img` to `w × h`, and the camera scaled to match.
fn resample(img: &Png, camera: &Camera, w: usize, h: usize) -> anyhow::Result<(Png, Camera)> {
    let mut rgb = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        for x in 0..w {
            let (sx, sy) = (x * img.width / w, y * img.height / h);
            let i = (sy * img.width + sx) * 3;
            rgb.extend_from_slice(&img.rgb[i..i + 3]);
        }
    }
    let (kx, ky) = (w as f64 / img.width as f64, h as f64 / img.height as f64);
    let mut m = *camera.matrix();
    // Pixel centres: u' = kx (u + 0.5) − 0.5.
    let last = m[2];
    for (k, row) in [kx, ky].into_iter().zip(m.iter_mut()) {
        for (v, l) in row.iter_mut().zip(last) {
            *v = k * *v + (0.5 * k - 0.5) * l;
        }
    }
    let cam = Camera::from_matrix(m, w as u32, h as u32).map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok((
        Png {
            width: w,
            height: h,
            rgb,
        },
        cam,
    ))
}

fn bench_frame(
    name: &str,
    points: &[Point],
    img: &Png,
    camera: &Camera,
    runs: usize,
    r: f32,
    cfg: &TraversableConfig,
) -> anyhow::Result<()> {
    let cfg = *cfg;
    let mut ws = Workspace::new(cfg.space);
    // Seeds and plane once (the laser side is not the camera's cost).
    run_frame(&mut ws, points, img, camera, r, &cfg)?;
    let near: Vec<[f32; 3]> = points
        .iter()
        .filter(|p| p.range_xy() < r)
        .map(|p| [p.x, p.y, p.z])
        .collect();
    let plane = fit_ground_plane(near.iter().copied().filter(|p| p[2] < -1.4))
        .unwrap_or(Plane::horizontal(-1.73));
    let (seeds, keep): (Vec<usize>, Vec<f32>) = near
        .iter()
        .filter(|p| p[2] < plane.d + 0.2)
        .filter_map(|p| {
            let i = camera
                .project(*p)
                .and_then(|q| camera.pixel_index(q.u, q.v))?;
            let range = (p[0] * p[0] + p[1] * p[1]).sqrt();
            Some((i, seed_keep_probability(range, r, cfg.seed_range_power)))
        })
        .unzip();
    let image =
        RgbImage::new(&img.rgb, img.width, img.height).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut t = Vec::with_capacity(runs);
    let mut parts = [0.0f64; 3];
    let cpu0 = thread_cpu_ns();
    for _ in 0..runs.max(1) {
        let t0 = Instant::now();
        ws.model.train_weighted(
            &image,
            seeds.iter().copied().zip(keep.iter().copied()),
            std::iter::empty(),
            &cfg,
        );
        let t1 = Instant::now();
        let mut c = ws
            .model
            .classify(&image, camera, &plane, &cfg, &mut ws.mask)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let t2 = Instant::now();
        open_traversable(
            &mut ws.mask,
            img.width,
            img.height,
            cfg.open_radius,
            &mut ws.stack,
        )
        .map_err(|e| anyhow::anyhow!("{e}"))?;
        connect(
            &mut ws.mask,
            img.width,
            img.height,
            seeds.iter().copied(),
            &mut ws.stack,
            0,
            &mut c,
        )
        .map_err(|e| anyhow::anyhow!("{e}"))?;
        let t3 = Instant::now();
        parts[0] += (t1 - t0).as_secs_f64() * 1e3;
        parts[1] += (t2 - t1).as_secs_f64() * 1e3;
        parts[2] += (t3 - t2).as_secs_f64() * 1e3;
        t.push((t3 - t0).as_secs_f64() * 1e3);
    }
    let cpu = match (cpu0, thread_cpu_ns()) {
        (Some(a), Some(b)) => format!("{:.2}", (b - a) as f64 / 1e6 / t.len() as f64),
        _ => "n/a".to_string(),
    };
    t.sort_by(|a, b| a.total_cmp(b));
    let n = t.len() as f64;
    println!(
        "bench {name} {}x{}: runs {} seeds {} | per frame ms p50 {:.2} min {:.2} max {:.2} cpu {cpu} | mean train {:.2} classify {:.2} open+connect {:.2}",
        img.width,
        img.height,
        t.len(),
        seeds.len(),
        t[t.len() / 2],
        t[0],
        t[t.len() - 1],
        parts[0] / n,
        parts[1] / n,
        parts[2] / n
    );
    Ok(())
}

/// CPU time of the calling thread (ns, from `/proc/thread-self/schedstat`: time on the CPU,
/// not waiting for it), so a benchmark on a loaded machine shows the work, not the queue.
fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

/// Write an 8-bit RGB PNG.
///
/// # Errors
/// Unwritable file.
pub fn write_rgb_png(path: &Path, width: usize, height: usize, rgb: &[u8]) -> anyhow::Result<()> {
    let f = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(f), width as u32, height as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header()?;
    w.write_image_data(&rgb[..width * height * 3])?;
    w.finish()?;
    Ok(())
}

fn overlay(
    img: &Png,
    mask: &[u8],
    points: &[Point],
    ground: &[bool],
    camera: &Camera,
    near: f32,
) -> Vec<u8> {
    let mut out = img.rgb.clone();
    for (i, px) in out.chunks_exact_mut(3).enumerate() {
        let tint: [u16; 3] = match mask[i] {
            TRAVERSABLE => [0, 0, 255],
            NOT_TRAVERSABLE => [255, 255, 0],
            _ => [128, 128, 128],
        };
        for c in 0..3 {
            px[c] = ((px[c] as u16 * 2 + tint[c]) / 3) as u8;
        }
    }
    for (p, &g) in points.iter().zip(ground) {
        let r = p.range_xy();
        if !(r >= near && r < 40.0) {
            continue;
        }
        if let Some(i) = camera
            .project([p.x, p.y, p.z])
            .and_then(|q| camera.pixel_index(q.u, q.v))
        {
            out[i * 3..i * 3 + 3].copy_from_slice(if g { &[0, 255, 0] } else { &[255, 0, 0] });
        }
    }
    out
}

/// The configurations `traversable-eval --bench` times: the default and the variants that
/// change the cost.
fn bench_variants() -> Vec<(&'static str, TraversableConfig)> {
    let nd = TraversableConfig::default();
    let d = previous_default();
    let mut gmm = d.gmm;
    gmm.em_samples = 1024;
    vec![
        ("default", nd),
        (
            "default-no-table",
            TraversableConfig {
                colour_table: false,
                ..nd
            },
        ),
        ("base", d),
        (
            "table",
            TraversableConfig {
                colour_table: true,
                ..d
            },
        ),
        ("em1024", TraversableConfig { gmm, ..d }),
        (
            "table+em1024",
            TraversableConfig {
                colour_table: true,
                gmm,
                ..d
            },
        ),
        (
            "open2",
            TraversableConfig {
                open_radius: 2,
                ..d
            },
        ),
    ]
}

/// The default before the scaled score (README: the "base" rows): density score, every
/// seed, K = 3, EM on every training sample, no colour cache.
pub fn previous_default() -> TraversableConfig {
    TraversableConfig {
        scaled_score: false,
        seed_range_power: 0.0,
        colour_table: false,
        gmm: crate::perception::camera::gmm::GmmConfig::default(),
        ..TraversableConfig::default()
    }
}

/// Entry point of `traversable-eval`.
///
/// # Errors
/// Unreadable inputs.
pub fn eval_main(args: &[String]) -> anyhow::Result<ExitCode> {
    let a: EvalArgs = match crate::tools::parse_args("ugv-perception traversable-eval", args) {
        Ok(a) => a,
        Err(code) => return Ok(code),
    };
    let data = a.data.unwrap_or_else(shared_data);
    let frames = camera_frames(&data);
    if frames.is_empty() {
        println!("SKIPPED: no KITTI camera frames under {}", data.display());
        return Ok(ExitCode::SUCCESS);
    }
    let nd = TraversableConfig::default();
    // The rows below vary the previous default ("base": density score, every seed, K = 3,
    // EM on every training sample, no colour cache) one option at a time.
    let d = previous_default();
    let mut variants: Vec<(String, TraversableConfig)> = ColourSpace::ALL
        .iter()
        .map(|&space| {
            (
                format!("{} default", space.name()),
                TraversableConfig { space, ..nd },
            )
        })
        .collect();
    variants.push(("rgb base".to_string(), d));
    let g = |f: fn(&mut crate::perception::camera::gmm::GmmConfig)| {
        let mut c = d.gmm;
        f(&mut c);
        c
    };
    let rgb: Vec<(&str, TraversableConfig)> = vec![
        (
            "no-connect",
            TraversableConfig {
                connect: false,
                ..d
            },
        ),
        (
            "sky-undecided",
            TraversableConfig {
                above_horizon: UNDECIDED,
                ..d
            },
        ),
        (
            "contrast",
            TraversableConfig {
                contrast: true,
                ..d
            },
        ),
        (
            "texture95",
            TraversableConfig {
                texture_quantile: 0.95,
                ..d
            },
        ),
        (
            "dark30",
            TraversableConfig {
                dark_undecided: 30,
                ..d
            },
        ),
        (
            "table",
            TraversableConfig {
                colour_table: true,
                ..d
            },
        ),
        (
            "em1024",
            TraversableConfig {
                gmm: g(|c| c.em_samples = 1024),
                ..d
            },
        ),
        (
            "veto-ln10",
            TraversableConfig {
                veto_margin: 10f32.ln(),
                ..d
            },
        ),
        (
            "open1",
            TraversableConfig {
                open_radius: 1,
                ..d
            },
        ),
        (
            "range-p1",
            TraversableConfig {
                seed_range_power: 1.0,
                ..d
            },
        ),
        (
            "range-p2",
            TraversableConfig {
                seed_range_power: 2.0,
                ..d
            },
        ),
        (
            "covfloor1e-4",
            TraversableConfig {
                gmm: g(|c| c.regularise = 1e-4),
                ..d
            },
        ),
        (
            "k4",
            TraversableConfig {
                gmm: g(|c| c.k_init = 4),
                ..d
            },
        ),
        (
            "accept05",
            TraversableConfig {
                accept_quantile: 0.05,
                ..d
            },
        ),
        (
            "scaled",
            TraversableConfig {
                scaled_score: true,
                ..d
            },
        ),
        (
            "scaled+k4",
            TraversableConfig {
                scaled_score: true,
                gmm: g(|c| c.k_init = 4),
                ..d
            },
        ),
        (
            "scaled+range-p1",
            TraversableConfig {
                scaled_score: true,
                seed_range_power: 1.0,
                ..d
            },
        ),
        (
            "scaled+accept05",
            TraversableConfig {
                scaled_score: true,
                accept_quantile: 0.05,
                ..d
            },
        ),
        (
            "scaled+k4+range-p1",
            TraversableConfig {
                scaled_score: true,
                seed_range_power: 1.0,
                gmm: g(|c| c.k_init = 4),
                ..d
            },
        ),
        (
            "scaled+range-p2",
            TraversableConfig {
                scaled_score: true,
                seed_range_power: 2.0,
                ..d
            },
        ),
        (
            "scaled+range-p1+table+em1024",
            TraversableConfig {
                scaled_score: true,
                seed_range_power: 1.0,
                colour_table: true,
                gmm: g(|c| c.em_samples = 1024),
                ..d
            },
        ),
        (
            "scaled+k4+range-p1+table+em1024",
            TraversableConfig {
                scaled_score: true,
                seed_range_power: 1.0,
                colour_table: true,
                gmm: g(|c| {
                    c.em_samples = 1024;
                    c.k_init = 4
                }),
                ..d
            },
        ),
        (
            "scaled+range-p1+table",
            TraversableConfig {
                scaled_score: true,
                seed_range_power: 1.0,
                colour_table: true,
                ..d
            },
        ),
        (
            "scaled+range-p1+em1024",
            TraversableConfig {
                scaled_score: true,
                seed_range_power: 1.0,
                gmm: g(|c| c.em_samples = 1024),
                ..d
            },
        ),
        (
            "fast: table+em1024",
            TraversableConfig {
                colour_table: true,
                gmm: g(|c| c.em_samples = 1024),
                ..d
            },
        ),
    ];
    variants.extend(rgb.into_iter().map(|(n, c)| (format!("rgb {n}"), c)));
    if let Some(runs) = a.bench {
        for (name, velo, image, calib) in &frames {
            let points = read_bin(velo, 1.0)?;
            let img = read_png(image)?;
            let camera = read_camera(calib, img.width, img.height)?;
            let (small, cam) = resample(&img, &camera, 640, 480)?;
            for (label, cfg) in bench_variants() {
                let label = format!("{name} {label}");
                bench_frame(&label, &points, &img, &camera, runs, a.laser_range, &cfg)?;
                bench_frame(&label, &points, &small, &cam, runs, a.laser_range, &cfg)?;
            }
        }
        return Ok(ExitCode::SUCCESS);
    }
    // Frame to frame: one model carried across the frames in order (a change of scene, so
    // the mixture should see new material), then each frame once more (should adapt only).
    {
        let cfg = TraversableConfig::default();
        let mut ws = Workspace::new(cfg.space);
        let order: Vec<usize> = (0..frames.len()).chain(0..frames.len()).collect();
        for (step, &i) in order.iter().enumerate() {
            let (name, velo, image, calib) = &frames[i];
            let points = read_bin(velo, 1.0)?;
            let img = read_png(image)?;
            let camera = read_camera(calib, img.width, img.height)?;
            let before = ws.model.gmm().components().len();
            let rep = run_frame(&mut ws, &points, &img, &camera, a.laser_range, &cfg)?;
            let st = ws.model.last_fit();
            let (ground, _) = independent_ground(&points, 40.0);
            let sc = score_mask(&points, &ground, &camera, &ws.mask, a.laser_range, 40.0);
            println!(
                "adapt step {step} frame {name}: components {before} -> {} novel_share {:.3} added {} dropped {} mean_log_lik {:.2} | balanced {:.3} decided {:.3}",
                rep.components, st.novel_share, st.added, st.dropped, st.mean_log_lik, sc.balanced(), sc.decided()
            );
        }
    }
    // scores[frame][variant]
    let mut scores: Vec<Vec<Score>> = Vec::new();
    // seeds_runs[frame][variant] = (balanced, decided) per sampler seed
    let mut seeds_runs: Vec<Vec<Vec<(f64, f64)>>> = Vec::new();
    for (name, velo, image, calib) in &frames {
        let points = read_bin(velo, 1.0)?;
        let img = read_png(image)?;
        let camera = read_camera(calib, img.width, img.height)?;
        let (ground, plane) = independent_ground(&points, 40.0);
        scores.push(Vec::new());
        seeds_runs.push(Vec::new());
        let g_plane = plane.map(|p| Plane {
            n: [p[0] as f32, p[1] as f32, p[2] as f32],
            d: p[3] as f32,
        });
        let rp = reprojection_error(
            &camera,
            points.iter().map(|p| [p.x, p.y, p.z]),
            &g_plane.unwrap_or(Plane::horizontal(-1.73)),
        );
        println!(
            "frame {name}: {}x{} points {} registration round trip: {} points, mean {:.2e} m max {:.2e} m, plane re-projection mean {:.2e} px max {:.2e} px",
            img.width, img.height, points.len(), rp.checked, rp.mean_point_m, rp.max_point_m, rp.mean_px, rp.max_px
        );
        for (vname, cfg) in &variants {
            let mut ws = Workspace::new(cfg.space);
            let rep = run_frame(&mut ws, &points, &img, &camera, a.laser_range, cfg)?;
            let s = score_mask(&points, &ground, &camera, &ws.mask, a.laser_range, 40.0);
            print_score(&format!("  {name} {vname:<32}"), &s);
            let _ = rep;
            // The same variant with other subsamples of the training pixels.
            let mut runs = vec![(s.balanced(), s.decided())];
            for seed in 1..a.seeds.max(1) as u64 {
                let c = TraversableConfig {
                    sample_seed: seed,
                    ..*cfg
                };
                let mut w2 = Workspace::new(c.space);
                run_frame(&mut w2, &points, &img, &camera, a.laser_range, &c)?;
                let s2 = score_mask(&points, &ground, &camera, &w2.mask, a.laser_range, 40.0);
                runs.push((s2.balanced(), s2.decided()));
            }
            if let Some(v) = seeds_runs.last_mut() {
                v.push(runs);
            }
            if let Some(dir) = &a.dump {
                if a.dump_all || vname == &variants[0].0 {
                    let o = overlay(&img, &ws.mask, &points, &ground, &camera, a.laser_range);
                    let file: String = vname
                        .chars()
                        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
                        .collect();
                    write_rgb_png(
                        &dir.join(format!("{name}_{file}_overlay.png")),
                        img.width,
                        img.height,
                        &o,
                    )?;
                }
            }
            if let Some(v) = scores.last_mut() {
                v.push(s);
            }
        }
    }
    // Summary per variant: each frame, the worse frame; then leave-one-frame-out: the variant
    // chosen on the other frames (best worse-frame balanced accuracy among those deciding at
    // least 0.70 there), scored on the frame left out.
    println!(
        "summary over {} sampler seeds (per frame: mean balanced [min-max] / mean decided; worse frame's mean balanced):",
        a.seeds.max(1)
    );
    let mean = |v: &[(f64, f64)], k: usize| {
        v.iter()
            .map(|r| if k == 0 { r.0 } else { r.1 })
            .sum::<f64>()
            / v.len().max(1) as f64
    };
    for (j, (vname, _)) in variants.iter().enumerate() {
        let per: Vec<String> = seeds_runs
            .iter()
            .map(|f| {
                let v = &f[j];
                let lo = v.iter().map(|r| r.0).fold(f64::INFINITY, f64::min);
                let hi = v.iter().map(|r| r.0).fold(f64::NEG_INFINITY, f64::max);
                format!("{:.3} [{lo:.3}-{hi:.3}] / {:.3}", mean(v, 0), mean(v, 1))
            })
            .collect();
        let worse = seeds_runs
            .iter()
            .map(|f| mean(&f[j], 0))
            .fold(f64::INFINITY, f64::min);
        println!("  {vname:<36} {} | worse {worse:.3}", per.join(" | "));
    }
    if frames.len() > 1 {
        for (k, (name, ..)) in frames.iter().enumerate() {
            let pick = (0..variants.len())
                .filter(|&j| {
                    seeds_runs
                        .iter()
                        .enumerate()
                        .all(|(i, f)| i == k || mean(&f[j], 1) >= 0.70)
                })
                .max_by(|&a, &b| {
                    let w = |j: usize| {
                        seeds_runs
                            .iter()
                            .enumerate()
                            .filter(|(i, _)| *i != k)
                            .map(|(_, f)| mean(&f[j], 0))
                            .fold(f64::INFINITY, f64::min)
                    };
                    w(a).total_cmp(&w(b)).then(b.cmp(&a))
                });
            if let Some(j) = pick {
                println!(
                    "leave-one-frame-out: held out {name}: chosen on the others `{}` -> {name} mean balanced {:.3} decided {:.3}",
                    variants[j].0,
                    mean(&seeds_runs[k][j], 0),
                    mean(&seeds_runs[k][j], 1)
                );
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
