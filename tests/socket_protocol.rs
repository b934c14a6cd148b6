//! Round trips of every control-socket command against the fake line.

mod socket_common;

use filmcd::alarm;
use filmcd::shm::{Command, ZONE_MANUAL};
use serde_json::json;
use socket_common::{ZONES, start};

#[test]
fn status_reports_line_state_controller_cycle_traverse_and_alarms() {
    let h = start();
    h.line.lock().unwrap().writer.stamp.alarms = alarm::GAUGE_STALE.bit;
    h.settle();
    let s = h.ask(json!({"cmd": "status"})).unwrap();
    assert_eq!(s["line_id"], "test-line");
    assert_eq!(s["zones"], ZONES);
    assert_eq!(s["state"], "running");
    assert_eq!(s["controller"], "industrial");
    assert_eq!(s["auto_zones"], ZONES);
    assert!(s["cycle"].as_u64().unwrap() > 1);
    assert_eq!(s["last_traverse"]["traverse"], 1);
    assert_eq!(s["alarms"], json!(["gauge-stale"]));
    assert_eq!(s["unacknowledged_alarms"], json!(["gauge-stale"]));
}

#[test]
fn request_id_is_echoed() {
    let h = start();
    let mut c = h.client();
    c.send_raw(b"{\"cmd\":\"status\",\"id\":\"abc-1\"}\n")
        .unwrap();
    let v = c.read_line().unwrap();
    assert_eq!(v["id"], "abc-1");
    assert_eq!(v["ok"], true);
}

#[test]
fn stats_lists_every_task_by_name() {
    let h = start();
    h.line.lock().unwrap().stats.tasks[2].runs = 77;
    h.settle();
    let s = h.ask(json!({"cmd": "stats"})).unwrap();
    let names: Vec<_> = s["tasks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["task"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(
        names,
        ["gauge-ingest", "lane-map", "control", "bolt-writer"]
    );
    assert_eq!(s["tasks"][2]["runs"], 77);
    assert_eq!(s["period_us"], 10_000.0);
}

#[test]
fn zones_are_numbered_from_one_with_limits() {
    let h = start();
    let z = h.ask(json!({"cmd": "zones"})).unwrap();
    let list = z["zones"].as_array().unwrap();
    assert_eq!(list.len(), ZONES);
    assert_eq!(list[0]["zone"], 1);
    assert_eq!(list[48]["zone"], 49);
    assert_eq!(list[6]["mode"], "auto");
    assert_eq!(
        list[6]["sent_pct"],
        h.line.lock().unwrap().writer.sent_pct[6]
    );
    assert_eq!(z["limits"]["max_pct"], 100.0);
}

#[test]
fn set_zone_mode_one_zone_is_zero_based_on_shm_and_names_the_cycle() {
    let h = start();
    let r = h
        .ask(json!({"cmd": "set-zone-mode", "zones": 7, "mode": "manual"}))
        .unwrap();
    let sent = h.sent();
    assert_eq!(sent.len(), 1);
    assert_eq!(
        (sent[0].kind, sent[0].zone_first, sent[0].zone_last),
        (Command::SET_MANUAL, 6, 6)
    );
    let l = h.line.lock().unwrap();
    assert_eq!(l.writer.mode[6], ZONE_MANUAL);
    assert_eq!(l.writer.mode[5], 0);
    assert_eq!(r["applied"][0]["zones"], "7");
    assert_eq!(r["applied"][0]["cycle"], l.writer.last_command_cycle);
}

#[test]
fn set_zone_mode_range_and_list_fold_into_ranges() {
    let h = start();
    h.ask(json!({"cmd": "set-zone-mode", "zones": "3-9", "mode": "manual"}))
        .unwrap();
    h.ask(json!({"cmd": "set-zone-mode", "zones": [1, 2, 5, 30], "mode": "auto"}))
        .unwrap();
    let s: Vec<_> = h
        .sent()
        .iter()
        .map(|c| (c.kind, c.zone_first, c.zone_last))
        .collect();
    assert_eq!(
        s,
        [
            (Command::SET_MANUAL, 2, 8),
            (Command::SET_AUTO, 0, 1),
            (Command::SET_AUTO, 4, 4),
            (Command::SET_AUTO, 29, 29)
        ]
    );
    let l = h.line.lock().unwrap();
    let manual: Vec<usize> = (0..ZONES)
        .filter(|&z| l.writer.mode[z] == ZONE_MANUAL)
        .collect();
    assert_eq!(manual, [2, 3, 5, 6, 7, 8]);
}

#[test]
fn set_zone_setpoint_on_manual_zone_reaches_the_writer() {
    let h = start();
    h.ask(json!({"cmd": "set-zone-mode", "zones": 7, "mode": "manual"}))
        .unwrap();
    let r = h
        .ask(json!({"cmd": "set-zone-setpoint", "zones": 7, "setpoint_pct": 48.5}))
        .unwrap();
    assert_eq!(h.line.lock().unwrap().writer.manual_pct[6], 48.5);
    assert!(r["applied"][0]["cycle"].as_u64().unwrap() > 0);
    let z = h.ask(json!({"cmd": "zones"})).unwrap();
    assert_eq!(z["zones"][6]["manual_pct"], 48.5);
    assert_eq!(z["zones"][6]["mode"], "manual");
}

