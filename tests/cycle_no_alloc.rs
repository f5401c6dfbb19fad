//! Zero allocations across 10 000 whole cycles, counted by the project's counting global
//! allocator (`runtime::alloc::CountingAlloc`, the one the binary installs): accumulation of
//! scans with the pose filter, detection, classification, tracking, corridor / brake /
//! steering decisions, CAN encoding, the status monitor's heartbeat and the transmit queue
//! drained by the transmit worker into a backend — everything the task does per cycle.

use ugv_perception::decide::status::{MonitorParams, StatusMonitor};
use ugv_perception::decide::track::EgoMotion;
use ugv_perception::io::can::{CanBackend, RxEvent, TxError, TxQueue, TxWorker};
use ugv_perception::perception::accumulate::{Accumulator, Mount, MountTransform, WorldPoint};
use ugv_perception::perception::detect::DetectorStorage;
use ugv_perception::perception::pose::{PoseFilter, PoseParams};
use ugv_perception::point::{Frame, Point};
use ugv_perception::runtime::alloc::{self, CountingAlloc};
use ugv_perception::runtime::cycle::{Cycle, CycleInput, CycleParams};
use ugv_perception::time::{Duration, Instant};
use ugv_perception::wire::can::CanFrame;
use ugv_perception::wire::scan::{Scan, ANGLE_UNITS_PER_DEG};

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

/// A backend that counts frames (the bus).
struct Bus(u64);
impl CanBackend for Bus {
    fn try_send(&mut self, _: &CanFrame, _: Instant) -> Result<(), TxError> {
        self.0 += 1;
        Ok(())
    }
    fn try_recv(&mut self) -> Result<Option<RxEvent>, TxError> {
        Ok(None)
    }
}

#[test]
fn ten_thousand_whole_cycles_allocate_nothing() {
    // ---- start-up ----
    let scene = ugv_perception::tools::scene::default_frame_points();
    let mut storage = DetectorStorage::new();
    let mut cycle = Cycle::new(CycleParams::default(), &mut storage).unwrap();
    let mut ring = vec![WorldPoint::default(); 20_000];
    let mut acc = Accumulator::new(&mut ring);
    let mut cloud = vec![Point::default(); ugv_perception::config::budget::FRAME_MAX_POINTS];
    let mount = MountTransform::new(&Mount {
        x_m: 1.5,
        z_m: 1.8,
        pitch_deg: 12.0,
        ..Default::default()
    });
    let mut scan = Box::new(Scan::new());
    scan.set_layout(361, 0, ANGLE_UNITS_PER_DEG / 2).unwrap();
    scan.header.range_scale = 1.0;
    for (i, r) in scan.claim_range_row(0).unwrap().iter_mut().enumerate() {
        *r = 8_000 + (i as u32 % 7) * 10;
    }
    let mut pose = PoseFilter::new(PoseParams::default());
    let mut monitor = StatusMonitor::new(MonitorParams::default(), Instant::from_millis(0));
    let queue = TxQueue::from_budget();
    let mut worker = TxWorker::new(Bus(0));
    let nans = vec![Point::new(f32::NAN, 0.0, 0.0, 0.0); 1000];
    let empty: Vec<Point> = Vec::new();

    // The counter counts (otherwise a 0 below would prove nothing).
    alloc::arm();
    let probe = std::hint::black_box(vec![1u8; 16]);
    alloc::disarm();
    assert!(alloc::allocations() >= 1 && probe[0] == 1);
    let before = alloc::allocations();

    // ---- 10 000 cycles, armed ----
    alloc::arm();
    let (mut frames, mut detections, mut brakes) = (0u64, 0u64, 0u64);
    for k in 0..10_000i64 {
        let now = Instant::from_millis(k * 100);
        pose.motion(now, Some(8.0), Some(0.01));
        let s = acc.add_scan(&scan, &mount, pose.pose_at(now), now);
        if s.added > 0 {
            monitor.sensor_seen(0, now);
        }
        // Mix the accumulated pushbroom cloud with the embedded scene, an empty and a blind
        // frame, so every stage has work and the degenerate inputs are covered.
        let points: &[Point] = match k % 4 {
            0 => &scene,
            1 => {
                let mut f = Frame::new(&mut cloud);
                acc.render(pose.pose(), now, Duration::from_millis(500), &mut f);
                let m = f.len();
                &cloud[..m]
            }
            2 => &empty,
            _ => &nans,
        };
        let r = cycle.run(&CycleInput {
            now,
            points,
            ego: EgoMotion {
                speed_mps: 8.0,
                yaw_rate_rps: 0.01,
            },
            pose: Some(pose.pose()),
            untrusted: monitor.output_untrusted(now),
        });
        for f in cycle.frames() {
            queue.push(*f);
        }
        monitor.cycle_finished(now, Duration::from_micros(2_000));
        monitor.set_tx_counts(queue.counts().to_tx_counts());
        if let Some((_, hb)) = monitor.poll(now) {
            for f in hb {
                queue.push(f);
            }
        }
        frames += worker.service(&queue, now, usize::MAX) as u64;
        detections += r.detections as u64;
        brakes += u64::from(r.result.brake.request);
    }
    alloc::disarm();
    let allocations = alloc::allocations() - before;
    assert!(
        detections > 10_000,
        "the cycles did real work ({detections} detections)"
    );
    assert!(frames > 30_000, "{frames} frames sent");
    assert_eq!(worker.backend().0, frames);
    println!("10000 cycles: {detections} detections, {brakes} brake cycles, {frames} frames");
    assert_eq!(allocations, 0, "{allocations} allocations in 10 000 cycles");
}
