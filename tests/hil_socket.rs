//! HIL tests of the operator path: `filmcdctl` against a running runtime (plant and runtime as
//! separate processes), bumpless manual → auto, and persistence across a SIGKILL.

#![allow(clippy::needless_range_loop)] // zone indices are the domain here

mod common;

use std::process::Command as Proc;
use std::time::Duration;

use common::*;
use filmcd::alarm;
use filmcd::can::CanBus;
use filmcd::can::cannelloni::{CannelloniBus, CannelloniConfig};
use filmcd::ipc::Ipc;
use filmcd::shm::{WriterStatus, ZONE_MANUAL, topic};
use filmcd_core::wire::diebolt::{DieBoltMessage, ZoneMap};

fn ctl(hil: &Hil, args: &[&str]) -> (i32, serde_json::Value) {
    let out = Proc::new(env!("CARGO_BIN_EXE_filmcdctl"))
        .arg("--socket")
        .arg(hil.path("control.sock"))
        .arg("--json")
        .args(args)
        .output()
        .unwrap();
    let v = serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null);
    (out.status.code().unwrap_or(-1), v)
}

fn started(hil: &Hil, sub: &filmcd::ipc::Sub<WriterStatus>, ws: &mut WriterStatus) {
    wait_for(Duration::from_secs(20), || {
        sub.latest(ws).unwrap();
        (ws.started != 0 && hil.path("control.sock").exists()).then_some(())
    })
    .unwrap_or_else(|| panic!("runtime did not start: {}", hil.read("runtime.err")));
    // Ready for an operator once the socket itself has seen the writer (what a client checks).
    wait_for(Duration::from_secs(10), || {
        (ctl(hil, &["zones"]).0 == 0).then_some(())
    })
    .unwrap_or_else(|| panic!("socket never served zones: {}", hil.read("runtime.err")));
}

/// Last setpoint seen on the bus per zone.
fn last_frames(bus: &mut CannelloniBus, map: &ZoneMap, last: &mut [Option<f64>]) {
    while let Ok(Some(f)) = bus.try_recv() {
        if let Ok(DieBoltMessage::Setpoints {
            first_zone,
            count,
            pct,
        }) = map.decode(&f)
        {
            for i in 0..count {
                last[first_zone + i] = Some(pct[i]);
            }
        }
    }
}

