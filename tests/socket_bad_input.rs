//! Every kind of bad request gets an error with a stable code and changes nothing.

mod socket_common;

use filmcd::config::writer::SetpointLimits;
use serde_json::{Value, json};
use socket_common::{Harness, start, start_with};

/// Sends `raw` as one line; returns the error code and checks nothing was sent to the line.
fn refused_raw(h: &Harness, raw: &[u8]) -> String {
    let before = h.line.lock().unwrap().writer.mode;
    let mut c = h.client();
    let mut line = raw.to_vec();
    line.push(b'\n');
    // An oversized request may be cut off by the server closing; the answer is still queued.
    let _ = c.send_raw(&line);
    let v = c.read_line().unwrap();
    assert_eq!(v["ok"], false, "{v}");
    assert!(
        v["error"]["message"]
            .as_str()
            .is_some_and(|m| !m.is_empty())
    );
    assert!(h.sent().is_empty(), "a refused request sent a command");
    assert_eq!(h.line.lock().unwrap().writer.mode, before);
    v["error"]["code"].as_str().unwrap().to_string()
}

fn refused(h: &Harness, req: Value) -> String {
    refused_raw(h, req.to_string().as_bytes())
}

#[test]
fn malformed_json_refused() {
    let h = start();
    assert_eq!(refused_raw(&h, b"{\"cmd\": \"status\""), "malformed-json");
    assert_eq!(refused_raw(&h, b"\xff\xfe"), "malformed-json");
}

#[test]
fn non_object_and_missing_cmd_refused() {
    let h = start();
    assert_eq!(refused_raw(&h, b"[1,2]"), "bad-request");
    assert_eq!(refused(&h, json!({"zones": 3})), "bad-request");
    assert_eq!(refused(&h, json!({"cmd": 7})), "bad-request");
}

#[test]
fn unknown_command_refused() {
    let h = start();
    assert_eq!(refused(&h, json!({"cmd": "reboot"})), "unknown-command");
}

#[test]
fn unknown_or_missing_argument_refused() {
    let h = start();
    assert_eq!(
        refused(
            &h,
            json!({"cmd": "set-zone-mode", "zones": 3, "mode": "manual", "force": true})
        ),
        "bad-argument"
    );
    assert_eq!(
        refused(&h, json!({"cmd": "set-zone-mode", "zones": 3})),
        "bad-argument"
    );
    assert_eq!(
        refused(
            &h,
            json!({"cmd": "set-zone-mode", "zones": 3, "mode": "half"})
        ),
        "bad-argument"
    );
    assert_eq!(
        refused(&h, json!({"cmd": "status", "verbose": true})),
        "bad-argument"
    );
    assert_eq!(
        refused(&h, json!({"cmd": "set-controller", "controller": "pid"})),
        "bad-argument"
    );
    assert_eq!(
        refused(
            &h,
            json!({"cmd": "set-zone-mode", "zones": "3..9", "mode": "auto"})
        ),
        "bad-argument"
    );
}

#[test]
fn zone_outside_line_refused() {
    let h = start();
    assert_eq!(
        refused(
            &h,
            json!({"cmd": "set-zone-mode", "zones": 0, "mode": "manual"})
        ),
        "out-of-range"
    );
    assert_eq!(
        refused(
            &h,
            json!({"cmd": "set-zone-mode", "zones": 50, "mode": "manual"})
        ),
        "out-of-range"
    );
    assert_eq!(
        refused(
            &h,
            json!({"cmd": "set-zone-mode", "zones": "45-52", "mode": "manual"})
        ),
        "out-of-range"
    );
    assert_eq!(
        refused(
            &h,
            json!({"cmd": "set-zone-mode", "zones": -3, "mode": "manual"})
        ),
        "bad-argument"
    );
}

/// Puts zone 7 in manual and forgets that command, so later checks see only what follows.
fn manual_seven(h: &Harness) {
    h.ask(json!({"cmd": "set-zone-mode", "zones": 7, "mode": "manual"}))
        .unwrap();
    h.line.lock().unwrap().sent.clear();
}

#[test]
fn setpoint_outside_0_100_refused() {
    let h = start();
    manual_seven(&h);
    let before = h.line.lock().unwrap().writer.manual_pct[6];
    assert_eq!(
        refused(
            &h,
            json!({"cmd": "set-zone-setpoint", "zones": 7, "setpoint_pct": 100.5})
        ),
        "out-of-range"
    );
    assert_eq!(
        refused(
            &h,
            json!({"cmd": "set-zone-setpoint", "zones": 7, "setpoint_pct": -1})
        ),
        "out-of-range"
    );
    assert_eq!(h.line.lock().unwrap().writer.manual_pct[6], before);
}

