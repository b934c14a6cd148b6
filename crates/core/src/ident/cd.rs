//! Identification at full CD size (49 zones × 245 lanes) by exploiting the separable structure
//! of thesis Eq. 4.1/5.1, y(t) = z^-d g(z^-1) kp Gr u(t).
//!
//! With the SVD Gr = U Σ Vᵀ, the mode coordinates ũ = Vᵀ u and ỹ = Uᵀ y decouple the plant:
//! ỹ_k = σ_k kp z^-d g(z^-1) ũ_k, one SISO system per spatial mode. So instead of one
//! 49-input/245-output subspace problem (Hankel matrices with thousands of rows) we identify r
//! small SISO models, each by the same N4SID/MOESP code, and map back:
//! A = blkdiag(A_k), B = [B_k v_kᵀ]_k (stacked), C = [u_k C_k]_k (side by side),
//! D = Σ_k u_k D_k v_kᵀ. The spatial basis comes either from a nominal or bump-fitted Gr
//! ([`SpatialBasis::from_gain`]) or from the data themselves through an FIR least-squares estimate
//! of the gain ([`SpatialBasis::estimate`]): every FIR coefficient is h(τ)·Gr, so a truncated FIR
//! still has exactly Gr's singular vectors.

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

use super::data::{IoData, remove_offsets, row_means};
use super::fit::{self, FitError};
use super::hash::Fnv1a64;
use super::n4sid::{self, N4sidError, N4sidSettings, order_rule_name, weighting_name};
use crate::model::modal::{ModalError, ModalModel, ModeSelection, SpatialBasis, gain_modes};
use crate::model::state_space::{ModelError, StateSpaceModel};
use crate::model::state_space_file::{IdentMeta, IdentifiedModel};

