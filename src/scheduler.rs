//! The cycle scheduler: one thread runs the local tasks in their fixed order at t0 + k·T.
//!
//! A cycle that ends past the next boundary is an overrun: the scheduler skips to the following
//! boundary (no catch-up burst) and counts it; `overrun_limit` consecutive overruns latch the
//! safe state (the writer holds, an alarm is raised) until an operator `resume`.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use crate::clock::{Clock, Nanos, UtcNanos};
use crate::config::{SchedulerConfig, TaskConfig};
use crate::ids::TaskId;
use crate::ipc::Pub;
use crate::shm::{Command, Stamp, Stats};
use crate::stats::{TaskStats, Timing, p99_refresh_due};

/// Most operator commands one cycle takes; more wait for the next cycle.
pub const MAX_COMMANDS_PER_CYCLE: usize = 16;

/// What every task sees of the cycle it runs in. Tasks get time only from here.
#[derive(Debug, Clone, Copy)]
pub struct CycleContext<'a> {
    pub cycle: u64,
    /// Nominal period, for converting timeouts to cycles.
    pub period_ns: Nanos,
    /// UTC at the cycle's start, read once at the boundary (recorded, so a replay sees the same).
    pub utc: UtcNanos,
    /// Latched by consecutive overruns; the writer holds its setpoints while set.
    pub safe_state: bool,
    /// Operator commands that take effect in this cycle, in arrival order.
    pub commands: &'a [Command],
}

/// One line task. `run` must not allocate, must not block without a deadline and must not read
/// a clock: everything time-like comes from the [`CycleContext`]. Tasks are built on the cycle
/// thread and stay there (iceoryx2 ports of [`crate::ipc::LineService`] are single-threaded by design).
pub trait Task {
    fn id(&self) -> TaskId;
    fn run(&mut self, cx: &CycleContext);
}

/// Where the scheduler takes operator commands from at each cycle boundary (live: the command
/// service, recorded; replay: the recording). Also told each executed cycle so a recording
/// knows which cycle numbers ran.
pub trait CycleInputs {
    /// Fills `out` with the commands for `cycle`; returns how many.
    fn commands(&mut self, cycle: u64, out: &mut [Command]) -> usize;
    /// Called once per executed cycle, before the tasks, with the safe-state flag in force.
    fn cycle_begins(&mut self, cycle: u64, safe_state: bool);
    /// For replay: the safe-state flag recorded for this cycle, overriding the live one.
    fn recorded_safe_state(&mut self, _cycle: u64) -> Option<bool> {
        None
    }
    /// The UTC the cycle runs at, given the clock's reading: live, recorded and passed on;
    /// in a replay, the recorded one.
    fn cycle_utc(&mut self, _cycle: u64, clock_utc: UtcNanos) -> UtcNanos {
        clock_utc
    }
}

/// No commands (tests, or a task process that has no operator input).
pub struct NoInputs;
impl CycleInputs for NoInputs {
    fn commands(&mut self, _cycle: u64, _out: &mut [Command]) -> usize {
        0
    }
    fn cycle_begins(&mut self, _cycle: u64, _safe_state: bool) {}
}

struct Slot {
    task: Box<dyn Task>,
    cfg: TaskConfig,
}

/// What a run ended with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunEnd {
    Stopped,
    CycleLimit,
}

pub struct Scheduler<C: Clock> {
    clock: C,
    cfg: SchedulerConfig,
    slots: Vec<Slot>,
    inputs: Box<dyn CycleInputs>,
    stats_pub: Option<Pub<Stats>>,
    stats_publish_watch: crate::ipc::PublishWatch,
    stop: Arc<AtomicBool>,
    commands: [Command; MAX_COMMANDS_PER_CYCLE],
    task_stats: [TaskStats; 4],
    cycle_latency: Timing,
    cycle_exec: Timing,
    stats: Stats,
    safe_state: bool,
    /// Paces cycles by the clock; replay turns it off and runs recorded cycle numbers.
    paced: bool,
    hook: Option<fn(u64)>,
}

