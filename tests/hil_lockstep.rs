//! `filmcd demo --lockstep`: plant and runtime as separate processes on a shared tick give the
//! same summary for the same seed, figure for figure, and another seed gives other figures.
//! Only the wall-time field (the cycle start latency) is left out of the comparison.

mod common;

use std::process::Command;

/// Summary keys measured in wall time, which lockstep does not make reproducible.
const WALL_TIME_KEYS: [&str; 1] = ["start_latency_p99_us"];

fn demo(seed: u64) -> serde_json::Map<String, serde_json::Value> {
    common::plant_bin();
    let repo = common::repo();
    let work = std::env::temp_dir().join(common::unique("lockstep"));
    let out = Command::new(common::filmcd_bin())
        .args(["demo", "--lockstep", "--json", "--controller", "imc"])
        .args(["--seed", &seed.to_string()])
        .args([
            "--duration",
            "900",
            "--time-scale",
            "100",
            "--plant-mismatch",
            "15",
        ])
        .arg("--scenario")
        .arg(repo.join("runtime-config/scenarios/sim2-fastnip.toml"))
        .arg("--config-dir")
        .arg(repo.join("runtime-config"))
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
    let serde_json::Value::Object(mut v) = serde_json::from_str(line)
        .unwrap_or_else(|e| panic!("demo summary is not JSON ({e}): {stdout}"))
    else {
        panic!("demo summary is not a JSON object: {line}");
    };
    for k in WALL_TIME_KEYS {
        assert!(v.remove(k).is_some(), "summary has no {k}: {line}");
    }
    let _ = std::fs::remove_dir_all(&work);
    v
}

#[test]
fn the_same_seed_gives_the_same_summary_and_another_seed_another() {
    let a = demo(3);
    let b = demo(3);
    for (k, va) in &a {
        assert_eq!(
            Some(va),
            b.get(k),
            "summary key {k} differs between two runs"
        );
    }
    assert_eq!(a.len(), b.len());
    // The loop was closed and stepped: equal summaries are not two empty runs.
    assert!(
        a["setpoint_steps"].as_f64().is_some_and(|n| n > 10.0),
        "{a:?}"
    );
    let c = demo(4);
    assert_ne!(
        a["open_loop_2sigma_pct"], c["open_loop_2sigma_pct"],
        "another disturbance seed should give another open-loop profile"
    );
}
