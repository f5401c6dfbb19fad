//! What the dilation joins, taken apart again (issue 12, ask 1), on real and synthetic data:
//! - a real KITTI pedestrian cut-out placed 0.6 m beside a real KITTI car cut-out, on a flat
//!   synthetic ground: without the second pass they are one component; with it, two
//!   obstacles centred on each;
//! - a pedestrian under an awning (synthetic): the overhang cut keeps the pedestrian's box;
//! - the same pedestrian 0.25 m from the car, closer than the coarse pass's gap: one obstacle
//!   without the person pass, two with it;
//! - no labelled car of the dev set is split into more obstacles than without the pass,
//!   counted by obstacles centred in its box and (fairer) by obstacles holding its own points;
//! - a short person at 24 m beside a wall, as a 32-beam sensor sees it (top return 1.05 m):
//!   lost with the fixed person gates, kept with the range-dependent ones.
//! - a real pedestrian 0.3 m beside an L-shaped hedge: merged when the person pass's
//!   clearance is judged against the whole hedge's rectangle, kept with the local window.
//! - the merge-back joins some dev car's fragments again and puts no dev car in more pieces.
//! - a real pedestrian 0.3 m before a hedge band with lone returns around it: merged by the
//!   rectangle clearance, cut out by the structure rule; a 2.6 m post there is not.
//!
//! Reads KITTI / Argoverse 2 from `$UGV_SHARED_DATA/lidar` or `../shared/data/lidar`;
//! prints SKIPPED and passes when they are absent.

use std::path::PathBuf;
use ugv_perception::perception::detect::{
    DetectConfig, Detector, DetectorStorage, Obstacle, SplitConfig,
};
use ugv_perception::point::Point;
use ugv_perception::tools::dataset::{self, Class, Labelled, LabelledFrame};

fn data_dir() -> Option<PathBuf> {
    let p = std::env::var_os("UGV_SHARED_DATA")
        .map(|d| PathBuf::from(d).join("lidar"))
        .or_else(dataset::shared_lidar_dir)?;
    p.is_dir().then_some(p)
}

/// Points inside `l` (grown by 0.2 m sideways) more than 0.15 m above its bottom.
fn cut_out(f: &LabelledFrame, l: &Labelled) -> Vec<Point> {
    let grown = Labelled {
        size: [l.size[0] + 0.4, l.size[1] + 0.4, l.size[2] + 0.2],
        ..*l
    };
    let bottom = l.center[2] - l.size[2] * 0.5;
    f.points
        .iter()
        .filter(|p| grown.contains(p) && p.z > bottom + 0.15)
        .copied()
        .collect()
}

/// A flat ground of points at height `z` every 0.12 m over x 0–20, y ±10.
fn flat_ground(z: f32) -> Vec<Point> {
    let mut v = Vec::new();
    for i in 0..167 {
        for j in 0..167 {
            v.push(Point::new(i as f32 * 0.12, -10.0 + j as f32 * 0.12, z, 0.2));
        }
    }
    v
}

fn run(cfg: DetectConfig, points: &[Point]) -> Vec<Obstacle> {
    let mut storage = DetectorStorage::new();
    let mut det = Detector::new(cfg, storage.buffers()).unwrap();
    det.process(points).to_vec()
}

fn near(obs: &[Obstacle], x: f32, y: f32, r: f32) -> usize {
    obs.iter()
        .filter(|o| (o.bbox.x - x).hypot(o.bbox.y - y) <= r)
        .count()
}

/// The KITTI and Argoverse 2 dev frames.
fn kitti_and_argoverse_frames(d: &std::path::Path) -> Vec<LabelledFrame> {
    let mut frames = kitti_frames(d);
    frames.extend(dataset::load_argoverse(&d.join("argoverse2")).unwrap());
    frames
}

