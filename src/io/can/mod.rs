//! CAN backends (std) and the transmit path that never blocks the perception cycle.
//!
//! | module | backend |
//! | --- | --- |
//! | [`socketcan`] | Linux SocketCAN by interface name (`can0`), for the vehicle |
//! | [`slcan`] | Lawicel serial-line CAN adapters over a serial port |
//! | [`candump`] | `candump -L` log files, written and read |
//!
//! Every backend implements [`CanBackend`]: `try_send` and `try_recv` never wait.
//!
//! **Transmit path.** The perception thread calls [`TxQueue::push`], which is lock-free and
//! never waits. Safety frames — `UGV_BrakeRequest` and `UGV_Status` — go to one-slot
//! mailboxes that always hold the newest frame of their kind (an unsent older one is
//! replaced and counted); every other frame goes to a fixed queue of
//! `memory.toml [queues] can_tx_queue_depth` frames that drops its oldest frame when full
//! (counted). A [`TxWorker`] on a low-priority thread owns the backend and drains the
//! mailboxes first, then the queue; a write that fails with a bus error is counted, a
//! safety frame is put back unless a newer one is already waiting. The counts reach the
//! heartbeat through [`TxQueue::counts`] → [`StatusMonitor::set_tx_counts`](crate::decide::status::StatusMonitor::set_tx_counts).

pub mod candump;
pub mod slcan;
pub mod socketcan;

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use crossbeam_queue::ArrayQueue;

use crate::config::budget;
use crate::decide::status::{StatusMonitor, TxCounts};
use crate::time::Instant;
use crate::wire::can::messages::{BRAKE_REQUEST, STATUS};
use crate::wire::can::{CanFrame, CanId};

/// Why a backend could not send or receive right now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TxError {
    /// The device buffer is full; try again later (nothing was sent).
    WouldBlock,
    /// The bus reported an error (error frame, bus-off, network down).
    Bus,
    /// Another I/O error (closed port, unplugged adapter).
    Io(std::io::ErrorKind),
}

impl core::fmt::Display for TxError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            TxError::WouldBlock => f.write_str("CAN device buffer full (nothing was sent)"),
            TxError::Bus => f.write_str("CAN bus error (error frame, bus-off or network down)"),
            TxError::Io(kind) => write!(f, "CAN I/O error: {kind}"),
        }
    }
}

impl core::error::Error for TxError {}

/// Something a backend received.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RxEvent {
    /// A data frame.
    Frame(CanFrame),
    /// An error frame or error status (bus-off, error-passive, NACK from the adapter).
    BusError,
    /// A line or command that is not a frame (slcan peers send `C`, `S6`, `O`, …): its first
    /// byte.
    Command(u8),
}

/// A CAN device: never waits.
pub trait CanBackend: Send {
    /// Sends `frame`; `at` is the send time (used by log backends for the timestamp).
    ///
    /// # Errors
    /// [`TxError::WouldBlock`] when the device cannot take it now, [`TxError::Bus`],
    /// [`TxError::Io`].
    fn try_send(&mut self, frame: &CanFrame, at: Instant) -> Result<(), TxError>;

    /// Returns the next received event, `None` when nothing is waiting.
    ///
    /// # Errors
    /// [`TxError::Io`] when the device failed.
    fn try_recv(&mut self) -> Result<Option<RxEvent>, TxError>;
}

impl<B: CanBackend + ?Sized> CanBackend for Box<B> {
    fn try_send(&mut self, frame: &CanFrame, at: Instant) -> Result<(), TxError> {
        (**self).try_send(frame, at)
    }

    fn try_recv(&mut self) -> Result<Option<RxEvent>, TxError> {
        (**self).try_recv()
    }
}

/// Running totals of the transmit path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TxQueueCounts {
    /// Frames handed to the backend successfully.
    pub sent: u64,
    /// Frames dropped from the full queue (oldest first).
    pub dropped_full: u64,
    /// Safety frames replaced by a newer one before they were sent.
    pub superseded: u64,
    /// Frames lost to write errors.
    pub dropped_on_error: u64,
    /// Bus error events (failed writes and received error frames).
    pub bus_errors: u64,
}

