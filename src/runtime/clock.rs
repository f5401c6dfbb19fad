//! The task's clock, injectable: [`MonotonicClock`] on the vehicle, [`SimClock`] stepped by a
//! replay so that a run is deterministic and as fast as the machine allows.
//!
//! Every timestamp of the task (cycle times, heartbeat timer, data age) comes from one
//! [`Clock`]; algorithms never read a clock themselves.

use std::sync::atomic::{AtomicI64, Ordering};

use crate::time::Instant;

/// A source of time for the task.
pub trait Clock: Send + Sync {
    /// The current time.
    fn now(&self) -> Instant;

    /// Waits until `t` (returns at once when `t` has passed). A simulated clock waits for
    /// the replay to step it; a real one sleeps.
    fn sleep_until(&self, t: Instant);
}

/// The process-wide monotonic clock ([`crate::io::health::monotonic_now`]), in which the
/// drivers stamp their records.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now(&self) -> Instant {
        crate::io::health::monotonic_now()
    }

    fn sleep_until(&self, t: Instant) {
        let d = t.since(self.now()).micros;
        if d > 0 {
            std::thread::sleep(std::time::Duration::from_micros(d as u64));
        }
    }
}

/// A clock that moves only when told to ([`SimClock::set`], [`SimClock::advance`]).
#[derive(Debug, Default)]
pub struct SimClock {
    micros: AtomicI64,
}

impl SimClock {
    /// A clock standing at `t`.
    pub fn new(t: Instant) -> Self {
        Self {
            micros: AtomicI64::new(t.micros),
        }
    }

    /// Moves the clock to `t` (never backwards).
    pub fn set(&self, t: Instant) {
        self.micros.fetch_max(t.micros, Ordering::SeqCst);
    }

    /// Moves the clock forward by `micros`.
    pub fn advance(&self, micros: i64) {
        self.micros.fetch_add(micros.max(0), Ordering::SeqCst);
    }
}

impl Clock for SimClock {
    fn now(&self) -> Instant {
        Instant::from_micros(self.micros.load(Ordering::SeqCst))
    }

    fn sleep_until(&self, t: Instant) {
        while self.now() < t {
            std::thread::yield_now();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_clock_moves_only_forward_and_when_told() {
        let c = SimClock::new(Instant::from_millis(5));
        assert_eq!(c.now(), Instant::from_millis(5));
        c.advance(1000);
        assert_eq!(c.now(), Instant::from_millis(6));
        c.set(Instant::from_millis(2));
        assert_eq!(c.now(), Instant::from_millis(6), "never backwards");
        c.sleep_until(Instant::from_millis(1));
        let m = MonotonicClock;
        let a = m.now();
        m.sleep_until(a.add(crate::time::Duration::from_millis(2)));
        assert!(m.now().since(a).micros >= 2000);
    }
}
