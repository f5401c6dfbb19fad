//! `ugv-perception render DIR [--cycle K | --every N] --out FILE.png`: the top view of a
//! replayed cycle, drawn with the `png` encoder on a plain RGB raster — points (ground-level
//! dark, obstacles bright by height), the obstacles' boxes in their class colour with their
//! [Bel, Pl] interval as a bar (filled to Bel, outlined to Pl), the driving corridor ahead,
//! and the brake decision (corridor red while a brake is requested, green otherwise).
//!
//! Frame: x forward is up, y left is left; 20 px per metre; the vehicle's front bumper sits
//! at the bottom. Class colours: car red, pedestrian yellow, cyclist magenta, other vehicle
//! orange, rock grey, trunk brown, shrub green, water blue, other / undecided white.

use super::perception::Snapshot;
use super::{replay, Options};
use crate::wire::can::messages::{BrakeRequest, ObjectClass};
use anyhow::{bail, Context, Result};
use clap::Parser;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Which cycles to draw and where.
#[derive(Debug, Clone)]
pub struct RenderRequest {
    /// One cycle (1-based).
    pub cycle: Option<u64>,
    /// Every N-th cycle.
    pub every: Option<u64>,
    /// Output file (with `--every`, `-K` is inserted before the extension).
    pub out: PathBuf,
}

impl RenderRequest {
    /// Whether cycle `k` is drawn.
    pub fn wants(&self, k: u64) -> bool {
        self.cycle == Some(k) || self.every.is_some_and(|n| n > 0 && k.is_multiple_of(n))
    }

    /// File for cycle `k`.
    pub fn path_for(&self, k: u64) -> PathBuf {
        if self.every.is_none() {
            return self.out.clone();
        }
        let stem = self
            .out
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("cycle");
        let ext = self
            .out
            .extension()
            .and_then(|s| s.to_str())
            .unwrap_or("png");
        self.out.with_file_name(format!("{stem}-{k:04}.{ext}"))
    }
}

const W: usize = 480;
const H: usize = 560;
const PX_PER_M: f32 = 20.0;
const X0_M: f32 = 3.0; // vehicle-frame x at the bottom row

struct Canvas {
    px: Vec<u8>,
}

impl Canvas {
    fn new() -> Self {
        Self {
            px: vec![18; W * H * 3],
        }
    }

