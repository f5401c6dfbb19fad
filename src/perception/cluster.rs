//! Connected components of the closed occupancy image and per-cluster point statistics.
//!
//! [`label_components`] gives every occupied cell of the closed image a cluster label
//! (8-connectivity, flood fill on a caller-provided stack, O(cells)). Labels run from 1;
//! [`NO_LABEL`] marks a free cell or a component past the budget's `max_clusters` (those are
//! counted, never silently lost). [`ClusterAcc`] then gathers, in one pass over the points,
//! what the box model and the features need: moments up to second order (in `f64`, relative to
//! a reference point so that the covariance does not cancel), height and reflectance
//! statistics, and the cluster's occupied cells (height voxels, ground under them); the
//! oriented box is fitted to the cells' convex hull in [`crate::perception::features`].

use crate::perception::grid::GridGeometry;

/// Label of a cell that belongs to no cluster.
pub const NO_LABEL: u16 = 0;

/// Why labelling refused to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClusterError {
    /// The image, label or stack buffer is shorter than the geometry's cell count.
    BufferTooSmall,
}

impl core::fmt::Display for ClusterError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ClusterError::BufferTooSmall => f.write_str(
                "cluster image, label or stack buffer is shorter than the grid's cell count",
            ),
        }
    }
}

impl core::error::Error for ClusterError {}

/// What [`label_components`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LabelStats {
    /// Clusters labelled (labels `1..=clusters`).
    pub clusters: u16,
    /// Components not labelled because `max_clusters` was reached.
    pub dropped: u32,
}

/// Label the 8-connected components of `image` (non-zero = set) into `labels`.
///
/// Run-based two-pass labelling: each row's runs of set cells are found and joined to the
/// overlapping (or diagonally touching) runs of the row above with a union–find whose root is
/// always the run seen first; labels then follow the order in which components first appear
/// in row-major order. `runs` receives the runs' column spans and `parent` the union–find
/// forest; each needs one entry per cell (a row of `ny` cells holds at most `⌈ny/2⌉` runs).
///
/// At most `max_clusters` (≤ 65535) components get a label; the rest are counted in
/// [`LabelStats::dropped`] and left at [`NO_LABEL`].
///
/// # Errors
/// [`ClusterError::BufferTooSmall`] when a buffer holds fewer than `geom.len()` entries.
pub fn label_components(
    geom: &GridGeometry,
    image: &[u8],
    labels: &mut [u16],
    runs: &mut [u32],
    parent: &mut [u32],
    max_clusters: usize,
) -> Result<LabelStats, ClusterError> {
    let ny = geom.ny();
    if image.len() < geom.len() {
        return Err(ClusterError::BufferTooSmall);
    }
    // The next run of row r at or after column c: its first set byte, then the first clear.
    let next_run = |r: usize, c: usize| {
        let row = &image[r * ny..(r + 1) * ny];
        let c0 = next_set_byte(row, c)?;
        let mut c1 = c0;
        while c1 < ny && row[c1] != 0 {
            c1 += 1;
        }
        Some((c0, c1))
    };
    label_runs(geom, next_run, labels, runs, parent, max_clusters)
}

/// [`label_components`] of an image given as bit rows (`nx` rows of `⌈ny / 32⌉` words, bit
/// `c % 32` of word `c / 32` set when cell `(r, c)` is, bits past `ny` clear), as
/// [`crate::perception::morph::MorphScratch::dilated_bits`] holds the dilation: the same
/// labels and statistics as on the unpacked image (unit test), with the runs found a word at
/// a time.
///
/// # Errors
/// [`ClusterError::BufferTooSmall`] when `bits` holds fewer than `nx · ⌈ny / 32⌉` words or
/// another buffer fewer than `geom.len()` entries.
pub fn label_components_bits(
    geom: &GridGeometry,
    bits: &[u32],
    labels: &mut [u16],
    runs: &mut [u32],
    parent: &mut [u32],
    max_clusters: usize,
) -> Result<LabelStats, ClusterError> {
    let (ny, w) = (geom.ny(), geom.ny().div_ceil(32));
    if bits.len() < geom.nx() * w {
        return Err(ClusterError::BufferTooSmall);
    }
    let next_run = |r: usize, c: usize| next_run_bits(&bits[r * w..(r + 1) * w], ny, c);
    label_runs(geom, next_run, labels, runs, parent, max_clusters)
}

/// The first run of set bits of `row` (`ny` columns) at or after column `from`: its first
/// column and the column after its last.
#[inline]
fn next_run_bits(row: &[u32], ny: usize, from: usize) -> Option<(usize, usize)> {
    let mut k = from / 32;
    let mut word = row.get(k)? & (u32::MAX << (from % 32));
    while word == 0 {
        k += 1;
        word = *row.get(k)?;
    }
    let c0 = k * 32 + word.trailing_zeros() as usize;
    if c0 >= ny {
        return None;
    }
    let mut clear = !row[k] & (u32::MAX << (c0 % 32));
    while clear == 0 {
        k += 1;
        match row.get(k) {
            Some(v) => clear = !v,
            None => return Some((c0, ny)),
        }
    }
    Some((c0, (k * 32 + clear.trailing_zeros() as usize).min(ny)))
}

/// The labelling of [`label_components`] over the runs `next_run(row, from)` gives (the next
/// run of the row at or after column `from`, `(first column, column after the last)`).
fn label_runs(
    geom: &GridGeometry,
    next_run: impl Fn(usize, usize) -> Option<(usize, usize)>,
    labels: &mut [u16],
    runs: &mut [u32],
    parent: &mut [u32],
    max_clusters: usize,
) -> Result<LabelStats, ClusterError> {
    let (nx, ny) = (geom.nx(), geom.ny());
    let n = nx * ny;
    if labels.len() < n || runs.len() < n || parent.len() < n {
        return Err(ClusterError::BufferTooSmall);
    }
    let max_clusters = max_clusters.min(u16::MAX as usize) as u32;
    // Pass 1: runs, unions with the previous row. A run is `c0 | c1 << 16` (c1 exclusive).
    let mut nruns = 0usize;
    let (mut prev_start, mut prev_end) = (0usize, 0usize);
    for r in 0..nx {
        let start = nruns;
        let mut j = prev_start;
        let mut c = 0usize;
        while let Some((c0, c1)) = next_run(r, c) {
            c = c1;
            let k = nruns;
            runs[k] = c0 as u32 | (c as u32) << 16;
            parent[k] = k as u32;
            nruns += 1;
            // Runs of the row above that end before c0 − 1 cannot touch this or later runs.
            while j < prev_end && (runs[j] >> 16) < c0 as u32 {
                j += 1;
            }
            let mut i = j;
            while i < prev_end && (runs[i] & 0xFFFF) <= c as u32 {
                union(parent, i, k);
                i += 1;
            }
        }
        prev_start = start;
        prev_end = nruns;
    }
    // Pass 2: compress (roots precede their members) and number the roots in order.
    const FLAG: u32 = 1 << 31;
    let mut stats = LabelStats::default();
    for k in 0..nruns {
        let p = parent[k] as usize;
        if p == k {
            parent[k] = if (stats.clusters as u32) < max_clusters {
                stats.clusters += 1;
                FLAG | stats.clusters as u32
            } else {
                stats.dropped += 1;
                FLAG
            };
        } else {
            // `p < k` and already resolved to its root's flagged label.
            let root_label = parent[p];
            parent[k] = if root_label & FLAG != 0 {
                root_label
            } else {
                parent[root_label as usize]
            };
        }
    }
    // Pass 3: paint, row by row (the row of run k is where pass 1 found it).
    labels[..n].fill(NO_LABEL);
    let mut k = 0usize;
    for r in 0..nx {
        let mut c = 0usize;
        while next_run(r, c).is_some() {
            let span = runs[k];
            let (c0, c1) = ((span & 0xFFFF) as usize, (span >> 16) as usize);
            let l = (parent[k] & !FLAG) as u16;
            labels[r * ny + c0..r * ny + c1].fill(l);
            c = c1;
            k += 1;
        }
    }
    Ok(stats)
}

