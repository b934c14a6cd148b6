//! Full-width (49 zones × 245 lanes) identification through the spatial modes of Gr.

use filmcd_core::ident::prbs::PrbsSpec;
use filmcd_core::ident::synthetic::DieExperiment;
use filmcd_core::ident::{
    CdError, IoData, ModeSelection, N4sidSettings, SpatialBasis, identify_cd, validate,
};
use filmcd_core::response::{FirstOrderDelay, SpatialResponse};
use nalgebra::{DMatrix, DVector};

const ALPHA: f64 = 0.6;
const DELAY: usize = 2;
const KP: f64 = 0.15;

fn thesis_49_experiment(samples: usize, noise_std: f64) -> DieExperiment {
    DieExperiment {
        spatial: SpatialResponse::thesis_49(),
        dynamics: FirstOrderDelay {
            alpha: ALPHA,
            delay: DELAY,
        },
        kp: KP,
        edge: 0,
        prbs: PrbsSpec {
            order: 10,
            clock_period: 1,
            low: 35.0,
            high: 45.0,
        },
        samples,
        noise_std,
        seed: 7,
    }
}

/// True Markov parameter h(k) = kp Gr (1 − α) α^(k − d) for k ≥ d of Eq. 5.1–5.2.
fn true_markov(gr: &DMatrix<f64>, k: usize) -> DMatrix<f64> {
    if k < DELAY {
        gr * 0.0
    } else {
        gr * (KP * (1.0 - ALPHA) * ALPHA.powi((k - DELAY) as i32))
    }
}

fn check_model(data: &IoData, basis: &SpatialBasis, split: usize) {
    let (est, val) = data.split_at(split).unwrap();
    let model = identify_cd(
        &est,
        &val,
        basis,
        &N4sidSettings {
            block_rows: 6,
            ..N4sidSettings::default()
        },
    )
    .unwrap();
    assert_eq!(model.meta.fit_percent.len(), 245);
    assert!(
        model.meta.min_fit() > 90.0,
        "worst lane ψ {:.2}",
        model.meta.min_fit()
    );
    assert!(model.meta.spectral_radius < 1.0);

    // The assembled 49 → 245 model reproduces the die response's impulse response.
    let full = model.to_full().unwrap();
    let gr = SpatialResponse::thesis_49().gr();
    for k in 0..8 {
        let truth = true_markov(&gr, k);
        let err = (full.markov(k) - &truth).norm() / (KP * gr.norm());
        assert!(err < 0.03, "Markov parameter {k}: relative error {err:.4}");
    }
    // The full model carries the reduced identification's metadata into a model file.
    let file = model.to_identified().unwrap().to_file();
    assert_eq!(
        (file.a.len(), file.b[0].len(), file.c.len()),
        (model.meta.order, 49, 245)
    );
    let back = filmcd_core::model::IdentifiedModel::from_file(file).unwrap();
    // The modal form survives the file, mode by mode, and assembles to the same full model.
    let modal = back
        .modal
        .as_ref()
        .expect("a CD model keeps its modal form");
    assert_eq!(modal.modes().len(), basis.modes());
    let assembled = modal.to_full().unwrap();
    assert_eq!(
        (assembled.a(), assembled.b(), assembled.c(), assembled.d()),
        (full.a(), full.b(), full.c(), full.d())
    );
    // The operating point is split between the modes and the rest: equal up to rounding.
    let offset = (assembled.output_offset() - full.output_offset()).amax();
    assert!(offset < 1e-12, "output offset differs by {offset}");
    // Validating it at full size gives the per-lane fits the reduced path reported.
    let direct = validate(&full, &val).unwrap();
    for (a, b) in direct.fit_percent.iter().zip(&model.meta.fit_percent) {
        assert!((a - b).abs() < 1e-6, "full-size {a} vs reduced {b}");
    }
}

#[test]
fn full_width_identification_with_the_nominal_gr_basis_fits_every_lane() {
    let data = thesis_49_experiment(650, 0.02).run().unwrap();
    let basis = SpatialBasis::from_gain(
        &SpatialResponse::thesis_49().gr(),
        ModeSelection::RelativeGain(1e-3),
    )
    .unwrap();
    check_model(&data, &basis, 450);
}

#[test]
fn full_width_identification_with_a_basis_estimated_from_the_data_fits_every_lane() {
    // The FIR gain estimate has 49·lags unknowns per lane, so it needs a longer record.
    let data = thesis_49_experiment(1500, 0.02).run().unwrap();
    let basis = SpatialBasis::estimate(
        &data.split_at(1200).unwrap().0,
        8,
        ModeSelection::RelativeGain(1e-3),
    )
    .unwrap();
    assert!(basis.modes() >= 45, "kept {} modes", basis.modes());
    check_model(&data, &basis, 1200);
}

#[test]
fn basis_that_does_not_match_the_data_is_refused() {
    let data = thesis_49_experiment(200, 0.0).run().unwrap();
    let small = SpatialResponse {
        zones: 10,
        lanes: 50,
        lanes_per_zone: 5.0,
        sigma2: 5.5,
        centre_offset: -2.0,
    };
    let basis = SpatialBasis::from_gain(&small.gr(), ModeSelection::Count(5)).unwrap();
    assert!(matches!(
        identify_cd(&data, &data, &basis, &N4sidSettings::default()),
        Err(CdError::BasisDimensions { .. })
    ));
    assert!(matches!(
        SpatialBasis::from_gain(&DMatrix::zeros(4, 3), ModeSelection::RelativeGain(0.1)),
        Err(CdError::NoModes { .. })
    ));
    let mut nan = small.gr();
    nan[(0, 0)] = f64::NAN;
    assert_eq!(
        SpatialBasis::from_gain(&nan, ModeSelection::Count(1)),
        Err(CdError::NonFinite)
    );
    let _ = DVector::<f64>::zeros(1);
}
