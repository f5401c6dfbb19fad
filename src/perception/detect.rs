//! The detection pipeline: ROI crop → voxel grid → ground → occupancy → morphology →
//! clusters → effective-obstacle fusion → box model and features (paper 000 Fig. 4).
//!
//! [`Detector`] owns no memory: it runs on [`DetectorBuffers`] the caller sizes once from the
//! budget (`memory.toml`) and reuses every frame; nothing allocates, nothing reads a clock and
//! no input makes it panic. The stages are separate methods ([`Detector::bin`],
//! [`Detector::segment_ground`], [`Detector::occupancy`], [`Detector::morphology`],
//! [`Detector::cluster`], [`Detector::finish`]) so a caller can time each;
//! [`Detector::process`] runs them all. Everything dropped is counted in [`FrameStats`].
//!
//! Clusters are the connected components of the *dilated* occupancy image (the element joins
//! the sparse returns of one object; see [`crate::perception::morph`]); every occupied cell takes its
//! component's label. The closed image (dilation then erosion), the obstacle outline, is
//! computed only when [`DetectConfig::closed_image`] asks for it ([`Detector::closed_image`]
//! then exposes it); nothing in the pipeline reads it. Inside the components, the
//! split passes ([`SplitConfig`], [`PersonSplit`]) separate what the dilation joined, and the
//! merge-back ([`MergeBack`]) joins again the car-sized fragments that are not a person.
//!
//! Obstacle points are the points of the region of interest that are not ground and lie at
//! most [`DetectConfig::max_height_m`] above the ground (higher returns — tree canopies,
//! bridges, sign gantries — do not block a vehicle that passes under them). A cell is
//! occupied when it holds at least [`DetectConfig::min_cell_points`] obstacle points.

use crate::config::budget::{CLUSTERS_MAX_CLUSTERS, OBSTACLES_BOX_POINTS, OBSTACLES_MAX_OBSTACLES};
use crate::config::Roi;
use crate::fusion::classify::{Classifier, Evidence};
use crate::fusion::effective::{self, EffectiveConfig, FrontView, Verdict};
use crate::nn::Profile;
use crate::perception::beams::{self, BeamGeometry};
use crate::perception::cluster::{
    label_components, label_components_bits, split_component, ClusterAcc, LabelStats, Piece,
    NO_LABEL,
};
use crate::perception::features::{
    complete_rect, face_shape, features, fit_box, ground_refutes, lshape_points, lshape_rect,
    part_fits_class, rect_at, BoxModel, FeatureVector, Hull, Rect, RowEnds, FACE_VALUES_MASK,
};
use crate::perception::grid::{GridError, GridGeometry, NO_CELL};
use crate::perception::ground::memory::GroundMemory;
#[cfg(feature = "std")]
use crate::perception::ground::memory::{GroundMemoryParams, RememberedPatch};
use crate::perception::ground::{GroundCell, GroundConfig, GroundMap, GroundPatch, GroundStats};
use crate::perception::morph::{self, Element, MorphScratch};
use crate::perception::pose::Pose2;
use crate::point::Point;
use crate::time::Instant;

/// Flag in the per-point cell index: the point is in the grid but not an obstacle point.
const NOT_OBSTACLE: u32 = 1 << 31;

/// No box refit for this cluster (in `Detector::fit_slot`).
const NO_SLOT: u16 = u16::MAX;

/// Heading step (degrees) of the coarse rectangle search over raw points (refined to a
/// sixth of it around the best).
const BOX_FIT_STEP_DEG: f32 = 3.0;

/// Configuration of the detection pipeline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectConfig {
    /// Region of interest (default: forward 0–20 m, ±10 m).
    pub roi: Roi,
    /// Grid cell edge (m); default `memory.toml` `[grid] default_cell_mm`.
    pub cell_m: f32,
    /// Height voxel (m); default `memory.toml` `[grid] default_z_cell_mm`.
    pub z_cell_m: f32,
    /// Ground segmentation parameters.
    pub ground: GroundConfig,
    /// Structuring element of the closing (default depth-adaptive).
    pub element: Element,
    /// Obstacle points above the ground beyond this height are ignored (m, default 3.0).
    pub max_height_m: f32,
    /// Obstacle points a cell needs to be occupied (default 1).
    pub min_cell_points: u16,
    /// Points a cluster needs to become a candidate (default 5).
    pub min_cluster_points: u32,
    /// Front-view / top-view evidence.
    pub effective: EffectiveConfig,
    /// The grid reaches this far (m) beyond the ROI's four sides, so an object the ROI's edge
    /// cuts is judged with its points in the margin, not on its cut part; an obstacle is
    /// reported when one of its occupied cells lies inside the ROI. Shrunk to what the grid
    /// budget holds (default 2.0).
    pub roi_margin_m: f32,
    /// Obstacle points this high above the ground (m) or higher are overhangs when a vertical
    /// gap of at least [`DetectConfig::overhang_gap_m`] separates them from the cell's lower
    /// returns, or when the cell has no lower return at all: a tree crown or an awning over a
    /// pedestrian, which would otherwise join neighbouring objects in the top view
    /// (default 2.0; `f32::INFINITY` turns it off).
    pub clearance_m: f32,
    /// Empty height under an overhang (m, default 0.6: more than the spacing of two rings on
    /// a car at 20 m for a 32-beam sensor).
    pub overhang_gap_m: f32,
    /// Boxes of obstacles classified as a class of known size (urban profile: car 4.4 × 1.8 m,
    /// cyclist 1.8 × 0.6 m) are refitted by the L-shape search over their cells and grown to
    /// that size away from the sensor, so the reported centre is the object's, not its
    /// visible side's ([`crate::perception::features::complete_rect`]). Default true.
    pub box_completion: bool,
    /// The rectangle of the box completion is searched over the cluster's raw obstacle
    /// points (at most `memory.toml` `[obstacles] box_points`, an even stride subsample;
    /// [`crate::perception::features::lshape_points`]) rather than over its cell centres
    /// ([`crate::perception::features::lshape_rect`]). Default true.
    pub box_from_points: bool,
    /// The box completion grows only what can be a clean partial view of the class: the
    /// visible footprint fits one member of it
    /// ([`crate::perception::features::part_fits_class`]), and no ground return lies in the
    /// part the completion adds deeper than a ray can run under a body
    /// ([`crate::perception::features::ground_refutes`]; three such returns refuse it: the
    /// sensor saw the ground there, so nothing stands on it). A refused obstacle keeps its
    /// fitted rectangle. Default true.
    pub completion_refusal: bool,
    /// Second pass inside implausibly large components (`None`: off).
    pub split: Option<SplitConfig>,
    /// Merge-back of fragments after the split passes (`None`: off): see [`MergeBack`].
    pub merge_back: Option<MergeBack>,
    /// Also report the candidates the evidence rejected (their `verdict.keep` is false);
    /// for evaluation. Default false.
    pub report_rejected: bool,
    /// Also compute the closed occupancy image ([`Detector::closed_image`]), the erosion
    /// after the dilation. Nothing in the pipeline reads it (clusters are the components of
    /// the dilated image), so by default (false) the morphology stops at the dilation.
    pub closed_image: bool,
    /// The face values ([`crate::perception::features::face_shape`]) are set to 0 on
    /// obstacles whose fitted box is shorter than this (m; default
    /// [`crate::perception::features::FACE_MIN_LENGTH_M`], 0: kept everywhere), as the
    /// training program does for a network trained so (`train --face-min-length`).
    pub face_min_length_m: f32,
    /// Compute the face values of every obstacle even when the classifier's network does
    /// not read them (default false: they are computed only without a classifier — the
    /// training program reads them — or for a network whose feature mask selects one).
    pub face_values_always: bool,
    /// How far below the ROI's `z_min` the crop reaches (m; 0: not at all). The height band
    /// (64 voxels from `z_min`) is fixed in the sensor's frame, but a mount pitched or rolled
    /// by θ sees the ground at range r lower by r·sin θ: at 2.5 m up and 3°, the ground at
    /// the ±20 m ROI's far corner (31 m with the margin) lies at −4.1 m, below the default
    /// −3.2 m. With this, the returns down to `z_min − ground_band_m` are binned and the
    /// ground is segmented on them; when the lowest ground found lies below `z_min`, the
    /// height voxels start there for that frame (the band follows the ground down, its
    /// 0.1 m voxels kept; its top comes down as far). 2 m holds the ground at 31 m for
    /// tilts up to 3.7°. Default 0 (off): on KITTI the widened crop takes in a few returns
    /// 1.5–4 m below the road (6 in 000000), which make their patches pits the ground
    /// follows down (measured in README "Tilted mounts … (session 11)"); with
    /// [`GroundConfig::refuse_pits`] they are refused (README "Lone returns below the road
    /// … (session 12)").
    pub ground_band_m: f32,
}

impl Default for DetectConfig {
    fn default() -> Self {
        use crate::config::budget::{GRID_DEFAULT_CELL_MM, GRID_DEFAULT_Z_CELL_MM};
        Self {
            roi: Roi::default(),
            cell_m: GRID_DEFAULT_CELL_MM as f32 / 1000.0,
            z_cell_m: GRID_DEFAULT_Z_CELL_MM as f32 / 1000.0,
            ground: GroundConfig::default(),
            element: Element::ADAPTIVE,
            max_height_m: 3.0,
            min_cell_points: 1,
            min_cluster_points: 5,
            effective: EffectiveConfig::default(),
            roi_margin_m: 2.0,
            clearance_m: 2.0,
            overhang_gap_m: 0.6,
            box_completion: true,
            box_from_points: true,
            completion_refusal: true,
            split: Some(SplitConfig::default()),
            merge_back: Some(MergeBack::default()),
            report_rejected: false,
            closed_image: false,
            face_min_length_m: crate::perception::features::FACE_MIN_LENGTH_M,
            face_values_always: false,
            ground_band_m: 0.0,
        }
    }
}

/// The second pass that separates what the dilation joined
/// ([`crate::perception::cluster::split_component`]).
///
/// A component is refined when its footprint (minimum-area rectangle of its cells) is wider
/// or longer than one road user: then its occupied cells are joined again across gaps of at
/// most `gap_m + gap_per_m · range`, narrower than the dilation's reach, and every piece of
/// at least `min_piece_cells` cells becomes a cluster of its own.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SplitConfig {
    /// Refine components whose footprint is wider than this (m, default 2.6: a car seen
    /// from any side is narrower).
    pub max_width_m: f32,
    /// … or longer than this (m, default 5.5).
    pub max_length_m: f32,
    /// Widest gap (m) inside one object at 0 m range (default 0.2).
    pub gap_m: f32,
    /// Growth of that gap per metre of range (default 0.01: returns thin out with range).
    pub gap_per_m: f32,
    /// Cells a piece needs to become a cluster (default 5: a person 20 m away leaves a
    /// half-ring outline of more than that). With the person pass's range-dependent gates
    /// on ([`PersonSplit::vertical_step_deg`] > 0), a smaller piece is
    /// also kept when it is as large as a person's outline at its range (0.4 m /
    /// max(cell, r · angular step) cells, at least 2) and looks like a person
    /// ([`PersonSplit`]'s height and point tests): a far pedestrian is not left merged.
    pub min_piece_cells: u32,
    /// Person pass (`None`: off): inside every component longer than
    /// [`PersonSplit::min_length_m`], pieces of a person's shape separated from the rest by
    /// more than the expected spacing of returns at their range become clusters of their own.
    pub person: Option<PersonSplit>,
}

/// The person pass of [`SplitConfig`]: a pedestrian standing beside a car, a wall or another
/// pedestrian, closer than the coarse pass's gap.
///
/// The gap is taken from the beam geometry, not from data: along a scan line, returns of
/// one surface at range `r` lie `s = r · angular_step` apart, so two returns of one surface
/// leave at most `⌊s / cell⌋` empty cells between them, and the many scan lines over a
/// person's upright body fall on one arc of the top view. The pass joins cells across at
/// most `⌊max(gap_m, s) / cell⌋` empty cells (0 up to 28 m at 0.2° and 0.1 m cells: only
/// touching cells), which two surfaces 0.2 m apart exceed. A piece so separated is
/// accepted only when it looks like a person (footprint at most `max_extent_m`, returns from
/// at most `max_bottom_m` to at least `min_top_m` above the ground), so a car falling apart
/// at that gap keeps its pieces together. A person's smallest piece is what one scan line
/// leaves on a 0.4 m-wide body: `0.4 / max(cell, s)` cells, at least 2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PersonSplit {
    /// Components longer than this (m) are searched (default 1.2: room for a person and
    /// something beside them) …
    pub min_length_m: f32,
    /// … and those whose footprint (minimum-area rectangle of the cells) is that of one car
    /// — length within this range (m, default 2.5–5.0) and width at most
    /// [`PersonSplit::car_max_width_m`] — get the car tests of
    /// [`PersonSplit::car_outline_m`] (or, when that is `None`, are left whole: a car alone,
    /// whose sparse returns the touching-cells join would cut into pieces, but also a person
    /// beside a partly seen car, a pole, a bush or a sign whose joint footprint is car-sized).
    /// `(∞, ∞)` gives no component the car tests (`eval --no-person-car-exemption`), which
    /// cuts a person-sized piece off a partly seen dev car.
    pub car_length_m: (f32, f32),
    /// Widest footprint of one car (m, default 2.0).
    pub car_max_width_m: f32,
    /// A component whose footprint is that of one car is searched as well when this is set
    /// (default 4.4 × 1.8 m, the urban car), with two more tests. A person piece cut from it
    /// is refused when its centre lies inside the footprint a car would have whose visible
    /// part is the rest ([`crate::perception::features::complete_rect`] of the rest's
    /// rectangle near the piece: grown to this size away from the sensor, along the axes
    /// whose faces the sensor cannot see): a person stands beside a car, not where its
    /// unseen body is, and a car seen in part leaves its far corner, roof or bonnet returns
    /// exactly there. And no piece is cut when what is left is no longer than
    /// [`PersonSplit::max_extent_m`]: a component that falls apart into person-sized pieces
    /// only has no car to stand beside (a partly seen car whose sparse returns leave single
    /// empty cells, or a group). `None`: such components are not searched (the blanket
    /// exemption of before, `eval --person-car-exemption-whole`).
    pub car_outline_m: Option<(f32, f32)>,
    /// The car tests of [`PersonSplit::car_outline_m`] on every searched component, not only
    /// on those whose footprint is that of one car (default false; measured with the flatter
    /// element, not taken: it also keeps two people side by side whole).
    pub outline_on_every_component: bool,
    /// Horizontal angle between returns of a scan line (degrees, default 0.2: spinning
    /// sensors of 32 to 128 beams at 10 Hz turn 0.1–0.2° per return; some 0.35°).
    pub angular_step_deg: f32,
    /// Narrowest gap (m) at short range (default 0: touching cells only).
    pub gap_m: f32,
    /// Largest footprint side of a person piece (m, default 1.2).
    pub max_extent_m: f32,
    /// A person piece's highest return is at least this high above the ground (m, 1.2) …
    pub min_top_m: f32,
    /// … or, far away, at least `person_height_m − r · vertical_step` (m): the beams over a
    /// person at range `r` lie `r · vertical_step` apart, so the highest return on a
    /// `person_height_m` body may lie that far below its head (default 1.6 m).
    pub person_height_m: f32,
    /// Widest vertical angle between beams of the sensors to expect (degrees; 1.4 for
    /// 32-beam spinning sensors, which space 1.3–1.4°, 64-beam ones 0.4°); also lowers
    /// [`SplitConfig::min_piece_cells`] and [`PersonSplit::min_points`] with range, and
    /// judges each piece at its own range. Default 0: the fixed gates (1.2 m top, 10
    /// points, 5 cells in the coarse pass), because the range-dependent ones change the
    /// clusters the recognition network is trained on (`train`): turning them on needs the
    /// blobs retrained with them (see the README, *Boxes from raw points*).
    pub vertical_step_deg: f32,
    /// Take the vertical step from the frame itself ([`crate::perception::beams`]: the
    /// median gap between the rings −10° … +1° from the sensor, over the frame's obstacle
    /// returns) instead of [`PersonSplit::vertical_step_deg`], which stays the fallback when
    /// the frame tells too little ("unknown"). With this set and a vertical step in force,
    /// the standing test of a piece beside a structure or of its strays
    /// ([`PersonSplit::structure_max_bottom_m`]) allows its lowest return up to
    /// `max(structure_max_bottom_m, r · vertical_step)` above the ground: the lowest ring
    /// on a person at range `r` may lie that high. And the coarse split keeps a piece
    /// smaller than [`SplitConfig::min_piece_cells`] only at ranges where the frame's beams
    /// are too sparse for the fixed gates (a person's highest return below
    /// [`PersonSplit::min_top_m`], or fewer than [`PersonSplit::min_points`] expected), so
    /// on a dense sensor the gates are the fixed ones. Default false (`eval
    /// --person-vertical-step auto`).
    pub vertical_step_from_frame: bool,
    /// … and its lowest at most this high (m, default 1.0: legs hidden up to the knee).
    pub max_bottom_m: f32,
    /// Obstacle points a person piece needs (default 10; a person at 20 m leaves about 25 on
    /// a 32-beam sensor), or, far away, half of what a 0.4 m × `person_height_m` body
    /// returns at range `r` with beams `r · vertical_step` and returns `r · angular_step`
    /// apart ([`PersonSplit::expected_points`]), at least 4.
    pub min_points: u32,
    /// A person piece's centre lies at least this far (m) outside the footprint of what is
    /// left of its component (default 0.25: a person's half-width; a person stands beside
    /// a car or a wall, not in its outline, where a car's own corners and roof come apart).
    pub min_clearance_m: f32,
    /// The footprint of "what is left" in that test is taken over its cells within this
    /// distance (m) of the piece's centre (default 3.0, about a car's half-diagonal): near a
    /// car that is the car's outline, but beside a long wall, a hedge round a corner or a
    /// building, whose rectangle as a whole would hold a person standing next to them, it
    /// is the outline of the stretch the person stands by. `f32::INFINITY`: the whole rest.
    pub clearance_window_m: f32,
    /// In a component too large for any road user (its footprint wider than
    /// [`SplitConfig::max_width_m`] or longer than [`SplitConfig::max_length_m`]: a wall, a
    /// hedge, a building, vegetation), the clearance is measured instead to the convex hull
    /// of what is left within this distance (m) of the piece's centre (default 1.2, one
    /// person's largest footprint): the stretch of structure the person stands by, not the
    /// rectangle of a 2-D blob of structure, which holds a person standing in any concave
    /// part of it. Bits of the rest smaller than the piece that lie wholly within that
    /// distance are left out (the person's own stray returns, lone returns of the structure:
    /// through them the rectangle of before held most persons 0.2–0.5 m from a wall or a
    /// hedge). `None`: the rectangle within [`PersonSplit::clearance_window_m`] there too
    /// (`eval --no-structure-person`).
    pub structure_window_m: Option<f32>,
    /// A person piece cut from such a structure stands in the open beside it, so the sensor
    /// sees it down to the shins: its lowest return is at most this high (m, default 0.5;
    /// a chunk of foliage, a branch or the top of a hedge floats higher) …
    pub structure_max_bottom_m: f32,
    /// … and its highest at most this high (m, default 2.1: no person is taller; a post, a
    /// trunk or a stretch of wall reaches higher).
    pub structure_max_top_m: f32,
    /// In that hull (with [`PersonSplit::structure_window_m`]), only the rest's bit
    /// (touching cells within the window) nearest to the piece: the surface the person
    /// stands by. A second surface within the window that does not touch it there is
    /// another object — a person stands between a wall and a post, in a gap between two
    /// hedges — and with it in the hull the person's centre falls inside (default false:
    /// measured, README *Proxy pedestrians in a rejected structure (session 12)*;
    /// `eval --structure-nearest` turns it on).
    pub structure_nearest_surface: bool,
    /// Components shorter than [`PersonSplit::min_length_m`] but longer than this (m,
    /// default 0.8) are searched too. Far away a sparse sensor sees a person as the arc of
    /// its near side, 0.4–0.6 m, so a person 0.2–0.5 m from a pole, a sign, a trunk or a
    /// second person makes a component of 0.7–1.2 m, which the dilation's 0.7–1.0 m reach
    /// there joins. In such a short component a piece is cut only when what is left stands
    /// upright beside it — its returns from at most
    /// [`PersonSplit::structure_max_bottom_m`] to at least [`PersonSplit::min_top_m`] above
    /// the ground — so the scraps of one person's own returns (an arm, a shoulder) are not
    /// cut off it. `None`: only components longer than `min_length_m`
    /// (`eval --no-short-person`).
    pub short_min_length_m: Option<f32>,
    /// In the rectangle test of every other component (a car, a car with something beside
    /// it, a short component), the rest's bits smaller than the piece that lie wholly
    /// within this distance (m, default 1.2, as [`PersonSplit::structure_window_m`]) of the
    /// piece's centre are left out of the rest's rectangle, for a piece that stands on the
    /// ground and is no taller than a person ([`PersonSplit::structure_max_bottom_m`],
    /// [`PersonSplit::structure_max_top_m`]: a post, a trunk, a wall reach higher; a car's
    /// bonnet or roof floats): a person's own stray returns
    /// (an arm, a bag), a mirror or a lone return beside it are no surface of the car it
    /// stands by, yet they stretched the rectangle over the person standing 0.2–0.4 m
    /// beside a car (README, *Pedestrians beside cars; what the proxies did not model*).
    /// `None`: every cell of the rest within [`PersonSplit::clearance_window_m`] (`eval
    /// --no-person-strays`).
    pub stray_window_m: Option<f32>,
    /// A car's body seen over its own low part (default false; session 13, `eval
    /// --person-floating-rest`): in a component no larger than one car's footprint
    /// ([`PersonSplit::car_length_m`]'s upper bound × [`PersonSplit::car_max_width_m`]), a
    /// person piece is not cut when what is left floats — its lowest return higher than
    /// [`PersonSplit::max_bottom_m`] above the ground: a roof, a rear window, a bonnet, no
    /// object standing on the ground — and the piece lies nearer the sensor than it and
    /// reaches up to within [`FLOATING_REST_REACH_M`] of its lowest return: the near, low
    /// part of the same body (an end-on car whose rear lost returns comes apart into its
    /// lower rear and its rear window). A person standing before a car leaves the car's
    /// bumper and wheels beside them, so that rest stands on the ground.
    pub floating_rest: bool,
}

