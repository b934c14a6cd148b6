//! The thesis' own FDD method at the thesis' size (§6.3–6.4: 8 lanes and 8 bolts once the
//! edges are removed): the genetic design against the analytic optimum, reproducibility, and
//! isolation of bolt and gauge faults by the structured generators of Fig. 6.3 (each made most
//! sensitive to its own fault; the violated threshold with the largest ratio names the fault).

mod fdd_common;

use fdd_common::*;
use filmcd_core::fdd::{
    DesignSettings, FalseAlarmSpec, FaultDistribution, FddDesign, FddMonitor, ParitySpace, Target,
    TradeOff, calibrate, design_lanes,
};

/// Gauge noise per lane and state disturbance per state (units of the model, % of target).
const NOISE: f64 = 0.05;
const DIST: f64 = 0.01;
/// Traverses before the fault.
const ONSET: usize = 100;

/// Largest Δ the genetic search may leave above the analytic optimum, relative.
const GA_MARGIN: f64 = 0.01;

fn design() -> FddDesign {
    design_lanes(&thesis_model(), &Target::all(8), &DesignSettings::default()).unwrap()
}

/// The design with thresholds for one false alarm per family per day at 20 s traverses,
/// calibrated on 3000 fault-free traverses.
fn calibrated() -> FddDesign {
    let mut d = design();
    let clean = simulate(&thesis_model(), 3000, Fault::None, NOISE, DIST, 11);
    let th = calibrate(
        &d,
        &residual_series(&d, &clean),
        &FalseAlarmSpec::daily(20.0),
    )
    .unwrap();
    d.set_thresholds(&th).unwrap();
    d
}

/// Per post-fault traverse: which target the monitor isolated (`None`: nothing exceeded).
fn isolations(d: &FddDesign, fault: Fault, seed: u64) -> Vec<Option<Target>> {
    let run = simulate(&thesis_model(), ONSET + 100, fault, NOISE, DIST, seed);
    let mut mon = FddMonitor::new(d);
    let mut out = Vec::new();
    for (k, (y, u)) in run.y.iter().zip(&run.u).enumerate() {
        let r = mon.step(y, u).unwrap();
        // From the first window that holds a faulty sample.
        if k >= ONSET {
            out.push(r.isolated);
        }
    }
    out
}

#[test]
fn ga_design_is_within_margin_of_the_generalised_eigenvector_optimum() {
    let model = thesis_model();
    let d = design();
    let space = ParitySpace::new(&model, d.window()).unwrap();
    let basis = space.parity_basis().unwrap();
    for g in d.generators() {
        let fault = match g.target {
            Target::Gauge => FaultDistribution::sensor(&model),
            Target::Bolt(i) => FaultDistribution::actuator(&model, i),
        };
        let t = TradeOff::new(&basis, &space.z(), &space.m(&fault).unwrap());
        let (_, optimum) = t.analytic_minimax(g.bounds);
        println!(
            "{:?}: J1 {:.4} J2 {:.4} Δ {:.5}, analytic Δ★ {:.5}",
            g.target, g.indices.j1, g.indices.j2, g.delta, optimum
        );
        assert!(
            g.delta >= optimum - 1e-9,
            "the analytic optimum must be a lower bound"
        );
        match g.target {
            // The default bounds sit at the generalised eigenvector, where Δ★ = 1.
            Target::Bolt(_) => {
                assert!((optimum - 1.0).abs() < 1e-6);
                assert!(g.delta <= optimum * (1.0 + GA_MARGIN), "Δ {}", g.delta);
            }
            // Ĵ₂ ≡ 1 for the gauge: only J₁ counts, and its bound is the decoupling floor.
            Target::Gauge => assert!(g.delta <= 1.0, "Δ {}", g.delta),
        }
        // Eq. 6.6 holds exactly and p has unit length.
        let p = nalgebra::DVector::from_column_slice(&g.p);
        assert!((p.norm() - 1.0).abs() < 1e-12);
        assert!((space.w().transpose() * &p).amax() < 1e-9);
    }
}

#[test]
fn the_same_seed_gives_bit_identical_parity_vectors() {
    let (a, b) = (design(), design());
    assert_eq!(a, b);
    let other = DesignSettings {
        ga: filmcd_core::optim::GaSettings {
            seed: 99,
            ..Default::default()
        },
        ..DesignSettings::default()
    };
    let c = design_lanes(&thesis_model(), &Target::all(8), &other).unwrap();
    assert_ne!(a.generators()[1].p, c.generators()[1].p);
}

#[test]
fn an_additive_fault_on_each_bolt_is_isolated_to_its_own_generator() {
    let d = calibrated();
    for zone in 0..8 {
        let fault = Fault::Additive {
            zone,
            size: 2.0,
            from: ONSET,
        };
        let iso = isolations(&d, fault, 100 + zone as u64);
        let own = iso
            .iter()
            .filter(|t| **t == Some(Target::Bolt(zone)))
            .count();
        println!("bolt {zone}: isolated in {own} of {} traverses", iso.len());
        assert!(
            own * 100 >= 95 * iso.len(),
            "bolt {zone}: {own} of {}",
            iso.len()
        );
    }
}

