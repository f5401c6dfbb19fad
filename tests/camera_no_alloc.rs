//! The camera path's real-time part (train the mixture, classify every pixel, connect to the
//! road) never allocates once its buffers exist, shown with a counting global allocator on a
//! synthetic 640 x 480 frame and, when the shared data is present, a real KITTI frame.

use ugv_perception::perception::camera::registration::{Camera, Plane};
use ugv_perception::perception::camera::traversable::{
    connect, CameraModel, RgbImage, TraversableConfig,
};
use ugv_perception::runtime::alloc;

// The allocator the binary installs (`runtime::alloc`): counts while armed.
#[global_allocator]
static GLOBAL: alloc::CountingAlloc = alloc::CountingAlloc;

struct Scene {
    rgb: Vec<u8>,
    w: usize,
    h: usize,
    cam: Camera,
    plane: Plane,
    seeds: Vec<usize>,
}

/// 640 x 480: road (with a shadow and noise) in the lower middle, verge, sky.
fn synthetic() -> Scene {
    let (w, h) = (640usize, 480usize);
    let cam = Camera::from_mount(
        500.0,
        500.0,
        320.0,
        240.0,
        [0.0, 0.0, 1.6],
        [0.0, 5.0, 0.0],
        640,
        480,
    )
    .unwrap();
    let plane = Plane::horizontal(0.0);
    let mut rgb = vec![0u8; w * h * 3];
    let mut s = 1u32;
    for y in 0..h {
        for x in 0..w {
            s = s.wrapping_mul(1_103_515_245).wrapping_add(12345);
            let n = (s >> 27) as u8;
            let road = (x as i64 - 320).abs() < (y as i64 - 200).max(0) * 2;
            let px = if cam.to_plane(x as f32, y as f32, &plane).is_none() {
                [150 + n, 180 + n, 230]
            } else if road {
                let v = if x < 300 { 60 } else { 110 } + n;
                [v, v, v + 3]
            } else {
                [40 + n, 110 + n, 30]
            };
            rgb[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&px);
        }
    }
    let seeds = (400..480)
        .flat_map(|y| (250..390).step_by(3).map(move |x| y * w + x))
        .collect();
    Scene {
        rgb,
        w,
        h,
        cam,
        plane,
        seeds,
    }
}

fn kitti() -> Option<Scene> {
    use ugv_perception::tools::traversable::{camera_frames, read_camera, read_png, shared_data};
    let (_, velo, image, calib) = camera_frames(&shared_data()).into_iter().nth(1)?;
    let img = read_png(&image).ok()?;
    let cam = read_camera(&calib, img.width, img.height).ok()?;
    let pts = ugv_perception::tools::dataset::read_bin(&velo, 1.0).ok()?;
    // Seeds: low points within 14 m (a crude stand-in is enough to exercise the path).
    let seeds = pts
        .iter()
        .filter(|p| p.range_xy() < 14.0 && p.z < -1.5)
        .filter_map(|p| {
            cam.project([p.x, p.y, p.z])
                .and_then(|q| cam.pixel_index(q.u, q.v))
        })
        .collect();
    Some(Scene {
        rgb: img.rgb,
        w: img.width,
        h: img.height,
        cam,
        plane: Plane::horizontal(-1.73),
        seeds,
    })
}

#[test]
fn train_classify_connect_never_allocate() {
    let mut scenes = vec![synthetic()];
    match kitti() {
        Some(k) => scenes.push(k),
        None => println!("SKIPPED part: no KITTI camera frame; synthetic frame only"),
    }
    let cfg = TraversableConfig::default();
    let mut model = Box::new(CameraModel::new(cfg.space));
    let px = ugv_perception::config::budget::CAMERA_MODEL_MAX_PIXELS;
    let mut mask = vec![0u8; px];
    let mut stack = vec![0u32; px];
    // The counter works.
    let before = alloc::allocations();
    alloc::arm();
    let probe = std::hint::black_box(Box::new(7u64));
    alloc::disarm();
    assert!(alloc::allocations() > before && *probe == 7);
    let base = alloc::allocations();
    alloc::arm();
    let mut traversable = 0u64;
    for i in 0..40 {
        let s = &scenes[i % scenes.len()];
        let img = RgbImage::new(&s.rgb, s.w, s.h).unwrap();
        let st = model.train(
            &img,
            s.seeds.iter().copied(),
            s.seeds.iter().copied().take(0),
            &cfg,
        );
        assert!(st.fit.samples > 100);
        let mut c = model
            .classify(&img, &s.cam, &s.plane, &cfg, &mut mask)
            .unwrap();
        connect(
            &mut mask,
            s.w,
            s.h,
            s.seeds.iter().copied(),
            &mut stack,
            0,
            &mut c,
        )
        .unwrap();
        traversable += c.traversable as u64;
    }
    alloc::disarm();
    let n = alloc::allocations() - base;
    assert!(
        traversable > 40 * 10_000,
        "the loop did real work: {traversable}"
    );
    assert_eq!(n, 0, "{n} allocations in 40 camera frames");
}
