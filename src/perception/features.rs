//! The oriented box model and the feature vector of paper 000 §3.2.
//!
//! **Box model.** The yaw is fitted as the minimum-area rectangle of the cluster's occupied
//! top-view cells: [`Hull`] builds the convex hull of the cell centres with Andrew's monotone
//! chain as the cells arrive in row-major (x, then y) order — no sorting, no allocation — and
//! [`Hull::min_area_rect`] tries the direction of every hull edge (the minimum-area enclosing
//! rectangle has a side on a hull edge), padding each side by the cell's half-width projected
//! on it. `length` is the longer side and `yaw` its direction, in `(−π/2, π/2]` about z (a box
//! has no front, so yaw is defined modulo π). The bottom is the ground under the cluster where the ground
//! segmentation knows it (and it lies below the lowest point), else the lowest point; the top
//! is the highest point. `(x, y, z)` is the box centre.
//!
//! **Features** ([`FeatureVector`]): area = length × width (Eq. 12), volume = area × height
//! (Eq. 13), 3-D voxel density = occupied voxels / voxels of the box (Eq. 14), reflectance
//! variance — the true sample variance Σ(r − r̄)² / (n − 1) (the paper's Eq. 15 lacks the
//! square), the eigenvalues of the point covariance (Eq. 16, nalgebra's symmetric
//! eigen-decomposition, descending), the point count and the horizontal range of the centre;
//! then shape values that do not follow the sensor (sides, footprint fill, eigenvalue ratios,
//! height profile) and, from a second pass over the occupied cells, the face shape
//! ([`face_shape`]: how deep inside the footprint rectangle the cells and the body's cells lie;
//! the detector runs that pass only where a network reads it, and sets the values to 0 on
//! footprints shorter than [`FACE_MIN_LENGTH_M`]).
//!
//! [`from_points`] computes the same box and features for a cut-out object (training data),
//! with a local grid aligned like the vehicle-frame grid, so training and detection see one
//! feature definition.

use crate::perception::cluster::ClusterAcc;
use crate::point::Point;
use core::f32::consts::{FRAC_PI_2, PI};
use heapless::vec::VecView;

/// An oriented 3-D box in the vehicle frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BoxModel {
    /// Centre, forward (m).
    pub x: f32,
    /// Centre, left (m).
    pub y: f32,
    /// Centre, up (m).
    pub z: f32,
    /// Longer horizontal side (m).
    pub length: f32,
    /// Shorter horizontal side (m).
    pub width: f32,
    /// Vertical size, ground (or lowest point) to highest point (m).
    pub height: f32,
    /// Direction of `length` about z (rad, `(−π/2, π/2]`).
    pub yaw: f32,
}

/// Number of values in [`FeatureVector::to_array`].
pub const FEATURE_LEN: usize = 21;

/// The feature vector of one obstacle.
///
/// The first nine values are paper 000's (Eq. 12–16, point count, range). The others
/// describe the shape only, in ways that do not depend on how many beams the sensor has, how
/// densely it samples the object at its range, or how it scales reflectance: the box's three
/// sides, the share of its footprint cells that hold returns (top view: a 32-beam sensor
/// fills the cells of a car's side as a 128-beam one does, while the 3-D voxel density
/// falls with the beam spacing), and ratios of the covariance's eigenvalues and of its
/// vertical variance, which a uniform thinning of the points leaves unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FeatureVector {
    /// Footprint area, length × width (m²).
    pub area: f32,
    /// Box volume, area × height (m³).
    pub volume: f32,
    /// Occupied voxels / voxels of the box, 0–1.
    pub density: f32,
    /// Sample variance of the reflectance (KITTI scale 0–1, so 0–0.25).
    pub reflectance_variance: f32,
    /// Eigenvalues of the point covariance (m²), largest first.
    pub eigenvalues: [f32; 3],
    /// Points in the obstacle.
    pub points: u32,
    /// Horizontal range of the box centre from the vehicle-frame origin (m).
    pub range: f32,
    /// Longer horizontal side of the box (m).
    pub length: f32,
    /// Shorter horizontal side of the box (m).
    pub width: f32,
    /// Vertical size of the box (m).
    pub height: f32,
    /// Occupied top-view cells / cells of the box footprint, 0–1.
    pub fill: f32,
    /// Linearity of the points, (λ1 − λ2) / λ1, 0–1 (0 without eigenvalues).
    pub linearity: f32,
    /// Planarity of the points, (λ2 − λ3) / λ1, 0–1 (0 without eigenvalues).
    pub planarity: f32,
    /// Share of the point variance that is vertical, var(z) / trace, 0–1 (a pole or a
    /// person: high; a car, a wall seen along it: low).
    pub verticality: f32,
    /// Height of the points' centroid above the box bottom (the ground where known) as a
    /// share of the box height, 0–1: where the object's mass sits (a car's returns
    /// come from its sides and roof, a tree's from its crown, a person's and a pole's from
    /// all along). A uniform thinning of the beams leaves it unchanged.
    pub z_centroid: f32,
    /// Standard deviation of the points' height as a share of the box height, 0–1 (points
    /// spread evenly over the height: about 0.29; bunched at one level: low).
    pub z_spread: f32,
    /// Mean depth of the occupied top-view cells inside the footprint rectangle — each
    /// cell's distance to the nearest side, less half a cell — as a share of the
    /// rectangle's half-width less half a cell, 0–1 ([`face_shape`]): a car shows the
    /// sensor one or two planar faces, whose cells lie on the rectangle's sides (near 0); a
    /// bush's rounded, porous surface leaves cells inside it; a filled rectangle gives 1/3.
    pub face_depth: f32,
    /// [`FeatureVector::face_depth`] of the *body* cells only — those with a return in the
    /// band from 25 % to 55 % of the cluster's height ([`BODY_BAND`]) — 0–1: a sensor above
    /// a car sees its roof and bonnet inside the footprint, but the body below the windows
    /// only on the faces it looks at; a bush's foliage at that height fills its inside.
    pub side_depth: f32,
    /// Share of the body cells within [`SIDE_CELLS`] cells of the footprint rectangle's
    /// sides, 0–1.
    pub side_share: f32,
}

impl FeatureVector {
    /// Names of the values of [`FeatureVector::to_array`], in order.
    pub const NAMES: [&'static str; FEATURE_LEN] = [
        "area",
        "volume",
        "density",
        "reflectance_variance",
        "eigen1",
        "eigen2",
        "eigen3",
        "points",
        "range",
        "length",
        "width",
        "height",
        "fill",
        "linearity",
        "planarity",
        "verticality",
        "z_centroid",
        "z_spread",
        "face_depth",
        "side_depth",
        "side_share",
    ];

    /// The features as one array (order of [`FeatureVector::NAMES`]).
    pub fn to_array(&self) -> [f32; FEATURE_LEN] {
        [
            self.area,
            self.volume,
            self.density,
            self.reflectance_variance,
            self.eigenvalues[0],
            self.eigenvalues[1],
            self.eigenvalues[2],
            self.points as f32,
            self.range,
            self.length,
            self.width,
            self.height,
            self.fill,
            self.linearity,
            self.planarity,
            self.verticality,
            self.z_centroid,
            self.z_spread,
            self.face_depth,
            self.side_depth,
            self.side_share,
        ]
    }

    /// The feature vector of a [`FeatureVector::to_array`] array (the point count is
    /// rounded down and clamped to 0).
    pub fn from_array(f: &[f32; FEATURE_LEN]) -> Self {
        FeatureVector {
            area: f[0],
            volume: f[1],
            density: f[2],
            reflectance_variance: f[3],
            eigenvalues: [f[4], f[5], f[6]],
            points: f[7].max(0.0) as u32,
            range: f[8],
            length: f[9],
            width: f[10],
            height: f[11],
            fill: f[12],
            linearity: f[13],
            planarity: f[14],
            verticality: f[15],
            z_centroid: f[16],
            z_spread: f[17],
            face_depth: f[18],
            side_depth: f[19],
            side_share: f[20],
        }
    }
}

/// Shortest fitted footprint (m, the box's longer side) whose face values
/// ([`FeatureVector::face_depth`], [`FeatureVector::side_depth`],
/// [`FeatureVector::side_share`]) describe faces: below a small car's outline (its width,
/// 1.5 m) nothing has a planar side a few cells deep to look at — a person's or a post's
/// footprint is 3–8 cells across, so how many of them lie on its outline says how densely
/// the sensor sampled it (near and dense: filled; far and sparse: a ring), not its shape.
/// Chosen from the objects' sizes before any measurement, not tuned.
pub const FACE_MIN_LENGTH_M: f32 = 1.5;

impl FeatureVector {
    /// The same features with the face values set to 0 (their value without cells, read
    /// as *no face*) when the box's longer side is shorter than `min_length_m`
    /// ([`FACE_MIN_LENGTH_M`]; 0 keeps them everywhere).
    pub fn with_faces_from(self, min_length_m: f32) -> Self {
        if self.length < min_length_m {
            FeatureVector {
                face_depth: 0.0,
                side_depth: 0.0,
                side_share: 0.0,
                ..self
            }
        } else {
            self
        }
    }
}

/// Wrap an angle into `(−π/2, π/2]`.
fn wrap_half_pi(mut a: f32) -> f32 {
    while a > FRAC_PI_2 {
        a -= PI;
    }
    while a <= -FRAC_PI_2 {
        a += PI;
    }
    a
}

/// Most hull vertices kept per chain (lattice hulls in a 256 × 256 grid have far fewer).
pub const HULL_MAX: usize = 256;

