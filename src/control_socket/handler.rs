//! Carrying out one request. Reads answer from the latest snapshot; changes are checked in
//! full first (so a bad request changes nothing), then sent as `shm::Command`s one at a time
//! and confirmed through `WriterStatus.last_command_id`, and audited.

use std::cell::RefCell;
use std::rc::Rc;

use serde_json::{Value, json};
use tokio::sync::{Mutex, Semaphore};

use super::alarm_requests;
use super::backend::Backend;
use super::counters::SocketCounters;
use super::line::Line;
use super::protocol::{ErrorCode, History, ProtoError, Request, ZoneRange};
use super::views;
use crate::identity::{Accounting, AuditRecord, Identity, Permission, Role};
use crate::shm::{Command, ZONE_MANUAL};
use filmcd_core::zone::ZoneMode;

/// State shared by every connection of one socket thread.
pub struct Ctx<B: Backend> {
    pub line: Rc<RefCell<Line<B>>>,
    /// One command in flight at a time: the writer reports only the last one it took.
    pub command_lock: Mutex<()>,
    /// Connections open per role, with the slots reserved for operators and engineers.
    pub slots: Accounting,
    pub counters: SocketCounters,
    /// History queries running at once (each on tokio's blocking pool, never this thread).
    pub history_slots: Semaphore,
}

/// History queries that may run at once; more are answered `busy`.
pub const HISTORY_QUERIES: usize = 2;

fn unavailable() -> ProtoError {
    ProtoError::new(
        ErrorCode::Unavailable,
        "no status from the bolt-writer yet (is the runtime running?)",
    )
}

fn show(r: ZoneRange) -> String {
    if r.first == r.last {
        format!("{}", r.first + 1)
    } else {
        format!("{}-{}", r.first + 1, r.last + 1)
    }
}

/// Audits one change as it ended: in the log and in the historian's audit trail.
struct Auditor<'a, B: Backend> {
    who: &'a Identity,
    role: Role,
    line: &'a RefCell<Line<B>>,
}

impl<B: Backend> Auditor<'_, B> {
    fn log(&self, change: &str, what: &str, old: &str, new: &str, outcome: &str) {
        self.line.borrow().audit(&AuditRecord {
            who: self.who,
            role: self.role,
            change,
            what,
            old,
            new,
            outcome,
        });
    }
}

