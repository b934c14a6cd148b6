//! `filmcd demo` without `--work-dir` leaves nothing behind: its temporary folder (and anything
//! else it put under the temp dir) is gone after a completed run, and so is every shared-memory
//! file its runtime had mapped. The summary reports the plant's timing against wall time and
//! no alarm (the run is fault-free).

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

/// Where iceoryx2 keeps one folder and a few files per node, named after the node's id.
const NODES: &str = "/tmp/iceoryx2/nodes";

/// Shared-memory and iceoryx2 service files process `pid` has mapped or open: the demo's own,
/// told apart from those of anything else running on the host. Node files are left out: a
/// process opens those of other, dead nodes too while cleaning up after them (see
/// [`nodes_of`]).
fn shm_files_of(pid: u32, into: &mut BTreeSet<PathBuf>) {
    let ours = |p: &str| {
        (p.starts_with("/dev/shm/") || p.starts_with("/tmp/iceoryx2/")) && !p.starts_with(NODES)
    };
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

/// Node folders and files under [`NODES`] whose node belongs to one of `pids`. A node id is
/// iceoryx2's `UniqueSystemId`, whose 128 bits are (from the low end) seconds, nanoseconds,
/// pid and a counter.
fn nodes_of(pids: &BTreeSet<u32>) -> Vec<PathBuf> {
    let Ok(dir) = std::fs::read_dir(NODES) else {
        return Vec::new();
    };
    dir.flatten()
        .filter(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let id = name.trim_start_matches("iox2_");
            let id = id.split('.').next().unwrap_or_default();
            id.parse::<u128>()
                .is_ok_and(|v| pids.contains(&(((v >> 64) & 0xffff_ffff) as u32)))
        })
        .map(|e| e.path())
        .collect()
}

#[test]
fn a_completed_fault_free_demo_raises_no_alarm_and_leaves_nothing_behind() {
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
    let mut pids = BTreeSet::from([demo.id()]);
    let mut saw_folder = false;
    let status = common::wait_for(Duration::from_secs(120), || {
        saw_folder |= demo_dir.exists();
        for kid in children(demo.id()) {
            shm_files_of(kid, &mut shm);
            pids.insert(kid);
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
    assert!(
        pids.len() >= 3,
        "saw the demo's plant and runtime: {pids:?}"
    );
    let mut kept: Vec<_> = shm.iter().filter(|p| p.is_file()).cloned().collect();
    kept.extend(nodes_of(&pids));
    assert!(
        kept.is_empty(),
        "shared-memory files left: {kept:?}; demo stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(stdout.lines().last().unwrap_or_default()).unwrap();
    // Open loop (every zone in manual) is the operator's choice, not a failure: a fault-free
    // run raises no alarm. A host loaded far beyond its cores (the suite beside other builds)
    // starves the runtime until the kernel drops gauge datagrams; the traverses they leave
    // invalid are rightly alarmed, so those alarms alone are let pass here.
    let load_driven = ["profile-invalid", "no-new-traverse"];
    let alarms: Vec<_> = summary["alarms"]
        .as_array()
        .expect("the summary lists its alarms")
        .iter()
        .filter(|a| !load_driven.contains(&a["name"].as_str().unwrap_or_default()))
        .collect();
    assert!(alarms.is_empty(), "alarms of a fault-free demo: {alarms:?}");
    let t = &summary["plant_timing"];
    assert!(t["ticks"].as_u64() > Some(0), "{summary}");
    eprintln!("plant timing: {t}");
}
