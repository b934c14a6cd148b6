//! HIL tests of the die-bolt CAN path: the plant and the runtime as separate processes on
//! loopback, with an observer on the cannelloni hub decoding every frame the writer sends.

#![allow(clippy::needless_range_loop)] // zone indices are the domain here

mod common;

use std::time::{Duration, Instant};

use common::*;
use filmcd::alarm;
use filmcd::can::CanBus;
use filmcd::can::cannelloni::{CannelloniBus, CannelloniConfig};
use filmcd::ipc::Ipc;
use filmcd::shm::{Command, WriterStatus, topic};
use filmcd_core::truth::TruthRecord;
use filmcd_core::wire::diebolt::{DieBoltMessage, ZoneMap};

const ZONES: u32 = 49;

fn cmd(id: u64, kind: u32, a: u32, b: u32, value: f64) -> Command {
    Command {
        id,
        kind,
        zone_first: a,
        zone_last: b,
        _pad: 0,
        value,
    }
}

/// Reads the truth log: (t_s, lane_pct, applied_pct) per line.
fn truth(hil: &Hil) -> Vec<(f64, Vec<f64>, Vec<f64>)> {
    hil.read("truth.jsonl")
        .lines()
        .skip(1)
        .filter_map(|l| serde_json::from_str::<TruthRecord>(l).ok())
        .map(|r| (r.t_s, r.lane_pct.into_owned(), r.applied_pct.into_owned()))
        .collect()
}

fn wait_started(ws_sub: &filmcd::ipc::Sub<WriterStatus>, ws: &mut WriterStatus, hil: &Hil) {
    let ok = wait_for(Duration::from_secs(20), || {
        ws_sub.latest(ws).unwrap();
        (ws.started != 0).then_some(())
    });
    assert!(
        ok.is_some(),
        "writer never started: {}",
        hil.read("runtime.err")
    );
}

#[test]
fn bump_of_10_pct_on_zone_3_moves_its_centre_lane_by_1_5_pct_after_the_delay() {
    let hil = Hil::new("bump", 10.0, 200.0);
    let truth_path = hil.path("truth.jsonl");
    let _plant = hil.start_plant(&["--truth-log", truth_path.to_str().unwrap()]);
    let _rt = hil.start_runtime(&["run"], "runtime");
    let ipc = Ipc::open(&hil.line_id, "test").unwrap();
    let cmds = ipc.publisher::<Command>(topic::COMMANDS).unwrap();
    let ws_sub = ipc
        .subscriber::<WriterStatus>(topic::WRITER_STATUS)
        .unwrap();
    let mut ws = WriterStatus::default();
    wait_started(&ws_sub, &mut ws, &hil);
    // Open loop: every zone manual at 50 %, then zone 3 (index 2) to 60 %.
    cmds.publish(&cmd(1, Command::SET_MANUAL, 0, ZONES - 1, 0.0))
        .unwrap();
    cmds.publish(&cmd(2, Command::SET_MANUAL_SETPOINT, 0, ZONES - 1, 50.0))
        .unwrap();
    std::thread::sleep(Duration::from_secs(3));
    cmds.publish(&cmd(3, Command::SET_MANUAL_SETPOINT, 2, 2, 60.0))
        .unwrap();
    // Delay 60 s and lag 120 s of process time: 1200 s covers both many times over.
    let t0 = truth(&hil).last().map(|x| x.0).unwrap();
    wait_for(Duration::from_secs(30), || {
        (truth(&hil).last().map(|x| x.0).unwrap() > t0 + 1300.0).then_some(())
    })
    .expect("plant did not advance");
    let log = truth(&hil);
    let lane = 12; // zone 3's centre lane (0-based), lanes_per_zone 5, centred
    let t_bump = log
        .iter()
        .find(|x| x.2[2] > 50.5)
        .map(|x| x.0)
        .expect("bump never applied");
    let before = log.iter().rev().find(|x| x.0 < t_bump).unwrap().1[lane];
    let early = log.iter().find(|x| x.0 >= t_bump + 50.0).unwrap().1[lane];
    let end = log.last().unwrap().1[lane];
    assert!(
        (early - before).abs() < 0.1,
        "the profile moved before the delay: {before} → {early}"
    );
    let moved = end - before;
    assert!(
        (moved - 1.5).abs() <= 0.1,
        "centre lane moved {moved} %, expected 1.5 ± 0.1"
    );
    assert_eq!(log.last().unwrap().2[2], 60.0);
}

