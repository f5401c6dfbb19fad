//! `ugv-perception eval --proxy N`: a larger proxy for the hidden frames' pedestrian failures,
//! composed from real points.
//!
//! Each case takes one real dev frame (the *host*), one real pedestrian cut-out (LiDARNet's
//! HDL-32E objects, metres = 0.2 × its unit, its y axis up; and the labelled pedestrians of
//! the dev frames themselves) and places the pedestrian on the host's ground:
//! - **beside a neighbour**: a labelled car of the host frame (scored, ≥ 20 points), or an
//!   unlabelled structure the reference detector keeps there (walls, hedges, poles, bushes,
//!   signs: a kept obstacle matching no label and lying in no labelled box), on its left or
//!   right as seen from the sensor or in front of it, with a gap of 0.2–1.5 m between the
//!   neighbour's box and the pedestrian's nearest point (the gap reported is the one
//!   measured after placement, to that box or to the nearest obstacle point of the host,
//!   whichever is nearer: another piece of a wall, a second car);
//! - **alone** (`free`): on open ground with no obstacle point within 2 m, the control that
//!   separates the losses to range from the losses to merging.
//!
//! The cut-out is turned about the sensor to its new bearing (so the sensor still sees the
//! same side of the body) and moved along its bearing to the new range, which is never
//! nearer than 0.95 × its recorded range (points cannot be invented). It is then re-sampled
//! on the host sensor's angular grid (one return per cell of elevation × azimuth, the
//! nearest; HDL-64E 0.42° × 0.17° for KITTI and SemanticKITTI, VLP-32C 0.33° × 0.2° for
//! Argoverse 2; `--keep-rings K` multiplies the elevation step by K as it thins the host),
//! with a random phase of that grid. Where a cell holds both, the nearer surface wins: host
//! points the pedestrian shadows are removed, and pedestrian returns behind host points
//! (more than 0.3 m nearer) are dropped. The ground must be flat under it (the reference
//! detector's ground heights within 0.5 m of its centre spread at most 0.15 m), and no
//! obstacle point may lie within 0.15 m of its points. A case is kept only when the
//! pedestrian, and a car neighbour, still hold ≥ 20 points (the hidden sets' rule).
//!
//! The cases are drawn with a seeded generator and the *reference* detector
//! ([`reference_config`]: the given ROI and cell, the element and coarse split pinned, no
//! person pass, no classifier: no box is completed by class), so every variant under test
//! sees the same cases, and retrained blobs do not move them; `eval`'s ablation flags change
//! only the detector that is scored.
//!
//! Scored per case: the pedestrian found (a kept obstacle within 1 m of its centre; greedy
//! one-to-one matching with the neighbour, as `eval`), the neighbour found (car: its label's
//! gate; structure: max(1 m, half its longer side) from the reference obstacle's centre),
//! detections in the frame, and where a missed pedestrian was lost (`eval`'s stages).
//! Reported per variant, pooled and by host data set, range bin, gap bin, neighbour kind and
//! cut-out source.
//!
//! How it differs from the hidden sets: the hosts are the dev frames (two sensors, two
//! cities); the pedestrians are single cut-outs (no groups, no cyclists), mostly from one
//! sensor (LiDARNet's HDL-32E, 2–10 m away when recorded), so near the sensor a moved
//! cut-out is sparser than the host sensor would see it (its own 1.33° beam spacing shrinks
//! only with the move); the ground is the host's where it is flat, never slopes or kerbs;
//! there is no motion blur, no mixed pixels at the body's edge, and no second return.

use super::dataset::{self, Class, Labelled, LabelledFrame};
use super::eval::{match_objects, miss_stage, miss_stage_of, MISS_STAGES};
use super::proxy_sensor::{self, TargetPose, MIX_SENSORS, TARGET_SENSORS};
use crate::fusion::classify::Classifier;
use crate::perception::detect::{DetectConfig, Detector, DetectorStorage, Obstacle};
use crate::point::Point;
use anyhow::bail;
use std::collections::BTreeMap;
use std::path::Path;

/// Points a pedestrian cut-out needs to be used.
const MIN_SOURCE_POINTS: usize = 40;
/// Points the inserted pedestrian (and a car neighbour) keeps, else the case is not drawn.
pub const MIN_CASE_POINTS: usize = 20;
/// Range bins (m) of the report: lower edges, the last one ends at 30 m.
pub const RANGE_BINS: [f32; 5] = [5.0, 10.0, 15.0, 20.0, 30.0];
/// Gap bins (m) of the report, lower edges; the last one ends at 1.5 m. Alone cases are
/// their own bin.
pub const GAP_BINS: [f32; 4] = [0.2, 0.5, 1.0, 1.5];

/// One pedestrian cut-out, its feet at z = 0.
#[derive(Debug, Clone)]
pub struct PedSource {
    /// `lidarnet/<id>` or `<data set>/<frame>@(x, y)`.
    pub name: String,
    /// `lidarnet` or `dev`.
    pub kind: &'static str,
    /// Points (x, y as recorded, z above the feet).
    pub points: Vec<Point>,
    /// Centre of the body in the ground plane as recorded.
    pub centre: [f32; 2],
    /// Height of its highest return above the feet (m).
    pub height: f32,
    /// Its coarsest vertical sampling ([`proxy_sensor::level_spacing`], m).
    pub level_spacing: f32,
}

impl PedSource {
    fn range(&self) -> f32 {
        self.centre[0].hypot(self.centre[1])
    }
}

/// The LiDARNet pedestrians: `object,label,complexity,x,y,z`, y up, unit 0.2 m. Kept: at least
/// 40 points, 1.2–2.0 m tall, footprint at most 1 m × 1 m (some cut-outs hold more than one
/// body or a pole).
///
/// # Errors
/// Unreadable file or a malformed line (with its number).
pub fn load_lidarnet_peds(csv: &Path) -> anyhow::Result<Vec<PedSource>> {
    let mut out = Vec::new();
    for (id, (label, pts)) in dataset::lidarnet_objects(csv)? {
        if label != "pedestrian" {
            continue;
        }
        if let Some(p) = ped_from_points(format!("lidarnet/{id}"), "lidarnet", pts, None) {
            out.push(p);
        }
    }
    Ok(out)
}

/// A cut-out from its points: feet at the lowest point (or `floor`), centre the mean in
/// the ground plane; `None` when it fails the shape tests of [`load_lidarnet_peds`].
fn ped_from_points(
    name: String,
    kind: &'static str,
    mut pts: Vec<Point>,
    floor: Option<f32>,
) -> Option<PedSource> {
    if pts.len() < MIN_SOURCE_POINTS {
        return None;
    }
    let lo = floor.unwrap_or_else(|| pts.iter().map(|p| p.z).fold(f32::INFINITY, f32::min));
    let hi = pts.iter().map(|p| p.z).fold(f32::NEG_INFINITY, f32::max);
    let (mut x0, mut x1, mut y0, mut y1) = (
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::INFINITY,
        f32::NEG_INFINITY,
    );
    let (mut sx, mut sy) = (0.0f32, 0.0f32);
    for p in &pts {
        x0 = x0.min(p.x);
        x1 = x1.max(p.x);
        y0 = y0.min(p.y);
        y1 = y1.max(p.y);
        sx += p.x;
        sy += p.y;
    }
    let height = hi - lo;
    if !(1.2..=2.0).contains(&height) || x1 - x0 > 1.0 || y1 - y0 > 1.0 {
        return None;
    }
    let n = pts.len() as f32;
    pts.iter_mut().for_each(|p| p.z -= lo);
    let level_spacing = proxy_sensor::level_spacing(&pts);
    Some(PedSource {
        name,
        kind,
        points: pts,
        centre: [sx / n, sy / n],
        height,
        level_spacing,
    })
}

