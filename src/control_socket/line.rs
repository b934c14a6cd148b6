//! The socket thread's view of the line: the backend, the alarm log, the persistence watcher
//! and the event stream for subscribers. Lives on the socket thread only (`Rc<RefCell<_>>`).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use tokio::sync::{broadcast, watch};

use super::alarms::AlarmLog;
use super::backend::{Backend, Snapshot};
use super::views;
use crate::alarm;
use crate::config::writer::SetpointLimits;
use crate::persist::{self, PersistedAlarm, PersistedState};
use crate::shm::{WriterStatus, ZONE_MANUAL};
use filmcd_core::control::ControllerKind;
use filmcd_core::zone::ZoneMode;

/// How often a change of the sent setpoints alone is written (modes and alarms go at once).
const SENT_PERSIST_EVERY: Duration = Duration::from_secs(1);

pub fn unix_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

pub struct Line<B: Backend> {
    pub backend: B,
    pub line_id: String,
    pub zones: usize,
    pub limits: SetpointLimits,
    pub command_timeout: Duration,
    pub alarms: AlarmLog,
    persister: Option<Persister>,
    next_command_id: u64,
    last_profiles: u64,
    last_cycle: u64,
    last_advance: Option<Instant>,
    backend_failing: bool,
    /// Subscribers' stream: one JSON line per event.
    pub events: broadcast::Sender<Arc<str>>,
    /// Bumped after every poll, so waiters see new payloads without polling themselves.
    pub polled: watch::Sender<u64>,
}

impl<B: Backend> Line<B> {
    pub fn new(
        backend: B,
        line_id: String,
        zones: usize,
        limits: SetpointLimits,
        command_timeout: Duration,
        persist_path: Option<PathBuf>,
    ) -> Self {
        let mut alarms = AlarmLog::new();
        let persister = persist_path.map(|path| {
            let last = match persist::load(&path) {
                Ok(s) => s.filter(|s| s.fits(&path, &line_id, zones).is_ok()),
                Err(e) => {
                    tracing::error!(error = %e, "control socket: persisted state unusable; it will be replaced");
                    None
                }
            };
            for a in last.iter().flat_map(|s| &s.unacknowledged_alarms) {
                alarms.restore(&a.name, a.first_raised_cycle, a.first_raised_unix_ms);
            }
            Persister { path, last, last_write: None, refused: false }
        });
        // Ids only need to grow: start from the wall clock so a restarted socket thread
        // never reuses an id the writer may still be reporting.
        let next_command_id = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(1, |d| d.as_micros() as u64);
        Self {
            backend,
            line_id,
            zones,
            limits,
            command_timeout,
            alarms,
            persister,
            next_command_id,
            last_profiles: 0,
            last_cycle: 0,
            last_advance: None,
            backend_failing: false,
            events: broadcast::channel(256).0,
            polled: watch::channel(0).0,
        }
    }

    pub fn fresh_command_id(&mut self) -> u64 {
        self.next_command_id += 1;
        self.next_command_id
    }

    pub fn snapshot(&self) -> &Snapshot {
        self.backend.snapshot()
    }

    /// Time since the cycle number last advanced; `None` before any payload.
    pub fn since_advance(&self) -> Option<Duration> {
        self.last_advance.map(|t| t.elapsed())
    }

    /// One poll: read payloads, update alarms, emit events, persist, wake waiters.
    pub fn poll(&mut self) {
        match self.backend.poll() {
            Ok(()) => self.backend_failing = false,
            Err(e) => {
                if !self.backend_failing {
                    tracing::warn!(error = %e, "control socket: reading the line failed");
                }
                self.backend_failing = true;
            }
        }
        let snap = self.backend.snapshot();
        let cycle = snap.cycle();
        if cycle != self.last_cycle {
            self.last_cycle = cycle;
            self.last_advance = Some(Instant::now());
        }
        let changes = self.alarms.update(snap.alarm_bits(), cycle, unix_ms());
        for a in alarm::ALL {
            let state = if changes.raised & a.bit != 0 {
                "raised"
            } else if changes.cleared & a.bit != 0 {
                "cleared"
            } else {
                continue;
            };
            tracing::warn!(alarm = a.name, state, cycle, "alarm");
            self.emit(&serde_json::json!({"event": "alarm", "alarm": a.name, "state": state, "cycle": cycle}));
        }
        if let Some(p) = &snap.profile
            && p.profiles != self.last_profiles
        {
            self.last_profiles = p.profiles;
            let ev = views::traverse_event(snap);
            self.emit(&ev);
        }
        if let Some(p) = &mut self.persister {
            p.observe(
                &self.line_id,
                self.zones,
                self.backend.snapshot(),
                &self.alarms,
            );
        }
        self.polled.send_modify(|n| *n += 1);
    }

