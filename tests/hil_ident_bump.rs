//! `filmcd ident bump` on the die-response plant, through the real path (ident process →
//! setpoint service → bolt-writer → CAN → heater nodes → die → gauge → ingest → lane map), and
//! the model file it writes loaded by the runtime and closing the loop with IMC.
//!
//! Time scale: a 20-zone / 100-lane line (2 m wide, a 9.8 s traverse) with a 20 s lag and 14 s
//! delay runs at 50× real time, so each bump test takes about 20 s of wall time.

mod common;

use std::path::Path;
use std::process::Command;

use common::*;
use filmcd::config::RuntimeConfig;
use filmcd_core::lanemap::ZoneMap;
use filmcd_core::model::ControlModelFile;
use filmcd_plant::config::{LineModelConfig, PlantConfig};

const ZONES: usize = 20;
const LANES: usize = 100;
const SCALE: f64 = 50.0;
const STEP: f64 = 10.0;

fn ident_bench(tag: &str, neck_in_lanes: f64) -> Hil {
    let line = IdentLine {
        zones: ZONES,
        lanes: LANES,
        scale: SCALE,
        delay_s: 14.0,
        neck_in_lanes,
    };
    Hil::ident_line(tag, &line)
}

/// The plant's true values in the controllers' terms.
struct Truth {
    kp: f64,
    sigma2: f64,
    centres: Vec<f64>,
    alpha: f64,
    /// Delay of the discrete model whose samples are the traverses (see `true_delay`).
    delay: usize,
    delay_exact: f64,
}

/// The discrete delay d of Eq. 5.1 that matches the plant: a step applied when traverse k
/// arrives reaches the gauge D_eff later; traverse k + j is measured, on average, a dwell plus
/// half a travel after traverse k + j − 1 ended. Matching 1 − α^(j − d + 1) of Eq. 5.2 to the
/// continuous 1 − e^(−(t − D_eff)/τ) at those mean times gives
/// d = 2 + (D_eff − dwell − travel/2) / T.
fn truth(plant_cfg: &Path) -> Truth {
    let cfg = PlantConfig::load(plant_cfg).unwrap();
    let LineModelConfig::DieResponse(p) = &cfg.line.model else {
        panic!("die-response plant expected")
    };
    let g = |k: &str| cfg.gauge[k].as_float().unwrap();
    let c = |k: &str| cfg.can[k].as_float().unwrap();
    let travel = (p.width_mm + 2.0 * g("margin_mm")) / (g("speed_m_s") * 1000.0);
    let dwell = g("dwell_s");
    let t = travel + dwell;
    let heater_lag = c("output_tau_s") + 0.5 * STEP / c("rate_limit_pct_per_s");
    let d_eff = p.delay_s + heater_lag;
    let delay_exact = 2.0 + (d_eff - dwell - travel / 2.0) / t;
    Truth {
        kp: p.kp,
        sigma2: p.spatial.sigma2,
        centres: (0..ZONES).map(|n| p.zone_centre_lane(n)).collect(),
        alpha: (-t / p.time_constant_s).exp(),
        delay: delay_exact.round() as usize,
        delay_exact,
    }
}

/// Runs `filmcd ident bump` against the bench; returns the model file's path.
fn bump(hil: &Hil) -> std::path::PathBuf {
    let _plant = hil.start_plant(&[]);
    let _rt = hil.start_runtime(&["run"], "runtime");
    let out = hil.path("model.toml");
    let (config, model) = (hil.runtime_cfg.to_str().unwrap(), out.to_str().unwrap());
    let step = STEP.to_string();
    hil.run_ident(
        &[
            "bump",
            "--config",
            config,
            "--out",
            model,
            "--step",
            &step,
            "--spacing",
            "4",
            "--baseline",
            "3",
            "--hold",
            "12",
            "--settle",
            "10",
            "--traverse-timeout",
            "20",
        ],
        "ident",
    );
    out
}