/// `cfg` with the all-around ROI (±20 m).
fn all_around(cfg: DetectConfig) -> DetectConfig {
    DetectConfig {
        roi: ugv_perception::config::Roi {
            x_min: -20.0,
            x_max: 20.0,
            y_min: -20.0,
            y_max: 20.0,
            ..Default::default()
        },
        ..cfg
    }
}

fn kitti_frames(d: &std::path::Path) -> Vec<LabelledFrame> {
    dataset::load_kitti(&d.join("kitti_full/training")).unwrap()
}

/// A real KITTI pedestrian cut-out placed `gap` m from the side facing the sensor of a real
/// KITTI car cut-out (the car and the pedestrian with most points, 5–18 m ahead), its feet on
/// the same ground as the car's wheels, on a flat synthetic ground. Returns the points, the
/// pedestrian's new centre and the car's label; `None` without the data.
fn pedestrian_beside_car(gap: f32) -> Option<(Vec<Point>, [f32; 2], Labelled)> {
    let d = data_dir()?;
    let frames = kitti_frames(&d);
    let pick = |class: Class| {
        frames
            .iter()
            .flat_map(|f| f.labels.iter().map(move |l| (f, l)))
            .filter(|(_, l)| l.class == class && (5.0..18.0).contains(&l.center[0]))
            .map(|(f, l)| (cut_out(f, l), *l))
            .max_by_key(|(p, _)| p.len())
            .unwrap()
    };
    let (car_pts, car) = pick(Class::Car);
    let (ped_pts, ped) = pick(Class::Pedestrian);
    assert!(
        car_pts.len() > 300 && ped_pts.len() > 40,
        "{} {}",
        car_pts.len(),
        ped_pts.len()
    );
    let (c, s) = (car.yaw.cos(), car.yaw.sin());
    let lateral = [-s, c];
    let side = if car.center[1] > 0.0 { -1.0 } else { 1.0 };
    let offset = car.size[1] * 0.5 + gap + ped.size[1].max(ped.size[0]) * 0.5;
    let target = [
        car.center[0] + side * lateral[0] * offset,
        car.center[1] + side * lateral[1] * offset,
    ];
    let dz = (car.center[2] - car.size[2] * 0.5) - (ped.center[2] - ped.size[2] * 0.5);
    let mut points = flat_ground(car.center[2] - car.size[2] * 0.5);
    points.extend(car_pts.iter().copied());
    points.extend(ped_pts.iter().map(|p| {
        Point::new(
            p.x - ped.center[0] + target[0],
            p.y - ped.center[1] + target[1],
            p.z + dz,
            p.reflectance,
        )
    }));
    Some((points, target, car))
}

/// Two obstacles: one within 1 m of the pedestrian, the other within the eval gate of the car.
fn assert_apart(after: &[Obstacle], target: [f32; 2], car: &Labelled) {
    assert_eq!(after.len(), 2, "{after:?}");
    assert_eq!(near(after, target[0], target[1], 1.0), 1, "{after:?}");
    let car_obs: Vec<Obstacle> = after
        .iter()
        .filter(|o| near(&[**o], target[0], target[1], 1.0) == 0)
        .copied()
        .collect();
    let gate = (car.size[0] * 0.5).max(1.0);
    assert_eq!(
        near(&car_obs, car.center[0], car.center[1], gate),
        1,
        "{after:?}"
    );
}

#[test]
fn a_real_pedestrian_beside_a_real_car_comes_apart() {
    let Some((points, target, car)) = pedestrian_beside_car(0.6) else {
        println!("SKIPPED: ../shared/data/lidar not found");
        return;
    };
    let before = run(
        DetectConfig {
            split: None,
            ..DetectConfig::default()
        },
        &points,
    );
    // The fixture is the failure mode: the dilation alone joins them.
    assert_eq!(near(&before, target[0], target[1], 1.0), 0, "{before:?}");
    assert_apart(&run(DetectConfig::default(), &points), target, &car);
}

