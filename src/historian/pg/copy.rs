//! Rows from SQLite to PostgreSQL: [`Source`] reads what was committed after a row id (its own
//! read-only connection, so never in the writer's way), [`send`] writes one batch and the new
//! position in one server transaction.

use std::path::Path;

use rusqlite::Connection;
use tokio_postgres::types::ToSql;
use tokio_postgres::{Client, Statement};

use super::schema::{Kind, Table};
use crate::historian::HistorianError;

/// One value on its way, typed as the server's column is (a NULL carries its type too).
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Int(Option<i64>),
    Real(Option<f64>),
    Text(Option<String>),
    Blob(Option<Vec<u8>>),
}

impl Value {
    fn sql(&self) -> &(dyn ToSql + Sync) {
        match self {
            Value::Int(v) => v,
            Value::Real(v) => v,
            Value::Text(v) => v,
            Value::Blob(v) => v,
        }
    }
}

/// A row read from SQLite: its row id and the values for the server, `line_id` first.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceRow {
    pub id: i64,
    pub values: Vec<Value>,
}

/// The line's SQLite file as the replicator reads it.
pub struct Source {
    c: Connection,
    /// The file's first run: it names the file on the server (a new file starts from the
    /// beginning; runs are never deleted by retention).
    pub id: i64,
}

impl Source {
    /// Opens the file once the writer has created it and written its first run; `Ok(None)`
    /// until then.
    pub fn open(path: &Path) -> Result<Option<Self>, HistorianError> {
        if !path.exists() {
            return Ok(None);
        }
        let c = crate::historian::schema::open_reader(path)?;
        let first: Option<i64> = c
            .query_row("SELECT min(run_id) FROM run", [], |r| r.get(0))
            .map_err(|e| HistorianError::db(path, e))?;
        Ok(first.map(|id| Self { c, id }))
    }

    /// Up to `limit` rows of `t` with a row id above `after`, oldest first.
    pub fn batch(&self, t: &Table, after: i64, limit: usize) -> rusqlite::Result<Vec<SourceRow>> {
        let mut st = self.c.prepare_cached(&super::schema::select_sql(t))?;
        let rows = st.query_map(rusqlite::params![after, limit as i64], |r| {
            let mut values = Vec::with_capacity(t.cols.len() + 1);
            values.push(Value::Text(r.get(1)?));
            for (i, (_, kind)) in t.cols.iter().enumerate() {
                let at = i + 2;
                values.push(match kind {
                    Kind::Int => Value::Int(r.get(at)?),
                    Kind::Real => Value::Real(r.get(at)?),
                    Kind::Text => Value::Text(r.get(at)?),
                    Kind::Blob => Value::Blob(r.get(at)?),
                });
            }
            Ok(SourceRow {
                id: r.get(0)?,
                values,
            })
        })?;
        rows.collect()
    }

    /// Rows of `t` with a row id above `after`: what the server still lacks.
    pub fn backlog(&self, t: &Table, after: i64) -> rusqlite::Result<u64> {
        let sql = format!("SELECT count(*) FROM {} WHERE id > ?1", t.name);
        let n: i64 = self
            .c
            .prepare_cached(&sql)?
            .query_row([after], |r| r.get(0))?;
        Ok(n.max(0) as u64)
    }

    /// The file's runs: `(run_id, line_id, software)`.
    pub fn runs(&self) -> rusqlite::Result<Vec<(i64, String, String)>> {
        let mut st = self
            .c
            .prepare_cached("SELECT run_id, line_id, software FROM run ORDER BY run_id")?;
        let rows = st.query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))?;
        rows.collect()
    }
}

/// Prepared statements of one server session.
pub struct Statements {
    pub insert: Vec<Statement>,
    position: Statement,
    run: Statement,
}

impl Statements {
    pub async fn prepare(c: &Client) -> Result<Self, tokio_postgres::Error> {
        let mut insert = Vec::new();
        for t in super::schema::TABLES {
            insert.push(c.prepare(&super::schema::insert_sql(t)).await?);
        }
        Ok(Self {
            insert,
            position: c
                .prepare(
                    "INSERT INTO filmcd.position (line_id, source, table_name, last_id)
                     VALUES ($1, $2, $3, $4)
                     ON CONFLICT (line_id, source, table_name) DO UPDATE SET last_id = excluded.last_id",
                )
                .await?,
            run: c
                .prepare(
                    "INSERT INTO filmcd.run (line_id, run_id, software) VALUES ($1, $2, $3)
                     ON CONFLICT DO NOTHING",
                )
                .await?,
        })
    }
}

