//! Read-only answers: the JSON shapes of `status`, `stats`, `zones`, `profile`, `alarms` and the
//! subscribers' traverse event, built from the latest payloads.

use filmcd_core::control::ControllerKind;
use filmcd_core::line_state::LineState;
use filmcd_core::wire::line_plc;
use filmcd_core::zone::ZoneState;
use serde_json::{Value, json};

use super::alarms::AlarmLog;
use super::backend::Snapshot;
use crate::alarm::{self, Instance, State, Transition};
use crate::config::recipe::Recipe;
use crate::config::writer::SetpointLimits;
use crate::ids::TaskId;
use crate::shm::{TimingSummary, ZONE_MANUAL};

fn controller_name(code: u8) -> Value {
    ControllerKind::from_code(code).map_or(Value::Null, |k| json!(k.name()))
}

fn alarm_names(bits: u64) -> Vec<&'static str> {
    alarm::names(bits).collect()
}

/// The line's overall state in one word, most severe first.
fn line_state(s: &Snapshot) -> &'static str {
    match (&s.writer, &s.stats) {
        (_, Some(st)) if st.safe_state == 1 => "safe-state",
        (None, _) => "no-data",
        (Some(w), _) if w.started == 0 => "starting",
        (Some(w), _) if w.holding == 1 => "holding",
        _ => "running",
    }
}

pub fn status(
    line_id: &str,
    zones: usize,
    s: &Snapshot,
    log: &AlarmLog,
    since_advance_ms: Option<u64>,
) -> Value {
    let (manual, auto) = match &s.writer {
        Some(w) => {
            let n = (w.zones as usize).min(zones);
            let m = w.mode[..n].iter().filter(|&&m| m == ZONE_MANUAL).count();
            (json!(m), json!(n - m))
        }
        None => (Value::Null, Value::Null),
    };
    json!({
        "line_id": line_id,
        "zones": zones,
        "state": line_state(s),
        "holding": s.writer.as_ref().map(|w| w.holding == 1),
        "manual_zones": manual,
        "auto_zones": auto,
        "controller": s.setpoints.as_ref().map_or(Value::Null, |p| controller_name(p.controller)),
        "controller_held": s.setpoints.as_ref().map(|p| p.held == 1),
        "controller_steps": s.setpoints.as_ref().map(|p| p.steps),
        // The controller model's prediction (null when not known), never a measurement.
        "predicted_2sigma_pct": s.setpoints.as_ref().map(|p| p.predicted_2sigma_pct),
        "cycle": s.cycle(),
        "ms_since_cycle_advanced": since_advance_ms,
        "last_traverse": s.profile.as_ref().map(|p| json!({
            "traverse": p.traverse, "profiles": p.profiles, "valid": p.valid == 1, "cycle": p.stamp.cycle,
            "completed_utc_ms": utc_ms(p.completed_utc_ns),
        })),
        "line": line_signals(s),
        "limits": s.writer.as_ref().map(|w| json!({"min_pct": w.limit_min_pct, "max_pct": w.limit_max_pct})),
        "alarms": alarm_names(s.alarm_bits()),
        "unacknowledged_alarms": log.unacknowledged_names(),
    })
}

/// The line's state and the PLC's signals (`[line_signals]`); null without them.
pub fn line_signals(s: &Snapshot) -> Value {
    let Some(w) = s.writer.as_deref().filter(|w| w.line_signals != 0) else {
        return Value::Null;
    };
    let known = |v: f64| (v >= 0.0).then_some(v);
    json!({
        "state": LineState::from_code(w.line_state).map(LineState::name),
        "running": w.line_bits & line_plc::RUNNING != 0,
        "sheet_break": w.line_bits & line_plc::SHEET_BREAK != 0,
        "gauge_on_sheet": w.line_bits & line_plc::GAUGE_ON_SHEET != 0,
        "speed_m_min": known(w.line_speed_m_min),
        "draw": known(w.line_draw),
        "grade_speed_m_min": known(w.line_grade_speed_m_min),
        "engage_traverses_counted": w.line_engage_count,
        "signal_age_cycles": (w.line_signal_age_cycles != u64::MAX).then_some(w.line_signal_age_cycles),
        "transitions": w.line_transitions,
        "frames": w.line_frames,
        "malformed_frames": w.line_malformed,
    })
}

