//! `ugv-perception camera-eval DIR [--seed S] [--jitter J] [--fit-seed S --fit-jitter J] [--max-range M] [--min-belief B]`
//!
//! The camera evidence (paper 001 §3) on the simulator's camera frames. For each camera frame
//! of the scenario in `DIR` (its `manifest.toml`; the simulator is run open loop to know the
//! vehicle's pose and the objects at each frame's instant, and the frames it renders are
//! checked byte for byte against the committed `camera.ugvf`), every truth object within
//! `--max-range` of the camera is projected into the image (`evidence::box_rect`), its features
//! are measured as the vehicle would (`runtime::camera::object_features`; water as the water
//! rule measures a ground region, `runtime::camera::region_features`) and turned into the
//! camera's mass function (`fusion::camera::camera_mass`). Dry ground patches (2 m × 2 m on
//! the track, clear of every object) are measured as regions, as water false-alarm candidates.
//!
//! Reported, for the default breakpoints and for breakpoints fitted ([`fit`]) on the committed
//! scene or, with `--fit-seed` / `--fit-jitter`, on a scene rendered in memory (so the
//! committed scenario stays a test): the camera's decision per object class
//! (largest pignistic probability), and water detection (`Bel({water}) ≥ B`, the camera side of
//! `fusion::camera::water_obstacle`): recall over water views, false alarms over other
//! objects and ground patches. `--seed` changes the simulator's seed (sensor noise) and
//! `--jitter J` moves and resizes every object by a generator seeded with `J` — a second,
//! differently seeded scene for checking fitted breakpoints out of sample. Nothing is
//! written to disk.

use crate::fusion::camera::{
    camera_mass, ground_water_mass, CameraBpaConfig, CameraFeatures, OTHER, ROCK, SHRUB, TRUNK,
    WATER,
};
use crate::fusion::dst::singleton;
use crate::io::camera::{FileFrameSource, Frame, FrameSource, FrameStatus, Pacing};
use crate::perception::camera::evidence::box_rect;
use crate::perception::camera::registration::Camera;
use crate::perception::camera::traversable::RgbImage;
use crate::runtime::camera::{footprint, object_features, region_features};
use crate::tools::scenario::Manifest;
use crate::tools::sim::camera::yuyv_rgb;
use crate::tools::sim::session::{Event, Session};
use crate::tools::sim::world::Class;
use anyhow::{bail, Context};
use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser, Debug)]
#[command(
    name = "ugv-perception camera-eval",
    about = "Camera evidence (S/V, texture, outline) per object class on simulated frames"
)]
struct Args {
    /// Scenario folder (manifest.toml with a camera and a simulator scene).
    dir: PathBuf,
    /// Simulator seed instead of the manifest's (sensor noise).
    #[arg(long)]
    seed: Option<u64>,
    /// Move (±2.5 m along, ±1 m across) and resize (×0.8–1.25) every object with a generator
    /// seeded by J: a differently laid-out scene.
    #[arg(long)]
    jitter: Option<u64>,
    /// Fit the breakpoints on the scene with this simulator seed (rendered in memory) instead
    /// of the committed scene, so the committed scenario stays a test.
    #[arg(long)]
    fit_seed: Option<u64>,
    /// Jitter of the fitting scene (as `--jitter`).
    #[arg(long)]
    fit_jitter: Option<u64>,
    /// Objects farther than this from the camera are not measured (m).
    #[arg(long, default_value_t = 25.0)]
    max_range: f32,
    /// Bel({water}) at which the camera reports water.
    #[arg(long, default_value_t = 0.5)]
    min_belief: f64,
    /// Slope of the S = ray · V line of `sv_ratio`'s below-ray share.
    #[arg(long, default_value_t = 0.45)]
    sv_ray: f32,
}

/// Label of a measured patch: the five off-road classes, or dry ground.
const GROUND: u8 = 5;
const NAMES: [&str; 6] = ["rock", "trunk", "shrub", "water", "other", "ground"];

/// One measured patch.
#[derive(Debug, Clone, Copy)]
pub struct View {
    /// Truth label (rock 0, trunk 1, shrub 2, water 3, other 4, ground 5).
    pub label: u8,
    /// Camera-to-centre distance (m).
    pub range_m: f32,
    /// Pixels of the rectangle.
    pub pixels: u32,
    /// The features.
    pub features: CameraFeatures,
}

