//! Region-of-interest crop and the fixed-size top-view voxel grid in the vehicle frame.
//!
//! The grid is aligned to the vehicle-frame origin, not to the cloud: cell `(i, j)` covers
//! `x ∈ [i·cell, (i+1)·cell)`, `y ∈ [j·cell, (j+1)·cell)` for integer `i`, `j`, so the same
//! place falls in the same cell in every frame. Only the cells the region of interest needs
//! are used (`nx × ny ≤` the budget's `GRID_MAX_CELLS_X × GRID_MAX_CELLS_Y`). Cells are stored
//! row-major with depth (x) as the row: `index = ix · ny + iy`.
//!
//! Each cell is a column with per-column statistics ([`Column`]): point count, lowest and
//! highest z. Height voxels (`z_cell` each, from the ROI's `z_min` up, 64 per column) are
//! addressed by [`GridGeometry::z_level`].

use crate::config::budget::{GRID_MAX_CELLS_X, GRID_MAX_CELLS_Y, GRID_Z_LEVELS};
use crate::config::Roi;
use crate::point::Point;

/// Marker in the per-point cell index: the point is outside the region of interest.
pub const NO_CELL: u32 = u32::MAX;

/// Why a grid geometry was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GridError {
    /// The cell size or height-voxel size is not a finite number > 0.
    BadCellSize,
    /// The region of interest is empty or not finite.
    BadRoi,
    /// The region of interest needs more cells along x than `memory.toml [grid]
    /// max_cells_x` holds.
    TooManyCellsX {
        /// Cells the ROI needs along x at the asked cell size.
        needed: usize,
        /// `[grid] max_cells_x`.
        max: usize,
        /// The asked cell size, mm (rounded).
        cell_mm: u32,
    },
    /// The region of interest needs more cells along y than `memory.toml [grid]
    /// max_cells_y` holds.
    TooManyCellsY {
        /// Cells the ROI needs along y at the asked cell size.
        needed: usize,
        /// `[grid] max_cells_y`.
        max: usize,
        /// The asked cell size, mm (rounded).
        cell_mm: u32,
    },
}

impl core::fmt::Display for GridError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let (axis, key, needed, max, cell_mm) = match *self {
            GridError::BadCellSize => {
                return f.write_str("cell size and height voxel must be finite numbers > 0")
            }
            GridError::BadRoi => {
                return f.write_str("region of interest is empty or not finite (min >= max)")
            }
            GridError::TooManyCellsX {
                needed,
                max,
                cell_mm,
            } => ("x (forward)", "max_cells_x", needed, max, cell_mm),
            GridError::TooManyCellsY {
                needed,
                max,
                cell_mm,
            } => ("y (lateral)", "max_cells_y", needed, max, cell_mm),
        };
        write!(
            f,
            "the region of interest needs {needed} cells along {axis} at {cell_mm} mm cells, {} more \
             than memory.toml [grid] {key} = {max}: raise {key} (and [grid] budget_bytes) in \
             memory.toml, or use a larger cell or a smaller region of interest",
            needed.saturating_sub(max)
        )
    }
}

impl core::error::Error for GridError {}

/// Placement of the grid: cell size, first cell index and extent in cells.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridGeometry {
    roi: Roi,
    cell_m: f32,
    z_cell_m: f32,
    inv_cell: f32,
    inv_z_cell: f32,
    /// Bottom of height voxel 0 (m): the ROI's `z_min` unless moved
    /// ([`GridGeometry::with_z_origin`]).
    z0: f32,
    ix0: i32,
    iy0: i32,
    nx: usize,
    ny: usize,
}

