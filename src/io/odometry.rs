//! Vehicle odometry in: speed and yaw rate from the `VEH_Motion` CAN frame of the project's
//! DBC (`can/ugv_perception.dbc`, id 0x0A0, 20 ms cycle, 100 ms time-out), decoded by
//! [`crate::wire::can::messages`] with its E2E CRC and alive counter.
//!
//! [`OdometryInput`] is the receive side of one vehicle: the thread that owns the CAN backend
//! hands it every received frame; it ignores other identifiers, checks CRC and counter,
//! pushes a fixed-size [`OdometrySample`] into a preallocated drop-oldest queue and keeps the
//! vehicle's [`DriverHealth`]: CRC failures, repeated (stale) counters as duplicates, counter
//! jumps as resynchronisations, silence beyond the DBC time-out as a time-out.
//!
//! [`OdometryDriver`] is the reader thread for a CAN device of its own (a second SocketCAN
//! socket on the vehicle bus, an slcan adapter): it polls any [`CanBackend`] and feeds the
//! input. Where one thread owns the only CAN device (the transmit thread of
//! [`crate::io::can`]), that thread calls [`OdometryInput::on_frame`] instead.
//!
//! Nothing here allocates after [`OdometryInput::new`].

use crate::sync::worker::Worker;
use std::sync::atomic::Ordering;
use std::sync::Arc;

use crate::config::budget;
use crate::io::can::{CanBackend, RxEvent};
use crate::io::health::{monotonic_now, DriverHealth, LinkState};
use crate::sync::queue::{DropOldestQueue, QueueError};
use crate::time::{Duration, Instant};
use crate::wire::can::e2e::{E2eError, E2eReceiver, E2eStatus};
use crate::wire::can::messages::{decode, VehMotion, VEH_MOTION};
use crate::wire::can::CanFrame;

/// One odometry reading.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OdometrySample {
    /// Host time the frame was received.
    pub received_at: Instant,
    /// Speed over ground, m/s, positive forward (0 when not valid).
    pub speed_mps: f32,
    /// Yaw rate, rad/s, positive to the left (0 when not valid).
    pub yaw_rate_rps: f32,
    /// The vehicle marks the speed valid.
    pub speed_valid: bool,
    /// The vehicle marks the yaw rate valid.
    pub yaw_rate_valid: bool,
    /// Alive counter of the frame (0–14).
    pub counter: u8,
    /// Frames lost just before this one, as the counter tells.
    pub lost_before: u8,
}

/// Bytes of one [`OdometrySample`] (memory.toml region `queues`).
pub const ODOMETRY_SAMPLE_BYTES: usize = core::mem::size_of::<OdometrySample>();
/// Bytes of the odometry queue (`[queues] can_rx_queue_depth` samples; region `queues`).
pub const ODOMETRY_QUEUE_BYTES: usize =
    DropOldestQueue::<OdometrySample>::storage_bytes(budget::QUEUES_CAN_RX_QUEUE_DEPTH);

/// What became of one received frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameOutcome {
    /// A sample was queued.
    Sample,
    /// Another message's identifier: not for us.
    Ignored,
    /// The frame failed the E2E check (CRC, counter value, length) and was dropped.
    Rejected(E2eError),
    /// The counter did not move: a stale repeat, dropped.
    Repeated,
}

/// The odometry receive side of one vehicle.
#[derive(Debug)]
pub struct OdometryInput {
    queue: Arc<DropOldestQueue<OdometrySample>>,
    health: Arc<DriverHealth>,
    e2e: E2eReceiver,
    last_ok: Option<Instant>,
    timed_out: bool,
    timeout: Duration,
}

impl OdometryInput {
    /// A receiver pushing into `queue`; tolerates up to 2 lost frames between two good ones
    /// before it calls the sequence broken.
    pub fn new(queue: Arc<DropOldestQueue<OdometrySample>>, health: Arc<DriverHealth>) -> Self {
        Self {
            queue,
            health,
            e2e: E2eReceiver::new(3),
            last_ok: None,
            timed_out: false,
            timeout: Duration::from_millis(i64::from(VEH_MOTION.timeout_ms)),
        }
    }

    /// A queue of `memory.toml [queues] can_rx_queue_depth` samples.
    ///
    /// # Errors
    /// [`QueueError::ZeroCapacity`] when the budget sets the depth to 0.
    pub fn queue_from_budget() -> Result<DropOldestQueue<OdometrySample>, QueueError> {
        DropOldestQueue::new(budget::QUEUES_CAN_RX_QUEUE_DEPTH)
    }

