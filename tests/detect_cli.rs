//! `ugv-perception detect` through the real binary: the JSON contract on the embedded scene,
//! and bad input as clear errors or counted drops.

use std::process::Command;

fn detect(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_ugv-perception"))
        .arg("detect")
        .args(args)
        .output()
        .expect("binary runs")
}

fn tmp(name: &str, bytes: &[u8]) -> std::path::PathBuf {
    let p = std::env::temp_dir().join(format!("ugv-detect-{}-{name}", std::process::id()));
    std::fs::write(&p, bytes).unwrap();
    p
}

#[test]
fn json_lines_carry_the_contract_keys() {
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/hil/scenes/default.bin");
    let out = detect(&[scene]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert!(lines.len() >= 4, "{text}");
    let truth = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/hil/scenes/default.truth.txt"
    ))
    .unwrap();
    let mut found_car = false;
    for l in &lines {
        let v: serde_json::Value = serde_json::from_str(l).expect("one JSON object per line");
        for k in ["x", "y", "z", "length", "width", "height", "yaw", "points"] {
            assert!(v[k].is_number(), "{k} missing in {l}");
        }
        assert!(v["class"].is_string(), "{l}");
        let (bel, pl) = (v["bel"].as_f64().unwrap(), v["pl"].as_f64().unwrap());
        assert!(
            (0.0..=1.0).contains(&bel) && bel <= pl + 1e-9 && pl <= 1.0 + 1e-9,
            "{l}"
        );
        // The first car of the scene is found where the simulator put it.
        let car: Vec<f64> = truth
            .lines()
            .next()
            .unwrap()
            .split_whitespace()
            .skip(1)
            .map(|t| t.parse().unwrap())
            .collect();
        if (v["x"].as_f64().unwrap() - car[0]).abs() < 0.5
            && (v["y"].as_f64().unwrap() - car[1]).abs() < 0.5
        {
            found_car = true;
            assert!((v["length"].as_f64().unwrap() - car[3]).abs() < 0.5, "{l}");
            assert!((v["width"].as_f64().unwrap() - car[4]).abs() < 0.3, "{l}");
        }
    }
    assert!(found_car, "{text}");
    // --roi narrows the output: nothing wholly beyond x = 7 m (an object the edge cuts is
    // reported whole, judged with its points in the margin).
    let out = detect(&[scene, "--roi", "0,7,-10,10"]);
    let text = String::from_utf8(out.stdout).unwrap();
    for l in text.lines() {
        let v: serde_json::Value = serde_json::from_str(l).unwrap();
        let f = |k: &str| v[k].as_f64().unwrap();
        assert!(f("x") - 0.5 * f("length").max(f("width")) < 7.0, "{l}");
    }
}

#[test]
fn bad_input_is_an_error_or_a_counted_drop() {
    // Length not a multiple of 16: a clear error, non-zero exit.
    let odd = tmp("odd.bin", &[0u8; 33]);
    let out = detect(&[odd.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a multiple of 16"));
    // Empty frame: no obstacle, success.
    let empty = tmp("empty.bin", &[]);
    let out = detect(&[empty.to_str().unwrap()]);
    assert!(out.status.success() && out.stdout.is_empty());
    // NaN and infinite points: counted on stderr, never a panic.
    let mut bytes = Vec::new();
    for v in [
        f32::NAN,
        1.0,
        0.0,
        0.5,
        5.0,
        f32::INFINITY,
        0.0,
        0.5,
        1e30,
        -1e30,
        3.0,
        0.1,
    ] {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    let nan = tmp("nan.bin", &bytes);
    let out = detect(&[nan.to_str().unwrap()]);
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("non_finite=2"), "{err}");
    assert!(err.contains("outside_roi=1"), "{err}");
    // More records than the budget, all outside the ROI (30 m ahead): the points the
    // detector would crop are not stored, so the frame is read whole and counted outside.
    let budget = ugv_perception::config::budget::FRAME_MAX_POINTS;
    let n = budget + 10;
    let record = |x: f32, y: f32, z: f32| {
        [x, y, z, 0.5f32]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect::<Vec<u8>>()
    };
    let far: Vec<u8> = (0..n)
        .flat_map(|i| record(30.0 + (i % 100) as f32 * 0.01, 0.0, 0.0))
        .collect();
    let far = tmp("far.bin", &far);
    let out = detect(&[far.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains(&format!("points={n} ")) && err.contains(&format!("outside_roi={n} ")),
        "{err}"
    );
    assert!(err.contains("over_budget=0 "), "{err}");
    // More points inside the ROI than the budget: thinned evenly, counted, and said so. A
    // wall 1 m tall across the view at 10 m, over a flat road, 1.5 × the budget.
    let n = budget + budget / 2;
    let wall: Vec<u8> = (0..n)
        .flat_map(|i| {
            let u = (i % 4096) as f32 / 4096.0;
            let v = (i / 4096) as f32 / (n / 4096 + 1) as f32;
            if i % 2 == 0 {
                record(10.0, -3.0 + 6.0 * u, -1.7 + v)
            } else {
                record(2.0 + 16.0 * v, -9.0 + 18.0 * u, -1.7)
            }
        })
        .collect();
    let wall = tmp("wall.bin", &wall);
    let out = detect(&[wall.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let thinned = n - n.div_ceil(2);
    assert!(err.contains(&format!("over_budget={thinned} ")), "{err}");
    assert!(err.contains("one in 2 kept"), "{err}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.lines().any(|l| l.contains("\"x\":10.")),
        "the wall at 10 m is still found: {stdout}"
    );
    // A missing file and a bad ROI are errors.
    assert!(!detect(&["/nonexistent/frame.bin"]).status.success());
    assert!(!detect(&[empty.to_str().unwrap(), "--roi", "5,1,0,1"])
        .status
        .success());
    for p in [odd, empty, nan, far, wall] {
        let _ = std::fs::remove_file(p);
    }
}
