//! The model file the runtime loads (`[control] model_file = "…"` in `line.toml`): the
//! controllers' model of thesis Eq. 5.1–5.2 with the spatial response of Eq. 4.2–4.4, the lane
//! map's non-linear zone → lane table, and how they were identified.
//!
//! Its sections use the runtime config's own key names (`[control.model]`, `[lanemap]`), so a
//! reader can compare it with `line.toml` line by line, and `[control.model]` is the very struct
//! `line.toml` uses ([`ModelSection`]). Every key is required; the runtime's loader checks that,
//! since the struct itself gives `line.toml` its defaults.

use serde::{Deserialize, Serialize};

pub use crate::control::ModelSection;
use crate::response::shape::Shape;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlSection {
    pub model: ModelSection,
}

/// `[lanemap]` of a model file: only the zone → lane table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaneMapSection {
    /// Centre lane of every zone (0-based, fractional, increasing).
    pub zone_centre_lanes: Vec<f64>,
}

/// One bump group's own estimates (kept so a reader can judge the spread).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BumpGroupMeta {
    pub zones: Vec<usize>,
    pub step_pct: f64,
    pub gain: f64,
    pub sigma2: f64,
    pub alpha: f64,
    pub delay: usize,
    /// RMS of the shape fit residual, % of mean thickness.
    pub residual_rms_pct: f64,
}

/// `[ident]`: how the model was obtained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IdentSection {
    /// "bump".
    pub method: String,
    /// Zones N and lanes M of the line the experiment ran on (checked against `[line]`).
    pub zones: usize,
    pub lanes: usize,
    /// Traverses recorded per group: baseline before the step and response after it.
    pub baseline_traverses: usize,
    pub response_traverses: usize,
    /// The Gaussian of Eq. 4.2 the controllers use (peak gain, σ²).
    pub shape: Shape,
    /// The four-parameter industrial shape, when it was fitted as well.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub industrial_shape: Option<Shape>,
    /// Measured (zone, centre lane) pairs the alignment was fitted to.
    pub measured_centres: Vec<(usize, f64)>,
    pub groups: Vec<BumpGroupMeta>,
}

/// A whole model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlModelFile {
    pub control: ControlSection,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lanemap: Option<LaneMapSection>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ident: Option<IdentSection>,
}
