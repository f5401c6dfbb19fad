//! Benchmark: encoding a full obstacle list of the budgeted maximum size
//! (`memory.toml [tracks] max_tracks` obstacles → header + 3 frames each, CRC included), and
//! one whole output cycle (tracking, corridor, brake, steering corridor, list) with that many
//! detections.
//!
//! `cargo run --release --example can_bench [iterations]` prints p50 / p99 / max in µs.

use std::time::Instant as StdInstant;

use ugv_perception::decide::corridor::{
    frames_per_cycle, BrakeParams, CorridorParams, VehicleOutput,
};
use ugv_perception::decide::track::{Detection, EgoMotion, TrackParams, MAX_TRACKS};
use ugv_perception::time::Instant;
use ugv_perception::wire::can::messages::{
    encode_obstacle_list, list_frames, ObjectClass, ObstacleRepr, TrackState, TxCounters,
};
use ugv_perception::wire::can::CanFrame;

fn report(name: &str, mut us: Vec<f64>) {
    us.sort_by(f64::total_cmp);
    let p = |q: f64| us[((us.len() - 1) as f64 * q).round() as usize];
    println!(
        "{name}: n={} p50={:.2} µs p99={:.2} µs max={:.2} µs",
        us.len(),
        p(0.5),
        p(0.99),
        us[us.len() - 1]
    );
}

fn main() {
    let iterations: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(20_000);
    let obstacles: Vec<ObstacleRepr> = (0..MAX_TRACKS)
        .map(|i| {
            let f = i as f32;
            ObstacleRepr {
                track_id: i as u8,
                class: ObjectClass::from_raw((i % 10) as u8),
                track_state: TrackState::Confirmed,
                in_path: i % 3 == 0,
                bel: 0.4 + 0.005 * f,
                pl: 0.9,
                position_m: [5.0 + 0.7 * f, -8.0 + 0.25 * f, -0.4],
                size_m: [1.0 + 0.03 * f, 0.8, 1.5],
                yaw_rad: -3.0 + 0.09 * f,
                velocity_mps: [-2.0 + 0.05 * f, 0.3],
                age_s: 0.1 * f,
            }
        })
        .collect();
    let mut frames = vec![CanFrame::new_standard8(0, [0; 8]).unwrap(); list_frames(MAX_TRACKS)];
    let mut counters = TxCounters::default();
    let mut times = Vec::with_capacity(iterations);
    let mut check = 0u64;
    for k in 0..iterations {
        let t = StdInstant::now();
        let n = encode_obstacle_list(k as u16, k as u32, &obstacles, &mut counters, &mut frames)
            .expect("fits");
        times.push(t.elapsed().as_secs_f64() * 1e6);
        check = check.wrapping_add(u64::from(frames[n - 1].data()[0]));
    }
    println!(
        "obstacle list: {MAX_TRACKS} obstacles = {} frames per list (checksum {check})",
        list_frames(MAX_TRACKS)
    );
    report("encode_obstacle_list", times);

    let mut out: VehicleOutput = VehicleOutput::new(
        TrackParams::default(),
        BrakeParams::default(),
        CorridorParams::default(),
    );
    let mut cycle_frames =
        vec![CanFrame::new_standard8(0, [0; 8]).unwrap(); frames_per_cycle(MAX_TRACKS)];
    let dets: Vec<Detection> = (0..MAX_TRACKS)
        .map(|i| Detection {
            x: 4.0 + 0.7 * i as f32,
            y: -8.0 + 0.25 * i as f32 + if i % 2 == 0 { 3.0 } else { -3.0 },
            z: -0.4,
            length: 0.8,
            width: 0.6,
            height: 1.2,
            yaw: 0.0,
            class: 2,
            bel: 0.5,
            pl: 0.9,
            points: 30,
            ..Default::default()
        })
        .collect();
    let ego = EgoMotion {
        speed_mps: 0.0,
        yaw_rate_rps: 0.0,
    };
    let mut times = Vec::with_capacity(iterations / 4);
    for k in 0..iterations / 4 {
        let now = Instant::from_millis(100 * k as i64);
        let t = StdInstant::now();
        let r = out
            .cycle(now, ego, &dets, false, &mut cycle_frames)
            .expect("fits");
        times.push(t.elapsed().as_secs_f64() * 1e6);
        check = check.wrapping_add(r.frames as u64);
    }
    println!(
        "output cycle: {} tracks live, {} frames (checksum {check})",
        out.tracks.len(),
        frames_per_cycle(out.tracks.len())
    );
    report(
        "VehicleOutput::cycle (track + corridor + brake + steer + list)",
        times,
    );
}
