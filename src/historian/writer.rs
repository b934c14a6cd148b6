//! The `historian-writer` thread: the one connection that writes. Rows that arrived together
//! go in one transaction (normally one traverse; a backlog is caught up in fewer commits), and
//! retention runs between them.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

use rusqlite::{Connection, params};

use super::rows::{AlarmRow, AuditRow, Row, TraverseRow};
use super::{Health, HistorianError, blob, schema};
use crate::config::historian::HistorianConfig;

/// Most rows in one transaction.
const BATCH: usize = 64;

pub fn run(
    cfg: &HistorianConfig,
    line_id: &str,
    run_id: u64,
    rx: Receiver<Row>,
    health: &Health,
    stop: &AtomicBool,
) {
    let mut c = match open(&cfg.path, line_id, run_id) {
        Ok(c) => c,
        Err(e) => {
            tracing::error!(error = %e, "historian: no history this run");
            health.broken.store(true, Ordering::Relaxed);
            // Keep taking rows so senders see a queue, not a closed channel, and count them.
            while !stop.load(Ordering::Relaxed) {
                if let Ok(_row) = rx.recv_timeout(Duration::from_millis(200)) {
                    health.failed_writes.fetch_add(1, Ordering::Relaxed);
                }
            }
            return;
        }
    };
    tracing::info!(file = %cfg.path.display(), run_id, "historian writing");
    let mut next_retention = Instant::now();
    let mut batch = Vec::with_capacity(BATCH);
    loop {
        if Instant::now() >= next_retention {
            next_retention = Instant::now() + cfg.retention_every;
            let now = crate::clock::Clock::utc(&crate::clock::MonotonicClock);
            if let Err(e) = retention(&c, cfg, now) {
                tracing::warn!(error = %e, "historian: retention failed");
            }
        }
        match rx.recv_timeout(Duration::from_millis(200)) {
            Ok(row) => batch.push(row),
            Err(RecvTimeoutError::Timeout) if stop.load(Ordering::Relaxed) => break,
            Err(RecvTimeoutError::Timeout) => continue,
            Err(RecvTimeoutError::Disconnected) => break,
        }
        while batch.len() < BATCH {
            match rx.try_recv() {
                Ok(row) => batch.push(row),
                Err(_) => break,
            }
        }
        let n = batch.len() as u64;
        match write(&mut c, run_id, &batch) {
            Ok(()) => {
                health.written.fetch_add(n, Ordering::Relaxed);
            }
            Err(e) => {
                tracing::warn!(error = %e, rows = n, "historian: write failed; rows lost");
                health.failed_writes.fetch_add(n, Ordering::Relaxed);
                health.trouble();
            }
        }
        batch.clear();
    }
    // Whatever is still queued at stop.
    let rest: Vec<Row> = rx.try_iter().collect();
    if !rest.is_empty() && write(&mut c, run_id, &rest).is_ok() {
        health
            .written
            .fetch_add(rest.len() as u64, Ordering::Relaxed);
    }
}

pub(super) fn open(path: &Path, line_id: &str, run_id: u64) -> Result<Connection, HistorianError> {
    let c = schema::open_writer(path)?;
    c.execute(
        "INSERT OR IGNORE INTO run (run_id, line_id, software) VALUES (?1, ?2, ?3)",
        params![
            run_id as i64,
            line_id,
            concat!("filmcd ", env!("CARGO_PKG_VERSION"))
        ],
    )
    .map_err(|e| HistorianError::db(path, e))?;
    Ok(c)
}

/// Writes `rows` in one transaction.
pub fn write(c: &mut Connection, run_id: u64, rows: &[Row]) -> rusqlite::Result<()> {
    let tx = c.transaction()?;
    for row in rows {
        match row {
            Row::Traverse(t) => traverse(&tx, run_id, t)?,
            Row::Alarm(a) => alarm(&tx, run_id, a)?,
            Row::Audit(a) => audit(&tx, run_id, a)?,
        }
    }
    tx.commit()
}

