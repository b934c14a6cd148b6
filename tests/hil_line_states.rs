//! HIL test of the line's states (docs/operations.md): the plant's line PLC reports a stop with
//! a faster restart, a sheet break mid-traverse, the gauge parked, a speed ramp and its own
//! silence (runtime-config/scenarios/line-events.toml); the runtime, a separate process, holds
//! the setpoints and stops stepping the controller in every state but `running`, closes the
//! loop again by itself after the engage traverses without a bump, raises `line-signal-lost`
//! while the PLC is silent, and audits every transition (kept in the historian).

mod common;

use std::time::Duration;

use common::*;
use filmcd::alarm;
use filmcd::ipc::Ipc;
use filmcd::shm::{Setpoints, WriterStatus, topic};
use filmcd_core::line_state::LineState;
use filmcd_core::zone::ZoneState;

/// Process seconds per wall second: a traverse (about 21 s of process time) every 0.43 s.
const SCALE: f64 = 50.0;
const DURATION_S: f64 = 1900.0;
const ZONES: usize = 49;

fn ctl_json(hil: &Hil, args: &[&str]) -> serde_json::Value {
    serde_json::from_slice(&hil.ctl(args).stdout).unwrap_or(serde_json::Value::Null)
}

/// One poll of the runtime's outputs.
#[derive(Clone)]
struct Seen {
    state: LineState,
    holding: bool,
    speed: f64,
    alarms: u64,
    steps: u64,
    sent: Vec<f64>,
    target: Vec<f64>,
    auto: Vec<bool>,
}

