//! The controllers' model file as `filmcd ident bump` writes it: parsed with every key of
//! `[control.model]` required. Shared by `control.model_file` (`model_file`) and a recipe's
//! `model_file` (`recipe`).

use std::path::Path;

use filmcd_core::control::ModelSection;
use filmcd_core::model::ControlModelFile;

use super::{ConfigError, parse_toml};

/// Parses a controllers' model file (`filmcd ident bump --out …`); `file` names it in errors.
/// Its values are validated with the line that names it (`RuntimeConfig::from_toml`).
pub fn parse_control_model(file: &Path, text: &str) -> Result<ControlModelFile, ConfigError> {
    let m: ControlModelFile = parse_toml(file, text)?;
    require_every_model_key(file, text)?;
    Ok(m)
}

/// `[control.model]` takes defaults in `line.toml`; in a model file every key must be written.
/// The key names come from the struct itself, so there is no second list of them.
fn require_every_model_key(file: &Path, text: &str) -> Result<(), ConfigError> {
    let table: toml::Table = text.parse().unwrap_or_default();
    let written = table
        .get("control")
        .and_then(|c| c.get("model"))
        .and_then(|m| m.as_table());
    let keys = toml::Table::try_from(ModelSection::default()).unwrap_or_default();
    match keys
        .keys()
        .find(|k| !written.is_some_and(|w| w.contains_key(k.as_str())))
    {
        Some(k) => Err(ConfigError {
            file: file.to_path_buf(),
            key: format!("control.model.{k}"),
            reason: "missing: a model file must set every key of [control.model]".into(),
        }),
        None => Ok(()),
    }
}
