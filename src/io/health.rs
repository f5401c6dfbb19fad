//! Per-sensor driver health counters, shared lock-free between a reader thread and the
//! status heartbeat.
//!
//! A driver thread owns an `Arc<DriverHealth>` and bumps its counters with relaxed atomics;
//! anyone else takes a [`HealthSnapshot`] (a plain `Copy` struct) at any time. Counters only
//! grow; they survive reconnects and re-initialisations of the device.

use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};
use std::sync::OnceLock;

use crate::time::Instant;

/// Microseconds on the process-wide monotonic clock (epoch: first call in the process).
pub fn monotonic_now() -> Instant {
    static EPOCH: OnceLock<std::time::Instant> = OnceLock::new();
    let epoch = *EPOCH.get_or_init(std::time::Instant::now);
    Instant::from_micros(i64::try_from(epoch.elapsed().as_micros()).unwrap_or(i64::MAX))
}

/// What a driver is doing right now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum LinkState {
    /// Not started or stopped.
    Idle = 0,
    /// Opening / connecting / configuring the device.
    Initialising = 1,
    /// Receiving measurements.
    Streaming = 2,
    /// Waiting before the next connection or initialisation attempt.
    Backoff = 3,
}

impl LinkState {
    fn from_u8(v: u8) -> Self {
        match v {
            1 => LinkState::Initialising,
            2 => LinkState::Streaming,
            3 => LinkState::Backoff,
            _ => LinkState::Idle,
        }
    }
}

/// Live counters of one sensor driver.
#[derive(Debug)]
pub struct DriverHealth {
    telegrams_ok: AtomicU64,
    scans: AtomicU64,
    crc_errors: AtomicU64,
    malformed: AtomicU64,
    resyncs: AtomicU64,
    skipped_bytes: AtomicU64,
    timeouts: AtomicU64,
    reconnects: AtomicU64,
    reinits: AtomicU64,
    nak: AtomicU64,
    duplicates: AtomicU64,
    other_telegrams: AtomicU64,
    queue_drops: AtomicU64,
    last_scan_micros: AtomicI64,
    state: AtomicU64,
}

/// A copy of a driver's counters at one moment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HealthSnapshot {
    /// Telegrams received with a valid frame and checksum.
    pub telegrams_ok: u64,
    /// Scans decoded and pushed to the queue (a subset of `telegrams_ok`).
    pub scans: u64,
    /// Frames whose checksum (LMS2xx CRC-16, CoLa-B XOR) did not match.
    pub crc_errors: u64,
    /// Frames with a valid checksum whose content could not be decoded.
    pub malformed: u64,
    /// Times the framer had to skip bytes to find the next frame start.
    pub resyncs: u64,
    /// Bytes skipped while resynchronising.
    pub skipped_bytes: u64,
    /// Times the device stayed silent longer than the configured time-out.
    pub timeouts: u64,
    /// Connections re-established after a drop (TCP) or port reopenings (serial).
    pub reconnects: u64,
    /// Device re-initialisations after a silent or babbling device.
    pub reinits: u64,
    /// Negative acknowledgements (LMS2xx NAK byte, CoLa `sFA`) received.
    pub nak: u64,
    /// Scans dropped because they repeated the previous (scan, telegram) counter pair.
    pub duplicates: u64,
    /// Valid telegrams that were neither scans nor expected replies (ignored).
    pub other_telegrams: u64,
    /// Scans the driver's queue dropped because the consumer was behind.
    pub queue_drops: u64,
    /// Time of the last scan pushed ([`monotonic_now`]), `None` before the first.
    pub last_scan: Option<Instant>,
    /// What the driver is doing.
    pub state: Option<LinkState>,
}

