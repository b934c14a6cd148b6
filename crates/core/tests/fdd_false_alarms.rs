//! Thresholds from fault-free data give the configured false-alarm rate. At one alarm per
//! family per day too few alarms happen to count, so the test calibrates for one per family
//! per hour and counts over 10 h of fault-free traverses at 49 zones (expected 10 per family).

mod fdd_common;

use fdd_common::*;
use filmcd_core::fdd::{
    DesignSettings, FalseAlarmSpec, FddMonitor, Target, calibrate, design_modal,
};

const PERIOD_S: f64 = 20.0;
const NOISE: f64 = 0.05;
const DIST: f64 = 0.01;

/// Smallest k with P(X ≤ k) ≥ q for X ~ Poisson(mean).
fn poisson_quantile(mean: f64, q: f64) -> usize {
    let (mut pmf, mut cdf) = ((-mean).exp(), 0.0);
    for k in 0.. {
        cdf += pmf;
        if cdf >= q {
            return k;
        }
        pmf *= mean / (k + 1) as f64;
    }
    unreachable!()
}

#[test]
fn false_alarm_counts_over_ten_hours_are_within_poisson_bounds() {
    let modal = line_modal(49);
    let full = modal.to_full().unwrap();
    let mut d = design_modal(&modal, &Target::all(49), &DesignSettings::default()).unwrap();
    let hourly = FalseAlarmSpec {
        traverse_period_s: PERIOD_S,
        alarms: 1.0,
        per_hours: 1.0,
    };
    // Calibration on 20 h, counting on 10 other hours (another seed).
    let calibration = simulate(&full, 3600, Fault::None, NOISE, DIST, 31);
    let th = calibrate(&d, &residual_series(&d, &calibration), &hourly).unwrap();
    d.set_thresholds(&th).unwrap();
    let hours = 10.0;
    let run = simulate(
        &full,
        (hours * 3600.0 / PERIOD_S) as usize,
        Fault::None,
        NOISE,
        DIST,
        32,
    );
    let mut mon = FddMonitor::new(&d);
    let (mut gauge, mut bolts) = (0, 0);
    for (y, u) in run.y.iter().zip(&run.u) {
        for g in &mon.step(y, u).unwrap().generators {
            if g.exceeds {
                match g.target {
                    Target::Gauge => gauge += 1,
                    Target::Bolt(_) => bolts += 1,
                }
            }
        }
    }
    // 99 % two-sided bounds on a Poisson count of mean 10 (one per hour for 10 h).
    let expected = hours * hourly.alarms / hourly.per_hours;
    let (lo, hi) = (
        poisson_quantile(expected, 0.005),
        poisson_quantile(expected, 0.995),
    );
    println!(
        "10 h fault-free: gauge {gauge}, bolts {bolts} false alarms; 99 % Poisson bounds {lo}..={hi}"
    );
    for (family, count) in [("gauge", gauge), ("bolts", bolts)] {
        assert!(
            (lo..=hi).contains(&count),
            "{family}: {count} outside {lo}..={hi}"
        );
    }
}

#[test]
fn the_poisson_bounds_are_the_tabulated_ones() {
    assert_eq!(poisson_quantile(10.0, 0.005), 3);
    assert_eq!(poisson_quantile(10.0, 0.995), 19);
}