/// Index of the first non-zero byte of `image` at or after `from`, `None` when there is none.
/// Eight bytes are tested at a time, so the empty stretches of a sparse image cost little.
#[inline]
pub fn next_set_byte(image: &[u8], from: usize) -> Option<usize> {
    let mut i = from;
    while let Some(chunk) = image.get(i..i + 8) {
        let mut w = [0u8; 8];
        w.copy_from_slice(chunk);
        let w = u64::from_le_bytes(w);
        if w != 0 {
            return Some(i + (w.trailing_zeros() / 8) as usize);
        }
        i += 8;
    }
    image
        .get(i..)
        .and_then(|tail| tail.iter().position(|&b| b != 0))
        .map(|j| i + j)
}

/// Index of the first non-zero word of `words` at or after `from`, `None` when there is none.
#[inline]
pub fn next_nonzero(words: &[u64], from: usize) -> Option<usize> {
    words
        .get(from..)
        .and_then(|tail| tail.iter().position(|&w| w != 0))
        .map(|j| from + j)
}

/// Lowest set bit of `line` (a bitmap row, 32 bits a word) in `lo..=hi`.
#[inline]
fn first_set(line: &[u32], lo: usize, hi: usize) -> Option<usize> {
    let (w0, w1) = (lo / 32, hi / 32);
    for (w, &word) in line.iter().enumerate().take(w1 + 1).skip(w0) {
        let mut v = word;
        if w == w0 {
            v &= u32::MAX << (lo % 32);
        }
        if w == w1 {
            v &= u32::MAX >> (31 - hi % 32);
        }
        if v != 0 {
            return Some(w * 32 + v.trailing_zeros() as usize);
        }
    }
    None
}

/// Highest set bit of `line` in `lo..=hi`.
#[inline]
fn last_set(line: &[u32], lo: usize, hi: usize) -> Option<usize> {
    let (w0, w1) = (lo / 32, hi / 32);
    for w in (w0..=w1).rev() {
        let mut v = line[w];
        if w == w0 {
            v &= u32::MAX << (lo % 32);
        }
        if w == w1 {
            v &= u32::MAX >> (31 - hi % 32);
        }
        if v != 0 {
            return Some(w * 32 + 31 - v.leading_zeros() as usize);
        }
    }
    None
}

/// Root of run `k` with path halving.
#[inline]
fn find(parent: &mut [u32], mut k: usize) -> usize {
    while parent[k] as usize != k {
        let g = parent[parent[k] as usize];
        parent[k] = g;
        k = g as usize;
    }
    k
}

/// Join the sets of runs `a` and `b`; the smaller index stays the root.
#[inline]
fn union(parent: &mut [u32], a: usize, b: usize) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra < rb {
        parent[rb] = ra as u32;
    } else if rb < ra {
        parent[ra] = rb as u32;
    }
}

/// Statistics of one cluster, accumulated point by point and cell by cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClusterAcc {
    /// Obstacle points in the cluster.
    pub n: u32,
    /// Reference point (first point seen); moments are relative to it.
    pub origin: [f32; 3],
    /// Σ d, d = p − origin (x, y, z).
    pub sum: [f64; 3],
    /// Σ d dᵀ: xx, xy, xz, yy, yz, zz.
    pub sum_sq: [f64; 6],
    /// Σ reflectance.
    pub refl_sum: f64,
    /// Σ reflectance².
    pub refl_sum_sq: f64,
    /// Lowest obstacle point (m).
    pub z_min: f32,
    /// Highest obstacle point (m).
    pub z_max: f32,
    /// Σ ground height under the cluster's cells that have one (m).
    pub ground_sum: f32,
    /// Cells contributing to `ground_sum`.
    pub ground_cells: u32,
    /// Occupied (raw, before closing) cells of the cluster.
    pub cells: u32,
    /// Occupied height voxels over the cluster's cells.
    pub voxels: u32,
    /// Union of the cells' height-voxel masks: the front view's height profile.
    pub z_union: u64,
}

impl ClusterAcc {
    /// An empty accumulator.
    pub const EMPTY: ClusterAcc = ClusterAcc {
        n: 0,
        origin: [0.0; 3],
        sum: [0.0; 3],
        sum_sq: [0.0; 6],
        refl_sum: 0.0,
        refl_sum_sq: 0.0,
        z_min: f32::INFINITY,
        z_max: f32::NEG_INFINITY,
        ground_sum: 0.0,
        ground_cells: 0,
        cells: 0,
        voxels: 0,
        z_union: 0,
    };

    /// Bytes of one accumulator.
    pub const BYTES: usize = core::mem::size_of::<ClusterAcc>();

    /// Add one obstacle point.
    #[inline]
    pub fn add_point(&mut self, x: f32, y: f32, z: f32, reflectance: f32) {
        if self.n == 0 {
            self.origin = [x, y, z];
        }
        self.add_point_past_origin(x, y, z, reflectance);
    }

    /// [`ClusterAcc::add_point`] without the test for the first point: for a caller that
    /// set [`ClusterAcc::origin`] to the first point itself (the detector does so where its
    /// loop switches to a cluster with no points yet, not at every point).
    #[inline(always)]
    pub fn add_point_past_origin(&mut self, x: f32, y: f32, z: f32, reflectance: f32) {
        self.n += 1;
        let d = [
            (x - self.origin[0]) as f64,
            (y - self.origin[1]) as f64,
            (z - self.origin[2]) as f64,
        ];
        self.sum[0] += d[0];
        self.sum[1] += d[1];
        self.sum[2] += d[2];
        self.sum_sq[0] += d[0] * d[0];
        self.sum_sq[1] += d[0] * d[1];
        self.sum_sq[2] += d[0] * d[2];
        self.sum_sq[3] += d[1] * d[1];
        self.sum_sq[4] += d[1] * d[2];
        self.sum_sq[5] += d[2] * d[2];
        let r = reflectance as f64;
        self.refl_sum += r;
        self.refl_sum_sq += r * r;
        // Plain compares, not `f32::min` / `max` (whose NaN handling costs five instructions
        // each): the same result, since neither bound is ever NaN (they start at ±∞).
        self.z_min = if z < self.z_min { z } else { self.z_min };
        self.z_max = if z > self.z_max { z } else { self.z_max };
    }

    /// Add one occupied cell: its mask of occupied height voxels and the ground height under
    /// it, if known.
    #[inline]
    pub fn add_cell(&mut self, z_bits: u64, ground: Option<f32>) {
        self.cells += 1;
        self.voxels += z_bits.count_ones();
        self.z_union |= z_bits;
        if let Some(g) = ground {
            self.ground_sum += g;
            self.ground_cells += 1;
        }
    }

    /// Mean of the points, `None` when empty.
    pub fn mean(&self) -> Option<[f32; 3]> {
        if self.n == 0 {
            return None;
        }
        let n = self.n as f64;
        Some([
            self.origin[0] + (self.sum[0] / n) as f32,
            self.origin[1] + (self.sum[1] / n) as f32,
            self.origin[2] + (self.sum[2] / n) as f32,
        ])
    }

