//! How old a laser's data is, as the status monitor judges it.
//!
//! The monitor runs on the `can-io` thread; the perception cycle learns of a scan only when
//! its next cycle drains the scan channel, so a monitor told "seen" by the cycle sees a
//! healthy 15 Hz scanner on a 100 ms cycle up to cycle_ms + one scan period + the cycle's own
//! time late (≈ 170 ms), and a time-out shorter than that flaps. Here a laser is judged by
//! the **receive stamp of its newest scan** as the reader thread wrote it
//! ([`crate::io::health::DriverHealth`], read lock-free at every poll), not by when a cycle
//! got around to it. The cycle still judges content: it reports each scan it places with
//! whether it held a valid point. While the newest scan the cycle placed held one, the
//! reader's newest stamp counts (a scan not yet placed is presumed like the last one); once
//! it held none (an all-NaN, empty or out-of-range scan: a blind laser), the stamp of the
//! last scan with a valid point counts, so a blind laser times out `sensor_timeout_ms` after
//! its last valid scan, exactly as a silent one does after its last scan.
//!
//! No allocation, no clock, no lock: plain values the `can-io` thread owns.

use crate::time::Instant;

/// One laser's freshness, as the `can-io` thread keeps it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LaserWatch {
    /// Receive stamp of the newest scan the cycle placed with a valid point.
    last_valid: Option<Instant>,
    /// The newest scan the cycle placed held no valid point.
    blind: bool,
    /// Receive stamp of the newest scan the cycle placed (valid or not).
    newest_placed: Option<Instant>,
}

impl LaserWatch {
    /// Nothing seen yet.
    pub const fn new() -> Self {
        Self {
            last_valid: None,
            blind: false,
            newest_placed: None,
        }
    }

    /// The cycle placed a scan received at `at`; `valid`: it added at least one point.
    /// Reports may come out of order (several lasers, a drained queue): only a scan newer
    /// than every one placed before decides whether the laser is blind now.
    pub fn placed(&mut self, at: Instant, valid: bool) {
        if valid {
            self.last_valid = Some(self.last_valid.map_or(at, |t| t.max(at)));
        }
        if self.newest_placed.is_none_or(|t| at >= t) {
            self.newest_placed = Some(at);
            self.blind = !valid;
        }
    }

    /// True while the newest scan placed held no valid point.
    pub fn blind(&self) -> bool {
        self.blind
    }

    /// The stamp the monitor should take as this laser's "last seen", given the reader's
    /// newest receive stamp `reader_newest`: `None` before the cycle placed a valid scan.
    pub fn seen(&self, reader_newest: Option<Instant>) -> Option<Instant> {
        let valid = self.last_valid?;
        if self.blind {
            return Some(valid);
        }
        Some(reader_newest.map_or(valid, |r| r.max(valid)))
    }
}