impl TxQueueCounts {
    /// What the heartbeat reports.
    pub fn to_tx_counts(self) -> TxCounts {
        TxCounts {
            dropped: self.dropped_full + self.superseded + self.dropped_on_error,
            bus_errors: self.bus_errors,
        }
    }
}

/// What [`TxQueue::push`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PushOutcome {
    /// Queued; nothing was lost.
    Queued,
    /// A safety frame replaced an older, unsent one of its kind (counted).
    Superseded,
    /// The queue was full: its oldest frame was dropped (counted).
    DroppedOldest,
}

/// The fixed-size, lock-free transmit queue with safety mailboxes.
#[derive(Debug)]
pub struct TxQueue {
    brake: ArrayQueue<CanFrame>,
    status: ArrayQueue<CanFrame>,
    normal: ArrayQueue<CanFrame>,
    sent: AtomicU64,
    dropped_full: AtomicU64,
    superseded: AtomicU64,
    dropped_on_error: AtomicU64,
    bus_errors: AtomicU64,
}

/// True for the frames the transmit path must never lose to a full queue.
pub fn is_safety_frame(frame: &CanFrame) -> bool {
    frame.id() == CanId::Standard(BRAKE_REQUEST.id) || frame.id() == CanId::Standard(STATUS.id)
}

impl TxQueue {
    /// A queue of `depth` ordinary frames (at least 1) plus the two safety mailboxes.
    pub fn new(depth: usize) -> Self {
        Self {
            brake: ArrayQueue::new(1),
            status: ArrayQueue::new(1),
            normal: ArrayQueue::new(depth.max(1)),
            sent: AtomicU64::new(0),
            dropped_full: AtomicU64::new(0),
            superseded: AtomicU64::new(0),
            dropped_on_error: AtomicU64::new(0),
            bus_errors: AtomicU64::new(0),
        }
    }

    /// A queue sized by `memory.toml [queues] can_tx_queue_depth`.
    pub fn from_budget() -> Self {
        Self::new(budget::QUEUES_CAN_TX_QUEUE_DEPTH)
    }

    /// Approximate heap bytes of a queue of `depth` (`memory.toml` region `[queues]`):
    /// each slot holds a frame and a sequence stamp.
    pub const fn bytes(depth: usize) -> usize {
        (depth + 2) * (core::mem::size_of::<CanFrame>() + core::mem::size_of::<usize>())
    }

    /// Ordinary-frame capacity.
    pub fn capacity(&self) -> usize {
        self.normal.capacity()
    }

    /// Queues `frame`; never waits, never fails (losses are counted and reported).
    pub fn push(&self, frame: CanFrame) -> PushOutcome {
        let q = if frame.id() == CanId::Standard(BRAKE_REQUEST.id) {
            &self.brake
        } else if frame.id() == CanId::Standard(STATUS.id) {
            &self.status
        } else {
            &self.normal
        };
        match q.force_push(frame) {
            None => PushOutcome::Queued,
            Some(_) if is_safety_frame(&frame) => {
                self.superseded.fetch_add(1, Ordering::Relaxed);
                PushOutcome::Superseded
            }
            Some(old) => {
                self.dropped_full.fetch_add(1, Ordering::Relaxed);
                log::debug!(
                    "can tx: queue full (memory.toml [queues] can_tx_queue_depth), frame {:#05x} dropped",
                    old.id().raw()
                );
                PushOutcome::DroppedOldest
            }
        }
    }

    /// The next frame to send: the brake request, then the heartbeat, then the queue.
    pub fn pop(&self) -> Option<CanFrame> {
        self.brake
            .pop()
            .or_else(|| self.status.pop())
            .or_else(|| self.normal.pop())
    }

    /// Frames waiting (mailboxes included).
    pub fn len(&self) -> usize {
        self.brake.len() + self.status.len() + self.normal.len()
    }

    /// True when nothing waits.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// A bus error event seen by the receiver (error frame, adapter NACK).
    pub fn note_bus_error(&self) {
        self.bus_errors.fetch_add(1, Ordering::Relaxed);
    }

