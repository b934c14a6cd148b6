//! The socket thread's view of the line: the backend, the alarm log, the persistence watcher
//! and the event stream for subscribers. Lives on the socket thread only (`Rc<RefCell<_>>`).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use tokio::sync::{broadcast, watch};

use super::alarms::AlarmLog;
use super::backend::{Backend, Snapshot};
use super::views;
use crate::alarm::{At, State, Transition};
use crate::clock::Clock;
use crate::config::recipe::Recipe;
use crate::config::writer::SetpointLimits;
use crate::historian::{AlarmRow, AuditRow, Link, Row};
use crate::identity::{AuditRecord, Identity, Role};
use crate::persist::{self, PersistedAlarm, PersistedShelve, PersistedState};
use crate::shm::{FDD_BOLT, FDD_GAUGE, WriterStatus, ZONE_MANUAL};
use filmcd_core::control::ControllerKind;
use filmcd_core::line_state::LineState;
use filmcd_core::zone::{ZoneMode, ZoneState};
use serde_json::json;

/// Evaluations of the fault monitor the socket keeps for the `fdd` request.
pub const FDD_HISTORY: usize = 64;

pub use super::views::FddEvaluation;

/// Events each subscriber may be behind before it misses some (told as `lagged`): at a traverse
/// a second and a burst of zone alarms, minutes of events.
pub const EVENT_QUEUE: usize = 256;

/// What a service around the cycle (the Sparkplug publisher) tells the socket through the
/// gateway: conditions for the alarm model (bits of `alarm::SERVICE_CONDITIONS`) and counters
/// shown in `status`.
#[derive(Debug, Clone)]
pub struct ServiceReport {
    pub service: &'static str,
    pub condition_bits: u64,
    pub counters: serde_json::Value,
}

/// How often a change of the sent setpoints alone is written (modes and alarms go at once).
const SENT_PERSIST_EVERY: Duration = Duration::from_secs(1);

pub struct Line<B: Backend> {
    pub backend: B,
    pub line_id: String,
    pub zones: usize,
    pub limits: SetpointLimits,
    pub command_timeout: Duration,
    pub alarms: AlarmLog,
    /// The wall clock alarm times are taken from.
    clock: Box<dyn Clock>,
    persister: Option<Persister>,
    next_command_id: u64,
    last_profiles: u64,
    last_cycle: u64,
    last_advance: Option<Instant>,
    backend_failing: bool,
    /// Each zone's state last seen in `WriterStatus`, to audit the fault monitor's exclusions.
    zone_states: Vec<u8>,
    /// The line's state last seen (`LineState` code; 0 before the first).
    line_state: u8,
    /// The line's recipes (`[recipes]`), by index.
    pub recipes: Vec<Recipe>,
    /// The fault monitor's recent evaluations, newest last (the `fdd` request).
    pub fdd_history: std::collections::VecDeque<FddEvaluation>,
    /// Subscribers' stream: one JSON line per event.
    pub events: broadcast::Sender<Arc<str>>,
    /// Bumped after every poll, so waiters see new payloads without polling themselves.
    pub polled: watch::Sender<u64>,
    /// The historian's journal (alarm transitions, audit records) and its read side.
    pub historian: Option<Link>,
    /// The latest report of each service around the cycle (through the gateway).
    pub services: std::collections::BTreeMap<&'static str, ServiceReport>,
}

