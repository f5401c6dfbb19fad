//! The lower-envelope method: a progressive morphological opening (van Herk / Gil–Werman
//! min/max filters over the patch lattice) of the lowest point of every patch.

use super::markov::markov_smooth;
use super::{finite_or, GroundConfig, GroundPatch, Lattice, LINE_MAX, MAX_RADIUS, PAD_LINE};

/// Scratch buffers of one filter pass (padded signal, forward and backward block extrema).
pub(super) struct Scratch {
    pub(super) line: [f32; LINE_MAX],
    f: [f32; PAD_LINE],
    g: [f32; PAD_LINE],
    h: [f32; PAD_LINE],
}

impl Scratch {
    pub(super) fn new() -> Self {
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
pub(super) fn filter_line(s: &mut Scratch, n: usize, r: usize, is_min: bool) {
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
pub(super) fn filter_2d(
    p: &mut [GroundPatch],
    lat: Lattice,
    r: usize,
    is_min: bool,
    s: &mut Scratch,
) {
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
pub(super) fn lower_envelope(
    p: &mut [GroundPatch],
    lat: Lattice,
    patch_m: f32,
    cfg: &GroundConfig,
) {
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