/// The labelled pedestrians of the dev frames with at least 40 points: the points in the
/// box (grown by 0.1 m in the ground plane) more than 5 cm above its bottom (the ground
/// under the feet stays in the host).
pub fn dev_peds(frames: &[LabelledFrame]) -> Vec<PedSource> {
    let mut out = Vec::new();
    for f in frames {
        for l in f.labels.iter().filter(|l| l.class == Class::Pedestrian) {
            let bottom = l.center[2] - 0.5 * l.size[2];
            let grown = Labelled {
                size: [l.size[0] + 0.2, l.size[1] + 0.2, l.size[2] + 0.2],
                ..*l
            };
            let pts: Vec<Point> = f
                .points
                .iter()
                .filter(|p| p.is_finite() && p.z > bottom + 0.05 && grown.contains(p))
                .copied()
                .collect();
            let name = format!(
                "{}/{}@({:.1}, {:.1})",
                f.source, f.name, l.center[0], l.center[1]
            );
            if let Some(mut p) = ped_from_points(name, "dev", pts, Some(bottom)) {
                p.centre = [l.center[0], l.center[1]];
                out.push(p);
            }
        }
    }
    out
}

/// The host sensor's angular grid (degrees: elevation step, azimuth step) and its height in
/// the frame (m), per data set.
pub fn host_sensor(source: &str) -> (f32, f32, f32) {
    match source {
        // Two VLP-32C on the roof, ego frame.
        "argoverse2" => (0.33, 0.2, 1.9),
        // HDL-64E, sensor frame.
        _ => (0.42, 0.17, 0.0),
    }
}

/// The host sensor's height above the ground under it (m), per data set (KITTI and
/// SemanticKITTI: 1.73 m, sensor frame; Argoverse 2: 1.9 m, ego frame with the ground near
/// 0): where a far proxy's target sensor stands is measured from that ground.
pub fn host_mount(source: &str) -> f32 {
    match source {
        "argoverse2" => 1.9,
        _ => 1.73,
    }
}

/// What the pedestrian stands beside.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Neighbour {
    /// A labelled car of the host frame.
    Car(Labelled),
    /// An unlabelled structure the reference detector keeps (its box as a label).
    Structure(Labelled),
    /// Nothing within 2 m.
    Alone,
    /// A second pedestrian (`--proxy-beside person`: a group of two on open ground): its
    /// box and where its cut-out stands.
    Person(Labelled, Companion),
}

/// The second pedestrian of a group: its cut-out, turned by `rot` about the sensor and
/// moved `shift` along its new bearing, on the first one's ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Companion {
    /// Cut-out index.
    pub ped: usize,
    /// Rotation about the sensor (rad).
    pub rot: f32,
    /// Shift along the new bearing (m).
    pub shift: f32,
}

/// The neighbour kind `--proxy-beside` asks for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Beside {
    /// A labelled car of the host frame.
    Car,
    /// An unlabelled structure.
    Structure,
    /// Nothing within 2 m.
    Alone,
    /// A second pedestrian (a group of two).
    Person,
}

impl Beside {
    /// From its name (`car`, `structure`, `alone`, `person`).
    pub fn parse(name: &str) -> Option<Beside> {
        match name {
            "car" => Some(Beside::Car),
            "structure" => Some(Beside::Structure),
            "alone" => Some(Beside::Alone),
            "person" => Some(Beside::Person),
            _ => None,
        }
    }
}

/// The side of the neighbour a pedestrian is placed on (`--proxy-side`): left or right as
/// seen from the sensor, in front (nearer the sensor), behind (farther: the neighbour hides
/// part of the body).
pub const SIDES: [&str; 4] = ["left", "right", "front", "behind"];

impl Neighbour {
    /// Report name.
    pub fn kind(&self) -> &'static str {
        match self {
            Neighbour::Car(_) => "car",
            Neighbour::Structure(_) => "structure",
            Neighbour::Alone => "alone",
            Neighbour::Person(..) => "person",
        }
    }

    fn label(&self) -> Option<Labelled> {
        match self {
            Neighbour::Car(l) | Neighbour::Structure(l) | Neighbour::Person(l, _) => Some(*l),
            Neighbour::Alone => None,
        }
    }
}

/// One drawn case: everything needed to rebuild its points.
#[derive(Debug, Clone)]
pub struct Case {
    /// Host frame index.
    pub frame: usize,
    /// Cut-out index.
    pub ped: usize,
    /// Beside what.
    pub neighbour: Neighbour,
    /// Rotation about the sensor (rad), then shift along the new bearing (m).
    pub rot: f32,
    /// Shift along the new bearing (m).
    pub shift: f32,
    /// Ground height under it (m).
    pub ground_z: f32,
    /// Phase of the sampling grid (in steps).
    pub phase: [f32; 2],
    /// Measured gap (m; 0 when alone): from the body's nearest point to the neighbour's box
    /// or to the nearest obstacle point of the host, whichever is nearer.
    pub gap: f32,
    /// Range of its centre (m).
    pub range: f32,
    /// The pedestrian as a label (centre, extent).
    pub label: Labelled,
    /// The sensor the case is re-sampled as (`--proxy-sensor`); `None`: the host's.
    pub target: Option<TargetPose>,
}

/// A host frame with its points' angles from the sensor (degrees: azimuth, elevation; and
/// the horizontal range).
struct Host {
    angles: Vec<[f32; 3]>,
    steps: (f32, f32),
    sensor_z: f32,
    /// Height of the ground under the sensor (m).
    ground_z: f32,
}

fn host_angles(f: &LabelledFrame, sensor_z: f32) -> Vec<[f32; 3]> {
    f.points
        .iter()
        .map(|p| {
            let d = p.x.hypot(p.y);
            [
                p.y.atan2(p.x).to_degrees(),
                (p.z - sensor_z).atan2(d).to_degrees(),
                d,
            ]
        })
        .collect()
}

/// SplitMix64: seeded, deterministic.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn unit(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }
}

/// The cut-out's points turned by `rot` about the sensor, moved `shift` along the new
/// bearing of its centre, feet at `ground_z`.
fn place(src: &PedSource, rot: f32, shift: f32, ground_z: f32) -> Vec<Point> {
    let (s, c) = rot.sin_cos();
    let (cx, cy) = (
        c * src.centre[0] - s * src.centre[1],
        s * src.centre[0] + c * src.centre[1],
    );
    let r = cx.hypot(cy).max(1e-3);
    let (ux, uy) = (cx / r, cy / r);
    src.points
        .iter()
        .map(|p| {
            Point::new(
                c * p.x - s * p.y + shift * ux,
                s * p.x + c * p.y + shift * uy,
                p.z + ground_z,
                p.reflectance,
            )
        })
        .collect()
}

/// Signed distance (m) from `(x, y)` to the outline of box `l` (negative inside).
fn box_distance(l: &Labelled, x: f32, y: f32) -> f32 {
    let (s, c) = l.yaw.sin_cos();
    let (dx, dy) = (x - l.center[0], y - l.center[1]);
    let u = (dx * c + dy * s).abs() - 0.5 * l.size[0];
    let v = (-dx * s + dy * c).abs() - 0.5 * l.size[1];
    if u <= 0.0 && v <= 0.0 {
        u.max(v)
    } else {
        u.max(0.0).hypot(v.max(0.0))
    }
}

