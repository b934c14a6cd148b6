//! The in-process door into the control socket for other front ends (the web HMI): requests
//! from their own authenticated users go through the same checks, alarm model, command lock and
//! audit as a socket client's, carried out on the socket thread. The front end holds a
//! [`Gateway`] (`Send`, cheap to clone); the socket thread serves it with [`serve`].
//!
//! Calls are bounded (a full queue answers `busy`) and time-limited, so a front end can never
//! grow the socket thread's memory or wait on it forever.

use std::rc::Rc;
use std::sync::Arc;
use std::time::Duration;

use serde_json::Value;
use tokio::sync::{broadcast, mpsc, oneshot};

use super::backend::{Backend, Snapshot};
use super::handler::{self, Ctx};
pub use super::line::ServiceReport;
use super::protocol::{ErrorCode, ProtoError, Request};
use super::views;
use crate::identity::{Identity, Role};

/// Calls waiting for the socket thread at most; more are refused `busy`.
const QUEUE: usize = 64;

// A call is moved once into a queue of at most `QUEUE`: boxing the request would cost an
// allocation per call to save a few kB of queue.
#[allow(clippy::large_enum_variant)]
enum Call {
    Request {
        who: Identity,
        role: Role,
        req: Request,
        reply: oneshot::Sender<Result<Value, ProtoError>>,
    },
    /// A copy of the newest payloads and the alarm list (for metrics).
    Snapshot {
        reply: oneshot::Sender<(Box<Snapshot>, Value)>,
    },
    /// A service around the cycle reports its conditions and counters.
    Report(ServiceReport),
}

/// A front end's handle on the control socket thread.
#[derive(Clone)]
pub struct Gateway {
    calls: mpsc::Sender<Call>,
    events: broadcast::Sender<Arc<str>>,
    /// How long a call may wait for its answer (the socket's command timeout and a margin).
    timeout: Duration,
}

/// The socket thread's end.
pub(super) struct GatewayServer {
    calls: mpsc::Receiver<Call>,
}

pub(super) fn channel(
    events: broadcast::Sender<Arc<str>>,
    command_timeout: Duration,
) -> (Gateway, GatewayServer) {
    let (tx, rx) = mpsc::channel(QUEUE);
    let gw = Gateway {
        calls: tx,
        events,
        timeout: command_timeout * 2 + Duration::from_secs(1),
    };
    (gw, GatewayServer { calls: rx })
}

fn busy() -> ProtoError {
    ProtoError::new(ErrorCode::Busy, "the control socket is busy; try again")
}

fn gone() -> ProtoError {
    ProtoError::new(ErrorCode::Unavailable, "the control socket has stopped")
}

impl Gateway {
    /// Carries out one request as `who` in `role`. `subscribe` is not a request here: use
    /// [`Gateway::events`].
    pub async fn request(
        &self,
        who: Identity,
        role: Role,
        req: Request,
    ) -> Result<Value, ProtoError> {
        if matches!(req, Request::Subscribe) {
            return Err(ProtoError::new(
                ErrorCode::BadRequest,
                "subscribe is not served through the gateway; read its event stream",
            ));
        }
        let (reply, rx) = oneshot::channel();
        self.calls
            .try_send(Call::Request {
                who,
                role,
                req,
                reply,
            })
            .map_err(|e| match e {
                mpsc::error::TrySendError::Full(_) => busy(),
                mpsc::error::TrySendError::Closed(_) => gone(),
            })?;
        match tokio::time::timeout(self.timeout, rx).await {
            Ok(Ok(r)) => r,
            Ok(Err(_)) => Err(gone()),
            Err(_) => Err(ProtoError::new(
                ErrorCode::Timeout,
                "no answer from the control socket in time",
            )),
        }
    }

    /// The newest payloads and the `alarms` view.
    pub async fn snapshot(&self) -> Result<(Box<Snapshot>, Value), ProtoError> {
        let (reply, rx) = oneshot::channel();
        self.calls
            .try_send(Call::Snapshot { reply })
            .map_err(|_| busy())?;
        match tokio::time::timeout(self.timeout, rx).await {
            Ok(Ok(r)) => Ok(r),
            _ => Err(gone()),
        }
    }

    /// Hands the socket a service's conditions and counters, never waiting: a full queue drops
    /// the report (the service reports again), false then.
    pub fn report(&self, report: ServiceReport) -> bool {
        self.calls.try_send(Call::Report(report)).is_ok()
    }

    /// The socket's event stream (`traverse` and `alarm` events, one JSON line each).
    pub fn events(&self) -> broadcast::Receiver<Arc<str>> {
        self.events.subscribe()
    }
}

/// Serves gateway calls on the socket thread until every [`Gateway`] is dropped.
pub(super) async fn serve<B: Backend + 'static>(mut server: GatewayServer, ctx: Rc<Ctx<B>>) {
    while let Some(call) = server.calls.recv().await {
        match call {
            Call::Request {
                who,
                role,
                req,
                reply,
            } => {
                let ctx = ctx.clone();
                tokio::task::spawn_local(async move {
                    let r = handler::handle(&ctx, &who, role, req).await;
                    let _ = reply.send(r);
                });
            }
            Call::Snapshot { reply } => {
                let line = ctx.line.borrow();
                let snap = Box::new(line.snapshot().clone());
                let _ = reply.send((snap, views::alarms(&line.alarms, line.snapshot())));
            }
            Call::Report(r) => {
                ctx.line.borrow_mut().services.insert(r.service, r);
            }
        }
    }
    // No front end left: park, so the socket's select! keeps serving its own clients.
    std::future::pending::<()>().await
}
