//! The soak's Sparkplug B side (tests/soak.rs): the broker it restarts and the host that checks
//! every message, the marks taken at each slot's start, and the checks of each broker restart's
//! window against the others.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::common::{Child2, Hil, free_tcp, set, wait_for};
use crate::soak_support::schedule::{Fault, Slot};
use crate::soak_support::truth;
use crate::sparkplug_support::{self, Gate, Host, is, metric, seq_breaches, start_broker};

/// A broker restart's window may hold at most this factor of the overruns the run's other
/// windows of that length hold (their median rate, at least their mean), plus this many; and at
/// least this share of their CAN frame rates.
const BROKER_OVERRUN_FACTOR: f64 = 3.0;
const BROKER_OVERRUN_SLACK: f64 = 5.0;
const BROKER_FRAME_SHARE: f64 = 0.8;
const SPARKPLUG_GROUP: &str = "soak";

/// The soak's Sparkplug B bench: the broker it restarts, the gate the runtime reaches it through
/// (shut while the broker is away, opened once the host has resubscribed, so every birth is
/// seen), and the independent host.
pub struct Mqtt {
    pub bin: PathBuf,
    pub port: u16,
    pub broker: Child2,
    pub gate: Gate,
    pub host: Host,
    pub starts: u32,
}

impl Mqtt {
    /// A broker and a host, and the runtime's `[sparkplug]` pointed at them (wall seconds: a
    /// 2 s keepalive, retries every 0.2–0.5 s, disconnected after 1 s, NDATA every second).
    pub fn start(hil: &mut Hil) -> Result<Self, String> {
        let bin = sparkplug_support::mosquitto()
            .ok_or("mosquitto not installed (apt-get install mosquitto)")?;
        let py = sparkplug_support::python()
            .map_err(|e| format!("no python with paho-mqtt and the schema: {e}"))?;
        let port = free_tcp();
        let broker = start_broker(&bin, &hil.dir, port, 1);
        let host = Host::start(&py, port, SPARKPLUG_GROUP, &hil.dir);
        wait_for(Duration::from_secs(30), || {
            host.find(0, |v| v["event"] == "connected")
        })
        .ok_or("the Sparkplug host never connected")?;
        let gate = Gate::new(port);
        for (k, v) in [
            ("sparkplug.enabled", toml::Value::from(true)),
            ("sparkplug.port", (gate.port as i64).into()),
            ("sparkplug.group_id", SPARKPLUG_GROUP.into()),
            ("sparkplug.edge_node_id", hil.line_id.clone().into()),
            ("sparkplug.keepalive_s", 2.0.into()),
            ("sparkplug.reconnect_min_s", 0.2.into()),
            ("sparkplug.reconnect_max_s", 0.5.into()),
            ("sparkplug.disconnected_alarm_s", 1.0.into()),
            ("sparkplug.node_data_s", 1.0.into()),
        ] {
            set(&mut hil.rt, k, v);
        }
        hil.write();
        Ok(Self {
            bin,
            port,
            broker,
            gate,
            host,
            starts: 1,
        })
    }
}

/// What is known at the start of each slot (and at the end of the run): the host's message
/// count, the runtime's overruns (of its current incarnation), the bus observer's frames.
pub struct Mark {
    pub at: Instant,
    pub host: usize,
    pub runtime_n: usize,
    pub overruns: Option<u64>,
    pub setpoint_frames: u64,
    pub status_frames: u64,
}

/// One slot's window (from its mark to the next): wall seconds, the runtime's overruns (when one
/// incarnation ran throughout) and the bus's setpoint and status frames per second.
struct Window {
    secs: f64,
    overruns: Option<u64>,
    setpoints_per_s: f64,
    status_per_s: f64,
}

fn windows(marks: &[Mark]) -> Vec<Window> {
    marks
        .windows(2)
        .map(|w| {
            let secs = w[1].at.duration_since(w[0].at).as_secs_f64().max(1e-3);
            let overruns = match (w[0].overruns, w[1].overruns) {
                (Some(a), Some(b)) if w[0].runtime_n == w[1].runtime_n => b.checked_sub(a),
                _ => None,
            };
            Window {
                secs,
                overruns,
                setpoints_per_s: w[1].setpoint_frames.saturating_sub(w[0].setpoint_frames) as f64
                    / secs,
                status_per_s: w[1].status_frames.saturating_sub(w[0].status_frames) as f64 / secs,
            }
        })
        .collect()
}

