//! The socket's peer as an [`Identity`]: its kernel credentials at connect (SO_PEERCRED,
//! SO_PEERGROUPS). What the identity may do is decided in `crate::identity`.

use crate::identity::{Identity, LocalPeer};

/// The process on the other end of `s`.
pub fn identity_of(s: &tokio::net::UnixStream) -> std::io::Result<Identity> {
    use std::os::fd::AsRawFd;
    let c = s.peer_cred()?;
    Ok(Identity::Local(LocalPeer {
        uid: c.uid(),
        gid: c.gid(),
        groups: peer_groups(s.as_raw_fd())?,
        pid: c.pid(),
    }))
}

/// The peer's supplementary groups as the kernel recorded them at connect (SO_PEERGROUPS,
/// Linux 4.13+), like SO_PEERCRED's uid and gid: no lookup by pid, so a peer that exits or a pid
/// reused by another process cannot change the answer.
///
/// A kernel without SO_PEERGROUPS (ENOPROTOOPT) gives no groups, with a warning logged once:
/// the peer is then judged by its uid and primary gid alone, which can only narrow its rights,
/// never widen them; refusing every connection instead would lock out even uid-listed operators.
fn peer_groups(fd: std::os::fd::RawFd) -> std::io::Result<Vec<u32>> {
    // Start with room for many groups; the kernel says how many it has if that is too few.
    let mut groups: Vec<libc::gid_t> = vec![0; 64];
    loop {
        let mut len = (groups.len() * size_of::<libc::gid_t>()) as libc::socklen_t;
        // SAFETY: `groups` is a live buffer of `len` bytes; the kernel writes at most `len`
        // bytes and stores the length it wrote (or needs, on ERANGE) in `len`.
        let rc = unsafe {
            libc::getsockopt(
                fd,
                libc::SOL_SOCKET,
                libc::SO_PEERGROUPS,
                groups.as_mut_ptr().cast(),
                &mut len,
            )
        };
        let n = len as usize / size_of::<libc::gid_t>();
        if rc == 0 {
            groups.truncate(n);
            return Ok(groups);
        }
        let e = std::io::Error::last_os_error();
        match e.raw_os_error() {
            Some(libc::ERANGE) if n > groups.len() => groups.resize(n, 0),
            Some(libc::ENOPROTOOPT) => {
                static WARNED: std::sync::Once = std::sync::Once::new();
                WARNED.call_once(|| {
                    tracing::warn!(
                        "control socket: the kernel has no SO_PEERGROUPS; peers are judged by uid and primary gid only"
                    )
                });
                return Ok(Vec::new());
            }
            _ => return Err(e),
        }
    }
}
