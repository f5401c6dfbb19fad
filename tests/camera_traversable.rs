//! The camera path on the two real KITTI frames (shared data; SKIPPED when absent): the
//! `traversable` command's contract through the real binary, the registration round trip,
//! and the far-range score against the independent RANSAC ground.

use std::process::Command;
use ugv_perception::perception::camera::registration::{reprojection_error, Plane};
use ugv_perception::perception::camera::traversable::TraversableConfig;
use ugv_perception::tools::dataset::read_bin;
use ugv_perception::tools::traversable::{
    camera_frames, independent_ground, read_camera, read_png, run_frame, score_mask, shared_data,
    Workspace,
};

fn frames() -> Option<
    Vec<(
        String,
        std::path::PathBuf,
        std::path::PathBuf,
        std::path::PathBuf,
    )>,
> {
    let f = camera_frames(&shared_data());
    if f.is_empty() {
        println!(
            "SKIPPED: no KITTI camera frames under {}",
            shared_data().display()
        );
        return None;
    }
    Some(f)
}

#[test]
fn command_writes_a_three_valued_mask_of_the_image_size_and_one_line() {
    let Some(frames) = frames() else { return };
    for (name, velo, image, calib) in &frames {
        let out = std::env::temp_dir().join(format!("ugv-trav-{}-{name}.png", std::process::id()));
        let run = || {
            Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
                .arg("traversable")
                .arg(velo)
                .arg("--image")
                .arg(image)
                .arg("--calib")
                .arg(calib)
                .arg("--out")
                .arg(&out)
                .output()
                .expect("binary runs")
        };
        let o = run();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = String::from_utf8(o.stdout).unwrap();
        assert_eq!(text.lines().count(), 1, "{text}");
        assert!(
            text.starts_with("traversable: ") && text.contains(" ms ground "),
            "{text}"
        );
        let img = read_png(image).unwrap();
        let mask = read_png(&out).unwrap();
        assert_eq!((mask.width, mask.height), (img.width, img.height));
        let grey: Vec<u8> = mask.rgb.chunks_exact(3).map(|p| p[0]).collect();
        assert!(grey.iter().all(|v| [0u8, 128, 255].contains(v)));
        for v in [0u8, 255] {
            assert!(
                grey.iter().filter(|&&g| g == v).count() > 1000,
                "{name}: value {v} barely used"
            );
        }
        // Deterministic: the same input gives the same mask, byte for byte.
        let first = std::fs::read(&out).unwrap();
        assert!(run().status.success());
        assert_eq!(std::fs::read(&out).unwrap(), first);
        let _ = std::fs::remove_file(&out);
    }
}

#[test]
fn bad_input_is_a_clear_error() {
    let Some(frames) = frames() else { return };
    let (_, velo, image, _) = &frames[0];
    let bad = std::env::temp_dir().join(format!("ugv-trav-{}-bad-calib.txt", std::process::id()));
    std::fs::write(&bad, "P2: 1 2 3\n").unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
        .args(["traversable"])
        .arg(velo)
        .arg("--image")
        .arg(image)
        .arg("--calib")
        .arg(&bad)
        .arg("--out")
        .arg(std::env::temp_dir().join("never.png"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("P2"), "{err}");
    let _ = std::fs::remove_file(&bad);
}

#[test]
fn registration_round_trip_on_the_real_calibration() {
    let Some(frames) = frames() else { return };
    for (name, velo, image, calib) in &frames {
        let points = read_bin(velo, 1.0).unwrap();
        let img = read_png(image).unwrap();
        let cam = read_camera(calib, img.width, img.height).unwrap();
        let r = reprojection_error(
            &cam,
            points.iter().map(|p| [p.x, p.y, p.z]),
            &Plane::horizontal(-1.73),
        );
        println!("{name}: {r:?}");
        assert!(r.checked > 10_000, "{name}: {r:?}");
        assert!(r.max_point_m < 1e-4 && r.max_px < 1e-2, "{name}: {r:?}");
    }
}

#[test]
fn far_range_score_on_the_dev_frames() {
    let Some(frames) = frames() else { return };
    let cfg = TraversableConfig::default();
    for (name, velo, image, calib) in &frames {
        let points = read_bin(velo, 1.0).unwrap();
        let img = read_png(image).unwrap();
        let cam = read_camera(calib, img.width, img.height).unwrap();
        let mut ws = Workspace::new(cfg.space);
        run_frame(&mut ws, &points, &img, &cam, 14.0, &cfg).unwrap();
        let (ground, _) = independent_ground(&points, 40.0);
        let s = score_mask(&points, &ground, &cam, &ws.mask, 14.0, 40.0);
        println!(
            "{name}: balanced {:.3} decided {:.3} {s:?}",
            s.balanced(),
            s.decided()
        );
        assert!(s.points > 5000, "{name}: {s:?}");
        // Floors a little under the default's figures in README (balanced / decided 0.820 /
        // 0.718 and 0.863 / 0.768), the target (0.80 at 0.70), well above the
        // RGB-mixture baseline of 0.54 at 0.47 decided.
        assert!(s.balanced() > 0.80 && s.decided() > 0.70, "{name}: {s:?}");
    }
}
