//! Water remembered where it was seen: a confirmed water region stays reported at its place on
//! the ground (local pose, `perception::pose`) until the vehicle has passed it, the laser sees
//! dry ground over most of it again ([`DRY_CELL_SHARE`]), or [`WATER_MEMORY_MAX`] has gone by.
//! A region seen again grows the remembered one to hold both views (`decide::corridor` takes
//! water as not moving, so the growing box is no approach speed).
//!
//! Why: water is found where the laser's downward beams come back empty, and those beams are
//! kept only over a laser's history (a pushbroom's 1.5 s sweep). A pushbroom looks a fixed
//! distance ahead, so while the vehicle brakes toward a puddle the beams that found its near
//! edge expire: the region's near edge recedes with the vehicle, the distance to it stops
//! shrinking, the time to collision grows and the brake lets go short of the water; at a
//! standstill the whole puddle is forgotten once the sweep line lies beyond it. Obstacles of
//! points are held by the tracker's coasting; water needs to be held on the ground.
//!
//! No allocation: a fixed table of [`MAX_REMEMBERED`] regions.

use crate::decide::corridor::half_extents;
use crate::decide::track::{wrap_angle, Detection};
use crate::perception::pose::Pose2;
use crate::time::{Duration, Instant};

/// Regions remembered at most (`memory.toml [water] max_remembered`; the oldest is forgotten
/// for a new one, counted).
pub const MAX_REMEMBERED: usize = crate::config::budget::WATER_MAX_REMEMBERED;

/// Longest a region is held without being seen again.
pub const WATER_MEMORY_MAX: Duration = Duration::from_millis(10_000);

/// A region counts as seen dry again when at least this share of the map cells it covers are
/// dry this cycle ([`cell_is_dry`]). Not every cell: a region's box (whole 1 m cells) also
/// covers the dry ground around a puddle's edge, and cells the laser does not see this cycle
/// (no returns, no voids) are no evidence either way.
pub const DRY_CELL_SHARE: f32 = 0.8;

/// A cell is dry when it has at least this many ground returns ...
pub const DRY_CELL_MIN_RETURNS: u16 = 3;

/// ... and its no-return beams are fewer than this share of its beams.
pub const DRY_VOID_SHARE: f32 = 0.1;

/// One map cell's beams this cycle say dry ground: see [`DRY_CELL_MIN_RETURNS`].
pub fn cell_is_dry(returns: u16, voids: u16) -> bool {
    returns >= DRY_CELL_MIN_RETURNS
        && f32::from(voids) < DRY_VOID_SHARE * (f32::from(returns) + f32::from(voids))
}

/// One remembered region, on the ground (local frame of the pose filter).
#[derive(Debug, Clone, Copy)]
struct Remembered {
    /// Centre (m, local frame).
    x: f32,
    y: f32,
    /// Yaw of the box in the local frame (rad).
    yaw: f32,
    /// The detection as last seen (extent, height, class, belief, plausibility, points).
    det: Detection,
    seen: Instant,
}

impl Remembered {
    /// The region as a detection in the vehicle frame of `pose`.
    fn in_vehicle_frame(&self, pose: Pose2) -> Detection {
        let (x, y) = pose.to_vehicle(self.x, self.y);
        Detection {
            x,
            y,
            yaw: wrap_angle(self.yaw - pose.yaw),
            ..self.det
        }
    }
}

/// Counters of the memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WaterMemoryStats {
    /// Regions reported from memory the last cycle (not seen that cycle).
    pub held: u32,
    /// Regions forgotten so far because the vehicle passed them.
    pub passed: u64,
    /// Regions forgotten so far because the laser saw dry ground there.
    pub dried: u64,
    /// Regions forgotten so far because they were not seen for [`WATER_MEMORY_MAX`].
    pub expired: u64,
    /// Regions forgotten so far for a newer one (the table was full).
    pub evicted: u64,
    /// Regions refused so far (non-finite box).
    pub refused: u64,
}

