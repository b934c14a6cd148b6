//! `[historian]` configuration: the raw TOML table ([`RawHistorian`]) and the validated
//! [`HistorianConfig`] the embedded historian (src/historian/) runs on.

use std::path::PathBuf;
use std::time::Duration;

use serde::Deserialize;

use crate::config::postgres::{PostgresConfig, RawPostgres};
use crate::config::{FieldError, check};

/// The `[historian]` table as written; every key has a default.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawHistorian {
    /// On when the table is there; `false` keeps no history with the table left in the file.
    pub enabled: bool,
    /// The line's SQLite database; its folder must exist. Relative paths are from the working
    /// directory.
    pub path: String,
    /// Rows waiting between the thread reading the topics and the thread writing SQLite; more
    /// are dropped, counted, and raise `historian-lagging`.
    pub queue_rows: i64,
    /// Traverses, alarms and audit records older than this are deleted.
    pub max_age_days: f64,
    /// When the rows take more than this, the oldest traverses are deleted until they fit.
    pub max_size_mb: f64,
    /// How often retention runs.
    pub retention_every_s: f64,
    /// Most rows one `history` page answers (profile pages are capped lower, see docs).
    pub page_rows: i64,
    /// `[historian.postgres]`: the same rows replicated to a PostgreSQL server.
    pub postgres: RawPostgres,
}

impl Default for RawHistorian {
    fn default() -> Self {
        Self {
            enabled: true,
            path: "/var/lib/filmcd/history.sqlite".into(),
            queue_rows: 64,
            max_age_days: 90.0,
            max_size_mb: 4096.0,
            retention_every_s: 60.0,
            page_rows: 500,
            postgres: RawPostgres::default(),
        }
    }
}

/// Validated historian settings.
#[derive(Debug, Clone, PartialEq)]
pub struct HistorianConfig {
    pub path: PathBuf,
    pub queue_rows: usize,
    pub max_age: Duration,
    pub max_size_bytes: u64,
    pub retention_every: Duration,
    pub page_rows: usize,
    /// Replication to PostgreSQL; `None` when off.
    pub postgres: Option<PostgresConfig>,
}

/// Validates the raw table; `None` when the historian is off.
pub fn validate(raw: RawHistorian) -> Result<Option<HistorianConfig>, FieldError> {
    if !raw.enabled {
        return Ok(None);
    }
    if raw.path.trim().is_empty() {
        return Err(FieldError::new(
            "historian.path",
            "must name the database file",
        ));
    }
    let queue_rows = check::int_in_range("historian.queue_rows", raw.queue_rows, 1, 65_536)?;
    let days = check::in_range("historian.max_age_days", raw.max_age_days, 0.001, 36_500.0)?;
    let mb = check::in_range(
        "historian.max_size_mb",
        raw.max_size_mb,
        1.0,
        16.0 * 1024.0 * 1024.0,
    )?;
    let every = check::in_range(
        "historian.retention_every_s",
        raw.retention_every_s,
        0.1,
        86_400.0,
    )?;
    let page_rows = check::int_in_range("historian.page_rows", raw.page_rows, 1, 10_000)?;
    let postgres = crate::config::postgres::validate(raw.postgres)?;
    Ok(Some(HistorianConfig {
        path: PathBuf::from(raw.path),
        queue_rows: queue_rows as usize,
        max_age: Duration::from_secs_f64(days * 86_400.0),
        max_size_bytes: (mb * 1024.0 * 1024.0) as u64,
        retention_every: Duration::from_secs_f64(every),
        page_rows: page_rows as usize,
        postgres,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn on() -> RawHistorian {
        RawHistorian::default()
    }

    #[test]
    fn the_table_turns_the_historian_on_and_enabled_false_off() {
        assert!(validate(on()).unwrap().is_some());
        let off = RawHistorian {
            enabled: false,
            ..on()
        };
        assert_eq!(validate(off).unwrap(), None);
    }

    #[test]
    fn a_nan_age_and_an_empty_path_are_refused_by_name() {
        let raw = RawHistorian {
            max_age_days: f64::NAN,
            ..on()
        };
        assert_eq!(validate(raw).unwrap_err().key, "historian.max_age_days");
        let raw = RawHistorian {
            path: " ".into(),
            ..on()
        };
        assert_eq!(validate(raw).unwrap_err().key, "historian.path");
        let raw = RawHistorian {
            queue_rows: 0,
            ..on()
        };
        assert_eq!(validate(raw).unwrap_err().key, "historian.queue_rows");
    }
}
