//! Every shipped plant config is accepted by the plant process as a whole (line model, heater
//! nodes, gauge and its destination), and a bad [can] or [gauge] key is named.

use std::path::Path;

use filmcd_plant::process::PlantSetup;

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

#[test]
fn shipped_plant_configs_load_for_the_process() {
    for f in [
        "plant-die-response.toml",
        "plant-fp-sc1.toml",
        "plant-fp-sc2.toml",
    ] {
        let p = root().join("runtime-config").join(f);
        if let Err(e) = PlantSetup::load(&p, None) {
            panic!("{f}: {e}");
        }
    }
}

#[test]
fn unknown_can_key_is_named_with_its_file() {
    let src =
        std::fs::read_to_string(root().join("runtime-config/plant-die-response.toml")).unwrap();
    let dir = std::env::temp_dir().join(format!("filmcd-plant-setup-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("plant.toml");
    std::fs::write(
        &p,
        src.replace("first_node_id = 1", "first_node_id = 1\nheartbeat_ms = 5"),
    )
    .unwrap();
    let e = PlantSetup::load(&p, None)
        .err()
        .expect("refused")
        .to_string();
    assert!(
        e.contains("plant.toml: can:") && e.contains("heartbeat_ms"),
        "{e}"
    );
    std::fs::write(
        &p,
        src.replace("send_to = \"127.0.0.1:47800\"", "send_to = \"nowhere\""),
    )
    .unwrap();
    let e = PlantSetup::load(&p, None)
        .err()
        .expect("refused")
        .to_string();
    assert!(e.contains("gauge.send_to: must be an address"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