/// [`PersonSplit::floating_rest`]: how far (m) below the floating rest's lowest return the
/// piece's highest may end and still be the same body's lower part (two height voxels and a
/// ring's spacing at 20 m of a 64-beam sensor, 0.4° × 20 m ≈ 0.14 m).
pub const FLOATING_REST_REACH_M: f32 = 0.3;

/// A window (m) about a person piece and the bounds it must stand within (highest bottom,
/// highest top above the ground, m).
type StandingWindow = (f32, (f32, f32));

/// The touching (8-connected) cells of `bits` from `seed` (row, column) into `list`, taken
/// out of `bits`: their count, and whether one lies on the `n` × `n` window's edge.
fn fill_bit(
    bits: &mut [u32; WindowBits::W],
    n: usize,
    seed: (usize, usize),
    list: &mut [(u8, u8); WindowBits::W * WindowBits::W],
) -> (usize, bool) {
    bits[seed.0] &= !(1 << seed.1);
    list[0] = (seed.0 as u8, seed.1 as u8);
    let (mut len, mut i, mut edge) = (1usize, 0usize, false);
    while i < len {
        let (pr, pc) = (list[i].0 as usize, list[i].1 as usize);
        i += 1;
        edge |= pr == 0 || pr == n - 1 || pc == 0 || pc == n - 1;
        let cols = (0b111u32 << pc) >> 1;
        let (lo, hi) = (pr.saturating_sub(1), (pr + 1).min(n - 1));
        for (rr, line) in bits.iter_mut().enumerate().skip(lo).take(hi + 1 - lo) {
            let mut hits = *line & cols;
            *line &= !hits;
            while hits != 0 {
                list[len] = (rr as u8, hits.trailing_zeros() as u8);
                len += 1;
                hits &= hits - 1;
            }
        }
    }
    (len, edge)
}

/// `bits` (an `n` × `n` window) grown by two cells in every direction (Chebyshev).
fn dilate2(bits: &[u32; WindowBits::W], n: usize) -> [u32; WindowBits::W] {
    let mask = (1u32 << n) - 1;
    let mut wide = [0u32; WindowBits::W];
    for (w, &b) in wide.iter_mut().zip(bits.iter()).take(n) {
        *w = (b | b << 1 | b << 2 | b >> 1 | b >> 2) & mask;
    }
    let mut out = [0u32; WindowBits::W];
    for (r, o) in out.iter_mut().enumerate().take(n) {
        for w in &wide[r.saturating_sub(2)..(r + 3).min(n)] {
            *o |= w;
        }
    }
    out
}

/// A square window of the grid as bits (row `r_lo + i`, column `c_lo + j` is bit `j` of
/// `bits[i]`), `n` × `n` cells: the rest's cells near a person piece that
/// [`Detector::kept_bits`] keeps.
struct WindowBits {
    bits: [u32; WindowBits::W],
    n: usize,
    r_lo: isize,
    c_lo: isize,
}

impl WindowBits {
    /// Widest window (cells).
    const W: usize = 31;

    /// Keeps only the bit (8-connected cells) holding the set cell nearest to the window's
    /// centre (ties: the first in row-major order); nothing when no cell is set.
    fn keep_nearest_bit(&mut self) {
        let n = self.n;
        let h = (n / 2) as isize;
        let mut best: Option<((usize, usize), isize)> = None;
        for (r, &line) in self.bits[..n].iter().enumerate() {
            let mut b = line;
            while b != 0 {
                let c = b.trailing_zeros() as usize;
                b &= b - 1;
                let (dr, dc) = (r as isize - h, c as isize - h);
                let d = dr * dr + dc * dc;
                if best.is_none_or(|(_, bd)| d < bd) {
                    best = Some(((r, c), d));
                }
            }
        }
        let mut only = [0u32; WindowBits::W];
        if let Some((seed, _)) = best {
            let mut list = [(0u8, 0u8); WindowBits::W * WindowBits::W];
            let (len, _) = fill_bit(&mut self.bits, n, seed, &mut list);
            for &(r, c) in &list[..len] {
                only[usize::from(r)] |= 1 << c;
            }
        }
        self.bits = only;
    }

    /// Whether the cell at (`r`, `c`) is kept: outside the window every cell is.
    fn keeps(&self, r: usize, c: usize) -> bool {
        let (dr, dc) = (r as isize - self.r_lo, c as isize - self.c_lo);
        if !(0..self.n as isize).contains(&dr) || !(0..self.n as isize).contains(&dc) {
            return true;
        }
        self.bits[dr as usize] & (1 << dc) != 0
    }
}

impl PersonSplit {
    /// Obstacle points a 0.4 m-wide, `person_height_m`-tall body returns at range `r` (m)
    /// on the sparsest expected sensor: rings `height / (r · vertical_step)` (at least 1)
    /// times returns per ring `0.4 / (r · angular_step)` (at least 1).
    pub fn expected_points(&self, r: f32) -> f32 {
        let r = r.max(0.1);
        let rings = (self.person_height_m / (r * self.vertical_step_deg.to_radians())).max(1.0);
        let per_ring = (0.4 / (r * self.angular_step_deg.to_radians())).max(1.0);
        rings * per_ring
    }

    /// True when `g` (from [`PersonSplit::gate_at`]) is looser than the fixed gates: the
    /// beams at its range are too sparse for a person's highest return to reach
    /// [`PersonSplit::min_top_m`] or for it to leave [`PersonSplit::min_points`] returns.
    fn sparser_than_fixed(&self, g: &PersonGate) -> bool {
        g.min_top_m < self.min_top_m || g.min_points < self.min_points
    }

    /// The person tests at range `r` (m) for cells of edge `cell` (m).
    fn gate_at(&self, r: f32, cell: f32) -> PersonGate {
        let spacing = r * self.angular_step_deg.to_radians();
        let ring_gap = r * self.vertical_step_deg.to_radians();
        let expected_half = libm::floorf(self.expected_points(r) * 0.5) as u32;
        PersonGate {
            min_cells: libm::floorf(0.4 / spacing.max(cell)).max(2.0) as u32,
            min_points: self.min_points.min(expected_half.max(4)),
            min_top_m: self.min_top_m.min(self.person_height_m - ring_gap),
            max_bottom_m: self.max_bottom_m,
            max_extent_cells: libm::ceilf(self.max_extent_m / cell) as u32,
        }
    }
}

/// The person tests of [`PersonSplit`] at one range.
#[derive(Debug, Clone, Copy)]
struct PersonGate {
    min_cells: u32,
    min_points: u32,
    min_top_m: f32,
    max_bottom_m: f32,
    max_extent_cells: u32,
}

impl PersonGate {
    /// True when piece `p` (with height masks and point counts) looks like a person.
    fn accepts(&self, p: &Piece, geom: &GridGeometry, ground: &GroundMap<'_>) -> bool {
        if p.cells < self.min_cells
            || p.extent() > self.max_extent_cells
            || p.z_union == 0
            || p.points < self.min_points
        {
            return false;
        }
        let Some(g) = ground.ground_height(p.root_cell as usize) else {
            return false;
        };
        let lo = geom.z_of_level(p.z_union.trailing_zeros()) - g;
        let hi = geom.z_of_level(63 - p.z_union.leading_zeros()) + geom.z_cell_m() - g;
        lo <= self.max_bottom_m && hi >= self.min_top_m
    }
}

impl Default for PersonSplit {
    fn default() -> Self {
        Self {
            min_length_m: 1.2,
            car_length_m: (2.5, 5.0),
            car_max_width_m: 2.0,
            car_outline_m: Some((4.4, 1.8)),
            outline_on_every_component: false,
            angular_step_deg: 0.2,
            gap_m: 0.0,
            max_extent_m: 1.2,
            min_top_m: 1.2,
            person_height_m: 1.6,
            vertical_step_deg: 0.0,
            vertical_step_from_frame: false,
            max_bottom_m: 1.0,
            min_points: 10,
            min_clearance_m: 0.25,
            clearance_window_m: 3.0,
            structure_window_m: Some(1.2),
            structure_max_bottom_m: 0.5,
            structure_max_top_m: 2.1,
            structure_nearest_surface: false,
            short_min_length_m: Some(0.8),
            stray_window_m: Some(1.2),
            floating_rest: false,
        }
    }
}

impl Default for SplitConfig {
    fn default() -> Self {
        Self {
            max_width_m: 2.6,
            max_length_m: 5.5,
            gap_m: 0.2,
            gap_per_m: 0.01,
            min_piece_cells: 5,
            person: Some(PersonSplit::default()),
        }
    }
}

/// Merge-back of fragments: a flatter element than the default separates more (a person
/// 0.4 m from a car at 10 m), but a car whose sparse returns leave gaps wider than it falls
/// into pieces. Two clusters are joined again when (1) a wider element (`reach`) would have
/// joined them: their cells' bounding boxes come within its reach at the nearer one's range;
/// (2) their union's footprint (minimum-area rectangle of the cells) is that of one car or
/// smaller (length ≤ `max_length_m`, width ≤ `max_width_m`), so walls and rows of cars are
/// not rebuilt; and (3) neither looks like a person by the person pass's tests
/// ([`PersonSplit`]): a person standing beside a car stays apart, a car's corner, roof or
/// bonnet (flat, low or not person-tall) goes back to it.
/// With [`MergeBack::scan_gap_deg`] (off by default) pairs beyond (1), or failing (3), may
/// still join across a gap of missing returns ([`scan_gap_joins`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MergeBack {
    /// The element whose reach bounds a merge (default 0.3 m + 0.025 m/m, 0.3–0.9 m: the
    /// former default element, so no merge joins what it would not have).
    pub reach: Element,
    /// Longest footprint of a merged pair (m, default 5.0: one car).
    pub max_length_m: f32,
    /// Widest footprint of a merged pair (m, default 2.0).
    pub max_width_m: f32,
    /// The reach is at least this (m, default 0: the element's alone): a car's side returns
    /// nothing from its windows or dark paint, so a thinned sensor sees it as pieces up to a
    /// window's length apart (measured with the flatter element, not taken).
    pub min_reach_m: f32,
    /// The scan-line gap (degrees; 0: off, the default — measured in session 12, not taken:
    /// it joins pedestrians to structures beside them): two pieces beyond the reach, or with
    /// a person-shaped one, are still joined when the gap between them is one that missing
    /// returns leave — seen from the sensor it subtends more than none and at most this
    /// angle of azimuth, the pieces lie at the same range (range intervals within the reach
    /// of each other), return from the same heights, and the sensor sees nothing through
    /// the gap where it would see the ground behind two separate objects — while test (2)
    /// still holds. Test (3) is replaced there: a car seen end-on that loses 0.6 m of its
    /// rear falls into two person-shaped pieces. See [`scan_gap_joins`]. 4° is a run of 20
    /// azimuth steps of 0.2° (`eval --dropout 0.3,20`), or about one lost UDP packet of a
    /// 16/32-beam sensor (12 data blocks: HDL-32E 12 × 0.16° ≈ 2°, VLP-16 24 firings × 0.2°
    /// = 4.8° at 10 Hz).
    pub scan_gap_deg: f32,
    /// The car's unseen body (default false; session 13, `eval --merge-car-extent`): a pair
    /// beyond the reach, neither person-shaped, is still joined when the smaller is no
    /// larger than a person piece ([`PersonSplit::max_extent_m`]), their height bands above
    /// the ground overlap, and its centre lies inside the footprint a car would have whose
    /// visible part is the larger ([`crate::perception::features::complete_rect`] of its
    /// cells' rectangle to [`PersonSplit::car_outline_m`], grown away from the sensor along
    /// the axes whose faces the sensor cannot see) — test (2) still holds. Nothing stands
    /// inside a car's unseen body: a bit of its far side, roof or rear window that missing
    /// returns leave more than the reach behind its near face is the car's.
    pub car_extent: bool,
}

impl Default for MergeBack {
    fn default() -> Self {
        Self {
            reach: Element::DepthAdaptive {
                near_m: 0.3,
                slope: 0.025,
                min_m: 0.3,
                max_m: 0.9,
            },
            max_length_m: 5.0,
            max_width_m: 2.0,
            min_reach_m: 0.0,
            scan_gap_deg: 0.0,
            car_extent: false,
        }
    }
}

/// The class decision of one obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClassDecision {
    /// Class index in the profile's frame, `None` when the evidence says *unknown*.
    pub class: Option<u8>,
    /// The class of highest pignistic probability (also when unknown).
    pub best: u8,
    /// Belief of `best`.
    pub bel: f32,
    /// Plausibility of `best`.
    pub pl: f32,
    /// Dempster's conflict between the sources.
    pub conflict: f32,
    /// Pignistic probability of `best`.
    pub betp: f32,
}

/// The box completion grows a box to its class's size only when the class's BetP reaches
/// this: the decision rule's threshold before session 10, when a class was named only then.
/// Naming the best class whatever its BetP (the urban rule since) must not reshape boxes on
/// a guess (measured: with the completion on every named class one more KITTI fragment is
/// grown into its object's box, forward at 1 ring in 2 per object 1.09 → 1.18).
pub const COMPLETION_MIN_BETP: f32 = 0.4;