    /// Puts back a safety frame whose write failed, unless a newer one already waits.
    fn requeue_safety(&self, frame: CanFrame) {
        let q = if frame.id() == CanId::Standard(BRAKE_REQUEST.id) {
            &self.brake
        } else {
            &self.status
        };
        if q.push(frame).is_err() {
            self.dropped_on_error.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Running totals.
    pub fn counts(&self) -> TxQueueCounts {
        TxQueueCounts {
            sent: self.sent.load(Ordering::Relaxed),
            dropped_full: self.dropped_full.load(Ordering::Relaxed),
            superseded: self.superseded.load(Ordering::Relaxed),
            dropped_on_error: self.dropped_on_error.load(Ordering::Relaxed),
            bus_errors: self.bus_errors.load(Ordering::Relaxed),
        }
    }
}

/// Owns a backend and moves frames from a [`TxQueue`] to it.
#[derive(Debug)]
pub struct TxWorker<B: CanBackend> {
    backend: B,
    pending: Option<CanFrame>,
}

impl<B: CanBackend> TxWorker<B> {
    /// A worker for `backend`.
    pub fn new(backend: B) -> Self {
        Self {
            backend,
            pending: None,
        }
    }

    /// The backend.
    pub fn backend(&self) -> &B {
        &self.backend
    }

    /// The backend, mutably (to receive).
    pub fn backend_mut(&mut self) -> &mut B {
        &mut self.backend
    }

    /// Gives the backend back.
    pub fn into_inner(self) -> B {
        self.backend
    }

    /// Sends queued frames until the queue is empty, the device would block, or
    /// `max_frames` were sent; returns the number sent.
    pub fn service(&mut self, queue: &TxQueue, now: Instant, max_frames: usize) -> usize {
        let mut sent = 0;
        while sent < max_frames {
            let Some(frame) = self.pending.take().or_else(|| queue.pop()) else {
                break;
            };
            match self.backend.try_send(&frame, now) {
                Ok(()) => {
                    queue.sent.fetch_add(1, Ordering::Relaxed);
                    sent += 1;
                }
                Err(TxError::WouldBlock) => {
                    // A newer safety frame beats a blocked older one of its kind.
                    if is_safety_frame(&frame) {
                        queue.requeue_safety(frame);
                    } else {
                        self.pending = Some(frame);
                    }
                    break;
                }
                Err(e @ (TxError::Bus | TxError::Io(_))) => {
                    log::warn!("can tx: {e}");
                    queue.bus_errors.fetch_add(1, Ordering::Relaxed);
                    if is_safety_frame(&frame) {
                        queue.requeue_safety(frame);
                    } else {
                        queue.dropped_on_error.fetch_add(1, Ordering::Relaxed);
                    }
                    break;
                }
            }
        }
        sent
    }
}

/// Handle of the transmit thread started by [`spawn_tx_thread`].
#[derive(Debug)]
pub struct TxThread {
    worker: crate::sync::worker::Worker<()>,
}

impl TxThread {
    /// Stops the thread and waits for it.
    pub fn stop(self) {
        self.worker.stop();
    }
}

/// Starts the low-priority transmit thread: every `tick` it receives (vehicle frames go to
/// the monitor, error events are counted), emits the heartbeat when due, and drains the
/// queue into the backend. The heartbeat keeps coming while this thread lives.
///
/// # Errors
/// The OS error when the thread cannot be spawned.
pub fn spawn_tx_thread<B: CanBackend + 'static>(
    backend: B,
    queue: Arc<TxQueue>,
    monitor: Arc<Mutex<StatusMonitor>>,
    clock: fn() -> Instant,
    tick: std::time::Duration,
) -> std::io::Result<TxThread> {
    let worker = crate::sync::worker::Worker::spawn("can-tx".into(), move |stop2| {
        let mut worker = TxWorker::new(backend);
        while !stop2.load(Ordering::Relaxed) {
            let now = clock();
            for _ in 0..64 {
                match worker.backend_mut().try_recv() {
                    Ok(Some(RxEvent::Frame(f))) => {
                        if f.id() == CanId::Standard(crate::wire::can::messages::VEH_MOTION.id) {
                            if let Ok(mut m) = monitor.lock() {
                                m.vehicle_frame(now, &f);
                            }
                        }
                    }
                    Ok(Some(RxEvent::BusError)) => queue.note_bus_error(),
                    Ok(Some(RxEvent::Command(_))) => {}
                    Ok(None) => break,
                    Err(_) => {
                        queue.note_bus_error();
                        break;
                    }
                }
            }
            if let Ok(mut m) = monitor.lock() {
                m.set_tx_counts(queue.counts().to_tx_counts());
                if let Some((_, frames)) = m.poll(now) {
                    for f in frames {
                        queue.push(f);
                    }
                }
            }
            worker.service(&queue, now, usize::MAX);
            std::thread::sleep(tick);
        }
        // Flush what is left.
        worker.service(&queue, clock(), queue.len());
    })?;
    Ok(TxThread { worker })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::can::messages::{encode_with_counter, BrakeRequest, Diag};

    /// A backend that accepts `room` frames, then blocks or fails.
    struct Mock {
        sent: Vec<CanFrame>,
        room: usize,
        fail: Option<TxError>,
    }

    impl CanBackend for Mock {
        fn try_send(&mut self, frame: &CanFrame, _at: Instant) -> Result<(), TxError> {
            if self.sent.len() >= self.room {
                return Err(self.fail.unwrap_or(TxError::WouldBlock));
            }
            self.sent.push(*frame);
            Ok(())
        }
        fn try_recv(&mut self) -> Result<Option<RxEvent>, TxError> {
            Ok(None)
        }
    }

    fn brake(id: u8) -> CanFrame {
        encode_with_counter(
            &BrakeRequest {
                track_id: id,
                ..Default::default()
            },
            0,
        )
    }
    fn diag(n: u16) -> CanFrame {
        encode_with_counter(
            &Diag {
                tx_dropped: n,
                ..Default::default()
            },
            0,
        )
    }

    #[test]
    fn full_queue_drops_oldest_and_keeps_newest_safety_frame() {
        let q = TxQueue::new(4);
        for n in 0..6 {
            q.push(diag(n));
        }
        assert_eq!(q.push(brake(1)), PushOutcome::Queued);
        assert_eq!(q.push(brake(2)), PushOutcome::Superseded);
        let c = q.counts();
        assert_eq!((c.dropped_full, c.superseded), (2, 1));
        assert_eq!(c.to_tx_counts().dropped, 3);
        let mut w = TxWorker::new(Mock {
            sent: vec![],
            room: 100,
            fail: None,
        });
        assert_eq!(w.service(&q, Instant::default(), usize::MAX), 5);
        let sent = &w.backend().sent;
        assert_eq!(sent[0], brake(2), "newest brake request first");
        assert_eq!(
            &sent[1..],
            &[diag(2), diag(3), diag(4), diag(5)],
            "oldest dropped"
        );
        assert_eq!(q.counts().sent, 5);
    }

    #[test]
    fn blocked_device_keeps_frames_and_bus_errors_are_counted() {
        let q = TxQueue::new(8);
        q.push(diag(1));
        q.push(diag(2));
        let mut w = TxWorker::new(Mock {
            sent: vec![],
            room: 0,
            fail: None,
        });
        assert_eq!(w.service(&q, Instant::default(), usize::MAX), 0);
        w.backend_mut().room = 10;
        assert_eq!(w.service(&q, Instant::default(), usize::MAX), 2);
        assert_eq!(
            w.backend().sent,
            vec![diag(1), diag(2)],
            "order kept across a block"
        );

        let mut w = TxWorker::new(Mock {
            sent: vec![],
            room: 0,
            fail: Some(TxError::Bus),
        });
        q.push(brake(7));
        q.push(diag(3));
        w.service(&q, Instant::default(), usize::MAX);
        let c = q.counts();
        assert_eq!(c.bus_errors, 1);
        assert_eq!(q.len(), 2, "the brake request waits for the next attempt");
        q.push(brake(8));
        assert_eq!(q.counts().superseded, 1);
        w.backend_mut().room = 10;
        w.service(&q, Instant::default(), usize::MAX);
        assert_eq!(w.backend().sent, vec![brake(8), diag(3)]);
    }

    #[test]
    fn budget_sized_queue() {
        let q = TxQueue::from_budget();
        assert_eq!(q.capacity(), budget::QUEUES_CAN_TX_QUEUE_DEPTH);
        assert!(TxQueue::bytes(budget::QUEUES_CAN_TX_QUEUE_DEPTH) < budget::QUEUES_BUDGET_BYTES);
    }
}
