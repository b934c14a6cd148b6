//! The soak's PostgreSQL side (tests/soak.rs): the server of the runtime's
//! `[historian.postgres]`, killed with SIGKILL and started again; the replicator's reconnect and
//! catch-up after each restart, as `status` tells them; and at the end the check that the server
//! holds exactly the SQLite file's rows, every runtime incarnation's.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use filmcd::control_socket::client::Client;
use serde_json::{Value, json};

use crate::common::{Hil, set};
use crate::pg_support::{PASSWORD, PgServer, SUPERUSER, V, server_bin, server_rows, sqlite_rows};

/// The outage that raises `historian-server-unreachable`, wall seconds: well inside the
/// restart's span (schedule.rs), and longer than a loaded host's start of the replicator (from
/// the runtime's start, which the alarm's clock also runs from).
const UNREACHABLE_ALARM_S: f64 = 1.5;
/// A killed server's backends are gone, and the new one up, within this.
const START_AGAIN: Duration = Duration::from_secs(15);
/// At the end the replicator has sent every row within this.
const CATCH_UP: Duration = Duration::from_secs(30);
const TABLES: [&str; 3] = ["traverse", "alarm", "audit"];

pub struct Pg {
    pub server: PgServer,
    /// What each restart's replicator did, for the report.
    pub restarts: Vec<Value>,
    pub kills: u32,
}

impl Pg {
    /// A server of the soak's own, and the runtime's `[historian.postgres]` pointed at it (wall
    /// seconds: SQLite looked at every 0.2 s, batches of 64 rows, retries every 0.1–0.5 s).
    pub fn start(hil: &mut Hil) -> Result<Self, String> {
        let bin = server_bin().ok_or(
            "no server binaries in /usr/lib/postgresql/*/bin (apt-get install postgresql)",
        )?;
        let server = PgServer::new(bin);
        server.try_start()?;
        let pw = hil.path("pg-password");
        std::fs::write(&pw, format!("{PASSWORD}\n")).map_err(|e| format!("{pw:?}: {e}"))?;
        for (k, v) in [
            ("host", toml::Value::from("127.0.0.1")),
            ("port", i64::from(server.port).into()),
            ("user", SUPERUSER.into()),
            ("dbname", "postgres".into()),
            ("password_file", pw.display().to_string().into()),
            ("batch_rows", 64_i64.into()),
            ("poll_s", 0.2.into()),
            ("reconnect_min_s", 0.1.into()),
            ("reconnect_max_s", 0.5.into()),
            ("unreachable_alarm_s", UNREACHABLE_ALARM_S.into()),
            ("enabled", true.into()),
        ] {
            set(&mut hil.rt, &format!("historian.postgres.{k}"), v);
        }
        hil.write();
        Ok(Self {
            server,
            restarts: Vec::new(),
            kills: 0,
        })
    }

    /// `kill -9` of the server; the replicator's counters before it, to tell its next session.
    pub fn kill(&mut self, socket: &Path) -> Result<Value, String> {
        let before = replicator(socket).unwrap_or(Value::Null);
        if !self.server.kill9() {
            return Err("no PostgreSQL server to kill".into());
        }
        self.kills += 1;
        Ok(before)
    }

    /// The server started again after [`Pg::kill`], then the replicator watched (`nap` sleeping
    /// the soak's way, sampling its processes) until it has a new session and no backlog, or
    /// `give_up` has come. The failure, if any.
    pub fn restart(
        &mut self,
        round: usize,
        socket: &Path,
        before: &Value,
        give_up: Instant,
        nap: &mut dyn FnMut(Instant),
    ) -> Option<String> {
        let t = Instant::now();
        if let Err(e) = self.server.start_again(START_AGAIN) {
            return Some(format!(
                "round {round}: the PostgreSQL server did not start again: {e}"
            ));
        }
        let started_s = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let old = before["reconnects"].as_u64();
        let (mut reconnected_s, mut caught_up_s, mut last) = (None, None, Value::Null);
        while caught_up_s.is_none() && Instant::now() < give_up {
            nap(Instant::now() + Duration::from_millis(100));
            let Ok(c) = replicator(socket) else { continue };
            // A session after the kill: more reconnects than before it (when known).
            let new_session = c["connected"] == true
                && old.is_none_or(|o| c["reconnects"].as_u64().is_some_and(|n| n > o));
            if new_session && reconnected_s.is_none() {
                reconnected_s = Some(t.elapsed().as_secs_f64());
            }
            if new_session && c["backlog"] == 0 {
                caught_up_s = Some(t.elapsed().as_secs_f64());
            }
            last = c;
        }
        self.restarts.push(json!({
            "round": round, "server_start_s": started_s,
            "reconnected_after_s": reconnected_s, "caught_up_after_s": caught_up_s,
            "reconnects": last["reconnects"], "failures": last["failures"],
        }));
        caught_up_s.is_none().then(|| {
            format!(
                "round {round}: after the PostgreSQL restart the replicator had no new session \
                 without a backlog before the next fault (before {before}, last {last})"
            )
        })
    }

