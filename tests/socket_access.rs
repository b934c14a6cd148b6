//! Access control end to end: `filmcdctl` run under other uids against a socket owned by a
//! configured group. Needs root (to run clients as other users); skipped otherwise.

mod socket_common;

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::os::unix::process::CommandExt;
use std::process::{Command, Output};

use filmcd::control_socket::SetpointLimits;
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
