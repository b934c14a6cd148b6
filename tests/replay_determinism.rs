//! Same recorded inputs → bit-identical outputs. A live HIL run (plant and runtime as separate
//! processes, an observer process subscribed throughout, operator commands on the way) records
//! its inputs for 10,000 cycles; replaying the recording twice, and comparing with what the live
//! run published, must give the same bytes for every published sample.

mod common;

use std::collections::BTreeMap;
use std::process::Command as Proc;
use std::time::Duration;

use common::*;
use filmcd::ipc::Ipc;
use filmcd::shm::{Command, LaneProfile, Setpoints, WriterStatus, topic};

type Dump = BTreeMap<(u8, u64), Vec<u8>>;

fn read_dump(path: &std::path::Path) -> (Dump, usize) {
    let b = std::fs::read(path).unwrap();
    let (mut m, mut n, mut at) = (Dump::new(), 0, 0);
    while at < b.len() {
        let code = b[at];
        let cycle = u64::from_le_bytes(b[at + 1..at + 9].try_into().unwrap());
        let len = u32::from_le_bytes(b[at + 9..at + 13].try_into().unwrap()) as usize;
        m.insert((code, cycle), b[at + 13..at + 13 + len].to_vec());
        at += 13 + len;
        n += 1;
    }
    (m, n)
}

#[test]
fn replay_of_a_10000_cycle_recording_is_bit_identical_to_the_live_run() {
    let hil = Hil::new("det", 2.0, 50.0);
    let _plant = hil.start_plant(&[]);
    let (rec, live) = (hil.path("inputs.rec"), hil.path("live.dump"));
    let mut rt = hil.start_runtime(
        &[
            "run",
            "--max-cycles",
            "10000",
            "--record",
            rec.to_str().unwrap(),
            "--dump",
            live.to_str().unwrap(),
        ],
        "runtime",
    );

    // An observer in this process: subscribes to every topic and only reads.
    let ipc = Ipc::open(&hil.line_id, "test-observer").unwrap();
    let cmds = ipc.publisher::<Command>(topic::COMMANDS).unwrap();
    let ws_sub = ipc
        .subscriber::<WriterStatus>(topic::WRITER_STATUS)
        .unwrap();
    let lp_sub = ipc.subscriber::<LaneProfile>(topic::LANE_PROFILE).unwrap();
    let sp_sub = ipc.subscriber::<Setpoints>(topic::SETPOINTS).unwrap();
    let mut ws = Box::<WriterStatus>::default();
    let (mut lp, mut sp) = (Box::<LaneProfile>::default(), Box::<Setpoints>::default());
    let started = wait_for(Duration::from_secs(20), || {
        ws_sub.latest(&mut ws).unwrap();
        (ws.started != 0).then_some(())
    });
    assert!(
        started.is_some(),
        "writer never started: {}",
        hil.read("runtime.err")
    );
    let script = [
        Command {
            id: 1,
            kind: Command::SET_MANUAL,
            zone_first: 4,
            zone_last: 6,
            _pad: 0,
            value: 0.0,
        },
        Command {
            id: 2,
            kind: Command::SET_MANUAL_SETPOINT,
            zone_first: 5,
            zone_last: 5,
            _pad: 0,
            value: 41.5,
        },
        Command {
            id: 3,
            kind: Command::SET_CONTROLLER,
            zone_first: 0,
            zone_last: 0,
            _pad: 0,
            value: 0.0,
        },
        Command {
            id: 4,
            kind: Command::SET_AUTO,
            zone_first: 4,
            zone_last: 6,
            _pad: 0,
            value: 0.0,
        },
    ];
    for c in script {
        std::thread::sleep(Duration::from_millis(1500));
        cmds.publish(&c).unwrap();
        let _ = lp_sub.latest(&mut lp);
        let _ = sp_sub.latest(&mut sp);
    }
    let done = wait_for(Duration::from_secs(60), || rt.child.try_wait().unwrap());
    assert!(
        done.is_some_and(|s| s.success()),
        "runtime failed: {}",
        hil.read("runtime.err")
    );

    let replay = |name: &str| {
        let out = hil.path(name);
        let o = Proc::new(filmcd_bin())
            .args([
                "replay",
                rec.to_str().unwrap(),
                "--dump",
                out.to_str().unwrap(),
                "--config",
            ])
            .arg(&hil.runtime_cfg)
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "replay failed: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(
            String::from_utf8_lossy(&o.stdout).contains("replayed 10000 cycles"),
            "{}",
            String::from_utf8_lossy(&o.stdout)
        );
        out
    };
    let (r1, r2) = (replay("r1.dump"), replay("r2.dump"));
    assert_eq!(
        std::fs::read(&r1).unwrap(),
        std::fs::read(&r2).unwrap(),
        "two replays differ"
    );

    let (r, rn) = read_dump(&r1);
    let (l, ln) = read_dump(&live);
    assert_eq!(rn, 4 * 10_000, "replay publishes four samples a cycle");
    let mut matched = 0;
    for (k, v) in &l {
        let other = r
            .get(k)
            .unwrap_or_else(|| panic!("live sample {k:?} has no replayed twin"));
        assert!(
            other == v,
            "topic {} cycle {} differs between live and replay",
            k.0,
            k.1
        );
        matched += 1;
    }
    // The live dump thread's subscribers hold 16 cycles: a host loaded far beyond its two
    // cores starves it past that now and then (95 % caught at load 12). Every sample it did
    // catch must match above; this bounds how few that may be.
    assert!(
        ln * 100 >= rn * 90,
        "the live dump caught only {ln} of {rn} samples"
    );
    // The run did something: traverses mapped, commands applied, the controller switched.
    let last_ws = r.iter().rev().find(|(k, _)| k.0 == 3).unwrap().1;
    let last_id = field_u64(last_ws, std::mem::offset_of!(WriterStatus, last_command_id));
    assert_eq!(last_id, 4, "all four operator commands reached the writer");
    let last_lp = r.iter().rev().find(|(k, _)| k.0 == 1).unwrap().1;
    let profiles = field_u64(last_lp, std::mem::offset_of!(LaneProfile, profiles));
    assert!(profiles >= 10, "only {profiles} traverses mapped");
    // The traverse's UTC is the live run's wall clock (after 2020-01-01), replayed from the
    // recording: the replay's own virtual clock starts at the epoch.
    let utc = field_u64(last_lp, std::mem::offset_of!(LaneProfile, completed_utc_ns));
    assert!(
        utc > 1_577_836_800_000_000_000,
        "traverse UTC {utc} not the live clock's"
    );
    assert!(matched > 0);
}

/// A u64 field of a dumped payload, at its offset in the shared-memory layout.
fn field_u64(sample: &[u8], offset: usize) -> u64 {
    u64::from_le_bytes(sample[offset..offset + 8].try_into().unwrap())
}
