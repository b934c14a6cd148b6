//! `filmcd fdd design` and the runtime's `[fdd]` section at their boundaries: the built binary
//! on an N4SID model file and on the controllers' model, and `check-config` refusing designs
//! the runtime cannot run, naming the design file and the key.

mod common;

use std::path::Path;
use std::process::{Command, Output};

use common::WorkDir;

fn filmcd(args: &[&str]) -> Output {
    Command::new(common::filmcd_bin())
        .current_dir(common::repo())
        .args(args)
        .output()
        .expect("start filmcd")
}

fn stdout(o: &Output) -> String {
    assert!(
        o.status.success(),
        "failed ({}): {}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Two PRBS-like inputs through a 2-state lag to two outputs (as in the identification tests).
fn record(rows: usize) -> String {
    let mut s = String::from("# test record\ntraverse,u1,u2,y1,y2\n");
    let (mut seed, mut x1, mut x2) = (12345u64, 0.0, 0.0);
    let mut bit = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        if seed >> 63 == 1 { 55.0 } else { 45.0 }
    };
    for k in 0..rows {
        let (u1, u2) = (bit(), bit());
        s.push_str(&format!("{k},{u1},{u2},{x1},{x2}\n"));
        x1 = 0.7 * x1 + 0.03 * (u1 - 50.0) + 0.01 * (u2 - 50.0);
        x2 = 0.5 * x2 + 0.02 * (u2 - 50.0);
    }
    s
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The generator rows of the printed table: (name, J1, J2, eps1, eps2, delta).
fn rows(printed: &str) -> Vec<(String, [f64; 5])> {
    printed
        .lines()
        .filter(|l| l.starts_with("gauge ") || l.starts_with("bolt "))
        .map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            let (name, nums) = if f[0] == "bolt" {
                (format!("bolt {}", f[1]), &f[2..])
            } else {
                (f[0].to_string(), &f[1..])
            };
            let n: Vec<f64> = nums[..5].iter().map(|v| v.parse().unwrap()).collect();
            (name, [n[0], n[1], n[2], n[3], n[4]])
        })
        .collect()
}

#[test]
fn design_on_an_n4sid_model_prints_j1_j2_and_the_bounds_per_generator() {
    let dir = WorkDir::new("fddn4sid");
    let data = dir.join("rec.csv");
    std::fs::write(&data, record(300)).unwrap();
    let model = dir.join("model.toml");
    stdout(&filmcd(&[
        "ident",
        "n4sid",
        "--data",
        s(&data),
        "--out",
        s(&model),
        "--block-rows",
        "3",
    ]));
    let out = dir.join("design.toml");
    let printed = stdout(&filmcd(&[
        "fdd",
        "design",
        "--model",
        s(&model),
        "--out",
        s(&out),
    ]));
    let r = rows(&printed);
    let names: Vec<&str> = r.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["gauge", "bolt 1", "bolt 2"], "{printed}");
    for (name, [j1, j2, eps1, eps2, delta]) in &r {
        assert!(
            *j1 >= 0.0 && *j2 < 0.0 && *eps1 > 0.0 && *eps2 < 0.0,
            "{name}: {printed}"
        );
        // Δ = max(J1/ε1, ε2/J2) (Eq. 6.26–6.28 with φ₂ = ε₂/J₂).
        let want = (j1 / eps1).max(eps2 / j2);
        assert!(
            (delta - want).abs() <= 1e-3 * want.max(1.0),
            "{name}: Δ {delta} vs {want}"
        );
    }
    let d = filmcd::config::load_design(&out).expect("the written design loads");
    assert_eq!((d.lanes(), d.zones()), (2, 2));
    assert!(d.generators().iter().all(|g| g.threshold.is_none()));
}

#[test]
fn design_on_the_controllers_model_covers_every_bolt_and_the_runtime_refuses_it_without_thresholds()
{
    let dir = WorkDir::new("fddcfg");
    let repo = common::repo();
    let cfg = repo.join("runtime-config/line.toml");
    let out = dir.join("design.toml");
    let printed = stdout(&filmcd(&[
        "fdd",
        "design",
        "--config",
        s(&cfg),
        "--out",
        s(&out),
    ]));
    let r = rows(&printed);
    assert_eq!(r.len(), 50, "gauge and 49 bolts: {printed}");
    assert!(
        r.iter().all(|(_, [.., delta])| delta.is_finite()),
        "{printed}"
    );

    // A line config using it: refused, naming the design file and the key.
    let text = std::fs::read_to_string(&cfg).unwrap();
    let line = dir.join("line.toml");
    let with = |t: &str, design: &str| {
        t.replace(
            "# design_file = \"line.fdd.toml\"",
            &format!("design_file = {design:?}"),
        )
    };
    // Relative paths in the shipped file resolve from its folder: keep the model file's.
    std::fs::write(&line, with(&text, s(&out))).unwrap();
    let o = filmcd(&["check-config", s(&line)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(s(&out)) && err.contains("generators.centre"),
        "{err}"
    );

    // A design for another size of line.
    let small = text.replace("zones = 49\nlanes = 245", "zones = 10\nlanes = 50");
    std::fs::write(&line, with(&small, s(&out))).unwrap();
    let o = filmcd(&["check-config", s(&line)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("245 lanes × 49 zones"), "{err}");

    // A response the runtime does not know.
    let bad = text.replace("response = \"alarm\"", "response = \"shutdown\"");
    std::fs::write(&line, bad).unwrap();
    let o = filmcd(&["check-config", s(&line)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("fdd.response"), "{err}");
}
