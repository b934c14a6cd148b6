//! The first-principles line as the plant runs it in the demo, the optimum on the line's own
//! response, and the lockstep demo run: what the HIL tests that judge the loop on the plant's
//! truth share (hil_fp_demo.rs, hil_speed_schedule.rs, hil_grade_change.rs).

#![allow(dead_code)]

use std::path::Path;
use std::process::Command;

use filmcd_core::truth::{TrueResponse, TruthHeader, TruthRecord};
use filmcd_plant::config::{LineModelConfig, PlantConfig};
use filmcd_plant::line::LineModel;
use filmcd_plant::line::fp::FirstPrinciplesLine;
use nalgebra::{DMatrix, DVector};

pub const ZONES: usize = 49;
pub const LANES: usize = 245;

/// The plant's line as the demo runs it (49 × 245), its inputs set by `inputs` and one MD step
/// taken to carry the new widths to the gauge.
pub fn line_with(
    plant: &Path,
    inputs: impl FnOnce(&mut FirstPrinciplesLine),
) -> FirstPrinciplesLine {
    let mut t: toml::Table = std::fs::read_to_string(plant).unwrap().parse().unwrap();
    crate::common::set(&mut t, "line.zones", ZONES as i64);
    crate::common::set(&mut t, "line.lanes", LANES as i64);
    let cfg = PlantConfig::parse(&toml::to_string(&t).unwrap(), "plant.toml").unwrap();
    let LineModelConfig::FirstPrinciples {
        params,
        lip_error_pct,
        seed,
    } = cfg.line.model
    else {
        panic!("not the first-principles line");
    };
    let mut line = FirstPrinciplesLine::new(params, lip_error_pct, seed).unwrap();
    inputs(&mut line);
    let u = vec![line.reference_pct(); ZONES];
    line.step(line.params().md_step_s, &u).unwrap();
    line
}

/// Die-to-gauge transport time at the line's present speeds, s.
pub fn transport_s(line: &FirstPrinciplesLine) -> f64 {
    let (p, i) = (line.params(), line.inputs());
    p.units
        .iter()
        .map(|u| {
            let v = match u.speed {
                filmcd_plant::line::fp::params::SpeedGroup::Slow => p.slow_speed_m_s * i.slow_speed,
                filmcd_plant::line::fp::params::SpeedGroup::Fast => p.fast_speed_m_s * i.fast_speed,
            };
            u.length_m / v
        })
        .sum()
}

/// The optimum at the line's current inputs, on its own response and disturbance (its truth
/// header, as the plant writes it into the truth log).
pub fn optimum(line: &FirstPrinciplesLine, edge: usize, mean: f64) -> (f64, Vec<bool>) {
    let o = optimum_of(&line.truth_header(), edge, mean);
    (o.two_sigma, o.mask)
}

/// The optimum of a truth header.
pub struct Optimum {
    /// CD 2σ over the lanes the automatic zones own, %.
    pub two_sigma: f64,
    /// Those lanes.
    pub mask: Vec<bool>,
    /// The automatic zones (from `edge` to `zones − edge`) and their optimal setpoints, %.
    pub setpoints: Vec<(usize, f64)>,
}

