//! The database file: opening it (WAL, the durability settings), the schema and its migrations.
//!
//! The schema version is SQLite's `user_version`. [`MIGRATIONS`]`[i]` takes a database from
//! version `i` to `i + 1`, each in one transaction with the version bump, so a crash during a
//! migration leaves the old version whole. A file of a newer version is refused, never written.

use std::path::Path;

use rusqlite::Connection;

use super::HistorianError;

/// Version 1: runs, traverses, the alarm journal and the audit trail (docs/historian.md).
const V1: &str = "
CREATE TABLE run (
    run_id INTEGER PRIMARY KEY,
    line_id TEXT NOT NULL,
    software TEXT NOT NULL
);
CREATE TABLE traverse (
    id INTEGER PRIMARY KEY,
    run_id INTEGER NOT NULL REFERENCES run(run_id),
    seq INTEGER NOT NULL,
    utc_ns INTEGER NOT NULL,
    cycle INTEGER NOT NULL,
    traverse_id INTEGER NOT NULL,
    direction INTEGER NOT NULL,
    valid INTEGER NOT NULL,
    lanes INTEGER NOT NULL,
    zones INTEGER NOT NULL,
    left_edge_mm REAL NOT NULL,
    right_edge_mm REAL NOT NULL,
    mean_um REAL NOT NULL,
    raw_2sigma_pct REAL NOT NULL,
    filtered_2sigma_pct REAL NOT NULL,
    range_pct REAL NOT NULL,
    block_traverses INTEGER NOT NULL,
    total_2sigma_pct REAL NOT NULL,
    md_2sigma_pct REAL NOT NULL,
    cd_2sigma_pct REAL NOT NULL,
    residual_2sigma_pct REAL NOT NULL,
    alarm_bits INTEGER NOT NULL,
    controller TEXT,
    controller_steps INTEGER,
    controller_held INTEGER,
    writer_holding INTEGER,
    lane_pct BLOB NOT NULL,
    lane_valid BLOB NOT NULL,
    zone_pct BLOB NOT NULL,
    target_pct BLOB,
    sent_pct BLOB,
    applied_pct BLOB,
    manual_pct BLOB,
    zone_mode BLOB,
    zone_state BLOB,
    UNIQUE (run_id, seq)
);
CREATE INDEX traverse_utc ON traverse (utc_ns);
CREATE TABLE alarm (
    id INTEGER PRIMARY KEY,
    run_id INTEGER NOT NULL REFERENCES run(run_id),
    utc_ns INTEGER NOT NULL,
    cycle INTEGER NOT NULL,
    name TEXT NOT NULL,
    priority TEXT NOT NULL,
    zone INTEGER,
    from_state TEXT NOT NULL,
    to_state TEXT NOT NULL,
    cause TEXT NOT NULL,
    peer_uid INTEGER
);
CREATE INDEX alarm_utc ON alarm (utc_ns);
CREATE TABLE audit (
    id INTEGER PRIMARY KEY,
    run_id INTEGER NOT NULL REFERENCES run(run_id),
    utc_ns INTEGER NOT NULL,
    who TEXT NOT NULL,
    role TEXT NOT NULL,
    change TEXT NOT NULL,
    what TEXT NOT NULL,
    old TEXT NOT NULL,
    new TEXT NOT NULL,
    outcome TEXT NOT NULL
);
CREATE INDEX audit_utc ON audit (utc_ns);
";

/// Every migration in order; the schema version is their count.
pub const MIGRATIONS: &[&str] = &[V1];

pub const VERSION: i64 = MIGRATIONS.len() as i64;

