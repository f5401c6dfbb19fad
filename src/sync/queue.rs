//! Preallocated drop-oldest hand-off queue between a reader thread and the perception thread.
//!
//! [`DropOldestQueue`] wraps a crossbeam [`ArrayQueue`]: all slots are allocated once, in
//! [`DropOldestQueue::new`], and never again. A push into a full queue displaces the oldest
//! record (atomically, through [`ArrayQueue::force_push`]), counts it as dropped and hands it
//! back to the caller, so nothing is lost silently. The counters obey, at every quiescent
//! point, `pushed == popped + dropped + len`.
//!
//! Any number of producers and consumers may share one queue (`&self` methods, `Sync`).

use core::sync::atomic::{AtomicU64, Ordering};
use crossbeam_queue::ArrayQueue;

/// Why a queue could not be created.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QueueError {
    /// A capacity of zero was asked for; a queue holds at least one record.
    ZeroCapacity,
}

impl core::fmt::Display for QueueError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            QueueError::ZeroCapacity => f.write_str("queue capacity must be at least 1"),
        }
    }
}

impl core::error::Error for QueueError {}

/// A snapshot of a queue's counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct QueueCounters {
    /// Records offered with [`DropOldestQueue::push`].
    pub pushed: u64,
    /// Records taken out with [`DropOldestQueue::try_pop`].
    pub popped: u64,
    /// Records displaced by a push into a full queue.
    pub dropped: u64,
    /// Records in the queue when the snapshot was taken.
    pub len: usize,
    /// Slots of the queue.
    pub capacity: usize,
}

/// A fixed-capacity multi-producer multi-consumer queue that drops its oldest record when full.
pub struct DropOldestQueue<T> {
    queue: ArrayQueue<T>,
    pushed: AtomicU64,
    popped: AtomicU64,
    dropped: AtomicU64,
}

impl<T> DropOldestQueue<T> {
    /// Bytes of slot storage a queue of `capacity` records of `T` allocates (one slot is a `T`
    /// plus crossbeam's stamp word).
    pub const fn storage_bytes(capacity: usize) -> usize {
        capacity * (core::mem::size_of::<T>() + core::mem::size_of::<usize>())
    }

    /// Allocates a queue with room for `capacity` records. This is the only allocation.
    ///
    /// # Errors
    /// [`QueueError::ZeroCapacity`] when `capacity` is 0.
    pub fn new(capacity: usize) -> Result<Self, QueueError> {
        if capacity == 0 {
            return Err(QueueError::ZeroCapacity);
        }
        Ok(Self {
            queue: ArrayQueue::new(capacity),
            pushed: AtomicU64::new(0),
            popped: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
        })
    }

    /// Appends `item`. When the queue is full the oldest record is removed, counted as dropped
    /// and returned (so a pool of reusable buffers can take it back); otherwise `None`.
    /// Never blocks, never allocates.
    pub fn push(&self, item: T) -> Option<T> {
        self.pushed.fetch_add(1, Ordering::Relaxed);
        let displaced = self.queue.force_push(item);
        if displaced.is_some() {
            let dropped = self.dropped.fetch_add(1, Ordering::Relaxed) + 1;
            log::trace!("queue: full, oldest record dropped ({dropped} so far)");
        }
        displaced
    }

    /// Takes the oldest record, `None` when the queue is empty. Never blocks.
    pub fn try_pop(&self) -> Option<T> {
        let item = self.queue.pop();
        if item.is_some() {
            self.popped.fetch_add(1, Ordering::Relaxed);
        }
        item
    }

    /// Records currently queued.
    pub fn len(&self) -> usize {
        self.queue.len()
    }

    /// True when no record is queued.
    pub fn is_empty(&self) -> bool {
        self.queue.is_empty()
    }

    /// Slots of the queue.
    pub fn capacity(&self) -> usize {
        self.queue.capacity()
    }

    /// Records dropped so far because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// The counters. Exact once producers and consumers are quiescent; while they run each
    /// field is individually up to date but the fields may be from slightly different moments.
    pub fn counters(&self) -> QueueCounters {
        QueueCounters {
            pushed: self.pushed.load(Ordering::Relaxed),
            popped: self.popped.load(Ordering::Relaxed),
            dropped: self.dropped.load(Ordering::Relaxed),
            len: self.queue.len(),
            capacity: self.queue.capacity(),
        }
    }
}

impl<T> core::fmt::Debug for DropOldestQueue<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("DropOldestQueue")
            .field("counters", &self.counters())
            .finish()
    }
}

