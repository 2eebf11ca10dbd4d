//! A fixed-size latency histogram (no allocation after construction):
//! 1 µs buckets up to 2 ms, then one overflow bucket; the exact maximum is kept.

/// Buckets of 1 µs.
const BUCKETS: usize = 2000;

/// Latency histogram in nanoseconds.
#[derive(Debug, Clone)]
pub struct Histogram {
    counts: Box<[u64; BUCKETS + 1]>,
    total: u64,
    max_ns: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self { counts: Box::new([0; BUCKETS + 1]), total: 0, max_ns: 0 }
    }
}

impl Histogram {
    /// Record one latency, ns.
    pub fn record(&mut self, ns: u64) {
        let bucket = ((ns / 1000) as usize).min(BUCKETS);
        self.counts[bucket] += 1;
        self.total += 1;
        self.max_ns = self.max_ns.max(ns);
    }

    /// Number of samples.
    pub fn count(&self) -> u64 {
        self.total
    }

    /// The `q` quantile (0..=1), ns (upper edge of its 1 µs bucket; the maximum beyond 2 ms).
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.total == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.total as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return if i == BUCKETS { self.max_ns } else { ((i as u64 + 1) * 1000).min(self.max_ns) };
            }
        }
        self.max_ns
    }

    /// `[p50, p99, p99.9, max]`, ns.
    pub fn summary(&self) -> [u64; 4] {
        [self.quantile_ns(0.5), self.quantile_ns(0.99), self.quantile_ns(0.999), self.max_ns]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_a_known_distribution() {
        let mut h = Histogram::default();
        for i in 1..=1000u64 {
            h.record(i * 1000 - 500); // 0.5 µs .. 999.5 µs
        }
        assert_eq!(h.count(), 1000);
        assert_eq!(h.quantile_ns(0.5), 500_000);
        assert_eq!(h.quantile_ns(0.99), 990_000);
        assert_eq!(h.summary()[3], 999_500);
        h.record(5_000_000);
        assert_eq!(h.quantile_ns(1.0), 5_000_000);
    }
}
