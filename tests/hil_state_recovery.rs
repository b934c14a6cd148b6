//! A corrupt operator-state file never stops `filmcd run` (under systemd's Restart=on-failure
//! that would be a restart loop): it is set aside, the previous copy or safe defaults are used,
//! and the socket's alarm log says which (`state-restored`, `state-lost`).

mod common;

use std::process::Command as Proc;
use std::time::Duration;

use common::*;
use filmcd::ipc::Ipc;
use filmcd::shm::{WriterStatus, topic};

fn ctl(hil: &Hil, args: &[&str]) -> serde_json::Value {
    let out = Proc::new(env!("CARGO_BIN_EXE_filmcdctl"))
        .arg("--socket")
        .arg(hil.path("control.sock"))
        .arg("--json")
        .args(args)
        .output()
        .unwrap();
    serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null)
}

fn set_aside(hil: &Hil) -> Vec<String> {
    std::fs::read_dir(&hil.dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("state.json.corrupt-"))
        .collect()
}

fn listed(hil: &Hil, name: &str) -> bool {
    wait_for(Duration::from_secs(15), || {
        ctl(hil, &["alarms"])
            .to_string()
            .contains(name)
            .then_some(())
    })
    .is_some()
}

#[test]
fn corrupt_state_without_a_good_copy_starts_held_with_state_lost_until_resume() {
    let hil = Hil::new("statelost", 10.0, 50.0);
    std::fs::write(hil.path("state.json"), b"{\"format\": 1, \"zone_mo").unwrap();
    let _plant = hil.start_plant(&[]);
    let mut rt = hil.start_runtime(&["run"], "runtime");
    let ipc = Ipc::open(&hil.line_id, "test").unwrap();
    let wsub = ipc
        .subscriber::<WriterStatus>(topic::WRITER_STATUS)
        .unwrap();
    let mut ws = Box::<WriterStatus>::default();
    wait_for(Duration::from_secs(20), || {
        wsub.latest(&mut ws).unwrap();
        (ws.started == 1).then_some(())
    })
    .unwrap_or_else(|| panic!("runtime did not start: {}", hil.read("runtime.err")));
    assert!(rt.alive(), "the runtime runs on");
    assert_eq!(
        ws.holding, 1,
        "every zone held at the heaters' applied setpoints"
    );
    let n = ws.zones as usize;
    assert_eq!(ws.sent_pct[..n], ws.applied_pct[..n]);
    assert_eq!(set_aside(&hil).len(), 1, "the corrupt file is kept aside");
    assert!(listed(&hil, "state-lost"), "{}", ctl(&hil, &["alarms"]));
    // An operator resumes: the hold ends.
    let r = ctl(&hil, &["resume"]);
    assert!(r.to_string().contains("cycle"), "{r}");
    wait_for(Duration::from_secs(5), || {
        wsub.latest(&mut ws).unwrap();
        (ws.holding == 0).then_some(())
    })
    .expect("resume releases the start hold");
}

#[test]
fn corrupt_state_with_a_good_previous_copy_restores_it_and_raises_state_restored() {
    let hil = Hil::new("staterest", 10.0, 50.0);
    // A first run writes the state; a second save leaves the first as the previous copy.
    let _plant = hil.start_plant(&[]);
    let mut rt = hil.start_runtime(&["run"], "runtime");
    let ipc = Ipc::open(&hil.line_id, "test").unwrap();
    let wsub = ipc
        .subscriber::<WriterStatus>(topic::WRITER_STATUS)
        .unwrap();
    let mut ws = Box::<WriterStatus>::default();
    wait_for(Duration::from_secs(20), || {
        wsub.latest(&mut ws).unwrap();
        (ws.started == 1 && hil.path("control.sock").exists()).then_some(())
    })
    .unwrap_or_else(|| panic!("runtime did not start: {}", hil.read("runtime.err")));
    // Ready for an operator once the socket itself has seen the writer.
    let r = wait_for(Duration::from_secs(10), || {
        let r = ctl(&hil, &["manual", "7"]);
        r.to_string().contains("applied").then_some(r)
    });
    assert!(r.is_some(), "{}", hil.read("runtime.err"));
    let prev = hil.path("state.json.prev");
    wait_for(Duration::from_secs(10), || {
        let _ = ctl(&hil, &["setpoint", "7", "41.5"]);
        prev.exists().then_some(())
    })
    .expect("a previous copy was kept");
    rt.term();
    std::fs::write(hil.path("state.json"), b"\x00\x01garbage").unwrap();
    let mut rt2 = hil.start_runtime(&["run"], "runtime2");
    // The new runtime's socket, once it has seen its writer.
    let zones = wait_for(Duration::from_secs(20), || {
        let z = ctl(&hil, &["zones"]);
        z["zones"].is_array().then_some(z)
    })
    .unwrap_or_else(|| panic!("second runtime did not serve: {}", hil.read("runtime2.err")));
    assert!(rt2.alive());
    // The previous copy is one save behind the lost file: zone 7 manual, before its setpoint.
    let z7 = &zones["zones"][6];
    assert_eq!(z7["mode"], "manual", "zone 7 restored manual: {zones}");
    assert_ne!(z7["manual_pct"], 41.5, "the last save was in the lost file");
    assert_eq!(zones["holding"], false, "a restored state runs as before");
    assert_eq!(set_aside(&hil).len(), 1);
    assert!(listed(&hil, "state-restored"), "{}", ctl(&hil, &["alarms"]));
}
