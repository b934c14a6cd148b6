//! Constraint, bad-input and zone-role behaviour of both controllers.

mod control_common;

use control_common::*;
use filmcd_core::control::{
    CdController, ControlInput, HoldReason, Imc, ImcTuning, Industrial, SolverFailure, StepStatus,
    ZoneState,
};

fn controllers() -> Vec<(&'static str, Box<dyn CdController>)> {
    let m = mismatched(1.15, 0.85);
    vec![
        ("imc", Box::new(Imc::new(m.clone(), imc_tuning()).unwrap())),
        (
            "industrial",
            Box::new(Industrial::new(m, industrial_tuning()).unwrap()),
        ),
    ]
}

/// A disturbance scaled so that the best reachable setpoints come within a few % of 0 or 100.
fn hard_plant() -> (Plant, Vec<ZoneState>, Vec<f64>) {
    let model = plant_model();
    let roles = roles(model.zones);
    let u0 = vec![50.0; model.zones];
    let base = disturbance(model.lanes, 31, 1.0);
    let probe = Plant::at_rest(model.clone(), &u0, base.clone());
    let (_, u_opt) = optimal_two_sigma(&probe, &roles, &u0);
    let reach = u_opt[1..model.zones - 1]
        .iter()
        .map(|u| (u - 50.0).abs())
        .fold(0.0, f64::max);
    let scale = 42.0 / reach;
    (
        Plant::at_rest(model.clone(), &u0, base.iter().map(|v| v * scale).collect()),
        roles,
        u0,
    )
}

#[test]
fn setpoints_stay_in_range_and_off_the_bounds_after_settling() {
    for (name, mut c) in controllers() {
        let (mut plant, roles, u0) = hard_plant();
        c.reset_to(&u0);
        let r = run(c.as_mut(), &mut plant, &roles, &u0, 150, 0.05, 5);
        for u in &r.u {
            assert!(
                u.iter().all(|v| (0.0..=100.0).contains(v)),
                "{name}: setpoint out of range"
            );
        }
        let settled = &r.u[60..];
        for zone in 0..plant.model.zones {
            let hits = settled
                .iter()
                .filter(|u| u[zone] <= 1e-6 || u[zone] >= 100.0 - 1e-6)
                .count();
            assert!(
                hits <= 3,
                "{name}: zone {zone} on a bound {hits} times after settling"
            );
        }
    }
}

#[test]
fn imc_holds_the_operating_mean_within_0_01_pct() {
    let (mut plant, roles, u0) = hard_plant();
    let tuning = ImcTuning {
        operating_mean_pct: 45.0,
        ..imc_tuning()
    };
    let mut imc = Imc::new(mismatched(0.85, 1.15), tuning).unwrap();
    imc.reset_to(&u0);
    let r = run(&mut imc, &mut plant, &roles, &u0, 60, 0.05, 6);
    let auto: Vec<usize> = (0..roles.len())
        .filter(|&j| roles[j] == ZoneState::Auto)
        .collect();
    let mean = |u: &[f64]| auto.iter().map(|&j| u[j]).sum::<f64>() / auto.len() as f64;
    // The mean walks 50 → 45 by at most half the 5 % move limit per traverse.
    assert!(
        (mean(&r.u[0]) - 47.5).abs() < 0.01,
        "first mean {}",
        mean(&r.u[0])
    );
    for u in &r.u[2..] {
        assert!((mean(u) - 45.0).abs() < 0.01, "mean {}", mean(u));
    }
}

#[test]
fn contradictory_manual_zones_and_bending_hold_and_keep_setpoints() {
    let model = plant_model();
    let tuning = ImcTuning {
        bending_limit_pct: Some(20.0),
        ..imc_tuning()
    };
    let mut imc = Imc::new(model.clone(), tuning).unwrap();
    let mut roles = roles(model.zones);
    let mut applied = vec![50.0; model.zones];
    // Zone 11 (auto) between a manual 100 % zone and manual 0 % zones: |0 − 200 + u11| ≤ 20
    // cannot hold.
    for (zone, value) in [(9, 0.0), (10, 100.0), (12, 0.0)] {
        roles[zone] = ZoneState::Manual;
        applied[zone] = value;
    }
    imc.reset_to(&applied);
    let profile = disturbance(model.lanes, 3, 2.0);
    let valid = vec![true; model.lanes];
    let mut out = vec![f64::NAN; model.zones];
    let input = ControlInput {
        lane_profile_pct: &profile,
        lane_valid: &valid,
        applied_pct: &applied,
        roles: &roles,
    };
    let st = imc.step(&input, &mut out);
    assert_eq!(
        st,
        StepStatus::Held(HoldReason::Solver(SolverFailure::Infeasible))
    );
    assert_eq!(out, applied, "held step must return the last setpoints");
}

