//! `[fdd]`: the runtime's fault monitor (docs/fdd.md): the design file it runs and what a zone
//! fault does. Without `design_file` the runtime runs no monitor.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use filmcd_core::fdd::alignment::AlignmentLimits;
use filmcd_core::fdd::picketing::PicketingLimits;
use filmcd_core::fdd::{FddDesign, FddFile};
use serde::Deserialize;

use super::{ConfigError, FieldError, parse_toml};

/// What an `actuator-fault` does besides the alarm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FaultResponse {
    /// Alarm only: the controller keeps driving the zone.
    #[default]
    Alarm,
    /// Exclude the zone from control (zone state `excluded`, held at its last good value) until
    /// an operator puts it back in auto.
    Exclude,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawFdd {
    #[serde(default)]
    pub design_file: Option<String>,
    #[serde(default = "d_response")]
    pub response: String,
    #[serde(default = "d_settle_traverses")]
    pub settle_traverses: u64,
    #[serde(default = "d_picketing_amplitude_pct")]
    pub picketing_amplitude_pct: f64,
    #[serde(default = "d_picketing_min_zones")]
    pub picketing_min_zones: usize,
    #[serde(default)]
    pub misalignment: bool,
    #[serde(default = "d_misalignment_lanes")]
    pub misalignment_lanes: f64,
    #[serde(default = "d_misalignment_z")]
    pub misalignment_z: f64,
    #[serde(default = "d_misalignment_memory_traverses")]
    pub misalignment_memory_traverses: f64,
}

fn d_response() -> String {
    "alarm".into()
}

fn d_settle_traverses() -> u64 {
    20
}

fn d_picketing_amplitude_pct() -> f64 {
    2.0
}

fn d_picketing_min_zones() -> usize {
    4
}

fn d_misalignment_lanes() -> f64 {
    1.0
}

fn d_misalignment_z() -> f64 {
    1.0
}

fn d_misalignment_memory_traverses() -> f64 {
    200.0
}

/// A line.toml without `[fdd]` reads as the section with every key left out (the derived
/// `Default` would leave `response` empty, which no file can say).
impl Default for RawFdd {
    fn default() -> Self {
        Self {
            design_file: None,
            response: d_response(),
            settle_traverses: d_settle_traverses(),
            picketing_amplitude_pct: d_picketing_amplitude_pct(),
            picketing_min_zones: d_picketing_min_zones(),
            misalignment: false,
            misalignment_lanes: d_misalignment_lanes(),
            misalignment_z: d_misalignment_z(),
            misalignment_memory_traverses: d_misalignment_memory_traverses(),
        }
    }
}

/// The validated section: the design already loaded and checked against the line.
#[derive(Debug, Clone)]
pub struct FddConfig {
    pub design_file: Option<PathBuf>,
    pub design: Option<Arc<FddDesign>>,
    pub response: FaultResponse,
    /// Traverses after the loop closes (from start-up, open loop or a line stop) during which
    /// the fault alarms are suppressed: the closed-loop start transient.
    pub settle_traverses: u64,
    /// The picketing detector on the controller's setpoints (runs with or without a design).
    pub picketing: PicketingLimits,
    /// The zone-map alignment estimate's alarm limits (with or without a design), when on.
    pub alignment: Option<AlignmentLimits>,
}

impl PartialEq for FddConfig {
    fn eq(&self, o: &Self) -> bool {
        self.design_file == o.design_file
            && self.response == o.response
            && self.settle_traverses == o.settle_traverses
            && self.picketing == o.picketing
            && self.alignment == o.alignment
    }
}

impl Default for FddConfig {
    /// What a line.toml without `[fdd]` means.
    fn default() -> Self {
        let raw = RawFdd::default();
        Self {
            design_file: None,
            design: None,
            response: FaultResponse::Alarm,
            settle_traverses: raw.settle_traverses,
            picketing: PicketingLimits {
                amplitude_pct: raw.picketing_amplitude_pct,
                min_zones: raw.picketing_min_zones,
            },
            alignment: None,
        }
    }
}

