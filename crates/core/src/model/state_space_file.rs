//! The identified model with its provenance, and its serde form (written as TOML by the runtime).
//!
//! Matrices are stored row by row (`a = [[a11, a12, …], …]`) so a file reads like the matrices in
//! thesis Eq. B.2–B.4. Loading re-validates shapes and finiteness: a file is outside data.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use thiserror::Error;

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

/// A model and its metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct IdentifiedModel {
    pub model: StateSpaceModel,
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
        }
    }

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
        Ok(Self {
            model,
            meta: file.meta,
        })
    }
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