impl GridGeometry {
    /// The geometry covering `roi` with square cells of `cell_m` and height voxels of
    /// `z_cell_m` metres.
    ///
    /// # Errors
    /// [`GridError`] when a size is not positive, the ROI is empty, or the ROI needs more cells
    /// than `memory.toml` budgets.
    pub fn new(roi: Roi, cell_m: f32, z_cell_m: f32) -> Result<Self, GridError> {
        if !(cell_m.is_finite() && cell_m > 0.0 && z_cell_m.is_finite() && z_cell_m > 0.0) {
            return Err(GridError::BadCellSize);
        }
        let finite = [
            roi.x_min, roi.x_max, roi.y_min, roi.y_max, roi.z_min, roi.z_max,
        ]
        .iter()
        .all(|v| v.is_finite());
        if !finite || roi.x_max <= roi.x_min || roi.y_max <= roi.y_min || roi.z_max <= roi.z_min {
            return Err(GridError::BadRoi);
        }
        let ix0 = libm::floorf(roi.x_min / cell_m) as i32;
        let iy0 = libm::floorf(roi.y_min / cell_m) as i32;
        let ix1 = libm::ceilf(roi.x_max / cell_m) as i32;
        let iy1 = libm::ceilf(roi.y_max / cell_m) as i32;
        let nx = (ix1 - ix0).max(1) as usize;
        let ny = (iy1 - iy0).max(1) as usize;
        if nx > GRID_MAX_CELLS_X {
            return Err(GridError::TooManyCellsX {
                needed: nx,
                max: GRID_MAX_CELLS_X,
                cell_mm: libm::roundf(cell_m * 1000.0).min(u32::MAX as f32) as u32,
            });
        }
        if ny > GRID_MAX_CELLS_Y {
            return Err(GridError::TooManyCellsY {
                needed: ny,
                max: GRID_MAX_CELLS_Y,
                cell_mm: libm::roundf(cell_m * 1000.0).min(u32::MAX as f32) as u32,
            });
        }
        Ok(Self {
            roi,
            cell_m,
            z_cell_m,
            inv_cell: 1.0 / cell_m,
            inv_z_cell: 1.0 / z_cell_m,
            z0: roi.z_min,
            ix0,
            iy0,
            nx,
            ny,
        })
    }

    /// The geometry itself: code holding a bare geometry reads it as it would a
    /// [`VoxelGrid`]'s ([`VoxelGrid::geometry`]).
    #[inline]
    pub fn geometry(&self) -> &GridGeometry {
        self
    }

    /// The region of interest this grid covers.
    pub fn roi(&self) -> &Roi {
        &self.roi
    }

    /// Cell edge length (m).
    pub fn cell_m(&self) -> f32 {
        self.cell_m
    }

    /// Height voxel size (m).
    pub fn z_cell_m(&self) -> f32 {
        self.z_cell_m
    }

    /// Cells along x (rows).
    pub fn nx(&self) -> usize {
        self.nx
    }

    /// Cells along y (columns of a row).
    pub fn ny(&self) -> usize {
        self.ny
    }

    /// Cells in use (`nx · ny`).
    pub fn len(&self) -> usize {
        self.nx * self.ny
    }

    /// Always false: a valid geometry has at least one cell.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Index of the cell holding `(x, y)`, `None` outside the grid.
    #[inline]
    pub fn cell_index(&self, x: f32, y: f32) -> Option<usize> {
        if !(x.is_finite() && y.is_finite()) {
            return None;
        }
        // Compare in floating point, so a far-away point cannot overflow an integer.
        let fx = libm::floorf(x * self.inv_cell) - self.ix0 as f32;
        let fy = libm::floorf(y * self.inv_cell) - self.iy0 as f32;
        if !(fx >= 0.0 && fy >= 0.0 && fx < self.nx as f32 && fy < self.ny as f32) {
            return None;
        }
        Some(fx as usize * self.ny + fy as usize)
    }

    /// Row (x) and column (y) of a cell index.
    #[inline]
    pub fn cell_rc(&self, index: usize) -> (usize, usize) {
        (index / self.ny, index % self.ny)
    }

