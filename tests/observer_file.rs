//! The observer file: `filmcd design observer` writes it, `[control.observer] design_file`
//! loads it, and every way it can be wrong for the line is refused naming the file, the key and
//! the reason — at config load (version, model reference, β, region, finite numbers) or when
//! the controller is built at start (gains against the realised modes, observer stability).
//! On a 10-zone line so the design takes a moment.

mod common;

use std::path::Path;
use std::process::Command;

use filmcd::config::RuntimeConfig;

/// The shipped line.toml at 10 zones × 50 lanes, with `extra` appended to `[control.observer]`.
fn line(dir: &Path, observer: &str) -> std::path::PathBuf {
    let text = std::fs::read_to_string(common::repo().join("runtime-config/line.toml"))
        .unwrap()
        .replace("zones = 49\nlanes = 245", "zones = 10\nlanes = 50")
        .replace(
            "[control.observer]\n",
            &format!("[control.observer]\n{observer}\n"),
        );
    let p = dir.join("line.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn design(dir: &Path) -> std::path::PathBuf {
    let cfg = line(dir, "");
    let out = dir.join("line.observer.toml");
    let r = Command::new(common::filmcd_bin())
        .args(["design", "observer", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let said = String::from_utf8_lossy(&r.stdout);
    assert!(said.contains("designed 10 spatial modes"), "{said}");
    out
}

/// Loads the line with the observer file edited by `edit`; the config error, or the build
/// error of the observer at start.
fn load_edited(dir: &Path, file: &Path, edit: impl Fn(&str) -> String) -> Result<(), String> {
    let text = edit(&std::fs::read_to_string(file).unwrap());
    let edited = dir.join("edited.observer.toml");
    std::fs::write(&edited, text).unwrap();
    let cfg = RuntimeConfig::load(&line(dir, "design_file = \"edited.observer.toml\""))
        .map_err(|e| e.to_string())?;
    filmcd::runtime::observer::recipe(&cfg.control).map(|_| ())
}

/// An edit of the observer file's text.
type Edit = Box<dyn Fn(&str) -> String>;

#[test]
fn designed_file_loads_and_every_fault_in_it_is_named() {
    let dir = common::WorkDir::new("obsfile");
    let file = design(&dir);
    let text = std::fs::read_to_string(&file).unwrap();
    assert!(text.starts_with("# Observer gains"), "{text}");
    // The file as written loads, and its gains are the ones built.
    let cfg = RuntimeConfig::load(&line(&dir, "design_file = \"line.observer.toml\"")).unwrap();
    assert_eq!(
        cfg.control.observer.design_file.as_deref(),
        Some(file.as_path())
    );
    let recipe = filmcd::runtime::observer::recipe(&cfg.control).unwrap();
    assert_eq!(recipe.gains.len(), 10);
    let d = cfg.control.observer.design.as_ref().unwrap();
    // The line's design region (docs/observer.md), and both indices recorded.
    assert_eq!((d.design.region_lo, d.design.region_hi), (0.6, 0.95));
    assert!(d.design.j1.is_finite() && d.design.kalman_j1.is_finite());
    assert!(
        d.modes
            .iter()
            .flat_map(|m| &m.eigenvalues)
            .all(|l| (0.6..=0.95).contains(l))
    );
    assert_eq!(recipe.beta, d.beta());
    assert_eq!(
        recipe.gains[0].iter().copied().collect::<Vec<_>>(),
        d.modes[0].gain
    );

    let e = dir.join("edited.observer.toml").display().to_string();
    let states = d.modes[0].gain.len();
    let cases: Vec<(&str, Edit, String)> = vec![
        (
            "a newer version",
            Box::new(|t: &str| t.replace("version = 1", "version = 2")),
            format!("{e}: version: 2 is not a version this build reads (1)"),
        ),
        (
            "another model",
            Box::new(|t: &str| t.replace("kp = 0.15", "kp = 0.2")),
            format!(
                "{e}: model.kp: the gains were designed for 0.2, but the line's model has 0.15: \
                 design again for this model (`filmcd design observer`)"
            ),
        ),
        (
            "β out of range",
            Box::new(|t: &str| t.replacen("beta = 0.9", "beta = 1.5", 1)),
            format!("{e}: design.beta: must be in [0, 1), got 1.5"),
        ),
        (
            "NaN in a gain",
            Box::new(|t: &str| t.replacen("gain = [", "gain = [nan, ", 1)),
            format!("{e}: modes[0].gain: not finite"),
        ),
        (
            "a gain of the wrong length",
            Box::new(|t: &str| t.replacen("gain = [", "gain = [0.0, ", 1)),
            format!(
                "{e}: modes[0].gain: has {} entries, but the mode has {} states",
                states + 1,
                states
            ),
        ),
        (
            "an unknown key",
            Box::new(|t: &str| t.replace("[design]", "[design]\ngain_scale = 2.0")),
            // serde names the table (or the key) and the unknown field.
            format!("{e}: design"),
        ),
    ];
    for (what, edit, want) in cases {
        let got = load_edited(&dir, &file, edit).expect_err(what);
        assert!(
            got.starts_with(&want) && (what != "an unknown key" || got.contains("gain_scale")),
            "{what}:\n got  {got}\n want {want}"
        );
    }
    // A gain that makes the observer unstable: every entry ×100 on mode 0.
    let got = load_edited(&dir, &file, |t: &str| {
        let (head, rest) = t.split_once("gain = [").unwrap();
        let (list, tail) = rest.split_once(']').unwrap();
        let scaled: Vec<String> = list
            .split(',')
            .filter(|v| !v.trim().is_empty())
            .map(|v| (100.0 * v.trim().parse::<f64>().unwrap()).to_string())
            .collect();
        format!("{head}gain = [{}]{tail}", scaled.join(", "))
    })
    .expect_err("unstable");
    assert!(
        got.starts_with(&format!("{e}: modes[0].gain: gives an unstable observer")),
        "{got}"
    );
    // A file that is not there is named by the line's key.
    let got = RuntimeConfig::load(&line(&dir, "design_file = \"absent.toml\""))
        .unwrap_err()
        .to_string();
    assert!(
        got.contains("control.observer.design_file: ") && got.contains("absent.toml"),
        "{got}"
    );
}

#[test]
fn design_refuses_bad_arguments_with_exit_2() {
    let dir = common::WorkDir::new("obsargs");
    let cfg = line(&dir, "");
    for (args, want) in [
        (vec!["--beta", "1"], "--beta: must be in [0, 1), got 1"),
        (
            vec!["--region-lo", "-1.2"],
            "--region-lo, --region-hi: need −1 < lo < hi < 1",
        ),
    ] {
        let r = Command::new(common::filmcd_bin())
            .args(["design", "observer", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(dir.join("x.toml"))
            .args(&args)
            .output()
            .unwrap();
        assert_eq!(r.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(err.contains(want), "{args:?}: {err}");
        assert!(!dir.join("x.toml").exists());
    }
    let r = Command::new(common::filmcd_bin())
        .args(["design", "observer", "--out"])
        .arg(dir.join("x.toml"))
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("give --model or --config"));
}