#[test]
fn silent_heater_node_raises_its_alarm_within_the_timeout_and_clears_on_return() {
    let hil = Hil::new("silent", 10.0, 500.0);
    let scenario = repo().join("runtime-config/scenarios/silent-node.toml");
    let started_at = Instant::now();
    let _plant = hil.start_plant(&["--scenario", scenario.to_str().unwrap()]);
    let _rt = hil.start_runtime(&["run"], "runtime");
    let ipc = Ipc::open(&hil.line_id, "test").unwrap();
    let ws_sub = ipc
        .subscriber::<WriterStatus>(topic::WRITER_STATUS)
        .unwrap();
    let mut ws = WriterStatus::default();
    wait_started(&ws_sub, &mut ws, &hil);
    assert_eq!(ws.stamp.alarms & alarm::HEATER_NODE_SILENT.bit, 0);
    // Node 2 (zones 9–16 at 8 zones per node) is silent from 1500 s to 2500 s process time,
    // that is from 3 s to 5 s of wall time at 500×.
    let raised = wait_for(Duration::from_secs(20), || {
        ws_sub.latest(&mut ws).unwrap();
        (ws.stamp.alarms & alarm::HEATER_NODE_SILENT.bit != 0).then(|| (started_at.elapsed(), ws))
    })
    .expect("alarm never raised");
    // Silence starts at 3 s; heartbeat timeout is 1 s; allow for start-up jitter of the processes.
    assert!(
        raised.0 < Duration::from_secs_f64(3.0 + 1.0 + 1.5),
        "raised only after {:?}",
        raised.0
    );
    assert!(
        raised.0 > Duration::from_secs_f64(3.0),
        "raised before the node went silent: {:?}",
        raised.0
    );
    let w = raised.1;
    assert!(
        (8..16).all(|z| w.available[z] == 0),
        "node 2's zones are unavailable"
    );
    assert!(
        w.available[0] == 1 && w.available[20] == 1,
        "other zones stay available"
    );
    let cleared = wait_for(Duration::from_secs(20), || {
        ws_sub.latest(&mut ws).unwrap();
        (ws.stamp.alarms & alarm::HEATER_NODE_SILENT.bit == 0).then_some(ws)
    })
    .expect("alarm never cleared");
    assert!((8..16).all(|z| cleared.available[z] == 1));
}

/// An observer on the hub: every setpoint frame, decoded.
struct Observer {
    bus: CannelloniBus,
    map: ZoneMap,
}

impl Observer {
    fn connect(addr: std::net::SocketAddr) -> Option<Self> {
        let bus = CannelloniBus::connect(CannelloniConfig::new(addr)).ok()?;
        Some(Self {
            bus,
            map: ZoneMap::new(ZONES as usize, 8, 1).unwrap(),
        })
    }
    /// Setpoints seen, as (zone, pct); panics on any frame out of range.
    fn drain(&mut self, out: &mut Vec<(usize, f64)>) {
        while let Ok(Some(f)) = self.bus.try_recv() {
            if let Ok(DieBoltMessage::Setpoints {
                first_zone,
                count,
                pct,
            }) = self.map.decode(&f)
            {
                for (i, v) in pct[..count].iter().enumerate() {
                    assert!(
                        v.is_finite() && (0.0..=100.0).contains(v),
                        "out-of-range setpoint {v} on the bus"
                    );
                    out.push((first_zone + i, *v));
                }
            }
        }
    }
}

