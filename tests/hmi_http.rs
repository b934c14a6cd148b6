//! HIL tests of the web HMI over HTTP (plant and runtime as processes): access control, CSRF,
//! operator actions through the socket's checks and audit, connection limits per role, the
//! metrics endpoint (checked by `promtool`) and HTTPS.

mod common;
mod hmi_common;

use std::io::{Read, Write};
use std::net::TcpStream;
use std::process::Command as Proc;
use std::time::Duration;

use common::*;
use hmi_common::*;
use serde_json::{Value, json};

fn ctl(hil: &Hil, args: &[&str]) -> Value {
    let out = Proc::new(env!("CARGO_BIN_EXE_filmcdctl"))
        .arg("--socket")
        .arg(hil.path("control.sock"))
        .arg("--json")
        .args(args)
        .output()
        .unwrap();
    serde_json::from_slice(&out.stdout).unwrap_or(Value::Null)
}

fn bench(tag: &str) -> (Hil, String, Child2, Child2) {
    let mut hil = Hil::new(tag, 10.0, 10.0);
    let base = enable_hmi(&mut hil);
    let plant = hil.start_plant(&[]);
    let rt = hil.start_runtime(&["run"], "runtime");
    wait_ready(&hil, &base);
    (hil, base, plant, rt)
}

#[test]
fn hmi_operator_actions_go_through_the_socket_checks_and_are_audited() {
    let (hil, base, _plant, _rt) = bench("hmiact");
    let anon = Http::new(&base);
    assert_eq!(anon.get("/api/frame").0, 401, "no session, no data");
    let mut bad = Http::new(&base);
    let (s, v) = bad.login(OPERATOR.0, "wrong password");
    assert_eq!(
        (s, v["error"]["code"].as_str()),
        (401, Some("unauthorised"))
    );

    // A viewer reads but is refused a change with the socket's own code.
    let mut viewer = Http::new(&base);
    assert_eq!(viewer.login(VIEWER.0, VIEWER.1).0, 200);
    assert_eq!(viewer.get("/api/frame").0, 200);
    let (s, v) = viewer.command(json!({"cmd": "set-zone-mode", "zones": 7, "mode": "manual"}));
    assert_eq!(
        (s, v["error"]["code"].as_str()),
        (403, Some("forbidden")),
        "{v}"
    );

    let mut op = Http::new(&base);
    assert_eq!(op.login(OPERATOR.0, OPERATOR.1).0, 200);
    let manual = json!({"cmd": "set-zone-mode", "zones": 7, "mode": "manual"});
    // Forged requests: no CSRF token, or another site's origin.
    let (s, v) = op.post("/api/command", &manual, false, &[]);
    assert_eq!(
        (s, v["error"]["code"].as_str()),
        (403, Some("forbidden")),
        "{v}"
    );
    let (s, _) = op.post(
        "/api/command",
        &manual,
        true,
        &[("Origin", "http://evil.example")],
    );
    assert_eq!(s, 403, "a cross-origin post is refused");
    let z = ctl(&hil, &["zones"]);
    assert_eq!(z["zones"][6]["mode"], "auto", "nothing changed yet: {z}");

    let (s, v) = op.command(manual);
    assert_eq!(s, 200, "{v}");
    let (s, v) = op.command(json!({"cmd": "set-zone-setpoint", "zones": 7, "setpoint_pct": 48.5}));
    assert_eq!(s, 200, "{v}");
    let z = ctl(&hil, &["zones"]);
    assert_eq!(z["zones"][6]["mode"], "manual", "{z}");
    assert_eq!(z["zones"][6]["manual_pct"], 48.5, "{z}");
    // Refusals keep the socket's codes.
    let (s, v) = op.command(json!({"cmd": "set-zone-setpoint", "zones": 7, "setpoint_pct": 120}));
    assert_eq!(
        (s, v["error"]["code"].as_str()),
        (400, Some("out-of-range")),
        "{v}"
    );
    let (s, v) = op.command(json!({"cmd": "set-zone-setpoint", "zones": 8, "setpoint_pct": 40}));
    assert_eq!(
        (s, v["error"]["code"].as_str()),
        (409, Some("not-manual")),
        "{v}"
    );
    let (s, _) = op.command(json!({"cmd": "status"}));
    assert_eq!(s, 400, "reads are not posted");

    // Audited like a socket command: who (the HMI user), what, old → new.
    let log = wait_for(Duration::from_secs(5), || {
        let l = hil.read("runtime.err");
        l.contains("set-zone-setpoint").then_some(l)
    })
    .expect("audit record");
    let line = log
        .lines()
        .find(|l| l.contains("set-zone-setpoint") && l.contains("applied"))
        .unwrap_or_else(|| panic!("no applied audit record: {log}"));
    assert!(line.contains("ana") && line.contains("hmi"), "{line}");
    assert!(line.contains("48.5"), "{line}");
}