#[test]
fn the_person_pass_separates_a_pedestrian_a_quarter_metre_from_a_car() {
    let Some((points, target, car)) = pedestrian_beside_car(0.25) else {
        println!("SKIPPED: ../shared/data/lidar not found");
        return;
    };
    // Closer than the coarse pass's gap (0.2 m + 0.01 m per m of range): without the person
    // pass they stay one obstacle.
    let coarse_only = DetectConfig {
        split: Some(SplitConfig {
            person: None,
            ..SplitConfig::default()
        }),
        ..DetectConfig::default()
    };
    let before = run(coarse_only, &points);
    assert_eq!(near(&before, target[0], target[1], 1.0), 0, "{before:?}");
    assert_apart(&run(DetectConfig::default(), &points), target, &car);
}

#[test]
fn a_pedestrian_under_an_awning_keeps_its_own_box() {
    let mut points = flat_ground(-1.7);
    // Pedestrian: a 0.5 x 0.4 m column 1.75 m tall at (10, 2).
    for k in 0..18 {
        for a in 0..12 {
            let t = a as f32 / 12.0 * std::f32::consts::TAU;
            points.push(Point::new(
                10.0 + 0.25 * t.cos(),
                2.0 + 0.2 * t.sin(),
                -1.7 + 0.1 * k as f32,
                0.3,
            ));
        }
    }
    // Awning: a 6 x 4 m sheet 2.7 m above the ground, over the pedestrian and a kiosk wall.
    for i in 0..60 {
        for j in 0..40 {
            points.push(Point::new(
                8.0 + i as f32 * 0.1,
                0.5 + j as f32 * 0.1,
                1.0,
                0.5,
            ));
        }
    }
    // A wall at the awning's far edge, ground to awning.
    for i in 0..60 {
        for k in 0..27 {
            points.push(Point::new(
                8.0 + i as f32 * 0.1,
                4.5,
                -1.7 + k as f32 * 0.1,
                0.5,
            ));
        }
    }
    let before = run(
        DetectConfig {
            clearance_m: f32::INFINITY,
            report_rejected: true,
            ..DetectConfig::default()
        },
        &points,
    );
    let small = |o: &&Obstacle| o.bbox.length < 1.2 && o.bbox.height < 2.2;
    assert!(!before
        .iter()
        .filter(small)
        .any(|o| near(&[*o], 10.0, 2.0, 0.5) == 1));
    let after = run(DetectConfig::default(), &points);
    let ped: Vec<&Obstacle> = after
        .iter()
        .filter(small)
        .filter(|o| near(&[**o], 10.0, 2.0, 0.5) == 1)
        .collect();
    assert_eq!(ped.len(), 1, "{after:?}");
    assert!((ped[0].bbox.height - 1.7).abs() < 0.3, "{:?}", ped[0]);
}

/// A dev car the guards check: at least 100 points, its centre within 19 m all around.
fn guarded_car(f: &LabelledFrame, l: &Labelled) -> bool {
    l.class == Class::Car
        && l.count_inside(&f.points) >= 100
        && l.center[0].abs() <= 19.0
        && l.center[1].abs() <= 19.0
}

#[test]
fn no_labelled_car_is_split_by_the_second_pass() {
    let Some(d) = data_dir() else {
        println!("SKIPPED: ../shared/data/lidar not found");
        return;
    };
    let frames = kitti_and_argoverse_frames(&d);
    let all_around = all_around(DetectConfig::default());
    let mut cars = 0;
    for f in &frames {
        let with = run(all_around, &f.points);
        let without = run(
            DetectConfig {
                split: None,
                ..all_around
            },
            &f.points,
        );
        for l in f.labels.iter().filter(|l| guarded_car(f, l)) {
            cars += 1;
            let grown = Labelled {
                size: [l.size[0] + 0.6, l.size[1] + 0.6, l.size[2] + 0.6],
                ..*l
            };
            let inside = |obs: &[Obstacle]| {
                obs.iter()
                    .filter(|o| grown.contains(&Point::new(o.bbox.x, o.bbox.y, l.center[2], 0.0)))
                    .count()
            };
            assert!(
                inside(&with) <= inside(&without).max(1),
                "{}/{}: car at ({:.1}, {:.1}) in {} pieces (without the pass {})",
                f.source,
                f.name,
                l.center[0],
                l.center[1],
                inside(&with),
                inside(&without)
            );
        }
    }
    assert!(cars >= 20, "{cars} cars checked");
}