fn timing(t: &TimingSummary) -> Value {
    json!({"samples": t.samples, "min_us": t.min_us, "mean_us": t.mean_us, "p99_us": t.p99_us, "max_us": t.max_us})
}

pub fn stats(s: &Snapshot) -> Option<Value> {
    let st = s.stats.as_deref()?;
    let tasks: Vec<Value> = TaskId::ALL
        .iter()
        .map(|t| {
            let x = &st.tasks[t.index()];
            json!({
                "task": t.name(), "runs": x.runs, "budget_overruns": x.budget_overruns,
                "start_latency": timing(&x.start_latency), "execution": timing(&x.execution),
            })
        })
        .collect();
    Some(json!({
        "cycle": st.stamp.cycle, "period_us": st.period_us, "cycles": st.cycles, "overruns": st.overruns,
        "consecutive_overruns": st.consecutive_overruns, "max_consecutive_overruns": st.max_consecutive_overruns,
        "safe_state": st.safe_state == 1,
        "cycle_start_latency": timing(&st.cycle_start_latency), "cycle_execution": timing(&st.cycle_execution),
        "tasks": tasks,
        "publish_errors": s.publish_errors().iter().map(|(t, n)| ((*t).to_string(), json!(n))).collect::<serde_json::Map<_, _>>(),
        "gauge": s.gauge.as_deref().map(|g| json!({
            "frames": g.frames, "malformed_frames": g.malformed_frames, "lost_frames": g.lost_frames,
            "late_frames": g.late_frames, "frame_seq_restarts": g.frame_seq_restarts,
            "foreign_frames": g.foreign_frames, "last_sample_cycle": g.last_sample_cycle,
        })),
    }))
}

pub fn zones(zones: usize, limits: SetpointLimits, s: &Snapshot) -> Option<Value> {
    let w = s.writer.as_deref()?;
    let n = (w.zones as usize).min(zones);
    let list: Vec<Value> = (0..n)
        .map(|i| {
            json!({
                "zone": i + 1,
                "mode": if w.mode[i] == ZONE_MANUAL { "manual" } else { "auto" },
                "manual_pct": w.manual_pct[i],
                "target_pct": s.setpoints.as_ref().map(|p| p.target_pct[i]),
                "sent_pct": w.sent_pct[i],
                "applied_pct": w.applied_pct[i],
                "available": w.available[i] == 1,
                "state": ZoneState::from_code(w.state[i]).map(ZoneState::name),
            })
        })
        .collect();
    Some(json!({
        "cycle": w.stamp.cycle, "holding": w.holding == 1,
        "limits": {"min_pct": limits.min_pct, "max_pct": limits.max_pct},
        "zones": list,
    }))
}

pub fn profile(s: &Snapshot) -> Option<Value> {
    let p = s.profile.as_deref()?;
    let lanes = (p.lanes as usize).min(p.lane_pct.len());
    let zones = (p.zones as usize).min(p.zone_pct.len());
    let st = &p.stats;
    Some(json!({
        "cycle": p.stamp.cycle, "traverse": p.traverse, "profiles": p.profiles, "valid": p.valid == 1,
        "completed_utc_ms": utc_ms(p.completed_utc_ns),
        "direction": if p.direction == 0 { "forward" } else { "reverse" },
        "left_edge_mm": p.left_edge_mm, "right_edge_mm": p.right_edge_mm,
        "stats": {
            "mean_um": st.mean_um, "raw_2sigma_pct": st.raw_2sigma_pct,
            "filtered_2sigma_pct": st.filtered_2sigma_pct, "range_pct": st.range_pct,
            "block_traverses": st.block_traverses, "total_2sigma_pct": st.total_2sigma_pct,
            "md_2sigma_pct": st.md_2sigma_pct, "cd_2sigma_pct": st.cd_2sigma_pct,
            "residual_2sigma_pct": st.residual_2sigma_pct,
        },
        "lane_pct": &p.lane_pct[..lanes],
        "lane_valid": p.lane_valid[..lanes].iter().map(|&v| v == 1).collect::<Vec<_>>(),
        "zone_pct": &p.zone_pct[..zones],
    }))
}

