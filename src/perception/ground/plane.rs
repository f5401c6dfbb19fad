//! Paper 000's global plane: one least-squares plane through the dominant lowest level.

use super::{finite_or, GroundConfig, GroundPatch, Lattice};
use crate::perception::grid::GridGeometry;

/// A plane `z = a + b·x + c·y`.
#[derive(Clone, Copy)]
pub(super) struct Plane {
    pub(super) a: f32,
    pub(super) b: f32,
    pub(super) c: f32,
}

impl Plane {
    #[inline]
    pub(super) fn at(&self, x: f32, y: f32) -> f32 {
        self.a + self.b * x + self.c * y
    }
}

/// Least-squares plane through the points selected by `keep`, `None` when degenerate.
pub(super) fn fit_plane(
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
pub(super) fn patch_xy(geom: &GridGeometry, pk: usize, r: usize, c: usize) -> (f32, f32) {
    let half = 0.5 * (pk as f32 - 1.0);
    geom.rc_center((r * pk) as f32 + half, (c * pk) as f32 + half)
}

/// Paper 000: the road is the dominant lowest level; one plane through it.
pub(super) fn global_plane(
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