/// The Sparkplug checks over every message the host saw: Sparkplug's seq rules throughout, every
/// payload decoded, and after each broker restart (before the next slot) the host back, then an
/// NBIRTH with a larger bdSeq than the session's before, its DBIRTH, DDATA and NDATA; the broker's
/// window holding no more overruns and no fewer CAN frames than the other windows. The figures,
/// and each problem found.
pub fn sparkplug_checks(all: &[Value], slots: &[Slot], marks: &[Mark]) -> (Value, Vec<String>) {
    let mut problems: Vec<String> = seq_breaches(all)
        .into_iter()
        .map(|b| format!("sparkplug seq: {b}"))
        .collect();
    let undecodable = all.iter().filter(|v| v["event"] == "undecodable").count();
    if undecodable > 0 {
        problems.push(format!(
            "{undecodable} Sparkplug payloads the schema does not read"
        ));
    }
    let count = |kind: &'static str| all.iter().filter(|v| is(kind)(v)).count();
    let win = windows(marks);
    let others = |f: &dyn Fn(&Window) -> Option<f64>| -> Vec<f64> {
        slots
            .iter()
            .zip(&win)
            .filter(|(s, _)| s.fault != Fault::BrokerRestart)
            .filter_map(|(_, w)| f(w))
            .collect()
    };
    let rates = others(&|w| w.overruns.map(|o| o as f64 / w.secs));
    let mean = rates.iter().sum::<f64>() / rates.len().max(1) as f64;
    let overrun_rate = truth::median(rates).max(mean);
    let setpoint_rate = truth::median(others(&|w| Some(w.setpoints_per_s)));
    let status_rate = truth::median(others(&|w| Some(w.status_per_s)));
    let bd = |k: usize| metric(&all[k], "bdSeq").and_then(Value::as_u64);
    let mut restarts = Vec::new();
    for (i, slot) in slots.iter().enumerate() {
        if slot.fault != Fault::BrokerRestart {
            continue;
        }
        let (Some(m), Some(w)) = (marks.get(i + 1), win.get(i)) else {
            continue;
        };
        let (from, to) = (marks[i].host, m.host.min(all.len()));
        let find = |after: usize, f: &dyn Fn(&Value) -> bool| (after..to).find(|&k| f(&all[k]));
        let before = (0..from)
            .rev()
            .find(|&k| is("NBIRTH")(&all[k]))
            .and_then(bd);
        let back = find(from, &|v| v["event"] == "connected");
        let nbirth = back.and_then(|b| find(b, &is("NBIRTH")));
        let after = nbirth.and_then(bd);
        let dbirth = nbirth.and_then(|n| find(n, &is("DBIRTH")));
        let ddata = dbirth.and_then(|d| find(d, &is("DDATA")));
        let ndata = nbirth.and_then(|n| find(n, &is("NDATA")));
        let round = slot.round;
        if nbirth.is_none() || dbirth.is_none() || ddata.is_none() || ndata.is_none() {
            problems.push(format!(
                "round {round} broker restart: the host back {back:?}, then NBIRTH {nbirth:?}, \
                 DBIRTH {dbirth:?}, DDATA {ddata:?}, NDATA {ndata:?} (message indices) before \
                 the next fault"
            ));
        }
        if after.is_some() && after <= before {
            problems.push(format!(
                "round {round} broker restart: bdSeq {after:?} after the reconnect, {before:?} before"
            ));
        }
        let bound = BROKER_OVERRUN_FACTOR * overrun_rate * w.secs + BROKER_OVERRUN_SLACK;
        if w.overruns.is_some_and(|o| o as f64 > bound) {
            problems.push(format!(
                "round {round} broker restart: {:?} overruns in {:.1} s, at most {bound:.1} \
                 allowed (elsewhere {overrun_rate:.2}/s)",
                w.overruns, w.secs
            ));
        }
        if w.setpoints_per_s < BROKER_FRAME_SHARE * setpoint_rate
            || w.status_per_s < BROKER_FRAME_SHARE * status_rate
        {
            problems.push(format!(
                "round {round} broker restart: {:.0} setpoint and {:.0} status frames/s, \
                 elsewhere {setpoint_rate:.0} and {status_rate:.0}",
                w.setpoints_per_s, w.status_per_s
            ));
        }
        restarts.push(json!({
            "round": round, "bdseq_before": before, "bdseq_after": after,
            "overruns": w.overruns, "window_s": w.secs,
            "setpoint_frames_per_s": w.setpoints_per_s, "status_frames_per_s": w.status_per_s,
        }));
    }
    let report = json!({
        "messages": all.iter().filter(|v| v["event"] == "message").count(),
        "host_connections": all.iter().filter(|v| v["event"] == "connected").count(),
        "nbirth": count("NBIRTH"), "dbirth": count("DBIRTH"), "ddata": count("DDATA"),
        "ndata": count("NDATA"), "ndeath": count("NDEATH"), "ddeath": count("DDEATH"),
        "undecodable": undecodable, "seq_breaches": seq_breaches(all).len(),
        "overruns_per_s_elsewhere": overrun_rate,
        "setpoint_frames_per_s_elsewhere": setpoint_rate,
        "status_frames_per_s_elsewhere": status_rate,
        "broker_restarts": restarts,
    });
    (report, problems)
}