/// The case's points: the host's (minus the shadowed ones) then the pedestrian's returns
/// (and a companion's) on the host grid. Also the number of pedestrian returns kept.
fn build(
    case: &Case,
    frame: &LabelledFrame,
    host: &Host,
    peds: &[PedSource],
) -> (Vec<Point>, usize) {
    let src = &peds[case.ped];
    let mut placed = place(src, case.rot, case.shift, case.ground_z);
    let mut half_gap = ped_half_gap(src);
    if let Neighbour::Person(_, c) = case.neighbour {
        let other = &peds[c.ped];
        placed.extend(place(other, c.rot, c.shift, case.ground_z));
        half_gap = half_gap.min(ped_half_gap(other));
    }
    if let Some(pose) = &case.target {
        return proxy_sensor::resample(
            &frame.points,
            0.5 * host.steps.0,
            Some((&placed, half_gap)),
            pose,
        );
    }
    let (el_step, az_step) = host.steps;
    let key = |az: f32, el: f32| {
        (
            (el / el_step + case.phase[0]).floor() as i64,
            (az / az_step + case.phase[1]).floor() as i64,
        )
    };
    // One return per cell, the nearest (BTreeMap: the order of the points is deterministic).
    let mut cells: BTreeMap<(i64, i64), (f32, Point, bool)> = BTreeMap::new();
    let (mut a_lo, mut a_hi) = (f32::INFINITY, f32::NEG_INFINITY);
    let az0 = case.label.center[1]
        .atan2(case.label.center[0])
        .to_degrees();
    for p in &placed {
        let d = p.x.hypot(p.y);
        let az = p.y.atan2(p.x).to_degrees();
        let el = (p.z - host.sensor_z).atan2(d).to_degrees();
        let rel = wrap_deg(az - az0);
        a_lo = a_lo.min(rel);
        a_hi = a_hi.max(rel);
        let e = cells.entry(key(az, el)).or_insert((d, *p, true));
        if d < e.0 {
            *e = (d, *p, true);
        }
    }
    // The silhouette: per elevation row, the azimuth cells between the body's outermost
    // returns and the nearest range in the row; rows between the lowest and the highest
    // without a return take the row below (a sparse cut-out leaves holes the body has not).
    let mut rows: BTreeMap<i64, (i64, i64, f32)> = BTreeMap::new();
    for (&(i, j), &(d, _, _)) in &cells {
        let e = rows.entry(i).or_insert((j, j, d));
        *e = (e.0.min(j), e.1.max(j), e.2.min(d));
    }
    if let (Some((&lo, _)), Some((&hi, _))) = (rows.first_key_value(), rows.last_key_value()) {
        let mut last = rows[&lo];
        for i in lo..=hi {
            match rows.get(&i) {
                Some(r) => last = *r,
                None => {
                    rows.insert(i, last);
                }
            }
        }
    }
    let margin = 2.0 * az_step;
    let mut out = Vec::with_capacity(frame.points.len() + cells.len());
    for (p, a) in frame.points.iter().zip(&host.angles) {
        let rel = wrap_deg(a[0] - az0);
        if rel >= a_lo - margin && rel <= a_hi + margin {
            let k = key(a[0], a[1]);
            if let Some(&(j0, j1, d)) = rows.get(&k.0) {
                if (j0..=j1).contains(&k.1) && a[2] > d + 0.1 {
                    continue; // shadowed by the pedestrian
                }
            }
            if let Some(e) = cells.get_mut(&k) {
                if a[2] < e.0 - 0.3 {
                    e.2 = false; // the host surface hides this return
                }
            }
        }
        out.push(*p);
    }
    let mut kept = 0;
    for (_, p, visible) in cells.into_values() {
        if visible {
            out.push(p);
            kept += 1;
        }
    }
    (out, kept)
}

/// How far (m) a cut-out point may be moved onto a target's ring: half its level spacing,
/// at least 1.5 cm (points within 3 cm are one level).
fn ped_half_gap(src: &PedSource) -> f32 {
    0.5 * src.level_spacing.max(0.03)
}

fn wrap_deg(a: f32) -> f32 {
    (a + 540.0).rem_euclid(360.0) - 180.0
}

/// Counts of one group of cases.
#[derive(Debug, Default, Clone)]
pub struct ProxyScore {
    /// Cases.
    pub cases: usize,
    /// Pedestrian found.
    pub ped: usize,
    /// Cases with a neighbour.
    pub with_neighbour: usize,
    /// Neighbour found.
    pub neighbour: usize,
    /// Both found (by distinct obstacles).
    pub both: usize,
    /// Kept obstacles summed over the cases.
    pub kept: usize,
    /// Kept obstacles minus those of the host frame alone, summed.
    pub added: i64,
    /// Kept obstacles centred in the pedestrian's box grown by 0.3 m, summed over the cases
    /// with one or more.
    pub on_ped: usize,
    /// Cases with one or more.
    pub ped_hit: usize,
    /// Missed pedestrians by the stage that lost them.
    pub lost_at: [usize; MISS_STAGES.len()],
    /// Found pedestrians by the urban class their obstacle was given ([`CALLED`]).
    pub called: [usize; CALLED.len()],
}

/// The classes a found pedestrian's obstacle can be given (urban profile order, then no
/// decision).
pub const CALLED: [&str; 6] = [
    "car",
    "pedestrian",
    "cyclist",
    "other_vehicle",
    "other",
    "unknown",
];

impl ProxyScore {
    fn add(&mut self, o: &CaseResult) {
        self.cases += 1;
        self.ped += o.ped as usize;
        self.with_neighbour += o.has_neighbour as usize;
        self.neighbour += o.neighbour as usize;
        self.both += (o.ped && o.neighbour) as usize;
        self.kept += o.kept;
        self.added += o.added;
        self.on_ped += o.on_ped;
        self.ped_hit += (o.on_ped > 0) as usize;
        if let Some(s) = o.lost_at {
            self.lost_at[s] += 1;
        }
        if let Some(c) = o.called {
            self.called[c] += 1;
        }
    }
}

/// The outcome of one case for one variant.
#[derive(Debug, Clone, Copy)]
pub struct CaseResult {
    ped: bool,
    has_neighbour: bool,
    neighbour: bool,
    kept: usize,
    added: i64,
    on_ped: usize,
    lost_at: Option<usize>,
    /// The found pedestrian's class ([`CALLED`] index).
    called: Option<usize>,
}

