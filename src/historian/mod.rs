//! The embedded historian: every traverse, the alarm journal and the operator audit trail in a
//! SQLite database per line (WAL mode). Schema, retention, queries and export: docs/historian.md.
//!
//! Two threads of its own, never the cycle's: `historian-topics` reads the cycle's iceoryx2
//! topics (its own node; a slow reader loses samples, it never holds a publisher up) and turns
//! each completed traverse into a [`Row`]; `historian-writer` writes the rows to SQLite. Between
//! them, and between the control socket and the writer (alarm transitions, audit records), is one
//! bounded queue: a full queue drops the row, counts it and raises `historian-lagging` (see
//! [`Health`]), so a slow disk costs history, never a cycle or an operator's request.
//!
//! With `[historian.postgres]` a third thread, `historian-pg` ([`pg`]), replicates the file's
//! rows to a PostgreSQL server; SQLite stays the source of truth and holds what the server
//! has not taken yet.

pub mod blob;
pub mod export;
pub mod pg;
pub mod query;
mod rows;
pub mod schema;
pub mod time;
mod topics;
mod writer;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{SyncSender, TrySendError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

pub use rows::{AlarmRow, AuditRow, Row, TraverseRow, WriterPart};

use crate::config::historian::HistorianConfig;

/// After the last dropped row or failed write, `historian-lagging` stands this long.
pub const LAGGING_HOLD: Duration = Duration::from_secs(10);

#[derive(Debug, thiserror::Error)]
pub enum HistorianError {
    #[error("{path}: {reason}")]
    Db { path: PathBuf, reason: String },
    #[error(
        "{path}: schema version {found} was written by a newer filmcd (this one knows up to {known})"
    )]
    NewerSchema {
        path: PathBuf,
        found: i64,
        known: i64,
    },
    #[error("parquet export: {0}")]
    Export(String),
}

impl HistorianError {
    pub(crate) fn db(path: &std::path::Path, e: impl std::fmt::Display) -> Self {
        HistorianError::Db {
            path: path.to_path_buf(),
            reason: e.to_string(),
        }
    }
}

/// Counters shared by the historian's threads and read by the control socket, which raises
/// `historian-lagging` from [`Health::lagging`] on its alarm model.
#[derive(Debug)]
pub struct Health {
    start: Instant,
    /// Rows dropped at the full queue.
    pub dropped: AtomicU64,
    /// Traverses the topics thread did not see (gaps in the profile sequence).
    pub missed: AtomicU64,
    /// Rows committed.
    pub written: AtomicU64,
    /// Rows lost to a failed write (disk full, I/O error).
    pub failed_writes: AtomicU64,
    /// Milliseconds after `start` of the last drop or failure, plus one (0 = never).
    last_trouble_ms: AtomicU64,
    /// The database could not be opened: no history at all this run.
    pub broken: AtomicBool,
}

impl Default for Health {
    fn default() -> Self {
        Self {
            start: Instant::now(),
            dropped: AtomicU64::new(0),
            missed: AtomicU64::new(0),
            written: AtomicU64::new(0),
            failed_writes: AtomicU64::new(0),
            last_trouble_ms: AtomicU64::new(0),
            broken: AtomicBool::new(false),
        }
    }
}

impl Health {
    pub(crate) fn trouble(&self) {
        let ms = self.start.elapsed().as_millis() as u64 + 1;
        self.last_trouble_ms.store(ms, Ordering::Relaxed);
    }

    /// True while the historian is losing rows (within [`LAGGING_HOLD`] of the last loss) or
    /// has no database.
    pub fn lagging(&self) -> bool {
        if self.broken.load(Ordering::Relaxed) {
            return true;
        }
        match self.last_trouble_ms.load(Ordering::Relaxed) {
            0 => false,
            t => {
                let now = self.start.elapsed().as_millis() as u64 + 1;
                now.saturating_sub(t) < LAGGING_HOLD.as_millis() as u64
            }
        }
    }
}

