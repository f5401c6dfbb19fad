//! Lone returns below the road: a patch whose lowest return lies deeper below its neighbours
//! than any grade the ground fill admits is a pit one patch wide, which no road has, and its
//! lowest point is refused before a method sees the lattice.
//!
//! A multipath or reflected return (KITTI holds a few 1.5–6 m below the road, often in groups
//! under cars) makes its patch a pit, and an opening keeps pits (it removes peaks narrower
//! than its window): the patch is accepted as ground at the pit's depth, the fill takes its
//! grade into the patches two either side and carries its height into the empty and rejected
//! patches around it, and the road returns there and everything standing on them are judged
//! against the wrong height (a car's roof over ground 2 m too low is an overhang).
//!
//! The test: a patch's lowest point lies more than `depth` below the lower median of the
//! lowest points of its 8 neighbours that hold returns — so up to three adjacent patches of
//! lone returns in a 3 × 3 window are caught, and a patch with fewer than two such neighbours
//! is never refused. `depth` is what the fill's grade bound can explain between two lowest
//! points in adjacent patches (at most two patch diagonals apart) plus the envelope's step
//! threshold (a kerb). A refused patch takes that median as its lowest point, so the method
//! judges it as its neighbours; its returns are not dropped (those below the ground found
//! are ground points, as every return below the ground is), and the refusals are counted
//! ([`super::GroundStats::pit_patches`]). A true ground patch whose neighbours all stand
//! higher than `depth` (ground seen through a gap between objects) is refused too: the method
//! then rejects it as its neighbours and the fill carries the nearest ground into it.

use super::{finite_or, GroundConfig, GroundPatch, Lattice};

/// Depth (m) below its neighbours a patch's lowest point may lie, for a patch of `patch_m`:
/// the fill's largest grade over two patch diagonals plus the envelope's step threshold
/// (0.2 · 2√2 · 0.8 m + 0.15 m = 0.60 m by default).
pub(super) fn pit_depth(cfg: &GroundConfig, patch_m: f32) -> f32 {
    let grade = finite_or(cfg.fill_max_grade, 0.2).max(0.0);
    let step = finite_or(cfg.dh0_m, 0.15).max(0.0);
    grade * 2.0 * core::f32::consts::SQRT_2 * patch_m + step
}

/// Refuse the lowest point of every pit patch (see the module); returns how many. Uses the
/// `s` field as scratch (every method sets it before reading it).
pub(super) fn refuse_pits(p: &mut [GroundPatch], lat: Lattice, depth: f32) -> u32 {
    let (nx, ny) = (lat.nx, lat.ny);
    if !(depth.is_finite() && depth >= 0.0) || nx == 0 || ny == 0 || p.len() < nx * ny {
        return 0;
    }
    // The lows as measured (+∞ where empty): every test reads them, whatever is refused.
    for q in p.iter_mut() {
        q.s = q.low;
    }
    let mut refused = 0;
    for r in 0..nx {
        let (r0, r1) = (r.saturating_sub(1), (r + 1).min(nx - 1));
        for c in 0..ny {
            let i = r * ny + c;
            let low = p[i].s;
            if !low.is_finite() {
                continue;
            }
            let (c0, c1) = (c.saturating_sub(1), (c + 1).min(ny - 1));
            // The neighbours' lows in ascending order (insertion; empty patches left out).
            let mut v = [0.0f32; 8];
            let mut n = 0;
            for rr in r0..=r1 {
                for cc in c0..=c1 {
                    let z = p[rr * ny + cc].s;
                    if (rr == r && cc == c) || !z.is_finite() {
                        continue;
                    }
                    let mut k = n;
                    while k > 0 && v[k - 1] > z {
                        v[k] = v[k - 1];
                        k -= 1;
                    }
                    v[k] = z;
                    n += 1;
                }
            }
            // The lower median: a pit of up to three patches in a 3 × 3 window is caught.
            let median = v[n.saturating_sub(1) / 2];
            if n >= 2 && median - low > depth {
                p[i].low = median;
                refused += 1;
            }
        }
    }
    refused
}
