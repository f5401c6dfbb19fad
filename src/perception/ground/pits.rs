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
//! lone returns in a 3 × 3 window are caught, and a patch with fewer than four such neighbours
//! is never refused. `depth` is what the fill's grade bound can explain between two lowest
//! points in adjacent patches (at most two patch diagonals apart) plus the envelope's step
//! threshold (a kerb). A refused patch takes that median as its lowest point, so the method
//! judges it as its neighbours; its returns are not dropped (those below the ground found
//! are ground points, as every return below the ground is), and the refusals are counted
//! ([`super::GroundStats::pit_patches`]). A true ground patch whose neighbours all stand
//! higher than `depth` (ground seen through a gap between objects) is refused too: the method
//! then rejects it as its neighbours and the fill carries the nearest ground into it.

use super::{finite_or, GroundConfig, GroundPatch, Lattice};

/// Neighbours holding returns a patch needs to be judged (half its window).
const MIN_NEIGHBOURS: usize = 4;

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
            if n >= MIN_NEIGHBOURS && median - low > depth {
                p[i].low = median;
                refused += 1;
            }
        }
    }
    refused
}

#[cfg(test)]
mod tests {
    use crate::config::Roi;
    use crate::perception::grid::{Column, GridGeometry, VoxelGrid, NO_CELL};
    use crate::perception::ground::{GroundCell, GroundConfig, GroundMap, GroundPatch};
    use crate::point::Point;

    const ROAD: f32 = -1.73;

    /// Road returns every 0.1 m over the default ROI following `ground`, except inside the
    /// 0.4 × 0.4 m footprint of a pedestrian at (10.0–10.4, 2.1–2.5), who stands 1.7 m tall
    /// on it (returns every 0.1 m on the faces and the top); the body's points come last,
    /// from the returned index on.
    fn road_and_pedestrian(ground: impl Fn(f32, f32) -> f32) -> (Vec<Point>, usize) {
        let mut pts = Vec::new();
        let inside = |x: f32, y: f32| (10.0..10.4).contains(&x) && (2.1..2.5).contains(&y);
        for i in 0..200 {
            for j in 0..200 {
                let (x, y) = (0.05 + 0.1 * i as f32, -9.95 + 0.1 * j as f32);
                if !inside(x, y) {
                    pts.push(Point::new(x, y, ground(x, y), 0.1));
                }
            }
        }
        let body = pts.len();
        for i in 0..4 {
            for j in 0..4 {
                let (x, y) = (10.05 + 0.1 * i as f32, 2.15 + 0.1 * j as f32);
                for k in 1..=17 {
                    let edge = i == 0 || i == 3 || j == 0 || j == 3 || k == 17;
                    if edge {
                        pts.push(Point::new(x, y, ground(x, y) + 0.1 * k as f32, 0.5));
                    }
                }
            }
        }
        (pts, body)
    }

    /// Segment `pts`: (the ground height under each of `at`, body points from `body` on
    /// called ground, patches refused as pits).
    fn segment(
        pts: &[Point],
        body: usize,
        at: &[(f32, f32)],
        refuse_pits: bool,
    ) -> (Vec<f32>, usize, u32) {
        let geom = GridGeometry::new(Roi::default(), 0.1, 0.1).unwrap();
        let mut cols = vec![Column::EMPTY; crate::config::budget::GRID_MAX_CELLS];
        let mut cells = vec![GroundCell::UNKNOWN; GroundMap::STORAGE_LEN];
        let mut patches = vec![GroundPatch::EMPTY; GroundMap::PATCH_STORAGE_LEN];
        let mut grid = VoxelGrid::new(geom, &mut cols).unwrap();
        let mut pc = vec![NO_CELL; pts.len()];
        grid.insert(pts, &mut pc);
        let mut map = GroundMap::new(&mut cells, &mut patches);
        let cfg = GroundConfig {
            refuse_pits,
            ..GroundConfig::default()
        };
        let stats = map.segment(&grid, &cfg).unwrap();
        let heights = at
            .iter()
            .map(|&(x, y)| map.ground_height(geom.cell_index(x, y).unwrap()).unwrap())
            .collect();
        let called = pts[body..]
            .iter()
            .zip(&pc[body..])
            .filter(|(p, &c)| c != NO_CELL && map.is_ground(c as usize, p.z))
            .count();
        (heights, called, stats.pit_patches)
    }

