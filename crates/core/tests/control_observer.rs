//! The observer-based IMC of thesis §5.2: its gain design (eigenstructure assignment searched by
//! the seeded genetic algorithm) against the steady-state Kalman gain, at the thesis' size (the
//! full design) and mode by mode on the CD-structured model; and the controller in closed loop
//! on the die response model (49 zones / 245 lanes) with model–plant mismatch.

mod control_common;

use control_common::*;
use filmcd_core::control::observer::{
    DesignSettings, EigenRegion, design_gain, design_modal, gain, kalman_modal,
};
use filmcd_core::control::{
    CdController, ControlInput, Imc, Observer, ObserverModel, StepStatus, two_sigma,
};
use filmcd_core::model::modal::{ModalModel, ModeSelection};
use nalgebra::{DMatrix, Schur};

fn real_eigenvalues(m: &DMatrix<f64>) -> Vec<f64> {
    Schur::new(m.clone())
        .complex_eigenvalues()
        .iter()
        .map(|e| {
            assert!(e.im.abs() < 1e-6, "complex eigenvalue {e}");
            e.re
        })
        .collect()
}

/// The modal realisation of the controllers' model (every spatial mode kept).
fn realised(model: &filmcd_core::control::ControlModel) -> ObserverModel {
    ModalModel::realise(model, ModeSelection::Count(model.zones))
        .unwrap()
        .observer_model()
}

/// The thesis' size (Appendix B: 8 set-points, 8 outputs, 14 states) as a CD model: 8 zones ×
/// 8 lanes, its 7 strongest spatial modes, each of order 2 (Eq. 5.1 with a delay of 2 traverses),
/// assembled into one full model (A block-diagonal, C = [u_k C_k]) that the full design treats
/// as any 8 × 8 model.
fn thesis_size() -> (DMatrix<f64>, DMatrix<f64>) {
    let model = filmcd_core::control::ControlModel {
        zones: 8,
        lanes: 8,
        lanes_per_zone: 1.0,
        centre_offset: 0.0,
        sigma2: 0.6,
        ..plant_model()
    };
    let om = ModalModel::realise(&model, ModeSelection::Count(7))
        .unwrap()
        .observer_model();
    assemble(&om)
}

/// The full model's A = blkdiag(A_k) and C = [u_k C_k]_k of a modal model.
fn assemble(om: &ObserverModel) -> (DMatrix<f64>, DMatrix<f64>) {
    let n: usize = om.modes.iter().map(|m| m.a.nrows()).sum();
    let lanes = om.lanes();
    let (mut a, mut c) = (DMatrix::zeros(n, n), DMatrix::zeros(lanes, n));
    let mut s = 0;
    for (k, m) in om.modes.iter().enumerate() {
        let nk = m.a.nrows();
        a.view_mut((s, s), (nk, nk)).copy_from(&m.a);
        c.view_mut((0, s), (lanes, nk))
            .copy_from(&(om.output_modes.column(k) * &m.c));
        s += nk;
    }
    (a, c)
}

#[test]
fn designed_gain_beats_the_kalman_gain_at_the_thesis_size() {
    // The full design: Z (14) and W (8 × 14) searched together.
    let (a, c) = thesis_size();
    assert_eq!((a.nrows(), c.nrows()), (14, 8));
    let settings = DesignSettings::default();
    let started = std::time::Instant::now();
    let design = design_gain(&a, &c, &settings, 0).unwrap();
    let took = started.elapsed();
    let kalman =
        gain::kalman_gain(&a, &c, &DMatrix::identity(14, 14), &DMatrix::identity(8, 8)).unwrap();
    let (j1_k, j2_k) = (gain::j1(&a, &c, &kalman), gain::j2(&a, &c, &kalman));
    println!(
        "8 × 8, 14 states: designed J₁ {:.4} J₂ {:.4}, Kalman J₁ {j1_k:.4} J₂ {j2_k:.4}: \
         J₁ {:.1} % lower ({took:.1?})",
        design.j1,
        design.j2,
        100.0 * (1.0 - design.j1 / j1_k)
    );
    assert!(
        design.j1 <= j1_k,
        "designed J₁ {} vs Kalman {j1_k}",
        design.j1
    );
    // The observer has the assigned eigenvalues, all in the region.
    let mut got = real_eigenvalues(&(&a - &design.gain * &c));
    let mut want = design.eigenvalues.clone();
    got.sort_by(f64::total_cmp);
    want.sort_by(f64::total_cmp);
    for (g, w) in got.iter().zip(&want) {
        assert!((g - w).abs() < 1e-6, "{got:?} vs {want:?}");
        assert!((settings.region.lo..=settings.region.hi).contains(w));
    }
    assert_eq!(design.j1, gain::j1(&a, &c, &design.gain));
}

