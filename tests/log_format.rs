//! `--log-format`: the runtime's log on stderr as one JSON object per line, and journald, which
//! must be reachable or the runtime refuses to start.

mod common;

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{Hil, filmcd_bin};

const JOURNAL: &str = "/run/systemd/journal/socket";

/// Runs `filmcd run` for a few hundred cycles (no plant: the runtime logs its gauge and CAN
/// trouble, which is what there is to format) and returns its output.
fn run(hil: &Hil, format: &str) -> Output {
    let mut child = Command::new(filmcd_bin())
        .args(["run", "--max-cycles", "300", "--log-format", format])
        .arg("--config")
        .arg(&hil.runtime_cfg)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("filmcd run --log-format {format} did not stop after 300 cycles");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

#[test]
fn json_format_writes_one_json_object_per_stderr_line() {
    let hil = Hil::new("logjson", 10.0, 1.0);
    let out = run(&hil, "json");
    assert!(out.status.success(), "{out:?}");
    let stderr = String::from_utf8(out.stderr).unwrap();
    let lines: Vec<&str> = stderr.lines().collect();
    assert!(!lines.is_empty(), "nothing logged");
    for line in &lines {
        let v: serde_json::Value = serde_json::from_str(line)
            .unwrap_or_else(|e| panic!("stderr line is not JSON ({e}): {line:?}"));
        assert!(v["level"].is_string() && v["fields"].is_object(), "{line}");
    }
    assert!(
        lines.iter().any(|l| l.contains("\"stopped\"")),
        "no stop record:\n{stderr}"
    );
}

#[test]
fn journald_without_its_socket_is_a_clear_error() {
    if Path::new(JOURNAL).exists() {
        println!("SKIPPED: {JOURNAL} exists, so journald is reachable on this host");
        return;
    }
    let hil = Hil::new("logjnone", 10.0, 1.0);
    let out = run(&hil, "journald");
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--log-format journald") && stderr.contains(JOURNAL),
        "{stderr}"
    );
}

#[test]
fn journald_format_logs_nothing_on_stderr() {
    if !Path::new(JOURNAL).exists() {
        println!("SKIPPED: {JOURNAL} is absent (no journald on this host)");
        return;
    }
    let hil = Hil::new("logjd", 10.0, 1.0);
    let out = run(&hil, "journald");
    assert!(out.status.success(), "{out:?}");
    assert!(
        out.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
