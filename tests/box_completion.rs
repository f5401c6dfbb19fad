//! Box completion on the real dev frames (issue 12, ask 2): the Argoverse 2 car at about
//! (5.3, 6.5), parked across the view, of which the sensor sees a small patch merged with a
//! low object in front of it. The network calls it a car; grown to a car's size along the
//! line of sight from that mis-headed part, its box left the 2 m gate. With the completion's
//! refusal (`DetectConfig::completion_refusal`) the box of the cluster holding the car's
//! points lies within the gate in both sweeps.
//!
//! And on every dev frame: a completed box keeps the centre of the part the sensor saw
//! (`Obstacle::seen_centre`, which the tracker follows), nearer the sensor than the grown box's
//! centre; a box not grown is its seen part.
//!
//! Reads Argoverse 2 (and KITTI) from `$UGV_SHARED_DATA/lidar` or `../shared/data/lidar`; prints SKIPPED
//! and passes when it is absent.

use std::path::PathBuf;
use ugv_perception::fusion::classify::Classifier;
use ugv_perception::nn::Profile;
use ugv_perception::perception::detect::{DetectConfig, Detector, DetectorStorage};
use ugv_perception::tools::dataset::{self, Class};

fn data_dir() -> Option<PathBuf> {
    let p = std::env::var_os("UGV_SHARED_DATA")
        .map(|d| PathBuf::from(d).join("lidar"))
        .or_else(dataset::shared_lidar_dir)?;
    p.join("argoverse2").is_dir().then_some(p)
}

/// Per sweep holding the car: the distance from its label's centre to the box of the obstacle
/// whose cluster holds most of its obstacle points (`None`: no such obstacle), and its gate.
fn car_box_errors(cfg: DetectConfig) -> Vec<(String, Option<f32>, f32)> {
    let Some(d) = data_dir() else {
        return Vec::new();
    };
    let frames = dataset::load_argoverse(&d.join("argoverse2")).unwrap();
    let mut storage = DetectorStorage::new();
    let mut out = Vec::new();
    for f in &frames {
        let Some(car) = f
            .labels
            .iter()
            .find(|l| l.class == Class::Car && (l.center[0] - 5.3).hypot(l.center[1] - 6.5) < 0.5)
        else {
            continue;
        };
        let mut det = Detector::new(cfg, storage.buffers()).unwrap();
        det.set_classifier(Some(Classifier::new(Profile::Urban).unwrap()));
        let obs = det.process(&f.points).to_vec();
        // The cluster holding most of the car's obstacle points.
        let mut votes = std::collections::HashMap::<u16, usize>::new();
        for (i, p) in f.points.iter().enumerate() {
            if det.is_obstacle_point(i) && det.point_label(i) != 0 && car.contains(p) {
                *votes.entry(det.point_label(i)).or_default() += 1;
            }
        }
        let cluster = votes
            .into_iter()
            .max_by_key(|&(l, n)| (n, l))
            .map(|(l, _)| l);
        let err = cluster
            .and_then(|c| obs.iter().find(|o| o.cluster == c))
            .map(|o| (o.bbox.x - car.center[0]).hypot(o.bbox.y - car.center[1]));
        let gate = (car.size[0].max(car.size[1]) * 0.5).max(1.0);
        out.push((f.name.clone(), err, gate));
    }
    out
}

#[test]
fn the_merged_argoverse_car_keeps_its_box_within_the_gate() {
    let with = car_box_errors(DetectConfig::default());
    if with.is_empty() {
        println!("SKIPPED: ../shared/data/lidar/argoverse2 not found");
        return;
    }
    assert_eq!(with.len(), 2, "both sweeps of the car: {with:?}");
    let without = car_box_errors(DetectConfig {
        completion_refusal: false,
        ..DetectConfig::default()
    });
    println!("with the refusal {with:?}, without {without:?}");
    for (name, err, gate) in &with {
        let err = err.unwrap_or_else(|| panic!("{name}: the car's cluster is no obstacle"));
        assert!(
            err <= *gate,
            "{name}: box {err:.2} m from the car, gate {gate:.2} m"
        );
    }
}

#[test]
fn a_completed_box_keeps_the_seen_part_nearer_the_sensor() {
    let Some(d) = data_dir() else {
        println!("SKIPPED: ../shared/data/lidar/argoverse2 not found");
        return;
    };
    let mut frames = dataset::load_argoverse(&d.join("argoverse2")).unwrap();
    if d.join("kitti_full/training").is_dir() {
        frames.extend(dataset::load_kitti(&d.join("kitti_full/training")).unwrap());
    }
    let mut storage = DetectorStorage::new();
    let (mut grown, mut seen_only) = (0, 0);
    for f in &frames {
        let mut det = Detector::new(DetectConfig::default(), storage.buffers()).unwrap();
        det.set_classifier(Some(Classifier::new(Profile::Urban).unwrap()));
        for o in det.process(&f.points) {
            let b = &o.bbox;
            let [sx, sy] = o.seen_centre;
            let shift = (b.x - sx).hypot(b.y - sy);
            if shift < 1e-4 {
                seen_only += 1;
                continue;
            }
            grown += 1;
            assert!(
                sx.hypot(sy) < b.x.hypot(b.y),
                "{}: seen part ({sx:.2}, {sy:.2}) farther than the box ({:.2}, {:.2})",
                f.name,
                b.x,
                b.y
            );
            assert!(
                shift <= 0.5 * b.length.max(b.width) + 1e-3,
                "{}: the box ({:.2}, {:.2}) grew {shift:.2} m from its seen part, more than half its length {:.2}",
                f.name,
                b.x,
                b.y,
                b.length
            );
        }
    }
    println!(
        "{grown} boxes grown, {seen_only} kept as seen, over {} frames",
        frames.len()
    );
    assert!(
        grown > 0,
        "no box was completed on the dev frames: the check saw nothing"
    );
}
