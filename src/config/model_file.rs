//! `[control] model_file`: an identified model (written by `filmcd ident bump`) that replaces
//! `[control.model]` and `[lanemap] zone_centre_lanes`. One definition per key: a key the model
//! file sets must not be written in `line.toml` too. Errors in values that came from the model
//! file name the model file and its key.

use std::path::{Path, PathBuf};

use filmcd_core::model::{IdentifiedModel, StateSpaceFile};

use super::control_model::parse_control_model;
use super::raw::RawRuntime;
use super::{ConfigError, FieldError, parse_toml};

/// Where the model keys came from.
pub(super) struct ModelSource {
    file: PathBuf,
    sets_lanemap: bool,
}

/// Reads the model file named by `control.model_file` (if any) into `raw`.
pub(super) fn apply(
    path: &Path,
    text: &str,
    raw: &mut RawRuntime,
) -> Result<Option<ModelSource>, ConfigError> {
    let Some(name) = raw.control.model_file.clone() else {
        return Ok(None);
    };
    if name.trim().is_empty() {
        return Err(FieldError::new(
            "control.model_file",
            "must name a file; leave the key out to use [control.model] of this file",
        )
        .in_file(path));
    }
    let file = if Path::new(&name).is_absolute() {
        PathBuf::from(&name)
    } else {
        path.parent().unwrap_or(Path::new(".")).join(&name)
    };
    let model_text = std::fs::read_to_string(&file).map_err(|e| {
        FieldError::new(
            "control.model_file",
            format!("cannot read {}: {e}", file.display()),
        )
        .in_file(path)
    })?;
    let m = parse_control_model(&file, &model_text)?;

    let table: toml::Table = text.parse().unwrap_or_default();
    let section = |s: &str| table.get(s).and_then(|v| v.as_table());
    let twice = |key: &str| {
        FieldError::new(
            key,
            format!(
                "is set by control.model_file ({}); remove it here",
                file.display()
            ),
        )
        .in_file(path)
    };
    if section("control").is_some_and(|c| c.contains_key("model")) {
        return Err(twice("control.model"));
    }
    if m.lanemap.is_some()
        && section("lanemap").is_some_and(|l| l.contains_key("zone_centre_lanes"))
    {
        return Err(twice("lanemap.zone_centre_lanes"));
    }
    if let Some(id) = &m.ident {
        let (zones, lanes) = (raw.line.zones, raw.line.lanes);
        if id.zones as i64 != zones || id.lanes as i64 != lanes {
            return Err(ConfigError {
                file: file.clone(),
                key: "ident.zones".into(),
                reason: format!(
                    "the model was identified on {} zones × {} lanes, but line.zones/line.lanes are {zones} × {lanes}",
                    id.zones, id.lanes
                ),
            });
        }
    }

    raw.control.model = m.control.model;
    let sets_lanemap = m.lanemap.is_some();
    if let Some(lm) = m.lanemap {
        raw.lanemap.zone_centre_lanes = Some(lm.zone_centre_lanes);
    }
    Ok(Some(ModelSource { file, sets_lanemap }))
}

/// A validation error, in the model file when its key came from there.
pub(super) fn attribute(e: FieldError, path: &Path, source: Option<&ModelSource>) -> ConfigError {
    match source {
        Some(m)
            if e.key.starts_with("control.model.")
                || (m.sets_lanemap && e.key.starts_with("lanemap.zone_centre_lanes")) =>
        {
            e.in_file(&m.file)
        }
        _ => e.in_file(path),
    }
}

/// Loads a state-space model file (`filmcd ident n4sid --out …`): the one loader for it. Errors
/// name the file and the key (syntax) or say what the validation refused (shapes, finite
/// entries, stability, the modal form against the full model).
pub fn load_state_space(file: &Path) -> Result<IdentifiedModel, ConfigError> {
    let text = std::fs::read_to_string(file).map_err(|e| ConfigError {
        file: file.to_path_buf(),
        key: String::new(),
        reason: format!("cannot read: {e}"),
    })?;
    parse_state_space(file, &text)
}

/// As [`load_state_space`] on the file's text; `file` names it in errors.
pub fn parse_state_space(file: &Path, text: &str) -> Result<IdentifiedModel, ConfigError> {
    let raw: StateSpaceFile = parse_toml(file, text)?;
    IdentifiedModel::from_file(raw).map_err(|e| {
        let text = e.to_string();
        // Model errors read "model.a: …" or "modal.gains: …": the key is the part before ": ".
        let (key, reason) = match text.split_once(": ") {
            Some((k, r)) if !k.contains(' ') => (k.to_owned(), r.to_owned()),
            _ => (String::new(), text),
        };
        ConfigError {
            file: file.to_path_buf(),
            key,
            reason,
        }
    })
}
