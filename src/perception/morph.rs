//! Top-view occupancy image and the depth-adaptive and traditional dilation/erosion.
//!
//! The occupancy image has one byte per grid cell (1 = the cell holds obstacle points). The
//! morphology is a *closing* (dilation, then erosion with the same structuring element), as
//! paper 000 §3.1 describes: the dilation joins the sparse returns of one object, the erosion
//! gives the outline back. Closing is extensive: every occupied cell stays occupied, so each
//! obstacle point keeps a cell in the result.
//!
//! - **Traditional**: one square structuring element for the whole image (the paper's Table 2:
//!   0.5 m × 0.5 m).
//! - **Depth-adaptive**: the element's edge follows range, because the spacing between laser
//!   returns grows linearly with distance: `edge(d) = clamp(near + slope · d, min, max)` with
//!   `d` the horizontal range of the cell centre from the vehicle-frame origin.
//!
//! With an element that changes from cell to cell, dilation and erosion must be adjoint for the
//! closing to behave: the dilation *scatters* each occupied cell's own element
//! (`δ(X) = ∪ SE(p), p ∈ X`), the erosion *gathers* (`ε(Y) = {p : SE(p) ⊆ Y}`), so `X ⊆ ε(δ(X))`.
//! Both run in O(cells) whatever the element size: the dilation through a 2-D difference
//! array, the erosion through a summed-area table (a square is full when its sum equals its
//! area). Cells beyond the image border count as *occupied* for the erosion, so an object cut
//! by the border is not eroded away.
//!
//! Storage comes from the caller ([`MorphScratch`]); nothing allocates and nothing panics.

use crate::config::budget::GRID_MAX_CELLS;
use crate::perception::grid::GridGeometry;

/// How the structuring element is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Element {
    /// One square element of `edge_m` metres everywhere (the paper's traditional method).
    Fixed {
        /// Edge length (m).
        edge_m: f32,
    },
    /// Edge `clamp(near_m + slope · range, min_m, max_m)`: the paper's improved method.
    DepthAdaptive {
        /// Edge at range 0 (m).
        near_m: f32,
        /// Growth of the edge per metre of range (m/m).
        slope: f32,
        /// Smallest edge (m).
        min_m: f32,
        /// Largest edge (m).
        max_m: f32,
    },
}

impl Element {
    /// The paper's traditional element: 0.5 m × 0.5 m (Table 2).
    pub const TRADITIONAL: Element = Element::Fixed { edge_m: 0.5 };

    /// The default depth-adaptive element: 0.3 m near the vehicle growing 2.5 cm per metre
    /// (0.8 m at 20 m), clamped to 0.3–0.9 m. The growth follows the angular resolution of
    /// common scanners (0.1–0.4°), not any one data set.
    pub const ADAPTIVE: Element = Element::DepthAdaptive {
        near_m: 0.3,
        slope: 0.025,
        min_m: 0.3,
        max_m: 0.9,
    };

    /// Element edge (m) at horizontal range `range_m`.
    pub fn edge_m(&self, range_m: f32) -> f32 {
        match *self {
            Element::Fixed { edge_m } => edge_m,
            Element::DepthAdaptive {
                near_m,
                slope,
                min_m,
                max_m,
            } => {
                // `max` maps a NaN range to 0: the near element.
                (near_m + slope * range_m.max(0.0)).clamp(min_m, max_m)
            }
        }
    }

    /// Half-width in cells (0 = a single cell) of the element at `range_m` for `cell_m` cells.
    pub fn radius_cells(&self, range_m: f32, cell_m: f32) -> u16 {
        let edge_cells = self.edge_m(range_m) / cell_m;
        if !edge_cells.is_finite() || edge_cells <= 1.0 {
            return 0;
        }
        // The smallest odd square at least as wide as the edge: 2r + 1 ∈ {edge, edge + 1}
        // (the epsilon keeps 0.8 m / 0.1 m = 7.99… at 8 cells).
        let r = libm::floorf(edge_cells * 0.5 + 1e-3);
        r.clamp(0.0, 64.0) as u16
    }
}