/// A traverse's UTC in ms, `null` before the first traverse.
fn utc_ms(ns: u64) -> Value {
    if ns == 0 {
        Value::Null
    } else {
        json!(ns / 1_000_000)
    }
}

/// 1-based as operators name zones; `null` for a line-wide alarm.
fn zone(z: Option<u32>) -> Value {
    z.map_or(Value::Null, |z| json!(z + 1))
}

fn instance(i: &Instance) -> Value {
    json!({
        "alarm": i.def.name, "zone": zone(i.zone), "priority": i.def.priority.name(),
        "state": i.state.name(), "active": i.active, "acknowledged": i.state == State::Acknowledged,
        "suppressed": i.state == State::Suppressed, "shelved": i.state == State::Shelved,
        "shelved_until_unix_ms": i.shelved_until_utc_ms,
        "first_raised_cycle": i.first_raised.map(|a| a.cycle), "first_raised_unix_ms": i.first_raised.map(|a| a.utc_ms),
        "cleared_cycle": i.cleared.map(|c| c.cycle), "cleared_unix_ms": i.cleared.map(|c| c.utc_ms),
    })
}

/// Every instance that is not normal, in definition then zone order.
pub fn alarms(log: &AlarmLog, snap: &Snapshot) -> Value {
    let list: Vec<Value> = log
        .model
        .logged()
        .map(|i| {
            let mut v = instance(i);
            fault_values(&mut v, i, snap);
            emergency_values(&mut v, i, snap);
            readback_values(&mut v, i, snap);
            if i.def.name == "can-bus-off"
                && let Some(w) = snap.writer.as_deref()
                && let Some(state) = filmcd_core::wire::can::ControllerState::from_code(w.bus_state)
            {
                v["bus_state"] = json!(state.name());
            }
            if i.def.name == "picketing"
                && let Some(s) = snap.setpoints.as_deref()
                && s.picketing != 0
            {
                v["first_zone"] = json!(s.picket_first_zone + 1);
                v["last_zone"] = json!(s.picket_last_zone + 1);
                v["amplitude_pct"] = json!(s.picket_amplitude_pct);
            }
            if i.def.name == "mapping-misaligned"
                && let Some(s) = snap.setpoints.as_deref()
            {
                v["shift_lanes"] = json!(s.map_shift_lanes);
                v["std_error_lanes"] = json!(s.map_shift_std_error_lanes);
            }
            v
        })
        .collect();
    json!({ "alarms": list })
}

/// A fault monitor alarm carries its generator's latest residual and threshold.
fn fault_values(v: &mut Value, i: &Instance, snap: &Snapshot) {
    let Some(f) = snap.fdd.as_deref() else {
        return;
    };
    let r = match (i.def.name, i.zone) {
        ("gauge-fault", None) => f.gauge,
        ("actuator-fault", Some(z)) => match f.bolts.get(z as usize) {
            Some(r) => *r,
            None => return,
        },
        _ => return,
    };
    v["residual"] = json!(r.value);
    v["threshold"] = json!({"centre": r.centre, "limit": r.limit});
    v["ratio"] = json!(r.ratio);
}