    fn put(&mut self, u: i32, v: i32, c: [u8; 3]) {
        if u >= 0 && v >= 0 && (u as usize) < W && (v as usize) < H {
            let i = (v as usize * W + u as usize) * 3;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }

    /// Pixel of a vehicle-frame point.
    fn at(x: f32, y: f32) -> (i32, i32) {
        let u = W as f32 / 2.0 - y * PX_PER_M;
        let v = H as f32 - (x - X0_M) * PX_PER_M;
        (u.round() as i32, v.round() as i32)
    }

    fn line(&mut self, a: (f32, f32), b: (f32, f32), c: [u8; 3]) {
        let (p, q) = (Self::at(a.0, a.1), Self::at(b.0, b.1));
        let n = (q.0 - p.0).abs().max((q.1 - p.1).abs()).max(1);
        for k in 0..=n {
            let t = k as f32 / n as f32;
            let u = p.0 as f32 + t * (q.0 - p.0) as f32;
            let v = p.1 as f32 + t * (q.1 - p.1) as f32;
            self.put(u.round() as i32, v.round() as i32, c);
        }
    }

    fn rect_px(&mut self, u0: i32, v0: i32, u1: i32, v1: i32, c: [u8; 3], fill: bool) {
        for v in v0..=v1 {
            for u in u0..=u1 {
                if fill || v == v0 || v == v1 || u == u0 || u == u1 {
                    self.put(u, v, c);
                }
            }
        }
    }
}

fn class_colour(c: ObjectClass) -> [u8; 3] {
    match c {
        ObjectClass::Car => [230, 60, 60],
        ObjectClass::Pedestrian => [250, 220, 40],
        ObjectClass::Cyclist => [220, 80, 220],
        ObjectClass::OtherVehicle => [250, 150, 40],
        ObjectClass::Rock => [160, 160, 160],
        ObjectClass::Trunk => [150, 100, 50],
        ObjectClass::Shrub => [60, 200, 80],
        ObjectClass::Water => [60, 140, 250],
        _ => [235, 235, 235],
    }
}

/// Draw `snap` (and the brake decision of the same cycle) into `path`.
///
/// # Errors
/// The file cannot be written.
pub fn top_view(
    path: &Path,
    snap: &Snapshot<'_>,
    brake: &BrakeRequest,
    _cycle: u64,
    _t_us: i64,
) -> Result<()> {
    let mut c = Canvas::new();
    // Grid every 5 m.
    for k in 0..=6 {
        let x = 5.0 * k as f32;
        c.line((x, -12.0), (x, 12.0), [45, 45, 45]);
    }
    for p in snap.points {
        let (u, v) = Canvas::at(p.x, p.y);
        let col = if p.z < 0.25 {
            [70, 90, 70]
        } else {
            let h = (p.z / 2.0).clamp(0.0, 1.0);
            [
                (150.0 + 100.0 * h) as u8,
                (150.0 + 100.0 * h) as u8,
                (160.0 + 90.0 * h) as u8,
            ]
        };
        c.put(u, v, col);
    }
    // Driving corridor: the vehicle's width plus margin, straight ahead.
    let cc = if brake.request {
        [240, 40, 40]
    } else {
        [40, 200, 90]
    };
    for y in [-1.2f32, 1.2] {
        c.line((X0_M, y), (X0_M + 27.0, y), cc);
    }
    for d in snap.detections {
        let col = class_colour(ObjectClass::from_raw(d.class));
        let (s, co) = d.yaw.sin_cos();
        let corner = |a: f32, b: f32| (d.x + co * a - s * b, d.y + s * a + co * b);
        let (l, w) = (d.length / 2.0, d.width / 2.0);
        let pts = [corner(l, w), corner(-l, w), corner(-l, -w), corner(l, -w)];
        for i in 0..4 {
            c.line(pts[i], pts[(i + 1) % 4], col);
        }
        // [Bel, Pl] bar beside the box: 40 px = 1.
        let (u, v) = Canvas::at(d.x, d.y - w);
        let (u0, v0) = (u + 4, v - 3);
        c.rect_px(u0, v0, u0 + 40, v0 + 5, [90, 90, 90], false);
        c.rect_px(
            u0,
            v0,
            u0 + (40.0 * d.pl.clamp(0.0, 1.0)) as i32,
            v0 + 5,
            col,
            false,
        );
        c.rect_px(
            u0,
            v0,
            u0 + (40.0 * d.bel.clamp(0.0, 1.0)) as i32,
            v0 + 5,
            col,
            true,
        );
    }
    // The vehicle's front at the bottom centre.
    let (u, v) = Canvas::at(X0_M, 0.0);
    c.rect_px(u - 18, v - 4, u + 18, v, [200, 200, 200], true);
    let f = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(f), W as u32, H as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut wr = enc.write_header()?;
    wr.write_image_data(&c.px)?;
    wr.finish()?;
    Ok(())
}

#[derive(Parser, Debug)]
#[command(
    name = "ugv-perception render",
    about = "Draw the top view of replayed cycles into PNG files"
)]
struct Args {
    /// Scenario folder.
    dir: PathBuf,
    /// The cycle to draw (1-based).
    #[arg(long, conflicts_with = "every")]
    cycle: Option<u64>,
    /// Draw every N-th cycle (FILE-K.png).
    #[arg(long)]
    every: Option<u64>,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
}

/// Entry point.
///
/// # Errors
/// As [`replay`]; neither `--cycle` nor `--every`.
pub fn main(args: &[String]) -> Result<ExitCode> {
    let a = match crate::tools::parse_args::<Args>("render", args) {
        Ok(a) => a,
        Err(code) => return Ok(code),
    };
    if a.cycle.is_none() && a.every.is_none() {
        bail!("give --cycle K or --every N");
    }
    let opts = Options {
        render: Some(RenderRequest {
            cycle: a.cycle,
            every: a.every,
            out: a.out,
        }),
        ..Options::default()
    };
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let s = replay(&a.dir, &opts, &mut out)?;
    use std::io::Write;
    writeln!(out, "{}", super::summary_line(&s))?;
    Ok(ExitCode::SUCCESS)
}
