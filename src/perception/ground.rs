//! Road / ground segmentation without an assumed sensor height or a flat world.
//!
//! The map works on a coarse **patch lattice** laid over the voxel grid (a patch is
//! `k × k` grid cells, about 0.5 m): each patch's measurement is the lowest point of its
//! columns. A method decides which patches show the ground, the ground height is then known
//! at those patches and is carried into every other patch (under cars, in shadows, beyond
//! the last ring) by a nearest-ground propagation over the lattice. Each grid cell receives
//! the ground height of its patch; a point is ground when it lies
//! at most [`GroundConfig::point_tol_m`] above the ground height of its cell.
//!
//! Three methods ([`GroundMethod`]), all free of any sensor height:
//! - [`GroundMethod::LowerEnvelope`] (default): a progressive morphological opening of the
//!   patch heights (erosion then dilation with growing square windows, as in Zhang et al.'s
//!   progressive morphological filter). An opening leaves any plane unchanged, so slopes and
//!   ramps of any gradient and any ground height pass; objects narrower than the largest
//!   window stand out above the opened surface by more than a window-dependent height
//!   threshold and are removed. Kerbs (a step smaller than the threshold) stay ground.
//!   Then paper 001's first-order Markov chain over the lattice (forward–backward along rows
//!   and columns) may reject an accepted patch that borders rejected ones (a car's sill).
//! - [`GroundMethod::ProbabilityMarkov`] — paper 001's probability test: a patch is an
//!   obstacle with probability `Φ((Δz − δ)/σ)` where `Δz` is the height of its points over
//!   the lowest point of the patch and its 8 neighbours ("searching the target point within
//!   adjacent areas in the 2D lattice map"), `δ` the barrier height and `σ` the range-dependent
//!   measurement noise; a first-order Markov chain (two states, stay probability `a`) along
//!   the lattice rows and then the columns smooths the labels (forward–backward).
//! - [`GroundMethod::GlobalPlane`] — paper 000's road segmentation read literally: the road is
//!   the dominant lowest level of the voxel map, a single plane fitted (least squares, two
//!   rounds) to the flat, low patches. It copes with a tilted sensor but assumes a flat world.
//!
//! Promises: no allocation (storage comes from the caller, sized by `memory.toml` `[grid]`
//! and `[ground]`), no panic on any input, every height written is finite (NaN-free), and the
//! same input always gives the same output.

use crate::config::budget::{
    GRID_MAX_CELLS, GRID_MAX_CELLS_X, GRID_MAX_CELLS_Y, GROUND_MAX_PATCHES,
};
use crate::perception::grid::{Column, GridGeometry, VoxelGrid};

/// Longest lattice line a filter pass handles (the larger grid side).
const LINE_MAX: usize = if GRID_MAX_CELLS_X > GRID_MAX_CELLS_Y {
    GRID_MAX_CELLS_X
} else {
    GRID_MAX_CELLS_Y
};
/// Largest opening radius in patches (larger requests are clamped).
const MAX_RADIUS: usize = 64;
/// Padded line buffer length of the van Herk / Gil–Werman filter.
const PAD_LINE: usize = LINE_MAX + 2 * MAX_RADIUS + 2;

/// Which ground segmentation runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GroundMethod {
    /// Progressive morphological opening of the lowest-point lattice (the default).
    LowerEnvelope,
    /// Paper 001: probability test over lattice neighbours plus first-order Markov smoothing.
    ProbabilityMarkov,
    /// Paper 000 read literally: one plane through the dominant lowest level.
    GlobalPlane,
}

impl GroundMethod {
    /// Short name for tables and command lines.
    pub fn name(self) -> &'static str {
        match self {
            GroundMethod::LowerEnvelope => "lower-envelope",
            GroundMethod::ProbabilityMarkov => "prob-markov",
            GroundMethod::GlobalPlane => "global-plane",
        }
    }
}

/// Parameters of the ground segmentation. [`Default`] is the recommended method and values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundConfig {
    /// Method to run. Default [`GroundMethod::LowerEnvelope`].
    pub method: GroundMethod,
    /// Cell heights interpolated bilinearly between patch centres (true) or constant over a
    /// patch (false). Default true. (The global plane is evaluated at every cell centre.)
    pub bilinear: bool,
    /// Patch edge (m), rounded to whole grid cells (at least one). Default 0.8 m (measured
    /// best of 0.3–1.2 m on SemanticKITTI and Argoverse 2: smaller patches keep the tops of
    /// low vegetation as ground, larger ones lose terrain relief). The patch is enlarged when
    /// the lattice would exceed `memory.toml` `[ground] max_patches`.
    pub patch_m: f32,
    /// A point is ground when `z ≤ ground height + point_tol_m`. Default 0.2 m.
    pub point_tol_m: f32,
    /// Lower envelope: largest opening window half-width (m). Default 4 m (removes objects
    /// up to about 8 m across: cars, vans, buses seen side-on).
    pub max_window_m: f32,
    /// Lower envelope: height a patch's lowest point may stand above the opened surface and
    /// still be ground, at the smallest window (m). Default 0.15 m: a kerb stays ground, the
    /// sill of a car (0.2–0.4 m) whose patch shows no road does not.
    pub dh0_m: f32,
    /// Lower envelope: growth of that threshold per metre of window half-width (Zhang's
    /// slope term). Default 0: an opening leaves planes unchanged, so slopes need no
    /// allowance, and a growing threshold let car sills through on Argoverse 2 (measured).
    pub dh_slope: f32,
    /// Lower envelope: cap of the height threshold (m). Default 0.15 m.
    pub dh_max_m: f32,
    /// Lower envelope: grade (rise per metre) the test tolerates where the opening window is
    /// clipped by the lattice border: the threshold there grows by `border_grade` times the
    /// clipped part of the window. Default 0.2 (a 20 % grade stays ground up to the border).
    pub border_grade: f32,
    /// Fill: largest grade used to extrapolate the ground from the nearest ground patch
    /// (rise per metre). Default 0.2; 0 gives a nearest-value fill.
    pub fill_max_grade: f32,
    /// Fill: farthest the grade is followed from the nearest ground patch (m); beyond it the
    /// height stays level. Default 3 m.
    pub fill_extrapolate_m: f32,
    /// Lower envelope: smooth the labels with the first-order Markov chain of the probability
    /// test ([`GroundConfig::markov_stay`]): a patch that barely passed next to rejected ones
    /// (the sill of a car) is rejected too. Default true (measured: Argoverse 2 object points
    /// called ground 0.66 → 0.44 % in the default ROI, 0.81 → 0.11 % in the large one, at
    /// unchanged SemanticKITTI F1).
    pub markov_smooth: bool,
    /// Probability test: barrier height `δ` (m). Default 0.25 m.
    pub barrier_m: f32,
    /// Probability test: measurement noise at zero range (m). Default 0.03 m.
    pub sigma0_m: f32,
    /// Probability test: growth of the noise per metre of range. Default 0.002.
    pub sigma_per_m: f32,
    /// Probability test: posterior probability of "obstacle" above which a patch is not
    /// ground. Default 0.5.
    pub prob_threshold: f32,
    /// Probability test and Markov smoothing: chain probability that a neighbour keeps the
    /// label. Default 0.8 (0.7 and 0.9 measured worse on Argoverse 2).
    pub markov_stay: f32,
    /// Global plane: half-height of the band around the plane that counts as road (m).
    /// Default 0.25 m.
    pub plane_band_m: f32,
}

