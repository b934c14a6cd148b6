//! The tables on the PostgreSQL server (docs/historian.md "Server option"): SQLite's tables
//! mirrored in the schema `filmcd`, one more column `line_id` (a plant's lines share a server),
//! and `position`, where each line's replicator keeps how far it has sent. Versioned in
//! `filmcd.schema_version`; the replicator creates and migrates them.
//!
//! Integers are `bigint` (flags 0/1 as in SQLite), reals `float8`, arrays `bytea` with SQLite's
//! byte layout (`historian::blob`: little-endian, no header), so a row reads the same from
//! either database.

use tokio_postgres::Client;

/// How a column is carried across (SQLite's storage class, PostgreSQL's type).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// INTEGER / bigint
    Int,
    /// REAL / float8
    Real,
    Text,
    /// BLOB / bytea
    Blob,
}

/// A replicated table: its name in both databases and the columns copied (after `line_id`).
#[derive(Debug)]
pub struct Table {
    pub name: &'static str,
    pub cols: &'static [(&'static str, Kind)],
}

use Kind::{Blob, Int, Real, Text};

pub const TRAVERSE: Table = Table {
    name: "traverse",
    cols: &[
        ("run_id", Int),
        ("seq", Int),
        ("utc_ns", Int),
        ("cycle", Int),
        ("traverse_id", Int),
        ("direction", Int),
        ("valid", Int),
        ("lanes", Int),
        ("zones", Int),
        ("left_edge_mm", Real),
        ("right_edge_mm", Real),
        ("mean_um", Real),
        ("raw_2sigma_pct", Real),
        ("filtered_2sigma_pct", Real),
        ("range_pct", Real),
        ("block_traverses", Int),
        ("total_2sigma_pct", Real),
        ("md_2sigma_pct", Real),
        ("cd_2sigma_pct", Real),
        ("residual_2sigma_pct", Real),
        ("alarm_bits", Int),
        ("controller", Text),
        ("controller_steps", Int),
        ("controller_held", Int),
        ("writer_holding", Int),
        ("lane_pct", Blob),
        ("lane_valid", Blob),
        ("zone_pct", Blob),
        ("target_pct", Blob),
        ("sent_pct", Blob),
        ("applied_pct", Blob),
        ("manual_pct", Blob),
        ("zone_mode", Blob),
        ("zone_state", Blob),
    ],
};

/// Alarm and audit rows have no key of their own: SQLite's row id, unique in its file, with
/// the run (unique to the file) makes one.
pub const ALARM: Table = Table {
    name: "alarm",
    cols: &[
        ("run_id", Int),
        ("id", Int),
        ("utc_ns", Int),
        ("cycle", Int),
        ("name", Text),
        ("priority", Text),
        ("zone", Int),
        ("from_state", Text),
        ("to_state", Text),
        ("cause", Text),
        ("peer_uid", Int),
    ],
};

pub const AUDIT: Table = Table {
    name: "audit",
    cols: &[
        ("run_id", Int),
        ("id", Int),
        ("utc_ns", Int),
        ("who", Text),
        ("role", Text),
        ("change", Text),
        ("what", Text),
        ("old", Text),
        ("new", Text),
        ("outcome", Text),
    ],
};

/// Every replicated table, in the order they are sent.
pub const TABLES: [&Table; 3] = [&TRAVERSE, &ALARM, &AUDIT];

/// Version 1. Keys: `(line_id, run_id, seq)` for traverses (the historian's own key),
/// `(line_id, run_id, id)` for alarms and audit records; `utc_ns` indexed on each.
const V1: &str = "
CREATE TABLE filmcd.run (
    line_id text NOT NULL,
    run_id bigint NOT NULL,
    software text NOT NULL,
    PRIMARY KEY (line_id, run_id)
);
CREATE TABLE filmcd.traverse (
    line_id text NOT NULL,
    run_id bigint NOT NULL,
    seq bigint NOT NULL,
    utc_ns bigint NOT NULL,
    cycle bigint NOT NULL,
    traverse_id bigint NOT NULL,
    direction bigint NOT NULL,
    valid bigint NOT NULL,
    lanes bigint NOT NULL,
    zones bigint NOT NULL,
    left_edge_mm float8 NOT NULL,
    right_edge_mm float8 NOT NULL,
    mean_um float8 NOT NULL,
    raw_2sigma_pct float8 NOT NULL,
    filtered_2sigma_pct float8 NOT NULL,
    range_pct float8 NOT NULL,
    block_traverses bigint NOT NULL,
    total_2sigma_pct float8 NOT NULL,
    md_2sigma_pct float8 NOT NULL,
    cd_2sigma_pct float8 NOT NULL,
    residual_2sigma_pct float8 NOT NULL,
    alarm_bits bigint NOT NULL,
    controller text,
    controller_steps bigint,
    controller_held bigint,
    writer_holding bigint,
    lane_pct bytea NOT NULL,
    lane_valid bytea NOT NULL,
    zone_pct bytea NOT NULL,
    target_pct bytea,
    sent_pct bytea,
    applied_pct bytea,
    manual_pct bytea,
    zone_mode bytea,
    zone_state bytea,
    PRIMARY KEY (line_id, run_id, seq)
);
CREATE INDEX traverse_utc ON filmcd.traverse (utc_ns);
CREATE TABLE filmcd.alarm (
    line_id text NOT NULL,
    run_id bigint NOT NULL,
    id bigint NOT NULL,
    utc_ns bigint NOT NULL,
    cycle bigint NOT NULL,
    name text NOT NULL,
    priority text NOT NULL,
    zone bigint,
    from_state text NOT NULL,
    to_state text NOT NULL,
    cause text NOT NULL,
    peer_uid bigint,
    PRIMARY KEY (line_id, run_id, id)
);
CREATE INDEX alarm_utc ON filmcd.alarm (utc_ns);
CREATE TABLE filmcd.audit (
    line_id text NOT NULL,
    run_id bigint NOT NULL,
    id bigint NOT NULL,
    utc_ns bigint NOT NULL,
    who text NOT NULL,
    role text NOT NULL,
    change text NOT NULL,
    what text NOT NULL,
    old text NOT NULL,
    new text NOT NULL,
    outcome text NOT NULL,
    PRIMARY KEY (line_id, run_id, id)
);
CREATE INDEX audit_utc ON filmcd.audit (utc_ns);
CREATE TABLE filmcd.position (
    line_id text NOT NULL,
    source bigint NOT NULL,
    table_name text NOT NULL,
    last_id bigint NOT NULL,
    PRIMARY KEY (line_id, source, table_name)
);
";

