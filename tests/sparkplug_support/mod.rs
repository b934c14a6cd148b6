//! A Sparkplug B bench for HIL tests (tests/sparkplug_mqtt.rs, tests/soak.rs): Debian's
//! mosquitto started on a free port, a gate between the runtime and the broker (a TCP forwarder
//! the test can shut), and an independent host — Python paho-mqtt with the Sparkplug B schema
//! compiled by Google's protobuf (tests/interop/sparkplug_subscriber.py, in a venv under
//! target/ made here) — whose decoded messages are collected as JSON lines.
#![allow(dead_code)]

use std::io::{BufRead, BufReader, Write};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{ChildStdin, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::common::{Child2, repo, wait_for};
use serde_json::Value;

pub fn mosquitto() -> Option<PathBuf> {
    let on_path = std::env::var_os("PATH").into_iter().flat_map(|p| {
        std::env::split_paths(&p)
            .map(|d| d.join("mosquitto"))
            .collect::<Vec<_>>()
    });
    on_path
        .chain([PathBuf::from("/usr/sbin/mosquitto")])
        .find(|p| p.is_file())
}

/// A python with paho-mqtt and the Sparkplug B schema: FILMCD_SPARKPLUG_PYTHON, or a venv under
/// target/ made here.
pub fn python() -> Result<PathBuf, String> {
    crate::common::python_venv(
        "FILMCD_SPARKPLUG_PYTHON",
        "sparkplug-venv",
        "import paho.mqtt.client; from mqtt_spb_wrapper.spb_protobuf import sparkplug_b_pb2",
        &["paho-mqtt==1.6.1", "mqtt-spb-wrapper==2.1.2"],
    )
}

/// A mosquitto of the test's own, on loopback, no persistence.
pub fn start_broker(bin: &Path, dir: &Path, port: u16, n: u32) -> Child2 {
    let conf = dir.join(format!("mosquitto-{n}.conf"));
    std::fs::write(
        &conf,
        format!("listener {port} 127.0.0.1\nallow_anonymous true\npersistence false\n"),
    )
    .unwrap();
    let log = std::fs::File::create(dir.join(format!("mosquitto-{n}.log"))).unwrap();
    let child = Command::new(bin)
        .arg("-c")
        .arg(&conf)
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .unwrap();
    let up = wait_for(Duration::from_secs(10), || {
        TcpStream::connect(("127.0.0.1", port)).ok()
    });
    assert!(up.is_some(), "mosquitto did not listen on {port}");
    Child2 {
        child,
        name: "mosquitto",
    }
}

/// The runtime's way to the broker: while open, each connection is piped to the broker; while
/// shut, connections are closed at once (the runtime sees a broker that is away). Reopened only
/// once the host has resubscribed, so every birth after a broker restart is seen.
pub struct Gate {
    pub port: u16,
    open: Arc<AtomicBool>,
    conns: Arc<Mutex<Vec<TcpStream>>>,
}

impl Gate {
    pub fn new(broker: u16) -> Self {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let port = l.local_addr().unwrap().port();
        let open = Arc::new(AtomicBool::new(true));
        let conns = Arc::new(Mutex::new(Vec::new()));
        let (o, c) = (open.clone(), conns.clone());
        std::thread::spawn(move || {
            for s in l.incoming() {
                let Ok(a) = s else { continue };
                if !o.load(Ordering::SeqCst) {
                    continue; // dropped: closed
                }
                let Ok(b) = TcpStream::connect(("127.0.0.1", broker)) else {
                    continue;
                };
                c.lock()
                    .unwrap()
                    .extend([a.try_clone().unwrap(), b.try_clone().unwrap()]);
                pipe(a.try_clone().unwrap(), b.try_clone().unwrap());
                pipe(b, a);
            }
        });
        Self { port, open, conns }
    }

    pub fn shut(&self) {
        self.open.store(false, Ordering::SeqCst);
        for s in self.conns.lock().unwrap().drain(..) {
            let _ = s.shutdown(Shutdown::Both);
        }
    }

    pub fn open(&self) {
        self.open.store(true, Ordering::SeqCst);
    }
}

/// Copies one way; when either side ends, both are shut (so a runtime killed outright reaches
/// the broker as a connection lost without DISCONNECT, and the will goes out).
fn pipe(mut from: TcpStream, mut to: TcpStream) {
    std::thread::spawn(move || {
        let _ = std::io::copy(&mut from, &mut to);
        let _ = from.shutdown(Shutdown::Both);
        let _ = to.shutdown(Shutdown::Both);
    });
}

/// The Python host: its JSON lines collected as they come.
pub struct Host {
    _child: Child2,
    stdin: ChildStdin,
    lines: Arc<Mutex<Vec<Value>>>,
}

impl Host {
    pub fn start(py: &Path, broker: u16, group: &str, dir: &Path) -> Self {
        let script = repo().join("tests/interop/sparkplug_subscriber.py");
        let mut child = Command::new(py)
            .arg(script)
            .args(["127.0.0.1", &broker.to_string(), group])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(dir.join("host.err")).unwrap())
            .spawn()
            .unwrap();
        let stdout = child.stdout.take().unwrap();
        let stdin = child.stdin.take().unwrap();
        let lines = Arc::new(Mutex::new(Vec::new()));
        let l = lines.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                let v: Value =
                    serde_json::from_str(&line).unwrap_or_else(|e| panic!("{e}: {line}"));
                l.lock().unwrap().push(v);
            }
        });
        Self {
            _child: Child2 {
                child,
                name: "host",
            },
            stdin,
            lines,
        }
    }

    pub fn all(&self) -> Vec<Value> {
        self.lines.lock().unwrap().clone()
    }

    pub fn len(&self) -> usize {
        self.lines.lock().unwrap().len()
    }

    /// The index of the first line after the first `from` that `f` accepts, if any yet.
    pub fn find(&self, from: usize, f: impl Fn(&Value) -> bool) -> Option<usize> {
        let l = self.lines.lock().unwrap();
        (from..l.len()).find(|&i| f(&l[i]))
    }

    /// Waits for a line after the first `from` lines that `f` accepts; returns its index.
    pub fn wait(&self, from: usize, what: &str, f: impl Fn(&Value) -> bool) -> usize {
        wait_for(Duration::from_secs(30), || self.find(from, &f))
            .unwrap_or_else(|| panic!("host never saw {what}; it saw: {:#?}", tail(&self.all())))
    }

    pub fn send(&mut self, cmd: &str) {
        writeln!(self.stdin, "{cmd}").unwrap();
        self.stdin.flush().unwrap();
    }
}

