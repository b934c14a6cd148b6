//! Sparkplug B over MQTT for plant-wide collection (Eclipse Sparkplug 3.0; topics, metrics and
//! sizes: docs/integration.md).
//!
//! A room of its own, one step out from the cycle like the web HMI: a thread (`sparkplug`, a
//! current-thread tokio runtime) that holds the control socket's [`Gateway`]. At every traverse
//! event of the socket it takes the socket's snapshot and alarm list — the alarms as the shared
//! alarm model has them — and turns them into one sample on a bounded queue; the MQTT session
//! (rumqttc) publishes it as DDATA. A slow or absent broker never holds anything up: a full
//! queue, a full client or a broker that is away drops the sample and counts it, and
//! `sparkplug-disconnected` is raised on the socket's alarm model once the broker has been away
//! for `sparkplug.disconnected_alarm_s`.
//!
//! Sessions follow the specification: NDEATH registered as the MQTT will with the session's
//! `bdSeq` (0–255, one more at every CONNECT), NBIRTH (seq 0) then DBIRTH for the line (device
//! = line id), DDATA and NDATA with `seq` counting 0–255 and wrapping, new births on an NCMD
//! `Node Control/Rebirth`, and on a stop DDEATH and NDEATH before the MQTT DISCONNECT.

pub mod metrics;
pub mod payload;
mod session;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Instant;

use crate::config::sparkplug::SparkplugConfig;
use crate::control_socket::{Gateway, ServiceReport};

/// The topic namespace of Sparkplug B.
pub const NAMESPACE: &str = "spBv1.0";

#[derive(Debug, thiserror::Error)]
pub enum SparkplugError {
    #[error("sparkplug.password_file {path}: {reason}")]
    PasswordFile { path: PathBuf, reason: String },
    #[error("sparkplug: cannot start its thread: {0}")]
    Thread(std::io::Error),
}

/// The topics of one edge node and its device (the line).
#[derive(Debug, Clone)]
pub struct Topics {
    pub nbirth: String,
    pub ndeath: String,
    pub ndata: String,
    pub ncmd: String,
    pub dbirth: String,
    pub ddeath: String,
    pub ddata: String,
}

impl Topics {
    pub fn new(group: &str, node: &str, device: &str) -> Self {
        let n = |t: &str| format!("{NAMESPACE}/{group}/{t}/{node}");
        let d = |t: &str| format!("{NAMESPACE}/{group}/{t}/{node}/{device}");
        Self {
            nbirth: n("NBIRTH"),
            ndeath: n("NDEATH"),
            ndata: n("NDATA"),
            ncmd: n("NCMD"),
            dbirth: d("DBIRTH"),
            ddeath: d("DDEATH"),
            ddata: d("DDATA"),
        }
    }
}

/// Counters of the publisher, shown in the socket's `status` (`services.sparkplug`).
#[derive(Debug)]
pub struct Health {
    start: Instant,
    /// Messages written to the broker's connection.
    pub published: AtomicU64,
    /// Samples not published: queue full, client full, or no broker session.
    pub dropped: AtomicU64,
    /// Traverse events of the socket this publisher fell behind on.
    pub missed: AtomicU64,
    /// Sessions after the first.
    pub reconnects: AtomicU64,
    /// Births sent on a host's rebirth request.
    pub rebirths: AtomicU64,
    /// NCMD payloads that did not decode.
    pub bad_commands: AtomicU64,
    /// The current (or last) session's bdSeq.
    pub bd_seq: AtomicU64,
    pub connected: AtomicBool,
    /// Milliseconds after `start` since when no session stands, plus one (0 = connected).
    disconnected_since_ms: AtomicU64,
}

impl Health {
    fn new() -> Self {
        Self {
            start: Instant::now(),
            published: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
            missed: AtomicU64::new(0),
            reconnects: AtomicU64::new(0),
            rebirths: AtomicU64::new(0),
            bad_commands: AtomicU64::new(0),
            bd_seq: AtomicU64::new(0),
            connected: AtomicBool::new(false),
            // Not connected at start: the alarm's time runs from here.
            disconnected_since_ms: AtomicU64::new(1),
        }
    }

    fn now_ms(&self) -> u64 {
        self.start.elapsed().as_millis() as u64 + 1
    }

    pub(crate) fn set_connected(&self, up: bool) {
        self.connected.store(up, Ordering::Relaxed);
        let since = if up { 0 } else { self.now_ms() };
        if !up && self.disconnected_since_ms.load(Ordering::Relaxed) != 0 {
            return; // still the same outage
        }
        self.disconnected_since_ms.store(since, Ordering::Relaxed);
    }

    /// How long no broker session has stood; `None` while one does.
    pub fn disconnected_for(&self) -> Option<std::time::Duration> {
        match self.disconnected_since_ms.load(Ordering::Relaxed) {
            0 => None,
            t => Some(std::time::Duration::from_millis(
                self.now_ms().saturating_sub(t),
            )),
        }
    }

    fn drop_one(&self) {
        self.dropped.fetch_add(1, Ordering::Relaxed);
    }