fn label_of(c: Class) -> u8 {
    match c {
        Class::Rock => ROCK,
        Class::Trunk => TRUNK,
        Class::Shrub => SHRUB,
        Class::Water => WATER,
        _ => OTHER,
    }
}

/// What one scene gave.
pub struct SceneViews {
    /// Camera frames measured.
    pub frames: u32,
    /// Frames identical to the committed `camera.ugvf` (checked only for the committed scene).
    pub identical: Option<(u32, u32)>,
    /// Every measured patch.
    pub views: Vec<View>,
}

/// Run the scenario of `m` open loop and measure every object and ground patch in every
/// camera frame.
///
/// # Errors
/// No camera or scene in the manifest; the committed frame file unreadable.
pub fn measure_scene(
    m: &Manifest,
    dir: Option<&std::path::Path>,
    jitter: Option<u64>,
    max_range: f32,
    ray: f32,
) -> anyhow::Result<SceneViews> {
    let Some(spec) = m.camera.clone() else {
        bail!("scenario {} has no camera", m.name);
    };
    let mut m = m.clone();
    if jitter.is_some() {
        m.jitter = jitter;
    }
    let m = &m;
    let mut s = Session::new(m)?;
    let (w, h) = (usize::from(spec.width), usize::from(spec.height));
    let f = (spec.width as f64 / 2.0) / ((spec.hfov_deg as f64).to_radians() / 2.0).tan();
    let mt = spec.mount;
    // The renderer's pixel (u, v) looks along ((u + 0.5) − w/2, (v + 0.5) − h/2) / f; the
    // registration puts pixel centres at integer coordinates.
    let cam = Camera::from_mount(
        f,
        f,
        w as f64 / 2.0 - 0.5,
        h as f64 / 2.0 - 0.5,
        [mt.x as f64, mt.y as f64, mt.z as f64],
        [mt.roll as f64, mt.pitch as f64, mt.yaw as f64],
        w as u32,
        h as u32,
    )
    .map_err(|e| anyhow::anyhow!("camera of {}: {e}", m.name))?;
    let mut recorded = match dir {
        Some(d) => Some(
            FileFrameSource::open(&d.join(&spec.file), Pacing::AsFastAsPossible, false)
                .map_err(|e| anyhow::anyhow!("{}: {e}", d.join(&spec.file).display()))?,
        ),
        None => None,
    };
    let mut slot = Box::new(Frame::new());
    let mut out = SceneViews {
        frames: 0,
        identical: recorded.as_ref().map(|_| (0, 0)),
        views: Vec::new(),
    };
    let mut rgb = vec![0u8; w * h * 3];
    let mut mask = vec![0u8; w * h];
    while let Some(ev) = s.next_event() {
        let Event::Camera { t_us, pixels, .. } = ev else {
            continue;
        };
        if let (Some(src), Some((same, total))) = (recorded.as_mut(), out.identical.as_mut()) {
            *total += 1;
            if let Ok(FrameStatus::Frame) = src.next_frame(&mut slot) {
                if slot.pixels() == pixels.as_slice() {
                    *same += 1;
                }
            }
        }
        out.frames += 1;
        for y in 0..h {
            for x in 0..w {
                rgb[(y * w + x) * 3..(y * w + x) * 3 + 3]
                    .copy_from_slice(&yuyv_rgb(&pixels, w, x, y));
            }
        }
        let img = RgbImage::new(&rgb, w, h).map_err(|e| anyhow::anyhow!("{e}"))?;
        let pose = s.vehicle.pose;
        let cam_range = |vx: f32, vy: f32| ((vx - mt.x).powi(2) + (vy - mt.y).powi(2)).sqrt();
        let truth = s.world.truth(t_us);
        for b in &truth {
            let (vx, vy) = pose.to_vehicle(b.x, b.y);
            let r = cam_range(vx, vy);
            if r.is_nan() || r > max_range || vx < mt.x {
                continue;
            }
            let height = b.height.max(0.05);
            let Some(rect) = box_rect(
                &cam,
                [vx, vy, b.z + height / 2.0],
                [b.length, b.width, height],
                b.yaw - pose.yaw,
            ) else {
                continue;
            };
            if rect.w < 2 || rect.h < 2 {
                continue;
            }
            out.views.push(View {
                label: label_of(b.class),
                range_m: r,
                pixels: (rect.w * rect.h) as u32,
                // Water as the water rule measures a region of the ground; the rest as
                // obstacles (`runtime::camera`).
                features: if b.class == Class::Water {
                    let (hx, hy) = (0.5 * b.length, 0.5 * b.width);
                    region_features(
                        &img,
                        &cam,
                        rect,
                        footprint([vx - hx, vx + hx, vy - hy, vy + hy]),
                        b.z,
                        &mut mask,
                        ray,
                    )
                } else {
                    object_features(&img, rect, &mut mask, ray)
                },
            });
        }
        // Dry ground: 2 m squares on the track ahead, 1 m clear of every object's footprint.
        for gx in [6.0f32, 10.0, 14.0, 18.0] {
            for gy in [-2.0f32, 0.0, 2.0] {
                let (sn, cs) = pose.yaw.sin_cos();
                let (wx, wy) = (pose.x + cs * gx - sn * gy, pose.y + sn * gx + cs * gy);
                let clear = truth.iter().all(|b| {
                    let reach = 0.5 * b.length.max(b.width) + 1.0 + 1.0;
                    (b.x - wx).abs() > reach || (b.y - wy).abs() > reach
                });
                if !clear {
                    continue;
                }
                let z = s.world.ground.height(wx, wy);
                let Some(rect) = box_rect(&cam, [gx, gy, z + 0.025], [2.0, 2.0, 0.05], 0.0) else {
                    continue;
                };
                if rect.w < 2 || rect.h < 2 {
                    continue;
                }
                out.views.push(View {
                    label: GROUND,
                    range_m: cam_range(gx, gy),
                    pixels: (rect.w * rect.h) as u32,
                    features: region_features(
                        &img,
                        &cam,
                        rect,
                        footprint([gx - 1.0, gx + 1.0, gy - 1.0, gy + 1.0]),
                        z,
                        &mut mask,
                        ray,
                    ),
                });
            }
        }
    }
    Ok(out)
}

