//! `[control.observer]`: the observer-based controller's design file (`filmcd design observer
//! --out …`). Without `design_file` the runtime takes the steady-state Kalman gain of the line's
//! model and `control.imc.filter_beta` as β (docs/observer.md).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use filmcd_core::control::ControlModel;
use filmcd_core::control::observer::{ObserverFile, ObserverFileError};
use serde::Deserialize;

use super::{ConfigError, FieldError, parse_toml};

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawObserver {
    #[serde(default)]
    pub design_file: Option<String>,
}

/// The validated section: the file read and checked against the line's model (the checks
/// that need the realised modes run when the controller is built, `runtime::observer`).
#[derive(Debug, Clone, Default)]
pub struct ObserverConfig {
    pub design_file: Option<PathBuf>,
    pub design: Option<Arc<ObserverFile>>,
}

impl PartialEq for ObserverConfig {
    fn eq(&self, o: &Self) -> bool {
        self.design_file == o.design_file
    }
}

pub(super) fn validate(
    raw: RawObserver,
    config: &Path,
    model: &ControlModel,
) -> Result<ObserverConfig, ConfigError> {
    let Some(name) = raw.design_file else {
        return Ok(ObserverConfig::default());
    };
    if name.trim().is_empty() {
        return Err(FieldError::new(
            "control.observer.design_file",
            "must name a file; leave the key out for the Kalman gain of the line's model",
        )
        .in_file(config));
    }
    let file = if Path::new(&name).is_absolute() {
        PathBuf::from(&name)
    } else {
        config.parent().unwrap_or(Path::new(".")).join(&name)
    };
    if !file.is_file() {
        return Err(FieldError::new(
            "control.observer.design_file",
            format!("{} is not a readable file", file.display()),
        )
        .in_file(config));
    }
    let design = load_design(&file, model)?;
    Ok(ObserverConfig {
        design_file: Some(file),
        design: Some(Arc::new(design)),
    })
}

/// Reads an observer file and checks it against `model`: the one loader for it. Errors name
/// the file and its key.
pub fn load_design(file: &Path, model: &ControlModel) -> Result<ObserverFile, ConfigError> {
    let text = std::fs::read_to_string(file).map_err(|e| ConfigError {
        file: file.to_path_buf(),
        key: String::new(),
        reason: format!("cannot read: {e}"),
    })?;
    let design: ObserverFile = parse_toml(file, &text)?;
    design.check(model).map_err(|e| in_file(file, e))?;
    Ok(design)
}

/// An observer file's error as a config error naming the file.
pub fn in_file(file: &Path, e: ObserverFileError) -> ConfigError {
    let (key, reason) = match e {
        ObserverFileError::Invalid { key, reason } => (key, reason),
        ObserverFileError::Version { got } => (
            "version".into(),
            format!(
                "{got} is not a version this build reads ({})",
                filmcd_core::control::observer::OBSERVER_FILE_VERSION
            ),
        ),
    };
    ConfigError {
        file: file.to_path_buf(),
        key,
        reason,
    }
}
