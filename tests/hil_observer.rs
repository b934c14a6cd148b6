//! The observer-based controller (thesis §5.2) in the runtime, with plant and runtime as
//! separate processes advancing in lockstep (`filmcd demo --lockstep`; the figures do not depend
//! on the machine's load). Each test runs the built demo with `--json` and judges its summary,
//! which measures against the plant's truth log:
//! - on the default die-response demo line, `--controller observer` reaches ≤ 1.2 × the
//!   plant-true optimum, every setpoint within 0–100 %;
//! - an operator's switch imc → observer → imc (the `set-controller` command, `--switch`) moves
//!   no zone by more than the move limit in any step and does not degrade the true profile.
//!
//! The first runs the gains the demo designs for its line; the second those `filmcd design
//! observer --config` writes, loaded from `[control.observer] design_file`.

mod common;

use std::path::Path;
use std::process::Command;

/// `filmcd design observer --config <the shipped line.toml>` (the demo line's model: 49 zones,
/// 245 lanes) into the work folder.
fn design(work: &Path) -> std::path::PathBuf {
    let out = work.join("line.observer.toml");
    let r = Command::new(common::filmcd_bin())
        .args(["design", "observer", "--config"])
        .arg(common::repo().join("runtime-config/line.toml"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        r.status.success(),
        "design failed: {}",
        String::from_utf8_lossy(&r.stderr)
    );
    println!("{}", String::from_utf8_lossy(&r.stdout).trim());
    out
}

fn demo(work: &Path, args: &[&str]) -> serde_json::Value {
    common::plant_bin();
    let out = Command::new(common::filmcd_bin())
        .args(["demo", "--lockstep", "--json", "--seed", "1"])
        .args(["--time-scale", "100"])
        .args(args)
        .arg("--config-dir")
        .arg(common::repo().join("runtime-config"))
        .arg("--work-dir")
        .arg(work.join("demo"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "demo failed ({}): {}\nlogs in {}",
        out.status,
        String::from_utf8_lossy(&out.stderr),
        work.display()
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout.lines().last().unwrap_or_default();
    serde_json::from_str(line).unwrap_or_else(|e| panic!("summary is not JSON ({e}): {stdout}"))
}

fn f(s: &serde_json::Value, k: &str) -> f64 {
    s[k].as_f64().unwrap_or(f64::NAN)
}

/// Removes the work folder when the test ends, passed or not.
struct Work(std::path::PathBuf);
impl Drop for Work {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn observer_reaches_the_plant_true_optimum_on_the_demo_line() {
    let work = Work(std::env::temp_dir().join(common::unique("hilobs")));
    std::fs::create_dir_all(&work.0).unwrap();
    // No --observer-design: the demo designs the gains for its line itself.
    let s = demo(&work.0, &["--controller", "observer", "--duration", "900"]);
    let (open, closed, optimal) = (
        f(&s, "open_loop_2sigma_pct"),
        f(&s, "closed_loop_2sigma_pct"),
        f(&s, "optimal_2sigma_pct"),
    );
    println!(
        "observer, die-response demo line: open {open:.3} %, closed {closed:.3} %, optimal \
         {optimal:.3} % ({:.3} ×, optimum with the {} model); setpoints {:.2} … {:.2} %",
        closed / optimal,
        s["optimum_model"],
        f(&s, "setpoint_min_pct"),
        f(&s, "setpoint_max_pct"),
    );
    assert_eq!(s["controller"], "observer");
    assert_eq!(s["optimum_model"], "plant");
    assert!(
        closed <= 1.2 * optimal,
        "closed {closed} vs optimal {optimal}"
    );
    assert!(f(&s, "setpoint_steps") > 10.0, "too few steps: {s}");
    assert!(f(&s, "setpoint_min_pct") >= 0.0, "{s}");
    assert!(f(&s, "setpoint_max_pct") <= 100.0, "{s}");
    // Open loop (every zone manual) the control task holds and says so (`solver-failure`); once
    // the loop has settled no step may fail.
    let settled = f(&s, "settled_from_s");
    assert!(
        s["alarms"].as_array().unwrap().iter().all(|a| {
            let late = a["raised_s"].as_f64().unwrap_or(f64::INFINITY) >= settled
                || a["cleared_s"].is_null();
            !(late && (a["name"] == "solver-failure" || a["name"] == "controller-failed"))
        }),
        "{}",
        s["alarms"]
    );
}

#[test]
fn switch_imc_observer_imc_in_the_runtime_is_bumpless() {
    let work = Work(std::env::temp_dir().join(common::unique("hilobsw")));
    std::fs::create_dir_all(&work.0).unwrap();
    let file = design(&work.0);
    let s = demo(
        &work.0,
        &[
            "--controller",
            "imc",
            "--duration",
            "1500",
            "--switch",
            "600:observer",
            "--switch",
            "1050:imc",
            "--observer-design",
            file.to_str().unwrap(),
        ],
    );
    let max_move = 5.0; // control.imc.max_move_pct of the shipped line.toml
    let switches = s["switches"].as_array().expect("switch figures");
    assert_eq!(switches.len(), 2, "{s}");
    for w in switches {
        let g = |k: &str| w[k].as_f64().unwrap_or(f64::NAN);
        println!(
            "switch to {} at {:.0} s: true CD 2σ {:.3} % before, ≤ {:.3} % after, {:.3} % at \
             the end; largest step {:.3} %",
            w["controller"],
            g("at_s"),
            g("two_sigma_before_pct"),
            g("two_sigma_after_max_pct"),
            g("two_sigma_after_pct"),
            g("step_move_max_pct")
        );
        assert!(g("step_move_max_pct") <= max_move + 1e-9, "{w}");
        assert!(
            g("two_sigma_after_max_pct") <= 1.15 * g("two_sigma_before_pct"),
            "the profile degraded after the switch: {w}"
        );
    }
    assert_eq!(switches[0]["controller"], "observer");
    assert_eq!(switches[1]["controller"], "imc");
    assert!(f(&s, "step_move_max_pct") <= max_move + 1e-9, "{s}");
    assert!(f(&s, "setpoint_min_pct") >= 0.0 && f(&s, "setpoint_max_pct") <= 100.0);
}
