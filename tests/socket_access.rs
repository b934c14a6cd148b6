//! Access control end to end: `filmcdctl` run under other uids against a socket owned by a
//! configured group. Needs root (to run clients as other users); skipped otherwise.

mod socket_common;

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::os::unix::process::CommandExt;
use std::process::{Command, Output};

use filmcd::config::writer::SetpointLimits;
use socket_common::{Harness, start_with};

const NOBODY: u32 = 65534;
const NOGROUP: u32 = 65534;

fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions.
    unsafe { libc::geteuid() == 0 }
}

fn ctl_as(h: &Harness, uid: u32, gid: u32, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_filmcdctl"))
        .arg("--socket")
        .arg(h.path())
        .args(args)
        .uid(uid)
        .gid(gid)
        .output()
        .unwrap()
}

fn start_for(tune: impl FnOnce(&mut filmcd::config::socket::RawSocket)) -> Harness {
    start_with(SetpointLimits::FULL, |r| {
        r.group = NOGROUP.to_string();
        tune(r);
    })
}

/// Whether another user can reach and run filmcdctl (a checkout under a private home cannot).
fn others_can_run_filmcdctl() -> bool {
    use std::os::unix::fs::PermissionsExt;
    let bin = std::path::Path::new(env!("CARGO_BIN_EXE_filmcdctl"));
    bin.ancestors().all(|p| {
        std::fs::metadata(p)
            .map(|m| m.permissions().mode() & 0o001 != 0)
            .unwrap_or(false)
    })
}

macro_rules! root_only {
    () => {
        if !is_root() {
            eprintln!("skipped: needs root to run clients under other uids");
            return;
        }
        if !others_can_run_filmcdctl() {
            eprintln!("skipped: the build directory is not reachable by other users, so no client can run under another uid");
            return;
        }
    };
}

#[test]
fn socket_file_has_configured_group_and_mode() {
    root_only!();
    let h = start_for(|_| {});
    let m = std::fs::metadata(h.path()).unwrap();
    assert_eq!(m.gid(), NOGROUP);
    assert_eq!(m.permissions().mode() & 0o777, 0o660);
}

#[test]
fn unlisted_peer_is_unauthorised() {
    root_only!();
    let h = start_for(|_| {});
    let out = ctl_as(&h, NOBODY, NOGROUP, &["status"]);
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("unauthorised"),
        "{out:?}"
    );
}

#[test]
fn peer_outside_the_socket_group_cannot_connect() {
    root_only!();
    let h = start_for(|r| r.viewer_uids = vec![65533]);
    // uid 65533 is a viewer by uid but not in the socket's group: the file mode stops it first.
    let out = ctl_as(&h, 65533, 65533, &["status"]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
}

#[test]
fn viewer_reads_but_may_not_change() {
    root_only!();
    let h = start_for(|r| r.viewer_uids = vec![NOBODY as i64]);
    let out = ctl_as(&h, NOBODY, NOGROUP, &["zones"]);
    assert_eq!(out.status.code(), Some(0), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stdout).contains("zone"));
    let out = ctl_as(&h, NOBODY, NOGROUP, &["hold"]);
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("forbidden"),
        "{out:?}"
    );
    let out = ctl_as(&h, NOBODY, NOGROUP, &["ack", "all"]);
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    let out = ctl_as(
        &h,
        NOBODY,
        NOGROUP,
        &["shelve", "gauge-stale", "--for", "5"],
    );
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("forbidden"),
        "{out:?}"
    );
    assert!(h.sent().is_empty());
    assert_eq!(h.line.lock().unwrap().writer.holding, 0);
}

#[test]
fn operator_by_group_may_change() {
    root_only!();
    let h = start_for(|r| r.operator_gids = vec![NOGROUP as i64]);
    let out = ctl_as(&h, NOBODY, NOGROUP, &["manual", "7", "--setpoint", "48.5"]);
    assert_eq!(out.status.code(), Some(0), "{out:?}");
    let l = h.line.lock().unwrap();
    assert_eq!(l.writer.mode[6], filmcd::shm::ZONE_MANUAL);
    assert_eq!(l.writer.manual_pct[6], 48.5);
}

