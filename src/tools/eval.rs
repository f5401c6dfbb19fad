//! `ugv-perception eval`: detection scored on labelled real frames.
//!
//! For each frame of each data set (KITTI layout, Argoverse 2 layout, SemanticKITTI with boxes
//! from its instances' visible points), the detector runs twice
//! — depth-adaptive and traditional morphology — and its obstacles are matched to the labelled
//! boxes:
//! - **Scored objects**: cars, pedestrians and cyclists whose centre lies inside the region of
//!   interest and whose box holds at least `--min-points` LiDAR points (default 20).
//! - **Match gate**: a detection matches a labelled object when its box centre lies within
//!   `max(1 m, half the object's longer side)` of the object's centre in the ground plane
//!   (cars ≈ 2.1 m, pedestrians and cyclists 1 m). Greedy, nearest objects first; one detection
//!   matches one object.
//! - **Recall** of scored objects, by class, before (candidates) and after the front/top-view
//!   evidence fusion keeps the effective obstacles.
//! - **False detections** are judged on Argoverse 2 only, whose labels cover every road user and
//!   many small objects (bollards, cones, signs) all around: a kept obstacle that matches no
//!   labelled object of any class, and lies inside no labelled box, is false. KITTI labels only
//!   some classes inside the camera's view, so its unmatched detections are reported, not
//!   judged.
//! - **Segmentation** (the paper's Table 5 comparison): *split* objects are scored objects
//!   with more than one kept obstacle centred inside their box grown by 0.3 m; *merged*
//!   obstacles hold the centres of two or more labelled objects.
//! - **Recognition**: over the matched scored objects, the share whose class decision (urban
//!   profile) equals the label, with the confusion matrix and the *unknown* answers (counted
//!   as not recognised). The network was trained on objects cut from these same frames and
//!   LiDARNet, so on these frames this is an optimistic figure; `train` reports the held-out one.
//! - **Where misses are lost**: each missed object is put down to the stage that lost it
//!   ([`MISS_STAGES`]), counted per data set.
//! - **Time**: ms per frame per stage, mean and max (one thread, this machine; see `bench`
//!   for percentiles).

use super::dataset::{self, Class, Labelled, LabelledFrame};
use crate::perception::detect::{DetectConfig, Detector, DetectorStorage, Obstacle};
use crate::perception::morph::Element;
use anyhow::bail;
use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

