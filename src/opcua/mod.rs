//! The OPC UA server for SCADA (async-opcua; address space, security and limits:
//! docs/integration.md, "OPC UA").
//!
//! A room of its own, one step out from the cycle like the web HMI and Sparkplug: a thread
//! (`opcua`, a current-thread tokio runtime) that holds the control socket's [`Gateway`]. At
//! every event of the socket it takes the socket's snapshot and alarm list and sets the line's
//! variables from them (`feed`); alarms that come and go are sent as events. A write of a
//! zone's mode or manual setpoint is carried out as the session's user through the gateway,
//! with the socket's checks, command lock and audit trail (`manager`). Users are the HMI's
//! users file, checked by `auth`; anonymous sessions read only, and only with
//! `opcua.anonymous_read`. Every call into the socket is bounded and time-limited by the
//! gateway, so no client, however slow or hostile, reaches the cycle or holds the socket.

mod auth;
mod feed;
mod manager;
pub mod space;

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use tokio::sync::Notify;
use ua::crypto::SecurityPolicy as UaPolicy;
use ua::server::node_manager::memory::InMemoryNodeManagerBuilder;
use ua::server::{Server, ServerBuilder, ServerHandle};
use ua::types::{BuildInfo, DateTime, MessageSecurityMode};

use crate::config::opcua::{OpcuaConfig, SecurityPolicy};
use crate::control_socket::{Gateway, ServiceReport};
use crate::identity::users::{Users, UsersError};

/// The server's certificate and key, inside `opcua.pki_dir`.
const CERT: &str = "own/cert.der";
const KEY: &str = "private/private.pem";
/// How long the server may take to build (its key pair is made on the first start).
const START_LIMIT: Duration = Duration::from_secs(60);
/// On a stop, how long sessions get to be told.
const STOP_LIMIT: Duration = Duration::from_secs(2);
/// The longest queue a monitored item may ask for (the crate's default is 10): alarms come in
/// bursts — a lost node raises one per zone — and an event item's queue must hold a burst
/// between two publish responses. (An item that asks for 0 or 1 gets 1 from the crate.)
const MAX_QUEUE: usize = 1000;

#[derive(Debug, thiserror::Error)]
pub enum OpcuaError {
    #[error(transparent)]
    Users(#[from] UsersError),
    #[error("opcua {addr}: cannot listen: {reason}")]
    Bind { addr: String, reason: String },
    #[error("opcua.pki_dir {dir}: {reason}")]
    Pki { dir: PathBuf, reason: String },
    #[error("opcua: the server does not start: {0}")]
    Start(String),
    #[error("opcua: cannot start its thread: {0}")]
    Thread(std::io::Error),
}

/// Counters of the server, shown in the socket's `status` (`services.opcua`).
#[derive(Debug, Default)]
pub struct Health {
    /// Looks at the socket's snapshot that set the variables.
    pub updates: AtomicU64,
    /// Socket events this server fell behind on, and snapshots it could not have.
    pub missed: AtomicU64,
    /// Alarm events sent.
    pub events: AtomicU64,
    pub writes_applied: AtomicU64,
    /// Writes refused: not writable, wrong type, no operator, or refused by the socket.
    pub writes_refused: AtomicU64,
    /// Sessions refused for an unknown user or a wrong password (and anonymous ones, where the
    /// refusal reaches `auth` rather than the crate's own policy check).
    pub refused_logins: AtomicU64,
    /// Logins refused because the sessions open left no slot of the user's role's share.
    pub refused_sessions: AtomicU64,
}

impl Health {
    pub fn report(&self) -> ServiceReport {
        let n = |a: &AtomicU64| a.load(Ordering::Relaxed);
        ServiceReport {
            service: "opcua",
            condition_bits: 0,
            counters: serde_json::json!({
                "updates": n(&self.updates),
                "missed": n(&self.missed),
                "events": n(&self.events),
                "writes_applied": n(&self.writes_applied),
                "writes_refused": n(&self.writes_refused),
                "refused_logins": n(&self.refused_logins),
                "refused_sessions": n(&self.refused_sessions),
            }),
        }
    }
}

/// What the address space is built for.
#[derive(Debug, Clone)]
pub struct LineShape {
    pub line_id: String,
    pub zones: usize,
    pub lanes: usize,
}

/// The running server. Dropping it closes the sessions and ends the thread; drop it before the
/// control socket.
pub struct OpcuaServer {
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<JoinHandle<()>>,
    addr: SocketAddr,
    health: Arc<Health>,
}

impl OpcuaServer {
    /// `opc.tcp://host:port/`, as the endpoint is advertised.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    pub fn health(&self) -> &Health {
        &self.health
    }
}

