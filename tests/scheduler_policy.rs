//! The cycle scheduler's policies on virtual time: fixed task order, rate divisors, budgets,
//! drift-free absolute deadlines, the overrun skip (no catch-up burst) and the latched safe state.

use std::cell::RefCell;
use std::rc::Rc;
use std::sync::Arc;
use std::time::Duration;

use filmcd::clock::{Clock, VirtualClock};
use filmcd::config::{Placement, SchedulerConfig, TaskConfig};
use filmcd::ids::TaskId;
use filmcd::scheduler::{CycleContext, CycleInputs, Scheduler, Task};
use filmcd::shm::Command;

const MS: u64 = 1_000_000;

type Log = Rc<RefCell<Vec<(u64, TaskId, bool)>>>;

/// A task that logs its runs and takes `work(cycle)` of virtual time.
struct Probe {
    id: TaskId,
    clock: Arc<VirtualClock>,
    log: Log,
    work: fn(u64) -> u64,
}

impl Task for Probe {
    fn id(&self) -> TaskId {
        self.id
    }
    fn run(&mut self, cx: &CycleContext) {
        self.log
            .borrow_mut()
            .push((cx.cycle, self.id, cx.safe_state));
        self.clock.advance((self.work)(cx.cycle));
    }
}

/// Sends `resume` at one cycle.
struct ResumeAt(u64);
impl CycleInputs for ResumeAt {
    fn commands(&mut self, cycle: u64, out: &mut [Command]) -> usize {
        if cycle == self.0 {
            out[0] = Command {
                id: 1,
                kind: Command::RESUME,
                zone_first: 0,
                zone_last: 0,
                _pad: 0,
                value: 0.0,
            };
            1
        } else {
            0
        }
    }
    fn cycle_begins(&mut self, _: u64, _: bool) {}
}

fn cfg(divisor: u64) -> TaskConfig {
    TaskConfig {
        divisor,
        budget: Duration::from_millis(2),
        placement: Placement::Local,
    }
}

fn sched(clock: &Arc<VirtualClock>, limit: u32, resume_at: u64) -> Scheduler<Arc<VirtualClock>> {
    let sc = SchedulerConfig {
        period: Duration::from_millis(10),
        overrun_limit: limit,
        stats_publish_every: 1,
    };
    Scheduler::new(clock.clone(), sc, Box::new(ResumeAt(resume_at)))
}

fn probe(id: TaskId, clock: &Arc<VirtualClock>, log: &Log, work: fn(u64) -> u64) -> Box<Probe> {
    Box::new(Probe {
        id,
        clock: clock.clone(),
        log: log.clone(),
        work,
    })
}

#[test]
fn tasks_run_in_fixed_order_with_their_divisors_whatever_order_they_are_added() {
    let clock = Arc::new(VirtualClock::new(0));
    let log: Log = Default::default();
    let mut s = sched(&clock, 5, u64::MAX);
    s.add(probe(TaskId::BoltWriter, &clock, &log, |_| 0), cfg(1));
    s.add(probe(TaskId::Control, &clock, &log, |_| 0), cfg(3));
    s.add(probe(TaskId::GaugeIngest, &clock, &log, |_| 0), cfg(1));
    s.add(probe(TaskId::LaneMap, &clock, &log, |_| 0), cfg(2));
    s.run(Some(6));
    let got: Vec<(u64, TaskId)> = log.borrow().iter().map(|x| (x.0, x.1)).collect();
    use TaskId::*;
    let want = vec![
        (0, GaugeIngest),
        (0, LaneMap),
        (0, Control),
        (0, BoltWriter),
        (1, GaugeIngest),
        (1, BoltWriter),
        (2, GaugeIngest),
        (2, LaneMap),
        (2, BoltWriter),
        (3, GaugeIngest),
        (3, Control),
        (3, BoltWriter),
        (4, GaugeIngest),
        (4, LaneMap),
        (4, BoltWriter),
        (5, GaugeIngest),
        (5, BoltWriter),
    ];
    assert_eq!(got, want);
}

#[test]
fn cycles_start_on_absolute_deadlines_without_drift() {
    let clock = Arc::new(VirtualClock::new(0));
    let log: Log = Default::default();
    let mut s = sched(&clock, 5, u64::MAX);
    // Every cycle takes 7 ms of a 10 ms period: relative sleeps would drift by 7 ms a cycle.
    s.add(probe(TaskId::GaugeIngest, &clock, &log, |_| 7 * MS), cfg(1));
    let start = clock.now();
    s.run(Some(100));
    // t0 is one period after the start; cycle 99 began at t0 + 99 T and ran 7 ms.
    assert_eq!(clock.now(), start + 10 * MS + 99 * 10 * MS + 7 * MS);
    assert_eq!(s.stats().overruns, 0);
}