    /// Sample covariance (n − 1) of the points as xx, xy, xz, yy, yz, zz; `None` below 2 points.
    pub fn covariance(&self) -> Option<[f64; 6]> {
        if self.n < 2 {
            return None;
        }
        let n = self.n as f64;
        let m = [self.sum[0] / n, self.sum[1] / n, self.sum[2] / n];
        let pairs = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)];
        let mut c = [0.0f64; 6];
        for (k, (a, b)) in pairs.iter().enumerate() {
            c[k] = (self.sum_sq[k] - n * m[*a] * m[*b]) / (n - 1.0);
        }
        Some(c)
    }

    /// Sample variance (n − 1) of the reflectance; `None` below 2 points.
    pub fn reflectance_variance(&self) -> Option<f64> {
        if self.n < 2 {
            return None;
        }
        let n = self.n as f64;
        let mean = self.refl_sum / n;
        Some(((self.refl_sum_sq - n * mean * mean) / (n - 1.0)).max(0.0))
    }

    /// Mean ground height under the cluster's cells, `None` when no cell has one.
    pub fn ground(&self) -> Option<f32> {
        (self.ground_cells > 0).then(|| self.ground_sum / self.ground_cells as f32)
    }
}

/// One piece found by [`split_component`], as its acceptance test sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Piece {
    /// Occupied cells in the piece.
    pub cells: u32,
    /// Grid rows spanned (first, last).
    pub rows: (u32, u32),
    /// Grid columns spanned (first, last).
    pub cols: (u32, u32),
    /// Union of the piece's height-voxel masks (0 when no masks were given).
    pub z_union: u64,
    /// Obstacle points in the piece's cells (0 when no counts were given).
    pub points: u32,
    /// One of its cells (the union–find root), e.g. to look up the ground under it.
    pub root_cell: u32,
}

impl Piece {
    /// No cell yet: spans empty, counts 0.
    const EMPTY: Piece = Piece {
        cells: 0,
        rows: (u32::MAX, 0),
        cols: (u32::MAX, 0),
        z_union: 0,
        points: 0,
        root_cell: 0,
    };

    /// Takes in the cell at `(row, col)` with its height mask and obstacle points (the
    /// spans, `z_union` and `points`; `cells` is counted by the caller).
    fn add_cell(&mut self, row: u32, col: u32, z_bits: u64, points: u16) {
        self.rows = (self.rows.0.min(row), self.rows.1.max(row));
        self.cols = (self.cols.0.min(col), self.cols.1.max(col));
        self.z_union |= z_bits;
        self.points += u32::from(points);
    }

    /// The longer of its row and column spans, in cells.
    pub fn extent(&self) -> u32 {
        (self.rows.1 - self.rows.0).max(self.cols.1 - self.cols.0) + 1
    }
}

/// Second pass inside one component of the dilated image: its *occupied* cells are joined
/// again, but only across gaps of at most `gap_cells` cells (Chebyshev distance), so objects
/// the wider dilation joined — a pedestrian beside a car, a car beside a wall — come apart,
/// while the returns of one object, which leave no such gap between them, stay one piece.
///
/// `cells` are the component's occupied cells in row-major order (as
/// [`crate::perception::detect::Detector`] groups them); every cell of `cells` must carry
/// `label` in `labels`. The largest piece keeps `label`; every other piece of at least
/// `min_piece_cells` cells that `accept` takes (one road user, not a stretch of wall or
/// hedge) gets the next free label (`*next_label`, then incremented, while it stays
/// ≤ `max_label`; at most 32 per component); the other pieces keep `label` (they stay with
/// the largest piece: never lost). With `largest_too`, the largest piece is offered to
/// `accept` as well and, when taken, also gets a new label (then `label` keeps only what no
/// test took). `z_bits` (per-cell height-voxel masks, or empty) fills [`Piece::z_union`],
/// `counts` (per-cell obstacle points, or empty) [`Piece::points`].
/// `index` (cell → position in `cells`) and `forest` (union–find over positions) are scratch
/// of at least `geom.len()` and `cells.len()` entries; where `forest` has room past the
/// union–find for a bitmap of the component's bounding box (32 cells a word), the windows
/// are scanned word by word there, else cell by cell (the same joins either way). Returns
/// the number of new labels given.
///
/// Where `forest` has room past `cells.len()` entries for two bitmaps of the bounding box
/// grown by `gap_cells` and their runs (and `gap_cells < 32`), the pieces come instead from
/// the components of the cells' bitmap dilated by a square of `gap_cells + 1` cells anchored
/// at each cell (two such squares touch or overlap exactly when their cells lie within
/// `gap_cells + 1` of each other in both axes, the joins above), labelled run by run: cells,
/// runs and bounding-box words times `gap_cells`, without the per-cell window search. Both
/// ways give the same pieces in the same order (a unit test compares them).
///
/// O(cells · gap_cells); no allocation.
///
/// # Errors
/// [`ClusterError::BufferTooSmall`] when a scratch buffer is too short.
#[allow(clippy::too_many_arguments)]
pub fn split_component(
    geom: &GridGeometry,
    cells: &[u32],
    labels: &mut [u16],
    index: &mut [u32],
    forest: &mut [u32],
    label: u16,
    next_label: &mut u16,
    max_label: u16,
    gap_cells: usize,
    min_piece_cells: u32,
    z_bits: &[u64],
    counts: &[u16],
    largest_too: bool,
    accept: impl Fn(&Piece) -> bool,
) -> Result<u32, ClusterError> {
    let m = cells.len();
    let (nx, ny) = (geom.nx(), geom.ny());
    if index.len() < nx * ny || forest.len() < m || labels.len() < nx * ny {
        return Err(ClusterError::BufferTooSmall);
    }
    if m < 2 * min_piece_cells.max(1) as usize {
        return Ok(0);
    }
    if let Some(given) = split_by_dilation(
        geom,
        cells,
        labels,
        forest,
        next_label,
        max_label,
        gap_cells + 1,
        min_piece_cells,
        z_bits,
        counts,
        largest_too,
        &accept,
    ) {
        return Ok(given);
    }
    split_by_windows(
        geom,
        cells,
        labels,
        index,
        forest,
        label,
        next_label,
        max_label,
        gap_cells,
        min_piece_cells,
        z_bits,
        counts,
        largest_too,
        accept,
    )
}

