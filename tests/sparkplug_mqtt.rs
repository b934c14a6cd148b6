//! HIL test of Sparkplug B over MQTT against a real broker: Debian's mosquitto started by the
//! test on a free port, plant and runtime as separate processes, and an independent host — Python
//! paho-mqtt with the Sparkplug B schema compiled by Google's protobuf
//! (tests/interop/sparkplug_subscriber.py, in a venv under target/ made here) — decoding every
//! payload. Where mosquitto or the venv cannot be had, the test says SKIPPED with the reason.
//!
//! The runtime reaches the broker through a gate in this test (a TCP forwarder it can shut), so
//! after a broker restart the runtime reconnects only once the host has resubscribed: every
//! birth is seen, whatever the timing of the two reconnects.

mod common;
mod sparkplug_support;

use std::process::Command;
use std::time::Duration;

use common::*;
use serde_json::Value;
use sparkplug_support::{Gate, Host, is, metric, mosquitto, python, seq_breaches, start_broker};

const GROUP: &str = "plant-a";

fn ctl(hil: &Hil, args: &[&str]) -> Option<Value> {
    let out = Command::new(env!("CARGO_BIN_EXE_filmcdctl"))
        .arg("--socket")
        .arg(hil.path("control.sock"))
        .arg("--json")
        .args(args)
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    serde_json::from_slice(&out.stdout).ok()
}

/// Every message the node sent keeps Sparkplug's `seq` rules.
fn check_seq(msgs: &[Value]) {
    let breaches = seq_breaches(msgs);
    assert!(breaches.is_empty(), "seq rules broken: {breaches:?}");
}

