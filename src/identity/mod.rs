//! Who is on the other end of a front end, what they may do, how many of each may be connected,
//! and the audit record of what they changed. One module for every front end: the control
//! socket (local processes by their kernel credentials), the web HMI and OPC UA sessions (users
//! of the one users file, [`users`], authenticated by those front ends), so that roles, reserved
//! connection slots and audit records mean the same everywhere.
//!
//! Below the front ends in the dependency order: nothing here knows a socket, a protocol or the
//! line; the front end turns its credentials into an [`Identity`], asks [`RoleMap::role_of`]
//! and [`Accounting::admit`], checks each request with [`Role::may`], and logs changes with
//! [`AuditRecord`].

mod accounting;
mod audit;
mod roles;
pub mod users;

pub use accounting::{Accounting, AdmitError, ConnectionLimits, LimitsError, Slot};
pub use audit::{AuditRecord, refused_connection};
pub use roles::{Members, Permission, Role, RoleMap};

use std::fmt;

/// The principal behind one connection or request.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum Identity {
    /// A local process, as the kernel reported it at connect (Unix socket credentials).
    Local(LocalPeer),
    /// A user who logged in to a front end with a password (the web HMI, OPC UA).
    User(UserPeer),
    /// A front end reading on its own behalf (the HMI's live feed); never makes changes.
    Service(&'static str),
}

/// A logged-in user of a front end, with where they connected from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UserPeer {
    pub name: String,
    /// Which front end authenticated them ("hmi", "opcua").
    pub front_end: &'static str,
    pub remote: Option<std::net::SocketAddr>,
}

/// Kernel-reported credentials of a local peer (SO_PEERCRED, SO_PEERGROUPS).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LocalPeer {
    pub uid: u32,
    pub gid: u32,
    /// Supplementary groups at connect time.
    pub groups: Vec<u32>,
    /// `None` when the peer is in another pid namespace.
    pub pid: Option<i32>,
}

impl LocalPeer {
    fn in_any(&self, m: &Members) -> bool {
        m.uids.contains(&self.uid)
            || m.gids.contains(&self.gid)
            || self.groups.iter().any(|g| m.gids.contains(g))
    }
}

impl Identity {
    /// The uid of a local peer (events carry it); `None` for principals without one.
    pub fn uid(&self) -> Option<u32> {
        match self {
            Identity::Local(p) => Some(p.uid),
            Identity::User(_) | Identity::Service(_) => None,
        }
    }
}

impl fmt::Display for Identity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Identity::Local(p) => write!(f, "uid {}", p.uid),
            Identity::User(u) => write!(f, "{} user {}", u.front_end, u.name),
            Identity::Service(s) => write!(f, "service {s}"),
        }
    }
}