/// Scratch buffers of the morphology stage, on caller-provided storage.
pub struct MorphScratch<'a> {
    /// Summed-area table: at least `(nx + 1) · (ny + 1)` entries.
    pub integral: &'a mut [u32],
    /// Element half-width per cell: at least `nx · ny` entries.
    pub radius: &'a mut [u16],
    /// The dilated image: at least `nx · ny` entries.
    pub dilated: &'a mut [u8],
    /// Geometry and element `radius` was computed for (it is reused while they stay).
    radius_for: Option<(GridGeometry, Element)>,
}

impl<'a> MorphScratch<'a> {
    /// Scratch on the three buffers.
    pub fn new(integral: &'a mut [u32], radius: &'a mut [u16], dilated: &'a mut [u8]) -> Self {
        Self {
            integral,
            radius,
            dilated,
            radius_for: None,
        }
    }
}

/// Entries of [`MorphScratch::integral`] the grid budget needs.
pub const INTEGRAL_LEN: usize =
    (crate::config::budget::GRID_MAX_CELLS_X + 1) * (crate::config::budget::GRID_MAX_CELLS_Y + 1);

/// Bytes of scratch the budget needs (integral, radius and dilated image).
pub const SCRATCH_BYTES: usize = INTEGRAL_LEN * 4 + GRID_MAX_CELLS * 2 + GRID_MAX_CELLS;

/// Why the morphology refused to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MorphError {
    /// An image or a scratch buffer is shorter than the geometry needs.
    ImageTooSmall,
}

impl core::fmt::Display for MorphError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            MorphError::ImageTooSmall => f.write_str(
                "a morphology image or scratch buffer is shorter than the grid's cell count",
            ),
        }
    }
}

impl core::error::Error for MorphError {}

/// Fill `integral` with the summed-area table of `img` (`nx × ny`, row-major).
fn build_integral(img: &[u8], nx: usize, ny: usize, integral: &mut [u32]) {
    let w = ny + 1;
    integral[..w].fill(0);
    for (r, row) in img[..nx * ny].chunks_exact(ny).enumerate() {
        // Rows r (above) and r + 1 (being written) of the table, without bounds checks.
        let (above, below) = integral[r * w..(r + 2) * w].split_at_mut(w);
        below[0] = 0;
        let mut row_sum = 0u32;
        for ((out, up), px) in below[1..].iter_mut().zip(&above[1..]).zip(row) {
            row_sum += (*px != 0) as u32;
            *out = up + row_sum;
        }
    }
}

/// Sum of the image over rows `r0..r1`, columns `c0..c1` (half-open) from its integral.
#[inline]
fn box_sum(integral: &[u32], w: usize, r0: usize, r1: usize, c0: usize, c1: usize) -> u32 {
    integral[r1 * w + c1] + integral[r0 * w + c0] - integral[r0 * w + c1] - integral[r1 * w + c0]
}