impl ClassDecision {
    /// No classifier: unknown, vacuous interval [0, 1].
    pub const UNKNOWN: ClassDecision = ClassDecision {
        class: None,
        best: 0,
        bel: 0.0,
        pl: 1.0,
        conflict: 0.0,
        betp: 0.0,
    };

    /// The decision of a fused classification.
    pub fn of(r: &crate::fusion::classify::Classification) -> Self {
        let d = r.decision;
        ClassDecision {
            class: d.verdict.ok(),
            best: d.best,
            bel: d.bel as f32,
            pl: d.pl as f32,
            conflict: r.conflict as f32,
            betp: d.betp as f32,
        }
    }

    /// The class the box completion grows the box to: the named class when its BetP
    /// reaches [`COMPLETION_MIN_BETP`].
    pub fn completion_class(&self) -> Option<u8> {
        self.class.filter(|_| self.betp >= COMPLETION_MIN_BETP)
    }

    /// The class name in `profile` (`"unknown"` when undecided).
    pub fn name(&self, profile: Option<Profile>) -> &'static str {
        match (self.class, profile) {
            (Some(c), Some(p)) => p.classes().get(c as usize).copied().unwrap_or("unknown"),
            _ => "unknown",
        }
    }

    /// The CAN class code (the DBC's `ObjectClass` value table) of the decision.
    pub fn can_code(&self, profile: Option<Profile>) -> u8 {
        use crate::wire::can::messages::ObjectClass as k;
        let (Some(c), Some(p)) = (self.class, profile) else {
            return k::Undecided.raw();
        };
        let table: [k; 5] = match p {
            Profile::Urban => [k::Car, k::Pedestrian, k::Cyclist, k::OtherVehicle, k::Other],
            Profile::OffRoad => [k::Rock, k::Trunk, k::Shrub, k::Water, k::Other],
        };
        table.get(c as usize).copied().unwrap_or(k::Undecided).raw()
    }
}

/// One detected obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    /// Oriented box in the vehicle frame.
    pub bbox: BoxModel,
    /// Feature vector (paper 000 §3.2).
    pub features: FeatureVector,
    /// Front/top-view evidence that it is an effective obstacle.
    pub verdict: Verdict,
    /// Class decision (unknown when no classifier is set).
    pub class: ClassDecision,
    /// Its cluster label in the current frame.
    pub cluster: u16,
    /// Centre of the part the sensor saw (m, vehicle frame): the box centre unless the box
    /// completion grew the box away from the sensor to the class's size. The tracker follows
    /// this point, so a class that flickers between cycles (completed, then not) does not
    /// move the tracked object.
    pub seen_centre: [f32; 2],
}

/// Counts of one frame: where every input point and every cluster went.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FrameStats {
    /// Points offered.
    pub input_points: u32,
    /// Points binned into the grid (inside the ROI or its margin).
    pub in_roi: u32,
    /// Points outside the ROI and its margin (cropped).
    pub outside_roi: u32,
    /// Points classified ground.
    pub ground_points: u32,
    /// Non-ground points above `max_height_m` (overhangs).
    pub overhang_points: u32,
    /// Obstacle points.
    pub obstacle_points: u32,
    /// Points past the per-point buffer (frame larger than the budget: truncated, counted).
    pub truncated_points: u32,
    /// Occupied cells.
    pub occupied_cells: u32,
    /// Connected components labelled.
    pub clusters: u32,
    /// Components past `max_clusters` (counted, not labelled).
    pub clusters_dropped: u32,
    /// Clusters below `min_cluster_points`.
    pub small_clusters: u32,
    /// Clusters made by splitting implausibly large components.
    pub split_clusters: u32,
    /// Clusters lying wholly in the margin around the ROI (not reported).
    pub outside_roi_clusters: u32,
    /// Candidates the evidence fusion rejected as not effective.
    pub rejected: u32,
    /// Effective obstacles past `max_obstacles` (counted, not reported).
    pub obstacles_dropped: u32,
    /// Obstacles reported.
    pub obstacles: u32,
    /// Box completions refused ([`DetectConfig::completion_refusal`]).
    pub completions_refused: u32,
    /// Ground patches whose lowest return was refused as a lone return below the road
    /// ([`crate::perception::ground::GroundConfig::refuse_pits`]).
    pub pit_patches: u32,
}

/// Why a detector could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DetectError {
    /// The ROI / cell configuration is invalid or exceeds the grid budget.
    Grid(GridError),
    /// A buffer is shorter than the budget's capacity.
    BufferTooSmall,
}

impl core::fmt::Display for DetectError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            DetectError::Grid(e) => write!(f, "{e}"),
            DetectError::BufferTooSmall => {
                f.write_str("a detector buffer is shorter than its memory.toml capacity")
            }
        }
    }
}

impl core::error::Error for DetectError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            DetectError::Grid(e) => Some(e),
            _ => None,
        }
    }
}

/// The buffers a [`Detector`] runs on; lengths as [`DetectorBuffers::LEN`] documents.
pub struct DetectorBuffers<'a> {
    /// Per-point cell index: `FRAME_MAX_POINTS`.
    pub point_cell: &'a mut [u32],
    /// The frame's obstacle points (indices, in frame order) from the front and its ground
    /// points from the back, as the occupancy pass sorted them: `FRAME_MAX_POINTS`.
    pub point_order: &'a mut [u32],
    /// One bit per cell (row-major, bit `i % 64` of word `i / 64`), set for the cells that
    /// held obstacle points in the last frame: `GRID_MAX_CELLS / 64` words, rounded up.
    pub occupied_bits: &'a mut [u64],
    /// Ground map cells: `GRID_MAX_CELLS`.
    pub ground_cells: &'a mut [GroundCell],
    /// Ground patches: `GROUND_MAX_PATCHES`.
    pub ground_patches: &'a mut [GroundPatch],
    /// Obstacle points per cell: `GRID_MAX_CELLS`.
    pub cell_points: &'a mut [u16],
    /// Obstacle height-voxel masks per cell: `GRID_MAX_CELLS`.
    pub cell_bits: &'a mut [u64],
    /// Occupancy image: `GRID_MAX_CELLS`.
    pub occupancy: &'a mut [u8],
    /// Closed image: `GRID_MAX_CELLS`.
    pub closed: &'a mut [u8],
    /// Morphology scratch.
    pub morph: MorphScratch<'a>,
    /// Cluster labels per cell: `GRID_MAX_CELLS`.
    pub labels: &'a mut [u16],
    /// Run spans while labelling, then the cells grouped by cluster: `GRID_MAX_CELLS`.
    pub stack: &'a mut [u32],
    /// Union–find forest of the labelling: `GRID_MAX_CELLS`.
    pub parent: &'a mut [u32],
    /// Cluster accumulators: `CLUSTERS_MAX_CLUSTERS`.
    pub clusters: &'a mut [ClusterAcc],
    /// Points of the box fit: `OBSTACLES_MAX_OBSTACLES × OBSTACLES_BOX_POINTS`.
    pub box_points: &'a mut [[f32; 2]],
}

/// Byte sizes of the detector's buffers by `memory.toml` region, for the memory map.
pub mod bytes {
    use super::*;
    use crate::config::budget::{FRAME_MAX_POINTS, GRID_MAX_CELLS};
    use core::mem::size_of;

    /// Region `frame`: the points and the per-point cell index.
    pub const FRAME: usize = FRAME_MAX_POINTS * (size_of::<Point>() + 2 * size_of::<u32>());
    /// Region `grid`: the geometry only (the points are binned straight into the ground
    /// lattice and the per-point cell index; there is no column table).
    pub const GRID: usize = size_of::<GridGeometry>();
    /// Region `ground`.
    pub const GROUND: usize = GroundMap::BYTES + GroundMemory::BYTES;
    /// Region `morph`: per-cell counts, masks, images, labels, stack and scratch.
    pub const MORPH: usize = GRID_MAX_CELLS * (2 + 8 + 1 + 1 + 2 + 4 + 4)
        + GRID_MAX_CELLS.div_ceil(64) * 8
        + morph::SCRATCH_BYTES;
    /// Region `clusters`.
    pub const CLUSTERS: usize = CLUSTERS_MAX_CLUSTERS * ClusterAcc::BYTES;
    /// Region `obstacles`: the obstacle list inside the detector.
    pub const OBSTACLES: usize = size_of::<heapless::Vec<Obstacle, OBSTACLES_MAX_OBSTACLES>>()
        + OBSTACLES_MAX_OBSTACLES * OBSTACLES_BOX_POINTS * size_of::<[f32; 2]>();
}

/// The detection pipeline on borrowed buffers.
pub struct Detector<'a> {
    cfg: DetectConfig,
    grid: GridGeometry,
    point_cell: &'a mut [u32],
    /// Obstacle points from the front, ground points from the back (see `n_obstacle`).
    point_order: &'a mut [u32],
    /// The occupied-cell bitmap: the cells holding obstacle points. Outside them
    /// `cell_points`, `cell_bits` and `occupancy` are zero (kept from frame to frame, so a
    /// frame clears only what the last one set), and the passes over occupied cells visit its
    /// set bits, in row-major order.
    occupied_bits: &'a mut [u64],
    ground: GroundMap<'a>,
    cell_points: &'a mut [u16],
    cell_bits: &'a mut [u64],
    occupancy: &'a mut [u8],
    closed: &'a mut [u8],
    morph: MorphScratch<'a>,
    /// The morphology ran since the last labelling. The dilation may live in the bit plane
    /// of `morph.integral`, which the split passes and the merge-back reuse as scratch, so
    /// a second [`Detector::cluster`] of one frame dilates again rather than read it.
    dilation_fresh: bool,
    labels: &'a mut [u16],
    stack: &'a mut [u32],
    parent: &'a mut [u32],
    clusters: &'a mut [ClusterAcc],
    box_points: &'a mut [[f32; 2]],
    /// Obstacle slot of cluster `idx` whose box is refitted over its points, or [`NO_SLOT`].
    fit_slot: [u16; CLUSTERS_MAX_CLUSTERS],
    /// Per obstacle slot: points of its cluster seen, taken, and the subsample stride.
    fit_seen: [u32; OBSTACLES_MAX_OBSTACLES],
    fit_taken: [u16; OBSTACLES_MAX_OBSTACLES],
    fit_stride: [u32; OBSTACLES_MAX_OBSTACLES],
    /// Per obstacle slot: the fitted rectangle its completion grew (`None`: not grown), and
    /// the ground returns that refute the growth.
    completed_from: [Option<Rect>; OBSTACLES_MAX_OBSTACLES],
    refuting: [u16; OBSTACLES_MAX_OBSTACLES],
    /// Per cluster: the merge-back's scratch.
    merge: [MergeEntry; CLUSTERS_MAX_CLUSTERS],
    label_stats: LabelStats,
    ground_stats: GroundStats,
    /// Counting-sort offsets of [`Detector::group_cells`].
    offsets: [u32; CLUSTERS_MAX_CLUSTERS + 2],
    /// Cluster `idx` (label `idx + 1`) has its cells at `stack[ranges[idx].0 .. ranges[idx].1]`
    /// after [`Detector::cluster`], in row-major order.
    ranges: [(u32, u32); CLUSTERS_MAX_CLUSTERS],
    classifier: Option<Classifier>,
    obstacles: heapless::Vec<Obstacle, OBSTACLES_MAX_OBSTACLES>,
    stats: FrameStats,
    n_points: usize,
    /// `point_order[..n_obstacle]`: the obstacle points, in frame order (with those the
    /// overhang cut flagged).
    n_obstacle: usize,
    /// `point_order[ground_from..n_listed]`: the ground points, last first.
    ground_from: usize,
    /// Points the occupancy pass listed (the frame's, up to `n_points`).
    n_listed: usize,
    /// The beam geometry read from the last frame ([`Detector::estimate_beams`]).
    beams: Option<BeamGeometry>,
    /// The split passes of this frame: [`DetectConfig::split`] with the vertical step read
    /// from the frame when [`PersonSplit::vertical_step_from_frame`] asks for it.
    frame_split: Option<SplitConfig>,
    /// The vertical step of this frame's standing test (radians; 0: the fixed bound).
    standing_step_rad: f32,
}