    /// The rows of the row-major cell list `cells`: [`RowRuns`].
    #[inline]
    pub fn row_runs<'c>(&self, cells: &'c [u32]) -> RowRuns<'c> {
        RowRuns {
            cells,
            ny: self.ny.max(1),
            at: 0,
        }
    }

    /// A [`RowCursor`] over this grid's rows.
    #[inline]
    pub fn row_cursor(&self) -> RowCursor {
        RowCursor {
            ny: self.ny.max(1),
            row: 0,
            base: 0,
        }
    }

    /// Index of row `ix`, column `iy` (no bounds check beyond debug builds).
    #[inline]
    pub fn index(&self, ix: usize, iy: usize) -> usize {
        debug_assert!(ix < self.nx && iy < self.ny);
        ix * self.ny + iy
    }

    /// Vehicle-frame centre `(x, y)` of a cell.
    #[inline]
    pub fn cell_center(&self, index: usize) -> (f32, f32) {
        let (r, c) = self.cell_rc(index);
        self.rc_center(r as f32, c as f32)
    }

    /// Vehicle-frame position of fractional row/column coordinates (cell centres at `.0`).
    #[inline]
    pub fn rc_center(&self, r: f32, c: f32) -> (f32, f32) {
        (
            (self.ix0 as f32 + r + 0.5) * self.cell_m,
            (self.iy0 as f32 + c + 0.5) * self.cell_m,
        )
    }

    /// The geometry with its height voxels starting at `z0` (m) instead (the crop is the
    /// ROI's still): the detector moves them down to the lowest ground of a frame whose
    /// ground lies below the band (`DetectConfig::ground_band_m`).
    pub fn with_z_origin(self, z0: f32) -> Self {
        Self {
            z0: if z0.is_finite() { z0 } else { self.z0 },
            ..self
        }
    }

    /// Bottom of height voxel 0 (m).
    pub fn z_origin(&self) -> f32 {
        self.z0
    }

    /// Height voxel of `z`, `None` outside `[z0, z0 + 64·z_cell)` (`z0` the ROI's `z_min`
    /// unless moved, [`GridGeometry::with_z_origin`]).
    #[inline]
    pub fn z_level(&self, z: f32) -> Option<u32> {
        let l = (z - self.z0) * self.inv_z_cell;
        // Negative and NaN fail the first test; truncation is floor for l ≥ 0.
        if !(l >= 0.0 && l < GRID_Z_LEVELS as f32) {
            return None;
        }
        Some(l as u32)
    }

    /// The per-point binning of this geometry.
    pub fn binner(&self) -> Binner {
        Binner {
            roi: self.roi,
            inv: self.inv_cell,
            ox: self.ix0 as f32 * self.cell_m,
            oy: self.iy0 as f32 * self.cell_m,
            nx1: (self.nx - 1) as u32,
            ny1: (self.ny - 1) as u32,
        }
    }

    /// Bottom height (m) of height voxel `level`.
    #[inline]
    pub fn z_of_level(&self, level: u32) -> f32 {
        self.z0 + level as f32 * self.z_cell_m
    }
}

/// [`GridGeometry::cell_rc`] for cell indices visited in non-decreasing order (the row-major
/// cell lists of the clustering): the row is carried from one index to the next, so the
/// usual step (same row or the next) costs a comparison, not a division. Any other index
/// falls back to the division; the answer is the same either way.
#[derive(Debug, Clone, Copy)]
pub struct RowCursor {
    ny: usize,
    row: usize,
    base: usize,
}

impl RowCursor {
    /// Row and column of cell `index`.
    #[inline]
    pub fn rc(&mut self, index: usize) -> (usize, usize) {
        if index >= self.base {
            let d = index - self.base;
            if d < self.ny {
                return (self.row, d);
            }
            if d < 2 * self.ny {
                self.row += 1;
                self.base += self.ny;
                return (self.row, d - self.ny);
            }
        }
        self.row = index / self.ny;
        self.base = self.row * self.ny;
        (self.row, index - self.base)
    }
}

/// The rows of a row-major cell list (ascending grid indices): row, first and last column
/// of each row holding cells, in order. A row's end is found by an exponential search from
/// its first cell (about 2·log₂ of its length probes), not by visiting its cells. A list
/// out of order gives rows out of order (and columns past a row's end), never a panic.
pub struct RowRuns<'c> {
    cells: &'c [u32],
    ny: usize,
    at: usize,
}