impl Default for GroundConfig {
    fn default() -> Self {
        Self {
            method: GroundMethod::LowerEnvelope,
            bilinear: true,
            patch_m: 0.8,
            point_tol_m: 0.2,
            max_window_m: 4.0,
            dh0_m: 0.15,
            dh_slope: 0.0,
            dh_max_m: 0.15,
            border_grade: 0.0,
            fill_max_grade: 0.2,
            fill_extrapolate_m: 3.0,
            markov_smooth: true,
            barrier_m: 0.25,
            sigma0_m: 0.03,
            sigma_per_m: 0.002,
            prob_threshold: 0.5,
            markov_stay: 0.8,
            plane_band_m: 0.25,
        }
    }
}

/// Ground estimate of one grid cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundCell {
    /// Estimated ground height under the cell (m), finite; meaningful once segmented with
    /// ground found ([`GroundMap::ground_height`] says so).
    pub height: f32,
}

impl GroundCell {
    /// A cell with no estimate.
    pub const UNKNOWN: GroundCell = GroundCell { height: 0.0 };
}

/// Working state of one lattice patch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundPatch {
    /// Lowest point of the patch (m), `+∞` when empty.
    low: f32,
    /// Highest point of the patch (m), `−∞` when empty.
    top: f32,
    /// Ground height estimate (m), `NaN`-free once segmented.
    g: f32,
    /// Scratch: filtered surface / obstacle probability / fill distance.
    s: f32,
    /// Points in the patch.
    n: u32,
    /// Ground grade along x and y (rise per metre) at a ground patch, used to extrapolate.
    grad: [f32; 2],
    /// Index of the ground patch the estimate comes from (fill).
    src: u32,
    /// True when the patch is a ground measurement.
    ground: bool,
}

impl GroundPatch {
    /// An empty patch.
    pub const EMPTY: GroundPatch = GroundPatch {
        low: f32::INFINITY,
        top: f32::NEG_INFINITY,
        g: 0.0,
        s: 0.0,
        n: 0,
        grad: [0.0; 2],
        src: 0,
        ground: false,
    };
}

/// Why segmentation could not run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GroundError {
    /// The cell storage is shorter than the grid's cell count.
    CellStorageTooSmall,
    /// The patch storage is empty.
    PatchStorageTooSmall,
}

impl core::fmt::Display for GroundError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            GroundError::CellStorageTooSmall => {
                f.write_str("ground cell storage is shorter than the grid's cell count")
            }
            GroundError::PatchStorageTooSmall => {
                f.write_str("ground patch storage is empty (memory.toml [ground] max_patches)")
            }
        }
    }
}

impl core::error::Error for GroundError {}

/// Counts from one [`GroundMap::segment`] run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GroundStats {
    /// Patch edge actually used, in grid cells.
    pub patch_cells: u32,
    /// Patches holding points.
    pub occupied_patches: u32,
    /// Patches accepted as ground measurements.
    pub ground_patches: u32,
}

/// Per-cell ground height and class on caller-provided storage.
pub struct GroundMap<'a> {
    cells: &'a mut [GroundCell],
    patches: &'a mut [GroundPatch],
    ncells: usize,
    pk: usize,
    pnx: usize,
    pny: usize,
    tol: f32,
    any_ground: bool,
}

impl<'a> GroundMap<'a> {
    /// Cells of storage the budget asks for (one per grid cell).
    pub const STORAGE_LEN: usize = GRID_MAX_CELLS;
    /// Patches of storage the budget asks for (`memory.toml` `[ground] max_patches`).
    pub const PATCH_STORAGE_LEN: usize = GROUND_MAX_PATCHES;
    /// Bytes of the budgeted storage (region `ground`).
    pub const BYTES: usize = Self::STORAGE_LEN * core::mem::size_of::<GroundCell>()
        + Self::PATCH_STORAGE_LEN * core::mem::size_of::<GroundPatch>();

    /// A map on `cells` (at least the grid's cell count) and `patches` (any non-zero length;
    /// fewer patches mean coarser patches).
    pub fn new(cells: &'a mut [GroundCell], patches: &'a mut [GroundPatch]) -> Self {
        Self {
            cells,
            patches,
            ncells: 0,
            pk: 1,
            pnx: 0,
            pny: 0,
            tol: 0.0,
            any_ground: false,
        }
    }

    /// Segment the ground of `grid` with `cfg`. Replaces any earlier result.
    ///
    /// # Errors
    /// [`GroundError`] when the storage cannot hold the grid; the map is then all unknown.
    pub fn segment(
        &mut self,
        grid: &VoxelGrid,
        cfg: &GroundConfig,
    ) -> Result<GroundStats, GroundError> {
        let geom = *grid.geometry();
        self.ncells = 0;
        self.any_ground = false;
        self.tol = finite_or(cfg.point_tol_m, 0.2).max(0.0);
        if self.cells.len() < geom.len() {
            return Err(GroundError::CellStorageTooSmall);
        }
        if self.patches.is_empty() {
            return Err(GroundError::PatchStorageTooSmall);
        }
        self.ncells = geom.len();
        // Patch size in cells: requested, enlarged until the lattice fits the storage.
        let want = libm::roundf(finite_or(cfg.patch_m, 0.5) / geom.cell_m());
        let mut pk = if (1.0..4096.0).contains(&want) {
            want as usize
        } else {
            1
        };
        let (nx, ny) = (geom.nx(), geom.ny());
        while nx.div_ceil(pk) * ny.div_ceil(pk) > self.patches.len() || nx.div_ceil(pk) > LINE_MAX {
            pk += 1;
        }
        self.pk = pk;
        self.pnx = nx.div_ceil(pk);
        self.pny = ny.div_ceil(pk);
        let np = self.pnx * self.pny;
        let patches = &mut self.patches[..np];
        patches.fill(GroundPatch::EMPTY);
        let mut stats = GroundStats {
            patch_cells: pk as u32,
            ..GroundStats::default()
        };

        // Patch measurements from the column statistics.
        for (r, row) in grid.columns().chunks_exact(ny).enumerate() {
            let prow = &mut patches[(r / pk) * self.pny..(r / pk + 1) * self.pny];
            for (cols, p) in row.chunks(pk).zip(prow.iter_mut()) {
                // Branch-free: an empty column holds (0, +∞, −∞), neutral for all three.
                let (mut n, mut low, mut top) = (p.n, p.low, p.top);
                for col in cols {
                    n += col.count;
                    low = fmin(low, col.z_min);
                    top = fmax(top, col.z_max);
                }
                (p.n, p.low, p.top) = (n, low, top);
            }
        }
        stats.occupied_patches = patches.iter().filter(|p| p.n > 0).count() as u32;

        let lat = Lattice {
            nx: self.pnx,
            ny: self.pny,
        };
        let patch_m = pk as f32 * geom.cell_m();
        match cfg.method {
            GroundMethod::LowerEnvelope => lower_envelope(patches, lat, patch_m, cfg),
            GroundMethod::ProbabilityMarkov => probability_markov(patches, lat, &geom, pk, cfg),
            GroundMethod::GlobalPlane => {}
        }
        let plane = if cfg.method == GroundMethod::GlobalPlane {
            global_plane(patches, lat, &geom, pk, cfg)
        } else {
            None
        };
        stats.ground_patches = patches.iter().filter(|p| p.ground).count() as u32;
        self.any_ground = stats.ground_patches > 0;
        if !self.any_ground {
            return Ok(stats);
        }
        if plane.is_none() {
            fill(patches, lat, patch_m, cfg);
        }

        // Per-cell height: bilinear between patch centres, or runs of `pk` cells sharing
        // their patch's value.
        let pny = self.pny;
        let pnx = self.pnx;
        // Along y: runs of cells between the same two patch centres, as (first patch, cells,
        // weight of the second patch at the run's first cell, weight step per cell).
        let mut seg_y = [(0u16, 0u16, 0.0f32, 0.0f32); LINE_MAX];
        let mut nseg = 0;
        for c in 0..ny {
            let (j0, j1, fv) = lerp_weights(c, pk, pny);
            let step = if j1 > j0 { 1.0 / pk as f32 } else { 0.0 };
            if nseg > 0 && seg_y[nseg - 1].0 == j0 && (seg_y[nseg - 1].3 > 0.0) == (step > 0.0) {
                seg_y[nseg - 1].1 += 1;
            } else if nseg < LINE_MAX {
                seg_y[nseg] = (j0, 1, fv, step);
                nseg += 1;
            }
        }
        let mut tmp = [0.0f32; LINE_MAX];
        let cells = self.cells[..self.ncells].chunks_exact_mut(ny);
        for (r, crow) in cells.enumerate() {
            let prow = &patches[(r / pk) * pny..(r / pk + 1) * pny];
            match plane {
                None if cfg.bilinear => {
                    let (i0, i1, fu) = lerp_weights(r, pk, pnx);
                    let (a, b) = (&patches[i0 as usize * pny..], &patches[i1 as usize * pny..]);
                    for (t, (pa, pb)) in tmp[..pny].iter_mut().zip(a.iter().zip(b)) {
                        *t = pa.g + fu * (pb.g - pa.g);
                    }
                    // Between two patch centres the height is linear: walk it with a step.
                    let mut c = 0;
                    for seg in seg_y[..nseg].iter() {
                        let (j, n) = (seg.0 as usize, seg.1 as usize);
                        let (g0, g1) = (tmp[j], tmp[(j + 1).min(pny - 1)]);
                        let step = (g1 - g0) * seg.3;
                        let mut h = g0 + (g1 - g0) * seg.2;
                        for cell in &mut crow[c..c + n] {
                            cell.height = h;
                            h += step;
                        }
                        c += n;
                    }
                }
                Some(pl) => {
                    let (x, y0) = geom.rc_center(r as f32, 0.0);
                    let step = pl.c * geom.cell_m();
                    let mut z = pl.at(x, y0);
                    for cell in crow.iter_mut() {
                        cell.height = z;
                        z += step;
                    }
                }
                None => {
                    for (run, patch) in crow.chunks_mut(pk).zip(prow) {
                        run.fill(GroundCell { height: patch.g });
                    }
                }
            }
        }
        Ok(stats)
    }

