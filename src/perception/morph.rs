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
//! The closing runs on bitsets (one bit per cell, rows of 32-bit words): the element is a
//! square, so dilation and erosion are separable, and a step of one cell is a word shift. For
//! each element radius present in the image (the radius depends on the cell only, so per row
//! it is a few runs of columns, computed once per geometry), the cells of that radius are
//! dilated (scatter) or tested (gather) with row-wise word operations; the union over the
//! radii is exactly the scatter dilation and the gather erosion above. When a row holds more
//! radius runs than [`MAX_RUNS`] (an element that changes size too often along a row) the
//! summed-area path runs instead; both give the same images (tested). [`dilate_bits`] leaves
//! the dilation in its bit rows for a caller that labels the components from them.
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
    /// Element half-width per cell, or per row its runs of columns sharing one half-width
    /// (bitset path): at least `nx · ny` entries.
    pub radius: &'a mut [u16],
    /// The dilated image: at least `nx · ny` entries.
    pub dilated: &'a mut [u8],
    /// Geometry and element `radius` was computed for (it is reused while they stay), and
    /// how it is laid out.
    radius_for: Option<(GridGeometry, Element, Layout)>,
    /// Bit `k` set: some cell has half-width `k` (bitset path).
    radii: u128,
    /// Set by [`dilate_bits`] when the dilation of that geometry was left only as bits
    /// ([`MorphScratch::dilated_bits`]); cleared by every other call.
    bits_for: Option<GridGeometry>,
}

/// Layout of [`MorphScratch::radius`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Layout {
    /// Per row `r`, at `r · RUN_SLOT`: the run count, then `(end column, half-width)` pairs.
    Runs,
    /// One half-width per cell.
    PerCell,
}

/// Most runs of equal element half-width per grid row the bitset path handles.
pub const MAX_RUNS: usize = 32;
/// Entries of one row's run list in [`MorphScratch::radius`].
const RUN_SLOT: usize = 1 + 2 * MAX_RUNS;
/// Words of one bitset row.
const ROW_WORDS: usize = crate::config::budget::GRID_MAX_CELLS_Y.div_ceil(32);
// The run lists of every row fit the radius buffer.
const _: () = assert!(crate::config::budget::GRID_MAX_CELLS_X * RUN_SLOT <= GRID_MAX_CELLS);
// The four bitset planes (one with margins) fit the integral buffer.
const _: () = assert!(
    crate::config::budget::GRID_MAX_CELLS_X * (4 * ROW_WORDS + 2 * MARGIN_WORDS) <= INTEGRAL_LEN
);

impl<'a> MorphScratch<'a> {
    /// Scratch on the three buffers.
    pub fn new(integral: &'a mut [u32], radius: &'a mut [u16], dilated: &'a mut [u8]) -> Self {
        Self {
            integral,
            radius,
            dilated,
            radius_for: None,
            radii: 0,
            bits_for: None,
        }
    }