/// An oriented rectangle in the ground plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    /// Centre x (m).
    pub x: f32,
    /// Centre y (m).
    pub y: f32,
    /// Longer side (m).
    pub length: f32,
    /// Shorter side (m).
    pub width: f32,
    /// Direction of the longer side (rad, `(−π/2, π/2]`).
    pub yaw: f32,
}

/// Convex hull of points fed in ascending (x, then y) order (Andrew's monotone chain).
pub struct Hull {
    lower: heapless::Vec<(f32, f32), HULL_MAX>,
    upper: heapless::Vec<(f32, f32), HULL_MAX>,
    points: u32,
    /// Points that could not be kept because a chain was full (the hull is then approximate).
    pub overflow: u32,
}

/// Hull vertices in order (both chains: at most `2 × HULL_MAX`).
type Vertices = heapless::Vec<(f32, f32), { 2 * HULL_MAX }>;

#[inline]
fn cross(o: (f32, f32), a: (f32, f32), b: (f32, f32)) -> f32 {
    (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
}

/// Drops the chain's last points while they and `p` do not turn the chain's way
/// (counter-clockwise for the lower chain, clockwise for the upper one).
#[inline]
fn trim_chain(chain: &mut VecView<(f32, f32)>, p: (f32, f32), upper: bool) {
    while let [.., a, b] = **chain {
        let c = cross(a, b, p);
        if !(if upper { c >= 0.0 } else { c <= 0.0 }) {
            break;
        }
        chain.pop();
    }
}

impl Default for Hull {
    fn default() -> Self {
        Self::new()
    }
}

impl Hull {
    /// An empty hull.
    pub const fn new() -> Self {
        Self {
            lower: heapless::Vec::new(),
            upper: heapless::Vec::new(),
            points: 0,
            overflow: 0,
        }
    }

    /// Forget every point (the buffers stay).
    pub fn clear(&mut self) {
        self.lower.clear();
        self.upper.clear();
        self.points = 0;
        self.overflow = 0;
    }

    /// Add the next point; points must come in ascending (x, then y) order.
    #[inline]
    pub fn push(&mut self, p: (f32, f32)) {
        self.points += 1;
        trim_chain(self.lower.as_mut_view(), p, false);
        trim_chain(self.upper.as_mut_view(), p, true);
        if self.lower.is_full() || self.upper.is_full() {
            self.overflow += 1;
        } else {
            // Neither push can fail: both chains have room.
            let _ = self.lower.push(p);
            let _ = self.upper.push(p);
        }
    }

    /// Hull vertices, counter-clockwise (lower chain, then upper chain backwards); the
    /// origin alone for an empty hull, so a caller always has one vertex to measure.
    fn vertices(&self) -> Vertices {
        let mut out = Vertices::new();
        let _ = out.extend_from_slice(&self.lower);
        if out.is_empty() {
            let _ = out.push((0.0, 0.0));
            return out;
        }
        // Skip the upper chain's ends: they are the lower chain's ends.
        if self.upper.len() > 2 {
            for &p in self.upper[1..self.upper.len() - 1].iter().rev() {
                let _ = out.push(p); // room: 2 × HULL_MAX
            }
        }
        out
    }

    /// How far `p` lies outside the hull of the squares of half-width `half` centred on the
    /// points (m): the distance from `p` to the points' convex polygon (a point or a segment
    /// when they are one or collinear) less `half`, negative inside (less the distance to
    /// its boundary); `None` when no point was added.
    pub fn clearance(&self, p: (f32, f32), half: f32) -> Option<f32> {
        if self.points == 0 {
            return None;
        }
        let v = self.vertices();
        let n = v.len();
        let to_segment = |a: (f32, f32), b: (f32, f32)| {
            let (dx, dy) = (b.0 - a.0, b.1 - a.1);
            let len2 = dx * dx + dy * dy;
            let t = if len2 > 0.0 {
                (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            libm::hypotf(p.0 - a.0 - t * dx, p.1 - a.1 - t * dy)
        };
        let mut d = f32::INFINITY;
        let mut inside = n >= 3;
        for i in 0..n {
            let (a, b) = (v[i], v[(i + 1) % n]);
            d = d.min(to_segment(a, b));
            // Counter-clockwise: inside lies left of every edge.
            inside &= cross(a, b, p) >= 0.0;
        }
        Some(if inside { -d - half } else { d - half })
    }

    /// The minimum-area rectangle holding the squares of half-width `half` centred on the
    /// points; `None` when no point was added.
    pub fn min_area_rect(&self, half: f32) -> Option<Rect> {
        if self.points == 0 {
            return None;
        }
        let v = self.vertices();
        let n = v.len();
        let mut best: Option<(f32, f32, f32, f32, f32, f32, f32)> = None;
        // Directions to try: every hull edge; a single point or a segment also tries the axis.
        let tries = if n >= 2 { n } else { 1 };
        for i in 0..tries {
            let (c, s) = if n >= 2 {
                let (a, b) = (v[i], v[(i + 1) % n]);
                let (dx, dy) = (b.0 - a.0, b.1 - a.1);
                let len = libm::sqrtf(dx * dx + dy * dy);
                if len <= 0.0 {
                    continue;
                }
                (dx / len, dy / len)
            } else {
                (1.0, 0.0)
            };
            let (mut u0, mut u1, mut w0, mut w1) = (
                f32::INFINITY,
                f32::NEG_INFINITY,
                f32::INFINITY,
                f32::NEG_INFINITY,
            );
            for &(x, y) in &v[..n.max(1)] {
                let u = x * c + y * s;
                let w = -x * s + y * c;
                u0 = u0.min(u);
                u1 = u1.max(u);
                w0 = w0.min(w);
                w1 = w1.max(w);
            }
            // A cell's square projects onto a unit direction with half-width half·(|c| + |s|).
            let pad = half * (libm::fabsf(c) + libm::fabsf(s));
            let (du, dw) = (u1 - u0 + 2.0 * pad, w1 - w0 + 2.0 * pad);
            let area = du * dw;
            // Ties (within 0.1 %) keep the first direction found.
            if best.is_none_or(|b| area < b.0 * 0.999) {
                best = Some((area, c, s, (u0 + u1) * 0.5, (w0 + w1) * 0.5, du, dw));
            }
        }
        let (_, c, s, uc, wc, du, dw) = best?;
        Some(rect_in_frame(c, s, libm::atan2f(s, c), (uc, wc), (du, dw)))
    }
}

/// Feeds a [`Hull`] only the two ends of each run of points with one x (a grid row of a
/// row-major cell list): the points between them lie on the segment joining them, and the
/// monotone chain drops such points exactly (their cross products are 0), so the hull is the
/// same, at a fraction of the pushes. Points must come in the hull's ascending order; the
/// run's last point is pushed when the next run starts or this feeder is dropped.
pub struct RowEnds<'h> {
    hull: &'h mut Hull,
    /// Last point of the current run, held back while the run may continue.
    tail: Option<(f32, f32)>,
    /// x of the current run (NaN before the first point).
    run_x: f32,
}

impl<'h> RowEnds<'h> {
    /// A feeder into `hull`.
    pub fn new(hull: &'h mut Hull) -> Self {
        Self {
            hull,
            tail: None,
            run_x: f32::NAN,
        }
    }

    /// Offer the next point.
    #[inline]
    pub fn push(&mut self, p: (f32, f32)) {
        if p.0 == self.run_x {
            self.tail = Some(p);
            return;
        }
        if let Some(t) = self.tail.take() {
            self.hull.push(t);
        }
        self.run_x = p.0;
        self.hull.push(p);
    }
}

impl Drop for RowEnds<'_> {
    fn drop(&mut self) {
        if let Some(t) = self.tail.take() {
            self.hull.push(t);
        }
    }
}

/// The oriented box of a cluster from its footprint rectangle; `None` when it has no point.
/// The bottom is the ground under the cluster where known and below the lowest point, else
/// the lowest point; the top is the highest point.
pub fn fit_box(acc: &ClusterAcc, r: &Rect) -> Option<BoxModel> {
    if acc.n == 0 {
        return None;
    }
    let top = acc.z_max;
    let bottom = match acc.ground() {
        Some(g) if g <= acc.z_min => g,
        _ => acc.z_min,
    };
    Some(BoxModel {
        x: r.x,
        y: r.y,
        z: (top + bottom) * 0.5,
        length: r.length,
        width: r.width,
        height: top - bottom,
        yaw: r.yaw,
    })
}

/// Eigenvalues (descending) of a symmetric covariance given as xx, xy, xz, yy, yz, zz.
pub fn covariance_eigenvalues(c: &[f64; 6]) -> [f32; 3] {
    let m = nalgebra::Matrix3::new(
        c[0] as f32,
        c[1] as f32,
        c[2] as f32,
        c[1] as f32,
        c[3] as f32,
        c[4] as f32,
        c[2] as f32,
        c[4] as f32,
        c[5] as f32,
    );
    let ev = m.symmetric_eigenvalues();
    let mut v = [ev[0].max(0.0), ev[1].max(0.0), ev[2].max(0.0)];
    // Sort descending without panicking on NaN (NaN sorts last).
    v.sort_unstable_by(|a, b| b.partial_cmp(a).unwrap_or(core::cmp::Ordering::Less));
    v
}

/// Share of the cluster's height (from its lowest to its highest voxel) where its body
/// cells have a return ([`FeatureVector::side_depth`]): below a car's window line, above
/// its wheels and the kerb.
pub const BODY_BAND: (f32, f32) = (0.25, 0.55);

/// Depth (cells) within which a body cell counts as on the rectangle's sides
/// ([`FeatureVector::side_share`]): the outermost two rings, for a face sampled with a
/// cell's jitter.
pub const SIDE_CELLS: f32 = 1.5;

/// The face shape of a cluster ([`FeatureVector::face_depth`], [`FeatureVector::side_depth`],
/// [`FeatureVector::side_share`]), a second pass over its occupied top-view cells: each
/// cell's centre and its mask of occupied height voxels (bit k: voxel k of the grid's
/// column, as [`ClusterAcc::add_cell`] receives them), about the box's footprint rectangle.
/// Cells, not points, so that neither the sensor's beams nor the range weigh in (a cell
/// holds a face's returns whether one ring or four hit it). O(cells), no allocation. All
/// three are 0 without cells (the side features also without body cells).
pub fn face_shape<I>(acc: &ClusterAcc, b: &BoxModel, cells: I, cell_m: f32) -> [f32; 3]
where
    I: Iterator<Item = ((f32, f32), u64)>,
{
    if acc.z_union == 0 || !(b.length.is_finite() && b.width.is_finite() && b.yaw.is_finite()) {
        return [0.0; 3];
    }
    let half = 0.5 * cell_m;
    let (s, c) = (libm::sinf(b.yaw), libm::cosf(b.yaw));
    let (hl, hw) = (0.5 * b.length - half, 0.5 * b.width - half);
    let lo = acc.z_union.trailing_zeros();
    let span = (63 - acc.z_union.leading_zeros() - lo) as f32;
    let band_lo = lo + libm::ceilf(BODY_BAND.0 * span) as u32;
    let band_hi = (lo + libm::floorf(BODY_BAND.1 * span) as u32).clamp(band_lo, 63);
    let band = (u64::MAX >> (63 - band_hi)) & (u64::MAX << band_lo);
    let (mut n, mut depth) = (0u32, 0.0f32);
    let (mut body, mut body_depth, mut on_side) = (0u32, 0.0f32, 0u32);
    for ((x, y), bits) in cells {
        if bits == 0 {
            continue;
        }
        let (dx, dy) = (x - b.x, y - b.y);
        let u = libm::fabsf(dx * c + dy * s);
        let v = libm::fabsf(-dx * s + dy * c);
        let d = (hl - u).min(hw - v).max(0.0);
        depth += d;
        n += 1;
        if bits & band != 0 {
            body += 1;
            body_depth += d;
            on_side += u32::from(d < SIDE_CELLS * cell_m);
        }
    }
    let scale = hw.max(half);
    let share = |sum: f32, k: u32| {
        if k == 0 {
            0.0
        } else {
            (sum / k as f32 / scale).clamp(0.0, 1.0)
        }
    };
    let side_share = if body == 0 {
        0.0
    } else {
        on_side as f32 / body as f32
    };
    [share(depth, n), share(body_depth, body), side_share]
}

/// The features of [`FeatureVector::NAMES`] selected by this mask: the face values, which
/// need the second pass over the cells ([`face_shape`]).
pub const FACE_VALUES_MASK: u32 = 0b111 << 18;

/// The feature vector of a cluster and its box, but for the face values (0 here: the
/// caller adds [`face_shape`] where a network reads them); `cell_m` and `z_cell_m` are the
/// grid's cell and height-voxel sizes (for the voxel density and the footprint fill).
pub fn features(acc: &ClusterAcc, b: &BoxModel, cell_m: f32, z_cell_m: f32) -> FeatureVector {
    let area = b.length * b.width;
    let box_cells = (area / (cell_m * cell_m)).max(1.0);
    let box_levels = libm::ceilf(b.height / z_cell_m).max(1.0);
    let density = (acc.voxels as f32 / (box_cells * box_levels)).clamp(0.0, 1.0);
    let cov = acc.covariance();
    let eigenvalues = cov.map(|c| covariance_eigenvalues(&c)).unwrap_or([0.0; 3]);
    let [l1, l2, l3] = eigenvalues;
    let (linearity, planarity) = if l1 > 0.0 && l1.is_finite() {
        (
            ((l1 - l2) / l1).clamp(0.0, 1.0),
            ((l2 - l3) / l1).clamp(0.0, 1.0),
        )
    } else {
        (0.0, 0.0)
    };
    let verticality = match cov {
        Some(c) if c[0] + c[3] + c[5] > 0.0 => {
            ((c[5] / (c[0] + c[3] + c[5])) as f32).clamp(0.0, 1.0)
        }
        _ => 0.0,
    };
    // Height profile: the centroid's height above the bottom and the spread of the heights,
    // both as shares of the box height (0 for a flat box).
    let bottom = b.z - 0.5 * b.height;
    let (z_centroid, z_spread) = match (acc.mean(), cov) {
        (Some(m), Some(c)) if b.height > 0.0 && b.height.is_finite() => (
            ((m[2] - bottom) / b.height).clamp(0.0, 1.0),
            (libm::sqrtf(c[5].max(0.0) as f32) / b.height).clamp(0.0, 1.0),
        ),
        _ => (0.0, 0.0),
    };
    FeatureVector {
        area,
        volume: area * b.height,
        density,
        reflectance_variance: acc.reflectance_variance().unwrap_or(0.0) as f32,
        eigenvalues,
        points: acc.n,
        range: libm::sqrtf(b.x * b.x + b.y * b.y),
        length: b.length,
        width: b.width,
        height: b.height,
        fill: (acc.cells as f32 / box_cells).clamp(0.0, 1.0),
        linearity,
        planarity,
        verticality,
        z_centroid,
        z_spread,
        face_depth: 0.0,
        side_depth: 0.0,
        side_share: 0.0,
    }
}

/// Edge of the local grid of [`from_points`], in cells (objects up to 64 cells across).
pub const OBJECT_GRID: usize = 64;

/// What [`from_points`] skipped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ObjectDrops {
    /// Points with a NaN or infinite component.
    pub non_finite: u32,
    /// Points outside the 64 × 64-cell local grid or its 64 height voxels.
    pub outside: u32,
}