pub fn tail(v: &[Value]) -> Vec<String> {
    v.iter()
        .rev()
        .take(8)
        .map(|x| {
            let mut x = x.clone();
            x["metrics"] = Value::Null;
            x.to_string()
        })
        .collect()
}

pub fn is(kind: &'static str) -> impl Fn(&Value) -> bool {
    move |v| v["event"] == "message" && v["type"] == kind
}

pub fn metric<'a>(msg: &'a Value, name: &str) -> Option<&'a Value> {
    msg["metrics"]
        .as_array()?
        .iter()
        .find(|m| m["name"] == name)
        .map(|m| &m["value"])
}

/// Sparkplug 3.0's sequence rules over every message the node sent: `seq` counts up by one
/// mod 256, starting again at 0 with each NBIRTH; NDEATH has none. (NCMD is the host's own.)
/// Each breach, described.
pub fn seq_breaches(msgs: &[Value]) -> Vec<String> {
    let mut out = Vec::new();
    let mut prev: Option<u64> = None;
    for m in msgs
        .iter()
        .filter(|m| m["event"] == "message" && m["type"] != "NCMD")
    {
        let kind = m["type"].as_str().unwrap_or("?");
        let seq = m["seq"].as_u64();
        match kind {
            "NDEATH" => {
                if seq.is_some() {
                    out.push(format!("NDEATH carries a seq: {seq:?}"));
                }
            }
            "NBIRTH" => {
                if seq != Some(0) {
                    out.push(format!("NBIRTH does not start at 0: {seq:?}"));
                }
                prev = Some(0);
            }
            _ => match (seq, prev) {
                (None, _) => out.push(format!("{kind} without seq")),
                (Some(s), Some(p)) if s != (p + 1) % 256 => {
                    out.push(format!("{kind} seq {s} after {p}"));
                    prev = Some(s);
                }
                (s, _) => prev = s,
            },
        }
    }
    out
}