#[test]
fn setpoint_outside_configured_limits_refused() {
    let h = start_with(SetpointLimits::new("t", 10.0, 90.0).unwrap(), |_| {});
    manual_seven(&h);
    assert_eq!(
        refused(
            &h,
            json!({"cmd": "set-zone-setpoint", "zones": 7, "setpoint_pct": 95.0})
        ),
        "out-of-range"
    );
    assert_eq!(
        refused(
            &h,
            json!({"cmd": "set-zone-setpoint", "zones": 7, "setpoint_pct": 5.0})
        ),
        "out-of-range"
    );
    h.ask(json!({"cmd": "set-zone-setpoint", "zones": 7, "setpoint_pct": 90.0}))
        .unwrap();
}

#[test]
fn non_finite_setpoint_refused() {
    let h = start();
    manual_seven(&h);
    // JSON has no NaN or infinity: the literal, an overflowing number and a string all fail.
    assert_eq!(
        refused_raw(
            &h,
            br#"{"cmd":"set-zone-setpoint","zones":7,"setpoint_pct":NaN}"#
        ),
        "malformed-json"
    );
    assert_eq!(
        refused_raw(
            &h,
            br#"{"cmd":"set-zone-setpoint","zones":7,"setpoint_pct":1e999}"#
        ),
        "malformed-json"
    );
    assert_eq!(
        refused(
            &h,
            json!({"cmd": "set-zone-setpoint", "zones": 7, "setpoint_pct": "NaN"})
        ),
        "bad-argument"
    );
    assert_eq!(
        refused(
            &h,
            json!({"cmd": "set-zone-setpoint", "zones": 7, "setpoint_pct": null})
        ),
        "bad-argument"
    );
}

#[test]
fn setpoint_on_auto_zone_refused() {
    let h = start();
    manual_seven(&h);
    // One auto zone in the range refuses the whole request.
    assert_eq!(
        refused(
            &h,
            json!({"cmd": "set-zone-setpoint", "zones": "6-7", "setpoint_pct": 50})
        ),
        "not-manual"
    );
    assert_eq!(
        refused(
            &h,
            json!({"cmd": "set-zone-setpoint", "zones": 8, "setpoint_pct": 50})
        ),
        "not-manual"
    );
}

#[test]
fn unknown_alarm_ack_refused() {
    let h = start();
    assert_eq!(
        refused(&h, json!({"cmd": "ack-alarm", "alarm": "fire"})),
        "unknown-alarm"
    );
    assert_eq!(
        refused(&h, json!({"cmd": "ack-alarm", "alarm": "gauge-stale"})),
        "not-raised"
    );
}

#[test]
fn request_over_64_kib_refused_and_connection_closed() {
    let h = start();
    let mut big = br#"{"cmd":"status","pad":""#.to_vec();
    big.resize(64 * 1024 + 10, b'x');
    big.extend_from_slice(b"\"}");
    assert_eq!(refused_raw(&h, &big), "request-too-large");
    // A request just under the limit is read (and refused for its unknown key, not its size).
    let mut ok = br#"{"cmd":"status","pad":""#.to_vec();
    ok.resize(60 * 1024, b'x');
    ok.extend_from_slice(b"\"}");
    assert_eq!(refused_raw(&h, &ok), "bad-argument");
}

#[test]
fn connection_limit_refuses_extra_clients() {
    // The test's own uid is an engineer, so reserved slots do not change its limit.
    let h = start_with(SetpointLimits::FULL, |r| {
        r.max_connections = 2;
        r.reserved_operator_connections = 0;
        r.reserved_engineer_connections = 0;
    });
    let mut a = h.client();
    let mut b = h.client();
    a.request(&json!({"cmd": "status"})).unwrap().unwrap();
    b.request(&json!({"cmd": "status"})).unwrap().unwrap();
    let mut c = h.client();
    let v = c.read_line().unwrap();
    assert_eq!(v["error"]["code"], "too-many-connections");
    drop(a);
    // The slot frees once the server sees the close.
    let t = std::time::Instant::now();
    loop {
        let mut d = h.client();
        if d.request(&json!({"cmd": "status"})).unwrap().is_ok() {
            break;
        }
        assert!(
            t.elapsed() < std::time::Duration::from_secs(5),
            "slot never freed"
        );
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}

#[test]
fn idle_connection_closed_after_timeout() {
    let h = start_with(SetpointLimits::FULL, |r| r.idle_timeout_s = 0.1);
    let mut c = h.client();
    let v = c.read_line().unwrap();
    assert_eq!(v["error"]["code"], "idle-timeout");
    assert!(c.read_line().is_err(), "connection should be closed");
}