/// The `q` quantile (0–1) of `v` (NaN when empty).
fn quantile(mut v: Vec<f32>, q: f32) -> f32 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return f32::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[((q.clamp(0.0, 1.0) * (v.len() - 1) as f32).round() as usize).min(v.len() - 1)]
}

fn feature_values(
    views: &[View],
    pick: impl Fn(&View) -> bool,
    f: fn(&CameraFeatures) -> Option<f32>,
) -> Vec<f32> {
    views
        .iter()
        .filter(|v| pick(v))
        .filter_map(|v| f(&v.features))
        .collect()
}

/// A ramp `[a, b]` from class quantiles, kept ordered as the default's (`rising`: zero at
/// `a`, full at `b` with `a < b`; falling: full at `a`, zero at `b`, `a < b`), `fallback` when
/// a class has no values.
fn ramp(a: f32, b: f32, fallback: [f32; 2]) -> [f32; 2] {
    if !(a.is_finite() && b.is_finite()) {
        return fallback;
    }
    if a < b {
        [a, b]
    } else {
        // Overlapping classes: a narrow ramp at the midpoint.
        let m = 0.5 * (a + b);
        let e = 0.05 * m.abs().max(0.01);
        [m - e, m + e]
    }
}

/// Breakpoints from one scene's views: each ramp runs from the 90 % quantile of the classes
/// a feature should not support to the median (S/V: 90 % / 10 %) of the class it supports.
pub fn fit(views: &[View]) -> CameraBpaConfig {
    let d = CameraBpaConfig::default();
    let sv = |f: &CameraFeatures| f.sv_ratio;
    let con = |f: &CameraFeatures| f.glcm_contrast;
    let turn = |f: &CameraFeatures| f.excess_turn;
    let par = |f: &CameraFeatures| f.parallel_share;
    let val = |f: &CameraFeatures| f.value;
    let is = |l: u8| move |v: &View| v.label == l;
    let not = |l: u8| move |v: &View| v.label != l && v.label != GROUND;
    // S/V: full water support below the water views' 90 % quantile, none above the 10 %
    // quantile of everything else (objects and dry ground).
    let sv_water = ramp(
        quantile(feature_values(views, is(WATER), sv), 0.9),
        quantile(feature_values(views, |v| v.label != WATER, sv), 0.1),
        d.sv_water,
    );
    let smooth_cls = |v: &View| v.label == WATER || v.label == ROCK;
    let smooth = ramp(
        quantile(feature_values(views, smooth_cls, con), 0.5),
        quantile(feature_values(views, is(SHRUB), con), 0.1),
        d.smooth,
    );
    let rough = ramp(
        quantile(feature_values(views, not(SHRUB), con), 0.9),
        quantile(feature_values(views, is(SHRUB), con), 0.5),
        d.rough,
    );
    let irregular = ramp(
        quantile(feature_values(views, not(SHRUB), turn), 0.9),
        quantile(feature_values(views, is(SHRUB), turn), 0.5),
        d.irregular,
    );
    let parallel = ramp(
        quantile(feature_values(views, not(TRUNK), par), 0.9),
        quantile(feature_values(views, is(TRUNK), par), 0.5),
        d.parallel,
    );
    // Value: no water support below the 90 % quantile of everything else, full at the
    // water views' median.
    let water_value = ramp(
        quantile(feature_values(views, |v| v.label != WATER, val), 0.9),
        quantile(feature_values(views, is(WATER), val), 0.5),
        d.water_value,
    );
    CameraBpaConfig {
        sv_water,
        water_value,
        smooth,
        rough,
        irregular,
        parallel,
        ..d
    }
}