#[test]
fn modal_design_beats_kalman_and_its_j1_is_that_of_the_whole_observer() {
    let model = filmcd_core::control::ControlModel {
        zones: 10,
        lanes: 50,
        lanes_per_zone: 5.0,
        centre_offset: -2.0,
        ..plant_model()
    };
    let modal = ModalModel::realise(&model, ModeSelection::Count(10)).unwrap();
    let om = modal.observer_model();
    let settings = DesignSettings::default();
    let design = design_modal(&om, &settings).unwrap();
    let kalman = kalman_modal(&om).unwrap();
    println!(
        "10 zones, mode by mode: designed J₁ {:.4} J₂ {:.4}, Kalman J₁ {:.4} J₂ {:.4}: J₁ {:.1} % lower",
        design.j1(),
        design.j2(),
        kalman.j1(),
        kalman.j2(),
        100.0 * (1.0 - design.j1() / kalman.j1())
    );
    assert!(design.j1() <= kalman.j1());
    // Reproducible: the same seed gives the same gains.
    assert_eq!(design_modal(&om, &settings).unwrap(), design);
    // Assembled: K = [K_k u_kᵀ]_k on the full model; its J₁, J₂ are the modal figures.
    let (full_a, full_c) = assemble(&om);
    let (n, lanes) = (full_a.nrows(), model.lanes);
    let mut k = DMatrix::zeros(n, lanes);
    let mut s = 0;
    for (i, d) in design.modes.iter().enumerate() {
        let nk = d.gain.nrows();
        let u_k = om.output_modes.column(i);
        k.view_mut((s, 0), (nk, lanes))
            .copy_from(&(&d.gain * u_k.transpose()));
        s += nk;
    }
    let (j1, j2) = (
        gain::j1(&full_a, &full_c, &k),
        gain::j2(&full_a, &full_c, &k),
    );
    assert!(
        (j1 - design.j1()).abs() < 1e-6 * j1,
        "{j1} vs {}",
        design.j1()
    );
    assert!(
        (j2 - design.j2()).abs() < 1e-6 * j2,
        "{j2} vs {}",
        design.j2()
    );
}

#[test]
fn observer_with_zero_gain_is_the_imc() {
    let (mut plant_a, roles, u0) = {
        let model = plant_model();
        let roles = roles(model.zones);
        let u0 = vec![50.0; model.zones];
        let dist = disturbance(model.lanes, 3, 3.0);
        (Plant::at_rest(mismatched(1.2, 0.8), &u0, dist), roles, u0)
    };
    let mut plant_b = Plant::at_rest(plant_a.model.clone(), &u0, plant_a.dist.clone());
    let model = plant_model();
    let om = realised(&model);
    let zero = om
        .modes
        .iter()
        .map(|m| DMatrix::zeros(m.a.nrows(), 1))
        .collect();
    let mut obs = Observer::new(om, zero, model.clone(), imc_tuning()).unwrap();
    let mut imc = Imc::new(model, imc_tuning()).unwrap();
    obs.reset_to(&u0);
    imc.reset_to(&u0);
    let a = run(&mut obs, &mut plant_a, &roles, &u0, 25, 0.02, 9);
    let b = run(&mut imc, &mut plant_b, &roles, &u0, 25, 0.02, 9);
    let worst =
        a.u.iter()
            .zip(&b.u)
            .flat_map(|(x, y)| x.iter().zip(y).map(|(p, q)| (p - q).abs()))
            .fold(0.0f64, f64::max);
    assert!(worst < 1e-3, "setpoints differ by up to {worst} %");
}

