//! The plant config file (e.g. `runtime-config/plant-die-response.toml`): raw serde structs that
//! refuse unknown keys, then validation into typed config. Every error names the file, the key
//! path and the reason; NaN and infinities fail every check.
//!
//! `[can]` and `[gauge]` belong to the heater-node and gauge parts of the plant: they are kept
//! here as opaque tables for those parts to validate.

mod checks;
mod die_response;
mod first_principles;
mod raw;

use std::path::Path;

use crate::line::fp::{FirstPrinciplesLine, FpBuildError, FpParams};
use crate::line::{DieResponseLine, DieResponseParams, LineModel};
use raw::RawPlantConfig;

/// Why a plant config was refused.
pub type ConfigError = crate::file::FileError;

/// The validated plant config.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantConfig {
    pub line: LineConfig,
    pub time: TimeConfig,
    /// `[can]` as written, for the heater-node part to validate.
    pub can: toml::Table,
    /// `[gauge]` as written, for the gauge part to validate.
    pub gauge: toml::Table,
    /// `[line_plc]`: the line PLC's status message on the CAN hub; `None` when off.
    pub line_plc: Option<crate::line_plc::LinePlcConfig>,
}

/// `[time]`: how process time relates to wall time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeConfig {
    /// Process seconds per wall second (k× faster than real time).
    pub scale: f64,
}

/// `[line]`: which model, with its parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct LineConfig {
    pub model: LineModelConfig,
    /// Film speed at the gauge, m/s (for the gauge's MD position; delay_s is set separately).
    pub line_speed_m_s: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub enum LineModelConfig {
    DieResponse(DieResponseParams),
    FirstPrinciples {
        params: FpParams,
        lip_error_pct: f64,
        seed: u64,
    },
}

impl LineConfig {
    /// Build the configured line model at rest (the first-principles one tunes kg here).
    pub fn build(&self) -> Result<Box<dyn LineModel>, FpBuildError> {
        Ok(match &self.model {
            LineModelConfig::DieResponse(p) => Box::new(DieResponseLine::new(p.clone())),
            LineModelConfig::FirstPrinciples {
                params,
                lip_error_pct,
                seed,
            } => Box::new(FirstPrinciplesLine::new(
                params.clone(),
                *lip_error_pct,
                *seed,
            )?),
        })
    }
}

use crate::file::KeyReason;

impl PlantConfig {
    /// Read and validate a plant config file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        crate::file::read(path.as_ref(), Self::parse)
    }

    /// Parse and validate config text; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<Self, ConfigError> {
        crate::file::parse(text, file, validate)
    }
}

fn validate(raw: RawPlantConfig) -> Result<PlantConfig, KeyReason> {
    let scale = checks::positive("time.scale", raw.time.scale.unwrap_or(1.0))?;
    if scale > 1000.0 {
        return Err((
            "time.scale".into(),
            format!("must be at most 1000 (× real time), got {scale}"),
        ));
    }
    let line = die_response::validate_line(&raw.line)?;
    let line_plc = raw.line_plc.validate(scale)?;
    Ok(PlantConfig {
        line,
        time: TimeConfig { scale },
        can: raw.can,
        gauge: raw.gauge,
        line_plc,
    })
}
