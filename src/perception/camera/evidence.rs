//! Camera evidence about one obstacle (paper 001 §3), measured on an image patch:
//! - [`sv_ratio`]: the saturation / value ratio of Fig. 3 — water reflecting the sky is bright
//!   and unsaturated (low S/V), terrain around it saturated;
//! - [`glcm_contrast`]: grey-level co-occurrence contrast — water is smooth, foliage rough;
//! - [`chain_code_curvature`]: the curvature of the outline's Freeman chain code — a shrub's
//!   outline is sawtooth (large turns everywhere), a trunk's edges are near-parallel lines.
//!
//! [`box_rect`] finds an obstacle box's patch in the image. The features are plain numbers;
//! `fusion::camera` turns them into mass functions.
//! Promises: no allocation (fixed 16 × 16 co-occurrence table, chain traced on the fly), no
//! panic on any rectangle (clipped to the image), deterministic.

use super::registration::Camera;
use super::traversable::RgbImage;

/// An image rectangle (clipped to the image by every function).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rect {
    /// Left column.
    pub x: usize,
    /// Top row.
    pub y: usize,
    /// Width (pixels).
    pub w: usize,
    /// Height (pixels).
    pub h: usize,
}

impl Rect {
    /// The rectangle clipped to a `width × height` image: `(x0, y0, x1, y1)`, half-open.
    pub fn clip(&self, width: usize, height: usize) -> (usize, usize, usize, usize) {
        let x0 = self.x.min(width);
        let y0 = self.y.min(height);
        let x1 = self.x.saturating_add(self.w).min(width);
        let y1 = self.y.saturating_add(self.h).min(height);
        (x0, y0, x1, y1)
    }
}

/// Saturation / value statistics of a patch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SvStats {
    /// Pixels measured.
    pub pixels: u32,
    /// Mean HSV saturation `(max − min) / max` (0–1).
    pub saturation: f32,
    /// Mean HSV value `max / 255` (0–1).
    pub value: f32,
    /// Mean saturation over mean value (the slope of Fig. 3(b)'s separating ray).
    pub ratio: f32,
    /// Share of pixels whose own `S / V` is below `ray` (the water side of the ray).
    pub below_ray: f32,
}

/// Saturation / value statistics of `rect`; `None` for an empty rectangle. `ray` is the slope
/// of the separating ray (`S = ray · V`); pixels with `V = 0` count as not below it.
pub fn sv_ratio(img: &RgbImage<'_>, rect: Rect, ray: f32) -> Option<SvStats> {
    sv_stats(img, rect, ray, |_| true)
}

/// [`sv_ratio`] over the pixels of `rect` whose `mask` entry (`width × height` of `img`) is
/// non-zero — the object's own pixels, not the background its bounding rectangle takes in;
/// `None` when none is set or `mask` is too short.
pub fn sv_ratio_masked(img: &RgbImage<'_>, rect: Rect, mask: &[u8], ray: f32) -> Option<SvStats> {
    if mask.len() < img.width() * img.height() {
        return None;
    }
    sv_stats(img, rect, ray, |i| mask[i] != 0)
}

/// The statistics of [`sv_ratio`] over the pixels of `rect` (by index) that `keep` accepts.
fn sv_stats(
    img: &RgbImage<'_>,
    rect: Rect,
    ray: f32,
    keep: impl Fn(usize) -> bool,
) -> Option<SvStats> {
    let w = img.width();
    let (x0, y0, x1, y1) = rect.clip(w, img.height());
    let (mut ss, mut vs, mut below, mut n) = (0.0f64, 0.0f64, 0u32, 0u32);
    for y in y0..y1 {
        for x in x0..x1 {
            let i = y * w + x;
            if !keep(i) {
                continue;
            }
            let [r, g, b] = img.px(i);
            let mx = r.max(g).max(b) as f32;
            let mn = r.min(g).min(b) as f32;
            let s = if mx > 0.0 { (mx - mn) / mx } else { 0.0 };
            let v = mx / 255.0;
            ss += s as f64;
            vs += v as f64;
            if v > 0.0 && s < ray * v {
                below += 1;
            }
            n += 1;
        }
    }
    if n == 0 {
        return None;
    }
    let (s, v) = ((ss / n as f64) as f32, (vs / n as f64) as f32);
    Some(SvStats {
        pixels: n,
        saturation: s,
        value: v,
        ratio: if v > 0.0 { s / v } else { f32::INFINITY },
        below_ray: below as f32 / n as f32,
    })
}

