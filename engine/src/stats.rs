//! Lock-free tick statistics: the RT thread records, any thread reads.

use std::sync::atomic::{AtomicU64, Ordering};

/// Buckets of 1 µs up to 2 ms, then one overflow bucket.
const BUCKETS: usize = 2000;

/// A latency histogram in microseconds, updated with relaxed atomics.
#[derive(Debug)]
pub struct Histogram {
    buckets: Box<[AtomicU64]>,
    overflow: AtomicU64,
    max_ns: AtomicU64,
    count: AtomicU64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self {
            buckets: (0..BUCKETS).map(|_| AtomicU64::new(0)).collect(),
            overflow: AtomicU64::new(0),
            max_ns: AtomicU64::new(0),
            count: AtomicU64::new(0),
        }
    }
}

/// Percentiles of a [`Histogram`], nanoseconds (bucket upper bounds).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Summary {
    /// Samples recorded.
    pub count: u64,
    /// Median.
    pub p50_ns: u64,
    /// 99th percentile.
    pub p99_ns: u64,
    /// Largest sample.
    pub max_ns: u64,
}

impl Histogram {
    /// Records one duration. Allocation- and lock-free.
    #[inline]
    pub fn record(&self, ns: u64) {
        let us = (ns / 1000) as usize;
        match self.buckets.get(us) {
            Some(b) => b.fetch_add(1, Ordering::Relaxed),
            None => self.overflow.fetch_add(1, Ordering::Relaxed),
        };
        self.max_ns.fetch_max(ns, Ordering::Relaxed);
        self.count.fetch_add(1, Ordering::Relaxed);
    }

    /// Current percentiles (approximate under concurrent recording).
    pub fn summary(&self) -> Summary {
        let count = self.count.load(Ordering::Relaxed);
        let max_ns = self.max_ns.load(Ordering::Relaxed);
        let quantile = |q: f64| -> u64 {
            let rank = ((count as f64) * q).ceil().max(1.0) as u64;
            let mut seen = 0;
            for (i, b) in self.buckets.iter().enumerate() {
                seen += b.load(Ordering::Relaxed);
                if seen >= rank {
                    return ((i as u64 + 1) * 1000).min(max_ns.max(1));
                }
            }
            max_ns
        };
        if count == 0 {
            return Summary::default();
        }
        Summary {
            count,
            p50_ns: quantile(0.5),
            p99_ns: quantile(0.99),
            max_ns,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles() {
        let h = Histogram::default();
        for i in 0..100 {
            h.record(i * 1000 + 500);
        }
        h.record(5_000_000);
        let s = h.summary();
        assert_eq!(s.count, 101);
        assert_eq!(s.p50_ns, 51_000);
        assert_eq!(s.p99_ns, 100_000);
        assert_eq!(s.max_ns, 5_000_000);
    }
}