#[test]
fn set_controller_imc_switches_the_control_task() {
    let h = start();
    let r = h
        .ask(json!({"cmd": "set-controller", "controller": "imc"}))
        .unwrap();
    assert_eq!(r["controller"], "imc");
    let c = h.sent()[0];
    assert_eq!((c.kind, c.value), (Command::SET_CONTROLLER, 1.0));
    h.settle();
    assert_eq!(
        h.ask(json!({"cmd": "status"})).unwrap()["controller"],
        "imc"
    );
}

#[test]
fn hold_then_resume() {
    let h = start();
    h.ask(json!({"cmd": "hold"})).unwrap();
    assert_eq!(h.line.lock().unwrap().writer.holding, 1);
    h.settle();
    assert_eq!(h.ask(json!({"cmd": "status"})).unwrap()["state"], "holding");
    h.ask(json!({"cmd": "resume"})).unwrap();
    assert_eq!(h.line.lock().unwrap().writer.holding, 0);
    let kinds: Vec<_> = h.sent().iter().map(|c| c.kind).collect();
    assert_eq!(kinds, [Command::HOLD, Command::RESUME]);
}

#[test]
fn writer_refusal_is_reported_as_refused() {
    let h = start();
    h.line.lock().unwrap().refuse_with = Some(Command::REFUSED_VALUE);
    assert_eq!(h.ask(json!({"cmd": "hold"})).unwrap_err(), "refused");
}

#[test]
fn unconfirmed_command_times_out() {
    let h = socket_common::start_with(filmcd::config::writer::SetpointLimits::FULL, |r| {
        r.command_timeout_s = 0.1
    });
    h.line.lock().unwrap().mute = true;
    assert_eq!(h.ask(json!({"cmd": "hold"})).unwrap_err(), "timeout");
}

#[test]
fn alarm_log_keeps_cleared_alarm_until_acknowledged() {
    let h = start();
    h.line.lock().unwrap().setpoints.stamp.alarms = alarm::SOLVER_FAILURE.bit;
    h.settle();
    h.line.lock().unwrap().setpoints.stamp.alarms = 0;
    h.settle();
    let a = h.ask(json!({"cmd": "alarms"})).unwrap();
    assert_eq!(a["alarms"][0]["alarm"], "solver-failure");
    assert_eq!(a["alarms"][0]["active"], false);
    assert!(a["alarms"][0]["first_raised_cycle"].as_u64().unwrap() > 0);
    let r = h
        .ask(json!({"cmd": "ack-alarm", "alarm": "solver-failure"}))
        .unwrap();
    assert_eq!(r["acknowledged"], json!(["solver-failure"]));
    assert_eq!(
        h.ask(json!({"cmd": "alarms"})).unwrap()["alarms"],
        json!([])
    );
    assert_eq!(
        h.ask(json!({"cmd": "ack-alarm", "alarm": "solver-failure"}))
            .unwrap_err(),
        "not-raised"
    );
}

#[test]
fn profile_returns_lanes_zones_and_statistics() {
    let h = start();
    {
        let mut l = h.line.lock().unwrap();
        l.profile.lane_pct[10] = 1.25;
        l.profile.zone_pct[3] = -0.5;
        l.profile.stats.raw_2sigma_pct = 2.5;
    }
    h.settle();
    let p = h.ask(json!({"cmd": "profile"})).unwrap();
    assert_eq!(p["lane_pct"].as_array().unwrap().len(), 245);
    assert_eq!(p["zone_pct"].as_array().unwrap().len(), ZONES);
    assert_eq!(p["lane_pct"][10], 1.25);
    assert_eq!(p["zone_pct"][3], -0.5);
    assert_eq!(p["stats"]["raw_2sigma_pct"], 2.5);
}

#[test]
fn subscribe_streams_traverses_and_alarms() {
    let h = start();
    let mut c = h.client();
    let r = c.request(&json!({"cmd": "subscribe"})).unwrap().unwrap();
    assert_eq!(r["subscribed"], json!(["traverse", "alarm"]));
    {
        let mut l = h.line.lock().unwrap();
        l.profile.traverse = 2;
        l.profile.profiles = 2;
        l.profile.stats.filtered_2sigma_pct = 1.5;
    }
    let ev = c.read_line().unwrap();
    assert_eq!(ev["event"], "traverse");
    assert_eq!(ev["traverse"], 2);
    assert_eq!(ev["filtered_2sigma_pct"], 1.5);
    h.line.lock().unwrap().writer.stamp.alarms = alarm::HEATER_NODE_SILENT.bit;
    let ev = c.read_line().unwrap();
    assert_eq!(
        (
            ev["event"].as_str(),
            ev["alarm"].as_str(),
            ev["state"].as_str()
        ),
        (Some("alarm"), Some("heater-node-silent"), Some("raised"))
    );
}