/// Closing (dilation then erosion) of `occupancy` into `out` with `element`, both images
/// `geom.nx() × geom.ny()` row-major (0 = free, 1 = occupied). The dilation stays in
/// `scratch.dilated` for the caller (the clustering labels its components).
///
/// # Errors
/// [`MorphError::ImageTooSmall`] when an image holds fewer than `geom.len()` cells.
pub fn close(
    geom: &GridGeometry,
    element: &Element,
    occupancy: &[u8],
    out: &mut [u8],
    scratch: &mut MorphScratch<'_>,
) -> Result<(), MorphError> {
    let (nx, ny) = (geom.nx(), geom.ny());
    let n = nx * ny;
    let w = ny + 1;
    if occupancy.len() < n
        || out.len() < n
        || scratch.radius.len() < n
        || scratch.dilated.len() < n
        || scratch.integral.len() < (nx + 1) * w
    {
        return Err(MorphError::ImageTooSmall);
    }
    let key = Some((*geom, *element));
    let MorphScratch {
        integral,
        radius,
        dilated,
        radius_for,
    } = scratch;
    // Element radius per cell: computed when the geometry or the element changes.
    if *radius_for != key {
        let cell = geom.cell_m();
        for (i, r) in radius[..n].iter_mut().enumerate() {
            let (x, y) = geom.cell_center(i);
            *r = element.radius_cells(libm::sqrtf(x * x + y * y), cell);
        }
        *radius_for = key;
    }
    // Dilation by scatter: every occupied cell paints its own element's square, through a
    // 2-D difference array (wrapping u32 arithmetic; the final counts are exact).
    integral[..(nx + 1) * w].fill(0);
    for (i, _) in occupancy[..n].iter().enumerate().filter(|(_, o)| **o != 0) {
        let (row, col) = (i / ny, i % ny);
        let k = radius[i] as usize;
        let (r0, r1) = (row.saturating_sub(k), (row + k + 1).min(nx));
        let (c0, c1) = (col.saturating_sub(k), (col + k + 1).min(ny));
        integral[r0 * w + c0] = integral[r0 * w + c0].wrapping_add(1);
        integral[r0 * w + c1] = integral[r0 * w + c1].wrapping_sub(1);
        integral[r1 * w + c0] = integral[r1 * w + c0].wrapping_sub(1);
        integral[r1 * w + c1] = integral[r1 * w + c1].wrapping_add(1);
    }
    // In place: S[r][c] = S[r − 1][c] + Σ_{c' ≤ c} D[r][c'] (row by row, running row sum).
    for r in 0..nx {
        let mut row_sum = 0u32;
        if r == 0 {
            for (d, px) in integral[..ny].iter_mut().zip(dilated[..ny].iter_mut()) {
                row_sum = row_sum.wrapping_add(*d);
                *d = row_sum;
                *px = (row_sum != 0) as u8;
            }
        } else {
            let (above, cur) = integral[(r - 1) * w..(r + 1) * w].split_at_mut(w);
            let px_row = &mut dilated[r * ny..(r + 1) * ny];
            for ((d, up), px) in cur[..ny].iter_mut().zip(&above[..ny]).zip(px_row) {
                row_sum = row_sum.wrapping_add(*d);
                let v = up.wrapping_add(row_sum);
                *d = v;
                *px = (v != 0) as u8;
            }
        }
    }
    // Erosion by gather, the adjoint of the scatter dilation: a cell is set when its own
    // element's square (clipped to the image: outside counts as occupied) is full. The pair
    // makes the closing extensive even where the element size changes from cell to cell.
    build_integral(&dilated[..n], nx, ny, integral);
    for row in 0..nx {
        for col in 0..ny {
            let i = row * ny + col;
            // Only dilated cells can survive the erosion (their own square holds them).
            if dilated[i] == 0 {
                out[i] = 0;
                continue;
            }
            let k = radius[i] as usize;
            let (r0, r1) = (row.saturating_sub(k), (row + k + 1).min(nx));
            let (c0, c1) = (col.saturating_sub(k), (col + k + 1).min(ny));
            let area = ((r1 - r0) * (c1 - c0)) as u32;
            out[i] = (box_sum(integral, w, r0, r1, c0, c1) == area) as u8;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::config::Roi;
    use std::vec::Vec;

    struct Bufs(Vec<u32>, Vec<u16>, Vec<u8>);
    impl Bufs {
        fn new() -> Self {
            Bufs(
                std::vec![7; INTEGRAL_LEN],
                std::vec![7; GRID_MAX_CELLS],
                std::vec![7; GRID_MAX_CELLS],
            )
        }
        fn scratch(&mut self) -> MorphScratch<'_> {
            MorphScratch::new(&mut self.0, &mut self.1, &mut self.2)
        }
    }

    fn geom() -> GridGeometry {
        let roi = Roi {
            x_min: 0.0,
            x_max: 4.0,
            y_min: -2.0,
            y_max: 2.0,
            ..Roi::default()
        };
        GridGeometry::new(roi, 0.1, 0.1).unwrap()
    }

    fn set(img: &mut [u8], g: &GridGeometry, x: f32, y: f32) {
        img[g.cell_index(x, y).unwrap()] = 1;
    }

    #[test]
    fn element_sizes() {
        assert_eq!(Element::TRADITIONAL.radius_cells(3.0, 0.1), 2);
        assert_eq!(Element::TRADITIONAL.radius_cells(30.0, 0.1), 2);
        assert_eq!(Element::ADAPTIVE.radius_cells(0.0, 0.1), 1);
        assert_eq!(Element::ADAPTIVE.radius_cells(20.0, 0.1), 4);
        assert_eq!(Element::ADAPTIVE.radius_cells(100.0, 0.1), 4);
        assert_eq!(Element::ADAPTIVE.radius_cells(f32::NAN, 0.1), 1);
        assert_eq!(Element::Fixed { edge_m: 0.05 }.radius_cells(1.0, 0.1), 0);
    }

    #[test]
    fn closing_joins_a_gap_and_keeps_every_cell() {
        let g = geom();
        let n = g.len();
        let mut occ = std::vec![0u8; n];
        // Two fragments 0.2 m apart (one empty cell between them).
        for y in [-0.55f32, -0.45, -0.35, -0.15, -0.05, 0.05] {
            set(&mut occ, &g, 2.05, y);
        }
        let mut out = std::vec![0xa5u8; n];
        let mut bufs = Bufs::new();
        let mut st = bufs.scratch();
        close(&g, &Element::TRADITIONAL, &occ, &mut out, &mut st).unwrap();
        assert!(
            occ.iter().zip(&out).all(|(a, b)| *a == 0 || *b == 1),
            "closing is extensive"
        );
        assert_eq!(
            out[g.cell_index(2.05, -0.25).unwrap()],
            1,
            "the gap is closed"
        );
        assert_eq!(
            out[g.cell_index(2.35, -0.25).unwrap()],
            0,
            "the outline is restored"
        );
        assert!(out.iter().all(|v| *v <= 1));
        // A single-cell element changes nothing.
        close(&g, &Element::Fixed { edge_m: 0.1 }, &occ, &mut out, &mut st).unwrap();
        assert_eq!(occ, out);
    }

    #[test]
    fn adaptive_closes_wider_gaps_far_away() {
        let roi = Roi {
            x_min: 0.0,
            x_max: 25.0,
            y_min: -3.0,
            y_max: 3.0,
            ..Roi::default()
        };
        let g = GridGeometry::new(roi, 0.1, 0.1).unwrap();
        let n = g.len();
        let mut bufs = Bufs::new();
        let mut st = bufs.scratch();
        let mut occ = std::vec![0u8; n];
        // 0.5 m gap at 20 m and at 2 m.
        for x in [2.05f32, 20.05] {
            set(&mut occ, &g, x, 0.05);
            set(&mut occ, &g, x, 0.65);
        }
        let mut trad = std::vec![0u8; n];
        let mut adap = std::vec![0u8; n];
        close(&g, &Element::TRADITIONAL, &occ, &mut trad, &mut st).unwrap();
        close(&g, &Element::ADAPTIVE, &occ, &mut adap, &mut st).unwrap();
        let mid = |x: f32| g.cell_index(x, 0.35).unwrap();
        assert!(
            occ.iter().zip(&adap).all(|(a, b)| *a == 0 || *b == 1),
            "extensive"
        );
        assert_eq!(adap[mid(20.05)], 1, "far gap closed by the larger element");
        assert_eq!(
            adap[mid(2.05)],
            0,
            "near gap kept apart by the small element"
        );
        assert_eq!(trad[mid(20.05)], 0);
        assert_eq!(trad[mid(2.05)], 0);
    }

    #[test]
    fn short_images_are_refused() {
        let g = geom();
        let mut bufs = Bufs::new();
        let mut st = bufs.scratch();
        let occ = [0u8; 10];
        let mut out = [0u8; 10];
        assert_eq!(
            close(&g, &Element::ADAPTIVE, &occ, &mut out, &mut st),
            Err(MorphError::ImageTooSmall)
        );
    }
}
