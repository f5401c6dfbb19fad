//! Ground remembered where it was seen: the ground patches of earlier cycles, held at their
//! place in the local pose's frame, become ground measurements in the patches the sensor does
//! not see now.
//!
//! Why: a scanner mounted on the vehicle sees no road within metres of it (the MRS1104 of the
//! simulated street, 1 m up and pitched 3°, none within ~8 m), and the lower envelope treats
//! an empty patch as no evidence. A person standing there with no ground return within the
//! opening's window is its own lowest surface and passes as ground. The vehicle's footprint
//! ([`super::KnownGround`]) answers that up to about a metre beside the vehicle; beyond it
//! the road was seen seconds earlier, when it lay ahead, and has not moved since. So each
//! cycle every patch the segmentation accepted as a ground measurement is remembered (its
//! centre placed in the local pose's frame, its height), and the next cycles seed the
//! remembered heights into the patches of their lattice that hold no return, exactly as the
//! footprint is seeded. A patch with returns is always measured afresh: memory never overrides
//! what the sensor sees, only fills what it cannot.
//!
//! A remembered patch is forgotten after the vehicle has travelled
//! [`GroundMemoryParams::max_travel_m`] since it was seen (odometry drifts with distance) or
//! after [`GroundMemoryParams::max_age`] (a yaw-rate bias turns even a standing vehicle's
//! frame), and when a newer one falls in the same patch. It keeps the place and time of its
//! last measurement while it is carried from cycle to cycle, so being re-seeded does not make
//! it younger, and nearest-patch re-binning does not drag it along with the vehicle.
//!
//! No allocation, no panic: storage comes from the caller (one record per patch of the
//! budgeted lattice, `memory.toml [ground] max_patches`, three times).

use super::{GroundMap, KnownGround};
use crate::config::budget::GROUND_MAX_PATCHES;
use crate::perception::grid::GridGeometry;
use crate::perception::pose::Pose2;
use crate::time::{Duration, Instant};

/// No remembered patch seeds this patch.
const NONE: u32 = u32::MAX;

/// Height a remembered patch may differ from the vehicle's ground beyond the grade bound
/// (m): a kerb, the road's camber.
const GRADE_SLACK_M: f32 = 0.1;

/// One remembered ground patch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RememberedPatch {
    /// Patch centre in the local pose's frame (m).
    pub x: f32,
    /// Patch centre in the local pose's frame (m).
    pub y: f32,
    /// Ground height in the vehicle frame when it was measured (m).
    pub z: f32,
    /// The vehicle's odometer when it was measured (m).
    pub odo_m: f32,
    /// When it was measured.
    pub at: Instant,
}

impl RememberedPatch {
    /// An unused record.
    pub const EMPTY: RememberedPatch = RememberedPatch {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        odo_m: 0.0,
        at: Instant { micros: 0 },
    };
}

/// When a remembered patch is forgotten, and when it is not believed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundMemoryParams {
    /// Largest grade between the vehicle (z = 0 under it) and a remembered patch for it to be
    /// seeded: `|z| ≤ max_grade · distance + 0.1 m`. Default 0.2, the ground fill's
    /// `GroundConfig::fill_max_grade`. The pose is planar: a height remembered in the vehicle
    /// frame of its moment is off by the change of pitch since times the distance (driving
    /// onto a ramp); this bound keeps such heights out where they would be implausible.
    pub max_grade: f32,
    /// Distance travelled since it was seen (m). Default 20 m: odometry from wheel speed and
    /// yaw rate drifts about 1–2 % of the distance, 0.2–0.4 m here, under half a patch.
    pub max_travel_m: f32,
    /// Time since it was seen. Default 30 s.
    pub max_age: Duration,
}

impl Default for GroundMemoryParams {
    fn default() -> Self {
        Self {
            max_grade: 0.2,
            max_travel_m: 20.0,
            max_age: Duration::from_millis(30_000),
        }
    }
}

/// Counts of the last cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GroundMemoryStats {
    /// Remembered patches held after the cycle.
    pub held: u32,
    /// Empty patches of this cycle's lattice given a remembered height.
    pub seeded: u32,
}

/// The memory on caller storage: `held`, `next` and `seeded` each need at least the lattice's
/// patch count ([`GroundMap::PATCH_STORAGE_LEN`]); with less the memory stays empty.
pub struct GroundMemory<'a> {
    held: &'a mut [RememberedPatch],
    next: &'a mut [RememberedPatch],
    seeded: &'a mut [u32],
    n_held: usize,
    odo_m: f32,
    last_pose: Option<Pose2>,
    params: GroundMemoryParams,
    stats: GroundMemoryStats,
}