#[test]
fn a_sparkplug_host_sees_births_data_reconnects_rebirths_and_the_death() {
    let Some(broker_bin) = mosquitto() else {
        println!(
            "SKIPPED sparkplug over MQTT: mosquitto not installed (apt-get install mosquitto)"
        );
        return;
    };
    let py = match python() {
        Ok(p) => p,
        Err(e) => {
            println!("SKIPPED sparkplug over MQTT: no python with paho-mqtt and the schema: {e}");
            return;
        }
    };
    let mut hil = Hil::new("spb", 10.0, 50.0);
    let node = format!("node-{}", hil.line_id);
    let broker_port = free_tcp();
    let mut broker = start_broker(&broker_bin, &hil.dir, broker_port, 1);
    let mut host = Host::start(&py, broker_port, GROUP, &hil.dir);
    host.wait(0, "its connection", |v| v["event"] == "connected");
    let gate = Gate::new(broker_port);
    for (k, v) in [
        ("sparkplug.enabled", toml::Value::from(true)),
        ("sparkplug.port", (gate.port as i64).into()),
        ("sparkplug.group_id", GROUP.into()),
        ("sparkplug.edge_node_id", node.clone().into()),
        ("sparkplug.keepalive_s", 2.0.into()),
        ("sparkplug.reconnect_min_s", 0.2.into()),
        ("sparkplug.reconnect_max_s", 0.5.into()),
        ("sparkplug.disconnected_alarm_s", 1.0.into()),
        ("sparkplug.node_data_s", 1.0.into()),
    ] {
        set(&mut hil.rt, k, v);
    }
    hil.write();
    let _plant = hil.start_plant(&[]);
    let mut rt = hil.start_runtime(&["run"], "runtime");

    // Births: NBIRTH (bdSeq, the rebirth metric), then DBIRTH naming every metric.
    let nb = host.wait(0, "NBIRTH", is("NBIRTH"));
    let all = host.all();
    assert_eq!(all[nb]["topic"], format!("spBv1.0/{GROUP}/NBIRTH/{node}"));
    // bdSeq counts the CONNECTs tried from 0: a first attempt that finds the broker not yet
    // listening (seen on a loaded CI host) makes the first birth's 1; the session's death must
    // carry whatever the birth said, and later sessions more.
    let bd0 = metric(&all[nb], "bdSeq").and_then(Value::as_u64).unwrap();
    assert!(bd0 <= 3, "bdSeq of the first birth: {bd0}");
    assert_eq!(
        metric(&all[nb], "Node Control/Rebirth"),
        Some(&Value::from(false))
    );
    let db = host.wait(nb, "DBIRTH", is("DBIRTH"));
    let dbirth = &host.all()[db];
    assert_eq!(
        dbirth["topic"],
        format!("spBv1.0/{GROUP}/DBIRTH/{node}/{}", hil.line_id)
    );
    for m in dbirth["metrics"].as_array().unwrap() {
        assert!(
            m["named"] == true && m["alias"].is_u64() && m["datatype"].as_u64() > Some(0),
            "a birth defines each metric: {m}"
        );
    }
    let sent = metric(dbirth, "Zones/Sent pct").and_then(Value::as_array);
    let zones = hil.rt["line"]["zones"].as_integer().unwrap_or(49) as usize;
    if let Some(s) = sent {
        assert_eq!(s.len(), zones, "one sent setpoint per zone");
    }
    for name in [
        "Statistics/Raw 2sigma pct",
        "Statistics/Filtered 2sigma pct",
        "Statistics/CD 2sigma pct",
        "Zones/Mode",
        "Alarms/Active",
        "Alarms/sparkplug-disconnected",
    ] {
        assert!(metric(dbirth, name).is_some(), "DBIRTH lacks {name}");
    }

    // Data: by alias only; the host's 2σ for a traverse is the socket's for it.
    let mut at = host.wait(db, "DDATA", is("DDATA"));
    let d = &host.all()[at];
    assert!(
        d["metrics"]
            .as_array()
            .unwrap()
            .iter()
            .all(|m| m["named"] == false),
        "DDATA by alias: {d}"
    );
    let profile = wait_for(Duration::from_secs(20), || {
        let p = ctl(&hil, &["profile"])?;
        (p["profiles"].as_u64()? > 3).then_some(p)
    })
    .expect("the socket serves the profile");
    let seq = profile["profiles"].as_u64().unwrap();
    let mut current = std::collections::BTreeMap::<String, Value>::new();
    let found = wait_for(Duration::from_secs(20), || {
        for m in host
            .all()
            .iter()
            .filter(|m| is("DBIRTH")(m) || is("DDATA")(m))
        {
            for x in m["metrics"].as_array().unwrap() {
                current.insert(x["name"].as_str().unwrap().into(), x["value"].clone());
            }
            if current.get("Traverse/Sequence") == Some(&Value::from(seq)) {
                return Some(current.clone());
            }
        }
        None
    })
    .unwrap_or_else(|| panic!("no DDATA for traverse {seq}"));
    let socket_2s = profile["stats"]["raw_2sigma_pct"].as_f64().unwrap();
    let host_2s = found["Statistics/Raw 2sigma pct"].as_f64().unwrap();
    assert!(
        (socket_2s - host_2s).abs() <= 1e-9 * socket_2s.abs().max(1.0),
        "traverse {seq}: socket 2σ {socket_2s}, host {host_2s}"
    );

    // The broker goes away: sparkplug-disconnected after its time, samples dropped and counted.
    let before = host.all().len();
    broker.kill9();
    let alarm = wait_for(Duration::from_secs(20), || {
        let a = ctl(&hil, &["alarms"])?;
        a["alarms"]
            .as_array()?
            .iter()
            .any(|x| x["alarm"] == "sparkplug-disconnected" && x["active"] == true)
            .then_some(())
    });
    assert!(alarm.is_some(), "sparkplug-disconnected not raised");
    let status = ctl(&hil, &["status"]).expect("status");
    let sp = &status["services"]["sparkplug"];
    assert_eq!(sp["connected"], false, "{status}");
    wait_for(Duration::from_secs(10), || {
        let s = ctl(&hil, &["status"])?;
        (s["services"]["sparkplug"]["dropped"].as_u64()? > 0).then_some(())
    })
    .expect("traverses while the broker is away are counted as dropped");

    // Back: the host resubscribes first, then the runtime may reach it: new NBIRTH, larger
    // bdSeq (one more per CONNECT tried), then DBIRTH and data again.
    gate.shut();
    broker = start_broker(&broker_bin, &hil.dir, broker_port, 2);
    host.wait(before, "its reconnection", |v| v["event"] == "connected");
    let back = host.all().len();
    gate.open();
    let nb2 = host.wait(back, "NBIRTH after the restart", is("NBIRTH"));
    let bd2 = metric(&host.all()[nb2], "bdSeq")
        .and_then(Value::as_u64)
        .unwrap();
    assert!(
        bd2 > bd0,
        "bdSeq after a reconnect: {bd2} (first birth {bd0})"
    );
    host.wait(nb2, "DBIRTH after the restart", is("DBIRTH"));
    at = host.wait(nb2, "DDATA after the restart", is("DDATA"));
    wait_for(Duration::from_secs(10), || {
        let s = ctl(&hil, &["status"])?;
        let sp = &s["services"]["sparkplug"];
        (sp["connected"] == true && sp["reconnects"].as_u64()? >= 1).then_some(())
    })
    .expect("status shows the reconnect");
    wait_for(Duration::from_secs(20), || {
        let a = ctl(&hil, &["alarms"])?;
        let still = a["alarms"]
            .as_array()?
            .iter()
            .any(|x| x["alarm"] == "sparkplug-disconnected" && x["active"] == true);
        (!still).then_some(())
    })
    .expect("sparkplug-disconnected clears once a session stands");
    let table = Command::new(env!("CARGO_BIN_EXE_filmcdctl"))
        .arg("--socket")
        .arg(hil.path("control.sock"))
        .arg("status")
        .output()
        .unwrap();
    let table = String::from_utf8_lossy(&table.stdout);
    assert!(
        table
            .lines()
            .any(|l| l.starts_with("sparkplug") && l.contains("connected (bdSeq")),
        "filmcdctl status shows the publisher: {table}"
    );
    host.wait(nb2, "NDATA with the node's counters", |v| {
        is("NDATA")(v) && metric(v, "Sparkplug/Published").is_some()
    });

    // A host's rebirth request: NBIRTH again with the same bdSeq, seq from 0, then DBIRTH.
    host.send(&format!("rebirth {node}"));
    let nb3 = host.wait(at, "NBIRTH on rebirth", is("NBIRTH"));
    assert_eq!(
        metric(&host.all()[nb3], "bdSeq").and_then(Value::as_u64),
        Some(bd2),
        "a rebirth keeps the session's bdSeq"
    );
    let db3 = host.wait(nb3, "DBIRTH on rebirth", is("DBIRTH"));
    host.wait(db3, "DDATA after the rebirth", is("DDATA"));

    // The runtime killed outright: the broker delivers its will, NDEATH with that bdSeq.
    rt.kill9();
    let nd = host.wait(db3, "NDEATH", is("NDEATH"));
    let all = host.all();
    assert_eq!(all[nd]["topic"], format!("spBv1.0/{GROUP}/NDEATH/{node}"));
    assert_eq!(metric(&all[nd], "bdSeq").and_then(Value::as_u64), Some(bd2));

    // A runtime stopped with SIGTERM says goodbye itself: DDEATH, then NDEATH with its bdSeq
    // (a new process: 0 again), then DISCONNECT, so the broker sends no will after it.
    let mut rt = hil.start_runtime(&["run"], "runtime2");
    let nb4 = host.wait(nd, "NBIRTH of the restarted runtime", is("NBIRTH"));
    let db4 = host.wait(nb4, "its DBIRTH", is("DBIRTH"));
    rt.term().expect("the runtime ends on SIGTERM");
    let dd = host.wait(db4, "DDEATH", is("DDEATH"));
    let nd4 = host.wait(dd, "NDEATH after DDEATH", is("NDEATH"));
    // The new process's first session has bdSeq 0. Under load the test's gate has been seen
    // to hand the broker a second connection with the node's id at once, which takes over the
    // first; the node then reconnects with 1. Either way the goodbye carries the bdSeq of the
    // births of the session it ends.
    let sessions: Vec<String> = common::strip_ansi(&hil.read("runtime2.err"))
        .lines()
        .filter(|l| l.contains("sparkplug: connected"))
        .map(str::to_string)
        .collect();
    assert!(
        sessions.first().is_some_and(|l| l.contains("bd_seq=0")),
        "the restarted runtime's first session: {sessions:?}"
    );
    let all = host.all();
    let last_birth = (nb4..dd)
        .rev()
        .find(|&i| is("NBIRTH")(&all[i]))
        .unwrap_or(nb4);
    let bd4 = metric(&all[last_birth], "bdSeq").cloned();
    let logged = |l: &String| {
        let n = l.split("bd_seq=").nth(1)?;
        n.split(|c: char| !c.is_ascii_digit())
            .next()?
            .parse::<u64>()
            .ok()
    };
    assert_eq!(
        bd4.as_ref().and_then(Value::as_u64),
        sessions.last().and_then(logged),
        "the births' bdSeq is that of the runtime's last session: {sessions:?}"
    );
    assert_eq!(metric(&all[nd4], "bdSeq"), bd4.as_ref());
    // Keepalive 2 s: a will would come within about 3 s.
    std::thread::sleep(Duration::from_secs(4));
    let all = host.all();
    assert_eq!(
        all[nd4 + 1..].iter().filter(|v| is("NDEATH")(v)).count(),
        0,
        "a clean stop leaves no will to send"
    );
    check_seq(&all);
    assert!(
        all.iter().all(|v| v["event"] != "undecodable"),
        "every payload decodes with the schema"
    );

    // Sizes per message (docs/integration.md quotes them): min / median / max payload bytes.
    let size = |kind: &str| {
        let mut s: Vec<u64> = all
            .iter()
            .filter(|v| is_kind(v, kind))
            .filter_map(|v| v["size"].as_u64())
            .collect();
        s.sort_unstable();
        match (s.first(), s.get(s.len() / 2), s.last()) {
            (Some(a), Some(m), Some(b)) => format!("{a}/{m}/{b} ({} msgs)", s.len()),
            _ => "none".into(),
        }
    };
    println!("sparkplug payload bytes at {zones} zones, min/median/max:");
    for kind in ["NBIRTH", "DBIRTH", "DDATA", "NDATA", "DDEATH", "NDEATH"] {
        println!("  {kind} {}", size(kind));
    }
    drop(broker);
}

fn is_kind(v: &Value, kind: &str) -> bool {
    v["event"] == "message" && v["type"] == kind
}