/// Kept obstacles holding a car's own points (obstacle points inside its label box): those
/// with at least max(10, a tenth) of them, for `cfg` on frame `f`. A neighbour separated off
/// the car, which the centre count of `no_labelled_car_is_split_by_the_second_pass` counts
/// as a piece, holds none of them.
fn pieces_by_own_points(cfg: DetectConfig, f: &LabelledFrame, cars: &[Labelled]) -> Vec<usize> {
    let mut storage = DetectorStorage::new();
    let mut det = Detector::new(cfg, storage.buffers()).unwrap();
    det.process(&f.points);
    let kept: Vec<u16> = det.obstacles().iter().map(|o| o.cluster).collect();
    cars.iter()
        .map(|l| {
            let mut per_label = std::collections::BTreeMap::<u16, usize>::new();
            for (i, p) in f.points.iter().enumerate() {
                let label = det.point_label(i);
                if l.contains(p) && kept.contains(&label) {
                    *per_label.entry(label).or_default() += 1;
                }
            }
            let own: usize = per_label.values().sum();
            per_label
                .values()
                .filter(|&&n| n >= 10.max(own / 10))
                .count()
        })
        .collect()
}

/// The fairer guard: no dev car (all around, ≥ 100 points) has its own points in more kept
/// obstacles with the split passes than without them.
#[test]
fn no_labelled_car_s_own_points_are_split_by_the_second_pass() {
    let Some(d) = data_dir() else {
        println!("SKIPPED: ../shared/data/lidar not found");
        return;
    };
    let frames = kitti_and_argoverse_frames(&d);
    let cfg = all_around(DetectConfig::default());
    let mut checked = 0;
    for f in &frames {
        let cars: Vec<Labelled> = f
            .labels
            .iter()
            .filter(|l| guarded_car(f, l))
            .copied()
            .collect();
        let with = pieces_by_own_points(cfg, f, &cars);
        let without = pieces_by_own_points(DetectConfig { split: None, ..cfg }, f, &cars);
        for ((l, a), b) in cars.iter().zip(&with).zip(&without) {
            checked += 1;
            assert!(
                *a <= (*b).max(1),
                "{}/{}: car at ({:.1}, {:.1}): its points in {a} obstacles (without the pass {b})",
                f.source,
                f.name,
                l.center[0],
                l.center[1],
            );
        }
    }
    assert!(checked >= 20, "{checked} cars checked");
}

/// Surface points of an axis-aligned box (sides and top every 0.1 m) on the ground at `z0`.
fn box_points(cx: f32, cy: f32, l: f32, w: f32, h: f32, z0: f32) -> Vec<Point> {
    let mut v = Vec::new();
    let (nl, nw, nh) = ((l / 0.1) as i32, (w / 0.1) as i32, (h / 0.1) as i32);
    for k in 0..=nh {
        let z = z0 + 0.3 + k as f32 * 0.1 * (h - 0.3) / h;
        for i in 0..=nl {
            let x = cx - l * 0.5 + i as f32 * 0.1;
            v.push(Point::new(x, cy - w * 0.5, z, 0.4));
            v.push(Point::new(x, cy + w * 0.5, z, 0.4));
        }
        for j in 0..=nw {
            let y = cy - w * 0.5 + j as f32 * 0.1;
            v.push(Point::new(cx - l * 0.5, y, z, 0.4));
            v.push(Point::new(cx + l * 0.5, y, z, 0.4));
        }
    }
    for i in 0..=nl {
        for j in 0..=nw {
            v.push(Point::new(
                cx - l * 0.5 + i as f32 * 0.1,
                cy - w * 0.5 + j as f32 * 0.1,
                z0 + h,
                0.4,
            ));
        }
    }
    v
}