impl Iterator for RowRuns<'_> {
    type Item = (usize, usize, usize);

    #[inline]
    fn next(&mut self) -> Option<Self::Item> {
        let rest = self.cells.get(self.at..)?;
        let first = *rest.first()? as usize;
        let row = first / self.ny;
        let end = (row + 1) * self.ny;
        let below = |c: &u32| (*c as usize) < end;
        // rest[lo] lies in the row; rest[hi] (if any) does not.
        let mut hi = 1;
        while hi < rest.len() && below(&rest[hi]) {
            hi *= 2;
        }
        let lo = hi / 2;
        let hi = hi.min(rest.len());
        let len = lo + rest[lo..hi].partition_point(below);
        self.at += len;
        let last = rest[len - 1] as usize;
        Some((
            row,
            first - row * self.ny,
            last.saturating_sub(row * self.ny),
        ))
    }
}

/// The per-point binning of a [`GridGeometry`]: the region-of-interest test and the cell
/// row / column, with every constant computed once ([`GridGeometry::binner`]). Every
/// binning in the crate goes through it, so a point falls in the same cell everywhere.
#[derive(Debug, Clone, Copy)]
pub struct Binner {
    roi: Roi,
    inv: f32,
    ox: f32,
    oy: f32,
    nx1: u32,
    ny1: u32,
}

impl Binner {
    /// Row (x) and column (y) of the cell holding `p`, `None` outside the region of interest
    /// (also for a NaN coordinate).
    #[inline(always)]
    pub fn cell(&self, p: &Point) -> Option<(u32, u32)> {
        if !self.roi.contains(p.x, p.y, p.z) {
            return None;
        }
        // Inside the ROI every offset from the grid's first cell is ≥ 0, so truncation is
        // floor (no float floor); `min` guards the rounding at the far edge. The casts
        // saturate, so no value can overflow.
        let ix = (((p.x - self.ox) * self.inv) as u32).min(self.nx1);
        let iy = (((p.y - self.oy) * self.inv) as u32).min(self.ny1);
        Some((ix, iy))
    }
}

/// Statistics of the points in one grid column.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Column {
    /// Points in the column.
    pub count: u32,
    /// Lowest z (m); `+∞` when empty.
    pub z_min: f32,
    /// Highest z (m); `−∞` when empty.
    pub z_max: f32,
}

impl Column {
    /// An empty column.
    pub const EMPTY: Column = Column {
        count: 0,
        z_min: f32::INFINITY,
        z_max: f32::NEG_INFINITY,
    };
}

/// What happened to the points offered to [`VoxelGrid::insert`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct InsertStats {
    /// Points binned into a column.
    pub in_grid: u32,
    /// Points outside the region of interest (cropped, not an error).
    pub outside_roi: u32,
}

/// The top-view voxel grid on caller-provided column storage.
pub struct VoxelGrid<'a> {
    geom: GridGeometry,
    cols: &'a mut [Column],
}

/// Why a grid could not be built on the given storage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StorageError {
    /// The storage holds fewer elements than the geometry (or the budget) needs.
    TooSmall,
}

impl core::fmt::Display for StorageError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            StorageError::TooSmall => f.write_str("grid storage holds fewer cells than the geometry needs (memory.toml [grid] max_cells_x x max_cells_y)"),
        }
    }
}

impl core::error::Error for StorageError {}

impl<'a> VoxelGrid<'a> {
    /// Columns of storage the budget asks for.
    pub const STORAGE_LEN: usize = crate::config::budget::GRID_MAX_CELLS;

    /// A cleared grid of `geom` on `storage`.
    ///
    /// # Errors
    /// [`StorageError::TooSmall`] when `storage` holds fewer than `geom.len()` columns.
    pub fn new(geom: GridGeometry, storage: &'a mut [Column]) -> Result<Self, StorageError> {
        if storage.len() < geom.len() {
            return Err(StorageError::TooSmall);
        }
        let mut g = Self {
            geom,
            cols: storage,
        };
        g.clear();
        Ok(g)
    }

    /// The grid's geometry.
    pub fn geometry(&self) -> &GridGeometry {
        &self.geom
    }

    /// The columns in use, indexed as [`GridGeometry::cell_index`].
    pub fn columns(&self) -> &[Column] {
        &self.cols[..self.geom.len()]
    }

