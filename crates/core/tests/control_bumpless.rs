//! Bumpless switching between the controllers and the offline optimum's correctness.

mod control_common;

use control_common::*;
use filmcd_core::control::{CdController, Imc, Industrial, ZoneState, optimal_setpoints};

const MAX_MOVE: f64 = 5.0; // imc_tuning().max_move_pct

fn max_move(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn switch_industrial_to_imc_and_back_moves_no_zone_more_than_the_max_move() {
    let model = plant_model();
    let roles = roles(model.zones);
    let u0 = vec![50.0; model.zones];
    let mut plant = Plant::at_rest(model.clone(), &u0, disturbance(model.lanes, 41, 3.0));
    let m = mismatched(0.85, 1.15);
    let mut ind = Industrial::new(m.clone(), industrial_tuning()).unwrap();
    let mut imc = Imc::new(m, imc_tuning()).unwrap();

    ind.reset_to(&u0);
    let r = run(&mut ind, &mut plant, &roles, &u0, 6, 0.02, 1); // still moving
    let applied = r.u.last().unwrap().clone();
    imc.reset_to(&applied);
    let r = run(&mut imc, &mut plant, &roles, &applied, 30, 0.02, 2);
    assert!(
        max_move(&r.u[0], &applied) <= MAX_MOVE + 1e-9,
        "industrial → IMC jumped"
    );

    let applied = r.u.last().unwrap().clone();
    ind.reset_to(&applied);
    let r = run(&mut ind, &mut plant, &roles, &applied, 1, 0.02, 3);
    let jump = max_move(&r.u[0], &applied);
    assert!(jump <= MAX_MOVE, "IMC → industrial moved a zone by {jump}");
}

#[test]
fn first_step_after_reset_at_the_optimum_barely_moves() {
    // At rest at the optimum there is nothing to correct: a bumpless start must not kick.
    let model = plant_model();
    let roles = roles(model.zones);
    let u0 = vec![50.0; model.zones];
    let probe = Plant::at_rest(model.clone(), &u0, disturbance(model.lanes, 42, 3.0));
    let (_, u_opt) = optimal_two_sigma(&probe, &roles, &u0);
    let mut plant = Plant::at_rest(model.clone(), &u_opt, probe.dist.clone());
    let mut imc = Imc::new(model.clone(), imc_tuning()).unwrap();
    imc.reset_to(&u_opt);
    let r = run(&mut imc, &mut plant, &roles, &u_opt, 1, 0.0, 4);
    assert!(
        max_move(&r.u[0], &u_opt) < 0.05,
        "IMC kick {}",
        max_move(&r.u[0], &u_opt)
    );
    let mut ind = Industrial::new(model, industrial_tuning()).unwrap();
    ind.reset_to(&u_opt);
    let r = run(&mut ind, &mut plant, &roles, &u_opt, 1, 0.0, 5);
    // Its normal move here is Γ smoothing the optimum's corners (γ/2 × second difference, about
    // 0.5 %); an unprimed history would move zones by tens of %.
    assert!(
        max_move(&r.u[0], &u_opt) < 1.0,
        "industrial kick {}",
        max_move(&r.u[0], &u_opt)
    );
}

#[test]
fn optimal_setpoints_recover_a_reachable_profile_exactly() {
    // d = −kp Gr u* is cancelled completely by u*, which has the operating mean and is interior.
    let model = plant_model();
    let mut roles = vec![ZoneState::Auto; model.zones];
    roles[7] = ZoneState::Manual;
    let u_star: Vec<f64> = (0..model.zones)
        .map(|j| 50.0 + 8.0 * (j as f64 * 0.37).sin())
        .collect();
    let auto_mean = (0..model.zones)
        .filter(|&j| j != 7)
        .map(|j| u_star[j])
        .sum::<f64>()
        / 48.0;
    let u_star: Vec<f64> = u_star
        .iter()
        .enumerate()
        .map(|(j, u)| if j == 7 { *u } else { u - auto_mean + 50.0 })
        .collect();
    let gr = model.gr() * model.kp;
    let d: Vec<f64> = (&gr
        * nalgebra::DVector::from_iterator(model.zones, u_star.iter().map(|u| -u)))
    .iter()
    .copied()
    .collect();
    let mut u = vec![0.0; model.zones];
    optimal_setpoints(
        &model,
        &imc_tuning(),
        &roles,
        &u_star,
        &d,
        &vec![true; model.lanes],
        &mut u,
    )
    .unwrap();
    assert_eq!(u[7], u_star[7], "manual zone must stay at its value");
    let y = &gr * nalgebra::DVector::from_column_slice(&u);
    let residual = y
        .iter()
        .zip(&d)
        .map(|(a, c)| (a + c).abs())
        .fold(0.0, f64::max);
    assert!(residual < 1e-3, "residual {residual}");
    assert!(
        max_move(&u, &u_star) < 0.05,
        "u differs from u* by {}",
        max_move(&u, &u_star)
    );
}