impl<'a> GroundMemory<'a> {
    /// Records of each of the three storages the budget asks for (one per patch).
    pub const STORAGE_LEN: usize = GROUND_MAX_PATCHES;
    /// Bytes of the budgeted storage (region `ground`).
    pub const BYTES: usize = Self::STORAGE_LEN
        * (2 * core::mem::size_of::<RememberedPatch>() + core::mem::size_of::<u32>());

    /// An empty memory.
    pub fn new(
        params: GroundMemoryParams,
        held: &'a mut [RememberedPatch],
        next: &'a mut [RememberedPatch],
        seeded: &'a mut [u32],
    ) -> Self {
        Self {
            held,
            next,
            seeded,
            n_held: 0,
            odo_m: 0.0,
            last_pose: None,
            params,
            stats: GroundMemoryStats::default(),
        }
    }

    /// Counts of the last cycle.
    pub fn stats(&self) -> GroundMemoryStats {
        self.stats
    }

    /// Forget everything (a jump of the local pose, a new drive).
    pub fn clear(&mut self) {
        self.n_held = 0;
        self.last_pose = None;
        self.stats = GroundMemoryStats::default();
    }

    /// Seed the remembered heights into the empty patches of `map`'s binned lattice (laid for
    /// `geom`), the vehicle at `pose` (local pose) at `now`; patches inside `known` are left
    /// to it. Call between [`GroundMap::bin_points`] and [`GroundMap::segment_binned`].
    pub fn seed(
        &mut self,
        map: &mut GroundMap<'_>,
        geom: &GridGeometry,
        known: Option<&KnownGround>,
        pose: Pose2,
        now: Instant,
    ) {
        if let Some(p) = self.last_pose {
            let d = libm::hypotf(pose.x - p.x, pose.y - p.y);
            if d.is_finite() {
                self.odo_m += d;
            }
        }
        self.last_pose = Some(pose);
        self.stats.seeded = 0;
        let np = map.patch_count();
        if np > self.seeded.len() || np > self.next.len() {
            self.n_held = 0;
            return;
        }
        let seeded = &mut self.seeded[..np];
        seeded.fill(NONE);
        // The newest remembered patch of each lattice patch.
        for (k, e) in self.held[..self.n_held].iter().enumerate() {
            if self.odo_m - e.odo_m > self.params.max_travel_m
                || now.since(e.at) > self.params.max_age
            {
                continue;
            }
            let (x, y) = pose.to_vehicle(e.x, e.y);
            if known.is_some_and(|g| g.contains(x, y))
                || e.z.abs() > self.params.max_grade * libm::hypotf(x, y) + GRADE_SLACK_M
            {
                continue;
            }
            let Some(i) = map.patch_at(geom, x, y) else {
                continue;
            };
            let slot = &mut seeded[i];
            if *slot == NONE || self.held[*slot as usize].at < e.at {
                *slot = k as u32;
            }
        }
        for (i, slot) in seeded.iter_mut().enumerate() {
            if *slot == NONE {
                continue;
            }
            if map.seed_empty_patch(i, self.held[*slot as usize].z) {
                self.stats.seeded += 1;
            } else {
                *slot = NONE; // the sensor sees this patch now
            }
        }
    }

