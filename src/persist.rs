//! Operator state kept across restarts: zone modes, manual setpoints, the chosen controller,
//! the last sent setpoints, the alarms nobody has acknowledged yet and the shelved alarms.
//!
//! The file is replaced atomically (write a temporary file in the same directory, fsync it,
//! rename it over the old one, fsync the directory), so a crash at any point leaves either the
//! old state or the new one, never a mixture. A leftover temporary file is ignored by [`load`].
//! The file replaced is kept as `<name>.prev`, the last good copy.
//!
//! At start, [`recover`] never fails: a file that cannot be read, is corrupt or belongs to
//! another line is set aside (renamed `<name>.corrupt-<UTC>`) and the previous copy is used
//! (and written back as the current file), or, when that is unusable too, nothing — the
//! runtime then starts from safe defaults. A bad file must not stop `filmcd run`: under
//! systemd's `Restart=on-failure` that would be a restart loop.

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
    /// The recipe loaded (docs/operations.md); absent when none is, and in files written before
    /// recipes existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recipe: Option<String>,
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
    parse(path, &bytes).map(Some)
}

/// Parses and checks a state file's bytes; `path` names it in the error. Anything but a state
/// this runtime would apply is [`PersistError::Corrupt`].
pub fn parse(path: &Path, bytes: &[u8]) -> Result<PersistedState, PersistError> {
    let corrupt = |reason: String| PersistError::Corrupt {
        file: path.into(),
        reason,
    };
    let state: PersistedState =
        serde_json::from_slice(bytes).map_err(|e| corrupt(e.to_string()))?;
    state.check().map_err(corrupt)?;
    Ok(state)
}

/// Name of the temporary file `save` writes before the rename.
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp"))
}

/// The last good copy `save` keeps beside the file.
pub fn prev_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!("{name}.prev"))
}

/// Replaces the file atomically with `state`, keeping the file it replaces as [`prev_path`].
/// A crash between the two renames leaves no current file but the previous one, which
/// [`recover`] takes.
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
    // Only a file that loads is kept as the last good copy: a corrupt one is not worth it.
    if matches!(load(path), Ok(Some(_))) {
        fs::rename(path, prev_path(path)).map_err(werr)?;
    }
    fs::rename(&tmp, path).map_err(werr)?;
    // The rename is durable only once the directory entry is on disk.
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    File::open(dir).and_then(|d| d.sync_all()).map_err(werr)?;
    Ok(())
}

/// What [`recover`] found.
#[derive(Debug, Clone, PartialEq)]
pub enum Recovered {
    /// No state file: a first start.
    Nothing,
    /// The state file, as saved.
    Current(PersistedState),
    /// The state file was unusable; the previous copy is used (and is the current file now).
    Previous {
        state: PersistedState,
        /// Where the unusable file went (`None`: it was missing, or could not be moved).
        set_aside: Option<PathBuf>,
        reason: String,
    },
    /// Neither file was usable: start from safe defaults.
    Lost {
        set_aside: Vec<PathBuf>,
        reason: String,
    },
}

/// The state to start with, for line `line_id` with `zones` zones; `now_unix_s` names the
/// files set aside. Never fails; see the module docs.
pub fn recover(path: &Path, line_id: &str, zones: usize, now_unix_s: u64) -> Recovered {
    let usable = |p: &Path| -> Result<Option<PersistedState>, PersistError> {
        let s = load(p)?;
        if let Some(s) = &s {
            s.fits(p, line_id, zones)?;
        }
        Ok(s)
    };
    let reason = match usable(path) {
        Ok(Some(s)) => return Recovered::Current(s),
        Ok(None) => None,
        Err(e) => Some(e.to_string()),
    };
    let mut set_aside = Vec::new();
    if reason.is_some() {
        set_aside.extend(put_aside(path, now_unix_s));
    }
    let prev = prev_path(path);
    match (usable(&prev), reason) {
        (Ok(None), None) => Recovered::Nothing,
        (Ok(Some(state)), reason) => {
            let reason = reason.unwrap_or_else(|| "missing (a write was cut short)".into());
            // The previous copy becomes the current file, so every reader sees the same state.
            if let Err(e) = save(path, &state) {
                tracing::error!(error = %e, "cannot write the previous state back");
            }
            Recovered::Previous {
                state,
                set_aside: set_aside.pop(),
                reason,
            }
        }
        (Ok(None), Some(reason)) => Recovered::Lost { set_aside, reason },
        (Err(e), reason) => {
            set_aside.extend(put_aside(&prev, now_unix_s));
            let reason = match reason {
                Some(r) => format!("{r}; previous copy: {e}"),
                None => format!("missing; previous copy: {e}"),
            };
            Recovered::Lost { set_aside, reason }
        }
    }
}

/// Renames an unusable file `<name>.corrupt-<UTC>`; `None` if it cannot be moved.
fn put_aside(path: &Path, now_unix_s: u64) -> Option<PathBuf> {
    let name = path.file_name()?.to_string_lossy().into_owned();
    let to = path.with_file_name(format!("{name}.corrupt-{}", utc_stamp(now_unix_s)));
    match fs::rename(path, &to) {
        Ok(()) => Some(to),
        Err(e) => {
            tracing::error!(file = %path.display(), error = %e, "cannot set the unusable state file aside");
            None
        }
    }
}

/// `YYYYMMDDTHHMMSSZ` of a Unix time (proleptic Gregorian, UTC).
pub fn utc_stamp(unix_s: u64) -> String {
    let (days, secs) = (unix_s / 86_400, unix_s % 86_400);
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        secs / 3600,
        secs / 60 % 60,
        secs % 60
    )
}

#[cfg(test)]
mod tests {
    #[test]
    fn utc_stamp_names_the_calendar_time() {
        assert_eq!(super::utc_stamp(0), "19700101T000000Z");
        assert_eq!(super::utc_stamp(1_700_000_000), "20231114T221320Z");
        assert_eq!(super::utc_stamp(951_782_400), "20000229T000000Z");
    }
}
