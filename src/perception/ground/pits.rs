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
//! The test (session 13's form): first a plane through the frame's lowest lattice
//! (least squares, refitted on the patches within 2·`depth`, `depth` and `depth`/2 of it).
//! A patch is a pit when its lowest point lies more than `depth` below that plane *and* more
//! than `depth` below the lower median of the lowest points of its *voting* neighbours —
//! those of its 8 that hold returns and whose lowest point stands at most `depth` above the
//! plane — so up to three adjacent patches of lone returns in a 3 × 3 window are caught, and
//! a patch with fewer than four voters is never refused. `depth` is what the fill's grade
//! bound can explain between two lowest points in adjacent patches (at most two patch
//! diagonals apart) plus the envelope's step threshold (a kerb). A refused patch takes that
//! median, but never more than the step threshold above the plane, as its lowest point, so
//! the method judges it as its neighbours; its returns are not dropped (those below the
//! ground found are ground points, as every return below the ground is), and the refusals
//! are counted ([`super::GroundStats::pit_patches`]).
//!
//! Why the plane: session 12's form (every neighbour voting) refused the face of a parked
//! car mirrored in the road (KITTI 000000 in the ego frame, the road unseen beside it) to
//! the median of its neighbours, which were the cars' roofs; with those lows gone the
//! opening, clipped by the grid's edge, found nothing lower than the roofs and took them as
//! ground (README "Pits that do not lift the ground to an object's top (session 13)"). An
//! object's top is more than `depth` above the frame's ground and no longer votes, a patch
//! within `depth` of that ground is no pit, and the value taken is capped near the plane:
//! each condition only refuses less or lower than session 12's form, so a refused patch
//! ends between its measured lowest point and the frame's ground plus a kerb. Where the
//! ground is not the frame's plane (a hill crest, another level) the patches there stop
//! voting or being refused, which is the fixed lattice's behaviour.

use super::plane::{fit_plane, patch_xy, Plane};
use super::{finite_or, GroundConfig, GroundPatch, Lattice};
use crate::perception::grid::GridGeometry;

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

/// The frame's ground plane from the lowest lattice before any method: a least-squares
/// plane through every measured patch's lowest point, refitted three times on the patches
/// within 2·`depth`, `depth` and `depth`/2 of the last fit (object tops and pits stand out
/// of it by more than a pit may lie below the road; halving keeps what is left of the
/// frame's relief). `None` when fewer than three patches remain or the fit is degenerate.
fn frame_plane(
    p: &[GroundPatch],
    lat: Lattice,
    geom: &GridGeometry,
    pk: usize,
    depth: f32,
) -> Option<Plane> {
    let mut pl = fit_plane(p, lat, geom, pk, |_, _, _| true)?;
    for band in [2.0 * depth, depth, 0.5 * depth] {
        let last = pl;
        let kept = |q: &GroundPatch, x: f32, y: f32| (q.low - last.at(x, y)).abs() <= band;
        let n = p
            .iter()
            .enumerate()
            .filter(|(i, q)| {
                let (x, y) = patch_xy(geom, pk, i / lat.ny, i % lat.ny);
                q.n > 0 && kept(q, x, y)
            })
            .take(3)
            .count();
        if n < 3 {
            return None;
        }
        pl = fit_plane(p, lat, geom, pk, kept)?;
    }
    Some(pl)
}

