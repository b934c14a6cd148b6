//! The control socket of a running runtime (plant and runtime as processes) under hostile
//! viewers: 20 `subscribe` clients that never read and 200 idle connections, all under a
//! viewer's uid. An operator still puts a zone in manual promptly; a reading subscriber keeps
//! its events. Needs root (to connect under other uids); skipped otherwise.

mod common;

use std::os::unix::process::CommandExt;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use common::*;

const VIEWER: u32 = 65534;
const OPERATOR: u32 = 65533;
const GROUP: u32 = 65534;

fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions.
    unsafe { libc::geteuid() == 0 }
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

fn ctl_as(hil: &Hil, uid: u32, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_filmcdctl"))
        .arg("--socket")
        .arg(hil.path("control.sock"))
        .arg("--json")
        .args(args)
        .uid(uid)
        .gid(GROUP)
        .output()
        .unwrap()
}

/// A `sleep` under the viewer's uid holding `n` connections, each having sent `request` (empty:
/// nothing) and never reading: connected between fork and exec after dropping to that uid, so
/// the kernel records the viewer's credentials on each.
fn hold_as_viewer(hil: &Hil, n: usize, request: &'static [u8]) -> std::process::Child {
    let path = hil
        .path("control.sock")
        .into_os_string()
        .into_encoded_bytes();
    // SAFETY: sockaddr_un is plain data; zeroed is a valid (empty) address.
    let mut addr: libc::sockaddr_un = unsafe { std::mem::zeroed() };
    addr.sun_family = libc::AF_UNIX as libc::sa_family_t;
    assert!(path.len() < addr.sun_path.len());
    for (d, s) in addr.sun_path.iter_mut().zip(&path) {
        *d = *s as libc::c_char;
    }
    let mut cmd = Command::new("sleep");
    cmd.arg("120");
    // SAFETY: only async-signal-safe calls (setgroups, setgid, setuid, socket, connect, write)
    // between fork and exec, on memory prepared before the fork.
    unsafe {
        cmd.pre_exec(move || {
            let groups = [GROUP];
            if libc::setgroups(1, groups.as_ptr()) != 0
                || libc::setgid(GROUP) != 0
                || libc::setuid(VIEWER) != 0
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
                if !request.is_empty() {
                    libc::write(fd, request.as_ptr().cast(), request.len());
                }
            }
            Ok(())
        });
    }
    cmd.spawn().unwrap()
}

struct Holder(std::process::Child);

impl Drop for Holder {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn socket_stats(hil: &Hil) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_filmcdctl"))
        .arg("--socket")
        .arg(hil.path("control.sock"))
        .args(["--json", "stats"])
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_default();
    v["socket"].clone()
}

#[test]
fn silent_subscribers_and_idle_viewers_never_lock_an_operator_out() {
    if !is_root() {
        eprintln!("SKIPPED: needs root to connect under other uids");
        return;
    }
    if !others_can_run_filmcdctl() {
        eprintln!("SKIPPED: the build directory is not reachable by other users");
        return;
    }
    let mut hil = Hil::new("hostile", 10.0, 50.0);
    set(&mut hil.rt, "socket.group", GROUP.to_string());
    set(&mut hil.rt, "socket.viewer_uids", vec![VIEWER as i64]);
    set(&mut hil.rt, "socket.operator_uids", vec![OPERATOR as i64]);
    set(&mut hil.rt, "socket.max_connections", 64_i64);
    hil.write();
    // The viewer and the operator reach the socket through its folder.
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&hil.dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    let _plant = hil.start_plant(&[]);
    let _rt = hil.start_runtime(&["run"], "runtime");
    wait_for(Duration::from_secs(30), || {
        let out = ctl_as(&hil, OPERATOR, &["zones"]);
        out.status.success().then_some(())
    })
    .unwrap_or_else(|| panic!("socket never served zones: {}", hil.read("runtime.err")));

    // A subscriber that reads, as the runtime's own user (an engineer).
    let mut reader = filmcd::control_socket::client::Client::connect(
        &hil.path("control.sock"),
        Duration::from_secs(30),
    )
    .unwrap();
    reader
        .request(&serde_json::json!({"cmd": "subscribe"}))
        .unwrap()
        .unwrap();

    let _subscribers = Holder(hold_as_viewer(&hil, 20, b"{\"cmd\":\"subscribe\"}\n"));
    let _idle = Holder(hold_as_viewer(&hil, 200, b""));
    // Of 64 slots, 3 are kept for operators and engineers: the viewers fill the other 61.
    let viewers_share = 64 - 3;
    let mut s = serde_json::Value::Null;
    wait_for(Duration::from_secs(20), || {
        s = socket_stats(&hil);
        (s["open"]["viewer"] == viewers_share && s["refused_no_slot"].as_u64() >= Some(159))
            .then_some(())
    })
    .unwrap_or_else(|| panic!("the viewers never filled their share: {s}"));

    let t = Instant::now();
    let out = ctl_as(&hil, OPERATOR, &["manual", "7"]);
    let took = t.elapsed();
    assert!(out.status.success(), "operator locked out: {out:?}");
    eprintln!("operator's manual 7 answered in {took:?} with 220 hostile connections");
    assert!(
        took < Duration::from_secs(5),
        "manual 7 took {took:?} (the writer confirms within socket.command_timeout_s, 2 s)"
    );
    let zones = ctl_as(&hil, OPERATOR, &["zones"]);
    let v: serde_json::Value = serde_json::from_slice(&zones.stdout).unwrap();
    assert_eq!(v["zones"][6]["mode"], "manual", "{v}");

    // The reading subscriber still gets its traverses while 20 others never read.
    let t = Instant::now();
    loop {
        let ev = reader.read_line().expect("the reading subscriber's stream");
        if ev["event"] == "traverse" {
            break;
        }
        assert!(t.elapsed() < Duration::from_secs(30), "no traverse event");
    }
    let s = socket_stats(&hil);
    assert_eq!(s["open"]["viewer"], viewers_share, "{s}");
}