/// Opens an event stream and reads its first frame, then holds the connection without reading.
fn stalled_stream(base: &str, cookie: &str) -> Option<TcpStream> {
    let addr = base.trim_start_matches("http://");
    let mut s = TcpStream::connect(addr).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
    write!(
        s,
        "GET /api/events HTTP/1.1\r\nHost: {addr}\r\nCookie: {cookie}\r\nAccept: text/event-stream\r\n\r\n"
    )
    .ok()?;
    let mut buf = [0u8; 512];
    let n = s.read(&mut buf).ok()?;
    let head = String::from_utf8_lossy(&buf[..n]);
    head.starts_with("HTTP/1.1 200").then_some(s)
}

#[test]
fn viewers_and_idle_clients_never_lock_an_operator_out() {
    let mut hil = Hil::new("hmilimit", 10.0, 10.0);
    let base = enable_hmi(&mut hil);
    set(&mut hil.rt, "hmi.max_streams", 8_i64);
    set(&mut hil.rt, "hmi.reserved_operator_streams", 2_i64);
    set(&mut hil.rt, "hmi.reserved_engineer_streams", 1_i64);
    set(&mut hil.rt, "hmi.max_connections", 64_i64);
    set(&mut hil.rt, "hmi.header_timeout_s", 2.0);
    hil.write();
    let _plant = hil.start_plant(&[]);
    let _rt = hil.start_runtime(&["run"], "runtime");
    wait_ready(&hil, &base);

    let mut viewer = Http::new(&base);
    viewer.login(VIEWER.0, VIEWER.1);
    let cookie = viewer.cookie.clone().unwrap();
    // The viewers' share is 8 − 2 − 1 = 5 streams; all taken and never read.
    let held: Vec<TcpStream> = (0..5)
        .map(|i| stalled_stream(&base, &cookie).unwrap_or_else(|| panic!("stream {i}")))
        .collect();
    assert!(
        stalled_stream(&base, &cookie).is_none(),
        "a sixth viewer stream must be refused"
    );
    let (_, refused) = viewer.get_json("/api/events");
    assert_eq!(
        refused["error"]["code"], "too-many-connections",
        "{refused}"
    );
    // And idle connections that never send a request line.
    let addr = base.trim_start_matches("http://").to_string();
    let idle: Vec<TcpStream> = (0..30)
        .map(|_| TcpStream::connect(&addr).unwrap())
        .collect();

    let mut op = Http::new(&base);
    assert_eq!(op.login(OPERATOR.0, OPERATOR.1).0, 200);
    let op_cookie = op.cookie.clone().unwrap();
    let op_stream = stalled_stream(&base, &op_cookie);
    assert!(
        op_stream.is_some(),
        "an operator's stream uses the reserved slots"
    );
    let (s, v) = op.command(json!({"cmd": "set-zone-mode", "zones": "3-4", "mode": "manual"}));
    assert_eq!(s, 200, "{v}");
    assert_eq!(ctl(&hil, &["zones"])["zones"][2]["mode"], "manual");

    // The cycle kept running beside the stalled viewers.
    let c0 = ctl(&hil, &["status"])["cycle"].as_u64().unwrap_or(0);
    std::thread::sleep(Duration::from_millis(500));
    let c1 = ctl(&hil, &["status"])["cycle"].as_u64().unwrap_or(0);
    assert!(c1 > c0 + 10, "cycles {c0} → {c1}");
    // Idle connections are dropped after the header timeout.
    std::thread::sleep(Duration::from_secs(3));
    let mut probe = idle.into_iter().next().unwrap();
    probe
        .set_read_timeout(Some(Duration::from_secs(2)))
        .unwrap();
    let mut b = [0u8; 64];
    let r = probe.read(&mut b);
    assert!(
        matches!(r, Ok(0)),
        "an idle connection is closed by the server after the header timeout, got {r:?}"
    );
    drop(held);
}