#[test]
fn observer_closes_the_loop_near_the_optimum_under_mismatch() {
    let model = plant_model();
    let om = realised(&model);
    let design = design_modal(&om, &DesignSettings::default()).unwrap();
    let gains: Vec<DMatrix<f64>> = design.modes.iter().map(|d| d.gain.clone()).collect();
    for (gain_f, width_f, seed) in [(1.3, 1.2, 4), (0.8, 0.8, 5)] {
        let roles = roles(model.zones);
        let u0 = vec![50.0; model.zones];
        let mut plant = Plant::at_rest(
            mismatched(gain_f, width_f),
            &u0,
            disturbance(model.lanes, seed, 3.0),
        );
        let mask = controlled_mask(&plant.model, &roles);
        let open = two_sigma(&plant.profile(), &mask).unwrap();
        let (optimal, _) = optimal_two_sigma(&plant, &roles, &u0);
        let mut obs =
            Observer::new(om.clone(), gains.clone(), model.clone(), imc_tuning()).unwrap();
        obs.reset_to(&u0);
        let r = run(&mut obs, &mut plant, &roles, &u0, 120, 0.02, seed + 1);
        let closed = tail_two_sigma(&r, &mask, 20);
        println!(
            "observer, plant gain ×{gain_f} width ×{width_f}: open {open:.3} closed {closed:.3} \
             optimal {optimal:.3} ({:.3}×)",
            closed / optimal
        );
        let held: Vec<_> = r
            .statuses
            .iter()
            .enumerate()
            .filter(|(_, s)| **s != StepStatus::Updated)
            .collect();
        assert!(held.is_empty(), "held steps: {held:?}");
        assert!(
            closed <= 1.2 * optimal,
            "closed {closed} vs optimal {optimal}"
        );
        let max_move = imc_tuning().max_move_pct.unwrap();
        let mut prev = u0.clone();
        for u in &r.u {
            for (j, (&x, &p)) in u.iter().zip(&prev).enumerate() {
                assert!((0.0..=100.0).contains(&x), "zone {j}: {x}");
                assert!((x - p).abs() <= max_move + 1e-6, "zone {j} moved {}", x - p);
            }
            let auto: Vec<f64> = (1..model.zones - 1).map(|j| u[j]).collect();
            let mean = auto.iter().sum::<f64>() / auto.len() as f64;
            assert!((mean - 50.0).abs() < 1e-3, "mean {mean}");
            prev.clone_from(u);
        }
    }
    // Eigenvalue regions are refused outside (−1, 1).
    assert!(EigenRegion::new(-0.5, 1.0).is_none());
}

/// Largest change of one zone's setpoint between consecutive steps of a run (from `u0`).
fn largest_move(u0: &[f64], r: &Run, steps: usize) -> f64 {
    let mut prev = u0.to_vec();
    let mut worst: f64 = 0.0;
    for u in r.u.iter().take(steps) {
        for (a, b) in u.iter().zip(&prev) {
            worst = worst.max((a - b).abs());
        }
        prev.clone_from(u);
    }
    worst
}

