//! Closed-loop tests of both controllers on the die response model (49 zones / 245 lanes) with
//! model–plant mismatch.

mod control_common;

use control_common::*;
use filmcd_core::control::{CdController, ControlModel, Imc, Industrial, StepStatus, two_sigma};

const STEPS: usize = 120;
const TAIL: usize = 20;

fn scenario(seed: u64) -> (Plant, Vec<filmcd_core::control::ZoneState>, Vec<f64>) {
    let model = plant_model();
    let roles = roles(model.zones);
    let u0 = vec![50.0; model.zones];
    let plant = Plant::at_rest(model.clone(), &u0, disturbance(model.lanes, seed, 3.0));
    (plant, roles, u0)
}

fn check_imc(gain: f64, width: f64, seed: u64) {
    let (mut plant, roles, u0) = scenario(seed);
    let mask = controlled_mask(&plant.model, &roles);
    let open_loop = two_sigma(&plant.profile(), &mask).unwrap();
    let (optimal, _) = optimal_two_sigma(&plant, &roles, &u0);
    let mut imc = Imc::new(mismatched(gain, width), imc_tuning()).unwrap();
    imc.reset_to(&u0);
    let r = run(&mut imc, &mut plant, &roles, &u0, STEPS, 0.02, seed + 1);
    let closed = tail_two_sigma(&r, &mask, TAIL);
    eprintln!(
        "imc gain {gain} width {width}: open {open_loop:.3} closed {closed:.3} optimal {optimal:.3}"
    );
    assert!(
        r.statuses.iter().all(|s| *s == StepStatus::Updated),
        "{:?}",
        r.statuses.iter().find(|s| **s != StepStatus::Updated)
    );
    assert!(
        closed < 0.5 * open_loop,
        "IMC did not reduce 2σ: {closed} vs open loop {open_loop}"
    );
    assert!(
        closed <= 1.2 * optimal,
        "IMC 2σ {closed} > 1.2 × optimal {optimal}"
    );
}

#[test]
fn imc_steady_2sigma_within_1_2_of_optimal_with_low_gain_wide_model() {
    check_imc(0.85, 1.15, 11);
}

#[test]
fn imc_steady_2sigma_within_1_2_of_optimal_with_high_gain_narrow_model() {
    check_imc(1.15, 0.85, 12);
}

fn check_industrial(gain: f64, width: f64, seed: u64) {
    let (mut plant, roles, u0) = scenario(seed);
    let mask = controlled_mask(&plant.model, &roles);
    let open_loop = two_sigma(&plant.profile(), &mask).unwrap();
    let (optimal, _) = optimal_two_sigma(&plant, &roles, &u0);
    let mut ind = Industrial::new(mismatched(gain, width), industrial_tuning()).unwrap();
    ind.reset_to(&u0);
    let r = run(&mut ind, &mut plant, &roles, &u0, STEPS, 0.02, seed + 1);
    let closed = tail_two_sigma(&r, &mask, TAIL);
    eprintln!(
        "industrial gain {gain} width {width}: open {open_loop:.3} closed {closed:.3} optimal {optimal:.3}"
    );
    assert!(r.statuses.iter().all(|s| *s == StepStatus::Updated));
    assert!(
        closed < 0.5 * open_loop,
        "industrial did not reduce 2σ: {closed} vs {open_loop}"
    );
    assert!(
        closed <= 1.5 * optimal,
        "industrial 2σ {closed} > 1.5 × optimal {optimal}"
    );
}

#[test]
fn industrial_steady_2sigma_within_1_5_of_optimal_with_low_gain_wide_model() {
    check_industrial(0.85, 1.15, 21);
}

#[test]
fn industrial_steady_2sigma_within_1_5_of_optimal_with_high_gain_narrow_model() {
    check_industrial(1.15, 0.85, 22);
}

/// A necked-in line: zone n's response peaks `NECK_IN`·ξ³ lanes inward of the straight line
/// (ξ ∈ [−1, 1] across the sheet, the HIL plant's `line.neck_in_lanes`).
const NECK_IN: f64 = 4.0;

fn necked_in(model: &ControlModel) -> ControlModel {
    let half = (model.lanes as f64 - 1.0) / 2.0;
    let centres = (0..model.zones)
        .map(|n| {
            let c = model.centre_lane(n);
            let xi = (c - half) / half;
            c - NECK_IN * xi.powi(3)
        })
        .collect();
    ControlModel {
        zone_centres: Some(centres),
        ..model.clone()
    }
}

/// IMC on a necked-in line, with the controllers' Gr on the straight zone → lane line and on the
/// measured centre table: the table brings it to the optimum, the straight line does not.
#[test]
fn imc_on_a_necked_in_line_reaches_the_optimum_only_with_the_zone_centre_table() {
    let seed = 31;
    let line = plant_model();
    let bent = necked_in(&line);
    let roles = roles(line.zones);
    let u0 = vec![50.0; line.zones];
    let closed = |model: ControlModel| {
        let mut plant = Plant::at_rest(bent.clone(), &u0, disturbance(line.lanes, seed, 3.0));
        let mut imc = Imc::new(model, imc_tuning()).unwrap();
        imc.reset_to(&u0);
        let r = run(&mut imc, &mut plant, &roles, &u0, STEPS, 0.02, seed + 1);
        let mask = controlled_mask(&plant.model, &roles);
        let (optimal, _) = optimal_two_sigma(&plant, &roles, &u0);
        (tail_two_sigma(&r, &mask, TAIL), optimal)
    };
    let (with_table, optimal) = closed(bent.clone());
    let (with_line, _) = closed(line.clone());
    eprintln!(
        "necked-in line: optimum {optimal:.3}, IMC with the table {with_table:.3}, with the straight line {with_line:.3}"
    );
    assert!(
        with_table <= 1.2 * optimal,
        "with the table {with_table} vs optimum {optimal}"
    );
    assert!(
        with_line > 1.2 * optimal,
        "the straight line reached {with_line} against the optimum {optimal}: the neck-in is not exercised"
    );
}
