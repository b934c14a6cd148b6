//! The speed-scheduled model (docs/operations.md) on the first-principles line: the plant and
//! the runtime as separate processes in lockstep (`filmcd demo --lockstep --line-signals`), the
//! line PLC reporting a speed ramp of −20 % of the fast nip while the loop runs. The fast nip
//! sets the forward draw, the draw the neck-in (hil `line::fp`), the neck-in where each zone
//! acts on the gauge's lanes. The schedule's point at the slower speed is the identified
//! nominal table (runtime-config/model-fp-sc1.toml) moved by what the line model says the
//! slower draw moves each zone's response peak on the gauge's lanes, and its delay by the
//! longer transport. Judged on the plant's truth after the ramp, against the optimum with the
//! line's own response and disturbance at the slower speed: the scheduled model and the fixed
//! one, both measured.

mod common;
mod fp_support;

use std::path::Path;

use filmcd_plant::line::fp::{FirstPrinciplesLine, FpInputs};
use fp_support::{optimum, transport_s, two_sigma};
/// The ramp: −20 % of the fast-nip speed over 100 s from 400 s; judged over the last 600 s.
const RAMP_START_S: f64 = 400.0;
const RAMP_END_S: f64 = 500.0;
const SLOWER: f64 = 0.8;
const DURATION_S: f64 = 2000.0;
const WINDOW_S: f64 = 600.0;
/// The PLC's nominal line speed (plant-fp-sc1.toml [line_plc] speed_m_min).
const NOMINAL_M_MIN: f64 = 150.0;

/// The plant's line as the demo runs it, sped to `fast` × its fast-nip speed.
fn line_at(plant: &Path, fast: f64) -> FirstPrinciplesLine {
    fp_support::line_with(plant, |line| {
        let inputs = FpInputs {
            fast_speed: fast,
            ..line.inputs()
        };
        line.set_inputs(inputs).unwrap();
    })
}

/// The config folder of a run: the shipped files, the plant's line PLC on, the scenario, and
/// (`schedule`) the runtime's `[control.schedule]`.
fn config_dir(dir: &Path, schedule: Option<&toml::Table>) {
    let shipped = common::repo().join("runtime-config");
    std::fs::create_dir_all(dir).unwrap();
    for f in ["line.toml", "model-fp-sc1.toml", "plant-fp-sc1.toml"] {
        std::fs::copy(shipped.join(f), dir.join(f)).unwrap();
    }
    if let Some(s) = schedule {
        let mut rt: toml::Table = std::fs::read_to_string(dir.join("line.toml"))
            .unwrap()
            .parse()
            .unwrap();
        rt["control"]
            .as_table_mut()
            .unwrap()
            .insert("schedule".into(), toml::Value::Table(s.clone()));
        std::fs::write(dir.join("line.toml"), toml::to_string(&rt).unwrap()).unwrap();
    }
    let scenario = format!(
        "name = \"speed-ramp\"\ndescription = \"fast nip -20 %\"\nseed = 3\n\n[[event]]\n\
         kind = \"speed-ramp\"\nstart_s = {RAMP_START_S:.1}\nend_s = {RAMP_END_S:.1}\n\
         amplitude_pct = {:.1}\n",
        (SLOWER - 1.0) * 100.0
    );
    std::fs::write(dir.join("ramp.toml"), scenario).unwrap();
}

/// What one run gave: the truth log's records (process time, lane profile), the schedule's
/// switches in the runtime's log, the demo's largest step move between control steps, %.
struct Run {
    records: Vec<(f64, Vec<f64>)>,
    switches: usize,
    step_move_max_pct: f64,
    setpoint_range_pct: (f64, f64),
}

/// One lockstep demo run.
fn run(dir: &Path, tag: &str) -> Run {
    let work = dir.join(format!("work-{tag}"));
    let (duration, scenario) = (DURATION_S.to_string(), dir.join("ramp.toml"));
    let summary = fp_support::lockstep_demo(
        &work,
        &[
            "--line-signals".as_ref(),
            "--controller".as_ref(),
            "imc".as_ref(),
            "--time-scale".as_ref(),
            "30".as_ref(),
            "--duration".as_ref(),
            duration.as_ref(),
            "--scenario".as_ref(),
            scenario.as_os_str(),
            "--config-dir".as_ref(),
            dir.as_os_str(),
        ],
    );
    let switches = fp_support::runtime_log(&work)
        .matches("speed schedule: the controllers take")
        .count();
    let f = |k: &str| summary[k].as_f64().unwrap_or(f64::NAN);
    let records = fp_support::truth_records(&work);
    Run {
        records,
        switches,
        step_move_max_pct: f("step_move_max_pct"),
        setpoint_range_pct: (f("setpoint_min_pct"), f("setpoint_max_pct")),
    }
}

/// Mean true CD 2σ over the window at the end of the run.
fn settled_two_sigma(records: &[(f64, Vec<f64>)], mask: &[bool]) -> f64 {
    let from = DURATION_S - WINDOW_S;
    let v: Vec<f64> = records
        .iter()
        .filter(|(t, _)| *t >= from)
        .map(|(_, p)| two_sigma(p, mask))
        .collect();
    assert!(v.len() > 10, "only {} truth records in the window", v.len());
    v.iter().sum::<f64>() / v.len() as f64
}

