//! Bad input to `filmcd ident …` and to the model-file key: a clear error naming what is wrong
//! (file, line, column or key), exit code 2, and no output file written.

mod common;

use std::path::Path;
use std::process::{Command, Output};

use common::*;
use filmcd::config::RuntimeConfig;

fn ident(args: &[&str]) -> Output {
    Command::new(filmcd_bin())
        .arg("ident")
        .args(args)
        .output()
        .unwrap()
}

fn assert_refused(out: &Output, needles: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "exit code; stderr: {err}");
    for n in needles {
        assert!(err.contains(n), "stderr lacks {n:?}: {err}");
    }
}

fn work(tag: &str) -> WorkDir {
    WorkDir::new(tag)
}

/// A valid record of `rows` traverses: two pseudo-random binary inputs (an LCG's top bit) and
/// two outputs answering them through a first-order lag, so only the injected fault can fail.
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

/// `text` with field `field` of data row `row` (0-based) replaced by `value`.
fn with_field(text: &str, row: usize, field: usize, value: &str) -> String {
    let mut data = 0;
    text.lines()
        .map(|l| {
            if l.starts_with('#') || l.starts_with("traverse") {
                return l.to_string();
            }
            data += 1;
            if data - 1 != row {
                return l.to_string();
            }
            let mut f: Vec<&str> = l.split(',').collect();
            f[field] = value;
            f.join(",")
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn n4sid_on(dir: &Path, name: &str, text: &str) -> (Output, std::path::PathBuf) {
    let data = dir.join(name);
    std::fs::write(&data, text).unwrap();
    let out = dir.join(format!("{name}.model.toml"));
    let o = ident(&[
        "n4sid",
        "--data",
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--block-rows",
        "3",
    ]);
    (o, out)
}

#[test]
fn n4sid_refuses_bad_csv_nan_wrong_dimensions_and_unexciting_data() {
    let dir = work("csv");
    let good = record(200);
    let (ok, ok_out) = n4sid_on(&dir, "good.csv", &good);
    assert!(
        ok.status.success() && ok_out.exists(),
        "the unmodified record must identify: {}",
        String::from_utf8_lossy(&ok.stderr)
    );
    // The spatially reduced path takes the same record.
    let cd_out = dir.join("good-cd.toml");
    let cd = ident(&[
        "n4sid",
        "--data",
        dir.join("good.csv").to_str().unwrap(),
        "--out",
        cd_out.to_str().unwrap(),
        "--block-rows",
        "3",
        "--cd",
        "--fir-lags",
        "6",
    ]);
    assert!(
        cd.status.success() && cd_out.exists(),
        "--cd: {}",
        String::from_utf8_lossy(&cd.stderr)
    );
    let cases: Vec<(&str, String, Vec<&str>)> = vec![
        (
            "text.csv",
            with_field(&good, 0, 1, "forty-five"),
            vec!["line 3", "u1", "\"forty-five\" is not a number"],
        ),
        (
            "nan.csv",
            with_field(&good, 7, 3, "NaN"),
            vec!["line 10", "y1", "not a finite number"],
        ),
        (
            "short-row.csv",
            format!("{good}200,45,55,0.1\n"),
            vec!["line 203", "has 4 fields, the header has 5"],
        ),
        ("no-header.csv", "# nothing\n".into(), vec!["no header row"]),
        (
            "bad-column.csv",
            good.replace("traverse,u1,u2,y1,y2", "traverse,u1,u2,y1,z2"),
            vec!["\"z2\""],
        ),
        (
            "constant.csv",
            (0..200).fold(good.clone(), |t, k| with_field(&t, k, 1, "50")),
            vec!["input 0 is constant"],
        ),
        ("few.csv", record(12), vec!["too few"]),
    ];
    for (name, text, needles) in cases {
        let (o, out) = n4sid_on(&dir, name, &text);
        assert_refused(&o, &needles);
        assert!(!out.exists(), "{name}: a model file was written");
    }
}

#[test]
fn experiments_refuse_bad_settings_before_touching_the_line() {
    let dir = work("args");
    let mut rt: toml::Table = std::fs::read_to_string(repo().join("runtime-config/line.toml"))
        .unwrap()
        .parse()
        .unwrap();
    set(&mut rt, "line.id", unique("args"));
    rt.remove("socket");
    let local = dir.join("local.toml");
    std::fs::write(&local, toml::to_string(&rt).unwrap()).unwrap();
    set(&mut rt, "tasks.control.process", "external");
    let external = dir.join("external.toml");
    std::fs::write(&external, toml::to_string(&rt).unwrap()).unwrap();
    let (local, external) = (local.to_str().unwrap(), external.to_str().unwrap());
    let out = dir.join("out").display().to_string();

    // The control task must be out of the runtime: the experiment takes its place.
    assert_refused(
        &ident(&["bump", "--config", local, "--out", &out]),
        &["tasks.control.process must be \"external\""],
    );
    assert_refused(
        &ident(&["bump", "--config", external, "--out", &out, "--step", "NaN"]),
        &["--step"],
    );
    assert_refused(
        &ident(&[
            "bump", "--config", external, "--out", &out, "--zones", "3-60",
        ]),
        &["--zones"],
    );
    assert_refused(
        &ident(&["prbs", "--config", external, "--out", &out, "--order", "1"]),
        &["prbs.order"],
    );
    assert_refused(
        &ident(&[
            "prbs",
            "--config",
            external,
            "--out",
            &out,
            "--amplitude",
            "inf",
        ]),
        &["--amplitude"],
    );
    assert_refused(
        &ident(&[
            "prbs",
            "--config",
            external,
            "--out",
            &out,
            "--edge-zones",
            "25",
        ]),
        &["--edge-zones"],
    );
    assert!(!Path::new(&out).exists());
}

const MODEL: &str = r#"
[control.model]
kp = 0.15
sigma2 = 5.5
lanes_per_zone = 5.0
centre_offset = -2.0
alpha = 0.6
delay = 3

[lanemap]
zone_centre_lanes = [2.5, 7.0, 12.0, 16.5]

[ident]
method = "bump"
zones = 4
lanes = 20
baseline_traverses = 3
response_traverses = 13
shape = { kind = "gaussian", gain = 0.15, sigma2 = 5.5 }
measured_centres = [[0, 2.5], [3, 16.5]]
groups = []
"#;

fn line_with_model(dir: &Path, model: &str, extra: &str) -> Result<RuntimeConfig, String> {
    std::fs::write(dir.join("model.toml"), model).unwrap();
    let text = format!(
        "[line]\nid = \"m\"\nzones = 4\nlanes = 20\n\n[control]\nedge_zones = 0\nmodel_file = \"model.toml\"\n{extra}"
    );
    let line = dir.join("line.toml");
    std::fs::write(&line, text).unwrap();
    RuntimeConfig::load(&line).map_err(|e| e.to_string())
}

#[test]
fn model_file_key_loads_the_model_and_names_file_and_key_on_errors() {
    let dir = work("modelfile");
    let cfg = line_with_model(&dir, MODEL, "").unwrap();
    assert_eq!(cfg.control.model.alpha, 0.6);
    assert_eq!(cfg.control.model.delay, 3);
    assert_eq!(
        cfg.lanemap.zone_map,
        filmcd_core::lanemap::ZoneMap::Table(vec![2.5, 7.0, 12.0, 16.5])
    );

    let model_path = dir.join("model.toml").display().to_string();
    let refused = |model: &str| line_with_model(&dir, model, "").unwrap_err();
    let bad_kp = MODEL.replace("kp = 0.15", "kp = -1.0");
    let e = refused(&bad_kp);
    assert!(
        e.contains(&model_path) && e.contains("control.model.kp") && e.contains("-1"),
        "{e}"
    );
    let nan = MODEL.replace("alpha = 0.6", "alpha = nan");
    let e = refused(&nan);
    assert!(
        e.contains(&model_path) && e.contains("control.model.alpha"),
        "{e}"
    );
    let missing = MODEL.replace("delay = 3\n", "");
    let e = refused(&missing);
    assert!(
        e.contains(&model_path) && e.contains("control.model.delay") && e.contains("missing"),
        "{e}"
    );
    let bent = MODEL.replace("12.0, 16.5", "16.5, 12.0");
    let e = refused(&bent);
    assert!(
        e.contains("lanemap.zone_centre_lanes[3]") && e.contains("increase"),
        "{e}"
    );
    let other_line = MODEL.replace("zones = 4", "zones = 5");
    let e = refused(&other_line);
    assert!(e.contains("ident.zones") && e.contains("5 zones"), "{e}");
    // One definition per key.
    let e = line_with_model(&dir, MODEL, "\n[control.model]\nkp = 0.2\n").unwrap_err();
    assert!(
        e.contains("control.model") && e.contains("remove it here"),
        "{e}"
    );
    let e = line_with_model(
        &dir,
        MODEL,
        "\n[lanemap]\nzone_centre_lanes = [1.0, 2.0, 3.0, 4.0]\n",
    )
    .unwrap_err();
    assert!(
        e.contains("lanemap.zone_centre_lanes") && e.contains("remove it here"),
        "{e}"
    );
    std::fs::remove_file(dir.join("model.toml")).unwrap();
    let line = dir.join("line.toml");
    let e = RuntimeConfig::load(&line).unwrap_err().to_string();
    assert!(
        e.contains("control.model_file") && e.contains("cannot read"),
        "{e}"
    );
}
