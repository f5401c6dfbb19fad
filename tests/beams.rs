//! The beam geometry read from real frames (`perception::beams`, README *The beam geometry
//! read from the frame (session 13)*): the dev sets' sensors, thinned, and the LiDARNet
//! HDL-32E cut-outs, against their nominal spacing.

use ugv_perception::perception::beams::{estimate, BeamGeometry, SCRATCH_LEN};
use ugv_perception::perception::detect::{DetectConfig, Detector, DetectorStorage};
use ugv_perception::point::Point;
use ugv_perception::tools::dataset::{self, shared_lidar_dir};
use ugv_perception::tools::eval::keep_rings;

/// The estimate from a frame's obstacle returns, as the detector reads it.
fn from_detector(points: &[Point], roi: ugv_perception::config::Roi) -> Option<BeamGeometry> {
    let mut storage = DetectorStorage::new();
    let cfg = DetectConfig {
        roi,
        ..DetectConfig::default()
    };
    let mut det = Detector::new(cfg, storage.buffers()).unwrap();
    det.process(points);
    det.estimate_beams(points, true)
}

fn all_around() -> ugv_perception::config::Roi {
    ugv_perception::config::Roi {
        x_min: -20.0,
        x_max: 20.0,
        y_min: -20.0,
        y_max: 20.0,
        ..DetectConfig::default().roi
    }
}

#[test]
fn the_dev_sensors_ring_spacing_is_read_from_their_frames() {
    let Some(dir) = shared_lidar_dir() else {
        eprintln!("SKIPPED: ../shared/data/lidar not found");
        return;
    };
    let kitti = dataset::load_kitti(&dir.join("kitti_full/training")).unwrap();
    // HDL-64E: the upper block spaces its rings 1/3–0.4° near the horizon; one ring in two
    // or four kept, twice or four times that.
    for f in &kitti {
        for (k, lo, hi) in [(1, 0.30, 0.42), (2, 0.60, 0.84), (4, 1.2, 1.68)] {
            let pts = keep_rings(&f.points, k);
            let g = from_detector(&pts, all_around()).expect("an estimate");
            eprintln!("kitti {} 1 in {k}: {g:?}", f.name);
            assert!(
                (lo..=hi).contains(&g.vertical_step_deg),
                "kitti {} 1 in {k}: {g:?}",
                f.name
            );
            // In the sensor frame; the HDL-64E's beams start ~0.2 m above its origin.
            assert!(g.sensor_z_m.abs() <= 0.35, "{g:?}");
            let a = g.azimuth_step_deg.expect("an azimuth step");
            assert!((a - 0.17).abs() <= 0.03, "{g:?}");
        }
    }
    // Argoverse 2: two VLP-32C (1/3° in their dense middle), ego frame, ~1.6–1.9 m up.
    let argo = dataset::load_argoverse(&dir.join("argoverse2")).unwrap();
    for f in &argo {
        let g = from_detector(&f.points, all_around()).expect("an estimate");
        eprintln!("argoverse2 {}: {g:?}", f.name);
        assert!((0.28..=0.38).contains(&g.vertical_step_deg), "{g:?}");
        assert!((1.3..=2.1).contains(&g.sensor_z_m), "{g:?}");
    }
}

#[test]
fn the_lidarnet_hdl32e_spacing_is_read_from_its_cut_outs() {
    let Some(dir) = shared_lidar_dir() else {
        eprintln!("SKIPPED: ../shared/data/lidar not found");
        return;
    };
    let objects =
        dataset::lidarnet_objects(&dir.join("lidarnet_objects/lidarnet_objects.csv")).unwrap();
    // Every object in its scene's sensor coordinates: pooled, one HDL-32E (1.33°).
    let pts: Vec<Point> = objects
        .values()
        .flat_map(|(_, p)| p.iter().copied())
        .collect();
    let mut scratch = vec![0u32; SCRATCH_LEN];
    let g = estimate(&pts, &mut scratch, false).expect("an estimate");
    eprintln!("lidarnet pooled ({} points): {g:?}", pts.len());
    assert!((g.vertical_step_deg - 1.33).abs() <= 0.15 * 1.33, "{g:?}");
    // One object alone is too few returns: unknown.
    let (_, one) = objects.values().next().unwrap();
    assert!(estimate(one, &mut scratch, false).is_none());
}
