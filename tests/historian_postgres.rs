//! HIL test of the historian's server option: a real PostgreSQL server (Debian's `postgresql`
//! package, initdb as a non-root user, its own data folder, socket folder and TCP port) started
//! by the test, plant and runtime as separate processes, the server stopped and started again
//! twice mid-run (a fast shutdown, then an immediate one, which is a crash to the clients), and
//! at the end the server's rows compared with the SQLite file's: the same rows, keys and
//! values (floats by their bits, arrays byte for byte), none missing, none twice. Where the
//! server's binaries are not installed the test says SKIPPED with the reason. The server and
//! the row comparison are tests/pg_support/, shared with the soak.

mod common;
mod pg_support;

use std::process::Command;
use std::time::Duration;

use common::*;
use pg_support::*;
use serde_json::Value;

fn status(hil: &Hil) -> Value {
    let out = Command::new(env!("CARGO_BIN_EXE_filmcdctl"))
        .arg("--socket")
        .arg(hil.path("control.sock"))
        .args(["--json", "status"])
        .output()
        .unwrap();
    serde_json::from_slice(&out.stdout).unwrap_or(Value::Null)
}

fn sqlite_count(hil: &Hil, table: &str) -> i64 {
    rusqlite::Connection::open(hil.path("history.sqlite"))
        .ok()
        .and_then(|c| {
            c.query_row(&format!("SELECT count(*) FROM {table}"), [], |r| r.get(0))
                .ok()
        })
        .unwrap_or(0)
}

/// Waits until the server holds at least `n` traverses.
fn wait_server(pg: &PgServer, hil: &Hil, n: i64, what: &str) {
    wait_for(Duration::from_secs(60), || {
        std::thread::sleep(Duration::from_millis(200));
        (pg.count("traverse") >= n).then_some(())
    })
    .unwrap_or_else(|| {
        panic!(
            "{what}: the server never held {n} traverses (has {}, SQLite {}): {}",
            pg.count("traverse"),
            sqlite_count(hil, "traverse"),
            hil.read("runtime.err")
        )
    });
}

fn postgres_counters(hil: &Hil) -> Value {
    status(hil)["services"]["historian"]["postgres"].clone()
}

