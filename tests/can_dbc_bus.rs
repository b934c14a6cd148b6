//! HIL: every frame on the die-bolt bus during a run decodes with the line's DBC by an
//! independent decoder — `cantools` from PyPI, joined to the plant's CAN hub through python-can's
//! `cannelloni` interface (tests/interop/cantools_bus_check.py, in a venv under target/ made
//! here) — with no unknown identifier and no value outside its signal's range. The DBC is
//! `filmcd dbc` for the run's own line.toml (the line PLC's status message included, as the line
//! takes its signals from it). Where the venv cannot be had, the test says SKIPPED with the
//! reason. (`tests/can_dbc.rs` checks the DBC against the Rust codec, parsed with `can-dbc`.)

mod common;

use std::io::{BufRead, BufReader, Read};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

use common::*;
use serde_json::Value;

/// A python with python-can, its cannelloni interface and cantools: FILMCD_CANTOOLS_PYTHON, or a
/// venv under target/ made here.
fn python() -> Result<PathBuf, String> {
    python_venv(
        "FILMCD_CANTOOLS_PYTHON",
        "cantools-venv",
        "import can, can_cannelloni, cantools",
        &[
            "python-can==4.6.1",
            "can-cannelloni==0.1.0",
            "cantools==45.1.0",
        ],
    )
}

#[test]
fn every_frame_on_the_bus_decodes_with_the_lines_dbc_by_cantools_within_range() {
    plant_bin();
    let py = match python() {
        Ok(p) => p,
        Err(e) => {
            println!("SKIPPED DBC bus check: no python with python-can and cantools: {e}");
            return;
        }
    };
    let mut hil = Hil::new("dbcbus", 10.0, 30.0);
    set(&mut hil.rt, "line_signals.source", "can");
    set(&mut hil.plant, "line_plc.enabled", true);
    hil.write();
    let dbc = hil.path("line.dbc");
    let out = Command::new(filmcd_bin())
        .args(["dbc", "--config"])
        .arg(&hil.runtime_cfg)
        .arg("--out")
        .arg(&dbc)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "filmcd dbc: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let hub = hil.rt["can"]["address"].as_str().unwrap().to_string();
    let _plant = hil.start_plant(&[]);
    // The hub listens once the plant is up; the runtime starts its nodes (NMT) and writes.
    wait_for(Duration::from_secs(10), || {
        std::net::TcpStream::connect(&hub).ok()
    })
    .expect("the plant's CAN hub never listened");
    // The checker joins first, so it sees the runtime start the nodes (NMT); then 8 s of wall
    // time, 240 s of line time: heartbeats, status, the PLC's status, setpoints.
    let script = repo().join("tests/interop/cantools_bus_check.py");
    let mut child = Command::new(&py)
        .arg(script)
        .arg(&hub)
        .arg(&dbc)
        .arg("8")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    stdout.read_line(&mut line).unwrap();
    assert_eq!(line.trim(), "READY", "the checker did not join the hub");
    std::thread::sleep(Duration::from_millis(300));
    let mut rt = hil.start_runtime(&["run"], "runtime");
    let mut rest = String::new();
    stdout.read_to_string(&mut rest).unwrap();
    let out = child.wait_with_output().unwrap();
    let out = std::process::Output {
        stdout: rest.into_bytes(),
        ..out
    };
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "cantools check failed: {stderr}");
    let r: Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)));
    eprintln!("cantools on the bus: {r}");
    assert!(rt.alive(), "the runtime ended during the run");
    assert_eq!(
        r["unknown"],
        serde_json::json!({}),
        "unknown identifiers: {r}"
    );
    assert_eq!(r["undecodable"], serde_json::json!([]), "{r}");
    assert_eq!(r["out_of_range"], serde_json::json!([]), "{r}");
    let seen = |prefix: &str| {
        r["by_message"]
            .as_object()
            .is_some_and(|m| m.keys().any(|k| k.starts_with(prefix)))
    };
    for kind in [
        "Setpoints_RPDO1_",
        "Status_TPDO1_",
        "Heartbeat_",
        "NMT_Command",
        "Line",
    ] {
        assert!(seen(kind), "no {kind} frame decoded: {r}");
    }
    assert!(r["frames"].as_u64() > Some(1000), "{r}");
}