/// A `heater-emcy` alarm carries the emergency its zone's node reported (while it stands).
fn emergency_values(v: &mut Value, i: &Instance, snap: &Snapshot) {
    let (Some(w), "heater-emcy", Some(z)) = (snap.writer.as_deref(), i.def.name, i.zone) else {
        return;
    };
    let (Some(&code), Some(&register)) =
        (w.emcy_code.get(z as usize), w.emcy_register.get(z as usize))
    else {
        return;
    };
    if code == 0 {
        return;
    }
    let code = filmcd_core::wire::diebolt::EmcyCode(code);
    v["error_code"] = json!(format!("{:#06X}", code.0));
    v["error_register"] = json!(register);
    v["error"] = json!(code.meaning());
}

/// A device diagnostic alarm carries what its heater was sent and what it reports.
fn readback_values(v: &mut Value, i: &Instance, snap: &Snapshot) {
    let (Some(w), Some(z)) = (snap.writer.as_deref(), i.zone) else {
        return;
    };
    let z = z as usize;
    if !matches!(i.def.name, "actuator-readback" | "actuator-saturated") || z >= w.zones as usize {
        return;
    }
    // −1: nothing heard yet.
    let heard = |x: f64| if x >= 0.0 { json!(x) } else { Value::Null };
    v["sent_pct"] = json!(w.sent_pct[z]);
    v["applied_pct"] = heard(w.applied_pct[z]);
    v["output_pct"] = heard(w.output_pct[z]);
    v["status_faults"] = json!(w.status_faults[z]);
}

/// The fault monitor's recent evaluations (oldest first): per traverse the diagnosis and every
/// generator's residual, threshold and ratio.
/// One evaluation of the fault monitor as the `fdd` request returns it.
#[derive(Debug, Clone)]
pub struct FddEvaluation {
    pub evaluations: u64,
    pub traverse: u64,
    pub cycle: u64,
    pub ready: bool,
    /// `Some(None)`: the gauge; `Some(Some(zone))`: that zone's bolt (0-based).
    pub diagnosis: Option<Option<u32>>,
    pub gauge: crate::shm::ShmResidual,
    pub bolts: Vec<crate::shm::ShmResidual>,
}

pub fn fdd(history: &std::collections::VecDeque<FddEvaluation>) -> Value {
    let res = |r: &crate::shm::ShmResidual| json!({"residual": r.value, "centre": r.centre, "limit": r.limit, "ratio": r.ratio});
    let list: Vec<Value> = history
        .iter()
        .map(|e| {
            let diagnosis = match e.diagnosis {
                None => Value::Null,
                Some(None) => json!({"alarm": "gauge-fault", "zone": Value::Null}),
                Some(Some(z)) => json!({"alarm": "actuator-fault", "zone": z + 1}),
            };
            json!({
                "evaluation": e.evaluations, "traverse": e.traverse, "cycle": e.cycle,
                "ready": e.ready, "diagnosis": diagnosis, "gauge": res(&e.gauge),
                "bolts": e.bolts.iter().map(res).collect::<Vec<_>>(),
            })
        })
        .collect();
    json!({ "evaluations": list })
}

/// The subscribers' event for one alarm transition; `state` names what happened (raised,
/// cleared, acknowledged, suppressed, unsuppressed, shelved, unshelved, shelve-expired).
pub fn alarm_event(t: &Transition, uid: Option<u32>) -> Value {
    let mut v = json!({
        "event": "alarm", "alarm": t.def.name, "zone": zone(t.zone), "priority": t.def.priority.name(),
        "state": t.cause.name(), "alarm_state": t.to.name(), "cycle": t.at.cycle, "utc_ms": t.at.utc_ms,
    });
    if let Some(uid) = uid {
        v["uid"] = json!(uid);
    }
    v
}