/// Box model and features of one cut-out object (all its points belong to it), with cells
/// and voxels aligned to the vehicle-frame origin exactly as in the detection grid.
/// `ground_z` is the ground height under the object when known. The local grid spans
/// [`OBJECT_GRID`] cells (6.4 m at 0.1 m) and 64 height voxels from the object's lowest
/// corner; points beyond are counted in [`ObjectDrops`]. Returns `None` when no point is usable or a size is not positive.
pub fn from_points(
    points: &[Point],
    cell_m: f32,
    z_cell_m: f32,
    ground_z: Option<f32>,
) -> Option<(BoxModel, FeatureVector, ObjectDrops)> {
    if !(cell_m > 0.0 && z_cell_m > 0.0) {
        return None;
    }
    let mut drops = ObjectDrops::default();
    // The local grid starts at the lowest cell / voxel of the object's finite points.
    let mut lo = [f32::INFINITY; 3];
    for p in points.iter().filter(|p| p.is_finite()) {
        lo = [lo[0].min(p.x), lo[1].min(p.y), lo[2].min(p.z)];
    }
    if !lo[0].is_finite() {
        return None;
    }
    let ix0 = libm::floorf(lo[0] / cell_m);
    let iy0 = libm::floorf(lo[1] / cell_m);
    let iz0 = libm::floorf(lo[2] / z_cell_m);
    let mut bits = [0u64; OBJECT_GRID * OBJECT_GRID];

    let mut acc = ClusterAcc::EMPTY;
    for p in points {
        if !p.is_finite() {
            drops.non_finite += 1;
            continue;
        }
        let fx = libm::floorf(p.x / cell_m) - ix0;
        let fy = libm::floorf(p.y / cell_m) - iy0;
        let fz = libm::floorf(p.z / z_cell_m) - iz0;
        let g = OBJECT_GRID as f32;
        if !(fx >= 0.0 && fy >= 0.0 && fz >= 0.0 && fx < g && fy < g && fz < 64.0) {
            drops.outside += 1;
            continue;
        }
        bits[fx as usize * OBJECT_GRID + fy as usize] |= 1u64 << (fz as u32);
        acc.add_point(p.x, p.y, p.z, p.reflectance);
    }
    // Row-major over (x, y): the hull receives the cells in ascending order, as in the grid.
    let mut hull = Hull::new();
    for (i, b) in bits.iter().enumerate() {
        if *b == 0 {
            continue;
        }
        let cx = (ix0 + (i / OBJECT_GRID) as f32 + 0.5) * cell_m;
        let cy = (iy0 + (i % OBJECT_GRID) as f32 + 0.5) * cell_m;
        acc.add_cell(*b, ground_z);
        hull.push((cx, cy));
    }
    let rect = hull.min_area_rect(cell_m * 0.5)?;
    let b = fit_box(&acc, &rect)?;
    let cells = bits
        .iter()
        .enumerate()
        .filter(|(_, b)| **b != 0)
        .map(|(i, b)| {
            let cx = (ix0 + (i / OBJECT_GRID) as f32 + 0.5) * cell_m;
            let cy = (iy0 + (i % OBJECT_GRID) as f32 + 0.5) * cell_m;
            ((cx, cy), *b)
        });
    let mut f = features(&acc, &b, cell_m, z_cell_m);
    [f.face_depth, f.side_depth, f.side_share] = face_shape(&acc, &b, cells, cell_m);
    Some((b, f, drops))
}