/// The door into the historian's queue for other threads (the control socket hands it alarm
/// transitions and audit records). Never blocks: a full queue drops and counts the row.
#[derive(Clone)]
pub struct Journal {
    tx: SyncSender<Row>,
    health: Arc<Health>,
    /// The PostgreSQL replicator's, when `[historian.postgres]` is on.
    server: Option<Arc<pg::Health>>,
}

impl Journal {
    pub fn health(&self) -> &Health {
        &self.health
    }

    /// Offers a row; false when it was dropped (queue full or writer gone).
    pub fn offer(&self, row: Row) -> bool {
        match self.tx.try_send(row) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.health.dropped.fetch_add(1, Ordering::Relaxed);
                self.health.trouble();
                false
            }
        }
    }

    /// `alarm::HISTORIAN_LAGGING`'s bit while the historian loses rows, and
    /// `alarm::HISTORIAN_SERVER_UNREACHABLE`'s while its PostgreSQL server is away too long.
    pub fn condition_bits(&self) -> u64 {
        let mut bits = 0;
        if self.health.lagging() {
            bits |= crate::alarm::HISTORIAN_LAGGING.bit;
        }
        if self.server.as_ref().is_some_and(|s| s.unreachable()) {
            bits |= crate::alarm::HISTORIAN_SERVER_UNREACHABLE.bit;
        }
        bits
    }

    /// The historian's counters for `status` (`services.historian`).
    pub fn counters(&self) -> serde_json::Value {
        let h = &self.health;
        let n = |a: &AtomicU64| a.load(Ordering::Relaxed);
        serde_json::json!({
            "written": n(&h.written),
            "dropped": n(&h.dropped),
            "missed_traverses": n(&h.missed),
            "failed_writes": n(&h.failed_writes),
            "broken": h.broken.load(Ordering::Relaxed),
            "postgres": self.server.as_ref().map(|s| s.counters()),
        })
    }
}

/// What the control socket needs of the historian: the journal to write to and where to read
/// `history` queries from (a read connection of its own, never the writer's).
#[derive(Clone)]
pub struct Link {
    pub journal: Journal,
    pub reader: query::Reader,
}

/// The running historian. Dropping it stops both threads; rows still queued are written first.
/// Drop it after the control socket, whose last alarm and audit rows it then still takes.
pub struct Historian {
    stop: Arc<AtomicBool>,
    writer_stop: Arc<AtomicBool>,
    link: Link,
    topics: Option<JoinHandle<()>>,
    writer: Option<JoinHandle<()>>,
    server: Option<pg::Replicator>,
    path: PathBuf,
}

impl Historian {
    pub fn link(&self) -> Link {
        self.link.clone()
    }

    pub fn path(&self) -> &std::path::Path {
        &self.path
    }

    pub fn health(&self) -> &Health {
        self.link.journal.health()
    }

    fn shutdown(&mut self) {
        // Topics first, so the writer's last drain sees every row they queued.
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.topics.take() {
            let _ = t.join();
        }
        self.writer_stop.store(true, Ordering::Relaxed);
        if let Some(w) = self.writer.take() {
            let _ = w.join();
        }
        // Last: its final pass sends what the writer committed last.
        drop(self.server.take());
    }
}

