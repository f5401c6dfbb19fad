//! When a scan-triggered cycle starts (`trigger = "scan"`): at once, or after a short wait
//! for another laser's scan that is about to arrive, so one cycle serves both.
//!
//! The perception thread runs one cycle at a time and never preempts it. With two lasers
//! streaming on their own clocks, a scan of laser B that arrives `g` after a scan of laser A
//! started A's cycle (of length `C`) waits `C − g` for that cycle to end, then its own cycle:
//! up to a whole extra cycle. Waiting instead for B before starting A's cycle costs A `g`.
//! Each laser's scans come at a steady period (a SICK scanner's scan or layer rate), so the
//! thread knows when B's next scan is due: when it is due within half a cycle of now, the
//! cycle waits for it (never longer than [`Coalescer::budget`] after the batch was ready),
//! and the one cycle serves both. Otherwise it starts at once and B, should it come during
//! the cycle, waits less than half a cycle. Either way a scan's extra wait behind another
//! laser's is at most about half a cycle instead of a whole one, and no work is thrown away.
//!
//! A laser whose scan is overdue by more than the budget (or a quarter of its period: stalled,
//! lost, or jittering more than that) is not waited for: the wait is a bet on a steady
//! stream, and its loss is bounded by the budget.
//!
//! Promises: no clock read (times come in), no allocation, no I/O; a decision depends only
//! on the scans observed, the cycle times reported and the times passed in.

use crate::time::{Duration, Instant};

use super::pipeline::MAX_LASERS;

/// Learns a laser's scan period from its receive stamps and predicts its next scan.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ArrivalPredictor {
    last: Option<Instant>,
    /// Smoothed period (µs); 0 until two scans were seen.
    period_us: i64,
    /// Gaps in a row that did not enter the period.
    outliers: u8,
}

impl ArrivalPredictor {
    /// A scan received at `t`; returns how far it came from when it was due (positive:
    /// late; `None` before the period is known). The period is an exponential average (1/8)
    /// of the gaps; a gap outside half to twice the period (a stall, a reconnect, a backlog
    /// read at once) does not enter it, unless four gaps in a row do not: then the stream
    /// has a new period, and the last gap starts it.
    pub fn observe(&mut self, t: Instant) -> Option<Duration> {
        let error = self.next_due().map(|due| t.since(due));
        if let Some(l) = self.last {
            let d = t.since(l).micros;
            if d > 0 {
                let p = self.period_us;
                if p == 0 || self.outliers >= 3 {
                    self.period_us = d;
                    self.outliers = 0;
                } else if (p / 2..=2 * p).contains(&d) {
                    self.period_us += (d - p) / 8;
                    self.outliers = 0;
                } else {
                    self.outliers += 1;
                }
            }
        }
        self.last = Some(t.max(self.last.unwrap_or(t)));
        error
    }

    /// The learnt period (`None` before two scans).
    pub fn period(&self) -> Option<Duration> {
        (self.period_us > 0).then(|| Duration::from_micros(self.period_us))
    }

    /// When the next scan is due (`None` before two scans).
    pub fn next_due(&self) -> Option<Instant> {
        Some(self.last?.add(self.period()?))
    }
}

/// The wait decision of the perception thread (see the module documentation).
#[derive(Debug, Clone)]
pub struct Coalescer {
    lasers: [ArrivalPredictor; MAX_LASERS],
    n: usize,
    cap: Duration,
    /// Smoothed cycle time (µs; exponential average, 1/16).
    cycle_us: i64,
}

impl Coalescer {
    /// For `n` lasers (at most [`MAX_LASERS`]), waiting at most `cap` (0: never).
    pub fn new(n: usize, cap: Duration) -> Self {
        Self {
            lasers: [ArrivalPredictor::default(); MAX_LASERS],
            n: n.min(MAX_LASERS),
            cap: Duration::from_micros(cap.micros.max(0)),
            cycle_us: 0,
        }
    }

    /// Laser `laser`'s scan received at `t` (an unknown laser is ignored); returns how far
    /// it came from when it was due ([`ArrivalPredictor::observe`]).
    pub fn observe(&mut self, laser: usize, t: Instant) -> Option<Duration> {
        self.lasers[..self.n].get_mut(laser)?.observe(t)
    }

    /// A cycle took `took` (placement and step): the cycle time the budget is half of.
    pub fn cycle_done(&mut self, took: Duration) {
        let t = took.micros.max(0);
        if self.cycle_us == 0 {
            self.cycle_us = t;
        } else {
            self.cycle_us += (t - self.cycle_us) / 16;
        }
    }

    /// The longest wait: half the smoothed cycle time, at most the configured cap.
    pub fn budget(&self) -> Duration {
        Duration::from_micros((self.cycle_us / 2).min(self.cap.micros))
    }

    /// The predictor of laser `laser`.
    pub fn predictor(&self, laser: usize) -> Option<&ArrivalPredictor> {
        self.lasers[..self.n].get(laser)
    }