#[test]
fn a_car_straddling_the_roi_edge_beside_a_wall_is_reported() {
    // ROI 0–20 m x ±10 m (default); a car centred 0.3 m beyond the left edge, a wall 1.2 m
    // further out.
    let mut points = flat_ground(-1.7);
    points.extend(
        flat_ground(-1.7)
            .iter()
            .map(|p| Point::new(p.x, p.y + 4.0, p.z, 0.2)),
    );
    points.extend(box_points(12.0, 10.3, 4.4, 1.8, 1.5, -1.7));
    for i in 0..250 {
        for k in 0..25 {
            points.push(Point::new(i as f32 * 0.1, 12.4, -1.6 + k as f32 * 0.1, 0.6));
        }
    }
    let after = run(DetectConfig::default(), &points);
    let car: Vec<&Obstacle> = after
        .iter()
        .filter(|o| near(&[**o], 12.0, 10.3, 1.0) == 1)
        .collect();
    assert_eq!(car.len(), 1, "{after:?}");
    assert!(
        car[0].bbox.length > 3.5 && car[0].bbox.width > 1.4,
        "{:?}",
        car[0]
    );
    // Without the margin the ROI cuts the car to a 0.6 m sliver.
    let before = run(
        DetectConfig {
            roi_margin_m: 0.0,
            ..DetectConfig::default()
        },
        &points,
    );
    assert!(
        before
            .iter()
            .all(|o| near(&[*o], 12.0, 10.3, 1.0) == 0 || o.bbox.width < 1.0),
        "{before:?}"
    );
}

/// A scene as a 32-beam spinning sensor 1.73 m above a flat ground sees it (beams 1.33°
/// apart, returns every 0.16° of azimuth, ring phase `phase_deg`): a person (an upright
/// cylinder of radius 0.3 m, `height` m tall) at range `range` straight ahead, and 0.3 m to
/// its left a wall 2 m high and 5 m long across the line of sight. Returns the points and
/// the person's centre.
fn far_person_beside_wall(range: f32, height: f32, phase_deg: f32) -> (Vec<Point>, [f32; 2]) {
    let h = 1.73f32;
    let rad = 0.3f32;
    let mut v = Vec::new();
    let wall_y0 = rad + 0.3;
    let az_step = 0.16f32.to_radians();
    for k in 0..32 {
        let e = -(k as f32 * 1.33 + phase_deg).to_radians();
        let mut az = -0.1f32;
        while az < 0.3 {
            let (c, s) = (az.cos(), az.sin());
            // Nearest hit along the ray: person's front, wall, else ground.
            let mut best: Option<(f32, f32)> = None; // (horizontal distance, height)
            let lateral = range * s;
            if lateral.abs() < rad {
                let d = range * c - (rad * rad - lateral * lateral).sqrt();
                let z = h + d * e.tan();
                if (0.0..=height).contains(&z) {
                    best = Some((d, z));
                }
            }
            let front = range - rad;
            if best.is_none() && s > 0.0 {
                // The wall lies on x = front, y in [wall_y0, wall_y0 + 5].
                let d = front / c;
                let y = d * s;
                let z = h + d * e.tan();
                if (wall_y0..=wall_y0 + 5.0).contains(&y) && (0.0..=2.0).contains(&z) {
                    best = Some((d, z));
                }
            }
            if best.is_none() && e < 0.0 {
                let d = h / -e.tan();
                if d < 40.0 {
                    best = Some((d, 0.0));
                }
            }
            if let Some((d, z)) = best {
                v.push(Point::new(d * c, d * s, z - h, 0.3));
            }
            az += az_step;
        }
    }
    // A dense flat ground around the scene, as the other tests use (the sparse ground rings
    // of a 32-beam sensor at this range are the ground segmentation's matter, not this test's).
    for i in 0..125 {
        for j in 0..84 {
            v.push(Point::new(
                range - 7.5 + i as f32 * 0.12,
                -3.0 + j as f32 * 0.12,
                -h,
                0.2,
            ));
        }
    }
    (v, [range, 0.0])
}