/// Search-based L-shape fit (the closeness criterion of Zhang et al., "Efficient L-shape
/// fitting for vehicle detection using laser scanners", 2017) over the cluster's occupied
/// cell centres `cells`: for headings θ in [0°, 90°) every `step_deg`, then every quarter
/// step within a step of the best, the rectangle of
/// heading θ holding every cell is taken (its sides from the hull's extreme projections),
/// and each cell scores 1 / max(d, 0.05 m), d its distance to the nearest of the two sides
/// nearest it along each axis; the heading of highest score wins. A partial view (one side,
/// or an L of two) lies along the rectangle's sides at the right heading, which the hull's
/// minimum-area rectangle, pulled by one stray cell, can miss. Returns the rectangle at the
/// best heading (padded by `half` like [`Hull::min_area_rect`]); `None` without cells.
pub fn lshape_rect<I>(hull: &Hull, cells: I, half: f32, step_deg: f32) -> Option<Rect>
where
    I: Iterator<Item = (f32, f32)> + Clone,
{
    if hull.points == 0 || step_deg.is_nan() || step_deg <= 0.0 {
        return None;
    }
    let v = hull.vertices();
    let n = v.len();
    let score_at = |a: f32| -> f32 {
        let (c, s) = (libm::cosf(a), libm::sinf(a));
        let (u0, u1, w0, w1) = extent(v[..n].iter().copied(), c, s);
        let mut score = 0.0f32;
        for (x, y) in cells.clone() {
            let u = x * c + y * s;
            let w = -x * s + y * c;
            let du = (u - u0).min(u1 - u);
            let dw = (w - w0).min(w1 - w);
            score += 1.0 / du.min(dw).max(0.05);
        }
        score
    };
    let a = best_heading(step_deg, 4, score_at)?;
    let (c, s) = (libm::cosf(a), libm::sinf(a));
    let (u0, u1, w0, w1) = extent(v[..n].iter().copied(), c, s);
    let pad = half * (libm::fabsf(c) + libm::fabsf(s));
    let (du, dw) = (u1 - u0 + 2.0 * pad, w1 - w0 + 2.0 * pad);
    let centre = ((u0 + u1) * 0.5, (w0 + w1) * 0.5);
    Some(rect_in_frame(c, s, a, centre, (du, dw)))
}

/// Search-based rectangle fit over raw points (the closeness criterion of Zhang et al.,
/// "Efficient L-shape fitting for vehicle detection using laser scanners", 2017, §3.2–3.3).
///
/// For headings θ in [0°, 90°) every `step_deg`, then every sixth of a step within a step of
/// the best, the points are projected on the heading and its normal; each point's distance
/// to the nearer of the two sides along each axis is `d1`, `d2`, and it scores
/// `1 / max(min(d1, d2), d0)` with `d0` = 0.01 m (the paper's). The heading of highest
/// score wins: the returns of a partial view (one side, or an L of two) lie on the sides of
/// the rectangle at the object's true heading, while a cell outline or one stray return
/// pulls a minimum-area rectangle off it. Returns that heading (rad, in about
/// `[−step/6, π/2)`); [`rect_at`] gives the rectangle. `None` with fewer than three points or
/// a step that is not in (0°, 90°]. O(points · (90 / step + 12)), no allocation.
pub fn lshape_points(points: &[[f32; 2]], step_deg: f32) -> Option<f32> {
    if points.len() < 3 || step_deg.is_nan() || step_deg <= 0.0 || step_deg > 90.0 {
        return None;
    }
    const D0: f32 = 0.01;
    let score_at = |a: f32| -> f32 {
        let (c, s) = (libm::cosf(a), libm::sinf(a));
        let (u0, u1, w0, w1) = extent_lanes(points, c, s);
        let term = |[x, y]: [f32; 2]| -> f32 {
            let u = x * c + y * s;
            let w = -x * s + y * c;
            let d1 = (u - u0).min(u1 - u);
            let d2 = (w - w0).min(w1 - w);
            1.0 / d1.min(d2).max(D0)
        };
        // Four points' terms side by side (independent, so they can share vector
        // registers), summed in point order: the same f32 sum, bit for bit.
        let mut score = 0.0f32;
        let mut quads = points.chunks_exact(LANES);
        for q in &mut quads {
            let t: [f32; LANES] = core::array::from_fn(|l| term(q[l]));
            for v in t {
                score += v;
            }
        }
        for &p in quads.remainder() {
            score += term(p);
        }
        score
    };
    best_heading(step_deg, 6, score_at)
}

/// Lanes of [`lshape_points`]' per-heading loops.
const LANES: usize = 4;

/// [`extent`] of `points`, with the minima and maxima kept per lane of four points and then
/// combined. Minimum and maximum do not depend on the order of their operands except for
/// the sign of a zero (and a NaN, which both ignore), so each bound equals `extent`'s up to
/// that sign; [`lshape_points`] only subtracts the bounds from projections no smaller
/// (larger) than them and clamps the difference to at least 0.01 m, where ±0 agree. Not for
/// a rectangle's centre, whose zero sign would show.
fn extent_lanes(points: &[[f32; 2]], c: f32, s: f32) -> (f32, f32, f32, f32) {
    let mut lo = [[f32::INFINITY; LANES]; 2];
    let mut hi = [[f32::NEG_INFINITY; LANES]; 2];
    let mut quads = points.chunks_exact(LANES);
    for q in &mut quads {
        for l in 0..LANES {
            let [x, y] = q[l];
            let u = x * c + y * s;
            let w = -x * s + y * c;
            lo[0][l] = lo[0][l].min(u);
            hi[0][l] = hi[0][l].max(u);
            lo[1][l] = lo[1][l].min(w);
            hi[1][l] = hi[1][l].max(w);
        }
    }
    let (mut u0, mut u1, mut w0, mut w1) =
        extent(quads.remainder().iter().map(|&[x, y]| (x, y)), c, s);
    for l in 0..LANES {
        u0 = u0.min(lo[0][l]);
        u1 = u1.max(hi[0][l]);
        w0 = w0.min(lo[1][l]);
        w1 = w1.max(hi[1][l]);
    }
    (u0, u1, w0, w1)
}

/// The rectangle of heading `angle` (rad) holding `points`, each side pushed out by `pad`
/// (m; half a cell when the points are cell centres); `None` without points.
pub fn rect_at<I>(points: I, angle: f32, pad: f32) -> Option<Rect>
where
    I: Iterator<Item = (f32, f32)>,
{
    let (c, s) = (libm::cosf(angle), libm::sinf(angle));
    let (u0, u1, w0, w1) = extent(points, c, s);
    if !(u0.is_finite() && u1.is_finite() && w0.is_finite() && w1.is_finite()) {
        return None;
    }
    let centre = ((u0 + u1) * 0.5, (w0 + w1) * 0.5);
    let size = (u1 - u0 + 2.0 * pad, w1 - w0 + 2.0 * pad);
    Some(rect_in_frame(c, s, angle, centre, size))
}

/// The rectangle whose centre is `(u, w)` and extents `(du, dw)` in the frame turned by
/// `angle` (cosine `c`, sine `s`): the longer side is the length, the yaw wrapped to ±π/2.
fn rect_in_frame(c: f32, s: f32, angle: f32, (uc, wc): (f32, f32), (du, dw): (f32, f32)) -> Rect {
    let (length, width, yaw) = if du >= dw {
        (du, dw, angle)
    } else {
        (dw, du, angle + FRAC_PI_2)
    };
    Rect {
        x: uc * c - wc * s,
        y: uc * s + wc * c,
        length,
        width,
        yaw: wrap_half_pi(yaw),
    }
}

/// Extreme projections of `v` on the direction (c, s) and its normal.
fn extent(v: impl IntoIterator<Item = (f32, f32)>, c: f32, s: f32) -> (f32, f32, f32, f32) {
    let (mut u0, mut u1, mut w0, mut w1) = (
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::INFINITY,
        f32::NEG_INFINITY,
    );
    for (x, y) in v {
        let u = x * c + y * s;
        let w = -x * s + y * c;
        u0 = u0.min(u);
        u1 = u1.max(u);
        w0 = w0.min(w);
        w1 = w1.max(w);
    }
    (u0, u1, w0, w1)
}

/// The heading in `[0°, 90°)` of highest `score`, searched coarse to fine: every `step_deg`,
/// then every `step / fine` within a step of the best (the closeness search of both L-shape
/// fits). Non-finite scores never win; `None` when none is finite.
fn best_heading(step_deg: f32, fine: i32, score: impl Fn(f32) -> f32) -> Option<f32> {
    let step = step_deg.to_radians();
    let steps = libm::ceilf(90.0 / step_deg) as usize;
    let consider = |best: &mut Option<(f32, f32)>, a: f32| {
        let sc = score(a);
        if sc.is_finite() && best.is_none_or(|b| sc > b.0) {
            *best = Some((sc, a));
        }
    };
    let mut best: Option<(f32, f32)> = None; // (score, angle)
    for k in 0..steps {
        consider(&mut best, k as f32 * step);
    }
    let coarse = best?.1;
    for k in (-fine..=fine).filter(|&k| k != 0) {
        consider(&mut best, coarse + k as f32 * step / fine as f32);
    }
    best.map(|b| b.1)
}

