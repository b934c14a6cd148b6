//! The operator control socket: newline-delimited JSON over a Unix domain socket, served by a
//! thread of its own (a current-thread tokio runtime) that meets the cycle only through
//! iceoryx2. Protocol: docs/control-socket.md.
//!
//! Entry points: [`spawn`] (the real line over shared memory), [`spawn_with_backend`] (any
//! [`Backend`], e.g. a fake in tests) and [`spawn_with_clock`] (also the wall clock alarm times
//! and shelve expiries are taken from). The returned [`SocketHandle`] stops the thread and
//! removes the socket file when dropped.

pub mod access;
mod alarm_requests;
pub mod alarms;
pub mod backend;
pub mod client;
mod counters;
pub mod gateway;
mod handler;
mod line;
pub mod notify;
pub mod protocol;
mod server;
mod views;

use std::cell::RefCell;
use std::io;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::thread::JoinHandle;

pub use backend::{Backend, BackendError, IpcBackend, Snapshot};
pub use gateway::{Gateway, ServiceReport};

use crate::clock::{Clock, MonotonicClock};
use crate::config::socket::SocketConfig;
use crate::config::writer::SetpointLimits;
use crate::historian::Link;
use crate::shm::MAX_ZONES;

/// The running socket thread. Dropping it stops the thread and removes the socket file.
pub struct SocketHandle {
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    gateway: Option<Gateway>,
    thread: Option<JoinHandle<()>>,
    path: PathBuf,
}

impl SocketHandle {
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The door for other front ends (the HMI) into this socket's checks, alarms and audit.
    pub fn gateway(&self) -> Option<Gateway> {
        self.gateway.clone()
    }

    /// Stops the thread and waits for it.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let _ = std::fs::remove_file(&self.path);
    }
}

