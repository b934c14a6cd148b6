//! Model validation: the fit ψ_i of thesis Eq. B.6, with the initial state of the validation
//! segment estimated by least squares (as Matlab's `compare` does).
//!
//! ψ_i = 100 · (1 − ‖ŷ_i − y_i‖ / ‖ȳ_i − y_i‖), per output i, L2 norms over the samples and ȳ_i
//! the sample mean of output i. 100 % is a perfect fit; 0 % is no better than the mean; it can be
//! negative.

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

use super::data::IoData;
use crate::model::state_space::{ModelError, StateSpaceModel};

/// Why a fit could not be computed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum FitError {
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(
        "validation data has {data_inputs} inputs / {data_outputs} outputs, model has {model_inputs} / {model_outputs}"
    )]
    Dimensions {
        data_inputs: usize,
        data_outputs: usize,
        model_inputs: usize,
        model_outputs: usize,
    },
    #[error(
        "output {channel} is constant over the validation segment, so its fit (Eq. B.6) is undefined"
    )]
    ConstantOutput { channel: usize },
    #[error("measured and simulated outputs differ in shape ({0}×{1} vs {2}×{3})")]
    Shape(usize, usize, usize, usize),
    #[error("initial-state least squares failed: {0}")]
    InitialState(&'static str),
}

/// Result of validating a model on a data segment.
#[derive(Debug, Clone, PartialEq)]
pub struct Validation {
    /// ψ_i in %, one per output.
    pub fit_percent: Vec<f64>,
    /// Least-squares initial state used for the simulation.
    pub x0: DVector<f64>,
    /// Simulated output (outputs × samples).
    pub simulated: DMatrix<f64>,
}

/// ψ_i of Eq. B.6 for every output (rows of `measured` and `simulated`).
pub fn fit_percent(
    measured: &DMatrix<f64>,
    simulated: &DMatrix<f64>,
) -> Result<Vec<f64>, FitError> {
    if measured.shape() != simulated.shape() {
        let (a, b) = measured.shape();
        let (c, d) = simulated.shape();
        return Err(FitError::Shape(a, b, c, d));
    }
    (0..measured.nrows())
        .map(|i| {
            let y = measured.row(i);
            let mean = y.mean();
            let spread = y
                .iter()
                .map(|v| (v - mean) * (v - mean))
                .sum::<f64>()
                .sqrt();
            let err = y
                .iter()
                .zip(simulated.row(i).iter())
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
                .sqrt();
            if spread <= f64::EPSILON * (1.0 + mean.abs()) * (y.len() as f64).sqrt() {
                return Err(FitError::ConstantOutput { channel: i });
            }
            Ok(100.0 * (1.0 - err / spread))
        })
        .collect()
}

/// Least-squares initial state x0 minimising Σ_k ‖y(k) − ŷ(k; x0)‖². The free response
/// C A^k x0 is accumulated into normal equations until it has died out (‖C A^k‖ below 1e-12 of
/// ‖C‖), so the cost is set by the model's settling time, not the segment length.
pub fn estimate_initial_state(
    model: &StateSpaceModel,
    data: &IoData,
) -> Result<DVector<f64>, FitError> {
    check_dims(model, data)?;
    let n = model.states();
    if n == 0 {
        return Ok(DVector::zeros(0));
    }
    let forced = model.simulate(data.u(), &DVector::zeros(n))?;
    let residual = data.y() - forced;
    let mut normal = DMatrix::<f64>::zeros(n, n);
    let mut rhs = DVector::<f64>::zeros(n);
    let mut cak = model.c().clone();
    let floor = 1e-12 * cak.norm().max(f64::MIN_POSITIVE);
    for k in 0..data.samples() {
        normal.gemm_tr(1.0, &cak, &cak, 1.0);
        rhs.gemv_tr(1.0, &cak, &residual.column(k), 1.0);
        cak = &cak * model.a();
        if cak.norm() < floor {
            break;
        }
    }
    let svd = normal.svd(true, true);
    let tol = 1e-12 * svd.singular_values.max().max(f64::MIN_POSITIVE);
    svd.solve(&rhs, tol).map_err(FitError::InitialState)
}

/// Simulate `model` on `data` from the least-squares initial state and report ψ_i per output.
pub fn validate(model: &StateSpaceModel, data: &IoData) -> Result<Validation, FitError> {
    let x0 = estimate_initial_state(model, data)?;
    let simulated = model.simulate(data.u(), &x0)?;
    let fit_percent = fit_percent(data.y(), &simulated)?;
    Ok(Validation {
        fit_percent,
        x0,
        simulated,
    })
}

fn check_dims(model: &StateSpaceModel, data: &IoData) -> Result<(), FitError> {
    if model.inputs() != data.inputs() || model.outputs() != data.outputs() {
        return Err(FitError::Dimensions {
            data_inputs: data.inputs(),
            data_outputs: data.outputs(),
            model_inputs: model.inputs(),
            model_outputs: model.outputs(),
        });
    }
    Ok(())
}
