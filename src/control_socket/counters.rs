//! What the socket did to its clients since start: admitted, refused, timed out, dropped. Kept
//! on the socket thread (plain cells, one thread) and shown in `stats` as `socket`.

use std::cell::Cell;

use serde_json::{Value, json};

use crate::identity::{Accounting, Role};

#[derive(Debug, Default)]
pub struct SocketCounters {
    pub accepted: Cell<u64>,
    /// Peers in no role.
    pub refused_unauthorised: Cell<u64>,
    /// No slot left for the peer's role (or the limit reached).
    pub refused_no_slot: Cell<u64>,
    /// Request connections closed for sending nothing within `idle_timeout_s`.
    pub idle_timeouts: Cell<u64>,
    /// Request connections closed because an answer could not be written within
    /// `write_timeout_s` (the client stopped reading).
    pub write_timeouts: Cell<u64>,
    /// Subscribers closed because an event could not be written within `write_timeout_s`.
    pub subscribers_dropped: Cell<u64>,
    /// Events a subscriber missed because it read too slowly (sent to it as `lagged`).
    pub events_lagged: Cell<u64>,
    /// Lines over `max_request_bytes` (the connection is closed).
    pub oversized_requests: Cell<u64>,
}

/// Adds one to a counter.
pub fn bump(c: &Cell<u64>) {
    c.set(c.get().saturating_add(1));
}

impl SocketCounters {
    /// The `socket` object of `stats`: these counters and the connections open per role.
    pub fn view(&self, slots: &Accounting) -> Value {
        let limits = slots.limits();
        json!({
            "open": {
                "viewer": slots.open(Role::Viewer),
                "operator": slots.open(Role::Operator),
                "engineer": slots.open(Role::Engineer),
            },
            "max_connections": limits.max,
            "reserved_operator_connections": limits.reserved_operator,
            "reserved_engineer_connections": limits.reserved_engineer,
            "accepted": self.accepted.get(),
            "refused_unauthorised": self.refused_unauthorised.get(),
            "refused_no_slot": self.refused_no_slot.get(),
            "idle_timeouts": self.idle_timeouts.get(),
            "write_timeouts": self.write_timeouts.get(),
            "subscribers_dropped": self.subscribers_dropped.get(),
            "events_lagged": self.events_lagged.get(),
            "oversized_requests": self.oversized_requests.get(),
        })
    }
}