/// The remembered regions.
#[derive(Debug, Clone)]
pub struct WaterMemory {
    slots: [Option<Remembered>; MAX_REMEMBERED],
    stats: WaterMemoryStats,
}

impl Default for WaterMemory {
    fn default() -> Self {
        Self::new()
    }
}

impl WaterMemory {
    /// An empty memory.
    pub const fn new() -> Self {
        Self {
            slots: [None; MAX_REMEMBERED],
            stats: WaterMemoryStats {
                held: 0,
                passed: 0,
                dried: 0,
                expired: 0,
                evicted: 0,
                refused: 0,
            },
        }
    }

    /// Counters.
    pub fn stats(&self) -> WaterMemoryStats {
        self.stats
    }

    /// One cycle at `now` with the vehicle at `pose`: `dets[..seen]` are the water regions
    /// this cycle confirmed (vehicle frame); each grows a remembered region it overlaps (to
    /// hold both) or enters the memory. Then `dets` is rewritten from the memory, in table
    /// order, while room is left: the regions seen this cycle (grown), and every other one
    /// still ahead of the vehicle (`x_max` of its box beyond `passed_x`, vehicle frame), not
    /// older than [`WATER_MEMORY_MAX`] and not seen dry by `dry` (called with its box in the
    /// vehicle frame). Returns the new count.
    pub fn cycle(
        &mut self,
        now: Instant,
        pose: Pose2,
        passed_x: f32,
        dets: &mut [Detection],
        seen: usize,
        mut dry: impl FnMut(&Detection) -> bool,
    ) -> usize {
        let seen = seen.min(dets.len());
        let mut fresh = [false; MAX_REMEMBERED];
        for d in &dets[..seen] {
            if !(d.x.is_finite() && d.y.is_finite() && d.length.is_finite() && d.width.is_finite())
            {
                self.stats.refused += 1;
                continue;
            }
            let (x, y) = pose.to_world(d.x, d.y);
            let yaw = pose.yaw + d.yaw;
            let entry = Remembered {
                x,
                y,
                yaw,
                det: *d,
                seen: now,
            };
            // Seen again (it overlaps a remembered region): the remembered box grows to hold
            // both, since what is seen again is often only the part the newest beams cover
            // (the near edge has left a pushbroom's sweep). Else a free slot, else the oldest.
            if let Some(k) =
                (0..MAX_REMEMBERED).find(|&k| self.slots[k].is_some_and(|r| overlaps(&r, &entry)))
            {
                if let Some(r) = self.slots[k].as_mut() {
                    grow(r, &entry);
                }
                fresh[k] = true;
                continue;
            }
            let slot = self
                .slots
                .iter()
                .position(Option::is_none)
                .unwrap_or_else(|| {
                    self.stats.evicted += 1;
                    oldest(&self.slots)
                });
            self.slots[slot] = Some(entry);
            fresh[slot] = true;
        }
        // Every remembered region, in table order: seen this cycle, or held.
        let mut n = 0;
        self.stats.held = 0;
        for (k, s) in self.slots.iter_mut().enumerate() {
            let Some(r) = *s else { continue };
            if fresh[k] {
                if let Some(slot) = dets.get_mut(n) {
                    *slot = r.in_vehicle_frame(pose);
                    n += 1;
                }
                continue;
            }
            if now.since(r.seen) > WATER_MEMORY_MAX {
                self.stats.expired += 1;
                *s = None;
                continue;
            }
            let d = r.in_vehicle_frame(pose);
            if d.x + reach_along_x(&d) < passed_x {
                self.stats.passed += 1;
                *s = None;
                continue;
            }
            if dry(&d) {
                self.stats.dried += 1;
                *s = None;
                continue;
            }
            if let Some(slot) = dets.get_mut(n) {
                *slot = d;
                n += 1;
                self.stats.held += 1;
            }
        }
        n
    }
}