    /// What the socket is told: `sparkplug-disconnected` past `alarm_after`, and the counters.
    pub fn report(&self, alarm_after: std::time::Duration) -> ServiceReport {
        let away = self.disconnected_for();
        let bits = match away {
            Some(d) if d >= alarm_after => crate::alarm::SPARKPLUG_DISCONNECTED.bit,
            _ => 0,
        };
        let n = |a: &AtomicU64| a.load(Ordering::Relaxed);
        ServiceReport {
            service: "sparkplug",
            condition_bits: bits,
            counters: serde_json::json!({
                "connected": self.connected.load(Ordering::Relaxed),
                "disconnected_ms": away.map(|d| d.as_millis() as u64),
                "bd_seq": n(&self.bd_seq),
                "published": n(&self.published),
                "dropped": n(&self.dropped),
                "missed_traverses": n(&self.missed),
                "reconnects": n(&self.reconnects),
                "rebirths": n(&self.rebirths),
                "bad_commands": n(&self.bad_commands),
            }),
        }
    }
}

/// The running publisher. Dropping it sends DDEATH and NDEATH, disconnects and ends the thread.
/// Drop it before the control socket (it reads the line through the socket's gateway).
pub struct Sparkplug {
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<JoinHandle<()>>,
    health: Arc<Health>,
}

impl Sparkplug {
    pub fn health(&self) -> &Health {
        &self.health
    }
}

impl Drop for Sparkplug {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Starts publishing line `line_id` to the configured broker. The broker need not be up: the
/// session is retried with backoff, and the line runs on meanwhile.
pub fn spawn(
    cfg: &SparkplugConfig,
    line_id: &str,
    gateway: Gateway,
) -> Result<Sparkplug, SparkplugError> {
    let password = match &cfg.login {
        Some((_, path)) => Some(read_password(path)?),
        None => None,
    };
    let health = Arc::new(Health::new());
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel();
    let thread = {
        let (cfg, line_id, health) = (cfg.clone(), line_id.to_string(), health.clone());
        std::thread::Builder::new()
            .name("sparkplug".into())
            .spawn(move || {
                let rt = match tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                {
                    Ok(rt) => rt,
                    Err(e) => {
                        tracing::error!(error = %e, "sparkplug: no tokio runtime; not publishing");
                        return;
                    }
                };
                let local = tokio::task::LocalSet::new();
                local.block_on(
                    &rt,
                    session::run(cfg, line_id, password, gateway, health, stop_rx),
                );
            })
            .map_err(SparkplugError::Thread)?
    };
    Ok(Sparkplug {
        stop: Some(stop_tx),
        thread: Some(thread),
        health,
    })
}

fn read_password(path: &std::path::Path) -> Result<String, SparkplugError> {
    let err = |reason: String| SparkplugError::PasswordFile {
        path: path.to_path_buf(),
        reason,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(format!("cannot read: {e}")))?;
    let pw = text.lines().next().unwrap_or("").to_string();
    if pw.is_empty() {
        return Err(err("the first line (the password) is empty".into()));
    }
    Ok(pw)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn topics_follow_the_namespace() {
        let t = Topics::new("plant", "host-3", "line-7");
        assert_eq!(t.nbirth, "spBv1.0/plant/NBIRTH/host-3");
        assert_eq!(t.ncmd, "spBv1.0/plant/NCMD/host-3");
        assert_eq!(t.ddata, "spBv1.0/plant/DDATA/host-3/line-7");
    }

    #[test]
    fn disconnected_is_raised_only_past_its_time_and_clears_on_connect() {
        let h = Health::new();
        assert_eq!(h.report(Duration::from_secs(3600)).condition_bits, 0);
        assert_eq!(
            h.report(Duration::ZERO).condition_bits,
            crate::alarm::SPARKPLUG_DISCONNECTED.bit,
            "not connected since start"
        );
        h.set_connected(true);
        assert_eq!(h.report(Duration::ZERO).condition_bits, 0);
        assert_eq!(h.disconnected_for(), None);
        h.set_connected(false);
        std::thread::sleep(Duration::from_millis(20));
        let first = h.disconnected_for().unwrap();
        h.set_connected(false);
        assert!(
            h.disconnected_for().unwrap() >= first,
            "a second failure is the same outage"
        );
        let r = h.report(Duration::ZERO);
        assert_eq!(r.counters["connected"], false);
    }

    #[test]
    fn a_password_file_must_have_a_password() {
        let dir = std::env::temp_dir().join(format!("filmcd-sp-pw-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("pw");
        std::fs::write(&f, "\n").unwrap();
        let e = read_password(&f).unwrap_err().to_string();
        std::fs::write(&f, "s3cret\nignored\n").unwrap();
        let ok = read_password(&f);
        let missing = read_password(&dir.join("nope")).unwrap_err().to_string();
        let _ = std::fs::remove_dir_all(&dir);
        assert!(e.contains("empty"), "{e}");
        assert_eq!(ok.unwrap(), "s3cret");
        assert!(missing.contains("cannot read"), "{missing}");
    }
}