macro_rules! bump {
    ($($(#[$doc:meta])* $name:ident => $field:ident;)*) => {
        $( $(#[$doc])* pub fn $name(&self, n: u64) { self.$field.fetch_add(n, Ordering::Relaxed); } )*
    };
}

impl Default for DriverHealth {
    fn default() -> Self {
        Self::new()
    }
}

impl DriverHealth {
    /// All counters zero, state idle.
    pub const fn new() -> Self {
        Self {
            telegrams_ok: AtomicU64::new(0),
            scans: AtomicU64::new(0),
            crc_errors: AtomicU64::new(0),
            malformed: AtomicU64::new(0),
            resyncs: AtomicU64::new(0),
            skipped_bytes: AtomicU64::new(0),
            timeouts: AtomicU64::new(0),
            reconnects: AtomicU64::new(0),
            reinits: AtomicU64::new(0),
            nak: AtomicU64::new(0),
            duplicates: AtomicU64::new(0),
            other_telegrams: AtomicU64::new(0),
            queue_drops: AtomicU64::new(0),
            last_scan_micros: AtomicI64::new(i64::MIN),
            state: AtomicU64::new(LinkState::Idle as u64),
        }
    }

    bump! {
        /// Adds `n` valid telegrams.
        add_telegrams_ok => telegrams_ok;
        /// Adds `n` checksum failures.
        add_crc_errors => crc_errors;
        /// Adds `n` undecodable telegrams.
        add_malformed => malformed;
        /// Adds `n` resynchronisations.
        add_resyncs => resyncs;
        /// Adds `n` skipped bytes.
        add_skipped_bytes => skipped_bytes;
        /// Adds `n` silence time-outs.
        add_timeouts => timeouts;
        /// Adds `n` reconnections.
        add_reconnects => reconnects;
        /// Adds `n` re-initialisations.
        add_reinits => reinits;
        /// Adds `n` negative acknowledgements.
        add_nak => nak;
        /// Adds `n` duplicate scans.
        add_duplicates => duplicates;
        /// Adds `n` ignored telegrams.
        add_other_telegrams => other_telegrams;
        /// Adds `n` queue drops.
        add_queue_drops => queue_drops;
    }

    /// Records one scan pushed at `at`.
    pub fn scan_pushed(&self, at: Instant) {
        self.scans.fetch_add(1, Ordering::Relaxed);
        self.last_scan_micros.store(at.micros, Ordering::Relaxed);
    }

    /// Sets what the driver is doing.
    pub fn set_state(&self, s: LinkState) {
        self.state.store(s as u64, Ordering::Relaxed);
    }

    /// A copy of every counter.
    pub fn snapshot(&self) -> HealthSnapshot {
        let l = |a: &AtomicU64| a.load(Ordering::Relaxed);
        let last = self.last_scan_micros.load(Ordering::Relaxed);
        HealthSnapshot {
            telegrams_ok: l(&self.telegrams_ok),
            scans: l(&self.scans),
            crc_errors: l(&self.crc_errors),
            malformed: l(&self.malformed),
            resyncs: l(&self.resyncs),
            skipped_bytes: l(&self.skipped_bytes),
            timeouts: l(&self.timeouts),
            reconnects: l(&self.reconnects),
            reinits: l(&self.reinits),
            nak: l(&self.nak),
            duplicates: l(&self.duplicates),
            other_telegrams: l(&self.other_telegrams),
            queue_drops: l(&self.queue_drops),
            last_scan: (last != i64::MIN).then_some(Instant::from_micros(last)),
            state: Some(LinkState::from_u8(l(&self.state) as u8)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counters_add_up_and_snapshot_copies_them() {
        let h = DriverHealth::new();
        assert_eq!(h.snapshot().last_scan, None);
        h.add_crc_errors(2);
        h.add_crc_errors(1);
        h.add_timeouts(1);
        h.scan_pushed(Instant::from_micros(1234));
        h.set_state(LinkState::Streaming);
        let s = h.snapshot();
        assert_eq!(s.crc_errors, 3);
        assert_eq!(s.timeouts, 1);
        assert_eq!(s.scans, 1);
        assert_eq!(s.last_scan, Some(Instant::from_micros(1234)));
        assert_eq!(s.state, Some(LinkState::Streaming));
        assert_eq!(s.reconnects, 0);
    }

    #[test]
    fn monotonic_clock_does_not_go_back() {
        let a = monotonic_now();
        let b = monotonic_now();
        assert!(b >= a);
    }
}