#[test]
fn a_far_short_person_beside_a_wall_is_kept_by_the_range_dependent_gates() {
    // At 24 m the beams over a 1.45 m person lie 0.56 m apart: its highest return is at
    // 1.05 m, below the fixed 1.2 m "top of a person" test, and it holds ~16 points.
    let (points, target) = far_person_beside_wall(24.0, 1.45, 0.3);
    let roi = ugv_perception::config::Roi {
        x_min: 0.0,
        x_max: 30.0,
        y_min: -10.0,
        y_max: 10.0,
        ..ugv_perception::config::Roi::default()
    };
    let with = |vertical_step_deg: f32| DetectConfig {
        roi,
        split: Some(SplitConfig {
            person: Some(ugv_perception::perception::detect::PersonSplit {
                vertical_step_deg,
                ..Default::default()
            }),
            ..SplitConfig::default()
        }),
        ..DetectConfig::default()
    };
    // A vertical step of 0 gives the fixed gates (1.2 m top, 10 points) of before.
    let fixed = run(with(0.0), &points);
    assert_eq!(near(&fixed, target[0], target[1], 1.0), 0, "{fixed:?}");
    let ranged = run(with(1.4), &points);
    assert_eq!(near(&ranged, target[0], target[1], 1.0), 1, "{ranged:?}");
    // The wall stays one obstacle, not cut into person-sized pieces.
    let on_wall = ranged
        .iter()
        .filter(|o| o.bbox.y > 0.9 && (o.bbox.x - target[0]).abs() < 1.0)
        .count();
    assert_eq!(on_wall, 1, "{ranged:?}");
}

/// A real KITTI pedestrian 0.3 m beside a hedge that runs round a corner (an L of two
/// 1.8 m-high walls, 10 m and 6 m long): the minimum-area rectangle of the hedge holds the
/// pedestrian, so the person pass's clearance test against the whole rest (the former rule)
/// gives the pedestrian back to the hedge; against the hedge's cells within 3 m of it
/// (`PersonSplit::clearance_window_m`, default) the pedestrian is kept.
#[test]
fn a_pedestrian_beside_a_hedge_round_a_corner_is_kept() {
    let Some(d) = data_dir() else {
        println!("SKIPPED: ../shared/data/lidar not found");
        return;
    };
    let (ped_pts, ped) = best_kitti_pedestrian(&d);
    let ground = -1.7;
    let bottom = ped.center[2] - ped.size[2] * 0.5;
    // Hedge: x 8–18 at y = -3, then x = 18 from y = -3 to 3.
    let mut points = flat_ground(ground);
    for i in 0..=200 {
        for k in 0..18 {
            let z = ground + 0.1 * k as f32;
            points.push(Point::new(8.0 + 0.05 * i as f32, -3.0, z, 0.3));
            if i <= 120 {
                points.push(Point::new(18.0, -3.0 + 0.05 * i as f32, z, 0.3));
            }
        }
    }
    let min_y = ped_pts.iter().map(|p| p.y).fold(f32::INFINITY, f32::min);
    let dy = -3.0 + 0.3 - min_y;
    let target = [13.0, ped.center[1] + dy];
    points.extend(ped_pts.iter().map(|p| {
        Point::new(
            p.x - ped.center[0] + target[0],
            p.y + dy,
            p.z - bottom + ground,
            p.reflectance,
        )
    }));
    let with_window = |w: f32| DetectConfig {
        split: Some(SplitConfig {
            person: Some(ugv_perception::perception::detect::PersonSplit {
                clearance_window_m: w,
                // The hedge (10 + 6 m) is longer than any road user: judged by the
                // rectangle rule only without the structure rule.
                structure_window_m: None,
                ..Default::default()
            }),
            ..SplitConfig::default()
        }),
        ..DetectConfig::default()
    };
    let whole = run(with_window(f32::INFINITY), &points);
    assert_eq!(near(&whole, target[0], target[1], 1.0), 0, "{whole:?}");
    let local = run(with_window(3.0), &points);
    assert_eq!(near(&local, target[0], target[1], 1.0), 1, "{local:?}");
    let default = run(DetectConfig::default(), &points);
    assert_eq!(near(&default, target[0], target[1], 1.0), 1, "{default:?}");
}

