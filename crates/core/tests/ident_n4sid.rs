//! Subspace identification on systems with known answers.

use filmcd_core::ident::prbs::PrbsSpec;
use filmcd_core::ident::synthetic::{
    DieExperiment, Noise, random_stable_system, white_input_response,
};
use filmcd_core::ident::{
    IoData, N4sidError, N4sidSettings, OrderSelection, StabilityEnforcement, Weighting, identify,
    validate,
};
use filmcd_core::model::IdentifiedModel;
use filmcd_core::model::StateSpaceModel;
use filmcd_core::response::{FirstOrderDelay, SpatialResponse};
use nalgebra::{Complex, DMatrix, DVector};

fn nearest_distance(z: Complex<f64>, set: &[Complex<f64>]) -> f64 {
    set.iter()
        .map(|w| (z - w).norm())
        .fold(f64::INFINITY, f64::min)
}

fn check_noise_free_recovery(weighting: Weighting, seed: u64) {
    let (truth, poles) = random_stable_system(seed, 6, 2, 3);
    let (u, y) = white_input_response(&truth, 700, 0.0, seed + 1);
    let data = IoData::new(u, y).unwrap();
    let (est, val) = data.split_at(500).unwrap();
    // The record is zero-mean by construction; centring on sample means would add a constant
    // (an eigenvalue at 1) to noise-free data.
    let settings = N4sidSettings {
        weighting,
        block_rows: 8,
        remove_means: false,
        ..N4sidSettings::default()
    };
    let id = identify(&est, &val, &settings).unwrap();
    assert_eq!(
        id.model.states(),
        6,
        "order from the singular-value gap: {:?}",
        id.meta.singular_values
    );
    let estimated = id.model.eigenvalues().unwrap();
    for p in &poles {
        let d = nearest_distance(*p, &estimated);
        assert!(
            d < 1e-6,
            "{weighting:?}: true pole {p} missed by {d:e}; estimated {estimated:?}"
        );
    }
    for k in 1..=12 {
        let err = (id.model.markov(k) - truth.markov(k)).norm();
        let scale = truth.markov(k).norm().max(1e-3);
        assert!(
            err < 1e-6 * scale.max(1.0),
            "{weighting:?}: Markov parameter {k} off by {err:e}"
        );
    }
    assert!(
        id.meta.min_fit() > 99.99,
        "noise-free fit {:?}",
        id.meta.fit_percent
    );
}

#[test]
fn noise_free_mimo_moesp_recovers_order_poles_and_markov_parameters() {
    check_noise_free_recovery(Weighting::Moesp, 11);
    check_noise_free_recovery(Weighting::Moesp, 12);
}

#[test]
fn noise_free_mimo_n4sid_recovers_order_poles_and_markov_parameters() {
    check_noise_free_recovery(Weighting::N4sid, 13);
}

#[test]
fn noisy_mimo_fit_is_high_and_matches_an_independent_recomputation() {
    let (truth, _) = random_stable_system(21, 4, 2, 2);
    let (u, mut y) = white_input_response(&truth, 1500, 0.0, 22);
    // Noise at 5 % of each output's RMS (SNR 26 dB): the best achievable ψ is about 95 %.
    let mut noise = Noise::new(23);
    for mut row in y.row_iter_mut() {
        let rms = (row.norm_squared() / row.len() as f64).sqrt();
        row.iter_mut()
            .for_each(|v| *v += 0.05 * rms * noise.normal());
    }
    let data = IoData::new(u, y).unwrap();
    let (est, val) = data.split_at(1000).unwrap();
    for order in [OrderSelection::Fixed(4), N4sidSettings::default().order] {
        let settings = N4sidSettings {
            order,
            ..N4sidSettings::default()
        };
        let id = identify(&est, &val, &settings).unwrap();
        assert!(
            id.meta.min_fit() > 90.0,
            "{order:?}: fits {:?}",
            id.meta.fit_percent
        );
        // Fits stored in the metadata are what validating the stored model gives, and they are
        // within 1 point of the true system's own fit on the same noisy segment.
        let again = validate(&id.model, &val).unwrap();
        let best = validate(&truth, &val).unwrap();
        for i in 0..2 {
            assert!((id.meta.fit_percent[i] - again.fit_percent[i]).abs() < 1e-9);
            assert!(
                id.meta.fit_percent[i] > best.fit_percent[i] - 1.0,
                "{:?} vs true {:?}",
                id.meta.fit_percent,
                best.fit_percent
            );
        }
    }
}

pub fn thesis_die_experiment(samples: usize, noise_std: f64, seed: u64) -> DieExperiment {
    DieExperiment {
        spatial: SpatialResponse {
            zones: 10,
            lanes: 10,
            lanes_per_zone: 1.0,
            sigma2: 1.0,
            centre_offset: 0.0,
        },
        dynamics: FirstOrderDelay {
            alpha: 0.6,
            delay: 1,
        },
        kp: 0.15,
        edge: 1,
        prbs: PrbsSpec {
            order: 9,
            clock_period: 1,
            low: 35.0,
            high: 45.0,
        },
        samples,
        noise_std,
        seed,
    }
}

#[test]
fn thesis_size_die_response_8_by_8_fits_above_90_percent_on_every_lane() {
    let data = thesis_die_experiment(1600, 0.02, 5).run().unwrap();
    assert_eq!((data.inputs(), data.outputs()), (8, 8));
    let (est, val) = data.split_at(1100).unwrap();
    let id = identify(&est, &val, &N4sidSettings::default()).unwrap();
    assert!(
        id.meta.min_fit() > 90.0,
        "order {} fits {:?}",
        id.model.states(),
        id.meta.fit_percent
    );
    assert!(id.meta.spectral_radius < 1.0);
}