/// The footprint of an object of expected size `length` × `width` (m, length ≥ width) of
/// which `r` is the visible part, seen from the sensor at the origin.
///
/// A face of a box is seen only from its outer side. Along an axis, the object's extent is
/// measured whole when a face *parallel* to that axis is seen, that is when the sensor lies
/// outside the footprint's span across it, at more than 10° from the face's plane (seen
/// from behind-left, the left side shows the whole length, the rear the whole width). When
/// the sensor lies within that span (or sees the face at a grazing angle) (a car
/// straight ahead shows its rear and roof only, never its sides), the extent along the axis
/// comes from the roof alone and is short: it grows to the expected size (never shrinks),
/// away from the sensor, the visible face being the near one. When the visible footprint is
/// no longer than `width` + 0.3 m it may be the object's end: its length is then taken along
/// the axis nearer the line of sight (the hidden extent lies along the ray). A footprint
/// shorter than 2/3 of the expected width is returned as it is (too little to say where the
/// rest is).
pub fn complete_rect(r: &Rect, length: f32, width: f32) -> Rect {
    if r.length < width * 0.67 {
        return *r;
    }
    let (c, s) = (libm::cosf(r.yaw), libm::sinf(r.yaw));
    // Axis a along r.length, b along r.width.
    let a = (c, s);
    let b = (-s, c);
    let (rx, ry) = (r.x, r.y);
    let range = libm::sqrtf(rx * rx + ry * ry);
    let end_on = r.length <= width + 0.3 && range > 0.0 && {
        // Line of sight closer to b (the visible face is across the ray): the end is seen.
        let (lx, ly) = (rx / range, ry / range);
        libm::fabsf(lx * b.0 + ly * b.1) > libm::fabsf(lx * a.0 + ly * a.1)
    };
    // Expected size along a and along b.
    let (ea, eb) = if end_on {
        (width, length)
    } else {
        (length, width)
    };
    // The sensor's coordinates along a and b, relative to the centre.
    let sa = -(rx * a.0 + ry * a.1);
    let sb = -(rx * b.0 + ry * b.1);
    let (ha, hb) = (r.length * 0.5, r.width * 0.5);
    let (mut cx, mut cy) = (rx, ry);
    // Grow along `axis` (sensor at `sensor` on it, visible half-extent `half`) when the
    // faces parallel to it are hidden (`hidden`).
    let mut grow = |axis: (f32, f32), sensor: f32, half: f32, exp: f32, hidden: bool| -> f32 {
        let vis = 2.0 * half;
        if !hidden || vis >= exp {
            return vis;
        }
        let shift = (exp - vis) * 0.5;
        if sensor < -half {
            cx += axis.0 * shift;
            cy += axis.1 * shift;
        } else if sensor > half {
            cx -= axis.0 * shift;
            cy -= axis.1 * shift;
        }
        exp
    };
    // A face seen at less than 10° from its plane returns too few points to measure it.
    const GRAZING: f32 = 0.176; // tan 10°
    let la = grow(
        a,
        sa,
        ha,
        ea,
        libm::fabsf(sb) - hb <= GRAZING * libm::fabsf(sa),
    );
    let lb = grow(
        b,
        sb,
        hb,
        eb,
        libm::fabsf(sa) - ha <= GRAZING * libm::fabsf(sb),
    );
    let (length, width, yaw) = if la >= lb {
        (la, lb, r.yaw)
    } else {
        (lb, la, r.yaw + FRAC_PI_2)
    };
    Rect {
        x: cx,
        y: cy,
        length,
        width,
        yaw: wrap_half_pi(yaw),
    }
}

/// Ground clearance (m) a completed car or cyclist is granted: a ray may pass under the body
/// and reach the ground below it, no higher than this (cars 0.15–0.25 m; generous).
pub const UNDERBODY_CLEARANCE_M: f32 = 0.3;

/// Lowest sensor mount (m above the ground) a completion allows for: the lower the sensor, the
/// farther a ray runs under a body before it meets the ground (issue 12: 1.5–2.5 m).
pub const LOWEST_MOUNT_M: f32 = 1.5;

/// How far (m) a ray that meets the ground at horizontal range `range` may have run under a
/// body of [`UNDERBODY_CLEARANCE_M`] before it: `clearance · range / mount` for a sensor at
/// least [`LOWEST_MOUNT_M`] up (0.2 m per metre of range: 2 m at 10 m).
pub fn underbody_reach_m(range: f32) -> f32 {
    UNDERBODY_CLEARANCE_M * range / LOWEST_MOUNT_M
}

/// Whether the visible footprint `seen` can be part of an object of expected size `length` ×
/// `width`: it is no longer than `length` and no wider than `width` by more than a real
/// member of the class can be (25 % longer, 45 % wider: 5.5 × 2.6 m for a 4.4 × 1.8 m car, the
/// split pass's bounds of one road user). A footprint beyond that is two objects merged, or
/// not one of the class, and completing it invents a centre.
pub fn part_fits_class(seen: &Rect, length: f32, width: f32) -> bool {
    seen.length <= 1.25 * length && seen.width <= 1.45 * width
}

/// Whether the return at `(x, y)` (a ground return: the ray met the ground there) shows that
/// the part `done` adds to the visible footprint `seen` is empty: it lies inside `done`,
/// outside `seen`, and farther inside `done` (measured back along its ray towards the sensor
/// at the origin, to `done`'s edge) than a ray can run under a body
/// ([`underbody_reach_m`]). A body there would have stopped that ray before the ground.
pub fn ground_refutes(seen: &Rect, done: &Rect, x: f32, y: f32) -> bool {
    let range = libm::sqrtf(x * x + y * y);
    if range.is_nan() || range <= 0.0 || rect_contains(seen, x, y) {
        return false;
    }
    let (c, s) = (libm::cosf(done.yaw), libm::sinf(done.yaw));
    let (dx, dy) = (x - done.x, y - done.y);
    let u = dx * c + dy * s;
    let w = -dx * s + dy * c;
    let (hl, hw) = (done.length * 0.5, done.width * 0.5);
    if libm::fabsf(u) > hl || libm::fabsf(w) > hw {
        return false;
    }
    // The ray's direction (away from the sensor) in `done`'s frame; walking back along it
    // from (u, w), the distance to the edge of `done`.
    let (ru, rw) = ((x * c + y * s) / range, (-x * s + y * c) / range);
    let back = |p: f32, d: f32, h: f32| -> f32 {
        if d > 1e-6 {
            (p + h) / d
        } else if d < -1e-6 {
            (p - h) / d
        } else {
            f32::INFINITY
        }
    };
    let depth = back(u, ru, hl).min(back(w, rw, hw));
    depth > underbody_reach_m(range)
}

