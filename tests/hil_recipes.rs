//! HIL test of product recipes (docs/operations.md): with the plant and the runtime as separate
//! processes, an engineer loads the shipped `edges-thin` recipe with `filmcdctl recipe load`:
//! refused while a manual zone sits outside its setpoint limits, applied once it does not; the
//! setpoints then move into the recipe's limits within the move limit, and the plant's true
//! profile takes the recipe's edge-shaped target. The load is audited.

mod common;

use std::time::Duration;

use common::*;
use filmcd::ipc::Ipc;
use filmcd::shm::{WriterStatus, topic};
use filmcd_core::truth::TruthRecord;
use filmcd_core::zone::ZoneState;

const SCALE: f64 = 100.0;
const ZONES: usize = 49;
const LANES: usize = 245;

fn ctl(hil: &Hil, args: &[&str]) -> (bool, serde_json::Value, String) {
    let out = hil.ctl(args);
    let v = serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null);
    (
        out.status.success(),
        v,
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The plant's true lane profile, % of the mean, averaged over the records from `t_from` on.
fn true_profile(hil: &Hil, t_from: f64) -> Vec<f64> {
    let recs: Vec<TruthRecord> = hil
        .read("truth.jsonl")
        .lines()
        .skip(1)
        .filter_map(|l| serde_json::from_str::<TruthRecord>(l).ok())
        .filter(|r| r.t_s >= t_from)
        .collect();
    assert!(
        recs.len() > 5,
        "{} truth records from {t_from} s",
        recs.len()
    );
    let mut mean = vec![0.0; LANES];
    for r in &recs {
        for (m, v) in mean.iter_mut().zip(r.lane_pct.iter()) {
            *m += v / recs.len() as f64;
        }
    }
    mean
}

/// 2σ of `a − b` over the controlled lanes (edge zones, 5 lanes each, left out), mean removed.
fn two_sigma_against(a: &[f64], b: &[f64]) -> f64 {
    let d: Vec<f64> = a[5..LANES - 5]
        .iter()
        .zip(&b[5..LANES - 5])
        .map(|(x, y)| x - y)
        .collect();
    let m = d.iter().sum::<f64>() / d.len() as f64;
    2.0 * (d.iter().map(|x| (x - m).powi(2)).sum::<f64>() / d.len() as f64).sqrt()
}

fn latest_truth_s(hil: &Hil) -> f64 {
    hil.read("truth.jsonl")
        .lines()
        .last()
        .and_then(|l| serde_json::from_str::<TruthRecord>(l).ok())
        .map_or(0.0, |r| r.t_s)
}

#[test]
fn an_engineer_loads_a_recipe_whose_limits_and_edge_target_the_line_then_holds() {
    let mut hil = Hil::new("recipe", 10.0, SCALE);
    set(
        &mut hil.rt,
        "recipes.dir",
        repo().join("runtime-config/recipes").display().to_string(),
    );
    set(&mut hil.rt, "control.solve_deadline_ms", 80.0);
    hil.write();
    let truth = hil.path("truth.jsonl");
    let _plant = hil.start_plant(&["--truth-log", truth.to_str().unwrap()]);
    let mut rt = hil.start_runtime(&["run"], "runtime");
    let err = || hil.read("runtime.err");
    // Settled on the flat target (the shipped line's).
    wait_for(Duration::from_secs(40), || {
        (latest_truth_s(&hil) > 900.0).then_some(())
    })
    .unwrap_or_else(|| panic!("plant too slow: {}", err()));
    let (ok, list, e) = ctl(&hil, &["recipe", "list"]);
    assert!(ok, "{e}");
    let names: Vec<&str> = list["recipes"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|r| r["name"].as_str())
        .collect();
    assert_eq!(names, ["edges-thin", "flat"], "{list}");
    assert_eq!(list["loaded"], serde_json::Value::Null);
    let (ok, shown, _) = ctl(&hil, &["recipe", "show", "edges-thin"]);
    assert!(ok);
    let target: Vec<f64> = shown["target_pct"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(target.len(), LANES);
    let before = true_profile(&hil, 600.0);
    let flat_error = two_sigma_against(&before, &target);

    // A manual zone at 90 % lies outside the recipe's 20–80 %: refused, nothing changes.
    assert!(ctl(&hil, &["manual", "10", "--setpoint", "90"]).0);
    let (ok, _, e) = ctl(&hil, &["recipe", "load", "edges-thin"]);
    assert!(
        !ok && e.contains("outside the recipe's setpoint limits"),
        "{e}"
    );
    assert_eq!(ctl(&hil, &["status"]).1["recipe"], serde_json::Value::Null);
    assert!(ctl(&hil, &["auto", "10"]).0);

    let ipc = Ipc::open(&hil.line_id, "test").unwrap();
    let ws_sub = ipc
        .subscriber::<WriterStatus>(topic::WRITER_STATUS)
        .unwrap();
    let mut ws = WriterStatus::default();
    let (ok, loaded, e) = ctl(&hil, &["recipe", "load", "edges-thin"]);
    assert!(ok, "{e}");
    assert_eq!(loaded["recipe"], "edges-thin");
    let t_load = latest_truth_s(&hil);
    let status = ctl(&hil, &["status"]).1;
    assert_eq!(status["recipe"], "edges-thin", "{status}");
    assert_eq!(status["limits"]["min_pct"], 20.0);

    // The setpoints move into 20–80 % by at most the move limit per write, and stay there.
    let mut last: Option<Vec<f64>> = None;
    let mut biggest: f64 = 0.0;
    wait_for(Duration::from_secs(40), || {
        if ws_sub.latest(&mut ws).unwrap() > 0 {
            let sent = ws.sent_pct[..ZONES].to_vec();
            if let Some(l) = &last {
                for (a, b) in sent.iter().zip(l) {
                    biggest = biggest.max((a - b).abs());
                }
            }
            last = Some(sent);
        }
        (latest_truth_s(&hil) > t_load + 1100.0).then_some(())
    })
    .unwrap_or_else(|| panic!("plant too slow: {}", err()));
    assert!(
        biggest <= 5.0 + 1e-9,
        "a setpoint moved {biggest} % in one write"
    );
    for z in (0..ZONES).filter(|&z| ZoneState::from_code(ws.state[z]) == Some(ZoneState::Auto)) {
        let v = ws.sent_pct[z];
        assert!((20.0..=80.0).contains(&v), "zone {} at {v} %", z + 1);
    }

    // Against the plant's truth: the line now holds the edge-shaped target.
    let after = true_profile(&hil, t_load + 600.0);
    let target_error = two_sigma_against(&after, &target);
    let edge = |p: &[f64]| {
        let m = |r: std::ops::Range<usize>| p[r.clone()].iter().sum::<f64>() / r.len() as f64;
        (m(5..12) + m(LANES - 12..LANES - 5)) / 2.0 - m(100..145)
    };
    println!(
        "recipe edges-thin: 2σ against its target {target_error:.3} % (flat profile before: \
         {flat_error:.3} %); edges {:.3} % → {:.3} % of the middle (target {:.3} %)",
        edge(&before),
        edge(&after),
        edge(&target)
    );
    assert!(
        target_error < 0.8 * flat_error,
        "{target_error} vs {flat_error}"
    );
    assert!(
        edge(&after) < edge(&before) - 0.2,
        "{} → {}",
        edge(&before),
        edge(&after)
    );
    assert!(
        (edge(&after) - edge(&target)).abs() < 0.15,
        "{} against {}",
        edge(&after),
        edge(&target)
    );

    // Audited, as an engineer's change.
    let audit = hil.audit_rows();
    let loads: Vec<&serde_json::Value> = audit
        .iter()
        .filter(|r| r["change"] == "load-recipe")
        .collect();
    assert_eq!(loads.len(), 2, "{audit:?}");
    assert_eq!(
        loads[0]["outcome"].as_str().map(|o| o != "applied"),
        Some(true)
    );
    assert_eq!(loads[1]["outcome"], "applied");
    assert_eq!(loads[1]["new"], "edges-thin");
    assert_eq!(loads[1]["role"], "engineer");

    // Kept across a restart, with the operator state.
    let state = hil.path("state.json");
    wait_for(Duration::from_secs(5), || {
        std::fs::read_to_string(&state)
            .ok()
            .filter(|t| t.contains("edges-thin"))
    })
    .expect("the recipe in the operator state file");
    rt.term();
    let _rt = hil.start_runtime(&["run"], "runtime2");
    let back = wait_for(Duration::from_secs(20), || {
        let s = ctl(&hil, &["status"]).1;
        (s["limits"]["min_pct"] == 20.0).then_some(s)
    })
    .unwrap_or_else(|| panic!("{}", hil.read("runtime2.err")));
    assert_eq!(back["recipe"], "edges-thin", "{back}");
}
