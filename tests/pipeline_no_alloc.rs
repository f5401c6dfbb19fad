//! Zero allocations across 10 000 steps of the vehicle task's per-cycle body
//! (`runtime::pipeline::Pipeline`) with the camera in it: scans placed with the pose filter,
//! vehicle inputs, a camera frame every third cycle (the newest-frame copy, each obstacle's
//! box projected, YUYV → RGB, the object mask, S/V, GLCM, chain code, the camera's mass and
//! the classifier run again with it), detection, classification, tracking, decisions and CAN
//! encoding — counted by the binary's counting allocator on the thread that runs them.

use ugv_perception::io::camera::{Frame as CameraFrame, FrameGeometry, PixelFormat};
use ugv_perception::nn::Profile;
use ugv_perception::perception::accumulate::Mount;
use ugv_perception::perception::camera::registration::Camera;
use ugv_perception::perception::pose::PoseParams;
use ugv_perception::runtime::alloc::{self, CountingAlloc};
use ugv_perception::runtime::camera::CameraParams;
use ugv_perception::runtime::cycle::CycleParams;
use ugv_perception::runtime::pipeline::{
    LaserSpec, Pipeline, PipelineParams, PipelineStorage, VehicleInput,
};
use ugv_perception::time::{Duration, Instant};
use ugv_perception::wire::scan::{Scan, ANGLE_UNITS_PER_DEG};

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

/// A 640 x 480 YUYV frame: textured ground, sky, and two sequences of blocks.
fn camera_frame(seed: u32) -> Box<CameraFrame> {
    let (w, h) = (640usize, 480usize);
    let mut f = Box::new(CameraFrame::new());
    f.geometry = FrameGeometry {
        width: w as u16,
        height: h as u16,
        format: PixelFormat::Yuyv,
    };
    let px = f.pixels_mut(w * h * 2).unwrap();
    let mut s = seed | 1;
    for y in 0..h {
        for x in 0..w {
            s = s.wrapping_mul(1_103_515_245).wrapping_add(12345);
            let n = (s >> 28) as u8;
            let (luma, u, v) = if y < 200 {
                (200, 140, 120)
            } else if (x / 40 + y / 40) % 5 == 0 {
                (40 + n * 4, 110, 120)
            } else {
                (110 + n, 120, 135)
            };
            px[(y * w + x) * 2] = luma;
            px[(y * w + x) * 2 + 1] = if x % 2 == 0 { u } else { v };
        }
    }
    f
}

#[test]
fn ten_thousand_pipeline_steps_with_camera_allocate_nothing() {
    // ---- start-up ----
    let scene = ugv_perception::tools::scene::default_frame_points();
    let camera = Camera::from_mount(
        500.0,
        500.0,
        319.5,
        239.5,
        [0.0, 0.0, 1.7],
        [0.0, 5.0, 0.0],
        640,
        480,
    )
    .unwrap();
    let params = PipelineParams {
        cycle: CycleParams {
            profile: Profile::OffRoad,
            ..CycleParams::default()
        },
        lasers: vec![
            LaserSpec {
                mount: Mount::default(),
                history: Duration::from_millis(50),
            },
            LaserSpec {
                mount: Mount {
                    x_m: 1.5,
                    z_m: 1.8,
                    pitch_deg: 12.0,
                    ..Default::default()
                },
                history: Duration::from_millis(1000),
            },
        ],
        pose: PoseParams::default(),
        camera: Some((camera, CameraParams::default())),
    };
    let mut storage = PipelineStorage::new();
    let mut pipeline = Pipeline::new(params, &mut storage).unwrap();
    let mut rec = Box::new(ugv_perception::io::record::ScanRecord::new());
    let scan: &mut Scan = &mut rec.scan;
    scan.set_layout(361, 0, ANGLE_UNITS_PER_DEG / 2).unwrap();
    scan.header.range_scale = 1.0;
    for (i, r) in scan.claim_range_row(0).unwrap().iter_mut().enumerate() {
        *r = 8_000 + (i as u32 % 7) * 10;
    }
    let frames = [camera_frame(1), camera_frame(2)];

    // The counter counts (otherwise a 0 below would prove nothing).
    alloc::arm();
    let probe = std::hint::black_box(vec![1u8; 16]);
    alloc::disarm();
    assert!(alloc::allocations() >= 1 && alloc::thread_allocations() >= 1 && probe[0] == 1);
    // This thread's count: the test harness's own threads (its "running for over 60 s"
    // notice on a loaded machine allocates) are not the pipeline's.
    let before = alloc::thread_allocations();

    // ---- 10 000 steps, armed ----
    alloc::arm();
    let (mut sent, mut detections, mut measured, mut fresh) = (0u64, 0u64, 0u64, 0u64);
    for k in 0..10_000i64 {
        let now = Instant::from_millis(k * 100);
        pipeline.on_vehicle(VehicleInput::Motion {
            at: now,
            speed_mps: Some(2.0),
            yaw_rate_rps: Some(0.0),
        });
        pipeline.on_vehicle(VehicleInput::Imu {
            at: now,
            yaw_rate_rps: 0.001,
        });
        // The scene (as laser 0's cloud, refreshed every cycle but one in five: its points
        // then age out) and a pushbroom line on laser 1.
        if k % 5 != 4 {
            pipeline.on_vehicle_points(0, &scene, now);
        }
        pipeline.on_scan(1, &rec, now);
        if k % 3 == 0 {
            pipeline.on_camera(&frames[(k / 3) as usize % 2], now);
        }
        let r = pipeline.step(now, k % 50 == 7);
        sent += pipeline.frames().len() as u64;
        detections += r.cycle.detections as u64;
        measured += u64::from(r.camera.measured);
        fresh += u64::from(r.camera.fresh);
    }
    alloc::disarm();
    let allocations = alloc::thread_allocations() - before;
    println!(
        "10000 steps: {detections} detections, {measured} camera masses, {fresh} fresh-frame cycles, {sent} frames"
    );
    assert!(
        detections > 10_000,
        "the cycles did real work ({detections} detections)"
    );
    assert!(
        measured > 1_000,
        "the camera stage measured obstacles ({measured})"
    );
    assert!(sent > 20_000, "{sent} frames");
    assert_eq!(allocations, 0, "{allocations} allocations in 10 000 steps");
}
