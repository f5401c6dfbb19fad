//! Ground segmentation on frames without point labels, from two other set-ups: KITTI
//! (HDL-64E, sensor frame, ground near z = −1.73 m) and Argoverse 2 (two VLP-32, ego frame,
//! ground near z = 0). Checked against the labelled object boxes: few object body points
//! (more than 0.3 m above the box bottom) may be called ground, and the ground height found
//! under a box must match the box bottom. Floors sit a little below the measured figures
//! (README "Ground segmentation"). Skips with a message when the data is absent.

use ugv_perception::perception::ground::GroundConfig;
use ugv_perception::tools::ground_eval::{
    check_boxes, default_data_dir, eval_rois, read_av2_boxes, read_kitti_boxes, read_points,
    segment_frame, BoxCheck, Workspace,
};

#[test]
fn default_method_keeps_objects_and_finds_the_box_bottoms() {
    let data = default_data_dir();
    let kitti = data.join("kitti_full/training");
    let av2 = data.join("argoverse2");
    if !kitti.join("velodyne/000000.bin").exists() || !av2.exists() {
        println!(
            "SKIPPED: KITTI / Argoverse 2 frames not found under {}",
            data.display()
        );
        return;
    }
    let mut frames = Vec::new();
    for i in 0..6 {
        let id = format!("{i:06}");
        let bin = kitti.join(format!("velodyne/{id}.bin"));
        let boxes = read_kitti_boxes(
            &kitti.join(format!("label_2/{id}.txt")),
            &kitti.join(format!("calib/{id}.txt")),
        )
        .unwrap();
        frames.push(("kitti", read_points(&bin, 1.0).unwrap(), boxes));
    }
    let mut bins: Vec<_> = std::fs::read_dir(&av2)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "bin"))
        .collect();
    bins.sort();
    assert!(!bins.is_empty());
    for bin in bins {
        let boxes = read_av2_boxes(&bin.with_extension("txt")).unwrap();
        frames.push(("av2", read_points(&bin, 1.0 / 255.0).unwrap(), boxes));
    }
    let mut ws = Workspace::new();
    let cfg = GroundConfig::default();
    // (set, ROI index, max share of body points called ground, max mean |dz| in m).
    let floors = [
        ("kitti", 0, 0.005, 0.09),
        ("av2", 0, 0.008, 0.04),
        ("kitti", 1, 0.005, 0.07),
        ("av2", 1, 0.005, 0.09),
    ];
    let rois = eval_rois();
    for (set, roi_i, max_body, max_dz) in floors {
        let mut acc = BoxCheck::default();
        for (_, pts, boxes) in frames.iter().filter(|f| f.0 == set) {
            let seg = segment_frame(&mut ws, pts, &rois[roi_i], &cfg, 1).unwrap();
            check_boxes(&seg, pts, boxes, &mut acc);
        }
        assert!(
            acc.boxes >= 3 && acc.dz_boxes >= 3,
            "{set}: too few boxes checked"
        );
        let body = acc.body_called_ground as f64 / acc.body_points.max(1) as f64;
        let dz = acc.sum_abs_dz / acc.dz_boxes as f64;
        println!(
            "{set} {}: body→ground {:.2} %, mean |dz| {dz:.3} m",
            rois[roi_i].name,
            100.0 * body
        );
        assert!(
            body <= max_body,
            "{set} {}: body→ground {body:.4}",
            rois[roi_i].name
        );
        assert!(
            dz <= max_dz,
            "{set} {}: mean |dz| {dz:.3}",
            rois[roi_i].name
        );
    }
}