#[derive(Parser, Debug)]
#[command(
    name = "ugv-perception eval",
    about = "Score detection on labelled KITTI / Argoverse 2 frames"
)]
struct Args {
    /// A KITTI-layout folder (velodyne[_reduced]/, label_2/, calib/); repeatable.
    #[arg(long)]
    kitti: Vec<PathBuf>,
    /// An Argoverse 2 folder (*.bin + *.txt); repeatable.
    #[arg(long)]
    argoverse: Vec<PathBuf>,
    /// A SemanticKITTI folder (velodyne/*.bin + labels/*.label; boxes from the instances'
    /// visible points); repeatable.
    #[arg(long)]
    semantickitti: Vec<PathBuf>,
    #[command(flatten)]
    grid: super::detect::GridArgs,
    /// Points a labelled object needs inside its box to be scored.
    #[arg(long, default_value_t = 20)]
    min_points: usize,
    /// Print one line per frame as well.
    #[arg(long)]
    verbose: bool,
    /// Add this to every point's and label's z (m): a KITTI frame (sensor 1.73 m up, sensor
    /// frame) shifted by +1.73 looks like an ego-frame frame, by −0.8 like a sensor mounted
    /// 2.5 m up.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    z_offset: f32,
    /// Keep one laser ring in this many on the KITTI and SemanticKITTI frames (HDL-64E,
    /// points stored ring by ring, top ring first): 2 looks like a 32-beam sensor, 4 like a
    /// 16-beam one. Argoverse 2 frames (two sensors, rings not recoverable from the order)
    /// are left as they are. Objects are scored on the points that remain.
    #[arg(long, default_value_t = 1)]
    keep_rings: usize,
    /// Second pass: refine components wider than this (m; default `SplitConfig`'s).
    #[arg(long)]
    split_max_width: Option<f32>,
    /// Second pass: refine components longer than this (m; default `SplitConfig`'s).
    #[arg(long)]
    split_max_length: Option<f32>,
    /// Second pass: widest gap inside one object at 0 m (m; default `SplitConfig`'s).
    #[arg(long)]
    split_gap: Option<f32>,
    /// Second pass: growth of that gap per metre of range (default `SplitConfig`'s).
    #[arg(long)]
    split_gap_per_m: Option<f32>,
    /// Second pass: cells a piece needs (default `SplitConfig`'s).
    #[arg(long)]
    split_min_cells: Option<u32>,
    /// Ablation: no person pass inside the components (`SplitConfig::person`).
    #[arg(long)]
    no_person_split: bool,
    /// Ablation: no margin around the ROI (objects cut by its edge are judged on their cut part).
    #[arg(long)]
    no_margin: bool,
    /// Ablation: no second pass splitting implausibly large components.
    #[arg(long)]
    no_split: bool,
    /// Ablation: boxes as the visible part's minimum-area rectangle (no L-shape fit, no
    /// completion to the class's size).
    #[arg(long)]
    no_box_completion: bool,
    /// Ablation: the rectangle of the box completion searched over the cluster's cells (the
    /// former fit), not over its raw points.
    #[arg(long)]
    box_from_cells: bool,
    /// Ablation: box completion grows every car / cyclist box, also when the visible part is
    /// too large for one of the class or the ground is seen inside the part it would add
    /// (`DetectConfig::completion_refusal` off).
    #[arg(long)]
    no_completion_refusal: bool,
    /// Range-dependent person gates for beams this far apart (degrees, e.g. 1.4 for 32-beam
    /// sensors; default 0: fixed gates; `PersonSplit::vertical_step_deg`), or `auto`: the
    /// step read from each frame (`PersonSplit::vertical_step_from_frame`, with the
    /// range-dependent standing bound; `auto,DEG`: DEG where the frame tells too little,
    /// default 0: the fixed gates there).
    #[arg(long)]
    person_vertical_step: Option<String>,
    /// Print the beam geometry read from every frame (`perception::beams`) against the
    /// sensor's nominal spacing (stderr, one line a frame).
    #[arg(long)]
    beams: bool,
    /// Far proxy: move the host returns the target keeps onto its ring lines, so the
    /// re-sampled frame's rings are cones about the target (`TargetPose::snap_host`).
    #[arg(long)]
    proxy_snap_rings: bool,
    /// Person pass: judge a person piece's clearance against what is left within this
    /// many m of it (`PersonSplit::clearance_window_m`; `inf`: the whole rest, as before).
    #[arg(long)]
    person_clearance_window: Option<f32>,
    /// Person pass: search also the components whose footprint is that of one car
    /// (`PersonSplit::car_length_m` emptied).
    #[arg(long)]
    no_person_car_exemption: bool,
    /// Ablation: no merge-back of fragments after the split passes
    /// (`DetectConfig::merge_back`, see `MergeBack`: pairs within the former element's
    /// reach whose union is one car's footprint or smaller, neither person-shaped, are
    /// joined again).
    #[arg(long)]
    no_merge_back: bool,
    /// Merge-back: join pairs up to at least this far apart (m; `MergeBack::min_reach_m`,
    /// default 0: the former element's reach alone).
    #[arg(long)]
    merge_min_reach: Option<f32>,
    /// Merge-back: join pieces beyond the reach across a gap that missing returns of a scan
    /// line leave: at most this angle of azimuth between them seen from the sensor, at the
    /// same range, the same heights (degrees; `MergeBack::scan_gap_deg`; 0: off).
    #[arg(long)]
    merge_scan_gap: Option<f32>,
    /// Merge-back: join a person-sized piece beyond the reach that lies inside the car the
    /// other would be, completed away from the sensor, at overlapping heights
    /// (`MergeBack::car_extent`; session 13).
    #[arg(long)]
    merge_car_extent: bool,
    /// Person pass: do not cut a person piece from a car-sized component whose rest floats
    /// (lowest return above the person gate's bottom) when the piece lies nearer and reaches
    /// up to it (`PersonSplit::floating_rest`; session 13).
    #[arg(long)]
    person_floating_rest: bool,
    /// Person pass: join cells across at least this gap (m) when looking for person pieces
    /// (`PersonSplit::gap_m`; default the pass's).
    #[arg(long)]
    person_gap: Option<f32>,
    /// Person pass: the horizontal angle between returns of a scan line to expect (degrees;
    /// `PersonSplit::angular_step_deg`, default the pass's): the pass joins cells across
    /// `range × step`, the spacing of one surface's returns.
    #[arg(long)]
    person_angular_step: Option<f32>,
    /// Person pass: search the components longer than this (m; `PersonSplit::min_length_m`,
    /// default the pass's).
    #[arg(long)]
    person_min_length: Option<f32>,
    /// Ablation: the person pass searches only components longer than its `min_length_m`
    /// (1.2 m), not the shorter ones down to `PersonSplit::short_min_length_m` (0.8 m) whose
    /// rest stands upright beside the piece.
    #[arg(long)]
    no_short_person: bool,
    /// Ablation: the person pass's rectangle test takes every cell of the rest near the
    /// piece, the rest's bits smaller than the piece wholly beside it too
    /// (`PersonSplit::stray_window_m` = None).
    #[arg(long)]
    no_person_strays: bool,
    /// Person pass: leave the components whose footprint is that of one car whole (the
    /// blanket exemption of before; `PersonSplit::car_outline_m` = None), instead of
    /// searching them and refusing pieces inside the car the rest would be.
    #[arg(long)]
    person_car_exemption_whole: bool,
    /// Person pass: the car-outline tests on every searched component, not only those whose
    /// footprint is that of one car (`PersonSplit::outline_on_every_component`).
    #[arg(long)]
    person_outline_everywhere: bool,
    /// Person pass: in a component too large for any road user, measure a person piece's
    /// clearance to the convex hull of what is left within this many m of it
    /// (`PersonSplit::structure_window_m`; default the pass's).
    #[arg(long)]
    structure_window: Option<f32>,
    /// Person pass: in a component too large for any road user, the clearance to the hull of
    /// the rest's nearest surface only (`PersonSplit::structure_nearest_surface`).
    #[arg(long)]
    structure_nearest: bool,
    /// Ablation: in components too large for any road user, the person pass's clearance
    /// against the rest's rectangle as in any other component
    /// (`PersonSplit::structure_window_m` = None).
    #[arg(long)]
    no_structure_person: bool,
    /// Ablation: no overhang cut (points high above a vertical gap stay obstacle points).
    #[arg(long)]
    no_overhang: bool,
    /// Growth of the adaptive element's edge per metre of range (m/m; default the
    /// element's 0.025; the traditional variant is not changed).
    #[arg(long)]
    element_slope: Option<f32>,
    /// Score this many proxy cases instead of the labelled frames: real pedestrian
    /// cut-outs placed beside the dev frames' cars and structures (see `eval_proxy`).
    #[arg(long)]
    proxy: Option<usize>,
    /// Seed of the proxy's cases.
    #[arg(long, default_value_t = 2026)]
    proxy_seed: u64,
    /// The LiDARNet objects CSV for the proxy's cut-outs (default: the shared data's).
    #[arg(long)]
    lidarnet: Option<PathBuf>,
    /// Far proxy: place the pedestrians' centres MIN–MAX m from the sensor (default 5–30 m),
    /// reported in 5 m bins.
    #[arg(long, value_parser = super::detect::parse_pair)]
    proxy_range: Option<[f32; 2]>,
    /// Far proxy: re-sample every case (host and pedestrian) as this sensor sees it
    /// (`32`, `40`, `64`, `128` beams, or `mix`: one of the first three drawn per case; see `proxy_sensor`); cases
    /// whose cut-out is too sparse for its rings at the new range are not drawn.
    #[arg(long)]
    proxy_sensor: Option<String>,
    /// Far proxy: the target sensor's mount above the ground, drawn per case (m).
    #[arg(long, value_parser = super::detect::parse_pair, default_value = "1.5,2.5")]
    proxy_mount: [f32; 2],
    /// Proxy: place every pedestrian beside this kind only (`car`, `structure`, `alone`, or
    /// `person`: a group of two on open ground); default: car, structure or alone drawn.
    #[arg(long)]
    proxy_beside: Option<String>,
    /// Proxy: the gap wanted between the neighbour and the body, MIN,MAX (m); default
    /// 0.2–1.5 m (0.2–1.0 m to a companion).
    #[arg(long, value_parser = super::detect::parse_pair)]
    proxy_gap: Option<[f32; 2]>,
    /// Proxy: place every pedestrian on this side of its neighbour (`left`, `right`,
    /// `front`, or `behind`: the neighbour hides part of the body); default: left, right or
    /// front drawn.
    #[arg(long)]
    proxy_side: Option<String>,
    /// Classify with this urban network blob instead of the embedded one (e.g. one that
    /// `train --lodo --lodo-out DIR` wrote without a data set, to score recognition on
    /// objects the network never saw).
    #[arg(long)]
    urban_weights: Option<PathBuf>,
    /// The class decision's thresholds MIN_BETP,MIN_MARGIN, below which the answer is
    /// unknown (default the urban profile's, 0,0 since session 10: the best class is named;
    /// `0.4,0.05` is the rule before).
    #[arg(long, value_parser = parse_rule)]
    decision_rule: Option<[f32; 2]>,
    /// Perturbation: the sensor mounted pitched and rolled by PITCH_DEG,ROLL_DEG (positive
    /// pitch nose down, positive roll left side up); points and labels turn about the
    /// sensor's origin (`perturb`). Also with `--proxy`.
    #[arg(long, value_parser = super::perturb::parse_tilt, allow_hyphen_values = true)]
    tilt: Option<(f32, f32)>,
    /// Perturbation: Gaussian noise of this σ (m) along each return's ray (seeded).
    #[arg(long, value_parser = super::perturb::parse_noise)]
    range_noise: Option<f32>,
    /// Perturbation: drop this share of the returns, in runs of RUN azimuth steps of one
    /// scan line (default 1; seeded): SHARE[,RUN].
    #[arg(long, value_parser = super::perturb::parse_dropout)]
    dropout: Option<(f32, u32)>,
    #[command(flatten)]
    ground: super::detect::GroundArgs,
    /// Seed of `--range-noise` and `--dropout`.
    #[arg(long, default_value_t = 2026)]
    perturb_seed: u64,
}

/// Parse `MIN_BETP,MIN_MARGIN`: two numbers in 0..=1.
fn parse_rule(s: &str) -> Result<[f32; 2], String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|t| t.trim().parse::<f32>().map_err(|e| format!("`{t}`: {e}")))
        .collect::<Result<_, _>>()?;
    match v.as_slice() {
        [a, b] if (0.0..=1.0).contains(a) && (0.0..=1.0).contains(b) => Ok([*a, *b]),
        _ => Err("expected MIN_BETP,MIN_MARGIN, both 0..=1".into()),
    }
}