/// Grey levels of the co-occurrence table.
pub const GLCM_LEVELS: usize = 16;

/// Grey-level co-occurrence contrast `Σ (i − j)² p(i, j)` of `rect` over the right and down
/// neighbours, grey `(R + G + B) / 3` quantised to [`GLCM_LEVELS`] levels (contrast in
/// squared levels, 0 for a flat patch, up to 225). `None` below 2 × 2 pixels.
pub fn glcm_contrast(img: &RgbImage<'_>, rect: Rect) -> Option<f32> {
    glcm_stats(img, rect, None).map(|g| g.contrast)
}

/// Co-occurrence contrast and the number of neighbour pairs it was measured on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GlcmStats {
    /// Contrast in squared grey levels (see [`glcm_contrast`]).
    pub contrast: f32,
    /// Neighbour pairs counted.
    pub pairs: u32,
}

/// [`glcm_contrast`] with its pair count; with `mask` (`width × height` of `img`), only the
/// pairs whose two pixels are both set count — the texture of the object's own surface, not
/// the step between the object and the background its bounding rectangle takes in (on a
/// patch a few pixels across that step is most of the pairs). `None` when no pair counts or
/// `mask` is too short.
pub fn glcm_stats(img: &RgbImage<'_>, rect: Rect, mask: Option<&[u8]>) -> Option<GlcmStats> {
    let w = img.width();
    if mask.is_some_and(|m| m.len() < w * img.height()) {
        return None;
    }
    let (x0, y0, x1, y1) = rect.clip(w, img.height());
    if x1 < x0 + 2 || y1 < y0 + 2 {
        return None;
    }
    let on = |i: usize| mask.is_none_or(|m| m[i] != 0);
    let grey = |i: usize| {
        let [r, g, b] = img.px(i);
        ((r as usize + g as usize + b as usize) / 3 * GLCM_LEVELS / 256).min(GLCM_LEVELS - 1)
    };
    let mut table = [[0u32; GLCM_LEVELS]; GLCM_LEVELS];
    let mut pairs = 0u32;
    for y in y0..y1 {
        for x in x0..x1 {
            let i = y * w + x;
            if !on(i) {
                continue;
            }
            let a = grey(i);
            if x + 1 < x1 && on(i + 1) {
                table[a][grey(i + 1)] += 1;
                pairs += 1;
            }
            if y + 1 < y1 && on(i + w) {
                table[a][grey(i + w)] += 1;
                pairs += 1;
            }
        }
    }
    if pairs == 0 {
        return None;
    }
    let mut c = 0.0f64;
    for (i, row) in table.iter().enumerate() {
        for (j, &k) in row.iter().enumerate() {
            let d = i as f64 - j as f64;
            c += d * d * k as f64;
        }
    }
    Some(GlcmStats {
        contrast: (c / f64::from(pairs)) as f32,
        pairs,
    })
}

/// Outline statistics from the Freeman chain code.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Curvature {
    /// Chain length (boundary steps traced).
    pub steps: u32,
    /// Mean absolute turn between directions `k` steps apart, in units of 45°, over the
    /// chain (0 for a straight line, about 2 for a sawtooth).
    pub mean_turn: f32,
    /// Share of steps whose direction is within 45° of the outline's dominant axis or its
    /// opposite (near-parallel edges: a trunk's two sides).
    pub parallel_share: f32,
    /// Mean turn above the least any closed outline must turn: traced once around, the
    /// direction turns through 360° = 8 units, so the turns between directions 2 steps apart
    /// sum to at least 16 units whatever the shape. `mean_turn` of a small convex blob is
    /// mostly that minimum (16 / steps: 1.6 for a 10-step outline), which is no sign of a
    /// ragged edge; `(Σ turn − 16) / turns` (≥ 0) is what the outline turns beyond it.
    pub excess_turn: f32,
}