impl<C: Clock> Scheduler<C> {
    pub fn new(clock: C, cfg: SchedulerConfig, inputs: Box<dyn CycleInputs>) -> Self {
        let zero = Command {
            id: 0,
            kind: 0,
            zone_first: 0,
            zone_last: 0,
            _pad: 0,
            value: 0.0,
        };
        Self {
            clock,
            stats: Stats {
                period_us: cfg.period.as_secs_f64() * 1e6,
                ..Stats::default()
            },
            cfg,
            slots: Vec::new(),
            inputs,
            stats_pub: None,
            stats_publish_watch: Default::default(),
            stop: Arc::new(AtomicBool::new(false)),
            commands: [zero; MAX_COMMANDS_PER_CYCLE],
            task_stats: Default::default(),
            cycle_latency: Timing::new(),
            cycle_exec: Timing::new(),
            safe_state: false,
            paced: true,
            hook: None,
        }
    }

    /// A function called on the cycle thread at the start of every cycle, and with `u64::MAX`
    /// when a run ends (a test seam: the allocation test arms its counter from here).
    pub fn set_cycle_hook(&mut self, hook: Option<fn(u64)>) {
        self.hook = hook;
    }

    /// Adds a task; tasks always run in [`TaskId`] order whatever order they are added in.
    pub fn add(&mut self, task: Box<dyn Task>, cfg: TaskConfig) {
        self.slots.push(Slot { task, cfg });
        self.slots.sort_by_key(|s| s.task.id().index());
    }

    pub fn publish_stats(&mut self, p: Pub<Stats>) {
        self.stats_pub = Some(p);
    }

    /// A handle that stops the run at the next cycle boundary.
    pub fn stop_handle(&self) -> Arc<AtomicBool> {
        self.stop.clone()
    }

    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    pub fn cycle_latency(&self) -> &Timing {
        &self.cycle_latency
    }

    fn period_ns(&self) -> Nanos {
        self.cfg.period.as_nanos() as Nanos
    }

    /// Runs paced cycles until stopped or until `max_cycles` have executed.
    pub fn run(&mut self, max_cycles: Option<u64>) -> RunEnd {
        let period = self.period_ns();
        let t0 = self.clock.now() + period;
        let mut k: u64 = 0;
        let mut executed = 0u64;
        loop {
            if self.stop.load(Ordering::Relaxed) {
                return self.ended(RunEnd::Stopped);
            }
            if max_cycles.is_some_and(|m| executed >= m) {
                return self.ended(RunEnd::CycleLimit);
            }
            let deadline = t0 + k * period;
            self.clock.sleep_until(deadline);
            // A clock may end the run while it waits (lockstep: the plant has ended).
            if self.stop.load(Ordering::Relaxed) {
                return self.ended(RunEnd::Stopped);
            }
            let start = self.clock.now();
            self.cycle_latency.record(start.saturating_sub(deadline));
            self.run_cycle(k, deadline);
            executed += 1;
            let end = self.clock.now();
            self.cycle_exec.record(end.saturating_sub(start));
            k = self.next_cycle(k, t0, end);
            if let Some(h) = p99_refresh_due(self.stats.cycles, self.cfg.stats_publish_every) {
                self.timing_mut(h).refresh_p99();
            }
            self.maybe_publish_stats();
        }
    }

    fn ended(&mut self, end: RunEnd) -> RunEnd {
        if let Some(h) = self.hook {
            h(u64::MAX);
        }
        end
    }

    /// Runs exactly the given cycle numbers back to back, unpaced (replay), until stopped.
    pub fn run_cycles(&mut self, cycles: impl Iterator<Item = u64>, mut after: impl FnMut(u64)) {
        self.paced = false;
        for k in cycles {
            // A task may end the run (a replay whose controller worker failed).
            if self.stop.load(Ordering::Relaxed) {
                break;
            }
            let now = self.clock.now();
            self.run_cycle(k, now);
            after(k);
        }
    }

    /// Overrun policy: past the next boundary → skip to the boundary after `end`.
    fn next_cycle(&mut self, k: u64, t0: Nanos, end: Nanos) -> u64 {
        let period = self.period_ns();
        let next = k + 1;
        if end <= t0 + next * period {
            self.stats.consecutive_overruns = 0;
            return next;
        }
        self.stats.overruns += 1;
        self.stats.consecutive_overruns += 1;
        self.stats.max_consecutive_overruns = self
            .stats
            .max_consecutive_overruns
            .max(self.stats.consecutive_overruns);
        if self.stats.consecutive_overruns >= self.cfg.overrun_limit as u64 {
            self.safe_state = true;
        }
        (end - t0) / period + 1
    }

