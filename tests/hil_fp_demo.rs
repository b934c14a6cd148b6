//! `filmcd demo --plant first-principles` closes the loop on the first-principles line (thesis
//! ch. 3–4) with the controller model measured on it (runtime-config/model-fp-sc1.toml): the
//! plant and the runtime run as separate processes, talking CAN over cannelloni and the gauge
//! over UDP, in lockstep (`--lockstep`), and the demo judges the loop by the plant's true profile.
//! Its optimum uses the plant's own steady-state response, which the plant measures on the line
//! model by finite differences and writes into the truth log's header; the test recomputes that
//! optimum from the header independently (the KKT system of the mean-constrained fit).

mod common;

use std::process::Command;

use filmcd_core::truth::{TrueResponse, TruthHeader};
use nalgebra::{DMatrix, DVector};

/// Runs the built demo (1500 process s at 30 process s per runtime s, in lockstep) and returns
/// its summary and the truth log's header.
fn fp_demo(controller: &str) -> (serde_json::Value, TruthHeader) {
    common::plant_bin();
    let work = std::env::temp_dir().join(common::unique("fpdemo"));
    let out = Command::new(common::filmcd_bin())
        .args([
            "demo",
            "--lockstep",
            "--plant",
            "first-principles",
            "--json",
        ])
        .args(["--controller", controller])
        .args(["--time-scale", "30", "--duration", "1500"])
        .arg("--config-dir")
        .arg(common::repo().join("runtime-config"))
        .arg("--work-dir")
        .arg(&work)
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
    let summary: serde_json::Value = serde_json::from_str(line)
        .unwrap_or_else(|e| panic!("demo summary is not JSON ({e}): {stdout}"));
    let truth = std::fs::read_to_string(work.join("truth.jsonl")).unwrap();
    let header: TruthHeader = serde_json::from_str(truth.lines().next().unwrap()).unwrap();
    let _ = std::fs::remove_dir_all(&work);
    (summary, header)
}

/// The optimum's CD 2σ from the truth log alone: min ‖W^½ (d + R (u − u_ref))‖ with the mean of
/// the automatic zones at the operating mean and the edge zones held at u_ref, by its KKT system
/// (the box 0–100 % is checked inactive). W: lanes whose nearest response peak is not an edge
/// zone's.
fn optimum_from_truth(head: &TruthHeader, edge_zones: usize, mean: f64) -> f64 {
    let TrueResponse::SteadyState {
        gain, zone_centres, ..
    } = &head.response
    else {
        panic!("the first-principles plant must write its measured response");
    };
    let (n, m) = (head.zones, head.lanes);
    let r = DMatrix::from_fn(m, n, |l, j| gain[j][l]);
    let auto: Vec<usize> = (edge_zones..n - edge_zones).collect();
    let owner = |l: usize| {
        (0..n)
            .min_by(|&a, &b| {
                let (da, db) = (zone_centres[a] - l as f64, zone_centres[b] - l as f64);
                da.abs().total_cmp(&db.abs()).then(b.cmp(&a))
            })
            .unwrap()
    };
    let mask: Vec<bool> = (0..m).map(|l| auto.contains(&owner(l))).collect();
    let w = DMatrix::from_diagonal(&DVector::from_iterator(
        m,
        mask.iter().map(|&c| if c { 1.0 } else { 0.0 }),
    ));
    // Free variables: the automatic zones' offsets x from u_ref; y = d + R_a x.
    let ra = DMatrix::from_fn(m, auto.len(), |l, k| r[(l, auto[k])]);
    let d = DVector::from_column_slice(&head.disturbance_pct);
    let k = auto.len();
    let mut kkt = DMatrix::zeros(k + 1, k + 1);
    kkt.view_mut((0, 0), (k, k))
        .copy_from(&(ra.transpose() * &w * &ra));
    let mut rhs = DVector::zeros(k + 1);
    rhs.rows_mut(0, k).copy_from(&(-(ra.transpose() * &w * &d)));
    for i in 0..k {
        kkt[(i, k)] = 1.0;
        kkt[(k, i)] = 1.0;
    }
    rhs[k] = (mean - head.reference_pct) * k as f64;
    let x = kkt.lu().solve(&rhs).expect("KKT system singular");
    for (zone, xi) in auto.iter().zip(x.rows(0, k).iter()) {
        let u = head.reference_pct + xi;
        assert!(
            (0.0..=100.0).contains(&u),
            "zone {zone}: optimum {u} % off the box"
        );
    }
    let y = d + ra * x.rows(0, k);
    let sel: Vec<f64> = (0..m).filter(|&l| mask[l]).map(|l| y[l]).collect();
    let mu = sel.iter().sum::<f64>() / sel.len() as f64;
    let var = sel.iter().map(|v| (v - mu).powi(2)).sum::<f64>() / (sel.len() as f64 - 1.0);
    2.0 * var.sqrt()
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
