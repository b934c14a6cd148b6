//! `filmcd demo --plant first-principles` closes the loop on the first-principles line (thesis
//! ch. 3–4) with the controller model measured on it (runtime-config/model-fp-sc1.toml): the
//! plant and the runtime run as separate processes, talking CAN over cannelloni and the gauge
//! over UDP, in lockstep (`--lockstep`), and the demo judges the loop by the plant's true profile.

mod common;

use std::process::Command;

/// Runs the built demo (1500 process s at 30 process s per runtime s, in lockstep) and returns
/// its summary.
fn fp_demo(controller: &str) -> serde_json::Value {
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
    let _ = std::fs::remove_dir_all(&work);
    summary
}

#[test]
fn fp_demo_closes_the_loop_to_near_the_optimum() {
    let s = fp_demo("imc");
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
    // The first-principles line has no closed-form response: the optimum is the controllers'.
    assert_eq!(s["optimum_model"], "controller", "{s}");
    // The preset's disturbance is on the scale of the thesis' profiles (about ±1–2 %).
    assert!((0.5..=2.5).contains(&open), "open-loop CD 2σ {open} %");
    assert!(closed < 0.5 * open, "closed {closed} % vs open {open} %");
    assert!(
        closed <= 1.5 * optimal,
        "closed {closed} % vs optimal {optimal} %"
    );
}