/// The camera's decisions on `views` with `cfg`: (confusion[label][decision], water
/// detections per label).
pub fn decide(
    views: &[View],
    cfg: &CameraBpaConfig,
    min_belief: f64,
) -> ([[u32; 6]; 6], [u32; 6], [u32; 6]) {
    let mut conf = [[0u32; 6]; 6];
    let mut water = [0u32; 6];
    let mut total = [0u32; 6];
    for v in views {
        let l = v.label as usize;
        total[l] += 1;
        // Water and the dry-ground squares are measured as the water rule measures a region
        // of ground without laser returns (`ground_water_mass`); the rest as obstacles.
        let mass = if v.label == WATER || v.label == GROUND {
            ground_water_mass(&v.features, cfg)
        } else {
            camera_mass(&v.features, cfg)
        };
        let Ok(m) = mass else {
            conf[l][5] += 1;
            continue;
        };
        // Vacuous: no decision (column 5 = "none").
        let dec = if m.focal().count() <= 1 {
            5
        } else {
            (0..5u8)
                .max_by(|&a, &b| m.betp(a).total_cmp(&m.betp(b)).then(b.cmp(&a)))
                .map_or(5, usize::from)
        };
        conf[l][dec] += 1;
        if m.bel(singleton(WATER)) >= min_belief {
            water[l] += 1;
        }
    }
    (conf, water, total)
}

fn report(tag: &str, views: &[View], cfg: &CameraBpaConfig, min_belief: f64) {
    let (conf, water, total) = decide(views, cfg, min_belief);
    for l in 0..6 {
        if total[l] == 0 {
            continue;
        }
        let row: Vec<String> = (0..6)
            .map(|d| format!("{} {}", if d == 5 { "none" } else { NAMES[d] }, conf[l][d]))
            .collect();
        let correct = if l < 5 {
            format!(" correct {:.3}", conf[l][l] as f64 / total[l] as f64)
        } else {
            String::new()
        };
        println!(
            "{tag} class {:<6} views {:>3} | decided {}{correct}",
            NAMES[l],
            total[l],
            row.join(" ")
        );
    }
    let objects_fa: u32 = (0..5)
        .filter(|&l| l != WATER as usize)
        .map(|l| water[l])
        .sum();
    let objects_n: u32 = (0..5)
        .filter(|&l| l != WATER as usize)
        .map(|l| total[l])
        .sum();
    let w = WATER as usize;
    let g = GROUND as usize;
    println!(
        "{tag} water: recall {}/{} = {:.3} | false alarms: objects {}/{} ground {}/{} = {:.3}",
        water[w],
        total[w],
        water[w] as f64 / total[w].max(1) as f64,
        objects_fa,
        objects_n,
        water[g],
        total[g],
        (objects_fa + water[g]) as f64 / (objects_n + total[g]).max(1) as f64
    );
}

