//! `[historian.postgres]` configuration: the raw TOML table ([`RawPostgres`]) and the validated
//! [`PostgresConfig`] the historian's PostgreSQL replicator (src/historian/pg.rs) runs on. Keys
//! in errors are prefixed `historian.postgres.`.

use std::path::PathBuf;
use std::time::Duration;

use serde::Deserialize;

use crate::config::{FieldError, check};

/// The `[historian.postgres]` table as written; every key has a default.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawPostgres {
    /// Off unless set: a plant names its own server.
    pub enabled: bool,
    /// Host name, address, or a folder holding the server's Unix socket (starts with `/`).
    pub host: String,
    pub port: i64,
    pub user: String,
    pub dbname: String,
    /// The password is the first line of this file; empty = none (trust, peer or cert auth).
    pub password_file: String,
    /// Most rows of one table sent in one transaction.
    pub batch_rows: i64,
    /// How often SQLite is looked at for rows not yet sent, s.
    pub poll_s: f64,
    /// A connection attempt, or one batch's transaction, gives up after this, s.
    pub timeout_s: f64,
    /// Wait between connection attempts: doubling from min to max, s.
    pub reconnect_min_s: f64,
    pub reconnect_max_s: f64,
    /// `historian-server-unreachable` is raised once the server has been away this long, s.
    pub unreachable_alarm_s: f64,
}

impl Default for RawPostgres {
    fn default() -> Self {
        Self {
            enabled: false,
            host: "127.0.0.1".into(),
            port: 5432,
            user: "filmcd".into(),
            dbname: "filmcd".into(),
            password_file: String::new(),
            batch_rows: 256,
            poll_s: 1.0,
            timeout_s: 5.0,
            reconnect_min_s: 0.5,
            reconnect_max_s: 30.0,
            unreachable_alarm_s: 60.0,
        }
    }
}

/// Validated PostgreSQL settings. No secret is held here: the password is read from
/// `password_file` at each connection attempt, so a rotated password needs no restart.
#[derive(Debug, Clone, PartialEq)]
pub struct PostgresConfig {
    pub host: String,
    pub port: u16,
    pub user: String,
    pub dbname: String,
    pub password_file: Option<PathBuf>,
    pub batch_rows: usize,
    pub poll: Duration,
    pub timeout: Duration,
    pub reconnect_min: Duration,
    pub reconnect_max: Duration,
    pub unreachable_alarm: Duration,
}

fn name(key: &str, v: &str) -> Result<String, FieldError> {
    if v.is_empty() || v.len() > 63 || v.contains(char::is_whitespace) {
        return Err(FieldError::new(
            key,
            format!("must be 1–63 characters without spaces, got {v:?}"),
        ));
    }
    Ok(v.to_string())
}

/// Validates the raw table; `None` when the server option is off.
pub fn validate(raw: RawPostgres) -> Result<Option<PostgresConfig>, FieldError> {
    if !raw.enabled {
        return Ok(None);
    }
    let host = raw.host.trim();
    if host.is_empty() || host.contains(char::is_whitespace) {
        return Err(FieldError::new(
            "historian.postgres.host",
            format!(
                "must name the server's host or socket folder, got {:?}",
                raw.host
            ),
        ));
    }
    let port = check::int_in_range("historian.postgres.port", raw.port, 1, 65_535)? as u16;
    let user = name("historian.postgres.user", &raw.user)?;
    let dbname = name("historian.postgres.dbname", &raw.dbname)?;
    let batch = check::int_in_range("historian.postgres.batch_rows", raw.batch_rows, 1, 10_000)?;
    let poll = check::in_range("historian.postgres.poll_s", raw.poll_s, 0.01, 3600.0)?;
    let timeout = check::in_range("historian.postgres.timeout_s", raw.timeout_s, 0.1, 600.0)?;
    let min = check::in_range(
        "historian.postgres.reconnect_min_s",
        raw.reconnect_min_s,
        0.01,
        3600.0,
    )?;
    let max = check::in_range(
        "historian.postgres.reconnect_max_s",
        raw.reconnect_max_s,
        0.01,
        3600.0,
    )?;
    if max < min {
        return Err(FieldError::new(
            "historian.postgres.reconnect_max_s",
            format!("must be at least historian.postgres.reconnect_min_s ({min}), got {max}"),
        ));
    }
    let alarm = check::in_range(
        "historian.postgres.unreachable_alarm_s",
        raw.unreachable_alarm_s,
        0.0,
        86_400.0,
    )?;
    Ok(Some(PostgresConfig {
        host: host.to_string(),
        port,
        user,
        dbname,
        password_file: (!raw.password_file.is_empty()).then(|| PathBuf::from(raw.password_file)),
        batch_rows: batch as usize,
        poll: Duration::from_secs_f64(poll),
        timeout: Duration::from_secs_f64(timeout),
        reconnect_min: Duration::from_secs_f64(min),
        reconnect_max: Duration::from_secs_f64(max),
        unreachable_alarm: Duration::from_secs_f64(alarm),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn on() -> RawPostgres {
        RawPostgres {
            enabled: true,
            ..RawPostgres::default()
        }
    }

    #[test]
    fn off_by_default_and_on_with_enabled() {
        assert_eq!(validate(RawPostgres::default()).unwrap(), None);
        let c = validate(on()).unwrap().unwrap();
        assert_eq!((c.port, c.batch_rows, c.password_file), (5432, 256, None));
    }

    #[test]
    fn bad_values_are_refused_by_name() {
        let cases: [(RawPostgres, &str); 5] = [
            (
                RawPostgres {
                    host: " ".into(),
                    ..on()
                },
                "historian.postgres.host",
            ),
            (RawPostgres { port: 0, ..on() }, "historian.postgres.port"),
            (
                RawPostgres {
                    user: "a b".into(),
                    ..on()
                },
                "historian.postgres.user",
            ),
            (
                RawPostgres {
                    batch_rows: 0,
                    ..on()
                },
                "historian.postgres.batch_rows",
            ),
            (
                RawPostgres {
                    reconnect_min_s: 5.0,
                    reconnect_max_s: 1.0,
                    ..on()
                },
                "historian.postgres.reconnect_max_s",
            ),
        ];
        for (raw, key) in cases {
            assert_eq!(validate(raw).unwrap_err().key, key);
        }
    }
}