/// The dev frames' KITTI pedestrian 5–18 m ahead with the most points: its cut-out and label.
fn best_kitti_pedestrian(d: &std::path::Path) -> (Vec<Point>, Labelled) {
    let frames = kitti_frames(d);
    let (f, ped) = frames
        .iter()
        .flat_map(|f| f.labels.iter().map(move |l| (f, l)))
        .filter(|(_, l)| l.class == Class::Pedestrian && (5.0..18.0).contains(&l.center[0]))
        .max_by_key(|(f, l)| cut_out(f, l).len())
        .unwrap();
    (cut_out(f, ped), *ped)
}

/// A hedge 10 m long (x 8–18) whose face at y = −3 m the sensor sees up to 1.8 m and whose top
/// it sees 1 m deep (a band, as vegetation and buildings look in the top view), on a flat
/// ground at −1.7 m; `body` (feet at z = 0, centred on the origin) stands at x = 10.5 with its
/// nearest point 0.3 m before the face, and with `strays` three lone returns lie 0.6–0.7 m
/// around it on the sensor's side (clutter the dilation joins). Points and body centre.
fn before_hedge(body: &[Point], strays: bool) -> (Vec<Point>, [f32; 2]) {
    let ground = -1.7;
    let mut points = flat_ground(ground);
    for i in 0..=200 {
        let x = 8.0 + 0.05 * i as f32;
        for k in 0..18 {
            points.push(Point::new(x, -3.0, ground + 0.1 * k as f32, 0.3));
        }
        for k in 1..=10 {
            points.push(Point::new(x, -3.0 - 0.1 * k as f32, ground + 1.8, 0.3));
        }
    }
    let min_y = body.iter().map(|p| p.y).fold(f32::INFINITY, f32::min);
    let dy = -3.0 + 0.3 - min_y;
    let target = [10.5, dy];
    points.extend(
        body.iter()
            .map(|p| Point::new(p.x + target[0], p.y + dy, p.z + ground, p.reflectance)),
    );
    if strays {
        for (sx, sy) in [(-0.7, 0.35), (0.7, 0.35), (0.0, 0.65)] {
            points.push(Point::new(
                target[0] + sx,
                target[1] + sy,
                ground + 0.6,
                0.3,
            ));
        }
    }
    (points, target)
}