/// Every migration in order; the schema version is their count.
pub const MIGRATIONS: &[&str] = &[V1];

pub const VERSION: i32 = MIGRATIONS.len() as i32;

/// Any number, the same for every filmcd: replicators of several lines starting together
/// migrate one after the other.
const MIGRATION_LOCK: i64 = 0x66_696c_6d63_6400; // "filmcd"

#[derive(Debug, thiserror::Error)]
pub enum SchemaError {
    #[error("the server's filmcd schema is version {found}, newer than this filmcd's {known}")]
    Newer { found: i32, known: i32 },
    #[error("{}", super::causes(.0))]
    Db(#[from] tokio_postgres::Error),
}

/// Creates the schema or brings it up to [`VERSION`], in one transaction with the version, so
/// a connection lost mid-migration leaves the old version whole. A newer version is refused.
pub async fn migrate(c: &mut Client) -> Result<i32, SchemaError> {
    let tx = c.transaction().await?;
    tx.execute("SELECT pg_advisory_xact_lock($1)", &[&MIGRATION_LOCK])
        .await?;
    tx.batch_execute(
        "CREATE SCHEMA IF NOT EXISTS filmcd;
         CREATE TABLE IF NOT EXISTS filmcd.schema_version (version integer NOT NULL);",
    )
    .await?;
    let found: i32 = tx
        .query_one(
            "SELECT coalesce(max(version), 0) FROM filmcd.schema_version",
            &[],
        )
        .await?
        .get(0);
    if found > VERSION {
        return Err(SchemaError::Newer {
            found,
            known: VERSION,
        });
    }
    for sql in MIGRATIONS.iter().skip(found.max(0) as usize) {
        tx.batch_execute(sql).await?;
    }
    if found < VERSION {
        tx.execute("DELETE FROM filmcd.schema_version", &[]).await?;
        tx.execute(
            "INSERT INTO filmcd.schema_version (version) VALUES ($1)",
            &[&VERSION],
        )
        .await?;
        tracing::info!(
            from = found,
            to = VERSION,
            "historian: server schema migrated"
        );
    }
    tx.commit().await?;
    Ok(found)
}

/// The insert of one table's rows; a row already there (sent before a lost commit) is skipped.
pub fn insert_sql(t: &Table) -> String {
    let names: Vec<&str> = t.cols.iter().map(|(n, _)| *n).collect();
    let params: Vec<String> = (1..=names.len() + 1).map(|i| format!("${i}")).collect();
    format!(
        "INSERT INTO filmcd.{} (line_id, {}) VALUES ({}) ON CONFLICT DO NOTHING",
        t.name,
        names.join(", "),
        params.join(", ")
    )
}

/// The read of one table's rows after a row id, with the line of each row's run.
pub fn select_sql(t: &Table) -> String {
    let names: Vec<String> = t.cols.iter().map(|(n, _)| format!("t.{n}")).collect();
    format!(
        "SELECT t.id, r.line_id, {} FROM {} t JOIN run r ON r.run_id = t.run_id
         WHERE t.id > ?1 ORDER BY t.id LIMIT ?2",
        names.join(", "),
        t.name
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The column lists name every column of SQLite's tables but the row id (and `id` only
    /// where it is part of the key), so nothing is left behind.
    #[test]
    fn the_column_lists_cover_sqlites_tables() {
        let db = crate::historian::TestDb::new("pg-cols");
        let c = crate::historian::schema::open_writer(&db).unwrap();
        for t in TABLES {
            let mut st = c
                .prepare(&format!("SELECT name FROM pragma_table_info('{}')", t.name))
                .unwrap();
            let sqlite: Vec<String> = st
                .query_map([], |r| r.get(0))
                .unwrap()
                .collect::<Result<_, _>>()
                .unwrap();
            let mut ours: Vec<&str> = t.cols.iter().map(|(n, _)| *n).collect();
            if !ours.contains(&"id") {
                ours.push("id");
            }
            let mut sqlite: Vec<&str> = sqlite.iter().map(String::as_str).collect();
            ours.sort_unstable();
            sqlite.sort_unstable();
            assert_eq!(ours, sqlite, "{}", t.name);
            // Every listed column is in the server's DDL with the type its kind says.
            for (n, k) in t.cols {
                let ty = match k {
                    Int => "bigint",
                    Real => "float8",
                    Text => "text",
                    Blob => "bytea",
                };
                let ddl = V1
                    .split(&format!("CREATE TABLE filmcd.{} (", t.name))
                    .nth(1)
                    .and_then(|s| s.split(");").next())
                    .unwrap();
                assert!(
                    ddl.lines()
                        .any(|l| l.trim().starts_with(&format!("{n} {ty}"))),
                    "{}.{n} {ty}",
                    t.name
                );
            }
        }
        let sql = insert_sql(&ALARM);
        assert!(sql.contains("(line_id, run_id, id, utc_ns,") && sql.contains("$12)"));
    }
}