/// The urban classifier: the embedded network, or the blob at `weights`.
///
/// # Errors
/// The file does not read, its blob is refused, or it is not an urban network.
pub fn urban_classifier(
    weights: Option<&std::path::Path>,
    rule: Option<[f32; 2]>,
) -> anyhow::Result<crate::fusion::classify::Classifier> {
    use crate::fusion::classify::{Classifier, ClassifierConfig};
    use crate::nn::Profile;
    let mut config = ClassifierConfig::for_profile(Profile::Urban)
        .map_err(|e| anyhow::anyhow!("classifier: {e}"))?;
    if let Some([betp, margin]) = rule {
        config.rule.min_betp = f64::from(betp);
        config.rule.min_margin = f64::from(margin);
    }
    let net = match weights {
        None => crate::nn::blob::parse(Profile::Urban.embedded_blob())
            .map_err(|e| anyhow::anyhow!("classifier: {e}"))?,
        Some(path) => urban_blob(path)?,
    };
    Classifier::with(net, config).map_err(|e| anyhow::anyhow!("classifier: {e}"))
}

/// The urban network of the blob file at `path`.
fn urban_blob(path: &std::path::Path) -> anyhow::Result<crate::nn::QuantNet> {
    use crate::nn::Profile;
    let bytes = std::fs::read(path)
        .map_err(|e| anyhow::anyhow!("--urban-weights {}: {e}", path.display()))?;
    let net = crate::nn::blob::parse(&bytes)
        .map_err(|e| anyhow::anyhow!("--urban-weights {}: {e}", path.display()))?;
    if net.profile != Profile::Urban {
        bail!("--urban-weights {}: not an urban network", path.display());
    }
    Ok(net)
}

/// Names of the timed stages, in pipeline order.
pub const STAGES: [&str; 6] = ["grid", "ground", "occupancy", "morph", "cluster", "finish"];

/// Run every stage on `points`, timing each (seconds).
pub fn timed_process(det: &mut Detector<'_>, points: &[crate::point::Point]) -> [f64; 6] {
    let mut t = [0.0; 6];
    let mut lap = |k: usize, start: Instant| t[k] = start.elapsed().as_secs_f64();
    let s = Instant::now();
    det.bin(points);
    lap(0, s);
    let s = Instant::now();
    det.segment_ground();
    lap(1, s);
    let s = Instant::now();
    det.occupancy(points);
    lap(2, s);
    let s = Instant::now();
    det.morphology();
    lap(3, s);
    let s = Instant::now();
    det.cluster(points);
    lap(4, s);
    let s = Instant::now();
    det.finish(points);
    lap(5, s);
    t
}

/// Match gate of a labelled object (m): `max(1, half its longer side)`.
pub fn gate(l: &Labelled) -> f32 {
    (0.5 * l.size[0].max(l.size[1])).max(1.0)
}

fn dist_xy(o: &Obstacle, l: &Labelled) -> f32 {
    (o.bbox.x - l.center[0]).hypot(o.bbox.y - l.center[1])
}

/// Greedy matching: for each object (nearest first) the nearest free detection in its gate.
/// Returns, per object, the index of its detection.
pub fn match_objects(objects: &[Labelled], dets: &[&Obstacle]) -> Vec<Option<usize>> {
    let mut order: Vec<usize> = (0..objects.len()).collect();
    order.sort_by(|&a, &b| {
        let r = |l: &Labelled| l.center[0].hypot(l.center[1]);
        r(&objects[a]).total_cmp(&r(&objects[b]))
    });
    let mut used = vec![false; dets.len()];
    let mut out = vec![None; objects.len()];
    for i in order {
        let mut best: Option<(usize, f32)> = None;
        for (j, d) in dets.iter().enumerate() {
            let dist = dist_xy(d, &objects[i]);
            if !used[j] && dist <= gate(&objects[i]) && best.is_none_or(|(_, b)| dist < b) {
                best = Some((j, dist));
            }
        }
        if let Some((j, _)) = best {
            used[j] = true;
            out[i] = Some(j);
        }
    }
    out
}

/// Counts for one morphology variant.
#[derive(Debug, Default, Clone)]
pub struct Score {
    /// Scored objects per class (car, pedestrian, cyclist).
    pub objects: [usize; 3],
    /// Matched by a kept obstacle.
    pub detected: [usize; 3],
    /// Matched by a candidate before the evidence fusion.
    pub candidates: [usize; 3],
    /// Kept obstacles on Argoverse 2.
    pub av2_kept: usize,
    /// Of which false (no labelled object).
    pub av2_false: usize,
    /// Kept obstacles on KITTI matching no labelled object (not judged).
    pub kitti_unmatched: usize,
    /// Kept obstacles on KITTI.
    pub kitti_kept: usize,
    /// Kept obstacles on frames that label every point, by the group of class most of their
    /// points carry ([`super::eval_semantic::GROUPS`], then not found).
    pub semantic_kept: [usize; super::eval_semantic::UNFOUND + 1],
    /// Of which matching no labelled object.
    pub semantic_unmatched: [usize; super::eval_semantic::UNFOUND + 1],
    /// Recognition: matched scored objects whose class decision equals the label.
    pub recognised: usize,
    /// Matched scored objects decided *unknown*.
    pub unknown: usize,
    /// Confusion of matched scored objects: rows truth (car, pedestrian, cyclist), columns
    /// the urban profile's classes then unknown.
    pub confusion: [[usize; 6]; 3],
    /// Scored objects split into several obstacles.
    pub split: usize,
    /// Obstacles holding two or more labelled centres.
    pub merged: usize,
    /// Per-stage seconds summed over frames.
    pub stage_sum: [f64; 6],
    /// Per-stage worst seconds.
    pub stage_max: [f64; 6],
    /// Worst whole-frame seconds.
    pub total_max: f64,
    /// Frames.
    pub frames: usize,
    /// Kept obstacles over all frames (detections per frame = this / frames).
    pub kept: usize,
    /// Kept obstacles centred inside a scored object's box grown by 0.3 m.
    pub on_objects: usize,
    /// Scored objects holding at least one kept obstacle centre in that grown box.
    pub objects_hit: usize,
    /// Σ ground-plane distance from a matched obstacle's box centre to its object's centre,
    /// per class (car, pedestrian, cyclist).
    pub centre_err: [f64; 3],
    /// Missed scored objects by the stage that lost them ([`MISS_STAGES`]).
    pub missed_at: [usize; MISS_STAGES.len()],
}

/// The stages that can lose an object, in pipeline order (`eval --verbose` names the stage of
/// each miss; the report counts them per data set):
/// - `ground`: none of its points is an obstacle point (ground, too high, or an overhang);
/// - `unlabelled`: its obstacle points lie in no labelled cluster (over `max_clusters`);
/// - `small`: its main cluster has fewer than `min_cluster_points` points, or lies wholly in
///   the margin, or has no box;
/// - `effective`: the front/top-view evidence rejected its main cluster;
/// - `merged`: its main cluster is kept, but less than half of that cluster's points are the
///   object's (joined with something else), or the cluster matched another object;
/// - `fragment`: its main cluster holds less than half of its obstacle points;
/// - `box`: its main cluster is kept and mostly its own, but the box centre lies outside the
///   gate (a partial view boxed on its visible part).
pub const MISS_STAGES: [&str; 7] = [
    "ground",
    "unlabelled",
    "small",
    "effective",
    "merged",
    "fragment",
    "box",
];

