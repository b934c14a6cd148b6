//! Reading the plant's TOML files (the plant config and the scenarios): raw serde structs that
//! refuse unknown keys, validated into typed values, with one error type that always names the
//! file and, for a failed check, the key path and the reason.

use std::path::Path;

use serde::de::DeserializeOwned;

/// Why a plant-side file was refused.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    #[error("{file}: cannot read: {source}")]
    Io {
        file: String,
        source: std::io::Error,
    },
    #[error("{file}: {reason}")]
    Parse { file: String, reason: String },
    #[error("{file}: {key}: {reason}")]
    Invalid {
        file: String,
        key: String,
        reason: String,
    },
}

/// A failed check: the key path and the reason.
pub(crate) type KeyReason = (String, String);

/// Reads `path` and hands its text to `parse` with the file's name for errors.
pub(crate) fn read<T>(
    path: &Path,
    parse: impl FnOnce(&str, &str) -> Result<T, FileError>,
) -> Result<T, FileError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| FileError::Io {
        file: file.clone(),
        source,
    })?;
    parse(&text, &file)
}

/// Deserialises `text` into the raw struct `R`, then validates it; `file` names it in errors.
pub(crate) fn parse<R: DeserializeOwned, T>(
    text: &str,
    file: &str,
    validate: impl FnOnce(R) -> Result<T, KeyReason>,
) -> Result<T, FileError> {
    let raw: R = toml::from_str(text).map_err(|e| FileError::Parse {
        file: file.to_string(),
        reason: e.to_string(),
    })?;
    validate(raw).map_err(|(key, reason)| FileError::Invalid {
        file: file.to_string(),
        key,
        reason,
    })
}
