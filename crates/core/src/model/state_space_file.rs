//! The identified model with its provenance, and its serde form (written as TOML by the runtime).
//!
//! Matrices are stored row by row (`a = [[a11, a12, …], …]`) so a file reads like the matrices in
//! thesis Eq. B.2–B.4. Loading re-validates shapes and finiteness: a file is outside data.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::modal::{ModalError, ModalModel, SpatialBasis};
use super::state_space::{ModelError, StateSpaceModel};

/// How a model was obtained and how well it fits (all plain data, serialisable).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IdentMeta {
    /// "n4sid", "moesp", or "cd-modal-<weighting>" for the spatially reduced identification.
    pub method: String,
    pub block_rows: usize,
    /// State dimension n.
    pub order: usize,
    /// "auto" or "fixed".
    pub order_rule: String,
    /// Singular values the order was read from (for the reduced method: of every mode, joined).
    pub singular_values: Vec<f64>,
    pub feedthrough: bool,
    /// ρ(A) as first estimated, before any stability enforcement.
    pub spectral_radius_estimated: f64,
    /// ρ(A) of the stored model.
    pub spectral_radius: f64,
    /// Enforcement method applied ("maciejowski", "scale"), if the estimate was not stable.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stability_enforced: Option<String>,
    /// ψ_i of Eq. B.6 per output on the validation segment, in %.
    pub fit_percent: Vec<f64>,
    /// FNV-1a 64 of the estimation and validation data (shapes and f64 bytes), hex.
    pub data_hash: String,
    pub estimation_samples: usize,
    pub validation_samples: usize,
}

impl IdentMeta {
    /// Smallest ψ_i (the headline figure of thesis Fig. B.1).
    pub fn min_fit(&self) -> f64 {
        self.fit_percent
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min)
    }
}

/// A model and its metadata. A model identified mode by mode (the CD-structured
/// identification) keeps its modal form beside the full model, so designs can work per mode.
#[derive(Debug, Clone, PartialEq)]
pub struct IdentifiedModel {
    pub model: StateSpaceModel,
    pub modal: Option<ModalModel>,
    pub meta: IdentMeta,
}

/// Serde form of [`IdentifiedModel`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateSpaceFile {
    pub a: Vec<Vec<f64>>,
    pub b: Vec<Vec<f64>>,
    pub c: Vec<Vec<f64>>,
    pub d: Vec<Vec<f64>>,
    pub input_offset: Vec<f64>,
    pub output_offset: Vec<f64>,
    pub meta: IdentMeta,
    /// The modal form (`[modal]`), when the model was identified mode by mode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub modal: Option<ModalSection>,
}

/// `[modal]`: U (lanes × r) and V (zones × r) row by row, σ_k, and each mode's SISO model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModalSection {
    pub output_modes: Vec<Vec<f64>>,
    pub input_modes: Vec<Vec<f64>>,
    pub gains: Vec<f64>,
    pub modes: Vec<ModeSection>,
}

/// One mode's model ũ_k → ỹ_k.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModeSection {
    pub a: Vec<Vec<f64>>,
    pub b: Vec<Vec<f64>>,
    pub c: Vec<Vec<f64>>,
    pub d: Vec<Vec<f64>>,
    pub output_offset: f64,
}

/// Why a model file was refused.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum StateSpaceFileError {
    #[error("model.{matrix}: row {row} has {got} entries, row 0 has {expected}")]
    Ragged {
        matrix: &'static str,
        row: usize,
        expected: usize,
        got: usize,
    },
    #[error(
        "model.{matrix}: has no rows, so its column count is unknown (use n = {states} states)"
    )]
    EmptyMatrix { matrix: &'static str, states: usize },
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error("meta.order: says {meta} but A is {states}×{states}")]
    OrderMismatch { meta: usize, states: usize },
    #[error("meta.fit_percent: has {got} entries, the model has {outputs} outputs")]
    FitCount { got: usize, outputs: usize },
    #[error("model: unstable, spectral radius {radius} ≥ 1")]
    Unstable { radius: f64 },
    #[error(transparent)]
    Modal(#[from] ModalError),
    #[error(
        "modal: does not match the full model (largest difference {difference:.2e} in {matrix})"
    )]
    ModalMismatch {
        matrix: &'static str,
        difference: f64,
    },
}

