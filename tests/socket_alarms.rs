//! The alarm model through the socket: priority, state, zone and UTC in the views, zoned
//! instances, acknowledgement per zone, shelving with an expiry on the socket's wall clock.

mod socket_common;

use std::sync::Arc;

use filmcd::alarm;
use filmcd::clock::VirtualClock;
use serde_json::{Value, json};
use socket_common::{Harness, start_on_clock};

/// 2023-11-14T22:13:20Z, in ns.
const T0_NS: u64 = 1_700_000_000_000_000_000;
const T0_MS: u64 = T0_NS / 1_000_000;

fn start() -> (Harness, Arc<VirtualClock>) {
    let clock = Arc::new(VirtualClock::with_utc(0, T0_NS));
    (start_on_clock(clock.clone()), clock)
}

fn alarms(h: &Harness) -> Vec<Value> {
    h.ask(json!({"cmd": "alarms"})).unwrap()["alarms"]
        .as_array()
        .unwrap()
        .clone()
}

fn find<'a>(list: &'a [Value], name: &str, zone: Value) -> Option<&'a Value> {
    list.iter()
        .find(|a| a["alarm"] == name && a["zone"] == zone)
}

/// Waits until the socket's list holds the instance.
fn wait_listed(h: &Harness, name: &str, zone: Value) -> Value {
    for _ in 0..100 {
        if let Some(a) = find(&alarms(h), name, zone.clone()) {
            return a.clone();
        }
        h.settle();
    }
    panic!("{name} zone {zone} never listed");
}

#[test]
fn alarm_views_carry_priority_state_and_utc() {
    let (h, clock) = start();
    h.line.lock().unwrap().setpoints.stamp.alarms = alarm::SOLVER_FAILURE.bit;
    let a = wait_listed(&h, "solver-failure", Value::Null);
    assert_eq!(a["priority"], "medium");
    assert_eq!(a["state"], "unacknowledged");
    assert_eq!(a["first_raised_unix_ms"], T0_MS);
    assert_eq!(a["cleared_unix_ms"], Value::Null);
    clock.advance(5_000_000_000);
    h.line.lock().unwrap().setpoints.stamp.alarms = 0;
    h.settle();
    let a = wait_listed(&h, "solver-failure", Value::Null);
    assert_eq!(a["state"], "returned-unacknowledged");
    assert_eq!(a["active"], false);
    assert_eq!(a["cleared_unix_ms"], T0_MS + 5_000);
    assert!(a["cleared_cycle"].as_u64().unwrap() > a["first_raised_cycle"].as_u64().unwrap());
}

#[test]
fn zoned_alarm_is_acknowledged_per_zone() {
    let (h, _) = start();
    {
        let mut l = h.line.lock().unwrap();
        l.writer.available[6] = 0;
        l.writer.available[8] = 0;
    }
    wait_listed(&h, "zone-unavailable", json!(7));
    wait_listed(&h, "zone-unavailable", json!(9));
    let r = h
        .ask(json!({"cmd": "ack-alarm", "alarm": "zone-unavailable", "zone": 7}))
        .unwrap();
    assert_eq!(r["acknowledged"], json!(["zone-unavailable"]));
    assert_eq!(
        r["instances"],
        json!([{"alarm": "zone-unavailable", "zone": 7, "state": "acknowledged"}])
    );
    let s = h.ask(json!({"cmd": "status"})).unwrap();
    assert_eq!(s["unacknowledged_alarms"], json!(["zone-unavailable"]));
    let r = h
        .ask(json!({"cmd": "ack-alarm", "alarm": "zone-unavailable"}))
        .unwrap();
    assert_eq!(r["instances"][0]["zone"], 9);
    assert_eq!(
        h.ask(json!({"cmd": "ack-alarm", "alarm": "zone-unavailable", "zone": 50})),
        Err("out-of-range".into())
    );
    assert_eq!(
        h.ask(json!({"cmd": "ack-alarm", "alarm": "gauge-stale", "zone": 3})),
        Err("bad-argument".into())
    );
}

#[test]
fn shelved_zone_returns_when_its_time_is_up() {
    let (h, clock) = start();
    let mut sub = h.client();
    sub.request(&json!({"cmd": "subscribe"})).unwrap().unwrap();
    h.line.lock().unwrap().writer.available[6] = 0;
    wait_listed(&h, "zone-unavailable", json!(7));
    let r = h
        .ask(json!({"cmd": "shelve-alarm", "alarm": "zone-unavailable", "zone": 7, "minutes": 10}))
        .unwrap();
    assert_eq!(r["until_unix_ms"], T0_MS + 600_000);
    assert_eq!(r["shelved"][0]["state"], "shelved");
    let a = wait_listed(&h, "zone-unavailable", json!(7));
    assert_eq!(
        (a["state"].as_str(), a["shelved"].as_bool()),
        (Some("shelved"), Some(true))
    );
    assert_eq!(a["shelved_until_unix_ms"], T0_MS + 600_000);
    assert_eq!(
        h.ask(json!({"cmd": "ack-alarm", "alarm": "zone-unavailable", "zone": 7})),
        Err("not-raised".into()),
        "a shelved alarm awaits no acknowledgement"
    );
    clock.advance(599_000_000_000);
    h.settle();
    assert_eq!(
        wait_listed(&h, "zone-unavailable", json!(7))["state"],
        "shelved"
    );
    clock.advance(1_000_000_000);
    h.settle();
    assert_eq!(
        wait_listed(&h, "zone-unavailable", json!(7))["state"],
        "unacknowledged"
    );
    let mut states = Vec::new();
    while states.last().map(String::as_str) != Some("shelve-expired") {
        let ev = sub.read_line().unwrap();
        if ev["event"] == "alarm" && ev["zone"] == 7 {
            if ev["state"] == "shelved" {
                assert_eq!(ev["uid"], unsafe { libc::geteuid() });
            }
            states.push(ev["state"].as_str().unwrap().to_string());
        }
    }
    assert_eq!(states, ["raised", "shelved", "shelve-expired"]);
}

#[test]
fn unshelve_and_refusals() {
    let (h, _) = start();
    h.ask(json!({"cmd": "shelve-alarm", "alarm": "gauge-stale", "minutes": 5}))
        .unwrap();
    assert_eq!(
        wait_listed(&h, "gauge-stale", Value::Null)["state"],
        "shelved"
    );
    let r = h
        .ask(json!({"cmd": "unshelve-alarm", "alarm": "gauge-stale"}))
        .unwrap();
    assert_eq!(r["unshelved"][0]["state"], "normal");
    assert!(find(&alarms(&h), "gauge-stale", Value::Null).is_none());
    let refused = |req: Value| h.ask(req).unwrap_err();
    assert_eq!(
        refused(json!({"cmd": "unshelve-alarm", "alarm": "gauge-stale"})),
        "not-shelved"
    );
    for minutes in [0, 24 * 60 + 1] {
        assert_eq!(
            refused(json!({"cmd": "shelve-alarm", "alarm": "gauge-stale", "minutes": minutes})),
            "out-of-range"
        );
    }
    assert_eq!(
        refused(json!({"cmd": "shelve-alarm", "alarm": "fire", "minutes": 5})),
        "unknown-alarm"
    );
    assert_eq!(
        refused(json!({"cmd": "shelve-alarm", "alarm": "gauge-stale"})),
        "bad-argument"
    );
    assert_eq!(
        refused(
            json!({"cmd": "shelve-alarm", "alarm": "zone-unavailable", "zone": 0, "minutes": 5})
        ),
        "out-of-range"
    );
}
