//! Scenario tests of the behaviour behind the frames, on a mock clock: brake request and
//! emergency at the right time to collision, nothing for an obstacle beside the path, and a
//! sensor time-out reported by the heartbeat within two scan periods.

use ugv_perception::decide::corridor::{
    frames_per_cycle, BrakeParams, CorridorParams, VehicleOutput,
};
use ugv_perception::decide::status::{MonitorParams, SensorSpec, StatusMonitor};
use ugv_perception::decide::track::{Detection, EgoMotion, TrackParams};
use ugv_perception::time::{Duration, Instant};
use ugv_perception::wire::can::messages::{
    decode, sensor, BrakeRequest, Faults, ObjectClass, SensorHealth, Status, SystemState,
    TRACK_NONE,
};
use ugv_perception::wire::can::CanFrame;

const SPEED: f32 = 10.0;

fn box_at(x: f32, y: f32, bel: f32, pl: f32) -> Detection {
    Detection {
        x,
        y,
        z: -0.5,
        length: 1.0,
        width: 1.0,
        height: 1.2,
        yaw: 0.0,
        class: 5,
        bel,
        pl,
        points: 80,
        ..Default::default()
    }
}

/// Drives at SPEED towards a static obstacle that starts at 60 m with lateral offset `y`;
/// returns per cycle (time s, true TTC s, decoded brake request).
fn approach(y: f32, bel: f32, pl: f32) -> Vec<(f32, f32, BrakeRequest)> {
    let mut out: VehicleOutput<8> = VehicleOutput::new(
        TrackParams::default(),
        BrakeParams::default(),
        CorridorParams::default(),
    );
    let front = CorridorParams::default().front_x_m;
    let mut frames = vec![CanFrame::new_standard8(0, [0; 8]).unwrap(); frames_per_cycle(8)];
    let ego = EgoMotion {
        speed_mps: SPEED,
        yaw_rate_rps: 0.0,
    };
    let mut rows = Vec::new();
    for k in 0..60 {
        let t = k as f32 * 0.1;
        let x = 60.0 - SPEED * t;
        if x - 0.5 < front {
            break;
        }
        let r = out
            .cycle(
                Instant::from_millis(100 * k),
                ego,
                &[box_at(x, y, bel, pl)],
                false,
                &mut frames,
            )
            .unwrap();
        // What goes on the bus, decoded back.
        let (sent, _) = decode::<BrakeRequest>(&frames[0]).unwrap();
        assert_eq!(sent.request, r.brake.request);
        let true_ttc = (x - 0.5 - front) / SPEED;
        rows.push((t, true_ttc, sent));
    }
    rows
}

fn first(
    rows: &[(f32, f32, BrakeRequest)],
    pred: impl Fn(&BrakeRequest) -> bool,
) -> Option<(f32, f32)> {
    rows.iter()
        .find(|(_, _, b)| pred(b))
        .map(|&(t, ttc, _)| (t, ttc))
}

#[test]
fn obstacle_approaching_in_the_path_brakes_then_emergency_at_the_right_ttc() {
    let rows = approach(0.3, 0.6, 0.9);
    let p = BrakeParams::default();
    let (tb, ttc_b) = first(&rows, |b| b.request).expect("brake request raised");
    let (te, ttc_e) = first(&rows, |b| b.emergency).expect("emergency raised");
    println!("brake at t={tb:.1}s (true TTC {ttc_b:.2}s), emergency at t={te:.1}s (true TTC {ttc_e:.2}s)");
    // Raised at the first cycle whose TTC is below the threshold: within one cycle (1 s at
    // 10 m/s = 1 m ... 0.1 s) of the threshold, never early by more than the encoding step.
    assert!(
        ttc_b < p.brake_ttc_s + 0.05 && ttc_b > p.brake_ttc_s - 0.1 - 0.05,
        "brake TTC {ttc_b}"
    );
    assert!(
        ttc_e < p.emergency_ttc_s + 0.05 && ttc_e > p.emergency_ttc_s - 0.1 - 0.05,
        "emergency TTC {ttc_e}"
    );
    // Once raised they stay raised while closing in (hysteresis, no chatter).
    assert!(rows.iter().filter(|r| r.0 >= tb).all(|r| r.2.request));
    assert!(rows.iter().filter(|r| r.0 >= te).all(|r| r.2.emergency));
    // The frame describes the obstacle: TTC on the bus matches the truth.
    let (_, ttc, b) = rows.iter().find(|r| r.0 == tb).unwrap();
    assert!(b.obstacle_valid && b.track_id != TRACK_NONE && b.class == ObjectClass::Rock);
    assert!(
        (b.ttc_s - ttc).abs() < 0.15,
        "bus TTC {} vs true {ttc}",
        b.ttc_s
    );
    assert!((b.pl - 0.9).abs() < 0.01);
    assert!(b.decel_mps2 > 0.0);
}

