//! `filmcd demo --plant first-principles` closes the loop on the first-principles line (thesis
//! ch. 3–4) with the controller model measured on it (runtime-config/model-fp-sc1.toml): the
//! plant and the runtime run as separate processes, talking CAN over cannelloni and the gauge
//! over UDP, in lockstep (`--lockstep`), and the demo judges the loop by the plant's true profile.
//! Its optimum uses the plant's own steady-state response, which the plant measures on the line
//! model by finite differences and writes into the truth log's header; the test recomputes that
//! optimum from the header independently (the KKT system of the mean-constrained fit).

mod common;
mod fp_support;

use filmcd_core::truth::TruthHeader;

/// Runs the built demo (1500 process s at 30 process s per runtime s, in lockstep) and returns
/// its summary and the truth log's header.
fn fp_demo(controller: &str) -> (serde_json::Value, TruthHeader) {
    let work = std::env::temp_dir().join(common::unique("fpdemo"));
    let config = common::repo().join("runtime-config");
    let summary = fp_support::lockstep_demo(
        &work,
        &[
            "--controller".as_ref(),
            controller.as_ref(),
            "--time-scale".as_ref(),
            "30".as_ref(),
            "--duration".as_ref(),
            "1500".as_ref(),
            "--config-dir".as_ref(),
            config.as_os_str(),
        ],
    );
    let truth = std::fs::read_to_string(work.join("truth.jsonl")).unwrap();
    let header: TruthHeader = serde_json::from_str(truth.lines().next().unwrap()).unwrap();
    let _ = std::fs::remove_dir_all(&work);
    (summary, header)
}

/// The optimum's CD 2σ from the truth log alone (`fp_support::optimum_of`: the KKT system of
/// the mean-constrained fit), with the box 0–100 % checked inactive.
fn optimum_from_truth(head: &TruthHeader, edge_zones: usize, mean: f64) -> f64 {
    let o = fp_support::optimum_of(head, edge_zones, mean);
    for (zone, u) in &o.setpoints {
        assert!(
            (0.0..=100.0).contains(u),
            "zone {zone}: optimum {u} % off the box"
        );
    }
    o.two_sigma
}

#[test]
fn fp_demo_closes_the_loop_to_near_the_optimum() {
    let (s, head) = fp_demo("imc");
    let f = |k: &str| s[k].as_f64().unwrap_or(f64::NAN);
    let (open, closed, optimal) = (
        f("open_loop_2sigma_pct"),
        f("closed_loop_2sigma_pct"),
        f("optimal_2sigma_pct"),
    );
    println!(
        "fp demo (imc): open {open:.3} %, closed {closed:.3} %, optimal {optimal:.3} %, \
         closed/open {:.3}, closed/optimal {:.3}",
        closed / open,
        closed / optimal
    );
    // The optimum is the plant's, from the response it measured on itself.
    assert_eq!(s["optimum_model"], "plant", "{s}");
    let cfg: toml::Table = std::fs::read_to_string(common::repo().join("runtime-config/line.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let edge = cfg["control"]["edge_zones"].as_integer().unwrap() as usize;
    let mean = cfg["control"]["imc"]["operating_mean_pct"]
        .as_float()
        .unwrap();
    let independent = optimum_from_truth(&head, edge, mean);
    println!(
        "optimum from the truth log {independent:.4} %, the demo's {optimal:.4} %, with the \
         controllers' model {:.4} %",
        f("optimal_2sigma_controller_model_pct")
    );
    assert!(
        (independent - optimal).abs() <= 2e-3 * independent,
        "demo optimum {optimal} % vs {independent} % from the truth log"
    );
    // The preset's disturbance is on the scale of the thesis' profiles (about ±1–2 %).
    assert!((0.5..=2.5).contains(&open), "open-loop CD 2σ {open} %");
    assert!(closed < 0.5 * open, "closed {closed} % vs open {open} %");
    assert!(
        closed <= 1.5 * optimal,
        "closed {closed} % vs optimal {optimal} %"
    );
}
