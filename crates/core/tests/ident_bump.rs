//! Bump-test estimation on synthetic die-response data with noise (thesis Eq. 4.1–4.4, 5.2).

use filmcd_core::ident::bump::{
    Alignment, BumpError, BumpExperiment, BumpSettings, ZoneBump, bumped_profile, fit_bump,
};
use filmcd_core::ident::synthetic::Noise;
use filmcd_core::response::shape::{Shape, ShapeKind};
use nalgebra::DMatrix;

const LANES: usize = 245;
const ZONES: usize = 49;
const KP: f64 = 0.15;
const SIGMA2: f64 = 5.5;
const ALPHA: f64 = 0.7;
const DELAY: usize = 3;

/// True, deliberately non-linear alignment: the nominal 5 lanes per zone plus a bow across the
/// width of up to 1.5 lanes (the film necks in the middle less than at the edges).
fn true_centre(zone: usize) -> f64 {
    let x = zone as f64 / (ZONES - 1) as f64;
    5.0 * zone as f64 + 2.0 + 1.5 * (std::f64::consts::PI * x).sin()
}

fn nominal_centre(zone: usize) -> f64 {
    5.0 * zone as f64 + 2.0
}

/// Profiles (lanes × traverses) for `zones` stepped by `step` at `start`, y(t) = α y(t−1) +
/// (1 − α) v(t − d) with v the mean-free steady response, plus white noise.
fn simulate(
    shape: &Shape,
    zones: &[usize],
    step: f64,
    start: usize,
    traverses: usize,
    noise_std: f64,
    seed: u64,
) -> BumpExperiment {
    let centres: Vec<f64> = zones.iter().map(|&z| true_centre(z)).collect();
    let steps = vec![step; zones.len()];
    let mut v = vec![0.0; LANES];
    bumped_profile(shape, &centres, &steps, &mut v);
    let mut noise = Noise::new(seed);
    let mut y = vec![0.0; LANES];
    let mut profiles = DMatrix::zeros(LANES, traverses);
    for t in 0..traverses {
        let on = t >= start + DELAY;
        for m in 0..LANES {
            y[m] = ALPHA * y[m] + (1.0 - ALPHA) * if on { v[m] } else { 0.0 };
            profiles[(m, t)] = y[m] + noise_std * noise.normal();
        }
    }
    let bumps = zones
        .iter()
        .map(|&zone| ZoneBump {
            zone,
            step,
            nominal_centre: nominal_centre(zone),
        })
        .collect();
    BumpExperiment {
        profiles,
        bump_start: start,
        bumps,
    }
}

#[test]
fn gaussian_bump_recovers_gain_width_alignment_and_delay() {
    let truth = Shape::Gaussian {
        gain: KP,
        sigma2: SIGMA2,
    };
    // Interleaved group: every 8th zone, 40 lanes apart, so the responses barely overlap.
    let zones = [2, 10, 18, 26, 34, 42];
    let exp = simulate(&truth, &zones, 10.0, 5, 40, 0.05, 1);
    let fit = fit_bump(&exp, &BumpSettings::default()).unwrap();
    assert_eq!(fit.dynamics.delay, DELAY, "delay must be exact");
    assert!(
        (fit.dynamics.alpha - ALPHA).abs() < 0.03,
        "alpha {}",
        fit.dynamics.alpha
    );
    let Shape::Gaussian { gain, sigma2 } = fit.shape else {
        panic!("wrong shape kind")
    };
    assert!((gain / KP - 1.0).abs() < 0.05, "gain {gain}");
    assert!((sigma2 / SIGMA2 - 1.0).abs() < 0.05, "sigma2 {sigma2}");
    for &(zone, lane) in &fit.centres {
        assert!(
            (lane - true_centre(zone)).abs() < 0.5,
            "zone {zone}: {lane} vs {}",
            true_centre(zone)
        );
    }
    assert!(fit.residual_rms < 0.05);
}