fn read_model(path: &Path) -> ControlModelFile {
    toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn bump_test_recovers_gain_width_alignment_and_delay_of_a_necked_in_plant() {
    let hil = ident_bench("bump", 3.0);
    let truth = truth(&hil.plant_cfg);
    // The design keeps the true delay away from a rounding boundary, so "exact" means something.
    assert!(
        (truth.delay_exact - truth.delay as f64).abs() < 0.3,
        "test design: true delay {} is too close to a boundary",
        truth.delay_exact
    );
    let out = bump(&hil);
    let f = read_model(&out);
    let m = f.control.model;
    let centres = f.lanemap.as_ref().unwrap().zone_centre_lanes.clone();

    let gain_err = (m.kp - truth.kp) / truth.kp;
    let width_err = (m.sigma2.sqrt() - truth.sigma2.sqrt()) / truth.sigma2.sqrt();
    let worst = (0..ZONES)
        .map(|z| (centres[z] - truth.centres[z]).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "identified kp {:.4} (true {}, {:+.2} %), σ² {:.3} (true {}, σ {:+.2} %), α {:.3} (true {:.3}), \
         delay {} (true {} from {:.2}), worst alignment error {:.3} lanes",
        m.kp,
        truth.kp,
        100.0 * gain_err,
        m.sigma2,
        truth.sigma2,
        100.0 * width_err,
        m.alpha,
        truth.alpha,
        m.delay,
        truth.delay,
        truth.delay_exact,
        worst
    );
    assert!(
        gain_err.abs() < 0.05,
        "gain off by {:.2} %",
        100.0 * gain_err
    );
    assert!(
        width_err.abs() < 0.05,
        "width off by {:.2} %",
        100.0 * width_err
    );
    assert_eq!(m.delay as usize, truth.delay, "delay");
    assert_eq!(centres.len(), ZONES);
    for (z, (got, want)) in centres.iter().zip(&truth.centres).enumerate() {
        assert!(
            (got - want).abs() < 0.5,
            "zone {z}: centre {got} vs true {want}"
        );
    }
    // The neck-in is what makes the map non-linear: the fitted straight line alone misses the
    // edge zone by more than the tolerance, the bent map does not.
    let line0 = m.lanes_per_zone + m.centre_offset - 1.0;
    assert!(
        (line0 - truth.centres[0]).abs() > 0.5,
        "straight line {line0} vs true {}: the plant's neck-in is not exercised",
        truth.centres[0]
    );

    // The runtime loads the model file: [control.model] and the lane map's table come from it.
    let mut rt = hil.rt.clone();
    rt.get_mut("control")
        .and_then(|c| c.as_table_mut())
        .unwrap()
        .remove("model");
    set(&mut rt, "control.model_file", out.display().to_string());
    let line = hil.path("line-identified.toml");
    std::fs::write(&line, toml::to_string(&rt).unwrap()).unwrap();
    let cfg = RuntimeConfig::load(&line).unwrap();
    assert_eq!(cfg.control.model.kp, m.kp);
    assert_eq!(cfg.control.model.sigma2, m.sigma2);
    assert_eq!(cfg.control.model.delay, m.delay as usize);
    assert_eq!(cfg.lanemap.zone_map, ZoneMap::Table(centres));
}

#[test]
fn imc_closes_the_loop_on_a_bump_identified_model_of_a_necked_in_plant() {
    // Necked in: the controllers need the identified centre table, not only the straight line.
    let hil = ident_bench("bumpimc", 3.0);
    let out = bump(&hil);

    // `filmcd demo` with the shipped line.toml, its [control.model] replaced by the model file,
    // on the same plant: the runtime loads the identified model and IMC closes the loop.
    let dir = hil.path("demo-config");
    std::fs::create_dir_all(&dir).unwrap();
    let mut line: toml::Table = std::fs::read_to_string(repo().join("runtime-config/line.toml"))
        .unwrap()
        .parse()
        .unwrap();
    line.get_mut("control")
        .and_then(|c| c.as_table_mut())
        .unwrap()
        .remove("model");
    set(&mut line, "control.model_file", out.display().to_string());
    std::fs::write(dir.join("line.toml"), toml::to_string(&line).unwrap()).unwrap();
    std::fs::write(
        dir.join("plant-die-response.toml"),
        toml::to_string(&hil.plant).unwrap(),
    )
    .unwrap();
    let output = Command::new(filmcd_bin())
        .args(["demo", "--json", "--controller", "imc", "--zones"])
        .arg(ZONES.to_string())
        .args(["--time-scale", "25", "--duration", "600"])
        .arg("--config-dir")
        .arg(&dir)
        .arg("--work-dir")
        .arg(hil.path("demo"))
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "demo failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let s: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    // The optimum is the necked-in plant's own (its centres from the truth log).
    assert_eq!(s["optimum_model"], "plant", "{s}");
    let (open, closed, best) = (
        s["open_loop_2sigma_pct"].as_f64().unwrap(),
        s["closed_loop_2sigma_pct"].as_f64().unwrap(),
        s["optimal_2sigma_pct"].as_f64().unwrap(),
    );
    eprintln!(
        "IMC on the identified model: open {open:.3} %, closed {closed:.3} %, optimum {best:.3} %"
    );
    assert!(closed < 0.5 * open, "closed {closed} vs open {open}");
    assert!(
        closed < 1.25 * best + 0.01,
        "closed {closed} vs optimum {best}"
    );
    // The demo's runtime ran on the identified model, not the shipped one.
    let ran = RuntimeConfig::load(&hil.path("demo").join("line.toml")).unwrap();
    let m = read_model(&out).control.model;
    assert_eq!(ran.control.model.kp, m.kp);
    assert_eq!(ran.control.model.sigma2, m.sigma2);
    assert_eq!(ran.control.model.alpha, m.alpha);
    // … and its Gr peaks on the identified centre table, not the straight line.
    let table = read_model(&out).lanemap.map(|l| l.zone_centre_lanes);
    assert!(table.is_some(), "the model file has no centre table");
    assert_eq!(ran.control.model.zone_centres, table);
}
