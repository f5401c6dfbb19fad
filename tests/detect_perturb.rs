//! What a real vehicle adds to the dev frames (`tools::perturb`, `eval --tilt`,
//! `--range-noise`, `--dropout`; issue 12 asks 1, 3, 6):
//! - reflectance does not reach detection: every dev frame with its reflectance zeroed, or
//!   scaled as a 0–255 sensor reports it, gives the same obstacles (boxes, evidence, classes)
//!   as recorded, apart from the reflectance variance in the feature vector — so a sensor
//!   with no or differently scaled reflectance detects as the dev sensors do, and `eval` has
//!   no `--no-intensity`;
//!
//! Reads KITTI / Argoverse 2 / SemanticKITTI from `$UGV_SHARED_DATA/lidar` or
//! `../shared/data/lidar`; prints SKIPPED and passes when they are absent.

use std::path::PathBuf;
use ugv_perception::config::Roi;
use ugv_perception::fusion::classify::Classifier;
use ugv_perception::nn::Profile;
use ugv_perception::perception::detect::{DetectConfig, Detector, DetectorStorage, Obstacle};
use ugv_perception::tools::dataset::{self, LabelledFrame};

fn data_dir() -> Option<PathBuf> {
    let p = std::env::var_os("UGV_SHARED_DATA")
        .map(|d| PathBuf::from(d).join("lidar"))
        .or_else(dataset::shared_lidar_dir)?;
    p.is_dir().then_some(p)
}

fn dev_frames(d: &std::path::Path) -> Vec<LabelledFrame> {
    let mut frames = dataset::load_kitti(&d.join("kitti_full/training")).unwrap();
    frames.extend(dataset::load_kitti(&d.join("kitti_reduced/training")).unwrap());
    frames.extend(dataset::load_argoverse(&d.join("argoverse2")).unwrap());
    frames.extend(dataset::load_semantickitti(&d.join("semantickitti")).unwrap());
    frames
}

fn all_around() -> DetectConfig {
    DetectConfig {
        roi: Roi {
            x_min: -20.0,
            x_max: 20.0,
            y_min: -20.0,
            y_max: 20.0,
            ..Default::default()
        },
        ..DetectConfig::default()
    }
}

fn detect(storage: &mut DetectorStorage, pts: &[ugv_perception::point::Point]) -> Vec<Obstacle> {
    let mut det = Detector::new(all_around(), storage.buffers()).unwrap();
    det.set_classifier(Some(Classifier::new(Profile::Urban).unwrap()));
    det.process(pts).to_vec()
}

/// An obstacle without its reflectance variance (the one feature reflectance enters).
fn without_reflectance(o: &Obstacle) -> Obstacle {
    let mut o = *o;
    o.features.reflectance_variance = 0.0;
    o
}

#[test]
fn reflectance_does_not_reach_detection() {
    let Some(d) = data_dir() else {
        eprintln!("SKIPPED: no shared data");
        return;
    };
    let frames = dev_frames(&d);
    assert!(frames.len() >= 10);
    let mut storage = DetectorStorage::new();
    let (mut obstacles, mut classified) = (0, 0);
    for f in &frames {
        let recorded: Vec<Obstacle> = detect(&mut storage, &f.points)
            .iter()
            .map(without_reflectance)
            .collect();
        // Some reflectance differs from zero on every frame, so zeroing it is a change.
        assert!(f.points.iter().any(|p| p.reflectance > 0.0), "{}", f.name);
        for scale in [0.0f32, 255.0] {
            let pts: Vec<_> = f
                .points
                .iter()
                .map(|p| ugv_perception::point::Point {
                    reflectance: p.reflectance * scale,
                    ..*p
                })
                .collect();
            let got: Vec<Obstacle> = detect(&mut storage, &pts)
                .iter()
                .map(without_reflectance)
                .collect();
            assert_eq!(got, recorded, "{} with reflectance × {scale}", f.name);
        }
        obstacles += recorded.len();
        classified += recorded.iter().filter(|o| o.class.class.is_some()).count();
    }
    assert!(
        obstacles > 100 && classified > 100,
        "{obstacles} obstacles, {classified} classified"
    );
}
