//! `filmcd demo` leaves no orphans: on SIGTERM it ends the plant and the runtime and removes
//! its temporary folder; killed outright (SIGKILL, no destructor runs), its children still end,
//! through the kernel's parent-death signal.

mod common;

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// Pids whose parent is `ppid`, from /proc.
fn children(ppid: u32) -> Vec<u32> {
    let mut v = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        // "pid (comm) state ppid ...": comm may hold spaces, so split after its ')'.
        let Some(rest) = stat.rsplit_once(')').map(|(_, r)| r) else {
            continue;
        };
        if rest.split_whitespace().nth(1) == Some(&ppid.to_string()) {
            v.push(pid);
        }
    }
    v
}

/// Gone, or a zombie nobody has reaped yet (it has ended either way).
fn ended(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        Ok(stat) => stat
            .rsplit_once(')')
            .and_then(|(_, r)| r.split_whitespace().next())
            .is_some_and(|s| s == "Z" || s == "X"),
    }
}

fn start_demo() -> (Child, Vec<u32>) {
    common::plant_bin();
    let demo = Command::new(common::filmcd_bin())
        .args(["demo", "--json", "--duration", "100000"])
        .arg("--config-dir")
        .arg(common::repo().join("runtime-config"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let kids = common::wait_for(Duration::from_secs(10), || {
        let k = children(demo.id());
        (k.len() == 2).then_some(k)
    })
    .expect("the demo started its plant and runtime");
    // Into its loop: the runtime is up and writing.
    std::thread::sleep(Duration::from_secs(2));
    (demo, kids)
}

fn demo_dir(demo: &Child) -> PathBuf {
    std::env::temp_dir().join(format!("filmcd-demo-{}", demo.id()))
}

#[test]
fn sigterm_to_the_demo_ends_its_plant_and_runtime_and_removes_its_folder() {
    let (mut demo, kids) = start_demo();
    let dir = demo_dir(&demo);
    assert!(dir.exists());
    // SAFETY: kill(2) on a child of this test, not yet reaped.
    unsafe { libc::kill(demo.id() as i32, libc::SIGTERM) };
    let status = common::wait_for(Duration::from_secs(10), || demo.try_wait().unwrap())
        .expect("the demo ended on SIGTERM");
    assert!(!status.success(), "stopped, not completed");
    let gone = common::wait_for(Duration::from_secs(5), || {
        kids.iter().all(|&p| ended(p)).then_some(())
    });
    assert!(gone.is_some(), "children left running: {kids:?}");
    assert!(!dir.exists(), "{} left behind", dir.display());
}

#[test]
fn sigkill_of_the_demo_still_ends_its_children() {
    let (mut demo, kids) = start_demo();
    let dir = demo_dir(&demo);
    demo.kill().unwrap();
    demo.wait().unwrap();
    let gone = common::wait_for(Duration::from_secs(5), || {
        kids.iter().all(|&p| ended(p)).then_some(())
    });
    assert!(gone.is_some(), "children orphaned: {kids:?}");
    // Nothing ran in the demo to remove its folder: the test does.
    let _ = std::fs::remove_dir_all(dir);
}