/// The stage that lost labelled object `l` ([`MISS_STAGES`] index), from the detector's state
/// after the frame; `taken` lists the clusters of kept obstacles matched to other objects.
/// Also a note for `--verbose`: the main cluster's box and how many of the object's obstacle
/// points it holds.
pub(crate) fn miss_stage(
    f: &LabelledFrame,
    det: &Detector<'_>,
    l: &Labelled,
    taken: &[u16],
) -> (usize, String) {
    let (stage, o, n_main, n_obj) = miss_stage_of(f, det, l, taken);
    let note = match o {
        Some(o) => format!(
            "{n_main} of its {n_obj} obstacle points in a cluster of {} points, box ({:.2}, {:.2}) {:.1}x{:.1}",
            o.features.points, o.bbox.x, o.bbox.y, o.bbox.length, o.bbox.width
        ),
        None => format!("{n_main} of its {n_obj} obstacle points in its main cluster"),
    };
    (stage, note)
}

/// [`miss_stage`] without the note: the stage, the main cluster's obstacle, the object's
/// obstacle points in it and in all.
pub(crate) fn miss_stage_of<'d>(
    f: &LabelledFrame,
    det: &'d Detector<'_>,
    l: &Labelled,
    taken: &[u16],
) -> (usize, Option<&'d Obstacle>, usize, usize) {
    // Labels of the object's obstacle points: (label, count), few distinct.
    let mut counts: Vec<(u16, usize)> = Vec::new();
    let mut obstacle_points = 0;
    for (i, p) in f.points.iter().enumerate() {
        if !l.contains(p) || !det.is_obstacle_point(i) {
            continue;
        }
        obstacle_points += 1;
        let lab = det.point_label(i);
        match counts.iter_mut().find(|(k, _)| *k == lab) {
            Some(c) => c.1 += 1,
            None => counts.push((lab, 1)),
        }
    }
    if obstacle_points == 0 {
        return (0, None, 0, 0);
    }
    let Some(&(main, n_main)) = counts
        .iter()
        .filter(|(k, _)| *k != crate::perception::cluster::NO_LABEL)
        .max_by_key(|(_, n)| *n)
    else {
        return (1, None, 0, obstacle_points);
    };
    let Some(o) = det.obstacles().iter().find(|o| o.cluster == main) else {
        return (2, None, n_main, obstacle_points);
    };
    let stage = if !o.verdict.keep {
        3
    } else if 2 * n_main < o.features.points.max(1) as usize || taken.contains(&main) {
        4
    } else if 2 * n_main < obstacle_points {
        5
    } else {
        6
    };
    (stage, Some(o), n_main, obstacle_points)
}

fn class_index(c: Class) -> Option<usize> {
    match c {
        Class::Car => Some(0),
        Class::Pedestrian => Some(1),
        Class::Cyclist => Some(2),
        _ => None,
    }
}

/// Score one frame's detections into `s`. Returns a one-line summary.
pub fn score_frame(
    f: &LabelledFrame,
    det: &Detector<'_>,
    min_points: usize,
    s: &mut Score,
) -> String {
    let obstacles = det.obstacles();
    let roi = det.config().roi;
    let in_roi = |l: &Labelled| {
        l.center[0] >= roi.x_min
            && l.center[0] < roi.x_max
            && l.center[1] >= roi.y_min
            && l.center[1] < roi.y_max
    };
    let scored: Vec<Labelled> = f
        .labels
        .iter()
        .filter(|l| l.class.is_scored() && in_roi(l) && l.count_inside(&f.points) >= min_points)
        .copied()
        .collect();
    let kept: Vec<&Obstacle> = obstacles.iter().filter(|o| o.verdict.keep).collect();
    let all: Vec<&Obstacle> = obstacles.iter().collect();
    let m_kept = match_objects(&scored, &kept);
    let m_all = match_objects(&scored, &all);
    let taken: Vec<u16> = m_kept.iter().flatten().map(|&j| kept[j].cluster).collect();
    let mut line = String::new();
    for (i, l) in scored.iter().enumerate() {
        let Some(k) = class_index(l.class) else {
            continue;
        };
        s.objects[k] += 1;
        s.detected[k] += m_kept[i].is_some() as usize;
        if let Some(j) = m_kept[i] {
            s.centre_err[k] += f64::from(dist_xy(kept[j], l));
            let b = &kept[j].bbox;
            line.push_str(&format!(
                "\n    {} at ({:.2}, {:.2}) {:.1}x{:.1} yaw {:.2}: box ({:.2}, {:.2}) {:.1}x{:.1} yaw {:.2} class {}, error {:.2} m",
                l.class.name(),
                l.center[0],
                l.center[1],
                l.size[0],
                l.size[1],
                l.yaw,
                b.x,
                b.y,
                b.length,
                b.width,
                b.yaw,
                kept[j].class.class.map_or(-1, i32::from),
                dist_xy(kept[j], l)
            ));
        } else {
            let (stage, note) = miss_stage(f, det, l, &taken);
            s.missed_at[stage] += 1;
            line.push_str(&format!(
                "\n    {} at ({:.2}, {:.2}) {:.1}x{:.1}: missed ({}, {} points; {note})",
                l.class.name(),
                l.center[0],
                l.center[1],
                l.size[0],
                l.size[1],
                MISS_STAGES[stage],
                l.count_inside(&f.points)
            ));
        }
        if let Some(j) = m_kept[i] {
            // Urban profile order: car, pedestrian, cyclist, other_vehicle, other.
            let col = kept[j].class.class.map_or(5, |c| (c as usize).min(4));
            s.confusion[k][col] += 1;
            s.recognised += (col == k) as usize;
            s.unknown += (col == 5) as usize;
        }
        s.candidates[k] += m_all[i].is_some() as usize;
        let grown = Labelled {
            size: [l.size[0] + 0.6, l.size[1] + 0.6, l.size[2] + 0.6],
            ..*l
        };
        let inside = kept
            .iter()
            .filter(|o| {
                grown.contains(&crate::point::Point::new(
                    o.bbox.x,
                    o.bbox.y,
                    l.center[2],
                    0.0,
                ))
            })
            .count();
        s.split += (inside > 1) as usize;
        if inside > 1 {
            line.push_str(&format!(
                "\n    {} at ({:.2}, {:.2}): {inside} obstacles centred on it",
                l.class.name(),
                l.center[0],
                l.center[1]
            ));
            // Each obstacle centred on it (session 13): its returns' range, bearing, heights
            // above the ground, extent along and across the labelled box, and its box.
            let (c, sn) = (l.yaw.cos(), l.yaw.sin());
            let geom = det.geometry();
            for o in kept.iter().filter(|o| {
                grown.contains(&crate::point::Point::new(
                    o.bbox.x,
                    o.bbox.y,
                    l.center[2],
                    0.0,
                ))
            }) {
                let mut n = 0usize;
                let (mut r0, mut r1, mut b0, mut b1) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
                let (mut z0, mut z1, mut u0, mut u1, mut w0, mut w1) =
                    (f32::MAX, f32::MIN, f32::MAX, f32::MIN, f32::MAX, f32::MIN);
                let ref_b = o.bbox.y.atan2(o.bbox.x);
                for (i, p) in f.points.iter().enumerate() {
                    if !det.is_obstacle_point(i) || det.point_label(i) != o.cluster {
                        continue;
                    }
                    n += 1;
                    let r = p.x.hypot(p.y);
                    let b = crate::decide::track::wrap_angle(p.y.atan2(p.x) - ref_b);
                    let g = geom
                        .cell_index(p.x, p.y)
                        .and_then(|ci| det.ground().ground_height(ci))
                        .unwrap_or(f32::NAN);
                    let (dx, dy) = (p.x - l.center[0], p.y - l.center[1]);
                    let (u, w) = (dx * c + dy * sn, -dx * sn + dy * c);
                    r0 = r0.min(r);
                    r1 = r1.max(r);
                    b0 = b0.min(b);
                    b1 = b1.max(b);
                    z0 = z0.min(p.z - g);
                    z1 = z1.max(p.z - g);
                    u0 = u0.min(u);
                    u1 = u1.max(u);
                    w0 = w0.min(w);
                    w1 = w1.max(w);
                }
                line.push_str(&format!(
                    "\n      piece cl {} pts {n}: range {r0:.2}-{r1:.2} bearing {:.2}..{:.2} deg (centre {:.2}) z {z0:.2}-{z1:.2} along {u0:.2}..{u1:.2} across {w0:.2}..{w1:.2}; box ({:.2},{:.2}) {:.1}x{:.1} class {:?}",
                    o.cluster, b0.to_degrees() + ref_b.to_degrees(), b1.to_degrees() + ref_b.to_degrees(), ref_b.to_degrees(),
                    o.bbox.x, o.bbox.y, o.bbox.length, o.bbox.width, o.class.class
                ));
            }
        }
        s.on_objects += inside;
        s.objects_hit += (inside > 0) as usize;
    }
    s.kept += kept.len();
    // Matching against every labelled object (any class, any size) for false detections.
    let any = match_objects(&f.labels, &kept);
    let mut matched = vec![false; kept.len()];
    for j in any.into_iter().flatten() {
        matched[j] = true;
    }
    let mut unexplained = 0;
    for (j, o) in kept.iter().enumerate() {
        let c = crate::point::Point::new(o.bbox.x, o.bbox.y, o.bbox.z, 0.0);
        let in_box = f.labels.iter().any(|l| {
            let tall = Labelled {
                size: [l.size[0], l.size[1], l.size[2] + 2.0],
                ..*l
            };
            tall.contains(&c)
        });
        if !matched[j] && !in_box {
            unexplained += 1;
        }
        let holds = f
            .labels
            .iter()
            .filter(|l| {
                let (cs, sn) = (o.bbox.yaw.cos(), o.bbox.yaw.sin());
                let (dx, dy) = (l.center[0] - o.bbox.x, l.center[1] - o.bbox.y);
                (dx * cs + dy * sn).abs() <= o.bbox.length * 0.5
                    && (-dx * sn + dy * cs).abs() <= o.bbox.width * 0.5
            })
            .count();
        s.merged += (holds >= 2) as usize;
    }
    if let Some(classes) = &f.point_classes {
        let groups = super::eval_semantic::kept_groups(f, classes, det, &kept);
        for (j, &g) in groups.iter().enumerate() {
            s.semantic_kept[g] += 1;
            if !matched[j] {
                s.semantic_unmatched[g] += 1;
                let b = &kept[j].bbox;
                line.push_str(&format!(
                    "\n    unmatched obstacle at ({:.2}, {:.2}) {:.1}x{:.1}x{:.1}: mostly {}",
                    b.x,
                    b.y,
                    b.length,
                    b.width,
                    b.height,
                    super::eval_semantic::GROUPS
                        .get(g)
                        .copied()
                        .unwrap_or("points not found")
                ));
            }
        }
    }
    if f.source == "argoverse2" {
        s.av2_kept += kept.len();
        s.av2_false += unexplained;
    } else {
        s.kitti_kept += kept.len();
        s.kitti_unmatched += unexplained;
    }
    let found = m_kept.iter().filter(|m| m.is_some()).count();
    let details = std::mem::take(&mut line);
    line.push_str(&format!(
        "{}/{}: scored {} found {} kept {} unexplained {}{details}",
        f.source,
        f.name,
        scored.len(),
        found,
        kept.len(),
        unexplained
    ));
    line
}