    /// Number of cells of the last segmented grid.
    pub fn len(&self) -> usize {
        self.ncells
    }

    /// True when nothing has been segmented.
    pub fn is_empty(&self) -> bool {
        self.ncells == 0
    }

    /// The cells of the last segmentation (indexed as the grid).
    pub fn cells(&self) -> &[GroundCell] {
        &self.cells[..self.ncells]
    }

    /// Patch edge of the last segmentation, in grid cells.
    pub fn patch_cells(&self) -> usize {
        self.pk
    }

    /// Estimated ground z under `cell` (interpolated where the cell shows no ground);
    /// `None` when the cell is out of range or no ground was found anywhere.
    #[inline]
    pub fn ground_height(&self, cell: usize) -> Option<f32> {
        if !self.any_ground {
            return None;
        }
        self.cells[..self.ncells].get(cell).map(|c| c.height)
    }

    /// True when a point of height `z` in `cell` is ground (at most the point tolerance above
    /// the ground height). False for an out-of-range cell, a non-finite `z`, or when no
    /// ground is known.
    #[inline]
    pub fn is_ground(&self, cell: usize, z: f32) -> bool {
        match self.ground_height(cell) {
            Some(g) => z <= g + self.tol,
            None => false,
        }
    }

    /// True when `col` (the grid column of `cell`) holds a point above the ground tolerance:
    /// the cell belongs in the obstacle occupancy image. With no ground known, every
    /// occupied column counts.
    #[inline]
    pub fn is_obstacle_column(&self, cell: usize, col: &Column) -> bool {
        match self.ground_height(cell) {
            Some(g) => col.z_max > g + self.tol,
            None => col.count > 0,
        }
    }

    /// The point tolerance of the last segmentation (m).
    pub fn point_tol_m(&self) -> f32 {
        self.tol
    }

    /// Height of `z` above the ground of `cell`, `None` as [`GroundMap::ground_height`].
    #[inline]
    pub fn height_above_ground(&self, cell: usize, z: f32) -> Option<f32> {
        self.ground_height(cell).map(|g| z - g)
    }
}

/// Bilinear weights of cell `i` (along one axis) between patch centres: the two patches and
/// the weight of the second; clamped at the lattice ends.
#[inline]
fn lerp_weights(i: usize, pk: usize, np: usize) -> (u16, u16, f32) {
    let u = (i as f32 + 0.5) / pk as f32 - 0.5;
    let last = np.saturating_sub(1);
    if u <= 0.0 {
        return (0, 0, 0.0);
    }
    let i0 = (u as usize).min(last);
    let i1 = (i0 + 1).min(last);
    (i0 as u16, i1 as u16, (u - i0 as f32).clamp(0.0, 1.0))
}

/// Minimum of two non-NaN values (one instruction; `f32::min` also handles NaN).
#[inline(always)]
fn fmin(a: f32, b: f32) -> f32 {
    if b < a {
        b
    } else {
        a
    }
}

/// Maximum of two non-NaN values.
#[inline(always)]
fn fmax(a: f32, b: f32) -> f32 {
    if b > a {
        b
    } else {
        a
    }
}

// The map's storage must fit its `memory.toml` region: the build fails otherwise.
const _: () = assert!(GroundMap::BYTES <= crate::config::budget::GROUND_BUDGET_BYTES);

#[inline]
fn finite_or(v: f32, d: f32) -> f32 {
    if v.is_finite() {
        v
    } else {
        d
    }
}

/// Dimensions of the patch lattice (`index = r · ny + c`).
#[derive(Clone, Copy)]
struct Lattice {
    nx: usize,
    ny: usize,
}

/// Scratch buffers of one filter pass (padded signal, forward and backward block extrema).
struct Scratch {
    line: [f32; LINE_MAX],
    f: [f32; PAD_LINE],
    g: [f32; PAD_LINE],
    h: [f32; PAD_LINE],
}

impl Scratch {
    fn new() -> Self {
        Self {
            line: [0.0; LINE_MAX],
            f: [0.0; PAD_LINE],
            g: [0.0; PAD_LINE],
            h: [0.0; PAD_LINE],
        }
    }
}

/// Min (`is_min`) or max filter over `[i − r, i + r]` of `s.line[..n]` in place, van Herk /
/// Gil–Werman (three comparisons per element whatever `r`). Values outside the line are the
/// identity.
fn filter_line(s: &mut Scratch, n: usize, r: usize, is_min: bool) {
    if r == 0 || n == 0 || n > LINE_MAX {
        return;
    }
    let r = r.min(MAX_RADIUS);
    let id = if is_min {
        f32::INFINITY
    } else {
        f32::NEG_INFINITY
    };
    let op = |a: f32, b: f32| if is_min { a.min(b) } else { a.max(b) };
    let w = 2 * r + 1;
    // Padded signal: r identities, the line, then identities up to a whole number of blocks.
    let len = (n + 2 * r).div_ceil(w) * w;
    if len > PAD_LINE {
        return;
    }
    let (f, g, h) = (&mut s.f[..len], &mut s.g[..len], &mut s.h[..len]);
    f[..r].fill(id);
    f[r..r + n].copy_from_slice(&s.line[..n]);
    f[r + n..].fill(id);
    for b in (0..len).step_by(w) {
        let (fb, gb, hb) = (&f[b..b + w], &mut g[b..b + w], &mut h[b..b + w]);
        gb[0] = fb[0];
        for j in 1..w {
            gb[j] = op(gb[j - 1], fb[j]);
        }
        hb[w - 1] = fb[w - 1];
        for j in (0..w - 1).rev() {
            hb[j] = op(hb[j + 1], fb[j]);
        }
    }
    // Window of output i (padded centre i + r) is [i, i + 2r] in padded coordinates.
    for (i, out) in s.line[..n].iter_mut().enumerate() {
        *out = op(h[i], g[i + 2 * r]);
    }
}

