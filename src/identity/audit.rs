//! The audit trail: every change with who made it, in which role, what changed from what to
//! what, and the outcome; and every connection refused for access. Tracing events with target
//! `filmcd::audit`, so the log configuration can route them apart (journald: `F_PEER_UID`…).

use super::{Identity, Role};

/// One change a principal asked for, as it ended.
#[derive(Debug, Clone, Copy)]
pub struct AuditRecord<'a> {
    pub who: &'a Identity,
    pub role: Role,
    /// The kind of change ("set-zone-mode", "hold", …).
    pub change: &'a str,
    /// What it applied to (zones "3-9", "line", an alarm name).
    pub what: &'a str,
    pub old: &'a str,
    pub new: &'a str,
    /// "applied", or the refusal's code.
    pub outcome: &'a str,
}

impl AuditRecord<'_> {
    pub fn log(&self) {
        let r = self;
        match r.who {
            Identity::Local(p) => tracing::info!(
                target: "filmcd::audit",
                peer_uid = p.uid, peer_pid = p.pid, role = r.role.name(), change = r.change,
                what = r.what, old = r.old, new = r.new, outcome = r.outcome,
                "operator change"
            ),
            Identity::User(u) => tracing::info!(
                target: "filmcd::audit",
                user = %u.name, front_end = u.front_end, remote = ?u.remote, role = r.role.name(),
                change = r.change, what = r.what, old = r.old, new = r.new, outcome = r.outcome,
                "operator change"
            ),
            Identity::Service(s) => tracing::info!(
                target: "filmcd::audit",
                service = *s, role = r.role.name(), change = r.change, what = r.what,
                old = r.old, new = r.new, outcome = r.outcome,
                "operator change"
            ),
        }
    }
}

/// A connection turned away before any request: not a member of any role, or no slot left.
pub fn refused_connection(who: &Identity, reason: &str) {
    match who {
        Identity::Local(p) => tracing::warn!(
            target: "filmcd::audit",
            peer_uid = p.uid, peer_gid = p.gid, peer_pid = p.pid, reason,
            "connection refused"
        ),
        Identity::User(u) => tracing::warn!(
            target: "filmcd::audit",
            user = %u.name, front_end = u.front_end, remote = ?u.remote, reason,
            "connection refused"
        ),
        Identity::Service(s) => tracing::warn!(
            target: "filmcd::audit", service = *s, reason, "connection refused"
        ),
    }
}