#[test]
fn manual_to_auto_is_bumpless_in_a_closed_loop() {
    let hil = Hil::new("bumpless", 10.0, 50.0);
    let _plant = hil.start_plant(&[]);
    let _rt = hil.start_runtime(&["run"], "runtime");
    let ipc = Ipc::open(&hil.line_id, "test").unwrap();
    let sub = ipc
        .subscriber::<WriterStatus>(topic::WRITER_STATUS)
        .unwrap();
    let mut ws = WriterStatus::default();
    started(&hil, &sub, &mut ws);
    let (code, v) = ctl(&hil, &["manual", "10-12", "--setpoint", "30"]);
    // A refusal here would print its JSON error: keep it in the message.
    assert_eq!(code, 0, "{v}");
    std::thread::sleep(Duration::from_secs(3));
    let (code, v) = ctl(&hil, &["auto", "10-12"]);
    assert_eq!(code, 0, "{v}");
    // Watch the writer for several traverses: no zone moves more than the max move per write.
    let mut prev = {
        sub.latest(&mut ws).unwrap();
        ws.sent_pct
    };
    assert!((9..12).all(|z| ws.mode[z] != ZONE_MANUAL));
    let t = std::time::Instant::now();
    let mut moved = 0.0f64;
    while t.elapsed() < Duration::from_secs(5) {
        while sub.latest_one(&mut ws).unwrap() {
            for z in 0..49 {
                let d = (ws.sent_pct[z] - prev[z]).abs();
                assert!(d <= 5.0 + 1e-9, "zone {} jumped {d} % in one write", z + 1);
                moved =
                    moved.max((ws.sent_pct[z] - 30.0).abs() * ((9..12).contains(&z) as u8 as f64));
            }
            prev = ws.sent_pct;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(
        moved > 1.0,
        "the zones returned to auto were never moved by the controller"
    );
}

#[test]
fn sigkill_and_restart_keep_manual_zones_frames_and_unacknowledged_alarms() {
    let hil = Hil::new("persist", 10.0, 50.0);
    let mut plant = hil.start_plant(&[]);
    let mut rt = hil.start_runtime(&["run"], "runtime");
    let ipc = Ipc::open(&hil.line_id, "test").unwrap();
    let sub = ipc
        .subscriber::<WriterStatus>(topic::WRITER_STATUS)
        .unwrap();
    let mut ws = WriterStatus::default();
    started(&hil, &sub, &mut ws);
    // Open loop with known values, two zones at their own manual setpoints.
    assert_eq!(ctl(&hil, &["manual", "1-49"]).0, 0);
    assert_eq!(ctl(&hil, &["setpoint", "7", "48.5"]).0, 0);
    assert_eq!(ctl(&hil, &["setpoint", "20", "41.25"]).0, 0);
    // Raise an alarm that nobody acknowledges: the plant goes away and comes back.
    plant.kill9();
    wait_for(Duration::from_secs(5), || {
        sub.latest(&mut ws).unwrap();
        (ws.stamp.alarms & alarm::CAN_BUS_ERROR.bit != 0).then_some(())
    })
    .expect("bus alarm");
    let _plant2 = hil.start_plant(&[]);
    let addr: std::net::SocketAddr = hil.rt["can"]["address"].as_str().unwrap().parse().unwrap();
    let mut bus = wait_for(Duration::from_secs(5), || {
        CannelloniBus::connect(CannelloniConfig::new(addr)).ok()
    })
    .unwrap();
    let map = ZoneMap::new(49, 8, 1).unwrap();
    wait_for(Duration::from_secs(10), || {
        sub.latest(&mut ws).unwrap();
        // Both manual zones: the restarted plant's nodes take setpoints only once the writer
        // has started them (they boot pre-operational), so neither is there at once.
        (ws.stamp.alarms & alarm::CAN_BUS_ERROR.bit == 0
            && (ws.applied_pct[6] - 48.5).abs() < 0.01
            && (ws.applied_pct[19] - 41.25).abs() < 0.01)
            .then_some(())
    })
    .expect("bus back and heaters 7 and 20 at their manual setpoints");
    std::thread::sleep(Duration::from_millis(500));
    let mut before = vec![None; 49];
    last_frames(&mut bus, &map, &mut before);
    rt.kill9();
    std::thread::sleep(Duration::from_millis(200));
    last_frames(&mut bus, &map, &mut before);
    assert!(
        before.iter().all(Option::is_some),
        "saw every zone's frames before the kill"
    );

    let _rt2 = hil.start_runtime(&["run"], "runtime2");
    let mut after = vec![None; 49];
    wait_for(Duration::from_secs(20), || {
        last_frames(&mut bus, &map, &mut after);
        after.iter().all(Option::is_some).then_some(())
    })
    .expect("restarted writer sent every zone");
    for z in 0..49 {
        let (b, a) = (before[z].unwrap(), after[z].unwrap());
        assert!(
            (a - b).abs() < 0.011,
            "zone {}: first frame {a} after restart, last {b} before",
            z + 1
        );
    }
    started(&hil, &sub, &mut ws);
    let (_, zones) = ctl(&hil, &["zones"]);
    let text = zones.to_string();
    let z7 = zones["zones"]
        .as_array()
        .and_then(|a| a.get(6))
        .cloned()
        .unwrap_or_default();
    assert_eq!(z7["mode"], "manual", "{text}");
    assert_eq!(z7["manual_pct"].as_f64(), Some(48.5), "{text}");
    let (_, alarms) = ctl(&hil, &["alarms"]);
    assert!(
        alarms.to_string().contains("can-bus-error"),
        "unacknowledged alarm lost: {alarms}"
    );
}

/// Guards the one zone state: the bolt-writer derives it from configuration (edge, disabled),
/// the heaters and the operator, the socket shows it, and a disabled zone refuses requests.
#[test]
fn zone_states_come_from_the_writer_and_a_disabled_zone_refuses_requests() {
    use filmcd_core::zone::ZoneState;
    let mut hil = Hil::new("zonestate", 10.0, 50.0);
    set(&mut hil.rt, "control.disabled_zones", vec![20i64]);
    hil.write();
    let _plant = hil.start_plant(&[]);
    let _rt = hil.start_runtime(&["run"], "runtime");
    let ipc = Ipc::open(&hil.line_id, "test").unwrap();
    let sub = ipc
        .subscriber::<WriterStatus>(topic::WRITER_STATUS)
        .unwrap();
    let mut ws = WriterStatus::default();
    started(&hil, &sub, &mut ws);
    let (code, v) = ctl(&hil, &["manual", "7", "--setpoint", "48.5"]);
    assert_eq!(code, 0, "{v}");
    let refused = Proc::new(env!("CARGO_BIN_EXE_filmcdctl"))
        .arg("--socket")
        .arg(hil.path("control.sock"))
        .args(["manual", "19-21"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        !refused.status.success(),
        "a range with a disabled zone must be refused"
    );
    assert!(err.contains("zone is disabled"), "{err}");
    let state = |ws: &WriterStatus, z: usize| ZoneState::from_code(ws.state[z]);
    wait_for(Duration::from_secs(10), || {
        sub.latest(&mut ws).unwrap();
        (state(&ws, 6) == Some(ZoneState::Manual)).then_some(())
    })
    .expect("zone 7 never reported manual");
    assert_eq!(state(&ws, 0), Some(ZoneState::Edge));
    assert_eq!(state(&ws, 48), Some(ZoneState::Edge));
    assert_eq!(state(&ws, 19), Some(ZoneState::Disabled));
    assert_eq!(state(&ws, 18), Some(ZoneState::Auto));
    assert_eq!(ws.mode[18], 0, "the refused range left zone 19 in auto");
    let (code, v) = ctl(&hil, &["zones"]);
    assert_eq!(code, 0, "{v}");
    let zones = v["zones"].as_array().expect("zones list");
    assert_eq!(zones[19]["state"], "disabled", "{}", zones[19]);
    assert_eq!(zones[6]["state"], "manual", "{}", zones[6]);
    assert_eq!(zones[0]["state"], "edge", "{}", zones[0]);
}
