//! A PostgreSQL server of a test's own (tests/historian_postgres.rs, tests/soak.rs): Debian's
//! `postgresql` binaries, its own data folder, socket folder and loopback TCP port; and the row
//! comparison of a historian SQLite file with the server's copy (floats by their bits, arrays
//! byte for byte).
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::{free_tcp, unique};

pub const PASSWORD: &str = "s3cret-for-the-test";
pub const SUPERUSER: &str = "filmcd";

/// The newest installed server's binaries folder (they are not on PATH in Debian).
pub fn server_bin() -> Option<PathBuf> {
    let mut found: Vec<(u32, PathBuf)> = std::fs::read_dir("/usr/lib/postgresql")
        .ok()?
        .flatten()
        .filter_map(|e| {
            let v = e.file_name().to_string_lossy().parse::<u32>().ok()?;
            let bin = e.path().join("bin");
            ["initdb", "pg_ctl", "postgres"]
                .iter()
                .all(|b| bin.join(b).is_file())
                .then_some((v, bin))
        })
        .collect();
    found.sort();
    found.pop().map(|(_, b)| b)
}

/// A PostgreSQL server of the test's own, run by `nobody` when the test is root (initdb and
/// the server refuse root). Dropping it stops the server and removes its folder, also when the
/// test failed.
pub struct PgServer {
    bin: PathBuf,
    dir: PathBuf,
    pub port: u16,
    as_nobody: bool,
}

impl PgServer {
    pub fn new(bin: PathBuf) -> Self {
        let dir = std::env::temp_dir().join(format!("filmcd-{}", unique("pgsrv")));
        std::fs::create_dir_all(&dir).unwrap();
        let as_nobody = unsafe { libc::geteuid() } == 0;
        let s = Self {
            bin,
            dir,
            port: free_tcp(),
            as_nobody,
        };
        let pw = s.dir.join("pwfile");
        std::fs::write(&pw, format!("{PASSWORD}\n")).unwrap();
        if as_nobody {
            for p in [&s.dir, &pw] {
                std::os::unix::fs::chown(p, Some(65534), Some(65534)).unwrap();
            }
        }
        let out = s
            .cmd("initdb")
            .arg("-D")
            .arg(s.data())
            .args(["-U", SUPERUSER, "-E", "UTF8", "--no-sync"])
            .args(["--auth-local=trust", "--auth-host=scram-sha-256"])
            .arg(format!("--pwfile={}", pw.display()))
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "initdb: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        s
    }

    pub fn data(&self) -> PathBuf {
        self.dir.join("data")
    }

    /// One of the server's programs, run as the server's user.
    pub fn cmd(&self, prog: &str) -> Command {
        let mut c = if self.as_nobody {
            let mut c = Command::new("setpriv");
            c.args(["--reuid=65534", "--regid=65534", "--clear-groups"])
                .arg(self.bin.join(prog));
            c
        } else {
            Command::new(self.bin.join(prog))
        };
        c.env("HOME", &self.dir).stdin(Stdio::null());
        c
    }

    pub fn start(&self) {
        if let Err(e) = self.try_start() {
            panic!("{e}");
        }
    }

    /// `pg_ctl start`, waiting until the server takes connections; the reason when it does not.
    pub fn try_start(&self) -> Result<(), String> {
        // Loopback TCP on the test's port, the Unix socket in the test's folder, dynamic shared
        // memory as files in the data folder (nothing left in /dev/shm).
        let opts = format!(
            "-p {} -k {} -c listen_addresses=127.0.0.1 -c fsync=off \
             -c dynamic_shared_memory_type=mmap",
            self.port,
            self.dir.display()
        );
        let out = self
            .cmd("pg_ctl")
            .arg("-D")
            .arg(self.data())
            .arg("-l")
            .arg(self.dir.join("server.log"))
            .args(["-w", "-t", "60", "-o", &opts, "start"])
            .output()
            .map_err(|e| format!("pg_ctl start: {e}"))?;
        if out.status.success() {
            return Ok(());
        }
        Err(format!(
            "pg_ctl start: {}{}",
            String::from_utf8_lossy(&out.stderr),
            std::fs::read_to_string(self.dir.join("server.log")).unwrap_or_default()
        ))
    }

    /// Started again after [`PgServer::kill9`]: the killed server's backends notice their
    /// postmaster gone and exit, and until they have the new one refuses to start (their shared
    /// memory is still attached), so it is tried until `within` has passed.
    pub fn start_again(&self, within: Duration) -> Result<(), String> {
        let until = Instant::now() + within;
        loop {
            match self.try_start() {
                Ok(()) => return Ok(()),
                Err(e) if Instant::now() >= until => return Err(e),
                Err(_) => std::thread::sleep(Duration::from_millis(200)),
            }
        }
    }

    /// The running postmaster's pid: the first line of postmaster.pid, if that process is a
    /// postgres (the file outlives a killed server, and its pid may since be another's).
    fn postmaster(&self) -> Option<i32> {
        let pid = std::fs::read_to_string(self.data().join("postmaster.pid"))
            .ok()?
            .lines()
            .next()?
            .trim()
            .parse::<i32>()
            .ok()?;
        let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
        String::from_utf8_lossy(&cmdline)
            .contains("postgres")
            .then_some(pid)
    }