pub async fn handle<B: Backend>(
    ctx: &Ctx<B>,
    who: &Identity,
    role: Role,
    req: Request,
) -> Result<Value, ProtoError> {
    let needs = if req.is_engineering() {
        Permission::Engineering
    } else if req.is_change() {
        Permission::Operate
    } else {
        Permission::Read
    };
    if !role.may(needs) {
        return Err(ProtoError::new(
            ErrorCode::Forbidden,
            format!(
                "{}s may not make this change; it needs {} access",
                role.name(),
                if req.is_engineering() {
                    "engineer"
                } else {
                    "operator"
                }
            ),
        ));
    }
    let line = &ctx.line;
    let audit = Auditor { who, role, line };
    match req {
        Request::Status => {
            let l = line.borrow();
            let since = l.since_advance().map(|d| d.as_millis() as u64);
            let mut v = views::status(&l.line_id, l.zones, l.snapshot(), &l.alarms, since);
            for (name, r) in &l.services {
                v["services"][*name] = r.counters.clone();
            }
            v["recipe"] = json!(views::loaded_recipe(&l.recipes, l.snapshot()));
            if let Some(h) = &l.historian {
                v["services"]["historian"] = h.journal.counters();
            }
            Ok(v)
        }
        Request::Stats => {
            let mut v = views::stats(line.borrow().snapshot()).ok_or_else(|| {
                ProtoError::new(ErrorCode::Unavailable, "no timing statistics published yet")
            })?;
            v["socket"] = ctx.counters.view(&ctx.slots);
            Ok(v)
        }
        Request::Zones => {
            let l = line.borrow();
            views::zones(l.zones, l.limits, l.snapshot()).ok_or_else(unavailable)
        }
        Request::Profile => views::profile(line.borrow().snapshot()).ok_or_else(|| {
            ProtoError::new(ErrorCode::Unavailable, "no lane profile published yet")
        }),
        Request::Alarms => {
            let l = line.borrow();
            Ok(views::alarms(&l.alarms, l.snapshot()))
        }
        Request::Fdd => {
            let l = line.borrow();
            if l.snapshot().fdd.is_none() {
                return Err(ProtoError::new(
                    ErrorCode::Unavailable,
                    "no fault monitor running ([fdd] design_file not set)",
                ));
            }
            Ok(views::fdd(&l.fdd_history))
        }
        Request::Subscribe => Ok(json!({"subscribed": ["traverse", "alarm"]})),
        Request::History(h) => history(ctx, h).await,
        Request::Recipes => {
            let l = line.borrow();
            Ok(views::recipes(&l.recipes, l.snapshot()))
        }
        Request::Recipe(r) => {
            let l = line.borrow();
            let recipe = l.recipes.iter().find(|x| x.name == r.name).ok_or_else(|| {
                ProtoError::new(ErrorCode::BadArgument, format!("no recipe {:?}", r.name))
            })?;
            Ok(views::recipe(recipe))
        }
        Request::LoadRecipe(r) => load_recipe(ctx, &audit, &r.name).await,
        Request::AckAlarm(a) => {
            alarm_change(ctx, &audit, "ack-alarm", |l| alarm_requests::ack(l, a))
        }
        Request::ShelveAlarm(a) => alarm_change(ctx, &audit, "shelve-alarm", |l| {
            alarm_requests::shelve(l, a)
        }),
        Request::UnshelveAlarm(a) => alarm_change(ctx, &audit, "unshelve-alarm", |l| {
            alarm_requests::unshelve(l, a)
        }),
        Request::SetZoneMode(m) => {
            let ranges = m.zones.ranges(line.borrow().zones)?;
            let (kind, new) = match m.mode {
                ZoneMode::Manual => (Command::SET_MANUAL, "manual"),
                ZoneMode::Auto => (Command::SET_AUTO, "auto"),
            };
            let _g = ctx.command_lock.lock().await;
            let mut done = Vec::new();
            for r in ranges {
                let old = {
                    let l = line.borrow();
                    let w = l.snapshot().writer.as_deref().ok_or_else(unavailable)?;
                    modes(&w.mode[r.first as usize..=r.last as usize])
                };
                let res = send(ctx, kind, r, 0.0).await;
                audit.log("set-zone-mode", &show(r), &old, new, outcome(&res));
                done.push(partial(res, r, &done)?);
            }
            Ok(json!({"applied": done}))
        }
        Request::SetZoneSetpoint(s) => {
            let (ranges, limits) = {
                let l = line.borrow();
                (s.zones.ranges(l.zones)?, l.limits)
            };
            let v = s.setpoint_pct;
            if !(v.is_finite() && v >= limits.min_pct && v <= limits.max_pct) {
                return Err(ProtoError::new(
                    ErrorCode::OutOfRange,
                    format!(
                        "setpoint_pct: must be between {} and {} %, got {v}",
                        limits.min_pct, limits.max_pct
                    ),
                ));
            }
            let _g = ctx.command_lock.lock().await;
            {
                let l = line.borrow();
                let w = l.snapshot().writer.as_deref().ok_or_else(unavailable)?;
                for r in &ranges {
                    if let Some(z) = (r.first..=r.last).find(|&z| w.mode[z as usize] != ZONE_MANUAL)
                    {
                        return Err(ProtoError::new(
                            ErrorCode::NotManual,
                            format!("zone {} is in auto; set it to manual first", z + 1),
                        ));
                    }
                }
            }
            let mut done = Vec::new();
            for r in ranges {
                let old = {
                    let l = line.borrow();
                    let w = l.snapshot().writer.as_deref().ok_or_else(unavailable)?;
                    values(&w.manual_pct[r.first as usize..=r.last as usize])
                };
                let res = send(ctx, Command::SET_MANUAL_SETPOINT, r, v).await;
                audit.log(
                    "set-zone-setpoint",
                    &show(r),
                    &old,
                    &format!("{v}"),
                    outcome(&res),
                );
                done.push(partial(res, r, &done)?);
            }
            Ok(json!({"applied": done}))
        }
        Request::SetController(c) => {
            let _g = ctx.command_lock.lock().await;
            let old = line
                .borrow()
                .snapshot()
                .setpoints
                .as_ref()
                .map_or(Value::Null, |s| json!(s.controller));
            let all = ZoneRange { first: 0, last: 0 };
            let res = send(
                ctx,
                Command::SET_CONTROLLER,
                all,
                c.controller.code() as f64,
            )
            .await;
            let new = serde_json::to_value(c.controller).unwrap_or(Value::Null);
            audit.log(
                "set-controller",
                "line",
                &old.to_string(),
                &new.to_string(),
                outcome(&res),
            );
            let cycle = res?;
            Ok(json!({"controller": new, "cycle": cycle}))
        }
        Request::Hold | Request::Resume => {
            let (kind, name) = if matches!(req, Request::Hold) {
                (Command::HOLD, "hold")
            } else {
                (Command::RESUME, "resume")
            };
            let _g = ctx.command_lock.lock().await;
            let old = line
                .borrow()
                .snapshot()
                .writer
                .as_ref()
                .map_or("unknown", |w| {
                    if w.holding == 1 { "holding" } else { "running" }
                });
            let res = send(ctx, kind, ZoneRange { first: 0, last: 0 }, 0.0).await;
            audit.log(name, "line", old, name, outcome(&res));
            Ok(json!({"cycle": res?}))
        }
    }
}

