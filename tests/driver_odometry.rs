//! Vehicle odometry through a real byte path: `VEH_Motion` frames (encoded with the DBC's
//! encoder, E2E CRC and alive counter) travel as slcan lines through a pseudo-terminal into
//! the `io::can::slcan` backend and the odometry reader thread, which queues samples and
//! counts corrupt, foreign, repeated and missing frames.

use std::sync::Arc;
use std::time::{Duration, Instant};

use ugv_perception::io::can::slcan::{encode_frame, Slcan, MAX_LINE};
use ugv_perception::io::health::{DriverHealth, HealthSnapshot};
use ugv_perception::io::odometry::{OdometryDriver, OdometryInput, OdometrySample};
use ugv_perception::testkit::pty::PtyPair;
use ugv_perception::wire::can::messages::{encode_with_counter, VehMotion};
use ugv_perception::wire::can::{CanFrame, CanId};

fn line(f: &CanFrame) -> Vec<u8> {
    let mut out = [0u8; MAX_LINE];
    let n = encode_frame(f, &mut out);
    out[..n].to_vec()
}

fn motion(speed: f32, yaw: f32, counter: u8) -> CanFrame {
    encode_with_counter(
        &VehMotion {
            speed_valid: true,
            yaw_rate_valid: true,
            speed_mps: speed,
            yaw_rate_rps: yaw,
        },
        counter,
    )
}

fn wait(
    health: &DriverHealth,
    what: &str,
    cond: impl Fn(&HealthSnapshot) -> bool,
) -> HealthSnapshot {
    let end = Instant::now() + Duration::from_secs(10);
    loop {
        let s = health.snapshot();
        if cond(&s) {
            return s;
        }
        assert!(Instant::now() < end, "timed out waiting for {what}: {s:?}");
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn speed_and_yaw_rate_arrive_over_slcan_on_a_pty() {
    let mut pty = PtyPair::open().unwrap();
    let port = serialport::TTYPort::open(
        &serialport::new(pty.slave_path().to_string_lossy(), 115_200)
            .timeout(Duration::from_millis(1)),
    )
    .unwrap();
    let queue = Arc::new(OdometryInput::queue_from_budget().unwrap());
    let health = Arc::new(DriverHealth::new());
    let input = OdometryInput::new(Arc::clone(&queue), Arc::clone(&health));
    let drv = OdometryDriver::spawn(Slcan::new(port), input, Duration::from_millis(1)).unwrap();

    // 20 frames at 20 ms spacing would take 400 ms; the time-out is 100 ms, so send faster.
    for k in 0..20u8 {
        pty.write_master(&line(&motion(
            f32::from(k) * 0.5,
            -0.01 * f32::from(k),
            k % 15,
        )))
        .unwrap();
        std::thread::sleep(Duration::from_millis(2));
    }
    wait(&health, "20 samples", |s| s.telegrams_ok == 20);
    let samples: Vec<OdometrySample> = std::iter::from_fn(|| queue.try_pop()).collect();
    assert_eq!(samples.len(), 20);
    for (k, s) in samples.iter().enumerate() {
        assert!((s.speed_mps - k as f32 * 0.5).abs() < 0.006, "{k}: {s:?}");
        assert!(
            (s.yaw_rate_rps + 0.01 * k as f32).abs() < 0.0001,
            "{k}: {s:?}"
        );
        assert_eq!(s.counter, k as u8 % 15);
        assert_eq!(s.lost_before, 0);
    }
    assert!(samples
        .windows(2)
        .all(|w| w[1].received_at >= w[0].received_at));

    // A corrupted frame, a foreign identifier, a repeated counter, then a lost frame.
    let mut bad = *motion(1.0, 0.0, 5).data8();
    bad[2] ^= 0x01;
    pty.write_master(&line(&CanFrame::new_standard8(0x0A0, bad).unwrap()))
        .unwrap();
    pty.write_master(&line(
        &CanFrame::new(CanId::Standard(0x101), &[1, 2, 3]).unwrap(),
    ))
    .unwrap();
    pty.write_master(&line(&motion(1.0, 0.0, 5))).unwrap();
    pty.write_master(&line(&motion(1.0, 0.0, 5))).unwrap();
    pty.write_master(&line(&motion(1.0, 0.0, 7))).unwrap();
    let s = wait(&health, "the faults counted", |s| {
        s.telegrams_ok == 22 && s.duplicates == 1
    });
    assert_eq!(
        (s.crc_errors, s.other_telegrams, s.duplicates),
        (1, 1, 1),
        "{s:?}"
    );
    let tail: Vec<OdometrySample> = std::iter::from_fn(|| queue.try_pop()).collect();
    assert_eq!(
        tail.iter().map(|s| s.lost_before).collect::<Vec<_>>(),
        [0, 1]
    );

    // Silence: one time-out after the DBC's 100 ms.
    let s = wait(&health, "a time-out", |s| s.timeouts == 1);
    assert_eq!(s.queue_drops, 0);
    drv.stop();
}
