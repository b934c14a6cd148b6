//! `filmcd demo` refuses, before it starts anything, a time scale at which the controller's
//! step cannot meet its deadline (a quarter traverse of wall time), naming the scale, the
//! measured step, the deadline and the largest scale that fits; that largest scale is then
//! accepted; and a fault-free run at a high accepted scale raises no alarm (the ladder of scales
//! is `tests/scale_sweep.sh`, its figures in RELIABILITY.md).

mod common;

use std::process::Command;

fn demo(scale: &str, tmp: &std::path::Path, extra: &[&str]) -> std::process::Output {
    Command::new(common::filmcd_bin())
        .args(["demo", "--json", "--time-scale", scale])
        .args(extra)
        .arg("--config-dir")
        .arg(common::repo().join("runtime-config"))
        .env("TMPDIR", tmp)
        .output()
        .unwrap()
}

/// The number after `prefix` in `text`.
fn number_after(text: &str, prefix: &str) -> f64 {
    let at = text
        .find(prefix)
        .unwrap_or_else(|| panic!("{prefix:?} in {text}"))
        + prefix.len();
    text[at..]
        .split(|c: char| !(c.is_ascii_digit() || c == '.'))
        .next()
        .and_then(|n| n.trim_end_matches('.').parse().ok())
        .unwrap_or_else(|| panic!("no number after {prefix:?} in {text}"))
}

#[test]
fn an_absurd_time_scale_is_refused_before_anything_starts_and_the_largest_that_fits_is_taken() {
    common::plant_bin();
    let tmp = std::env::temp_dir().join(common::unique("scale"));
    std::fs::create_dir_all(&tmp).unwrap();
    // 49 zones at 1000×: a 21.4 ms traverse, a 5.35 ms deadline, shorter than one 10 ms cycle
    // on any host however fast its steps.
    let out = demo("1000", &tmp, &["--duration", "60"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "accepted: {stderr}");
    for part in [
        "--time-scale 1000",
        "cannot meet its deadline",
        "ms at worst",
        "deadline of 5.35 ms",
        "the largest time scale that fits is",
    ] {
        assert!(stderr.contains(part), "{part:?} missing: {stderr}");
    }
    assert!(out.stdout.is_empty(), "a summary was printed");
    // Refused before the plant or the runtime was started: no work folder is left either.
    let left: Vec<_> = std::fs::read_dir(&tmp).unwrap().flatten().collect();
    assert!(left.is_empty(), "left behind: {left:?}");

    // A scale under the one it names is accepted: the demo starts and completes (about 8 s of
    // wall time). The step is timed again, on a host whose load varies (the worst step measured
    // under the suite's load has ranged from 2 to 8 ms), so not the named scale itself: at most
    // half of it, at most 60× (a deadline of 89 ms).
    let largest = number_after(&stderr, "the largest time scale that fits is ");
    assert!(largest > 2.0 && largest < 1000.0, "{largest}");
    let scale = (largest / 2.0).min(60.0).floor();
    let duration = format!("{}", scale * 8.0);
    let out = demo(
        &format!("{scale}"),
        &tmp,
        &["--duration", &duration, "--open-loop-traverses", "1"],
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "--time-scale {scale} refused: {stderr}"
    );
    let summary: serde_json::Value = serde_json::from_str(
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .last()
            .unwrap_or_default(),
    )
    .unwrap();
    let step = &summary["controller_step"];
    assert!(
        step["worst_step_ms"].as_f64() > Some(0.0) && step["required_ms"].as_f64() > Some(0.0),
        "{summary}"
    );
    assert!(
        step["deadline_ms"].as_f64() >= step["required_ms"].as_f64(),
        "{step}"
    );
    let _ = std::fs::remove_dir_all(&tmp);
}

/// The summary of a completed demo (its last stdout line).
fn summary(out: &std::process::Output) -> serde_json::Value {
    serde_json::from_str(
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .last()
            .unwrap_or_default(),
    )
    .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stderr)))
}

#[test]
fn a_fault_free_demo_at_a_high_accepted_time_scale_raises_no_alarm() {
    common::plant_bin();
    let tmp = std::env::temp_dir().join(common::unique("scale-hi"));
    std::fs::create_dir_all(&tmp).unwrap();
    // 120×: the gauge's 240 samples a cycle against a 460-sample batch, a 44.6 ms deadline.
    // A host too loaded for that step has the check name a smaller scale: 90 % of it then.
    let args = ["--duration", "900", "--open-loop-traverses", "2"];
    let mut scale = 120.0;
    let mut out = demo("120", &tmp, &args);
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains("cannot meet its deadline"),
            "120× refused but not by the step: {stderr}"
        );
        scale = (number_after(&stderr, "the largest time scale that fits is ") * 0.9).floor();
        assert!(scale >= 15.0, "the step fits no useful scale: {stderr}");
        out = demo(&format!("{scale}"), &tmp, &args);
    }
    assert!(
        out.status.success(),
        "--time-scale {scale}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = summary(&out);
    eprintln!(
        "--time-scale {scale}: 2σ {} % (optimum {} %), controller_step {}, plant_timing {}",
        s["closed_loop_2sigma_pct"],
        s["optimal_2sigma_pct"],
        s["controller_step"],
        s["plant_timing"]
    );
    assert_eq!(
        s["alarms"],
        serde_json::json!([]),
        "a fault-free run at {scale}×: {s}"
    );
    assert!(
        s["traverses"].as_u64() > Some(30),
        "the run covered its traverses: {s}"
    );
    let _ = std::fs::remove_dir_all(&tmp);
}