fn print_features(views: &[View]) {
    for l in 0..6u8 {
        let vs: Vec<View> = views.iter().copied().filter(|v| v.label == l).collect();
        if vs.is_empty() {
            continue;
        }
        let q = |f: fn(&CameraFeatures) -> Option<f32>| {
            let v = feature_values(&vs, |_| true, f);
            format!(
                "{:.2} [{:.2}-{:.2}]",
                quantile(v.clone(), 0.5),
                quantile(v.clone(), 0.1),
                quantile(v, 0.9)
            )
        };
        let px = quantile(vs.iter().map(|v| v.pixels as f32).collect(), 0.5);
        let rg = quantile(vs.iter().map(|v| v.range_m).collect(), 0.5);
        println!(
            "features {:<6} views {:>3} median px {px:.0} range {rg:.1} m | sv {} value {} contrast {} turn {} parallel {} (median [10%-90%])",
            NAMES[l as usize],
            vs.len(),
            q(|f| f.sv_ratio),
            q(|f| f.value),
            q(|f| f.glcm_contrast),
            q(|f| f.excess_turn),
            q(|f| f.parallel_share),
        );
    }
}

fn fmt_cfg(c: &CameraBpaConfig) -> String {
    format!(
        "sv_water [{:.3}, {:.3}] water_value [{:.3}, {:.3}] smooth [{:.2}, {:.2}] rough [{:.2}, {:.2}] irregular [{:.3}, {:.3}] parallel [{:.3}, {:.3}]",
        c.sv_water[0],
        c.sv_water[1],
        c.water_value[0],
        c.water_value[1],
        c.smooth[0],
        c.smooth[1],
        c.rough[0],
        c.rough[1],
        c.irregular[0],
        c.irregular[1],
        c.parallel[0],
        c.parallel[1]
    )
}

/// Entry point of `camera-eval`.
///
/// # Errors
/// Unreadable manifest or frame file, a scenario without camera or scene.
pub fn main(args: &[String]) -> anyhow::Result<ExitCode> {
    let a: Args = match crate::tools::parse_args("ugv-perception camera-eval", args) {
        Ok(a) => a,
        Err(code) => return Ok(code),
    };
    let text = std::fs::read_to_string(a.dir.join("manifest.toml"))
        .with_context(|| format!("reading {}", a.dir.join("manifest.toml").display()))?;
    let committed = Manifest::parse(&text)?;
    let base = measure_scene(&committed, Some(&a.dir), None, a.max_range, a.sv_ray)?;
    // Breakpoints fitted on the committed scene, or on the scene `--fit-seed / --fit-jitter`.
    let fit_other = a.fit_seed.is_some() || a.fit_jitter.is_some();
    let fit_tag = if fit_other {
        format!(
            "seed {} jitter {}",
            a.fit_seed.unwrap_or(committed.seed),
            a.fit_jitter.map_or("none".to_string(), |j| j.to_string())
        )
    } else {
        "the committed scene".to_string()
    };
    let fitted = if fit_other {
        let mut m = committed.clone();
        if let Some(s) = a.fit_seed {
            m.seed = s;
        }
        fit(&measure_scene(&m, None, a.fit_jitter, a.max_range, a.sv_ray)?.views)
    } else {
        fit(&base.views)
    };
    let modified = a.seed.is_some() || a.jitter.is_some();
    let scene = if modified {
        let mut m = committed.clone();
        if let Some(s) = a.seed {
            m.seed = s;
        }
        measure_scene(&m, None, a.jitter, a.max_range, a.sv_ray)?
    } else {
        base
    };
    let what = if modified {
        format!(
            "seed {} jitter {}",
            a.seed.unwrap_or(committed.seed),
            a.jitter.map_or("none".to_string(), |j| j.to_string())
        )
    } else {
        format!("committed (seed {})", committed.seed)
    };
    println!(
        "camera-eval {}: scene {what}: frames {} views {}{}",
        committed.name,
        scene.frames,
        scene.views.len(),
        match scene.identical {
            Some((same, n)) => format!(" | rendered frames identical to camera.ugvf: {same}/{n}"),
            None => String::new(),
        }
    );
    print_features(&scene.views);
    let d = CameraBpaConfig::default();
    println!("breakpoints default: {}", fmt_cfg(&d));
    report("default", &scene.views, &d, a.min_belief);
    println!(
        "breakpoints fitted on {fit_tag}{}: {}",
        if !modified && !fit_other {
            " (in sample here)"
        } else {
            ""
        },
        fmt_cfg(&fitted)
    );
    report("fitted", &scene.views, &fitted, a.min_belief);
    Ok(ExitCode::SUCCESS)
}