#[test]
fn bad_data_gets_typed_errors() {
    let (truth, _) = random_stable_system(31, 2, 1, 1);
    let (u, y) = white_input_response(&truth, 200, 0.0, 32);
    let data = IoData::new(u.clone(), y.clone()).unwrap();
    let s = N4sidSettings {
        block_rows: 4,
        ..N4sidSettings::default()
    };

    let constant = IoData::new(DMatrix::from_element(1, 200, 3.0), y.clone()).unwrap();
    assert_eq!(
        identify(&constant, &constant, &s),
        Err(N4sidError::ConstantInput { channel: 0 })
    );

    let short = data.split_at(10).unwrap().0;
    assert!(matches!(
        identify(&short, &short, &s),
        Err(N4sidError::TooFewSamples { .. })
    ));

    let mut bad = y.clone();
    bad[(0, 7)] = f64::NAN;
    assert!(IoData::new(u.clone(), bad).is_err());
    assert!(IoData::new(u.columns(0, 100).into_owned(), y.clone()).is_err());

    let other = IoData::new(DMatrix::from_element(2, 200, 1.0), y.clone()).unwrap();
    assert!(matches!(
        identify(&data, &other, &s),
        Err(N4sidError::Dimensions { .. })
    ));

    // Two zones driven by the same sequence cannot be told apart.
    let twin = IoData::new(DMatrix::from_fn(2, 200, |_, k| u[(0, k)]), y.clone()).unwrap();
    assert!(matches!(
        identify(&twin, &twin, &s),
        Err(N4sidError::NotExciting { .. })
    ));

    let too_big = N4sidSettings {
        order: OrderSelection::Fixed(50),
        ..s
    };
    assert!(matches!(
        identify(&data, &data, &too_big),
        Err(N4sidError::Order { .. })
    ));
    let bad_radius = N4sidSettings {
        stability: StabilityEnforcement::Scale { max_radius: 1.5 },
        ..s
    };
    assert_eq!(
        identify(&data, &data, &bad_radius),
        Err(N4sidError::MaxRadius(1.5))
    );
}

#[test]
fn scale_enforcement_is_only_applied_to_unstable_estimates() {
    let (truth, _) = random_stable_system(51, 3, 1, 2);
    let (u, y) = white_input_response(&truth, 400, 0.0, 52);
    let data = IoData::new(u, y).unwrap();
    let s = N4sidSettings {
        block_rows: 6,
        remove_means: false,
        stability: StabilityEnforcement::Scale { max_radius: 0.5 },
        ..N4sidSettings::default()
    };
    let id = identify(&data, &data, &s).unwrap();
    assert_eq!(id.meta.stability_enforced, None);
    assert!((id.meta.spectral_radius - id.meta.spectral_radius_estimated).abs() < 1e-9);
    assert!((id.meta.spectral_radius - truth.spectral_radius().unwrap()).abs() < 1e-6);
}

#[test]
fn unstable_estimates_are_made_stable_and_reported() {
    // A genuinely unstable plant (pole 1.03): the raw estimate is unstable, so enforcement acts.
    let a = DMatrix::from_row_slice(2, 2, &[1.03, 0.2, 0.0, 0.5]);
    let plant = StateSpaceModel::new(
        a,
        DMatrix::from_row_slice(2, 1, &[1.0, 0.5]),
        DMatrix::from_row_slice(1, 2, &[1.0, -0.7]),
        DMatrix::zeros(1, 1),
        DVector::zeros(1),
        DVector::zeros(1),
    )
    .unwrap();
    let (u, y) = white_input_response(&plant, 150, 0.0, 61);
    let data = IoData::new(u, y).unwrap();
    let base = N4sidSettings {
        block_rows: 5,
        remove_means: false,
        ..N4sidSettings::default()
    };
    for (method, stability) in [
        ("maciejowski", StabilityEnforcement::Maciejowski),
        ("scale", StabilityEnforcement::Scale { max_radius: 0.95 }),
    ] {
        let id = identify(&data, &data, &N4sidSettings { stability, ..base }).unwrap();
        assert!(id.meta.spectral_radius_estimated > 1.0);
        assert!(
            id.meta.spectral_radius < 1.0,
            "{method}: {}",
            id.meta.spectral_radius
        );
        assert_eq!(id.meta.stability_enforced.as_deref(), Some(method));
    }
    let off = identify(
        &data,
        &data,
        &N4sidSettings {
            stability: StabilityEnforcement::Off,
            ..base
        },
    )
    .unwrap();
    assert!((off.meta.spectral_radius - 1.03).abs() < 1e-6);
}

#[test]
fn model_file_round_trips_through_toml() {
    let (truth, _) = random_stable_system(41, 3, 2, 2);
    let (u, y) = white_input_response(&truth, 400, 0.01, 42);
    let data = IoData::new(u, y).unwrap();
    let id = identify(
        &data,
        &data,
        &N4sidSettings {
            block_rows: 6,
            ..N4sidSettings::default()
        },
    )
    .unwrap();
    let text = toml::to_string(&id.to_file()).unwrap();
    let back: filmcd_core::model::StateSpaceFile = toml::from_str(&text).unwrap();
    let restored = IdentifiedModel::from_file(back).unwrap();
    assert_eq!(restored, id);
    assert_eq!(id.meta.data_hash.len(), 16);
    // A file with an unknown key or a ragged matrix is refused.
    assert!(
        toml::from_str::<filmcd_core::model::StateSpaceFile>(&format!("{text}\nextra = 1\n"))
            .is_err()
    );
    let mut ragged = id.to_file();
    ragged.a[0].pop();
    assert!(IdentifiedModel::from_file(ragged).is_err());
}
