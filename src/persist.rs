//! Operator state kept across restarts: zone modes, manual setpoints, the chosen controller,
//! the last sent setpoints, the alarms nobody has acknowledged yet and the shelved alarms.
//!
//! The file is replaced atomically (write a temporary file in the same directory, fsync it,
//! rename it over the old one, fsync the directory), so a crash at any point leaves either the
//! old state or the new one, never a mixture. A leftover temporary file is ignored by [`load`].

use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::shm::MAX_ZONES;
use filmcd_core::control::ControllerKind;
use filmcd_core::zone::ZoneMode;

/// Version of the file layout; a file of another version is refused, not guessed at.
pub const FORMAT: u32 = 1;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PersistedAlarm {
    pub name: String,
    /// 1-based, as operators name zones; absent for line-wide alarms.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zone: Option<u32>,
    pub first_raised_cycle: u64,
    /// UTC, ms since the Unix epoch.
    pub first_raised_unix_ms: u64,
}

/// A shelve an operator made; it still expires at its time after a restart.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PersistedShelve {
    pub name: String,
    /// 1-based; absent for line-wide alarms.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zone: Option<u32>,
    pub until_unix_ms: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PersistedState {
    pub format: u32,
    pub line_id: String,
    /// Indexed by 0-based zone.
    pub zone_modes: Vec<ZoneMode>,
    pub manual_pct: Vec<f64>,
    pub controller: ControllerKind,
    pub sent_pct: Vec<f64>,
    pub unacknowledged_alarms: Vec<PersistedAlarm>,
    /// Absent in files written before shelving existed.
    #[serde(default)]
    pub shelved_alarms: Vec<PersistedShelve>,
}

#[derive(Debug, thiserror::Error)]
pub enum PersistError {
    #[error("{}: cannot read: {source}", file.display())]
    Read {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: corrupt state file: {reason}", file.display())]
    Corrupt { file: PathBuf, reason: String },
    #[error("{}: cannot write: {source}", file.display())]
    Write {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: state is for line {found_line:?} with {found_zones} zones, not {line:?} with {zones}", file.display())]
    Mismatch {
        file: PathBuf,
        line: String,
        zones: usize,
        found_line: String,
        found_zones: usize,
    },
}

impl PersistedState {
    pub fn zones(&self) -> usize {
        self.zone_modes.len()
    }

    /// Checks the values a runtime would apply; `Err` holds the reason.
    pub fn check(&self) -> Result<(), String> {
        if self.format != FORMAT {
            return Err(format!(
                "format {} is not the supported {FORMAT}",
                self.format
            ));
        }
        let n = self.zone_modes.len();
        if n == 0 || n > MAX_ZONES {
            return Err(format!(
                "zone_modes: must hold 1–{MAX_ZONES} zones, got {n}"
            ));
        }
        for (key, v) in [
            ("manual_pct", &self.manual_pct),
            ("sent_pct", &self.sent_pct),
        ] {
            if v.len() != n {
                return Err(format!(
                    "{key}: must hold {n} zones like zone_modes, got {}",
                    v.len()
                ));
            }
            if let Some((i, x)) = v
                .iter()
                .enumerate()
                .find(|(_, x)| !(x.is_finite() && (0.0..=100.0).contains(*x)))
            {
                return Err(format!("{key}[{i}]: must be between 0 and 100, got {x}"));
            }
        }
        Ok(())
    }

    /// Refuses a file written for another line or zone count.
    pub fn fits(&self, file: &Path, line_id: &str, zones: usize) -> Result<(), PersistError> {
        if self.line_id == line_id && self.zones() == zones {
            Ok(())
        } else {
            Err(PersistError::Mismatch {
                file: file.to_path_buf(),
                line: line_id.into(),
                zones,
                found_line: self.line_id.clone(),
                found_zones: self.zones(),
            })
        }
    }
}

/// Reads the state; a missing file is `Ok(None)` (first start), anything unusable an error.
pub fn load(path: &Path) -> Result<Option<PersistedState>, PersistError> {
    let bytes = match fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => {
            return Err(PersistError::Read {
                file: path.into(),
                source,
            });
        }
    };
    let corrupt = |reason: String| PersistError::Corrupt {
        file: path.into(),
        reason,
    };
    let state: PersistedState =
        serde_json::from_slice(&bytes).map_err(|e| corrupt(e.to_string()))?;
    state.check().map_err(corrupt)?;
    Ok(Some(state))
}

/// Name of the temporary file `save` writes before the rename.
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp"))
}

/// Replaces the file atomically with `state`.
pub fn save(path: &Path, state: &PersistedState) -> Result<(), PersistError> {
    let werr = |source| PersistError::Write {
        file: path.into(),
        source,
    };
    let text = serde_json::to_vec_pretty(state)
        .map_err(|e| werr(std::io::Error::new(std::io::ErrorKind::InvalidData, e)))?;
    let tmp = temp_path(path);
    let mut f = File::create(&tmp).map_err(werr)?;
    f.write_all(&text).map_err(werr)?;
    f.write_all(b"\n").map_err(werr)?;
    f.sync_all().map_err(werr)?;
    drop(f);
    fs::rename(&tmp, path).map_err(werr)?;
    // The rename is durable only once the directory entry is on disk.
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    File::open(dir).and_then(|d| d.sync_all()).map_err(werr)?;
    Ok(())
}