impl<'a> Detector<'a> {
    /// A detector for `cfg` on `bufs`.
    ///
    /// # Errors
    /// [`DetectError::Grid`] for an invalid ROI or cell size, or one needing more cells than
    /// budgeted; [`DetectError::BufferTooSmall`] when a buffer is shorter than its capacity.
    pub fn new(cfg: DetectConfig, bufs: DetectorBuffers<'a>) -> Result<Self, DetectError> {
        // Validate the ROI itself first, then widen it by the margin the budget allows.
        GridGeometry::new(cfg.roi, cfg.cell_m, cfg.z_cell_m).map_err(DetectError::Grid)?;
        let geom = GridGeometry::new(grid_roi(&cfg), cfg.cell_m, cfg.z_cell_m)
            .map_err(DetectError::Grid)?
            .with_z_origin(cfg.roi.z_min);
        let n = geom.len();
        let short = bufs.cell_points.len() < n
            || bufs.cell_bits.len() < n
            || bufs.occupancy.len() < n
            || bufs.closed.len() < n
            || bufs.labels.len() < n
            || bufs.stack.len() < n
            || bufs.parent.len() < n
            || bufs.ground_cells.len() < n
            || bufs.point_order.len() < bufs.point_cell.len()
            || bufs.occupied_bits.len() < n.div_ceil(64)
            || bufs.ground_patches.is_empty()
            || bufs.clusters.is_empty()
            || bufs.box_points.len() < OBSTACLES_MAX_OBSTACLES * OBSTACLES_BOX_POINTS;
        if short {
            return Err(DetectError::BufferTooSmall);
        }
        let grid = geom;
        // Once, at start-up: the per-frame clear visits only the occupied-cell list.
        bufs.cell_points[..n].fill(0);
        bufs.cell_bits[..n].fill(0);
        bufs.occupancy[..n].fill(0);
        bufs.occupied_bits[..n.div_ceil(64)].fill(0);
        Ok(Self {
            cfg,
            grid,
            point_cell: bufs.point_cell,
            point_order: bufs.point_order,
            occupied_bits: bufs.occupied_bits,
            ground: GroundMap::new(bufs.ground_cells, bufs.ground_patches),
            cell_points: bufs.cell_points,
            cell_bits: bufs.cell_bits,
            occupancy: bufs.occupancy,
            closed: bufs.closed,
            morph: bufs.morph,
            dilation_fresh: false,
            labels: bufs.labels,
            stack: bufs.stack,
            parent: bufs.parent,
            clusters: bufs.clusters,
            box_points: bufs.box_points,
            fit_slot: [NO_SLOT; CLUSTERS_MAX_CLUSTERS],
            fit_seen: [0; OBSTACLES_MAX_OBSTACLES],
            fit_taken: [0; OBSTACLES_MAX_OBSTACLES],
            fit_stride: [1; OBSTACLES_MAX_OBSTACLES],
            completed_from: [None; OBSTACLES_MAX_OBSTACLES],
            refuting: [0; OBSTACLES_MAX_OBSTACLES],
            merge: [MergeEntry::EMPTY; CLUSTERS_MAX_CLUSTERS],
            label_stats: LabelStats::default(),
            ground_stats: GroundStats::default(),
            offsets: [0; CLUSTERS_MAX_CLUSTERS + 2],
            ranges: [(0, 0); CLUSTERS_MAX_CLUSTERS],
            classifier: None,
            obstacles: heapless::Vec::new(),
            stats: FrameStats::default(),
            n_points: 0,
            n_obstacle: 0,
            ground_from: 0,
            n_listed: 0,
            beams: None,
            frame_split: cfg.split,
            standing_step_rad: 0.0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &DetectConfig {
        &self.cfg
    }

    /// The grid geometry.
    pub fn geometry(&self) -> &GridGeometry {
        self.grid.geometry()
    }

    /// Classify every kept obstacle with `classifier` (its network, shape evidence and, where
    /// present, the camera); `None` leaves the class unknown.
    pub fn set_classifier(&mut self, classifier: Option<Classifier>) {
        self.classifier = classifier;
    }

    /// The classifier's profile, if a classifier is set.
    pub fn profile(&self) -> Option<Profile> {
        self.classifier.as_ref().map(|c| c.net.profile)
    }

    /// Change the structuring element (to compare adaptive and traditional on one frame).
    pub fn set_element(&mut self, element: Element) {
        self.cfg.element = element;
    }

    /// The beam geometry of the last frame, when it was read ([`Detector::estimate_beams`];
    /// [`Detector::cluster`] reads it when [`PersonSplit::vertical_step_from_frame`] is set).
    pub fn beam_geometry(&self) -> Option<BeamGeometry> {
        self.beams
    }

    /// Read the beam geometry ([`crate::perception::beams::estimate`]) from the last frame's
    /// obstacle points (after [`Detector::occupancy`]; `points` the frame's), with the
    /// azimuth step when `azimuth`. Scratch: the union–find forest, free until the labelling
    /// (after [`Detector::process`] it is overwritten, which no later stage reads).
    pub fn estimate_beams(&mut self, points: &[Point], azimuth: bool) -> Option<BeamGeometry> {
        let n = self.n_obstacle.min(self.point_order.len());
        self.beams = beams::estimate_indexed(points, &self.point_order[..n], self.parent, azimuth);
        self.beams
    }

    /// Counts of the last frame.
    pub fn stats(&self) -> &FrameStats {
        &self.stats
    }

    /// Counts of the last ground segmentation.
    pub fn ground_stats(&self) -> &GroundStats {
        &self.ground_stats
    }

    /// The ground map of the last frame.
    pub fn ground(&self) -> &GroundMap<'a> {
        &self.ground
    }

    /// The obstacles of the last frame.
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }

    /// The closed occupancy image of the last frame (`nx × ny`, row-major); `None` unless
    /// [`DetectConfig::closed_image`] asks for it.
    pub fn closed_image(&self) -> Option<&[u8]> {
        self.cfg
            .closed_image
            .then(|| &self.closed[..self.grid.geometry().len()])
    }

    /// True when point `i` of the last frame was an obstacle point.
    pub fn is_obstacle_point(&self, i: usize) -> bool {
        self.point_cell
            .get(i)
            .is_some_and(|c| *c & NOT_OBSTACLE == 0 && *c != NO_CELL)
    }

    /// Cluster label of point `i` of the last frame ([`NO_LABEL`] when none).
    pub fn point_label(&self, i: usize) -> u16 {
        match self.point_cell.get(i) {
            Some(c) if *c & NOT_OBSTACLE == 0 && *c != NO_CELL => {
                self.labels.get(*c as usize).copied().unwrap_or(NO_LABEL)
            }
            _ => NO_LABEL,
        }
    }

    /// Stage 1–2: crop to the ROI and bin the points into the grid.
    pub fn bin(&mut self, points: &[Point]) {
        self.stats = FrameStats {
            input_points: points.len() as u32,
            ..FrameStats::default()
        };
        self.obstacles.clear();
        let n = points.len().min(self.point_cell.len());
        self.n_points = n;
        (self.n_obstacle, self.ground_from, self.n_listed) = (0, 0, 0);
        self.stats.truncated_points = (points.len() - n) as u32;
        // The ground lattice is measured straight from the points (no column table).
        let geom = *self.grid.geometry();
        let s = self
            .ground
            .bin_points(&geom, &self.cfg.ground, &points[..n], self.point_cell);
        self.stats.in_roi = s.in_grid;
        self.stats.outside_roi = s.outside_roi;
    }

    /// Stage 3: ground segmentation.
    pub fn segment_ground(&mut self) {
        // Storage was checked in `new`, so an error here cannot happen; should it, the map
        // is all unknown and every point counts as an obstacle point (the safe side).
        self.ground_stats = self
            .ground
            .segment_binned(self.grid.geometry(), &self.cfg.ground)
            .unwrap_or_default();
        self.stats.pit_patches = self.ground_stats.pit_patches;
        // The height band follows a ground found below it (`DetectConfig::ground_band_m`).
        let z_min = self.cfg.roi.z_min;
        let z0 = if self.cfg.ground_band_m > 0.0 {
            self.ground
                .lowest_ground(self.grid.geometry())
                .map_or(z_min, |g| g.min(z_min).max(z_min - self.cfg.ground_band_m))
        } else {
            z_min
        };
        self.grid = self.grid.with_z_origin(z0);
    }

    /// Stage 4a: obstacle points and the top-view occupancy image.
    pub fn occupancy(&mut self, points: &[Point]) {
        let geom = *self.grid.geometry();
        let nw = geom.len().div_ceil(64);
        // Clear only the cells the last frame set (everything else is zero already).
        for c in SetBits::new(&self.occupied_bits[..nw]) {
            self.cell_points[c] = 0;
            self.cell_bits[c] = 0;
            self.occupancy[c] = 0;
        }
        self.occupied_bits[..nw].fill(0);
        let tol = self.ground.point_tol_m();
        let max_height = self.cfg.max_height_m;
        // Locals, not fields: the loop then keeps the slices and counts in registers.
        let heights = self.ground.heights();
        let cell_points = &mut *self.cell_points;
        let cell_bits = &mut *self.cell_bits;
        let occupied_bits = &mut self.occupied_bits[..nw];
        let mut overhang_points = 0u32;
        // Obstacle points listed from the front, ground points from the back, in the branches
        // the tests take anyway: the later per-point passes visit only the points they need.
        // A point takes at most one slot, so neither end reaches the other, and the two ends
        // are the ground and obstacle counts.
        let n = self.n_points.min(points.len());
        let order = &mut self.point_order[..n];
        let (mut front, mut back) = (0usize, n);
        for (i, (p, c)) in points[..n]
            .iter()
            .zip(self.point_cell.iter_mut())
            .enumerate()
        {
            // One look-up answers three questions: is the point binned (`NO_CELL` lies past
            // every cell), is the ground known there, and how high is it.
            let cell = *c as usize;
            let Some(g) = heights.get(cell).map(|h| h.height) else {
                if *c == NO_CELL {
                    continue;
                }
                // No ground known under the cell: an obstacle point.
                if let Some(o) = order.get_mut(front) {
                    *o = i as u32;
                }
                front += 1;
                add_obstacle_point(&geom, cell, p.z, cell_points, cell_bits, occupied_bits);
                continue;
            };
            if p.z <= g + tol {
                *c |= NOT_OBSTACLE;
                back -= 1;
                if let Some(o) = order.get_mut(back) {
                    *o = i as u32;
                }
                continue;
            }
            if p.z - g > max_height {
                overhang_points += 1;
                *c |= NOT_OBSTACLE;
                continue;
            }
            if let Some(o) = order.get_mut(front) {
                *o = i as u32;
            }
            front += 1;
            add_obstacle_point(&geom, cell, p.z, cell_points, cell_bits, occupied_bits);
        }
        let (ground_points, obstacle_points) = ((n - back) as u32, front as u32);
        self.stats.ground_points += ground_points;
        self.stats.overhang_points += overhang_points;
        self.stats.obstacle_points += obstacle_points;
        (self.n_obstacle, self.ground_from, self.n_listed) = (front, back, n);
        if self.cfg.clearance_m.is_finite() && self.cut_overhang_cells() {
            self.cut_overhang_points(points);
        }
        let min = self.cfg.min_cell_points.max(1);
        // The image and its count over the marked cells only (the rest stays zero).
        let mut occupied = 0;
        for c in SetBits::new(&self.occupied_bits[..nw]) {
            let o = (self.cell_points[c] >= min) as u8;
            self.occupancy[c] = o;
            occupied += u32::from(o);
        }
        self.stats.occupied_cells = occupied;
    }

    /// Points high above the ground over a vertical gap (or with nothing under them in their
    /// cell) become overhang points: per cell the lowest height voxel of the overhang is found
    /// from the voxel mask (kept in `closed`, free until the morphology) and cut from the
    /// mask; [`Detector::sort_points`] then flags the points at or above it and takes them
    /// out of the cell's count. Returns whether any cell was cut.
    fn cut_overhang_cells(&mut self) -> bool {
        let geom = *self.grid.geometry();
        const NO_CUT: u8 = u8::MAX;
        let zc = geom.z_cell_m();
        let gap = libm::ceilf(self.cfg.overhang_gap_m.max(zc) / zc) as u32;
        let mut any = false;
        // Every obstacle point's cell is marked, so the cut level is set (and read below)
        // on the marked cells only, in row-major order as the scan of all cells was.
        let nw = geom.len().div_ceil(64);
        for i in SetBits::new(&self.occupied_bits[..nw]) {
            self.closed[i] = NO_CUT;
            let bits = self.cell_bits[i];
            if bits == 0 {
                continue;
            }
            let Some(g) = self.ground.ground_height(i) else {
                continue;
            };
            let high = |level: u32| geom.z_of_level(level) - g >= self.cfg.clearance_m;
            let b0 = bits.trailing_zeros();
            if high(b0) {
                self.closed[i] = b0 as u8;
                self.cell_bits[i] = 0;
                any = true;
                continue;
            }
            // Walk up the stack of returns from the lowest until a gap of `gap` voxels.
            let mut top = b0;
            loop {
                let above = if top >= 63 { 0 } else { bits >> (top + 1) };
                if above == 0 {
                    break;
                }
                let next = top + 1 + above.trailing_zeros();
                if next - top > gap && high(next) {
                    self.closed[i] = (top + 1) as u8;
                    self.cell_bits[i] &= (1u64 << (top + 1)) - 1;
                    any = true;
                    break;
                }
                top = next;
            }
        }
        any
    }

    /// The obstacle points cut by [`Detector::cut_overhang_cells`]: those at or above their
    /// cell's cut level are flagged (they stay in the obstacle list; its readers skip them)
    /// and taken out of the cell's count.
    fn cut_overhang_points(&mut self, points: &[Point]) {
        const NO_CUT: u8 = u8::MAX;
        let geom = *self.grid.geometry();
        let closed = &*self.closed;
        let cell_points = &mut *self.cell_points;
        let point_cell = &mut *self.point_cell;
        let mut cut_points = 0u32;
        for &i in &self.point_order[..self.n_obstacle] {
            let (Some(p), Some(c)) = (points.get(i as usize), point_cell.get_mut(i as usize))
            else {
                continue;
            };
            let cell = *c as usize;
            let (Some(&cut), Some(k)) = (closed.get(cell), cell_points.get_mut(cell)) else {
                continue;
            };
            if cut != NO_CUT && geom.z_level(p.z).is_none_or(|l| l >= cut as u32) {
                *c |= NOT_OBSTACLE;
                cut_points += 1;
                *k = k.saturating_sub(1);
            }
        }
        self.stats.obstacle_points -= cut_points;
        self.stats.overhang_points += cut_points;
    }

    /// Stage 4b: dilation of the occupancy image with the configured element, and its closing
    /// when [`DetectConfig::closed_image`] asks for it.
    pub fn morphology(&mut self) {
        let geom = *self.grid.geometry();
        // Buffers were checked in `new`; on an impossible error fall back to the raw image.
        let done = if self.cfg.closed_image {
            morph::close(
                &geom,
                &self.cfg.element,
                self.occupancy,
                self.closed,
                &mut self.morph,
            )
        } else {
            // Left in bits where the bitset path runs: the labelling reads them there.
            morph::dilate_bits(&geom, &self.cfg.element, self.occupancy, &mut self.morph)
        };
        self.dilation_fresh = true;
        if done.is_err() {
            let n = geom.len();
            self.closed[..n].copy_from_slice(&self.occupancy[..n]);
            self.morph.dilated[..n].copy_from_slice(&self.occupancy[..n]);
        }
    }

    /// Stage 4c: connected components and per-cluster statistics (after the morphology of
    /// the frame; called again without one, it dilates again first).
    pub fn cluster(&mut self, points: &[Point]) {
        let geom = *self.grid.geometry();
        let cap = self.clusters.len().min(CLUSTERS_MAX_CLUSTERS);
        if !self.dilation_fresh {
            self.morphology();
        }
        self.dilation_fresh = false;
        // The split passes of this frame: the vertical step from the frame when asked.
        self.frame_split = self.cfg.split;
        self.standing_step_rad = 0.0;
        let from_frame = self
            .cfg
            .split
            .and_then(|s| s.person)
            .is_some_and(|p| p.vertical_step_from_frame);
        if from_frame {
            let est = self.estimate_beams(points, false);
            if let Some(ps) = self.frame_split.as_mut().and_then(|s| s.person.as_mut()) {
                if let Some(g) = est {
                    ps.vertical_step_deg = g.vertical_step_deg;
                }
                self.standing_step_rad = ps.vertical_step_deg.to_radians();
            }
        }
        // Components of the *dilated* image: fragments of one object within the element's
        // reach join, also at an outer corner where the erosion would cut them apart again.
        self.label_stats = match self.morph.dilated_bits(&geom) {
            Some(bits) => {
                label_components_bits(&geom, bits, self.labels, self.stack, self.parent, cap)
            }
            None => label_components(
                &geom,
                self.morph.dilated,
                self.labels,
                self.stack,
                self.parent,
                cap,
            ),
        }
        .unwrap_or_default();
        self.group_cells();
        if let Some(split) = self.frame_split {
            self.split_large(&split, cap);
        }
        if let Some(mb) = self.cfg.merge_back {
            self.merge_back(&mb);
        }
        self.stats.clusters = self.label_stats.clusters as u32;
        self.stats.clusters_dropped = self.label_stats.dropped;
        let k = self.label_stats.clusters as usize;
        self.clusters[..k].fill(ClusterAcc::EMPTY);
        let labels = &*self.labels;
        let clusters = &mut self.clusters[..k];
        // Consecutive points mostly belong to one cluster (a scan line crosses an object), so
        // the current cluster's accumulator is held in a local (registers) and written back
        // when the label changes. Each accumulator still receives its points in frame order,
        // so the sums are the same, bit for bit.
        let mut cur = ClusterAcc::EMPTY;
        let mut cur_idx = usize::MAX;
        let point_cell = &*self.point_cell;
        for &i in &self.point_order[..self.n_obstacle] {
            let (Some(p), Some(c)) = (points.get(i as usize), point_cell.get(i as usize)) else {
                continue;
            };
            if *c & NOT_OBSTACLE != 0 {
                continue; // cut as an overhang
            }
            let l = labels.get(*c as usize).copied().unwrap_or(NO_LABEL);
            if l == NO_LABEL || l as usize > k {
                continue;
            }
            let idx = l as usize - 1;
            if idx != cur_idx {
                if let Some(acc) = clusters.get_mut(cur_idx) {
                    *acc = cur;
                }
                cur = clusters[idx];
                cur_idx = idx;
                // A cluster's first point always switches to it: its origin is set here,
                // once, rather than tested for at every point.
                if cur.n == 0 {
                    cur.origin = [p.x, p.y, p.z];
                }
            }
            cur.add_point_past_origin(p.x, p.y, p.z, p.reflectance);
        }
        if let Some(acc) = clusters.get_mut(cur_idx) {
            *acc = cur;
        }
    }

    /// The occupied cells of every cluster, grouped by label in row-major order (a counting
    /// sort into `stack`, free again after labelling): cluster l's cells are
    /// `stack[offsets[l] .. offsets[l + 1]]`, the order the hull of stage 6 needs.
    fn group_cells(&mut self) {
        let n = self.grid.geometry().len();
        let k = self.label_stats.clusters as usize;
        let off = &mut self.offsets[..k + 2];
        off.fill(0);
        let occ = &self.occupancy[..n];
        // Both passes over the occupied-cell bitmap, row-major (the image is set only there).
        let marked = &self.occupied_bits[..n.div_ceil(64)];
        for i in SetBits::new(marked) {
            if occ.get(i).is_some_and(|&o| o != 0) {
                let l = self.labels[i];
                if l != NO_LABEL {
                    off[l as usize] += 1;
                }
            }
        }
        for l in 1..=k {
            off[l] += off[l - 1];
        }
        let total = off[k];
        // Ends to starts, then a forward pass: the same row-major order in each group.
        for l in (1..=k).rev() {
            off[l] = off[l - 1];
        }
        off[0] = 0;
        for i in SetBits::new(marked) {
            if occ.get(i).is_none_or(|&o| o == 0) {
                continue;
            }
            let l = self.labels[i] as usize;
            if l != 0 {
                self.stack[off[l] as usize] = i as u32;
                off[l] += 1;
            }
        }
        // Back to the starts the ranges below read (off[l] = start of label l).
        for l in (1..=k).rev() {
            off[l] = off[l - 1];
        }
        off[0] = 0;
        off[k + 1] = total;
        for idx in 0..k {
            self.ranges[idx] = (off[idx + 1], off[idx + 2]);
        }
    }

    /// Split the components too large for one road user along their gaps.
    fn split_large(&mut self, split: &SplitConfig, cap: usize) {
        let geom = *self.grid.geometry();
        let cell = geom.cell_m();
        let k = self.label_stats.clusters as usize;
        let max_label = cap.min(CLUSTERS_MAX_CLUSTERS) as u16;
        let mut next = k as u16 + 1;
        let min_extent = split.max_width_m.min(split.max_length_m);
        let mut hull = Hull::new();
        for idx in 0..k {
            let (start, end) = (self.ranges[idx].0 as usize, self.ranges[idx].1 as usize);
            if end - start < 2 * split.min_piece_cells.max(1) as usize {
                continue;
            }
            // Cheap test first: the axis-aligned extent.
            let extent = axis_extent_cells(&geom, &self.stack[start..end]) as f32 * cell;
            if extent <= min_extent {
                continue;
            }
            let Some(rect) = cells_rect(&geom, &self.stack[start..end], &mut hull) else {
                continue;
            };
            if rect.width <= split.max_width_m && rect.length <= split.max_length_m {
                continue;
            }
            let range = libm::hypotf(rect.x, rect.y);
            let gap = split.gap_m + split.gap_per_m * range;
            let gap_cells = libm::floorf(gap / cell).max(0.0) as usize;
            let first_new = next;
            let max_len = libm::ceilf(split.max_length_m / cell) as u32;
            // Pieces smaller than `min_piece_cells` are kept when they are a person at their
            // range (far pedestrians leave fewer cells); the smallest such is the bound.
            let person = split.person.filter(|ps| ps.vertical_step_deg > 0.0);
            let far = person.map_or(split.min_piece_cells, |ps| {
                ps.gate_at(range + split.max_length_m, cell).min_cells
            });
            let min_cells = split.min_piece_cells.min(far).max(1);
            let ground = &self.ground;
            let accept = |p: &Piece| -> bool {
                if p.extent() > max_len {
                    return false;
                }
                if p.cells >= split.min_piece_cells {
                    return true;
                }
                let Some(ps) = person else {
                    return false;
                };
                let (x, y) = geom.cell_center(p.root_cell as usize);
                let g = ps.gate_at(libm::hypotf(x, y), cell);
                // With the frame's own step, only where its beams are too sparse for the
                // fixed gates: a dense sensor keeps the fixed 5-cell minimum.
                if ps.vertical_step_from_frame && !ps.sparser_than_fixed(&g) {
                    return false;
                }
                g.accepts(p, &geom, ground)
            };
            if let Ok(given) = split_component(
                &geom,
                &self.stack[start..end],
                self.labels,
                self.parent,
                self.morph.integral,
                idx as u16 + 1,
                &mut next,
                max_label,
                gap_cells,
                min_cells,
                self.cell_bits,
                self.cell_points,
                false,
                accept,
            ) {
                self.stats.split_clusters += given;
                if given > 0 {
                    self.regroup(idx, start, end, first_new, next);
                }
            }
        }
        self.label_stats.clusters = next - 1;
        if let Some(person) = split.person {
            self.split_persons(&person, (split.max_length_m, split.max_width_m), cap);
        }
    }

    /// The person pass ([`PersonSplit`]) over every cluster, after the coarse split; a
    /// cluster whose footprint exceeds `one_user` (length, width: the coarse split's bounds)
    /// is a structure ([`PersonSplit::structure_window_m`]).
    fn split_persons(&mut self, person: &PersonSplit, one_user: (f32, f32), cap: usize) {
        let geom = *self.grid.geometry();
        let cell = geom.cell_m();
        let k = self.label_stats.clusters as usize;
        let max_label = cap.min(CLUSTERS_MAX_CLUSTERS) as u16;
        let mut next = k as u16 + 1;
        let step = person.angular_step_deg.to_radians();
        let min_length_m = person
            .short_min_length_m
            .map_or(person.min_length_m, |m| m.min(person.min_length_m));
        let min_length_cells = min_length_m / cell;
        let mut hull = Hull::new();
        for idx in 0..k {
            let (start, end) = (self.ranges[idx].0 as usize, self.ranges[idx].1 as usize);
            if end - start < 4 {
                continue;
            }
            // The axis-aligned extent bounds the footprint's length from above and from
            // below (by 1/√2): enough for a trigger.
            if (axis_extent_cells(&geom, &self.stack[start..end]) as f32) <= min_length_cells {
                continue;
            }
            let Some(rect) = cells_rect(&geom, &self.stack[start..end], &mut hull) else {
                continue;
            };
            let (l0, l1) = person.car_length_m;
            let one_car =
                rect.width <= person.car_max_width_m && rect.length >= l0 && rect.length <= l1;
            if rect.length <= min_length_m || (one_car && person.car_outline_m.is_none()) {
                continue;
            }
            // Shorter than the standard search: a piece is cut only beside an upright rest.
            let upright_rest = (rect.length <= person.min_length_m)
                .then_some((person.structure_max_bottom_m, person.min_top_m));
            let outline = person
                .car_outline_m
                .filter(|_| one_car || person.outline_on_every_component);
            let structure = person
                .structure_window_m
                .filter(|_| rect.length > one_user.0 || rect.width > one_user.1);
            let (x, y) = geom.cell_center(self.stack[(start + end) / 2] as usize);
            let range = libm::hypotf(x, y);
            let per_piece = person.vertical_step_deg > 0.0;
            let spacing = range * step;
            let gap = person.gap_m.max(spacing);
            let gap_cells = libm::floorf(gap / cell).max(0.0) as usize;
            let min_cells = person.gate_at(range, cell).min_cells;
            let ground = &self.ground;
            // Each piece is judged at its own range (a long component spans several).
            let person_like = |p: &Piece| -> bool {
                let r = if per_piece {
                    let (x, y) = geom.cell_center(p.root_cell as usize);
                    libm::hypotf(x, y)
                } else {
                    range
                };
                person.gate_at(r, cell).accepts(p, &geom, ground)
            };
            let first_new = next;
            if let Ok(given) = split_component(
                &geom,
                &self.stack[start..end],
                self.labels,
                self.parent,
                self.morph.integral,
                idx as u16 + 1,
                &mut next,
                max_label,
                gap_cells,
                min_cells,
                self.cell_bits,
                self.cell_points,
                true,
                person_like,
            ) {
                if given > 0 {
                    let clear = (
                        person.min_clearance_m,
                        person.clearance_window_m,
                        person.stray_window_m.map(|w| {
                            (
                                w,
                                (person.structure_max_bottom_m, person.structure_max_top_m),
                            )
                        }),
                    );
                    let kept = self.keep_outside(
                        idx,
                        start,
                        end,
                        (first_new, next),
                        clear,
                        structure.map(|w| {
                            (
                                (
                                    w,
                                    (person.structure_max_bottom_m, person.structure_max_top_m),
                                ),
                                person.structure_nearest_surface,
                            )
                        }),
                        (outline, person.max_extent_m),
                        upright_rest,
                        (person.floating_rest
                            && rect.length <= person.car_length_m.1
                            && rect.width <= person.car_max_width_m)
                            .then_some(person.max_bottom_m),
                        &mut hull,
                    );
                    next = first_new + kept;
                    self.stats.split_clusters += u32::from(kept);
                    if kept > 0 {
                        self.regroup(idx, start, end, first_new, next);
                    }
                }
            }
        }
        self.label_stats.clusters = next - 1;
    }

    /// The merge-back ([`MergeBack`]) over every cluster after the split passes. Scratch:
    /// one [`MergeEntry`] per cluster (`memory.toml` `[clusters] max_clusters` of them, in the
    /// detector) holds its bounding box, union–find parent, person flag and new label; the
    /// morphology's integral image the cells of a candidate union. O(clusters² + merged
    /// cells · log); no allocation.
    fn merge_back(&mut self, mb: &MergeBack) {
        let geom = *self.grid.geometry();
        let cell = geom.cell_m();
        let k = (self.label_stats.clusters as usize).min(self.merge.len());
        if k < 2 {
            return;
        }
        let gate = self.frame_split.and_then(|s| s.person).unwrap_or_default();
        let scan_gap = mb.scan_gap_deg > 0.0;
        // Per cluster: rows, cols, parent, person flag (and the heights the scan-line gap
        // test reads, only when it is on).
        for idx in 0..k {
            let (a, b) = (self.ranges[idx].0 as usize, self.ranges[idx].1 as usize);
            let mut p = Piece {
                cells: (b - a) as u32,
                rows: (u32::MAX, 0),
                cols: (u32::MAX, 0),
                z_union: 0,
                points: 0,
                root_cell: self.stack.get(a).copied().unwrap_or(0),
            };
            let mut rc = geom.row_cursor();
            for &i in &self.stack[a..b] {
                let (r, c) = rc.rc(i as usize);
                let (r, c) = (r as u32, c as u32);
                p.rows = (p.rows.0.min(r), p.rows.1.max(r));
                p.cols = (p.cols.0.min(c), p.cols.1.max(c));
                p.z_union |= self.cell_bits[i as usize];
                p.points += u32::from(self.cell_points[i as usize]);
            }
            let (x, y) = geom.rc_center(
                (p.rows.0 + p.rows.1) as f32 * 0.5,
                (p.cols.0 + p.cols.1) as f32 * 0.5,
            );
            let person = b > a
                && gate
                    .gate_at(libm::hypotf(x, y), cell)
                    .accepts(&p, &geom, &self.ground);
            // Height band above the ground (NaN without cells or ground: never scan-joined).
            let ground = (scan_gap || mb.car_extent)
                .then(|| self.ground.ground_height(p.root_cell as usize))
                .flatten();
            let heights = match ground {
                Some(g) if p.z_union != 0 => [
                    geom.z_of_level(p.z_union.trailing_zeros()) - g,
                    geom.z_of_level(63 - p.z_union.leading_zeros()) + geom.z_cell_m() - g,
                ],
                _ => [f32::NAN; 2],
            };
            self.merge[idx] = MergeEntry {
                rows: [p.rows.0, p.rows.1],
                cols: [p.cols.0, p.cols.1],
                parent: idx as u32,
                person: u32::from(person),
                label: 0,
                heights,
            };
        }
        let root = |merge: &mut [MergeEntry], mut i: usize| -> usize {
            while merge[i].parent as usize != i {
                let gp = merge[merge[i].parent as usize].parent;
                merge[i].parent = gp;
                i = gp as usize;
            }
            i
        };
        let max_cells = libm::ceilf(mb.max_length_m / cell) as u32;
        let mut hull = Hull::new();
        let mut merged = false;
        // The scan-line gap's ground bitmap (built at its first candidate pair).
        let tail = self
            .morph
            .integral
            .len()
            .saturating_sub(geom.len().div_ceil(32));
        let mut ground_ready = false;
        for i in 0..k {
            if self.merge[i].is_empty() || (self.merge[i].person != 0 && !scan_gap) {
                continue;
            }
            for j in i + 1..k {
                if self.merge[j].is_empty() || (self.merge[j].person != 0 && !scan_gap) {
                    continue;
                }
                // A person-shaped piece joins only across a scan-line gap (its shadow test).
                let person = self.merge[i].person != 0 || self.merge[j].person != 0;
                let (bi, bj) = (self.merge[i].bounds(), self.merge[j].bounds());
                let dr = bj[0].saturating_sub(bi[1]).max(bi[0].saturating_sub(bj[1]));
                let dc = bj[2].saturating_sub(bi[3]).max(bi[2].saturating_sub(bj[3]));
                // Union's axis-aligned extent: a footprint longer than √2 · max_length in
                // both axes cannot be one car's.
                let span_r = bi[1].max(bj[1]) - bi[0].min(bj[0]) + 1;
                let span_c = bi[3].max(bj[3]) - bi[2].min(bj[2]) + 1;
                if span_r > max_cells || span_c > max_cells {
                    continue;
                }
                let near = |b: &[u32]| {
                    let (x, y) =
                        geom.rc_center((b[0] + b[1]) as f32 * 0.5, (b[2] + b[3]) as f32 * 0.5);
                    libm::hypotf(x, y)
                };
                let range = near(&bi).min(near(&bj));
                let reach = (2 * u32::from(mb.reach.radius_cells(range, cell)) + 1)
                    .max(libm::floorf(mb.min_reach_m / cell) as u32);
                // With the car-extent join, the width the union may have: the completed
                // car's (its visible part may already be wider than `max_width_m`: cells,
                // mirrors), as the piece lies inside it.
                let in_car = (mb.car_extent && !person && dr.max(dc) > reach)
                    .then(|| self.inside_car_extent(i, j, &gate, &mut hull))
                    .flatten();
                let max_width = in_car.map_or(mb.max_width_m, |w| mb.max_width_m.max(w + cell));
                if in_car.is_none() && (dr.max(dc) > reach || person) {
                    // Beyond the reach, or a person-shaped piece: only across a gap missing
                    // returns leave.
                    let tol = mb.scan_gap_deg.to_radians();
                    let far = near(&bi).max(near(&bj));
                    // Bounding boxes farther apart than that angle at the farther range
                    // (plus a cell) cannot be such a gap: no per-cell work.
                    let bound = libm::ceilf((far * libm::tanf(tol) + cell) / cell) as u32;
                    if !(tol > 0.0 && dr.max(dc) <= bound) {
                        continue;
                    }
                    let (ei, ej) = (self.merge[i], self.merge[j]);
                    let (ai, aj) = (self.ranges[i], self.ranges[j]);
                    if !ground_ready {
                        // Cells holding a ground return, a bitmap in the tail of the
                        // integral image (the union copies below stay under `tail`).
                        let bits = &mut self.morph.integral[tail..];
                        bits.fill(0);
                        for &p in &self.point_order[self.ground_from..self.n_listed] {
                            let c = self
                                .point_cell
                                .get(p as usize)
                                .map_or(NO_CELL, |c| c & !NOT_OBSTACLE);
                            if let Some(w) = bits.get_mut(c as usize / 32) {
                                *w |= 1 << (c % 32);
                            }
                        }
                        ground_ready = true;
                    }
                    let bits = &self.morph.integral[tail..];
                    let (ground, cell_bits) = (&self.ground, &*self.cell_bits);
                    let joins = scan_gap_joins(
                        &geom,
                        (
                            &self.stack[ai.0 as usize..ai.1 as usize],
                            &self.stack[aj.0 as usize..aj.1 as usize],
                        ),
                        (ei.heights, ej.heights),
                        tol,
                        reach as f32 * cell,
                        |c| {
                            bits.get(c / 32).is_some_and(|w| w >> (c % 32) & 1 != 0)
                                || cell_bits.get(c).is_some_and(|&z| {
                                    z != 0
                                        && ground.ground_height(c).is_some_and(|g| {
                                            geom.z_of_level(z.trailing_zeros()) - g
                                                <= SEEN_THROUGH_BELOW_M
                                        })
                                })
                        },
                    );
                    if !joins {
                        continue;
                    }
                }
                let (ri, rj) = (root(&mut self.merge, i), root(&mut self.merge, j));
                if ri == rj {
                    continue;
                }
                // Cells of both groups, row-major, for the hull.
                let mut m = 0usize;
                for g in 0..k {
                    let rg = root(&mut self.merge, g);
                    if rg != ri && rg != rj {
                        continue;
                    }
                    let (a, b) = (self.ranges[g].0 as usize, self.ranges[g].1 as usize);
                    if m + (b - a) > tail {
                        m = usize::MAX;
                        break;
                    }
                    self.morph.integral[m..m + (b - a)].copy_from_slice(&self.stack[a..b]);
                    m += b - a;
                }
                if m == usize::MAX {
                    continue;
                }
                let cells = &mut self.morph.integral[..m];
                cells.sort_unstable();
                let fits = cells_rect(&geom, cells, &mut hull)
                    .is_some_and(|r| r.length <= mb.max_length_m && r.width <= max_width);
                if fits {
                    let (lo, hi) = (ri.min(rj), ri.max(rj));
                    self.merge[hi].parent = lo as u32;
                    merged = true;
                }
            }
        }
        if !merged {
            return;
        }
        // New labels: roots in order; every labelled cell follows its root.
        let mut next = 0u32;
        for idx in 0..k {
            let r = root(&mut self.merge, idx);
            self.merge[idx].label = if r == idx {
                next += 1;
                next
            } else {
                0
            };
        }
        // Old label → new label (identity outside 1..=k, where no label lies).
        let mut remap = [0u16; CLUSTERS_MAX_CLUSTERS + 1];
        for (l, m) in remap.iter_mut().enumerate() {
            *m = l as u16;
        }
        for idx in 0..k {
            let r = root(&mut self.merge, idx);
            remap[idx + 1] = self.merge[r].label as u16;
        }
        // Every labelled cell, with obstacle points or only dilated, follows its old label's
        // root. The labels are read 16 at a time: an empty stretch of the grid is one test
        // (an OR of all 16, without an exit per label, so it compiles to a few vector
        // operations; `NO_LABEL` is 0).
        const _: () = assert!(NO_LABEL == 0);
        let n = geom.len();
        for run in self.labels[..n].chunks_mut(16) {
            if run.iter().fold(0, |any, &l| any | l) == NO_LABEL {
                continue;
            }
            for l in run.iter_mut() {
                if let Some(&m) = remap.get(*l as usize) {
                    *l = m;
                }
            }
        }
        self.label_stats.clusters = next as u16;
        self.merge_ranges(k, &remap);
    }

    /// [`MergeBack::car_extent`]: whether the smaller of clusters `i` and `j` is a piece of
    /// the car the larger would be — no larger than a person piece, its height band above
    /// the ground overlapping the larger's, its centre inside the completed footprint
    /// ([`complete_rect`] to the person pass's car outline) of the larger's cells.
    fn inside_car_extent(
        &self,
        i: usize,
        j: usize,
        gate: &PersonSplit,
        hull: &mut Hull,
    ) -> Option<f32> {
        let geom = self.grid.geometry();
        let cell = geom.cell_m();
        let size = |g: usize| self.ranges[g].1.saturating_sub(self.ranges[g].0);
        let (small, big) = if size(i) <= size(j) { (i, j) } else { (j, i) };
        let (es, eb) = (self.merge[small], self.merge[big]);
        let max_cells = libm::ceilf(gate.max_extent_m / cell) as u32;
        let b = es.bounds();
        if b[1] - b[0] + 1 > max_cells || b[3] - b[2] + 1 > max_cells {
            return None;
        }
        let ([s0, s1], [b0, b1]) = (es.heights, eb.heights);
        // NaN (no ground) fails every comparison: no join. The larger reaches a car's roof
        // line (the person gate's top, 1.2 m: lower than any car's roof, 1.4–1.9 m, higher
        // than a kerb, a hedge's low stretch or a bush, whose 1.3 m stretch seen end-on
        // the completion would otherwise take for a car's end).
        // And the smaller floats (lowest return above `structure_max_bottom_m`, 0.5 m): a
        // car's far part is seen over its near face or is its upper side (roof, windows);
        // a bit standing on the ground inside the completed footprint says instead that
        // the larger is no 4.4 m car (a post, a shorter car, a stretch of hedge).
        if !(s0 <= b1 && b0 <= s1 && b1 >= gate.min_top_m && s0 > gate.structure_max_bottom_m) {
            return None;
        }
        let (l, w) = gate.car_outline_m.unwrap_or((4.4, 1.8));
        let (a, e) = (self.ranges[big].0 as usize, self.ranges[big].1 as usize);
        let rect = cells_rect(geom, &self.stack[a..e], hull)?;
        let car = complete_rect(&rect, l, w);
        let (cx, cy) = geom.rc_center((b[0] + b[1]) as f32 * 0.5, (b[2] + b[3]) as f32 * 0.5);
        let (px, py) = (cx - car.x, cy - car.y);
        let (cs, sn) = (libm::cosf(car.yaw), libm::sinf(car.yaw));
        let inside = libm::fabsf(px * cs + py * sn) < car.length * 0.5
            && libm::fabsf(-px * sn + py * cs) < car.width * 0.5;
        inside.then_some(car.width)
    }

    /// After the merge-back relabelled cluster `idx` (of `k`) to `remap[idx + 1]`, the cells
    /// of every new label, grouped in label order as [`Detector::group_cells`] leaves them:
    /// each new label's old ranges, copied in turn and, where more than one, sorted (each
    /// range is row-major, so their merge is the row-major order the hull needs). O(cells)
    /// plus a sort of the merged clusters' cells; the morphology's integral image is the
    /// scratch (free by now).
    fn merge_ranges(&mut self, k: usize, remap: &[u16; CLUSTERS_MAX_CLUSTERS + 1]) {
        const END: u16 = u16::MAX;
        // Per new label its old clusters, a list in ascending order (built backwards).
        let mut head = [END; CLUSTERS_MAX_CLUSTERS + 1];
        let mut link = [END; CLUSTERS_MAX_CLUSTERS];
        let mut total = 0usize;
        for idx in (0..k).rev() {
            let l = usize::from(remap[idx + 1]);
            link[idx] = head[l];
            head[l] = idx as u16;
            total = total.max(self.ranges[idx].1 as usize);
        }
        let scratch = &mut self.morph.integral[..total];
        scratch.copy_from_slice(&self.stack[..total]);
        let labels = self.label_stats.clusters as usize;
        let mut at = 0usize;
        for l in 1..=labels {
            let from = at;
            let mut g = head[l];
            while g != END {
                let (a, b) = self.ranges[g as usize];
                let (a, b) = (a as usize, b as usize);
                self.stack[at..at + (b - a)].copy_from_slice(&scratch[a..b]);
                at += b - a;
                g = link[g as usize];
            }
            if head[l] != END && link[usize::from(head[l])] != END {
                self.stack[from..at].sort_unstable();
            }
            self.ranges[l - 1] = (from as u32, at as u32);
        }
    }

    /// Of the person pieces `first..next` cut from cluster `idx` (cells `stack[start..end]`),
    /// keep those whose centre lies at least `clear` m outside the footprint of what is left
    /// near them (the minimum-area rectangle of its cells within `window` m of the piece's
    /// centre): a person stands beside a car or a wall, not inside its outline, where the
    /// roof, bonnet and corner returns of a car come apart.
    /// With `car` (length, width), a piece is also refused when its centre lies inside that
    /// rectangle completed from the rest's ([`PersonSplit::car_outline_m`]), and every piece
    /// when the rest (all of it) is no longer than `min_rest_m` (no car left to stand by).
    /// With `structure` (window, (highest bottom, highest top): a component too large for
    /// any road user, [`PersonSplit::structure_window_m`]), a piece is kept when its lowest
    /// and highest returns lie within those heights and its centre lies `clear` m outside the
    /// convex hull of the rest's cells within the window of it, leaving out the rest's bits
    /// smaller than the piece that lie wholly inside that window.
    /// The others go back to `idx`; the kept ones are renumbered from `first`. Returns how
    /// many were kept. O(pieces × cells), at most 32 pieces.
    #[allow(clippy::too_many_arguments)]
    fn keep_outside(
        &mut self,
        idx: usize,
        start: usize,
        end: usize,
        (first, next): (u16, u16),
        (clear, window, strays): (f32, f32, Option<StandingWindow>),
        structure: Option<(StandingWindow, bool)>,
        (car, min_rest_m): (Option<(f32, f32)>, f32),
        upright_rest: Option<(f32, f32)>,
        floating: Option<f32>,
        hull: &mut Hull,
    ) -> u16 {
        let geom = *self.grid.geometry();
        let label = idx as u16 + 1;
        let n = usize::from(next - first).min(32);
        let mut judged = n;
        let mut sums = [(0.0f32, 0.0f32, 0u32); 32];
        let mut rc = geom.row_cursor();
        for &i in &self.stack[start..end] {
            let (r, c) = rc.rc(i as usize);
            let l = self.labels[i as usize];
            if l >= first && usize::from(l - first) < n {
                let (x, y) = geom.rc_center(r as f32, c as f32);
                let s = &mut sums[usize::from(l - first)];
                *s = (s.0 + x, s.1 + y, s.2 + 1);
            }
        }
        let mut map = [label; 32];
        let mut kept = 0u16;
        if let Some((max_bottom, min_top)) = upright_rest {
            // A short component: what is left must stand beside the piece (a pole, a sign,
            // a trunk, a person), not be a scrap of the piece's own body.
            let upright = self
                .piece_heights(start, end, label)
                .is_some_and(|(lo, hi)| lo <= max_bottom && hi >= min_top);
            if !upright {
                judged = 0;
            }
        }
        if car.is_some() {
            // A car-sized component: a person is cut off only beside a car, that is when what
            // is left is longer than any person piece. When it falls apart into person-sized
            // pieces only, there is no car to stand beside: one object (a partly seen car
            // whose sparse returns leave single empty cells) or a group, left whole.
            hull.clear();
            let mut rc = geom.row_cursor();
            let mut ends = RowEnds::new(hull);
            for &i in &self.stack[start..end] {
                let (r, c) = rc.rc(i as usize);
                if self.labels[i as usize] == label {
                    ends.push(geom.rc_center(r as f32, c as f32));
                }
            }
            drop(ends);
            let rest = hull.min_area_rect(geom.cell_m() * 0.5);
            if rest.is_none_or(|r| r.length <= min_rest_m) {
                judged = 0;
            }
        }
        // With `floating` (the highest bottom of a standing object): the rest's heights and
        // its range (centre of its cells), when it floats.
        let floats = floating.and_then(|max_bottom| {
            let (lo, _) = self
                .piece_heights(start, end, label)
                .filter(|&(lo, _)| lo > max_bottom)?;
            let (mut sx, mut sy, mut n) = (0.0f32, 0.0f32, 0u32);
            let mut rc = geom.row_cursor();
            for &i in &self.stack[start..end] {
                let (r, c) = rc.rc(i as usize);
                if self.labels[i as usize] == label {
                    let (x, y) = geom.rc_center(r as f32, c as f32);
                    (sx, sy, n) = (sx + x, sy + y, n + 1);
                }
            }
            (n > 0).then(|| (lo, libm::hypotf(sx / n as f32, sy / n as f32)))
        });
        for (j, &(sx, sy, c)) in sums[..judged].iter().enumerate() {
            let (cx, cy) = (sx / c.max(1) as f32, sy / c.max(1) as f32);
            let half = geom.cell_m() * 0.5;
            // The lowest ring on a person at this range may lie `r · step` above the ground.
            let ring_bottom = libm::hypotf(cx, cy) * self.standing_step_rad;
            if let Some((rest_lo, rest_range)) = floats {
                // The near, low part of a floating body is that body's.
                let under = libm::hypotf(cx, cy) < rest_range
                    && self
                        .piece_heights(start, end, first + j as u16)
                        .is_some_and(|(_, hi)| hi >= rest_lo - FLOATING_REST_REACH_M);
                if under {
                    continue;
                }
            }
            if let Some(((reach, (max_bottom, max_top)), nearest)) = structure {
                let max_bottom = max_bottom.max(ring_bottom);
                // Bits of the rest smaller than the piece itself, wholly near it, are not a
                // surface it stands beside (with `nearest`, nor any but the nearest).
                self.local_rest_hull(start, end, label, (cx, cy), (reach, nearest), c, hull);
                let standing = self
                    .piece_heights(start, end, first + j as u16)
                    .is_some_and(|(lo, hi)| lo <= max_bottom && hi <= max_top);
                if standing && hull.clearance((cx, cy), half).is_none_or(|d| d >= clear) {
                    map[j] = first + kept;
                    kept += 1;
                }
                continue;
            }
            // Cells are visited in row-major order, as the hull needs; with `strays`, the
            // rest's bits smaller than the piece wholly near it are left out when the piece
            // stands on the ground and is no taller than a person.
            // A person is at most 0.8 m across (the gate's 1.2 m footprint holds a stride).
            let max_extent_cells = libm::ceilf(0.8 / geom.cell_m()) as usize;
            let near = strays
                .filter(|&(_, (max_bottom, max_top))| {
                    let max_bottom = max_bottom.max(ring_bottom);
                    self.piece_heights(start, end, first + j as u16)
                        .is_some_and(|(lo, hi)| lo <= max_bottom && hi <= max_top)
                })
                .and_then(|(reach, _)| {
                    self.kept_bits(
                        start,
                        end,
                        label,
                        (cx, cy),
                        reach,
                        c,
                        Some((first + j as u16, max_extent_cells)),
                    )
                });
            hull.clear();
            let mut rc = geom.row_cursor();
            let mut ends = RowEnds::new(hull);
            for &i in &self.stack[start..end] {
                let (r, c) = rc.rc(i as usize);
                if self.labels[i as usize] == label {
                    let (x, y) = geom.rc_center(r as f32, c as f32);
                    if libm::fabsf(x - cx) <= window
                        && libm::fabsf(y - cy) <= window
                        && near.as_ref().is_none_or(|k| k.keeps(r, c))
                    {
                        ends.push((x, y));
                    }
                }
            }
            drop(ends);
            let rest = hull.min_area_rect(half);
            let within = |r: &Rect, margin: f32| {
                let (px, py) = (cx - r.x, cy - r.y);
                let (cs, sn) = (libm::cosf(r.yaw), libm::sinf(r.yaw));
                let u = px * cs + py * sn;
                let w = -px * sn + py * cs;
                libm::fabsf(u) < r.length * 0.5 + margin && libm::fabsf(w) < r.width * 0.5 + margin
            };
            let inside = rest.is_some_and(|r| {
                within(&r, clear) || car.is_some_and(|(l, w)| within(&complete_rect(&r, l, w), 0.0))
            });
            if !inside {
                map[j] = first + kept;
                kept += 1;
            }
        }
        for &i in &self.stack[start..end] {
            let l = &mut self.labels[i as usize];
            if *l >= first && usize::from(*l - first) < n {
                *l = map[usize::from(*l - first)];
            }
        }
        kept
    }

    /// Lowest and highest return above the ground (m) of the cells labelled `label` among
    /// `stack[start..end]`, the ground taken under the first of them; `None` when none has
    /// a return or the ground is unknown there.
    fn piece_heights(&self, start: usize, end: usize, label: u16) -> Option<(f32, f32)> {
        let geom = self.grid.geometry();
        let (mut z, mut first) = (0u64, None);
        for &i in &self.stack[start..end] {
            if self.labels[i as usize] == label {
                z |= self.cell_bits[i as usize];
                first = first.or(Some(i as usize));
            }
        }
        let g = self.ground.ground_height(first?)?;
        if z == 0 {
            return None;
        }
        let lo = geom.z_of_level(z.trailing_zeros()) - g;
        let hi = geom.z_of_level(63 - z.leading_zeros()) + geom.z_cell_m() - g;
        Some((lo, hi))
    }

    /// Into `hull`: the cells labelled `label` among `stack[start..end]` within `reach` m
    /// (at most 15 cells) of `at` in both axes, without the bits of fewer than `min_cells`
    /// touching cells that lie wholly inside that window (a person's own stray returns, a
    /// lone return of the structure: nothing a person stands beside); with `nearest`, only
    /// the bit (touching cells within the window) holding the kept cell nearest to `at`.
    /// Row-major, as the hull needs. O(cells + window); no allocation (window bitmaps and a
    /// fill list on the stack).
    #[allow(clippy::too_many_arguments)]
    fn local_rest_hull(
        &self,
        start: usize,
        end: usize,
        label: u16,
        at: (f32, f32),
        (reach, nearest): (f32, bool),
        min_cells: u32,
        hull: &mut Hull,
    ) {
        hull.clear();
        let Some(mut k) = self.kept_bits(start, end, label, at, reach, min_cells, None) else {
            return;
        };
        if nearest {
            k.keep_nearest_bit();
        }
        let geom = self.grid.geometry();
        let mut ends = RowEnds::new(hull);
        for (r, &bits) in k.bits[..k.n].iter().enumerate() {
            let mut b = bits;
            while b != 0 {
                let c = b.trailing_zeros() as isize;
                b &= b - 1;
                ends.push(geom.rc_center((k.r_lo + r as isize) as f32, (k.c_lo + c) as f32));
            }
        }
    }

    /// The cells labelled `label` among `stack[start..end]` within `reach` m (at most 15
    /// cells) of `at` in both axes, as a window bitmap, without the bits of fewer than
    /// `min_cells` touching cells that lie wholly inside the window, unless (with `piece`,
    /// the person piece's label) such a bit lies within one empty cell of both the piece and
    /// a kept bit. `None` when `at` is off the grid. O(cells + window); no allocation (a
    /// fill list on the stack).
    #[allow(clippy::too_many_arguments)]
    fn kept_bits(
        &self,
        start: usize,
        end: usize,
        label: u16,
        at: (f32, f32),
        reach: f32,
        min_cells: u32,
        piece: Option<(u16, usize)>,
    ) -> Option<WindowBits> {
        const W: usize = WindowBits::W;
        let geom = self.grid.geometry();
        let centre = geom.cell_index(at.0, at.1)?;
        let (r0, c0) = geom.cell_rc(centre);
        let h = (libm::floorf(reach / geom.cell_m()) as usize).min(W / 2);
        let n = 2 * h + 1;
        let (r_lo, c_lo) = (r0 as isize - h as isize, c0 as isize - h as isize);
        let mut todo = [0u32; W];
        let mut own = [0u32; W];
        // The window's rows are one stretch of cell indices: cells outside it are passed
        // over before their label is read or their row divided out.
        let ny = geom.ny();
        let rows = r_lo.max(0) as usize * ny..(r_lo + n as isize) as usize * ny;
        for &i in &self.stack[start..end] {
            if !rows.contains(&(i as usize)) {
                continue;
            }
            let l = self.labels[i as usize];
            if l != label && piece.is_none_or(|(p, _)| l != p) {
                continue;
            }
            let (r, c) = geom.cell_rc(i as usize);
            let (dr, dc) = (r as isize - r_lo, c as isize - c_lo);
            if (0..n as isize).contains(&dr) && (0..n as isize).contains(&dc) {
                let line = if l == label { &mut todo } else { &mut own };
                line[dr as usize] |= 1 << dc;
            }
        }
        // Touching bits by a fill over the window; big ones or those reaching its edge stay.
        let mut keep = [0u32; W];
        let mut small = [0u32; W];
        let mut list = [(0u8, 0u8); W * W];
        for r in 0..n {
            while todo[r] != 0 {
                let c = todo[r].trailing_zeros() as usize;
                let (len, edge) = fill_bit(&mut todo, n, (r, c), &mut list);
                let to = if edge || len >= min_cells as usize {
                    &mut keep
                } else {
                    &mut small
                };
                for &(pr, pc) in &list[..len] {
                    to[pr as usize] |= 1 << pc;
                }
            }
        }
        if let Some((_, max_extent)) = piece {
            // A small bit within one empty cell of both the piece and a kept bit bridges
            // them, and one within one empty cell of the piece that makes it wider than a
            // person (`max_extent` cells) continues it: a stretch of the same surface (a
            // car's rear seen end-on in pieces), not a stray beside the piece. It stays.
            let (near_own, near_keep) = (dilate2(&own, n), dilate2(&keep, n));
            let span = |rows: (usize, usize), cols: (usize, usize)| {
                (rows.1 + 1)
                    .saturating_sub(rows.0)
                    .max((cols.1 + 1).saturating_sub(cols.0))
            };
            let mut own_rows = (usize::MAX, 0usize);
            let mut own_cols = (usize::MAX, 0usize);
            for (r, &b) in own[..n].iter().enumerate().filter(|(_, &b)| b != 0) {
                own_rows = (own_rows.0.min(r), own_rows.1.max(r));
                own_cols = (
                    own_cols.0.min(b.trailing_zeros() as usize),
                    own_cols.1.max(31 - b.leading_zeros() as usize),
                );
            }
            for r in 0..n {
                while small[r] != 0 {
                    let c = small[r].trailing_zeros() as usize;
                    let (len, _) = fill_bit(&mut small, n, (r, c), &mut list);
                    let touches = |near: &[u32; W]| {
                        list[..len]
                            .iter()
                            .any(|&(pr, pc)| near[pr as usize] & (1 << pc) != 0)
                    };
                    let widens = || {
                        let (mut rows, mut cols) = (own_rows, own_cols);
                        for &(pr, pc) in &list[..len] {
                            rows = (rows.0.min(pr as usize), rows.1.max(pr as usize));
                            cols = (cols.0.min(pc as usize), cols.1.max(pc as usize));
                        }
                        span(rows, cols) > max_extent
                    };
                    if touches(&near_own) && (touches(&near_keep) || widens()) {
                        for &(pr, pc) in &list[..len] {
                            keep[pr as usize] |= 1 << pc;
                        }
                    }
                }
            }
        }
        Some(WindowBits {
            bits: keep,
            n,
            r_lo,
            c_lo,
        })
    }

    /// After cluster `idx`'s cells `stack[start..end]` were split into labels `idx + 1` and
    /// `first..next`, group them again by label (each group keeps the row-major order) and
    /// set their ranges: a counting sort, one pass to count and one to place. The
    /// morphology's integral image is the scratch (free by now).
    fn regroup(&mut self, idx: usize, start: usize, end: usize, first: u16, next: u16) {
        let m = end - start;
        let scratch = &mut self.morph.integral[..m];
        scratch.copy_from_slice(&self.stack[start..end]);
        let own = idx as u16 + 1;
        // Group 0 is `idx + 1`, group j + 1 is `first + j`; other labels are left out.
        let groups = usize::from(next.saturating_sub(first)) + 1;
        let group = |l: u16| -> Option<usize> {
            if l == own {
                Some(0)
            } else if l >= first && l < next {
                Some(usize::from(l - first) + 1)
            } else {
                None
            }
        };
        let mut at = [0u32; CLUSTERS_MAX_CLUSTERS + 2];
        if groups >= at.len() {
            return;
        }
        for &c in scratch.iter() {
            if let Some(g) = group(self.labels[c as usize]) {
                at[g + 1] += 1;
            }
        }
        at[0] = start as u32;
        for g in 0..groups {
            at[g + 1] += at[g];
        }
        for (g, label) in core::iter::once(own).chain(first..next).enumerate() {
            if let Some(r) = self.ranges.get_mut(label as usize - 1) {
                *r = (at[g], at[g + 1]);
            }
        }
        for &c in scratch.iter() {
            if let Some(g) = group(self.labels[c as usize]) {
                self.stack[at[g] as usize] = c;
                at[g] += 1;
            }
        }
    }

    /// Stage 5–6: box model, features and the front/top-view evidence of every cluster;
    /// keeps the effective obstacles. `points` are the frame's points (as given to
    /// [`Detector::cluster`]), for the box fit over raw points.
    pub fn finish(&mut self, points: &[Point]) {
        let geom = *self.grid.geometry();
        let k = self.label_stats.clusters as usize;
        let half = geom.cell_m() * 0.5;
        let mut hull = Hull::new();
        let mut refit = false;
        self.fit_slot[..k].fill(NO_SLOT);
        self.completed_from.fill(None);
        let face_values = self.cfg.face_values_always
            || self
                .classifier
                .as_ref()
                .is_none_or(|c| c.net.feature_mask & FACE_VALUES_MASK != 0);
        for idx in 0..k {
            if self.clusters[idx].n < self.cfg.min_cluster_points {
                self.stats.small_clusters += 1;
                continue;
            }
            let (start, end) = (self.ranges[idx].0 as usize, self.ranges[idx].1 as usize);
            hull.clear();
            let acc = &mut self.clusters[idx];
            let roi = self.cfg.roi;
            let mut touches_roi = false;
            let mut rc = geom.row_cursor();
            let heights = self.ground.heights();
            let mut ends = RowEnds::new(&mut hull);
            for &i in &self.stack[start..end] {
                let i = i as usize;
                acc.add_cell(self.cell_bits[i], heights.get(i).map(|h| h.height));
                let (r, c) = rc.rc(i);
                let (cx, cy) = geom.rc_center(r as f32, c as f32);
                touches_roi |= roi.contains(cx, cy, roi.z_min);
                ends.push((cx, cy));
            }
            drop(ends);
            if !touches_roi {
                // Wholly in the margin: seen only to judge objects the ROI's edge cuts.
                self.stats.outside_roi_clusters += 1;
                continue;
            }
            let acc = &self.clusters[idx];
            let Some(b) = hull.min_area_rect(half).and_then(|r| fit_box(acc, &r)) else {
                self.stats.small_clusters += 1;
                continue;
            };
            let mut f = features(acc, &b, geom.cell_m(), geom.z_cell_m());
            if face_values {
                let cells = self.stack[start..end]
                    .iter()
                    .map(|&i| (geom.cell_center(i as usize), self.cell_bits[i as usize]));
                [f.face_depth, f.side_depth, f.side_share] =
                    face_shape(acc, &b, cells, geom.cell_m());
                f = f.with_faces_from(self.cfg.face_min_length_m);
            }
            let front = front_view(acc, &b);
            let verdict = effective::fuse(&b, &front, &self.cfg.effective);
            if !verdict.keep {
                self.stats.rejected += 1;
                if !self.cfg.report_rejected {
                    continue;
                }
            }
            // The laser penetration rate needs beams traced through the box; not measured
            // here, so that source is vacuous (the decision degrades, it does not fail).
            let class = match &self.classifier {
                Some(c) if verdict.keep => ClassDecision::of(&c.classify(&f, &Evidence::default())),
                _ => ClassDecision::UNKNOWN,
            };
            let mut b = b;
            let mut seen = [b.x, b.y];
            if self.cfg.box_completion {
                let extent = match (self.profile(), class.completion_class()) {
                    (Some(p), Some(c)) => expected_extent(p, c),
                    _ => None,
                };
                if extent.is_some() && self.cfg.box_from_points {
                    // Refitted over the raw points once every obstacle is known.
                    let slot = self.obstacles.len();
                    if slot < OBSTACLES_MAX_OBSTACLES {
                        self.fit_slot[idx] = slot as u16;
                        refit = true;
                    }
                } else if let Some([l, w]) = extent {
                    let cells = self.stack[start..end]
                        .iter()
                        .map(|&i| geom.cell_center(i as usize));
                    if let Some(r) = lshape_rect(&hull, cells, half, 6.0) {
                        let slot = self.obstacles.len();
                        let from = self.completed_from.get_mut(slot);
                        seen = [r.x, r.y];
                        let r = complete_one(&self.cfg, from, &mut self.stats, &r, [l, w]);
                        b = placed(&b, &r);
                    }
                }
            }
            let o = Obstacle {
                bbox: b,
                features: f,
                verdict,
                class,
                cluster: idx as u16 + 1,
                seen_centre: seen,
            };
            if self.obstacles.push(o).is_err() {
                self.stats.obstacles_dropped += 1;
            }
        }
        if refit {
            self.refit_boxes(points);
        }
        if self.cfg.completion_refusal {
            self.refuse_refuted_completions(points);
        }
        self.stats.obstacles = self.obstacles.len() as u32;
        let st = &self.stats;
        if st.truncated_points > 0 || st.clusters_dropped > 0 || st.obstacles_dropped > 0 {
            log::debug!(
                "detect: frame over capacity: {} points truncated (memory.toml [frame] max_points), \
                 {} clusters dropped ([clusters] max_clusters), {} obstacles dropped \
                 ([obstacles] max_obstacles)",
                st.truncated_points,
                st.clusters_dropped,
                st.obstacles_dropped
            );
        }
    }

    /// The box completion over raw points: one pass over the frame's obstacle points keeps
    /// an even stride subsample (at most `OBSTACLES_BOX_POINTS`) of every cluster marked in
    /// `fit_slot`; its rectangle is searched over them
    /// ([`crate::perception::features::lshape_points`]) and completed to the class's size
    /// away from the sensor ([`crate::perception::features::complete_rect`]).
    fn refit_boxes(&mut self, points: &[Point]) {
        let m = self.obstacles.len();
        let kcap = OBSTACLES_BOX_POINTS;
        let k = self.label_stats.clusters as usize;
        self.fit_seen[..m].fill(0);
        self.fit_taken[..m].fill(0);
        for (idx, &slot) in self.fit_slot[..k].iter().enumerate() {
            if let Some(st) = self.fit_stride.get_mut(slot as usize) {
                let n = self.clusters[idx].n as usize;
                *st = n.div_ceil(kcap).max(1) as u32;
            }
        }
        // Locals, not fields, in the per-point loop (as in `occupancy`).
        let labels = &*self.labels;
        let fit_slot = &self.fit_slot;
        let (fit_seen, fit_taken) = (&mut self.fit_seen, &mut self.fit_taken);
        let (fit_stride, box_points) = (&self.fit_stride, &mut *self.box_points);
        let point_cell = &*self.point_cell;
        // The fitted clusters' points still to come: the statistics counted each cluster's
        // points under the same tests as below, so once all are seen the pass can stop.
        let mut remaining: usize = (self.fit_slot[..k].iter().zip(&self.clusters[..k]))
            .filter(|(&slot, _)| (slot as usize) < m)
            .map(|(_, acc)| acc.n as usize)
            .sum();
        for &i in &self.point_order[..self.n_obstacle] {
            if remaining == 0 {
                break;
            }
            let (Some(p), Some(c)) = (points.get(i as usize), point_cell.get(i as usize)) else {
                continue;
            };
            if *c & NOT_OBSTACLE != 0 {
                continue; // cut as an overhang
            }
            let l = labels.get(*c as usize).copied().unwrap_or(NO_LABEL);
            if l == NO_LABEL || l as usize > k {
                continue; // as the statistics
            }
            let slot = fit_slot.get(l as usize - 1).copied().unwrap_or(NO_SLOT);
            let s = slot as usize;
            if s >= m {
                continue;
            }
            remaining = remaining.wrapping_sub(1); // never below 0 (else: no early stop)
            let seen = fit_seen[s];
            fit_seen[s] = seen + 1;
            let taken = fit_taken[s] as usize;
            if seen.is_multiple_of(fit_stride[s]) && taken < kcap {
                box_points[s * kcap + taken] = [p.x, p.y];
                fit_taken[s] += 1;
            }
        }
        let profile = self.profile();
        let geom = *self.grid.geometry();
        let half = geom.cell_m() * 0.5;
        for (s, o) in self.obstacles.iter_mut().enumerate() {
            if self.fit_slot.get(o.cluster as usize - 1) != Some(&(s as u16)) {
                continue;
            }
            let Some([l, w]) = profile
                .zip(o.class.completion_class())
                .and_then(|(p, c)| expected_extent(p, c))
            else {
                continue;
            };
            let pts = &self.box_points[s * kcap..s * kcap + self.fit_taken[s] as usize];
            let Some(heading) = lshape_points(pts, BOX_FIT_STEP_DEG) else {
                continue;
            };
            // The heading from the points; the extent from every cell of the cluster (the
            // subsample may miss the sparse far end of a side seen at a grazing angle).
            let (a, b) = self.ranges[o.cluster as usize - 1];
            let cells = self.stack[a as usize..b as usize]
                .iter()
                .map(|&i| geom.cell_center(i as usize));
            if let Some(r) = rect_at(cells, heading, half) {
                let from = self.completed_from.get_mut(s);
                o.seen_centre = [r.x, r.y];
                let r = complete_one(&self.cfg, from, &mut self.stats, &r, [l, w]);
                o.bbox = placed(&o.bbox, &r);
            }
        }
    }

    /// The completions the ground refutes, undone: one pass over the frame's ground returns
    /// counts, per obstacle whose box the completion grew, the returns lying in the added
    /// part deeper than a ray can run under a body
    /// ([`crate::perception::features::ground_refutes`]); with [`REFUTING_RETURNS`] or more
    /// the obstacle keeps its fitted rectangle. O(ground points · grown boxes), a circle test
    /// first.
    fn refuse_refuted_completions(&mut self, points: &[Point]) {
        let m = self.obstacles.len();
        // The grown boxes: slot, the fitted rectangle it was grown from, the grown rectangle,
        // and the squared half-diagonal of the circle around it.
        let none = Rect {
            x: 0.0,
            y: 0.0,
            length: 0.0,
            width: 0.0,
            yaw: 0.0,
        };
        let mut grown = [(0u16, none, none, 0.0f32); OBSTACLES_MAX_OBSTACLES];
        let mut g = 0;
        // The axis-aligned box holding every grown box's circle: most ground returns lie
        // outside it and cost two comparisons.
        let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
        for (s, o) in self.obstacles.iter().enumerate() {
            if let Some(seen) = self.completed_from[s] {
                let b = &o.bbox;
                let done = Rect {
                    x: b.x,
                    y: b.y,
                    length: b.length,
                    width: b.width,
                    yaw: b.yaw,
                };
                let r2 = (b.length * b.length + b.width * b.width) * 0.25;
                grown[g] = (s as u16, seen, done, r2);
                g += 1;
                let r = libm::sqrtf(r2);
                lo = [lo[0].min(b.x - r), lo[1].min(b.y - r)];
                hi = [hi[0].max(b.x + r), hi[1].max(b.y + r)];
            }
        }
        if g == 0 {
            return;
        }
        self.refuting[..m].fill(0);
        let refuting = &mut self.refuting;
        // The ground returns as the occupancy pass listed them (overhangs are not among
        // them); each adds one to counts, so their order does not matter.
        let ground = &self.point_order[self.ground_from.min(self.n_listed)..self.n_listed];
        for &i in ground {
            let Some(p) = points.get(i as usize) else {
                continue;
            };
            if p.x < lo[0] || p.x > hi[0] || p.y < lo[1] || p.y > hi[1] {
                continue;
            }
            for (s, seen, done, r2) in &grown[..g] {
                let (dx, dy) = (p.x - done.x, p.y - done.y);
                if dx * dx + dy * dy <= *r2 && ground_refutes(seen, done, p.x, p.y) {
                    let r = &mut refuting[*s as usize];
                    *r = r.saturating_add(1);
                }
            }
        }
        for (s, seen, ..) in &grown[..g] {
            let s = *s as usize;
            if self.refuting[s] < REFUTING_RETURNS {
                continue;
            }
            if let Some(o) = self.obstacles.get_mut(s) {
                o.bbox = placed(&o.bbox, seen);
                o.seen_centre = [seen.x, seen.y];
                self.stats.completions_refused += 1;
            }
        }
    }

    /// Run every stage on one frame; returns its obstacles.
    pub fn process(&mut self, points: &[Point]) -> &[Obstacle] {
        self.process_remembering(points, None)
    }

    /// [`Detector::process`] with a ground memory: `memory` (the memory, the vehicle's local
    /// pose and the frame's time) seeds the patches without returns between the binning and
    /// the segmentation and remembers the segmentation's ground after it.
    pub fn process_remembering(
        &mut self,
        points: &[Point],
        memory: Option<(&mut GroundMemory<'_>, Pose2, Instant)>,
    ) -> &[Obstacle] {
        self.bin(points);
        match memory {
            Some((memory, pose, now)) => {
                let geom = *self.grid.geometry();
                let known = self.cfg.ground.known_ground;
                memory.seed(&mut self.ground, &geom, known.as_ref(), pose, now);
                self.segment_ground();
                memory.remember(&self.ground, &geom, known.as_ref(), pose, now);
            }
            None => self.segment_ground(),
        }
        self.occupancy(points);
        self.morphology();
        self.cluster(points);
        self.finish(points);
        &self.obstacles
    }
}

/// One obstacle point of height `z` in `cell` (a binned cell, below `geom.len()`): the cell's
/// count, its height-voxel mask and its mark in the occupied-cell bitmap. The mark is set at
/// every point, with no branch on whether it is the cell's first, which the scan order makes
/// hard to predict.
#[inline(always)]
fn add_obstacle_point(
    geom: &GridGeometry,
    cell: usize,
    z: f32,
    cell_points: &mut [u16],
    cell_bits: &mut [u64],
    occupied_bits: &mut [u64],
) {
    let (Some(k), Some(bits)) = (cell_points.get_mut(cell), cell_bits.get_mut(cell)) else {
        return;
    };
    if let Some(w) = occupied_bits.get_mut(cell / 64) {
        *w |= 1u64 << (cell % 64);
    }
    *k = k.saturating_add(1);
    if let Some(l) = geom.z_level(z) {
        *bits |= 1u64 << l;
    }
}

/// The indices of the set bits of a bitmap (bit `i % 64` of word `i / 64`), ascending: one
/// word load per 64 indices, one `trailing_zeros` per set bit.
struct SetBits<'b> {
    words: &'b [u64],
    w: usize,
    cur: u64,
}

impl<'b> SetBits<'b> {
    fn new(words: &'b [u64]) -> Self {
        Self {
            words,
            w: 0,
            cur: words.first().copied().unwrap_or(0),
        }
    }
}

impl Iterator for SetBits<'_> {
    type Item = usize;