fn pct(a: usize, b: usize) -> String {
    if b == 0 {
        "   -  ".into()
    } else {
        format!("{:5.1}%", 100.0 * a as f64 / b as f64)
    }
}

/// Print the report of both variants.
pub fn print_report(variants: &[(&str, Score)], min_points: usize) {
    println!("scored objects: car/pedestrian/cyclist, centre in ROI, >= {min_points} points in box; gate max(1 m, half longer side)");
    println!(
        "{:<12} {:>9} {:>9} {:>9} {:>9} {:>11} {:>9} {:>7} {:>7} {:>10}",
        "morphology",
        "recall",
        "car",
        "ped",
        "cyclist",
        "candidates",
        "AV2 prec",
        "split",
        "merged",
        "unmatched*"
    );
    for (name, s) in variants {
        let tot = s.objects.iter().sum::<usize>();
        let det = s.detected.iter().sum::<usize>();
        let cand = s.candidates.iter().sum::<usize>();
        println!(
            "{:<12} {:>9} {:>9} {:>9} {:>9} {:>11} {:>9} {:>7} {:>7} {:>10}",
            name,
            format!("{det}/{tot}"),
            pct(s.detected[0], s.objects[0]),
            pct(s.detected[1], s.objects[1]),
            pct(s.detected[2], s.objects[2]),
            pct(cand, tot),
            pct(s.av2_kept - s.av2_false, s.av2_kept),
            s.split,
            s.merged,
            format!("{}/{}", s.kitti_unmatched, s.kitti_kept),
        );
    }
    println!("* KITTI obstacles matching no label (KITTI labels only some classes in the camera view: not judged)");
    for (name, s) in variants {
        if s.semantic_kept.iter().sum::<usize>() > 0 {
            println!(
                "{name:<12} SemanticKITTI kept obstacles by their points' class: {}; of which matching no label: {}",
                super::eval_semantic::line(&s.semantic_kept),
                super::eval_semantic::line(&s.semantic_unmatched)
            );
        }
    }
    for (name, s) in variants {
        let matched: usize = s.detected.iter().sum();
        println!(
            "{name:<12} recognition (urban profile, matched objects): {}/{} = {} correct, {} unknown",
            s.recognised,
            matched,
            pct(s.recognised, matched),
            s.unknown
        );
        println!(
            "{:<14} {:>6} {:>6} {:>6} {:>6} {:>6} {:>7}",
            "  truth\\pred", "car", "ped", "cycl", "o.veh", "other", "unknown"
        );
        for (k, row) in ["car", "pedestrian", "cyclist"]
            .iter()
            .zip(s.confusion.iter())
        {
            println!(
                "  {k:<12} {:>6} {:>6} {:>6} {:>6} {:>6} {:>7}",
                row[0], row[1], row[2], row[3], row[4], row[5]
            );
        }
    }
    for (name, s) in variants {
        let n = s.frames.max(1) as f64;
        let mut line = format!("{name:<12} ms/frame mean:");
        for (k, st) in STAGES.iter().enumerate() {
            line.push_str(&format!(" {st} {:.3}", 1e3 * s.stage_sum[k] / n));
        }
        line.push_str(&format!(
            " | total {:.3} (max {:.3}) over {} frames",
            1e3 * s.stage_sum.iter().sum::<f64>() / n,
            1e3 * s.total_max,
            s.frames
        ));
        println!("{line}");
    }
}