/// Refuse the lowest point of every pit patch (see the module); returns how many. Uses the
/// `s` field as scratch (every method sets it before reading it).
pub(super) fn refuse_pits(
    p: &mut [GroundPatch],
    lat: Lattice,
    geom: &GridGeometry,
    pk: usize,
    depth: f32,
    step: f32,
) -> u32 {
    let (nx, ny) = (lat.nx, lat.ny);
    if !(depth.is_finite() && depth >= 0.0 && step.is_finite())
        || nx == 0
        || ny == 0
        || p.len() < nx * ny
    {
        return 0;
    }
    let p = &mut p[..nx * ny];
    let Some(plane) = frame_plane(p, lat, geom, pk, depth) else {
        return 0;
    };
    // The votes, as measured (+∞ where empty): a patch whose lowest point stands more than
    // `depth` above the frame's plane shows an object's top (or other ground than the
    // frame's), not where the ground under its neighbour lies, and does not vote.
    for (i, q) in p.iter_mut().enumerate() {
        let (x, y) = patch_xy(geom, pk, i / ny, i % ny);
        q.s = if q.low - plane.at(x, y) <= depth {
            q.low
        } else {
            f32::INFINITY
        };
    }
    let mut refused = 0;
    for r in 0..nx {
        let (r0, r1) = (r.saturating_sub(1), (r + 1).min(nx - 1));
        for c in 0..ny {
            let i = r * ny + c;
            let low = p[i].low;
            let (x, y) = patch_xy(geom, pk, r, c);
            let ground = plane.at(x, y);
            // Only a patch deeper than `depth` below the frame's ground is a pit.
            if !(low.is_finite() && ground - low > depth) {
                continue;
            }
            let (c0, c1) = (c.saturating_sub(1), (c + 1).min(ny - 1));
            // The voting neighbours' lows in ascending order (insertion).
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
                // Never above the frame's ground by more than a kerb: the votes may still
                // be sills standing up to `depth` over the road.
                p[i].low = median.min(ground + step);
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

    /// The mirror beside a car (KITTI 000000 at (0–5, −6.8) in the ego frame, README "Pits
    /// that do not lift the ground to an object's top (session 13)"): road at z = 0 over the
    /// ROI except in the cars' shadow; two parked cars nose to tail, 10.4 m long against the
    /// grid's edge (x 0.8–11.2, y −10…−7.6), show only their roofs (1.2–1.5 m); the row of
    /// patches along their side (y −7.6…−6.8) holds their face (0–1.5 m at y = −7.2) and the
    /// face mirrored in the road (down to −1.3 m), and the two patch rows beyond (y −6.8…−5.2)
    /// are shadowed. Returns (points, the index the face points start at, the index the roof
    /// points start at).
    fn mirror_beside_a_car() -> (Vec<Point>, usize, usize) {
        let mut pts = Vec::new();
        let car_x = |x: f32| (0.8..11.2).contains(&x);
        for i in 0..200 {
            for j in 0..200 {
                let (x, y) = (0.05 + 0.1 * i as f32, -9.95 + 0.1 * j as f32);
                if !(car_x(x) && y < -5.2) {
                    pts.push(Point::new(x, y, 0.0, 0.1));
                }
            }
        }
        let face = pts.len();
        for i in 0..104 {
            let x = 0.85 + 0.1 * i as f32;
            for k in -13..=15 {
                pts.push(Point::new(x, -7.2, 0.1 * k as f32, 0.3));
            }
        }
        let roof = pts.len();
        for i in 0..104 {
            for j in 0..24 {
                let (x, y) = (0.85 + 0.1 * i as f32, -9.95 + 0.1 * j as f32);
                pts.push(Point::new(x, y, 1.2 + 0.3 * ((i + j) % 2) as f32, 0.3));
            }
        }
        (pts, face, roof)
    }

    #[test]
    fn a_mirror_beside_a_car_does_not_lift_the_ground_to_its_roof() {
        let (pts, face, roof) = mirror_beside_a_car();
        let at: Vec<(f32, f32)> = (0..13)
            .flat_map(|i| [-9.6, -8.8, -8.0, -7.2].map(move |y| (1.2 + 0.8 * i as f32, y)))
            .collect();
        for refuse in [false, true] {
            let (h, _, n) = segment(&pts, roof, &at, refuse);
            let top = h.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            assert!(
                top < 0.3,
                "refuse_pits {refuse} ({n} refused): the ground rises under the car to {top}: {h:?}"
            );
            // Of the face, at most its returns up to 0.3 m are called ground.
            let (_, called, _) = segment(&pts[..roof], face, &[], refuse);
            let above: usize = pts[face..roof].iter().filter(|p| p.z > 0.3).count();
            assert!(
                called + above <= roof - face,
                "face above 0.3 m called ground ({called})"
            );
        }
    }

    #[test]
    fn a_lone_return_below_a_tilted_road_is_still_refused() {
        // A mount pitched 5° nose down: the road rises by x·tan 5° in the sensor's frame;
        // the frame's plane follows it, and a return 1.3 m below it is refused as on the level.
        let g = |x: f32, _: f32| ROAD + 0.0875 * x;
        let (mut pts, body) = road_and_pedestrian(g);
        pts.insert(body, Point::new(10.6, 2.3, g(10.6, 2.3) - 1.3, 0.1));
        let body = body + 1;
        let at = [(10.35, 2.35), (10.6, 2.3)];
        let (h, _, n) = segment(&pts, body, &at, true);
        assert_eq!(n, 1);
        for (h, &(x, y)) in h.iter().zip(&at) {
            assert!((h - g(x, y)).abs() < 0.1, "{h} against {}", g(x, y));
        }
    }

    #[test]
    fn road_seen_between_object_tops_is_no_pit() {
        // The road seen through a gap: one patch (x 12.0–12.8, y 4.4–5.2) of road returns
        // whose 8 neighbours show only flat tops 1.2 m up. It lies on the frame's plane, so
        // it is not refused (session 12's form refused it to the tops' height).
        let ring = |x: f32, y: f32| {
            (11.2..13.6).contains(&x)
                && (3.6..6.0).contains(&y)
                && !((12.0..12.8).contains(&x) && (4.4..5.2).contains(&y))
        };
        let g = |x: f32, y: f32| if ring(x, y) { ROAD + 1.2 } else { ROAD };
        let (pts, body) = road_and_pedestrian(g);
        let at = [(12.4, 4.8), (12.1, 4.5)];
        let (off, _, _) = segment(&pts, body, &at, false);
        let (on, _, n) = segment(&pts, body, &at, true);
        assert_eq!(n, 0, "the road in the gap is refused");
        assert_eq!(off, on);
        assert!((on[0] - ROAD).abs() < 0.05, "{on:?}");
    }
}
