//! Cycle start latency and per-cycle overhead of the real [`Scheduler`] on [`MonotonicClock`],
//! with four empty tasks (one per [`TaskId`]), to compare against `cyclictest` at the same
//! period and priority (see `benches/run-core-benches.sh`).
//!
//! Run: `cargo bench -p filmcd --bench cycle_latency -- --period-us 1000 --cycles 20000
//! --priority 80` (`--priority 0` keeps the normal scheduler; `--cpu N` pins the cycle thread;
//! `--stats-every N` is the scheduler's `stats_publish_every`, default 100 as in the config;
//! `--raw FILE` writes every cycle's start latency in ns, one per line, for pooling runs).
//!
//! The clock is wrapped so that every wake-up is logged raw, in a log allocated before the run:
//! `wake − deadline` right after the absolute `clock_nanosleep` returns (the quantity cyclictest
//! reports), and the time from one wake-up to the next sleep (everything the scheduler does in a
//! cycle: latency bookkeeping, four task calls with their two clock reads each, overrun check,
//! one histogram's p99 refresh in each of the 10 cycles up to a publication every `stats_every`).
//! Percentiles are exact (nearest rank over all cycles), not the 2-digit HDR summary; the
//! scheduler's own HDR figures are printed alongside.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use filmcd::clock::{Clock, MonotonicClock, Nanos};
use filmcd::config::{Placement, RtConfig, SchedulerConfig, TaskConfig};
use filmcd::ids::TaskId;
use filmcd::rt;
use filmcd::scheduler::{CycleContext, NoInputs, Scheduler, Task};
use filmcd::stats::p99_refresh_due;
use filmcd_bench::{quantile, sorted_us};

/// `cargo bench -p filmcd --bench cycle_latency -- [flags]`
#[derive(clap::Parser)]
struct Args {
    /// Cycle period, µs.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..))]
    period_us: u64,
    /// Cycles to run.
    #[arg(long, default_value_t = 20_000, value_parser = clap::value_parser!(u64).range(2..))]
    cycles: u64,
    /// SCHED_FIFO priority; 0 keeps the normal scheduler.
    #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(i32).range(0..=99))]
    priority: i32,
    /// Pin the cycle thread to this CPU.
    #[arg(long)]
    cpu: Option<usize>,
    /// The scheduler's `stats_publish_every`.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..))]
    stats_every: u64,
    /// Write every cycle's start latency in ns, one per line.
    #[arg(long)]
    raw: Option<std::path::PathBuf>,
    /// One JSON object of the figures on stdout (the text goes to stderr).
    #[arg(long)]
    json: bool,
    /// Passed by `cargo bench` to benches without the libtest harness.
    #[arg(long, hide = true)]
    bench: bool,
}

/// A line of the text report: stdout, or stderr under `--json`.
macro_rules! say {
    ($json:expr, $($t:tt)*) => {
        if $json { eprintln!($($t)*) } else { println!($($t)*) }
    };
}

/// Raw per-cycle timings, preallocated; written only by the cycle thread through the clock.
struct CycleLog {
    late_ns: Vec<AtomicU64>,
    busy_ns: Vec<AtomicU64>,
    wakes: AtomicUsize,
    last_wake: AtomicU64,
}

impl CycleLog {
    fn new(cycles: usize) -> Self {
        let zeros = || (0..cycles).map(|_| AtomicU64::new(0)).collect();
        Self {
            late_ns: zeros(),
            busy_ns: zeros(),
            wakes: AtomicUsize::new(0),
            last_wake: AtomicU64::new(0),
        }
    }
    fn take(v: &[AtomicU64], n: usize) -> Vec<u64> {
        v[..n].iter().map(|x| x.load(Ordering::Relaxed)).collect()
    }
}

/// [`MonotonicClock`] that logs each wake-up; `now` is untouched so the scheduler's own
/// execution-time figures carry no logging cost.
struct LoggingClock {
    inner: MonotonicClock,
    log: Arc<CycleLog>,
}

