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
use crate::perception::grid::{Column, GridGeometry, InsertStats, VoxelGrid, NO_CELL};
use crate::point::Point;

mod envelope;
mod fill;
mod markov;
pub mod memory;
mod pits;
mod plane;

use envelope::lower_envelope;
use fill::fill;
use markov::probability_markov;
use plane::global_plane;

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
    /// Where the ground height is known without a return: the ground the vehicle stands on
    /// (its footprint in the vehicle frame, z = 0 there). No sensor sees under the vehicle,
    /// and a scanner mounted high sees no road within metres of the bumper; without this, an
    /// obstacle standing where no ground return lies within the opening's window is its own
    /// lowest surface and passes as ground (measured: the HIL urban pedestrian lost 1.6 m in
    /// front of the MRS1104). Its empty patches count as ground measurements at `z`. Default
    /// `None` (a data set's frames carry no vehicle: KITTI's are in the sensor frame).
    pub known_ground: Option<KnownGround>,
    /// Global plane: half-height of the band around the plane that counts as road (m).
    /// Default 0.25 m.
    pub plane_band_m: f32,
    /// Refuse lone returns below the road before the method: a patch whose lowest point
    /// lies more than the fill's grade bound over two patch diagonals plus `dh0_m` (0.60 m
    /// at the defaults) below both the frame's plane (fitted to the lowest lattice) and the
    /// lower median of its voting neighbours' lowest points (those at most as far above
    /// the plane) takes that median, capped at the plane plus `dh0_m`, as its lowest point
    /// (`pits` module; counted in [`GroundStats::pit_patches`]). An opening keeps such a
    /// pit, and the ground there and around it would drop under the road returns. Not for
    /// the global plane (its fit has its own band). Default false.
    pub refuse_pits: bool,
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
            known_ground: None,
            refuse_pits: false,
        }
    }
}

/// A rectangle of the grid's frame whose ground height is known ([`GroundConfig::known_ground`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KnownGround {
    /// Extent along x (m): `[min, max]`.
    pub x_m: [f32; 2],
    /// Extent along y (m): `[min, max]`.
    pub y_m: [f32; 2],
    /// Ground height there (m).
    pub z_m: f32,
}

impl KnownGround {
    /// The footprint of a vehicle whose frame has its origin on the ground under the rear
    /// axle: from the origin to the front bumper `front_x_m`, `width_m` wide, at z = 0.
    pub fn vehicle(front_x_m: f32, width_m: f32) -> Self {
        let w = 0.5 * width_m.max(0.0);
        Self {
            x_m: [0.0, front_x_m.max(0.0)],
            y_m: [-w, w],
            z_m: 0.0,
        }
    }

    /// True when the vehicle-frame point `(x, y)` lies inside the rectangle.
    pub fn contains(&self, x: f32, y: f32) -> bool {
        (self.x_m[0]..=self.x_m[1]).contains(&x) && (self.y_m[0]..=self.y_m[1]).contains(&y)
    }

