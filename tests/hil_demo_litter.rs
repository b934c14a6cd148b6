//! `filmcd demo` without `--work-dir` leaves nothing behind: its temporary folder (and anything
//! else it put under the temp dir) is gone after a completed run, and so is every shared-memory
//! file its runtime had mapped. The summary reports the plant's timing against wall time.

mod common;

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::process::{Command, Stdio};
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
        let Some(rest) = stat.rsplit_once(')').map(|(_, r)| r) else {
            continue;
        };
        if rest.split_whitespace().nth(1) == Some(&ppid.to_string()) {
            v.push(pid);
        }
    }
    v
}

/// Shared-memory and iceoryx2 files process `pid` has mapped or open: the demo's own, told
/// apart from those of anything else running on the host.
fn shm_files_of(pid: u32, into: &mut BTreeSet<PathBuf>) {
    let ours = |p: &str| p.starts_with("/dev/shm/") || p.starts_with("/tmp/iceoryx2/");
    if let Ok(maps) = std::fs::read_to_string(format!("/proc/{pid}/maps")) {
        for l in maps.lines() {
            if let Some(p) = l.split_whitespace().nth(5).filter(|p| ours(p)) {
                into.insert(PathBuf::from(p));
            }
        }
    }
    if let Ok(fds) = std::fs::read_dir(format!("/proc/{pid}/fd")) {
        for fd in fds.flatten() {
            if let Ok(t) = std::fs::read_link(fd.path())
                && ours(&t.to_string_lossy())
            {
                into.insert(t);
            }
        }
    }
}

#[test]
fn a_completed_demo_removes_its_temp_folder_and_shared_memory() {
    common::plant_bin();
    let tmp = std::env::temp_dir().join(common::unique("litter"));
    std::fs::create_dir_all(&tmp).unwrap();
    let mut demo = Command::new(common::filmcd_bin())
        .args(["demo", "--json", "--duration", "120", "--time-scale", "30"])
        .arg("--config-dir")
        .arg(common::repo().join("runtime-config"))
        // Everything the demo and its children put under the temp dir lands here.
        .env("TMPDIR", &tmp)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let demo_dir = tmp.join(format!("filmcd-demo-{}", demo.id()));
    let mut shm = BTreeSet::new();
    let mut saw_folder = false;
    let status = common::wait_for(Duration::from_secs(120), || {
        saw_folder |= demo_dir.exists();
        for kid in children(demo.id()) {
            shm_files_of(kid, &mut shm);
        }
        std::thread::sleep(Duration::from_millis(100));
        demo.try_wait().unwrap()
    })
    .expect("the demo completed");
    let out = demo.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        status.success(),
        "demo failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(saw_folder, "the demo never made {}", demo_dir.display());
    assert!(
        shm.iter().any(|p| p.starts_with("/dev/shm")),
        "the runtime mapped no shared memory?"
    );
    let left: Vec<_> = std::fs::read_dir(&tmp)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    assert!(left.is_empty(), "left under the temp dir: {left:?}");
    let _ = std::fs::remove_dir(&tmp);
    // The runtime's nodes remove their services' files when they end.
    let kept: Vec<_> = shm.iter().filter(|p| p.exists()).collect();
    assert!(kept.is_empty(), "shared-memory files left: {kept:?}");
    let summary: serde_json::Value =
        serde_json::from_str(stdout.lines().last().unwrap_or_default()).unwrap();
    let t = &summary["plant_timing"];
    assert!(t["ticks"].as_u64() > Some(0), "{summary}");
    eprintln!("plant timing: {t}");
}
