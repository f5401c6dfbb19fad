//! The face values (`features::face_shape`) on the embedded scene: computed where a network
//! reads them or no classifier is set (the training program's detectors), skipped where the
//! classifier's network does not read them — with boxes, classes and every other feature
//! bit for bit those of a detector that computes them anyway — and set to 0 on footprints
//! shorter than `FACE_MIN_LENGTH_M`.

use ugv_perception::fusion::classify::Classifier;
use ugv_perception::nn::Profile;
use ugv_perception::perception::detect::{DetectConfig, Detector, DetectorStorage, Obstacle};
use ugv_perception::perception::features::{FACE_MIN_LENGTH_M, FACE_VALUES_MASK};
use ugv_perception::tools::scene::default_frame_points;

fn obstacles(cfg: DetectConfig, classifier: Option<Classifier>) -> Vec<Obstacle> {
    let points = default_frame_points();
    let mut storage = DetectorStorage::new();
    let mut det = Detector::new(cfg, storage.buffers()).unwrap();
    det.set_classifier(classifier);
    det.process(&points).to_vec()
}

fn faces(o: &Obstacle) -> [f32; 3] {
    let f = o.features;
    [f.face_depth, f.side_depth, f.side_share]
}

#[test]
fn face_values_are_skipped_where_the_network_does_not_read_them() {
    let urban = Classifier::new(Profile::Urban).unwrap();
    assert_eq!(
        urban.net.feature_mask & FACE_VALUES_MASK,
        0,
        "this test is about a blob without face values"
    );
    let gated = obstacles(DetectConfig::default(), Some(urban));
    let always = obstacles(
        DetectConfig {
            face_values_always: true,
            ..DetectConfig::default()
        },
        Some(urban),
    );
    assert!(!gated.is_empty());
    assert_eq!(gated.len(), always.len());
    assert!(gated.iter().all(|o| faces(o) == [0.0; 3]));
    assert!(
        always.iter().any(|o| faces(o) != [0.0; 3]),
        "computed when asked"
    );
    for (g, a) in gated.iter().zip(&always) {
        let mut a = *a;
        [
            a.features.face_depth,
            a.features.side_depth,
            a.features.side_share,
        ] = [0.0; 3];
        assert_eq!(*g, a, "only the face values differ");
    }
}

#[test]
fn without_a_classifier_face_values_exist_only_on_footprints_of_a_small_car_or_more() {
    let masked = obstacles(DetectConfig::default(), None);
    let everywhere = obstacles(
        DetectConfig {
            face_min_length_m: 0.0,
            ..DetectConfig::default()
        },
        None,
    );
    assert_eq!(masked.len(), everywhere.len());
    let (mut short, mut long) = (0, 0);
    for (m, e) in masked.iter().zip(&everywhere) {
        if m.features.length < FACE_MIN_LENGTH_M {
            assert_eq!(faces(m), [0.0; 3], "{:?}", m.bbox);
            short += usize::from(faces(e) != [0.0; 3]);
        } else {
            assert_eq!(faces(m), faces(e));
            long += usize::from(faces(m) != [0.0; 3]);
        }
    }
    assert!(short > 0, "the rule sets some short obstacle's values to 0");
    assert!(long > 0, "long obstacles keep theirs");
}