    #[test]
    fn a_lone_return_below_a_flat_road_does_not_lower_the_ground_beside_it() {
        let (mut pts, body) = road_and_pedestrian(|_, _| ROAD);
        // One reflected return 1.3 m below the road in the patch next to the pedestrian's
        // (patches of 0.8 m: the pedestrian's is x 9.6–10.4, this one 10.4–11.2).
        pts.insert(body, Point::new(10.6, 2.3, ROAD - 1.3, 0.1));
        let body = body + 1;
        // Under the pedestrian's side towards the return, and at the return.
        let at = [(10.35, 2.35), (10.6, 2.3)];
        let (kept, _, n) = segment(&pts, body, &at, false);
        assert_eq!(n, 0);
        assert!(
            kept[0] < ROAD - 0.3,
            "without the refusal the pit lowers the ground under the pedestrian: {kept:?}"
        );
        let (refused, called, n) = segment(&pts, body, &at, true);
        assert_eq!(n, 1, "one patch refused and counted");
        for h in &refused {
            assert!(
                (h - ROAD).abs() < 0.02,
                "ground stays the road's: {refused:?}"
            );
        }
        // The body from 0.3 m up is not ground (its lowest 0.1–0.2 m are within the
        // tolerance), and the lone return, below the ground now, is a ground point.
        assert!(called <= 2 * 12, "body points called ground: {called}");
        assert!(pts[body - 1].z < refused[1]);
    }

    #[test]
    fn three_lone_returns_in_adjacent_patches_are_all_refused() {
        let (mut pts, body) = road_and_pedestrian(|_, _| ROAD);
        // A group, as under a car: three patches in a row beside the pedestrian's, 1.0–1.4 m
        // below the road (within the default band).
        for (k, x) in [10.6, 11.4, 12.2].into_iter().enumerate() {
            pts.insert(body, Point::new(x, 2.3, ROAD - 1.0 - 0.2 * k as f32, 0.1));
        }
        let body = body + 3;
        let (h, _, n) = segment(&pts, body, &[(10.35, 2.35), (11.4, 2.3)], true);
        assert_eq!(n, 3);
        assert!(h.iter().all(|h| (h - ROAD).abs() < 0.02), "{h:?}");
    }

    #[test]
    fn a_real_downhill_grade_and_a_kerb_are_kept() {
        // Ego frame (road at z = 0): flat to 5 m, then 20 % downhill (the fill's largest
        // grade; 3 m lower at 20 m), a 0.2 m kerb up at y < −4 m: nothing is refused, every
        // height as without the refusal.
        let g = |x: f32, y: f32| {
            let grade = -0.2 * (x - 5.0).max(0.0);
            grade + if y < -4.0 { 0.2 } else { 0.0 }
        };
        let (pts, body) = road_and_pedestrian(g);
        let at: Vec<(f32, f32)> = (0..40)
            .flat_map(|i| (0..40).map(move |j| (0.25 + 0.5 * i as f32, -9.75 + 0.5 * j as f32)))
            .collect();
        let (off, called_off, _) = segment(&pts, body, &at, false);
        let (on, called_on, n) = segment(&pts, body, &at, true);
        assert_eq!(n, 0);
        assert_eq!(off, on);
        assert_eq!(called_off, called_on);
        // And the ground follows the grade down.
        let far = at.iter().position(|&(x, y)| x > 19.5 && y > 0.0).unwrap();
        let want = g(at[far].0, at[far].1);
        assert!((on[far] - want).abs() < 0.15, "{} against {want}", on[far]);
    }
}
