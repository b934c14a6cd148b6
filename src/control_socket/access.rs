//! Who may do what: peer credentials (SO_PEERCRED) against the configured viewer and operator
//! uids/gids. Viewers read; operators also change. Root and the runtime's own user are always
//! operators: they can write the shared memory directly anyway.

use crate::config::socket::SocketConfig;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Viewer,
    Operator,
}

/// The process on the other end of a connection.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Peer {
    pub uid: u32,
    pub gid: u32,
    pub pid: Option<i32>,
    /// Supplementary groups, read from /proc at accept (empty if the peer is gone).
    pub groups: Vec<u32>,
}

impl Peer {
    pub fn from_stream(s: &tokio::net::UnixStream) -> std::io::Result<Self> {
        let c = s.peer_cred()?;
        let groups = c
            .pid()
            .map(|p| supplementary_groups(p, c.uid()))
            .unwrap_or_default();
        Ok(Self {
            uid: c.uid(),
            gid: c.gid(),
            pid: c.pid(),
            groups,
        })
    }

    fn in_any(&self, uids: &[u32], gids: &[u32]) -> bool {
        uids.contains(&self.uid)
            || gids.contains(&self.gid)
            || self.groups.iter().any(|g| gids.contains(g))
    }
}

/// The peer's role, or `None` for a peer that may not use the socket at all.
pub fn role(cfg: &SocketConfig, peer: &Peer) -> Option<Role> {
    // SAFETY: geteuid cannot fail and touches no memory.
    let own = unsafe { libc::geteuid() };
    if peer.uid == 0 || peer.uid == own || peer.in_any(&cfg.operator_uids, &cfg.operator_gids) {
        Some(Role::Operator)
    } else if peer.in_any(&cfg.viewer_uids, &cfg.viewer_gids) {
        Some(Role::Viewer)
    } else {
        None
    }
}

/// `Groups:` of /proc/<pid>/status. SO_PEERCRED carries the primary gid only; operators are
/// usually in the operator group as a supplementary one. The pid is the one at connect time;
/// a peer that exits at once yields no groups, which can only narrow its rights, and a pid
/// reused by another user's process is caught by comparing the effective uid.
fn supplementary_groups(pid: i32, uid: u32) -> Vec<u32> {
    let Ok(text) = std::fs::read_to_string(format!("/proc/{pid}/status")) else {
        return Vec::new();
    };
    let euid = text
        .lines()
        .find_map(|l| l.strip_prefix("Uid:"))
        .and_then(|u| u.split_whitespace().nth(1))
        .and_then(|u| u.parse::<u32>().ok());
    if euid != Some(uid) {
        return Vec::new();
    }
    text.lines()
        .find_map(|l| l.strip_prefix("Groups:"))
        .map(|g| {
            g.split_whitespace()
                .filter_map(|x| x.parse().ok())
                .collect()
        })
        .unwrap_or_default()
}