/// Inside a component longer than any road user, a person piece's clearance is judged
/// against the hull of the structure beside it (`PersonSplit::structure_window_m`): a real
/// KITTI pedestrian 0.3 m before a hedge band, with three lone returns around it, is merged
/// by the rectangle rule (the strays put it inside the rest's rectangle) and kept by the
/// structure rule; a post 2.6 m tall in its place, which the rectangle rule (without strays)
/// cuts out as a person, is not cut by the structure rule (no person is that tall).
#[test]
fn a_pedestrian_before_a_hedge_band_is_cut_out_but_not_a_post() {
    let Some(d) = data_dir() else {
        println!("SKIPPED: ../shared/data/lidar not found");
        return;
    };
    let (ped_pts, ped) = best_kitti_pedestrian(&d);
    let bottom = ped.center[2] - ped.size[2] * 0.5;
    let body: Vec<Point> = ped_pts
        .iter()
        .map(|p| {
            Point::new(
                p.x - ped.center[0],
                p.y - ped.center[1],
                p.z - bottom,
                p.reflectance,
            )
        })
        .collect();
    let rectangle_rule = DetectConfig {
        split: Some(SplitConfig {
            // The rectangle rule of before both: every cell of the rest near the piece
            // (the stray bits left out since session 10 also free this pedestrian).
            person: Some(ugv_perception::perception::detect::PersonSplit {
                structure_window_m: None,
                stray_window_m: None,
                ..Default::default()
            }),
            ..SplitConfig::default()
        }),
        ..DetectConfig::default()
    };
    let (points, target) = before_hedge(&body, true);
    let before = run(rectangle_rule, &points);
    assert_eq!(near(&before, target[0], target[1], 1.0), 0, "{before:?}");
    let after = run(DetectConfig::default(), &points);
    assert_eq!(near(&after, target[0], target[1], 1.0), 1, "{after:?}");
    // A square post 0.3 m wide and 2.6 m tall on the person's spot, its faces sampled every
    // 5 cm.
    let mut post = Vec::new();
    for i in 0..=6 {
        for k in 0..=52 {
            let (a, z) = (-0.15 + 0.05 * i as f32, 0.05 * k as f32);
            post.extend([
                Point::new(a, 0.15, z, 0.3),
                Point::new(a, -0.15, z, 0.3),
                Point::new(0.15, a, z, 0.3),
                Point::new(-0.15, a, z, 0.3),
            ]);
        }
    }
    let (points, target) = before_hedge(&post, false);
    let rect = run(rectangle_rule, &points);
    assert_eq!(near(&rect, target[0], target[1], 0.5), 1, "{rect:?}");
    let structure = run(DetectConfig::default(), &points);
    assert_eq!(
        near(&structure, target[0], target[1], 0.5),
        0,
        "{structure:?}"
    );
}

/// Cars of the dev frames (all around, ≥ 100 points) and the obstacles centred in each's box
/// grown by 0.3 m, for `cfg`.
fn pieces_per_car(cfg: DetectConfig) -> Vec<usize> {
    let Some(d) = data_dir() else {
        return Vec::new();
    };
    let frames = kitti_and_argoverse_frames(&d);
    let cfg = all_around(cfg);
    let mut out = Vec::new();
    for f in &frames {
        let obs = run(cfg, &f.points);
        for l in f.labels.iter().filter(|l| guarded_car(f, l)) {
            let grown = Labelled {
                size: [l.size[0] + 0.6, l.size[1] + 0.6, l.size[2] + 0.6],
                ..*l
            };
            out.push(
                obs.iter()
                    .filter(|o| grown.contains(&Point::new(o.bbox.x, o.bbox.y, l.center[2], 0.0)))
                    .count(),
            );
        }
    }
    out
}

#[test]
fn the_merge_back_joins_car_fragments_and_cuts_no_dev_car() {
    let without = pieces_per_car(DetectConfig {
        merge_back: None,
        ..DetectConfig::default()
    });
    if without.is_empty() {
        println!("SKIPPED: ../shared/data/lidar not found");
        return;
    }
    assert!(without.len() >= 20, "{} cars checked", without.len());
    let with = pieces_per_car(DetectConfig::default());
    // No car is in more pieces with the merge-back than without it …
    for (k, (a, b)) in with.iter().zip(&without).enumerate() {
        assert!(
            a <= &(*b).max(1),
            "car {k}: {a} pieces, without the merge-back {b}"
        );
    }
    // … and some car's fragments are joined again.
    assert!(
        with.iter().zip(&without).any(|(a, b)| a < b && *b > 1),
        "{with:?} vs {without:?}"
    );
}
