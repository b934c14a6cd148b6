//! Resources of a process from /proc: open file descriptors and resident memory, sampled over
//! each incarnation of a process (a restarted process starts a new series).

use std::time::{Duration, Instant};

/// Open file descriptors and resident set (kB) of `pid`; `None` once it is gone.
pub fn sample(pid: u32) -> Option<(u64, u64)> {
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.count() as u64;
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let rss = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())?;
    Some((fds, rss))
}

/// One incarnation's series: the peak over its warm-up, and the peak after it.
#[derive(Debug, Clone)]
pub struct Series {
    pub name: String,
    pub pid: u32,
    started: Instant,
    warm_up: Duration,
    pub warm_fds: u64,
    pub warm_rss_kb: u64,
    pub late_fds: u64,
    pub late_rss_kb: u64,
    pub samples: u64,
    pub late_samples: u64,
    last_at: Instant,
}

impl Series {
    pub fn new(name: &str, pid: u32, warm_up: Duration) -> Self {
        Self {
            name: name.to_string(),
            pid,
            started: Instant::now(),
            warm_up,
            warm_fds: 0,
            warm_rss_kb: 0,
            late_fds: 0,
            late_rss_kb: 0,
            samples: 0,
            late_samples: 0,
            last_at: Instant::now(),
        }
    }

    pub fn take(&mut self) {
        let Some((fds, rss)) = sample(self.pid) else {
            return;
        };
        self.samples += 1;
        self.last_at = Instant::now();
        if self.started.elapsed() < self.warm_up {
            self.warm_fds = self.warm_fds.max(fds);
            self.warm_rss_kb = self.warm_rss_kb.max(rss);
        } else {
            self.late_samples += 1;
            self.late_fds = self.late_fds.max(fds);
            self.late_rss_kb = self.late_rss_kb.max(rss);
        }
    }

    /// From the start to the last sample.
    pub fn lifetime(&self) -> Duration {
        self.last_at - self.started
    }
}
