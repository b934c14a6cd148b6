//! HIL test of the OPC UA server against an independent client: plant and runtime as separate
//! processes with `[opcua]` on a free port, and Python asyncua (PyPI, in a venv under target/
//! made here; tests/interop/opcua_client.py) as the SCADA. Over Basic256Sha256 with sign and
//! encrypt, the client is first refused until its certificate is moved from the server's
//! rejected/ to trusted/ (as a commissioning engineer would), is refused without a user, then
//! as the operator browses the line, reads the lane profile, sees the raw 2σ change by
//! subscription, writes a zone's mode and manual setpoint — checked through `filmcdctl zones` and
//! the audit trail — and receives the alarm event when the plant stops; a viewer's write is
//! refused. A second bench allows anonymous reads on a server of 4 sessions with 1 kept for
//! operators: 3 sessions without a user read and may not write, the 4th and a viewer are refused
//! the kept slot, the operator gets it, and a closed session frees its slot. Where the venv
//! cannot be had, the tests say SKIPPED with the reason.

mod common;
mod hmi_common;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::*;
use hmi_common::{OPERATOR, VIEWER, add_user};
use serde_json::Value;

fn python() -> Result<PathBuf, String> {
    python_venv(
        "FILMCD_OPCUA_PYTHON",
        "opcua-venv",
        "import asyncua, cryptography",
        &["asyncua==2.1.0"],
    )
}

fn script() -> PathBuf {
    repo().join("tests/interop/opcua_client.py")
}

