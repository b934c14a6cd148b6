//! `filmcd demo` leaves the plant config to the plant: when the plant refuses it, the demo says
//! what the plant said and fails, instead of waiting for a loop that never starts.

mod common;

use std::process::Command;
use std::time::{Duration, Instant};

#[test]
fn a_plant_config_the_plant_refuses_fails_the_demo_with_the_plants_error() {
    common::plant_bin();
    let root = std::env::temp_dir().join(common::unique("demoplanterr"));
    let config = root.join("config");
    std::fs::create_dir_all(&config).unwrap();
    for name in ["line.toml", "plant-die-response.toml"] {
        std::fs::copy(
            common::repo().join("runtime-config").join(name),
            config.join(name),
        )
        .unwrap();
    }
    // A key the demo passes through untouched, with a value only the plant's validation refuses.
    let plant = config.join("plant-die-response.toml");
    let mut t: toml::Table = std::fs::read_to_string(&plant).unwrap().parse().unwrap();
    common::set(&mut t, "line.mean_thickness_um", -5.0);
    std::fs::write(&plant, toml::to_string(&t).unwrap()).unwrap();

    let work = root.join("work");
    let started = Instant::now();
    let out = Command::new(common::filmcd_bin())
        .args(["demo", "--json", "--duration", "60"])
        .arg("--config-dir")
        .arg(&config)
        .arg("--work-dir")
        .arg(&work)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "the demo succeeded: {stderr}");
    assert!(stderr.contains("the plant failed"), "{stderr}");
    // The plant's own words: its file, the key and the reason.
    let plant_file = work.join("plant.toml").display().to_string();
    assert!(
        stderr.contains(&format!("{plant_file}: line.mean_thickness_um: must be")),
        "{stderr}"
    );
    assert!(stderr.contains("got -5"), "{stderr}");
    // Reported once the plant has gone, not after the 30 s wait for the runtime to start.
    assert!(
        started.elapsed() < Duration::from_secs(20),
        "took {:?}",
        started.elapsed()
    );
    assert!(out.stdout.is_empty(), "a summary was printed");
    let _ = std::fs::remove_dir_all(&root);
}