/// Where the server says this line's file has been sent up to, per table of
/// [`super::schema::TABLES`] (0 = nothing yet).
pub async fn positions(
    c: &Client,
    line_id: &str,
    source: i64,
) -> Result<[i64; 3], tokio_postgres::Error> {
    let rows = c
        .query(
            "SELECT table_name, last_id FROM filmcd.position WHERE line_id = $1 AND source = $2",
            &[&line_id, &source],
        )
        .await?;
    let mut at = [0i64; 3];
    for r in rows {
        let name: String = r.get(0);
        if let Some(i) = super::schema::TABLES.iter().position(|t| t.name == name) {
            at[i] = r.get(1);
        }
    }
    Ok(at)
}

/// Sends the file's runs (a few rows; those there already are skipped).
pub async fn send_runs(
    c: &mut Client,
    st: &Statements,
    runs: &[(i64, String, String)],
) -> Result<(), tokio_postgres::Error> {
    let tx = c.transaction().await?;
    for (run_id, line_id, software) in runs {
        tx.execute(&st.run, &[line_id, run_id, software]).await?;
    }
    tx.commit().await
}

/// What one batch did on the server.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sent {
    pub inserted: u64,
    /// Rows the server had already (sent before a commit whose answer was lost).
    pub already: u64,
}

/// Writes `rows` of table `table` (an index of [`super::schema::TABLES`]) and moves this
/// line's position to the last of them, in one transaction: the server has both or neither, so
/// a connection lost at any moment neither loses nor doubles a row.
pub async fn send(
    c: &mut Client,
    st: &Statements,
    key: (&str, i64),
    table: usize,
    rows: &[SourceRow],
) -> Result<Sent, tokio_postgres::Error> {
    let Some(last) = rows.last() else {
        return Ok(Sent {
            inserted: 0,
            already: 0,
        });
    };
    let tx = c.transaction().await?;
    let mut inserted = 0;
    for r in rows {
        let params: Vec<&(dyn ToSql + Sync)> = r.values.iter().map(Value::sql).collect();
        inserted += tx.execute(&st.insert[table], &params).await?;
    }
    let name = super::schema::TABLES[table].name;
    tx.execute(&st.position, &[&key.0, &key.1, &name, &last.id])
        .await?;
    tx.commit().await?;
    Ok(Sent {
        inserted,
        already: rows.len() as u64 - inserted,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::historian::{AlarmRow, Row};

    #[test]
    fn a_batch_reads_after_the_position_with_its_runs_line_and_typed_nulls() {
        let db = crate::historian::TestDb::new("pg-source");
        assert!(Source::open(&db).unwrap().is_none(), "no file yet");
        let alarm = |utc_ns| {
            Row::Alarm(AlarmRow {
                utc_ns,
                cycle: 7,
                name: "gauge-stale",
                priority: "high",
                zone: None,
                from: "normal",
                to: "unacknowledged",
                cause: "raised",
                peer_uid: None,
            })
        };
        crate::historian::append(&db, "line-a", 11, &[alarm(1), alarm(2), alarm(3)]).unwrap();
        let s = Source::open(&db).unwrap().unwrap();
        assert_eq!(s.id, 11);
        let b = s.batch(&super::super::schema::ALARM, 1, 10).unwrap();
        assert_eq!(b.iter().map(|r| r.id).collect::<Vec<_>>(), [2, 3]);
        let v = &b[0].values;
        assert_eq!(v[0], Value::Text(Some("line-a".into())));
        assert_eq!(v[1], Value::Int(Some(11)), "run_id");
        assert_eq!(v[2], Value::Int(Some(2)), "the row id is part of the key");
        assert_eq!(v[7], Value::Int(None), "a line-wide alarm's zone");
        assert_eq!(s.backlog(&super::super::schema::ALARM, 1).unwrap(), 2);
        assert_eq!(
            s.batch(&super::super::schema::ALARM, 0, 1).unwrap().len(),
            1
        );
        assert_eq!(s.runs().unwrap().len(), 1);
    }
}
