//! The deployed runtime links the control maths but not the HIL plant: `filmcd demo` runs the
//! plant as a process and judges it by its truth log (`filmcd_core::truth`).

use std::process::Command;

#[test]
fn the_runtime_does_not_link_the_plant_crate() {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args([
            "tree",
            "-p",
            "filmcd",
            "-e",
            "normal",
            "--locked",
            "--offline",
        ])
        .args(["--prefix", "none", "--format", "{p}"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run cargo tree");
    let tree = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "cargo tree failed ({}): {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let has = |name: &str| {
        tree.lines()
            .any(|l| l.split_whitespace().next() == Some(name))
    };
    // The crate that must be there: a tree without it would pass the next check for nothing.
    assert!(has("filmcd-core"), "filmcd-core missing from:\n{tree}");
    assert!(
        !has("filmcd-plant"),
        "the runtime's normal dependencies include filmcd-plant:\n{tree}"
    );
    // The fuzz bodies are run by tests and the fuzzer only (ARCHITECTURE.md's crate table).
    assert!(
        !has("filmcd-fuzz"),
        "the runtime's normal dependencies include filmcd-fuzz:\n{tree}"
    );
}
