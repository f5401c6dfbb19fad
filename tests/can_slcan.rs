//! slcan over real pseudo-terminals with `python-can`'s slcan interface as the independent
//! client: our backend (through the `serialport` crate) sends a replayed run, python-can
//! receives it and cantools decodes every frame (CRC, counters, ranges); python-can then
//! sends `VEH_Motion` frames encoded by cantools, which our backend receives and the status
//! monitor accepts.
//!
//! Wiring: two pty pairs (`openpty` via libc, `io::pty::PtyPair`); our backend opens one
//! slave, python-can the other, and a thread copies bytes between the two masters — a
//! null-modem cable.

mod can_support;

use std::io::{Read, Write};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant as StdInstant};

use can_support::{replay_run, root, s};
use ugv_perception::decide::status::{MonitorParams, StatusMonitor};
use ugv_perception::io::can::slcan::Slcan;
use ugv_perception::io::can::{CanBackend, RxEvent, TxError};
use ugv_perception::testkit::pty::PtyPair;
use ugv_perception::time::Instant;
use ugv_perception::wire::can::messages::{decode, VehMotion};
use ugv_perception::wire::can::CanFrame;

/// Counts frames (to know how many python must expect).
struct Count(u64);
impl CanBackend for Count {
    fn try_send(&mut self, _: &CanFrame, _: Instant) -> Result<(), TxError> {
        self.0 += 1;
        Ok(())
    }
    fn try_recv(&mut self) -> Result<Option<RxEvent>, TxError> {
        Ok(None)
    }
}

/// Retries a backend that would block (the test paces itself on the slow client; the
/// non-blocking behaviour is unit-tested in `io::can`).
struct Patient<B>(B);
impl<B: CanBackend> CanBackend for Patient<B> {
    fn try_send(&mut self, f: &CanFrame, at: Instant) -> Result<(), TxError> {
        let start = StdInstant::now();
        loop {
            match self.0.try_send(f, at) {
                Err(TxError::WouldBlock) if start.elapsed() < Duration::from_secs(10) => {
                    std::thread::sleep(Duration::from_micros(200));
                }
                r => return r,
            }
        }
    }
    fn try_recv(&mut self) -> Result<Option<RxEvent>, TxError> {
        self.0.try_recv()
    }
}

fn bridge(mut a: PtyPair, mut b: PtyPair, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let mut buf = [0u8; 512];
        while !stop.load(Ordering::Relaxed) {
            let mut moved = false;
            for dir in 0..2 {
                let (from, to) = if dir == 0 {
                    (&mut a, &mut b)
                } else {
                    (&mut b, &mut a)
                };
                match from.master().read(&mut buf) {
                    Ok(n) if n > 0 => {
                        to.write_master(&buf[..n]).expect("bridge write");
                        moved = true;
                    }
                    Ok(_) | Err(_) => {}
                }
            }
            if !moved {
                std::thread::sleep(Duration::from_micros(300));
            }
        }
        let _ = a.master().flush();
    })
}

#[test]
fn slcan_run_is_received_and_decoded_by_python_can_and_cantools() {
    let (_, expected) = replay_run(Count(0), 3);
    let ours = PtyPair::open().expect("openpty");
    let theirs = PtyPair::open().expect("openpty");
    let our_path = ours.slave_path().to_string_lossy().into_owned();
    let their_path = theirs.slave_path().to_string_lossy().into_owned();
    let stop = Arc::new(AtomicBool::new(false));
    let bridge = bridge(ours, theirs, Arc::clone(&stop));

    let script = root().join("hil/can_check.py");
    let dbc = can_support::dbc();
    let count = expected.to_string();
    let child = Command::new("python3")
        .args([
            s(&script),
            "slcan",
            s(&dbc),
            &their_path,
            &count,
            "--send-motion",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 with python-can (hil/requirements.txt)");

    let mut link = Slcan::open(&our_path, 115_200, 500_000).expect("open slcan on the pty");
    // python-can opens its channel with `C`, `S6`, `O`: wait for its `O` before sending,
    // because pyserial flushes its input when it opens the port.
    let deadline = StdInstant::now() + Duration::from_secs(20);
    let mut commands = Vec::new();
    while !commands.contains(&b'O') {
        assert!(
            StdInstant::now() < deadline,
            "python-can never opened the channel: {commands:?}"
        );
        match link.try_recv().unwrap() {
            Some(RxEvent::Command(c)) => commands.push(c),
            Some(other) => panic!("unexpected {other:?}"),
            None => std::thread::sleep(Duration::from_millis(2)),
        }
    }
    assert!(
        commands.contains(&b'S'),
        "bit rate command seen: {commands:?}"
    );

    let (Patient(mut link), sent) = replay_run(Patient(link), 3);
    assert_eq!(sent, expected);

    // python-can answers with three VEH_Motion frames encoded by cantools.
    let mut monitor = StatusMonitor::new(MonitorParams::default(), Instant::from_millis(0));
    let mut motions = Vec::new();
    let deadline = StdInstant::now() + Duration::from_secs(20);
    while motions.len() < 3 && StdInstant::now() < deadline {
        match link.try_recv().unwrap() {
            Some(RxEvent::Frame(f)) => {
                let (m, counter) = decode::<VehMotion>(&f).expect("valid VEH_Motion");
                assert!(monitor
                    .vehicle_frame(Instant::from_millis(10), &f)
                    .is_some());
                motions.push((m, counter));
            }
            Some(_) => {}
            None => std::thread::sleep(Duration::from_millis(2)),
        }
    }
    let out = child.wait_with_output().unwrap();
    stop.store(true, Ordering::Relaxed);
    bridge.join().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let json: serde_json::Value =
        serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{e}: {stdout} {stderr}"));
    assert!(
        out.status.success(),
        "python-can side failed: {json}\n{stderr}"
    );
    println!(
        "python-can received {expected} frames: {}",
        json["per_message"]
    );
    assert_eq!(json["received"], serde_json::json!(expected));
    for key in ["crc_errors", "counter_errors", "range_errors", "unknown"] {
        assert_eq!(json[key], serde_json::json!([]), "{key}");
    }
    assert_eq!(
        json["per_message"]["UGV_BrakeRequest"],
        serde_json::json!(31)
    );
    assert_eq!(motions.len(), 3, "python-can's frames reached our backend");
    for (k, (m, counter)) in motions.iter().enumerate() {
        assert_eq!(usize::from(*counter), k);
        assert!(m.speed_valid && m.yaw_rate_valid);
        assert!((m.speed_mps - 4.2).abs() < 0.006 && (m.yaw_rate_rps - 0.1).abs() < 1e-4);
    }
    assert_eq!(link.counts().malformed, 0);
}