    #[inline]
    fn next(&mut self) -> Option<usize> {
        while self.cur == 0 {
            self.w += 1;
            self.cur = *self.words.get(self.w)?;
        }
        let b = self.cur.trailing_zeros() as usize;
        self.cur &= self.cur - 1;
        Some(self.w * 64 + b)
    }
}

/// The merge-back's scan-line gap test ([`MergeBack::scan_gap_deg`]) for two pieces with
/// cells `a` and `b` (grid indices) and height bands `ha`, `hb` above the ground (m): a run of
/// missing returns of a scan line removes the surface over some azimuth steps, so the two
/// pieces it leaves of one surface (1) are separated, seen from the sensor, by at most the
/// run's angle `tol` (rad) of azimuth, (2) lie at the same range — their range intervals
/// within `reach_m` of each other, so a piece behind or before the other (a person before a
/// car) is not such a gap — and (3) return from the same heights: the same lasers cross both,
/// so their height bands overlap by at least half the shorter one (a person's band reaches
/// above a car's; a kerb or a roof line lies below or above it). Each cell counts with its
/// extent (half a cell around its centre, in angle and range). Bearings are taken about
/// the direction to the first cell of `a`, so a pair behind the sensor (±180°) is measured
/// across, not around.
///
/// And (4) the gap casts the pieces' shadow: through a gap between two objects the sensor
/// sees the ground behind them, through a gap of missing returns it sees nothing there. A
/// ray through the gap at height z at range r meets the ground at r · h / (h − z) for a
/// sensor h above it: for any height between the bumper (0.3 m) and a car's roof it lies
/// beyond 1.2 r (h ≤ 2.5 m), so the ground 1.3 r … 2 r behind a car is its shadow, which no
/// ray over its roof reaches either (a roof above h / 2 sends them beyond 2 r). So the
/// gap's bearing band from 1.3 to 2 times the nearer range is sampled (every cell along,
/// every cell across), and `ground_seen(cell)` (the detector: a ground return in the cell,
/// or an obstacle return at most [`SEEN_THROUGH_BELOW_M`] above the ground) at two samples
/// refuses; so does a band of which fewer than [`SHADOW_MIN_SAMPLES`] samples, or less than
/// half, lie in the grid (no evidence either way: beyond about 60 % of the grid's reach the
/// band leaves it). O(cells + samples), no allocation.
pub fn scan_gap_joins(
    geom: &GridGeometry,
    (a, b): (&[u32], &[u32]),
    (ha, hb): ([f32; 2], [f32; 2]),
    tol: f32,
    reach_m: f32,
    ground_seen: impl Fn(usize) -> bool,
) -> bool {
    let overlap = ha[1].min(hb[1]) - ha[0].max(hb[0]);
    let shorter = (ha[1] - ha[0]).min(hb[1] - hb[0]);
    // NaN (no ground, no cells) fails every comparison.
    if !(overlap >= 0.5 * shorter && shorter >= 0.0) {
        return false;
    }
    let Some(&first) = a.first() else {
        return false;
    };
    if b.is_empty() {
        return false;
    }
    let (ux, uy) = geom.cell_center(first as usize);
    let norm = libm::hypotf(ux, uy);
    if norm.is_nan() || norm < 1e-3 {
        return false;
    }
    let (ux, uy) = (ux / norm, uy / norm);
    let half = geom.cell_m() * 0.5;
    // [bearing min, max, range min, max] of a piece's cells.
    let extent = |cells: &[u32]| {
        let mut e = [
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::INFINITY,
            f32::NEG_INFINITY,
        ];
        for &c in cells {
            let (x, y) = geom.cell_center(c as usize);
            let r = libm::hypotf(x, y).max(half);
            let t = libm::atan2f(ux * y - uy * x, ux * x + uy * y);
            let w = half / r;
            e = [
                e[0].min(t - w),
                e[1].max(t + w),
                e[2].min(r - half),
                e[3].max(r + half),
            ];
        }
        e
    };
    let (ea, eb) = (extent(a), extent(b));
    let angle_gap = (eb[0] - ea[1]).max(ea[0] - eb[1]).max(0.0);
    let range_gap = (eb[2] - ea[3]).max(ea[2] - eb[3]).max(0.0);
    if !(angle_gap <= tol && range_gap <= reach_m) {
        return false;
    }
    // (4) The band between the pieces' facing edges, 1.3–2 times the nearer range out.
    let (lo, hi) = if eb[0] >= ea[1] {
        (ea[1], eb[0])
    } else if ea[0] >= eb[1] {
        (eb[1], ea[0])
    } else {
        // Bearings overlap: no gap of missing azimuth between them (one before the other,
        // or touching: the reach decides those, and never for a person-shaped piece).
        return false;
    };
    let near = ea[2].min(eb[2]).max(half);
    let cell = geom.cell_m();
    let (mut tried, mut samples, mut seen) = (0u32, 0u32, 0u32);
    let mut r = 1.3 * near;
    while r <= 2.0 * near {
        let step = cell / r;
        let mut t = lo;
        while t <= hi {
            let (st, ct) = libm::sincosf(t);
            let (x, y) = (r * (ux * ct - uy * st), r * (uy * ct + ux * st));
            tried += 1;
            if let Some(i) = geom.cell_index(x, y) {
                samples += 1;
                if ground_seen(i) {
                    seen += 1;
                    if seen >= 2 {
                        return false;
                    }
                }
            }
            t += step;
        }
        r += cell;
    }
    samples >= SHADOW_MIN_SAMPLES && 2 * samples >= tried
}