impl Drop for SocketHandle {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// Serves the control socket for `line_id` over iceoryx2 (its own node, role `control-socket`).
/// `start_events`: start-up alarms to raise (`alarm::START_EVENTS` bits, e.g. `state-lost`);
/// `historian`: where alarm transitions and audit records are kept and `history` is read.
pub fn spawn(
    cfg: SocketConfig,
    line_id: String,
    zones: usize,
    limits: SetpointLimits,
    start_events: u64,
    historian: Option<Link>,
) -> io::Result<SocketHandle> {
    let id = line_id.clone();
    spawn_with_clock(
        cfg,
        line_id,
        zones,
        limits,
        Box::new(MonotonicClock),
        start_events,
        historian,
        move || IpcBackend::open(&id).map_err(|e| e.to_string()),
    )
}

/// Serves the control socket over the backend `make` creates on the socket thread (iceoryx2
/// ports are not `Send`, so the backend must be born where it is used).
pub fn spawn_with_backend<B, F>(
    cfg: SocketConfig,
    line_id: String,
    zones: usize,
    limits: SetpointLimits,
    make: F,
) -> io::Result<SocketHandle>
where
    B: Backend + 'static,
    F: FnOnce() -> Result<B, String> + Send + 'static,
{
    spawn_with_clock(
        cfg,
        line_id,
        zones,
        limits,
        Box::new(MonotonicClock),
        0,
        None,
        make,
    )
}

/// [`spawn_with_backend`] with the wall clock given (the live one reads CLOCK_REALTIME).
// Every argument is one of the socket's own inputs; the two public wrappers above give the
// usual sets of them.
#[allow(clippy::too_many_arguments)]
pub fn spawn_with_clock<B, F>(
    cfg: SocketConfig,
    line_id: String,
    zones: usize,
    limits: SetpointLimits,
    clock: Box<dyn Clock>,
    start_events: u64,
    historian: Option<Link>,
    make: F,
) -> io::Result<SocketHandle>
where
    B: Backend + 'static,
    F: FnOnce() -> Result<B, String> + Send + 'static,
{
    if zones == 0 || zones > MAX_ZONES {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("zones must be 1–{MAX_ZONES}, got {zones}"),
        ));
    }
    SetpointLimits::new("limits", limits.min_pct, limits.max_pct).map_err(|e| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{}: {}", e.key, e.reason),
        )
    })?;
    let std_listener = bind(&cfg)?;
    let path = cfg.path.clone();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<Gateway, String>>();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let thread = std::thread::Builder::new()
        .name("control-socket".into())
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
            let backend = match make() {
                Ok(b) => b,
                Err(e) => {
                    let _ = ready_tx.send(Err(format!("backend: {e}")));
                    return;
                }
            };
            let local = tokio::task::LocalSet::new();
            local.block_on(&rt, async move {
                let listener = match tokio::net::UnixListener::from_std(std_listener) {
                    Ok(l) => l,
                    Err(e) => {
                        let _ = ready_tx.send(Err(format!("listener: {e}")));
                        return;
                    }
                };
                let mut line = line::Line::new(
                    backend,
                    line_id,
                    zones,
                    limits,
                    cfg.command_timeout,
                    cfg.persist_path.clone(),
                    clock,
                );
                line.alarms.raise_events(start_events);
                line.alarms.set_settle_traverses(cfg.fdd_settle_traverses);
                line.historian = historian;
                line.recipes = cfg.recipes.clone();
                let (gateway, gateway_server) =
                    gateway::channel(line.events.clone(), cfg.command_timeout);
                let ctx = Rc::new(handler::Ctx {
                    line: Rc::new(RefCell::new(line)),
                    command_lock: Default::default(),
                    slots: crate::identity::Accounting::new(cfg.connections),
                    counters: Default::default(),
                    history_slots: tokio::sync::Semaphore::new(handler::HISTORY_QUERIES),
                });
                let poll_every = cfg.poll_interval;
                let poller = {
                    let ctx = ctx.clone();
                    async move {
                        let mut tick = tokio::time::interval(poll_every);
                        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
                        loop {
                            tick.tick().await;
                            ctx.line.borrow_mut().poll();
                        }
                    }
                };
                let _ = ready_tx.send(Ok(gateway));
                tracing::info!(path = %cfg.path.display(), "control socket listening");
                let doors = gateway::serve(gateway_server, ctx.clone());
                let server = server::accept_loop(listener, Rc::new(cfg), ctx);
                tokio::select! {
                    _ = server => {}
                    _ = poller => {}
                    _ = doors => {}
                    _ = stop_rx => {}
                }
            });
        })?;
    let mut handle = SocketHandle {
        stop: Some(stop_tx),
        gateway: None,
        thread: Some(thread),
        path,
    };
    match ready_rx.recv() {
        Ok(Ok(gateway)) => {
            handle.gateway = Some(gateway);
            Ok(handle)
        }
        Ok(Err(e)) => {
            handle.shutdown();
            Err(io::Error::other(e))
        }
        Err(_) => {
            handle.shutdown();
            Err(io::Error::other("control socket thread ended during start"))
        }
    }
}

/// Binds the socket file with its group and mode. A leftover file from a crashed run is
/// removed; a live socket (something answers on it) is left alone and reported.
fn bind(cfg: &SocketConfig) -> io::Result<std::os::unix::net::UnixListener> {
    let path = &cfg.path;
    if let Ok(meta) = std::fs::symlink_metadata(path) {
        use std::os::unix::fs::FileTypeExt;
        if !meta.file_type().is_socket() {
            return Err(io::Error::new(
                io::ErrorKind::AlreadyExists,
                format!(
                    "{} exists and is not a socket; refusing to replace it",
                    path.display()
                ),
            ));
        }
        if std::os::unix::net::UnixStream::connect(path).is_ok() {
            return Err(io::Error::new(
                io::ErrorKind::AddrInUse,
                format!("{}: another control socket is serving here", path.display()),
            ));
        }
        std::fs::remove_file(path)?;
    }
    let l = std::os::unix::net::UnixListener::bind(path)
        .map_err(|e| io::Error::new(e.kind(), format!("bind {}: {e}", path.display())))?;
    let fix = || -> io::Result<()> {
        if let Some(gid) = cfg.group {
            std::os::unix::fs::chown(path, None, Some(gid))?;
        }
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(cfg.mode))?;
        l.set_nonblocking(true)
    };
    if let Err(e) = fix() {
        let _ = std::fs::remove_file(path);
        return Err(io::Error::new(
            e.kind(),
            format!("{}: set group/mode: {e}", path.display()),
        ));
    }
    Ok(l)
}