#[test]
fn obstacle_beside_the_path_does_not_brake() {
    // Corridor half width 1.3 m + half box 0.5 m: 2.5 m to the side is clear.
    let rows = approach(2.5, 0.9, 1.0);
    assert!(rows.len() > 50);
    assert!(rows
        .iter()
        .all(|r| !r.2.request && !r.2.emergency && !r.2.obstacle_valid));
    let rows = approach(-2.5, 0.9, 1.0);
    assert!(rows.iter().all(|r| !r.2.request));
}

#[test]
fn uncertain_but_plausible_obstacle_still_brakes() {
    // Belief 0.05, plausibility 0.8: the evidence cannot rule the obstacle out.
    let rows = approach(0.0, 0.05, 0.8);
    assert!(first(&rows, |b| b.emergency).is_some());
    // Plausibility 0.2 is below pl_min: no brake.
    let rows = approach(0.0, 0.05, 0.2);
    assert!(rows.iter().all(|r| !r.2.request));
}

#[test]
fn heartbeat_reports_a_sensor_timeout_within_two_scan_periods() {
    let scan_period = Duration::from_millis(40); // a 25 Hz scanner
    let params = MonitorParams {
        sensors: [
            SensorSpec::required(Duration::from_micros(scan_period.micros * 3 / 2)),
            SensorSpec::absent(),
            SensorSpec::absent(),
            SensorSpec::absent(),
        ],
        ..MonitorParams::default()
    };
    let mut m = StatusMonitor::new(params, Instant::from_millis(0));
    let last_scan = Instant::from_millis(1000);
    let mut beats: Vec<(Instant, Status)> = Vec::new();
    let mut t = Instant::from_millis(0);
    while t <= Instant::from_millis(1600) {
        if t <= last_scan && t.micros % scan_period.micros == 0 {
            m.sensor_seen(sensor::LASER_FRONT, t);
        }
        if t.micros % 40_000 == 0 {
            m.cycle_finished(t, Duration::from_millis(5));
        }
        if let Some((_, frames)) = m.poll(t) {
            let (s, _) = decode::<Status>(&frames[0]).unwrap();
            beats.push((t, s));
        }
        t = t.add(Duration::from_millis(5)); // the transmit thread's tick
    }
    let before: Vec<_> = beats.iter().filter(|(bt, _)| *bt <= last_scan).collect();
    assert!(before
        .iter()
        .all(|(_, s)| s.state == SystemState::Ok || s.state == SystemState::Init));
    let (t_report, s) = beats
        .iter()
        .find(|(_, s)| s.health()[sensor::LASER_FRONT] == SensorHealth::Timeout)
        .expect("time-out reported");
    let delay = t_report.since(last_scan);
    println!(
        "sensor time-out reported {} ms after the last scan",
        delay.micros / 1000
    );
    assert!(
        delay.micros <= 2 * scan_period.micros,
        "reported after {delay:?}"
    );
    assert_eq!(s.state, SystemState::SafeState);
    assert!(s.faults().has(Faults::SENSOR_TIMEOUT));
    // The heartbeat keeps coming, at its period, all the way.
    for w in beats.windows(2) {
        assert!(w[1].0.since(w[0].0) <= Duration::from_millis(100));
    }
    assert!(beats.last().unwrap().0 >= Instant::from_millis(1500));
}

#[test]
fn stalled_perception_still_gets_heartbeats_saying_safe_state() {
    let mut m = StatusMonitor::new(MonitorParams::default(), Instant::from_millis(0));
    let mut states = Vec::new();
    for k in 0..100 {
        let now = Instant::from_millis(10 * k);
        m.sensor_seen(sensor::LASER_FRONT, now);
        if k < 20 {
            m.cycle_finished(now, Duration::from_millis(3));
        }
        if let Some((s, _)) = m.poll(now) {
            states.push((k * 10, s.state, s.faults()));
        }
    }
    assert!(states.len() >= 10);
    let last = states.last().unwrap();
    assert_eq!(last.1, SystemState::SafeState);
    assert!(last.2.has(Faults::PERCEPTION_STALL));
}

#[test]
fn output_stage_fits_the_tracks_region() {
    use ugv_perception::config::budget;
    use ugv_perception::decide::track::{TrackTable, MAX_TRACKS};
    let bytes = VehicleOutput::<MAX_TRACKS>::BYTES;
    println!(
        "VehicleOutput<{MAX_TRACKS}> = {bytes} bytes, TrackTable = {} bytes, [tracks] budget {}",
        TrackTable::<MAX_TRACKS>::BYTES,
        budget::TRACKS_BUDGET_BYTES
    );
    assert!(bytes <= budget::TRACKS_BUDGET_BYTES);
    assert!(TrackTable::<MAX_TRACKS>::BYTES < bytes);
}