/// An obstacle cell in a gap's shadow band ([`scan_gap_joins`]) whose lowest return lies at
/// most this high above the ground was seen through the gap (m): over a car's roof (1.5 m) a
/// sensor at most 2.5 m up sees nothing lower than 2 · 1.5 − 2.5 = 0.5 m within 2 r.
pub const SEEN_THROUGH_BELOW_M: f32 = 0.5;

/// Samples of the gap's shadow band ([`scan_gap_joins`]) that must lie in the grid for a
/// scan-line join: with fewer, nothing says whether the gap shows the ground behind it.
pub const SHADOW_MIN_SAMPLES: u32 = 8;

/// One cluster in [`Detector::merge_back`]: its cells' bounding rows and columns, its parent
/// in the union–find over clusters, whether it looks like a person (never merged), and its
/// new label once the merges are done.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
struct MergeEntry {
    /// First and last grid row of its cells (`u32::MAX, 0` without cells).
    rows: [u32; 2],
    /// First and last grid column of its cells.
    cols: [u32; 2],
    /// Parent cluster index (itself at a root).
    parent: u32,
    /// 1 when it passes the person tests.
    person: u32,
    /// Its label after the merge (at a root; 0 elsewhere).
    label: u32,
    /// Lowest and highest return above the ground under its first cell (m; NaN unknown).
    heights: [f32; 2],
}