/// Options of the proxy.
#[derive(Debug, Clone, Copy)]
pub struct ProxyOptions {
    /// Cases to draw.
    pub cases: usize,
    /// Seed of the generator.
    pub seed: u64,
    /// `--keep-rings` of the hosts (multiplies the elevation step).
    pub keep_rings: usize,
    /// Added to the host sensor's height (`--z-offset`).
    pub z_offset: f32,
    /// Range of the pedestrians' centres (m; `--proxy-range`); `None`: 5–30 m and the
    /// standard bins.
    pub range_m: Option<(f32, f32)>,
    /// Re-sample each case as a target sensor (`--proxy-sensor`): `None` the host's grid
    /// (the standard proxy), `Some(None)` one of [`TARGET_SENSORS`] drawn per case,
    /// `Some(Some(i))` that one.
    pub sensor: Option<Option<usize>>,
    /// The target sensor's mount above the ground (m; `--proxy-mount`), drawn per case.
    pub mount_m: (f32, f32),
    /// Only this neighbour kind (`--proxy-beside`); `None`: car 40 %, structure 40 %, alone
    /// 20 % where the frame holds them (the standard draw).
    pub beside: Option<Beside>,
    /// The gap wanted between the neighbour and the body (m; `--proxy-gap`); `None`:
    /// 0.2–1.5 m (a companion: 0.2–1.0 m).
    pub gap_m: Option<(f32, f32)>,
    /// Only this side of the neighbour (index in [`SIDES`]; `--proxy-side`); `None`: left,
    /// right or in front, drawn.
    pub side: Option<usize>,
    /// Tilt, range noise and dropout applied to each case's points and labels when it is
    /// scored (`--tilt`, `--range-noise`, `--dropout`; [`super::perturb`]); the cases are drawn
    /// on the frames as recorded, so they are the same with and without it.
    pub perturb: super::perturb::Perturb,
    /// Print each case's beam geometry read from its frame against the sensor it is
    /// sampled as (`eval --beams`; [`crate::perception::beams`]).
    pub beams: bool,
    /// The far proxy's host returns are moved onto the target's ring lines
    /// ([`super::proxy_sensor::TargetPose::snap_host`], `--proxy-snap-rings`).
    pub snap_rings: bool,
}

impl ProxyOptions {
    /// The range bins of the report (lower edges, the last one the upper end): the standard
    /// ones, or 5 m bins over `--proxy-range`.
    pub fn range_bins(&self) -> Vec<f32> {
        match self.range_m {
            None => RANGE_BINS.to_vec(),
            Some((lo, hi)) => {
                let mut v = vec![lo];
                while v[v.len() - 1] + 5.0 < hi - 1e-3 {
                    v.push(v[v.len() - 1] + 5.0);
                }
                v.push(hi);
                v
            }
        }
    }

    /// True for the far proxy (a range or a sensor given): its extra groups are reported.
    fn far(&self) -> bool {
        self.range_m.is_some() || self.sensor.is_some()
    }
}

/// The detector that draws the cases: `base`'s ROI, cell and height band with the element
/// and coarse split pinned to their values when the proxy was written (0.3 m + 0.025 m/m,
/// 0.3–0.9 m; split above 2.6 × 5.5 m over gaps of 0.2 m + 0.01 m/m, pieces of ≥ 5 cells)
/// and no person pass nor merge-back, so the cases stay the same while those defaults are tuned (the
/// ground segmentation is not pinned).
pub fn reference_config(base: DetectConfig) -> DetectConfig {
    DetectConfig {
        element: crate::perception::morph::Element::DepthAdaptive {
            near_m: 0.3,
            slope: 0.025,
            min_m: 0.3,
            max_m: 0.9,
        },
        split: Some(crate::perception::detect::SplitConfig {
            max_width_m: 2.6,
            max_length_m: 5.5,
            gap_m: 0.2,
            gap_per_m: 0.01,
            min_piece_cells: 5,
            person: None,
        }),
        merge_back: None,
        // The reference runs without a classifier, so no box of it is completed and the
        // refusal never acts; pinned anyway so the cases do not depend on it.
        completion_refusal: false,
        ..base
    }
}

fn in_roi(cfg: &DetectConfig, x: f32, y: f32) -> bool {
    let r = cfg.roi;
    x >= r.x_min && x < r.x_max && y >= r.y_min && y < r.y_max
}

/// A detector for `cfg`, classifying with the urban network when `classify` (the scored
/// detectors) and without a classifier when not (the reference that draws the cases: its
/// boxes are then never completed by class, so the cases do not move when the blobs are
/// retrained and stay paired across commits that change only the network).
fn detector<'a>(
    cfg: DetectConfig,
    storage: &'a mut DetectorStorage,
    classifier: Option<Classifier>,
) -> anyhow::Result<Detector<'a>> {
    let mut det = Detector::new(
        DetectConfig {
            report_rejected: true,
            ..cfg
        },
        storage.buffers(),
    )
    .map_err(|e| anyhow::anyhow!("configuration: {e}"))?;
    det.set_classifier(classifier);
    Ok(det)
}

fn obstacle_label(o: &Obstacle) -> Labelled {
    Labelled {
        class: Class::Other,
        center: [o.bbox.x, o.bbox.y, o.bbox.z],
        size: [o.bbox.length, o.bbox.width, o.bbox.height.max(0.1)],
        yaw: o.bbox.yaw,
    }
}