/// An alarm request: every transition it made audited and sent to subscribers, then persisted
/// (the model's state is in no payload).
fn alarm_change<B: Backend>(
    ctx: &Ctx<B>,
    audit: &Auditor<B>,
    change: &str,
    f: impl FnOnce(&mut Line<B>) -> Result<alarm_requests::Done, ProtoError>,
) -> Result<Value, ProtoError> {
    let (answer, done) = f(&mut ctx.line.borrow_mut())?;
    for t in &done {
        let what = alarm_requests::label(t);
        audit.log(change, &what, t.from.name(), t.to.name(), "applied");
        ctx.line.borrow().emit_alarm(t, audit.who.uid());
    }
    ctx.line.borrow_mut().persist_now();
    Ok(answer)
}

fn modes(m: &[u8]) -> String {
    let names: Vec<_> = m
        .iter()
        .map(|&x| if x == ZONE_MANUAL { "manual" } else { "auto" })
        .collect();
    names.join(",")
}

fn values(v: &[f64]) -> String {
    let s: Vec<_> = v.iter().map(|x| format!("{x}")).collect();
    s.join(",")
}

fn outcome(r: &Result<u64, ProtoError>) -> &'static str {
    match r {
        Ok(_) => "applied",
        Err(e) => e.code.as_str(),
    }
}

/// A later range failing after earlier ones took effect: say which did.
fn partial(
    res: Result<u64, ProtoError>,
    r: ZoneRange,
    done: &[Value],
) -> Result<Value, ProtoError> {
    match res {
        Ok(cycle) => Ok(json!({"zones": show(r), "cycle": cycle})),
        Err(mut e) if !done.is_empty() => {
            e.message = format!(
                "{} (zones {}; already applied: {})",
                e.message,
                show(r),
                Value::from(done.to_vec())
            );
            Err(e)
        }
        Err(e) => Err(e),
    }
}

/// Sends one command and waits for the writer to report it; returns the cycle it took effect.
async fn send<B: Backend>(
    ctx: &Ctx<B>,
    kind: u32,
    r: ZoneRange,
    value: f64,
) -> Result<u64, ProtoError> {
    let (id, mut polled, timeout) = {
        let mut l = ctx.line.borrow_mut();
        let id = l.fresh_command_id();
        let cmd = Command {
            id,
            kind,
            zone_first: r.first,
            zone_last: r.last,
            _pad: 0,
            value,
        };
        l.backend.send(&cmd).map_err(|e| {
            ProtoError::new(
                ErrorCode::Unavailable,
                format!("cannot send the command: {e}"),
            )
        })?;
        (id, l.polled.subscribe(), l.command_timeout)
    };
    let deadline = tokio::time::Instant::now() + timeout;
    loop {
        if let Some(w) = ctx.line.borrow().snapshot().writer.as_deref()
            && w.last_command_id >= id
        {
            return match (w.last_command_id == id, w.last_command_status) {
                (true, 0) => Ok(w.last_command_cycle),
                (true, code) => Err(ProtoError::new(ErrorCode::Refused, refusal(code))),
                (false, _) => Err(ProtoError::new(
                    ErrorCode::Busy,
                    "another command overtook this one; check the state",
                )),
            };
        }
        match tokio::time::timeout_at(deadline, polled.changed()).await {
            Ok(Ok(())) => {}
            Ok(Err(_)) => {
                return Err(ProtoError::new(
                    ErrorCode::Unavailable,
                    "control socket stopping",
                ));
            }
            Err(_) => {
                return Err(ProtoError::new(
                    ErrorCode::Timeout,
                    format!(
                        "the bolt-writer did not confirm command {id} within {:.1} s; it may still take effect",
                        timeout.as_secs_f64()
                    ),
                ));
            }
        }
    }
}