fn traverse(c: &Connection, run_id: u64, t: &TraverseRow) -> rusqlite::Result<()> {
    let mut st = c.prepare_cached(
        "INSERT OR IGNORE INTO traverse (run_id, seq, utc_ns, cycle, traverse_id, direction, valid,
            lanes, zones, left_edge_mm, right_edge_mm, mean_um, raw_2sigma_pct, filtered_2sigma_pct,
            range_pct, block_traverses, total_2sigma_pct, md_2sigma_pct, cd_2sigma_pct,
            residual_2sigma_pct, alarm_bits, controller, controller_steps, controller_held,
            writer_holding, lane_pct, lane_valid, zone_pct, target_pct, sent_pct, applied_pct,
            manual_pct, zone_mode, zone_state)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18,
            ?19, ?20, ?21, ?22, ?23, ?24, ?25, ?26, ?27, ?28, ?29, ?30, ?31, ?32, ?33, ?34)",
    )?;
    let s = &t.stats;
    let w = t.writer.as_ref();
    st.execute(params![
        run_id as i64,
        t.seq as i64,
        t.utc_ns as i64,
        t.cycle as i64,
        t.traverse_id as i64,
        t.direction,
        t.valid,
        t.lane_pct.len() as i64,
        t.zone_pct.len() as i64,
        t.left_edge_mm,
        t.right_edge_mm,
        s.mean_um,
        s.raw_2sigma_pct,
        s.filtered_2sigma_pct,
        s.range_pct,
        s.block_traverses as i64,
        s.total_2sigma_pct,
        s.md_2sigma_pct,
        s.cd_2sigma_pct,
        s.residual_2sigma_pct,
        t.alarm_bits as i64,
        t.controller.map(|k| k.name()),
        t.controller_steps.map(|n| n as i64),
        t.controller_held,
        w.map(|w| w.holding),
        blob::f32_le(&t.lane_pct),
        &t.lane_valid,
        blob::f64_le(&t.zone_pct),
        t.target_pct.as_deref().map(blob::f64_le),
        w.map(|w| blob::f64_le(&w.sent_pct)),
        w.map(|w| blob::f64_le(&w.applied_pct)),
        w.map(|w| blob::f64_le(&w.manual_pct)),
        w.map(|w| w.mode.clone()),
        w.map(|w| w.state.clone()),
    ])?;
    Ok(())
}

fn alarm(c: &Connection, run_id: u64, a: &AlarmRow) -> rusqlite::Result<()> {
    c.prepare_cached(
        "INSERT INTO alarm (run_id, utc_ns, cycle, name, priority, zone, from_state, to_state,
            cause, peer_uid) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10)",
    )?
    .execute(params![
        run_id as i64,
        a.utc_ns as i64,
        a.cycle as i64,
        a.name,
        a.priority,
        a.zone,
        a.from,
        a.to,
        a.cause,
        a.peer_uid
    ])?;
    Ok(())
}

fn audit(c: &Connection, run_id: u64, a: &AuditRow) -> rusqlite::Result<()> {
    c.prepare_cached(
        "INSERT INTO audit (run_id, utc_ns, who, role, change, what, old, new, outcome)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
    )?
    .execute(params![
        run_id as i64,
        a.utc_ns as i64,
        a.who,
        a.role,
        a.change,
        a.what,
        a.old,
        a.new,
        a.outcome
    ])?;
    Ok(())
}

/// Bytes the rows take: pages in use (the free list does not count).
pub fn used_bytes(c: &Connection) -> rusqlite::Result<u64> {
    let pages: i64 = c.query_row("PRAGMA page_count", [], |r| r.get(0))?;
    let free: i64 = c.query_row("PRAGMA freelist_count", [], |r| r.get(0))?;
    let size: i64 = c.query_row("PRAGMA page_size", [], |r| r.get(0))?;
    Ok(((pages - free).max(0) * size) as u64)
}