/// Most boundary steps traced (a longer outline is cut, the statistics use the part traced).
pub const MAX_CHAIN: usize = 8192;

/// Chain-code curvature of the outline of the binary `mask` (`width × height`, non-zero =
/// object) in `rect`: Moore-neighbour tracing of the outer boundary of the first object pixel
/// in raster order, turns measured between directions `k` steps apart (k = 2 smooths the
/// pixel staircase of a straight edge). `None` when the rectangle holds no object pixel or
/// the outline is shorter than 8 steps.
pub fn chain_code_curvature(
    mask: &[u8],
    width: usize,
    height: usize,
    rect: Rect,
) -> Option<Curvature> {
    if mask.len() < width.saturating_mul(height) {
        return None;
    }
    let (x0, y0, x1, y1) = rect.clip(width, height);
    let on = |x: i64, y: i64| {
        x >= x0 as i64
            && y >= y0 as i64
            && x < x1 as i64
            && y < y1 as i64
            && mask[y as usize * width + x as usize] != 0
    };
    let start = (y0..y1)
        .flat_map(|y| (x0..x1).map(move |x| (x, y)))
        .find(|&(x, y)| on(x as i64, y as i64))?;
    // Freeman directions 0 = east, counter-clockwise in image coordinates (y down: 2 = north).
    const D: [(i64, i64); 8] = [
        (1, 0),
        (1, -1),
        (0, -1),
        (-1, -1),
        (-1, 0),
        (-1, 1),
        (0, 1),
        (1, 1),
    ];
    let (sx, sy) = (start.0 as i64, start.1 as i64);
    let (mut cx, mut cy) = (sx, sy);
    // Entering from the west (the pixel left of the first raster pixel is background).
    let mut dir = 0usize;
    let mut hist = [0u32; 8];
    let mut window = [0u8; 2];
    let (mut steps, mut turns, mut sum_turn) = (0u32, 0u32, 0u64);
    let mut first_dirs = [0u8; 2];
    for _ in 0..MAX_CHAIN {
        // Search the 8 neighbours counter-clockwise... starting from the back-left of `dir`.
        let mut found = None;
        for k in 0..8 {
            let d = (dir + 6 + k) % 8; // start 90° to the right of the last direction
            let (nx, ny) = (cx + D[d].0, cy + D[d].1);
            if on(nx, ny) {
                found = Some(d);
                break;
            }
        }
        let Some(d) = found else { break }; // a single isolated pixel
        hist[d] += 1;
        if steps >= 2 {
            let t = (d as i32 - window[0] as i32).rem_euclid(8);
            let t = if t > 4 { 8 - t } else { t };
            sum_turn += t as u64;
            turns += 1;
        } else {
            first_dirs[steps as usize] = d as u8;
        }
        window = [window[1], d as u8];
        steps += 1;
        cx += D[d].0;
        cy += D[d].1;
        dir = d;
        if cx == sx && cy == sy && steps > 2 {
            break;
        }
    }
    // Close the loop: turns from the last two directions to the first two.
    for (i, &fd) in first_dirs.iter().enumerate() {
        if steps >= 4 && i < 2 {
            let t = (fd as i32 - window[i] as i32).rem_euclid(8);
            let t = if t > 4 { 8 - t } else { t };
            sum_turn += t as u64;
            turns += 1;
        }
    }
    if steps < 8 || turns == 0 {
        return None;
    }
    // Dominant axis: the direction pair (d, d + 4) with most steps, ±1 neighbour directions.
    let mut best = 0u32;
    for d in 0..4 {
        let axis = |k: usize| hist[k % 8] + hist[(k + 4) % 8];
        let n = axis(d) + axis(d + 1) / 2 + axis(d + 7) / 2;
        best = best.max(n);
    }
    Some(Curvature {
        steps,
        mean_turn: sum_turn as f32 / turns as f32,
        parallel_share: (best as f32 / steps as f32).min(1.0),
        excess_turn: sum_turn.saturating_sub(16) as f32 / turns as f32,
    })
}