/// Draw `opts.cases` cases on `frames` with the reference detector `reference`.
///
/// # Errors
/// A configuration the budget refuses, or no case could be drawn.
pub fn draw_cases(
    frames: &[LabelledFrame],
    peds: &[PedSource],
    reference: DetectConfig,
    opts: &ProxyOptions,
    storage: &mut DetectorStorage,
) -> anyhow::Result<(Vec<Case>, BTreeMap<&'static str, usize>)> {
    let mut det = detector(reference, storage, None)?;
    let mut rng = Rng(opts.seed);
    let mut cases = Vec::new();
    let mut rejected: BTreeMap<&'static str, usize> = BTreeMap::new();
    if peds.is_empty() || frames.is_empty() {
        bail!("the proxy needs pedestrian cut-outs and host frames");
    }
    let (dev, lidarnet): (Vec<usize>, Vec<usize>) =
        (0..peds.len()).partition(|&i| peds[i].kind == "dev");
    // Cases per frame, as even as the count allows.
    let per_frame = opts.cases.div_ceil(frames.len());
    let bins = opts.range_bins();
    let range_refusal: &'static str = match opts.range_m {
        None => "range outside 5-30 m",
        Some(_) => "range outside --proxy-range",
    };
    for (fi, f) in frames.iter().enumerate() {
        let host = make_host(f, opts);
        det.process(&f.points);
        let obstacle_pts: Vec<Point> = f
            .points
            .iter()
            .enumerate()
            .filter(|(i, _)| det.is_obstacle_point(*i))
            .map(|(_, p)| *p)
            .collect();
        let kept: Vec<&Obstacle> = det.obstacles().iter().filter(|o| o.verdict.keep).collect();
        let cars: Vec<Labelled> = f
            .labels
            .iter()
            .filter(|l| {
                l.class == Class::Car
                    && in_roi(&reference, l.center[0], l.center[1])
                    && l.count_inside(&f.points) >= MIN_CASE_POINTS
            })
            .copied()
            .collect();
        let structures: Vec<Labelled> = kept
            .iter()
            .filter(|o| {
                o.features.points as usize >= MIN_CASE_POINTS
                    && in_roi(&reference, o.bbox.x, o.bbox.y)
                    && !f.labels.iter().any(|l| {
                        let tall = Labelled {
                            size: [l.size[0] + 0.6, l.size[1] + 0.6, l.size[2] + 2.0],
                            ..*l
                        };
                        tall.contains(&Point::new(o.bbox.x, o.bbox.y, l.center[2], 0.0))
                    })
            })
            .map(|o| obstacle_label(o))
            .collect();
        let ground_at = |x: f32, y: f32| -> Option<f32> {
            let c = det.geometry().cell_index(x, y)?;
            det.ground().ground_height(c)
        };
        let mut drawn = 0;
        let mut attempts = 0;
        while drawn < per_frame && attempts < 200 * per_frame {
            attempts += 1;
            let pick = rng.unit();
            let neighbour = match opts.beside {
                None => {
                    if pick < 0.4 && !cars.is_empty() {
                        Neighbour::Car(cars[rng.below(cars.len())])
                    } else if pick < 0.8 && !structures.is_empty() {
                        Neighbour::Structure(structures[rng.below(structures.len())])
                    } else {
                        Neighbour::Alone
                    }
                }
                Some(Beside::Car) if !cars.is_empty() => {
                    Neighbour::Car(cars[rng.below(cars.len())])
                }
                Some(Beside::Structure) if !structures.is_empty() => {
                    Neighbour::Structure(structures[rng.below(structures.len())])
                }
                // A group is placed as one pedestrian alone, then its companion beside it.
                Some(Beside::Alone | Beside::Person) => Neighbour::Alone,
                Some(_) => {
                    *rejected
                        .entry("no neighbour of that kind in the frame")
                        .or_default() += 1;
                    break;
                }
            };
            let src_i = draw_ped(&mut rng, &dev, &lidarnet);
            let src = &peds[src_i];
            let gap_want = draw_gap(&mut rng, opts.gap_m, 1.5);
            let side = draw_side(&mut rng, opts.side);
            let (tx, ty) = match neighbour.label() {
                Some(n) => (n.center[0], n.center[1]),
                None => {
                    // Alone: a uniform point of the ROI at 5–30 m.
                    let r = reference.roi;
                    (
                        r.x_min + (r.x_max - r.x_min) * rng.unit(),
                        r.y_min + (r.y_max - r.y_min) * rng.unit(),
                    )
                }
            };
            let phase = [rng.unit(), rng.unit()];
            // The far proxy's sensor (drawn only then: the standard cases stay as they were).
            let sensor_pose = opts.sensor.map(|one| {
                let sensor = one.unwrap_or_else(|| rng.below(MIX_SENSORS));
                let mount_m = opts.mount_m.0 + (opts.mount_m.1 - opts.mount_m.0) * rng.unit();
                TargetPose {
                    sensor,
                    z: host.ground_z + mount_m,
                    mount_m,
                    phase: [rng.unit(), rng.unit()],
                    snap_host: opts.snap_rings,
                }
            });
            let (target, rot) =
                place_beside(src, (tx, ty), neighbour.label().as_ref(), side, gap_want);
            let range = target.0.hypot(target.1);
            if !(bins[0]..bins[bins.len() - 1]).contains(&range) {
                *rejected.entry(range_refusal).or_default() += 1;
                continue;
            }
            if range < 0.95 * src.range() {
                *rejected
                    .entry("nearer than the cut-out was recorded")
                    .or_default() += 1;
                continue;
            }
            if !in_roi(&reference, target.0, target.1) {
                *rejected.entry("outside the ROI").or_default() += 1;
                continue;
            }
            let Some(g) = ground_at(target.0, target.1) else {
                *rejected.entry("no ground").or_default() += 1;
                continue;
            };
            let flat = [(0.5, 0.0), (-0.5, 0.0), (0.0, 0.5), (0.0, -0.5)]
                .iter()
                .map(|(dx, dy)| ground_at(target.0 + dx, target.1 + dy))
                .try_fold((g, g), |(lo, hi), h| h.map(|h| (lo.min(h), hi.max(h))));
            if !flat.is_some_and(|(lo, hi)| hi - lo <= 0.15) {
                *rejected.entry("ground not flat").or_default() += 1;
                continue;
            }
            if let Some(pose) = &sensor_pose {
                if !proxy_sensor::dense_enough(pose, src.level_spacing, range) {
                    *rejected
                        .entry("cut-out too sparse for the target's rings")
                        .or_default() += 1;
                    continue;
                }
            }
            let shift = range - src.range();
            let placed = place(src, rot, shift, g);
            // Free space: no obstacle point within 0.15 m of the body (2 m when alone). The
            // gap of the report is the distance to the nearest obstacle point, whichever
            // object it belongs to (another piece of a wall, a second car).
            let clear = if neighbour == Neighbour::Alone {
                2.0
            } else {
                0.15
            };
            let nearest = nearest_distance(&placed, target, &obstacle_pts);
            if nearest < clear {
                *rejected.entry("not free").or_default() += 1;
                continue;
            }
            let gap = match neighbour.label() {
                Some(n) => placed
                    .iter()
                    .map(|p| box_distance(&n, p.x, p.y))
                    .fold(f32::INFINITY, f32::min),
                None => 0.0,
            };
            let gap_ok = match opts.gap_m {
                None => 0.15..=1.6,
                Some((lo, hi)) => (lo - 0.05)..=(hi + 0.1),
            };
            if neighbour != Neighbour::Alone && !gap_ok.contains(&gap) {
                *rejected.entry("gap off").or_default() += 1;
                continue;
            }
            let gap = gap.min(nearest);
            let label = ped_label(&placed, target, g, src);
            let mut case = Case {
                frame: fi,
                ped: src_i,
                neighbour,
                rot,
                shift,
                ground_z: g,
                phase,
                gap,
                range,
                label,
                target: sensor_pose,
            };
            if opts.beside == Some(Beside::Person) {
                // The companion: another cut-out beside the first, on its ground, open
                // ground around both; the gap is the bodies' nearest points' distance.
                let j = draw_ped(&mut rng, &dev, &lidarnet);
                let other = &peds[j];
                let gap_want = draw_gap(&mut rng, opts.gap_m, 1.0);
                let side = draw_side(&mut rng, opts.side);
                let (t2, rot2) = place_beside(other, target, Some(&label), side, gap_want);
                let r2 = t2.0.hypot(t2.1);
                if r2 < 0.95 * other.range() || !in_roi(&reference, t2.0, t2.1) {
                    *rejected.entry("no room for a companion").or_default() += 1;
                    continue;
                }
                if !ground_at(t2.0, t2.1).is_some_and(|h| (h - g).abs() <= 0.15) {
                    *rejected.entry("companion's ground not flat").or_default() += 1;
                    continue;
                }
                if let Some(pose) = &sensor_pose {
                    if !proxy_sensor::dense_enough(pose, other.level_spacing, r2) {
                        *rejected
                            .entry("cut-out too sparse for the target's rings")
                            .or_default() += 1;
                        continue;
                    }
                }
                let shift2 = r2 - other.range();
                let placed2 = place(other, rot2, shift2, g);
                if nearest_distance(&placed2, t2, &obstacle_pts) < 2.0 {
                    *rejected.entry("not free").or_default() += 1;
                    continue;
                }
                let between = nearest_distance(&placed2, t2, &placed);
                if !(0.1..=1.6).contains(&between) {
                    *rejected.entry("gap off").or_default() += 1;
                    continue;
                }
                case.gap = between;
                case.neighbour = Neighbour::Person(
                    ped_label(&placed2, t2, g, other),
                    Companion {
                        ped: j,
                        rot: rot2,
                        shift: shift2,
                    },
                );
            }
            let (pts, _) = build(&case, f, &host, peds);
            if label.count_inside(&pts) < MIN_CASE_POINTS {
                *rejected.entry("pedestrian < 20 points").or_default() += 1;
                continue;
            }
            match case.neighbour {
                Neighbour::Car(n) if n.count_inside(&pts) < MIN_CASE_POINTS => {
                    *rejected.entry("car < 20 points").or_default() += 1;
                    continue;
                }
                Neighbour::Person(n, _) if n.count_inside(&pts) < MIN_CASE_POINTS => {
                    *rejected.entry("companion < 20 points").or_default() += 1;
                    continue;
                }
                _ => {}
            }
            cases.push(case);
            drawn += 1;
        }
    }
    if cases.is_empty() {
        bail!("no proxy case could be drawn in this ROI");
    }
    Ok((cases, rejected))
}