    /// At the end, before the runtime stops: every row the file holds sent. The replicator's
    /// counters then.
    pub fn caught_up(&self, socket: &Path) -> Result<Value, String> {
        let until = Instant::now() + CATCH_UP;
        let mut last = Value::Null;
        while Instant::now() < until {
            if let Ok(c) = replicator(socket) {
                if c["connected"] == true && c["backlog"] == 0 {
                    return Ok(c);
                }
                last = c;
            }
            std::thread::sleep(Duration::from_millis(200));
        }
        Err(format!(
            "the replicator never caught up within {CATCH_UP:?}: {last}"
        ))
    }

    /// After the runtime's stop (its final pass sent the last rows): the server's rows of each
    /// table are the SQLite file's, key by key and value by value, and the traverses of every
    /// run (runtime incarnation) counted on both. The figures, and each problem found.
    pub fn compare(&self, db: &Path) -> (Value, Vec<String>) {
        let mut problems = Vec::new();
        let c = match rusqlite::Connection::open(db) {
            Ok(c) => c,
            Err(e) => return (Value::Null, vec![format!("{db:?}: {e}")]),
        };
        let mut tables = serde_json::Map::new();
        let mut runs = Vec::new();
        for table in TABLES {
            let ours = sqlite_rows(&c, table);
            let theirs = server_rows(&self.server, &c, table);
            problems.extend(differences(table, &ours, &theirs));
            tables.insert(
                table.into(),
                json!({"sqlite": ours.len(), "server": theirs.len(), "equal": ours == theirs}),
            );
            if table == "traverse" {
                let (a, b) = (per_run(&ours), per_run(&theirs));
                for run in a
                    .keys()
                    .chain(b.keys())
                    .collect::<std::collections::BTreeSet<_>>()
                {
                    let (n, m) = (a.get(run).copied(), b.get(run).copied());
                    if n != m {
                        problems.push(format!(
                            "run {run:?}: {n:?} traverses in SQLite, {m:?} on the server"
                        ));
                    }
                    runs.push(json!({"run_id": run, "sqlite": n, "server": m}));
                }
            }
        }
        let journal = self
            .server
            .query(
                "SELECT count(*) FROM filmcd.alarm \
                 WHERE name = 'historian-server-unreachable' AND cause = 'raised'",
            )
            .ok()
            .and_then(|r| r.first().map(|r| r.get::<_, i64>(0)));
        let report = json!({
            "tables": tables, "traverses_per_run": runs,
            "unreachable_raised_in_server_journal": journal,
        });
        (report, problems)
    }
}

/// `services.historian.postgres` of the runtime's `status`.
fn replicator(socket: &Path) -> Result<Value, String> {
    let mut c = Client::connect(socket, Duration::from_secs(2)).map_err(|e| e.to_string())?;
    match c.request(&json!({"cmd": "status"})) {
        Ok(Ok(v)) => Ok(v["services"]["historian"]["postgres"].clone()),
        Ok(Err(r)) => Err(format!("{}: {}", r.code, r.message)),
        Err(e) => Err(e.to_string()),
    }
}

/// A table's rows on both sides, sorted by key (each led by the line id and the key's two
/// values, as [`sqlite_rows`] reads them): the first that differs, a count that differs, a key twice on the server.
fn differences(table: &str, ours: &[Vec<V>], theirs: &[Vec<V>]) -> Vec<String> {
    let mut out = Vec::new();
    if let Some(i) = (0..ours.len().min(theirs.len())).find(|&i| ours[i] != theirs[i]) {
        out.push(format!(
            "{table}: row {i} differs\n sqlite: {:?}\n server: {:?}",
            ours[i], theirs[i]
        ));
    }
    if ours.len() != theirs.len() {
        out.push(format!(
            "{table}: {} rows in SQLite, {} on the server",
            ours.len(),
            theirs.len()
        ));
    }
    let key = |r: &Vec<V>| (r[1].clone(), r[2].clone());
    if theirs.windows(2).any(|w| key(&w[0]) == key(&w[1])) {
        out.push(format!("{table}: a key twice on the server"));
    }
    out
}

/// Rows per run id (the second value of each row).
fn per_run(rows: &[Vec<V>]) -> BTreeMap<Option<i64>, usize> {
    let mut n = BTreeMap::new();
    for r in rows {
        if let V::I(run) = &r[1] {
            *n.entry(*run).or_default() += 1;
        }
    }
    n
}
