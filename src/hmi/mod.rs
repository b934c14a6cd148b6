//! The web HMI: the operator's CD screens in a browser and `/metrics` for plant monitoring,
//! served by a thread of its own (a tokio runtime) that meets the cycle only through the
//! control socket's [`Gateway`] — which reads iceoryx2 like any socket client — so no browser,
//! however slow, can hold up a cycle. Screens, roles and metrics: docs/hmi.md.

mod api;
mod assets;
mod feed;
mod metrics;
mod serve;
mod session;
// The users file moved to `identity`, shared with the OPC UA server; its old path stays.
pub use crate::identity::users;

use std::net::SocketAddr;
use std::sync::Arc;
use std::thread::JoinHandle;

pub use feed::LineFacts;

use crate::config::hmi::HmiConfig;
use crate::control_socket::Gateway;
use crate::identity::Accounting;

#[derive(Debug, thiserror::Error)]
pub enum HmiError {
    #[error(transparent)]
    Users(#[from] users::UsersError),
    #[error(transparent)]
    Tls(#[from] serve::TlsError),
    #[error("hmi.listen {addr}: {reason}")]
    Bind { addr: SocketAddr, reason: String },
    #[error("hmi thread: {0}")]
    Thread(String),
}

/// The running HMI. Dropping it stops the thread.
pub struct HmiHandle {
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<JoinHandle<()>>,
    addr: SocketAddr,
    tls: bool,
}

impl HmiHandle {
    /// The address actually bound (port 0 in the config picks a free one).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    pub fn url(&self) -> String {
        let scheme = if self.tls { "https" } else { "http" };
        format!("{scheme}://{}/", self.addr)
    }
}

impl Drop for HmiHandle {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Starts the HMI. The users file and TLS files are read here, so a bad one fails the start
/// with its name.
pub fn spawn(cfg: &HmiConfig, facts: LineFacts, gateway: Gateway) -> Result<HmiHandle, HmiError> {
    let users = Arc::new(users::Users::load(&cfg.users_file)?);
    if users.is_empty() {
        tracing::warn!(file = %cfg.users_file.display(), "hmi: the users file names no user; nobody can log in");
    }
    let tls = cfg.tls.as_ref().map(serve::acceptor).transpose()?;
    let std_listener = std::net::TcpListener::bind(cfg.listen).map_err(|e| HmiError::Bind {
        addr: cfg.listen,
        reason: e.to_string(),
    })?;
    let addr = std_listener.local_addr().map_err(|e| HmiError::Bind {
        addr: cfg.listen,
        reason: e.to_string(),
    })?;
    std_listener
        .set_nonblocking(true)
        .map_err(|e| HmiError::Thread(e.to_string()))?;
    let feed = feed::Feed::new(facts, cfg.contour_traverses, cfg.trend_traverses);
    let app = api::App {
        feed: feed.clone(),
        gateway: gateway.clone(),
        sessions: session::Sessions::new(cfg.session_idle),
        users,
        streams: Accounting::new(cfg.streams),
        tls: tls.is_some(),
    };
    let limits = serve::Limits {
        max_connections: cfg.max_connections,
        header_timeout: cfg.header_timeout,
    };
    let is_tls = tls.is_some();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<(), String>>();
    let thread = std::thread::Builder::new()
        .name("hmi".into())
        .spawn(move || {
            let rt = match tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
            {
                Ok(rt) => rt,
                Err(e) => {
                    let _ = ready_tx.send(Err(format!("tokio runtime: {e}")));
                    return;
                }
            };
            rt.block_on(async move {
                let listener = match tokio::net::TcpListener::from_std(std_listener) {
                    Ok(l) => l,
                    Err(e) => {
                        let _ = ready_tx.send(Err(format!("listener: {e}")));
                        return;
                    }
                };
                let _ = ready_tx.send(Ok(()));
                tracing::info!(%addr, tls = is_tls, "hmi listening");
                let server = serve::accept_loop(listener, api::router(app), tls, limits);
                tokio::select! {
                    _ = server => {}
                    _ = feed.run(gateway) => {}
                    _ = stop_rx => {}
                }
            });
        })
        .map_err(|e| HmiError::Thread(e.to_string()))?;
    let mut handle = HmiHandle {
        stop: Some(stop_tx),
        thread: Some(thread),
        addr,
        tls: is_tls,
    };
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(handle),
        Ok(Err(e)) => {
            drop(handle.stop.take());
            Err(HmiError::Thread(e))
        }
        Err(_) => {
            drop(handle.stop.take());
            Err(HmiError::Thread("ended during start".into()))
        }
    }
}