/// One morphology variant's scores: pooled, and per data set (in order of first appearance).
#[derive(Debug, Default, Clone)]
pub struct VariantScores {
    /// All frames together.
    pub pooled: Score,
    /// Per data set (`LabelledFrame::source`).
    pub by_source: Vec<(&'static str, Score)>,
}

/// The two morphology variants: the adaptive element (its slope replaced when given) and
/// the traditional one.
pub fn variants(slope: Option<f32>) -> [(&'static str, Element); 2] {
    let mut adaptive = Element::ADAPTIVE;
    if let (Some(s), Element::DepthAdaptive { slope: to, .. }) = (slope, &mut adaptive) {
        *to = s;
    }
    [
        ("adaptive", adaptive),
        ("traditional", Element::TRADITIONAL),
    ]
}

/// Evaluate `frames` with both morphology variants.
///
/// # Errors
/// A configuration the budget refuses.
pub fn evaluate(
    frames: &[LabelledFrame],
    base: DetectConfig,
    min_points: usize,
    verbose: bool,
) -> anyhow::Result<Vec<(&'static str, VariantScores)>> {
    evaluate_with(
        frames,
        base,
        min_points,
        verbose,
        None,
        urban_classifier(None, None)?,
    )
}

/// [`evaluate`] with the adaptive element's slope replaced when `slope` is given.
///
/// # Errors
/// A configuration the budget refuses.
pub fn evaluate_with(
    frames: &[LabelledFrame],
    base: DetectConfig,
    min_points: usize,
    verbose: bool,
    slope: Option<f32>,
    classifier: crate::fusion::classify::Classifier,
) -> anyhow::Result<Vec<(&'static str, VariantScores)>> {
    let mut storage = DetectorStorage::new();
    let mut out = Vec::new();
    for (name, element) in variants(slope) {
        let cfg = DetectConfig {
            element,
            report_rejected: true,
            ..base
        };
        let mut det = Detector::new(cfg, storage.buffers())
            .map_err(|e| anyhow::anyhow!("configuration: {e}"))?;
        det.set_classifier(Some(classifier));
        let mut v = VariantScores::default();
        for f in frames {
            let t = timed_process(&mut det, &f.points);
            let s = &mut v.pooled;
            for (k, tk) in t.iter().enumerate() {
                s.stage_sum[k] += tk;
                s.stage_max[k] = s.stage_max[k].max(*tk);
            }
            s.total_max = s.total_max.max(t.iter().sum());
            s.frames += 1;
            let line = score_frame(f, &det, min_points, s);
            if !v.by_source.iter().any(|(n, _)| *n == f.source) {
                v.by_source.push((f.source, Score::default()));
            }
            if let Some((_, ds)) = v.by_source.iter_mut().find(|(n, _)| *n == f.source) {
                ds.frames += 1;
                score_frame(f, &det, min_points, ds);
            }
            if verbose {
                println!("{name:<12} {line}");
            }
        }
        out.push((name, v));
    }
    Ok(out)
}

fn ratio(a: f64, b: usize) -> String {
    if b == 0 {
        "-".into()
    } else {
        format!("{:.2}", a / b as f64)
    }
}

/// One summary row: recall by class, detections per frame, per object, mean centre error
/// per class (m), recognition.
pub fn summary_row(variant: &str, data: &str, s: &Score) -> String {
    let tot = s.objects.iter().sum::<usize>();
    let det = s.detected.iter().sum::<usize>();
    format!(
        "| {variant} | {data} | {} | {det}/{tot} | {}/{} | {}/{} | {}/{} | {} | {} | {} | {} | {}/{} |",
        s.frames,
        s.detected[0],
        s.objects[0],
        s.detected[1],
        s.objects[1],
        s.detected[2],
        s.objects[2],
        ratio(s.kept as f64, s.frames),
        ratio(s.on_objects as f64, s.objects_hit),
        ratio(s.centre_err[0], s.detected[0]),
        ratio(s.centre_err[1], s.detected[1]),
        s.recognised,
        det,
    )
}

/// Print the per-data-set summary table (Markdown) of every variant.
pub fn print_summary(variants: &[(&str, VariantScores)]) {
    println!("| morphology | data | frames | recall | car | pedestrian | cyclist | det/frame | per object | centre err car (m) | centre err ped (m) | recognised |");
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    for (name, v) in variants {
        for (src, s) in &v.by_source {
            println!("{}", summary_row(name, src, s));
        }
        println!("{}", summary_row(name, "all", &v.pooled));
    }
    println!("per object: kept obstacles centred in a scored object's box grown by 0.3 m, per object holding one");
    println!("missed objects by the stage that lost them (eval --verbose names each):");
    for (name, v) in variants {
        for (src, s) in v
            .by_source
            .iter()
            .map(|(n, s)| (*n, s))
            .chain(core::iter::once(("all", &v.pooled)))
        {
            let mut line = format!("  {name:<12} {src:<14}");
            for (k, st) in MISS_STAGES.iter().enumerate() {
                line.push_str(&format!(" {st} {}", s.missed_at[k]));
            }
            println!("{line}");
        }
    }
}

/// `eval --proxy N`: draw the cases with the reference configuration, score both variants
/// of `cfg` on them.
fn proxy(
    frames: &[LabelledFrame],
    peds: &[super::eval_proxy::PedSource],
    reference: DetectConfig,
    cfg: DetectConfig,
    a: &Args,
    n: usize,
    perturb: super::perturb::Perturb,
) -> anyhow::Result<ExitCode> {
    use super::eval_proxy as p;
    if n == 0 {
        bail!("--proxy needs at least one case");
    }
    let sensor = match a.proxy_sensor.as_deref() {
        None => None,
        Some("mix") => Some(None),
        Some(name) => match super::proxy_sensor::target_sensor(name) {
            Some(i) => Some(Some(i)),
            None => bail!("--proxy-sensor: `{name}` is none of 32, 40, 64, 128, mix"),
        },
    };
    if sensor.is_some() && a.keep_rings > 1 {
        bail!("--proxy-sensor re-samples the hosts itself: give it without --keep-rings");
    }
    let opts = p::ProxyOptions {
        cases: n,
        seed: a.proxy_seed,
        keep_rings: a.keep_rings,
        z_offset: a.z_offset,
        range_m: a.proxy_range.map(|[lo, hi]| (lo, hi)),
        sensor,
        mount_m: (a.proxy_mount[0], a.proxy_mount[1]),
        beside: match a.proxy_beside.as_deref() {
            None => None,
            Some(name) => match p::Beside::parse(name) {
                Some(b) => Some(b),
                None => bail!("--proxy-beside: `{name}` is none of car, structure, alone, person"),
            },
        },
        gap_m: a.proxy_gap.map(|[lo, hi]| (lo, hi)),
        side: match a.proxy_side.as_deref() {
            None => None,
            Some(name) => match p::SIDES.iter().position(|s| *s == name) {
                Some(i) => Some(i),
                None => bail!("--proxy-side: `{name}` is none of {}", p::SIDES.join(", ")),
            },
        },
        perturb,
        beams: a.beams,
        snap_rings: a.proxy_snap_rings,
    };
    let mut storage = DetectorStorage::new();
    let reference = p::reference_config(reference);
    let (cases, rejected) = p::draw_cases(frames, peds, reference, &opts, &mut storage)?;
    let lidarnet = peds.iter().filter(|s| s.kind == "lidarnet").count();
    println!(
        "proxy: {} cases (seed {}) on {} host frames, {} pedestrian cut-outs ({} LiDARNet, {} dev); draws refused: {}",
        cases.len(),
        a.proxy_seed,
        frames.len(),
        peds.len(),
        lidarnet,
        peds.len() - lidarnet,
        rejected
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    for (name, element) in variants(a.element_slope) {
        let c = DetectConfig { element, ..cfg };
        let verbose = a.verbose.then_some(name);
        let classifier = urban_classifier(a.urban_weights.as_deref(), a.decision_rule)?;
        let scores = p::score_cases(
            &cases,
            frames,
            peds,
            c,
            &opts,
            &mut storage,
            verbose,
            classifier,
        )?;
        p::print_scores(name, &scores);
    }
    Ok(ExitCode::SUCCESS)
}

/// One frame's beam geometry for the `--beams` lines.
pub fn beams_note(g: Option<crate::perception::beams::BeamGeometry>) -> String {
    match g {
        None => "estimate unknown".into(),
        Some(g) => format!(
            "estimate {:.2} / {} deg, sensor z {:.2} ({} ring gaps, {} returns)",
            g.vertical_step_deg,
            g.azimuth_step_deg
                .map_or("unknown".into(), |a| format!("{a:.2}")),
            g.sensor_z_m,
            g.ring_gaps,
            g.samples
        ),
    }
}

/// Every `k`-th laser ring of a scan stored ring by ring with the azimuth rising along each
/// ring (KITTI, SemanticKITTI): a new ring starts where the azimuth falls by more than 1 rad
/// (the wrap at ±180°, or the edge of a camera-cropped view).
pub fn keep_rings(points: &[crate::point::Point], k: usize) -> Vec<crate::point::Point> {
    let mut out = Vec::with_capacity(points.len() / k.max(1) + 1);
    let (mut ring, mut prev) = (0usize, None::<f32>);
    for p in points {
        let a = p.y.atan2(p.x);
        if prev.is_some_and(|q| q - a > 1.0) {
            ring += 1;
        }
        prev = Some(a);
        if ring % k.max(1) == 0 {
            out.push(*p);
        }
    }
    out
}

/// Entry point.
///
/// # Errors
/// Bad arguments, unreadable data, or no data at all.
pub fn main(args: &[String]) -> anyhow::Result<ExitCode> {
    let a = match super::parse_args::<Args>("eval", args) {
        Ok(a) => a,
        Err(code) => return Ok(code),
    };
    let (mut kitti, mut argo, mut sk) = (
        a.kitti.clone(),
        a.argoverse.clone(),
        a.semantickitti.clone(),
    );
    if kitti.is_empty() && argo.is_empty() && sk.is_empty() {
        let Some(d) = dataset::shared_lidar_dir() else {
            bail!("no --kitti / --argoverse given and ../shared/data/lidar not found");
        };
        kitti = vec![
            d.join("kitti_full/training"),
            d.join("kitti_reduced/training"),
        ];
        argo = vec![d.join("argoverse2")];
        sk = vec![d.join("semantickitti")];
    }
    let mut frames = Vec::new();
    for k in &kitti {
        frames.extend(dataset::load_kitti(k)?);
    }
    for g in &argo {
        frames.extend(dataset::load_argoverse(g)?);
    }
    for d in &sk {
        frames.extend(dataset::load_semantickitti(d)?);
    }
    if frames.is_empty() {
        bail!("no frames found");
    }
    // The proxy's cut-outs come from the frames as recorded (the proxy thins them itself).
    let proxy_peds = match a.proxy {
        Some(_) => {
            let csv = match &a.lidarnet {
                Some(p) => p.clone(),
                None => dataset::shared_lidar_dir()
                    .map(|d| d.join("lidarnet_objects/lidarnet_objects.csv"))
                    .ok_or_else(|| {
                        anyhow::anyhow!("--lidarnet not given and ../shared/data/lidar not found")
                    })?,
            };
            let mut peds = super::eval_proxy::load_lidarnet_peds(&csv)?;
            peds.extend(super::eval_proxy::dev_peds(&frames));
            peds
        }
        None => Vec::new(),
    };
    if a.keep_rings == 0 {
        bail!("--keep-rings must be at least 1");
    }
    if a.keep_rings > 1 {
        for f in &mut frames {
            if f.source != "argoverse2" {
                f.points = keep_rings(&f.points, a.keep_rings);
            }
        }
    }
    let perturb = super::perturb::Perturb {
        tilt: a.tilt.unwrap_or((0.0, 0.0)),
        range_noise_m: a.range_noise.unwrap_or(0.0),
        dropout: a.dropout.unwrap_or((0.0, 1)),
        seed: a.perturb_seed,
    };
    // The labelled frames perturbed in their own frame (before `--z-offset`); the proxy
    // perturbs each case as it scores it, on cases drawn from the frames as recorded.
    if a.proxy.is_none() && !perturb.is_identity() {
        for (k, f) in frames.iter_mut().enumerate() {
            let o = super::perturb::sensor_origin(f.source);
            let (el, az, _) = super::eval_proxy::host_sensor(f.source);
            let rings = if f.source == "argoverse2" {
                1
            } else {
                a.keep_rings
            };
            let steps = (el * rings as f32, az);
            // Dropout and noise first; the tilt then turns points and labels together. The
            // upright box around a turned one also holds ground returns below its low
            // corners, so whether an object is scored is judged on its own box before the
            // turn (the points in it are the points in the turned box): a label whose box
            // holds fewer than `--min-points` is not scored (class `other`), as untilted.
            let untilted = super::perturb::Perturb {
                tilt: (0.0, 0.0),
                ..perturb
            };
            untilted.points(&mut f.points, o, steps, k as u64);
            let counts: Vec<usize> = f.labels.iter().map(|l| l.count_inside(&f.points)).collect();
            let turn = super::perturb::Perturb {
                tilt: perturb.tilt,
                ..super::perturb::Perturb::default()
            };
            turn.points(&mut f.points, o, steps, k as u64);
            for (l, n) in f.labels.iter_mut().zip(counts) {
                turn.label(l, o);
                if l.class.is_scored() && n < a.min_points {
                    l.class = dataset::Class::Other;
                }
            }
        }
    }
    if a.z_offset != 0.0 {
        if !a.z_offset.is_finite() {
            bail!("--z-offset must be finite");
        }
        for f in &mut frames {
            f.points.iter_mut().for_each(|p| p.z += a.z_offset);
            f.labels.iter_mut().for_each(|l| l.center[2] += a.z_offset);
        }
    }
    let mut cfg = a.grid.checked_config()?;
    let reference = cfg;
    if let Some(v) = a.element_slope {
        if !(v.is_finite() && (0.0..=0.2).contains(&v)) {
            bail!("--element-slope must be a number of m/m in 0..=0.2");
        }
    }
    if a.no_margin {
        cfg.roi_margin_m = 0.0;
    }
    if a.box_from_cells {
        cfg.box_from_points = false;
    }
    if let Some(arg) = a.person_vertical_step.as_deref() {
        let (auto, num) = match arg.strip_prefix("auto") {
            Some(rest) => (
                true,
                rest.strip_prefix(',')
                    .unwrap_or(if rest.is_empty() { "0" } else { rest }),
            ),
            None => (false, arg),
        };
        let v: f32 = num.parse().map_err(|_| {
            anyhow::anyhow!("--person-vertical-step takes degrees, auto or auto,DEG")
        })?;
        if !(v.is_finite() && (0.0..=10.0).contains(&v)) {
            bail!("--person-vertical-step must be a number of degrees in 0..=10");
        }
        if let Some(ps) = cfg.split.as_mut().and_then(|sp| sp.person.as_mut()) {
            ps.vertical_step_deg = v;
            ps.vertical_step_from_frame = auto;
        }
    }
    if let Some(v) = a.person_clearance_window {
        if v.is_nan() || v <= 0.0 {
            bail!("--person-clearance-window must be a positive number of m (or inf)");
        }
        if let Some(ps) = cfg.split.as_mut().and_then(|sp| sp.person.as_mut()) {
            ps.clearance_window_m = v;
        }
    }
    if a.no_person_car_exemption {
        if let Some(ps) = cfg.split.as_mut().and_then(|sp| sp.person.as_mut()) {
            ps.car_length_m = (f32::INFINITY, f32::INFINITY);
        }
    }
    if let Some(v) = a.person_angular_step {
        if !(v.is_finite() && (0.01..=2.0).contains(&v)) {
            bail!("--person-angular-step must be a number of degrees in 0.01..=2");
        }
        if let Some(ps) = cfg.split.as_mut().and_then(|sp| sp.person.as_mut()) {
            ps.angular_step_deg = v;
        }
    }
    if a.no_short_person {
        if let Some(ps) = cfg.split.as_mut().and_then(|sp| sp.person.as_mut()) {
            ps.short_min_length_m = None;
        }
    }
    if a.no_person_strays {
        if let Some(ps) = cfg.split.as_mut().and_then(|sp| sp.person.as_mut()) {
            ps.stray_window_m = None;
        }
    }
    if let Some(v) = a.person_min_length {
        if !(v.is_finite() && (0.0..=5.0).contains(&v)) {
            bail!("--person-min-length must be a number of m in 0..=5");
        }
        if let Some(ps) = cfg.split.as_mut().and_then(|sp| sp.person.as_mut()) {
            ps.min_length_m = v;
        }
    }
    if let Some(v) = a.person_gap {
        if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
            bail!("--person-gap must be a number of m in 0..=1");
        }
        if let Some(ps) = cfg.split.as_mut().and_then(|sp| sp.person.as_mut()) {
            ps.gap_m = v;
        }
    }
    if let Some(v) = a.merge_min_reach {
        if !(v.is_finite() && (0.0..=3.0).contains(&v)) {
            bail!("--merge-min-reach must be a number of m in 0..=3");
        }
        if let Some(mb) = cfg.merge_back.as_mut() {
            mb.min_reach_m = v;
        }
    }
    if let Some(v) = a.merge_scan_gap {
        if !(v.is_finite() && (0.0..=20.0).contains(&v)) {
            bail!("--merge-scan-gap must be a number of degrees in 0..=20");
        }
        if let Some(mb) = cfg.merge_back.as_mut() {
            mb.scan_gap_deg = v;
        }
    }
    if a.merge_car_extent {
        if let Some(mb) = cfg.merge_back.as_mut() {
            mb.car_extent = true;
        }
    }
    if a.no_merge_back {
        cfg.merge_back = None;
    }
    if let Some(v) = a.structure_window {
        if !(v.is_finite() && v > 0.0) {
            bail!("--structure-window must be a positive number of m");
        }
        if let Some(ps) = cfg.split.as_mut().and_then(|sp| sp.person.as_mut()) {
            ps.structure_window_m = Some(v);
        }
    }
    if a.person_floating_rest {
        if let Some(ps) = cfg.split.as_mut().and_then(|s| s.person.as_mut()) {
            ps.floating_rest = true;
        }
    }
    if a.structure_nearest {
        if let Some(ps) = cfg.split.as_mut().and_then(|sp| sp.person.as_mut()) {
            ps.structure_nearest_surface = true;
        }
    }
    if a.no_structure_person {
        if let Some(ps) = cfg.split.as_mut().and_then(|sp| sp.person.as_mut()) {
            ps.structure_window_m = None;
        }
    }
    if a.person_outline_everywhere {
        if let Some(ps) = cfg.split.as_mut().and_then(|sp| sp.person.as_mut()) {
            ps.outline_on_every_component = true;
        }
    }
    if a.person_car_exemption_whole {
        if let Some(ps) = cfg.split.as_mut().and_then(|sp| sp.person.as_mut()) {
            ps.car_outline_m = None;
        }
    }
    if let Some(sp) = cfg.split.as_mut() {
        let set = |v: Option<f32>, name: &str, to: &mut f32| -> anyhow::Result<()> {
            if let Some(v) = v {
                if !(v.is_finite() && v >= 0.0) {
                    bail!("--{name} must be a finite number >= 0");
                }
                *to = v;
            }
            Ok(())
        };
        set(a.split_max_width, "split-max-width", &mut sp.max_width_m)?;
        set(a.split_max_length, "split-max-length", &mut sp.max_length_m)?;
        set(a.split_gap, "split-gap", &mut sp.gap_m)?;
        set(a.split_gap_per_m, "split-gap-per-m", &mut sp.gap_per_m)?;
        if let Some(c) = a.split_min_cells {
            sp.min_piece_cells = c;
        }
    }
    if a.no_person_split {
        if let Some(sp) = cfg.split.as_mut() {
            sp.person = None;
        }
    }
    if a.no_split {
        cfg.split = None;
    }
    if a.no_box_completion {
        cfg.box_completion = false;
    }
    if a.no_completion_refusal {
        cfg.completion_refusal = false;
    }
    if a.no_overhang {
        cfg.clearance_m = f32::INFINITY;
    }
    a.ground.apply(&mut cfg)?;
    if a.beams && a.proxy.is_none() {
        let mut storage = DetectorStorage::new();
        let mut det = Detector::new(cfg, storage.buffers())
            .map_err(|e| anyhow::anyhow!("configuration: {e}"))?;
        for f in &frames {
            det.process(&f.points);
            let g = det.estimate_beams(&f.points, true);
            let (el, az, z) = super::eval_proxy::host_sensor(f.source);
            let k = if f.source == "argoverse2" {
                1
            } else {
                a.keep_rings.max(1)
            };
            println!(
                "beams {}/{} (1 ring in {k}): nominal {:.2} / {:.2} deg, sensor z {z:.2}; {}",
                f.source,
                f.name,
                el * k as f32,
                az,
                beams_note(g)
            );
        }
    }
    if let Some(n) = a.proxy {
        return proxy(&frames, &proxy_peds, reference, cfg, &a, n, perturb);
    }
    let classifier = urban_classifier(a.urban_weights.as_deref(), a.decision_rule)?;
    let variants = evaluate_with(
        &frames,
        cfg,
        a.min_points,
        a.verbose,
        a.element_slope,
        classifier,
    )?;
    let pooled: Vec<(&str, Score)> = variants
        .iter()
        .map(|(n, v)| (*n, v.pooled.clone()))
        .collect();
    print_report(&pooled, a.min_points);
    print_summary(&variants);
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::point::Point;

    #[test]
    fn keep_rings_keeps_every_kth_ring() {
        // Three rings of a full turn each (azimuth rising, wrapping at ±180°), then a
        // camera-cropped ring of ±45° only.
        let mut pts = Vec::new();
        for ring in 0..3 {
            for k in 0..36 {
                let a = (-175.0 + 10.0 * k as f32).to_radians();
                pts.push(Point::new(a.cos(), a.sin(), ring as f32, 0.0));
            }
        }
        for k in 0..10 {
            let a = (-45.0 + 10.0 * k as f32).to_radians();
            pts.push(Point::new(a.cos(), a.sin(), 3.0, 0.0));
        }
        assert_eq!(keep_rings(&pts, 1).len(), pts.len());
        let half = keep_rings(&pts, 2);
        assert_eq!(half.len(), 36 * 2);
        assert!(half.iter().all(|p| p.z == 0.0 || p.z == 2.0));
        let quarter = keep_rings(&pts, 4);
        assert_eq!(quarter.len(), 36);
        assert!(quarter.iter().all(|p| p.z == 0.0));
    }
}
