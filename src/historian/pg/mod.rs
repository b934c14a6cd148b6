//! The historian's server option: the rows of the line's SQLite file replicated to a
//! PostgreSQL server (docs/historian.md "Server option").
//!
//! SQLite stays the source of truth and the queue: the thread `historian-pg` (a current-thread
//! tokio runtime with tokio-postgres) reads, per table, the rows committed after the position
//! the server holds for this line's file, and sends them in batches of
//! `historian.postgres.batch_rows`, each in one server transaction with the new position. A
//! connection lost at any moment therefore loses nothing (the rows are still in SQLite, the
//! position did not move) and doubles nothing (the position moved with the rows; a row sent
//! before a lost commit answer is skipped by its key, `ON CONFLICT DO NOTHING`). Memory holds
//! one batch; the backlog waits in SQLite, bounded by its retention. A server that is away is
//! tried again with doubling waits; past `unreachable_alarm_s` it raises
//! `historian-server-unreachable`. Nothing here waits on the cycle or the SQLite writer.

mod copy;
pub mod schema;

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::config::postgres::PostgresConfig;
use copy::{Source, Statements};
use schema::TABLES;

/// At stop, the replicator keeps sending what the writer committed last for at most this long.
pub const FINAL_PASS: Duration = Duration::from_secs(5);

/// Counters of the replicator, shown in `status` (`services.historian.postgres`).
#[derive(Debug)]
pub struct Health {
    start: Instant,
    alarm_after: Duration,
    pub connected: AtomicBool,
    /// Rows the server took.
    pub sent: AtomicU64,
    /// Rows the server had already (a resend after a lost commit answer).
    pub already_there: AtomicU64,
    /// Sessions after the first.
    pub reconnects: AtomicU64,
    /// Connection attempts or sessions that failed.
    pub failures: AtomicU64,
    /// Rows in SQLite the server does not have yet; `u64::MAX` = not known yet.
    pub backlog: AtomicU64,
    /// Sessions made, the first included.
    sessions: AtomicU64,
    /// Milliseconds after `start` since when no session stands, plus one (0 = connected).
    away_since_ms: AtomicU64,
    last_error: Mutex<String>,
}

impl Health {
    pub fn new(alarm_after: Duration) -> Self {
        Self {
            start: Instant::now(),
            alarm_after,
            connected: AtomicBool::new(false),
            sent: AtomicU64::new(0),
            already_there: AtomicU64::new(0),
            reconnects: AtomicU64::new(0),
            failures: AtomicU64::new(0),
            backlog: AtomicU64::new(u64::MAX),
            sessions: AtomicU64::new(0),
            // Not connected at start: the alarm's time runs from here.
            away_since_ms: AtomicU64::new(1),
            last_error: Mutex::new(String::new()),
        }
    }

    fn now_ms(&self) -> u64 {
        self.start.elapsed().as_millis() as u64 + 1
    }

    fn set_connected(&self, up: bool) {
        let was = self.connected.swap(up, Ordering::Relaxed);
        if up {
            if !was && self.sessions.fetch_add(1, Ordering::Relaxed) > 0 {
                self.reconnects.fetch_add(1, Ordering::Relaxed);
            }
            self.away_since_ms.store(0, Ordering::Relaxed);
        } else if self.away_since_ms.load(Ordering::Relaxed) == 0 {
            self.away_since_ms.store(self.now_ms(), Ordering::Relaxed);
        }
    }

    fn failed(&self, e: &str) {
        self.failures.fetch_add(1, Ordering::Relaxed);
        if let Ok(mut l) = self.last_error.lock() {
            *l = e.to_string();
        }
    }

    /// How long no session has stood; `None` while one does.
    pub fn away_for(&self) -> Option<Duration> {
        match self.away_since_ms.load(Ordering::Relaxed) {
            0 => None,
            t => Some(Duration::from_millis(self.now_ms().saturating_sub(t))),
        }
    }

    /// True once the server has been away for the configured time.
    pub fn unreachable(&self) -> bool {
        self.away_for().is_some_and(|d| d >= self.alarm_after)
    }

    pub fn counters(&self) -> serde_json::Value {
        let n = |a: &AtomicU64| a.load(Ordering::Relaxed);
        let backlog = n(&self.backlog);
        serde_json::json!({
            "connected": self.connected.load(Ordering::Relaxed),
            "disconnected_ms": self.away_for().map(|d| d.as_millis() as u64),
            "sent": n(&self.sent),
            "already_there": n(&self.already_there),
            "reconnects": n(&self.reconnects),
            "failures": n(&self.failures),
            "backlog": (backlog != u64::MAX).then_some(backlog),
            "last_error": self.last_error.lock().map(|l| l.clone()).unwrap_or_default(),
        })
    }
}