/// [`split_component`] by the window search (the reference and the fallback): the checks of
/// [`split_component`] are done.
#[allow(clippy::too_many_arguments)]
fn split_by_windows(
    geom: &GridGeometry,
    cells: &[u32],
    labels: &mut [u16],
    index: &mut [u32],
    forest: &mut [u32],
    label: u16,
    next_label: &mut u16,
    max_label: u16,
    gap_cells: usize,
    min_piece_cells: u32,
    z_bits: &[u64],
    counts: &[u16],
    largest_too: bool,
    accept: impl Fn(&Piece) -> bool,
) -> Result<u32, ClusterError> {
    let m = cells.len();
    let (nx, ny) = (geom.nx(), geom.ny());
    // Mark the component's cells: index[cell] = position. Cells of other components never
    // match because their label differs; stale entries elsewhere are never read.
    for (k, &c) in cells.iter().enumerate() {
        if (c as usize) < nx * ny {
            index[c as usize] = k as u32;
            forest[k] = k as u32;
        }
    }
    let r = gap_cells as isize + 1;
    // The component's cells as a bitmap over its bounding box, in the tail of `forest`
    // (past the `m` union–find entries), when it fits: the nearest member in a window of a
    // row is then a word scan. Otherwise each window cell is looked up (same joins).
    let (mut r_lo, mut r_hi, mut c_lo, mut c_hi) = (usize::MAX, 0, usize::MAX, 0);
    for &c in cells {
        let (row, col) = (c as usize / ny, c as usize % ny);
        (r_lo, r_hi) = (r_lo.min(row), r_hi.max(row));
        (c_lo, c_hi) = (c_lo.min(col), c_hi.max(col));
    }
    let wpr = (c_hi - c_lo) / 32 + 1;
    let need = (r_hi - r_lo + 1) * wpr;
    if forest.len() - m >= need && r_hi < nx {
        let bits = &mut forest[m..m + need];
        bits.fill(0);
        for &c in cells {
            let (row, col) = (c as usize / ny - r_lo, c as usize % ny - c_lo);
            bits[row * wpr + col / 32] |= 1 << (col % 32);
        }
        let (forest, bits) = forest.split_at_mut(m);
        let bits = &bits[..need];
        let (c_lo, c_hi) = (c_lo as isize, c_hi as isize);
        for (k, &c) in cells.iter().enumerate() {
            let (row, col) = ((c as usize / ny) as isize, (c as usize % ny) as isize);
            // Window columns, clipped to the bounding box (no member lies outside it).
            let (w0, w1) = ((col - r).max(c_lo), (col + r).min(c_hi));
            for dr in -r..=0 {
                let rr = row + dr;
                if rr < r_lo as isize {
                    continue;
                }
                let line = &bits[(rr as usize - r_lo) * wpr..][..wpr];
                let base = rr as usize * ny;
                let at = |lc: usize| index[base + lc + c_lo as usize] as usize;
                if dr == 0 {
                    if w0 < col {
                        let hi = (col - 1 - c_lo) as usize;
                        if let Some(lc) = last_set(line, (w0 - c_lo) as usize, hi) {
                            union(forest, at(lc), k);
                        }
                    }
                    continue;
                }
                let (lo, hi) = ((w0 - c_lo) as usize, (w1 - c_lo) as usize);
                let Some(l) = first_set(line, lo, hi) else {
                    continue;
                };
                union(forest, at(l), k);
                if l < hi {
                    if let Some(lc) = last_set(line, l + 1, hi) {
                        union(forest, at(lc), k);
                    }
                }
            }
        }
    } else {
        // Position in `cells` of the component's occupied cell `nb`, if it is one.
        let member = |index: &[u32], nb: usize| -> Option<usize> {
            let j = index[nb] as usize;
            (labels[nb] == label && j < m && cells[j] as usize == nb).then_some(j)
        };
        for (k, &c) in cells.iter().enumerate() {
            let (row, col) = ((c as usize / ny) as isize, (c as usize % ny) as isize);
            // Neighbours before this cell in row-major order, within the gap. In one row,
            // the cells within the gap of each other are already joined (each joined its
            // nearest left neighbour), and the cells of a window 2r + 1 wide form at most
            // two such chains, one holding the window's leftmost cell and one its
            // rightmost: joining those two is enough.
            for dr in -r..=0 {
                let rr = row + dr;
                if rr < 0 {
                    continue;
                }
                let base = rr as usize * ny;
                if dr == 0 {
                    for cc in ((col - r).max(0)..col).rev() {
                        if let Some(j) = member(index, base + cc as usize) {
                            union(forest, j, k);
                            break;
                        }
                    }
                    continue;
                }
                let (c0, c1) = ((col - r).max(0), (col + r).min(ny as isize - 1));
                let mut left = None;
                for cc in c0..=c1 {
                    if let Some(j) = member(index, base + cc as usize) {
                        union(forest, j, k);
                        left = Some(cc);
                        break;
                    }
                }
                let Some(l) = left else { continue };
                for cc in (l + 1..=c1).rev() {
                    if let Some(j) = member(index, base + cc as usize) {
                        union(forest, j, k);
                        break;
                    }
                }
            }
        }
    }
    // Piece sizes at the roots (counted in `index` at the roots' cells: free now).
    for k in 0..m {
        let root = find(forest, k);
        forest[k] = root as u32;
    }
    for &c in cells {
        index[c as usize] = 0;
    }
    for k in 0..m {
        index[cells[forest[k] as usize] as usize] += 1;
    }
    if (0..m).filter(|&k| forest[k] as usize == k).count() < 2 {
        // One piece: nothing to separate.
        return Ok(0);
    }
    let mut largest = 0usize;
    for k in 0..m {
        if forest[k] as usize == k && index[cells[k] as usize] > index[cells[largest] as usize] {
            largest = k;
        }
    }
    // The big pieces' extents and height masks, at most PIECES of them (the largest first
    // when it is offered too).
    const PIECES: usize = 32;
    let mut pieces = [Piece::EMPTY; PIECES];
    let mut roots = [0u32; PIECES];
    let mut np = 0;
    if largest_too {
        roots[0] = largest as u32;
        np = 1;
    }
    for k in 0..m {
        if forest[k] as usize == k && k != largest && index[cells[k] as usize] >= min_piece_cells {
            if np == PIECES {
                break;
            }
            roots[np] = k as u32;
            np += 1;
        }
    }
    // A kept root's size is read, then its index entry marks the piece (bit 30; sizes stay
    // below it), so each cell finds its piece in one look-up.
    const PIECE: u32 = 1 << 30;
    for (i, (p, &root)) in pieces[..np].iter_mut().zip(&roots[..np]).enumerate() {
        p.cells = index[cells[root as usize] as usize];
        p.root_cell = cells[root as usize];
        index[cells[root as usize] as usize] = PIECE | i as u32;
    }
    for k in 0..m {
        let v = index[cells[forest[k] as usize] as usize];
        if v & PIECE != 0 {
            let cell = cells[k] as usize;
            pieces[(v & 0xFF) as usize].add_cell(
                (cell / ny) as u32,
                (cell % ny) as u32,
                z_bits.get(cell).copied().unwrap_or(0),
                counts.get(cell).copied().unwrap_or(0),
            );
        }
    }
    for &root in &roots[..np] {
        index[cells[root as usize] as usize] = 0;
    }
    // New labels for the pieces the test takes, in order of first appearance; the others
    // stay with the largest.
    let mut given = 0;
    for (p, &root) in pieces[..np].iter().zip(&roots[..np]) {
        if *next_label <= max_label && accept(p) {
            // Flag the root: its new label, stored with the top bit set.
            index[cells[root as usize] as usize] = (1 << 31) | *next_label as u32;
            *next_label += 1;
            given += 1;
        }
    }
    for k in 0..m {
        let root_cell = cells[forest[k] as usize] as usize;
        let v = index[root_cell];
        if v & (1 << 31) != 0 {
            labels[cells[k] as usize] = (v & 0xFFFF) as u16;
        }
    }
    Ok(given)
}

/// `line |= line << s` over a bitmap row of 32-bit words (bit `c` of the row is bit `c % 32`
/// of word `c / 32`), `0 < s < 32`.
#[inline]
fn shl_or(line: &mut [u32], s: usize) {
    for i in (0..line.len()).rev() {
        let carry = if i > 0 { line[i - 1] >> (32 - s) } else { 0 };
        line[i] |= (line[i] << s) | carry;
    }
}

/// Grow every set bit `c` of a bitmap row to `c .. c + r` (`1 ≤ r ≤ 32`), by doubling.
#[inline]
fn widen(line: &mut [u32], r: usize) {
    let mut w = 1;
    while 2 * w <= r {
        shl_or(line, w);
        w *= 2;
    }
    if w < r {
        shl_or(line, r - w);
    }
}

/// First set bit of a bitmap row at or after `from`.
#[inline]
fn next_one(line: &[u32], from: usize) -> Option<usize> {
    let mut w = from / 32;
    let mut v = line.get(w)? & (u32::MAX << (from % 32));
    loop {
        if v != 0 {
            return Some(w * 32 + v.trailing_zeros() as usize);
        }
        w += 1;
        v = *line.get(w)?;
    }
}

/// First clear bit of a bitmap row at or after `from` (`32 · words` when none).
#[inline]
fn next_zero(line: &[u32], from: usize) -> usize {
    let mut w = from / 32;
    let Some(first) = line.get(w) else {
        return line.len() * 32;
    };
    let mut v = !first & (u32::MAX << (from % 32));
    loop {
        if v != 0 {
            return w * 32 + v.trailing_zeros() as usize;
        }
        w += 1;
        match line.get(w) {
            Some(x) => v = !x,
            None => return line.len() * 32,
        }
    }
}