/// The client's arguments for this bench.
fn args(hil: &Hil, port: u16) -> Vec<String> {
    [
        "--url",
        &format!("opc.tcp://127.0.0.1:{port}/"),
        "--dir",
        &hil.dir.display().to_string(),
        "--line",
        &hil.line_id,
        "--user",
        OPERATOR.0,
        "--password",
        OPERATOR.1,
        "--viewer",
        VIEWER.0,
        "--viewer-password",
        VIEWER.1,
        "--zone-name",
        "Zone_07",
        "--setpoint",
        "42.5",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

/// One step of the client run to its end; its last JSON line.
fn step(py: &Path, hil: &Hil, port: u16, name: &str) -> Value {
    let out = Command::new(py)
        .arg(script())
        .arg(name)
        .args(args(hil, port))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let last = text
        .lines()
        .rev()
        .find_map(|l| serde_json::from_str(l).ok());
    last.unwrap_or_else(|| {
        panic!(
            "{name}: no result; stderr: {}",
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

/// The client's lines as they come, from a run that the test acts on midway.
struct Running {
    // Killed when the test ends (drop), whatever the test saw.
    _child: Child2,
    lines: Arc<Mutex<Vec<Value>>>,
}

impl Running {
    fn start(py: &Path, hil: &Hil, port: u16, name: &str) -> Self {
        let mut child = Command::new(py)
            .arg(script())
            .arg(name)
            .args(args(hil, port))
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(hil.path(&format!("client-{name}.err"))).unwrap())
            .spawn()
            .unwrap();
        let stdout = child.stdout.take().unwrap();
        let lines = Arc::new(Mutex::new(Vec::new()));
        let l = lines.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if let Ok(v) = serde_json::from_str::<Value>(&line) {
                    l.lock().unwrap().push(v);
                }
            }
        });
        Self {
            _child: Child2 {
                child,
                name: "asyncua client",
            },
            lines,
        }
    }

    fn wait(&self, key: &str, secs: u64) -> Value {
        wait_for(Duration::from_secs(secs), || {
            self.lines
                .lock()
                .unwrap()
                .iter()
                .find(|v| v.get(key).is_some())
                .cloned()
        })
        .unwrap_or_else(|| {
            panic!(
                "no {key:?} from the client: {:?}",
                self.lines.lock().unwrap()
            )
        })
    }
}

/// A bench with the server on: plant and runtime started, the server serving, and the
/// client's certificate trusted the way an engineer does it (first refused, then moved from
/// rejected/ to trusted/). `extra`: more `[opcua]` keys.
struct Bench {
    hil: Hil,
    plant: Child2,
    _rt: Child2,
    port: u16,
}

fn bench(py: &Path, tag: &str, extra: &[(&str, toml::Value)]) -> Bench {
    let mut hil = Hil::new(tag, 10.0, 50.0);
    let users = hil.path("users.toml");
    add_user(&users, OPERATOR.0, "operator", OPERATOR.1);
    add_user(&users, VIEWER.0, "viewer", VIEWER.1);
    let port = free_tcp();
    let pki = hil.path("opcua-pki");
    for (k, v) in [
        ("opcua.enabled", toml::Value::from(true)),
        ("opcua.port", (port as i64).into()),
        ("opcua.users_file", users.display().to_string().into()),
        ("opcua.pki_dir", pki.display().to_string().into()),
        ("gauge.stale_timeout_s", 1.0.into()),
    ]
    .into_iter()
    .chain(extra.iter().cloned())
    {
        set(&mut hil.rt, k, v);
    }
    hil.write();
    let plant = hil.start_plant(&[]);
    let rt = hil.start_runtime(&["run"], "runtime");
    // The first start makes the server's RSA key pair: seconds in a debug build.
    wait_for(Duration::from_secs(180), || {
        hil.read("runtime.err")
            .contains("opcua serving")
            .then_some(())
    })
    .unwrap_or_else(|| panic!("the server does not start: {}", hil.read("runtime.err")));
    assert!(
        pki.join("own/cert.der").is_file(),
        "the server made its certificate"
    );

    // An unknown client certificate is refused and kept for the engineer to trust.
    let probe = step(py, &hil, port, "probe");
    assert_eq!(probe["connected"], false, "{probe}");
    println!("untrusted: {probe}");
    let rejected: Vec<PathBuf> = std::fs::read_dir(pki.join("rejected"))
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    assert_eq!(
        rejected.len(),
        1,
        "the client's certificate in rejected/: {probe}"
    );
    let name = rejected[0].file_name().unwrap();
    std::fs::rename(&rejected[0], pki.join("trusted").join(name)).unwrap();
    Bench {
        hil,
        plant,
        _rt: rt,
        port,
    }
}

fn venv_or_skip(what: &str) -> Option<PathBuf> {
    match python() {
        Ok(p) => Some(p),
        Err(e) => {
            println!("SKIPPED {what}: no python with asyncua: {e}");
            None
        }
    }
}

#[test]
fn a_scada_client_browses_subscribes_writes_as_operator_and_is_refused_otherwise() {
    let Some(py) = venv_or_skip("opcua server") else {
        return;
    };
    let Bench {
        hil,
        mut plant,
        _rt,
        port,
    } = bench(&py, "opcua", &[]);

    // Trusted now, but without a user: anonymous sessions are off by default.
    let anon = step(&py, &hil, port, "anonymous");
    assert_eq!(anon["connected"], false, "{anon}");
    println!("anonymous: {anon}");
    let wrong = step(&py, &hil, port, "wrongpass");
    assert_eq!(wrong["connected"], false, "{wrong}");
    println!("wrong password: {wrong}");

    let viewer = step(&py, &hil, port, "viewer");
    assert_eq!(viewer["connected"], true, "{viewer}");
    assert_eq!(viewer["write"], "BadUserAccessDenied", "{viewer}");

    let main = Running::start(&py, &hil, port, "main");
    let browse = main.wait("browse", 60);
    assert_eq!(
        browse["browse"],
        serde_json::json!(["Controller", "Profile", "Statistics", "Zones"])
    );
    let zones = hil.rt["line"]["zones"].as_integer().unwrap() as u64;
    assert_eq!(browse["zones"], zones);
    assert_eq!(browse["first_zone"], "Zone_01");
    let lanes = hil.rt["line"]["lanes"].as_integer().unwrap() as u64;
    let profile = main.wait("lane_profile", 60);
    assert_eq!(profile["lane_profile"], lanes, "{profile}");
    assert_eq!(profile["value_rank"], 1, "{profile}");
    let sigma = main.wait("two_sigma", 90);
    assert_eq!(
        sigma["changed"], true,
        "the 2σ changes with the traverses: {sigma}"
    );

    let w = main.wait("write_mode", 60);
    assert_eq!(w["write_mode"], "Good", "{w}");
    assert_eq!(w["write_setpoint"], "Good", "{w}");
    assert_eq!(w["write_out_of_range"], "BadOutOfRange", "{w}");
    assert_eq!(w["write_read_only"], "BadNotWritable", "{w}");
    assert_eq!(w["read_back"], true, "{w}");
    let z = hil.ctl(&["zones"]);
    let z: Value = serde_json::from_slice(&z.stdout).unwrap();
    let z7 = &z["zones"][6];
    assert_eq!(z7["mode"], "manual", "{z7}");
    assert_eq!(z7["manual_pct"], 42.5, "{z7}");
    let audit = hil.audit_rows();
    let by_opcua: Vec<&Value> = audit
        .iter()
        .filter(|r| r["who"] == format!("opcua user {}", OPERATOR.0))
        .collect();
    assert!(
        by_opcua
            .iter()
            .any(|r| r["change"] == "set-zone-mode" && r["outcome"] == "applied")
            && by_opcua.iter().any(|r| r["change"] == "set-zone-setpoint"
                && r["new"].as_str().is_some_and(|n| n.contains("42.5"))),
        "the writes are audited under the user's name: {audit:?}"
    );

    // The plant stops: gauge-stale and heater-node-silent are raised and reach the client as
    // events.
    main.wait("waiting", 30);
    plant.kill9();
    let done = main.wait("done", 90);
    println!("events: {}", done["events"]);
    let events = done["events"].as_array().cloned().unwrap_or_default();
    let stale = events.iter().find(|e| e["source"] == "gauge-stale");
    let stale = stale.unwrap_or_else(|| panic!("no gauge-stale event: {done}"));
    // The heaters went silent with the plant: raised with the gauge's alarm or within a cycle
    // of it, the two must both arrive (an event queue of one would keep only the newer).
    assert!(
        events.iter().any(|e| e["source"] == "heater-node-silent"),
        "no heater-node-silent event: {done}"
    );
    assert!(
        stale["message"]
            .as_str()
            .is_some_and(|m| m.contains("raised")),
        "{stale}"
    );
    assert!(stale["severity"].as_u64() >= Some(300), "{stale}");
    let status = hil.ctl(&["status"]);
    let status: Value = serde_json::from_slice(&status.stdout).unwrap();
    let ua = &status["services"]["opcua"];
    assert!(ua["writes_applied"].as_u64() >= Some(2), "{status}");
    assert!(ua["refused_logins"].as_u64() >= Some(1), "{status}");
    drop(main);
}

#[test]
fn viewers_and_anonymous_sessions_leave_the_operators_slots_free() {
    let Some(py) = venv_or_skip("opcua session limits") else {
        return;
    };
    // 4 sessions, 1 kept for operators: sessions without a user or a viewer's get 3.
    let b = bench(
        &py,
        "opcua-slots",
        &[
            ("opcua.anonymous_read", true.into()),
            ("opcua.max_sessions", 4.into()),
            ("opcua.reserved_operator_sessions", 1.into()),
            ("opcua.reserved_engineer_sessions", 0.into()),
        ],
    );
    // Values are there once the first traverse is published.
    wait_for(Duration::from_secs(60), || {
        let z = b.hil.ctl(&["profile"]);
        z.status.success().then_some(())
    });
    let crowd = step(&py, &b.hil, b.port, "crowd");
    println!("crowd: {crowd}");
    assert_eq!(crowd["anonymous"], 3, "{crowd}");
    assert_eq!(crowd["anonymous_refused"], "BadTooManySessions", "{crowd}");
    let lanes = b.hil.rt["line"]["lanes"].as_integer().unwrap() as u64;
    assert_eq!(
        crowd["anonymous_read"], lanes,
        "anonymous sessions read: {crowd}"
    );
    assert_eq!(crowd["anonymous_write"], "BadUserAccessDenied", "{crowd}");
    assert_eq!(crowd["viewer_while_full"], "BadTooManySessions", "{crowd}");
    assert_eq!(crowd["operator_while_full"], "Good", "{crowd}");
    assert!(crowd["operator_read"].as_f64().is_some(), "{crowd}");
    assert_eq!(crowd["viewer_after_close"], "Good", "{crowd}");
    let status = b.hil.ctl(&["status"]);
    let status: Value = serde_json::from_slice(&status.stdout).unwrap();
    let refused = status["services"]["opcua"]["refused_sessions"].as_u64();
    assert!(refused >= Some(2), "{status}");
    let log = b.hil.read("runtime.err");
    assert!(
        log.contains("are taken"),
        "the refusals reach the audit target"
    );
}
