//! Ground segmentation scored point by point on the SemanticKITTI frame (ground = road,
//! parking, sidewalk, other-ground, terrain; unlabeled and outliers ignored), with a floor on
//! precision and recall a little below the measured figures (README "Ground segmentation").
//! Skips with a message when `../shared/data/lidar/semantickitti` is absent.

use ugv_perception::perception::ground::{GroundConfig, GroundMethod};
use ugv_perception::tools::ground_eval::{
    default_data_dir, eval_rois, read_labels, read_points, score, segment_frame, Workspace,
};

#[test]
fn default_method_meets_the_floor_on_semantickitti() {
    let dir = default_data_dir().join("semantickitti");
    let bin = dir.join("velodyne/000000.bin");
    let label = dir.join("labels/000000.label");
    if !bin.exists() || !label.exists() {
        println!(
            "SKIPPED: SemanticKITTI frame not found at {}",
            dir.display()
        );
        return;
    }
    let points = read_points(&bin, 1.0).unwrap();
    let labels = read_labels(&label).unwrap();
    assert_eq!(points.len(), labels.len());
    let mut ws = Workspace::new();
    let cfg = GroundConfig::default();
    assert_eq!(cfg.method, GroundMethod::LowerEnvelope);
    // (precision floor, recall floor) per ROI: default forward ROI, large all-round ROI.
    let floors = [(0.975, 0.985), (0.965, 0.978)];
    for (roi, (p_min, r_min)) in eval_rois().iter().zip(floors) {
        let seg = segment_frame(&mut ws, &points, roi, &cfg, 1).unwrap();
        let c = score(&seg, &labels);
        assert!(
            c.tp + c.fn_ > 10_000,
            "{}: too few ground points scored",
            roi.name
        );
        println!(
            "{}: precision {:.4} recall {:.4}",
            roi.name,
            c.precision(),
            c.recall()
        );
        assert!(
            c.precision() >= p_min,
            "{}: precision {:.4} < {p_min}",
            roi.name,
            c.precision()
        );
        assert!(
            c.recall() >= r_min,
            "{}: recall {:.4} < {r_min}",
            roi.name,
            c.recall()
        );
    }
}

#[test]
fn every_method_beats_calling_everything_ground() {
    let dir = default_data_dir().join("semantickitti");
    let bin = dir.join("velodyne/000000.bin");
    let label = dir.join("labels/000000.label");
    if !bin.exists() || !label.exists() {
        println!(
            "SKIPPED: SemanticKITTI frame not found at {}",
            dir.display()
        );
        return;
    }
    let points = read_points(&bin, 1.0).unwrap();
    let labels = read_labels(&label).unwrap();
    let mut ws = Workspace::new();
    let roi = eval_rois()[0];
    for m in [
        GroundMethod::LowerEnvelope,
        GroundMethod::ProbabilityMarkov,
        GroundMethod::GlobalPlane,
    ] {
        let cfg = GroundConfig {
            method: m,
            ..GroundConfig::default()
        };
        let seg = segment_frame(&mut ws, &points, &roi, &cfg, 1).unwrap();
        let c = score(&seg, &labels);
        // "Everything is ground" would score specificity 0: each method must reject most of
        // the non-ground points inside the ROI while keeping the ground.
        let specificity = c.tn as f64 / (c.tn + c.fp) as f64;
        assert!(specificity > 0.5, "{m:?}: specificity {specificity:.3}");
        assert!(c.recall() > 0.9, "{m:?}: recall {:.3}", c.recall());
    }
}