    /// Handles one received frame at host time `now`.
    pub fn on_frame(&mut self, frame: &CanFrame, now: Instant) -> FrameOutcome {
        match decode::<VehMotion>(frame) {
            Err(E2eError::WrongId) => {
                self.health.add_other_telegrams(1);
                FrameOutcome::Ignored
            }
            Err(e) => {
                match e {
                    E2eError::WrongCrc => self.health.add_crc_errors(1),
                    _ => self.health.add_malformed(1),
                }
                log::debug!("odometry: VEH_Motion frame rejected: {e}");
                FrameOutcome::Rejected(e)
            }
            Ok((m, counter)) => {
                let lost_before = match self.e2e.observe(counter) {
                    E2eStatus::Repeated => {
                        self.health.add_duplicates(1);
                        return FrameOutcome::Repeated;
                    }
                    E2eStatus::Initial | E2eStatus::Ok => 0,
                    E2eStatus::OkSomeLost(n) => {
                        log::debug!("odometry: {n} VEH_Motion frames lost (counter jumped)");
                        n
                    }
                    E2eStatus::WrongSequence => {
                        log::debug!("odometry: VEH_Motion counter out of sequence; resynchronised");
                        self.health.add_resyncs(1);
                        0
                    }
                };
                self.health.add_telegrams_ok(1);
                let sample = OdometrySample {
                    received_at: now,
                    speed_mps: if m.speed_valid { m.speed_mps } else { 0.0 },
                    yaw_rate_rps: if m.yaw_rate_valid {
                        m.yaw_rate_rps
                    } else {
                        0.0
                    },
                    speed_valid: m.speed_valid,
                    yaw_rate_valid: m.yaw_rate_valid,
                    counter,
                    lost_before,
                };
                if self.queue.push(sample).is_some() {
                    self.health.add_queue_drops(1);
                    log::debug!("odometry: queue full, oldest sample dropped");
                }
                self.health.scan_pushed(now);
                if self.timed_out || self.last_ok.is_none() {
                    log::info!("odometry: VEH_Motion streaming");
                }
                self.health.set_state(LinkState::Streaming);
                self.last_ok = Some(now);
                self.timed_out = false;
                FrameOutcome::Sample
            }
        }
    }

    /// Call periodically: true (and one time-out counted) when no good frame came for the
    /// DBC's time-out; the counter history is then forgotten, as E2E prescribes.
    pub fn check_timeout(&mut self, now: Instant) -> bool {
        let Some(last) = self.last_ok else {
            return false;
        };
        if !self.timed_out && now.since(last) > self.timeout {
            log::warn!(
                "odometry: no valid VEH_Motion for {} ms (time-out {} ms)",
                now.since(last).micros / 1000,
                self.timeout.micros / 1000
            );
            self.timed_out = true;
            self.health.add_timeouts(1);
            self.health.set_state(LinkState::Initialising);
            self.e2e.reset();
            return true;
        }
        false
    }

    /// True while the vehicle input is timed out.
    pub fn is_timed_out(&self) -> bool {
        self.timed_out
    }
}

/// A reader thread that polls a CAN backend and feeds an [`OdometryInput`].
#[derive(Debug)]
pub struct OdometryDriver {
    worker: Worker<()>,
}