impl Clock for LoggingClock {
    fn now(&self) -> Nanos {
        self.inner.now()
    }

    fn utc(&self) -> filmcd::clock::UtcNanos {
        self.inner.utc()
    }

    fn sleep_until(&self, deadline: Nanos) {
        let entry = self.inner.now();
        let i = self.log.wakes.load(Ordering::Relaxed);
        if i > 0 && i <= self.log.busy_ns.len() {
            let busy = entry.saturating_sub(self.log.last_wake.load(Ordering::Relaxed));
            self.log.busy_ns[i - 1].store(busy, Ordering::Relaxed);
        }
        self.inner.sleep_until(deadline);
        let woke = self.inner.now();
        if i < self.log.late_ns.len() {
            self.log.late_ns[i].store(woke.saturating_sub(deadline), Ordering::Relaxed);
        }
        self.log.last_wake.store(woke, Ordering::Relaxed);
        self.log.wakes.store(i + 1, Ordering::Relaxed);
    }
}

struct EmptyTask(TaskId);

impl Task for EmptyTask {
    fn id(&self) -> TaskId {
        self.0
    }
    fn run(&mut self, cx: &CycleContext) {
        std::hint::black_box(cx.cycle);
    }
}

struct Summary {
    p50: f64,
    p99: f64,
    p999: f64,
    max: f64,
    mean: f64,
    n: usize,
}

/// Exact percentiles (nearest rank, the rule the script applies to cyclictest's samples).
fn summarise(ns: Vec<u64>) -> Summary {
    let us = sorted_us(&ns);
    Summary {
        p50: quantile(&us, 0.5),
        p99: quantile(&us, 0.99),
        p999: quantile(&us, 0.999),
        max: quantile(&us, 1.0),
        mean: us.iter().sum::<f64>() / us.len().max(1) as f64,
        n: us.len(),
    }
}

fn row(json: bool, name: &str, s: &Summary) {
    say!(
        json,
        "| {name} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} |",
        s.n,
        s.mean,
        s.p50,
        s.p99,
        s.p999,
        s.max
    );
}