    /// The dilation [`dilate_bits`] left as bits for `geom`: `nx` rows of `⌈ny / 32⌉` words,
    /// bit `c % 32` of word `c / 32` of row `r` set when cell `(r, c)` is (bits past `ny`
    /// clear). `None` when the last morphology call was not [`dilate_bits`] on this
    /// geometry, or it wrote the bytes of [`MorphScratch::dilated`] instead.
    pub fn dilated_bits(&self, geom: &GridGeometry) -> Option<&[u32]> {
        if self.bits_for != Some(*geom) {
            return None;
        }
        let plane = geom.nx() * geom.ny().div_ceil(32);
        self.integral.get(plane..2 * plane)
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
/// `geom.nx() × geom.ny()` row-major (0 = free, any other value = occupied; `out` holds 0 or
/// 1). The dilation stays in `scratch.dilated` for the caller (the clustering labels its
/// components).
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
    close_via(geom, element, occupancy, Some(out), scratch, false, false)
}

/// The dilation of [`close`] alone, into `scratch.dilated` (the same image [`close`] leaves
/// there): for a caller that needs the components of the dilated image but not the closed
/// outline, which saves the erosion.
///
/// # Errors
/// [`MorphError::ImageTooSmall`] when an image holds fewer than `geom.len()` cells.
pub fn dilate(
    geom: &GridGeometry,
    element: &Element,
    occupancy: &[u8],
    scratch: &mut MorphScratch<'_>,
) -> Result<(), MorphError> {
    close_via(geom, element, occupancy, None, scratch, false, false)
}

/// [`dilate`], except that on the bitset path the dilation is left only as bits
/// ([`MorphScratch::dilated_bits`]) and `scratch.dilated` is not written: for a caller that
/// labels the components from the bits, which saves unpacking them into bytes. On the
/// summed-area path (too many half-width runs in a row, or no room for the bit planes) the
/// dilation is in `scratch.dilated` as with [`dilate`], and `dilated_bits` gives `None`.
///
/// # Errors
/// [`MorphError::ImageTooSmall`] when an image holds fewer than `geom.len()` cells.
pub fn dilate_bits(
    geom: &GridGeometry,
    element: &Element,
    occupancy: &[u8],
    scratch: &mut MorphScratch<'_>,
) -> Result<(), MorphError> {
    close_via(geom, element, occupancy, None, scratch, false, true)
}

/// [`close`] (the erosion into `out`; without `out` the dilation alone, [`dilate`]), on the
/// summed-area path when `summed` (for comparing the two paths); with `bits_only` and no
/// `out`, a dilation on the bitset path stays in bits ([`dilate_bits`]).
fn close_via(
    geom: &GridGeometry,
    element: &Element,
    occupancy: &[u8],
    out: Option<&mut [u8]>,
    scratch: &mut MorphScratch<'_>,
    summed: bool,
    bits_only: bool,
) -> Result<(), MorphError> {
    scratch.bits_for = None;
    let (nx, ny) = (geom.nx(), geom.ny());
    let n = nx * ny;
    if occupancy.len() < n
        || out.as_ref().is_some_and(|o| o.len() < n)
        || scratch.radius.len() < n
        || scratch.dilated.len() < n
        || scratch.integral.len() < (nx + 1) * (ny + 1)
    {
        return Err(MorphError::ImageTooSmall);
    }
    // The bitset path needs four planes of `nx` rows of `ny / 32` words (one with margins)
    // in `integral`, and a run list per row in `radius`.
    let bits_fit = ny <= ROW_WORDS * 32
        && nx * (4 * ny.div_ceil(32) + 2 * MARGIN_WORDS) <= scratch.integral.len()
        && nx * RUN_SLOT <= scratch.radius.len();
    let runs_wanted = !summed && bits_fit;
    let cached = match scratch.radius_for {
        Some((g, e, l)) => g == *geom && e == *element && (l == Layout::PerCell || runs_wanted),
        None => false,
    };
    if !cached {
        let layout = if runs_wanted {
            radius_runs(geom, element, scratch)
        } else {
            Layout::PerCell
        };
        if layout == Layout::PerCell {
            radius_per_cell(geom, element, &mut scratch.radius[..n]);
        }
        scratch.radius_for = Some((*geom, *element, layout));
    }
    match scratch.radius_for {
        Some((_, _, Layout::Runs)) => {
            let keep_bits = bits_only && out.is_none();
            close_bits(nx, ny, occupancy, out, scratch, keep_bits);
            if keep_bits {
                scratch.bits_for = Some(*geom);
            }
        }
        _ => close_summed(nx, ny, occupancy, out, scratch),
    }
    Ok(())
}

/// Element half-width of every cell into `radius` (row-major).
fn radius_per_cell(geom: &GridGeometry, element: &Element, radius: &mut [u16]) {
    let cell = geom.cell_m();
    for (i, r) in radius.iter_mut().enumerate() {
        let (x, y) = geom.cell_center(i);
        *r = element.radius_cells(libm::sqrtf(x * x + y * y), cell);
    }
}

/// Per row the runs of columns sharing one element half-width, into `scratch.radius`, and
/// the set of half-widths present; [`Layout::PerCell`] when a row has more than
/// [`MAX_RUNS`] runs.
fn radius_runs(geom: &GridGeometry, element: &Element, scratch: &mut MorphScratch<'_>) -> Layout {
    let (nx, ny) = (geom.nx(), geom.ny());
    let cell = geom.cell_m();
    let mut radii = 0u128;
    for r in 0..nx {
        let slot = &mut scratch.radius[r * RUN_SLOT..(r + 1) * RUN_SLOT];
        let mut runs = 0usize;
        let mut last = u16::MAX;
        for c in 0..ny {
            let (x, y) = geom.rc_center(r as f32, c as f32);
            let k = element.radius_cells(libm::sqrtf(x * x + y * y), cell);
            if k != last || runs == 0 {
                if runs == MAX_RUNS {
                    return Layout::PerCell;
                }
                runs += 1;
                last = k;
                slot[2 * runs] = k;
                radii |= 1u128 << k.min(127);
            }
            slot[2 * runs - 1] = (c + 1) as u16;
        }
        slot[0] = runs as u16;
    }
    scratch.radii = radii;
    Layout::Runs
}

/// Bits of the columns of `runs` (one row's run list) whose half-width is `k`, into `row`;
/// false when there are none.
#[inline]
fn mask_row(runs: &[u16], k: u16, row: &mut [u32]) -> bool {
    row.fill(0);
    let mut any = false;
    let mut c0 = 0usize;
    let count = runs[0] as usize;
    for j in 0..count {
        let c1 = runs[1 + 2 * j] as usize;
        if runs[2 + 2 * j] == k {
            set_range(row, c0, c1);
            any = true;
        }
        c0 = c1;
    }
    any
}

/// Set bits `c0..c1` of `row`.
#[inline]
fn set_range(row: &mut [u32], c0: usize, c1: usize) {
    let mut c = c0;
    while c < c1 {
        let (w, b) = (c / 32, c % 32);
        let n = (32 - b).min(c1 - c);
        let m = if n == 32 {
            u32::MAX
        } else {
            ((1u32 << n) - 1) << b
        };
        if let Some(v) = row.get_mut(w) {
            *v |= m;
        }
        c += n;
    }
}

/// The shifts whose one-step dilations (or erosions) compose to the square of half-width
/// `k`: after shifts summing to `r` the window is `[−r, r]`, and a further shift `s ≤ 2r + 1`
/// keeps it whole, so `k ≤ 4` takes two steps (1, then `k − 1`) instead of `k`.
fn shifts(k: usize) -> impl Iterator<Item = u32> {
    let mut r = 0usize;
    core::iter::from_fn(move || {
        if r >= k {
            return None;
        }
        let s = (2 * r + 1).min(k - r).min(31);
        r += s;
        Some(s as u32)
    })
}

/// One horizontal dilation step by `{−s, 0, s}` (`1 ≤ s ≤ 31`, zero outside) of a bitset row.
#[inline]
fn dilate_step(v: &mut [u32], s: u32) {
    let mut prev = 0u32;
    let len = v.len();
    for i in 0..len {
        let cur = v[i];
        let next = if i + 1 < len { v[i + 1] } else { 0 };
        v[i] = cur | (cur << s) | (prev >> (32 - s)) | (cur >> s) | (next << (32 - s));
        prev = cur;
    }
}

/// One horizontal erosion step by `{−s, 0, s}` (`1 ≤ s ≤ 31`, ones outside) of a bitset row.
#[inline]
fn erode_step(v: &mut [u32], s: u32) {
    let mut prev = u32::MAX;
    let len = v.len();
    for i in 0..len {
        let cur = v[i];
        let next = if i + 1 < len { v[i + 1] } else { u32::MAX };
        v[i] = cur & ((cur << s) | (prev >> (32 - s))) & ((cur >> s) | (next << (32 - s)));
        prev = cur;
    }
}

/// Rows and columns (half-open) of the cells with half-width `k`, `None` when there are none.
fn radius_box(runs: &[u16], nx: usize, k: u16) -> Option<(usize, usize, usize, usize)> {
    let (mut r0, mut r1, mut c0, mut c1) = (usize::MAX, 0, usize::MAX, 0);
    for r in 0..nx {
        let rr = &runs[r * RUN_SLOT..(r + 1) * RUN_SLOT];
        let mut start = 0usize;
        for j in 0..rr[0] as usize {
            let end = rr[1 + 2 * j] as usize;
            if rr[2 + 2 * j] == k {
                r0 = r0.min(r);
                r1 = r + 1;
                c0 = c0.min(start);
                c1 = c1.max(end);
            }
            start = end;
        }
    }
    (r0 < r1).then_some((r0, r1, c0, c1))
}

/// Eight 0/1 bytes (little-endian order) of the low eight bits of the index.
const SPREAD: [u64; 256] = {
    let mut t = [0u64; 256];
    let mut b = 0;
    while b < 256 {
        let mut i = 0;
        while i < 8 {
            if b & (1 << i) != 0 {
                t[b] |= 1u64 << (8 * i);
            }
            i += 1;
        }
        b += 1;
    }
    t
};

/// Bitset of a byte image (`nx × ny`, nonzero = set) into `bits` (`nx` rows of `w` words).
fn pack(img: &[u8], nx: usize, ny: usize, w: usize, bits: &mut [u32]) {
    bits[..nx * w].fill(0);
    for (row, brow) in img[..nx * ny]
        .chunks_exact(ny)
        .zip(bits.chunks_exact_mut(w))
    {
        let mut chunks = row.chunks_exact(8);
        let mut c = 0usize;
        for ch in &mut chunks {
            let mut b = [0u8; 8];
            b.copy_from_slice(ch);
            let x = u64::from_le_bytes(b);
            if x != 0 {
                // High bit of every nonzero byte, moved to bit 0 of the byte, then the eight
                // 0/1 bytes gathered into the top byte by one multiply (no carries).
                const LOW7: u64 = 0x7f7f_7f7f_7f7f_7f7f;
                let t = (((x & LOW7) + LOW7) | x) >> 7 & 0x0101_0101_0101_0101;
                let m = (t.wrapping_mul(0x0102_0408_1020_4080) >> 56) as u32;
                brow[c / 32] |= m << (c % 32);
            }
            c += 8;
        }
        for &v in chunks.remainder() {
            if v != 0 {
                brow[c / 32] |= 1 << (c % 32);
            }
            c += 1;
        }
    }
}

/// Byte image (0 / 1) of a bitset, the inverse of [`pack`].
fn unpack(bits: &[u32], nx: usize, ny: usize, w: usize, img: &mut [u8]) {
    for (row, brow) in img[..nx * ny]
        .chunks_exact_mut(ny)
        .zip(bits.chunks_exact(w))
    {
        let mut chunks = row.chunks_exact_mut(8);
        let mut c = 0usize;
        for ch in &mut chunks {
            let b = (brow[c / 32] >> (c % 32)) & 0xff;
            ch.copy_from_slice(&SPREAD[b as usize].to_le_bytes());
            c += 8;
        }
        for v in chunks.into_remainder() {
            *v = ((brow[c / 32] >> (c % 32)) & 1) as u8;
            c += 1;
        }
    }
}

/// Margin words either side of a row of the working plane: at least `2 · 64` columns (the
/// largest half-width is 64), so that every column an iterated step can reach exists.
const MARGIN_WORDS: usize = 5;

/// Load columns `c_lo .. c_hi` (rounded out to whole words; negative or past the row mean
/// outside the image) of `src` (one image row of `w` words, bits past column `ny` ignored)
/// into the working row `ext` (`w + 2 · MARGIN_WORDS` words, image word `i` at
/// `MARGIN_WORDS + i`), outside the image `fill`, and apply the one-step operations of
/// half-width `k` there. Returns the working word range. Each step reads one word either
/// side, so values within `k` columns of the range's ends are not exact: callers ask for
/// `k` columns more than they read.
#[allow(clippy::too_many_arguments)]
fn row_op(
    src: &[u32],
    ny: usize,
    c_lo: isize,
    c_hi: isize,
    fill: u32,
    k: usize,
    ext: &mut [u32],
    erode: bool,
) -> (usize, usize) {
    let w = src.len();
    let mw = MARGIN_WORDS as isize;
    let e0 = (c_lo.div_euclid(32) + mw).max(0) as usize;
    let e1 = ((c_hi + 31).div_euclid(32) + mw).clamp(e0 as isize, ext.len() as isize) as usize;
    let pad = if ny.is_multiple_of(32) {
        0
    } else {
        !((1u32 << (ny % 32)) - 1)
    };
    for (e, v) in ext[e0..e1].iter_mut().enumerate() {
        let i = (e + e0) as isize - mw;
        *v = if i < 0 || i >= w as isize {
            fill
        } else if i as usize == w - 1 {
            (src[w - 1] & !pad) | (fill & pad)
        } else {
            src[i as usize]
        };
    }
    for s in shifts(k) {
        if erode {
            erode_step(&mut ext[e0..e1], s);
        } else {
            dilate_step(&mut ext[e0..e1], s);
        }
    }
    (e0, e1)
}

/// The closing on bitsets, `scratch.radius` holding the run lists (the dilation alone
/// without `out`; with `keep_bits` it is left in bits, not unpacked into `scratch.dilated`).
fn close_bits(
    nx: usize,
    ny: usize,
    occupancy: &[u8],
    out: Option<&mut [u8]>,
    scratch: &mut MorphScratch<'_>,
    keep_bits: bool,
) {
    let w = ny.div_ceil(32);
    let ws = w + 2 * MARGIN_WORDS;
    let mw = MARGIN_WORDS;
    let plane = nx * w;
    let (x, rest) = scratch.integral.split_at_mut(plane);
    let (d, rest) = rest.split_at_mut(plane);
    let (o, rest) = rest.split_at_mut(plane);
    let a = &mut rest[..nx * ws];
    let runs = &scratch.radius[..nx * RUN_SLOT];
    pack(occupancy, nx, ny, w, x);
    d.fill(0);
    let mut m = [0u32; ROW_WORDS];
    let m = &mut m[..w];
    let mut share = [0u32; ROW_WORDS];
    let share = &mut share[..w];
    let radii = scratch.radii;
    // Dilation: each radius's occupied cells, spread by its square. Only the box of the cells
    // of that radius (grown by the radius) is touched: outside it the radius's share is empty.
    for k in 0..=127u16 {
        if radii & (1u128 << k) == 0 {
            continue;
        }
        let Some((b0, b1, c0, c1)) = radius_box(runs, nx, k) else {
            continue;
        };
        let ku = k as usize;
        // Image words the spread reaches (columns c0 − k .. c1 + k).
        let (wa, wb) = (c0.saturating_sub(ku) / 32, ((c1 + ku).min(ny) - 1) / 32 + 1);
        let (lo, hi) = (c0 as isize - 2 * ku as isize, (c1 + 2 * ku) as isize);
        let (mut r0, mut r1) = (usize::MAX, 0usize);
        for r in b0..b1 {
            let aa = &mut a[r * ws..(r + 1) * ws];
            let mut any = 0u32;
            if mask_row(&runs[r * RUN_SLOT..(r + 1) * RUN_SLOT], k, m) {
                for ((sv, xv), mv) in share.iter_mut().zip(&x[r * w..(r + 1) * w]).zip(m.iter()) {
                    *sv = xv & mv;
                    any |= *sv;
                }
            }
            if any != 0 {
                r0 = r0.min(r);
                r1 = r;
                row_op(share, ny, lo, hi, 0, ku, aa, false);
            } else {
                aa[mw + wa..mw + wb].fill(0);
            }
        }
        if r0 > r1 {
            continue;
        }
        for r in r0.saturating_sub(ku)..=(r1 + ku).min(nx - 1) {
            let (s0, s1) = (r.saturating_sub(ku).max(r0), (r + ku).min(r1));
            let dd = &mut d[r * w + wa..r * w + wb];
            for s in s0..=s1 {
                let src = &a[s * ws + mw + wa..s * ws + mw + wb];
                for (dv, av) in dd.iter_mut().zip(src) {
                    *dv |= av;
                }
            }
        }
    }
    if !ny.is_multiple_of(32) {
        let keep = (1u32 << (ny % 32)) - 1;
        for dd in d.chunks_exact_mut(w) {
            dd[w - 1] &= keep;
        }
    }
    if keep_bits {
        return; // the dilation stays in `d`, plane 2 of `integral` (`dilated_bits`)
    }
    unpack(d, nx, ny, w, scratch.dilated);
    let Some(out) = out else {
        return;
    };
    o.fill(0);
    // Erosion: a cell of radius k stays when its square (outside the image counts as set)
    // is all set in the dilation.
    for k in 0..=127u16 {
        if radii & (1u128 << k) == 0 {
            continue;
        }
        let Some((r0, r1, c0, c1)) = radius_box(runs, nx, k) else {
            continue;
        };
        let ku = k as usize;
        // Output words: the box's columns.
        let (oa, ob) = (c0 / 32, (c1 - 1) / 32 + 1);
        let (lo, hi) = (c0 as isize - ku as isize, (c1 + ku) as isize);
        let (h0, h1) = (r0.saturating_sub(ku), (r1 - 1 + ku).min(nx - 1));
        for r in h0..=h1 {
            let aa = &mut a[r * ws..(r + 1) * ws];
            row_op(&d[r * w..(r + 1) * w], ny, lo, hi, u32::MAX, ku, aa, true);
        }
        for r in r0..r1 {
            if !mask_row(&runs[r * RUN_SLOT..(r + 1) * RUN_SLOT], k, m) {
                continue;
            }
            let (s0, s1) = (r.saturating_sub(ku), (r + ku).min(nx - 1));
            let mut acc = [u32::MAX; ROW_WORDS];
            let acc = &mut acc[oa..ob];
            for s in s0..=s1 {
                let src = &a[s * ws + mw + oa..s * ws + mw + ob];
                for (cv, av) in acc.iter_mut().zip(src) {
                    *cv &= av;
                }
            }
            let oo = &mut o[r * w + oa..r * w + ob];
            let dd = &d[r * w + oa..r * w + ob];
            for ((ov, cv), (mv, dv)) in oo.iter_mut().zip(acc.iter()).zip(m[oa..ob].iter().zip(dd))
            {
                *ov |= cv & mv & dv;
            }
        }
    }
    unpack(o, nx, ny, w, out);
}

/// The closing through a difference array and a summed-area table, `scratch.radius` holding
/// the half-width of every cell (the dilation alone without `out`).
fn close_summed(
    nx: usize,
    ny: usize,
    occupancy: &[u8],
    out: Option<&mut [u8]>,
    scratch: &mut MorphScratch<'_>,
) {
    let n = nx * ny;
    let w = ny + 1;
    let MorphScratch {
        integral,
        radius,
        dilated,
        ..
    } = scratch;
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
    let Some(out) = out else {
        return;
    };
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

    /// Deterministic pseudo-random image of roughly `percent` % occupied cells.
    fn random_image(n: usize, percent: u32, seed: u64) -> Vec<u8> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                // Nonzero values other than 1 count as occupied too.
                if ((s >> 33) % 100) < percent as u64 {
                    1 + ((s >> 20) % 3) as u8
                } else {
                    0
                }
            })
            .collect()
    }

    #[test]
    fn bitset_path_equals_the_summed_area_path() {
        let rois = [
            (0.0f32, 20.0, -10.0, 10.0),
            (-22.0, 22.0, -22.0, 22.0),
            (-1.05, 2.3, -0.35, 3.07),
            (5.0, 5.3, -4.0, 4.0),
            (0.0, 30.0, 0.0, 0.1),
            (0.0, 0.2, -3.3, 3.3),
        ];
        let elements = [
            Element::ADAPTIVE,
            Element::TRADITIONAL,
            Element::Fixed { edge_m: 0.05 },
            Element::Fixed { edge_m: 1.9 },
            Element::Fixed { edge_m: 6.6 },
            Element::DepthAdaptive {
                near_m: 0.2,
                slope: 0.15,
                min_m: 0.1,
                max_m: 12.9,
            },
            Element::DepthAdaptive {
                near_m: 1.5,
                slope: -0.05,
                min_m: 0.1,
                max_m: 2.0,
            },
        ];
        let mut bufs = Bufs::new();
        let mut bufs_ref = Bufs::new();
        let mut bufs_dilate = Bufs::new();
        let mut seed = 1u64;
        let mut bits_seen = 0;
        for (x_min, x_max, y_min, y_max) in rois {
            let roi = Roi {
                x_min,
                x_max,
                y_min,
                y_max,
                ..Roi::default()
            };
            let g = GridGeometry::new(roi, 0.1, 0.1).unwrap();
            let n = g.len();
            for e in elements {
                for percent in [0u32, 2, 15, 60, 100] {
                    seed += 1;
                    let occ = random_image(n, percent, seed);
                    let mut out = std::vec![0xa5u8; n];
                    let mut want = std::vec![0x5au8; n];
                    let mut st = bufs.scratch();
                    close(&g, &e, &occ, &mut out, &mut st).unwrap();
                    let mut st_ref = bufs_ref.scratch();
                    close_via(&g, &e, &occ, Some(&mut want), &mut st_ref, true, false).unwrap();
                    let first = |a: &[u8], b: &[u8]| a.iter().zip(b).position(|(x, y)| x != y);
                    assert_eq!(
                        first(&st.dilated[..n], &st_ref.dilated[..n]),
                        None,
                        "dilated, {roi:?} {e:?} {percent} %, {} x {}",
                        g.nx(),
                        g.ny()
                    );
                    assert_eq!(
                        first(&out, &want),
                        None,
                        "closed, {roi:?} {e:?} {percent} %, {} x {}",
                        g.nx(),
                        g.ny()
                    );
                    assert!(occ.iter().zip(&out).all(|(a, b)| *a == 0 || *b == 1));
                    // The dilation alone leaves the same dilated image, on both paths.
                    for summed in [false, true] {
                        let mut st_d = bufs_dilate.scratch();
                        st_d.dilated[..n].fill(0x33);
                        close_via(&g, &e, &occ, None, &mut st_d, summed, false).unwrap();
                        assert_eq!(
                            first(&st_d.dilated[..n], &st_ref.dilated[..n]),
                            None,
                            "dilate (summed {summed}), {roi:?} {e:?} {percent} %"
                        );
                    }
                    // `dilate_bits` leaves the same dilation as bits, and no bytes, where the
                    // bitset path runs; elsewhere the bytes, as `dilate`.
                    let mut st_b = bufs_dilate.scratch();
                    st_b.dilated[..n].fill(0x33);
                    dilate_bits(&g, &e, &occ, &mut st_b).unwrap();
                    let w = g.ny().div_ceil(32);
                    let mut packed = std::vec![0u32; g.nx() * w];
                    pack(&st_ref.dilated[..n], g.nx(), g.ny(), w, &mut packed);
                    match st_b.dilated_bits(&g) {
                        Some(bits) => {
                            assert_eq!(bits, &packed[..], "dilate_bits, {roi:?} {e:?} {percent} %");
                            assert!(st_b.dilated[..n].iter().all(|&v| v == 0x33));
                            bits_seen += 1;
                        }
                        None => assert_eq!(first(&st_b.dilated[..n], &st_ref.dilated[..n]), None),
                    }
                    // Any other call forgets them.
                    dilate(&g, &e, &occ, &mut st_b).unwrap();
                    assert!(st_b.dilated_bits(&g).is_none());
                }
            }
        }
        assert!(bits_seen > 0, "the bitset path never ran");
    }

    #[test]
    fn many_radius_runs_fall_back_to_the_summed_area_path() {
        let roi = Roi {
            x_min: 0.0,
            x_max: 4.0,
            y_min: -4.0,
            y_max: 4.0,
            ..Roi::default()
        };
        let g = GridGeometry::new(roi, 0.02, 0.1).unwrap();
        // The half-width changes every few cells along a row: 129 runs in the first row.
        let e = Element::DepthAdaptive {
            near_m: 0.0,
            slope: 1.0,
            min_m: 0.0,
            max_m: 10.0,
        };
        let n = g.len();
        let occ = random_image(n, 3, 7);
        let mut bufs = Bufs::new();
        let mut st = bufs.scratch();
        let mut out = std::vec![0xa5u8; n];
        close(&g, &e, &occ, &mut out, &mut st).unwrap();
        assert_eq!(st.radius_for.map(|k| k.2), Some(Layout::PerCell));
        let mut bufs_ref = Bufs::new();
        let mut st_ref = bufs_ref.scratch();
        let mut want = std::vec![0x5au8; n];
        close_via(&g, &e, &occ, Some(&mut want), &mut st_ref, true, false).unwrap();
        assert_eq!(out, want);
        // The default element on the same geometry runs on bitsets.
        close(&g, &Element::ADAPTIVE, &occ, &mut out, &mut st).unwrap();
        assert_eq!(st.radius_for.map(|k| k.2), Some(Layout::Runs));
    }

    #[test]
    fn buffers_of_exactly_the_cell_count_are_enough() {
        // A narrow grid: nx · ny cells hold fewer entries than the per-row run lists.
        let roi = Roi {
            x_min: 0.0,
            x_max: 20.0,
            y_min: 0.0,
            y_max: 0.3,
            ..Roi::default()
        };
        let g = GridGeometry::new(roi, 0.1, 0.1).unwrap();
        let n = g.len();
        let occ = random_image(n, 30, 3);
        let (mut i, mut r, mut d) = (
            std::vec![0u32; INTEGRAL_LEN],
            std::vec![0u16; n],
            std::vec![0u8; n],
        );
        let mut st = MorphScratch::new(&mut i, &mut r, &mut d);
        let mut out = std::vec![0xa5u8; n];
        close(&g, &Element::ADAPTIVE, &occ, &mut out, &mut st).unwrap();
        assert_eq!(st.radius_for.map(|k| k.2), Some(Layout::PerCell));
        let mut bufs = Bufs::new();
        let mut want = std::vec![0x5au8; n];
        close(&g, &Element::ADAPTIVE, &occ, &mut want, &mut bufs.scratch()).unwrap();
        assert_eq!(out, want);
    }

    #[test]
    fn pack_and_unpack_are_inverse() {
        for ny in [1usize, 7, 8, 9, 31, 32, 33, 64, 65, 440] {
            let nx = 3;
            let img = random_image(nx * ny, 40, ny as u64);
            let w = ny.div_ceil(32);
            let mut bits = std::vec![0xffff_ffffu32; nx * w];
            pack(&img, nx, ny, w, &mut bits);
            let mut back = std::vec![9u8; nx * ny];
            unpack(&bits, nx, ny, w, &mut back);
            let want: Vec<u8> = img.iter().map(|v| (*v != 0) as u8).collect();
            assert_eq!(back, want, "ny {ny}");
        }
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