#[test]
fn nan_lanes_are_excluded_and_never_reach_the_setpoints() {
    for (name, mut c) in controllers() {
        let model = plant_model();
        let roles = roles(model.zones);
        let applied = vec![50.0; model.zones];
        c.reset_to(&applied);
        let mut profile = disturbance(model.lanes, 4, 3.0);
        for lane in [20, 21, 22, 100, 180] {
            profile[lane] = f64::NAN;
        }
        profile[150] = f64::INFINITY;
        let valid = vec![true; model.lanes];
        let mut out = vec![0.0; model.zones];
        let input = ControlInput {
            lane_profile_pct: &profile,
            lane_valid: &valid,
            applied_pct: &applied,
            roles: &roles,
        };
        assert_eq!(c.step(&input, &mut out), StepStatus::Updated, "{name}");
        assert!(
            out.iter()
                .all(|v| v.is_finite() && (0.0..=100.0).contains(v)),
            "{name}: {out:?}"
        );
        assert!(
            out.iter().any(|v| (v - 50.0).abs() > 0.1),
            "{name} ignored the valid lanes"
        );

        let all_nan = vec![f64::NAN; model.lanes];
        let input = ControlInput {
            lane_profile_pct: &all_nan,
            ..input
        };
        let st = c.step(&input, &mut out);
        assert!(
            matches!(
                st,
                StepStatus::Held(HoldReason::TooFewValidLanes { valid: 0, .. })
            ),
            "{name}: {st:?}"
        );
        assert_eq!(out, applied, "{name}");
    }
}

#[test]
fn manual_zone_stays_exactly_at_its_value_and_returns_to_auto_smoothly() {
    for (name, mut c) in controllers() {
        let model = plant_model();
        let mut roles = roles(model.zones);
        roles[20] = ZoneState::Manual;
        let mut u0 = vec![50.0; model.zones];
        u0[20] = 37.25;
        let mut plant = Plant::at_rest(model.clone(), &u0, disturbance(model.lanes, 8, 3.0));
        c.reset_to(&u0);
        let r = run(c.as_mut(), &mut plant, &roles, &u0, 40, 0.02, 9);
        assert!(
            r.u.iter().all(|u| u[20] == 37.25),
            "{name}: manual zone moved"
        );
        // Back to automatic: the zone starts from its current setpoint.
        roles[20] = ZoneState::Auto;
        let last = r.u.last().unwrap().clone();
        let r2 = run(c.as_mut(), &mut plant, &roles, &last, 1, 0.0, 10);
        let first_move = (r2.u[0][20] - 37.25).abs();
        assert!(
            first_move <= 5.0 + 1e-9,
            "{name}: zone 20 jumped by {first_move}"
        );
    }
}

#[test]
fn wrong_lengths_and_bad_applied_values_hold() {
    for (name, mut c) in controllers() {
        let model = plant_model();
        let roles = roles(model.zones);
        let mut applied = vec![50.0; model.zones];
        c.reset_to(&applied);
        let profile = vec![0.0; model.lanes - 1];
        let valid = vec![true; model.lanes];
        let mut out = vec![0.0; model.zones];
        let input = ControlInput {
            lane_profile_pct: &profile,
            lane_valid: &valid,
            applied_pct: &applied,
            roles: &roles,
        };
        let st = c.step(&input, &mut out);
        assert!(
            matches!(
                st,
                StepStatus::Held(HoldReason::InputLength {
                    what: "lane_profile_pct",
                    ..
                })
            ),
            "{name}"
        );
        applied[3] = f64::NAN;
        let profile = vec![0.0; model.lanes];
        let input = ControlInput {
            lane_profile_pct: &profile,
            lane_valid: &valid,
            applied_pct: &applied,
            roles: &roles,
        };
        let st = c.step(&input, &mut out);
        assert!(
            matches!(
                st,
                StepStatus::Held(HoldReason::AppliedOutOfRange { zone: 3, .. })
            ),
            "{name}"
        );
        assert!(out.iter().all(|v| v.is_finite()), "{name}: {out:?}");
    }
}

#[test]
fn solver_iteration_limit_holds_with_the_reason() {
    let model = plant_model();
    let tuning = ImcTuning {
        max_iter: 1,
        ..imc_tuning()
    };
    let mut imc = Imc::new(model.clone(), tuning).unwrap();
    let roles = roles(model.zones);
    let applied = vec![50.0; model.zones];
    imc.reset_to(&applied);
    let profile = disturbance(model.lanes, 5, 3.0);
    let valid = vec![true; model.lanes];
    let mut out = vec![f64::NAN; model.zones];
    let input = ControlInput {
        lane_profile_pct: &profile,
        lane_valid: &valid,
        applied_pct: &applied,
        roles: &roles,
    };
    assert_eq!(
        imc.step(&input, &mut out),
        StepStatus::Held(HoldReason::Solver(SolverFailure::MaxIterations))
    );
    assert_eq!(out, applied);
}