impl Drop for Historian {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// Starts the historian of `line_id`. A database that cannot be opened does not stop the
/// runtime (history is not control): it is logged, and `historian-lagging` stands.
pub fn spawn(cfg: &HistorianConfig, line_id: &str) -> Result<Historian, HistorianError> {
    use crate::clock::Clock;
    let health = Arc::new(Health::default());
    let (tx, rx) = std::sync::mpsc::sync_channel::<Row>(cfg.queue_rows);
    let server_health = cfg
        .postgres
        .as_ref()
        .map(|p| Arc::new(pg::Health::new(p.unreachable_alarm)));
    let journal = Journal {
        tx,
        health: health.clone(),
        server: server_health.clone(),
    };
    // One runtime process is one run: its profile sequence starts again at 1.
    let run_id = crate::clock::MonotonicClock.utc();
    let stop = Arc::new(AtomicBool::new(false));
    let writer_stop = Arc::new(AtomicBool::new(false));
    let thread_err = |e: std::io::Error| HistorianError::db(&cfg.path, e);
    let writer = {
        let (cfg, health, line_id) = (cfg.clone(), health.clone(), line_id.to_string());
        let stop = writer_stop.clone();
        std::thread::Builder::new()
            .name("historian-writer".into())
            .spawn(move || writer::run(&cfg, &line_id, run_id, rx, &health, &stop))
            .map_err(thread_err)?
    };
    let topics = {
        let (journal, stop, line_id) = (journal.clone(), stop.clone(), line_id.to_string());
        std::thread::Builder::new()
            .name("historian-topics".into())
            .spawn(move || topics::run(&line_id, run_id, &journal, &stop))
            .map_err(thread_err)?
    };
    let server = match (&cfg.postgres, server_health) {
        (Some(p), Some(h)) => Some(pg::spawn(p, line_id, cfg.path.clone(), h).map_err(thread_err)?),
        _ => None,
    };
    Ok(Historian {
        stop,
        writer_stop,
        server,
        link: Link {
            journal,
            reader: query::Reader::new(cfg.path.clone(), cfg.page_rows),
        },
        topics: Some(topics),
        writer: Some(writer),
        path: cfg.path.clone(),
    })
}

/// A database opened for writing outside the runtime (tools, tests, benches), as run `run_id`
/// of `line_id`; the runtime's rows go through [`spawn`]'s threads, which write the same way.
pub struct Store {
    c: rusqlite::Connection,
    run_id: u64,
    path: PathBuf,
}

impl Store {
    pub fn open(
        path: &std::path::Path,
        line_id: &str,
        run_id: u64,
    ) -> Result<Self, HistorianError> {
        Ok(Self {
            c: writer::open(path, line_id, run_id)?,
            run_id,
            path: path.to_path_buf(),
        })
    }

    /// Writes `rows` in one transaction.
    pub fn write(&mut self, rows: &[Row]) -> Result<(), HistorianError> {
        writer::write(&mut self.c, self.run_id, rows).map_err(|e| HistorianError::db(&self.path, e))
    }

    /// Bytes the rows take (pages in use).
    pub fn used_bytes(&self) -> Result<u64, HistorianError> {
        writer::used_bytes(&self.c).map_err(|e| HistorianError::db(&self.path, e))
    }
}

/// Writes rows straight into a database file in one transaction (see [`Store`]).
pub fn append(
    path: &std::path::Path,
    line_id: &str,
    run_id: u64,
    rows: &[Row],
) -> Result<(), HistorianError> {
    Store::open(path, line_id, run_id)?.write(rows)
}

/// A database file in a folder of its own that a unit test removes when it ends.
#[cfg(test)]
pub(crate) struct TestDb {
    dir: std::path::PathBuf,
    file: std::path::PathBuf,
}

#[cfg(test)]
impl TestDb {
    pub(crate) fn new(tag: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("filmcd-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("h.sqlite");
        Self { dir, file }
    }
}

#[cfg(test)]
impl std::ops::Deref for TestDb {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.file
    }
}

#[cfg(test)]
impl Drop for TestDb {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_queue_drops_counts_and_raises_historian_lagging() {
        let (tx, rx) = std::sync::mpsc::sync_channel::<Row>(1);
        let j = Journal {
            tx,
            health: Arc::new(Health::default()),
            server: None,
        };
        let row = || {
            Row::Audit(AuditRow {
                utc_ns: 1,
                who: "uid 0".into(),
                role: "operator",
                change: "hold".into(),
                what: "line".into(),
                old: String::new(),
                new: String::new(),
                outcome: "applied".into(),
            })
        };
        assert!(j.offer(row()));
        assert_eq!(j.condition_bits(), 0, "a queue with room is no alarm");
        assert!(!j.offer(row()), "the second row finds the queue full");
        assert_eq!(j.health().dropped.load(Ordering::Relaxed), 1);
        assert_eq!(j.condition_bits(), crate::alarm::HISTORIAN_LAGGING.bit);
        drop(rx);
        assert!(!j.offer(row()), "a writer gone drops too");
        assert_eq!(j.health().dropped.load(Ordering::Relaxed), 2);
    }
}
