//! A fixed-size latency histogram (no allocation after construction):
//! 1 µs buckets up to 2 ms, 100 µs buckets up to 100 ms (the stalls of a
//! shared VM: its p99.9 can be 7-10 ms), then one overflow bucket; the exact
//! maximum is kept.

/// Buckets of 1 µs below [`FINE_NS`].
const FINE: usize = 2000;
/// Where the 1 µs buckets end, ns.
const FINE_NS: u64 = FINE as u64 * 1000;
/// Buckets of 100 µs from [`FINE_NS`] to 100 ms.
const COARSE: usize = 980;
/// Width of a coarse bucket, ns.
const COARSE_NS: u64 = 100_000;
/// Every bucket but the overflow.
const BUCKETS: usize = FINE + COARSE;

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
        let bucket = if ns < FINE_NS {
            (ns / 1000) as usize
        } else {
            (FINE + ((ns - FINE_NS) / COARSE_NS) as usize).min(BUCKETS)
        };
        self.counts[bucket] += 1;
        self.total += 1;
        self.max_ns = self.max_ns.max(ns);
    }

    /// Number of samples.
    pub fn count(&self) -> u64 {
        self.total
    }

    /// The `q` quantile (0..=1), ns: the upper edge of its bucket (1 µs wide
    /// below 2 ms, 100 µs below 100 ms), at most the maximum; the maximum beyond.
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.total == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.total as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                let edge = if i < FINE { (i as u64 + 1) * 1000 } else { FINE_NS + (i - FINE + 1) as u64 * COARSE_NS };
                return if i == BUCKETS { self.max_ns } else { edge.min(self.max_ns) };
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

    #[test]
    fn stalls_of_milliseconds_are_resolved_to_100_us() {
        let mut h = Histogram::default();
        for _ in 0..990 {
            h.record(50_000);
        }
        for i in 0..10u64 {
            h.record(7_000_000 + i * 300_000); // 7.0 .. 9.7 ms
        }
        h.record(250_000_000);
        assert_eq!(h.quantile_ns(0.5), 51_000);
        assert_eq!(h.quantile_ns(0.995), 8_600_000, "rank 996: the stall of 8.5 ms, the edge of its 100 us bucket");
        assert_eq!(h.summary()[3], 250_000_000);
        assert_eq!(h.quantile_ns(1.0), 250_000_000, "beyond 100 ms: the maximum");
    }
}