/// The "last seen" of a monitor slot several lasers share (the auxiliary slot): the oldest
/// of theirs, so every one of them must be fresh; `None` while any of them has none.
pub fn oldest_seen(seen: impl IntoIterator<Item = Option<Instant>>) -> Option<Instant> {
    let mut out: Option<Instant> = None;
    let mut any = false;
    for s in seen {
        let s = s?;
        any = true;
        out = Some(out.map_or(s, |o| o.min(s)));
    }
    out.filter(|_| any)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::decide::status::{MonitorParams, SensorSpec, StatusMonitor};
    use crate::time::Duration;
    use crate::wire::can::messages::{sensor, SensorHealth};

    fn ms(t: i64) -> Instant {
        Instant::from_micros(t * 1000)
    }

    #[test]
    fn reader_stamp_counts_while_the_content_is_valid() {
        let mut w = LaserWatch::new();
        assert_eq!(w.seen(Some(ms(10))), None, "no valid scan placed yet");
        w.placed(ms(10), true);
        assert_eq!(w.seen(Some(ms(77))), Some(ms(77)));
        assert_eq!(w.seen(None), Some(ms(10)));
        // A blind scan: back to the last valid one, whatever the reader got since.
        w.placed(ms(77), false);
        assert!(w.blind());
        assert_eq!(w.seen(Some(ms(143))), Some(ms(10)));
        // An older report does not decide; a newer valid one clears it.
        w.placed(ms(50), true);
        assert!(w.blind());
        assert_eq!(w.seen(Some(ms(143))), Some(ms(50)));
        w.placed(ms(143), true);
        assert!(!w.blind());
        assert_eq!(w.seen(Some(ms(210))), Some(ms(210)));
    }

    #[test]
    fn a_shared_slot_takes_the_oldest() {
        assert_eq!(oldest_seen([Some(ms(5)), Some(ms(3))]), Some(ms(3)));
        assert_eq!(oldest_seen([Some(ms(5)), None]), None);
        assert_eq!(oldest_seen(std::iter::empty()), None);
    }

    /// The live timing, simulated at 1 ms steps: a 15 Hz scanner, a 100 ms cycle that takes
    /// 8 ms and drains the scans received before it started, the monitor polled every 1 ms.
    /// Returns (time-out polls while streaming, first time-out after the last scan − its
    /// stamp, in ms).
    fn simulate(timeout_ms: i64, judge_by_reader: bool) -> (u32, Option<i64>) {
        let mut p = MonitorParams::default();
        p.sensors[sensor::LASER_FRONT] = SensorSpec::required(Duration::from_millis(timeout_ms));
        let mut m = StatusMonitor::new(p, ms(0));
        let mut w = LaserWatch::new();
        let scan = |k: i64| 3 + k * 200 / 3; // 15 Hz, phase 3 ms
        let last_scan = 60; // 4 s of scans, then silence
        let mut reader_newest = None;
        let mut pending: Vec<Instant> = Vec::new();
        let mut next_scan = 0;
        let mut to_while_streaming = 0;
        let mut first_to = None;
        let mut drained = Vec::new();
        for t in 0..6000 {
            if next_scan <= last_scan && scan(next_scan) <= t {
                reader_newest = Some(ms(scan(next_scan)));
                pending.push(ms(scan(next_scan)));
                next_scan += 1;
            }
            if t % 100 == 0 {
                drained = std::mem::take(&mut pending);
            }
            if t % 100 == 8 {
                // The cycle ends: what it placed reaches the monitor.
                for &at in &drained {
                    w.placed(at, true);
                    if !judge_by_reader {
                        m.sensor_seen(sensor::LASER_FRONT, at);
                    }
                }
                m.cycle_finished(ms(t), Duration::from_millis(8));
            }
            if judge_by_reader {
                if let Some(s) = w.seen(reader_newest) {
                    m.sensor_seen(sensor::LASER_FRONT, s);
                }
            }
            let timed_out = m.health_of(sensor::LASER_FRONT, ms(t)) == SensorHealth::Timeout;
            if timed_out && t > 200 && t < scan(last_scan) {
                to_while_streaming += 1;
            }
            if timed_out && t > scan(last_scan) && first_to.is_none() {
                first_to = Some(t - scan(last_scan));
            }
        }
        (to_while_streaming, first_to)
    }

    #[test]
    fn a_15_hz_laser_on_a_100_ms_cycle_never_times_out() {
        let timeout = i64::from(super::super::config::default_sensor_timeout_ms(100, 67));
        assert_eq!(timeout, 234);
        let (flaps, to) = simulate(timeout, true);
        assert_eq!(flaps, 0);
        // Stopped: the time-out comes 1 ms after the time-out has passed.
        assert_eq!(to, Some(timeout + 1));
        // The old judgement (seen when the cycle placed it, 150 ms) flapped.
        let (flaps, _) = simulate(150, false);
        assert!(flaps > 0, "{flaps}");
    }
}