    /// Whether a batch of scans ready since `ready` (bit `i` of `in_batch`: laser `i` has a
    /// scan in it) should wait at `now`: `Some(deadline)` while a laser not in the batch is
    /// due before `deadline = ready + budget` (and not overdue by more than the budget or a
    /// quarter of its period), `None` to start the cycle now.
    pub fn hold_until(&self, in_batch: u32, ready: Instant, now: Instant) -> Option<Instant> {
        let deadline = ready.add(self.budget());
        if now >= deadline {
            return None;
        }
        let due = self.lasers[..self.n]
            .iter()
            .enumerate()
            .filter(|&(i, _)| in_batch & (1 << i) == 0)
            .any(|(_, p)| match (p.next_due(), p.period()) {
                (Some(at), Some(period)) => {
                    let overdue = now.since(at).micros;
                    at <= deadline && overdue < (period.micros / 4).min(self.budget().micros)
                }
                _ => false,
            });
        due.then_some(deadline)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(us: i64) -> Instant {
        Instant::from_micros(us)
    }

    #[test]
    fn the_period_is_learnt_and_a_stall_does_not_enter_it() {
        let mut p = ArrivalPredictor::default();
        assert_eq!(p.next_due(), None);
        p.observe(at(0));
        assert_eq!(p.period(), None);
        for k in 1..=20 {
            p.observe(at(k * 20_000 + if k % 2 == 0 { 300 } else { -300 }));
        }
        let period = p.period().unwrap().micros;
        assert!((19_800..20_200).contains(&period), "{period}");
        // A stream that starts with two scans read at once learns its period all the same.
        let mut q = ArrivalPredictor::default();
        q.observe(at(0));
        q.observe(at(50));
        for k in 1..=8 {
            q.observe(at(50 + k * 13_333));
        }
        assert!((13_000..13_700).contains(&q.period().unwrap().micros));
        // How far a scan came from when it was due.
        let due = p.next_due().unwrap();
        let e = p.observe(due.add(Duration::from_micros(250))).unwrap();
        assert_eq!(e.micros, 250);
        // A one-second stall, then the stream resumes: the period stays.
        p.observe(at(1_400_000));
        assert!((19_800..20_200).contains(&p.period().unwrap().micros));
        assert_eq!(
            p.next_due().unwrap().since(at(1_400_000)),
            p.period().unwrap()
        );
    }

    /// Two lasers: B every 13 333 µs, A's scan ready now; the cycle takes 2 ms.
    fn two_lasers(b_last: i64) -> Coalescer {
        let mut c = Coalescer::new(2, Duration::from_micros(5_000));
        for k in 0..10 {
            c.observe(1, at(b_last - (9 - k) * 13_333));
            c.observe(0, at(b_last - (9 - k) * 20_000 - 7_000));
        }
        for _ in 0..32 {
            c.cycle_done(Duration::from_micros(2_000));
        }
        c
    }

    #[test]
    fn waits_for_a_scan_due_within_half_a_cycle_and_no_longer() {
        // B's next scan is due at 100 000; A's is ready at 99 500: wait (at most until
        // 99 500 + 1 000).
        let c = two_lasers(100_000 - 13_333);
        assert_eq!(c.budget().micros, 1_000);
        assert_eq!(
            c.hold_until(0b01, at(99_500), at(99_500)),
            Some(at(100_500))
        );
        assert_eq!(
            c.hold_until(0b01, at(99_500), at(100_200)),
            Some(at(100_500))
        );
        // The deadline passed: start, B or not.
        assert_eq!(c.hold_until(0b01, at(99_500), at(100_500)), None);
        // B came: it is in the batch, start at once.
        assert_eq!(c.hold_until(0b11, at(99_500), at(100_010)), None);
    }

    #[test]
    fn does_not_wait_for_a_scan_due_later_or_long_overdue() {
        let c = two_lasers(100_000 - 13_333);
        // Due 1.5 ms after the batch was ready: more than half a cycle.
        assert_eq!(c.hold_until(0b01, at(98_500), at(98_500)), None);
        // B is overdue by 4 ms (> a quarter of its period): a stalled stream, no wait.
        let late = two_lasers(100_000 - 13_333 - 4_000);
        assert_eq!(late.hold_until(0b01, at(99_500), at(99_500)), None);
        // Overdue by 0.3 ms: waited for, until it is overdue by the budget (1 ms).
        let late = two_lasers(100_000 - 13_333 - 300);
        assert_eq!(
            late.hold_until(0b01, at(99_900), at(99_900)),
            Some(at(100_900))
        );
        assert_eq!(late.hold_until(0b01, at(99_900), at(100_700)), None);
        // One laser only, or a cap of 0: never a wait.
        let mut one = Coalescer::new(1, Duration::from_micros(5_000));
        one.observe(0, at(0));
        one.observe(0, at(20_000));
        one.cycle_done(Duration::from_micros(2_000));
        assert_eq!(one.hold_until(0b01, at(39_900), at(39_900)), None);
        let mut off = two_lasers(100_000 - 13_333);
        off.cap = Duration::from_micros(0);
        assert_eq!(off.hold_until(0b01, at(99_500), at(99_500)), None);
    }

    #[test]
    fn the_budget_follows_the_cycle_time_up_to_the_cap() {
        let mut c = Coalescer::new(2, Duration::from_micros(800));
        assert_eq!(c.budget().micros, 0);
        c.cycle_done(Duration::from_micros(1_000));
        assert_eq!(c.budget().micros, 500);
        for _ in 0..200 {
            c.cycle_done(Duration::from_micros(4_000));
        }
        assert_eq!(c.budget().micros, 800);
    }
}