/// One cut-out: one draw in four from the dev frames' own pedestrians (15 against
/// LiDARNet's 100, mostly recorded too far away for the near bins).
fn draw_ped(rng: &mut Rng, dev: &[usize], lidarnet: &[usize]) -> usize {
    let pool = if rng.unit() < 0.25 && !dev.is_empty() {
        dev
    } else if !lidarnet.is_empty() {
        lidarnet
    } else {
        dev
    };
    pool[rng.below(pool.len())]
}

/// The gap wanted (m): `0.2 … widest` or `--proxy-gap`'s range.
fn draw_gap(rng: &mut Rng, gap_m: Option<(f32, f32)>, widest: f32) -> f32 {
    let u = rng.unit();
    match gap_m {
        None => 0.2 + (widest - 0.2) * u,
        Some((lo, hi)) => lo + (hi - lo) * u,
    }
}

/// The side (index in [`SIDES`]): left, right or in front drawn, or `--proxy-side`'s.
fn draw_side(rng: &mut Rng, side: Option<usize>) -> usize {
    let drawn = rng.below(3);
    side.unwrap_or(drawn)
}

/// Where the cut-out's centre goes and its rotation about the sensor: at `start`, or
/// beside the box `n` on `side` with `gap_want` between the box and the body (two rounds,
/// as the rotation depends on the final bearing).
fn place_beside(
    src: &PedSource,
    start: (f32, f32),
    n: Option<&Labelled>,
    side: usize,
    gap_want: f32,
) -> ((f32, f32), f32) {
    let mut target = start;
    let mut rot = 0.0;
    for _ in 0..2 {
        let bearing = target.1.atan2(target.0);
        rot = bearing - src.centre[1].atan2(src.centre[0]);
        if let Some(n) = n {
            let nb = n.center[1].atan2(n.center[0]);
            let (ux, uy) = match side {
                0 => (-nb.sin(), nb.cos()),
                1 => (nb.sin(), -nb.cos()),
                2 => (-nb.cos(), -nb.sin()),
                _ => (nb.cos(), nb.sin()),
            };
            // Support of the neighbour's box along u, of the body along −u.
            let (s, c) = n.yaw.sin_cos();
            let h_n = 0.5 * n.size[0] * (ux * c + uy * s).abs()
                + 0.5 * n.size[1] * (-ux * s + uy * c).abs();
            let placed = place(src, rot, 0.0, 0.0);
            let (pc, pcs) = rot.sin_cos();
            let (cx, cy) = (
                pcs * src.centre[0] - pc * src.centre[1],
                pc * src.centre[0] + pcs * src.centre[1],
            );
            let h_p = placed
                .iter()
                .map(|p| -((p.x - cx) * ux + (p.y - cy) * uy))
                .fold(0.0f32, f32::max);
            let d = h_n + gap_want + h_p;
            target = (n.center[0] + d * ux, n.center[1] + d * uy);
        }
    }
    (target, rot)
}

/// The ground-plane distance (m) from `placed` to the nearest of `others` near `centre`
/// (within the body's reach + 2 m; infinity when none is).
fn nearest_distance(placed: &[Point], centre: (f32, f32), others: &[Point]) -> f32 {
    let reach = placed
        .iter()
        .map(|p| (p.x - centre.0).hypot(p.y - centre.1))
        .fold(0.0f32, f32::max)
        + 2.0;
    others
        .iter()
        .filter(|q| (q.x - centre.0).abs() <= reach && (q.y - centre.1).abs() <= reach)
        .map(|q| {
            placed
                .iter()
                .map(|p| (p.x - q.x).hypot(p.y - q.y))
                .fold(f32::INFINITY, f32::min)
        })
        .fold(f32::INFINITY, f32::min)
}

/// The placed body as a pedestrian label: centred at `target`, its extent grown by 0.1 m
/// (at least 0.5 m), from the ground `g` to 0.2 m above its top.
fn ped_label(placed: &[Point], target: (f32, f32), g: f32, src: &PedSource) -> Labelled {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::INFINITY,
        f32::NEG_INFINITY,
    );
    for p in placed {
        x0 = x0.min(p.x);
        x1 = x1.max(p.x);
        y0 = y0.min(p.y);
        y1 = y1.max(p.y);
    }
    Labelled {
        class: Class::Pedestrian,
        center: [target.0, target.1, g + 0.5 * (src.height + 0.1)],
        size: [
            (x1 - x0 + 0.1).max(0.5),
            (y1 - y0 + 0.1).max(0.5),
            src.height + 0.2,
        ],
        yaw: 0.0,
    }
}

fn make_host(f: &LabelledFrame, opts: &ProxyOptions) -> Host {
    let (el, az, sz) = host_sensor(f.source);
    let k = if f.source == "argoverse2" {
        1.0
    } else {
        opts.keep_rings.max(1) as f32
    };
    let sensor_z = sz + opts.z_offset;
    Host {
        angles: host_angles(f, sensor_z),
        steps: (el * k, az),
        sensor_z,
        ground_z: sensor_z - host_mount(f.source),
    }
}

/// Bin index of `v` in `edges` (lower edges, the last one the upper end), `None` outside.
fn bin(edges: &[f32], v: f32) -> Option<usize> {
    (0..edges.len() - 1).find(|&k| v >= edges[k] && v < edges[k + 1])
}

/// The report's groups of one case: (grouping, name).
fn groups(
    case: &Case,
    frames: &[LabelledFrame],
    peds: &[PedSource],
    opts: &ProxyOptions,
) -> Vec<(&'static str, String)> {
    let range_bins = opts.range_bins();
    let range_name = |k: usize| format!("{:.0}-{:.0} m", range_bins[k], range_bins[k + 1]);
    let mut g = vec![
        ("all", "all".to_string()),
        ("data", frames[case.frame].source.to_string()),
        ("kind", case.neighbour.kind().to_string()),
        ("source", peds[case.ped].kind.to_string()),
    ];
    if let Some(k) = bin(&range_bins, case.range) {
        g.push(("range", range_name(k)));
    }
    if case.neighbour == Neighbour::Alone {
        g.push(("gap", "alone".into()));
    } else {
        let k = bin(
            &GAP_BINS,
            case.gap
                .clamp(GAP_BINS[0], GAP_BINS[GAP_BINS.len() - 1] - 1e-3),
        )
        .unwrap_or(0);
        g.push((
            "gap",
            format!("{:.1}-{:.1} m", GAP_BINS[k], GAP_BINS[k + 1]),
        ));
    }
    if case.neighbour != Neighbour::Alone {
        if let Some(k) = bin(&range_bins, case.range) {
            g.push(("range, beside", range_name(k)));
        }
    }
    if opts.far() {
        if let Some(k) = bin(&range_bins, case.range) {
            g.push((
                "range, kind",
                format!("{} {}", range_name(k), case.neighbour.kind()),
            ));
            if let Some(t) = &case.target {
                g.push((
                    "range, sensor",
                    format!("{} {}", range_name(k), TARGET_SENSORS[t.sensor].name),
                ));
            }
        }
        if let Some(t) = &case.target {
            g.push(("sensor", TARGET_SENSORS[t.sensor].name.to_string()));
            let m = if t.mount_m < 2.0 {
                "1.5-2.0 m"
            } else {
                "2.0-2.5 m"
            };
            g.push(("mount", m.to_string()));
        }
    }
    g
}