/// Deletes what is older than `max_age`, then the oldest traverses until the rows fit in
/// `max_size_bytes`, and gives the freed pages back to the file system. Returns rows deleted.
/// The newest row of each table is kept whatever its age (see the loop).
pub fn retention(c: &Connection, cfg: &HistorianConfig, now_utc_ns: u64) -> rusqlite::Result<u64> {
    let cutoff = now_utc_ns.saturating_sub(cfg.max_age.as_nanos() as u64) as i64;
    let mut deleted = 0u64;
    // Each table's newest row stays, so row ids never start again from 1 (SQLite takes the
    // largest id plus one): the PostgreSQL replicator's position is a row id.
    for table in ["traverse", "alarm", "audit"] {
        deleted += c.execute(
            &format!(
                "DELETE FROM {table} WHERE utc_ns < ?1 AND id < (SELECT max(id) FROM {table})"
            ),
            [cutoff],
        )? as u64;
    }
    loop {
        let used = used_bytes(c)?;
        if used <= cfg.max_size_bytes {
            break;
        }
        let (rows, total): (i64, i64) = c.query_row(
            "SELECT count(*), coalesce(sum(length(lane_pct) + length(zone_pct) + 400), 0) FROM traverse",
            [],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )?;
        if rows == 0 {
            break;
        }
        // Enough of the oldest rows for the excess, at their average size, and at least one.
        let avg = (total / rows).max(1) as u64;
        let n = (used - cfg.max_size_bytes).div_ceil(avg).max(1) as i64;
        let gone = c.execute(
            "DELETE FROM traverse WHERE id IN (SELECT id FROM traverse
                WHERE id < (SELECT max(id) FROM traverse) ORDER BY utc_ns, id LIMIT ?1)",
            [n],
        )?;
        deleted += gone as u64;
        // The free list does not count as used, so the loop ends without a vacuum.
        if gone == 0 {
            break;
        }
    }
    if deleted > 0 {
        c.execute_batch("PRAGMA incremental_vacuum")?;
        tracing::info!(rows = deleted, "historian retention deleted old rows");
    }
    Ok(deleted)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shm::{LaneProfile, WriterStatus};

    fn tmp(name: &str) -> crate::historian::TestDb {
        crate::historian::TestDb::new(&format!("hwriter-{name}"))
    }

    pub fn row(seq: u64, utc_ns: u64, lanes: u32) -> Row {
        let mut p: Box<LaneProfile> = Box::default();
        p.profiles = seq;
        p.completed_utc_ns = utc_ns;
        p.lanes = lanes;
        p.zones = 10;
        p.lane_pct[..lanes as usize].fill(0.5);
        let mut w: Box<WriterStatus> = Box::default();
        w.started = 1;
        w.zones = 10;
        Row::Traverse(Box::new(TraverseRow::from_payloads(&p, Some(&w), None, 0)))
    }

    fn cfg(path: &Path, max_size_bytes: u64) -> HistorianConfig {
        HistorianConfig {
            path: path.to_path_buf(),
            queue_rows: 8,
            max_age: Duration::from_secs(3600),
            max_size_bytes,
            retention_every: Duration::from_secs(60),
            page_rows: 100,
            postgres: None,
        }
    }

    #[test]
    fn retention_deletes_by_age_then_the_oldest_until_the_size_fits() {
        let p = tmp("retention");
        let mut c = open(&p, "l", 1).unwrap();
        let hour = 3_600_000_000_000u64;
        let t0 = 10 * hour;
        let rows: Vec<Row> = (1..=400)
            .map(|i| row(i, t0 + i * 1_000_000_000, 1536))
            .collect();
        write(&mut c, 1, &rows).unwrap();
        // Age: an hour kept, so rows older than t0 + 400 s - 1 h: none; then 2 h later all but
        // the last 200 s... use a cutoff inside the run instead.
        let n = retention(&c, &cfg(&p, u64::MAX), t0 + hour + 100 * 1_000_000_000).unwrap();
        assert_eq!(n, 99, "rows 1..=99 are older than an hour");
        let before = used_bytes(&c).unwrap();
        let limit = before / 2;
        retention(&c, &cfg(&p, limit), t0).unwrap();
        assert!(used_bytes(&c).unwrap() <= limit);
        let (left, oldest): (i64, i64) = c
            .query_row("SELECT count(*), min(seq) FROM traverse", [], |r| {
                Ok((r.get(0)?, r.get(1)?))
            })
            .unwrap();
        assert!(left > 50 && left < 301, "{left} rows left");
        let newest: i64 = c
            .query_row("SELECT max(seq) FROM traverse", [], |r| r.get(0))
            .unwrap();
        assert_eq!(newest, 400, "the newest rows stay");
        assert!(oldest > 100);
    }

    #[test]
    fn retention_keeps_each_tables_newest_row_so_row_ids_go_on() {
        let p = tmp("newest");
        let mut c = open(&p, "l", 1).unwrap();
        let rows: Vec<Row> = (1..=5).map(|i| row(i, i * 1_000, 16)).collect();
        write(&mut c, 1, &rows).unwrap();
        let two_hours = 7_200_000_000_000;
        let n = retention(&c, &cfg(&p, u64::MAX), two_hours).unwrap();
        assert_eq!(n, 4, "all are older than an hour, the newest stays");
        write(&mut c, 1, &[row(6, 7_000, 16)]).unwrap();
        let ids: Vec<i64> = c
            .prepare("SELECT id FROM traverse ORDER BY id")
            .unwrap()
            .query_map([], |r| r.get(0))
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(ids, [5, 6], "the next row takes the next id, not 1");
    }
}
