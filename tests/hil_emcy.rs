//! HIL test of heater emergencies: the plant's heater nodes report a heater fault by CiA 301
//! EMCY frames and reset it when it goes; the runtime (a separate process) holds the zone while
//! the error stands and raises `heater-emcy` in that zone with the error code.

mod common;

use std::process::Command as Proc;
use std::time::Duration;

use common::*;
use filmcd::alarm;
use filmcd::can::CanBus;
use filmcd::can::cannelloni::{CannelloniBus, CannelloniConfig};
use filmcd::ipc::Ipc;
use filmcd::shm::{WriterStatus, topic};
use filmcd_core::wire::diebolt::{DieBoltMessage, EmcyCode, EmcyTarget, Emergency, ZoneMap};
use filmcd_core::zone::ZoneState;

/// Bolt 12 and bolt 30 of runtime-config/scenarios/heater-fault.toml, 0-based.
const OVER_TEMP_ZONE: usize = 11;
const OPEN_CIRCUIT_ZONE: usize = 29;

fn ctl_alarms(hil: &Hil) -> serde_json::Value {
    let out = Proc::new(env!("CARGO_BIN_EXE_filmcdctl"))
        .arg("--socket")
        .arg(hil.path("control.sock"))
        .args(["--json", "alarms"])
        .output()
        .unwrap();
    serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null)
}

/// The `heater-emcy` instance of `zone` (0-based) in the socket's alarm list.
fn emcy_alarm(alarms: &serde_json::Value, zone: usize) -> Option<serde_json::Value> {
    alarms["alarms"].as_array()?.iter().find_map(|a| {
        (a["alarm"] == "heater-emcy" && a["zone"] == zone as u64 + 1).then(|| a.clone())
    })
}

fn emergencies(bus: &mut CannelloniBus, map: &ZoneMap, out: &mut Vec<Emergency>) {
    while let Ok(Some(f)) = bus.try_recv() {
        if let Ok(DieBoltMessage::Emergency(e)) = map.decode(&f) {
            out.push(e);
        }
    }
}