/// Apply a separable square min or max filter of radius `r` to the `s` field.
fn filter_2d(p: &mut [GroundPatch], lat: Lattice, r: usize, is_min: bool, s: &mut Scratch) {
    for row in 0..lat.nx {
        let src = &mut p[row * lat.ny..(row + 1) * lat.ny];
        for (v, q) in s.line.iter_mut().zip(src.iter()) {
            *v = q.s;
        }
        filter_line(s, lat.ny, r, is_min);
        for (v, q) in s.line.iter().zip(src.iter_mut()) {
            q.s = *v;
        }
    }
    for col in 0..lat.ny {
        for (rr, v) in s.line[..lat.nx].iter_mut().enumerate() {
            *v = p[rr * lat.ny + col].s;
        }
        filter_line(s, lat.nx, r, is_min);
        for (rr, v) in s.line[..lat.nx].iter().enumerate() {
            p[rr * lat.ny + col].s = *v;
        }
    }
}

/// Progressive morphological opening of the lowest points; marks ground patches and leaves
/// the opened surface as the estimate for the others.
fn lower_envelope(p: &mut [GroundPatch], lat: Lattice, patch_m: f32, cfg: &GroundConfig) {
    for q in p.iter_mut() {
        q.ground = q.n > 0;
        q.s = q.low;
    }
    let max_r = libm::ceilf(finite_or(cfg.max_window_m, 4.0).max(0.0) / patch_m);
    let max_r = if max_r >= 1.0 {
        (max_r as usize).min(MAX_RADIUS)
    } else {
        1
    };
    let dh0 = finite_or(cfg.dh0_m, 0.15);
    let slope = finite_or(cfg.dh_slope, 0.0);
    let dh_max = finite_or(cfg.dh_max_m, 0.15);
    let border_grade = finite_or(cfg.border_grade, 0.0).max(0.0);
    let mut scratch = Scratch::new();
    // Openings shrink as the window grows (open_R ≤ open_r for R ≥ r), so with a threshold
    // that does not grow either, a patch rejected by a middle window is rejected by the
    // largest too: then the smallest and the largest window suffice. (The smallest still
    // counts at the lattice border, where clipped windows break that order; measured: the
    // largest alone lets 0.2 % more Argoverse 2 object points through.)
    let constant = (slope == 0.0 || dh0 >= dh_max) && border_grade == 0.0;
    let mut r = 1usize;
    loop {
        // Opening: erosion (min, empty = +∞ is neutral) then dilation (max, no data = −∞).
        filter_2d(p, lat, r, true, &mut scratch);
        for q in p.iter_mut() {
            if !q.s.is_finite() {
                q.s = f32::NEG_INFINITY;
            }
        }
        filter_2d(p, lat, r, false, &mut scratch);
        let dh = (dh0 + slope * r as f32 * patch_m).min(dh_max);
        for (pr, row) in p.chunks_exact_mut(lat.ny).enumerate() {
            let dr = pr.min(lat.nx - 1 - pr);
            for (pc, q) in row.iter_mut().enumerate() {
                // Within r of the lattice border the window is clipped and the opening of a
                // slope comes out too low by up to the grade times the missing part of the
                // window: the threshold grows by `border_grade` times that missing part.
                let d = dr.min(pc).min(lat.ny - 1 - pc);
                let clip = r.saturating_sub(d) as f32 * patch_m;
                if q.ground && q.low - q.s > dh + border_grade * clip {
                    q.ground = false;
                }
                // Next window opens the surface found so far (granulometry: same as opening
                // the raw heights); keep the raw value where the opening has no data.
                if !q.s.is_finite() {
                    q.s = q.low;
                }
            }
        }
        if r >= max_r {
            break;
        }
        r = if constant { max_r } else { (r * 2).min(max_r) };
    }
    if cfg.markov_smooth {
        markov_smooth(p, lat, dh0, cfg);
    }
    for q in p.iter_mut() {
        q.g = if q.ground { q.low } else { q.s };
    }
}

/// Smoothing of the lower-envelope labels with paper 001's first-order Markov chain:
/// P(obstacle) = Φ((low − opened − dh)/σ) per occupied patch (at most 0.4 where accepted, at
/// least 0.6 where a window rejected it), 0.5 where empty, then forward–backward along rows
/// and columns; an accepted patch whose posterior exceeds 0.5 is rejected.
fn markov_smooth(p: &mut [GroundPatch], lat: Lattice, dh: f32, cfg: &GroundConfig) {
    let sigma = finite_or(cfg.sigma0_m, 0.03).max(1e-3) * 2.0;
    for q in p.iter_mut() {
        q.s = if q.n == 0 {
            0.5
        } else {
            let e = if q.s.is_finite() { q.low - q.s } else { 0.0 };
            let pr = phi_fast((e - dh) / sigma).clamp(1e-4, 1.0 - 1e-4);
            if q.ground {
                pr.min(0.4)
            } else {
                pr.max(0.6)
            }
        };
    }
    let stay = finite_or(cfg.markov_stay, 0.8).clamp(0.5, 0.999);
    smooth_rows_cols(p, lat, stay);
    // One way only: the opening's rejection is geometric fact (a point stands out of the
    // lower envelope); the chain may only take back a marginal acceptance. (Letting it also
    // accept rejected patches smoothed a 0.8 m wide box face away in the slope test.)
    for q in p.iter_mut() {
        q.ground = q.ground && q.s <= 0.5;
    }
}

/// Forward–backward over every row, then every column, of the `s` field.
fn smooth_rows_cols(p: &mut [GroundPatch], lat: Lattice, stay: f32) {
    let mut buf = [0.0f32; LINE_MAX];
    for row in 0..lat.nx {
        let l = &mut buf[..lat.ny];
        for (c, v) in l.iter_mut().enumerate() {
            *v = p[row * lat.ny + c].s;
        }
        forward_backward(l, stay);
        for (c, v) in l.iter().enumerate() {
            p[row * lat.ny + c].s = *v;
        }
    }
    for col in 0..lat.ny {
        let l = &mut buf[..lat.nx];
        for (r, v) in l.iter_mut().enumerate() {
            *v = p[r * lat.ny + col].s;
        }
        forward_backward(l, stay);
        for (r, v) in l.iter().enumerate() {
            p[r * lat.ny + col].s = *v;
        }
    }
}

/// Standard normal CDF, logistic approximation (|error| < 0.01; one `expf`, against `erfcf`'s
/// several): ample for a Markov chain's emission.
#[inline]
fn phi_fast(x: f32) -> f32 {
    if x < -8.0 {
        return 0.0;
    }
    if x > 8.0 {
        return 1.0;
    }
    1.0 / (1.0 + libm::expf(-1.702 * x))
}

/// Standard normal CDF via the complementary error function.
fn phi(x: f32) -> f32 {
    0.5 * libm::erfcf(-x * core::f32::consts::FRAC_1_SQRT_2)
}

