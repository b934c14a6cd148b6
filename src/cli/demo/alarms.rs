//! Every alarm of a demo run, on the runtime's own alarm model: the demo feeds the socket's
//! alarm log ([`AlarmLog`]) the payloads it reads after each step, so a scenario's outcome is
//! in `filmcd demo --json` without a socket client.

use filmcd::alarm::{Cause, State, Transition};
use filmcd::control_socket::alarms::AlarmLog;
use filmcd::control_socket::backend::Snapshot;
use serde::Serialize;

/// One raise of one alarm instance, in process seconds.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct AlarmRun {
    pub name: &'static str,
    /// 1-based, `null` for a line-wide alarm.
    pub zone: Option<u32>,
    pub raised_s: f64,
    /// `null` while still active at the end of the run.
    pub cleared_s: Option<f64>,
    /// The state it was raised into: "unacknowledged", or "suppressed" (a plant state hid it).
    pub raised_as: &'static str,
}

pub struct DemoAlarms {
    log: AlarmLog,
    pub snap: Snapshot,
    pub runs: Vec<AlarmRun>,
}

impl DemoAlarms {
    /// `settle_traverses`: the line's `fdd.settle_traverses`.
    pub fn new(zones: usize, settle_traverses: u64) -> Self {
        let mut log = AlarmLog::new(zones);
        log.set_settle_traverses(settle_traverses);
        Self {
            log,
            snap: Snapshot::default(),
            runs: Vec::new(),
        }
    }

    /// One step of the alarm model on `snap` at process time `now_s`.
    pub fn observe(&mut self, now_s: f64) {
        let mut seen: Vec<Transition> = Vec::new();
        self.log
            .observe(&self.snap, (now_s * 1e3) as u64, |t| seen.push(*t));
        for t in seen {
            let zone = t.zone.map(|z| z + 1);
            let raised = t.cause == Cause::Raised
                || (t.cause == Cause::Suppressed
                    && matches!(t.from, State::Normal | State::ReturnedUnacknowledged));
            if raised {
                self.runs.push(AlarmRun {
                    name: t.def.name,
                    zone,
                    raised_s: now_s,
                    cleared_s: None,
                    raised_as: t.to.name(),
                });
            } else if t.cause == Cause::Cleared
                && let Some(r) = self
                    .runs
                    .iter_mut()
                    .rev()
                    .find(|r| r.name == t.def.name && r.zone == zone && r.cleared_s.is_none())
            {
                r.cleared_s = Some(now_s);
            }
        }
    }
}
