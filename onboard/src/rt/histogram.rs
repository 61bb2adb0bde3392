//! Fixed-size latency histogram: equal bins (1 µs by default) up to a limit, one overflow bin,
//! exact max and mean.
//!
//! Allocated once before the loop starts; `record` is a bounds check and an increment, so it is
//! safe to call inside the 1 kHz loop. Percentiles come from the bins (at the bin resolution;
//! anything past the limit reports as the limit, the exact `max` is kept separately).

use core::time::Duration;

/// Counts of durations in 1 µs bins.
#[derive(Debug, Clone)]
pub struct Histogram {
    bins: Box<[u64]>,
    bin_ns: u64,
    overflow: u64,
    count: u64,
    max_ns: u64,
    sum_ns: u128,
}

impl Histogram {
    /// Histogram with 1 µs bins covering `0..limit_us` \[µs\]; larger values go to the overflow bin.
    pub fn new(limit_us: usize) -> Self {
        Self::with_resolution(limit_us, 1000)
    }

    /// Histogram of `bins` bins of `bin_ns` \[ns\] each (limit = bins × bin_ns).
    pub fn with_resolution(bins: usize, bin_ns: u64) -> Self {
        Self {
            bins: vec![0; bins.max(1)].into_boxed_slice(),
            bin_ns: bin_ns.max(1),
            overflow: 0,
            count: 0,
            max_ns: 0,
            sum_ns: 0,
        }
    }

    /// Adds one observation. No allocation.
    pub fn record(&mut self, d: Duration) {
        let ns = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        let bin = (ns / self.bin_ns) as usize;
        match self.bins.get_mut(bin) {
            Some(bin) => *bin += 1,
            None => self.overflow += 1,
        }
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
        self.sum_ns += u128::from(ns);
    }

    /// Number of observations.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Largest observation (exact, not binned).
    pub fn max(&self) -> Duration {
        Duration::from_nanos(self.max_ns)
    }

    /// Mean of the observations (exact), zero when empty.
    pub fn mean(&self) -> Duration {
        if self.count == 0 {
            return Duration::ZERO;
        }
        Duration::from_nanos((self.sum_ns / u128::from(self.count)) as u64)
    }

    /// The `q`-quantile (0..=1) as the upper edge of the bin that holds it.
    /// Zero when empty; the histogram limit when the quantile lies in the overflow bin.
    pub fn quantile(&self, q: f64) -> Duration {
        if self.count == 0 {
            return Duration::ZERO;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (bin, n) in self.bins.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return Duration::from_nanos((bin as u64 + 1) * self.bin_ns);
            }
        }
        Duration::from_nanos(self.bins.len() as u64 * self.bin_ns)
    }

    /// Observations beyond the binned range.
    pub fn overflow(&self) -> u64 {
        self.overflow
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_known_distribution() {
        let mut h = Histogram::new(1000);
        // 0..100 µs, one each: p50 is in bin 49 (upper edge 50 µs), p99 in bin 98.
        for us in 0..100u64 {
            h.record(Duration::from_micros(us) + Duration::from_nanos(500));
        }
        assert_eq!(h.count(), 100);
        assert_eq!(h.quantile(0.5), Duration::from_micros(50));
        assert_eq!(h.quantile(0.99), Duration::from_micros(99));
        assert_eq!(h.max(), Duration::from_nanos(99_500));
        assert_eq!(h.mean(), Duration::from_nanos(50_000));
    }

    #[test]
    fn fine_resolution_bins() {
        let mut h = Histogram::with_resolution(100, 100);
        for ns in [150u64, 250, 250, 9_999, 20_000] {
            h.record(Duration::from_nanos(ns));
        }
        assert_eq!(h.quantile(0.5), Duration::from_nanos(300));
        assert_eq!(h.quantile(0.2), Duration::from_nanos(200));
        assert_eq!(h.overflow(), 1);
    }

    #[test]
    fn overflow_is_counted_and_max_exact() {
        let mut h = Histogram::new(10);
        h.record(Duration::from_micros(3));
        h.record(Duration::from_millis(5));
        assert_eq!(h.overflow(), 1);
        assert_eq!(h.max(), Duration::from_millis(5));
        assert_eq!(h.quantile(1.0), Duration::from_micros(10));
        assert_eq!(Histogram::new(10).quantile(0.5), Duration::ZERO);
    }
}