#[test]
fn rows_reach_postgresql_across_server_restarts_none_lost_none_doubled() {
    let Some(bin) = server_bin() else {
        println!(
            "SKIPPED historian to PostgreSQL: no server binaries in /usr/lib/postgresql/*/bin \
             (apt-get install postgresql)"
        );
        return;
    };
    let pg = PgServer::new(bin);
    pg.start();

    let mut hil = Hil::new("pg", 10.0, 50.0);
    let pw = hil.path("pg-password");
    std::fs::write(&pw, format!("{PASSWORD}\n")).unwrap();
    let pg_key = |k: &str| format!("historian.postgres.{k}");
    set(&mut hil.rt, &pg_key("host"), "127.0.0.1");
    set(&mut hil.rt, &pg_key("port"), i64::from(pg.port));
    set(&mut hil.rt, &pg_key("user"), SUPERUSER);
    set(&mut hil.rt, &pg_key("dbname"), "postgres");
    set(
        &mut hil.rt,
        &pg_key("password_file"),
        pw.display().to_string(),
    );
    // Small batches, so a restart falls between and inside batches.
    set(&mut hil.rt, &pg_key("batch_rows"), 4);
    set(&mut hil.rt, &pg_key("poll_s"), 0.1);
    set(&mut hil.rt, &pg_key("reconnect_min_s"), 0.1);
    set(&mut hil.rt, &pg_key("reconnect_max_s"), 0.8);
    set(&mut hil.rt, &pg_key("unreachable_alarm_s"), 1.0);
    set(&mut hil.rt, "historian.postgres.enabled", true);
    hil.write();
    let _plant = hil.start_plant(&[]);
    let mut rt = hil.start_runtime(&["run"], "runtime");
    wait_server(&pg, &hil, 10, "start");
    let before = postgres_counters(&hil);
    assert_eq!(before["connected"], true, "{before}");
    assert!(
        hil.read("runtime.err").find(PASSWORD).is_none()
            && hil.read("runtime.log").find(PASSWORD).is_none(),
        "the password never reaches the log"
    );

    // An operator change, so the audit trail has a row to carry.
    let out = Command::new(env!("CARGO_BIN_EXE_filmcdctl"))
        .arg("--socket")
        .arg(hil.path("control.sock"))
        .args(["manual", "2", "--setpoint", "35"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");

    for mode in ["fast", "immediate"] {
        assert!(pg.stop(mode), "pg_ctl stop -m {mode}");
        let at_stop = sqlite_count(&hil, "traverse");
        // The line runs on and SQLite keeps every traverse; the replicator sees the server away,
        // raises historian-server-unreachable after its second and counts the backlog.
        let away = wait_for(Duration::from_secs(60), || {
            std::thread::sleep(Duration::from_millis(200));
            let c = postgres_counters(&hil);
            (c["connected"] == false
                && sqlite_count(&hil, "traverse") >= at_stop + 3
                && c["backlog"].as_u64().is_some_and(|b| b > 0)
                && c["disconnected_ms"].as_u64().is_some_and(|ms| ms > 1500))
            .then_some(c)
        })
        .unwrap_or_else(|| panic!("-m {mode}: never away: {}", postgres_counters(&hil)));
        assert!(away["failures"].as_u64().unwrap() > 0, "{away}");
        let why = away["last_error"].as_str().unwrap_or("");
        assert!(
            why.contains("connect") || why.contains("closed") || why.contains("terminat"),
            "the reason is told: {away}"
        );
        pg.start();
        let n = sqlite_count(&hil, "traverse");
        wait_server(&pg, &hil, n, &format!("after the {mode} restart"));
    }
    let after = postgres_counters(&hil);
    println!("replicator after two restarts: {after}");
    assert!(after["reconnects"].as_u64().unwrap() >= 2, "{after}");
    assert_eq!(after["connected"], true, "{after}");

    // A stop: the last rows the writer commits (the socket's last alarm transitions) go in the
    // replicator's final pass.
    let exit = rt.term().expect("the runtime stops on SIGTERM");
    assert!(exit.success(), "{exit}: {}", hil.read("runtime.err"));

    let c = rusqlite::Connection::open(hil.path("history.sqlite")).unwrap();
    for table in ["traverse", "alarm", "audit"] {
        let ours = sqlite_rows(&c, table);
        let theirs = server_rows(&pg, &c, table);
        if let Some(i) = (0..ours.len().min(theirs.len())).find(|&i| ours[i] != theirs[i]) {
            panic!(
                "{table}: row {i} differs\n sqlite: {:?}\n server: {:?}",
                ours[i], theirs[i]
            );
        }
        assert_eq!(
            ours.len(),
            theirs.len(),
            "{table}: {} rows in SQLite, {} on the server",
            ours.len(),
            theirs.len()
        );
        // Keys in strictly increasing order: none twice.
        let key = |r: &Vec<V>| (r[1].clone(), r[2].clone());
        let keys: Vec<_> = theirs.iter().map(key).collect();
        assert!(
            keys.windows(2).all(|w| w[0] != w[1]),
            "{table}: a key twice"
        );
        println!("{table}: {} rows equal on both", ours.len());
    }
    let alarms = server_rows(&pg, &c, "alarm");
    let names: Vec<String> = alarms
        .iter()
        .filter_map(|r| match &r[5] {
            V::T(Some(s)) => Some(s.clone()),
            _ => None,
        })
        .collect();
    assert!(
        names.iter().any(|n| n == "historian-server-unreachable"),
        "the outage is in the alarm journal on the server too: {names:?}"
    );
    // Ten before the first stop, and at least three written during each outage.
    assert!(sqlite_rows(&c, "traverse").len() >= 16);
    assert!(!sqlite_rows(&c, "audit").is_empty());
    let version = pg
        .query("SELECT version FROM filmcd.schema_version")
        .unwrap();
    assert_eq!(version.len(), 1);
    assert_eq!(version[0].get::<_, i32>(0), 1);
}

fn replicate(pg: &PgServer, db: &std::path::Path) -> filmcd::config::postgres::PostgresConfig {
    let pw = db.with_file_name("pw");
    std::fs::write(&pw, format!("{PASSWORD}\n")).unwrap();
    filmcd::config::postgres::PostgresConfig {
        host: "127.0.0.1".into(),
        port: pg.port,
        user: SUPERUSER.into(),
        dbname: "postgres".into(),
        password_file: Some(pw),
        batch_rows: 3,
        poll: Duration::from_millis(50),
        timeout: Duration::from_secs(10),
        reconnect_min: Duration::from_millis(50),
        reconnect_max: Duration::from_millis(200),
        unreachable_alarm: Duration::from_secs(3600),
    }
}

fn audit_rows(n: usize, what: &str) -> Vec<filmcd::historian::Row> {
    (0..n)
        .map(|i| {
            filmcd::historian::Row::Audit(filmcd::historian::AuditRow {
                utc_ns: 1_000 + i as u64,
                who: "uid 0".into(),
                role: "operator",
                change: "hold".into(),
                what: what.into(),
                old: String::new(),
                new: i.to_string(),
                outcome: "applied".into(),
            })
        })
        .collect()
}

fn traverse_rows(seqs: std::ops::RangeInclusive<u64>) -> Vec<filmcd::historian::Row> {
    seqs.map(|seq| {
        let mut p: Box<filmcd::shm::LaneProfile> = Box::default();
        p.profiles = seq;
        p.completed_utc_ns = seq * 1_000_000_000;
        p.lanes = 245;
        p.zones = 49;
        for (i, x) in p.lane_pct[..245].iter_mut().enumerate() {
            *x = (seq as f64 * 0.37 + i as f64 * 0.011).sin();
        }
        filmcd::historian::Row::Traverse(Box::new(filmcd::historian::TraverseRow::from_payloads(
            &p, None, None, 0,
        )))
    })
    .collect()
}

/// The replicator on its own against the test's server: a position lost on the server (as
/// after a commit whose answer never came) makes it send rows again, which the keys keep from
/// being doubled; a file's second run follows; a server schema newer than this filmcd's is
/// refused and written nothing.
#[test]
fn rows_sent_again_are_not_doubled_and_a_newer_server_schema_is_refused() {
    let Some(bin) = server_bin() else {
        println!(
            "SKIPPED historian replicator against PostgreSQL: no server binaries in \
             /usr/lib/postgresql/*/bin (apt-get install postgresql)"
        );
        return;
    };
    let pg = PgServer::new(bin);
    pg.start();
    let dir = WorkDir::new("pgrepl");
    let db = dir.join("h.sqlite");
    let mut first = traverse_rows(1..=7);
    first.extend(audit_rows(4, "line"));
    filmcd::historian::append(&db, "line-r", 5, &first).unwrap();
    let cfg = replicate(&pg, &db);
    let health = |h: &filmcd::historian::pg::Health, key: &str| -> u64 {
        h.counters()[key].as_u64().unwrap_or(u64::MAX)
    };
    let run = |h: Arc<filmcd::historian::pg::Health>| {
        filmcd::historian::pg::spawn(&cfg, "line-r", db.clone(), h).unwrap()
    };
    use std::sync::Arc;
    let new_health = || {
        Arc::new(filmcd::historian::pg::Health::new(Duration::from_secs(
            3600,
        )))
    };

    let h = new_health();
    let r = run(h.clone());
    wait_for(Duration::from_secs(60), || {
        (health(&h, "sent") == 11).then_some(())
    })
    .unwrap_or_else(|| panic!("never sent: {}", h.counters()));
    drop(r);
    assert_eq!(pg.count("traverse"), 7);
    assert_eq!(pg.count("audit"), 4);

    // The server forgets how far it got: everything is sent again, nothing doubled.
    pg.query("UPDATE filmcd.position SET last_id = 0").unwrap();
    let h = new_health();
    let r = run(h.clone());
    wait_for(Duration::from_secs(60), || {
        (health(&h, "already_there") == 11 && health(&h, "backlog") == 0).then_some(())
    })
    .unwrap_or_else(|| panic!("never sent again: {}", h.counters()));
    assert_eq!(health(&h, "sent"), 0, "{}", h.counters());
    assert_eq!((pg.count("traverse"), pg.count("audit")), (7, 4));

    // A second run in the same file, while the replicator runs: its rows and its run follow.
    let mut second = traverse_rows(1..=5);
    second.extend(audit_rows(2, "zones 1-3"));
    filmcd::historian::append(&db, "line-r", 6, &second).unwrap();
    wait_for(Duration::from_secs(60), || {
        (health(&h, "sent") == 7).then_some(())
    })
    .unwrap_or_else(|| panic!("second run never sent: {}", h.counters()));
    drop(r);
    assert_eq!((pg.count("traverse"), pg.count("audit")), (12, 6));
    assert_eq!(pg.count("run"), 2);
    let c = rusqlite::Connection::open(&db).unwrap();
    for table in ["traverse", "audit"] {
        assert_eq!(
            sqlite_rows(&c, table),
            server_rows(&pg, &c, table),
            "{table}"
        );
    }

    // A newer schema on the server: refused, nothing written, the reason told.
    pg.query("UPDATE filmcd.schema_version SET version = version + 1")
        .unwrap();
    filmcd::historian::append(&db, "line-r", 6, &audit_rows(1, "line")).unwrap();
    let h = new_health();
    let r = run(h.clone());
    let why = wait_for(Duration::from_secs(60), || {
        let e = h.counters()["last_error"]
            .as_str()
            .unwrap_or("")
            .to_string();
        e.contains("newer").then_some(e)
    })
    .unwrap_or_else(|| panic!("a newer schema was not refused: {}", h.counters()));
    assert!(why.contains("version 2"), "{why}");
    assert_eq!(h.counters()["connected"], false);
    drop(r);
    assert_eq!(pg.count("audit"), 6, "nothing written to a newer schema");
}

/// A full traverse row as the runtime writes one (writer and controller parts included), with
/// values that do not compress to nothing (a measured profile's noise).
fn full_row(i: u64, lanes: usize, zones: usize) -> filmcd::historian::Row {
    use filmcd::shm::{LaneProfile, Setpoints, WriterStatus};
    let mut p: Box<LaneProfile> = Box::default();
    p.profiles = i;
    p.completed_utc_ns = 1_797_000_000_000_000_000 + i * 10_000_000_000;
    p.lanes = lanes as u32;
    p.zones = zones as u32;
    p.valid = 1;
    for l in 0..lanes {
        p.lane_pct[l] = ((i * 7919 + l as u64 * 104_729) % 1000) as f64 / 997.0 - 0.5;
        p.lane_valid[l] = 1;
    }
    let mut w: Box<WriterStatus> = Box::default();
    w.zones = zones as u32;
    w.started = 1;
    let mut s: Box<Setpoints> = Box::default();
    s.zones = zones as u32;
    s.initialised = 1;
    for z in 0..zones {
        w.sent_pct[z] = 50.0 + ((i + z as u64) % 13) as f64 / 7.0;
        w.applied_pct[z] = w.sent_pct[z] - 0.01;
        s.target_pct[z] = w.sent_pct[z] + 0.02;
        p.zone_pct[z] = p.lane_pct[z % lanes];
    }
    filmcd::historian::Row::Traverse(Box::new(filmcd::historian::TraverseRow::from_payloads(
        &p,
        Some(&w),
        Some(&s),
        0,
    )))
}

/// A backlog (the server away while a line ran) is caught up in full batches at both line
/// shapes, every row arriving as written. Prints the catch-up rate and the server's bytes per
/// traverse (table, TOAST and indexes): `cargo test --test historian_postgres -- --nocapture
/// backlog`.
#[test]
fn a_backlog_catches_up_in_full_batches_at_both_line_shapes() {
    let Some(bin) = server_bin() else {
        println!(
            "SKIPPED historian backlog to PostgreSQL: no server binaries in \
             /usr/lib/postgresql/*/bin (apt-get install postgresql)"
        );
        return;
    };
    let pg = PgServer::new(bin);
    pg.start();
    let dir = WorkDir::new("pgbacklog");
    // Growth is counted from nothing (an empty table and its index are a few pages).
    let mut before: i64 = 0;
    for (line, lanes, zones, n) in [("l245", 245, 49, 1000u64), ("l1500", 1500, 300, 200)] {
        let db = dir.join(format!("{line}.sqlite"));
        let rows: Vec<_> = (1..=n).map(|i| full_row(i, lanes, zones)).collect();
        filmcd::historian::append(&db, line, 1, &rows).unwrap();
        let mut cfg = replicate(&pg, &db);
        cfg.batch_rows = 64;
        let h = std::sync::Arc::new(filmcd::historian::pg::Health::new(Duration::from_secs(
            3600,
        )));
        let t = std::time::Instant::now();
        let r = filmcd::historian::pg::spawn(&cfg, line, db.clone(), h.clone()).unwrap();
        wait_for(Duration::from_secs(300), || {
            (h.counters()["sent"].as_u64() == Some(n)
                && h.counters()["backlog"].as_u64() == Some(0))
            .then_some(())
        })
        .unwrap_or_else(|| panic!("{line}: backlog never caught up: {}", h.counters()));
        let took = t.elapsed();
        drop(r);
        let c = rusqlite::Connection::open(&db).unwrap();
        let ours = sqlite_rows(&c, "traverse");
        let theirs: Vec<_> = server_rows(&pg, &c, "traverse")
            .into_iter()
            .filter(|r| r[0] == V::T(Some(line.into())))
            .collect();
        assert!(ours == theirs, "{line}: the server's rows differ");
        let size = || -> i64 {
            pg.query("SELECT pg_total_relation_size('filmcd.traverse')::bigint")
                .unwrap()[0]
                .get(0)
        };
        let row: f64 = pg
            .query(&format!(
                "SELECT avg(pg_column_size(t.*))::float8 FROM filmcd.traverse t \
                 WHERE line_id = '{line}'"
            ))
            .unwrap()[0]
            .get(0);
        let grown = size() - before;
        before += grown;
        println!(
            "{lanes}×{zones}: {n} traverses caught up in {:.2} s ({:.0} traverses/s); on the \
             server {:.0} bytes per traverse (table, TOAST and index growth), rows {row:.0} \
             bytes stored",
            took.as_secs_f64(),
            n as f64 / took.as_secs_f64(),
            grown as f64 / n as f64
        );
    }
}
