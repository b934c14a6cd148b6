//! `filmcdctl` against the fake line: tables, `--json`, 1-based zones and exit codes.

mod socket_common;

use std::process::{Command, Output};

use filmcd::shm::ZONE_MANUAL;
use socket_common::{Harness, start};

fn ctl(h: &Harness, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_filmcdctl"))
        .arg("--socket")
        .arg(h.path())
        .args(args)
        .output()
        .unwrap()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn zones_table_and_json() {
    let h = start();
    let o = ctl(&h, &["zones"]);
    assert_eq!(o.status.code(), Some(0), "{o:?}");
    let table = stdout(&o);
    assert!(
        table.lines().any(|l| l.trim_start().starts_with("49 ")),
        "{table}"
    );
    let o = ctl(&h, &["--json", "zones"]);
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(v["zones"].as_array().unwrap().len(), 49);
}

#[test]
fn manual_with_setpoint_then_auto_range() {
    let h = start();
    assert_eq!(
        ctl(&h, &["manual", "7", "--setpoint", "48.5"])
            .status
            .code(),
        Some(0)
    );
    assert_eq!(h.line.lock().unwrap().writer.mode[6], ZONE_MANUAL);
    assert_eq!(h.line.lock().unwrap().writer.manual_pct[6], 48.5);
    assert_eq!(ctl(&h, &["manual", "3-9"]).status.code(), Some(0));
    assert_eq!(ctl(&h, &["auto", "3-9"]).status.code(), Some(0));
    assert!((2..=8).all(|z| h.line.lock().unwrap().writer.mode[z] == 0));
}

#[test]
fn refusal_exits_1_and_says_why() {
    let h = start();
    let o = ctl(&h, &["setpoint", "7", "50"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("not-manual"),
        "{o:?}"
    );
    let o = ctl(&h, &["controller", "pid"]);
    assert_eq!(o.status.code(), Some(1));
}

#[test]
fn unreachable_socket_exits_2() {
    let dir = socket_common::temp_dir("ctl");
    let o = Command::new(env!("CARGO_BIN_EXE_filmcdctl"))
        .arg("--socket")
        .arg(dir.join("none.sock"))
        .arg("status")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{o:?}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn status_controller_hold_resume_alarms_ack() {
    let h = start();
    let o = ctl(&h, &["status"]);
    assert!(stdout(&o).contains("test-line"), "{o:?}");
    assert_eq!(ctl(&h, &["controller", "imc"]).status.code(), Some(0));
    assert_eq!(ctl(&h, &["hold"]).status.code(), Some(0));
    assert_eq!(h.line.lock().unwrap().writer.holding, 1);
    assert_eq!(ctl(&h, &["resume"]).status.code(), Some(0));
    h.line.lock().unwrap().writer.stamp.alarms = filmcd::alarm::GAUGE_STALE.bit;
    h.settle();
    assert!(stdout(&ctl(&h, &["alarms"])).contains("gauge-stale"));
    assert_eq!(ctl(&h, &["ack", "gauge-stale"]).status.code(), Some(0));
    assert_eq!(
        ctl(&h, &["ack", "gauge-stale"]).status.code(),
        Some(1),
        "already acknowledged"
    );
}

#[test]
fn shelve_and_unshelve() {
    let h = start();
    let o = ctl(&h, &["shelve", "gauge-stale", "--for", "30"]);
    assert_eq!(o.status.code(), Some(0), "{o:?}");
    assert_eq!(stdout(&o), "gauge-stale: shelved\n");
    let o = ctl(
        &h,
        &["shelve", "zone-unavailable", "--zone", "7", "--for", "5"],
    );
    assert_eq!(stdout(&o), "zone-unavailable zone 7: shelved\n", "{o:?}");
    let table = stdout(&ctl(&h, &["alarms"]));
    assert!(
        table.lines().any(|l| l.starts_with("zone-unavailable")
            && l.contains(" 7 ")
            && l.contains("shelved")),
        "{table}"
    );
    assert_eq!(ctl(&h, &["unshelve", "gauge-stale"]).status.code(), Some(0));
    assert_eq!(
        ctl(&h, &["unshelve", "gauge-stale"]).status.code(),
        Some(1),
        "not shelved any more"
    );
    assert_eq!(
        ctl(&h, &["shelve", "gauge-stale"]).status.code(),
        Some(2),
        "--for is required"
    );
}