/// The switch the controller worker makes (reset from the applied setpoints and the latest
/// traverse, then step): imc → observer → imc on a mismatched plant. No zone moves by more than
/// the move limit, the first steps after each switch stay small (the observer takes its state
/// from the profile; reset at rest alone it would see (1 + h) times the disturbance and jump),
/// and the true profile does not degrade.
#[test]
fn switch_imc_observer_imc_is_bumpless() {
    let model = plant_model();
    let om = realised(&model);
    let design = design_modal(&om, &DesignSettings::default()).unwrap();
    let gains: Vec<DMatrix<f64>> = design.modes.iter().map(|d| d.gain.clone()).collect();
    let roles = roles(model.zones);
    let u0 = vec![50.0; model.zones];
    let valid = vec![true; model.lanes];
    let mut plant = Plant::at_rest(mismatched(1.2, 1.1), &u0, disturbance(model.lanes, 11, 3.0));
    let mask = controlled_mask(&plant.model, &roles);
    let max_move = imc_tuning().max_move_pct.unwrap();
    let new_observer =
        || Observer::new(om.clone(), gains.clone(), model.clone(), imc_tuning()).unwrap();
    let mut imc = Imc::new(model.clone(), imc_tuning()).unwrap();
    imc.reset_to(&u0);
    let r1 = run(&mut imc, &mut plant, &roles, &u0, 80, 0.02, 1);
    let u1 = r1.u.last().unwrap().clone();
    let settled_imc = tail_two_sigma(&r1, &mask, 10);

    // What a switch without the measured profile would do, on a copy of the plant.
    let mut plain = new_observer();
    plain.reset_to(&u1);
    let mut plant_copy = Plant::at_rest(plant.model.clone(), &u1, plant.dist.clone());
    let r_plain = run(&mut plain, &mut plant_copy, &roles, &u1, 5, 0.0, 2);
    let plain_move = largest_move(&u1, &r_plain, 5);

    let mut obs = new_observer();
    let y = plant.profile();
    obs.reset_to_measured(&ControlInput {
        lane_profile_pct: &y,
        lane_valid: &valid,
        applied_pct: &u1,
        roles: &roles,
    });
    let r2 = run(&mut obs, &mut plant, &roles, &u1, 80, 0.02, 2);
    let u2 = r2.u.last().unwrap().clone();
    let settled_obs = tail_two_sigma(&r2, &mask, 10);
    let y = plant.profile();
    imc.reset_to_measured(&ControlInput {
        lane_profile_pct: &y,
        lane_valid: &valid,
        applied_pct: &u2,
        roles: &roles,
    });
    let r3 = run(&mut imc, &mut plant, &roles, &u2, 40, 0.02, 3);

    let worst_2s = |r: &Run| {
        r.y.iter()
            .map(|y| two_sigma(y, &mask).unwrap())
            .fold(0.0f64, f64::max)
    };
    let (to_obs, to_imc) = (largest_move(&u1, &r2, 5), largest_move(&u2, &r3, 5));
    println!(
        "IMC settled {settled_imc:.4} %; after → observer ≤ {:.4} %, settled {settled_obs:.4} %; \
         after → IMC ≤ {:.4} %. Largest move in the first 5 steps: → observer {to_obs:.3} % \
         (reset without the profile: {plain_move:.3} %), → IMC {to_imc:.3} %",
        worst_2s(&r2),
        worst_2s(&r3),
    );
    for (u_start, r) in [(&u1, &r2), (&u2, &r3)] {
        assert!(r.statuses.iter().all(|s| *s == StepStatus::Updated));
        let moved = largest_move(u_start, r, r.u.len());
        assert!(moved <= max_move + 1e-9, "a zone moved {moved} %");
    }
    assert!(
        to_obs <= 0.25 * max_move,
        "first steps after → observer moved {to_obs} %"
    );
    assert!(
        to_imc <= 0.25 * max_move,
        "first steps after → IMC moved {to_imc} %"
    );
    assert!(
        to_obs < plain_move,
        "the measured start moved {to_obs} %, the plain reset {plain_move} %"
    );
    assert!(
        worst_2s(&r2) <= 1.1 * settled_imc,
        "profile degraded after → observer"
    );
    assert!(
        worst_2s(&r3) <= 1.1 * settled_obs,
        "profile degraded after → IMC"
    );
}

/// A solver that gives up is a status: the step holds the applied setpoints (the runtime then
/// raises `solver-failure`), never a panic and never a half-solved output.
#[test]
fn observer_solver_failure_holds_the_applied_setpoints() {
    let model = plant_model();
    let om = realised(&model);
    let zero = om
        .modes
        .iter()
        .map(|m| DMatrix::zeros(m.a.nrows(), 1))
        .collect();
    let tuning = filmcd_core::control::ImcTuning {
        max_iter: 1,
        ..imc_tuning()
    };
    let mut obs = Observer::new(om, zero, model.clone(), tuning).unwrap();
    let roles = roles(model.zones);
    let applied: Vec<f64> = (0..model.zones).map(|j| 45.0 + 0.2 * j as f64).collect();
    obs.reset_to(&applied);
    let profile = disturbance(model.lanes, 3, 3.0);
    let valid = vec![true; model.lanes];
    let mut out = vec![f64::NAN; model.zones];
    let status = obs.step(
        &ControlInput {
            lane_profile_pct: &profile,
            lane_valid: &valid,
            applied_pct: &applied,
            roles: &roles,
        },
        &mut out,
    );
    assert!(
        matches!(
            status,
            StepStatus::Held(filmcd_core::control::HoldReason::Solver(_))
        ),
        "{status:?}"
    );
    assert_eq!(out, applied);
}