/// Scores of one variant, keyed by (grouping, name) in report order.
pub type ProxyScores = Vec<((&'static str, String), ProxyScore)>;

/// Run every case through the detector of `cfg`.
///
/// # Errors
/// A configuration the budget refuses.
#[allow(clippy::too_many_arguments)]
pub fn score_cases(
    cases: &[Case],
    frames: &[LabelledFrame],
    peds: &[PedSource],
    cfg: DetectConfig,
    opts: &ProxyOptions,
    storage: &mut DetectorStorage,
    verbose: Option<&str>,
    classifier: Classifier,
) -> anyhow::Result<ProxyScores> {
    let mut det = detector(cfg, storage, Some(classifier))?;
    let hosts: Vec<Host> = frames.iter().map(|f| make_host(f, opts)).collect();
    let pt = opts.perturb;
    // The sensor's origin and angular grid a case's perturbation works in: the target's
    // when the case is re-sampled, else the host's.
    let sensor_of = |case: &Case| match case.target {
        Some(pose) => {
            let t = &TARGET_SENSORS[pose.sensor];
            ([0.0, 0.0, pose.z], (t.el_step_deg, t.az_step_deg))
        }
        None => {
            let h = &hosts[case.frame];
            ([0.0, 0.0, h.sensor_z], h.steps)
        }
    };
    // Kept obstacles of each host alone.
    let mut base = vec![0usize; frames.len()];
    for (k, f) in frames.iter().enumerate() {
        let mut pts = f.points.clone();
        let h = &hosts[k];
        pt.points(&mut pts, [0.0, 0.0, h.sensor_z], h.steps, k as u64);
        base[k] = det.process(&pts).iter().filter(|o| o.verdict.keep).count();
    }
    let mut out: ProxyScores = Vec::new();
    for (ci, case) in cases.iter().enumerate() {
        let f = &frames[case.frame];
        let (origin, steps) = sensor_of(case);
        let stream = (1 << 32) | ci as u64;
        // Re-sampled as a target sensor, the host alone is that case's own.
        let host_alone = case.target.map(|pose| {
            let (mut pts, _) =
                proxy_sensor::resample(&f.points, 0.5 * hosts[case.frame].steps.0, None, &pose);
            pt.points(&mut pts, origin, steps, stream);
            det.process(&pts).iter().filter(|o| o.verdict.keep).count()
        });
        let (mut pts, ped_returns) = build(case, f, &hosts[case.frame], peds);
        let mut host_points = pts.len() - ped_returns;
        if !pt.is_identity() {
            // The pedestrian's returns come last (`build`): perturbed on their own (the
            // same dropout runs, the noise drawn on from the host's), so the host's count
            // stays known.
            let mut ped_pts = pts.split_off(host_points);
            pt.points_from(&mut pts, origin, steps, stream, 0);
            pt.points_from(&mut ped_pts, origin, steps, stream, host_points as u64);
            host_points = pts.len();
            pts.extend(ped_pts);
        }
        let mut labels: Vec<Labelled> = std::iter::once(case.label)
            .chain(case.neighbour.label())
            .collect();
        labels.iter_mut().for_each(|l| pt.label(l, origin));
        let frame = LabelledFrame {
            name: f.name.clone(),
            source: f.source,
            points: pts,
            labels,
            point_classes: None,
        };
        let case_label = frame.labels[0];
        det.process(&frame.points);
        if opts.beams {
            let (name, nominal) = match case.target {
                Some(t) => (TARGET_SENSORS[t.sensor].name, steps),
                None => (f.source, steps),
            };
            let g = det.estimate_beams(&frame.points, true);
            println!(
                "beams proxy {}/{} as {name}: nominal {:.2} / {:.2} deg, sensor z {:.2}; {}",
                f.source,
                f.name,
                nominal.0,
                nominal.1,
                origin[2],
                super::eval::beams_note(g)
            );
        }
        let kept: Vec<&Obstacle> = det.obstacles().iter().filter(|o| o.verdict.keep).collect();
        let m = match_objects(&frame.labels, &kept);
        let ped = m[0].is_some();
        let neighbour = m.get(1).is_some_and(|x| x.is_some());
        let grown = Labelled {
            size: [case_label.size[0] + 0.6, case_label.size[1] + 0.6, 100.0],
            ..case_label
        };
        let on_ped = kept
            .iter()
            .filter(|o| grown.contains(&Point::new(o.bbox.x, o.bbox.y, case_label.center[2], 0.0)))
            .count();
        let lost_at = if ped {
            None
        } else {
            let taken: Vec<u16> = m.iter().flatten().map(|&j| kept[j].cluster).collect();
            Some(miss_stage_of(&frame, &det, &case_label, &taken).0)
        };
        let r = CaseResult {
            ped,
            has_neighbour: case.neighbour != Neighbour::Alone,
            neighbour,
            kept: kept.len(),
            added: kept.len() as i64 - host_alone.unwrap_or(base[case.frame]) as i64,
            on_ped,
            lost_at,
            called: m[0].map(|j| {
                kept[j]
                    .class
                    .class
                    .map_or(CALLED.len() - 1, |c| usize::from(c).min(CALLED.len() - 2))
            }),
        };
        if let (Some(v), Some(_)) = (verbose, lost_at) {
            let taken: Vec<u16> = m.iter().flatten().map(|&j| kept[j].cluster).collect();
            let (_, note) = miss_stage(&frame, &det, &case_label, &taken);
            println!(
                "{v:<12} proxy miss: {note}; {}",
                body_note(case, &frame, &det, host_points)
            );
        }
        if let Some(v) = verbose {
            println!(
                "{v:<12} proxy {}/{}{} {} beside {} gap {:.2} m at ({:.1}, {:.1}) r {:.1} m: pedestrian {} neighbour {}{}",
                f.source,
                f.name,
                case.target
                    .map(|t| format!(" as {} {:.2} m up", TARGET_SENSORS[t.sensor].name, t.mount_m))
                    .unwrap_or_default(),
                peds[case.ped].name,
                case.neighbour.kind(),
                case.gap,
                case_label.center[0],
                case_label.center[1],
                case.range,
                if ped { "found" } else { "missed" },
                if !r.has_neighbour { "-" } else if neighbour { "found" } else { "missed" },
                lost_at.map(|s| format!(" (lost: {})", MISS_STAGES[s])).unwrap_or_default(),
            );
        }
        for g in groups(case, frames, peds, opts) {
            match out.iter_mut().find(|(k, _)| *k == g) {
                Some((_, s)) => s.add(&r),
                None => {
                    let mut s = ProxyScore::default();
                    s.add(&r);
                    out.push((g, s));
                }
            }
        }
    }
    // Report order: by grouping as first seen, then by name.
    let order = [
        "all",
        "data",
        "range",
        "range, beside",
        "gap",
        "kind",
        "source",
        "range, kind",
        "sensor",
        "range, sensor",
        "mount",
    ];
    out.sort_by(|a, b| {
        let ka = order.iter().position(|o| *o == a.0 .0);
        let kb = order.iter().position(|o| *o == b.0 .0);
        ka.cmp(&kb).then_with(|| a.0 .1.cmp(&b.0 .1))
    });
    Ok(out)
}

/// What the detector made of a missed pedestrian's own returns (the case's last points from
/// `host_points` on): how many, their heights above the case's ground, the detector's ground
/// at the body's centre above the case's ground, and how many it took for ground.
fn body_note(case: &Case, frame: &LabelledFrame, det: &Detector<'_>, host_points: usize) -> String {
    let body = &frame.points[host_points.min(frame.points.len())..];
    let (lo, hi) = body
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.z - case.ground_z), hi.max(p.z - case.ground_z))
        });
    let ground = det
        .geometry()
        .cell_index(frame.labels[0].center[0], frame.labels[0].center[1])
        .and_then(|c| det.ground().ground_height(c))
        .map(|g| format!("{:+.2} m", g - case.ground_z))
        .unwrap_or_else(|| "none".into());
    // Each body return: outside the grid, ground (at most the tolerance above the ground of
    // its cell), an obstacle point, or cut (overhang, above the height band).
    let (mut outside, mut on_ground, mut obstacle, mut cut) = (0, 0, 0, 0);
    let (mut g_lo, mut g_hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for (k, p) in body.iter().enumerate() {
        let g = det
            .geometry()
            .cell_index(p.x, p.y)
            .and_then(|c| det.ground().ground_height(c));
        if let Some(g) = g {
            g_lo = g_lo.min(g - case.ground_z);
            g_hi = g_hi.max(g - case.ground_z);
        }
        if det.is_obstacle_point(host_points + k) {
            obstacle += 1;
        } else {
            match g {
                None => outside += 1,
                Some(g) if p.z <= g + det.ground().point_tol_m() => on_ground += 1,
                Some(_) => cut += 1,
            }
        }
    }
    format!(
        "body {} returns {lo:.2}-{hi:.2} m up: {obstacle} obstacle, {on_ground} ground, {cut} cut, {outside} outside the grid; detector ground at its centre {ground}, under its returns {g_lo:+.2}..{g_hi:+.2} m",
        body.len()
    )
}