/// Validates `[fdd]`; the design file is read relative to the config file's folder and must be
/// for this line's lanes and zones. Errors in the design file name that file and its key.
pub(super) fn validate(
    raw: RawFdd,
    config: &Path,
    zones: usize,
    lanes: usize,
) -> Result<FddConfig, ConfigError> {
    let response = match raw.response.as_str() {
        "alarm" => FaultResponse::Alarm,
        "exclude" => FaultResponse::Exclude,
        other => {
            return Err(FieldError::new(
                "fdd.response",
                format!("must be \"alarm\" or \"exclude\", got {other:?}"),
            )
            .in_file(config));
        }
    };
    let a = raw.picketing_amplitude_pct;
    if !(a.is_finite() && a > 0.0 && a <= 100.0) {
        return Err(FieldError::new(
            "fdd.picketing_amplitude_pct",
            format!("must be in (0, 100] %, got {a}"),
        )
        .in_file(config));
    }
    if raw.picketing_min_zones < 3 {
        return Err(FieldError::new(
            "fdd.picketing_min_zones",
            format!(
                "must be at least 3 (a bow or a step already alternates over two), got {}",
                raw.picketing_min_zones
            ),
        )
        .in_file(config));
    }
    let picketing = PicketingLimits {
        amplitude_pct: a,
        min_zones: raw.picketing_min_zones,
    };
    for (key, v, ok, what) in [
        (
            "fdd.misalignment_lanes",
            raw.misalignment_lanes,
            raw.misalignment_lanes > 0.0,
            "a positive number of lanes",
        ),
        (
            "fdd.misalignment_z",
            raw.misalignment_z,
            raw.misalignment_z > 0.0,
            "a positive number of standard errors",
        ),
        (
            "fdd.misalignment_memory_traverses",
            raw.misalignment_memory_traverses,
            raw.misalignment_memory_traverses >= 1.0,
            "at least 1 traverse",
        ),
    ] {
        if !(v.is_finite() && ok) {
            return Err(FieldError::new(key, format!("must be {what}, got {v}")).in_file(config));
        }
    }
    let alignment = raw.misalignment.then(|| alignment_limits(&raw));
    let Some(name) = raw.design_file else {
        return Ok(FddConfig {
            design_file: None,
            design: None,
            response,
            settle_traverses: raw.settle_traverses,
            picketing,
            alignment,
        });
    };
    if name.trim().is_empty() {
        return Err(FieldError::new(
            "fdd.design_file",
            "must name a file; leave the key out for no fault monitor",
        )
        .in_file(config));
    }
    let file = if Path::new(&name).is_absolute() {
        PathBuf::from(&name)
    } else {
        config.parent().unwrap_or(Path::new(".")).join(&name)
    };
    let design = load_design(&file)?;
    if design.lanes() != lanes || design.zones() != zones {
        return Err(ConfigError {
            file: file.clone(),
            key: "lanes".into(),
            reason: format!(
                "the design is for {} lanes × {} zones, but line.lanes/line.zones are {lanes} × {zones}",
                design.lanes(),
                design.zones()
            ),
        });
    }
    if design.generators().iter().any(|g| g.threshold.is_none()) {
        return Err(ConfigError {
            file: file.clone(),
            key: "generators.centre".into(),
            reason: "every generator needs a threshold: design with `filmcd fdd design --record` \
                     on a fault-free recording"
                .into(),
        });
    }
    Ok(FddConfig {
        design_file: Some(file),
        design: Some(Arc::new(design)),
        response,
        settle_traverses: raw.settle_traverses,
        picketing,
        alignment,
    })
}

/// λ from the memory: a sum of λʲ over j has 1 / (1 − λ) terms.
fn alignment_limits(raw: &RawFdd) -> AlignmentLimits {
    AlignmentLimits {
        max_shift_lanes: raw.misalignment_lanes,
        min_z: raw.misalignment_z,
        forgetting: 1.0 - 1.0 / raw.misalignment_memory_traverses,
    }
}

/// Reads and validates a design file (`filmcd fdd design --out`): the one loader for it.
pub fn load_design(file: &Path) -> Result<FddDesign, ConfigError> {
    let text = std::fs::read_to_string(file).map_err(|e| ConfigError {
        file: file.to_path_buf(),
        key: String::new(),
        reason: format!("cannot read: {e}"),
    })?;
    parse_design(file, &text)
}

/// As [`load_design`] on the file's text; `file` names it in errors.
pub fn parse_design(file: &Path, text: &str) -> Result<FddDesign, ConfigError> {
    let raw: FddFile = parse_toml(file, text)?;
    FddDesign::from_file(raw).map_err(|e| {
        let (key, reason) = match e {
            filmcd_core::fdd::FddFileError::Invalid { key, reason } => (key, reason),
            other => ("version".into(), other.to_string()),
        };
        ConfigError {
            file: file.to_path_buf(),
            key,
            reason,
        }
    })
}