/// min ‖W(d + R x)‖ with the automatic zones' mean at `mean` and the edge zones at the
/// reference, by its KKT system; W the lanes whose nearest response peak is an automatic zone's.
pub fn optimum_of(head: &TruthHeader, edge: usize, mean: f64) -> Optimum {
    let TrueResponse::SteadyState {
        gain, zone_centres, ..
    } = &head.response
    else {
        panic!("the first-principles plant must write its measured response");
    };
    let (n, m) = (head.zones, head.lanes);
    let auto: Vec<usize> = (edge..n - edge).collect();
    let owner = |l: usize| {
        (0..n)
            .min_by(|&a, &b| {
                let (da, db) = (zone_centres[a] - l as f64, zone_centres[b] - l as f64);
                da.abs().total_cmp(&db.abs()).then(b.cmp(&a))
            })
            .unwrap()
    };
    let mask: Vec<bool> = (0..m).map(|l| auto.contains(&owner(l))).collect();
    let w = DMatrix::from_diagonal(&DVector::from_iterator(
        m,
        mask.iter().map(|&c| if c { 1.0 } else { 0.0 }),
    ));
    // Free variables: the automatic zones' offsets x from the reference; y = d + R_a x.
    let k = auto.len();
    let ra = DMatrix::from_fn(m, k, |l, j| gain[auto[j]][l]);
    let dv = DVector::from_column_slice(&head.disturbance_pct);
    let mut kkt = DMatrix::zeros(k + 1, k + 1);
    kkt.view_mut((0, 0), (k, k))
        .copy_from(&(ra.transpose() * &w * &ra));
    let mut rhs = DVector::zeros(k + 1);
    rhs.rows_mut(0, k)
        .copy_from(&(-(ra.transpose() * &w * &dv)));
    for i in 0..k {
        kkt[(i, k)] = 1.0;
        kkt[(k, i)] = 1.0;
    }
    rhs[k] = (mean - head.reference_pct) * k as f64;
    let x = kkt.lu().solve(&rhs).expect("KKT system singular");
    let y = dv + &ra * x.rows(0, k);
    let setpoints = auto
        .iter()
        .zip(x.rows(0, k).iter())
        .map(|(&z, xi)| (z, head.reference_pct + xi))
        .collect();
    Optimum {
        two_sigma: two_sigma(y.as_slice(), &mask),
        mask,
        setpoints,
    }
}

/// 2σ of the lanes in `mask`.
pub fn two_sigma(v: &[f64], mask: &[bool]) -> f64 {
    let sel: Vec<f64> = v
        .iter()
        .zip(mask)
        .filter(|(_, m)| **m)
        .map(|(x, _)| *x)
        .collect();
    let mu = sel.iter().sum::<f64>() / sel.len() as f64;
    let var = sel.iter().map(|x| (x - mu).powi(2)).sum::<f64>() / (sel.len() as f64 - 1.0);
    2.0 * var.sqrt()
}

/// The truth log's records of a demo's work folder: (process time, true lane profile %).
pub fn truth_records(work: &Path) -> Vec<(f64, Vec<f64>)> {
    let truth = std::fs::read_to_string(work.join("truth.jsonl")).unwrap();
    truth
        .lines()
        .skip(1)
        .map(|l| {
            let r: TruthRecord = serde_json::from_str(l).unwrap();
            (r.t_s, r.lane_pct.into_owned())
        })
        .collect()
}

/// `filmcd demo --lockstep --plant first-principles --json` with `args`, its work folder kept at
/// `work`; the summary (its last stdout line). A failed demo fails the test, naming the folder.
pub fn lockstep_demo(work: &Path, args: &[&std::ffi::OsStr]) -> serde_json::Value {
    crate::common::plant_bin();
    let out = Command::new(crate::common::filmcd_bin())
        .args([
            "demo",
            "--lockstep",
            "--plant",
            "first-principles",
            "--json",
        ])
        .args(args)
        .arg("--work-dir")
        .arg(work)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "demo failed ({}): {}\nlogs in {}",
        out.status,
        String::from_utf8_lossy(&out.stderr),
        work.display()
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(stdout.lines().last().unwrap_or_default())
        .unwrap_or_else(|e| panic!("demo summary is not JSON ({e}): {stdout}"))
}

/// The runtime's log in a demo's work folder, without its colour codes.
pub fn runtime_log(work: &Path) -> String {
    let log: String = ["runtime.log", "runtime.err"]
        .iter()
        .map(|f| std::fs::read_to_string(work.join(f)).unwrap_or_default())
        .collect();
    crate::common::strip_ansi(&log)
}