/// The subscribers' summary of a new traverse.
pub fn traverse_event(s: &Snapshot) -> Value {
    let Some(p) = s.profile.as_deref() else {
        return Value::Null;
    };
    json!({
        "event": "traverse", "cycle": p.stamp.cycle, "traverse": p.traverse, "profiles": p.profiles,
        "completed_utc_ms": utc_ms(p.completed_utc_ns),
        "valid": p.valid == 1, "mean_um": p.stats.mean_um, "raw_2sigma_pct": p.stats.raw_2sigma_pct,
        "filtered_2sigma_pct": p.stats.filtered_2sigma_pct, "range_pct": p.stats.range_pct,
        "controller": s.setpoints.as_ref().map_or(Value::Null, |x| controller_name(x.controller)),
        "held": s.setpoints.as_ref().map(|x| x.held == 1),
        "predicted_2sigma_pct": s.setpoints.as_ref().map(|x| x.predicted_2sigma_pct),
        "alarms": alarm_names(s.alarm_bits()),
    })
}

/// The name of the recipe the writer has loaded, if any.
pub fn loaded_recipe<'a>(recipes: &'a [Recipe], s: &Snapshot) -> Option<&'a str> {
    let w = s.writer.as_deref()?;
    recipes
        .get(usize::from(w.recipe).checked_sub(1)?)
        .map(|r| r.name.as_str())
}

fn recipe_summary(r: &Recipe) -> Value {
    json!({
        "name": r.name, "description": r.description,
        "controller": r.controller.map(|k| k.name()),
        "setpoint_min_pct": r.limits.min_pct, "setpoint_max_pct": r.limits.max_pct,
        "target": if r.flat() { "flat" } else { "shaped" },
        "line_speed_m_min": r.line_speed_m_min,
    })
}

/// `recipes`: the line's recipes and the one in force.
pub fn recipes(list: &[Recipe], s: &Snapshot) -> Value {
    json!({
        "loaded": loaded_recipe(list, s),
        "recipes": list.iter().map(recipe_summary).collect::<Vec<_>>(),
    })
}

/// `recipe`: one recipe with its target profile and what its controllers run on (`null` where
/// the line's config stands).
pub fn recipe(r: &Recipe) -> Value {
    let mut v = recipe_summary(r);
    v["file"] = json!(r.file.display().to_string());
    v["target_pct"] = json!(r.target_pct);
    let c = &r.controllers;
    v["controllers"] = json!({
        "model": c.model.as_ref().map(|m| json!({
            "kp": m.kp, "sigma2": m.sigma2, "alpha": m.alpha, "delay": m.delay,
            "zone_centre_lanes": m.zone_centres,
        })),
        "industrial": c.industrial.map(|t| json!({
            "k": t.k, "beta": t.beta, "gamma": t.gamma, "mu": t.mu,
        })),
        "imc": c.imc.map(|t| json!({
            "max_move_pct": t.max_move_pct, "filter_beta": t.filter_beta,
        })),
        "operating_mean_pct": c.operating_mean_pct,
        "schedule_speeds_m_min": c.schedule.as_ref().map(|s| {
            s.points().iter().map(|p| p.speed_m_min).collect::<Vec<_>>()
        }),
    });
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::recipe::GradeControllers;

    #[test]
    fn a_recipe_shows_its_grades_model_and_mean_and_null_for_the_lines() {
        let r = Recipe {
            name: "sc2".into(),
            description: String::new(),
            file: "sc2.toml".into(),
            controller: None,
            limits: SetpointLimits::new("x", 10.0, 90.0).unwrap(),
            target_pct: vec![0.0; 245],
            controllers: GradeControllers {
                model: Some(filmcd_core::control::ControlModel::thesis_49(0.7, 6)),
                operating_mean_pct: Some(45.0),
                ..GradeControllers::default()
            },
            line_speed_m_min: Some(47.4),
        };
        let v = recipe(&r);
        let c = &v["controllers"];
        assert_eq!(
            (c["model"]["delay"].as_u64(), c["model"]["alpha"].as_f64()),
            (Some(6), Some(0.7))
        );
        assert_eq!(c["operating_mean_pct"], json!(45.0));
        assert!(
            c["industrial"].is_null() && c["imc"].is_null() && c["schedule_speeds_m_min"].is_null()
        );
    }
}