impl Drop for OpcuaServer {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn policy(p: SecurityPolicy) -> UaPolicy {
    match p {
        SecurityPolicy::Basic256Sha256 => UaPolicy::Basic256Sha256,
        SecurityPolicy::Aes128Sha256RsaOaep => UaPolicy::Aes128Sha256RsaOaep,
        SecurityPolicy::Aes256Sha256RsaPss => UaPolicy::Aes256Sha256RsaPss,
    }
}

fn builder(
    cfg: &OpcuaConfig,
    line: &LineShape,
    nodes: manager::LineNodesBuilder,
    auth: Arc<auth::UsersAuth>,
) -> ServerBuilder {
    let uri = format!("urn:filmcd:{}", line.line_id);
    let mut b = ServerBuilder::new();
    b.limits_mut().subscriptions.max_monitored_item_queue_size = MAX_QUEUE;
    b.application_name(format!("filmcd {}", line.line_id))
        .application_uri(uri)
        .product_uri("urn:filmcd")
        .build_info(BuildInfo {
            product_uri: "urn:filmcd".into(),
            manufacturer_name: "filmcd".into(),
            product_name: "filmcd".into(),
            software_version: env!("CARGO_PKG_VERSION").into(),
            build_number: "".into(),
            build_date: DateTime::now(),
        })
        .host(cfg.host.clone())
        .port(cfg.port)
        .pki_dir(&cfg.pki_dir)
        .certificate_path(CERT)
        .private_key_path(KEY)
        .create_sample_keypair(true)
        // A client is let in only once its certificate has been moved to trusted/.
        .trust_client_certs(false)
        .add_endpoint(
            "secure",
            (
                "/",
                policy(cfg.security_policy),
                MessageSecurityMode::SignAndEncrypt,
                &[] as &[&str],
            ),
        )
        .discovery_urls(vec!["/".to_string()])
        .max_sessions(cfg.sessions.max)
        .max_session_timeout_ms(cfg.session_timeout_ms)
        // The session count the gate reads (`auth::SessionGate`); clients may read it too.
        .diagnostics_enabled(true)
        .with_authenticator(auth)
        .with_node_manager(InMemoryNodeManagerBuilder::new(nodes))
}

/// The server made its certificate and key, or found them: without them the crate would run
/// with no working endpoint.
fn check_pki(dir: &Path) -> Result<(), OpcuaError> {
    for f in [CERT, KEY] {
        if !dir.join(f).is_file() {
            return Err(OpcuaError::Pki {
                dir: dir.to_path_buf(),
                reason: format!("{f} is missing and could not be made"),
            });
        }
    }
    Ok(())
}

/// Starts serving `line` on `opcua.host:opcua.port`. Fails, before any client can connect,
/// when the users file, the port or the server's certificate cannot be had.
pub fn spawn(
    cfg: &OpcuaConfig,
    line: LineShape,
    gateway: Gateway,
) -> Result<OpcuaServer, OpcuaError> {
    let users = Arc::new(Users::load(&cfg.users_file)?);
    if users.is_empty() {
        tracing::warn!(file = %cfg.users_file.display(), "opcua: the users file has no users");
    }
    let addr_text = format!("{}:{}", cfg.host, cfg.port);
    let bind_err = |reason: String| OpcuaError::Bind {
        addr: addr_text.clone(),
        reason,
    };
    let listener = std::net::TcpListener::bind((cfg.host.as_str(), cfg.port))
        .map_err(|e| bind_err(e.to_string()))?;
    listener
        .set_nonblocking(true)
        .map_err(|e| bind_err(e.to_string()))?;
    let addr = listener.local_addr().map_err(|e| bind_err(e.to_string()))?;
    std::fs::create_dir_all(&cfg.pki_dir).map_err(|e| OpcuaError::Pki {
        dir: cfg.pki_dir.clone(),
        reason: e.to_string(),
    })?;
    let health = Arc::new(Health::default());
    let refresh = Arc::new(Notify::new());
    let auth = Arc::new(auth::UsersAuth {
        users,
        anonymous_read: cfg.anonymous_read,
        health: health.clone(),
        gate: auth::SessionGate::new(cfg.sessions),
    });
    let nodes = manager::LineNodesBuilder {
        line_id: line.line_id.clone(),
        zones: line.zones,
        lanes: line.lanes,
        gateway: gateway.clone(),
        auth: auth.clone(),
        health: health.clone(),
        refresh: refresh.clone(),
    };
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel();
    let thread = {
        let cfg = cfg.clone();
        // The crate's builder is not `Send`: made on the thread that runs the server.
        std::thread::Builder::new()
            .name("opcua".into())
            .spawn(move || {
                let b = builder(&cfg, &line, nodes, auth.clone());
                serve(b, listener, gateway, refresh, ready_tx, stop_rx, auth)
            })
            .map_err(OpcuaError::Thread)?
    };
    let started = ready_rx
        .recv_timeout(START_LIMIT)
        .unwrap_or_else(|_| Err("no answer from its thread".into()));
    let server = OpcuaServer {
        stop: Some(stop_tx),
        thread: Some(thread),
        addr,
        health,
    };
    started.map_err(OpcuaError::Start)?;
    check_pki(&cfg.pki_dir)?;
    Ok(server)
}

type Ready = std::sync::mpsc::Sender<Result<(), String>>;

/// The thread: builds the server, answers `ready`, then serves until `stop`.
fn serve(
    b: ServerBuilder,
    listener: std::net::TcpListener,
    gateway: Gateway,
    refresh: Arc<Notify>,
    ready: Ready,
    stop: tokio::sync::oneshot::Receiver<()>,
    auth: Arc<auth::UsersAuth>,
) {
    let health = auth.health.clone();
    let rt = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            let _ = ready.send(Err(format!("no tokio runtime: {e}")));
            return;
        }
    };
    let local = tokio::task::LocalSet::new();
    local.block_on(&rt, async move {
        let built = b.build().and_then(|(server, handle)| {
            let l = tokio::net::TcpListener::from_std(listener).map_err(|e| e.to_string())?;
            Ok((server, handle, l))
        });
        let (server, handle, listener) = match built {
            Ok(x) => x,
            Err(e) => {
                let _ = ready.send(Err(e));
                return;
            }
        };
        let Some(mgr) = handle
            .node_managers()
            .get_of_type::<manager::LineNodeManager>()
        else {
            let _ = ready.send(Err("the line's node manager is missing".into()));
            return;
        };
        let _ = auth.gate.server.set(Arc::downgrade(handle.info()));
        let _ = ready.send(Ok(()));
        let subs = handle.subscriptions().clone();
        tokio::task::spawn_local(feed::run(gateway, mgr, subs, refresh, health));
        run(server, handle, listener, stop).await;
    });
}

async fn run(
    server: Server,
    handle: ServerHandle,
    listener: tokio::net::TcpListener,
    stop: tokio::sync::oneshot::Receiver<()>,
) {
    let serving = server.run_with(listener);
    tokio::pin!(serving);
    tokio::select! {
        r = &mut serving => {
            if let Err(e) = r {
                tracing::error!(error = %e, "opcua: the server stopped");
            }
        }
        _ = stop => {
            handle.cancel();
            let _ = tokio::time::timeout(STOP_LIMIT, &mut serving).await;
        }
    }
}