#[test]
fn heater_fault_emergency_holds_its_zone_and_raises_heater_emcy_until_the_error_reset() {
    let hil = Hil::new("emcy", 10.0, 500.0);
    let scenario = repo().join("runtime-config/scenarios/heater-fault.toml");
    let _plant = hil.start_plant(&["--scenario", scenario.to_str().unwrap()]);
    let can: std::net::SocketAddr = hil.rt["can"]["address"].as_str().unwrap().parse().unwrap();
    let mut obs = wait_for(Duration::from_secs(5), || {
        CannelloniBus::connect(CannelloniConfig::new(can)).ok()
    })
    .expect("observer cannot join the hub");
    let _rt = hil.start_runtime(&["run"], "runtime");
    let map = ZoneMap::new(49, 8, 1).unwrap();
    let mut seen = Vec::new();
    let ipc = Ipc::open(&hil.line_id, "test").unwrap();
    let ws_sub = ipc
        .subscriber::<WriterStatus>(topic::WRITER_STATUS)
        .unwrap();
    let mut ws = WriterStatus::default();
    wait_for(Duration::from_secs(20), || {
        emergencies(&mut obs, &map, &mut seen);
        ws_sub.latest(&mut ws).unwrap();
        (ws.started != 0).then_some(())
    })
    .unwrap_or_else(|| panic!("writer never started: {}", hil.read("runtime.err")));
    assert_eq!(ws.stamp.alarms & alarm::HEATER_EMCY.bit, 0, "no fault yet");

    // Both faults stand from 2000 s to 3000 s of process time (4 s to 6 s of wall time).
    let both = wait_for(Duration::from_secs(20), || {
        emergencies(&mut obs, &map, &mut seen);
        ws_sub.latest(&mut ws).unwrap();
        (ws.emcy_code[OVER_TEMP_ZONE] != 0 && ws.emcy_code[OPEN_CIRCUIT_ZONE] != 0).then_some(ws)
    })
    .unwrap_or_else(|| panic!("emergencies never taken: {}", hil.read("runtime.err")));
    assert_eq!(both.emcy_code[OVER_TEMP_ZONE], EmcyCode::OVER_TEMPERATURE.0);
    assert_eq!(
        both.emcy_code[OPEN_CIRCUIT_ZONE],
        EmcyCode::OPEN_HEATER_CIRCUIT.0
    );
    assert_ne!(both.stamp.alarms & alarm::HEATER_EMCY.bit, 0);
    for z in [OVER_TEMP_ZONE, OPEN_CIRCUIT_ZONE] {
        assert_eq!(both.available[z], 0, "zone {} available", z + 1);
        assert_eq!(
            ZoneState::from_code(both.state[z]),
            Some(ZoneState::Unavailable)
        );
    }
    let others = (0..49).filter(|z| ![OVER_TEMP_ZONE, OPEN_CIRCUIT_ZONE].contains(z));
    assert!(
        others
            .clone()
            .all(|z| both.emcy_code[z] == 0 && both.available[z] == 1),
        "only the faulted zones"
    );
    // Held: once the controller has seen the zone unavailable, its setpoint does not move.
    wait_for(Duration::from_millis(500), || {
        emergencies(&mut obs, &map, &mut seen);
        None::<()>
    });
    ws_sub.latest(&mut ws).unwrap();
    let held = ws.sent_pct[OVER_TEMP_ZONE];
    let alarms = ctl_alarms(&hil);
    let a = emcy_alarm(&alarms, OVER_TEMP_ZONE).unwrap_or_else(|| panic!("{alarms}"));
    assert_eq!(a["error_code"], "0x4200", "{a}");
    assert_eq!(a["error"], "heater over-temperature");
    assert_eq!(a["active"], true);
    let a = emcy_alarm(&alarms, OPEN_CIRCUIT_ZONE).unwrap_or_else(|| panic!("{alarms}"));
    assert_eq!(a["error_code"], "0x2300", "{a}");
    // (The nodes' start-up, pre-operational until started, may have left returned ones.)
    let unavailable = alarms["alarms"].as_array().unwrap().iter().any(|a| {
        a["alarm"] == "zone-unavailable"
            && a["zone"] == OVER_TEMP_ZONE as u64 + 1
            && a["active"] == true
    });
    assert!(!unavailable, "said once, as heater-emcy: {alarms}");

    let mut sent_while_held = Vec::new();
    let cleared = wait_for(Duration::from_secs(20), || {
        emergencies(&mut obs, &map, &mut seen);
        ws_sub.latest(&mut ws).unwrap();
        if ws.emcy_code[OVER_TEMP_ZONE] != 0 {
            sent_while_held.push(ws.sent_pct[OVER_TEMP_ZONE]);
            return None;
        }
        (ws.emcy_code[OPEN_CIRCUIT_ZONE] == 0).then_some(ws)
    })
    .expect("emergencies never reset");
    assert!(
        sent_while_held.iter().all(|&v| v == held),
        "zone 12 moved while held at {held}: {sent_while_held:?}"
    );
    assert_eq!(cleared.stamp.alarms & alarm::HEATER_EMCY.bit, 0);
    let back = wait_for(Duration::from_secs(5), || {
        ws_sub.latest(&mut ws).unwrap();
        (ws.available[OVER_TEMP_ZONE] == 1 && ws.available[OPEN_CIRCUIT_ZONE] == 1).then_some(())
    });
    assert!(
        back.is_some(),
        "zones available again after the error reset"
    );
    // The socket's alarm model sees the writer's status on its own poll, a few ms after this
    // test's subscriber does: wait for it, bounded.
    let a = wait_for(Duration::from_secs(5), || {
        let a = emcy_alarm(&ctl_alarms(&hil), OVER_TEMP_ZONE)?;
        (a["active"] == false).then_some(a)
    })
    .unwrap_or_else(|| panic!("never returned: {}", ctl_alarms(&hil)));
    assert_eq!(a["acknowledged"], false, "returned, unacknowledged: {a}");

    // The runtime's log names the zone and the code, when it came and when it was reset.
    let log = strip_ansi(&(hil.read("runtime.log") + &hil.read("runtime.err")));
    let came = log
        .lines()
        .find(|l| l.contains("heater emergency: zone unavailable"));
    assert!(
        came.is_some_and(|l| l.contains("zone=12") && l.contains("0x4200")),
        "{log}"
    );
    assert!(log.contains("heater emergency reset by its node"), "{log}");

    // What was on the bus: one emergency per fault and one error reset each, as the DBC says.
    emergencies(&mut obs, &map, &mut seen);
    let of = |zone: usize| -> Vec<EmcyCode> {
        seen.iter()
            .filter(|e| e.target == EmcyTarget::Zone(zone))
            .map(|e| e.code)
            .collect()
    };
    assert_eq!(
        of(OVER_TEMP_ZONE),
        [EmcyCode::OVER_TEMPERATURE, EmcyCode::ERROR_RESET],
        "{seen:?}"
    );
    assert_eq!(
        of(OPEN_CIRCUIT_ZONE),
        [EmcyCode::OPEN_HEATER_CIRCUIT, EmcyCode::ERROR_RESET]
    );
    assert!(seen.iter().all(|e| {
        e.node
            == map
                .node_of_zone(match e.target {
                    EmcyTarget::Zone(z) => z,
                    EmcyTarget::Node => 0,
                })
                .unwrap()
    }));
}
