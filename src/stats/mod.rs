//! Timing statistics of the cycle and its tasks: fixed-size HDR histograms (allocated once, at
//! start), summarised into [`crate::shm::Stats`] for other processes to read.
//!
//! Cost on the cycle thread: count, sum, min and max are kept exactly as values are recorded
//! (a few integer operations), so a summary is cheap except for its p99, which needs a walk of
//! the histogram's buckets (microseconds). The walks are spread: [`p99_refresh_due`] names at
//! most one histogram per cycle, each refreshed once in the [`HISTOGRAMS`] cycles that end at a
//! publication, so a published p99 is at most `HISTOGRAMS - 1` cycles old while every other
//! figure is exact at the publication cycle.

use hdrhistogram::Histogram;

use crate::shm::{TIMING_BUCKET_BOUNDS_NS, TIMING_BUCKETS, TaskTiming, TimingSummary};

/// Histograms the scheduler keeps: start latency and execution of the cycle and of 4 tasks.
pub const HISTOGRAMS: usize = 10;

/// Latency or execution-time distribution in nanoseconds (1 ns .. 100 s, 2 significant digits).
pub struct Timing {
    hist: Histogram<u64>,
    count: u64,
    sum_ns: u64,
    min_ns: u64,
    max_ns: u64,
    /// p99 as of the last [`Timing::refresh_p99`].
    p99_ns: u64,
    /// Fixed-bound bucket counts for the metrics' histograms.
    buckets: [u64; TIMING_BUCKETS],
}

impl Default for Timing {
    fn default() -> Self {
        Self::new()
    }
}

impl Timing {
    pub fn new() -> Self {
        // Bounds are constants that hdrhistogram accepts, so construction cannot fail.
        let hist = Histogram::new_with_bounds(1, 100_000_000_000, 2)
            .unwrap_or_else(|_| unreachable!("constant histogram bounds are valid"));
        Self {
            hist,
            count: 0,
            sum_ns: 0,
            min_ns: u64::MAX,
            max_ns: 0,
            p99_ns: 0,
            buckets: [0; TIMING_BUCKETS],
        }
    }

    /// Records one value; out-of-range values saturate rather than fail (never allocates).
    pub fn record(&mut self, ns: u64) {
        let ns = ns.max(1);
        self.hist.saturating_record(ns);
        self.count += 1;
        self.sum_ns = self.sum_ns.saturating_add(ns);
        self.min_ns = self.min_ns.min(ns);
        self.max_ns = self.max_ns.max(ns);
        // At most 15 comparisons: cheaper than the HDR histogram's own record.
        let b = TIMING_BUCKET_BOUNDS_NS
            .iter()
            .position(|&bound| ns <= bound)
            .unwrap_or(TIMING_BUCKETS - 1);
        self.buckets[b] += 1;
    }

    pub fn len(&self) -> u64 {
        self.count
    }

    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Any quantile, walking the histogram now (not for the cycle path).
    pub fn quantile_us(&self, q: f64) -> f64 {
        self.hist.value_at_quantile(q) as f64 / 1e3
    }

    /// Recomputes the p99 the next [`Timing::summary`] reports: the one costly step.
    pub fn refresh_p99(&mut self) {
        self.p99_ns = if self.is_empty() {
            0
        } else {
            self.hist.value_at_quantile(0.99)
        };
    }

    /// Exact count, min, mean and max; p99 as of the last [`Timing::refresh_p99`], kept within
    /// [min, max] (the histogram rounds to its bucket's upper edge). No histogram walk.
    pub fn summary(&self) -> TimingSummary {
        if self.is_empty() {
            return TimingSummary::default();
        }
        let p99 = self.p99_ns.clamp(self.min_ns, self.max_ns);
        TimingSummary {
            samples: self.count,
            min_us: self.min_ns as f64 / 1e3,
            mean_us: self.sum_ns as f64 / self.count as f64 / 1e3,
            p99_us: p99 as f64 / 1e3,
            max_us: self.max_ns as f64 / 1e3,
            bucket_counts: self.buckets,
        }
    }

    pub fn reset(&mut self) {
        self.hist.reset();
        self.count = 0;
        self.sum_ns = 0;
        self.min_ns = u64::MAX;
        self.max_ns = 0;
        self.p99_ns = 0;
        self.buckets = [0; TIMING_BUCKETS];
    }
}

/// Statistics of one task.
#[derive(Default)]
pub struct TaskStats {
    pub start_latency: Timing,
    pub execution: Timing,
    pub budget_overruns: u64,
    pub runs: u64,
}

impl TaskStats {
    pub fn summary(&self) -> TaskTiming {
        TaskTiming {
            start_latency: self.start_latency.summary(),
            execution: self.execution.summary(),
            budget_overruns: self.budget_overruns,
            runs: self.runs,
        }
    }
}

/// Which histogram (0..[`HISTOGRAMS`]) should refresh its p99 after the cycle that brought the
/// executed-cycle count to `cycles`, when stats are published every `every` cycles (on counts
/// that are multiples of `every`). Each histogram is due once in the `HISTOGRAMS` cycles ending
/// at a publication, the last one on the publication cycle itself; when publications are closer
/// than that, the histograms take turns every cycle.
pub fn p99_refresh_due(cycles: u64, every: u64) -> Option<usize> {
    let n = HISTOGRAMS as u64;
    if every < n {
        return Some((cycles % n) as usize);
    }
    let to_publication = (every - cycles % every) % every;
    (to_publication < n).then(|| (n - 1 - to_publication) as usize)
}

#[cfg(test)]
mod tests;