/// `load-recipe`: the writer loads its limits (refusing where a manual zone lies outside them)
/// and the control task takes its target and controller at the next traverse.
async fn load_recipe<B: Backend>(
    ctx: &Ctx<B>,
    audit: &Auditor<'_, B>,
    name: &str,
) -> Result<Value, ProtoError> {
    let line = &ctx.line;
    let (index, old) = {
        let l = line.borrow();
        let index = l
            .recipes
            .iter()
            .position(|x| x.name == name)
            .ok_or_else(|| {
                ProtoError::new(ErrorCode::BadArgument, format!("no recipe {name:?}"))
            })?;
        let old = views::loaded_recipe(&l.recipes, l.snapshot()).unwrap_or("none");
        (index, old.to_string())
    };
    let _g = ctx.command_lock.lock().await;
    let all = ZoneRange { first: 0, last: 0 };
    let res = send(ctx, Command::LOAD_RECIPE, all, index as f64).await;
    audit.log("load-recipe", "line", &old, name, outcome(&res));
    let cycle = res?;
    Ok(json!({"recipe": name, "cycle": cycle}))
}

fn refusal(code: u32) -> String {
    let why = match code {
        Command::REFUSED_UNKNOWN => "unknown command",
        Command::REFUSED_ZONE_RANGE => "zone range outside the line",
        Command::REFUSED_VALUE => "value out of range",
        Command::REFUSED_NOT_MANUAL => "zone not in manual",
        Command::REFUSED_ZONE_STATE => "zone is disabled",
        Command::REFUSED_CONSTRAINT => {
            "a manual zone's setpoint lies outside the recipe's setpoint limits"
        }
        _ => "unknown reason",
    };
    format!("the bolt-writer refused the command: {why} (code {code})")
}

/// `history`: one page read on tokio's blocking pool with a read connection of its own, so the
/// socket thread never waits on SQLite; at most [`HISTORY_QUERIES`] at once.
async fn history<B: Backend>(ctx: &Ctx<B>, h: History) -> Result<Value, ProtoError> {
    use crate::historian::query::{Cursor, Query, What};
    let (reader, zones, now) = {
        let l = ctx.line.borrow();
        (
            l.historian.as_ref().map(|x| x.reader.clone()),
            l.zones,
            l.utc_ns(),
        )
    };
    let reader = reader.ok_or_else(|| {
        ProtoError::new(
            ErrorCode::Unavailable,
            "this line keeps no history (no [historian] section in its line.toml)",
        )
    })?;
    let what = What::parse(&h.what).ok_or_else(|| {
        ProtoError::new(
            ErrorCode::BadArgument,
            format!(
                "what: expected profile, stats, setpoints, alarms or audit, got {:?}",
                h.what
            ),
        )
    })?;
    let from = h.from.resolve("from", now)?;
    let to = h.to.resolve("to", now)?;
    if from > to {
        return Err(ProtoError::new(
            ErrorCode::OutOfRange,
            "from: must not be later than to",
        ));
    }
    let zone = match h.zone {
        None => None,
        Some(_) if matches!(what, What::Audit | What::Stats) => {
            return Err(ProtoError::new(
                ErrorCode::BadArgument,
                format!("zone: {} rows are not per zone", h.what),
            ));
        }
        Some(z) if z == 0 || z > zones as u64 => {
            return Err(ProtoError::new(
                ErrorCode::OutOfRange,
                format!("zone: zone {z} is outside 1–{zones}"),
            ));
        }
        Some(z) => Some(z as u32),
    };
    let after = match &h.after {
        None => None,
        Some(a) => Some(Cursor::parse(a).ok_or_else(|| {
            ProtoError::new(
                ErrorCode::BadArgument,
                "after: pass the previous page's \"next\" unchanged",
            )
        })?),
    };
    let _slot = ctx.history_slots.try_acquire().map_err(|_| {
        ProtoError::new(
            ErrorCode::Busy,
            "other history queries are running; try again",
        )
    })?;
    let q = Query {
        from_utc_ns: from,
        to_utc_ns: to,
        what,
        zone,
        after,
        limit: h.limit.map(|n| n.min(u32::MAX as u64) as usize),
    };
    let page = tokio::task::spawn_blocking(move || reader.query(&q))
        .await
        .map_err(|e| ProtoError::new(ErrorCode::Unavailable, format!("history query: {e}")))?
        .map_err(|e| ProtoError::new(ErrorCode::Unavailable, format!("history: {e}")))?;
    let mut v = page.to_json();
    v["what"] = json!(h.what);
    Ok(v)
}
