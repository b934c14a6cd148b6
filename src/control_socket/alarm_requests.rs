//! The alarm requests: `ack-alarm`, `shelve-alarm`, `unshelve-alarm`, carried out on the shared
//! alarm model. Each returns its answer and the transitions it made, which the handler audits,
//! sends to subscribers and persists.

use serde_json::{Value, json};

use super::backend::Backend;
use super::line::Line;
use super::protocol::{
    AckAlarm, ErrorCode, MAX_SHELVE_MINUTES, ProtoError, ShelveAlarm, UnshelveAlarm,
};
use crate::alarm::{AlarmError, Transition};

fn refusal(e: AlarmError) -> ProtoError {
    let code = match e {
        AlarmError::Unknown(_) => ErrorCode::UnknownAlarm,
        AlarmError::NotRaised(_) => ErrorCode::NotRaised,
        AlarmError::NotShelved(_) => ErrorCode::NotShelved,
        AlarmError::NotZoned(_) => ErrorCode::BadArgument,
        AlarmError::ZoneOutOfRange { .. } => ErrorCode::OutOfRange,
    };
    ProtoError::new(code, e.to_string())
}

/// The operator's 1-based zone, 0-based.
fn zone(z: Option<u64>, zones: usize) -> Result<Option<u32>, ProtoError> {
    match z {
        None => Ok(None),
        Some(z) if z >= 1 && z <= zones as u64 => Ok(Some((z - 1) as u32)),
        Some(z) => Err(ProtoError::new(
            ErrorCode::OutOfRange,
            format!("zone: zone {z} is outside 1–{zones}"),
        )),
    }
}

/// `name` or `name zone n`, as the audit names an instance.
pub fn label(t: &Transition) -> String {
    match t.zone {
        None => t.def.name.to_string(),
        Some(z) => format!("{} zone {}", t.def.name, z + 1),
    }
}

fn instance(t: &Transition) -> Value {
    json!({"alarm": t.def.name, "zone": t.zone.map(|z| z + 1), "state": t.to.name()})
}

/// What a request answers, and the transitions it made.
pub type Done = (Value, Vec<Transition>);

pub fn ack<B: Backend>(l: &mut Line<B>, a: AckAlarm) -> Result<Done, ProtoError> {
    let z = zone(a.zone, l.zones)?;
    let at = l.now();
    let mut done = Vec::new();
    if a.alarm == "all" {
        if z.is_some() {
            return Err(ProtoError::new(
                ErrorCode::BadArgument,
                "zone: not with alarm \"all\"",
            ));
        }
        l.alarms.model.ack_all(at, |t| done.push(*t));
    } else {
        l.alarms
            .model
            .ack(&a.alarm, z, at, |t| done.push(*t))
            .map_err(refusal)?;
    }
    for t in &done {
        l.alarms.acknowledged(t.def.bit);
    }
    let mut names: Vec<&str> = done.iter().map(|t| t.def.name).collect();
    names.dedup();
    let instances: Vec<Value> = done.iter().map(instance).collect();
    Ok((json!({"acknowledged": names, "instances": instances}), done))
}

pub fn shelve<B: Backend>(l: &mut Line<B>, s: ShelveAlarm) -> Result<Done, ProtoError> {
    if !(1..=MAX_SHELVE_MINUTES).contains(&s.minutes) {
        return Err(ProtoError::new(
            ErrorCode::OutOfRange,
            format!("minutes: must be 1–{MAX_SHELVE_MINUTES}, got {}", s.minutes),
        ));
    }
    let z = zone(s.zone, l.zones)?;
    let at = l.now();
    let until = at.utc_ms + s.minutes * 60_000;
    let mut done = Vec::new();
    l.alarms
        .model
        .shelve(&s.alarm, z, until, at, |t| done.push(*t))
        .map_err(refusal)?;
    let instances: Vec<Value> = done.iter().map(instance).collect();
    Ok((json!({"shelved": instances, "until_unix_ms": until}), done))
}

pub fn unshelve<B: Backend>(l: &mut Line<B>, u: UnshelveAlarm) -> Result<Done, ProtoError> {
    let z = zone(u.zone, l.zones)?;
    let at = l.now();
    let mut done = Vec::new();
    l.alarms
        .model
        .unshelve(&u.alarm, z, at, |t| done.push(*t))
        .map_err(refusal)?;
    let instances: Vec<Value> = done.iter().map(instance).collect();
    Ok((json!({"unshelved": instances}), done))
}