    pub fn emit(&self, v: &serde_json::Value) {
        // No subscribers is the normal case, not an error.
        let _ = self.events.send(Arc::from(format!("{v}\n")));
    }

    /// Persist now (after an acknowledgement, which changes no payload).
    pub fn persist_now(&mut self) {
        if let Some(p) = &mut self.persister {
            p.observe(
                &self.line_id,
                self.zones,
                self.backend.snapshot(),
                &self.alarms,
            );
        }
    }
}

struct Persister {
    path: PathBuf,
    last: Option<PersistedState>,
    last_write: Option<Instant>,
    /// The last observed state was refused (logged once until a good one comes).
    refused: bool,
}

impl Persister {
    fn observe(&mut self, line_id: &str, zones: usize, snap: &Snapshot, alarms: &AlarmLog) {
        // Before the writer has started, its arrays are not the line's state: writing them
        // would replace the saved state with zeros before the runtime could apply it.
        let Some(w) = snap
            .writer
            .as_deref()
            .filter(|w| w.started == 1 && w.zones as usize == zones)
        else {
            return;
        };
        let controller = snap
            .setpoints
            .as_ref()
            .and_then(|s| ControllerKind::from_code(s.controller))
            .or(self.last.as_ref().map(|s| s.controller))
            .unwrap_or(ControllerKind::Industrial);
        let state = state_of(line_id, w, controller, alarms);
        if let Err(reason) = state.check() {
            // The writer never publishes such values; saving them would make a file the
            // runtime refuses at start, so keep the last good one.
            if !self.refused {
                tracing::error!(reason, "control socket: writer status not persistable");
            }
            self.refused = true;
            return;
        }
        self.refused = false;
        let due = match &self.last {
            None => true,
            Some(old) if *old == state => false,
            Some(old) if old.sent_pct != state.sent_pct && same_but_sent(old, &state) => self
                .last_write
                .is_none_or(|t| t.elapsed() >= SENT_PERSIST_EVERY),
            Some(_) => true,
        };
        if !due {
            return;
        }
        match persist::save(&self.path, &state) {
            Ok(()) => {
                self.last = Some(state);
                self.last_write = Some(Instant::now());
            }
            Err(e) => tracing::error!(error = %e, "control socket: cannot persist operator state"),
        }
    }
}

fn same_but_sent(a: &PersistedState, b: &PersistedState) -> bool {
    a.zone_modes == b.zone_modes
        && a.manual_pct == b.manual_pct
        && a.controller == b.controller
        && a.unacknowledged_alarms == b.unacknowledged_alarms
}

fn state_of(
    line_id: &str,
    w: &WriterStatus,
    controller: ControllerKind,
    alarms: &AlarmLog,
) -> PersistedState {
    let n = w.zones as usize;
    PersistedState {
        format: persist::FORMAT,
        line_id: line_id.to_string(),
        zone_modes: w.mode[..n]
            .iter()
            .map(|&m| {
                if m == ZONE_MANUAL {
                    ZoneMode::Manual
                } else {
                    ZoneMode::Auto
                }
            })
            .collect(),
        manual_pct: w.manual_pct[..n].to_vec(),
        controller,
        sent_pct: w.sent_pct[..n].to_vec(),
        unacknowledged_alarms: alarms
            .unacknowledged()
            .map(|e| PersistedAlarm {
                name: e.alarm.name.into(),
                first_raised_cycle: e.first_raised_cycle,
                first_raised_unix_ms: e.first_raised_unix_ms,
            })
            .collect(),
    }
}