/// Paper 001: probability test of each patch against its neighbourhood, then a first-order
/// Markov chain along rows and columns (forward–backward) to smooth the labels.
fn probability_markov(
    p: &mut [GroundPatch],
    lat: Lattice,
    geom: &GridGeometry,
    pk: usize,
    cfg: &GroundConfig,
) {
    let delta = finite_or(cfg.barrier_m, 0.25);
    let s0 = finite_or(cfg.sigma0_m, 0.03).max(1e-3);
    let sk = finite_or(cfg.sigma_per_m, 0.002).max(0.0);
    // s = P(obstacle) per patch; empty patches are uninformative (0.5).
    for r in 0..lat.nx {
        for c in 0..lat.ny {
            let i = r * lat.ny + c;
            if p[i].n == 0 {
                p[i].s = 0.5;
                continue;
            }
            // Step over the lowest neighbour ("the target point within adjacent areas").
            let mut low = p[i].low;
            for dr in -1i32..=1 {
                for dc in -1i32..=1 {
                    let (rr, cc) = (r as i32 + dr, c as i32 + dc);
                    if rr >= 0 && cc >= 0 && (rr as usize) < lat.nx && (cc as usize) < lat.ny {
                        low = fmin(low, p[rr as usize * lat.ny + cc as usize].low);
                    }
                }
            }
            let (x, y) = geom.rc_center(
                (r * pk) as f32 + 0.5 * (pk as f32 - 1.0),
                (c * pk) as f32 + 0.5 * (pk as f32 - 1.0),
            );
            let range = libm::sqrtf(x * x + y * y);
            let sigma = core::f32::consts::SQRT_2 * (s0 + sk * range);
            // Δz: the larger of the patch's own height spread and its step over the lowest
            // neighbour (their sum would call a plain 12 % grade an obstacle at 0.8 m patches).
            let dz = fmax(p[i].top - p[i].low, p[i].low - low);
            p[i].s = phi((dz - delta) / sigma).clamp(1e-4, 1.0 - 1e-4);
        }
    }
    let stay = finite_or(cfg.markov_stay, 0.8).clamp(0.5, 0.999);
    let mut buf = [0.0f32; LINE_MAX];
    for row in 0..lat.nx {
        let l = &mut buf[..lat.ny];
        for (c, v) in l.iter_mut().enumerate() {
            *v = p[row * lat.ny + c].s;
        }
        forward_backward(l, stay);
        for (c, v) in l.iter().enumerate() {
            p[row * lat.ny + c].s = *v;
        }
    }
    for col in 0..lat.ny {
        let l = &mut buf[..lat.nx];
        for (r, v) in l.iter_mut().enumerate() {
            *v = p[r * lat.ny + col].s;
        }
        forward_backward(l, stay);
        for (r, v) in l.iter().enumerate() {
            p[r * lat.ny + col].s = *v;
        }
    }
    let thr = finite_or(cfg.prob_threshold, 0.5);
    for q in p.iter_mut() {
        q.ground = q.n > 0 && q.s <= thr;
        q.g = q.low;
    }
}

/// Posterior P(obstacle) of a two-state chain with emissions `e[t] = P(obstacle | data_t)`
/// (used as likelihood ratios) and stay probability `a`, written back into `e`.
fn forward_backward(e: &mut [f32], a: f32) {
    let n = e.len();
    if n == 0 || n > LINE_MAX {
        return;
    }
    // alpha[t] = P(obstacle at t | e[..=t]) (normalised two-state forward message).
    let mut alpha = [0.0f32; LINE_MAX];
    let mut prev = 0.5f32;
    for t in 0..n {
        let pred = prev * a + (1.0 - prev) * (1.0 - a);
        let o = pred * e[t];
        let f = (1.0 - pred) * (1.0 - e[t]);
        prev = if o + f > 0.0 { o / (o + f) } else { 0.5 };
        alpha[t] = prev;
    }
    // beta message as P-form: b = P(e[t+1..] | obstacle) / (sum), normalised.
    let mut b = 0.5f32;
    for t in (0..n).rev() {
        let o = alpha[t] * b;
        let f = (1.0 - alpha[t]) * (1.0 - b);
        let post = if o + f > 0.0 { o / (o + f) } else { 0.5 };
        // Message to t − 1: include e[t] and the transition.
        let lo = e[t] * b;
        let lf = (1.0 - e[t]) * (1.0 - b);
        let (mo, mf) = (a * lo + (1.0 - a) * lf, (1.0 - a) * lo + a * lf);
        b = if mo + mf > 0.0 { mo / (mo + mf) } else { 0.5 };
        e[t] = post;
    }
}

/// A plane `z = a + b·x + c·y`.
#[derive(Clone, Copy)]
struct Plane {
    a: f32,
    b: f32,
    c: f32,
}

impl Plane {
    #[inline]
    fn at(&self, x: f32, y: f32) -> f32 {
        self.a + self.b * x + self.c * y
    }
}

/// Least-squares plane through the points selected by `keep`, `None` when degenerate.
fn fit_plane(
    p: &[GroundPatch],
    lat: Lattice,
    geom: &GridGeometry,
    pk: usize,
    keep: impl Fn(&GroundPatch, f32, f32) -> bool,
) -> Option<Plane> {
    // Normal equations in f64 around the centroid for conditioning.
    let (mut n, mut sx, mut sy, mut sz) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let (mut sxx, mut syy, mut sxy, mut sxz, mut syz) = (0.0f64, 0.0, 0.0, 0.0, 0.0);
    for r in 0..lat.nx {
        for c in 0..lat.ny {
            let q = &p[r * lat.ny + c];
            if q.n == 0 {
                continue;
            }
            let (x, y) = patch_xy(geom, pk, r, c);
            if !keep(q, x, y) {
                continue;
            }
            let (x, y, z) = (x as f64, y as f64, q.low as f64);
            n += 1.0;
            sx += x;
            sy += y;
            sz += z;
            sxx += x * x;
            syy += y * y;
            sxy += x * y;
            sxz += x * z;
            syz += y * z;
        }
    }
    if n < 3.0 {
        return (n > 0.0).then(|| Plane {
            a: (sz / n) as f32,
            b: 0.0,
            c: 0.0,
        });
    }
    let (mx, my, mz) = (sx / n, sy / n, sz / n);
    let cxx = sxx / n - mx * mx;
    let cyy = syy / n - my * my;
    let cxy = sxy / n - mx * my;
    let cxz = sxz / n - mx * mz;
    let cyz = syz / n - my * mz;
    let det = cxx * cyy - cxy * cxy;
    if det.is_nan() || det.abs() <= 1e-9 {
        return Some(Plane {
            a: mz as f32,
            b: 0.0,
            c: 0.0,
        });
    }
    let b = (cxz * cyy - cyz * cxy) / det;
    let c = (cyz * cxx - cxz * cxy) / det;
    let a = mz - b * mx - c * my;
    let pl = Plane {
        a: a as f32,
        b: b as f32,
        c: c as f32,
    };
    (pl.a.is_finite() && pl.b.is_finite() && pl.c.is_finite()).then_some(pl)
}

/// Centre of patch `(r, c)` in the vehicle frame.
fn patch_xy(geom: &GridGeometry, pk: usize, r: usize, c: usize) -> (f32, f32) {
    let half = 0.5 * (pk as f32 - 1.0);
    geom.rc_center((r * pk) as f32 + half, (c * pk) as f32 + half)
}