/// A pool of preallocated boxed slots handed from one producer to consumers by pointer,
/// with drop-oldest semantics: the zero-copy way to move large records (a `Scan` is tens of
/// kilobytes) through a [`DropOldestQueue`].
///
/// All `depth + 2` slots are allocated in [`SlotChannel::new`] (queue depth, plus one being
/// filled by the producer and one held by a consumer); afterwards slots only circulate
/// between the free list and the queue, so nothing is allocated or freed.
pub struct SlotChannel<T> {
    full: DropOldestQueue<Box<T>>,
    free: ArrayQueue<Box<T>>,
    starved: AtomicU64,
}

impl<T> SlotChannel<T> {
    /// Bytes of slot storage for a channel of `depth` (the boxed records and queue slots).
    pub const fn storage_bytes(depth: usize) -> usize {
        (depth + 2) * core::mem::size_of::<T>()
            + DropOldestQueue::<Box<T>>::storage_bytes(depth)
            + (depth + 2) * 2 * core::mem::size_of::<usize>()
    }

    /// Allocates `depth + 2` slots with `make` and a queue of `depth`.
    ///
    /// # Errors
    /// [`QueueError::ZeroCapacity`] when `depth` is 0.
    pub fn new(depth: usize, mut make: impl FnMut() -> Box<T>) -> Result<Self, QueueError> {
        let full = DropOldestQueue::new(depth)?;
        let free = ArrayQueue::new(depth + 2);
        for _ in 0..depth + 2 {
            let _ = free.push(make());
        }
        Ok(Self {
            full,
            free,
            starved: AtomicU64::new(0),
        })
    }

    /// A free slot for the producer to fill (its old contents are stale; clear it). When every
    /// slot is queued or held, the oldest queued record is taken back and counted as dropped.
    /// `None` only when consumers hold every slot (counted in [`SlotChannel::starved`]).
    pub fn acquire(&self) -> Option<Box<T>> {
        if let Some(b) = self.free.pop() {
            return Some(b);
        }
        if let Some(b) = self.full.queue.pop() {
            self.full.dropped.fetch_add(1, Ordering::Relaxed);
            return Some(b);
        }
        self.starved.fetch_add(1, Ordering::Relaxed);
        None
    }

    /// Queues a filled slot; a displaced oldest record goes back to the free list and is
    /// counted as dropped. Returns true when a record was dropped.
    pub fn publish(&self, slot: Box<T>) -> bool {
        match self.full.push(slot) {
            Some(old) => {
                self.release(old);
                true
            }
            None => false,
        }
    }

    /// Takes the oldest queued record, if any; hand it back with [`SlotChannel::release`].
    pub fn try_recv(&self) -> Option<Box<T>> {
        self.full.try_pop()
    }

    /// True when a record waits (the consumer polls this to run as soon as one comes).
    pub fn has_pending(&self) -> bool {
        !self.full.is_empty()
    }

    /// Returns a slot to the free list.
    pub fn release(&self, slot: Box<T>) {
        // The free list has room for every slot ever made, so this cannot fail; if a caller
        // released a slot not made here, it is freed (never panics).
        let _ = self.free.push(slot);
    }

    /// Times [`SlotChannel::acquire`] found no slot at all.
    pub fn starved(&self) -> u64 {
        self.starved.load(Ordering::Relaxed)
    }

    /// The queue's counters (`dropped` includes records taken back by `acquire`).
    pub fn counters(&self) -> QueueCounters {
        self.full.counters()
    }
}