#[test]
fn every_line_state_holds_the_loop_and_it_closes_again_by_itself_without_a_bump() {
    let mut hil = Hil::new("linest", 10.0, SCALE);
    set(&mut hil.rt, "line_signals.source", "can");
    // The PLC is silent for 2 s of wall time: lost well within it.
    set(&mut hil.rt, "line_signals.timeout_ms", 400.0);
    // A step within a fifth of a traverse: every traverse is stepped while running.
    set(&mut hil.rt, "control.solve_deadline_ms", 80.0);
    set(&mut hil.plant, "line_plc.enabled", true);
    hil.write();
    let scenario = repo().join("runtime-config/scenarios/line-events.toml");
    let duration = DURATION_S.to_string();
    let _plant = hil.start_plant(&[
        "--scenario",
        scenario.to_str().unwrap(),
        "--duration",
        &duration,
    ]);
    let _rt = hil.start_runtime(&["run"], "runtime");
    let ipc = Ipc::open(&hil.line_id, "test").unwrap();
    let ws_sub = ipc
        .subscriber::<WriterStatus>(topic::WRITER_STATUS)
        .unwrap();
    let sp_sub = ipc.subscriber::<Setpoints>(topic::SETPOINTS).unwrap();
    let (mut ws, mut sp) = (WriterStatus::default(), Setpoints::default());
    let mut polls: Vec<Seen> = Vec::new();
    let mut status_line = serde_json::Value::Null;
    let wall = Duration::from_secs_f64(DURATION_S / SCALE + 30.0);
    let t0 = std::time::Instant::now();
    while t0.elapsed() < wall {
        std::thread::sleep(Duration::from_millis(5));
        let fresh = ws_sub.latest(&mut ws).unwrap() > 0;
        sp_sub.latest(&mut sp).unwrap();
        if !fresh || ws.line_signals == 0 {
            continue;
        }
        let Some(state) = LineState::from_code(ws.line_state) else {
            continue;
        };
        polls.push(Seen {
            state,
            holding: ws.holding == 1,
            speed: ws.line_speed_m_min,
            alarms: ws.stamp.alarms,
            steps: sp.steps,
            sent: ws.sent_pct[..ZONES].to_vec(),
            target: sp.target_pct[..ZONES].to_vec(),
            auto: (0..ZONES)
                .map(|z| ZoneState::from_code(ws.state[z]) == Some(ZoneState::Auto))
                .collect(),
        });
        // The socket's view follows the topics a poll later: ask until it has the state.
        if state == LineState::GaugeParked && status_line["state"] != "gauge-parked" {
            status_line = ctl_json(&hil, &["status"])["line"].clone();
        }
        // The plant ends at DURATION_S; the last state is running after the PLC's silence.
        if ws.line_transitions >= 13 && state == LineState::Running {
            break;
        }
    }
    let err = || hil.read("runtime.err") + &hil.read("plant.err");

    // The states in the order the scenario takes the line through them.
    let mut order: Vec<LineState> = polls.iter().map(|p| p.state).collect();
    order.dedup();
    use LineState::*;
    let expected = [
        Starting,
        Running,
        Stopped,
        Starting,
        Running,
        SheetBreak,
        Starting,
        Running,
        GaugeParked,
        Starting,
        Running,
        SignalLost,
        Starting,
        Running,
    ];
    assert_eq!(order, expected, "{}", err());

    // Outside `running` the writer holds every auto zone and the controller makes no step (a
    // step in flight when the line stopped may land, once).
    let mut k = 0;
    while k < polls.len() {
        if polls[k].state == Running {
            k += 1;
            continue;
        }
        let start = k;
        while k < polls.len() && polls[k].state != Running {
            k += 1;
        }
        // The first poll of a new state may show the write of the cycle it changed in.
        let run = &polls[(start + 1).min(k - 1)..k];
        let first = &run[0];
        for p in run {
            assert!(p.holding, "not holding in {:?}", p.state);
            for z in (0..ZONES).filter(|&z| first.auto[z] && p.auto[z]) {
                assert_eq!(
                    p.sent[z],
                    first.sent[z],
                    "zone {} moved in {:?}",
                    z + 1,
                    p.state
                );
            }
        }
        let steps = run.last().unwrap().steps - first.steps;
        assert!(steps <= 1, "{steps} controller steps in {:?}", first.state);
        // Bumpless: when the loop closes, the controller's targets are what the writer held.
        if k < polls.len() {
            let closing = &polls[k - 1];
            for z in (0..ZONES).filter(|&z| closing.auto[z]) {
                assert!(
                    (closing.target[z] - closing.sent[z]).abs() < 1e-9,
                    "zone {}: target {} against held {} when the loop closed",
                    z + 1,
                    closing.target[z],
                    closing.sent[z]
                );
            }
        }
    }
    // The loop closed each time and the controller stepped again.
    let last = polls.last().unwrap();
    let at_first_run = polls.iter().find(|p| p.state == Running).unwrap();
    assert!(last.steps > at_first_run.steps + 10, "{}", err());

    // The restart after the stop is 10 % faster; the ramp takes 20 % off while running.
    let speed_in = |s: LineState, nth: usize| {
        let mut runs = polls.split(|p| p.state != s).filter(|r| !r.is_empty());
        runs.nth(nth).map(|r| r[r.len() / 2].speed).unwrap()
    };
    let before = speed_in(Running, 0);
    let after = speed_in(Running, 1);
    assert!((before - 150.0).abs() < 0.2, "{before}");
    assert!((after / before - 1.1).abs() < 0.01, "{before} → {after}");
    assert!(
        (last.speed / after - 0.8).abs() < 0.01,
        "{after} → {}",
        last.speed
    );

    // line-signal-lost stood while the PLC was silent, and only then.
    for p in &polls {
        let lost = p.alarms & alarm::LINE_SIGNAL_LOST.bit != 0;
        assert_eq!(lost, p.state == SignalLost, "{:?}", p.state);
    }

    // `status` shows the line; a stop, a break or a parked gauge annunciates nothing of the gauge.
    assert_eq!(status_line["state"], "gauge-parked", "{status_line}");
    assert_eq!(status_line["gauge_on_sheet"], false);
    assert_eq!(status_line["running"], true);
    let status = ctl_json(&hil, &["status"]);
    let unacked = status["unacknowledged_alarms"].as_array().unwrap();
    assert!(unacked.iter().any(|a| a == "line-signal-lost"), "{status}");
    for quiet in ["gauge-stale", "no-new-traverse", "profile-invalid"] {
        assert!(!unacked.iter().any(|a| a == quiet), "{quiet}: {status}");
    }

    // Every transition is in the audit trail, kept by the historian.
    let rows = hil.audit_rows();
    let line: Vec<(String, String)> = rows
        .iter()
        .filter(|r| r["change"] == "line-state")
        .map(|r| {
            (
                r["old"].as_str().unwrap_or("").to_string(),
                r["new"].as_str().unwrap_or("").to_string(),
            )
        })
        .collect();
    let names: Vec<&str> = expected.iter().map(|s| s.name()).collect();
    let pairs: Vec<(String, String)> = names
        .windows(2)
        .map(|w| (w[0].to_string(), w[1].to_string()))
        .collect();
    assert_eq!(line[line.len() - pairs.len()..], pairs[..], "{rows:?}");
}
