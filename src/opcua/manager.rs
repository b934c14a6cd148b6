//! The node manager of the line's namespace: the crate's in-memory address space for reads,
//! browse and subscriptions, and writes of a zone's mode or manual setpoint carried out as the
//! session's user through the control socket's gateway — the same checks, command lock and
//! audit trail as `filmcdctl manual` / `auto` / `setpoint`.

use std::sync::Arc;
use std::sync::atomic::Ordering;

use async_trait::async_trait;
use tokio::sync::Notify;
use ua::server::address_space::AddressSpace;
use ua::server::diagnostics::NamespaceMetadata;
use ua::server::node_manager::memory::{
    InMemoryNodeManager, InMemoryNodeManagerImpl, InMemoryNodeManagerImplBuilder,
};
use ua::server::node_manager::{ParsedWriteValue, RequestContext, ServerContext, WriteNode};
use ua::sync::RwLock;
use ua::types::{AttributeId, StatusCode, Variant};

use super::Health;
use super::auth::{UsersAuth, identity};
use super::space::{LineSpace, NAMESPACE_URI, Writable};
use crate::control_socket::Gateway;
use crate::control_socket::protocol::{
    ErrorCode, ProtoError, Request, SetZoneMode, SetZoneSetpoint, ZoneSpec,
};
use filmcd_core::zone::ZoneMode;

pub type LineNodeManager = InMemoryNodeManager<LineNodes>;

/// What the node manager needs at build time, when the server assigns the namespace index.
pub struct LineNodesBuilder {
    pub line_id: String,
    pub zones: usize,
    pub lanes: usize,
    pub gateway: Gateway,
    pub auth: Arc<UsersAuth>,
    pub health: Arc<Health>,
    pub refresh: Arc<Notify>,
}

pub struct LineNodes {
    pub space: Arc<LineSpace>,
    namespace: NamespaceMetadata,
    gateway: Gateway,
    auth: Arc<UsersAuth>,
    health: Arc<Health>,
    refresh: Arc<Notify>,
}

impl InMemoryNodeManagerImplBuilder for LineNodesBuilder {
    type Impl = LineNodes;

    fn build(self, context: ServerContext, address_space: &mut AddressSpace) -> LineNodes {
        let ns = context
            .type_tree
            .write()
            .namespaces_mut()
            .add_namespace(NAMESPACE_URI);
        address_space.add_namespace(NAMESPACE_URI, ns);
        let space = LineSpace::new(ns, &self.line_id, self.zones, self.lanes);
        space.insert(address_space);
        LineNodes {
            space: Arc::new(space),
            namespace: NamespaceMetadata {
                namespace_uri: NAMESPACE_URI.to_string(),
                namespace_index: ns,
                ..Default::default()
            },
            gateway: self.gateway,
            auth: self.auth,
            health: self.health,
            refresh: self.refresh,
        }
    }
}

/// The OPC UA status for a refusal of the control socket.
fn status_of(e: &ProtoError) -> StatusCode {
    match e.code {
        ErrorCode::Forbidden | ErrorCode::Unauthorised => StatusCode::BadUserAccessDenied,
        ErrorCode::OutOfRange => StatusCode::BadOutOfRange,
        ErrorCode::NotManual | ErrorCode::Refused => StatusCode::BadInvalidState,
        ErrorCode::BadArgument | ErrorCode::BadRequest => StatusCode::BadInvalidArgument,
        ErrorCode::Busy => StatusCode::BadTooManyOperations,
        ErrorCode::Timeout => StatusCode::BadTimeout,
        ErrorCode::Unavailable => StatusCode::BadResourceUnavailable,
        _ => StatusCode::BadInternalError,
    }
}

