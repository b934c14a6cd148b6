//! Open-loop step tests of thesis Table 4.3 (§4.2.3) on the first-principles line: each +10 %
//! step at t = 1500 s, the steady-state sign of the mean basis weight W and temperature T at
//! Cast, PH, FD, Cool, ST1, ST2, ST3 (+N / −N+ entries: only the final N is checked).
//!
//! Temperature inputs are stepped by 10 % of their absolute temperature: the thesis' model
//! takes its temperatures in K (Appendix A lists T_w and T_s in K), so +10 % on a 285 °C melt
//! is 558 K → 614 K.
//!
//! Where the locations are read matters (params.rs `LOCATIONS`): FD is the drawn film leaving
//! the fast-nip rolls, whose roll contact (Eq. 3.26) cools the thinner film of step 3 faster
//! through the smaller polymer half-thickness resistance (a free draw span keeps W·v and so its
//! heat-up unchanged); ST2 is the film just after the sideways draw (thesis Fig. 4.3), not after
//! the crystallisation stage, where a ≈ 110 K heat-up always warms step 1's thicker film less
//! than the few kelvin it inherits from the casting drum.

use std::sync::OnceLock;

use filmcd_plant::line::LineModel;
use filmcd_plant::line::fp::{FirstPrinciplesLine, FpInputs, FpParams};

/// Relative change below which a mean basis weight counts as "no change" (N).
const W_TOL: f64 = 2e-3;
/// Temperature change (K) below which a mean counts as N. The thesis read its signs off
/// simulated traces, so N is a magnitude judgement: steps 2 and 3 leave the stenter exit (ST3)
/// "N" while steps 5–7 leave it "+", although the stenter passes both on alike (after the
/// forward draw steps 2 and 5 differ only in the size of the inherited ΔT). On this line the
/// N entries stay within ±0.015 K and the smallest signed entry is ≈ 0.05 K (step 5 at ST3), so
/// the reading threshold sits between them (film pyrometers resolve ~0.1 K: the N/+ distinction
/// at ST3 is a reading of simulated traces, not of the plant).
const T_TOL: f64 = 0.025;

fn sign(delta: f64, tol: f64) -> char {
    if delta > tol {
        '+'
    } else if delta < -tol {
        '-'
    } else {
        'N'
    }
}

/// Absolute-temperature step of 10 % on a temperature in °C.
fn ten_percent_kelvin(c: f64) -> f64 {
    (c + 273.15) * 1.1 - 273.15
}

/// (step, change of inputs, thesis W signs, thesis T signs), steady state only.
type StepTest = (
    &'static str,
    fn(FpInputs) -> FpInputs,
    &'static str,
    &'static str,
);

fn table_4_3() -> Vec<StepTest> {
    vec![
        (
            "1 mass flow",
            |i| FpInputs {
                mass_flow: i.mass_flow * 1.1,
                ..i
            },
            "+++++++",
            "+++++++",
        ),
        (
            "2 casting speed",
            |i| FpInputs {
                slow_speed: i.slow_speed * 1.1,
                ..i
            },
            "--NNNNN",
            "------N",
        ),
        (
            "3 fast-nip speed",
            |i| FpInputs {
                fast_speed: i.fast_speed * 1.1,
                ..i
            },
            "NN-----",
            "NN----N",
        ),
        (
            "4 sideways draw",
            |i| FpInputs {
                sideways_draw: i.sideways_draw * 1.1,
                ..i
            },
            "NNNNN--",
            "NNNNN+-",
        ),
        (
            "5 melt temperature",
            |i| FpInputs {
                melt_c: ten_percent_kelvin(i.melt_c),
                ..i
            },
            "NNNNNNN",
            "+++++++",
        ),
        (
            "6 pre-heat roll temperature",
            |i| FpInputs {
                preheat_roll_c: ten_percent_kelvin(i.preheat_roll_c),
                ..i
            },
            "NNNNNNN",
            "N++++++",
        ),
        (
            "7 cooling roll temperature",
            |i| FpInputs {
                cooling_roll_c: ten_percent_kelvin(i.cooling_roll_c),
                ..i
            },
            "NNNNNNN",
            "NNN++++",
        ),
    ]
}

/// Mean (W, T) at the seven Table 4.3 locations.
type LocationMeans = [(f64, f64); 7];

/// Location means 1500 s before and 1500 s after each step (run once for both tests).
fn step_results() -> &'static Vec<(LocationMeans, LocationMeans)> {
    static RESULTS: OnceLock<Vec<(LocationMeans, LocationMeans)>> = OnceLock::new();
    RESULTS.get_or_init(|| {
        let mut line = FirstPrinciplesLine::new(FpParams::sc1(10, 10), 0.0, 1).unwrap();
        let u = vec![50.0; 10];
        for _ in 0..1500 {
            line.step(1.0, &u).unwrap();
        }
        let before = line.location_means();
        table_4_3()
            .iter()
            .map(|(_, step, _, _)| {
                let mut stepped = line.clone();
                stepped.set_inputs(step(stepped.inputs())).unwrap();
                for _ in 0..1500 {
                    stepped.step(1.0, &u).unwrap();
                }
                (before, stepped.location_means())
            })
            .collect()
    })
}

#[test]
fn table_4_3_basis_weight_signs_are_reproduced() {
    for ((name, _, w_want, _), (before, after)) in table_4_3().iter().zip(step_results()) {
        let w: String = before
            .iter()
            .zip(after)
            .map(|(b, a)| sign((a.0 - b.0) / b.0, W_TOL))
            .collect();
        assert_eq!(&w, w_want, "step {name}: W signs");
    }
}

#[test]
fn table_4_3_temperature_signs_are_reproduced() {
    let mut wrong = vec![];
    for ((name, _, _, t_thesis), (before, after)) in table_4_3().iter().zip(step_results()) {
        let deltas: Vec<f64> = before.iter().zip(after).map(|(b, a)| a.1 - b.1).collect();
        let got: String = deltas.iter().map(|d| sign(*d, T_TOL)).collect();
        println!("step {name}: T {got} (thesis {t_thesis}), ΔT {deltas:.3?}");
        if got != *t_thesis {
            wrong.push(format!("step {name}: T signs {got}, want {t_thesis}"));
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}
