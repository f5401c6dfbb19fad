//! Zero allocations per frame after set-up, shown with a counting global allocator.
//!
//! The detector, its buffers and the frames are created first; then thousands of frames
//! (the embedded scene, a KITTI frame when `../shared/data` is present, an empty frame and a
//! frame of NaNs) run through the whole pipeline while every allocation is counted.

use ugv_perception::perception::detect::{DetectConfig, Detector, DetectorStorage};
use ugv_perception::perception::morph::Element;
use ugv_perception::point::{Frame, Point};
use ugv_perception::runtime::alloc;

// The allocator the binary installs (`runtime::alloc`): counts while armed.
#[global_allocator]
static GLOBAL: alloc::CountingAlloc = alloc::CountingAlloc;

fn load(bytes: &[u8]) -> Vec<Point> {
    let mut storage = vec![Point::default(); ugv_perception::config::budget::FRAME_MAX_POINTS];
    let mut f = Frame::new(&mut storage);
    f.extend_from_xyzr_le(bytes, 1.0);
    let n = f.len();
    storage.truncate(n);
    storage
}

#[test]
fn the_detection_loop_never_allocates() {
    let scene = load(ugv_perception::tools::scene::DEFAULT_FRAME);
    let kitti_path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../shared/data/lidar/kitti_full/training/velodyne/000000.bin"
    );
    let kitti = match std::fs::read(kitti_path) {
        Ok(b) => load(&b),
        Err(_) => {
            eprintln!("SKIPPED part: {kitti_path} not found; using the embedded scene only");
            Vec::new()
        }
    };
    let nans = vec![Point::new(f32::NAN, 1.0, 0.0, 0.0); 1000];
    let mut storage = DetectorStorage::new();
    let mut det = Detector::new(DetectConfig::default(), storage.buffers()).unwrap();
    // Warm-up.
    det.process(&scene);
    let frames: [&[Point]; 4] = [&scene, &kitti, &[], &nans];
    // The counter works: an allocation while armed is seen.
    let before = alloc::allocations();
    alloc::arm();
    let probe = std::hint::black_box(Box::new(7u64));
    alloc::disarm();
    assert!(
        alloc::allocations() > before && *probe == 7,
        "the counting allocator counts"
    );
    let base = alloc::allocations();
    alloc::arm();
    let mut obstacles = 0usize;
    for i in 0..2000 {
        if i == 1000 {
            det.set_element(Element::TRADITIONAL);
        }
        let n = det.process(frames[i % 4]).len();
        obstacles += n;
    }
    alloc::disarm();
    let allocations = alloc::allocations() - base;
    assert!(
        obstacles > 1000,
        "the loop did real work ({obstacles} obstacles)"
    );
    assert_eq!(allocations, 0, "{allocations} allocations in 2000 frames");
}