/// [`split_component`] by dilation (see there): the pieces of `cells` under joins within `r`
/// cells (Chebyshev) are the 8-connected components of their bitmap dilated by an `r × r`
/// square anchored at each cell. `None` when `forest` has no room for it or `r > 32` (then
/// nothing was written but scratch in `forest`).
#[allow(clippy::too_many_arguments)]
fn split_by_dilation(
    geom: &GridGeometry,
    cells: &[u32],
    labels: &mut [u16],
    forest: &mut [u32],
    next_label: &mut u16,
    max_label: u16,
    r: usize,
    min_piece_cells: u32,
    z_bits: &[u64],
    counts: &[u16],
    largest_too: bool,
    accept: &impl Fn(&Piece) -> bool,
) -> Option<u32> {
    const NONE: u32 = u32::MAX;
    let m = cells.len();
    let nx = geom.nx();
    if m == 0 || !(1..=32).contains(&r) || forest.len() < m {
        return None;
    }
    // The bounding box from each row's end cells (`cells` are in row-major order; a cell
    // outside the box, which only a list out of that order can give, is refused below).
    let (mut r_lo, mut r_hi, mut c_lo, mut c_hi) = (usize::MAX, 0, usize::MAX, 0);
    for (row, first, last) in geom.row_runs(cells) {
        (r_lo, r_hi) = (r_lo.min(row), r_hi.max(row));
        (c_lo, c_hi) = (c_lo.min(first), c_hi.max(last));
    }
    if r_hi >= nx {
        return None;
    }
    // Rows and columns of the dilated bitmap (each cell's square reaches r − 1 further).
    let rows_in = r_hi - r_lo + 1;
    let rows = rows_in + r - 1;
    let cols = c_hi - c_lo + r;
    let wpr = cols.div_ceil(32);
    if wpr * 32 >= 0xFFFF {
        return None;
    }
    let (piece_of, scratch) = forest.split_at_mut(m);
    if scratch.len() < (rows_in + rows) * wpr + rows + 1 {
        return None;
    }
    let (a, rest) = scratch.split_at_mut(rows_in * wpr);
    let (b, rest) = rest.split_at_mut(rows * wpr);
    let (row_start, rest) = rest.split_at_mut(rows + 1);
    // The cells, each widened to r columns...
    a.fill(0);
    let mut rc = geom.row_cursor();
    for &c in cells {
        let (row, col) = rc.rc(c as usize);
        let (row, col) = (row.wrapping_sub(r_lo), col.wrapping_sub(c_lo));
        if row >= rows_in || col >= cols {
            return None; // not in row-major order: the window search handles it
        }
        a[row * wpr + col / 32] |= 1 << (col % 32);
    }
    for line in a.chunks_exact_mut(wpr) {
        widen(line, r);
    }
    // ... and to r rows.
    for (i, out) in b.chunks_exact_mut(wpr).enumerate() {
        let (lo, hi) = ((i + 1).saturating_sub(r), i.min(rows_in - 1));
        out.copy_from_slice(&a[lo * wpr..(lo + 1) * wpr]);
        for src in a[(lo + 1) * wpr..(hi + 1) * wpr].chunks_exact(wpr) {
            for (o, s) in out.iter_mut().zip(src) {
                *o |= s;
            }
        }
    }
    // Runs of the dilated bitmap, joined to the touching runs of the row above (as
    // `label_components` does). A run is `c0 | c1 << 16` (c1 exclusive).
    let cap = rest.len() / 2;
    let (spans, parent) = rest.split_at_mut(cap);
    let mut nruns = 0usize;
    let (mut prev_start, mut prev_end) = (0usize, 0usize);
    for (i, line) in b.chunks_exact(wpr).enumerate() {
        row_start[i] = nruns as u32;
        let mut j = prev_start;
        let mut c = 0usize;
        while let Some(c0) = next_one(line, c) {
            c = next_zero(line, c0);
            if nruns == cap {
                return None;
            }
            let k = nruns;
            spans[k] = c0 as u32 | (c as u32) << 16;
            parent[k] = k as u32;
            nruns += 1;
            while j < prev_end && (spans[j] >> 16) < c0 as u32 {
                j += 1;
            }
            let mut t = j;
            while t < prev_end && (spans[t] & 0xFFFF) <= c as u32 {
                union(parent, t, k);
                t += 1;
            }
        }
        prev_start = row_start[i] as usize;
        prev_end = nruns;
    }
    row_start[rows] = nruns as u32;
    // Roots precede their members (the smaller index stays the root).
    for k in 0..nruns {
        parent[k] = parent[parent[k] as usize];
    }
    // Each cell's run (its own bit is set in its row), then its component's root.
    let mut cur = usize::MAX;
    let (mut j, mut end) = (0usize, 0usize);
    let mut rc = geom.row_cursor();
    for (k, &c) in cells.iter().enumerate() {
        let (row, col) = rc.rc(c as usize);
        let (row, col) = (row - r_lo, col - c_lo);
        if row != cur {
            cur = row;
            (j, end) = (row_start[row] as usize, row_start[row + 1] as usize);
        }
        while j < end && (spans[j] >> 16) as usize <= col {
            j += 1;
        }
        if j == end || (spans[j] & 0xFFFF) as usize > col {
            // Cells not in row-major order: the window search handles them.
            return None;
        }
        piece_of[k] = parent[j];
    }
    // Pieces numbered in order of first appearance (the window search's roots are the
    // pieces' first cells, so the same order).
    let pid = &mut spans[..nruns];
    pid.fill(NONE);
    let mut np = 0u32;
    for p in piece_of.iter_mut() {
        let root = *p as usize;
        if pid[root] == NONE {
            pid[root] = np;
            np += 1;
        }
        *p = pid[root];
    }
    let np = np as usize;
    if np < 2 {
        // One piece: nothing to separate.
        return Some(0);
    }
    if scratch.len() < 3 * np {
        return None;
    }
    let (count, rest) = scratch.split_at_mut(np);
    let (first, rest) = rest.split_at_mut(np);
    let slot = &mut rest[..np];
    count.fill(0);
    for (k, &p) in piece_of.iter().enumerate() {
        let p = p as usize;
        if count[p] == 0 {
            first[p] = k as u32;
        }
        count[p] += 1;
    }
    let mut largest = 0usize;
    for p in 1..np {
        if count[p] > count[largest] {
            largest = p;
        }
    }
    const PIECES: usize = 32;
    let mut sel = [0usize; PIECES];
    let mut ns = 0;
    if largest_too {
        sel[0] = largest;
        ns = 1;
    }
    for (p, &size) in count.iter().enumerate() {
        if p != largest && size >= min_piece_cells {
            if ns == PIECES {
                break;
            }
            sel[ns] = p;
            ns += 1;
        }
    }
    let mut pieces = [Piece::EMPTY; PIECES];
    slot.fill(NONE);
    for (i, &p) in sel[..ns].iter().enumerate() {
        slot[p] = i as u32;
        pieces[i].cells = count[p];
        pieces[i].root_cell = cells[first[p] as usize];
    }
    let mut rc = geom.row_cursor();
    for (&p, &cell) in piece_of.iter().zip(cells) {
        let s = slot[p as usize];
        if s != NONE {
            let cell = cell as usize;
            let (r, c) = rc.rc(cell);
            pieces[s as usize].add_cell(
                r as u32,
                c as u32,
                z_bits.get(cell).copied().unwrap_or(0),
                counts.get(cell).copied().unwrap_or(0),
            );
        }
    }
    // New labels for the pieces the test takes, in order; the others stay with the largest.
    let mut new_label = [0u16; PIECES];
    let mut given = 0;
    for (p, l) in pieces[..ns].iter().zip(new_label.iter_mut()) {
        if *next_label <= max_label && accept(p) {
            *l = *next_label;
            *next_label += 1;
            given += 1;
        }
    }
    if given > 0 {
        for (&p, &cell) in piece_of.iter().zip(cells) {
            let s = slot[p as usize];
            if s != NONE && new_label[s as usize] != NO_LABEL {
                labels[cell as usize] = new_label[s as usize];
            }
        }
    }
    Some(given)
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::config::Roi;

    /// A xorshift64 stream from `seed` (the random tests' only source).
    fn xorshift(mut seed: u64) -> impl FnMut() -> u64 {
        move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        }
    }

    /// The cells of `g` inside a random box (the whole grid when `whole`), each kept with a
    /// chance of `density` %, in row-major order.
    fn random_cells(
        g: &GridGeometry,
        rnd: &mut impl FnMut() -> u64,
        whole: bool,
        density: u64,
    ) -> std::vec::Vec<u32> {
        let (r0, c0) = (rnd() as usize % (g.nx() / 2), rnd() as usize % (g.ny() / 2));
        let (r1, c1) = if whole {
            (g.nx(), g.ny())
        } else {
            (
                r0 + 1 + rnd() as usize % (g.nx() - r0),
                c0 + 1 + rnd() as usize % (g.ny() - c0),
            )
        };
        (0..g.len() as u32)
            .filter(|&c| {
                let (r, col) = (c as usize / g.ny(), c as usize % g.ny());
                (r0..r1).contains(&r) && (c0..c1).contains(&col)
            })
            .filter(|_| rnd() % 100 < density)
            .collect()
    }

    fn geom() -> GridGeometry {
        let roi = Roi {
            x_min: 0.0,
            x_max: 1.0,
            y_min: 0.0,
            y_max: 1.0,
            ..Roi::default()
        };
        GridGeometry::new(roi, 0.1, 0.1).unwrap()
    }

    #[test]
    fn labelling_the_bit_rows_equals_labelling_the_bytes() {
        let mut rnd = xorshift(0x05ee_db17_50f1_abe1);
        // Grid widths around the word size and the all-around grid; cell sizes give ny.
        let sides = [
            (1.0, 0.1),
            (3.1, 0.1),
            (3.2, 0.1),
            (3.3, 0.1),
            (6.5, 0.1),
            (44.0, 0.1),
        ];
        for (side, cell) in sides {
            let roi = Roi {
                x_min: -1.0,
                x_max: 2.0,
                y_min: 0.0,
                y_max: side,
                ..Roi::default()
            };
            let g = GridGeometry::new(roi, cell, 0.1).unwrap();
            let (n, ny, w) = (g.len(), g.ny(), g.ny().div_ceil(32));
            for round in 0..60 {
                let density = [2, 10, 30, 50, 70, 95][round % 6];
                let mut img = std::vec![0u8; n];
                for c in random_cells(&g, &mut rnd, round % 3 == 0, density) {
                    img[c as usize] = 1 + (rnd() % 200) as u8; // any non-zero is set
                }
                let mut bits = std::vec![0u32; g.nx() * w];
                for (i, &v) in img.iter().enumerate() {
                    if v != 0 {
                        bits[(i / ny) * w + (i % ny) / 32] |= 1 << (i % ny % 32);
                    }
                }
                let cap = [3, 40, 65535][round % 3];
                let (mut l1, mut r1, mut p1) =
                    (std::vec![7u16; n], std::vec![0u32; n], std::vec![0u32; n]);
                let (mut l2, mut r2, mut p2) =
                    (std::vec![9u16; n], std::vec![5u32; n], std::vec![5u32; n]);
                let want = label_components(&g, &img, &mut l1, &mut r1, &mut p1, cap).unwrap();
                let got = label_components_bits(&g, &bits, &mut l2, &mut r2, &mut p2, cap).unwrap();
                assert_eq!(want, got, "side {side} round {round}");
                assert_eq!(l1, l2, "side {side} round {round}");
            }
            // Too few words is refused, not read past.
            let short = std::vec![0u32; g.nx() * w - 1];
            let (mut l, mut r, mut p) =
                (std::vec![0u16; n], std::vec![0u32; n], std::vec![0u32; n]);
            assert_eq!(
                label_components_bits(&g, &short, &mut l, &mut r, &mut p, 10),
                Err(ClusterError::BufferTooSmall)
            );
        }
    }

    #[test]
    fn components_are_8_connected_and_capped() {
        let g = geom();
        let mut img = [0u8; 100];
        // A diagonal pair (one component), a separate pair, a lone cell.
        img[0] = 1;
        img[11] = 1;
        img[5] = 1;
        img[6] = 1;
        img[99] = 1;
        let mut labels = [0xa5a5u16; 100];
        let (mut runs, mut parent) = ([0u32; 100], [0u32; 100]);
        let s = label_components(&g, &img, &mut labels, &mut runs, &mut parent, 10).unwrap();
        assert_eq!(
            s,
            LabelStats {
                clusters: 3,
                dropped: 0
            }
        );
        assert_eq!(labels[0], labels[11]);
        assert_eq!(labels[5], labels[6]);
        assert_ne!(labels[0], labels[5]);
        assert_ne!(labels[99], NO_LABEL);
        assert_eq!(labels[1], NO_LABEL);
        let s = label_components(&g, &img, &mut labels, &mut runs, &mut parent, 2).unwrap();
        assert_eq!(
            s,
            LabelStats {
                clusters: 2,
                dropped: 1
            }
        );
        assert_eq!(labels[99], NO_LABEL);
        assert!(labels.iter().all(|l| *l <= 2));
        let mut short = [0u16; 5];
        assert_eq!(
            label_components(&g, &img, &mut short, &mut runs, &mut parent, 2),
            Err(ClusterError::BufferTooSmall)
        );
    }

    /// Reference: flood fill. Label the 8-connected components of `image` (non-zero = set) into `labels`.
    ///
    /// At most `max_clusters` (≤ 65535) components get a label; the rest are counted in
    /// [`LabelStats::dropped`] and left at [`NO_LABEL`]. `stack` needs one entry per cell.
    ///
    /// # Errors
    /// [`ClusterError::BufferTooSmall`] when a buffer holds fewer than `geom.len()` entries.
    fn flood_fill_reference(
        geom: &GridGeometry,
        image: &[u8],
        labels: &mut [u16],
        stack: &mut [u32],
        max_clusters: usize,
    ) -> Result<LabelStats, ClusterError> {
        let (nx, ny) = (geom.nx(), geom.ny());
        let n = nx * ny;
        if image.len() < n || labels.len() < n || stack.len() < n {
            return Err(ClusterError::BufferTooSmall);
        }
        let max_clusters = max_clusters.min(u16::MAX as usize);
        labels[..n].fill(NO_LABEL);
        let mut stats = LabelStats::default();
        // Cells of dropped components are marked visited with a sentinel, then cleared.
        const VISITED: u16 = u16::MAX;
        for seed in 0..n {
            if image[seed] == 0 || labels[seed] != NO_LABEL {
                continue;
            }
            let label = if (stats.clusters as usize) < max_clusters {
                stats.clusters += 1;
                stats.clusters
            } else {
                stats.dropped += 1;
                VISITED
            };
            // Flood fill; a cell is labelled when pushed, so each cell is pushed at most once
            // and the stack cannot overflow.
            let mut top = 0usize;
            labels[seed] = label;
            stack[top] = seed as u32;
            top += 1;
            while top > 0 {
                top -= 1;
                let i = stack[top] as usize;
                let (r, c) = (i / ny, i % ny);
                let (r0, r1) = (r.saturating_sub(1), (r + 1).min(nx - 1));
                let (c0, c1) = (c.saturating_sub(1), (c + 1).min(ny - 1));
                for rr in r0..=r1 {
                    for cc in c0..=c1 {
                        let j = rr * ny + cc;
                        if image[j] != 0 && labels[j] == NO_LABEL {
                            labels[j] = label;
                            stack[top] = j as u32;
                            top += 1;
                        }
                    }
                }
            }
        }
        if stats.dropped > 0 {
            for l in labels[..n].iter_mut() {
                if *l == VISITED {
                    *l = NO_LABEL;
                }
            }
        }
        Ok(stats)
    }

    #[test]
    fn runs_agree_with_a_flood_fill_on_random_images() {
        let roi = Roi {
            x_min: 0.0,
            x_max: 3.7,
            y_min: 0.0,
            y_max: 2.9,
            ..Roi::default()
        };
        let g = GridGeometry::new(roi, 0.1, 0.1).unwrap();
        let n = g.len();
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        for density in [5u64, 30, 50, 70, 95] {
            for cap in [3usize, 1000] {
                let img: std::vec::Vec<u8> = (0..n)
                    .map(|_| {
                        seed ^= seed << 13;
                        seed ^= seed >> 7;
                        seed ^= seed << 17;
                        (seed % 100 < density) as u8
                    })
                    .collect();
                let (mut a, mut b) = (std::vec![0u16; n], std::vec![0u16; n]);
                let (mut runs, mut parent, mut stack) =
                    (std::vec![0u32; n], std::vec![0u32; n], std::vec![0u32; n]);
                let sa = label_components(&g, &img, &mut a, &mut runs, &mut parent, cap).unwrap();
                let sb = flood_fill_reference(&g, &img, &mut b, &mut stack, cap).unwrap();
                assert_eq!(sa, sb, "density {density} cap {cap}");
                assert_eq!(a, b, "density {density} cap {cap}");
            }
        }
    }

    #[test]
    fn a_full_image_is_one_component() {
        let g = geom();
        let img = [1u8; 100];
        let mut labels = [0u16; 100];
        let (mut runs, mut parent) = ([0u32; 100], [0u32; 100]);
        let s = label_components(&g, &img, &mut labels, &mut runs, &mut parent, 10).unwrap();
        assert_eq!(s.clusters, 1);
        assert!(labels.iter().all(|l| *l == 1));
    }

    #[test]
    fn moments_give_mean_covariance_and_variance() {
        let mut a = ClusterAcc::EMPTY;
        // Far from the origin: the reference point keeps the covariance exact.
        for (i, (x, r)) in [(1000.0f32, 0.1f32), (1001.0, 0.2), (1002.0, 0.3)]
            .iter()
            .enumerate()
        {
            a.add_point(*x, 2.0 * i as f32, 5.0, *r);
        }
        let m = a.mean().unwrap();
        assert!((m[0] - 1001.0).abs() < 1e-3 && (m[1] - 2.0).abs() < 1e-6);
        let c = a.covariance().unwrap();
        assert!((c[0] - 1.0).abs() < 1e-9, "var x {}", c[0]);
        assert!((c[1] - 2.0).abs() < 1e-9 && (c[3] - 4.0).abs() < 1e-9);
        assert!(c[5].abs() < 1e-12);
        assert!((a.reflectance_variance().unwrap() - 0.01).abs() < 1e-7);
        assert_eq!((a.z_min, a.z_max), (5.0, 5.0));
        assert_eq!(ClusterAcc::EMPTY.covariance(), None);
    }

    #[test]
    fn cells_add_voxels_and_ground() {
        let mut a = ClusterAcc::EMPTY;
        a.add_cell(0b111, Some(-1.5));
        a.add_cell(0b1000, None);
        assert_eq!((a.cells, a.voxels, a.z_union), (2, 4, 0b1111));
        assert_eq!(a.ground(), Some(-1.5));
    }

    #[test]
    fn split_separates_pieces_across_wider_gaps_only() {
        // 10 x 10 grid: a 3 x 3 block at rows 0-2, cols 0-2 and a 2 x 3 block at rows 0-1,
        // cols 6-8 (a gap of 3 empty columns), one component label; a lone cell at (9, 9).
        let g = geom();
        let mut cells = std::vec::Vec::new();
        for r in 0..3u32 {
            for c in (0..3u32).chain(if r < 2 { 6..9 } else { 0..0 }) {
                cells.push(r * 10 + c);
            }
        }
        cells.push(99);
        cells.sort_unstable();
        let fresh = |cells: &[u32]| {
            let mut labels = [0u16; 100];
            for &c in cells {
                labels[c as usize] = 1;
            }
            labels
        };
        let (mut index, mut forest) = ([0xa5a5_a5a5u32; 100], [0xa5a5_a5a5u32; 100]);
        // Gap of 3 cells bridged: one piece.
        let mut labels = fresh(&cells);
        let mut next = 2;
        let n = split_component(
            &g,
            &cells,
            &mut labels,
            &mut index,
            &mut forest,
            1,
            &mut next,
            10,
            3,
            2,
            &[],
            &[],
            false,
            |p| p.extent() <= 10,
        )
        .unwrap();
        assert_eq!((n, next), (0, 2));
        assert!(cells.iter().all(|&c| labels[c as usize] == 1));
        // Gap of 2: the smaller block becomes label 2, the largest keeps 1, the lone cell
        // (below min_piece_cells) stays with label 1.
        let mut labels = fresh(&cells);
        let n = split_component(
            &g,
            &cells,
            &mut labels,
            &mut index,
            &mut forest,
            1,
            &mut next,
            10,
            2,
            2,
            &[],
            &[],
            false,
            |p| p.extent() <= 10,
        )
        .unwrap();
        assert_eq!((n, next), (1, 3));
        assert_eq!(labels[0], 1);
        assert_eq!(labels[22], 1);
        assert_eq!(labels[6], 2);
        assert_eq!(labels[18], 2);
        assert_eq!(labels[99], 1);
        // A piece longer than max_piece_cells stays with the largest.
        let mut labels = fresh(&cells);
        let mut next = 2;
        let n = split_component(
            &g,
            &cells,
            &mut labels,
            &mut index,
            &mut forest,
            1,
            &mut next,
            10,
            2,
            2,
            &[],
            &[],
            false,
            |p| p.extent() <= 2,
        )
        .unwrap();
        assert_eq!((n, next), (0, 2));
        // No free label left: nothing changes.
        let mut labels = fresh(&cells);
        let mut next = 11;
        let n = split_component(
            &g,
            &cells,
            &mut labels,
            &mut index,
            &mut forest,
            1,
            &mut next,
            10,
            2,
            2,
            &[],
            &[],
            false,
            |p| p.extent() <= 10,
        )
        .unwrap();
        assert_eq!(n, 0);
        assert!(cells.iter().all(|&c| labels[c as usize] == 1));
    }

    #[test]
    fn split_bitmap_and_cell_scan_give_the_same_pieces() {
        // Random sparse components on a grid 77 cells wide (rows of three bitmap words),
        // split with and without room for the bitmap in `forest`: same labels, same count.
        let roi = Roi {
            x_min: -2.0,
            x_max: 3.1,
            y_min: -4.0,
            y_max: 3.7,
            ..Roi::default()
        };
        let g = GridGeometry::new(roi, 0.1, 0.1).unwrap();
        let n = g.len();
        let mut rnd = xorshift(0x2545_f491_4f6c_dd1d);
        let mut compared = 0;
        for round in 0..60 {
            let cells = random_cells(&g, &mut rnd, round % 7 == 0, 2 + round as u64 % 5 * 6);
            if cells.len() < 4 {
                continue;
            }
            let gap = rnd() as usize % 5;
            let run = |forest_len: usize| {
                let mut labels = std::vec![0u16; n];
                for &c in &cells {
                    labels[c as usize] = 7;
                }
                let mut index = std::vec![0xa5a5_a5a5u32; n];
                let mut forest = std::vec![0x5a5a_5a5au32; forest_len];
                let mut next = 8;
                let given = split_component(
                    &g,
                    &cells,
                    &mut labels,
                    &mut index,
                    &mut forest,
                    7,
                    &mut next,
                    200,
                    gap,
                    2,
                    &[],
                    &[],
                    round % 2 == 0,
                    |p| p.extent() <= 30,
                )
                .unwrap();
                (given, next, labels)
            };
            let word_scan = run(n + 64);
            assert_eq!(word_scan, run(cells.len()), "round {round} gap {gap}");
            compared += usize::from(word_scan.0 > 0);
        }
        assert!(compared > 10, "only {compared} rounds split anything");
    }

    #[test]
    fn split_by_dilation_gives_the_window_search_pieces() {
        // Random components (sparse and dense, some with clumps far apart), random gaps,
        // height masks and counts: the dilation path offers the same pieces in the same
        // order, gives the same labels and the same count as both window searches.
        let roi = Roi {
            x_min: -3.0,
            x_max: 4.3,
            y_min: -5.0,
            y_max: 4.9,
            ..Roi::default()
        };
        let g = GridGeometry::new(roi, 0.1, 0.1).unwrap();
        let n = g.len();
        let mut rnd = xorshift(0x9e37_79b9_7f4a_7c15);
        let (mut split, mut dilated) = (0, 0);
        for round in 0..200 {
            let cells = random_cells(&g, &mut rnd, round % 9 == 0, 1 + round as u64 % 7 * 5);
            if cells.len() < 4 {
                continue;
            }
            let gap = [0, 1, 2, 3, 4, 7, 12, 31, 40][round % 9];
            let min_cells = 1 + (rnd() % 4) as u32;
            if cells.len() < 2 * min_cells as usize {
                // `split_component` returns before either search.
                continue;
            }
            let z_bits: std::vec::Vec<u64> = (0..n).map(|_| rnd() & rnd()).collect();
            let counts: std::vec::Vec<u16> = (0..n).map(|_| (rnd() % 9) as u16).collect();
            let largest_too = round % 2 == 0;
            let run = |forest_len: usize, windows: bool| {
                let mut labels = std::vec![0u16; n];
                for &c in &cells {
                    labels[c as usize] = 7;
                }
                let mut index = std::vec![0xa5a5_a5a5u32; n];
                let mut forest = std::vec![0x5a5a_5a5au32; forest_len];
                let mut next = 8;
                let offered = std::cell::RefCell::new(std::vec::Vec::new());
                let accept = |p: &Piece| {
                    offered.borrow_mut().push(*p);
                    p.extent() <= 25 && (!p.points.is_multiple_of(3) || p.z_union.count_ones() > 20)
                };
                let given = if windows {
                    split_by_windows(
                        &g,
                        &cells,
                        &mut labels,
                        &mut index,
                        &mut forest,
                        7,
                        &mut next,
                        60,
                        gap,
                        min_cells,
                        &z_bits,
                        &counts,
                        largest_too,
                        accept,
                    )
                    .unwrap()
                } else {
                    split_component(
                        &g,
                        &cells,
                        &mut labels,
                        &mut index,
                        &mut forest,
                        7,
                        &mut next,
                        60,
                        gap,
                        min_cells,
                        &z_bits,
                        &counts,
                        largest_too,
                        accept,
                    )
                    .unwrap()
                };
                (given, next, labels, offered.into_inner())
            };
            let fast = run(4 * n, false);
            assert_eq!(fast, run(4 * n, true), "round {round} gap {gap}: word scan");
            assert_eq!(
                fast,
                run(cells.len(), true),
                "round {round} gap {gap}: cell scan"
            );
            split += usize::from(fast.0 > 0);
            let mut forest = std::vec![0u32; 4 * n];
            let mut labels = std::vec![0u16; n];
            for &c in &cells {
                labels[c as usize] = 7;
            }
            let mut next = 8;
            dilated += usize::from(
                split_by_dilation(
                    &g,
                    &cells,
                    &mut labels,
                    &mut forest,
                    &mut next,
                    60,
                    gap + 1,
                    min_cells,
                    &z_bits,
                    &counts,
                    largest_too,
                    &|_: &Piece| false,
                )
                .is_some(),
            );
        }
        assert!(split > 40, "only {split} rounds split anything");
        // Every gap below 32 took the dilation path (the two of 40 cells fall back).
        assert!(
            dilated > 150,
            "only {dilated} rounds took the dilation path"
        );
    }

    #[test]
    fn word_scans_find_the_same_cells_as_a_byte_scan() {
        let mut seed = 0x1234_5678_9abc_def1u64;
        for len in [0usize, 1, 7, 8, 9, 63, 64, 200] {
            for density in [0u64, 3, 40, 100] {
                let img: std::vec::Vec<u8> = (0..len)
                    .map(|_| {
                        seed ^= seed << 13;
                        seed ^= seed >> 7;
                        seed ^= seed << 17;
                        if seed % 100 < density {
                            (seed >> 8) as u8 | 1
                        } else {
                            0
                        }
                    })
                    .collect();
                let words: std::vec::Vec<u64> = img.iter().map(|&b| u64::from(b) << 40).collect();
                for from in 0..=len + 1 {
                    let want = (from..len).find(|&i| img[i] != 0);
                    assert_eq!(next_set_byte(&img, from), want, "len {len} from {from}");
                    assert_eq!(next_nonzero(&words, from), want, "len {len} from {from}");
                }
            }
        }
    }

    #[test]
    fn split_offers_the_largest_piece_and_sums_points_and_heights() {
        // As above: a 3 x 3 block (cols 0-2), a 2 x 3 block (cols 6-8), a lone cell at 99.
        let g = geom();
        let mut cells = std::vec::Vec::new();
        for r in 0..3u32 {
            for c in (0..3u32).chain(if r < 2 { 6..9 } else { 0..0 }) {
                cells.push(r * 10 + c);
            }
        }
        cells.push(99);
        cells.sort_unstable();
        // Heights: the small block has voxel 5 set, the big one voxel 1; two points a cell.
        let mut z = [0u64; 100];
        let mut counts = [0u16; 100];
        for &c in &cells {
            z[c as usize] = if c % 10 >= 6 { 1 << 5 } else { 1 << 1 };
            counts[c as usize] = 2;
        }
        let run = |largest_too: bool, accept: &dyn Fn(&Piece) -> bool| {
            let mut labels = [0u16; 100];
            for &c in &cells {
                labels[c as usize] = 1;
            }
            let (mut index, mut forest) = ([0xa5a5_a5a5u32; 100], [0xa5a5_a5a5u32; 100]);
            let mut next = 2;
            let n = split_component(
                &g,
                &cells,
                &mut labels,
                &mut index,
                &mut forest,
                1,
                &mut next,
                10,
                2,
                2,
                &z,
                &counts,
                largest_too,
                accept,
            )
            .unwrap();
            (n, next, labels)
        };
        // Only pieces with voxel 5 (the small block): the largest is offered but refused.
        let seen = core::cell::RefCell::new(std::vec::Vec::new());
        let (n, next, labels) = run(true, &|p| {
            seen.borrow_mut().push(*p);
            p.z_union == 1 << 5
        });
        assert_eq!((n, next), (1, 3));
        assert_eq!((labels[0], labels[6], labels[99]), (1, 2, 1));
        let seen = seen.into_inner();
        assert_eq!(seen.len(), 2, "{seen:?}");
        assert_eq!(
            (seen[0].cells, seen[0].points, seen[0].z_union),
            (9, 18, 1 << 1)
        );
        assert_eq!((seen[1].cells, seen[1].points), (6, 12));
        assert_eq!(
            (seen[1].rows, seen[1].cols, seen[1].extent()),
            ((0, 1), (6, 8), 3)
        );
        // Everything taken: both blocks get new labels, the lone cell keeps the old one.
        let (n, next, labels) = run(true, &|_| true);
        assert_eq!((n, next), (2, 4));
        assert_eq!((labels[0], labels[6], labels[99]), (2, 3, 1));
        // Without `largest_too` the largest is never offered.
        let (n, _, labels) = run(false, &|p| p.cells == 9);
        assert_eq!((n, labels[0]), (0, 1));
    }
}
