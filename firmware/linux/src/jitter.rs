//! Loop jitter: how late each tick woke after its deadline, in a fixed histogram.
//!
//! One bin per microsecond up to [`JITTER_BINS`] µs, one overflow bin, and the exact maximum:
//! recording is one increment (constant time, no allocation in the loop), and the percentiles are
//! exact to the microsecond below the overflow.

// A no_std crate: this std module names its prelude and macros itself.
#[allow(unused_imports)]
use serde::Serialize;

/// Histogram bins, 1 µs each: 20 ms, twenty control periods; later is an overrun anyway.
pub const JITTER_BINS: usize = 20_000;

/// Wake-up lateness of the ticks of a run.
#[derive(Clone)]
pub struct JitterHistogram {
    bins: Box<[u32]>,
    overflow: u64,
    count: u64,
    max_us: u64,
    sum_us: u64,
}

impl Default for JitterHistogram {
    fn default() -> Self {
        JitterHistogram::new()
    }
}

impl JitterHistogram {
    /// An empty histogram (allocates its bins once, here).
    pub fn new() -> Self {
        JitterHistogram {
            bins: vec![0; JITTER_BINS].into_boxed_slice(),
            overflow: 0,
            count: 0,
            max_us: 0,
            sum_us: 0,
        }
    }

    /// Records one tick that woke `late_us` after its deadline.
    pub fn record(&mut self, late_us: u64) {
        self.count += 1;
        self.max_us = self.max_us.max(late_us);
        self.sum_us = self.sum_us.saturating_add(late_us);
        match self.bins.get_mut(late_us as usize) {
            Some(bin) => *bin = bin.saturating_add(1),
            None => self.overflow += 1,
        }
    }

    /// Ticks recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The smallest lateness, µs, at or below which a fraction `q` (0..=1) of the ticks woke;
    /// `None` with no ticks. Beyond the bins it is the maximum.
    pub fn quantile_us(&self, q: f64) -> Option<u64> {
        if self.count == 0 {
            return None;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (us, &n) in self.bins.iter().enumerate() {
            seen += u64::from(n);
            if seen >= rank {
                return Some(us as u64);
            }
        }
        Some(self.max_us)
    }

    /// The summary of the run so far.
    pub fn report(&self, overruns: u64) -> JitterReport {
        JitterReport {
            ticks: self.count,
            p50_us: self.quantile_us(0.50),
            p99_us: self.quantile_us(0.99),
            max_us: (self.count > 0).then_some(self.max_us),
            mean_us: (self.count > 0).then(|| self.sum_us as f64 / self.count as f64),
            overruns,
        }
    }
}

/// Lateness of the ticks' wake-ups after their deadlines, and the overruns.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct JitterReport {
    /// Ticks measured.
    pub ticks: u64,
    /// Median lateness, µs.
    pub p50_us: Option<u64>,
    /// 99th percentile, µs.
    pub p99_us: Option<u64>,
    /// Worst, µs.
    pub max_us: Option<u64>,
    /// Mean, µs.
    pub mean_us: Option<f64>,
    /// Ticks that woke more than a whole period late (their missed deadlines were skipped).
    pub overruns: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_match_a_sorted_list() {
        // Lateness 0..=999 µs once each, shuffled by a fixed stride: the q-quantile of a uniform
        // list of n values is the value of rank ⌈q n⌉.
        let mut h = JitterHistogram::new();
        let mut all = Vec::new();
        for i in 0..1000u64 {
            let v = (i * 617) % 1000;
            h.record(v);
            all.push(v);
        }
        all.sort_unstable();
        for q in [0.01, 0.5, 0.9, 0.99, 1.0] {
            let rank = (q * 1000.0f64).ceil() as usize;
            assert_eq!(h.quantile_us(q), Some(all[rank - 1]), "q = {q}");
        }
        let r = h.report(3);
        assert_eq!((r.ticks, r.max_us, r.overruns), (1000, Some(999), 3));
        assert!((r.mean_us.unwrap() - 499.5).abs() < 1e-9);
    }

    #[test]
    fn lateness_beyond_the_bins_counts_as_the_maximum() {
        let mut h = JitterHistogram::new();
        h.record(5);
        h.record(50_000);
        assert_eq!(h.quantile_us(0.5), Some(5));
        assert_eq!(h.quantile_us(1.0), Some(50_000));
        assert_eq!(JitterHistogram::new().quantile_us(0.5), None);
    }
}
