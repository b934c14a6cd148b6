//! The full-width design on the model's spatial modes: its indices are the thesis' indices of
//! the full lane model, its genetic search reaches the analytic optimum, and it isolates bolt
//! faults at the shipped 49 zones × 245 lanes.

mod fdd_common;

use fdd_common::*;
use filmcd_core::fdd::{
    Coordinates, DesignSettings, FalseAlarmSpec, FaultDistribution, FddDesign, FddMonitor,
    ModalParity, ParitySpace, Target, calibrate, design_modal,
};
use filmcd_core::model::StateSpaceModel;
use nalgebra::{DMatrix, DVector};

/// Largest Δ the genetic search may leave above the analytic optimum, relative.
const GA_MARGIN: f64 = 0.01;
const NOISE: f64 = 0.05;
const DIST: f64 = 0.01;
const ONSET: usize = 60;

/// The lane-coordinate vector of a modal stack: (I ⊗ basis) v, time-major.
fn to_lanes(v: &[f64], basis: &DMatrix<f64>, samples: usize) -> DVector<f64> {
    let r = basis.ncols();
    let mut out = DVector::zeros(basis.nrows() * samples);
    for t in 0..samples {
        let vt = DVector::from_column_slice(&v[t * r..(t + 1) * r]);
        out.rows_mut(t * basis.nrows(), basis.nrows())
            .copy_from(&(basis * vt));
    }
    out
}

#[test]
fn modal_design_indices_equal_the_thesis_indices_on_the_full_model() {
    let modal = line_modal(12);
    let full = modal.to_full().unwrap();
    let d = design_modal(&modal, &Target::all(12), &DesignSettings::default()).unwrap();
    let again = design_modal(&modal, &Target::all(12), &DesignSettings::default()).unwrap();
    assert_eq!(d, again, "the same seed gives bit-identical generators");
    let Coordinates::Modal {
        output_modes,
        input_modes,
    } = d.coordinates()
    else {
        panic!("modal coordinates expected");
    };
    let s1 = d.window() + 1;
    let space = ParitySpace::new(&full, d.window()).unwrap();
    for g in d.generators() {
        let p = to_lanes(&g.p, output_modes, s1);
        let fault = match g.target {
            Target::Gauge => FaultDistribution::sensor(&full),
            Target::Bolt(i) => FaultDistribution::actuator(&full, i),
        };
        let m = space.m(&fault).unwrap();
        let j1 = (space.z().transpose() * &p).norm();
        let j2 = -(m.transpose() * &p).norm();
        assert!((p.norm() - 1.0).abs() < 1e-9);
        assert!(
            (space.w().transpose() * &p).amax() < 1e-9,
            "pᵀW = 0 on the full model"
        );
        assert!(
            (j1 - g.indices.j1).abs() < 1e-9 * j1.max(1.0),
            "{:?}",
            g.target
        );
        assert!((j2 - g.indices.j2).abs() < 1e-9, "{:?}", g.target);
        // hᵀU over mode inputs is Hᵀp over the zones.
        let h = to_lanes(&g.h, input_modes, s1);
        assert!((space.h().transpose() * &p - h).amax() < 1e-9);
    }
}

#[test]
fn modal_ga_design_is_within_margin_of_the_analytic_optimum_at_49_zones() {
    let modal = line_modal(49);
    let parity = ModalParity::new(&modal, None).unwrap();
    let d = design_modal(&modal, &Target::all(49), &DesignSettings::default()).unwrap();
    let mut worst: f64 = 0.0;
    for g in d.generators() {
        let (_, optimum) = parity.trade_off(g.target).analytic_minimax(g.bounds);
        assert!(
            g.delta >= optimum - 1e-6,
            "{:?}: Δ {} < Δ★ {optimum}",
            g.target,
            g.delta
        );
        if let Target::Bolt(_) = g.target {
            worst = worst.max(g.delta / optimum - 1.0);
        } else {
            // The gauge's search has one gene per mode (no (z, ρ) reduction): it gets near
            // its decoupling floor, not exactly to it.
            println!("gauge: Δ {:.4} (Δ★ {optimum:.4})", g.delta);
            assert!(g.delta <= 1.1, "gauge Δ {}", g.delta);
        }
    }
    println!("49 bolts: worst Δ/Δ★ − 1 = {worst:.2e}");
    assert!(worst <= GA_MARGIN, "worst excess {worst}");
}

fn calibrated(modal_zones: usize) -> (StateSpaceModel, FddDesign) {
    let modal = line_modal(modal_zones);
    let full = modal.to_full().unwrap();
    let mut d = design_modal(
        &modal,
        &Target::all(modal_zones),
        &DesignSettings::default(),
    )
    .unwrap();
    let clean = simulate(&full, 2000, Fault::None, NOISE, DIST, 21);
    let th = calibrate(
        &d,
        &residual_series(&d, &clean),
        &FalseAlarmSpec::daily(20.0),
    )
    .unwrap();
    d.set_thresholds(&th).unwrap();
    (full, d)
}

#[test]
fn every_bolt_fault_at_49_zones_is_isolated_to_its_own_generator() {
    let (full, d) = calibrated(49);
    let mut worst = usize::MAX;
    for zone in 0..49 {
        let fault = Fault::Additive {
            zone,
            // kp = 0.15 at full width: 10 % on one bolt moves its lanes by at most 1.5 %.
            size: 10.0,
            from: ONSET,
        };
        let run = simulate(&full, ONSET + 40, fault, NOISE, DIST, 500 + zone as u64);
        let mut mon = FddMonitor::new(&d);
        let mut own = 0;
        for (k, (y, u)) in run.y.iter().zip(&run.u).enumerate() {
            let r = mon.step(y, u).unwrap();
            if k > ONSET && r.isolated == Some(Target::Bolt(zone)) {
                own += 1;
            }
        }
        worst = worst.min(own);
    }
    println!("49 zones: each bolt's fault isolated to it in at least {worst} of 39 traverses");
    assert!(worst >= 37, "{worst}");
}