impl Summary {
    fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "samples": self.n, "mean": self.mean, "p50": self.p50, "p99": self.p99,
            "p999": self.p999, "max": self.max,
        })
    }
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .init();
    let a = Args::parse();
    let granted = rt::apply(&RtConfig {
        mlockall: true,
        priority: (a.priority > 0).then_some(a.priority),
        cpu_affinity: a.cpu.into_iter().collect(),
    });
    if a.priority > 0 && granted.fifo_priority.is_none() {
        eprintln!(
            "warning: SCHED_FIFO {} not granted; measuring at normal priority",
            a.priority
        );
    }

    let period = Duration::from_micros(a.period_us);
    let cfg = SchedulerConfig {
        period,
        overrun_limit: 5,
        stats_publish_every: a.stats_every,
    };
    let log = Arc::new(CycleLog::new(a.cycles as usize));
    let clock = LoggingClock {
        inner: MonotonicClock,
        log: log.clone(),
    };
    let mut sched = Scheduler::new(clock, cfg, Box::new(NoInputs));
    for id in TaskId::ALL {
        let tc = TaskConfig {
            divisor: 1,
            budget: period,
            placement: Placement::Local,
        };
        sched.add(Box::new(EmptyTask(id)), tc);
    }
    sched.run(Some(a.cycles));
    sched.refresh_stats();

    let n = log.wakes.load(Ordering::Relaxed).min(a.cycles as usize);
    let late = CycleLog::take(&log.late_ns, n);
    if let Some(path) = &a.raw {
        let text: String = late.iter().map(|ns| format!("{ns}\n")).collect();
        std::fs::write(path, text).with_context(|| format!("--raw {}", path.display()))?;
    }
    let busy = CycleLog::take(&log.busy_ns, n.saturating_sub(1));
    // Cycle i (0-based) is the (i+1)-th executed one; the scheduler refreshes one histogram's
    // p99 in each of the cycles `p99_refresh_due` names (the 10 before and including each
    // publication), so split those out: they carry the stats work.
    let is_refresh = |i: usize| p99_refresh_due(i as u64 + 1, a.stats_every).is_some();
    let pick = |want: bool| -> Vec<u64> {
        let cycles = busy.iter().enumerate();
        cycles
            .filter(|(i, _)| is_refresh(*i) == want)
            .map(|(_, b)| *b)
            .collect()
    };
    let (refresh, plain) = (summarise(pick(true)), summarise(pick(false)));

    let st = sched.stats();
    say!(
        a.json,
        "cycle_latency: period {} µs, {} cycles, SCHED_FIFO {:?}, mlockall {}, affinity {:?}, \
         overruns {} (longest run of consecutive overruns {}, safe state latched {})",
        a.period_us,
        n,
        granted.fifo_priority,
        granted.mlockall,
        a.cpu,
        st.overruns,
        st.max_consecutive_overruns,
        st.safe_state == 1
    );
    say!(a.json, "");
    say!(a.json, "| µs | samples | mean | p50 | p99 | p99.9 | max |");
    say!(a.json, "|---|---|---|---|---|---|---|");
    let start = summarise(late);
    row(a.json, "cycle start latency (wake − deadline)", &start);
    let all_busy = summarise(busy.clone());
    row(a.json, "scheduler time per cycle, all", &all_busy);
    row(a.json, "… without stats refresh", &plain);
    if refresh.n > 0 {
        let label = format!(
            "… stats cycles (one p99 refresh each, publication every {})",
            a.stats_every
        );
        row(a.json, &label, &refresh);
    }
    let hdr = sched.cycle_latency();
    say!(a.json, "");
    say!(
        a.json,
        "scheduler HDR (2 digits): start latency p50 {:.2} p99 {:.2} p99.9 {:.2} µs; \
         cycle execution mean {:.2} p99 {:.2} max {:.2} µs; empty task mean {:.3} µs",
        hdr.quantile_us(0.5),
        hdr.quantile_us(0.99),
        hdr.quantile_us(0.999),
        st.cycle_execution.mean_us,
        st.cycle_execution.p99_us,
        st.cycle_execution.max_us,
        st.tasks.iter().map(|t| t.execution.mean_us).sum::<f64>() / 4.0,
    );
    // One machine-readable line for the script (benches/run-core-benches.sh).
    say!(
        a.json,
        "RESULT period_us={} cycles={} fifo={} p50_us={:.2} p99_us={:.2} p999_us={:.2} \
         max_us={:.2} overruns={} busy_p50_us={:.2} busy_p99_us={:.2} busy_max_us={:.2} \
         plain_p50_us={:.2} plain_p99_us={:.2} refresh_p50_us={:.2} refresh_max_us={:.2}",
        a.period_us,
        n,
        granted.fifo_priority.unwrap_or(0),
        start.p50,
        start.p99,
        start.p999,
        start.max,
        st.overruns,
        all_busy.p50,
        all_busy.p99,
        all_busy.max,
        plain.p50,
        plain.p99,
        if refresh.n > 0 { refresh.p50 } else { f64::NAN },
        if refresh.n > 0 { refresh.max } else { f64::NAN },
    );
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "bench": "cycle_latency",
                "unit": "us",
                "period_us": a.period_us,
                "cycles": n,
                "fifo_priority": granted.fifo_priority,
                "overruns": st.overruns,
                "statistic": "nearest-rank percentiles over every cycle of one run",
                "start_latency": start.json(),
                "scheduler_time": all_busy.json(),
                "scheduler_time_without_stats_refresh": plain.json(),
                "scheduler_time_stats_cycles": (refresh.n > 0).then(|| refresh.json()),
            })
        );
    }
    Ok(())
}
