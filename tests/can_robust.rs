//! Robustness of the CAN layer on arbitrary input (property tests: no panic, errors are
//! values), and the transmit thread keeping the heartbeat alive on the real clock.

use std::sync::{Arc, Mutex};
use std::time::Duration as StdDuration;

use proptest::prelude::*;
use ugv_perception::decide::status::{MonitorParams, StatusMonitor};
use ugv_perception::decide::track::{Detection, EgoMotion, TrackParams, TrackTable};
use ugv_perception::io::can::candump;
use ugv_perception::io::can::slcan::{self, Slcan};
use ugv_perception::io::can::{spawn_tx_thread, CanBackend, RxEvent, TxError, TxQueue};
use ugv_perception::io::health::monotonic_now;
use ugv_perception::time::Instant;
use ugv_perception::wire::can::messages::{self, decode, Status, SystemState};
use ugv_perception::wire::can::{CanFrame, CanId};

proptest! {
    #[test]
    fn slcan_lines_never_panic(line in proptest::collection::vec(any::<u8>(), 0..40)) {
        let _ = slcan::parse_line(&line);
    }

    #[test]
    fn slcan_stream_never_panics_and_frames_round_trip(
        bytes in proptest::collection::vec(any::<u8>(), 0..300),
        id in 0u32..0x800,
        data in proptest::collection::vec(any::<u8>(), 0..9),
    ) {
        let mut s = Slcan::new(std::io::Cursor::new(bytes));
        while let Ok(Some(_)) = s.try_recv() {}
        let f = CanFrame::new(CanId::standard(id).unwrap(), &data).unwrap();
        let mut out = [0u8; slcan::MAX_LINE];
        let n = slcan::encode_frame(&f, &mut out);
        prop_assert_eq!(slcan::parse_line(&out[..n - 1]), Ok(slcan::SlcanLine::Frame(f)));
    }

    #[test]
    fn candump_lines_never_panic(line in "\\PC{0,60}") {
        let _ = candump::parse_line(&line);
    }

    #[test]
    fn decoders_never_panic_and_reject_corruption(
        id in prop::sample::select(vec![0x0A0u32, 0x0A1, 0x0A2, 0x100, 0x101, 0x110, 0x120, 0x200, 0x201, 0x202, 0x203]),
        data in proptest::array::uniform8(any::<u8>()),
        flip in 0usize..64,
    ) {
        let f = CanFrame::new(CanId::standard(id).unwrap(), &data).unwrap();
        let _ = decode::<messages::VehMotion>(&f);
        let _ = decode::<messages::Status>(&f);
        let _ = decode::<messages::ObjB>(&f);
        // A valid frame with one flipped bit never passes the E2E check.
        let def = messages::by_id(id as u16).unwrap();
        let mut d = data;
        ugv_perception::wire::can::e2e::protect(def.data_id, data[1] % 15, &mut d);
        prop_assert!(ugv_perception::wire::can::e2e::check(def.data_id, &d).is_ok());
        d[flip / 8] ^= 1 << (flip % 8);
        prop_assert!(ugv_perception::wire::can::e2e::check(def.data_id, &d).is_err());
    }

    #[test]
    fn tracker_survives_arbitrary_detections(
        dets in proptest::collection::vec(
            (any::<f32>(), any::<f32>(), -1e3f32..1e3, -1e3f32..1e3, any::<f32>()), 0..40),
        steps in 1usize..6,
        speed in any::<f32>(),
        yaw_rate in any::<f32>(),
    ) {
        let mut tt: TrackTable<16> = TrackTable::new(TrackParams::default());
        let ds: Vec<Detection> = dets.iter().map(|&(x, y, l, w, yaw)| Detection {
            x, y, length: l, width: w, yaw, bel: 0.5, pl: 0.5, ..Default::default()
        }).collect();
        for k in 0..steps {
            tt.update(Instant::from_millis(100 * k as i64), EgoMotion { speed_mps: speed, yaw_rate_rps: yaw_rate }, &ds);
            prop_assert!(tt.len() <= 16);
        }
        for t in tt.iter() {
            prop_assert!(t.x.iter().all(|v| v.is_finite()));
        }
    }
}