impl IdentifiedModel {
    pub fn to_file(&self) -> StateSpaceFile {
        StateSpaceFile {
            a: rows(self.model.a()),
            b: rows(self.model.b()),
            c: rows(self.model.c()),
            d: rows(self.model.d()),
            input_offset: self.model.input_offset().iter().copied().collect(),
            output_offset: self.model.output_offset().iter().copied().collect(),
            meta: self.meta.clone(),
            modal: self.modal.as_ref().map(|m| ModalSection {
                output_modes: rows(m.output_modes()),
                input_modes: rows(m.input_modes()),
                gains: m.gains().to_vec(),
                modes: m
                    .modes()
                    .iter()
                    .map(|k| ModeSection {
                        a: rows(k.a()),
                        b: rows(k.b()),
                        c: rows(k.c()),
                        d: rows(k.d()),
                        output_offset: k.output_offset()[0],
                    })
                    .collect(),
            }),
        }
    }

    /// Validates a parsed model file: shapes, finite entries, a stable model, and a modal
    /// form (if any) that matches the full model.
    pub fn from_file(file: StateSpaceFile) -> Result<Self, StateSpaceFileError> {
        let n = file.a.len();
        let m = file.input_offset.len();
        let l = file.output_offset.len();
        let a = matrix("a", &file.a, n, n)?;
        let b = matrix("b", &file.b, n, m)?;
        let c = matrix("c", &file.c, l, n)?;
        let d = matrix("d", &file.d, l, m)?;
        let model = StateSpaceModel::new(
            a,
            b,
            c,
            d,
            DVector::from_vec(file.input_offset),
            DVector::from_vec(file.output_offset),
        )?;
        if file.meta.order != model.states() {
            return Err(StateSpaceFileError::OrderMismatch {
                meta: file.meta.order,
                states: model.states(),
            });
        }
        if file.meta.fit_percent.len() != model.outputs() {
            return Err(StateSpaceFileError::FitCount {
                got: file.meta.fit_percent.len(),
                outputs: model.outputs(),
            });
        }
        let modal = file.modal.map(|m| modal_from(m, &model)).transpose()?;
        // The modal form's check is per mode; without one, the full A is checked.
        if modal.is_none() {
            let radius = model.spectral_radius()?;
            if radius >= 1.0 {
                return Err(StateSpaceFileError::Unstable { radius });
            }
        }
        Ok(Self {
            model,
            modal,
            meta: file.meta,
        })
    }
}

fn modal_from(m: ModalSection, full: &StateSpaceModel) -> Result<ModalModel, StateSpaceFileError> {
    let r = m.gains.len();
    let output_modes = matrix("modal.output_modes", &m.output_modes, full.outputs(), r)?;
    let mut modes = Vec::with_capacity(m.modes.len());
    // The full model's output offset holds the modes' own (u_k · y0_k); the modal form's is the rest.
    let mut rest = full.output_offset().clone();
    for (k, s) in m.modes.into_iter().enumerate() {
        let n = s.a.len();
        let mode = StateSpaceModel::new(
            matrix("modal.modes.a", &s.a, n, n)?,
            matrix("modal.modes.b", &s.b, n, 1)?,
            matrix("modal.modes.c", &s.c, 1, n)?,
            matrix("modal.modes.d", &s.d, 1, 1)?,
            DVector::zeros(1),
            DVector::from_element(1, s.output_offset),
        )?;
        if k < output_modes.ncols() {
            rest -= output_modes.column(k) * s.output_offset;
        }
        modes.push(mode);
    }
    let basis = SpatialBasis {
        output_modes,
        input_modes: matrix("modal.input_modes", &m.input_modes, full.inputs(), r)?,
        gains: m.gains,
    };
    let modal = ModalModel::new(basis, modes, full.input_offset().clone(), rest)?;
    let assembled = modal.to_full()?;
    for (name, a, b) in [
        ("a", full.a(), assembled.a()),
        ("b", full.b(), assembled.b()),
        ("c", full.c(), assembled.c()),
        ("d", full.d(), assembled.d()),
    ] {
        let difference = if a.shape() == b.shape() {
            (a - b).amax()
        } else {
            f64::INFINITY
        };
        if difference > 1e-9 * a.amax().max(1.0) {
            return Err(StateSpaceFileError::ModalMismatch {
                matrix: name,
                difference,
            });
        }
    }
    Ok(modal)
}

fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    m.row_iter().map(|r| r.iter().copied().collect()).collect()
}

/// Rows → matrix. An empty row list is accepted only when the expected column count is implied
/// by the other fields (`rows_hint` × `cols_hint`); shapes are then checked by the model.
fn matrix(
    name: &'static str,
    data: &[Vec<f64>],
    rows_hint: usize,
    cols_hint: usize,
) -> Result<DMatrix<f64>, StateSpaceFileError> {
    if data.is_empty() {
        if rows_hint == 0 {
            return Ok(DMatrix::zeros(0, cols_hint));
        }
        return Err(StateSpaceFileError::EmptyMatrix {
            matrix: name,
            states: rows_hint,
        });
    }
    let cols = data[0].len();
    for (row, r) in data.iter().enumerate() {
        if r.len() != cols {
            return Err(StateSpaceFileError::Ragged {
                matrix: name,
                row,
                expected: cols,
                got: r.len(),
            });
        }
    }
    Ok(DMatrix::from_fn(data.len(), cols, |r, c| data[r][c]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::ControlModel;
    use crate::model::modal::ModeSelection;

    fn meta(order: usize, outputs: usize) -> IdentMeta {
        IdentMeta {
            method: "cd-modal-test".into(),
            block_rows: 4,
            order,
            order_rule: "fixed".into(),
            singular_values: vec![],
            feedthrough: false,
            spectral_radius_estimated: 0.6,
            spectral_radius: 0.6,
            stability_enforced: None,
            fit_percent: vec![99.0; outputs],
            data_hash: "0".into(),
            estimation_samples: 1,
            validation_samples: 1,
        }
    }

    fn realised() -> IdentifiedModel {
        let m = ControlModel {
            zones: 6,
            lanes: 24,
            kp: 0.15,
            sigma2: 3.0,
            lanes_per_zone: 4.0,
            centre_offset: 1.5,
            alpha: 0.6,
            delay: 1,
            zone_centres: None,
        };
        let modal = ModalModel::realise(&m, ModeSelection::Count(4)).unwrap();
        let model = modal.to_full().unwrap();
        IdentifiedModel {
            meta: meta(model.states(), model.outputs()),
            model,
            modal: Some(modal),
        }
    }

    fn through_toml(f: &StateSpaceFile) -> StateSpaceFile {
        toml::from_str(&toml::to_string(f).unwrap()).unwrap()
    }

    #[test]
    fn the_modal_form_round_trips_through_the_file() {
        let id = realised();
        let back = IdentifiedModel::from_file(through_toml(&id.to_file())).unwrap();
        assert_eq!(back, id);
    }

    #[test]
    fn a_modal_form_that_disagrees_with_the_full_model_is_refused() {
        let mut f = realised().to_file();
        if let Some(m) = &mut f.modal {
            m.modes[1].c[0][1] *= 1.5;
        }
        let e = IdentifiedModel::from_file(f).unwrap_err();
        assert!(
            matches!(e, StateSpaceFileError::ModalMismatch { matrix: "c", .. }),
            "{e}"
        );
    }

    #[test]
    fn unstable_models_are_refused_full_or_per_mode() {
        let mut f = realised().to_file();
        if let Some(m) = &mut f.modal {
            m.modes[0].a[1][1] = 1.01;
        }
        assert!(matches!(
            IdentifiedModel::from_file(f.clone()),
            Err(StateSpaceFileError::Modal(ModalError::Unstable {
                mode: 0,
                ..
            }))
        ));
        f.modal = None;
        f.a[1][1] = 1.01;
        assert!(matches!(
            IdentifiedModel::from_file(f),
            Err(StateSpaceFileError::Unstable { .. })
        ));
    }
}
