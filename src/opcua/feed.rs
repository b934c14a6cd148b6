//! The server's one task on the line: at every event of the control socket (each traverse, each
//! alarm transition) and after each applied write, take the socket's snapshot and alarm list,
//! set every variable (subscriptions see the changes), and send an event for every alarm that
//! became active or stopped being so since the last look. A look every second besides catches
//! what a look at an event can miss: an alarm the socket's view did not have yet when its event
//! came, a snapshot the busy socket could not give — once the plant stops, no traverse brings
//! another look.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use serde_json::Value as Json;
use tokio::sync::Notify;
use tokio::sync::broadcast::error::RecvError;
use ua::nodes::{BaseEventType, Event};
use ua::server::SubscriptionCache;
use ua::types::{ByteString, DateTime, NodeId, ObjectTypeId, UAString};

use super::Health;
use super::manager::LineNodeManager;
use super::space::LineSpace;
use crate::control_socket::Gateway;

/// How often the counters go to the socket (`filmcdctl status`, `services.opcua`).
const REPORT_EVERY: Duration = Duration::from_millis(500);
/// The longest between two looks.
const LOOK_EVERY: Duration = Duration::from_secs(1);

/// An alarm instance: its name and 1-based zone.
type Key = (String, Option<u64>);

/// Severity 1–1000 (OPC UA Part 5) for the alarm model's priorities.
fn severity(priority: &str) -> u16 {
    match priority {
        "critical" => 900,
        "high" => 700,
        "medium" => 500,
        _ => 300,
    }
}

/// The alarms an operator sees as active (raised and annunciated, acknowledged or not), from
/// the socket's `alarms` view, with their priorities.
pub fn active(view: &Json) -> BTreeMap<Key, String> {
    view["alarms"]
        .as_array()
        .map_or(&[][..], |v| v.as_slice())
        .iter()
        .filter(|a| matches!(a["state"].as_str(), Some("unacknowledged" | "acknowledged")))
        .filter_map(|a| {
            let name = a["alarm"].as_str()?.to_string();
            let prio = a["priority"].as_str().unwrap_or("low").to_string();
            Some(((name, a["zone"].as_u64()), prio))
        })
        .collect()
}

/// One event per alarm that came or went between `before` and `now`: raised first, then
/// cleared, each in name and zone order.
pub fn transitions<'a>(
    before: &'a BTreeMap<Key, String>,
    now: &'a BTreeMap<Key, String>,
) -> impl Iterator<Item = (&'a Key, &'a str, &'static str)> {
    let raised = now
        .iter()
        .filter(|(k, _)| !before.contains_key(*k))
        .map(|(k, p)| (k, p.as_str(), "raised"));
    let cleared = before
        .iter()
        .filter(|(k, _)| !now.contains_key(*k))
        .map(|(k, p)| (k, p.as_str(), "cleared"));
    raised.chain(cleared)
}

struct Events {
    seq: u64,
    start: u64,
}

impl Events {
    fn event(&mut self, space: &LineSpace, key: &Key, priority: &str, what: &str) -> BaseEventType {
        self.seq += 1;
        let mut id = Vec::with_capacity(16);
        id.extend_from_slice(&self.start.to_be_bytes());
        id.extend_from_slice(&self.seq.to_be_bytes());
        let (name, zone) = key;
        let zoned = zone.and_then(|z| space.zones.get((z as usize).checked_sub(1)?));
        let source: NodeId = zoned.map_or_else(|| space.line.clone(), |z| z.object.clone());
        let message = match zone {
            Some(z) => format!("{name} {what}: zone {z}, priority {priority}"),
            None => format!("{name} {what}: priority {priority}"),
        };
        let mut e =
            BaseEventType::new_now(ObjectTypeId::BaseEventType, ByteString::from(id), message)
                .set_source_node(source)
                .set_source_name(UAString::from(name.as_str()));
        e.severity = severity(priority);
        e
    }
}

pub async fn run(
    gw: Gateway,
    manager: Arc<LineNodeManager>,
    subscriptions: Arc<SubscriptionCache>,
    refresh: Arc<Notify>,
    health: Arc<Health>,
) {
    let space = manager.inner().space.clone();
    let mut events = gw.events();
    let mut report = tokio::time::interval(REPORT_EVERY);
    let mut look = tokio::time::interval(LOOK_EVERY);
    look.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut alarms = BTreeMap::new();
    let mut ev = Events {
        seq: 0,
        start: DateTime::now().ticks() as u64,
    };
    // A first look at once: values and standing alarms before the first traverse.
    refresh.notify_one();
    loop {
        tokio::select! {
            e = events.recv() => match e {
                Ok(_) => {}
                Err(RecvError::Lagged(n)) => {
                    health.missed.fetch_add(n, Ordering::Relaxed);
                }
                Err(RecvError::Closed) => return,
            },
            _ = refresh.notified() => {}
            _ = look.tick() => {}
            _ = report.tick() => {
                gw.report(health.report());
                continue;
            }
        }
        look.reset();
        let Ok((snap, view)) = gw.snapshot().await else {
            health.missed.fetch_add(1, Ordering::Relaxed);
            continue;
        };
        let (ids, values): (Vec<NodeId>, Vec<_>) = space.values(&snap).into_iter().unzip();
        if let Err(s) = manager.set_values(
            &subscriptions,
            ids.iter().zip(values).map(|(id, v)| (id, None, v)),
        ) {
            tracing::warn!(status = %s, "opcua: values not set");
        }
        let now = active(&view);
        let out: Vec<BaseEventType> = transitions(&alarms, &now)
            .map(|(k, p, what)| ev.event(&space, k, p, what))
            .collect();
        if !out.is_empty() {
            subscriptions.notify_events(out.iter().map(|e| (e as &dyn Event, &space.line)));
            health.events.fetch_add(out.len() as u64, Ordering::Relaxed);
        }
        alarms = now;
        health.updates.fetch_add(1, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn alarms_that_come_and_go_are_events_once() {
        let v1 = json!({"alarms": [
            {"alarm": "gauge-stale", "zone": null, "priority": "high", "state": "unacknowledged"},
            {"alarm": "heater-emcy", "zone": 7, "priority": "medium", "state": "acknowledged"},
            {"alarm": "no-new-traverse", "zone": null, "priority": "low", "state": "shelved"},
        ]});
        let v2 = json!({"alarms": [
            {"alarm": "heater-emcy", "zone": 7, "priority": "medium", "state": "acknowledged"},
            {"alarm": "gauge-stale", "zone": null, "priority": "high", "state": "returned-unacknowledged"},
        ]});
        let none = BTreeMap::new();
        let a1 = active(&v1);
        let first: Vec<_> = transitions(&none, &a1)
            .map(|(k, p, w)| (k.0.clone(), k.1, p.to_string(), w))
            .collect();
        assert_eq!(
            first,
            vec![
                ("gauge-stale".into(), None, "high".into(), "raised"),
                ("heater-emcy".into(), Some(7), "medium".into(), "raised"),
            ]
        );
        let a2 = active(&v2);
        let second: Vec<_> = transitions(&a1, &a2)
            .map(|(k, _, w)| (k.0.clone(), w))
            .collect();
        assert_eq!(second, vec![("gauge-stale".to_string(), "cleared")]);
        assert_eq!(transitions(&a2, &a2).count(), 0);
        assert_eq!(severity("critical"), 900);
    }
}