/// Why the reduced identification failed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum CdError {
    #[error(
        "basis is {basis_lanes} lanes × {basis_zones} zones but the data have {outputs} outputs × {inputs} inputs"
    )]
    BasisDimensions {
        basis_lanes: usize,
        basis_zones: usize,
        outputs: usize,
        inputs: usize,
    },
    #[error("cd.modes: no spatial mode passes the selection (largest gain {largest})")]
    NoModes { largest: f64 },
    #[error("cd.fir_lags: must be at least 1, got 0")]
    FirLags,
    #[error("{samples} samples are too few for an FIR of {lags} lags on {inputs} inputs")]
    TooFewSamples {
        samples: usize,
        lags: usize,
        inputs: usize,
    },
    #[error("gain matrix has a non-finite entry")]
    NonFinite,
    #[error("mode {mode}: {source}")]
    Mode { mode: usize, source: N4sidError },
    #[error(transparent)]
    N4sid(#[from] N4sidError),
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Modal(#[from] ModalError),
    #[error(transparent)]
    Fit(#[from] FitError),
}

impl SpatialBasis {
    /// Modes of a known gain matrix (lanes × zones), e.g. `SpatialResponse::gr()` or a bump fit.
    pub fn from_gain(gain: &DMatrix<f64>, select: ModeSelection) -> Result<Self, CdError> {
        gain_modes(gain, select).map_err(|e| match e {
            ModalError::NonFinite => CdError::NonFinite,
            ModalError::NoModes { largest } => CdError::NoModes { largest },
            _ => N4sidError::Numerical("SVD of the gain matrix did not converge").into(),
        })
    }

    /// Modes of the gain Σ_τ H_τ of an FIR model y(k) = Σ_(τ<lags) H_τ u(k − τ) fitted to the
    /// (centred) data by least squares. `lags` should cover the delay plus a few time constants.
    pub fn estimate(data: &IoData, lags: usize, select: ModeSelection) -> Result<Self, CdError> {
        if lags == 0 {
            return Err(CdError::FirLags);
        }
        let (m, l, n) = (data.inputs(), data.outputs(), data.samples());
        let rows = n.saturating_sub(lags - 1);
        if rows < m * (lags + 1) {
            return Err(CdError::TooFewSamples {
                samples: n,
                lags,
                inputs: m,
            });
        }
        let u = remove_offsets(data.u(), &row_means(data.u()));
        let y = remove_offsets(data.y(), &row_means(data.y()));
        let phi = DMatrix::from_fn(rows, m * lags, |r, c| u[(c % m, r + lags - 1 - c / m)]);
        let target = DMatrix::from_fn(rows, l, |r, j| y[(j, r + lags - 1)]);
        let coeffs = least_squares_multi(phi, target)?; // (m·lags) × l
        let gain = DMatrix::from_fn(l, m, |j, i| (0..lags).map(|t| coeffs[(t * m + i, j)]).sum());
        Self::from_gain(&gain, select)
    }

    pub fn modes(&self) -> usize {
        self.gains.len()
    }
}

/// Least squares for many right-hand sides sharing one regressor matrix.
fn least_squares_multi(
    phi: DMatrix<f64>,
    mut target: DMatrix<f64>,
) -> Result<DMatrix<f64>, CdError> {
    let p = phi.ncols();
    let qr = phi.qr();
    qr.q_tr_mul(&mut target);
    let r = qr.unpack_r();
    let rhs = target.rows(0, p).into_owned();
    let svd = r.svd(true, true);
    let tol = 1e-12 * svd.singular_values.max().max(f64::MIN_POSITIVE);
    let x = svd.solve(&rhs, tol).map_err(N4sidError::Numerical)?;
    if x.iter().all(|v| v.is_finite()) {
        Ok(x)
    } else {
        Err(N4sidError::Numerical("FIR least squares produced a non-finite estimate").into())
    }
}

/// One SISO temporal model per spatial mode, with the basis that maps them to zones and lanes.
#[derive(Debug, Clone, PartialEq)]
pub struct CdModel {
    pub basis: SpatialBasis,
    /// Mode k's model from ũ_k to ỹ_k (about zero; offsets live in the full model).
    pub modes: Vec<StateSpaceModel>,
    pub input_offset: DVector<f64>,
    pub output_offset: DVector<f64>,
    pub meta: IdentMeta,
}

impl CdModel {
    /// The modal form, validated (orthonormal bases, SISO and stable modes).
    pub fn to_modal(&self) -> Result<ModalModel, ModalError> {
        ModalModel::new(
            self.basis.clone(),
            self.modes.clone(),
            self.input_offset.clone(),
            self.output_offset.clone(),
        )
    }

    /// The equivalent full zones → lanes model (block-diagonal A).
    pub fn to_full(&self) -> Result<StateSpaceModel, ModalError> {
        Ok(self.to_modal()?.to_full()?)
    }

    /// The full model with this identification's metadata, ready for a model file.
    pub fn to_identified(&self) -> Result<IdentifiedModel, ModalError> {
        let modal = self.to_modal()?;
        Ok(IdentifiedModel {
            model: modal.to_full()?,
            modal: Some(modal),
            meta: self.meta.clone(),
        })
    }
}

/// Identify the per-mode models on `estimation`, report ψ_i per lane on `validation`.
/// `settings` apply to every mode (`remove_means` is handled at full size).
pub fn identify_cd(
    estimation: &IoData,
    validation: &IoData,
    basis: &SpatialBasis,
    settings: &N4sidSettings,
) -> Result<CdModel, CdError> {
    for d in [estimation, validation] {
        if basis.output_modes.nrows() != d.outputs() || basis.input_modes.nrows() != d.inputs() {
            return Err(CdError::BasisDimensions {
                basis_lanes: basis.output_modes.nrows(),
                basis_zones: basis.input_modes.nrows(),
                outputs: d.outputs(),
                inputs: d.inputs(),
            });
        }
    }
    n4sid::check_inputs_vary(estimation)?;
    let u0 = if settings.remove_means {
        row_means(estimation.u())
    } else {
        vec![0.0; estimation.inputs()]
    };
    let y0 = if settings.remove_means {
        row_means(estimation.y())
    } else {
        vec![0.0; estimation.outputs()]
    };
    let (mode_est, mode_val) = (
        project(estimation, basis, &u0, &y0)?,
        project(validation, basis, &u0, &y0)?,
    );
    let per_mode = N4sidSettings {
        remove_means: false,
        ..*settings
    };

    let mut modes = Vec::with_capacity(basis.modes());
    let mut singular_values = Vec::new();
    let mut radius_estimated: f64 = 0.0;
    let mut enforced = None;
    let mut simulated = DMatrix::zeros(basis.modes(), validation.samples());
    for k in 0..basis.modes() {
        let est_k = IoData::new(
            mode_est.0.rows(k, 1).into_owned(),
            mode_est.1.rows(k, 1).into_owned(),
        )
        .map_err(|e| CdError::Mode {
            mode: k,
            source: e.into(),
        })?;
        let val_k = IoData::new(
            mode_val.0.rows(k, 1).into_owned(),
            mode_val.1.rows(k, 1).into_owned(),
        )
        .map_err(|e| CdError::Mode {
            mode: k,
            source: e.into(),
        })?;
        let id = n4sid::identify_model(&est_k, &per_mode)
            .map_err(|source| CdError::Mode { mode: k, source })?;
        let x0 = fit::estimate_initial_state(&id.model, &val_k)?;
        simulated
            .row_mut(k)
            .copy_from(&id.model.simulate(val_k.u(), &x0)?.row(0));
        singular_values.extend_from_slice(&id.singular_values);
        radius_estimated = radius_estimated.max(id.spectral_radius_estimated);
        enforced = enforced.or(id.stability_enforced);
        modes.push(id.model);
    }
    // ŷ = y0 + U ỹ_sim, lane by lane.
    let mut y_hat = &basis.output_modes * simulated;
    for (mut col, _) in y_hat.column_iter_mut().zip(0..) {
        col += DVector::from_column_slice(&y0);
    }
    let fit_percent = fit::fit_percent(validation.y(), &y_hat)?;

    let mut hash = Fnv1a64::default();
    estimation.hash_into(&mut hash);
    validation.hash_into(&mut hash);
    let order = modes.iter().map(|m| m.states()).sum();
    let mut model = CdModel {
        basis: basis.clone(),
        modes,
        input_offset: DVector::from_vec(u0),
        output_offset: DVector::from_vec(y0),
        meta: IdentMeta {
            method: format!("cd-modal-{}", weighting_name(settings.weighting)),
            block_rows: settings.block_rows,
            order,
            order_rule: order_rule_name(settings.order).to_string(),
            singular_values,
            feedthrough: settings.feedthrough,
            spectral_radius_estimated: radius_estimated,
            spectral_radius: 0.0,
            stability_enforced: enforced,
            fit_percent,
            data_hash: hash.hex(),
            estimation_samples: estimation.samples(),
            validation_samples: validation.samples(),
        },
    };
    model.meta.spectral_radius = model
        .modes
        .iter()
        .try_fold(0.0_f64, |r, m| m.spectral_radius().map(|x| r.max(x)))?;
    Ok(model)
}

/// Mode coordinates (ũ = Vᵀ(u − u0), ỹ = Uᵀ(y − y0)), each r × samples.
fn project(
    data: &IoData,
    basis: &SpatialBasis,
    u0: &[f64],
    y0: &[f64],
) -> Result<(DMatrix<f64>, DMatrix<f64>), CdError> {
    let u = basis.input_modes.transpose() * remove_offsets(data.u(), u0);
    let y = basis.output_modes.transpose() * remove_offsets(data.y(), y0);
    Ok((u, y))
}
