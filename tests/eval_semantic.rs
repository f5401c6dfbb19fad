//! The eval's per-point classes on the real SemanticKITTI frame: every kept obstacle's points
//! are found in the class table (also with one ring in two kept, which removes points), and
//! an obstacle that matches a labelled car (whose box is made from the car's own points) is
//! put down to the car group. Skips with a message when the frame is absent.

use ugv_perception::perception::detect::{DetectConfig, Detector, DetectorStorage, Obstacle};
use ugv_perception::tools::dataset::{load_semantickitti, shared_lidar_dir, Class};
use ugv_perception::tools::eval::{keep_rings, match_objects};
use ugv_perception::tools::eval_semantic::{kept_groups, GROUPS, UNFOUND};

#[test]
fn kept_obstacles_on_semantickitti_are_put_down_to_their_points_classes() {
    let Some(dir) = shared_lidar_dir().map(|d| d.join("semantickitti")) else {
        println!("SKIPPED: ../shared/data/lidar not found");
        return;
    };
    if !dir.join("labels/000000.label").exists() {
        println!(
            "SKIPPED: SemanticKITTI frame not found at {}",
            dir.display()
        );
        return;
    }
    let frames = load_semantickitti(&dir).unwrap();
    let cfg = DetectConfig {
        roi: ugv_perception::config::Roi {
            x_min: -20.0,
            x_max: 20.0,
            y_min: -20.0,
            y_max: 20.0,
            ..Default::default()
        },
        ..Default::default()
    };
    let mut storage = DetectorStorage::new();
    let mut det = Detector::new(cfg, storage.buffers()).unwrap();
    for rings in [1, 2] {
        for f in &frames {
            let mut f = f.clone();
            f.points = keep_rings(&f.points, rings);
            let classes = f
                .point_classes
                .clone()
                .expect("SemanticKITTI labels points");
            det.process(&f.points);
            let kept: Vec<&Obstacle> = det.obstacles().iter().filter(|o| o.verdict.keep).collect();
            assert!(kept.len() >= 10, "{} kept obstacles", kept.len());
            let groups = kept_groups(&f, &classes, &det, &kept);
            assert_eq!(groups.len(), kept.len());
            assert!(
                groups.iter().all(|&g| g < UNFOUND),
                "rings 1 in {rings}: an obstacle's points not in the table: {groups:?}"
            );
            let cars: Vec<_> = f
                .labels
                .iter()
                .filter(|l| l.class == Class::Car)
                .copied()
                .collect();
            let m = match_objects(&cars, &kept);
            let matched: Vec<usize> = m.into_iter().flatten().collect();
            assert!(!matched.is_empty(), "no labelled car matched");
            for j in matched {
                assert_eq!(GROUPS[groups[j]], "car", "rings 1 in {rings}: obstacle {j}");
            }
        }
    }
}
