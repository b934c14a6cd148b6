//! The FDD design file (written as TOML by the runtime): its serde form, versioned, and its
//! validation into an [`FddDesign`]. A file is outside data: every length, value and basis is
//! checked again on loading, and an error names the key.
//!
//! Matrices are row by row, vectors time-major oldest sample first (as [`Generator::p`]).

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::design::{Coordinates, DesignError, FddDesign, Generator, Target, Threshold};
use super::moi::Bounds;
use super::parity::Indices;

/// The format this build writes and reads.
pub const FDD_FILE_VERSION: u32 = 1;

/// Serde form of [`FddDesign`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FddFile {
    pub version: u32,
    /// FNV-1a 64 of the model the design was made from (16 hex digits).
    pub model_hash: String,
    /// s, in traverses.
    pub window: usize,
    pub lanes: usize,
    pub zones: usize,
    /// "lanes" or "modal".
    pub coordinates: String,
    pub output_offset: Vec<f64>,
    pub input_offset: Vec<f64>,
    /// Φ, lanes × r (modal coordinates only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output_modes: Option<Vec<Vec<f64>>>,
    /// V, zones × r (modal coordinates only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_modes: Option<Vec<Vec<f64>>>,
    pub generators: Vec<GeneratorFile>,
}

/// `[[generators]]`: one residual generator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeneratorFile {
    /// "gauge" or "bolt".
    pub target: String,
    /// The bolt's zone, 0-based (bolt generators only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zone: Option<usize>,
    pub p: Vec<f64>,
    /// Hᵀp.
    pub h: Vec<f64>,
    /// J₁ (Eq. 6.17) and J₂ (Eq. 6.19) reached, the bounds ε₁, ε₂ (Eq. 6.20) and Δ (Eq. 6.28).
    pub j1: f64,
    pub j2: f64,
    pub eps1: f64,
    pub eps2: f64,
    pub delta: f64,
    /// The threshold, once calibrated: exceeds when |r − centre| > limit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub centre: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limit: Option<f64>,
}

#[derive(Debug, Error, Clone, PartialEq)]
pub enum FddFileError {
    #[error("version: {got} is not a version this build reads ({FDD_FILE_VERSION})")]
    Version { got: u32 },
    #[error("{key}: {reason}")]
    Invalid { key: String, reason: String },
}

impl From<DesignError> for FddFileError {
    fn from(e: DesignError) -> Self {
        match e {
            DesignError::Invalid { key, reason } => Self::Invalid { key, reason },
            other => Self::Invalid {
                key: "design".into(),
                reason: other.to_string(),
            },
        }
    }
}

fn invalid(key: impl Into<String>, reason: impl Into<String>) -> FddFileError {
    FddFileError::Invalid {
        key: key.into(),
        reason: reason.into(),
    }
}

impl FddDesign {
    pub fn to_file(&self) -> FddFile {
        let rows = |m: &DMatrix<f64>| -> Vec<Vec<f64>> {
            m.row_iter().map(|r| r.iter().copied().collect()).collect()
        };
        let (coordinates, output_modes, input_modes) = match self.coordinates() {
            Coordinates::Lanes => ("lanes", None, None),
            Coordinates::Modal {
                output_modes,
                input_modes,
            } => ("modal", Some(rows(output_modes)), Some(rows(input_modes))),
        };
        FddFile {
            version: FDD_FILE_VERSION,
            model_hash: self.model_hash().to_string(),
            window: self.window(),
            lanes: self.lanes(),
            zones: self.zones(),
            coordinates: coordinates.into(),
            output_offset: self.output_offset().to_vec(),
            input_offset: self.input_offset().to_vec(),
            output_modes,
            input_modes,
            generators: self
                .generators()
                .iter()
                .map(|g| GeneratorFile {
                    target: match g.target {
                        Target::Gauge => "gauge".into(),
                        Target::Bolt(_) => "bolt".into(),
                    },
                    zone: match g.target {
                        Target::Gauge => None,
                        Target::Bolt(i) => Some(i),
                    },
                    p: g.p.clone(),
                    h: g.h.clone(),
                    j1: g.indices.j1,
                    j2: g.indices.j2,
                    eps1: g.bounds.eps1,
                    eps2: g.bounds.eps2,
                    delta: g.delta,
                    centre: g.threshold.map(|t| t.centre),
                    limit: g.threshold.map(|t| t.limit),
                })
                .collect(),
        }
    }