/// Collects frames; the perception never runs, only the transmit thread.
#[derive(Clone, Default)]
struct Shared(Arc<Mutex<Vec<(Instant, CanFrame)>>>);
impl CanBackend for Shared {
    fn try_send(&mut self, f: &CanFrame, at: Instant) -> Result<(), TxError> {
        self.0.lock().unwrap().push((at, *f));
        Ok(())
    }
    fn try_recv(&mut self) -> Result<Option<RxEvent>, TxError> {
        Ok(None)
    }
}

#[test]
fn transmit_thread_keeps_the_heartbeat_coming_without_perception() {
    let sink = Shared::default();
    let queue = Arc::new(TxQueue::from_budget());
    let monitor = Arc::new(Mutex::new(StatusMonitor::new(
        MonitorParams::default(),
        monotonic_now(),
    )));
    let th = spawn_tx_thread(
        sink.clone(),
        Arc::clone(&queue),
        Arc::clone(&monitor),
        monotonic_now,
        StdDuration::from_millis(2),
    )
    .unwrap();
    std::thread::sleep(StdDuration::from_millis(450));
    th.stop();
    let frames = sink.0.lock().unwrap().clone();
    let beats: Vec<(Instant, Status)> = frames
        .iter()
        .filter(|(_, f)| f.id() == CanId::Standard(messages::STATUS.id))
        .map(|(t, f)| (*t, decode::<Status>(f).unwrap().0))
        .collect();
    assert!(beats.len() >= 4, "{} heartbeats in 450 ms", beats.len());
    // No perception cycle and no sensor: the heartbeat says so (SafeState after the stall
    // time-out), and keeps counting.
    assert_eq!(beats.last().unwrap().1.state, SystemState::SafeState);
    let diag = frames
        .iter()
        .filter(|(_, f)| f.id() == CanId::Standard(messages::DIAG.id))
        .count();
    assert_eq!(diag, beats.len());
    assert_eq!(queue.counts().to_tx_counts().dropped, 0);
}

#[test]
fn tx_queue_stress_accounts_for_every_frame() {
    use ugv_perception::wire::can::messages::{encode_with_counter, BrakeRequest, Diag};
    let queue = Arc::new(TxQueue::new(32));
    let producers = 4;
    let per = 20_000u64;
    let done = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let consumer = {
        let q = Arc::clone(&queue);
        let done = Arc::clone(&done);
        std::thread::spawn(move || {
            let mut got = 0u64;
            loop {
                match q.pop() {
                    Some(_) => got += 1,
                    None if done.load(std::sync::atomic::Ordering::Acquire) == producers => {
                        // drain what is left after the producers finished
                        while q.pop().is_some() {
                            got += 1;
                        }
                        return got;
                    }
                    None => std::thread::yield_now(),
                }
            }
        })
    };
    let handles: Vec<_> = (0..producers)
        .map(|p| {
            let q = Arc::clone(&queue);
            let done = Arc::clone(&done);
            std::thread::spawn(move || {
                for k in 0..per {
                    let f = if k % 5 == 0 {
                        encode_with_counter(
                            &BrakeRequest {
                                track_id: p as u8,
                                ..Default::default()
                            },
                            0,
                        )
                    } else {
                        encode_with_counter(
                            &Diag {
                                tx_dropped: k as u16,
                                ..Default::default()
                            },
                            0,
                        )
                    };
                    q.push(f);
                }
                done.fetch_add(1, std::sync::atomic::Ordering::Release);
            })
        })
        .collect();
    for h in handles {
        h.join().unwrap();
    }
    let got = consumer.join().unwrap();
    let c = queue.counts();
    let total = producers as u64 * per;
    assert_eq!(
        got + c.dropped_full + c.superseded,
        total,
        "{c:?}, got {got}"
    );
    assert!(queue.is_empty());
}