/// Paper 000: the road is the dominant lowest level; one plane through it.
fn global_plane(
    p: &mut [GroundPatch],
    lat: Lattice,
    geom: &GridGeometry,
    pk: usize,
    cfg: &GroundConfig,
) -> Option<Plane> {
    let band = finite_or(cfg.plane_band_m, 0.25).max(0.01);
    let flat = finite_or(cfg.barrier_m, 0.25);
    // Histogram of the lowest points of flat patches over the grid's height band (0.1 m bins).
    const BINS: usize = 128;
    let roi = geom.roi();
    let bin_m = ((roi.z_max - roi.z_min) / BINS as f32).max(1e-3);
    let mut hist = [0u32; BINS];
    for q in p.iter() {
        if q.n > 0 && q.top - q.low <= flat {
            let b = libm::floorf((q.low - roi.z_min) / bin_m);
            if b >= 0.0 && b < BINS as f32 {
                hist[b as usize] += 1;
            }
        }
    }
    // Dominant level = the densest 3-bin window.
    let mut best = (0u32, 0usize);
    for b in 0..BINS {
        let s = hist[b]
            + if b > 0 { hist[b - 1] } else { 0 }
            + if b + 1 < BINS { hist[b + 1] } else { 0 };
        if s > best.0 {
            best = (s, b);
        }
    }
    if best.0 == 0 {
        for q in p.iter_mut() {
            q.ground = false;
        }
        return None;
    }
    let level = roi.z_min + (best.1 as f32 + 0.5) * bin_m;
    let mut plane = fit_plane(p, lat, geom, pk, |q, _, _| {
        q.top - q.low <= flat && (q.low - level).abs() <= band
    })?;
    for _ in 0..2 {
        let pl = plane;
        plane = fit_plane(p, lat, geom, pk, |q, x, y| {
            (q.low - pl.at(x, y)).abs() <= band
        })
        .unwrap_or(pl);
    }
    for r in 0..lat.nx {
        for c in 0..lat.ny {
            let (x, y) = patch_xy(geom, pk, r, c);
            let q = &mut p[r * lat.ny + c];
            q.g = plane.at(x, y);
            q.ground = q.n > 0 && (q.low - q.g).abs() <= band;
        }
    }
    Some(plane)
}