/// Whether `(x, y)` lies inside the rectangle `r` (edges included).
fn rect_contains(r: &Rect, x: f32, y: f32) -> bool {
    let (c, s) = (libm::cosf(r.yaw), libm::sinf(r.yaw));
    let (dx, dy) = (x - r.x, y - r.y);
    libm::fabsf(dx * c + dy * s) <= r.length * 0.5 && libm::fabsf(-dx * s + dy * c) <= r.width * 0.5
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use std::vec::Vec;

    /// A solid box of points on a 5 cm lattice, rotated by `yaw`.
    fn solid_box(cx: f32, cy: f32, l: f32, w: f32, h: f32, yaw: f32) -> Vec<Point> {
        let mut v = Vec::new();
        let (c, s) = (libm::cosf(yaw), libm::sinf(yaw));
        let step = 0.05;
        let (nl, nw, nh) = ((l / step) as i32, (w / step) as i32, (h / step) as i32);
        for i in 0..=nl {
            for j in 0..=nw {
                for k in 0..=nh {
                    let u = -l / 2.0 + i as f32 * step;
                    let vv = -w / 2.0 + j as f32 * step;
                    let refl = if (i + j + k) % 2 == 0 { 0.2 } else { 0.4 };
                    v.push(Point::new(
                        cx + u * c - vv * s,
                        cy + u * s + vv * c,
                        k as f32 * step,
                        refl,
                    ));
                }
            }
        }
        v
    }

    #[test]
    fn clearance_is_the_distance_to_the_hull_signed() {
        let fed = |pts: &[(f32, f32)]| {
            let mut h = Hull::new();
            let mut v = pts.to_vec();
            v.sort_by(|a, b| a.partial_cmp(b).unwrap());
            for p in v {
                h.push(p);
            }
            h
        };
        assert_eq!(Hull::new().clearance((0.0, 0.0), 0.05), None);
        // One point, a segment, a square (2 × 2 m about the origin).
        let one = fed(&[(1.0, 1.0)]);
        assert!((one.clearance((4.0, 5.0), 0.0).unwrap() - 5.0).abs() < 1e-5);
        let seg = fed(&[(0.0, 0.0), (2.0, 0.0)]);
        assert!((seg.clearance((1.0, 0.5), 0.05).unwrap() - 0.45).abs() < 1e-5);
        assert!((seg.clearance((3.0, 0.0), 0.0).unwrap() - 1.0).abs() < 1e-5);
        let sq = fed(&[
            (-1.0, -1.0),
            (-1.0, 1.0),
            (1.0, -1.0),
            (1.0, 1.0),
            (0.0, 0.3),
        ]);
        assert!((sq.clearance((1.5, 0.0), 0.05).unwrap() - 0.45).abs() < 1e-5);
        assert!((sq.clearance((2.0, 2.0), 0.0).unwrap() - 2f32.sqrt()).abs() < 1e-5);
        // Inside: minus the distance to the nearest edge, less the cells' half-width.
        assert!((sq.clearance((0.5, 0.0), 0.05).unwrap() + 0.55).abs() < 1e-5);
        assert!((sq.clearance((0.0, 0.0), 0.0).unwrap() + 1.0).abs() < 1e-5);
    }

    #[test]
    fn row_ends_give_the_hull_of_every_cell() {
        // Random cell sets of grid-like clusters (cell centres as the grid computes them,
        // far from the origin as in an all-around grid), row-major: the hull fed every cell
        // and the hull fed the row ends only are the same, chain for chain.
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut rnd = |m: u64| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed % m
        };
        for case in 0..300 {
            let (rows, cols) = (1 + rnd(40) as u32, 1 + rnd(40) as u32);
            let density = 5 + rnd(95);
            let (r0, c0) = (rnd(400) as f32, rnd(400) as f32);
            let mut cells = Vec::new();
            for r in 0..rows {
                for c in 0..cols {
                    if rnd(100) < density {
                        let x = -22.0 + (r0 + r as f32 + 0.5) * 0.1;
                        let y = -22.0 + (c0 + c as f32 + 0.5) * 0.1;
                        cells.push((x, y));
                    }
                }
            }
            let mut all = Hull::new();
            for &p in &cells {
                all.push(p);
            }
            let mut ends = Hull::new();
            {
                let mut feed = RowEnds::new(&mut ends);
                for &p in &cells {
                    feed.push(p);
                }
            }
            assert_eq!(all.lower, ends.lower, "case {case}");
            assert_eq!(all.upper, ends.upper, "case {case}");
            assert_eq!(
                all.min_area_rect(0.05),
                ends.min_area_rect(0.05),
                "case {case}"
            );
            // At most two pushes per row.
            assert!(ends.points <= 2 * rows, "case {case}");
        }
    }

    #[test]
    fn box_of_an_axis_aligned_car() {
        let pts = solid_box(10.0, 2.0, 4.0, 1.8, 1.5, 0.0);
        let (b, f, d) = from_points(&pts, 0.1, 0.1, Some(0.0)).unwrap();
        assert_eq!(d, ObjectDrops::default());
        assert!((b.x - 10.0).abs() < 0.1 && (b.y - 2.0).abs() < 0.1, "{b:?}");
        assert!(
            (b.length - 4.0).abs() < 0.25 && (b.width - 1.8).abs() < 0.25,
            "{b:?}"
        );
        assert!((b.height - 1.5).abs() < 0.01);
        assert!(b.yaw.abs() < 0.06, "yaw {}", b.yaw);
        assert!((f.area - b.length * b.width).abs() < 1e-4);
        assert!((f.volume - f.area * b.height).abs() < 1e-3);
        assert!(
            f.density > 0.8 && f.density <= 1.0,
            "solid box density {}",
            f.density
        );
        // Reflectance alternates 0.2 / 0.4: variance ≈ 0.01.
        assert!((f.reflectance_variance - 0.01).abs() < 1e-3);
        assert!(f.eigenvalues[0] >= f.eigenvalues[1] && f.eigenvalues[1] >= f.eigenvalues[2]);
        // Uniform on [-2, 2]: variance 4/3.
        assert!((f.eigenvalues[0] - 4.0 / 3.0).abs() < 0.1);
        assert!((f.range - libm::sqrtf(104.0)).abs() < 0.1);
        assert_eq!(f.points as usize, pts.len());
        // The shape features: the box's sides, a full footprint, a box-like spread.
        assert_eq!((f.length, f.width, f.height), (b.length, b.width, b.height));
        assert!(f.fill > 0.9 && f.fill <= 1.0, "fill {}", f.fill);
        // Variances 4/3, 0.27, 0.19 (uniform): linearity 0.80, planarity 0.06, vertical 0.11.
        assert!((f.linearity - 0.80).abs() < 0.05, "{f:?}");
        assert!((f.planarity - 0.06).abs() < 0.05, "{f:?}");
        assert!((f.verticality - 0.11).abs() < 0.03, "{f:?}");
        // Points spread evenly over the height from the ground: centroid at half the
        // height, spread 1/√12 of it.
        assert!((f.z_centroid - 0.5).abs() < 0.03, "{f:?}");
        assert!((f.z_spread - 0.289).abs() < 0.02, "{f:?}");
        assert_eq!(FeatureVector::from_array(&f.to_array()), f);
        // The same box's upper third alone (a crown, a roof) standing on the ground at 0:
        // the centroid is high, the spread small.
        let top: Vec<Point> = pts.iter().filter(|p| p.z >= 1.0).copied().collect();
        let (_, t, _) = from_points(&top, 0.1, 0.1, Some(0.0)).unwrap();
        assert!((t.height - 1.5).abs() < 0.01, "{t:?}");
        assert!(t.z_centroid > 0.75 && t.z_spread < 0.15, "{t:?}");
    }

    #[test]
    fn shape_features_do_not_follow_the_point_density() {
        // A pole (0.2 m square, 3 m) is linear and vertical; thinning its points to every
        // other height level (a sensor with half the beams) leaves the shape features
        // nearly unchanged while the point count halves.
        let pole = solid_box(8.0, 0.0, 0.2, 0.2, 3.0, 0.0);
        let thin: Vec<Point> = pole
            .iter()
            .filter(|p| ((p.z / 0.05).round() as i32) % 2 == 0)
            .copied()
            .collect();
        let (_, f, _) = from_points(&pole, 0.1, 0.1, Some(0.0)).unwrap();
        let (_, g, _) = from_points(&thin, 0.1, 0.1, Some(0.0)).unwrap();
        assert!(f.linearity > 0.95 && f.verticality > 0.95, "{f:?}");
        assert!(g.points * 10 < f.points * 6, "{} vs {}", g.points, f.points);
        for (a, b) in [
            (f.length, g.length),
            (f.width, g.width),
            (f.height, g.height),
            (f.fill, g.fill),
            (f.linearity, g.linearity),
            (f.planarity, g.planarity),
            (f.verticality, g.verticality),
        ] {
            assert!((a - b).abs() < 0.02, "{f:?} vs {g:?}");
        }
    }

    #[test]
    fn yaw_is_fitted_for_rotated_boxes() {
        for deg in [-80.0f32, -45.0, -20.0, 12.0, 33.0, 60.0, 89.0] {
            let yaw = deg.to_radians();
            let pts = solid_box(8.0, -3.0, 4.2, 1.7, 1.4, yaw);
            let (b, _, _) = from_points(&pts, 0.1, 0.1, None).unwrap();
            let err = wrap_half_pi(b.yaw - yaw).abs();
            assert!(
                err < 4f32.to_radians(),
                "yaw {deg}: got {}",
                b.yaw.to_degrees()
            );
            assert!(
                (b.length - 4.2).abs() < 0.4 && (b.width - 1.7).abs() < 0.4,
                "{deg}: {b:?}"
            );
        }
    }

    #[test]
    fn bad_points_are_counted_not_fatal() {
        let mut pts = solid_box(5.0, 0.0, 0.5, 0.5, 1.7, 0.0);
        pts.push(Point::new(f32::NAN, 0.0, 0.0, 0.0));
        pts.push(Point::new(500.0, 0.0, 0.0, 0.0));
        let (_, f, d) = from_points(&pts, 0.1, 0.1, None).unwrap();
        assert_eq!(
            d,
            ObjectDrops {
                non_finite: 1,
                outside: 1
            }
        );
        assert_eq!(f.points as usize, pts.len() - 2);
        assert!(from_points(&[], 0.1, 0.1, None).is_none());
        assert!(from_points(&pts, 0.0, 0.1, None).is_none());
        let one = [Point::new(1.0, 1.0, 1.0, 0.5)];
        let (b, f, _) = from_points(&one, 0.1, 0.1, None).unwrap();
        assert_eq!(f.eigenvalues, [0.0; 3]);
        assert!(b.length > 0.0 && f.reflectance_variance == 0.0);
    }

    #[test]
    fn eigenvalues_of_a_known_matrix() {
        // diag(3, 2, 1) rotated about z stays {3, 2, 1}.
        let c = [2.5, 0.5, 0.0, 2.5, 0.0, 1.0];
        let e = covariance_eigenvalues(&c);
        assert!(
            (e[0] - 3.0).abs() < 1e-5 && (e[1] - 2.0).abs() < 1e-5 && (e[2] - 1.0).abs() < 1e-5
        );
    }

    fn rect(x: f32, y: f32, length: f32, width: f32, yaw: f32) -> Rect {
        Rect {
            x,
            y,
            length,
            width,
            yaw,
        }
    }

    #[test]
    fn lshape_follows_the_arms_not_a_stray_cell() {
        // An L of two arms (3 m and 1.5 m, cells every 0.1 m) at 30°, and one stray cell
        // off the corner; cells fed in row-major order as the grid gives them.
        let yaw = 30f32.to_radians();
        let (c, s) = (yaw.cos(), yaw.sin());
        let mut pts: Vec<(f32, f32)> = Vec::new();
        for i in 0..30 {
            let u = i as f32 * 0.1;
            pts.push((10.0 + u * c, 2.0 + u * s));
        }
        for j in 1..15 {
            let w = j as f32 * 0.1;
            pts.push((10.0 - w * s, 2.0 + w * c));
        }
        pts.push((10.0 - 0.5 * s + 2.4 * c, 2.0 + 0.5 * c + 2.4 * s + 0.6));
        let mut cells: Vec<(f32, f32)> = pts
            .iter()
            .map(|(x, y)| {
                (
                    (x / 0.1).floor() * 0.1 + 0.05,
                    (y / 0.1).floor() * 0.1 + 0.05,
                )
            })
            .collect();
        cells.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        cells.dedup();
        let mut hull = Hull::new();
        for p in &cells {
            hull.push(*p);
        }
        let r = lshape_rect(&hull, cells.iter().copied(), 0.05, 2.0).unwrap();
        let err = (r.yaw - yaw).abs();
        assert!(err < 4f32.to_radians(), "{r:?}");
        assert!(lshape_rect(&Hull::new(), cells.iter().copied(), 0.05, 2.0).is_none());
    }

    #[test]
    fn a_car_seen_from_behind_grows_away_from_the_sensor() {
        // Rear face only, 17 m ahead: 1.8 m across, 0.3 m deep; the car is 4.4 m long.
        let seen = rect(15.95, 0.0, 1.8, 0.3, FRAC_PI_2);
        let r = complete_rect(&seen, 4.4, 1.8);
        assert!((r.x - 17.99).abs() < 0.05 && r.y.abs() < 0.05, "{r:?}");
        assert!((r.length - 4.4).abs() < 1e-4 && (r.width - 1.8).abs() < 1e-4);
        assert!(r.yaw.abs() < 1e-4, "{r:?}");
        // Rear and roof (2.5 m deep): still too short, grows to 4.4 m.
        let r = complete_rect(&rect(10.0, 0.5, 2.5, 1.8, 0.0), 4.4, 1.8);
        assert!(
            (r.x - 10.95).abs() < 0.05 && (r.length - 4.4).abs() < 1e-4,
            "{r:?}"
        );
    }

    #[test]
    fn a_car_seen_broadside_grows_across_and_an_l_view_stays() {
        // Side only, 8 m to the left, 4.2 m long and 0.3 m deep: the width grows away.
        let r = complete_rect(&rect(0.5, 8.0, 4.2, 0.3, 0.0), 4.4, 1.8);
        assert!(
            (r.y - 8.75).abs() < 0.05 && (r.x - 0.5).abs() < 1e-4,
            "{r:?}"
        );
        assert!(
            (r.length - 4.2).abs() < 1e-4 && (r.width - 1.8).abs() < 1e-4,
            "{r:?}"
        );
        // Seen from behind-left: both faces whole, nothing changes (a short car stays short).
        let l = rect(10.0, 5.0, 3.2, 1.6, 0.0);
        assert_eq!(complete_rect(&l, 4.4, 1.8), l);
        // Too small to be a face of the object: unchanged.
        let tiny = rect(10.0, 0.0, 0.8, 0.3, 0.0);
        assert_eq!(complete_rect(&tiny, 4.4, 1.8), tiny);
    }

    /// The returns a sensor at the origin sees of a `l` × `w` box centred at (cx, cy) with
    /// heading `yaw`: points every 5 cm on the faces whose outer side faces the origin.
    fn visible_faces(cx: f32, cy: f32, l: f32, w: f32, yaw: f32) -> Vec<[f32; 2]> {
        let (c, s) = (libm::cosf(yaw), libm::sinf(yaw));
        let at = |u: f32, v: f32| [cx + u * c - v * s, cy + u * s + v * c];
        let mut out = Vec::new();
        // Faces: (normal in the box frame, half-extent along the face, offset).
        for (nu, nv) in [(1.0f32, 0.0f32), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)] {
            let (off, along) = if nu != 0.0 {
                (l / 2.0, w)
            } else {
                (w / 2.0, l)
            };
            let mid = at(nu * off, nv * off);
            let normal = [nu * c - nv * s, nu * s + nv * c];
            // Seen when the sensor lies on the outer side of the face.
            if -(mid[0] * normal[0] + mid[1] * normal[1]) <= 0.0 {
                continue;
            }
            let k = (along / 0.05) as i32;
            for i in 0..=k {
                let t = -along / 2.0 + i as f32 * 0.05;
                out.push(if nu != 0.0 {
                    at(nu * off, t)
                } else {
                    at(t, nv * off)
                });
            }
        }
        out
    }

    fn angle_diff_mod_half_pi(a: f32, b: f32) -> f32 {
        let d = (a - b).rem_euclid(FRAC_PI_2);
        d.min(FRAC_PI_2 - d)
    }

    #[test]
    fn point_search_finds_the_heading_of_an_l_and_of_one_side() {
        // Seen from a corner (both faces) and from the side (one face), several headings.
        for &(cx, cy, yaw) in &[
            (12.0f32, 5.0f32, 0.5f32),
            (17.0, -3.0, 1.2),
            (8.0, 6.0, -0.3),
        ] {
            let pts = visible_faces(cx, cy, 4.4, 1.8, yaw);
            let h = lshape_points(&pts, 3.0).unwrap();
            assert!(
                angle_diff_mod_half_pi(h, yaw) < 0.6f32.to_radians(),
                "{cx},{cy}: {h}"
            );
            let r = rect_at(pts.iter().map(|p| (p[0], p[1])), h, 0.0).unwrap();
            assert!(r.length > 4.3 || r.width > 1.7, "{r:?}");
        }
        // One side only: a car straight to the left, seen along its length.
        let side = visible_faces(0.0, 8.0, 4.4, 1.8, 0.0);
        let h = lshape_points(&side, 3.0).unwrap();
        assert!(angle_diff_mod_half_pi(h, 0.0) < 0.6f32.to_radians(), "{h}");
    }

    #[test]
    fn point_search_is_not_pulled_by_a_stray_return() {
        let yaw = 0.35f32;
        let mut pts = visible_faces(10.0, 4.0, 4.4, 1.8, yaw);
        // One return 0.6 m off the rear face, far from the rest: a minimum-area rectangle
        // would tilt to hold it; the closeness criterion does not.
        let n = pts.len();
        let p = pts[n / 3];
        pts.push([p[0] - 0.6, p[1] + 0.5]);
        let h = lshape_points(&pts, 3.0).unwrap();
        assert!(angle_diff_mod_half_pi(h, yaw) < 1.0f32.to_radians(), "{h}");
    }

    /// `lshape_points` as it was before its loops ran in lanes: one point at a time.
    fn lshape_points_one_by_one(points: &[[f32; 2]], step_deg: f32) -> Option<f32> {
        if points.len() < 3 || step_deg.is_nan() || step_deg <= 0.0 || step_deg > 90.0 {
            return None;
        }
        let score_at = |a: f32| -> f32 {
            let (c, s) = (libm::cosf(a), libm::sinf(a));
            let (u0, u1, w0, w1) = extent(points.iter().map(|&[x, y]| (x, y)), c, s);
            let mut score = 0.0f32;
            for &[x, y] in points {
                let u = x * c + y * s;
                let w = -x * s + y * c;
                let d1 = (u - u0).min(u1 - u);
                let d2 = (w - w0).min(w1 - w);
                score += 1.0 / d1.min(d2).max(0.01);
            }
            score
        };
        best_heading(step_deg, 6, score_at)
    }

    #[test]
    fn point_search_in_lanes_equals_the_point_by_point_search() {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        for case in 0..600 {
            let n = 3 + case % 70;
            let (cx, cy) = (next() * 40.0 - 20.0, next() * 40.0 - 20.0);
            let (len, wid, yaw) = (0.3 + next() * 5.0, 0.2 + next() * 2.0, next() * 3.2 - 1.6);
            let pts: Vec<[f32; 2]> = (0..n)
                .map(|i| {
                    let (u, w) = match (case + i) % 4 {
                        0 => (next() * len, 0.0),
                        1 => (0.0, next() * wid),
                        _ => (next() * len, next() * wid),
                    };
                    let (c, s) = (yaw.cos(), yaw.sin());
                    let p = [cx + u * c - w * s, cy + u * s + w * c];
                    // Some returns exactly on an axis or at the origin (zero projections).
                    match i % 11 {
                        3 => [0.0, p[1]],
                        7 => [-0.0, 0.0],
                        9 if i > 0 => [p[0], p[0]],
                        _ => p,
                    }
                })
                .collect();
            for step in [3.0f32, 7.5, 90.0] {
                let a = lshape_points(&pts, step).map(f32::to_bits);
                let b = lshape_points_one_by_one(&pts, step).map(f32::to_bits);
                assert_eq!(a, b, "case {case}, {n} points, step {step}");
            }
        }
    }

    #[test]
    fn point_search_refuses_too_few_points_and_bad_steps() {
        assert_eq!(lshape_points(&[[1.0, 1.0], [2.0, 1.0]], 3.0), None);
        let pts = visible_faces(10.0, 4.0, 4.4, 1.8, 0.2);
        assert_eq!(lshape_points(&pts, 0.0), None);
        assert_eq!(lshape_points(&pts, f32::NAN), None);
        assert_eq!(lshape_points(&pts, 91.0), None);
        assert_eq!(rect_at(core::iter::empty(), 0.0, 0.05), None);
    }

    #[test]
    fn points_of_a_side_view_complete_to_the_car_centre() {
        // A car at 17 m straight ahead, seen from behind: only its rear face (1.8 m) returns.
        // The centre of the visible part lies 2.2 m short of the car's; completed, < 0.3 m.
        let (cx, cy) = (17.0f32, 0.4f32);
        let rear = visible_faces(cx, cy, 4.4, 1.8, 0.0);
        let h = lshape_points(&rear, 3.0).unwrap();
        let r = rect_at(rear.iter().map(|p| (p[0], p[1])), h, 0.05).unwrap();
        assert!(libm::hypotf(r.x - cx, r.y - cy) > 2.0, "{r:?}");
        let done = complete_rect(&r, 4.4, 1.8);
        assert!(libm::hypotf(done.x - cx, done.y - cy) < 0.3, "{done:?}");
    }

    /// A box standing on the ground: centre, length, width, heading (rad), bottom and top
    /// heights (m).
    type Solid = (f32, f32, f32, f32, f32, f32, f32);

    /// Whether the segment from the sensor `(0, 0, mount)` to the ground point `(x, y, 0)`
    /// passes through `b` (slab test in the box's frame).
    fn blocks(b: &Solid, mount: f32, x: f32, y: f32) -> bool {
        let &(cx, cy, l, w, yaw, z0, z1) = b;
        let (c, s) = (yaw.cos(), yaw.sin());
        let local = |px: f32, py: f32| {
            (
                (px - cx) * c + (py - cy) * s,
                -(px - cx) * s + (py - cy) * c,
            )
        };
        let (u0, w0) = local(0.0, 0.0);
        let (u1, w1) = local(x, y);
        let (mut lo, mut hi) = (0.0f32, 1.0f32);
        for (a, b, min, max) in [
            (u0, u1, -l / 2.0, l / 2.0),
            (w0, w1, -w / 2.0, w / 2.0),
            (mount, 0.0, z0, z1),
        ] {
            let d = b - a;
            if d.abs() < 1e-9 {
                if a < min || a > max {
                    return false;
                }
                continue;
            }
            let (t0, t1) = ((min - a) / d, (max - a) / d);
            lo = lo.max(t0.min(t1));
            hi = hi.min(t0.max(t1));
        }
        lo <= hi && lo < 0.999
    }

    /// The ground returns of a sensor `mount` m up around bearing `bearing` (±25°, every
    /// 0.2°, every 0.1 m of range from 2 to 30 m) that no solid in `solids` stops.
    fn ground_returns(mount: f32, bearing: f32, solids: &[Solid]) -> Vec<(f32, f32)> {
        let mut out = Vec::new();
        for k in -125..=125 {
            let a = bearing + (k as f32 * 0.2).to_radians();
            for i in 20..=300 {
                let r = i as f32 * 0.1;
                let (x, y) = (r * a.cos(), r * a.sin());
                if !solids.iter().any(|b| blocks(b, mount, x, y)) {
                    out.push((x, y));
                }
            }
        }
        out
    }

    /// The fitted rectangle of the faces the sensor sees, its completion to a car, and the
    /// ground returns refuting the completion.
    fn refuting(seen_pts: &[[f32; 2]], ground: &[(f32, f32)]) -> (Rect, Rect, usize) {
        let h = lshape_points(seen_pts, 3.0).unwrap();
        let seen = rect_at(seen_pts.iter().map(|p| (p[0], p[1])), h, 0.05).unwrap();
        let done = complete_rect(&seen, 4.4, 1.8);
        let n = ground
            .iter()
            .filter(|&&(x, y)| ground_refutes(&seen, &done, x, y))
            .count();
        (seen, done, n)
    }

    #[test]
    fn a_clean_partial_view_is_completed_and_the_ground_does_not_refute_it() {
        let mount = 1.73;
        // I: a car 15 m straight ahead seen from behind (its rear face only); its body hides
        // the ground the completion adds (a ray runs under it by at most 0.2 m · 15 / 1.73).
        let car: Solid = (15.0, 0.3, 4.4, 1.8, 0.0, 0.2, 1.5);
        let rear = visible_faces(car.0, car.1, 4.4, 1.8, 0.0);
        let ground = ground_returns(mount, 0.0, &[car]);
        let (seen, done, n) = refuting(&rear, &ground);
        assert!(part_fits_class(&seen, 4.4, 1.8), "{seen:?}");
        assert!(
            libm::hypotf(done.x - car.0, done.y - car.1) < 0.3,
            "{done:?}"
        );
        assert!(n < 3, "{n} ground returns refute the I view's completion");
        // I, broadside: a car 8 m to the left seen along its side (one face).
        let side_car: Solid = (1.0, 8.0, 4.4, 1.8, 0.0, 0.2, 1.5);
        let side = visible_faces(side_car.0, side_car.1, 4.4, 1.8, 0.0);
        let ground = ground_returns(mount, 1.45, &[side_car]);
        let (_, done, n) = refuting(&side, &ground);
        assert!(
            libm::hypotf(done.x - side_car.0, done.y - side_car.1) < 0.3,
            "{done:?}"
        );
        assert!(
            n < 3,
            "{n} ground returns refute the side view's completion"
        );
        // L: a car ahead-left seen from behind-left, both faces; nothing to add.
        let l_car: Solid = (12.0, 5.0, 4.4, 1.8, 0.5, 0.2, 1.5);
        let l = visible_faces(l_car.0, l_car.1, 4.4, 1.8, 0.5);
        let ground = ground_returns(mount, 0.4, &[l_car]);
        let (_, done, n) = refuting(&l, &ground);
        assert!(
            libm::hypotf(done.x - l_car.0, done.y - l_car.1) < 0.3,
            "{done:?}"
        );
        assert_eq!(n, 0);
    }

    #[test]
    fn a_completion_into_seen_ground_is_refuted() {
        let mount = 2.0;
        // Not a car's partial view: a low object (0.4 m high, 1.5 × 0.8 m: a planter, a bench)
        // 9 m away across the ray, called a car, so grown 4.4 m along the ray as if it were a
        // car's end. Its shadow ends 12.3 m out; beyond, the box covers ground the sensor
        // sees, deeper inside it than any ray runs under a body.
        let bearing = 1.0f32;
        let (cx, cy) = (9.0 * bearing.cos(), 9.0 * bearing.sin());
        let low: Solid = (cx, cy, 1.5, 0.8, bearing + FRAC_PI_2, 0.0, 0.4);
        let near = visible_faces(cx, cy, 1.5, 0.8, bearing + FRAC_PI_2);
        let ground = ground_returns(mount, bearing, &[low]);
        let (seen, done, n) = refuting(&near, &ground);
        assert!(done.length > seen.length + 1.0, "{seen:?} -> {done:?}");
        assert!(n >= 3, "only {n} ground returns refute the completion");
        // The same object in front of a real car (the car's body hides the ground behind):
        // then the completion stands.
        let car: Solid = (
            cx + 2.5 * bearing.cos(),
            cy + 2.5 * bearing.sin(),
            4.4,
            1.8,
            bearing,
            0.2,
            1.5,
        );
        let ground = ground_returns(mount, bearing, &[low, car]);
        let n = ground
            .iter()
            .filter(|&&(x, y)| ground_refutes(&seen, &done, x, y))
            .count();
        assert!(n < 3, "{n}");
        // A return inside the visible part, or shallower than a ray runs under a body, never
        // refutes.
        assert!(!ground_refutes(&seen, &done, seen.x, seen.y));
        let reach = underbody_reach_m(9.0);
        assert!((reach - 1.8).abs() < 1e-4);
    }

    #[test]
    fn a_visible_part_larger_than_one_member_of_the_class_is_not_completed() {
        assert!(part_fits_class(&rect(10.0, 0.0, 4.8, 1.9, 0.0), 4.4, 1.8));
        assert!(part_fits_class(&rect(10.0, 0.0, 1.5, 0.8, 0.0), 4.4, 1.8));
        // Two cars side by side (3.3 m wide), or a wall called a car (6 m long).
        assert!(!part_fits_class(&rect(10.0, 0.0, 3.4, 3.3, 0.0), 4.4, 1.8));
        assert!(!part_fits_class(&rect(10.0, 0.0, 6.0, 0.4, 0.0), 4.4, 1.8));
        // A cyclist's part: 1.8 × 0.6 m expected.
        assert!(!part_fits_class(&rect(10.0, 0.0, 1.5, 1.4, 0.0), 1.8, 0.6));
    }

    #[test]
    fn face_shape_tells_a_planar_outline_from_a_rounded_crown() {
        // A car seen at a corner: two planar faces (4.4 m and 1.8 m), 1.5 m tall, flat top.
        let mut corner = Vec::new();
        for k in 0..30 {
            let z = k as f32 * 0.05;
            for i in 0..=88 {
                corner.push(Point::new(10.0 + i as f32 * 0.05, 2.0, z, 0.3));
            }
            for j in 0..=36 {
                corner.push(Point::new(10.0, 2.0 + j as f32 * 0.05, z, 0.3));
            }
        }
        let (_, car, _) = from_points(&corner, 0.1, 0.1, Some(0.0)).unwrap();
        // A dome-shaped crown (1.8 m across, 1.6 m tall): its near half, and the returns
        // the leaves let in below its surface.
        let mut crown = Vec::new();
        for a in 0..60 {
            let t = core::f32::consts::PI * a as f32 / 59.0;
            for e in 0..20 {
                let el = core::f32::consts::FRAC_PI_2 * e as f32 / 19.0;
                for r in [0.9f32, 0.7, 0.5] {
                    let rr = r * libm::cosf(el);
                    crown.push(Point::new(
                        20.0 - rr * libm::sinf(t),
                        rr * libm::cosf(t),
                        1.6 * r / 0.9 * libm::sinf(el),
                        0.3,
                    ));
                }
            }
        }
        let (_, bush, _) = from_points(&crown, 0.1, 0.1, Some(0.0)).unwrap();
        assert!(car.face_depth < 0.05, "{car:?}");
        assert!(bush.face_depth > 0.15, "{bush:?}");
        assert!(
            car.side_depth < 0.05 && bush.side_depth > 0.15,
            "{car:?} {bush:?}"
        );
        assert!(
            car.side_share > 0.95 && bush.side_share < 0.8,
            "{car:?} {bush:?}"
        );
        for f in [car, bush] {
            let a = f.to_array();
            assert_eq!(FeatureVector::from_array(&a), f);
        }
    }

    #[test]
    fn face_values_are_zero_below_a_small_cars_outline_only() {
        let f = FeatureVector {
            length: 1.2,
            width: 0.6,
            face_depth: 0.2,
            side_depth: 0.1,
            side_share: 0.9,
            fill: 0.7,
            ..Default::default()
        };
        let short = f.with_faces_from(FACE_MIN_LENGTH_M);
        assert_eq!(
            [short.face_depth, short.side_depth, short.side_share],
            [0.0; 3]
        );
        assert_eq!(short.fill, 0.7, "the other values stay");
        assert_eq!(f.with_faces_from(0.0), f, "0 keeps them everywhere");
        let long = FeatureVector { length: 1.6, ..f };
        assert_eq!(long.with_faces_from(FACE_MIN_LENGTH_M), long);
    }
}