impl<T> core::fmt::Debug for SlotChannel<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("SlotChannel")
            .field("counters", &self.counters())
            .field("free", &self.free.len())
            .finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicBool;
    use std::sync::Arc;

    #[test]
    fn zero_capacity_is_refused() {
        assert_eq!(
            DropOldestQueue::<u32>::new(0).err(),
            Some(QueueError::ZeroCapacity)
        );
    }

    #[test]
    fn full_queue_drops_the_oldest_and_counts_it() {
        let q = DropOldestQueue::new(3).unwrap();
        for i in 0..3u32 {
            assert_eq!(q.push(i), None);
        }
        assert_eq!(q.push(3), Some(0));
        assert_eq!(q.push(4), Some(1));
        assert_eq!(q.try_pop(), Some(2));
        assert_eq!(q.try_pop(), Some(3));
        assert_eq!(q.try_pop(), Some(4));
        assert_eq!(q.try_pop(), None);
        let c = q.counters();
        assert_eq!(
            (c.pushed, c.popped, c.dropped, c.len, c.capacity),
            (5, 3, 2, 0, 3)
        );
    }

    #[test]
    fn storage_bytes_scales_with_record_size() {
        assert_eq!(
            DropOldestQueue::<[u8; 100]>::storage_bytes(4),
            4 * (100 + 8)
        );
    }

    /// Four producers and two consumers hammer a small queue; every item is seen exactly once,
    /// either popped by a consumer or handed back to its producer as dropped.
    #[test]
    fn stress_every_item_is_accounted_for() {
        const PRODUCERS: u64 = 4;
        const PER_PRODUCER: u64 = 50_000;
        let q = Arc::new(DropOldestQueue::<u64>::new(8).unwrap());
        let done = Arc::new(AtomicBool::new(false));
        let mut producers = Vec::new();
        for p in 0..PRODUCERS {
            let q = Arc::clone(&q);
            producers.push(std::thread::spawn(move || {
                let mut dropped = Vec::new();
                for i in 0..PER_PRODUCER {
                    if let Some(old) = q.push(p * PER_PRODUCER + i) {
                        dropped.push(old);
                    }
                }
                dropped
            }));
        }
        let mut consumers = Vec::new();
        for _ in 0..2 {
            let q = Arc::clone(&q);
            let done = Arc::clone(&done);
            consumers.push(std::thread::spawn(move || {
                let mut got = Vec::new();
                loop {
                    match q.try_pop() {
                        Some(v) => got.push(v),
                        None if done.load(Ordering::Acquire) && q.is_empty() => break,
                        None => std::hint::spin_loop(),
                    }
                }
                got
            }));
        }
        let mut seen = vec![0u8; (PRODUCERS * PER_PRODUCER) as usize];
        let mut n_dropped = 0u64;
        for h in producers {
            for v in h.join().unwrap() {
                seen[v as usize] += 1;
                n_dropped += 1;
            }
        }
        done.store(true, Ordering::Release);
        let mut n_popped = 0u64;
        for h in consumers {
            let got = h.join().unwrap();
            // Items of one producer reach one consumer in the order they were pushed.
            let mut last = vec![None; PRODUCERS as usize];
            for &v in &got {
                let p = (v / PER_PRODUCER) as usize;
                if let Some(prev) = last[p] {
                    assert!(v > prev, "producer {p}: {v} popped after {prev}");
                }
                last[p] = Some(v);
                seen[v as usize] += 1;
                n_popped += 1;
            }
        }
        let c = q.counters();
        assert_eq!(c.pushed, PRODUCERS * PER_PRODUCER);
        assert_eq!(c.popped, n_popped);
        assert_eq!(c.dropped, n_dropped);
        assert_eq!(c.len, 0);
        assert_eq!(c.pushed, c.popped + c.dropped);
        assert!(
            seen.iter().all(|&s| s == 1),
            "an item was lost or duplicated"
        );
    }

    #[test]
    fn slot_channel_recycles_without_losing_slots() {
        let ch = SlotChannel::new(2, || Box::new([0u32; 64])).unwrap();
        let mut published = 0u32;
        for round in 0..10u32 {
            let mut s = ch.acquire().expect("a free slot");
            s[0] = round;
            ch.publish(s);
            published += 1;
        }
        let c = ch.counters();
        assert_eq!(c.pushed, u64::from(published));
        assert_eq!(c.dropped, 8);
        let a = ch.try_recv().unwrap();
        let b = ch.try_recv().unwrap();
        assert_eq!((a[0], b[0]), (8, 9));
        assert!(ch.try_recv().is_none());
        ch.release(a);
        ch.release(b);
        // All four slots are free again: four acquires succeed without touching the queue.
        let held: Vec<_> = (0..4).map(|_| ch.acquire().unwrap()).collect();
        assert!(ch.acquire().is_none());
        assert_eq!(ch.starved(), 1);
        drop(held);
    }

    #[test]
    fn slot_channel_acquire_takes_back_the_oldest_when_all_are_queued() {
        let ch = SlotChannel::new(1, || Box::new(0u8)).unwrap();
        let a = ch.acquire().unwrap();
        let b = ch.acquire().unwrap();
        ch.publish(a);
        // Slots: one queued, one held by us (b), one free.
        let c = ch.acquire().unwrap();
        // Now none is free: the queued one is taken back and counted.
        let d = ch.acquire().unwrap();
        assert_eq!(ch.counters().dropped, 1);
        assert!(ch.try_recv().is_none());
        drop((b, c, d));
    }
}