fn frac(a: usize, b: usize) -> String {
    if b == 0 {
        "-".into()
    } else {
        format!("{a}/{b} = {:.3}", a as f64 / b as f64)
    }
}

/// Print one variant's table (Markdown).
pub fn print_scores(variant: &str, scores: &ProxyScores) {
    println!("| variant | group | bin | cases | pedestrian | neighbour | both | det/frame | added det | ped per object | pedestrians lost at | recognised | found called |");
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    for ((g, name), s) in scores {
        let mut lost = String::new();
        for (k, st) in MISS_STAGES.iter().enumerate() {
            if s.lost_at[k] > 0 {
                lost.push_str(&format!("{st} {} ", s.lost_at[k]));
            }
        }
        let mut called = String::new();
        for (k, c) in CALLED.iter().enumerate() {
            if s.called[k] > 0 {
                called.push_str(&format!("{c} {} ", s.called[k]));
            }
        }
        let n = s.cases.max(1) as f64;
        println!(
            "| {variant} | {g} | {name} | {} | {} | {} | {} | {:.2} | {:+.2} | {:.2} | {} | {} | {} |",
            s.cases,
            frac(s.ped, s.cases),
            frac(s.neighbour, s.with_neighbour),
            frac(s.both, s.with_neighbour),
            s.kept as f64 / n,
            s.added as f64 / n,
            s.on_ped as f64 / s.ped_hit.max(1) as f64,
            lost.trim_end(),
            frac(s.called[1], s.ped),
            called.trim_end(),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_distance_is_signed() {
        let l = Labelled {
            class: Class::Car,
            center: [10.0, 0.0, 0.0],
            size: [4.0, 2.0, 1.5],
            yaw: 0.0,
        };
        assert!((box_distance(&l, 13.0, 0.0) - 1.0).abs() < 1e-5);
        assert!((box_distance(&l, 10.0, 1.5) - 0.5).abs() < 1e-5);
        assert!((box_distance(&l, 13.0, 2.0) - 2f32.sqrt()).abs() < 1e-5);
        assert!(box_distance(&l, 10.0, 0.0) < 0.0);
    }

    fn column(at: [f32; 2]) -> PedSource {
        // A dense 0.4 m × 0.3 m × 1.7 m body.
        let mut pts = Vec::new();
        for i in 0..8 {
            for j in 0..6 {
                for k in 0..34 {
                    pts.push(Point::new(
                        at[0] - 0.15 + 0.05 * j as f32,
                        at[1] - 0.2 + 0.05 * i as f32,
                        0.05 * k as f32 - 1.73,
                        0.0,
                    ));
                }
            }
        }
        ped_from_points("test".into(), "dev", pts, None).expect("a person's shape")
    }

    #[test]
    fn placed_body_is_resampled_and_shadows_the_host() {
        let src = column([5.0, 0.0]);
        assert!((src.height - 1.65).abs() < 1e-4);
        // Host: a wall at 20 m straight ahead behind the body, and ground.
        let mut pts = Vec::new();
        for i in 0..200 {
            for k in 0..20 {
                pts.push(Point::new(
                    20.0,
                    -2.0 + 0.02 * i as f32,
                    -1.6 + 0.1 * k as f32,
                    0.0,
                ));
            }
        }
        let frame = LabelledFrame {
            name: "t".into(),
            source: "kitti",
            points: pts,
            labels: Vec::new(),
            point_classes: None,
        };
        let opts = ProxyOptions {
            cases: 1,
            seed: 1,
            keep_rings: 1,
            z_offset: 0.0,
            range_m: None,
            sensor: None,
            mount_m: (1.5, 2.5),
            beside: None,
            gap_m: None,
            side: None,
            perturb: super::super::perturb::Perturb::default(),
            beams: false,
            snap_rings: false,
        };
        let host = make_host(&frame, &opts);
        let label = Labelled {
            class: Class::Pedestrian,
            center: [10.0, 0.0, -1.0],
            size: [0.5, 0.5, 1.9],
            yaw: 0.0,
        };
        let case = Case {
            frame: 0,
            ped: 0,
            neighbour: Neighbour::Alone,
            rot: 0.0,
            shift: 5.0,
            ground_z: -1.73,
            phase: [0.5, 0.5],
            gap: 0.0,
            range: 10.0,
            label,
            target: None,
        };
        let (out, kept) = build(&case, &frame, &host, std::slice::from_ref(&src));
        // At 10 m the 0.4 m body spans 2.3° (13 azimuth cells of 0.17°), 1.65 m spans 9.4°
        // (22 elevation cells of 0.42°): at most 14 × 23 returns, far fewer than its 1632.
        assert!(kept > 100 && kept <= 14 * 23, "kept {kept}");
        assert_eq!(label.count_inside(&out), kept);
        // The wall behind it lost the points in its shadow (at 20 m: y −0.4…0.3, below
        // z = −0.16), and only those.
        let wall: Vec<&Point> = out.iter().filter(|p| p.x == 20.0).collect();
        assert!(wall.len() < 4000 && wall.len() > 3000, "{}", wall.len());
        let through: Vec<_> = wall
            .iter()
            .filter(|p| p.y.abs() <= 0.25 && p.z <= -0.4)
            .collect();
        assert!(through.is_empty(), "{through:?}");
        // Deterministic.
        assert_eq!(
            build(&case, &frame, &host, std::slice::from_ref(&src)).0,
            out
        );
    }

    #[test]
    fn rng_is_seeded() {
        let (mut a, mut b) = (Rng(7), Rng(7));
        let x: Vec<u64> = (0..4).map(|_| a.next_u64()).collect();
        let y: Vec<u64> = (0..4).map(|_| b.next_u64()).collect();
        assert_eq!(x, y);
        assert!((0..1000).all(|_| (0.0..1.0).contains(&a.unit())));
    }
}