fn oldest(slots: &[Option<Remembered>; MAX_REMEMBERED]) -> usize {
    let mut best = 0;
    for (k, s) in slots.iter().enumerate() {
        if let (Some(a), Some(b)) = (s, slots[best]) {
            if a.seen < b.seen {
                best = k;
            }
        }
    }
    best
}

/// `r` grown to hold `e` too (in `r`'s own axes), with `e`'s evidence and time.
fn grow(r: &mut Remembered, e: &Remembered) {
    let (s, c) = libm::sincosf(r.yaw);
    let (mut u0, mut u1) = (-0.5 * r.det.length, 0.5 * r.det.length);
    let (mut v0, mut v1) = (-0.5 * r.det.width, 0.5 * r.det.width);
    let (se, ce) = libm::sincosf(e.yaw);
    for (a, b) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
        let (lx, ly) = (a * 0.5 * e.det.length, b * 0.5 * e.det.width);
        let (wx, wy) = (e.x + ce * lx - se * ly - r.x, e.y + se * lx + ce * ly - r.y);
        let (u, v) = (c * wx + s * wy, -s * wx + c * wy);
        (u0, u1, v0, v1) = (u0.min(u), u1.max(u), v0.min(v), v1.max(v));
    }
    let (um, vm) = (0.5 * (u0 + u1), 0.5 * (v0 + v1));
    r.x += c * um - s * vm;
    r.y += s * um + c * vm;
    r.det = Detection {
        length: u1 - u0,
        width: v1 - v0,
        ..e.det
    };
    r.seen = e.seen;
}

/// Half the box's extent along the vehicle's x axis.
fn reach_along_x(d: &Detection) -> f32 {
    half_extents(d.length, d.width, d.yaw).0
}

/// The two regions' circles (half their diagonals) meet.
fn overlaps(a: &Remembered, b: &Remembered) -> bool {
    let ra = 0.5 * libm::hypotf(a.det.length, a.det.width);
    let rb = 0.5 * libm::hypotf(b.det.length, b.det.width);
    libm::hypotf(a.x - b.x, a.y - b.y) <= ra + rb
}

#[cfg(test)]
mod tests {
    use super::*;

    fn water(x: f32, y: f32) -> Detection {
        Detection {
            x,
            y,
            length: 3.0,
            width: 4.0,
            height: 0.05,
            bel: 0.7,
            pl: 0.9,
            ..Detection::default()
        }
    }

    fn at(x: f32) -> Pose2 {
        Pose2 {
            x,
            y: 0.0,
            yaw: 0.0,
        }
    }

    #[test]
    fn a_puddle_stays_where_it_was_seen_until_passed() {
        let mut m = WaterMemory::new();
        let mut dets = [Detection::default(); 8];
        dets[0] = water(10.0, 0.0);
        let t0 = Instant::from_millis(0);
        assert_eq!(m.cycle(t0, at(0.0), 0.0, &mut dets, 1, |_| false), 1);
        // Not seen again: 2 s later the vehicle has moved 4 m; the puddle is 6 m ahead.
        let n = m.cycle(
            Instant::from_millis(2000),
            at(4.0),
            0.0,
            &mut dets,
            0,
            |_| false,
        );
        assert_eq!(n, 1);
        assert!(
            (dets[0].x - 6.0).abs() < 1e-4 && dets[0].y.abs() < 1e-4,
            "{:?}",
            dets[0]
        );
        assert_eq!(m.stats().held, 1);
        // Passed: its far edge (x + 1.5) behind the reference point.
        let n = m.cycle(
            Instant::from_millis(4000),
            at(12.0),
            0.0,
            &mut dets,
            0,
            |_| false,
        );
        assert_eq!(n, 0);
        assert_eq!(m.stats().passed, 1);
    }

