//! The systemd notifications reach `NOTIFY_SOCKET` with the protocol's assignments. One test in
//! its own binary: it sets the process environment, which no other thread may read meanwhile.

use std::os::unix::net::UnixDatagram;
use std::time::Duration;

use filmcd::control_socket::notify;

#[test]
fn ready_watchdog_and_stopping_reach_the_notify_socket() {
    let dir = std::env::temp_dir().join(format!("filmcd-notify-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("notify.sock");
    let _ = std::fs::remove_file(&path);
    let sock = UnixDatagram::bind(&path).unwrap();
    sock.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    // SAFETY: this binary's only test, before any thread of its own is started.
    unsafe {
        std::env::set_var("NOTIFY_SOCKET", &path);
        std::env::set_var("WATCHDOG_USEC", "3000000");
        std::env::remove_var("WATCHDOG_PID");
    }
    let mut buf = [0u8; 256];
    let mut next = || {
        let n = sock.recv(&mut buf).unwrap();
        String::from_utf8_lossy(&buf[..n]).trim_end().to_string()
    };
    notify::ready().unwrap();
    assert_eq!(next(), "READY=1");
    notify::watchdog().unwrap();
    assert_eq!(next(), "WATCHDOG=1");
    notify::stopping().unwrap();
    assert_eq!(next(), "STOPPING=1");
    assert_eq!(notify::watchdog_interval(), Some(Duration::from_secs(3)));
    // SAFETY: as above.
    unsafe { std::env::set_var("WATCHDOG_PID", "1") };
    assert_eq!(
        notify::watchdog_interval(),
        None,
        "another process's watchdog"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
