//! Time as integer ticks: [`Instant`] and [`Duration`] in microseconds.
//!
//! Algorithms never read a clock; callers pass timestamps in.

/// A point in time, microseconds since an arbitrary epoch chosen by the caller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Instant {
    /// Microseconds since the epoch.
    pub micros: i64,
}

/// A signed span of time in microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Duration {
    /// Length in microseconds.
    pub micros: i64,
}

impl Instant {
    /// The instant `micros` microseconds after the epoch.
    pub const fn from_micros(micros: i64) -> Self {
        Self { micros }
    }

    /// The instant `millis` milliseconds after the epoch.
    pub const fn from_millis(millis: i64) -> Self {
        Self {
            micros: millis * 1000,
        }
    }

    /// Time elapsed from `earlier` to `self` (negative if `earlier` is later).
    pub const fn since(self, earlier: Instant) -> Duration {
        Duration {
            micros: self.micros - earlier.micros,
        }
    }

    /// `self` moved by `d`, saturating at the ends of the range.
    pub const fn add(self, d: Duration) -> Instant {
        Instant {
            micros: self.micros.saturating_add(d.micros),
        }
    }
}

impl Duration {
    /// A duration of `micros` microseconds.
    pub const fn from_micros(micros: i64) -> Self {
        Self { micros }
    }

    /// A duration of `millis` milliseconds.
    pub const fn from_millis(millis: i64) -> Self {
        Self {
            micros: millis * 1000,
        }
    }

    /// The duration in seconds, for arithmetic in physical units.
    pub fn as_secs_f32(self) -> f32 {
        self.micros as f32 * 1e-6
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn since_and_add_are_inverse() {
        let a = Instant::from_millis(1500);
        let b = a.add(Duration::from_micros(250));
        assert_eq!(b.since(a), Duration::from_micros(250));
        assert_eq!(b.micros, 1_500_250);
        assert!((Duration::from_millis(100).as_secs_f32() - 0.1).abs() < 1e-7);
    }
}