    /// Remember the ground measurements of `map`'s last segmentation (after
    /// [`GroundMap::segment_binned`]), the vehicle at `pose` at `now`: freshly measured
    /// patches with this place and time, re-seeded ones with their own.
    pub fn remember(
        &mut self,
        map: &GroundMap<'_>,
        geom: &GridGeometry,
        known: Option<&KnownGround>,
        pose: Pose2,
        now: Instant,
    ) {
        let np = map.patch_count();
        if np > self.seeded.len() || np > self.next.len() {
            self.n_held = 0;
            return;
        }
        let mut n = 0;
        for i in 0..np {
            let Some(z) = map.patch_ground(i) else {
                continue;
            };
            let entry = match self.seeded[i] {
                NONE => {
                    let (cx, cy) = map.patch_center(geom, i);
                    if known.is_some_and(|g| g.contains(cx, cy)) {
                        continue;
                    }
                    let (x, y) = pose.to_world(cx, cy);
                    RememberedPatch {
                        x,
                        y,
                        z,
                        odo_m: self.odo_m,
                        at: now,
                    }
                }
                k => self.held[k as usize],
            };
            self.next[n] = entry;
            n += 1;
        }
        core::mem::swap(&mut self.held, &mut self.next);
        self.n_held = n;
        self.stats.held = n as u32;
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests_support::{far_road_from, torso_at};
    use super::super::{GroundCell, GroundConfig, GroundPatch};
    use super::*;
    use crate::config::Roi;
    use crate::perception::grid::NO_CELL;
    use crate::point::Point;

    struct Store {
        cells: Vec<GroundCell>,
        patches: Vec<GroundPatch>,
        held: Vec<RememberedPatch>,
        next: Vec<RememberedPatch>,
        seeded: Vec<u32>,
    }

    impl Store {
        /// A map and a memory of `params` on this storage.
        fn parts(&mut self, params: GroundMemoryParams) -> (GroundMap<'_>, GroundMemory<'_>) {
            let map = GroundMap::new(&mut self.cells, &mut self.patches);
            let mem = GroundMemory::new(params, &mut self.held, &mut self.next, &mut self.seeded);
            (map, mem)
        }
    }

    fn store() -> Store {
        Store {
            cells: vec![GroundCell::UNKNOWN; GroundMap::STORAGE_LEN],
            patches: vec![GroundPatch::EMPTY; GroundMap::PATCH_STORAGE_LEN],
            held: vec![RememberedPatch::EMPTY; GroundMap::PATCH_STORAGE_LEN],
            next: vec![RememberedPatch::EMPTY; GroundMap::PATCH_STORAGE_LEN],
            seeded: vec![0; GroundMap::PATCH_STORAGE_LEN],
        }
    }

    /// One cycle: bin `pts`, seed from `mem` (if any), segment, remember; returns how many of
    /// the points from `split` on are called ground.
    fn cycle(
        map: &mut GroundMap<'_>,
        mem: Option<&mut GroundMemory<'_>>,
        cfg: &GroundConfig,
        pts: &[Point],
        split: usize,
        pose: Pose2,
        now: Instant,
    ) -> usize {
        let geom = GridGeometry::new(Roi::default(), 0.1, 0.1).unwrap();
        let mut pc = vec![NO_CELL; pts.len()];
        map.bin_points(&geom, cfg, pts, &mut pc);
        let known = cfg.known_ground;
        match mem {
            Some(m) => {
                m.seed(map, &geom, known.as_ref(), pose, now);
                map.segment_binned(&geom, cfg).unwrap();
                m.remember(map, &geom, known.as_ref(), pose, now);
            }
            None => {
                map.segment_binned(&geom, cfg).unwrap();
            }
        }
        pts[split..]
            .iter()
            .zip(&pc[split..])
            .filter(|(p, &c)| c != NO_CELL && map.is_ground(c as usize, p.z))
            .count()
    }

    /// The simulated street's blind zone: the scanner sees the road only from 9 m ahead.
    /// Earlier the road 1–2 m beside where the vehicle now stands was seen from 7 m back;
    /// now a person's torso (0.8–1.7 m) stands 1.5 m beside the vehicle's side, 1.3 m ahead of
    /// the bumper, where the footprint no longer reaches. Without memory its lower returns are
    /// ground; with it none is, and the far road stays ground.
    #[test]
    fn the_road_seen_earlier_keeps_a_person_beside_the_vehicle_an_obstacle() {
        let cfg = GroundConfig {
            known_ground: Some(KnownGround::vehicle(3.6, 2.0)),
            ..GroundConfig::default()
        };
        let mut s = store();
        let (mut map, mut mem) = s.parts(GroundMemoryParams::default());
        // 7 m back the road from 9 m ahead of that place covered where the person stands.
        let back = Pose2 {
            x: -7.0,
            y: 0.0,
            yaw: 0.0,
        };
        let t0 = Instant::from_millis(0);
        let road = far_road_from(9.05);
        cycle(&mut map, Some(&mut mem), &cfg, &road, road.len(), back, t0);
        assert!(mem.stats().held > 100, "{:?}", mem.stats());
        // Now: road again from 9 m, the torso 1.5 m beside the vehicle.
        let here = Pose2 {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        };
        let mut pts = far_road_from(9.05);
        let split = pts.len();
        torso_at(&mut pts, 4.9, 2.5);
        let t1 = Instant::from_millis(1400);
        let mut s2 = store();
        let mut plain = GroundMap::new(&mut s2.cells, &mut s2.patches);
        let without = cycle(&mut plain, None, &cfg, &pts, split, here, t1);
        assert!(
            without >= 50,
            "without memory: {without} torso returns ground"
        );
        let with = cycle(&mut map, Some(&mut mem), &cfg, &pts, split, here, t1);
        assert!(mem.stats().seeded > 50, "{:?}", mem.stats());
        assert_eq!(with, 0, "with memory: {with} torso returns ground");
        let far = cycle(&mut map, Some(&mut mem), &cfg, &pts, 0, here, t1);
        assert_eq!(far, split, "the far road stays ground");
    }

    /// A remembered patch is forgotten after the travel or the age limit, and never replaces
    /// a patch that holds returns.
    #[test]
    fn remembered_ground_is_forgotten_by_distance_and_time_and_never_overrides_returns() {
        let cfg = GroundConfig::default();
        let params = GroundMemoryParams {
            max_travel_m: 5.0,
            max_age: Duration::from_millis(2000),
            ..GroundMemoryParams::default()
        };
        let road = far_road_from(9.05);
        let none: [Point; 0] = [];
        // One cycle on `pts` with the vehicle at x = `x` at `ms`: patches seeded.
        let step = |map: &mut GroundMap<'_>, mem: &mut GroundMemory<'_>, pts: &[Point], x, ms| {
            let pose = Pose2 {
                x,
                y: 0.0,
                yaw: 0.0,
            };
            cycle(map, Some(mem), &cfg, pts, 0, pose, Instant::from_millis(ms));
            mem.stats().seeded
        };
        let mut s = store();
        let (mut map, mut mem) = s.parts(params);
        step(&mut map, &mut mem, &road, 0.0, 0);
        assert!(mem.stats().held > 100);
        // The same road seen again: every patch holds returns, nothing is seeded.
        assert_eq!(step(&mut map, &mut mem, &road, 0.0, 100), 0);
        // Nothing seen, 4 m on: the remembered road is seeded (it moved 4 m back in the
        // vehicle frame), 1 s later still; 2 m further (6 m travelled) it is forgotten.
        assert!(step(&mut map, &mut mem, &none, 4.0, 200) > 100);
        assert!(step(&mut map, &mut mem, &none, 4.0, 1200) > 100);
        assert_eq!(
            step(&mut map, &mut mem, &none, 6.0, 1300),
            0,
            "forgotten after 6 m"
        );
        // Standing still: forgotten after the age limit.
        let mut s = store();
        let (mut map, mut mem) = s.parts(params);
        step(&mut map, &mut mem, &road, 0.0, 0);
        assert!(step(&mut map, &mut mem, &none, 0.0, 1900) > 100);
        assert_eq!(
            step(&mut map, &mut mem, &none, 0.0, 2100),
            0,
            "forgotten after 2.1 s"
        );
    }

    /// A remembered height steeper from the vehicle than the grade bound is not seeded: the
    /// same road remembered 1 m higher (as after a change of pitch) seeds nothing within 4.5 m
    /// of the vehicle and the far part still.
    #[test]
    fn a_remembered_height_steeper_than_the_grade_bound_is_not_seeded() {
        let cfg = GroundConfig::default();
        let mut s = store();
        let (mut map, mut mem) = s.parts(GroundMemoryParams::default());
        let raised: Vec<Point> = far_road_from(1.05)
            .into_iter()
            .map(|p| Point { z: 1.0, ..p })
            .collect();
        let at = |x: f32| Pose2 {
            x,
            y: 0.0,
            yaw: 0.0,
        };
        cycle(
            &mut map,
            Some(&mut mem),
            &cfg,
            &raised,
            0,
            at(0.0),
            Instant::from_millis(0),
        );
        let none: [Point; 0] = [];
        cycle(
            &mut map,
            Some(&mut mem),
            &cfg,
            &none,
            0,
            at(0.0),
            Instant::from_millis(100),
        );
        let geom = GridGeometry::new(Roi::default(), 0.1, 0.1).unwrap();
        let (mut near, mut far) = (0, 0);
        for i in 0..map.patch_count() {
            if map.patch_ground(i).is_some() {
                let (x, y) = map.patch_center(&geom, i);
                if libm::hypotf(x, y) < 4.5 {
                    near += 1;
                } else {
                    far += 1;
                }
            }
        }
        assert_eq!(near, 0, "seeded within 4.5 m");
        assert!(far > 100, "the far part: {far}");
    }

    /// Storage shorter than the lattice: the memory stays empty, nothing panics.
    #[test]
    fn short_storage_keeps_the_memory_empty() {
        let cfg = GroundConfig::default();
        let mut s = store();
        let mut map = GroundMap::new(&mut s.cells, &mut s.patches);
        let mut held = [RememberedPatch::EMPTY; 4];
        let mut next = [RememberedPatch::EMPTY; 4];
        let mut seeded = [0u32; 4];
        let mut mem = GroundMemory::new(
            GroundMemoryParams::default(),
            &mut held,
            &mut next,
            &mut seeded,
        );
        let road = far_road_from(9.05);
        let pose = Pose2 {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        };
        for ms in [0, 100] {
            let now = Instant::from_millis(ms);
            cycle(&mut map, Some(&mut mem), &cfg, &road, 0, pose, now);
        }
        assert_eq!(mem.stats(), GroundMemoryStats::default());
    }
}