fn can_addr(hil: &Hil) -> std::net::SocketAddr {
    hil.rt["can"]["address"].as_str().unwrap().parse().unwrap()
}

#[test]
fn plant_restart_is_survived_reconnecting_within_2_s_with_no_out_of_range_frame() {
    let hil = Hil::new("restart", 10.0, 50.0);
    let mut plant = hil.start_plant(&[]);
    let _rt = hil.start_runtime(&["run"], "runtime");
    let ipc = Ipc::open(&hil.line_id, "test").unwrap();
    let ws_sub = ipc
        .subscriber::<WriterStatus>(topic::WRITER_STATUS)
        .unwrap();
    let mut ws = WriterStatus::default();
    wait_started(&ws_sub, &mut ws, &hil);
    let before = ws.reconnects;
    plant.kill9();
    wait_for(Duration::from_secs(5), || {
        ws_sub.latest(&mut ws).unwrap();
        (ws.stamp.alarms & alarm::CAN_BUS_ERROR.bit != 0).then_some(())
    })
    .expect("bus error not raised when the plant went away");
    std::thread::sleep(Duration::from_millis(500));
    let _plant2 = hil.start_plant(&[]);
    let restarted = Instant::now();
    let mut obs = wait_for(Duration::from_secs(5), || Observer::connect(can_addr(&hil)))
        .expect("observer cannot join the hub");
    let cleared = wait_for(Duration::from_secs(10), || {
        ws_sub.latest(&mut ws).unwrap();
        (ws.stamp.alarms & alarm::CAN_BUS_ERROR.bit == 0).then_some(restarted.elapsed())
    })
    .expect("bus alarm never cleared");
    assert!(
        cleared < Duration::from_secs(2),
        "reconnected after {cleared:?}"
    );
    assert!(ws.reconnects > before);
    let mut seen = Vec::new();
    let t = Instant::now();
    while t.elapsed() < Duration::from_secs(2) {
        obs.drain(&mut seen);
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(
        seen.len() > 100,
        "the writer sends again after the restart ({} setpoints seen)",
        seen.len()
    );
}

#[test]
fn runtime_restart_starts_from_the_heaters_applied_setpoints() {
    let hil = Hil::new("rtrestart", 10.0, 200.0);
    let _plant = hil.start_plant(&[]);
    let mut rt = hil.start_runtime(&["run"], "runtime");
    let ipc = Ipc::open(&hil.line_id, "test").unwrap();
    let cmds = ipc.publisher::<Command>(topic::COMMANDS).unwrap();
    let ws_sub = ipc
        .subscriber::<WriterStatus>(topic::WRITER_STATUS)
        .unwrap();
    let mut ws = WriterStatus::default();
    wait_started(&ws_sub, &mut ws, &hil);
    cmds.publish(&cmd(1, Command::SET_MANUAL, 5, 5, 0.0))
        .unwrap();
    cmds.publish(&cmd(2, Command::SET_MANUAL_SETPOINT, 5, 5, 37.5))
        .unwrap();
    wait_for(Duration::from_secs(20), || {
        ws_sub.latest(&mut ws).unwrap();
        ((ws.applied_pct[5] - 37.5).abs() < 0.05).then_some(())
    })
    .expect("heater never reached 37.5 %");
    rt.kill9();
    let mut obs = Observer::connect(can_addr(&hil)).expect("observer cannot join the hub");
    let _rt2 = hil.start_runtime(&["run"], "runtime2");
    let mut seen = Vec::new();
    let first = wait_for(Duration::from_secs(20), || {
        obs.drain(&mut seen);
        seen.iter().find(|(z, _)| *z == 5).map(|x| x.1)
    })
    .expect("restarted writer never sent zone 6");
    assert!(
        (first - 37.5).abs() < 0.05,
        "first setpoint after restart {first}, heater applied 37.5"
    );
}