fn promtool() -> Option<std::path::PathBuf> {
    ["/usr/bin/promtool", "/usr/local/bin/promtool"]
        .iter()
        .map(std::path::PathBuf::from)
        .find(|p| p.exists())
}

#[test]
fn metrics_pass_promtool_and_cover_tasks_zones_and_alarms() {
    let (hil, base, _plant, _rt) = bench("hmimetrics");
    let h = Http::new(&base);
    // Past a few traverses and a statistics publication, so every family has values.
    wait_for(Duration::from_secs(40), || {
        let t = h.get("/metrics").1;
        (t.contains("filmcd_traverse_age_seconds") && t.contains("filmcd_cycles_total"))
            .then_some(())
    })
    .unwrap_or_else(|| panic!("no traverse or cycle metrics: {}", hil.read("runtime.err")));
    let (s, text) = h.get("/metrics");
    assert_eq!(s, 200);
    for needle in [
        "filmcd_build_info{",
        "filmcd_cycle_start_latency_seconds_bucket{le=\"+Inf\"}",
        "filmcd_task_execution_seconds_bucket{task=\"control\"",
        "filmcd_cycle_overruns_total",
        "filmcd_cd_two_sigma_ratio{kind=\"filtered\"}",
        "filmcd_traverse_age_seconds",
        "filmcd_zone_setpoint_ratio{zone=\"49\",kind=\"sent\"}",
        "filmcd_zone_state{zone=\"1\",state=\"edge\"} 1",
        "filmcd_alarms_active{alarm=\"gauge-stale\"} 0",
        "filmcd_can_frames_sent_total",
        "filmcd_scanner_frames_received_total",
    ] {
        assert!(text.contains(needle), "missing {needle} in:\n{text}");
    }
    assert!(!text.contains("lane="), "lanes are never labels");
    let om = {
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .build()
            .into();
        let mut r = agent
            .get(format!("{base}/metrics"))
            .header("Accept", "application/openmetrics-text;version=1.0.0")
            .call()
            .unwrap();
        let ct = r
            .headers()
            .get("content-type")
            .and_then(|v| v.to_str().ok())
            .unwrap_or("")
            .to_string();
        assert!(ct.starts_with("application/openmetrics-text"), "{ct}");
        r.body_mut().read_to_string().unwrap()
    };
    assert!(om.ends_with("# EOF\n"), "OpenMetrics ends with # EOF");
    let Some(tool) = promtool() else {
        println!("promtool check SKIPPED: promtool is not installed (Debian package prometheus)");
        return;
    };
    let mut c = Proc::new(tool)
        .args(["check", "metrics"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    c.stdin.take().unwrap().write_all(text.as_bytes()).unwrap();
    let out = c.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "promtool check metrics: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// (predicted, filtered) of the trend points that carry both.
fn predicted_and_filtered(trend: &[Value]) -> Vec<(f64, f64)> {
    trend
        .iter()
        .filter_map(|p| {
            Some((
                p["predicted_2sigma_pct"].as_f64()?,
                p["filtered_2sigma_pct"].as_f64()?,
            ))
        })
        .collect()
}

/// The trends carry the controller model's predicted steady-state 2σ beside the measured one.
/// On the shipped line the controller's model is the plant's die response, so once the loop
/// has settled the measured filtered 2σ is not far above what the model predicts for the
/// targets, and not far below it either; a prediction in the wrong units or of the wrong
/// profile leaves that band.
#[test]
fn the_trend_carries_the_controller_models_predicted_two_sigma_near_or_below_the_measured() {
    let (hil, base, _plant, _rt) = bench("hmipredict");
    let mut viewer = Http::new(&base);
    viewer.login(VIEWER.0, VIEWER.1);
    const SETTLED: usize = 10;
    let trend = wait_for(Duration::from_secs(240), || {
        let (_, h) = viewer.get_json("/api/history");
        let t = h["trend"].as_array()?.clone();
        (predicted_and_filtered(&t).len() >= 2 * SETTLED).then_some(t)
    })
    .unwrap_or_else(|| {
        let (_, h) = viewer.get_json("/api/history");
        panic!(
            "no predicted 2σ in {SETTLED} trend points: {}\n{}",
            h["trend"],
            hil.read("runtime.err")
        )
    });
    let pairs = predicted_and_filtered(&trend);
    let last = &pairs[pairs.len() - SETTLED..];
    let mean = |f: fn(&(f64, f64)) -> f64| last.iter().map(f).sum::<f64>() / SETTLED as f64;
    let (predicted, filtered) = (mean(|p| p.0), mean(|p| p.1));
    println!("settled: predicted 2σ {predicted:.4} %, filtered 2σ {filtered:.4} %, {last:?}");
    // Settled on a model close to the plant, the measured 2σ sits near the prediction: not a
    // fraction of it (a prediction in the wrong units), nor far below it.
    assert!(
        predicted >= 0.5 * filtered,
        "{predicted} vs {filtered}: {last:?}"
    );
    assert!(
        predicted <= filtered * 1.1 + 0.02,
        "the model's prediction {predicted} % above the measured filtered {filtered} %: {last:?}"
    );
    // A quantity of its own, not a copy of the measured one.
    assert!(last.iter().any(|(p, f)| (p - f).abs() > 1e-6), "{last:?}");
    // The socket's status and the metrics carry it too.
    let st = ctl(&hil, &["status"]);
    assert!(st["predicted_2sigma_pct"].as_f64().is_some(), "{st}");
    let text = viewer.get("/metrics").1;
    assert!(
        text.contains("filmcd_cd_predicted_two_sigma_ratio "),
        "{text}"
    );
}

fn which(tool: &str) -> bool {
    Proc::new("sh")
        .args(["-c", &format!("command -v {tool}")])
        .output()
        .is_ok_and(|o| o.status.success())
}

#[test]
fn the_hmi_serves_https_only_with_a_configured_certificate() {
    if !which("openssl") || !which("curl") {
        println!("HTTPS test SKIPPED: openssl or curl is not installed");
        return;
    }
    let mut hil = Hil::new("hmitls", 10.0, 10.0);
    let base = enable_hmi(&mut hil);
    let (cert, key) = (hil.path("cert.pem"), hil.path("key.pem"));
    let ok = Proc::new("openssl")
        .args([
            "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1",
        ])
        .args(["-subj", "/CN=localhost", "-keyout"])
        .arg(&key)
        .arg("-out")
        .arg(&cert)
        .output()
        .unwrap();
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    set(&mut hil.rt, "hmi.tls_cert", cert.display().to_string());
    set(&mut hil.rt, "hmi.tls_key", key.display().to_string());
    hil.write();
    let _rt = hil.start_runtime(&["run"], "runtime");
    let https = base.replace("http://", "https://");
    let got = wait_for(Duration::from_secs(20), || {
        let o = Proc::new("curl")
            .args(["-sk", "-m", "5", "-c"])
            .arg(hil.path("cookies"))
            .args(["-H", "Content-Type: application/json", "-d"])
            .arg(format!(
                "{{\"user\":\"{}\",\"password\":\"{}\"}}",
                OPERATOR.0, OPERATOR.1
            ))
            .arg(format!("{https}/api/login"))
            .output()
            .ok()?;
        let v: Value = serde_json::from_slice(&o.stdout).ok()?;
        Some(v)
    })
    .unwrap_or_else(|| panic!("no HTTPS answer: {}", hil.read("runtime.err")));
    assert_eq!(got["ok"], true, "{got}");
    let cookies = hil.read("cookies");
    assert!(cookies.contains("filmcd_session"), "{cookies}");
    assert!(
        cookies.contains("TRUE"),
        "the cookie is Secure over HTTPS: {cookies}"
    );
    // Plain HTTP on the same port gets no answer.
    let plain = Proc::new("curl")
        .args(["-s", "-m", "3", &format!("{base}/api/me")])
        .output()
        .unwrap();
    assert!(
        !String::from_utf8_lossy(&plain.stdout).contains("unauthorised"),
        "plain HTTP must not be served"
    );
}

#[test]
fn a_bad_users_file_fails_the_start_with_its_name() {
    let mut hil = Hil::new("hmiusers", 10.0, 10.0);
    enable_hmi(&mut hil);
    std::fs::write(
        hil.path("hmi-users.toml"),
        "[[user]]\nname = \"ana\"\nrole = \"operator\"\npassword_hash = \"plain\"\n",
    )
    .unwrap();
    let mut rt = hil.start_runtime(&["run"], "runtime");
    let status = wait_for(Duration::from_secs(20), || {
        rt.child.try_wait().ok().flatten()
    })
    .expect("the runtime must refuse to start");
    assert!(!status.success());
    let err = hil.read("runtime.err");
    assert!(
        err.contains("hmi-users.toml") && err.contains("user[0].password_hash"),
        "{err}"
    );
}

#[test]
fn the_hmi_offers_the_recipes_and_only_an_engineer_may_load_one() {
    let mut hil = Hil::new("hmirecipe", 10.0, 10.0);
    set(
        &mut hil.rt,
        "recipes.dir",
        repo().join("runtime-config/recipes").display().to_string(),
    );
    let base = enable_hmi(&mut hil);
    let engineer = ("eve", "eve's long passphrase");
    add_user(
        &hil.path("hmi-users.toml"),
        engineer.0,
        "engineer",
        engineer.1,
    );
    let _plant = hil.start_plant(&[]);
    let _rt = hil.start_runtime(&["run"], "runtime");
    wait_ready(&hil, &base);
    let mut op = Http::new(&base);
    assert_eq!(op.login(OPERATOR.0, OPERATOR.1).0, 200);
    let (s, frame) = op.get_json("/api/frame");
    assert_eq!(s, 200);
    assert_eq!(
        frame["line"]["recipes"],
        json!(["edges-thin", "flat"]),
        "{frame}"
    );
    let load = json!({"cmd": "load-recipe", "name": "edges-thin"});
    let (s, v) = op.command(load.clone());
    assert_eq!(
        (s, v["error"]["code"].as_str()),
        (403, Some("forbidden")),
        "{v}"
    );
    let mut eng = Http::new(&base);
    assert_eq!(eng.login(engineer.0, engineer.1).0, 200);
    let (s, v) = eng.command(load);
    assert_eq!(s, 200, "{v}");
    assert_eq!(v["result"]["recipe"], "edges-thin");
    assert_eq!(ctl(&hil, &["status"])["recipe"], "edges-thin");
    let (s, v) = eng.command(json!({"cmd": "load-recipe", "name": "no-such"}));
    assert_eq!(
        (s, v["error"]["code"].as_str()),
        (400, Some("bad-argument")),
        "{v}"
    );
}

#[test]
fn the_trend_reads_the_historians_rows_for_a_longer_window() {
    let (hil, base, _plant, _rt) = bench("hmitrend");
    let mut viewer = Http::new(&base);
    assert_eq!(viewer.login(VIEWER.0, VIEWER.1).0, 200);
    assert_eq!(
        Http::new(&base).get("/api/trend?from=-1h").0,
        401,
        "no session, no rows"
    );
    // A few traverses in the history first.
    let rows = wait_for(Duration::from_secs(60), || {
        let (s, v) = viewer.get_json("/api/trend?from=-1h");
        assert_eq!(s, 200, "{v}");
        (v["rows"].as_array().map_or(0, |r| r.len()) >= 3).then_some(v)
    })
    .unwrap_or_else(|| panic!("no history rows: {}", hil.read("runtime.err")));
    assert_eq!(rows["source"], "historian");
    let cols: Vec<&str> = rows["columns"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_str)
        .collect();
    for c in [
        "utc_ns",
        "raw_2sigma_pct",
        "filtered_2sigma_pct",
        "mean_um",
        "md_2sigma_pct",
    ] {
        assert!(cols.contains(&c), "{c} missing from {cols:?}");
    }
    // The same rows `filmcdctl history` reads: its first row's filtered 2σ is the trend's.
    let col = |name: &str| cols.iter().position(|c| *c == name).unwrap();
    let first = &rows["rows"][0];
    let out = Proc::new(env!("CARGO_BIN_EXE_filmcdctl"))
        .arg("--socket")
        .arg(hil.path("control.sock"))
        .args([
            "--json",
            "history",
            "--from",
            "-1h",
            "--what",
            "stats",
            "--max-rows",
            "1",
        ])
        .output()
        .unwrap();
    let ctl: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(ctl["utc_ns"], first[col("utc_ns")]);
    assert_eq!(
        ctl["filtered_2sigma_pct"],
        first[col("filtered_2sigma_pct")]
    );
    let (s, v) = viewer.get_json(&format!("/api/trend?from={}", "x".repeat(41)));
    assert_eq!(
        (s, v["error"]["code"].as_str()),
        (400, Some("bad-argument")),
        "{v}"
    );
}