    /// Empty every column in use.
    pub fn clear(&mut self) {
        let n = self.geom.len();
        self.cols[..n].fill(Column::EMPTY);
    }

    /// Bin `points` into the columns; `point_cell[i]` receives the cell of `points[i]` or
    /// [`NO_CELL`] when the point is outside the region of interest. Points past
    /// `point_cell.len()` are not binned and count as outside.
    pub fn insert(&mut self, points: &[Point], point_cell: &mut [u32]) -> InsertStats {
        let g = self.geom;
        let n = points.len().min(point_cell.len());
        let mut stats = InsertStats {
            in_grid: 0,
            outside_roi: (points.len() - n) as u32,
        };
        let bin = g.binner();
        let ny = g.ny as u32;
        // One pass: the cell of every point (NO_CELL outside the ROI) and the statistics of
        // its column. Nearly every point of a frame lies inside, so the branch predicts well.
        let cols = &mut self.cols[..g.len()];
        for (p, slot) in points[..n].iter().zip(point_cell[..n].iter_mut()) {
            let Some((ix, iy)) = bin.cell(p) else {
                *slot = NO_CELL;
                continue;
            };
            let c = ix * ny + iy;
            // `c < nx · ny`: ix ≤ nx − 1 and iy ≤ ny − 1.
            let Some(col) = cols.get_mut(c as usize) else {
                *slot = NO_CELL;
                continue;
            };
            *slot = c;
            col.count += 1;
            // `contains` passed, so p.z is finite: plain compares, no NaN handling needed.
            col.z_min = if p.z < col.z_min { p.z } else { col.z_min };
            col.z_max = if p.z > col.z_max { p.z } else { col.z_max };
            stats.in_grid += 1;
        }
        stats.outside_roi += n as u32 - stats.in_grid;
        stats
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn height_voxels_follow_a_moved_origin() {
        let g = GridGeometry::new(Roi::default(), 0.1, 0.1).unwrap();
        assert_eq!(g.z_origin(), Roi::default().z_min);
        let m = g.with_z_origin(-4.0);
        assert_eq!(m.z_level(-3.95), Some(0));
        assert_eq!(g.z_level(-3.95), None);
        assert!((m.z_of_level(10) - -3.0).abs() < 1e-6);
        assert_eq!(m.z_level(-4.0 + 6.45), None);
        // A non-finite origin keeps the one before; the crop (the ROI) is not moved.
        assert_eq!(m.with_z_origin(f32::NAN).z_origin(), -4.0);
        assert_eq!(m.roi(), g.roi());
    }

    use super::*;

    #[test]
    fn row_cursor_gives_cell_rc_in_and_out_of_order() {
        let g = GridGeometry::new(roi(), 0.1, 0.1).unwrap();
        let n = g.len() as u64;
        let mut seed = 0x1234_5678_9abc_def1u64;
        let mut rnd = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        for round in 0..50 {
            let mut cur = g.row_cursor();
            let mut i = 0u64;
            for _ in 0..500 {
                // Steps within a row, to the next rows, far ahead, and (some rounds) back.
                i = match rnd() % 8 {
                    0 if round % 2 == 1 => rnd() % n,
                    0..=3 => i + rnd() % 4,
                    4..=5 => i + g.ny() as u64 + rnd() % 3,
                    _ => i + rnd() % (5 * g.ny() as u64),
                } % n;
                assert_eq!(
                    cur.rc(i as usize),
                    g.cell_rc(i as usize),
                    "round {round} index {i}"
                );
            }
        }
    }

    fn roi() -> Roi {
        Roi {
            x_min: -1.0,
            x_max: 3.0,
            y_min: -2.0,
            y_max: 2.0,
            z_min: -3.2,
            z_max: 3.2,
        }
    }

    #[test]
    fn grid_is_aligned_to_the_origin() {
        let g = GridGeometry::new(roi(), 0.5, 0.1).unwrap();
        assert_eq!((g.nx(), g.ny()), (8, 8));
        // x = 0.0 starts a cell whatever the ROI's minimum.
        let a = g.cell_index(0.0, 0.0).unwrap();
        let b = g.cell_index(0.49, 0.49).unwrap();
        let c = g.cell_index(0.5, 0.0).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
        let (cx, cy) = g.cell_center(a);
        assert!((cx - 0.25).abs() < 1e-6 && (cy - 0.25).abs() < 1e-6);
        // A shifted ROI keeps the cell boundaries.
        let shifted = Roi {
            x_min: -0.9,
            ..roi()
        };
        let g2 = GridGeometry::new(shifted, 0.5, 0.1).unwrap();
        let (cx2, _) = g2.cell_center(g2.cell_index(0.2, 0.2).unwrap());
        assert!((cx2 - 0.25).abs() < 1e-6);
        assert_eq!(g.cell_index(3.5, 0.0), None);
        assert_eq!(g.cell_index(f32::NAN, 0.0), None);
        assert_eq!(g.cell_index(3.0e38, -3.0e38), None);
        assert_eq!(g.cell_index(f32::INFINITY, 0.0), None);
    }

    #[test]
    fn geometry_refuses_bad_sizes_and_over_budget_rois() {
        assert_eq!(
            GridGeometry::new(roi(), 0.0, 0.1),
            Err(GridError::BadCellSize)
        );
        assert_eq!(
            GridGeometry::new(roi(), f32::NAN, 0.1),
            Err(GridError::BadCellSize)
        );
        let empty = Roi {
            x_max: -1.0,
            ..roi()
        };
        assert_eq!(GridGeometry::new(empty, 0.5, 0.1), Err(GridError::BadRoi));
        let huge = Roi {
            x_min: 0.0,
            x_max: 1000.0,
            ..roi()
        };
        let e = GridGeometry::new(huge, 0.1, 0.1).unwrap_err();
        assert_eq!(
            e,
            GridError::TooManyCellsX {
                needed: 10_000,
                max: GRID_MAX_CELLS_X,
                cell_mm: 100,
            }
        );
        let mut text = heapless::String::<512>::new();
        core::fmt::write(&mut text, format_args!("{e}")).unwrap();
        assert!(
            text.contains("needs 10000 cells along x (forward) at 100 mm"),
            "{text}"
        );
        assert!(text.contains("[grid] max_cells_x"), "{text}");
        let over = 10_000 - GRID_MAX_CELLS_X;
        let mut want = heapless::String::<32>::new();
        core::fmt::write(&mut want, format_args!("{over} more than")).unwrap();
        assert!(text.contains(want.as_str()), "{text}");
    }

    #[test]
    fn insert_bins_points_and_counts_the_crop() {
        let g = GridGeometry::new(roi(), 0.5, 0.1).unwrap();
        let mut storage = [Column::EMPTY; 64];
        let mut grid = VoxelGrid::new(g, &mut storage).unwrap();
        let pts = [
            Point::new(0.1, 0.1, -1.0, 0.0),
            Point::new(0.2, 0.3, 0.5, 0.0),
            Point::new(9.0, 0.0, 0.0, 0.0),
            Point::new(0.1, 0.1, 5.0, 0.0),
        ];
        let mut cells = [0u32; 4];
        let s = grid.insert(&pts, &mut cells);
        assert_eq!(
            s,
            InsertStats {
                in_grid: 2,
                outside_roi: 2
            }
        );
        assert_eq!(cells[0], cells[1]);
        assert_eq!(cells[2], NO_CELL);
        assert_eq!(cells[3], NO_CELL);
        let col = grid.columns()[cells[0] as usize];
        assert_eq!(col.count, 2);
        assert_eq!((col.z_min, col.z_max), (-1.0, 0.5));
        assert_eq!(g.z_level(-1.0), Some(22));
        assert_eq!(g.z_level(-3.3), None);
        assert_eq!(g.z_level(f32::NAN), None);
        grid.clear();
        assert!(grid.columns().iter().all(|c| *c == Column::EMPTY));
    }

    #[test]
    fn storage_must_cover_the_geometry() {
        let g = GridGeometry::new(roi(), 0.5, 0.1).unwrap();
        let mut small = [Column::EMPTY; 10];
        assert!(matches!(
            VoxelGrid::new(g, &mut small),
            Err(StorageError::TooSmall)
        ));
    }
}