    fn run_cycle(&mut self, k: u64, deadline: Nanos) {
        if let Some(h) = self.hook {
            h(k);
        }
        let n = self.inputs.commands(k, &mut self.commands);
        for c in &self.commands[..n] {
            match c.kind {
                // An operator resume is the one way out of the latched safe state.
                Command::RESUME => self.safe_state = false,
                Command::HOLD => {}
                _ => {}
            }
        }
        if let Some(s) = self.inputs.recorded_safe_state(k) {
            self.safe_state = s;
        }
        self.inputs.cycle_begins(k, self.safe_state);
        let utc = self.inputs.cycle_utc(k, self.clock.utc());
        let cx = CycleContext {
            cycle: k,
            period_ns: self.period_ns(),
            utc,
            safe_state: self.safe_state,
            commands: &self.commands[..n],
        };
        for slot in &mut self.slots {
            if !k.is_multiple_of(slot.cfg.divisor) {
                continue;
            }
            let i = slot.task.id().index();
            let ts = self.clock.now();
            slot.task.run(&cx);
            let te = self.clock.now();
            let st = &mut self.task_stats[i];
            st.runs += 1;
            if self.paced {
                st.start_latency.record(ts.saturating_sub(deadline));
            }
            let exec = te.saturating_sub(ts);
            st.execution.record(exec);
            if exec > slot.cfg.budget.as_nanos() as u64 {
                st.budget_overruns += 1;
            }
        }
        self.stats.cycles += 1;
        self.stats.safe_state = self.safe_state as u8;
        let publish_errors = self.stats_pub.as_ref().map_or(0, |p| p.failures());
        let mut alarms = if self.safe_state {
            crate::alarm::CYCLE_OVERRUN_SAFE_STATE.bit
        } else {
            0
        };
        if self.stats_publish_watch.failing(k, publish_errors) {
            alarms |= crate::alarm::PUBLISH_FAILED.bit;
        }
        self.stats.stamp = Stamp {
            cycle: k,
            alarms,
            publish_errors,
        };
    }

    fn maybe_publish_stats(&mut self) {
        if !self
            .stats
            .cycles
            .is_multiple_of(self.cfg.stats_publish_every)
        {
            return;
        }
        // No histogram walk here: the p99s were refreshed one per cycle before (see stats.rs).
        self.summarise();
        if let Some(p) = &self.stats_pub {
            // Losing a stats sample is harmless; the next one carries the totals and the
            // publisher's count of failures.
            let _ = p.publish(&self.stats);
        }
    }

    /// Histogram `h` of [`crate::stats::HISTOGRAMS`]: cycle start latency, cycle execution,
    /// then start latency and execution of each task in [`TaskId`] order.
    fn timing_mut(&mut self, h: usize) -> &mut Timing {
        match h {
            0 => &mut self.cycle_latency,
            1 => &mut self.cycle_exec,
            _ => {
                let t = &mut self.task_stats[(h - 2) / 2 % 4];
                if h.is_multiple_of(2) {
                    &mut t.start_latency
                } else {
                    &mut t.execution
                }
            }
        }
    }

    /// Copies the summaries into [`Scheduler::stats`] with the p99s as last refreshed.
    fn summarise(&mut self) {
        self.stats.cycle_start_latency = self.cycle_latency.summary();
        self.stats.cycle_execution = self.cycle_exec.summary();
        for (i, t) in self.task_stats.iter().enumerate() {
            self.stats.tasks[i] = t.summary();
        }
    }

    /// Recomputes every summary in [`Scheduler::stats`], all p99s included (off the cycle path:
    /// at the end of a run, or in tests).
    pub fn refresh_stats(&mut self) {
        for h in 0..crate::stats::HISTOGRAMS {
            self.timing_mut(h).refresh_p99();
        }
        self.summarise();
    }
}