    /// Validates a parsed design file.
    pub fn from_file(file: FddFile) -> Result<Self, FddFileError> {
        if file.version != FDD_FILE_VERSION {
            return Err(FddFileError::Version { got: file.version });
        }
        if file.model_hash.len() != 16 || !file.model_hash.chars().all(|c| c.is_ascii_hexdigit()) {
            return Err(invalid("model_hash", "must be 16 hex digits"));
        }
        let coordinates = match (
            file.coordinates.as_str(),
            file.output_modes,
            file.input_modes,
        ) {
            ("lanes", None, None) => Coordinates::Lanes,
            ("modal", Some(out), Some(inp)) => Coordinates::Modal {
                output_modes: basis("output_modes", &out, file.lanes)?,
                input_modes: basis("input_modes", &inp, file.zones)?,
            },
            ("lanes", ..) => {
                return Err(invalid(
                    "output_modes / input_modes",
                    "only with coordinates = \"modal\"",
                ));
            }
            ("modal", ..) => {
                return Err(invalid(
                    "output_modes / input_modes",
                    "both required with coordinates = \"modal\"",
                ));
            }
            (other, ..) => {
                return Err(invalid(
                    "coordinates",
                    format!("\"{other}\" is not \"lanes\" or \"modal\""),
                ));
            }
        };
        let generators = file
            .generators
            .into_iter()
            .enumerate()
            .map(|(g, f)| generator(g, f))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(FddDesign::new(
            file.window,
            file.lanes,
            file.zones,
            coordinates,
            file.output_offset,
            file.input_offset,
            generators,
            file.model_hash,
        )?)
    }
}

fn generator(g: usize, f: GeneratorFile) -> Result<Generator, FddFileError> {
    let key = |k: &str| format!("generators[{g}].{k}");
    let target = match (f.target.as_str(), f.zone) {
        ("gauge", None) => Target::Gauge,
        ("bolt", Some(i)) => Target::Bolt(i),
        ("gauge", Some(_)) => return Err(invalid(key("zone"), "a gauge generator has no zone")),
        ("bolt", None) => return Err(invalid(key("zone"), "required for a bolt generator")),
        (other, _) => {
            return Err(invalid(
                key("target"),
                format!("\"{other}\" is not \"gauge\" or \"bolt\""),
            ));
        }
    };
    for (k, v) in [
        ("j1", f.j1),
        ("j2", f.j2),
        ("eps1", f.eps1),
        ("eps2", f.eps2),
        ("delta", f.delta),
    ] {
        if !v.is_finite() {
            return Err(invalid(key(k), format!("must be finite, got {v}")));
        }
    }
    let norm = f.p.iter().map(|v| v * v).sum::<f64>().sqrt();
    if norm.is_finite() && (norm - 1.0).abs() > 1e-6 {
        return Err(invalid(
            key("p"),
            format!("must have unit length (‖p‖ = 1), has {norm}"),
        ));
    }
    let threshold = match (f.centre, f.limit) {
        (Some(centre), Some(limit)) => Some(Threshold { centre, limit }),
        (None, None) => None,
        _ => return Err(invalid(key("centre / limit"), "give both or neither")),
    };
    Ok(Generator {
        target,
        p: f.p,
        h: f.h,
        indices: Indices { j1: f.j1, j2: f.j2 },
        bounds: Bounds {
            eps1: f.eps1,
            eps2: f.eps2,
        },
        delta: f.delta,
        threshold,
    })
}

/// Rows → a basis with `rows` rows and orthonormal columns.
fn basis(key: &'static str, data: &[Vec<f64>], rows: usize) -> Result<DMatrix<f64>, FddFileError> {
    if data.len() != rows {
        return Err(invalid(
            key,
            format!("has {} rows, needs {rows}", data.len()),
        ));
    }
    let cols = data.first().map_or(0, Vec::len);
    if cols == 0 {
        return Err(invalid(key, "has no columns"));
    }
    if let Some(r) = data.iter().position(|r| r.len() != cols) {
        return Err(invalid(
            key,
            format!("row {r} has {} entries, row 0 has {cols}", data[r].len()),
        ));
    }
    if data.iter().flatten().any(|v| !v.is_finite()) {
        return Err(invalid(key, "has a non-finite entry"));
    }
    let m = DMatrix::from_fn(rows, cols, |r, c| data[r][c]);
    let error = (m.transpose() * &m - DMatrix::identity(cols, cols)).amax();
    if error > 1e-6 {
        return Err(invalid(
            key,
            format!("columns are not orthonormal (error {error:.2e})"),
        ));
    }
    Ok(m)
}