/// The socket request a written value asks for, or the status refusing it.
fn request_for(zone: usize, what: Writable, v: &Variant) -> Result<Request, StatusCode> {
    let zones = ZoneSpec::One(zone as u64 + 1);
    match (what, v) {
        (Writable::Mode, Variant::String(s)) => {
            let mode = match s.as_ref() {
                "auto" => ZoneMode::Auto,
                "manual" => ZoneMode::Manual,
                _ => return Err(StatusCode::BadOutOfRange),
            };
            Ok(Request::SetZoneMode(SetZoneMode { zones, mode }))
        }
        (Writable::ManualSetpoint, Variant::Double(x)) => {
            Ok(Request::SetZoneSetpoint(SetZoneSetpoint {
                zones,
                setpoint_pct: *x,
            }))
        }
        (Writable::ManualSetpoint, Variant::Float(x)) => {
            Ok(Request::SetZoneSetpoint(SetZoneSetpoint {
                zones,
                setpoint_pct: f64::from(*x),
            }))
        }
        _ => Err(StatusCode::BadTypeMismatch),
    }
}

impl LineNodes {
    async fn write_one(&self, ctx: &RequestContext, w: &ParsedWriteValue) -> StatusCode {
        let Some((zone, what)) = self.space.writable(&w.node_id) else {
            return StatusCode::BadNotWritable;
        };
        if w.attribute_id != AttributeId::Value {
            return StatusCode::BadNotWritable;
        }
        if !w.index_range.is_none() {
            return StatusCode::BadWriteNotSupported;
        }
        // Anonymous sessions read only; the socket's role check refuses viewers.
        let Some(role) = self.auth.role(&ctx.token) else {
            return StatusCode::BadUserAccessDenied;
        };
        let Some(v) = &w.value.value else {
            return StatusCode::BadTypeMismatch;
        };
        let req = match request_for(zone, what, v) {
            Ok(r) => r,
            Err(s) => return s,
        };
        match self
            .gateway
            .request(identity(&ctx.token.0), role, req)
            .await
        {
            Ok(_) => StatusCode::Good,
            Err(e) => {
                tracing::info!(user = %ctx.token.0, code = e.code.as_str(), "opcua: write refused: {}", e.message);
                status_of(&e)
            }
        }
    }
}

#[async_trait]
impl InMemoryNodeManagerImpl for LineNodes {
    async fn init(&self, _address_space: &mut AddressSpace, _context: ServerContext) {}

    fn name(&self) -> &str {
        "filmcd-line"
    }

    fn namespaces(&self) -> Vec<NamespaceMetadata> {
        vec![self.namespace.clone()]
    }

    async fn write(
        &self,
        context: &RequestContext,
        _address_space: &RwLock<AddressSpace>,
        nodes_to_write: &mut [&mut WriteNode],
    ) -> Result<(), StatusCode> {
        let mut applied = false;
        for w in nodes_to_write.iter_mut() {
            let s = self.write_one(context, w.value()).await;
            let counter = if s.is_good() {
                applied = true;
                &self.health.writes_applied
            } else {
                &self.health.writes_refused
            };
            counter.fetch_add(1, Ordering::Relaxed);
            w.set_status(s);
        }
        if applied {
            // The new mode or setpoint shows without waiting for the next traverse.
            self.refresh.notify_one();
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ua::types::UAString;

    #[test]
    fn writes_become_the_sockets_requests_or_a_status() {
        let mode = request_for(
            6,
            Writable::Mode,
            &Variant::String(UAString::from("manual")),
        );
        assert!(matches!(
            mode,
            Ok(Request::SetZoneMode(SetZoneMode {
                zones: ZoneSpec::One(7),
                mode: ZoneMode::Manual
            }))
        ));
        let sp = request_for(0, Writable::ManualSetpoint, &Variant::Double(42.5));
        assert!(matches!(
            sp,
            Ok(Request::SetZoneSetpoint(SetZoneSetpoint { zones: ZoneSpec::One(1), setpoint_pct })) if setpoint_pct == 42.5
        ));
        assert_eq!(
            request_for(0, Writable::Mode, &Variant::String(UAString::from("off"))).err(),
            Some(StatusCode::BadOutOfRange)
        );
        assert_eq!(
            request_for(
                0,
                Writable::ManualSetpoint,
                &Variant::String(UAString::from("1"))
            )
            .err(),
            Some(StatusCode::BadTypeMismatch)
        );
        assert_eq!(
            status_of(&ProtoError::new(ErrorCode::Forbidden, "")),
            StatusCode::BadUserAccessDenied
        );
        assert_eq!(
            status_of(&ProtoError::new(ErrorCode::NotManual, "")),
            StatusCode::BadInvalidState
        );
    }
}