#[test]
fn stuck_bolts_3_5_and_8_are_isolated_when_detected() {
    // The thesis' actuator faults 1–3 (1-based bolts 3, 5, 8).
    let d = calibrated();
    for zone in [2, 4, 7] {
        let iso = isolations(&d, Fault::Stuck { zone, from: ONSET }, 200 + zone as u64);
        let detected: Vec<_> = iso.iter().flatten().collect();
        let own = detected
            .iter()
            .filter(|t| ***t == Target::Bolt(zone))
            .count();
        println!(
            "stuck bolt {}: detected in {} of {}, isolated to it in {own}",
            zone + 1,
            detected.len(),
            iso.len()
        );
        // A stuck bolt shows only while the commands move away from where it stuck (here a
        // random walk of about 1 % spread), so detection is partial; isolation must not be.
        assert!(
            detected.len() * 10 >= iso.len(),
            "seen in {} of {}",
            detected.len(),
            iso.len()
        );
        assert!(own * 100 >= 95 * detected.len());
    }
}

#[test]
fn a_gauge_gain_fault_is_isolated_to_the_gauge_generator() {
    // §6.3's sensor fault: measurements off by 15 %.
    let d = calibrated();
    let iso = isolations(
        &d,
        Fault::GaugeGain {
            gain: 1.15,
            from: ONSET,
        },
        300,
    );
    let own = iso.iter().filter(|t| **t == Some(Target::Gauge)).count();
    println!("gauge: isolated in {own} of {}", iso.len());
    assert!(own * 100 >= 95 * iso.len());
}

#[test]
fn without_a_fault_nothing_is_isolated_in_a_day_of_traverses() {
    // One false alarm per family per day is the calibration; 4320 traverses are a day.
    let d = calibrated();
    let run = simulate(&thesis_model(), 4320, Fault::None, NOISE, DIST, 400);
    let mut mon = FddMonitor::new(&d);
    let alarms = run
        .y
        .iter()
        .zip(&run.u)
        .filter(|(y, u)| mon.step(y, u).unwrap().isolated.is_some())
        .count();
    println!("fault-free day: {alarms} traverses with an exceedance");
    assert!(alarms <= 6, "{alarms}");
}

#[test]
fn the_monitor_is_deterministic_and_reset_forgets_the_window() {
    let d = calibrated();
    let run = simulate(&thesis_model(), 50, Fault::None, NOISE, DIST, 7);
    let trace = |mon: &mut FddMonitor| -> Vec<Vec<u64>> {
        run.y
            .iter()
            .zip(&run.u)
            .map(|(y, u)| {
                let r = mon.step(y, u).unwrap();
                r.generators.iter().map(|g| g.value.to_bits()).collect()
            })
            .collect()
    };
    let mut mon = FddMonitor::new(&d);
    let first = trace(&mut mon);
    mon.reset();
    assert!(!mon.residuals().ready);
    assert_eq!(
        trace(&mut mon),
        first,
        "after reset the same traverses give the same bits"
    );
    assert_eq!(trace(&mut FddMonitor::new(&d)), first);
    // Not ready until s + 1 traverses; refused input leaves the window as it was.
    let mut mon = FddMonitor::new(&d);
    assert!(!mon.step(&run.y[0], &run.u[0]).unwrap().ready);
    assert!(mon.step(&run.y[1][..4], &run.u[1]).is_err());
    let mut inf = run.u[1].clone();
    inf[3] = f64::INFINITY;
    assert!(mon.step(&run.y[1], &inf).is_err());
    assert!(mon.step(&run.y[1], &run.u[1]).unwrap().ready);
}

#[test]
fn unusable_bounds_and_bolts_are_refused() {
    use filmcd_core::fdd::{BoundRule, Bounds, DesignError};
    let model = thesis_model();
    for eps in [(f64::NAN, -1.0), (1.0, 0.5), (0.0, -1.0)] {
        let settings = DesignSettings {
            bounds: BoundRule::Fixed(Bounds {
                eps1: eps.0,
                eps2: eps.1,
            }),
            ..DesignSettings::default()
        };
        let e = design_lanes(&model, &[Target::Bolt(0)], &settings).unwrap_err();
        assert!(
            matches!(e, DesignError::Invalid { ref key, .. } if key == "generators[0].bounds"),
            "{e}"
        );
    }
    let e = design_lanes(&model, &[Target::Bolt(8)], &DesignSettings::default()).unwrap_err();
    assert_eq!(e, DesignError::NoSuchBolt { zone: 8, zones: 8 });
}
