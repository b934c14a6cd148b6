//! HIL test harness: writes patched copies of the shipped configs (unique line id and ports per
//! test, so tests run in parallel), and starts `filmcd-plant` and `filmcd` as separate
//! processes, as deployed. Children are killed when the harness is dropped.
#![allow(dead_code)]

mod ident;
#[allow(unused_imports)] // only the identification tests use it
pub use ident::IdentLine;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// A python for an interop test: `$env_var` if set, else a venv under the test target folder
/// (`CARGO_TARGET_TMPDIR/<venv>`) with `packages` pip-installed, made once and reused while
/// `imports` still import. The error says what failed, for the test's SKIPPED line.
pub fn python_venv(
    env_var: &str,
    venv: &str,
    imports: &str,
    packages: &[&str],
) -> Result<PathBuf, String> {
    if let Ok(p) = std::env::var(env_var) {
        return Ok(PathBuf::from(p));
    }
    let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join(venv);
    let py = venv.join("bin/python");
    let has = |py: &Path| {
        Command::new(py)
            .args(["-c", imports])
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    };
    if has(&py) {
        return Ok(py);
    }
    let out = Command::new("python3")
        .args(["-m", "venv"])
        .arg(&venv)
        .output()
        .map_err(|e| format!("python3 -m venv: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "python3 -m venv: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    let out = Command::new(venv.join("bin/pip"))
        .args(["install", "--quiet"])
        .args(packages)
        .output()
        .map_err(|e| format!("pip: {e}"))?;
    if !out.status.success() || !has(&py) {
        return Err(format!(
            "pip install {}: {}",
            packages.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    Ok(py)
}

pub fn filmcd_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_filmcd"))
}

pub fn plant_bin() -> PathBuf {
    let p = filmcd_bin().with_file_name("filmcd-plant");
    assert!(
        p.exists(),
        "{} missing: build the workspace first (cargo build --workspace)",
        p.display()
    );
    p
}

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

static SEQ: AtomicU32 = AtomicU32::new(0);

pub fn unique(tag: &str) -> String {
    format!(
        "t{}{}{}",
        tag,
        std::process::id(),
        SEQ.fetch_add(1, Ordering::Relaxed)
    )
}

pub fn free_tcp() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

pub fn free_udp() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

pub fn set(t: &mut toml::Table, path: &str, v: impl Into<toml::Value>) {
    let parts: Vec<&str> = path.split('.').collect();
    let mut cur = t;
    for k in &parts[..parts.len() - 1] {
        cur = cur
            .entry(k.to_string())
            .or_insert_with(|| toml::Value::Table(Default::default()))
            .as_table_mut()
            .unwrap();
    }
    cur.insert(parts[parts.len() - 1].to_string(), v.into());
}

pub struct Child2 {
    pub child: Child,
    pub name: &'static str,
}

impl Child2 {
    pub fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
    pub fn term(&mut self) -> Option<std::process::ExitStatus> {
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(10) {
            if let Ok(Some(s)) = self.child.try_wait() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        self.kill9();
        None
    }
    pub fn alive(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }
}

impl Drop for Child2 {
    fn drop(&mut self) {
        if self.alive() {
            self.kill9();
        }
    }
}

/// One HIL bench: a work folder with patched configs.
pub struct Hil {
    pub dir: PathBuf,
    pub line_id: String,
    pub runtime_cfg: PathBuf,
    pub plant_cfg: PathBuf,
    pub rt: toml::Table,
    pub plant: toml::Table,
}

impl Hil {
    /// `period_ms`: runtime cycle; `scale`: plant process seconds per wall second.
    pub fn new(tag: &str, period_ms: f64, scale: f64) -> Self {
        let line_id = unique(tag);
        let dir = std::env::temp_dir().join(format!("filmcd-{line_id}"));
        std::fs::create_dir_all(&dir).unwrap();
        let (g, c) = (free_udp(), free_tcp());
        let mut rt: toml::Table = std::fs::read_to_string(repo().join("runtime-config/line.toml"))
            .unwrap()
            .parse()
            .unwrap();
        set(&mut rt, "line.id", line_id.clone());
        set(&mut rt, "scheduler.period_ms", period_ms);
        set(&mut rt, "gauge.listen", format!("127.0.0.1:{g}"));
        set(&mut rt, "can.address", format!("127.0.0.1:{c}"));
        set(
            &mut rt,
            "socket.path",
            dir.join("control.sock").display().to_string(),
        );
        set(
            &mut rt,
            "socket.persist_path",
            dir.join("state.json").display().to_string(),
        );
        set(
            &mut rt,
            "historian.path",
            dir.join("history.sqlite").display().to_string(),
        );
        let mut plant: toml::Table =
            std::fs::read_to_string(repo().join("runtime-config/plant-die-response.toml"))
                .unwrap()
                .parse()
                .unwrap();
        set(&mut plant, "time.scale", scale);
        set(&mut plant, "can.listen", format!("127.0.0.1:{c}"));
        set(&mut plant, "gauge.send_to", format!("127.0.0.1:{g}"));
        let s = Self {
            runtime_cfg: dir.join("line.toml"),
            plant_cfg: dir.join("plant.toml"),
            dir,
            line_id,
            rt,
            plant,
        };
        s.write();
        s
    }

    pub fn write(&self) {
        std::fs::write(&self.runtime_cfg, toml::to_string(&self.rt).unwrap()).unwrap();
        std::fs::write(&self.plant_cfg, toml::to_string(&self.plant).unwrap()).unwrap();
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    fn log(&self, name: &str) -> Stdio {
        Stdio::from(std::fs::File::create(self.path(name)).unwrap())
    }

    pub fn start_plant(&self, extra: &[&str]) -> Child2 {
        let child = Command::new(plant_bin())
            .arg("--config")
            .arg(&self.plant_cfg)
            .args(extra)
            .stdout(self.log("plant.log"))
            .stderr(self.log("plant.err"))
            .spawn()
            .unwrap();
        Child2 {
            child,
            name: "plant",
        }
    }

    pub fn start_runtime(&self, args: &[&str], log: &str) -> Child2 {
        self.start_runtime_env(args, log, &[])
    }

    /// As [`Hil::start_runtime`] with extra environment variables (fault injection).
    pub fn start_runtime_env(&self, args: &[&str], log: &str, env: &[(&str, &str)]) -> Child2 {
        let child = Command::new(filmcd_bin())
            .args(args)
            .envs(env.iter().copied())
            .arg("--config")
            .arg(&self.runtime_cfg)
            .stdout(self.log(&format!("{log}.log")))
            .stderr(self.log(&format!("{log}.err")))
            .spawn()
            .unwrap();
        Child2 {
            child,
            name: "runtime",
        }
    }

    /// `filmcdctl --json <args>` against this bench's control socket.
    pub fn ctl(&self, args: &[&str]) -> std::process::Output {
        Command::new(env!("CARGO_BIN_EXE_filmcdctl"))
            .arg("--socket")
            .arg(self.path("control.sock"))
            .arg("--json")
            .args(args)
            .output()
            .unwrap()
    }

    /// The historian's audit trail of the last hour (`filmcdctl history --what audit`), a JSON
    /// object per record.
    pub fn audit_rows(&self) -> Vec<serde_json::Value> {
        let out = self.ctl(&["history", "--from", "-1h", "--what", "audit"]);
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .filter_map(|l| serde_json::from_str(l).ok())
            .collect()
    }

    pub fn read(&self, name: &str) -> String {
        std::fs::read_to_string(self.path(name)).unwrap_or_default()
    }
}

/// A passing test leaves nothing behind; a failing one keeps its folder (configs, logs, the
/// truth log) for the reader of the failure.
impl Drop for Hil {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

/// A test's own folder under the temp dir, removed when the test passes and kept (for the
/// reader of the failure) when it panics, like [`Hil`]'s.
pub struct WorkDir(PathBuf);

impl WorkDir {
    pub fn new(tag: &str) -> Self {
        let d = std::env::temp_dir().join(format!("filmcd-{}", unique(tag)));
        std::fs::create_dir_all(&d).unwrap();
        Self(d)
    }
}

impl std::ops::Deref for WorkDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl Drop for WorkDir {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// Polls `f` until it returns Some or the timeout passes.
pub fn wait_for<T>(timeout: Duration, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let t = Instant::now();
    while t.elapsed() < timeout {
        if let Some(v) = f() {
            return Some(v);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    None
}

pub fn exists(p: &Path) -> bool {
    p.exists()
}

/// A log without its terminal colour sequences (ESC [ … m).
pub fn strip_ansi(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut chars = s.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for d in chars.by_ref() {
                if d == 'm' {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}
