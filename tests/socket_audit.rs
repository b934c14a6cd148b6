//! Every change is audited with the peer's uid and pid, what changed, old → new.

mod socket_common;

use std::io::Write;
use std::sync::{Arc, Mutex};

use serde_json::json;

#[derive(Clone, Default)]
struct Captured(Arc<Mutex<Vec<u8>>>);

impl Write for Captured {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[test]
fn zone_mode_change_audited_with_peer_and_old_new() {
    let cap = Captured::default();
    let c2 = cap.clone();
    tracing_subscriber::fmt()
        .with_writer(move || c2.clone())
        .with_ansi(false)
        .init();
    let h = socket_common::start();
    h.ask(json!({"cmd": "set-zone-mode", "zones": "3-4", "mode": "manual"}))
        .unwrap();
    h.ask(json!({"cmd": "set-zone-setpoint", "zones": 3, "setpoint_pct": 55}))
        .unwrap();
    // A refused request is not a change and must not be audited as one.
    let _ = h.ask(json!({"cmd": "set-zone-setpoint", "zones": 9, "setpoint_pct": 55}));
    let log = String::from_utf8(cap.0.lock().unwrap().clone()).unwrap();
    let audit: Vec<&str> = log
        .lines()
        .filter(|l| l.contains("filmcd::audit"))
        .collect();
    assert_eq!(audit.len(), 2, "{log}");
    let uid = unsafe { libc::geteuid() };
    let pid = std::process::id();
    assert!(
        audit[0].contains(&format!("peer_uid={uid}"))
            && audit[0].contains(&format!("peer_pid={pid}")),
        "{}",
        audit[0]
    );
    assert!(
        audit[0].contains("change=\"set-zone-mode\"") && audit[0].contains("what=\"3-4\""),
        "{}",
        audit[0]
    );
    assert!(
        audit[0].contains("old=\"auto,auto\"") && audit[0].contains("new=\"manual\""),
        "{}",
        audit[0]
    );
    assert!(
        audit[1].contains("old=\"40.2\"") && audit[1].contains("new=\"55\""),
        "{}",
        audit[1]
    );
    // Shelving is audited like any other change, per instance.
    h.ask(json!({"cmd": "shelve-alarm", "alarm": "zone-unavailable", "zone": 7, "minutes": 5}))
        .unwrap();
    h.ask(json!({"cmd": "unshelve-alarm", "alarm": "zone-unavailable", "zone": 7}))
        .unwrap();
    let log = String::from_utf8(cap.0.lock().unwrap().clone()).unwrap();
    let shelve: Vec<&str> = log
        .lines()
        .filter(|l| l.contains("filmcd::audit") && l.contains("shelve-alarm"))
        .collect();
    assert_eq!(shelve.len(), 2, "{log}");
    assert!(
        shelve[0].contains("change=\"shelve-alarm\"")
            && shelve[0].contains("what=\"zone-unavailable zone 7\"")
            && shelve[0].contains("old=\"normal\"")
            && shelve[0].contains("new=\"shelved\""),
        "{}",
        shelve[0]
    );
    assert!(
        shelve[1].contains("change=\"unshelve-alarm\"") && shelve[1].contains("new=\"normal\""),
        "{}",
        shelve[1]
    );
}