/// Carry the ground height into every patch: ground patches keep their value, the others
/// continue the nearest ground patch (two-pass chamfer propagation) along its grade, for at
/// most `fill_extrapolate_m`: the first-order "ground continues as it was" prediction over
/// the lattice. The grade comes from ground patches two patches either side (a 0.15 m kerb
/// reads as a 5 % grade over that baseline) and is clamped to `fill_max_grade`.
fn fill(p: &mut [GroundPatch], lat: Lattice, patch_m: f32, cfg: &GroundConfig) {
    let (nx, ny) = (lat.nx, lat.ny);
    let max_grade = finite_or(cfg.fill_max_grade, 0.2).max(0.0);
    let reach = finite_or(cfg.fill_extrapolate_m, 3.0).max(0.0);
    // Grade at every ground patch from ground patches two (else one) patches either side.
    for r in 0..nx {
        for c in 0..ny {
            let i = r * ny + c;
            if !p[i].ground {
                continue;
            }
            let at = |rr: usize, cc: usize| -> Option<f32> {
                (rr < nx && cc < ny && p[rr * ny + cc].ground).then(|| p[rr * ny + cc].low)
            };
            let grade = |lo: Option<f32>, hi: Option<f32>, span: f32| match (lo, hi) {
                (Some(a), Some(b)) => Some((b - a) / (span * patch_m)),
                _ => None,
            };
            let here = Some(p[i].low);
            let mut g = [0.0f32; 2];
            for (axis, gk) in g.iter_mut().enumerate() {
                let step = |k: usize, up: bool| -> Option<f32> {
                    let (rr, cc) = if axis == 0 {
                        (
                            if up {
                                r.checked_add(k)?
                            } else {
                                r.checked_sub(k)?
                            },
                            c,
                        )
                    } else {
                        (
                            r,
                            if up {
                                c.checked_add(k)?
                            } else {
                                c.checked_sub(k)?
                            },
                        )
                    };
                    at(rr, cc)
                };
                let v = grade(step(2, false), step(2, true), 4.0)
                    .or_else(|| grade(here, step(2, true), 2.0))
                    .or_else(|| grade(step(2, false), here, 2.0))
                    .or_else(|| grade(step(1, false), step(1, true), 2.0))
                    .unwrap_or(0.0);
                *gk = v.clamp(-max_grade, max_grade);
            }
            p[i].grad = g;
            // The lowest point of a patch on a grade lies at its downhill edge: the ground at
            // the patch centre is higher by half a patch of grade along each axis.
            p[i].g = p[i].low + 0.5 * patch_m * (g[0].abs() + g[1].abs());
        }
    }
    // s = distance (in patches) to the source of g; 0 for measured ground.
    for (i, q) in p.iter_mut().enumerate() {
        q.src = i as u32;
        if q.ground {
            q.s = 0.0;
        } else {
            q.s = f32::INFINITY;
        }
    }
    const D: f32 = core::f32::consts::SQRT_2;
    let relax = |p: &mut [GroundPatch], i: usize, j: usize, w: f32| {
        let d = p[j].s + w;
        if d < p[i].s {
            p[i].s = d;
            p[i].src = p[j].src;
        }
    };
    for r in 0..nx {
        for c in 0..ny {
            let i = r * ny + c;
            if c > 0 {
                relax(p, i, i - 1, 1.0);
            }
            if r > 0 {
                relax(p, i, i - ny, 1.0);
                if c > 0 {
                    relax(p, i, i - ny - 1, D);
                }
                if c + 1 < ny {
                    relax(p, i, i - ny + 1, D);
                }
            }
        }
    }
    for r in (0..nx).rev() {
        for c in (0..ny).rev() {
            let i = r * ny + c;
            if c + 1 < ny {
                relax(p, i, i + 1, 1.0);
            }
            if r + 1 < nx {
                relax(p, i, i + ny, 1.0);
                if c + 1 < ny {
                    relax(p, i, i + ny + 1, D);
                }
                if c > 0 {
                    relax(p, i, i + ny - 1, D);
                }
            }
        }
    }
    // Extrapolate from the source along its grade, at most `reach` metres.
    for i in 0..p.len() {
        if p[i].ground {
            continue;
        }
        let j = p[i].src as usize;
        let Some(src) = p.get(j).filter(|q| q.ground).copied() else {
            p[i].g = 0.0;
            continue;
        };
        let dx = ((i / ny) as f32 - (j / ny) as f32) * patch_m;
        let dy = ((i % ny) as f32 - (j % ny) as f32) * patch_m;
        let (dx, dy) = (dx.clamp(-reach, reach), dy.clamp(-reach, reach));
        let g = src.g + src.grad[0] * dx + src.grad[1] * dy;
        p[i].g = if g.is_finite() { g } else { 0.0 };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Roi;
    use crate::perception::grid::NO_CELL;
    use crate::point::Point;

    /// Storage for a synthetic scene, sized by the budget (on the heap: too large for a
    /// test thread's stack).
    struct Scene {
        cols: Vec<Column>,
        cells: Vec<GroundCell>,
        patches: Vec<GroundPatch>,
    }

    fn scene() -> Scene {
        Scene {
            cols: vec![Column::EMPTY; GRID_MAX_CELLS],
            cells: vec![GroundCell::UNKNOWN; GroundMap::STORAGE_LEN],
            patches: vec![GroundPatch::EMPTY; GroundMap::PATCH_STORAGE_LEN],
        }
    }

    /// Ground samples every `step` m following `ground(x, y)`, plus a solid box
    /// `x0..x1 × y0..y1` standing `h` m on the ground (its faces sampled; no ground under it).
    fn make_points(
        ground: impl Fn(f32, f32) -> f32,
        boxes: &[(f32, f32, f32, f32, f32)],
        step: f32,
    ) -> (Vec<Point>, Vec<bool>) {
        let mut pts = Vec::new();
        let mut truth = Vec::new();
        let inside = |x: f32, y: f32| {
            boxes
                .iter()
                .any(|b| x >= b.0 && x < b.1 && y >= b.2 && y < b.3)
        };
        let n = (20.0 / step) as i32;
        for i in 0..n {
            for j in 0..n {
                let (x, y) = (0.05 + i as f32 * step, -9.95 + j as f32 * step);
                if inside(x, y) {
                    continue;
                }
                pts.push(Point::new(x, y, ground(x, y), 0.1));
                truth.push(true);
            }
        }
        for &(x0, x1, y0, y1, h) in boxes {
            let mut x = x0;
            while x < x1 {
                let mut y = y0;
                while y < y1 {
                    // The box stands on the local ground (sheared on a slope).
                    let g = ground(x, y);
                    // Top face and the vertical faces from 0.3 m up.
                    pts.push(Point::new(x, y, g + h, 0.5));
                    truth.push(false);
                    let edge = x - x0 < step || x1 - x <= step || y - y0 < step || y1 - y <= step;
                    if edge {
                        let mut z = 0.3;
                        while z < h {
                            pts.push(Point::new(x, y, g + z, 0.5));
                            truth.push(false);
                            z += step;
                        }
                    }
                    y += step;
                }
                x += step;
            }
        }
        (pts, truth)
    }

    /// Segment `pts` with `cfg` and return (wrong calls, map heights checker result).
    fn run(
        s: &mut Scene,
        pts: &[Point],
        truth: &[bool],
        cfg: &GroundConfig,
        ground: impl Fn(f32, f32) -> f32,
    ) -> (usize, f32) {
        let geom = GridGeometry::new(Roi::default(), 0.1, 0.1).unwrap();
        let mut grid = VoxelGrid::new(geom, &mut s.cols).unwrap();
        let mut pc = vec![NO_CELL; pts.len()];
        grid.insert(pts, &mut pc);
        let mut map = GroundMap::new(&mut s.cells, &mut s.patches);
        let st = map.segment(&grid, cfg).unwrap();
        assert!(st.ground_patches > 0);
        let mut wrong = 0;
        for ((p, &c), &t) in pts.iter().zip(&pc).zip(truth) {
            if c == NO_CELL {
                continue;
            }
            if map.is_ground(c as usize, p.z) != t {
                wrong += 1;
            }
        }
        // Largest height error over all cells (including those under the box).
        let mut worst = 0.0f32;
        for i in 0..geom.len() {
            let h = map.ground_height(i).unwrap();
            assert!(h.is_finite());
            let (x, y) = geom.cell_center(i);
            worst = worst.max((h - ground(x, y)).abs());
        }
        (wrong, worst)
    }

    const CAR: (f32, f32, f32, f32, f32) = (8.0, 12.0, -1.0, 1.0, 1.5);
    const ALL: [GroundMethod; 3] = [
        GroundMethod::LowerEnvelope,
        GroundMethod::ProbabilityMarkov,
        GroundMethod::GlobalPlane,
    ];

    #[test]
    fn flat_ground_at_any_height() {
        let mut s = scene();
        for z0 in [-1.73f32, 0.0, -2.9, 1.0] {
            let g = move |_: f32, _: f32| z0;
            let (pts, truth) = make_points(g, &[CAR], 0.1);
            for m in ALL {
                let cfg = GroundConfig {
                    method: m,
                    ..GroundConfig::default()
                };
                let (wrong, worst) = run(&mut s, &pts, &truth, &cfg, g);
                assert_eq!(wrong, 0, "{m:?} at z0 = {z0}");
                assert!(worst < 0.05, "{m:?} at z0 = {z0}: height error {worst}");
            }
        }
    }

    #[test]
    fn sloped_ground_passes_the_local_methods() {
        let mut s = scene();
        // 12 % grade along x and 5 % across, starting below the sensor.
        let g = |x: f32, y: f32| -1.8 + 0.12 * x + 0.05 * y;
        let (pts, truth) = make_points(g, &[CAR], 0.1);
        for m in ALL {
            let cfg = GroundConfig {
                method: m,
                ..GroundConfig::default()
            };
            let (wrong, worst) = run(&mut s, &pts, &truth, &cfg, g);
            assert_eq!(wrong, 0, "{m:?}");
            // Under the box the height is carried from the nearest ground patch: up to the
            // box's half-length of grade (1 m · 12 %) plus one patch (0.5 m · 13 %).
            assert!(worst < 0.2, "{m:?}: height error {worst}");
        }
    }

    #[test]
    fn curved_ramp_needs_a_local_method() {
        let mut s = scene();
        // Flat for 8 m, then a ramp bending up at 15 %: no single plane fits.
        let g = |x: f32, _: f32| {
            if x < 8.0 {
                -0.2
            } else {
                -0.2 + 0.15 * (x - 8.0)
            }
        };
        let (pts, truth) = make_points(g, &[(3.0, 5.0, 2.0, 4.0, 1.2)], 0.1);
        let le = GroundConfig::default();
        let (wrong, worst) = run(&mut s, &pts, &truth, &le, g);
        assert_eq!(wrong, 0);
        // At the bend the grade changes inside a patch: allow one patch of grade (0.12 m).
        assert!(worst < 0.13, "height error {worst}");
        let gp = GroundConfig {
            method: GroundMethod::GlobalPlane,
            ..GroundConfig::default()
        };
        let (wrong_plane, _) = run(&mut s, &pts, &truth, &gp, g);
        assert!(
            wrong_plane > 1000,
            "a single plane should fail on the bend: {wrong_plane}"
        );
    }

    #[test]
    fn kerb_stays_ground_and_a_wall_does_not() {
        let mut s = scene();
        // Road at −1.7, a 0.15 m kerb up to the sidewalk for y > 4, a 2 m wall at y ≥ 8.
        let g = |_: f32, y: f32| if y > 4.0 { -1.55 } else { -1.7 };
        let wall = (0.0, 20.0, 8.0, 8.3, 2.0);
        let (pts, truth) = make_points(g, &[wall, CAR], 0.1);
        for m in [GroundMethod::LowerEnvelope, GroundMethod::ProbabilityMarkov] {
            let cfg = GroundConfig {
                method: m,
                ..GroundConfig::default()
            };
            let (wrong, _) = run(&mut s, &pts, &truth, &cfg, g);
            assert_eq!(wrong, 0, "{m:?}");
        }
    }

    #[test]
    fn empty_grid_has_no_ground_and_does_not_panic() {
        let mut s = scene();
        let geom = GridGeometry::new(Roi::default(), 0.1, 0.1).unwrap();
        let grid = VoxelGrid::new(geom, &mut s.cols).unwrap();
        let mut map = GroundMap::new(&mut s.cells, &mut s.patches);
        for m in ALL {
            let cfg = GroundConfig {
                method: m,
                ..GroundConfig::default()
            };
            let st = map.segment(&grid, &cfg).unwrap();
            assert_eq!(st.ground_patches, 0);
            assert_eq!(st.occupied_patches, 0);
            assert_eq!(map.ground_height(0), None);
            assert!(!map.is_ground(0, -100.0));
            assert!(!map.is_obstacle_column(0, &Column::EMPTY));
        }
        assert_eq!(map.ground_height(usize::MAX), None);
        assert!(!map.is_ground(usize::MAX, 0.0));
    }

    #[test]
    fn same_input_gives_the_same_map() {
        let g = |x: f32, y: f32| -1.0 + 0.04 * x - 0.02 * y;
        let (pts, _) = make_points(g, &[CAR], 0.1);
        let geom = GridGeometry::new(Roi::default(), 0.1, 0.1).unwrap();
        let mut first = Vec::new();
        for round in 0..2 {
            let mut s = scene();
            // Dirty storage in the second round: results must not depend on old contents.
            if round == 1 {
                s.cells.fill(GroundCell { height: 123.0 });
                s.patches.fill(GroundPatch {
                    low: -7.0,
                    ..GroundPatch::EMPTY
                });
            }
            let mut grid = VoxelGrid::new(geom, &mut s.cols).unwrap();
            let mut pc = vec![NO_CELL; pts.len()];
            grid.insert(&pts, &mut pc);
            let mut map = GroundMap::new(&mut s.cells, &mut s.patches);
            map.segment(&grid, &GroundConfig::default()).unwrap();
            let heights: Vec<u32> = (0..geom.len())
                .map(|i| map.ground_height(i).unwrap().to_bits())
                .collect();
            if round == 0 {
                first = heights;
            } else {
                assert_eq!(first, heights);
            }
        }
    }

    #[test]
    fn too_small_storage_is_refused() {
        let mut s = scene();
        let geom = GridGeometry::new(Roi::default(), 0.1, 0.1).unwrap();
        let grid = VoxelGrid::new(geom, &mut s.cols).unwrap();
        let mut few = [GroundCell::UNKNOWN; 10];
        let mut map = GroundMap::new(&mut few, &mut s.patches);
        assert_eq!(
            map.segment(&grid, &GroundConfig::default()),
            Err(GroundError::CellStorageTooSmall)
        );
        assert_eq!(map.ground_height(0), None);
        let mut none: [GroundPatch; 0] = [];
        let mut map = GroundMap::new(&mut s.cells, &mut none);
        assert_eq!(
            map.segment(&grid, &GroundConfig::default()),
            Err(GroundError::PatchStorageTooSmall)
        );
    }

    #[test]
    fn small_patch_storage_coarsens_the_patches() {
        let mut s = scene();
        let g = |_: f32, _: f32| -1.0;
        let (pts, _) = make_points(g, &[CAR], 0.1);
        let geom = GridGeometry::new(Roi::default(), 0.1, 0.1).unwrap();
        let mut grid = VoxelGrid::new(geom, &mut s.cols).unwrap();
        let mut pc = vec![NO_CELL; pts.len()];
        grid.insert(&pts, &mut pc);
        let mut patches = [GroundPatch::EMPTY; 100];
        let mut map = GroundMap::new(&mut s.cells, &mut patches);
        let st = map.segment(&grid, &GroundConfig::default()).unwrap();
        assert_eq!(st.patch_cells, 20);
        assert!((map.ground_height(0).unwrap() + 1.0).abs() < 1e-6);
    }

    #[test]
    fn bad_config_values_fall_back_and_stay_finite() {
        let mut s = scene();
        let g = |x: f32, _: f32| -1.0 + 0.05 * x;
        let (pts, _) = make_points(g, &[CAR], 0.2);
        let geom = GridGeometry::new(Roi::default(), 0.1, 0.1).unwrap();
        let mut grid = VoxelGrid::new(geom, &mut s.cols).unwrap();
        let mut pc = vec![NO_CELL; pts.len()];
        grid.insert(&pts, &mut pc);
        let mut map = GroundMap::new(&mut s.cells, &mut s.patches);
        for m in ALL {
            let cfg = GroundConfig {
                method: m,
                patch_m: f32::NAN,
                point_tol_m: f32::INFINITY,
                max_window_m: -3.0,
                dh0_m: f32::NAN,
                barrier_m: f32::NEG_INFINITY,
                sigma0_m: 0.0,
                markov_stay: 0.8,
                plane_band_m: f32::NAN,
                ..GroundConfig::default()
            };
            map.segment(&grid, &cfg).unwrap();
            assert!(map.point_tol_m().is_finite());
            for i in 0..geom.len() {
                if let Some(h) = map.ground_height(i) {
                    assert!(h.is_finite(), "{m:?}");
                }
            }
        }
    }

    #[test]
    fn van_herk_filter_matches_the_naive_window() {
        let mut s = Scratch::new();
        let data: [f32; 23] = core::array::from_fn(|i| ((i * 7919) % 13) as f32 - 6.0);
        for r in [1usize, 2, 3, 5, 11, 30] {
            for is_min in [true, false] {
                s.line[..23].copy_from_slice(&data);
                filter_line(&mut s, 23, r, is_min);
                for i in 0..23usize {
                    let w = &data[i.saturating_sub(r)..(i + r + 1).min(23)];
                    let want = if is_min {
                        w.iter().copied().fold(f32::INFINITY, f32::min)
                    } else {
                        w.iter().copied().fold(f32::NEG_INFINITY, f32::max)
                    };
                    assert_eq!(s.line[i], want, "r {r} min {is_min} i {i}");
                }
            }
        }
    }

    #[test]
    fn fast_normal_cdf_is_close() {
        for i in -100..=100 {
            let x = i as f32 * 0.1;
            assert!((phi_fast(x) - phi(x)).abs() < 0.01, "x {x}");
        }
        assert_eq!(phi_fast(f32::NEG_INFINITY), 0.0);
        assert_eq!(phi_fast(f32::INFINITY), 1.0);
    }

    #[test]
    fn markov_chain_smooths_an_isolated_label() {
        let mut e = [0.9f32; 9];
        e[4] = 0.3;
        forward_backward(&mut e, 0.8);
        assert!(
            e[4] > 0.5,
            "isolated traversable reading is overruled: {}",
            e[4]
        );
        let mut flat = [0.5f32; 5];
        forward_backward(&mut flat, 0.8);
        assert!(flat.iter().all(|v| (v - 0.5).abs() < 1e-6));
        let mut strong = [0.1f32; 9];
        strong[4] = 0.9999;
        forward_backward(&mut strong, 0.8);
        assert!(strong[4] > 0.5, "strong evidence survives: {}", strong[4]);
        assert!(strong[0] < 0.2);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]
        #[test]
        fn random_frames_never_give_nan(
            raw in proptest::collection::vec((-5.0f32..25.0, -12.0f32..12.0, -4.0f32..4.0), 0..400),
            method in 0usize..3,
        ) {
            let mut s = scene();
            let pts: Vec<Point> = raw.iter().map(|&(x, y, z)| Point::new(x, y, z, 0.0)).collect();
            let geom = GridGeometry::new(Roi::default(), 0.1, 0.1).unwrap();
            let mut grid = VoxelGrid::new(geom, &mut s.cols).unwrap();
            let mut pc = vec![NO_CELL; pts.len()];
            grid.insert(&pts, &mut pc);
            let mut map = GroundMap::new(&mut s.cells, &mut s.patches);
            let cfg = GroundConfig { method: ALL[method], ..GroundConfig::default() };
            let st = map.segment(&grid, &cfg).unwrap();
            proptest::prop_assert!(st.ground_patches <= st.occupied_patches);
            for i in 0..geom.len() {
                if let Some(h) = map.ground_height(i) {
                    proptest::prop_assert!(h.is_finite());
                }
            }
            // The lowest point of the frame is always ground when anything is.
            if let Some((k, _)) = pts.iter().enumerate().filter(|(k, _)| pc[*k] != NO_CELL)
                .min_by(|a, b| a.1.z.total_cmp(&b.1.z)) {
                if st.ground_patches > 0 && cfg.method != GroundMethod::GlobalPlane {
                    proptest::prop_assert!(map.is_ground(pc[k] as usize, pts[k].z));
                }
            }
        }
    }
}