    /// `kill -9` of the postmaster, as a crash: no shutdown checkpoint, the clients' sessions cut
    /// when their backends see it gone. False when no server was running.
    pub fn kill9(&self) -> bool {
        match self.postmaster() {
            // SAFETY: kill(2) on the pid the server's lock file names, checked to be a postgres.
            Some(pid) => unsafe { libc::kill(pid, libc::SIGKILL) == 0 },
            None => false,
        }
    }

    pub fn stop(&self, mode: &str) -> bool {
        self.cmd("pg_ctl")
            .arg("-D")
            .arg(self.data())
            .args(["-w", "-t", "60", "-m", mode, "stop"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    }

    /// A query on a fresh connection (the server may have restarted since the last one).
    pub fn query(&self, sql: &str) -> Result<Vec<tokio_postgres::Row>, String> {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async {
            let (client, conn) = tokio_postgres::Config::new()
                .host("127.0.0.1")
                .port(self.port)
                .user(SUPERUSER)
                .password(PASSWORD)
                .dbname("postgres")
                .connect_timeout(Duration::from_secs(5))
                .connect(tokio_postgres::NoTls)
                .await
                .map_err(|e| e.to_string())?;
            let conn = tokio::spawn(conn);
            let rows = client.query(sql, &[]).await.map_err(|e| e.to_string());
            drop(client);
            let _ = conn.await;
            rows
        })
    }

    pub fn count(&self, table: &str) -> i64 {
        self.query(&format!("SELECT count(*) FROM filmcd.{table}"))
            .ok()
            .and_then(|r| r.first().map(|r| r.get(0)))
            .unwrap_or(0)
    }
}

impl Drop for PgServer {
    fn drop(&mut self) {
        if !self.stop("immediate") {
            self.kill9();
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// One value, compared exactly: floats by their bits.
#[derive(Debug, Clone, PartialEq)]
pub enum V {
    I(Option<i64>),
    R(Option<u64>),
    T(Option<String>),
    B(Option<Vec<u8>>),
}

/// A table's columns as SQLite declares them (the row id left out for traverses, whose key is
/// `(run_id, seq)`), read from the file itself rather than from the product's lists.
pub fn columns(c: &rusqlite::Connection, table: &str) -> Vec<(String, String)> {
    let mut st = c
        .prepare(&format!(
            "SELECT name, type FROM pragma_table_info('{table}')"
        ))
        .unwrap();
    st.query_map([], |r| Ok((r.get(0)?, r.get(1)?)))
        .unwrap()
        .collect::<Result<Vec<(String, String)>, _>>()
        .unwrap()
        .into_iter()
        .filter(|(n, _)| !(table == "traverse" && n == "id"))
        .collect()
}

pub fn order(table: &str) -> &'static str {
    if table == "traverse" {
        "run_id, seq"
    } else {
        "run_id, id"
    }
}

pub fn sqlite_rows(c: &rusqlite::Connection, table: &str) -> Vec<Vec<V>> {
    let cols = columns(c, table);
    let list: Vec<String> = cols.iter().map(|(n, _)| format!("t.{n}")).collect();
    let sql = format!(
        "SELECT r.line_id, {} FROM {table} t JOIN run r ON r.run_id = t.run_id ORDER BY {}",
        list.join(", "),
        order(table)
            .split(", ")
            .map(|k| format!("t.{k}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let mut st = c.prepare(&sql).unwrap();
    st.query_map([], |r| {
        let mut v = vec![V::T(r.get(0)?)];
        for (i, (_, ty)) in cols.iter().enumerate() {
            v.push(match ty.as_str() {
                "INTEGER" => V::I(r.get(i + 1)?),
                "REAL" => V::R(r.get::<_, Option<f64>>(i + 1)?.map(f64::to_bits)),
                "TEXT" => V::T(r.get(i + 1)?),
                "BLOB" => V::B(r.get(i + 1)?),
                other => panic!("{table}: a column of type {other}"),
            });
        }
        Ok(v)
    })
    .unwrap()
    .collect::<Result<_, _>>()
    .unwrap()
}

pub fn server_rows(pg: &PgServer, c: &rusqlite::Connection, table: &str) -> Vec<Vec<V>> {
    let cols = columns(c, table);
    let list: Vec<&str> = cols.iter().map(|(n, _)| n.as_str()).collect();
    let sql = format!(
        "SELECT line_id, {} FROM filmcd.{table} ORDER BY {}",
        list.join(", "),
        order(table)
    );
    pg.query(&sql)
        .unwrap_or_else(|e| panic!("{sql}: {e}"))
        .iter()
        .map(|r| {
            let mut v = vec![V::T(r.get(0))];
            for (i, (_, ty)) in cols.iter().enumerate() {
                v.push(match ty.as_str() {
                    "INTEGER" => V::I(r.get(i + 1)),
                    "REAL" => V::R(r.get::<_, Option<f64>>(i + 1).map(f64::to_bits)),
                    "TEXT" => V::T(r.get(i + 1)),
                    _ => V::B(r.get(i + 1)),
                });
            }
            v
        })
        .collect()
}