#[test]
fn interleaved_groups_give_a_non_linear_alignment_for_every_zone() {
    let truth = Shape::Gaussian {
        gain: KP,
        sigma2: SIGMA2,
    };
    let mut centres = Vec::new();
    // Four groups offset by 2 zones cover every other zone; the map interpolates the rest.
    for (g, seed) in [(0usize, 11u64), (2, 12), (4, 13), (6, 14)] {
        let zones: Vec<usize> = (g..ZONES).step_by(8).collect();
        let exp = simulate(&truth, &zones, -10.0, 4, 36, 0.05, seed);
        centres.extend(fit_bump(&exp, &BumpSettings::default()).unwrap().centres);
    }
    let map = Alignment::fit(&centres).unwrap();
    assert!((map.pitch - 5.0).abs() < 0.1, "pitch {}", map.pitch);
    for zone in 0..ZONES - 1 {
        let err = map.lane_of(zone) - true_centre(zone);
        assert!(err.abs() < 0.5, "zone {zone}: alignment error {err}");
    }
}

#[test]
fn industrial_four_parameter_shape_is_recovered() {
    let truth = Shape::Industrial {
        gain: -0.15,
        width: 6.0,
        attenuation: 1.5,
        divergence: 0.3,
    };
    let exp = simulate(&truth, &[8, 24, 40], 10.0, 5, 40, 0.02, 3);
    let settings = BumpSettings {
        shape: ShapeKind::Industrial,
        ..BumpSettings::default()
    };
    let fit = fit_bump(&exp, &settings).unwrap();
    assert_eq!(fit.dynamics.delay, DELAY);
    let Shape::Industrial {
        gain,
        width,
        attenuation,
        divergence,
    } = fit.shape
    else {
        panic!("wrong kind")
    };
    assert!((gain / -0.15 - 1.0).abs() < 0.05, "gain {gain}");
    assert!((width / 6.0 - 1.0).abs() < 0.05, "width {width}");
    assert!(
        (attenuation / 1.5 - 1.0).abs() < 0.1,
        "attenuation {attenuation}"
    );
    assert!((divergence - 0.3).abs() < 0.05, "divergence {divergence}");
    for &(zone, lane) in &fit.centres {
        assert!((lane - true_centre(zone)).abs() < 0.5);
    }
}

#[test]
fn bad_bump_experiments_get_typed_errors() {
    let truth = Shape::Gaussian {
        gain: KP,
        sigma2: SIGMA2,
    };
    let exp = simulate(&truth, &[10], 10.0, 5, 30, 0.0, 1);
    let s = BumpSettings::default();
    assert!(matches!(
        fit_bump(
            &BumpExperiment {
                bump_start: 0,
                ..exp.clone()
            },
            &s
        ),
        Err(BumpError::Traverses { .. })
    ));
    assert!(matches!(
        fit_bump(
            &BumpExperiment {
                bump_start: 28,
                ..exp.clone()
            },
            &s
        ),
        Err(BumpError::Traverses { .. })
    ));
    assert_eq!(
        fit_bump(
            &BumpExperiment {
                bumps: vec![],
                ..exp.clone()
            },
            &s
        ),
        Err(BumpError::NoBumps)
    );
    let mut zero = exp.clone();
    zero.bumps[0].step = 0.0;
    assert!(matches!(fit_bump(&zero, &s), Err(BumpError::Step { .. })));
    let mut far = exp.clone();
    far.bumps[0].nominal_centre = 1e9;
    assert!(matches!(fit_bump(&far, &s), Err(BumpError::Centre { .. })));
    let mut nan = exp.clone();
    nan.profiles[(3, 7)] = f64::NAN;
    assert!(matches!(
        fit_bump(&nan, &s),
        Err(BumpError::NonFinite {
            lane: 3,
            traverse: 7,
            ..
        })
    ));
    let flat = BumpExperiment {
        profiles: DMatrix::zeros(LANES, 30),
        ..exp
    };
    assert_eq!(fit_bump(&flat, &s), Err(BumpError::NoResponse));
}
