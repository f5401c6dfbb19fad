//! Lone returns below the road: a ground patch whose lowest return lies deeper below the
//! ground patches around it than any grade the ground fill admits is a pit one patch wide,
//! which no road has, and is refused as a ground measurement.
//!
//! A multipath or reflected return (KITTI holds a few 1.5–6 m below the road) makes its patch
//! a pit, and an opening keeps pits (it removes peaks narrower than its window): the patch is
//! accepted as ground at the pit's depth, the fill takes its grade into the patches two
//! either side and carries its height into the empty and rejected patches around it, and the
//! road returns there and everything standing on them are judged against the wrong height.
//!
//! The test runs after the method (on its ground labels): a ground patch is a pit when its
//! lowest point lies more than `depth` below the lower median of the lowest points of its 8
//! neighbours that hold returns — so up to three adjacent patches of lone returns (they come
//! in groups under cars) are caught, and a patch with fewer than two such neighbours is
//! never refused. The neighbours need not be ground:
//! the pits that do the harm lie under cars, whose patches the method rejects, and a true
//! ground patch refused among high neighbours (ground seen through a gap) takes the height
//! of the nearest ground patch, not theirs. `depth` is what the fill's grade bound can explain between two
//! lowest points in adjacent patches (at most two patch diagonals apart) plus the envelope's
//! step threshold (a kerb). A refused patch is no longer a ground measurement: the fill gives
//! it the height of its ground neighbours, its returns below that are ground points as every
//! return below the ground is, and the refusals are counted
//! ([`super::GroundStats::pit_patches`]).

use super::{finite_or, GroundConfig, GroundPatch, Lattice};

/// Depth (m) below its ground neighbours a ground patch's lowest point may lie, for a patch of
/// `patch_m`: the fill's largest grade over two patch diagonals plus the envelope's step
/// threshold (0.2 · 2√2 · 0.8 m + 0.15 m = 0.60 m by default).
pub(super) fn pit_depth(cfg: &GroundConfig, patch_m: f32) -> f32 {
    let grade = finite_or(cfg.fill_max_grade, 0.2).max(0.0);
    let step = finite_or(cfg.dh0_m, 0.15).max(0.0);
    grade * 2.0 * core::f32::consts::SQRT_2 * patch_m + step
}

/// Refuse every pit among the ground patches (see the module); returns how many. Uses the
/// `s` field as scratch (free once the method has set the ground labels and heights).
pub(super) fn refuse_pits(p: &mut [GroundPatch], lat: Lattice, depth: f32) -> u32 {
    let (nx, ny) = (lat.nx, lat.ny);
    if !(depth.is_finite() && depth >= 0.0) || nx == 0 || ny == 0 || p.len() < nx * ny {
        return 0;
    }
    // The lows as measured (+∞ where empty), whatever is refused before.
    for q in p.iter_mut() {
        q.s = q.low;
    }
    let mut refused = 0;
    for r in 0..nx {
        let (r0, r1) = (r.saturating_sub(1), (r + 1).min(nx - 1));
        for c in 0..ny {
            let i = r * ny + c;
            let low = p[i].s;
            if !(p[i].ground && low.is_finite()) {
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
            if n >= 2 && v[(n - 1) / 2] - low > depth {
                p[i].ground = false;
                refused += 1;
            }
        }
    }
    refused
}
