//! A fixed-bucket histogram of durations: 10 µs buckets up to 200 ms, one overflow bucket.
//! Recording is O(1) and never allocates after [`Histogram::new`]; percentiles are read off
//! the buckets (the upper edge of the bucket holding the rank, so within 10 µs), the maximum
//! is exact.

/// Bucket width (µs).
pub const BUCKET_US: u64 = 10;
/// Buckets below the overflow bucket (200 ms / 10 µs).
pub const BUCKETS: usize = 20_000;

/// The histogram.
#[derive(Debug, Clone)]
pub struct Histogram {
    counts: Box<[u32]>,
    n: u64,
    max_us: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl Histogram {
    /// An empty histogram (allocates its buckets now).
    pub fn new() -> Self {
        Self {
            counts: vec![0; BUCKETS + 1].into_boxed_slice(),
            n: 0,
            max_us: 0,
        }
    }

    /// Records one duration in µs (negative counts as 0).
    pub fn record(&mut self, us: i64) {
        let us = us.max(0) as u64;
        let b = ((us / BUCKET_US) as usize).min(BUCKETS);
        self.counts[b] = self.counts[b].saturating_add(1);
        self.n += 1;
        self.max_us = self.max_us.max(us);
    }

    /// Samples recorded.
    pub fn count(&self) -> u64 {
        self.n
    }

    /// Largest sample (µs), 0 when empty.
    pub fn max_us(&self) -> u64 {
        self.max_us
    }

    /// The `q` quantile (0..=1) in µs: the upper edge of its bucket, capped at the maximum;
    /// 0 when empty.
    pub fn quantile_us(&self, q: f64) -> u64 {
        if self.n == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.n as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (b, &c) in self.counts.iter().enumerate() {
            seen += u64::from(c);
            if seen >= rank {
                if b == BUCKETS {
                    return self.max_us;
                }
                return ((b as u64 + 1) * BUCKET_US).min(self.max_us);
            }
        }
        self.max_us
    }
}

/// p50 / p99 / max of one histogram, as reported.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Quantiles {
    /// Samples.
    pub n: u64,
    /// Median (µs).
    pub p50_us: u64,
    /// 99th percentile (µs).
    pub p99_us: u64,
    /// Largest (µs).
    pub max_us: u64,
}

impl Histogram {
    /// The reported figures.
    pub fn quantiles(&self) -> Quantiles {
        Quantiles {
            n: self.n,
            p50_us: self.quantile_us(0.5),
            p99_us: self.quantile_us(0.99),
            max_us: self.max_us,
        }
    }
}

impl core::fmt::Display for Quantiles {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "p50 {} us, p99 {} us, max {} us (n {})",
            self.p50_us, self.p99_us, self.max_us, self.n
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_within_a_bucket() {
        let mut h = Histogram::new();
        assert_eq!(h.quantile_us(0.5), 0);
        for us in 1..=1000 {
            h.record(us);
        }
        let p50 = h.quantile_us(0.5);
        assert!((500..=510).contains(&p50), "{p50}");
        let p99 = h.quantile_us(0.99);
        assert!((990..=1000).contains(&p99), "{p99}");
        assert_eq!(h.max_us(), 1000);
        h.record(10_000_000);
        assert_eq!(h.max_us(), 10_000_000);
        assert_eq!(h.quantile_us(1.0), 10_000_000);
    }
}
