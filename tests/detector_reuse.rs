//! One detector run over a sequence of different frames gives, frame for frame, what a fresh
//! detector gives: nothing of a frame survives into the next in the per-cell buffers it
//! reuses (counts, height masks, labels, scratch). The sequence includes a frame whose cell
//! count saturates and is then cut back to zero with lower voxels left in its mask, followed
//! by one with points at other heights in the same cell (a clear of the masks that relied on
//! the counts would leave the old voxel there).

use ugv_perception::perception::detect::{DetectConfig, Detector, DetectorStorage};
use ugv_perception::point::Point;

/// The forward ROI and the all-around one.
fn rois() -> [ugv_perception::config::Roi; 2] {
    [
        ugv_perception::config::Roi::default(),
        ugv_perception::config::Roi {
            x_min: -20.0,
            x_max: 20.0,
            y_min: -20.0,
            y_max: 20.0,
            ..Default::default()
        },
    ]
}

/// Obstacles and counts of `points` on `det`, as text.
fn run(det: &mut Detector<'_>, points: &[Point]) -> String {
    det.process(points);
    format!("{:?} {:?}", det.obstacles(), det.stats())
}

/// The scene moved by (dx, dy) and thinned to one point in `keep`.
fn variant(scene: &[Point], dx: f32, dy: f32, keep: usize) -> Vec<Point> {
    scene
        .iter()
        .step_by(keep)
        .map(|p| Point {
            x: p.x + dx,
            y: p.y + dy,
            ..*p
        })
        .collect()
}

/// Lowest scene point within 1 m of (x, y): about the ground there.
fn ground_near(scene: &[Point], x: f32, y: f32) -> f32 {
    scene
        .iter()
        .filter(|p| (p.x - x).abs() < 1.0 && (p.y - y).abs() < 1.0)
        .map(|p| p.z)
        .fold(f32::INFINITY, f32::min)
}

/// `scene` plus a column in the cell at (x, y): per (height above the ground, count), that
/// many points at that height.
fn with_column(scene: &[Point], x: f32, y: f32, stack: &[(f32, usize)]) -> Vec<Point> {
    let g = ground_near(scene, x, y);
    let mut pts = scene.to_vec();
    for &(dz, count) in stack {
        let p = Point {
            x,
            y,
            z: g + dz,
            reflectance: 0.3,
        };
        pts.extend(std::iter::repeat_n(p, count));
    }
    pts
}

#[test]
fn a_reused_detector_gives_a_fresh_detectors_result_on_every_frame() {
    let scene = ugv_perception::tools::scene::default_frame_points();
    let thin = variant(&scene, 0.0, 0.0, 3);
    assert!(ground_near(&thin, 8.05, 3.05).is_finite());
    let frames = [
        variant(&scene, 0.0, 0.0, 3),
        variant(&scene, 1.3, -0.7, 2),
        // 66 000 points 2.6 m up over 100 at 0.4 m (a 2.2 m gap): the count saturates at
        // 65 535, the cut takes the high ones out and leaves 0 with the lower voxel still
        // in the mask.
        with_column(&thin, 8.05, 3.05, &[(0.4, 100), (2.6, 66_000)]),
        // The same cell with points at other heights only.
        with_column(&thin, 8.05, 3.05, &[(0.9, 30), (1.3, 30)]),
        variant(&scene, -2.1, 1.9, 4),
        Vec::new(),
        variant(&scene, 0.0, 0.0, 3),
    ];
    for roi in rois() {
        let cfg = DetectConfig {
            roi,
            ..DetectConfig::default()
        };
        let mut storage = DetectorStorage::new();
        let mut reused = Detector::new(cfg, storage.buffers()).unwrap();
        let mut seen_obstacles = 0;
        for (i, f) in frames.iter().enumerate() {
            let got = run(&mut reused, f);
            seen_obstacles += reused.obstacles().len();
            let mut fresh_storage = DetectorStorage::new();
            let mut fresh = Detector::new(cfg, fresh_storage.buffers()).unwrap();
            assert_eq!(got, run(&mut fresh, f), "frame {i}, roi {roi:?}");
        }
        assert!(seen_obstacles > 10, "only {seen_obstacles} obstacles");
    }
}

/// The labelling reads the dilation from the morphology's bit plane, which later passes of
/// the cluster stage reuse as scratch: a second `cluster` of the same frame must dilate
/// again, not read what they left there, and give the same obstacles.
#[test]
fn clustering_a_frame_twice_gives_the_same_obstacles() {
    let mut scenes = vec![ugv_perception::tools::scene::default_frame_points()];
    // A real all-around frame, whose merge-back and split passes use more of the scratch.
    let kitti = ugv_perception::tools::ground_eval::default_data_dir()
        .join("kitti_full/training/velodyne/000000.bin");
    if let Ok(points) = ugv_perception::tools::ground_eval::read_points(&kitti, 1.0) {
        scenes.push(points);
    } else {
        eprintln!("SKIPPED the KITTI frame: {} not found", kitti.display());
    }
    for (scene, roi) in scenes.iter().flat_map(|s| rois().map(|r| (s, r))) {
        let cfg = DetectConfig {
            roi,
            ..DetectConfig::default()
        };
        let mut storage = DetectorStorage::new();
        let mut det = Detector::new(cfg, storage.buffers()).unwrap();
        let want = format!("{:?}", det.process(scene));
        assert!(!det.obstacles().is_empty());
        det.bin(scene);
        det.segment_ground();
        det.occupancy(scene);
        det.morphology();
        det.cluster(scene);
        det.cluster(scene);
        det.finish(scene);
        assert_eq!(format!("{:?}", det.obstacles()), want, "roi {roi:?}");
    }
}
