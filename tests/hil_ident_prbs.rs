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

use common::*;
use filmcd_core::ident::record;

const ZONES: usize = 10;
const TRAVERSES: usize = 600;

#[test]
fn prbs_record_of_the_plant_gives_an_8x8_n4sid_model_fitting_above_90_percent() {
    let line = IdentLine {
        zones: ZONES,
        lanes: 5 * ZONES,
        scale: 100.0,
        delay_s: 2.0,
        neck_in_lanes: 0.0,
    };
    let hil = Hil::ident_line("prbs", &line);
    let _plant = hil.start_plant(&[]);
    let _rt = hil.start_runtime(&["run"], "runtime");

    let csv = hil.path("prbs.csv");
    let (config, csv_path) = (hil.runtime_cfg.to_str().unwrap(), csv.to_str().unwrap());
    let traverses = TRAVERSES.to_string();
    hil.run_ident(
        &[
            "prbs",
            "--config",
            config,
            "--out",
            csv_path,
            "--order",
            "7",
            "--clock-period",
            "8",
            "--amplitude",
            "5",
            "--traverses",
            &traverses,
            "--outputs",
            "zones",
            "--edge-zones",
            "1",
            "--traverse-timeout",
            "20",
        ],
        "prbs",
    );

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
    hil.run_ident(
        &[
            "n4sid",
            "--data",
            csv_path,
            "--out",
            model_path.to_str().unwrap(),
            "--block-rows",
            "6",
            "--order",
            "16",
        ],
        "n4sid",
    );

    let model = filmcd::config::load_state_space(&model_path).unwrap();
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
