//! The merge-back's scan-line gap join (`MergeBack::scan_gap_deg`, session 12) on scenes
//! ray-cast as a 64-beam sensor 1.73 m above a flat ground sees them (HDL-64E-like: rings
//! every 0.4° from −24° to +2°, returns every 0.2° of azimuth):
//! - a car seen from behind at 10 m whose returns over 3.4° of azimuth are missing on every
//!   ring (a lost packet): two pieces 0.6 m apart, beyond the merge-back's reach there
//!   (0.5 m); without the join they are two obstacles, with it one;
//! - a pedestrian 0.5 m beside the end of a small car seen broadside, at the same range, no
//!   returns missing (together they fit one car's footprint): two obstacles with the join,
//!   since through the gap the sensor sees the ground behind, which no gap of missing
//!   returns shows; with no ground returned behind them (a dark road) the join takes it.
//!
//! Synthetic, no data needed.

use ugv_perception::perception::detect::{DetectConfig, Detector, DetectorStorage, Obstacle};
use ugv_perception::point::Point;

mod raycast_support;
use raycast_support::{centred_in, scan, Aabb, GROUND};

/// A car 4.4 × 1.7 m, 1.5 m tall (its body from 0.25 m above the ground), rear face at x = 10.
const CAR: Aabb = [10.0, 14.4, -0.85, 0.85, GROUND + 0.25, GROUND + 1.5];

fn run(scan_gap_deg: f32, points: &[Point]) -> Vec<Obstacle> {
    let mut cfg = DetectConfig::default();
    cfg.merge_back.as_mut().unwrap().scan_gap_deg = scan_gap_deg;
    let mut storage = DetectorStorage::new();
    let mut det = Detector::new(cfg, storage.buffers()).unwrap();
    det.process(points).to_vec()
}

#[test]
fn two_pieces_of_a_car_across_a_lost_packet_join() {
    // 3.4° missing at 10 m: 0.6 m of the rear face and the roof behind it (y −0.28 … 0.32).
    let pts = scan(&[CAR], 40.0, |az, _, _| !(-1.6..1.8).contains(&az));
    let gap = pts
        .iter()
        .filter(|p| (10.0..10.2).contains(&p.x) && p.z > GROUND + 0.3)
        .map(|p| p.y)
        .fold((f32::NEG_INFINITY, f32::INFINITY), |(lo, hi), y| {
            (
                if y < 0.0 { lo.max(y) } else { lo },
                if y > 0.0 { hi.min(y) } else { hi },
            )
        });
    assert!(gap.1 - gap.0 > 0.55, "gap {gap:?}");
    let without = run(0.0, &pts);
    assert_eq!(centred_in(&without, &CAR, 0.3), 2, "{without:#?}");
    let with = run(4.0, &pts);
    assert_eq!(centred_in(&with, &CAR, 0.3), 1, "{with:#?}");
    // The joined obstacle spans the car's width.
    let car = with
        .iter()
        .find(|o| centred_in(&[**o], &CAR, 0.3) == 1)
        .unwrap();
    assert!(car.bbox.length.max(car.bbox.width) > 1.5, "{car:?}");
}

#[test]
fn a_pedestrian_half_a_metre_beside_a_car_s_end_stays_apart() {
    // A small car (3.2 m, KITTI's smallest are 3.1 m) seen broadside at 10 m, so that the
    // pedestrian and the car together still fit one car's footprint (4.2 × 1.7 m) and only
    // the gap tells them apart; the pedestrian 0.5 × 0.5 m, 1.75 m tall, 0.5 m beside the
    // car's end, its front at the car's side (the same range).
    let car: Aabb = [10.0, 11.7, -1.6, 1.6, GROUND + 0.25, GROUND + 1.5];
    let ped: Aabb = [10.0, 10.5, 2.1, 2.6, GROUND, GROUND + 1.75];
    let pts = scan(&[car, ped], 40.0, |_, _, _| true);
    for gap in [0.0, 4.0] {
        let obs = run(gap, &pts);
        assert_eq!(centred_in(&obs, &ped, 0.2), 1, "gap {gap}: {obs:#?}");
        // (The car itself comes as its side and its roof line, 0.9 m behind: two pieces.)
        assert!(centred_in(&obs, &car, 0.3) >= 1, "gap {gap}: {obs:#?}");
        assert!(
            obs.iter()
                .all(|o| centred_in(&[*o], &ped, 0.2) == 0 || o.bbox.length < 1.2),
            "gap {gap}: {obs:#?}"
        );
    }
    // What keeps it apart is what the sensor sees through the gap: with no ground returned
    // beyond 12 m (a black, wet road) nothing says the gap is not one of missing returns,
    // and the join takes the pedestrian (a limit of the rule, shown here so that this test
    // fails when the shadow test stops working).
    let dark = scan(&[car, ped], 12.0, |_, _, _| true);
    assert_eq!(centred_in(&run(0.0, &dark), &ped, 0.2), 1);
    assert_eq!(centred_in(&run(4.0, &dark), &ped, 0.2), 0);
}
