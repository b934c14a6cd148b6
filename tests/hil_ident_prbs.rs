//! `filmcd ident prbs` on the die-response plant at the thesis' identification size (10 zones,
//! edges removed: 8 inputs × 8 zone outputs, thesis Appendix B.2), then `filmcd ident n4sid` on
//! the recorded CSV: ψ_i of Eq. B.6 above 90 % for every output (thesis Fig. B.1).
//!
//! Time scale: a 1 m wide line (5.8 s traverse, 20 s lag, 2 s delay) at 100× real time; 600
//! traverses take about 35 s of wall time.
//!
//! Experiment design: the lane map's profile filter and tilt filter are off
//! (`filter_alpha = tilt_alpha = 0`), so the record has the plant's dynamics only; the bits are
//! held 8 traverses (46 s, about two lag time constants), because the zigzag scan measures each
//! zone at a direction-dependent time within its traverse, an error in proportion to how fast
//! the profile moves that an LTI model cannot follow. The order is read from the singular values
//! (the step after the 16th: two states per zone, the lag and the part-traverse delay) and set
//! with `--order`, as the thesis chose R = 14 for its model.

mod common;

use std::process::Command;

use common::*;
use filmcd_core::ident::{IdentifiedModel, ModelFile, record};

const ZONES: usize = 10;
const TRAVERSES: usize = 600;

#[test]
fn prbs_record_of_the_plant_gives_an_8x8_n4sid_model_fitting_above_90_percent() {
    let mut hil = Hil::new("prbs", 10.0, 100.0);
    set(&mut hil.rt, "line.zones", ZONES as i64);
    set(&mut hil.rt, "line.lanes", 5 * ZONES as i64);
    set(&mut hil.rt, "tasks.control.process", "external");
    set(&mut hil.rt, "writer.write_period_ms", 10.0);
    set(&mut hil.rt, "writer.max_move_pct", 20.0);
    set(&mut hil.rt, "lanemap.filter_alpha", 0.0);
    set(&mut hil.rt, "lanemap.tilt_alpha", 0.0);
    set(&mut hil.plant, "line.zones", ZONES as i64);
    set(&mut hil.plant, "line.lanes", 5 * ZONES as i64);
    set(&mut hil.plant, "line.width_mm", 100.0 * ZONES as f64);
    set(&mut hil.plant, "line.time_constant_s", 20.0);
    set(&mut hil.plant, "line.delay_s", 2.0);
    set(&mut hil.plant, "can.rate_limit_pct_per_s", 100.0);
    set(&mut hil.plant, "can.output_tau_s", 0.5);
    hil.write();
    let _plant = hil.start_plant(&[]);
    let _rt = hil.start_runtime(&["run"], "runtime");

    let csv = hil.path("prbs.csv");
    let t0 = std::time::Instant::now();
    let status = Command::new(filmcd_bin())
        .args(["ident", "prbs", "--config"])
        .arg(&hil.runtime_cfg)
        .arg("--out")
        .arg(&csv)
        .args(["--order", "7", "--clock-period", "8", "--amplitude", "5"])
        .args(["--traverses", &TRAVERSES.to_string(), "--outputs", "zones"])
        .args(["--edge-zones", "1", "--traverse-timeout", "20"])
        .stderr(std::fs::File::create(hil.path("prbs.err")).unwrap())
        .status()
        .unwrap();
    assert!(
        status.success(),
        "ident prbs failed: {}\nruntime: {}",
        hil.read("prbs.err"),
        hil.read("runtime.err")
    );
    eprintln!("PRBS experiment: {:.1} s wall", t0.elapsed().as_secs_f64());

    // The record: a documented header and 8 × 8 channels, one row per traverse.
    let text = std::fs::read_to_string(&csv).unwrap();
    let rec = record::parse(&text).unwrap();
    assert_eq!(rec.input_ids, (1..=8).collect::<Vec<_>>());
    assert_eq!(rec.output_ids, (1..=8).collect::<Vec<_>>());
    assert_eq!(rec.data.samples(), TRAVERSES);
    for needle in [
        "units:",
        "% deviation from the scan mean",
        "order 7",
        "clock_period 8",
    ] {
        assert!(
            rec.comments.iter().any(|c| c.contains(needle)),
            "header lacks {needle:?}: {:?}",
            rec.comments
        );
    }
    // Every input takes exactly the two PRBS levels around its operating point.
    for row in rec.data.u().row_iter() {
        let (lo, hi) = (row.min(), row.max());
        assert!((hi - lo - 10.0).abs() < 1e-9, "levels {lo}..{hi}");
        assert!(row.iter().all(|&v| v == lo || v == hi));
    }

    let model_path = hil.path("n4sid.toml");
    let t1 = std::time::Instant::now();
    let out = Command::new(filmcd_bin())
        .args(["ident", "n4sid", "--data"])
        .arg(&csv)
        .arg("--out")
        .arg(&model_path)
        .args(["--block-rows", "6", "--order", "16"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "ident n4sid failed: {}{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("N4SID: {:.2} s wall\n{stdout}", t1.elapsed().as_secs_f64());

    let file: ModelFile = toml::from_str(&std::fs::read_to_string(&model_path).unwrap()).unwrap();
    let model = IdentifiedModel::from_file(file).unwrap();
    assert_eq!(model.model.inputs(), 8);
    assert_eq!(model.model.outputs(), 8);
    assert!(model.meta.spectral_radius < 1.0);
    for (i, psi) in model.meta.fit_percent.iter().enumerate() {
        assert!(
            *psi > 90.0,
            "output {i}: ψ = {psi:.2} % (thesis Fig. B.1: > 90 %)"
        );
    }
}
