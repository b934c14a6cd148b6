//! A plant that cannot step at its time scale says so: it warns in its log and its status file
//! (`--status-file`, what `filmcd demo`'s summary reports) counts the late ticks and the lag.

use std::path::Path;
use std::process::Command;

use filmcd_core::truth::PlantTiming;

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

fn free_tcp() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[test]
fn a_plant_behind_wall_time_warns_and_reports_its_lag() {
    let dir = std::env::temp_dir().join(format!("filmcd-plant-pace-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let src =
        std::fs::read_to_string(root().join("runtime-config/plant-die-response.toml")).unwrap();
    let cfg = dir.join("plant.toml");
    std::fs::write(
        &cfg,
        src.replace(
            "listen = \"127.0.0.1:20000\"",
            &format!("listen = \"127.0.0.1:{}\"", free_tcp()),
        ),
    )
    .unwrap();
    let status = dir.join("plant-status.json");
    // Ticks of 1 µs: no host steps 49 heaters, the line and the gauge that fast, so every tick
    // is due before the last one ended and the lag grows by each step's cost.
    let out = Command::new(env!("CARGO_BIN_EXE_filmcd-plant"))
        .arg("--config")
        .arg(&cfg)
        .args(["--tick-ms", "0.001", "--duration", "0.2", "--status-file"])
        .arg(&status)
        .env("RUST_LOG", "info")
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    let log = String::from_utf8_lossy(&out.stderr);
    let t: PlantTiming = serde_json::from_str(&std::fs::read_to_string(&status).unwrap()).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(t.fell_behind(), "{t:?}");
    assert!(t.max_lag_ms > 50.0, "{t:?}");
    assert!((199_000..=201_000).contains(&t.ticks), "{t:?}");
    assert!(log.contains("plant behind wall time"), "{log}");
    assert!(
        log.contains("plant fell behind wall time during the run"),
        "{log}"
    );
}