#[test]
fn operator_by_supplementary_group_may_change() {
    root_only!();
    let h = start_for(|r| r.operator_gids = vec![NOGROUP as i64]);
    // Primary gid 65533, operator only through the supplementary group: the socket reports it
    // (SO_PEERGROUPS). std's `uid()` would clear supplementary groups, so drop them by hand.
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_filmcdctl"));
    cmd.arg("--socket")
        .arg(h.path())
        .args(["manual", "9", "--setpoint", "47.5"]);
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            let groups = [NOGROUP];
            if libc::setgroups(1, groups.as_ptr()) != 0
                || libc::setgid(65533) != 0
                || libc::setuid(NOBODY) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let out = cmd.output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{out:?}");
    let l = h.line.lock().unwrap();
    assert_eq!(l.writer.mode[8], filmcd::shm::ZONE_MANUAL);
    assert_eq!(l.writer.manual_pct[8], 47.5);
}

/// A process under uid `NOBODY` (group `NOGROUP`) holding `n` idle connections to the socket:
/// the connections are made between fork and exec, after dropping to that uid, so the kernel
/// records the viewer's credentials on each; `sleep` then keeps them open.
fn idle_connections_as_nobody(h: &Harness, n: usize) -> std::process::Child {
    let path = h.path().as_os_str().as_encoded_bytes().to_vec();
    // SAFETY: sockaddr_un is plain data; zeroed is a valid (empty) address.
    let mut addr: libc::sockaddr_un = unsafe { std::mem::zeroed() };
    addr.sun_family = libc::AF_UNIX as libc::sa_family_t;
    assert!(path.len() < addr.sun_path.len());
    for (d, s) in addr.sun_path.iter_mut().zip(&path) {
        *d = *s as libc::c_char;
    }
    let mut cmd = Command::new("sleep");
    cmd.arg("60");
    // SAFETY: only async-signal-safe calls (setgroups, setgid, setuid, socket, connect) between
    // fork and exec, on memory prepared before the fork.
    unsafe {
        cmd.pre_exec(move || {
            let groups = [NOGROUP];
            if libc::setgroups(1, groups.as_ptr()) != 0
                || libc::setgid(NOGROUP) != 0
                || libc::setuid(NOBODY) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            for _ in 0..n {
                // Without SOCK_CLOEXEC: `sleep` inherits and holds the connection.
                let fd = libc::socket(libc::AF_UNIX, libc::SOCK_STREAM, 0);
                let len = size_of::<libc::sockaddr_un>() as libc::socklen_t;
                if fd < 0 || libc::connect(fd, (&raw const addr).cast(), len) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
            Ok(())
        });
    }
    cmd.spawn().unwrap()
}

#[test]
fn idle_viewers_at_their_limit_leave_room_for_an_operator() {
    root_only!();
    const OPERATOR: u32 = 65533;
    let h = start_for(|r| {
        r.viewer_uids = vec![NOBODY as i64];
        r.operator_uids = vec![OPERATOR as i64];
        r.max_connections = 23;
        r.reserved_operator_connections = 2;
        r.reserved_engineer_connections = 1;
    });
    let mut holder = idle_connections_as_nobody(&h, 20);
    // Once the server has admitted the 20, the next viewer is refused.
    let t = std::time::Instant::now();
    let refused = loop {
        let out = ctl_as(&h, NOBODY, NOGROUP, &["status"]);
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        if out.status.code() == Some(1) && stderr.contains("too-many-connections") {
            break stderr;
        }
        assert!(
            t.elapsed() < std::time::Duration::from_secs(10),
            "a 21st viewer was never refused: {out:?}"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    assert!(refused.contains("viewer"), "{refused}");
    let out = ctl_as(&h, OPERATOR, NOGROUP, &["hold"]);
    let _ = holder.kill();
    let _ = holder.wait();
    assert_eq!(out.status.code(), Some(0), "{out:?}");
    assert_eq!(h.line.lock().unwrap().writer.holding, 1);
}