impl OdometryDriver {
    /// Starts the thread: it drains `backend` (at most 64 events per round), hands every frame
    /// to `input` with the host time, checks the time-out, and sleeps `idle` when nothing is
    /// waiting. Bus-error events and backend I/O errors are counted as malformed input in the
    /// input's health.
    ///
    /// # Errors
    /// The OS error when the thread cannot be spawned.
    pub fn spawn<B: CanBackend + 'static>(
        mut backend: B,
        mut input: OdometryInput,
        idle: std::time::Duration,
    ) -> std::io::Result<Self> {
        let worker = Worker::spawn("odometry".into(), move |s| {
            while !s.load(Ordering::Relaxed) {
                let mut idle_round = true;
                for _ in 0..64 {
                    match backend.try_recv() {
                        Ok(Some(RxEvent::Frame(f))) => {
                            idle_round = false;
                            input.on_frame(&f, monotonic_now());
                        }
                        Ok(Some(RxEvent::BusError)) | Err(_) => {
                            input.health.add_malformed(1);
                            break;
                        }
                        Ok(Some(RxEvent::Command(_))) => idle_round = false,
                        Ok(None) => break,
                    }
                }
                input.check_timeout(monotonic_now());
                if idle_round {
                    std::thread::sleep(idle);
                }
            }
            input.health.set_state(LinkState::Idle);
        })?;
        Ok(Self { worker })
    }

    /// Stops the thread and waits for it.
    pub fn stop(self) {
        self.worker.stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::can::messages::encode_with_counter;
    use crate::wire::can::CanId;

    fn motion(speed: f32, yaw: f32, counter: u8) -> CanFrame {
        let m = VehMotion {
            speed_valid: true,
            yaw_rate_valid: true,
            speed_mps: speed,
            yaw_rate_rps: yaw,
        };
        encode_with_counter(&m, counter)
    }

    fn input() -> (
        OdometryInput,
        Arc<DropOldestQueue<OdometrySample>>,
        Arc<DriverHealth>,
    ) {
        let q = Arc::new(OdometryInput::queue_from_budget().unwrap());
        let h = Arc::new(DriverHealth::new());
        (OdometryInput::new(Arc::clone(&q), Arc::clone(&h)), q, h)
    }

    #[test]
    fn speed_and_yaw_rate_arrive_in_physical_units() {
        let (mut inp, q, _) = input();
        let t = Instant::from_millis(1000);
        assert_eq!(
            inp.on_frame(&motion(12.34, -0.1234, 0), t),
            FrameOutcome::Sample
        );
        let s = q.try_pop().unwrap();
        assert!((s.speed_mps - 12.34).abs() < 0.006, "{s:?}");
        assert!((s.yaw_rate_rps + 0.1234).abs() < 0.00006, "{s:?}");
        assert_eq!((s.counter, s.lost_before, s.received_at), (0, 0, t));
        // Wire check against the documented layout: speed 0.01 m/s signed 16 bit at bit 16,
        // yaw rate 0.0001 rad/s signed 16 bit at bit 32, little-endian.
        let f = motion(-1.5, 0.25, 1);
        let d = f.data8();
        assert_eq!(i16::from_le_bytes([d[2], d[3]]), -150);
        assert_eq!(i16::from_le_bytes([d[4], d[5]]), 2500);
    }

    #[test]
    fn corrupt_stale_foreign_and_lost_frames_are_counted() {
        let (mut inp, q, h) = input();
        let t = Instant::from_millis(0);
        let mut bad = *motion(1.0, 0.0, 0).data8();
        bad[3] ^= 0x40;
        let bad = CanFrame::new_standard8(0x0A0, bad).unwrap();
        assert_eq!(
            inp.on_frame(&bad, t),
            FrameOutcome::Rejected(E2eError::WrongCrc)
        );
        let other = CanFrame::new(CanId::Standard(0x120), &[0; 8]).unwrap();
        assert_eq!(inp.on_frame(&other, t), FrameOutcome::Ignored);
        assert_eq!(inp.on_frame(&motion(1.0, 0.0, 5), t), FrameOutcome::Sample);
        assert_eq!(
            inp.on_frame(&motion(1.0, 0.0, 5), t),
            FrameOutcome::Repeated
        );
        assert_eq!(inp.on_frame(&motion(1.0, 0.0, 7), t), FrameOutcome::Sample);
        let s = h.snapshot();
        assert_eq!(
            (
                s.crc_errors,
                s.other_telegrams,
                s.duplicates,
                s.telegrams_ok
            ),
            (1, 1, 1, 2)
        );
        assert_eq!(q.try_pop().map(|s| s.lost_before), Some(0));
        assert_eq!(q.try_pop().map(|s| s.lost_before), Some(1));
        // A counter jump beyond the tolerance is a resynchronisation, the sample is kept.
        assert_eq!(inp.on_frame(&motion(1.0, 0.0, 13), t), FrameOutcome::Sample);
        assert_eq!(h.snapshot().resyncs, 1);
    }

    #[test]
    fn silence_beyond_the_dbc_time_out_is_one_time_out() {
        let (mut inp, _, h) = input();
        assert!(
            !inp.check_timeout(Instant::from_millis(0)),
            "no time-out before the first frame"
        );
        inp.on_frame(&motion(3.0, 0.0, 0), Instant::from_millis(0));
        assert!(!inp.check_timeout(Instant::from_millis(100)));
        assert!(inp.check_timeout(Instant::from_millis(101)));
        assert!(
            !inp.check_timeout(Instant::from_millis(500)),
            "counted once"
        );
        assert!(inp.is_timed_out());
        assert_eq!(h.snapshot().timeouts, 1);
        // After a time-out the counter history restarts: any counter is accepted.
        assert_eq!(
            inp.on_frame(&motion(3.0, 0.0, 9), Instant::from_millis(600)),
            FrameOutcome::Sample
        );
        assert!(!inp.is_timed_out());
    }

    #[test]
    fn a_full_queue_drops_the_oldest_sample_and_counts_it() {
        let (mut inp, q, h) = input();
        let n = q.capacity() as u8 + 3;
        for i in 0..n {
            inp.on_frame(
                &motion(f32::from(i), 0.0, i % 15),
                Instant::from_millis(i64::from(i) * 20),
            );
        }
        assert_eq!(h.snapshot().queue_drops, 3);
        assert_eq!(q.try_pop().map(|s| s.speed_mps.round() as u8), Some(3));
    }
}
