//! The merge-back's car-extent join (`MergeBack::car_extent`, session 13; `eval
//! --merge-car-extent`, off by default) on scenes ray-cast as a 64-beam sensor 1.73 m above
//! a flat ground sees them (HDL-64E-like: rings every 0.4° from −24° to +2°, returns every
//! 0.2° of azimuth):
//! - a car seen end-on from behind-left at 10 m, its left side at a grazing 4–5°, that lost
//!   every return more than 0.4 m behind its rear but a bit of the side's upper part 2.4–3.5 m
//!   behind it (as 30 % dropout in runs loses them, README *(session 13)*): its rear with
//!   the side's start, and 2 m behind, beyond the merge-back's reach, a bit of the side's
//!   upper part (the Argoverse 2 car at (10.64, 0.59) under `--dropout 0.3,20`). Without the
//!   join two obstacles, with it one: the bit lies inside the car the rear would be;
//! - a pedestrian 0.5 m beside that car's side (no returns lost): two obstacles with the
//!   join as without it (a person-shaped piece is never taken by it, and it stands off the
//!   car's outline).
//!
//! Synthetic, no data needed.

use ugv_perception::perception::detect::{DetectConfig, Detector, DetectorStorage, Obstacle};
use ugv_perception::point::Point;

mod raycast_support;
use raycast_support::{centred_in, scan, Aabb, GROUND};

/// A car 4.4 × 1.7 m, 1.5 m tall (its body from 0.25 m above the ground), rear face at
/// x = 10, its left side at y = −0.9 (seen at 4–5° from the sensor).
const CAR: Aabb = [10.0, 14.4, -2.6, -0.9, GROUND + 0.25, GROUND + 1.5];

fn run(car_extent: bool, points: &[Point]) -> Vec<Obstacle> {
    let mut cfg = DetectConfig::default();
    cfg.merge_back.as_mut().unwrap().car_extent = car_extent;
    let mut storage = DetectorStorage::new();
    let mut det = Detector::new(cfg, storage.buffers()).unwrap();
    det.process(points)
        .iter()
        .filter(|o| o.verdict.keep)
        .copied()
        .collect()
}

#[test]
fn an_end_on_car_that_lost_its_side_s_middle_is_one_obstacle() {
    // Lost: every return more than 0.4 m behind the rear but those 2.4–3.5 m behind it
    // and more than 1.0 m above the ground: left is a 1.1 m bit of the side's upper part,
    // 2.0 m behind the rest.
    let lost = |p: &Point| {
        let behind = p.x - CAR[0];
        behind > 0.4 && !((2.4..3.5).contains(&behind) && p.z > GROUND + 1.0)
    };
    let pts = scan(&[CAR], 40.0, |_, p, object| !(object && lost(p)));
    let bit = pts
        .iter()
        .filter(|p| p.x > CAR[0] + 2.3 && p.z > GROUND + 0.2 && p.x < CAR[1])
        .count();
    assert!(bit >= 5, "the far bit holds {bit} returns");
    let without = run(false, &pts);
    assert_eq!(centred_in(&without, &CAR, 0.3), 2, "{without:#?}");
    let with = run(true, &pts);
    assert_eq!(centred_in(&with, &CAR, 0.3), 1, "{with:#?}");
}

#[test]
fn a_pedestrian_half_a_metre_beside_a_car_s_side_stays_apart() {
    // The pedestrian 0.5 × 0.5 m, 1.75 m tall, 0.5 m left of the car's side, 1 m behind its
    // rear: beside the car, off its outline.
    let ped: Aabb = [11.0, 11.5, -0.4, 0.1, GROUND, GROUND + 1.75];
    let pts = scan(&[CAR, ped], 40.0, |_, _, _| true);
    for on in [false, true] {
        let obs = run(on, &pts);
        assert_eq!(centred_in(&obs, &ped, 0.2), 1, "join {on}: {obs:#?}");
        assert!(centred_in(&obs, &CAR, 0.3) >= 1, "join {on}: {obs:#?}");
        assert!(
            obs.iter()
                .all(|o| centred_in(&[*o], &ped, 0.2) == 0 || o.bbox.length < 1.2),
            "join {on}: {obs:#?}"
        );
    }
}
