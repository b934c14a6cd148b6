//! A grade change on the first-principles line (docs/operations.md, "Grade changes"): the plant
//! and the runtime as separate processes in lockstep (`filmcd demo --lockstep --line-signals`),
//! the loop closed on SC1's grade with its recipe's model; at 900 s the engineer loads the SC2
//! recipe (its bump-test model, delay 6 traverses; its line speed) as the whole line slows to
//! 0.316 × over two minutes (runtime-config/scenarios/grade-sc1-sc2.toml: same mass flow, so
//! the film goes from about 79 to about 250 µm). The loop opens at the load and closes again by
//! itself once film made at the new speed has reached the gauge and the line runs steadily.
//! Judged on the plant's truth against the optimum with the line's own response at SC2's
//! speeds: no setpoint beyond the recipe's limits or the move limit, and the true CD 2σ back
//! within 1.2 × of that optimum within a stated number of traverses.

mod common;
mod fp_support;

use filmcd_plant::line::LineModel;
use fp_support::{optimum, two_sigma};

const LOAD_S: f64 = 900.0;
const RAMP_END_S: f64 = 1020.0;
const GRADE_SPEED: f64 = 0.316;
const DURATION_S: f64 = 2700.0;
/// Traverses from the loop's re-engagement within which the true CD 2σ must be back within
/// 1.2 × of the new optimum, and stay there (measured: see docs/operations.md).
const BACK_WITHIN_TRAVERSES: usize = 30;

#[test]
fn a_grade_change_from_sc1_to_sc2_re_engages_by_itself_and_settles_near_the_new_optimum() {
    let shipped = common::repo().join("runtime-config");
    let work = std::env::temp_dir().join(common::unique("grade"));
    let (duration, load) = (DURATION_S.to_string(), format!("{LOAD_S}:sc2"));
    let scenario = shipped.join("scenarios/grade-sc1-sc2.toml");
    let s = fp_support::lockstep_demo(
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
            "--recipe".as_ref(),
            load.as_ref(),
            "--config-dir".as_ref(),
            shipped.as_os_str(),
        ],
    );
    let records = fp_support::truth_records(&work);
    // The controllers took the grade's model (delay 6) when the recipe came in.
    let plain = fp_support::runtime_log(&work);
    assert!(
        plain
            .lines()
            .any(|l| l.contains("recipe: the controllers take its model") && l.contains("delay=6")),
        "the runtime did not take SC2's model"
    );

    // The load was taken, the loop opened at it and closed again after the ramp by itself.
    assert_eq!(s["recipe_loads"][0]["status"], 0, "{}", s["recipe_loads"]);
    let states: Vec<(f64, &str)> = s["line_states"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| (v["at_s"].as_f64().unwrap(), v["state"].as_str().unwrap()))
        .collect();
    println!("line states: {states:?}");
    let opened = states
        .iter()
        .find(|(t, st)| *t >= LOAD_S - 1.0 && *st == "starting")
        .map(|x| x.0)
        .expect("the loop did not open at the grade change");
    let engaged = states
        .iter()
        .find(|(t, st)| *t > opened && *st == "running")
        .map(|x| x.0)
        .expect("the loop did not close again by itself");
    assert!(opened < LOAD_S + 5.0, "opened at {opened} s");
    assert!(
        engaged > RAMP_END_S,
        "closed at {engaged} s, before the ramp's end"
    );
    assert_eq!(states.last().unwrap().1, "running", "{states:?}");
    assert_eq!(
        s["alarms"],
        serde_json::json!([]),
        "alarms: {}",
        s["alarms"]
    );

    // Within the recipe's limits (10–90 %) and the IMC's move limit at every step.
    let (lo, hi) = (
        s["setpoint_min_pct"].as_f64().unwrap(),
        s["setpoint_max_pct"].as_f64().unwrap(),
    );
    assert!(
        (10.0..=90.0).contains(&lo) && (10.0..=90.0).contains(&hi),
        "{lo}–{hi} %"
    );
    let step = s["step_move_max_pct"].as_f64().unwrap();
    assert!(step <= 5.0 + 1e-9, "a step moved {step} %");

    // The new grade's optimum, on the line's own response at SC2's speeds.
    let rt: toml::Table = std::fs::read_to_string(shipped.join("line.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let edge = rt["control"]["edge_zones"].as_integer().unwrap() as usize;
    let plant = shipped.join("plant-fp-sc1.toml");
    let sc2 = fp_support::line_with(&plant, |l| l.set_line_speed(GRADE_SPEED).unwrap());
    let (optimal, mask) = optimum(&sc2, edge, 50.0);
    let sc1 = fp_support::line_with(&plant, |_| {});
    let (optimal_sc1, mask_sc1) = optimum(&sc1, edge, 50.0);
    let before: Vec<f64> = records
        .iter()
        .filter(|(t, _)| (LOAD_S - 300.0..LOAD_S).contains(t))
        .map(|(_, p)| two_sigma(p, &mask_sc1))
        .collect();
    // While open the writer holds SC1's setpoints; judged on SC2's lanes once the film made at
    // the new speed reaches the gauge.
    let open_worst = records
        .iter()
        .filter(|(t, _)| (opened..engaged).contains(t))
        .map(|(_, p)| two_sigma(p, &mask))
        .fold(0.0, f64::max);
    let after: Vec<(f64, f64)> = records
        .iter()
        .filter(|(t, _)| *t >= engaged)
        .map(|(t, p)| (*t, two_sigma(p, &mask)))
        .collect();
    // The first traverse from which the true 2σ stays within 1.2 × of the optimum.
    let back = after
        .iter()
        .rposition(|(_, v)| *v > 1.2 * optimal)
        .map_or(0, |i| i + 1);
    let tail: Vec<f64> = after.iter().rev().take(20).map(|x| x.1).collect();
    let settled = tail.iter().sum::<f64>() / tail.len() as f64;
    let worst = after.iter().map(|x| x.1).fold(0.0, f64::max);
    let _ = std::fs::remove_dir_all(&work);
    println!(
        "SC1 before the change: true CD 2σ {:.4} % (optimum {optimal_sc1:.4} %); the loop \
         opened at {opened:.0} s (worst while open {open_worst:.4} %), closed at {engaged:.0} s; \
         SC2 optimum {optimal:.4} %: worst after closing {worst:.4} %, within 1.2 × from traverse {back} after closing \
         (t = {:.0} s), last 20 traverses {settled:.4} % ({:.3} ×); setpoints {lo:.1}–{hi:.1} %, \
         largest step move {step:.2} %",
        before.iter().sum::<f64>() / before.len() as f64,
        after.get(back).map_or(f64::NAN, |x| x.0),
        settled / optimal,
    );
    assert!(
        back < after.len(),
        "never back within 1.2 × of the optimum {optimal} %: {after:?}"
    );
    assert!(
        back <= BACK_WITHIN_TRAVERSES,
        "back within 1.2 × only {back} traverses after closing (bound {BACK_WITHIN_TRAVERSES})"
    );
    assert!(
        settled <= 1.2 * optimal,
        "settled {settled} % vs {optimal} %"
    );
}
