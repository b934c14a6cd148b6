//! `filmcd demo --lockstep`: plant and runtime as separate processes on a shared tick give the
//! same summary for the same seed, figure for figure, and another seed gives other figures.
//! Only the wall-time field (the cycle start latency) is left out of the comparison. And when
//! either process ends, the other ends too, at once, instead of waiting for it.

mod common;

use std::process::Command;
use std::time::Duration;

use common::{Child2, Hil, strip_ansi, wait_for};

/// Summary keys measured in wall time, which lockstep does not make reproducible.
/// Figures of the run rather than of the process: wall-clock latency, the HMI's address
/// (a free port each run), the history file (in each run's work folder) and the traverses its
/// historian kept (a thread off the lockstep that may stop before the last one).
const WALL_TIME_KEYS: [&str; 4] = [
    "start_latency_p99_us",
    "hmi_url",
    "history_db",
    "history_traverses",
];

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

/// In lockstep the heaters' boot (pre-operational until the writer starts them) falls inside the
/// writer's start-up: a fault-free demo annunciates nothing, its start included.
#[test]
fn a_fault_free_lockstep_demo_raises_no_alarm_while_its_heaters_boot() {
    let s = demo(5);
    assert_eq!(s["alarms"], serde_json::json!([]), "{s:?}");
}

/// The exit status once the child has ended by itself within `within`.
fn ends(c: &mut Child2, within: Duration) -> Option<std::process::ExitStatus> {
    wait_for(within, || c.child.try_wait().ok().flatten())
}

#[test]
fn the_runtime_stops_when_the_plant_ends_and_the_plant_when_the_runtime_stops() {
    let hil = Hil::new("lsend", 10.0, 100.0);
    let tick = hil.path("run.tick");
    let tick = tick.to_str().unwrap();
    // 60 process s at 100× are 0.6 s of runtime time: 60 cycles of 10 ms.
    let mut plant = hil.start_plant(&["--lockstep", tick, "--duration", "60"]);
    let mut rt = hil.start_runtime(&["run", "--lockstep", tick], "runtime");
    let p = ends(&mut plant, Duration::from_secs(20)).expect("plant did not end");
    let r = ends(&mut rt, Duration::from_secs(20)).expect("runtime did not end with the plant");
    let log = strip_ansi(&hil.read("runtime.err"));
    assert!(p.success() && r.success(), "plant {p}, runtime {r}: {log}");
    let cycles: u64 = log
        .lines()
        .find(|l| l.contains("stopped"))
        .and_then(|l| l.split("cycles=").nth(1))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no cycle count in the runtime's log: {log}"));
    assert_eq!(cycles, 60, "cycles for 0.6 s of runtime time");
    assert!(
        !std::path::Path::new(tick).exists(),
        "the tick block outlived the plant"
    );

    let mut plant = hil.start_plant(&["--lockstep", tick]);
    let mut rt = hil.start_runtime(&["run", "--lockstep", tick], "runtime2");
    assert!(
        wait_for(Duration::from_secs(20), || rt.alive().then_some(())).is_some(),
        "runtime did not start"
    );
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        plant.alive(),
        "plant ended on its own: {}",
        hil.read("plant.err")
    );
    let r = rt.term().expect("runtime did not stop on SIGTERM");
    let p = ends(&mut plant, Duration::from_secs(10)).expect("plant did not end with the runtime");
    assert!(r.success() && p.success(), "runtime {r}, plant {p}");
}