    #[test]
    fn dry_ground_expiry_and_a_turn() {
        let mut m = WaterMemory::new();
        let mut dets = [Detection::default(); 8];
        dets[0] = water(10.0, 0.0);
        m.cycle(Instant::from_millis(0), at(0.0), 0.0, &mut dets, 1, |_| {
            false
        });
        // The laser now sees dry ground there: forgotten.
        let n = m.cycle(
            Instant::from_millis(100),
            at(0.0),
            0.0,
            &mut dets,
            0,
            |_| true,
        );
        assert_eq!((n, m.stats().dried), (0, 1));
        // Seen again, then the vehicle stands and turns left by 90°: the puddle is to its
        // right, its box turned with it.
        dets[0] = water(10.0, 0.0);
        m.cycle(
            Instant::from_millis(200),
            at(0.0),
            0.0,
            &mut dets,
            1,
            |_| false,
        );
        let turned = Pose2 {
            x: 0.0,
            y: 0.0,
            yaw: core::f32::consts::FRAC_PI_2,
        };
        let n = m.cycle(
            Instant::from_millis(300),
            turned,
            -100.0,
            &mut dets,
            0,
            |_| false,
        );
        assert_eq!(n, 1);
        assert!(
            dets[0].x.abs() < 1e-3 && (dets[0].y + 10.0).abs() < 1e-3,
            "{:?}",
            dets[0]
        );
        assert!((dets[0].yaw + core::f32::consts::FRAC_PI_2).abs() < 1e-4);
        // Not seen for longer than the memory holds: forgotten.
        let n = m.cycle(
            Instant::from_millis(10_400),
            turned,
            -100.0,
            &mut dets,
            0,
            |_| false,
        );
        assert_eq!((n, m.stats().expired), (0, 1));
    }

    #[test]
    fn seen_again_refreshes_not_duplicates_and_a_full_table_evicts_the_oldest() {
        let mut m = WaterMemory::new();
        let mut dets = [Detection::default(); 8];
        dets[0] = water(10.0, 0.0);
        m.cycle(Instant::from_millis(0), at(0.0), 0.0, &mut dets, 1, |_| {
            false
        });
        // Seen again 0.5 m farther (its near edge left the sweep): one region holding both.
        dets[0] = water(10.5, 0.0);
        let later = Instant::from_millis(100);
        let n = m.cycle(later, at(0.0), 0.0, &mut dets, 1, |_| false);
        assert_eq!(n, 1);
        assert_eq!(m.slots.iter().flatten().count(), 1);
        let d = dets[0];
        assert!(
            (d.x - 0.5 * d.length - 8.5).abs() < 1e-4,
            "near edge kept: {d:?}"
        );
        assert!(
            (d.x + 0.5 * d.length - 12.0).abs() < 1e-4,
            "far edge grown: {d:?}"
        );
        // Nine distinct puddles in one cycle into eight slots: one eviction, counted.
        let mut many = [Detection::default(); 12];
        for (k, d) in many.iter_mut().enumerate().take(9) {
            *d = water(10.0 + 10.0 * k as f32, 0.0);
        }
        let mut m = WaterMemory::new();
        let n = m.cycle(Instant::from_millis(0), at(0.0), 0.0, &mut many, 9, |_| {
            false
        });
        assert_eq!(n, 8);
        assert_eq!(m.stats().evicted, 1);
        let n = m.cycle(
            Instant::from_millis(100),
            at(0.0),
            0.0,
            &mut many,
            0,
            |_| false,
        );
        assert_eq!(n, 8);
        // A non-finite region is refused and counted.
        let mut bad = [Detection::default(); 8];
        bad[0] = water(f32::NAN, 0.0);
        let mut m = WaterMemory::new();
        let n = m.cycle(Instant::from_millis(0), at(0.0), 0.0, &mut bad, 1, |_| {
            false
        });
        assert_eq!((n, m.stats().refused), (0, 1));
        let n = m.cycle(Instant::from_millis(100), at(0.0), 0.0, &mut bad, 0, |_| {
            false
        });
        assert_eq!(n, 0);
    }
}