impl<B: Backend> Line<B> {
    pub fn new(
        backend: B,
        line_id: String,
        zones: usize,
        limits: SetpointLimits,
        command_timeout: Duration,
        persist_path: Option<PathBuf>,
        clock: Box<dyn Clock>,
    ) -> Self {
        let mut alarms = AlarmLog::new(zones);
        let persister = persist_path.map(|path| {
            let last = match persist::load(&path) {
                Ok(s) => s.filter(|s| s.fits(&path, &line_id, zones).is_ok()),
                Err(e) => {
                    tracing::error!(error = %e, "control socket: persisted state unusable; it will be replaced");
                    None
                }
            };
            if let Some(s) = &last {
                restore(&mut alarms, s);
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
            clock,
            persister,
            next_command_id,
            last_profiles: 0,
            last_cycle: 0,
            last_advance: None,
            backend_failing: false,
            zone_states: vec![0; zones],
            line_state: 0,
            recipes: Vec::new(),
            fdd_history: std::collections::VecDeque::with_capacity(FDD_HISTORY),
            events: broadcast::channel(EVENT_QUEUE).0,
            polled: watch::channel(0).0,
            historian: None,
            services: Default::default(),
        }
    }

    pub fn fresh_command_id(&mut self) -> u64 {
        self.next_command_id += 1;
        self.next_command_id
    }

    pub fn snapshot(&self) -> &Snapshot {
        self.backend.snapshot()
    }

    /// Now, for alarm times: the cycle last seen and the wall clock's UTC.
    pub fn now(&self) -> At {
        At {
            cycle: self.backend.snapshot().cycle(),
            utc_ms: self.clock.utc() / 1_000_000,
        }
    }

    /// The wall clock's UTC, ns.
    pub fn utc_ns(&self) -> u64 {
        self.clock.utc()
    }

    /// Logs one audit record and hands it to the historian (never waiting for it).
    pub fn audit(&self, r: &AuditRecord) {
        r.log();
        if let Some(h) = &self.historian {
            h.journal
                .offer(Row::Audit(AuditRow::from_record(r, self.clock.utc())));
        }
    }

    /// Emits and logs one alarm transition, with the peer that caused it if any, and hands it
    /// to the historian's alarm journal.
    pub fn emit_alarm(&self, t: &Transition, uid: Option<u32>) {
        if let Some(h) = &self.historian {
            h.journal
                .offer(Row::Alarm(AlarmRow::from_transition(t, uid)));
        }
        let ev = views::alarm_event(t, uid);
        if t.to == State::Unacknowledged || t.to == State::Suppressed {
            tracing::warn!(
                alarm = t.def.name,
                zone = t.zone.map(|z| z + 1),
                state = t.cause.name(),
                cycle = t.at.cycle,
                "alarm"
            );
        } else {
            tracing::info!(
                alarm = t.def.name,
                zone = t.zone.map(|z| z + 1),
                state = t.cause.name(),
                cycle = t.at.cycle,
                "alarm"
            );
        }
        self.emit(&ev);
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
        let mut changes = Vec::new();
        let utc_ms = self.clock.utc() / 1_000_000;
        let external = self
            .historian
            .as_ref()
            .map_or(0, |h| h.journal.condition_bits())
            | self
                .services
                .values()
                .fold(0, |bits, r| bits | r.condition_bits);
        self.alarms.set_external(external);
        self.alarms.observe(snap, utc_ms, |t| changes.push(*t));
        for t in &changes {
            self.emit_alarm(t, None);
        }
        if let Some(p) = &snap.profile
            && p.profiles != self.last_profiles
        {
            self.last_profiles = p.profiles;
            let ev = views::traverse_event(snap);
            self.emit(&ev);
        }
        self.audit_exclusions();
        self.audit_line_state();
        self.keep_fdd();
        if let Some(p) = &mut self.persister {
            p.observe(
                &self.line_id,
                self.zones,
                self.backend.snapshot(),
                &self.alarms,
                &self.recipes,
            );
        }
        self.polled.send_modify(|n| *n += 1);
    }

    /// A zone the fault monitor excluded (or an operator returned) is audited as a change by
    /// the monitor.
    fn audit_exclusions(&mut self) {
        let Some(w) = self.backend.snapshot().writer.as_deref() else {
            return;
        };
        let excluded = ZoneState::Excluded.code();
        let n = (w.zones as usize).min(self.zone_states.len());
        for z in 0..n {
            let (was, now) = (self.zone_states[z], w.state[z]);
            if was != now && (was == excluded || now == excluded) && was != 0 {
                let name = |c: u8| ZoneState::from_code(c).map_or("none", |s| s.name());
                AuditRecord {
                    who: &Identity::Service("fdd-monitor"),
                    role: Role::Operator,
                    change: "zone-exclusion",
                    what: &format!("zone {}", z + 1),
                    old: name(was),
                    new: name(now),
                    outcome: "applied",
                }
                .log();
            }
            self.zone_states[z] = now;
        }
    }

    /// A change of the line's state (`[line_signals]`) is audited as a change by the line PLC,
    /// kept in the historian's audit trail, and sent to subscribers as a `line-state` event.
    fn audit_line_state(&mut self) {
        let Some(w) = self.backend.snapshot().writer.as_deref() else {
            return;
        };
        let (was, now, cycle) = (self.line_state, w.line_state, w.stamp.cycle);
        let speed = (w.line_speed_m_min >= 0.0).then_some(w.line_speed_m_min);
        if w.line_signals == 0 || was == now {
            return;
        }
        self.line_state = now;
        let name = |c: u8| LineState::from_code(c).map_or("none", LineState::name);
        self.audit(&AuditRecord {
            who: &Identity::Service("line-plc"),
            role: Role::Operator,
            change: "line-state",
            what: "line",
            old: name(was),
            new: name(now),
            outcome: "applied",
        });
        self.emit(&json!({
            "event": "line-state", "cycle": cycle, "from": name(was), "to": name(now),
            "speed_m_min": speed,
        }));
    }

    /// Keeps the monitor's newest evaluations for the `fdd` request.
    fn keep_fdd(&mut self) {
        let Some(f) = self.backend.snapshot().fdd.as_deref() else {
            return;
        };
        if self
            .fdd_history
            .back()
            .is_some_and(|e| e.evaluations == f.evaluations)
            || f.evaluations == 0
        {
            return;
        }
        if self.fdd_history.len() == FDD_HISTORY {
            self.fdd_history.pop_front();
        }
        let n = (f.zones as usize).min(f.bolts.len());
        self.fdd_history.push_back(FddEvaluation {
            evaluations: f.evaluations,
            traverse: f.traverse,
            cycle: f.stamp.cycle,
            ready: f.ready == 1,
            diagnosis: match f.diagnosis {
                FDD_GAUGE => Some(None),
                FDD_BOLT => Some(Some(f.diagnosed_zone)),
                _ => None,
            },
            gauge: f.gauge,
            bolts: f.bolts[..n].to_vec(),
        });
    }

    pub fn emit(&self, v: &serde_json::Value) {
        // No subscribers is the normal case, not an error.
        let _ = self.events.send(Arc::from(format!("{v}\n")));
    }

    /// Persist now (after an acknowledgement or a shelve, which change no payload).
    pub fn persist_now(&mut self) {
        if let Some(p) = &mut self.persister {
            p.observe(
                &self.line_id,
                self.zones,
                self.backend.snapshot(),
                &self.alarms,
                &self.recipes,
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
    fn observe(
        &mut self,
        line_id: &str,
        zones: usize,
        snap: &Snapshot,
        alarms: &AlarmLog,
        recipes: &[Recipe],
    ) {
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
        let mut state = state_of(line_id, w, controller, alarms);
        state.recipe = usize::from(w.recipe)
            .checked_sub(1)
            .and_then(|i| recipes.get(i))
            .map(|r| r.name.clone());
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
        && a.shelved_alarms == b.shelved_alarms
        && a.recipe == b.recipe
}

/// Puts back the alarms a previous run left unacknowledged or shelved. Entries the model does
/// not know (another version's file) are skipped.
fn restore(log: &mut AlarmLog, s: &PersistedState) {
    // Files name zones 1-based; a zone 0 is not a zone.
    let zone = |z: Option<u32>| match z {
        None => Some(None),
        Some(z) => z.checked_sub(1).map(Some),
    };
    for a in &s.unacknowledged_alarms {
        let at = At {
            cycle: a.first_raised_cycle,
            utc_ms: a.first_raised_unix_ms,
        };
        if let Some(z) = zone(a.zone) {
            let _ = log.model.restore_unacknowledged(&a.name, z, at);
        }
    }
    for a in &s.shelved_alarms {
        if let Some(z) = zone(a.zone) {
            let _ = log.model.restore_shelved(&a.name, z, a.until_unix_ms);
        }
    }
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
            .model
            .unacknowledged()
            .map(|i| PersistedAlarm {
                name: i.def.name.into(),
                zone: i.zone.map(|z| z + 1),
                // Unacknowledged states come only from a raise, so the time is there.
                first_raised_cycle: i.first_raised.map_or(0, |a| a.cycle),
                first_raised_unix_ms: i.first_raised.map_or(0, |a| a.utc_ms),
            })
            .collect(),
        shelved_alarms: alarms
            .model
            .logged()
            .filter_map(|i| {
                Some(PersistedShelve {
                    name: i.def.name.into(),
                    zone: i.zone.map(|z| z + 1),
                    until_unix_ms: i.shelved_until_utc_ms?,
                })
            })
            .collect(),
        recipe: None,
    }
}
