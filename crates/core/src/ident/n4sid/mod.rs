//! Subspace identification (N4SID / MOESP) of x(k+1) = A x + B u, y = C x (+ D u), the method
//! the thesis uses through Matlab's `n4sid` in Appendix B.1 step 4.
//!
//! Pipeline: centre the data → block-Hankel LQ and weighted SVD ([`subspace`]) → order n →
//! A, C by shift invariance → stability check/enforcement → B, D by least squares on the
//! simulation error ([`input_matrices`]) → ψ_i of Eq. B.6 on the validation segment.

mod input_matrices;
mod settings;
mod subspace;

pub use settings::{N4sidError, N4sidSettings, OrderSelection, StabilityEnforcement, Weighting};

use nalgebra::DVector;

use super::data::{IoData, remove_offsets, row_means};
use super::fit;
use super::hash::Fnv1a64;
use crate::model::state_space::{StateSpaceModel, spectral_radius};
use crate::model::state_space_file::{IdentMeta, IdentifiedModel};

/// A model straight from the estimation data, before validation.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    pub model: StateSpaceModel,
    /// Singular values of the weighted projection, descending (the order was read from these).
    pub singular_values: Vec<f64>,
    /// ρ(A) before any stability enforcement.
    pub spectral_radius_estimated: f64,
    /// The enforcement method applied, if any.
    pub stability_enforced: Option<String>,
}

/// Identify a model on `estimation` and report its fits on `validation` (which may be the same
/// record, though an independent segment is the honest check).
pub fn identify(
    estimation: &IoData,
    validation: &IoData,
    settings: &N4sidSettings,
) -> Result<IdentifiedModel, N4sidError> {
    if validation.inputs() != estimation.inputs() || validation.outputs() != estimation.outputs() {
        return Err(N4sidError::Dimensions {
            inputs: estimation.inputs(),
            outputs: estimation.outputs(),
            got_inputs: validation.inputs(),
            got_outputs: validation.outputs(),
        });
    }
    let est = identify_model(estimation, settings)?;
    let radius = est.model.spectral_radius()?;
    let validated = fit::validate(&est.model, validation)?;
    let mut hash = Fnv1a64::default();
    estimation.hash_into(&mut hash);
    validation.hash_into(&mut hash);
    let meta = IdentMeta {
        method: weighting_name(settings.weighting).to_string(),
        block_rows: settings.block_rows,
        order: est.model.states(),
        order_rule: order_rule_name(settings.order).to_string(),
        singular_values: est.singular_values,
        feedthrough: settings.feedthrough,
        spectral_radius_estimated: est.spectral_radius_estimated,
        spectral_radius: radius,
        stability_enforced: est.stability_enforced,
        fit_percent: validated.fit_percent,
        data_hash: hash.hex(),
        estimation_samples: estimation.samples(),
        validation_samples: validation.samples(),
    };
    Ok(IdentifiedModel {
        model: est.model,
        modal: None,
        meta,
    })
}

/// The identification proper (no validation segment).
pub fn identify_model(
    estimation: &IoData,
    settings: &N4sidSettings,
) -> Result<Estimate, N4sidError> {
    if let StabilityEnforcement::Scale { max_radius } = settings.stability
        && !(max_radius > 0.0 && max_radius < 1.0)
    {
        return Err(N4sidError::MaxRadius(max_radius));
    }
    let (m, l) = (estimation.inputs(), estimation.outputs());
    let (u0, y0) = if settings.remove_means {
        (row_means(estimation.u()), row_means(estimation.y()))
    } else {
        (vec![0.0; m], vec![0.0; l])
    };
    check_inputs_vary(estimation)?;
    let u = remove_offsets(estimation.u(), &u0);
    let y = remove_offsets(estimation.y(), &y0);

    let sub = subspace::observability(&u, &y, settings)?;
    let (mut a, c) = subspace::a_and_c(&sub.gamma, l, false)?;
    let radius_estimated = spectral_radius(&a)?;
    let mut enforced = None;
    if radius_estimated >= 1.0 {
        match settings.stability {
            StabilityEnforcement::Off => {}
            StabilityEnforcement::Maciejowski => {
                a = subspace::a_and_c(&sub.gamma, l, true)?.0;
                enforced = Some("maciejowski".to_string());
            }
            StabilityEnforcement::Scale { max_radius } => {
                a *= max_radius / radius_estimated;
                enforced = Some("scale".to_string());
            }
        }
    }
    let est = input_matrices::estimate(&a, &c, &u, &y, settings.feedthrough)?;
    let y0 = DVector::from_vec(y0) + est.offset;
    let model = StateSpaceModel::new(a, est.b, c, est.d, DVector::from_vec(u0), y0)?;
    Ok(Estimate {
        model,
        singular_values: sub.singular_values,
        spectral_radius_estimated: radius_estimated,
        stability_enforced: enforced,
    })
}

pub(crate) fn weighting_name(w: Weighting) -> &'static str {
    match w {
        Weighting::N4sid => "n4sid",
        Weighting::Moesp => "moesp",
    }
}

pub(crate) fn order_rule_name(o: OrderSelection) -> &'static str {
    match o {
        OrderSelection::Auto { .. } => "auto",
        OrderSelection::Fixed(_) => "fixed",
    }
}

/// A constant input channel carries no information and makes the LQ rank deficient.
pub(crate) fn check_inputs_vary(data: &IoData) -> Result<(), N4sidError> {
    for (channel, row) in data.u().row_iter().enumerate() {
        let first = row[0];
        let spread = row
            .iter()
            .fold(0.0_f64, |acc, v| acc.max((v - first).abs()));
        if spread <= 1e-12 * (1.0 + first.abs()) {
            return Err(N4sidError::ConstantInput { channel });
        }
    }
    Ok(())
}