/// Object pixels of `rect` by a two-means colour split: one mean seeded from the
/// rectangle's central half (the object), one from its one-pixel border (the background a
/// box's bounding rectangle always takes in), two assignment rounds; a pixel nearer the
/// object mean is the object. Writes 1 (object) or 0 into `mask` (`width × height` of `img`,
/// row-major) inside the clipped rectangle only; returns the object pixels (0 when `mask` is
/// too short or the rectangle is empty). Needs no training and no threshold.
pub fn object_mask(img: &RgbImage<'_>, rect: Rect, mask: &mut [u8]) -> u32 {
    let (w, h) = (img.width(), img.height());
    if mask.len() < w * h {
        return 0;
    }
    let (x0, y0, x1, y1) = rect.clip(w, h);
    if x1 <= x0 || y1 <= y0 {
        return 0;
    }
    let px = |x: usize, y: usize| img.px(y * w + x).map(f32::from);
    let (cw, ch) = (x1 - x0, y1 - y0);
    let (mut obj, mut bg) = ([0.0f32; 4], [0.0f32; 4]);
    for y in y0..y1 {
        for x in x0..x1 {
            let border = x == x0 || y == y0 || x + 1 == x1 || y + 1 == y1;
            let (dx, dy) = (x - x0, y - y0);
            let central = dx * 4 >= cw && dx * 4 < cw * 3 && dy * 4 >= ch && dy * 4 < ch * 3;
            let acc = if border {
                &mut bg
            } else if central {
                &mut obj
            } else {
                continue;
            };
            let p = px(x, y);
            for k in 0..3 {
                acc[k] += p[k];
            }
            acc[3] += 1.0;
        }
    }
    let mean = |a: &[f32; 4]| {
        let n = a[3].max(1.0);
        [a[0] / n, a[1] / n, a[2] / n]
    };
    let (mut mo, mut mb) = (mean(&obj), mean(&bg));
    let d2 = |p: [f32; 3], m: [f32; 3]| {
        (p[0] - m[0]) * (p[0] - m[0])
            + (p[1] - m[1]) * (p[1] - m[1])
            + (p[2] - m[2]) * (p[2] - m[2])
    };
    let mut count = 0;
    for round in 0..2 {
        let (mut so, mut sb) = ([0.0f32; 4], [0.0f32; 4]);
        count = 0;
        for y in y0..y1 {
            for x in x0..x1 {
                let p = px(x, y);
                let is_obj = d2(p, mo) < d2(p, mb);
                if round == 1 {
                    mask[y * w + x] = u8::from(is_obj);
                    count += u32::from(is_obj);
                }
                let acc = if is_obj { &mut so } else { &mut sb };
                for k in 0..3 {
                    acc[k] += p[k];
                }
                acc[3] += 1.0;
            }
        }
        if so[3] > 0.0 {
            mo = mean(&so);
        }
        if sb[3] > 0.0 {
            mb = mean(&sb);
        }
    }
    count
}