#[test]
fn a_speed_ramp_keeps_the_true_profile_near_the_optimum_with_the_scheduled_model() {
    common::plant_bin();
    let dir = std::env::temp_dir().join(common::unique("speedsched"));
    let shipped = common::repo().join("runtime-config");
    let plant = shipped.join("plant-fp-sc1.toml");
    let rt: toml::Table = std::fs::read_to_string(shipped.join("line.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let edge = rt["control"]["edge_zones"].as_integer().unwrap() as usize;
    let mean = rt["control"]["imc"]["operating_mean_pct"]
        .as_float()
        .unwrap();
    let model: toml::Table = std::fs::read_to_string(shipped.join("model-fp-sc1.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let table: Vec<f64> = model["lanemap"]["zone_centre_lanes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_float().unwrap())
        .collect();
    let delay = model["control"]["model"]["delay"].as_integer().unwrap();

    // The schedule's slower point: the identified table moved as the line model moves each
    // zone's peak on the gauge's lanes, the delay by the longer transport in traverses.
    let nominal = line_at(&plant, 1.0);
    let slower = line_at(&plant, SLOWER);
    let (g1, g2) = (
        nominal.gauge_zone_centres(1.0),
        slower.gauge_zone_centres(1.0),
    );
    let moved: Vec<f64> = g1.iter().zip(&g2).map(|(a, b)| b - a).collect();
    let max_move = moved.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let slow_table: Vec<f64> = table
        .iter()
        .zip(&moved)
        .map(|(c, d)| (c + d).max(-0.5))
        .collect();
    let traverse_s = 21.0;
    let extra = transport_s(&slower) - transport_s(&nominal);
    let slow_delay = delay + (extra / traverse_s).round() as i64;
    println!(
        "neck-in: zone centres move by up to {max_move:.3} lanes at {SLOWER} × the fast nip; \
         transport +{extra:.1} s (delay {delay} → {slow_delay} traverses)"
    );
    let point = |speed: f64, delay: i64, c: &[f64]| {
        let mut t = toml::Table::new();
        t.insert("speed_m_min".into(), speed.into());
        t.insert("delay".into(), delay.into());
        t.insert(
            "zone_centre_lanes".into(),
            toml::Value::Array(c.iter().map(|&v| v.into()).collect()),
        );
        toml::Value::Table(t)
    };
    let mut schedule = toml::Table::new();
    schedule.insert(
        "points".into(),
        toml::Value::Array(vec![
            point(NOMINAL_M_MIN * SLOWER, slow_delay, &slow_table),
            point(NOMINAL_M_MIN, delay, &table),
        ]),
    );
    // A threshold below the move, so the ramp takes the controllers through the switch.
    let switch_lanes = (max_move / 3.0).clamp(0.001, 0.25);
    schedule.insert("switch_lanes".into(), switch_lanes.into());

    let (optimal, mask) = optimum(&slower, edge, mean);
    let fixed_dir = dir.join("fixed");
    config_dir(&fixed_dir, None);
    let sched_dir = dir.join("scheduled");
    config_dir(&sched_dir, Some(&schedule));
    // The two runs side by side: each is its own plant and runtime in lockstep.
    let (fixed_run, sched_run) = std::thread::scope(|s| {
        let fixed = s.spawn(|| run(&fixed_dir, "fixed"));
        let scheduled = run(&sched_dir, "scheduled");
        (fixed.join().unwrap(), scheduled)
    });
    let fixed = settled_two_sigma(&fixed_run.records, &mask);
    let scheduled = settled_two_sigma(&sched_run.records, &mask);
    let _ = std::fs::remove_dir_all(&dir);
    println!(
        "after the ramp: optimum {optimal:.4} %, fixed model {fixed:.4} % ({:.3} ×), scheduled \
         {scheduled:.4} % ({:.3} ×); switches: fixed {}, scheduled {} (switch_lanes \
         {switch_lanes:.4}); largest step move fixed {:.3} %, scheduled {:.3} %; setpoints \
         scheduled {:.2?} %",
        fixed / optimal,
        scheduled / optimal,
        fixed_run.switches,
        sched_run.switches,
        fixed_run.step_move_max_pct,
        sched_run.step_move_max_pct,
        sched_run.setpoint_range_pct,
    );
    assert_eq!(fixed_run.switches, 0, "no schedule, no switch");
    assert!(sched_run.switches >= 1, "the ramp switched no model");
    // Bumpless: no control step moves a zone further than the IMC's move limit.
    assert!(
        sched_run.step_move_max_pct <= 5.0 + 1e-9,
        "a step moved {} %",
        sched_run.step_move_max_pct
    );
    assert!(
        scheduled <= 1.2 * optimal,
        "scheduled {scheduled} % vs optimum {optimal} %"
    );
    // The switches cost nothing against the fixed model. On this line the fixed model holds as
    // well (docs/operations.md: the map moves by thousandths of a lane, the delay by a fifth of
    // a traverse, and the steady state does not depend on the delay), which is measured, not
    // assumed: a fixed model off the optimum by more than the same 1.2 × would fail here.
    assert!(
        scheduled <= 1.01 * fixed,
        "scheduled {scheduled} % vs fixed {fixed} %"
    );
    assert!(
        fixed <= 1.2 * optimal,
        "fixed {fixed} % vs optimum {optimal} %"
    );
}