impl MergeEntry {
    const EMPTY: MergeEntry = MergeEntry {
        rows: [u32::MAX, 0],
        cols: [u32::MAX, 0],
        parent: 0,
        person: 0,
        label: 0,
        heights: [f32::NAN; 2],
    };

    /// Whether the cluster has no cells.
    fn is_empty(&self) -> bool {
        self.rows[0] == u32::MAX
    }

    /// `[first row, last row, first column, last column]`.
    fn bounds(&self) -> [u32; 4] {
        [self.rows[0], self.rows[1], self.cols[0], self.cols[1]]
    }
}

/// Ground returns in the part a completion adds that refuse it (one return may be a stray or
/// mixed return; a ray that met the ground leaves a run of them along its scan line).
const REFUTING_RETURNS: u16 = 3;

/// The box completion of the fitted rectangle `r` to the class's `[length, width]`
/// ([`complete_rect`]): with [`DetectConfig::completion_refusal`], `r` is kept (and counted in
/// `stats`) when it cannot be part of one member of the class ([`part_fits_class`]). Records
/// in `from` the rectangle the completion grew (for the ground test), or `None`.
fn complete_one(
    cfg: &DetectConfig,
    from: Option<&mut Option<Rect>>,
    stats: &mut FrameStats,
    r: &Rect,
    [length, width]: [f32; 2],
) -> Rect {
    let refusal = cfg.completion_refusal;
    if refusal && !part_fits_class(r, length, width) {
        stats.completions_refused += 1;
        return *r;
    }
    let done = complete_rect(r, length, width);
    if let Some(f) = from {
        *f = (refusal && done != *r).then_some(*r);
    }
    done
}

