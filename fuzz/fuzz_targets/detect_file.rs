//! The `detect` file reader (x y z reflectance float32 records) and the detector on what it
//! reads: no panic on any bytes (NaN, infinities, huge values, any length).
#![no_main]

use libfuzzer_sys::fuzz_target;
use ugv_perception::perception::detect::{DetectConfig, Detector, DetectorStorage};
use ugv_perception::point::Point;
use ugv_perception::tools::detect::parse_xyzr;

fuzz_target!(|data: &[u8]| {
    let mut points = vec![Point::default(); 4096];
    let Ok((n, non_finite, overflow)) = parse_xyzr(data, 1.0, &mut points) else {
        assert!(data.len() % 16 != 0);
        return;
    };
    assert_eq!(n + non_finite as usize + overflow as usize, data.len() / 16);
    let mut storage = DetectorStorage::new();
    let mut det = Detector::new(DetectConfig::default(), storage.buffers()).expect("default config");
    det.process(&points[..n]);
    assert!(det.obstacles().len() <= ugv_perception::config::budget::OBSTACLES_MAX_OBSTACLES);
});
