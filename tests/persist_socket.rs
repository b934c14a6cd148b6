//! The socket thread persists operator state as it changes, and restores unacknowledged alarms.

mod socket_common;

use std::time::{Duration, Instant};

use filmcd::alarm;
use filmcd::config::writer::SetpointLimits;
use filmcd::persist;
use filmcd_core::control::ControllerKind;
use filmcd_core::zone::ZoneMode;
use serde_json::json;
use socket_common::{start_full, start_with};

fn wait_file(
    f: &std::path::Path,
    ok: impl Fn(&persist::PersistedState) -> bool,
) -> persist::PersistedState {
    let t = Instant::now();
    loop {
        if let Ok(Some(s)) = persist::load(f)
            && ok(&s)
        {
            return s;
        }
        assert!(
            t.elapsed() < Duration::from_secs(5),
            "persisted state never matched"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn zone_mode_setpoint_and_controller_changes_are_persisted() {
    let h = start_with(SetpointLimits::FULL, |_| {});
    let f = h.dir.join("state.json");
    h.ask(json!({"cmd": "set-zone-mode", "zones": 7, "mode": "manual"}))
        .unwrap();
    h.ask(json!({"cmd": "set-zone-setpoint", "zones": 7, "setpoint_pct": 48.5}))
        .unwrap();
    h.ask(json!({"cmd": "set-controller", "controller": "imc"}))
        .unwrap();
    let s = wait_file(&f, |s| {
        s.controller == ControllerKind::Imc && s.manual_pct[6] == 48.5
    });
    assert_eq!(s.line_id, "test-line");
    assert_eq!(s.zone_modes[6], ZoneMode::Manual);
    assert_eq!(s.zone_modes[5], ZoneMode::Auto);
    assert_eq!(
        s.sent_pct,
        h.line.lock().unwrap().writer.sent_pct[..49].to_vec()
    );
}

#[test]
fn nothing_persisted_before_the_writer_started() {
    let h = start_full(SetpointLimits::FULL, |_| {}, |l| l.writer.started = 0);
    let f = h.dir.join("state.json");
    h.settle();
    h.settle();
    assert!(
        !f.exists(),
        "a not-yet-started writer's zeros would replace the saved state"
    );
    h.line.lock().unwrap().writer.started = 1;
    wait_file(&f, |_| true);
}

#[test]
fn unacknowledged_alarm_survives_a_restart() {
    let dir = socket_common::temp_dir("restart");
    let f = dir.join("state.json");
    let fs = f.to_string_lossy().into_owned();
    {
        let fs = fs.clone();
        let h = start_with(SetpointLimits::FULL, move |r| r.persist_path = fs);
        h.line.lock().unwrap().writer.stamp.alarms = alarm::CAN_BUS_ERROR.bit;
        wait_file(&f, |s| {
            s.unacknowledged_alarms
                .iter()
                .any(|a| a.name == "can-bus-error")
        });
    }
    let h = start_with(SetpointLimits::FULL, move |r| r.persist_path = fs);
    let a = h.ask(json!({"cmd": "alarms"})).unwrap();
    assert_eq!(a["alarms"][0]["alarm"], "can-bus-error");
    assert_eq!(a["alarms"][0]["active"], false);
    h.ask(json!({"cmd": "ack-alarm", "alarm": "can-bus-error"}))
        .unwrap();
    wait_file(&f, |s| s.unacknowledged_alarms.is_empty());
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn shelve_survives_a_restart() {
    let dir = socket_common::temp_dir("restart-shelve");
    let f = dir.join("state.json");
    let fs = f.to_string_lossy().into_owned();
    let until = {
        let fs = fs.clone();
        let h = start_with(SetpointLimits::FULL, move |r| r.persist_path = fs);
        let r = h
            .ask(json!({"cmd": "shelve-alarm", "alarm": "zone-unavailable", "zone": 7, "minutes": 60}))
            .unwrap();
        let s = wait_file(&f, |s| !s.shelved_alarms.is_empty());
        assert_eq!(s.shelved_alarms[0].zone, Some(7));
        r["until_unix_ms"].clone()
    };
    let h = start_with(SetpointLimits::FULL, move |r| r.persist_path = fs);
    let a = h.ask(json!({"cmd": "alarms"})).unwrap();
    assert_eq!(a["alarms"][0]["alarm"], "zone-unavailable");
    assert_eq!(a["alarms"][0]["zone"], 7);
    assert_eq!(a["alarms"][0]["state"], "shelved");
    assert_eq!(a["alarms"][0]["shelved_until_unix_ms"], until);
    let _ = std::fs::remove_dir_all(dir);
}