    /// Empty patches whose centre lies inside become ground measurements at `z_m`.
    fn seed(&self, patches: &mut [GroundPatch], lat: Lattice, geom: &GridGeometry, pk: usize) {
        if !(self.z_m.is_finite() && self.x_m.iter().chain(&self.y_m).all(|v| v.is_finite())) {
            return;
        }
        let mid = (pk as f32 - 1.0) * 0.5;
        for (pr, row) in patches.chunks_exact_mut(lat.ny).enumerate() {
            let (x, _) = geom.rc_center((pr * pk) as f32 + mid, 0.0);
            if !(self.x_m[0]..=self.x_m[1]).contains(&x) {
                continue; // a lattice row outside the rectangle
            }
            for (pc, q) in row.iter_mut().enumerate() {
                let (_, y) = geom.rc_center(0.0, (pc * pk) as f32 + mid);
                if (self.y_m[0]..=self.y_m[1]).contains(&y) && q.n == 0 {
                    q.low = self.z_m;
                    q.top = self.z_m;
                    q.n = 1;
                }
            }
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
    /// [`GroundMap::segment_binned`] was called without a [`GroundMap::bin_points`] of the
    /// same grid geometry before it.
    NotBinned,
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
            GroundError::NotBinned => f.write_str(
                "ground segmentation of binned points needs bin_points on the same grid first",
            ),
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
    /// Patches whose lowest return was refused as a lone return below the road
    /// ([`GroundConfig::refuse_pits`]).
    pub pit_patches: u32,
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
    /// Geometry the patch lattice was last measured for by [`GroundMap::bin_points`].
    binned: Option<GridGeometry>,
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
            binned: None,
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
        self.binned = None;
        self.prepare(&geom, cfg)?;
        let (ny, pk, pny) = (geom.ny(), self.pk, self.pny);
        let patches = &mut self.patches[..self.pnx * pny];
        // Patch measurements from the column statistics.
        for (r, row) in grid.columns().chunks_exact(ny).enumerate() {
            let prow = &mut patches[(r / pk) * pny..(r / pk + 1) * pny];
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
        self.segment_measured(&geom, cfg)
    }

    /// Crop `points` to the region of interest of `geom` and bin them, as
    /// [`VoxelGrid::insert`] does (`point_cell[i]` receives the cell of `points[i]` or
    /// [`NO_CELL`]; points past `point_cell.len()` count as outside), measuring the patch
    /// lattice of `cfg` directly from the points: no column table is filled or scanned. Then
    /// [`GroundMap::segment_binned`] segments. The lattice (a few thousand patches) stays in
    /// cache where a column table of the whole grid would not.
    ///
    /// When the storage cannot hold the grid the points are still binned, and
    /// [`GroundMap::segment_binned`] reports the error.
    pub fn bin_points(
        &mut self,
        geom: &GridGeometry,
        cfg: &GroundConfig,
        points: &[Point],
        point_cell: &mut [u32],
    ) -> InsertStats {
        let n = points.len().min(point_cell.len());
        let mut stats = InsertStats {
            in_grid: 0,
            outside_roi: (points.len() - n) as u32,
        };
        let bin = geom.binner();
        let ny = geom.ny() as u32;
        let prepared = self.prepare(geom, cfg);
        self.binned = prepared.is_ok().then_some(*geom);
        let (pk, pny) = (self.pk.max(1), self.pny);
        // The first patch of each grid row's patch row and the patch column of each grid
        // column, once per frame: a point then finds its patch by two table look-ups.
        let (nx, nyc) = (geom.nx().min(LINE_MAX), geom.ny().min(LINE_MAX));
        let mut row_patch = [0u32; LINE_MAX];
        let mut col_patch = [0u32; LINE_MAX];
        for (r, v) in row_patch[..nx].iter_mut().enumerate() {
            *v = ((r / pk) * pny) as u32;
        }
        for (c, v) in col_patch[..nyc].iter_mut().enumerate() {
            *v = (c / pk) as u32;
        }
        let (row_patch, col_patch) = (&row_patch[..nx], &col_patch[..nyc]);
        let np = if prepared.is_ok() { self.pnx * pny } else { 0 };
        let patches = &mut self.patches[..np];
        let mut in_grid = 0u32;
        let mut bin_one = |p: &Point, slot: &mut u32| {
            let Some((ix, iy)) = bin.cell(p) else {
                *slot = NO_CELL;
                return;
            };
            *slot = ix * ny + iy;
            in_grid += 1;
            let (Some(&pr), Some(&pc)) = (row_patch.get(ix as usize), col_patch.get(iy as usize))
            else {
                return;
            };
            if let Some(q) = patches.get_mut((pr + pc) as usize) {
                q.n += 1;
                // The point is inside the ROI, so p.z is finite: plain compares.
                q.low = fmin(q.low, p.z);
                q.top = fmax(q.top, p.z);
            }
        };
        // Two halves of the frame side by side: consecutive points mostly fall in one patch,
        // so one stream would wait at every point on the last point's store to that patch;
        // the halves lie in different parts of the sweep and their updates overlap. A
        // patch's count, lowest and highest point do not depend on the order of its points
        // (up to the sign of a zero height).
        let half = n / 2;
        let (first, second) = points[..2 * half].split_at(half);
        let (first_cells, second_cells) = point_cell[..2 * half].split_at_mut(half);
        for ((p0, c0), (p1, c1)) in first
            .iter()
            .zip(first_cells.iter_mut())
            .zip(second.iter().zip(second_cells.iter_mut()))
        {
            bin_one(p0, c0);
            bin_one(p1, c1);
        }
        if let (Some(p), Some(c)) = (points[..n].get(2 * half), point_cell[..n].get_mut(2 * half)) {
            bin_one(p, c);
        }
        stats.in_grid += in_grid;
        stats.outside_roi += n as u32 - stats.in_grid;
        stats
    }

    /// Segment the ground from the patch lattice [`GroundMap::bin_points`] measured for
    /// `geom` (with the same `cfg`). Replaces any earlier result.
    ///
    /// # Errors
    /// [`GroundError::NotBinned`] when the last [`GroundMap::bin_points`] was for another
    /// geometry (or there was none), or the storage error it met; the map is then all
    /// unknown.
    pub fn segment_binned(
        &mut self,
        geom: &GridGeometry,
        cfg: &GroundConfig,
    ) -> Result<GroundStats, GroundError> {
        if self.binned != Some(*geom) {
            self.ncells = 0;
            self.any_ground = false;
            // The storage error, if that is why nothing was measured.
            self.prepare(geom, cfg)?;
            self.ncells = 0;
            return Err(GroundError::NotBinned);
        }
        self.binned = None;
        self.segment_measured(geom, cfg)
    }

    /// Reset the map for `geom`: the patch size, the lattice, every patch empty.
    fn prepare(&mut self, geom: &GridGeometry, cfg: &GroundConfig) -> Result<(), GroundError> {
        self.ncells = 0;
        self.any_ground = false;
        self.tol = finite_or(cfg.point_tol_m, 0.2).max(0.0);
        if self.cells.len() < geom.len() {
            return Err(GroundError::CellStorageTooSmall);
        }
        if self.patches.is_empty() {
            return Err(GroundError::PatchStorageTooSmall);
        }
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
        self.patches[..self.pnx * self.pny].fill(GroundPatch::EMPTY);
        Ok(())
    }

    /// The segmentation proper, on the measured lattice.
    fn segment_measured(
        &mut self,
        geom: &GridGeometry,
        cfg: &GroundConfig,
    ) -> Result<GroundStats, GroundError> {
        let geom = *geom;
        let ny = geom.ny();
        self.ncells = geom.len();
        let pk = self.pk;
        let np = self.pnx * self.pny;
        let patches = &mut self.patches[..np];
        let mut stats = GroundStats {
            patch_cells: pk as u32,
            ..GroundStats::default()
        };
        stats.occupied_patches = patches.iter().filter(|p| p.n > 0).count() as u32;
        let lat = Lattice {
            nx: self.pnx,
            ny: self.pny,
        };
        if let Some(k) = &cfg.known_ground {
            k.seed(patches, lat, &geom, pk);
        }
        let patch_m = pk as f32 * geom.cell_m();
        if cfg.refuse_pits && cfg.method != GroundMethod::GlobalPlane {
            let depth = pits::pit_depth(cfg, patch_m);
            let step = finite_or(cfg.dh0_m, 0.15).max(0.0);
            stats.pit_patches = pits::refuse_pits(patches, lat, &geom, pk, depth, step);
        }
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

    /// Patches of the lattice of the last [`GroundMap::bin_points`] or segmentation
    /// (row-major, `⌈nx / k⌉ × ⌈ny / k⌉` for a patch of `k` cells).
    pub fn patch_count(&self) -> usize {
        self.pnx * self.pny
    }

    /// The patch holding the vehicle-frame point `(x, y)` of `geom` (the geometry the lattice
    /// was laid for), `None` outside the grid.
    pub fn patch_at(&self, geom: &GridGeometry, x: f32, y: f32) -> Option<usize> {
        let (r, c) = geom.cell_rc(geom.cell_index(x, y)?);
        let i = (r / self.pk) * self.pny + c / self.pk;
        (i < self.patch_count()).then_some(i)
    }

    /// Vehicle-frame centre of patch `i` of `geom`'s lattice.
    pub fn patch_center(&self, geom: &GridGeometry, i: usize) -> (f32, f32) {
        let ny = self.pny.max(1);
        let mid = (self.pk as f32 - 1.0) * 0.5;
        let (pr, pc) = (i / ny, i % ny);
        geom.rc_center((pr * self.pk) as f32 + mid, (pc * self.pk) as f32 + mid)
    }

    /// Makes the empty patch `i` of the binned lattice a ground measurement at height `z`,
    /// as [`GroundConfig::known_ground`] does with its rectangle: call it between
    /// [`GroundMap::bin_points`] and [`GroundMap::segment_binned`]. False (nothing changed)
    /// for a patch holding returns, out of range, or a non-finite `z`.
    pub fn seed_empty_patch(&mut self, i: usize, z: f32) -> bool {
        let np = self.patch_count();
        match self.patches[..np].get_mut(i) {
            Some(q) if q.n == 0 && z.is_finite() => {
                (q.low, q.top, q.n) = (z, z, 1);
                true
            }
            _ => false,
        }
    }

    /// The ground height of patch `i` when the last segmentation accepted it as a ground
    /// measurement (not a height carried in from elsewhere), else `None`.
    pub fn patch_ground(&self, i: usize) -> Option<f32> {
        if self.ncells == 0 {
            return None;
        }
        let q = self.patches[..self.patch_count()].get(i)?;
        (q.ground && q.g.is_finite()).then_some(q.g)
    }

    /// The cells whose ground height [`GroundMap::ground_height`] gives: those of the last
    /// segmentation, none when no ground was found anywhere. `heights().get(cell)` is
    /// `ground_height(cell)` as one slice look-up (for per-point loops).
    #[inline]
    /// The lowest ground of the last segmentation on `geom` (m): the least-squares plane
    /// through the ground patches' lowest points at the grid's lowest corner (a tilted
    /// mount's ground is a plane in the sensor's frame), never below the lowest ground
    /// measurement. A plane, not the lowest patch: a lone return metres below the road
    /// makes its patch a pit. `None` when it found no ground. One pass over the patches,
    /// computed only when asked.
    pub fn lowest_ground(&self, geom: &GridGeometry) -> Option<f32> {
        if !self.any_ground {
            return None;
        }
        let (pk, pny) = (self.pk, self.pny);
        let mut lowest = f32::INFINITY;
        let mut m = [0.0f64; 9]; // n, Σx, Σy, Σz, Σxx, Σxy, Σyy, Σxz, Σyz
        let half = (pk as f32 - 1.0) * 0.5;
        let patches = self.patches.get(..self.pnx * pny)?;
        for (k, p) in patches.iter().enumerate().filter(|(_, p)| p.ground) {
            lowest = fmin(lowest, p.low);
            let (x, y) = geom.rc_center((k / pny * pk) as f32 + half, (k % pny * pk) as f32 + half);
            let (x, y, z) = (f64::from(x), f64::from(y), f64::from(p.low));
            for (v, d) in m
                .iter_mut()
                .zip([1.0, x, y, z, x * x, x * y, y * y, x * z, y * z])
            {
                *v += d;
            }
        }
        let low = match plane_fit(&m) {
            Some((a, b, c)) => {
                let (x0, y0) = geom.rc_center(-0.5, -0.5);
                let (x1, y1) = geom.rc_center(geom.nx() as f32 - 0.5, geom.ny() as f32 - 0.5);
                let (x0, y0, x1, y1) = (f64::from(x0), f64::from(y0), f64::from(x1), f64::from(y1));
                let corner = [(x0, y0), (x0, y1), (x1, y0), (x1, y1)]
                    .iter()
                    .map(|&(x, y)| a * x + b * y + c)
                    .fold(f64::INFINITY, f64::min);
                fmax(corner as f32, lowest)
            }
            None => lowest,
        };
        low.is_finite().then_some(low)
    }

    /// The estimated ground height of every cell, indexed as the grid's cells; empty when
    /// the last segmentation found no ground.
    pub fn heights(&self) -> &[GroundCell] {
        if !self.any_ground {
            return &[];
        }
        &self.cells[..self.ncells]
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

/// Synthetic scenes shared by the ground tests and the memory's.
#[cfg(test)]
mod tests_support {
    use crate::point::Point;

    /// Flat road (z = 0) from `x0` to 11 m beyond it, ±10 m, a return every 0.2 m.
    pub(super) fn far_road_from(x0: f32) -> Vec<Point> {
        let mut pts = Vec::new();
        for i in 0..55 {
            for j in 0..100 {
                pts.push(Point::new(
                    x0 + 0.2 * i as f32,
                    -9.95 + 0.2 * j as f32,
                    0.0,
                    0.1,
                ));
            }
        }
        pts
    }

    /// A person's torso (0.8–1.7 m), 0.5 m square from `(x0, y0)`, appended to `pts`.
    pub(super) fn torso_at(pts: &mut Vec<Point>, x0: f32, y0: f32) {
        for i in 0..5 {
            for j in 0..5 {
                for k in 0..10 {
                    let (x, y, z) = (
                        x0 + 0.1 * i as f32,
                        y0 + 0.1 * j as f32,
                        0.8 + 0.1 * k as f32,
                    );
                    pts.push(Point::new(x, y, z, 0.5));
                }
            }
        }
    }
}

/// The plane z = a·x + b·y + c through the sums `m` (n, Σx, Σy, Σz, Σxx, Σxy, Σyy, Σxz,
/// Σyz) by least squares, solved about the centroid; `None` when degenerate or fewer than
/// three points.
fn plane_fit(m: &[f64; 9]) -> Option<(f64, f64, f64)> {
    let n = m[0];
    if n < 3.0 {
        return None;
    }
    let (mx, my, mz) = (m[1] / n, m[2] / n, m[3] / n);
    let sxx = m[4] / n - mx * mx;
    let sxy = m[5] / n - mx * my;
    let syy = m[6] / n - my * my;
    let sxz = m[7] / n - mx * mz;
    let syz = m[8] / n - my * mz;
    let det = sxx * syy - sxy * sxy;
    if !(det.is_finite() && det > 1e-9) {
        return None;
    }
    let a = (sxz * syy - syz * sxy) / det;
    let b = (syz * sxx - sxz * sxy) / det;
    let c = mz - a * mx - b * my;
    (a.is_finite() && b.is_finite() && c.is_finite()).then_some((a, b, c))
}

#[cfg(test)]
mod tests {

    #[test]
    fn plane_fit_recovers_a_tilted_plane() {
        let mut m = [0.0f64; 9];
        for i in 0..20 {
            for j in 0..15 {
                let (x, y) = (i as f64 - 3.0, j as f64 * 0.7 - 5.0);
                let z = 0.05 * x - 0.03 * y - 1.7;
                for (v, d) in m
                    .iter_mut()
                    .zip([1.0, x, y, z, x * x, x * y, y * y, x * z, y * z])
                {
                    *v += d;
                }
            }
        }
        let (a, b, c) = plane_fit(&m).unwrap();
        assert!((a - 0.05).abs() < 1e-9 && (b + 0.03).abs() < 1e-9 && (c + 1.7).abs() < 1e-9);
        // Collinear points (and fewer than three) give no plane.
        let mut line = [0.0f64; 9];
        for i in 0..10 {
            let (x, y, z) = (i as f64, 2.0 * i as f64, 0.0);
            for (v, d) in line
                .iter_mut()
                .zip([1.0, x, y, z, x * x, x * y, y * y, x * z, y * z])
            {
                *v += d;
            }
        }
        assert!(plane_fit(&line).is_none());
        assert!(plane_fit(&[0.0; 9]).is_none());
    }

    use super::envelope::{filter_line, Scratch};
    use super::markov::{forward_backward, phi, phi_fast};
    use super::*;
    use crate::config::Roi;
    use crate::perception::grid::{GridGeometry, NO_CELL};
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

    /// The road a scanner mounted high sees: returns only from 9 m on (x 9–20 m, y ±10 m).
    fn far_road() -> Vec<Point> {
        super::tests_support::far_road_from(9.05)
    }

    /// A person's torso (0.8–1.7 m, the part such a scanner sees near the bumper), 0.5 m
    /// square from `(x0, y0)`, appended to `pts`.
    fn torso(pts: &mut Vec<Point>, x0: f32, y0: f32) {
        super::tests_support::torso_at(pts, x0, y0)
    }

    /// Segment `pts` with `cfg`: (points before / from `split` called ground, the ground
    /// height under point `split`).
    fn ground_calls(pts: &[Point], split: usize, cfg: &GroundConfig) -> ([usize; 2], f32) {
        let geom = GridGeometry::new(Roi::default(), 0.1, 0.1).unwrap();
        let mut s = scene();
        let mut grid = VoxelGrid::new(geom, &mut s.cols).unwrap();
        let mut pc = vec![NO_CELL; pts.len()];
        grid.insert(pts, &mut pc);
        let mut map = GroundMap::new(&mut s.cells, &mut s.patches);
        map.segment(&grid, cfg).unwrap();
        let mut ground = [0usize; 2];
        for (i, (p, &c)) in pts.iter().zip(&pc).enumerate() {
            if c != NO_CELL && map.is_ground(c as usize, p.z) {
                ground[usize::from(i >= split)] += 1;
            }
        }
        (ground, map.ground_height(pc[split] as usize).unwrap())
    }

    /// The footprint of a 2 m wide vehicle with its bumper at 3.6 m as `known_ground`.
    fn known() -> GroundConfig {
        GroundConfig {
            known_ground: Some(KnownGround::vehicle(3.6, 2.0)),
            ..GroundConfig::default()
        }
    }

    /// A scanner mounted high sees no road within metres of the bumper: ground returns only
    /// from 9 m on, and a person 1.3 m ahead of a 3.6 m bumper, of whom only the torso
    /// (0.8–1.7 m) is seen. No ground return lies within the opening's 4 m window, so the
    /// person is its own lowest surface: the ground estimate under it stands at 0.8 m and
    /// its lower returns pass as ground. With the ground the vehicle stands on
    /// (`known_ground`) the estimate under the person is the road's and every return of it
    /// is an obstacle; the far road is unchanged.
    #[test]
    fn the_ground_under_the_vehicle_keeps_a_person_near_the_bumper_an_obstacle() {
        let mut pts = far_road();
        let road = pts.len();
        torso(&mut pts, 4.9, -0.2);
        let (without, under_without) = ground_calls(&pts, road, &GroundConfig::default());
        let (with, under_with) = ground_calls(&pts, road, &known());
        assert!(
            under_without > 0.7 && without[1] >= 50,
            "without it: ground {under_without} m under the person, {without:?} called ground"
        );
        assert!(
            under_with.abs() < 0.1,
            "ground under the person {under_with} m"
        );
        assert_eq!(with[1], 0, "person points called ground: {with:?}");
        assert_eq!(with[0], without[0], "the far road: {with:?} vs {without:?}");
    }

    /// The same person at and beside the bumper's corner: from the bumper to 2.4 m ahead of
    /// it, its torso's inner side from the footprint's edge (y 1.05 m of a 2 m wide vehicle)
    /// to 1 m beside it. Every one is an obstacle with the footprint and its own ground
    /// without; from 1.5 m beside the vehicle (y 2.5 m) the footprint no longer reaches
    /// (measured: the whole torso's lower part called ground again, 75 of 250 returns; a
    /// bound on the ground's rise away from the footprint of 0.5 per metre, the approach
    /// angle, took that to 50–75 and was not kept).
    #[test]
    fn the_footprint_reaches_a_person_at_the_bumper_corner_and_a_metre_beside_it() {
        let road = far_road().len();
        for y in [1.05f32, 1.5, 2.0] {
            for x in [3.7f32, 4.9, 6.0] {
                let mut pts = far_road();
                torso(&mut pts, x, y);
                let (with, under) = ground_calls(&pts, road, &known());
                let (without, _) = ground_calls(&pts, road, &GroundConfig::default());
                assert!(
                    without[1] >= 50,
                    "({x}, {y}) without the footprint: {without:?}"
                );
                assert_eq!(
                    with[1], 0,
                    "({x}, {y}): person points called ground: {with:?}"
                );
                assert!(
                    under.abs() < 0.1,
                    "({x}, {y}): ground {under} m under the person"
                );
                assert_eq!(with[0], without[0], "({x}, {y}): the far road");
            }
        }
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

    /// Heights (bits) and stats of `pts` segmented through the column table and through
    /// `bin_points`, which must agree, also in the per-point cells.
    fn both_paths(pts: &[Point], cfg: &GroundConfig, roi: Roi, cell: f32) {
        let geom = GridGeometry::new(roi, cell, 0.1).unwrap();
        let mut s = scene();
        let mut grid = VoxelGrid::new(geom, &mut s.cols).unwrap();
        let mut pc = vec![7u32; pts.len()];
        let ins = grid.insert(pts, &mut pc);
        let mut map = GroundMap::new(&mut s.cells, &mut s.patches);
        let st = map.segment(&grid, cfg);
        let want: Vec<Option<u32>> = (0..geom.len())
            .map(|i| map.ground_height(i).map(f32::to_bits))
            .collect();
        let mut s2 = scene();
        // Dirty storage: the binned path must not depend on old contents.
        s2.patches.fill(GroundPatch {
            low: -9.0,
            n: 5,
            ..GroundPatch::EMPTY
        });
        let mut map2 = GroundMap::new(&mut s2.cells, &mut s2.patches);
        let mut pc2 = vec![9u32; pts.len()];
        let ins2 = map2.bin_points(&geom, cfg, pts, &mut pc2);
        let st2 = map2.segment_binned(&geom, cfg);
        let got: Vec<Option<u32>> = (0..geom.len())
            .map(|i| map2.ground_height(i).map(f32::to_bits))
            .collect();
        assert_eq!(ins, ins2);
        assert_eq!(pc, pc2);
        assert_eq!(st, st2);
        assert_eq!(want, got);
        // A second segmentation needs a new binning.
        assert_eq!(map2.segment_binned(&geom, cfg), Err(GroundError::NotBinned));
        assert_eq!(map2.ground_height(0), None);
    }

    #[test]
    fn binning_the_points_equals_the_column_table() {
        let g = |x: f32, y: f32| -1.7 + 0.03 * x - 0.02 * y;
        let (mut pts, _) = make_points(g, &[CAR, (2.0, 3.0, 5.0, 6.5, 1.8)], 0.1);
        // Points outside the ROI, NaN and on the far edges.
        pts.push(Point::new(f32::NAN, 0.0, 0.0, 0.0));
        pts.push(Point::new(30.0, 0.0, -1.0, 0.0));
        pts.push(Point::new(19.999_998, 9.999_998, -1.0, 0.0));
        pts.push(Point::new(0.0, -10.0, -3.2, 0.0));
        for m in ALL {
            for patch_m in [0.8f32, 0.5, 0.3, 2.0] {
                let cfg = GroundConfig {
                    method: m,
                    patch_m,
                    ..GroundConfig::default()
                };
                both_paths(&pts, &cfg, Roi::default(), 0.1);
            }
        }
        let wide = Roi {
            x_min: -20.0,
            x_max: 20.0,
            y_min: -20.0,
            y_max: 20.0,
            ..Roi::default()
        };
        both_paths(&pts, &GroundConfig::default(), wide, 0.1);
        both_paths(&pts, &GroundConfig::default(), wide, 0.2);
        both_paths(&[], &GroundConfig::default(), wide, 0.1);
        // Binning walks the two halves of the frame side by side: odd and tiny frames leave
        // one point over, and either parity must give the same lattice.
        for k in [1, 2, 3, pts.len() - 1] {
            both_paths(&pts[..k], &GroundConfig::default(), wide, 0.1);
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
            both_paths(&pts, &cfg, Roi::default(), 0.1);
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