#[test]
fn an_overrun_skips_to_the_next_boundary_and_is_counted_without_a_catch_up_burst() {
    let clock = Arc::new(VirtualClock::new(0));
    let log: Log = Default::default();
    let mut s = sched(&clock, 5, u64::MAX);
    // Cycle 3 takes 25 ms: it ends inside cycle 5's slot, so cycles 4 and 5 are skipped.
    s.add(
        probe(TaskId::GaugeIngest, &clock, &log, |k| {
            if k == 3 { 25 * MS } else { MS }
        }),
        cfg(1),
    );
    s.run(Some(6));
    let cycles: Vec<u64> = log.borrow().iter().map(|x| x.0).collect();
    assert_eq!(cycles, vec![0, 1, 2, 3, 6, 7]);
    assert_eq!(s.stats().overruns, 1);
    assert_eq!(s.stats().max_consecutive_overruns, 1);
    assert_eq!(s.stats().safe_state, 0);
}

#[test]
fn consecutive_overruns_latch_the_safe_state_until_resume() {
    let clock = Arc::new(VirtualClock::new(0));
    let log: Log = Default::default();
    let mut s = sched(&clock, 3, 40);
    // Cycles before 20 overrun by 1 ms each: three in a row latch the safe state.
    s.add(
        probe(TaskId::GaugeIngest, &clock, &log, |k| {
            if k < 20 { 11 * MS } else { MS }
        }),
        cfg(1),
    );
    s.run(Some(40));
    let log = log.borrow();
    let first_safe = log
        .iter()
        .find(|x| x.2)
        .map(|x| x.0)
        .expect("safe state never set");
    assert!(first_safe <= 7, "safe state from cycle {first_safe}");
    // On time again after cycle 20, but latched until the resume at cycle 40.
    assert!(
        log.iter().filter(|x| x.0 > 20 && x.0 < 40).all(|x| x.2),
        "safe state held until resume"
    );
    assert!(s.stats().max_consecutive_overruns >= 3);
    drop(log);
    let log2: Log = Default::default();
    let mut s2 = sched(&clock, 3, 0);
    s2.add(probe(TaskId::GaugeIngest, &clock, &log2, |_| MS), cfg(1));
    s2.run(Some(3));
    assert!(
        log2.borrow().iter().all(|x| !x.2),
        "a fresh scheduler is not in the safe state"
    );
}

#[test]
fn resume_clears_the_latched_safe_state() {
    let clock = Arc::new(VirtualClock::new(0));
    let log: Log = Default::default();
    // Cycle numbers skip while overrunning, so find the resume cycle by running: resume at 30.
    let mut s = sched(&clock, 2, 30);
    s.add(
        probe(TaskId::GaugeIngest, &clock, &log, |k| {
            if k < 10 { 15 * MS } else { MS }
        }),
        cfg(1),
    );
    s.run(Some(40));
    let log = log.borrow();
    assert!(log.iter().any(|x| x.2), "safe state reached");
    assert!(
        log.iter().filter(|x| x.0 >= 30).all(|x| !x.2),
        "resume at cycle 30 clears it"
    );
    assert!(log.iter().filter(|x| x.0 > 12 && x.0 < 30).all(|x| x.2));
}

#[test]
fn budget_overruns_are_counted_per_task() {
    let clock = Arc::new(VirtualClock::new(0));
    let log: Log = Default::default();
    let mut s = sched(&clock, 5, u64::MAX);
    s.add(
        probe(TaskId::Control, &clock, &log, |k| {
            if k % 4 == 0 { 3 * MS } else { MS }
        }),
        cfg(1),
    );
    s.run(Some(20));
    s.refresh_stats();
    let t = s.stats().tasks[TaskId::Control.index()];
    assert_eq!(t.runs, 20);
    assert_eq!(t.budget_overruns, 5);
    assert!((t.execution.max_us - 3000.0).abs() < 40.0);
}

/// Guards the spread summary (src/stats/): the stats a publication carries, without a final
/// `refresh_stats`, are exact for counts, min, mean and max, and their p99 was refreshed in the
/// cycles just before it.
#[test]
fn published_stats_are_current_at_the_publication_cycle_without_a_full_refresh() {
    let clock = Arc::new(VirtualClock::new(0));
    let log: Log = Default::default();
    let sc = SchedulerConfig {
        period: Duration::from_millis(10),
        overrun_limit: 5,
        stats_publish_every: 100,
    };
    let mut s = Scheduler::new(clock.clone(), sc, Box::new(ResumeAt(u64::MAX)));
    // The last 5 of 100 runs take 3 ms: the p99 moves only in the last cycles.
    s.add(
        probe(TaskId::Control, &clock, &log, |k| {
            if k >= 95 { 3 * MS } else { MS }
        }),
        cfg(1),
    );
    s.run(Some(100));
    let t = s.stats().tasks[TaskId::Control.index()].execution;
    assert_eq!(t.samples, 100);
    assert_eq!((t.min_us, t.max_us), (1000.0, 3000.0));
    assert_eq!(t.mean_us, 1100.0);
    assert!((t.p99_us - 3000.0).abs() < 40.0, "p99 {}", t.p99_us);
    assert_eq!(s.stats().cycle_execution.samples, 100);
    assert!(s.stats().cycle_execution.p99_us > 0.0);
}