/// The running replicator. Dropping it sends what is left (for up to [`FINAL_PASS`]) and ends
/// the thread; drop it after the SQLite writer has stopped, so the last rows go too.
pub struct Replicator {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Drop for Replicator {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Starts replicating the SQLite file `path` of line `line_id` to the configured server. The
/// server need not be up, nor the file made yet.
pub fn spawn(
    cfg: &PostgresConfig,
    line_id: &str,
    path: PathBuf,
    health: Arc<Health>,
) -> std::io::Result<Replicator> {
    let stop = Arc::new(AtomicBool::new(false));
    let thread = {
        let (cfg, line_id, stop) = (cfg.clone(), line_id.to_string(), stop.clone());
        std::thread::Builder::new()
            .name("historian-pg".into())
            .spawn(move || {
                let rt = match tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                {
                    Ok(rt) => rt,
                    Err(e) => {
                        tracing::error!(error = %e, "historian: no tokio runtime; not replicating");
                        health.failed(&e.to_string());
                        return;
                    }
                };
                rt.block_on(run(&cfg, &line_id, &path, &health, &stop));
            })?
    };
    Ok(Replicator {
        stop,
        thread: Some(thread),
    })
}

/// Why a session ended.
#[derive(Debug, thiserror::Error)]
enum SessionError {
    #[error("{}", causes(.0))]
    Server(#[from] tokio_postgres::Error),
    #[error("{0}")]
    Schema(#[from] schema::SchemaError),
    #[error("reading the SQLite file: {0}")]
    Source(#[from] rusqlite::Error),
    #[error("historian.postgres.password_file {0}")]
    Password(String),
    #[error("no answer within {0:?}")]
    Timeout(Duration),
    #[error("the server closed the connection")]
    Closed,
}

/// An error with its causes: tokio-postgres says "error connecting to server" and puts the
/// why (refused, a failed login) in its source.
pub(crate) fn causes(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut at = e.source();
    while let Some(c) = at {
        text.push_str(": ");
        text.push_str(&c.to_string());
        at = c.source();
    }
    text
}

/// Sleeps `d`, or less when a stop is asked for; true when it was.
async fn nap(d: Duration, stop: &AtomicBool) -> bool {
    let until = Instant::now() + d;
    while Instant::now() < until {
        if stop.load(Ordering::Relaxed) {
            return true;
        }
        let left = until.saturating_duration_since(Instant::now());
        tokio::time::sleep(left.min(Duration::from_millis(50))).await;
    }
    stop.load(Ordering::Relaxed)
}

async fn run(
    cfg: &PostgresConfig,
    line_id: &str,
    path: &std::path::Path,
    health: &Health,
    stop: &AtomicBool,
) {
    // The writer thread creates the file and its run; wait for both.
    let source = loop {
        match Source::open(path) {
            Ok(Some(s)) => break s,
            Ok(None) => {}
            // Not migrated yet by the writer, or no history at all (`historian-lagging` then).
            Err(e) => tracing::debug!(error = %e, "historian: SQLite file not ready to replicate"),
        }
        if nap(cfg.poll, stop).await {
            return;
        }
    };
    let mut backoff = cfg.reconnect_min;
    // The server's positions as last known: the backlog is counted from them while it is away.
    let mut known: Option<[i64; 3]> = None;
    loop {
        let ended = session(cfg, line_id, &source, health, stop, &mut known).await;
        health.set_connected(false);
        let was_up = match ended {
            Ok(()) => return,
            Err(Failure { error, was_up }) => {
                if was_up {
                    tracing::warn!(error = %error, "historian: server session lost; rows wait in SQLite");
                } else if health.failures.load(Ordering::Relaxed) == 0 {
                    tracing::warn!(error = %error, host = %cfg.host, port = cfg.port,
                        "historian: server not reachable; rows wait in SQLite");
                } else {
                    tracing::debug!(error = %error, "historian: server not reachable");
                }
                health.failed(&error.to_string());
                was_up
            }
        };
        if was_up {
            backoff = cfg.reconnect_min;
        }
        if let Some(at) = known {
            health
                .backlog
                .store(backlog(&source, &at), Ordering::Relaxed);
        }
        // At a stop with the server away the rows stay in SQLite, sent at the next start.
        if nap(backoff, stop).await {
            tracing::warn!(
                backlog = health.backlog.load(Ordering::Relaxed),
                "historian: stopping with the server away; the rows go at the next start"
            );
            return;
        }
        backoff = (backoff * 2).min(cfg.reconnect_max);
    }
}

fn backlog(source: &Source, at: &[i64; 3]) -> u64 {
    TABLES
        .iter()
        .zip(at)
        .map(|(t, &after)| source.backlog(t, after).unwrap_or(0))
        .sum()
}

async fn connect(
    cfg: &PostgresConfig,
    line_id: &str,
) -> Result<tokio_postgres::Client, SessionError> {
    let mut pg = tokio_postgres::Config::new();
    pg.host(&cfg.host)
        .port(cfg.port)
        .user(&cfg.user)
        .dbname(&cfg.dbname)
        .application_name(format!("filmcd {line_id}"))
        .connect_timeout(cfg.timeout)
        .keepalives(true)
        .keepalives_idle(Duration::from_secs(30));
    if let Some(f) = &cfg.password_file {
        // Read at each attempt (a rotated password needs no restart); never logged.
        let text = std::fs::read_to_string(f)
            .map_err(|e| SessionError::Password(format!("{}: cannot read: {e}", f.display())))?;
        let pw = text.lines().next().unwrap_or("");
        if pw.is_empty() {
            return Err(SessionError::Password(format!(
                "{}: the first line (the password) is empty",
                f.display()
            )));
        }
        pg.password(pw);
    }
    let (client, conn) = tokio::time::timeout(cfg.timeout, pg.connect(tokio_postgres::NoTls))
        .await
        .map_err(|_| SessionError::Timeout(cfg.timeout))??;
    tokio::spawn(async move {
        if let Err(e) = conn.await {
            tracing::debug!(error = %e, "historian: server connection ended");
        }
    });
    Ok(client)
}

/// A session's end other than a stop; `was_up` when it had connected and set up.
struct Failure {
    error: SessionError,
    was_up: bool,
}

/// `f` within `t`.
async fn within<T, E: Into<SessionError>>(
    t: Duration,
    f: impl std::future::Future<Output = Result<T, E>>,
) -> Result<T, SessionError> {
    match tokio::time::timeout(t, f).await {
        Ok(r) => r.map_err(Into::into),
        Err(_) => Err(SessionError::Timeout(t)),
    }
}

/// One server session: connect, migrate, then send until the connection fails or a stop has
/// sent everything (or [`FINAL_PASS`] has passed), which is `Ok`.
async fn session(
    cfg: &PostgresConfig,
    line_id: &str,
    source: &Source,
    health: &Health,
    stop: &AtomicBool,
    known: &mut Option<[i64; 3]>,
) -> Result<(), Failure> {
    let down = |error| Failure {
        error,
        was_up: false,
    };
    let t = cfg.timeout;
    let mut c = connect(cfg, line_id).await.map_err(down)?;
    within(t, schema::migrate(&mut c)).await.map_err(down)?;
    let st = within(t, Statements::prepare(&c)).await.map_err(down)?;
    let mut at = within(t, copy::positions(&c, line_id, source.id))
        .await
        .map_err(down)?;
    let mut runs = source.runs().map_err(|e| down(e.into()))?;
    within(t, copy::send_runs(&mut c, &st, &runs))
        .await
        .map_err(down)?;
    health.set_connected(true);
    tracing::info!(host = %cfg.host, port = cfg.port, positions = ?at,
        "historian: replicating to the server");
    let lost = |error| Failure {
        error,
        was_up: true,
    };
    let mut deadline: Option<Instant> = None;
    loop {
        *known = Some(at);
        let mut full = false;
        for (i, table) in TABLES.iter().enumerate() {
            let rows = source
                .batch(table, at[i], cfg.batch_rows)
                .map_err(|e| lost(e.into()))?;
            let Some(last) = rows.last().map(|r| r.id) else {
                continue;
            };
            // A run started since (another process on the same file) goes before its rows.
            let now_runs = source.runs().map_err(|e| lost(e.into()))?;
            if now_runs.len() != runs.len() {
                within(t, copy::send_runs(&mut c, &st, &now_runs))
                    .await
                    .map_err(lost)?;
                runs = now_runs;
            }
            let key = (line_id, source.id);
            let sent = within(t, copy::send(&mut c, &st, key, i, &rows))
                .await
                .map_err(lost)?;
            health.sent.fetch_add(sent.inserted, Ordering::Relaxed);
            health
                .already_there
                .fetch_add(sent.already, Ordering::Relaxed);
            at[i] = last;
            *known = Some(at);
            full |= rows.len() == cfg.batch_rows;
        }
        let left = backlog(source, &at);
        health.backlog.store(left, Ordering::Relaxed);
        if stop.load(Ordering::Relaxed) {
            let d = *deadline.get_or_insert_with(|| Instant::now() + FINAL_PASS);
            if left == 0 || Instant::now() >= d {
                return Ok(());
            }
            continue;
        }
        if !full {
            nap(cfg.poll, stop).await;
        }
        if c.is_closed() {
            return Err(lost(SessionError::Closed));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unreachable_only_past_its_time_and_not_while_connected() {
        let h = Health::new(Duration::from_secs(3600));
        assert!(!h.unreachable(), "away, but not for an hour");
        let h = Health::new(Duration::ZERO);
        assert!(h.unreachable(), "away since start");
        h.set_connected(true);
        assert!(!h.unreachable());
        assert_eq!(h.counters()["backlog"], serde_json::Value::Null);
        h.set_connected(false);
        std::thread::sleep(Duration::from_millis(20));
        let first = h.away_for().unwrap();
        h.set_connected(false);
        assert!(h.away_for().unwrap() >= first, "the same outage goes on");
        assert!(h.unreachable());
        assert_eq!(h.reconnects.load(Ordering::Relaxed), 0);
        h.set_connected(true);
        h.set_connected(true);
        assert_eq!(h.reconnects.load(Ordering::Relaxed), 1, "one new session");
    }
}
