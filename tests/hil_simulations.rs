//! The thesis' three simulations (Hur 2010 §5.3) for both controllers, on the die-response
//! plant, with plant and runtime as separate processes (issue 5, point 4) advancing in lockstep
//! (`filmcd demo --lockstep`: as fast as the CPU allows, the same figures in every run). Each
//! runs the built `filmcd demo --json` as a child and judges the summary it prints:
//! - steady-state true CD 2σ ≤ 1.2 × optimal (IMC), ≤ 1.5 × optimal (industrial);
//! - every setpoint the runtime sent within [0, 100] %;
//! - the automatic zones' mean held at the operating mean within 0.01 % (IMC; the industrial
//!   controller's figure is reported, not asserted);
//! - no zone at a bound more than 3 times after settling (no oscillation between the limits).
//!
//! Model-plant mismatch in all three, as in the thesis: the plant's response width σ and gain kp
//! are `MISMATCH_PCT` larger than the controllers' model.
//! In lockstep plant and runtime take turns on one core, and no figure depends on timing, so
//! the runs may share the machine.

mod common;

use std::process::Command;
use std::time::Instant;

/// Plant width and gain off the controllers' model, % (thesis: 10–20 %).
const MISMATCH_PCT: f64 = 15.0;
/// Zones at a bound more often than this after settling count as oscillating.
const MAX_BOUND_HITS: u64 = 3;
/// Operating-mean tolerance, %.
const MEAN_TOL_PCT: f64 = 0.01;

struct Sim {
    name: &'static str,
    scenario: &'static str,
    duration_s: f64,
    time_scale: f64,
    steady_from_s: Option<f64>,
}

const SIM1: Sim = Sim {
    name: "sim1",
    scenario: "sim1-steady.toml",
    duration_s: 2400.0,
    time_scale: 100.0,
    steady_from_s: None,
};
const SIM2: Sim = Sim {
    name: "sim2",
    scenario: "sim2-fastnip.toml",
    duration_s: 2400.0,
    time_scale: 100.0,
    steady_from_s: None,
};
/// Mass flow varies from 3000 s; the steady state is judged from 3600 s, 10 min after.
const SIM3: Sim = Sim {
    name: "sim3",
    scenario: "sim3-massflow.toml",
    duration_s: 4500.0,
    time_scale: 100.0,
    steady_from_s: Some(3600.0),
};

fn run(sim: &Sim, controller: &str) -> serde_json::Value {
    let repo = common::repo();
    let work = std::env::temp_dir().join(common::unique(&format!("{}{controller}", sim.name)));
    let mut cmd = Command::new(common::filmcd_bin());
    cmd.current_dir(&repo)
        .args(["demo", "--lockstep", "--json", "--seed", "1"])
        .args(["--controller", controller])
        .arg("--duration")
        .arg(sim.duration_s.to_string())
        .arg("--time-scale")
        .arg(sim.time_scale.to_string())
        .arg("--plant-mismatch")
        .arg(MISMATCH_PCT.to_string())
        .arg("--scenario")
        .arg(repo.join("runtime-config/scenarios").join(sim.scenario))
        .arg("--config-dir")
        .arg(repo.join("runtime-config"))
        .arg("--work-dir")
        .arg(&work);
    if let Some(t) = sim.steady_from_s {
        cmd.arg("--steady-from").arg(t.to_string());
    }
    let started = Instant::now();
    let out = cmd.output().expect("start filmcd demo");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{} {controller}: demo failed ({}); stderr:\n{}\nwork dir {}",
        sim.name,
        out.status,
        String::from_utf8_lossy(&out.stderr),
        work.display()
    );
    let line = stdout.lines().last().unwrap_or_default();
    let v: serde_json::Value = serde_json::from_str(line)
        .unwrap_or_else(|e| panic!("{} {controller}: summary not JSON ({e}): {line}", sim.name));
    eprintln!(
        "{} {controller}: {:.1} s wall, summary {line}",
        sim.name,
        started.elapsed().as_secs_f64()
    );
    let _ = std::fs::remove_dir_all(&work);
    v
}

fn num(v: &serde_json::Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("summary key {key} missing or not a number: {v}"))
}

fn check(sim: &Sim, controller: &str, ratio_max: f64) {
    let v = run(sim, controller);
    let tag = format!("{} {controller}", sim.name);
    assert_eq!(num(&v, "plant_mismatch_pct"), MISMATCH_PCT, "{tag}");
    // The optimum is the mismatched plant's own, from its truth log, not the controllers'.
    assert_eq!(v["optimum_model"], "plant", "{tag}");
    let closed = num(&v, "closed_loop_2sigma_pct");
    let optimal = num(&v, "optimal_2sigma_pct");
    let open = num(&v, "open_loop_2sigma_pct");
    assert!(
        optimal.is_finite() && optimal > 0.0 && open > optimal,
        "{tag}: optimum {optimal} % against open loop {open} %"
    );
    let ratio = closed / optimal;
    assert!(
        ratio <= ratio_max,
        "{tag}: steady-state CD 2σ {closed:.4} % is {ratio:.2} × the optimum {optimal:.4} % (bar {ratio_max})"
    );
    assert!(
        num(&v, "setpoint_steps") > 0.0,
        "{tag}: no control step recorded"
    );
    let (lo, hi) = (num(&v, "setpoint_min_pct"), num(&v, "setpoint_max_pct"));
    assert!(
        (0.0..=100.0).contains(&lo) && (0.0..=100.0).contains(&hi),
        "{tag}: setpoints sent span {lo} … {hi} %"
    );
    let dev = num(&v, "mean_deviation_max_pct");
    if controller == "imc" {
        assert!(
            dev <= MEAN_TOL_PCT,
            "{tag}: automatic zones' mean off the operating mean by {dev} %"
        );
    }
    let hits = num(&v, "bound_hits_max");
    assert!(
        hits <= MAX_BOUND_HITS as f64,
        "{tag}: a zone reached a bound {hits} times after settling: {}",
        v["bound_hits_per_zone"]
    );
}

#[test]
fn sim1_steady_with_model_mismatch_imc() {
    check(&SIM1, "imc", 1.2);
}

#[test]
fn sim1_steady_with_model_mismatch_industrial() {
    check(&SIM1, "industrial", 1.5);
}

#[test]
fn sim2_fast_nip_speed_variation_imc() {
    check(&SIM2, "imc", 1.2);
}

#[test]
fn sim2_fast_nip_speed_variation_industrial() {
    check(&SIM2, "industrial", 1.5);
}

#[test]
fn sim3_mass_flow_variation_from_3000s_imc() {
    check(&SIM3, "imc", 1.2);
}

#[test]
fn sim3_mass_flow_variation_from_3000s_industrial() {
    check(&SIM3, "industrial", 1.5);
}