/// Opens (creating if needed) the writer's connection and brings the schema up to date.
///
/// WAL with `synchronous = NORMAL`: a commit is in the WAL file before `COMMIT` returns, so a
/// killed process loses nothing committed and the file stays whole; only a power loss may lose
/// the last commits (never corrupting the file). `auto_vacuum = INCREMENTAL` lets retention
/// give pages back without a full VACUUM.
pub fn open_writer(path: &Path) -> Result<Connection, HistorianError> {
    let err = |e: rusqlite::Error| HistorianError::db(path, e);
    let mut c = Connection::open(path).map_err(err)?;
    c.busy_timeout(std::time::Duration::from_secs(2))
        .map_err(err)?;
    // auto_vacuum takes effect only before the first table exists.
    c.pragma_update(None, "auto_vacuum", "INCREMENTAL")
        .map_err(err)?;
    let mode: String = c
        .query_row("PRAGMA journal_mode = WAL", [], |r| r.get(0))
        .map_err(err)?;
    if !mode.eq_ignore_ascii_case("wal") {
        return Err(HistorianError::db(
            path,
            format!("journal_mode WAL refused (got {mode})"),
        ));
    }
    c.pragma_update(None, "synchronous", "NORMAL")
        .map_err(err)?;
    c.pragma_update(None, "foreign_keys", "ON").map_err(err)?;
    migrate(&mut c, path)?;
    Ok(c)
}

/// Opens a connection that only reads (queries, export); the file must exist.
pub fn open_reader(path: &Path) -> Result<Connection, HistorianError> {
    use rusqlite::OpenFlags;
    let err = |e: rusqlite::Error| HistorianError::db(path, e);
    let c = Connection::open_with_flags(
        path,
        OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
    )
    .map_err(err)?;
    c.busy_timeout(std::time::Duration::from_millis(500))
        .map_err(err)?;
    let v = version(&c).map_err(err)?;
    if v > VERSION {
        return Err(HistorianError::NewerSchema {
            path: path.to_path_buf(),
            found: v,
            known: VERSION,
        });
    }
    if v < VERSION {
        return Err(HistorianError::db(
            path,
            format!(
                "schema version {v}, expected {VERSION}: not a filmcd history (or not yet migrated)"
            ),
        ));
    }
    Ok(c)
}

fn version(c: &Connection) -> rusqlite::Result<i64> {
    c.query_row("PRAGMA user_version", [], |r| r.get(0))
}

/// Applies the migrations this file lacks.
pub fn migrate(c: &mut Connection, path: &Path) -> Result<(), HistorianError> {
    let err = |e: rusqlite::Error| HistorianError::db(path, e);
    let found = version(c).map_err(err)?;
    if found > VERSION {
        return Err(HistorianError::NewerSchema {
            path: path.to_path_buf(),
            found,
            known: VERSION,
        });
    }
    for (i, sql) in MIGRATIONS.iter().enumerate().skip(found.max(0) as usize) {
        let tx = c.transaction().map_err(err)?;
        tx.execute_batch(sql).map_err(err)?;
        tx.pragma_update(None, "user_version", (i + 1) as i64)
            .map_err(err)?;
        tx.commit().map_err(err)?;
        tracing::info!(file = %path.display(), version = i + 1, "historian schema migrated");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> crate::historian::TestDb {
        crate::historian::TestDb::new(&format!("schema-{name}"))
    }

    #[test]
    fn a_new_file_gets_the_current_schema_in_wal_and_reopens_unchanged() {
        let p = tmp("new");
        let c = open_writer(&p).unwrap();
        assert_eq!(version(&c).unwrap(), VERSION);
        let mode: String = c
            .query_row("PRAGMA journal_mode", [], |r| r.get(0))
            .unwrap();
        assert_eq!(mode, "wal");
        drop(c);
        let c = open_writer(&p).unwrap();
        assert_eq!(version(&c).unwrap(), VERSION);
        open_reader(&p).unwrap();
    }

    #[test]
    fn a_file_of_a_newer_schema_is_refused_not_written() {
        let p = tmp("newer");
        let c = open_writer(&p).unwrap();
        c.pragma_update(None, "user_version", VERSION + 1).unwrap();
        drop(c);
        let e = open_writer(&p).err().unwrap();
        assert!(matches!(e, HistorianError::NewerSchema { found, .. } if found == VERSION + 1));
        assert!(matches!(
            open_reader(&p).err().unwrap(),
            HistorianError::NewerSchema { .. }
        ));
    }
}