/// The image rectangle an obstacle box covers: the eight corners of the box (centre `c`,
/// length along `yaw`, width, height, sensor frame) projected, their bounding rectangle
/// clipped to the image. `None` when a corner is behind the camera or the box misses the
/// image.
pub fn box_rect(camera: &Camera, c: [f32; 3], size: [f32; 3], yaw: f32) -> Option<Rect> {
    let (s, co) = (libm::sinf(yaw), libm::cosf(yaw));
    let (mut u0, mut v0, mut u1, mut v1) = (
        f32::INFINITY,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NEG_INFINITY,
    );
    for k in 0..8 {
        let dx = if k & 1 == 0 { -0.5 } else { 0.5 } * size[0];
        let dy = if k & 2 == 0 { -0.5 } else { 0.5 } * size[1];
        let dz = if k & 4 == 0 { -0.5 } else { 0.5 } * size[2];
        let p = [c[0] + co * dx - s * dy, c[1] + s * dx + co * dy, c[2] + dz];
        let q = camera.project(p)?;
        u0 = u0.min(q.u);
        v0 = v0.min(q.v);
        u1 = u1.max(q.u);
        v1 = v1.max(q.v);
    }
    let (w, h) = (camera.width() as f32, camera.height() as f32);
    let (x0, y0) = (libm::floorf(u0.max(0.0)), libm::floorf(v0.max(0.0)));
    let (x1, y1) = (libm::ceilf(u1.min(w)), libm::ceilf(v1.min(h)));
    if !(x1 > x0 && y1 > y0) || x0 >= w || y0 >= h {
        return None;
    }
    Some(Rect {
        x: x0 as usize,
        y: y0 as usize,
        w: (x1 - x0) as usize,
        h: (y1 - y0) as usize,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    extern crate std;
    use std::vec;
    use std::vec::Vec;

    fn patch(w: usize, h: usize, f: impl Fn(usize, usize) -> [u8; 3]) -> Vec<u8> {
        let mut v = vec![0u8; w * h * 3];
        for y in 0..h {
            for x in 0..w {
                v[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&f(x, y));
            }
        }
        v
    }

    #[test]
    fn object_mask_finds_a_disc_and_masked_sv_ignores_the_background() {
        // A 20 × 20 rectangle: a bright unsaturated disc (r = 6) on saturated soil.
        let rgb = patch(20, 20, |x, y| {
            let (dx, dy) = (x as i32 - 10, y as i32 - 10);
            if dx * dx + dy * dy <= 36 {
                [200, 205, 215]
            } else {
                [120, 90, 40]
            }
        });
        let img = RgbImage::new(&rgb, 20, 20).unwrap();
        let all = Rect {
            x: 0,
            y: 0,
            w: 20,
            h: 20,
        };
        let mut mask = vec![0xa5u8; 400];
        let n = object_mask(&img, all, &mut mask);
        let disc = (0..400usize)
            .filter(|i| {
                let (dx, dy) = ((i % 20) as i32 - 10, (i / 20) as i32 - 10);
                dx * dx + dy * dy <= 36
            })
            .count();
        assert_eq!(n as usize, disc);
        assert_eq!(mask[10 * 20 + 10], 1);
        assert_eq!(mask[0], 0);
        assert!(mask.iter().all(|&m| m <= 1), "every pixel written");
        // Over the mask only: the disc's own S/V; over the rectangle: mixed with the soil.
        let m = sv_ratio_masked(&img, all, &mask, 0.5).unwrap();
        let r = sv_ratio(&img, all, 0.5).unwrap();
        assert_eq!(m.pixels as usize, disc);
        assert!(m.ratio < 0.15 && r.ratio > 0.4, "{m:?} {r:?}");
        // A short mask, an empty rectangle: nothing measured, nothing written.
        assert_eq!(object_mask(&img, all, &mut [0u8; 10]), 0);
        assert!(sv_ratio_masked(&img, all, &[0u8; 10], 0.5).is_none());
        assert!(sv_ratio_masked(&img, all, &[0u8; 400], 0.5).is_none());
    }

    #[test]
    fn an_obstacle_box_covers_its_pixels() {
        // f = 100, principal point (50, 40), level camera 1.5 m up (hand-computable).
        let cam = Camera::from_mount(100.0, 100.0, 50.0, 40.0, [0.0, 0.0, 1.5], [0.0; 3], 100, 80)
            .unwrap();
        // A 1 m cube 10 m ahead standing on the ground: near face at x = 9.5 spans
        // u = 50 ± 100·0.5/9.5, v from 40 + 100·0.5/9.5 (top, z = 1) to 40 + 100·1.5/9.5.
        let r = box_rect(&cam, [10.0, 0.0, 0.5], [1.0, 1.0, 1.0], 0.0).unwrap();
        let e = 100.0 * 0.5 / 9.5;
        assert_eq!(r.x, libm::floorf(50.0 - e) as usize);
        assert_eq!(r.x + r.w, libm::ceilf(50.0 + e) as usize);
        assert_eq!(r.y, libm::floorf(40.0 + 100.0 * 0.5 / 10.5) as usize);
        assert_eq!(r.y + r.h, libm::ceilf(40.0 + 150.0 / 9.5) as usize);
        // Behind the camera, or far off to the side: no rectangle.
        assert!(box_rect(&cam, [-5.0, 0.0, 0.5], [1.0; 3], 0.0).is_none());
        assert!(box_rect(&cam, [10.0, 40.0, 0.5], [1.0; 3], 0.0).is_none());
    }

    #[test]
    fn water_is_bright_and_unsaturated() {
        // Sky-reflecting water: light grey-blue; terrain: saturated brown-green.
        let water = patch(20, 20, |x, y| {
            [170 + (x % 3) as u8, 180 + (y % 2) as u8, 200]
        });
        let soil = patch(20, 20, |x, _| [120, 90 + (x % 4) as u8, 40]);
        let all = Rect {
            x: 0,
            y: 0,
            w: 20,
            h: 20,
        };
        let w = sv_ratio(&RgbImage::new(&water, 20, 20).unwrap(), all, 0.5).unwrap();
        let s = sv_ratio(&RgbImage::new(&soil, 20, 20).unwrap(), all, 0.5).unwrap();
        assert!(w.ratio < 0.3 && s.ratio > 1.0, "{w:?} {s:?}");
        assert!(w.below_ray > 0.99 && s.below_ray < 0.01);
        assert_eq!(w.pixels, 400);
        // A rectangle outside the image: nothing measured.
        let img = RgbImage::new(&water, 20, 20).unwrap();
        assert!(sv_ratio(
            &img,
            Rect {
                x: 30,
                y: 0,
                w: 5,
                h: 5
            },
            0.5
        )
        .is_none());
        // Black: V = 0 is not water.
        let black = patch(4, 4, |_, _| [0, 0, 0]);
        let b = sv_ratio(
            &RgbImage::new(&black, 4, 4).unwrap(),
            Rect {
                x: 0,
                y: 0,
                w: 4,
                h: 4,
            },
            0.5,
        )
        .unwrap();
        assert_eq!(b.below_ray, 0.0);
    }

    #[test]
    fn glcm_contrast_separates_smooth_from_rough() {
        let smooth = patch(16, 16, |_, _| [100, 100, 100]);
        // Checkerboard of levels 0 and 15: every neighbour pair differs by 15 levels.
        let rough = patch(
            16,
            16,
            |x, y| if (x + y) % 2 == 0 { [0; 3] } else { [255; 3] },
        );
        let all = Rect {
            x: 0,
            y: 0,
            w: 16,
            h: 16,
        };
        assert_eq!(
            glcm_contrast(&RgbImage::new(&smooth, 16, 16).unwrap(), all),
            Some(0.0)
        );
        assert_eq!(
            glcm_contrast(&RgbImage::new(&rough, 16, 16).unwrap(), all),
            Some(225.0)
        );
        assert!(glcm_contrast(
            &RgbImage::new(&rough, 16, 16).unwrap(),
            Rect {
                x: 15,
                y: 0,
                w: 5,
                h: 5
            }
        )
        .is_none());
    }

    #[test]
    fn masked_contrast_ignores_the_object_background_step() {
        // A flat grey square (levels 6) on a white background (level 15), 12 x 12 in 16 x 16.
        let img = patch(16, 16, |x, y| {
            if (2..14).contains(&x) && (2..14).contains(&y) {
                [100; 3]
            } else {
                [255; 3]
            }
        });
        let img = RgbImage::new(&img, 16, 16).unwrap();
        let mask: Vec<u8> = (0..256)
            .map(|i| u8::from((2..14).contains(&(i % 16)) && (2..14).contains(&(i / 16))))
            .collect();
        let all = Rect {
            x: 0,
            y: 0,
            w: 16,
            h: 16,
        };
        let whole = glcm_stats(&img, all, None).unwrap();
        assert_eq!(whole.pairs, 2 * 16 * 15);
        // 48 pairs straddle the square's edge, each (15 - 6)² = 81.
        assert!(
            (whole.contrast - 48.0 * 81.0 / 480.0).abs() < 1e-4,
            "{whole:?}"
        );
        let own = glcm_stats(&img, all, Some(&mask)).unwrap();
        assert_eq!(
            own,
            GlcmStats {
                contrast: 0.0,
                pairs: 2 * 12 * 11
            }
        );
        assert!(glcm_stats(&img, all, Some(&[0u8; 256])).is_none());
        assert!(glcm_stats(&img, all, Some(&[1u8; 10])).is_none());
    }

    #[test]
    fn excess_turn_of_a_small_convex_blob_is_small() {
        // A 4 x 3 block: its 10-step outline turns only at corners, yet its mean turn is
        // 16 / 10 or so; the excess over the closed-outline minimum is 0.
        let (w, h) = (8, 8);
        let all = Rect { x: 0, y: 0, w, h };
        let block = draw(w, h, |x, y| (2..6).contains(&x) && (2..5).contains(&y));
        let c = chain_code_curvature(&block, w, h, all).unwrap();
        assert_eq!(c.steps, 10, "{c:?}");
        assert!(c.mean_turn >= 1.5, "{c:?}");
        assert_eq!(c.excess_turn, 0.0, "{c:?}");
    }

    fn draw(w: usize, h: usize, f: impl Fn(usize, usize) -> bool) -> Vec<u8> {
        (0..w * h).map(|i| f(i % w, i / w) as u8).collect()
    }

    #[test]
    fn trunk_outline_is_straight_and_parallel_shrub_outline_is_not() {
        let (w, h) = (64, 64);
        let all = Rect { x: 0, y: 0, w, h };
        // Trunk: a vertical bar 8 px wide, 50 tall.
        let trunk = draw(w, h, |x, y| (28..36).contains(&x) && (7..57).contains(&y));
        // Shrub: a disc with a sawtooth rim (radius alternating every ray step).
        let shrub = draw(w, h, |x, y| {
            let (dx, dy) = (x as f32 - 32.0, y as f32 - 32.0);
            let a = libm::atan2f(dy, dx);
            let r = 18.0
                + 6.0
                    * if libm::floorf(a * 24.0 / core::f32::consts::PI) as i32 % 2 == 0 {
                        1.0
                    } else {
                        -1.0
                    };
            dx * dx + dy * dy < r * r
        });
        let t = chain_code_curvature(&trunk, w, h, all).unwrap();
        let s = chain_code_curvature(&shrub, w, h, all).unwrap();
        assert!(t.steps > 100 && s.steps > 100, "{t:?} {s:?}");
        assert!(
            t.mean_turn < 0.2,
            "trunk turns only at its 4 corners: {t:?}"
        );
        assert!(s.mean_turn > 0.4, "{s:?}");
        assert!(t.excess_turn < 0.1 && s.excess_turn > 0.3, "{t:?} {s:?}");
        assert!(
            t.parallel_share > 0.85 && s.parallel_share < 0.75,
            "{t:?} {s:?}"
        );
        // Empty mask, short mask buffer, a single pixel: no outline.
        assert!(chain_code_curvature(
            &[0u8; 64],
            8,
            8,
            Rect {
                x: 0,
                y: 0,
                w: 8,
                h: 8
            }
        )
        .is_none());
        assert!(chain_code_curvature(
            &[1u8; 10],
            8,
            8,
            Rect {
                x: 0,
                y: 0,
                w: 8,
                h: 8
            }
        )
        .is_none());
        let mut one = [0u8; 64];
        one[27] = 1;
        assert!(chain_code_curvature(
            &one,
            8,
            8,
            Rect {
                x: 0,
                y: 0,
                w: 8,
                h: 8
            }
        )
        .is_none());
    }
}