/// `b` moved to the ground-plane rectangle `r` (heights and the rest kept).
fn placed(b: &BoxModel, r: &Rect) -> BoxModel {
    BoxModel {
        x: r.x,
        y: r.y,
        length: r.length,
        width: r.width,
        yaw: r.yaw,
        ..*b
    }
}

/// Expected footprint (length, width in m) of class `c` of profile `p`, where one size fits
/// the class: cars and cyclists of the urban profile.
pub fn expected_extent(p: Profile, c: u8) -> Option<[f32; 2]> {
    match (p, c) {
        (Profile::Urban, 0) => Some([4.4, 1.8]),
        (Profile::Urban, 2) => Some([1.8, 0.6]),
        _ => None,
    }
}

/// The ROI widened by the configured margin on its four sides, the margin shrunk (in whole
/// cells) until the grid fits the budget.
fn grid_roi(cfg: &DetectConfig) -> Roi {
    use crate::config::budget::{GRID_MAX_CELLS_X, GRID_MAX_CELLS_Y};
    let r = cfg.roi;
    let c = cfg.cell_m;
    let want = if cfg.roi_margin_m.is_finite() {
        cfg.roi_margin_m.max(0.0)
    } else {
        0.0
    };
    // Cells the ROI needs along each axis (+2 for the alignment of the margin's edges).
    let need = |lo: f32, hi: f32| libm::ceilf((hi - lo) / c) + 2.0;
    let spare_x = (GRID_MAX_CELLS_X as f32 - need(r.x_min, r.x_max)).max(0.0);
    let spare_y = (GRID_MAX_CELLS_Y as f32 - need(r.y_min, r.y_max)).max(0.0);
    let m = want
        .min(libm::floorf(spare_x * 0.5) * c)
        .min(libm::floorf(spare_y * 0.5) * c);
    let below = if cfg.ground_band_m.is_finite() {
        cfg.ground_band_m.max(0.0)
    } else {
        0.0
    };
    Roi {
        x_min: r.x_min - m,
        x_max: r.x_max + m,
        y_min: r.y_min - m,
        y_max: r.y_max + m,
        z_min: r.z_min - below,
        ..r
    }
}

/// The front-view measurements of a cluster: height and ground gap.
fn front_view(acc: &ClusterAcc, b: &BoxModel) -> FrontView {
    let ground_gap = acc.ground().map_or(0.0, |g| (acc.z_min - g).max(0.0));
    FrontView {
        height: b.height,
        ground_gap,
    }
}

#[cfg(feature = "std")]
/// Heap storage for one [`Detector`], allocated once at start-up (std only).
#[cfg(feature = "std")]
pub struct DetectorStorage {
    point_cell: std::vec::Vec<u32>,
    point_order: std::vec::Vec<u32>,
    occupied_bits: std::vec::Vec<u64>,
    ground_cells: std::vec::Vec<GroundCell>,
    ground_patches: std::vec::Vec<GroundPatch>,
    cell_points: std::vec::Vec<u16>,
    cell_bits: std::vec::Vec<u64>,
    occupancy: std::vec::Vec<u8>,
    closed: std::vec::Vec<u8>,
    integral: std::vec::Vec<u32>,
    radius: std::vec::Vec<u16>,
    dilated: std::vec::Vec<u8>,
    labels: std::vec::Vec<u16>,
    stack: std::vec::Vec<u32>,
    parent: std::vec::Vec<u32>,
    clusters: std::vec::Vec<ClusterAcc>,
    box_points: std::vec::Vec<[f32; 2]>,
    memory_held: std::vec::Vec<RememberedPatch>,
    memory_next: std::vec::Vec<RememberedPatch>,
    memory_seeded: std::vec::Vec<u32>,
}

#[cfg(feature = "std")]
impl DetectorStorage {
    /// Storage of the budgeted capacities (`memory.toml`).
    pub fn new() -> Self {
        use crate::config::budget::{FRAME_MAX_POINTS, GRID_MAX_CELLS};
        let cells = GRID_MAX_CELLS;
        Self {
            point_cell: std::vec![NO_CELL; FRAME_MAX_POINTS],
            point_order: std::vec![0; FRAME_MAX_POINTS],
            occupied_bits: std::vec![0; GRID_MAX_CELLS.div_ceil(64)],
            ground_cells: std::vec![GroundCell::UNKNOWN; GroundMap::STORAGE_LEN],
            ground_patches: std::vec![GroundPatch::EMPTY; GroundMap::PATCH_STORAGE_LEN],
            cell_points: std::vec![0; cells],
            cell_bits: std::vec![0; cells],
            occupancy: std::vec![0; cells],
            closed: std::vec![0; cells],
            integral: std::vec![0; morph::INTEGRAL_LEN],
            radius: std::vec![0; cells],
            dilated: std::vec![0; cells],
            labels: std::vec![0; cells],
            stack: std::vec![0; cells],
            parent: std::vec![0; cells],
            clusters: std::vec![ClusterAcc::EMPTY; CLUSTERS_MAX_CLUSTERS],
            box_points: std::vec![[0.0; 2]; OBSTACLES_MAX_OBSTACLES * OBSTACLES_BOX_POINTS],
            memory_held: std::vec![RememberedPatch::EMPTY; GroundMemory::STORAGE_LEN],
            memory_next: std::vec![RememberedPatch::EMPTY; GroundMemory::STORAGE_LEN],
            memory_seeded: std::vec![0; GroundMemory::STORAGE_LEN],
        }
    }

    /// The buffers for [`Detector::new`] and a [`GroundMemory`] of `params` beside them.
    pub fn buffers_with_memory(
        &mut self,
        params: GroundMemoryParams,
    ) -> (DetectorBuffers<'_>, GroundMemory<'_>) {
        let memory = GroundMemory::new(
            params,
            &mut self.memory_held,
            &mut self.memory_next,
            &mut self.memory_seeded,
        );
        let buffers = DetectorBuffers {
            point_cell: &mut self.point_cell,
            point_order: &mut self.point_order,
            occupied_bits: &mut self.occupied_bits,
            ground_cells: &mut self.ground_cells,
            ground_patches: &mut self.ground_patches,
            cell_points: &mut self.cell_points,
            cell_bits: &mut self.cell_bits,
            occupancy: &mut self.occupancy,
            closed: &mut self.closed,
            morph: MorphScratch::new(&mut self.integral, &mut self.radius, &mut self.dilated),
            labels: &mut self.labels,
            stack: &mut self.stack,
            parent: &mut self.parent,
            clusters: &mut self.clusters,
            box_points: &mut self.box_points,
        };
        (buffers, memory)
    }

    /// The buffers for [`Detector::new`].
    pub fn buffers(&mut self) -> DetectorBuffers<'_> {
        self.buffers_with_memory(GroundMemoryParams::default()).0
    }
}

#[cfg(feature = "std")]
impl Default for DetectorStorage {
    fn default() -> Self {
        Self::new()
    }
}
/// The longer side, in cells, of the axis-aligned bounding box of `cells` (grid indices in
/// row-major order; at least one).
fn axis_extent_cells(geom: &GridGeometry, cells: &[u32]) -> usize {
    let (mut r0, mut r1, mut c0, mut c1) = (usize::MAX, 0, usize::MAX, 0);
    for (r, first, last) in geom.row_runs(cells) {
        r0 = r0.min(r);
        r1 = r1.max(r);
        c0 = c0.min(first);
        c1 = c1.max(last);
    }
    (r1 - r0).max(c1 - c0) + 1
}

/// The minimum-area rectangle of the cells' squares (`hull` is the reused scratch hull;
/// `cells` in row-major order). Only each row's end cells are pushed, as [`RowEnds`]
/// would push them: the cells between lie on the segment joining them.
fn cells_rect(
    geom: &GridGeometry,
    cells: &[u32],
    hull: &mut Hull,
) -> Option<crate::perception::features::Rect> {
    hull.clear();
    for (r, first, last) in geom.row_runs(cells) {
        hull.push(geom.rc_center(r as f32, first as f32));
        if last != first {
            hull.push(geom.rc_center(r as f32, last as f32));
        }
    }
    hull.min_area_rect(geom.cell_m() * 0.5)
}

#[cfg(test)]
mod tests {
    use super::{axis_extent_cells, cells_rect, GridGeometry, SetBits, WindowBits};
    use crate::config::Roi;
    use crate::perception::features::{Hull, RowEnds};

    /// The row-end search gives the rectangle and extent of the cell-by-cell forms, bit for
    /// bit: 500 random row-major cell lists (1 to all cells of a random box, rows of one
    /// cell and full rows, the grid's first and last row and column included).
    #[test]
    fn row_ends_by_search_equal_the_cell_by_cell_forms() {
        let roi = Roi {
            x_min: -20.0,
            x_max: 20.0,
            y_min: -12.0,
            y_max: 12.0,
            ..Roi::default()
        };
        let geom = GridGeometry::new(roi, 0.1, 0.1).unwrap();
        let mut seed = 0x2026_1222u64;
        let mut rnd = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        let (mut h1, mut h2) = (Hull::new(), Hull::new());
        for t in 0..500 {
            let (nx, ny) = (geom.nx(), geom.ny());
            let r0 = rnd() as usize % nx;
            let r1 = (r0 + 1 + rnd() as usize % 40).min(nx);
            let c0 = if t % 5 == 0 { 0 } else { rnd() as usize % ny };
            let c1 = if t % 7 == 0 {
                ny
            } else {
                (c0 + 1 + rnd() as usize % 60).min(ny)
            };
            let density = 1 + rnd() % 100;
            let mut cells: std::vec::Vec<u32> = (r0..r1)
                .flat_map(|r| (c0..c1).map(move |c| (r * ny + c) as u32))
                .filter(|_| rnd() % 100 < density)
                .collect();
            if cells.is_empty() {
                cells.push((r0 * ny + c0) as u32);
            }
            h1.clear();
            let mut rc = geom.row_cursor();
            let mut ends = RowEnds::new(&mut h1);
            let (mut a0, mut a1, mut b0, mut b1) = (usize::MAX, 0, usize::MAX, 0);
            for &i in &cells {
                let (r, c) = rc.rc(i as usize);
                ends.push(geom.rc_center(r as f32, c as f32));
                (a0, a1, b0, b1) = (a0.min(r), a1.max(r), b0.min(c), b1.max(c));
            }
            drop(ends);
            let want = h1.min_area_rect(geom.cell_m() * 0.5);
            let got = cells_rect(&geom, &cells, &mut h2);
            let bits = |r: Option<crate::perception::features::Rect>| {
                r.map(|r| [r.x, r.y, r.length, r.width, r.yaw].map(f32::to_bits))
            };
            assert_eq!(bits(got), bits(want), "list {t}");
            assert_eq!(axis_extent_cells(&geom, &cells), (a1 - a0).max(b1 - b0) + 1);
        }
    }

    #[test]
    fn the_nearest_surface_is_kept_with_its_touching_cells_only() {
        // A 7 × 7 window, centre (3, 3): a bit of two cells 2 from the centre with a
        // diagonal neighbour, and a larger bit 3 away on the other side.
        let mut k = WindowBits {
            bits: [0; WindowBits::W],
            n: 7,
            r_lo: 10,
            c_lo: 20,
        };
        let set = |k: &mut WindowBits, r: usize, c: usize| k.bits[r] |= 1 << c;
        for (r, c) in [(3, 5), (2, 5), (1, 6)] {
            set(&mut k, r, c);
        }
        for (r, c) in [(1, 0), (2, 0), (3, 0), (4, 0), (5, 0)] {
            set(&mut k, r, c);
        }
        k.keep_nearest_bit();
        let mut kept: std::vec::Vec<(usize, usize)> = std::vec::Vec::new();
        for r in 0..7 {
            for c in 0..7 {
                if k.keeps(10 + r, 20 + c) {
                    kept.push((r, c));
                }
            }
        }
        assert_eq!(kept, std::vec![(1, 6), (2, 5), (3, 5)]);
        // Outside the window every cell is kept, as before.
        assert!(k.keeps(0, 0));
        // An empty window stays empty.
        let mut e = WindowBits {
            bits: [0; WindowBits::W],
            n: 5,
            r_lo: 0,
            c_lo: 0,
        };
        e.keep_nearest_bit();
        assert!(e.bits.iter().all(|&b| b == 0));
    }

    #[test]
    fn set_bits_are_the_set_indices_in_order() {
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        for len in [0usize, 1, 2, 5, 17] {
            for density in [0u32, 1, 8, 63, 64] {
                let mut words = std::vec![0u64; len];
                for w in words.iter_mut() {
                    for b in 0..64 {
                        x ^= x << 13;
                        x ^= x >> 7;
                        x ^= x << 17;
                        if (x % 64) < u64::from(density) {
                            *w |= 1 << b;
                        }
                    }
                }
                let want: std::vec::Vec<usize> = (0..len * 64)
                    .filter(|i| words[i / 64] >> (i % 64) & 1 == 1)
                    .collect();
                let got: std::vec::Vec<usize> = SetBits::new(&words).collect();
                assert_eq!(got, want, "len {len} density {density}");
            }
        }
    }
}
